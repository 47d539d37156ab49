"""Oracles 5 and 6 of issue 2 on one pinned film: the ST equation is linear diffusion with
D = E_hat/mu_hat (analytic cosine series), and a small VF perturbation decays at rate k^2."""

import math

import numpy as np
import pytest
from scipy.special import erf

import simulator as sim
from simulator.films import run
from simulator.network import Network

SIG, AMP, X0 = 0.08, 0.5, 0.5


def _gauss_cell_means(a, b):
    """Exact mean of 1 + AMP exp(-(x-X0)^2 / (2 SIG^2)) over [a, b]."""
    c = SIG * math.sqrt(math.pi / 2)
    s = math.sqrt(2) * SIG
    return 1 + AMP * c * (erf((b - X0) / s) - erf((a - X0) / s)) / (b - a)


def _cosine_coeffs(n_modes=200):
    x = np.linspace(0, 1, 20001)
    g0 = 1 + AMP * np.exp(-((x - X0) ** 2) / (2 * SIG**2))
    k = np.arange(n_modes)
    c = np.array([np.trapezoid(g0 * np.cos(j * np.pi * x), x) for j in k]) * 2
    c[0] /= 2
    return k, c


def _exact_cell_means(a, b, t, D, k, c):
    """Cell means over [a, b] of the no-flux diffusion solution sum c_k cos(k pi x) e^-Dk^2pi^2t."""
    decay = c * np.exp(-D * (k * np.pi) ** 2 * t)
    kk = k[1:, None] * np.pi
    integ = (np.sin(kk * b) - np.sin(kk * a)) / kk
    return decay[0] + (decay[1:, None] * integ).sum(axis=0) / (b - a)


def _diffusion_error(n, E_hat, mu_hat, t_end, k, c):
    x = np.linspace(0, 1, n + 1)
    pts = np.column_stack([x, np.zeros_like(x)])
    G = np.array([_gauss_cell_means(a, b) for a, b in zip(x[:-1], x[1:], strict=True)])
    net = Network.single_film(pts, Gamma=G)
    p = sim.Params(E_hat=E_hat, mu_hat=mu_hat, rtol=1e-8)
    out = run(net, p, "st", t_end=t_end, remeshing=False)
    xf = out.network.film_xy(0)[:, 0]
    assert np.all(np.abs(out.network.film_xy(0)[:, 1]) == 0)  # stays straight
    Gnum = out.network.Gamma(0)
    Gex = _exact_cell_means(xf[:-1], xf[1:], t_end, E_hat / mu_hat, k, c)
    N = out.network.N[0]
    assert abs(N.sum() - net.N[0].sum()) < 1e-13 * net.N[0].sum()
    return float(np.max(np.abs(Gnum - Gex))), float(np.max(Gnum) - 1)


@pytest.mark.parametrize("E_hat, mu_hat", [(1.0, 1.0), (0.5, 2.0)])
def test_st_on_a_straight_film_is_linear_diffusion_with_D_E_over_mu(E_hat, mu_hat):
    k, c = _cosine_coeffs()
    D = E_hat / mu_hat
    t_end = 0.004 / D
    errs = [_diffusion_error(n, E_hat, mu_hat, t_end, k, c)[0] for n in (20, 40, 80)]
    orders = np.log2(np.array(errs[:-1]) / np.array(errs[1:]))
    assert errs[-1] < 2e-3
    assert np.all(orders > 1.7), (errs, orders)  # second order in the segment length
    # and the peak has really decayed (the test is not trivially about a static profile)
    _, peak = _diffusion_error(40, E_hat, mu_hat, t_end, k, c)
    assert peak < 0.8 * AMP


@pytest.mark.parametrize("mode", [1, 2])
def test_vf_small_sinusoid_decays_at_rate_k_squared(mode):
    n, eps = 64, 1e-4
    x = np.linspace(0, 1, n + 1)
    pts = np.column_stack([x, eps * np.sin(mode * np.pi * x)])
    net = Network.single_film(pts)
    kk = (mode * np.pi) ** 2
    t1, t2 = 0.1 / kk, 1.0 / kk
    out = run(net, sim.Params(rtol=1e-8), "vf", t_end=t2, snapshot_times=[t1, t2],
              remeshing=False)

    def amplitude(nw):
        P = nw.film_xy(0)
        basis = np.sin(mode * np.pi * P[:, 0])
        return float(basis @ P[:, 1] / (basis @ basis))

    a1, a2 = (amplitude(s) for s in out.snapshots)
    rate = math.log(a1 / a2) / (t2 - t1)
    assert abs(rate / kk - 1) < 0.01, rate / kk
    assert a2 < 0.5 * a1
