"""The ``foamt1`` console command. Owns logging and progress bars; each subcommand lives in
``pipeline/commands/<name>.py`` with ``configure(parser)`` and ``run(args) -> int`` and imports
its heavy dependencies inside ``run`` (so ``foamt1 simulate`` never loads OpenCV)."""

from __future__ import annotations

import argparse
import importlib
import logging
import sys

from .errors import InputError

#: subcommand -> (module, one-line help)
COMMANDS = {
    "simulate": ("pipeline.commands.simulate", "run one simulation and write its history CSV"),
    "extract": ("pipeline.commands.extract", "extract l1(t) from videos or frame folders"),
    "run": ("pipeline.commands.run", "full pipeline: input -> l1(t) -> fit -> report"),
    "table1": ("pipeline.commands.table1", "replicate the paper's Table I on the bundled data"),
    "figures": ("pipeline.commands.figures", "regenerate the paper's simulation figures"),
    "sweep": ("pipeline.commands.sweep", "run a parameter sweep (local processes or Dask)"),
    "demo": ("pipeline.commands.demo", "everything `make demo` does"),
}


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="foamt1",
        description="Soap-film T1 experiments to rheology: video or CSV -> l1(t) -> VF+ST fit "
        "of the plate drag lambda, surface viscosity mu and Gibbs elasticity E.",
        epilog="Run `foamt1 COMMAND --help` for the options of a command.",
    )
    parser.add_argument("-v", "--verbose", action="count", default=0, help="more logging")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, (modname, help_) in COMMANDS.items():
        try:
            mod = importlib.import_module(modname)
        except ModuleNotFoundError as exc:  # a command not built yet
            if exc.name != modname:
                raise
            continue
        p = sub.add_parser(name, help=help_, description=help_)
        mod.configure(p)
        p.set_defaults(_module=mod)
    return parser


def _terminate_as_interrupt():
    """SIGTERM (a job scheduler, ``kill``) ends a command like Ctrl-C: KeyboardInterrupt, so
    that temporary files are removed, the previous outputs kept and worker processes stopped.
    Returns a function restoring the previous handler."""
    import signal
    import threading

    if threading.current_thread() is not threading.main_thread():
        return lambda: None

    def handler(signum, frame):
        raise KeyboardInterrupt(f"signal {signum}")

    try:
        old = signal.signal(signal.SIGTERM, handler)
    except (ValueError, OSError, AttributeError):  # not available here
        return lambda: None
    return lambda: signal.signal(signal.SIGTERM, old)


#: the commands that extract l1 from videos (they run the compiled detector)
_EXTRACTING = ("extract", "run", "table1", "demo")


def _note_first_compile(command: str, inputs=()) -> None:
    """Say so before a run that will compile the detector's kernels (~30 s of silence
    otherwise, the first time after installing or updating foamt1); ``foamt1 run`` only
    when an input is not a CSV."""
    if command not in _EXTRACTING:
        return
    if command == "run" and all(str(p).lower().endswith(".csv") for p in inputs):
        return
    from . import compiled

    if not compiled.kernels_cached():
        print("foamt1: compiling the detector's kernels for this version of foamt1 (once, "
              "about 30 s on 2 cores; later runs load them in about 1 s) ...",
              file=sys.stderr, flush=True)


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.WARNING - 10 * min(args.verbose, 2),
                        format="%(levelname)s %(name)s: %(message)s")
    if not getattr(args, "_module", None):
        parser.print_help()
        return 2
    restore = _terminate_as_interrupt()
    try:
        _note_first_compile(args.command, getattr(args, "inputs", ()) or ())
        return int(args._module.run(args) or 0)
    except InputError as exc:
        print(f"foamt1 {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("foamt1: interrupted", file=sys.stderr)
        return 130
    finally:
        restore()


if __name__ == "__main__":
    sys.exit(main())
