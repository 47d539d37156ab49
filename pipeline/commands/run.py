"""``foamt1 run``: input(s) -> l1(t) -> fit -> report.

Examples
--------
``foamt1 run sds.csv --gamma-eq 0.038 --d2 0.072 -o out/sds``
``foamt1 run a.avi b.avi c.avi --gamma-eq 0.048 --global -o out/blg``

INPUT is a CSV of l1(t) (see :mod:`pipeline.inputs`) or a video / folder of frames (stage one,
:mod:`pipeline.extract`, runs first). With one input, OUTDIR is the report; with several, OUTDIR
holds one report per input (``OUTDIR/<name>/``), a combined ``summary.csv`` / ``summary.md``
and, with ``--global``, ``OUTDIR/global/``. One failed input is reported in the summary
without stopping the others; a path given twice is taken once, and ``--global`` refuses two
files with the same bytes. OUTDIR is written atomically.

For video input the fit is followed by a closure test (``--closure N``, default
:data:`CLOSURE_DEFAULT`; :mod:`pipeline.closure`): N SYNTHETIC replicas of the run are
rendered, extracted and fitted like it, and every reported quantity gets ``sys_err`` and
``total_err`` beside lmfit's statistical ``stderr``.
"""

from __future__ import annotations

import argparse
import math
import sys

#: default number of closure-test replicas for video input (see pipeline.closure)
CLOSURE_DEFAULT = 6


def configure(parser: argparse.ArgumentParser) -> None:
    parser.formatter_class = argparse.RawDescriptionHelpFormatter
    parser.epilog = (
        "CSV input: a header row and the columns t_s (s from the T1, negative before) and one\n"
        "of l1_m (m), l1_px (px: needs --px-per-m or a sidecar) or l1_norm (l1 / final l1);\n"
        "optional: l1_err_m (m, for --weights errors), ok (rows with false are skipped),\n"
        "flags. Commas, semicolons or tabs separate columns (decimal commas with the last\n"
        "two). A sidecar <name>.json (as foamt1 extract writes) may give px_per_m, d1_m,\n"
        "d2_m, w, fps; otherwise give --d2 or --w. Empty lengths before the T1 are normal.\n"
        "Other units: t_ms or t_us, l1_cm, l1_mm or l1_um (+ l1_err_<unit>) are converted;\n"
        "other names: --time-column 'Time (ms):ms' --length-column 'L1 (mm):mm'.")
    parser.add_argument("inputs", nargs="+", metavar="INPUT",
                        help="CSV of l1(t), video file or folder of frames")
    parser.add_argument("--gamma-eq", dest="gamma_eq", type=float, required=True,
                        help="equilibrium surface tension, N/m (e.g. 0.038 for SDS)")
    parser.add_argument("--d1", type=float, default=None,
                        help="fixed-pin spacing d1, m (default: calibration, else 0.04)")
    parser.add_argument("--d2", type=float, default=None,
                        help="pin-pair distance d2, m (needed for CSV input without sidecar)")
    parser.add_argument("--w", type=float, default=None, help="d2/d1 directly (instead of --d2)")
    parser.add_argument("--l0", type=float, default=0.05,
                        help="initial new-film length of the simulation, units of d1 "
                        "(default 0.05)")
    parser.add_argument("--fps", type=float, default=None,
                        help="frame rate for video/frame input (default: the container's)")
    parser.add_argument("--t1-frame", dest="t1_frame", type=int, default=None,
                        help="frame of the T1 for video input (default: detected; negative if "
                        "the video starts after the T1)")
    parser.add_argument("--films", default="auto", choices=["auto", "dark", "bright"],
                        help="video input: film polarity (default: found from the footage; "
                        "dark films on bright, or bright on dark, where that misjudges it)")
    parser.add_argument("--px-per-m", dest="px_per_m", type=float, default=None,
                        help="scale for an l1_px column, pixels per metre")
    parser.add_argument("--time-column", dest="time_column", default=None, metavar="NAME[:UNIT]",
                        help="CSV input: the time column (from the T1) if not t_s / t_ms / "
                        "t_us; UNIT s, ms or us (default: a unit in brackets ending NAME, "
                        "else s)")
    parser.add_argument("--length-column", dest="length_column", default=None,
                        metavar="NAME[:UNIT]",
                        help="CSV input: the l1 column if not l1_m / l1_px / l1_norm / "
                        "l1_mm ...; UNIT m, cm, mm, um, px (with --px-per-m) or norm "
                        "(default: a unit in brackets ending NAME, else m)")
    parser.add_argument("--criterion", type=float, default=0.99,
                        help="p of the p-criterion (0.99 SDS, 0.85 BLG; default 0.99)")
    parser.add_argument("--model", default="vfst", help="vfst (default), vf, st or ds")
    parser.add_argument("--method", default="joint", choices=("joint", "paper"),
                        help="joint (T_lambda, mu_hat, E_hat, t0 together; default) or paper")
    parser.add_argument("--global", dest="global_fit", action="store_true",
                        help="also fit all inputs together with shared lambda, mu_hat, E_hat")
    parser.add_argument("--compare", default="auto",
                        help="comma list of other models fitted to the same data for the "
                        "AIC/BIC table ('auto': vf when the model is vfst or st; 'none')")
    parser.add_argument("--transfer", default=None, choices=("symmetric", "cyclic"),
                        help="vertex surfactant transfer form")
    parser.add_argument("--D-m", dest="Dm_hat", type=float, default=None,
                        help="decoupled transfer coefficient Dm_hat (default 1/mu_hat)")
    parser.add_argument("--vertex-drag", dest="vertex_drag", default=None,
                        choices=("normal", "sum", "half"),
                        help="simulator: drag on a three-fold vertex (default normal; 'sum' is "
                        "the paper's Eq. 10; see simulator.Params)")
    parser.add_argument("--seg-length", dest="seg_length", type=float, default=None,
                        help="simulator: target film segment length, units of d1 (default: "
                        "simulator.Params)")
    parser.add_argument("--rtol", type=float, default=None,
                        help="simulator: relative tolerance of the time integrator (default "
                        "1e-4)")
    parser.add_argument("--eq-tol", dest="eq_tol", type=float, default=None,
                        help="simulator: equilibrium tolerance on the film speed, d1/T_lambda "
                        "(when to stop a run)")
    parser.add_argument("--t-max", dest="t_max", type=float, default=None,
                        help="simulator: upper limit of a run's time, units of T_lambda")
    parser.add_argument("--t0-window", dest="t0_window_s", type=float, default=None,
                        help="bound |t0| of the fitted T1-time offset, s (default: two frame "
                        "intervals; 0 fixes t0 = 0)")
    parser.add_argument("--weights", default="uniform", choices=("uniform", "errors"),
                        help="uniform (default: equal weights, noise from the residuals) or "
                        "errors (weighted by the l1_err_m column; stage one's errors are "
                        "statistical only and understate fast-moving frames)")
    parser.add_argument("--no-conf", action="store_true",
                        help="skip conf_interval and the confidence region (faster)")
    parser.add_argument("--closure", type=int, default=CLOSURE_DEFAULT, metavar="N",
                        help="video input: measure stage one's systematic error with N "
                        "SYNTHETIC replicas of the run (rendered, extracted and fitted like "
                        f"it; ~5-15 s each on 2 cores; default {CLOSURE_DEFAULT}; 0 = off, "
                        "the errors are then statistical only)")
    parser.add_argument("--region-n", type=int, default=9, help="profile grid points per axis")
    parser.add_argument("--cache-dir", default=".foamt1-cache",
                        help="simulation cache (default .foamt1-cache; 'none' to disable)")
    parser.add_argument("-o", "--outdir", required=True,
                        help="output folder: replaced as a whole when the run ends (an "
                        "existing folder foamt1 did not write is refused, never overwritten)")


def _sim_params(args) -> dict:
    out = {}
    for k in ("transfer", "Dm_hat", "vertex_drag", "seg_length", "rtol", "eq_tol", "t_max"):
        v = getattr(args, k, None)
        if v is not None:
            out[k] = v
    return out


def _load(path, args, workdir):
    """-> (table DataFrame, meta dict, overlay png path or None, notes); see
    :func:`pipeline.inputs.load_input`."""
    from ..inputs import load_input

    got = load_input(path, workdir=workdir, fps=args.fps, d1_m=args.d1,
                     px_per_m=args.px_per_m, t1_frame=args.t1_frame,
                     time_column=getattr(args, "time_column", None),
                     length_column=getattr(args, "length_column", None),
                     films=getattr(args, "films", "auto"))
    notes = list(got.notes)
    cols = [o for o, v in (("--time-column", getattr(args, "time_column", None)),
                           ("--length-column", getattr(args, "length_column", None))) if v]
    if cols and not str(path).lower().endswith(".csv"):
        notes.append(f"{' and '.join(cols)} ignored: they name CSV columns, and this input is "
                     f"a video or a folder of frames")
    return got.table, got.meta, got.overlay, notes


def _geometry(args, meta, where):
    from ..inputs import device_geometry

    return device_geometry(meta, d1_m=args.d1, d2_m=args.d2, w=args.w, where=where)


#: soap solutions: 0.02-0.075 N/m; outside these bounds a value is a unit slip (mN/m, mm)
GAMMA_RANGE_N_PER_M = (1e-3, 0.2)
#: a pin spacing above this (m) is a unit slip (mm)
MAX_SPACING_M = 1.0


def _check_options(args) -> None:
    """Options that cannot be right, refused before any input is read (unit slips: a surface
    tension in mN/m, spacings in mm; grid and window sizes)."""
    from ..errors import InputError
    from ..surrogate import SHAPE_PARAMS

    lo, hi = GAMMA_RANGE_N_PER_M
    if not lo <= args.gamma_eq <= hi:
        raise InputError(f"{args.gamma_eq:g} N/m is not the surface tension of a soap "
                         f"solution (water: 0.072 N/m)", "--gamma-eq",
                         "give it in N/m, e.g. --gamma-eq 0.038 for 38 mN/m")
    for opt, v in (("--d1", args.d1), ("--d2", args.d2)):
        if v is not None and not 0 < v <= MAX_SPACING_M:
            raise InputError(f"{v:g} m is not a pin spacing of the device", opt,
                             f"give it in metres, e.g. {opt} 0.04 for 4 cm")
    if args.w is not None and not 1 / math.sqrt(3) < args.w < 20:
        raise InputError(f"{args.w:g}: w = d2/d1 must exceed 1/sqrt(3) = 0.577 (the new film "
                         f"has no length otherwise) and be a ratio, not a length", "--w")
    for m in [args.model, *_compare_models(args)]:
        if str(m).lower() not in SHAPE_PARAMS:
            where = "--model" if m == args.model else "--compare"
            raise InputError(f"unknown model {m!r}", where,
                             f"choose one of {', '.join(SHAPE_PARAMS)}")
    if args.region_n < 3:
        raise InputError(f"{args.region_n}: the confidence region needs at least 3 grid "
                         f"points per axis", "--region-n", "e.g. --region-n 9 (default)")
    if args.t0_window_s is not None and not args.t0_window_s >= 0:
        raise InputError(f"{args.t0_window_s:g} s: a bound on |t0| is >= 0",
                         "--t0-window", "0 fixes t0 = 0; omit it for two frame intervals")
    if getattr(args, "closure", 0) < 0:
        raise InputError(f"{args.closure}: a number of replicas is >= 0", "--closure")


def _plausibility_notes(table, d1: float, w: float, where: str) -> list[str]:
    """Checks of a record against its geometry (unit slips). l1 grows towards the equilibrium
    (w - 1/sqrt(3)) d1 of straight films (both bundled records end within 0.005 % of it): a
    record ending over 3x beyond it is refused (mm read as m, d2 wrong); notes for ending over
    5 % beyond it or short of 95 % of it (wrong d2, or a record that stops before the plateau)
    and for a record over 30 s (time in ms?)."""
    import numpy as np

    from ..errors import InputError

    notes = []
    t = table["t_s"].to_numpy(dtype=float)
    if "l1_m" in table.columns:
        l1 = table["l1_m"].to_numpy(dtype=float)[t >= 0]
        final = float(np.median(l1[-max(3, len(l1) // 10):]))
        eq = (w - 1 / math.sqrt(3)) * d1
        r = final / eq
        if not r < 3:
            raise InputError(
                f"the record ends at l1 = {final:.4g} m, but the equilibrium of this device "
                f"(w = {w:.4g}, d1 = {d1:.4g} m) is (w - 1/sqrt(3)) d1 = {eq:.4g} m: a factor "
                f"{r:.3g}", where, "check the length unit of the CSV (l1_m is metres; "
                "l1_px needs --px-per-m) and --d1 / --d2 / --w")
        if not 0.95 < r < 1.05:
            notes.append(f"the record ends at l1 = {final:.4g} m, {100 * (r - 1):+.0f} % from "
                         f"the equilibrium (w - 1/sqrt(3)) d1 = {eq:.4g} m of the geometry "
                         f"used (w = {w:.4g}): " + ("check d2 / d1 and the scale" if r > 1
                                                    else "a record stopped before the plateau, "
                                                    "or check d2 / d1 and the scale"))
    post = t[t >= 0]
    if post.size >= 3:
        dt = float(np.median(np.diff(post)))
        if post[0] > max(5 * dt, 0.05 * float(post[-1])):
            notes.append(f"the first point after the T1 is at t_s = {post[0]:.4g} s, "
                         f"{post[0] / dt:.0f} sampling intervals after t_s = 0: is t_s measured "
                         f"from the T1? (the fitted T1 offset t0 is only free within a few "
                         f"intervals; see --t0-window)")
    span = float(t.max()) if t.size else 0.0
    if span > 30:
        notes.append(f"the record lasts {span:.3g} s after the T1; soap-film T1 relaxations "
                     f"take well under a second: is t_s in seconds?")
    return notes


def _unique_inputs(inputs: list[str], global_fit: bool) -> list[str]:
    """``inputs`` with a path given twice kept once (said on the terminal); with
    ``global_fit``, two files with the same bytes are refused (the global fit would count one
    record twice and understate its uncertainties)."""
    import hashlib
    import os

    from ..errors import InputError

    seen: dict[str, str] = {}
    out = []
    for p in inputs:
        key = os.path.realpath(p)
        if key in seen:
            print(f"foamt1 run: warning: {p} is given twice (as {seen[key]}): taken once",
                  file=sys.stderr)
            continue
        seen[key] = p
        out.append(p)
    if global_fit:
        digests: dict[tuple, str] = {}
        for p in out:
            try:
                if not os.path.isfile(p):
                    continue  # (a frame folder; missing files are reported by the run)
                h = hashlib.sha256()
                with open(p, "rb") as f:
                    for chunk in iter(lambda: f.read(1 << 20), b""):
                        h.update(chunk)
            except OSError:
                continue
            key = (os.path.getsize(p), h.hexdigest())
            if key in digests:
                raise InputError(f"{p} and {digests[key]} hold the same data (identical "
                                 f"files): the global fit would count that record twice",
                                 where=p, fix="give each record once")
            digests[key] = p
    return out


def _compare_models(args) -> list[str]:
    c = str(args.compare).strip().lower()
    if c == "none":
        return []
    if c == "auto":
        return ["vf"] if str(args.model).lower() in ("vfst", "st") else []
    return [m.strip() for m in c.split(",") if m.strip() and m.strip() != args.model.lower()]


class _KeepOld(Exception):
    """A single input failed: the previous report in the output folder stays as it was."""


def run(args: argparse.Namespace) -> int:
    import logging
    import tempfile
    import traceback
    from pathlib import Path

    import pandas as pd
    from tqdm.auto import tqdm

    from ..atomic import atomic_dir, check_replaceable
    from ..errors import InputError, interrupted
    from ..fit import _check_positive, fit_global, fit_l1
    from ..report import write_report

    log = logging.getLogger("foamt1.run")
    _check_positive("gamma_eq", args.gamma_eq, "--gamma-eq")
    if args.d1 is not None:
        _check_positive("d1", args.d1, "--d1")
    if not 0 < args.criterion < 1:
        raise InputError(f"criterion must be in (0, 1), got {args.criterion!r}", "--criterion")
    _check_options(args)
    cache = None if str(args.cache_dir).lower() == "none" else args.cache_dir
    sim_params = _sim_params(args)
    compare = _compare_models(args)
    args.inputs = _unique_inputs(list(args.inputs), args.global_fit)
    single = len(args.inputs) == 1 and not args.global_fit
    rows, loaded = [], []
    outdir = Path(args.outdir)
    check_replaceable(outdir)  # before the work: a folder that is not ours is never replaced
    for path in args.inputs:
        if outdir.resolve() in Path(path).resolve().parents:
            raise InputError("the input is inside the output folder, which foamt1 replaces "
                             "as a whole", where=str(path),
                             fix="give an output folder of its own with -o")
    keep_old = outdir.exists() and any(outdir.iterdir())
    try:
        with tempfile.TemporaryDirectory() as work, atomic_dir(outdir) as tmp:
            # ("global" is the global fit's report folder)
            names_seen: set[str] = {"global"} if args.global_fit else set()
            for path in tqdm(args.inputs, desc="inputs", disable=single):
                name = Path(path).stem
                while name in names_seen:
                    name += "_"
                names_seen.add(name)
                row = {"input": str(path), "name": name, "status": "failed", "message": ""}
                try:
                    table, meta, overlay, notes = _load(path, args, work)
                    # stage one's warnings (a video or a frame folder) on the terminal too, not
                    # only in the report
                    for w_ in ((meta or {}).get("stage1") or {}).get("warnings") or []:
                        print(f"foamt1 run: {path}: warning: {w_}", file=sys.stderr)
                    d1, w = _geometry(args, meta, str(path))
                    for n_ in _plausibility_notes(table, d1, w, str(path)):
                        notes.append(n_)
                        print(f"foamt1 run: {path}: warning: {n_}", file=sys.stderr)
                    common = dict(gamma_eq=args.gamma_eq, d1_m=d1, w=w, l0=args.l0,
                                  criterion=args.criterion, sim_params=sim_params,
                                  cache_dir=cache, where=str(path),
                                  t0_window_s=args.t0_window_s,
                                  weights=getattr(args, "weights", "uniform"))
                    res = fit_l1(table, model=args.model, method=args.method,
                                 conf=not args.no_conf, region_n=args.region_n, progress=True,
                                 **common)
                    comps = []
                    for m in compare:
                        try:
                            comps.append(fit_l1(table, model=m, method="joint", conf=False,
                                                **common))
                        except InputError as exc:
                            notes.append(f"comparison with {m} not run: {exc}")
                    n_cl = int(getattr(args, "closure", 0) or 0)
                    if n_cl > 0 and res.success and "stage1" in meta:
                        res = _with_closure(res, table, meta, path, common, args, n_cl,
                                            Path(work) / f"{name}_closure")
                    title = f"foamt1: {name}"
                    first: tuple = ()
                    if meta.get("synthetic"):
                        title += " (SYNTHETIC data)"
                        first = ("the input is SYNTHETIC data (rendered or simulated by "
                                 "foamt1, as its sidecar or flags say), not a measurement",)
                    if notes or first:
                        from dataclasses import replace

                        res = replace(res, notes=first + tuple(res.notes) + tuple(notes))
                    dest = tmp if single else tmp / name
                    write_report(res, dest, overlay_png=overlay, title=title,
                                 comparisons=comps)
                    loaded.append((name, table, d1, w))
                    row.update(status="ok" if res.success else "fit failed", message=res.message,
                               synthetic=bool(meta.get("synthetic")), d1_m=d1, w=w,
                               **_summary_values(res))
                    for c in comps:
                        row.update({f"{k}_{c.model}": v for k, v in _summary_values(c).items()
                                    if k in ("lambda", "lambda_stderr", "aic", "bic", "redchi")})
                except InputError as exc:
                    row["message"] = str(exc)
                    log.debug("%s", exc)  # (said once, at the end)
                except Exception as exc:  # one bad input never kills the batch
                    if interrupted(exc):  # Ctrl-C / SIGTERM inside compiled code
                        raise KeyboardInterrupt from exc
                    row["message"] = f"{type(exc).__name__}: {exc}"
                    log.error("%s failed:\n%s", path, traceback.format_exc())
                rows.append(row)
            if args.global_fit and len(loaded) >= 2:
                row = {"input": "+".join(n for n, *_ in loaded), "name": "global",
                       "status": "failed", "message": ""}
                try:
                    res = fit_global([t for _, t, _, _ in loaded], ws=[w for *_, w in loaded],
                                     d1_m=[d for _, _, d, _ in loaded], gamma_eq=args.gamma_eq,
                                     l0=args.l0, model=args.model, criterion=args.criterion,
                                     sim_params=sim_params, conf=not args.no_conf,
                                     region_n=args.region_n, cache_dir=cache,
                                     where=[n for n, *_ in loaded], progress=True,
                                     t0_window_s=args.t0_window_s,
                                     weights=getattr(args, "weights", "uniform"))
                    write_report(res, tmp / "global", title="foamt1: global fit "
                                 + ", ".join(n for n, *_ in loaded))
                    row.update(status="ok" if res.success else "fit failed", message=res.message,
                               **_summary_values(res))
                except Exception as exc:
                    row["message"] = f"{type(exc).__name__}: {exc}"
                    log.error("global fit failed: %s", exc)
                rows.append(row)
            elif args.global_fit:
                rows.append({"input": "global", "name": "global", "status": "skipped",
                             "message": "--global needs at least two inputs that loaded"})
            summary = pd.DataFrame(rows)
            if not single:
                summary.to_csv(tmp / "summary.csv", index=False)
                (tmp / "summary.md").write_text(_summary_md(summary), encoding="utf-8")
            elif rows[0]["status"] == "failed":
                (tmp / "FAILED.txt").write_text(rows[0]["message"] + "\n", encoding="utf-8")
            if keep_old and not any(r["status"] == "ok" for r in rows):
                raise _KeepOld  # nothing fitted: the previous report stays
    except _KeepOld:
        kept = True
    else:
        kept = False
    n_bad = sum(r["status"] != "ok" for r in rows)
    if single and rows[0]["status"] == "failed":
        raise InputError(rows[0]["message"].split(": ", 1)[-1], rows[0]["input"])
    for r in rows:  # what happened, on the terminal too (the reports say more)
        if r["status"] == "fit failed":
            where = outdir if single else outdir / r["name"]
            see = "" if kept else f" (see {where / 'report.md'})"
            print(f"foamt1 run: {r['input']}: {r['message']}{see}", file=sys.stderr)
        elif r["status"] == "failed" and not single:
            print(f"foamt1 run: not fitted: {r['message']}", file=sys.stderr)
    if kept:
        print(f"foamt1 run: no fit succeeded: the previous report in {outdir} is kept as it "
              f"was", file=sys.stderr)
    else:
        print(f"foamt1 run: {len(rows) - n_bad} of {len(rows)} fit(s) ok; report in {outdir}",
              file=sys.stderr)
    return 0 if n_bad == 0 else 1


def _with_closure(res, table, meta, path, common: dict, args, n: int, workdir):
    """The fit with its closure-test errors (pipeline.closure); the statistical result stands
    if the test cannot run."""
    from ..closure import closure_test, with_systematics

    opts = {k: v for k, v in common.items() if k not in ("w", "where")}
    opts.update(model=args.model, method=args.method)
    cl = closure_test(res, table, meta, source=path, fit_options=opts, workdir=workdir,
                      n_replicas=n, progress=True)
    return with_systematics(res, cl)


def _summary_values(res) -> dict:
    out = {"model": res.model, "method": res.method, "redchi": res.redchi, "aic": res.aic,
           "bic": res.bic}
    for k in ("T_lambda_s", "mu_hat", "E_hat"):
        if k in res.values.index:
            out[k] = res.values.loc[k, "value"]
            out[f"{k}_stderr"] = res.values.loc[k, "stderr"]
    for k in ("lambda", "mu", "E"):
        if k in res.derived.index:
            out[k] = res.derived.loc[k, "value"]
            out[f"{k}_stderr"] = res.derived.loc[k, "stderr"]
            if "total_err" in res.derived.columns:
                out[f"{k}_total_err"] = res.derived.loc[k, "total_err"]
    return out


def _summary_md(df) -> str:
    cols = [c for c in ("name", "status", "model", "method", "lambda", "lambda_stderr",
                        "lambda_total_err", "mu", "mu_stderr", "mu_total_err", "E", "E_stderr",
                        "E_total_err", "mu_hat", "E_hat", "redchi", "message")
            if c in df.columns]
    lines = ["# foamt1 run: summary", "", "Units: lambda, mu in Pa·s/m; E in N/m.", "",
             "| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
    for _, r in df.iterrows():
        cells = []
        for c in cols:
            v = r.get(c)
            if isinstance(v, float):
                cells.append(f"{v:.4g}")
            else:
                cells.append(str(v).replace("|", "/").replace("\n", " ")[:200])
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"
