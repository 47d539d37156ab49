"""The interpolated curve surrogate against direct simulations (stated tolerances)."""

import math

import numpy as np
import pytest

import simulator as sim
from pipeline import surrogate as sg
from simulator.result import SimResult

G = sim.Geometry.symmetric(1.8)


def _fake_runner(shape):
    """A runner whose l1 is an analytic function of (mu_hat, E_hat): oracle for the 2-D path."""
    calls = []

    def runner(model, params, geometry, **opts):
        calls.append((params.mu_hat, params.E_hat))
        t = np.linspace(0, 60, 6001)
        l0, lf = geometry.l0, geometry.l1_equilibrium_estimate()
        l1 = lf - (lf - l0) * shape(t, params.mu_hat, params.E_hat)
        return SimResult(model=model, params=params, geometry=geometry,
                         columns={"t": t, "l1": l1}, reached_equilibrium=True, success=True)

    runner.calls = calls
    return runner


def _exact(t, mu, E):
    return np.exp(-t / (mu * math.sqrt(E)))


def _mixed(t, mu, E):
    a = 0.5 + 0.3 * math.tanh(math.log(mu / E))  # shape changes with mu/E
    return a * np.exp(-t / mu) + (1 - a) * np.exp(-t / (0.3 * mu))


def test_pure_time_rescaling_is_interpolated_exactly():
    # curves differ only by their time scale mu*sqrt(E): log t_q is linear in the logs and the
    # reduced curve is identical at every node, so cubic interpolation is exact.
    sg.clear_memory_cache()
    s = sg.CurveSurrogate("vfst", G, runner=_fake_runner(_exact))
    tau = np.linspace(0, 20, 400)
    for mu, E in [(0.3, 1.7), (2.2, 0.4), (0.07, 9.0)]:
        y_true = 1 - (1 - G.l0 / G.l1_equilibrium_estimate()) * _exact(tau, mu, E)
        assert np.max(np.abs(s.l1_norm(tau, {"mu_hat": mu, "E_hat": E}) - y_true)) < 2e-5


def test_shape_changing_family_within_stated_tolerance():
    sg.clear_memory_cache()
    runner = _fake_runner(_mixed)
    s = sg.CurveSurrogate("vfst", G, runner=runner)
    tau = np.linspace(0, 40, 800)
    y0 = G.l0 / G.l1_equilibrium_estimate()
    worst = 0.0
    for mu, E in [(0.33, 1.1), (1.4, 3.2), (0.8, 0.21)]:
        y_true = 1 - (1 - y0) * _mixed(tau, mu, E)
        worst = max(worst, np.max(np.abs(s.l1_norm(tau, {"mu_hat": mu, "E_hat": E}) - y_true)))
    assert worst < 1e-3  # the stated tolerance: 0.1 % of the final length
    # memory cache: a second surrogate of the same model/geometry/options runs nothing
    n = len(runner.calls)
    s2 = sg.CurveSurrogate("vfst", G, runner=runner)
    s2.l1_norm(tau, {"mu_hat": 0.33, "E_hat": 1.1})
    assert len(runner.calls) == n and s2.n_runs == 0


def test_ds_surrogate_matches_direct_runs_and_converges():
    sg.clear_memory_cache()
    fine = sg.CurveSurrogate("ds", G)                      # default spacing ln2/4
    coarse = sg.CurveSurrogate("ds", G, spacing=math.log(2) / 2)
    err_f, err_c = 0.0, 0.0
    for E in (0.3, 0.77, 2.9):
        t, y, _ = fine.direct({"E_hat": E})
        err_f = max(err_f, np.max(np.abs(fine.l1_norm(t, {"E_hat": E}) - y)))
        err_c = max(err_c, np.max(np.abs(coarse.l1_norm(t, {"E_hat": E}) - y)))
    assert err_f < 2e-4          # stated tolerance for DS at the default spacing
    assert err_c / err_f > 8     # cubic interpolation: halving the spacing gains > 8x
    # at a node, the surrogate is the simulation (up to the resampling of the history)
    t, y, _ = fine.direct({"E_hat": 1.0})
    assert np.max(np.abs(fine.l1_norm(t, {"E_hat": 1.0}) - y)) < 2e-5


def test_time_to_fraction_and_bounds():
    sg.clear_memory_cache()
    s = sg.CurveSurrogate("vfst", G, runner=_fake_runner(_exact))
    y0 = G.l0 / G.l1_equilibrium_estimate()
    # 1 - (1 - y0) exp(-tau/c) = p  ->  tau = c ln((1 - y0)/(1 - p))
    c = 0.5 * math.sqrt(2.0)
    assert s.time_to_fraction(0.99, {"mu_hat": 0.5, "E_hat": 2.0}) == pytest.approx(
        c * math.log((1 - y0) / 0.01), rel=1e-3)
    with pytest.raises(ValueError, match="outside the surrogate bounds"):
        s.l1_norm([1.0], {"mu_hat": 100.0, "E_hat": 1.0})
    with pytest.raises(ValueError, match="missing shape parameter"):
        s.l1_norm([1.0], {"mu_hat": 1.0})
    with pytest.raises(ValueError, match="fitted"):
        sg.CurveSurrogate("vfst", G, sim_params={"mu_hat": 1.0})


def test_unconverged_node_is_a_clear_error():
    def runner(model, params, geometry, **opts):
        t = np.linspace(0, 1, 11)
        return SimResult(model=model, params=params, geometry=geometry,
                         columns={"t": t, "l1": 0.05 + t}, reached_equilibrium=False,
                         message="stopped at t_max")

    s = sg.CurveSurrogate("ds", G, runner=runner)
    with pytest.raises(sg.SurrogateError, match="before equilibrium"):
        s.l1_norm([0.5], {"E_hat": 1.0})


def test_disk_cache_through_the_sweep_engine(tmp_path):
    sg.clear_memory_cache()
    s = sg.CurveSurrogate("ds", G, cache_dir=tmp_path)
    y1 = s.l1_norm([0.5, 1.0], {"E_hat": 0.6})
    assert s.n_runs > 0 and any(tmp_path.rglob("*.pkl"))
    sg.clear_memory_cache()
    s2 = sg.CurveSurrogate("ds", G, cache_dir=tmp_path)
    np.testing.assert_array_equal(s2.l1_norm([0.5, 1.0], {"E_hat": 0.6}), y1)
    assert s2.n_runs == 0  # every node read from disk
