"""Does the closure-test uncertainty cover the truth? A coverage check on SYNTHETIC runs.

Ten configurations (two sets of five), none of which the closure test (``pipeline.closure``)
or stage one was developed on: different looks, resolutions, frame rates, codecs, camera
poses, w and rheology. Each is simulated (VF+ST, rtol 1e-6), rendered, and analysed with nothing but
``foamt1 run VIDEO --gamma-eq G`` (default closure test, 4 replicas). For lambda, mu and E it
prints the value against the truth in units of the statistical error (z_stat) and of the
combined statistical + closure uncertainty (z_comb), and counts how many |z| <= 2.

Usage: ``.venv/bin/python benchmarks/check_closure.py [--out DIR] [--only NAME,...]
[--closure N]`` (a few minutes per configuration with a cold simulation cache).
"""

from __future__ import annotations

import argparse
import json
import math
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

#: name -> truth and recording (lambda Pa s/m, gamma_eq N/m, duration in T_lambda)
CONFIGS = {
    "blurred-800-rot": dict(lam=1.5, mu_hat=0.7, E_hat=0.6, gamma_eq=0.030, w=1.6, fps=600.0,
                            dur_T=8.0, look="blurred", width_px=800, rotation_deg=-5.0,
                            perspective=0.03, codec="MJPG", seed=11),
    "noisy-640": dict(lam=0.5, mu_hat=0.25, E_hat=2.0, gamma_eq=0.035, w=1.5, fps=800.0,
                      dur_T=10.0, look="noisy", width_px=640, rotation_deg=1.0,
                      perspective=0.0, codec="MJPG", seed=21),
    "vignetted-480": dict(lam=3.0, mu_hat=2.0, E_hat=1.0, gamma_eq=0.045, w=1.9, fps=300.0,
                          dur_T=20.0, look="vignetted", width_px=480, rotation_deg=3.0,
                          perspective=0.0, codec="MJPG", seed=31),
    "reflected-mp4v": dict(lam=0.8, mu_hat=0.4, E_hat=1.5, gamma_eq=0.040, w=1.732,
                           fps=1000.0, dur_T=10.0, look="reflected", width_px=640,
                           rotation_deg=-2.0, perspective=0.01, codec="mp4v", seed=41),
    "backlit-1024": dict(lam=2.0, mu_hat=1.0, E_hat=3.0, gamma_eq=0.050, w=1.7, fps=400.0,
                         dur_T=16.0, look="backlit", width_px=1024, rotation_deg=0.0,
                         perspective=0.02, codec="MJPG", seed=51),
    # second set (run after the first five had been analysed; same rules)
    "sds-like-200fps": dict(lam=0.74, mu_hat=0.34, E_hat=1.13, gamma_eq=0.038, w=1.732,
                            fps=200.0, dur_T=12.0, look="backlit", width_px=640,
                            rotation_deg=1.5, perspective=0.0, codec="MJPG", seed=61),
    "blg-like-png": dict(lam=3.8, mu_hat=1.39, E_hat=3.25, gamma_eq=0.048, w=1.732, fps=250.0,
                         dur_T=22.0, look="reflected", width_px=480, rotation_deg=-1.0,
                         perspective=0.01, codec="png-folder", seed=71),
    "narrow-w-1.3": dict(lam=1.0, mu_hat=0.5, E_hat=1.0, gamma_eq=0.040, w=1.3, fps=800.0,
                         dur_T=10.0, look="backlit", width_px=640, rotation_deg=0.0,
                         perspective=0.0, codec="MJPG", seed=81),
    "wide-w-2.2": dict(lam=1.2, mu_hat=0.8, E_hat=2.0, gamma_eq=0.040, w=2.2, fps=600.0,
                       dur_T=12.0, look="vignetted", width_px=800, rotation_deg=2.0,
                       perspective=0.02, codec="MJPG", seed=91),
    "blurred-320": dict(lam=0.6, mu_hat=0.3, E_hat=0.8, gamma_eq=0.035, w=1.6, fps=500.0,
                        dur_T=10.0, look="blurred", width_px=320, rotation_deg=-4.0,
                        perspective=0.0, codec="MJPG", seed=101),
}


def make_run(name: str, cfg: dict, out: Path) -> Path:
    """Simulate and render one SYNTHETIC run; returns the video path."""
    from pipeline.synthetic import render_experiment, snapshots_at
    from simulator import Geometry, Params, simulate, units

    d1 = 0.04
    T = units.t_lambda(cfg["lam"], d1, cfg["gamma_eq"])
    fps = cfg["fps"]
    rng = np.random.default_rng(cfg["seed"])
    times = (np.arange(int(cfg["dur_T"] * T * fps)) + float(rng.uniform(0.1, 0.9))) / fps
    geom = Geometry.symmetric(cfg["w"], 0.05)
    res = simulate("vfst", Params(mu_hat=cfg["mu_hat"], E_hat=cfg["E_hat"], rtol=1e-6),
                   geom, snapshot_times=times / T, t_max=float(times[-1] / T) * 1.5 + 50)
    if not res.success:
        raise RuntimeError(f"{name}: simulation failed: {res.message}")
    ext = {"mp4v": ".mp4", "png-folder": ""}.get(cfg["codec"], ".avi")
    video = out / f"{name}_synthetic{ext}"
    render_experiment(snapshots_at(res, times / T), times, path=video, codec=cfg["codec"],
                      look=cfg["look"], width_px=cfg["width_px"], fps=fps, d1_m=d1,
                      rotation_deg=cfg["rotation_deg"], perspective=cfg["perspective"],
                      seed=cfg["seed"], pre_t1_s=0.03, pins=geom.pins, smooth=4)
    return video


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", default=None, help="folder for the videos and reports")
    ap.add_argument("--only", default=None, help="comma list of configuration names")
    ap.add_argument("--closure", type=int, default=4, help="replicas per closure test")
    args = ap.parse_args(argv)
    out = Path(args.out) if args.out else Path(tempfile.mkdtemp(prefix="foamt1-closure-"))
    out.mkdir(parents=True, exist_ok=True)
    names = args.only.split(",") if args.only else list(CONFIGS)
    rows = []
    for name in names:
        cfg = CONFIGS[name]
        t0 = time.perf_counter()
        video = make_run(name, cfg, out)
        rep = out / f"{name}_report"
        fps = ["--fps", str(cfg["fps"])] if cfg["codec"] == "png-folder" else []  # a folder
        rc = subprocess.run([sys.executable, "-m", "pipeline.cli", "run", str(video),
                             "--gamma-eq", str(cfg["gamma_eq"]), "--no-conf", "--closure",
                             str(args.closure), *fps, "-o", str(rep)], cwd=ROOT).returncode
        wall = time.perf_counter() - t0
        if rc != 0:
            print(f"{name}: foamt1 run failed (exit {rc})")
            rows.append({"name": name, "failed": True})
            continue
        p = json.loads((rep / "params.json").read_text())
        truth = {"lambda": cfg["lam"], "mu": cfg["mu_hat"] * cfg["lam"],
                 "E": cfg["E_hat"] * cfg["gamma_eq"]}
        row = {"name": name, "wall_s": wall,
               "closure": p["inputs"].get("systematics", {}).get("message", "")}
        for k, tv in truth.items():
            v, s = p[k]["value"], p[k]["stderr"]
            c = p[k].get("total_err")
            row[k] = {"rel": v / tv - 1, "stat_rel": s / tv,
                      "comb_rel": c / tv if c is not None else math.nan,
                      "z_stat": (v - tv) / s,
                      "z_comb": (v - tv) / c if c else math.nan}
        rows.append(row)
        print(f"\n{name} ({wall:.0f} s): {row['closure']}")
        for k in truth:
            r = row[k]
            print(f"  {k:6s} rel {100 * r['rel']:+6.2f} %  stat {100 * r['stat_rel']:.2f} % "
                  f"(z {r['z_stat']:+5.1f})  combined {100 * r['comb_rel']:.2f} % "
                  f"(z {r['z_comb']:+5.1f})")
    ok = [r for r in rows if not r.get("failed")]
    n = 3 * len(ok)
    if n:
        cs = sum(abs(r[k]["z_stat"]) <= 2 for r in ok for k in ("lambda", "mu", "E"))
        cc = sum(abs(r[k]["z_comb"]) <= 2 for r in ok for k in ("lambda", "mu", "E"))
        print(f"\nSYNTHETIC coverage over {len(ok)} runs x 3 quantities: |z| <= 2 for "
              f"{cs}/{n} with the statistical error, {cc}/{n} with the combined one")
    (out / "check_closure.json").write_text(json.dumps(rows, indent=1))
    print(f"results: {out / 'check_closure.json'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
