"""``foamt1 table1``: replicate the paper's Table I on the bundled (SYNTHETIC) examples.

Example
-------
``foamt1 table1 -o reports/table1``

For each solution (``data/sds``, ``data/blg``) the whole pipeline runs FROM THE VIDEO: stage one
extracts l1(t) (:mod:`pipeline.extract`; the T1 frame is found, the geometry comes from the
calibration), then VF+ST is fitted (``--method``, default joint) and VF alone for the model
comparison. The inputs a lab would know are the only ones used: gamma_eq and d1 from the
paper's text, the criterion p of the paper (0.99 SDS, 0.85 BLG); the generating values in
``generating_values.json`` are read only to judge the result.

OUTDIR (written atomically) holds ``table1.csv``, ``table1.md``, ``table1.tex``, ``index.md``,
``index.html`` and, per solution, the full fit report (``<SOL>/report.html`` …, from
:func:`pipeline.report.write_report`), the stage-one table ``<SOL>/l1_extracted.csv`` (+ its
``.json`` sidecar), the table actually fitted ``<SOL>/l1_fitted.csv``, and (index page) the
extraction error against the synthetic truth.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

#: closure-test replicas per video by default (pipeline.closure)
CLOSURE_DEFAULT = 6

#: Solution -> sub-folder of the data directory.
FOLDERS = {"SDS": "sds", "BLG": "blg"}


def default_data_dir() -> Path:
    """The repository's ``data/`` folder (next to the ``pipeline`` package)."""
    return Path(__file__).resolve().parents[2] / "data"


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("-o", "--outdir", required=True,
                        help="output folder: replaced as a whole when the run ends (an "
                        "existing folder foamt1 did not write is refused, never overwritten)")
    parser.add_argument("--data", default=None,
                        help="folder holding sds/ and blg/ (default: the repository's data/)")
    parser.add_argument("--solutions", default="SDS,BLG",
                        help="comma list of solutions to run (default SDS,BLG)")
    parser.add_argument("--input", dest="input_kind", default="video", choices=("video", "csv"),
                        help="fit the video through stage one (default, as the issue asks) or "
                        "the bundled CSV (quicker; for checking the fit alone)")
    parser.add_argument("--method", default="joint", choices=("joint", "paper"),
                        help="fit method (default joint)")
    parser.add_argument("--weights", default="uniform", choices=("uniform", "errors"),
                        help="fit weights (default uniform; see foamt1 run --help)")
    parser.add_argument("--no-conf", action="store_true",
                        help="skip conf_interval and the confidence region (faster)")
    parser.add_argument("--region-n", type=int, default=7, help="profile grid points per axis")
    parser.add_argument("--closure", type=int, default=CLOSURE_DEFAULT, metavar="N",
                        help="closure test with N SYNTHETIC replicas of each video run for the "
                        "systematic error (default %(default)s; 0 = off: statistical errors only)")
    parser.add_argument("--cache-dir", default=".foamt1-cache",
                        help="simulation cache (default .foamt1-cache; 'none' to disable)")


def _read_json(path: Path) -> dict:
    import json

    from ..errors import InputError

    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError) as exc:
        raise InputError(f"cannot read {path.name} ({exc})", str(path),
                         "regenerate the examples with `python data/make_examples.py`") from None


def find_example(data_dir: Path, solution: str) -> dict:
    """Locate one bundled example: ``{"dir", "video", "csv", "truth"}`` (paths, truth dict).

    Raises
    ------
    InputError
        If the folder, its ``generating_values.json`` or the files it names are missing.
    """
    from ..errors import InputError

    if solution not in FOLDERS:
        raise InputError(f"unknown solution {solution!r}", "--solutions",
                         f"choose from {', '.join(FOLDERS)}")
    d = Path(data_dir) / FOLDERS[solution]
    gv = d / "generating_values.json"
    if not gv.is_file():
        raise InputError("example data not found (no generating_values.json)", str(d),
                         "run `python data/make_examples.py` or pass --data")
    truth = _read_json(gv)
    video, csv = d / str(truth.get("video", "")), d / str(truth.get("csv", ""))
    for p in (video, csv):
        if not p.is_file():
            raise InputError(f"{p.name} named in generating_values.json is missing", str(d),
                             "run `python data/make_examples.py`")
    return {"dir": d, "video": video, "csv": csv, "truth": truth}


def _load(path: Path, workdir: Path, d1_m: float):
    """(table, meta, overlay_png, notes) via :func:`pipeline.inputs.load_input`, the loader of
    ``foamt1 run``, with its defaults: a bundled video goes through exactly the stage one a
    user's video would."""
    from ..inputs import load_input

    got = load_input(path, workdir=workdir, d1_m=d1_m)
    return got.table, got.meta, got.overlay, list(got.notes)


def extraction_error(table, truth_csv: Path) -> dict:
    """Extracted l1 against the renderer's exact truth (synthetic data only).

    Returns
    -------
    dict
        ``n`` frames compared, ``rms_m``, ``max_abs_m`` (m) and ``rms_rel`` (fraction of the
        final truth length); empty if the truth table is missing.
    """
    import numpy as np
    import pandas as pd

    if not truth_csv.is_file() or "frame" not in table.columns:
        return {}
    tr = pd.read_csv(truth_csv)
    m = table[["frame", "l1_m"]].merge(tr[["frame", "l1_m"]], on="frame",
                                        suffixes=("", "_truth"))
    m = m[np.isfinite(m["l1_m"]) & np.isfinite(m["l1_m_truth"])]
    if m.empty:
        return {}
    e = (m["l1_m"] - m["l1_m_truth"]).to_numpy()
    lf = float(tr["l1_m"].dropna().iloc[-1])
    return {"n": int(len(e)), "rms_m": float(np.sqrt(np.mean(e ** 2))),
            "max_abs_m": float(np.max(np.abs(e))), "rms_rel": float(np.sqrt(np.mean(e ** 2)) / lf)}


def run_solution(ex: dict, solution: str, *, input_kind: str, method: str, conf: bool,
                 region_n: int, cache_dir, workdir: Path, progress: bool = True,
                 weights: str = "uniform", closure: int = 0) -> dict:
    """Stage one (video) or CSV -> vfst fit -> vf fit, for one bundled example.

    Returns a dict with ``entry`` (:class:`pipeline.tables.Table1Entry`), ``table`` (the l1 table
    fitted), ``overlay``, ``notes``, ``extraction`` (error vs truth), ``d1``, ``w``.
    """
    from simulator import units

    from ..errors import InputError
    from ..fit import fit_l1
    from ..inputs import device_geometry
    from ..tables import Table1Entry

    paper = units.PAPER_TABLE_I[solution]
    src = ex["video"] if input_kind == "video" else ex["csv"]
    table, meta, overlay, notes = _load(src, workdir, paper["d1"])
    d1, w = device_geometry(meta, d1_m=paper["d1"], where=str(src))
    common = dict(gamma_eq=paper["gamma_eq"], d1_m=d1, w=w, criterion=paper["criterion"],
                  cache_dir=cache_dir, where=str(src), weights=weights)
    fit = fit_l1(table, model="vfst", method=method, conf=conf, region_n=region_n,
                 progress=progress, **common)
    if closure > 0 and input_kind == "video" and fit.success and "stage1" in meta:
        from ..closure import closure_test, with_systematics

        opts = {k: v for k, v in common.items() if k not in ("w", "where")}
        cl = closure_test(fit, table, meta, source=src,
                          workdir=Path(workdir) / f"closure_{solution}",
                          fit_options={**opts, "model": "vfst", "method": method},
                          n_replicas=closure, progress=progress)
        fit = with_systematics(fit, cl)
    fit_vf = fit_l1(table, model="vf", method=method, conf=False, **common)
    truth_csv = Path(str(ex["video"]) + ".truth.csv")
    # the stage-one table as written by the loader (with its frame column and sidecar)
    stage1 = Path(workdir) / f"{src.stem or src.name}_l1.csv"
    ext = {}
    truth_fit = None
    if input_kind == "video" and stage1.is_file():
        import pandas as pd

        ext = extraction_error(pd.read_csv(stage1), truth_csv)
    if input_kind == "video" and truth_csv.is_file():
        # the same fit of the renderer's exact l1 (exact times, exact w): what the fit and the
        # model alone get wrong; the rest of the video fit's error is stage one's
        import pandas as pd

        try:
            tr = pd.read_csv(truth_csv)
            tr = tr[tr["phase"] == "post_t1"][["t_s", "l1_m"]]
            w_true = float((ex["truth"] or {}).get("w", w))
            truth_fit = fit_l1(tr, model="vfst", method=method, conf=False,
                               **{**common, "w": w_true, "where": f"{truth_csv} (exact)"})
        except (KeyError, ValueError, InputError) as exc:  # the budget is a diagnostic only
            notes.append(f"error budget not computed ({type(exc).__name__}: {exc})")
    return {"entry": Table1Entry(solution, fit, fit_vf, ex["truth"]), "table": table,
            "overlay": overlay, "notes": notes, "extraction": ext, "d1": d1, "w": w,
            "source": src, "stage1_csv": stage1 if stage1.is_file() else None,
            "truth_fit": truth_fit}


def error_budget(runs: dict) -> tuple[str, dict]:
    """Markdown section and JSON of the error budget of each video fit (truth known).

    For lambda, mu and E: the generating value, the fit of the renderer's exact l1 (model and
    fit error), the fit of the video, the stage-one part (video fit minus exact fit) and the
    reported stderr of the video fit.
    """
    import math

    rows, data = [], {}
    for sol, r in runs.items():
        tf = r.get("truth_fit")
        fit = r["entry"].fit
        if tf is None or not tf.success or not fit.success:
            continue
        g = r["entry"].truth
        data[sol] = {}
        for q, gk, scale, unit in (("lambda", "lambda", 1.0, "Pa·s/m"),
                                   ("mu", "mu", 1.0, "Pa·s/m"), ("E", "E", 1e3, "mN/m")):
            gv = float(g[gk])
            ve, se = (float(x) for x in fit.derived.loc[q, ["value", "stderr"]])
            sc = (float(fit.derived.loc[q, "total_err"]) if "total_err" in fit.derived.columns
                  else math.nan)
            vt = float(tf.derived.loc[q, "value"])
            d = {"generating": gv, "exact_fit": vt, "video_fit": ve, "video_stderr": se,
                 "model_fit_rel": vt / gv - 1, "stage_one_rel": (ve - vt) / gv,
                 "total_rel": ve / gv - 1, "stderr_rel": se / gv,
                 "combined_err_rel": sc / gv}
            data[sol][q] = d
            z = (ve - gv) / se if se > 0 else math.nan
            zc = (f" | {100 * sc / gv:.2f} % ({(ve - gv) / sc:+.1f} σ)" if math.isfinite(sc)
                  and sc > 0 else " | —")
            rows.append(f"| {sol} | {q} ({unit}) | {gv * scale:.4g} | {vt * scale:.4g} "
                        f"({100 * d['model_fit_rel']:+.2f} %) | {ve * scale:.4g} "
                        f"({100 * d['total_rel']:+.2f} %) | {100 * d['stage_one_rel']:+.2f} % "
                        f"| {100 * d['stderr_rel']:.2f} % ({z:+.1f} σ){zc} |")
    if not rows:
        return "", data
    md = ["## Error budget (the synthetic truth is known)", "",
          "The same fit run on the renderer's exact l1 (exact times and w) shows what the model "
          "and the fit alone get wrong; the rest of the video fit's error comes from stage one "
          "(the l1 measured in the video). The statistical stderr does not contain stage one's "
          "systematic error, which is time-correlated and, where a parameter is fixed to a "
          "fraction of a per cent, larger than it; the combined uncertainty adds the closure "
          "test's estimate of it (made without the truth, from replicas of the run).", "",
          "| solution | quantity | generating | fit of exact l1 | fit of video | stage-one part "
          "| statistical stderr (z) | combined with closure (z) |",
          "|---|---|---|---|---|---|---|---|", *rows, ""]
    return "\n".join(md), data


def index_markdown(table_md: str, runs: dict, failures: dict, *, input_kind: str) -> str:
    """The landing page: links to the tables and per-solution reports, then the table page."""
    kind = "videos (stage one ran first)" if input_kind == "video" else "CSV tables"
    geo = "calibration" if input_kind == "video" else "sidecar"
    lines = ["# foamt1: Table I replication (SYNTHETIC data)", "",
             f"Input: the bundled {kind} in `data/`. Files: [table1.csv](table1.csv), "
             "[table1.md](table1.md), [table1.tex](table1.tex).", ""]
    for sol, r in runs.items():
        ext = r["extraction"]
        extra = ""
        if ext:
            extra = (f" — stage one vs truth over {ext['n']} frames: RMS "
                     f"{ext['rms_m'] * 1e6:.1f} µm ({100 * ext['rms_rel']:.2f} % of the final "
                     f"length), max {ext['max_abs_m'] * 1e6:.1f} µm")
        s1 = (f"stage-one table [{sol}/l1_extracted.csv]({sol}/l1_extracted.csv), "
              if r.get("stage1_csv") is not None else "")
        lines.append(f"- {sol}: [report]({sol}/report.html) ([md]({sol}/report.md)), {s1}"
                     f"fitted l1 table [{sol}/l1_fitted.csv]({sol}/l1_fitted.csv), "
                     f"w = d2/d1 = {r['w']:.4g} from the {geo}"
                     + extra)
    for sol, msg in failures.items():
        lines.append(f"- {sol}: FAILED — {msg}")
    body = table_md.split("\n", 1)[1] if table_md.startswith("# ") else table_md
    return "\n".join(lines) + "\n" + body


def run(args: argparse.Namespace) -> int:
    import logging
    import tempfile
    import traceback

    from tqdm.auto import tqdm

    from ..atomic import atomic_dir
    from ..errors import InputError
    from ..report import build_html, write_report
    from ..tables import table1_latex, table1_markdown, table_one

    log = logging.getLogger("foamt1.table1")
    data_dir = Path(args.data) if args.data else default_data_dir()
    sols = [s.strip().upper() for s in str(args.solutions).split(",") if s.strip()]
    if not sols:
        raise InputError("no solution given", "--solutions", "e.g. --solutions SDS,BLG")
    examples = {s: find_example(data_dir, s) for s in sols}
    cache = None if str(args.cache_dir).lower() == "none" else args.cache_dir
    runs: dict = {}
    failures: dict = {}
    outdir = Path(args.outdir)
    with tempfile.TemporaryDirectory() as work, atomic_dir(outdir) as tmp:
        for sol in tqdm(sols, desc="Table I", unit="solution"):
            try:
                r = run_solution(examples[sol], sol, input_kind=args.input_kind,
                                 method=args.method, conf=not args.no_conf,
                                 region_n=args.region_n, cache_dir=cache, workdir=Path(work),
                                 weights=getattr(args, "weights", "uniform"),
                                 closure=int(getattr(args, "closure", 0) or 0))
            except InputError as exc:
                failures[sol] = str(exc)
                log.error("%s: %s", sol, exc)
                continue
            except Exception as exc:  # one failed solution never kills the table
                failures[sol] = f"{type(exc).__name__}: {exc}"
                log.error("%s failed:\n%s", sol, traceback.format_exc())
                continue
            fit = r["entry"].fit
            if r["notes"]:
                from dataclasses import replace

                fit = replace(fit, notes=tuple(fit.notes) + tuple(r["notes"]))
                r["entry"] = replace(r["entry"], fit=fit)
            write_report(fit, tmp / sol, overlay_png=r["overlay"],
                         title=f"foamt1: {sol} (SYNTHETIC example, {r['source'].name})",
                         comparisons=[c for c in (r["entry"].fit_vf,) if c is not None])
            r["table"].to_csv(tmp / sol / "l1_fitted.csv", index=False)
            if r["stage1_csv"] is not None:
                import shutil

                shutil.copyfile(r["stage1_csv"], tmp / sol / "l1_extracted.csv")
                side = r["stage1_csv"].with_suffix(".json")
                if side.is_file():
                    shutil.copyfile(side, tmp / sol / "l1_extracted.json")
            runs[sol] = r
        if runs:
            df = table_one([r["entry"] for r in runs.values()])
            df.to_csv(tmp / "table1.csv", float_format="%.10g")
            md = table1_markdown(df, synthetic=True)
            budget_md, budget = error_budget(runs)
            if budget_md:
                md = md.rstrip("\n") + "\n\n" + budget_md
                (tmp / "error_budget.json").write_text(json.dumps(budget, indent=2),
                                                       encoding="utf-8")
            (tmp / "table1.md").write_text(md, encoding="utf-8")
            (tmp / "table1.tex").write_text(table1_latex(df, synthetic=True), encoding="utf-8")
        else:
            md = "# Table I, replicated\n\nEvery solution failed.\n"
        page = index_markdown(md, runs, failures, input_kind=args.input_kind)
        (tmp / "index.md").write_text(page, encoding="utf-8")
        (tmp / "index.html").write_text(_links_html(build_html(page, {})), encoding="utf-8")
    if not runs:
        raise InputError("every solution failed: " + "; ".join(f"{k}: {v}"
                                                             for k, v in failures.items()),
                         str(data_dir))
    bad = len(failures) + sum(not r["entry"].fit.success for r in runs.values())
    return 0 if bad == 0 else 1


def _links_html(page: str) -> str:
    """Turn the Markdown links ``[text](target)`` that :func:`build_html` escaped into anchors."""
    import re

    return re.sub(r"\[([^\]]+)\]\(([^)\s]+)\)", r'<a href="\2">\1</a>', page)

