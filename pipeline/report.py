"""Fit reports: ``params.json``, ``report.html`` (self-contained), ``report.md``, PNG figures,
the fitted curve as CSV. Everything is written atomically (:func:`pipeline.atomic.atomic_dir`).

Figures are built with matplotlib's Agg backend inside the functions (never at import) and
returned as PNG bytes, so the HTML embeds them as base64 and opens offline.
"""

from __future__ import annotations

import base64
import html
import io
import json
import math
import os
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from .atomic import atomic_dir


def _fig_png(fig) -> bytes:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110, bbox_inches="tight")
    import matplotlib.pyplot as plt

    plt.close(fig)
    return buf.getvalue()


def _plt():
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    return plt


def fit_figure(result, comparisons: Sequence = ()) -> bytes:
    """Data and fitted curve (normalised l1 against t in s) with residuals below; PNG bytes.

    Successful single-run ``comparisons`` (other models) are drawn dashed."""
    plt = _plt()
    fig, (ax, axr) = plt.subplots(2, 1, figsize=(7, 6), sharex=True,
                                  gridspec_kw={"height_ratios": [3, 1]})
    data, curve = result.data, result.curve
    runs = sorted(data["run"].unique()) if "run" in data.columns else [None]
    for r in runs:
        d = data if r is None else data[data["run"] == r]
        c = curve if r is None else curve[curve["run"] == r]
        lab = "" if r is None else f" run {r}"
        ax.plot(d["t_s"], d["l1_norm"], ".", ms=3, alpha=0.6, label=f"data{lab}")
        ax.plot(c["t_s"], c["l1_norm"], "-", lw=1.5, label=f"{result.model} fit{lab}")
        axr.plot(d["t_s"], d["residual"], ".", ms=2)
    for c in comparisons:
        if c.success and len(c.curve) and "run" not in c.curve.columns:
            ax.plot(c.curve["t_s"], c.curve["l1_norm"], "--", lw=1.2,
                    label=f"{c.model} fit (AIC {c.aic:.4g})")
    ax.axhline(1.0, color="0.6", lw=0.8, ls=":")
    ax.set_ylabel("l1 / fitted final length")
    ax.set_title(f"{result.model} fit, method {result.method}"
                 + ("" if result.success else " (FAILED)"))
    ax.legend(fontsize=8)
    axr.axhline(0.0, color="0.3", lw=0.8)
    axr.set_xlabel("t since T1 (s)")
    axr.set_ylabel("residual")
    return _fig_png(fig)


def _plain_log_ticks(axis) -> None:
    """Log axis spanning less than a decade: a few plain-number ticks instead of 1.3x10^0."""
    from matplotlib.ticker import FormatStrFormatter, LogLocator, MaxNLocator, NullFormatter

    lo, hi = sorted(axis.get_view_interval())
    if lo > 0 and hi / lo < 10:
        axis.set_major_locator(MaxNLocator(5))
        axis.set_major_formatter(FormatStrFormatter("%.3g"))
        axis.set_minor_formatter(NullFormatter())
    else:
        axis.set_major_locator(LogLocator())


def region_figure(result) -> bytes | None:
    """The (mu_hat, E_hat) confidence region (68.3 / 95.4 / 99.7 %); a profile for one
    parameter; None without a region."""
    reg = result.region
    if reg is None:
        return None
    plt = _plt()
    fig, ax = plt.subplots(figsize=(6, 5))
    if len(reg.names) == 1:
        x = np.asarray(reg.axes[0])
        ax.plot(x, reg.dchi2, "o-")
        for lev, q in ((1.0, "68.3 %"), (4.0, "95.4 %")):
            ax.axhline(lev, ls="--", color="0.5")
            ax.text(x[0], lev, q, fontsize=8, va="bottom")
        ax.set_xscale("log")
        _plain_log_ticks(ax.xaxis)
        ax.set_xlabel(reg.names[0])
        ax.set_ylabel("profile Δχ² / redchi")
        ax.set_ylim(0, max(10.0, min(50.0, float(np.nanmax(reg.dchi2)))))
    else:
        X, Y = np.meshgrid(reg.axes[0], reg.axes[1])
        cs = ax.contourf(X, Y, reg.prob, levels=[0, 0.683, 0.954, 0.997, 1.0],
                         colors=["#2b6cb0", "#63b3ed", "#bee3f8", "white"])
        ax.contour(X, Y, reg.prob, levels=[0.683, 0.954, 0.997], colors="k", linewidths=0.7)
        ax.plot(*reg.best, "r*", ms=12, label="best fit")
        if (result.values is not None and all(n in result.values.index for n in reg.names)):
            sx = result.values.loc[reg.names[0], "stderr"]
            sy = result.values.loc[reg.names[1], "stderr"]
            if np.isfinite(sx) and np.isfinite(sy):
                ax.errorbar(*reg.best, xerr=sx, yerr=sy, color="r", lw=1, capsize=3,
                            label="±1 stderr (linear)")
        ax.set_xscale("log")
        ax.set_yscale("log")
        _plain_log_ticks(ax.xaxis)
        _plain_log_ticks(ax.yaxis)
        ax.set_xlabel(reg.names[0])
        ax.set_ylabel(reg.names[1])
        fig.colorbar(cs, ax=ax, label="confidence level")
        ax.legend(fontsize=8)
    ax.set_title("confidence region (profile likelihood)")
    return _fig_png(fig)


def _table_md(df, cols) -> str:
    head = "| name | " + " | ".join(cols) + " |"
    sep = "|" + "---|" * (len(cols) + 1)
    rows = [head, sep]
    for name, row in df.iterrows():
        cells = []
        for c in cols:
            v = row[c]
            if isinstance(v, (float, np.floating)):
                cells.append("nan" if not math.isfinite(v) else f"{v:.5g}")
            else:
                cells.append(str(v))
        rows.append(f"| {name} | " + " | ".join(cells) + " |")
    return "\n".join(rows)


def _md_to_html_table(md: str) -> str:
    lines = [ln for ln in md.splitlines() if ln.strip()]
    out = ["<table>"]
    for i, ln in enumerate(lines):
        if i == 1:
            continue
        cells = [c.strip() for c in ln.strip("|").split("|")]
        tag = "th" if i == 0 else "td"
        out.append("<tr>" + "".join(f"<{tag}>{html.escape(c)}</{tag}>" for c in cells)
                   + "</tr>")
    out.append("</table>")
    return "\n".join(out)


def _comparison_md(results: Sequence) -> str:
    lines = ["| model | method | success | lambda (Pa·s/m) | redchi | AIC | BIC |",
             "|---|---|---|---|---|---|---|"]
    for r in results:
        lam = (r.derived.loc["lambda", "value"] if r.derived is not None
               and "lambda" in r.derived.index else math.nan)
        lam_e = (r.derived.loc["lambda", "stderr"] if r.derived is not None
                 and "lambda" in r.derived.index else math.nan)
        lines.append(f"| {r.model} | {r.method} | {r.success} | {lam:.4g} ± {lam_e:.2g} | "
                     f"{r.redchi:.4g} | {r.aic:.5g} | {r.bic:.5g} |")
    return "\n".join(lines)


def _errors_md(result) -> list[str]:
    """What the error columns mean, and the closure test's record when there is one."""
    sysd = (result.inputs or {}).get("systematics")
    lines = ["`stderr` is statistical: lmfit's standard error from the scatter of the data "
             "about the model, assuming independent errors of equal size."]
    if not sysd:
        lines[0] += (" It does not include stage one's systematic or time-correlated errors; "
                     "for a video, `foamt1 run --closure N` measures them on synthetic "
                     "replicas of the run.")
        return [lines[0], ""]
    if not sysd.get("success"):
        return [lines[0], "", f"Closure test: **not available** — {sysd.get('message', '')}.",
                ""]
    st = sysd.get("settings", {})
    lines += ["",
              f"`sys_err` comes from a {sysd.get('message', 'closure test')}. Each replica "
              "is a SYNTHETIC video of this run (the fitted films, the run's camera "
              "homography, frame rate, frame count and codec, background and look measured "
              "on the run), analysed by the same stage one and fit; `sys_err` = "
              "sqrt(mean offset² + max(scatter² − stderr², 0)) over the replicas, "
              "`total_err` = hypot(stderr, sys_err). It does not cover a look the renderer "
              "cannot draw, nor model error.", ""]
    bias, spread = sysd.get("bias", {}), st.get("spread", {})
    rows = ["| quantity | fitted | replicas' mean offset | replicas' scatter |",
            "|---|---|---|---|"]

    def rel(x: float, ref: float, sign: str = "+") -> str:
        if x is None or not math.isfinite(x):
            return "n/a"
        return f"{x:{sign}.3g} ({100 * x / ref:{sign}.2f} %)" if ref else f"{x:{sign}.3g}"

    for k in ("lambda", "mu", "E", "mu_hat", "E_hat", "T_lambda_s"):
        if k in bias:
            tv = float(sysd.get("truth", {}).get(k, math.nan))
            rows.append(f"| {k} | {tv:.5g} | {rel(bias[k], tv)} | "
                        f"{rel(spread.get(k, math.nan), abs(tv), '')} |")
    return lines + rows + [""]


def build_markdown(result, *, title: str, figures: dict, comparisons: Sequence = (),
                   overlay: str | None = None) -> str:
    """The report as Markdown (figures referenced by file name)."""
    from .fit import UNITS_NOTE

    parts = [f"# {title}", ""]
    if not result.success:
        parts += ["**THE FIT FAILED — no result is reported.**", "", result.message, ""]
    parts += ["Status: " + ("converged" if result.success else "failed")
              + f" — model `{result.model}`, method `{result.method}`.", "",
              f"Message: {result.message}", ""]
    parts += ["## Reading", ""] + [f"- {n}" for n in result.notes] + [""]
    if result.success:
        closure = "sys_err" in result.values.columns
        extra = ["sys_err", "total_err"] if closure else []
        parts += ["## Parameters", "", _table_md(result.values, ["value", "stderr", *extra,
                                                                  "rel_stderr", "vary",
                                                                  "determination"]), ""]
        parts += ["## Derived (SI)", "", _table_md(result.derived, ["value", "stderr", *extra,
                                                                     "unit"]), ""]
        parts += _errors_md(result)
        parts += [f"Fit statistics: ndata = {result.ndata}, nvarys = {result.nvarys}, "
                  f"chi² = {result.chisqr:.5g}, reduced chi² = {result.redchi:.5g}, "
                  f"AIC = {result.aic:.5g}, BIC = {result.bic:.5g}, nfev = {result.nfev}.", ""]
    if comparisons:
        parts += ["## Model comparison (same data)", "",
                  _comparison_md([result, *comparisons]), "",
                  "Lower AIC/BIC is better; a difference above ~10 is decisive.", ""]
    for key, cap in (("fit", "Data and fitted curve, residuals below"),
                     ("region", "Confidence region of the shape parameters"),
                     ("overlay", "Extraction overlay")):
        if key in figures:
            parts += [f"## {cap}", "", f"![{cap}]({figures[key]})", ""]
    parts += ["## Units", "", UNITS_NOTE, ""]
    parts += ["## Inputs", "", "```json", json.dumps(result.to_params_json()["inputs"],
                                                     indent=1), "```", ""]
    parts += ["## lmfit-style report", "", "```", result.fit_report(), "```", ""]
    return "\n".join(parts)


def build_html(md: str, images: dict[str, bytes]) -> str:
    """A self-contained HTML page from the Markdown report (images embedded as base64)."""
    body = []
    in_code = False
    code: list[str] = []
    table: list[str] = []

    def flush_table():
        if table:
            body.append(_md_to_html_table("\n".join(table)))
            table.clear()

    for ln in md.splitlines():
        if ln.startswith("```"):
            if in_code:
                body.append("<pre>" + html.escape("\n".join(code)) + "</pre>")
                code = []
            in_code = not in_code
            continue
        if in_code:
            code.append(ln)
            continue
        if ln.startswith("|"):
            table.append(ln)
            continue
        flush_table()
        if ln.startswith("# "):
            body.append(f"<h1>{html.escape(ln[2:])}</h1>")
        elif ln.startswith("## "):
            body.append(f"<h2>{html.escape(ln[3:])}</h2>")
        elif ln.startswith("- "):
            body.append(f"<ul><li>{html.escape(ln[2:])}</li></ul>")
        elif ln.startswith("!["):
            name = ln[ln.index("(") + 1:ln.rindex(")")]
            if name in images:
                b64 = base64.b64encode(images[name]).decode("ascii")
                body.append(f'<img alt="{html.escape(name)}" '
                            f'src="data:image/png;base64,{b64}" style="max-width:100%">')
        elif ln.startswith("**"):
            body.append(f"<p><strong>{html.escape(ln.strip('*'))}</strong></p>")
        elif ln.strip():
            body.append(f"<p>{html.escape(ln)}</p>")
    flush_table()
    style = ("body{font-family:sans-serif;max-width:60em;margin:2em auto;line-height:1.4}"
             "table{border-collapse:collapse}td,th{border:1px solid #ccc;padding:2px 6px}"
             "pre{background:#f6f6f6;padding:0.5em;overflow-x:auto;font-size:85%}")
    first = next((ln[2:].strip() for ln in md.splitlines() if ln.startswith("# ")),
                 "foamt1 report")
    return ("<!DOCTYPE html>\n<html><head><meta charset=\"utf-8\">"
            f"<title>{html.escape(first)}</title>"
            f"<style>{style}</style></head><body>\n" + "\n".join(body) + "\n</body></html>\n")


def write_report(result, outdir: str | os.PathLike, *, overlay_png: str | os.PathLike |
                 None = None, title: str | None = None, comparisons: Sequence = ()) -> Path:
    """Write the full report of one fit into ``outdir`` (atomically replaced).

    Files: ``params.json``, ``report.html``, ``report.md``, ``fit_report.txt``, ``fit.png``,
    ``region.png`` (if a region exists), ``overlay.png`` (if given), ``fitted_curve.csv``
    (``t_s``, ``l1_norm``), ``data_fit.csv`` (``t_s``, ``l1_norm``, ``l1_fit_norm``,
    ``residual``), and ``params_<model>.json`` for each comparison fit.

    Parameters
    ----------
    result : FitResult
    outdir : path
    overlay_png : path, optional
        The extraction overlay image (video input).
    title : str, optional
    comparisons : sequence of FitResult
        Other fits of the same data (e.g. model ``vf``), tabulated with AIC/BIC.

    Returns
    -------
    Path
        ``outdir``.
    """
    outdir = Path(outdir)
    title = title or f"foamt1 fit report ({result.model}, {result.method})"
    images: dict[str, bytes] = {}
    figures: dict[str, str] = {}
    if result.success and len(result.data):
        images["fit.png"] = fit_figure(result, comparisons)
        figures["fit"] = "fit.png"
        reg = region_figure(result)
        if reg is not None:
            images["region.png"] = reg
            figures["region"] = "region.png"
    if overlay_png is not None and Path(overlay_png).is_file():
        images["overlay.png"] = Path(overlay_png).read_bytes()
        figures["overlay"] = "overlay.png"
    md = build_markdown(result, title=title, figures=figures, comparisons=comparisons)
    page = build_html(md, images)
    with atomic_dir(outdir) as tmp:
        (tmp / "params.json").write_text(json.dumps(result.to_params_json(), indent=2),
                                         encoding="utf-8")
        for c in comparisons:
            (tmp / f"params_{c.model}.json").write_text(
                json.dumps(c.to_params_json(), indent=2), encoding="utf-8")
        (tmp / "report.md").write_text(md, encoding="utf-8")
        (tmp / "report.html").write_text(page, encoding="utf-8")
        (tmp / "fit_report.txt").write_text(result.fit_report() + "\n", encoding="utf-8")
        for name, data in images.items():
            (tmp / name).write_bytes(data)
        result.curve.to_csv(tmp / "fitted_curve.csv", index=False)
        result.data.to_csv(tmp / "data_fit.csv", index=False)
    return outdir


