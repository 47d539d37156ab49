r"""Builders of the device-simulation figures: ``fig_U6_bis``, ``fig_U6``, ``fig_r1``,
``fig_r2``, ``fig_r3``, ``fig_E1`` (see :mod:`pipeline.figures`).

All simulations go through :func:`pipeline.sweep.run_sweep`. Verdicts are computed from the
figure's data. Everything is dimensionless (d1, T_lambda, Gamma_eq, gamma_eq).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from .figures import (
    AGREES,
    DISAGREES,
    PARTLY,
    UNTESTED,
    FigureConfig,
    FigureResult,
    Verdict,
    status_of,
)

#: History columns kept in the figures' CSVs (resampled, see :func:`resample`).
CURVE_COLUMNS = ("l1", "l2", "alpha_deg", "Gamma1_mean", "gamma1_mean", "Gamma2_mean",
                 "gamma2_mean", "Gamma1_vertex", "gamma1_vertex", "Gamma2_vertex",
                 "gamma2_vertex", "N_total")

SUMMARY_OUTPUTS = ("t80", "t99", "l1_final", "alpha_final", "Gamma1_final", "gamma1_final",
                   "Gamma2_final", "gamma2_final", "t_final", "N_drift", "reached_equilibrium")


def mu_axis(cfg: FigureConfig) -> list[float]:
    """The mu_hat values of fig_r1/fig_r2/fig_E1 (paper: 0.1 to 1)."""
    return [0.1, 0.5, 1.0] if cfg.quick else [0.1, 0.25, 0.5, 0.75, 1.0]


def E_axis(cfg: FigureConfig) -> list[float]:
    """The E_hat values of fig_r3/fig_E1 (paper: 0.1 to 2)."""
    return [0.1, 1.0, 2.0] if cfg.quick else [0.1, 0.5, 1.0, 1.5, 2.0]


# --------------------------------------------------------------------------------------------
# Running and tabulating
# --------------------------------------------------------------------------------------------

def run_points(points: list[dict], cfg: FigureConfig, *, model: str | None = None,
               options: dict | None = None):
    """:func:`pipeline.sweep.run_sweep` with the figures' settings; keeps full results and
    adds ``L_total_0``, ``L_total_final`` (sum of all film arc lengths, d1) per row."""
    import simulator

    from .sweep import run_sweep

    df = run_sweep(points, model=model or cfg.model,
                   base_params=simulator.Params(seg_length=cfg.h),
                   geometry=simulator.Geometry(), outputs=SUMMARY_OUTPUTS,
                   options=options or {}, cache_dir=cfg.cache_dir, client=cfg.client,
                   n_workers=cfg.n_workers, progress=cfg.progress, keep_results=True)
    df["L_total_0"] = [total_length(r, 0) if r is not None else math.nan for r in df.result]
    df["L_total_final"] = [total_length(r, -1) if r is not None else math.nan
                           for r in df.result]
    return df


def total_length(result, which: int) -> float:
    """Total arc length of all films in snapshot ``which`` (0: initial straight device is
    rebuilt from the geometry if no snapshot at t = 0 exists), units of d1."""
    if which == 0:
        g = result.geometry
        v = g.initial_vertices()
        p = g.pins
        return float(np.linalg.norm(v[1] - v[0]) + sum(
            np.linalg.norm(p[i] - v[0 if i < 2 else 1]) for i in range(4)))
    snap = result.snapshots[which]
    return float(sum(np.sum(np.linalg.norm(np.diff(f, axis=0), axis=1)) for f in snap.films))


def resample(result, n: int = 300) -> dict[str, np.ndarray]:
    """At most ``n`` of the recorded steps (no interpolation: every row is a state of the run),
    chosen nearest to a time grid that is half uniform, half geometric in t (to keep the fast
    early rise), always including the first and last step."""
    t = np.asarray(result.columns["t"], dtype=float)
    tf = t[-1]
    grid = np.linspace(t[0], tf, n // 2)
    if tf > 0:
        first = t[1] if len(t) > 1 and t[1] > 0 else tf * 1e-4
        grid = np.concatenate([grid, np.geomspace(max(first, tf * 1e-5), tf, n - n // 2)])
    idx = np.clip(np.searchsorted(t, grid), 0, len(t) - 1)
    idx = np.unique(np.concatenate([idx, [0, len(t) - 1]]))
    out = {"t": t[idx]}
    for c in CURVE_COLUMNS:
        if c in result.columns:
            out[c] = np.asarray(result.columns[c], dtype=float)[idx]
    return out


def curves(df, label_cols: tuple[str, ...]):
    """Long table of resampled histories, one block per successful row of ``df``."""
    import pandas as pd

    blocks = []
    for _, row in df.iterrows():
        if row.result is None:
            continue
        block = pd.DataFrame(resample(row.result))
        for c in reversed(label_cols):
            block.insert(0, c, row[c])
        block.insert(0, "model", row.model)
        blocks.append(block)
    return pd.concat(blocks, ignore_index=True) if blocks else pd.DataFrame()


def summary(df, label_cols: tuple[str, ...]):
    """One row per run: labels, scalar outputs, totals, success and error (no result objects)."""
    cols = ["model", *label_cols, *SUMMARY_OUTPUTS, "L_total_0", "L_total_final", "success",
            "error"]
    return df[[c for c in cols if c in df.columns]].copy()


def _fmt(values, digits: int = 4) -> str:
    return ", ".join(f"{v:.{digits}g}" for v in values)


def _increasing(x) -> bool:
    x = np.asarray(x, dtype=float)
    return bool(np.all(np.isfinite(x)) and np.all(np.diff(x) > 0))


def _failed_verdicts(df, claims: list[str]) -> list[Verdict]:
    bad = df[~df.success]
    msg = "; ".join(sorted(set(bad.error.astype(str))))[:300]
    return [Verdict(c, "runs failed", msg, UNTESTED) for c in claims]


def sagitta(poly: np.ndarray) -> float:
    """Largest distance of a polyline's points from the chord joining its ends (d1)."""
    a, b = poly[0], poly[-1]
    d = b - a
    n = np.hypot(*d)
    if n == 0:
        return 0.0
    return float(np.max(np.abs(d[0] * (poly[:, 1] - a[1]) - d[1] * (poly[:, 0] - a[0])) / n))


def _new_figure(nrows: int = 1, ncols: int = 1, size=(6.4, 4.2)):
    from matplotlib.figure import Figure

    fig = Figure(figsize=size, layout="constrained")
    axes = fig.subplots(nrows, ncols, squeeze=False)
    return fig, axes


# --------------------------------------------------------------------------------------------
# fig:r1, fig:r2, fig:r3 -- three panels of time series
# --------------------------------------------------------------------------------------------

def _three_panels(curv, key: str, title: str, *, xmax: float | None = None,
                  logx: bool = False):
    fig, axes = _new_figure(3, 1, size=(6.0, 9.0))
    (a,), (b,), (c,) = axes
    values = sorted(curv[key].unique()) if len(curv) else []
    colours = {v: f"C{i}" for i, v in enumerate(values)}
    ins_b = b.inset_axes([0.58, 0.45, 0.38, 0.45])
    ins_c = c.inset_axes([0.58, 0.08, 0.38, 0.45])
    for v in values:
        d = curv[curv[key] == v]
        col, lab = colours[v], f"{key.replace('_hat', '')} = {v:g}"
        a.plot(d.t, d.l1, "-", color=col, label=lab)
        a.plot(d.t, d.l2, "--", color=col)
        b.plot(d.t, d.Gamma1_mean, "-", color=col, label=lab)
        b.plot(d.t, d.Gamma2_mean, "--", color=col)
        c.plot(d.t, d.gamma1_mean, "-", color=col, label=lab)
        c.plot(d.t, d.gamma2_mean, "--", color=col)
        ins_b.plot(d.t, d.Gamma1_vertex, "-", color=col, lw=0.8)
        ins_b.plot(d.t, d.Gamma2_vertex, "--", color=col, lw=0.8)
        ins_c.plot(d.t, d.gamma1_vertex, "-", color=col, lw=0.8)
        ins_c.plot(d.t, d.gamma2_vertex, "--", color=col, lw=0.8)
    a.set_ylabel("film length (d1)")
    b.set_ylabel(r"mean $\Gamma$ ($\Gamma_{eq}$)")
    c.set_ylabel(r"mean $\gamma$ ($\gamma_{eq}$)")
    ins_b.set_title(r"vertex segments $\Gamma_{i_0}$", fontsize=7)
    ins_c.set_title(r"vertex segments $\gamma_{i_0}$", fontsize=7)
    for ax in (ins_b, ins_c):
        ax.tick_params(labelsize=6)
    for ax in (a, b, c, ins_b, ins_c):
        if logx:
            ax.set_xscale("log")
        elif xmax is not None and math.isfinite(xmax) and xmax > 0:
            ax.set_xlim(0, xmax)
    for ax in (a, b, c):
        ax.set_xlabel(r"t ($T_\lambda$)")
    a.set_title(f"{title}\n(solid: $l_1$, dashed: $l_2$; simulation)", fontsize=9)
    a.legend(fontsize=7, loc="center right")
    return fig


def _r_points(cfg: FigureConfig, which: str) -> tuple[list[dict], str]:
    if which == "r1":
        return [{"mu_hat": m, "E_hat": 1.0, "Dm_hat": 0.0} for m in mu_axis(cfg)], "mu_hat"
    if which == "r2":
        return [{"mu_hat": m, "E_hat": 1.0} for m in mu_axis(cfg)], "mu_hat"
    return [{"mu_hat": 1.0, "E_hat": e} for e in E_axis(cfg)], "E_hat"


def build_r1(cfg: FigureConfig) -> FigureResult:
    """fig:r1 -- VF+ST, E_hat = 1, mu_hat from 0.1 to 1, no transfer across the vertex."""
    points, key = _r_points(cfg, "r1")
    df = run_points(points, cfg)
    labels = ("mu_hat", "E_hat", "Dm_hat")
    curv = curves(df, labels)
    verdicts = verdicts_r1(summary(df, labels), curv)
    if len(curv):
        curv_plot = curv[curv.t > 0]
    else:
        curv_plot = curv
    fig = _three_panels(curv_plot, key, rf"{cfg.model.upper()}: $\hat E$ = 1, $\hat D_m$ = 0 "
                        "(log time axis)", logx=True)
    return FigureResult(
        name="fig_r1",
        caption=r"ST+VF model results for different $\hat{\mu}$, with $\hat E = 1$ and $D_m = 0$,"
        r" for the stretching film $l_1$ (solid lines) and the shrinking film $l_2$ (dashed "
        r"lines). (a) Variation of film lengths. (b) Variation of average surfactant "
        r"concentration $\Gamma_i$. (c) Variation of average surface tension $\gamma_i$. In (b) "
        r"and (c) the insets show the same data for the segments which meet at the vertex, "
        r"$\Gamma_{i_0}$ and $\gamma_{i_0}$.",
        data=curv, verdicts=tuple(verdicts), figure=fig,
        extra={"summary": summary(df, labels)},
        notes=f"Model {cfg.model}, E_hat = 1, Dm_hat = 0 (decoupled), mu_hat = "
        f"{_fmt(mu_axis(cfg))}, symmetric device w = sqrt(3), l0 = 0.05, h = {cfg.h:g}.")


def verdicts_r1(summ, curv) -> list[Verdict]:
    claims = [
        r"Due to the condition $\hat D_m=0$, suppressing surfactant transfer across the vertex, "
        r"the relaxation of the film stops when the angles between the films are still far "
        r"from $2\pi/3$",
        r"the surfactant concentration on the stretching film $l_1$ decreases while the "
        r"concentration on the shrinking film $l_2$ increases",
        r"$\gamma$ increases on the stretching film $l_1$ and decreases on the shrinking film "
        r"$l_2$",
        r"The concentration $\Gamma_{2_0}$  increases, due to the reduction of the film length, "
        r"and then decreases as a consequence of the homogenisation of segment lengths within "
        r"the same film.",
        r"increasing the value of $ \hat{\mu} $ slows down the relaxation, reducing the "
        r"variation in film lengths",
        r"Fig.~\ref{r1a} shows the remarkable lack of stretch of both films.",
    ]
    if not summ.success.all():
        return _failed_verdicts(summ, claims)
    s = summ.sort_values("mu_hat")
    out = []
    dev = (s.alpha_final - 60.0).abs()
    out.append(Verdict(claims[0], "final angle alpha (deg; 60 = Plateau) for each mu_hat",
                       f"alpha_final = {_fmt(s.alpha_final)}",
                       status_of(bool((dev > 5).all()))))
    ok = bool((s.Gamma1_final < 1).all() and (s.Gamma2_final > 1).all())
    out.append(Verdict(claims[1], "final mean Gamma on l1 (< 1?) and l2 (> 1?)",
                       f"Gamma1 = {_fmt(s.Gamma1_final)}; Gamma2 = {_fmt(s.Gamma2_final)}",
                       status_of(ok)))
    ok = bool((s.gamma1_final > 1).all() and (s.gamma2_final < 1).all())
    out.append(Verdict(claims[2], "final mean gamma on l1 (> 1?) and l2 (< 1?)",
                       f"gamma1 = {_fmt(s.gamma1_final)}; gamma2 = {_fmt(s.gamma2_final)}",
                       status_of(ok)))
    rises = []
    for m in s.mu_hat:
        g = curv[curv.mu_hat == m].Gamma2_vertex.to_numpy()
        peak = g.max()
        rises.append((peak - g[0], peak - g[-1]))
    ok = all(r > 1e-4 and f > 1e-4 for r, f in rises)
    out.append(Verdict(claims[3], "Gamma of the l2 segment at the vertex: rise from t = 0 to "
                       "its peak, and fall from the peak to the end",
                       "rise/fall = " + ", ".join(f"{r:.3g}/{f:.3g}" for r, f in rises),
                       status_of(ok)))
    slower = _increasing(s.t80)
    growth = s.l1_final.to_numpy() - _l0()
    # "reducing the variation": a decrease by more than 0.1 % between successive mu_hat
    less = bool(np.all(np.diff(growth) < -1e-3 * np.abs(growth[:-1])))
    st = AGREES if slower and less else (PARTLY if slower or less else DISAGREES)
    out.append(Verdict(claims[4], "t80 increasing with mu_hat; final growth l1_final - l0 "
                       "decreasing with mu_hat",
                       f"t80 = {_fmt(s.t80)}; l1_final - l0 = {_fmt(growth)}", st))
    import simulator

    plateau = simulator.Geometry().l1_equilibrium_estimate() - _l0()
    frac = growth / plateau
    out.append(Verdict(claims[5], "growth of l1 as a fraction of its growth to Plateau's "
                       "equilibrium, (l1_final - l0) / (l1_Plateau - l0); agrees below 0.2",
                       f"{_fmt(frac, 3)}", status_of(bool(np.all(frac < 0.2)))))
    return out


def build_r2(cfg: FigureConfig) -> FigureResult:
    """fig:r2 -- as fig:r1 with transfer across the vertex, Dm_hat = 1/mu_hat."""
    points, key = _r_points(cfg, "r2")
    df = run_points(points, cfg)
    labels = ("mu_hat", "E_hat")
    curv = curves(df, labels)
    summ = summary(df, labels)
    fig = _three_panels(curv, key, rf"{cfg.model.upper()}: $\hat E$ = 1, "
                        r"$\hat D_m = 1/\hat\mu$", xmax=2.0 * float(summ.t99.max()))
    return FigureResult(
        name="fig_r2",
        caption=r"ST+VF model results with surfactant transfer across the vertex, with "
        r"coefficient $\hat{D}_m  = 1 / \hat{\mu} $. Notation and other simulation details as "
        r"for Fig.~\ref{fig:r1}.",
        data=curv, verdicts=tuple(verdicts_r2(summ, curv)), figure=fig, extra={"summary": summ},
        notes=f"Model {cfg.model}, E_hat = 1, Dm_hat = 1/mu_hat, mu_hat = {_fmt(mu_axis(cfg))}, "
        f"h = {cfg.h:g}.")


def verdicts_r2(summ, curv) -> list[Verdict]:
    claims = [
        r"To allow full relaxation to an equilibrium that obeys Plateau's rules we now relax "
        r"this condition, and introduce surfactant transfer across the vertex.",
        r"Increasing $\hat{\mu}$ again decreases the rate of the length variation",
        r"the initial trend is that the surfactant concentration on the newly-created film "
        r"$ l_1 $ decreases as a consequence of it stretching. But this trend is soon reversed "
        r"because of surfactant transfer, across the vertex, from the shrinking film",
        r"the total length at the final time is less than the total initial length. The final "
        r"value of the surfactant concentration is therefore higher than the initial (unit) "
        r"value",
        r"the final equilibrium is reached more quickly at low  $\hat{\mu}$",
    ]
    if not summ.success.all():
        return _failed_verdicts(summ, claims)
    s = summ.sort_values("mu_hat")
    out = []
    dev = (s.alpha_final - 60.0).abs()
    out.append(Verdict(claims[0], "final angle alpha (deg) within 1 deg of 60",
                       f"alpha_final = {_fmt(s.alpha_final, 5)}",
                       status_of(bool((dev < 1).all()))))
    out.append(Verdict(claims[1], "t80 increasing with mu_hat", f"t80 = {_fmt(s.t80)}",
                       status_of(_increasing(s.t80))))
    dips = []
    for m in s.mu_hat:
        g = curv[curv.mu_hat == m].Gamma1_mean.to_numpy()
        dips.append((g.min(), g[-1]))
    ok = all(lo < 1 - 1e-3 and end > lo + 1e-3 for lo, end in dips)
    out.append(Verdict(claims[2], "mean Gamma on l1: minimum below 1, then rising to its "
                       "final value", "min/final = " + ", ".join(f"{a:.4g}/{b:.4g}"
                                                                for a, b in dips),
                       status_of(ok)))
    shorter = bool((s.L_total_final < s.L_total_0).all())
    above = bool((s.Gamma1_final > 1).all() and (s.Gamma2_final > 1).all())
    equal = float((s.Gamma1_final - s.Gamma2_final).abs().max())
    pred = s.L_total_0 / s.L_total_final  # molecules are conserved: Gamma_f = N/L_f = L_0/L_f
    err = float((s.Gamma1_final - pred).abs().max())
    out.append(Verdict(claims[3], "L_total(final) < L_total(0); final Gamma > 1 and equal on "
                       "l1 and l2; conservation predicts Gamma_f = L_total(0)/L_total(final)",
                       f"L_total: {_fmt(s.L_total_0)} -> {_fmt(s.L_total_final)}; Gamma1_f = "
                       f"{_fmt(s.Gamma1_final, 5)}; max |Gamma1_f - Gamma2_f| = {equal:.2g}; "
                       f"max |Gamma1_f - L0/Lf| = {err:.2g}",
                       status_of(shorter and above and equal < 1e-3)))
    out.append(Verdict(claims[4], "t99 (time to 99 % of the final l1) increasing with mu_hat",
                       f"t99 = {_fmt(s.t99)}", status_of(_increasing(s.t99))))
    return out


def build_r3(cfg: FigureConfig) -> FigureResult:
    """fig:r3 -- E_hat from 0.1 to 2 at mu_hat = Dm_hat = 1."""
    points, key = _r_points(cfg, "r3")
    df = run_points(points, cfg)
    labels = ("mu_hat", "E_hat")
    curv = curves(df, labels)
    summ = summary(df, labels)
    fig = _three_panels(curv, key, rf"{cfg.model.upper()}: $\hat\mu = \hat D_m$ = 1",
                        xmax=2.0 * float(summ.t99.max()))
    return FigureResult(
        name="fig_r3",
        caption=r"ST+VF model results with varying elasticity $\hat{E}$. Here $\hat{\mu} = "
        r"\hat{D}_m = 1$. Notation and other simulation details as for Fig.~\ref{fig:r1}.",
        data=curv, verdicts=tuple(verdicts_r3(summ, curv)), figure=fig, extra={"summary": summ},
        notes=f"Model {cfg.model}, mu_hat = Dm_hat = 1, E_hat = {_fmt(E_axis(cfg))}, "
        f"h = {cfg.h:g}.")


def verdicts_r3(summ, curv) -> list[Verdict]:
    claims = [
        r"With larger values of $\hat{E}$, the surface tensions acting at the vertex are "
        r"weaker, and therefore the film takes longer to reach its final length",
        r"The initial concentration on each film is one, but now the initial surface tension "
        r"depends on $\hat{E}$ according to the Langmuir equation of state",
        r"the final value of surface tension, while equal on the two films, also depends on "
        r"$\hat{E}$",
        r"the surface tension $\gamma_i$ at equilibrium is inversely proportional to $\hat E$",
    ]
    if not summ.success.all():
        return _failed_verdicts(summ, claims)
    s = summ.sort_values("E_hat")
    a80, a99 = _increasing(s.t80), _increasing(s.t99)
    st = AGREES if a80 and a99 else (PARTLY if a80 or a99 else DISAGREES)
    out = [Verdict(claims[0], "t80 and t99 (times to 80 % and 99 % of the final l1) "
                   "increasing with E_hat", f"t80 = {_fmt(s.t80)}; t99 = {_fmt(s.t99)}", st)]
    g0 = np.array([curv[curv.E_hat == e].gamma1_mean.iloc[0] for e in s.E_hat])
    spread = float(np.ptp(g0))
    out.append(Verdict(claims[1], "mean gamma on l1 at t = 0 for each E_hat (Langmuir: "
                       "gamma = 1 - E ln Gamma = 1 at Gamma = 1, whatever E)",
                       f"gamma(t=0) = {_fmt(g0, 6)} (spread {spread:.2g})",
                       status_of(spread > 1e-6)))
    diff = float((s.gamma1_final - s.gamma2_final).abs().max())
    rng = float(np.ptp(s.gamma1_final))
    out.append(Verdict(claims[2], "max |gamma1_f - gamma2_f| small; gamma_f varies with E_hat",
                       f"max |gamma1_f - gamma2_f| = {diff:.2g}; gamma_f = "
                       f"{_fmt(s.gamma1_final, 5)}",
                       status_of(diff < 1e-3 and rng > 1e-3)))
    prod = s.gamma1_final * s.E_hat
    ratio = float(prod.max() / prod.min())
    pred = 1 - s.E_hat * np.log(s.L_total_0 / s.L_total_final)
    err = float((s.gamma1_final - pred).abs().max())
    out.append(Verdict(claims[3], "is gamma_f * E_hat constant? Compare with conservation of "
                       "molecules + Langmuir: gamma_f = 1 - E_hat ln(L_total(0)/L_total(final))",
                       f"gamma_f * E_hat = {_fmt(prod)} (max/min = {ratio:.3g}); "
                       f"max |gamma_f - (1 - E ln(L0/Lf))| = {err:.2g}",
                       status_of(ratio < 1.1)))
    return out


# --------------------------------------------------------------------------------------------
# fig:E1 -- t80 over the (E_hat, mu_hat) plane
# --------------------------------------------------------------------------------------------

def build_E1(cfg: FigureConfig) -> FigureResult:
    """fig:E1 -- time to 80 % of the final l1 over (E_hat, mu_hat), Dm_hat = 1/mu_hat."""
    from .sweep import grid

    df = run_points(grid(E_hat=E_axis(cfg), mu_hat=mu_axis(cfg)), cfg)
    data = summary(df, ("E_hat", "mu_hat"))
    fig, axes = _new_figure(1, 2, size=(10.0, 4.0))
    a, b = axes[0]
    for i, e in enumerate(sorted(data.E_hat.unique())):
        d = data[data.E_hat == e].sort_values("mu_hat")
        a.plot(d.mu_hat, d.t80, "o-", color=f"C{i}", label=rf"$\hat E$ = {e:g}")
    a.set_xlabel(r"$\hat\mu$")
    a.set_ylabel(r"$t_{80}$ ($T_\lambda$)")
    a.legend(fontsize=7)
    a.set_title(f"{cfg.model.upper()} (simulation)", fontsize=9)
    piv = data.pivot(index="E_hat", columns="mu_hat", values="t80")
    im = b.pcolormesh(piv.columns.to_numpy(), piv.index.to_numpy(), piv.to_numpy(),
                      shading="nearest")
    b.set_xlabel(r"$\hat\mu$")
    b.set_ylabel(r"$\hat E$")
    fig.colorbar(im, ax=b, label=r"$t_{80}$ ($T_\lambda$)")
    return FigureResult(
        name="fig_E1",
        caption=r"Variation of the time to reach $80 \%$ of the final length for the "
        r"newly-created film $l_1$, as a function of $\hat E$ and $\hat{\mu}$.",
        data=data, verdicts=tuple(verdicts_E1(data)), figure=fig,
        notes=f"Model {cfg.model}, Dm_hat = 1/mu_hat, E_hat = {_fmt(E_axis(cfg))}, mu_hat = "
        f"{_fmt(mu_axis(cfg))}, h = {cfg.h:g}.")


def linear_fit(x, y) -> tuple[float, float, float]:
    """Least-squares line through (x, y): (slope, intercept, R^2)."""
    x, y = np.asarray(x, float), np.asarray(y, float)
    A = np.vstack([x, np.ones_like(x)]).T
    (k, c), *_ = np.linalg.lstsq(A, y, rcond=None)
    ss = float(np.sum((y - y.mean()) ** 2))
    r2 = 1.0 - float(np.sum((y - (k * x + c)) ** 2)) / ss if ss > 0 else 1.0
    return float(k), float(c), r2


def verdicts_E1(data) -> list[Verdict]:
    claims = [
        r"increasing either the viscous effects ($\hat{\mu}$) or the surface elasticity "
        r"($\hat E$) results in an increase in the time required for the film to relax to "
        r"equilibrium",
        r"For each value of $\hat E$, this relaxation time increases linearly with $\hat{\mu}$.",
    ]
    if not data.success.all():
        return _failed_verdicts(data, claims)
    piv = data.pivot(index="E_hat", columns="mu_hat", values="t80")
    t = piv.to_numpy()
    along_mu = bool(np.all(np.diff(t, axis=1) > 0))
    along_E = bool(np.all(np.diff(t, axis=0) > 0))
    st = AGREES if along_mu and along_E else (PARTLY if along_mu or along_E else DISAGREES)
    t99 = data.pivot(index="E_hat", columns="mu_hat", values="t99").to_numpy()
    mu99 = bool(np.all(np.diff(t99, axis=1) > 0))
    E99 = bool(np.all(np.diff(t99, axis=0) > 0))
    out = [Verdict(claims[0], "t80 (the figure's measure) increasing along every row (mu_hat) "
                   "and column (E_hat) of the grid; t99 reported for comparison",
                   f"t80 increasing in mu_hat: {along_mu}, in E_hat: {along_E}; t99 increasing "
                   f"in mu_hat: {mu99}, in E_hat: {E99}", st)]
    fits = [linear_fit(piv.columns.to_numpy(), row) for row in t]
    r2 = min(f[2] for f in fits)
    st = AGREES if r2 > 0.99 else (PARTLY if r2 > 0.95 else DISAGREES)
    desc = "; ".join(f"E={e:g}: slope {k:.3g}, intercept {c:.3g}, R2 {q:.4f}"
                     for e, (k, c, q) in zip(piv.index, fits, strict=True))
    out.append(Verdict(claims[1], "straight-line fit of t80 against mu_hat for each E_hat "
                       "(agrees if every R^2 > 0.99)", desc, st))
    return out


# --------------------------------------------------------------------------------------------
# fig:U6 -- l1(t) for DS (E = 0, 1), ST, VF, VF+ST
# --------------------------------------------------------------------------------------------

U6_RUNS = (("DS, E=0", "ds", 0.0), ("DS, E=1", "ds", 1.0), ("ST", "st", 1.0),
           ("VF", "vf", 1.0), ("VF+ST", "vfst", 1.0), ("VF+ST, E=0", "vfst", 0.0))


def build_U6(cfg: FigureConfig) -> FigureResult:
    """fig:U6 -- l1(t) of the models; mu_hat = 1 (DS: mu*/gamma_eq = 1)."""
    points = [{"model": m, "E_hat": e, "mu_hat": 1.0} for _, m, e in U6_RUNS]
    from dataclasses import replace

    df = run_points(points, cfg)
    df.insert(0, "run", [name for name, _, _ in U6_RUNS])
    # VF and VF+ST at E = 0 again with segments twice as long: the order of their difference
    coarse = run_points([points[3], points[5]], replace(cfg, seg_length=2 * cfg.h))
    coarse.insert(0, "run", ["VF", "VF+ST, E=0"])
    curv = curves(df, ("run", "E_hat", "mu_hat"))
    summ = summary(df, ("run", "E_hat", "mu_hat"))
    fig, axes = _new_figure(1, 1)
    ax = axes[0, 0]
    for i, (name, _, _) in enumerate(U6_RUNS):
        d = curv[curv.run == name] if len(curv) else curv
        if len(d):
            ax.plot(d.t, d.l1, color=f"C{i}", ls=":" if name.endswith("E=0") and "VF+ST" in name
                    else "-", label=name)
    t99 = summ.t99[np.isfinite(summ.t99)]
    if len(t99):
        ax.set_xlim(0, 1.5 * float(t99.max()))
    ax.set_xlabel(r"t ($T_\lambda$; DS: $\mu/\gamma_{eq}$ = 1)")
    ax.set_ylabel(r"$l_1$ ($d_1$)")
    ax.set_title(r"$l_1(t)$ after a T1, $\hat\mu$ = 1 (simulation)", fontsize=9)
    ax.legend(fontsize=8)
    return FigureResult(
        name="fig_U6",
        caption=r"Variation of the film length $ l_1 $ with time, after a T1. We compare the "
        r"length evolution for the described models, DS, ST, VF and ST+VF. For the DS model we "
        r"report results for both $ \hat E =0 $ and $ \hat E =1 $. For the ST and ST+VF models "
        r"both $ \hat E $ and $ \hat \mu $ are one.",
        data=curv, verdicts=tuple(verdicts_U6(summ, curv, coarse)), figure=fig,
        notes="Runs: " + "; ".join(f"{n} ({m}, E_hat={e:g})" for n, m, e in U6_RUNS)
        + f"; mu_hat = Dm_hat = 1; h = {cfg.h:g}. VF+ST at E_hat = 0 is added to test the "
        "paper's statement that it reduces to VF (VF and VF+ST E=0 also run at 2h).",
        extra={"summary": summ, "coarse_summary": summary(coarse, ("run", "E_hat", "mu_hat"))})


def _l1_gap(a, b) -> float:
    """max over common t of |l1_a - l1_b| (a, b: curve tables or SimResults)."""
    ta, la = np.asarray(a.t), np.asarray(a.l1)
    tb, lb = np.asarray(b.t), np.asarray(b.l1)
    end = min(ta[-1], tb[-1])
    tt = np.union1d(ta[ta <= end], tb[tb <= end])
    return float(np.max(np.abs(np.interp(tt, ta, la) - np.interp(tt, tb, lb))))


def verdicts_U6(summ, curv, coarse=None) -> list[Verdict]:
    claims = [
        r"the film reaches its final equilibrium configuration, where the films meet at "
        r"$ \frac{2 \pi}{3} $, only in the limit of $ E \rightarrow 0 $",
        r"Grassia {\it et al.} showed that the DS model predicts a slow evolution at short "
        r"times",
        r"In contrast to the DS model, the VF model predicts a rapid rise of the film length "
        r"towards the final length.",
        r"Including the ST model takes into account the variation of the surface tension on each "
        r"segment and the associated additional viscous effects. For this reason the balance at "
        r"the vertex is reached more slowly, and consequently the film length evolves more "
        r"slowly.",
        r"Not surprisingly the combination of these last two models, VF+ST, leads to an even "
        r"slower length evolution.",
        r"When $\hat E = 0$ the VF+ST model is effectively reduced to the VF model.",
    ]
    s = summ.set_index("run")
    ok = s.success

    def have(*names):
        return all(bool(ok.get(n, False)) for n in names)

    def missing(*names):
        return "; ".join(f"{n}: {s.error.get(n, 'not run')}" for n in names
                         if not bool(ok.get(n, False)))[:300]

    out = []
    if have("DS, E=0", "DS, E=1"):
        a0, a1 = s.alpha_final["DS, E=0"], s.alpha_final["DS, E=1"]
        out.append(Verdict(claims[0], "DS final angle at E = 0 (60 deg?) and E = 1",
                           f"alpha_final = {a0:.5g} (E=0), {a1:.4g} (E=1)",
                           status_of(abs(a0 - 60) < 0.01 and abs(a1 - 60) > 5)))
    else:
        out.append(Verdict(claims[0], "DS runs", missing("DS, E=0", "DS, E=1"), UNTESTED))

    def frac_at(name, t):
        d = curv[curv.run == name]
        lf, l0 = d.l1.iloc[-1], d.l1.iloc[0]
        return float((np.interp(t, d.t, d.l1) - l0) / (lf - l0))

    if have("DS, E=0", "VF"):
        t_early = 0.25 * s.t80["VF"]
        fd, fv = frac_at("DS, E=0", t_early), frac_at("VF", t_early)
        for c in claims[1:3]:
            out.append(Verdict(c, "fraction of the final growth reached at t = t80(VF)/4 by "
                               "DS (E=0) and VF", f"DS {fd:.3g}, VF {fv:.3g}; t80: DS "
                               f"{s.t80['DS, E=0']:.3g}, VF {s.t80['VF']:.3g}",
                               status_of(fd < fv)))
    else:
        out += [Verdict(c, "DS and VF runs", missing("DS, E=0", "VF"), UNTESTED)
                for c in claims[1:3]]
    if have("VF", "ST"):
        out.append(Verdict(claims[3], "t80(ST) > t80(VF)",
                           f"t80: VF {s.t80['VF']:.4g}, ST {s.t80['ST']:.4g}",
                           status_of(s.t80["ST"] > s.t80["VF"])))
    else:
        out.append(Verdict(claims[3], "VF and ST runs", missing("VF", "ST"), UNTESTED))
    if have("VF", "ST", "VF+ST"):
        out.append(Verdict(claims[4], "t80(VF+ST) > t80(ST) and > t80(VF)",
                           f"t80: VF {s.t80['VF']:.4g}, ST {s.t80['ST']:.4g}, VF+ST "
                           f"{s.t80['VF+ST']:.4g}",
                           status_of(s.t80["VF+ST"] > max(s.t80["ST"], s.t80["VF"]))))
    else:
        out.append(Verdict(claims[4], "VF, ST and VF+ST runs", missing("VF", "ST", "VF+ST"),
                           UNTESTED))
    if have("VF", "VF+ST, E=0") and coarse is not None and coarse.success.all():
        gaps = [_l1_gap(curv[curv.run == "VF"], curv[curv.run == "VF+ST, E=0"]),
                _l1_gap(*(coarse[coarse.run == r].result.iloc[0] for r in ("VF", "VF+ST, E=0")))]
        lf = float(s.l1_final["VF"])
        order = math.log(gaps[1] / gaps[0]) / math.log(2.0) if gaps[0] > 0 else math.inf
        small = gaps[0] < 1e-3 * lf
        st = AGREES if small or order > 0.7 else (PARTLY if gaps[0] < 0.05 * lf else DISAGREES)
        out.append(Verdict(claims[5], "max_t |l1_VF+ST,E=0(t) - l1_VF(t)| / l1_final at segment "
                           "length h and 2h, and its order in h (agrees if the gap is below 1e-3 "
                           "or is a discretisation error, order > 0.7). At E = 0 the tensions "
                           "stay uniform, so only a discrete drag term can differ",
                           f"h: {gaps[0] / lf:.3g}; 2h: {gaps[1] / lf:.3g}"
                           + (" (below 1e-3: the same dynamics)" if small else "")
                           + f"; order {order:.2f}",
                           st))
    else:
        out.append(Verdict(claims[5], "VF and VF+ST (E=0) runs", missing("VF", "VF+ST, E=0"),
                           UNTESTED))
    return out


# --------------------------------------------------------------------------------------------
# fig:U6_bis -- film shapes at four times in the reference case
# --------------------------------------------------------------------------------------------

def build_U6_bis(cfg: FigureConfig) -> FigureResult:
    """fig:U6_bis -- the reference case (E_hat = mu_hat = 1) at four times: 0.1, 0.5, 1 and
    3 times its t80 (t80 from a first, cached run)."""
    import pandas as pd

    ref = run_points([{"E_hat": 1.0, "mu_hat": 1.0}], cfg)
    row = ref.iloc[0]
    if not row.success:
        raise RuntimeError(f"reference run failed: {row.error}")
    t80 = float(row.t80)
    times = tuple(float(f * t80) for f in (0.1, 0.5, 1.0, 3.0))
    times = tuple(t for t in times if t <= row.t_final)
    df = run_points([{"E_hat": 1.0, "mu_hat": 1.0}], cfg, options={"snapshot_times": times})
    res: Any = df.result.iloc[0]
    if res is None:
        raise RuntimeError(f"snapshot run failed: {df.error.iloc[0]}")
    snaps = [sn for sn in res.snapshots if any(abs(sn.t - t) < 1e-9 for t in times)]
    rows, sag = [], []
    for sn in snaps:
        lateral = []
        for name, poly, G in zip(sn.names, sn.films, sn.Gamma, strict=True):
            poly = np.asarray(poly)
            Gp = np.append(np.asarray(G, float), np.nan)
            for k, (x, y) in enumerate(poly):
                rows.append({"t": sn.t, "film": name, "point": k, "x": x, "y": y,
                             "Gamma_seg": Gp[k]})
            if name != "l1":
                lateral.append(sagitta(poly))
        sag.append(max(lateral))
    final = res.snapshots[-1]
    sag_final = max(sagitta(np.asarray(p)) for n, p in zip(final.names, final.films,
                                                           strict=True) if n != "l1")
    data = pd.DataFrame(rows)
    fig, axes = _new_figure(1, max(1, len(snaps)), size=(3.0 * max(1, len(snaps)), 3.4))
    from matplotlib.collections import LineCollection

    gmin = float(np.nanmin(data.Gamma_seg)) if len(data) else 0.0
    gmax = float(np.nanmax(data.Gamma_seg)) if len(data) else 1.0
    lc = None
    for ax, sn in zip(axes[0], snaps, strict=False):
        for poly, G in zip(sn.films, sn.Gamma, strict=True):
            poly = np.asarray(poly)
            segs = np.stack([poly[:-1], poly[1:]], axis=1)
            lc = LineCollection(segs, array=np.asarray(G, float), cmap="viridis", lw=2)
            lc.set_clim(gmin, gmax)
            ax.add_collection(lc)
        ax.plot(res.geometry.pins[:, 0], res.geometry.pins[:, 1], "ks", ms=4)
        ax.set_aspect("equal")
        ax.autoscale_view()
        ax.set_title(f"t = {sn.t:.3g}", fontsize=9)
    if lc is not None:
        fig.colorbar(lc, ax=axes[0].tolist(), label=r"$\Gamma$ ($\Gamma_{eq}$)", shrink=0.8)
    claim = (r"The configuration of the soap films is shown at four different times $t$ during "
             r"the relaxation, to give an idea of the curvature that is generated in the "
             r"shrinking films.")
    mx = max(sag) if sag else 0.0
    ok = mx > 1e-3 and mx > 10 * sag_final
    verdicts = (Verdict(claim, "largest distance of a lateral film from its chord (sagitta, d1) "
                        "at the four times and at equilibrium",
                        f"sagitta = {_fmt(sag, 3)} at t = {_fmt(times, 3)}; final "
                        f"{sag_final:.2g}", status_of(ok)),)
    return FigureResult(
        name="fig_U6_bis",
        caption=r"Film evolution in the reference case for the VF+ST model. The configuration "
        r"of the soap films is shown at four different times $t$ during the relaxation, to give "
        r"an idea of the curvature that is generated in the shrinking films.",
        data=data, verdicts=verdicts, figure=fig,
        notes=f"Model {cfg.model}, E_hat = mu_hat = Dm_hat = 1, times = 0.1, 0.5, 1, 3 x t80 "
        f"(t80 = {t80:.4g}); colour = Gamma per segment; h = {cfg.h:g}.")


def _l0() -> float:
    """Initial new-film length of the figures' device (d1)."""
    import simulator

    return float(simulator.Geometry().l0)
