"""`foamt1 run` end to end on SYNTHETIC CSVs (DS model: fast)."""

import json

import numpy as np
import pandas as pd
import pytest

import simulator as sim
from pipeline.cli import main


def _csv(path, E_hat=0.7, T=0.05, w=1.8, seed=0):
    r = sim.simulate("ds", sim.Params(E_hat=E_hat), sim.Geometry.symmetric(w))
    t = np.arange(-0.04, 1.0, 1 / 200)
    rng = np.random.default_rng(seed)
    l1 = 0.04 * np.interp(np.maximum(t, 0) / T, r.t, r.l1) + rng.normal(0, 3e-5, t.size)
    l1[t < 0] = np.nan
    pd.DataFrame({"t_s": t, "l1_m": l1}).to_csv(path, index=False)
    return path


def test_single_csv(tmp_path):
    src = _csv(tmp_path / "sds.csv")
    rc = main(["run", str(src), "--gamma-eq", "0.038", "--d2", "0.072", "--model", "ds",
               "--region-n", "15", "--cache-dir", "none", "-o", str(tmp_path / "out")])
    assert rc == 0
    js = json.loads((tmp_path / "out" / "params.json").read_text())
    assert js["success"] and js["model"] == "ds"
    # DS's E_hat is poorly determined once t0 is free (flat profile): the truth must lie in the
    # reported 99.7 % region, whatever the point estimate
    lo, hi = js["region_997"]["E_hat"]
    assert lo <= 0.7 <= hi and hi / lo < 4
    assert js["inputs"]["w"] == pytest.approx(1.8)


def test_batch_one_bad_input_does_not_stop_the_rest(tmp_path):
    a = _csv(tmp_path / "a.csv", w=1.6)
    b = _csv(tmp_path / "b.csv", w=1.6, seed=1)
    bad = tmp_path / "bad.csv"
    bad.write_text("time,length\n0,1\n")
    rc = main(["run", str(a), str(bad), str(b), "--gamma-eq", "0.038", "--w", "1.6",
               "--model", "ds", "--no-conf", "--global", "--cache-dir", "none",
               "-o", str(tmp_path / "out")])
    assert rc == 1  # something failed
    s = pd.read_csv(tmp_path / "out" / "summary.csv")
    st = dict(zip(s["name"], s["status"], strict=True))
    assert st == {"a": "ok", "bad": "failed", "b": "ok", "global": "ok"}
    msg = s.set_index("name").loc["bad", "message"]
    assert "columns found" in msg and "bad.csv" in msg
    for d in ("a", "b", "global"):
        assert (tmp_path / "out" / d / "report.html").is_file()


def test_missing_geometry_is_a_clean_error(tmp_path, capsys):
    src = _csv(tmp_path / "x.csv")
    rc = main(["run", str(src), "--gamma-eq", "0.038", "--model", "ds", "--cache-dir", "none",
               "-o", str(tmp_path / "out")])
    assert rc == 2
    assert "--d2" in capsys.readouterr().err
    rc = main(["run", str(src), "--gamma-eq", "-1", "--d2", "0.07", "--model", "ds",
               "-o", str(tmp_path / "out2")])
    assert rc == 2
    assert "gamma_eq" in capsys.readouterr().err
