r"""The T1 instant from the per-frame detections.

The detector's ``signed_l1_px`` (from the four lateral films alone) is negative while the old
central film exists and positive once the new film l1 does; it crosses zero at the four-fold
vertex. The T1 frame is the first frame of the final run of post-T1 frames (isolated glitches
tolerated), and the sub-frame instant is where the old central film's length reaches zero: a
straight line through the last pre-T1 lengths (:func:`old_film_zero`), extrapolated forward and
kept between the last pre-T1 and the first post-T1 frame (across the frames between them if
some could not be measured: :attr:`T1Estimate.n_gap` says how many). A steady push of the rod
shrinks the old film at a steady rate (quasi-statically its length is d1 (1 - w/sqrt(3)), linear
in the rod's position), while the new film grows several times faster and at once slows down
(or, in a drawn relaxation, starts at a finite length): interpolating between the last pre-T1
and the first post-T1 length put the instant 0.2-0.65 frame early on every SYNTHETIC set
measured (two renderers, VF+ST simulations), the forward line within 0.17 frame (docs). Where
the pre-T1 lengths are too noisy for the line (its predicted scatter above
:data:`MAX_LINE_STD_FRAMES`), and with a single pre-T1 frame, the interpolation is used: it is
biased but stable. A video that starts at
the T1 (no pre-T1 frame) gets the instant by extrapolating the first post-T1 lengths back to
zero, limited to one frame interval; one that starts after it (the extrapolation reaches back
more than :data:`MAX_BACK_FRAMES` frames, or the first length is already a large fraction of
the last ones) has no detectable T1 (:class:`T1NotFound`) — give the frame by hand
(``--t1-frame``, negative if the T1 happened before the first frame).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


class T1NotFound(ValueError):
    """No T1 in the data (message says why)."""


#: a video without pre-T1 frames whose first lengths extrapolate back to zero more than this many
#: frames before its first frame starts after the T1. The straight line through the first three
#: lengths overshoots (the new film's growth slows down): on the session-6 audit's videos it
#: reached 1.9 frames back for a video starting at the T1, 2.9 / 5.2 / 9.1 for videos starting
#: 1 / 3 / 6 frames after it. Up to one frame late the instant is still taken (clipped to one
#: frame interval before the first frame, as for a video starting at the T1)
MAX_BACK_FRAMES = 4.0


#: the old film's line is fitted to this many last pre-T1 lengths (least squares) ...
LINE_POINTS = 4
#: ... or to the last two where a quadratic term over the last :data:`NOISE_POINTS` is
#: significant (> 3 standard errors: the approach speeds up or slows down); those points'
#: residuals give the noise of the lengths
NOISE_POINTS = 6
#: the line's zero is used while its predicted standard error is below this (frames); noisier
#: lengths (slow approach, faint films) fall back to the interpolation (on simulated series:
#: at noise / shrink rate 0.1 the line's rms error is 0.03-0.10 frame against the
#: interpolation's 0.11-0.29; from about 0.3 the interpolation is as good or better)
MAX_LINE_STD_FRAMES = 0.25


def old_film_zero(frames, signed, lo: float, hi: float) -> float:
    """Where the old film's signed length (negative, rising to 0) reaches zero, from its last
    pre-T1 samples ``(frames, signed)`` (increasing frames; at least 2), clipped to
    ``[lo, hi]``; NaN where the lengths do not shrink or are too noisy for the line
    (:data:`LINE_POINTS`, :data:`NOISE_POINTS`, :data:`MAX_LINE_STD_FRAMES`)."""
    x = np.asarray(frames, dtype=float)
    y = np.asarray(signed, dtype=float)
    n = x.size
    if n < 2:
        return math.nan
    sigma, curved = None, False
    m = min(NOISE_POINTS, n)
    if m >= 5:
        X = x[-m:] - x[-1]
        A = np.column_stack([X * X, X, np.ones_like(X)])
        coef, *_ = np.linalg.lstsq(A, y[-m:], rcond=None)
        res = y[-m:] - A @ coef
        sigma = math.sqrt(float(res @ res) / (m - 3))
        se2 = sigma * math.sqrt(float(np.linalg.inv(A.T @ A)[0, 0]))
        curved = abs(coef[0]) > 3.0 * se2 + 1e-12 * max(1.0, abs(coef[1]))
    k = 2 if curved else min(LINE_POINTS, n)
    xk, yk = x[-k:], y[-k:]
    xm = float(xk.mean())
    sxx = float(((xk - xm) ** 2).sum())
    rate = float(((xk - xm) * (yk - yk.mean())).sum()) / sxx  # (px per frame, > 0: shrinking)
    if not rate > 0:
        return math.nan
    tc = xm - float(yk.mean()) / rate
    if sigma is not None:
        std = sigma / rate * math.sqrt(1.0 / k + (tc - xm) ** 2 / sxx)
        if not std <= MAX_LINE_STD_FRAMES:
            return math.nan
    return float(np.clip(tc, lo, hi))


@dataclass(frozen=True)
class T1Estimate:
    """Where the T1 happened.

    Attributes
    ----------
    frame : int
        First frame after the T1 (t_s >= 0 from here on).
    time_frames : float
        Sub-frame instant of the T1 in frame units (frame index where t_s = 0), in
        ``(frame - 1, frame]``.
    method : str
        ``"old-film line"`` (the shrinking old film extrapolated to zero: :func:`old_film_zero`),
        ``"zero-crossing"`` (interpolated between the last pre-T1 and first post-T1 lengths:
        one pre-T1 frame, or lengths that do not shrink or are too noisy for the line),
        ``"extrapolated"`` (video starts at the T1) or ``"manual"``.
    n_pre, n_post : int
        Frames classified before / after the T1.
    n_gap : int
        Frames between the last pre-T1 and the first post-T1 frame that could not be classified
        (zero-crossing interpolated across them; the instant is less certain).
    """

    frame: int
    time_frames: float
    method: str
    n_pre: int = 0
    n_post: int = 0
    n_gap: int = 0


def manual_t1(frame: int) -> T1Estimate:
    """The T1 at a given frame (``--t1-frame``): t_s = 0 exactly at that frame. Negative for a
    video that starts after the T1 (``-3``: three frame intervals before frame 0)."""
    f = int(frame)
    return T1Estimate(frame=f, time_frames=float(f), method="manual")


def find_t1(frames, phase, signed_l1_px, *, min_post: int = 3, glitch_frac: float = 0.05,
            late_fraction: float = 0.3) -> T1Estimate:
    """Find the T1 from per-frame phases and signed lengths.

    Parameters
    ----------
    frames : array of int
        Frame indices (increasing).
    phase : array of str
        ``"pre"``, ``"post"`` or anything else (not found) per frame.
    signed_l1_px : array of float
        Signed new-film length (px), negative before the T1.
    min_post : int
        Post-T1 frames needed after the T1 frame.
    glitch_frac : float
        Fraction of contrary frames tolerated after the T1 (misdetections).
    late_fraction : float
        A video whose first post-T1 length exceeds this fraction of its last lengths is taken
        to start after the T1 (no T1 found).

    Raises
    ------
    T1NotFound
        Too few post-T1 frames, or the video starts long after the T1.
    """
    frames = np.asarray(frames, dtype=int)
    phase = np.asarray(phase, dtype=object)
    s = np.asarray(signed_l1_px, dtype=float)
    valid = np.isin(phase, ["pre", "post"]) & np.isfinite(s)
    idx = np.nonzero(valid)[0]
    if idx.size == 0:
        raise T1NotFound("no frame shows the film network")
    post = phase[idx] == "post"
    n_post_total = int(post.sum())
    if n_post_total < min_post:
        raise T1NotFound(f"only {n_post_total} frame(s) show a new film after a T1")
    # candidate T1 positions: a valid post frame such that what follows is post except glitches
    pre_after = np.cumsum(~post[::-1])[::-1]  # pre frames at or after each position
    n_after = np.arange(len(post), 0, -1)
    f_pos = None
    for j in range(len(post)):
        if not post[j]:
            continue
        run = post[j:j + min_post]
        if run.size < min_post or not run.all():
            continue
        if pre_after[j] <= max(1, glitch_frac * n_after[j]):
            f_pos = j
            break
    if f_pos is None:
        raise T1NotFound("the film network never settles into the post-T1 topology")
    f = int(frames[idx[f_pos]])
    pre_before = np.nonzero(~post[:f_pos])[0]
    n_pre = int(pre_before.size)
    if n_pre:
        p = int(pre_before[-1])
        fp, sp = int(frames[idx[p]]), float(s[idx[p]])
        sf = float(s[idx[f_pos]])
        last = idx[pre_before[-NOISE_POINTS:]]
        tc, method = old_film_zero(frames[last], s[last], fp, f), "old-film line"
        if not math.isfinite(tc):
            method = "zero-crossing"
            tc = fp + (0.0 - sp) / (sf - sp) * (f - fp) if sf > sp else float(f)
        # frames between fp and f not measured: the crossing may be anywhere in that gap
        tc = float(np.clip(tc, fp, f))
        return T1Estimate(frame=max(fp + 1, math.ceil(tc)), time_frames=tc,
                          method=method, n_pre=n_pre, n_post=n_post_total, n_gap=f - fp - 1)
    # no pre-T1 frame: the video must start at the T1
    first = s[idx[f_pos]]
    tail = s[idx[post]][-max(3, n_post_total // 10):]
    final = float(np.median(tail))
    if not (final > 0) or first > late_fraction * final:
        raise T1NotFound(
            f"the video starts after the T1 (first new-film length {first:.1f} px is "
            f"{first / final:.0%} of the last ones)" if final > 0 else
            "no growing new film")
    k = min(3, n_post_total)
    fr = frames[idx[f_pos:f_pos + k]].astype(float)
    sl = s[idx[f_pos:f_pos + k]]
    slope = np.polyfit(fr, sl, 1)[0] if k >= 2 else math.nan
    tc = f - first / slope if slope > 0 else float(f)
    if tc < f - MAX_BACK_FRAMES:
        raise T1NotFound(
            f"the video starts after the T1 (a straight line through its first new-film lengths "
            f"reaches zero {f - tc:.1f} frames before frame {f}; it overshoots, the T1 is "
            f"nearer)")
    tc = float(np.clip(tc, f - 1, f))
    return T1Estimate(frame=f, time_frames=tc, method="extrapolated", n_pre=0,
                      n_post=n_post_total)
