"""End-to-end check on a configuration nothing was tuned on (SYNTHETIC).

Simulates VF+ST at lambda 1.5 Pa s/m, mu_hat 0.7, E_hat 0.6, gamma_eq 0.030 N/m, w = 1.6,
renders it 800 px wide with the blurred look, the camera rotated -5 degrees with perspective
0.03, at 600 fps (MJPG, smooth films), then runs ``foamt1 run VIDEO --gamma-eq 0.030`` with
nothing else given and prints the fitted values against the truth (value, stderr, z, and the
combined statistical + closure-test error with its z).

Usage: ``.venv/bin/python benchmarks/check_unseen.py [--out DIR]`` (about a minute with a cold
simulation cache: a new w needs every surrogate node).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

TRUTH = {"lambda": 1.5, "mu_hat": 0.7, "E_hat": 0.6, "gamma_eq": 0.030, "d1": 0.04, "w": 1.6}


def main(argv: list[str] | None = None) -> int:
    from pipeline.synthetic import render_experiment, snapshots_at
    from simulator import Geometry, Params, simulate, units

    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", default=None, help="folder for the video and the report")
    args = ap.parse_args(argv)
    out = Path(args.out) if args.out else Path(tempfile.mkdtemp(prefix="foamt1-unseen-"))
    out.mkdir(parents=True, exist_ok=True)
    T = units.t_lambda(TRUTH["lambda"], TRUTH["d1"], TRUTH["gamma_eq"])
    fps = 600.0
    times = (np.arange(int(8 * T * fps)) + 0.3) / fps
    geom = Geometry.symmetric(TRUTH["w"], 0.05)
    res = simulate("vfst", Params(mu_hat=TRUTH["mu_hat"], E_hat=TRUTH["E_hat"], rtol=1e-6),
                   geom, snapshot_times=times / T, t_max=float(times[-1] / T) * 1.5 + 50)
    video = out / "unseen_synthetic.avi"
    render_experiment(snapshots_at(res, times / T), times, path=video, codec="MJPG",
                      look="blurred", width_px=800, fps=fps, d1_m=TRUTH["d1"],
                      rotation_deg=-5.0, perspective=0.03, seed=11, pre_t1_s=0.03,
                      pins=geom.pins, smooth=4)
    t0 = time.perf_counter()
    rc = subprocess.run([sys.executable, "-m", "pipeline.cli", "run", str(video), "--gamma-eq",
                         str(TRUTH["gamma_eq"]), "-o", str(out / "report")], cwd=ROOT).returncode
    wall = time.perf_counter() - t0
    if rc != 0:
        print(f"foamt1 run failed (exit {rc})")
        return 1
    p = json.loads((out / "report" / "params.json").read_text())
    truth = {**TRUTH, "mu": TRUTH["mu_hat"] * TRUTH["lambda"],
             "E": TRUTH["E_hat"] * TRUTH["gamma_eq"]}
    print(f"SYNTHETIC unseen configuration; foamt1 run took {wall:.0f} s; w found "
          f"{p['inputs']['w']:.5g} (truth {TRUTH['w']})")
    for k in ("lambda", "mu_hat", "E_hat", "mu", "E"):
        v, s = p[k]["value"], p[k]["stderr"]
        c = p[k].get("total_err")  # with the closure test (the default for video)
        comb = (f"  combined +- {c:.2g} (z {(v - truth[k]) / c:+.1f})" if c else "")
        print(f"{k:7s} {v:.5g} +- {s:.2g}  truth {truth[k]:.5g}  "
              f"rel {v / truth[k] - 1:+.2%}  z {(v - truth[k]) / s:+.1f}{comb}")
    print(f"report: {out / 'report' / 'report.html'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
