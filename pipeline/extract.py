r"""Batch extraction: frames -> per-frame l1 table (+ calibration, T1, flags).

:func:`extract` maps :func:`pipeline.detect.detect_frame` over the frames (decoded ahead in a
thread), tracking the vertices from frame to frame, then finds the T1 and builds the table of
:mod:`pipeline.l1table`. Frames where the films cannot be measured stay in the table as NaN rows
with a reason in ``flags``; nothing is dropped or interpolated.
"""

from __future__ import annotations

import itertools
import json
import logging
import math
import threading
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from .errors import InputError

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class ExtractionResult:
    """Outcome of :func:`extract`.

    Attributes
    ----------
    table : pandas.DataFrame
        One row per frame read, columns :data:`pipeline.l1table.L1_COLUMNS` (SI and px).
    meta : dict
        The JSON sidecar (calibration, fps, T1, provenance, options).
    calibration : Calibration
        Image -> device map used.
    appearance : Appearance
        Film look estimated from the footage.
    detections : tuple of Detection
        Per-frame detections (for overlays), same order as ``table``.
    t1 : T1Estimate
        The T1 used for ``t_s``.
    stopped_at : int or None
        First frame that could not be read (truncated/corrupt source), None if all were read.
    message : str
        Summary (frames ok, T1, where reading stopped).
    """

    table: object
    meta: dict
    calibration: object
    appearance: object
    detections: tuple = field(repr=False, default=())
    t1: object = None
    stopped_at: int | None = None
    message: str = ""

    @property
    def success(self) -> bool:
        return bool(self.table["ok"].any())

    def write(self, path) -> tuple[Path, Path]:
        """Write the table and its sidecar atomically (:func:`pipeline.l1table.write_l1_csv`)."""
        from .l1table import write_l1_csv

        return write_l1_csv(self.table, path, self.meta)


def extract(frames, calibration=None, *, fps: float | None = None, d1_m: float = 0.04,
            t1_frame: int | None = None, progress: bool = False, fixed_side: str = "left",
            device_frame: str = "auto", start: int = 0, stop: int | None = None,
            keep_detections: bool = True, opencv_threads: int | None = 1,
            grey: str = "auto", films: str = "auto") -> ExtractionResult:
    r"""Extract l1(t) from a video or frame folder.

    Parameters
    ----------
    frames : str, Path, FrameSequence or (n, h, w) array
        The footage (see :func:`pipeline.frames.open_frames`).
    calibration : Calibration, optional
        Image -> device map. Default: detect the four pins (fixed-pin spacing = ``d1_m``).
        Give :func:`~pipeline.calibrate.calibration_from_scale` when the pins are out of frame.
    fps : float, optional
        Frame rate (1/s); default the container's. Required for frame folders.
    d1_m : float
        Fixed-pin spacing (m), default 0.04 (ignored if ``calibration`` is given).
    t1_frame : int, optional
        Manual T1 frame (t_s = 0 there); default: found from the film topology.
    progress : bool
        Show a tqdm progress bar.
    fixed_side : str
        Image side of the fixed pin pair (see :func:`pipeline.calibrate.order_pins`).
    device_frame : {"auto", "similarity", "homography"}
        Image -> device map from the pins.
    start, stop : int
        Frame range to process.
    keep_detections : bool
        Keep the per-frame :class:`~pipeline.detect.Detection` objects (for overlays).
    opencv_threads : int or None
        OpenCV worker threads while extracting (``cv2.setNumThreads``; the previous setting is
        restored on return). Default 1: the per-frame OpenCV calls work on small regions,
        where OpenCV's thread pool costs more CPU time than it saves (measured ~0.9 ms per
        frame); decoding still runs in its own thread. None leaves OpenCV's setting alone.
        The setting is process-wide while it lasts.
    grey : {"auto", "bgr"}
        Video files: grey from the decoder's luma plane where a check on frame 0 shows it is
        the grey image ("auto"), or always OpenCV's BGR frame converted to grey ("bgr"); see
        :class:`pipeline.frames.VideoFrames`. The sidecar's ``grey_source`` says which.
    films : {"auto", "dark", "bright"}
        Film polarity: found from the footage ("auto"), or films darker than the background
        ("dark", backlit) or brighter ("bright", reflected light) where "auto" misjudges it
        (the sidecar's ``appearance.dark_films`` says what was used).

    Returns
    -------
    ExtractionResult

    Raises
    ------
    InputError
        Unreadable input, unknown frame rate, pins not found, no T1 found.
    """

    import cv2

    from .detect import FILM_POLARITIES

    if films not in FILM_POLARITIES:
        raise ValueError(f"films must be one of {sorted(FILM_POLARITIES)}, not {films!r}")
    cv_threads0 = cv2.getNumThreads()
    if opencv_threads is not None:
        cv2.setNumThreads(int(opencv_threads))
    try:
        return _extract(frames, calibration, fps=fps, d1_m=d1_m, t1_frame=t1_frame,
                        progress=progress, fixed_side=fixed_side, device_frame=device_frame,
                        start=start, stop=stop, keep_detections=keep_detections, grey=grey,
                        films=films)
    finally:
        if opencv_threads is not None:
            cv2.setNumThreads(cv_threads0)


def _extract(frames, calibration, *, fps, d1_m, t1_frame, progress, fixed_side, device_frame,
             start, stop, keep_detections, grey, films) -> ExtractionResult:
    from . import __version__
    from .calibrate import (
        calibrate_frame,
        calibration_from_pins,
        find_pins_again,
    )
    from .detect import estimate_appearance
    from .frames import ArrayFrames, FrameSequence, open_frames
    from .outliers import frame_scatter
    from .t1 import T1NotFound, find_t1, manual_t1

    own = False
    gen = probe = None
    if isinstance(frames, (str, Path)):
        frames = open_frames(frames, fps=fps, grey=grey)
        own = True
    elif isinstance(frames, np.ndarray):
        frames = ArrayFrames(frames, fps=fps)
    elif not isinstance(frames, FrameSequence):
        raise TypeError("frames must be a path, a FrameSequence or an (n, h, w) array")
    try:
        src = str(frames.path)
        fps_given = fps is not None
        fps = float(fps) if fps is not None else frames.fps
        if fps is None or not (fps > 0 and math.isfinite(fps)):
            note = getattr(frames, "fps_note", "")
            raise InputError("frame rate unknown" + (f": {note}" if note else ""), where=src,
                             fix="give --fps (frames per second of the recording)")
        n_total = len(frames)
        # no stop given: read to the end, also past a frame count the container gives too low
        read_to = None if stop is None else min(int(stop), n_total)
        stop = n_total if stop is None else min(int(stop), n_total)
        start = int(start)
        if not 0 <= start < stop:
            raise InputError(f"empty frame range {start}..{stop}", where=src)
        first = frames[start]
        # --- calibration (pins at their final place: reference frames at the end)
        moving = False
        pins0 = None
        warnings: list[str] = []
        used = [start]  # the frame the pins were calibrated from
        # the last readable frame (pins at their final place); a truncated video is probed
        # backwards. Seeking costs as much as decoding ~16 frames (6-10 ms for 640x480
        # mp4v): it runs in a thread while the first frame's pins are measured here.
        probe = _LastFrame(frames, start, stop)
        probe.start()
        cal_first = cal_last = err = None
        if calibration is None:
            try:
                cal_first = calibrate_frame(first, d1_m, mode=device_frame,
                                            fixed_side=fixed_side, where=f"frame {start}")
            except InputError as exc:
                err = exc
        last_img, last_i = probe.result()
        # decoding starts now, in its thread (after the probe: they share the reader), while
        # the calibration and the appearance are measured here
        gen = frames.iter_frames(start, read_to, prefetch=_prefetch(first),
                                 unreadable="keep")
        head = next(gen, None)
        if calibration is None:
            if last_img is not None:
                # from the first frame's pins when they can be followed there (the fixed pair
                # in place, the sliding pair along the rod; ~1.3 ms instead of 3-4 ms for
                # 640x480, 2.4 instead of ~19 ms for 1280x960), else found afresh
                again = None
                if cal_first is not None:
                    try:
                        again = find_pins_again(last_img, cal_first.pins_px,
                                                cal_first.pin_radius_px, fixed_side=fixed_side)
                    except Exception:  # a shortcut only: whatever it trips on, detect afresh
                        again = None
                try:
                    if again is not None:
                        cal_last = calibration_from_pins(
                            again[0], d1_m, mode=device_frame, image_shape=last_img.shape[:2],
                            pin_radius_px=again[1], source=f"pins detected in frame {last_i}")
                    else:
                        cal_last = calibrate_frame(last_img, d1_m, mode=device_frame,
                                                   fixed_side=fixed_side,
                                                   where=f"frame {last_i}")
                except InputError as exc:
                    err = err or exc
            if cal_last is None and last_i > start:
                # no pins in the last frame (dark, occluded, out of focus): earlier frames,
                # read with the decoding thread stopped (they share the reader)
                gen.close()
                hit = _pins_further_back(frames, start, last_i, d1_m, device_frame,
                                         fixed_side)
                gen = frames.iter_frames(start, read_to, prefetch=_prefetch(first),
                                         unreadable="keep")
                head = next(gen, None)
                if hit is not None:
                    cal_last, last_img, last_i = hit
                elif cal_first is not None:
                    warnings.append(
                        f"pins found in frame {start} only (not in frame {last_i} nor in "
                        f"earlier frames near the end): calibrated from frame {start}; if the "
                        f"sliding pins move during the video, d2 and w are those of frame "
                        f"{start} and their motion is not tracked — check the overlay, or "
                        f"give --d2 / the calibration of a good frame")
            base = cal_last or cal_first
            if base is None:
                dark = getattr(frames, "dark_note", "")
                raise InputError(err.what + (f" ({dark})" if dark else ""),
                                 where=f"{src} {err.where}", fix=err.fix)
            # one frame's sub-pixel pins are good to a few hundredths of a pixel
            ref = [(last_i - start, base.pins_px)] if base is cal_last else []
            P = base.pins_px
            if cal_first is not None:
                pins0 = cal_first.pins_px
                moving = bool(np.max(np.linalg.norm(P - pins0, axis=1)) > 0.5)
            used = [start + i for i, _ in ref] or [start]
            calibration = calibration_from_pins(
                P, d1_m, mode=device_frame, image_shape=first.shape[:2],
                pin_radius_px=base.pin_radius_px,
                source=f"pins detected in {src}, frame {used[0]}")
        cal = calibration
        ref_img = last_img if last_img is not None else first
        app = estimate_appearance(ref_img, cal, films)
        snr = (app.amplitude - app.base) / app.noise if app.noise > 0 else math.inf
        if not app.traced:
            ref_i = last_i if last_img is not None else start
            warnings.append(
                f"no film could be traced in frame {ref_i}, where the film look "
                f"is measured: the film width and contrast used are fallback guesses (the films "
                f"too faint, blurred or hidden there), so rows may be lost or less accurate and "
                f"the contrast cannot be judged — check the overlay")
        elif snr < MIN_SNR:
            warnings.append(
                f"the films stand only {snr:.1f}x above the image noise (ridge peak / noise; "
                f"the benchmark's noisy look has 10, l1 RMS error 0.2 px; at 5-6.5 the audit "
                f"measured 0.33-0.43 px, about twice the l1_err_px estimates)")
        # --- detection loop
        it = gen if head is None else itertools.chain([head], gen)
        if progress:
            from tqdm.auto import tqdm

            it = tqdm(it, total=stop - start, desc=Path(src).name, unit="frame", leave=False,
                      mininterval=0.25)
        shifts: list = []
        rows_det, idxs, pins_flags, pins_seen = _detect_all(it, cal, app, pins0 if moving
                                                            else None, fixed_side, ref_img,
                                                            shifts)
        rest = _rest_place(rows_det, idxs, pins_flags, pins_seen, cal)
        if rest is not None and frames.stopped_at is None:
            # most post-T1 frames show the sliding pins at rest away from their calibrated
            # place (last frame blurred, or the rod moved again at the end): calibrate where
            # they rest and detect again
            gen.close()
            try:
                img = frames[rest]
                cal2 = calibrate_frame(img, cal.d1_m, mode=device_frame, fixed_side=fixed_side,
                                       where=f"frame {rest}")
            except InputError:
                cal2 = None
            if cal2 is not None and np.max(np.linalg.norm(
                    cal2.pins_px[2:] - pins_seen[idxs.index(rest)][2:], axis=1)) < 1.0:
                warnings.append(
                    f"the sliding pins rest in most post-T1 frames away from where they are in "
                    f"frame {used[0]} (blurred there, or the rod moved again at the end): "
                    f"calibrated from frame {rest}, where they rest")
                cal = calibration_from_pins(
                    cal2.pins_px, cal.d1_m, mode=device_frame, image_shape=first.shape[:2],
                    pin_radius_px=cal2.pin_radius_px,
                    source=f"pins detected in {src}, frame {rest}")
                app = estimate_appearance(img, cal, films)
                moving = pins0 is not None and bool(
                    np.max(np.linalg.norm(cal.pins_px - pins0, axis=1)) > 0.5)
                gen = frames.iter_frames(start, read_to, prefetch=_prefetch(first),
                                         unreadable="keep")
                it = gen
                if progress:
                    it = tqdm(it, total=stop - start, desc=Path(src).name + " (again)",
                              unit="frame", leave=False, mininterval=0.25)
                shifts = []
                rows_det, idxs, pins_flags, _ = _detect_all(it, cal, app, pins0 if moving
                                                            else None, fixed_side, img, shifts)
        note = _shift_note(shifts)
        if note:
            warnings.append(note)
        stopped_at = frames.stopped_at
        stop_reason = frames.stop_reason
        for note in (getattr(frames, "count_note", ""), getattr(frames, "dark_note", "")):
            if note:
                warnings.append(note)
        stray = getattr(frames, "ignored", [])
        if stray:
            warnings.append(f"{len(stray)} file(s) not named like the frames were left out: "
                            + ", ".join(p.name for p in stray))
        if not fps_given and getattr(frames, "rate_note", ""):
            warnings.append(frames.rate_note)
        fps_declared = fps
        stamps = dict(getattr(frames, "timestamps_ms", {}))
        fps, note, uneven = _frame_times(stamps, fps, fps_given)
        # uneven stamps (frames dropped): the frames' own times, not one every 1/fps
        clock = (_stamp_clock(stamps, fps, getattr(frames, "container_fps", None))
                 if uneven and _stamps_drop_frames(stamps, fps) else None)
        if clock is not None:
            note += "; t_s is taken from the time stamps (the frames' own times)"
        elif uneven:
            note += uneven
        fps_source = ("given" if fps_given else "from the container's time stamps"
                      if fps != fps_declared else getattr(frames, "fps_source", "given"))
        if note:
            warnings.append(note)
        # a stop short of the declared count that the count itself explains: an estimate one
        # frame long (duration x rate), or a count made at a declared rate the time stamps
        # corrected (WMV: 180 declared at 1000 fps for 90 frames at 500): the file ends there
        count_off = stopped_at is not None and _count_explains_stop(n_total, stopped_at, fps,
                                                                    fps_declared)
        unreadable = dict(frames.unreadable)
        if unreadable:
            named = "; ".join(list(unreadable.values())[:3])
            warnings.append(
                f"{len(unreadable)} frame file(s) could not be read and are kept as rows "
                f"flagged 'unreadable' ({named}{'; ...' if len(unreadable) > 3 else ''})")
    finally:
        if probe is not None:
            probe.join()  # it reads with the same reader: done before the reader is closed
        if gen is not None:
            gen.close()  # stops the decoding thread (an error above may have left it running)
        if own:
            frames.close()
    if not idxs:
        raise InputError("no frame could be read", where=src)
    # --- T1
    phase = np.array([d.phase for d in rows_det], dtype=object)
    signed = np.array([d.signed_l1_px for d in rows_det])
    if t1_frame is not None:
        t1 = manual_t1(t1_frame)
    else:
        if not any(d.found for d in rows_det):
            untraced = ("" if app.traced else "; not even in the frame where the film look is "
                        "measured could a film be traced, so the look is a guess (films too "
                        "faint or blurred there?)")
            if cal.has_pins:
                raise InputError(
                    f"no film network found in any of the {len(idxs)} frames (pins at "
                    f"{np.round(cal.pins_px, 1).tolist()} px, w = {cal.w:.4g}){untraced}",
                    where=src,
                    fix="compare these pin positions with the image: four other round "
                    "objects may have been taken for the pins (then give --scale PX_PER_M or "
                    "--calibration FILE); or the films are too faint or blurred to be seen; "
                    f"or their polarity was misjudged ({_polarity_hint(app)})")
            raise InputError(f"no film network found in any of the {len(idxs)} frames (no "
                             f"pins: films searched where they enter the image){untraced}",
                             where=src,
                             fix="check that the films are in the frame and visible; a frame "
                             "with the pins allows a pin calibration instead of --scale; or "
                             f"the films' polarity was misjudged ({_polarity_hint(app)})")
        try:
            t1 = find_t1(np.array(idxs), phase, signed)
        except T1NotFound as exc:
            found = [i for i, d in zip(idxs, rows_det, strict=True) if d.found]
            blind = ""
            if found and found[0] - idxs[0] >= BLIND_START_FRAMES:
                # (the T1 may have happened in the frames where nothing was seen)
                blind = (f"; no film network was found in frames {idxs[0]}-{found[0] - 1}, "
                         f"before the first frame where it was (too faint, blurred or dark "
                         f"there? or the films' polarity misjudged: {_polarity_hint(app)}): "
                         f"the T1 may lie in those frames")
            raise InputError(f"no T1 found ({exc}){blind}", where=src,
                             fix="give the frame of the T1 with --t1-frame N (negative if it "
                             "happened before the first frame)") from None
    t1_time_s = (t1.time_frames / fps if clock is None
                 else float(clock(t1.time_frames) - clock(0.0)))
    # --- table
    repeated = [int(i) for i in getattr(frames, "repeated", ())]
    table = _build_table(idxs, rows_det, pins_flags, cal, fps, t1,
                         None if count_off else stopped_at, clock, repeated)
    flagged = table.loc[table["flags"].str.contains("repeated_frame"), "frame"].tolist()
    if flagged:
        shown = ", ".join(map(str, flagged[:6])) + (", ..." if len(flagged) > 6 else "")
        warnings.append(
            f"{len(flagged)} frame(s) repeat the frame before them pixel for pixel while the "
            f"films move (frames {shown}): the recording repeated frames (a stutter, or a "
            f"frame-rate conversion); their rows are flagged 'repeated_frame', and if the "
            f"repeats were inserted, t_s after each is late by one frame interval (t_s counts "
            f"one frame per 1/fps) — check how the video was recorded or converted")
    spread = frame_scatter(table["t_s"].to_numpy() * fps, table["l1_px"].to_numpy(),
                           table["l1_err_px"].to_numpy(), table["ok"].to_numpy())
    if spread.erratic:
        warnings.append(
            f"l1 scatters from frame to frame by {spread.scatter_px:.2g} px (robust, against the "
            f"curve through each row's neighbours), {spread.ratio:.0f}x the vertex fits' own "
            f"error (median {spread.err_px:.2g} px; on clean footage about 2x, at most 7.5x in "
            f"the audits): the detector "
            f"switches between images of the films from frame to frame — films seen double "
            f"(the Plateau borders on both plates, with the camera close to the cell and off "
            f"its axis; a reflection) or pieces of other films. The ok rows are unreliable at "
            f"that level, and so may be the T1 instant: check the overlay; film from farther "
            f"away, with the camera centred over the device, or with one plate in focus")
    n_ok = int(table["ok"].sum())
    msg = (f"{len(table)} frames read at {fps:.6g} fps ({fps_source}), {n_ok} with l1; T1 at "
           f"frame {t1.frame} ({t1.method}, t = {t1_time_s:.6g} s from frame 0)")
    lost = _lost_reasons(table, t1.frame)
    if lost:
        msg += f"; {lost}"
    n_post = int((table["frame"] >= t1.frame).sum())
    if n_post >= FEW_OK_MIN_ROWS and n_ok < FEW_OK_FRACTION * n_post:
        warnings.append(
            f"only {n_ok} of the {n_post} frames from the T1 on have l1: whatever lost the "
            f"others (see the reasons in the message) may have spoilt the rows kept too — "
            f"check the overlay before fitting")
    if t1.n_gap >= (T1_GAP_WARN_LINE if t1.method == "old-film line" else T1_GAP_WARN):
        warnings.append(
            f"{t1.n_gap} frames around the T1 could not be measured (between the last frame "
            f"read before it and the first read after it): the T1 instant (frame {t1.frame}) is "
            f"interpolated across them, so every t_s may be off by up to {t1.n_gap + 1} frame "
            f"intervals — check the overlay; give --t1-frame if you know the frame")
    for w_ in warnings:
        msg += f"; WARNING: {w_}"
    if t1.n_gap and not any(w_.startswith(f"{t1.n_gap} frames around the T1")
                            for w_ in warnings):
        msg += (f"; {t1.n_gap} frame(s) just before it could not be measured: the T1 instant "
                f"is found across them ({t1.method}; give --t1-frame if you know it)")
    if stopped_at is not None and count_off:
        msg += (f"; the file ends at frame {stopped_at}, not at the {n_total} frames its "
                f"container declares (an estimate)")
    elif stopped_at is not None:
        msg += f"; reading stopped at frame {stopped_at} of {n_total} ({stop_reason})"
    synthetic = None
    sc = Path(src + ".synthetic.json")
    if not sc.exists():  # (a symbolic link to the video: the marker sits beside the target)
        sc = Path(str(Path(src).resolve()) + ".synthetic.json")
    if sc.exists():
        try:
            synthetic = bool(json.loads(sc.read_text()).get("synthetic", False))
        except (OSError, json.JSONDecodeError):
            synthetic = None
    meta = {
        "px_per_m": cal.px_per_m, "d1_m": cal.d1_m, "d2_m": cal.d2_m, "w": cal.w, "fps": fps,
        "fps_source": fps_source,
        "t_s_source": "frame / fps" if clock is None else "container time stamps",
        "t1_frame": int(t1.frame), "t1_time_s": t1_time_s, "t1_method": t1.method,
        "t1_gap_frames": int(t1.n_gap),
        "source": src, "grey_source": frames.grey_source, "n_frames": int(len(table)),
        "n_frames_expected": int(stop - start),
        "first_frame": int(start), "stopped_at": stopped_at, "stop_reason": stop_reason,
        "unreadable_frames": {str(k): v for k, v in unreadable.items()},
        "repeated_frames": repeated,
        "ignored_files": [p.name for p in getattr(frames, "ignored", [])],
        "n_ok": n_ok,
        "l1_frame_scatter_px": _finite_or_none(spread.scatter_px),
        "l1_err_median_px": _finite_or_none(spread.err_px),
        "pins_px": cal.pins_px.tolist() if cal.has_pins else None,
        "pins_m": cal.pins_m().tolist() if cal.has_pins else None,
        "pin_names": ["left-bottom", "left-top", "right-bottom", "right-top"],
        "calibration": cal.to_dict(), "appearance": asdict(app),
        "options": {"fixed_side": fixed_side, "device_frame": device_frame, "films": films,
                    "t1_frame_manual": t1_frame, "start": start, "stop": stop},
        "synthetic": synthetic, "foamt1_version": __version__, "warnings": warnings,
        "message": msg,
    }
    from . import detect
    from .compiled import mark_kernels_cached

    if detect.USE_COMPILED:
        mark_kernels_cached()  # (the detector's kernels are compiled and cached by now)
    return ExtractionResult(table=table, meta=meta, calibration=cal, appearance=app,
                            detections=tuple(rows_det) if keep_detections else (), t1=t1,
                            stopped_at=stopped_at, message=msg)


def _polarity_hint(app) -> str:
    """How the films were taken to look, and the option that says otherwise (for messages)."""
    if app.dark_films:
        return "taken as dark on a bright background: try --films bright"
    return "taken as bright on a dark background: try --films dark"


def _finite_or_none(v: float) -> float | None:
    """``v`` for the JSON sidecar (null where it could not be measured)."""
    return float(v) if math.isfinite(v) else None


#: while the sliding pins are tracked, a displacement of the whole image (the fixed pins moved
#: together) of at least this much (px) moves all four pins: a knock during the push left the
#: fixed pins behind, and 15 frames around the T1 without films (review H40)
FOLLOW_SHIFT_PX = 1.0

#: a video refused for want of a T1 whose first this many frames or more show no film network
#: says so (the T1 may lie among them: faint films growing stronger, review H40)
BLIND_START_FRAMES = 3

#: a table with l1 in fewer than this fraction of its frames from the T1 on (and at least
#: FEW_OK_MIN_ROWS such frames) gets a warning: in review H39's close-camera parallax cases the 9
#: of 120 rows left were all 13 % off (pins found 6-9 px off their centres)
FEW_OK_FRACTION = 0.5
FEW_OK_MIN_ROWS = 10

#: a T1 instant interpolated across at least this many unmeasured frames gets a warning (one
#: frame leaves it within the issue's +-1 frame; a 15-frame gap after a knock put it 3.6 frames
#: early, review H40) ...
T1_GAP_WARN = 2
#: ... or, where the old film's line (its steady shrinking) is extrapolated across them, this
#: many (gaps of 2-5 dropped frames left it within 0.33 frame in review H41's 12 cases)
T1_GAP_WARN_LINE = 6

#: an image found moved by at least this much (px; camera shake, a knock) gets a warning
SHIFT_WARN_PX = 1.0


def _shift_note(shifts: list) -> str:
    """A warning for ``(frame, (dx, dy))`` image displacements found by the pins' settled
    tests (sampled: every :data:`RECHECK_FRAMES` frames once the pins settled), or "" if none
    reaches :data:`SHIFT_WARN_PX`."""
    big = [(i, math.hypot(*d)) for i, d in shifts if math.hypot(*d) >= SHIFT_WARN_PX]
    if not big:
        return ""
    worst = max(b for _, b in big)
    return (f"the whole image moved (camera shake or a knock): by up to {worst:.1f} px in "
            f"{len(big)} of the frames whose pins were checked, first at frame {big[0][0]}; the "
            f"lengths are unaffected, the vertex positions in the device frame (x*_m, y*_m) "
            f"carry the movement")


def _lost_reasons(table, t1_frame: int) -> str:
    """"N post-T1 frame(s) without l1 (flag n, ...)" for the rows from the T1 frame on that
    are not ok, their flags counted (most frequent first; informative flags left out), or ""."""
    from collections import Counter

    post = table[(table["frame"] >= t1_frame) & ~table["ok"]]
    if post.empty:
        return ""
    count = Counter(f for fl in post["flags"] for f in fl.split(";")
                    if f and f not in ("traced", "short_l1"))
    why = ", ".join(f"{f} {n}" for f, n in count.most_common())
    return f"{len(post)} post-T1 frame(s) without l1" + (f" (flags: {why})" if why else "")


def _count_explains_stop(declared: int, stopped_at: int, fps: float,
                         fps_declared: float) -> bool:
    """Whether a video that stopped at frame ``stopped_at`` simply ends there: its container's
    count ``declared`` is an estimate (duration x rate, the duration rounded to 1 ms: one
    frame and the frames of a millisecond too many; Matroska at 2000 fps declared 92 for 90),
    or was made at a declared rate that the time stamps corrected (WMV: 180 declared at 1000
    fps for 90 frames at 500)."""
    slack = 1.0 + fps_declared / 1000.0
    return (declared - stopped_at <= slack
            or abs(declared * fps / fps_declared - stopped_at) <= slack)


def _stamp_arrays(stamps_ms: dict) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(frame indices, stamps in ms, steps in ms between consecutive frames)`` of
    ``{index: ms}``, in frame order."""
    i = np.array(sorted(stamps_ms), dtype=float)
    t = np.array([stamps_ms[k] for k in sorted(stamps_ms)], dtype=float)
    return i, t, np.diff(t)[np.diff(i) == 1]


def _stamps_drop_frames(stamps_ms: dict, fps: float) -> bool:
    """Whether uneven stamps look like dropped frames (every step forward by at least half a
    frame interval) rather than broken stamps (steps of 0 or back: OpenCV's stamps froze after
    a frame-size change in the input audit), which are not used as times."""
    steps = _stamp_arrays(stamps_ms)[2]
    return bool(steps.size) and bool(np.all(steps > 0.5 * 1000.0 / fps))


def _stamp_clock(stamps_ms: dict, fps: float, container_fps: float | None):
    """Frame index (may be fractional) -> time (s) from the container's time stamps
    (``{index: ms}``): linear between stamped frames, one frame every 1/fps beyond them. Stamps
    follow the container's rate; with another rate given (``--fps``: a playback-rate
    container) they are scaled by container / given rate. None with fewer than 2 stamps."""
    if len(stamps_ms) < 2:
        return None
    k, ms, _ = _stamp_arrays(stamps_ms)
    scale = (container_fps / fps) if container_fps else 1.0
    t = ms * 1e-3 * scale
    dt = 1.0 / fps

    def clock(x):
        x = np.asarray(x, dtype=float)
        out = np.interp(x, k, t)
        out = np.where(x < k[0], t[0] - (k[0] - x) * dt, out)
        return np.where(x > k[-1], t[-1] + (x - k[-1]) * dt, out)

    return clock


def _fits_interval(steps: np.ndarray, dt: float, whole_ms: bool) -> np.ndarray:
    """Which time-stamp steps (ms) are one frame interval ``dt`` (ms) apart: within a quarter
    interval, or, for stamps rounded to whole ms (Matroska), the floor or the ceiling of
    ``dt`` (600 fps: steps of 1 and 2 ms; 1000 fps: 1 ms only, so a 2 ms step is a frame
    dropped)."""
    ok = np.abs(steps - dt) <= 0.25 * dt + 1e-6
    if whole_ms:
        ok |= (steps >= math.floor(dt + 1e-6) - 1e-6) & (steps <= math.ceil(dt - 1e-6) + 1e-6)
    return ok


def _check_frame_times(stamps_ms: dict, fps: float, given: bool) -> tuple[float, str]:
    """The frame rate to use and a note ("" if none), from the container's time stamps of the
    frames read in order (:func:`_frame_times`, its two parts of an uneven-stamps note
    joined)."""
    fps, note, uneven = _frame_times(stamps_ms, fps, given)
    return fps, note + uneven


def _frame_times(stamps_ms: dict, fps: float, given: bool) -> tuple[float, str, str]:
    """``(frame rate to use, note, uneven)`` from the container's time stamps of the frames
    read in order (``{index: ms}``; AVI derives them from its rate, so they only ever agree
    with it). ``uneven`` is "" unless the stamps are uneven; it then holds the rest of the
    note, what that does to ``t_s`` at one frame every 1/fps (the caller times the rows by the
    stamps instead where they show dropped frames).

    Each step between consecutive frames' stamps is tested against the declared (or given)
    interval 1/fps (:func:`_fits_interval`). All steps fit: nothing to say. Otherwise:

    * most steps do not fit it, and all fit ONE other interval (their mean) — the declared
      rate is wrong (seen in WMV: 1000 fps declared for 2 ms stamps): that rate is used, where
      the stamps span at least 100 ms (the rate then good to 1 %) and the rate was not given
      (``--fps``: high-speed cameras store a playback rate, and their stamps follow it); else
      a note;
    * else the stamps are uneven — frames dropped, or a varying rate: ``t_s`` at one frame
      every 1/fps would be off, and the note says by how much (tested: every 9th frame dropped
      at 1000 fps, stamps 1 and 2 ms apart, had been taken for a rate of 889 fps: T_lambda
      27 % low). The extraction then times the rows by the stamps themselves where they show
      dropped frames (:func:`_stamps_drop_frames`, :func:`_stamp_clock`; the note says so).
    """
    if len(stamps_ms) < 6:
        return fps, "", ""
    i, t, steps = _stamp_arrays(stamps_ms)
    if not np.all(np.isfinite(t)):
        return fps, "", ""
    if steps.size < 5 or not float(t[-1] - t[0]) > 0:
        return fps, "", ""  # (no usable stamps: constant or decreasing)
    whole_ms = bool(np.all(np.abs(t - np.round(t)) < 1e-6))
    dt = 1000.0 / fps
    odd = ~_fits_interval(steps, dt, whole_ms)
    if not odd.any():
        return fps, "", ""
    b = float(np.polyfit(i, t, 1)[0])
    lag = (t - t[0]) - (i - i[0]) * dt  # the frames' own times against one every 1/fps
    # (most steps one declared interval apart: the rate is right and the others are drops)
    if b > 0 and odd.mean() > 0.5 and _fits_interval(steps, b, whole_ms).all():
        rate = 1000.0 / b
        if given:
            return fps, "", ""
        if float(t[-1] - t[0]) >= 100.0:
            return rate, (f"the container's frame rate ({fps:.6g} fps) disagrees with its "
                          f"frame time stamps (one every {b:.4g} ms): {rate:.6g} fps used; "
                          f"give --fps to set it"), ""
        return fps, (f"the container's frame rate ({fps:.6g} fps) may disagree with its frame "
                     f"time stamps (about one every {b:.3g} ms, {rate:.4g} fps, over too short "
                     f"a span to tell): {fps:.6g} fps used; give --fps to set it"), ""
    return fps, (f"the container's frame time stamps are uneven ({int(odd.sum())} of "
                 f"{steps.size} steps are not one frame of {dt:.4g} ms): frames were dropped "
                 f"or the rate varies"), (f"; t_s assumes one frame every {dt:.4g} ms and is "
                                          f"off by up to {float(np.max(np.abs(lag))):.3g} ms — "
                                          f"check the recording")


def _detect_all(it, cal, app, pins0, fixed_side: str, ref_img=None, shifts=None):
    """Detect every frame of ``it`` (``(index, frame)`` pairs), tracking the sliding pins from
    ``pins0`` (None: at the calibrated place throughout) until they settle at the calibrated
    place. Returns the detections, frame indices, per-frame pin flags ("" , "pins_moved" or
    "blank_frame": see :func:`_blank`, against ``ref_img``) and the pins used per frame (None
    where the calibration's). ``shifts`` (a list) receives ``(index, (dx, dy))`` for the frames
    where the whole image was found moved (:func:`pipeline.calibrate.sliding_pins_settled`)."""
    from .calibrate import calibrate_frame, image_shift, track_pins
    from .detect import Detection, detect_frame

    rows_det, idxs, pins_flags, pins_seen = [], [], [], []
    prior = before = None
    P = pins0
    P_prev = None
    offset = None  # the image's displacement found by the last settled test (None: in place)
    checked = -RECHECK_FRAMES if cal is not None and cal.has_pins else None
    ref_std: list = []  # (measured on first use: the pins are rarely not where expected)
    seen: list = []  # (the image's displacement, where a settled test found one)
    for n, (i, img) in enumerate(it):
        if img is None:
            # a frame file that could not be read (frame folders go on past it): a row of its
            # own, and the tracking starts again after it
            rows_det.append(Detection(phase="none", flags=("unreadable",)))
            idxs.append(i)
            pins_flags.append("")
            pins_seen.append(P)
            before = prior = None
            continue
        flag_pins = ""
        if P is None and checked is not None and n - checked >= RECHECK_FRAMES:
            # settled pins looked at again now and then: a rod moved after it settled (the next
            # run started, a knock) is tracked and flagged from here. (Looked for where the
            # image was last found: re-centred from a knock's distance, a pin crossed by a film
            # read 0.6-1.6 px off, and the rod passed for moving: review H41)
            checked = n
            at_rest, moved = _settled(img, cal, offset, seen)
            if at_rest:
                offset = moved
            elif _blank(img, ref_img, ref_std):
                flag_pins = "blank_frame"
            else:
                P = _pins_at(cal, offset).copy()
        if P is not None:
            # settled at the calibrated place, or where the image was last found? (sliding
            # pins re-centred from there; asked in every frame: a track that drifted off the
            # pins is caught here)
            at_rest, moved = _settled(img, cal, offset, seen)
            if at_rest:
                P = P_prev = None
                offset = moved
            elif _blank(img, ref_img, ref_std):
                # nothing to see (a dropped, black or white frame): the pins are not followed
                # through it, and the frame says why it has no films
                flag_pins = "blank_frame"
            else:
                guess = P if P_prev is None else P + (P - P_prev)
                # only the sliding pair moves; the fixed pins stay where they were found
                P_prev, P = P, track_pins(img, guess, cal.pin_radius_px, n_iter=1,
                                          which=(2, 3))
                if np.max(np.linalg.norm(P[2:] - guess[2:], axis=1)) >= FOLLOW_SHIFT_PX:
                    # the sliding pins jumped off their course: if the fixed pins moved with
                    # them, the whole image did (a knock, shake), and all four follow it
                    knock = image_shift(img, P, cal.pin_radius_px)
                    if knock is not None and math.hypot(*knock.tolist()) >= FOLLOW_SHIFT_PX:
                        P[:2] += knock
                        seen.append(knock)  # (the jump itself: the calibration may be after it)
                        P_prev = P_prev + knock  # (the rod's own velocity carries on)
                flag_pins = "pins_moved"
                if np.max(np.linalg.norm(P - guess, axis=1)) > cal.pin_radius_px:
                    # lost (fast rod, small pins): find them again
                    try:
                        P = calibrate_frame(img, cal.d1_m, mode="similarity",
                                            fixed_side=fixed_side).pins_px
                    except InputError:
                        P = cal.pins_px.copy()
                    P_prev = None
        det = detect_frame(img, cal, app, prior, before, pins_px=_pins_used(P, cal, offset))
        if (not det.found and P is None and checked is not None and checked != n
                and not flag_pins):
            # films lost with the pins at rest: the image may have moved (a knock) farther
            # than the search around the pins reaches; looked at now, not at the next check
            # (which stays where it was)
            at_rest, moved = _settled(img, cal, offset, seen)
            if at_rest and ((moved is None) != (offset is None) or (
                    moved is not None and not np.array_equal(moved, offset))):
                offset = moved
                det = detect_frame(img, cal, app, prior, before,
                                   pins_px=_pins_used(P, cal, offset))
        if seen:
            if shifts is not None:
                shifts.append((i, tuple(seen[-1].tolist())))
            seen.clear()
        if not flag_pins and not det.found and _blank(img, ref_img, ref_std):
            flag_pins = "blank_frame"
        rows_det.append(det)
        idxs.append(i)
        pins_flags.append(flag_pins)
        pins_seen.append(P)
        if det.found:
            before, prior = prior, det
        else:
            before = prior = None
    return rows_det, idxs, pins_flags, pins_seen


def _pins_used(P, cal, offset):
    """The pins a frame is detected with: the tracked ones (``P``, sliding pins moving), or the
    calibration's moved by the image's displacement ``offset`` (a knock, shake) where one was
    found, else None (the calibration's)."""
    if P is not None or offset is None:
        return P
    return _pins_at(cal, offset)


def _pins_at(cal, offset):
    """The calibration's pins where the image was last found (moved by ``offset``, or not)."""
    return cal.pins_px if offset is None else cal.pins_px + offset


def _settled(img, cal, offset, seen: list) -> tuple[bool, np.ndarray | None]:
    """Whether the sliding pins are at rest (:func:`pipeline.calibrate.sliding_pins_settled`),
    tested from where the image was last found (``offset``, None: in place), or else from the
    calibrated place (the image knocked back): one round of re-centring from a knock's distance
    away is not reliable (a pin crossed by a film read 0.6-1.6 px off, review H41). Returns
    that and the image's displacement then (None: in place, within the tests' 0.3 px); a new
    displacement found is appended to ``seen`` (for the warning)."""
    from .calibrate import sliding_pins_settled

    found: list = []
    if sliding_pins_settled(img, _pins_at(cal, offset), cal.pin_radius_px, shifts=found):
        moved = offset if not found else found[-1] if offset is None else offset + found[-1]
    elif offset is not None and sliding_pins_settled(img, cal.pins_px, cal.pin_radius_px,
                                                     shifts=found):
        moved = found[-1] if found else None
    else:
        return False, offset
    if moved is not None and math.hypot(*moved.tolist()) < 0.3:
        moved = None
    if found:
        seen.append(np.zeros(2) if moved is None else moved)
    return True, moved


def _rest_place(dets, idxs, pins_flags, pins_seen, cal, *, tol_px: float = 0.5,
                away_px: float = 0.3, min_fraction: float = 0.5) -> int | None:
    """A frame where the sliding pins rest, if they rest away from the calibrated place (by
    more than ``away_px``, the tolerance of :func:`pipeline.calibrate.pins_settled`) in at
    least ``min_fraction`` of the post-T1 frames (tracked positions within ``tol_px`` of the
    median of the flagged frames' positions); None if they settle there as they should.
    """
    post = [r for r, d in enumerate(dets) if d.phase == "post"]
    if len(post) < 5:
        return None
    flagged = [r for r in post if pins_flags[r] == "pins_moved" and pins_seen[r] is not None]
    if len(flagged) < min_fraction * len(post):
        return None
    S = np.stack([pins_seen[r][2:].ravel() for r in flagged])
    med = np.median(S, axis=0)
    near = np.max(np.abs(S - med), axis=1) < tol_px
    if near.sum() < min_fraction * len(post):
        return None
    if np.max(np.linalg.norm(med.reshape(2, 2) - cal.pins_px[2:], axis=1)) < away_px:
        return None
    cand = [r for r, k in zip(flagged, near.tolist(), strict=True) if k]
    # the one nearest the median
    d = [float(np.max(np.abs(pins_seen[r][2:].ravel() - med))) for r in cand]
    return int(idxs[cand[int(np.argmin(d))]])


#: frames between two checks that settled sliding pins are still at their calibrated place
RECHECK_FRAMES = 10

#: a frame whose grey-level standard deviation is below this fraction of the calibration
#: frame's is "blank" (black, white or dropped: a uniform frame keeps only the sensor noise)
BLANK_STD_FRACTION = 0.1


def _blank(img, ref_img, cache: list) -> bool:
    """Whether ``img`` is nearly uniform next to ``ref_img`` (:data:`BLANK_STD_FRACTION`);
    ``cache`` keeps the reference's standard deviation once measured."""
    import cv2

    if ref_img is None:
        return False
    # every 8th row (a view OpenCV takes as it is): ~20 us instead of ~0.2 ms for 640x480
    if not cache:
        cache.append(float(cv2.meanStdDev(ref_img[::8])[1][0, 0]))
    return float(cv2.meanStdDev(img[::8])[1][0, 0]) < BLANK_STD_FRACTION * cache[0]


#: below this film contrast-to-noise ratio (ridge peak above background / ridge noise) a
#: video gets a warning: l1 errors exceed the 0.3 px target (session-6 audit: 0.33 px at 6.5,
#: 0.43 px at 5.1; 0.20 px at 10.2, the benchmark's noisy look)
MIN_SNR = 8.0


class _LastFrame(threading.Thread):
    """Read the last readable frame of ``frames[start:stop]`` in a thread (probing backwards
    at 90, 75, 50, 25 % of the range if the end cannot be decoded)."""

    def __init__(self, frames, start: int, stop: int):
        super().__init__(name="foamt1-last-frame", daemon=True)
        self.frames, self.start_, self.stop_ = frames, start, stop
        self.img, self.i, self.exc = None, start, None

    def run(self) -> None:
        start, stop = self.start_, self.stop_
        try:
            tried = set()
            for frac in (1.0, 0.9, 0.75, 0.5, 0.25):
                i = start + int(round(frac * (stop - 1 - start)))
                end = getattr(self.frames, "known_end", None)
                if end is not None and i >= end and end - 1 not in tried:
                    # the stream was found to end earlier (a frame count declared too high):
                    # its last frame rather than fractions of a range it does not have
                    i = end - 1
                if i <= start:
                    break
                if i in tried:
                    continue
                tried.add(i)
                try:
                    self.img, self.i = self.frames[i], i
                    break
                except InputError:
                    continue
        except BaseException as exc:  # re-raised by result()
            self.exc = exc

    def result(self) -> tuple[np.ndarray | None, int]:
        self.join()
        if self.exc is not None:
            raise self.exc
        return self.img, self.i


def _pins_further_back(frames, start: int, last_i: int, d1_m: float, device_frame: str,
                       fixed_side: str):
    """``(calibration, frame, index)`` from the first of the frames at 90, 75, 50 and 25 % of
    ``start..last_i`` (then 2 and 5 frames before ``last_i``) whose pins are found, or None."""
    from .calibrate import calibrate_frame

    tried = set()
    cands = [last_i - 2, last_i - 5] + [start + int(round(f * (last_i - start)))
                                        for f in (0.9, 0.75, 0.5, 0.25)]
    for i in cands:
        if i <= start or i in tried:
            continue
        tried.add(i)
        try:
            img = frames[i]
            return calibrate_frame(img, d1_m, mode=device_frame, fixed_side=fixed_side,
                                   where=f"frame {i}"), img, i
        except InputError:
            continue
    return None


def _prefetch(frame: np.ndarray, budget_bytes: int = 64 << 20) -> int:
    """Frames decoded ahead: enough to keep decoding while the calibration runs (~30 ms, 50-100
    frames of 640x480), within ``budget_bytes`` of memory."""
    return int(min(256, max(8, budget_bytes // max(frame.nbytes, 1))))


#: a repeated frame counts as a repeat of the recording (not a scene at rest) where the film
#: length measured on the frames either side of it differs by more than this (px)
REPEAT_MOVING_PX = 0.2


def _repeats_while_moving(idxs, repeated, length) -> list[int]:
    """Rows (positions in ``idxs``) of the frames in ``repeated`` (equal pixel for pixel to
    the frame before them) around which the films move. A run of repeats (a frame and its
    copies after it) is judged as one: the lengths ``length`` (px; l1, or the old film's
    before the T1) of the rows before and after the run differ by more than
    :data:`REPEAT_MOVING_PX` (at the end of the table, the two rows before it). A camera's
    noise makes two real frames differ; identical frames of a scene at rest (noise-free
    SYNTHETIC footage) are left alone: their time is as good as the frame's."""
    rows = {int(i): r for r, i in enumerate(idxs)}
    rep = sorted(r for r in (rows.get(int(i)) for i in repeated) if r)
    L = np.asarray(length, dtype=float)
    out = []
    k = 0
    while k < len(rep):
        j = k
        while j + 1 < len(rep) and rep[j + 1] == rep[j] + 1:
            j += 1
        first, last = rep[k], rep[j]
        a, b = (first - 1, last + 1) if last + 1 < len(L) else (first - 2, first - 1)
        if a >= 0 and abs(L[b] - L[a]) > REPEAT_MOVING_PX:  # (NaN: not known to move)
            out.extend(range(first, last + 1))
        k = j + 1
    return out


def _build_table(idxs, dets, pins_flags, cal, fps, t1, stopped_at=None, clock=None,
                 repeated=()):
    """The l1 table (:data:`pipeline.l1table.L1_COLUMNS`). Besides the detections' flags:
    ``topology`` (a post-T1 frame that looks pre-T1), ``before_stop`` (the last frame read
    before a video stopped part-way, which the decoder may have filled only in part: 2.3 px
    off in the input audit), ``repeated_frame`` (a frame in ``repeated``, equal pixel for pixel
    to the one before it, where the films move: :func:`_repeats_while_moving`) and ``jump``
    (an ok row off the curve through its neighbours: :mod:`pipeline.outliers`), each making the
    row not ok."""
    import pandas as pd

    from .detect import BAD_FLAGS
    from .l1table import L1_COLUMNS
    from .outliers import jump_rows

    n = len(idxs)
    cols = {k: np.full(n, np.nan) for k in ("l1_px", "l1_m", "l1_arc_px", "l1_arc_m",
                                             "l1_err_px", "xl_px", "yl_px", "xr_px", "yr_px",
                                             "xl_m", "yl_m", "xr_m", "yr_m", "l_old_px")}
    phase = [d.phase for d in dets]
    post = [r for r, ph in enumerate(phase) if ph == "post"]
    pre = [r for r, ph in enumerate(phase) if ph == "pre"]
    if pre:
        cols["l_old_px"][pre] = [dets[r].l_old_px for r in pre]
    if post:
        # image -> device for every post-T1 vertex and centreline point in one call each
        V = np.stack([dets[r].vertices for r in post])
        Vm = cal.to_device(V.reshape(-1, 2)).reshape(-1, 2, 2)
        cls = [dets[r].centreline for r in post]
        cl_all = cal.to_device(np.concatenate(cls))
        seg = np.hypot(*np.diff(cl_all, axis=0).T)
        ends = np.cumsum([len(c) for c in cls])
        starts = ends - np.array([len(c) for c in cls])
        cols["l1_arc_m"][post] = [float(np.sum(seg[a:b - 1]))
                                  for a, b in zip(starts.tolist(), ends.tolist(), strict=True)]
        cols["l1_m"][post] = np.linalg.norm(Vm[:, 1] - Vm[:, 0], axis=1)
        cols["l1_px"][post] = [dets[r].l1_px for r in post]
        cols["l1_arc_px"][post] = [dets[r].l1_arc_px for r in post]
        cols["l1_err_px"][post] = [dets[r].l1_err_px for r in post]
        for j, (a, b) in enumerate((("xl", "yl"), ("xr", "yr"))):
            cols[a + "_px"][post], cols[b + "_px"][post] = V[:, j, 0], V[:, j, 1]
            cols[a + "_m"][post], cols[b + "_m"][post] = Vm[:, j, 0], Vm[:, j, 1]
    ok = np.zeros(n, bool)
    flags = []
    bad_flags = BAD_FLAGS | {"topology", "before_stop"}
    t1f = t1.frame
    for r, (i, d, pf, ph) in enumerate(zip(idxs, dets, pins_flags, phase, strict=True)):
        fl = list(d.flags)
        if pf:
            fl.append(pf)
        if stopped_at is not None and i == stopped_at - 1:
            fl.append("before_stop")
        before_t1 = i < t1f
        if before_t1 and "pre_t1" not in fl:
            fl.append("pre_t1")
        if ph == "pre" and not before_t1:
            fl.append("topology")
        ok[r] = ph == "post" and bad_flags.isdisjoint(fl)
        if ph == "none" and not fl:
            fl.append("no_films")
        flags.append(";".join(dict.fromkeys(fl)))
    for r in _repeats_while_moving(idxs, repeated, np.where(np.isnan(cols["l1_px"]),
                                                          cols["l_old_px"], cols["l1_px"])):
        ok[r] = False
        flags[r] = ";".join(filter(None, (flags[r], "repeated_frame")))
    frame = np.asarray(idxs, dtype=int)
    t_s = (frame / fps - t1.time_frames / fps if clock is None
           else clock(frame.astype(float)) - clock(t1.time_frames))
    # (after every other flag: the neighbours a row is compared with are the ok rows)
    for r in np.flatnonzero(jump_rows(t_s * fps, cols["l1_px"], cols["l1_err_px"], ok)):
        ok[r] = False
        flags[r] = ";".join(filter(None, (flags[r], "jump")))
    data = {"frame": frame, "t_s": t_s, **cols, "ok": ok,
            "flags": flags}
    return pd.DataFrame({k: data[k] for k in L1_COLUMNS})
