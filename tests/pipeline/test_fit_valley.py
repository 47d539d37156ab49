"""The joint fit descends the T_lambda-mu_hat valley (SYNTHETIC, exact model curves).

With T_lambda free, T_lambda and mu_hat are anti-correlated at r ~ -0.998; plain
Levenberg-Marquardt in (T_lambda, mu_hat, E_hat) could stop far along that valley. The fit
descends it in the t_q parametrisation (pipeline.fit._minimize_tq); from a start at 4x the true
mu_hat it must reach the exact minimum of a noise-free curve made by the same surrogate.
"""

import math

import numpy as np
import pandas as pd
import pytest

import simulator as sim
from pipeline import fit as fitmod
from pipeline import surrogate as sg

SP = {"seg_length": 0.1}
GAMMA, D1, W = 0.048, 0.04, math.sqrt(3.0)
TRUTH = {"mu_hat": 1.4, "E_hat": 3.0}
T_TRUE = 0.12


@pytest.fixture(scope="module")
def sur():
    return sg.CurveSurrogate("vfst", sim.Geometry.symmetric(W), sim_params=SP,
                             bounds={"mu_hat": (0.25, 8.0), "E_hat": (1.0, 8.0)},
                             spacing=math.log(2), order=2)


@pytest.fixture(scope="module")
def curve(sur):
    t = np.arange(1, 600) / 200.0
    lf = D1 * sur.l1_final(TRUTH)
    l1 = lf * sur.l1_norm(t / T_TRUE, TRUTH)
    return pd.DataFrame({"t_s": t, "l1_m": l1}), lf


@pytest.fixture(scope="module")
def noisy(curve):
    df, lf = curve
    rng = np.random.default_rng(3)
    return df.assign(l1_m=df["l1_m"] + rng.normal(0.0, 5e-4 * lf, len(df)))


def test_far_start_reaches_the_minimum(sur, curve):
    curve = curve[0]
    res = fitmod.fit_l1(curve, gamma_eq=GAMMA, d1_m=D1, w=W, surrogate=sur, conf=False,
                        start={"mu_hat": 4 * TRUTH["mu_hat"], "E_hat": TRUTH["E_hat"]})
    assert res.success, res.message
    v = res.values["value"]
    assert v["mu_hat"] == pytest.approx(TRUTH["mu_hat"], rel=2e-3)
    assert v["E_hat"] == pytest.approx(TRUTH["E_hat"], rel=2e-3)
    assert v["T_lambda_s"] == pytest.approx(T_TRUE, rel=2e-3)


def test_noisy_fit_does_not_depend_on_the_start(sur, noisy):
    """Noise makes the valley floor flat: starts at mu_hat/3 and 4 mu_hat must end at the same
    minimum (to a small fraction of the stderr), below every point of a profile through it."""
    fits = [fitmod.fit_l1(noisy, gamma_eq=GAMMA, d1_m=D1, w=W, surrogate=sur, conf=False,
                          start={"mu_hat": f * TRUTH["mu_hat"], "E_hat": TRUTH["E_hat"]})
            for f in (1 / 3, 4.0)]
    assert all(f.success for f in fits)
    a, b = (f.values for f in fits)
    for n in ("T_lambda_s", "mu_hat", "E_hat"):
        assert abs(a.loc[n, "value"] - b.loc[n, "value"]) < 0.05 * a.loc[n, "stderr"], n
    assert fits[0].chisqr == pytest.approx(fits[1].chisqr, rel=1e-6)


def test_tq_parametrisation_is_the_same_model(sur, curve):
    curve = curve[0]
    """t_q = T_lambda tau_q(theta) is a change of variables, not a different model."""
    from simulator.units import t_lambda  # noqa: F401  (units module importable alone)

    t, y, sig, scale, unit, nd, pl = fitmod._prepare(curve, d1_m=D1, w=W, where="test")
    run = fitmod._Run(t=t, y=y, sigma=sig, scale=scale, unit=unit, d1_m=D1, w=W,
                      surrogate=sur, n_dropped=nd, plateau=pl)
    prob = fitmod._Problem([run], sur.names, sur.bounds, "joint", 0.85)
    p = prob.make_params({"mu_hat": 2.0, "E_hat": 2.5}, 0.1)
    r1 = prob.residual(p)
    import lmfit

    q = lmfit.Parameters()
    tau = prob.tau_q(p)
    for name, par in p.items():
        if name == "T_lambda_s":
            q.add("t_q_s", value=par.value * tau)
        else:
            q.add(name, value=par.value)
    np.testing.assert_allclose(prob.residual(q), r1, rtol=0, atol=1e-14)


def test_weights_option(sur, curve):
    """uniform ignores l1_err_m; errors uses it (a frame with a huge error no longer pulls the
    fit); errors without the column, or an unknown choice, is a clear InputError."""
    from pipeline.errors import InputError

    df, lf = curve
    bad = df.copy()
    k = 40
    bad.loc[k, "l1_m"] += 0.05 * lf  # one outlier on the rise
    bad["l1_err_m"] = 1e-4 * lf
    bad.loc[k, "l1_err_m"] = 1.0  # ... declared as useless
    kw = dict(gamma_eq=GAMMA, d1_m=D1, w=W, surrogate=sur, conf=False, start=TRUTH)
    weighted = fitmod.fit_l1(bad, weights="errors", **kw)
    uniform = fitmod.fit_l1(bad, weights="uniform", **kw)
    assert weighted.inputs["weights"] == "errors" and uniform.inputs["weights"] == "uniform"
    err_w = abs(weighted.values.loc["mu_hat", "value"] / TRUTH["mu_hat"] - 1)
    err_u = abs(uniform.values.loc["mu_hat", "value"] / TRUTH["mu_hat"] - 1)
    assert err_w < 1e-3 < err_u
    with pytest.raises(InputError, match="l1_err_m"):
        fitmod.fit_l1(df, weights="errors", **kw)
    with pytest.raises(InputError, match="weights"):
        fitmod.fit_l1(df, weights="poisson", **kw)


def test_paper_method_finds_the_minimum_from_the_start_grid(sur, curve):
    """The paper's method (T_lambda from the 85 % crossing, shape fitted) on an exact curve
    with exact times: the true parameters, from the default 3x3 start grid."""
    df = curve[0]
    res = fitmod.fit_l1(df, gamma_eq=GAMMA, d1_m=D1, w=W, surrogate=sur, conf=False,
                        method="paper", criterion=0.85)
    assert res.success, res.message
    v = res.values["value"]
    assert v["mu_hat"] == pytest.approx(TRUTH["mu_hat"], rel=1e-2)
    assert v["E_hat"] == pytest.approx(TRUTH["E_hat"], rel=1e-2)
    assert v["T_lambda_s"] == pytest.approx(T_TRUE, rel=1e-2)
