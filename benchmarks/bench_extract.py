"""Stage one on SYNTHETIC videos with exact truth: accuracy per look and throughput.

For each case a video is rendered by :mod:`pipeline.synthetic` (not timed), then
:func:`pipeline.extract.extract` runs on the file and is compared with the truth table:

* l1 RMS and max error over all post-T1 frames (px, and % of the final l1);
* T1 frame error (frames) and sub-frame T1 error;
* frames with l1 (``ok``) among the post-T1 frames;
* the mean SIGNED l1 error over the first 10 and the next 20 post-T1 frames (px): right after
  the T1 the lateral films are most curved and the new film is short; a bias there (unlike
  noise) biases the fitted relaxation time downstream.

Besides the analytic looks, one case is a VF+ST simulation (SDS-like: mu_hat 0.336,
E_hat 1.13, w = sqrt(3), T_lambda 31 ms, filmed at 1000 fps, 640 px wide), as in
``data/make_examples.py``.

Throughput: on the 640x480 videos, plain ``cv2.VideoCapture`` decoding of the same file is timed
against the full extraction (median of 9 alternated runs, ``--reps N``; with the lowest and
highest of the per-round wall ratios, the spread of the host), as wall-clock and as process CPU
time (the CPU ratio is the robust figure on a shared machine; process CPU time includes the
decoding thread). The 1-minute load average is printed with every case. The one-off cost of
a new process (numba's compiled kernels loaded from their cache, or compiled if the cache is
cold) is measured separately, in a fresh interpreter: first extraction minus the second.
The issue's targets: RMS <= 0.3 px and <= 0.5 % of final l1, no frame off by > 1.5 px, T1
within +-1 frame, throughput >= 50 %.

Usage: ``.venv/bin/python benchmarks/bench_extract.py [--quick] [--videos DIR] [--only TEXT]``
(``--videos``: render into DIR and reuse what is already there, e.g. to time two versions of
the code on the same files; ``--only``: the cases whose name contains TEXT, no bundled
videos); ``--detector VIDEO``: single-threaded CPU time of the tracked detector and of the
frame iteration on one video; ``--compare OTHER_CHECKOUT [--videos DIR]``: throughput of
this code against another checkout's (e.g. ``git worktree add /tmp/before COMMIT``) in one run,
alternated with plain decoding (``--reps N`` rounds, default 7); ``--sweep``: the robustness
sweep instead (film width, pin size, camera roll, contrast, w, blurred reflected light;
accuracy only).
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


def cases(quick: bool, by_name: bool = True):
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
    out.append(("vfst SDS-like 640 1000 fps", dict(base, look="backlit", fps=1000.0,
                                                  vfst=True, rotation_deg=2.0)))
    out = out[:2] if quick else out
    if by_name and "--only" in sys.argv:
        want = sys.argv[sys.argv.index("--only") + 1]
        out = [c for c in out if want in c[0]]
    return out


def vfst_shapes(fps: float):
    """VF+ST film shapes (SDS-like) at the frame times, and the times (s)."""
    import math

    from pipeline.synthetic import snapshots_at
    from simulator import Geometry, Params, simulate

    T = 0.031  # T_lambda (s)
    geom = Geometry.symmetric(math.sqrt(3.0), 0.05)
    times_s = (np.arange(int(math.ceil(6 * T * fps))) + 0.43) / fps
    tau = times_s / T
    res = simulate("vfst", Params(E_hat=1.13, mu_hat=0.336), geom, snapshot_times=tau,
                   t_max=float(tau[-1]) * 1.5 + 50)
    if not res.success:
        raise RuntimeError(f"vfst simulation failed: {res.message}")
    return snapshots_at(res, tau), times_s, geom.pins


def render(tmp: Path, name: str, c: dict):
    from pipeline import synthetic as sy

    ext = ".mp4" if c["codec"] == "mp4v" else ".avi"
    path = tmp / (name.split()[0] + f"_{c['width_px']}_{int(c['fps'])}_synthetic{ext}")
    if path.exists() and Path(str(path) + ".truth.csv").exists():
        return path
    fps = c["fps"]
    opts = {k: c[k] for k in ("look", "width_px", "rotation_deg", "perspective") if k in c}
    if c.get("vfst"):
        shapes, t, pins = vfst_shapes(fps)
        sy.render_experiment(shapes, t, path=path, fps=fps, codec=c["codec"],
                             pre_t1_s=20 / fps, seed=3, pins=pins, **opts)
        return path
    t = (np.arange(c["n"]) + 0.37) / fps  # T1 between two frames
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
        "bias_first10_px": float(np.nanmean(e[:10])),
        "bias_next20_px": float(np.nanmean(e[10:30])),
        "n_post": int(post.sum()), "n_ok": int(m["ok"].to_numpy()[post].sum()),
        "rms_px": float(np.sqrt(np.mean(e[fin] ** 2))) if fin.any() else math.nan,
        "max_px": float(np.max(np.abs(e[fin]))) if fin.any() else math.nan,
        "rms_pct": float(100 * np.sqrt(np.mean(em[fin] ** 2)) / lf) if fin.any() else math.nan,
        "t1_err_frames": int(res.t1.frame - meta["t1_frame"]),
        "t1_sub_err_frames": float(res.t1.time_frames - meta["t1_time_s"] * meta["fps"]),
        "w": float(res.meta["w"]),
        "grey_source": res.meta.get("grey_source", ""),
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


_WORKER = """
import json, sys, time
sys.path.insert(0, sys.argv[1])
from pipeline.extract import extract
import pipeline.extract as pe
print(json.dumps({"module": pe.__file__}), flush=True)
for line in sys.stdin:
    w0, c0 = time.perf_counter(), time.process_time()
    r = extract(line.strip(), keep_detections=False)
    print(json.dumps({"wall": time.perf_counter() - w0, "cpu": time.process_time() - c0,
                      "n": len(r.table)}), flush=True)
"""


class Worker:
    """A process extracting with the code of checkout ``root`` (its ``pipeline``), timed in
    that process: two versions of the code timed in one run, alternated with plain decoding."""

    def __init__(self, root: Path):
        import subprocess

        self.root = Path(root).resolve()
        self.p = subprocess.Popen([sys.executable, "-c", _WORKER, str(self.root)],
                                  stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True,
                                  cwd=str(self.root))
        module = json.loads(self.p.stdout.readline())["module"]
        if not module.startswith(str(self.root)):
            raise RuntimeError(f"worker for {self.root} imported {module}")

    def extract(self, path: Path) -> tuple[float, float]:
        self.p.stdin.write(f"{path}\n")
        self.p.stdin.flush()
        line = self.p.stdout.readline()
        if not line:
            raise RuntimeError(f"extraction worker for {self.root} died on {path}")
        d = json.loads(line)
        return d["wall"], d["cpu"]

    def close(self) -> None:
        self.p.stdin.close()
        self.p.wait(timeout=30)


def compare(other: Path, videos: Path, reps: int = 7) -> int:
    """Throughput of this checkout against ``other`` (e.g. a ``git worktree`` of an earlier
    commit) in ONE run: per 640x480 video in ``videos`` (rendered as by the main benchmark if
    missing), ``reps`` rounds of plain decoding, extraction with this code, extraction with the
    other code, in turn (order swapped every round); medians, wall and CPU; load average.
    Besides the benchmark's 640 px cases and the bundled videos, any other 640 px wide
    ``*_synthetic.avi/.mp4`` in ``videos`` is timed too (e.g. a longer record); ``--only TEXT``
    keeps the videos whose file name contains TEXT."""
    import cv2

    videos.mkdir(parents=True, exist_ok=True)
    only = sys.argv[sys.argv.index("--only") + 1] if "--only" in sys.argv else None
    paths = [render(videos, name, c) for name, c in cases(False, by_name=False)
             if c["width_px"] == 640]
    bundled = sorted(p for p in (ROOT / "data").glob("*/*_synthetic.*")
                     if p.suffix in (".avi", ".mp4"))
    # other 640 px wide videos put in DIR (e.g. longer records)
    names = {p.name for p in paths + bundled}
    for p in sorted(videos.glob("*_synthetic.*")):
        if p.suffix in (".avi", ".mp4") and p.name not in names:
            cap = cv2.VideoCapture(str(p))
            if cap.get(cv2.CAP_PROP_FRAME_WIDTH) == 640:
                paths.append(p)
            cap.release()
    paths += bundled
    if only is not None:
        paths = [p for p in paths if only in p.name]
    new, old = Worker(ROOT), Worker(other)
    print(f"after = {ROOT}, before = {Path(other).resolve()}; medians of {reps} alternated "
          "rounds; all videos SYNTHETIC")
    print("| video | frames | decode ms/frame wall / CPU | before: extract ms/frame wall / CPU "
          "| after: extract ms/frame wall / CPU | throughput wall, before -> after | "
          "throughput CPU, before -> after | load avg |")
    print("|---|---|---|---|---|---|---|---|")
    try:
        for path in paths:
            for w in (new, old):
                w.extract(path)  # warm-up (numba, caches, file in the page cache)
            t = {"dec": [], "new": [], "old": []}
            load = [os.getloadavg()[0]]
            for i in range(reps):
                a, b, n = decode_only(path)
                t["dec"].append((a, b))
                for key in (("new", "old") if i % 2 == 0 else ("old", "new")):
                    t[key].append((new if key == "new" else old).extract(path))
            load.append(os.getloadavg()[0])
            med = {k: (statistics.median(x[0] for x in v), statistics.median(x[1] for x in v))
                   for k, v in t.items()}
            d, o, e = med["dec"], med["old"], med["new"]
            print(f"| {path.name} | {n} | {1e3 * d[0] / n:.2f} / {1e3 * d[1] / n:.2f} | "
                  f"{1e3 * o[0] / n:.2f} / {1e3 * o[1] / n:.2f} | "
                  f"{1e3 * e[0] / n:.2f} / {1e3 * e[1] / n:.2f} | "
                  f"{d[0] / o[0]:.2f} -> **{d[0] / e[0]:.2f}** | {d[1] / o[1]:.2f} -> "
                  f"{d[1] / e[1]:.2f} | {min(load):.1f}-{max(load):.1f} |", flush=True)
    finally:
        new.close()
        old.close()
    return 0


def sweep() -> int:
    """Robustness sweep, in-memory SYNTHETIC frames: 480 px, 300 fps, 40 post-T1 frames after 5
    pre-T1 frames with the rod moving; one property changed at a time."""
    import math
    from dataclasses import replace

    from pipeline import synthetic as sy
    from pipeline.extract import extract

    w0 = math.sqrt(3.0)
    bl = sy.LOOKS["backlit"]
    variations = [
        ("film 1 px wide", dict(look=replace(bl, film_width_px=1.0))),
        ("film 6 px wide", dict(look=replace(bl, film_width_px=6.0))),
        ("film 9 px wide", dict(look=replace(bl, film_width_px=9.0))),
        ("small pins (r = 0.025 d1, 5 px)", dict(look=replace(bl, pin_radius_d1=0.025))),
        ("big pins (r = 0.09 d1)", dict(look=replace(bl, pin_radius_d1=0.09))),
        ("camera rolled 10 deg", dict(look=bl, rotation_deg=10.0)),
        ("low contrast (films remove 15 % of the light)",
         dict(look=replace(bl, film_level=0.15))),
        ("w = 1.5", dict(look=bl, w=1.5)),
        ("w = 2.2", dict(look=bl, w=2.2)),
        ("reflected light, blur 1.2 px, noise 0.03",
         dict(look=replace(sy.LOOKS["reflected"], blur=1.2, noise=0.03))),
    ]
    fps = 300.0
    print("| variation | post-T1 ok | RMS px | max px | mean signed err first 10 / next 20 px "
          "| T1 err | w found (true) | film width found (drawn) px |")
    print("|---|---|---|---|---|---|---|---|")
    for name, c in variations:
        c = dict(c)
        w = c.pop("w", w0)
        t = (np.arange(40) + 0.5) / fps
        truth, fr = sy.render_frames(sy.demo_shapes(w=w, tau_s=0.05, bow=0.08), t, fps=fps,
                                     width_px=480, pre_t1_s=5 / fps, seed=4, **c)
        res = extract(fr, fps=fps, keep_detections=False)
        m = res.table.merge(truth, on="frame", suffixes=("", "_t"))
        post = (m["phase"] == "post_t1").to_numpy()
        e = (m["l1_px"] - m["l1_px_t"]).to_numpy()[post]
        print(f"| {name} | {int(m['ok'].to_numpy()[post].sum())}/{int(post.sum())} | "
              f"{np.sqrt(np.nanmean(e ** 2)):.3f} | {np.nanmax(np.abs(e)):.3f} | "
              f"{np.nanmean(e[:10]):+.3f} / {np.nanmean(e[10:30]):+.3f} | "
              f"{res.t1.frame - int(truth.attrs['t1_frame']):+d} | {res.meta['w']:.4f} "
              f"({w:.4f}) | {res.appearance.width_px:.2f} ({c['look'].film_width_px}) |",
              flush=True)
    return 0


def detector_only(video: Path, reps: int = 9) -> int:
    """Single-threaded CPU time of the tracked detector (``detect_frame`` on frames 20.. with
    the previous two detections given, frames in memory), and of iterating the frames
    (decoding thread + grey conversion, consumer doing nothing) against plain decoding; min and
    median over ``reps`` repetitions (the min is the least disturbed by other jobs)."""
    import cv2

    from pipeline.detect import detect_frame
    from pipeline.extract import extract
    from pipeline.frames import open_frames

    cv2.setNumThreads(1)
    with open_frames(video) as fr:
        arr = np.stack([f for _, f in fr.iter_frames()])
        fps = fr.fps
    res = extract(arr, fps=fps)
    cal, app, dets = res.calibration, res.appearance, res.detections
    det, it, dec = [], [], []
    for _ in range(reps):
        c0 = time.process_time()
        for i in range(20, len(arr)):
            detect_frame(arr[i], cal, app, dets[i - 1], dets[i - 2])
        det.append((time.process_time() - c0) / (len(arr) - 20))
        c0 = time.process_time()
        with open_frames(video) as fr:
            n = sum(1 for _ in fr.iter_frames())
        it.append((time.process_time() - c0) / n)
        dec.append(decode_only(video)[1] / n)
    for name, v in (("tracked detect_frame", det), ("iter_frames (thread + grey)", it),
                    ("plain cv2 decoding", dec)):
        print(f"{name}: CPU {1e6 * min(v):.0f} us/frame min, {1e6 * statistics.median(v):.0f} "
              f"median of {reps}")
    print(f"load average {os.getloadavg()[0]:.2f}")
    return 0


def main(argv) -> int:
    import platform

    if "--sweep" in argv:
        return sweep()
    if "--compare" in argv:
        vids = Path(argv[argv.index("--videos") + 1]) if "--videos" in argv else None
        reps = int(argv[argv.index("--reps") + 1]) if "--reps" in argv else 7
        other = Path(argv[argv.index("--compare") + 1])
        if vids is None:
            with tempfile.TemporaryDirectory(prefix="foamt1-bench-") as td:
                return compare(other, Path(td), reps=reps)
        return compare(other, vids, reps=reps)
    if "--detector" in argv:
        return detector_only(Path(argv[argv.index("--detector") + 1]))
    quick = "--quick" in argv
    reps = int(argv[argv.index("--reps") + 1]) if "--reps" in argv else 9
    print(f"python {platform.python_version()}, {platform.machine()}; all videos SYNTHETIC")
    rows = []
    cold = None
    keep = argv[argv.index("--videos") + 1] if "--videos" in argv else None
    with tempfile.TemporaryDirectory(prefix="foamt1-bench-") as td:
        tmp = Path(keep) if keep else Path(td)
        tmp.mkdir(parents=True, exist_ok=True)
        for name, c in cases(quick):
            path = render(tmp, name, c)
            wall, cpu, res = timed_extract(path)
            r = {"case": name, **score(path, res), "extract_ms_per_frame":
                 1e3 * wall / len(res.table), "extract_cpu_ms_per_frame":
                 1e3 * cpu / len(res.table)}
            if c["width_px"] == 640:
                dw, dc, ew, ec = [], [], [], []
                for _ in range(reps):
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
                ratios = [a / b for a, b in zip(dw, ew, strict=True)]
                r["throughput_wall_range"] = [min(ratios), max(ratios)]
            r["load_avg_1min"] = os.getloadavg()[0]
            rows.append(r)
            print(json.dumps(r), flush=True)
            if name.startswith("backlit 640"):
                cold = cold_start(path)
        bundled = sorted(p for p in (ROOT / "data").glob("*/*_synthetic.*")
                         if p.suffix in (".avi", ".mp4"))
        for extra in bundled:
            if not quick and "--only" not in argv:
                wall, cpu, res = timed_extract(extra)
                r = {"case": f"bundled vfst {extra.name}", **score(extra, res),
                     "extract_ms_per_frame": 1e3 * wall / len(res.table),
                     "extract_cpu_ms_per_frame": 1e3 * cpu / len(res.table),
                     "load_avg_1min": os.getloadavg()[0]}
                rows.append(r)
                print(json.dumps(r), flush=True)
    print("\n| case | post-T1 frames ok | RMS px | max px | RMS % final | T1 frame err | "
          "sub-frame err | mean signed err first 10 / next 20 px | "
          "extract ms/frame wall / CPU | decode ms/frame wall / CPU | "
          f"throughput wall (rounds' range) / CPU, median of {reps} | load avg |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        thr = (f"{r['throughput_wall']:.2f} ({r['throughput_wall_range'][0]:.2f}-"
               f"{r['throughput_wall_range'][1]:.2f}) / {r['throughput_cpu']:.2f}"
               if "throughput_wall" in r else "")
        dec = (f"{r['decode_ms_per_frame']:.2f} / {r['decode_cpu_ms_per_frame']:.2f}"
               if "decode_ms_per_frame" in r else "")
        print(f"| {r['case']} | {r['n_ok']}/{r['n_post']} | {r['rms_px']:.3f} | "
              f"{r['max_px']:.3f} | {r['rms_pct']:.3f} | {r['t1_err_frames']:+d} | "
              f"{r['t1_sub_err_frames']:+.2f} | {r['bias_first10_px']:+.3f} / "
              f"{r['bias_next20_px']:+.3f} | {r['extract_ms_per_frame']:.2f} / "
              f"{r['extract_cpu_ms_per_frame']:.2f} | {dec} | {thr} | {r['load_avg_1min']:.1f} |")
    if cold:
        print(f"\nnew process (backlit 640, {cold['n']} frames): first extraction "
              f"{cold['first_s']:.2f} s, second {cold['second_s']:.2f} s -> one-off "
              f"{cold['first_s'] - cold['second_s']:.2f} s (imports {cold['import_s']:.2f} s "
              f"not included; numba cache {'found' if cold['cache_warm'] else 'not found'})")
    return 0


def cold_start(path: Path) -> dict:
    """Time the first and second extraction of ``path`` in a fresh interpreter."""
    import subprocess

    code = (
        "import sys, time, json\n"
        f"sys.path.insert(0, {str(ROOT)!r})\n"
        "t0 = time.perf_counter()\n"
        "from pipeline.extract import extract\n"
        "t1 = time.perf_counter()\n"
        f"r = extract({str(path)!r}, keep_detections=False)\n"
        "t2 = time.perf_counter()\n"
        f"extract({str(path)!r}, keep_detections=False)\n"
        "t3 = time.perf_counter()\n"
        "print(json.dumps({'import_s': t1 - t0, 'first_s': t2 - t1, 'second_s': t3 - t2,"
        " 'n': len(r.table)}))\n")
    cache = list((ROOT / "pipeline" / "__pycache__").glob("detect.*.nbi"))
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True)
    d = json.loads(out.stdout.strip().splitlines()[-1])
    d["cache_warm"] = bool(cache)
    return d


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
