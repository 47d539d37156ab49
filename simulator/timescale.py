r"""Stage two: the time scale :math:`T_\lambda` from the paper's p-criterion (numpy only).

The paper (Sec. "Validation of the VF+ST model") scales a dimensionless simulation onto an
experiment by choosing :math:`T_\lambda` so that both reach the same fraction ``p`` of their
final length at the same time (p = 0.99 for SDS, 0.85 for BLG):

.. math::

    T_\lambda = \frac{t_p^{\rm exp} - t_{T1}}{\tilde t_p^{\rm sim}},\qquad
    \lambda = \frac{T_\lambda \gamma_{eq}}{d_1^2}\ \ (\text{via } :mod:`simulator.units`).

The experiment's final length is estimated from its own plateau (:func:`plateau`), never
assumed. Every function here works on plain arrays; times of the experiment are in seconds,
simulation times are dimensionless (units of :math:`T_\lambda`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import units

#: The paper's criteria.
CRITERIA = {"SDS": 0.99, "BLG": 0.85}


def _as_xy(t, y, name: str) -> tuple[np.ndarray, np.ndarray]:
    t = np.asarray(t, dtype=float)
    y = np.asarray(y, dtype=float)
    if t.ndim != 1 or t.shape != y.shape:
        raise ValueError(f"{name}: t and l1 must be 1-D arrays of the same length, "
                         f"got shapes {t.shape} and {y.shape}")
    if t.size < 2:
        raise ValueError(f"{name}: need at least 2 points, got {t.size}")
    if not (np.all(np.isfinite(t)) and np.all(np.isfinite(y))):
        raise ValueError(f"{name}: t and l1 must be finite (drop NaN rows first)")
    if np.any(np.diff(t) <= 0):
        i = int(np.nonzero(np.diff(t) <= 0)[0][0])
        raise ValueError(f"{name}: times must increase strictly; t[{i + 1}] = {t[i + 1]!r} "
                         f"<= t[{i}] = {t[i]!r}")
    return t, y


def _check_p(p: float) -> float:
    p = float(p)
    if not 0 < p < 1:
        raise ValueError(f"criterion p must be a fraction in (0, 1), got {p!r}")
    return p


def crossing_time(t, y, level: float, *, smooth: bool = False) -> float:
    """First time at which the sampled curve ``y(t)`` reaches ``level``.

    Linear interpolation between the two samples that bracket the first upward crossing, or
    (``smooth=True``) the shape-preserving cubic (PCHIP, Fritsch-Carlson) through them and
    their neighbours.

    Parameters
    ----------
    t : (n,) array
        Strictly increasing times (any unit; the result has the same unit).
    y : (n,) array
        Curve values (same unit as ``level``).
    level : float
        The level to reach.
    smooth : bool
        For a smooth curve known at sparse samples (a simulation's accepted steps): between
        steps a rising, decelerating l1 lies above the chord, so the linear crossing is late
        by O(h^2) in the step h; the cubic's error is O(h^3) (at the simulator's default
        rtol, w = 1: t80 +0.99 -> +0.25 %, t99 +2.06 -> +1.10 % against a converged run; the
        rest is the steps' own error). Measured, noisy curves: keep the linear default (a
        cubic through noise invents structure).

    Returns
    -------
    float
        The crossing time; ``t[0]`` if ``y[0] >= level``.

    Raises
    ------
    ValueError
        If the curve never reaches ``level``.
    """
    t, y = _as_xy(t, y, "crossing_time")
    idx = np.nonzero(y >= level)[0]
    if idx.size == 0:
        raise ValueError(f"the curve never reaches {level:.6g} (max {np.max(y):.6g})")
    i = int(idx[0])
    if i == 0:
        return float(t[0])
    t0, t1, y0, y1 = t[i - 1], t[i], y[i - 1], y[i]
    tc = float(t0 + (level - y0) * (t1 - t0) / (y1 - y0))
    if not smooth or t.size < 3:
        return tc
    from scipy.interpolate import PchipInterpolator
    from scipy.optimize import brentq

    # PCHIP's slope at a sample depends on its two neighbours only: samples i-2 .. i+1 give
    # the slopes at both ends of the bracket exactly as the whole curve's interpolant would
    lo, hi = max(i - 2, 0), min(i + 2, t.size)
    f = PchipInterpolator(t[lo:hi], y[lo:hi])
    g0, g1 = float(f(t0)) - level, float(f(t1)) - level
    if not (g0 < 0 <= g1):  # (PCHIP keeps the samples: only a degenerate bracket lands here)
        return tc
    # (relative tolerances: the times may be in any unit and offset)
    return float(brentq(lambda x: float(f(x)) - level, t0, t1,
                        xtol=1e-15 * max(abs(t0), abs(t1)), rtol=4 * np.finfo(float).eps))


@dataclass(frozen=True)
class Plateau:
    """Final length estimated from the tail of a measured curve.

    Attributes
    ----------
    value : float
        Mean of the tail (same unit as the input lengths).
    stderr : float
        Standard error of that mean (tail scatter / sqrt(n)).
    scatter : float
        Standard deviation of the tail about a straight-line fit (noise estimate).
    slope : float
        Slope of a straight line through the tail (length unit per time unit).
    drift : float
        Change of that line across the tail, in units of ``value`` (0 = flat).
    n : int
        Number of tail points.
    t_start : float
        First time of the tail.
    is_flat : bool
        True if the drift is below ``max(3 * stderr_of_drift, flat_tol)``: the run did reach
        its plateau. False means the final length is probably underestimated.
    """

    value: float
    stderr: float
    scatter: float
    slope: float
    drift: float
    n: int
    t_start: float
    is_flat: bool


def plateau(t, l1, *, tail_fraction: float = 0.2, min_points: int = 5,
            flat_tol: float = 2e-3) -> Plateau:
    """Estimate the final length of a relaxation from the last part of the record.

    Parameters
    ----------
    t : (n,) array
        Strictly increasing times (s or dimensionless).
    l1 : (n,) array
        Lengths (any unit).
    tail_fraction : float
        Fraction of the record's *duration* used as the tail (default: the last 20 %).
    min_points : int
        At least this many points are used (the last ``min_points`` if the time fraction
        holds fewer).
    flat_tol : float
        Relative drift across the tail considered flat whatever the noise (default 0.2 %).

    Returns
    -------
    Plateau
    """
    t, y = _as_xy(t, l1, "plateau")
    if not 0 < tail_fraction < 1:
        raise ValueError(f"tail_fraction must be in (0, 1), got {tail_fraction!r}")
    t_cut = t[-1] - tail_fraction * (t[-1] - t[0])
    sel = np.nonzero(t >= t_cut)[0]
    if sel.size < min_points:
        sel = np.arange(max(0, t.size - min_points), t.size)
    tt, yy = t[sel], y[sel]
    value = float(np.mean(yy))
    if tt.size >= 3:
        A = np.vstack([tt - tt.mean(), np.ones_like(tt)]).T
        coef, *_ = np.linalg.lstsq(A, yy, rcond=None)
        slope = float(coef[0])
        resid = yy - A @ coef
        scatter = float(np.sqrt(np.sum(resid ** 2) / max(tt.size - 2, 1)))
        sxx = float(np.sum((tt - tt.mean()) ** 2))
        slope_err = scatter / np.sqrt(sxx) if sxx > 0 else np.inf
    else:
        slope, scatter, slope_err = 0.0, float(np.std(yy)), np.inf
    span = float(tt[-1] - tt[0])
    scale = abs(value) if value != 0 else 1.0
    drift = slope * span / scale
    drift_err = slope_err * span / scale
    is_flat = bool(abs(drift) <= max(3.0 * drift_err, flat_tol))
    return Plateau(value=value, stderr=float(scatter / np.sqrt(tt.size)), scatter=scatter,
                   slope=slope, drift=float(drift), n=int(tt.size), t_start=float(tt[0]),
                   is_flat=is_flat)


def sim_time_to_fraction(t_sim, l1_sim, p: float, *, l1_final: float | None = None) -> float:
    """Dimensionless time at which a simulated l1 reaches ``p`` of its final length (the
    smooth crossing of :func:`crossing_time` between the accepted steps).

    Parameters
    ----------
    t_sim, l1_sim : (n,) arrays
        Simulation history (dimensionless), e.g. ``SimResult.t``, ``SimResult.l1``.
    p : float
        Fraction in (0, 1).
    l1_final : float, optional
        Final length (default: the last sample, the equilibrium length of a converged run).
    """
    t, y = _as_xy(t_sim, l1_sim, "simulation")
    p = _check_p(p)
    lf = float(y[-1]) if l1_final is None else float(l1_final)
    return crossing_time(t, y, p * lf, smooth=True)


def t_lambda_from_criterion(t_exp_s, l1_exp, t_sim, l1_sim, p: float, *,
                            l1_final_exp: float | None = None, t_T1_s: float = 0.0,
                            l1_final_sim: float | None = None) -> float:
    r"""The paper's :math:`T_\lambda` (s): both curves reach the fraction ``p`` at the same time.

    Parameters
    ----------
    t_exp_s : (n,) array
        Experiment times, s (strictly increasing; only ``t >= t_T1_s`` is used).
    l1_exp : (n,) array
        Experiment lengths (any unit, or normalised).
    t_sim, l1_sim : (m,) arrays
        Simulation history (dimensionless time, units of :math:`T_\lambda`).
    p : float
        The criterion (0.99 SDS, 0.85 BLG).
    l1_final_exp : float, optional
        Experiment final length; default :func:`plateau` of the data.
    t_T1_s : float
        Time of the T1 in the experiment's clock, s (simulation time 0).
    l1_final_sim : float, optional
        Simulation final length (default: last sample).

    Returns
    -------
    float
        :math:`T_\lambda` in seconds.
    """
    p = _check_p(p)
    t, y = _as_xy(t_exp_s, l1_exp, "experiment")
    keep = t >= t_T1_s
    t, y = t[keep], y[keep]
    lf = plateau(t, y).value if l1_final_exp is None else float(l1_final_exp)
    t_p = crossing_time(t, y, p * lf) - t_T1_s
    tau_p = sim_time_to_fraction(t_sim, l1_sim, p, l1_final=l1_final_sim)
    if not (t_p > 0 and tau_p > 0):
        raise ValueError(f"both curves must start below {p:g} of their final length "
                         f"(experiment t_p = {t_p:.6g} s, simulation tau_p = {tau_p:.6g})")
    return float(t_p / tau_p)


def lambda_from_criterion(t_exp_s, l1_exp, t_sim, l1_sim, p: float, *, gamma_eq: float,
                          d1_m: float, **kwargs) -> float:
    r"""Plate drag :math:`\lambda` (Pa·s/m) from the p-criterion, via :mod:`simulator.units`.

    ``gamma_eq`` in N/m, ``d1_m`` in m; other keywords as :func:`t_lambda_from_criterion`.
    """
    T = t_lambda_from_criterion(t_exp_s, l1_exp, t_sim, l1_sim, p, **kwargs)
    return units.lam_from_t_lambda(T, d1_m, gamma_eq)
