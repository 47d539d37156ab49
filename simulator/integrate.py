r"""Time stepping: second-order Runge-Kutta-Chebyshev (RKC) with remeshing and T1s between
steps.

The film equations are stiff (curvature and Marangoni diffusion ~ 1/h^2, vertex transfer
~ 1/l), with a spectrum close to the negative real axis. RKC (Sommeijer, Shampine & Verwer,
J. Comput. Appl. Math. 88, 315 (1997)) is explicit, needs only right-hand-side evaluations and
extends its real stability interval as ~0.65 s^2 with the number of stages s, so each step
costs ~sqrt(dt * rho) evaluations instead of dt * rho. It is a one-step method: remeshing and
T1s between steps cost nothing. Step size from the embedded error estimate (relative tolerance
``Params.rtol``); the number of stages from a Gershgorin-type bound on the spectral radius
(:meth:`simulator.rhs.Dynamics.spectral_radius_bound`), enlarged if steps are rejected.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .errors import SimulationError
from .network import Network
from .remesh import apply_t1, find_t1, needs_remesh, remesh
from .rhs import Dynamics, check_state

#: RKC damping. 2/13 is the classic value; a stronger damping (2.0) kills stiff error noise
#: faster near equilibrium (measured: vf reaches eq_tol at t = 19 instead of 88).
EPS_DAMP = 2.0
MAX_STAGES = 400
AFTER_REMESH = 0.5
#: Multiplier of the spectral-radius bound (measured 1.1-1.8x the true radius, vfst, h = 0.02);
#: rejections with a large error raise ``safety`` if this is too optimistic.
RHO_FACTOR = 1.0
SAFETY_DECAY = 0.98
#: Switch to the implicit tail integrator (scipy's variable-order BDF with a sparse
#: finite-difference Jacobian) after an accepted RKC step that needed at least this many
#: stages, i.e. once the step is limited by stiffness rather than by accuracy; back to RKC at
#: the next topology change or if a BDF step fails. None: RKC only (the reference path).
BDF_STAGES: int | None = 200
#: BDF tolerances relative to ``Params.rtol``: tighter than RKC's, because BDF leaves a
#: residual in the stiff components of the order of its tolerance, which the equilibrium test
#: (max speed < eq_tol) sees multiplied by the spectral radius.
BDF_RTOL = 0.01
BDF_ATOL = 0.01
#: Give up BDF (until the next topology change) when, after 8 steps, it costs more
#: right-hand-side evaluations per unit time than this multiple of the last RKC step, more
#: than ``BDF_CALLS`` evaluations per step on average (Jacobians recomputed nearly every step:
#: Newton trouble), or after ``BDF_MAX_STEPS`` steps without reaching equilibrium.
BDF_COST = 1.0
BDF_CALLS = 12.0
BDF_MAX_STEPS = 150
SAFETY_BUMP = 1.5
INF_BUMP = 2.0


def rkc_step(f, y: np.ndarray, f0: np.ndarray, dt: float, s: int) -> np.ndarray:
    """One RKC step of ``s >= 2`` stages (damping ``EPS_DAMP``) from ``y``, ``f0 = f(y)``."""
    w0 = 1.0 + EPS_DAMP / (s * s)
    t1 = w0 * w0 - 1.0
    t2 = math.sqrt(t1)
    arg = s * math.log(w0 + t2)
    w1 = math.sinh(arg) * t1 / (math.cosh(arg) * s * t2 - w0 * math.sinh(arg))
    bjm1 = bjm2 = 1.0 / (2.0 * w0) ** 2
    # Increment form d_j = Y_j - y: the same recursion, but round-off is relative to the
    # (small) increments, so components with zero derivative stay exactly constant and the
    # molecules are conserved to round-off even with hundreds of stages.
    djm2 = np.zeros_like(y)
    djm1 = (dt * w1 * bjm1) * f0
    zjm1, zjm2 = w0, 1.0
    dzjm1, dzjm2 = 1.0, 0.0
    d2zjm1 = d2zjm2 = 0.0
    buf = np.empty_like(y)
    for _ in range(2, s + 1):
        zj = 2.0 * w0 * zjm1 - zjm2
        dzj = 2.0 * w0 * dzjm1 - dzjm2 + 2.0 * zjm1
        d2zj = 2.0 * w0 * d2zjm1 - d2zjm2 + 4.0 * dzjm1
        bj = d2zj / (dzj * dzj)
        ajm1 = 1.0 - zjm1 * bjm1
        mu = 2.0 * w0 * bj / bjm1
        nu = -bj / bjm2
        mus = mu * w1 / w0
        # d_j = mu d_{j-1} + nu d_{j-2} + dt mus (f(y + d_{j-1}) - a_{j-1} f0), in place
        np.add(y, djm1, out=buf)
        fj = f(buf)
        np.multiply(f0, ajm1, out=buf)
        np.subtract(fj, buf, out=buf)
        buf *= dt * mus
        djm2 *= nu
        djm2 += buf
        np.multiply(djm1, mu, out=buf)
        djm2 += buf
        djm2, djm1 = djm1, djm2
        zjm2, zjm1 = zjm1, zj
        dzjm2, dzjm1 = dzjm1, dzj
        d2zjm2, d2zjm1 = d2zjm1, d2zj
        bjm2, bjm1 = bjm1, bj
    return y + djm1


def stability_limit(s: int, eps: float | None = None) -> float:
    """Length of the real stability interval of the s-stage damped RKC method."""
    eps = EPS_DAMP if eps is None else eps
    w0 = 1.0 + eps / (s * s)
    t1 = w0 * w0 - 1.0
    t2 = math.sqrt(t1)
    arg = s * math.log(w0 + t2)
    w1 = math.sinh(arg) * t1 / (math.cosh(arg) * s * t2 - w0 * math.sinh(arg))
    return (1.0 + w0) / w1


def stages_for(dt: float, rho: float) -> int:
    """Fewest stages (>= 2) whose stability interval covers ``dt * rho``."""
    z = dt * rho
    s = max(2, int(math.sqrt(z / 0.66)))
    while stability_limit(s) < z:
        s += 1
    return s


#: a run that needs more right-hand-side evaluations than this stops with a SimulationError
#: (~1.5 min at ~50 us each): a default run needs ~8e3, mu_hat = 1e-3 ~1.1e5, 1e-4 ~7e5 (35 s);
#: mu_hat = 1e-8 or E_hat = 1e6 would otherwise run for hours (session-6 audit)
MAX_RHS = 2_000_000


@dataclass
class RunLog:
    """What happened during a run (mutable, internal)."""

    t: list = field(default_factory=list)
    rows: list = field(default_factory=list)
    snapshots: list = field(default_factory=list)
    events: dict = field(default_factory=lambda: {"t1": [], "split": [], "merge": []})
    n_steps: int = 0
    n_rejected: int = 0
    rejections: list = field(default_factory=list)
    n_rhs: int = 0
    n_bdf_steps: int = 0
    reached_equilibrium: bool = False
    message: str = ""


def _start_bdf(dyn: Dynamics, y: np.ndarray, t: float, t_bound: float, dt: float,
               rtol: float, counter: list):
    """scipy BDF solver from ``(t, y)`` to ``t_bound`` on the current topology (same error
    norm as the RKC steps: ``rtol * (scale + |y|)``); ``counter[0]`` counts RHS calls."""
    from scipy.integrate import BDF

    def fun(_t, yy):
        counter[0] += 1
        return dyn.rhs(yy)

    with np.errstate(all="ignore"):
        return BDF(fun, t, np.array(y), t_bound, rtol=rtol * BDF_RTOL,
                   atol=rtol * BDF_ATOL * dyn.scale,
                   jac_sparsity=dyn.jacobian_sparsity(),
                   first_step=max(min(float(dt), t_bound - t), 1e-12))


def integrate(net: Network, params, model: str, *, t_end: float | None, t_max: float,
              eq_tol: float, snapshot_times=(), observe=None, snapshot=None,
              l_min: float | None = None, l_max: float | None = None,
              t1_length: float | None = None, remeshing: bool = True,
              progress=None) -> tuple[Network, RunLog]:
    """Integrate a film network in time.

    Parameters
    ----------
    net : Network
        Initial state.
    params : Params
    model : {"vf", "vfst", "st"}
    t_end : float or None
        Stop at this time; None: run until equilibrium (max point speed and max |dN/dt| below
        ``eq_tol``) or ``t_max``.
    t_max : float
        Hard time limit when running to equilibrium.
    eq_tol : float
        Equilibrium tolerance (d1/T_lambda for speeds, Gamma_eq d1/T_lambda for dN/dt).
    snapshot_times : sequence of float
        Times at which ``snapshot(t, net)`` is called (steps land on them exactly).
    observe : callable(t, dyn, X, N) -> tuple, optional
        History row recorder, called at t = 0 and after every accepted step.
    l_min, l_max : float, optional
        Remeshing bounds (default 0.5 h and 1.5 h, h = ``params.seg_length``).
    t1_length : float, optional
        A film joining two vertices with a single segment shorter than this undergoes a T1
        (default ``l_min``).
    remeshing : bool
        Switch remeshing (and T1s) off, e.g. for fixed-resolution oracles.
    progress : callable(t) or None
        Called after each accepted step (for a progress bar).

    Returns
    -------
    (Network, RunLog)
    """
    h = float(params.seg_length)
    l_min = 0.5 * h if l_min is None else float(l_min)
    l_max = 1.5 * h if l_max is None else float(l_max)
    t1_length = l_min if t1_length is None else float(t1_length)
    rtol = float(params.rtol)
    log = RunLog()
    stop = float(t_end) if t_end is not None else float(t_max)
    snaps = sorted(float(s) for s in snapshot_times if 0 <= float(s) <= stop)
    t = 0.0
    dt = None
    safety = 1.0
    if remeshing:
        net, ns, nm = remesh(net, l_min, l_max)
    dyn = Dynamics(net, params, model)
    y = dyn.pack(net)
    f0 = dyn.rhs(y)
    log.n_rhs += 1
    if observe is not None:
        X, N = dyn.unpack(y)
        log.t.append(t)
        log.rows.append(observe(t, dyn, X, N))
    while snaps and snaps[0] <= 0.0:
        snaps.pop(0)
        if snapshot is not None:
            log.snapshots.append(snapshot(0.0, net))
    n_total0 = float(np.sum(y[dyn.coord:]))
    since = 0
    rho_base, rho_step = None, 0
    bdf, want_bdf, bdf_banned, counter = None, False, False, [0]
    bdf_t0 = rkc_rate = 0.0
    bdf_rhs0 = bdf_step0 = 0
    while True:
        if log.n_rhs > MAX_RHS:
            raise SimulationError(
                f"too stiff for the stepper: {log.n_rhs} right-hand-side evaluations by t = "
                f"{t:.4g} (a default run needs ~8e3, mu_hat = 1e-4 ~7e5); the parameters are "
                f"far outside the range it is built for (e.g. mu_hat << 1e-3, E_hat or Dm_hat "
                f">> 1e3)", t=t, quantity="rhs evaluations", value=float(log.n_rhs))
        # ---- equilibrium / stop checks
        if t_end is None:
            sp, dn = dyn.max_rates(y, f0)
            if sp < eq_tol and dn < eq_tol:
                log.reached_equilibrium = True
                log.message = (f"equilibrium reached (max point speed {sp:.2e} and max "
                               f"|dN/dt| {dn:.2e} < eq_tol = {eq_tol:g})")
                break
        if t >= stop * (1 - 1e-14):
            log.message = "reached t_end" if t_end is not None else (
                f"stopped at t_max = {t_max:g} before equilibrium")
            break
        target = min(stop, snaps[0]) if snaps else stop
        if bdf is None and want_bdf and target > t:
            c0 = counter[0]
            bdf_t0, bdf_rhs0, bdf_step0 = t, log.n_rhs, log.n_steps
            bdf = _start_bdf(dyn, y, t, target, dt, rtol, counter)
            log.n_rhs += counter[0] - c0
        if bdf is not None:
            n_before = counter[0]
            try:
                with np.errstate(all="ignore"):  # a failed trial is handled below
                    bdf.step()
                failed = bdf.status == "failed" or not np.all(np.isfinite(bdf.y))
            except (RuntimeError, ValueError, ArithmeticError, np.linalg.LinAlgError):
                # e.g. SuperLU "Factor is exactly singular" on a nearly singular Newton
                # matrix (seen at mu_hat = 0.0625, E_hat = 1.59): treat as a failed step
                failed = True
            log.n_rhs += counter[0] - n_before
            if failed:
                # back to RKC from the last accepted state
                log.n_rejected += 1
                log.rejections.append((t, bdf.step_size, 0, np.inf, log.n_steps - since))
                dt = 0.5 * float(bdf.step_size or dt)
                bdf, want_bdf = None, False
                continue
            last = bdf.status == "finished"
            dt_step = bdf.t - t
            t = target if last else float(bdf.t)
            y = np.array(bdf.y)
            # The Newton iterations with a finite-difference Jacobian conserve the molecules
            # only to ~1e-9 over a long BDF phase: project the reported state back onto the
            # conserved total (a relative change far below the BDF tolerance).
            n_now = float(np.sum(y[dyn.coord:]))
            if n_now > 0:
                y[dyn.coord:] *= n_total0 / n_now
            f0 = dyn.rhs(y)
            log.n_rhs += 1
            log.n_steps += 1
            log.n_bdf_steps += 1
            dt = max(float(bdf.step_size or dt_step), dt_step)
            if last:  # the next interval (after a snapshot) needs a new solver
                bdf = None
            else:
                k, calls = log.n_steps - bdf_step0, log.n_rhs - bdf_rhs0
                if k >= 8 and (calls > BDF_COST * rkc_rate * (t - bdf_t0)
                               or calls > BDF_CALLS * k) or k >= BDF_MAX_STEPS:
                    bdf, want_bdf, bdf_banned = None, False, True
        else:
            if rho_base is None or log.n_steps - rho_step >= 10:
                rho_base, rho_step = dyn.spectral_radius_bound(y), log.n_steps
            rho = safety * RHO_FACTOR * rho_base + 1e-12
            if dt is None:
                nrm = np.sqrt(np.mean((f0 / (rtol * dyn.scale)) ** 2)) + 1e-300
                dt = min(0.1 / nrm, 1.0, stop)
                dt = max(dt, 1e-12)
            dt_step = min(dt, target - t)
            last = dt_step >= target - t
            s = stages_for(dt_step, rho)
            if s > MAX_STAGES:
                s = MAX_STAGES
                dt_step = 0.999 * stability_limit(s) / rho
                last = False
            with np.errstate(all="ignore"):  # a blown-up trial step is rejected below
                y1 = rkc_step(dyn.rhs, y, f0, dt_step, s)
                log.n_rhs += s
                if not np.all(np.isfinite(y1)):
                    err = np.inf
                else:
                    f1 = dyn.rhs(y1)
                    log.n_rhs += 1
                    est = 0.8 * (y - y1) + 0.4 * dt_step * (f0 + f1)
                    tol = rtol * (dyn.scale + np.maximum(np.abs(y), np.abs(y1)))
                    err = float(np.sqrt(np.mean((est / tol) ** 2)))
                    if not np.isfinite(err):
                        err = np.inf
            if not err <= 1.0:
                log.n_rejected += 1
                log.rejections.append((t, dt_step, s, err, log.n_steps - since))
                if not np.isfinite(err):
                    safety *= INF_BUMP
                    dt = 0.25 * dt_step
                else:
                    dt = dt_step * max(0.1, 0.8 * err ** (-1.0 / 3.0))
                    if err > 50.0:  # far beyond a truncation error: the stages were too few
                        safety = min(safety * SAFETY_BUMP, 64.0)
                if dt < 1e-14 * max(1.0, t):
                    raise SimulationError("time step underflow", t=t, quantity="dt", value=dt)
                continue
            # ---- accept
            t = target if last else t + dt_step
            y, f0 = y1, f1
            log.n_steps += 1
            safety = max(1.0, safety * SAFETY_DECAY)
            fac = min(10.0, max(0.2, 0.8 * err ** (-1.0 / 3.0))) if err > 0 else 10.0
            if not last or dt_step >= dt:
                dt = dt_step * fac
            if BDF_STAGES is not None and s >= BDF_STAGES and not bdf_banned:
                want_bdf, rkc_rate = True, (s + 1) / dt_step
        check_state(t, y, dyn)
        sp = float(np.max(np.abs(f0[:dyn.coord]))) if dyn.coord else 0.0
        if not sp < 1e8:
            raise SimulationError("runaway speed", t=t, quantity="max |dy/dt|", value=sp)
        X, N = dyn.unpack(y)
        if observe is not None:
            log.t.append(t)
            log.rows.append(observe(t, dyn, X, N))
        if progress is not None:
            progress(t)
        if snaps and t >= snaps[0] * (1 - 1e-14):
            snaps.pop(0)
            if snapshot is not None:
                log.snapshots.append(snapshot(t, dyn.net.with_state(X, N)))
        # ---- topology changes between steps
        if remeshing and dyn.needs_topology_change(X, l_min, l_max, t1_length):
            cur = dyn.net.with_state(X, N)
            changed = False
            i = find_t1(cur, t1_length)
            if i is not None:  # one T1 per step; the new film starts at 1.5 x the threshold
                cur = apply_t1(cur, i, new_length=1.5 * t1_length)
                log.events["t1"].append(t)
                changed = True
            if changed or needs_remesh(cur, l_min, l_max):
                cur, ns, nm = remesh(cur, l_min, l_max)
                log.events["split"].extend([t] * ns)
                log.events["merge"].extend([t] * nm)
                changed = True
            if changed:
                bdf, want_bdf, bdf_banned = None, False, False
                rho_base = None
                since = log.n_steps
                dt *= AFTER_REMESH
                dyn = Dynamics(cur, params, model)
                y = dyn.pack(cur)
                f0 = dyn.rhs(y)
                log.n_rhs += 1
                n_now = float(np.sum(y[dyn.coord:]))
                if abs(n_now - n_total0) > 1e-9 * n_total0:
                    raise SimulationError("molecules not conserved by remeshing", t=t,
                                          quantity="N_total", value=n_now)
    X, N = dyn.unpack(y)
    return dyn.net.with_state(X, N), log
