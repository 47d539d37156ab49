"""Speed (and, with ``--accuracy``, the convergence study) of the film-network simulator.

Usage::

    .venv/bin/python benchmarks/bench_simulator.py              # timings
    .venv/bin/python benchmarks/bench_simulator.py --accuracy   # + convergence / switch study

Timings: median wall time of one converged vfst relaxation (mu_hat = E_hat = 1, w = sqrt 3,
to equilibrium, default resolution h = 0.02, rtol = 1e-4) and of a 10 x 10 (mu_hat, E_hat) sweep
(mu_hat in [0.1, 1], E_hat in [0.1, 2]) run serially in this process (targets 0.5 s and 60 s).
CPU time is printed too: on a shared machine it is the better measure of the code's own cost.
Also printed: right-hand-side evaluations per relaxation, the time of one right-hand side on
the device at t = 1, and (``--rkc-only``) the same with the implicit BDF tail switched off
(``simulator.integrate.BDF_STAGES = None``, the reference RKC-only path).
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402

import simulator as sim  # noqa: E402


def _time(fn, repeat: int):
    wall, cpu = [], []
    for _ in range(repeat):
        w0, c0 = time.perf_counter(), time.process_time()
        out = fn()
        wall.append(time.perf_counter() - w0)
        cpu.append(time.process_time() - c0)
    return statistics.median(wall), statistics.median(cpu), out


def _t80(args):
    """t80 of one sweep point and the CPU seconds it took (in whichever process ran it)."""
    m, E = args
    c0 = time.process_time()
    t80 = sim.simulate("vfst", sim.Params(E_hat=E, mu_hat=m)).time_to_fraction(0.8)
    return t80, time.process_time() - c0


def _rhs_cost(model: str, repeat: int = 2000) -> tuple[float, int]:
    """Median microseconds of one right-hand side of the device at t = 1 (and its size)."""
    from simulator.films import run
    from simulator.network import Network
    from simulator.rhs import Dynamics

    p = sim.Params(E_hat=1.0, mu_hat=1.0)
    state = run(Network.device(sim.Geometry(), p.seg_length), p, model, t_end=1.0,
                t1_length=min(0.5 * p.seg_length, 0.025)).network
    dyn = Dynamics(state, p, model)
    y = dyn.pack(state)
    ts = []
    for _ in range(5):
        t0 = time.perf_counter()
        for _ in range(repeat):
            dyn.rhs(y)
        ts.append((time.perf_counter() - t0) / repeat * 1e6)
    return statistics.median(ts), dyn.n


def _count_rhs(model: str) -> tuple[int, int, int]:
    from simulator.films import run
    from simulator.network import Network

    p = sim.Params(E_hat=1.0, mu_hat=1.0)
    out = run(Network.device(sim.Geometry(), p.seg_length), p, model,
              t1_length=min(0.5 * p.seg_length, 0.025))
    return out.log.n_rhs, out.log.n_steps, out.log.n_bdf_steps


def timings(repeat: int, sweep: bool, jobs: int = 1) -> None:
    print(f"load average before: {os.getloadavg()}")
    for model in ("vfst", "vf", "st"):
        w, c, r = _time(lambda m=model: sim.simulate(m, sim.Params(E_hat=1.0, mu_hat=1.0)),
                        repeat)
        us, n = _rhs_cost(model)
        nrhs, nsteps, nbdf = _count_rhs(model)
        print(f"{model:5s} one relaxation to equilibrium: median wall {w:.3f} s, cpu {c:.3f} s "
              f"({r.n_steps} steps, t_end {r.t[-1]:.1f}, t80 {r.time_to_fraction(0.8):.6f}); "
              f"{nrhs} RHS evaluations ({nsteps} steps, {nbdf} of them BDF); one RHS "
              f"{us:.1f} us ({n} unknowns)", flush=True)
    if sweep:
        mus = np.linspace(0.1, 1.0, 10)
        Es = np.linspace(0.1, 2.0, 10)

        grid = [(m, E) for m in mus for E in Es]

        def run_sweep():
            if jobs == 1:
                return [_t80(a) for a in grid]
            from concurrent.futures import ProcessPoolExecutor

            with ProcessPoolExecutor(jobs) as ex:
                return list(ex.map(_t80, grid, chunksize=5))

        w, c, res = _time(run_sweep, 1)
        t80s = [r[0] for r in res]
        cpus = [r[1] for r in res]
        print(f"vfst 10 x 10 sweep ({jobs} process(es)): wall {w:.1f} s, CPU summed over the "
              f"runs {sum(cpus):.1f} s (median {statistics.median(cpus):.3f} s, max "
              f"{max(cpus):.3f} s per run); t80 range {min(t80s):.3f} .. {max(t80s):.3f}")
    print(f"load average after: {os.getloadavg()}")


def accuracy() -> None:
    base = dict(E_hat=1.0, mu_hat=1.0)
    print("\nconvergence of t80 (w = sqrt 3), halving h and rtol together")
    for model in ("vf", "vfst", "st"):
        vals = []
        for h, rtol in ((0.08, 4e-4), (0.04, 2e-4), (0.02, 1e-4), (0.01, 5e-5)):
            r = sim.simulate(model, sim.Params(**base, seg_length=h, rtol=rtol))
            vals.append(r.time_to_fraction(0.8))
            print(f"  {model:5s} h={h:<5g} rtol={rtol:<7g} t80={vals[-1]:.6f} "
                  f"l1_final={r.l1_final:.8f}", flush=True)
        d = np.abs(np.diff(vals))
        orders = np.log2(d[:-1] / d[1:])
        print(f"  {model:5s} successive changes {d}, observed orders {orders}, change at the "
              f"default h=0.02 -> 0.01: {abs(vals[3] / vals[2] - 1) * 100:.3f} %")
    print("\nsensitivity of t80 to the questionable switches (vfst, E=mu=1, default h)")
    ref = sim.simulate("vfst", sim.Params(**base)).time_to_fraction(0.8)
    print(f"  default (vertex_drag=normal, transfer=symmetric): t80 = {ref:.5f}")
    for kw in (dict(vertex_drag="sum"), dict(vertex_drag="half"), dict(transfer="cyclic")):
        t = sim.simulate("vfst", sim.Params(**base, **kw)).time_to_fraction(0.8)
        print(f"  {kw}: t80 = {t:.5f} ({(t / ref - 1) * 100:+.2f} %)")
    for kw in (dict(vertex_drag="sum"),):
        vals = [sim.simulate("vfst", sim.Params(**base, **kw, seg_length=h)).time_to_fraction(0.8)
                for h in (0.04, 0.02, 0.01)]
        print(f"  {kw} at h = 0.04/0.02/0.01: t80 = {vals}")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--no-sweep", action="store_true")
    ap.add_argument("--accuracy", action="store_true")
    ap.add_argument("--jobs", type=int, default=1, help="processes for the sweep")
    ap.add_argument("--rkc-only", action="store_true",
                    help="switch the implicit BDF tail off (reference RKC-only path)")
    args = ap.parse_args(argv)
    if args.rkc_only:
        import simulator.integrate as integ

        integ.BDF_STAGES = None
        print("RKC only (BDF tail switched off)")
    print(f"machine: {platform.machine()} cores={os.cpu_count()} "
          f"python={platform.python_version()} numpy={np.__version__}")
    timings(args.repeat, not args.no_sweep, args.jobs)
    if args.accuracy:
        accuracy()
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:] if __name__ == "__main__" and len(sys.argv) > 1 else []))
