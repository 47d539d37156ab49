"""The SYNTHETIC renderer: its truth must be the geometry, exactly."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from pipeline import synthetic as sy


def _centroid_offset(C, c, d):
    nrm = np.array([-d[1], d[0]])
    y, x = np.mgrid[0:C.shape[0], 0:C.shape[1]]
    off = (x - c[0]) * nrm[0] + (y - c[1]) * nrm[1]
    along = (x - c[0]) * d[0] + (y - c[1]) * d[1]
    m = np.abs(along) < 40
    return float((C[m] * off[m]).sum() / C[m].sum()), float(C[m].sum() / 80)


@pytest.mark.parametrize("width", [1.0, 2.5, 4.0])
def test_axis_aligned_film_coverage_is_exact_area(width):
    scene = sy._Scene(200, 120, np.eye(3), sy.LOOKS["backlit"], 4, 100.0, 0.04)
    yc = 60.71
    C = sy._coverage(scene, [np.array([[20.0, yc], [180.0, yc]])], width)
    rows = np.arange(120)
    lo, hi = yc - width / 2, yc + width / 2
    exact = np.clip(np.minimum(rows + 0.5, hi) - np.maximum(rows - 0.5, lo), 0, None)
    np.testing.assert_allclose(C[:, 100], exact, atol=0.02)


@pytest.mark.parametrize("ang", [13.0, 45.0, 71.0])
@pytest.mark.parametrize("width", [1.0, 2.5, 4.0])
def test_film_profile_centred_on_truth(ang, width):
    scene = sy._Scene(200, 120, np.eye(3), sy.LOOKS["backlit"], 4, 100.0, 0.04)
    th = math.radians(ang)
    d = np.array([math.cos(th), math.sin(th)])
    c = np.array([100.37, 60.71])
    C = sy._coverage(scene, [np.array([c - 60 * d, c + 60 * d])], width)
    off, w = _centroid_offset(C, c, d)
    assert abs(off) < 0.03  # centre line where the truth says, to a few hundredths of a px
    assert abs(w - width) < 0.6  # integrated width ~ the requested width


def test_truth_is_geometry_without_camera_distortion():
    shape = sy.demo_shapes(w=1.9)
    fps = 100.0
    t = (np.arange(8) + 0.25) / fps
    truth, frames = sy.render_frames(shape, t, fps=fps, width_px=320, px_per_d1=120.0,
                                     pre_t1_s=0.03, noise=0.0)
    assert frames.shape == (11, 240, 320) and frames.dtype == np.uint8
    assert truth.attrs["synthetic"] is True and truth.attrs["t1_frame"] == 3
    pre = truth[truth.phase == "pre_t1"]
    post = truth[truth.phase == "post_t1"]
    assert len(pre) == 3 and np.all(pre.t_s < 0) and pre.l1_px.isna().all()
    np.testing.assert_allclose(np.diff(truth.t_s), 1 / fps, rtol=1e-12)
    # l1 from the analytic shape, in px and m
    for _, r in post.iterrows():
        f = shape(r.t_s)
        L = float(np.linalg.norm(f[0][-1] - f[0][0]))
        assert r.l1_px == pytest.approx(L * 120.0, rel=1e-12)
        assert r.l1_m == pytest.approx(L * 0.04, rel=1e-12)
        assert r.xr_m - r.xl_m == pytest.approx(L * 0.04, rel=1e-12)
    # old film shrinks linearly to zero at t = 0
    slope = np.polyfit(pre.t_s, pre.l_old_m, 1)
    assert np.polyval(slope, 0.0) == pytest.approx(0.0, abs=1e-12)


def test_rotation_and_perspective_change_px_not_metres():
    shape = sy.demo_shapes()
    t = np.array([0.0, 0.01])
    a, _ = sy.render_frames(shape, t, fps=100, width_px=256)
    b, _ = sy.render_frames(shape, t, fps=100, width_px=256, rotation_deg=4, perspective=0.04)
    np.testing.assert_allclose(a.l1_m, b.l1_m, rtol=1e-12)
    pa, pb = np.array(a.attrs["pins_px"]), np.array(b.attrs["pins_px"])
    assert np.max(np.abs(pa - pb)) > 3.0  # the camera moved the pins
    H = np.array(b.attrs["homography_d1_to_px"])
    f = shape(0.01)
    v = sy.apply_homography(H, np.array([f[0][0], f[0][-1]]))
    assert b.l1_px.iloc[1] == pytest.approx(float(np.linalg.norm(v[1] - v[0])), rel=1e-12)


def test_ds_snapshots_render(tmp_path):
    import simulator

    geom = simulator.Geometry.symmetric(1.8)
    ts = np.linspace(0, 2.0, 5)
    res = simulator.simulate("ds", simulator.Params(E_hat=0.5), geom, snapshot_times=ts)
    shapes = sy.snapshots_at(res, ts)
    truth = sy.render_experiment(shapes, ts * 0.1, path=tmp_path / "synthetic_ds.avi",
                                 width_px=256)
    lens = [float(np.linalg.norm(s.films[0][-1] - s.films[0][0])) for s in shapes]
    np.testing.assert_allclose(truth.l1_m, np.array(lens) * 0.04, rtol=1e-12)
    np.testing.assert_allclose(truth.l1_m, res.l1_at(ts) * 0.04, rtol=1e-3)
    meta = json.loads((tmp_path / "synthetic_ds.avi.synthetic.json").read_text())
    assert meta["synthetic"] is True and meta["codec"] == "MJPG"
    import cv2

    cap = cv2.VideoCapture(str(tmp_path / "synthetic_ds.avi"))
    n = 0
    while cap.read()[0]:
        n += 1
    cap.release()
    assert n == 5
    assert (tmp_path / "synthetic_ds.avi.truth.csv").exists()


def test_png_folder(tmp_path):
    out = tmp_path / "synthetic_frames"
    truth = sy.render_experiment(sy.demo_shapes(), [0.0, 0.005, 0.01], fps=200, path=out,
                                 codec="png-folder", width_px=256, look="reflected")
    # (and the marker that lets foamt1 replace the folder when it renders there again)
    assert sorted(p.name for p in out.iterdir()) == [".foamt1-output"] + [
        f"frame_{i:06d}.png" for i in range(3)]
    assert len(truth) == 3


def test_bad_input():
    shape = sy.demo_shapes()
    with pytest.raises(ValueError, match="strictly increasing"):
        sy.render_frames(shape, [0.0, 0.0], fps=10)
    with pytest.raises(ValueError, match="look must be"):
        sy.render_frames(shape, [0.0], fps=10, look="sepia")
    with pytest.raises(ValueError, match="shapes for"):
        sy.render_frames([shape(0.0)], [0.0, 0.1])
    with pytest.raises(ValueError, match="5 polylines"):
        sy.render_frames([[np.zeros((2, 2))]], [0.0], fps=10)
    with pytest.raises(ValueError, match="codec"):
        sy.render_experiment(shape, [0.0], fps=10, path="x.avi", codec="xvid")


def test_smooth_polyline_passes_through_nodes_and_follows_the_curve():
    """Nodes kept exactly; on a coarsely sampled circular arc the spline is >= 10x closer to
    the circle than the polygon (whose chords sag by L^2 kappa / 8)."""
    import numpy as np

    from pipeline.synthetic import smooth_polyline

    R = 70.0
    a = np.linspace(0.2, 1.1, 12)
    nodes = np.column_stack([R * np.cos(a), R * np.sin(a)])
    fine = smooth_polyline(nodes, 4)
    np.testing.assert_allclose(fine[::4], nodes, atol=1e-12)
    assert len(fine) == 4 * (len(nodes) - 1) + 1
    poly = np.concatenate([np.linspace(p, q, 4, endpoint=False) for p, q in
                           zip(nodes[:-1], nodes[1:], strict=True)] + [nodes[-1:]])
    dev_poly = np.abs(np.hypot(*poly.T) - R).max()
    dev_fine = np.abs(np.hypot(*fine[4:-4].T) - R).max()  # away from the free spline ends
    assert dev_poly == pytest.approx(R * (1 - np.cos((a[1] - a[0]) / 2)), rel=1e-6)
    assert dev_fine < dev_poly / 10
    np.testing.assert_array_equal(smooth_polyline(nodes, 1), nodes)
    np.testing.assert_array_equal(smooth_polyline(nodes[:2], 4), nodes[:2])


def _scene(**kw):
    return sy.render_frames(sy.demo_shapes(), 0.002 + np.arange(4) / 200.0,
                            width_px=240, look="backlit", smooth=4, seed=5, **kw)


def test_compiled_distance_field_equals_the_numpy_reference(monkeypatch):
    """The numba kernels do the reference's arithmetic: the frames are the same to the bit
    (noise off: a float32 rounding difference would otherwise hide in the noise)."""
    kw = dict(noise=0.0, rotation_deg=4.0, perspective=0.03)
    monkeypatch.setattr(sy, "USE_COMPILED", False)
    _, ref = _scene(**kw)
    monkeypatch.setattr(sy, "USE_COMPILED", True)
    _, got = _scene(**kw)
    assert got.dtype == ref.dtype and got.shape == ref.shape
    assert np.array_equal(got, ref)
    assert (ref < 200).sum() > 500  # films and pins were drawn (not a blank comparison)


def test_homography_option_reproduces_the_camera_pose():
    """A camera given as its homography renders exactly what the pose options render."""
    truth, a = _scene(rotation_deg=-3.0, perspective=0.02)
    H = np.array(truth.attrs["homography_d1_to_px"])
    truth2, b = _scene(homography=H, px_per_d1=truth.attrs["px_per_d1"])
    assert np.array_equal(a, b)
    np.testing.assert_allclose(truth2["l1_px"], truth["l1_px"], rtol=0, atol=1e-9)
    with pytest.raises(ValueError, match="homography"):
        _scene(homography=np.ones((2, 2)))
    # without px_per_d1 the scale defaults to the map's local one at the device centre
    truth3, _ = _scene(homography=H)
    assert truth3.attrs["px_per_d1"] == pytest.approx(truth.attrs["px_per_d1"], rel=0.03)


def test_background_image_replaces_the_random_field():
    h, w = 180, 240
    yy, xx = np.mgrid[0:h, 0:w]
    bg = (0.3 + 0.4 * xx / w).astype(np.float32)
    _, f = _scene(background_image=bg, noise=0.0, vignette=0.0)
    # far from films and pins (the frame's corners) the pixels are the given background
    for sl in ((slice(0, 6), slice(0, 6)), (slice(h - 6, h), slice(w - 6, w))):
        np.testing.assert_allclose(f[0][sl] / 255.0, bg[sl], atol=0.5 / 255 + 1e-6)
    with pytest.raises(ValueError, match="background_image"):
        _scene(background_image=np.zeros((10, 10)))


def test_smooth_polyline_samples_each_segment_like_linspace():
    """The vectorised sampling is numpy's linspace(a, b, factor, endpoint=False) per segment,
    to the bit (the bundled videos were drawn with the per-segment loop)."""
    from scipy.interpolate import CubicSpline

    t = np.linspace(0, 2, 23)
    p = np.c_[np.cos(t), np.sin(t)] * 3.7
    s = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(p, axis=0).T))])
    for f in (2, 4, 7):
        fine = np.concatenate([np.linspace(a, b, f, endpoint=False)
                               for a, b in zip(s[:-1], s[1:], strict=True)] + [s[-1:]])
        ref = CubicSpline(s, p, axis=0)(fine)
        ref[0], ref[-1] = p[0], p[-1]
        assert np.array_equal(sy.smooth_polyline(p, f), ref)
