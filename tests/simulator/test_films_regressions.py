"""Regressions found while fitting: cases that once broke the simulator."""

import math

import simulator as sim


def test_singular_newton_matrix_in_the_implicit_tail_falls_back_to_rkc():
    # mu_hat = 2**-4, E_hat = 2**(2/3) (a surrogate node of the paper-method fit): scipy's BDF
    # raised "Factor is exactly singular" from SuperLU; the step must count as failed instead.
    r = sim.simulate("vfst", sim.Params(mu_hat=0.0625, E_hat=2 ** (2 / 3)))
    assert r.reached_equilibrium
    assert abs(r.l1_final - (math.sqrt(3) - 1 / math.sqrt(3))) < 1e-4
