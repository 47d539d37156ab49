"""Compiled fast path of :func:`pipeline.detect.detect_frame` for a well-tracked frame.

When the previous two detections predict the films well enough for a single narrow pass
(``_Prior.stable``), detecting a frame is: the prediction from the previous detections, the
fit windows and the region of interest, the hat transform of that region, the sampling grid,
one ``cv2.remap``, the row analysis and fits of the five pieces, the topology and vertex
solves, and the outputs. In :func:`pipeline.detect._refine` the steps between the compiled
kernels are Python (about half of the ~0.4 ms a frame costs). Here everything but the hat
transform and the remap runs in two compiled calls that do the same arithmetic in the same
order as ``_refine``'s first narrow pass (the same kernels: ``_nb_grid``, ``_nb_pieces``,
``_nb_solve_vertex``), and the outputs are built by the same function
(:func:`pipeline.detect._finish`). A frame this pass would not finish in one go — a piece
too short or not found, a vertex not found, the phase changing, the central film needing a
fit of its own, an unstable prediction — returns None and the general code runs.
"""

from __future__ import annotations

import functools
import math

import numpy as np

from .compiled import njit as _njit
from .detect import (
    NC,
    Detection,
    _base_tol,
    _centre_window,
    _centroid_hw,
    _finish,
    _narrow_band,
    _nb_grid,
    _nb_pieces,
    _nb_solve_vertex,
    _new_fit,
    _offsets,
    _reach,
    _row_ranges,
    ridge_image,
)

#: centred row windows of the pieces: the four laterals yes, the central film no
_CEN_K = {4: np.ones(4, np.bool_), 5: np.array([True, True, True, True, False])}
for _cen in _CEN_K.values():
    _cen.setflags(write=False)
del _cen
#: the pieces' groups (the central film alone)
_GRP = {4: (0, 0, 0, 0), 5: (0, 0, 0, 0, 1)}
_NO_PINS = np.zeros((4, 2))  # (writable: numba compiles read-only arrays separately)


@_njit
def _py_hypot(a, b):
    """Python's ``math.hypot(a, b)`` bit for bit (CPython >= 3.10 ``vector_norm``: exact
    squares and sums in double-double, one correction step). The C library's ``hypot``, which
    compiled code would call, differs in the last bit for ~0.2 % of arguments, and the
    general code computes these lengths with Python's."""
    a = abs(a)
    b = abs(b)
    mx = max(a, b)
    if math.isinf(mx):
        return mx
    if math.isnan(a) or math.isnan(b):
        return math.nan
    if mx == 0.0:
        return mx
    _, e = math.frexp(mx)
    tiny = 1.0
    if e < -1023:  # subnormal: ldexp(1, -e) would overflow; CPython rescales by DBL_MIN
        tiny = 2.2250738585072014e-308
        a, b, mx = a / tiny, b / tiny, mx / tiny
        _, e = math.frexp(mx)
    scale = math.ldexp(1.0, -e)
    csum = 1.0
    frac1 = 0.0
    frac2 = 0.0
    for x in (a * scale, b * scale):
        hi = x * x  # x*x = hi + lo exactly (Dekker's product)
        c = 134217729.0 * x
        xh = c - (c - x)
        xl = x - xh
        lo = ((xh * xh - hi) + 2.0 * xh * xl) + xl * xl
        s = csum + hi  # csum + hi = s + slo exactly (fast two-sum, |csum| >= |hi|)
        slo = (csum - s) + hi
        csum = s
        frac1 += lo
        frac2 += slo
    h = math.sqrt(csum - 1.0 + (frac1 + frac2))
    y = -h
    hi = y * h
    c = 134217729.0 * y
    yh = c - (c - y)
    yl = y - yh
    c = 134217729.0 * h
    hh = c - (c - h)
    hl = h - hh
    lo = ((yh * hh - hi) + yh * hl + yl * hh) + yl * hl
    s = csum + hi
    slo = (csum - s) + hi
    csum = s
    frac1 += lo
    frac2 += slo
    x = csum - 1.0 + (frac1 + frac2)
    h += x / (2.0 * h)
    return tiny * (h / scale)


@_njit
def _dot2(ax, ay, bx, by):
    """``numpy.dot`` of two 2-vectors (it rounds once per term differently from
    ``ax * bx + ay * by``: a fused multiply-add)."""
    return np.dot(np.array([ax, ay]), np.array([bx, by]))


@_njit
def _no_pass(status, V):
    """:func:`_nb_front`'s result when the general code must run (placeholders of the same
    types, allocated only then)."""
    empty = np.zeros((1, 1), np.float32)
    return (status, V, 0.0, np.zeros(4, np.int64), np.zeros((5, 14)), np.zeros(5, np.int64), 0,
            empty, empty, np.zeros((1, 1)), np.zeros((1, 1)), np.zeros((1, 1), np.bool_))


@_njit
def _nb_front(PV, BV, have_before, post, Ppk, pred_err, width, a_min, a_hi0, tol0,
              stable_lim, pins, rp, hp, H, W, Bo, band):
    """Prediction (``_prior_from_detection``), windows (``_windows``), region of interest,
    piece specs and sampling grid (``_refine``'s first narrow pass, ``_fit_pieces``).

    Returns ``(status, V, tol, roi, par, n_k, K, X, Y, A, bp, usable)``; status 0 = go on,
    otherwise the general code must run (1: the old film is predicted to vanish, 2: the
    prediction is not stable, 3: the region is empty, 4: a piece window is too short).
    """
    V = PV.copy()
    if have_before:
        for i in range(2):
            for j in range(2):
                V[i, j] = PV[i, j] + (PV[i, j] - BV[i, j])
    if not post:
        d0 = PV[1, 0] - PV[0, 0]
        d1 = PV[1, 1] - PV[0, 1]
        nd = _py_hypot(d0, d1)
        if nd == 0 or _dot2(V[1, 0] - V[0, 0], V[1, 1] - V[0, 1], d0, d1) / nd < a_min:
            return _no_pass(1, V)
    vidx = (0, 0, 1, 1) if post else (0, 1, 0, 1)
    T = np.empty((4, 2))
    C = np.empty(4)
    for k in range(4):
        j = vidx[k]
        ox, oy, tx, ty = Ppk[k, 0], Ppk[k, 1], Ppk[k, 2], Ppk[k, 3]
        c1, c2, c3 = Ppk[k, 5], Ppk[k, 6], Ppk[k, 7]
        dx = PV[j, 0] - ox
        dy = PV[j, 1] - oy
        a = dx * tx + dy * ty
        s = c1 + a * (2.0 * c2 + 3.0 * a * c3)
        ex_, ey_ = tx - s * ty, ty + s * tx
        nn = _py_hypot(ex_, ey_)
        T[k, 0] = ex_ / nn
        T[k, 1] = ey_ / nn
        C[k] = c2
    move = 0.0
    if have_before:
        move = max(_py_hypot(PV[0, 0] - BV[0, 0], PV[0, 1] - BV[0, 1]),
                   _py_hypot(PV[1, 0] - BV[1, 0], PV[1, 1] - BV[1, 1]))
    tol = tol0 + 0.5 * move
    if not (math.isfinite(pred_err) and pred_err < stable_lim):
        return _no_pass(2, V)
    w3 = 3.0 * width
    a_hi = np.empty(4)
    for k in range(4):
        j = vidx[k]
        if hp:
            L = _py_hypot(pins[k, 0] - V[j, 0], pins[k, 1] - V[j, 1])
            a_hi[k] = min(a_hi0, 0.6 * L, L - rp - w3 - 2.0)
        else:
            a_hi[k] = a_hi0
    xmin = min(V[0, 0], V[1, 0])
    xmax = max(V[0, 0], V[1, 0])
    ymin = min(V[0, 1], V[1, 1])
    ymax = max(V[0, 1], V[1, 1])
    for k in range(4):
        j = vidx[k]
        sk = a_hi[k] + tol
        xk = V[j, 0] + T[k, 0] * sk
        yk = V[j, 1] + T[k, 1] * sk
        xmin, xmax = min(xmin, xk), max(xmax, xk)
        ymin, ymax = min(ymin, yk), max(ymax, yk)
    m = tol + 2.0 + 0.35 * max(25.0, 15.0 * width)
    x0 = max(math.floor(xmin - m), 0)
    y0 = max(math.floor(ymin - m), 0)
    x1 = min(math.ceil(xmax + m) + 1, W)
    y1 = min(math.ceil(ymax + m) + 1, H)
    roi = np.array([x0, y0, x1, y1], np.int64)
    if x1 - x0 < 4 or y1 - y0 < 4:
        return _no_pass(3, V)
    par = np.zeros((5, 14))
    n_k = np.zeros(5, np.int64)
    for k in range(4):
        j = vidx[k]
        par[k, 0], par[k, 1] = V[j, 0], V[j, 1]
        par[k, 2], par[k, 3] = T[k, 0], T[k, 1]
        par[k, 6] = C[k]
        par[k, 8], par[k, 9], par[k, 10] = a_min, a_hi[k], 1.0
        par[k, 11], par[k, 12], par[k, 13] = V[1 - j, 0], V[1 - j, 1], a_min
    dVx, dVy = V[1, 0] - V[0, 0], V[1, 1] - V[0, 1]
    Lp = math.sqrt(_dot2(dVx, dVy, dVx, dVy))
    K = 4
    if Lp > 2 * a_min + 4.0:
        K = 5
        par[4, 0], par[4, 1] = V[0, 0], V[0, 1]
        par[4, 2], par[4, 3] = dVx / Lp, dVy / Lp
        par[4, 8], par[4, 9] = a_min, Lp - a_min
        par[4, 10] = max(1.0, (Lp - 2 * a_min) / 60.0)
        par[4, 13] = -1.0
    n_a = 0
    for k in range(K):
        if not par[k, 9] - par[k, 8] >= 3.0:
            return _no_pass(4, V)
        n_k[k] = int(math.floor((par[k, 9] - par[k, 8]) / par[k, 10]) + 1)
        n_a = max(n_a, n_k[k])
    X, Y, A, bp, usable = _nb_grid(par[:K], n_a, Bo, float(x0), float(y0), band,
                                   y1 - y0, x1 - x0)
    return 0, V, tol, roi, par, n_k, K, X, Y, A, bp, usable


@_njit
def _solve_rows(packed, rows, x, y, out):
    P = np.empty((len(rows), packed.shape[1]))
    for q in range(len(rows)):
        P[q] = packed[rows[q]]
    return _nb_solve_vertex(P, x, y, 1e-4, out)


@_njit
def _nb_back(v, base, Bo, lo, hi, cen_k, j0, w0, w1, usable, thr, hw, A, bp, par, post, V,
             exx, exy, a_min):
    """Row analysis and fits (``_nb_pieces``), topology and vertex solves of ``_refine``'s
    first narrow pass. Returns ``(status, st, coef, cov, geo, packed, Vn, vcov)``; status 0
    = done, otherwise the general code must run."""
    K = v.shape[0]
    if base != 0.0:
        b4 = np.float32(base)
        for k in range(K):
            for i in range(v.shape[1]):
                for j in range(v.shape[2]):
                    v[k, i, j] = v[k, i, j] - b4
    st = np.zeros(K, np.int64)
    coef = np.zeros((K, NC))
    cov = np.zeros((K, NC, NC))
    geo = np.zeros((K, 6))
    _nb_pieces(v, Bo, lo, hi, cen_k, j0, w0, w1, usable, thr, hw, A, bp, st, coef, cov, geo)
    packed = np.empty((K, 4 + NC + NC * NC))
    for k in range(K):
        packed[k, 0:4] = par[k, 0:4]
        packed[k, 4:4 + NC] = coef[k]
        packed[k, 4 + NC:] = cov[k].ravel()
    Vn = V.copy()
    vcov = np.full((2, 2, 2), np.nan)
    for k in range(4):
        if not st[k]:
            return 1, st, coef, cov, geo, packed, Vn, vcov
    out1 = np.empty(6)
    out2 = np.empty(6)
    if post:
        ok1 = _solve_rows(packed, np.array([0, 1]), V[0, 0], V[0, 1], out1)
        ok2 = _solve_rows(packed, np.array([2, 3]), V[1, 0], V[1, 1], out2)
    else:
        mx, my = 0.5 * (V[0, 0] + V[1, 0]), 0.5 * (V[0, 1] + V[1, 1])
        ok1 = _solve_rows(packed, np.array([0, 1]), mx, my, out1)
        ok2 = _solve_rows(packed, np.array([2, 3]), mx, my, out2)
    signed = math.nan
    if ok1 and ok2:
        signed = _dot2(out2[0] - out1[0], out2[1] - out1[1], exx, exy)
    new_post = (signed > 0) if math.isfinite(signed) else post
    if new_post != post:
        return 2, st, coef, cov, geo, packed, Vn, vcov
    if post:
        if not (ok1 and ok2):
            return 3, st, coef, cov, geo, packed, Vn, vcov
        Vn[0, 0], Vn[0, 1], Vn[1, 0], Vn[1, 1] = out1[0], out1[1], out2[0], out2[1]
    else:
        mx, my = 0.5 * (V[0, 0] + V[1, 0]), 0.5 * (V[0, 1] + V[1, 1])
        okb = _solve_rows(packed, np.array([0, 2]), mx, my, out1)
        okt = _solve_rows(packed, np.array([1, 3]), mx, my, out2)
        if not (okb and okt):
            return 3, st, coef, cov, geo, packed, Vn, vcov
        Vn[0, 0], Vn[0, 1], Vn[1, 0], Vn[1, 1] = out1[0], out1[1], out2[0], out2[1]
    has_central = K == 5 and st[4] != 0
    dx, dy = Vn[1, 0] - Vn[0, 0], Vn[1, 1] - Vn[0, 1]
    Lc = math.sqrt(_dot2(dx, dy, dx, dy))
    if not has_central and Lc > 2 * a_min + 4.0:
        return 4, st, coef, cov, geo, packed, Vn, vcov
    for j in range(2):
        if post:
            rows = np.array([2 * j, 2 * j + 1, 4]) if has_central else np.array([2 * j, 2 * j + 1])
        else:
            rows = np.array([j, j + 2, 4]) if has_central else np.array([j, j + 2])
        if not _solve_rows(packed, rows, Vn[j, 0], Vn[j, 1], out1):
            return 5, st, coef, cov, geo, packed, Vn, vcov
        Vn[j, 0], Vn[j, 1] = out1[0], out1[1]
        vcov[j, 0, 0], vcov[j, 0, 1], vcov[j, 1, 0], vcov[j, 1, 1] = (out1[2], out1[3],
                                                                       out1[4], out1[5])
    return 0, st, coef, cov, geo, packed, Vn, vcov


@functools.lru_cache(maxsize=8)
def _app_consts(app):
    """Per-video constants of the pass from the appearance (the same every frame): narrow
    band, its sample offsets, window reach, base tolerance, stability limit, centroid
    half-width and centre window, threshold above the base, base, film width."""
    band = float(_narrow_band(app))
    hw = float(_centroid_hw(app))
    return (band, _offsets(band), float(app.a_min), float(_reach(app)), float(_base_tol(app)),
            float(0.15 * band), hw, _centre_window(band, hw),
            float(app.threshold - app.base), float(app.base), float(app.width_px))


def tracked_pass(frame, cal, app, prior, before, ex) -> tuple[Detection, float] | None:
    """``_refine(frame, cal, app, _prior_from_detection(prior, before, app), ex)`` and the
    prior's band ``tol`` for a stable prediction, or None where the general code must run."""
    import cv2

    if prior is None or not prior.found or prior.phase not in ("post", "pre"):
        return None
    br = prior.branches
    if any(f is None for f in br[:4]):
        return None
    have_before = before is not None and before.found and before.phase == prior.phase
    post = prior.phase == "post"
    hp = cal is not None and all(map(math.isfinite, cal.pins_px.ravel().tolist()))
    pins = cal.pins_px if hp else _NO_PINS
    rp = cal.pin_radius_px if hp and math.isfinite(cal.pin_radius_px) else 0.0
    (band, Bo, a_min, reach, tol0, stable_lim, hw, (j0, w0, w1), thr, base,
     wpx) = _app_consts(app)
    Ppk = np.stack([f.packed for f in br[:4]])
    h, w = frame.shape[:2]
    BV = before.vertices if have_before else prior.vertices
    (status, V, tol, roi, par, n_k, K, X, Y, A, bp, usable) = _nb_front(
        prior.vertices, BV, have_before, post, Ppk, float(prior.pred_err_px), wpx, a_min,
        reach, tol0, stable_lim, pins, float(rp), hp, h, w, Bo, band)
    if status:
        return None
    x0, y0, x1, y1 = roi.tolist()
    r, _, _ = ridge_image(frame, app, (x0, y0, x1, y1))
    v = cv2.remap(r, X, Y, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=base)
    n_k = tuple(n_k[:K].tolist())
    n_a = max(n_k)
    v = v.reshape(K, n_a, len(Bo))
    lo, hi = _row_ranges(_GRP[K], n_k, n_a)
    status, st, coef, cov, geo, packed, Vn, vcov = _nb_back(
        v, base, Bo, lo, hi, _CEN_K[K], j0, w0, w1, usable, thr, hw, A, bp, par, post, V,
        float(ex[0]), float(ex[1]), a_min)
    if status:
        return None
    fits = []
    ot = par[:, 0:4].copy()
    for k, (ok, (a_lo, a_hi, n_bins, width, amp, rms)) in enumerate(
            zip(st.tolist(), geo.tolist(), strict=True)):
        if ok:
            f = _new_fit(ot[k, 0:2], ot[k, 2:4], coef[k], cov[k], a_lo, a_hi, int(n_bins),
                         width, amp + base, rms)
            f.__dict__["packed"] = packed[k]
        else:
            f = None
        fits.append(f)
    central = fits[4] if K == 5 else None
    det = _finish(Vn, V, vcov, fits[:4], central, prior.phase, app, ex, h, w)
    return det, tol
