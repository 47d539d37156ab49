"""``foamt1 extract``: l1(t) from videos or frame folders.

Examples
--------
``foamt1 extract run1.avi -o run1_l1.csv --overlay run1.png``
``foamt1 extract frames_dir/ --fps 1000 --scale 5200 --d2 0.07 -o l1.csv``
``foamt1 extract a.avi b.mp4 c/ -o out/`` (one CSV each in ``out/`` and ``out/summary.csv``)

Each input gives ``<name>.csv`` plus its JSON sidecar ``<name>.json``. A bad input is reported
(file, frame, what to try) and skipped; the others are still processed. Exit code: 0 if all
inputs were extracted, 1 if some failed, 2 if none did (or on a usage error).
"""

from __future__ import annotations

import argparse
from pathlib import Path


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("inputs", nargs="+", metavar="VIDEO_OR_FOLDER",
                        help="video files (.avi .mp4 .mov ...) or folders of png/tif frames")
    parser.add_argument("-o", "--output", required=True,
                        help="CSV path (one input) or output folder (several inputs)")
    parser.add_argument("--fps", type=float, default=None,
                        help="frame rate (1/s); required for frame folders")
    parser.add_argument("--d1", type=float, default=0.04,
                        help="fixed-pin spacing d1 in metres (default 0.04)")
    parser.add_argument("--scale", type=float, default=None, metavar="PX_PER_M",
                        help="pixel scale when the pins are outside the frame")
    parser.add_argument("--d2", type=float, default=None,
                        help="pair spacing d2 in metres (with --scale; the fit needs w=d2/d1)")
    parser.add_argument("--rotation", type=float, default=0.0,
                        help="with --scale: angle of the device axis in the image (deg)")
    parser.add_argument("--calibration", default=None, metavar="FILE",
                        help="calibration JSON (from --save-calibration, or an l1 sidecar)")
    parser.add_argument("--save-calibration", default=None, metavar="FILE",
                        help="write the calibration used (of the first input extracted) to FILE")
    parser.add_argument("--t1-frame", type=int, default=None,
                        help="frame of the T1 (t = 0 there) instead of detecting it; negative if "
                        "the video starts after the T1 (-3: three frames before frame 0)")
    parser.add_argument("--fixed-side", default="left", choices=["left", "right", "top", "bottom"],
                        help="image side of the fixed pin pair (default left)")
    parser.add_argument("--device-frame", default="auto",
                        choices=["auto", "similarity", "homography"],
                        help="image -> device map from the pins (default auto)")
    parser.add_argument("--grey", default="auto", choices=["auto", "bgr"],
                        help="videos: grey from the decoder's luma plane when it checks out on "
                        "frame 0 (auto, default; faster) or always from OpenCV's BGR frame")
    parser.add_argument("--films", default="auto", choices=["auto", "dark", "bright"],
                        help="film polarity: found from the footage (auto, default), or dark "
                        "films on a bright background (backlit) / bright on dark (reflected "
                        "light) where auto misjudges it")
    parser.add_argument("--overlay", default=None, metavar="PNG",
                        help="PNG strip of annotated frames (one input; several: per input "
                        "in the output folder)")
    parser.add_argument("--overlay-video", default=None, metavar="AVI",
                        help="annotated video (one input)")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")


def _one(inp: Path, csv: Path, args, calibration, overlay: Path | None,
         overlay_video: Path | None):
    from ..extract import extract
    from ..overlay import overlay_strip
    from ..overlay import overlay_video as write_overlay_video

    res = extract(inp, calibration, fps=args.fps, d1_m=args.d1, t1_frame=args.t1_frame,
                  progress=not args.no_progress, fixed_side=args.fixed_side,
                  device_frame=args.device_frame, grey=args.grey, films=args.films)
    res.write(csv)
    if overlay is not None:
        overlay_strip(inp, res, overlay, fps=args.fps)
    if overlay_video is not None:
        write_overlay_video(inp, res, overlay_video, fps=args.fps)
    return res


def run(args: argparse.Namespace) -> int:
    import logging
    import sys

    import pandas as pd

    from ..atomic import atomic_path
    from ..calibrate import calibration_from_scale, load_calibration
    from ..errors import InputError, interrupted

    log = logging.getLogger("foamt1.extract")
    inputs = [Path(p) for p in args.inputs]
    if args.scale is not None and args.calibration is not None:
        raise InputError("give --scale or --calibration, not both", where="options")
    calibration = None
    if args.calibration is not None:
        calibration = load_calibration(args.calibration)
    elif args.scale is not None:
        calibration = calibration_from_scale(args.scale, args.d1, d2_m=args.d2,
                                             rotation_deg=args.rotation)
    out = Path(args.output)
    several = len(inputs) > 1
    if out.exists() and not out.is_dir() and out.suffix.lower() != ".csv":
        raise InputError("the output exists and is not a .csv file or a folder", where="-o",
                         fix="give -o NAME.csv (one input) or a folder")
    if several and out.suffix.lower() == ".csv":
        raise InputError("several inputs need an output folder, not a .csv", where="-o",
                         fix="e.g. -o extracted/")
    if not several and out.suffix.lower() != ".csv":
        out = out / f"{inputs[0].stem if inputs[0].suffix else inputs[0].name}.csv"
    rows = []
    n_fail = 0
    names_seen: set[str] = {"summary"}
    saved_cal = False
    for inp in inputs:
        name = inp.stem if inp.suffix else inp.name
        while name in names_seen:  # (two inputs called run.avi in different folders)
            name += "_"
        names_seen.add(name)
        csv = out / f"{name}.csv" if several else out
        ov = None
        if args.overlay is not None:
            ov = Path(args.overlay) if not several else csv.with_name(f"{name}_overlay.png")
        ovv = Path(args.overlay_video) if (args.overlay_video and not several) else None
        try:
            if several and csv.exists() and not _ours(csv):  # (a name made up here)
                raise InputError(f"{csv} exists and is not an l1 table foamt1 wrote (no "
                                 f"sidecar {csv.with_suffix('.json').name} beside it): not "
                                 f"overwritten", where=str(inp),
                                 fix="give another -o, or move that file away")
            res = _one(inp, csv, args, calibration, ov, ovv)
        except Exception as exc:  # one bad input must not stop the batch
            if interrupted(exc):  # Ctrl-C / SIGTERM inside compiled code
                raise KeyboardInterrupt from exc
            n_fail += 1
            msg = str(exc) if isinstance(exc, InputError) else (
                f"{inp}: internal error {type(exc).__name__}: {exc}")
            print(f"foamt1 extract: {msg}", file=sys.stderr)
            rows.append({"input": str(inp), "status": "failed", "csv": "", "n_frames": 0,
                         "n_ok": 0, "t1_frame": None, "stopped_at": None, "message": msg})
            if not isinstance(exc, InputError):
                log.debug("traceback", exc_info=True)
            continue
        if args.save_calibration and not saved_cal:  # (the first input that worked)
            res.calibration.save(args.save_calibration)
            saved_cal = True
        log.info("%s: %s", inp, res.message)
        print(f"{inp}: {res.message} -> {csv}", file=sys.stderr)
        rows.append({"input": str(inp), "status": "ok", "csv": str(csv),
                     "n_frames": res.meta["n_frames"], "n_ok": res.meta["n_ok"],
                     "t1_frame": res.meta["t1_frame"], "stopped_at": res.meta["stopped_at"],
                     "message": res.message})
    if args.save_calibration and not saved_cal:
        print(f"foamt1 extract: --save-calibration: no input was extracted, "
              f"{args.save_calibration} not written", file=sys.stderr)
    if several:
        with atomic_path(out / "summary.csv") as tmp:
            pd.DataFrame(rows).to_csv(tmp, index=False)
        print(f"summary: {out / 'summary.csv'} ({len(inputs) - n_fail} of {len(inputs)} "
              "extracted)", file=sys.stderr)
    if n_fail == len(inputs):
        return 2
    return 1 if n_fail else 0


def _ours(csv: Path) -> bool:
    """An existing CSV written by ``foamt1 extract`` (its JSON sidecar beside it says so)."""
    import json

    side = csv.with_suffix(".json")
    try:
        meta = json.loads(side.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return False
    return isinstance(meta, dict) and "foamt1_version" in meta
