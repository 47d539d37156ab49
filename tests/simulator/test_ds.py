"""Oracles for the reconstructed Durand & Stone model."""

import math

import numpy as np
import pytest

import simulator as sim


def test_ds_E0_relaxes_to_plateau():
    r = sim.simulate("ds", sim.Params(E_hat=0.0))
    assert r.reached_equilibrium
    assert abs(r.l1_final - (math.sqrt(3) - 1 / math.sqrt(3))) < 1e-5
    assert abs(r.columns["alpha_deg"][-1] - 60.0) < 1e-3


@pytest.mark.parametrize("E_hat", [0.3, 1.0])
def test_ds_equilibrium_is_force_balance_not_plateau(E_hat):
    g = sim.Geometry.symmetric(2.0)
    r = sim.simulate("ds", sim.Params(E_hat=E_hat), g)
    L = r.l1_final
    cos_a = (g.w - L) / math.hypot(g.w - L, 1)
    # 2 gamma_eq cos(alpha) = gamma_1 = 1 + E ln(L/L0) at the end
    assert abs(2 * cos_a - (1 + E_hat * math.log(L / g.l0))) < 1e-5
    assert r.columns["alpha_deg"][-1] < 59.0


def test_ds_early_growth_matches_linearisation():
    # dL/dt = L (2 cos a - gamma1) ~ L (2 cos a0 - 1) for t -> 0 (gamma1 = 1 at L0)
    g = sim.Geometry.symmetric(math.sqrt(3))
    r = sim.simulate("ds", sim.Params(E_hat=0.0), g, t_end=1e-3)
    a = (g.w - g.l0) / math.hypot(g.w - g.l0, 1)
    rate = 2 * a - 1
    assert np.isclose(r.l1_final, g.l0 * math.exp(rate * 1e-3), rtol=1e-6)
