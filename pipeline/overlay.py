"""Overlays a person can check by eye: frames with the detected pins, films, vertices and l1.

:func:`overlay_strip` writes a PNG grid of a few frames (before, at and after the T1, to the
end); :func:`overlay_video` writes the whole annotated video. Colours: pins cyan, lateral-film
fits green, central film (new film l1 / old film before the T1) magenta, vertices red crosses.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np


def annotate(img: np.ndarray, det, calibration=None, text: str = "") -> np.ndarray:
    """BGR copy of ``img`` with one frame's detection drawn on it."""
    import cv2

    g = img
    if g.dtype != np.uint8:
        g = np.clip(g.astype(np.float32) / max(float(g.max()), 1.0) * 255, 0, 255)
        g = g.astype(np.uint8)
    out = cv2.cvtColor(g, cv2.COLOR_GRAY2BGR) if g.ndim == 2 else g.copy()
    sh = 4
    S = float(1 << sh)

    def P(p):
        return (int(round(p[0] * S)), int(round(p[1] * S)))

    if calibration is not None and calibration.has_pins:
        r = calibration.pin_radius_px if math.isfinite(calibration.pin_radius_px) else 6.0
        for p in calibration.pins_px:
            cv2.circle(out, P(p), int(r * S), (255, 255, 0), 1, cv2.LINE_AA, sh)
    if det is not None:
        from .detect import _POST_V, _PRE_V

        vidx = _POST_V if det.phase == "post" else _PRE_V
        for k, f in enumerate(det.branches[:4]):
            if f is None or not det.found:
                continue
            a0, _ = f.local(det.vertices[vidx[k]])
            pts = f.points(np.linspace(a0, f.a_hi, 16))
            cv2.polylines(out, [np.array([P(q) for q in pts], np.int32).reshape(-1, 1, 2)],
                          False, (0, 200, 0), 1, cv2.LINE_AA, sh)
        if det.found and len(det.centreline) >= 2:
            cv2.polylines(out, [np.array([P(q) for q in det.centreline], np.int32)
                                .reshape(-1, 1, 2)], False, (255, 0, 255), 1, cv2.LINE_AA, sh)
        if det.found:
            for v in det.vertices:
                c = P(v)
                d = int(5 * S)
                cv2.line(out, (c[0] - d, c[1]), (c[0] + d, c[1]), (0, 0, 255), 1, cv2.LINE_AA, sh)
                cv2.line(out, (c[0], c[1] - d), (c[0], c[1] + d), (0, 0, 255), 1, cv2.LINE_AA, sh)
    if text:
        y = 16
        for line in text.split("\n"):
            cv2.putText(out, line, (6, y), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (0, 0, 0), 3,
                        cv2.LINE_AA)
            cv2.putText(out, line, (6, y), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (255, 255, 255), 1,
                        cv2.LINE_AA)
            y += 16
    return out


def _label(row, det) -> str:
    t = row["t_s"]
    s = f"frame {int(row['frame'])}  t = {t * 1e3:+.2f} ms"
    if np.isfinite(row["l1_m"]):
        s += f"\nl1 = {row['l1_m'] * 1e3:.3f} mm ({row['l1_px']:.2f} px)"
    if row["flags"]:
        s += f"\n{row['flags']}"
    return s


def pick_frames(result, n: int = 6) -> list[int]:
    """Row positions to show: the last pre-T1 frame, the T1 frame, then spread to the end;
    where post-T1 frames have no l1 (not ok), the first and the last of them take the place
    of spread ones (with ``n >= 4``): they are what a person checking the extraction should
    see."""
    tab = result.table
    fr = tab["frame"].to_numpy()
    t1 = result.t1.frame if result.t1 is not None else int(fr[0])
    # (frames whose file could not be read have nothing to show)
    readable = ~tab["flags"].astype(str).str.contains("unreadable").to_numpy()
    post = np.nonzero((fr >= t1) & readable)[0]
    pre = np.nonzero((fr < t1) & readable)[0]
    picks = []
    if pre.size:
        picks.append(int(pre[-1]))
    lost = post[~tab["ok"].to_numpy(bool)[post]].tolist() if n >= 4 else []
    lost = list(dict.fromkeys(lost[:1] + lost[-1:]))
    if post.size:
        k = max(n - len(picks) - len(lost), 1)
        # denser near the T1, where things move fast
        q = (np.linspace(0, 1, k) ** 2 * (post.size - 1)).round().astype(int)
        spread = [int(post[j]) for j in q]
        picks += lost + [r for r in spread if r not in lost]
    return sorted(dict.fromkeys(picks))[:n]


def overlay_strip(frames, result, path, *, n: int = 6, fps: float | None = None,
                  max_tile_width: int = 480) -> Path:
    """Write a PNG grid (3 columns) of ``n`` annotated frames.

    Parameters
    ----------
    frames : path or FrameSequence
        The footage the result was extracted from.
    result : ExtractionResult
        Needs ``detections`` (``extract(..., keep_detections=True)``, the default).
    path : str or Path
        PNG to write (atomically).
    """
    import cv2

    from .atomic import atomic_path
    from .frames import FrameSequence, open_frames

    own = not isinstance(frames, FrameSequence)
    fs = open_frames(frames, fps=fps) if own else frames
    try:
        tiles = []
        tab = result.table
        for r in pick_frames(result, n):
            row = tab.iloc[r]
            img = fs[int(row["frame"])]
            det = result.detections[r] if result.detections else None
            tile = annotate(img, det, result.calibration, _label(row, det))
            if tile.shape[1] > max_tile_width:
                s = max_tile_width / tile.shape[1]
                tile = cv2.resize(tile, (max_tile_width, int(round(tile.shape[0] * s))),
                                  interpolation=cv2.INTER_AREA)
            tiles.append(tile)
    finally:
        if own:
            fs.close()
    if not tiles:
        raise ValueError("nothing to draw: the result has no frames")
    h, w = tiles[0].shape[:2]
    cols = min(3, len(tiles))
    rows = int(math.ceil(len(tiles) / cols))
    grid = np.full((rows * h, cols * w, 3), 255, np.uint8)
    for i, t in enumerate(tiles):
        y, x = divmod(i, cols)
        grid[y * h:y * h + t.shape[0], x * w:x * w + t.shape[1]] = t
    path = Path(path)
    ok, buf = cv2.imencode(".png", grid)
    if not ok:
        raise RuntimeError("PNG encoding failed")
    with atomic_path(path) as tmp:
        tmp.write_bytes(buf.tobytes())
    return path


def overlay_video(frames, result, path, *, fps: float | None = None) -> Path:
    """Write the whole footage annotated, as an MJPG .avi (atomically)."""
    import cv2

    from .atomic import atomic_path
    from .frames import FrameSequence, open_frames

    own = not isinstance(frames, FrameSequence)
    fs = open_frames(frames, fps=fps) if own else frames
    path = Path(path)
    tab = result.table
    pos = {int(f): i for i, f in enumerate(tab["frame"].to_numpy())}
    rate = float(result.meta.get("fps") or fps or 25.0)
    try:
        with atomic_path(path, suffix=".avi") as tmp:
            h, w = fs.frame_shape
            vw = cv2.VideoWriter(str(tmp), cv2.VideoWriter_fourcc(*"MJPG"), rate, (w, h), True)
            if not vw.isOpened():
                raise RuntimeError(f"cannot write {path}")
            try:
                for i, img in fs.iter_frames(unreadable="keep"):
                    r = pos.get(i)
                    if r is None:
                        continue
                    if img is None:  # an unreadable frame file: a black frame with its label
                        img = np.zeros((h, w), np.uint8)
                    det = result.detections[r] if result.detections else None
                    vw.write(annotate(img, det, result.calibration, _label(tab.iloc[r], det)))
            finally:
                vw.release()
    finally:
        if own:
            fs.close()
    return path
