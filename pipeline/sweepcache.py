"""On-disk cache of simulation results for :func:`pipeline.sweep.run_sweep`.

One file per simulation, named by a SHA-256 key of everything that determines its outcome:
the model name, every field of :class:`simulator.Params` and :class:`simulator.Geometry`, the
run options (``t_end``, ``eq_tol``, ``snapshot_times``, ...) and the **code version** (a hash
of the ``simulator`` package's source files, so any physics change invalidates the cache).

Layout: ``<cache_dir>/<key[:2]>/<key>.pkl``, a pickled :class:`CacheEntry`. Files are written
atomically (temporary file + rename), so an interrupted sweep leaves only complete entries and
the next run resumes where it stopped.

Only trusted cache directories should be read: entries are Python pickles.
"""

from __future__ import annotations

import functools
import hashlib
import json
import math
import os
import pickle
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

#: Bumped when the layout of :class:`CacheEntry` changes.
CACHE_FORMAT = 1


@dataclass(frozen=True)
class CacheEntry:
    """The outcome of one simulation, as stored on disk.

    Attributes
    ----------
    key : str
        The hash that names the file (see :func:`point_key`).
    model : str
        Model name.
    inputs : dict
        The canonical inputs that were hashed (plain JSON types).
    result : simulator.SimResult or None
        The full result (history columns, snapshots); None if the run raised.
    error : str
        ``"<ExceptionType>: <message>"`` if the run raised, else ``""``.
    compute_s : float
        Wall time of the simulation on the worker, seconds.
    code : str
        :func:`code_version` of the process that ran the simulation.
    """

    key: str
    model: str
    inputs: dict
    result: Any
    error: str
    compute_s: float
    code: str = ""


def _canon(value: Any) -> Any:
    """Plain, exactly reproducible JSON types (floats via ``repr``; ints become floats)."""
    import numpy as np

    if value is None or isinstance(value, (bool, str)):
        return value
    if isinstance(value, (int, float, np.integer, np.floating)):
        v = float(value)
        if math.isnan(v):
            return "nan"
        return repr(v)
    if isinstance(value, np.ndarray):
        return [_canon(x) for x in value.tolist()]
    if isinstance(value, (list, tuple)):
        return [_canon(x) for x in value]
    if isinstance(value, dict):
        return {str(k): _canon(v) for k, v in sorted(value.items())}
    raise TypeError(f"cannot hash a value of type {type(value).__name__}: {value!r}")


def tree_hash(root: str | os.PathLike, pattern: str = "*.py") -> str:
    """SHA-256 (hex, 16 characters) of the relative paths and bytes of the files under ``root``
    matching ``pattern``, in sorted order."""
    root = Path(root)
    h = hashlib.sha256()
    for path in sorted(root.rglob(pattern)):
        if "__pycache__" in path.parts:
            continue
        h.update(str(path.relative_to(root).as_posix()).encode())
        h.update(b"\0")
        h.update(path.read_bytes())
        h.update(b"\0")
    return h.hexdigest()[:16]


@functools.lru_cache(maxsize=1)
def code_version() -> str:
    """:func:`tree_hash` of the ``simulator`` package's ``*.py`` files.

    Computed once per process. Any edit to the simulator's source changes it, so cached results
    of older physics are never reused.
    """
    import simulator

    return tree_hash(Path(simulator.__file__).parent)


def canonical_inputs(model: str, params_fields: dict, geometry, options: dict) -> dict:
    """The dictionary that is hashed: model, all Params fields, all Geometry fields, options.

    ``params_fields`` maps every :class:`simulator.Params` field name to its value (it may
    describe an invalid Params: invalid points are cached with their error like any other).
    ``geometry`` is a :class:`simulator.Geometry` or a mapping describing one (``pins`` and
    ``l0``, or ``w`` and ``l0``).
    """
    if isinstance(geometry, dict):
        geo = dict(geometry)
    else:
        geo = {f.name: getattr(geometry, f.name) for f in fields(geometry)}
    return {
        "format": CACHE_FORMAT,
        "code": code_version(),
        "model": str(model).lower(),
        "params": _canon(dict(params_fields)),
        "geometry": _canon(geo),
        "options": _canon(dict(options)),
    }


def point_key(inputs: dict) -> str:
    """SHA-256 hex digest of the canonical inputs (see :func:`canonical_inputs`)."""
    blob = json.dumps(inputs, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(blob.encode()).hexdigest()


def entry_path(cache_dir: str | os.PathLike, key: str) -> Path:
    """Where the entry for ``key`` lives."""
    return Path(cache_dir) / key[:2] / f"{key}.pkl"


def read_entry(cache_dir: str | os.PathLike, key: str) -> CacheEntry | None:
    """The cached entry for ``key``, or None if absent or unreadable (then it is recomputed)."""
    path = entry_path(cache_dir, key)
    try:
        with open(path, "rb") as fh:
            entry = pickle.load(fh)
    except FileNotFoundError:
        return None
    except Exception:  # truncated/corrupt/foreign file: treat as a miss, it will be rewritten
        return None
    if not isinstance(entry, CacheEntry) or entry.key != key:
        return None
    return entry


def write_entry(cache_dir: str | os.PathLike, entry: CacheEntry) -> Path:
    """Write ``entry`` atomically; returns its path."""
    from .atomic import atomic_path

    path = entry_path(cache_dir, entry.key)
    with atomic_path(path, suffix=".tmp") as tmp:
        with open(tmp, "wb") as fh:
            pickle.dump(entry, fh, protocol=pickle.HIGHEST_PROTOCOL)
    return path
