"""Per-frame detection on SYNTHETIC frames with exact truth (straight and curved films)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from pipeline import calibrate as cal
from pipeline import detect as de
from pipeline import synthetic as sy


def _setup(shape, times, **kw):
    truth, fr = sy.render_frames(shape, times, fps=100, **kw)
    c = cal.calibrate_frame(fr[-1], 0.04)
    app = de.estimate_appearance(fr[-1], c)
    return truth, fr, c, app


def _track(fr, c, app):
    out, prior, before = [], None, None
    for img in fr:
        d = de.detect_frame(img, c, app, prior, before)
        out.append(d)
        before, prior = (prior, d) if d.found else (None, None)
    return out


def _straight(w=1.9):
    """DS-like straight films: l1 grows, lateral films straight to the pins."""
    pins = np.array([[-w / 2, -0.5], [-w / 2, 0.5], [w / 2, -0.5], [w / 2, 0.5]])

    def shape(t):
        L = 0.1 + 0.9 * t
        vl, vr = np.array([-L / 2, 0.013]), np.array([L / 2, -0.011])
        return [np.array([vl, vr])] + [np.array([v, p]) for v, p in
                                       ((vl, pins[0]), (vl, pins[1]), (vr, pins[2]),
                                        (vr, pins[3]))]
    return shape


@pytest.mark.parametrize("look", ["backlit", "reflected"])
def test_straight_films_vertices_subpixel(look):
    times = np.linspace(0.0, 1.0, 6)
    truth, fr, c, app = _setup(_straight(), times, look=look, width_px=400, noise=0.004)
    assert app.dark_films == (look == "backlit")
    dets = _track(fr, c, app)
    for d, (_, r) in zip(dets, truth.iterrows(), strict=True):
        assert d.phase == "post" and d.ok, d.flags
        np.testing.assert_allclose(d.vertices, [[r.xl_px, r.yl_px], [r.xr_px, r.yr_px]],
                                   atol=0.15)
        assert d.l1_px == pytest.approx(r.l1_px, abs=0.15)
        assert d.l1_arc_px == pytest.approx(r.l1_arc_px, abs=0.3)


def test_curved_lateral_films():
    """Circular-arc lateral films (not straight): vertices still sub-pixel."""
    times = np.array([0.01, 0.04, 0.1, 0.3])
    truth, fr, c, app = _setup(sy.demo_shapes(bow=0.1), times, width_px=480, noise=0.004)
    dets = _track(fr, c, app)
    err = np.array([d.l1_px - r.l1_px for d, (_, r) in zip(dets, truth.iterrows(),
                                                           strict=True)])
    assert np.max(np.abs(err)) < 0.3
    # the fits see the curvature: quadratic or cubic term used on the bowed films
    assert any(abs(f.coef[2]) > 1e-4 for f in dets[0].branches[:4])


def test_error_estimate_is_honest():
    """|error| / l1_err_px is O(1) (not 10x optimistic) on a noisy look."""
    times = np.linspace(0.05, 0.4, 8)
    truth, fr, c, app = _setup(sy.demo_shapes(), times, look="noisy", width_px=480, seed=3)
    dets = _track(fr, c, app)
    z = np.array([(d.l1_px - r.l1_px) / d.l1_err_px
                  for d, (_, r) in zip(dets, truth.iterrows(), strict=True)])
    assert np.all(np.isfinite(z))
    assert np.sqrt(np.mean(z ** 2)) < 4.0


def test_pre_t1_phase_and_signed_length():
    shape = sy.demo_shapes()
    truth, fr = sy.render_frames(shape, [0.002, 0.01], fps=200, pre_t1_s=0.02, width_px=480,
                                 rod_travel=0.0, noise=0.004)
    c = cal.calibrate_frame(fr[-1], 0.04)
    app = de.estimate_appearance(fr[-1], c)
    dets = _track(fr, c, app)
    phases = [d.phase for d in dets]
    assert phases == ["pre"] * 4 + ["post"] * 2
    s = np.array([d.signed_l1_px for d in dets])
    assert np.all(s[:4] < 0) and np.all(s[4:] > 0) and np.all(np.diff(s) > 0)
    old_px = truth.l_old_m.to_numpy()[:4] / 0.04 * truth.attrs["px_per_d1"]
    got = np.array([d.l_old_px for d in dets[:4]])
    np.testing.assert_allclose(got[:3], old_px[:3], atol=0.5)
    assert all("pre_t1" in d.flags and not d.ok for d in dets[:4])


def test_no_films_is_flagged_not_guessed():
    truth, fr, c, app = _setup(sy.demo_shapes(), [0.1], width_px=320)
    blank = np.full_like(fr[0], int(np.median(fr[0])))
    d = de.detect_frame(blank, c, app)
    assert d.phase == "none" and not d.ok and "no_films" in d.flags
    assert np.all(np.isnan(d.vertices)) and math.isnan(d.l1_px)


def test_pins_outside_frame_border_anchors():
    """Tight crop (pins out of view): the films are picked up at the image border."""
    times = np.array([0.05, 0.1])
    truth, fr = sy.render_frames(sy.demo_shapes(), times, fps=100, px_per_d1=500.0,
                                 width_px=400, noise=0.004)
    c = cal.calibration_from_scale(500 / 0.04, 0.04)
    app = de.estimate_appearance(fr[0], c)
    dets = _track(fr, c, app)
    for d, (_, r) in zip(dets, truth.iterrows(), strict=True):
        assert d.phase == "post"
        assert d.l1_px == pytest.approx(r.l1_px, abs=0.2)


def test_detect_is_pure():
    truth, fr, c, app = _setup(sy.demo_shapes(), [0.1], width_px=320)
    img = fr[0].copy()
    a = de.detect_frame(img, c, app)
    b = de.detect_frame(img, c, app)
    assert np.array_equal(img, fr[0])
    np.testing.assert_array_equal(a.vertices, b.vertices)


def test_polarity_on_flat_dark_background():
    """Reflected light with a noise-free (compressed-flat) background: bright films found."""
    truth, fr = sy.render_frames(sy.demo_shapes(), [0.1], fps=100, look="reflected",
                                 width_px=480, noise=0.0, blur=0.0)
    c = cal.calibrate_frame(fr[0], 0.04)
    app = de.estimate_appearance(fr[0], c)
    assert not app.dark_films
    assert app.width_px == pytest.approx(sy.LOOKS["reflected"].film_width_px, abs=1.0)
    d = de.detect_frame(fr[0], c, app)
    assert d.l1_px == pytest.approx(truth.l1_px.iloc[0], abs=0.2)


# --------------------------------------------------------------------------- fast numerics
def test_integer_hat_equals_float_hat():
    """The hat transform computed in uint8/uint16 is exactly the float32 one."""
    import cv2

    rng = np.random.default_rng(3)
    for dt in (np.uint8, np.uint16):
        img = (rng.random((60, 80)) * np.iinfo(dt).max).astype(dt)
        for dark in (True, False):
            for k in (3, 9, 15):
                got = de._hat(img, dark, k, 0.0)
                ker = cv2.getStructuringElement(cv2.MORPH_RECT, (k, k))
                op = cv2.MORPH_BLACKHAT if dark else cv2.MORPH_TOPHAT
                ref = cv2.morphologyEx(img.astype(np.float32), op, ker,
                                       borderType=cv2.BORDER_REPLICATE)
                assert got.dtype == np.float32
                np.testing.assert_array_equal(got, ref)


def test_nested_cholesky_gives_every_degree():
    """One factorisation: each leading block gives that degree's weighted LSQ solution, its
    residual sum of squares and its inverse normal matrix (checked against numpy)."""
    rng = np.random.default_rng(5)
    x = np.linspace(0.0, 1.0, 40)
    y = 0.3 - 1.2 * x + 0.8 * x ** 2 + 0.05 * rng.standard_normal(40)
    wt = rng.uniform(0.5, 2.0, 40)
    Z = np.c_[np.vander(x, 4, increasing=True), y]
    G = ((Z.T * wt) @ Z).tolist()
    L, z, n_ok = de._nested_cholesky(G, 4)
    assert n_ok == 4
    for d in range(2, 5):
        Xd = Z[:, :d]
        M = (Xd.T * wt) @ Xd
        c_ref = np.linalg.solve(M, (Xd.T * wt) @ y)
        np.testing.assert_allclose(de._back_solve(L, z, d), c_ref, rtol=1e-9, atol=1e-12)
        rss_ref = float(wt @ (y - Xd @ c_ref) ** 2)
        assert abs((G[4][4] - sum(q * q for q in z[:d])) - rss_ref) < 1e-9 * G[4][4]
        np.testing.assert_allclose(de._inverse_from_cholesky(L, d), np.linalg.inv(M),
                                   rtol=1e-8, atol=1e-10)
    # rank-deficient: two identical columns -> only the first pivots are usable
    Gs = [[1.0, 1.0, 0.5], [1.0, 1.0, 0.5], [0.5, 0.5, 1.0]]
    assert de._nested_cholesky(Gs, 2)[2] == 1


def test_grouped_pieces_equal_separate_calls():
    """Lateral pieces and the central film fitted in one sampling pass (groups) give exactly
    the fits of separate calls (to round-off: numpy's reductions may sum in a different order
    on differently laid-out arrays)."""
    truth, fr, c, app = _setup(_straight(), [0.5, 0.52], width_px=400)
    d = de.detect_frame(fr[0], c, app)
    assert d.phase == "post"
    V = d.vertices
    r, x0, y0 = de.ridge_image(fr[1], app)
    specs = []
    for k in range(4):
        f = d.branches[k]
        a_v, _ = f.local(V[(0, 0, 1, 1)[k]])
        specs.append((f.origin, f.t, tuple(f.coef), app.a_min + a_v, app.a_min + a_v + 30.0,
                      (V[1 - (0, 0, 1, 1)[k]], app.a_min), True))
    Lp = float(np.linalg.norm(V[1] - V[0]))
    da = max(1.0, (Lp - 2 * app.a_min) / 60.0)
    cspec = (V[0], (V[1] - V[0]) / Lp, (0.0, 0.0, 0.0), app.a_min, Lp - app.a_min, None, False)
    band = 0.5 * app.width_px + 5.0
    sep = de._fit_pieces(r, x0, y0, specs, band, app)
    sep_c = de._fit_pieces(r, x0, y0, [cspec], band, app, da=da)[0]
    both = de._fit_pieces(r, x0, y0, specs + [cspec + (da,)], band, app,
                          groups=(0, 0, 0, 0, 1))
    for a, b in zip(sep + [sep_c], both, strict=True):
        assert a is not None and b is not None
        assert a.n_bins == b.n_bins
        np.testing.assert_allclose(a.coef, b.coef, rtol=1e-12, atol=1e-14)
        np.testing.assert_allclose(a.cov, b.cov, rtol=1e-12, atol=1e-20)
        np.testing.assert_allclose([a.width_px, a.amplitude], [b.width_px, b.amplitude],
                                   rtol=1e-12)


@pytest.mark.parametrize("width_px,film_w", [(256, 2.5), (640, 1.5), (640, 6.0)])
def test_width_estimate_is_box_equivalent(width_px, film_w):
    """The film width is the box-equivalent width (area / peak), not inflated by the
    profile's tails: within 0.6 px of the drawn line width at any resolution."""
    fr = sy.render_frames(sy.demo_shapes(), [0.3], fps=100, width_px=width_px,
                          film_width_px=film_w, noise=0.004)[1]
    c = cal.calibrate_frame(fr[-1], 0.04)
    app = de.estimate_appearance(fr[-1], c)
    assert abs(app.width_px - film_w) < 0.6, app.width_px


def _swell(img, centres, r):
    """Darken a disc of radius r (px, area-exact to 1/16 px^2) at each centre to the film's
    grey: a crude, symmetric Plateau border swelling at the vertices."""
    h, w = img.shape
    yy, xx = np.mgrid[0:4 * h, 0:4 * w] / 4.0 - 0.375
    out = img.astype(float)
    for cx, cy in centres:
        cov = ((xx - cx) ** 2 + (yy - cy) ** 2 < r * r).reshape(h, 4, w, 4).mean(axis=(1, 3))
        lvl = float(img[int(round(cy)), int(round(cx))])
        out = out * (1 - cov) + lvl * cov
    return np.clip(np.round(out), 0, 255).astype(img.dtype)


def test_swollen_junction_is_trimmed(monkeypatch):
    """Vertices with a swollen core (disc of 4 film widths) stay sub-pixel because the rows
    where the film looks wider than itself are trimmed; without the trim they are not."""
    times = np.array([0.02, 0.05, 0.1, 0.2, 0.3, 0.4])
    truth, fr = sy.render_frames(sy.demo_shapes(bow=0.08), times, fps=100, width_px=480,
                                 noise=0.004)
    fr = np.array([_swell(f, [(r.xl_px, r.yl_px), (r.xr_px, r.yr_px)], 5.0)
                   for f, (_, r) in zip(fr, truth.iterrows(), strict=True)])
    c = cal.calibrate_frame(fr[-1], 0.04)
    app = de.estimate_appearance(fr[-1], c)

    def errors():
        return np.array([d.l1_px - r.l1_px for d, (_, r) in
                         zip(_track(fr, c, app), truth.iterrows(), strict=True)])

    assert np.max(np.abs(errors())) < 0.3
    monkeypatch.setattr(de, "_trim_swollen", lambda ok, var: ok)
    monkeypatch.setattr(de, "USE_COMPILED", False)  # the compiled kernel trims inline
    assert np.max(np.abs(errors())) > 0.3


def test_trim_swollen_rows():
    var = np.full(30, 0.5)
    var[:3] = 3.0      # swollen at the vertex end
    var[-2:] = 2.0     # and at the far end
    var[14:17] = 5.0   # a run swollen inside (a dust speck on the film: several rows, which
    var[20] = 1.0      # the fit's outlier rejection does not drop); a row within 1.5x width stays
    ok = np.ones(30, bool)
    got = de._trim_swollen(ok, var)
    assert not got[:3].any() and not got[-2:].any() and not got[14:17].any()
    assert got[3:14].all() and got[17:28].all()
    assert de._trim_swollen(ok[:8], var[:8]).all()  # too few rows: unchanged


@pytest.fixture
def reference_path(monkeypatch):
    """Run a block with the numpy reference instead of the compiled kernels."""
    def switch(on: bool):
        monkeypatch.setattr(de, "USE_COMPILED", not on)
    return switch


def test_compiled_kernels_equal_reference(reference_path):
    """The numba kernels (row analysis + fits, grid, trimming, vertex solve, ridge tracing,
    first meeting of traces) give the numpy reference's numbers to round-off."""
    if not de._HAVE_NUMBA:
        pytest.skip("numba not installed: only the reference path exists")
    truth, fr, c, app = _setup(sy.demo_shapes(bow=0.1), [0.05, 0.06], width_px=480,
                               noise=0.01)
    d = de.detect_frame(fr[0], c, app)
    assert d.phase == "post"
    V = d.vertices
    r, x0, y0 = de.ridge_image(fr[1], app)
    specs = []
    for k in range(4):
        f = d.branches[k]
        a_v, _ = f.local(V[(0, 0, 1, 1)[k]])
        specs.append((f.origin, f.t, tuple(f.coef), app.a_min + a_v, app.a_min + a_v + 40.0,
                      (V[1 - (0, 0, 1, 1)[k]], app.a_min), k % 2 == 0))
    Lp = float(np.linalg.norm(V[1] - V[0]))
    specs.append((V[0], (V[1] - V[0]) / Lp, (0.0, 0.0, 0.0), app.a_min, Lp - app.a_min, None,
                  False, 1.5))
    band = 0.5 * app.width_px + 5.0
    got = {}
    for ref in (False, True):
        reference_path(ref)
        fits = de._fit_pieces(r, x0, y0, specs, band, app, groups=(0, 0, 0, 0, 1))
        wide = de._fit_pieces(r, x0, y0, specs[:4], 2 * band, app)
        vx = [de._solve_vertex([fits[0], fits[1], fits[4]], V[0]),
              de._solve_vertex([fits[2], fits[3]], V[1])]
        tr = [de._trace_from_pin(r, c, k, app.threshold, width_guess=app.width_px,
                                 max_len=200.0) for k in range(4)]
        meet = de._first_meeting(tr[0], tr[1], 1.5 * app.width_px + 2.0)
        got[ref] = (fits + wide, vx, tr, meet)
    (fa, va, ta, ma), (fb, vb, tb, mb) = got[False], got[True]
    for a, b in zip(fa, fb, strict=True):
        assert a is not None and b is not None
        assert (a.n_bins, a.a_lo, a.a_hi) == (b.n_bins, b.a_lo, b.a_hi)
        np.testing.assert_allclose(a.coef, b.coef, rtol=1e-6, atol=1e-6)
        np.testing.assert_allclose(a.cov, b.cov, rtol=1e-4, atol=1e-14)
        np.testing.assert_allclose([a.width_px, a.amplitude, a.rms_px],
                                   [b.width_px, b.amplitude, b.rms_px], rtol=1e-5)
    for (xa, ca), (xb, cb) in zip(va, vb, strict=True):
        np.testing.assert_allclose(xa, xb, atol=1e-6)
        np.testing.assert_allclose(ca, cb, rtol=1e-4)
    for a, b in zip(ta, tb, strict=True):
        np.testing.assert_array_equal(a, b)
    assert ma == mb and ma[0] >= 0


def test_first_meeting_matches_reference(reference_path):
    rng = np.random.default_rng(0)
    for _ in range(100):
        p = np.cumsum(rng.normal(size=(int(rng.integers(1, 50)), 2)), axis=0)
        q = np.cumsum(rng.normal(size=(int(rng.integers(1, 50)), 2)), axis=0) + 3 * rng.normal(
            size=2)
        d = float(rng.uniform(0.2, 3.0))
        reference_path(False)
        a = de._first_meeting(p, q, d)
        reference_path(True)
        assert a == de._first_meeting(p, q, d)


def test_median_mad_histogram_is_exact():
    rng = np.random.default_rng(1)
    for dt, top in ((np.uint8, 255), (np.uint16, 4000)):
        for n in (1, 2, 7, 1000, 1001):
            a = rng.integers(0, top, size=n).astype(dt)
            assert de._median_mad(a) == de._median_mad(a.astype(np.float32))
            np.testing.assert_allclose(de._int_percentiles(a, (0.1, 50, 99.9)),
                                       np.percentile(a, [0.1, 50, 99.9]), rtol=0, atol=1e-9)


@pytest.mark.parametrize("film_w", [2.5, 6.0])
def test_width_measured_without_pins(film_w):
    """Tight crop, pins out of view: the width comes from the films entering at the border
    (it was a fixed 2 px guess), and the vertices stay sub-pixel."""
    times = np.array([0.05, 0.1])
    truth, fr = sy.render_frames(sy.demo_shapes(), times, fps=100, px_per_d1=500.0,
                                 width_px=400, noise=0.004, film_width_px=film_w)
    c = cal.calibration_from_scale(500 / 0.04, 0.04)
    app = de.estimate_appearance(fr[-1], c)
    assert abs(app.width_px - film_w) < 0.6, app.width_px
    for d, (_, r) in zip(_track(fr, c, app), truth.iterrows(), strict=True):
        assert d.l1_px == pytest.approx(r.l1_px, abs=0.2)


def test_branch_fit_shortcuts_are_bit_identical():
    """The per-frame shortcuts (``packed`` filled by the compiled fit, scalar evaluation on
    Python floats, the fit windows' per-frame constants) give exactly the plain
    numpy/dataclass values."""
    truth, fr, c, app = _setup(sy.demo_shapes(bow=0.1), [0.05, 0.06], width_px=480,
                               noise=0.01)
    d = de.detect_frame(fr[1], c, app, de.detect_frame(fr[0], c, app))
    assert d.phase == "post"
    fits = [f for f in d.branches if f is not None]
    assert len(fits) == 5
    for f in fits:
        full = np.concatenate([f.origin, f.t, f.coef, f.cov.ravel()])
        np.testing.assert_array_equal(f.packed, full)
        for a in (-3.7, 0.0, 0.4142, 25.0):
            c0, c1, c2, c3 = (np.float64(x) for x in f.coef)
            assert f.slope_at(a) == c1 + a * (2.0 * c2 + 3.0 * a * c3)
            assert f.slope_at(a) == float(f.slope_at(np.float64(a)))
        x = np.array([f.origin[0] + 3.3, f.origin[1] - 1.1])
        dx, dy = float(x[0]) - float(f.origin[0]), float(x[1]) - float(f.origin[1])
        tx, ty = float(f.t[0]), float(f.t[1])
        assert f.local(x) == (dx * tx + dy * ty, -dx * ty + dy * tx)
    win = de._windows(app, c, True)
    base = app.a_min + (max(60.0, 22.0 * app.width_px) if app.pre_sigma > 0
                        else max(40.0, 15.0 * app.width_px))
    cut = 0
    for k in range(4):
        pk = c.pins_px[k]
        for s in (1.0, 0.5, 0.3):  # the vertex, and points closer to the pin
            v = pk + s * (d.vertices[(0, 0, 1, 1)[k]] - pk)
            L = math.hypot(float(pk[0]) - float(v[0]), float(pk[1]) - float(v[1]))
            want = min(base, 0.6 * L, L - c.pin_radius_px - 3.0 * app.width_px - 2.0)
            assert win(k, v) == (app.a_min, want)
            cut += want < base
    assert cut >= 4  # the pin cut is exercised, not only the default length
    assert de._windows(app, c, False)(0, d.vertices[0]) == (app.a_min, base)


def test_throughput_shortcuts_are_bit_identical():
    """Third throughput pass: each shortcut gives exactly the plain expression's value."""
    import statistics

    rng = np.random.default_rng(5)
    # histograms (cv2.calcHist for 8-bit) == bincount
    for a in (rng.integers(0, 256, (37, 53)).astype(np.uint8), np.zeros((5, 5), np.uint8),
              np.full((3, 4), 255, np.uint8), rng.integers(0, 3000, (20, 20)).astype(np.uint16)):
        h = de._histogram(a)
        b = np.bincount(a.ravel())
        np.testing.assert_array_equal(h[:len(b)], b)
        assert not h[len(b):].any() and h.dtype == np.int64
    # norm and median
    for _ in range(200):
        d = rng.normal(size=2) * 10 ** rng.uniform(-3, 3)
        assert de._norm2(d) == float(np.linalg.norm(d))
        x = rng.normal(size=int(rng.integers(1, 7))).tolist()
        assert de._median(x) == statistics.median(x)
        a = rng.normal(size=int(rng.integers(1, 40)))
        assert de._median_of(a) == float(np.median(a))
    assert math.isnan(de._median_of(np.array([1.0, np.nan, 2.0])))
    # cached circle / pin-refinement constants
    th, cs, sn, dirs = de._circle(360)
    th0 = np.linspace(0, 2 * np.pi, 360, endpoint=False)
    np.testing.assert_array_equal(th, th0)
    np.testing.assert_array_equal(dirs, np.c_[np.cos(th0), np.sin(th0)])
    assert not dirs.flags.writeable
    d90, disc, ring = cal._pin_sampling()
    t90 = np.linspace(0, 2 * np.pi, 90, endpoint=False)
    np.testing.assert_array_equal(d90, np.c_[np.cos(t90), np.sin(t90)])
    assert len(disc) > 20 and np.all(np.hypot(disc[:, 0], disc[:, 1]) <= 0.5)
    np.testing.assert_array_equal(ring, np.linspace(0, 2 * np.pi, 72, endpoint=False))
    # fits built without the dataclass __init__; compiled centreline == numpy points
    truth, fr, c, app = _setup(sy.demo_shapes(bow=0.1), [0.05, 0.06], width_px=480,
                               noise=0.01)
    # the polarity score around the pins: integer hat image == its float32 copy
    for dark in (True, False):
        h8 = de._hat(fr[1], dark, 15, 0.0, native=True)
        assert h8.dtype == np.uint8
        assert (de._polarity_score(h8, c, 3.0, 1.5)
                == de._polarity_score(h8.astype(np.float32), c, 3.0, 1.5))
    d = de.detect_frame(fr[1], c, app, de.detect_frame(fr[0], c, app))
    f = d.branches[4]
    assert f is not None and d.phase == "post"
    g = de.BranchFit(origin=f.origin, t=f.t, coef=f.coef, cov=f.cov, a_lo=f.a_lo,
                     a_hi=f.a_hi, n_bins=f.n_bins, width_px=f.width_px,
                     amplitude=f.amplitude, rms_px=f.rms_px)
    assert repr(g) == repr(f)
    V = d.vertices
    Lc = math.hypot(*(V[1] - V[0]).tolist())
    cl = f.points(de._unit_steps(33) * (Lc / 32.0))
    cl[0], cl[-1] = V[0], V[1]
    np.testing.assert_array_equal(d.centreline, cl)
    dc = np.diff(cl, axis=0)
    assert d.l1_arc_px == float(np.hypot(dc[:, 0], dc[:, 1]).sum())


@pytest.mark.parametrize("fw", [20.0, 25.0])
def test_films_as_wide_as_the_first_probe_are_found_with_a_larger_one(monkeypatch, fw):
    """SYNTHETIC films 20 and 25 px wide in a 1280 px frame (a session-6 audit case, H38): the
    15 px hat that looks for the polarity fills them only in part. At 25 px it took the bright
    gaps beside them for bright films and no film network was found; at 20 px it measured them
    13 px wide and rows came out up to 5-13 px off. A larger probe is tried where the traced
    films stand out weakly or fill much of the probe: dark films of about their width, and the
    frame measured."""
    look = dataclasses.replace(sy.LOOKS["backlit"], film_width_px=fw)
    truth, fr = sy.render_frames(sy.demo_shapes(), [0.3], fps=100, look=look, width_px=1280)
    c = cal.calibrate_frame(fr[0], 0.04)
    app = de.estimate_appearance(fr[0], c)
    assert app.dark_films and 0.85 * fw < app.width_px < 1.2 * fw
    d = de.detect_frame(fr[0], c, app, None, None)
    assert d.phase == "post"
    assert abs(d.l1_px - truth["l1_px"].iloc[0]) < 0.5


def test_thin_films_keep_the_first_probe_and_very_wide_ones_are_not_probed_wider(monkeypatch):
    """Thin films keep the first probe's result (the larger one is not even tried); films
    measured wider than MAX_PROBED_WIDTH_PX by a larger probe are not taken (H38: 40 px films
    under 3 % noise gave ok rows up to 13 px off; with the first probe's nothing they are
    refused, as before)."""
    calls = []
    orig = de._probe

    def counted(*args, **kw):
        calls.append(args[2])
        return orig(*args, **kw)

    truth2, fr2 = sy.render_frames(sy.demo_shapes(), [0.3], fps=100, look="backlit",
                                   width_px=640)
    c2 = cal.calibrate_frame(fr2[0], 0.04)
    monkeypatch.setattr(de, "_probe", counted)
    de.estimate_appearance(fr2[0], c2)
    assert calls == [15]
    look = dataclasses.replace(sy.LOOKS["backlit"], film_width_px=40.0, noise=0.03)
    truth3, fr3 = sy.render_frames(sy.demo_shapes(), [0.3], fps=100, look=look, width_px=1280,
                                   seed=406)
    calls.clear()
    app = de.estimate_appearance(fr3[0], cal.calibrate_frame(fr3[0], 0.04))
    assert 31 in calls and app.width_px <= de.MAX_PROBED_WIDTH_PX


def test_faint_noisy_films_no_probe_traced_are_looked_for_smoothed():
    """SYNTHETIC films at 6 % contrast under 2 % noise (a session-6 audit case): no film was
    traced on the raw ridge image, the fallback amplitude (the frame's 99.9th percentile: the
    pins' edges) looked high above the noise, so the frame was not smoothed first and the
    threshold stood above the films: "no film network found" in any frame. Films not traced at
    all are now looked for on the smoothed ridge image, where they are."""
    look = dataclasses.replace(sy.LOOKS["backlit"], film_level=0.06, noise=0.02)
    truth, fr = sy.render_frames(sy.demo_shapes(), [0.3], fps=100, look=look, seed=7)
    c = cal.calibrate_frame(fr[0], 0.04)
    app = de.estimate_appearance(fr[0], c)
    assert app.pre_sigma == 1.0 and 2.0 < app.width_px < 3.5 and app.dark_films
    d = de.detect_frame(fr[0], c, app, None, None)
    assert d.phase == "post"
    assert abs(d.l1_px - truth["l1_px"].iloc[0]) < 1.0
