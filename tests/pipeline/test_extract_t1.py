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
    assert t1.frame == 10 and t1.method == "zero-crossing"
    assert t1.time_frames == pytest.approx(tc, abs=1e-12)
    assert t1.n_pre == 10 and t1.n_post == 30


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
    with pytest.raises(ValueError):
        manual_t1(-1)
