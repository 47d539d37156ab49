r"""The paper's simulation figures (Sections II-III), regenerated: data, claims, plots, index.

Every figure is named after its LaTeX label (``fig:r1`` -> ``fig_r1``) and produced by one
builder returning a :class:`FigureResult`: the data (CSV), the paper's claims about it, each
with the measurement that checks it and our verdict (computed from the data, never written by
hand), and a matplotlib Figure. :func:`write_figures` runs every builder, all simulations going
through :func:`pipeline.sweep.run_sweep` (so they are cached and can run on Dask), and writes
``<label>.png``, ``<label>.csv`` and ``index.html`` / ``index.md`` into the output directory in
one atomic step.

All data are **simulations** (dimensionless: lengths in d1, time in T_lambda, concentration in
Gamma_eq, tension in gamma_eq), not experiments.
"""

from __future__ import annotations

import html
import os
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from .sweep import DEFAULT_CACHE_DIR

#: Figure labels in the paper's order.
FIGURES = ("fig_diff1", "fig_U6_bis", "fig_U6", "fig_r1", "fig_r2", "fig_r3", "fig_E1")

AGREES, DISAGREES, PARTLY, UNTESTED = "agrees", "disagrees", "partly", "not tested"


@dataclass(frozen=True)
class FigureConfig:
    """Options shared by all figure builders.

    Parameters
    ----------
    quick : bool
        Small grids and coarser films (for tests and a fast look); the full set otherwise.
    model : str
        Model of the VF+ST figures (``fig_U6_bis``, ``fig_r1..3``, ``fig_E1``); ``fig_U6``
        always shows DS, ST, VF and VF+ST.
    seg_length : float or None
        Target segment length of the film models (d1); None: the quick/full default.
    cache_dir, client, n_workers, progress
        Passed to :func:`pipeline.sweep.run_sweep`.
    """

    quick: bool = False
    model: str = "vfst"
    seg_length: float | None = None
    cache_dir: str | os.PathLike | None = DEFAULT_CACHE_DIR
    client: Any = None
    n_workers: int | None = None
    progress: bool = True

    @property
    def h(self) -> float:
        """Segment length used (d1)."""
        if self.seg_length is not None:
            return float(self.seg_length)
        return 0.05 if self.quick else 0.02


@dataclass(frozen=True)
class Verdict:
    """One claim of the paper about a figure and what our data say.

    Attributes
    ----------
    claim : str
        The paper's words (quoted verbatim, with LaTeX math kept).
    check : str
        What we measured to test it.
    measured : str
        The numbers.
    status : str
        ``"agrees"``, ``"disagrees"``, ``"partly"`` or ``"not tested"`` (computed from the data).
    """

    claim: str
    check: str
    measured: str
    status: str


@dataclass(frozen=True)
class FigureResult:
    """Everything one figure produces.

    Attributes
    ----------
    name : str
        File stem (``"fig_r1"``).
    caption : str
        The paper's caption (quoted).
    data : pandas.DataFrame
        The plotted data, written as ``<name>.csv``.
    verdicts : tuple of Verdict
    figure : matplotlib.figure.Figure
    extra : dict of str -> pandas.DataFrame
        Further tables written as ``<name>_<key>.csv`` (e.g. one summary row per run).
    notes : str
        Model, parameters and caveats, shown in the index.
    """

    name: str
    caption: str
    data: Any
    verdicts: tuple
    figure: Any
    extra: dict = field(default_factory=dict)
    notes: str = ""


def _builders() -> dict[str, Callable[[FigureConfig], FigureResult]]:
    from . import figures_diff1, figures_sims

    return {
        "fig_diff1": figures_diff1.build,
        "fig_U6_bis": figures_sims.build_U6_bis,
        "fig_U6": figures_sims.build_U6,
        "fig_r1": figures_sims.build_r1,
        "fig_r2": figures_sims.build_r2,
        "fig_r3": figures_sims.build_r3,
        "fig_E1": figures_sims.build_E1,
    }


def build_figure(name: str, config: FigureConfig | None = None) -> FigureResult:
    """Compute one figure (data, verdicts, plot) without writing anything.

    Raises
    ------
    ValueError
        Unknown ``name`` (the known ones are :data:`FIGURES`).
    """
    builders = _builders()
    if name not in builders:
        raise ValueError(f"unknown figure {name!r}; known: {', '.join(FIGURES)}")
    return builders[name](config or FigureConfig())


def write_figures(out_dir: str | os.PathLike, config: FigureConfig | None = None, *,
                  names: tuple[str, ...] = FIGURES) -> list[FigureResult]:
    """Build the figures and write them, with ``index.html`` and ``index.md``, to ``out_dir``.

    The directory is replaced in one step (:func:`pipeline.atomic.atomic_dir`): a failure
    leaves the previous one untouched. A figure whose builder raises is not fatal: the index
    reports its error and the other figures are written.

    Returns
    -------
    list of FigureResult
        The figures that were built (failed ones are absent).
    """
    from .atomic import atomic_dir

    config = config or FigureConfig()
    for n in names:
        if n not in FIGURES:
            raise ValueError(f"unknown figure {n!r}; known: {', '.join(FIGURES)}")
    done: list[FigureResult] = []
    failed: dict[str, str] = {}
    with atomic_dir(out_dir) as tmp:
        for n in names:
            try:
                res = build_figure(n, config)
            except Exception as exc:  # one broken figure never kills the others
                failed[n] = f"{type(exc).__name__}: {exc}"
                continue
            res.figure.savefig(tmp / f"{n}.png", dpi=110)
            res.data.to_csv(tmp / f"{n}.csv", index=False)
            for key, table in res.extra.items():
                table.to_csv(tmp / f"{n}_{key}.csv", index=False)
            done.append(res)
        (tmp / "index.md").write_text(render_index_md(done, failed, config), encoding="utf-8")
        (tmp / "index.html").write_text(render_index_html(done, failed, config),
                                        encoding="utf-8")
    return done


# --------------------------------------------------------------------------------------------
# Index pages
# --------------------------------------------------------------------------------------------

_INTRO = ("Simulation figures of Zaccagnino, Audebert & Cox (Sections II-III), regenerated by "
          "`foamt1 figures`. All data are simulations (dimensionless: lengths in d1, time in "
          "T_lambda, concentration in Gamma_eq, tension in gamma_eq). Each claim quoted from "
          "the paper is checked on the figure's data; the verdict is computed, not written by "
          "hand.")


def _cfg_line(config: FigureConfig) -> str:
    from .sweepcache import code_version

    mode = "quick (reduced grids)" if config.quick else "full"
    return (f"Mode: {mode}; film models: segment length h = {config.h:g} d1; main model: "
            f"{config.model}; simulator code version {code_version()} (hash of simulator/*.py).")


def render_index_md(results: list[FigureResult], failed: dict[str, str],
                    config: FigureConfig) -> str:
    """The Markdown index: each figure beside the paper's claims and our verdicts."""
    out = ["# Paper figures, regenerated", "", _INTRO, "", _cfg_line(config), ""]
    out += ["| figure | claims | agree | disagree | partly | not tested |",
            "| --- | --- | --- | --- | --- | --- |"]
    for r in results:
        c = [v.status for v in r.verdicts]
        out.append(f"| [{r.name}](#{r.name.lower()}) | {len(c)} | {c.count(AGREES)} | "
                   f"{c.count(DISAGREES)} | {c.count(PARTLY)} | {c.count(UNTESTED)} |")
    for n, err in failed.items():
        out.append(f"| {n} | build failed: {err} | | | | |")
    for r in results:
        out += ["", f"## {r.name}", "", f"![{r.name}]({r.name}.png)", "",
                f"*Paper's caption:* \"{r.caption}\"", "",
                f"Data: [{r.name}.csv]({r.name}.csv)"
                + "".join(f", [{r.name}_{k}.csv]({r.name}_{k}.csv)" for k in r.extra), ""]
        if r.notes:
            out += [r.notes, ""]
        out += ["| paper's claim | our check | measured | verdict |", "| --- | --- | --- | --- |"]
        for v in r.verdicts:
            cells = [v.claim, v.check, v.measured, f"**{v.status}**"]
            out.append("| " + " | ".join(s.replace("|", "\\|").replace("\n", " ")
                                         for s in cells) + " |")
    for n, err in failed.items():
        out += ["", f"## {n}", "", f"Not built: `{err}`"]
    return "\n".join(out) + "\n"


def render_index_html(results: list[FigureResult], failed: dict[str, str],
                      config: FigureConfig) -> str:
    """The HTML index (self-contained apart from the PNGs beside it)."""
    e = html.escape
    colour = {AGREES: "#1a7f37", DISAGREES: "#cf222e", PARTLY: "#9a6700", UNTESTED: "#57606a"}
    parts = ["<!doctype html><html><head><meta charset='utf-8'>",
             "<title>foamt1: paper figures</title><style>",
             "body{font-family:sans-serif;max-width:1100px;margin:auto;padding:1em}",
             ".fig{display:flex;gap:1.5em;align-items:flex-start;border-top:1px solid #ccc;"
             "padding-top:1em}.fig img{max-width:520px}table{border-collapse:collapse}",
             "td,th{border:1px solid #ddd;padding:4px;vertical-align:top;font-size:90%}",
             "</style></head><body>", "<h1>Paper figures, regenerated</h1>",
             f"<p>{e(_INTRO)}</p><p>{e(_cfg_line(config))}</p>"]
    for r in results:
        parts.append(f"<div class='fig' id='{e(r.name)}'><div><h2>{e(r.name)}</h2>"
                     f"<img src='{e(r.name)}.png' alt='{e(r.name)}'>"
                     f"<p><i>Paper's caption:</i> &ldquo;{e(r.caption)}&rdquo;</p>"
                     f"<p>Data: <a href='{e(r.name)}.csv'>{e(r.name)}.csv</a>"
                     + "".join(f", <a href='{e(r.name)}_{e(k)}.csv'>{e(r.name)}_{e(k)}.csv</a>"
                               for k in r.extra)
                     + f"</p><p>{e(r.notes)}</p></div><div><table><tr><th>paper's claim</th>"
                     "<th>our check</th><th>measured</th><th>verdict</th></tr>")
        for v in r.verdicts:
            parts.append(f"<tr><td>&ldquo;{e(v.claim)}&rdquo;</td><td>{e(v.check)}</td>"
                         f"<td>{e(v.measured)}</td><td style='color:{colour[v.status]}'>"
                         f"<b>{e(v.status)}</b></td></tr>")
        parts.append("</table></div></div>")
    for n, err in failed.items():
        parts.append(f"<div class='fig'><h2>{e(n)}</h2><p>Not built: <code>{e(err)}</code>"
                     "</p></div>")
    parts.append("</body></html>")
    return "\n".join(parts) + "\n"


def status_of(ok: bool) -> str:
    """``"agrees"`` if ``ok`` else ``"disagrees"``."""
    return AGREES if ok else DISAGREES

