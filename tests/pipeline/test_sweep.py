"""The sweep engine: results equal direct simulate() calls, local == processes == Dask,
cache hits/resume/invalidation, failed points recorded. Uses the fast "ds" model."""

from __future__ import annotations

import math
import pickle

import numpy as np
import pandas as pd
import pytest

import simulator as sim
from pipeline import sweep as sw
from pipeline import sweepcache as sc
from pipeline.errors import InputError

POINTS = sw.grid(E_hat=[0.0, 0.5, 1.0], l0=[0.05, 0.1])
COMPARE = ["E_hat", "l0", "model", "t80", "l1_final", "alpha_final", "Gamma1_final",
           "gamma1_final", "Gamma2_final", "gamma2_final", "reached_equilibrium", "success",
           "error", "key"]


def _sweep(points=POINTS, **kw):
    kw.setdefault("model", "ds")
    kw.setdefault("progress", False)
    kw.setdefault("n_workers", 1)
    return sw.run_sweep(points, **kw)


def test_parse_axis_forms():
    assert sw.parse_axis("0.1:1:10") == pytest.approx(np.linspace(0.1, 1, 10))
    assert sw.parse_axis("log:0.1:10:3") == pytest.approx([0.1, 1.0, 10.0])
    assert sw.parse_axis("0.1, 0.5,1") == [0.1, 0.5, 1.0]
    for bad in ("1:2", "a,b", "0.1:1:0", "log:0:1:3", ""):
        with pytest.raises(ValueError, match="start:stop:num"):
            sw.parse_axis(bad)


def test_grid_order_last_axis_fastest():
    g = sw.grid(mu_hat=[1, 2], E_hat=[3, 4, 5])
    assert len(g) == 6
    assert [p["E_hat"] for p in g[:3]] == [3, 4, 5] and g[3] == {"mu_hat": 2, "E_hat": 3}


def test_outputs_equal_direct_simulation(tmp_path):
    df = _sweep(cache_dir=tmp_path, outputs=("t80", "t50", "l1_final", "alpha_final",
                                             "gamma1_final", "n_steps", "N_drift"))
    for _, row in df.iterrows():
        r = sim.simulate("ds", sim.Params(E_hat=row.E_hat), sim.Geometry(l0=row.l0))
        assert row.t80 == r.time_to_fraction(0.8)
        assert row.t50 == r.time_to_fraction(0.5)
        assert row.l1_final == r.l1_final
        assert row.alpha_final == r.columns["alpha_deg"][-1]
        assert row.gamma1_final == r.columns["gamma1_mean"][-1]
        assert row.n_steps == r.n_steps
        assert row.N_drift == r.columns["N_total"][-1] / r.columns["N_total"][0] - 1
        assert row.success and row.error == ""
    # physics sanity through the sweep: E_hat = 0 relaxes to Plateau's 60 degrees
    assert np.allclose(df.loc[df.E_hat == 0, "alpha_final"], 60.0, atol=1e-3)
    assert (df.loc[df.E_hat > 0, "alpha_final"] < 50).all()


def test_processes_equal_in_process(tmp_path):
    a = _sweep(cache_dir=tmp_path / "a", n_workers=1)
    b = _sweep(cache_dir=tmp_path / "b", n_workers=2)
    pd.testing.assert_frame_equal(a[COMPARE], b[COMPARE])
    assert b.attrs["n_computed"] == len(POINTS)


# A real LocalCluster on a loaded 2-core CI machine can fail for reasons outside foamt1 (a
# comm timeout while threads start): rerun such a test, but a consistent failure still fails.
DASK_RERUN = pytest.mark.flaky(reruns=2, reruns_delay=1)


@DASK_RERUN
def test_dask_localcluster_equals_local(tmp_path):
    distributed = pytest.importorskip("distributed")
    local = _sweep(cache_dir=tmp_path / "local")
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=False,
                                  dashboard_address=None) as cluster, \
            distributed.Client(cluster) as client:
        on_dask = _sweep(cache_dir=tmp_path / "dask", client=client)
        # the cache written from Dask results is the same cache: a rerun computes nothing
        again = _sweep(cache_dir=tmp_path / "dask", client=client)
    pd.testing.assert_frame_equal(local[COMPARE], on_dask[COMPARE])
    assert on_dask.attrs["n_computed"] == len(POINTS) and again.attrs["n_computed"] == 0


def test_second_run_computes_nothing(tmp_path, monkeypatch):
    first = _sweep(cache_dir=tmp_path)
    assert first.attrs["n_computed"] == len(POINTS) and not first.cached.any()

    def boom(task):
        raise AssertionError("cache miss: a simulation was run")

    monkeypatch.setattr(sw, "_run_task", boom)
    second = _sweep(cache_dir=tmp_path, outputs=("t80", "t99", "l1_final"))
    assert second.attrs["n_computed"] == 0 and second.cached.all()
    assert (second.t80 == first.t80).all() and (second.l1_final == first.l1_final).all()
    assert (second.t99 > second.t80).all()  # a new output, derived from the cached result


def test_interrupted_sweep_resumes(tmp_path, monkeypatch):
    real = sw._run_task
    calls = {"n": 0}

    def interrupt_on_third(task):
        calls["n"] += 1
        if calls["n"] == 3:
            raise KeyboardInterrupt
        return real(task)

    monkeypatch.setattr(sw, "_run_task", interrupt_on_third)
    with pytest.raises(KeyboardInterrupt):
        _sweep(cache_dir=tmp_path)
    entries = list(tmp_path.rglob("*.pkl"))
    assert len(entries) == 2
    assert not [p for p in tmp_path.rglob("*") if p.is_file() and p.suffix != ".pkl"]
    monkeypatch.setattr(sw, "_run_task", real)
    resumed = _sweep(cache_dir=tmp_path)
    assert resumed.attrs["n_computed"] == len(POINTS) - 2
    assert resumed.cached.sum() == 2 and resumed.success.all()


def test_failing_point_recorded_rest_completes(tmp_path):
    pts = [{"E_hat": 0.5}, {"E_hat": -1.0}, {"mu_hat": 0.0}, {"E_hat": 1.0}]
    df = _sweep(pts, cache_dir=tmp_path, n_workers=2)
    assert list(df.success) == [True, False, False, True]
    assert "E_hat must be >= 0" in df.error[1] and df.error[1].startswith("ValueError")
    assert "mu_hat must be > 0" in df.error[2]
    assert math.isnan(df.t80[1]) and not df.reached_equilibrium[1]
    assert df.error[0] == "" and df.t80[0] > 0
    # the deterministic failure is cached; retry_failed recomputes only the failures
    again = _sweep(pts, cache_dir=tmp_path)
    assert again.attrs["n_computed"] == 0
    retried = _sweep(pts, cache_dir=tmp_path, retry_failed=True)
    assert retried.attrs["n_computed"] == 2
    with pytest.raises(KeyError, match="E_hat must be >= 0"):
        sw.load_result(df.key[1], tmp_path)


def test_full_results_back(tmp_path):
    df = _sweep(cache_dir=tmp_path, keep_results=True)
    for _, row in df.iterrows():
        r = sw.load_result(row.key, tmp_path)
        assert isinstance(r, sim.SimResult)
        assert np.array_equal(r.l1, row.result.l1)
        direct = sim.simulate("ds", sim.Params(E_hat=row.E_hat), sim.Geometry(l0=row.l0))
        assert np.array_equal(r.l1, direct.l1) and np.array_equal(r.t, direct.t)
    with pytest.raises(KeyError, match="no cached result"):
        sw.load_result("0" * 64, tmp_path)


def test_duplicates_computed_once_and_no_cache_mode():
    pts = [{"E_hat": 0.5}, {"E_hat": 0.5}, {"E_hat": 1}, {"E_hat": 1.0}]
    df = _sweep(pts, cache_dir=None, keep_results=True)
    assert df.attrs["n_computed"] == 2  # int 1 and float 1.0 are the same point
    assert df.key[0] == df.key[1] and df.key[2] == df.key[3] and df.key[0] != df.key[2]
    assert df.result[0] is df.result[1]


def test_key_depends_on_every_input(monkeypatch):
    g = sim.Geometry()
    pf = {f: getattr(sim.Params(), f) for f in sw._params_field_names()}
    k0 = sc.point_key(sc.canonical_inputs("ds", pf, g, {}))
    variants = [
        sc.canonical_inputs("vfst", pf, g, {}),
        sc.canonical_inputs("ds", {**pf, "seg_length": 0.01}, g, {}),
        sc.canonical_inputs("ds", {**pf, "Dm_hat": 0.0}, g, {}),
        sc.canonical_inputs("ds", {**pf, "rtol": 1e-6}, g, {}),
        sc.canonical_inputs("ds", pf, sim.Geometry(l0=0.06), {}),
        sc.canonical_inputs("ds", pf, sim.Geometry.symmetric(1.8), {}),
        sc.canonical_inputs("ds", pf, g, {"t_end": 1.0}),
    ]
    keys = {sc.point_key(v) for v in variants}
    assert len(keys) == len(variants) and k0 not in keys
    monkeypatch.setattr(sc, "code_version", lambda: "another-version")
    assert sc.point_key(sc.canonical_inputs("ds", pf, g, {})) != k0


def test_tree_hash_changes_with_source(tmp_path):
    pkg = tmp_path / "pkg"
    pkg.mkdir()
    (pkg / "a.py").write_text("x = 1\n")
    h1 = sc.tree_hash(pkg)
    (pkg / "__pycache__").mkdir()
    (pkg / "__pycache__" / "junk.py").write_text("ignored")
    assert sc.tree_hash(pkg) == h1
    (pkg / "a.py").write_text("x = 2\n")
    h2 = sc.tree_hash(pkg)
    (pkg / "b.py").write_text("")
    assert len({h1, h2, sc.tree_hash(pkg)}) == 3
    assert len(sc.code_version()) == 16


def test_corrupt_entry_is_recomputed(tmp_path):
    df = _sweep(POINTS[:1], cache_dir=tmp_path)
    path = sc.entry_path(tmp_path, df.key[0])
    path.write_bytes(b"not a pickle")
    again = _sweep(POINTS[:1], cache_dir=tmp_path)
    assert again.attrs["n_computed"] == 1 and again.t80[0] == df.t80[0]
    with open(path, "rb") as fh:
        assert pickle.load(fh).key == df.key[0]


def test_bad_arguments_fail_before_running(tmp_path):
    with pytest.raises(ValueError, match="unknown keys.*'muhat'"):
        _sweep([{"muhat": 1.0}], cache_dir=tmp_path)
    with pytest.raises(ValueError, match="unknown output 'l3'"):
        _sweep(cache_dir=tmp_path, outputs=("l3",))
    with pytest.raises(ValueError, match="unknown options"):
        _sweep(cache_dir=tmp_path, options={"dt": 0.1})
    with pytest.raises(ValueError, match="n_workers"):
        _sweep(cache_dir=tmp_path, n_workers=0)
    assert not list(tmp_path.rglob("*.pkl"))


def test_read_sweep_toml(tmp_path):
    f = tmp_path / "g.toml"
    f.write_text('model = "ds"\n[params]\nDm_hat = 0.0\n[grid]\nmu_hat = "0.1:1:3"\n'
                 'E_hat = [0.5, 1]\n[options]\nt_max = 50.0\n[[points]]\nE_hat = 2.0\n')
    spec = sw.read_sweep_toml(f)
    assert spec.model == "ds" and spec.base == {"Dm_hat": 0.0}
    assert len(spec.points) == 7 and spec.points[-1] == {"E_hat": 2.0}
    assert spec.points[0] == {"mu_hat": 0.1, "E_hat": 0.5} and spec.options == {"t_max": 50.0}
    f.write_text("[grid]\nmu_hat = 'x:y'\n")
    with pytest.raises(InputError, match=r"g\.toml.*\[grid\] mu_hat"):
        sw.read_sweep_toml(f)
    f.write_text("[grid]\nmuhat = [1]\n")
    with pytest.raises(InputError, match="unknown keys"):
        sw.read_sweep_toml(f)
    f.write_text("[grid\n")
    with pytest.raises(InputError, match="not valid TOML"):
        sw.read_sweep_toml(f)
    with pytest.raises(InputError, match="file not found"):
        sw.read_sweep_toml(tmp_path / "missing.toml")


def test_cli_sweep_writes_csv(tmp_path, capsys):
    from pipeline.cli import main

    out = tmp_path / "s.csv"
    rc = main(["sweep", "--model", "ds", "--E-hat", "0,0.5", "--axis", "l0=0.05,0.1",
               "--workers", "1", "--no-progress", "--cache-dir", str(tmp_path / "c"),
               "-o", str(out)])
    assert rc == 0
    df = pd.read_csv(out)
    assert len(df) == 4 and set(COMPARE) <= set(df.columns)
    direct = sim.simulate("ds", sim.Params(E_hat=0.5), sim.Geometry(l0=0.1))
    row = df[(df.E_hat == 0.5) & (df.l0 == 0.1)].iloc[0]
    assert row.t80 == pytest.approx(direct.time_to_fraction(0.8), rel=1e-12)
    assert "4 points (4 computed" in capsys.readouterr().err
    f = tmp_path / "g.toml"
    f.write_text('model = "ds"\n[grid]\nE_hat = [0.1]\n')
    assert main(["sweep", "--grid", str(f), "--workers", "1", "--no-progress",
                 "--cache-dir", str(tmp_path / "c"), "-o", str(out)]) == 0
    assert len(pd.read_csv(out)) == 1


def test_cli_sweep_bad_input_exit_2(tmp_path, capsys):
    from pipeline.cli import main

    out = tmp_path / "s.csv"
    assert main(["sweep", "--model", "ds", "--E-hat", "1:2", "-o", str(out)]) == 2
    assert "--E-hat" in capsys.readouterr().err
    assert main(["sweep", "--model", "xx", "--E-hat", "1", "-o", str(out)]) == 2
    assert "unknown model" in capsys.readouterr().err
    assert main(["sweep", "--model", "ds", "-o", str(out)]) == 2
    assert "no parameter grid" in capsys.readouterr().err
    assert not out.exists()


def test_imports_stay_light():
    import subprocess
    import sys

    code = ("import sys, pipeline.sweep, pipeline.sweepcache, pipeline.figures, "
            "pipeline.commands.sweep, pipeline.commands.figures\n"
            "heavy = {'matplotlib', 'dask', 'distributed', 'pandas', 'cv2', 'lmfit', 'tqdm'}\n"
            "bad = heavy & {m.split('.')[0] for m in sys.modules}\n"
            "assert not bad, bad\n")
    subprocess.run([sys.executable, "-c", code], check=True)


def test_worker_with_other_code_version_is_not_cached(tmp_path, monkeypatch):
    from dataclasses import replace

    real = sw._run_task
    monkeypatch.setattr(sw, "_run_task", lambda task: replace(real(task), code="0" * 16))
    df = _sweep(POINTS[:2], cache_dir=tmp_path)
    assert not df.success.any() and df.error.str.startswith("CodeVersionMismatch").all()
    assert not list(tmp_path.rglob("*.pkl"))
    monkeypatch.setattr(sw, "_run_task", real)
    again = _sweep(POINTS[:2], cache_dir=tmp_path)
    assert again.success.all() and again.attrs["n_computed"] == 2


@DASK_RERUN
def test_cli_sweep_on_dask_address(tmp_path, capsys):
    distributed = pytest.importorskip("distributed")
    from pipeline.cli import main

    out = tmp_path / "s.csv"
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=False,
                                  dashboard_address=None) as cluster:
        rc = main(["sweep", "--model", "ds", "--E-hat", "0,1", "--dask",
                   cluster.scheduler_address, "--no-progress", "--cache-dir",
                   str(tmp_path / "c"), "-o", str(out)])
    assert rc == 0
    df = pd.read_csv(out)
    local = _sweep([{"E_hat": 0.0}, {"E_hat": 1.0}], cache_dir=None)
    assert list(df.t80) == list(local.t80) and list(df.key) == list(local.key)
    import dask

    with dask.config.set({"distributed.comm.timeouts.connect": "1s"}):
        rc = main(["sweep", "--model", "ds", "--E-hat", "1", "--dask", "tcp://127.0.0.1:9",
                   "--no-progress", "--no-cache", "-o", str(out)])
    assert rc == 2
    assert "cannot reach the Dask scheduler" in capsys.readouterr().err
