r"""Calibration: pins in the image, pixel scale, and the device's own frame.

The device frame (metres): origin at the midpoint of the two fixed pins, x axis towards the
midpoint of the sliding pair, y axis towards the fixed "top" pin. d1 (default 0.04 m) is the
fixed-pin spacing and sets the scale; d2 is measured (distance between the pair midpoints).

Two maps from image pixels to the device frame:

* ``"similarity"``: rotation + uniform scale (camera square to the plates, any roll angle);
* ``"homography"``: a projective map sending the four pins to the rectangle
  ``(0, ±d1/2), (d2, ±d1/2)``. d2 is then not readable from the pixel distances; it is
  recovered from the rectangle's image with the standard single-view metrology for a plane
  rectangle (square pixels, principal point at the image centre; Zhang & He 2007): the
  orthogonality of the rectangle's sides gives the focal length, which gives the aspect ratio.
  Mild perspective makes that estimate tend smoothly to the affine one.

``"auto"`` picks the homography when the pins' quadrilateral departs from a rectangle by more
than ``auto_tol`` (relative difference of the pair spacings, or of the diagonals), else the
similarity. When the pins are outside the frame (tight high-speed crops) use
:func:`calibration_from_scale`, or a calibration saved from another frame of the same set-up.
"""

from __future__ import annotations

import functools
import itertools
import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .compiled import njit as _njit
from .detect import _nb_bilinear
from .errors import InputError

PIN_NAMES = ("left-bottom", "left-top", "right-bottom", "right-top")


@dataclass(frozen=True)
class Calibration:
    """Image -> device-frame map and the device's dimensions.

    Attributes
    ----------
    H : (3, 3) ndarray
        Homography from image px (x right, y down, pixel centres at integers) to device metres.
    px_per_m : float
        Pixel scale (px/m): fixed-pin spacing in px over ``d1_m`` (or as given).
    d1_m : float
        Fixed-pin spacing (m).
    d2_m : float
        Distance between the two pin pairs' midpoints (m); NaN if unknown (scale-only
        calibration without ``d2_m``).
    pins_px : (4, 2) ndarray
        Pins in image px in the order :data:`PIN_NAMES` (fixed pair first); NaN if not seen.
    pin_radius_px : float
        Mean pin radius (px); NaN if not seen.
    mode : str
        ``"similarity"``, ``"homography"`` or ``"scale"``.
    image_shape : tuple of int
        (height, width) of the calibrated frames (px).
    source : str
        Where the calibration came from.
    """

    H: np.ndarray
    px_per_m: float
    d1_m: float
    d2_m: float
    pins_px: np.ndarray = field(default_factory=lambda: np.full((4, 2), np.nan))
    pin_radius_px: float = math.nan
    mode: str = "similarity"
    image_shape: tuple = (0, 0)
    source: str = ""

    def __post_init__(self):
        H = np.array(self.H, dtype=float)
        if H.shape != (3, 3) or not np.all(np.isfinite(H)):
            raise ValueError("H must be a finite 3x3 matrix")
        H.setflags(write=False)
        object.__setattr__(self, "H", H)
        P = np.array(self.pins_px, dtype=float).reshape(4, 2)
        P.setflags(write=False)
        object.__setattr__(self, "pins_px", P)
        if not (self.px_per_m > 0 and math.isfinite(self.px_per_m)):
            raise ValueError(f"px_per_m must be > 0, got {self.px_per_m!r}")
        if not (self.d1_m > 0 and math.isfinite(self.d1_m)):
            raise ValueError(f"d1_m must be > 0, got {self.d1_m!r}")

    @property
    def w(self) -> float:
        """d2/d1 (dimensionless; NaN if d2 is unknown)."""
        return self.d2_m / self.d1_m

    @property
    def has_pins(self) -> bool:
        return bool(np.all(np.isfinite(self.pins_px)))

    @property
    def H_inv(self) -> np.ndarray:
        return np.linalg.inv(self.H)

    def to_device(self, pts_px) -> np.ndarray:
        """Image px (n, 2) -> device metres (n, 2)."""
        return _apply(self.H, pts_px)

    def to_image(self, pts_m) -> np.ndarray:
        """Device metres (n, 2) -> image px (n, 2)."""
        return _apply(self.H_inv, pts_m)

    def local_px_per_m(self, pt_px) -> float:
        """Scale (px/m) of the map at an image point (differs from ``px_per_m`` under
        perspective)."""
        p = np.asarray(pt_px, float).reshape(1, 2)
        e = 0.5
        a = self.to_device(np.vstack([p + [-e, 0], p + [e, 0], p + [0, -e], p + [0, e]]))
        J = np.array([(a[1] - a[0]) / (2 * e), (a[3] - a[2]) / (2 * e)])
        return float(1.0 / math.sqrt(abs(np.linalg.det(J))))

    def pins_m(self) -> np.ndarray:
        """Pins in device metres (NaN if not seen)."""
        if not self.has_pins:
            return np.full((4, 2), np.nan)
        return self.to_device(self.pins_px)

    def to_dict(self) -> dict:
        return {"format": "foamt1-calibration", "H_px_to_m": self.H.tolist(),
                "px_per_m": self.px_per_m, "d1_m": self.d1_m,
                "d2_m": None if not math.isfinite(self.d2_m) else self.d2_m,
                "w": None if not math.isfinite(self.w) else self.w,
                "pins_px": None if not self.has_pins else self.pins_px.tolist(),
                "pins_m": None if not self.has_pins else self.pins_m().tolist(),
                "pin_names": list(PIN_NAMES),
                "pin_radius_px": None if not math.isfinite(self.pin_radius_px)
                else self.pin_radius_px,
                "mode": self.mode, "image_shape": list(self.image_shape), "source": self.source}

    @classmethod
    def from_dict(cls, d: dict) -> Calibration:
        pins = d.get("pins_px")
        return cls(H=np.array(d["H_px_to_m"], float), px_per_m=float(d["px_per_m"]),
                   d1_m=float(d["d1_m"]),
                   d2_m=math.nan if d.get("d2_m") is None else float(d["d2_m"]),
                   pins_px=np.full((4, 2), np.nan) if pins is None else np.array(pins, float),
                   pin_radius_px=math.nan if d.get("pin_radius_px") is None
                   else float(d["pin_radius_px"]),
                   mode=str(d.get("mode", "similarity")),
                   image_shape=tuple(d.get("image_shape") or (0, 0)),
                   source=str(d.get("source", "")))

    def save(self, path) -> Path:
        """Write the calibration JSON atomically."""
        from .atomic import write_text_atomic

        write_text_atomic(path, json.dumps(self.to_dict(), indent=2))
        return Path(path)


def load_calibration(path) -> Calibration:
    """Read a calibration JSON written by :meth:`Calibration.save` (or the ``calibration``
    block of an l1 sidecar)."""
    p = Path(path)
    if not p.exists():
        raise InputError("calibration file not found", where=str(p))
    try:
        d = json.loads(p.read_text(encoding="utf-8"))
    except (OSError, json.JSONDecodeError) as exc:
        raise InputError(f"calibration is not valid JSON ({exc})", where=str(p)) from None
    if d.get("format") == "foamt1-l1" and "calibration" in d:
        d = d["calibration"]
    if d.get("format") != "foamt1-calibration":
        raise InputError("not a foamt1 calibration file", where=str(p),
                         fix="write one with `foamt1 extract ... --save-calibration FILE`")
    try:
        return Calibration.from_dict(d)
    except (KeyError, TypeError, ValueError) as exc:
        raise InputError(f"calibration file is incomplete ({exc})", where=str(p)) from None


def _apply(H: np.ndarray, pts) -> np.ndarray:
    pts = np.asarray(pts, dtype=float).reshape(-1, 2)
    q = pts @ H[:, :2].T + H[:, 2]
    return q[:, :2] / q[:, 2:3]


# --------------------------------------------------------------------------- construction
def order_pins(pts_px, fixed_side: str = "left") -> np.ndarray:
    """Order four pin centres as :data:`PIN_NAMES`.

    The two pairs are the quadrilateral's two shorter opposite sides (the device is wider than
    high, d2 > d1, in the T1 regime w ~ sqrt(3)); the fixed pair is the one on ``fixed_side``
    of the image (``"left"``, ``"right"``, ``"top"`` or ``"bottom"``). Within a pair, "top" is
    the pin on the left of the fixed -> sliding direction as seen in the image.
    """
    P = np.asarray(pts_px, float).reshape(4, 2)
    # cyclic order around the centroid
    c = P.mean(axis=0)
    ang = np.arctan2(P[:, 1] - c[1], P[:, 0] - c[0])
    Q = P[np.argsort(ang)]
    sides = [np.linalg.norm(Q[(i + 1) % 4] - Q[i]) for i in range(4)]
    # short sides: (0,1)&(2,3) or (1,2)&(3,0)
    if sides[0] + sides[2] <= sides[1] + sides[3]:
        pairs = [(Q[0], Q[1]), (Q[2], Q[3])]
    else:
        pairs = [(Q[1], Q[2]), (Q[3], Q[0])]
    mids = [0.5 * (a + b) for a, b in pairs]
    key = {"left": lambda m: m[0], "right": lambda m: -m[0], "top": lambda m: m[1],
           "bottom": lambda m: -m[1]}
    if fixed_side not in key:
        raise ValueError(f"fixed_side must be one of {sorted(key)}, got {fixed_side!r}")
    axis = np.array([1.0, 0.0]) if fixed_side in ("left", "right") else np.array([0.0, 1.0])
    sep = mids[1] - mids[0]
    if abs(float(sep @ axis)) < 0.1 * float(np.linalg.norm(sep)):
        # the pairs lie across the side asked for (device turned by 84-96 degrees): which pair
        # is on that side cannot be told from the image
        other = ("top or bottom" if fixed_side in ("left", "right") else "left or right")
        raise InputError(
            f"the two pin pairs are not side by side along the image's "
            f"{'x' if fixed_side in ('left', 'right') else 'y'} axis, so the fixed pair "
            f"cannot be on the {fixed_side} (the device is turned by about 90 degrees, or "
            f"the pairs are closer to each other than the pins of a pair: d2 < d1, which "
            f"foamt1 does not support; it pairs the pins assuming d2 > d1, as after a T1 with "
            f"the rod pushed past w = sqrt(3))", where="pins",
            fix=f"if the device is turned, say where the fixed pair is: --fixed-side {other}")
    i_fixed = int(np.argmin([key[fixed_side](m) for m in mids]))
    fixed, sliding = pairs[i_fixed], pairs[1 - i_fixed]
    ex = mids[1 - i_fixed] - mids[i_fixed]
    ex = ex / np.linalg.norm(ex)
    up = np.array([ex[1], -ex[0]])  # image y is down: this is "up" seen in the image

    def bt(pair):
        a, b = pair
        return (a, b) if np.dot(a - b, up) < 0 else (b, a)

    fb, ft = bt(fixed)
    sb, st = bt(sliding)
    return np.array([fb, ft, sb, st])


def homography_4pt(src, dst) -> np.ndarray:
    """Exact homography (float64) mapping four points ``src`` (4, 2) onto ``dst`` (4, 2)."""
    src = np.asarray(src, float).reshape(4, 2)
    dst = np.asarray(dst, float).reshape(4, 2)
    A, b = [], []
    for (x, y), (u, v) in zip(src, dst, strict=True):
        A.append([x, y, 1, 0, 0, 0, -u * x, -u * y])
        b.append(u)
        A.append([0, 0, 0, x, y, 1, -v * x, -v * y])
        b.append(v)
    h = np.linalg.solve(np.array(A), np.array(b))
    return np.append(h, 1.0).reshape(3, 3)


def _similarity_H(pins: np.ndarray, d1_m: float) -> tuple[np.ndarray, float, float]:
    o = 0.5 * (pins[0] + pins[1])
    m = 0.5 * (pins[2] + pins[3])
    ex = (m - o) / np.linalg.norm(m - o)
    up = np.array([ex[1], -ex[0]])
    s = float(np.linalg.norm(pins[1] - pins[0])) / d1_m  # px per m
    A = np.vstack([ex, up]) / s
    H = np.eye(3)
    H[:2, :2] = A
    H[:2, 2] = -A @ o
    d2 = float(np.linalg.norm(m - o)) / s
    return H, s, d2


def _rectangle_aspect(pins: np.ndarray, image_shape) -> float:
    """Width/height of the plane rectangle imaged as ``pins`` (order :data:`PIN_NAMES`):
    single-view metrology with square pixels and the principal point at the image centre."""
    h, w = image_shape
    c = np.array([(w - 1) / 2, (h - 1) / 2])
    unit = np.array([[0, 0], [0, 1], [1, 0], [1, 1]], float)  # (X to sliding, Y to top)
    G = homography_4pt(unit, pins - c)
    g1, g2 = G[:, 0], G[:, 1]
    den = g1[2] * g2[2]
    num = -(g1[0] * g2[0] + g1[1] * g2[1])
    f2 = num / den if abs(den) > 1e-15 else math.inf
    if not (f2 > 0) or f2 > (1e3 * max(h, w)) ** 2:
        f2 = math.inf  # affine limit: perspective too weak to resolve the focal length
    inv = 0.0 if math.isinf(f2) else 1.0 / f2
    n1 = (g1[0] ** 2 + g1[1] ** 2) * inv + g1[2] ** 2 if inv else g1[0] ** 2 + g1[1] ** 2
    n2 = (g2[0] ** 2 + g2[1] ** 2) * inv + g2[2] ** 2 if inv else g2[0] ** 2 + g2[1] ** 2
    return float(math.sqrt(n1 / n2))


def calibration_from_pins(pins_px, d1_m: float = 0.04, *, mode: str = "auto",
                          image_shape=(0, 0), pin_radius_px: float = math.nan,
                          auto_tol: float = 0.005, source: str = "") -> Calibration:
    """Calibration from the four pin centres (px, order :data:`PIN_NAMES`).

    Parameters
    ----------
    pins_px : (4, 2) array
        Pin centres in image px.
    d1_m : float
        Fixed-pin spacing (m), default 0.04.
    mode : {"auto", "similarity", "homography"}
        See the module docstring.
    image_shape : (height, width)
        Needed for ``"homography"`` (principal point at the centre).
    auto_tol : float
        Relative tolerance on the rectangle shape for ``"auto"``.
    """
    pins = np.asarray(pins_px, float).reshape(4, 2)
    if not np.all(np.isfinite(pins)):
        raise ValueError("pins_px must be finite")
    d1_m = float(d1_m)
    if not (d1_m > 0 and math.isfinite(d1_m)):
        raise InputError(f"d1 must be a positive length in metres, got {d1_m!r}",
                         where="--d1", fix="e.g. --d1 0.04 for 4 cm")
    if mode not in ("auto", "similarity", "homography"):
        raise ValueError(f"mode must be auto, similarity or homography, got {mode!r}")
    if mode == "auto":
        s_fixed = np.linalg.norm(pins[1] - pins[0])
        s_slide = np.linalg.norm(pins[3] - pins[2])
        diag1 = np.linalg.norm(pins[3] - pins[0])
        diag2 = np.linalg.norm(pins[2] - pins[1])
        dev = max(abs(s_fixed - s_slide) / s_fixed, abs(diag1 - diag2) / diag1)
        mode = "homography" if dev > auto_tol and image_shape[0] > 0 else "similarity"
    H, s, d2 = _similarity_H(pins, d1_m)
    if mode == "homography":
        if not image_shape[0]:
            raise ValueError("homography mode needs image_shape")
        d2 = _rectangle_aspect(pins, image_shape) * d1_m
        dev_pins = np.array([[0, -d1_m / 2], [0, d1_m / 2], [d2, -d1_m / 2], [d2, d1_m / 2]],
                            np.float64)
        H = homography_4pt(pins, dev_pins)
    return Calibration(H=H, px_per_m=s, d1_m=d1_m, d2_m=float(d2), pins_px=pins,
                       pin_radius_px=float(pin_radius_px), mode=mode,
                       image_shape=tuple(int(v) for v in image_shape), source=source)


def calibration_from_scale(px_per_m: float, d1_m: float = 0.04, *, d2_m: float | None = None,
                           rotation_deg: float = 0.0, origin_px=(0.0, 0.0),
                           image_shape=(0, 0), source: str = "--scale") -> Calibration:
    """Calibration from a known pixel scale (pins outside the frame).

    Parameters
    ----------
    px_per_m : float
        Pixels per metre.
    d1_m : float
        Fixed-pin spacing (m).
    d2_m : float, optional
        Pair spacing (m) if known (the fit needs w = d2/d1); NaN otherwise.
    rotation_deg : float
        Angle of the device x axis (fixed -> sliding) from the image x axis, counter-clockwise
        as seen in the image.
    origin_px : (x, y)
        Image position of the device origin (only shifts the ``*_m`` coordinates).
    """
    s = float(px_per_m)
    if not (s > 0 and math.isfinite(s)):
        raise InputError(f"scale must be > 0 px per m, got {px_per_m!r}", where="--scale")
    th = math.radians(rotation_deg)
    ex = np.array([math.cos(th), -math.sin(th)])
    up = np.array([ex[1], -ex[0]])
    A = np.vstack([ex, up]) / s
    H = np.eye(3)
    H[:2, :2] = A
    H[:2, 2] = -A @ np.asarray(origin_px, float)
    return Calibration(H=H, px_per_m=s, d1_m=float(d1_m),
                       d2_m=math.nan if d2_m is None else float(d2_m), mode="scale",
                       image_shape=tuple(int(v) for v in image_shape), source=source)


# --------------------------------------------------------------------------- pin detection
def _as_u8(frame: np.ndarray) -> np.ndarray:
    if frame.dtype == np.uint8:
        return frame
    f = frame.astype(np.float32)
    lo, hi = np.percentile(f, [0.5, 99.5])
    return np.clip((f - lo) / max(hi - lo, 1e-9) * 255, 0, 255).astype(np.uint8)


def _rect_score(P: np.ndarray) -> float:
    """0 for a parallelogram (diagonals bisect each other and are equal); grows with the
    departure, relative to the size."""
    best = math.inf
    for (a, b), (c, d) in (((0, 1), (2, 3)), ((0, 2), (1, 3)), ((0, 3), (1, 2))):
        m1, m2 = 0.5 * (P[a] + P[b]), 0.5 * (P[c] + P[d])
        L1, L2 = np.linalg.norm(P[b] - P[a]), np.linalg.norm(P[d] - P[c])
        L = 0.5 * (L1 + L2)
        if L <= 0:
            continue
        best = min(best, (np.linalg.norm(m1 - m2) + abs(L1 - L2)) / L)
    return best


@functools.lru_cache(maxsize=1)
def _pin_sampling() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Constants of :func:`refine_pin` (read-only): the 90 ray directions, the sample offsets
    of the inside level (disc of radius 1/2, in units of the pin radius) and the 72 ring
    angles (the ring is at 1.6 r + 2 .. 2 r + 3)."""
    th = np.linspace(0, 2 * np.pi, 90, endpoint=False)
    dirs = np.c_[np.cos(th), np.sin(th)]
    gi = np.linspace(-0.5, 0.5, 7)
    disc = np.array([(x, y) for x in gi for y in gi if x * x + y * y <= 0.25])
    ring_th = np.linspace(0, 2 * np.pi, 72, endpoint=False)
    for a in (dirs, disc, ring_th):
        a.setflags(write=False)
    return dirs, disc, ring_th


def refine_pin(frame: np.ndarray, centre, radius: float, *,
               rounds: int = 2) -> tuple[np.ndarray, float]:
    """Sub-pixel pin centre and radius from the disc's edge.

    The disc contrast is normalised (inside level -> 1, surrounding ring -> 0); along 90 rays
    from the current centre the edge is where the normalised level crosses 1/2 (linear
    interpolation between samples 0.25 px apart). A circle is fitted to the edge points by
    least squares, dropping the rays that run along an attached film (edge too far out, more
    than 3 robust sigmas) — so films ending on the pin do not pull the centre. ``rounds``
    re-centrings (default 2).
    """
    c, r, _ = _refine_pin(frame, centre, radius, rounds)
    return c, r


def _refine_pin(frame, centre, radius, rounds) -> tuple[np.ndarray, float, int]:
    """:func:`refine_pin` and the number of rounds completed (0: no disc was found there, the
    centre and radius are returned as given)."""
    h, w = frame.shape[:2]
    c = np.array([float(centre[0]), float(centre[1])])
    r = float(radius)
    img = np.asarray(frame)  # converted to float32 per ROI only (no whole-frame copy)
    dirs, disc, ring_th = _pin_sampling()
    from . import detect as _de
    from .detect import _bilinear

    done = 0
    for _ in range(rounds):
        R = int(math.ceil(2.2 * r + 4))
        x0, x1 = max(int(c[0]) - R, 0), min(int(c[0]) + R + 1, w)
        y0, y1 = max(int(c[1]) - R, 0), min(int(c[1]) + R + 1, h)
        if x1 - x0 < 5 or y1 - y0 < 5:
            break
        roi = np.asarray(img[y0:y1, x0:x1], dtype=np.float32)
        if _de.USE_COMPILED:
            out = np.empty(4)
            try:
                if not _nb_pin_round(roi, c[0], c[1], r, disc, ring_th, dirs, float(x0),
                                     float(y0), out):
                    break
            except ZeroDivisionError:  # (edge points all in one place: no circle, no disc)
                break
            c, r = _unshadowed(roi, c, r, out[:2].copy(), float(out[2]), float(out[3]), x0, y0)
            done += 1
            continue
        pin_s = _bilinear(roi, c[0] - x0 + r * disc[:, 0], c[1] - y0 + r * disc[:, 1])
        rr_ = np.r_[1.6 * r + 2, 1.8 * r + 2.5, 2.0 * r + 3]
        RX = c[0] - x0 + rr_[:, None] * np.cos(ring_th)[None, :]
        RY = c[1] - y0 + rr_[:, None] * np.sin(ring_th)[None, :]
        okr_ = (RX >= 0) & (RX <= roi.shape[1] - 1) & (RY >= 0) & (RY <= roi.shape[0] - 1)
        if okr_.sum() < 8:
            break
        ring_s = _bilinear(roi, RX[okr_], RY[okr_])
        lv, bv = float(np.median(pin_s)), float(np.median(ring_s))
        if abs(lv - bv) < 1e-6:
            break
        rad = np.arange(0.3 * r, 1.8 * r + 2, 0.25)
        X = c[0] + dirs[:, 0:1] * rad[None, :] - x0
        Y = c[1] + dirs[:, 1:2] * rad[None, :] - y0
        v = (_bilinear(roi, X, Y) - bv) / (lv - bv)
        below = v < 0.5
        first = np.argmax(below, axis=1)
        okr = below.any(axis=1) & (first > 0)
        if okr.sum() < 12:
            break
        i = first[okr]
        rows = np.nonzero(okr)[0]
        v0, v1 = v[rows, i - 1], v[rows, i]
        frac = (v0 - 0.5) / np.where(v0 - v1 > 1e-9, v0 - v1, 1.0)
        re = rad[i - 1] + frac * (rad[i] - rad[i - 1])
        try:
            cc, rr, mad = _circle_fit(c + dirs[rows] * re[:, None])
        except np.linalg.LinAlgError:
            break
        c, r = _unshadowed(roi, c, r, cc, rr, mad, x0, y0)
        done += 1
    return c, float(r), done


#: edge points this far (robust sigma, px) off the fitted circle: the half-contrast edge is
#: not the disc's (a cast shadow): the disc is fitted to its sharp edge instead
#: (:func:`_sharp_edge_circle`). Plain, ringed, small, large and highlighted pins: 0.04-0.24.
SHADOW_MAD_PX = 0.5
#: ... tried only where the fit stayed within this many radii of where the round started (a
#: shadow pulls it by up to ~0.25 radius; a disc refined from a place it has moved away from
#: gives scattered edges too, and is left as it is: ~0.05 ms a try compiled, ~0.7 numpy)
SHADOW_REACH = 0.35


def _circle_fit(pts: np.ndarray) -> tuple[np.ndarray, float, float]:
    """Algebraic circle fit with 3-robust-sigma rejection (the rays along an attached film):
    ``(centre, radius, robust sigma of the kept residuals)``."""
    keep = np.ones(len(pts), bool)
    cc, rr, mad = pts.mean(axis=0), 0.0, math.inf
    for _ in range(3):
        # |p - cc|^2 = rr^2 by least squares in coordinates centred on the points' mean
        # (well-conditioned 3x3 normal equations)
        q = pts[keep]
        qm = q.mean(axis=0)
        qc = q - qm
        A = np.empty((len(q), 3))
        A[:, :2] = 2.0 * qc
        A[:, 2] = 1.0
        sol = np.linalg.solve(A.T @ A, A.T @ (qc * qc).sum(axis=1))
        cc = sol[:2] + qm
        rr = math.sqrt(max(sol[2] + sol[:2] @ sol[:2], 0.0))
        res = np.hypot(*(pts - cc).T) - rr
        mad = 1.4826 * float(np.median(np.abs(res[keep]))) + 1e-3
        new = np.abs(res) < 3 * mad
        if new.sum() < 12 or np.array_equal(new, keep):
            break
        keep = new
    return cc, rr, mad


def _unshadowed(roi, c_in, r_in: float, c, r: float, mad: float, x0: int, y0: int):
    """The round's fit ``(c, r)`` (from ``(c_in, r_in)``), or the sharp-edge fit where the
    half-contrast edge was no circle (:data:`SHADOW_MAD_PX`, :data:`SHADOW_REACH`)."""
    if mad > SHADOW_MAD_PX and math.dist(c, c_in) < SHADOW_REACH * r_in:
        from . import detect as _de

        if _de.USE_COMPILED:  # (the numpy reference: ~0.7 ms a try)
            out = np.empty(3)
            if _nb_sharp_edge(roi, float(c[0]), float(c[1]), float(r), float(mad),
                              _pin_sampling()[0], float(x0), float(y0), SHADOW_MAD_PX, out):
                return out[:2].copy(), float(out[2])
            return c, r
        return _sharp_edge_circle(roi, c, r, mad, x0, y0)
    return c, r


def _sharp_edge_circle(roi, c, r: float, mad: float, x0: int, y0: int):
    """The disc fitted to the first steep grey-level step along each ray instead of the
    half-contrast crossing, kept if it fits the edge points better than ``mad`` (px).

    A pin casting a shadow (oblique light) is a dark disc with a soft dark smear on one side:
    the half-contrast crossing runs out along the smear, and the fitted "disc" was the pin and
    its shadow (an independent renderer: centres 2.7-6.5 px toward the shadow, radius +15 %,
    w +0.1-0.3 %; the re-centring unstable enough to flag static pins as moved). The pin's own
    edge is the first steep step along every ray from the inside (the shadow's outer edge
    may be as steep, but lies beyond it).
    """
    from .detect import _bilinear

    dirs = _pin_sampling()[0]
    rad = np.arange(0.5 * r, 1.3 * r + 2.0, 0.25)
    X = c[0] + dirs[:, 0:1] * rad[None, :] - x0
    Y = c[1] + dirs[:, 1:2] * rad[None, :] - y0
    inside = (X >= 0) & (X <= roi.shape[1] - 1) & (Y >= 0) & (Y <= roi.shape[0] - 1)
    v = _bilinear(roi, np.clip(X, 0, roi.shape[1] - 1), np.clip(Y, 0, roi.shape[0] - 1))
    g = np.abs(v[:, 4:] - v[:, :-4])  # steps over 1 px, centred between the two samples
    g[~(inside[:, 4:] & inside[:, :-4])] = 0.0
    pos = 0.5 * (rad[4:] + rad[:-4])
    # the first step from the inside that is a local maximum and at least 0.4 of the ray's
    # steepest (the shadow's own outer edge can be the steeper one)
    peak = np.zeros_like(g, dtype=bool)
    peak[:, 1:-1] = (g[:, 1:-1] >= g[:, :-2]) & (g[:, 1:-1] >= g[:, 2:])
    peak &= g >= 0.4 * g.max(axis=1, keepdims=True)
    i = np.argmax(peak, axis=1)
    ok = peak.any(axis=1) & (i > 0) & (i < g.shape[1] - 1)
    rows = np.flatnonzero(ok)
    if len(rows) < 12:
        return c, r
    i = i[rows]
    gm, g0, gp = g[rows, i - 1], g[rows, i], g[rows, i + 1]
    den = gm - 2.0 * g0 + gp
    d = np.where(den < -1e-12, 0.5 * (gm - gp) / np.where(den < -1e-12, den, -1.0), 0.0)
    re = pos[i] + np.clip(d, -0.5, 0.5) * 0.25
    cc, rr, m2 = _circle_fit(c + dirs[rows] * re[:, None])
    # (a clean circle, or nothing: a smeared pin's steep steps are no circle either)
    if not (m2 < min(0.5 * mad, SHADOW_MAD_PX) and 0.5 * r < rr < 1.5 * r):
        return c, r
    return cc, rr


@_njit
def _nb_sharp_edge(roi, cx, cy, r, mad, dirs, x0, y0, mad_max, out):
    """:func:`_sharp_edge_circle`, compiled (same steps; the circle fit's sums in another
    order). Writes the fitted ``(cx, cy, r)`` to ``out``; False where the reference keeps
    the circle it was given."""
    hh, ww = roi.shape
    rad = np.arange(0.5 * r, 1.3 * r + 2.0, 0.25)
    nr = rad.shape[0]
    ng = nr - 4
    nray = dirs.shape[0]
    if ng < 3:
        return False
    v = np.empty(nr)
    ins = np.empty(nr, np.bool_)
    g = np.empty(ng)
    px = np.empty(nray)
    py = np.empty(nray)
    npt = 0
    for k in range(nray):
        for i in range(nr):
            X = cx + dirs[k, 0] * rad[i] - x0
            Y = cy + dirs[k, 1] * rad[i] - y0
            ins[i] = X >= 0 and X <= ww - 1 and Y >= 0 and Y <= hh - 1
            v[i] = _nb_bilinear(roi, min(max(X, 0.0), ww - 1.0), min(max(Y, 0.0), hh - 1.0))
        gmax = -np.inf
        for i in range(ng):
            g[i] = abs(v[i + 4] - v[i]) if (ins[i + 4] and ins[i]) else 0.0
            gmax = max(gmax, g[i])
        first = -1
        for i in range(1, ng - 1):
            if g[i] >= g[i - 1] and g[i] >= g[i + 1] and g[i] >= 0.4 * gmax:
                first = i
                break
        if first < 0:
            continue
        gm, g0, gp = g[first - 1], g[first], g[first + 1]
        den = gm - 2.0 * g0 + gp
        d = 0.5 * (gm - gp) / den if den < -1e-12 else 0.0
        re = 0.5 * (rad[first + 4] + rad[first]) + min(max(d, -0.5), 0.5) * 0.25
        px[npt] = cx + dirs[k, 0] * re
        py[npt] = cy + dirs[k, 1] * re
        npt += 1
    if npt < 12:
        return False
    ccx, ccy, rr, m2 = _nb_circle_fit(px, py, npt)
    if not (m2 < min(0.5 * mad, mad_max) and 0.5 * r < rr < 1.5 * r):
        return False
    out[0], out[1], out[2] = ccx, ccy, rr
    return True


@_njit
def _nb_solve3(M, b):
    """3x3 linear solve, Gaussian elimination with partial pivoting (what LAPACK's gesv does;
    here without loading LAPACK into the compiled code, which cost ~0.3 s per process)."""
    A = M.copy()
    x = b.copy()
    for col in range(3):
        p = col
        for r in range(col + 1, 3):
            if abs(A[r, col]) > abs(A[p, col]):
                p = r
        if p != col:
            for c in range(3):
                A[col, c], A[p, c] = A[p, c], A[col, c]
            x[col], x[p] = x[p], x[col]
        for r in range(col + 1, 3):
            f = A[r, col] / A[col, col]
            for c in range(col, 3):
                A[r, c] -= f * A[col, c]
            x[r] -= f * x[col]
    for r in range(2, -1, -1):
        acc = x[r]
        for c in range(r + 1, 3):
            acc -= A[r, c] * x[c]
        x[r] = acc / A[r, r]
    return x


@_njit
def _nb_circle_fit(px, py, npt):
    """:func:`_circle_fit` of the points ``(px[:npt], py[:npt])``, compiled (sums in another
    order): ``(cx, cy, radius, robust sigma)``."""
    keep = np.ones(npt, np.bool_)
    new = np.empty(npt, np.bool_)
    res = np.empty(npt)
    ccx = ccy = rr = 0.0
    mad = 0.0
    for _ in range(3):
        nk = 0
        mx = my = 0.0
        for i in range(npt):
            if keep[i]:
                mx += px[i]
                my += py[i]
                nk += 1
        mx /= nk
        my /= nk
        M = np.zeros((3, 3))
        bb = np.zeros(3)
        for i in range(npt):
            if keep[i]:
                ax, ay = 2.0 * (px[i] - mx), 2.0 * (py[i] - my)
                rhs = (px[i] - mx) ** 2 + (py[i] - my) ** 2
                row = (ax, ay, 1.0)
                for a in range(3):
                    bb[a] += row[a] * rhs
                    for b in range(3):
                        M[a, b] += row[a] * row[b]
        sol = _nb_solve3(M, bb)
        ccx, ccy = sol[0] + mx, sol[1] + my
        rr = math.sqrt(max(sol[2] + sol[0] * sol[0] + sol[1] * sol[1], 0.0))
        ak = np.empty(nk)
        q = 0
        for i in range(npt):
            res[i] = math.hypot(px[i] - ccx, py[i] - ccy) - rr
            if keep[i]:
                ak[q] = abs(res[i])
                q += 1
        mad = 1.4826 * np.median(ak) + 1e-3
        n_new = 0
        same = True
        for i in range(npt):
            new[i] = abs(res[i]) < 3 * mad
            if new[i]:
                n_new += 1
            if new[i] != keep[i]:
                same = False
        if n_new < 12 or same:
            break
        keep[:] = new
    return ccx, ccy, rr, mad


@_njit
def _nb_pin_round(roi, cx, cy, r, disc, ring_th, dirs, x0, y0, out):
    """One round of :func:`refine_pin`, compiled (same steps as the numpy reference; the
    circle fit's sums in another order). Writes ``(cx, cy, r, robust sigma of the edge
    points)`` to ``out``; False where the reference stops."""
    hh, ww = roi.shape
    nd = disc.shape[0]
    pin_s = np.empty(nd)
    for i in range(nd):
        pin_s[i] = _nb_bilinear(roi, cx - x0 + r * disc[i, 0], cy - y0 + r * disc[i, 1])
    rr3 = (1.6 * r + 2, 1.8 * r + 2.5, 2.0 * r + 3)
    nt = ring_th.shape[0]
    ring_s = np.empty(3 * nt)
    m = 0
    for a in range(3):
        for t in range(nt):
            X = cx - x0 + rr3[a] * math.cos(ring_th[t])
            Y = cy - y0 + rr3[a] * math.sin(ring_th[t])
            if X >= 0 and X <= ww - 1 and Y >= 0 and Y <= hh - 1:
                ring_s[m] = _nb_bilinear(roi, X, Y)
                m += 1
    if m < 8:
        return False
    lv = np.median(pin_s)
    bv = np.median(ring_s[:m])
    if abs(lv - bv) < 1e-6:
        return False
    rad = np.arange(0.3 * r, 1.8 * r + 2, 0.25)
    nr = rad.shape[0]
    nray = dirs.shape[0]
    px = np.empty(nray)
    py = np.empty(nray)
    npt = 0
    vprev = 0.0
    for k in range(nray):
        first = -1
        for i in range(nr):
            X = cx + dirs[k, 0] * rad[i] - x0
            Y = cy + dirs[k, 1] * rad[i] - y0
            v = (_nb_bilinear(roi, X, Y) - bv) / (lv - bv)
            if v < 0.5:
                first = i
                break
            vprev = v
        if first <= 0:
            continue
        v0, v1 = vprev, v
        den = v0 - v1 if v0 - v1 > 1e-9 else 1.0
        frac = (v0 - 0.5) / den
        re = rad[first - 1] + frac * (rad[first] - rad[first - 1])
        px[npt] = cx + dirs[k, 0] * re
        py[npt] = cy + dirs[k, 1] * re
        npt += 1
    if npt < 12:
        return False
    ccx, ccy, rr, mad = _nb_circle_fit(px, py, npt)
    out[0], out[1], out[2] = ccx, ccy, rr
    out[3] = mad
    return True


def pins_settled(frame: np.ndarray, pins_px, radius_px: float, *, which=(2, 3),
                 tol_px: float = 0.3) -> bool:
    """Whether the pins ``which`` are at ``pins_px`` in ``frame``: each one re-centred from
    there (one round of :func:`refine_pin`) is found — a disc edge was fitted, of a radius
    within 1/3..3 x ``radius_px`` — within ``tol_px`` px of its place. (A place where no disc
    is found does not count as settled: the refinement then returns the place itself.)
    ``radius_px`` is the calibration's mean over the four pins, so the radius test is loose:
    the fixed and the sliding pins may differ in size."""
    P = np.array(pins_px, float).reshape(4, 2)
    for k in which:
        c, r, done = _refine_pin(frame, P[k], radius_px, 1)
        if (done < 1 or not radius_px / 3.0 <= r <= 3.0 * radius_px
                or not math.hypot(c[0] - P[k][0], c[1] - P[k][1]) < tol_px):
            return False
    return True


def _pin_offsets(frame, pins_px, radius_px: float, which) -> list | None:
    """Each pin in ``which`` re-centred by one round of :func:`refine_pin` from ``pins_px``:
    its offsets ((2,) px each), or None where one is not found (no disc, or a radius outside
    1/3..3 x ``radius_px``, as in :func:`pins_settled`)."""
    P = np.array(pins_px, float).reshape(4, 2)
    d = []
    for k in which:
        c, r, done = _refine_pin(frame, P[k], radius_px, 1)
        if done < 1 or not radius_px / 3.0 <= r <= 3.0 * radius_px:
            return None
        d.append(c - P[k])
    return d


def image_shift(frame: np.ndarray, pins_px, radius_px: float, *,
                tol_px: float = 0.3) -> np.ndarray | None:
    """How far the whole image moved (camera shake, a knocked tripod): the common displacement
    (px) of the fixed pins (0 and 1) in ``frame`` from ``pins_px``, each re-centred by one round
    of :func:`refine_pin`; None where either is not found as in :func:`pins_settled`, where
    the two moved differently (by more than ``tol_px``: not a shift of the image) or where
    they did not move (less than ``tol_px``)."""
    return _common_shift(_pin_offsets(frame, pins_px, radius_px, (0, 1)), tol_px)


def _common_shift(d, tol_px: float) -> np.ndarray | None:
    """:func:`image_shift` from the fixed pins' offsets ``d`` (None: not found)."""
    if d is None or math.hypot(*(d[0] - d[1]).tolist()) > tol_px:
        return None
    shift = 0.5 * (d[0] + d[1])
    return shift if math.hypot(*shift.tolist()) >= tol_px else None


#: sliding pins that read off their place by less than this (px), and by less than
#: :data:`SETTLED_NOISE_FACTOR` times as far as the fixed pins do in the same frame, are at rest
#: (the re-centring's own scatter; see :func:`sliding_pins_settled`)
SETTLED_NOISE_MAX_PX = 1.0
SETTLED_NOISE_FACTOR = 1.5


def sliding_pins_settled(frame: np.ndarray, pins_px, radius_px: float, *,
                         tol_px: float = 0.3, shifts: list | None = None) -> bool:
    """Whether the sliding pins are at their place ``pins_px`` relative to the fixed pins.

    Each sliding pin is re-centred from its place as in :func:`pins_settled` (same decision
    where the image did not move and the pins read within ``tol_px``). Otherwise the fixed
    pins, which do not move, are re-centred too:

    * where both sliding pins moved off by about the same vector (within ``tol_px`` of each
      other) and the whole image moved by that vector (:func:`image_shift`: camera shake, a
      knocked tripod), the rod is at rest. Shake of 0.5-2 px (the session-6 audit) had
      otherwise read as a moving rod on most frames. ``shifts``: the image's displacement
      ((2,) px) is appended to it where it decided;
    * where the image did not move (the fixed pins' mean offset below ``tol_px``) and the
      sliding pins read less than :data:`SETTLED_NOISE_MAX_PX` off, and less than
      :data:`SETTLED_NOISE_FACTOR` times as far as the farther fixed pin does, the offset is
      the re-centring's scatter in this frame, not a motion: films 15 px thick over the
      pins' edges put every pin, fixed ones included, up to 0.3-0.4 px off in some frames
      (the session-6 audit's thick-film case lost 3 accurate rows to ``pins_moved``). Where
      the fixed pins read within ``tol_px / SETTLED_NOISE_FACTOR`` (0.2 px), the limit stays
      ``tol_px``.
    """
    d = _pin_offsets(frame, pins_px, radius_px, (2, 3))
    if d is None:
        return False
    far = max(math.hypot(*d[0].tolist()), math.hypot(*d[1].tolist()))
    if far < tol_px:
        return True
    together = math.hypot(*(d[0] - d[1]).tolist()) <= tol_px  # (moved by about one vector)
    if far >= SETTLED_NOISE_MAX_PX and not together:
        return False  # moved, and the two differently: not a shift of the image
    fixed = _pin_offsets(frame, pins_px, radius_px, (0, 1))
    shift = _common_shift(fixed, tol_px)
    if (shift is not None and together
            and all(math.hypot(*(dk - shift).tolist()) < tol_px for dk in d)):
        if shifts is not None:
            shifts.append(shift)
        return True
    if (fixed is None or far >= SETTLED_NOISE_MAX_PX
            or math.hypot(*(0.5 * (fixed[0] + fixed[1])).tolist()) >= tol_px):
        # (fixed pins off by a common vector: the image moved, which is not a re-centring's
        # scatter; a rod moved against the shake would pass for it: H38)
        return False
    noise = max(math.hypot(*fixed[0].tolist()), math.hypot(*fixed[1].tolist()))
    return far < SETTLED_NOISE_FACTOR * noise


def track_pins(frame: np.ndarray, pins_px, radius_px: float, *, n_iter: int = 2,
               which=(0, 1, 2, 3)) -> np.ndarray:
    """Follow known pins to their place in ``frame`` (moving sliding pins).

    Each pin in ``which`` is re-centred with :func:`refine_pin` from its previous position
    (``n_iter`` rounds); a pin that moved by less than about its radius is found.
    """
    P = np.array(pins_px, float).reshape(4, 2)
    for k in which:
        P[k], _ = refine_pin(frame, P[k], radius_px, rounds=n_iter)
    return P


#: (method, dp, param1, param2) of the Hough circle detectors, strictest first (OpenCV's
#: constants: HOUGH_GRADIENT_ALT = 4, HOUGH_GRADIENT = 3)
_HOUGH_TRIALS = ((4, 1.5, 250, 0.8), (4, 1.5, 150, 0.6), (3, 1.0, 120, 18), (3, 1.0, 80, 12))


def detect_pins(frame: np.ndarray, *, r_min: float | None = None, r_max: float | None = None,
                fixed_side: str = "left", max_candidates: int = 14,
                where: str = "frame 0") -> tuple[np.ndarray, float]:
    """Find the four pins (discs) in a frame.

    Parameters
    ----------
    frame : 2-D array
        Grey frame.
    r_min, r_max : float, optional
        Pin radius range (px); default 0.5 % .. 10 % of the image's larger / smaller side.
    fixed_side : str
        Which pair is fixed (see :func:`order_pins`).

    Returns
    -------
    pins_px : (4, 2) ndarray
        Centres in the order :data:`PIN_NAMES` (sub-pixel).
    radius_px : float
        Mean radius.

    Raises
    ------
    InputError
        Fewer than four disc-like pins in a rectangle-like arrangement.
    """
    import cv2

    g = _as_u8(np.asarray(frame))
    h, w = g.shape[:2]
    r_min = float(r_min) if r_min else max(3.0, 0.005 * max(h, w))
    r_max = float(r_max) if r_max else 0.1 * min(h, w)
    blur = cv2.GaussianBlur(g, (0, 0), 1.2)
    found: list = []
    trials = _HOUGH_TRIALS
    for method, dp, p1, p2 in trials:
        c = cv2.HoughCircles(blur, method, dp=dp, minDist=max(2 * r_min, 8), param1=p1,
                             param2=p2, minRadius=int(r_min), maxRadius=int(math.ceil(r_max)))
        if c is None:
            continue
        for x, y, r in c[0][:max_candidates]:
            if all(math.hypot(x - q[0], y - q[1]) > 0.5 * max(r, q[2]) for q in found):
                found.append((float(x), float(y), float(r)))
        if len(found) >= 4 and method == cv2.HOUGH_GRADIENT_ALT and p2 >= 0.8:
            # the strict detector found enough: try it alone first
            break
    found = found[:3 * max_candidates]

    def choose(C):
        best, best_s = None, math.inf
        for idx in itertools.combinations(range(len(C)), 4):
            P = C[list(idx), :2]
            r = C[list(idx), 2]
            size = np.linalg.norm(P.max(axis=0) - P.min(axis=0))
            if size < 6 * np.mean(r):
                continue
            sc = _rect_score(P) + 0.5 * float(np.std(r) / np.mean(r))
            if sc < best_s:
                best, best_s = idx, sc
        return best, best_s

    C = np.asarray(found, float)
    best, best_s = choose(C) if len(C) >= 4 else (None, math.inf)
    if best is None or best_s > 0.25:
        # the strict detector's set may miss a pin: try every detector's candidates
        for method, dp, p1, p2 in trials[1:]:
            c = cv2.HoughCircles(blur, method, dp=dp, minDist=max(2 * r_min, 8), param1=p1,
                                 param2=p2, minRadius=int(r_min),
                                 maxRadius=int(math.ceil(r_max)))
            if c is None:
                continue
            for x, y, r in c[0][:max_candidates]:
                if all(math.hypot(x - q[0], y - q[1]) > 0.5 * max(r, q[2]) for q in found):
                    found.append((float(x), float(y), float(r)))
        C = np.asarray(found[:3 * max_candidates], float)
        if len(C) < 4:
            raise InputError(f"only {len(C)} pin(s) found, need 4", where=where,
                             fix="if the pins are outside the frame give --scale PX_PER_M "
                             "(and --d2), or --calibration FILE from another frame of the "
                             "same set-up")
        best, best_s = choose(C)
    if best is None or best_s > 0.25:
        raise InputError("no four circles form the pins' rectangle", where=where,
                         fix="give --scale PX_PER_M or --calibration FILE")
    P = C[list(best), :2]
    r = C[list(best), 2]
    refined = [refine_pin(np.asarray(frame), P[i], r[i]) for i in range(4)]
    P = np.array([c for c, _ in refined])
    radii = [rr for _, rr in refined]
    cut = _cut_by_border(P, radii, g.shape)
    if cut is not None:
        x, y = P[cut]
        raise InputError(
            f"a pin is cut by the image border (centre ({x:.1f}, {y:.1f}) px, radius "
            f"{radii[cut]:.1f} px): its centre, and so the scale, cannot be measured",
            where=where, fix="frame the camera so that the four pins are fully visible, or "
            "give --scale PX_PER_M (and --d2) or --calibration FILE from another frame")
    radius = float(np.mean(radii))
    return order_pins(P, fixed_side=fixed_side), radius


def find_pins_again(frame: np.ndarray, pins_px, radius_px: float, *,
                    fixed_side: str = "left") -> tuple[np.ndarray, float] | None:
    """The pins of another frame of the same recording, from ``pins_px`` found in one frame
    (ordered as :data:`PIN_NAMES`): what :func:`detect_pins` finds, at a fraction of its cost.

    The fixed pair (pins 0 and 1) is re-centred where it was; each sliding pin is re-centred
    where it was if it is still there, else looked for along the rod — with the Hough
    detector of :func:`detect_pins`, radius within 30 % of ``radius_px``, in the band the pin
    sweeps perpendicular to the fixed pair, from beside the fixed pins to the image border —
    and the two sliding pins must have moved together (a rigid rod). Every pin is refined
    as in :func:`detect_pins` (:func:`refine_pin`); the four must pass its rectangle test.

    Returns
    -------
    (pins_px, radius_px) or None
        None when any of this fails (a moved camera, a pin out of view, an unexpected
        motion): then run :func:`detect_pins`.
    """
    import cv2

    P = np.array(pins_px, float).reshape(4, 2)
    r0 = float(radius_px)
    if not (np.all(np.isfinite(P)) and math.isfinite(r0) and r0 > 0):
        return None
    img = np.asarray(frame)
    h, w = img.shape[:2]
    out = P.copy()
    radii = np.empty(4)

    def found(c, r, done):
        return done >= 1 and abs(r - r0) <= 0.25 * r0 and 0 <= c[0] < w and 0 <= c[1] < h

    for k in (0, 1):
        c, r, done = _refine_pin(img, P[k], r0, 2)
        if not (found(c, r, done) and math.hypot(*(c - P[k])) < 0.5):
            return None
        out[k], radii[k] = c, r
    moved = []
    for k in (2, 3):
        c, r, done = _refine_pin(img, P[k], r0, 2)
        moved.append(not (found(c, r, done) and math.hypot(*(c - P[k])) < 0.3))
        out[k], radii[k] = c, r
    if any(moved):
        u = 0.5 * (P[2] + P[3]) - 0.5 * (P[0] + P[1])
        v = P[1] - P[0]
        n = np.array([v[1], -v[0]]) / max(float(np.linalg.norm(v)), 1e-9)
        if float(n @ u) < 0:
            n = -n  # the rod's direction, away from the fixed pair
        g = _as_u8(img)
        lo_r, hi_r = max(int(0.7 * r0), 1), int(math.ceil(1.3 * r0))
        m = int(math.ceil(2.0 * r0 + 8))
        cands = []
        for k in (2, 3):
            # the segment the pin can be on: from beside the fixed pins to the border
            s_lo = 2.5 * r0 - float((P[k] - 0.5 * (P[0] + P[1])) @ n)
            s_hi = 2.0 * math.hypot(w, h)
            for ax, lim in ((0, w - 1.0), (1, h - 1.0)):
                if abs(n[ax]) > 1e-9:
                    for t_lim in (0.0, lim):
                        s_b = (t_lim - P[k][ax]) / n[ax]
                        if s_b > 0:
                            s_hi = min(s_hi, s_b)
            if not s_hi > s_lo:
                return None
            ends = np.array([P[k] + s_lo * n, P[k] + s_hi * n])
            x0, y0 = (np.floor(ends.min(axis=0)) - m).astype(int)
            x1, y1 = (np.ceil(ends.max(axis=0)) + m + 1).astype(int)
            x0, y0, x1, y1 = max(x0, 0), max(y0, 0), min(x1, w), min(y1, h)
            if x1 - x0 < 2 * lo_r + 4 or y1 - y0 < 2 * lo_r + 4:
                return None
            blur = cv2.GaussianBlur(np.ascontiguousarray(g[y0:y1, x0:x1]), (0, 0), 1.2)
            ck = []
            for method, dp, p1, p2 in _HOUGH_TRIALS:
                c = cv2.HoughCircles(blur, method, dp=dp, minDist=max(2 * lo_r, 8),
                                     param1=p1, param2=p2, minRadius=lo_r, maxRadius=hi_r)
                if c is None:
                    continue
                for x, y, _ in c[0][:8]:
                    q = np.array([x + x0, y + y0]) - P[k]
                    # on the rod's line (within half a radius and 2 px), off the fixed pins
                    if (abs(float(q @ np.array([-n[1], n[0]]))) <= 0.5 * r0 + 2.0
                            and float(q @ n) >= s_lo):
                        ck.append(np.array([x + x0, y + y0], float))
                if ck:
                    break
            if not ck:
                return None
            cands.append(ck)
        # the pair that moved together
        best, best_d = None, math.inf
        for a in cands[0]:
            for b in cands[1]:
                d = float(np.linalg.norm((a - P[2]) - (b - P[3])))
                if d < best_d:
                    best, best_d = (a, b), d
        if best is None or best_d > max(0.5 * r0, 3.0):
            return None
        for k, c0 in zip((2, 3), best, strict=True):
            c, r, done = _refine_pin(img, c0, r0, 2)
            if not found(c, r, done):
                return None
            out[k], radii[k] = c, r
    if _rect_score(out) > 0.25:
        return None
    ordered = order_pins(out, fixed_side=fixed_side)
    if not np.array_equal(ordered, out):
        return None
    if _cut_by_border(out, radii, img.shape) is not None:
        return None
    return out, float(np.mean(radii))


def _cut_by_border(P, radii, shape, margin: float = 0.25) -> int | None:
    """Index of the first pin whose disc (centre +- radius) leaves the image by more than
    ``margin`` radii, or None: a pin cut by the border has no measurable centre (a half-disc
    pulled the fitted centre inwards: the scale 1.3 % off; a disc 0.14 radius out still gave
    it to 0.004 %, session-6 audit)."""
    h, w = shape[:2]
    for k, ((x, y), r) in enumerate(zip(np.asarray(P, float).tolist(),
                                        np.asarray(radii, float).tolist(), strict=True)):
        m = margin * r
        if x - r < -m or y - r < -m or x + r > w - 1 + m or y + r > h - 1 + m:
            return k
    return None


def calibrate_frame(frame: np.ndarray, d1_m: float = 0.04, *, mode: str = "auto",
                    fixed_side: str = "left", where: str = "frame 0") -> Calibration:
    """:func:`detect_pins` then :func:`calibration_from_pins`."""
    pins, r = detect_pins(frame, fixed_side=fixed_side, where=where)
    return calibration_from_pins(pins, d1_m, mode=mode, image_shape=frame.shape[:2],
                                 pin_radius_px=r, source=f"pins detected in {where}")
