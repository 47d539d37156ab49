"""Time of one fit with uncertainties, and of ``foamt1 demo`` (targets: <= 30 s, <= 3 min).

Usage: ``.venv/bin/python benchmarks/bench_pipeline.py [--cold] [--no-demo] [--repeat N]``

* one fit: :func:`pipeline.fit.fit_l1` on the bundled SYNTHETIC SDS CSV (vfst, joint method,
  ``conf=True``: stderr, ``conf_interval`` profiles and the (mu_hat, E_hat) region), with the
  simulation cache as it is (``.foamt1-cache``: warm after a first run) and, with ``--cold``,
  once more with an empty cache (every surrogate node simulated);
* the demo: ``foamt1 demo -o <tmp>`` in a subprocess (stage one on both videos, vfst + vf
  fits, tables, reports), with the repository cache (warm or cold as it is found).

Prints the wall times (median of ``--repeat`` runs for the warm fit), the number of simulations
each run needed, and the machine.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))


def one_fit(cache_dir) -> tuple[float, dict]:
    from pipeline.fit import fit_l1
    from pipeline.inputs import read_l1_csv
    from pipeline.surrogate import clear_memory_cache

    clear_memory_cache()
    g = json.loads((ROOT / "data" / "sds" / "generating_values.json").read_text())
    inp = read_l1_csv(ROOT / "data" / "sds" / g["csv"])
    t0 = time.perf_counter()
    r = fit_l1(inp.table, gamma_eq=0.038, d1_m=0.04, w=inp.meta["w"], model="vfst",
               method="joint", criterion=0.99, conf=True, region_n=7, cache_dir=cache_dir)
    dt = time.perf_counter() - t0
    return dt, {"success": r.success, **r.inputs.get("surrogate", {}),
                "mu_hat": float(r.values.loc["mu_hat", "value"]) if r.success else None}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--cold", action="store_true", help="also time a fit with an empty cache")
    ap.add_argument("--no-demo", action="store_true", help="skip timing foamt1 demo")
    ap.add_argument("--repeat", type=int, default=3, help="warm-fit repetitions")
    args = ap.parse_args(argv)
    print(f"machine: {platform.machine()} cores={os.cpu_count()} "
          f"python={platform.python_version()} load={os.getloadavg()[0]:.1f}")
    cache = ROOT / ".foamt1-cache"
    times = []
    info = {}
    for _ in range(max(1, args.repeat)):
        dt, info = one_fit(cache)
        times.append(dt)
    med = statistics.median(times)
    print(f"one vfst fit with uncertainties (repository cache): median {med:.1f} s "
          f"over {len(times)} (first {times[0]:.1f} s; simulations run in the last: "
          f"{info.get('n_simulations_run')}, nodes used {info.get('n_nodes_used')}); target 30 s")
    if args.cold:
        with tempfile.TemporaryDirectory() as tmp:
            dt, info = one_fit(tmp)
        print(f"one vfst fit with uncertainties, EMPTY cache: {dt:.1f} s "
              f"({info.get('n_simulations_run')} simulations, "
              f"{info.get('simulation_seconds', float('nan')):.1f} s of simulation)")
    if not args.no_demo:
        with tempfile.TemporaryDirectory() as tmp:
            t0 = time.perf_counter()
            proc = subprocess.run([sys.executable, "-m", "pipeline.cli", "demo", "-o",
                                   str(Path(tmp) / "reports"), "--cache-dir", str(cache)],
                                  cwd=ROOT, capture_output=True, text=True)
            dt = time.perf_counter() - t0
        print(f"foamt1 demo (repository cache): {dt:.1f} s, exit code {proc.returncode}; "
              "target 180 s")
        if proc.returncode not in (0, 1):
            print(proc.stderr[-2000:])
    return 0


if __name__ == "__main__":
    sys.exit(main())
