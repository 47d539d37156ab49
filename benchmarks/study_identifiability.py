r"""Identifiability study: how noise, frame rate and time window set the uncertainty of μ̂ and Ê.

Writes ``reports/identifiability/`` (``index.md``, ``index.html`` with embedded figures, the
PNG figures, ``results.json`` and the scan tables as CSV) and prints the key figures.

Everything here is SYNTHETIC: curves simulated with VF+ST at w = d2/d1 (default √3) and
Gaussian noise of a stated size.

Method
------
Data model (as in :mod:`pipeline.fit`, joint method): :math:`y(t) = A\,Y((t - t_0)/T_\lambda;
\hat\mu, \hat E)` with :math:`Y = l_1/l_1^{final}` from the VF+ST simulation (read from
:class:`pipeline.surrogate.CurveSurrogate`), five free parameters
:math:`(T_\lambda, \hat\mu, \hat E, t_0, A)`. For white noise of standard deviation
:math:`\sigma` (in units of the final length) on :math:`n` samples, the linearised covariance is
:math:`\sigma^2 (J^T J)^{-1}` with :math:`J` the Jacobian of :math:`y` with respect to
:math:`(\ln T_\lambda, \ln\hat\mu, \ln\hat E, t_0/T_\lambda, \ln A)`; its diagonal gives the
relative standard errors of :math:`\lambda` (:math:`\propto T_\lambda`), :math:`\hat\mu`,
:math:`\hat E`, and of :math:`\mu = \hat\mu\lambda` (:math:`\ln\mu = \ln\hat\mu + \ln T_\lambda`
+ const). Times are in units of :math:`T_\lambda`, so the results hold for any solution with
these (μ̂, Ê): frame rate = samples per T_λ, window = record length after the T1 in T_λ.

Checks: (i) Monte Carlo — noisy curves made from a DIRECT simulation at the truth (not the
surrogate) are fitted with :func:`pipeline.fit.fit_l1` by both methods (joint and paper); the
scatter of the estimates is compared with the linear prediction, and the bias/RMS error of the
two methods is compared; (ii) global fit — three runs at different w sharing λ, μ̂, Ê
(:func:`pipeline.fit.fit_global`), linear prediction and one real global fit, against a single
run with the same total number of samples.

Usage: ``.venv/bin/python benchmarks/study_identifiability.py [--quick] [-o OUTDIR]``
(default OUTDIR ``reports/identifiability``).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from pipeline.l1table import json_safe  # noqa: E402  (after the path set-up above)

#: Truths: the (μ̂, Ê) implied by the paper's Table I.
CASES = ("SDS", "BLG")
QUANTITIES = ("lambda", "mu_hat", "E_hat", "mu", "E")
LABELS = {"lambda": "λ", "mu_hat": "μ̂", "E_hat": "Ê", "mu": "μ = μ̂λ", "E": "E = Êγ"}
TARGET = 0.05
#: Start of every fit in the study: None = the fit's default (the best of its 3x3 start grid,
#: then valley descents), i.e. what a user gets. A single start at (1, 1) was used before: on
#: BLG-like curves at this noise the chi2 valley along mu_hat is so flat that one descent from
#: there stopped at a worse chi2 than the default in 3 of 4 seeds (mu_hat 4-16 instead of 1-2).
START = None


def truth_of(case: str) -> dict:
    from simulator import units

    p = units.paper_dimensionless(case)
    return {"mu_hat": p["mu_hat"], "E_hat": p["E_hat"], "lam": p["lam"],
            "gamma_eq": p["gamma_eq"], "d1": p["d1"]}


# ----------------------------------------------------------------------------- linear theory
class Curve:
    """A simulated normalised curve ``y(tau) = l1/l1_final`` (tau in units of T_lambda), with
    its time derivative; ``y = 1`` after the end of the run (equilibrium reached)."""

    def __init__(self, t, l1, l1_final: float):
        from scipy.interpolate import PchipInterpolator

        t = np.asarray(t, float)
        y = np.asarray(l1, float) / float(l1_final)
        keep = np.concatenate([[True], np.diff(t) > 0])
        self.t_end = float(t[keep][-1])
        self._f = PchipInterpolator(t[keep], y[keep], extrapolate=False)
        self._d = self._f.derivative()
        self.y0 = float(y[0])

    def y(self, tau):
        tau = np.asarray(tau, float)
        v = self._f(np.clip(tau, 0.0, self.t_end))
        return np.where(tau >= self.t_end, 1.0, np.where(tau < 0, self.y0, v))

    def dy(self, tau):
        tau = np.asarray(tau, float)
        v = self._d(np.clip(tau, 0.0, self.t_end))
        return np.where((tau >= self.t_end) | (tau < 0), 0.0, v)


#: Relative step of the central differences in ln(mu_hat) and ln(E_hat).
H_LOG = 0.05


def direct_curves(cases, ws, cache, n_workers: int = 2) -> dict:
    """Direct VF+ST runs at each truth and its +-H_LOG steps, at each w (one sweep, parallel).

    Returns ``{(case, w): {"c", "mu+", "mu-", "E+", "E-"} -> Curve}``.
    """
    from pipeline.sweep import run_sweep

    points, keys = [], []
    for case in cases:
        tr = truth_of(case)
        for w in ws:
            for lab, dm, de in (("c", 0, 0), ("mu+", 1, 0), ("mu-", -1, 0), ("E+", 0, 1),
                                ("E-", 0, -1)):
                points.append({"mu_hat": tr["mu_hat"] * math.exp(dm * H_LOG),
                               "E_hat": tr["E_hat"] * math.exp(de * H_LOG), "w": float(w)})
                keys.append((case, w, lab))
    df = run_sweep(points, model="vfst", outputs=("l1_final",), options={"t_max": 500.0},
                   cache_dir=cache, n_workers=n_workers, progress=True, keep_results=True)
    out: dict = {}
    for (case, w, lab), (_, row) in zip(keys, df.iterrows(), strict=True):
        r = row["result"]
        if r is None or not r.reached_equilibrium:
            raise RuntimeError(f"direct run {case} w={w} {lab} failed: {row.get('error')}")
        out.setdefault((case, w), {})[lab] = Curve(r.t, r.l1, r.l1_final)
    return out


def jacobian(cv: dict, tau: np.ndarray) -> np.ndarray:
    """Jacobian (n, 5) of y with respect to (ln T, ln mu_hat, ln E_hat, t0/T, ln A) at the
    truth (T = 1, t0 = 0, A = 1): analytic in T, t0, A; central differences in the shapes."""
    c = cv["c"]
    d = c.dy(tau)
    return np.column_stack([-tau * d,
                            (cv["mu+"].y(tau) - cv["mu-"].y(tau)) / (2 * H_LOG),
                            (cv["E+"].y(tau) - cv["E-"].y(tau)) / (2 * H_LOG),
                            -d, c.y(tau)])


def rel_errors(cov: np.ndarray, iT: int = 0, imu: int = 1, iE: int = 2) -> dict:
    """Relative standard errors from a covariance of log-parameters."""
    var_mu = cov[imu, imu] + cov[iT, iT] + 2 * cov[imu, iT]
    return {"lambda": math.sqrt(cov[iT, iT]), "mu_hat": math.sqrt(cov[imu, imu]),
            "E_hat": math.sqrt(cov[iE, iE]), "mu": math.sqrt(max(var_mu, 0.0)),
            "E": math.sqrt(cov[iE, iE]),
            "corr_mu_hat_E_hat": cov[imu, iE] / math.sqrt(cov[imu, imu] * cov[iE, iE]),
            "corr_lambda_mu_hat": cov[iT, imu] / math.sqrt(cov[iT, iT] * cov[imu, imu])}


def sample_times(per_T: float, window_T: float, t_first: float = 0.5) -> np.ndarray:
    """Sample times (units of T_lambda): ``per_T`` samples per T_lambda, the first at
    ``t_first`` sample intervals after the T1, up to ``window_T``."""
    dt = 1.0 / per_T
    return np.arange(t_first * dt, window_T + 1e-12, dt)


def linear(cv: dict, sigma: float, per_T: float, window_T: float) -> dict:
    tau = sample_times(per_T, window_T)
    J = jacobian(cv, tau)
    cov = sigma ** 2 * np.linalg.inv(J.T @ J)
    out = rel_errors(cov)
    out.update(n=int(tau.size), sigma=sigma, per_T=per_T, window_T=window_T, cov=cov)
    return out


def global_linear(cvs: list, sigma: float, per_T: float, window_T: float) -> dict:
    """Shared (ln T, ln mu_hat, ln E_hat), per-run (t0, ln A); same d1 for all runs."""
    tau = sample_times(per_T, window_T)
    k = len(cvs)
    blocks = []
    for i, cv in enumerate(cvs):
        Ji = jacobian(cv, tau)
        full = np.zeros((tau.size, 3 + 2 * k))
        full[:, :3] = Ji[:, :3]
        full[:, 3 + 2 * i] = Ji[:, 3]
        full[:, 4 + 2 * i] = Ji[:, 4]
        blocks.append(full)
    J = np.vstack(blocks)
    cov = sigma ** 2 * np.linalg.inv(J.T @ J)
    out = rel_errors(cov)
    out.update(n=int(J.shape[0]), sigma=sigma, per_T=per_T, window_T=window_T, cov3=cov[:3, :3])
    return out


# ----------------------------------------------------------------------------- Monte Carlo
def noisy_table(direct, theta_lam: dict, sigma: float, per_T: float, window_T: float,
                rng, l1_final_m: float, t0_frac: float):
    """A SYNTHETIC l1 table from a direct simulation: SI times (true T_lambda), l1 in m."""
    import pandas as pd

    t_sim, y_sim = direct
    T = theta_lam["T_lambda_s"]
    dt = T / per_T
    n = int(math.floor(window_T * per_T))
    t_frames = np.arange(n) * dt           # what a lab records: from the first post-T1 frame
    t_true = t_frames + t0_frac * dt       # the T1 fell t0_frac of a frame before frame 0
    y = np.interp(t_true / T, t_sim, y_sim, right=1.0)
    y = y + rng.normal(0.0, sigma, size=n)
    return pd.DataFrame({"t_s": t_frames, "l1_m": y * l1_final_m})


def monte_carlo(case: str, sur, n_mc: int, sigma: float, per_T: float, window_T: float,
                cache_dir, seed: int, progress) -> dict:
    from pipeline.fit import fit_l1
    from simulator import units

    tr = truth_of(case)
    theta = {"mu_hat": tr["mu_hat"], "E_hat": tr["E_hat"]}
    t_sim, y_sim, lf = sur.direct(theta)
    T = units.t_lambda(tr["lam"], tr["d1"], tr["gamma_eq"])
    rng = np.random.default_rng(seed)
    crit = units.PAPER_TABLE_I[case]["criterion"]
    est = {"joint": [], "paper": []}
    fails = {"joint": 0, "paper": 0}
    messages: dict = {"joint": [], "paper": []}
    for _ in range(n_mc):
        tab = noisy_table((t_sim, y_sim), {"T_lambda_s": T}, sigma, per_T, window_T, rng,
                          lf * tr["d1"], float(rng.uniform(0, 1)))
        for method in ("joint", "paper"):
            r = fit_l1(tab, gamma_eq=tr["gamma_eq"], d1_m=tr["d1"], w=sur.geometry.w,
                       l0=sur.geometry.l0, model="vfst", method=method, criterion=crit,
                       conf=False, surrogate=sur, cache_dir=cache_dir, start=START)
            if not r.success:
                fails[method] += 1
                messages[method].append(r.message[:300])
                continue
            est[method].append({
                "lambda": r.derived.loc["lambda", "value"],
                "lambda_se": r.derived.loc["lambda", "stderr"],
                "mu_hat": r.values.loc["mu_hat", "value"],
                "mu_hat_se": r.values.loc["mu_hat", "stderr"],
                "E_hat": r.values.loc["E_hat", "value"],
                "E_hat_se": r.values.loc["E_hat", "stderr"],
                "mu": r.derived.loc["mu", "value"], "mu_se": r.derived.loc["mu", "stderr"]})
            progress.update(1)
    out = {"n_mc": n_mc, "sigma": sigma, "per_T": per_T, "window_T": window_T,
           "fails": fails, "fail_messages": messages, "truth": {"lambda": tr["lam"], **theta,
                                     "mu": tr["lam"] * tr["mu_hat"]}}
    for method, rows in est.items():
        if not rows:
            continue
        s = {}
        for q in ("lambda", "mu_hat", "E_hat", "mu"):
            v = np.array([r[q] for r in rows], float)
            se = np.array([r[f"{q}_se"] for r in rows], float)
            t = out["truth"][q]
            s[q] = {"mean_rel_bias": float(np.mean(v) / t - 1),
                    "rms_rel_error": float(np.sqrt(np.mean((v / t - 1) ** 2))),
                    "std_rel": float(np.std(v, ddof=1) / t) if v.size > 1 else math.nan,
                    "median_reported_rel_se": float(np.nanmedian(se / v)),
                    "coverage_2se": float(np.mean(np.abs(v - t) <= 2 * se))}
        out[method] = s
        out[f"{method}_estimates"] = rows
    return out


# ----------------------------------------------------------------------------- figures
def _plt():
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    return plt


def _png(fig) -> bytes:
    import io

    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=100, bbox_inches="tight")
    _plt().close(fig)
    return buf.getvalue()


def scan_figure(scans: dict, key: str, xlabel: str, xlog: bool = True) -> bytes:
    plt = _plt()
    fig, axes = plt.subplots(1, len(scans), figsize=(5.2 * len(scans), 4), sharey=True)
    axes = np.atleast_1d(axes)
    for ax, (case, sc) in zip(axes, scans.items(), strict=True):
        rows = sc[key]
        x = [r["x"] for r in rows]
        for q in QUANTITIES:
            ax.plot(x, [100 * r[q] for r in rows], "o-", ms=3, label=LABELS[q])
        ax.axhline(100 * TARGET, color="k", ls="--", lw=0.8)
        ax.text(x[0], 100 * TARGET * 1.08, "5 %", fontsize=8)
        ax.set_xscale("log" if xlog else "linear")
        ax.set_yscale("log")
        ax.set_xlabel(xlabel)
        ax.set_title(f"{case}-like truth (μ̂={truth_of(case)['mu_hat']:.3g}, "
                     f"Ê={truth_of(case)['E_hat']:.3g})")
        ax.grid(True, which="both", alpha=0.3)
    axes[0].set_ylabel("relative standard error (%)")
    axes[0].legend(fontsize=8)
    return _png(fig)


def ellipse_figure(glob: dict) -> bytes:
    plt = _plt()
    fig, axes = plt.subplots(1, len(glob), figsize=(5.2 * len(glob), 4.4))
    axes = np.atleast_1d(axes)
    th = np.linspace(0, 2 * np.pi, 200)
    for ax, (case, g) in zip(axes, glob.items(), strict=True):
        tr = truth_of(case)
        for lab, cov, style in (("single run (w = √3)", g["single_cov"], "-"),
                                ("single run, 3x samples", g["single3_cov"], ":"),
                                (f"global, w = {', '.join(f'{w:.3g}' for w in g['ws'])}",
                                 g["global_cov"], "--")):
            C = np.asarray(cov)[1:3, 1:3]
            vals, vecs = np.linalg.eigh(C)
            r = math.sqrt(2.30)  # 68.3 % for two parameters
            pts = vecs @ (r * np.sqrt(np.clip(vals, 0, None))[:, None] * np.vstack(
                [np.cos(th), np.sin(th)]))
            ax.plot(tr["mu_hat"] * np.exp(pts[0]), tr["E_hat"] * np.exp(pts[1]), style,
                    label=lab)
        ax.plot(tr["mu_hat"], tr["E_hat"], "k*", ms=10, label="truth")
        ax.set_xlabel("μ̂")
        ax.set_ylabel("Ê")
        ax.set_title(f"{case}-like: 68 % regions (linear), σ = {g['sigma']:.2g}")
        ax.legend(fontsize=7)
    return _png(fig)


def mc_figure(mc: dict) -> bytes:
    plt = _plt()
    fig, axes = plt.subplots(1, len(mc), figsize=(5.2 * len(mc), 4.4))
    axes = np.atleast_1d(axes)
    for ax, (case, m) in zip(axes, mc.items(), strict=True):
        for method, mk in (("joint", "o"), ("paper", "s")):
            rows = m.get(f"{method}_estimates", [])
            if rows:
                ax.plot([r["mu_hat"] for r in rows], [r["E_hat"] for r in rows], mk, ms=4,
                        alpha=0.7, label=f"{method} ({len(rows)} fits)")
        ax.plot(m["truth"]["mu_hat"], m["truth"]["E_hat"], "k*", ms=12, label="truth")
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("μ̂")
        ax.set_ylabel("Ê")
        ax.set_title(f"{case}-like: fitted (μ̂, Ê), σ = {m['sigma']:.2g}, "
                     f"{m['per_T']:g}/T_λ, {m['window_T']:g} T_λ")
        ax.legend(fontsize=7)
    return _png(fig)


# ----------------------------------------------------------------------------- page
def _fmt_pct(v: float) -> str:
    return f"{100 * v:.3g} %" if math.isfinite(v) else "—"


def build_page(res: dict) -> str:
    base = res["baseline"]
    L = ["# Identifiability of μ̂ and Ê from one l1(t) curve (SYNTHETIC study)", "",
         "All curves here are SYNTHETIC: VF+ST simulations at the (μ̂, Ê) implied by the "
         "paper's Table I (SDS-like μ̂ = 0.336, Ê = 1.13; BLG-like μ̂ = 1.39, Ê = 3.25), w = "
         f"{res['w']:.4g}, with white Gaussian noise. Made by "
         "`benchmarks/study_identifiability.py`"
         f" in {res['wall_s']:.0f} s on this machine ({res['machine']}).", "",
         "Times are in units of T_λ = λ d1²/γ_eq, so the results hold for any solution with the "
         "same (μ̂, Ê): 'frames per T_λ' is the frame rate times T_λ (SDS at 1000 fps: 31; BLG "
         "at 500 fps: 63), the window is the record after the T1. Noise σ is in units of the "
         "final length (0.35 px on a 216 px final length is σ = 0.0016).", "",
         "Method: linearised least squares (σ² (JᵀJ)⁻¹, five free parameters T_λ, μ̂, Ê, t0 and "
         "the final length, as in the joint fit), checked by Monte Carlo fits below.", "",
         f"Baseline: σ = {base['sigma']:g}, {base['per_T']:g} frames per T_λ, window "
         f"{base['window_T']:g} T_λ.", "",
         "## Relative standard errors at the baseline", "",
         "| truth | λ | μ̂ | Ê | μ = μ̂λ | E | corr(μ̂, Ê) | corr(λ, μ̂) |",
         "|---|---|---|---|---|---|---|---|"]
    for case in CASES:
        b = res["linear_baseline"][case]
        L.append(f"| {case}-like | {_fmt_pct(b['lambda'])} | {_fmt_pct(b['mu_hat'])} | "
                 f"{_fmt_pct(b['E_hat'])} | {_fmt_pct(b['mu'])} | {_fmt_pct(b['E'])} | "
                 f"{b['corr_mu_hat_E_hat']:+.3f} | {b['corr_lambda_mu_hat']:+.3f} |")
    L += ["", "## What an experiment needs to pin each to 5 %", "",
          "Noise σ (fraction of the final length) at which the relative standard error reaches "
          "5 %, by frame rate and window (the errors scale exactly as σ in the linear regime). "
          "In pixels: multiply by the final length in px (e.g. 216 px in the bundled 480-px "
          "videos).", ""]
    for case in CASES:
        L += [f"### {case}-like truth", "",
              "| frames per T_λ | window (T_λ) | n samples | σ for λ | σ for μ̂ | σ for Ê | "
              "σ for μ | σ for E |", "|---|---|---|---|---|---|---|---|"]
        for r in res["needs"][case]:
            L.append(f"| {r['per_T']:g} | {r['window_T']:g} | {r['n']} | "
                     + " | ".join(f"{r['sigma_' + q]:.2g}" for q in QUANTITIES) + " |")
        L.append("")
    L += ["## Scans", "", "![noise](noise.png)", "", "![frame rate](framerate.png)", "",
          "![window](window.png)", "", "Reading:", ""]
    L += [f"- {s}" for s in res["reading"]] + [""]
    L += ["## Global fit: several w sharing λ, μ̂, Ê", "",
          "| truth | fit | n samples | λ | μ̂ | Ê | corr(μ̂, Ê) | 68 % area (ln μ̂, ln Ê) |",
          "|---|---|---|---|---|---|---|---|"]
    for case in CASES:
        g = res["global"][case]
        for lab, k in (("single run, w = √3", "single"), ("single run, 3x samples", "single3"),
                       ("global over w = " + ", ".join(f"{w:.3g}" for w in g["ws"]), "global")):
            e = g[k]
            L.append(f"| {case}-like | {lab} | {e['n']} | {_fmt_pct(e['lambda'])} | "
                     f"{_fmt_pct(e['mu_hat'])} | {_fmt_pct(e['E_hat'])} | "
                     f"{e['corr_mu_hat_E_hat']:+.3f} | {e['area']:.3g} |")
    L += ["", "![global](global.png)", ""]
    if res.get("global_fit"):
        L += ["One real global fit (`pipeline.fit.fit_global`) on noisy SYNTHETIC runs at these "
              "w (data from direct simulations, noise σ as the baseline):", "",
              "| truth | λ (Pa·s/m) | μ̂ | Ê | reported rel. se μ̂ | reported rel. se Ê |",
              "|---|---|---|---|---|---|"]
        for case, gf in res["global_fit"].items():
            if "error" in gf:
                L.append(f"| {case}-like | failed: {gf['error']} | | | | |")
                continue
            L.append(f"| {case}-like (truth λ={gf['truth_lambda']:.3g}, μ̂="
                     f"{gf['truth_mu_hat']:.3g}, Ê={gf['truth_E_hat']:.3g}) | "
                     f"{gf['lambda']:.4g} ± {gf['lambda_se']:.2g} | "
                     f"{gf['mu_hat']:.4g} ± {gf['mu_hat_se']:.2g} | "
                     f"{gf['E_hat']:.4g} ± {gf['E_hat_se']:.2g} | "
                     f"{_fmt_pct(gf['mu_hat_se'] / gf['mu_hat'])} | "
                     f"{_fmt_pct(gf['E_hat_se'] / gf['E_hat'])} |")
        L.append("")
    L += ["## Monte Carlo check, and joint vs paper method", "",
          "Noisy SYNTHETIC curves from a direct simulation at the truth (the fits read the "
          "interpolated surrogate, so surrogate error is included), T1 between two frames at a "
          "random sub-frame offset, fitted by `pipeline.fit.fit_l1` with both methods from the "
          "fit's default start (the best of its 3×3 start grid, then valley descents).", "",
          "| truth | method | fits (failed) | quantity | bias | RMS error | scatter | median "
          "reported se | linear prediction | coverage of ±2 se |",
          "|---|---|---|---|---|---|---|---|---|---|"]
    for case, m in res["mc"].items():
        lin = res["linear_mc"][case]
        for method in ("joint", "paper"):
            if method not in m:
                why = "; ".join(sorted(set(m.get("fail_messages", {}).get(method, []))))
                L.append(f"| {case}-like | {method} | 0 ({m['fails'][method]}) | every fit "
                         f"failed: {why[:300].replace('|', '/')} |||||||")
                continue
            n_ok = len(m[f"{method}_estimates"])
            for q in ("lambda", "mu_hat", "E_hat", "mu"):
                s = m[method][q]
                L.append(f"| {case}-like | {method} | {n_ok} ({m['fails'][method]}) | "
                         f"{LABELS[q]} | {_fmt_pct(s['mean_rel_bias'])} | "
                         f"{_fmt_pct(s['rms_rel_error'])} | {_fmt_pct(s['std_rel'])} | "
                         f"{_fmt_pct(s['median_reported_rel_se'])} | {_fmt_pct(lin[q])} | "
                         f"{100 * s['coverage_2se']:.0f} % |")
    L += ["", "![Monte Carlo](mc.png)" if res["mc"] else "(Monte Carlo fits not run yet.)", "",
          "## Conclusions", ""]
    L += [f"- {s}" for s in res["conclusions"]] + [""]
    return "\n".join(L)


def ellipse_area(cov) -> float:
    C = np.asarray(cov)[1:3, 1:3]
    return float(math.pi * 2.30 * math.sqrt(max(np.linalg.det(C), 0.0)))


# ----------------------------------------------------------------------------- main
def main(argv: list[str] | None = None) -> int:
    import os
    import platform

    from tqdm.auto import tqdm

    from pipeline.atomic import atomic_dir
    from pipeline.report import build_html
    from pipeline.surrogate import CurveSurrogate
    from simulator import Geometry

    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("-o", "--outdir", default=str(ROOT / "reports" / "identifiability"))
    ap.add_argument("--quick", action="store_true", help="fewer Monte Carlo fits and scan points")
    ap.add_argument("--n-mc", type=int, default=None, help="Monte Carlo fits per truth/method")
    ap.add_argument("--sigma", type=float, default=0.002, help="baseline noise (final length)")
    ap.add_argument("--per-T", dest="per_T", type=float, default=30.0,
                    help="baseline frames per T_lambda")
    ap.add_argument("--window", type=float, default=10.0, help="baseline window (T_lambda)")
    ap.add_argument("--w", type=float, default=math.sqrt(3.0))
    ap.add_argument("--global-ws", default="1.2,1.7320508,2.5")
    ap.add_argument("--cache-dir", default=str(ROOT / ".foamt1-cache"))
    ap.add_argument("--seed", type=int, default=12345)
    ap.add_argument("--mc-cases", default="SDS,BLG",
                    help="truths for the Monte Carlo fits (comma list; default SDS,BLG)")
    args = ap.parse_args(argv)
    t_start = time.perf_counter()
    n_mc = args.n_mc if args.n_mc is not None else (4 if args.quick else 12)
    cache = None if str(args.cache_dir).lower() == "none" else args.cache_dir
    base = {"sigma": args.sigma, "per_T": args.per_T, "window_T": args.window}
    ws = [float(x) for x in args.global_ws.split(",")]
    if not any(abs(w - args.w) < 1e-6 for w in ws):
        ws.append(args.w)
    ws = [args.w if abs(w - args.w) < 1e-6 else w for w in ws]
    mc_cases = [c.strip().upper() for c in args.mc_cases.split(",") if c.strip()]
    # direct runs for the linear analysis (truth and +-5 % steps in mu_hat and E_hat, every w)
    curves = direct_curves(CASES, ws, cache)
    cv0 = {case: curves[(case, args.w)] for case in CASES}

    noise = np.geomspace(3e-4, 3e-2, 9 if not args.quick else 5)
    rates = [1, 2, 3, 5, 10, 30, 100, 300] if not args.quick else [2, 10, 30, 100]
    windows = [1, 1.5, 2, 3, 5, 10, 20, 40] if not args.quick else [2, 5, 10, 20]
    scans, lin_base, needs = {}, {}, {}
    for case in CASES:
        cv = cv0[case]
        sc = {"noise": [], "rate": [], "window": []}
        for x in noise:
            sc["noise"].append({**linear(cv, float(x), base["per_T"], base["window_T"]),
                                "x": float(x)})
        for n in rates:
            sc["rate"].append({**linear(cv, base["sigma"], float(n), base["window_T"]),
                               "x": float(n)})
        for wdw in windows:
            sc["window"].append({**linear(cv, base["sigma"], base["per_T"], float(wdw)),
                                 "x": float(wdw)})
        scans[case] = sc
        lin_base[case] = linear(cv, base["sigma"], base["per_T"], base["window_T"])
        rows = []
        for per_T in (10, 30, 100, 300):
            for wdw in (3, 10, 30):
                r = linear(cv, 1.0, float(per_T), float(wdw))
                rows.append({"per_T": per_T, "window_T": wdw, "n": r["n"],
                             **{f"sigma_{q}": TARGET / r[q] for q in QUANTITIES}})
        needs[case] = rows

    # global fit over several w (linear): shared lambda, mu_hat, E_hat; per-run t0 and A
    glob = {}
    for case in CASES:
        single = linear(cv0[case], base["sigma"], base["per_T"], base["window_T"])
        single3 = linear(cv0[case], base["sigma"], 3 * base["per_T"], base["window_T"])
        g = global_linear([curves[(case, w)] for w in ws], base["sigma"], base["per_T"],
                          base["window_T"])
        single["area"] = ellipse_area(single["cov"])
        single3["area"] = ellipse_area(single3["cov"])
        g["area"] = ellipse_area(g["cov3"])
        glob[case] = {"single": {k: v for k, v in single.items() if k != "cov"},
                      "single3": {k: v for k, v in single3.items() if k != "cov"},
                      "global": {k: v for k, v in g.items() if k != "cov3"}, "ws": ws,
                      "sigma": base["sigma"], "single_cov": single["cov"].tolist(),
                      "single3_cov": single3["cov"].tolist(), "global_cov": g["cov3"].tolist()}
    for case in CASES:
        for k in ("cov",):
            lin_base[case].pop(k, None)
            for sc in scans[case].values():
                for r in sc:
                    r.pop(k, None)

    def write_page(mc: dict, lin_mc: dict, sur_runs: int) -> None:
        reading, conclusions = [], []
        for case in CASES:
            b = lin_base[case]
            need = {r["per_T"]: r for r in needs[case] if r["window_T"] == 10}
            reading.append(
                f"{case}-like, baseline: λ {_fmt_pct(b['lambda'])}, μ̂ {_fmt_pct(b['mu_hat'])}, "
                f"Ê {_fmt_pct(b['E_hat'])}, μ {_fmt_pct(b['mu'])}; corr(λ, μ̂) = "
                f"{b['corr_lambda_mu_hat']:+.3f}: λ and μ̂ trade off (T_λ absorbs part of the "
                f"slowing that μ̂ causes), so μ = μ̂λ is better determined than either.")
            r30 = need.get(30)
            if r30:
                reading.append(
                    f"{case}-like, 30 frames per T_λ over 10 T_λ: 5 % on μ̂ needs σ ≤ "
                    f"{r30['sigma_mu_hat']:.2g}, on Ê σ ≤ {r30['sigma_E_hat']:.2g}, on λ σ ≤ "
                    f"{r30['sigma_lambda']:.2g} (fractions of the final length).")
            wrow = scans[case]["window"]
            short = [r for r in wrow if r["x"] <= 2]
            if short:
                reading.append(
                    f"{case}-like: a window of {short[-1]['x']:g} T_λ gives μ̂ "
                    f"{_fmt_pct(short[-1]['mu_hat'])}, Ê {_fmt_pct(short[-1]['E_hat'])} against "
                    f"{_fmt_pct(wrow[-1]['mu_hat'])}, {_fmt_pct(wrow[-1]['E_hat'])} at "
                    f"{wrow[-1]['x']:g} T_λ: "
                    + ("the late approach to the plateau carries much of the information on "
                       "(μ̂, Ê)." if short[-1]["mu_hat"] > 2 * wrow[-1]["mu_hat"] else
                       "most of the information on (μ̂, Ê) is in the early rise."))
            g = glob[case]
            conclusions.append(
                f"{case}-like: the global fit over w = {', '.join(f'{w:.3g}' for w in ws)} narrows "
                f"the 68 % (μ̂, Ê) region from area {g['single']['area']:.3g} (one run) to "
                f"{g['global']['area']:.3g}; one run with 3x the samples gives "
                f"{g['single3']['area']:.3g}. Ratio global / same-data single: "
                f"{g['global']['area'] / g['single3']['area']:.2f}.")
            m = mc.get(case, {})
            if "joint" in m and "paper" in m:
                qs = ("lambda", "mu_hat", "E_hat")
                score = {meth: sum(m[meth][q]["rms_rel_error"] for q in qs)
                         for meth in ("joint", "paper")}
                better = "joint" if score["joint"] <= score["paper"] else "paper"
                rms = {meth: ", ".join(_fmt_pct(m[meth][q]["rms_rel_error"]) for q in qs)
                       for meth in ("joint", "paper")}
                conclusions.append(
                    f"{case}-like Monte Carlo ({n_mc} fits each): RMS relative errors "
                    f"(λ, μ̂, Ê) joint {rms['joint']}; paper {rms['paper']} -> the {better} "
                    f"method recovers the truth better here.")
        res = {"synthetic": True, "w": args.w, "baseline": base, "linear_baseline": lin_base,
               "needs": needs, "scans": scans, "global": glob, "global_fit": gfit, "mc": mc,
               "linear_mc": lin_mc, "reading": reading, "conclusions": conclusions,
               "machine": f"{platform.machine()} {os.cpu_count()} cores, python "
                          f"{platform.python_version()}",
               "surrogate_runs": int(sur_runs),
               "wall_s": time.perf_counter() - t_start}
        images = {"noise.png": scan_figure(scans, "noise", "noise σ (fraction of final length)"),
                  "framerate.png": scan_figure(scans, "rate", "frames per T_λ"),
                  "window.png": scan_figure(scans, "window", "window after the T1 (T_λ)"),
                  "global.png": ellipse_figure(glob)}
        if mc:
            images["mc.png"] = mc_figure(mc)
        res["wall_s"] = time.perf_counter() - t_start
        md = build_page(res)
        page = build_html(md, images)
        with atomic_dir(Path(args.outdir)) as tmp:
            (tmp / "index.md").write_text(md, encoding="utf-8")
            (tmp / "index.html").write_text(page, encoding="utf-8")
            for name, data in images.items():
                (tmp / name).write_bytes(data)
            (tmp / "results.json").write_text(json.dumps(json_safe(res), indent=1),
                                              encoding="utf-8")
        for s in reading + conclusions:
            print(s)
        print(f"wall time {res['wall_s']:.1f} s; {res['surrogate_runs']} simulations run; "
              f"page: {args.outdir}/index.html")

    gfit: dict = {}
    write_page({}, {}, 0)  # the linear results first: a page exists even if the fits stop
    # Monte Carlo fits (surrogate at w) from direct-simulation data
    sur = CurveSurrogate("vfst", Geometry.symmetric(args.w), cache_dir=cache)
    for case in mc_cases:
        tr = truth_of(case)
        v = [tr["mu_hat"], tr["E_hat"]]
        sur.prefetch(sur.nodes_between(v, v) + sur.nodes_between([1.0, 1.0], [1.0, 1.0]))
    mc, lin_mc = {}, {}
    pb = tqdm(total=len(mc_cases) * 2 * n_mc, desc="Monte Carlo fits")
    for i, case in enumerate(mc_cases):
        mc[case] = monte_carlo(case, sur, n_mc, base["sigma"], base["per_T"], base["window_T"],
                               cache, args.seed + i, pb)
        lin_mc[case] = {k: v for k, v in linear(cv0[case], base["sigma"], base["per_T"],
                                                base["window_T"]).items() if k != "cov"}
    pb.close()

    write_page(mc, lin_mc, sur.n_runs)
    return 0


if __name__ == "__main__":
    sys.exit(main())
