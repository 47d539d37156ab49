"""The ``jump`` flag: ok rows off the curve through their neighbours (pipeline.outliers)."""

from __future__ import annotations

import numpy as np
import pytest

from pipeline import synthetic as sy
from pipeline.extract import extract
from pipeline.outliers import ERRATIC_MIN_ROWS, JUMP_MIN_PX, frame_scatter, jump_rows

FPS = 500.0


def _relaxation(n: int, tau_frames: float, length: float = 200.0) -> tuple[np.ndarray, ...]:
    x = np.arange(n, dtype=float)
    return x, length * (1.0 - np.exp(-(x + 1.0) / tau_frames))


@pytest.mark.parametrize("tau", [2.0, 5.0, 30.0, 300.0])
def test_smooth_relaxations_have_no_jumps_even_where_steep(tau):
    # tau = 2 frames: the quadratic through 6 neighbours misses the early rows by up to 1.2 px; the
    # neighbours' own scatter about it keeps them unflagged
    x, l1 = _relaxation(120, tau)
    rng = np.random.default_rng(1)
    noisy = l1 + rng.normal(0, 0.05, len(l1))
    err = np.full(len(l1), 0.05)
    assert not jump_rows(x, noisy, err, np.ones(len(l1), bool)).any()


def test_one_displaced_row_is_the_one_flagged():
    x, l1 = _relaxation(120, 30.0)
    err = np.full(len(l1), 0.05)
    ok = np.ones(len(l1), bool)
    for k, d in ((60, 1.8), (61, -2.9), (100, 15.0)):
        y = l1.copy()
        y[k] += d
        assert np.flatnonzero(jump_rows(x, y, err, ok)).tolist() == [k]
    # below the floor: not a jump however small the scatter
    y = l1.copy()
    y[60] += 0.9 * JUMP_MIN_PX
    assert not jump_rows(x, y, err, ok).any()


def test_noisy_rows_are_judged_against_their_own_scatter():
    x, l1 = _relaxation(400, 60.0)
    rng = np.random.default_rng(7)
    y = l1 + rng.normal(0, 0.4, len(l1))
    err = np.full(len(l1), 0.4)
    assert not jump_rows(x, y, err, np.ones(len(l1), bool)).any()
    y[200] += 2.0  # 5 sigma of one row, but within 4 sigma of (scatter, err): not a jump
    assert not jump_rows(x, y, err, np.ones(len(l1), bool))[200]


def test_the_tables_typical_scatter_floors_a_rows_own():
    """Noise 10x the rows' l1_err_px (as on heavily compressed colour footage): a row whose 6
    neighbours happen to lie close to their curve is judged against the table's typical scatter,
    not theirs alone."""
    x, l1 = _relaxation(400, 60.0)
    err = np.full(len(l1), 0.05)
    ok = np.ones(len(l1), bool)
    robust = plain = 0
    for seed in range(6):
        y = l1 + np.random.default_rng(seed).normal(0, 0.5, len(l1))
        robust += int(jump_rows(x, y, err, ok).sum())
        plain += int(jump_rows(x, y, err, ok, robust=False).sum())
    assert plain >= 3 * max(robust, 1)


def test_rows_without_two_ok_neighbours_on_each_side_are_not_tested():
    x, l1 = _relaxation(40, 30.0)
    err = np.full(len(l1), 0.05)
    y = l1.copy()
    y[20] += 5.0
    ok = np.ones(len(l1), bool)
    ok[[18, 19]] = False  # one ok row left on the left within 3 rows
    assert not jump_rows(x, y, err, ok)[20]
    ok[18] = True
    assert jump_rows(x, y, err, ok)[20]
    # rows that are not ok are neither tested nor used
    ok[20] = False
    assert not jump_rows(x, y, err, ok).any()
    # the first rows after the T1 have no neighbours on the left
    y = l1.copy()
    y[1] += 5.0
    assert not jump_rows(x, y, err, np.ones(len(l1), bool)).any()


def test_the_curve_is_in_time_so_dropped_frames_are_no_jumps():
    # a record with frames missing (times from the container's stamps): fast steady growth
    t = np.delete(np.arange(60, dtype=float), [20, 30, 31])
    l1 = 10.0 * t + 0.02 * t ** 2
    err = np.full(len(t), 0.05)
    ok = np.ones(len(t), bool)
    assert not jump_rows(t, l1, err, ok).any()
    # a row displaced by 2 px just after the gap: found in time; taken one frame apart, the
    # rows would bend at the gap and hide it in their scatter
    k = int(np.flatnonzero(t == 33)[0])
    y = l1.copy()
    y[k] += 2.0
    assert np.flatnonzero(jump_rows(t, y, err, ok)).tolist() == [k]
    assert not jump_rows(np.arange(len(t), dtype=float), y, err, ok).any()


def test_a_frame_decoded_in_part_is_flagged_in_the_table():
    """Half a frame left from 4 frames earlier (what a decoder's error concealment leaves of an
    MJPG frame damaged mid-file): its l1 is 2.4 px short, and every other check passes."""
    t = (np.arange(60) + 0.4) / FPS
    truth, fr = sy.render_frames(sy.demo_shapes(tau_s=0.03), t, fps=FPS, width_px=360,
                                 pre_t1_s=6 / FPS, seed=3)
    k = 40
    bad = fr.copy()
    w = fr.shape[2]
    bad[k, :, w // 2:] = fr[k - 4, :, w // 2:]
    clean_res = extract(fr, fps=FPS)
    clean = clean_res.table
    assert not clean["flags"].str.contains("jump").any() and clean.ok.iloc[6:].all()
    assert "without l1" not in clean_res.message
    res = extract(bad, fps=FPS)
    tab = res.table
    assert "1 post-T1 frame(s) without l1 (flags: jump 1)" in res.message
    e = tab.l1_px.to_numpy() - truth.l1_px.to_numpy()
    assert abs(e[k]) > 1.5
    assert tab["flags"].iloc[k] == "jump" and not tab.ok.iloc[k]
    others = np.delete(np.arange(len(tab)), k)
    assert tab.ok.iloc[others[6:]].all()
    assert np.nanmax(np.abs(e[others[6:]])) < 0.3


def test_frame_scatter_matches_the_noise_and_is_not_erratic_on_clean_rows():
    x, l1 = _relaxation(150, 30.0)
    rng = np.random.default_rng(3)
    y = l1 + rng.normal(0, 0.05, len(l1))
    s = frame_scatter(x, y, np.full(len(l1), 0.05), np.ones(len(l1), bool))
    # a row against the quadratic through its 4-6 neighbours: sigma (1 + ~0.3) for white noise
    assert 0.05 < s.scatter_px < 0.08
    assert s.n_rows > 140 and not s.erratic


def test_rows_switching_between_two_images_of_the_films_are_erratic():
    """Rows alternating at random between two copies of the film 4 px apart (films seen double),
    each with a small l1_err_px: erratic. The same rows on one copy, or with errors as large as
    the switches, or switching by less than ERRATIC_MIN_PX: not."""
    x, l1 = _relaxation(150, 30.0)
    rng = np.random.default_rng(5)
    copy = rng.integers(0, 2, len(l1))
    err = np.full(len(l1), 0.05)
    ok = np.ones(len(l1), bool)
    s = frame_scatter(x, l1 + 4.0 * copy, err, ok)
    assert s.erratic and s.scatter_px > 2.0
    assert not frame_scatter(x, l1 + 4.0, err, ok).erratic
    assert not frame_scatter(x, l1 + 4.0 * copy, np.full(len(l1), 2.0), ok).erratic
    assert not frame_scatter(x, l1 + 0.4 * copy, np.full(len(l1), 0.01), ok).erratic
    few = np.zeros(len(l1), bool)
    few[:ERRATIC_MIN_ROWS + 3] = True  # (rows at the ends have too few neighbours)
    assert not frame_scatter(x, l1 + 4.0 * copy, err, few).erratic


def test_an_extraction_whose_rows_switch_between_images_is_warned_about():
    """SYNTHETIC: frames alternating at random between two networks whose new films differ by
    ~4 % (as a detector switching between the two plates' images of the films would read them)."""
    fps = 500.0
    t = np.arange(100) / fps + 0.5 / fps
    a, b = sy.demo_shapes(tau_s=0.06), sy.demo_shapes(tau_s=0.06, l_final=1.2)
    pick = np.random.default_rng(2).integers(0, 2, len(t))
    shapes = [(b if p else a)(float(ti)) for ti, p in zip(t, pick, strict=True)]
    _, fr = sy.render_frames(shapes, t, fps=fps, width_px=480)
    res = extract(fr, fps=fps, keep_detections=False)
    assert res.meta["l1_frame_scatter_px"] > 1.0
    assert any("switches between images of the films" in w for w in res.meta["warnings"])
    _, fr = sy.render_frames([a(float(ti)) for ti in t], t, fps=fps, width_px=480)
    res = extract(fr, fps=fps, keep_detections=False)
    assert res.meta["l1_frame_scatter_px"] < 0.2
    assert not any("switches between" in w for w in res.meta["warnings"])


def test_a_fast_relaxation_the_quadratic_cannot_follow_is_not_erratic():
    """60 rows of a relaxation with tau = 2 frames rising to 450 px: the quadratic through each
    row's neighbours misses the curved start by up to a few px, but smoothly from row to row,
    which the scatter (of the change of that miss from a row to the next) does not count. The
    same rows switching between two images 3 px apart are erratic."""
    rng = np.random.default_rng(11)
    x, l1 = _relaxation(60, 2.0, length=450.0)
    y = l1 + rng.normal(0, 0.03, len(l1))
    err = np.full(len(l1), 0.025)
    s = frame_scatter(x, y, err, np.ones(len(l1), bool))
    assert not s.erratic and s.scatter_px < 0.1
    s = frame_scatter(x, y + 3.0 * rng.integers(0, 2, len(l1)), err, np.ones(len(l1), bool))
    assert s.erratic


def test_a_short_clip_of_a_fast_relaxation_is_not_called_erratic():
    """SYNTHETIC, review H41: 15 post-T1 frames of a relaxation with tau = 2 frames at 1920 px.
    Every row is within 0.11 px of the truth, but the quadratic through the neighbours cannot
    follow the curved start: the first version of the check read 0.62 px of scatter, 29x the
    rows' errors, and warned that the detector switched between images of the films."""
    fps = 500.0
    t = (np.arange(15) + 0.5) / fps
    _, fr = sy.render_frames(sy.demo_shapes(tau_s=2 / fps), t, fps=fps, pre_t1_s=30 / fps,
                             width_px=1920, seed=1)
    res = extract(fr, fps=fps, keep_detections=False)
    assert res.table["ok"].sum() >= 14
    assert not any("switches between images" in w for w in res.meta["warnings"])
