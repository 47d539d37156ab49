"""Reading user CSVs and stage-one tables: every bad input is a clear error or a warning."""

import json

import numpy as np
import pandas as pd
import pytest

from pipeline.errors import InputError, QualityWarning
from pipeline.inputs import load_input, read_l1_csv, validate_l1_table


def _curve(n=60):
    t = np.linspace(-0.1, 1.0, n)
    l1 = np.where(t < 0, np.nan, 0.04 * (1 - 0.9 * np.exp(-np.maximum(t, 0) / 0.1)))
    return t, l1


def _write(tmp_path, df, name="run.csv"):
    p = tmp_path / name
    df.to_csv(p, index=False)
    return p


def test_good_csv_with_nan_policy(tmp_path):
    t, l1 = _curve()
    p = _write(tmp_path, pd.DataFrame({"t_s": t, "l1_m": l1}))
    inp = read_l1_csv(p)  # NaN before the T1 is normal: counted, no warning
    n_pre = int(np.isnan(l1).sum())
    assert inp.n_nan == n_pre and inp.n_rows == len(t) and not inp.notes
    assert len(inp.table) == len(t) - n_pre and inp.unit == "m"
    np.testing.assert_allclose(inp.table["l1_m"], l1[~np.isnan(l1)])
    l1b = l1.copy()
    l1b[[40, 41, 50]] = np.nan  # after the T1: skipped, counted and warned about
    with pytest.warns(QualityWarning, match="3 row"):
        inp = read_l1_csv(_write(tmp_path, pd.DataFrame({"t_s": t, "l1_m": l1b}), "b.csv"))
    assert inp.n_nan == n_pre + 3 and len(inp.table) == len(t) - n_pre - 3


def test_pixels_with_scale_and_sidecar(tmp_path):
    t, l1 = _curve()
    keep = ~np.isnan(l1)
    df = pd.DataFrame({"frame": np.arange(keep.sum()), "t_s": t[keep], "l1_px": l1[keep] * 5000,
                       "ok": True, "flags": ""})
    p = _write(tmp_path, df, "l1.csv")
    with pytest.raises(InputError, match="scale"):
        read_l1_csv(p)
    (tmp_path / "l1.json").write_text(json.dumps({"px_per_m": 5000.0, "d1_m": 0.04,
                                                  "d2_m": 0.07, "w": 1.75, "fps": 50,
                                                  "t1_frame": 5, "source": "x.avi"}))
    inp = read_l1_csv(p)
    assert inp.meta["w"] == 1.75 and inp.meta["d1_m"] == 0.04
    np.testing.assert_allclose(inp.table["l1_m"], l1[keep], rtol=1e-12)
    assert read_l1_csv(p, px_per_m=2500.0).table["l1_m"].iloc[-1] == pytest.approx(
        2 * l1[keep][-1])


def test_ok_false_rows_are_skipped_and_counted(tmp_path):
    t, l1 = _curve()
    keep = ~np.isnan(l1)
    ok = np.ones(keep.sum(), bool)
    ok[[3, 7]] = False
    df = pd.DataFrame({"t_s": t[keep], "l1_m": l1[keep], "ok": ok})
    with pytest.warns(QualityWarning, match="not ok"):
        inp = read_l1_csv(_write(tmp_path, df))
    assert inp.n_not_ok == 2 and len(inp.table) == keep.sum() - 2


@pytest.mark.parametrize("mutate, match", [
    (lambda d: d.rename(columns={"l1_m": "length"}), r"columns found: \['t_s', 'length'\]"),
    (lambda d: d.rename(columns={"t_s": "time"}), "'t_s' missing"),
    (lambda d: d.assign(l1_m=d["l1_m"].astype(object).where(d.index != 30, "abc")),
     "non-numeric value 'abc' in column 'l1_m' at data row 31"),
    (lambda d: d.iloc[[0, 1, 2, 3, 2, 4] + list(range(5, len(d)))], "times must increase"),
    (lambda d: pd.concat([d.iloc[:20], d.iloc[[19]], d.iloc[20:]]), "duplicated time"),
    (lambda d: d.iloc[:8], "valid point"),
    (lambda d: d.assign(l1_m=0.03), "no relaxation visible"),
    (lambda d: d.assign(l1_m=-d["l1_m"]), "non-positive length"),
])
def test_bad_tables(tmp_path, mutate, match):
    t, l1 = _curve()
    keep = ~np.isnan(l1)
    df = pd.DataFrame({"t_s": t[keep], "l1_m": l1[keep]})
    p = _write(tmp_path, mutate(df))
    with pytest.raises(InputError, match=match) as ei:
        read_l1_csv(p)
    assert str(p) in str(ei.value)  # says where


def test_mostly_nan_and_missing_file(tmp_path):
    t, l1 = _curve()
    l1 = l1.copy()
    l1[: int(0.8 * len(l1))] = np.nan
    with pytest.raises(InputError, match="missing time or length"):
        validate_l1_table(pd.DataFrame({"t_s": t, "l1_m": l1}), where="mem")
    with pytest.raises(InputError, match="not found"):
        read_l1_csv(tmp_path / "nope.csv")
    bad = tmp_path / "side.csv"
    pd.DataFrame({"t_s": t, "l1_m": l1}).to_csv(bad, index=False)
    (tmp_path / "side.json").write_text("{not json")
    with pytest.raises(InputError, match="sidecar"):
        read_l1_csv(bad)


def test_load_input_and_device_geometry(tmp_path):
    from pipeline.inputs import device_geometry

    t, l1 = _curve()
    p = _write(tmp_path, pd.DataFrame({"t_s": t, "l1_m": l1}))
    got = load_input(p, workdir=tmp_path)
    assert got.stage1_csv is None and got.overlay is None and len(got.table) > 10
    table, meta, overlay, notes, csv = got  # also a plain tuple
    assert meta == {}
    assert device_geometry({}, d2_m=0.07) == (0.04, pytest.approx(1.75))
    assert device_geometry({"d1_m": 0.05, "w": 1.6}) == (0.05, 1.6)
    assert device_geometry({"d1_m": 0.05, "w": 1.6}, w=2.0) == (0.05, 2.0)
    with pytest.raises(InputError, match="width is unknown"):
        device_geometry({}, where="x.csv")
    with pytest.raises(InputError, match="unknown input type"):
        load_input(_write(tmp_path, pd.DataFrame({"a": [1]}), "x.txt"), workdir=tmp_path)


def test_snap_w():
    from pipeline.fit import snap_w

    w = 1.7318
    s = snap_w(w)
    assert abs(np.log(s / w)) <= 0.5e-3 + 1e-15
    assert snap_w(1.7320) == s  # nearly equal devices share a grid point
    assert snap_w(w, 0) == w


def test_long_empty_pre_t1_phase_is_not_missing_data():
    """Stage one writes the pre-T1 rows without a length: a video whose pre-T1 phase is longer
    than its recorded relaxation is fine (was refused: "400 of 712 rows ... missing")."""
    t, l1 = _curve()
    n = len(t)
    dt = float(t[1] - t[0])
    t_pre = t[0] - dt * np.arange(2 * n, 0, -1)
    df = pd.DataFrame({"t_s": np.r_[t_pre, t], "l1_m": np.r_[np.full(2 * n, np.nan), l1]})
    got = validate_l1_table(df, where="mem")
    assert len(got.table) == int(np.sum(np.isfinite(l1)))
    assert got.n_nan == 2 * n + int(np.sum(~np.isfinite(l1)))


def test_spreadsheet_dialects_are_read_or_explained(tmp_path):
    """Semicolon / tab separated exports (with decimal commas) are read, and say so; a file
    without a header row, or with quoted decimal commas in a comma-separated file, gets an
    error that names the cause."""
    t, l1 = _curve()
    ok = np.isfinite(l1)
    t, l1 = t[ok], l1[ok]
    t, l1 = t.tolist(), l1.tolist()
    rows = [f"{a!r}\t{b!r}" for a, b in zip(t, l1, strict=True)]
    (tmp_path / "tab.csv").write_text("t_s\tl1_m\n" + "\n".join(rows) + "\n")
    got = read_l1_csv(tmp_path / "tab.csv")
    assert len(got.table) == len(t) and "tab-separated" in got.notes[0]
    rows = [f"{a!r};{b!r}".replace(".", ",") for a, b in zip(t, l1, strict=True)]
    (tmp_path / "semi.csv").write_text("t_s;l1_m\n" + "\n".join(rows) + "\n")
    got = read_l1_csv(tmp_path / "semi.csv")
    np.testing.assert_allclose(got.table["l1_m"], l1)
    assert "decimal commas" in got.notes[0]
    (tmp_path / "nohead.csv").write_text("\n".join(f"{a!r},{b!r}" for a, b in zip(t, l1,
                                                                              strict=True)))
    with pytest.raises(InputError, match="no header row"):
        read_l1_csv(tmp_path / "nohead.csv")
    (tmp_path / "quoted.csv").write_text('t_s,l1_m\n"0,0","0,005"\n')
    with pytest.raises(InputError, match="decimal comma"):
        read_l1_csv(tmp_path / "quoted.csv")


def test_latin1_binary_and_report_folder_inputs(tmp_path):
    t, l1 = _curve()
    p = tmp_path / "lat.csv"
    df = pd.DataFrame({"t_s": t, "l1_m": l1, "note": ["5 \u00b0C"] * len(t)})
    df.to_csv(p, index=False, encoding="latin-1")
    assert len(read_l1_csv(p).table) == int(np.sum(np.isfinite(l1)))
    b = tmp_path / "bin.csv"
    b.write_bytes(bytes(range(256)) * 4)
    with pytest.raises(InputError, match="not a text table"):
        read_l1_csv(b)
    rep = tmp_path / "rep"
    rep.mkdir()
    (rep / "report.md").write_text("# foamt1: x")
    with pytest.raises(InputError, match="report folder"):
        load_input(rep, workdir=tmp_path)


def test_other_units_and_column_names(tmp_path):
    """t_ms / l1_mm columns, and any names with --time-column / --length-column NAME:UNIT,
    read as the same SI table as t_s / l1_m (the conversions exact to round-off)."""
    t, l1 = _curve()
    ref = read_l1_csv(_write(tmp_path, pd.DataFrame({"t_s": t, "l1_m": l1}), "si.csv")).table
    # unit-suffixed columns, found without options
    got = read_l1_csv(_write(tmp_path, pd.DataFrame(
        {"t_ms": t * 1e3, "l1_mm": l1 * 1e3, "l1_err_mm": np.full_like(l1, 0.02)}),
        "mm.csv"))
    np.testing.assert_allclose(got.table.t_s, ref.t_s, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(got.table.l1_m, ref.l1_m, rtol=1e-12)
    np.testing.assert_allclose(got.table.l1_err_m, 2e-5, rtol=1e-12)
    assert any("'t_ms' read as t_s" in n for n in got.notes)
    # an error column in metres beside lengths in mm is not rescaled as if in mm
    both = pd.DataFrame({"t_ms": t * 1e3, "l1_mm": l1 * 1e3, "l1_err_m": 3e-5,
                         "l1_err_mm": 0.02})
    got = read_l1_csv(_write(tmp_path, both, "both.csv"))
    np.testing.assert_allclose(got.table.l1_err_m, 2e-5, rtol=1e-12)
    got = read_l1_csv(_write(tmp_path, both.drop(columns="l1_err_mm"), "m_err.csv"))
    assert "l1_err_m" not in got.table
    # free names with units; another lab's extra columns are left alone
    other = pd.DataFrame({"Time (ms)": t * 1e3, "L1 [um]": l1 * 1e6, "l1_m": l1 * 7.0,
                          "l1_err_m": 1.0})
    p = _write(tmp_path, other, "lab.csv")
    got = read_l1_csv(p, time_column="Time (ms):ms", length_column="L1 [um]:um")
    np.testing.assert_allclose(got.table.t_s, ref.t_s, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(got.table.l1_m, ref.l1_m, rtol=1e-12)
    assert "l1_err_m" not in got.table  # (an error column in another unit is not guessed)
    # the unit in brackets at the end of a name, when no :UNIT is given
    got = read_l1_csv(p, time_column="Time (ms)", length_column="L1 [um]")
    np.testing.assert_allclose(got.table.t_s, ref.t_s, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(got.table.l1_m, ref.l1_m, rtol=1e-12)
    # pixels and normalised lengths by name
    px = pd.DataFrame({"time": t, "len": l1 * 5000.0, "l1_m": l1 * 3.0})
    p = _write(tmp_path, px, "px.csv")
    got = read_l1_csv(p, px_per_m=5000.0, time_column="time", length_column="len:px")
    np.testing.assert_allclose(got.table.l1_m, ref.l1_m, rtol=1e-12)
    got = load_input(p, workdir=tmp_path, time_column="time:s", length_column="l1_m:mm")
    np.testing.assert_allclose(got.table.l1_m, ref.l1_m * 3e-3, rtol=1e-12)


@pytest.mark.parametrize("df, kw, match", [
    ({"t_ms": [0.0], "t_us": [0.0], "l1_m": [1.0]}, {}, "several time columns"),
    ({"t_s": [0.0], "l1_mm": [1.0], "l1_cm": [1.0]}, {}, "several length columns"),
    ({"t_s": [0.0], "l1_m": [1.0]}, {"time_column": "Time"}, "time column 'Time' not found"),
    ({"t_s": [0.0], "L": [1.0]}, {"length_column": "L:inch"},
     "length column 'L:inch' not found"),
    ({"T": [0.0], "L": [1.0]}, {}, "t_s.*missing.*--time-column"),
])
def test_column_choice_errors(tmp_path, df, kw, match):
    with pytest.raises(InputError, match=match):
        read_l1_csv(_write(tmp_path, pd.DataFrame(df)), **kw)


def test_named_columns_take_their_unit_or_ask_for_it(tmp_path):
    """(Review H31) a named column's unit comes from its :UNIT, its brackets or its
    ``_<unit>`` suffix; brackets with no unit known are an error, never a silent s or m."""
    t, l1 = _curve()
    ref = read_l1_csv(_write(tmp_path, pd.DataFrame({"t_s": t, "l1_m": l1}), "si.csv")).table
    df = pd.DataFrame({"t_ms": t * 1e3, "l1_mm": l1 * 1e3, "l1_err_mm": 0.02,
                       "Time [MSEC]": t * 1e3, "L1 (microns)": l1 * 1e6,
                       "L1 [mm] (smoothed)": l1 * 1e3, "Zeit (Sekunden)": t})
    p = _write(tmp_path, df, "lab.csv")
    for tc, lc in (("t_ms", "l1_mm"), ("Time [MSEC]", "L1 (microns)"), ("t_ms", "l1_mm:mm")):
        got = read_l1_csv(p, time_column=tc, length_column=lc)
        np.testing.assert_allclose(got.table.t_s, ref.t_s, rtol=1e-12, atol=1e-15)
        np.testing.assert_allclose(got.table.l1_m, ref.l1_m, rtol=1e-12)
    # the named l1_<unit> keeps its own l1_err_<unit>
    np.testing.assert_allclose(got.table.l1_err_m, 2e-5, rtol=1e-12)
    with pytest.raises(InputError, match="cannot tell the unit of the length column"):
        read_l1_csv(p, length_column="L1 [mm] (smoothed)")
    with pytest.raises(InputError, match="cannot tell the unit of the time column"):
        read_l1_csv(p, time_column="Zeit (Sekunden)")
    with pytest.raises(InputError, match="'inch' is not one of them"):
        read_l1_csv(p, length_column="L:inch")


def test_decimal_commas_found_past_the_first_row_and_errors_in_file_units(tmp_path):
    """(Review H31) a semicolon file whose first rows have no decimal comma (whole ms,
    empty lengths before the T1) is still read with decimal commas; an error after renaming
    says the values are the file's, before conversion."""
    lines = ["t_ms;l1_mm"] + [f"{k};" for k in range(-5, 0)]
    lines += [f"{k};{40 * (1 - 0.9 * np.exp(-k / 100)):.4f}".replace(".", ",")
              for k in range(0, 1000, 10)]
    p = tmp_path / "semi.csv"
    p.write_text("\n".join(lines) + "\n")
    got = read_l1_csv(p)
    assert got.table.t_s.iloc[-1] == pytest.approx(0.99)
    assert got.table.l1_m.iloc[-1] == pytest.approx(0.04 * (1 - 0.9 * np.exp(-9.9)), rel=1e-4)
    p2 = tmp_path / "bad.csv"
    p2.write_text("t_ms,l1_mm\n" + "\n".join(f"{k},{1 + k}" for k in range(20))
                  + "\n5,1\n")
    with pytest.raises(InputError, match=r"before conversion; column 't_ms' read as t_s"):
        read_l1_csv(p2)
    p3 = tmp_path / "dup.csv"
    p3.write_text("t_s, t_s,l1_m\n0,0,1\n")
    with pytest.raises(InputError, match="appear more than once"):
        read_l1_csv(p3)
