"""The bundled SYNTHETIC examples (data/) and the script that makes them (data/make_examples.py).

Checks on the committed files: labelled synthetic, generated at Table I's values (through
simulator.units), CSV noise as stated, times counted from the T1 frame, small. Checks on the
script: deterministic (same seed -> byte-identical CSV) with a tiny configuration.
"""

from __future__ import annotations

import importlib.util
import json
import math
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from simulator import units

DATA = Path(__file__).resolve().parents[2] / "data"
SOLS = {"SDS": "sds", "BLG": "blg"}


def _load_script():
    spec = importlib.util.spec_from_file_location("make_examples", DATA / "make_examples.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_readme_says_synthetic():
    text = (DATA / "README.md").read_text(encoding="utf-8")
    assert "ALL SYNTHETIC" in text and "make_examples.py" in text
    for v in ("0.74", "3.80", "0.33649", "1.39474", "1.12632", "3.25", "0.038", "0.048"):
        assert v in text


@pytest.mark.parametrize("sol", list(SOLS))
def test_generating_values_are_table_one(sol):
    d = DATA / SOLS[sol]
    g = json.loads((d / "generating_values.json").read_text())
    p = units.paper_dimensionless(sol)
    assert g["synthetic"] is True and "SYNTHETIC" in g["what"]
    assert g["model"] == "vfst" and g["solution"] == sol
    assert g["lambda"] == pytest.approx(p["lam"], rel=1e-12)
    assert g["mu_hat"] == pytest.approx(p["mu_hat"], rel=1e-12)
    assert g["E_hat"] == pytest.approx(p["E_hat"], rel=1e-12)
    assert g["gamma_eq"] == p["gamma_eq"] and g["d1_m"] == p["d1"]
    assert g["T_lambda_s"] == pytest.approx(units.t_lambda(p["lam"], p["d1"], p["gamma_eq"]))
    assert g["mu_paper_mPa_m_s"] == pytest.approx(units.PAPER_TABLE_I[sol]["mu_label"])
    assert g["E_paper_mN_m"] == pytest.approx(units.PAPER_TABLE_I[sol]["E_label"])
    assert g["w"] == pytest.approx(math.sqrt(3.0)) and g["d2_m"] == pytest.approx(
        math.sqrt(3.0) * 0.04)
    # the simulated relaxation reached its equilibrium length, w - 1/sqrt(3) d1
    assert g["l1_final_m"] == pytest.approx((math.sqrt(3) - 1 / math.sqrt(3)) * 0.04, rel=1e-4)
    side = json.loads((d / (g["video"] + ".synthetic.json")).read_text())
    assert side["synthetic"] is True
    assert side["t1_frame"] == g["t1_frame"] > 0  # a pre-T1 phase: the T1 frame must be found


def test_sds_filmed_fast_blg_slower():
    gs = {s: json.loads((DATA / f / "generating_values.json").read_text())
          for s, f in SOLS.items()}
    # frames per T_lambda and the fraction of a second SDS needs to reach 99 %
    assert gs["SDS"]["fps"] >= 500 and 100 <= gs["BLG"]["fps"] < gs["SDS"]["fps"]
    assert gs["SDS"]["time_to_0.99_s"] < 0.2 < gs["BLG"]["time_to_0.99_s"]
    assert gs["SDS"]["look"] != gs["BLG"]["look"]


@pytest.mark.parametrize("sol", list(SOLS))
def test_video_frame_count_and_csv_noise(sol):
    import cv2

    from pipeline.inputs import read_l1_csv

    d = DATA / SOLS[sol]
    g = json.loads((d / "generating_values.json").read_text())
    cap = cv2.VideoCapture(str(d / g["video"]))
    try:
        assert cap.isOpened()
        n = int(cap.get(cv2.CAP_PROP_FRAME_COUNT))
        w = int(cap.get(cv2.CAP_PROP_FRAME_WIDTH))
    finally:
        cap.release()
    assert n == g["n_frames"] and w == g["width_px"]
    truth = pd.read_csv(d / (g["video"] + ".truth.csv"))
    assert len(truth) == g["n_frames"]
    csv = pd.read_csv(d / g["csv"])
    inp = read_l1_csv(d / g["csv"])
    assert inp.meta["w"] == pytest.approx(g["w"]) and inp.meta["t1_frame"] == g["t1_frame"]
    # times: frames counted from the first post-T1 frame
    np.testing.assert_allclose(csv["t_s"], (csv["frame"] - g["t1_frame"]) / g["fps"],
                               atol=1e-12)
    m = csv.merge(truth[["frame", "l1_m", "t_s"]], on="frame", suffixes=("", "_truth"))
    assert len(m) == len(csv)
    # exact truth time is later by the sub-frame T1 offset (truth CSV has 9 digits)
    np.testing.assert_allclose(m["t_s_truth"] - m["t_s"], g["t1_between_frames_offset_s"],
                               atol=2e-8)
    e = (m["l1_m"] - m["l1_m_truth"]).to_numpy()
    sig = g["csv_noise_m"]
    assert sig == pytest.approx(g["csv_noise_px"] / g["px_per_m"])
    assert np.std(e) == pytest.approx(sig, rel=0.15)
    assert abs(np.mean(e)) < 4 * sig / math.sqrt(e.size)
    np.testing.assert_allclose(csv["l1_err_m"], sig)


def test_committed_files_are_small():
    # 11.6 MB of videos + 2.5 MB of surrogate nodes (183 curves: the fits, their regions and
    # the closure replicas' fits) in session 3
    total = sum(p.stat().st_size for p in DATA.rglob("*") if p.is_file())
    assert total < 16e6, f"data/ holds {total / 1e6:.1f} MB"


def test_script_is_deterministic(tmp_path, monkeypatch):
    mod = _load_script()
    tiny = dict(mod.EXAMPLES["sds"], fps=120.0, duration_T=4.0, pre_t1_s=0.02, width_px=96,
                codec="png-folder", ext="")
    monkeypatch.setitem(mod.EXAMPLES, "sds", tiny)
    g1 = mod.make_example("sds", tmp_path / "a", progress=False)
    g2 = mod.make_example("sds", tmp_path / "b", progress=False)
    a = (tmp_path / "a" / "sds" / "sds_synthetic_l1.csv").read_bytes()
    b = (tmp_path / "b" / "sds" / "sds_synthetic_l1.csv").read_bytes()
    assert a == b
    g1.pop("sim_wall_s")
    g2.pop("sim_wall_s")
    assert g1 == g2
    frames = sorted((tmp_path / "a" / "sds" / "sds_synthetic").glob("*.png"))
    assert len(frames) == g1["n_frames"] == g1["t1_frame"] + math.ceil(
        4.0 * g1["T_lambda_s"] * 120.0)


@pytest.mark.parametrize("sol", list(SOLS))
def test_bundled_truth_is_the_current_simulator(sol):
    """The bundled videos must show what today's simulator computes at the generating values.

    (They were once made with an older vertex-drag rule and differed by up to 0.87 px, which
    alone biased the fitted lambda by several per cent.) Rerun ``python data/make_examples.py``
    when this fails after a change of the physics.
    """
    from simulator import Geometry, Params, simulate

    key = SOLS[sol]
    g = json.loads((DATA / key / "generating_values.json").read_text())
    truth = pd.read_csv(DATA / key / f"{Path(g['video']).name}.truth.csv")
    post = truth[truth["phase"] == "post_t1"]
    r = simulate("vfst", Params(mu_hat=g["mu_hat"], E_hat=g["E_hat"], rtol=1e-5),
                 Geometry.symmetric(g["w"], g["l0_d1"]))
    l1 = np.interp(post["t_s"].to_numpy() / g["T_lambda_s"], r.t, r.l1) * g["d1_m"]
    err_px = (l1 - post["l1_m"].to_numpy()) * g["px_per_m"]
    assert np.max(np.abs(err_px)) < 0.05, f"max {np.max(np.abs(err_px)):.3f} px"
