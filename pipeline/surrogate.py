r"""Reuse simulations: a lazily filled, interpolated surrogate of normalised l1 curves.

A fit evaluates the model hundreds of times; a converged VF+ST run costs about half a second.
:class:`CurveSurrogate` runs the simulator only at the nodes of a fixed grid in the logarithm of
the shape parameters (``mu_hat``, ``E_hat`` for VF+ST; ``E_hat`` for DS; none for VF) and
interpolates between them.

Representation
--------------
For one set of shape parameters :math:`\theta` the simulator gives :math:`l_1(\tilde t)`. We
store the normalised curve :math:`y = l_1/l_1^{\rm final}` against the *reduced* time
:math:`s = \tilde t/\tilde t_q(\theta)`, where :math:`\tilde t_q` is the dimensionless time at
which the rise from :math:`l_0` to the final length is a fraction ``q`` (default 0.8) complete,
plus
:math:`\log\tilde t_q`. Once time is reduced this way, curves of quite different
:math:`\theta` are close (that is the identifiability problem of the fit), so interpolating
:math:`y(s)` and :math:`\log\tilde t_q` node by node is accurate. Interpolation is tensor-product
cubic Lagrange in :math:`\log\theta` on a grid of spacing ``spacing`` (default ln 2: one node
per factor 2); at a node the interpolant is the simulation itself.

Accuracy against direct runs is checked by ``tests/pipeline/test_surrogate.py`` (stated
tolerance there) and reported in ``docs/fitting.md``.

Nodes are computed on first use and kept in memory (per process, shared by every surrogate of
the same model, geometry and options) and, with ``cache_dir``, on disk through
:mod:`pipeline.sweepcache`, so a second fit at the same ``w`` runs no simulation.

Node store
----------
Besides the full simulation results of the sweep cache, each node's reduced curve (a
:class:`NodeCurve`, ~12 kB) is kept in a *node store*: ``<cache_dir>/nodes/<store id>/<k>.npz``,
where the store id hashes everything that determines the curve (model, geometry, simulator
options, ``q``, spacing, the reduced-time grid and the simulator's code version, see
:func:`pipeline.sweepcache.code_version`). Read-only stores listed in :data:`NODE_STORE_DIRS`
are searched too: the repository ships ``data/surrogate-nodes/`` with the nodes that the
bundled examples' fits use (made by ``data/make_surrogate_nodes.py``), so ``make demo`` on a
fresh machine runs few simulations. A store is used only if its code version is the running
simulator's; ``tests/pipeline/test_surrogate_store.py`` re-simulates shipped nodes directly and
checks they agree.
"""

from __future__ import annotations

import hashlib
import json
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

#: Shape parameters of each model (the ones that change the curve once time is scaled).
SHAPE_PARAMS: dict[str, tuple[str, ...]] = {
    "vfst": ("mu_hat", "E_hat"),
    "st": ("mu_hat", "E_hat"),
    "ds": ("E_hat",),
    "vf": (),
}

#: Default bounds of the shape parameters (inclusive), generous around the paper's ranges
#: (mu_hat 0.1-1, E_hat 0.1-2; Table I implies mu_hat 0.34 / 1.39 and E_hat 1.13 / 3.25).
DEFAULT_BOUNDS: dict[str, tuple[float, float]] = {
    "mu_hat": (2.0 ** -5, 2.0 ** 4),
    "E_hat": (2.0 ** -5, 2.0 ** 4),
}

#: Default node spacing in ln(theta) per model.
DEFAULT_SPACING: dict[str, float] = {
    "vfst": math.log(2.0) / 3,
    "st": math.log(2.0) / 3,
    "ds": math.log(2.0) / 4,
    "vf": math.log(2.0),
}

#: Simulation options the surrogate passes to :func:`simulator.simulate` (not Params fields).
RUN_OPTIONS = ("eq_tol", "t_max")

_MEMORY: dict[tuple, NodeCurve] = {}

#: Non-empty once worker processes failed to start in this process (see prefetch).
_NO_PROCESSES: list[bool] = []

#: Read-only node stores searched after ``<cache_dir>/nodes`` (see the module docstring).
NODE_STORE_DIRS: list[Path] = [Path(__file__).resolve().parents[1] / "data" / "surrogate-nodes"]


def _default_s_grid() -> np.ndarray:
    # geometric near 0 (VF+ST has a fast initial transient at s ~ 1e-3), uniform through the
    # rise, geometric in the tail
    z = np.geomspace(1e-6, 0.05, 241)
    a = np.linspace(0.05, 4.0, 791)[1:]
    b = np.geomspace(4.0, 2000.0, 500)[1:]
    return np.concatenate([[0.0], z, a, b])


S_GRID = _default_s_grid()
S_GRID.setflags(write=False)


class SurrogateError(RuntimeError):
    """A node simulation failed or did not reach equilibrium (the curve can't be normalised)."""


@dataclass(frozen=True)
class NodeCurve:
    """One simulated, normalised curve.

    Attributes
    ----------
    theta : tuple of float
        Shape parameter values at the node.
    log_tq : float
        ``log`` of the dimensionless time to the reference fraction ``q``.
    y : (len(S_GRID),) array
        ``l1 / l1_final`` at reduced times ``S_GRID`` (1 after the run reached equilibrium).
    l1_final : float
        Final length in units of d1.
    y0 : float
        ``l0 / l1_final``.
    compute_s : float
        Wall time of the simulation (0 when read from a cache).
    """

    theta: tuple
    log_tq: float
    y: np.ndarray
    l1_final: float
    y0: float
    compute_s: float = 0.0


def normalised_curve(t, l1, *, q: float, reached_equilibrium: bool,
                     s_grid: np.ndarray = S_GRID) -> tuple[float, np.ndarray, float]:
    """Reduce one simulated history to ``(log tq, y(s_grid), l1_final)``.

    Parameters
    ----------
    t, l1 : arrays
        Simulation history (dimensionless).
    q : float
        Reference fraction for the reduced time ``s = t / t_q``.
    reached_equilibrium : bool
        Required True: the last sample must be the final length.

    Raises
    ------
    SurrogateError
        If the run did not reach equilibrium or l1 never reaches ``q`` of its final length.
    """
    from scipy.interpolate import PchipInterpolator

    from simulator.timescale import crossing_time

    if not reached_equilibrium:
        raise SurrogateError("simulation stopped before equilibrium: its final length, and so "
                             "the normalised curve, is unknown (raise t_max or eq_tol)")
    t = np.asarray(t, dtype=float)
    l1 = np.asarray(l1, dtype=float)
    lf = float(l1[-1])
    y = l1 / lf
    if not y[0] < 1:
        raise SurrogateError(f"l1 does not grow (l0 = {l1[0]:.6g} >= final {lf:.6g})")
    try:
        # reference time: the rise l0 -> l1_final is a fraction q complete
        tq = crossing_time(t, y, y[0] + q * (1.0 - y[0]))
    except ValueError as exc:
        raise SurrogateError(str(exc)) from None
    if tq <= 0:
        raise SurrogateError("l1 does not grow from l0")
    # drop repeated times (possible at events) before the monotone cubic interpolant
    keep = np.concatenate([[True], np.diff(t) > 0])
    interp = PchipInterpolator(t[keep], y[keep], extrapolate=False)
    tt = s_grid * tq
    ys = interp(np.minimum(tt, t[-1]))
    ys = np.where(tt >= t[-1], 1.0, ys)
    return math.log(tq), ys, lf


def _lagrange_weights(u: float, nodes: np.ndarray) -> np.ndarray:
    w = np.ones(nodes.size)
    for j in range(nodes.size):
        for m in range(nodes.size):
            if m != j:
                w[j] *= (u - nodes[m]) / (nodes[j] - nodes[m])
    return w


class CurveSurrogate:
    r"""Interpolated normalised l1 curves of one model at one geometry.

    Parameters
    ----------
    model : {"vfst", "vf", "st", "ds"}
        Simulator model.
    geometry : simulator.Geometry
        Device (w = d2/d1, initial length l0, in units of d1).
    sim_params : dict, optional
        Other :class:`simulator.Params` fields (``transfer``, ``Dm_hat``, ``vertex_drag``,
        ``seg_length``, ``rtol``) and run options ``eq_tol``, ``t_max``.
    fixed : dict, optional
        Values of Params fields the model does not fit (default: none).
    bounds : dict, optional
        ``{name: (low, high)}`` for the shape parameters (default :data:`DEFAULT_BOUNDS`).
    spacing : float, optional
        Node spacing in ``ln theta``; default :data:`DEFAULT_SPACING` of the model (one node
        per factor 2**(1/3) for VF+ST and ST, 2**(1/4) for DS, whose curve shape changes
        faster with ``E_hat``; see ``docs/fitting.md`` for the measured interpolation error).
    q : float
        Reference fraction of the reduced time (default 0.8).
    order : int
        Points per dimension of the Lagrange stencil (4 = cubic, 2 = linear).
    cache_dir : path, optional
        Disk cache of node simulations (via :mod:`pipeline.sweepcache`).
    runner : callable, optional
        ``runner(model, params, geometry, **run_options) -> SimResult``; default
        :func:`simulator.simulate`. For tests and for sweep engines.
    progress : bool
        Show a tqdm bar while a batch of nodes is simulated (:meth:`prefetch`).

    Notes
    -----
    Evaluating at a node needs that node only; elsewhere it needs the ``order**d`` stencil
    around the point. Counts of simulations run and nodes used: :attr:`n_runs`, :attr:`n_nodes`.
    """

    def __init__(self, model: str, geometry, *, sim_params: Mapping | None = None,
                 fixed: Mapping | None = None, bounds: Mapping | None = None,
                 spacing: float | None = None, q: float = 0.8, order: int = 4,
                 cache_dir=None, runner: Callable | None = None, progress: bool = False):
        from simulator import Geometry, Params

        key = str(model).lower()
        if key not in SHAPE_PARAMS:
            raise ValueError(f"model must be one of {tuple(SHAPE_PARAMS)}, got {model!r}")
        if not isinstance(geometry, Geometry):
            raise ValueError("geometry must be a simulator.Geometry")
        if not 0 < q < 1:
            raise ValueError(f"q must be in (0, 1), got {q!r}")
        if order < 2:
            raise ValueError(f"order must be >= 2, got {order!r}")
        spacing = DEFAULT_SPACING[key] if spacing is None else float(spacing)
        if not spacing > 0:
            raise ValueError(f"spacing must be > 0, got {spacing!r}")
        self.model = key
        self.geometry = geometry
        self.names: tuple[str, ...] = SHAPE_PARAMS[key]
        opts = dict(sim_params or {})
        self.run_options = {k: opts.pop(k) for k in RUN_OPTIONS if k in opts}
        self.run_options.setdefault("t_max", 1e4 if key == "ds" else 500.0)
        unknown = set(opts) - set(Params.__dataclass_fields__)
        if unknown:
            raise ValueError(f"unknown simulator option(s) {sorted(unknown)}; allowed: "
                             f"{sorted(set(Params.__dataclass_fields__) | set(RUN_OPTIONS))}")
        clash = set(opts) & set(self.names)
        if clash:
            raise ValueError(f"{sorted(clash)} are fitted; do not pass them in sim_params")
        self.base_params = {**opts, **dict(fixed or {})}
        Params(**{n: 1.0 for n in self.names}, **self.base_params)  # validate now
        b = {**DEFAULT_BOUNDS, **dict(bounds or {})}
        self.bounds = {n: (float(b[n][0]), float(b[n][1])) for n in self.names}
        for n, (lo, hi) in self.bounds.items():
            if not 0 < lo < hi:
                raise ValueError(f"bounds of {n} must satisfy 0 < low < high, got {(lo, hi)}")
        self.spacing = float(spacing)
        self.q = float(q)
        self.order = int(order)
        self.cache_dir = cache_dir
        self._runner = runner
        self.progress = bool(progress)
        # node index range per dimension (covers the bounds)
        self._krange = {n: (math.floor(math.log(lo) / self.spacing + 1e-9),
                            math.ceil(math.log(hi) / self.spacing - 1e-9))
                        for n, (lo, hi) in self.bounds.items()}
        for n, (k0, k1) in self._krange.items():
            if k1 - k0 + 1 < self.order:
                self._krange[n] = (k0, k0 + self.order - 1)
        self._local: dict[tuple, NodeCurve] = {}
        self.n_runs = 0
        self.compute_s = 0.0

    # ----------------------------------------------------------------- nodes
    def _key(self, k: tuple[int, ...]) -> tuple:
        g = self.geometry
        return (self.model, tuple(np.round(g.pins, 12).ravel()), round(g.l0, 12),
                tuple(sorted(self.base_params.items())), tuple(sorted(self.run_options.items())),
                self.q, round(self.spacing, 12), self.names,
                None if self._runner is None else id(self._runner), k)

    def store_meta(self) -> dict | None:
        """What determines every node curve of this surrogate (None with an injected runner)."""
        if self._runner is not None:
            return None
        from .sweepcache import code_version

        g = self.geometry
        return {
            "format": 1, "model": self.model,
            "pins": [float(x) for x in np.round(g.pins, 12).ravel()],
            "l0": round(float(g.l0), 12),
            "base_params": {k: v for k, v in sorted(self.base_params.items())},
            "run_options": {k: v for k, v in sorted(self.run_options.items())},
            "q": self.q, "spacing": round(self.spacing, 12), "names": list(self.names),
            "s_grid": hashlib.sha256(np.ascontiguousarray(S_GRID).tobytes()).hexdigest()[:16],
            "code": code_version(),
        }

    def store_id(self) -> str | None:
        """Hash of :meth:`store_meta`: the folder name of this surrogate's node store."""
        meta = self.store_meta()
        if meta is None:
            return None
        text = json.dumps(meta, sort_keys=True, default=str)
        return hashlib.sha256(text.encode()).hexdigest()[:24]

    @staticmethod
    def _node_name(k: tuple) -> str:
        return ("_".join(str(int(x)) for x in k) or "node") + ".npz"

    def _load_persisted(self, k: tuple) -> NodeCurve | None:
        sid = self.store_id()
        if sid is None:
            return None
        roots = ([Path(self.cache_dir) / "nodes"] if self.cache_dir else []) + list(NODE_STORE_DIRS)
        for root in roots:
            f = root / sid / self._node_name(k)
            if not f.is_file():
                continue
            try:
                with np.load(f) as z:
                    y = np.array(z["y"], dtype=float)
                    nc = NodeCurve(theta=tuple(float(v) for v in z["theta"]),
                                   log_tq=float(z["log_tq"]), y=y,
                                   l1_final=float(z["l1_final"]), y0=float(z["y0"]))
            except (OSError, KeyError, ValueError):
                continue  # unreadable entry: recompute
            if y.shape != S_GRID.shape:
                continue
            y.setflags(write=False)
            return nc
        return None

    def _persist(self, k: tuple, nc: NodeCurve) -> None:
        sid = self.store_id()
        if sid is None or not self.cache_dir:
            return
        from .atomic import atomic_path, write_text_atomic

        folder = Path(self.cache_dir) / "nodes" / sid
        folder.mkdir(parents=True, exist_ok=True)
        meta = folder / "meta.json"
        if not meta.is_file():
            # the exact pins (repr) let a check re-simulate a node with the very same inputs
            info = {**self.store_meta(),
                    "pins_exact": [float(x) for x in self.geometry.pins.ravel()]}
            write_text_atomic(meta, json.dumps(info, indent=1, default=str))
        try:
            with atomic_path(folder / self._node_name(k), suffix=".npz") as tmp:
                np.savez(tmp, y=nc.y, theta=np.array(nc.theta, dtype=float),
                         log_tq=nc.log_tq, l1_final=nc.l1_final, y0=nc.y0)
        except OSError:
            pass  # a read-only or full cache only costs a recomputation later

    def _recall(self, k: tuple) -> NodeCurve | None:
        """Node from memory or a node store (then remembered), else None."""
        key = self._key(k)
        hit = self._local.get(key) or _MEMORY.get(key)
        if hit is None:
            hit = self._load_persisted(k)
            if hit is None:
                return None
            _MEMORY[key] = hit
        self._local[key] = hit
        return hit

    def node_theta(self, k: tuple[int, ...]) -> dict[str, float]:
        """Parameter values of node ``k`` (integer indices, one per shape parameter)."""
        return {n: math.exp(ki * self.spacing) for n, ki in zip(self.names, k, strict=True)}

    def _simulate_many(self, thetas: Sequence[Mapping[str, float]], n_workers: int = 1,
                       progress: bool = False):
        """SimResults (or exceptions) for several parameter sets; ``(result, cached, secs)``.

        With an injected ``runner``: sequential calls. Otherwise through
        :func:`pipeline.sweep.run_sweep` (same cache keys as any sweep, local processes).
        """
        import time

        from simulator import Params

        out = []
        if self._runner is not None:
            for th in thetas:
                t0 = time.perf_counter()
                try:
                    params = Params(**{**self.base_params, **th})
                    res = self._runner(self.model, params, self.geometry, **self.run_options)
                    out.append((res, False, time.perf_counter() - t0))
                except (ValueError, RuntimeError) as exc:
                    out.append((exc, False, time.perf_counter() - t0))
            return out
        from .sweep import run_sweep

        base = Params(**{**{n: 1.0 for n in self.names}, **self.base_params})
        df = run_sweep([dict(th) for th in thetas], model=self.model, base_params=base,
                       geometry=self.geometry, outputs=("l1_final",),
                       options=self.run_options, cache_dir=self.cache_dir,
                       n_workers=max(1, min(int(n_workers), len(thetas))), progress=progress,
                       keep_results=True)
        for _, row in df.iterrows():
            r = row["result"]
            if r is None:
                out.append((RuntimeError(row["error"]), bool(row["cached"]),
                            float(row["compute_s"])))
            else:
                out.append((r, bool(row["cached"]), float(row["compute_s"])))
        return out

    def _simulate(self, theta: Mapping[str, float]):
        res, cached, _ = self._simulate_many([theta])[0]
        if isinstance(res, Exception):
            raise res
        return res, cached

    def prefetch(self, nodes: Sequence[tuple], n_workers: int | None = None) -> int:
        """Simulate the missing ``nodes`` (integer indices) in parallel; returns how many ran.

        Failures are not raised here; they surface when the node is used.
        """
        import os

        todo = [tuple(int(x) for x in k) for k in nodes]
        todo = [k for k in dict.fromkeys(todo) if self._recall(k) is None]
        n = (os.cpu_count() or 1) if n_workers is None else int(n_workers)
        # processes pay off only for slow simulations (DS runs in milliseconds); nodes are
        # otherwise computed lazily, in this process, when first used
        mean = self.compute_s / self.n_runs if self.n_runs else None
        cheap = self.model == "ds" or (mean is not None and mean < 0.3)
        if len(todo) < 2 or n < 2 or cheap or self._runner is not None or _NO_PROCESSES:
            return 0
        try:
            outs = self._simulate_many([self.node_theta(k) for k in todo], n_workers=n,
                                       progress=self.progress)
        except RuntimeError as exc:
            # typically a script without the `if __name__ == "__main__":` guard, whose spawned
            # workers die on start-up: go on in this process (nodes are computed on use)
            import warnings

            _NO_PROCESSES.append(True)
            warnings.warn(f"parallel node simulation unavailable ({exc}); computing surrogate "
                          "nodes one by one in this process", RuntimeWarning, stacklevel=2)
            return 0
        ran = 0
        for k, (res, cached, secs) in zip(todo, outs, strict=True):
            if isinstance(res, Exception):
                continue
            if not cached:
                ran += 1
                self.n_runs += 1
                self.compute_s += secs
            try:
                self._store(k, res, 0.0 if cached else secs)
            except SurrogateError:
                continue
        return ran

    def _store(self, k: tuple, res, secs: float) -> NodeCurve:
        theta = self.node_theta(k)
        try:
            log_tq, y, lf = normalised_curve(res.t, res.l1, q=self.q,
                                             reached_equilibrium=res.reached_equilibrium)
        except SurrogateError as exc:
            raise SurrogateError(f"{self.model} at {theta}: {exc} ({res.message})") from None
        y.setflags(write=False)
        nc = NodeCurve(theta=tuple(theta.values()), log_tq=log_tq, y=y, l1_final=lf,
                       y0=float(self.geometry.l0 / lf), compute_s=secs)
        key = self._key(k)
        self._local[key] = nc
        _MEMORY[key] = nc
        self._persist(k, nc)
        return nc

    def node(self, k: tuple[int, ...]) -> NodeCurve:
        """The curve at node ``k`` (simulated on first use)."""
        k = tuple(int(x) for x in k)
        hit = self._recall(k)
        if hit is not None:
            return hit
        theta = self.node_theta(k)
        res, cached, secs = self._simulate_many([theta])[0]
        if isinstance(res, Exception):
            raise SurrogateError(f"{self.model} simulation failed at {theta}: {res}") from res
        if not cached:
            self.n_runs += 1
            self.compute_s += secs
        return self._store(k, res, 0.0 if cached else secs)

    @property
    def n_nodes(self) -> int:
        """Nodes this surrogate has used so far."""
        return len(self._local)

    # ---------------------------------------------------------- interpolation
    def _check_theta(self, theta) -> np.ndarray:
        if isinstance(theta, Mapping):
            missing = [n for n in self.names if n not in theta]
            if missing:
                raise ValueError(f"missing shape parameter(s) {missing} for model {self.model}")
            vals = [float(theta[n]) for n in self.names]
        else:
            vals = [float(v) for v in np.atleast_1d(np.asarray(theta, dtype=float))]
            if len(vals) != len(self.names):
                raise ValueError(f"model {self.model} has shape parameters {self.names}, "
                                 f"got {len(vals)} values")
        for n, v in zip(self.names, vals, strict=True):
            lo, hi = self.bounds[n]
            if not (math.isfinite(v) and lo * (1 - 1e-9) <= v <= hi * (1 + 1e-9)):
                raise ValueError(f"{n} = {v!r} outside the surrogate bounds [{lo:g}, {hi:g}]")
        return np.array(vals)

    def _stencil(self, vals: np.ndarray):
        """Per dimension: (node indices, weights), zero-weight nodes dropped."""
        out = []
        for n, v in zip(self.names, vals, strict=True):
            u = math.log(v) / self.spacing
            k0, k1 = self._krange[n]
            ku = round(u)
            if abs(u - ku) < 1e-9:
                out.append((np.array([ku]), np.array([1.0])))
                continue
            start = math.floor(u) - (self.order // 2 - 1)
            start = min(max(start, k0), k1 - self.order + 1)
            idx = np.arange(start, start + self.order)
            out.append((idx, _lagrange_weights(u, idx.astype(float))))
        return out

    def curve(self, theta) -> tuple[float, np.ndarray]:
        """Interpolated ``(log t_q, y(S_GRID))`` at ``theta`` (mapping or sequence)."""
        vals = self._check_theta(theta)
        if not self.names:
            nc = self.node(())
            return nc.log_tq, nc.y
        st = self._stencil(vals)
        grids = np.meshgrid(*[s[0] for s in st], indexing="ij")
        wgrid = np.ones(grids[0].shape) if grids else np.ones(())
        for d, s in enumerate(st):
            shape = [1] * len(st)
            shape[d] = -1
            wgrid = wgrid * s[1].reshape(shape)
        keys = [tuple(int(g[idx]) for g in grids) for idx in np.ndindex(wgrid.shape)]
        if sum(self._recall(k) is None for k in keys) >= 2:
            self.prefetch(keys)  # a new stencil: its missing nodes in parallel
        log_tq = 0.0
        y = np.zeros(S_GRID.size)
        for idx in np.ndindex(wgrid.shape):
            k = tuple(int(g[idx]) for g in grids)
            nc = self.node(k)
            w = wgrid[idx]
            log_tq += w * nc.log_tq
            y += w * nc.y
        return log_tq, y

    def l1_norm(self, tau, theta) -> np.ndarray:
        """Normalised length ``l1/l1_final`` at dimensionless times ``tau`` (units T_lambda).

        Times before 0 give the initial value; after the simulated relaxation, 1.
        """
        log_tq, y = self.curve(theta)
        s = np.asarray(tau, dtype=float) / math.exp(log_tq)
        return np.interp(np.maximum(s, 0.0), S_GRID, y, right=1.0)

    def time_to_fraction(self, p: float, theta) -> float:
        """Dimensionless time (units of T_lambda) at which the curve reaches ``p``."""
        from simulator.timescale import crossing_time

        log_tq, y = self.curve(theta)
        return crossing_time(S_GRID, y, p) * math.exp(log_tq)

    def l1_final(self, theta) -> float:
        """Interpolated final length (units of d1) at ``theta``."""
        vals = self._check_theta(theta)
        if not self.names:
            return self.node(()).l1_final
        total = 0.0
        for_grid = self._stencil(vals)
        grids = np.meshgrid(*[s[0] for s in for_grid], indexing="ij")
        for idx in np.ndindex(grids[0].shape):
            k = tuple(int(g[idx]) for g in grids)
            w = np.prod([for_grid[d][1][idx[d]] for d in range(len(for_grid))])
            total += w * self.node(k).l1_final
        return float(total)

    def direct(self, theta) -> tuple[np.ndarray, np.ndarray, float]:
        """Run the simulator at ``theta`` directly: ``(t, l1/l1_final, l1_final)``."""
        vals = self._check_theta(theta)
        res, _ = self._simulate(dict(zip(self.names, vals, strict=True)))
        if not res.reached_equilibrium:
            raise SurrogateError(f"direct run did not reach equilibrium: {res.message}")
        return np.asarray(res.t), np.asarray(res.l1) / res.l1_final, res.l1_final

    def stencil_nodes(self, theta) -> list[tuple]:
        """Node indices that an evaluation at ``theta`` needs."""
        st = self._stencil(self._check_theta(theta))
        return [tuple(int(st[d][0][i]) for d, i in enumerate(idx))
                for idx in np.ndindex(*[len(x[0]) for x in st])]

    def nodes_between(self, lows: Sequence[float], highs: Sequence[float]) -> list[tuple]:
        """Node indices whose stencils cover the box ``[lows, highs]`` (for prefetching)."""
        ranges = []
        for n, lo, hi in zip(self.names, lows, highs, strict=True):
            k0, k1 = self._krange[n]
            a = max(k0, math.floor(math.log(lo) / self.spacing) - (self.order // 2 - 1))
            b = min(k1, math.ceil(math.log(hi) / self.spacing) + (self.order // 2 - 1))
            ranges.append(range(a, b + 1))
        return [tuple(r[i] for r, i in zip(ranges, idx, strict=True))
                for idx in np.ndindex(*[len(r) for r in ranges])]


def clear_memory_cache() -> None:
    """Forget every node curve kept in this process."""
    _MEMORY.clear()
