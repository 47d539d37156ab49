"""Reports: every file written, HTML self-contained, failure said plainly, atomic writes."""

import json

import numpy as np
import pandas as pd
import pytest

import simulator as sim
from pipeline.fit import fit_l1
from pipeline.report import write_report


@pytest.fixture(scope="module")
def result():
    r = sim.simulate("ds", sim.Params(E_hat=0.7), sim.Geometry.symmetric(1.8))
    t = np.arange(0, 1.0, 1 / 200)
    rng = np.random.default_rng(0)
    l1 = 0.04 * np.interp(t / 0.05, r.t, r.l1) + rng.normal(0, 2e-5, t.size)
    df = pd.DataFrame({"t_s": t, "l1_m": l1})  # SYNTHETIC
    return fit_l1(df, gamma_eq=0.038, d1_m=0.04, w=1.8, model="ds", region_n=7)


def test_all_files_and_offline_html(tmp_path, result):
    out = write_report(result, tmp_path / "rep", title="synthetic DS")
    names = {p.name for p in out.iterdir()}
    assert {"params.json", "report.html", "report.md", "fit.png", "region.png",
            "fitted_curve.csv", "data_fit.csv", "fit_report.txt"} <= names
    page = (out / "report.html").read_text()
    assert page.count("data:image/png;base64,") == 2
    assert "http://" not in page and "https://" not in page and "src=\"fit.png" not in page
    assert "Pa·s/m" in page and "mu_hat = 0.336" in page  # units convention in every report
    js = json.loads((out / "params.json").read_text())
    assert {"T_lambda_s", "lambda", "mu_hat", "E_hat", "mu", "E", "correlations", "redchi",
            "method", "model", "inputs", "versions"} <= set(js)
    assert js["E_hat"]["value"] == pytest.approx(result.values.loc["E_hat", "value"])
    curve = pd.read_csv(out / "fitted_curve.csv")
    assert list(curve.columns) == ["t_s", "l1_norm"] and len(curve) > 100
    md = (out / "report.md").read_text()
    assert "![" in md and "fit.png" in md and "## Reading" in md


def test_failed_fit_report_says_so(tmp_path, result):
    from pipeline.fit import _failed

    bad = _failed("vfst", "joint", "fit failed (SurrogateError: no equilibrium); tried: x",
                  {"where": "a.csv"})
    out = write_report(bad, tmp_path / "bad")
    md = (out / "report.md").read_text()
    assert "THE FIT FAILED" in md and "tried" in md
    assert json.loads((out / "params.json").read_text())["success"] is False
    assert not (out / "fit.png").exists()


def test_write_is_atomic(tmp_path, result, monkeypatch):
    out = write_report(result, tmp_path / "rep")
    before = (out / "params.json").read_text()

    def boom(*a, **k):
        raise OSError("disk full")

    monkeypatch.setattr(pd.DataFrame, "to_csv", boom)
    with pytest.raises(OSError, match="disk full"):
        write_report(result, tmp_path / "rep", title="second")
    assert (out / "params.json").read_text() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["rep"]  # no half-written leftovers


def test_comparison_table_with_aic(tmp_path, result):
    from dataclasses import replace

    other = replace(result, model="vf", aic=result.aic + 50.0, bic=result.bic + 50.0)
    out = write_report(result, tmp_path / "cmp", comparisons=[other])
    md = (out / "report.md").read_text()
    assert "## Model comparison" in md and "| vf |" in md and "AIC" in md
    assert (out / "params_vf.json").is_file()
