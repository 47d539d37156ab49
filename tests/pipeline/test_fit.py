"""Fits of simulated data with known truth (labelled synthetic), uncertainty propagation,
failure reporting, the global fit."""

import math

import numpy as np
import pandas as pd
import pytest

import simulator as sim
from pipeline import surrogate as sg
from pipeline.errors import InputError
from pipeline.fit import fit_global, fit_l1
from simulator import units
from simulator.result import SimResult

GAMMA, D1 = 0.038, 0.04


def synthetic_ds(E_hat, T, w, *, noise=0.0, fps=250.0, t_end=1.0, t0=0.0, seed=0):
    """SYNTHETIC: DS simulation in seconds (T_lambda = T s), l1 in metres, Gaussian noise."""
    r = sim.simulate("ds", sim.Params(E_hat=E_hat), sim.Geometry.symmetric(w))
    t = np.arange(0.0, t_end, 1.0 / fps)
    l1 = D1 * np.interp(np.maximum(t - t0, 0) / T, r.t, r.l1)
    rng = np.random.default_rng(seed)
    l1 = l1 + rng.normal(0.0, noise * D1 * r.l1_final, t.size)
    return pd.DataFrame({"t_s": t, "l1_m": l1})


def test_joint_recovers_noise_free_truth():
    df = synthetic_ds(0.7, 0.05, 1.8)
    res = fit_l1(df, gamma_eq=GAMMA, d1_m=D1, w=1.8, model="ds", conf=False)
    assert res.success
    assert res.values.loc["E_hat", "value"] == pytest.approx(0.7, rel=2e-3)
    assert res.values.loc["T_lambda_s", "value"] == pytest.approx(0.05, rel=2e-3)
    assert abs(res.values.loc["t0_s", "value"]) < 2e-4
    # the T1 offset (truth 0) is judged against the 4 ms frame interval, not its own ~0 value
    t0 = res.values.loc["t0_s"]
    assert t0["stderr"] < 0.05 * 4e-3 < t0["rel_stderr"] and t0["determination"] == "good"
    # derived through simulator.units
    assert res.derived.loc["E", "value"] == pytest.approx(0.7 * GAMMA, rel=2e-3)
    assert res.derived.loc["mu_star_DS", "value"] == pytest.approx(
        units.ds_mu_star_from_time_scale(0.05, GAMMA), rel=2e-3)
    assert res.redchi < 1e-8


def test_noisy_fit_region_covers_truth_and_says_how_well():
    df = synthetic_ds(0.7, 0.05, 1.8, noise=0.005, seed=3)
    res = fit_l1(df, gamma_eq=GAMMA, d1_m=D1, w=1.8, model="ds", region_n=9)
    assert res.success
    lo, hi = res.region.extent(0.997)["E_hat"]
    assert lo <= 0.7 <= hi
    T, sT = res.values.loc["T_lambda_s", ["value", "stderr"]]
    assert abs(T - 0.05) < 4 * sT
    assert res.notes and any("E_hat" in n for n in res.notes)
    js = res.to_params_json()
    for k in ("T_lambda_s", "lambda", "mu_hat", "E_hat", "mu", "E"):
        assert set(js[k]) == {"value", "stderr"}
    assert js["mu_hat"]["value"] is None  # DS has no mu_hat: said, not invented
    assert js["model"] == "ds" and js["method"] == "joint" and "versions" in js
    assert "correlations" in js and js["redchi"] > 0


def test_paper_method_uses_criterion_and_fixed_t0():
    df = synthetic_ds(0.7, 0.05, 1.8)
    res = fit_l1(df, gamma_eq=GAMMA, d1_m=D1, w=1.8, model="ds", method="paper",
                 criterion=0.99, conf=False)
    assert res.success and res.method == "paper"
    assert "t0_s" not in res.values.index
    assert not res.values.loc["T_lambda_s", "vary"]
    # noise-free: the criterion gives the truth to the interpolation of a 250 fps record
    assert res.values.loc["T_lambda_s", "value"] == pytest.approx(0.05, rel=0.03)
    assert res.values.loc["E_hat", "value"] == pytest.approx(0.7, rel=0.03)


def test_joint_beats_paper_on_noisy_data():
    err = {"joint": [], "paper": []}
    for seed in range(3):
        df = synthetic_ds(0.7, 0.05, 1.8, noise=0.005, seed=seed)
        for m in err:
            r = fit_l1(df, gamma_eq=GAMMA, d1_m=D1, w=1.8, model="ds", method=m,
                       conf=False)
            err[m].append(abs(r.values.loc["T_lambda_s", "value"] / 0.05 - 1))
    assert np.mean(err["joint"]) < np.mean(err["paper"])


def _fake2(model, params, geometry, **opts):
    # analytic 2-parameter family (oracle): time scale mu*sqrt(E), shape set by mu/E
    t = np.linspace(0, 80, 8001)
    a = 0.5 + 0.3 * math.tanh(math.log(params.mu_hat / params.E_hat))
    c = params.mu_hat * math.sqrt(params.E_hat)
    l0, lf = geometry.l0, geometry.l1_equilibrium_estimate()
    l1 = lf - (lf - l0) * (a * np.exp(-t / c) + (1 - a) * np.exp(-t / (0.3 * c)))
    return SimResult(model=model, params=params, geometry=geometry,
                     columns={"t": t, "l1": l1}, reached_equilibrium=True)


def test_two_parameter_fit_and_propagation_with_correlations():
    sg.clear_memory_cache()
    w = 1.8
    sur = sg.CurveSurrogate("vfst", sim.Geometry.symmetric(w), runner=_fake2)
    truth = {"mu_hat": 0.5, "E_hat": 1.5}
    T = 0.02
    t = np.arange(0, 0.6, 1 / 500)
    rng = np.random.default_rng(1)
    y = sur.l1_norm(t / T, truth) * 0.05 + rng.normal(0, 0.002 * 0.05, t.size)
    df = pd.DataFrame({"t_s": t, "l1_m": y})
    res = fit_l1(df, gamma_eq=GAMMA, d1_m=D1, w=w, model="vfst", surrogate=sur, region_n=7)
    assert res.success, res.message
    v = res.values
    for n in ("mu_hat", "E_hat"):
        assert abs(v.loc[n, "value"] - truth[n]) < 4 * v.loc[n, "stderr"]
    # propagation: mu = mu_hat * lambda with the covariance of (T, mu_hat)
    C = res.raw.covar
    names = list(res.raw.var_names)
    iT, im = names.index("T_lambda_s"), names.index("mu_hat")
    lam = units.lam_from_t_lambda(v.loc["T_lambda_s", "value"], D1, GAMMA)
    k = GAMMA / D1 ** 2
    mu_hat = v.loc["mu_hat", "value"]
    var_mu = (k * mu_hat) ** 2 * C[iT, iT] + lam ** 2 * C[im, im] + 2 * k * mu_hat * lam * C[iT, im]
    assert res.derived.loc["mu", "stderr"] == pytest.approx(math.sqrt(var_mu), rel=1e-4)
    assert res.derived.loc["lambda", "stderr"] == pytest.approx(k * math.sqrt(C[iT, iT]),
                                                                rel=1e-4)
    assert res.derived.loc["mu_paper_mPa_m_s", "value"] == pytest.approx(
        units.mu_paper_label(mu_hat, lam, D1), rel=1e-9)
    assert res.region is not None and res.region.prob.shape == (7, 7)
    assert "mu_hat:E_hat" in res.to_params_json()["correlations"]
    assert res.ci is not None and set(res.ci) == {"mu_hat", "E_hat"}


def test_failed_fit_is_a_result_not_a_crash():
    def runner(model, params, geometry, **opts):
        t = np.linspace(0, 1, 11)
        return SimResult(model=model, params=params, geometry=geometry,
                         columns={"t": t, "l1": 0.05 + 0.1 * t}, reached_equilibrium=False,
                         message="stopped at t_max before equilibrium")

    sur = sg.CurveSurrogate("ds", sim.Geometry.symmetric(1.8), runner=runner)
    df = synthetic_ds(0.7, 0.05, 1.8)
    res = fit_l1(df, gamma_eq=GAMMA, d1_m=D1, w=1.8, model="ds", surrogate=sur)
    assert not res.success
    assert "tried" in res.message and "equilibrium" in res.message
    assert len(res.values) == 0  # never presented as a result


def test_bad_options():
    df = synthetic_ds(0.7, 0.05, 1.8)
    for kw in ({"gamma_eq": 0.0}, {"gamma_eq": -1.0}):
        with pytest.raises(InputError, match="gamma_eq"):
            fit_l1(df, d1_m=D1, w=1.8, model="ds", **kw)
    with pytest.raises(InputError, match="d1"):
        fit_l1(df, gamma_eq=GAMMA, d1_m=0.0, w=1.8, model="ds")
    with pytest.raises(InputError, match="columns found"):
        fit_l1(df.rename(columns={"l1_m": "L"}), gamma_eq=GAMMA, w=1.8, model="ds")
    with pytest.raises(InputError, match="criterion"):
        fit_l1(df, gamma_eq=GAMMA, w=1.8, model="ds", criterion=1.5)
    with pytest.raises(InputError, match="model"):
        fit_l1(df, gamma_eq=GAMMA, w=1.8, model="xyz")


def test_global_fit_shares_parameters_and_narrows():
    E, T = 0.7, 0.05
    ws = (1.4, 2.2)
    tabs = [synthetic_ds(E, T, w, noise=0.005, seed=10 + i) for i, w in enumerate(ws)]
    g = fit_global(tabs, ws=ws, gamma_eq=GAMMA, d1_m=D1, model="ds", conf=False)
    assert g.success
    assert {"t0_s_0", "t0_s_1", "l1_final_m_0", "l1_final_m_1"} <= set(g.values.index)
    assert set(g.data["run"]) == {0, 1}
    singles = [fit_l1(tb, gamma_eq=GAMMA, d1_m=D1, w=w, model="ds", conf=False)
               for tb, w in zip(tabs, ws, strict=True)]
    sE = g.values.loc["E_hat", "stderr"]
    assert sE < min(s.values.loc["E_hat", "stderr"] for s in singles)
    assert abs(g.values.loc["E_hat", "value"] - E) < 4 * sE


def _fake_vf(model, params, geometry, **opts):
    # VF stand-in: one fixed shape (single exponential), no shape parameter
    t = np.linspace(0, 60, 6001)
    l0, lf = geometry.l0, geometry.l1_equilibrium_estimate()
    return SimResult(model=model, params=params, geometry=geometry,
                     columns={"t": t, "l1": lf - (lf - l0) * np.exp(-t)},
                     reached_equilibrium=True)


def test_model_without_shape_parameters_and_comparison_by_aic():
    sg.clear_memory_cache()
    w = 1.8
    geom = sim.Geometry.symmetric(w)
    s2 = sg.CurveSurrogate("vfst", geom, runner=_fake2)
    s0 = sg.CurveSurrogate("vf", geom, runner=_fake_vf)
    t = np.arange(0, 0.6, 1 / 500)
    rng = np.random.default_rng(2)
    y = s2.l1_norm(t / 0.02, {"mu_hat": 0.3, "E_hat": 2.0}) * 0.05
    df = pd.DataFrame({"t_s": t, "l1_m": y + rng.normal(0, 1e-4, t.size)})
    full = fit_l1(df, gamma_eq=GAMMA, w=w, model="vfst", surrogate=s2, conf=False)
    vf = fit_l1(df, gamma_eq=GAMMA, w=w, model="vf", surrogate=s0, conf=False)
    assert full.success and vf.success
    assert vf.nvarys == 3 and "mu_hat" not in vf.values.index
    assert vf.aic > full.aic + 10 and vf.bic > full.bic + 10  # the wrong model loses clearly
    paper = fit_l1(df, gamma_eq=GAMMA, w=w, model="vf", method="paper", criterion=0.9,
                   surrogate=s0, conf=False)
    assert paper.success and paper.nvarys == 0
    # T_lambda = t_0.9(data) / tau_0.9(curve), with tau_0.9 = ln((1 - y0) / 0.1) exactly
    y0 = geom.l0 / geom.l1_equilibrium_estimate()
    from simulator.timescale import crossing_time

    y_data = df["l1_m"].to_numpy() / paper.inputs["plateau"]["value"]  # paper: plateau-normalised
    t90 = crossing_time(t, y_data, 0.9)
    assert paper.values.loc["T_lambda_s", "value"] == pytest.approx(
        t90 / math.log((1 - y0) / 0.1), rel=1e-3)
    assert np.isfinite(paper.values.loc["T_lambda_s", "stderr"])


def test_region_extent_of_a_known_quadratic_profile():
    from scipy.stats import chi2

    from pipeline.fit import Region

    x = np.geomspace(0.2, 5.0, 41)
    sig = 0.3
    d = ((np.log(x) - np.log(1.1)) / sig) ** 2  # exact 1-D profile: 68.3 % at ln x0 +- sig
    reg = Region(names=("E_hat",), axes=(x,), chi2=d, dchi2=d, prob=chi2.cdf(d, 1),
                 best=(1.1,))
    lo, hi = reg.extent(0.6827)["E_hat"]
    assert lo == pytest.approx(1.1 * math.exp(-sig), rel=1e-3)
    assert hi == pytest.approx(1.1 * math.exp(sig), rel=1e-3)
    assert not any(reg.touches_edge(0.6827).values())
    assert reg.touches_edge(0.99999999)["E_hat"]  # that level reaches past the grid


def test_t0_window_zero_fixes_t0():
    df = synthetic_ds(0.7, 0.05, 1.8, noise=0.002, seed=4)
    r = fit_l1(df, gamma_eq=GAMMA, d1_m=D1, w=1.8, model="ds", conf=False, t0_window_s=0.0)
    assert r.success and not r.values.loc["t0_s", "vary"] and r.values.loc["t0_s", "value"] == 0
    assert r.nvarys == 3
    dt = 1 / 250
    r2 = fit_l1(df, gamma_eq=GAMMA, d1_m=D1, w=1.8, model="ds", conf=False)
    assert abs(r2.values.loc["t0_s", "value"]) <= 2 * dt + 1e-12  # default window: 2 frames
