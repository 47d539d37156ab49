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
    print(f"machine: {platform.machine()} {platform.processor() or ''} "
          f"cores={os.cpu_count()} python={platform.python_version()}")
    for name in names:
        path = here / (name if name.endswith(".py") else f"{name}.py")
        print(f"\n=== {path.stem} ===", flush=True)
        sys.argv = [str(path)]  # each benchmark runs with its default options
        runpy.run_path(str(path), run_name="__main__")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
