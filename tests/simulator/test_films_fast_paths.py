"""The speed paths against their references: the implicit BDF tail against RKC only, the
topological Jacobian sparsity against a finite-difference Jacobian, the scalar and vectorised
vertex code and the cyclic transfer against the plain (n, 2) right-hand side."""

from __future__ import annotations

import numpy as np
import pytest

import simulator as sim
import simulator.integrate as integ
import simulator.rhs as rhs_mod
from simulator.films import run
from simulator.network import Network
from simulator.rhs import Dynamics


def _device_run(model, params, **kw):
    h = params.seg_length
    return run(Network.device(sim.Geometry(), h), params, model,
               t1_length=min(0.5 * h, 0.025), **kw)


@pytest.mark.parametrize("model", ["vfst", "st"])
def test_bdf_tail_matches_rkc_only_and_conserves(model, monkeypatch):
    p = sim.Params(E_hat=1.0, mu_hat=0.5, seg_length=0.04)
    fast = _device_run(model, p)
    assert fast.log.n_bdf_steps > 0          # the tail integrator was used
    monkeypatch.setattr(integ, "BDF_STAGES", None)
    ref = _device_run(model, p)
    assert ref.log.n_bdf_steps == 0
    assert fast.reached_equilibrium and ref.reached_equilibrium
    # same equilibrium (film lengths to 1e-6) ...
    lf, lr = np.array(fast.rows[-1][1]), np.array(ref.rows[-1][1])
    assert np.max(np.abs(lf - lr)) < 1e-6
    assert np.max(np.abs(np.concatenate(fast.network.N) - np.concatenate(ref.network.N))) < 1e-7
    # ... molecules conserved through the BDF steps to round-off ...
    tot = np.array([r[0] for r in fast.rows])
    assert np.max(np.abs(tot / tot[0] - 1)) < 1e-12
    # ... and the same trajectory (new-film length at the recorded times) within the tolerance
    l1f = np.array([r[1][0] for r in fast.rows])
    l1r = np.interp(fast.t, ref.t, np.array([r[1][0] for r in ref.rows]))
    assert np.max(np.abs(l1f - l1r)) < 2e-3 * l1f[-1]


def test_mirror_symmetry_kept_to_equilibrium_with_the_bdf_tail():
    out = sim.simulate("vfst", sim.Params(E_hat=1.0, mu_hat=0.5, seg_length=0.04),
                       snapshot_times=[5.0])
    assert out.reached_equilibrium
    for s in out.snapshots:
        f = s.films
        assert np.max(np.abs(f[0][:, 1])) < 1e-10
        for a, b in ((1, 2), (3, 4)):
            assert np.max(np.abs(f[a] * [1, -1] - f[b])) < 1e-10
            assert np.max(np.abs(s.Gamma[a] - s.Gamma[b])) < 1e-10


@pytest.mark.parametrize("model", ["vf", "vfst", "st"])
@pytest.mark.parametrize("transfer", ["symmetric", "cyclic"])
def test_jacobian_sparsity_covers_the_finite_difference_jacobian(model, transfer):
    p = sim.Params(seg_length=0.06, E_hat=0.8, mu_hat=0.6, transfer=transfer)
    state = run(Network.device(sim.Geometry(), 0.06), p, model, t_end=0.02).network
    d = Dynamics(state, p, model)
    y = d.pack()
    f = d.rhs(y)
    J = np.empty((y.size, y.size))
    for k in range(y.size):
        e = 1e-7 * max(1.0, abs(y[k]))
        yy = y.copy()
        yy[k] += e
        J[:, k] = (d.rhs(yy) - f) / e
    pattern = d.jacobian_sparsity().toarray() != 0
    nonzero = np.abs(J) > 1e-6 * np.abs(J).max()
    assert not np.any(nonzero & ~pattern)
    assert pattern.sum() < 0.2 * y.size ** 2      # and it is sparse


@pytest.mark.parametrize("model", ["vf", "vfst"])
@pytest.mark.parametrize("scalar_vertices", [0, 8])
@pytest.mark.parametrize("transfer", ["symmetric", "cyclic"])
def test_fast_rhs_paths_match_the_reference(model, scalar_vertices, transfer, monkeypatch):
    monkeypatch.setattr(rhs_mod, "SCALAR_VERTICES", scalar_vertices)
    rng = np.random.default_rng(5)
    d = Dynamics(Network.device(sim.Geometry(), 0.04),
                 sim.Params(E_hat=0.8, mu_hat=0.6, transfer=transfer), model)
    y = d.pack()
    y = y + rng.normal(size=y.size) * np.r_[np.full(d.coord, 1e-3), np.full(d.nseg, 1e-4)]
    a, b = d.rhs(y), d.rhs_reference(y)
    assert np.max(np.abs(a - b)) <= 1e-12 * np.max(np.abs(b))
    if model == "vfst":
        assert np.max(np.abs(a[d.coord:])) > 0   # the transfer is exercised


def test_rhs_returns_fresh_arrays():
    """The RKC stages keep earlier right-hand sides: rhs must not reuse its output buffer."""
    d = Dynamics(Network.device(sim.Geometry(), 0.04), sim.Params(), "vfst")
    y = d.pack()
    a = d.rhs(y)
    a0 = a.copy()
    d.rhs(y + 1e-3)
    assert np.array_equal(a, a0)


def test_bdf_given_up_falls_back_to_rkc_and_conserves(monkeypatch):
    """Force the guard (at most 3 BDF steps per topology): RKC must take over, reach the same
    equilibrium and keep the molecules to round-off (the BDF states are projected)."""
    monkeypatch.setattr(integ, "BDF_MAX_STEPS", 3)
    p = sim.Params(E_hat=0.1, mu_hat=1.0, seg_length=0.04)
    out = _device_run("vfst", p)
    assert out.reached_equilibrium
    assert 0 < out.log.n_bdf_steps
    tot = np.array([r[0] for r in out.rows])
    assert np.max(np.abs(tot / tot[0] - 1)) < 1e-12
    l1 = out.rows[-1][1][0]
    assert abs(l1 - (3 ** 0.5 - 1 / 3 ** 0.5)) < 1e-4
