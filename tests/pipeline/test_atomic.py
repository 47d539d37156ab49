"""Atomic report folders: what a killed run leaves behind is cleaned up by the next one."""

from __future__ import annotations

import os
import socket
import subprocess
import sys

import pytest

from pipeline.atomic import MARKER, OWNER, atomic_dir


def _dead_pid() -> int:
    p = subprocess.Popen([sys.executable, "-c", "pass"])
    p.wait()
    return p.pid


def _leftover(parent, name, kind, owner):
    d = parent / f".{name}.{kind}-abc{len(list(parent.iterdir()))}"
    d.mkdir()
    (d / "half.csv").write_text("a,b\n1,")
    if owner is not None:
        (d / OWNER).write_text(owner)
    return d


def test_leftovers_of_a_killed_run_on_this_host_are_removed_and_others_kept(tmp_path):
    """A run killed with SIGKILL leaves its .NAME.tmp-* folder (and, between the two renames,
    .NAME.old-*). The next write of NAME removes those whose writer on this host is gone, and
    keeps those of a live process, of another host (a shared file system) or without an owner
    record. The finished folder carries the marker, not the owner record."""
    host = socket.gethostname()
    dead = _leftover(tmp_path, "rep", "tmp", f"{host} {_dead_pid()}")
    dead_old = _leftover(tmp_path, "rep", "old", f"{host} {_dead_pid()}")
    live = _leftover(tmp_path, "rep", "tmp", f"{host} {os.getpid()}")
    other_host = _leftover(tmp_path, "rep", "tmp", f"not-{host} {_dead_pid()}")
    unknown = _leftover(tmp_path, "rep", "tmp", None)
    other_name = _leftover(tmp_path, "rep2", "tmp", f"{host} {_dead_pid()}")
    with atomic_dir(tmp_path / "rep") as tmp:
        assert (tmp / OWNER).read_text().split() == [host, str(os.getpid())]
        (tmp / "report.csv").write_text("x\n1\n")
    assert not dead.exists() and not dead_old.exists()
    for d in (live, other_host, unknown, other_name):
        assert d.exists()
    out = tmp_path / "rep"
    assert sorted(p.name for p in out.iterdir()) == sorted([MARKER, "report.csv"])


def test_a_failed_write_leaves_nothing(tmp_path):
    with pytest.raises(RuntimeError), atomic_dir(tmp_path / "rep") as tmp:
        (tmp / "a.csv").write_text("1")
        raise RuntimeError("boom")
    assert list(tmp_path.iterdir()) == []
