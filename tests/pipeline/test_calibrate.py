"""Pins, scale and device frame (SYNTHETIC frames with exact truth)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from pipeline import calibrate as cal
from pipeline import synthetic as sy
from pipeline.errors import InputError

W = math.sqrt(3.0)


def _frame(look="backlit", **kw):
    truth, fr = sy.render_frames(sy.demo_shapes(), [0.3], fps=100, look=look, **kw)
    return fr[0], truth.attrs


@pytest.mark.parametrize("look", ["backlit", "reflected", "blurred"])
def test_pins_found_subpixel_and_ordered(look):
    img, meta = _frame(look, width_px=480, noise=0.005)
    pins, r = cal.detect_pins(img)
    truth = np.array(meta["pins_px"])
    assert np.max(np.linalg.norm(pins - truth, axis=1)) < 0.15
    r_true = sy.LOOKS[look].pin_radius_d1 * meta["px_per_d1"]
    assert r == pytest.approx(r_true, rel=0.05)


def test_order_pins_is_permutation_invariant_and_fixed_side():
    P = np.array([[100.0, 300], [100, 100], [446, 300], [446, 100]])  # LB LT RB RT (image)
    rng = np.random.default_rng(1)
    for _ in range(5):
        np.testing.assert_array_equal(cal.order_pins(P[rng.permutation(4)]), P)
    right = cal.order_pins(P, fixed_side="right")
    # fixed pair on the right: its "bottom" is the image-top pin (device turned by 180 deg)
    np.testing.assert_array_equal(right, P[[3, 2, 1, 0]])


def test_order_pins_refuses_a_fixed_side_across_the_pairs():
    """The device turned by 90 degrees (pairs one above the other): "left" cannot say which pair
    is fixed; it used to pick one at random (the moving pins then went untracked)."""
    from pipeline.errors import InputError

    P = np.array([[100.0, 300], [100, 100], [446, 300], [446, 100]])
    Q = P[:, ::-1].copy()  # transposed image: pairs at y = 100 and y = 446
    with pytest.raises(InputError, match="--fixed-side top or bottom"):
        cal.order_pins(Q, fixed_side="left")
    top = cal.order_pins(Q, fixed_side="top")
    assert set(map(tuple, top[:2])) == {(300.0, 100.0), (100.0, 100.0)}
    # a camera rolled by 80 degrees still has a left pair (that worked before: kept)
    th = math.radians(80.0)
    R = np.array([[math.cos(th), -math.sin(th)], [math.sin(th), math.cos(th)]])
    cal.order_pins(P @ R.T, fixed_side="left")


def test_similarity_frame_maps_pins_exactly():
    th = math.radians(7.0)
    R = np.array([[math.cos(th), math.sin(th)], [-math.sin(th), math.cos(th)]])
    dev = np.array([[0, -0.5], [0, 0.5], [W, -0.5], [W, 0.5]])  # units of d1, y up
    px = (dev * [1, -1]) @ R.T * 200 + [300, 240]
    c = cal.calibration_from_pins(px, 0.04, mode="similarity")
    np.testing.assert_allclose(c.pins_m(), dev * 0.04, atol=1e-12)
    assert c.w == pytest.approx(W, rel=1e-12)
    assert c.px_per_m == pytest.approx(200 / 0.04, rel=1e-12)
    np.testing.assert_allclose(c.to_image(c.to_device(px)), px, atol=1e-9)


@pytest.mark.parametrize("pers,rot", [(0.03, 3.0), (0.06, -5.0)])
def test_homography_recovers_w_and_lengths_under_perspective(pers, rot):
    img, meta = _frame(width_px=640, rotation_deg=rot, perspective=pers, noise=0.005)
    pins, r = cal.detect_pins(img)
    c = cal.calibration_from_pins(pins, 0.04, image_shape=img.shape, pin_radius_px=r)
    assert c.mode == "homography"
    assert c.w == pytest.approx(W, rel=3e-3)
    sim = cal.calibration_from_pins(pins, 0.04, mode="similarity")
    # a length across the device: the homography is right where the similarity is not
    H = np.array(meta["homography_d1_to_px"])
    a, b = sy.apply_homography(H, np.array([[-0.6, -0.3], [0.7, 0.35]]))
    true_len = math.hypot(1.3, 0.65) * 0.04
    got = np.linalg.norm(np.diff(c.to_device(np.array([a, b])), axis=0))
    assert got == pytest.approx(true_len, rel=3e-3)
    err_sim = abs(np.linalg.norm(np.diff(sim.to_device(np.array([a, b])), axis=0)) - true_len)
    assert abs(got - true_len) < err_sim


def test_rectangle_aspect_exact_for_projected_rectangle():
    # a 1.9 x 1 rectangle seen by a pinhole camera (f = 800 px), tilted 20 degrees about an
    # axis oblique to its sides (both vanishing points finite, so f is observable)
    f, c = 800.0, np.array([319.5, 239.5])
    rect = np.array([[0, -0.5, 0], [0, 0.5, 0], [1.9, -0.5, 0], [1.9, 0.5, 0]])
    a = math.radians(20)
    u = np.array([1.0, 1.0, 0.0]) / math.sqrt(2.0)
    K = np.array([[0, -u[2], u[1]], [u[2], 0, -u[0]], [-u[1], u[0], 0]])
    Rx = np.eye(3) + math.sin(a) * K + (1 - math.cos(a)) * K @ K
    X = (rect - [0.95, 0, 0]) @ Rx.T + [0, 0, 4.0]
    px = f * X[:, :2] / X[:, 2:3] + c
    assert cal._rectangle_aspect(px, (480, 640)) == pytest.approx(1.9, rel=1e-9)


def test_save_load_roundtrip(tmp_path):
    img, _ = _frame()
    c = cal.calibrate_frame(img, 0.05)
    p = c.save(tmp_path / "cal.json")
    d = cal.load_calibration(p)
    np.testing.assert_allclose(d.H, c.H)
    np.testing.assert_allclose(d.pins_px, c.pins_px)
    assert (d.d1_m, d.mode) == (0.05, c.mode) and d.w == pytest.approx(c.w)
    with pytest.raises(InputError, match="not found"):
        cal.load_calibration(tmp_path / "nope.json")
    (tmp_path / "x.json").write_text('{"format": "other"}')
    with pytest.raises(InputError, match="not a foamt1 calibration"):
        cal.load_calibration(tmp_path / "x.json")


def test_no_pins_suggests_scale():
    blank = np.full((240, 320), 180, np.uint8)
    with pytest.raises(InputError) as e:
        cal.detect_pins(blank, where="clip.avi frame 0")
    assert "--scale" in str(e.value) and "clip.avi frame 0" in str(e.value)


def test_scale_calibration():
    c = cal.calibration_from_scale(5000.0, 0.04, d2_m=0.07, rotation_deg=90.0)
    # device x axis points up in the image
    np.testing.assert_allclose(c.to_device(np.array([[0.0, 0.0], [0.0, -50.0]])),
                               [[0, 0], [0.01, 0]], atol=1e-12)
    assert c.w == pytest.approx(1.75) and not c.has_pins
    with pytest.raises(InputError, match="scale"):
        cal.calibration_from_scale(-1.0)


@pytest.mark.parametrize("look", ["backlit", "reflected"])
def test_compiled_pin_refinement_equals_reference(look, monkeypatch):
    """The compiled refinement round gives the numpy reference's centre and radius (to
    round-off), from the true centre and from 2 px off it."""
    from pipeline import detect as de

    if not de._HAVE_NUMBA:
        pytest.skip("numba not installed: only the reference path exists")
    img, meta = _frame(look, width_px=480, noise=0.005)
    truth = np.array(meta["pins_px"])
    r0 = sy.LOOKS[look].pin_radius_d1 * meta["px_per_d1"]
    for k in range(4):
        for start in (truth[k], truth[k] + [2.0, -1.5]):
            monkeypatch.setattr(de, "USE_COMPILED", True)
            a = cal.refine_pin(img, start, r0)
            monkeypatch.setattr(de, "USE_COMPILED", False)
            b = cal.refine_pin(img, start, r0)
            np.testing.assert_allclose(a[0], b[0], atol=1e-9)
            assert a[1] == pytest.approx(b[1], abs=1e-9)
            assert np.linalg.norm(a[0] - truth[k]) < 0.15


def test_compiled_shadow_fallback_equals_reference(monkeypatch):
    """The compiled sharp-edge fit (pins casting a shadow) gives the numpy reference's centre
    and radius (to round-off) where it is accepted, and declines where the reference does (a
    pin smeared by motion along x: its half-contrast edge is no circle either)."""
    import cv2

    from pipeline import detect as de

    if not de._HAVE_NUMBA:
        pytest.skip("numba not installed: only the reference path exists")
    img, meta = _frame("backlit", width_px=480, noise=0.005)
    P = np.array(meta["pins_px"])
    r0 = sy.LOOKS["backlit"].pin_radius_d1 * meta["px_per_d1"]
    yy, xx = np.mgrid[0:img.shape[0], 0:img.shape[1]]
    pin = np.zeros(img.shape, bool)
    shadow = np.zeros(img.shape, np.float32)
    for x, y in P:
        pin |= np.hypot(xx - x, yy - y) < r0 - 0.5
        shadow = np.maximum(shadow, (np.hypot(xx - x - 0.4 * r0, yy - y - 0.4 * r0) < r0)
                            .astype(np.float32))
    shadow = cv2.GaussianBlur(shadow, (0, 0), 0.15 * r0)
    shadowed = np.clip(np.rint(img * np.where(pin, 1.0, 1.0 - 0.55 * shadow)), 0, 255)
    smeared = cv2.blur(img.astype(np.float32), (25, 1))
    calls = []  # whether the reference's fallback kept its fit (the radius it was given)

    def ref(roi, c, r, *a):
        out = _sharp_edge(roi, c, r, *a)
        calls.append(out[1] != r)
        return out

    _sharp_edge = cal._sharp_edge_circle
    monkeypatch.setattr(cal, "_sharp_edge_circle", ref)
    for frame, accepted in ((shadowed, True), (smeared, False)):
        for k in range(4):
            monkeypatch.setattr(de, "USE_COMPILED", True)
            a = cal.refine_pin(frame, P[k], r0, rounds=1)
            monkeypatch.setattr(de, "USE_COMPILED", False)
            n0 = len(calls)
            b = cal.refine_pin(frame, P[k], r0, rounds=1)
            assert len(calls) == n0 + 1 and calls[-1] == accepted  # tried; kept or not
            np.testing.assert_allclose(a[0], b[0], atol=1e-9)
            assert a[1] == pytest.approx(b[1], abs=1e-9)
            if accepted:  # the pin's own edge (the half-contrast fit is ~2 px off)
                assert np.linalg.norm(a[0] - P[k]) < 0.3


def _rod_frames(look="backlit", **kw):
    """First and last frame of a SYNTHETIC pre-T1 rod push (sliding pins move ~40 px)."""
    t = (np.arange(2) + 0.4) / 500.0
    truth, fr = sy.render_frames(sy.demo_shapes(tau_s=0.05), t, fps=500.0, pre_t1_s=10 / 500,
                                 look=look, **kw)
    return fr[0], fr[-1], truth.attrs


@pytest.mark.parametrize("look,kw", [("backlit", dict(width_px=640)),
                                     ("reflected", dict(width_px=480, noise=0.01)),
                                     ("backlit", dict(width_px=640, rotation_deg=4.0,
                                                      perspective=0.04))])
def test_find_pins_again_follows_the_rod_to_a_fresh_detection(look, kw):
    """The last frame's pins followed from the first frame's are the pins a fresh detection
    finds (within 0.01 px, which is 10-100x below its error against the truth), also along a
    rod tilted in the image."""
    first, last, meta = _rod_frames(look, **kw)
    P0, r0 = cal.detect_pins(first)
    P1, r1 = cal.detect_pins(last)
    assert np.max(np.linalg.norm(P1 - P0, axis=1)) > 2.5 * r0  # the rod did move
    got = cal.find_pins_again(last, P0, r0)
    assert got is not None
    np.testing.assert_allclose(got[0], P1, atol=0.01)
    assert got[1] == pytest.approx(r1, abs=0.01)
    assert np.max(np.linalg.norm(got[0] - np.array(meta["pins_px"]), axis=1)) < 0.15
    # pins that did not move are re-centred in place
    same = cal.find_pins_again(last, P1, r1)
    np.testing.assert_allclose(same[0], P1, atol=0.01)


def test_find_pins_again_declines_when_it_cannot_follow():
    """None (the caller then detects afresh) when the camera moved, when the frame holds no
    pins, and when the sliding pins did not move along the rod together."""
    first, last, _ = _rod_frames(width_px=480)
    P0, r0 = cal.detect_pins(first)
    shifted = np.roll(last, (0, 6), axis=(0, 1))  # camera moved by 6 px
    assert cal.find_pins_again(shifted, P0, r0) is None
    assert cal.find_pins_again(np.full_like(last, 200), P0, r0) is None
    Q = P0.copy()
    Q[3] += 5.0 * r0 * (Q[3] - Q[1]) / np.linalg.norm(Q[3] - Q[1])  # only one pin "moved"
    assert cal.find_pins_again(first, Q, r0) is None


def test_a_degenerate_pin_fit_is_no_disc_not_a_crash(monkeypatch):
    """H33: a 5000-frame WMV ended in "internal error ZeroDivisionError": the compiled pin
    round's circle fit divided by zero on degenerate edge points (a knife-edge case of one
    frame's pixels, not reproducible on a crop). Such a round now finds no disc, as the
    reference does for a singular fit."""
    import cv2

    from pipeline import calibrate as ca
    from pipeline import detect as de

    img = np.full((80, 80), 200, np.uint8)
    cv2.circle(img, (40, 40), 10, 30, -1)
    good = ca.refine_pin(img, (41.0, 39.0), 10.0, rounds=1)
    assert np.hypot(*(good[0] - 40)) < 0.2

    def boom(*a):
        raise ZeroDivisionError("float division by zero")

    def singular(*a):
        raise np.linalg.LinAlgError("Singular matrix")

    monkeypatch.setattr(ca, "_nb_pin_round", boom)
    if de.USE_COMPILED:
        c, r = ca.refine_pin(img, (41.0, 39.0), 10.0, rounds=1)
        assert np.allclose(c, (41.0, 39.0)) and r == 10.0
    monkeypatch.setattr(de, "USE_COMPILED", False)
    monkeypatch.setattr(ca, "_circle_fit", singular)
    c, r = ca.refine_pin(img, (41.0, 39.0), 10.0, rounds=1)
    assert np.allclose(c, (41.0, 39.0)) and r == 10.0


@pytest.mark.parametrize("look", ["backlit", "reflected"])
def test_image_shift_and_sliding_pins_settled_relative_to_the_fixed_pins(look):
    """A shifted image (camera shake) moves all four pins by one vector: image_shift measures
    it, and the sliding pins count as settled; sliding pins moved alone (the rod) do not."""
    import cv2

    img, meta = _frame(look, width_px=480)
    P, r = cal.detect_pins(img)
    assert cal.image_shift(img, P, r) is None  # nothing moved
    assert cal.sliding_pins_settled(img, P, r)
    shifted = cv2.warpAffine(img, np.float32([[1, 0, 1.5], [0, 1, -1.0]]), img.shape[::-1],
                             flags=cv2.INTER_CUBIC, borderMode=cv2.BORDER_REFLECT)
    np.testing.assert_allclose(cal.image_shift(shifted, P, r), [1.5, -1.0], atol=0.1)
    assert not cal.pins_settled(shifted, P, r, which=(2, 3))
    assert cal.sliding_pins_settled(shifted, P, r)
    # the rod moved by the same vector, the fixed pins did not: not settled
    rod = P.copy()
    rod[2:] -= [1.5, -1.0]
    assert cal.image_shift(img, rod, r) is None
    assert not cal.sliding_pins_settled(img, rod, r)
    # the image moved, and the rod within it as well: not settled
    assert not cal.sliding_pins_settled(shifted, rod, r)


@pytest.mark.parametrize("look", ["backlit", "reflected"])
def test_sliding_pins_settled_allows_the_frame_s_own_re_centring_scatter(look):
    """Where every pin, fixed ones included, reads a few tenths of a pixel off its place in
    one frame (films 15 px thick over the pins' edges: 3 accurate rows were flagged
    pins_moved), the sliding pins are at rest; sliding pins off by as much while the fixed
    pins read right, or by much more than the fixed pins, moved."""
    img, meta = _frame(look, width_px=480)
    P, r = cal.detect_pins(img)
    dirs = np.array([[1.0, 0.0], [0.0, 1.0], [-1.0, 0.0], [0.0, -1.0]])  # no common shift
    noisy = P + 0.35 * dirs
    assert not cal.pins_settled(img, noisy, r, which=(2, 3))
    assert cal.image_shift(img, noisy, r) is None
    assert cal.sliding_pins_settled(img, noisy, r)
    rod = P.copy()
    rod[2:] += 0.35 * dirs[2:]
    assert not cal.sliding_pins_settled(img, rod, r)
    far = noisy.copy()
    far[2:] = P[2:] + 0.8 * dirs[2:]
    assert not cal.sliding_pins_settled(img, far, r)


@pytest.mark.parametrize("rod, shake", [((-1.2, 0.0), (0.6, 0.0)), ((-1.5, 0.0), (0.9, 0.0)),
                                        ((-1.8, 0.0), (1.5, 0.4)), ((0.0, 0.7), (0.0, -0.4))])
def test_a_rod_moved_against_camera_shake_is_not_settled(rod, shake):
    """H38: with the image shaken, the fixed pins read off by the shake; a rod moved 0.7-1.8 px
    against it read less than 1.5x as far off and passed for the re-centring's scatter. The
    scatter rule holds only where the image did not move."""
    import cv2

    img, meta = _frame("backlit", width_px=640)
    P, r = cal.detect_pins(img)
    xc = int(round(0.5 * (P[:2, 0].mean() + P[2:, 0].mean())))

    def shifted(a, dx, dy):
        return cv2.warpAffine(a, np.float32([[1, 0, dx], [0, 1, dy]]), a.shape[::-1],
                              flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)

    b = img.copy()
    b[:, xc:] = shifted(img, *rod)[:, xc:]  # the sliding side moved
    b = shifted(b, *shake)  # then the whole image
    assert not cal.sliding_pins_settled(b, P, r)
