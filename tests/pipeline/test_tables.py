"""Table I assembly (pipeline.tables): column contract, unit mapping, criteria, printers.

The fits are built directly as FitResult objects with known numbers, so every mapping from a fit
to a table cell is checked exactly (no simulation needed).
"""

from __future__ import annotations

import io
import math

import numpy as np
import pandas as pd
import pytest

from pipeline.fit import FitResult
from pipeline.tables import (
    TABLE1_COLUMNS,
    Table1Entry,
    acceptance,
    determination,
    table1_latex,
    table1_markdown,
    table_one,
)
from simulator import units


def _fit(model: str, *, lam: float, lam_se: float, mu_hat: float = math.nan,
         mu_hat_se: float = math.nan, E_hat: float = math.nan, E_hat_se: float = math.nan,
         gamma_eq: float = 0.038, d1: float = 0.04, corr: float = 0.0, success: bool = True,
         aic: float = -100.0) -> FitResult:
    T = lam * d1 ** 2 / gamma_eq
    vals = {"T_lambda_s": (T, T * lam_se / lam)}
    if model != "vf":
        vals.update(mu_hat=(mu_hat, mu_hat_se), E_hat=(E_hat, E_hat_se))
    values = pd.DataFrame({"value": [v for v, _ in vals.values()],
                           "stderr": [s for _, s in vals.values()]},
                          index=pd.Index(list(vals), name="name"))
    values["vary"] = True
    values["rel_stderr"] = values["stderr"] / values["value"]
    values["determination"] = "good"
    der = {"lambda": (lam, lam_se, "Pa s/m"), "lambda_paper_Pa_s": (lam, lam_se, "Pa s")}
    if model != "vf":
        mu = mu_hat * lam
        mu_se = math.hypot(mu_hat_se * lam, mu_hat * lam_se)
        der.update(mu=(mu, mu_se, "Pa s/m"), E=(E_hat * gamma_eq, E_hat_se * gamma_eq, "N/m"),
                   mu_paper_mPa_m_s=(mu * d1 * 1e3, mu_se * d1 * 1e3, "mPa m s"),
                   E_paper_mN_m=(E_hat * gamma_eq * 1e3, E_hat_se * gamma_eq * 1e3, "mN/m"))
    derived = pd.DataFrame({"value": [v[0] for v in der.values()],
                            "stderr": [v[1] for v in der.values()],
                            "unit": [v[2] for v in der.values()]},
                           index=pd.Index(list(der), name="name"))
    names = list(vals)
    C = np.eye(len(names))
    if model != "vf":
        C[1, 2] = C[2, 1] = corr
    correl = pd.DataFrame(C, index=names, columns=names)
    empty = pd.DataFrame(columns=["t_s", "l1_norm", "l1_fit_norm", "residual"])
    return FitResult(model=model, method="joint", values=values, derived=derived,
                     correl=correl, success=success, message="test fit", chisqr=1.0,
                     redchi=1e-5, aic=aic, bic=aic + 10, ndata=100, nvarys=len(names),
                     nfev=10, data=empty, curve=pd.DataFrame(columns=["t_s", "l1_norm"]),
                     ci=None, region=None, inputs={})


def _truth(sol: str) -> dict:
    p = units.paper_dimensionless(sol)
    return {"lambda": p["lam"], "mu_hat": p["mu_hat"], "E_hat": p["E_hat"],
            "mu": p["mu_hat"] * p["lam"], "E": p["E_hat"] * p["gamma_eq"], "d1_m": p["d1"],
            "synthetic": True}


@pytest.fixture
def entries():
    sds = _fit("vfst", lam=0.74 * 1.02, lam_se=0.01, mu_hat=0.30, mu_hat_se=0.05, E_hat=1.2,
               E_hat_se=0.02, corr=0.95)
    sds_vf = _fit("vf", lam=1.0, lam_se=0.01, aic=-50.0)
    blg = _fit("vfst", lam=3.80 * 0.95, lam_se=0.05, mu_hat=1.39, mu_hat_se=0.01, E_hat=3.25,
               E_hat_se=0.5, gamma_eq=0.048)
    blg_vf = _fit("vf", lam=3.0, lam_se=0.05, gamma_eq=0.048)
    return [Table1Entry("SDS", sds, sds_vf, _truth("SDS")),
            Table1Entry("BLG", blg, blg_vf, _truth("BLG"))]


def test_columns_and_rows_exactly_as_specified(entries):
    df = table_one(entries)
    assert list(df.index) == ["SDS", "BLG"]
    assert df.index.name == "solution"
    assert tuple(df.columns[:6]) == TABLE1_COLUMNS == (
        "lambda", "lambda_stderr", "mu", "mu_stderr", "E", "E_stderr")
    # the CSV a user reads back has solution first, then the six columns
    buf = io.StringIO()
    df.to_csv(buf)
    back = pd.read_csv(io.StringIO(buf.getvalue()))
    assert list(back.columns[:7]) == ["solution", *TABLE1_COLUMNS]
    assert list(back["solution"]) == ["SDS", "BLG"]


def test_values_are_the_fits_in_si(entries):
    df = table_one(entries)
    r = df.loc["SDS"]
    assert r["lambda"] == pytest.approx(0.74 * 1.02)
    assert r["mu"] == pytest.approx(0.30 * 0.74 * 1.02)
    assert r["E"] == pytest.approx(1.2 * 0.038)
    assert r["E_stderr"] == pytest.approx(0.02 * 0.038)
    assert r["mu_hat"] == pytest.approx(0.30)
    assert r["corr_mu_hat_E_hat"] == pytest.approx(0.95)
    assert r["lambda_vf"] == pytest.approx(1.0)
    assert r["aic_vf"] == pytest.approx(-50.0) and r["aic_vfst"] == pytest.approx(-100.0)
    # the paper's Table I, and its SI reading: mu_paper = mu_hat*lam*d1 in mPa s
    assert r["paper_lambda"] == 0.74 and r["paper_mu_label"] == 9.96
    assert r["paper_mu"] == pytest.approx(9.96 / (0.04 * 1e3))  # = mu_hat * lam (Pa s/m)
    assert r["paper_E"] == pytest.approx(0.0428)
    assert r["paper_mu_hat"] == pytest.approx(0.336, abs=5e-4)
    assert df.loc["BLG", "paper_mu_hat"] == pytest.approx(1.39, abs=5e-3)
    assert r["gen_mu_paper_mPa_m_s"] == pytest.approx(9.96)
    assert df.loc["BLG", "gen_E"] == pytest.approx(0.156)


def test_acceptance_criteria(entries):
    df = table_one(entries)
    s, b = df.loc["SDS"], df.loc["BLG"]
    assert s["lambda_rel_error"] == pytest.approx(0.02)
    assert bool(s["lambda_ok"]) is True
    assert b["lambda_rel_error"] == pytest.approx(-0.05)
    assert bool(b["lambda_ok"]) is False
    # SDS mu: (0.30*0.7548 - 0.249)/se
    mu, se = s["mu"], s["mu_stderr"]
    assert s["mu_z"] == pytest.approx((mu - 0.249) / se)
    assert s["mu_z"] == pytest.approx(-0.596, abs=1e-3)
    assert bool(s["mu_ok"]) is True
    # SDS E: (1.2 - 1.1263)/0.02 = 3.7 sigma -> fails; BLG E exact -> passes
    assert bool(s["E_ok"]) is False and bool(b["E_ok"]) is True
    assert bool(s["vf_lambda_larger"]) is True
    assert bool(b["vf_lambda_larger"]) is False  # 3.0 < 3.61


def test_acceptance_without_truth_is_not_judged():
    out = acceptance({"lambda": 1.0, "lambda_stderr": 0.1, "mu": 0.3, "mu_stderr": 0.1,
                      "E": 0.04, "E_stderr": 0.01})
    assert out["lambda_ok"] is None and out["mu_ok"] is None and out["E_ok"] is None
    assert out["vf_lambda_larger"] is None
    assert math.isnan(out["lambda_rel_error"])


def test_failed_fit_gives_nan_row_not_numbers(entries):
    bad = _fit("vfst", lam=0.5, lam_se=0.1, mu_hat=0.3, mu_hat_se=0.1, E_hat=1.0,
               E_hat_se=0.1, success=False)
    df = table_one([Table1Entry("SDS", bad, None, _truth("SDS")), entries[1]])
    assert not df.loc["SDS", "success"]
    assert math.isnan(df.loc["SDS", "lambda"]) and math.isnan(df.loc["SDS", "mu"])
    assert df.loc["SDS", "lambda_ok"] is None
    md = table1_markdown(df)
    assert "FAILED" in md


def test_determination_words():
    assert determination(1.0, 0.01) == "good"
    assert determination(1.0, 0.10) == "fair"
    assert determination(1.0, 0.50) == "poor"
    assert determination(1.0, math.nan) == "unknown"


def test_markdown_and_latex_side_by_side(entries):
    df = table_one(entries)
    md = table1_markdown(df, synthetic=True)
    assert "SYNTHETIC" in md
    assert md.count("| SDS | ") >= 3 and md.count("| BLG | ") >= 3  # fit, generating, paper
    assert "paper, Table I" in md and "generating (synthetic truth)" in md
    # criteria reported honestly: BLG lambda is 5 % off -> FAIL must appear
    crit = md.split("## Replication criteria")[1].split("##")[0]
    assert "BLG: λ within 3 % of the generating value: FAIL (-5.00 %)" in crit
    assert "SDS: λ within 3 % of the generating value: PASS (+2.00 %)" in crit
    assert "correlated (r = +0.95)" in md
    assert "Pa·s/m" in md and "mu_hat*lambda*d1" in md
    tex = table1_latex(df)
    assert tex.count("\\begin{") == tex.count("\\end{") == 2
    assert tex.count("{") == tex.count("}")
    assert tex.count("\\hline") == 4  # header top/bottom + one per solution
    assert "$9.96 \\pm 0.02$" in tex and "$156 \\pm 0.02$" in tex
    assert "SYNTHETIC" in tex
    # every body row has 7 cells
    rows = [ln for ln in tex.splitlines() if ln.endswith("\\\\")]
    assert all(ln.count("&") == 6 for ln in rows)
