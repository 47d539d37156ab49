r"""The Durand & Stone (DS) model, **reconstructed**.

The DS paper's exact closure is not in our material. This is the reconstruction described in
the VF+ST paper's text: three straight films, constant concentration Gamma_eq on the shrinking
films, one combined surface viscosity mu*, force balance at the vertex:

.. math::

    \frac{\mu^*}{L}\frac{dL}{dt} = 2\gamma_{eq}\cos\alpha - \gamma_1,\qquad
    \gamma_1 = \gamma_{eq} + E\ln(L/L_0),\qquad \cot\alpha = (d_2 - L)/d_1,

in time units mu*/gamma_eq (the paper's "mu/gamma_eq = 1"), lengths in d1. Equilibrium is at
Plateau's 120 degrees only for E -> 0.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.integrate import solve_ivp

from .errors import SimulationError
from .params import Geometry, Params
from .result import SimResult, Snapshot


def _rhs_factory(E_hat: float, w: float, L0: float):
    def rhs(t, y):
        L = y[0]
        dx = w - L
        cos_a = dx / math.hypot(dx, 1.0)
        gamma1 = 1.0 + E_hat * math.log(L / L0)
        return [L * (2.0 * cos_a - gamma1)]

    return rhs


def _columns(t: np.ndarray, L: np.ndarray, E_hat: float, w: float, L0: float) -> dict:
    dx = w - L
    l2 = 0.5 * np.hypot(dx, 1.0)
    alpha = np.degrees(np.arctan2(1.0, dx))
    Gamma1 = L0 / L
    gamma1 = 1.0 + E_hat * np.log(L / L0)
    one = np.ones_like(L)
    return {
        "t": t, "l1": L, "l1_chord": L.copy(), "l2": l2, "alpha_deg": alpha,
        "Gamma1_mean": Gamma1, "gamma1_mean": gamma1, "Gamma2_mean": one, "gamma2_mean": one,
        "Gamma1_vertex": Gamma1.copy(), "gamma1_vertex": gamma1.copy(),
        "Gamma2_vertex": one.copy(), "gamma2_vertex": one.copy(),
        # Gamma is held at 1 on the lateral films (a reservoir): N_total is NOT conserved in DS.
        "N_total": L * Gamma1 + 4.0 * l2,
    }


def _snapshot(t: float, L: float, geometry: Geometry, E_hat: float) -> Snapshot:
    w = geometry.w
    a, b = np.array([-L / 2, 0.0]), np.array([L / 2, 0.0])
    pins = np.array([[-w / 2, -0.5], [-w / 2, 0.5], [w / 2, -0.5], [w / 2, 0.5]])
    films = (np.array([a, b]), np.array([a, pins[0]]), np.array([a, pins[1]]),
             np.array([b, pins[2]]), np.array([b, pins[3]]))
    g1 = geometry.l0 / L
    Gamma = (np.array([g1]),) + tuple(np.ones(1) for _ in range(4))
    return Snapshot(t=float(t), films=films, Gamma=Gamma)


def simulate_ds(params: Params, geometry: Geometry, *, t_end: float | None = None,
                snapshot_times=(), eq_tol: float = 1e-7, t_max: float = 1e4) -> SimResult:
    """Integrate the reconstructed DS model; see the module docstring.

    Uses only ``geometry.w`` and ``geometry.l0`` (DS is a symmetric model) and ``params.E_hat``.
    Stops at ``t_end`` or, if ``t_end`` is None, when |dL/dt| < ``eq_tol`` (or at ``t_max``).
    """
    E_hat, w, L0 = float(params.E_hat), geometry.w, float(geometry.l0)
    rhs = _rhs_factory(E_hat, w, L0)

    def at_equilibrium(t, y):
        return abs(rhs(t, y)[0]) - eq_tol

    at_equilibrium.terminal = True
    at_equilibrium.direction = -1
    horizon = t_max if t_end is None else float(t_end)
    sol = solve_ivp(rhs, (0.0, horizon), [L0], method="LSODA", rtol=1e-10, atol=1e-12,
                    events=None if t_end is not None else at_equilibrium, dense_output=True)
    if sol.status < 0:
        raise SimulationError(f"DS integration failed: {sol.message}", t=float(sol.t[-1]),
                              quantity="l1", value=float(sol.y[0, -1]))
    L = sol.y[0]
    if not np.all(np.isfinite(L)) or np.any(L <= 0):
        raise SimulationError("DS length left the physical range", t=float(sol.t[-1]),
                              quantity="l1", value=float(L[-1]))
    reached = t_end is None and sol.status == 1
    cols = _columns(sol.t, L, E_hat, w, L0)
    snaps = tuple(_snapshot(ts, float(sol.sol(ts)[0]), geometry, E_hat)
                  for ts in snapshot_times if 0 <= ts <= sol.t[-1])
    snaps = snaps + (_snapshot(sol.t[-1], L[-1], geometry, E_hat),)
    msg = f"equilibrium reached (|dl1/dt| < {eq_tol:g})" if reached else (
        "reached t_end" if t_end is not None else "stopped at t_max before equilibrium")
    return SimResult(model="ds", params=params, geometry=geometry, columns=cols,
                     snapshots=snaps, success=reached or t_end is not None,
                     reached_equilibrium=reached, message=msg, n_steps=len(sol.t) - 1,
                     events={})
