r"""Make the bundled SYNTHETIC example experiments ``data/sds/`` and ``data/blg/``.

Everything this script writes is SYNTHETIC: the films are simulated with the VF+ST model
(:func:`simulator.simulate`, model ``vfst``) at the parameters implied by the paper's Table I
(read with :func:`simulator.units.paper_dimensionless`), drawn by the renderer
:func:`pipeline.synthetic.render_experiment`, and saved with their exact truth. No real footage
is involved.

Per solution it writes, in ``data/<sol>/``:

* ``<sol>_synthetic.<avi|mp4>`` — the video (pre-T1 phase included, so the T1 frame must be
  found), with the renderer's ``.synthetic.json`` sidecar and exact ``.truth.csv`` beside it;
* ``<sol>_synthetic_l1.csv`` + ``<sol>_synthetic_l1.json`` — an l1(t) table made from the truth
  with realistic measurement noise (columns ``frame, t_s, l1_m, l1_px, l1_err_m, ok, flags``;
  times counted from the first post-T1 frame, as a lab would, so they carry the sub-frame T1
  offset of a real recording);
* ``generating_values.json`` — every value used to make the data (the truth a fit is judged
  against), with ``"synthetic": true``.

Usage: ``.venv/bin/python data/make_examples.py [--out data] [--only sds|blg]``. Deterministic
(seeded); takes a few seconds per solution plus the vfst simulation.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

import numpy as np

#: Physical set-up common to both examples (SI).
D1_M = 0.04
W = math.sqrt(3.0)
L0 = 0.05

#: Per-solution recording choices. SDS relaxes in ~0.06 s to 99 % (T_lambda ~ 31 ms): filmed
#: fast. BLG takes ~0.9 s to 99 % (T_lambda ~ 127 ms): filmed slower. Different looks show
#: that nothing is tuned to one appearance. Both are MJPG (every frame compressed on its own):
#: BLG was first written as mp4v, whose motion-compensated frames lag the moving films and
#: gave a time-correlated l1 error (-0.13 px over the first 5 frames, -0.06 px over frames
#: 80-200, against +-0.03 px for MJPG and 0.02 px RMS for lossless PNG of the same scenes),
#: enough to move the fitted lambda by +10 %. Inter-frame codecs are still in the stage-one
#: benchmark (benchmarks/bench_extract.py); for rheology, record intra-frame or lossless.
#: Films are drawn as the cubic spline through the simulated nodes (``smooth``: 4 points per
#: 0.02 d1 segment), as a camera sees a real, smooth film; drawn as the polygon itself, the
#: corners sit up to ~0.04 px off the curve. (With everything else equal, this alone moved the
#: SDS video's fitted lambda from +1.9 % to -0.8 % and E from -3.1 % to +0.1 %: a measure of
#: how much sub-0.05 px details of one video move a single-run fit.)
#: BLG is filmed at 500 fps (63 frames per T_lambda; SDS 1000 fps, 31 per T_lambda): for a
#: large mu_hat the rise is VF-like only during the first ~0.1 T_lambda, so those few frames
#: carry most of what fixes lambda (at 200 fps a -0.04 px error on the first 3 post-T1
#: frames alone moved the fitted lambda by +5 %).
EXAMPLES: dict[str, dict] = {
    "sds": {"solution": "SDS", "fps": 1000.0, "duration_T": 10.0, "pre_t1_s": 0.025,
            "look": "backlit", "codec": "MJPG", "ext": ".avi", "width_px": 480,
            "rotation_deg": 2.0, "perspective": 0.0, "seed": 1, "noise_px": 0.35,
            "quality": None, "smooth": 4},
    "blg": {"solution": "BLG", "fps": 500.0, "duration_T": 22.0, "pre_t1_s": 0.12,
            "look": "reflected", "codec": "MJPG", "ext": ".avi", "width_px": 480,
            "rotation_deg": -3.0, "perspective": 0.02, "seed": 2, "noise_px": 0.35,
            "quality": None, "smooth": 4},
}


def make_example(key: str, out: Path, *, progress: bool = True) -> dict:
    """Simulate, render and write one SYNTHETIC example; return its generating values."""
    import time

    import pandas as pd

    import simulator
    from pipeline.atomic import write_text_atomic
    from pipeline.sweepcache import code_version
    from pipeline.synthetic import render_experiment, snapshots_at
    from simulator import Geometry, Params, simulate, units

    cfg = EXAMPLES[key]
    sol = cfg["solution"]
    paper = units.paper_dimensionless(sol)
    gamma_eq, lam = paper["gamma_eq"], paper["lam"]
    mu_hat, E_hat = paper["mu_hat"], paper["E_hat"]
    T = units.t_lambda(lam, D1_M, gamma_eq)
    fps = float(cfg["fps"])
    rng = np.random.default_rng(cfg["seed"])
    # the T1 falls between two frames: first post-T1 frame at a random sub-frame offset
    t_first = float(rng.uniform(0.05, 0.95)) / fps
    n_post = int(math.ceil(cfg["duration_T"] * T * fps))
    times_s = t_first + np.arange(n_post) / fps
    geom = Geometry.symmetric(W, L0)
    # tight time stepping: the truth must be exact to well below stage one's errors (at the
    # default rtol 1e-4 the curve carries ~0.01 px RMS of numerical error, which alone moves
    # a BLG-like lambda by ~1 %)
    params = Params(E_hat=E_hat, mu_hat=mu_hat, rtol=1e-6)
    tau = times_s / T
    t0 = time.perf_counter()
    res = simulate("vfst", params, geom, snapshot_times=tau, t_max=float(tau[-1]) * 1.5 + 50)
    sim_wall_s = time.perf_counter() - t0
    if not res.success:
        raise RuntimeError(f"{sol}: simulation failed: {res.message}")
    shapes = snapshots_at(res, tau)

    d = out / key
    d.mkdir(parents=True, exist_ok=True)
    video = d / f"{key}_synthetic{cfg['ext']}"
    truth = render_experiment(
        shapes, times_s, path=video, codec=cfg["codec"], quality=cfg["quality"],
        progress=progress, look=cfg["look"], width_px=cfg["width_px"], fps=fps, d1_m=D1_M,
        rotation_deg=cfg["rotation_deg"], perspective=cfg["perspective"],
        seed=cfg["seed"], pre_t1_s=cfg["pre_t1_s"], pins=geom.pins,
        smooth=cfg.get("smooth", 1))
    meta = truth.attrs

    # l1 CSV from the truth with realistic noise: Gaussian vertex-distance noise of
    # noise_px pixels (a good sub-pixel tracker), times from the first post-T1 frame.
    px_per_m = float(meta["px_per_m_nominal"])
    post = truth[truth["phase"] == "post_t1"].copy()
    t1_frame = int(meta["t1_frame"])
    sig_m = cfg["noise_px"] / px_per_m
    noise = rng.normal(0.0, sig_m, size=len(post))
    l1_m = post["l1_m"].to_numpy() + noise
    csv = pd.DataFrame({
        "frame": post["frame"].to_numpy(int),
        "t_s": (post["frame"].to_numpy(int) - t1_frame) / fps,
        "l1_m": l1_m, "l1_px": l1_m * px_per_m,
        "l1_err_m": np.full(len(post), sig_m), "ok": True, "flags": "synthetic",
    })
    csv_path = d / f"{key}_synthetic_l1.csv"
    write_text_atomic(csv_path, csv.to_csv(index=False, float_format="%.9g"))
    side = {"synthetic": True, "px_per_m": px_per_m, "d1_m": D1_M, "d2_m": W * D1_M, "w": W,
            "fps": fps, "t1_frame": t1_frame, "t1_time_s": -t_first,
            "source": f"SYNTHETIC: made from {video.name}'s truth by data/make_examples.py",
            "noise_px": cfg["noise_px"]}
    write_text_atomic(d / f"{key}_synthetic_l1.json", json.dumps(side, indent=2))

    gen = {
        "synthetic": True,
        "what": f"SYNTHETIC {sol}-like T1 experiment (not real footage); simulated with vfst "
                "and rendered by pipeline.synthetic at Table I's parameters",
        "solution": sol, "model": "vfst",
        "sim_params": {"transfer": params.transfer, "vertex_drag": params.vertex_drag,
                       "seg_length": params.seg_length, "rtol": params.rtol,
                       "Dm_hat": "1/mu_hat (coupled)"},
        "gamma_eq": gamma_eq, "d1_m": D1_M, "d2_m": W * D1_M, "w": W, "l0_d1": L0,
        "lambda": lam, "mu_hat": mu_hat, "E_hat": E_hat,
        "mu": units.mu_from_hat(mu_hat, lam), "E": units.E_from_hat(E_hat, gamma_eq),
        "mu_paper_mPa_m_s": units.mu_paper_label(mu_hat, lam, D1_M),
        "E_paper_mN_m": units.E_paper_label(E_hat, gamma_eq),
        "T_lambda_s": T, "criterion": units.PAPER_TABLE_I[sol]["criterion"],
        "l1_final_m": float(res.l1_final) * D1_M,
        "time_to_0.99_s": float(res.time_to_fraction(0.99)) * T,
        "time_to_0.85_s": float(res.time_to_fraction(0.85)) * T,
        "fps": fps, "t1_between_frames_offset_s": t_first, "t1_frame": t1_frame,
        "n_frames": int(meta["n_frames"]), "pre_t1_s": cfg["pre_t1_s"],
        "video": video.name, "codec": cfg["codec"], "look": cfg["look"],
        "render_smooth": cfg.get("smooth", 1),
        "width_px": int(meta["width_px"]), "height_px": int(meta["height_px"]),
        "rotation_deg": cfg["rotation_deg"], "perspective": cfg["perspective"],
        "px_per_m": px_per_m, "csv": csv_path.name, "csv_noise_px": cfg["noise_px"],
        "csv_noise_m": sig_m, "seed": cfg["seed"],
        "simulator_version": simulator.__version__,
        "simulator_code": code_version(),
        "sim_wall_s": sim_wall_s,
        "units": {"lambda": "Pa s/m", "mu": "Pa s/m", "E": "N/m", "gamma_eq": "N/m",
                  "T_lambda_s": "s"},
    }
    write_text_atomic(d / "generating_values.json", json.dumps(gen, indent=2))
    return gen


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", default=str(Path(__file__).parent), help="output folder")
    ap.add_argument("--only", choices=sorted(EXAMPLES), default=None)
    args = ap.parse_args(argv)
    out = Path(args.out)
    for key in ([args.only] if args.only else sorted(EXAMPLES)):
        gen = make_example(key, out)
        print(f"{key}: {gen['n_frames']} frames at {gen['fps']:g} fps, T_lambda = "
              f"{gen['T_lambda_s'] * 1e3:.1f} ms -> {out / key}")
    return 0


if __name__ == "__main__":
    sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
    sys.exit(main())
