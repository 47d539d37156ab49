"""Run every benchmark in this folder (``bench_*.py``) and print their figures.

Usage: ``make bench`` or ``.venv/bin/python benchmarks/run_all.py [NAME ...]``.
"""

from __future__ import annotations

import os
import platform
import runpy
import sys
from pathlib import Path


def main(argv: list[str]) -> int:
    here = Path(__file__).parent
    names = argv or sorted(p.stem for p in here.glob("bench_*.py"))
    failed: list[str] = []
    print(f"machine: {platform.machine()} {platform.processor() or ''} "
          f"cores={os.cpu_count()} python={platform.python_version()}")
    for name in names:
        path = here / (name if name.endswith(".py") else f"{name}.py")
        print(f"\n=== {path.stem} ===", flush=True)
        sys.argv = [str(path)]  # each benchmark runs with its default options
        try:
            runpy.run_path(str(path), run_name="__main__")
        except SystemExit as exc:  # a benchmark ending with sys.exit(...) must not stop the rest
            if exc.code not in (None, 0):
                failed.append(path.stem)
                print(f"{path.stem} exited with status {exc.code}", flush=True)
    if failed:
        print(f"\nfailed: {', '.join(failed)}")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
