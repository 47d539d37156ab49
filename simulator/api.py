"""The one entry function, :func:`simulate`."""

from __future__ import annotations

import math

from .params import Geometry, Params
from .result import SimResult

#: Model names (the CLI spells them in lower case; either case is accepted).
MODELS = ("vfst", "vf", "st", "ds")


def simulate(model: str = "vfst", params: Params | None = None,
             geometry: Geometry | None = None, *, t_end: float | None = None,
             snapshot_times=(), eq_tol: float = 1e-7, t_max: float = 200.0) -> SimResult:
    r"""Relax the five-film, four-pin device after a T1.

    Parameters
    ----------
    model : {"vfst", "vf", "st", "ds"}
        ``"vfst"``: the paper's VF+ST (Eqs. 1-3, 5, 10-14). ``"vf"``: Viscous Froth with
        gamma = 1. ``"st"``: surfactant transport with each film kept straight between vertex
        and pin. ``"ds"``: Durand & Stone, reconstructed (see :mod:`simulator.ds`).
    params : Params, optional
        Dimensionless parameters and discretisation switches (default ``Params()``).
    geometry : Geometry, optional
        Pins and initial new-film length (default ``Geometry()``: w = sqrt(3), l0 = 0.05).
    t_end : float, optional
        Stop at this dimensionless time. If None, run until equilibrium (max point speed and
        max |dN/dt| below ``eq_tol``; for DS, |dl1/dt| < ``eq_tol``) or ``t_max``.
    snapshot_times : sequence of float
        Times at which to keep film shapes (:class:`~simulator.result.Snapshot`).
    eq_tol : float
        Equilibrium tolerance on the speed (units of d1 / T_lambda).
    t_max : float
        Hard upper limit on the time when running to equilibrium.

    Returns
    -------
    SimResult
        History DataFrame (``.history``), snapshots, ``l1_final``, ``time_to_fraction(p)``,
        ``success`` and ``message``.

    Raises
    ------
    ValueError
        Unknown model or invalid inputs (naming the parameter and its allowed range).
    SimulationError
        The run blew up numerically (with the time and the offending quantity).
    """
    key = str(model).lower()
    if key not in MODELS:
        raise ValueError(f"model must be one of {MODELS}, got {model!r}")
    params = Params() if params is None else params
    geometry = Geometry() if geometry is None else geometry
    if not isinstance(params, Params):
        raise ValueError(f"params must be a simulator.Params, got {type(params).__name__}")
    if not isinstance(geometry, Geometry):
        raise ValueError(f"geometry must be a simulator.Geometry, got {type(geometry).__name__}")
    if t_end is not None and not (math.isfinite(float(t_end)) and float(t_end) > 0):
        raise ValueError(f"t_end must be a finite time > 0 (units of T_lambda) or None (run to "
                         f"equilibrium), got {t_end!r}")
    if not (math.isfinite(float(eq_tol)) and float(eq_tol) > 0):
        raise ValueError(f"eq_tol must be > 0, got {eq_tol!r}")
    if any(not math.isfinite(float(x)) for x in snapshot_times):
        raise ValueError(f"snapshot_times must be finite times, got {list(snapshot_times)!r}")
    if not (math.isfinite(float(t_max)) and float(t_max) > 0):
        raise ValueError(f"t_max must be a finite time > 0 (units of T_lambda), got {t_max!r}")
    if key == "ds":
        from .ds import simulate_ds

        return simulate_ds(params, geometry, t_end=t_end, snapshot_times=snapshot_times,
                           eq_tol=eq_tol, t_max=t_max)
    from .films import simulate_films

    return simulate_films(key, params, geometry, t_end=t_end, snapshot_times=snapshot_times,
                          eq_tol=eq_tol, t_max=t_max)
