"""`foamt1 table1` end to end, reduced: a tiny SYNTHETIC example made in the test.

The VF+ST simulator is replaced by an analytic stand-in (``_fake_runner``: a fast stretched
exponential whose shape is set by E_hat plus a slow tail whose time is set by mu_hat),
injected into the fit's surrogate, so the test checks the command's plumbing (loading,
geometry from the sidecar/calibration, fits, unit conversions, tables, reports, atomic output)
against a known truth in seconds. The real
Table I replication runs in `make demo` (numbers in docs/table1.md).
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from simulator import units

TRUTH = {"mu_hat": 0.5, "E_hat": 1.0}
SOL = "SDS"


class _FakeResult:
    """The fields of simulator.SimResult that the surrogate reads."""

    def __init__(self, t, l1):
        self.t = t
        self.l1 = l1
        self.l1_final = float(l1[-1])
        self.reached_equilibrium = True
        self.success = True
        self.message = "analytic stand-in (test only)"


def _shape(t, model: str, mu_hat: float, E_hat: float):
    t = np.asarray(t, float)
    if model == "vf":
        return np.exp(-t / 0.4)
    # fast stretched-exponential part (shape set by E_hat) + slow tail (time set by mu_hat)
    beta = math.sqrt(E_hat)
    tt = np.maximum(t, 0.0)
    return 0.7 * np.exp(-tt ** beta) + 0.3 * np.exp(-tt / (2.0 + 4.0 * mu_hat))


def _fake_runner(model, params, geometry, **_):
    lf, l0 = geometry.l1_equilibrium_estimate(), geometry.l0
    t = np.concatenate([np.linspace(0, 5, 600), np.geomspace(5, 1e4, 600)[1:]])
    g = _shape(t, model, params.mu_hat, params.E_hat)
    l1 = lf - (lf - l0) * g
    l1[-1] = lf
    return _FakeResult(t, l1)


@pytest.fixture
def fake_simulator(monkeypatch):
    import pipeline.surrogate as sm

    class FakeSurrogate(sm.CurveSurrogate):
        def __init__(self, *a, **k):
            k["runner"] = _fake_runner
            k["cache_dir"] = None
            super().__init__(*a, **k)

    monkeypatch.setattr(sm, "CurveSurrogate", FakeSurrogate)
    return FakeSurrogate


def _make_example(root: Path, *, video: bool, sigma_px: float = 0.3) -> dict:
    """A tiny SYNTHETIC SDS-like example folder (straight films, fake relaxation)."""
    from pipeline.synthetic import render_experiment
    from simulator import Geometry

    paper = units.PAPER_TABLE_I[SOL]
    lam, d1, g_eq = paper["lambda"], paper["d1"], paper["gamma_eq"]
    T = units.t_lambda(lam, d1, g_eq)
    w = math.sqrt(3.0)
    geom = Geometry.symmetric(w)
    lf, l0 = geom.l1_equilibrium_estimate(), geom.l0
    fps = 250.0
    d = root / "sds"
    d.mkdir(parents=True)
    rng = np.random.default_rng(7)
    t_first = 0.4 / fps
    times = t_first + np.arange(int(25 * T * fps)) / fps

    def l1_of(t_s):
        return lf - (lf - l0) * _shape(t_s / T, "vfst", **TRUTH)

    pins = geom.pins

    def shapes(t_s):
        L = float(l1_of(t_s))
        vl, vr = np.array([-L / 2, 0.0]), np.array([L / 2, 0.0])
        return [np.array([vl, vr]), np.array([vl, pins[0]]), np.array([vl, pins[1]]),
                np.array([vr, pins[2]]), np.array([vr, pins[3]])]

    gen = {"synthetic": True, "solution": SOL, "lambda": lam, "mu_hat": TRUTH["mu_hat"],
           "E_hat": TRUTH["E_hat"], "mu": lam * TRUTH["mu_hat"], "E": g_eq * TRUTH["E_hat"],
           "d1_m": d1, "gamma_eq": g_eq}
    vname = "tiny_synthetic.avi"
    if video:
        render_experiment(shapes, times, path=d / vname, codec="MJPG", width_px=320, fps=fps,
                          pre_t1_s=0.03, seed=3, d1_m=d1, pins=pins)
    else:
        (d / vname).write_bytes(b"not used")
    px_per_m = 1000.0
    l1_m = l1_of(times) * d1 + rng.normal(0, sigma_px / px_per_m, times.size)
    n = np.arange(times.size)
    csv = pd.DataFrame({"frame": n + 8, "t_s": n / fps, "l1_m": l1_m,
                        "l1_err_m": sigma_px / px_per_m, "ok": True})
    csv.to_csv(d / "tiny_synthetic_l1.csv", index=False)
    (d / "tiny_synthetic_l1.json").write_text(json.dumps(
        {"synthetic": True, "d1_m": d1, "d2_m": w * d1, "w": w, "fps": fps, "t1_frame": 8,
         "px_per_m": px_per_m}))
    gen.update(video=vname, csv="tiny_synthetic_l1.csv")
    (d / "generating_values.json").write_text(json.dumps(gen))
    return gen


def _run(tmp_path, kind: str, *extra: str):
    from pipeline.cli import main

    out = tmp_path / "out"
    rc = main(["table1", "-o", str(out), "--data", str(tmp_path / "data"), "--solutions", SOL,
               "--input", kind, "--region-n", "5", "--cache-dir", "none", *extra])
    return rc, out


def test_table1_from_csv_recovers_the_truth(tmp_path, fake_simulator):
    gen = _make_example(tmp_path / "data", video=False)
    rc, out = _run(tmp_path, "csv")
    assert rc == 0
    for f in ("table1.csv", "table1.md", "table1.tex", "index.md", "index.html",
              f"{SOL}/report.html", f"{SOL}/params.json", f"{SOL}/params_vf.json",
              f"{SOL}/l1_fitted.csv"):
        assert (out / f).is_file(), f
    df = pd.read_csv(out / "table1.csv")
    assert list(df.columns[:7]) == ["solution", "lambda", "lambda_stderr", "mu", "mu_stderr",
                                    "E", "E_stderr"]
    r = df.iloc[0]
    assert r["solution"] == SOL
    # the stand-in truth is recovered: lambda within 3 %, mu and E within 2 sigma
    assert abs(r["lambda"] / gen["lambda"] - 1) < 0.03
    assert abs(r["mu"] - gen["mu"]) <= 2 * r["mu_stderr"]
    assert abs(r["E"] - gen["E"]) <= 2 * r["E_stderr"]
    assert r["gen_lambda"] == gen["lambda"] and r["paper_mu_label"] == 9.96
    assert bool(r["lambda_ok"]) and bool(r["mu_ok"]) and bool(r["E_ok"])
    assert math.isfinite(r["lambda_vf"]) and bool(r["vf_lambda_larger"]) == bool(
        r["lambda_vf"] > r["lambda"])
    # the table agrees with the per-solution report
    pj = json.loads((out / SOL / "params.json").read_text())
    assert pj["lambda"]["value"] == pytest.approx(r["lambda"], rel=1e-9)
    assert pj["E"]["stderr"] == pytest.approx(r["E_stderr"], rel=1e-9)
    md = (out / "index.md").read_text()
    assert "SYNTHETIC" in md and f"{SOL}/report.html" in md
    html = (out / "index.html").read_text()
    assert f'<a href="{SOL}/report.html">' in html


def test_missing_example_is_a_clear_error(tmp_path, capsys):
    from pipeline.cli import main

    rc = main(["table1", "-o", str(tmp_path / "out"), "--data", str(tmp_path / "nowhere")])
    assert rc == 2
    err = capsys.readouterr().err
    assert "generating_values.json" in err and "make_examples.py" in err
    assert not (tmp_path / "out").exists()  # nothing half-written


def test_table1_from_video(tmp_path, fake_simulator):
    pytest.importorskip("pipeline.extract", reason="stage one (pipeline.extract) not built yet")
    gen = _make_example(tmp_path / "data", video=True)
    rc, out = _run(tmp_path, "video", "--no-conf", "--closure", "0")
    df = pd.read_csv(out / "table1.csv")
    r = df.iloc[0]
    assert rc == 0, (out / "index.md").read_text()
    # geometry came from the calibration of the video, not from options
    assert abs(r["lambda"] / gen["lambda"] - 1) < 0.03
    assert abs(r["mu"] - gen["mu"]) <= 2 * r["mu_stderr"]
    assert abs(r["E"] - gen["E"]) <= 2 * r["E_stderr"]
    md = (out / "index.md").read_text()
    assert "stage one vs truth" in md
    ext = pd.read_csv(out / SOL / "l1_extracted.csv")
    assert {"frame", "t_s", "l1_m", "ok"} <= set(ext.columns)
    side = json.loads((out / SOL / "l1_extracted.json").read_text())
    assert side["t1_frame"] == 8  # 0.03 s of pre-T1 footage at 250 fps, found by stage one
    assert side["w"] == pytest.approx(math.sqrt(3.0), rel=0.01)


def test_error_budget_splits_model_and_stage_one():
    """stage-one part = video fit - exact fit; model part = exact fit / generating - 1."""
    from types import SimpleNamespace

    import pandas as pd

    from pipeline.commands.table1 import error_budget

    def fake(lam, mu, E, s=0.01):
        d = pd.DataFrame({"value": [lam, mu, E], "stderr": [s * lam, s * mu, s * E]},
                         index=["lambda", "mu", "E"])
        return SimpleNamespace(success=True, derived=d)

    gen = {"lambda": 1.0, "mu": 0.5, "E": 0.04}
    entry = SimpleNamespace(fit=fake(1.05, 0.49, 0.041), truth=gen)
    md, data = error_budget({"X": {"entry": entry, "truth_fit": fake(1.01, 0.5, 0.04)}})
    b = data["X"]["lambda"]
    assert b["model_fit_rel"] == pytest.approx(0.01)
    assert b["stage_one_rel"] == pytest.approx(0.04)
    assert b["total_rel"] == pytest.approx(b["model_fit_rel"] + b["stage_one_rel"])
    assert data["X"]["E"]["stage_one_rel"] == pytest.approx(0.025)
    assert "Error budget" in md and "| X | lambda" in md
    assert error_budget({"X": {"entry": entry, "truth_fit": None}}) == ("", {})


def _fake_shapes(model, theta, w, l0, sim_params, tau):
    """Straight films whose l1 follows the analytic stand-in (the replica's simulation)."""
    from simulator import Geometry

    geom = Geometry.symmetric(w)
    lf, l0_ = geom.l1_equilibrium_estimate(), geom.l0
    L = lf - (lf - l0_) * _shape(tau, model, theta["mu_hat"], theta["E_hat"])
    p = geom.pins
    out = []
    for x in L:
        vl, vr = np.array([-x / 2, 0.0]), np.array([x / 2, 0.0])
        out.append([np.array([vl, vr]), np.array([vl, p[0]]), np.array([vl, p[1]]),
                    np.array([vr, p[2]]), np.array([vr, p[3]])])
    return out, geom


def test_table1_from_video_with_closure(tmp_path, fake_simulator, monkeypatch):
    """The closure test end to end: replicas rendered (in worker processes), extracted and
    fitted; its errors reach table1.csv, the criteria, params.json and the report."""
    pytest.importorskip("pipeline.extract", reason="stage one (pipeline.extract) not built yet")
    import pipeline.closure as cl

    monkeypatch.setattr(cl, "_simulate_shapes", _fake_shapes)
    gen = _make_example(tmp_path / "data", video=True)
    rc, out = _run(tmp_path, "video", "--no-conf", "--closure", "2")
    assert rc == 0, (out / "index.md").read_text()
    r = pd.read_csv(out / "table1.csv").iloc[0]
    for k in ("lambda", "mu", "E"):
        assert np.isfinite(r[f"{k}_sys_err"]) and r[f"{k}_sys_err"] >= 0
        assert r[f"{k}_stderr"] == pytest.approx(math.hypot(r[f"{k}_stat_err"],
                                                            r[f"{k}_sys_err"]))
    assert r["mu_z"] == pytest.approx((r["mu"] - gen["mu"]) / r["mu_stderr"])
    assert r["mu_z_stat"] == pytest.approx((r["mu"] - gen["mu"]) / r["mu_stat_err"])
    pj = json.loads((out / SOL / "params.json").read_text())
    sysd = pj["inputs"]["systematics"]
    assert sysd["success"], sysd["message"]
    assert sysd["settings"]["n_replicas_analysed"] == 2
    # the replicas' truth is the run's fit, and their films are where the run's are
    assert sysd["truth"]["lambda"] == pytest.approx(pj["lambda"]["value"])
    assert sysd["settings"]["n_pre_t1_frames"] == 8
    for rep in sysd["settings"]["replicas"]:
        assert rep["w_measured"] == pytest.approx(math.sqrt(3.0), rel=0.01)
    assert pj["lambda"]["total_err"] >= pj["lambda"]["stderr"]
    md = (out / SOL / "report.md").read_text()
    assert "closure test" in md and "SYNTHETIC" in md
    assert "statistical and closure test" in (out / "table1.md").read_text()
