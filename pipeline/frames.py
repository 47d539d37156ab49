"""Lazy, random-access, sliceable grey-level frame sequences (pims-like).

:func:`open_frames` opens a video file (whatever OpenCV reads: .avi, .mp4, .mov, ...) or a
folder of image frames (png/tif/bmp/jpg, sorted by name, with ``fps``). Frames are read only
when indexed; slicing returns another lazy sequence. Sequential access (``iter_frames``) is the
fast path: a video is decoded once, in a background thread (OpenCV releases the GIL), and a
video that is truncated or corrupt part-way stops cleanly at the last readable frame, which is
reported (``FrameSequence.stopped_at``).

Every frame is a 2-D array (grey; colour input is converted with OpenCV's BGR->grey weights),
dtype uint8 or uint16 as stored (float and signed-integer image files are mapped to uint16 by
one map for the whole folder).
"""

from __future__ import annotations

import contextlib
import math
import os
import queue
import threading
from collections.abc import Iterator, Mapping, Sequence
from pathlib import Path
from types import MappingProxyType

import numpy as np

from .errors import InputError

#: elementary streams (no container): no frame rate stored
RAW_STREAM_SUFFIXES = (".h264", ".264", ".avc", ".h265", ".265", ".hevc", ".mjpeg", ".mjpg",
                       ".m2v", ".mpv")
VIDEO_SUFFIXES = (".avi", ".mp4", ".mov", ".mkv", ".m4v", ".wmv", ".mpg", ".mpeg", ".webm",
                  ".ts", ".m2ts", ".mts", ".flv", ".3gp", ".ogv", ".nut", ".y4m", ".mxf")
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


#: ``cv2.CAP_PROP_POS_MSEC`` (the container's time stamp of the frame just read)
_POS_MSEC = 0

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


def _open_luma_capture(path: Path):
    """``cv2.VideoCapture`` of ``path`` returning the decoder's planes (BGR conversion off,
    :func:`decode_threads` threads), or None if OpenCV cannot open it so."""
    import cv2

    prop = getattr(cv2, "CAP_PROP_CONVERT_RGB", None)
    nth = getattr(cv2, "CAP_PROP_N_THREADS", None)
    if prop is None or nth is None:
        return None
    log = getattr(getattr(cv2, "utils", None), "logging", None)
    level = log.getLogLevel() if log is not None else None
    cap = None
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
    return cap


def _range_of(y: np.ndarray, grey0: np.ndarray) -> str | None:
    """Which of :data:`LUMA_MAPS` turns the 8-bit luma plane ``y`` into ``grey0`` (the BGR
    path's grey), from the slope of grey against luma (every 8th row): 1 for full range,
    255/219 for limited range; None (use the BGR path) where it is neither. A frame too flat
    for a slope (standard deviation below half a level) takes the map nearer to ``grey0`` (ties:
    full). The smaller mean difference alone picked "full" for limited-range mid-grey
    footage, where the two maps nearly agree (input audit: contrast x0.85, RMS 0.42 px
    against 0.36)."""
    import cv2

    ys = y[::8].astype(np.float32).ravel()
    gs = grey0[::8].astype(np.float32).ravel()
    ys -= ys.mean()
    var = float(ys @ ys) / ys.size
    if var < 0.25:
        diff = [float(cv2.mean(cv2.absdiff(_map_luma(y, how), grey0))[0]) for how in LUMA_MAPS]
        return LUMA_MAPS[int(np.argmin(diff))]
    slope = float(ys @ (gs - gs.mean())) / ys.size / var
    for how, want in (("full", 1.0), ("limited", _LIM_SCALE)):
        if abs(slope - want) < LUMA_SLOPE_TOL:
            return how
    return None


#: the grey-against-luma slope is taken as a range map's within this
LUMA_SLOPE_TOL = 0.04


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

    if grey0.dtype != np.uint8:
        return None
    grey0 = np.ascontiguousarray(grey0)
    y = y1 = None
    cap = _open_luma_capture(path)
    if cap is None:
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
        how = _range_of(y, grey0)
        if how is None:
            cap.release()
            return None
        m = _map_luma(y, how)
        d = cv2.absdiff(m, grey0)
        mean_d = float(cv2.mean(d)[0])
    # (99th percentile <= tol: at most 1 % of the pixels farther than tol)
    if (mean_d > LUMA_MEAN_TOL
            or np.count_nonzero(d > LUMA_P99_TOL) > 0.01 * d.size):
        cap.release()
        return None
    ahead = (_map_luma(y1, how) if ok1 and y1 is not None and y1.shape == y.shape
             else _NO_FRAME)
    return cap, m, ahead, how


def _same_frame(a: np.ndarray, b: np.ndarray) -> bool:
    """Whether two frames are equal pixel for pixel (three rows first, compared as bytes:
    ~1 us for 640x480; frames with a camera's noise differ there)."""
    if a.shape != b.shape:
        return False
    h = a.shape[0]
    rows = (h // 4, h // 2, (3 * h) // 4)
    if any(a[r].tobytes() != b[r].tobytes() for r in rows):
        return False
    return bool(np.array_equal(a, b))


def _check_index(key) -> None:
    if isinstance(key, (bool, np.bool_)) or not isinstance(key, (int, np.integer)):
        raise TypeError(f"frame index must be an integer or a slice, not "
                        f"{type(key).__name__} ({key!r})")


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
        Set by :meth:`iter_frames`: the first index (of this sequence or view) that could not
        be read (truncated or corrupt); None while everything read was fine.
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
    #: frames skipped by ``iter_frames(..., unreadable="keep")``: index -> why
    unreadable: Mapping[int, str] = MappingProxyType({})
    #: set by :meth:`iter_frames`: the indices whose frame equals the one read before it pixel
    #: for pixel (a recorder's stutter or a frame-rate conversion repeats frames; a camera's
    #: noise makes two real frames differ)
    repeated: Sequence[int] = ()
    #: whether each frame is a file of its own (a bad one does not spoil the next)
    _separate_files: bool = False
    #: what a stop part-way may mean, for the message
    _stop_hint: str = ""

    # -- subclass API
    def _n(self) -> int:
        raise NotImplementedError

    def _get(self, i: int) -> np.ndarray:
        raise NotImplementedError

    def _iter_from(self, start: int, stop: int,
                   to_end: bool = False) -> Iterator[tuple[int, np.ndarray]]:
        # (``to_end``: the caller gave no stop; a source whose count may be low reads on)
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
            for k in key:
                _check_index(k)
            idx = [int(k) for k in key]
            for k in idx:
                if not -n <= k < n:
                    raise IndexError(f"frame {k} out of range 0..{n - 1}")
            return FrameView(self, [k % n for k in idx])
        _check_index(key)
        k = int(key)
        if not -n <= k < n:
            raise IndexError(f"frame {k} out of range 0..{n - 1}")
        return self._get(k % n)

    def __iter__(self):
        for _, img in self.iter_frames():
            yield img

    def iter_frames(self, start: int = 0, stop: int | None = None, *,
                    prefetch: int = 8, unreadable: str = "stop"
                    ) -> Iterator[tuple[int, np.ndarray | None]]:
        """Yield ``(index, frame)`` for ``start <= index < stop`` in order, decoding ahead in a
        thread (up to ``prefetch`` frames; 0: no thread). Stops early (setting
        :attr:`stopped_at`) if the source is unreadable from some frame on.

        ``unreadable="keep"``: a source of separate files (a frame folder) yields
        ``(index, None)`` for a file that cannot be read (or has another size) and goes on;
        :attr:`unreadable` says why, per index. Videos stop there whatever the setting (their
        later frames depend on the damaged one)."""
        if unreadable not in ("stop", "keep"):
            raise ValueError(f"unreadable must be 'stop' or 'keep', not {unreadable!r}")
        stop_arg = stop
        stop = len(self) if stop is None else min(int(stop), len(self))
        self.stopped_at, self.stop_reason = None, ""
        self.unreadable = {}
        self.repeated = []
        keep = unreadable == "keep" and self._separate_files
        # (no stop given: a source may read on past a frame count found too low; a subclass
        # written without ``to_end`` is called as before)
        try:
            src = self._iter_from(int(start), stop, to_end=stop_arg is None)
        except TypeError:
            src = self._iter_from(int(start), stop)
        if prefetch <= 0:
            yield from self._guarded(src, stop, keep)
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
                for item in self._guarded(src, stop, keep):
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

    def _guarded(self, src, stop, keep: bool = False):
        expect = prev = None
        for i, img in src:
            if img is None and keep:
                expect = i + 1
                prev = None
                yield i, None
                continue
            if img is None:
                self.stopped_at = i
                self.stop_reason = f"frame {i} could not be read{self._stop_hint}"
                return
            if prev is not None and _same_frame(img, prev):
                self.repeated.append(i)
            expect = i + 1
            prev = img
            yield i, img
        if expect is not None and expect < stop and self.stopped_at is None:
            self.stopped_at = expect
            self.stop_reason = f"no frame readable after frame {expect - 1}{self._stop_hint}"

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
        self._separate_files = parent._separate_files
        self._stop_hint = parent._stop_hint

    def _n(self) -> int:
        return len(self.indices)

    def _get(self, i: int) -> np.ndarray:
        return self.parent[self.indices[i]]

    def _iter_from(self, start, stop, to_end=False):
        idx = self.indices[start:stop]
        contiguous = idx and idx == list(range(idx[0], idx[0] + len(idx)))
        if contiguous:
            # (exactly the view's frames: the parent does not read past them)
            for j, (k, img) in enumerate(self.parent._iter_from(idx[0], idx[-1] + 1)):
                if j >= len(idx):
                    return
                if img is None and k in self.parent.unreadable:
                    self.unreadable[start + j] = self.parent.unreadable[k]
                yield start + j, img
        else:
            for j, k in enumerate(idx):
                try:
                    img = self.parent[k]
                except InputError as exc:
                    img = None
                    if self._separate_files:
                        self.unreadable[start + j] = exc.what
                yield start + j, img
                if img is None and not self._separate_files:
                    return  # (a video stops there, as a contiguous view does)

    @property
    def source_indices(self) -> list[int]:
        return self.indices


def _avi_header_rates(path: Path) -> tuple[float | None, float | None] | None:
    """``(main header fps, video stream header fps)`` of an AVI file (None for other files):
    1e6 / ``avih.dwMicroSecPerFrame`` and ``strh.dwRate / dwScale`` (None where zero). OpenCV
    reports the second; writers disagree on them (ffmpeg above 600 fps keeps the true rate in
    the first only)."""
    import struct

    try:
        with open(path, "rb") as f:
            head = f.read(1 << 16)
    except OSError:
        return None
    if head[:4] != b"RIFF" or head[8:12] != b"AVI ":
        return None
    i = head.find(b"avih")
    j = head.find(b"strh", max(i, 0))
    while j >= 0 and head[j + 8:j + 12] != b"vids":
        j = head.find(b"strh", j + 4)
    if i < 0 or j < 0 or len(head) < j + 36:
        return None
    us = struct.unpack_from("<I", head, i + 8)[0]
    scale, rate = struct.unpack_from("<II", head, j + 28)
    return (1e6 / us if us else None), (rate / scale if scale and rate else None)


def _count_frames(path: Path) -> int:
    """Frames decodable from ``path`` (decoded once, without conversion)."""
    cap = _open_capture(path)
    n = 0
    try:
        while cap.grab():
            n += 1
    finally:
        cap.release()
    return n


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

    _stop_hint = (" (the file is damaged or truncated there, or its container declares more "
                  "frames than it holds)")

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
        #: why frame 0 looks black, if it does through the 8-bit BGR path ("" otherwise)
        self.dark_note = ""
        if self._luma is None and self._first.dtype == np.uint8 and int(self._first.max()) < 32:
            self.dark_note = (f"frame 0 is nearly black (grey levels up to "
                              f"{int(self._first.max())} of 255 through OpenCV's 8-bit BGR "
                              f"path): 10-16-bit data in a 16-bit stream? "
                              + ("try --grey auto, or " if grey == "bgr" else "")
                              + "export the frames as 16-bit tiff")
        #: the container's presentation time (ms) of each frame read in order, by index
        self.timestamps_ms: dict[int, float] = {}
        #: the frame count found by decoding to the stream's end, where it is known
        self.known_end: int | None = None
        # seeking is trusted until a seek lands elsewhere (elementary streams, stream-written
        # Matroska and MPEG-TS files seek to frame 0 or nowhere while saying they succeeded)
        self._seekable = True
        #: what is known to be wrong with the container's frame count ("" if nothing)
        self.count_note = ""
        n = self._cap.get(cv2.CAP_PROP_FRAME_COUNT)
        n = int(n) if math.isfinite(n or 0.0) else 0
        self._declared = n
        if not 0 < n < 1 << 31:
            # no frame count in the container (raw streams, stream-written Matroska: OpenCV
            # gives a negative or absurd number): counted once by decoding
            n = _count_frames(self.path)
            self.count_note = (f"the container gives no frame count: {n} frames counted by "
                               "decoding")
        self._n_frames = max(n, 1)
        # a count found too low at the end of a full reading is extended (see _iter_from)
        self._count_checked = False
        cfps = float(self._cap.get(cv2.CAP_PROP_FPS) or 0.0)
        self.container_fps = cfps if math.isfinite(cfps) and cfps > 0 else None
        #: why the container's frame rate is not used ("" if it is, or there is none)
        self.fps_note = ""
        #: a doubt about the container's frame rate ("" if none)
        self.rate_note = ""
        if self.container_fps == 25.0 and self.path.suffix.lower() in RAW_STREAM_SUFFIXES:
            # an elementary stream (raw .h264 / .mjpeg ...) stores no rate: 25 is FFmpeg's
            # default, not the recording's (a stream-written .mkv at 25 fps stores its own)
            self.container_fps = None
            self.fps_note = "the stream stores no frame rate (25 fps is FFmpeg's default)"
        avi = _avi_header_rates(self.path)
        if avi is not None:
            main, stream = avi
            if not stream:
                self.container_fps = None
                self.fps_note = ("the AVI's stream header stores no frame rate (dwRate 0; "
                                 "25 fps is FFmpeg's default)")
            elif main and abs(main - stream) > 0.01 * stream:
                self.rate_note = (f"the AVI's headers disagree on the frame rate: main header "
                                  f"{main:.6g} fps, stream header {stream:.6g} fps (the one "
                                  f"used; ffmpeg writes at most 600 there): give --fps")
        self.fps = float(fps) if fps is not None else self.container_fps
        self.fps_source = ("given" if fps is not None else "from the container"
                           if self.container_fps else "")
        self._lock = threading.Lock()

    def _n(self) -> int:
        return self._n_frames

    def _seek(self, i: int) -> None:
        import cv2

        if i == self._pos:
            return
        # where the capture is (a frame read ahead was taken from it already)
        at = self._pos + (self._ahead is not None)
        self._ahead = None
        if self._seekable:
            self._cap.set(cv2.CAP_PROP_POS_FRAMES, float(i))
            if self._cap.get(cv2.CAP_PROP_POS_FRAMES) == i:
                self._pos = i
                return
            self._seekable = False
            at = -1  # (somewhere: the failed seek may have moved it)
        self._walk_to(i, at)

    def _walk_to(self, i: int, at: int) -> None:
        """Reach frame ``i`` by decoding (a source that cannot seek) from the capture's place
        ``at``, or from the start (capture opened again) if ``i`` lies behind or ``at`` is
        unknown (-1)."""
        if not 0 <= at <= i:
            self._cap.release()
            self._cap = (_open_luma_capture(self.path) if self._luma is not None
                         else _open_capture(self.path))
            at = 0
        while at < i and self._cap.grab():
            at += 1
        if at < i:  # the stream ends at frame ``at``: later frames are not looked for again
            self.known_end = at if self.known_end is None else min(self.known_end, at)
        self._pos = i  # (a stream that ended first: the next read fails, as it should)

    def _read_at(self, i: int, stamp: bool = False) -> np.ndarray | None:
        """Frame ``i`` (None if it cannot be decoded). A seek that said it succeeded and
        gave no frame is tried again by decoding from the start (MPEG-TS). ``stamp``: keep its
        time stamp (sequential reading only: a seek may land on another frame)."""
        if self.known_end is not None and i >= self.known_end:
            return None
        sought = i != self._pos
        self._seek(i)
        img = self._read(stamp)
        if img is None and sought and self._seekable and 0 < i < self._n_frames:
            self._seekable = False
            self._walk_to(i, -1)
            img = self._read(stamp)
        return img

    def _read(self, stamp: bool = True) -> np.ndarray | None:
        self._pos += 1
        if self._ahead is not None:
            img, self._ahead = self._ahead, None
            return None if img is _NO_FRAME else img
        ok, img = self._cap.read()
        if not ok or img is None:
            return None
        if stamp:
            self.timestamps_ms[self._pos - 1] = self._cap.get(_POS_MSEC)
        return _to_grey(img) if self._luma is None else _map_luma(img, self._luma)

    def _get(self, i: int) -> np.ndarray:
        self._check_open()
        if i == 0:
            return self._first.copy()
        with self._lock:
            img = self._read_at(i)
        if img is None:
            raise InputError(f"frame {i} could not be decoded (truncated or corrupt video)",
                             where=str(self.path))
        return img

    def _iter_from(self, start, stop, to_end=False):
        self._check_open()
        with self._lock:
            i = start
            if i == 0 and i < stop:
                yield 0, self._first.copy()
                i = 1
            if i < stop:
                img = self._read_at(i, stamp=True)  # (a seek that failed is retried here)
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
            if to_end and stop == self._n_frames and not self._count_checked:
                # read to the declared end: a container that declares too few frames (seen:
                # NUT, Matroska with a changed frame size) has more, read on to the real end
                self._count_checked = True
                declared = self._n_frames
                while (img := self._read()) is not None:
                    self._n_frames += 1
                    yield i, img
                    i += 1
                if self._n_frames > declared:
                    self.count_note = (f"the container declares {declared} frames, "
                                       f"{self._n_frames} were decoded (all were read)")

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
        stamps = self.timestamps_ms
        while k < n:
            ok, img = self._cap.read(blk[k])
            self._pos += 1
            if not ok or img is None:
                failed = True
                break
            stamps[self._pos - 1] = self._cap.get(_POS_MSEC)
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

    def _check_open(self) -> None:
        if getattr(self, "_cap", None) is None:
            raise ValueError(f"{self.path}: the video was closed (open it again with "
                             f"open_frames)")

    def close(self) -> None:
        lock = getattr(self, "_lock", None)
        # (a reader still decoding, e.g. a long walk through an unseekable stream, finishes
        # its frame first; after 10 s the capture is released regardless)
        held = lock.acquire(timeout=10.0) if lock is not None else False
        try:
            cap = getattr(self, "_cap", None)
            if cap is not None:
                cap.release()
                self._cap = None
        finally:
            if held:
                lock.release()


class ImageFolderFrames(FrameSequence):
    """A folder of image frames, sorted by file name (natural order of the digits).

    The names are checked (:func:`_check_numbering`: two image sets, gaps in the numbering,
    files named otherwise are errors); a few files not named like the frames in a folder of
    at least 10 are left out (:attr:`ignored`, :func:`_stray_files`). A file that cannot be
    read, or has another size than the first, is ``None`` in ``iter_frames(...,
    unreadable="keep")`` (:attr:`unreadable` says why); the first file must be readable.

    Parameters
    ----------
    path : str or Path
        Folder with png/tif/bmp/jpg/pgm/ppm frames (formats may follow one another).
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
        if len(self.files) == 1:
            _refuse_stack(self.files[0])
        self._level_map = None  # (float and signed frames: one map for all, see _level_map)
        self._separate_files = True
        self.unreadable = {}
        #: files of the folder left out: not named like the frames (see _stray_files)
        self.ignored = _stray_files(self.files)
        if self.ignored:
            self.files = [p for p in self.files if p not in self.ignored]
        _check_numbering(self.files, self.path)
        self.grey_source = "image files (colour converted with cv2.cvtColor)"
        self.fps = float(fps) if fps is not None else None
        first = self._load(0)
        if first is None:
            raise InputError("first frame is not a readable image", where=str(self.files[0]),
                             fix="replace or remove that file (frames are taken in name order)")
        self.frame_shape = first.shape[:2]

    def _load(self, i: int) -> np.ndarray | None:
        import cv2

        img = cv2.imread(str(self.files[i]), cv2.IMREAD_UNCHANGED)
        if img is None:
            return None
        img = _to_grey(img)
        if img.dtype not in (np.uint8, np.uint16):
            if self._level_map is None:
                self._level_map = _level_map(img)
            lo, scale = self._level_map
            img = np.clip((img.astype(np.float64) - lo) * scale, 0, 65535).astype(np.uint16)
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

    def _iter_from(self, start, stop, to_end=False):
        # (a None is yielded and the files after it are read on: iter_frames decides whether
        # to stop there or to keep going)
        for i in range(start, stop):
            img = self._load(i)
            if img is None:
                self.unreadable[i] = f"{self.files[i].name}: not a readable image"
            elif img.shape[:2] != self.frame_shape:
                self.unreadable[i] = (f"{self.files[i].name}: {img.shape[1]}x{img.shape[0]} px, "
                                      f"the first frame {self.frame_shape[1]}x"
                                      f"{self.frame_shape[0]}")
                img = None
            yield i, img


def _refuse_stack(path: Path) -> None:
    """An ``InputError`` for a multi-page TIFF (an ImageJ or camera stack), which is read
    neither as a video nor as one frame per file."""
    if path.suffix.lower() not in (".tif", ".tiff"):
        return
    import cv2

    try:
        n = int(cv2.imcount(str(path)))
    except (cv2.error, AttributeError):
        return
    if n > 1:
        raise InputError(f"a TIFF stack of {n} pages: foamt1 reads videos and folders of "
                         "one image per frame", where=str(path),
                         fix="save the stack as an image sequence (ImageJ: File > Save As > "
                         "Image Sequence) and pass that folder with --fps")


def _level_map(first: np.ndarray) -> tuple[float, float]:
    """``(lo, scale)`` mapping the grey levels of float or signed-integer frames onto uint16
    (``(v - lo) * scale``, clipped), fixed by the first frame for the whole sequence: frames
    scaled one by one (each by its own maximum) would change brightness with a glint. Floats
    in 0..1 take 0..32767 (1.0 at half the range); anything else keeps the first frame's range
    in the lower half; so a brighter later frame clips only above twice its top. The range
    starts at 0, or at the minimum if negative (background-subtracted frames)."""
    v = np.asarray(first, dtype=np.float64)
    v = v[np.isfinite(v)]
    if not v.size:
        return 0.0, 1.0
    lo, hi = min(float(v.min()), 0.0), float(v.max())
    if first.dtype.kind == "f" and lo >= 0.0 and hi <= 1.0:
        return 0.0, 32767.5  # (twice the range kept free, as below: a lamp brighter later)
    return lo, (32767.5 / (hi - lo) if hi > lo else 1.0)


def _name_parts(name: str) -> tuple[tuple[str, ...], list[int]]:
    """``(shape, digit runs)`` of a file name: the text around its digit runs, and the runs
    (``frame_000012_cam1.png`` -> ``(("frame_", "_cam", ".png"), [12, 1])``)."""
    import re

    t = re.split(r"(\d+)", name)
    return tuple(t[0::2]), [int(x) for x in t[1::2]]


def _frame_numbers(files: list[Path]) -> list[tuple[tuple, int]] | None:
    """``(name pattern, frame number)`` per file, or None where the names carry no number.

    A name is split into its digit runs; the pattern is the name with the frame number's run
    taken out. Among names of the same shape (same text between the runs), the run that
    varies is the frame number (``frame_000001_cam1.png``: the first; a run that also varies
    but takes fewer values, such as a camera index, stays in the pattern)."""
    parts = [_name_parts(p.name) for p in files]
    if any(not runs for _, runs in parts):
        return None
    shapes: dict[tuple, list[int]] = {}
    for k, (shape, _) in enumerate(parts):
        shapes.setdefault(shape, []).append(k)
    out: list = [None] * len(files)
    for shape, ks in shapes.items():
        runs = np.array([parts[k][1] for k in ks])
        n_values = [len(set(col.tolist())) for col in runs.T]
        j = int(np.argmax(n_values))  # (ties: the first)
        for k, row in zip(ks, runs.tolist(), strict=True):
            pattern = (shape, tuple(v for q, v in enumerate(row) if q != j))
            out[k] = (pattern, row[j])
    return out


def _by_main_shape(files: list[Path]) -> tuple[list[Path], list[Path]]:
    """``(the files of the most common name shape, the others)`` (:func:`_name_parts`)."""
    shapes: dict[tuple, list[Path]] = {}
    for p in files:
        shapes.setdefault(_name_parts(p.name)[0], []).append(p)
    main = max(shapes.values(), key=len)
    keep = set(main)
    return main, [p for p in files if p not in keep]


def _stray_files(files: list[Path]) -> list[Path]:
    """Image files that are not named like the frames: where at least 90 % of the files (and
    all but at most 3) share one name shape (the text around their digit runs,
    ``frame_000123.png``), the others (``readme.png``, ``background.png``, ``scale_bar.tif``
    beside the frames). A stray image sorted among the frames would shift every time by a
    frame, or be taken for frame 0."""
    if len(files) < 10:
        return []
    main, rest = _by_main_shape(files)
    if rest and len(main) >= 0.9 * len(files) and len(rest) <= 3:
        return rest
    return []


def _check_numbering(files: list[Path], folder: Path) -> None:
    """Frame files numbered ``<prefix><n><suffix>`` must be evenly numbered: frame times are
    the files' positions / fps, so missing files would silently shift every later time.

    * Files named otherwise than the frames, where :func:`_stray_files` did not leave them out
      (folders of fewer than 10 files, or more than 3 such files), are an error: read as frames
      they would shift every time.
    * A frame number that files of two patterns share (``frame_0001.png`` and
      ``frame_0001.jpg``; ``cam1_0001`` and ``cam2_0001``) is an error: two image sets are in
      the folder. Patterns with numbers of their own (png files, then tif files) are one set,
      whose numbers are checked together.
    * The steps between numbers must all be equal. They are checked where they look like a
      frame counter (every step a whole multiple of the median step: dropped frames, however
      many) or where at least 90 % of them are equal; numbers that are not frame counters
      (time stamps with jitter) are left alone.

    The frame number of a name is its varying digit run (:func:`_frame_numbers`).
    """
    if len(files) < 3:
        return
    main, others = _by_main_shape(files)
    if others and len(others) <= 3 and len(main) >= 2 * len(others):
        raise InputError(
            f"{len(others)} file(s) not named like the frames: "
            f"{', '.join(p.name for p in others)} (they would be read as frames and shift "
            f"every time)", where=str(folder),
            fix="move them out of the folder (a folder of at least 10 frames leaves such "
            "files out by itself)")
    nums = _frame_numbers(files)
    if nums is None:
        return
    groups: dict[tuple, list[int]] = {}
    for pattern, n in nums:
        groups.setdefault(pattern, []).append(n)
    if len(groups) > 1:
        seen: dict[int, list[str]] = {}
        for p, (_, n) in zip(files, nums, strict=True):
            seen.setdefault(n, []).append(p.name)
        shared = {n: v for n, v in seen.items() if len(v) > 1}
        if shared:
            k = min(shared)
            raise InputError(
                f"two image sets in one folder: frame number {k} is in "
                f"{' and '.join(shared[k][:3])} ({len(shared)} number(s) shared)",
                where=str(folder), fix="move each set (each camera, or each file format) to "
                "a folder of its own")
    n = np.array([v for _, v in nums])
    d = np.diff(n)
    step = int(np.median(d))
    bad = np.nonzero(d != step)[0]
    counter = step > 0 and bool(np.all(d % step == 0))
    if step > 0 and bad.size and (counter or bad.size <= 0.1 * d.size):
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
        _refuse_stack(p)
        raise InputError("a single image, not a video", where=str(p),
                         fix="pass the folder that holds all the frames")
    return VideoFrames(p, fps=fps, grey=grey)
