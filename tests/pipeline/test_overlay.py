"""Overlays: the PNG strip and the annotated video show what was detected."""

from __future__ import annotations

import cv2
import numpy as np

from pipeline import synthetic as sy
from pipeline.extract import extract
from pipeline.frames import open_frames
from pipeline.overlay import annotate, overlay_strip, overlay_video, pick_frames


def test_strip_and_video(tmp_path):
    fps = 400.0
    t = (np.arange(14) + 0.5) / fps
    path = tmp_path / "synthetic_ov.avi"
    sy.render_experiment(sy.demo_shapes(tau_s=0.02), t, path=path, fps=fps, width_px=320,
                         pre_t1_s=3 / fps)
    res = extract(path)
    picks = pick_frames(res, 6)
    assert res.t1.frame - 1 in picks and res.t1.frame in picks  # around the T1
    png = overlay_strip(path, res, tmp_path / "ov.png", n=6)
    img = cv2.imread(str(png))
    assert img.shape == (2 * 240, 3 * 320, 3)
    # red vertex crosses drawn where the vertices were found (first post-T1 tile)
    tile = img[:240, 320:640]
    r = res.table.iloc[res.t1.frame]
    x, y = int(round(r.xl_px)), int(round(r.yl_px))
    patch = tile[y - 3:y + 4, x - 3:x + 4].astype(int)
    assert np.any((patch[..., 2] > 200) & (patch[..., 1] < 80) & (patch[..., 0] < 80))
    vid = overlay_video(path, res, tmp_path / "ann.avi")
    with open_frames(vid) as f:
        assert len(f) == len(res.table)


def test_annotate_without_detection_keeps_image():
    g = np.full((40, 50), 90, np.uint8)
    out = annotate(g, None, None, "")
    assert out.shape == (40, 50, 3) and np.all(out == 90)


def test_strip_shows_the_first_and_last_post_t1_frames_without_l1(tmp_path):
    import dataclasses

    fps = 400.0
    t = (np.arange(30) + 0.5) / fps
    truth, frames = sy.render_frames(sy.demo_shapes(tau_s=0.02), t, fps=fps, width_px=320,
                                     pre_t1_s=3 / fps)
    res = extract(frames, fps=fps)
    base = pick_frames(res, 6)
    tab = res.table.copy()
    bad = [13, 17, 22]  # rows no spread pick lands on
    assert not set(bad) & set(base)
    tab.loc[bad, "ok"] = False
    tab.loc[bad, "flags"] = "jump"
    picks = pick_frames(dataclasses.replace(res, table=tab), 6)
    assert len(picks) == 6 and 13 in picks and 22 in picks and 17 not in picks
    assert res.t1.frame - 1 in picks and res.t1.frame in picks
    # every frame with l1: the spread picks as before
    assert pick_frames(res, 6) == base
