"""Make ``data/surrogate-nodes/``: the precomputed surrogate nodes of the bundled examples.

``foamt1 table1`` (and so ``make demo``) fits the two SYNTHETIC example videos with VF+ST and
VF. The fits read simulated l1 curves at the nodes of a grid in (mu_hat, E_hat) from
:class:`pipeline.surrogate.CurveSurrogate`; on a fresh machine every node would have to be
simulated first (tens of VF+ST relaxations). This script runs ``foamt1 table1`` once with an
empty node store and copies the node curves it used (about 12 kB each) into
``data/surrogate-nodes/<store id>/``, which the surrogate searches read-only.

A store is only used while its ``meta.json`` code version equals the running simulator's
(:func:`pipeline.sweepcache.code_version`), so after any change to ``simulator/*.py`` the
nodes are recomputed until this script is run again; ``tests/pipeline/test_surrogate_store.py``
fails in that case and re-simulates shipped nodes to check them against direct runs.

Usage: ``.venv/bin/python data/make_surrogate_nodes.py [--cache-dir .foamt1-cache]``
(``--cache-dir``: a sweep cache to reuse and keep warm; its simulations are keyed by code
version too).
"""

from __future__ import annotations

import argparse
import shutil
import sys
import tempfile
from pathlib import Path

HERE = Path(__file__).resolve().parent


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--cache-dir", default=None,
                    help="sweep cache to use and keep (its nodes/ folder is rebuilt); default: "
                    "a temporary one")
    args = ap.parse_args(argv)
    from pipeline import surrogate
    from pipeline.cli import main as cli

    surrogate.NODE_STORE_DIRS.clear()  # build from the simulations, not from the old store

    with tempfile.TemporaryDirectory() as tmp:
        # the sweep cache (full simulations) is reused and kept warm; its nodes/ folder (reduced
        # curves, cheap to rebuild from it) is emptied so that only the nodes used are shipped
        cache = Path(args.cache_dir) if args.cache_dir else Path(tmp) / "cache"
        shutil.rmtree(cache / "nodes", ignore_errors=True)
        rc = cli(["table1", "-o", str(Path(tmp) / "out"), "--cache-dir", str(cache)])
        if rc != 0:
            print("foamt1 table1 failed; data/surrogate-nodes left as it was", file=sys.stderr)
            return rc
        if not (cache / "nodes").is_dir():
            print("no node was used; nothing to write", file=sys.stderr)
            return 1
        target = HERE / "surrogate-nodes"
        new = Path(tmp) / "surrogate-nodes"
        shutil.copytree(cache / "nodes", new)
        if target.exists():
            shutil.rmtree(target)
        shutil.copytree(new, target)
    n = sum(1 for _ in target.glob("*/*.npz"))
    print(f"wrote {n} node curves into {target}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
