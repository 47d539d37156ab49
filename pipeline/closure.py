r"""Systematic error of a video fit by a closure test on SYNTHETIC replicas of the run.

A fit's standard errors (:mod:`pipeline.fit`) are statistical: they follow from the scatter of
l1(t) about the model. Stage one also has systematic, time-correlated errors of a few
hundredths of a pixel (the vertex extrapolated across the junction, the film width, the codec),
and the parts of such an error that look like a change of (T_lambda, mu_hat, E_hat) are
absorbed by the fit: they move the result without showing in the residuals. No
residual-based error (Newey-West, cluster-robust) can see them. What can is the experimental
physicist's closure test: make a replica of the measurement whose truth is known, analyse it
the same way, and take how far the analysis lands from that truth as the systematic error.

:func:`closure_test` builds each replica from what the run itself measured, nothing else:

* films: the fitted model simulated at the fitted (mu_hat, E_hat), its time scale T_lambda and
  the measured geometry (w from the calibration, the fit's l0), at the run's frame times
  counted from the fitted T1 instant (t0), same frame rate, same number of frames, the
  pre-T1 phase shortened to at most :data:`MAX_PRE_FRAMES` frames;
* camera: the calibration's homography (so the replica has the run's scale, rotation and
  perspective) and image size; the codec of the input file (MJPG, mp4v, ... or lossless);
* look: the run's own static background (its last frame with the films median-filtered away,
  :func:`background_field`), polarity (stage one's appearance), pin grey level and radius
  from the run; film width, film contrast and pixel noise adjusted in a few rounds until
  stage one measures on replica frames what it measures on the run's last frames (its own
  width and ridge amplitude; the robust sigma of the high-pass image, :func:`pixel_noise`).

The replicas (:data:`N_REPLICAS`, with different noise seeds; rendered and extracted in
parallel processes) are drawn by :func:`pipeline.synthetic.render_experiment` (SYNTHETIC,
labelled so), extracted by stage one exactly like a user's video
(:func:`pipeline.inputs.load_input`), and fitted with the same options. Per quantity, the
replicas' errors ``replica fit - replica truth`` give a mean offset (the systematic part) and
a scatter (the random error of a single run, which the fit's residual-based stderr
underestimates when stage one's errors are larger while the films move fast than on the
plateau). The reported error beyond the statistical one is
``sys_err = sqrt(offset^2 + max(scatter^2 - stderr^2, 0))`` and the combined error
``total_err = hypot(stderr, sys_err) = sqrt(max(stderr, scatter)^2 + offset^2)``
(:meth:`Closure.sys_err`, :func:`with_systematics`).

What it does not know: a look the renderer cannot draw (real films' optics, reflections,
depth of field, an illumination that changes with time) and model error (the replicas obey
the model exactly). On footage far from the renderer's looks the estimate is of stage one's
geometric and kinematic error at the run's resolution, speed, film width and noise (where the
measured systematics come from), not of everything. With a few replicas the offset still
holds scatter/sqrt(n) of noise: a conservative estimate.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

#: quantities whose systematic error is reported (``values`` and ``derived`` of a FitResult)
VALUE_KEYS = ("T_lambda_s", "mu_hat", "E_hat")
DERIVED_KEYS = ("lambda", "mu", "E", "lambda_paper_Pa_s", "mu_paper_mPa_m_s", "E_paper_mN_m")
#: models whose simulation has film shapes to draw
MODELS = ("vfst", "vf", "st")
#: at most this many pre-T1 frames in the replica (they only serve the T1 detection)
MAX_PRE_FRAMES = 30
#: rounds of look matching (each renders and measures a short clip)
MATCH_ROUNDS = 6
#: frames at the end of the run (plateau) on which the look is measured and matched
MATCH_FRAMES = 4
#: replicas (noise seeds) per closure test: the bias is their mean. Their scatter is known to
#: 1/sqrt(2 (n - 1)): +-32 % with 6 (with 4, +-41 %: on the bundled BLG video 4 replicas gave a
#: lambda scatter of 0.9 %, 12 others 2.6 %)
N_REPLICAS = 6
#: time stepping of the replica's simulation: its truth must be exact well below stage one's
#: errors (at 1e-4 a curve carries ~0.01 px of numerical noise)
REPLICA_RTOL = 1e-6
#: fourcc (as OpenCV reports it) -> the renderer's codec
_CODEC_OF_FOURCC = {"MJPG": "MJPG", "mjpg": "MJPG", "MJPEG": "MJPG", "mp4v": "mp4v",
                    "MP4V": "mp4v", "FMP4": "mp4v", "XVID": "mp4v", "DIVX": "mp4v",
                    "avc1": "mp4v", "h264": "mp4v", "H264": "mp4v", "FFV1": "FFV1"}
_EXT = {"MJPG": ".avi", "FFV1": ".avi", "mp4v": ".mp4", "png-folder": ""}


@dataclass(frozen=True)
class Closure:
    """Outcome of :func:`closure_test`.

    Attributes
    ----------
    success : bool
        False if the replica could not be made, extracted or fitted (``message`` says why);
        then ``bias`` is empty and no systematic error is reported.
    message : str
        What was done, or what went wrong.
    bias : dict
        Replica fit minus replica truth, per quantity of :data:`VALUE_KEYS` and
        :data:`DERIVED_KEYS` (units of the quantity: s, 1, Pa·s/m, N/m, paper labels).
    truth, fitted : dict
        The replica's generating values (the run's fit) and the replica's fitted values.
    look : dict
        The renderer's look used (grey levels 0..1, widths in px).
    settings : dict
        Codec, seed, frames, fps, times, matching record, wall time per step (s).
    """

    success: bool
    message: str
    bias: dict = field(default_factory=dict)
    truth: dict = field(default_factory=dict)
    fitted: dict = field(default_factory=dict)
    look: dict = field(default_factory=dict)
    settings: dict = field(default_factory=dict)

    def sys_err(self, key: str, stderr: float = 0.0) -> float:
        """The error of ``key`` beyond the fit's statistical ``stderr``.

        ``sqrt(bias^2 + max(spread^2 - stderr^2, 0))``: the replicas' mean offset from their
        truth, plus their scatter where it exceeds the statistical error (stage one's errors
        are larger while the films move fast than on the plateau, which the residual-based
        error does not see). So ``hypot(stderr, sys_err) = sqrt(max(stderr, spread)^2 +
        bias^2)``. One replica: ``|bias|``. NaN if unknown.
        """
        v = self.bias.get(key, math.nan)
        if v is None or not math.isfinite(float(v)):
            return math.nan
        sp = (self.settings.get("spread") or {}).get(key, math.nan)
        st = float(stderr) if stderr is not None and math.isfinite(float(stderr)) else 0.0
        extra = 0.0
        if sp is not None and math.isfinite(float(sp)):
            extra = max(float(sp) ** 2 - st ** 2, 0.0)
        return math.sqrt(float(v) ** 2 + extra)

    def to_dict(self) -> dict:
        return {"method": "closure test on SYNTHETIC replicas of the run",
                "success": self.success, "message": self.message,
                "bias": dict(self.bias), "truth": dict(self.truth),
                "fitted": dict(self.fitted), "look": dict(self.look),
                "settings": dict(self.settings)}


# --------------------------------------------------------------------------- measurements
def video_codec(path) -> str:
    """The renderer codec closest to how ``path`` was recorded (frame folders: lossless)."""
    p = Path(path)
    if p.is_dir():
        return "png-folder"
    import cv2

    cap = cv2.VideoCapture(str(p))
    try:
        code = int(cap.get(cv2.CAP_PROP_FOURCC) or 0)
    finally:
        cap.release()
    cc = "".join(chr((code >> (8 * i)) & 0xFF) for i in range(4)).strip("\x00 ")
    if cc in _CODEC_OF_FOURCC:
        return _CODEC_OF_FOURCC[cc]
    # unknown or lossless codecs (raw, png, tiff, ...): draw lossless
    return "FFV1" if p.suffix.lower() == ".avi" else "png-folder"


def pixel_noise(frame: np.ndarray) -> float:
    """Robust pixel noise (grey levels): 1.4826 MAD of the frame minus its 2 px blur.

    The blur removes the background's slow variations; films and pins are a small fraction of
    the pixels, so the median absolute deviation is the noise's.
    """
    import cv2

    f = np.asarray(frame, np.float32)
    hp = f - cv2.GaussianBlur(f, (0, 0), 2.0)
    med = float(np.median(hp))
    # a blur of white noise keeps a part of it: sigma(x - G*x) = sigma sqrt(1 - 1/(8 pi s^2))
    corr = math.sqrt(1.0 - 1.0 / (8.0 * math.pi * 2.0 ** 2))
    return 1.4826 * float(np.median(np.abs(hp - med))) / corr


def _grey_levels(frame: np.ndarray, cal) -> tuple[float, float]:
    """(background, pin) grey levels of a frame, 0..1 (pin: NaN if no pins are known)."""
    f = _as_u8(frame).astype(np.float32)
    scale = 255.0
    bg = float(np.median(f)) / scale
    pin = math.nan
    if cal is not None and cal.has_pins and math.isfinite(cal.pin_radius_px):
        h, w = f.shape[:2]
        yy, xx = np.mgrid[0:h, 0:w]
        vals = []
        for cx, cy in cal.pins_px:
            m = (xx - cx) ** 2 + (yy - cy) ** 2 <= (0.5 * cal.pin_radius_px) ** 2
            if m.any():
                vals.append(f[m])
        if vals:
            pin = float(np.median(np.concatenate(vals))) / scale
    return bg, pin


def background_field(frame: np.ndarray, film_width_px: float) -> np.ndarray:
    """The frame's static background (grey levels 0..1): films removed by a median filter
    several film widths across, then smoothed (the noise averaged out)."""
    import cv2

    k = int(2 * math.ceil(2.0 * max(float(film_width_px), 1.0)) + 1)
    k = max(min(k, 31), 5)
    med = cv2.medianBlur(_as_u8(frame), k).astype(np.float32)
    return cv2.GaussianBlur(med, (0, 0), 0.5 * k) / 255.0


def _measure(frame: np.ndarray, cal) -> dict:
    from .detect import estimate_appearance

    app = estimate_appearance(frame, cal)
    return {"dark_films": bool(app.dark_films), "width_px": float(app.width_px),
            "amplitude": float(app.amplitude), "noise_grey": pixel_noise(frame)}


# --------------------------------------------------------------------------- the replica
def _device_to_px(cal, pins_d1: np.ndarray, d1_m: float, shift_m=(0.0, 0.0)) -> np.ndarray:
    """Homography from the renderer's device coordinates (d1 units, frame of ``pins_d1``) to
    the run's image px, through the calibration's device metres."""
    from .synthetic import device_frame

    origin, R = device_frame(pins_d1)
    M = np.eye(3)
    M[:2, :2] = d1_m * R
    M[:2, 2] = -d1_m * (R @ origin) + np.asarray(shift_m, float)
    H = np.asarray(cal.H_inv, float) @ M
    return H / H[2, 2]


def _frame_times(table, fps: float, t0: float, video_first: int = 0, t1_frame: int = 0
                 ) -> tuple[np.ndarray, int, int]:
    """Post-T1 replica times (s since the T1), number of pre-T1 frames, run's first post-T1
    frame. ``table`` may hold post-T1 rows only (the fitted table): the pre-T1 frames are
    those of the video before the first post-T1 one (``video_first``: the video's first
    frame index)."""
    t = table["t_s"].to_numpy(float)
    if "frame" in table.columns:
        fr = table["frame"].to_numpy(int)
    else:  # the fitted table: frame = T1 frame + whole frame intervals since the T1
        fr = t1_frame + np.floor(t * fps + 1e-6).astype(int)
    good = np.isfinite(t)
    t, fr = t[good], fr[good]
    tau = t - t0  # physical time since the (fitted) T1 instant
    post = tau > 0
    if post.sum() < 5:
        raise ValueError("fewer than 5 frames after the fitted T1 instant")
    k1 = int(np.argmax(post))
    first = float(tau[k1])
    n_post = int(fr.max() - fr[k1] + 1)
    n_pre = int(min(max(int(fr[k1]) - int(video_first), int(np.sum(~post))), MAX_PRE_FRAMES))
    return first + np.arange(n_post) / fps, n_pre, int(fr[k1])


def _simulate_shapes(model: str, theta: dict, w: float, l0: float, sim_params: dict,
                     tau: np.ndarray):
    from simulator import Geometry, Params, simulate

    from .synthetic import snapshots_at

    sp = {k: v for k, v in dict(sim_params or {}).items() if k != "rtol"}
    params = Params(**sp, **theta, rtol=REPLICA_RTOL)
    geom = Geometry.symmetric(w, l0)
    res = simulate(model, params, geom, snapshot_times=tau,
                   t_max=float(tau[-1]) * 1.5 + 50.0)
    if not res.success:
        raise RuntimeError(f"replica simulation failed: {res.message}")
    return snapshots_at(res, tau), geom


def _read_last(path: Path, fps: float, n: int) -> list[np.ndarray]:
    """The last ``n`` decodable frames of a video or folder."""
    from .frames import open_frames

    fr = open_frames(str(path), fps=fps)
    try:
        out = []
        for i in range(max(len(fr) - n, 0), len(fr)):
            try:
                out.append(_as_u8(np.asarray(fr[i])))
            except Exception:  # noqa: BLE001 - a truncated tail: use what decodes
                continue
        if not out:
            raise ValueError(f"no frame of {path} could be read")
        return out
    finally:
        close = getattr(fr, "close", None)
        if close:
            close()


def _as_u8(frame: np.ndarray) -> np.ndarray:
    """8-bit grey levels (the replicas are 8-bit): 16-bit frames scaled by 255/65535, float
    frames by their maximum, so that widths, contrasts and noise compare across the two."""
    f = np.asarray(frame)
    if f.dtype == np.uint8:
        return f
    top = 65535.0 if f.dtype == np.uint16 else float(max(np.nanmax(f), 1e-12))
    return np.clip(np.rint(f.astype(np.float64) * (255.0 / top)), 0, 255).astype(np.uint8)


def _measure_frames(frames: list[np.ndarray], cal) -> dict:
    """Median of :func:`_measure` over frames (the plateau: films still)."""
    ms = [_measure(f, cal) for f in frames]
    out = {k: float(np.median([m[k] for m in ms])) for k in ("width_px", "amplitude",
                                                             "noise_grey")}
    out["dark_films"] = bool(np.median([m["dark_films"] for m in ms]) >= 0.5)
    return out


def _match_look(target: dict, bg: float, pin: float, pin_r_d1: float, render, cal,
                work: Path, codec: str) -> tuple[Any, list]:
    """Look whose replica frames measure like the run's (width, amplitude, noise).

    ``render(look, path, codec)`` draws a short replica clip and returns its last frames;
    ``cal`` is the run's calibration (the replica shares its camera)."""
    from .synthetic import LOOKS, Look

    base = LOOKS["backlit" if target["dark_films"] else "reflected"]
    dark = bool(target["dark_films"])
    bg = float(np.clip(bg, 0.02, 0.98))
    # first guesses: box-equivalent width ~ drawn width; ridge amplitude ~ film contrast
    width = float(np.clip(target["width_px"], 0.5, 20.0))
    amp = target["amplitude"] / 255.0
    level = float(np.clip(amp / bg if dark else amp, 0.02, 0.98 if dark else 1.0 - bg))
    noise = float(np.clip(2.0 * target["noise_grey"] / 255.0 / (1.0 + math.sqrt(bg)), 0.0, 0.3))
    history = []
    look = None
    n_lo, n_hi = 0.0, math.inf  # noise bracket: compression makes it far from linear
    for k in range(MATCH_ROUNDS):
        look = Look(name="replica", background=bg, unevenness=0.0, film_level=level,
                    dark_films=dark, film_width_px=width,
                    pin_radius_d1=pin_r_d1 if math.isfinite(pin_r_d1) else base.pin_radius_d1,
                    pin_level=pin if math.isfinite(pin) else base.pin_level,
                    noise=noise, blur=0.0, vignette=0.0)
        frames = render(look, work / f"match{k}{_EXT[codec]}", codec)
        got = _measure_frames(frames, cal)
        history.append({"round": k, "film_width_px": width, "film_level": level,
                        "noise": noise, "measured": got})
        dw = target["width_px"] - got["width_px"]
        ra = target["amplitude"] / max(got["amplitude"], 1e-6)
        tn, gn = target["noise_grey"], got["noise_grey"]
        noise_ok = abs(gn - tn) <= max(0.05 * tn, 0.05)
        if abs(dw) < 0.02 and abs(ra - 1) < 0.01 and noise_ok:
            break
        # the box-equivalent width grows one for one with the drawn width (plus the blur of
        # sampling): additive steps; the ridge amplitude is proportional to the contrast
        width = float(np.clip(width + dw, 0.3, 20.0))
        level = float(np.clip(level * ra, 0.02, 0.98 if dark else 1.0 - bg))
        if not noise_ok:
            if gn < tn:
                n_lo = noise
            else:
                n_hi = noise
            if math.isfinite(n_hi):
                noise = math.sqrt(max(n_lo, 1e-4) * n_hi) if n_lo > 0 else 0.5 * n_hi
            else:
                noise = max(noise, 1e-4) * (min(tn / gn, 4.0) if gn > 1e-6 else 4.0)
            noise = float(np.clip(noise, 0.0, 0.3))
    return look, history


def _replica_job(job: dict) -> dict:
    """Render one replica and run stage one on it (a worker process's whole task)."""
    from .inputs import load_input
    from .synthetic import render_experiment

    walls = {}
    t = time.perf_counter()
    render_experiment(job["shapes"], job["times"], path=job["path"], codec=job["codec"],
                      look=job["look"], seed=job["seed"], pre_t1_s=job["pre_t1_s"],
                      progress=False, **job["common"])
    walls["render_s"] = time.perf_counter() - t
    t = time.perf_counter()
    got = load_input(job["path"], workdir=job["stage1_dir"], fps=job["fps"], d1_m=job["d1"],
                     t1_frame=job["t1_frame"], progress=False, films=job.get("films", "auto"))
    walls["extract_s"] = time.perf_counter() - t
    return {"table": got.table, "meta": {k: v for k, v in got.meta.items() if k != "stage1"},
            "walls": walls}


def _run_jobs(jobs: list[dict], n_workers: int, progress: bool = False) -> list:
    """Results of :func:`_replica_job` (exceptions in place of failed jobs); in parallel
    spawned processes when there are several jobs and cores, else here."""
    from tqdm.auto import tqdm

    out: list = [None] * len(jobs)
    bar = tqdm(total=len(jobs), desc="closure replicas", unit="replica", disable=not progress)
    try:
        if len(jobs) > 1 and n_workers > 1:
            import multiprocessing
            from concurrent.futures import ProcessPoolExecutor, as_completed

            from .sweep import stop_pool

            try:
                ex = ProcessPoolExecutor(max_workers=min(n_workers, len(jobs)),
                                         mp_context=multiprocessing.get_context("spawn"))
                try:
                    futs = {ex.submit(_replica_job, j): i for i, j in enumerate(jobs)}
                    for f in as_completed(futs):
                        try:
                            out[futs[f]] = f.result()
                        except Exception as exc:  # noqa: BLE001 - reported per replica
                            out[futs[f]] = exc
                        bar.update()
                except BaseException:  # interrupted: no worker left running
                    stop_pool(ex)
                    raise
                ex.shutdown(wait=True)
            except (RuntimeError, OSError):
                pass  # worker processes cannot start (no __main__ guard): go on here
            from concurrent.futures import BrokenExecutor

            broken = [i for i, o in enumerate(out) if o is None or isinstance(o, BrokenExecutor)]
            if not broken:
                return out
            for i in broken:  # the workers died on start-up: these run here instead
                out[i] = None
            bar.reset(total=len(jobs))
            bar.update(len(jobs) - len(broken))
        for i, j in enumerate(jobs):
            if out[i] is not None:
                continue
            try:
                out[i] = _replica_job(j)
            except Exception as exc:  # noqa: BLE001 - reported per replica
                out[i] = exc
            bar.update()
        return out
    finally:
        bar.close()


def closure_test(result, table, meta: dict, *, source, fit_options: dict, workdir,
                 n_replicas: int = N_REPLICAS, seed: int = 20261213, n_workers: int | None = None,
                 progress: bool = False) -> Closure:
    """Stage one's systematic error on this run, from SYNTHETIC replicas (see the module doc).

    Parameters
    ----------
    result : pipeline.fit.FitResult
        The run's fit (joint or paper method; models :data:`MODELS`).
    table : DataFrame
        The l1 table that was fitted (stage one's output: ``frame``, ``t_s``).
    meta : dict
        Its sidecar (:func:`pipeline.inputs.load_input` of a video: ``stage1`` holds stage
        one's ``calibration``, ``appearance``, ``options``).
    source : path
        The run's video file or frame folder (last frames measured, codec read).
    fit_options : dict
        Keyword arguments of :func:`pipeline.fit.fit_l1` used for the run (``gamma_eq``,
        ``d1_m``, ``l0``, ``criterion``, ``sim_params``, ``cache_dir``, ``weights``,
        ``t0_window_s``, ``model``, ``method``); ``w`` is re-measured from each replica's own
        calibration, as for the run.
    workdir : path
        Scratch folder (the replica videos are written there).
    n_replicas : int
        Replicas with different noise seeds (default :data:`N_REPLICAS`); the bias is their
        mean and their scatter is compared with the statistical error (:meth:`Closure.sys_err`).
    seed : int
        Seed of the first replica's noise and background (then ``seed + i``).
    n_workers : int, optional
        Processes rendering and extracting replicas at once (default: the cores).

    Returns
    -------
    Closure
        Never raises for a run it cannot replicate: ``success`` False and the reason.
    """
    import os
    from dataclasses import asdict

    from .calibrate import Calibration
    from .fit import W_SNAP, fit_l1
    from .inputs import device_geometry
    from .synthetic import render_experiment

    walls: dict[str, float] = {}
    t_start = time.perf_counter()
    try:
        if not getattr(result, "success", False):
            return Closure(False, "no closure test: the fit did not succeed")
        model = str(result.model)
        if model not in MODELS:
            return Closure(False, f"no closure test for model {model!r} (no film shapes to "
                           f"draw; available for {', '.join(MODELS)})")
        meta = {**meta, **(meta.get("stage1") or {})}
        if "calibration" not in meta or "appearance" not in meta:
            return Closure(False, "no closure test: the input has no stage-one calibration "
                           "(CSV input); run foamt1 on the video")
        n_replicas = int(n_replicas)
        if n_replicas < 1:
            raise ValueError(f"n_replicas must be >= 1, got {n_replicas}")
        cal = Calibration.from_dict(meta["calibration"])
        fps = float(meta["fps"])
        d1 = float(fit_options.get("d1_m", cal.d1_m))
        w = float(result.inputs["w"])
        l0 = float(fit_options.get("l0", result.inputs.get("l0", 0.05)))
        vals = result.values
        T = float(vals.loc["T_lambda_s", "value"])
        t0 = float(vals.loc["t0_s", "value"]) if "t0_s" in vals.index else 0.0
        names = [n for n in ("mu_hat", "E_hat") if n in vals.index]
        theta = {n: float(vals.loc[n, "value"]) for n in names}
        times, n_pre, first_frame = _frame_times(table, fps, t0,
                                                 int(meta.get("first_frame", 0) or 0),
                                                 int(meta.get("t1_frame", 0) or 0))
        codec = video_codec(source)
        work = Path(workdir)
        work.mkdir(parents=True, exist_ok=True)

        t = time.perf_counter()
        shapes, geom = _simulate_shapes(model, theta, w, l0,
                                        fit_options.get("sim_params") or {}, times / T)
        walls["simulate_s"] = time.perf_counter() - t
        pins = np.asarray(geom.pins, float)
        shift = (0.0, 0.0)
        if not cal.has_pins:  # scale-only calibration: place the films where the run's are
            have = all(c in table.columns for c in ("xl_m", "yl_m", "xr_m", "yr_m"))
            fin = table[np.isfinite(table["xl_m"].to_numpy(float))].tail(20) if have else None
            if fin is None or not len(fin):
                return Closure(False, "no closure test: scale-only calibration without vertex "
                               "positions to place the replica")
            mid = 0.5 * np.array([fin["xl_m"].median() + fin["xr_m"].median(),
                                  fin["yl_m"].median() + fin["yr_m"].median()])
            shift = tuple(mid - np.array([0.5 * w * d1, 0.0]))
        H = _device_to_px(cal, pins, d1, shift)
        h_px, w_px = (int(v) for v in cal.image_shape)
        if h_px <= 0 or w_px <= 0:
            return Closure(False, "no closure test: the calibration has no image size")

        t = time.perf_counter()
        frames = _read_last(Path(source), fps, MATCH_FRAMES)
        target = _measure_frames(frames, cal)
        bg, pin = _grey_levels(frames[-1], cal)
        pin_r_d1 = (cal.pin_radius_px / cal.px_per_m / d1
                    if math.isfinite(cal.pin_radius_px) else math.nan)
        bg_img = background_field(frames[-1], target["width_px"])
        if bg_img.shape != (h_px, w_px):
            return Closure(False, f"no closure test: frames are {bg_img.shape[::-1]} px, the "
                           f"calibration says {(w_px, h_px)}")
        common = dict(pins=pins, width_px=w_px, height_px=h_px, fps=fps, d1_m=d1,
                      homography=H, px_per_d1=cal.px_per_m * d1, smooth=4,
                      background_image=bg_img)
        k_end = len(shapes) - MATCH_FRAMES

        def render_clip(look, path, codec_):
            render_experiment(shapes[k_end:], times[k_end:] - times[k_end] + 0.5 / fps,
                              path=path, codec=codec_, look=look, seed=seed - 1, **common)
            return _read_last(path, fps, MATCH_FRAMES)

        look, history = _match_look(target, bg, pin, pin_r_d1, render_clip, cal, work, codec)
        walls["match_look_s"] = time.perf_counter() - t

        t = time.perf_counter()
        options = meta.get("options") or {}
        manual = options.get("t1_frame_manual")
        # (replicas extracted as the run was: the same film polarity option)
        jobs = [{"shapes": shapes, "times": times, "path": str(work / f"replica{i}{_EXT[codec]}"),
                 "codec": codec, "look": look, "seed": seed + i, "pre_t1_s": n_pre / fps,
                 "common": common, "stage1_dir": str(work / f"stage1_{i}"), "fps": fps,
                 "d1": d1, "t1_frame": n_pre if manual is not None else None,
                 "films": options.get("films", "auto")}
                for i in range(n_replicas)]
        outs = _run_jobs(jobs, (os.cpu_count() or 1) if n_workers is None else int(n_workers),
                        progress)
        walls["render_extract_s"] = time.perf_counter() - t

        t = time.perf_counter()
        opts = {k: v for k, v in fit_options.items() if k not in ("w", "d1_m", "where")}
        opts.setdefault("model", model)
        opts.setdefault("method", result.method)
        per, errors, reps = [], [], []
        for i, o in enumerate(outs):
            if isinstance(o, Exception):
                errors.append(f"replica {i}: {type(o).__name__}: {o}")
                continue
            d1_r, w_r = device_geometry(o["meta"], d1_m=d1)
            # the run's surrogate w when the replica measured the same device (it should, to
            # ~1e-5): its nodes are reused; a w across a snapping boundary would need a whole
            # new set of simulations (minutes) for a 0.1 % change of the model
            w_sim = float(result.inputs.get("w_simulated") or math.nan)
            w_fit = w_sim if abs(w_r / w_sim - 1) < 2 * W_SNAP else w_r
            fit = fit_l1(o["table"], d1_m=d1_r, w=w_fit, conf=False,
                         where=f"closure replica {i}", **opts)
            if not fit.success:
                errors.append(f"replica {i}: fit failed ({fit.message})")
                continue
            b = {}
            for frame_name, keys in (("values", VALUE_KEYS), ("derived", DERIVED_KEYS)):
                a_, b_ = getattr(result, frame_name), getattr(fit, frame_name)
                for k in keys:
                    if k in a_.index and k in b_.index:
                        b[k] = float(b_.loc[k, "value"]) - float(a_.loc[k, "value"])
            per.append(b)
            reps.append({"seed": seed + i, "w_measured": w_r, "w_fitted": w_fit, "bias": b,
                         "walls": o["walls"]})
        walls["fit_s"] = time.perf_counter() - t
        walls["total_s"] = time.perf_counter() - t_start
        if not per:
            return Closure(False, "closure test: no replica could be analysed ("
                           + "; ".join(errors) + ")", settings={"wall_s": walls})
        truth, bias, spread = {}, {}, {}
        for k in per[0]:
            x = np.array([p[k] for p in per if k in p], float)
            src = result.values if k in VALUE_KEYS else result.derived
            truth[k] = float(src.loc[k, "value"])
            bias[k] = float(np.mean(x))
            spread[k] = float(np.std(x, ddof=1)) if x.size > 1 else math.nan
        fitted = {k: truth[k] + bias[k] for k in bias}
        settings = {"codec": codec, "seeds": [seed + i for i in range(n_replicas)],
                    "n_replicas_analysed": len(per), "errors": errors, "fps": fps,
                    "n_pre_t1_frames": n_pre, "n_post_t1_frames": int(times.size),
                    "first_time_s": float(times[0]), "run_first_post_t1_frame": first_frame,
                    "homography_d1_to_px": H.tolist(), "image_shape": [h_px, w_px],
                    "simulation_rtol": REPLICA_RTOL, "look_matching": history,
                    "target": target, "replicas": reps, "spread": spread, "wall_s": walls}
        msg = (f"closure test on {len(per)} SYNTHETIC replica(s) of the run ({times.size} "
               f"post-T1 frames, {codec}, look matched to the run) in {walls['total_s']:.0f} s")
        if errors:
            msg += f"; {len(errors)} replica(s) failed: " + "; ".join(errors)
        return Closure(True, msg, bias, truth, fitted, asdict(look), settings)
    except Exception as exc:  # the main result stands; the systematic error is then unknown
        return Closure(False, f"closure test failed: {type(exc).__name__}: {exc}",
                       settings={"wall_s": walls})


def with_systematics(result, closure: Closure):
    """``result`` with columns ``sys_err`` and ``total_err`` (= hypot(stderr, sys_err)) in
    ``values`` and ``derived``, the closure record in ``inputs["systematics"]`` and a note.

    A failed closure gives NaN columns and a note saying why (the statistical errors stand).
    """
    from .fit import STAT_ONLY_NOTE_START, _determination

    vals, der = result.values.copy(), result.derived.copy()
    for df in (vals, der):
        st = df["stderr"].to_numpy(float)
        s = np.array([closure.sys_err(k, e) if closure.success else math.nan
                      for k, e in zip(df.index, st, strict=True)])
        df["sys_err"] = s
        df["total_err"] = np.hypot(df["stderr"].to_numpy(float), s)
    if closure.success and "determination" in vals.columns:
        # how well a parameter is determined follows the combined error where it is known
        for k in vals.index:
            tot, v = float(vals.loc[k, "total_err"]), float(vals.loc[k, "value"])
            if math.isfinite(tot) and v:
                vals.loc[k, "determination"] = _determination(abs(tot / v))
    if closure.success:
        parts = []
        for k, lab in (("lambda", "λ"), ("mu", "μ"), ("E", "E")):
            if k in der.index:
                v, st, sy = (float(der.loc[k, c]) for c in ("value", "stderr", "sys_err"))
                if math.isfinite(sy) and v:
                    parts.append(f"{lab} {100 * st / abs(v):.2g} % statistical, "
                                 f"{100 * sy / abs(v):.2g} % systematic")
        note = ("Stage one's systematic error measured by a closure test (SYNTHETIC replicas "
                "of this run, rendered, extracted and fitted the same way): " + "; ".join(parts)
                + ". The combined error (total_err) adds the two in quadrature and sets the "
                "determination above; it does not cover a look the renderer cannot draw, nor "
                "model error.")
    else:
        note = f"No systematic error estimate: {closure.message}. The errors are statistical."
    inputs = {**result.inputs, "systematics": closure.to_dict()}
    notes = tuple(n for n in result.notes
                  if not (closure.success and n.startswith(STAT_ONLY_NOTE_START)))
    return replace(result, values=vals, derived=der, inputs=inputs, notes=notes + (note,))
