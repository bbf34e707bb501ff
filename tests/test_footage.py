"""rehearse/footage.py: stamped camera video in segments, read back also after kill -9, cut, recorded live."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from rehearse.drivers.camera import Frame
from rehearse.errors import RehearseError
from rehearse.footage import (
    Footage,
    FootageError,
    FootageWriter,
    cut_footage,
    link_footage,
    read_footage,
)
from rehearse.record.camera import CameraRecording  # the recorder writes footage; its tests are here with the format's

W, H = 64, 48


def card(n: int) -> np.ndarray:
    """A frame that says which it is: n in binary, a white or black column per bit (readable after JPEG)."""
    bits = [(n >> b) & 1 for b in range(8)]
    return np.repeat(np.repeat(np.array(bits, np.uint8)[None, :] * 255, H, 0), W // 8, 1)[:, :, None].repeat(3, 2)


def which(image: np.ndarray) -> int:
    columns = image.mean(axis=(0, 2)).reshape(8, W // 8).mean(axis=1)
    return sum(1 << b for b in range(8) if columns[b] > 128)


def test_frames_come_back_in_order_with_their_times_from_closed_segments(tmp_path: Path) -> None:
    writer = FootageWriter(tmp_path / "f", 10.0, (W, H), clock="take", latency_s=0.05, segment_s=1.0)
    times = 2.0 + np.arange(25) * 0.1 + np.random.default_rng(1).uniform(0, 0.02, 25)
    for n, t in enumerate(times):
        writer.write(card(n), float(t))
    stats = writer.close()
    assert (stats.frames, stats.segments) == (25, 3)  # 10 + 10 + 5: a segment per second of frames
    meta = json.loads((tmp_path / "f" / "footage.json").read_text())
    assert meta["clock"] == "take" and meta["size"] == [W, H] and meta["latency_s"] == 0.05
    assert sorted(p.name for p in (tmp_path / "f" / "segments").iterdir()) == ["000000.avi", "000001.avi",
                                                                              "000002.avi"]
    assert (tmp_path / "f" / "frames.tsv").read_text().splitlines()[0] == "index\ttime_s\tsegment\tframe"
    footage = read_footage(tmp_path / "f")
    assert footage.times_s.dtype == np.float64 and np.allclose(footage.times_s, times, atol=1e-6)
    assert [which(img) for _, img in footage.frames()] == list(range(25))
    assert which(footage.frame(13)) == 13 and which(footage.frame(2)) == 2  # random access seeks exactly
    assert which(footage.frame_at(footage.times_s[7])) == 7  # a frame is shown from its own time ...
    assert which(footage.frame_at(footage.times_s[8] - 1e-4)) == 7  # ... until the next one's
    assert footage.index_at(1.0) == -1 and which(footage.frame_at(1.0)) == 0
    assert which(footage.frame_at(100.0)) == 24
    footage.close()


def test_decreasing_times_are_refused(tmp_path: Path) -> None:
    writer = FootageWriter(tmp_path / "f", 30.0, (W, H))
    writer.write(card(0), 1.0)
    with pytest.raises(ValueError, match="must not decrease"):
        writer.write(card(1), 0.5)
    writer.close()


@pytest.mark.parametrize("damage, message", [
    (lambda f: (f / "footage.json").unlink(), "not footage"),
    (lambda f: (f / "footage.json").write_text("{nope"), "cannot read"),
    (lambda f: (f / "footage.json").write_text('{"fps": 0, "size": [64, 48]}'), "not a footage description"),
    (lambda f: (f / "frames.tsv").unlink(), "without frames.tsv"),
    (lambda f: (f / "frames.tsv").write_text("time\n1\n"), "not a frame list"),
    (lambda f: (f / "frames.tsv").write_text("index\ttime_s\tsegment\tframe\n0\tx\t0\t0\n"), "frames.tsv:2"),
])
def test_a_bad_folder_is_one_clear_error_naming_it(tmp_path: Path, damage, message: str) -> None:
    writer = FootageWriter(tmp_path / "f", 30.0, (W, H))
    writer.write(card(0), 0.0)
    writer.close()
    damage(tmp_path / "f")
    with pytest.raises(FootageError, match=message) as caught:
        read_footage(tmp_path / "f")
    assert isinstance(caught.value, RehearseError) and "\n" not in str(caught.value)
    assert str(tmp_path / "f") in str(caught.value)


def test_a_torn_last_line_is_ignored_and_a_missing_segment_loses_only_its_frames(tmp_path: Path) -> None:
    writer = FootageWriter(tmp_path / "f", 10.0, (W, H))
    for n in range(20):
        writer.write(card(n), n / 10)
    writer.close()
    tsv = tmp_path / "f" / "frames.tsv"
    tsv.write_text(tsv.read_text() + "20\t2.0")  # a crash while writing the next line
    assert len(read_footage(tmp_path / "f")) == 20
    (tmp_path / "f" / "segments" / "000001.avi").unlink()
    footage = read_footage(tmp_path / "f")
    assert len(footage) == 10 and footage.lost == 10 and which(footage.frame(9)) == 9


CRASHING_WRITER = """
import sys, time
from pathlib import Path
from rehearse.footage import FootageWriter
from tests.test_footage import card
w = FootageWriter(Path(sys.argv[1]), 10.0, (64, 48), segment_s=0.5)
n = 0
while True:
    w.write(card(n), n / 10)
    n += 1
    time.sleep(0.01)
"""


def test_kill_9_keeps_every_closed_segment_with_its_times(tmp_path: Path) -> None:
    folder = tmp_path / "f"
    proc = subprocess.Popen([sys.executable, "-c", CRASHING_WRITER, str(folder)], cwd=Path(__file__).parents[1])
    try:
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:  # wait for three closed segments (15 frames) and part of a fourth
            seg = folder / "segments"
            if seg.exists() and len(list(seg.iterdir())) >= 4 and proc.poll() is None:
                break
            time.sleep(0.02)
        os.kill(proc.pid, signal.SIGKILL)
    finally:
        proc.wait(10)
    footage = read_footage(folder)
    assert len(footage) >= 15  # at least the three closed segments
    assert np.allclose(footage.times_s, np.arange(len(footage)) / 10)
    assert [which(img) for _, img in footage.frames()] == list(range(len(footage)))
    listed = len((folder / "frames.tsv").read_text().split("\n")) - 2
    assert len(footage) + footage.lost == listed  # every listed frame is kept or counted lost


def ten_fps_take(folder: Path) -> Footage:
    """Three seconds of 10 fps footage, card n stamped 5.0 + n / 10 s, 0.1 s camera latency: what cuts and links
    are taken from."""
    writer = FootageWriter(folder, 10.0, (W, H), latency_s=0.1)
    for n in range(30):
        writer.write(card(n), 5.0 + n / 10)
    writer.close()
    return read_footage(folder)


def test_cut_keeps_the_frames_in_the_span_on_clip_time(tmp_path: Path) -> None:
    take = ten_fps_take(tmp_path / "take")
    clip = cut_footage(take, 6.0, 7.0, tmp_path / "clip", shift_s=6.0, clock="clip")
    assert np.allclose(clip.times_s, np.arange(10) / 10, atol=1e-6)
    assert [which(img) for _, img in clip.frames()] == list(range(10, 20))
    assert clip.clock == "clip" and clip.latency_s == 0.1 and clip.size == (W, H)


def test_a_link_keeps_the_frames_in_the_span_without_coding_them_again(tmp_path: Path) -> None:
    take = ten_fps_take(tmp_path / "take")
    clip = link_footage(take, 6.0, 7.5, tmp_path / "clip", shift_s=6.0, clock="clip")
    assert np.allclose(clip.times_s, np.arange(15) / 10, atol=1e-6)
    assert [which(img) for _, img in clip.frames()] == list(range(10, 25))
    assert np.array_equal(clip.frame(3), take.frame(13))  # the very bytes: nothing was decoded and encoded again
    linked = sorted(p.name for p in (tmp_path / "clip" / "segments").iterdir())
    assert linked == ["000001.avi", "000002.avi"]  # the segments holding the span, no others
    assert (tmp_path / "clip" / "segments" / "000001.avi").stat().st_ino == \
        (tmp_path / "take" / "segments" / "000001.avi").stat().st_ino
    assert clip.clock == "clip" and clip.latency_s == 0.1


class JitteryCamera:
    """A live camera with its own clock: frame k is captured at ``k / fps`` on the camera's clock (which starts
    ``clock_offset_s`` from ours) and reaches us ``latency_s`` plus up to ``jitter_s`` later."""

    live = True

    def __init__(self, fps: float, frames: int, latency_s: float, jitter_s: float, clock_offset_s: float,
                 start_s: float, restart_at: int | None = None, late: int | None = None) -> None:
        self.fps, self.n, self.latency_s, self.jitter_s = fps, frames, latency_s, jitter_s
        self.clock_offset_s, self.start_s = clock_offset_s, start_s
        self.restart_at, self.late = restart_at, late  # the camera's clock restarts there; that frame is 0.5 s late
        self.dropped = 0
        self.released = threading.Event()

    def frames(self):
        rng = np.random.default_rng(7)
        for k in range(self.n):
            captured = self.start_s + k / self.fps  # on time.monotonic()
            arrive = captured + self.latency_s + rng.uniform(0, self.jitter_s) + (0.5 if k == self.late else 0.0)
            time.sleep(max(0.0, arrive - time.monotonic()))
            restarted = self.restart_at is not None and k >= self.restart_at
            yield Frame(k, captured - self.clock_offset_s - (500.0 if restarted else 0.0), card(k))

    def release(self) -> None:
        self.released.set()


@pytest.mark.parametrize("restart_at, late", [(None, None), (20, None), (None, 20)],
                         ids=["steady", "camera-clock-restarts", "one-frame-late"])
def test_camera_frames_are_stamped_within_a_frame_of_their_capture_on_the_take_clock(tmp_path: Path, restart_at,
                                                                                    late) -> None:
    fps, latency, jitter = 30.0, 0.060, 0.025
    take_start = time.monotonic()
    cam = JitteryCamera(fps, 45, latency, jitter, clock_offset_s=1234.5, start_s=take_start + 0.2,
                        restart_at=restart_at, late=late)
    rec = CameraRecording("sim", tmp_path / "f", lambda: time.monotonic() - take_start, latency_s=latency,
                          segment_s=0.5, camera=cam)
    rec.start()
    assert rec.wait_ended(60)  # the camera's 45 frames are all grabbed
    stats = rec.stop()
    assert cam.released.is_set()
    assert (stats.frames, stats.late, stats.dropped) == (45, 0, 0)
    footage = read_footage(tmp_path / "f")
    truth = 0.2 + np.arange(45) / fps  # capture times on the take clock
    error = footage.times_s - truth
    assert np.abs(error).max() <= 1 / fps, f"stamp errors up to {np.abs(error).max() * 1000:.1f} ms"
    assert [which(img) for _, img in footage.frames()] == list(range(45))
    assert json.loads((tmp_path / "f" / "footage.json").read_text())["stats"]["frames"] == 45


def test_a_udp_stream_of_known_latency_and_jitter_is_stamped_on_one_steady_offset(tmp_path: Path) -> None:
    """ffmpeg streams a rendered clip over UDP on loopback; the frames are handed to it 60 ms (+ up to 25 ms of
    jitter) after their capture.  The stamps use the stream's own clock, so the jitter and the late burst of the
    first frames (OpenCV hands over what it buffered while opening) stay out: every frame is within a frame
    interval of the others' offset.  That offset is the camera's whole latency beyond the 60 ms given, here
    ffmpeg's encoder and decoder pipeline (some 4 frames): what a latency calibration measures and takes off."""
    from rehearse.drivers.camera import Camera
    from rehearse.drivers.sim_stream_camera import StreamedCamera, read_number
    from tests.conftest import require_program
    from tests.drivers.peers import free_port
    from tests.drivers.test_camera import _udp_port_bound

    require_program("ffmpeg")
    fps, latency, jitter = 30.0, 0.060, 0.025
    port = free_port()
    opened: dict = {}

    def open_camera() -> None:  # opening blocks until the stream's first frames come, so it waits in a thread
        try:
            opened["cam"] = Camera(f"udp://127.0.0.1:{port}?timeout=1000000", fps=fps)
        except BaseException as exc:  # re-raised in the test's thread
            opened["error"] = exc

    opener = threading.Thread(target=open_camera, daemon=True)
    opener.start()
    deadline = time.monotonic() + 60
    while not _udp_port_bound(port) and opener.is_alive() and time.monotonic() < deadline:
        time.sleep(0.01)
    zero = time.time()  # the take's clock: seconds since now
    with StreamedCamera(port, fps=fps, latency_s=latency, jitter_s=jitter, frames=60) as sender:
        sender.start(zero + 0.1)
        opener.join(60)
        if "error" in opened:
            raise opened["error"]
        rec = CameraRecording("udp", tmp_path / "f", lambda: time.time() - zero, latency_s=latency,
                              camera=opened["cam"])
        rec.start()
        assert sender.done(60)
        rec.wait_ended(10)  # the stream ends with its timeout after the last frame
        stats = rec.stop()
    footage = read_footage(tmp_path / "f")
    numbers = np.array([read_number(img) for _, img in footage.frames()])
    assert stats.frames == len(footage) >= 50 and np.all(np.diff(numbers) == 1)  # in order, none lost
    captured = {n: c - zero for n, c, _ in sender.truth}
    error = footage.times_s - np.array([captured[n] for n in numbers])
    steady = np.median(error)
    assert 0 <= steady < 0.3  # what is left to calibrate: the pipeline's own delay, never a negative one
    assert np.abs(error - steady).max() <= 1 / fps, f"stamps off their offset by {np.abs(error - steady).max():.3f} s"


class DriftingCamera:
    """A live camera whose clock runs ``ppm`` slow against ours, on a simulated clock (no waiting in real time):
    frame k is captured at k / fps on our clock, stamped k / fps * (1 - ppm/1e6) by its own, and arrives 40 ms
    plus up to 20 ms of jitter later (``now`` is our clock, which the recording reads)."""

    live, dropped = True, 0

    def __init__(self, fps: float, frames: int, ppm: float) -> None:
        self.fps, self.n, self.ppm, self.now = fps, frames, ppm, 0.0

    def frames(self):
        rng = np.random.default_rng(3)
        for k in range(self.n):
            self.now = k / self.fps + 0.040 + rng.uniform(0, 0.020)
            time.sleep(0.0003)  # the encoder (16 x 16 frames) keeps up
            image = np.zeros((16, 16, 3), np.uint8)
            image[:, :8], image[:, 8:] = k % 64 * 4, k // 64 * 4  # its number in grey, one 8x8 block each
            yield Frame(k, k / self.fps * (1 - self.ppm * 1e-6), image)

    def release(self) -> None:
        pass


def test_a_camera_clock_drifting_800_ppm_stays_within_a_frame_over_two_minutes(tmp_path: Path) -> None:
    fps = 30.0
    cam = DriftingCamera(fps, int(120 * fps), ppm=800.0)  # 96 ms behind ours after two minutes, left alone
    rec = CameraRecording("sim", tmp_path / "f", lambda: cam.now, latency_s=0.040, segment_s=10.0, camera=cam)
    rec.start()
    assert rec.wait_ended(60)
    stats = rec.stop()
    assert stats.frames + stats.late == cam.n and stats.frames > cam.n * 0.9  # a loaded machine may drop some
    footage = read_footage(tmp_path / "f")
    numbers = [int(round(img[:, :8].mean() / 4)) + 64 * int(round(img[:, 8:].mean() / 4)) for _, img in
               footage.frames()]
    error = footage.times_s - np.array(numbers) / fps
    assert np.abs(error).max() <= 1 / fps, f"stamps off by up to {np.abs(error).max() * 1000:.0f} ms"
