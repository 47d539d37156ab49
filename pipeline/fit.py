r"""Stage three: fit a simulated l1(t) to a measured one, with uncertainties that mean something.

Model of the data (one run, SI times):

.. math::

    l_1(t) = l_1^{\rm final}\; Y\!\left(\frac{t - t_0}{T_\lambda};\ \theta\right),

where :math:`Y(\tilde t;\theta) = l_1/l_1^{\rm final}` is the simulated normalised curve (read
from a :class:`~pipeline.surrogate.CurveSurrogate`), :math:`\theta = (\hat\mu, \hat E)` for
VF+ST and ST, :math:`(\hat E)` for DS and nothing for VF.

Two methods:

* ``"joint"`` (default): :math:`T_\lambda`, :math:`\theta`, the T1-time offset :math:`t_0` and
  the final length are fitted together by lmfit least squares.
* ``"paper"``: the paper's procedure. The final length is the data's plateau
  (:func:`simulator.timescale.plateau`), :math:`t_0 = 0`; for each trial :math:`\theta`,
  :math:`T_\lambda` follows from the p-criterion (both curves reach the fraction ``p`` at the
  same time); least squares over :math:`\theta` only, relative tolerance 1e-3.

Uncertainties: lmfit standard errors and correlations (covariance scaled by the reduced
:math:`\chi^2` when the data carry no per-point error), ``conf_interval`` profiles of the shape
parameters, a profile-likelihood grid of :math:`(\hat\mu, \hat E)` (:class:`Region`), and
linear propagation, with the full covariance, to :math:`\lambda`, :math:`\mu` and :math:`E`
(SI, via :mod:`simulator.units`). Units: :math:`\lambda` and :math:`\mu` in Pa·s/m,
:math:`\mu = \hat\mu\lambda`, :math:`E = \hat E\gamma_{eq}` in N/m.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .errors import InputError

METHODS = ("joint", "paper")

#: Valley descents of the joint fit (see _minimize_tq): from at most this many of the best
#: start points, those whose start chi2 is within DESCENT_CHI2_FACTOR of the best one's
#: (every descent costs new surrogate nodes on a cold cache). A start's chi2 says how far the
#: grid point is from a valley floor, not how deep that valley is: with a factor 2 a noisy
#: SYNTHETIC run (benchmarks/check_closure.py, noisy-640) was descended from one start only,
#: into a minimum 9 noise units of chi2 above the one near the truth (E -55 % instead of
#: +10 %) whose starts scored 4.7x the best.
N_DESCENTS = 3
DESCENT_CHI2_FACTOR = 10.0

#: Opening of the reading's note that the error bars are statistical only (replaced when a
#: closure test measured the systematic part, pipeline.closure.with_systematics).
STAT_ONLY_NOTE_START = "These error bars are statistical (residuals treated as independent)."

#: Relative-stderr thresholds of the plain-words reading.
WELL_DETERMINED = 0.05
POORLY_DETERMINED = 0.25

UNITS_NOTE = (
    "Units: lambda (plate drag, from lambda v_n = -gamma K) and mu (surface drag, from "
    "mu v_t = d gamma/ds) are in Pa·s/m, with mu = mu_hat*lambda; E = E_hat*gamma_eq in N/m; "
    "T_lambda = lambda d1^2/gamma_eq in s. Reading of the paper's Table I labels: its "
    "lambda 'Pa s' is our lambda in Pa·s/m; its mu 'mPa m s' is mu_hat*lambda*d1 in mPa·s "
    "(mu_paper_mPa_m_s below); its E 'mN/m' is E in mN/m. Under this reading Table I gives "
    "mu_hat = 0.336 (SDS) and 1.39 (BLG). See simulator/units.py."
)


# ----------------------------------------------------------------------------- results
@dataclass(frozen=True)
class Region:
    r"""Profile-likelihood confidence region of the shape parameters.

    Attributes
    ----------
    names : tuple of str
        The gridded parameters (``("mu_hat", "E_hat")``, or ``("E_hat",)`` for DS).
    axes : tuple of arrays
        Grid values of each parameter (log-spaced).
    chi2 : array
        Minimum :math:`\chi^2` over the other parameters at each grid point
        (shape ``(len(axes[1]), len(axes[0]))`` for two parameters: rows follow the second).
    dchi2 : array
        ``(chi2 - chi2_min) / redchi_min`` (the covariance-scaled increase).
    prob : array
        Probability content of the region bounded by this level: ``chi2.cdf(dchi2, df=k)``.
    best : tuple of float
        The best-fit values.
    """

    names: tuple
    axes: tuple
    chi2: np.ndarray
    dchi2: np.ndarray
    prob: np.ndarray
    best: tuple

    def extent(self, level: float = 0.683) -> dict[str, tuple[float, float]]:
        """Interval of each parameter inside the ``level`` region (its projection).

        The profile over the other parameter (minimum of ``dchi2``) is compared with the
        chi2 quantile of ``level`` (``k`` degrees of freedom, as :attr:`prob`); the crossings are
        interpolated linearly in ``log`` between grid points. An interval ending on the grid
        edge means the region is open on that side (see :meth:`touches_edge`).
        """
        from scipy.stats import chi2 as chi2dist

        thr = float(chi2dist.ppf(level, df=len(self.names)))
        out = {}
        for d, n in enumerate(self.names):
            ax = np.log(np.asarray(self.axes[d], dtype=float))
            dc = np.where(np.isfinite(self.dchi2), self.dchi2, np.inf)
            if len(self.names) == 1:
                prof = dc
            else:
                prof = dc.min(axis=0) if d == 0 else dc.min(axis=1)
            inside = np.nonzero(prof <= thr)[0]
            if inside.size == 0:
                out[n] = (math.nan, math.nan)
                continue
            a, b = int(inside[0]), int(inside[-1])
            lo, hi = ax[a], ax[b]
            # sqrt(dchi2) is close to linear in the parameter near a quadratic minimum
            r, rt = np.sqrt(np.clip(prof, 0, None)), math.sqrt(thr)
            if a > 0 and np.isfinite(r[a - 1]) and r[a - 1] > r[a]:
                f = (r[a - 1] - rt) / (r[a - 1] - r[a])
                lo = ax[a - 1] + f * (ax[a] - ax[a - 1])
            if b < ax.size - 1 and np.isfinite(r[b + 1]) and r[b + 1] > r[b]:
                f = (rt - r[b]) / (r[b + 1] - r[b])
                hi = ax[b] + f * (ax[b + 1] - ax[b])
            out[n] = (float(np.exp(lo)), float(np.exp(hi)))
        return out

    def touches_edge(self, level: float = 0.683) -> dict[str, bool]:
        """True where the ``level`` region reaches the edge of the grid."""
        ext = self.extent(level)
        return {n: bool(ext[n][0] <= self.axes[d][0] * (1 + 1e-12)
                        or ext[n][1] >= self.axes[d][-1] * (1 - 1e-12))
                for d, n in enumerate(self.names)}


@dataclass(frozen=True)
class FitResult:
    r"""Outcome of :func:`fit_l1` or :func:`fit_global`.

    Attributes
    ----------
    model, method : str
    values : DataFrame
        Index: ``T_lambda_s`` (s), the shape parameters (``mu_hat``, ``E_hat``), ``t0_s`` (s),
        ``l1_final_m`` (m; ``l1_final_norm`` for normalised input); per run ``t0_s_<i>``,
        ``l1_final_m_<i>`` for a global fit. Columns: ``value``, ``stderr``, ``rel_stderr``,
        ``vary`` (fitted, or derived/fixed), ``determination`` (``"good"`` < 5 %,
        ``"fair"`` < 25 %, ``"poor"`` otherwise or unknown; for ``t0_s``, stderr relative to
        the frame interval).
    derived : DataFrame
        Index: ``lambda`` (Pa·s/m), ``mu`` (Pa·s/m), ``E`` (N/m), plus ``lambda_paper_Pa_s``,
        ``mu_paper_mPa_m_s``, ``E_paper_mN_m`` (the numbers Table I would print); for DS
        ``mu_star_DS`` (Pa·s·m). Columns ``value``, ``stderr``, ``unit``.
    correl : DataFrame
        Correlation matrix of the fitted parameters (and of ``T_lambda_s`` for ``"paper"``).
    success : bool
        False if the fit failed; then the values are not a result.
    message : str
        What happened (and, on failure, what was tried).
    chisqr, redchi, aic, bic : float
    ndata, nvarys, nfev : int
    data : DataFrame
        ``t_s``, ``l1_norm`` (data over the fitted final length), ``l1_fit_norm``,
        ``residual`` (and ``run`` for a global fit).
    curve : DataFrame
        Dense fitted curve ``t_s``, ``l1_norm`` (and ``run``).
    ci : dict or None
        ``lmfit.conf_interval`` output for the shape parameters
        (``{name: [(prob, value), ...]}``), None if not computed or failed.
    region : Region or None
        Profile grid of the shape parameters (None for VF, or when ``conf=False``).
    inputs : dict
        gamma_eq, d1, w, l0, criterion, model, method, sim options, surrogate stats, versions.
    notes : tuple of str
        Plain-words reading (what is well or poorly determined).
    raw : lmfit.MinimizerResult or None
        For experts only.
    """

    model: str
    method: str
    values: Any
    derived: Any
    correl: Any
    success: bool
    message: str
    chisqr: float
    redchi: float
    aic: float
    bic: float
    ndata: int
    nvarys: int
    nfev: int
    data: Any
    curve: Any
    ci: dict | None
    region: Region | None
    inputs: dict
    notes: tuple = ()
    raw: Any = field(default=None, repr=False, compare=False)

    def _pv(self, frame, name) -> dict:
        if frame is None or name not in frame.index:
            return {"value": None, "stderr": None}
        v, s = frame.loc[name, "value"], frame.loc[name, "stderr"]
        out = {"value": _num(v), "stderr": _num(s)}
        # with a closure test (pipeline.closure.with_systematics): the error beyond the
        # statistical one, and the two combined
        for c in ("sys_err", "total_err"):
            if c in frame.columns:
                out[c] = _num(frame.loc[name, c])
        return out

    def to_params_json(self) -> dict:
        """The ``params.json`` content (plain JSON types; SI units; None where undefined)."""
        corr = {}
        if self.correl is not None and len(self.correl):
            names = list(self.correl.index)
            for i, a in enumerate(names):
                for b in names[i + 1:]:
                    corr[f"{a}:{b}"] = _num(self.correl.loc[a, b])
        out = {
            "T_lambda_s": self._pv(self.values, "T_lambda_s"),
            "lambda": self._pv(self.derived, "lambda"),
            "mu_hat": self._pv(self.values, "mu_hat"),
            "E_hat": self._pv(self.values, "E_hat"),
            "mu": self._pv(self.derived, "mu"),
            "E": self._pv(self.derived, "E"),
            "units": {"T_lambda_s": "s", "lambda": "Pa s/m", "mu": "Pa s/m", "E": "N/m",
                      "mu_hat": "1", "E_hat": "1"},
            "paper_labels": {k: self._pv(self.derived, k) for k in
                             ("lambda_paper_Pa_s", "mu_paper_mPa_m_s", "E_paper_mN_m")},
            "all_values": {k: self._pv(self.values, k) for k in self.values.index},
            "all_derived": {k: self._pv(self.derived, k) for k in self.derived.index},
            "correlations": corr,
            "redchi": _num(self.redchi), "chisqr": _num(self.chisqr),
            "aic": _num(self.aic), "bic": _num(self.bic),
            "ndata": int(self.ndata), "nvarys": int(self.nvarys), "nfev": int(self.nfev),
            "success": bool(self.success), "message": self.message,
            "method": self.method, "model": self.model,
            "notes": list(self.notes),
            "units_note": UNITS_NOTE,
            "inputs": _jsonable(self.inputs),
            "versions": _jsonable(self.inputs.get("versions", {})),
        }
        if self.region is not None:
            out["region_68"] = {k: list(v) for k, v in self.region.extent(0.683).items()}
            out["region_95"] = {k: list(v) for k, v in self.region.extent(0.954).items()}
            out["region_997"] = {k: list(v) for k, v in self.region.extent(0.997).items()}
        return out

    def fit_report(self) -> str:
        """Plain-text report: status, parameters, derived SI values, correlations, reading."""
        lines = [f"[[foamt1 fit]] model={self.model} method={self.method} "
                 f"success={self.success}", f"    {self.message}",
                 f"    ndata={self.ndata} nvarys={self.nvarys} nfev={self.nfev} "
                 f"chisqr={self.chisqr:.6g} redchi={self.redchi:.6g} aic={self.aic:.6g} "
                 f"bic={self.bic:.6g}", "[[Parameters]]"]
        def sys(row) -> str:
            if "sys_err" not in row.index or not np.isfinite(row["sys_err"]):
                return ""
            return f" (stat) +/- {_fmt(row['sys_err'])} (closure) = +/- {_fmt(row['total_err'])}"

        for name, row in self.values.iterrows():
            lines.append(f"    {name:16s} = {_fmt(row['value'])} +/- {_fmt(row['stderr'])}"
                         f"{sys(row)} ({'fitted' if row['vary'] else 'derived/fixed'}; "
                         f"{row['determination']})")
        lines.append("[[Derived, SI]]")
        for name, row in self.derived.iterrows():
            lines.append(f"    {name:18s} = {_fmt(row['value'])} +/- {_fmt(row['stderr'])}"
                         f"{sys(row)} {row['unit']}")
        if self.correl is not None and len(self.correl):
            lines.append("[[Correlations]]")
            names = list(self.correl.index)
            for i, a in enumerate(names):
                for b in names[i + 1:]:
                    c = self.correl.loc[a, b]
                    if np.isfinite(c) and abs(c) > 0.1:
                        lines.append(f"    C({a}, {b}) = {c:+.3f}")
        if self.region is not None:
            lines.append("[[Confidence region (profile grid)]]")
            for lev in (0.683, 0.954):
                ext = self.region.extent(lev)
                edge = self.region.touches_edge(lev)
                for n, (lo, hi) in ext.items():
                    lines.append(f"    {lev:.1%} {n}: [{lo:.4g}, {hi:.4g}]"
                                 f"{'  (open: reaches grid edge)' if edge[n] else ''}")
        if self.notes:
            lines.append("[[Reading]]")
            lines.extend(f"    {n}" for n in self.notes)
        lines.append("[[Units]]")
        lines.append(f"    {UNITS_NOTE}")
        return "\n".join(lines)


def _num(v):
    try:
        f = float(v)
    except (TypeError, ValueError):
        return None
    return f if math.isfinite(f) else None


def _fmt(v) -> str:
    f = _num(v)
    return "nan" if f is None else f"{f:.6g}"


def _jsonable(obj):
    if isinstance(obj, Mapping):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, (bool, str)) or obj is None:
        return obj
    if isinstance(obj, (int, np.integer)):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        return _num(obj)
    return str(obj)


# ----------------------------------------------------------------------------- data prep
@dataclass
class _Run:
    """One prepared run (SI times; lengths normalised by the plateau estimate)."""

    t: np.ndarray
    y: np.ndarray
    sigma: np.ndarray | None
    scale: float          # plateau estimate, m (1 for normalised input)
    unit: str             # "m" or "norm"
    d1_m: float
    w: float
    surrogate: Any
    n_dropped: int
    plateau: Any


def _check_positive(name: str, value, where: str = "options") -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise InputError(f"{name} must be a number, got {value!r}", where,
                         f"give {name} as a positive number in SI units") from None
    if not (math.isfinite(v) and v > 0):
        raise InputError(f"{name} must be > 0, got {value!r}", where,
                         f"give {name} as a positive number in SI units")
    return v


def _prepare(table, *, d1_m: float, w: float, where: str, t_min_s: float = 0.0,
             min_points: int = 8) -> tuple[np.ndarray, np.ndarray, np.ndarray | None, float,
                                           str, int, Any]:
    import pandas as pd

    from simulator.timescale import plateau

    if not isinstance(table, pd.DataFrame):
        raise InputError(f"expected a DataFrame, got {type(table).__name__}", where)
    if "t_s" not in table.columns:
        raise InputError(f"column 't_s' missing; columns found: {list(table.columns)}", where,
                         "the table needs t_s and one of l1_m or l1_norm")
    if "l1_m" in table.columns:
        col, unit = "l1_m", "m"
    elif "l1_norm" in table.columns:
        col, unit = "l1_norm", "norm"
    else:
        raise InputError(f"no length column; columns found: {list(table.columns)}", where,
                         "the table needs l1_m (metres) or l1_norm (l1/final length)")
    cols = ["t_s", col] + (["l1_err_m"] if unit == "m" and "l1_err_m" in table.columns else [])
    df = table[cols].apply(pd.to_numeric, errors="coerce")
    if "ok" in table.columns:
        df = df[table["ok"].astype(bool).to_numpy()]
    finite = np.isfinite(df.to_numpy(dtype=float)).all(axis=1)
    n_dropped = int((~finite).sum()) + (len(table) - len(df))
    df = df[finite]
    df = df[df["t_s"].to_numpy() >= t_min_s]
    t = df["t_s"].to_numpy(dtype=float)
    y = df[col].to_numpy(dtype=float)
    if t.size < min_points:
        raise InputError(f"only {t.size} usable points at t_s >= {t_min_s:g} s after the T1",
                         where, f"need at least {min_points}; check the T1 time and NaN rows")
    if np.any(np.diff(t) <= 0):
        i = int(np.nonzero(np.diff(t) <= 0)[0][0])
        raise InputError(f"times not strictly increasing at row {i + 1} (t_s = {t[i + 1]!r} "
                         f"after {t[i]!r})", where, "sort the rows and remove duplicated times")
    if np.any(y <= 0):
        raise InputError("non-positive l1 after the T1", where, "l1 must be a length > 0")
    pl = plateau(t, y)
    scale = pl.value
    sigma = None
    if "l1_err_m" in df.columns:
        e = df["l1_err_m"].to_numpy(dtype=float)
        if np.all(e > 0):
            sigma = e / scale
    return t, y / scale, sigma, scale, unit, n_dropped, pl


# ----------------------------------------------------------------------------- core
class _Problem:
    """Parameters, residual and evaluation shared by joint single-run and global fits."""

    def __init__(self, runs: list[_Run], names: tuple[str, ...], bounds: dict, method: str,
                 criterion: float, t0_window_s: float | None = None):
        self.runs = runs
        self.t0_window_s = t0_window_s
        self.names = names
        self.bounds = bounds
        self.method = method
        self.criterion = criterion
        self.d1_ref = runs[0].d1_m
        self.single = len(runs) == 1
        self.t_p = None
        if method == "paper":
            from simulator.timescale import crossing_time

            r = runs[0]
            try:
                self.t_p = crossing_time(r.t, r.y, criterion)
            except ValueError:
                raise InputError(f"the data never reach {criterion:g} of their plateau",
                                 "fit", "use a smaller --criterion or the joint method") from None

    def pname(self, base: str, i: int) -> str:
        return base if self.single else f"{base}_{i}"

    def final_name(self, i: int) -> str:
        return self.pname("l1_final_m" if self.runs[i].unit == "m" else "l1_final_norm", i)

    def theta(self, p) -> dict:
        return {n: float(p[n]) for n in self.names}

    def T_of(self, p, i: int = 0) -> float:
        if self.method == "paper":
            tau_p = self.runs[0].surrogate.time_to_fraction(self.criterion, self.theta(p))
            return self.t_p / tau_p
        if "t_q_s" in p:  # reparametrised joint fit (see _minimize_tq)
            T = float(p["t_q_s"]) / self.tau_q(p)
        else:
            T = float(p["T_lambda_s"])
        return T * (self.runs[i].d1_m / self.d1_ref) ** 2

    def tau_q(self, p) -> float:
        """Dimensionless time to the surrogate's reference fraction q (first run's geometry)."""
        return math.exp(self.runs[0].surrogate.curve(self.theta(p))[0])

    def model_norm(self, p, i: int, t: np.ndarray) -> np.ndarray:
        """Model in units of the run's plateau estimate."""
        r = self.runs[i]
        T = self.T_of(p, i)
        if self.method == "paper":
            return r.surrogate.l1_norm(t / T, self.theta(p))
        A = float(p[self.final_name(i)]) / r.scale
        t0 = float(p[self.pname("t0_s", i)])
        return A * r.surrogate.l1_norm((t - t0) / T, self.theta(p))

    def residual(self, p) -> np.ndarray:
        out = []
        for i, r in enumerate(self.runs):
            res = self.model_norm(p, i, r.t) - r.y
            out.append(res / r.sigma if r.sigma is not None else res)
        return np.concatenate(out)

    def make_params(self, theta0: Mapping, T0: float):
        import lmfit

        p = lmfit.Parameters()
        if self.method == "joint":
            p.add("T_lambda_s", value=T0, min=T0 * 1e-3, max=T0 * 1e3)
        for n in self.names:
            lo, hi = self.bounds[n]
            p.add(n, value=float(np.clip(theta0[n], lo, hi)), min=lo, max=hi)
        if self.method == "joint":
            for i, r in enumerate(self.runs):
                dt = float(np.median(np.diff(r.t)))
                lim = self.t0_window_s if self.t0_window_s is not None else 2.0 * dt
                if lim > 0:
                    p.add(self.pname("t0_s", i), value=0.0, min=-lim, max=lim)
                else:
                    p.add(self.pname("t0_s", i), value=0.0, vary=False)
                p.add(self.final_name(i), value=r.scale, min=0.5 * r.scale, max=2 * r.scale)
        return p


class _Evaluated:
    """The statistics lmfit would give, for a model with no free parameter (``nvarys = 0``)."""

    def __init__(self, problem: _Problem, params):
        r = problem.residual(params)
        self.params = params
        self.residual = r
        self.ndata = int(r.size)
        self.nvarys = 0
        self.nfev = 1
        self.chisqr = float(r @ r)
        self.redchi = self.chisqr / max(self.ndata, 1)
        n = self.ndata
        self.aic = n * math.log(max(self.chisqr, 1e-300) / n)
        self.bic = self.aic
        self.var_names: list[str] = []
        self.covar = None
        self.success = True
        self.message = "evaluated (no free parameter)"


def _start_T(problem: _Problem, theta: Mapping) -> float:
    """T_lambda from the p-criterion of the first run (a good start for the joint fit)."""
    from simulator.timescale import crossing_time

    r = problem.runs[0]
    p = min(problem.criterion, 0.95)
    try:
        t_p = crossing_time(r.t, r.y, p)
    except ValueError:
        t_p = 0.5 * (r.t[-1] - r.t[0])
    tau = r.surrogate.time_to_fraction(p, theta)
    return max(t_p, 1e-12) / tau


def _start_candidates(names: tuple, bounds: dict) -> list[dict]:
    if not names:
        return [{}]
    pts = []
    base = [0.25, 1.0, 4.0]
    grids = [[v for v in base if bounds[n][0] <= v <= bounds[n][1]] or
             [math.sqrt(bounds[n][0] * bounds[n][1])] for n in names]
    for idx in np.ndindex(*[len(g) for g in grids]):
        pts.append({n: grids[d][idx[d]] for d, n in enumerate(names)})
    return pts


def _fix_shape(params, names, theta):
    q = params.copy()
    for n in names:
        q[n].set(value=theta[n], vary=False)
    return q


def _minimize(problem: _Problem, params, tol: float | None = None, max_nfev: int = 2000):
    import lmfit

    kws = {}
    if tol is not None:
        kws = {"xtol": tol, "ftol": tol}
    mini = lmfit.Minimizer(lambda p: problem.residual(p), params, nan_policy="raise",
                           max_nfev=max_nfev)
    return mini, mini.minimize(method="leastsq", **kws)


def _minimize_tq(problem: _Problem, params, max_nfev: int = 2000):
    """Joint least squares with T_lambda replaced by the physical time t_q = T_lambda tau_q.

    Once T_lambda is free, it and mu_hat are anti-correlated at r ~ -0.998 (a larger mu_hat
    slows the rise much as a larger T_lambda does), a long curved valley in which
    Levenberg-Marquardt crawls and can stop far from the minimum (seen on a BLG-like curve:
    stopped at mu_hat 4 with a profile chi2 ~90 noise units above the minimum at mu_hat 1.1).
    The time t_q at which the rise is a fraction q complete is what the data fix directly,
    so in (t_q, shape, t0, final length) the valley is nearly straight along the shape axes.
    Returns the parameters translated back to ``T_lambda_s`` and the chi-square.
    """
    import lmfit

    q = lmfit.Parameters()
    tau0 = problem.tau_q(params)
    for name, par in params.items():
        if name == "T_lambda_s":
            q.add("t_q_s", value=par.value * tau0, min=par.min * tau0, max=par.max * tau0)
        else:
            q.add(name, value=par.value, min=par.min, max=par.max, vary=par.vary)
    _, res = _minimize(problem, q, max_nfev=max_nfev)
    out = params.copy()
    for name in out:
        if name == "T_lambda_s":
            T = float(res.params["t_q_s"].value) / problem.tau_q(res.params)
            out[name].set(value=float(np.clip(T, out[name].min, out[name].max)))
        else:
            out[name].set(value=float(res.params[name].value))
    return out, float(res.chisqr), res


def _profile_chi2(problem: _Problem, best_params, theta: dict) -> float:
    """Minimum chi2 at fixed shape parameters (nuisance parameters re-fitted).

    Two starts, the better kept: the best-fit nuisance values with T_lambda rescaled so that
    the physical time to 80 % of the rise is unchanged (the direction the data pin down), and
    the same with t0 = 0.
    """
    q = _fix_shape(best_params, problem.names, theta)
    if not any(par.vary for par in q.values()):
        r = problem.residual(q)
        return float(r @ r)
    if "T_lambda_s" in q and q["T_lambda_s"].vary and problem.names:
        sur = problem.runs[0].surrogate
        th_best = {n: float(best_params[n].value) for n in problem.names}
        ratio = math.exp(sur.curve(th_best)[0] - sur.curve(theta)[0])
        T = float(np.clip(best_params["T_lambda_s"].value * ratio, q["T_lambda_s"].min * 1.001,
                          q["T_lambda_s"].max * 0.999))
        q["T_lambda_s"].set(value=T)
    best = math.inf
    starts = [q]
    t0_names = [n for n in q if n.startswith("t0_s") and q[n].vary]
    if t0_names:
        q2 = q.copy()
        for n in t0_names:
            q2[n].set(value=0.0)
        starts.append(q2)
    for st in starts:
        _, res = _minimize(problem, st, max_nfev=400)
        best = min(best, float(res.chisqr))
    return best


def _region_axes(problem: _Problem, best, stderr: dict, n: int, widen: dict) -> list:
    axes = []
    for name in problem.names:
        v = float(best[name].value)
        lo_b, hi_b = problem.bounds[name]
        s = stderr.get(name)
        half = 0.05
        if s is not None and math.isfinite(s) and s > 0:
            half = max(half, 3.0 * s / v)
        else:
            half = math.log(2.0)
        lo_h, hi_h = half * widen[name][0], half * widen[name][1]
        lo = max(lo_b, v * math.exp(-lo_h))
        hi = min(hi_b, v * math.exp(hi_h))
        axes.append(np.geomspace(lo, hi, n))
    return axes


def _region_eval(problem: _Problem, best, axes: list, scale: float, chi2_min: float,
                 progress=None) -> Region:
    from scipy.stats import chi2 as chi2dist

    for r in problem.runs:
        r.surrogate.prefetch(r.surrogate.nodes_between([a[0] for a in axes],
                                                       [a[-1] for a in axes]))
    shape = tuple(len(a) for a in reversed(axes))
    chi2 = np.full(shape, np.nan)
    for idx in np.ndindex(*shape):
        th = {name: float(axes[d][idx[len(axes) - 1 - d]])
              for d, name in enumerate(problem.names)}
        try:
            chi2[idx] = _profile_chi2(problem, best, th)
        except (ValueError, RuntimeError):
            chi2[idx] = np.nan
        if progress is not None:
            progress.update(1)
    finite = np.isfinite(chi2)
    cmin = min(chi2_min, float(np.nanmin(chi2))) if finite.any() else chi2_min
    dchi2 = (chi2 - cmin) / scale
    prob = chi2dist.cdf(dchi2, df=len(axes))
    prob = np.where(np.isfinite(prob), prob, 1.0)
    return Region(names=problem.names, axes=tuple(axes), chi2=chi2, dchi2=dchi2, prob=prob,
                  best=tuple(float(best[nm].value) for nm in problem.names))


def _region(problem: _Problem, best, stderr: dict, n: int, redchi: float, chi2_min: float,
            progress=None, max_widen: int = 3) -> Region:
    """Profile grid of the shape parameters.

    Starts at +-3 stderr (log scale) around the best fit; widened (up to ``max_widen`` times,
    x3 each) where the 95.4 % region reaches the grid edge but not the parameter bounds; then,
    if the 99.7 % region spans fewer than 4 grid points on an axis, refined once onto it.
    """
    from scipy.stats import chi2 as chi2dist

    widen = {nm: [1.0, 1.0] for nm in problem.names}
    scale = redchi if (redchi > 0 and math.isfinite(redchi)) else 1.0
    for attempt in range(max_widen + 1):
        axes = _region_axes(problem, best, stderr, n, widen)
        region = _region_eval(problem, best, axes, scale, chi2_min, progress)
        if attempt == max_widen:
            break
        ext = region.extent(0.954)
        grow = False
        for d, name in enumerate(problem.names):
            lo_b, hi_b = problem.bounds[name]
            a = axes[d]
            if ext[name][0] <= a[0] and a[0] > lo_b * (1 + 1e-9):
                widen[name][0] *= 3.0
                grow = True
            if ext[name][1] >= a[-1] and a[-1] < hi_b * (1 - 1e-9):
                widen[name][1] *= 3.0
                grow = True
        if not grow:
            break
        if progress is not None:
            progress.total += n ** len(axes)
    # refinement
    thr = float(chi2dist.ppf(0.997, df=len(problem.names)))
    ext = region.extent(0.997)
    new_axes, refine = [], False
    for d, name in enumerate(problem.names):
        a = np.asarray(region.axes[d])
        dc = np.where(np.isfinite(region.dchi2), region.dchi2, np.inf)
        prof = dc if len(problem.names) == 1 else (dc.min(axis=0) if d == 0 else dc.min(axis=1))
        lo, hi = ext[name]
        step = math.log(a[1] / a[0]) if a.size > 1 else 0.0
        if int((prof <= thr).sum()) < 4 and np.isfinite(lo) and step > 1e-3:
            lo_b, hi_b = problem.bounds[name]
            lo = max(lo_b, lo * math.exp(-0.5 * step))
            hi = min(hi_b, hi * math.exp(0.5 * step))
            if hi > lo * (1 + 1e-6):
                new_axes.append(np.geomspace(lo, hi, n))
                refine = True
                continue
        new_axes.append(a)
    if refine:
        if progress is not None:
            progress.total += n ** len(new_axes)
        region = _region_eval(problem, best, new_axes, scale, chi2_min, progress)
    return region


def _versions() -> dict:
    import platform

    import lmfit
    import scipy

    import pipeline
    import simulator

    return {"foamt1_pipeline": pipeline.__version__, "simulator": simulator.__version__,
            "numpy": np.__version__, "scipy": scipy.__version__, "lmfit": lmfit.__version__,
            "python": platform.python_version()}


def _determination(rel: float) -> str:
    if rel is None or not math.isfinite(rel):
        return "poor (unknown)"
    if rel < WELL_DETERMINED:
        return "good"
    if rel < POORLY_DETERMINED:
        return "fair"
    return "poor"


def _derived(model: str, basic: list[str], vals: np.ndarray, cov: np.ndarray | None,
             gamma_eq: float, d1_m: float):
    """Derived SI quantities with linear propagation (numerical Jacobian, full covariance)."""
    import pandas as pd

    from simulator import units

    ix = {n: i for i, n in enumerate(basic)}

    def f(v):
        T = v[ix["T_lambda_s"]]
        mu_hat = v[ix["mu_hat"]] if "mu_hat" in ix else None
        E_hat = v[ix["E_hat"]] if "E_hat" in ix else None
        out = {}
        if model == "ds":
            out["mu_star_DS"] = (units.ds_mu_star_from_time_scale(T, gamma_eq), "Pa s m")
        else:
            lam = units.lam_from_t_lambda(T, d1_m, gamma_eq)
            out["lambda"] = (lam, "Pa s/m")
            if mu_hat is not None:
                out["mu"] = (units.mu_from_hat(mu_hat, lam), "Pa s/m")
        if E_hat is not None:
            out["E"] = (units.E_from_hat(E_hat, gamma_eq), "N/m")
        if model != "ds":
            out["lambda_paper_Pa_s"] = (lam, "Pa s (Table I label)")
            if mu_hat is not None:
                out["mu_paper_mPa_m_s"] = (units.mu_paper_label(mu_hat, lam, d1_m),
                                           "mPa m s (Table I label)")
        if E_hat is not None:
            out["E_paper_mN_m"] = (units.E_paper_label(E_hat, gamma_eq), "mN/m")
        return out

    base = f(vals)
    names = list(base)
    y0 = np.array([base[k][0] for k in names])
    J = np.zeros((len(names), len(basic)))
    for j in range(len(basic)):
        h = 1e-6 * max(abs(vals[j]), 1e-12)
        vp, vm = vals.copy(), vals.copy()
        vp[j] += h
        vm[j] -= h
        fp, fm = f(vp), f(vm)
        J[:, j] = [(fp[k][0] - fm[k][0]) / (2 * h) for k in names]
    if cov is not None and np.all(np.isfinite(cov)):
        C = J @ cov @ J.T
        err = np.sqrt(np.clip(np.diag(C), 0, None))
    else:
        err = np.full(len(names), np.nan)
    return pd.DataFrame({"value": y0, "stderr": err, "unit": [base[k][1] for k in names]},
                        index=pd.Index(names, name="name"))


def _failed(model, method, message, inputs, runs=None) -> FitResult:
    import pandas as pd

    empty = pd.DataFrame(columns=["value", "stderr", "rel_stderr", "vary", "determination"])
    return FitResult(model=model, method=method, values=empty,
                     derived=pd.DataFrame(columns=["value", "stderr", "unit"]),
                     correl=pd.DataFrame(), success=False, message=message,
                     chisqr=math.nan, redchi=math.nan, aic=math.nan, bic=math.nan,
                     ndata=int(sum(r.t.size for r in runs)) if runs else 0, nvarys=0, nfev=0,
                     data=pd.DataFrame(columns=["t_s", "l1_norm", "l1_fit_norm", "residual"]),
                     curve=pd.DataFrame(columns=["t_s", "l1_norm"]), ci=None, region=None,
                     inputs=inputs, notes=("The fit failed: no parameter values are reported.",),
                     raw=None)


def _run_fit(runs: list[_Run], *, model: str, method: str, criterion: float, gamma_eq: float,
             conf: bool, inputs: dict, bounds: dict, region_n: int, start: Mapping | None,
             progress: bool, t0_window_s: float | None = None,
             _depth: int = 0) -> FitResult:
    from dataclasses import replace

    import lmfit
    import pandas as pd

    from .surrogate import SurrogateError

    names = runs[0].surrogate.names
    tried: list[str] = []
    try:
        problem = _Problem(runs, names, bounds, method, criterion, t0_window_s)
        # ---- starting point: best of a few grid nodes (nuisance parameters fitted)
        cands = [dict(start)] if start else _start_candidates(names, bounds)
        for r in runs:
            r.surrogate.prefetch([k for c in cands for k in r.surrogate.stencil_nodes(c)])
        scored = []
        for c in cands:
            T0 = _start_T(problem, c)
            p0 = problem.make_params(c, T0)
            chi = _profile_chi2(problem, p0, c)
            tried.append(f"start {c or '(no shape parameters)'}: chi2 {chi:.4g}")
            scored.append((chi, c, T0))
        scored.sort(key=lambda x: x[0])  # stable: ties keep the grid order
        _, c, T0 = scored[0]
        # the valley (see _minimize_tq) is descended from every start close to the best
        descents = [(c_i, T_i) for chi_i, c_i, T_i in scored[:N_DESCENTS]
                    if math.isfinite(chi_i) and chi_i <= DESCENT_CHI2_FACTOR * scored[0][0]]
        if names:
            for r in runs:
                r.surrogate.prefetch(r.surrogate.stencil_nodes(
                    {n: v * 1.01 for n, v in c.items()}))
        params = problem.make_params(c, T0)
        tol = 1e-3 if method == "paper" else None
        if method == "joint" and names and "T_lambda_s" in params:
            # descend the T_lambda-mu_hat valley in the t_q parametrisation from the best
            # N_DESCENTS starts, keep the lowest chi2, then polish (and get the covariance)
            # in the reported parametrisation
            best_q, best_qchi = None, math.inf
            for c_i, T_i in descents:
                p_i, chi_i, r_i = _minimize_tq(problem, problem.make_params(c_i, T_i))
                tried.append(f"t_q descent from {c_i}: chi2 {chi_i:.6g} ({r_i.message})")
                if chi_i < best_qchi:
                    best_q, best_qchi = p_i, chi_i
            if best_q is not None:
                params = best_q
        mini = res = None
        if method == "paper" and names:
            # the same valley (through T_lambda = t_p / tau_p(theta)): several descents too
            for c_i, T_i in descents:
                m_i, r_i = _minimize(problem, problem.make_params(c_i, T_i), tol=tol)
                tried.append(f"leastsq from {c_i}: chi2 {r_i.chisqr:.6g} ({r_i.message})")
                if r_i.success and (res is None or r_i.chisqr < res.chisqr):
                    mini, res = m_i, r_i
        if res is None and any(par.vary for par in params.values()):
            mini, res = _minimize(problem, params, tol=tol)
            tried.append(f"leastsq from {c}: {res.message}")
        elif res is None:  # paper method with a model without shape parameters (vf): nothing to fit
            mini, res = None, _Evaluated(problem, params)
            tried.append("no free parameter: T_lambda from the criterion only")
    except (SurrogateError, ValueError, RuntimeError) as exc:
        if isinstance(exc, InputError):
            raise
        return _failed(model, method, f"fit failed ({type(exc).__name__}: {exc}); tried: "
                       + "; ".join(tried or ["nothing (failed while setting up)"]),
                       inputs, runs)
    if not res.success:
        return _failed(model, method, "least squares did not converge: " + "; ".join(tried),
                       inputs, runs)
    best = res.params
    var_names = list(res.var_names)
    cov = res.covar if getattr(res, "covar", None) is not None else None
    if cov is None and not var_names:
        cov = np.zeros((0, 0))
    msg = [f"converged: {res.message}", f"{len(cands)} start point(s) tried"]
    if cov is None:
        msg.append("could not estimate error bars (singular covariance)")

    # ---- basic parameters (T, shape) and their covariance
    basic = ["T_lambda_s", *names]
    bvals = np.array([problem.T_of(best)] + [float(best[n].value) for n in names])
    bcov = None
    if cov is not None:
        if method == "joint":
            ix = [var_names.index(n) for n in basic]
            bcov = cov[np.ix_(ix, ix)]
        else:
            # T = t_p / tau_p(theta): Jacobian through theta, plus the noise of t_p itself
            Cth = cov[np.ix_([var_names.index(n) for n in names],
                             [var_names.index(n) for n in names])]
            J = np.zeros((len(basic), len(names)))
            for j, n in enumerate(names):
                J[1 + j, j] = 1.0
                v = float(best[n].value)
                h = 1e-4 * v
                pp, pm = best.copy(), best.copy()
                pp[n].set(value=min(v + h, bounds[n][1]))
                pm[n].set(value=max(v - h, bounds[n][0]))
                J[0, j] = (problem.T_of(pp) - problem.T_of(pm)) / (pp[n].value - pm[n].value)
            bcov = J @ Cth @ J.T
            r = runs[0]
            T = bvals[0]
            dt = 1e-3 * T
            slope = (problem.model_norm(best, 0, np.array([problem.t_p + dt]))[0]
                     - problem.model_norm(best, 0, np.array([problem.t_p - dt]))[0]) / (2 * dt)
            noise = float(np.std(res.residual)) if r.sigma is None else float(
                np.median(r.sigma))
            if slope > 0:
                s_tp = min(noise / slope, 0.5 * problem.t_p)
                Jtp = np.zeros(len(basic))
                tp0 = problem.t_p
                outs = []
                try:
                    for sign in (1.0, -1.0):
                        problem.t_p = tp0 + sign * s_tp
                        if names:
                            _, rr = _minimize(problem, best.copy(), tol=1e-6)
                            pb = rr.params
                        else:
                            pb = best
                        outs.append(np.array([problem.T_of(pb)]
                                             + [float(pb[n].value) for n in names]))
                except (ValueError, RuntimeError) as exc:  # SurrogateError is a RuntimeError
                    outs = []
                    msg.append(f"timing noise of the {criterion:g} crossing NOT propagated: the "
                               f"refit at t_p +- {s_tp:.3g} s failed ({type(exc).__name__}: "
                               f"{exc}); the stderr values are too small")
                problem.t_p = tp0
            if slope > 0 and outs:
                Jtp = (outs[0] - outs[1]) / (2 * s_tp)
                bcov = bcov + np.outer(Jtp, Jtp) * s_tp ** 2
                msg.append(f"uncertainties include the timing noise of the {criterion:g} "
                           f"crossing ({s_tp:.3g} s), propagated by refitting")
    stderr_basic = (dict(zip(basic, np.sqrt(np.clip(np.diag(bcov), 0, None)), strict=True))
                    if bcov is not None else {})

    # ---- values table
    rows = []
    for n in basic:
        if n == "T_lambda_s" and method == "paper":
            v, s, vary = bvals[0], stderr_basic.get(n, math.nan), False
        else:
            v, s, vary = float(best[n].value), best[n].stderr, True
            if n in stderr_basic:
                s = stderr_basic[n]
        rows.append((n, v, s, vary))
    for nm in best:
        if nm in basic:
            continue
        par = best[nm]
        rows.append((nm, float(par.value), par.stderr, bool(par.vary)))
    vdf = pd.DataFrame(rows, columns=["name", "value", "stderr", "vary"]).set_index("name")
    vdf["stderr"] = pd.to_numeric(vdf["stderr"], errors="coerce").astype(float)
    vdf["rel_stderr"] = (vdf["stderr"] / vdf["value"].abs()).astype(float)
    # a T1-time offset is judged against the frame interval, not its value (which is ~0 when
    # stage one's T1 instant is right)
    frame_s = ({problem.pname("t0_s", i): float(np.median(np.diff(r.t)))
                for i, r in enumerate(problem.runs)} if method == "joint" else {})
    vdf["determination"] = [_determination(vdf.at[n, "stderr"] / frame_s[n]) if n in frame_s
                            else _determination(r) for n, r in vdf["rel_stderr"].items()]
    vdf = vdf[["value", "stderr", "rel_stderr", "vary", "determination"]]

    # ---- correlations
    if method == "joint" and cov is not None:
        d = np.sqrt(np.diag(cov))
        corr = cov / np.outer(d, d)
        correl = pd.DataFrame(corr, index=var_names, columns=var_names)
    elif bcov is not None:
        d = np.sqrt(np.diag(bcov))
        with np.errstate(invalid="ignore", divide="ignore"):
            corr = bcov / np.outer(d, d)
        correl = pd.DataFrame(corr, index=basic, columns=basic)
    else:
        correl = pd.DataFrame()

    derived = _derived(model, basic, bvals, bcov, gamma_eq, runs[0].d1_m)

    # ---- data and curve
    drows, crows = [], []
    for i, r in enumerate(runs):
        A = (float(best[problem.final_name(i)].value) / r.scale) if method == "joint" else 1.0
        fit = problem.model_norm(best, i, r.t)
        dd = pd.DataFrame({"t_s": r.t, "l1_norm": r.y / A, "l1_fit_norm": fit / A})
        dd["residual"] = dd["l1_norm"] - dd["l1_fit_norm"]
        tt = np.linspace(min(0.0, r.t[0]), r.t[-1], 600)
        cc = pd.DataFrame({"t_s": tt, "l1_norm": problem.model_norm(best, i, tt) / A})
        if not problem.single:
            dd.insert(0, "run", i)
            cc.insert(0, "run", i)
        drows.append(dd)
        crows.append(cc)
    data = pd.concat(drows, ignore_index=True)
    curve = pd.concat(crows, ignore_index=True)

    # ---- confidence intervals and region
    ci = None
    region = None
    if conf and names:
        if cov is not None and res.nvarys >= 2:
            import warnings

            try:
                with warnings.catch_warnings(record=True) as caught:
                    warnings.simplefilter("always")
                    ci = lmfit.conf_interval(mini, res, p_names=list(names), sigmas=[1, 2],
                                             maxiter=60)
                ci = {k: [(float(a), float(b)) for a, b in v] for k, v in ci.items()}
                if caught:
                    msg.append("conf_interval warnings: " + " | ".join(
                        sorted({str(c.message).split(" at iteration")[0] for c in caught})))
            except (ValueError, RuntimeError, ArithmeticError, lmfit.MinimizerException) as exc:
                msg.append(f"conf_interval failed ({type(exc).__name__}: {exc})")
                ci = None
        elif res.nvarys < 2:
            msg.append("conf_interval not applicable (one fitted parameter): see the profile")
        else:
            msg.append("conf_interval skipped (no covariance)")
        pbar = None
        if progress:
            from tqdm.auto import tqdm

            pbar = tqdm(total=region_n ** len(names), desc="confidence region", leave=False)
        try:
            region = _region(problem, best, stderr_basic, region_n, float(res.redchi),
                             float(res.chisqr), progress=pbar)
        finally:
            if pbar is not None:
                pbar.close()

        if (region is not None and np.isfinite(region.chi2).any()
                and (res.chisqr - np.nanmin(region.chi2)) / max(res.redchi, 1e-300) > 0.5
                and _depth < 2):
            k = np.unravel_index(int(np.nanargmin(region.chi2)), region.chi2.shape)
            th = {nm: float(region.axes[d][k[len(names) - 1 - d]])
                  for d, nm in enumerate(names)}
            again = _run_fit(runs, model=model, method=method, criterion=criterion,
                             gamma_eq=gamma_eq, conf=conf, inputs=inputs, bounds=bounds,
                             region_n=region_n, start=th, progress=progress,
                             t0_window_s=t0_window_s, _depth=_depth + 1)
            if again.success and again.chisqr < res.chisqr:
                return replace(again, message=again.message + f"; restarted from the profile "
                               f"grid's minimum {th} (chi2 {res.chisqr:.6g} -> "
                               f"{again.chisqr:.6g})")

    sur = [r.surrogate for r in runs]
    inputs = {**inputs, "surrogate": {"n_simulations_run": int(sum(s.n_runs for s in sur)),
                                      "n_nodes_used": int(sum(s.n_nodes for s in sur)),
                                      "simulation_seconds": float(sum(s.compute_s for s in sur)),
                                      "spacing_ln": sur[0].spacing, "q": sur[0].q}}
    notes = _reading(model, vdf, derived, correl, region, names, method)
    return FitResult(model=model, method=method, values=vdf, derived=derived, correl=correl,
                     success=True, message="; ".join(msg), chisqr=float(res.chisqr),
                     redchi=float(res.redchi), aic=float(res.aic), bic=float(res.bic),
                     ndata=int(res.ndata), nvarys=int(res.nvarys), nfev=int(res.nfev),
                     data=data, curve=curve, ci=ci, region=region, inputs=inputs,
                     notes=tuple(notes), raw=res)


def _reading(model, vdf, derived, correl, region, names, method) -> list[str]:
    notes = []
    for n in ["T_lambda_s", *names]:
        if n not in vdf.index:
            continue
        row = vdf.loc[n]
        rel = row["rel_stderr"]
        rel_s = "unknown" if not np.isfinite(rel) else f"{100 * rel:.2g} %"
        head = f"{n} = {row['value']:.4g} +/- {row['stderr']:.2g} (relative {rel_s}): "
        det = row["determination"]
        if det == "good":
            notes.append(head + "well determined")
        elif det == "fair":
            notes.append(head + "fairly determined")
        else:
            notes.append(head + "POORLY determined by these data; do not quote it to more "
                         "than its order of magnitude")
    if derived is not None:
        parts = []
        for n in ("lambda", "mu", "E", "mu_star_DS"):
            if n in derived.index:
                v, e, u = derived.loc[n, ["value", "stderr", "unit"]]
                rel = e / abs(v) if (np.isfinite(e) and v) else math.nan
                parts.append(f"{n} = {v:.4g} +/- {e:.2g} {u} ({_determination(rel)}, "
                             f"{'unknown' if not np.isfinite(rel) else f'{100 * rel:.2g} %'})")
        if parts:
            notes.append("In SI: " + "; ".join(parts) + ".")
        if ("mu" in derived.index and "mu_hat" in vdf.index
                and np.isfinite(derived.loc["mu", "stderr"])):
            r_mu = derived.loc["mu", "stderr"] / abs(derived.loc["mu", "value"])
            r_hat = vdf.loc["mu_hat", "rel_stderr"]
            if np.isfinite(r_hat) and r_mu < 0.5 * r_hat:
                notes.append(f"mu = mu_hat*lambda ({100 * r_mu:.2g} %) is better determined "
                             f"than mu_hat ({100 * r_hat:.2g} %) or lambda: T_lambda and mu_hat "
                             f"are anti-correlated, the data fix the surface-drag time scale.")
    if len(names) == 2 and correl is not None and all(n in correl.index for n in names):
        c = correl.loc[names[0], names[1]]
        if np.isfinite(c) and abs(c) > 0.9:
            notes.append(f"mu_hat and E_hat are strongly correlated (r = {c:+.2f}): the data "
                         f"fix a combination of them, not each separately; see the region.")
    if region is not None:
        edge = region.touches_edge(0.683)
        for n, e in edge.items():
            if e:
                notes.append(f"the 68 % confidence region of {n} reaches the edge of the "
                             f"explored grid: {n} is not bounded by the data on that side.")
        for n in names:
            lo, hi = region.extent(0.683)[n]
            if n in vdf.index and np.isfinite(lo) and lo > 0:
                v, s = vdf.loc[n, "value"], vdf.loc[n, "stderr"]
                half = 0.5 * math.log(hi / lo) if hi > lo else 0.0
                if np.isfinite(s) and s > 0 and half > 2.0 * s / v:
                    notes.append(f"the profile 68 % interval of {n}, [{lo:.3g}, {hi:.3g}], is "
                                 f"{half / (s / v):.1f} times wider than the linear stderr: "
                                 f"the chi2 surface is not quadratic; quote the interval.")
    if method == "paper":
        notes.append("method 'paper': T_lambda follows from the criterion; the stderr values "
                     "combine the covariance of the shape parameters with the timing noise of "
                     "the criterion crossing (propagated by refitting), but the profile region "
                     "is conditional on that crossing time and on t0 = 0, so it is too narrow; "
                     "prefer the joint method for intervals.")
    notes.append(STAT_ONLY_NOTE_START + " They do "
                 "not include systematic, time-correlated errors of the measured l1 (from the "
                 "image analysis) or of the simulation; on synthetic videos with known truth "
                 "the closure test measured offsets of lambda of 2-3 % and of E of 0.6-3 % "
                 "(docs/table1.md), more than the stated error where a parameter is fixed to a "
                 "fraction of a per cent; for video input `foamt1 run --closure N` measures "
                 "them for your record.")
    return notes


# ----------------------------------------------------------------------------- public API
#: Default relative grid on which w = d2/d1 is snapped before simulating (see :func:`snap_w`).
W_SNAP = 1e-3


def snap_w(w: float, rel: float = W_SNAP) -> float:
    """``w`` rounded to a relative grid ``exp(k * rel)`` so nearly equal devices share nodes.

    Measured effect of a full step ``rel = 1e-3`` (``docs/fitting.md``): the normalised VF+ST
    curve changes by 7e-5 of the final length and ln t_q by 1e-3 (DS: 2.6e-4 and 2e-4);
    rounding to the nearest grid point halves that. ``rel = 0`` returns ``w`` unchanged.
    """
    if not rel:
        return float(w)
    return float(math.exp(round(math.log(w) / rel) * rel))


#: Simulator time-stepping tolerance of the fit's model curves (unless sim_params gives one).
#: Tighter than simulate()'s default 1e-4: at 1e-4 the curves carry numerical noise of up to
#: 0.05 px-equivalent (1e-4 of the final length), and along the flat lambda-mu_hat valley
#: that noise moved the fitted lambda of the bundled BLG-like video by 4 % when w changed by
#: 0.003 % (other nodes, other noise); at 1e-5 the same change moves it by 0.3 %.
FIT_RTOL = 1e-5


def _with_fit_defaults(sim_params: Mapping | None) -> dict:
    return {"rtol": FIT_RTOL, **dict(sim_params or {})}


def _make_surrogate(model, w, l0, sim_params, bounds, surrogate, cache_dir, progress=False,
                    w_snap=W_SNAP):
    from simulator import Geometry

    from .surrogate import CurveSurrogate

    if surrogate is not None:
        return surrogate
    try:
        geom = Geometry.symmetric(snap_w(w, w_snap), l0)
    except ValueError as exc:
        raise InputError(str(exc), "geometry", "check --d2/--d1 (w = d2/d1) and l0") from None
    try:
        return CurveSurrogate(model, geom, sim_params=sim_params, bounds=bounds,
                              cache_dir=cache_dir, progress=progress)
    except ValueError as exc:
        raise InputError(str(exc), "simulator options") from None


WEIGHTS = ("uniform", "errors")


def _weights(weights: str, sigma: np.ndarray | None, where: str) -> np.ndarray | None:
    if weights not in WEIGHTS:
        raise InputError(f"unknown weights {weights!r}", "--weights",
                         "choose uniform or errors")
    if weights == "uniform":
        return None
    if sigma is None:
        raise InputError("weights='errors' needs per-point errors, but the data have no usable "
                         "l1_err_m (or l1_err_px with a scale) column", where,
                         "add the column or use --weights uniform")
    return sigma


def _common_checks(model, method, criterion, gamma_eq):
    from .surrogate import SHAPE_PARAMS

    key = str(model).lower()
    if key not in SHAPE_PARAMS:
        raise InputError(f"unknown model {model!r}", "--model",
                         f"choose one of {', '.join(SHAPE_PARAMS)}")
    if method not in METHODS:
        raise InputError(f"unknown method {method!r}", "--method", "choose joint or paper")
    try:
        crit = float(criterion)
    except (TypeError, ValueError):
        crit = math.nan
    if not 0 < crit < 1:
        raise InputError(f"criterion must be a fraction in (0, 1), got {criterion!r}",
                         "--criterion", "the paper uses 0.99 (SDS) and 0.85 (BLG)")
    g = _check_positive("gamma_eq", gamma_eq, "--gamma-eq")
    return key, crit, g


def fit_l1(table, *, gamma_eq: float, d1_m: float = 0.04, w: float, l0: float = 0.05,
           model: str = "vfst", method: str = "joint", criterion: float = 0.99,
           sim_params: Mapping | None = None, conf: bool = True,
           bounds: Mapping | None = None, start: Mapping | None = None,
           region_n: int = 9, surrogate=None, cache_dir=None, where: str = "data",
           progress: bool = False, t0_window_s: float | None = None,
           w_snap: float = W_SNAP, weights: str = "uniform") -> FitResult:
    r"""Fit the simulated l1(t) to one measured run.

    Parameters
    ----------
    table : DataFrame
        Columns ``t_s`` (s since the T1) and ``l1_m`` (m) or ``l1_norm`` (l1 / final length);
        optional ``l1_err_m`` (m, per-point uncertainty; weights with ``weights="errors"``),
        ``ok``
        (rows with False dropped). Rows with NaN are dropped and counted; rows with
        ``t_s < 0`` are not fitted.
    gamma_eq : float
        Equilibrium surface tension, N/m.
    d1_m : float
        Fixed-pin spacing d1, m (reference length).
    w : float
        d2/d1 of the device.
    l0 : float
        Initial new-film length of the simulation, units of d1.
    model : {"vfst", "vf", "st", "ds"}
    method : {"joint", "paper"}
    criterion : float
        p of the p-criterion (0.99 SDS, 0.85 BLG); used by ``"paper"`` and for the start.
    sim_params : dict, optional
        Other simulator options: ``transfer``, ``Dm_hat``, ``vertex_drag``, ``seg_length``,
        ``rtol`` (default :data:`FIT_RTOL` = 1e-5 here), ``eq_tol``, ``t_max``.
    conf : bool
        Compute ``conf_interval`` profiles and the confidence region.
    bounds : dict, optional
        Bounds of the shape parameters (default :data:`pipeline.surrogate.DEFAULT_BOUNDS`).
    start : dict, optional
        Starting shape parameters (default: the best of a 3x3 set of grid nodes).
    region_n : int
        Points per axis of the profile grid.
    surrogate : CurveSurrogate, optional
        Reuse a surrogate (must match model, w, l0 and sim_params).
    cache_dir : path, optional
        Disk cache of the simulations.
    where : str
        Name of the input, for error messages.
    progress : bool
        Show a tqdm bar for the confidence region.
    t0_window_s : float, optional
        Bound of the T1-time offset, s: ``|t0| <= t0_window_s`` (``"joint"`` only). Default:
        two frame intervals (the T1 instant of stage one is known to about one frame); 0 fixes
        ``t0 = 0``. A wide window makes (t0, T_lambda, E_hat) nearly degenerate: on synthetic
        DS data (1 % noise, 12 seeds) the 95 % profile intervals of E_hat covered the truth in
        9/12 cases with a window of 5 % of the record, 11/12 with the default
        (``docs/fitting.md``).
    w_snap : float
        Relative grid for ``w`` (:func:`snap_w`; 0 = simulate at ``w`` exactly). The ``w``
        simulated is recorded as ``inputs["w_simulated"]``.
    weights : {"uniform", "errors"}
        ``"uniform"`` (default): every frame weighs the same and the noise level comes from
        the residuals (covariance scaled by the reduced chi-square). ``"errors"``: weighted
        least squares with the ``l1_err_m`` column (rows without it: an error). Why uniform
        by default: stage one's per-frame errors are statistical (propagated from the vertex
        fits) and miss its shape-model error; on the bundled SYNTHETIC videos they understate
        the true error by 1.5-3x while the films move fast, and weighting by them moved the
        fitted lambda by +2.5 % (SDS) and +7 % (BLG) against uniform weights
        (``docs/fitting.md``).

    Returns
    -------
    FitResult
        ``success=False`` (with what was tried) if the fit failed; never raises for a
        non-converging fit.

    Raises
    ------
    InputError
        Bad input: missing columns, too few points, non-positive gamma_eq or d1, bad options.
    """
    key, crit, g = _common_checks(model, method, criterion, gamma_eq)
    d1 = _check_positive("d1", d1_m, "--d1")
    w = _check_positive("w", w, "--d2/--d1")
    t, y, sigma, scale, unit, n_drop, pl = _prepare(table, d1_m=d1, w=w, where=where)
    sigma = _weights(weights, sigma, where)
    sim_params = _with_fit_defaults(sim_params)
    sur = _make_surrogate(key, w, l0, sim_params, bounds, surrogate, cache_dir, progress,
                          w_snap)
    run = _Run(t=t, y=y, sigma=sigma, scale=scale, unit=unit, d1_m=d1, w=w, surrogate=sur,
               n_dropped=n_drop, plateau=pl)
    inputs = {"gamma_eq": g, "d1_m": d1, "w": w, "l0": float(l0), "criterion": crit,
              "t0_window_s": t0_window_s, "w_simulated": sur.geometry.w, "weights": weights,
              "model": key, "method": method, "sim_params": dict(sim_params or {}),
              "bounds": dict(sur.bounds), "n_rows_dropped": n_drop,
              "plateau": {"value": pl.value, "stderr": pl.stderr, "is_flat": pl.is_flat,
                          "drift": pl.drift, "unit": unit}, "where": where,
              "versions": _versions()}
    out = _run_fit([run], model=key, method=method, criterion=crit, gamma_eq=g, conf=conf,
                   inputs=inputs, bounds=sur.bounds, region_n=region_n, start=start,
                   progress=progress, t0_window_s=t0_window_s)
    if not pl.is_flat:
        out = _add_note(out, f"the data's last {pl.n} points still drift by {100 * pl.drift:.2g}"
                        f" % of the final length: the plateau may not be reached")
    return out


def _add_note(res: FitResult, note: str) -> FitResult:
    from dataclasses import replace

    return replace(res, notes=tuple(res.notes) + (note,))


def fit_global(tables: Sequence, *, ws: Sequence[float], gamma_eq: float,
               d1_m: float | Sequence[float] = 0.04, l0: float = 0.05, model: str = "vfst",
               criterion: float = 0.99, sim_params: Mapping | None = None, conf: bool = True,
               bounds: Mapping | None = None, start: Mapping | None = None,
               region_n: int = 9, cache_dir=None, where: Sequence[str] | None = None,
               progress: bool = False, t0_window_s: float | None = None,
               w_snap: float = W_SNAP, weights: str = "uniform") -> FitResult:
    r"""Fit several runs of one solution (different ``w = d2/d1``) with shared λ, μ̂ and Ê.

    Each run keeps its own T1 offset ``t0_s_<i>`` and final length ``l1_final_m_<i>``; the
    time scale of run ``i`` is ``T_lambda_s * (d1_i / d1_0)**2`` (same λ and γ_eq). Method
    ``"joint"`` only. Parameters as :func:`fit_l1`, with ``ws`` (and optionally ``d1_m``) one
    per table.
    """
    key, crit, g = _common_checks(model, "joint", criterion, gamma_eq)
    n = len(tables)
    if n < 1 or len(ws) != n:
        raise InputError(f"{n} tables but {len(ws)} values of w", "fit_global",
                         "give one w = d2/d1 per run")
    d1s = [d1_m] * n if np.isscalar(d1_m) else list(d1_m)
    names = list(where) if where is not None else [f"run {i}" for i in range(n)]
    runs = []
    sim_params = _with_fit_defaults(sim_params)
    for i in range(n):
        d1 = _check_positive("d1", d1s[i], names[i])
        wi = _check_positive("w", ws[i], names[i])
        t, y, sigma, scale, unit, n_drop, pl = _prepare(tables[i], d1_m=d1, w=wi,
                                                        where=names[i])
        sigma = _weights(weights, sigma, names[i])
        sur = _make_surrogate(key, wi, l0, sim_params, bounds, None, cache_dir, progress,
                              w_snap)
        runs.append(_Run(t=t, y=y, sigma=sigma, scale=scale, unit=unit, d1_m=d1, w=wi,
                         surrogate=sur, n_dropped=n_drop, plateau=pl))
    inputs = {"gamma_eq": g, "d1_m": d1s, "w": list(map(float, ws)), "l0": float(l0),
              "w_simulated": [r.surrogate.geometry.w for r in runs],
              "criterion": crit, "model": key, "method": "joint (global)", "weights": weights,
              "sim_params": dict(sim_params or {}), "bounds": dict(runs[0].surrogate.bounds),
              "runs": names, "versions": _versions()}
    return _run_fit(runs, model=key, method="joint", criterion=crit, gamma_eq=g, conf=conf,
                    inputs=inputs, bounds=runs[0].surrogate.bounds, region_n=region_n,
                    start=start, progress=progress, t0_window_s=t0_window_s)
