r"""Per-frame detection of the film network: a pure function of one frame (no I/O).

Method
------
1. **Ridge image.** Films are thin lines: a grey-level black-hat (dark films) or top-hat
   (bright films) with a square kernel a few film widths wide removes the uneven background
   and the pins, leaving the films; pixels above a noise threshold keep the excess as weight.
   Polarity, film width, noise and threshold are estimated from the footage
   (:func:`estimate_appearance`), never assumed.
2. **Film pieces near the vertices.** Each lateral film is modelled, in a frame anchored at
   its vertex and tangent to it, as :math:`b(a) = c_0 + c_1 a + c_2 a^2` over
   :math:`a\in[a_{min}, a_{max}]` (``a`` along the film, ``b`` across). The core of the
   junction (``a < a_min``, a few film widths, where the films merge and real Plateau borders
   swell) is excluded. Film pixels are binned along ``a``; each bin gives a sub-pixel centre
   (weighted centroid across the film, unbiased for any symmetric profile); a weighted least
   squares fit of the bin centres gives the curve and its covariance.
3. **Vertices.** A three-fold vertex is the point where its films' curves meet: a weighted
   Gauss-Newton solve of :math:`b_k(x) - \mathrm{poly}_k(a_k(x)) = 0` over its two lateral
   films and, when long enough to fit, the central film (new film l1 after the T1, old film
   before). The covariance of the curves gives each vertex's covariance and ``l1_err_px``.
   Curved films are handled by the quadratic term (no straight-film assumption).
4. **Topology.** The four lateral curves alone decide it: pairing them left (LB+LT) and right
   (RB+RT) gives a signed new-film length ``signed_l1_px`` along the device axis, positive
   after the T1 and negative before it (the old film), crossing 0 at the four-fold vertex.
5. **Tracking.** With the previous frame's result (``prior``) the search is a small band
   around each predicted film piece; without one (first frame, after a loss) each lateral
   film is traced from its pin (or from where it enters the image) to the junction.

Image coordinates: x right, y down, pixel centres at integers.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from .compiled import AVAILABLE as _HAVE_NUMBA
from .compiled import njit as _njit

LATERAL = ("left-bottom", "left-top", "right-bottom", "right-top")
#: polynomial coefficients per film piece (up to cubic)
NC = 4
#: vertex index of each lateral film: after the T1 (0 = left, 1 = right) and before (0 =
#: bottom, 1 = top)
_POST_V = (0, 0, 1, 1)
_PRE_V = (0, 1, 0, 1)

#: Flags that make a row not ``ok``.
BAD_FLAGS = frozenset({"no_films", "no_vertex", "pre_t1", "lost", "out_of_frame", "blur",
                       "low_contrast", "pins_moved", "unreadable", "uncertain", "blank_frame",
                       "unresolved"})
#: ``uncertain``: the vertex fits' own 1-sigma error of l1 above this (px). On the benchmark
#: videos it stays below 0.25 px in every frame; a frame far above it has vertices the fits do
#: not pin down (e.g. a piece of the wrong film in a window) and is not used
UNCERTAIN_PX = 1.0


# --------------------------------------------------------------------------- data types
@dataclass(frozen=True)
class Appearance:
    """How films look in this footage (estimated once per video).

    Attributes
    ----------
    dark_films : bool
        True: films darker than the background (backlit); False: brighter (reflected light).
    width_px : float
        Box-equivalent film width (px): area / peak of the transverse ridge profile.
    kernel : int
        Odd side (px) of the black-/top-hat kernel.
    threshold : float
        Ridge threshold (grey levels).
    noise : float
        Robust noise sigma of the ridge image (grey levels).
    amplitude : float
        Typical ridge peak on a film (grey levels).
    pre_sigma : float
        Gaussian pre-smoothing (px) applied before the hat transform (0 = none).
    base : float
        Background level of the ridge image (grey levels; its median).
    core_px : float
        Junction core (px) used instead of the default :attr:`a_min` when larger: films whose
        visible body is wider than the ridge measured (:func:`_visible_core`); 0 = none.
    traced : bool
        Films were traced in the frame the look was estimated from. False: none was, and
        ``width_px`` and ``amplitude`` are fallbacks (2 px; the ridge image's 99.9th
        percentile), so the contrast they imply says nothing about the films.
    """

    dark_films: bool
    width_px: float
    kernel: int
    threshold: float
    noise: float
    amplitude: float
    pre_sigma: float = 0.0
    base: float = 0.0
    core_px: float = 0.0
    traced: bool = True

    @property
    def a_min(self) -> float:
        """Junction core excluded from the fits (px)."""
        # half the film (where the neighbouring films' edges leave a row across this one)
        # + 2 rows of the running mean along the film + bilinear sampling; wider swollen
        # borders are trimmed from the data (_trim_swollen). The curves are extrapolated
        # across this core to the vertex: a larger core biased l1 on films curved near
        # their vertices (-0.12 px over the first 10 post-T1 frames with 1.2 w + 4).
        return max(0.5 * self.width_px + 2.5, 3.0, self.core_px)


@dataclass(frozen=True)
class BranchFit:
    """A film piece fitted near a vertex: :math:`b(a) = \\sum_k c_k a^k` (degree 1 to 3, the
    lowest the data do not reject) in the frame (origin, t, n = t turned +90 degrees), px.

    Attributes
    ----------
    origin, t : (2,) arrays
        Frame origin (px) and unit tangent.
    coef : (4,) array
        Polynomial coefficients (zeros above the fitted degree).
    cov : (4, 4) array
        Their covariance (px^2 ...).
    a_lo, a_hi : float
        Fitted range along the film (px).
    n_bins : int
        Number of 1-px bins used.
    width_px : float
        Apparent film width in this frame: sqrt(12) x the RMS width of the row profiles inside
        the centroid window (px; compared with the appearance's width for the ``blur`` flag).
    amplitude : float
        Mean ridge peak along the piece (grey levels).
    rms_px : float
        RMS scatter of the bin centres about the curve (px).
    """

    origin: np.ndarray
    t: np.ndarray
    coef: np.ndarray
    cov: np.ndarray
    a_lo: float
    a_hi: float
    n_bins: int
    width_px: float
    amplitude: float
    rms_px: float

    @property
    def n(self) -> np.ndarray:
        return np.array([-self.t[1], self.t[0]])

    @functools.cached_property
    def _floats(self) -> tuple[float, ...]:
        """``(ox, oy, tx, ty, c0, c1, c2, c3)`` as Python floats (scalar evaluations: the
        same float64 arithmetic as on numpy scalars, several times cheaper)."""
        return tuple(self.origin.tolist() + self.t.tolist() + self.coef.tolist())

    def local(self, x: np.ndarray) -> tuple[float, float]:
        ox, oy, tx, ty = self._floats[:4]
        dx = float(x[0]) - ox
        dy = float(x[1]) - oy
        return dx * tx + dy * ty, -dx * ty + dy * tx

    def b_at(self, a):
        c = self.coef
        return c[0] + a * (c[1] + a * (c[2] + a * c[3]))

    def slope_at(self, a):
        if type(a) is float:
            _, c1, c2, c3 = self._floats[4:]
            return c1 + a * (2.0 * c2 + 3.0 * a * c3)
        c = self.coef
        return c[1] + a * (2.0 * c[2] + 3.0 * a * c[3])

    def var_at(self, a: float) -> float:
        v = a ** np.arange(NC, dtype=float)
        return float(v @ self.cov @ v)

    def points(self, a) -> np.ndarray:
        a = np.asarray(a, float)
        return (self.origin[None, :] + a[:, None] * self.t[None, :]
                + self.b_at(a)[:, None] * self.n[None, :])

    @functools.cached_property
    def packed(self) -> np.ndarray:
        """``[origin, t, coef, cov.ravel()]`` (24 values) for the compiled vertex solve."""
        return np.concatenate([self.origin, self.t, self.coef, self.cov.ravel()])

    def tangent_at(self, a: float) -> np.ndarray:
        return np.array(self._tangent_xy(a))

    def _tangent_xy(self, a: float) -> tuple[float, float]:
        s = float(self.slope_at(a))
        tx, ty = self._floats[2:4]
        dx, dy = tx - s * ty, ty + s * tx
        nd = math.hypot(dx, dy)
        return dx / nd, dy / nd


def _new_fit(origin, t, coef, cov, a_lo, a_hi, n_bins, width_px, amplitude,
             rms_px) -> BranchFit:
    """``BranchFit(...)`` with the same fields, without the frozen dataclass's ``__init__``
    (one ``object.__setattr__`` per field: ~6 us, five pieces a frame)."""
    f = object.__new__(BranchFit)
    f.__dict__.update(origin=origin, t=t, coef=coef, cov=cov, a_lo=a_lo, a_hi=a_hi,
                      n_bins=n_bins, width_px=width_px, amplitude=amplitude, rms_px=rms_px)
    return f


@dataclass(frozen=True)
class Detection:
    """Everything found in one frame.

    Attributes
    ----------
    phase : {"post", "pre", "none"}
        After the T1 (new film present), before it, or nothing found.
    vertices : (2, 2) array
        Post: [left, right] three-fold vertices; pre: [bottom, top] (px). NaN if not found.
    vertex_cov : (2, 2, 2) array
        Covariance of each vertex (px^2).
    l1_px, l1_arc_px, l1_err_px : float
        New film: vertex distance, arc length and 1-sigma error of ``l1_px`` (NaN before
        the T1).
    l_old_px : float
        Old central film length before the T1 (NaN after).
    signed_l1_px : float
        Signed new-film length from the four lateral films (see module docstring).
    centreline : (n, 2) array
        Central film (new or old) from vertex to vertex (px).
    branches : tuple
        BranchFit or None for the four lateral films (:data:`LATERAL`) and the central film.
    flags : tuple of str
        Quality flags (:data:`BAD_FLAGS` make the row not ok; ``short_l1`` and
        ``traced`` are informative).
    pred_err_px : float
        Distance between the predicted and the found vertices (px; NaN when traced).
    """

    phase: str
    vertices: np.ndarray = field(default_factory=lambda: np.full((2, 2), np.nan))
    vertex_cov: np.ndarray = field(default_factory=lambda: np.full((2, 2, 2), np.nan))
    l1_px: float = math.nan
    l1_arc_px: float = math.nan
    l1_err_px: float = math.nan
    l_old_px: float = math.nan
    signed_l1_px: float = math.nan
    centreline: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    branches: tuple = (None, None, None, None, None)
    flags: tuple = ()
    pred_err_px: float = math.nan

    @property
    def ok(self) -> bool:
        return self.phase == "post" and not (set(self.flags) & BAD_FLAGS)

    @property
    def found(self) -> bool:
        return self.phase in ("post", "pre") and all(map(math.isfinite,
                                                          self.vertices.ravel().tolist()))


# --------------------------------------------------------------------------- ridge image
@functools.lru_cache(maxsize=16)
def _rect_kernel(kernel: int) -> np.ndarray:
    """Square structuring element (cached: ``cv2.getStructuringElement`` costs ~0.1-0.4 ms
    per call, as much as the hat transform of a region of interest)."""
    import cv2

    k = cv2.getStructuringElement(cv2.MORPH_RECT, (kernel, kernel))
    k.setflags(write=False)
    return k


def _hat(img: np.ndarray, app_dark: bool, kernel: int, pre_sigma: float,
         native: bool = False) -> np.ndarray:
    """Black-hat (dark films) or top-hat of ``img``, float32 (``native``: integer frames
    give the frame's integer type, same values)."""
    import cv2

    ker = _rect_kernel(int(kernel))
    op = cv2.MORPH_BLACKHAT if app_dark else cv2.MORPH_TOPHAT
    if pre_sigma <= 0 and img.dtype in (np.uint8, np.uint16):
        # integer frames: min/max filters and the hat difference (closing >= img >= opening)
        # are exact in the native type, and several times faster than in float32. A region
        # cut from a frame (rows with a stride) is passed as it is: OpenCV takes it without
        # a copy and treats its edges as the image's (BORDER_REPLICATE there)
        if not (img.ndim == 2 and img.strides[1] == img.itemsize and img.strides[0] > 0):
            img = np.ascontiguousarray(img)
        r = cv2.morphologyEx(img, op, ker, borderType=cv2.BORDER_REPLICATE)
        return r if native else r.astype(np.float32)
    f = img.astype(np.float32, copy=False)
    if pre_sigma > 0:
        f = cv2.GaussianBlur(f, (0, 0), pre_sigma)
    return cv2.morphologyEx(f, op, ker, borderType=cv2.BORDER_REPLICATE)


def ridge_image(frame: np.ndarray, app: Appearance, roi=None) -> tuple[np.ndarray, int, int]:
    """Ridge (film-excess) image of ``frame`` or of ``roi = (x0, y0, x1, y1)``.

    Returns ``(ridge, x0, y0)`` with ridge float32 in grey levels.
    """
    h, w = frame.shape[:2]
    if roi is None:
        x0, y0, x1, y1 = 0, 0, w, h
    else:
        x0, y0, x1, y1 = roi
    pad = app.kernel + int(3 * app.pre_sigma) + 1
    X0, Y0 = max(x0 - pad, 0), max(y0 - pad, 0)
    X1, Y1 = min(x1 + pad, w), min(y1 + pad, h)
    # the hat of the padded region in the frame's own type, only the region made float32
    r = _hat(frame[Y0:Y1, X0:X1], app.dark_films, app.kernel, app.pre_sigma, native=True)
    return r[y0 - Y0:y1 - Y0, x0 - X0:x1 - X0].astype(np.float32, copy=False), x0, y0


def _bilinear(img: np.ndarray, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    h, w = img.shape
    x = np.minimum(np.maximum(x, 0), w - 1.001)
    y = np.minimum(np.maximum(y, 0), h - 1.001)
    xf = np.floor(x)
    yf = np.floor(y)
    fx, fy = x - xf, y - yf
    i = yf.astype(np.intp) * w + xf.astype(np.intp)
    flat = img.ravel()
    a, b = flat[i], flat[i + 1]
    c, d = flat[i + w], flat[i + w + 1]
    f8 = np.float64
    top = a + fx * np.subtract(b, a, dtype=f8)
    return top + fy * ((c + fx * np.subtract(d, c, dtype=f8)) - top)


# --------------------------------------------------------------------------- appearance
def _profile_stats(ridge, pts, dirs, half):
    """Transverse profiles (ridge minus local floor) at points with film directions."""
    offs = np.linspace(-half, half, int(4 * half) + 1)
    nrm = np.c_[-dirs[:, 1], dirs[:, 0]]
    X = pts[:, 0:1] + offs[None, :] * nrm[:, 0:1]
    Y = pts[:, 1:2] + offs[None, :] * nrm[:, 1:2]
    return offs, _bilinear(ridge, X, Y)


#: black/top-hat sizes (px) that look for the films' polarity and width: the first, and a
#: larger one where the films traced with the one before stand less than
#: :data:`WEAK_PROBE_SNR` above the noise (or none was traced), or fill more than
#: :data:`PROBE_FILL` of it. Films about as wide as the structuring element are not seen by it:
#: with 25 px films in 1280 px frames (a session-6 audit case) the 15 px top-hat scored higher
#: than the black-hat, and the bright gaps it traced stood 5.6 noise levels high (the dark films,
#: with a 31 px black-hat: 73); 20 px films measured 13 px with it (19.6 with 31 px), and H38
#: found their rows up to 5-13 px off
PROBE_KERNELS = (15, 31, 63)
#: films standing less high above the noise (noise levels) are weak: a larger probe is tried
#: (and the frame is smoothed before the hat: :func:`estimate_appearance`)
WEAK_PROBE_SNR = 8.0
#: a larger probe is taken over weak films where its films stand this many times higher ...
PROBE_GAIN = 2.0
#: ... or over films filling more than this fraction of the probe where it measures them
#: :data:`PROBE_WIDER` times wider, of the same polarity and standing out as well
PROBE_FILL = 0.6
PROBE_WIDER = 1.3
#: a larger probe's films measured wider than this (px) are not taken: 40 px films under 3 %
#: noise (H38) then gave ok rows up to 13 px off with l1_err_px ~0.2-0.7, where the first probe
#: found nothing and the video was refused; 25 px films, noisy or not, are measured right
MAX_PROBED_WIDTH_PX = 30.0


class _Probe(NamedTuple):
    """What one probe found (:func:`_probe`)."""

    dark: bool
    ridge: np.ndarray  # float32
    med: float
    noise: float
    width: float  # NaN where no film was traced
    amp: float
    traces: list

    @property
    def snr(self) -> float:
        """Traced films' peak above the ridge image's median, in noise levels (NaN: none)."""
        return (self.amp - self.med) / self.noise if math.isfinite(self.width) else math.nan

    def better_than(self, first: _Probe, probe: int) -> bool:
        """Whether this larger probe's result replaces ``first``'s (a ``probe`` px hat)."""
        if not first.snr >= WEAK_PROBE_SNR:  # (weak, or nothing traced: NaN counts as 0)
            return self.snr > PROBE_GAIN * (first.snr if first.snr > 0.0 else 0.0)
        return (first.width > PROBE_FILL * probe and self.dark == first.dark
                and self.width > PROBE_WIDER * first.width and self.snr >= first.snr)


#: the film polarities ``estimate_appearance(films=...)`` tries (True: dark films)
FILM_POLARITIES = {"auto": (True, False), "dark": (True,), "bright": (False,)}


def _probe(img, calibration, probe: int, floor: float, polarities=(True, False)) -> _Probe:
    """Polarity (the better of ``polarities``: True = dark films), ridge image (float32), its
    median and noise, and the traced films' width and amplitude (NaN where none was traced)
    with a ``probe`` px hat (see :func:`estimate_appearance`)."""
    best = None
    pins = (calibration is not None and calibration.has_pins
            and math.isfinite(calibration.pin_radius_px))
    for dark in polarities:
        r = _hat(img, dark, probe, 0.0, native=True)
        med, mad = _median_mad(r)
        if not pins:  # (the percentile of a float32 image is computed in float32)
            r = r.astype(np.float32, copy=False)
        noise = max(1.4826 * mad, floor)
        # around the pins the bilinear samples of the integer image are the float32 image's
        # (both exact in float64): only the chosen polarity is converted
        score = _polarity_score(r, calibration, med, noise, probe)
        if best is None or score > best[0]:
            best = (score, dark, r, med, noise)
    _, dark, r, med, noise = best
    r = r.astype(np.float32, copy=False)
    thr = med + 4.0 * noise
    # width and amplitude from traces of the films off the pins (or the strongest ridges)
    traces: list = []
    width, amp = _measure_width(r, calibration, thr, traces)
    return _Probe(dark, r, med, noise, width, amp, traces)


def estimate_appearance(frame: np.ndarray, calibration=None, films: str = "auto") -> Appearance:
    """Estimate film polarity, width, noise and threshold from one frame.

    Polarity (``films="auto"``): the hat transform (black or top) whose response around the
    pins (or over the frame if no pins are known) has the sharper peaks relative to its noise;
    ``"dark"`` (films darker than the background: backlit) or ``"bright"`` (reflected light)
    sets it instead. Width:
    box-equivalent (area / peak) of traced film profiles (:func:`_measure_width`). Noise:
    1.4826 x MAD of the ridge image. Both with a 15 px hat, or a larger one
    (:data:`PROBE_KERNELS`) where the films traced with it stand out weakly or not at all, or
    fill much of it.
    """
    img = np.asarray(frame)
    if img.dtype in (np.uint8, np.uint16):
        lo_, hi_ = _int_percentiles(img, (0.1, 99.9))
    else:
        lo_, hi_ = np.percentile(img, [0.1, 99.9])
    floor = max(0.005 * float(hi_ - lo_), 0.25)  # compressed flat backgrounds have MAD ~ 0
    pol = FILM_POLARITIES.get(films)
    if pol is None:
        raise ValueError(f"films must be one of {sorted(FILM_POLARITIES)}, not {films!r}")
    probe = PROBE_KERNELS[0]
    found = _probe(img, calibration, probe, floor, pol)
    for bigger in PROBE_KERNELS[1:]:
        weak = not found.snr >= WEAK_PROBE_SNR
        # (films as wide as a good part of the probe: it may fill them only in part)
        if not (weak or found.width > PROBE_FILL * probe) or bigger > min(img.shape[:2]) // 4:
            break
        trial = _probe(img, calibration, bigger, floor, pol)
        if not trial.better_than(found, probe):
            break  # (no better: a larger one will not be either)
        if not trial.width <= MAX_PROBED_WIDTH_PX:
            break  # (wider films: refused as before, see MAX_PROBED_WIDTH_PX)
        probe, found = bigger, trial
    dark, r, med, noise, width, amp, traces = found
    traced = math.isfinite(width)
    if not traced:
        width, amp = 2.0, float(np.percentile(r, 99.9))
    # smooth first if the films are not well above the noise, or were not traced at all
    pre_sigma = 1.0 if (amp - med) < WEAK_PROBE_SNR * noise or not traced else 0.0
    if pre_sigma:
        r = _hat(img, dark, probe, pre_sigma)
        med, mad = _median_mad(r)
        noise = max(1.4826 * mad, floor)
        traces = []
        width, amp = _measure_width(r, calibration, med + 4.0 * noise, traces)
        traced = math.isfinite(width)
        if not traced:
            width, amp = 2.0, float(np.percentile(r, 99.9))
    width = float(np.clip(width, 0.8, 40.0))
    kernel = 2 * int(math.ceil(0.9 * width + 2.5)) + 1
    med2, mad2 = _median_mad(_hat(img, dark, kernel, pre_sigma, native=True))
    noise2 = max(1.4826 * mad2, floor)
    thr2 = med2 + max(4.0 * noise2, 0.15 * (amp - med2))
    # (footage noisy enough to be smoothed first: its raw profiles do not give a visible width)
    core = 0.0 if pre_sigma else _visible_core(img, traces, width, kernel)
    return Appearance(dark_films=dark, width_px=width, kernel=kernel, threshold=thr2,
                      noise=noise2, amplitude=amp, pre_sigma=pre_sigma, base=med2,
                      core_px=core, traced=traced)


#: a film whose visible body is wider than its measured ridge by more than this (px) gets a
#: junction core of its own (:func:`_visible_core`)
VISIBLE_EXCESS_PX = 1.5


def _visible_core(img, traces, width: float, kernel: int) -> float:
    """Junction core (px) for films that look wider than the ridge measured, else 0.

    The ridge is what the chosen hat picks up; a film can show more than that: a bright strip
    edged by dark lines (a thick or slightly defocused film), or a dark band around a core
    brighter than the background. Only the strip or the core is then the measured film, and
    its neighbours' edges bias it within about their visible width of a vertex (an
    independent renderer's 5 px double-edged films: each vertex 0.7 px outward, l1 +1.5 px,
    every row ok; the rows across the laterals shifted by up to 1 px within 6 px of the
    vertex). The visible width is the full width at half maximum of the median
    |grey - local background| across the traced films (background: the profile's ends, a
    kernel away); where it exceeds the ridge's width by :data:`VISIBLE_EXCESS_PX`, the
    fits keep ``visible + 4.5`` px from the vertex (measured: core 10.5 px gives RMS 0.15 px
    on that look, 6.5 px 1.1 px). Plain dark or bright films (visible width = ridge width)
    keep the default core.
    """
    half = float(kernel)
    if not traces:
        return 0.0
    f = np.asarray(img, dtype=np.float32) if img.dtype not in (np.uint8, np.uint16) else img
    rows = []
    offs = None
    for pts, dirs in traces:
        offs, prof = _profile_stats(f, pts, dirs, half)
        rows.append(prof)
    P = np.concatenate(rows)
    far = np.abs(offs) >= half - 3.0
    dev = np.abs(P - np.median(P[:, far], axis=1)[:, None])
    prof = np.median(dev, axis=0)
    near = np.abs(offs) <= 0.5 * width + 4.0
    pk = float(prof[near].max())
    if not pk > 0:
        return 0.0
    hit = np.flatnonzero(near & (prof >= 0.5 * pk))
    visible = float(offs[hit[-1]] - offs[hit[0]])
    if visible <= width + VISIBLE_EXCESS_PX:
        return 0.0
    return visible + 4.5


def _median_mad(r: np.ndarray) -> tuple[float, float]:
    """``(median(r), median(|r - median(r)|))``; exact and O(n) from a histogram for
    unsigned integer images (a full-frame sort-based median costs ~5 ms)."""
    if r.dtype in (np.uint8, np.uint16):
        n = r.size
        counts = _histogram(r)
        cum = np.cumsum(counts)
        lo, hi = np.searchsorted(cum, [(n - 1) // 2, n // 2], side="right")
        # histogram of the deviations from the histogram itself: a median that may be a
        # half-integer makes 2 |r - med| an integer
        dev2 = np.abs(2 * np.arange(len(counts)) - int(lo + hi))
        cum = np.cumsum(np.bincount(dev2, weights=counts))
        dlo, dhi = np.searchsorted(cum, [(n - 1) // 2, n // 2], side="right")
        return 0.5 * float(lo + hi), 0.25 * float(dlo + dhi)
    med = float(np.median(r))
    return med, float(np.median(np.abs(r - med)))


def _histogram(img: np.ndarray) -> np.ndarray:
    """``np.bincount(img.ravel())`` of an unsigned integer image (int64 counts, trailing
    zeros possibly); ``cv2.calcHist`` for 8-bit images (~4x faster; its float32 counts are
    exact below 2**24 pixels)."""
    if img.dtype == np.uint8 and img.size < 1 << 24:
        import cv2

        h = cv2.calcHist([np.ascontiguousarray(img)], [0], None, [256], [0, 256])
        return h.ravel().astype(np.int64)
    return np.bincount(img.ravel())


def _int_percentiles(img: np.ndarray, qs) -> list[float]:
    """``np.percentile(img, qs)`` (linear interpolation) of an unsigned integer image, from its
    histogram."""
    n = img.size
    cum = np.cumsum(_histogram(img))
    out = []
    for q in qs:
        pos = q / 100.0 * (n - 1)
        i = int(math.floor(pos))
        a, b = np.searchsorted(cum, [i, min(i + 1, n - 1)], side="right")
        out.append(float(a) + (pos - i) * float(int(b) - int(a)))
    return out


@functools.lru_cache(maxsize=4)
def _circle(n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """``th = linspace(0, 2 pi, n, endpoint=False)``, ``cos(th)``, ``sin(th)`` and the unit
    directions ``c_[cos, sin]`` (read-only, cached: ~0.1 ms per pin and call otherwise)."""
    th = np.linspace(0, 2 * np.pi, n, endpoint=False)
    cs, sn = np.cos(th), np.sin(th)
    dirs = np.c_[cs, sn]
    for a in (th, cs, sn, dirs):
        a.setflags(write=False)
    return th, cs, sn, dirs


def _pin_circle(cal, k, r, n=360):
    th, cs, sn, _ = _circle(n)
    c = cal.pins_px[k]
    return th, c[0] + r * cs, c[1] + r * sn


def _polarity_score(r, cal, med, noise, probe: int = 15):
    if cal is not None and cal.has_pins and math.isfinite(cal.pin_radius_px):
        s = 0.0
        for k in range(4):
            # beyond the wedges between film and pin (which the wrong hat fills)
            rad = cal.pin_radius_px + 1.5 * probe + 2.0
            _, X, Y = _pin_circle(cal, k, rad)
            v = _bilinear(r, X, Y)
            s += (float(v.max()) - med) / noise
        return s
    return (float(np.percentile(r, 99.5)) - med) / noise


def _measure_width(r, cal, thr, traces_out: list | None = None):
    """Film width and peak from profiles across the films traced from the pins.

    The width is box-equivalent: area / peak of the transverse profile above half the
    threshold, median over the rows (exact for a box profile, 2.5 sigma for a Gaussian one).
    Unlike a second moment it is not inflated by the profile's tails (compression ringing,
    the hat's floor), which made thin films at low resolution look almost twice as wide.
    The profile reaches out 2.5 widths (at least 6 px), re-measured once if the film turns out
    wider than the first guess.
    """
    raw = []
    if cal is not None and cal.has_pins and math.isfinite(cal.pin_radius_px):
        for k in range(4):
            raw.append(_trace_from_pin(r, cal, k, thr, width_guess=3.0, max_len=40.0))
    else:
        # pins out of view (tight crop): from the strongest ridges entering at the border
        for _, p, inward in _border_candidates(r, thr, margin=8)[:4]:
            raw.append(_trace(r, p, inward, thr, step=2.4, half=8.0, max_len=40.0))
    traces = []
    for tr in raw:
        if tr is None or len(tr) < 4:
            continue
        dirs = np.diff(tr, axis=0)
        dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
        traces.append((tr[1:], dirs))
    if traces_out is not None:
        traces_out.extend(traces)
    if not traces:
        return math.nan, math.nan
    half = 6.0
    for _ in range(2):
        widths, amps = [], []
        for pts, dirs in traces:
            offs, prof = _profile_stats(r, pts, dirs, half)
            prof = np.clip(prof - thr * 0.5, 0, None)
            pk = prof.max(axis=1)
            ok = pk > 0
            if not ok.any():
                continue
            step = float(offs[1] - offs[0])
            widths.append(_median_of(prof.sum(axis=1)[ok] * step / pk[ok]))
            amps.append(_median_of(pk[ok]) + thr * 0.5)
        if not widths:
            return math.nan, math.nan
        width = _median_of(np.array(widths))
        if 2.5 * width <= half:
            break
        half = 2.5 * width
    return width, _median_of(np.array(amps))


def _median_of(a: np.ndarray) -> float:
    """``float(np.median(a))`` of a short non-empty float64 array, same value (the middle
    element or ``(a + b) / 2`` of the middle two), several times cheaper."""
    x = a.tolist()
    if not all(map(math.isfinite, x)):
        return float(np.median(a))
    return _median(x)


# --------------------------------------------------------------------------- tracing
def _trace(r, start, d0, thr, *, step, half, max_len):
    """Follow a ridge from ``start`` along ``d0``; returns (n, 2) points."""
    h, w = r.shape
    px, py = float(start[0]), float(start[1])
    nd = math.hypot(float(d0[0]), float(d0[1]))
    dx, dy = float(d0[0]) / nd, float(d0[1]) / nd
    offs = np.linspace(-half, half, int(4 * half) + 1)
    if USE_COMPILED:
        return _nb_trace(np.ascontiguousarray(r, dtype=np.float32), px, py, dx, dy,
                         float(thr), float(step), offs, float(max_len))
    offl = offs.tolist()
    gauss = np.exp(-0.5 * (offs / half) ** 2)
    nv = len(offl)
    pts = [(px, py)]
    miss = 0
    L = 0.0
    while L < max_len:
        qx, qy = px + step * dx, py + step * dy
        if not (1 <= qx < w - 2 and 1 <= qy < h - 2):
            break
        nx, ny = -dy, dx
        v = _bilinear(r, qx + offs * nx, qy + offs * ny) - thr
        np.maximum(v, 0.0, out=v)
        if not float(v.sum()) > 0:
            miss += 1
            if miss > 2:
                break
            px, py = qx, qy
            L += step
            continue
        miss = 0
        # centroid of the peak nearest the prediction (avoid jumping to a neighbour film)
        j = int(np.argmax(v * gauss))
        vl = v.tolist()
        lo, hi = j, j
        while lo > 0 and vl[lo - 1] > 0:
            lo -= 1
        while hi < nv - 1 and vl[hi + 1] > 0:
            hi += 1
        sw = swo = 0.0
        for i in range(lo, hi + 1):
            sw += vl[i]
            swo += vl[i] * offl[i]
        c = swo / sw
        qx, qy = qx + c * nx, qy + c * ny
        ex, ey = qx - px, qy - py
        ne = math.hypot(ex, ey)
        dx, dy = 0.5 * dx + 0.5 * ex / ne, 0.5 * dy + 0.5 * ey / ne
        nd = math.hypot(dx, dy)
        dx, dy = dx / nd, dy / nd
        px, py = qx, qy
        L += step
        pts.append((px, py))
    return np.array(pts)


def _trace_from_pin(r, cal, k, thr, *, width_guess, max_len):
    pins = cal.pins_px
    c = pins[k]
    rad = cal.pin_radius_px + 2.0 * width_guess + 2.0
    th, X, Y = _pin_circle(cal, k, rad)
    v = _bilinear(r, X, Y)
    centre = pins.mean(axis=0)
    to_c = centre - c
    to_c /= np.linalg.norm(to_c)
    dirs = _circle(len(th))[3]
    inward = dirs @ to_c > math.cos(math.radians(100))
    v = np.where(inward, v, -np.inf)
    j = int(np.argmax(v))
    if not (v[j] > thr):
        return None
    d0 = dirs[j]
    start = c + rad * d0
    return _trace(r, start, d0, thr, step=max(1.5, 0.8 * width_guess),
                  half=max(2.0 * width_guess + 2.0, 4.0), max_len=max_len)


def _border_candidates(r, thr, margin):
    """Ridge runs above ``thr`` along the four image borders (``margin`` px inside), strongest
    first: ``[(weight, point, inward direction), ...]``."""
    h, w = r.shape
    m = int(margin)
    cand = []
    sides = [(np.c_[np.arange(m, w - m), np.full(w - 2 * m, m)], np.array([0, 1.0])),
             (np.c_[np.arange(m, w - m), np.full(w - 2 * m, h - 1 - m)], np.array([0, -1.0])),
             (np.c_[np.full(h - 2 * m, m), np.arange(m, h - m)], np.array([1.0, 0])),
             (np.c_[np.full(h - 2 * m, w - 1 - m), np.arange(m, h - m)], np.array([-1.0, 0]))]
    for pts, inward in sides:
        v = r[pts[:, 1], pts[:, 0]] - thr
        i = 0
        while i < len(v):
            if v[i] > 0:
                j = i
                while j + 1 < len(v) and v[j + 1] > 0:
                    j += 1
                seg = slice(i, j + 1)
                wts = v[seg]
                p = (pts[seg] * wts[:, None]).sum(axis=0) / wts.sum()
                cand.append((float(wts.sum()), p.astype(float), inward))
                i = j + 1
            else:
                i += 1
    cand.sort(key=lambda c: -c[0])
    return cand


def _border_anchors(r, thr, ex, margin):
    """Where films enter the image (pins outside the frame): up to four (point, inward dir)."""
    cand = _border_candidates(r, thr, margin)[:4]
    if len(cand) < 4:
        return None
    P = np.array([c[1] for c in cand])
    cen = P.mean(axis=0)
    up = np.array([ex[1], -ex[0]])
    out = [None] * 4
    for (_, p, inward) in cand:
        dx, dy = float((p - cen) @ ex), float((p - cen) @ up)
        k = (0 if dy < 0 else 1) + (0 if dx < 0 else 2)
        if out[k] is not None:
            return None
        out[k] = (p, inward)
    return out


# --------------------------------------------------------------------------- compiled path
# The per-row profile analysis and the polynomial fits below, compiled with numba, do exactly
# what the numpy reference in _fit_pieces / _trim_swollen / _poly_fit does (same formulas,
# same float32/float64 steps; only the summation order of some reductions differs, ~1e-15
# relative). numpy pays 2-10 us per call on these ~10^4-sample arrays, which was most of the
# per-frame time. Without numba the reference path runs (same results).

#: use the compiled kernels when numba is importable (tests switch it off to compare)
USE_COMPILED = _HAVE_NUMBA


@_njit
def _nb_cholesky(G, D, L, z):
    """Compiled :func:`_nested_cholesky` into preallocated ``L`` (D x D) and ``z`` (D)."""
    n_ok = D
    for i in range(D):
        for j in range(i):
            acc = G[i, j]
            for k in range(j):
                acc -= L[i, k] * L[j, k]
            L[i, j] = acc / L[j, j]
        acc = G[i, i]
        for k in range(i):
            acc -= L[i, k] * L[i, k]
        if not acc > 1e-13 * G[i, i]:
            n_ok = i
            break
        L[i, i] = math.sqrt(acc)
        acc = G[i, D]
        for k in range(i):
            acc -= L[i, k] * z[k]
        z[i] = acc / L[i, i]
    return n_ok


@_njit
def _nb_back(L, z, d, c):
    for i in range(d - 1, -1, -1):
        acc = z[i]
        for k in range(i + 1, d):
            acc -= L[k, i] * c[k]
        c[i] = acc / L[i, i]


@_njit
def _nb_normal(Z, W, sel, D, G):
    for a in range(D + 1):
        for b in range(D + 1):
            G[a, b] = 0.0
    for r in range(Z.shape[0]):
        if not sel[r]:
            continue
        wr = W[r]
        for a in range(D + 1):
            za = Z[r, a] * wr
            for b in range(D + 1):
                G[a, b] += za * Z[r, b]


@_njit
def _nb_poly_fit(Ag, Bc, W, out_coef, out_cov, out_sel):
    """Compiled :func:`_poly_fit` (numbers only). Returns ``(ok, rss)``; coefficients and
    covariance (in px units, NC wide) in ``out_coef``/``out_cov``, used rows in ``out_sel``."""
    n = Ag.shape[0]
    span = Ag[n - 1] - Ag[0]
    if n >= 16 and span >= 15.0:
        max_deg = 3
    elif n >= 8 and span >= 8.0:
        max_deg = 2
    else:
        max_deg = 1
    D = max_deg + 1
    sc = max(span, 1.0)
    Z = np.empty((n, D + 1))
    for r in range(n):
        u = Ag[r] / sc
        Z[r, 0] = 1.0
        for k in range(1, D):
            Z[r, k] = Z[r, k - 1] * u
        Z[r, D] = Bc[r]
    G = np.empty((D + 1, D + 1))
    L = np.zeros((D, D))
    z = np.zeros(D)
    c = np.zeros(D)
    for r in range(n):
        out_sel[r] = True
    _nb_normal(Z, W, out_sel, D, G)
    n_ok = _nb_cholesky(G, D, L, z)
    if n_ok < D:
        return False, 0.0
    _nb_back(L, z, D, c)
    res = np.empty(n)
    asum = 0.0
    for r in range(n):
        acc = 0.0
        for k in range(D):
            acc += Z[r, k] * c[k]
        res[r] = Bc[r] - acc
        asum += abs(res[r])
    sig = 1.2533 * (asum / n)
    lim = max(3.0 * sig, 0.05)
    n_keep = 0
    for r in range(n):
        if abs(res[r]) <= lim:
            n_keep += 1
    if n_keep >= max_deg + 3 and n_keep < n:
        for r in range(n):
            out_sel[r] = abs(res[r]) <= lim
        _nb_normal(Z, W, out_sel, D, G)
        L[:, :] = 0.0
        z[:] = 0.0
        n_ok = _nb_cholesky(G, D, L, z)
        nn = n_keep
    else:
        nn = n
    bb = G[D, D]
    best_deg = -1
    best_rss = 0.0
    best_dof = 0
    zz = 0.0
    for k in range(2):
        if k < n_ok:
            zz += z[k] * z[k]
    for deg in range(1, max_deg + 1):
        dof = nn - (deg + 1)
        if deg + 1 > n_ok or dof < 1:
            break
        if deg > 1:
            zz += z[deg] * z[deg]
        rss = max(bb - zz, 0.0)
        if best_deg > 0 and (best_rss - rss) / max(rss / dof, 1e-300) < 7.0:
            break
        best_deg, best_rss, best_dof = deg, rss, dof
    if best_deg < 0:
        return False, 0.0
    deg = best_deg
    d1 = deg + 1
    c[:] = 0.0
    _nb_back(L, z, d1, c)
    # inverse of the leading block from the factor
    Li = np.zeros((d1, d1))
    for j in range(d1):
        Li[j, j] = 1.0 / L[j, j]
        for i in range(j + 1, d1):
            acc = 0.0
            for k in range(j, i):
                acc -= L[i, k] * Li[k, j]
            Li[i, j] = acc / L[i, i]
    rs = np.empty(nn)
    q = 0
    rss = 0.0
    wsum = 0.0
    for r in range(n):
        if out_sel[r]:
            acc = 0.0
            for k in range(d1):
                acc += Z[r, k] * c[k]
            e = Bc[r] - acc
            rs[q] = e
            q += 1
            rss += W[r] * e * e
            wsum += W[r]
    s0 = rss / best_dof
    if nn > 8:
        r0 = 0.0
        for i in range(nn):
            r0 += rs[i] * rs[i]
        infl = 1.0
        for lag in range(1, 5):
            acc = 0.0
            for i in range(lag, nn):
                acc += rs[i] * rs[i - lag]
            rho = acc / r0 if r0 > 0 else 0.0
            infl += 2.0 * max(rho, 0.0)
        s0 *= infl
    for a in range(NC):
        out_coef[a] = 0.0
        for b in range(NC):
            out_cov[a, b] = 0.0
    for a in range(d1):
        out_coef[a] = c[a] * sc ** (-a)
        for b in range(d1):
            acc = 0.0
            for k in range(d1):
                acc += Li[k, a] * Li[k, b]
            out_cov[a, b] = s0 * acc * sc ** (-a) * sc ** (-b)
    return True, rss / wsum if wsum > 0 else 0.0


@_njit
def _nb_pieces(v, Bo, lo, hi, cen_k, j0, w0, w1, usable, thr, hw, A, bp,
               st, coef, cov, geo):
    """Compiled rows -> fits of :func:`_fit_pieces` for all pieces.

    ``v`` (K, n_a, nb) float32 samples minus the background level; ``lo``/``hi`` (K, n_a)
    running-mean row ranges; ``cen_k`` (K) bool; ``j0``, ``w0``..``w1`` the centre sample and
    the centred window; ``usable`` (K, n_a) bool; ``A``/``bp`` (K, n_a) row positions and
    predicted centres. Per piece ``st[k]`` = 1 if fitted, ``coef[k]``/``cov[k]`` as
    :class:`BranchFit`, ``geo[k]`` = (a_lo, a_hi, n_bins, width, amplitude, rms).
    """
    K, n_a, nb = v.shape
    cs = np.empty((n_a + 1, nb), np.float32)
    vs = np.empty(nb)
    f4 = np.float32
    hw4 = np.float64(f4(hw + 0.5))
    lim_out = hw + 1.5
    cen = np.empty(n_a)
    Wr = np.empty(n_a)
    var = np.empty(n_a)
    peak = np.empty(n_a)
    ok = np.empty(n_a, np.bool_)
    for k in range(K):
        st[k] = 0
        for b in range(nb):
            cs[0, b] = 0.0
        for i in range(n_a):
            for b in range(nb):
                cs[i + 1, b] = cs[i, b] + v[k, i, b]
        n_good = 0
        n_use = 0
        for i in range(n_a):
            ok[i] = False
            l_, h_ = lo[k, i], hi[k, i]
            nr = max(h_ - l_, 1)
            jm = 0
            pk = -np.inf
            for b in range(nb):
                d = cs[h_, b] - cs[l_, b]
                vs[b] = np.float64(d) / nr
                if vs[b] > pk:
                    pk = vs[b]
                    jm = b
            if cen_k[k]:
                jm = j0
                pk = -np.inf
                for b in range(w0, w1 + 1):
                    if vs[b] > pk:
                        pk = vs[b]
            peak[i] = pk
            if usable[k, i]:
                n_use += 1
            good = usable[k, i] and pk > thr
            if not good:
                continue  # ok[i] stays False: the row's centre is never used
            n_good += 1
            mj = Bo[jm]
            sb = 0.0
            no = 0
            for b in range(nb):
                if abs(Bo[b] - mj) > lim_out:
                    sb += vs[b]
                    no += 1
            base = sb / max(no, 1)
            # mean shift (first step with the float32 centre, as in the reference)
            m = np.float64(f4(mj))
            W = 0.0
            S2 = 0.0
            for _ in range(3):
                W = 0.0
                S1 = 0.0
                S2 = 0.0
                # samples with weight o = 0 (|Bo - m| >= hw4) add exact zeros: only the
                # window, widened by two samples for the grid's rounding (Bo steps by 0.5)
                b0, b1 = 0, nb
                if math.isfinite(m):
                    b0 = max(int(math.floor((m - hw4 - Bo[0]) * 2.0)) - 2, 0)
                    b1 = min(int(math.floor((m + hw4 - Bo[0]) * 2.0)) + 3, nb)
                for b in range(b0, b1):
                    o = hw4 - abs(Bo[b] - m)
                    if o < 0.0:
                        o = 0.0
                    elif o > 1.0:
                        o = 1.0
                    x = np.float64(v[k, i, b]) - base
                    if x < 0.0:
                        x = 0.0
                    wt = o * x
                    W += wt
                    S1 += wt * Bo[b]
                    S2 += wt * Bo[b] * Bo[b]
                if W > 0:
                    m = S1 / W
            Wd = W if W > 0 else 1.0
            cen[i] = m
            Wr[i] = W
            var[i] = S2 / Wd - m * m
            ok[i] = W > 0.25 * thr
        if n_good < max(4.0, 0.5 * n_use):
            continue
        n_ok = 0
        for i in range(n_a):
            if ok[i]:
                n_ok += 1
        if n_ok < 4:
            continue
        if n_ok >= 12:
            vals = np.empty(n_ok)
            q = 0
            for i in range(n_a):
                if ok[i]:
                    vals[q] = var[i]
                    q += 1
            lim = 2.25 * np.median(vals) + 0.05
            cap = n_ok // 3
            c_ = 0
            for i in range(n_a):
                if ok[i]:
                    if c_ < cap and var[i] > lim:
                        ok[i] = False
                        c_ += 1
                    else:
                        break
            c_ = 0
            for i in range(n_a - 1, -1, -1):
                if ok[i]:
                    if c_ < cap and var[i] > lim:
                        ok[i] = False
                        c_ += 1
                    else:
                        break
            n_ok = 0
            for i in range(n_a):
                if ok[i]:
                    n_ok += 1
            if n_ok >= 12:
                # swollen rows inside the piece (a speck on the film), against the median of
                # the rows left
                q = 0
                for i in range(n_a):
                    if ok[i]:
                        vals[q] = var[i]
                        q += 1
                lim = 2.25 * np.median(vals[:n_ok]) + 0.05
                for i in range(n_a):
                    if ok[i] and var[i] > lim:
                        ok[i] = False
                        n_ok -= 1
        Ag = np.empty(n_ok)
        Bc = np.empty(n_ok)
        Wg = np.empty(n_ok)
        rows = np.empty(n_ok, np.int64)
        q = 0
        for i in range(n_a):
            if ok[i]:
                Ag[q] = A[k, i]
                Bc[q] = bp[k, i] + cen[i]
                Wg[q] = Wr[i]
                rows[q] = i
                q += 1
        sel = np.empty(n_ok, np.bool_)
        fitted, rr = _nb_poly_fit(Ag, Bc, Wg, coef[k], cov[k], sel)
        if not fitted:
            continue
        st[k] = 1
        first = -1
        last = -1
        nsel = 0
        sv = 0.0
        sa = 0.0
        for q in range(n_ok):
            if sel[q]:
                if first < 0:
                    first = q
                last = q
                nsel += 1
                sv += var[rows[q]]
                sa += peak[rows[q]]
        geo[k, 0] = Ag[first]
        geo[k, 1] = Ag[last]
        geo[k, 2] = nsel
        geo[k, 3] = math.sqrt(12.0 * max(sv / nsel, 0.0))
        geo[k, 4] = sa / nsel
        geo[k, 5] = math.sqrt(rr)


@_njit
def _nb_bilinear(img, x, y):
    """One sample of :func:`_bilinear` (same clipping and arithmetic)."""
    h, w = img.shape
    x = min(max(x, 0.0), w - 1.001)
    y = min(max(y, 0.0), h - 1.001)
    xf = math.floor(x)
    yf = math.floor(y)
    fx, fy = x - xf, y - yf
    i, j = int(yf), int(xf)
    a = np.float64(img[i, j])
    b = np.float64(img[i, j + 1])
    c = np.float64(img[i + 1, j])
    d = np.float64(img[i + 1, j + 1])
    top = a + fx * (b - a)
    return top + fy * ((c + fx * (d - c)) - top)


@_njit
def _nb_trace(r, px, py, dx, dy, thr, step, offs, max_len):
    """Compiled :func:`_trace` (same steps)."""
    h, w = r.shape
    nv = offs.shape[0]
    half = offs[nv - 1]
    gauss = np.exp(-0.5 * (offs / half) ** 2)
    v = np.empty(nv)
    cap = int(max_len / step) + 2
    pts = np.empty((cap, 2))
    pts[0, 0], pts[0, 1] = px, py
    n = 1
    miss = 0
    L = 0.0
    while L < max_len and n < cap:
        qx, qy = px + step * dx, py + step * dy
        if not (1 <= qx < w - 2 and 1 <= qy < h - 2):
            break
        nx, ny = -dy, dx
        tot = 0.0
        for i in range(nv):
            val = _nb_bilinear(r, qx + offs[i] * nx, qy + offs[i] * ny) - thr
            v[i] = val if val > 0.0 else 0.0
            tot += v[i]
        if not tot > 0:
            miss += 1
            if miss > 2:
                break
            px, py = qx, qy
            L += step
            continue
        miss = 0
        j = 0
        best = -1.0
        for i in range(nv):
            g = v[i] * gauss[i]
            if g > best:
                best = g
                j = i
        lo, hi = j, j
        while lo > 0 and v[lo - 1] > 0:
            lo -= 1
        while hi < nv - 1 and v[hi + 1] > 0:
            hi += 1
        sw = 0.0
        swo = 0.0
        for i in range(lo, hi + 1):
            sw += v[i]
            swo += v[i] * offs[i]
        c = swo / sw
        qx, qy = qx + c * nx, qy + c * ny
        ex, ey = qx - px, qy - py
        ne = math.hypot(ex, ey)
        dx, dy = 0.5 * dx + 0.5 * ex / ne, 0.5 * dy + 0.5 * ey / ne
        nd = math.hypot(dx, dy)
        dx, dy = dx / nd, dy / nd
        px, py = qx, qy
        L += step
        pts[n, 0], pts[n, 1] = px, py
        n += 1
    return pts[:n].copy()


# --------------------------------------------------------------------------- fitting
def _fit_piece(ridge, x0, y0, origin, t, pred, a_lo, a_hi, band, app, exclude=(),
               centred=False):
    """Fit one film piece (see :func:`_fit_pieces`); returns BranchFit or None."""
    q = exclude[0] if exclude else None
    return _fit_pieces(ridge, x0, y0, [(origin, t, pred, a_lo, a_hi, q)], band, app,
                       centred)[0]


def _fit_pieces(ridge, x0, y0, specs, band, app, centred=False, da=1.0, groups=None):
    """Fit film pieces from transverse ridge profiles, all pieces at once.

    Each spec is ``(origin, t, pred, a_lo, a_hi, exclude[, centred[, da]])`` with ``exclude``
    None or ``(point, radius)``. The ridge is sampled (bilinear, ``cv2.remap``) on a grid that
    follows the predicted curve ``pred`` (polynomial coefficients in the piece's frame): ``da``
    px along the film (default the argument, 1 px), 0.5 px across it over +-``band``. In each
    row the film centre is found by a mean shift of the background-subtracted profile inside a
    window of the film's width (its fixed point is the centre of a symmetric profile, whatever
    the noise in the window); rows whose peak (on 5-row averages) is below the threshold are
    dropped, and a piece whose film does not run through at least half of its usable rows is
    rejected (None). ``centred``: the window starts on the predicted curve (refinement)
    instead of on each row's peak. The row centres are then fitted by :func:`_poly_fit`.

    ``groups`` (one label per spec, default all equal): the 5-row averages of a piece run over
    the rows sampled for its group (as long as the group's longest piece), so that pieces
    fitted together in one call give exactly what separate calls per group would.
    """
    import cv2

    K = len(specs)
    out = [None] * K
    live = [k for k, sp in enumerate(specs) if sp[4] - sp[3] >= 3.0]
    if not live:
        return out
    specs = [specs[k] for k in live]
    grp = [0] * len(specs) if groups is None else [groups[k] for k in live]
    K = len(specs)
    das = [float(sp[7]) if len(sp) > 7 else float(da) for sp in specs]
    n_k = [int(math.floor((sp[4] - sp[3]) / d) + 1) for sp, d in zip(specs, das, strict=True)]
    n_a = max(n_k)
    Bo = _offsets(float(band))
    nb = len(Bo)
    if USE_COMPILED:
        return _fit_pieces_compiled(ridge, x0, y0, specs, live, grp, das, n_k, Bo, band, app,
                                    centred, out)
    step = np.arange(n_a, dtype=float)
    A = np.array([sp[3] for sp in specs])[:, None] + step[None, :] * np.array(das)[:, None]
    valid = A <= np.array([sp[4] for sp in specs])[:, None] + 1e-9
    O = np.array([sp[0] for sp in specs], float) - [x0, y0]
    T = np.array([sp[1] for sp in specs], float)
    N = np.empty_like(T)
    N[:, 0] = -T[:, 1]
    N[:, 1] = T[:, 0]
    Cp = np.zeros((K, NC))
    for k, sp in enumerate(specs):
        c = sp[2]
        Cp[k, :len(c)] = c
    bp = Cp[:, 0:1] + A * (Cp[:, 1:2] + A * (Cp[:, 2:3] + A * Cp[:, 3:4]))
    cx = O[:, 0:1] + A * T[:, 0:1] + bp * N[:, 0:1]
    cy = O[:, 1:2] + A * T[:, 1:2] + bp * N[:, 1:2]
    X = (cx[:, :, None] + Bo[None, None, :] * N[:, 0, None, None]).astype(np.float32)
    Y = (cy[:, :, None] + Bo[None, None, :] * N[:, 1, None, None]).astype(np.float32)
    v = cv2.remap(ridge, X.reshape(K * n_a, nb), Y.reshape(K * n_a, nb), cv2.INTER_LINEAR,
                  borderMode=cv2.BORDER_CONSTANT, borderValue=float(app.base))
    v = v.reshape(K, n_a, nb)
    v -= np.float32(app.base)
    h, w = ridge.shape
    inside = (cx >= band) & (cx <= w - 1 - band) & (cy >= band) & (cy <= h - 1 - band)
    # 5-row running mean along the film (for the peaks and the row backgrounds): rows
    # lo..hi-1 of the piece's group
    ii = np.arange(n_a)
    lo = np.empty((K, n_a), np.int64)
    hi = np.empty((K, n_a), np.int64)
    for g in set(grp):
        rows = [k for k in range(K) if grp[k] == g]
        ng = max(n_k[k] for k in rows)
        kk = min(2, (ng - 1) // 2)
        lo[rows] = np.minimum(np.maximum(ii - kk, 0), ng)
        hi[rows] = np.minimum(ii + kk + 1, ng)
    hw = _centroid_hw(app)
    cen_k = np.array([bool(sp[6]) if len(sp) > 6 else bool(centred) for sp in specs])
    j0 = int(np.argmin(np.abs(Bo)))
    win = np.nonzero(np.abs(Bo) <= hw)[0]
    usable = inside & valid
    for k, sp in enumerate(specs):
        if sp[5] is not None:
            q, rr = sp[5]
            usable[k] &= (cx[k] + x0 - q[0]) ** 2 + (cy[k] + y0 - q[1]) ** 2 > rr * rr
    thr = app.threshold - app.base
    # numpy reference (same numbers)
    cs = np.empty((K, n_a + 1, nb), v.dtype)
    cs[:, 0] = 0.0
    np.cumsum(v, axis=1, out=cs[:, 1:])
    kx = np.arange(K)[:, None]
    vs = (cs[kx, hi] - cs[kx, lo]) / np.maximum(hi - lo, 1)[:, :, None]
    j = np.argmax(vs, axis=2)
    peak = vs.max(axis=2)
    if cen_k.any():
        pk0 = vs[:, :, win[0]:win[-1] + 1].max(axis=2)
        j = np.where(cen_k[:, None], j0, j)
        peak = np.where(cen_k[:, None], pk0, peak)
    good = usable & (peak > thr)
    mj = Bo[j]
    outer = np.abs(Bo[None, None, :] - mj[:, :, None]) > hw + 1.5
    n_out = np.count_nonzero(outer, axis=2)
    base_row = np.where(outer, vs, 0.0).sum(axis=2) / np.maximum(n_out, 1)
    vv = v - base_row[:, :, None]
    np.maximum(vv, 0.0, out=vv)
    # mean shift in float32 (the samples are float32; sums of ~30 terms: ~1e-6 px)
    f4 = np.float32
    Bo4 = Bo.astype(f4)
    m = mj.astype(f4)
    for _ in range(3):
        om = np.abs(Bo4[None, None, :] - m[:, :, None])
        np.subtract(f4(hw + 0.5), om, out=om)
        np.clip(om, f4(0.0), f4(1.0), out=om)
        wts = om * vv
        W = wts.sum(axis=2)
        pos = W > 0
        Wd = np.where(pos, W, f4(1.0))
        m = np.where(pos, (wts @ Bo4) / Wd, m)
    W = W.astype(float)
    Wd = Wd.astype(float)
    cen = m.astype(float)
    var = (wts @ (Bo * Bo)) / Wd - cen * cen
    ok = good & (W > 0.25 * thr)
    n_good = good.sum(axis=1)
    n_use = usable.sum(axis=1)
    for k, sp in enumerate(specs):
        if n_good[k] < max(4, 0.5 * n_use[k]):
            continue  # the film does not run through most of the window: not this film
        r = ok[k]
        if r.sum() < 4:
            continue
        r = _trim_swollen(r, var[k])
        out[live[k]] = _poly_fit(A[k, r], bp[k, r] + cen[k, r], W[k, r], peak[k, r],
                                 var[k, r], sp[0], sp[1], app)
    return out


def _trim_swollen(ok: np.ndarray, var: np.ndarray) -> np.ndarray:
    """Drop the rows of a piece where the film looks swollen.

    ``var`` is each row's profile variance (px^2). Leading and trailing rows (at most a third
    of the rows at each end) whose apparent width exceeds 1.5x the piece's median are not
    this film alone: a Plateau border swelling into the junction, or a pin's meniscus. The
    fixed junction-core exclusion is kept small (the curves are extrapolated across it, and
    films curved near their vertex make that extrapolation biased); this removes what is
    wider than the film, wherever it ends. Then, with the median of the rows left, swollen
    rows inside the piece go too: a dust speck on or beside the film (an audit: specks of
    radius 2-4 px near a junction pulled the vertex by 2-3.5 px on rows marked ok).
    """
    idx = np.flatnonzero(ok)
    n = len(idx)
    if n < 12:
        return ok
    v = var[idx]
    lim = 2.25 * float(np.median(v)) + 0.05  # (1.5 x width)^2, width^2 = 12 var
    big = (v > lim).tolist()
    cap = n // 3
    lo = 0
    while lo < cap and big[lo]:
        lo += 1
    hi = 0
    while hi < cap and big[n - 1 - hi]:
        hi += 1
    out = ok.copy()
    out[idx[:lo]] = False
    if hi:
        out[idx[n - hi:]] = False
    idx = idx[lo:n - hi]
    if len(idx) >= 12:
        v = var[idx]
        out[idx[v > 2.25 * float(np.median(v)) + 0.05]] = False
    return out


@functools.lru_cache(maxsize=256)
def _row_ranges(grp, n_k, n_a):
    """Running-mean row ranges ``lo..hi-1`` (5 rows, within the piece's group); ``grp`` and
    ``n_k`` tuples. Cached (read-only arrays): the same few layouts recur every frame."""
    K = len(grp)
    ii = np.arange(n_a)
    lo = np.empty((K, n_a), np.int64)
    hi = np.empty((K, n_a), np.int64)
    for g in set(grp):
        rows = [k for k in range(K) if grp[k] == g]
        ng = max(n_k[k] for k in rows)
        kk = min(2, (ng - 1) // 2)
        lo[rows] = np.minimum(np.maximum(ii - kk, 0), ng)
        hi[rows] = np.minimum(ii + kk + 1, ng)
    lo.setflags(write=False)
    hi.setflags(write=False)
    return lo, hi


def _fit_pieces_compiled(ridge, x0, y0, specs, live, grp, das, n_k, Bo, band, app, centred,
                         out):
    """:func:`_fit_pieces` with the grid, row analysis and fits compiled (same numbers)."""
    import cv2

    K = len(specs)
    n_a = max(n_k)
    nb = len(Bo)
    par = np.zeros((K, 14))
    for k, sp in enumerate(specs):
        c = sp[2]
        ex_ = sp[5]
        par[k, 0:2] = sp[0]
        par[k, 2:4] = sp[1]
        par[k, 4:4 + len(c)] = c
        par[k, 8] = sp[3]
        par[k, 9] = sp[4]
        par[k, 10] = das[k]
        if ex_ is not None:
            par[k, 11:13] = ex_[0]
            par[k, 13] = ex_[1]
        else:
            par[k, 13] = -1.0
    h, w = ridge.shape
    X, Y, A, bp, usable = _nb_grid(par, n_a, Bo, float(x0), float(y0), float(band), h, w)
    v = cv2.remap(ridge, X, Y, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT,
                  borderValue=float(app.base))
    v = v.reshape(K, n_a, nb)
    v -= np.float32(app.base)
    lo, hi = _row_ranges(tuple(grp), tuple(n_k), n_a)
    hw = _centroid_hw(app)
    cen_k = np.array([bool(sp[6]) if len(sp) > 6 else bool(centred) for sp in specs])
    j0, w0, w1 = _centre_window(float(band), float(hw))
    st = np.zeros(K, np.int64)
    coef = np.zeros((K, NC))
    cov = np.zeros((K, NC, NC))
    geo = np.zeros((K, 6))
    _nb_pieces(v, Bo, lo, hi, cen_k, j0, w0, w1, usable,
               float(app.threshold - app.base), float(hw), A, bp, st, coef, cov, geo)
    packed = None
    for k, sp in enumerate(specs):
        if st[k]:
            g = geo[k]
            a_lo, a_hi, n_bins, width, amp, rms = g.tolist()
            f = out[live[k]] = _new_fit(
                np.array(sp[0], float), np.array(sp[1], float), coef[k], cov[k], a_lo, a_hi,
                int(n_bins), width, amp + app.base, rms)
            if packed is None:
                # BranchFit.packed of every piece at once (the same values: par holds
                # origin and t as given)
                packed = np.concatenate([par[:, :4], coef, cov.reshape(K, NC * NC)], axis=1)
            f.__dict__["packed"] = packed[k]
    return out


@functools.lru_cache(maxsize=64)
def _offsets(band: float) -> np.ndarray:
    """Sample offsets across a film piece, ``arange(-band, band, 0.5)`` (read-only, cached:
    the narrow band is the same every frame)."""
    Bo = np.arange(-band, band + 1e-9, 0.5)
    Bo.setflags(write=False)
    return Bo


@functools.lru_cache(maxsize=64)
def _centre_window(band: float, hw: float) -> tuple[int, int, int]:
    """Centre sample and the samples within ``hw`` of it on the grid ``arange(-band, band,
    0.5)`` (as the numpy reference finds them)."""
    Bo = np.arange(-band, band + 1e-9, 0.5)
    win = np.nonzero(np.abs(Bo) <= hw)[0]
    return int(np.argmin(np.abs(Bo))), int(win[0]), int(win[-1])


@_njit
def _nb_grid(par, n_a, Bo, x0, y0, band, h, w):
    """Sampling grid of :func:`_fit_pieces` (same arithmetic as the numpy reference)."""
    K = par.shape[0]
    nb = Bo.shape[0]
    X = np.empty((K * n_a, nb), np.float32)
    Y = np.empty((K * n_a, nb), np.float32)
    A = np.empty((K, n_a))
    bp = np.empty((K, n_a))
    usable = np.empty((K, n_a), np.bool_)
    for k in range(K):
        ox, oy = par[k, 0] - x0, par[k, 1] - y0
        tx, ty = par[k, 2], par[k, 3]
        nx, ny = -ty, tx
        c0, c1, c2, c3 = par[k, 4], par[k, 5], par[k, 6], par[k, 7]
        rr = par[k, 13]
        for i in range(n_a):
            a = par[k, 8] + i * par[k, 10]
            b = c0 + a * (c1 + a * (c2 + a * c3))
            cx = ox + a * tx + b * nx
            cy = oy + a * ty + b * ny
            A[k, i] = a
            bp[k, i] = b
            u = (a <= par[k, 9] + 1e-9 and cx >= band and cx <= w - 1 - band and cy >= band
                 and cy <= h - 1 - band)
            if u and rr >= 0.0:
                dx = cx + x0 - par[k, 11]
                dy = cy + y0 - par[k, 12]
                u = dx * dx + dy * dy > rr * rr
            usable[k, i] = u
            r = k * n_a + i
            for j in range(nb):
                X[r, j] = cx + Bo[j] * nx
                Y[r, j] = cy + Bo[j] * ny
    return X, Y, A, bp, usable


def _nested_cholesky(G, D):
    """Cholesky factor of the normal matrix ``G[:D, :D]`` and ``z = L^-1 y`` (``y =
    G[:D, D]``), as lists (4x4 at most: plain Python beats LAPACK call overheads).

    The leading ``d x d`` block of ``L`` (and of ``z``) is the factor of the leading block of
    the matrix, so one factorisation serves every polynomial degree: the weighted residual
    sum of squares of degree ``d - 1`` is ``G[D, D] - sum(z[:d] ** 2)``. Returns ``(L, z,
    n_ok)``, ``n_ok`` the number of leading pivots that are positive (numerically: above
    1e-13 of their diagonal entry); degrees with more parameters are singular.
    """
    L = [[0.0] * D for _ in range(D)]
    z = [0.0] * D
    n_ok = D
    for i in range(D):
        Li = L[i]
        Gi = G[i]
        for j in range(i):
            Lj = L[j]
            acc = Gi[j]
            for k in range(j):
                acc -= Li[k] * Lj[k]
            Li[j] = acc / Lj[j]
        acc = Gi[i]
        for k in range(i):
            acc -= Li[k] * Li[k]
        if not acc > 1e-13 * Gi[i]:
            n_ok = i
            break
        Li[i] = math.sqrt(acc)
        acc = Gi[D]
        for k in range(i):
            acc -= Li[k] * z[k]
        z[i] = acc / Li[i]
    return L, z, n_ok


def _back_solve(L, z, d):
    """``c = L_d^-T z_d`` for the leading ``d`` parameters."""
    c = [0.0] * d
    for i in range(d - 1, -1, -1):
        acc = z[i]
        for k in range(i + 1, d):
            acc -= L[k][i] * c[k]
        c[i] = acc / L[i][i]
    return np.array(c)


def _inverse_from_cholesky(L, d):
    """``(L_d L_d^T)^-1`` for the leading ``d x d`` block."""
    Li = np.zeros((d, d))
    for j in range(d):
        Li[j, j] = 1.0 / L[j][j]
        for i in range(j + 1, d):
            acc = 0.0
            for k in range(j, i):
                acc -= L[i][k] * Li[k, j]
            Li[i, j] = acc / L[i][i]
    return Li.T @ Li


def _poly_fit(Ag, Bc, W, amp, var, origin, t, app):
    """Weighted polynomial fit of row centres ``Bc(Ag)``: degree 1..3, the lowest the data do
    not reject (F-test, ~1 %), after dropping rows more than 3 robust sigmas off.

    One Cholesky factorisation of the normal equations serves all degrees (see
    :func:`_nested_cholesky`)."""
    span = float(Ag[-1] - Ag[0])
    max_deg = 3 if (len(Ag) >= 16 and span >= 15.0) else 2 if (len(Ag) >= 8 and span >= 8.0) \
        else 1
    D = max_deg + 1
    sc = max(span, 1.0)  # polynomial in a/sc for conditioning
    u = Ag / sc
    Z = np.empty((len(Ag), D + 1))  # [1, u, u^2, u^3 | Bc]
    Z[:, 0] = 1.0
    for k in range(1, D):
        Z[:, k] = Z[:, k - 1] * u
    Z[:, D] = Bc
    X4 = Z[:, :D]

    def factor(sel):
        Zs = Z if sel is None else Z[sel]
        Ws = W if sel is None else W[sel]
        G = ((Zs.T * Ws) @ Zs).tolist()  # [[M, y], [y^T, bb]]
        return G, _nested_cholesky(G, D)

    G, (L, z, n_ok) = factor(None)
    if n_ok < D:
        return None
    res = Bc - X4 @ _back_solve(L, z, D)
    ares = np.abs(res)
    sig = 1.2533 * float(ares.mean())  # mean absolute deviation -> sigma (Gaussian)
    keep = ares <= max(3.0 * sig, 0.05)
    sel = np.ones(len(Ag), bool)
    if keep.sum() >= max_deg + 3 and not keep.all():
        sel = keep
        G, (L, z, n_ok) = factor(sel)
    bb = G[D][D]
    n = int(sel.sum())
    best = None
    zz = 0.0
    for k in range(2):
        zz += z[k] * z[k] if k < n_ok else 0.0
    for deg in range(1, max_deg + 1):
        dof = n - (deg + 1)
        if deg + 1 > n_ok or dof < 1:
            break
        if deg > 1:
            zz += z[deg] * z[deg]
        rss = max(bb - zz, 0.0)
        if best is not None and (best[1] - rss) / max(rss / dof, 1e-300) < 7.0:
            break
        best = (deg, rss, dof)
    if best is None:
        return None
    deg, _, dof = best
    c = _back_solve(L, z, deg + 1)
    Minv = _inverse_from_cholesky(L, deg + 1)
    res = (Bc - X4[:, :deg + 1] @ c)[sel]
    Wsel = W[sel]
    rss = float(Wsel @ (res * res))
    s0 = rss / dof
    # rows are correlated (image blur, pre-smoothing, bilinear sampling): inflate the variance
    # by 1 + 2 sum_k rho_k over lags 1..4 (positive rho_k only)
    if len(res) > 8:
        r0 = float(res @ res)
        infl = 1.0
        for lag in range(1, 5):
            rho = float(res[lag:] @ res[:-lag]) / r0 if r0 > 0 else 0.0
            infl += 2.0 * max(rho, 0.0)
        s0 *= infl
    D = np.diag(sc ** -np.arange(deg + 1, dtype=float))
    coef = np.zeros(NC)
    coef[:deg + 1] = D @ c
    C3 = np.zeros((NC, NC))
    C3[:deg + 1, :deg + 1] = s0 * (D @ Minv @ D)
    Ag = Ag[sel]
    return BranchFit(origin=np.array(origin, float), t=np.array(t, float), coef=coef,
                     cov=C3, a_lo=float(Ag[0]), a_hi=float(Ag[-1]), n_bins=int(len(Ag)),
                     width_px=float(math.sqrt(12.0 * max(float(var[sel].mean()), 0.0))),
                     amplitude=float(amp[sel].mean()) + app.base,
                     rms_px=float(math.sqrt(rss / Wsel.sum())))


def _solve_vertex(fits, x0, floor_var=1e-4):
    """Point where the curves meet (Gauss-Newton); returns (x, cov) or (None, None)."""
    fits = [f for f in fits if f is not None]
    if len(fits) < 2:
        return None, None
    if USE_COMPILED:
        P = np.empty((len(fits), 4 + NC + NC * NC))
        for q, f in enumerate(fits):
            P[q] = f.packed
        out = np.empty(6)
        if not _nb_solve_vertex(P, float(x0[0]), float(x0[1]), float(floor_var), out):
            return None, None
        return out[:2], out[2:].reshape(2, 2)
    x, y = float(x0[0]), float(x0[1])
    pars = [(float(f.origin[0]), float(f.origin[1]), float(f.t[0]), float(f.t[1]),
             f.coef.tolist(), f.cov.tolist()) for f in fits]
    for _ in range(10):
        s11 = s12 = s22 = g1 = g2 = 0.0
        for ox, oy, tx, ty, c, C in pars:
            dx, dy = x - ox, y - oy
            a = dx * tx + dy * ty
            b = -dx * ty + dy * tx
            r = b - (c[0] + a * (c[1] + a * (c[2] + a * c[3])))
            sl = c[1] + a * (2.0 * c[2] + 3.0 * a * c[3])
            jx, jy = -ty - sl * tx, tx - sl * ty
            a2 = a * a
            a3 = a2 * a
            var = 0.0
            for vi, row in zip((1.0, a, a2, a3), C, strict=True):
                var += vi * (row[0] + a * row[1] + a2 * row[2] + a3 * row[3])
            wgt = 1.0 / (max(var, 0.0) + floor_var)
            s11 += wgt * jx * jx
            s12 += wgt * jx * jy
            s22 += wgt * jy * jy
            g1 += wgt * jx * r
            g2 += wgt * jy * r
        det = s11 * s22 - s12 * s12
        if not det > 1e-12 * (s11 + s22) ** 2:
            return None, None
        ddx = -(s22 * g1 - s12 * g2) / det
        ddy = -(-s12 * g1 + s11 * g2) / det
        x += ddx
        y += ddy
        if ddx * ddx + ddy * ddy < 1e-10:
            break
    if not (math.isfinite(x) and math.isfinite(y)):
        return None, None
    cov = np.array([[s22, -s12], [-s12, s11]]) / det
    return np.array([x, y]), cov


@_njit
def _nb_solve_vertex(P, x, y, floor_var, out):
    """Compiled :func:`_solve_vertex` (same iteration); ``P`` rows are
    :attr:`BranchFit.packed`. Writes ``(x, y, cov.ravel())`` to ``out``; False if singular."""
    s11 = s12 = s22 = 0.0
    det = 0.0
    for _ in range(10):
        s11 = s12 = s22 = g1 = g2 = 0.0
        for q in range(P.shape[0]):
            ox, oy, tx, ty = P[q, 0], P[q, 1], P[q, 2], P[q, 3]
            c0, c1, c2, c3 = P[q, 4], P[q, 5], P[q, 6], P[q, 7]
            dx, dy = x - ox, y - oy
            a = dx * tx + dy * ty
            b = -dx * ty + dy * tx
            r = b - (c0 + a * (c1 + a * (c2 + a * c3)))
            sl = c1 + a * (2.0 * c2 + 3.0 * a * c3)
            jx, jy = -ty - sl * tx, tx - sl * ty
            a2 = a * a
            a3 = a2 * a
            var = 0.0
            for i in range(4):
                vi = 1.0 if i == 0 else a if i == 1 else a2 if i == 2 else a3
                o = 8 + 4 * i
                var += vi * (P[q, o] + a * P[q, o + 1] + a2 * P[q, o + 2] + a3 * P[q, o + 3])
            wgt = 1.0 / (max(var, 0.0) + floor_var)
            s11 += wgt * jx * jx
            s12 += wgt * jx * jy
            s22 += wgt * jy * jy
            g1 += wgt * jx * r
            g2 += wgt * jy * r
        det = s11 * s22 - s12 * s12
        if not det > 1e-12 * (s11 + s22) ** 2:
            return False
        ddx = -(s22 * g1 - s12 * g2) / det
        ddy = -(-s12 * g1 + s11 * g2) / det
        x += ddx
        y += ddy
        if ddx * ddx + ddy * ddy < 1e-10:
            break
    if not (math.isfinite(x) and math.isfinite(y)):
        return False
    out[0], out[1] = x, y
    out[2], out[3], out[4], out[5] = s22 / det, -s12 / det, -s12 / det, s11 / det
    return True


@dataclass(frozen=True)
class _Prior:
    phase: str
    vertices: np.ndarray       # (2, 2)
    tangents: np.ndarray       # (4, 2) lateral film tangents at their vertex (towards pins)
    curv: np.ndarray           # (4,) c2 of the lateral fits
    tol: float                 # search band half-width (px)
    stable: bool = False       # tracking good enough for a single narrow pass


def _prior_from_detection(prior: Detection, before: Detection | None, app: Appearance):
    if prior is None or not prior.found:
        return None
    V = prior.vertices.copy()
    if (before is not None and before.found and before.phase == prior.phase):
        V = V + (prior.vertices - before.vertices)  # constant-velocity prediction
    if prior.phase == "pre":
        d = prior.vertices[1] - prior.vertices[0]
        nd = math.hypot(float(d[0]), float(d[1]))
        if nd == 0 or float((V[1] - V[0]) @ d) / nd < app.a_min:
            # the old film is predicted to vanish (T1 now): the new film appears with a
            # finite length, a jump no band around the old vertices follows; trace again
            return None
    tang, curv = [], []
    Vp = prior.vertices.tolist()
    for k, j in enumerate(_POST_V if prior.phase == "post" else _PRE_V):
        f = prior.branches[k]
        if f is None:
            return None
        a, _ = f.local(Vp[j])
        tang.append(f._tangent_xy(a))
        curv.append(f._floats[6])  # coef[2]
    tang, curv = np.array(tang), np.array(curv)
    if before is None or not before.found or before.phase != prior.phase:
        # (across the T1 the two frames' vertices are different points: no motion to add)
        move = 0.0
    else:
        d = (prior.vertices - before.vertices).tolist()
        move = max(math.hypot(*d[0]), math.hypot(*d[1]))
    tol = _base_tol(app) + 0.5 * move
    stable = bool(math.isfinite(prior.pred_err_px)
                  and prior.pred_err_px < 0.15 * _narrow_band(app))
    return _Prior(prior.phase, V, tang, curv, tol, stable)


def _first_meeting(p, q, d):
    """Indices ``(i, j)`` of the first points of traces ``p`` and ``q`` closer than ``d``:
    the pair minimising ``max(i, j)`` (then the first such in row-major order); ``(-1, -1)``
    if none."""
    if USE_COMPILED:
        i, j = _nb_first_meeting(np.ascontiguousarray(p, float), np.ascontiguousarray(q, float),
                                 float(d))
        return int(i), int(j)
    D = np.linalg.norm(p[:, None, :] - q[None, :, :], axis=2)
    ii, jj = np.nonzero(D < d)
    if not ii.size:
        return -1, -1
    k = int(np.argmin(np.maximum(ii, jj)))
    return int(ii[k]), int(jj[k])


@_njit
def _nb_first_meeting(p, q, d):
    bi, bj, best = -1, -1, p.shape[0] + q.shape[0] + 1
    for i in range(p.shape[0]):
        if i >= best:
            break
        for j in range(q.shape[0]):
            if max(i, j) >= best:
                if j >= i:
                    break
                continue
            dx = p[i, 0] - q[j, 0]
            dy = p[i, 1] - q[j, 1]
            # hypot >= max(|dx|, |dy|): pairs that far apart are skipped (same answer, ~3x
            # fewer hypot calls on traces that do not meet)
            if dx >= d or -dx >= d or dy >= d or -dy >= d:
                continue
            if math.hypot(dx, dy) < d:
                bi, bj, best = i, j, max(i, j)
    return bi, bj


def _init_prior(frame, cal, app, ex):
    """Trace the four lateral films from their pins (or the image border) to the junction."""
    r = _hat(frame, app.dark_films, app.kernel, app.pre_sigma)
    wg = app.width_px
    traces = []
    if cal is not None and cal.has_pins and math.isfinite(cal.pin_radius_px):
        span = float(np.linalg.norm(cal.pins_px[3] - cal.pins_px[0]))
        for k in range(4):
            tr = _trace_from_pin(r, cal, k, app.threshold, width_guess=wg, max_len=0.9 * span)
            traces.append(tr)
    else:
        anchors = _border_anchors(r, app.threshold, ex, margin=app.kernel)
        if anchors is None:
            return None
        span = float(np.hypot(*frame.shape[:2]))
        for p, inward in anchors:
            traces.append(_trace(r, p, inward, app.threshold, step=max(1.5, 0.8 * wg),
                                 half=max(2.0 * wg + 2.0, 4.0), max_len=span))
    if any(t is None or len(t) < 3 for t in traces):
        return None
    merge_d = 1.5 * wg + 2.0
    # where two traces first meet: the pair of points (one on each, closer than merge_d)
    # minimising the longer of the two arc lengths from the pins (a trace that runs on past the
    # junction and reaches the other pin meets the other trace again, but later).
    first = np.full((4, 4), np.inf)
    at = np.zeros((4, 4), dtype=int)
    for i in range(4):
        for j in range(i + 1, 4):
            ii, jj = _first_meeting(traces[i], traces[j], merge_d)
            if ii >= 0:
                first[i, j] = first[j, i] = max(ii, jj)
                at[i, j], at[j, i] = ii, jj
    partner = np.argmin(first, axis=1)
    if not np.all(np.isfinite(first[np.arange(4), partner])):
        return None
    M = np.array([traces[i][at[i, partner[i]]] for i in range(4)])
    post_pairs = partner[0] == 1 and partner[1] == 0 and partner[2] == 3 and partner[3] == 2
    pre_pairs = partner[0] == 2 and partner[2] == 0 and partner[1] == 3 and partner[3] == 1
    if post_pairs:
        phase, V = "post", np.array([0.5 * (M[0] + M[1]), 0.5 * (M[2] + M[3])])
    elif pre_pairs:
        phase, V = "pre", np.array([0.5 * (M[0] + M[2]), 0.5 * (M[1] + M[3])])
    else:
        c = M.mean(axis=0)
        phase, V = "post", np.array([c, c])
    vidx = _POST_V if phase == "post" else _PRE_V
    tang = np.zeros((4, 2))
    for k in range(4):
        tr = traces[k]
        v = V[vidx[k]]
        dist = np.linalg.norm(tr - v, axis=1)
        sel = (dist > app.a_min) & (dist < app.a_min + 25.0)
        # the trace runs pin -> vertex; keep the part before the merge
        sel[at[k, partner[k]]:] = False
        if sel.sum() >= 2:
            q = tr[sel].mean(axis=0)
        else:
            q = tr[max(at[k, partner[k]] - 5, 0)]
        d = q - v
        nd = np.linalg.norm(d)
        if nd == 0:
            return None
        tang[k] = d / nd
    return _Prior(phase, V, tang, np.zeros(4), max(4.0 * wg + 4.0, 8.0))


def _reach(app) -> float:
    """Outer end of a lateral piece's fit window before the pin cut (px from the vertex)."""
    # longer pieces on noisy footage (more rows to average; the F-test adds the cubic term)
    return app.a_min + (max(60.0, 22.0 * app.width_px) if app.pre_sigma > 0
                        else max(40.0, 15.0 * app.width_px))


def _centroid_hw(app) -> float:
    """Half-width (px) of the window in which a row's film centre is found."""
    return 0.5 * app.width_px + 1.5


def _narrow_band(app) -> float:
    """Half-width (px) of the search band of a tracked (narrow) pass."""
    return 0.5 * app.width_px + 5.0


def _base_tol(app) -> float:
    """Search band half-width (px) of a tracked frame before the vertices' motion is added."""
    return max(2.0 * app.width_px + 2.0, 4.0)


def _windows(app, cal, has_pins):
    """Fit windows of one frame's pieces: ``win(k, v) -> (a_lo, a_hi)`` along lateral film
    ``k`` from its vertex ``v`` (px): from the junction core out to ~15 film widths, cut
    before the pin."""
    a_lo = app.a_min
    a_hi0 = _reach(app)
    if not has_pins:
        return lambda k, v: (a_lo, a_hi0)
    pins = cal.pins_px.tolist()
    rp = cal.pin_radius_px if math.isfinite(cal.pin_radius_px) else 0.0
    w3 = 3.0 * app.width_px

    def win(k, v):
        pk = pins[k]
        L = math.hypot(pk[0] - float(v[0]), pk[1] - float(v[1]))
        return a_lo, min(a_hi0, 0.6 * L, L - rp - w3 - 2.0)

    return win


def detect_frame(frame: np.ndarray, calibration, appearance: Appearance,
                 prior: Detection | None = None, before: Detection | None = None, *,
                 pins_px=None) -> Detection:
    """Detect the films, both three-fold vertices and l1 in one frame.

    Parameters
    ----------
    frame : 2-D array
        Grey frame (uint8/uint16/float).
    calibration : Calibration or None
        Gives the pins (anchors for the search, limits of the fit windows) and the device
        axis. Without pins the films are picked up where they enter the image.
    appearance : Appearance
        From :func:`estimate_appearance` (same video).
    prior, before : Detection, optional
        The previous two frames' detections; with them the search is a narrow band around the
        predicted film pieces (constant-velocity prediction of the vertices).
    pins_px : (4, 2) array, optional
        This frame's pins if they differ from the calibration's (sliding pins moving).

    Returns
    -------
    Detection
        Lengths in image px; map to metres with the calibration.
    """
    frame = np.asarray(frame)
    if frame.ndim != 2:
        raise ValueError(f"frame must be 2-D grey, got shape {frame.shape}")
    app = _core_for(appearance, prior)
    det = _detect(frame, calibration, app, prior, before, pins_px)
    if app is not appearance and det.phase == "post":
        # (measured with the default core: the look's bias is in these vertices)
        det = _with_flags(det, ["unresolved"])
    return det


def _detect(frame, calibration, app, prior, before, pins_px) -> Detection:
    ex = _device_ex(calibration)  # the image->device map does not depend on pins_px
    if pins_px is not None and calibration is not None:
        from dataclasses import replace

        calibration = replace(calibration, pins_px=np.asarray(pins_px, float))
    det = None
    if USE_COMPILED:
        # a stable prediction: the same single narrow pass, compiled (pipeline.tracked)
        from .tracked import tracked_pass

        hit = tracked_pass(frame, calibration, app, prior, before, ex)
        if hit is not None:
            det, tol = hit
    if det is None:
        pr = _prior_from_detection(prior, before, app)
        if pr is None:
            pr = _init_prior(frame, calibration, app, ex)
            if pr is None:
                return Detection(phase="none", flags=("no_films",))
            return _with_flags(_refine(frame, calibration, app, pr, ex), ["traced"])
        det = _refine(frame, calibration, app, pr, ex)
        tol = pr.tol
    if det.phase != "none" and not det.pred_err_px > tol:
        return det
    # tracking failed, or the films were found farther from the prediction than the search
    # band reaches (what was found may be a wrong piece): start again from the pins
    pr = _init_prior(frame, calibration, app, ex)
    if pr is None:
        if det.phase != "none":
            return det
        return Detection(phase="none", flags=("no_films", "lost"))
    det2 = _refine(frame, calibration, app, pr, ex)
    if det2.phase == "none" and det.phase != "none":
        return det
    return _with_flags(det2, ["traced"])


def _core_for(app: Appearance, prior: Detection | None) -> Appearance:
    """``app`` with its own junction core (:attr:`Appearance.core_px`) only where the films
    are long enough for it: while the previous frame's film between the vertices (new film
    after the T1, old film before) is shorter than the core, the default core.

    A core wider than the film leaves the vertices to extrapolation alone, and near the T1
    that misread the topology: an independent renderer's double-edged films read three pre-T1
    frames as post-T1 and put the T1 2.5 frames early. Such short new films are flagged
    ``unresolved`` in the table (their vertices carry the look's bias).
    """
    if not app.core_px:
        return app
    length = math.nan
    if prior is not None and prior.found:
        length = prior.l1_px if prior.phase == "post" else prior.l_old_px
    if length >= app.core_px:
        return app
    return _without_core(app)


@functools.lru_cache(maxsize=8)
def _without_core(app: Appearance) -> Appearance:
    from dataclasses import replace

    return replace(app, core_px=0.0)


def _with_flags(det: Detection, extra) -> Detection:
    if not extra:
        return det
    from dataclasses import replace

    return replace(det, flags=tuple(dict.fromkeys(list(det.flags) + list(extra))))


#: device x axis per calibration object (id -> (calibration, ex)); the calibration is kept
#: referenced so that its id cannot be reused while cached
_EX_CACHE: dict[int, tuple[object, np.ndarray]] = {}


def _device_ex(cal) -> np.ndarray:
    if cal is None:
        return np.array([1.0, 0.0])
    hit = _EX_CACHE.get(id(cal))
    if hit is not None and hit[0] is cal:
        return hit[1].copy()
    p = cal.to_image(np.array([[0.0, 0.0], [cal.d1_m, 0.0]]))
    d = p[1] - p[0]
    ex = d / np.linalg.norm(d)
    if len(_EX_CACHE) >= 16:
        _EX_CACHE.clear()
    _EX_CACHE[id(cal)] = (cal, ex)
    return ex.copy()


@_njit
def _nb_centreline(p, step, v0x, v0y, v1x, v1y, cl, seg):
    """:meth:`BranchFit.points` of the fit packed in ``p`` at ``a = i * step``, ends replaced
    by the vertices, into ``cl``; segment lengths into ``seg`` (the numpy expressions'
    arithmetic, term by term: same values)."""
    ox, oy, tx, ty = p[0], p[1], p[2], p[3]
    c0, c1, c2, c3 = p[4], p[5], p[6], p[7]
    nx, ny = -ty, tx
    n = cl.shape[0]
    for i in range(n):
        a = i * step
        b = c0 + a * (c1 + a * (c2 + a * c3))
        cl[i, 0] = ox + a * tx + b * nx
        cl[i, 1] = oy + a * ty + b * ny
    cl[0, 0], cl[0, 1] = v0x, v0y
    cl[n - 1, 0], cl[n - 1, 1] = v1x, v1y
    for i in range(n - 1):
        seg[i] = math.hypot(cl[i + 1, 0] - cl[i, 0], cl[i + 1, 1] - cl[i, 1])


def _norm2(d: np.ndarray) -> float:
    """``float(np.linalg.norm(d))`` of a 1-D float64 array, bit for bit (numpy's own fast
    path: the square root of ``d.dot(d)``), without its Python-level dispatch."""
    return math.sqrt(float(d.dot(d)))


def _median(x: list) -> float:
    """``statistics.median`` of a non-empty list of floats (same value: the middle one, or the
    mean of the middle two as ``(a + b) / 2``)."""
    s = sorted(x)
    n = len(s)
    i = n // 2
    return s[i] if n % 2 else (s[i - 1] + s[i]) / 2


@functools.lru_cache(maxsize=4)
def _unit_steps(n: int) -> np.ndarray:
    """``arange(n)``, read-only: ``_unit_steps(n) * (L / (n - 1))`` is ``np.linspace(0, L,
    n)`` bit for bit except its last value (the caller overwrites it), at a tenth of the cost."""
    a = np.arange(n, dtype=float)
    a.setflags(write=False)
    return a


def _refine(frame, cal, app, pr: _Prior, ex) -> Detection:
    h, w = frame.shape[:2]
    hp = cal is not None and all(map(math.isfinite, cal.pins_px.ravel().tolist()))
    V = pr.vertices.copy()
    tang = pr.tangents.copy()
    curv = pr.curv.copy()
    phase = pr.phase
    tol = pr.tol
    win = _windows(app, cal, hp)
    # ROI: all windows and the central film
    # (on Python floats: the same float64 arithmetic as on the arrays, without their
    # per-call overhead)
    Vl, Tl = V.tolist(), tang.tolist()
    xs, ys = [Vl[0][0], Vl[1][0]], [Vl[0][1], Vl[1][1]]
    for k, j in enumerate(_POST_V if phase == "post" else _PRE_V):
        _, a_hi = win(k, Vl[j])
        s = a_hi + tol
        xs.append(Vl[j][0] + Tl[k][0] * s)
        ys.append(Vl[j][1] + Tl[k][1] * s)
    # generous margin: the films may have turned since the prediction
    m = tol + 2.0 + 0.35 * max(25.0, 15.0 * app.width_px)
    x0 = int(max(math.floor(min(xs) - m), 0))
    y0 = int(max(math.floor(min(ys) - m), 0))
    x1 = int(min(math.ceil(max(xs) + m) + 1, w))
    y1 = int(min(math.ceil(max(ys) + m) + 1, h))
    if x1 - x0 < 4 or y1 - y0 < 4:
        return Detection(phase="none", flags=("out_of_frame",))
    r, _, _ = ridge_image(frame, app, (x0, y0, x1, y1))

    fits = [None] * 4
    central = None
    cov = np.empty((2, 2, 2))
    cov.fill(np.nan)
    schedule = ["narrow"] if pr.stable else ["wide", "narrow"]
    V_pred = V.copy()
    it = -1
    while it + 1 < len(schedule) and it < 8:
        it += 1
        wide = schedule[it] == "wide"
        vidx = _POST_V if phase == "post" else _PRE_V
        band = tol if wide else _narrow_band(app)
        specs = []
        for k in range(4):
            # (views: V is not written while the pieces are fitted; a fit copies its origin)
            v = V[vidx[k]]
            other = V[1 - vidx[k]]
            a_lo, a_hi = win(k, v)
            f = fits[k]
            a_v = f.local(v)[0] if f is not None and not wide else 0.0
            if f is None or wide or abs(f.slope_at(a_v)) > 0.3:
                # (a previous fit in a frame turned > 17 degrees from the film is not
                # followed: its window would cut the film obliquely; start from the tangent)
                pred = (0.0, 0.0, curv[k])
                o, t = v, tang[k]
            else:
                o, t = f.origin, f.t
                pred = tuple(f.coef)
                a_lo, a_hi = a_lo + a_v, a_hi + a_v
            specs.append((o, t, pred, a_lo, a_hi, (other, app.a_min), not wide))
        central_pred = None
        dV = V[1] - V[0]
        Lp = _norm2(dV)
        if not wide and Lp > 2 * app.a_min + 4.0:
            # central film from the predicted vertices, fitted in the same pass
            specs.append((V[0], dV / Lp, (0.0, 0.0, 0.0), app.a_min,
                          Lp - app.a_min, None, False, max(1.0, (Lp - 2 * app.a_min) / 60.0)))
            fits = _fit_pieces(r, x0, y0, specs, band, app, groups=(0, 0, 0, 0, 1))
            fits, central_pred = fits[:4], fits[4]
        else:
            fits = _fit_pieces(r, x0, y0, specs, band, app)
        if sum(f is not None for f in fits) < 3:
            return Detection(phase="none", flags=("no_films",), branches=tuple(fits) + (None,))
        # topology from the lateral films
        XL, _ = _solve_vertex([fits[0], fits[1]], V[0] if phase == "post" else 0.5 * V.sum(0))
        XR, _ = _solve_vertex([fits[2], fits[3]], V[1] if phase == "post" else 0.5 * V.sum(0))
        signed = float((XR - XL) @ ex) if XL is not None and XR is not None else math.nan
        if math.isfinite(signed):
            new_phase = "post" if signed > 0 else "pre"
        else:
            new_phase = phase
        if new_phase == "post":
            Vn = np.array([XL, XR]) if XL is not None and XR is not None else None
        else:
            XB, _ = _solve_vertex([fits[0], fits[2]], 0.5 * V.sum(0))
            XT, _ = _solve_vertex([fits[1], fits[3]], 0.5 * V.sum(0))
            Vn = np.array([XB, XT]) if XB is not None and XT is not None else None
        if Vn is None:
            return Detection(phase="none", flags=("no_vertex",), branches=tuple(fits) + (None,))
        if new_phase != phase and len(schedule) < 8:
            schedule = schedule[:it + 1] + ["wide", "narrow", "narrow"]
        elif (wide and len(schedule) < 8
              and np.max(np.linalg.norm(Vn - V, axis=1)) > 0.5 * band):
            # the vertices moved far from the prediction: search again around the new place
            schedule = schedule[:it + 1] + ["wide"] + schedule[it + 1:]
        phase_before = phase
        phase, V = new_phase, Vn
        vidx = _POST_V if phase == "post" else _PRE_V
        # central film between the vertices (new film after the T1, old film before)
        dV = V[1] - V[0]
        Lc = _norm2(dV)
        central = central_pred if phase == phase_before else None
        if central is None and Lc > 2 * app.a_min + 4.0:
            tc = dV / Lc
            central = _fit_pieces(
                r, x0, y0, [(V[0].copy(), tc, (0.0, 0.0, 0.0), app.a_min, Lc - app.a_min,
                             None, False)],
                max(band, 2.5 * app.width_px) if wide else band, app,
                da=max(1.0, (Lc - 2 * app.a_min) / 60.0))[0]
        for j in range(2):
            group = [fits[k] for k in range(4) if vidx[k] == j]
            if central is not None:
                group.append(central)
            x, c = _solve_vertex(group, V[j])
            if x is None:
                return Detection(phase="none", flags=("no_vertex",),
                                 branches=tuple(fits) + (central,))
            V[j], cov[j] = x, c
        if it + 1 >= len(schedule):
            break  # last pass: the tangents below only seed a next pass
        for k in range(4):
            f = fits[k]
            if f is not None:
                a, _ = f.local(V[vidx[k]])
                tang[k] = f.tangent_at(a)
                curv[k] = f.coef[2]
    # outputs
    return _finish(V, V_pred, cov, fits, central, phase, app, ex, h, w)


def _finish(V, V_pred, cov, fits, central, phase, app, ex, h, w) -> Detection:
    """The :class:`Detection` of a refinement: vertices ``V`` (px) with covariances ``cov``,
    the four lateral fits and the central one, flags, centreline, l1, its error and the
    prediction error against ``V_pred``; ``h``, ``w``: frame size (px)."""
    dv = (V - V_pred).tolist()
    perr = max(math.hypot(*dv[0]), math.hypot(*dv[1]))
    flags = []
    if phase == "pre":
        flags.append("pre_t1")
    (vx0, vy0), (vx1, vy1) = V.tolist()
    if not (0 <= vx0 <= w - 1 and 0 <= vx1 <= w - 1 and 0 <= vy0 <= h - 1
            and 0 <= vy1 <= h - 1):
        flags.append("out_of_frame")
    if any(f is None for f in fits):
        flags.append("no_films")
    widths = [f.width_px for f in fits if f is not None and math.isfinite(f.width_px)]
    amps = [f.amplitude for f in fits if f is not None]
    if widths and _median(widths) > 1.8 * app.width_px + 1.0:
        flags.append("blur")
    if amps and _median(amps) < 0.35 * app.amplitude:
        flags.append("low_contrast")
    d = (V[1] - V[0]).tolist()
    Lc = math.hypot(d[0], d[1])
    if central is not None and USE_COMPILED:
        cl = np.empty((33, 2))
        seg = np.empty(32)
        _nb_centreline(central.packed, Lc / 32.0, vx0, vy0, vx1, vy1, cl, seg)
        arc = float(seg.sum())
    elif central is not None:
        cl = central.points(_unit_steps(33) * (Lc / 32.0))
        cl[0], cl[-1] = V[0], V[1]
        dc = np.diff(cl, axis=0)
        arc = float(np.hypot(dc[:, 0], dc[:, 1]).sum())
    else:
        cl = V.copy()
        arc = Lc
    ux, uy = (d[0] / Lc, d[1] / Lc) if Lc > 0 else (float(ex[0]), float(ex[1]))
    var = 0.0
    for C in cov.tolist():
        var += ux * (C[0][0] * ux + C[0][1] * uy) + uy * (C[1][0] * ux + C[1][1] * uy)
    err = math.sqrt(max(var, 0.0))
    if phase == "post":
        if central is None:
            flags.append("short_l1")
        if err > UNCERTAIN_PX:
            flags.append("uncertain")
        # (every field given: the frozen dataclass's __init__ costs ~5 us a frame)
        det = object.__new__(Detection)
        det.__dict__.update(phase="post", vertices=V, vertex_cov=cov, l1_px=Lc, l1_arc_px=arc,
                            l1_err_px=err, l_old_px=math.nan,
                            signed_l1_px=float((V[1] - V[0]) @ ex), centreline=cl,
                            branches=tuple(fits) + (central,), flags=tuple(flags),
                            pred_err_px=perr)
        return det
    XL, _ = _solve_vertex([fits[0], fits[1]], V.mean(0))
    XR, _ = _solve_vertex([fits[2], fits[3]], V.mean(0))
    signed = float((XR - XL) @ ex) if XL is not None and XR is not None else math.nan
    return Detection(phase="pre", vertices=V, vertex_cov=cov, l_old_px=Lc, signed_l1_px=signed,
                     pred_err_px=perr,
                     centreline=cl, branches=tuple(fits) + (central,), flags=tuple(flags))
