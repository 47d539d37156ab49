"""pipeline.closure: the pieces of the closure test (SYNTHETIC replicas of a run).

The end-to-end closure (replicas rendered, extracted and fitted) runs in
test_table1_cli.py::test_table1_from_video_with_closure with an analytic stand-in for the
simulator; its figures on the bundled examples are in docs/table1.md.
"""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest

from pipeline import closure as cl
from pipeline import synthetic as sy


def _fit_result(values: dict, derived: dict, inputs=None):
    from pipeline.fit import FitResult

    v = pd.DataFrame({"value": [a for a, _ in values.values()],
                      "stderr": [b for _, b in values.values()]}, index=list(values))
    v["rel_stderr"] = v["stderr"] / v["value"]
    v["vary"], v["determination"] = True, "good"
    d = pd.DataFrame({"value": [a for a, _ in derived.values()],
                      "stderr": [b for _, b in derived.values()], "unit": "x"},
                     index=list(derived))
    return FitResult(model="vfst", method="joint", values=v, derived=d, correl=None,
                     success=True, message="ok", chisqr=1.0, redchi=1.0, aic=0.0, bic=0.0,
                     ndata=10, nvarys=4, nfev=1, data=None, curve=None, ci=None, region=None,
                     inputs=dict(inputs or {"w": 1.7}), notes=())


def test_sys_err_is_offset_plus_scatter_beyond_the_statistical_error():
    c = cl.Closure(True, "m", bias={"a": 0.3, "b": -0.4, "c": float("nan")},
                   settings={"spread": {"a": 0.5, "b": 0.1}, "n_replicas_analysed": 4})
    # a: scatter 0.5 above stderr 0.2 -> sqrt(0.3^2 + 0.5^2 - 0.2^2)
    assert c.sys_err("a", 0.2) == pytest.approx(math.sqrt(0.09 + 0.25 - 0.04))
    # so the combined error is sqrt(max(stderr, scatter)^2 + offset^2)
    assert math.hypot(0.2, c.sys_err("a", 0.2)) == pytest.approx(math.hypot(0.5, 0.3))
    # b: scatter below the stderr adds nothing beyond the offset
    assert c.sys_err("b", 0.2) == pytest.approx(0.4)
    assert math.isnan(c.sys_err("c", 0.1)) and math.isnan(c.sys_err("missing", 0.1))


def test_with_systematics_adds_columns_params_json_and_report():
    from pipeline.report import build_markdown

    res = _fit_result({"T_lambda_s": (0.1, 0.001), "mu_hat": (1.0, 0.01)},
                      {"lambda": (2.0, 0.02), "E": (0.05, 0.0001)})
    c = cl.Closure(True, "closure test on 4 SYNTHETIC replica(s)",
                   bias={"lambda": 0.05, "E": -0.0003, "mu_hat": 0.0},
                   truth={"lambda": 2.0, "E": 0.05, "mu_hat": 1.0},
                   settings={"spread": {"lambda": 0.01, "E": 0.0002, "mu_hat": 0.02},
                             "n_replicas_analysed": 4})
    from dataclasses import replace

    from pipeline.fit import STAT_ONLY_NOTE_START

    res = replace(res, notes=(STAT_ONLY_NOTE_START + " (and so on)", "other note"))
    out = cl.with_systematics(res, c)
    # the "statistical only" note goes, the others stay; mu_hat's 1 % stderr became 2 %
    assert not any(n.startswith(STAT_ONLY_NOTE_START) for n in out.notes)
    assert "other note" in out.notes
    assert out.values.loc["mu_hat", "determination"] == "good"
    c10 = replace(c, settings={"spread": {"mu_hat": 0.1}, "n_replicas_analysed": 4})
    assert cl.with_systematics(res, c10).values.loc["mu_hat", "determination"] == "fair"
    d = out.derived
    assert d.loc["lambda", "sys_err"] == pytest.approx(0.05)
    assert d.loc["E", "sys_err"] == pytest.approx(math.sqrt(0.0003 ** 2 + 0.0002 ** 2 - 1e-8))
    assert d.loc["lambda", "total_err"] == pytest.approx(math.hypot(0.02, 0.05))
    assert out.values.loc["mu_hat", "total_err"] == pytest.approx(0.02)  # scatter dominates
    assert math.isnan(out.values.loc["T_lambda_s", "sys_err"])  # no replica value: unknown
    pj = out.to_params_json()
    assert pj["lambda"]["total_err"] == pytest.approx(math.hypot(0.02, 0.05))
    assert pj["lambda"]["stderr"] == pytest.approx(0.02)  # lmfit's, unchanged
    assert pj["inputs"]["systematics"]["success"] is True
    assert any("closure test" in n for n in out.notes)
    md = build_markdown(out, title="t", figures={})
    assert "sys_err" in md and "replicas' mean offset" in md
    # a failed closure: NaN columns and a note that the errors are statistical
    bad = cl.with_systematics(res, cl.Closure(False, "no closure test: CSV input"))
    assert any(n.startswith(STAT_ONLY_NOTE_START) for n in bad.notes)  # still statistical
    assert bad.derived["sys_err"].isna().all()
    assert bad.derived["total_err"].isna().all()  # unknown, not silently statistical
    assert any("statistical" in n for n in bad.notes)
    assert "not available" in build_markdown(bad, title="t", figures={})


def test_device_to_px_puts_the_model_pins_on_the_calibrated_pins():
    from pipeline.calibrate import calibration_from_pins
    from simulator import Geometry

    pins_px = np.array([[60.0, 300.0], [70.0, 110.0], [420.0, 318.0], [428.0, 126.0]])
    cal = calibration_from_pins(pins_px, 0.04, mode="homography", image_shape=(400, 500))
    geom = Geometry.symmetric(cal.w)
    H = cl._device_to_px(cal, np.asarray(geom.pins, float), 0.04)
    got = sy.apply_homography(H, np.asarray(geom.pins, float))
    np.testing.assert_allclose(got, cal.pins_px, atol=1e-6)


def test_pixel_noise_measures_the_noise_not_the_scene():
    rng = np.random.default_rng(1)
    h, w = 300, 400
    yy, xx = np.mgrid[0:h, 0:w]
    base = 100 + 60 * np.sin(xx / 90.0) * np.cos(yy / 70.0)
    base[:, 200:203] -= 60  # a film
    for sigma in (1.5, 4.0):
        f = base + rng.normal(0, sigma, base.shape)
        assert cl.pixel_noise(f) == pytest.approx(sigma, rel=0.06)


def test_background_field_removes_films_and_keeps_the_background():
    h, w = 180, 240
    yy, xx = np.mgrid[0:h, 0:w]
    bg = (0.35 + 0.3 * xx / w + 0.1 * np.sin(yy / 40.0)).astype(np.float32)
    truth, frames = sy.render_frames(sy.demo_shapes(), [0.05], fps=100.0, width_px=w,
                                     look="backlit",
                                     background_image=bg, noise=0.0, vignette=0.0)
    got = cl.background_field(frames[0], 2.5)
    pins = np.array(truth.attrs["pins_px"])
    far = np.min(np.hypot(xx[..., None] - pins[:, 0], yy[..., None] - pins[:, 1]), -1) > 15
    inner = (xx > 10) & (xx < w - 10) & (yy > 10) & (yy < h - 10) & far
    assert np.max(np.abs(got - bg)[inner]) < 0.03  # films (0.55 deep) gone
    assert np.median(np.abs(got - bg)[inner]) < 0.005


def test_frame_times_from_the_fitted_table_and_the_t1():
    fps, t1 = 100.0, 12
    t = 0.004 + np.arange(50) / fps  # post-T1 rows only, as the fitted table holds
    tab = pd.DataFrame({"t_s": t, "l1_m": 1.0})
    times, n_pre, first = cl._frame_times(tab, fps, t0=0.002, video_first=0, t1_frame=t1)
    assert first == t1 and n_pre == t1
    np.testing.assert_allclose(times, t - 0.002)
    # a fitted T1 later than the first row: that row is before the T1 in the replica
    times, n_pre, first = cl._frame_times(tab, fps, t0=0.006, video_first=0, t1_frame=t1)
    assert first == t1 + 1 and times[0] == pytest.approx(0.008)
    # long pre-T1 footage is shortened
    tab2 = pd.DataFrame({"frame": np.arange(500, 550), "t_s": t, "l1_m": 1.0})
    _, n_pre, first = cl._frame_times(tab2, fps, 0.0, video_first=0)
    assert first == 500 and n_pre == cl.MAX_PRE_FRAMES


def test_video_codec_follows_the_input(tmp_path):
    shapes, times = sy.demo_shapes(), 0.002 + np.arange(3) / 100.0
    for codec, name in (("MJPG", "a.avi"), ("mp4v", "b.mp4")):
        sy.render_experiment(shapes, times, path=tmp_path / name, codec=codec, width_px=96)
        assert cl.video_codec(tmp_path / name) == codec
    sy.render_experiment(shapes, times, path=tmp_path / "frames", codec="png-folder",
                         width_px=96)
    assert cl.video_codec(tmp_path / "frames") == "png-folder"


def test_match_look_recovers_a_known_look(tmp_path):
    """Width, contrast and noise of a replica are adjusted until stage one measures on it what
    it measures on the run: on a run drawn with a known look, the drawn values come back."""
    from pipeline.calibrate import calibration_from_pins

    shapes, times = sy.demo_shapes(), 0.5 + np.arange(3) / 100.0
    true = dict(film_width_px=3.0, noise=0.02)
    truth = sy.render_experiment(shapes, times, path=tmp_path / "run", codec="png-folder",
                                 width_px=320, look="backlit", vignette=0.0, seed=4, **true)
    r_px = sy.LOOKS["backlit"].pin_radius_d1 * truth.attrs["px_per_d1"]
    cal = calibration_from_pins(np.array(truth.attrs["pins_px"]), 0.04, pin_radius_px=r_px,
                                image_shape=(truth.attrs["height_px"], truth.attrs["width_px"]))
    frames = cl._read_last(tmp_path / "run", 100.0, 3)
    target = cl._measure_frames(frames, cal)
    bg, pin = cl._grey_levels(frames[-1], cal)
    H = np.array(truth.attrs["homography_d1_to_px"])

    def render(look, path, codec):
        sy.render_experiment(shapes, times, path=path, codec=codec, look=look, seed=9,
                             width_px=320, homography=H, px_per_d1=truth.attrs["px_per_d1"])
        return cl._read_last(path, 100.0, 3)

    look, hist = cl._match_look(target, bg, pin, 0.05, render, cal, tmp_path, "png-folder")
    assert look.dark_films
    assert look.film_width_px == pytest.approx(3.0, abs=0.3)
    assert look.film_level == pytest.approx(sy.LOOKS["backlit"].film_level, rel=0.1)
    assert look.noise == pytest.approx(0.02, rel=0.25)
    assert 1 <= len(hist) <= cl.MATCH_ROUNDS


def test_closure_refuses_what_it_cannot_replicate(tmp_path):
    res = _fit_result({"T_lambda_s": (0.1, 0.001)}, {"lambda": (2.0, 0.02)})
    c = cl.closure_test(res, pd.DataFrame({"t_s": [0.1]}), {"fps": 100.0}, source=tmp_path,
                        fit_options={}, workdir=tmp_path / "w")
    assert not c.success and "CSV" in c.message
    from dataclasses import replace

    c = cl.closure_test(replace(res, model="ds"), None, {}, source=tmp_path, fit_options={},
                        workdir=tmp_path / "w")
    assert not c.success and "ds" in c.message
    c = cl.closure_test(replace(res, success=False), None, {}, source=tmp_path,
                        fit_options={}, workdir=tmp_path / "w")
    assert not c.success and "did not succeed" in c.message


def test_16_bit_frames_are_measured_on_the_replicas_8_bit_scale():
    f8 = (np.arange(64, dtype=np.uint8).reshape(8, 8) * 3).astype(np.uint8)
    f16 = f8.astype(np.uint16) * 257  # the same picture in 16 bits
    np.testing.assert_array_equal(cl._as_u8(f16), f8)
    assert cl._as_u8(f8) is f8
    g = cl._as_u8(f8.astype(float) / 1000.0)  # float frames: their maximum is full scale
    assert g.dtype == np.uint8 and g.max() == 255 and np.all(np.diff(g.ravel()) >= 0)
