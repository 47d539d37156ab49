r"""SYNTHETIC T1 videos with exact ground truth (there is no real footage in this project).

:func:`render_experiment` draws film shapes (from :func:`simulator.simulate` snapshots, or any
callable / sequence of polylines) as a camera would see the four-pin device from above, and
returns the exact truth table. :func:`render_frames` does the same in memory.

Everything this module writes is labelled synthetic: the sidecar ``<name>.synthetic.json``
(``"synthetic": true``, every rendering option, the camera homography) and the truth table
``<name>.truth.csv`` sit beside each video or frame folder.

Conventions
-----------
* Shapes are in units of d1 (the fixed-pin spacing), device axes (x towards the sliding pins,
  y towards the top pins). Films: new film (left vertex -> right vertex), then the lateral films
  left-bottom, left-top, right-bottom, right-top (vertex -> pin), as in
  :class:`simulator.Snapshot`. Pins are the last points of the four lateral films unless given.
* Image pixels: x to the right, y down, pixel centres at integer coordinates.
* Device frame in metres (truth columns ``*_m``): origin at the midpoint of the fixed (left)
  pins, x axis towards the midpoint of the sliding (right) pins, y towards the left-top pin.
  :mod:`pipeline.calibrate` uses the same frame.
* Time: ``t_s`` in seconds since the T1 (negative before it). Converting the simulator's
  dimensionless time is the caller's job (``t_s = t_dimless * T_lambda``; see
  :mod:`simulator.units`).

The films are rendered super-sampled (``supersample`` x ``supersample`` sub-pixels per pixel,
OpenCV anti-aliased thick polylines at 1/256 sub-pixel precision, area-averaged down), so a
film's intensity profile is symmetric about the true centre line to well under 0.05 px; the
truth is the geometry itself, not a re-measurement of the image.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, replace
from pathlib import Path

import numpy as np

from .compiled import AVAILABLE as _HAVE_NUMBA
from .compiled import njit as _njit

#: Truth-table columns (one row per frame) and their meaning.
TRUTH_COLUMNS: dict[str, str] = {
    "frame": "frame index (0-based)",
    "t_s": "time since the T1 (s), negative before it",
    "phase": "'pre_t1' (old central film shrinking) or 'post_t1' (new film l1 exists)",
    "l1_px": "distance between the two three-fold vertices in the image (px); NaN before T1",
    "l1_m": "distance between the vertices in the device (m); NaN before T1",
    "l1_arc_px": "arc length of the new film in the image (px)",
    "l1_arc_m": "arc length of the new film in the device (m)",
    "xl_px": "left vertex x (image px)", "yl_px": "left vertex y (image px)",
    "xr_px": "right vertex x (image px)", "yr_px": "right vertex y (image px)",
    "xl_m": "left vertex x (device m)", "yl_m": "left vertex y (device m)",
    "xr_m": "right vertex x (device m)", "yr_m": "right vertex y (device m)",
    "l_old_m": "length of the old central film before the T1 (m); 0 after",
    "pins_moving": "True while the sliding pins move (pre-T1 rod push)",
}


@dataclass(frozen=True)
class Look:
    """How the device looks to the camera.

    Attributes
    ----------
    name : str
        Label.
    background : float
        Mean background level (0..1 of full scale).
    unevenness : float
        Relative amplitude of the smooth, static background variation.
    film_level : float
        Backlit (``background`` bright): fraction of light a film removes (films darker).
        Reflected (``background`` dark): brightness a film adds (0..1 of full scale).
    dark_films : bool
        True for backlit (dark films on bright), False for reflected light.
    film_width_px : float
        Film line width in pixels (the Plateau-border shadow/reflection).
    pin_radius_d1 : float
        Pin radius in units of d1.
    pin_level : float
        Pin grey level (0..1).
    noise : float
        Gaussian noise sigma (fraction of full scale), plus shot-like noise of the same size
        scaled by sqrt(intensity).
    blur : float
        Gaussian blur sigma (px) applied to the whole image (defocus/motion).
    vignette : float
        Relative intensity loss at the image corners.
    """

    name: str
    background: float
    unevenness: float
    film_level: float
    dark_films: bool
    film_width_px: float
    pin_radius_d1: float
    pin_level: float
    noise: float
    blur: float
    vignette: float


#: The looks a lab may produce (pass a name, a :class:`Look`, or override single fields).
LOOKS: dict[str, Look] = {
    "backlit": Look("backlit", background=0.78, unevenness=0.12, film_level=0.55, dark_films=True,
                    film_width_px=2.5, pin_radius_d1=0.05, pin_level=0.12, noise=0.01, blur=0.0,
                    vignette=0.1),
    "reflected": Look("reflected", background=0.10, unevenness=0.3, film_level=0.55,
                      dark_films=False, film_width_px=1.5, pin_radius_d1=0.04, pin_level=0.65,
                      noise=0.01, blur=0.0, vignette=0.0),
    "noisy": Look("noisy", background=0.6, unevenness=0.2, film_level=0.45, dark_films=True,
                  film_width_px=2.0, pin_radius_d1=0.05, pin_level=0.1, noise=0.06, blur=0.0,
                  vignette=0.1),
    "blurred": Look("blurred", background=0.75, unevenness=0.1, film_level=0.5, dark_films=True,
                    film_width_px=3.0, pin_radius_d1=0.05, pin_level=0.12, noise=0.01, blur=1.5,
                    vignette=0.05),
    "vignetted": Look("vignetted", background=0.85, unevenness=0.1, film_level=0.5,
                      dark_films=True, film_width_px=2.0, pin_radius_d1=0.05, pin_level=0.12,
                      noise=0.015, blur=0.5, vignette=0.55),
}

_CODECS = {"MJPG": ".avi", "mp4v": ".mp4", "FFV1": ".avi", "png-folder": ""}


# --------------------------------------------------------------------------- geometry helpers
def device_frame(pins: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Origin and rotation of the device frame for pins (4, 2) in any length unit.

    Returns ``(origin, R)`` with ``R`` rows the unit x and y axes, so device coordinates are
    ``(p - origin) @ R.T``. Origin: midpoint of the fixed (left) pins; x towards the sliding
    pair's midpoint; y the x axis turned +90 degrees (towards the left-top pin in a
    right-handed, y-up frame).
    """
    pins = np.asarray(pins, dtype=float)
    origin = 0.5 * (pins[0] + pins[1])
    ex = 0.5 * (pins[2] + pins[3]) - origin
    ex = ex / np.linalg.norm(ex)
    ey = np.array([-ex[1], ex[0]])
    if np.dot(pins[1] - pins[0], ey) < 0:  # keep y towards the top pin whatever the handedness
        ey = -ey
    return origin, np.vstack([ex, ey])


def apply_homography(H: np.ndarray, pts: np.ndarray) -> np.ndarray:
    """Map (n, 2) points through the 3x3 homography ``H``."""
    pts = np.asarray(pts, dtype=float)
    q = pts @ H[:, :2].T + H[:, 2]
    return q[:, :2] / q[:, 2:3]


def camera_homography(pins_d1: np.ndarray, width_px: int, height_px: int, px_per_d1: float, *,
                      rotation_deg: float = 0.0, perspective: float = 0.0,
                      perspective_dir_deg: float = 30.0, offset_px=(0.0, 0.0)) -> np.ndarray:
    """Homography from device coordinates (units of d1, y up) to image pixels (y down).

    The device centre (mean of the pins) goes to the image centre plus ``offset_px``; the
    device is scaled by ``px_per_d1``, rotated by ``rotation_deg`` (counter-clockwise as seen in
    the image) and then tilted: ``perspective`` is the relative change of scale between the
    image centre and the image edge along ``perspective_dir_deg`` (0.03 = mild).
    """
    c = np.mean(np.asarray(pins_d1, float), axis=0)
    cx, cy = (width_px - 1) / 2 + offset_px[0], (height_px - 1) / 2 + offset_px[1]
    th = math.radians(rotation_deg)
    # device (x, y-up) -> image (x, y-down), rotated counter-clockwise in the image
    R = np.array([[math.cos(th), math.sin(th)], [-math.sin(th), math.cos(th)]])
    F = np.diag([1.0, -1.0])
    A = px_per_d1 * (R @ F)
    Hs = np.eye(3)
    Hs[:2, :2] = A
    Hs[:2, 2] = np.array([cx, cy]) - A @ c
    if perspective:
        ph = math.radians(perspective_dir_deg)
        g = perspective / (0.5 * width_px)
        P = np.array([[1.0, 0, 0], [0, 1.0, 0], [g * math.cos(ph), g * math.sin(ph), 1.0]])
        T = np.array([[1.0, 0, -cx], [0, 1.0, -cy], [0, 0, 1.0]])
        Ti = np.array([[1.0, 0, cx], [0, 1.0, cy], [0, 0, 1.0]])
        Hs = Ti @ P @ T @ Hs
    return Hs / Hs[2, 2]


def _polyline_length(p: np.ndarray) -> float:
    return float(np.sum(np.hypot(*np.diff(p, axis=0).T)))


def snapshots_at(result, times) -> list:
    """Snapshots of a :class:`simulator.SimResult` at the dimensionless ``times``.

    ``simulate(..., snapshot_times=times)`` keeps a snapshot per requested time reached and one
    at the end; times after the end (equilibrium reached) get the final snapshot.
    """
    snaps = list(result.snapshots)
    ts = np.array([s.t for s in snaps])
    out = []
    for t in np.asarray(times, float):
        j = int(np.argmin(np.abs(ts - t)))
        if abs(ts[j] - t) > 1e-9 * max(1.0, abs(t)):
            if t > ts[-1] and result.reached_equilibrium:
                j = len(snaps) - 1
            else:
                raise ValueError(f"no snapshot at t = {t:g}: pass these times as "
                                 "simulate(..., snapshot_times=...)")
        out.append(snaps[j])
    return out


def _films_of(shape) -> list[np.ndarray]:
    films = getattr(shape, "films", shape)
    films = [np.asarray(f, dtype=float) for f in films]
    if len(films) != 5 or any(f.ndim != 2 or f.shape[1] != 2 or len(f) < 2 for f in films):
        raise ValueError("a shape must be 5 polylines (n_i >= 2, 2): new film, then lateral "
                         "films left-bottom, left-top, right-bottom, right-top")
    return films


def smooth_polyline(p: np.ndarray, factor: int) -> np.ndarray:
    """The smooth curve through a simulated film's nodes, sampled ``factor`` times finer.

    A cubic spline in cumulative chord length through every node (ends and nodes kept
    exactly), so a film is drawn as the smooth curve it approximates rather than as a polygon
    whose corners sit up to ``L**2 kappa / 8`` off it (0.04 px for 4.6 px segments on a film
    curved at radius 70 px, the size of stage one's systematic errors). ``factor <= 1`` or
    fewer than three nodes: returned unchanged.
    """
    p = np.asarray(p, dtype=float)
    if factor <= 1 or len(p) < 3:
        return p
    from scipy.interpolate import CubicSpline

    seg = np.hypot(*np.diff(p, axis=0).T)
    keep = np.concatenate([[True], seg > 0])
    p = p[keep]
    if len(p) < 3:
        return p
    s = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(p, axis=0).T))])
    cs = CubicSpline(s, p, axis=0)
    # linspace(a, b, factor, endpoint=False) per segment, all at once (numpy's own formula:
    # arange * step + start, so the points are the same to the bit)
    step = np.diff(s) / int(factor)
    fine = np.concatenate([(np.arange(int(factor))[None, :] * step[:, None]
                            + s[:-1, None]).ravel(), s[-1:]])
    out = cs(fine)
    out[0], out[-1] = p[0], p[-1]
    return out


def pre_t1_films(pins: np.ndarray, c: float) -> list[np.ndarray]:
    """Quasi-static pre-T1 network: old central film of half-length ``c`` (d1) perpendicular to
    the pin axis, centred on the pins' centroid, straight lateral films to the pins.

    Order: old central film (bottom vertex -> top vertex), then bottom vertex -> left-bottom,
    top vertex -> left-top, bottom vertex -> right-bottom, top vertex -> right-top.
    """
    pins = np.asarray(pins, float)
    _, R = device_frame(pins)
    m = pins.mean(axis=0)
    top, bot = m + c * R[1], m - c * R[1]
    return [np.array([bot, top]), np.array([bot, pins[0]]), np.array([top, pins[1]]),
            np.array([bot, pins[2]]), np.array([top, pins[3]])]


# --------------------------------------------------------------------------- rendering
@dataclass(frozen=True)
class _Scene:
    width: int
    height: int
    H: np.ndarray
    look: Look
    ss: int
    px_per_d1: float
    d1_m: float


def _background(width: int, height: int, look: Look, rng: np.random.Generator) -> np.ndarray:
    y, x = np.mgrid[0:height, 0:width].astype(np.float32)
    xn, yn = x / width, y / height
    field = np.zeros((height, width), np.float32)
    for _ in range(4):
        kx, ky = rng.uniform(0.3, 2.0, size=2)
        ph = rng.uniform(0, 2 * np.pi, size=2)
        field += np.cos(2 * np.pi * kx * xn + ph[0]) * np.cos(2 * np.pi * ky * yn + ph[1])
    field += rng.uniform(-1.5, 1.5) * (xn - 0.5) + rng.uniform(-1.5, 1.5) * (yn - 0.5)
    field /= max(float(np.abs(field).max()), 1e-9)
    bg = look.background * (1.0 + look.unevenness * field)
    return bg.astype(np.float32)


def _vignette(width: int, height: int, amount: float) -> np.ndarray:
    y, x = np.mgrid[0:height, 0:width].astype(np.float32)
    r2 = ((x - (width - 1) / 2) ** 2 + (y - (height - 1) / 2) ** 2) / (
        ((width - 1) / 2) ** 2 + ((height - 1) / 2) ** 2)
    return (1.0 - amount * r2).astype(np.float32)


# The distance field is most of a frame's rendering time (one small numpy call per segment
# piece): compiled with numba it does exactly the same arithmetic (float64, the minimum kept in
# float32) per sub-sample; the numpy code stays as the reference (tests compare the two).

#: use the compiled distance kernel when numba is importable (tests switch it off to compare)
USE_COMPILED = _HAVE_NUMBA


@_njit
def _nb_min_dist(P, ends, reach, x0, y0, x1, y1, ss, D):  # pragma: no cover - compiled
    start = 0
    for j in range(ends.shape[0]):
        stop = ends[j]
        for i in range(start, stop - 1):
            ax, ay, bx, by = P[i, 0], P[i, 1], P[i + 1, 0], P[i + 1, 1]
            gx0 = max(int(np.floor(min(ax, bx) - reach)), x0)
            gx1 = min(int(np.ceil(max(ax, bx) + reach)) + 1, x1)
            gy0 = max(int(np.floor(min(ay, by) - reach)), y0)
            gy1 = min(int(np.ceil(max(ay, by) + reach)) + 1, y1)
            dx, dy = bx - ax, by - ay
            dd = dx * dx + dy * dy
            for py in range(gy0, gy1):
                for sy in range(ss):
                    Y = py + ((sy + 0.5) / ss - 0.5) - ay
                    row = (py - y0) * ss + sy
                    for px in range(gx0, gx1):
                        for sx in range(ss):
                            X = px + ((sx + 0.5) / ss - 0.5) - ax
                            u = 0.0
                            if dd > 0:
                                u = min(max((X * dx + Y * dy) / dd, 0.0), 1.0)
                            ex, ey = X - u * dx, Y - u * dy
                            d = np.float32(np.sqrt(ex * ex + ey * ey))
                            col = (px - x0) * ss + sx
                            if d < D[row, col]:
                                D[row, col] = d
        start = stop


def _min_dist_ss(scene: _Scene, polylines_px: list[np.ndarray], reach: float):
    """Distance (px) from each sub-pixel sample to the nearest polyline, within ``reach``.

    Returns ``(D, (y0, x0))``: a super-sampled array over the bounding box of all polylines
    (expanded by ``reach``, clipped to the image; pixel rows ``y0..``, columns ``x0..``) and
    its origin in pixels. Samples farther than ``reach`` from every polyline hold ``inf``.
    Exact point-to-segment distances, no rasteriser approximations.
    """
    ss = scene.ss
    allp = np.concatenate(polylines_px)
    x0 = max(int(np.floor(allp[:, 0].min() - reach)) - 1, 0)
    y0 = max(int(np.floor(allp[:, 1].min() - reach)) - 1, 0)
    x1 = min(int(np.ceil(allp[:, 0].max() + reach)) + 2, scene.width)
    y1 = min(int(np.ceil(allp[:, 1].max() + reach)) + 2, scene.height)
    if x1 <= x0 or y1 <= y0:
        return None, (0, 0)
    D = np.full(((y1 - y0) * ss, (x1 - x0) * ss), np.inf, np.float32)
    if USE_COMPILED:
        P = np.ascontiguousarray(allp, dtype=np.float64)
        ends = np.cumsum([len(p) for p in polylines_px]).astype(np.int64)
        _nb_min_dist(P, ends, float(reach), x0, y0, x1, y1, ss, D)
        return D, (y0, x0)
    sub = (np.arange(ss) + 0.5) / ss - 0.5  # sub-sample offsets within a pixel
    for p in polylines_px:
        for a, b in zip(p[:-1], p[1:], strict=True):
            L = float(np.hypot(*(b - a)))
            n = max(1, int(np.ceil(L / 24.0)))
            for k in range(n):
                pa = a + (b - a) * (k / n)
                pb = a + (b - a) * ((k + 1) / n)
                bx0 = max(int(np.floor(min(pa[0], pb[0]) - reach)), x0)
                bx1 = min(int(np.ceil(max(pa[0], pb[0]) + reach)) + 1, x1)
                by0 = max(int(np.floor(min(pa[1], pb[1]) - reach)), y0)
                by1 = min(int(np.ceil(max(pa[1], pb[1]) + reach)) + 1, y1)
                if bx1 <= bx0 or by1 <= by0:
                    continue
                xs = (np.arange(bx0, bx1)[:, None] + sub[None, :]).ravel()
                ys = (np.arange(by0, by1)[:, None] + sub[None, :]).ravel()
                d = pb - pa
                dd = float(d @ d)
                X = xs[None, :] - pa[0]
                Y = ys[:, None] - pa[1]
                if dd > 0:
                    u = np.clip((X * d[0] + Y * d[1]) / dd, 0.0, 1.0)
                else:
                    u = np.zeros_like(X * Y)
                dist = np.hypot(X - u * d[0], Y - u * d[1]).astype(np.float32)
                sl = (slice((by0 - y0) * ss, (by1 - y0) * ss),
                      slice((bx0 - x0) * ss, (bx1 - x0) * ss))
                np.minimum(D[sl], dist, out=D[sl])
    return D, (y0, x0)


def _coverage(scene: _Scene, polylines_px: list[np.ndarray], width_px: float) -> np.ndarray:
    """Area coverage (0..1) of thick polylines (round joins and caps), super-sampled.

    Each sub-sample gets a linear ramp of one sub-pixel across the film edge, so the coverage
    is the film's area in the pixel to a small fraction of a sub-pixel.
    """
    ss = scene.ss
    half = 0.5 * float(width_px)
    out = np.zeros((scene.height, scene.width), np.float32)
    D, (y0, x0) = _min_dist_ss(scene, polylines_px, half + 1.0)
    if D is None:
        return out
    h, w = D.shape[0] // ss, D.shape[1] // ss
    if USE_COMPILED:
        _nb_box_coverage(D, np.float32(half), ss, out[y0:y0 + h, x0:x0 + w])
        return out
    cov = np.clip((half - D) * ss + 0.5, 0.0, 1.0)
    out[y0:y0 + h, x0:x0 + w] = cov.reshape(h, ss, w, ss).mean(axis=(1, 3))
    return out


@_njit
def _nb_box_coverage(D, half, ss, out):  # pragma: no cover - compiled
    # the same float32 ramp as the reference; only the order of the ss x ss sum differs
    h, w = out.shape
    ssf = np.float32(ss)
    inv = np.float32(1.0) / np.float32(ss * ss)
    for i in range(h):
        for j in range(w):
            acc = np.float32(0.0)
            for a in range(ss):
                for b in range(ss):
                    d = D[i * ss + a, j * ss + b]
                    if d < half + 1.0:
                        c = (half - d) * ssf + np.float32(0.5)
                        acc += min(max(c, np.float32(0.0)), np.float32(1.0))
            out[i, j] = acc * inv


def _disc_coverage(scene: _Scene, centres_px: np.ndarray, r_px: float) -> np.ndarray:
    """Area coverage (0..1) of filled discs, super-sampled like :func:`_coverage`."""
    ss = scene.ss
    out = np.zeros((scene.height, scene.width), np.float32)
    sub = (np.arange(ss) + 0.5) / ss - 0.5
    for c in np.asarray(centres_px, float):
        x0 = max(int(np.floor(c[0] - r_px)) - 1, 0)
        x1 = min(int(np.ceil(c[0] + r_px)) + 2, scene.width)
        y0 = max(int(np.floor(c[1] - r_px)) - 1, 0)
        y1 = min(int(np.ceil(c[1] + r_px)) + 2, scene.height)
        if x1 <= x0 or y1 <= y0:
            continue
        xs = (np.arange(x0, x1)[:, None] + sub[None, :]).ravel() - c[0]
        ys = (np.arange(y0, y1)[:, None] + sub[None, :]).ravel() - c[1]
        d = np.hypot(xs[None, :], ys[:, None])
        cov = np.clip((r_px - d) * ss + 0.5, 0.0, 1.0)
        h, w = y1 - y0, x1 - x0
        blk = cov.reshape(h, ss, w, ss).mean(axis=(1, 3)).astype(np.float32)
        np.maximum(out[y0:y1, x0:x1], blk, out=out[y0:y1, x0:x1])
    return out


def _compose(scene: _Scene, bg: np.ndarray, vig: np.ndarray | None, films_px, pins_px,
             rng: np.random.Generator) -> np.ndarray:
    import cv2

    look = scene.look
    C = _coverage(scene, films_px, look.film_width_px)
    r_px = look.pin_radius_d1 * scene.px_per_d1
    P = _disc_coverage(scene, pins_px, r_px)
    if look.dark_films:
        img = bg * (1.0 - look.film_level * C)
    else:
        img = bg + look.film_level * C
    img = img * (1.0 - P) + look.pin_level * P
    if vig is not None:
        img = img * vig
    if look.blur > 0:
        img = cv2.GaussianBlur(img, (0, 0), sigmaX=look.blur, sigmaY=look.blur)
    if look.noise > 0:
        n = rng.standard_normal(img.shape).astype(np.float32)
        img = img + look.noise * (1.0 + np.sqrt(np.clip(img, 0, None))) * 0.5 * n
    return np.clip(np.rint(img * 255.0), 0, 255).astype(np.uint8)


def _resolve_look(look, overrides: dict) -> Look:
    if isinstance(look, str):
        if look not in LOOKS:
            raise ValueError(f"look must be one of {sorted(LOOKS)} or a Look, got {look!r}")
        look = LOOKS[look]
    elif not isinstance(look, Look):
        raise ValueError(f"look must be a name or a Look, got {type(look).__name__}")
    changes = {k: v for k, v in overrides.items() if v is not None}
    return replace(look, **changes) if changes else look


def _frame_plan(shapes, times_s, fps, pre_t1_s):
    times = np.asarray(times_s, dtype=float).ravel()
    if times.size == 0:
        raise ValueError("times_s is empty: give the post-T1 frame times (s since the T1)")
    if np.any(times < 0) or np.any(np.diff(times) <= 0):
        raise ValueError("times_s must be >= 0 (s since the T1) and strictly increasing")
    if fps is None:
        if times.size < 2:
            raise ValueError("fps is needed when only one frame time is given")
        fps = 1.0 / float(np.median(np.diff(times)))
    fps = float(fps)
    if not (fps > 0 and math.isfinite(fps)):
        raise ValueError(f"fps must be > 0, got {fps!r}")
    if not callable(shapes):
        shapes = list(shapes)
        if len(shapes) != times.size:
            raise ValueError(f"{len(shapes)} shapes for {times.size} times_s: give one shape per "
                             "post-T1 frame time (see snapshots_at)")
    n_pre = int(math.ceil(pre_t1_s * fps - 1e-9)) if pre_t1_s > 0 else 0
    t_pre = times[0] - np.arange(n_pre, 0, -1) / fps
    t_pre = t_pre[t_pre < 0]
    return shapes, times, t_pre, fps


def _iter_render(shapes, times_s, *, pins, look, width_px, height_px, fps, px_per_d1, d1_m,
                 rotation_deg, perspective, perspective_dir_deg, offset_px, seed, pre_t1_s,
                 rod_travel, c_start, supersample, film_width_px, noise, blur, vignette,
                 smooth, homography, background_image):
    shapes, times, t_pre, fps = _frame_plan(shapes, times_s, fps, pre_t1_s)
    look = _resolve_look(look, {"film_width_px": film_width_px, "noise": noise, "blur": blur,
                                "vignette": vignette})
    first = shapes(float(times[0])) if callable(shapes) else shapes[0]
    films0 = _films_of(first)
    pins = (np.array([f[-1] for f in films0[1:]]) if pins is None
            else np.asarray(pins, dtype=float))
    if pins.shape != (4, 2):
        raise ValueError(f"pins must be (4, 2) in units of d1, got {pins.shape}")
    width = int(width_px)
    height = int(height_px) if height_px is not None else int(round(width * 3 / 4))
    if not (16 <= width <= 8192 and 16 <= height <= 8192):
        raise ValueError(f"image size {width}x{height} px out of range 16..8192")
    origin, R = device_frame(pins)
    ex = R[0]
    dev = (pins - origin) @ R.T
    span_x = float(dev[:, 0].max() - dev[:, 0].min()) + 2 * look.pin_radius_d1 + 0.2
    span_y = float(dev[:, 1].max() - dev[:, 1].min()) + 2 * look.pin_radius_d1 + 0.2
    if pre_t1_s > 0:
        span_x += rod_travel
    if homography is not None:
        H = np.asarray(homography, dtype=float)
        if H.shape != (3, 3) or not np.all(np.isfinite(H)) or abs(H[2, 2]) < 1e-300:
            raise ValueError("homography must be a finite 3x3 matrix (device d1 units -> px)")
        H = H / H[2, 2]
        if px_per_d1 is None:  # local scale at the device centre (pin sizes, metadata)
            c = np.mean(pins, axis=0)
            e = 1e-3
            q = apply_homography(H, np.array([c, c + [e, 0.0], c + [0.0, e]]))
            a, b = q[1] - q[0], q[2] - q[0]
            px_per_d1 = math.sqrt(abs(float(a[0] * b[1] - a[1] * b[0]))) / e
        px_per_d1 = float(px_per_d1)
    else:
        if px_per_d1 is None:
            px_per_d1 = 0.85 * min(width / span_x, height / span_y)
        px_per_d1 = float(px_per_d1)
        H = camera_homography(pins, width, height, px_per_d1, rotation_deg=rotation_deg,
                              perspective=perspective, perspective_dir_deg=perspective_dir_deg,
                              offset_px=offset_px)
    ss = int(supersample)
    if not 1 <= ss <= 8:
        raise ValueError(f"supersample must be in 1..8, got {supersample!r}")
    scene = _Scene(width, height, H, look, ss, px_per_d1, float(d1_m))
    rng = np.random.default_rng(seed)
    bg = _background(width, height, look, rng)
    if background_image is not None:  # after _background: the noise stream stays the same
        bg = np.asarray(background_image, dtype=np.float32)
        if bg.shape != (height, width) or not np.all(np.isfinite(bg)):
            raise ValueError(f"background_image must be a finite ({height}, {width}) array of "
                             f"grey levels 0..1, got shape {bg.shape}")
    vig = _vignette(width, height, look.vignette) if look.vignette > 0 else None
    meta = {
        "synthetic": True,
        "generator": "pipeline.synthetic.render_experiment",
        "look": asdict(look), "width_px": width, "height_px": height, "fps": fps,
        "px_per_d1": px_per_d1, "d1_m": float(d1_m), "px_per_m_nominal": px_per_d1 / d1_m,
        "rotation_deg": float(rotation_deg), "perspective": float(perspective),
        "perspective_dir_deg": float(perspective_dir_deg), "offset_px": list(offset_px),
        "homography_d1_to_px": H.tolist(), "seed": seed, "pre_t1_s": float(pre_t1_s),
        "rod_travel_d1": float(rod_travel), "supersample": ss,
        "pins_d1": pins.tolist(), "pins_px": apply_homography(H, pins).tolist(),
        "n_pre_t1_frames": int(t_pre.size), "n_frames": int(t_pre.size + times.size),
        "t1_frame": int(t_pre.size), "t1_time_s": float(t_pre.size / fps - times[0]),
    }
    yield meta

    def to_m(p_d1: np.ndarray) -> np.ndarray:
        return (p_d1 - origin) @ R.T * d1_m

    k = 0
    # pre-T1: sliding pins move towards their final place, old film shrinks linearly to 0
    if t_pre.size:
        half = 0.5 * float(np.linalg.norm(pins[1] - pins[0]))
        start = pins.copy()
        start[2:] -= rod_travel * ex
        a0 = 0.5 * float(np.linalg.norm(0.5 * (start[2] + start[3]) - 0.5 * (start[0] + start[1])))
        c0 = c_start if c_start is not None else max(half - a0 / math.sqrt(3.0), 0.1)
        span = max(float(-t_pre[0]), 1e-12)
        for t in t_pre:
            f = float(-t / span)  # 1 at the first frame, -> 0 at the T1
            p_now = pins.copy()
            p_now[2:] -= rod_travel * f * ex
            films = pre_t1_films(p_now, c0 * f)
            films_px = [apply_homography(H, p) for p in films]
            img = _compose(scene, bg, vig, films_px, apply_homography(H, p_now), rng)
            row = {"frame": k, "t_s": float(t), "phase": "pre_t1",
                   "l1_px": np.nan, "l1_m": np.nan, "l1_arc_px": np.nan, "l1_arc_m": np.nan,
                   "xl_px": np.nan, "yl_px": np.nan, "xr_px": np.nan, "yr_px": np.nan,
                   "xl_m": np.nan, "yl_m": np.nan, "xr_m": np.nan, "yr_m": np.nan,
                   "l_old_m": 2 * c0 * f * d1_m, "pins_moving": True}
            yield row, img
            k += 1
    pins_px = apply_homography(H, pins)
    for i, t in enumerate(times):
        shape = shapes(float(t)) if callable(shapes) else shapes[i]
        films = [smooth_polyline(f, smooth) for f in _films_of(shape)]
        films_px = [apply_homography(H, p) for p in films]
        img = _compose(scene, bg, vig, films_px, pins_px, rng)
        new, new_px = films[0], films_px[0]
        vl, vr = new_px[0], new_px[-1]
        ml, mr = to_m(new[0]), to_m(new[-1])
        row = {"frame": k, "t_s": float(t), "phase": "post_t1",
               "l1_px": float(np.hypot(*(vr - vl))), "l1_m": float(np.hypot(*(mr - ml))),
               "l1_arc_px": _polyline_length(new_px), "l1_arc_m": _polyline_length(new) * d1_m,
               "xl_px": float(vl[0]), "yl_px": float(vl[1]), "xr_px": float(vr[0]),
               "yr_px": float(vr[1]), "xl_m": float(ml[0]), "yl_m": float(ml[1]),
               "xr_m": float(mr[0]), "yr_m": float(mr[1]), "l_old_m": 0.0,
               "pins_moving": False}
        yield row, img
        k += 1


_DEFAULTS = dict(pins=None, look="backlit", width_px=640, height_px=None, fps=None,
                 px_per_d1=None, d1_m=0.04, rotation_deg=0.0, perspective=0.0,
                 perspective_dir_deg=30.0, offset_px=(0.0, 0.0), seed=0, pre_t1_s=0.0,
                 rod_travel=0.15, c_start=None, supersample=4, film_width_px=None, noise=None,
                 blur=None, vignette=None, smooth=1, homography=None, background_image=None)


def _truth_frame(rows: list[dict], meta: dict):
    import pandas as pd

    df = pd.DataFrame(rows, columns=list(TRUTH_COLUMNS))
    df["frame"] = df["frame"].astype(int)
    df["pins_moving"] = df["pins_moving"].astype(bool)
    df.attrs.update(meta)
    return df


def render_frames(shapes: Sequence | Callable, times_s, **options):
    """Render a SYNTHETIC experiment in memory.

    Parameters are those of :func:`render_experiment` (without ``path``/``codec``).

    Returns
    -------
    truth : pandas.DataFrame
        Columns :data:`TRUTH_COLUMNS`; ``truth.attrs`` holds the rendering metadata
        (``"synthetic": True``, homography, pins in px, fps, ``t1_frame``).
    frames : ndarray, (n_frames, height, width) uint8
        Grey-level frames.
    """
    unknown = set(options) - set(_DEFAULTS)
    if unknown:
        raise TypeError(f"unknown options {sorted(unknown)}")
    gen = _iter_render(shapes, times_s, **{**_DEFAULTS, **options})
    meta = next(gen)
    rows, imgs = [], []
    for row, img in gen:
        rows.append(row)
        imgs.append(img)
    return _truth_frame(rows, meta), np.stack(imgs)


def render_experiment(shapes: Sequence | Callable, times_s, *, path, codec: str = "MJPG",
                      quality: int | None = None, progress: bool = False, **options):
    r"""Render a SYNTHETIC T1 video (or PNG frame folder) and return its exact truth table.

    Parameters
    ----------
    shapes : sequence of Snapshot or of 5 polylines, or callable ``t_s -> 5 polylines``
        Post-T1 film shapes in units of d1 (order of :class:`simulator.Snapshot`), one per entry
        of ``times_s``. Use :func:`snapshots_at` to pick them from a :class:`simulator.SimResult`.
    times_s : array_like
        Post-T1 frame times, seconds since the T1 (>= 0, increasing; uniform spacing 1/fps
        expected). A first time > 0 puts the T1 between two frames.
    path : str or Path
        Output video file (``.avi`` for MJPG/FFV1, ``.mp4`` for mp4v) or folder
        (``codec="png-folder"``). Written atomically; ``<path>.synthetic.json`` (metadata,
        ``"synthetic": true``) and ``<path>.truth.csv`` are written beside it.
    codec : {"MJPG", "mp4v", "FFV1", "png-folder"}
        Compression. MJPG and mp4v add real compression artefacts; png-folder is lossless.
    quality : int, optional
        Encoder quality 0..100 (MJPG/mp4v), default OpenCV's.
    progress : bool
        Show a tqdm bar.
    pins : (4, 2) array, optional
        Pins in d1 units, order left-bottom, left-top, right-bottom, right-top; default the last
        points of the lateral films of the first shape.
    look : str or Look
        One of :data:`LOOKS` (``"backlit"``, ``"reflected"``, ``"noisy"``, ``"blurred"``,
        ``"vignetted"``) or a :class:`Look`.
    width_px, height_px : int
        Image size (default 640 x 480; height defaults to 3/4 of the width).
    fps : float, optional
        Frame rate (1/s); default from the spacing of ``times_s``.
    px_per_d1 : float, optional
        Scale (px per d1); default: the device fills about 85 % of the frame. A large value
        gives a tight crop with the pins outside the image.
    d1_m : float
        Fixed-pin spacing in metres (default 0.04), for the ``*_m`` truth columns.
    rotation_deg, perspective, perspective_dir_deg, offset_px
        Camera pose (see :func:`camera_homography`).
    homography : (3, 3) array, optional
        The camera map itself, device coordinates (units of d1, y up, the frame of ``pins``)
        to image pixels; replaces the pose options (used to replicate a measured camera, e.g.
        from a :class:`pipeline.calibrate.Calibration`). ``px_per_d1`` then defaults to its
        local scale at the device centre.
    background_image : (height, width) array, optional
        Static background grey levels (0..1 of full scale) instead of the look's smooth
        random field (``background`` and ``unevenness`` are then not used), e.g. a measured
        one.
    film_width_px, noise, blur, vignette : float, optional
        Override the look's values.
    seed : int
        Seed for background and noise.
    pre_t1_s : float
        Seconds of pre-T1 footage: the sliding pins move by ``rod_travel`` (d1) towards their
        final place while the old central film (perpendicular to the new one) shrinks linearly
        to a four-fold vertex at t = 0.
    c_start : float, optional
        Old-film half-length at the first pre-T1 frame (d1); default from Plateau's 120 degrees
        at the starting pin positions (at least 0.1).
    supersample : int
        Sub-pixels per pixel and axis for the anti-aliasing (default 4).
    smooth : int
        Draw each post-T1 film as the cubic spline through its simulated nodes, ``smooth``
        points per segment (:func:`smooth_polyline`); 1 (default) draws the polygon itself.
        The truth's vertices are the nodes' ends either way; ``l1_arc`` follows the curve
        drawn.

    Returns
    -------
    pandas.DataFrame
        Truth table, columns :data:`TRUTH_COLUMNS` (units in the names), one row per frame;
        ``.attrs`` holds the metadata also written to the sidecar.
    """
    import cv2

    from .atomic import atomic_dir, atomic_path, write_text_atomic

    if codec not in _CODECS:
        raise ValueError(f"codec must be one of {sorted(_CODECS)}, got {codec!r}")
    unknown = set(options) - set(_DEFAULTS)
    if unknown:
        raise TypeError(f"unknown options {sorted(unknown)}")
    path = Path(path)
    gen = _iter_render(shapes, times_s, **{**_DEFAULTS, **options})
    meta = next(gen)
    meta.update({"codec": codec, "path": str(path)})
    n = meta["n_frames"]
    it = gen
    if progress:
        from tqdm.auto import tqdm

        it = tqdm(gen, total=n, desc=f"render {path.name}", unit="frame")
    rows = []
    if codec == "png-folder":
        with atomic_dir(path) as tmp:
            for row, img in it:
                cv2.imwrite(str(tmp / f"frame_{row['frame']:06d}.png"), img)
                rows.append(row)
    else:
        ext = _CODECS[codec]
        if path.suffix.lower() != ext:
            raise ValueError(f"codec {codec} writes {ext} files; got path {path}")
        with atomic_path(path) as tmp:
            writer = cv2.VideoWriter(str(tmp), cv2.VideoWriter_fourcc(*codec), meta["fps"],
                                     (meta["width_px"], meta["height_px"]), True)
            if not writer.isOpened():
                raise RuntimeError(f"OpenCV cannot write codec {codec} to {path}")
            if quality is not None:
                writer.set(cv2.VIDEOWRITER_PROP_QUALITY, float(quality))
            try:
                for row, img in it:
                    writer.write(cv2.cvtColor(img, cv2.COLOR_GRAY2BGR))
                    rows.append(row)
            finally:
                writer.release()
    truth = _truth_frame(rows, meta)
    with atomic_path(Path(str(path) + ".truth.csv")) as tmp:
        truth.to_csv(tmp, index=False, float_format="%.9g")
    write_text_atomic(Path(str(path) + ".synthetic.json"), json.dumps(meta, indent=2))
    return truth


def demo_shapes(w: float = math.sqrt(3.0), *, l_final: float | None = None, tau_s: float = 0.2,
                bow: float = 0.08, l0: float = 0.05) -> Callable[[float], list[np.ndarray]]:
    """A simple analytic SYNTHETIC relaxation (not a model): ``t_s -> 5 polylines`` (d1 units).

    l1 grows as ``lf - (lf - l0) exp(-t/tau_s)`` (``lf = w - 1/sqrt(3)`` by default); the
    lateral films are circular arcs from vertex to pin whose sagitta is ``bow`` x chord x
    (1 - l1/lf) (curved while moving, straight at equilibrium). Useful for tests of curved
    films independent of the simulator.
    """
    lf = w - 1 / math.sqrt(3.0) if l_final is None else l_final
    pins = np.array([[-w / 2, -0.5], [-w / 2, 0.5], [w / 2, -0.5], [w / 2, 0.5]])

    def arc(a, b, sag, n=41):
        ch = b - a
        L = float(np.linalg.norm(ch))
        nrm = np.array([-ch[1], ch[0]]) / L
        s = np.linspace(0, 1, n)
        if abs(sag) < 1e-12:
            return a + s[:, None] * ch
        # circle through a and b with sagitta sag (signed, along nrm)
        Rr = (L * L / 4 + sag * sag) / (2 * abs(sag))
        mid = 0.5 * (a + b)
        centre = mid + nrm * (sag - np.sign(sag) * Rr)
        th_a = math.atan2(*(a - centre)[::-1])
        th_b = math.atan2(*(b - centre)[::-1])
        dth = (th_b - th_a + math.pi) % (2 * math.pi) - math.pi
        th = th_a + s * dth
        return centre + Rr * np.c_[np.cos(th), np.sin(th)]

    def shape(t: float) -> list[np.ndarray]:
        L = lf - (lf - l0) * math.exp(-max(t, 0.0) / tau_s)
        vl, vr = np.array([-L / 2, 0.0]), np.array([L / 2, 0.0])
        k = bow * (1 - L / lf)
        out = [np.array([vl, vr])]
        # bow the lateral films outwards-from-the-centre side (lagging behind the vertex)
        for v, p, sgn in ((vl, pins[0], 1), (vl, pins[1], -1), (vr, pins[2], -1),
                          (vr, pins[3], 1)):
            ch = float(np.linalg.norm(p - v))
            out.append(arc(v, p, sgn * k * ch))
        return out

    return shape
