"""The paper's figures: each claim is tested on the figure's own data (quick grids).

Physics oracles here: the cosine-series diffusion solution (fig_diff1, second-order
convergence), conservation of molecules per film without transfer (fig_r1) and in total with
transfer (fig_r2, fig_r3: Gamma_f = L_total(0)/L_total(final), gamma_f = 1 - E ln(L0/Lf)),
Plateau's 120 degrees, and the orderings/monotonicities the paper states.
"""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest

from pipeline import figures as F
from pipeline import figures_diff1 as D
from pipeline import figures_sims as S


@pytest.fixture(scope="module")
def cache(tmp_path_factory):
    return tmp_path_factory.mktemp("figcache")


@pytest.fixture(scope="module")
def written(tmp_path_factory, cache):
    out = tmp_path_factory.mktemp("figs") / "figures"
    cfg = F.FigureConfig(quick=True, cache_dir=cache, n_workers=2, progress=False)
    results = {r.name: r for r in F.write_figures(out, cfg)}
    return out, results


def _verdicts(results, name):
    return results[name].verdicts


def test_every_figure_written_with_index(written):
    out, results = written
    assert set(results) == set(F.FIGURES)
    for n in F.FIGURES:
        assert (out / f"{n}.png").stat().st_size > 5000
        df = pd.read_csv(out / f"{n}.csv")
        assert len(df) > 0
    md = (out / "index.md").read_text()
    html = (out / "index.html").read_text()
    for n, r in results.items():
        assert f"## {n}" in md and f"src='{n}.png'" in html
        for v in r.verdicts:
            assert v.status in (F.AGREES, F.DISAGREES, F.PARTLY, F.UNTESTED)
            assert v.claim.replace("|", "\\|") in md
    assert "inversely proportional to $\\hat E$" in md
    assert "build failed" not in md
    assert not [p for p in out.parent.iterdir() if p.name.startswith(".figures")]


def test_analytic_diffusion_series():
    a = D.cosine_coefficients()
    x = np.linspace(0, 1, 101)
    assert np.allclose(D.diffusion_solution(x, 0.0, 1.0, a), D.gamma0(x), atol=1e-6)
    # mass is the k = 0 mode and is conserved; t -> infinity gives the uniform mean
    assert np.isclose(a[0], D.BASE + D.AMP * D.SIGMA * math.sqrt(2 * math.pi), rtol=1e-6)
    assert np.allclose(D.diffusion_solution(x, 10.0, 1.0, a), a[0], atol=1e-12)
    cells = D.gamma0_cell_means(np.linspace(0, 1, 11))
    assert np.isclose(cells.mean(), a[0], rtol=1e-12)


def test_fig_diff1_marangoni_is_diffusion(written):
    _, results = written
    mx = results["fig_diff1"].extra["max"]
    errs = {}
    for n, g in mx.groupby("n_seg"):
        m = g.t >= 1e-3
        errs[n] = float(np.max(np.abs(g.Gamma_max[m] - g.Gamma_max_exact[m])
                               / g.Gamma_max_exact[m]))
        assert np.max(np.abs(g.N_total - g.N_total.iloc[0])) < 1e-12
    (n1, e1), (n2, e2) = sorted(errs.items())
    assert e2 < 0.01
    order = math.log(e1 / e2) / math.log(n2 / n1)
    assert 1.7 < order < 2.5
    prof = results["fig_diff1"].data
    last = prof[(prof.n_seg == n2) & (prof.t == prof.t.max())]
    assert np.max(np.abs(last.Gamma - last.Gamma_exact)) < 0.01
    assert _verdicts(results, "fig_diff1")[0].status == F.AGREES


def test_fig_U6_bis_shrinking_films_curve_then_straighten(written):
    _, results = written
    d = results["fig_U6_bis"].data
    assert len(d.t.unique()) == 4 and set(d.film) >= {"l1", "right-top"}
    assert (d.Gamma_seg.dropna() > 0).all()
    sag = [S.sagitta(g[["x", "y"]].to_numpy()) for (_, f), g in d.groupby(["t", "film"])
           if f != "l1"]
    assert max(sag) > 1e-3
    assert _verdicts(results, "fig_U6_bis")[0].status == F.AGREES


def test_fig_U6_model_ordering(written):
    _, results = written
    s = results["fig_U6"].extra["summary"].set_index("run")
    assert s.success.all()
    assert abs(s.alpha_final["DS, E=0"] - 60) < 1e-3 and s.alpha_final["DS, E=1"] < 45
    assert s.t80["VF"] < s.t80["ST"] < s.t80["VF+ST"]
    for run in ("ST", "VF", "VF+ST", "VF+ST, E=0"):
        assert abs(s.alpha_final[run] - 60) < 0.01
        assert abs(s.l1_final[run] - (math.sqrt(3) - 1 / math.sqrt(3))) < 1e-4
    # VF+ST at E = 0 tends to VF as h -> 0 (first order: the discrete vertex drag's
    # tangential surface-drag term scales with the segment length)
    c = results["fig_U6"].data
    fine = S._l1_gap(c[c.run == "VF"], c[c.run == "VF+ST, E=0"])
    co = results["fig_U6"].extra["coarse_summary"]
    assert co.success.all() and set(co.run) == {"VF", "VF+ST, E=0"}
    v = _verdicts(results, "fig_U6")[5]
    order = float(v.measured.rsplit("order", 1)[1])
    assert fine / s.l1_final["VF"] < 1e-3 or 0.7 < order
    assert v.status == F.AGREES


def test_fig_r1_no_transfer(written, cache):
    _, results = written
    s = results["fig_r1"].extra["summary"].sort_values("mu_hat")
    c = results["fig_r1"].data
    assert s.success.all()
    assert ((s.alpha_final - 60).abs() > 10).all()
    assert (s.Gamma1_final < 1).all() and (s.Gamma2_final > 1).all()
    assert (s.gamma1_final > 1).all() and (s.gamma2_final < 1).all()
    # no transfer: each film keeps its molecules, so Gamma1_mean * l1 = l0 at all times
    # to round-off (the CSV keeps recorded steps, not interpolated values)
    assert np.allclose(c.Gamma1_mean * c.l1, S._l0(), rtol=1e-10)
    cfg = F.FigureConfig(quick=True, cache_dir=cache, n_workers=1, progress=False)
    df = S.run_points(S._r_points(cfg, "r1")[0], cfg)
    assert df.cached.all()
    for r in df.result:
        assert np.allclose(r.columns["Gamma1_mean"] * r.columns["l1"], S._l0(), rtol=1e-10)
    # and the equilibrium is set by the molecules per film, not by mu_hat
    assert np.ptp(s.l1_final) < 1e-4 * s.l1_final.mean()
    assert S._increasing(s.t80)
    v = _verdicts(results, "fig_r1")
    assert v[0].status == F.AGREES and v[4].status == F.PARTLY
    plateau = math.sqrt(3) - 1 / math.sqrt(3)
    assert (s.l1_final - S._l0() < 0.2 * (plateau - S._l0())).all()  # "lack of stretch"
    assert v[5].status == F.AGREES


def test_fig_r2_transfer_plateau_and_conservation(written):
    _, results = written
    s = results["fig_r2"].extra["summary"].sort_values("mu_hat")
    assert s.success.all()
    assert ((s.alpha_final - 60).abs() < 0.01).all()
    assert (s.L_total_final < s.L_total_0).all()
    assert (s.Gamma1_final > 1).all()
    assert np.allclose(s.Gamma1_final, s.Gamma2_final, atol=1e-5)
    assert np.allclose(s.Gamma1_final, s.L_total_0 / s.L_total_final, rtol=1e-5)
    assert S._increasing(s.t80) and S._increasing(s.t99)
    c = results["fig_r2"].data
    for _, g in c.groupby("mu_hat"):
        assert g.Gamma1_mean.min() < 0.99 and g.Gamma1_mean.iloc[-1] > 1
    assert all(v.status == F.AGREES for v in _verdicts(results, "fig_r2"))


def test_fig_r3_final_tension_is_conservation_not_inverse(written):
    _, results = written
    s = results["fig_r3"].extra["summary"].sort_values("E_hat")
    assert s.success.all()
    assert S._increasing(s.t80)
    pred = 1 - s.E_hat * np.log(s.L_total_0 / s.L_total_final)
    assert np.allclose(s.gamma1_final, pred, atol=1e-5)
    assert np.allclose(s.gamma1_final, s.gamma2_final, atol=1e-5)
    prod = s.gamma1_final * s.E_hat
    assert prod.max() / prod.min() > 2  # not inversely proportional to E_hat
    c = results["fig_r3"].data
    assert np.allclose(c.groupby("E_hat").gamma1_mean.first(), 1.0, atol=1e-12)
    v = _verdicts(results, "fig_r3")
    assert v[0].status == (F.AGREES if S._increasing(s.t99) else F.PARTLY)
    assert v[1].status == F.DISAGREES
    assert v[3].status == F.DISAGREES


def test_fig_E1_t80_linear_in_mu(written):
    out, results = written
    d = pd.read_csv(out / "fig_E1.csv")
    assert d.success.all()
    piv = d.pivot(index="E_hat", columns="mu_hat", values="t80")
    assert np.all(np.diff(piv.to_numpy(), axis=1) > 0)
    assert np.all(np.diff(piv.to_numpy(), axis=0) > 0)
    r2s = {}
    for e, row in piv.iterrows():
        r2s[e] = S.linear_fit(piv.columns.to_numpy(), row.to_numpy())[2]
        assert r2s[e] > 0.95
        if e >= 1:  # strongly linear once elasticity matters (weakly concave at E = 0.1)
            assert r2s[e] > 0.999
    v = _verdicts(results, "fig_E1")[1]
    assert v.status == (F.AGREES if min(r2s.values()) > 0.99 else F.PARTLY)
    # the E1 grid and fig_r2 share runs through the cache: identical t80
    t80_r2 = results["fig_r2"].extra["summary"].set_index("mu_hat").t80
    assert np.allclose(piv.loc[1.0].to_numpy(), t80_r2.loc[piv.columns].to_numpy(), rtol=0)


def test_linear_fit_and_sagitta_oracles():
    k, c, r2 = S.linear_fit([0, 1, 2], [1, 3, 5])
    assert (k, c, r2) == pytest.approx((2, 1, 1))
    assert S.linear_fit([0, 1, 2], [0, 1, 0])[2] == pytest.approx(0)
    th = np.linspace(0, math.pi, 201)
    arc = np.column_stack([np.cos(th), np.sin(th)])
    assert S.sagitta(arc) == pytest.approx(1.0)
    assert S.sagitta(np.array([[0, 0], [1, 1], [2, 2.0]])) == pytest.approx(0, abs=1e-15)


def test_broken_figure_does_not_stop_the_others(tmp_path, cache, monkeypatch):
    out = tmp_path / "figs"
    out.mkdir()
    (out / "old.txt").write_text("previous report")
    (out / ".foamt1-output").write_text("")  # (a folder foamt1 wrote: it may be replaced)

    def boom(cfg):
        raise RuntimeError("synthetic failure")

    real = F._builders

    def builders():
        b = real()
        b["fig_r1"] = boom
        return b

    monkeypatch.setattr(F, "_builders", builders)
    cfg = F.FigureConfig(quick=True, cache_dir=cache, n_workers=1, progress=False)
    done = F.write_figures(out, cfg, names=("fig_r1", "fig_E1"))
    assert [r.name for r in done] == ["fig_E1"]
    assert (out / "fig_E1.png").exists() and not (out / "fig_r1.png").exists()
    assert not (out / "old.txt").exists()  # replaced as a whole
    md = (out / "index.md").read_text()
    assert "fig_r1 | build failed: RuntimeError: synthetic failure" in md


def test_cli_figures_quick_subset(tmp_path, cache, capsys):
    from pipeline.cli import main

    out = tmp_path / "f"
    rc = main(["figures", "--quick", "--only", "fig_E1,fig_r3", "--workers", "1",
               "--no-progress", "--cache-dir", str(cache), "-o", str(out)])
    assert rc == 0
    assert sorted(p.name for p in out.glob("*.png")) == ["fig_E1.png", "fig_r3.png"]
    err = capsys.readouterr().err
    assert "fig_r3:" in err and "2/2 figures" in err
    assert main(["figures", "--only", "fig_x", "-o", str(out)]) == 2
    assert "unknown figures" in capsys.readouterr().err


def test_verdicts_discriminate_models(tmp_path):
    # the reconstructed DS model keeps Gamma = 1 on the lateral films and ignores mu_hat, so
    # the VF+ST claims of fig_r2 / fig_E1 must come out as disagreements, not agreements
    cfg = F.FigureConfig(quick=True, model="ds", cache_dir=tmp_path, n_workers=1,
                         progress=False)
    r2 = F.build_figure("fig_r2", cfg)
    assert [v.status for v in r2.verdicts][:2] == [F.DISAGREES, F.DISAGREES]
    e1 = F.build_figure("fig_E1", cfg)
    assert e1.verdicts[0].status == F.DISAGREES  # DS: t80 independent of mu_hat, falls with E
    assert e1.data.model.eq("ds").all()
