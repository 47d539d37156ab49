"""VF+ST end to end on SYNTHETIC data (coarse discretisation and a small grid, to stay fast):
the fit recovers the generating time scale and the VF-only fit gives a larger lambda with a
much worse AIC, as in the paper (1 vs 0.74 Pa s for SDS)."""

import math

import numpy as np
import pandas as pd
import pytest

import simulator as sim
from pipeline import surrogate as sg
from pipeline.fit import fit_l1

SP = {"seg_length": 0.1}
GAMMA, D1, W = 0.038, 0.04, 1.8


@pytest.fixture(scope="module")
def data():
    truth = {"mu_hat": 0.5, "E_hat": 1.0}
    r = sim.simulate("vfst", sim.Params(**SP, **truth), sim.Geometry.symmetric(W))
    T = 0.03
    t = np.arange(0, 0.25, 1 / 500)
    rng = np.random.default_rng(7)
    l1 = D1 * np.interp(t / T, r.t, r.l1)
    noise = 0.002 * D1 * r.l1_final
    return T, truth, pd.DataFrame({"t_s": t, "l1_m": l1 + rng.normal(0, noise, t.size)})


def test_vfst_fit_recovers_truth_and_vf_gives_larger_lambda(data):
    T, truth, df = data
    bounds = {"mu_hat": (0.25, 2.0), "E_hat": (0.25, 2.0)}
    sur = sg.CurveSurrogate("vfst", sim.Geometry.symmetric(W), sim_params=SP, bounds=bounds,
                            spacing=math.log(2), order=2)  # bilinear: few nodes
    res = fit_l1(df, gamma_eq=GAMMA, d1_m=D1, w=W, model="vfst", surrogate=sur, conf=False,
                 start=truth)
    assert res.success, res.message
    lam_true = GAMMA * T / D1 ** 2
    lam, s_lam = res.derived.loc["lambda", ["value", "stderr"]]
    assert abs(lam - lam_true) < 4 * s_lam and abs(lam / lam_true - 1) < 0.15
    mu, s_mu = res.derived.loc["mu", ["value", "stderr"]]
    assert abs(mu - truth["mu_hat"] * lam_true) < 4 * s_mu
    vf = fit_l1(df, gamma_eq=GAMMA, d1_m=D1, w=W, model="vf", sim_params=SP, conf=False)
    assert vf.success
    assert vf.derived.loc["lambda", "value"] > 1.2 * lam
    assert vf.aic > res.aic + 10
