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


def test_batch_one_bad_input_does_not_stop_the_rest(tmp_path, capsys):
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
    err = capsys.readouterr().err
    assert err.count("not fitted") == 1 and "3 of 4 fit(s) ok" in err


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


def test_video_input_goes_through_stage_one(tmp_path, monkeypatch, capsys):
    # stage one replaced by a stand-in that writes a real stage-one table (l1table format) with
    # calibration in its sidecar: checks the hand-over (sidecar geometry, overlay, notes)
    import pipeline.extract
    import pipeline.overlay
    from pipeline.l1table import L1_COLUMNS, write_l1_csv

    src = pd.read_csv(_csv(tmp_path / "truth.csv", w=1.6))
    n = len(src)
    table = pd.DataFrame({c: np.nan for c in L1_COLUMNS}, index=range(n))
    table["frame"] = np.arange(n)
    table["t_s"] = src["t_s"]
    table["l1_m"] = src["l1_m"]
    table["l1_px"] = src["l1_m"] * 5000.0
    table["ok"] = src["l1_m"].notna()
    table["flags"] = np.where(table["ok"], "", "pre_t1")
    meta = {"px_per_m": 5000.0, "d1_m": 0.04, "d2_m": 0.064, "w": 1.6, "fps": 200.0,
            "t1_frame": 8, "t1_time_s": 0.0, "source": "fake.avi", "n_frames": n,
            "foamt1_version": "test"}

    class Fake:
        message = "stand-in stage one"
        meta = {"warnings": ["the container's frame time stamps are uneven (stand-in)"]}

        def write(self, path):
            return write_l1_csv(table, path, meta)

    calls = {}

    def fake_extract(path, calibration=None, **kw):
        calls["extract"] = (path, kw)
        return Fake()

    def fake_overlay(frames, result, path, **kw):
        from pathlib import Path

        Path(path).write_bytes(b"\x89PNG\r\n\x1a\n" + b"0" * 16)
        return Path(path)

    monkeypatch.setattr(pipeline.extract, "extract", fake_extract)
    monkeypatch.setattr(pipeline.overlay, "overlay_strip", fake_overlay)
    video = tmp_path / "run1.avi"
    video.write_bytes(b"not really a video")
    rc = main(["run", str(video), "--gamma-eq", "0.038", "--model", "ds", "--no-conf",
               "--fps", "200", "--cache-dir", "none", "-o", str(tmp_path / "out")])
    assert rc == 0
    # stage one's warnings reach the terminal, not only the report (H34)
    assert "warning: the container's frame time stamps are uneven" in capsys.readouterr().err
    assert calls["extract"][1]["fps"] == 200.0
    js = json.loads((tmp_path / "out" / "params.json").read_text())
    assert js["inputs"]["w"] == pytest.approx(1.6)  # from the stage-one sidecar
    assert any("stand-in stage one" in n for n in js["notes"])
    assert (tmp_path / "out" / "overlay.png").is_file()
    assert "overlay.png" in (tmp_path / "out" / "report.md").read_text()


def test_output_folder_that_is_not_a_report_is_never_replaced(tmp_path, monkeypatch, capsys):
    """`-o` replaces its folder as a whole: a folder holding the user's data (here the input
    itself, and another file) must be refused before any work, and left as it was."""
    exp = tmp_path / "exp"
    exp.mkdir()
    src = _csv(exp / "run1.csv")
    (exp / "notes.txt").write_text("lab notes")
    args = ["--gamma-eq", "0.038", "--d2", "0.072", "--model", "ds", "--no-conf",
            "--cache-dir", "none"]
    assert main(["run", str(src), *args, "-o", str(exp)]) == 2
    assert "not written by foamt1" in capsys.readouterr().err
    other = _csv(tmp_path / "other.csv")
    assert main(["run", str(other), *args, "-o", str(exp)]) == 2
    assert sorted(p.name for p in exp.iterdir()) == ["notes.txt", "run1.csv"]
    monkeypatch.chdir(exp)
    assert main(["run", str(other), *args, "-o", "."]) == 2
    assert "current folder" in capsys.readouterr().err
    assert sorted(p.name for p in exp.iterdir()) == ["notes.txt", "run1.csv"]
    # an input saved into a previous report's folder
    rep = tmp_path / "rep"
    assert main(["run", str(other), *args, "-o", str(rep)]) == 0
    inside = _csv(rep / "new_run.csv")
    assert main(["run", str(inside), *args, "-o", str(rep)]) == 2
    assert "inside the output folder" in capsys.readouterr().err
    assert inside.is_file()


def test_a_failed_input_keeps_the_previous_report(tmp_path):
    src = _csv(tmp_path / "a.csv")
    out = tmp_path / "out"
    args = ["--gamma-eq", "0.038", "--d2", "0.072", "--model", "ds", "--no-conf",
            "--cache-dir", "none", "-o", str(out)]
    assert main(["run", str(src), *args]) == 0
    before = (out / "params.json").read_text()
    assert (out / ".foamt1-output").is_file()
    bad = tmp_path / "bad.csv"
    bad.write_text("time,length\n0,1\n")
    assert main(["run", str(bad), *args]) == 2
    assert (out / "params.json").read_text() == before
    assert not (out / "FAILED.txt").exists()
    # a good input replaces it (the folder is foamt1's)
    assert main(["run", str(_csv(tmp_path / "b.csv", seed=3)), *args]) == 0
    assert (out / "params.json").read_text() != before
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".out.")]


def test_synthetic_input_is_labelled_in_the_report(tmp_path):
    src = _csv(tmp_path / "s.csv")
    df = pd.read_csv(src)
    df["flags"] = "synthetic"
    df.to_csv(src, index=False)
    out = tmp_path / "out"
    assert main(["run", str(src), "--gamma-eq", "0.038", "--d2", "0.072", "--model", "ds",
                 "--no-conf", "--cache-dir", "none", "-o", str(out)]) == 0
    md = (out / "report.md").read_text()
    assert md.startswith("# foamt1: s (SYNTHETIC data)") and "not a measurement" in md


@pytest.mark.parametrize("opts, where", [
    (["--gamma-eq", "38"], "--gamma-eq"),            # mN/m
    (["--d2", "72"], "--d2"),                        # mm
    (["--region-n", "1"], "--region-n"),             # was a matplotlib traceback
    (["--t0-window", "-1"], "--t0-window"),          # was silently t0 = 0
    (["--closure", "-3"], "--closure"),
    (["--compare", "xyz"], "--compare"),             # was reported as --model
])
def test_impossible_options_are_refused_before_any_work(tmp_path, capsys, opts, where):
    src = _csv(tmp_path / "a.csv")
    base = {"--gamma-eq": "0.038", "--d2": "0.072"}
    for k, v in zip(opts[::2], opts[1::2], strict=True):
        base[k] = v
    argv = ["run", str(src), "--model", "ds", "--cache-dir", "none", "-o", str(tmp_path / "o")]
    for k, v in base.items():
        argv += [k, v]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert where in err
    assert not (tmp_path / "o").exists()


def test_length_unit_slip_is_refused_and_a_wrong_d2_noted(tmp_path, capsys):
    t = np.arange(0, 1.0, 1 / 200)
    eq = (1.8 - 1 / np.sqrt(3)) * 0.04  # the plateau of w = 1.8, d1 = 4 cm
    rng = np.random.default_rng(0)
    df = pd.DataFrame({"t_s": t, "l1_m": eq * (1 - 0.9 * np.exp(-t / 0.05))
                       + rng.normal(0, 3e-5, t.size)})
    src = tmp_path / "a.csv"
    df.to_csv(src, index=False)
    mm = tmp_path / "mm.csv"
    df.assign(l1_m=df["l1_m"] * 1000).to_csv(mm, index=False)  # millimetres in l1_m
    args = ["--gamma-eq", "0.038", "--model", "ds", "--no-conf", "--cache-dir", "none"]
    assert main(["run", str(mm), "--d2", "0.072", *args, "-o", str(tmp_path / "o1")]) == 2
    assert "length unit" in capsys.readouterr().err
    # d2 given 10 % short: fitted, with a warning on the terminal and in the report
    main(["run", str(src), "--d2", "0.065", *args, "-o", str(tmp_path / "o2")])
    assert "from the equilibrium" in capsys.readouterr().err
    assert "from the equilibrium" in (tmp_path / "o2" / "report.md").read_text()


def test_nothing_fitted_keeps_the_previous_report_and_t_offset_is_noted(tmp_path, capsys):
    """A run in which no fit succeeds (here: every input bad) leaves a previous report as it
    was; a record whose t_s does not start at the T1 gets a warning."""
    out = tmp_path / "out"
    args = ["--gamma-eq", "0.038", "--d2", "0.072", "--model", "ds", "--no-conf",
            "--cache-dir", "none", "-o", str(out)]
    a, b = _csv(tmp_path / "a.csv"), _csv(tmp_path / "b.csv", seed=2)
    assert main(["run", str(a), str(b), *args]) == 0
    before = (out / "summary.csv").read_text()
    bad, bad2 = tmp_path / "bad.csv", tmp_path / "bad2.csv"
    bad.write_text("time,length\n0,1\n")
    bad2.write_text("time,length\n0,2\n")
    assert main(["run", str(bad), str(bad2), *args]) == 1
    assert "previous report" in capsys.readouterr().err
    assert (out / "summary.csv").read_text() == before
    late = tmp_path / "late.csv"
    df = pd.read_csv(a)
    df.assign(t_s=df["t_s"] + 0.5).to_csv(late, index=False)
    main(["run", str(late), *args[:-1], str(tmp_path / "o2")])
    assert "is t_s measured from the T1?" in capsys.readouterr().err


def test_extract_batch_never_overwrites_a_file_it_did_not_write(tmp_path, capsys):
    from pipeline import synthetic as sy

    t = (np.arange(12) + 0.4) / 500.0
    v = tmp_path / "a.avi"
    sy.render_experiment(sy.demo_shapes(tau_s=0.02), t, path=v, fps=500.0, pre_t1_s=4 / 500,
                         width_px=320, seed=1)
    out = tmp_path / "ex"
    out.mkdir()
    (out / "a.csv").write_text("my own table\n")
    assert main(["extract", str(v), str(v), "-o", str(out), "--no-progress"]) == 1
    assert (out / "a.csv").read_text() == "my own table\n"
    assert (out / "a_.csv").is_file()  # the second input (same name) was written
    assert "not overwritten" in capsys.readouterr().err


def test_an_input_given_twice_is_fitted_once_and_copies_are_refused_for_global(tmp_path,
                                                                                capsys):
    """The same path twice: taken once, said on the terminal (a global fit would have counted
    it twice). Two files with the same bytes under --global: refused before any work, naming
    both."""
    import shutil

    a = _csv(tmp_path / "a.csv", w=1.6)
    b = _csv(tmp_path / "b.csv", w=1.6, seed=1)
    common = ["--gamma-eq", "0.038", "--w", "1.6", "--model", "ds", "--no-conf",
              "--cache-dir", "none"]
    rc = main(["run", str(a), str(b), str(tmp_path / "." / "a.csv"), "--global", *common,
               "-o", str(tmp_path / "out")])
    assert rc == 0
    s = pd.read_csv(tmp_path / "out" / "summary.csv")
    assert list(s["name"]) == ["a", "b", "global"]
    assert s.set_index("name").loc["global", "input"] == "a+b"
    assert "is given twice" in capsys.readouterr().err
    shutil.copy(a, tmp_path / "copy_of_a.csv")
    rc = main(["run", str(a), str(b), str(tmp_path / "copy_of_a.csv"), "--global", *common,
               "-o", str(tmp_path / "out2")])
    err = capsys.readouterr().err
    assert rc != 0 and "same data" in err and "copy_of_a.csv" in err and "a.csv" in err
    assert not (tmp_path / "out2").exists()


def test_csv_in_other_units_and_names(tmp_path):
    """The same data in ms and mm under another lab's column names, named on the command
    line, gives the same fit as the SI table."""
    src = _csv(tmp_path / "si.csv")
    df = pd.read_csv(src)
    lab = tmp_path / "lab.csv"
    pd.DataFrame({"Time (ms)": df.t_s * 1e3, "L1 (mm)": df.l1_m * 1e3}).to_csv(lab, index=False)
    args = ["--gamma-eq", "0.038", "--d2", "0.072", "--model", "ds", "--region-n", "5",
            "--no-conf", "--closure", "0", "--cache-dir", "none"]
    assert main(["run", str(src), *args, "-o", str(tmp_path / "a")]) == 0
    assert main(["run", str(lab), *args, "--time-column", "Time (ms):ms", "--length-column",
                 "L1 (mm):mm", "-o", str(tmp_path / "b")]) == 0
    a, b = (json.loads((tmp_path / d / "params.json").read_text()) for d in "ab")
    assert a["success"] and b["success"] and a["ndata"] == b["ndata"]
    for k in ("E_hat", "T_lambda_s"):
        assert b[k]["value"] == pytest.approx(a[k]["value"], rel=1e-6), k


def test_column_options_with_a_video_input_are_said_to_be_ignored(tmp_path, monkeypatch):
    import argparse

    from pipeline import inputs
    from pipeline.commands import run as run_cmd

    def fake_load(path, **kw):
        return inputs.LoadedInput(pd.DataFrame({"t_s": [0.0], "l1_m": [1.0]}), {}, None, (),
                                  None)

    monkeypatch.setattr(inputs, "load_input", fake_load)
    args = argparse.Namespace(fps=None, d1=None, px_per_m=None, t1_frame=None,
                              time_column="Time (ms)", length_column=None)
    *_, notes = run_cmd._load(tmp_path / "run1.avi", args, tmp_path)
    assert any("--time-column ignored" in n for n in notes)
    *_, notes = run_cmd._load(tmp_path / "run1.csv", args, tmp_path)
    assert not any("ignored" in n for n in notes)


def test_the_film_polarity_option_reaches_stage_one_and_the_closure_replicas(tmp_path,
                                                                              monkeypatch):
    """``foamt1 run VIDEO --films dark`` hands the polarity to stage one, and the closure test
    extracts its replicas with the run's own option (read from the stage-one sidecar)."""
    import argparse

    from pipeline import closure, inputs
    from pipeline.commands import run as run_cmd

    seen = {}

    def fake_load(path, **kw):
        seen.update(kw)
        return inputs.LoadedInput(pd.DataFrame({"t_s": [0.0], "l1_m": [1.0]}), {}, None, (),
                                  None)

    monkeypatch.setattr(inputs, "load_input", fake_load)
    parser = argparse.ArgumentParser()
    run_cmd.configure(parser)
    args = parser.parse_args(["run1.avi", "--gamma-eq", "0.038", "--films", "dark", "-o",
                              str(tmp_path / "out")])
    run_cmd._load(tmp_path / "run1.avi", args, tmp_path)
    assert seen["films"] == "dark"
    import pipeline.synthetic as sy

    monkeypatch.setattr(sy, "render_experiment", lambda *a, **k: None)
    seen.clear()
    job = {"shapes": [], "times": [], "path": str(tmp_path / "r.avi"), "codec": "MJPG",
           "look": None, "seed": 0, "pre_t1_s": 0.0, "common": {}, "stage1_dir": str(tmp_path),
           "fps": 500.0, "d1": 0.04, "t1_frame": None, "films": "bright"}
    closure._replica_job(job)
    assert seen["films"] == "bright"
