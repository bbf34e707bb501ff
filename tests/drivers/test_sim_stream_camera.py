"""rehearse/drivers/sim_stream_camera.py: the frame numbers it draws survive lossy coding (the stream itself is tested
through a recording in tests/test_footage.py)."""

from __future__ import annotations

import cv2
import numpy as np

from rehearse.drivers.sim_stream_camera import number_card, read_number


def test_frame_numbers_read_back_after_jpeg_at_low_quality() -> None:
    for n in (0, 1, 2, 77, 1000, 4095):
        ok, data = cv2.imencode(".jpg", number_card(n), [cv2.IMWRITE_JPEG_QUALITY, 30])
        assert ok and read_number(cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_COLOR)) == n


def test_every_frame_looks_different() -> None:
    assert not np.array_equal(number_card(8), number_card(9)[:, :, :]) and number_card(5).shape == (96, 192, 3)
