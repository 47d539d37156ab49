"""The result object returned by :func:`simulator.simulate`."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .params import Geometry, Params

#: Columns of :attr:`SimResult.history`, in order, with their meaning (all dimensionless).
HISTORY_COLUMNS: dict[str, str] = {
    "t": "time (units of T_lambda; DS: mu*/gamma_eq)",
    "l1": "arc length of the new film",
    "l1_chord": "distance between the two three-fold vertices",
    "l2": "arc length of the lateral film on the +y side of the right vertex",
    "alpha_deg": "angle between the lateral film's vertex segment and the new film's axis "
    "(60 deg at Plateau equilibrium)",
    "Gamma1_mean": "mean concentration on the new film (molecules / length)",
    "gamma1_mean": "length-weighted mean tension on the new film",
    "Gamma2_mean": "mean concentration on the lateral film",
    "gamma2_mean": "length-weighted mean tension on the lateral film",
    "Gamma1_vertex": "concentration of the new-film segment touching the right vertex",
    "gamma1_vertex": "tension of that segment",
    "Gamma2_vertex": "concentration of the lateral-film segment touching the right vertex",
    "gamma2_vertex": "tension of that segment",
    "N_total": "total number of surfactant molecules on all films",
}


@dataclass(frozen=True)
class Snapshot:
    """Film shapes at one time.

    Attributes
    ----------
    t : float
        Dimensionless time.
    films : tuple of (n_i, 2) arrays
        Each film as a polyline, in units of d1. Order: new film (left vertex to right vertex),
        then the lateral films left-bottom, left-top, right-bottom, right-top (vertex to pin).
    Gamma : tuple of (n_i - 1,) arrays
        Concentration of each segment of each film (units of Gamma_eq).
    names : tuple of str
        Film names, same order as ``films``.
    """

    t: float
    films: tuple
    Gamma: tuple
    names: tuple = ("l1", "left-bottom", "left-top", "right-bottom", "right-top")


@dataclass(frozen=True)
class SimResult:
    """Outcome of one relaxation.

    Attributes
    ----------
    model : str
        ``"vfst"``, ``"vf"``, ``"st"`` or ``"ds"``.
    params, geometry
        The inputs.
    columns : dict of str -> ndarray
        The history, one array per entry of :data:`HISTORY_COLUMNS`, one value per recorded step.
    snapshots : tuple of Snapshot
        Film shapes at the requested times (and at the end).
    success : bool
        True if the run reached ``t_end`` or equilibrium without numerical trouble.
    reached_equilibrium : bool
        True if the run stopped because the equilibrium tolerance was met.
    message : str
        Human-readable reason for stopping.
    n_steps : int
        Accepted time steps.
    events : dict of str -> list of float
        Times of topological and remeshing events, e.g. ``{"t1": [...], "split": [...],
        "merge": [...]}``.
    """

    model: str
    params: Params
    geometry: Geometry
    columns: dict
    snapshots: tuple = ()
    success: bool = True
    reached_equilibrium: bool = False
    message: str = ""
    n_steps: int = 0
    events: dict = field(default_factory=dict)

    @property
    def t(self) -> np.ndarray:
        return self.columns["t"]

    @property
    def l1(self) -> np.ndarray:
        return self.columns["l1"]

    @property
    def history(self):
        """The history as a pandas DataFrame (pandas is imported only here)."""
        import pandas as pd

        return pd.DataFrame({k: self.columns[k] for k in HISTORY_COLUMNS if k in self.columns})

    @property
    def l1_final(self) -> float:
        """Last recorded l1 (the equilibrium length if :attr:`reached_equilibrium`)."""
        return float(self.columns["l1"][-1])

    def l1_at(self, t) -> np.ndarray:
        """l1 interpolated at times ``t`` (dimensionless).

        Times past the end of the run give ``l1_final`` if equilibrium was reached, else NaN.
        Times before 0 give NaN.
        """
        t = np.asarray(t, dtype=float)
        ts, ls = self.columns["t"], self.columns["l1"]
        out = np.interp(t, ts, ls)
        if not self.reached_equilibrium:
            out = np.where(t > ts[-1], np.nan, out)
        return np.where(t < ts[0], np.nan, out)

    def time_to_fraction(self, p: float, l1_final: float | None = None) -> float:
        """First time at which l1 reaches the fraction ``p`` of its final length.

        ``p = 0.8`` is the paper's t80. Between recorded steps, the shape-preserving cubic
        through them (:func:`simulator.timescale.crossing_time` with ``smooth=True``).

        Parameters
        ----------
        p : float
            Fraction in (0, 1].
        l1_final : float, optional
            The final length (units of d1). Default: the run's last l1, which is the final
            length only if the run reached equilibrium.

        Raises
        ------
        ValueError
            If ``p`` is not in (0, 1], l1 never reaches ``p * l1_final``, or the run stopped
            before equilibrium (``t_end`` / ``t_max``) and no ``l1_final`` is given (its last
            l1 is not the final length: the time would be silently too early).
        """
        if not 0 < p <= 1:
            raise ValueError(f"p must be in (0, 1], got {p!r}")
        ts, ls = self.columns["t"], self.columns["l1"]
        if l1_final is None:
            if not self.reached_equilibrium:
                raise ValueError(
                    f"the run stopped at t = {float(ts[-1]):.6g} before equilibrium, so its "
                    f"last l1 is not the final length; run to equilibrium (t_end=None) or "
                    f"give l1_final (e.g. Geometry.l1_equilibrium_estimate())")
            l1_final = self.l1_final
        target = p * float(l1_final)
        if not np.any(ls >= target):
            raise ValueError(f"l1 never reaches {p:g} of its final length in this run")
        from .timescale import crossing_time

        return crossing_time(ts, ls, target, smooth=True)
