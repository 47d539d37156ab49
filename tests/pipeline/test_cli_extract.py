"""``foamt1 extract``: one input, batches with bad files, fatal errors."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest

from pipeline import synthetic as sy
from pipeline.cli import main

FPS = 400.0


@pytest.fixture(scope="module")
def videos(tmp_path_factory):
    d = tmp_path_factory.mktemp("cli")
    t = (np.arange(12) + 0.5) / FPS
    a = d / "synthetic_a.avi"
    sy.render_experiment(sy.demo_shapes(tau_s=0.02), t, path=a, fps=FPS, width_px=320,
                         pre_t1_s=3 / FPS)
    frames = d / "synthetic_frames"
    sy.render_experiment(sy.demo_shapes(tau_s=0.02), t, path=frames, fps=FPS, width_px=320,
                         codec="png-folder", look="reflected", pre_t1_s=3 / FPS)
    return a, frames


def test_single_input(videos, tmp_path, capsys):
    a, _ = videos
    out = tmp_path / "l1.csv"
    rc = main(["extract", str(a), "-o", str(out), "--overlay", str(tmp_path / "o.png"),
               "--no-progress", "--save-calibration", str(tmp_path / "cal.json")])
    assert rc == 0
    df = pd.read_csv(out)
    meta = json.loads(out.with_suffix(".json").read_text())
    assert df.ok.sum() == 12 and meta["t1_frame"] == 3
    assert (tmp_path / "o.png").stat().st_size > 1000
    # the saved calibration is reusable, e.g. for a crop of the same set-up
    rc = main(["extract", str(a), "-o", str(tmp_path / "l1b.csv"), "--no-progress",
               "--calibration", str(tmp_path / "cal.json")])
    assert rc == 0
    df2 = pd.read_csv(tmp_path / "l1b.csv")
    np.testing.assert_allclose(df2.l1_m, df.l1_m, rtol=1e-3)
    # grey from the luma plane (MJPG: full range) by default, --grey bgr forces OpenCV's BGR
    assert meta["grey_source"] == "luma plane (full range)"
    rc = main(["extract", str(a), "-o", str(tmp_path / "l1c.csv"), "--no-progress",
               "--grey", "bgr"])
    assert rc == 0
    meta3 = json.loads((tmp_path / "l1c.json").read_text())
    assert meta3["grey_source"].startswith("BGR")
    np.testing.assert_allclose(pd.read_csv(tmp_path / "l1c.csv").l1_px, df.l1_px, atol=0.05)


def test_batch_with_bad_files(videos, tmp_path, capsys):
    a, frames = videos
    bad = tmp_path / "broken.avi"
    bad.write_bytes(b"not a video")
    out = tmp_path / "batch"
    rc = main(["extract", str(a), str(bad), str(frames), str(tmp_path / "gone.mp4"),
               "--fps", str(FPS), "-o", str(out), "--no-progress"])
    assert rc == 1  # some failed, not all
    summ = pd.read_csv(out / "summary.csv")
    assert list(summ.status) == ["ok", "failed", "ok", "failed"]
    assert (out / "synthetic_a.csv").exists() and (out / "synthetic_frames.csv").exists()
    assert not (out / "broken.csv").exists()
    err = capsys.readouterr().err
    assert "broken.avi" in err and "gone.mp4" in err


def test_fatal_cases(tmp_path, capsys):
    blank = tmp_path / "blank"
    blank.mkdir()
    import cv2

    for i in range(4):
        cv2.imwrite(str(blank / f"{i}.png"), np.full((60, 80), 120, np.uint8))
    out = tmp_path / "x.csv"
    assert main(["extract", str(blank), "-o", str(out), "--no-progress"]) == 2
    assert "--fps" in capsys.readouterr().err
    assert main(["extract", str(blank), "--fps", "100", "-o", str(out), "--no-progress"]) == 2
    assert "--scale" in capsys.readouterr().err
    assert main(["extract", str(blank), "--fps", "100", "--scale", "1000", "-o", str(out),
                 "--no-progress"]) == 2
    assert "no film network found" in capsys.readouterr().err
    assert not out.exists()  # never a half-written CSV
    with pytest.raises(SystemExit):
        main(["extract", "-o", str(out)])
