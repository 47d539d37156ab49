"""Lazy frame sequences: videos, frame folders, truncated and bad files."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from pipeline.errors import InputError
from pipeline.frames import ArrayFrames, ImageFolderFrames, VideoFrames, open_frames


def _write_video(path, n=12, w=64, h=48, codec="MJPG"):
    vw = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*codec), 50.0, (w, h), True)
    frames = []
    for i in range(n):
        img = np.full((h, w), 20, np.uint8)
        cv2.putText(img, str(i), (5, 40), cv2.FONT_HERSHEY_SIMPLEX, 1.2, 255, 3)
        img[:, i * 4:i * 4 + 3] = 200  # a moving bar identifies the frame
        frames.append(img)
        vw.write(cv2.cvtColor(img, cv2.COLOR_GRAY2BGR))
    vw.release()
    return frames


def _plain_grey(path):
    """Every frame as plain ``cv2.VideoCapture`` decodes it, converted to grey."""
    cap = cv2.VideoCapture(str(path))
    out = []
    while True:
        ok, img = cap.read()
        if not ok:
            break
        out.append(cv2.cvtColor(img, cv2.COLOR_BGR2GRAY))
    cap.release()
    return out


def _bar(img):
    return int(np.argmax(img[2].astype(int))) // 4


def test_video_random_access_slicing_and_iteration(tmp_path):
    p = tmp_path / "v.avi"
    _write_video(p)
    with open_frames(p) as v:
        assert isinstance(v, VideoFrames) and len(v) == 12 and v.fps == pytest.approx(50.0)
        assert v.frame_shape == (48, 64)
        assert [_bar(v[i]) for i in (7, 2, 11, 0)] == [7, 2, 11, 0]
        assert _bar(v[-1]) == 11
        sub = v[3:9:2]
        assert len(sub) == 3 and [_bar(f) for f in sub] == [3, 5, 7]
        seq = list(v.iter_frames(4, 8))
        assert [i for i, _ in seq] == [4, 5, 6, 7]
        assert [_bar(f) for _, f in seq] == [4, 5, 6, 7]
        assert v.stopped_at is None
        with pytest.raises(IndexError):
            v[12]
    assert open_frames(p, fps=1000).fps == 1000.0  # override the container's rate


def test_truncated_video_stops_and_says_where(tmp_path):
    p = tmp_path / "v.avi"
    _write_video(p, n=40)
    data = p.read_bytes()
    (tmp_path / "cut.avi").write_bytes(data[: len(data) // 2])
    with open_frames(tmp_path / "cut.avi") as v:
        got = [i for i, _ in v.iter_frames()]
        assert 0 < len(got) < 40
        assert got == list(range(len(got)))
        # the header still claims 40 frames: reading stops early and says where
        assert len(v) == 40
        assert v.stopped_at == len(got) and "frame" in v.stop_reason


def test_folder_natural_order_and_fps(tmp_path):
    d = tmp_path / "frames"
    d.mkdir()
    for i in (8, 9, 10, 11):  # (by name: 10, 11, 8, 9)
        img = np.zeros((20, 30), np.uint16)
        img[0, 0] = i
        cv2.imwrite(str(d / f"img_{i}.tif"), img)
    (d / "notes.txt").write_text("not a frame")
    f = open_frames(d, fps=2000)
    assert isinstance(f, ImageFolderFrames) and len(f) == 4 and f.fps == 2000.0
    assert [int(x[0, 0]) for x in f] == [8, 9, 10, 11]
    assert f[0].dtype == np.uint16


def test_bad_inputs(tmp_path):
    with pytest.raises(InputError, match="no such file"):
        open_frames(tmp_path / "missing.avi")
    bad = tmp_path / "notes.avi"
    bad.write_text("this is not a video at all")
    with pytest.raises(InputError, match="video"):
        open_frames(bad)
    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(InputError, match="no image frames"):
        open_frames(empty)
    img = tmp_path / "one.png"
    cv2.imwrite(str(img), np.zeros((5, 5), np.uint8))
    with pytest.raises(InputError, match="single image"):
        open_frames(img)


def test_array_frames_and_corrupt_folder_frame(tmp_path):
    a = ArrayFrames(np.arange(3 * 4 * 5, dtype=np.uint8).reshape(3, 4, 5), fps=10)
    assert len(a) == 3 and np.array_equal(a[1], np.arange(20, 40).reshape(4, 5))
    d = tmp_path / "f"
    d.mkdir()
    for i in range(3):
        cv2.imwrite(str(d / f"{i:03d}.png"), np.full((8, 8), i, np.uint8))
    (d / "003.png").write_bytes(b"garbage")
    f = open_frames(d, fps=5)
    got = [i for i, _ in f.iter_frames()]
    assert got == [0, 1, 2] and f.stopped_at == 3
    with pytest.raises(InputError, match="frame 3"):
        f[3]


@pytest.mark.parametrize("prefetch", [0, 1, 2, 5, 8, 64])
def test_iter_frames_batched_hand_over_keeps_order_and_stops(tmp_path, prefetch):
    import threading

    p = tmp_path / "v.avi"
    _write_video(p, n=16)
    with open_frames(p) as v:
        seq = list(v.iter_frames(3, 15, prefetch=prefetch))
        assert [i for i, _ in seq] == list(range(3, 15))
        assert [_bar(f) for _, f in seq] == list(range(3, 15))
        # leaving early stops the decoding thread
        gen = v.iter_frames(0, None, prefetch=prefetch)
        assert next(gen)[0] == 0
        gen.close()
        assert not any(t.name == "foamt1-decode" and t.is_alive()
                       for t in threading.enumerate())


def test_iter_frames_reraises_after_the_frames_read():
    class Failing(ArrayFrames):
        def _iter_from(self, start, stop):
            for i in range(start, stop):
                if i == 6:
                    raise RuntimeError("decoder died at 6")
                yield i, self._get(i)

    fr = Failing(np.zeros((10, 4, 4), np.uint8), fps=10.0)
    got = []
    with pytest.raises(RuntimeError, match="died at 6"):
        for i, _ in fr.iter_frames(prefetch=8):
            got.append(i)
    assert got == [0, 1, 2, 3, 4, 5]


def test_decode_threads_leave_a_core_for_the_detector(monkeypatch):
    import os

    from pipeline import frames as fm

    for cores, want in ((1, 1), (2, 1), (8, 7)):
        monkeypatch.setattr(os, "sched_getaffinity", lambda _pid, n=cores: set(range(n)),
                            raising=False)
        assert fm.decode_threads() == want


def test_video_decoded_with_fewer_threads_gives_the_same_frames(tmp_path, monkeypatch):
    """mp4v (inter-frame coded, multi-threaded by FFmpeg by default): the capture is opened
    with ``decode_threads()`` threads and every frame equals plain ``cv2.VideoCapture``'s."""
    from pipeline import frames as fm

    p = tmp_path / "v.mp4"
    _write_video(p, n=30, w=96, h=64, codec="mp4v")
    monkeypatch.setattr(fm, "decode_threads", lambda: 1)
    plain = _plain_grey(p)
    assert len(plain) == 30
    with open_frames(p, grey="bgr") as v:
        assert v._cap.get(cv2.CAP_PROP_N_THREADS) == 1
        got = [f for _, f in v.iter_frames()]
        assert len(got) == 30
        for a, b in zip(got, plain, strict=True):
            np.testing.assert_array_equal(a, b)
        np.testing.assert_array_equal(v[29], plain[29])  # seek


def _colour_video(path, codec, n=8, w=96, h=64):
    """Colour gradients (saturated colours) with a moving grey bar."""
    yy, xx = np.mgrid[0:h, 0:w]
    vw = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*codec), 25.0, (w, h), True)
    assert vw.isOpened(), codec
    for i in range(n):
        img = np.dstack([xx * 255 // w, yy * 255 // h, (xx + yy + 9 * i) % 256]).astype(np.uint8)
        img[:, 4 * i:4 * i + 3] = 200
        vw.write(img)
    vw.release()


@pytest.mark.parametrize("codec, ext, how", [("mp4v", ".mp4", "limited"),
                                             ("XVID", ".avi", "limited"),
                                             ("MJPG", ".avi", "full")])
@pytest.mark.parametrize("colour", [False, True])
def test_luma_plane_matches_the_bgr_grey_and_is_used(tmp_path, codec, ext, how, colour):
    """Planar-YUV codecs: frames are the decoder's luma plane with the right range map, in
    iteration and random access. Grey footage: closer to the grey levels that were encoded
    than OpenCV's BGR frame converted to grey (which is biased 1-3 levels low); colour
    footage: within 3 grey levels of the BGR path in 99 % of the pixels."""
    from pipeline import frames as fm

    p = tmp_path / f"v{ext}"
    if colour:
        _colour_video(p, codec)
    else:
        src = _write_video(p, n=12, w=98, h=66, codec=codec)  # width not a multiple of 32
    plain = _plain_grey(p)
    with open_frames(p) as v:
        assert v._luma == how
        assert v.grey_source.startswith("luma plane")
        got = [f for _, f in v.iter_frames()]
        assert len(got) == len(plain)
        for a, b in zip(got, plain, strict=True):
            assert a.dtype == np.uint8 and a.shape == b.shape
            d = np.abs(a.astype(int) - b)
            assert np.percentile(d, 99) <= 3 and d.mean() <= 2.5
        if not colour:
            err_luma = np.mean([np.abs(a.astype(int) - s).mean()
                                for a, s in zip(got, src, strict=True)])
            err_bgr = np.mean([np.abs(b.astype(int) - s).mean()
                               for b, s in zip(plain, src, strict=True)])
            assert err_luma < 0.6 and err_luma < 0.5 * err_bgr
        # the exact luma plane, mapped (not an approximation of it)
        cap = cv2.VideoCapture(str(p), cv2.CAP_FFMPEG, [cv2.CAP_PROP_CONVERT_RGB, 0])
        ok, y = cap.read()
        cap.release()
        np.testing.assert_array_equal(got[0], fm._map_luma(y, how))
        for i in (len(got) - 1, 1, 0, 3, 2):  # seeks, including back to the pushed-back frame 1
            np.testing.assert_array_equal(v[i], got[i])
        np.testing.assert_array_equal(np.stack([f for _, f in v.iter_frames(2, 5)]),
                                      np.stack(got[2:5]))


def test_limited_range_map_is_the_standard_one():
    from pipeline import frames as fm

    y = np.arange(256, dtype=np.uint8).reshape(16, 16)
    want = np.clip(np.round((np.arange(256) - 16) * 255 / 219), 0, 255).reshape(16, 16)
    np.testing.assert_array_equal(fm._map_luma(y, "limited"), want)
    np.testing.assert_array_equal(fm._map_luma(y, "full"), y)


@pytest.mark.parametrize("codec", ["FFV1", "HFYU", "PNG "])
def test_codecs_without_a_luma_plane_fall_back_to_bgr(tmp_path, codec):
    """Lossless RGB codecs: what OpenCV returns without BGR conversion is not the grey image;
    the check on frame 0 rejects it and frames are exactly cvtColor's."""
    p = tmp_path / "v.avi"
    _colour_video(p, codec)
    plain = _plain_grey(p)
    with open_frames(p) as v:
        assert v._luma is None and v.grey_source.startswith("BGR")
        got = [f for _, f in v.iter_frames()]
    assert len(got) == len(plain)
    for a, b in zip(got, plain, strict=True):
        np.testing.assert_array_equal(a, b)


def test_luma_capture_prints_no_opencv_warning(tmp_path):
    """OpenCV warns ("use at your own risk", "treated as 8UC1") in this mode; none of it may
    reach the user's terminal (a fresh process: one warning is once per process)."""
    import subprocess
    import sys
    from pathlib import Path

    p = tmp_path / "v.mp4"
    _write_video(p, n=20, w=96, h=64, codec="mp4v")
    g = tmp_path / "g.avi"  # raw grey (Y800): a format OpenCV does not warn about
    vw = cv2.VideoWriter(str(g), cv2.VideoWriter_fourcc(*"Y800"), 25.0, (96, 64), False)
    for i in range(3):
        vw.write(np.full((64, 96), 40 * i, np.uint8))
    vw.release()
    root = Path(__file__).resolve().parents[2]
    code = ("import sys; sys.path.insert(0, sys.argv[1]); from pipeline.frames import "
            "open_frames\nwith open_frames(sys.argv[3]) as v:\n"
            "    assert v._luma == 'full', v.grey_source\n"
            "print('other output', file=sys.stderr, flush=True)\n"
            "with open_frames(sys.argv[2]) as v:\n"
            "    assert v._luma == 'limited', v.grey_source\n"
            "    n = sum(1 for _ in v.iter_frames()); v[5]; v[1]\nprint(n)")
    out = subprocess.run([sys.executable, "-c", code, str(root), str(p), str(g)],
                         capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "20"
    assert "WARN" not in out.stderr and "risk" not in out.stderr, out.stderr
    assert "other output" in out.stderr


def test_frame_read_ahead_that_failed_stops_reading_there(tmp_path):
    """The luma capture reads frame 1 while opening; if that read failed, reading stops at
    frame 1 (as the BGR path would), instead of the next decodable frame being called 1."""
    from pipeline import frames as fm

    p = tmp_path / "v.mp4"
    _write_video(p, n=6, w=96, h=64, codec="mp4v")
    with open_frames(p) as v:
        assert v._luma is not None and v._pos == 1 and v._ahead is not None
        v._ahead = fm._NO_FRAME
        got = [i for i, _ in v.iter_frames()]
        assert got == [0] and v.stopped_at == 1
        assert "frame 1" in v.stop_reason
    with open_frames(p) as v:  # a single-frame view of it reads cleanly
        assert [i for i, _ in v.iter_frames(0, 1)] == [0] and v.stopped_at is None


def test_16bit_grey_video_keeps_its_depth(tmp_path, write_grey16):
    """FFV1 gray16le (lossless, as high-speed cameras export): the frames are the 16-bit values
    written, exactly; OpenCV's BGR path would have kept 8 bits."""
    yy, xx = np.mgrid[0:48, 0:70]
    src = [((xx * 611 + yy * 97 + 1500 * i) % 65536).astype(np.uint16) for i in range(5)]
    p = tmp_path / "g16.mkv"
    write_grey16(p, src)
    assert _plain_grey(p)[0].dtype == np.uint8
    with open_frames(p) as v:
        assert v._luma == "grey16" and v.grey_source.startswith("16-bit")
        got = [f for _, f in v.iter_frames()]
        assert len(got) == 5
        for a, b in zip(got, src, strict=True):
            assert a.dtype == np.uint16
            np.testing.assert_array_equal(a, b)
        np.testing.assert_array_equal(v[3], src[3])
    with open_frames(p, grey="bgr") as v:
        assert v[0].dtype == np.uint8


def test_frame_folder_with_missing_files_is_refused(tmp_path):
    """frame_0060..0079 lost (a camera buffer segment): every later t_s would have been 20
    frames off, silently. Evenly stepped numbers (every 10th frame saved) and names that are
    not frame counters stay accepted."""
    import cv2

    img = np.full((40, 50), 128, np.uint8)
    gap = tmp_path / "gap"
    gap.mkdir()
    for i in list(range(60)) + list(range(80, 100)):
        cv2.imwrite(str(gap / f"frame_{i:04d}.png"), img)
    with pytest.raises(InputError, match="frame_0059.png is followed by frame_0080.png"):
        open_frames(gap, fps=100.0)
    every10 = tmp_path / "every10"
    every10.mkdir()
    for i in range(0, 100, 10):
        cv2.imwrite(str(every10 / f"f{i:05d}.png"), img)
    assert len(open_frames(every10, fps=10.0)) == 10
    stamps = tmp_path / "stamps"
    stamps.mkdir()
    for t in (1000, 1033, 1067, 1100, 1134, 1166, 1201):
        cv2.imwrite(str(stamps / f"cam_{t}.png"), img)
    assert len(open_frames(stamps, fps=30.0)) == 7


@pytest.mark.parametrize("codec, ext, grey, how", [("mp4v", ".mp4", "auto", "limited"),
                                                   ("MJPG", ".avi", "auto", "full"),
                                                   ("MJPG", ".avi", "bgr", None)])
def test_block_decoding_hands_out_frames_that_stay_put(tmp_path, codec, ext, grey, how):
    """Sequential reading decodes blocks of READ_BLOCK frames into one reused buffer and maps
    them with one call: every frame handed out must stay what it was when later blocks are
    read, equal to random access of the same frame, from any start and with a last block
    that is not full."""
    from pipeline import frames as fm

    p = tmp_path / f"v{ext}"
    n = 4 * fm.READ_BLOCK + 3
    _write_video(p, n=n, w=96, codec=codec)  # (the bar moves 4 px a frame)
    with open_frames(p, grey=grey) as v:
        assert v._luma == how
        for start in (0, 1, 2, 5):
            kept = list(v.iter_frames(start))
            assert [i for i, _ in kept] == list(range(start, n))
            assert [_bar(f) for _, f in kept] == list(range(start, n))
            for i, f in kept:
                assert f.shape == (48, 96) and f.flags.c_contiguous
                np.testing.assert_array_equal(f, v[i])
        a, b = [f for _, f in v.iter_frames(0, 2)]
        a[:] = 0  # frames do not share memory with each other
        assert _bar(b) == 1


def _write_mjpeg_stream(path, n=30):
    """An MJPEG elementary stream (JPEG files one after another, as some camera software
    writes them): no frame count, no frame rate and no reliable seeking (OpenCV's seek lands
    on frame 0 and says it succeeded)."""
    frames = []
    with open(path, "wb") as f:
        for i in range(n):
            img = np.full((48, 64), 30, np.uint8)
            img[:, 2 * i:2 * i + 3] = 220  # a moving bar identifies the frame
            frames.append(img)
            f.write(cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, 95])[1].tobytes())
    return frames


def test_stream_without_count_rate_or_seeking_is_read_right(tmp_path):
    """Found by the input audit (H32): such a stream read as ONE frame ("no T1 found", or with
    --t1-frame a 1-row CSV and exit 0), and a seek silently returned frame 0."""
    path = tmp_path / "cam.mjpeg"
    _write_mjpeg_stream(path)
    ref = _plain_grey(path)
    assert cv2.VideoCapture(str(path)).get(cv2.CAP_PROP_FRAME_COUNT) <= 0  # (the premise)
    fr = open_frames(path)
    assert len(fr) == 30 and "counted by decoding" in fr.count_note
    assert fr.fps is None and "no frame rate" in fr.fps_note  # FFmpeg's 25 is not taken
    for k in (20, 5, 29, 0, 1, 2, 28):  # random access, backwards and forwards
        assert np.array_equal(fr[k], ref[k]), k
    got = list(fr.iter_frames(0, None, prefetch=8))
    assert [k for k, _ in got] == list(range(30))
    assert all(np.array_equal(img, ref[k]) for k, img in got)
    assert [k for k, _ in fr.iter_frames(7, 12, prefetch=0)] == [7, 8, 9, 10, 11]
    with pytest.raises(InputError, match="no frame rate"):
        from pipeline.extract import extract

        extract(path)
    fr.close()


def test_a_frame_count_too_low_is_read_past(tmp_path):
    """A container declaring fewer frames than it holds (seen: NUT, Matroska after a size
    change) lost the rest silently; now they are read and the count is said to be wrong."""
    path = tmp_path / "v.avi"
    frames = _write_video(path, n=20)
    fr = VideoFrames(path)
    fr._n_frames = 15  # (as such a container declares)
    got = list(fr.iter_frames(0, None, prefetch=4))
    assert [k for k, _ in got] == list(range(20)) and len(fr) == 20
    assert [_bar(img) for _, img in got] == [_bar(f) for f in frames]
    assert "declares 15 frames, 20 were decoded" in fr.count_note
    assert fr.stopped_at is None
    # an explicit stop is kept
    fr2 = VideoFrames(path)
    assert [k for k, _ in fr2.iter_frames(0, 10, prefetch=0)] == list(range(10))
    fr.close()
    fr2.close()


def test_folder_with_two_image_sets_or_frequent_gaps_is_refused(tmp_path):
    """H32: png + jpg copies of the same frames interleaved into 180 frames at double rate
    (T1 10 frames off, RMS 87 px), and every 9th frame missing (10 of 79 steps) passed the
    old 10 % gap rule (RMS 13 px, times 10 % off), both silently."""
    dup = _folder(tmp_path / "dup", [f"frame_{i:04d}.{e}" for i in range(10)
                                      for e in ("png", "jpg")])
    with pytest.raises(InputError, match="two image sets in one folder: frame number 0"):
        open_frames(dup, fps=100.0)
    gaps = _folder(tmp_path / "gaps", [f"frame_{i:04d}.png" for i in range(90) if i % 9 != 5])
    with pytest.raises(InputError, match="not evenly numbered"):
        open_frames(gaps, fps=100.0)
    # two formats one after the other (no number repeated) stay accepted
    mixed = _folder(tmp_path / "mixed", [f"frame_{i:04d}.{'png' if i < 5 else 'tif'}"
                                         for i in range(10)])
    assert len(open_frames(mixed, fps=100.0)) == 10


def _folder(path, names, img=None):
    """A folder of the same small grey image under each of ``names``."""
    path.mkdir()
    img = np.full((40, 50), 128, np.uint8) if img is None else img
    for name in names:
        cv2.imwrite(str(path / name), img)
    return path


def test_an_unreadable_file_in_a_folder_is_skipped_when_asked(tmp_path):
    """H32: one corrupt file lost every later frame (50 of 90 rows). With
    ``unreadable="keep"`` (what the extraction uses) the folder goes on past it."""
    for i in range(8):
        img = np.full((40, 50), 20 * i, np.uint8)
        cv2.imwrite(str(tmp_path / f"f_{i:03d}.png"), img)
    (tmp_path / "f_003.png").write_bytes(b"not a png")
    cv2.imwrite(str(tmp_path / "f_005.png"), np.zeros((30, 50), np.uint8))  # another size
    fr = open_frames(tmp_path, fps=10.0)
    kept = list(fr.iter_frames(0, None, prefetch=4, unreadable="keep"))
    assert [k for k, _ in kept] == list(range(8))
    assert [k for k, img in kept if img is None] == [3, 5]
    assert [int(img[0, 0]) for k, img in kept if img is not None] == [0, 20, 40, 80, 120, 140]
    assert "not a readable image" in fr.unreadable[3] and "50x30 px" in fr.unreadable[5]
    assert fr.stopped_at is None
    stopped = list(fr.iter_frames(0, None, prefetch=0))
    assert [k for k, _ in stopped] == [0, 1, 2] and fr.stopped_at == 3
    with pytest.raises(ValueError, match="unreadable must be"):
        list(fr.iter_frames(0, None, unreadable="skip"))


def test_float_and_signed_frames_share_one_grey_map(tmp_path):
    """H32: each float frame was scaled by its own maximum, so one glint pixel made its frame
    4.5x darker (30 post-T1 rows lost as low_contrast); int16 frames with negative values
    were clipped at 0. One map, set by the first frame, now serves the whole folder."""
    base = np.linspace(0.1, 0.4, 50, dtype=np.float32)[None, :].repeat(40, 0)
    for i in range(4):
        f = base.copy()
        if i == 2:
            f[0, 0] = 4.0  # a glint
        cv2.imwrite(str(tmp_path / f"f_{i}.tif"), f)
    fr = open_frames(tmp_path, fps=10.0)
    got = [fr[i] for i in range(4)]
    assert got[0].dtype == np.uint16
    assert all(np.array_equal(g[1:], got[0][1:]) for g in got)  # the glint changes nothing else
    assert got[2][0, 0] == 65535
    signed = tmp_path / "signed"
    signed.mkdir()
    s = np.linspace(-300, 500, 50).astype(np.int16)[None, :].repeat(40, 0)
    for i in range(3):
        cv2.imwrite(str(signed / f"s_{i}.tif"), s)
    g = open_frames(signed, fps=10.0)[0].astype(int)
    assert np.all(np.diff(g[0]) > 0)  # the negative part is kept, in order, not clipped


def test_a_tiff_stack_is_refused_with_what_to_do(tmp_path):
    path = tmp_path / "stack.tif"
    assert cv2.imwritemulti(str(path), [np.full((20, 30), 10 * i, np.uint8) for i in range(5)])
    with pytest.raises(InputError, match="TIFF stack of 5 pages") as e:
        open_frames(path, fps=10.0)
    assert "Image Sequence" in e.value.fix
    folder = tmp_path / "in_folder"
    folder.mkdir()
    path.rename(folder / "stack.tif")
    with pytest.raises(InputError, match="TIFF stack of 5 pages"):
        open_frames(folder, fps=10.0)


def test_luma_range_is_told_by_the_slope_not_the_smaller_difference():
    """H32: limited-range mid-grey footage (levels near Y = 113, where the two maps nearly
    agree) was read as full range (contrast x0.85, RMS 0.42 px against 0.36)."""
    from pipeline.frames import _map_luma, _range_of

    rng = np.random.default_rng(3)
    y = np.clip(113 + rng.normal(0, 6, (96, 128)), 16, 235).astype(np.uint8)
    assert _range_of(y, y) == "full"
    assert _range_of(y, _map_luma(y, "limited")) == "limited"
    assert _range_of(y, (0.5 * y + 60).astype(np.uint8)) is None  # neither: the BGR path
    # H33: films in the blue channel only (luma std 1.75 levels, slope 1.12) had been taken
    # for too flat and read as full range: neither map, the BGR path
    faint = np.clip(113 + rng.normal(0, 1.75, (96, 128)), 0, 255).astype(np.uint8)
    assert _range_of(faint, np.clip(1.12 * (faint.astype(float) - 113) + 113, 0, 255)
                     .astype(np.uint8)) is None
    flat = np.full((96, 128), 60, np.uint8)  # too flat for a slope: the nearer map
    assert _range_of(flat, flat) == "full"
    assert _range_of(flat, _map_luma(flat, "limited")) == "limited"


def test_avi_headers_that_disagree_on_the_rate_are_said(tmp_path):
    """H32: ffmpeg writes 600 in an AVI's stream header above 600 fps (the true 5000 only in
    the main header), and a stream header rate of 0 made OpenCV report FFmpeg's 25 fps; both
    silently (times 8-20x off)."""
    import struct

    good = tmp_path / "good.avi"
    _write_video(good, n=6)
    v = VideoFrames(good)
    assert v.rate_note == "" and v.fps == 50.0
    v.close()
    data = bytearray(good.read_bytes())
    i = data.find(b"avih")
    j = data.find(b"strh")
    two = tmp_path / "two_rates.avi"
    struct.pack_into("<I", data, i + 8, 200)  # main header: 5000 fps
    two.write_bytes(bytes(data))
    v = VideoFrames(two)
    assert "main header 5000 fps, stream header 50 fps" in v.rate_note
    v.close()
    zero = tmp_path / "zero_rate.avi"
    struct.pack_into("<I", data, j + 32, 0)  # stream header dwRate 0
    zero.write_bytes(bytes(data))
    v = VideoFrames(zero)
    assert v.fps is None and "dwRate 0" in v.fps_note
    v.close()


def test_frame_numbers_are_the_varying_digit_run(tmp_path):
    """H33: frame_000001_cam1.png, img_0001_8bit.png and shot_00001_20231212.png were refused
    as 'two image sets' (the last digit run, the same in every name, was taken as the frame
    number). Two cameras' frames in one folder still are."""
    for name in ("frame_{:06d}_cam1.png", "img_{:04d}_8bit.png", "shot_{:05d}_20231212.png"):
        d = _folder(tmp_path / name[:4], [name.format(i) for i in range(12)])
        assert len(open_frames(d, fps=10.0)) == 12
    two = _folder(tmp_path / "two_cams", [f"cam{c}_{i:04d}.png" for c in (1, 2)
                                          for i in range(12)])
    with pytest.raises(InputError, match="two image sets"):
        open_frames(two, fps=10.0)
    gap = _folder(tmp_path / "gap_cam", [f"frame_{i:06d}_cam1.png"
                                         for i in list(range(6)) + list(range(8, 14))])
    with pytest.raises(InputError, match="not evenly numbered"):
        open_frames(gap, fps=10.0)


def test_views_read_exactly_their_frames(tmp_path):
    """H33: a slice of a video whose count was extended read past its end (v[:89] gave 90
    frames); a slice of a folder stopped at an unreadable file instead of keeping it."""
    path = tmp_path / "v.avi"
    _write_video(path, n=20)
    fr = VideoFrames(path)
    fr._n_frames = 15
    assert [k for k, _ in fr[:15].iter_frames(prefetch=0)] == list(range(15))
    assert [k for k, _ in fr[5:15].iter_frames(prefetch=4)] == list(range(10))
    fr.close()
    d = tmp_path / "f"
    d.mkdir()
    for i in range(8):
        cv2.imwrite(str(d / f"f_{i:03d}.png"), np.full((20, 30), 10 * i, np.uint8))
    (d / "f_004.png").write_bytes(b"broken")
    view = open_frames(d, fps=10.0)[2:8]
    got = list(view.iter_frames(prefetch=0, unreadable="keep"))
    assert [k for k, img in got if img is None] == [2] and len(got) == 6
    assert "not a readable image" in view.unreadable[2]


def test_files_not_named_like_the_frames_are_left_out(tmp_path):
    """H32/H33: a stray readme.png became an extra 'frame'; a readable background.png sorted
    before frame_0000.png would have been taken for frame 0 and shifted every time by one."""
    for i in range(20):
        cv2.imwrite(str(tmp_path / f"frame_{i:04d}.png"), np.full((20, 30), 5 * i, np.uint8))
    cv2.imwrite(str(tmp_path / "background.png"), np.full((20, 30), 255, np.uint8))
    (tmp_path / "readme.png").write_bytes(b"notes")
    fr = open_frames(tmp_path, fps=10.0)
    assert len(fr) == 20 and int(fr[0][0, 0]) == 0
    assert sorted(p.name for p in fr.ignored) == ["background.png", "readme.png"]
    # two formats half and half are one sequence, not strays
    mixed = tmp_path / "mixed"
    mixed.mkdir()
    for i in range(20):
        cv2.imwrite(str(mixed / f"frame_{i:04d}.{'png' if i < 10 else 'tif'}"),
                    np.full((20, 30), 5 * i, np.uint8))
    fr2 = open_frames(mixed, fps=10.0)
    assert len(fr2) == 20 and fr2.ignored == []


def test_indexing_is_strict_and_a_closed_video_says_so(tmp_path):
    """H34: fr[1.5] gave frame 1 and fr['3'] was accepted; a closed video raised
    AttributeError ('NoneType' has no attribute 'set'); a strided view of a truncated video
    raised where a contiguous one stops."""
    path = tmp_path / "v.avi"
    _write_video(path, n=12)
    fr = VideoFrames(path)
    for bad in (1.5, "3", True):
        with pytest.raises(TypeError, match="frame index must be an integer"):
            fr[bad]
    assert fr[np.int64(3)].shape == fr[3].shape
    fr.close()
    with pytest.raises(ValueError, match="the video was closed"):
        fr[3]
    data = path.read_bytes()
    cut = tmp_path / "cut.avi"
    cut.write_bytes(data[: int(len(data) * 0.6)])
    v = VideoFrames(cut)
    view = v[0:12:2]  # (no exception: it stops where the file does)
    got = list(view.iter_frames(prefetch=0))
    assert len(got) < 6 and view.stopped_at == len(got)
    v.close()


def test_folder_checks_cover_small_folders_mixed_formats_and_index_lists(tmp_path):
    """H35: 8 frames + readme.png read as 9 frames; png 0-19 then tif 30-49 opened as 40
    frames in a row (gaps were not checked across file patterns); fr[[1.5]] gave frame 1."""
    small = _folder(tmp_path / "small", [f"frame_{i:04d}.png" for i in range(8)]
                    + ["readme.png"])
    with pytest.raises(InputError, match="not named like the frames: readme.png"):
        open_frames(small, fps=10.0)
    mixed = _folder(tmp_path / "mixed_gap", [f"frame_{i:04d}.png" for i in range(20)]
                    + [f"frame_{i:04d}.tif" for i in range(30, 50)])
    with pytest.raises(InputError, match="not evenly numbered"):
        open_frames(mixed, fps=10.0)
    fr = open_frames(_folder(tmp_path / "ok", [f"f_{i:03d}.png" for i in range(12)]), fps=10.0)
    for bad in ([1.5], np.array([1.5, 2.0])):
        with pytest.raises(TypeError, match="frame index must be an integer"):
            fr[bad]
    assert len(fr[[1, 2]]) == 2


@pytest.mark.parametrize("codec", ["MJPG", "mp4v"])
@pytest.mark.parametrize("prefetch", [0, 8])
def test_iter_frames_lists_frames_repeated_pixel_for_pixel(tmp_path, codec, prefetch):
    """A frame written twice (a recorder's stutter, a frame-rate conversion) decodes to the
    same pixels: ``repeated`` lists it, and only it; in memory, a frame that differs from the
    one before in a single pixel (off the rows looked at first) is not a repeat."""
    frames = []
    for i in range(12):
        img = np.full((48, 64), 20, np.uint8)
        img[:, i * 4:i * 4 + 3] = 200
        frames.append(img)
    frames.insert(5, frames[4].copy())  # frame 5 repeats frame 4
    p = tmp_path / ("v.avi" if codec == "MJPG" else "v.mp4")
    vw = cv2.VideoWriter(str(p), cv2.VideoWriter_fourcc(*codec), 50.0, (64, 48), True)
    for img in frames:
        vw.write(cv2.cvtColor(img, cv2.COLOR_GRAY2BGR))
    vw.release()
    with open_frames(p) as v:
        list(v.iter_frames(prefetch=prefetch))
        assert list(v.repeated) == [5]
    near = frames[8].copy()
    near[9, 9] += 40
    frames.insert(9, near)  # frame 9: frame 8 with one pixel changed
    a = ArrayFrames(np.stack(frames), fps=50.0)
    list(a.iter_frames(prefetch=prefetch))
    assert list(a.repeated) == [5]
