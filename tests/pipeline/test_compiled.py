"""The compiled kernels' cache follows changes of the kernels they call in other modules."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from pipeline import compiled

ROOT = Path(__file__).resolve().parents[2]


def _write(path: Path, text: str) -> None:
    path.write_text(textwrap.dedent(text))


def test_hash_covers_kernel_modules_only(tmp_path):
    for p in (ROOT / "pipeline").glob("[!.]*.py"):
        shutil.copy(p, tmp_path / p.name)
    h0 = compiled.kernel_sources_hash(tmp_path)
    assert h0 == compiled.kernel_sources_hash(ROOT / "pipeline")
    # a module without kernels: same stamp
    with open(tmp_path / "report.py", "a") as f:
        f.write("\n# an edit\n")
    assert compiled.kernel_sources_hash(tmp_path) == h0
    # a module whose kernels others call (tracked.py calls detect.py's): a new stamp
    with open(tmp_path / "detect.py", "a") as f:
        f.write("\n# an edit\n")
    h1 = compiled.kernel_sources_hash(tmp_path)
    assert h1 != h0
    with open(tmp_path / "compiled.py", "a") as f:
        f.write("\n# an edit\n")
    assert compiled.kernel_sources_hash(tmp_path) not in (h0, h1)


def _jit():
    if not compiled.AVAILABLE:
        return False
    import numba

    return not numba.config.DISABLE_JIT


needs_jit = pytest.mark.skipif(not _jit(), reason="no numba JIT")


def test_hash_skips_editor_lock_files(tmp_path):
    shutil.copy(ROOT / "pipeline" / "compiled.py", tmp_path / "compiled.py")
    h0 = compiled.kernel_sources_hash(tmp_path)
    (tmp_path / ".#detect.py").symlink_to(tmp_path / "gone")  # Emacs's lock file: dangling
    assert compiled.kernel_sources_hash(tmp_path) == h0


@needs_jit
def test_every_cached_kernel_carries_the_stamp():
    """Every compiled kernel of the package is in a module the hash covers, and its cache
    carries the hash (a kernel module the text mark missed would fail here)."""
    import importlib

    from numba.core.dispatcher import Dispatcher

    assert compiled.STAMPED_CACHE
    want = compiled.kernel_sources_hash()
    n = 0
    for name in ("detect", "tracked", "calibrate", "synthetic"):
        mod = importlib.import_module(f"pipeline.{name}")
        for v in vars(mod).values():
            if isinstance(v, Dispatcher) and v.py_func.__module__ == mod.__name__:
                assert compiled._KERNEL_MARK in Path(mod.__file__).read_bytes()
                assert v._cache._cache_file._source_stamp[1] == want, (name, v)
                n += 1
    assert n >= 20
    for p in (ROOT / "pipeline").glob("[!.]*.py"):  # no kernel module left out
        if p.name != "compiled.py" and "@_njit" in p.read_text():
            assert compiled._KERNEL_MARK in p.read_bytes(), p.name


@needs_jit
@pytest.mark.parametrize("cache_dir", [False, True], ids=["in-tree", "NUMBA_CACHE_DIR"])
def test_callee_change_in_another_file_recompiles_the_caller(tmp_path, cache_dir):
    """numba alone keeps the caller's cached code when only the callee's file changes (its
    documented limitation); with the stamp, the second run must see the new callee. Both
    where numba caches: beside the sources, and in a directory the user names."""
    env = {k: v for k, v in os.environ.items() if k != "NUMBA_CACHE_DIR"}
    where = tmp_path / "kpkg" / "__pycache__"
    if cache_dir:
        env["NUMBA_CACHE_DIR"] = str(tmp_path / "numba-cache")
        where = tmp_path / "numba-cache"
    pkg = tmp_path / "kpkg"
    pkg.mkdir()
    (pkg / "__init__.py").write_text("")
    shutil.copy(ROOT / "pipeline" / "compiled.py", pkg / "compiled.py")
    _write(pkg / "callee.py", """
        from .compiled import njit

        @njit
        def g(x):
            return x + 1
        """)
    _write(pkg / "caller.py", """
        from .compiled import njit
        from .callee import g

        @njit
        def f(x):
            return g(x) * 10
        """)
    run = [sys.executable, "-c", "import kpkg.caller as c; print(c.f(1))"]
    first = subprocess.run(run, cwd=tmp_path, env=env, capture_output=True, text=True,
                           check=True)
    assert first.stdout.strip() == "20"
    assert list(where.rglob("caller.f-*.nbi")), "the caller was not cached"
    _write(pkg / "callee.py", """
        from .compiled import njit

        @njit
        def g(x):
            return x + 2
        """)
    second = subprocess.run(run, cwd=tmp_path, env=env, capture_output=True, text=True,
                            check=True)
    assert second.stdout.strip() == "30", second.stdout + second.stderr
    # and unchanged sources load from the cache again
    third = subprocess.run(
        [sys.executable, "-c", "import kpkg.caller as c; c.f(1); "
         "print(sum(c.f.stats.cache_hits.values()))"],
        cwd=tmp_path, env=env, capture_output=True, text=True, check=True)
    assert third.stdout.strip() == "1"


def test_first_compile_note(tmp_path, monkeypatch, capsys):
    """The extracting commands say so before the kernels are compiled, and a successful
    extraction records that they are cached (so the note is printed once per version)."""
    from pipeline import synthetic as sy
    from pipeline.cli import main

    marker = tmp_path / "cache" / "k.ok"
    monkeypatch.setattr(compiled, "_markers", lambda: [tmp_path / "ro" / "x" / "k.ok", marker])
    (tmp_path / "ro").write_text("a file, not a folder: the first place cannot be written")
    fps = 400.0
    video = tmp_path / "synthetic.avi"
    sy.render_experiment(sy.demo_shapes(tau_s=0.02), (np.arange(8) + 0.5) / fps, path=video,
                         fps=fps, width_px=320, pre_t1_s=3 / fps)
    if not compiled.AVAILABLE:
        assert compiled.kernels_cached()
        return
    assert not compiled.kernels_cached()
    assert main(["extract", str(video), "-o", str(tmp_path / "a.csv"), "--no-progress"]) == 0
    assert "compiling the detector's kernels" in capsys.readouterr().err
    assert marker.exists() and compiled.kernels_cached()
    assert main(["extract", str(video), "-o", str(tmp_path / "b.csv"), "--no-progress"]) == 0
    assert "compiling" not in capsys.readouterr().err
    # foamt1 run on CSVs compiles nothing: no note, even before any extraction
    from pipeline.cli import _note_first_compile

    marker.unlink()
    _note_first_compile("run", ["a.csv", "b.CSV"])
    assert "compiling" not in capsys.readouterr().err
    _note_first_compile("run", ["a.csv", str(video)])
    assert "compiling" in capsys.readouterr().err
