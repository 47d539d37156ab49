"""The l1 table: the one format between stage one (video -> l1(t)) and the fit.

A CSV with one row per frame (columns :data:`L1_COLUMNS`) and a JSON sidecar ``<name>.json``
beside it (calibration, fps, T1 frame, provenance; keys :data:`META_KEYS`). Both are written
atomically: a failure never leaves a half-written table.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from .errors import InputError

#: Columns, in order, with units.
L1_COLUMNS: dict[str, str] = {
    "frame": "frame index in the source (0-based, int)",
    "t_s": "time since the T1 (s), negative before it",
    "l1_px": "vertex-to-vertex length of the new film (image px)",
    "l1_m": "vertex-to-vertex length of the new film (m, device frame)",
    "l1_arc_px": "arc length of the new film (image px)",
    "l1_arc_m": "arc length of the new film (m)",
    "l1_err_px": "1-sigma uncertainty of l1_px from the vertex fits (px)",
    "xl_px": "left vertex x (image px)", "yl_px": "left vertex y (image px)",
    "xr_px": "right vertex x (image px)", "yr_px": "right vertex y (image px)",
    "xl_m": "left vertex x (device m)", "yl_m": "left vertex y (device m)",
    "xr_m": "right vertex x (device m)", "yr_m": "right vertex y (device m)",
    "l_old_px": "length of the old central film before the T1 (px)",
    "ok": "True if l1 was measured with no quality problem (bool)",
    "flags": "';'-separated reasons (no_films, no_vertex, pre_t1, short_l1, blur, ...)",
}

#: Sidecar keys the fitting stage relies on (all are always written).
META_KEYS = ("px_per_m", "d1_m", "d2_m", "w", "fps", "t1_frame", "t1_time_s", "source",
             "n_frames", "foamt1_version")


def json_safe(obj):
    """JSON-safe copy: numpy -> python, NaN/inf -> None, paths -> str."""
    if isinstance(obj, dict):
        return {str(k): json_safe(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [json_safe(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return json_safe(obj.tolist())
    if isinstance(obj, (np.bool_, bool)):
        return bool(obj)
    if isinstance(obj, (np.integer,)):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        v = float(obj)
        return v if math.isfinite(v) else None
    if isinstance(obj, Path):
        return str(obj)
    return obj


def sidecar_path(path) -> Path:
    """``l1.csv`` -> ``l1.json``."""
    p = Path(path)
    return p.with_suffix(".json")


def write_l1_csv(table, path, meta: dict) -> tuple[Path, Path]:
    """Write the l1 table and its JSON sidecar atomically.

    Parameters
    ----------
    table : pandas.DataFrame
        Must hold every column of :data:`L1_COLUMNS` (extra columns are kept after them).
    path : str or Path
        CSV path; the sidecar goes to the same name with ``.json``.
    meta : dict
        Sidecar content; must hold :data:`META_KEYS`.

    Returns
    -------
    (csv_path, json_path)
    """
    from .atomic import atomic_path, write_text_atomic

    missing = [c for c in L1_COLUMNS if c not in table.columns]
    if missing:
        raise ValueError(f"l1 table lacks columns {missing}")
    lacking = [k for k in META_KEYS if k not in meta]
    if lacking:
        raise ValueError(f"l1 sidecar lacks keys {lacking}")
    cols = list(L1_COLUMNS) + [c for c in table.columns if c not in L1_COLUMNS]
    out = table[cols].copy()
    out["ok"] = out["ok"].astype(bool)
    out["flags"] = out["flags"].fillna("").astype(str)
    path = Path(path)
    js = sidecar_path(path)
    doc = json_safe({"format": "foamt1-l1", "format_version": 1, **meta,
                  "columns": L1_COLUMNS})
    with atomic_path(path) as tmp:
        out.to_csv(tmp, index=False, float_format="%.9g")
        write_text_atomic(js, json.dumps(doc, indent=2, allow_nan=False))
    return path, js


def read_l1_csv(path):
    """Read a table written by :func:`write_l1_csv`.

    Returns
    -------
    (pandas.DataFrame, dict)
        The table (``frame`` int, ``ok`` bool, ``flags`` str) and the sidecar.

    Raises
    ------
    InputError
        Missing file/sidecar, missing columns, or a sidecar that is not foamt1's.
    """
    import pandas as pd

    path = Path(path)
    if not path.exists():
        raise InputError("l1 table not found", where=str(path))
    js = sidecar_path(path)
    if not js.exists():
        raise InputError("JSON sidecar missing", where=str(js),
                         fix="tables from other tools need d1_m/d2_m/fps given explicitly")
    try:
        meta = json.loads(js.read_text(encoding="utf-8"))
    except (OSError, json.JSONDecodeError) as exc:
        raise InputError(f"sidecar is not valid JSON ({exc})", where=str(js)) from None
    if meta.get("format") != "foamt1-l1":
        raise InputError("sidecar is not a foamt1 l1 sidecar", where=str(js))
    try:
        df = pd.read_csv(path, keep_default_na=True)
    except (OSError, ValueError) as exc:
        raise InputError(f"cannot parse CSV ({exc})", where=str(path)) from None
    missing = [c for c in L1_COLUMNS if c not in df.columns]
    if missing:
        raise InputError(f"columns {missing} missing", where=str(path),
                         fix="was this table written by `foamt1 extract`?")
    df["frame"] = df["frame"].astype(int)
    df["ok"] = df["ok"].astype(str).str.lower().isin(["true", "1"])
    df["flags"] = df["flags"].fillna("").astype(str)
    return df, meta
