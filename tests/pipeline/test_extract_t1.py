"""T1 instant from per-frame phases and signed lengths."""

from __future__ import annotations

import numpy as np
import pytest

from pipeline.t1 import T1NotFound, find_t1, manual_t1


def _series(n_pre, n_post, t1_frac=0.3, rate=4.0):
    """Signed length linear through zero at frame n_pre - 1 + t1_frac... then growing."""
    f = np.arange(n_pre + n_post)
    tc = n_pre - 1 + t1_frac
    s = rate * (f - tc)
    phase = np.where(s > 0, "post", "pre")
    return f, phase, s, tc


def test_zero_crossing_exact_for_linear_signal():
    f, ph, s, tc = _series(10, 30)
    t1 = find_t1(f, ph, s)
    assert t1.frame == 10 and t1.method == "old-film line"
    assert t1.time_frames == pytest.approx(tc, abs=1e-12)
    assert t1.n_pre == 10 and t1.n_post == 30


@pytest.mark.parametrize("t1_frac", [0.1, 0.5, 0.9])
def test_instant_from_the_shrinking_old_film_not_the_fast_new_one(t1_frac):
    """The old film shrinks steadily into the T1 (4 px/frame); the new film grows 6x faster,
    from a finite length and slowing down. The instant is where the old film's line reaches
    zero; interpolating between the last pre-T1 and first post-T1 lengths (the earlier method)
    would put it early by a fraction of the frame that depends on the post-T1 growth."""
    f = np.arange(40)
    tc = 9 + t1_frac
    s = np.where(f < tc, 4.0 * (f - tc), 3.0 + 60.0 * (1 - np.exp(-(f - tc) / 2.5)))
    ph = np.where(f < tc, "pre", "post")
    t1 = find_t1(f, ph, s)
    assert t1.frame == 10 and t1.method == "old-film line"
    assert t1.time_frames == pytest.approx(tc, abs=1e-12)
    secant = 9 - s[9] / (s[10] - s[9])
    assert tc - secant > 0.05  # (what the interpolation gave)


def _kink(tc, rate=3.0, ratio=6.0, noise=0.0, rng=None, power=1.0, n=40):
    """SYNTHETIC signed lengths: the old film -rate * (tc - f)**power, the new film growing
    ratio x faster and slowing down; phases as the truth has them."""
    f = np.arange(n)
    d = np.abs(f - tc)
    s = np.where(f < tc, -rate * d ** power, ratio * rate * 2.5 * (1 - np.exp(-d / 2.5)))
    if noise:
        s = s + rng.normal(0.0, noise, n)
    return f, np.where(f < tc, "pre", "post"), s


def test_line_through_noisy_lengths_beats_the_interpolation_on_average():
    """Noise 0.15 px on a 3 px/frame shrink (0.05 of the rate), 300 T1 phases: the line's
    instant is unbiased and ~6x less scattered than the interpolation's."""
    rng = np.random.default_rng(5)
    err, err_interp = [], []
    for _ in range(300):
        tc = 15 + rng.uniform(0.01, 0.99)
        f, ph, s = _kink(tc, noise=0.15, rng=rng)
        t1 = find_t1(f, ph, s)
        assert t1.method == "old-film line"
        err.append(t1.time_frames - tc)
        err_interp.append(15 - s[15] / (s[16] - s[15]) - tc)
    err, err_interp = np.array(err), np.array(err_interp)
    assert abs(err.mean()) < 0.01 and np.sqrt(np.mean(err ** 2)) < 0.05
    assert np.sqrt(np.mean(err_interp ** 2)) > 0.25


def test_too_noisy_old_film_falls_back_to_the_interpolation():
    """A slow approach (0.3 px/frame) measured with 0.3 px noise: the line's zero would scatter
    by more than a frame, so the interpolation is used."""
    rng = np.random.default_rng(2)
    f, ph, s = _kink(15.4, rate=0.3, noise=0.3, rng=rng)
    t1 = find_t1(f, ph, s)
    assert t1.method == "zero-crossing"
    assert t1.time_frames == pytest.approx(15 - s[15] / (s[16] - s[15]))


@pytest.mark.parametrize("power", [0.8, 1.3])
def test_a_curved_approach_uses_the_last_two_lengths(power):
    """An old film shrinking as (t1 - t)**power (speeding up, or slowing down, into the T1):
    the quadratic term is significant and the line through the last two lengths is used, which
    is nearer the truth than a line through four (0.15 / 0.30 frame off at 0.8; 0.13 / 0.26
    at 1.3)."""
    tc = 15.3
    f, ph, s = _kink(tc, power=power)
    t1 = find_t1(f, ph, s)
    two = 15 - s[15] / (s[15] - s[14])
    a, b = np.polyfit(f[12:16], s[12:16], 1)
    assert t1.method == "old-film line" and t1.time_frames == pytest.approx(two, abs=1e-9)
    assert abs(t1.time_frames - tc) < 0.6 * abs(-b / a - tc)


def test_one_pre_t1_frame_or_no_shrinking_interpolates():
    f, ph, s, tc = _series(1, 30)  # only frame 0 before the T1
    t1 = find_t1(f, ph, s)
    assert t1.method == "zero-crossing" and t1.time_frames == pytest.approx(tc)
    f, ph, s, tc = _series(3, 30)
    s[1] = s[2] + 1.0  # the last pre-T1 lengths do not shrink (noise)
    s[0] = s[1] + 1.0
    t1 = find_t1(f, ph, s)
    assert t1.method == "zero-crossing"
    assert t1.time_frames == pytest.approx(2 - s[2] / (s[3] - s[2]))


def test_glitches_and_missing_frames_tolerated():
    f, ph, s, tc = _series(10, 60)
    ph = ph.astype(object)
    ph[30] = "pre"  # one misdetection long after the T1
    ph[5] = "none"  # one frame without films before it
    s[5] = np.nan
    t1 = find_t1(f, ph, s)
    assert t1.frame == 10 and t1.time_frames == pytest.approx(tc)
    # an early false "post" frame before the real T1 is not taken as the T1
    ph[3] = "post"
    s[3] = 1.0
    assert find_t1(f, ph, s).frame == 10


def test_video_starting_at_t1_extrapolates_within_one_frame():
    f = np.arange(20)
    s = 3.0 + 5.0 * f  # first frame 0.6 frame after the T1
    t1 = find_t1(f, np.array(["post"] * 20), s)
    assert t1.frame == 0 and t1.method == "extrapolated"
    assert t1.time_frames == pytest.approx(-0.6)


def test_video_starting_late_has_no_t1():
    f = np.arange(20)
    s = 80.0 + np.linspace(0, 20, 20)
    with pytest.raises(T1NotFound, match="starts after the T1"):
        find_t1(f, np.array(["post"] * 20), s)
    with pytest.raises(T1NotFound):
        find_t1(f, np.array(["pre"] * 20), -np.ones(20))
    with pytest.raises(T1NotFound, match="no frame"):
        find_t1(f, np.array(["none"] * 20), np.full(20, np.nan))


def test_manual():
    t = manual_t1(17)
    assert (t.frame, t.time_frames, t.method) == (17, 17.0, "manual")
    # a video that starts after the T1: the T1 before its first frame
    assert manual_t1(-3).time_frames == -3.0


def test_unmeasured_frames_before_the_first_post_frame_are_interpolated_across():
    # frames 9-14 could not be measured (overexposed, say); the crossing is at 11.5, not in
    # the last interval before the first post frame 15 (the old clip put it at 14.x)
    f = np.arange(40)
    s = 4.0 * (f - 11.5)
    ph = np.where(s > 0, "post", "pre").astype(object)
    ph[9:15] = "none"
    s[9:15] = np.nan
    t1 = find_t1(f, ph, s)
    assert t1.time_frames == pytest.approx(11.5)
    assert t1.frame == 12 and t1.n_gap == 6
    # no gap: as before
    assert find_t1(*_series(10, 30)[:3]).n_gap == 0


def test_video_starting_a_few_frames_after_t1_is_refused():
    # the new film grows like sqrt(t) after the T1 at frame -3 (the video starts 3 frames late):
    # a straight line through the first lengths reaches back 2.5+ frames -> no T1 found
    f = np.arange(40)
    s = 20.0 * np.sqrt(f + 3.0)
    with pytest.raises(T1NotFound, match="starts after the T1"):
        find_t1(f, np.array(["post"] * 40), s)
    # the same growth starting 0.4 frame after the T1 is accepted (within one frame), and one
    # starting a frame late too (its instant clipped to one frame before the first)
    for late in (0.4, 1.0):
        t1 = find_t1(f, np.array(["post"] * 40), 20.0 * np.sqrt(f + late))
        assert t1.method == "extrapolated" and -1.0 <= t1.time_frames <= 0.0
