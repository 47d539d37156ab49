"""Shared fixtures of the stage-one tests."""

from __future__ import annotations

import pytest


@pytest.fixture
def write_grey16():
    """``write(path, frames, fps)``: a lossless 16-bit grey FFV1 video (gray16le, as
    high-speed cameras export) of uint16 frames; skips the test where this OpenCV cannot."""
    import cv2

    def write(path, frames, fps=25.0):
        params = [cv2.VIDEOWRITER_PROP_DEPTH, cv2.CV_16U, cv2.VIDEOWRITER_PROP_IS_COLOR, 0]
        h, w = frames[0].shape
        vw = cv2.VideoWriter(str(path), cv2.CAP_FFMPEG, cv2.VideoWriter_fourcc(*"FFV1"), fps,
                             (w, h), params)
        if not vw.isOpened():
            pytest.skip("this OpenCV cannot write 16-bit FFV1")
        for f in frames:
            vw.write(f)
        vw.release()

    return write
