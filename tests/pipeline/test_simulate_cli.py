"""The ``foamt1 simulate`` command: CSV schema, plot, bad input -> clean error, exit 2."""

import math

import pandas as pd

from pipeline.cli import main


def test_simulate_writes_history_csv_and_plot(tmp_path, capsys):
    out, png = tmp_path / "h.csv", tmp_path / "l1.png"
    rc = main(["simulate", "--model", "vf", "--seg-length", "0.05", "--rtol", "1e-4",
               "-o", str(out), "--plot", str(png)])
    assert rc == 0
    df = pd.read_csv(out)
    assert list(df.columns[:2]) == ["t", "l1"]
    assert df["t"].is_monotonic_increasing and df["t"].iloc[0] == 0
    assert abs(df["l1"].iloc[-1] - (math.sqrt(3) - 1 / math.sqrt(3))) < 1e-3
    assert png.stat().st_size > 1000
    assert "equilibrium" in capsys.readouterr().out


def test_simulate_t_end_and_ds(tmp_path):
    out = tmp_path / "ds.csv"
    assert main(["simulate", "--model", "DS", "--E-hat", "0.5", "--t-end", "2",
                 "-o", str(out)]) == 0
    df = pd.read_csv(out)
    assert abs(df["t"].iloc[-1] - 2.0) < 1e-9


def test_simulate_bad_input_is_a_clean_error(tmp_path, capsys):
    out = tmp_path / "x.csv"
    rc = main(["simulate", "--mu-hat", "-1", "-o", str(out)])
    assert rc == 2
    err = capsys.readouterr().err
    assert "mu_hat" in err and "Traceback" not in err
    assert not out.exists()
    assert main(["simulate", "--width", "0.3", "-o", str(out)]) == 2
