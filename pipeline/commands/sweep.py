"""``foamt1 sweep``: a parameter grid (options or a TOML file) -> one CSV of results.

Examples
--------
``foamt1 sweep --model vfst --mu-hat 0.1:1:10 --E-hat 0.1:2:10 -o sweep.csv``
``foamt1 sweep --grid grid.toml --dask tcp://10.0.0.5:8786 -o sweep.csv``
"""

from __future__ import annotations

import argparse


def configure(parser: argparse.ArgumentParser) -> None:
    axis = ("an axis: 'start:stop:num' (inclusive), 'log:start:stop:num' or a list 'a,b,c'")
    parser.add_argument("--model", default=None,
                        help="vfst (default), vf, st or ds (case-insensitive)")
    parser.add_argument("--mu-hat", dest="mu_hat", metavar="AXIS", help=f"mu_hat: {axis}")
    parser.add_argument("--E-hat", dest="E_hat", metavar="AXIS", help=f"E_hat: {axis}")
    parser.add_argument("--Dm-hat", dest="Dm_hat", metavar="AXIS",
                        help=f"Dm_hat (default coupled 1/mu_hat): {axis}")
    parser.add_argument("--axis", action="append", default=[], metavar="NAME=AXIS",
                        help="any other Params field or w / l0, e.g. --axis seg_length=0.02,0.01")
    parser.add_argument("--grid", metavar="TOML",
                        help="sweep file ([params], [grid], [options], [[points]]); command-line "
                        "axes are added to its grid")
    parser.add_argument("--t-end", dest="t_end", type=float, default=None,
                        help="stop every run at this dimensionless time (default: equilibrium)")
    parser.add_argument("--t-max", dest="t_max", type=float, default=None,
                        help="upper time limit when running to equilibrium")
    parser.add_argument("--outputs", default=None,
                        help="comma list of output columns (default: t80, l1_final, "
                        "alpha_final, Gamma/gamma finals, reached_equilibrium; also tNN)")
    parser.add_argument("--dask", metavar="tcp://HOST:PORT", default=None,
                        help="run on this existing Dask scheduler instead of local processes")
    parser.add_argument("--workers", type=int, default=None,
                        help="local worker processes (default: number of CPUs)")
    parser.add_argument("--cache-dir", default=".foamt1-cache",
                        help="result cache (default .foamt1-cache)")
    parser.add_argument("--no-cache", action="store_true", help="do not read or write the cache")
    parser.add_argument("--retry-failed", action="store_true",
                        help="recompute points whose cached outcome is an error")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    parser.add_argument("-o", "--output", required=True, help="CSV file to write")


def run(args: argparse.Namespace) -> int:
    import sys

    import simulator

    from ..atomic import atomic_path, check_file_output
    from ..errors import InputError
    from ..sweep import DEFAULT_OUTPUTS, grid, parse_axis, read_sweep_toml, run_sweep

    check_file_output(args.output)

    spec = read_sweep_toml(args.grid) if args.grid else None
    axes: dict[str, list] = {}
    for name in ("mu_hat", "E_hat", "Dm_hat"):
        text = getattr(args, name)
        if text is not None:
            try:
                axes[name] = parse_axis(text)
            except ValueError as exc:
                raise InputError(str(exc), f"--{name.replace('_', '-')}") from None
    for item in args.axis:
        name, sep, text = item.partition("=")
        if not sep or not name.strip():
            raise InputError(f"cannot read {item!r}", "--axis", "write NAME=AXIS, e.g. "
                             "--axis seg_length=0.02,0.01")
        try:
            axes[name.strip()] = parse_axis(text)
        except ValueError as exc:
            raise InputError(str(exc), f"--axis {name}") from None

    base_fields = dict(spec.base) if spec else {}
    if spec and spec.points and axes:
        points = [{**p, **q} for p in spec.points for q in grid(**axes)]
    elif spec and spec.points:
        points = list(spec.points)
    elif axes:
        points = grid(**axes)
    else:
        raise InputError("no parameter grid given", "foamt1 sweep",
                         "give --mu-hat/--E-hat/--Dm-hat/--axis or --grid FILE.toml")
    model = args.model or (spec.model if spec and spec.model else "vfst")
    if model.lower() not in simulator.MODELS:
        raise InputError(f"unknown model {model!r}", "--model",
                         f"use one of {', '.join(simulator.MODELS)}")

    geo_fields = {k: base_fields.pop(k) for k in ("w", "l0") if k in base_fields}
    try:
        base = simulator.Params(**base_fields)
        geometry = (simulator.Geometry.symmetric(**geo_fields) if geo_fields
                    else simulator.Geometry())
    except (TypeError, ValueError) as exc:
        raise InputError(f"bad fixed parameters ({exc})", args.grid or "foamt1 sweep") from None
    options = dict(spec.options) if spec else {}
    if args.t_end is not None:
        options["t_end"] = args.t_end
    if args.t_max is not None:
        options["t_max"] = args.t_max
    outputs = (tuple(s.strip() for s in args.outputs.split(",") if s.strip())
               if args.outputs else DEFAULT_OUTPUTS)
    if args.workers is not None and args.workers < 1:
        raise InputError(f"--workers must be >= 1, got {args.workers}", "--workers")
    try:
        df = run_sweep(points, model=model, base_params=base, geometry=geometry,
                       outputs=outputs, options=options,
                       cache_dir=None if args.no_cache else args.cache_dir,
                       client=args.dask, n_workers=args.workers,
                       progress=not args.no_progress, retry_failed=args.retry_failed)
    except ValueError as exc:
        raise InputError(str(exc), "foamt1 sweep") from None
    except ImportError as exc:
        raise InputError(str(exc), "--dask") from None
    except OSError as exc:  # Dask scheduler unreachable
        raise InputError(f"cannot reach the Dask scheduler ({exc})", f"--dask {args.dask}",
                         "check the address and that `dask scheduler` is running") from None
    with atomic_path(args.output) as tmp:
        df.to_csv(tmp, index=False)
    n_fail = int((~df["success"]).sum())
    print(f"foamt1 sweep: {len(df)} points ({df.attrs['n_computed']} computed, "
          f"{int(df['cached'].sum())} from cache, {n_fail} failed) -> {args.output}",
          file=sys.stderr)
    return 0 if n_fail < len(df) else 1
