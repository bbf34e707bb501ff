"""rehearse/drivers/camera.py: frames with timestamps from files and live sources, dropped-frame detection."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from rehearse.drivers.camera import Camera, CameraError, dropped_between, parse_source


class FakeCapture:
    """A capture whose stream clock (POS_MSEC) is given, with a failed read at chosen places."""

    def __init__(self, ms: list[float | None], fps: float = 30.0) -> None:
        self.ms, self.fps, self.i, self.released = ms, fps, -1, False

    def read(self):
        self.i += 1
        if self.i >= len(self.ms):
            return False, None
        if self.ms[self.i] is None:
            return False, None
        return True, np.full((4, 4, 3), self.i, np.uint8)

    def get(self, prop: int) -> float:
        return {5: self.fps, 7: len(self.ms), 0: self.ms[self.i] or 0.0}.get(prop, 0.0)

    def release(self) -> None:
        self.released = True


def test_dropped_between() -> None:
    assert [dropped_between(0, g / 30, 30) for g in (1, 1.4, 1.6, 2, 3, 10)] == [0, 0, 1, 1, 2, 9]


def test_gaps_in_the_stream_clock_are_dropped_frames() -> None:
    ms = [0, 33.3, 66.7, 166.7, 200.0, 300.0]
    fake = FakeCapture(ms + [None] * 4)  # the stream then fails for good: 3 retries, then it ends
    with Camera("rtsp://cam/1", capture=fake) as cam:
        frames = list(cam.frames())
    assert [f.dropped for f in frames] == [0, 0, 0, 2, 0, 2]
    assert [f.index for f in frames] == [0, 1, 2, 5, 6, 9]
    np.testing.assert_allclose([f.time_s for f in frames], np.array(ms) / 1000)
    assert cam.dropped == 4 and fake.released and fake.i == len(ms) + 3
    assert [int(f.image[0, 0, 0]) for f in frames] == list(range(6))


def test_a_video_file_has_times_and_no_drops(tmp_path) -> None:
    path = tmp_path / "v.mp4"
    out = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), 25.0, (64, 48))
    for k in range(20):
        out.write(np.full((48, 64, 3), k * 10, np.uint8))
    out.release()
    with Camera(str(path)) as cam:
        assert cam.fps == pytest.approx(25.0) and cam.frame_count == 20 and not cam.live
        frames = list(cam.frames())
    assert len(frames) == 20 and sum(f.dropped for f in frames) == 0
    np.testing.assert_allclose([f.time_s for f in frames], np.arange(20) / 25.0, atol=1e-3)
    assert [f.index for f in frames] == list(range(20))


def test_bad_sources(tmp_path) -> None:
    assert parse_source("2") == 2 and parse_source("udp://x:5000") == "udp://x:5000"
    with pytest.raises(CameraError, match="no such file"):
        Camera(str(tmp_path / "missing.mp4"))
    junk = tmp_path / "junk.mp4"
    junk.write_bytes(b"\0" * 100)
    with pytest.raises(CameraError, match="cannot open"):
        Camera(str(junk))
    with pytest.raises(CameraError, match="frame rate"):
        Camera(0, capture=FakeCapture([0.0], fps=0.0))


def test_a_failed_live_read_is_retried_and_counted_as_dropped() -> None:
    frames = list(Camera(0, capture=FakeCapture([0.0, None, 66.7, 100.0])).frames())
    assert [f.dropped for f in frames] == [0, 1, 0] and [f.index for f in frames] == [0, 2, 3]
    file_like = list(Camera("clip.avi", capture=FakeCapture([0.0, None, 66.7])).frames())
    assert len(file_like) == 1  # a file ends at its first unreadable frame
