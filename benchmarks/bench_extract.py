"""Stage one on SYNTHETIC videos with exact truth: accuracy per look and throughput.

For each case a video is rendered by :mod:`pipeline.synthetic` (not timed), then
:func:`pipeline.extract.extract` runs on the file and is compared with the truth table:

* l1 RMS and max error over all post-T1 frames (px, and % of the final l1);
* T1 frame error (frames) and sub-frame T1 error;
* frames with l1 (``ok``) among the post-T1 frames.

Throughput: on the 640x480 videos, plain ``cv2.VideoCapture`` decoding of the same file is timed
against the full extraction (median of 3 alternated runs), as wall-clock and as process CPU
time (the CPU ratio is the robust figure on a shared machine; process CPU time includes the
decoding thread). The 1-minute load average is printed with every case. The issue's targets:
RMS <= 0.3 px and <= 0.5 % of final l1, no frame off by > 1.5 px, T1 within +-1 frame,
throughput >= 50 %.

Usage: ``.venv/bin/python benchmarks/bench_extract.py [--quick]``.
"""

from __future__ import annotations

import json
import math
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def cases(quick: bool):
    base = dict(width_px=640, fps=500.0, n=150, tau_s=0.06, codec="MJPG")
    out = [
        ("backlit 640 MJPG", dict(base, look="backlit")),
        ("reflected 640 MJPG", dict(base, look="reflected")),
        ("noisy 640 MJPG", dict(base, look="noisy")),
        ("blurred 640 MJPG", dict(base, look="blurred")),
        ("vignetted 640 MJPG", dict(base, look="vignetted")),
        ("rotated 4deg + perspective 640 mp4v",
         dict(base, look="backlit", rotation_deg=4.0, perspective=0.04, codec="mp4v")),
        ("backlit 256 px 50 fps", dict(base, width_px=256, fps=50.0, n=60, tau_s=0.4)),
        ("backlit 1280 px 1000 fps", dict(base, width_px=1280, fps=1000.0, n=150, tau_s=0.03)),
    ]
    return out[:2] if quick else out


def render(tmp: Path, name: str, c: dict):
    from pipeline import synthetic as sy

    ext = ".mp4" if c["codec"] == "mp4v" else ".avi"
    path = tmp / (name.split()[0] + f"_{c['width_px']}_{int(c['fps'])}_synthetic{ext}")
    fps = c["fps"]
    t = (np.arange(c["n"]) + 0.37) / fps  # T1 between two frames
    opts = {k: c[k] for k in ("look", "width_px", "rotation_deg", "perspective") if k in c}
    sy.render_experiment(sy.demo_shapes(tau_s=c["tau_s"], bow=0.08), t, path=path, fps=fps,
                         codec=c["codec"], pre_t1_s=10 / fps, seed=7, **opts)
    return path


def score(path: Path, res) -> dict:
    import pandas as pd

    tr = pd.read_csv(str(path) + ".truth.csv")
    meta = json.loads(Path(str(path) + ".synthetic.json").read_text())
    m = res.table.merge(tr, on="frame", suffixes=("", "_t"))
    post = (m["phase"] == "post_t1").to_numpy()
    e = (m["l1_px"] - m["l1_px_t"]).to_numpy()[post]
    em = (m["l1_m"] - m["l1_m_t"]).to_numpy()[post]
    lf = float(tr["l1_m"].dropna().iloc[-1])
    fin = np.isfinite(e)
    return {
        "n_post": int(post.sum()), "n_ok": int(m["ok"].to_numpy()[post].sum()),
        "rms_px": float(np.sqrt(np.mean(e[fin] ** 2))) if fin.any() else math.nan,
        "max_px": float(np.max(np.abs(e[fin]))) if fin.any() else math.nan,
        "rms_pct": float(100 * np.sqrt(np.mean(em[fin] ** 2)) / lf) if fin.any() else math.nan,
        "t1_err_frames": int(res.t1.frame - meta["t1_frame"]),
        "t1_sub_err_frames": float(res.t1.time_frames - meta["t1_time_s"] * meta["fps"]),
        "w": float(res.meta["w"]),
    }


def decode_only(path: Path) -> tuple[float, float, int]:
    import cv2

    cap = cv2.VideoCapture(str(path))
    n = 0
    w0, c0 = time.perf_counter(), time.process_time()
    while True:
        ok, _ = cap.read()
        if not ok:
            break
        n += 1
    w1, c1 = time.perf_counter(), time.process_time()
    cap.release()
    return w1 - w0, c1 - c0, n


def timed_extract(path: Path):
    from pipeline.extract import extract

    w0, c0 = time.perf_counter(), time.process_time()
    res = extract(path, keep_detections=False)
    return time.perf_counter() - w0, time.process_time() - c0, res


def main(argv) -> int:
    import platform

    quick = "--quick" in argv
    print(f"python {platform.python_version()}, {platform.machine()}; all videos SYNTHETIC")
    rows = []
    with tempfile.TemporaryDirectory(prefix="foamt1-bench-") as td:
        tmp = Path(td)
        for name, c in cases(quick):
            path = render(tmp, name, c)
            wall, cpu, res = timed_extract(path)
            r = {"case": name, **score(path, res), "extract_ms_per_frame":
                 1e3 * wall / len(res.table), "extract_cpu_ms_per_frame":
                 1e3 * cpu / len(res.table)}
            if c["width_px"] == 640:
                dw, dc, ew, ec = [], [], [], []
                for _ in range(3):
                    a, b, n = decode_only(path)
                    dw.append(a)
                    dc.append(b)
                    a, b, _ = timed_extract(path)
                    ew.append(a)
                    ec.append(b)
                r["decode_ms_per_frame"] = 1e3 * statistics.median(dw) / n
                r["decode_cpu_ms_per_frame"] = 1e3 * statistics.median(dc) / n
                r["extract_ms_per_frame"] = 1e3 * statistics.median(ew) / n
                r["extract_cpu_ms_per_frame"] = 1e3 * statistics.median(ec) / n
                r["throughput_wall"] = statistics.median(dw) / statistics.median(ew)
                r["throughput_cpu"] = statistics.median(dc) / statistics.median(ec)
            r["load_avg_1min"] = os.getloadavg()[0]
            rows.append(r)
            print(json.dumps(r), flush=True)
        for extra in (ROOT / "data" / "sds" / "sds_synthetic.avi",
                      ROOT / "data" / "blg" / "blg_synthetic.mp4"):
            if extra.exists() and not quick:
                wall, cpu, res = timed_extract(extra)
                r = {"case": f"bundled vfst {extra.name}", **score(extra, res),
                     "extract_ms_per_frame": 1e3 * wall / len(res.table),
                     "extract_cpu_ms_per_frame": 1e3 * cpu / len(res.table),
                     "load_avg_1min": os.getloadavg()[0]}
                rows.append(r)
                print(json.dumps(r), flush=True)
    print("\n| case | post-T1 frames ok | RMS px | max px | RMS % final | T1 frame err | "
          "sub-frame err | extract ms/frame wall / CPU | decode ms/frame wall / CPU | "
          "throughput wall / CPU | load avg |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        thr = (f"{r['throughput_wall']:.2f} / {r['throughput_cpu']:.2f}"
               if "throughput_wall" in r else "")
        dec = (f"{r['decode_ms_per_frame']:.2f} / {r['decode_cpu_ms_per_frame']:.2f}"
               if "decode_ms_per_frame" in r else "")
        print(f"| {r['case']} | {r['n_ok']}/{r['n_post']} | {r['rms_px']:.3f} | "
              f"{r['max_px']:.3f} | {r['rms_pct']:.3f} | {r['t1_err_frames']:+d} | "
              f"{r['t1_sub_err_frames']:+.2f} | {r['extract_ms_per_frame']:.2f} / "
              f"{r['extract_cpu_ms_per_frame']:.2f} | {dec} | {thr} | {r['load_avg_1min']:.1f} |")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
