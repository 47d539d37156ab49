"""Atomic writes: a crash or a bad input never leaves a half-written file or report."""

from __future__ import annotations

import contextlib
import logging
import os
import shutil
import socket
import tempfile
import time
from pathlib import Path

log = logging.getLogger("foamt1")


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def _default_mode(path: Path, directory: bool) -> None:
    """mkstemp/mkdtemp create 0600/0700 entries; give them the usual umask-based mode."""
    with contextlib.suppress(OSError):
        os.chmod(path, (0o777 if directory else 0o666) & ~_umask())


def _name_host() -> str:
    """This host's name as it stands in a temporary file's name (``~`` separates the fields
    there: host names have dashes)."""
    return socket.gethostname().replace("~", "_")


def _file_prefix(path: Path) -> str:
    """Start of the temporary files of :func:`atomic_path` for ``path``: its name, then the
    writer's host and pid, so that a file left by a killed run can be told from one being
    written."""
    return f".{path.name}.tmp~{_name_host()}~{os.getpid()}~"


def sweep_stale_files(path: str | os.PathLike) -> list[Path]:
    """Remove the temporary files of :func:`atomic_path` for ``path`` whose writer, on this
    host, is no longer running (a run killed by SIGKILL or a power cut); returns them. Those
    of a live process or of another host are kept."""
    path = Path(path)
    host = _name_host()
    removed = []
    try:
        cands = [p for p in path.parent.glob(f".{path.name}.tmp~*~*~*") if p.is_file()]
    except OSError:
        return removed
    for p in cands:
        parts = p.name[len(path.name) + 2:].split("~")
        try:
            mine = parts[1] == host and not _alive(int(parts[2]))
        except (IndexError, ValueError):
            mine = False
        if mine:
            with contextlib.suppress(OSError):
                p.unlink()
                removed.append(p)
                log.info("removed %s, left by an interrupted foamt1 run (pid %s)", p, parts[2])
    return removed


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike, suffix: str = ""):
    """Yield a temporary path beside ``path``; on success it is renamed onto ``path``.

    On an exception the temporary file is removed and ``path`` is left as it was. Temporary
    files for ``path`` that a killed run left are removed first (:func:`sweep_stale_files`).
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    sweep_stale_files(path)
    fd, tmp = tempfile.mkstemp(prefix=_file_prefix(path), suffix=suffix or path.suffix,
                               dir=path.parent)
    os.close(fd)
    try:
        yield Path(tmp)
        _default_mode(Path(tmp), directory=False)
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.remove(tmp)
        raise


def check_file_output(path: str | os.PathLike, what: str = "-o") -> None:
    """Raise :class:`~pipeline.errors.InputError` if the output file ``path`` is an existing
    folder (checked before the work, not after it)."""
    from .errors import InputError

    if Path(path).is_dir():
        raise InputError(f"the output {path} is a folder; a file name is needed", where=what,
                         fix="give a file name, e.g. -o results.csv")


def write_text_atomic(path: str | os.PathLike, text: str) -> None:
    """Write ``text`` to ``path`` atomically (UTF-8)."""
    with atomic_path(path) as tmp:
        tmp.write_text(text, encoding="utf-8")


#: written into every folder :func:`atomic_dir` creates: a folder holding it may be replaced
MARKER = ".foamt1-output"
#: in a folder being written: "host pid" of the process writing it (removed before it is
#: renamed into place), so that one left by a killed run can be told from a live one
OWNER = ".foamt1-owner"
#: a left-over temporary folder of another host is mentioned once it is this old (s)
STALE_WARN_S = 24 * 3600.0


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except OSError:  # (exists, owned by someone else)
        return True
    return True


def sweep_stale(path: str | os.PathLike) -> list[Path]:
    """Remove the temporary folders of :func:`atomic_dir` for ``path`` that a killed run left
    (``.NAME.tmp-*`` / ``.NAME.old-*`` beside it whose writer, on this host, is no longer
    running); returns them. Folders of a live process, of another host (a shared file system)
    or without an owner record are kept; those older than :data:`STALE_WARN_S` are named in a
    warning."""
    path = Path(path)
    removed = []
    host = socket.gethostname()
    try:
        cands = [p for p in path.parent.glob(f".{path.name}.*-*")
                 if p.is_dir() and p.name[len(path.name) + 2:].startswith(("tmp-", "old-"))]
    except OSError:
        return removed
    for p in cands:
        try:
            h, pid = (p / OWNER).read_text(encoding="utf-8").split()
            mine = h == host and not _alive(int(pid))
        except (OSError, ValueError):
            mine = False
        if mine:
            shutil.rmtree(p, ignore_errors=True)
            if not p.exists():
                removed.append(p)
                log.info("removed %s, left by an interrupted foamt1 run (pid %s)", p, pid)
            continue
        with contextlib.suppress(OSError):
            if time.time() - p.stat().st_mtime > STALE_WARN_S:
                log.warning("%s looks left by an interrupted foamt1 run (more than a day old); "
                            "remove it if no foamt1 run is writing there", p)
    return removed


def _own(folder: Path) -> None:
    (folder / OWNER).write_text(f"{socket.gethostname()} {os.getpid()}\n", encoding="utf-8")


def check_replaceable(path: str | os.PathLike) -> None:
    """Raise :class:`~pipeline.errors.InputError` unless ``path`` may be replaced as a whole by
    :func:`atomic_dir`: it does not exist, is an empty folder, or is a folder foamt1 wrote
    (it holds :data:`MARKER`). Never the working directory or a folder above it. (Folders
    written before the marker existed are refused too: no guess from file names, which a
    user's folder can share.)"""
    from .errors import InputError

    path = Path(path)
    if not path.exists():
        return
    if not path.is_dir():
        raise InputError("the output exists and is a file, not a folder", where=str(path),
                         fix="give a folder name with -o")
    here = Path.cwd().resolve()
    full = path.resolve()
    if full == here or full in here.parents:
        raise InputError("the output folder is the current folder or holds it; foamt1 "
                         "replaces its output folder as a whole", where=str(path),
                         fix="give a new folder with -o, e.g. -o report")
    # (an owner record alone: a folder atomic_dir is writing, e.g. a report written into the
    # temporary folder of a batch)
    entries = sorted(p.name for p in path.iterdir() if p.name != OWNER)
    if not entries or MARKER in entries:
        return
    shown = ", ".join(entries[:4]) + (", ..." if len(entries) > 4 else "")
    raise InputError(
        f"the output folder exists and was not written by foamt1 ({len(entries)} "
        f"entr{'y' if len(entries) == 1 else 'ies'}: {shown}); foamt1 replaces its output "
        f"folder as a whole, so it will not write there", where=str(path),
        fix="give a new or empty folder with -o, or move this one away first")


@contextlib.contextmanager
def atomic_dir(path: str | os.PathLike):
    """Yield a temporary directory; on success it replaces ``path`` in one rename.

    An existing ``path`` is moved aside first and deleted only after the new one is in place,
    so a failure at any point leaves either the old directory or the new one, never half.
    Only a folder foamt1 wrote (or an empty one) is replaced (:func:`check_replaceable`,
    checked before the work starts); the new folder carries :data:`MARKER`.
    """
    path = Path(path)
    check_replaceable(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    sweep_stale(path)
    tmp = Path(tempfile.mkdtemp(prefix=f".{path.name}.tmp-", dir=path.parent))
    try:
        _own(tmp)
        yield tmp
        (tmp / MARKER).write_text("written by foamt1: foamt1 replaces this folder as a whole "
                                  "when it writes here again\n", encoding="utf-8")
        check_replaceable(path)  # (the folder may have changed while the work ran)
        (tmp / OWNER).unlink(missing_ok=True)  # (gone if a report replaced tmp itself)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    _default_mode(tmp, directory=True)
    for sub in tmp.rglob("*"):
        if sub.is_dir():
            _default_mode(sub, directory=True)
    old = None
    try:
        if path.exists():
            old = Path(tempfile.mkdtemp(prefix=f".{path.name}.old-", dir=path.parent))
            _own(old)
            os.replace(path, old / "d")
        os.replace(tmp, path)
    except BaseException:
        if old is not None and (old / "d").exists() and not path.exists():
            os.replace(old / "d", path)  # put the old folder back
        shutil.rmtree(tmp, ignore_errors=True)
        if old is not None:
            shutil.rmtree(old, ignore_errors=True)
        raise
    if old is not None:
        shutil.rmtree(old, ignore_errors=True)
