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


def test_temporary_files_of_a_killed_run_are_removed_by_the_next_write(tmp_path):
    """foamt1 extract killed by SIGKILL while writing l1.csv leaves its hidden temporary file;
    the next write of l1.csv removes it when its writer (host and pid in the name) is gone,
    and keeps those of a live process, of another host and of other files."""
    from pipeline.atomic import write_text_atomic

    host = socket.gethostname()
    names = {"dead": f".l1.csv.tmp~{host}~{_dead_pid()}~abc.csv",
             "live": f".l1.csv.tmp~{host}~{os.getpid()}~abd.csv",
             "other_host": f".l1.csv.tmp~not-{host}~{_dead_pid()}~abe.csv",
             "other_file": f".l2.csv.tmp~{host}~{_dead_pid()}~abf.csv",
             "unnamed": ".l1.csv.k2j4x.csv"}  # (an older version's name: no writer to check)
    for n in names.values():
        (tmp_path / n).write_text("frame,l1\n1,")
    write_text_atomic(tmp_path / "l1.csv", "frame,l1\n1,2\n")
    left = sorted(p.name for p in tmp_path.iterdir())
    assert names["dead"] not in left and (tmp_path / "l1.csv").read_text() == "frame,l1\n1,2\n"
    for k in ("live", "other_host", "other_file", "unnamed"):
        assert names[k] in left
    # what this process writes carries its own host and pid, and nothing stays behind
    assert len(left) == 5
    from pipeline.atomic import atomic_path

    with atomic_path(tmp_path / "l1.csv") as tmp:
        assert tmp.name.startswith(f".l1.csv.tmp~{host.replace('~', '_')}~{os.getpid()}~")
