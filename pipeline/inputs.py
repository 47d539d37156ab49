"""Read a measured l1(t) table: a user CSV, or the stage-one table with its JSON sidecar.

Accepted CSV columns
--------------------
``t_s`` (s since the T1; negative before) and exactly one length column, in this order of
preference: ``l1_m`` (m), ``l1_px`` (pixels; needs a scale, ``px_per_m``, from the option or the
sidecar), ``l1_norm`` (l1 / final length). Optional: ``l1_err_m`` (m; or ``l1_err_px`` with a
scale), used as fit weights when every value is positive, ``ok`` (bool),
``frame``, ``flags``. Anything else is ignored; a table without ``t_s`` or a length column is an
:class:`~pipeline.errors.InputError` that lists the columns found.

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
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .errors import InputError, QualityWarning

LENGTH_COLUMNS = ("l1_m", "l1_px", "l1_norm")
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
    return meta


def validate_l1_table(df, *, where: str = "table", px_per_m: float | None = None,
                      min_points: int = 10, meta: dict | None = None) -> L1Input:
    """Check and clean an l1(t) DataFrame (see the module docstring for the policy)."""
    import pandas as pd

    meta = dict(meta or {})
    notes: list[str] = []
    cols = list(df.columns)
    if "t_s" not in cols:
        raise InputError(f"column 't_s' missing; columns found: {cols}", where,
                         "the header must include t_s and one of l1_m, l1_px (+ scale), "
                         "l1_norm")
    length = next((c for c in LENGTH_COLUMNS if c in cols), None)
    if length is None:
        raise InputError(f"no length column; columns found: {cols}", where,
                         "add one of l1_m (metres), l1_px (pixels, with --px-per-m or a "
                         "sidecar) or l1_norm (l1 / final length)")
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
            raise InputError(f"non-numeric value {s.iloc[i]!r} in column {c!r} at data row "
                             f"{i + 1}", where, "only numbers (or empty cells for missing "
                             "values) are allowed")
        num[c] = conv.to_numpy(dtype=float)
    t = num["t_s"]
    l1 = num[length]
    nan = ~(np.isfinite(t) & np.isfinite(l1))
    n_nan = int(nan.sum())
    if n_nan > n_rows / 2:
        raise InputError(f"{n_nan} of {n_rows} rows have a missing time or length", where,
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
        raise InputError(f"{kind} time t_s = {t[i + 1]!r} after {t[i]!r} (valid rows {i + 1} "
                         f"and {i + 2})", where, "times must increase strictly; sort the rows "
                         "and drop repeated frames")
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
        raise InputError(f"non-positive length {la[i]!r} after the T1 (t_s = "
                         f"{t[after][i]!r})", where, "lengths must be > 0")
    k = max(3, n_after // 10)
    head, tail = la[:k], la[-k:]
    noise = float(np.median(np.abs(np.diff(la)))) / math.sqrt(2) + 1e-300
    rise = float(np.median(tail) - np.median(head))
    if not rise > 3 * noise:
        raise InputError(f"no relaxation visible: l1 rises by {rise:.3g} from the first to the "
                         f"last tenth of the record, within 3 noise levels ({noise:.3g})",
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


def read_l1_csv(path: str | os.PathLike, *, px_per_m: float | None = None,
                min_points: int = 10) -> L1Input:
    """Read and validate an l1(t) CSV (and its sidecar, if any).

    Parameters
    ----------
    path : path
        CSV file.
    px_per_m : float, optional
        Scale for an ``l1_px`` column, pixels per metre (overrides the sidecar).
    min_points : int
        Minimum number of valid rows after the T1.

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
    try:
        df = pd.read_csv(p, dtype=str, keep_default_na=False, comment="#")
    except (OSError, ValueError, UnicodeDecodeError) as exc:
        raise InputError(f"cannot read as CSV ({type(exc).__name__}: {exc})", str(p),
                         "the file must be a comma-separated table with a header row") from None
    df.columns = [str(c).strip() for c in df.columns]
    side = find_sidecar(p)
    meta = read_sidecar(side) if side is not None else {}
    return validate_l1_table(df, where=str(p), px_per_m=px_per_m, min_points=min_points,
                             meta=meta)
