"""Oracles 8 (convergence) and 9 (the paper's qualitative results) of issue 2.

Runs at h = 0.04 (twice the default segment length) to keep the suite fast; the figures at the
default resolution are in docs/simulator.md (and benchmarks/bench_simulator.py)."""

import numpy as np
import pytest

import simulator as sim

COARSE = dict(seg_length=0.04, rtol=1e-4)


def t80(model, **kw):
    return sim.simulate(model, sim.Params(**{**COARSE, **kw})).time_to_fraction(0.8)


@pytest.mark.slow
@pytest.mark.parametrize("model", ["vf", "vfst"])
def test_halving_segment_length_and_tolerance_changes_t80_by_less_than_0p2_percent(model):
    a = sim.simulate(model, sim.Params(seg_length=0.04, rtol=2e-4)).time_to_fraction(0.8)
    b = sim.simulate(model, sim.Params(seg_length=0.02, rtol=1e-4)).time_to_fraction(0.8)
    assert abs(b / a - 1) < 2e-3, (a, b)


def test_t80_grows_about_linearly_with_mu_and_grows_with_E():
    mus = np.array([0.1, 0.4, 0.7, 1.0])
    tm = np.array([t80("vfst", E_hat=1.0, mu_hat=m) for m in mus])
    assert np.all(np.diff(tm) > 0)
    fit = np.polyfit(mus, tm, 1)
    resid = tm - np.polyval(fit, mus)
    assert np.max(np.abs(resid)) < 0.05 * (tm[-1] - tm[0])  # about linear
    Es = [0.1, 1.0, 2.0]
    te = [t80("vfst", E_hat=E, mu_hat=1.0) for E in Es]
    assert np.all(np.diff(te) > 0)


def test_vf_faster_than_st_and_vfst_slower_than_both():
    t_vf, t_st, t_vfst = (t80(m, E_hat=1.0, mu_hat=1.0) for m in ("vf", "st", "vfst"))
    assert t_vf < t_st < t_vfst


def test_vertex_drag_and_transfer_switches_change_t80_measurably_but_boundedly():
    base = t80("vfst")
    for kw in (dict(vertex_drag="sum"), dict(vertex_drag="half"), dict(transfer="cyclic")):
        t = t80("vfst", **kw)
        assert 1e-4 < abs(t / base - 1) < 1.0, (kw, t, base)
