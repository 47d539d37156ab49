"""Fit benchmark and method study on SYNTHETIC data with known truth.

Prints, measured in this run:
1. the wall time of one fit with uncertainties (conf_interval + profile region), model DS
   (cold: simulations included) and, if its cache exists or ``--vfst`` is given, model VF+ST;
2. joint vs paper method: errors of T_lambda and E_hat over seeds and noise levels, and how
   often the reported 95 % interval covers the truth;
3. global vs single-run fits: stderr and 95 % profile width of E_hat.

Usage: ``.venv/bin/python benchmarks/bench_fit.py [--quick] [--vfst]``.
"""

from __future__ import annotations

import math
import statistics
import sys
import time

import numpy as np
import pandas as pd

GAMMA, D1 = 0.038, 0.04


def synthetic(model, theta, T, w, *, noise, fps=250.0, t_end=1.0, seed=0, sim_params=None):
    """SYNTHETIC l1(t) in metres from a direct simulation, Gaussian noise (fraction of final)."""
    import simulator as sim

    p = sim.Params(**{**(sim_params or {}), **theta})
    r = sim.simulate(model, p, sim.Geometry.symmetric(w))
    t = np.arange(0.0, t_end, 1.0 / fps)
    l1 = D1 * np.interp(t / T, r.t, r.l1)
    rng = np.random.default_rng(seed)
    return pd.DataFrame({"t_s": t, "l1_m": l1 + rng.normal(0, noise * D1 * r.l1_final, t.size)})


def time_one_fit(model, theta, T, w, sim_params=None, cache_dir=None, reps=3):
    from pipeline import surrogate as sg
    from pipeline.fit import fit_l1

    df = synthetic(model, theta, T, w, noise=0.005, sim_params=sim_params)
    times, cpus, res = [], [], None
    for i in range(reps):
        if cache_dir is None:
            sg.clear_memory_cache()
        t0, c0 = time.perf_counter(), time.process_time()
        res = fit_l1(df, gamma_eq=GAMMA, d1_m=D1, w=w, model=model, sim_params=sim_params,
                     cache_dir=cache_dir)
        times.append(time.perf_counter() - t0)
        cpus.append(time.process_time() - c0)
        if i == 0:
            first = (times[0], res.inputs["surrogate"])
    wall = ", ".join(f"{x:.2f}" for x in times)
    cpu = ", ".join(f"{x:.2f}" for x in cpus)
    print(f"[time] {model}: wall [{wall}] s, CPU of this process [{cpu}] s "
          f"(the machine is shared: wall > CPU under load)")
    return statistics.median(times), first, res


def method_study(seeds, noises):
    from pipeline.fit import fit_l1

    rows = []
    for noise in noises:
        for seed in seeds:
            df = synthetic("ds", {"E_hat": 0.7}, 0.05, 1.8, noise=noise, seed=seed)
            for m in ("joint", "paper"):
                r = fit_l1(df, gamma_eq=GAMMA, d1_m=D1, w=1.8, model="ds", method=m,
                           region_n=11)
                T, sT = r.values.loc["T_lambda_s", ["value", "stderr"]]
                E, sE = r.values.loc["E_hat", ["value", "stderr"]]
                lo, hi = r.region.extent(0.954)["E_hat"]
                rows.append({"noise": noise, "seed": seed, "method": m,
                             "T_err": T / 0.05 - 1, "E_err": E / 0.7 - 1,
                             "T_cover": abs(T - 0.05) <= 2 * sT,
                             "E_cover_stderr": abs(E - 0.7) <= 2 * sE,
                             "E_cover_region": lo <= 0.7 <= hi})
    return pd.DataFrame(rows)


def global_study(seeds):
    from pipeline.fit import fit_global, fit_l1

    ws = (1.4, 1.8, 2.4)
    out = []
    for seed in seeds:
        tabs = [synthetic("ds", {"E_hat": 0.7}, 0.05, w, noise=0.005, seed=100 * seed + i)
                for i, w in enumerate(ws)]
        singles = [fit_l1(t, gamma_eq=GAMMA, d1_m=D1, w=w, model="ds", region_n=11)
                   for t, w in zip(tabs, ws, strict=True)]
        g = fit_global(tabs, ws=ws, gamma_eq=GAMMA, d1_m=D1, model="ds", region_n=11)

        def width(r):
            lo, hi = r.region.extent(0.954)["E_hat"]
            return math.log(hi / lo)

        out.append({"seed": seed,
                    "single_stderr_E": statistics.mean(s.values.loc["E_hat", "stderr"]
                                                       for s in singles),
                    "global_stderr_E": g.values.loc["E_hat", "stderr"],
                    "single_width95_lnE": statistics.mean(width(s) for s in singles),
                    "global_width95_lnE": width(g),
                    "global_E_err": g.values.loc["E_hat", "value"] / 0.7 - 1})
    return pd.DataFrame(out)


def main(argv):
    quick = "--quick" in argv
    import os

    print("SYNTHETIC data (simulations + Gaussian noise), known truth.")
    print(f"load average at start: {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores")
    med, (first, sur), res = time_one_fit("ds", {"E_hat": 0.7}, 0.05, 1.8)
    print(f"[time] one DS fit with conf_interval + profile region: first {first:.2f} s "
          f"({sur['n_simulations_run']} simulations, {sur['simulation_seconds']:.2f} s of "
          f"them), median of 3 {med:.2f} s")
    if "--vfst" in argv:
        sp = {"seg_length": 0.05, "eq_tol": 1e-6}
        med, (first, sur), res = time_one_fit("vfst", {"mu_hat": 0.336, "E_hat": 1.126}, 0.3,
                                              1.8, sim_params=sp, cache_dir=".foamt1-cache",
                                              reps=2)
        print(f"[time] one VF+ST fit (seg_length 0.05) with uncertainties: first {first:.1f} s"
              f" ({sur['n_simulations_run']} simulations run, {sur['simulation_seconds']:.1f} s"
              f" of simulation), with the cache warm: {med:.1f} s")
        print(res.fit_report())
    seeds = range(3) if quick else range(8)
    ms = method_study(seeds, (0.002, 0.005, 0.01))
    summ = ms.groupby(["noise", "method"]).agg(
        T_abs_err_median=("T_err", lambda x: float(np.median(np.abs(x)))),
        E_abs_err_median=("E_err", lambda x: float(np.median(np.abs(x)))),
        T_2sigma_coverage=("T_cover", "mean"),
        E_2sigma_coverage=("E_cover_stderr", "mean"),
        E_region95_coverage=("E_cover_region", "mean"))
    with pd.option_context("display.width", 200, "display.max_columns", None,
                           "display.precision", 3):
        print(f"\n[joint vs paper] DS, E_hat = 0.7, T = 0.05 s, w = 1.8, 250 fps, "
              f"{len(seeds)} seeds per noise level")
        print(summ)
        gs = global_study(range(2) if quick else range(4))
        print("\n[global vs single] DS, three runs w = 1.4, 1.8, 2.4, noise 0.5 %")
        print(gs)
        print(f"ratio global/single stderr(E_hat): "
              f"{(gs.global_stderr_E / gs.single_stderr_E).median():.2f}; "
              f"95 % width: {(gs.global_width95_lnE / gs.single_width95_lnE).median():.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
