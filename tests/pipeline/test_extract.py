"""Batch extraction on SYNTHETIC videos with exact truth, and its bad-input paths."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pandas as pd
import pytest

from pipeline import synthetic as sy
from pipeline.calibrate import calibrate_frame, calibration_from_scale
from pipeline.detect import estimate_appearance
from pipeline.errors import InputError
from pipeline.extract import extract
from pipeline.l1table import L1_COLUMNS, read_l1_csv

FPS = 500.0


def _write_mjpg(path, frames, fps: float = FPS):
    """Grey frames -> an MJPG file (as a lab's camera software would write them)."""
    import cv2

    vw = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), fps,
                         (frames.shape[2], frames.shape[1]), True)
    for f in frames:
        vw.write(cv2.cvtColor(f, cv2.COLOR_GRAY2BGR))
    vw.release()
    return path


@pytest.fixture(scope="module")
def video(tmp_path_factory):
    d = tmp_path_factory.mktemp("vid")
    t = (np.arange(30) + 0.4) / FPS
    path = d / "synthetic_demo.avi"
    truth = sy.render_experiment(sy.demo_shapes(tau_s=0.02), t, path=path, fps=FPS,
                                 pre_t1_s=8 / FPS, width_px=360, rotation_deg=2.0, seed=2)
    return path, truth


def test_accuracy_t1_and_schema(video):
    path, truth = video
    res = extract(path)
    tab = res.table
    assert list(tab.columns) == list(L1_COLUMNS)
    assert len(tab) == len(truth) and np.array_equal(tab.frame, truth.frame)
    t1_true = int(truth.attrs["t1_frame"])
    assert abs(res.t1.frame - t1_true) <= 1
    assert abs(res.t1.time_frames - truth.attrs["t1_time_s"] * FPS) <= 1.0
    post = truth.phase.to_numpy() == "post_t1"
    e = tab.l1_px.to_numpy()[post] - truth.l1_px.to_numpy()[post]
    assert np.all(np.isfinite(e))
    assert np.sqrt(np.mean(e ** 2)) < 0.3 and np.max(np.abs(e)) < 1.5
    em = tab.l1_m.to_numpy()[post] - truth.l1_m.to_numpy()[post]
    assert np.sqrt(np.mean(em ** 2)) < 0.005 * truth.l1_m.iloc[-1]
    # vertex positions in the device frame (m)
    for c in ("xl_m", "xr_m", "yl_m", "yr_m"):
        assert np.nanmax(np.abs(tab[c].to_numpy()[post] - truth[c].to_numpy()[post])) < 1e-4
    assert tab.ok.to_numpy()[post].all() and not tab.ok.to_numpy()[~post].any()
    assert all("pre_t1" in f for f in tab["flags"].to_numpy()[~post])
    np.testing.assert_allclose(np.diff(tab.t_s), 1 / FPS)
    assert res.meta["w"] == pytest.approx(math.sqrt(3), rel=2e-3)
    assert res.meta["synthetic"] is True


def test_write_read_roundtrip_and_sidecar(video, tmp_path):
    path, _ = video
    res = extract(path, t1_frame=8)
    assert res.t1.method == "manual" and res.table.t_s.iloc[8] == 0.0
    csv, js = res.write(tmp_path / "out" / "l1.csv")
    df, meta = read_l1_csv(csv)
    pd.testing.assert_frame_equal(df[["frame", "ok", "flags"]], res.table[["frame", "ok",
                                                                          "flags"]])
    np.testing.assert_allclose(df.l1_m, res.table.l1_m, rtol=1e-8)
    for k in ("px_per_m", "d1_m", "d2_m", "w", "fps", "t1_frame", "t1_time_s", "source",
              "n_frames", "foamt1_version"):
        assert k in meta
    assert meta["t1_frame"] == 8 and meta["fps"] == FPS


def test_frames_without_films_are_nan_rows(tmp_path):
    t = (np.arange(12) + 0.5) / FPS
    truth, fr = sy.render_frames(sy.demo_shapes(tau_s=0.02), t, fps=FPS, width_px=320)
    fr = fr.copy()
    fr[6] = np.median(fr[6])  # a frame with nothing in it (film burst, flash)
    res = extract(fr, fps=FPS)
    row = res.table.iloc[6]
    assert not row.ok and math.isnan(row.l1_m) and "no_films" in row["flags"]
    others = res.table.drop(index=6)
    assert others.ok.all()
    e = others.l1_px.to_numpy() - truth.l1_px.drop(index=6).to_numpy()
    assert np.max(np.abs(e)) < 1.0


def test_truncated_video_extracts_what_is_readable(video, tmp_path):
    path, truth = video
    data = path.read_bytes()
    cut = tmp_path / "cut.avi"
    cut.write_bytes(data[: int(len(data) * 0.7)])
    res = extract(cut, calibration=None)
    assert res.stopped_at is not None and 0 < res.stopped_at < len(truth)
    assert len(res.table) == res.stopped_at
    assert f"stopped at frame {res.stopped_at}" in res.message
    assert res.meta["stopped_at"] == res.stopped_at
    # the last frame read may be decoded in part (H32: 2.3 px off): not used
    last = res.table.iloc[-1]
    assert "before_stop" in last["flags"] and not last["ok"]
    # the calibration came from the last readable frames: lengths still right
    n = len(res.table)
    post = truth.phase.to_numpy()[:n] == "post_t1"
    e = res.table.l1_px.to_numpy()[post] - truth.l1_px.to_numpy()[:n][post]
    assert np.sqrt(np.mean(e ** 2)) < 0.3
    assert res.meta["w"] == pytest.approx(math.sqrt(3), rel=2e-3)


def test_bad_inputs(tmp_path):
    with pytest.raises(InputError, match="no such file"):
        extract(tmp_path / "missing.avi")
    (tmp_path / "x.avi").write_bytes(b"\x00" * 1000)
    with pytest.raises(InputError, match="video"):
        extract(tmp_path / "x.avi")
    fr = np.full((5, 120, 160), 128, np.uint8)
    with pytest.raises(InputError, match="frame rate"):
        extract(fr)
    with pytest.raises(InputError, match="--scale"):
        extract(fr, fps=100.0)
    with pytest.raises(InputError, match="no film network found"):
        extract(fr, calibration_from_scale(1000.0), fps=100.0)


def test_video_starting_long_after_t1_asks_for_t1_frame():
    t = 0.05 + np.arange(8) / FPS
    _, fr = sy.render_frames(sy.demo_shapes(tau_s=0.02), t, fps=FPS, width_px=320)
    with pytest.raises(InputError, match="--t1-frame"):
        extract(fr, fps=FPS)
    res = extract(fr, fps=FPS, t1_frame=0)
    assert res.table.ok.all()


def test_relaxation_within_a_frame_gives_no_wrong_ok_row(tmp_path):
    """The new film grows to its plateau within ~1 frame (tau = 0.7 frame), MJPG. The frame
    after the first post-T1 one used to get a search band widened by the pre -> post "vertex
    motion" (two different pairs of points), accepted a vertex 24 px from the prediction and
    gave an ok row 82 px short (found by the session-6 audit). The band now gets no motion term
    across the T1, and a frame whose fits leave l1 uncertain by > 1 px is not ok."""
    t = (np.arange(150) + 0.37) / FPS
    truth, fr = sy.render_frames(sy.demo_shapes(tau_s=0.0014, bow=0.08), t, fps=FPS,
                                 pre_t1_s=10 / FPS, seed=7)
    path = _write_mjpg(tmp_path / "fast_relaxation_synthetic.avi", fr)
    res = extract(path, keep_detections=False)
    m = res.table.merge(truth[["frame", "l1_px"]], on="frame", suffixes=("", "_true"))
    ok = m[m["ok"]]
    assert len(ok) >= 145
    assert np.max(np.abs(ok["l1_px"] - ok["l1_px_true"])) < 0.5


@pytest.fixture(scope="module")
def moving_rod_frames():
    """10 pre-T1 frames with the sliding pins pushed, then 40 post-T1 frames (SYNTHETIC)."""
    t = (np.arange(40) + 0.37) / FPS
    truth, fr = sy.render_frames(sy.demo_shapes(tau_s=0.02, bow=0.08), t, fps=FPS,
                                 pre_t1_s=10 / FPS, width_px=400, seed=3)
    return truth, fr


@pytest.mark.parametrize("spoil", ["black", "occluded"])
def test_unusable_last_frame_calibrates_from_an_earlier_one(moving_rod_frames, spoil):
    """No pins in the last frame: the pins come from a frame shortly before it, not from frame
    0 (where the sliding pins have not been pushed yet: w was 8.7 % off, silently, and their
    motion went unflagged)."""
    truth, fr = moving_rod_frames
    fr = fr.copy()
    if spoil == "black":
        fr[-1] = 0
    else:  # a hand over the sliding pins
        fr[-1, :, fr.shape[2] // 2:] = fr[-1].min()
    res = extract(fr, fps=FPS)
    assert res.calibration.w == pytest.approx(math.sqrt(3.0), rel=1e-3)
    assert res.meta["warnings"] == []
    pre = res.table["frame"] < 10
    assert res.table.loc[pre, "flags"].str.contains("pins_moved").sum() >= 8
    assert res.table.loc[~pre, "ok"].sum() >= 38


def test_pins_found_only_in_frame_0_is_a_warning(moving_rod_frames):
    truth, fr = moving_rod_frames
    cal = extract(fr, fps=FPS).calibration
    fr = fr.copy()
    r = int(2.5 * cal.pin_radius_px)
    for x, y in cal.pins_px[2:].round().astype(int):  # sliding pins painted over after frame 0
        fr[1:, y - r:y + r, x - r:x + r] = np.median(fr[-1])
    res = extract(fr, fps=FPS)
    assert any("frame 0 only" in w for w in res.meta["warnings"])
    assert "WARNING" in res.message


def test_sliding_pins_resting_away_from_the_last_frame_recalibrate(moving_rod_frames):
    """The last frame smeared (the camera shaken while stopping): its sliding pins come out a
    few tenths of a pixel off, so they never "settle" and every frame was flagged pins_moved
    (no row ok). Now the place where they rest in most post-T1 frames is found, the video
    calibrated there (with a warning) and detected again."""
    import cv2

    truth, fr = moving_rod_frames
    fr = fr.copy()
    k = np.full((1, 25), 1 / 25, np.float32)
    fr[-1] = cv2.filter2D(fr[-1], -1, k)
    res = extract(fr, fps=FPS)
    assert res.calibration.w == pytest.approx(math.sqrt(3.0), rel=1e-3)
    post = res.table["frame"] >= 10
    assert res.table.loc[post, "ok"].mean() > 0.9
    assert any("rest" in w for w in res.meta["warnings"])


def test_rod_moved_again_at_the_end_is_tracked_and_flagged(moving_rod_frames):
    """The next run starts: the sliding pins move back (0.08 d1) over the last 15 frames. The
    video is calibrated where they rested during the relaxation, and the settled pins are
    looked at again every few frames, so the end frames are flagged pins_moved (they were
    not: a settled pin was never checked again)."""
    truth, fr = moving_rod_frames
    H = np.array(truth.attrs["homography_d1_to_px"])
    w0 = math.sqrt(3.0)
    end = []
    for k in range(15):
        w = w0 - 0.08 * min(1.0, (k + 1) / 4)
        sh = sy.demo_shapes(w=w, tau_s=0.02, bow=0.08)
        pins = np.array([[-w0 / 2, -0.5], [-w0 / 2, 0.5], [-w0 / 2 + w, -0.5],
                         [-w0 / 2 + w, 0.5]])
        _, f = sy.render_frames(lambda t, sh=sh, dx=(w - w0) / 2: [p + [dx, 0.0]
                                                                   for p in sh(t)],
                                [5.0], fps=FPS, width_px=400, seed=30 + k, homography=H,
                                pins=pins)
        end.append(f)
    video = np.concatenate([fr, *end])
    res = extract(video, fps=FPS)
    assert res.calibration.w == pytest.approx(w0, rel=1e-3)
    flagged = res.table["flags"].str.contains("pins_moved").to_numpy()
    assert flagged[-15:].sum() >= 5
    assert res.table["ok"].to_numpy()[10:-15].all()


@pytest.mark.parametrize("amp", [1.0, 2.0])
def test_camera_shake_is_not_a_moving_rod(moving_rod_frames, amp):
    """Every frame shifted by up to ``amp`` px (a shaking camera): the sliding pins are off
    their calibrated place in most frames, but so are the fixed pins. Judged relative to the
    fixed pins the rod is at rest, and the rows stay ok (session-6 audit, re-run in session 11:
    24 % and 3 % of the rows were left ok, all accurate, for 1 and 2 px)."""
    import cv2

    truth, fr = moving_rod_frames
    rng = np.random.default_rng(3)
    shaken = fr.copy()
    for i in range(len(fr)):
        M = np.float32([[1, 0, rng.uniform(-amp, amp)], [0, 1, rng.uniform(-amp, amp)]])
        shaken[i] = cv2.warpAffine(fr[i], M, fr.shape[2:0:-1], flags=cv2.INTER_CUBIC,
                                   borderMode=cv2.BORDER_REFLECT)
    res = extract(shaken, fps=FPS)
    post = (truth.phase == "post_t1").to_numpy()
    tab = res.table
    assert tab["ok"].to_numpy()[post].mean() >= 0.97
    assert not any("pins_moved" in f for f in tab["flags"].to_numpy()[post][5:])
    e = tab.l1_px.to_numpy()[post] - truth.l1_px.to_numpy()[post]
    assert np.sqrt(np.nanmean(e ** 2)) < 0.3 and np.nanmax(np.abs(e)) < 1.5
    assert res.meta["w"] == pytest.approx(math.sqrt(3), rel=2e-3)
    # said, with what it does and does not affect
    note = [w for w in res.meta["warnings"] if w.startswith("the whole image moved")]
    assert len(note) == 1 and "lengths are unaffected" in note[0]
    assert "x*_m" in note[0] and "WARNING: the whole image moved" in res.message
    # a steady camera: no such warning
    assert not any("image moved" in w for w in extract(fr, fps=FPS).meta["warnings"])


def test_pins_cut_by_the_image_border_are_refused(moving_rod_frames):
    """Half-discs at the border were taken as pins: scale 1.3 % off, w 1.71, no row ok and no
    word why. Now a clear error naming the way out (--scale / --calibration)."""
    truth, fr = moving_rod_frames
    cal = extract(fr, fps=FPS).calibration
    y_top = int(round(cal.pins_px[:, 1].min() - 0.4 * cal.pin_radius_px))
    with pytest.raises(InputError, match="cut by the image border") as e:
        extract(np.ascontiguousarray(fr[:, y_top:, :]), fps=FPS)
    assert "--scale" in str(e.value)


def test_float_frames_in_0_to_1_and_frames_without_films(moving_rod_frames):
    """Float frames in 0..1 (skimage, matplotlib) are grey levels / 255: they were read as
    nearly black ("no T1 found ... give --t1-frame", misleading); frames where no film network
    is seen at all now say so, with the pins used."""
    truth, fr = moving_rod_frames
    ref = extract(fr, fps=FPS).table
    got = extract(fr.astype(np.float64) / 255.0, fps=FPS).table
    assert got["ok"].sum() == ref["ok"].sum()
    assert np.nanmax(np.abs(got["l1_px"] - ref["l1_px"])) < 0.05
    blank = np.full_like(fr, int(np.median(fr[-1])))
    cal = extract(fr, fps=FPS).calibration
    with pytest.raises(InputError, match="no film network found in any of the"):
        extract(blank, calibration=cal, fps=FPS)


def test_faint_films_get_a_warning(moving_rod_frames, tmp_path):
    """Films at 5 % contrast (MJPG, as in the audit): l1 is still measured, but its errors
    exceed the target (0.33 px RMS in the audit): the message and sidecar warn; a normal video
    has no warning."""
    t = (np.arange(30) + 0.37) / FPS
    look = dataclasses.replace(sy.LOOKS["backlit"], film_level=0.05, noise=0.01)
    _, fr = sy.render_frames(sy.demo_shapes(tau_s=0.06, bow=0.08), t, fps=FPS,
                             pre_t1_s=10 / FPS, seed=7, look=look)
    path = _write_mjpg(tmp_path / "faint_synthetic.avi", fr)
    res = extract(path, keep_detections=False)
    assert res.table["ok"].sum() >= 25
    assert any("above the image noise" in w for w in res.meta["warnings"])
    assert extract(moving_rod_frames[1], fps=FPS).meta["warnings"] == []


def test_small_pins_fast_rod_are_refound():
    """Sliding pins moving more than their radius per frame before the T1 (small pins, fast
    rod): they are found again, the post-T1 frames are all measured."""
    from dataclasses import replace

    look = replace(sy.LOOKS["backlit"], pin_radius_d1=0.025)
    t = (np.arange(12) + 0.5) / 300.0
    truth, fr = sy.render_frames(sy.demo_shapes(tau_s=0.05), t, fps=300.0, width_px=480,
                                 pre_t1_s=5 / 300.0, look=look)
    res = extract(fr, fps=300.0)
    post = truth.phase.to_numpy() == "post_t1"
    assert res.table.ok.to_numpy()[post].all()
    assert "pins_moved" in res.table["flags"].iloc[1]
    e = res.table.l1_px.to_numpy()[post] - truth.l1_px.to_numpy()[post]
    assert np.max(np.abs(e)) < 0.5


@pytest.mark.parametrize("look", ["backlit", "reflected"])
def test_pins_moved_flags_follow_the_moving_pins(look, tmp_path):
    """The frames flagged ``pins_moved`` are exactly those in which the sliding pins are not
    yet at their final place (the truth's ``pins_moving``), in both lights. (A re-centring
    that finds no disc at the final place — e.g. a flat, compressed background — used to
    count as "settled" there: on this reflected-light video the pins were never tracked.)"""
    t = (np.arange(24) + 0.4) / FPS
    path = tmp_path / f"synthetic_{look}.avi"
    truth = sy.render_experiment(sy.demo_shapes(tau_s=0.06, bow=0.08), t, path=path, fps=FPS,
                                 codec="MJPG", pre_t1_s=10 / FPS, seed=7, look=look)
    res = extract(path)
    moved = res.table["flags"].str.contains("pins_moved").to_numpy()
    assert truth.pins_moving.to_numpy().sum() == 10
    assert np.array_equal(moved, truth.pins_moving.to_numpy())


def test_pins_moved_flags_with_fixed_pins_larger_than_the_sliding_ones():
    """Pins of two sizes (the fixed pair 1.8x the sliding pair, painted over a SYNTHETIC
    render): the calibration's radius is their mean, and the sliding pins still count as
    settled once they stop (a radius test against the mean flagged every frame pins_moved,
    none usable)."""
    t = (np.arange(24) + 0.4) / FPS
    truth, fr = sy.render_frames(sy.demo_shapes(tau_s=0.06, bow=0.08), t, fps=FPS,
                                 pre_t1_s=10 / FPS, seed=7, look="backlit", width_px=640)
    P = np.array(truth.attrs["pins_px"])
    r = truth.attrs["look"]["pin_radius_d1"] * truth.attrs["px_per_d1"]
    fr = fr.astype(float)
    yy, xx = np.mgrid[0:fr.shape[1], 0:fr.shape[2]]
    for k in (0, 1):
        m = np.clip(1.8 * r + 0.5 - np.hypot(xx - P[k, 0], yy - P[k, 1]), 0, 1)
        fr = fr * (1 - m) + fr[0, int(P[k, 1]), int(P[k, 0])] * m
    res = extract(fr.astype(np.uint8), fps=FPS)
    moved = res.table["flags"].str.contains("pins_moved").to_numpy()
    assert res.calibration.pin_radius_px > 1.3 * r
    assert np.array_equal(moved, truth.pins_moving.to_numpy())
    assert int(res.table["ok"].sum()) == int((truth.phase == "post_t1").sum())


def test_pins_settled_needs_a_disc_at_the_place():
    """:func:`pins_settled` is True for pins at their place, False where they have moved
    away, and False on a blank frame (no disc found is not "settled")."""
    from pipeline.calibrate import detect_pins, pins_settled

    t = np.array([0.5, 12.5]) / FPS
    _, fr = sy.render_frames(sy.demo_shapes(tau_s=0.02), t, fps=FPS, width_px=400,
                             pre_t1_s=12 / FPS)
    P0, r = detect_pins(fr[0])
    P1, _ = detect_pins(fr[-1])
    assert np.max(np.linalg.norm(P1 - P0, axis=1)) > 2 * r  # the rod has moved
    assert pins_settled(fr[-1], P1, r) and pins_settled(fr[0], P0, r)
    assert not pins_settled(fr[0], P1, r)
    assert not pins_settled(np.full_like(fr[0], 128), P1, r)


def test_opencv_threads_do_not_change_the_result_and_are_restored(video):
    """Single-threaded OpenCV (the default during extraction) gives exactly the table of the
    multi-threaded one, and the caller's OpenCV setting is restored."""
    import cv2

    path, _ = video
    n0 = cv2.getNumThreads()
    try:
        cv2.setNumThreads(2)
        a = extract(path, keep_detections=False).table
        assert cv2.getNumThreads() == 2
        b = extract(path, keep_detections=False, opencv_threads=None).table
        c = extract(path, keep_detections=False, opencv_threads=3).table
        assert cv2.getNumThreads() == 2
    finally:
        cv2.setNumThreads(n0)
    pd.testing.assert_frame_equal(a, b)
    pd.testing.assert_frame_equal(a, c)


def early_post_t1_bias(table, truth) -> tuple[float, float]:
    """Mean signed l1 error (px) over the first 10 and the next 20 post-T1 frames."""
    m = table.merge(truth, on="frame", suffixes=("", "_t"))
    e = (m["l1_px"] - m["l1_px_t"]).to_numpy()[(m["phase"] == "post_t1").to_numpy()]
    return float(np.nanmean(e[:10])), float(np.nanmean(e[10:30]))


def test_no_early_bias_on_curved_fast_films():
    """Bundled SYNTHETIC VF+ST video (SDS, 1000 fps): right after the T1 the lateral films are
    strongly curved near their vertices and the new film is short. The vertex is extrapolated
    across the junction core; l1 must not be biased there (a bias, unlike noise, moves the
    fitted lambda): |mean signed error| < 0.05 px over the first 10 and the next 20 frames."""
    from pathlib import Path

    path = Path(__file__).resolve().parents[2] / "data" / "sds" / "sds_synthetic.avi"
    if not path.exists():
        pytest.skip("bundled example not present")
    res = extract(path, keep_detections=False)
    truth = pd.read_csv(str(path) + ".truth.csv")
    b10, b20 = early_post_t1_bias(res.table, truth)
    assert abs(b10) < 0.05 and abs(b20) < 0.05, (b10, b20)


def test_compiled_and_reference_tables_agree(video, monkeypatch):
    """A whole video with the compiled kernels and with the numpy reference: same rows, flags
    and T1; l1 equal to round-off amplified by the tracking (a discrete choice such as the
    polynomial degree may flip on a frame): within 0.02 px."""
    from pipeline import detect as de

    if not de._HAVE_NUMBA:
        pytest.skip("numba not installed: only the reference path exists")
    path, _ = video
    monkeypatch.setattr(de, "USE_COMPILED", True)
    a = extract(path, keep_detections=False)
    monkeypatch.setattr(de, "USE_COMPILED", False)
    b = extract(path, keep_detections=False)
    assert a.t1.frame == b.t1.frame
    assert list(a.table["flags"]) == list(b.table["flags"])
    np.testing.assert_array_equal(a.table["ok"], b.table["ok"])
    np.testing.assert_allclose(a.table["l1_px"], b.table["l1_px"], atol=0.02, equal_nan=True)


def test_decoding_thread_stops_when_extraction_fails(tmp_path):
    import threading

    # decoding starts before the calibration; a calibration error must not leave it running
    # (more frames than it decodes ahead, so that it would be waiting to hand them over)
    fr = np.full((600, 120, 160), 128, np.uint8)
    with pytest.raises(InputError, match="--scale") as exc:
        extract(fr, fps=100.0)
    # (the traceback, kept alive here, holds the extraction's frame and its frame iterator)
    assert exc.value is not None
    assert not any(t.name == "foamt1-decode" and t.is_alive() for t in threading.enumerate())


def test_no_thread_left_when_a_video_has_no_pins(tmp_path):
    """The last frame is read in a thread while the first frame's pins are measured: a video
    without pins fails with the usual message and leaves neither that thread nor the decoding
    thread running."""
    import threading

    import cv2

    p = tmp_path / "flat.avi"
    vw = cv2.VideoWriter(str(p), cv2.VideoWriter_fourcc(*"MJPG"), 50.0, (160, 120), True)
    for _ in range(40):
        vw.write(np.full((120, 160, 3), 128, np.uint8))
    vw.release()
    with pytest.raises(InputError, match="--scale"):
        extract(p)
    names = {"foamt1-decode", "foamt1-last-frame"}
    assert not any(t.name in names and t.is_alive() for t in threading.enumerate())


#: the tables of the bundled SYNTHETIC videos: sums over the rows, NaN rows skipped. Bit for
#: bit the same through the third to fifth throughput passes (commit 537caca on); changed in
#: session 5 by (1) the sliding pins tracked until they truly settle (before, a re-centring
#: that found no disc counted as settled: BLG at frame 3 of 60) and (2) the last frame's pins
#: followed from the first frame's (:func:`pipeline.calibrate.find_pins_again`, within
#: 1e-4 px of a fresh detection here): l1 by 1e-5 px on average per row (max 1e-3 px SDS,
#: 0.04 px in one BLG frame), T1 times by < 4e-10 s; in session 6 by the search band of the
#: second post-T1 frame without the meaningless pre -> post "motion" term (SDS: its frame 26
#: re-traced, 0.08 px; every later row by ~1e-4 px through the tracking chain); in session 8
#: the T1 instant by the old film's line instead of the interpolation (SDS frame 24.05 -> 24.47,
#: BLG 59.06 -> 59.65; truth 24.49 and 59.71), the rows unchanged.
#: Keyed by the first 16 hex digits of the video's sha256 (a re-rendered video is skipped).
_BUNDLED_TABLES = {
    "sds": ("020672f2e5ac44a6", dict(n=337, n_ok=312, t1_frame=25,
                                     t1_time_s=0.024470253226898244, l1=64818.99791861401,
                                     l1_f=12063570.478122225, xy=261455.8899837624,
                                     arc=64819.0007415314, err=7.634964549466707,
                                     old=476.7290095777818)),
    "blg": ("b27f82922e5a652a", dict(n=1454, n_ok=1394, t1_frame=60,
                                     t1_time_s=0.11930764186605655, l1=283805.6470718917,
                                     l1_f=226606019.21441725, xy=1165842.3860814967,
                                     arc=283805.73180559627, err=38.994259347213045,
                                     old=1147.247049998582)),
}


@pytest.mark.parametrize("name", sorted(_BUNDLED_TABLES))
def test_speed_work_leaves_the_bundled_tables_unchanged(name):
    """The downstream fits are sensitive to 0.01 px time-correlated changes of l1: the
    throughput work must not move any value (checked to 1e-6 px per row on average)."""
    import hashlib
    from pathlib import Path

    path = Path(__file__).resolve().parents[2] / "data" / name / f"{name}_synthetic.avi"
    sha, want = _BUNDLED_TABLES[name]
    if not path.exists() or hashlib.sha256(path.read_bytes()).hexdigest()[:16] != sha:
        pytest.skip(f"bundled {name} video absent or re-rendered since the reference")
    res = extract(path, keep_detections=False)
    t = res.table
    f = t["frame"].to_numpy()
    n = len(t)
    assert (n, int(t["ok"].sum()), res.t1.frame) == (want["n"], want["n_ok"],
                                                     want["t1_frame"])
    assert res.meta["t1_time_s"] == pytest.approx(want["t1_time_s"], abs=1e-12)
    got = dict(l1=np.nansum(t["l1_px"]), l1_f=np.nansum(t["l1_px"] * f),
               xy=np.nansum(t[["xl_px", "yl_px", "xr_px", "yr_px"]].to_numpy()),
               arc=np.nansum(t["l1_arc_px"]), err=np.nansum(t["l1_err_px"]),
               old=np.nansum(t["l_old_px"]))
    for k, v in got.items():
        scale = float(f.max()) if k == "l1_f" else 1.0
        assert abs(float(v) - want[k]) < 1e-6 * n * scale, (k, float(v), want[k])


def test_grey_from_the_luma_plane_or_bgr_gives_the_same_l1(tmp_path):
    """mp4v (studio-range luma, rescaled): the luma path and the BGR path are both recorded in
    the sidecar and measure the same l1 (both within the accuracy targets of the truth)."""
    t = (np.arange(40) + 0.4) / FPS
    path = tmp_path / "synthetic_demo.mp4"
    truth = sy.render_experiment(sy.demo_shapes(tau_s=0.02), t, path=path, fps=FPS,
                                 pre_t1_s=8 / FPS, width_px=320, codec="mp4v", seed=4)
    a = extract(path, keep_detections=False)
    b = extract(path, keep_detections=False, grey="bgr")
    assert a.meta["grey_source"].startswith("luma plane (limited range")
    assert b.meta["grey_source"].startswith("BGR")
    assert a.t1.frame == b.t1.frame
    ok = (a.table["ok"] & b.table["ok"]).to_numpy()
    assert ok.sum() >= 35
    d = (a.table["l1_px"] - b.table["l1_px"]).to_numpy()[ok]
    assert np.sqrt(np.mean(d ** 2)) < 0.1
    tr = truth.set_index("frame")["l1_px"]
    for res in (a, b):
        e = (res.table.set_index("frame")["l1_px"] - tr).dropna()
        assert np.sqrt(np.mean(e ** 2)) < 0.3 and np.abs(e).max() < 1.5
    with pytest.raises(ValueError, match="grey"):
        extract(path, grey="luma")


def test_16bit_grey_video_extracts_like_its_8bit_original(video, tmp_path, write_grey16):
    """The bundled-style SYNTHETIC video re-stored as 16-bit grey FFV1 (values x 257): read at
    16 bits, measured like the 8-bit original."""
    from pipeline.frames import open_frames

    path, _ = video
    with open_frames(path) as v:
        frames8 = [f for _, f in v.iter_frames()]
    p16 = tmp_path / "synthetic_demo16.mkv"
    write_grey16(p16, [f.astype(np.uint16) * 257 for f in frames8], fps=FPS)
    a = extract(path, keep_detections=False)
    b = extract(p16, fps=FPS, keep_detections=False)
    assert b.meta["grey_source"].startswith("16-bit")
    assert a.t1.frame == b.t1.frame
    ok = (a.table["ok"] & b.table["ok"]).to_numpy()
    assert ok.sum() >= 25
    d = (a.table["l1_px"] - b.table["l1_px"]).to_numpy()[ok]
    assert np.abs(d).max() < 0.02


@pytest.mark.parametrize("codec", ["MJPG", "mp4v"])
def test_compiled_tracked_pass_gives_the_general_path_s_table(tmp_path, monkeypatch, codec):
    """pipeline.tracked (the single narrow pass of a well-tracked frame, compiled) against
    the general code on every frame of a SYNTHETIC video with moving pins, a pre-T1 phase and
    the T1: same rows, flags, T1, vertices and l1 (to round-off), and the fast path actually
    taken for most frames."""
    from pipeline import detect as de
    from pipeline import tracked as tr

    if not de._HAVE_NUMBA:
        pytest.skip("numba not installed: only the reference path exists")
    t = (np.arange(60) + 0.4) / FPS
    path = tmp_path / f"synthetic_tracked.{'mp4' if codec == 'mp4v' else 'avi'}"
    sy.render_experiment(sy.demo_shapes(tau_s=0.03), t, path=path, fps=FPS,
                         pre_t1_s=12 / FPS, width_px=360, rotation_deg=-2.0, codec=codec,
                         seed=5)
    calls = []
    orig = tr.tracked_pass

    def counted(*args, **kw):
        out = orig(*args, **kw)
        calls.append(out is not None)
        return out

    monkeypatch.setattr(tr, "tracked_pass", counted)
    a = extract(path, keep_detections=True)
    monkeypatch.setattr(tr, "tracked_pass", lambda *args, **kw: None)
    b = extract(path, keep_detections=False)
    assert sum(calls) >= 0.8 * len(a.table)
    # detections built without the dataclass __init__ still carry every field
    names = {f.name for f in dataclasses.fields(de.Detection)}
    assert all(names <= set(d.__dict__) for d in a.detections)
    assert a.t1.frame == b.t1.frame and a.t1.time_frames == b.t1.time_frames
    assert list(a.table["flags"]) == list(b.table["flags"])
    cols = ["l1_px", "l1_arc_px", "l1_err_px", "xl_px", "yl_px", "xr_px", "yr_px",
            "l_old_px", "l1_m"]
    np.testing.assert_array_equal(a.table[cols].to_numpy(), b.table[cols].to_numpy())


def test_tracked_pass_lengths_are_python_s_bit_for_bit():
    """The compiled pass reproduces Python's math.hypot and numpy's 2-vector dot exactly
    (the C library's hypot and a plain a*b + c*d differ in the last bit now and then, which
    a discrete choice downstream can amplify)."""
    from pipeline import tracked as tr

    rng = np.random.default_rng(3)
    a = rng.normal(size=20000) * rng.choice([1e-300, 1e-3, 1.0, 50.0, 1e3, 1e300], 20000)
    b = rng.normal(size=20000) * rng.choice([1e-3, 1.0, 50.0, 1e3], 20000)
    for x, y in list(zip(a.tolist(), b.tolist(), strict=True)) + [
            (0.0, 0.0), (3.0, 4.0), (-0.0, 2.5), (1e308, 1e308), (5e-324, 0.0)]:
        assert tr._py_hypot(x, y) == math.hypot(x, y), (x, y)
    assert math.isinf(tr._py_hypot(math.inf, 1.0)) and math.isnan(tr._py_hypot(math.nan, 1.0))
    v = rng.normal(size=(5000, 4))
    for r in v:
        assert tr._dot2(*r.tolist()) == float(r[:2] @ r[2:])


@pytest.mark.parametrize("level", [0, 255])
def test_a_blank_frame_is_flagged_as_such_and_changes_nothing_else(moving_rod_frames, level):
    """A dropped frame written black or white, once while the rod is pushed and once after the
    T1: flagged ``blank_frame`` (it was flagged ``pins_moved``, true but not the cause), the
    sliding pins are followed across it, and every other row is as without it."""
    truth, fr = moving_rod_frames
    ref = extract(fr, fps=FPS).table
    fr = fr.copy()
    blank = [4, 25]
    fr[blank] = level
    tab = extract(fr, fps=FPS).table
    for k in blank:
        fl = tab.loc[k, "flags"].split(";")
        assert "blank_frame" in fl and "pins_moved" not in fl and not tab.loc[k, "ok"]
    others = ~tab["frame"].isin(blank)
    assert tab.loc[others, "flags"].str.contains("blank_frame").sum() == 0
    assert (tab.loc[others, "ok"] == ref.loc[others, "ok"]).all()
    # (the frame after the post-T1 blank one is traced afresh: same l1 to a few hundredths)
    np.testing.assert_allclose(tab.loc[others, "l1_px"], ref.loc[others, "l1_px"], atol=0.05)
    assert ref["flags"].str.contains("blank_frame").sum() == 0


def test_double_edged_films_keep_the_vertex_fits_out_of_the_junction():
    """SYNTHETIC films seen as a bright strip between two dark edges (a thick or slightly
    defocused film; found by an independent renderer: l1 1.5 px too long in every row, all ok,
    no warning). Only the strip is the measured ridge; the visible film is wider, and within
    about that width of a vertex the neighbours' edges pull the film centres. The appearance
    now sees the wider visible body and keeps the fits out of it; plain films keep the
    default core."""
    from dataclasses import replace

    base = replace(sy.LOOKS["backlit"], noise=0.0, vignette=0.0)
    t = (np.arange(40) + 0.4) / FPS
    kw = dict(fps=FPS, pre_t1_s=6 / FPS, width_px=480, seed=5)
    shapes = sy.demo_shapes(tau_s=0.02)
    truth, wide = sy.render_frames(shapes, t, look=replace(base, film_width_px=5.0,
                                                           film_level=0.6), **kw)
    _, strip = sy.render_frames(shapes, t, look=replace(base, film_width_px=3.0,
                                                        film_level=0.85), **kw)
    _, bg = sy.render_frames(shapes, t, look=replace(base, film_level=0.0), **kw)
    # bg (1 - 0.6 C5 + 0.85 C3): dark 1 px edges, the strip 25 % brighter than the background
    fr = np.clip(wide.astype(float) + bg - strip, 0, 255).astype(np.uint8)
    res = extract(fr, fps=FPS)
    m = res.table.merge(truth[["frame", "l1_px", "phase"]], on="frame", suffixes=("", "_true"))
    post = m[m["phase"] == "post_t1"]
    assert post["ok"].mean() > 0.9
    e = (post["l1_px"] - post["l1_px_true"])[post["ok"]]
    # (before: RMS 1.90 px, max 2.71 px, every row ok; now 0.12 / 0.33 px)
    assert np.sqrt(np.mean(e ** 2)) < 0.3 and np.max(np.abs(e)) < 1.5
    assert abs(res.t1.frame - int(truth.attrs["t1_frame"])) <= 1
    app = res.appearance
    assert not app.dark_films and app.a_min == app.core_px > 0.5 * app.width_px + 2.5
    # the first post-T1 row(s), measured with the default core (the previous frame's film
    # shorter than the look's core), are flagged and not used
    unres = post["flags"].str.contains("unresolved").to_numpy()
    assert 1 <= unres.sum() <= 3 and unres[:unres.sum()].all()
    from pipeline.detect import estimate_appearance

    plain = estimate_appearance(wide[-1], res.calibration)  # plain 5 px dark films
    assert plain.dark_films and plain.core_px == 0.0


def test_pins_casting_a_shadow_are_measured_at_their_own_edge():
    """SYNTHETIC pins lit obliquely: each casts a soft shadow to one side. The half-contrast
    edge ran out along the shadow and the fitted disc was pin + shadow (centres 2.0 px toward
    the shadow here, radius +11 %; an independent renderer measured 2.7-6.5 px and w +0.3 %).
    Now the disc is fitted to its own sharp edge when the half-contrast edge is not a circle."""
    import cv2

    t = (np.arange(30) + 0.4) / FPS
    truth, fr = sy.render_frames(sy.demo_shapes(tau_s=0.02), t, fps=FPS, pre_t1_s=6 / FPS,
                                 width_px=480, seed=7, rod_travel=0.0)
    P = np.array(truth.attrs["pins_px"])
    r = truth.attrs["look"]["pin_radius_d1"] * truth.attrs["px_per_d1"]
    yy, xx = np.mgrid[0:fr.shape[1], 0:fr.shape[2]]
    pin = np.zeros(fr.shape[1:], bool)
    shadow = np.zeros(fr.shape[1:], np.float32)
    for x, y in P:
        pin |= np.hypot(xx - x, yy - y) < r - 0.5
        shadow = np.maximum(shadow, (np.hypot(xx - x - 0.4 * r, yy - y - 0.4 * r) < r)
                            .astype(np.float32))
    shadow = cv2.GaussianBlur(shadow, (0, 0), 0.15 * r)
    fr = np.clip(np.rint(fr * np.where(pin, 1.0, 1.0 - 0.55 * shadow)[None]), 0, 255)
    res = extract(fr.astype(np.uint8), fps=FPS)
    cal = res.calibration
    err = [float(np.min(np.hypot(*(P - p).T))) for p in cal.pins_px]
    assert max(err) < 0.3  # (before: 2.04 px)
    assert cal.pin_radius_px == pytest.approx(r, rel=0.03)  # (before: +11 %)
    post = res.table["frame"] >= truth.attrs["t1_frame"]
    assert res.table.loc[post, "ok"].all()


def test_frame_time_stamps_correct_a_wrong_rate_and_flag_dropped_frames():
    """H32: WMV declared 1000 fps for frames 2 ms apart (every t_s halved), and a record with
    10 of 90 frames dropped had t_s up to 17 ms off, both silently."""
    from pipeline.extract import _check_frame_times

    even = {k: 2.0 * k for k in range(2, 90)}
    fps, note = _check_frame_times(even, 1000.0, given=False)
    assert fps == pytest.approx(500.0) and "500 fps used" in note
    assert _check_frame_times(even, 1000.0, given=True) == (1000.0, "")  # --fps wins
    assert _check_frame_times(even, 500.0, given=False) == (500.0, "")
    dropped = {}
    t = 0.0
    for k in range(2, 82):
        dropped[k] = t
        t += 4.0 if k % 8 == 0 else 2.0
    fps, note = _check_frame_times(dropped, 500.0, given=False)
    assert fps == 500.0 and "uneven (10 of 79 steps" in note and "up to 20 ms" in note
    # Matroska rounds stamps to whole ms: 600 fps gives steps of 1 and 2 ms, which are fine
    ms = {k: float(round(k * 1000.0 / 600.0)) for k in range(2, 90)}
    assert _check_frame_times(ms, 600.0, given=False) == (600.0, "")
    assert _check_frame_times({k: 0.0 for k in range(10)}, 500.0, given=False) == (500.0, "")


def test_an_unreadable_frame_file_is_a_flagged_row(video, tmp_path):
    """H32: one corrupt file in a folder dropped every later frame (exit 0, 50 of 90 rows)."""
    import cv2

    path, truth = video
    cap = cv2.VideoCapture(str(path))
    d = tmp_path / "frames"
    d.mkdir()
    k = 0
    while True:
        ok, img = cap.read()
        if not ok:
            break
        cv2.imwrite(str(d / f"frame_{k:04d}.png"), cv2.cvtColor(img, cv2.COLOR_BGR2GRAY))
        k += 1
    bad = 20
    (d / f"frame_{bad:04d}.png").write_bytes(b"\x89PNG truncated")
    res = extract(d, fps=FPS)
    t = res.table
    assert len(t) == k and res.stopped_at is None
    row = t[t["frame"] == bad].iloc[0]
    assert not row["ok"] and row["flags"] == "unreadable" and np.isnan(row["l1_px"])
    assert res.meta["unreadable_frames"] == {str(bad): f"frame_{bad:04d}.png: not a readable image"}
    assert "1 frame file(s) could not be read" in res.message
    post = (truth.phase.to_numpy() == "post_t1") & t["ok"].to_numpy()
    e = t.l1_px.to_numpy()[post] - truth.l1_px.to_numpy()[post]
    assert post[bad + 1:].sum() >= 5 and np.sqrt(np.mean(e ** 2)) < 0.3
    # H34: the overlays failed (a strip frame picked at an unreadable row) or stopped there
    from pipeline.overlay import overlay_strip, overlay_video

    (d / f"frame_{k - 1:04d}.png").write_bytes(b"")  # the last file too
    res = extract(d, fps=FPS)
    assert res.table["flags"].iloc[-1] == "unreadable"
    assert overlay_strip(d, res, tmp_path / "strip.png", fps=FPS).stat().st_size > 0
    video = overlay_video(d, res, tmp_path / "ov.avi", fps=FPS)
    assert int(cv2.VideoCapture(str(video)).get(cv2.CAP_PROP_FRAME_COUNT)) == k


def test_frame_times_of_a_short_clip_rounded_to_ms_keep_the_declared_rate():
    """H33: 20 frames at 7000 fps in Matroska (stamps rounded to whole ms) were re-timed to
    6628 fps (t_s 5 % off); the declared rate explains those stamps to within their rounding.
    A stop that the declared count explains is no damage (no before_stop row)."""
    from pipeline.extract import _check_frame_times, _count_explains_stop

    for fps, n in ((7000.0, 20), (3000.0, 20), (7000.0, 90)):
        ms = {k: float(round(k * 1000.0 / fps)) for k in range(1, n)}
        assert _check_frame_times(ms, fps, given=False) == (fps, ""), fps
    wrong = {k: 2.0 * k for k in range(1, 20)}  # 40 ms of stamps: too short to re-time
    fps, note = _check_frame_times(wrong, 1000.0, given=False)
    assert fps == 1000.0 and "too short a span" in note
    assert _count_explains_stop(21, 20, 7000.0, 7000.0)  # an estimate one frame long
    assert _count_explains_stop(92, 90, 2000.0, 2000.0)  # ... from a duration in whole ms
    assert _count_explains_stop(180, 90, 500.0, 1000.0)  # counted at the wrong rate
    assert not _count_explains_stop(90, 54, 500.0, 500.0)  # truncated


def test_dropped_frames_at_1000_fps_are_seen_and_timed_by_their_stamps():
    """H34: every 9th frame dropped at 1000 fps (Matroska stamps 1 and 2 ms apart) was taken
    for a rate of 889 fps: T_lambda 27 % low, and with --fps 1000 no word at all. Now the
    stamps are uneven against the declared interval, and t_s comes from them (the fit then
    within 1.7 % of the truth, against 1.1 % for the clean video)."""
    from pipeline.extract import _check_frame_times, _stamp_clock, _stamps_drop_frames

    stamps, t = {}, 0.0
    for k in range(1, 300):
        stamps[k] = t
        t += 2.0 if k % 9 == 0 else 1.0
    for given in (False, True):
        fps, note = _check_frame_times(stamps, 1000.0, given=given)
        assert fps == 1000.0 and note.startswith("the container's frame time stamps are uneven")
    assert _stamps_drop_frames(stamps, 1000.0)
    frozen = {k: min(v, 100.0) for k, v in stamps.items()}  # (stamps stuck at 100 ms)
    assert not _stamps_drop_frames(frozen, 1000.0)
    clock = _stamp_clock(stamps, 1000.0, 1000.0)
    assert clock(9.0) == pytest.approx(stamps[9] * 1e-3)
    assert clock(9.5) == pytest.approx(0.5 * (stamps[9] + stamps[10]) * 1e-3)
    assert clock(0.0) == pytest.approx(stamps[1] * 1e-3 - 1e-3)  # before the first stamp
    assert clock(301.0) == pytest.approx(stamps[299] * 1e-3 + 2e-3)
    # a playback-rate container (30 fps stamps for a 1000 fps recording given by --fps)
    slow = {k: v * 1000.0 / 30.0 for k, v in stamps.items()}
    assert _stamp_clock(slow, 1000.0, 30.0)(50.0) == pytest.approx(clock(50.0))


def test_a_frame_repeated_while_the_films_move_is_flagged_and_warned(moving_rod_frames):
    """A SYNTHETIC record with two post-T1 frames written twice (a recorder's stutter): the
    repeats' rows are flagged ``repeated_frame`` (not ok: they show an earlier instant), the
    message warns that t_s after them may be late, and every other row reads as without the
    repeats (session-6 audit: 6 repeats went unnoticed, t_s up to 4.4 frames late)."""
    truth, fr = moving_rod_frames
    ref = extract(fr, fps=FPS).table
    dup = np.insert(fr, [15, 26], fr[[14, 25]], axis=0)  # frames 15 and 27 repeat 14 and 26
    res = extract(dup, fps=FPS)
    tab = res.table
    rep = tab["flags"].str.contains("repeated_frame")
    assert tab.loc[rep, "frame"].tolist() == [15, 27]
    assert not tab.loc[rep, "ok"].any()
    assert any("repeat the frame before them" in w for w in res.meta["warnings"])
    assert res.meta["repeated_frames"] == [15, 27]
    keep = tab.loc[~rep].reset_index(drop=True)
    np.testing.assert_array_equal(keep["ok"].to_numpy(), ref["ok"].to_numpy())
    # (the frame after a repeat is predicted from a film at rest: its fit windows differ)
    np.testing.assert_allclose(keep["l1_px"].to_numpy(), ref["l1_px"].to_numpy(), atol=0.02)
    assert extract(fr, fps=FPS).meta["warnings"] == []


def test_a_run_of_repeated_frames_is_flagged_whole(moving_rod_frames):
    """Two copies of a frame in a row (H38: only the last of a run was flagged, its first copy
    stayed ok showing the earlier instant, and the real frame before the run was flagged
    ``jump``): both copies are flagged, the real frame is not."""
    truth, fr = moving_rod_frames
    dup = np.insert(fr, [20, 20], fr[[19, 19]], axis=0)  # frames 20 and 21 repeat frame 19
    tab = extract(dup, fps=FPS).table
    rep = tab["flags"].str.contains("repeated_frame")
    assert tab.loc[rep, "frame"].tolist() == [20, 21]
    assert tab.loc[19, "ok"] and tab.loc[22, "ok"]
    assert not tab["flags"].str.contains("jump").any()


def _pre_and_post(n_pre: int = 20, n_post: int = 60, **kw):
    """SYNTHETIC frames: ``n_pre`` frames of the old film shrinking, then ``n_post`` after the
    T1 (at frame ``n_pre``), 360 px wide."""
    t = (np.arange(n_post) + 0.5) / FPS
    return sy.render_frames(sy.demo_shapes(tau_s=0.02), t, fps=FPS, pre_t1_s=n_pre / FPS,
                            width_px=360, seed=4, **kw)


def test_a_t1_interpolated_across_several_unmeasured_frames_is_warned_about():
    truth, fr = _pre_and_post()
    t1 = int(truth.attrs["t1_frame"])
    fr = fr.copy()
    fr[t1 - 3:t1 + 3] = 255  # overexposed around the T1
    res = extract(fr, fps=FPS, keep_detections=False)
    assert res.meta["t1_gap_frames"] >= 2
    assert any("could not be measured" in w and "every t_s may be off" in w
               for w in res.meta["warnings"])
    # one frame missing: a note in the message, no warning
    truth, fr = _pre_and_post()
    fr = fr.copy()
    fr[t1 - 1] = 255
    res = extract(fr, fps=FPS, keep_detections=False)
    assert res.meta["t1_gap_frames"] <= 1
    assert not any("could not be measured" in w for w in res.meta["warnings"])


def test_a_refusal_for_want_of_a_t1_names_the_first_frames_without_films():
    """SYNTHETIC: the films cannot be seen in the first frames (pre-T1 and just after the T1);
    where they are seen, the new film is already long. The refusal says that the T1 may lie in
    the frames where nothing was found."""
    truth, fr = _pre_and_post()
    t1 = int(truth.attrs["t1_frame"])
    fr = fr.copy()
    fr[:t1 + 6] = 255
    with pytest.raises(InputError) as e:
        extract(fr, fps=FPS, keep_detections=False)
    assert "no T1 found" in str(e.value)
    assert f"no film network was found in frames 0-{t1 + 5}" in str(e.value)


def test_films_not_traced_in_the_reference_frame_are_warned_about():
    """SYNTHETIC, noisy look: the films fade to a quarter of their contrast by the end, so none
    is traced in the last frame (where the film look is measured): the look is a fallback, and
    the warning says so instead of judging the contrast from it."""
    look = sy.LOOKS["noisy"]
    truth, with_films = _pre_and_post(look=look)
    _, without = _pre_and_post(look=dataclasses.replace(look, film_level=0.0))
    cal = calibrate_frame(with_films[-1], 0.04)
    assert estimate_appearance(with_films[-1], cal).traced
    fade = np.linspace(1.0, 0.25, len(with_films))[:, None, None]
    fr = np.clip(np.round(without + fade * (with_films.astype(float) - without)), 0, 255)
    fr = fr.astype(np.uint8)
    assert not estimate_appearance(fr[-1], cal).traced
    res = extract(fr, fps=FPS, keep_detections=False)
    assert any("no film could be traced" in w for w in res.meta["warnings"])
    assert not any("stand only" in w for w in res.meta["warnings"])


@pytest.fixture(scope="module")
def rod_frames_640():
    """10 pre-T1 frames with the sliding pins pushed, then 40 post-T1 frames, 640 px wide (pins
    of 12.5 px radius), SYNTHETIC."""
    t = (np.arange(40) + 0.37) / FPS
    return sy.render_frames(sy.demo_shapes(tau_s=0.02, bow=0.08), t, fps=FPS,
                            pre_t1_s=10 / FPS, width_px=640, seed=3)


def _knocked(fr, at: int, dx: float = -8.0, dy: float = 6.0):
    """Frames from ``at`` on moved by (dx, dy) px (a knocked camera: 10 px), SYNTHETIC."""
    import cv2

    out = fr.copy()
    M = np.float32([[1, 0, dx], [0, 1, dy]])
    for i in range(at, len(fr)):
        out[i] = cv2.warpAffine(fr[i], M, fr.shape[2:0:-1], flags=cv2.INTER_CUBIC,
                                borderMode=cv2.BORDER_REFLECT)
    return out


@pytest.mark.parametrize("after_t1, size", [(12, 10.0), (35, 12.0), (20, 12.0)])
def test_a_knock_after_the_pins_settled_moves_the_pins_the_films_are_searched_from(
        rod_frames_640, after_t1, size):
    """The camera knocked 10-12 px in the post-T1 frames (less than a pin radius, more than the
    search around a pin reaches), the pins at rest: the films are searched for around the pins
    moved with the image (review H40: 10 of 120 rows were left, the search circles around the
    pins' old places finding nothing), and the pins are tested again from where the image was
    last found, or from the calibrated place (review H41: re-centred from 12 px away, a pin
    crossed by a film read 1 px off, and half the rows were lost to ``pins_moved``)."""
    truth, fr = rod_frames_640
    at = int(truth.attrs["t1_frame"]) + after_t1
    res = extract(_knocked(fr, at, -0.8 * size, 0.6 * size), fps=FPS, keep_detections=False)
    post = (truth.phase == "post_t1").to_numpy()
    ok = res.table["ok"].to_numpy()[post]
    assert ok.mean() >= 0.95
    e = (res.table.l1_px.to_numpy() - truth.l1_px.to_numpy())[post][ok]
    assert np.sqrt(np.mean(e ** 2)) < 0.3 and np.max(np.abs(e)) < 1.5
    assert any(w.startswith("the whole image moved") for w in res.meta["warnings"])


def test_a_knock_while_the_rod_is_pushed_moves_the_fixed_pins_too(rod_frames_640):
    """The camera knocked 10 px while the sliding pins are tracked (pre-T1): the fixed pins
    move with the image (they were kept where frame 0 had them: no films found until the rod
    settled, and the T1 instant interpolated 3.6 frames early, review H40)."""
    truth, fr = rod_frames_640
    t1 = int(truth.attrs["t1_frame"])
    res = extract(_knocked(fr, 4), fps=FPS, keep_detections=False)
    assert res.t1.frame == t1 and res.meta["t1_gap_frames"] == 0
    assert not res.table.iloc[4:t1]["flags"].str.contains("no_films").any()
    assert any(w.startswith("the whole image moved") for w in res.meta["warnings"])


def test_the_film_polarity_can_be_given(video):
    """--films dark / bright sets the polarity instead of judging it from the footage (review
    H39: two images of each film a few px apart, and the bright gap between them scored as
    high as the films; the video was refused). Dark on this backlit video is what auto finds:
    the same table; bright is taken as asked."""
    path, _ = video
    auto = extract(path, keep_detections=False)
    dark = extract(path, keep_detections=False, films="dark")
    assert auto.appearance.dark_films and dark.appearance == auto.appearance
    assert dark.table.equals(auto.table) and dark.meta["options"]["films"] == "dark"
    try:
        bright = extract(path, keep_detections=False, films="bright")
        assert not bright.appearance.dark_films
    except InputError as e:
        assert "taken as bright on a dark background" in str(e)
    with pytest.raises(ValueError, match="films must be one of"):
        extract(path, films="grey")


def test_a_table_that_lost_most_of_its_rows_is_warned_about():
    """SYNTHETIC: most frames after the T1 overexposed: the few rows left get a warning (in
    review H39's close-camera parallax videos the 9 rows of 120 left were all 13 % off)."""
    truth, fr = _pre_and_post()
    t1 = int(truth.attrs["t1_frame"])
    fr = fr.copy()
    fr[t1 + 15:] = 255
    res = extract(fr, fps=FPS, keep_detections=False)
    assert any(w.startswith("only ") and "have l1" in w for w in res.meta["warnings"])
    truth, fr = _pre_and_post()
    assert not any(w.startswith("only ") for w in
                   extract(fr, fps=FPS, keep_detections=False).meta["warnings"])


def test_a_short_gap_before_the_t1_bridged_by_the_old_films_line_is_not_warned_about():
    """SYNTHETIC: 3 frames just before the T1 overexposed. The old film's steady shrinking,
    extrapolated across them, still puts the T1 within a frame (review H41: 12 such cases,
    within 0.33 frame, all warned about by the first version): a note, not a warning."""
    truth, fr = _pre_and_post()
    t1 = int(truth.attrs["t1_frame"])
    fr = fr.copy()
    fr[t1 - 3:t1] = 255
    res = extract(fr, fps=FPS, keep_detections=False)
    assert res.t1.method == "old-film line" and res.meta["t1_gap_frames"] == 3
    assert abs(res.t1.time_frames - (t1 - 0.5)) < 1.0
    assert not any("could not be measured" in w for w in res.meta["warnings"])
    assert "3 frame(s) just before it could not be measured" in res.message
