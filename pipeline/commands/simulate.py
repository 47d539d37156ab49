"""``foamt1 simulate``: run one simulation of the T1 relaxation and write its history CSV.

Example
-------
``foamt1 simulate --model vfst --E-hat 1 --mu-hat 1 -o history.csv --plot l1.png``

Everything is dimensionless (lengths d1, time T_lambda; DS: mu*/gamma_eq). The CSV has one row
per accepted time step, first columns ``t,l1`` then the rest of
:data:`simulator.HISTORY_COLUMNS`; a comment-free header. Files are written atomically.
"""

from __future__ import annotations

import argparse
import math


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--model", default="vfst", type=str.lower,
                        choices=("vfst", "vf", "st", "ds"), help="model (default vfst)")
    parser.add_argument("--E-hat", dest="E_hat", type=float, default=1.0,
                        help="Gibbs elasticity over gamma_eq, >= 0 (default 1)")
    parser.add_argument("--mu-hat", dest="mu_hat", type=float, default=1.0,
                        help="surface drag over plate drag, > 0 (default 1)")
    parser.add_argument("--width", type=float, default=math.sqrt(3.0),
                        help="w = d2/d1 of the symmetric device, > 1/sqrt(3) (default sqrt 3)")
    parser.add_argument("--l0", type=float, default=0.05,
                        help="initial new-film length in d1 (default 0.05)")
    parser.add_argument("--D-m", dest="Dm_hat", type=float, default=None,
                        help="vertex transfer coefficient, >= 0 (default coupled: 1/mu_hat)")
    parser.add_argument("--transfer", default="symmetric", choices=("symmetric", "cyclic"),
                        help="vertex transfer form (default symmetric; cyclic = paper Eq. 14)")
    parser.add_argument("--vertex-drag", default="normal", choices=("normal", "sum", "half"),
                        help="vertex drag (default normal; sum = paper Eq. 10)")
    parser.add_argument("--seg-length", type=float, default=0.02,
                        help="target segment length h in d1 (default 0.02)")
    parser.add_argument("--rtol", type=float, default=1e-4,
                        help="time-integration relative tolerance (default 1e-4)")
    parser.add_argument("--t-end", type=float, default=None,
                        help="stop time (default: run to equilibrium)")
    parser.add_argument("--t-max", type=float, default=200.0,
                        help="time limit when running to equilibrium (default 200)")
    parser.add_argument("-o", "--output", required=True, help="history CSV to write")
    parser.add_argument("--plot", default=None, help="optional PNG of l1(t)")


def run(args: argparse.Namespace) -> int:
    import logging

    import simulator as sim

    from ..atomic import atomic_path, check_file_output
    from ..errors import InputError

    log = logging.getLogger(__name__)
    check_file_output(args.output)
    if args.plot:
        check_file_output(args.plot, "--plot")
    try:
        params = sim.Params(E_hat=args.E_hat, mu_hat=args.mu_hat, Dm_hat=args.Dm_hat,
                            transfer=args.transfer, vertex_drag=args.vertex_drag,
                            seg_length=args.seg_length, rtol=args.rtol)
        geometry = sim.Geometry.symmetric(args.width, l0=args.l0)
    except ValueError as exc:
        raise InputError(str(exc), "command line", "see `foamt1 simulate --help` for the "
                         "allowed ranges") from None
    if args.t_end is not None and not args.t_end > 0:
        raise InputError(f"--t-end must be > 0, got {args.t_end}", "command line",
                         "omit it to run to equilibrium")
    try:
        result = sim.simulate(args.model, params, geometry, t_end=args.t_end, t_max=args.t_max)
    except sim.SimulationError as exc:
        raise InputError(f"the simulation blew up: {exc}", f"model {args.model}",
                         "try a smaller --seg-length or --rtol") from None
    hist = result.history
    with atomic_path(args.output, suffix=".csv") as tmp:
        hist.to_csv(tmp, index=False, float_format="%.10g")
    log.info("%s: %s; wrote %d rows to %s", args.model, result.message, len(hist), args.output)
    if args.plot:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, ax = plt.subplots(figsize=(5, 3.5))
        ax.plot(hist["t"], hist["l1"], label=f"{args.model} (Ê={args.E_hat:g}, μ̂={args.mu_hat:g})")
        ax.set_xlabel("t / T_λ" if args.model != "ds" else "t / (μ*/γ_eq)")
        ax.set_ylabel("l1 / d1")
        ax.legend()
        fig.tight_layout()
        with atomic_path(args.plot, suffix=".png") as tmp:
            fig.savefig(tmp, dpi=120)
        plt.close(fig)
    print(f"{args.model}: {result.message}; l1_final = {result.l1_final:.6g}; "
          f"wrote {args.output}" + (f" and {args.plot}" if args.plot else ""))
    return 0 if result.success else 1
