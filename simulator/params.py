"""Dimensionless parameters and device geometry for the T1 relaxation.

Units (paper, Sec. "Dimensionless variables"): lengths in d1 (fixed-pin spacing), tensions in
gamma_eq, concentrations in Gamma_eq, time in T_lambda = lambda d1^2 / gamma_eq (for the DS model,
mu*/gamma_eq).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

TRANSFER_FORMS = ("symmetric", "cyclic")
VERTEX_DRAGS = ("normal", "sum", "half")


def _check_finite(name: str, value: float) -> float:
    if isinstance(value, bool):  # (float(True) is 1.0: a flag passed by mistake)
        raise ValueError(f"{name} must be a number, got {value!r}")
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a number, got {value!r}") from None
    if not math.isfinite(v):
        raise ValueError(f"{name} must be finite, got {value!r}")
    return v


@dataclass(frozen=True)
class Params:
    r"""Dimensionless VF+ST parameters and discretisation switches.

    Parameters
    ----------
    E_hat : float
        Gibbs elasticity over equilibrium tension, :math:`\hat E = E/\gamma_{eq}`; allowed
        ``E_hat >= 0``.
    mu_hat : float
        Surface (surfactant) drag over plate drag, :math:`\hat\mu = \mu/\lambda`; allowed
        ``mu_hat > 0``.
    Dm_hat : float or None
        Vertex-transfer coefficient :math:`\hat D_m` (paper Eq. 14). ``None`` (default) couples it
        as in the paper, :math:`\hat D_m = 1/\hat\mu`; any value ``>= 0`` decouples it
        (0 switches transfer off).
    transfer : {"symmetric", "cyclic"}
        Form of the vertex transfer. ``"cyclic"`` is the paper's Eq. 14 with its cyclic
        operator (k = i + 1 with films labelled 1 = new film, 2 = lateral film on the +y side,
        3 = lateral film on the -y side); it feeds the new film from one lateral film only and
        breaks the up/down symmetry. ``"symmetric"`` (default) is
        :math:`dN_i/dt = (\hat D_m/2)\sum_{k\ne i}(\gamma_i-\gamma_k)`, exactly the symmetric part
        of the cyclic operator, and keeps the mirror symmetry of the device. Both are driven by
        the tensions extrapolated to the vertex from each film's two nearest segments, where
        Eq. 14 takes the vertex segment's own tension: the same continuum limit (an
        independent code with the segment's own tension converges onto ours, session 11).
    vertex_drag : {"normal", "sum", "half"}
        Drag on a three-fold vertex. ``"sum"`` is the paper's Eq. 10 (net tension divided by the
        sum of the three adjacent segment lengths); ``"half"`` divides by half that sum (the
        interior-point analogue). ``"normal"`` (default) applies the plate drag to the normal
        motion of the three adjacent half-segments (no tangential drag), as at an interior
        point. All three converge to the same limit. Measured orders in the segment length:
        ``"normal"`` 1.7 for vf (t80) and about 1 for vfst (t50, where the surfactant terms are
        first order); ``"sum"`` and ``"half"`` about 1 with larger error constants (at the
        default h = 0.02, vfst t50 is up to 2.6 % off with ``"normal"``, 14-18 % with the
        paper-literal ``"sum"`` and ``"cyclic"``; docs/simulator.md).
    seg_length : float
        Target segment length h (in d1). Segments are split above ``l_max`` and merged below
        ``l_min`` (see the integrator docs for the exact bounds).
    rtol : float
        Relative local error tolerance of the time integrator (default 1e-4: t80 changes by
        0.02 % (vfst) and 0.07 % (vf) from 1e-5, at half the cost).
    """

    E_hat: float = 1.0
    mu_hat: float = 1.0
    Dm_hat: float | None = None
    transfer: str = "symmetric"
    vertex_drag: str = "normal"
    seg_length: float = 0.02
    rtol: float = 1e-4

    def __post_init__(self):
        E = _check_finite("E_hat", self.E_hat)
        if E < 0:
            raise ValueError(f"E_hat must be >= 0 (E/gamma_eq), got {self.E_hat!r}")
        mu = _check_finite("mu_hat", self.mu_hat)
        if mu <= 0:
            raise ValueError(f"mu_hat must be > 0 (mu/lambda), got {self.mu_hat!r}")
        if self.Dm_hat is not None:
            Dm = _check_finite("Dm_hat", self.Dm_hat)
            if Dm < 0:
                raise ValueError(
                    f"Dm_hat must be >= 0 or None (coupled 1/mu_hat), got {self.Dm_hat!r}"
                )
        if self.transfer not in TRANSFER_FORMS:
            raise ValueError(f"transfer must be one of {TRANSFER_FORMS}, got {self.transfer!r}")
        if self.vertex_drag not in VERTEX_DRAGS:
            raise ValueError(
                f"vertex_drag must be one of {VERTEX_DRAGS}, got {self.vertex_drag!r}"
            )
        h = _check_finite("seg_length", self.seg_length)
        if not 0 < h <= 0.5:
            raise ValueError(
                f"seg_length must be in (0, 0.5] (units of d1), got {self.seg_length!r}"
            )
        r = _check_finite("rtol", self.rtol)
        if not 0 < r < 0.1:
            raise ValueError(f"rtol must be in (0, 0.1), got {self.rtol!r}")

    @property
    def Dm(self) -> float:
        """The transfer coefficient actually used: ``Dm_hat`` or, if coupled, ``1/mu_hat``."""
        return 1.0 / self.mu_hat if self.Dm_hat is None else float(self.Dm_hat)

    def replace(self, **changes) -> Params:
        """A copy with some fields changed (validated again)."""
        from dataclasses import replace

        return replace(self, **changes)


def _default_pins(w: float) -> np.ndarray:
    return np.array([[-w / 2, -0.5], [-w / 2, 0.5], [w / 2, -0.5], [w / 2, 0.5]], dtype=float)


@dataclass(frozen=True)
class Geometry:
    """The four pins and the new film right after the T1, in units of d1.

    Parameters
    ----------
    pins : (4, 2) array
        Pin positions in the order ``[left-bottom, left-top, right-bottom, right-top]``: the left
        pair are the fixed pins (spacing d1 = 1 in the symmetric device), the right pair sit on
        the sliding rod. Default: ``(±w/2, ±1/2)`` with ``w = sqrt(3)``.
    l0 : float
        Length of the new film l1 right after the T1 (default 0.05). The new film starts
        centred between the pair midpoints, along the line joining them.

    Notes
    -----
    Use :meth:`symmetric` for the ideal device of width ``w = d2/d1`` and :meth:`from_pins` for a
    measured, slightly asymmetric one.
    """

    pins: np.ndarray = field(default_factory=lambda: _default_pins(math.sqrt(3.0)))
    l0: float = 0.05

    def __post_init__(self):
        pins = np.array(self.pins, dtype=float)
        if pins.shape != (4, 2):
            raise ValueError(f"pins must have shape (4, 2), got {pins.shape}")
        if not np.all(np.isfinite(pins)):
            raise ValueError("pins must be finite numbers")
        pins.setflags(write=False)
        object.__setattr__(self, "pins", pins)
        l0 = _check_finite("l0", self.l0)
        if l0 <= 0:
            raise ValueError(f"l0 (initial new-film length) must be > 0, got {self.l0!r}")
        # a pair of coincident pins, or pairs on top of each other, is no device (w would be
        # 0/0 or 0: NaN slips through the comparison below)
        gap = (float(np.linalg.norm(pins[1] - pins[0])), float(np.linalg.norm(pins[3] - pins[2])))
        mid = float(np.linalg.norm(0.5 * (pins[2] + pins[3]) - 0.5 * (pins[0] + pins[1])))
        if min(gap) <= 0 or mid <= 0:
            raise ValueError(f"pins must form two pairs of distinct pins, the pairs apart "
                             f"(pair spacings {gap[0]:.6g}, {gap[1]:.6g}; pair distance "
                             f"{mid:.6g}), got {pins.tolist()}")
        # Equilibrium exists only if the lateral films can meet at 120 degrees: w > 1/sqrt(3).
        w = self.w
        if not w > 1 / math.sqrt(3.0):
            raise ValueError(
                f"pin spacing ratio w = d2/d1 = {w:.6g} has no post-T1 equilibrium; "
                f"need w > 1/sqrt(3) = {1 / math.sqrt(3.0):.6f}"
            )
        lf = self.l1_equilibrium_estimate()
        if l0 >= lf:
            raise ValueError(
                f"l0 = {l0:.6g} must be shorter than the final new-film length "
                f"(about {lf:.6g} for w = {w:.6g}); allowed range 0 < l0 < {lf:.6g}"
            )

    @classmethod
    def symmetric(cls, w: float = math.sqrt(3.0), l0: float = 0.05) -> Geometry:
        """Ideal device: pins at ``(±w/2, ±1/2)``, ``w = d2/d1``."""
        w = _check_finite("w", w)
        if w <= 1 / math.sqrt(3.0):
            raise ValueError(
                f"w = d2/d1 = {w:.6g} has no post-T1 equilibrium; need w > 1/sqrt(3) = "
                f"{1 / math.sqrt(3.0):.6f}"
            )
        return cls(pins=_default_pins(w), l0=l0)

    @classmethod
    def from_pins(cls, pins, l0: float = 0.05) -> Geometry:
        """A measured device, pins in units of d1 in the order of :class:`Geometry`."""
        return cls(pins=np.asarray(pins, dtype=float), l0=l0)

    @property
    def w(self) -> float:
        """Distance between the pair midpoints over the mean pair spacing (``d2/d1``)."""
        p = self.pins
        left, right = 0.5 * (p[0] + p[1]), 0.5 * (p[2] + p[3])
        d1 = 0.5 * (np.linalg.norm(p[1] - p[0]) + np.linalg.norm(p[3] - p[2]))
        return float(np.linalg.norm(right - left) / d1)

    def l1_equilibrium_estimate(self) -> float:
        """Final l1 of the symmetric device of the same ``w``: ``w - 1/sqrt(3)`` (in d1)."""
        return self.w - 1 / math.sqrt(3.0)

    def initial_vertices(self) -> np.ndarray:
        """(2, 2) positions of the left and right vertex right after the T1."""
        p = self.pins
        left, right = 0.5 * (p[0] + p[1]), 0.5 * (p[2] + p[3])
        centre = 0.25 * p.sum(axis=0)
        e = (right - left) / np.linalg.norm(right - left)
        return np.array([centre - 0.5 * self.l0 * e, centre + 0.5 * self.l0 * e])
