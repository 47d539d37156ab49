"""The surrogate's node store: persisted node curves are exactly the simulated ones, are keyed
by everything that determines them (including the simulator's code version), and the store
shipped in data/surrogate-nodes agrees with direct runs of the current simulator."""

import json
import math

import numpy as np
import pytest

import simulator as sim
from pipeline import surrogate as sg
from pipeline.sweepcache import code_version


@pytest.fixture(autouse=True)
def _fresh_memory():
    sg.clear_memory_cache()
    yield
    sg.clear_memory_cache()


def _ds_surrogate(cache_dir):
    return sg.CurveSurrogate("ds", sim.Geometry.symmetric(1.8), cache_dir=cache_dir)


def test_persisted_node_equals_simulated_and_needs_no_simulation(tmp_path, monkeypatch):
    s1 = _ds_surrogate(tmp_path)
    k = (0,)
    fresh = s1.node(k)
    assert s1.n_runs == 1
    files = list((tmp_path / "nodes" / s1.store_id()).glob("*.npz"))
    assert [f.name for f in files] == ["0.npz"]
    meta = json.loads((tmp_path / "nodes" / s1.store_id() / "meta.json").read_text())
    assert meta["code"] == code_version() and meta["model"] == "ds"

    sg.clear_memory_cache()
    s2 = _ds_surrogate(tmp_path)

    def boom(*a, **k):
        raise AssertionError("a simulation ran although the node was stored")

    monkeypatch.setattr(sg.CurveSurrogate, "_simulate_many", boom)
    again = s2.node(k)
    assert again.log_tq == fresh.log_tq and again.l1_final == fresh.l1_final
    np.testing.assert_array_equal(again.y, fresh.y)


def test_store_id_depends_on_inputs_and_code_version(tmp_path, monkeypatch):
    a = _ds_surrogate(tmp_path).store_id()
    assert a == _ds_surrogate(tmp_path).store_id()
    assert a != sg.CurveSurrogate("ds", sim.Geometry.symmetric(1.9), cache_dir=tmp_path).store_id()
    assert a != sg.CurveSurrogate("ds", sim.Geometry.symmetric(1.8), cache_dir=tmp_path,
                                  q=0.7).store_id()
    import pipeline.sweepcache as sc

    monkeypatch.setattr(sc, "code_version", lambda: "0000000000000000")
    assert _ds_surrogate(tmp_path).store_id() != a


def test_corrupt_entry_is_recomputed(tmp_path):
    s1 = _ds_surrogate(tmp_path)
    ref = s1.node((1,))
    f = tmp_path / "nodes" / s1.store_id() / "1.npz"
    f.write_bytes(b"not an npz")
    sg.clear_memory_cache()
    again = _ds_surrogate(tmp_path).node((1,))
    np.testing.assert_array_equal(again.y, ref.y)


def _shipped_stores():
    root = sg.NODE_STORE_DIRS[0]
    return sorted(p for p in root.glob("*/meta.json")) if root.is_dir() else []


def test_shipped_stores_match_the_current_simulator():
    metas = _shipped_stores()
    if not metas:
        pytest.skip("no shipped node store (data/surrogate-nodes)")
    for m in metas:
        meta = json.loads(m.read_text())
        assert meta["code"] == code_version(), (
            f"{m.parent} was made with simulator code {meta['code']}, the simulator is now "
            f"{code_version()}: regenerate it with `python data/make_surrogate_nodes.py`")


@pytest.mark.parametrize("which", [0, -1])
def test_shipped_nodes_agree_with_direct_runs(which):
    """One node per shipped store, re-simulated here from the store's own metadata."""
    metas = _shipped_stores()
    if not metas:
        pytest.skip("no shipped node store (data/surrogate-nodes)")
    m = metas[which]
    meta = json.loads(m.read_text())
    nodes = sorted(m.parent.glob("*.npz"))
    assert nodes
    f = nodes[len(nodes) // 2]
    with np.load(f) as z:
        theta, y, log_tq = z["theta"], z["y"], float(z["log_tq"])
    names = meta["names"]
    params = sim.Params(**meta["base_params"], **dict(zip(names, map(float, theta), strict=True)))
    geom = sim.Geometry.from_pins(np.array(meta["pins_exact"]).reshape(4, 2), l0=meta["l0"])
    res = sim.simulate(meta["model"], params, geom, **meta["run_options"])
    log_tq2, y2, _ = sg.normalised_curve(res.t, res.l1, q=meta["q"],
                                         reached_equilibrium=res.reached_equilibrium)
    # same inputs, same code: deterministic up to round-off (a perturbation of the inputs at
    # 1e-12 already moves the adaptive step sequence and t80 by ~1e-4, see docs/simulator.md)
    assert math.isclose(log_tq, log_tq2, abs_tol=1e-6)
    assert np.max(np.abs(y - y2)) < 1e-6
