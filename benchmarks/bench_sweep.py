"""Sweep engine and `foamt1 figures` wall times.

Measured in one run, cold cache each time (a fresh temporary cache directory):

1. ``foamt1 figures`` (full mode, all seven figures, local processes = all CPUs);
2. an N x N (mu_hat, E_hat) sweep (default 20 x 20, model vfst, h = 0.1, t_end = 1), run
   with local processes (1 and 2 workers) and on a dask.distributed LocalCluster (1 and 2
   single-threaded worker processes), with the speed-up from one to two workers.

Usage: ``python benchmarks/bench_sweep.py [--grid 20] [--h 0.1] [--t-end 1] [--repeat 1]
[--skip-figures] [--skip-sweeps]``. Prints medians over ``--repeat`` runs.
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))


def _load() -> str:
    try:
        return "load average {:.2f} {:.2f} {:.2f}".format(*os.getloadavg())
    except OSError:
        return "load average n/a"


def bench_figures(repeat: int) -> list[float]:
    env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    times = []
    for _ in range(repeat):
        with tempfile.TemporaryDirectory() as tmp:
            t0 = time.perf_counter()
            subprocess.run([sys.executable, "-m", "pipeline.cli", "figures", "-o",
                            f"{tmp}/figures", "--cache-dir", f"{tmp}/cache", "--no-progress"],
                           check=True, env=env, cwd=ROOT)
            times.append(time.perf_counter() - t0)
    return times


def bench_sweeps(n: int, h: float, t_end: float, repeat: int) -> dict[str, list[float]]:
    import simulator
    from pipeline.sweep import grid, run_sweep

    points = grid(mu_hat=[0.1 + 0.9 * i / (n - 1) for i in range(n)],
                  E_hat=[0.1 + 1.9 * i / (n - 1) for i in range(n)])
    base = simulator.Params(seg_length=h)
    kw = dict(model="vfst", base_params=base, options={"t_end": t_end}, progress=False,
              outputs=("t80", "l1_final"))
    out: dict[str, list[float]] = {}
    ref = None

    def one(label, **extra):
        nonlocal ref
        for _ in range(repeat):
            with tempfile.TemporaryDirectory() as tmp:
                t0 = time.perf_counter()
                df = run_sweep(points, cache_dir=tmp, **kw, **extra)
                out.setdefault(label, []).append(time.perf_counter() - t0)
            assert df.attrs["n_computed"] == len(points)
            cols = ["mu_hat", "E_hat", "t80", "l1_final", "success"]
            if ref is None:
                ref = df[cols]
            elif not ref.equals(df[cols]):
                print(f"  WARNING {label}: results differ from the first configuration "
                      "(did the simulator change during the benchmark?)")
            out.setdefault(label + " median compute_s", []).append(
                float(df.compute_s.median()))
            out.setdefault(label + " total compute_s", []).append(float(df.compute_s.sum()))
            out.setdefault(label + " failed", []).append(float((~df.success).sum()))

    one("local 1 worker", n_workers=1)
    one("local 2 workers", n_workers=2)
    try:
        from dask.distributed import Client, LocalCluster
    except ImportError:
        print("dask.distributed not installed: LocalCluster timings skipped")
        return out
    for k in (1, 2):
        with LocalCluster(n_workers=k, threads_per_worker=1, processes=True,
                          dashboard_address=None) as cluster, Client(cluster) as client:
            client.run(lambda: sys.path.insert(0, str(ROOT)))
            one(f"dask {k} worker" + ("s" if k > 1 else ""), client=client)
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--grid", type=int, default=20)
    ap.add_argument("--h", type=float, default=0.1)
    ap.add_argument("--t-end", type=float, default=1.0)
    ap.add_argument("--repeat", type=int, default=1)
    ap.add_argument("--skip-figures", action="store_true")
    ap.add_argument("--skip-sweeps", action="store_true")
    a = ap.parse_args(argv)
    print(f"cores={os.cpu_count()} {_load()}")
    med = statistics.median
    if not a.skip_figures:
        t = bench_figures(a.repeat)
        print(f"foamt1 figures (full, cold cache, {os.cpu_count()} local workers): "
              f"median {med(t):.1f} s over {len(t)} run(s) [target <= 180 s]  ({_load()})")
    if not a.skip_sweeps:
        r = bench_sweeps(a.grid, a.h, a.t_end, a.repeat)
        npts = a.grid * a.grid
        print(f"{a.grid}x{a.grid} sweep, vfst, h = {a.h:g}, t_end = {a.t_end:g}, cold cache:")
        for label in [k for k in r if not k.endswith(("compute_s", "failed"))]:
            w = med(r[label])
            k = 1 if "1 worker" in label else 2
            eff = med(r[label + " total compute_s"]) / (k * w)
            print(f"  {label:16s} {w:7.1f} s  ({npts / w:5.1f} sims/s; median sim "
                  f"{med(r[label + ' median compute_s']):.3f} s; busy fraction of the "
                  f"workers {eff:.2f}; failed {int(med(r[label + ' failed']))})")
        for a1, a2 in (("local 1 worker", "local 2 workers"), ("dask 1 worker", "dask 2 workers")):
            if a1 in r and a2 in r:
                print(f"  speed-up {a2} / {a1}: {med(r[a1]) / med(r[a2]):.2f}x [target ~2x]")
        print(f"  ({_load()})")
    return 0


if __name__ == "__main__":
    # run_all.py runs this file with its own argv (benchmark names): use the defaults then
    own = Path(sys.argv[0]).name == Path(__file__).name
    sys.exit(main(sys.argv[1:] if own else []))
