r"""``fig_diff1``: a Gaussian of surfactant on one straight pinned film under the Marangoni
equation, against the analytic solution of the diffusion equation.

On a straight film the VF normal velocity vanishes and the points move tangentially with
:math:`v_t = \hat\mu^{-1}\partial_s\gamma`, :math:`\gamma = 1 - \hat E\ln\Gamma` (paper Eqs.
Marangoni_Dless, Langmuir_Dless). Then the flux is :math:`\Gamma v_t = -(\hat E/\hat\mu)\,
\partial_s\Gamma` and, exactly in the continuum, :math:`\partial_t\Gamma = D\,\partial_s^2\Gamma`
with :math:`D = \hat E/\hat\mu` and no flux at the pins. The analytic solution on a film of unit
length is the cosine series

.. math:: \Gamma(x, t) = \sum_{k\ge 0} a_k \cos(k\pi x)\, e^{-D k^2\pi^2 t},\quad
          a_0 = \int_0^1\Gamma_0,\ a_k = 2\int_0^1 \Gamma_0\cos(k\pi x)\,dx.

The simulation uses :func:`simulator.films.run` on :meth:`simulator.network.Network.single_film`
(fixed segments: remeshing off) at two resolutions, so the figure also shows the discretisation
error and its order. This figure does not go through the sweep cache (two runs on a custom
network, a few seconds).
"""

from __future__ import annotations

import math

import numpy as np

from .figures import AGREES, DISAGREES, PARTLY, FigureConfig, FigureResult, Verdict

#: Initial profile: Gamma_0(x) = BASE + AMP * exp(-(x - 1/2)^2 / (2 SIGMA^2)), x in [0, 1].
BASE, AMP, SIGMA = 0.2, 1.0, 0.06


def gamma0(x):
    """The initial concentration profile (Gamma_eq) at positions ``x`` (d1)."""
    x = np.asarray(x, dtype=float)
    return BASE + AMP * np.exp(-((x - 0.5) ** 2) / (2 * SIGMA**2))


def gamma0_cell_means(edges) -> np.ndarray:
    """Exact mean of :func:`gamma0` over each cell between consecutive ``edges`` (erf)."""
    from scipy.special import erf

    e = np.asarray(edges, dtype=float)
    c = SIGMA * math.sqrt(2.0)
    prim = BASE * e + AMP * SIGMA * math.sqrt(math.pi / 2) * erf((e - 0.5) / c)
    return np.diff(prim) / np.diff(e)


def cosine_coefficients(n_terms: int = 400) -> np.ndarray:
    """a_k of :func:`gamma0` on [0, 1] (no-flux cosine series), by 20001-point Simpson."""
    from scipy.integrate import simpson

    x = np.linspace(0.0, 1.0, 20001)
    g = gamma0(x)
    k = np.arange(n_terms)
    a = np.array([simpson(g * np.cos(kk * math.pi * x), x=x) for kk in k])
    a[1:] *= 2.0
    return a


def diffusion_solution(x, t, D: float, coeffs: np.ndarray | None = None) -> np.ndarray:
    """Analytic Gamma(x, t) of the no-flux diffusion problem with diffusivity ``D`` (d1^2 /
    T_lambda), for positions ``x`` (d1) at one time ``t`` (T_lambda)."""
    a = cosine_coefficients() if coeffs is None else coeffs
    k = np.arange(len(a))
    x = np.asarray(x, dtype=float)
    return np.cos(np.outer(x, k) * math.pi) @ (a * np.exp(-D * (k * math.pi) ** 2 * t))


def run_marangoni(n_seg: int, *, E_hat: float = 1.0, mu_hat: float = 1.0, t_end: float = 0.2,
                  snapshot_times=(), rtol: float = 1e-6):
    """Simulate the film of unit length with ``n_seg`` equal segments and the Gaussian Gamma_0.

    Returns
    -------
    (t, gmax, xmax, n_total, snapshots)
        Recorded times (T_lambda), largest segment concentration, position of that segment's
        midpoint (d1), total molecules, and the :class:`simulator.network.Network` snapshots.
    """
    import simulator
    from simulator.films import run
    from simulator.network import Network

    edges = np.linspace(0.0, 1.0, n_seg + 1)
    pts = np.column_stack([edges, np.zeros_like(edges)])
    net = Network.single_film(pts, Gamma=gamma0_cell_means(edges))
    params = simulator.Params(E_hat=E_hat, mu_hat=mu_hat, seg_length=1.0 / n_seg, rtol=rtol)

    def observe(t, dyn, X, N):
        a, b = X[dyn.topo.seg_a], X[dyn.topo.seg_b]
        l = np.hypot(*(b - a).T)
        G = N / l
        i = int(np.argmax(G))
        return (float(G[i]), float(0.5 * (a[i, 0] + b[i, 0])), float(np.sum(N)))

    out = run(net, params, "vfst", t_end=t_end, snapshot_times=snapshot_times,
              observe=observe, remeshing=False)
    rows = np.array(out.rows, dtype=float)
    return out.t, rows[:, 0], rows[:, 1], rows[:, 2], out.snapshots


def build(cfg: FigureConfig) -> FigureResult:
    """Profiles at a few times (panel a) and max Gamma against the analytic solution (b)."""
    import pandas as pd

    D, t_end = 1.0, 0.15
    coarse, fine = (25, 50) if cfg.quick else (50, 100)
    times = (0.0, 0.001, 0.003, 0.01, 0.03, 0.1)
    a = cosine_coefficients()
    profiles, maxima, err = [], [], {}
    for n in (coarse, fine):
        t, gmax, xmax, ntot, snaps = run_marangoni(n, t_end=t_end, snapshot_times=times)
        exact = np.array([diffusion_solution([x], tt, D, a)[0] for x, tt in
                          zip(xmax, t, strict=True)])
        maxima.append(pd.DataFrame({"n_seg": n, "t": t, "Gamma_max": gmax, "x_of_max": xmax,
                                    "Gamma_max_exact": exact, "N_total": ntot}))
        m = t >= 1e-3  # after the first instants, where the peak is resolved by few segments
        err[n] = float(np.max(np.abs(gmax[m] - exact[m]) / exact[m]))
        err[(n, "N")] = float(np.max(np.abs(ntot - ntot[0])) / ntot[0])
        for sn, tt in zip(snaps, sorted(times), strict=False):
            X = sn.film_xy(0)[:, 0]
            mid = 0.5 * (X[1:] + X[:-1])
            profiles.append(pd.DataFrame({
                "n_seg": n, "t": tt, "segment": np.arange(len(mid)), "x_mid": mid,
                "x_left": X[:-1], "x_right": X[1:], "Gamma": sn.Gamma(0),
                "Gamma_exact": diffusion_solution(mid, tt, D, a)}))
    prof = pd.concat(profiles, ignore_index=True)
    mx = pd.concat(maxima, ignore_index=True)

    from matplotlib.figure import Figure

    fig = Figure(figsize=(6.0, 7.5), layout="constrained")
    pa, pb = fig.subplots(2, 1)
    d = prof[prof.n_seg == fine]
    for i, tt in enumerate(sorted(d.t.unique())):
        s = d[d.t == tt]
        pa.stairs(s.Gamma.to_numpy(), np.append(s.x_left.to_numpy(), s.x_right.iloc[-1]),
                  color=f"C{i}", label=f"t = {tt:g}", baseline=None)
        xx = np.linspace(0, 1, 400)
        pa.plot(xx, diffusion_solution(xx, tt, D, a), ":", color=f"C{i}", lw=0.8)
    pa.set_xlabel("x along the film (d1)")
    pa.set_ylabel(r"$\Gamma$ ($\Gamma_{eq}$)")
    pa.set_title(rf"(a) Marangoni eq., $\hat E = \hat\mu = 1$, {fine} segments (steps); "
                 "dotted: diffusion, D = 1", fontsize=8)
    pa.legend(fontsize=7)
    for i, n in enumerate((coarse, fine)):
        s = mx[(mx.n_seg == n) & (mx.t > 0)]
        pb.plot(s.t, s.Gamma_max, "o", ms=2, color=f"C{i}",
                label=f"Marangoni, {n} segments")
    tt = np.geomspace(max(float(mx.t[mx.t > 0].min()), 1e-7), t_end, 200)
    pb.plot(tt, [diffusion_solution([0.5], x, D, a)[0] for x in tt], "k-", lw=1,
            label="diffusion (analytic, x = 1/2), D = 1")
    pb.set_xscale("log")
    pb.set_xlabel(r"t ($T_\lambda$)")
    pb.set_ylabel(r"max $\Gamma$")
    pb.set_title("(b) maximum concentration (simulation vs analytic)", fontsize=8)
    pb.legend(fontsize=7)

    order = math.log(err[coarse] / err[fine]) / math.log(fine / coarse) if err[fine] > 0 \
        else math.inf
    claim = (r"Fig. \ref{diff1b} shows how the two phenomena, plotted in {\em dimensionless} "
             r"form, are identical. Thus Eq.~(\ref{eq:Marangoni}) is effectively acting as a "
             r"diffusive process.")
    if err[fine] < 0.01 and order > 1.5:
        st = AGREES
    elif err[fine] < 0.05:
        st = PARTLY
    else:
        st = DISAGREES
    v1 = Verdict(claim, "max relative error of max Gamma against the analytic diffusion "
                 "solution (D = E_hat/mu_hat = 1), t >= 1e-3, at two resolutions; observed "
                 "order of convergence",
                 f"{coarse} seg: {err[coarse]:.3g}; {fine} seg: {err[fine]:.3g}; order "
                 f"{order:.2f}", st)
    drift = max(err[(coarse, "N")], err[(fine, "N")])
    v2 = Verdict(r"Each segment has an initial number of molecules and surfactant "
                 r"concentration.", "[model check] total molecules conserved (relative drift)",
                 f"{drift:.2g}", AGREES if drift < 1e-10 else DISAGREES)
    return FigureResult(
        name="fig_diff1",
        caption=r"a) Variation of the concentration of surfactant molecules on a single straight "
        r"film, starting from a Gaussian distribution, from the solution of "
        r"Eq.~(\ref{eq:Marangoni}) with $\mu = 1$. We show the variation of surfactant "
        r"concentration on each segment with time as it evolves towards the final, uniform, "
        r"distribution. b) Comparison of the maximum value of $\Gamma$ between the numerical "
        r"solution of Eq.~(\ref{eq:Marangoni}) and the analytic solution of the diffusion "
        r"equation with unit diffusion coefficient.",
        data=prof, verdicts=(v1, v2), figure=fig, extra={"max": mx},
        notes=f"Single film of unit length pinned at both ends, Gamma_0 = {BASE:g} + {AMP:g} "
        f"exp(-(x-1/2)^2 / (2 * {SIGMA:g}^2)) (segment means), E_hat = mu_hat = 1 (so D = 1), "
        f"model vfst (no normal motion on a straight film), remeshing off, {coarse} and "
        f"{fine} segments, rtol 1e-6.")
