"""Stage one on SYNTHETIC videos with burned-in camera overlays, against the exact truth.

High-speed camera software can burn text into the frames: a timestamp, a frame counter, the
camera's name, a scale bar. This renders the analytic test shapes (:mod:`pipeline.synthetic`,
640x480, 500 fps, 150 post-T1 frames) as a PNG frame folder, draws an overlay on every frame
with OpenCV, extracts l1 and scores the ok rows against the truth (RMS / max error, rows
more than 1.5 px off, T1 frame). Nothing is tuned on these cases.

Usage: ``.venv/bin/python benchmarks/check_overlays.py [--keep DIR]`` (``--keep``: render into
DIR and leave the frames there).
"""

from __future__ import annotations

import glob
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

FPS = 500.0


def _timestamp_box(img, i, cv2):  # white text on a black box, top left
    cv2.rectangle(img, (0, 0), (330, 28), 0, -1)
    cv2.putText(img, f"T= {i / FPS * 1e3:8.3f} ms  #{i:05d}", (4, 20),
                cv2.FONT_HERSHEY_SIMPLEX, 0.6, 255, 1, cv2.LINE_AA)


def _counter_bottom(img, i, cv2):
    cv2.putText(img, f"{i:06d}  0.{i * 2:04d}s  camera v2512", (10, img.shape[0] - 10),
                cv2.FONT_HERSHEY_SIMPLEX, 0.55, 255, 2, cv2.LINE_AA)


def _scale_bar(img, i, cv2):
    h, w = img.shape[:2]
    cv2.rectangle(img, (w - 140, h - 30), (w - 40, h - 24), 0, -1)
    cv2.putText(img, "1 cm", (w - 110, h - 35), cv2.FONT_HERSHEY_SIMPLEX, 0.5, 0, 1,
                cv2.LINE_AA)


def _round_glyphs(img, i, cv2):  # dark 'O' and '0' glyphs above the pins
    cv2.putText(img, "O0O0O0 000 OOO", (150, 40), cv2.FONT_HERSHEY_SIMPLEX, 1.0, 0, 2,
                cv2.LINE_AA)


def _text_across_films(img, i, cv2):
    cv2.putText(img, f"t={i / FPS * 1e3:7.2f}ms", (200, 330), cv2.FONT_HERSHEY_SIMPLEX, 0.9,
                0, 2, cv2.LINE_AA)


def _bright_grid(img, i, cv2):
    h, w = img.shape[:2]
    for x in range(0, w, 80):
        cv2.line(img, (x, 0), (x, h - 1), 150, 1)
    for y in range(0, h, 80):
        cv2.line(img, (0, y), (w - 1, y), 150, 1)


def _dark_crosshair(img, i, cv2):  # through the T1 point: the old film's line, continued
    h, w = img.shape[:2]
    cv2.line(img, (w // 2, 0), (w // 2, h - 1), 60, 1)
    cv2.line(img, (0, h // 2 + 40), (w - 1, h // 2 + 40), 60, 1)


CASES = [("timestamp box, top left", "backlit", _timestamp_box),
         ("timestamp box, reflected light", "reflected", _timestamp_box),
         ("frame counter, bottom", "backlit", _counter_bottom),
         ("scale bar", "backlit", _scale_bar),
         ("round glyphs above the pins", "backlit", _round_glyphs),
         ("text across a lateral film", "backlit", _text_across_films),
         ("thin bright grid", "backlit", _bright_grid),
         ("dark crosshair through the T1 point", "backlit", _dark_crosshair)]


def run_case(name, look, draw, folder: Path) -> dict:
    import cv2
    import pandas as pd

    from pipeline import synthetic as sy
    from pipeline.errors import InputError
    from pipeline.extract import extract

    t = (np.arange(150) + 0.5) / FPS
    d = folder / name.replace(" ", "_").replace(",", "")
    truth = sy.render_experiment(sy.demo_shapes(tau_s=0.06), t, path=d, fps=FPS, width_px=640,
                                 codec="png-folder", look=look, pre_t1_s=10 / FPS)
    for i, f in enumerate(sorted(glob.glob(str(d / "*.png")))):
        img = cv2.imread(f, cv2.IMREAD_UNCHANGED)
        draw(img, i, cv2)
        cv2.imwrite(f, img)
    try:
        r = extract(d, fps=FPS, progress=False, keep_detections=False)
    except InputError as exc:
        return dict(case=name, error=str(exc))
    m = r.table.merge(pd.DataFrame(truth), on="frame", suffixes=("", "_t"))
    post = m[np.isfinite(m["l1_px_t"])]
    ok = post[post["ok"]]
    e = (ok["l1_px"] - ok["l1_px_t"]).to_numpy()
    t1_true = int(post["frame"].min())
    return dict(case=name, n_ok=len(ok), n_post=len(post),
                rms=float(np.sqrt(np.mean(e ** 2))), max=float(np.max(np.abs(e))),
                n_off=int(np.sum(np.abs(e) > 1.5)), t1_err=int(r.t1.frame - t1_true))


def main() -> None:
    keep = sys.argv[sys.argv.index("--keep") + 1] if "--keep" in sys.argv else None
    print("all videos SYNTHETIC (pipeline.synthetic), overlays drawn with OpenCV\n")
    print("| overlay | post-T1 rows ok | RMS px | max px | ok rows > 1.5 px off | T1 frame err |")
    print("|---|---|---|---|---|---|")
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(keep) if keep else Path(tmp)
        folder.mkdir(parents=True, exist_ok=True)
        for name, look, draw in CASES:
            r = run_case(name, look, draw, folder)
            if "error" in r:
                print(f"| {name} | error: {r['error'][:80]} | | | | |")
                continue
            print(f"| {name} | {r['n_ok']}/{r['n_post']} | {r['rms']:.3f} | {r['max']:.3f} | "
                  f"{r['n_off']} | {r['t1_err']:+d} |", flush=True)


if __name__ == "__main__":
    main()
