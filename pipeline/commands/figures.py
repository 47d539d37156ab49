"""``foamt1 figures``: regenerate the paper's simulation figures (PNG + CSV + index pages).

Example: ``foamt1 figures -o reports/figures`` (add ``--quick`` for reduced grids).
"""

from __future__ import annotations

import argparse


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("-o", "--output", default="reports/figures",
                        help="output directory, replaced atomically (default reports/figures)")
    parser.add_argument("--quick", action="store_true",
                        help="reduced grids and coarser films (a fast look; used by the tests)")
    parser.add_argument("--only", default=None, metavar="LABELS",
                        help="comma list of figures, e.g. fig_r1,fig_E1 (default: all)")
    parser.add_argument("--model", default="vfst",
                        help="model of the VF+ST figures (default vfst)")
    parser.add_argument("--seg-length", dest="seg_length", type=float, default=None,
                        help="segment length h of the film models in d1 (default 0.02; "
                        "quick 0.05)")
    parser.add_argument("--dask", metavar="tcp://HOST:PORT", default=None,
                        help="run the simulations on this Dask scheduler")
    parser.add_argument("--workers", type=int, default=None,
                        help="local worker processes (default: number of CPUs)")
    parser.add_argument("--cache-dir", default=".foamt1-cache",
                        help="simulation cache (default .foamt1-cache)")
    parser.add_argument("--no-cache", action="store_true", help="do not read or write the cache")
    parser.add_argument("--no-progress", action="store_true", help="no progress bars")


def run(args: argparse.Namespace) -> int:
    import sys

    import simulator

    from ..errors import InputError
    from ..figures import FIGURES, FigureConfig, write_figures

    names = FIGURES
    if args.only:
        names = tuple(s.strip() for s in args.only.split(",") if s.strip())
        bad = [n for n in names if n not in FIGURES]
        if bad:
            raise InputError(f"unknown figures {bad}", "--only",
                             f"choose from {', '.join(FIGURES)}")
    if args.model.lower() not in simulator.MODELS:
        raise InputError(f"unknown model {args.model!r}", "--model",
                         f"use one of {', '.join(simulator.MODELS)}")
    if args.seg_length is not None and not 0 < args.seg_length <= 0.5:
        raise InputError(f"--seg-length must be in (0, 0.5] d1, got {args.seg_length}",
                         "--seg-length")
    if args.workers is not None and args.workers < 1:
        raise InputError(f"--workers must be >= 1, got {args.workers}", "--workers")
    client = None
    if args.dask:
        try:
            from dask.distributed import Client
        except ImportError:
            raise InputError("dask.distributed is not installed", "--dask",
                             "pip install 'foamt1[dask]'") from None
        try:
            client = Client(args.dask)
        except OSError as exc:
            raise InputError(f"cannot reach the Dask scheduler ({exc})", f"--dask {args.dask}",
                             "check the address and that `dask scheduler` is running") from None
    cfg = FigureConfig(quick=args.quick, model=args.model.lower(), seg_length=args.seg_length,
                       cache_dir=None if args.no_cache else args.cache_dir, client=client,
                       n_workers=args.workers, progress=not args.no_progress)
    try:
        done = write_figures(args.output, cfg, names=names)
    finally:
        if client is not None:
            client.close()
    built = {r.name for r in done}
    for r in done:
        counts: dict[str, int] = {}
        for v in r.verdicts:
            counts[v.status] = counts.get(v.status, 0) + 1
        tally = ", ".join(f"{n} {k}" for k, n in sorted(counts.items()))
        print(f"{r.name}: {tally}", file=sys.stderr)
    for n in names:
        if n not in built:
            print(f"{n}: FAILED (see {args.output}/index.md)", file=sys.stderr)
    print(f"foamt1 figures: {len(built)}/{len(names)} figures -> {args.output}/index.html",
          file=sys.stderr)
    return 0 if len(built) == len(names) else 1
