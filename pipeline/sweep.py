r"""Parameter sweeps over the simulator: local processes or an existing Dask cluster, cached.

One function, :func:`run_sweep`, takes a list of points (each a small dict of parameter
overrides) and returns one table row per point. The full :class:`simulator.SimResult` of every
point (whole l1(t) history, snapshots) is kept in the on-disk cache and comes back with
:func:`load_result` (or directly in the table with ``keep_results=True``), so the same call
serves summary grids (t80 over the (Ê, μ̂) plane) and curve grids (whole l1(t) for fitting).

Grids are built with :func:`grid` from axes (``parse_axis("0.1:1:10")``) or read from a TOML
file with :func:`read_sweep_toml`.

Everything here is dimensionless (the simulator's units: lengths in d1, time in T_lambda).
"""

from __future__ import annotations

import itertools
import math
import os
import re
import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

from .sweepcache import (
    CacheEntry,
    canonical_inputs,
    code_version,
    point_key,
    read_entry,
    write_entry,
)

#: Default cache directory (relative to the current working directory).
DEFAULT_CACHE_DIR = ".foamt1-cache"

#: Keys of :func:`simulator.simulate` that may be given in ``options``.
RUN_OPTIONS = ("t_end", "snapshot_times", "eq_tol", "t_max")

#: Point keys that change the geometry rather than the Params: ``w`` (pin spacing ratio
#: d2/d1; builds :meth:`simulator.Geometry.symmetric`) and ``l0`` (initial new-film length).
GEOMETRY_KEYS = ("w", "l0")

#: Named scalar outputs, with their meaning (all dimensionless). Any ``"tNN"`` (e.g. ``"t80"``,
#: ``"t99"``) is also accepted: the first time l1 reaches NN % of its final length.
OUTPUTS: dict[str, str] = {
    "t80": "time for l1 to reach 80 % of its final length (units of T_lambda)",
    "l1_final": "last recorded l1 (d1)",
    "alpha_final": "final angle between the lateral film and the new film's axis (deg; 60 at "
    "Plateau equilibrium)",
    "Gamma1_final": "final mean concentration on the new film (Gamma_eq)",
    "gamma1_final": "final mean tension on the new film (gamma_eq)",
    "Gamma2_final": "final mean concentration on the lateral film (Gamma_eq)",
    "gamma2_final": "final mean tension on the lateral film (gamma_eq)",
    "t_final": "time of the last recorded step (T_lambda)",
    "N_drift": "relative change of the total number of surfactant molecules, N_end/N_0 - 1",
    "reached_equilibrium": "True if the run stopped at equilibrium",
    "n_steps": "accepted time steps",
}

DEFAULT_OUTPUTS = ("t80", "l1_final", "alpha_final", "Gamma1_final", "gamma1_final",
                   "Gamma2_final", "gamma2_final", "reached_equilibrium")

_T_FRACTION = re.compile(r"^t(\d{1,2}(?:\.\d+)?)$")


# --------------------------------------------------------------------------------------------
# Grids
# --------------------------------------------------------------------------------------------

def parse_axis(text: str) -> list[float]:
    """Values of one axis from ``"start:stop:num"`` (inclusive, linear), ``"log:a:b:num"``
    (geometric) or a comma list ``"0.1,0.5,1"``.

    Raises
    ------
    ValueError
        With the accepted forms, if ``text`` is none of them.
    """
    import numpy as np

    s = str(text).strip()
    forms = "use 'start:stop:num' (e.g. 0.1:1:10), 'log:start:stop:num' or '0.1,0.5,1'"
    try:
        if s.startswith("log:"):
            a, b, n = s[4:].split(":")
            if float(a) <= 0 or float(b) <= 0:
                raise ValueError("log axis bounds must be > 0")
            vals = np.geomspace(float(a), float(b), _count(n))
        elif ":" in s:
            a, b, n = s.split(":")
            vals = np.linspace(float(a), float(b), _count(n))
        else:
            vals = np.array([float(x) for x in s.split(",") if x.strip()])
            if vals.size == 0:
                raise ValueError("empty list")
    except ValueError as exc:
        raise ValueError(f"cannot read axis {text!r} ({exc}); {forms}") from None
    if not np.all(np.isfinite(vals)):
        raise ValueError(f"axis {text!r} has non-finite values; {forms}")
    return [float(v) for v in vals]


def _count(n: str) -> int:
    k = int(n)
    if k < 1:
        raise ValueError(f"num must be >= 1, got {k}")
    return k


def grid(**axes: Iterable[Any]) -> list[dict]:
    """Cartesian product of axes, as a list of points (dicts), last axis fastest.

    Examples
    --------
    >>> grid(mu_hat=[0.1, 1.0], E_hat=[1.0])
    [{'mu_hat': 0.1, 'E_hat': 1.0}, {'mu_hat': 1.0, 'E_hat': 1.0}]
    """
    names = list(axes)
    values = [list(v) for v in axes.values()]
    return [dict(zip(names, combo, strict=True)) for combo in itertools.product(*values)]


@dataclass(frozen=True)
class SweepSpec:
    """A sweep read from a TOML file (see :func:`read_sweep_toml`).

    Attributes
    ----------
    model : str or None
        Model name, if the file sets one.
    base : dict
        Params/geometry fields common to all points (``[params]`` table).
    points : list of dict
        The grid (``[grid]`` table, Cartesian product) plus any ``[[points]]`` entries.
    options : dict
        Run options (``[options]`` table: t_end, eq_tol, t_max, snapshot_times).
    """

    model: str | None
    base: dict
    points: list
    options: dict


def read_sweep_toml(path: str | os.PathLike) -> SweepSpec:
    """Read a sweep description.

    Format::

        model = "vfst"            # optional
        [params]                  # optional: fixed values (Params fields, w, l0)
        Dm_hat = 0.0
        [grid]                    # axes: a list, "start:stop:num", "log:a:b:num" or "a,b,c"
        mu_hat = "0.1:1:10"
        E_hat = [0.5, 1.0, 2.0]
        [options]                 # optional: simulate() options
        t_max = 100.0
        [[points]]                # optional: extra explicit points
        mu_hat = 3.0
        E_hat = 0.0

    Raises
    ------
    pipeline.errors.InputError
        Unreadable file, bad TOML, unknown table or key, or a malformed axis (naming the file
        and the key).
    """
    from .errors import InputError

    try:
        import tomllib
    except ImportError:  # Python 3.10
        try:
            import tomli as tomllib
        except ImportError:
            raise InputError("reading TOML needs Python >= 3.11 or the tomli package",
                             str(path), "pip install tomli") from None
    where = str(path)
    try:
        with open(path, "rb") as fh:
            data = tomllib.load(fh)
    except FileNotFoundError:
        raise InputError("file not found", where, "check the path given to --grid") from None
    except tomllib.TOMLDecodeError as exc:
        raise InputError(f"not valid TOML ({exc})", where, "fix the syntax") from None
    allowed = {"model", "params", "grid", "options", "points"}
    unknown = set(data) - allowed
    if unknown:
        raise InputError(f"unknown top-level keys {sorted(unknown)}", where,
                         f"allowed: {sorted(allowed)}")
    model = data.get("model")
    if model is not None and not isinstance(model, str):
        raise InputError(f"model must be a string, got {model!r}", where)
    base = dict(data.get("params", {}))
    axes = {}
    for name, spec in data.get("grid", {}).items():
        try:
            if isinstance(spec, list):
                axes[name] = [float(v) for v in spec]
            elif isinstance(spec, (int, float)):
                axes[name] = [float(spec)]
            else:
                axes[name] = parse_axis(spec)
        except (ValueError, TypeError) as exc:
            raise InputError(f"[grid] {name}: {exc}", where) from None
    points = grid(**axes) if axes else []
    extra = data.get("points", [])
    if not isinstance(extra, list) or not all(isinstance(p, dict) for p in extra):
        raise InputError("[[points]] must be an array of tables", where)
    points += [dict(p) for p in extra]
    options = dict(data.get("options", {}))
    bad = set(options) - set(RUN_OPTIONS)
    if bad:
        raise InputError(f"unknown [options] keys {sorted(bad)}", where,
                         f"allowed: {list(RUN_OPTIONS)}")
    try:
        _check_keys([base] + points)
    except ValueError as exc:
        raise InputError(str(exc), where) from None
    return SweepSpec(model=model, base=base, points=points, options=options)


# --------------------------------------------------------------------------------------------
# Worker side
# --------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class _Task:
    key: str
    model: str
    params: dict
    geometry: dict
    options: dict


def _params_field_names() -> tuple[str, ...]:
    from simulator import Params

    return tuple(f.name for f in fields(Params))


def _check_keys(points: Sequence[Mapping]) -> None:
    allowed = set(_params_field_names()) | set(GEOMETRY_KEYS) | {"model"}
    for i, p in enumerate(points):
        bad = set(p) - allowed
        if bad:
            raise ValueError(f"point {i} has unknown keys {sorted(bad)}; allowed: "
                             f"{sorted(allowed)}")


def _build_geometry(spec: dict):
    from simulator import Geometry

    if "w" in spec:
        return Geometry.symmetric(float(spec["w"]), l0=float(spec["l0"]))
    return Geometry(pins=spec["pins"], l0=spec["l0"])


def _run_task(task: _Task) -> CacheEntry:
    """Run one simulation; every exception becomes the entry's ``error`` (never raised)."""
    t0 = time.perf_counter()
    try:
        import simulator

        params = simulator.Params(**task.params)
        geometry = _build_geometry(task.geometry)
        opts = dict(task.options)
        if "snapshot_times" in opts:
            opts["snapshot_times"] = tuple(opts["snapshot_times"])
        result = simulator.simulate(task.model, params, geometry, **opts)
        error = ""
    except Exception as exc:  # recorded, and the rest of the sweep goes on
        result, error = None, f"{type(exc).__name__}: {exc}"
    inputs = {"model": task.model, "params": task.params,
              "geometry": {k: v for k, v in task.geometry.items() if k != "pins"},
              "options": task.options}
    return CacheEntry(key=task.key, model=task.model, inputs=inputs, result=result,
                      error=error, compute_s=time.perf_counter() - t0, code=code_version())


# --------------------------------------------------------------------------------------------
# Outputs
# --------------------------------------------------------------------------------------------

def _output_value(name: str, result) -> Any:
    cols = result.columns
    if name == "l1_final":
        return result.l1_final
    if name == "alpha_final":
        return float(cols["alpha_deg"][-1])
    if name in ("Gamma1_final", "gamma1_final", "Gamma2_final", "gamma2_final"):
        return float(cols[name.replace("_final", "_mean")][-1])
    if name == "t_final":
        return float(cols["t"][-1])
    if name == "N_drift":
        return float(cols["N_total"][-1] / cols["N_total"][0] - 1.0)
    if name == "reached_equilibrium":
        return bool(result.reached_equilibrium)
    if name == "n_steps":
        return int(result.n_steps)
    m = _T_FRACTION.match(name)
    if m:
        try:
            return result.time_to_fraction(float(m.group(1)) / 100.0)
        except ValueError:
            return math.nan
    raise KeyError(name)


def _check_outputs(outputs: Sequence[str]) -> tuple[str, ...]:
    outs = tuple(outputs)
    for name in outs:
        m = _T_FRACTION.match(name)
        if name not in OUTPUTS and not (m and 0 < float(m.group(1)) <= 100):
            raise ValueError(f"unknown output {name!r}; known: {sorted(OUTPUTS)} or 'tNN' "
                             "(time to NN % of the final l1, 0 < NN <= 100)")
    return outs


def _nan_output(name: str) -> Any:
    if name == "reached_equilibrium":
        return False
    return math.nan


# --------------------------------------------------------------------------------------------
# The sweep
# --------------------------------------------------------------------------------------------

def run_sweep(points: Sequence[Mapping[str, Any]], *, model: str = "vfst",
              base_params=None, geometry=None, outputs: Sequence[str] = DEFAULT_OUTPUTS,
              options: Mapping[str, Any] | None = None,
              cache_dir: str | os.PathLike | None = DEFAULT_CACHE_DIR,
              client: Any = None, n_workers: int | None = None, progress: bool = True,
              keep_results: bool = False, retry_failed: bool = False):
    r"""Simulate every point and return one table row per point.

    Parameters
    ----------
    points : sequence of dict
        Each point overrides some fields of ``base_params`` (any :class:`simulator.Params`
        field: ``mu_hat``, ``E_hat``, ``Dm_hat``, ...), and optionally ``w`` / ``l0`` (geometry:
        ``w`` builds :meth:`simulator.Geometry.symmetric`) and ``model``. Dimensionless.
    model : str
        Model for points that do not set their own (``"vfst"``, ``"vf"``, ``"st"``, ``"ds"``).
    base_params : simulator.Params, optional
        Values for the fields a point does not set (default ``Params()``).
    geometry : simulator.Geometry, optional
        Device geometry (default ``Geometry()``).
    outputs : sequence of str
        Scalar columns to report (:data:`OUTPUTS`, or ``"tNN"``). Derived from the cached full
        result, so changing them never recomputes anything.
    options : dict, optional
        Passed to :func:`simulator.simulate` (keys in :data:`RUN_OPTIONS`); part of the hash.
    cache_dir : path or None
        On-disk cache (see :mod:`pipeline.sweepcache`). Points already there are not recomputed;
        each new result is written as soon as it arrives, so an interrupted sweep resumes.
        ``None`` disables the cache.
    client : None, str or dask.distributed.Client
        None: local processes (``n_workers`` of them; 1 runs in this process). A
        ``"tcp://HOST:PORT"`` address or a Client: run on that Dask cluster with
        ``client.map`` / ``as_completed`` (the workers must be able to import foamt1).
    n_workers : int, optional
        Local processes (default: number of CPUs, capped by the number of points to compute).
        Ignored with ``client``.
    progress : bool
        Show a tqdm progress bar over the points being computed.
    keep_results : bool
        Add a ``result`` column holding each point's :class:`simulator.SimResult` (None for a
        failed point).
    retry_failed : bool
        Recompute points whose cached entry is an error (default: the error is reused; a
        failure is deterministic for a given code version).

    Returns
    -------
    pandas.DataFrame
        One row per point, in input order. Columns: the point's own keys, ``model``, the
        requested ``outputs``, ``success`` (bool: ran without exception and the simulator
        reported success), ``error`` (``"Type: message"`` or ``""``), ``cached`` (bool: taken
        from the cache, nothing computed), ``compute_s`` (simulation wall time on the worker,
        s), ``key`` (cache key, for :func:`load_result`) and, with ``keep_results``, ``result``.
        ``df.attrs["n_computed"]`` is the number of simulations run by this call.

    Raises
    ------
    ValueError
        Unknown point keys, outputs or options (before anything runs). Errors of individual
        points are never raised: they are recorded in ``error``.
    ImportError
        ``client`` given but dask.distributed is not installed.
    """
    import pandas as pd

    import simulator

    outs = _check_outputs(outputs)
    options = dict(options or {})
    bad = set(options) - set(RUN_OPTIONS)
    if bad:
        raise ValueError(f"unknown options {sorted(bad)}; allowed: {list(RUN_OPTIONS)}")
    points = [dict(p) for p in points]
    _check_keys(points)
    base = simulator.Params() if base_params is None else base_params
    if not isinstance(base, simulator.Params):
        raise ValueError(f"base_params must be a simulator.Params, got {type(base).__name__}")
    geom = simulator.Geometry() if geometry is None else geometry
    if not isinstance(geom, simulator.Geometry):
        raise ValueError(f"geometry must be a simulator.Geometry, got {type(geom).__name__}")
    if n_workers is not None and int(n_workers) < 1:
        raise ValueError(f"n_workers must be >= 1, got {n_workers!r}")

    pnames = _params_field_names()
    base_fields = {f: getattr(base, f) for f in pnames}
    tasks: list[_Task] = []
    for p in points:
        m = str(p.get("model", model)).lower()
        pf = dict(base_fields)
        pf.update({k: v for k, v in p.items() if k in pnames})
        pf = {k: (float(v) if _is_number(v) else v) for k, v in pf.items()}
        if "w" in p:
            gspec = {"w": float(p["w"]), "l0": float(p.get("l0", geom.l0))}
        else:
            gspec = {"pins": geom.pins.tolist(), "l0": float(p.get("l0", geom.l0))}
        key = point_key(canonical_inputs(m, pf, gspec, options))
        tasks.append(_Task(key=key, model=m, params=pf, geometry=gspec, options=options))

    entries: dict[str, CacheEntry] = {}
    from_cache: set[str] = set()
    if cache_dir is not None:
        for t in tasks:
            if t.key in entries:
                continue
            e = read_entry(cache_dir, t.key)
            if e is not None and not (retry_failed and e.error):
                entries[t.key] = e
                from_cache.add(t.key)
    pending: dict[str, _Task] = {}
    for t in tasks:
        if t.key not in entries and t.key not in pending:
            pending[t.key] = t

    here = code_version()

    def store(entry: CacheEntry, persist: bool = True) -> None:
        # persist=False: a worker-level failure (lost worker, ...) that may not recur.
        if persist and entry.code != here:
            # the worker ran other physics than the key says: never cache or report it
            entry = CacheEntry(
                key=entry.key, model=entry.model, inputs=entry.inputs, result=None,
                error=f"CodeVersionMismatch: the worker ran simulator code {entry.code}, this "
                f"process has {here} (the simulator changed during the sweep, or the Dask "
                "workers run another install); not cached, rerun", compute_s=entry.compute_s,
                code=entry.code)
            persist = False
        entries[entry.key] = entry
        if persist and cache_dir is not None:
            write_entry(cache_dir, entry)

    todo = list(pending.values())
    if todo:
        if client is not None:
            _run_dask(todo, client, store, progress)
        else:
            n = (os.cpu_count() or 1) if n_workers is None else int(n_workers)
            _run_local(todo, min(n, len(todo)), store, progress)

    rows = []
    for p, t in zip(points, tasks, strict=True):
        e = entries[t.key]
        row = {k: v for k, v in p.items() if k != "model"}
        row["model"] = t.model
        r = e.result
        for name in outs:
            row[name] = _output_value(name, r) if r is not None else _nan_output(name)
        row["success"] = bool(r is not None and not e.error and r.success)
        row["error"] = e.error if e.error else ("" if r.success else r.message)
        row["cached"] = t.key in from_cache
        row["compute_s"] = e.compute_s
        row["key"] = t.key
        if keep_results:
            row["result"] = r
        rows.append(row)
    df = pd.DataFrame(rows)
    df.attrs["n_computed"] = len(todo)
    df.attrs["cache_dir"] = None if cache_dir is None else str(cache_dir)
    return df


def _is_number(v: Any) -> bool:
    import numpy as np

    return isinstance(v, (int, float, np.integer, np.floating)) and not isinstance(v, bool)


def _progress_bar(total: int, progress: bool, desc: str):
    from tqdm.auto import tqdm

    return tqdm(total=total, desc=desc, unit="sim", disable=not progress, leave=False)


def stop_pool(ex) -> None:
    """Shut a ``ProcessPoolExecutor`` down at once: queued work cancelled and the running
    workers terminated, so that an interrupted run leaves no process behind (shutdown alone
    lets each worker finish its simulation first, minutes for a fit's closure replicas)."""
    procs = list((getattr(ex, "_processes", None) or {}).values())  # (public only in 3.14)
    ex.shutdown(wait=False, cancel_futures=True)
    for p in procs:
        try:
            p.terminate()
        except Exception:  # noqa: BLE001 - already gone
            pass


def _run_local(todo: list[_Task], n: int, store: Callable[..., None],
               progress: bool) -> None:
    with _progress_bar(len(todo), progress, "sweep") as bar:
        if n <= 1:
            for t in todo:
                store(_run_task(t))
                bar.update()
            return
        import multiprocessing
        from concurrent.futures import ProcessPoolExecutor, as_completed
        from concurrent.futures.process import BrokenProcessPool

        # spawn: safe with threads in the parent (Dask, GUIs) and on every platform.
        ex = ProcessPoolExecutor(max_workers=n, mp_context=multiprocessing.get_context("spawn"))
        n_ok = 0
        try:
            futures = {ex.submit(_run_task, t): t for t in todo}
            for fut in as_completed(futures):
                try:
                    entry = fut.result()
                except BrokenProcessPool as exc:
                    if n_ok == 0:
                        raise RuntimeError(
                            "the sweep's worker processes died before returning any result. "
                            "Worker processes are spawned: a script calling run_sweep must "
                            "guard it with `if __name__ == '__main__':`; or pass n_workers=1 "
                            "to run in this process") from exc
                    t = futures[fut]
                    store(CacheEntry(key=t.key, model=t.model, inputs={}, result=None,
                                     error=f"worker process died ({exc}); rerun to retry",
                                     compute_s=math.nan), False)
                else:
                    n_ok += 1
                    store(entry)
                bar.update()
        except BaseException:
            stop_pool(ex)
            raise
        ex.shutdown(wait=True)


def _run_dask(todo: list[_Task], client: Any, store: Callable[..., None],
              progress: bool) -> None:
    try:
        from dask.distributed import Client, as_completed
    except ImportError as exc:
        raise ImportError("running a sweep on Dask needs dask.distributed: "
                          "pip install 'foamt1[dask]'") from exc
    own = isinstance(client, str)
    cl = Client(client) if own else client
    futures: list = []
    try:
        futures = cl.map(_run_task, todo, pure=False)
        by_future = dict(zip(futures, todo, strict=True))
        with _progress_bar(len(todo), progress, "sweep (dask)") as bar:
            for fut, value in as_completed(futures, with_results=True, raise_errors=False):
                if isinstance(value, CacheEntry):
                    store(value)
                else:  # the task itself failed on the cluster (worker lost, ...)
                    t = by_future[fut]
                    store(CacheEntry(key=t.key, model=t.model, inputs={}, result=None,
                                     error=f"{type(value).__name__}: {value}",
                                     compute_s=math.nan), False)
                bar.update()
    except BaseException:  # interrupted: free the cluster; finished points are cached
        cl.cancel(futures)
        raise
    finally:
        if own:
            cl.close()


def load_result(key: str, cache_dir: str | os.PathLike = DEFAULT_CACHE_DIR):
    """The full :class:`simulator.SimResult` of a sweep point, from its ``key`` column.

    Raises
    ------
    KeyError
        No entry for ``key`` in ``cache_dir``, or the point failed (message included).
    """
    e = read_entry(cache_dir, key)
    if e is None:
        raise KeyError(f"no cached result {key[:12]}... in {Path(cache_dir)}; rerun the sweep "
                       "with this cache_dir")
    if e.result is None:
        raise KeyError(f"point {key[:12]}... failed: {e.error}")
    return e.result
