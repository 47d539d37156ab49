"""Rows of an l1 table that jump away from their neighbours (the ``jump`` quality flag).

l1(t) of a T1 relaxation is smooth from frame to frame; a row measured on a frame that was
decoded only in part (an MJPG frame damaged mid-file: 2.9 px off with every other check
passed), or on a frame where something passed over a junction, stands out from the rows
around it. Each ok row with at least :data:`JUMP_NEED` ok rows on either side within
:data:`JUMP_HALF` rows is compared with the least-squares quadratic in time through those
neighbours (not through itself): it jumps when it lies off that curve by more than
:data:`JUMP_MIN_PX` and by more than :data:`JUMP_SIGMAS` times the neighbours' own scatter about
the curve (at least the median of that scatter over the table) combined with the row's
``l1_err_px``. The scatter term keeps the check quiet where the curve is steep right after the
T1 (exact rows of a 200 px relaxation with tau = 2 frames lie up to 1.2 px off the quadratic
through their neighbours; in the audit's fast case, rows within 0.5 px of the truth up to
2.5 px) and where the footage is noisy.

Scored before adoption on 15584 ok rows of SYNTHETIC footage with exact truth (85 tables: the
71 independent-renderer audit cases of sessions 8-9, the 10 rendered benchmark videos, the two
bundled videos, a damaged and a truncated MJPG file), then on 96 tables of session 6's audit
re-run (H37; 29779 ok rows in all): at 1.5 px x 4 sigma it flags the damaged frame (2.88 px
off) and one row beside a dust speck (2.41 px off), and no row within 1.5 px of the truth. A
1 px floor (the first choice) also flagged 3 rows 0.64-0.82 px off on low-contrast and JPEG
quality-15 footage (8 more in 12 other noise seeds, residuals up to 1.22 px): their noise is
twice their ``l1_err_px``, and 6 neighbours give a poor scatter. On 24 more tables of
session 10's colour re-encodings (205 tables in all) the 1.5 px floor still flagged 2 rows
0.48 and 1.42 px off on films seen in the blue channel only (noise ~0.5 px, ten times their
``l1_err_px``): the table's median scatter is now the floor of each row's, and then only the
two bad rows are flagged. It cannot see the first rows after the T1 (no neighbours on the
left) nor runs of neighbouring bad rows (a speck that several frames in a row pass over: their
bias is smooth).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

#: rows on either side looked at
JUMP_HALF = 3
#: ok rows needed on each side
JUMP_NEED = 2
#: smallest distance from the neighbours' curve that is a jump (px): the issue's tolerance for
#: one frame (1 px flagged correct rows of noisy, heavily compressed footage: see the module
#: docstring)
JUMP_MIN_PX = 1.5
#: and at least this many sigmas of (neighbours' scatter, the row's l1_err_px) combined
JUMP_SIGMAS = 4.0


def _neighbour_curves(x, l1, ok, half: int, need: int):
    """Each testable row's neighbours' quadratic in time (through up to ``half`` ok rows on
    either side, not through the row itself; at least ``need`` per side). Returns the rows
    tested (bool mask), the curve's value at each tested row and the neighbours' scatter about
    it (px); None where no row can be tested."""
    good = np.asarray(ok, bool) & np.isfinite(l1) & np.isfinite(x)
    n = len(l1)
    if n < 2 * need + 1:
        return None
    offs = np.array([d for d in range(-half, half + 1) if d])
    idx = np.arange(n)[:, None] + offs[None, :]
    inside = (idx >= 0) & (idx < n)
    idx = np.clip(idx, 0, n - 1)
    w = inside & good[idx]
    test = good & (w[:, :half].sum(1) >= need) & (w[:, half:].sum(1) >= need)
    if not test.any():
        return None
    w = w[test]
    dx = np.where(w, x[idx[test]] - x[test][:, None], 0.0)
    y = np.where(w, l1[idx[test]], 0.0)
    W = w.astype(float)
    S = [np.sum(W * dx ** k, axis=1) for k in range(5)]
    T = np.stack([np.sum(W * y * dx ** k, axis=1) for k in range(3)], axis=-1)
    M = np.stack([np.stack(S[i:i + 3], axis=-1) for i in range(3)], axis=-2)
    c = np.linalg.solve(M, T[..., None])[..., 0]
    res = np.where(w, y - (c[:, :1] + c[:, 1:2] * dx + c[:, 2:3] * dx ** 2), 0.0)
    scatter = np.sqrt(np.sum(res ** 2, axis=1) / np.maximum(w.sum(1) - 3, 1))
    return test, c[:, 0], scatter


def jump_rows(x: np.ndarray, l1: np.ndarray, err: np.ndarray, ok: np.ndarray, *,
              half: int = JUMP_HALF, need: int = JUMP_NEED, min_px: float = JUMP_MIN_PX,
              sigmas: float = JUMP_SIGMAS, robust: bool = True) -> np.ndarray:
    """Which rows jump away from their neighbours.

    Parameters
    ----------
    x : (n,) array
        Time of each row in frames (``t_s * fps``; rows in reading order, one per frame).
    l1 : (n,) array
        New-film length (px); NaN where not measured.
    err : (n,) array
        Its 1-sigma error (px; NaN counts as 0).
    ok : (n,) bool array
        Rows that may serve as neighbours and be tested.
    robust : bool
        Floor each row's neighbour scatter at the median over the tested rows (default; False:
        the neighbours' own scatter alone, as scored first).

    Returns
    -------
    (n,) bool array
        True for the ok rows that jump (see the module docstring).
    """
    x = np.asarray(x, float)
    l1 = np.asarray(l1, float)
    err = np.asarray(err, float)
    out = np.zeros(len(l1), bool)
    hit = _neighbour_curves(x, l1, ok, half, need)
    if hit is None:
        return out
    test, curve, scatter = hit
    if robust:
        # (a few degrees of freedom: a row's own neighbours can look far quieter than the
        # footage is; the table's typical scatter is the floor)
        scatter = np.maximum(scatter, np.median(scatter))
    e = np.nan_to_num(err[test], nan=0.0)
    off = np.abs(l1[test] - curve)
    out[test] = off > np.maximum(min_px, sigmas * np.hypot(scatter, e))
    return out


#: a table's l1 is called erratic where its rows scatter from frame to frame by more than this
#: many times their median ``l1_err_px`` ...
ERRATIC_RATIO = 12.0
#: ... and by more than this (px)
ERRATIC_MIN_PX = 0.5
#: pairs of neighbouring rows needed for the judgement (a short clip of a fast relaxation, 15
#: post-T1 frames with tau = 2 frames, is mostly its curved start: review H41)
ERRATIC_MIN_ROWS = 15


class Scatter(NamedTuple):
    """How much a table's l1 scatters from frame to frame (:func:`frame_scatter`)."""

    scatter_px: float  # robust frame-to-frame scatter of the rows (px)
    err_px: float  # median l1_err_px of the rows judged
    n_rows: int  # pairs of neighbouring rows judged

    @property
    def ratio(self) -> float:
        return self.scatter_px / self.err_px if self.err_px > 0 else math.inf

    @property
    def erratic(self) -> bool:
        """Scatter far above what the vertex fits' own errors allow (see :func:`frame_scatter`)."""
        return (self.n_rows >= ERRATIC_MIN_ROWS and self.scatter_px > ERRATIC_MIN_PX
                and self.ratio > ERRATIC_RATIO)


def frame_scatter(x: np.ndarray, l1: np.ndarray, err: np.ndarray, ok: np.ndarray, *,
                  half: int = JUMP_HALF, need: int = JUMP_NEED) -> Scatter:
    """The frame-to-frame scatter of a table's l1 against its own error estimates.

    Each ok row with neighbours on both sides (as for :func:`jump_rows`) lies off the quadratic
    through them by some distance; the scatter is the robust spread (1.4826 x MAD / sqrt 2) of
    the change of that distance from a row to the next (rows next to each other only), so that
    a curve the quadratic cannot follow (the first frames of a fast relaxation), which changes
    smoothly from row to row, does not count. It is set against the rows' median
    ``l1_err_px``. The vertex fits' errors hold for one frame's image, so on clean footage the
    two agree within a few times (278 SYNTHETIC audit and benchmark tables with at least 20
    rows: ratios 0.07-7.5, median 1.7; the noise of compressed footage is correlated across a
    fit window, which the fits cannot see). A detector that switches from frame to frame
    between two images of a film (films seen double: the Plateau borders on both plates of a
    cell filmed from close by and off its axis, review H39: ratios 25-140, 1.1-24 px) or
    between film pieces scatters far more: :attr:`Scatter.erratic` (:data:`ERRATIC_RATIO`,
    :data:`ERRATIC_MIN_PX`, :data:`ERRATIC_MIN_ROWS`). Rows are not flagged one by one: in
    such tables about half the wrong rows are consistent with everything measured in their
    own frame.

    Parameters are those of :func:`jump_rows`.
    """
    x = np.asarray(x, float)
    l1 = np.asarray(l1, float)
    err = np.asarray(err, float)
    hit = _neighbour_curves(x, l1, ok, half, need)
    if hit is None:
        return Scatter(math.nan, math.nan, 0)
    test, curve, _ = hit
    off = l1[test] - curve
    rows = np.flatnonzero(test)
    step = np.diff(off)[np.diff(rows) == 1]
    e = err[test]
    e = e[np.isfinite(e)]
    e_med = float(np.median(e)) if e.size else math.nan
    if not step.size:
        return Scatter(math.nan, e_med, 0)
    return Scatter(float(1.4826 * np.median(np.abs(step)) / math.sqrt(2.0)), e_med,
                   int(step.size))
