r"""The film-network models VF, VF+ST and ST of the T1 relaxation.

:func:`simulate_films` (called by :func:`simulator.simulate`) builds the five-film device of
:class:`~simulator.params.Geometry`, integrates it (:mod:`simulator.integrate`) and returns a
:class:`~simulator.result.SimResult`. :func:`run` is the lower-level entry for any
:class:`~simulator.network.Network` (e.g. a single pinned film for the diffusion and
curvature oracles, or a pre-T1 configuration).

Dimensionless units throughout: lengths d1, tensions gamma_eq, concentrations Gamma_eq,
time T_lambda = lambda d1^2 / gamma_eq.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .integrate import RunLog, integrate
from .network import Network
from .params import Geometry, Params
from .result import HISTORY_COLUMNS, SimResult, Snapshot
from .rhs import FILM_MODELS


@dataclass(frozen=True)
class NetworkRun:
    """Outcome of :func:`run` on a custom network.

    Attributes
    ----------
    network : Network
        Final state.
    t : (n,) array
        Times of the recorded rows (T_lambda).
    rows : list
        What ``observe`` returned at each time (default: total molecules and film lengths).
    snapshots : tuple of Network
        States at the requested snapshot times.
    log : RunLog
        Steps, rejections, right-hand-side evaluations, events, message.
    """

    network: Network
    t: np.ndarray
    rows: list
    snapshots: tuple
    log: RunLog

    @property
    def reached_equilibrium(self) -> bool:
        return self.log.reached_equilibrium


def _default_observe(t, dyn, X, N):
    l = np.hypot(*(X[dyn.topo.seg_b] - X[dyn.topo.seg_a]).T)
    return (float(np.sum(N)),
            tuple(np.bincount(dyn.topo.seg_film, l, minlength=len(dyn.net.films))))


def run(network: Network, params: Params, model: str = "vfst", *, t_end: float | None = None,
        snapshot_times=(), eq_tol: float = 1e-7, t_max: float = 200.0, observe=None,
        remeshing: bool = True, l_min: float | None = None, l_max: float | None = None,
        t1_length: float | None = None) -> NetworkRun:
    """Integrate any film network.

    Parameters
    ----------
    network : Network
        Initial state (dimensionless).
    params : Params
    model : {"vf", "vfst", "st"}
    t_end, snapshot_times, eq_tol, t_max
        As in :func:`simulator.simulate`.
    observe : callable(t, dyn, X, N) -> object, optional
        Row recorder; default ``(total molecules, film lengths)``.
    remeshing : bool
        Split/merge segments and perform T1s (default True).
    l_min, l_max, t1_length : float, optional
        Remeshing bounds and T1 threshold (defaults 0.5 h, 1.5 h, l_min).

    Returns
    -------
    NetworkRun
    """
    key = str(model).lower()
    if key not in FILM_MODELS:
        raise ValueError(f"model must be one of {FILM_MODELS}, got {model!r}")
    final, log = integrate(network, params, key, t_end=t_end, t_max=t_max, eq_tol=eq_tol,
                           snapshot_times=snapshot_times, observe=observe or _default_observe,
                           snapshot=lambda t, net: net, l_min=l_min, l_max=l_max,
                           t1_length=t1_length, remeshing=remeshing)
    return NetworkRun(network=final, t=np.array(log.t), rows=log.rows,
                      snapshots=tuple(log.snapshots), log=log)


def _device_observe(t, dyn, X, N):
    tp = dyn.topo
    d = X[tp.seg_b] - X[tp.seg_a]
    l = np.sqrt(d[:, 0] ** 2 + d[:, 1] ** 2)
    g = np.ones_like(l) if dyn.E == 0.0 else 1.0 - dyn.E * np.log(N / l)
    fs = tp.film_start
    f0 = dyn.net.films[0]
    # film 0 = new film (left -> right vertex), film 4 = right-top lateral (vertex -> pin)
    s1, e1 = fs[0], fs[1]
    s4, e4 = fs[4], fs[5]
    l1 = float(np.sum(l[s1:e1]))
    l2 = float(np.sum(l[s4:e4]))
    axis = X[f0[-1]] - X[f0[0]]
    chord = float(np.hypot(axis[0], axis[1]))
    u4 = d[s4] / l[s4]
    alpha = math.degrees(math.acos(max(-1.0, min(1.0, float(np.dot(u4, axis)) / chord))))
    return (t, l1, chord, l2, alpha,
            float(np.sum(N[s1:e1])) / l1, float(np.dot(g[s1:e1], l[s1:e1])) / l1,
            float(np.sum(N[s4:e4])) / l2, float(np.dot(g[s4:e4], l[s4:e4])) / l2,
            float(N[e1 - 1] / l[e1 - 1]), float(g[e1 - 1]),
            float(N[s4] / l[s4]), float(g[s4]),
            float(np.sum(N)))


def _snapshot(t: float, net: Network) -> Snapshot:
    return Snapshot(t=float(t), films=tuple(net.film_xy(f).copy() for f in range(5)),
                    Gamma=tuple(net.Gamma(f) for f in range(5)))


def simulate_films(model: str, params: Params, geometry: Geometry, *, t_end: float | None = None,
                   snapshot_times=(), eq_tol: float = 1e-7, t_max: float = 200.0,
                   progress=None) -> SimResult:
    r"""Relax the five-film device after a T1 with a film-network model.

    Parameters
    ----------
    model : {"vf", "vfst", "st"}
    params : Params
        Ê, μ̂, D̂m and the switches (``transfer``, ``vertex_drag``, ``seg_length`` h, ``rtol``).
    geometry : Geometry
        Pins and initial new-film length (d1).
    t_end : float, optional
        Stop time (T_lambda); None runs to equilibrium: max point speed < ``eq_tol``
        (d1/T_lambda) and max |dN/dt| < ``eq_tol`` (Gamma_eq d1 / T_lambda), or ``t_max``.
    snapshot_times : sequence of float
        Times of the film-shape snapshots (the final state is always added).
    eq_tol, t_max : float
    progress : callable(t), optional
        Called after each accepted step.

    Returns
    -------
    SimResult
        One history row per accepted step (columns :data:`~simulator.result.HISTORY_COLUMNS`).

    Notes
    -----
    Segments are kept between 0.5 h and 1.5 h; the films start straight with Gamma = 1 and
    segments of about h (the new film with at least one segment). A T1 of a film joining two
    vertices occurs below ``min(0.5 h, 0.5 l0)``.
    """
    key = str(model).lower()
    if key not in FILM_MODELS:
        raise ValueError(f"film model must be one of {FILM_MODELS}, got {model!r}")
    if not isinstance(params, Params) or not isinstance(geometry, Geometry):
        raise ValueError("params must be a simulator.Params and geometry a simulator.Geometry")
    if not (math.isfinite(float(t_max)) and float(t_max) > 0):
        raise ValueError(f"t_max must be a finite number > 0, got {t_max!r}")
    h = float(params.seg_length)
    net = Network.device(geometry, h)
    t1_length = min(0.5 * h, 0.5 * float(geometry.l0))
    final, log = integrate(net, params, key, t_end=t_end, t_max=t_max, eq_tol=eq_tol,
                           snapshot_times=snapshot_times, observe=_device_observe,
                           snapshot=_snapshot, t1_length=t1_length, progress=progress)
    data = np.array(log.rows, dtype=float)
    cols = {k: data[:, i].copy() for i, k in enumerate(HISTORY_COLUMNS)}
    snaps = tuple(log.snapshots)
    if not snaps or snaps[-1].t < cols["t"][-1]:
        snaps = snaps + (_snapshot(cols["t"][-1], final),)
    success = log.reached_equilibrium or t_end is not None
    return SimResult(model=key, params=params, geometry=geometry, columns=cols,
                     snapshots=snaps, success=success,
                     reached_equilibrium=log.reached_equilibrium, message=log.message,
                     n_steps=log.n_steps, events={k: list(v) for k, v in log.events.items()})
