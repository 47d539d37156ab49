"""``foamt1 demo``: what ``make demo`` runs.

Example
-------
``foamt1 demo -o reports``

1. The Table I replication on the bundled SYNTHETIC examples, from the videos
   (``foamt1 table1 -o OUTDIR/table1``).
2. A link page ``OUTDIR/index.md`` / ``OUTDIR/index.html`` to everything under OUTDIR: the
   Table I page and its per-solution reports, and any other page already generated there
   (the identifiability study ``OUTDIR/identifiability/``, figures, sweeps).

Each step writes its own folder atomically; the link page is written last (atomically), so an
interrupted demo leaves the previous pages intact.
"""

from __future__ import annotations

import argparse
from pathlib import Path


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("-o", "--outdir", default="reports", help="output folder (default reports)")
    parser.add_argument("--data", default=None,
                        help="folder holding sds/ and blg/ (default: the repository's data/)")
    parser.add_argument("--cache-dir", default=".foamt1-cache",
                        help="simulation cache (default .foamt1-cache; 'none' to disable)")
    parser.add_argument("--no-conf", action="store_true",
                        help="skip the confidence regions (faster)")
    parser.add_argument("--closure", type=int, default=None, metavar="N",
                        help="closure-test replicas per video (default: foamt1 table1's, "
                        "6; 0 = off)")


#: Page titles by the folder name under OUTDIR (others get their folder name).
TITLES = {"table1": "Table I replication (SYNTHETIC examples)",
          "identifiability": "Identifiability study: what pins mu_hat and E_hat",
          "figures": "The paper's simulation figures", "sweep": "Parameter sweeps"}


def collect_pages(outdir: Path) -> list[tuple[str, str]]:
    """``(relative link, title)`` for every page under ``outdir`` (index.html first, then
    report.html; one level of sub-folders), sorted; the top-level index itself excluded."""
    outdir = Path(outdir)
    pages = []
    if not outdir.is_dir():
        return pages
    for sub in sorted(p for p in outdir.iterdir() if p.is_dir() and not p.name.startswith(".")):
        for name in ("index.html", "report.html", "index.md", "report.md"):
            if (sub / name).is_file():
                pages.append((f"{sub.name}/{name}", TITLES.get(sub.name, sub.name)))
                break
        for sub2 in sorted(p for p in sub.iterdir() if p.is_dir() and not p.name.startswith(".")):
            for name in ("report.html", "index.html"):
                if (sub2 / name).is_file():
                    pages.append((f"{sub.name}/{sub2.name}/{name}",
                                  f"{TITLES.get(sub.name, sub.name)}: {sub2.name}"))
                    break
    return pages


def index_markdown(pages: list[tuple[str, str]], timings: dict[str, float]) -> str:
    """The link page as Markdown."""
    lines = ["# foamt1 demo: everything generated", "",
             "All data here are SYNTHETIC (see data/README.md): made with the simulator and the "
             "renderer at the paper's Table I values, to show the pipeline end to end.", ""]
    lines += [f"- [{title}]({link})" for link, title in pages]
    if timings:
        lines += ["", "## Timings of this demo run", ""]
        lines += [f"- {k}: {v:.1f} s" for k, v in timings.items()]
    return "\n".join(lines) + "\n"


def run(args: argparse.Namespace) -> int:
    import re
    import time

    from ..atomic import MARKER, check_replaceable, write_text_atomic
    from ..report import build_html
    from . import table1

    outdir = Path(args.outdir)
    # the link page goes into OUTDIR itself: only into a folder foamt1 made (or a new one)
    check_replaceable(outdir)
    outdir.mkdir(parents=True, exist_ok=True)
    (outdir / MARKER).write_text("written by foamt1 demo\n", encoding="utf-8")
    timings: dict[str, float] = {}
    t0 = time.perf_counter()
    # the options `foamt1 table1` would get, every other one at its default (closure test on)
    p = argparse.ArgumentParser()
    table1.configure(p)
    argv = ["-o", str(outdir / "table1"), "--cache-dir", str(args.cache_dir),
            "--closure", str(table1.CLOSURE_DEFAULT if getattr(args, "closure", None) is None
                             else args.closure)]
    if args.data:
        argv += ["--data", str(args.data)]
    if args.no_conf:
        argv.append("--no-conf")
    rc = table1.run(p.parse_args(argv))
    timings["Table I replication (stage one + vfst + vf fits, both solutions)"] = (
        time.perf_counter() - t0)
    timings["total"] = time.perf_counter() - t0
    md = index_markdown(collect_pages(outdir), timings)
    page = re.sub(r"\[([^\]]+)\]\(([^)\s]+)\)", r'<a href="\2">\1</a>', build_html(md, {}))
    write_text_atomic(outdir / "index.md", md)
    write_text_atomic(outdir / "index.html", page)
    return rc
