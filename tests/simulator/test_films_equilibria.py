"""Oracles 1-4 and 7 of issue 2 on the five-film device: conservation, Plateau equilibrium,
uniform tension with transfer, the no-transfer equilibrium, mirror symmetry."""

import math

import numpy as np
import pytest
from scipy.optimize import brentq

import simulator as sim
from simulator.network import Network

W = math.sqrt(3.0)
L1_PLATEAU = W - 1 / math.sqrt(3.0)


def _vertex_angles(snap):
    """The three angles (deg) between the films at each vertex, from the vertex segments."""
    films = snap.films
    left = [films[0][1] - films[0][0], films[1][1] - films[1][0], films[2][1] - films[2][0]]
    right = [films[0][-2] - films[0][-1], films[3][1] - films[3][0], films[4][1] - films[4][0]]
    out = []
    for dirs in (left, right):
        ang = sorted(math.degrees(math.atan2(d[1], d[0])) % 360 for d in dirs)
        out.append(np.diff(ang + [ang[0] + 360]))
    return out


@pytest.fixture(scope="module")
def vf_run():
    return sim.simulate("vf", sim.Params())


@pytest.fixture(scope="module")
def vfst_run():
    return sim.simulate("vfst", sim.Params(E_hat=1.0, mu_hat=1.0))


def test_vf_and_vfst_E0_reach_plateau_and_agree(vf_run):
    r0 = sim.simulate("vfst", sim.Params(E_hat=0.0, mu_hat=1.0))
    for r in (vf_run, r0):
        assert r.reached_equilibrium and r.success
        assert abs(r.l1_final - L1_PLATEAU) < 1e-4
        for angles in _vertex_angles(r.snapshots[-1]):
            assert np.all(np.abs(angles - 120.0) < 0.1), angles
        assert abs(r.columns["alpha_deg"][-1] - 60.0) < 0.1
    assert abs(vf_run.l1_final - r0.l1_final) < 1e-5
    # same dynamics: with E = 0 the Marangoni and transfer terms vanish identically
    assert abs(vf_run.time_to_fraction(0.8) - r0.time_to_fraction(0.8)) < 1e-3 * \
        vf_run.time_to_fraction(0.8)


def test_molecules_conserved_through_motion_remeshing_transfer(vfst_run):
    N = vfst_run.columns["N_total"]
    assert len(vfst_run.events["split"]) > 10 and len(vfst_run.events["merge"]) > 10
    assert np.max(np.abs(N - N[0])) < 1e-12 * N[0]
    # transfer really moved molecules between films (otherwise the test would be empty)
    G1 = vfst_run.columns["Gamma1_mean"]
    assert abs(G1[-1] * vfst_run.l1_final - vfst_run.geometry.l0) > 0.1


def test_transfer_gives_uniform_tension_and_the_predicted_concentration(vfst_run):
    r = vfst_run
    assert r.reached_equilibrium
    snap0 = sim.simulate("vfst", r.params, t_end=1e-9, snapshot_times=[0.0]).snapshots[0]
    L0 = sum(np.sum(np.linalg.norm(np.diff(f, axis=0), axis=1)) for f in snap0.films)
    snap = r.snapshots[-1]
    Lf = sum(np.sum(np.linalg.norm(np.diff(f, axis=0), axis=1)) for f in snap.films)
    Gamma = np.concatenate(snap.Gamma)
    gamma = 1 - r.params.E_hat * np.log(Gamma)
    g_f = 1 - r.params.E_hat * math.log(L0 / Lf)
    assert np.max(np.abs(gamma - g_f)) < 1e-4
    assert np.max(np.abs(Gamma - L0 / Lf)) < 1e-4
    assert abs(r.l1_final - L1_PLATEAU) < 1e-4  # uniform tension: Plateau again


def _no_transfer_equilibrium(E_hat, w, l0):
    """Per-film conservation + vertex force balance, symmetric device, straight films."""
    g = sim.Geometry.symmetric(w, l0)
    v = g.initial_vertices()[1]
    L2_0 = float(np.linalg.norm(g.pins[3] - v))

    def balance(xv):
        L1, dx = 2 * xv, w / 2 - xv
        L2 = math.hypot(dx, 0.5)
        gam1 = 1 - E_hat * math.log(l0 / L1)
        gam2 = 1 - E_hat * math.log(L2_0 / L2)
        return 2 * gam2 * dx / L2 - gam1

    xv = brentq(balance, l0 / 2, w / 2 - 1e-9, xtol=1e-14)
    return 2 * xv, math.degrees(math.atan2(0.5, w / 2 - xv))


def test_no_transfer_stops_at_the_force_balance_far_from_plateau():
    E_hat = 1.0
    r = sim.simulate("vfst", sim.Params(E_hat=E_hat, mu_hat=1.0, Dm_hat=0.0))
    assert r.reached_equilibrium
    l1_eq, alpha_eq = _no_transfer_equilibrium(E_hat, W, r.geometry.l0)
    assert abs(r.l1_final - l1_eq) < 1e-4
    assert abs(r.columns["alpha_deg"][-1] - alpha_eq) < 0.05
    assert alpha_eq < 50.0 and r.columns["alpha_deg"][-1] < 50.0  # far from 60 degrees
    N = r.columns["N_total"]
    assert np.max(np.abs(N - N[0])) < 1e-12 * N[0]
    # molecules stay on their film: Gamma1 * l1 = l0
    assert abs(r.columns["Gamma1_mean"][-1] * r.l1_final - r.geometry.l0) < 1e-12


def _mirror_error(snap):
    f = snap.films
    err = float(np.max(np.abs(f[0][:, 1])))
    for a, b in ((1, 2), (3, 4)):
        if f[a].shape != f[b].shape:
            return np.inf
        err = max(err, float(np.max(np.abs(f[a] * [1, -1] - f[b]))),
                  float(np.max(np.abs(snap.Gamma[a] - snap.Gamma[b]))))
    return err


def test_mirror_symmetry_kept_by_symmetric_transfer_and_broken_by_cyclic():
    p = sim.Params(E_hat=1.0, mu_hat=0.5, seg_length=0.04)
    sym = sim.simulate("vfst", p, t_end=1.0, snapshot_times=[0.3, 1.0])
    cyc = sim.simulate("vfst", p.replace(transfer="cyclic"), t_end=1.0, snapshot_times=[1.0])
    assert all(_mirror_error(s) < 1e-10 for s in sym.snapshots)
    assert _mirror_error(cyc.snapshots[-1]) > 1e-4


def test_t1_on_a_shrinking_central_film_conserves_and_relaxes():
    """Pre-T1 shape of w = 1.6 put between pins at w = 1.8: the vertical film shrinks, flips
    (T1) and the new horizontal film relaxes to the post-T1 Plateau equilibrium."""
    w = 1.8
    pins = np.array([[-w / 2, -0.5], [-w / 2, 0.5], [w / 2, -0.5], [w / 2, 0.5]])
    yv = 0.5 - 1.6 / (2 * math.sqrt(3))
    net = Network.pre_t1(pins, [[0.0, -yv], [0.0, yv]], h=0.04)
    from simulator.films import run

    for model in ("vf", "vfst"):
        out = run(net, sim.Params(seg_length=0.04, rtol=1e-4), model, t1_length=0.02)
        assert out.reached_equilibrium
        assert len(out.log.events["t1"]) == 1
        final = out.network
        c = final.film_xy(0)
        assert np.max(np.abs(c[:, 1])) < 1e-6          # now horizontal
        assert abs(float(np.sum(final.segment_lengths(0))) - (w - 1 / math.sqrt(3))) < 1e-4
        N = np.array([row[0] for row in out.rows])
        assert np.max(np.abs(N - N[0])) < 1e-12 * N[0]


@pytest.mark.parametrize("bad", [dict(mu_hat=0.0), dict(E_hat=-1.0), dict(mu_hat=float("nan")),
                                 dict(Dm_hat=-0.1), dict(seg_length=0.0),
                                 dict(vertex_drag="x"), dict(transfer="y")])
def test_bad_params_raise_value_error_naming_the_parameter(bad):
    name = next(iter(bad))
    with pytest.raises(ValueError, match=name):
        sim.Params(**bad)


def test_bad_geometry_and_run_options():
    with pytest.raises(ValueError, match="w"):
        sim.Geometry.symmetric(0.5)
    with pytest.raises(ValueError, match="l0"):
        sim.Geometry.symmetric(math.sqrt(3), l0=1.5)
    with pytest.raises(ValueError, match="t_max"):
        sim.simulate("vf", sim.Params(), t_max=float("nan"))
    with pytest.raises(ValueError, match="model"):
        sim.simulate("nope", sim.Params())


def test_blow_up_raises_simulation_error_not_nan(monkeypatch):
    """A right-hand side that turns non-finite must end in SimulationError, never NaNs."""
    from simulator import rhs

    calls = {"n": 0}
    orig = rhs.Dynamics.rhs

    def poisoned(self, y):
        calls["n"] += 1
        out = orig(self, y)
        return out * np.nan if calls["n"] > 200 else out

    monkeypatch.setattr(rhs.Dynamics, "rhs", poisoned)
    with pytest.raises(sim.SimulationError) as exc:
        sim.simulate("vf", sim.Params(seg_length=0.05), t_end=5.0)
    assert exc.value.quantity and 0 < exc.value.t < 5.0


@pytest.mark.parametrize("model", ["vf", "vfst"])
@pytest.mark.parametrize("drag", ["normal", "sum", "half"])
def test_vectorised_rhs_matches_the_reference_path(model, drag):
    from simulator.rhs import Dynamics

    rng = np.random.default_rng(3)
    d = Dynamics(Network.device(sim.Geometry(), 0.04),
                 sim.Params(E_hat=0.8, mu_hat=0.6, vertex_drag=drag), model)
    y = d.pack()
    y = y + rng.normal(size=y.size) * np.r_[np.full(d.coord, 1e-3), np.full(d.nseg, 1e-4)]
    a, b = d.rhs(y), d.rhs_reference(y)
    assert np.max(np.abs(a - b)) <= 1e-12 * np.max(np.abs(b))


@pytest.mark.parametrize("model", ["vf", "vfst", "st"])
def test_spectral_radius_bound_covers_the_true_radius(model):
    """RKC's stage count rests on this bound: compare with the eigenvalues of a finite-difference
    Jacobian at an early, strongly curved state."""
    from simulator.films import run
    from simulator.rhs import Dynamics

    p = sim.Params(seg_length=0.06)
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
    true = float(np.max(np.abs(np.linalg.eigvals(J))))
    bound = d.spectral_radius_bound(y)
    assert true <= bound <= 6 * true, (true, bound)


@pytest.mark.parametrize("drag", ["normal", "sum", "half"])
def test_vectorised_st_rhs_matches_the_reference_path(drag):
    from simulator.rhs import Dynamics

    rng = np.random.default_rng(4)
    d = Dynamics(Network.device(sim.Geometry(), 0.04),
                 sim.Params(E_hat=0.8, mu_hat=0.6, vertex_drag=drag), "st")
    y = d.pack()
    y = y + rng.normal(size=y.size) * np.r_[np.full(d.coord, 1e-3), np.full(d.nseg, 1e-4)]
    a, b = d.rhs(y), d.rhs_reference(y)
    assert np.max(np.abs(a - b)) <= 1e-12 * np.max(np.abs(b))
