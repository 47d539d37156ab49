r"""Table I of the paper, replicated: one row per solution (``SDS``, ``BLG``).

:func:`table_one` turns the fits of each solution (VF+ST, and VF alone for the model
comparison) into a DataFrame; :func:`table1_markdown` and :func:`table1_latex` print it side by
side with the paper's Table I and, for synthetic data, with the values that generated the data;
:func:`acceptance` checks the replication criteria of the issue.

Units (SI; :mod:`simulator.units` does every conversion)
-------------------------------------------------------
``lambda`` and ``mu`` in Pa·s/m (:math:`\lambda v_n = -\gamma K`, :math:`\mu v_t =
\partial\gamma/\partial s`, :math:`\mu = \hat\mu\lambda`), ``E`` in N/m
(:math:`E = \hat E\gamma_{eq}`), ``T_lambda_s`` in s. The paper's Table I labels are read as:
λ "Pa s" = λ in Pa·s/m; μ "mPa m s" = :math:`\hat\mu\lambda d_1` in mPa·s (column
``mu_paper_mPa_m_s``); E "mN/m" = E in mN/m (column ``E_paper_mN_m``). Under this reading the
paper's μ values give :math:`\hat\mu` = 0.336 (SDS) and 1.39 (BLG).

Columns of the table (:data:`TABLE1_COLUMNS` first, in this order)
------------------------------------------------------------------
``solution`` (index), ``lambda, lambda_stderr, mu, mu_stderr, E, E_stderr`` (this fit, SI;
``*_stderr`` is the reported standard uncertainty: statistical (+) closure test when one ran,
with the parts in ``*_stat_err`` and ``*_sys_err``, NaN without closure test),
then ``mu_hat, mu_hat_stderr, E_hat, E_hat_stderr, T_lambda_s, T_lambda_s_stderr,
corr_mu_hat_E_hat``, the paper-label readings of this fit ``lambda_paper_Pa_s,
mu_paper_mPa_m_s, mu_paper_mPa_m_s_stderr, E_paper_mN_m, E_paper_mN_m_stderr``, the model
comparison ``lambda_vf, lambda_vf_stderr, redchi_vfst, redchi_vf, aic_vfst, aic_vf, bic_vfst,
bic_vf``, the paper's Table I ``paper_lambda, paper_mu_label, paper_E_label, paper_lambda_vf``
and their SI values under the reading above ``paper_mu, paper_E, paper_mu_hat, paper_E_hat``,
the generating values ``gen_lambda, gen_mu, gen_E, gen_mu_hat, gen_E_hat,
gen_mu_paper_mPa_m_s`` (NaN for real data), the criteria ``lambda_rel_error, lambda_ok,
mu_z, mu_ok, E_z, E_ok, mu_z_stat, E_z_stat, vf_lambda_larger``, and ``model, method,
success, message``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

#: The columns the issue fixes, first and in this order (SI units).
TABLE1_COLUMNS = ("lambda", "lambda_stderr", "mu", "mu_stderr", "E", "E_stderr")

#: Replication tolerances of the issue.
LAMBDA_REL_TOL = 0.03
N_SIGMA = 2.0

SOLUTIONS = ("SDS", "BLG")


@dataclass(frozen=True)
class Table1Entry:
    """What one row of Table I is made from.

    Attributes
    ----------
    solution : str
        ``"SDS"`` or ``"BLG"`` (a key of :data:`simulator.units.PAPER_TABLE_I`), or any label
        for other data (the paper columns are then NaN).
    fit : pipeline.fit.FitResult
        The VF+ST fit (model ``vfst``).
    fit_vf : pipeline.fit.FitResult or None
        The same data fitted with VF alone, for the model comparison.
    truth : mapping or None
        Generating values of synthetic data (keys ``lambda``, ``mu``, ``E`` in SI,
        ``mu_hat``, ``E_hat``), e.g. ``data/<sol>/generating_values.json``; None for real data.
    """

    solution: str
    fit: Any
    fit_vf: Any = None
    truth: Mapping | None = None


def _nan() -> float:
    return math.nan


def _get(frame, name: str, col: str = "value") -> float:
    try:
        if frame is None or name not in frame.index:
            return math.nan
        v = float(frame.loc[name, col])
    except (TypeError, ValueError, KeyError):
        return math.nan
    return v


def determination(value: float, stderr: float) -> str:
    """Plain words for a relative standard error (thresholds of :mod:`pipeline.fit`).

    ``"good"`` below 5 %, ``"fair"`` below 25 %, ``"poor"`` otherwise, ``"unknown"`` when the
    error could not be estimated.
    """
    from .fit import POORLY_DETERMINED, WELL_DETERMINED

    if not (math.isfinite(value) and math.isfinite(stderr)) or value == 0:
        return "unknown"
    rel = abs(stderr / value)
    if rel < WELL_DETERMINED:
        return "good"
    if rel < POORLY_DETERMINED:
        return "fair"
    return "poor"


def _row(entry: Table1Entry) -> dict:
    from simulator import units

    fit, vf = entry.fit, entry.fit_vf
    ok = bool(getattr(fit, "success", False))
    der = fit.derived if ok else None
    val = fit.values if ok else None
    row: dict = {"solution": entry.solution}

    def put(frame, k):
        # *_stderr: the reported standard uncertainty, i.e. statistical (+) closure when the
        # closure test ran (pipeline.closure), else statistical; the parts beside it
        row[k] = _get(frame, k)
        stat = _get(frame, k, "stderr")
        has = frame is not None and "total_err" in frame.columns
        tot = _get(frame, k, "total_err") if has else math.nan
        row[f"{k}_stderr"] = tot if math.isfinite(tot) else stat
        row[f"{k}_stat_err"] = stat
        row[f"{k}_sys_err"] = _get(frame, k, "sys_err") if has else math.nan

    for k in ("lambda", "mu", "E"):
        put(der, k)
    for k in ("mu_hat", "E_hat", "T_lambda_s"):
        put(val, k)
    corr = math.nan
    if ok and fit.correl is not None and len(fit.correl):
        try:
            corr = float(fit.correl.loc["mu_hat", "E_hat"])
        except KeyError:
            corr = math.nan
    row["corr_mu_hat_E_hat"] = corr
    row["lambda_paper_Pa_s"] = _get(der, "lambda_paper_Pa_s")
    for k in ("mu_paper_mPa_m_s", "E_paper_mN_m"):
        put(der, k)
    vf_ok = vf is not None and bool(getattr(vf, "success", False))
    row["lambda_vf"] = _get(vf.derived, "lambda") if vf_ok else math.nan
    row["lambda_vf_stderr"] = _get(vf.derived, "lambda", "stderr") if vf_ok else math.nan
    for stat in ("redchi", "aic", "bic"):
        row[f"{stat}_vfst"] = float(getattr(fit, stat, math.nan)) if ok else math.nan
        row[f"{stat}_vf"] = float(getattr(vf, stat, math.nan)) if vf_ok else math.nan
    paper = units.PAPER_TABLE_I.get(entry.solution)
    if paper is not None:
        pd_ = units.paper_dimensionless(entry.solution)
        row.update(paper_lambda=paper["lambda"], paper_mu_label=paper["mu_label"],
                   paper_E_label=paper["E_label"], paper_lambda_vf=paper["lambda_vf"],
                   paper_mu=units.mu_from_hat(pd_["mu_hat"], pd_["lam"]),
                   paper_E=units.E_from_hat(pd_["E_hat"], pd_["gamma_eq"]),
                   paper_mu_hat=pd_["mu_hat"], paper_E_hat=pd_["E_hat"])
    else:
        row.update({k: math.nan for k in ("paper_lambda", "paper_mu_label", "paper_E_label",
                                          "paper_lambda_vf", "paper_mu", "paper_E",
                                          "paper_mu_hat", "paper_E_hat")})
    truth = dict(entry.truth or {})
    for k in ("lambda", "mu", "E", "mu_hat", "E_hat"):
        try:
            row[f"gen_{k}"] = float(truth[k])
        except (KeyError, TypeError, ValueError):
            row[f"gen_{k}"] = math.nan
    try:
        row["gen_mu_paper_mPa_m_s"] = units.mu_paper_label(
            row["gen_mu_hat"], row["gen_lambda"], float(truth["d1_m"]))
    except (KeyError, TypeError, ValueError):
        row["gen_mu_paper_mPa_m_s"] = math.nan
    row.update(acceptance(row))
    row["model"] = getattr(fit, "model", "")
    row["method"] = getattr(fit, "method", "")
    row["success"] = ok
    row["message"] = str(getattr(fit, "message", ""))
    return row


def acceptance(row: Mapping) -> dict:
    r"""The replication criteria for one row (NaN/None where they cannot be judged).

    * ``lambda_ok``: :math:`|\lambda - \lambda_{gen}| \le 3\,\%\ \lambda_{gen}`;
    * ``mu_ok``, ``E_ok``: within :data:`N_SIGMA` reported standard uncertainties
      (``*_stderr``: statistical (+) closure when the closure test ran) of the generating
      value (``mu_z``, ``E_z`` are the distances in those; ``mu_z_stat``, ``E_z_stat`` in the
      statistical errors alone);
    * ``vf_lambda_larger``: the VF-only λ exceeds the VF+ST λ, as in the paper.

    Returns
    -------
    dict
        ``lambda_rel_error`` (signed, fraction), ``lambda_ok``, ``mu_z``, ``mu_ok``, ``E_z``,
        ``E_ok``, ``mu_z_stat``, ``E_z_stat``, ``vf_lambda_larger`` (bool, or None when not
        judgeable).
    """
    out: dict = {}
    lam, glam = float(row.get("lambda", math.nan)), float(row.get("gen_lambda", math.nan))
    if math.isfinite(lam) and math.isfinite(glam) and glam > 0:
        out["lambda_rel_error"] = (lam - glam) / glam
        out["lambda_ok"] = abs(out["lambda_rel_error"]) <= LAMBDA_REL_TOL
    else:
        out["lambda_rel_error"], out["lambda_ok"] = math.nan, None
    for k in ("mu", "E"):
        v = float(row.get(k, math.nan))
        s = float(row.get(f"{k}_stderr", math.nan))
        g = float(row.get(f"gen_{k}", math.nan))
        if math.isfinite(v) and math.isfinite(g) and math.isfinite(s) and s > 0:
            out[f"{k}_z"] = (v - g) / s
            out[f"{k}_ok"] = abs(out[f"{k}_z"]) <= N_SIGMA
        else:
            out[f"{k}_z"], out[f"{k}_ok"] = math.nan, None
        st = float(row.get(f"{k}_stat_err", math.nan))
        out[f"{k}_z_stat"] = ((v - g) / st if math.isfinite(v) and math.isfinite(g)
                              and math.isfinite(st) and st > 0 else math.nan)
    lvf = float(row.get("lambda_vf", math.nan))
    out["vf_lambda_larger"] = (bool(lvf > lam) if math.isfinite(lvf) and math.isfinite(lam)
                               else None)
    return out


def table_one(entries: Sequence[Table1Entry]):
    """Table I as a DataFrame indexed by solution (columns: see the module docstring).

    Parameters
    ----------
    entries : sequence of Table1Entry
        One per solution; a failed fit gives a row of NaN values with ``success`` False.

    Returns
    -------
    pandas.DataFrame
        Index ``solution``; :data:`TABLE1_COLUMNS` first (SI: Pa·s/m, Pa·s/m, N/m).
    """
    import pandas as pd

    rows = [_row(e) for e in entries]
    df = pd.DataFrame(rows).set_index("solution")
    first = list(TABLE1_COLUMNS)
    return df[first + [c for c in df.columns if c not in first]]


# ----------------------------------------------------------------------------- printing
def _pm(v: float, s: float, scale: float = 1.0, digits: int = 3) -> str:
    if not math.isfinite(v):
        return "—"
    if not math.isfinite(s):
        return f"{v * scale:.{digits}g} ± ?"
    return f"{v * scale:.{digits}g} ± {s * scale:.2g}"


def _v(v: float, scale: float = 1.0, digits: int = 3) -> str:
    return f"{v * scale:.{digits}g}" if math.isfinite(v) else "—"


def _yes(b) -> str:
    return "n/a" if b is None or (isinstance(b, float) and math.isnan(b)) else (
        "PASS" if b else "FAIL")


def _words(df) -> list[str]:
    """Plain-words reading: how well each quantity is determined, per solution."""
    out = []
    for sol, r in df.iterrows():
        if not r["success"]:
            out.append(f"{sol}: the VF+ST fit FAILED ({r['message']}); no values reported.")
            continue
        parts = []
        for k, name in (("lambda", "λ"), ("mu", "μ"), ("E", "E")):
            v, s = float(r[k]), float(r[f"{k}_stderr"])
            rel = abs(s / v) if math.isfinite(v) and math.isfinite(s) and v else math.nan
            rel_s = f"{100 * rel:.2g} %" if math.isfinite(rel) else "unknown"
            parts.append(f"{name} relative error {rel_s} ({determination(v, s)})")
        c = float(r["corr_mu_hat_E_hat"])
        cs = (f"; μ̂ and Ê correlated (r = {c:+.2f})" if math.isfinite(c) and abs(c) > 0.5
              else "")
        out.append(f"{sol}: " + ", ".join(parts) + cs + ".")
    return out


def _has_closure(r) -> bool:
    return math.isfinite(float(r.get("lambda_sys_err", math.nan)))


def _z_text(r, k: str) -> str:
    z = float(r[f"{k}_z"])
    if not math.isfinite(z):
        return ""
    zs = float(r.get(f"{k}_z_stat", math.nan))
    if _has_closure(r) and math.isfinite(zs):
        return f" ({z:+.2f} σ of the combined uncertainty; {zs:+.2f} σ of the statistical alone)"
    return f" ({z:+.2f} σ)"


def _split_lines(df) -> list[str]:
    """The uncertainty split (statistical, closure, combined) of λ, μ, E, per solution."""
    rows = []
    for sol, r in df.iterrows():
        if not _has_closure(r):
            continue
        for k, name, scale, unit in (("lambda", "λ", 1.0, "Pa·s/m"), ("mu", "μ", 1.0, "Pa·s/m"),
                                     ("E", "E", 1e3, "mN/m")):
            v = float(r[k])
            parts = [float(r[f"{k}_stat_err"]), float(r[f"{k}_sys_err"]), float(r[f"{k}_stderr"])]
            cells = " | ".join(f"{p * scale:.2g} ({100 * p / abs(v):.2g} %)" if v else "—"
                               for p in parts)
            rows.append(f"| {sol} | {name} ({unit}) | {v * scale:.4g} | {cells} |")
    if not rows:
        return []
    return ["## Uncertainty: statistical and closure test", "",
            "Statistical: lmfit's standard error (independent, equal errors assumed). Closure: "
            "the same analysis run on SYNTHETIC replicas of each video (the fitted films, the "
            "run's camera, frame rate, codec, background and look; `pipeline.closure`): their "
            "mean offset from their truth and the scatter beyond the statistical error. "
            "Combined: the two in quadrature — the ± of the table above and `*_stderr` of "
            "table1.csv (the parts are `*_stat_err`, `*_sys_err`).", "",
            "| solution | quantity | value | statistical | closure | combined |",
            "|---|---|---|---|---|---|", *rows, ""]


def _criteria_lines(df) -> list[str]:
    lines = []
    for sol, r in df.iterrows():
        lre = float(r["lambda_rel_error"])
        lines.append(
            f"{sol}: λ within 3 % of the generating value: {_yes(r['lambda_ok'])}"
            + (f" ({100 * lre:+.2f} %)" if math.isfinite(lre) else "")
            + f"; μ within 2σ: {_yes(r['mu_ok'])}" + _z_text(r, "mu")
            + f"; E within 2σ: {_yes(r['E_ok'])}" + _z_text(r, "E")
            + f"; VF-only λ larger than VF+ST λ: {_yes(r['vf_lambda_larger'])}"
            + (f" ({_v(float(r['lambda_vf']))} vs {_v(float(r['lambda']))} Pa·s/m)"
               if math.isfinite(float(r["lambda_vf"])) else ""))
    return lines


def table1_markdown(df, *, synthetic: bool = True, title: str = "Table I, replicated") -> str:
    """Markdown page: the table side by side with the paper and the generating values, the
    model comparison (AIC/BIC), the acceptance criteria and a plain-words reading."""
    from .fit import UNITS_NOTE

    lines = [f"# {title}", ""]
    if synthetic:
        lines += ["**The data are SYNTHETIC** (simulated with VF+ST at the paper's Table I "
                  "values and rendered as videos; see `data/README.md`). The 'generating' rows "
                  "are the truth the fit should recover; the 'paper' rows are Table I as "
                  "printed, read in SI units as explained below.", ""]
    lines += ["| solution | source | λ (Pa·s/m) | μ (Pa·s/m) | E (mN/m) | μ̂ | Ê | "
              "μ, paper label (mPa m s) | λ VF only (Pa·s/m) |",
              "|---|---|---|---|---|---|---|---|---|"]
    for sol, r in df.iterrows():
        lines.append(
            f"| {sol} | this fit ({r['model']}, {r['method']}) | "
            f"{_pm(r['lambda'], r['lambda_stderr'])} | {_pm(r['mu'], r['mu_stderr'])} | "
            f"{_pm(r['E'], r['E_stderr'], 1e3)} | {_pm(r['mu_hat'], r['mu_hat_stderr'])} | "
            f"{_pm(r['E_hat'], r['E_hat_stderr'])} | "
            f"{_pm(r['mu_paper_mPa_m_s'], r['mu_paper_mPa_m_s_stderr'])} | "
            f"{_pm(r['lambda_vf'], r['lambda_vf_stderr'])} |")
        if math.isfinite(float(r["gen_lambda"])):
            lines.append(
                f"| {sol} | generating (synthetic truth) | {_v(r['gen_lambda'])} | "
                f"{_v(r['gen_mu'])} | {_v(r['gen_E'], 1e3)} | {_v(r['gen_mu_hat'])} | "
                f"{_v(r['gen_E_hat'])} | {_v(r['gen_mu_paper_mPa_m_s'])} | — |")
        if math.isfinite(float(r["paper_lambda"])):
            lines.append(
                f"| {sol} | paper, Table I | {_v(r['paper_lambda'])} ± 0.02 | "
                f"{_v(r['paper_mu'])} | {_v(r['paper_E_label'])} ± 0.02 | "
                f"{_v(r['paper_mu_hat'])} | {_v(r['paper_E_hat'])} | "
                f"{_v(r['paper_mu_label'])} ± 0.02 | {_v(r['paper_lambda_vf'])} |")
    lines += ["", "## Model comparison (same data)", "",
              "| solution | λ VF+ST | λ VF only | √(reduced χ²) VF+ST | √(reduced χ²) VF | "
              "AIC VF+ST | AIC VF | BIC VF+ST | BIC VF |", "|---|---|---|---|---|---|---|---|---|"]

    def _sqrt(x):
        x = float(x)
        return math.sqrt(x) if math.isfinite(x) and x >= 0 else math.nan

    for sol, r in df.iterrows():
        lines.append(f"| {sol} | {_v(r['lambda'], digits=4)} | {_v(r['lambda_vf'], digits=4)} | "
                     f"{_v(_sqrt(r['redchi_vfst']), digits=3)} | "
                     f"{_v(_sqrt(r['redchi_vf']), digits=3)} | "
                     f"{_v(r['aic_vfst'], digits=6)} | {_v(r['aic_vf'], digits=6)} | "
                     f"{_v(r['bic_vfst'], digits=6)} | {_v(r['bic_vf'], digits=6)} |")
    lines += ["", "Lower AIC/BIC is better; a difference above ~10 is decisive. With uniform "
              "weights (the default) √(reduced χ²) is the RMS residual as a fraction of the final "
              "length; with `--weights errors`, in units of the stated errors.", ""]
    lines += _split_lines(df)
    if synthetic:
        lines += ["## Replication criteria", "",
                  "λ within 3 % of the generating value; μ and E within 2 reported standard "
                  "uncertainties of theirs (combined statistical and closure-test uncertainty "
                  "where the closure test ran); the VF-only λ larger than the VF+ST λ (as in "
                  "the paper).", ""]
        lines += [f"- {ln}" for ln in _criteria_lines(df)] + [""]
    lines += ["## How well each value is determined", ""]
    lines += [f"- {ln}" for ln in _words(df)]
    closure = any(_has_closure(r) for _, r in df.iterrows())
    lines += ["", "The paper quotes ±0.02 on every entry. The statistical errors are lmfit "
              "standard errors (covariance scaled by the reduced χ²), propagated with the "
              "correlations; they assume independent errors of equal size and do not contain "
              "stage one's systematic, time-correlated error, which where a parameter is fixed "
              "to a fraction of a per cent (BLG's Ê, both μ) is larger than they are. "
              + ("The closure test measures it on synthetic replicas of each run (it does not "
                 "cover a look the renderer cannot draw, nor model error). "
                 if closure else "These values carry statistical errors only (no closure "
                 "test). ")
              + "With synthetic data the error budget (below, when present) measures it "
              "against the truth.", "",
              "## Units", "", UNITS_NOTE, ""]
    return "\n".join(lines)


def _tex_pm(v: float, s: float, scale: float = 1.0) -> str:
    if not math.isfinite(v):
        return "--"
    if not math.isfinite(s):
        return f"${v * scale:.3g}$"
    return f"${v * scale:.3g} \\pm {s * scale:.2g}$"


def _tex_v(v: float, scale: float = 1.0) -> str:
    return f"${float(v) * scale:.3g}$" if math.isfinite(float(v)) else "--"


def table1_latex(df, *, synthetic: bool = True) -> str:
    """A LaTeX ``table`` in the paper's layout, with rows for this fit, the generating values
    (synthetic data) and the paper's Table I (its labels, as printed)."""
    cap = ("Drag coefficient $\\lambda$, surface drag $\\mu=\\hat\\mu\\lambda$ and Gibbs "
           "elasticity $E$ from a VF+ST fit" + (" of SYNTHETIC data" if synthetic else "")
           + ", beside the paper's Table~I. SI units: $\\lambda$, $\\mu$ in Pa\\,s/m, $E$ in "
           "mN/m; the paper's $\\mu$ label `mPa m s' is read as $\\hat\\mu\\lambda d_1$ in "
           "mPa\\,s. Uncertainties are one standard uncertainty (statistical and, where a "
           "closure test ran, its systematic part combined).")
    out = ["\\begin{table}", f"\\caption{{{cap}}}", "\\label{tab:table1-replicated}",
           "\\begin{tabular}{|l|l|c|c|c|c|c|}", "\\hline",
           " & & $\\lambda$ & $\\mu$ & $\\mu$ (paper label) & $E$ & $\\lambda_{VF}$ \\\\",
           " & & [Pa\\,s/m] & [Pa\\,s/m] & [mPa\\,m\\,s] & [mN/m] & [Pa\\,s/m] \\\\", "\\hline"]
    for sol, r in df.iterrows():
        out.append(f"{sol} & fit & {_tex_pm(r['lambda'], r['lambda_stderr'])} & "
                   f"{_tex_pm(r['mu'], r['mu_stderr'])} & "
                   f"{_tex_pm(r['mu_paper_mPa_m_s'], r['mu_paper_mPa_m_s_stderr'])} & "
                   f"{_tex_pm(r['E'], r['E_stderr'], 1e3)} & "
                   f"{_tex_pm(r['lambda_vf'], r['lambda_vf_stderr'])} \\\\")
        if math.isfinite(float(r["gen_lambda"])):
            out.append(f" & generating & {_tex_v(r['gen_lambda'])} & {_tex_v(r['gen_mu'])} & "
                       f"{_tex_v(r['gen_mu_paper_mPa_m_s'])} & {_tex_v(r['gen_E'], 1e3)} & -- "
                       "\\\\")
        if math.isfinite(float(r["paper_lambda"])):
            out.append(f" & paper & ${float(r['paper_lambda']):.3g} \\pm 0.02$ & "
                       f"{_tex_v(r['paper_mu'])} & ${float(r['paper_mu_label']):.3g} \\pm 0.02$ "
                       f"& ${float(r['paper_E_label']):.3g} \\pm 0.02$ & "
                       f"{_tex_v(r['paper_lambda_vf'])} \\\\")
        out.append("\\hline")
    out += ["\\end{tabular}", "\\end{table}", ""]
    return "\n".join(out)
