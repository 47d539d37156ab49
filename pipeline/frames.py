"""Lazy, random-access, sliceable grey-level frame sequences (pims-like).

:func:`open_frames` opens a video file (whatever OpenCV reads: .avi, .mp4, .mov, ...) or a
folder of image frames (png/tif/bmp/jpg, sorted by name, with ``fps``). Frames are read only
when indexed; slicing returns another lazy sequence. Sequential access (``iter_frames``) is the
fast path: a video is decoded once, in a background thread (OpenCV releases the GIL), and a
video that is truncated or corrupt part-way stops cleanly at the last readable frame, which is
reported (``FrameSequence.stopped_at``).

Every frame is a 2-D array (grey; colour input is converted with OpenCV's BGR->grey weights),
dtype uint8 or uint16 as stored.
"""

from __future__ import annotations

import contextlib
import math
import os
import queue
import threading
from collections.abc import Iterator, Sequence
from pathlib import Path

import numpy as np

from .errors import InputError

VIDEO_SUFFIXES = (".avi", ".mp4", ".mov", ".mkv", ".m4v", ".wmv", ".mpg", ".mpeg", ".webm")
IMAGE_SUFFIXES = (".png", ".tif", ".tiff", ".bmp", ".jpg", ".jpeg", ".pgm", ".ppm")


def _to_grey(img: np.ndarray) -> np.ndarray:
    import cv2

    if img.ndim == 2:
        return img
    if img.ndim == 3 and img.shape[2] == 1:
        return img[:, :, 0]
    if img.ndim == 3 and img.shape[2] == 3:
        return cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
    if img.ndim == 3 and img.shape[2] == 4:
        return cv2.cvtColor(img, cv2.COLOR_BGRA2GRAY)
    raise ValueError(f"unsupported frame shape {img.shape}")


def decode_threads() -> int:
    """Decoder threads for a video: one core fewer than this process may use (at least 1).

    The frames are consumed by a detector running on another core; FFmpeg's default (one
    thread per core) oversubscribes the cores then: on 2 cores, mp4v 640x480 decoding took
    0.35-0.68 ms of CPU per frame with 2 threads against 0.31 ms with 1 (same frames).
    """
    try:
        n = len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        n = os.cpu_count() or 1
    return max(1, n - 1)


def _open_capture(path: Path):
    """``cv2.VideoCapture`` of ``path`` with :func:`decode_threads` decoder threads (a backend
    that rejects the setting opens the file with its defaults)."""
    import cv2

    cap = None
    prop = getattr(cv2, "CAP_PROP_N_THREADS", None)
    if prop is not None:
        try:
            cap = cv2.VideoCapture(str(path), cv2.CAP_ANY, [prop, decode_threads()])
        except (cv2.error, TypeError):  # (TypeError: an OpenCV without open parameters)
            cap = None
    if cap is None or not cap.isOpened():
        cap = cv2.VideoCapture(str(path))
    return cap


#: grey-level maps of a decoded luma plane Y onto the 0-255 grey of ``cvtColor(BGR)``:
#: "full" (JPEG / full-range video: grey = Y) and "limited" (studio range 16-235:
#: grey = (Y - 16) * 255 / 219, rounded and clipped)
LUMA_MAPS = ("full", "limited")
_LIM_SCALE = 255.0 / 219.0
#: the luma plane is used when, on the first frame, the better map is within these grey
#: levels of the BGR -> grey conversion: mean |difference|, and 99th percentile (colour
#: footage: clipped saturated colours may differ more in a few pixels)
LUMA_MEAN_TOL, LUMA_P99_TOL = 2.5, 3.0


def _map_luma(y: np.ndarray, how: str) -> np.ndarray:
    import cv2

    if how in ("full", "grey16"):
        return np.ascontiguousarray(y)
    # saturate(round(Y * 255/219 - 16 * 255/219)) in one pass (~50 us for 640x480)
    return cv2.addWeighted(y, _LIM_SCALE, y, 0.0, -16.0 * _LIM_SCALE)


#: frames decoded per block in sequential reading (:meth:`VideoFrames._read_block`)
READ_BLOCK = 4

_ONCE_WARNING_SEEN = False
#: a frame that was read ahead and could not be decoded (reading stops there, as it would have)
_NO_FRAME = object()


@contextlib.contextmanager
def _quiet_once():
    """Run the block with the C-level stderr (fd 2) captured, until OpenCV's once-per-process
    "treated as 8UC1" warning has been seen; whatever else was written is passed on.

    OpenCV's FFmpeg backend warns once per process, with a decoded frame, that the picture
    format "will be treated as 8UC1" when BGR conversion is off: that is the luma plane
    :func:`_luma_capture` wants (and checks). A lower log level does not consume a once-only
    message (it would come with a later frame, in the middle of a progress bar), so it is let
    through here and dropped. Formats OpenCV supports in this mode (grey) do not warn, so the
    capture stays on until a format that does has been opened.
    """
    global _ONCE_WARNING_SEEN
    if _ONCE_WARNING_SEEN:
        yield
        return
    import sys
    import tempfile

    try:
        sys.stderr.flush()
        saved = os.dup(2)
    except (OSError, ValueError, AttributeError):  # no fd 2: nothing to silence
        yield
        return
    tmp = tempfile.TemporaryFile()
    try:
        os.dup2(tmp.fileno(), 2)
        yield
    finally:
        os.dup2(saved, 2)
        os.close(saved)
        tmp.seek(0)
        lines = tmp.read().decode("utf-8", "replace").splitlines(keepends=True)
        tmp.close()
        kept = [ln for ln in lines if "treated as 8UC1" not in ln]
        if len(kept) < len(lines):
            _ONCE_WARNING_SEEN = True
        if kept:
            os.write(2, "".join(kept).encode())


def _luma_capture(path: Path, grey0: np.ndarray):
    """A capture returning the decoder's luma plane, if it reproduces ``grey0`` (frame 0
    decoded to BGR and converted to grey): ``(capture, frame 0, frame 1, map)`` (the capture
    positioned after frame 1; frame 1 is :data:`_NO_FRAME` if it could not be read) or None.

    A video decoder produces Y (luma) and two chroma planes; ``cv2.VideoCapture`` converts
    them to BGR (swscale) and grey is then computed back from BGR, two passes over every frame
    that together cost more than decoding an mp4v frame. With ``CAP_PROP_CONVERT_RGB = 0``
    OpenCV's FFmpeg backend returns the luma plane itself for planar YUV and grey formats,
    which is the grey image (BT.601 luma, the weights ``cvtColor`` uses) up to the range map.
    OpenCV marks this mode "use at your own risk" (formats other than planar YUV and grey come
    back as something else), so it is taken only when frame 0 matches the BGR path within
    :data:`LUMA_MEAN_TOL` / :data:`LUMA_P99_TOL` grey levels with one of :data:`LUMA_MAPS`.
    """
    import cv2

    prop = getattr(cv2, "CAP_PROP_CONVERT_RGB", None)
    nth = getattr(cv2, "CAP_PROP_N_THREADS", None)
    if prop is None or nth is None or grey0.dtype != np.uint8:
        return None
    grey0 = np.ascontiguousarray(grey0)
    log = getattr(getattr(cv2, "utils", None), "logging", None)
    level = log.getLogLevel() if log is not None else None
    cap = None
    y = y1 = None
    try:
        if log is not None:  # OpenCV warns when a capture is opened in this mode
            log.setLogLevel(log.LOG_LEVEL_ERROR)
        cap = cv2.VideoCapture(str(path), cv2.CAP_FFMPEG, [nth, decode_threads(), prop, 0])
    except (cv2.error, TypeError):
        cap = None
    finally:
        if log is not None:
            log.setLogLevel(level)
    if cap is None or not cap.isOpened():
        return None
    try:
        with _quiet_once():
            ok, y = cap.read()
            ok1, y1 = cap.read() if ok else (False, None)
    except cv2.error:
        ok = False
    if (not ok or y is None or y.ndim != 2 or y.dtype not in (np.uint8, np.uint16)
            or y.shape != grey0.shape):
        cap.release()
        return None
    if y.dtype == np.uint16:
        # 16-bit grey video (high-speed cameras): OpenCV's BGR path keeps 8 bits of it; the
        # plane itself is kept as stored, checked on its 8-bit scale
        how, m = "grey16", np.ascontiguousarray(y)
        d = cv2.absdiff(cv2.convertScaleAbs(y, alpha=1.0 / 257.0), grey0)
        mean_d = float(cv2.mean(d)[0])
    else:
        best = None
        for how in LUMA_MAPS:
            m = _map_luma(y, how)
            d = cv2.absdiff(m, grey0)
            mean_d = float(cv2.mean(d)[0])
            if best is None or mean_d < best[1]:
                best = (how, mean_d, m, d)
        how, mean_d, m, d = best
    # (99th percentile <= tol: at most 1 % of the pixels farther than tol)
    if (mean_d > LUMA_MEAN_TOL
            or np.count_nonzero(d > LUMA_P99_TOL) > 0.01 * d.size):
        cap.release()
        return None
    ahead = (_map_luma(y1, how) if ok1 and y1 is not None and y1.shape == y.shape
             else _NO_FRAME)
    return cap, m, ahead, how


class FrameSequence(Sequence):
    """Base class: ``len``, ``seq[i]`` (an array), ``seq[a:b]``/``seq[[i, j]]`` (a lazy view),
    ``iter_frames()``, context manager.

    Attributes
    ----------
    path : Path
        Source file or folder.
    fps : float or None
        Frames per second (1/s), from the container or the caller.
    frame_shape : tuple of int
        (height, width) in px.
    stopped_at : int or None
        Set by :meth:`iter_frames` when the source could not be read past this frame index
        (truncated or corrupt); None while everything read was fine.
    stop_reason : str
        Why reading stopped early (empty if it did not).
    grey_source : str
        How the grey frames were obtained (recorded in the extraction's sidecar).
    """

    path: Path
    fps: float | None
    frame_shape: tuple[int, int]
    stopped_at: int | None = None
    stop_reason: str = ""
    grey_source: str = "frames as given"

    # -- subclass API
    def _n(self) -> int:
        raise NotImplementedError

    def _get(self, i: int) -> np.ndarray:
        raise NotImplementedError

    def _iter_from(self, start: int, stop: int) -> Iterator[tuple[int, np.ndarray]]:
        for i in range(start, stop):
            yield i, self._get(i)

    # -- public API
    def __len__(self) -> int:
        return self._n()

    def __getitem__(self, key):
        n = len(self)
        if isinstance(key, slice):
            return FrameView(self, range(n)[key])
        if isinstance(key, (list, tuple, np.ndarray)):
            idx = [int(k) for k in key]
            for k in idx:
                if not -n <= k < n:
                    raise IndexError(f"frame {k} out of range 0..{n - 1}")
            return FrameView(self, [k % n for k in idx])
        k = int(key)
        if not -n <= k < n:
            raise IndexError(f"frame {k} out of range 0..{n - 1}")
        return self._get(k % n)

    def __iter__(self):
        for _, img in self.iter_frames():
            yield img

    def iter_frames(self, start: int = 0, stop: int | None = None, *,
                    prefetch: int = 8) -> Iterator[tuple[int, np.ndarray]]:
        """Yield ``(index, frame)`` for ``start <= index < stop`` in order, decoding ahead in a
        thread (up to ``prefetch`` frames; 0: no thread). Stops early (setting
        :attr:`stopped_at`) if the source is unreadable from some frame on."""
        stop = len(self) if stop is None else min(int(stop), len(self))
        self.stopped_at, self.stop_reason = None, ""
        src = self._iter_from(int(start), stop)
        if prefetch <= 0:
            yield from self._guarded(src, stop)
            return
        # frames are handed over in small batches: one hand-over (lock, wake-up, GIL switch)
        # costs ~0.1 ms of CPU, as much as the grey conversion of a 640x480 frame
        batch = max(1, min(4, prefetch // 2))
        q: queue.Queue = queue.Queue(maxsize=max(1, prefetch // batch))
        done = object()
        stop_flag = threading.Event()

        def put(item) -> bool:
            while not stop_flag.is_set():
                try:
                    q.put(item, timeout=0.1)
                    return True
                except queue.Full:
                    continue
            return False

        def work():
            chunk = []
            try:
                for item in self._guarded(src, stop):
                    chunk.append(item)
                    # the first frame at once (the consumer may be waiting for it)
                    if len(chunk) >= batch or item[0] == start:
                        if not put(chunk):
                            return
                        chunk = []
            except BaseException as exc:  # re-raised in the consumer, after what was read
                chunk.append(exc)
            if chunk and not put(chunk):
                return
            put(done)

        th = threading.Thread(target=work, name="foamt1-decode", daemon=True)
        th.start()
        try:
            while True:
                items = q.get()
                if items is done:
                    break
                for item in items:
                    if isinstance(item, BaseException):
                        raise item
                    yield item
        finally:
            stop_flag.set()
            th.join(timeout=5)

    def _guarded(self, src, stop):
        expect = None
        for i, img in src:
            if img is None:
                self.stopped_at = i
                self.stop_reason = f"frame {i} could not be decoded"
                return
            expect = i + 1
            yield i, img
        if expect is not None and expect < stop and self.stopped_at is None:
            self.stopped_at = expect
            self.stop_reason = f"no frame readable after frame {expect - 1}"

    def close(self) -> None:
        """Release the underlying reader (idempotent)."""

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False

    def __repr__(self) -> str:
        h, w = self.frame_shape
        return (f"<{type(self).__name__} {self.path} {len(self)} frames {w}x{h} px "
                f"fps={self.fps}>")


class FrameView(FrameSequence):
    """A lazy subset of another sequence (what slicing returns)."""

    def __init__(self, parent: FrameSequence, indices):
        self.parent, self.indices = parent, list(indices)
        self.path, self.fps, self.frame_shape = parent.path, parent.fps, parent.frame_shape
        self.grey_source = parent.grey_source

    def _n(self) -> int:
        return len(self.indices)

    def _get(self, i: int) -> np.ndarray:
        return self.parent[self.indices[i]]

    def _iter_from(self, start, stop):
        idx = self.indices[start:stop]
        contiguous = idx and idx == list(range(idx[0], idx[0] + len(idx)))
        if contiguous:
            for j, (_, img) in enumerate(self.parent._iter_from(idx[0], idx[-1] + 1)):
                yield start + j, img
        else:
            for j, k in enumerate(idx):
                yield start + j, self.parent[k]

    @property
    def source_indices(self) -> list[int]:
        return self.indices


class VideoFrames(FrameSequence):
    """Frames of a video file read with ``cv2.VideoCapture``.

    Parameters
    ----------
    path : str or Path
        Video file.
    fps : float, optional
        Override the container's frame rate (1/s) — high-speed cameras often store a playback
        rate, not the recording rate.
    grey : {"auto", "bgr"}
        How frames become grey. "auto": the decoder's luma plane when it reproduces the BGR ->
        grey conversion on frame 0 (planar YUV and grey codecs: mp4v, MJPG, XVID, raw I420 /
        Y800 ...; see :func:`_luma_capture`), else as "bgr": OpenCV's BGR frame converted with
        ``cv2.cvtColor``. The two differ by 1-2 grey levels (rounding of the range map); the
        luma plane saves the YUV -> BGR -> grey passes (mp4v 640x480: 0.38 -> 0.21 ms of CPU
        per frame). :attr:`grey_source` says which was used.

    Attributes
    ----------
    grey_source : str
        "luma plane (full range)", "luma plane (limited range, scaled to 0-255)", "16-bit
        grey plane (as stored)" (e.g. FFV1 gray16le: frames are uint16, where the BGR path
        would keep 8 bits) or "BGR -> grey (cv2.cvtColor)".
    """

    def __init__(self, path, fps: float | None = None, grey: str = "auto"):
        import cv2

        if grey not in ("auto", "bgr"):
            raise ValueError(f"grey must be 'auto' or 'bgr', not {grey!r}")

        self.path = Path(path)
        if not self.path.exists():
            raise InputError("file not found", where=str(self.path),
                             fix="check the path (videos: .avi .mp4 .mov; or a frame folder)")
        if not os.access(self.path, os.R_OK):
            raise InputError("file not readable (permissions)", where=str(self.path))
        self._cap = _open_capture(self.path)
        if not self._cap.isOpened():
            raise InputError("not a video OpenCV can open", where=str(self.path),
                             fix="convert it (e.g. ffmpeg -i in.xxx -c:v mjpeg out.avi) or give "
                             "a folder of png/tif frames with --fps")
        ok, first = self._cap.read()
        if not ok or first is None:
            self._cap.release()
            raise InputError("no frame could be decoded (empty, truncated or not a video)",
                             where=str(self.path), fix="check the file plays in a video player")
        self._first = _to_grey(first)
        # what the capture returns (sequential reading decodes into blocks of this shape)
        self._raw_like = (first.shape, first.dtype)
        self._block = None  # reused block of raw frames (see _read_block)
        self._luma = None
        self._pos = 1  # next frame _read returns
        self._ahead = None  # frame _pos, already read from the capture (or None)
        self.grey_source = "BGR -> grey (cv2.cvtColor)"
        if grey == "auto":
            hit = _luma_capture(self.path, self._first)
            if hit is not None:
                self._cap.release()
                self._cap, self._first, self._ahead, self._luma = hit
                self._raw_like = (self._first.shape, self._first.dtype)
                self.grey_source = {
                    "full": "luma plane (full range)",
                    "limited": "luma plane (limited range, scaled to 0-255)",
                    "grey16": "16-bit grey plane (as stored)"}[self._luma]
        self.frame_shape = self._first.shape[:2]
        n = int(self._cap.get(cv2.CAP_PROP_FRAME_COUNT) or 0)
        self._n_frames = max(n, 1)
        cfps = float(self._cap.get(cv2.CAP_PROP_FPS) or 0.0)
        self.container_fps = cfps if math.isfinite(cfps) and cfps > 0 else None
        self.fps = float(fps) if fps is not None else self.container_fps
        self._lock = threading.Lock()

    def _n(self) -> int:
        return self._n_frames

    def _seek(self, i: int) -> None:
        import cv2

        if i != self._pos:
            self._cap.set(cv2.CAP_PROP_POS_FRAMES, float(i))
            self._pos = i
            self._ahead = None

    def _read(self) -> np.ndarray | None:
        self._pos += 1
        if self._ahead is not None:
            img, self._ahead = self._ahead, None
            return None if img is _NO_FRAME else img
        ok, img = self._cap.read()
        if not ok or img is None:
            return None
        return _to_grey(img) if self._luma is None else _map_luma(img, self._luma)

    def _get(self, i: int) -> np.ndarray:
        if i == 0:
            return self._first.copy()
        with self._lock:
            self._seek(i)
            img = self._read()
        if img is None:
            raise InputError(f"frame {i} could not be decoded (truncated or corrupt video)",
                             where=str(self.path))
        return img

    def _iter_from(self, start, stop):
        with self._lock:
            i = start
            if i == 0 and i < stop:
                yield 0, self._first.copy()
                i = 1
            self._seek(i)
            if self._ahead is not None and i < stop:
                img = self._read()
                yield i, img
                if img is None:
                    return
                i += 1
            while i < stop:
                for img in self._read_block(min(READ_BLOCK, stop - i)):
                    yield i, img
                    if img is None:
                        return
                    i += 1

    def _read_block(self, n: int) -> list:
        """The next ``n`` frames in order, grey (a None last where reading failed).

        They are decoded into one block and mapped to grey with one OpenCV call: each call
        hands the GIL to the detector's thread and waits to get it back (~0.1 ms per frame on 2
        cores), which made the grey map cost three times its own time per frame.
        """
        shape, dtype = self._raw_like
        # identity maps (full-range luma) hand out views of the block: a fresh one each time
        reuse = self._luma not in ("full", "grey16")
        blk = self._block if reuse else None
        if blk is None or len(blk) < n:
            blk = np.empty((max(n, READ_BLOCK),) + shape, dtype)
            if reuse:
                self._block = blk
        k, odd, failed = 0, None, False
        while k < n:
            ok, img = self._cap.read(blk[k])
            self._pos += 1
            if not ok or img is None:
                failed = True
                break
            if not np.shares_memory(img, blk[k]):
                odd = img  # another size than frame 0: OpenCV gave it an array of its own
                break
            k += 1
        out = []
        if k:
            h, w = self.frame_shape
            flat = blk[:k].reshape((k * h,) + blk.shape[2:])
            g = _to_grey(flat) if self._luma is None else _map_luma(flat, self._luma)
            if reuse and np.shares_memory(g, blk):
                g = g.copy()  # (a backend giving grey frames: the block is read into again)
            g = g.reshape(k, h, w)
            out = [g[j] for j in range(k)]
        if odd is not None:
            out.append(_to_grey(odd) if self._luma is None else _map_luma(odd, self._luma))
        elif failed:
            out.append(None)
        return out

    def close(self) -> None:
        cap = getattr(self, "_cap", None)
        if cap is not None:
            cap.release()
            self._cap = None


class ImageFolderFrames(FrameSequence):
    """A folder of image frames, sorted by file name (natural order of the digits).

    Parameters
    ----------
    path : str or Path
        Folder with png/tif/bmp/jpg frames (one format).
    fps : float
        Recording frame rate (1/s); image folders carry none.
    """

    def __init__(self, path, fps: float | None = None):
        import re

        self.path = Path(path)
        if not self.path.is_dir():
            raise InputError("not a folder", where=str(self.path))
        files = [p for p in self.path.iterdir()
                 if p.suffix.lower() in IMAGE_SUFFIXES and not p.name.startswith(".")]
        if not files:
            raise InputError("folder holds no image frames (png/tif/bmp/jpg)",
                             where=str(self.path))

        def key(p: Path):
            return [int(t) if t.isdigit() else t for t in re.split(r"(\d+)", p.name)]

        self.files = sorted(files, key=key)
        _check_numbering(self.files, self.path)
        self.grey_source = "image files (colour converted with cv2.cvtColor)"
        self.fps = float(fps) if fps is not None else None
        first = self._load(0)
        if first is None:
            raise InputError("first frame is not a readable image", where=str(self.files[0]))
        self.frame_shape = first.shape[:2]

    def _load(self, i: int) -> np.ndarray | None:
        import cv2

        img = cv2.imread(str(self.files[i]), cv2.IMREAD_UNCHANGED)
        if img is None:
            return None
        img = _to_grey(img)
        if img.dtype not in (np.uint8, np.uint16):
            img = np.clip(img, 0, None)
            img = (img / max(float(img.max()), 1e-12) * 65535).astype(np.uint16)
        return img

    def _n(self) -> int:
        return len(self.files)

    def _get(self, i: int) -> np.ndarray:
        img = self._load(i)
        if img is None:
            raise InputError(f"frame {i} is not a readable image", where=str(self.files[i]))
        if img.shape[:2] != self.frame_shape:
            raise InputError(f"frame {i} has size {img.shape[1]}x{img.shape[0]}, the first "
                             f"frame {self.frame_shape[1]}x{self.frame_shape[0]}",
                             where=str(self.files[i]))
        return img

    def _iter_from(self, start, stop):
        for i in range(start, stop):
            img = self._load(i)
            if img is not None and img.shape[:2] != self.frame_shape:
                img = None
            yield i, img
            if img is None:
                return


def _check_numbering(files: list[Path], folder: Path) -> None:
    """Frame files numbered ``<prefix><n><suffix>`` (one prefix and suffix for all) must have
    evenly stepped numbers (where at least 90 % of the steps are equal): frame times are the
    files' positions / fps, so a missing run of files would silently shift every later time.
    Other names are not checked."""
    import re

    m = [re.fullmatch(r"(.*?)(\d+)(\D*)", p.name) for p in files]
    if len(files) < 3 or not all(m) or len({(x.group(1), x.group(3)) for x in m}) != 1:
        return
    n = np.array([int(x.group(2)) for x in m])
    d = np.diff(n)
    step = int(np.median(d))
    bad = np.nonzero(d != step)[0]
    # (numbers that are not frame counters, e.g. time stamps with jitter, are left alone)
    if step > 0 and 0 < bad.size <= 0.1 * d.size:
        k = int(bad[0])
        raise InputError(
            f"frame files are not evenly numbered: {files[k].name} is followed by "
            f"{files[k + 1].name} (step {int(d[k])}, elsewhere {step}; {bad.size} such "
            f"place(s)): missing frames would shift every later time",
            where=str(folder), fix="restore the missing files, or extract the runs of "
            "consecutive frames separately (move them to their own folders)")


class ArrayFrames(FrameSequence):
    """Frames already in memory, (n, height, width) array (tests, synthetic data)."""

    def __init__(self, frames, fps: float | None = None, path: str = "<array>"):
        arr = np.asarray(frames)
        if arr.ndim == 4:
            arr = np.stack([_to_grey(f) for f in arr])
        if arr.ndim != 3:
            raise ValueError(f"frames must be (n, height, width), got shape {arr.shape}")
        if arr.dtype.kind == "f" and arr.size and float(np.nanmax(arr)) <= 1.0:
            # images in 0..1 (skimage, matplotlib): the detector works in grey levels, and
            # its noise floors and thresholds assume 8- or 16-bit ranges
            arr = arr * 255.0
            self.grey_source = "float frames in 0..1, scaled to 0..255"
        self._arr, self.fps, self.path = arr, fps, Path(path)
        self.frame_shape = arr.shape[1:3]

    def _n(self) -> int:
        return len(self._arr)

    def _get(self, i: int) -> np.ndarray:
        return self._arr[i]


def open_frames(path, fps: float | None = None, grey: str = "auto") -> FrameSequence:
    """Open a video file or a folder of frames.

    Parameters
    ----------
    path : str or Path
        Video file (.avi, .mp4, .mov, ... anything OpenCV decodes) or a folder of image frames.
    fps : float, optional
        Frame rate (1/s). Required for frame folders; overrides the container's rate for videos.
    grey : {"auto", "bgr"}
        Videos: grey from the decoder's luma plane where it is exact ("auto"), or always from
        OpenCV's BGR frame (see :class:`VideoFrames`). Ignored for frame folders.

    Raises
    ------
    InputError
        Missing or unreadable path, not a video, empty folder — naming the path and what to do.
    """
    p = Path(path)
    if not p.exists():
        raise InputError("no such file or folder", where=str(p),
                         fix="check the path (videos: .avi .mp4 .mov; or a frame folder)")
    if p.is_dir():
        return ImageFolderFrames(p, fps=fps)
    if p.suffix.lower() in IMAGE_SUFFIXES:
        raise InputError("a single image, not a video", where=str(p),
                         fix="pass the folder that holds all the frames")
    return VideoFrames(p, fps=fps, grey=grey)
