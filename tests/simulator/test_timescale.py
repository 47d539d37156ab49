"""Oracles for stage two: the p-criterion time scale (simulator.timescale)."""

import math

import numpy as np
import pytest

import simulator as sim
from simulator import timescale as ts
from simulator import units


def test_crossing_time_exact_on_linear_segments():
    t = np.array([0.0, 1.0, 2.0, 3.0])
    y = np.array([0.0, 0.5, 0.9, 1.0])
    # 0.7 is reached between t=1 (0.5) and t=2 (0.9): 1 + 0.2/0.4 = 1.5
    assert ts.crossing_time(t, y, 0.7) == pytest.approx(1.5, abs=1e-15)
    assert ts.crossing_time(t, y, 0.0) == 0.0
    with pytest.raises(ValueError, match="never reaches"):
        ts.crossing_time(t, y, 1.01)


def test_crossing_time_analytic_exponential():
    # y = 1 - exp(-t/T): the time to reach p is -T ln(1 - p)
    T = 0.37
    t = np.linspace(0, 10, 200001)
    y = 1 - np.exp(-t / T)
    for p in (0.5, 0.85, 0.99):
        assert ts.crossing_time(t, y, p) == pytest.approx(-T * math.log(1 - p), rel=1e-8)


def test_smooth_crossing_converges_at_third_order_on_sparse_samples():
    """y = 1 - exp(-t) sampled every h: the linear crossing's error falls as h^2, the smooth
    (PCHIP) crossing's as h^3 and is far smaller at the simulator's sparse steps (h ~ 0.3)."""
    errs = {False: [], True: []}
    hs = [0.4, 0.2, 0.1, 0.05]
    for h in hs:
        t = np.arange(0.0, 12.0, h) + 0.013  # (crossings not on a sample)
        y = 1 - np.exp(-t)
        for smooth in (False, True):
            errs[smooth].append(abs(ts.crossing_time(t, y, 0.85, smooth=smooth)
                                    - (-math.log(0.15))))
    order = {k: np.polyfit(np.log(hs), np.log(v), 1)[0] for k, v in errs.items()}
    assert 1.8 < order[False] < 2.2 and order[True] > 2.7
    assert errs[True][0] < 0.1 * errs[False][0]
    # the crossing is the first one, and the samples themselves are kept
    t = np.array([0.0, 1.0, 2.0, 3.0])
    assert ts.crossing_time(t, [0.0, 0.5, 0.9, 1.0], 0.5, smooth=True) == pytest.approx(1.0)


def test_time_to_fraction_at_default_tolerance_near_a_converged_run():
    """vf at w = 1 (48 recorded steps at the default rtol): t80 within 0.35 % and t99 within
    1.3 % of a run at rtol 1e-8 (with linear interpolation between the steps: +0.99 % and
    +2.06 %; H27's independent code measured the same)."""
    g = sim.Geometry.symmetric(1.0)
    r = sim.simulate("vf", sim.Params(), g)
    ref = sim.simulate("vf", sim.Params(rtol=1e-8), g)
    for p, tol in ((0.8, 3.5e-3), (0.99, 1.3e-2)):
        assert abs(r.time_to_fraction(p) / ref.time_to_fraction(p) - 1) < tol
    t, l1 = r.columns["t"], r.columns["l1"]
    lin = ts.crossing_time(t, l1, 0.8 * r.l1_final)
    assert lin / ref.time_to_fraction(0.8) - 1 > 8e-3  # (what the linear crossing gave)
    assert ts.sim_time_to_fraction(t, l1, 0.8) == r.time_to_fraction(0.8)


@pytest.mark.parametrize("p", [0.85, 0.99])
def test_t_lambda_recovers_known_scale_from_a_scaled_simulation(p):
    # An "experiment" that IS the simulation in seconds with T_lambda = 0.123 s (and a
    # different length unit): the criterion must return 0.123 s up to interpolation error.
    r = sim.simulate("ds", sim.Params(E_hat=0.5), sim.Geometry.symmetric(1.8))
    T_true = 0.123
    t_exp = np.linspace(0, r.t[-1] * T_true, 20001)
    l1_exp = 0.04 * np.interp(t_exp / T_true, r.t, r.l1)
    T = ts.t_lambda_from_criterion(t_exp, l1_exp, r.t, r.l1, p, l1_final_exp=0.04 * r.l1_final)
    assert T == pytest.approx(T_true, rel=2e-3)
    lam = ts.lambda_from_criterion(t_exp, l1_exp, r.t, r.l1, p, gamma_eq=0.038, d1_m=0.04,
                                   l1_final_exp=0.04 * r.l1_final)
    assert lam == pytest.approx(units.lam_from_t_lambda(T_true, 0.04, 0.038), rel=2e-3)


def test_t_lambda_respects_the_t1_offset():
    t = np.linspace(0, 5, 5001)
    y = 1 - np.exp(-t)
    T0 = ts.t_lambda_from_criterion(t, y, t, y, 0.9, l1_final_exp=1.0, l1_final_sim=1.0)
    assert T0 == pytest.approx(1.0, rel=1e-6)
    # same experiment, clock shifted by 0.7 s
    T1 = ts.t_lambda_from_criterion(t + 0.7, y, t, y, 0.9, l1_final_exp=1.0, l1_final_sim=1.0,
                                    t_T1_s=0.7)
    assert T1 == pytest.approx(1.0, rel=1e-6)


def test_plateau_flat_and_drifting():
    rng = np.random.default_rng(0)
    t = np.linspace(0, 10, 501)
    flat = 2.0 + rng.normal(0, 0.01, t.size)
    p = ts.plateau(t, flat)
    assert p.is_flat
    assert abs(p.value - 2.0) < 4 * p.stderr
    assert p.scatter == pytest.approx(0.01, rel=0.3)
    rising = 2.0 * (1 - np.exp(-t / 6.0))  # still rising at the end
    assert not ts.plateau(t, rising).is_flat


def test_bad_inputs_are_reported():
    with pytest.raises(ValueError, match="increase strictly"):
        ts.crossing_time([0, 1, 1], [0, 1, 2], 0.5)
    with pytest.raises(ValueError, match="criterion"):
        ts.sim_time_to_fraction([0, 1], [0, 1], 1.5)
    with pytest.raises(ValueError, match="finite"):
        ts.plateau([0, 1, 2], [1, np.nan, 1])
