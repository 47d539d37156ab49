"""Read a measured l1(t) table: a user CSV, or the stage-one table with its JSON sidecar.

Accepted CSV columns
--------------------
``t_s`` (s since the T1; negative before) and exactly one length column, in this order of
preference: ``l1_m`` (m), ``l1_px`` (pixels; needs a scale, ``px_per_m``, from the option or the
sidecar), ``l1_norm`` (l1 / final length). Optional: ``l1_err_m`` (m; or ``l1_err_px`` with a
scale), used as fit weights with ``weights="errors"`` when every value is positive, ``ok`` (bool),
``frame``, ``flags``. Anything else is ignored; a table without ``t_s`` or a length column is an
:class:`~pipeline.errors.InputError` that lists the columns found.

Other units and names (converted to SI here, by :data:`TIME_UNITS` and :data:`LENGTH_UNITS`,
and nowhere else): a table without ``t_s`` may have one ``t_ms`` or ``t_us`` column, and one
without a length column one ``l1_cm``, ``l1_mm`` or ``l1_um`` (with ``l1_err_<same unit>``).
Any other column is named with ``time_column`` / ``length_column`` (``foamt1 run
--time-column "Time (ms)" --length-column "L1:mm"``): ``NAME`` or ``NAME:UNIT``, the unit one
of :data:`TIME_UNITS` or of :data:`LENGTH_UNITS`, ``px`` or ``norm``; without ``:UNIT``, a
unit in brackets ending the name (``(ms)``, ``[mm]``, ``(µm)``), else s and m.

Missing-data policy (stated, counted)
-------------------------------------
* rows whose time or length is empty/NaN are **skipped and counted** (``L1Input.n_nan``);
  those after the T1 (``t_s >= 0`` or no time) also raise a :class:`QualityWarning` (before the
  T1 the new film does not exist, so NaN there is normal); more than half of the rows NaN is an
  error;
* rows with ``ok`` false (stage-one quality flags) are skipped and counted (``n_not_ok``);
* a non-numeric cell (text that is not a number or empty) is an error naming row and column:
  it means the file is not what we think it is;
* duplicated or decreasing times are an error (row numbers given);
* fewer than ``min_points`` rows after the T1 (``t_s >= 0``), no visible relaxation (the rise
  from the first to the last tenth of the record is not above 3 noise levels), or non-positive
  lengths after the T1 are errors.

Sidecar (stage one, :mod:`pipeline.l1table`): ``<csv>.json``, ``<stem>.json`` or
``<stem>.meta.json`` with keys ``px_per_m``, ``d1_m``, ``d2_m``, ``w``, ``fps``, ``t1_frame``;
read with plain :mod:`json`.
"""

from __future__ import annotations

import json
import math
import os
import warnings
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from .errors import InputError, QualityWarning
from .frames import RAW_STREAM_SUFFIXES
from .frames import VIDEO_SUFFIXES as _FRAME_VIDEOS

LENGTH_COLUMNS = ("l1_m", "l1_px", "l1_norm")
#: units of a CSV's time column -> seconds
TIME_UNITS = {"s": 1.0, "ms": 1e-3, "us": 1e-6}
#: units of a CSV's length column -> metres (``px`` and ``norm`` are kept as they are)
LENGTH_UNITS = {"m": 1.0, "cm": 1e-2, "mm": 1e-3, "um": 1e-6}
#: inputs handed to stage one: the videos :mod:`pipeline.frames` reads (containers and raw
#: streams; a raw stream needs ``--fps``) and TIFF files (refused there with what to do)
VIDEO_SUFFIXES = _FRAME_VIDEOS + RAW_STREAM_SUFFIXES + (".tif", ".tiff")
SIDECAR_KEYS = ("px_per_m", "d1_m", "d2_m", "w", "fps", "t1_frame")


@dataclass(frozen=True)
class L1Input:
    """A validated l1(t) table.

    Attributes
    ----------
    table : DataFrame
        Columns ``t_s`` (s) and ``l1_m`` (m) or ``l1_norm``; ``l1_err_m`` if given. Only valid
        rows (NaN and ``ok = False`` rows removed), all times (including ``t_s < 0``).
    unit : {"m", "norm"}
    source : str
        The file read.
    meta : dict
        The sidecar (empty if none): ``px_per_m``, ``d1_m``, ``d2_m``, ``w``, ``fps``,
        ``t1_frame``.
    n_rows, n_nan, n_not_ok : int
        Rows read, rows skipped for NaN, rows skipped for ``ok`` false.
    notes : tuple of str
        Warnings raised while reading (also issued as :class:`QualityWarning`).
    """

    table: Any
    unit: str
    source: str
    meta: dict = field(default_factory=dict)
    n_rows: int = 0
    n_nan: int = 0
    n_not_ok: int = 0
    notes: tuple = ()


def find_sidecar(path: str | os.PathLike) -> Path | None:
    """The JSON sidecar of a stage-one CSV, if one exists beside it."""
    p = Path(path)
    for cand in (p.with_name(p.name + ".json"), p.with_suffix(".json"),
                 p.with_name(p.stem + ".meta.json")):
        if cand.is_file():
            return cand
    return None


def read_sidecar(path: str | os.PathLike) -> dict:
    """Read a sidecar with plain json; only the known keys are kept (numbers checked)."""
    p = Path(path)
    try:
        raw = json.loads(p.read_text(encoding="utf-8"))
    except (OSError, ValueError) as exc:
        raise InputError(f"cannot read the JSON sidecar ({exc})", str(p),
                         "fix or delete the sidecar file") from None
    if not isinstance(raw, dict):
        raise InputError("sidecar is not a JSON object", str(p))
    meta = {}
    for k in SIDECAR_KEYS:
        if k in raw and raw[k] is not None:
            try:
                meta[k] = float(raw[k])
            except (TypeError, ValueError):
                raise InputError(f"sidecar key {k!r} is not a number: {raw[k]!r}",
                                 str(p)) from None
    if raw.get("synthetic") is True:  # (made by pipeline.synthetic: said in every report)
        meta["synthetic"] = True
    return meta


def validate_l1_table(df, *, where: str = "table", px_per_m: float | None = None,
                      min_points: int = 10, meta: dict | None = None) -> L1Input:
    """Check and clean an l1(t) DataFrame (see the module docstring for the policy)."""
    import pandas as pd

    meta = dict(meta or {})
    notes: list[str] = []
    cols = list(df.columns)
    if "flags" in cols and df["flags"].astype(str).str.contains("synthetic").any():
        meta["synthetic"] = True
    if "t_s" not in cols:
        raise InputError(f"column 't_s' missing; columns found: {cols}", where,
                         "the header must include t_s (or t_ms, t_us) and one of l1_m, l1_px "
                         "(+ scale), l1_norm; other names: foamt1 run --time-column NAME:UNIT "
                         "--length-column NAME:UNIT")
    length = next((c for c in LENGTH_COLUMNS if c in cols), None)
    if length is None:
        raise InputError(f"no length column; columns found: {cols}", where,
                         "add one of l1_m (metres; or l1_cm, l1_mm, l1_um), l1_px (pixels, "
                         "with --px-per-m or a sidecar) or l1_norm (l1 / final length), or "
                         "name it: foamt1 run --length-column NAME:UNIT")
    if length == "l1_px":
        scale = px_per_m if px_per_m is not None else meta.get("px_per_m")
        if scale is None or not (math.isfinite(float(scale)) and float(scale) > 0):
            raise InputError("l1_px needs a positive scale (pixels per metre)", where,
                             "give --px-per-m or a sidecar with px_per_m")
    n_rows = len(df)
    if n_rows == 0:
        raise InputError("the table has no rows", where)
    use = ["t_s", length] + (["l1_err_m"] if "l1_err_m" in cols else [])
    num = {}
    for c in use:
        s = df[c]
        conv = pd.to_numeric(s, errors="coerce")
        bad = conv.isna() & s.notna() & (s.astype(str).str.strip() != "") & (
            s.astype(str).str.strip().str.lower() != "nan")
        if bad.any():
            i = int(np.nonzero(bad.to_numpy())[0][0])
            v = str(s.iloc[i]).strip()
            comma = v.count(",") == 1 and v.replace(",", "", 1).lstrip("+-").isdigit()
            raise InputError(f"non-numeric value {s.iloc[i]!r} in column {c!r} at data row "
                             f"{i + 1}", where,
                             "that looks like a decimal comma: export with decimal points, or "
                             "as a semicolon-separated file (read with decimal commas)" if comma
                             else "only numbers (or empty cells for missing values) are "
                             "allowed")
        num[c] = conv.to_numpy(dtype=float)
    t = num["t_s"]
    l1 = num[length]
    nan = ~(np.isfinite(t) & np.isfinite(l1))
    # rows before the T1 carry no length (stage one writes them empty): not counted here
    pre = np.isfinite(t) & (t < 0)
    n_nan = int(nan.sum())
    n_nan_post, n_rows_after = int((nan & ~pre).sum()), int((~pre).sum())
    if n_nan_post > n_rows_after / 2:
        raise InputError(f"{n_nan_post} of the {n_rows_after} rows at or after the T1 (or "
                         f"without a time) have a missing time or length", where,
                         "check the extraction or the CSV export")
    keep = ~nan
    n_not_ok = 0
    if "ok" in cols:
        ok = df["ok"].astype(str).str.strip().str.lower().isin(["true", "1", "yes"]).to_numpy()
        n_not_ok = int((keep & ~ok).sum())
        keep &= ok
    n_nan_after = int((nan & ~(t < 0)).sum())
    if n_nan_after:
        notes.append(f"{n_nan_after} row(s) at or after the T1 with a missing time or length "
                     f"skipped")
    if n_not_ok:
        notes.append(f"{n_not_ok} row(s) flagged not ok by stage one skipped")
    t, l1 = t[keep], l1[keep]
    d = np.diff(t)
    if np.any(d <= 0):
        i = int(np.nonzero(d <= 0)[0][0])
        kind = "duplicated" if d[i] == 0 else "decreasing"
        raise InputError(f"{kind} time t_s = {float(t[i + 1])!r} after {float(t[i])!r} "
                         f"(valid rows {i + 1} and {i + 2})", where, "times must increase "
                         "strictly; sort the rows and drop repeated frames")
    if length == "l1_px":
        scale = float(px_per_m if px_per_m is not None else meta["px_per_m"])
        l1 = l1 / scale
        length_out, unit = "l1_m", "m"
    elif length == "l1_m":
        length_out, unit = "l1_m", "m"
    else:
        length_out, unit = "l1_norm", "norm"
    after = t >= 0
    n_after = int(after.sum())
    if n_after < min_points:
        raise InputError(f"only {n_after} valid point(s) after the T1 (t_s >= 0)", where,
                         f"need at least {min_points}; check that t_s is measured from the T1")
    la = l1[after]
    if np.any(la <= 0):
        i = int(np.nonzero(la <= 0)[0][0])
        raise InputError(f"non-positive length {float(la[i])!r} after the T1 (t_s = "
                         f"{float(t[after][i])!r})", where, "lengths must be > 0")
    k = max(3, n_after // 10)
    head, tail = la[:k], la[-k:]
    noise = float(np.median(np.abs(np.diff(la)))) / math.sqrt(2)
    rise = float(np.median(tail) - np.median(head))
    if not (rise > 3 * noise and rise > 0):
        raise InputError(f"no relaxation visible: l1 rises by {rise:.3g} from the first to the "
                         f"last tenth of the record, within 3 noise levels ({noise:.3g})"
                         if noise > 0 else f"no relaxation visible: l1 does not grow from the "
                         f"first to the last tenth of the record (rise {rise:.3g})",
                         where, "check the T1 time and that the record covers the relaxation")
    out = pd.DataFrame({"t_s": t, length_out: l1})
    if "l1_err_m" in num and unit == "m":
        out["l1_err_m"] = num["l1_err_m"][keep]
    elif "l1_err_px" in cols and unit == "m" and meta.get("px_per_m"):
        e = pd.to_numeric(df["l1_err_px"], errors="coerce").to_numpy(dtype=float)[keep]
        scale = float(px_per_m if px_per_m is not None else meta["px_per_m"])
        if np.all(np.isfinite(e) & (e > 0)):
            out["l1_err_m"] = e / scale
    for n in notes:
        warnings.warn(f"{where}: {n}", QualityWarning, stacklevel=2)
    return L1Input(table=out, unit=unit, source=where, meta=meta, n_rows=n_rows, n_nan=n_nan,
                   n_not_ok=n_not_ok, notes=tuple(notes))


#: other spellings of the units in column names and options (after lower-casing)
_UNIT_ALIASES = {"sec": "s", "msec": "ms", "usec": "us", "micron": "um", "microns": "um",
                 "pixel": "px", "pixels": "px"}


def _column_spec(spec: str, units, extra=(), default: str = "") -> tuple[str, str | None]:
    """``"NAME"`` or ``"NAME:UNIT"`` -> (name, unit); a suffix that is no unit stays in the
    name (a column may hold a colon). Without ``:UNIT``: a unit in brackets at the end of the
    name (``"Time (ms)"``, ``"L1 [mm]"``) or after its last underscore (``t_ms``, ``l1_px``);
    None if the name holds brackets with no known unit (the caller asks for one); else
    ``default``."""
    import re

    known = (*units, *extra)

    def norm(u: str) -> str:
        u = u.strip().replace("\u00b5", "u").replace("\u03bc", "u").lower()  # micro, mu
        return _UNIT_ALIASES.get(u, u)

    name, sep, unit = str(spec).rpartition(":")
    if sep and norm(unit) in known:
        return name.strip(), norm(unit)
    name = str(spec).strip()
    m = re.search(r"[(\[]\s*([^()\[\]]+?)\s*[)\]]\s*$", name)
    if m and norm(m.group(1)) in known:
        return name, norm(m.group(1))
    m = re.search(r"_([^\W_]+)$", name)  # t_ms, l1_mm, l1_px, l1_norm, time_us
    if m and norm(m.group(1)) in known:
        return name, norm(m.group(1))
    if re.search(r"[(\[][^()\[\]]*[)\]]", name):  # a bracket, but no unit we know
        return name, None
    return name, default


def _named_column(spec: str, cols: list, where: str, kind: str, units: tuple,
                  default: str) -> tuple[str, str]:
    """``(name, unit)`` of the ``kind`` ("time" or "length") column named by ``spec``
    (:func:`_column_spec`), which must be in ``cols`` and have a unit it can tell."""
    name, unit = _column_spec(spec, units, default=default)
    listed = ", ".join(units)
    if name not in cols:
        head, sep, tail = name.rpartition(":")
        bad = f"; {tail.strip()!r} is not one of them" if sep and head else ""
        raise InputError(f"{kind} column {name!r} not found; columns found: {cols}", where,
                         "give the column's name as in the header (NAME or NAME:UNIT, "
                         f"units {listed}{bad})")
    if unit is None:
        raise InputError(f"cannot tell the unit of the {kind} column {name!r}", where,
                         f"add it: --{kind}-column '{name}:UNIT', UNIT one of {listed}")
    return name, unit


def map_columns(df, where: str, time_column: str | None = None,
                length_column: str | None = None):
    """Rename a table's time and length columns to the reader's names (``t_s``; ``l1_m``,
    ``l1_px`` or ``l1_norm``; ``l1_err_m``) and return ``(df, time factor, length factor,
    notes)``: the factors take the values to s and m (:data:`TIME_UNITS`,
    :data:`LENGTH_UNITS`; 1 for px and norm). See the module docstring."""
    cols = list(df.columns)
    ren: dict[str, tuple[str, str]] = {}  # column -> (reader's name, unit read)
    drop: list[str] = []
    tf = lf = 1.0
    if time_column is not None:
        name, unit = _named_column(time_column, cols, where, "time", tuple(TIME_UNITS), "s")
        tf = TIME_UNITS[unit]
        if name != "t_s" or unit != "s":
            ren[name] = ("t_s", unit)
            drop += [c for c in cols if c == "t_s" and c != name]
    elif "t_s" not in cols:
        found = [c for c in (f"t_{u}" for u in TIME_UNITS) if c in cols]
        if len(found) > 1:
            raise InputError(f"several time columns ({', '.join(found)}) and no t_s", where,
                             "keep one, or choose with --time-column NAME:UNIT")
        if found:
            ren[found[0]] = ("t_s", found[0][2:])
            tf = TIME_UNITS[found[0][2:]]
    if length_column is not None:
        name, unit = _named_column(length_column, cols, where, "length",
                                   (*LENGTH_UNITS, "px", "norm"), "m")
        target = {"px": "l1_px", "norm": "l1_norm"}.get(unit, "l1_m")
        lf = LENGTH_UNITS.get(unit, 1.0)
        # the chosen column only; error columns only with a standard column as it is (an
        # l1_err_m beside lengths in mm would be read in the wrong unit)
        drop += [c for c in cols if c != name and c in LENGTH_COLUMNS]
        if name != target or lf != 1.0:
            ren[name] = (target, unit)
            drop += [c for c in cols if c != name and c in ("l1_err_m", "l1_err_px")]
            if unit in LENGTH_UNITS and unit != "m" and f"l1_err_{unit}" in cols:
                ren[f"l1_err_{unit}"] = ("l1_err_m", unit)  # the errors in the same unit
    elif not any(c in cols for c in LENGTH_COLUMNS):
        found = [u for u in LENGTH_UNITS if u != "m" and f"l1_{u}" in cols]
        if len(found) > 1:
            raise InputError(f"several length columns ({', '.join('l1_' + u for u in found)})",
                             where, "keep one, or choose with --length-column NAME:UNIT")
        if found:
            u = found[0]
            ren[f"l1_{u}"] = ("l1_m", u)
            lf = LENGTH_UNITS[u]
            # errors in the same unit only (an l1_err_m would be scaled as if in that unit)
            drop += [c for c in cols if c in ("l1_err_m", "l1_err_px")]
            if f"l1_err_{u}" in cols:
                ren[f"l1_err_{u}"] = ("l1_err_m", u)
    notes = [f"column {a!r} read as {b} (from {u})" for a, (b, u) in ren.items()]
    if ren or drop:
        df = df.drop(columns=[c for c in drop if c not in ren])
        df = df.rename(columns={a: b for a, (b, _) in ren.items()})
    return df, tf, lf, notes


def read_l1_csv(path: str | os.PathLike, *, px_per_m: float | None = None,
                min_points: int = 10, time_column: str | None = None,
                length_column: str | None = None) -> L1Input:
    """Read and validate an l1(t) CSV (and its sidecar, if any).

    Parameters
    ----------
    path : path
        CSV file.
    px_per_m : float, optional
        Scale for an ``l1_px`` column, pixels per metre (overrides the sidecar).
    min_points : int
        Minimum number of valid rows after the T1.
    time_column, length_column : str, optional
        ``"NAME"`` or ``"NAME:UNIT"`` of the time and length columns when they are not
        ``t_s`` and ``l1_m`` / ``l1_px`` / ``l1_norm`` (see the module docstring).

    Returns
    -------
    L1Input

    Raises
    ------
    InputError
        Unreadable file, bad columns or values (see the module docstring).
    """
    import pandas as pd

    p = Path(path)
    if not p.is_file():
        raise InputError("file not found", str(p), "check the path")
    sep, decimal_comma = _dialect(p)
    try:
        # UTF-8, else Latin-1 (an older spreadsheet export: its header may hold a degree sign)
        for enc in ("utf-8", "latin-1"):
            try:
                df = pd.read_csv(p, dtype=str, keep_default_na=False, comment="#", sep=sep,
                                 encoding=enc)
                break
            except UnicodeDecodeError:
                continue
    except (OSError, ValueError) as exc:
        raise InputError(f"cannot read as CSV ({type(exc).__name__}: {exc})", str(p),
                         "the file must be a comma-separated table with a header row") from None
    df.columns = [str(c).strip().lstrip("\ufeff") for c in df.columns]
    dup = sorted({c for c in df.columns if list(df.columns).count(c) > 1})
    if dup:
        raise InputError(f"column name(s) {', '.join(map(repr, dup))} appear more than once "
                         f"in the header", str(p), "rename or drop the repeated columns")
    if any(ch < " " and ch not in "\t\r\n" for c in df.columns for ch in c):
        raise InputError("not a text table (control characters in its first line)", str(p),
                         "give the CSV of l1(t); a video goes to foamt1 run/extract as it is")
    if len(df.columns) and all(_is_number(c) for c in df.columns):
        raise InputError(f"the first line holds numbers ({', '.join(df.columns[:3])}), not "
                         f"column names: the file has no header row", str(p),
                         "add a first line naming the columns, e.g. t_s,l1_m")
    if decimal_comma:
        for c in df.columns:
            if c != "flags":
                df[c] = df[c].str.replace(",", ".", regex=False)
    side = find_sidecar(p)
    meta = read_sidecar(side) if side is not None else {}
    df, tf, lf, mapped = map_columns(df, str(p), time_column, length_column)
    try:
        got = validate_l1_table(df, where=str(p), px_per_m=px_per_m, min_points=min_points,
                                meta=meta)
    except InputError as exc:
        if not mapped:
            raise
        raise InputError(f"{exc.what} (values as in the file, before conversion; "
                         f"{'; '.join(mapped)})", exc.where, exc.fix) from None
    if tf != 1.0 or lf != 1.0:
        # (the checks are scale-free: times and lengths converted after them)
        tab = got.table.copy()
        tab["t_s"] = tab["t_s"] * tf
        for c in ("l1_m", "l1_err_m"):
            if c in tab and got.unit == "m":
                tab[c] = tab[c] * lf
        got = replace(got, table=tab)
    if mapped:
        got = replace(got, notes=(*mapped, *got.notes))
    if sep != "," or decimal_comma:
        how = {";": "semicolon", "\t": "tab"}.get(sep, repr(sep)) + "-separated"
        note = f"read as a {how} table" + (" with decimal commas" if decimal_comma else "")
        got = replace(got, notes=(note, *got.notes))
    return got


def _is_number(text: str) -> bool:
    try:
        float(str(text).replace(",", "."))
    except ValueError:
        return False
    return True


def _dialect(p: Path) -> tuple[str, bool]:
    """``(separator, decimal comma?)`` from the header and first data line: a header without
    commas but with semicolons or tabs is taken as separated by those (spreadsheet exports
    in many locales), and then ``0,0054``-like cells as decimal commas."""
    import re

    try:
        with open(p, encoding="utf-8-sig", errors="replace") as fh:
            lines = [ln for ln in (fh.readline() for _ in range(200))
                     if ln.strip() and not ln.lstrip().startswith("#")]
    except OSError:
        return ",", False
    if not lines:
        return ",", False
    head = lines[0]
    sep = ","
    if "," not in head:
        if "\t" in head:
            sep = "\t"
        elif ";" in head:
            sep = ";"
    dec = sep != "," and any(re.search(r"\d,\d", ln) for ln in lines[1:])
    return sep, dec


class LoadedInput(NamedTuple):
    """What :func:`load_input` returns (a tuple, also readable by name).

    Attributes
    ----------
    table : DataFrame
        Validated l1(t) table (``t_s``, ``l1_m`` or ``l1_norm``, optional ``l1_err_m``).
    meta : dict
        Sidecar / calibration (``px_per_m``, ``d1_m``, ``d2_m``, ``w``, ``fps``, ``t1_frame``);
        for video input also ``stage1``, stage one's whole sidecar (``calibration``,
        ``appearance``, ``options``, ...).
    overlay : Path or None
        Extraction overlay PNG (video input only).
    notes : tuple of str
        Warnings met while reading (skipped rows, stage-one summary).
    stage1_csv : Path or None
        The l1 table written by stage one (video input), else None.
    """

    table: Any
    meta: dict
    overlay: Path | None
    notes: tuple
    stage1_csv: Path | None


def load_input(path: str | os.PathLike, *, workdir: str | os.PathLike,
               fps: float | None = None, d1_m: float | None = None,
               px_per_m: float | None = None, t1_frame: int | None = None,
               progress: bool = True, time_column: str | None = None,
               length_column: str | None = None, films: str = "auto") -> LoadedInput:
    """Load one input of ``foamt1 run``: a CSV, or a video / folder of frames (stage one runs).

    Parameters
    ----------
    path : path
        ``.csv`` of l1(t), a video file (:data:`VIDEO_SUFFIXES`) or a folder of frames.
    workdir : path
        Where stage one writes its table (``<stem>_l1.csv`` + sidecar) and overlay PNG.
    fps : float, optional
        Frame rate, 1/s (video: default the container's; frame folders need it).
    d1_m : float, optional
        Fixed-pin spacing, m (default 0.04 for stage one's calibration).
    px_per_m : float, optional
        Scale for an ``l1_px`` column.
    t1_frame : int, optional
        Manual T1 frame for stage one.
    progress : bool
        tqdm bar during extraction.
    time_column, length_column : str, optional
        CSV input: ``"NAME"`` or ``"NAME:UNIT"`` of other time and length columns
        (:func:`read_l1_csv`).
    films : {"auto", "dark", "bright"}
        Video input: film polarity for stage one (see :func:`pipeline.extract.extract`).

    Raises
    ------
    InputError
        Unreadable or invalid input (what, where, fix).
    """
    import logging

    p = Path(path)
    if p.suffix.lower() == ".csv":
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", QualityWarning)  # kept in notes instead
            inp = read_l1_csv(p, px_per_m=px_per_m, time_column=time_column,
                              length_column=length_column)
        return LoadedInput(inp.table, inp.meta, None, tuple(inp.notes), None)
    if p.is_dir() or p.suffix.lower() in VIDEO_SUFFIXES:
        if not p.exists():
            raise InputError("input not found", str(p), "check the path")
        if p.is_dir() and any((p / f).is_file() for f in ("report.md", "summary.csv",
                                                          "index.md")):
            raise InputError("this is a foamt1 report folder, not a folder of frames", str(p),
                             "give the video, the frame folder or the l1 CSV it was made from")
        try:
            from .extract import extract
        except ImportError:
            raise InputError("video/frame input needs stage one (pipeline.extract), which is "
                             "not available in this installation", str(p),
                             "extract l1(t) to a CSV first, or update foamt1") from None
        res = extract(str(p), None, fps=fps, d1_m=d1_m if d1_m else 0.04, t1_frame=t1_frame,
                      progress=progress, films=films)
        stem = p.stem or p.name
        csv = Path(workdir) / f"{stem}_l1.csv"
        res.write(csv)
        overlay = None
        try:
            from .overlay import overlay_strip

            overlay = overlay_strip(str(p), res, Path(workdir) / f"{stem}_overlay.png",
                                    fps=fps)
        except (ImportError, OSError, ValueError, InputError) as exc:
            logging.getLogger(__name__).warning("%s: no overlay (%s)", p, exc)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", QualityWarning)
            inp = read_l1_csv(csv, px_per_m=px_per_m)
        notes = tuple(inp.notes) + ((f"stage one: {res.message}",) if res.message else ())
        # the full stage-one sidecar (calibration, appearance, options) for what follows the
        # fit, e.g. the closure test of pipeline.closure
        meta = {**inp.meta, "stage1": dict(getattr(res, "meta", None) or {})}
        if meta["stage1"].get("synthetic"):
            meta["synthetic"] = True
        return LoadedInput(inp.table, meta, overlay, notes, csv)
    if not p.exists():
        raise InputError("input not found", str(p), "check the path")
    raise InputError(f"unknown input type {p.suffix!r}", str(p),
                     "give a .csv of l1(t), a video file or a folder of frames")


def device_geometry(meta: dict, *, d1_m: float | None = None, d2_m: float | None = None,
                    w: float | None = None, where: str = "input") -> tuple[float, float]:
    """``(d1 in m, w = d2/d1)`` from options (first) or the calibration sidecar.

    Order: ``w``; else ``d2_m / d1``; else the sidecar's ``w``; else its ``d2_m / d1``.
    ``d1`` is the option, else the sidecar's ``d1_m``, else 0.04 m.

    Raises
    ------
    InputError
        If nothing gives the width (a CSV without sidecar needs ``--d2`` or ``--w``).
    """
    d1 = d1_m if d1_m is not None else meta.get("d1_m", 0.04)
    if w is not None:
        ww = w
    elif d2_m is not None:
        ww = d2_m / d1
    elif meta.get("w") is not None:
        ww = meta["w"]
    elif meta.get("d2_m") is not None:
        ww = meta["d2_m"] / d1
    else:
        raise InputError("the device width is unknown", where,
                         "give --d2 (m) or --w (= d2/d1); a CSV without sidecar has no "
                         "calibration")
    return float(d1), float(ww)
