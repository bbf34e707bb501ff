"""Rehearsal video on the show clock: the overhead camera recorded during a cue run.

`rehearse cues run SHOW.json --camera SOURCE --video FOLDER` records the camera into footage
(:mod:`rehearse.footage`: segments, ``frames.tsv``, ``footage.json`` with ``"clock": "show"``) whose
every frame is stamped with the show's time (song seconds) read from the clock source that fires the
cues — internal, MIDI clock, MTC or audio — at the frame's capture instant:

- the capture instant on the monotonic clock is the driver's own timestamp where the backend gives one
  (mapped onto the monotonic clock by the least-delayed frame seen, so decode and network jitter do not
  reach the stamps), else the arrival time; minus the camera's latency (``--camera-latency``, default the
  one `rehearse track calibrate-latency` stored);
- the show time is ``clock.now(capture instant)``, the same answer the player's scheduler gets, so a frame
  stamped measure 9 beat 1 shows the stage when cue "at 9.1" fired (rate overrides included);
- frames taken while the show clock is stopped or unlocked (before the first GO, a MIDI clock that has
  not started, MTC not locked) or that would go back in show time (the clock located back) are not kept:
  footage times never decrease.  They are counted as ``off_clock``.

``show-clock.json`` beside ``footage.json`` says which clock stamped the frames, the latency taken off and
where it came from, the show-time span with its measures and beats, and the recording's figures.
"""

from __future__ import annotations

import json
import logging
import math
import queue
import threading
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from rehearse.drivers import set_realtime
from rehearse.drivers.camera import Camera, CameraError
from rehearse.drivers.sim_camera import SimCamera

from ..clock import Clock
from ..errors import RehearseError
from ..files import write_atomic
from ..footage import DriverClock, FootageError, FootageWriter
from ..music.timeline import TempoMap
from ..track.latency import camera_latency_or
from ..track.synthetic import Render, _marker_bits, empty_stage, render_frame, sample_plan

log = logging.getLogger(__name__)

SIDE_FILE = "show-clock.json"


class VideoError(RehearseError):
    """A rehearsal video that cannot be recorded (the camera, the folder); one line naming it."""


@dataclass
class ShowVideoStats:
    """What a show-clock recording kept: ``frames`` written, ``dropped`` by the source, ``late`` (the encoder
    fell behind), ``off_clock`` (taken while the show clock was stopped or went back), the show-time span
    ``first_s``..``last_s`` (s, None without frames) and ``error`` (why it ended early, else None)."""

    frames: int = 0
    dropped: int = 0
    late: int = 0
    off_clock: int = 0
    segments: int = 0
    first_s: float | None = None
    last_s: float | None = None
    error: str | None = None

    @property
    def seconds(self) -> float:
        """Show seconds covered by the frames kept."""
        return 0.0 if self.first_s is None or self.last_s is None else self.last_s - self.first_s


class ShowVideo:
    """Records ``camera`` (a :class:`rehearse.drivers.camera.Camera`, started by :meth:`start`) into footage in
    ``folder`` stamped by the show clock ``clock`` (a :class:`rehearse.clock.Clock`, as the cue clocks).

    Two threads, grab and encode, with a bounded queue (1 s of frames) between: the cue scheduler and the
    camera never wait for the encoder; a frame it cannot keep up with is counted as ``late``.
    """

    QUEUE_S = 1.0

    def __init__(self, camera: Camera, folder: str | Path, clock: Clock, *, latency_s: float = 0.0, latency_from: str = "",
                 tempo_map: TempoMap | None = None, clock_name: str = "", segment_s: float = 1.0,
                 realtime: bool = True) -> None:
        self.camera, self.folder, self.clock = camera, Path(folder), clock
        self.latency_s, self.latency_from = float(latency_s), latency_from
        self.tempo_map, self.clock_name, self.segment_s = tempo_map, clock_name or clock.name, segment_s
        self.stats = ShowVideoStats()
        self.realtime, self.policy = realtime, "normal"  # the grab thread's scheduling (SCHED_FIFO when allowed)
        self._stop = threading.Event()
        self._queue: queue.Queue[tuple[np.ndarray, float] | None] = queue.Queue(
            maxsize=max(2, int(float(camera.fps) * self.QUEUE_S)))
        self._threads: list[threading.Thread] = []
        self._writer: FootageWriter | None = None
        self._first = threading.Event()

    def start(self) -> ShowVideo:
        """Start grabbing and encoding."""
        self.folder.mkdir(parents=True, exist_ok=True)
        self._threads = [threading.Thread(target=self._grab, name="show-video-grab", daemon=True),
                         threading.Thread(target=self._encode, name="show-video-encode", daemon=True)]
        for t in self._threads:
            t.start()
        return self

    def wait_first_frame(self, timeout_s: float) -> bool:
        """Block until a first frame is stamped on the show clock (or ``timeout_s`` passes)."""
        return self._first.wait(timeout_s)

    def wait_ended(self, timeout_s: float) -> bool:
        """Block until the source ends (a file played out, a stream gone) or ``timeout_s`` passes; True if it did."""
        if not self._threads:
            return True
        self._threads[0].join(timeout_s)
        return not self._threads[0].is_alive()

    def show_time(self, driver_s: float, arrived: float, mapping: DriverClock) -> float | None:
        """The show time (s) of a frame stamped ``driver_s`` by the driver arriving at ``arrived`` (monotonic),
        None while the show clock is stopped or unlocked."""
        captured = mapping.capture(driver_s, arrived) - self.latency_s
        if not self.clock.running:
            return None
        s = self.clock.now(captured)
        return None if s is None or not math.isfinite(s) else float(s)

    def _grab(self) -> None:
        # real-time below the cue scheduler (20) and renderer (15): a frame stamped on arrival must not wait
        # in a preempted thread, and one holding the interpreter lock must not stall the cue threads
        self.policy = set_realtime(10) if self.realtime else "normal"
        mapping = DriverClock()
        last = -math.inf
        live = getattr(self.camera, "live", True)
        t0 = time.monotonic()
        try:
            for frame in self.camera.frames():
                if self._stop.is_set():
                    break
                if not live:  # a file plays at its own rate, as a camera would deliver it
                    wait = t0 + frame.time_s - time.monotonic()
                    if wait > 0 and self._stop.wait(wait):
                        break
                self.stats.dropped += int(frame.dropped)
                s = self.show_time(frame.time_s, time.monotonic(), mapping)
                if s is None or s < last:
                    self.stats.off_clock += 1
                    continue
                last = s
                try:
                    self._queue.put_nowait((frame.image, s))
                except queue.Full:
                    self.stats.late += 1
                self._first.set()
            else:
                if not self._stop.is_set() and live:
                    self.stats.error = "the camera stream stopped"
        except Exception as exc:  # noqa: BLE001 - a lost camera must not stop the show: reported at stop
            self.stats.error = f"the camera failed: {exc}"
        finally:
            self._queue.put(None)

    def _encode(self) -> None:
        failed = False
        while (item := self._queue.get()) is not None:
            if failed:
                continue
            image, s = item
            try:
                if self._writer is None:
                    self._writer = FootageWriter(self.folder, float(self.camera.fps), (image.shape[1], image.shape[0]),
                                                 clock="show", latency_s=self.latency_s, segment_s=self.segment_s)
                self._writer.write(image, s)
            except (FootageError, OSError, ValueError) as exc:
                self.stats.error = f"{self.folder}: cannot write the video: {exc}"
                failed = True
                continue
            if self.stats.first_s is None:
                self.stats.first_s = s
            self.stats.last_s = s
            self.stats.frames += 1

    def stop(self) -> ShowVideoStats:
        """Stop grabbing, encode what is queued, close the footage and write ``show-clock.json``."""
        self._stop.set()
        if not self._threads:
            return self.stats
        grab, encode = self._threads
        self._threads = []
        grab.join(5.0)
        self.camera.release()  # a read blocked on a silent stream returns
        grab.join(5.0)
        encode.join()
        try:
            if self._writer is None:  # not one frame on the show clock: still readable (empty) footage
                self._writer = FootageWriter(self.folder, float(self.camera.fps), (0, 0), clock="show",
                                             latency_s=self.latency_s, segment_s=self.segment_s)
            self.stats.segments = self._writer.close().segments
        except (FootageError, OSError) as exc:
            self.stats.error = self.stats.error or f"{self.folder}: cannot close the video: {exc}"
        self._write_side_file()
        return self.stats

    def _write_side_file(self) -> None:
        data: dict[str, Any] = {"clock": self.clock_name, "latency_s": self.latency_s,
                                "latency_from": self.latency_from, **asdict(self.stats)}
        if self.tempo_map is not None and self.stats.first_s is not None and self.stats.last_s is not None:
            data["from"] = position(self.tempo_map, self.stats.first_s)
            data["to"] = position(self.tempo_map, self.stats.last_s)
        try:
            write_atomic(self.folder / SIDE_FILE, (json.dumps(data, indent=1) + "\n").encode("utf-8"))
        except OSError as exc:
            self.stats.error = self.stats.error or f"{self.folder / SIDE_FILE}: {exc}"

    def summary(self) -> str:
        """One line: what was recorded (frames, dropped, seconds and measures of show time)."""
        st = self.stats
        span = ""
        if st.first_s is not None and st.last_s is not None and self.tempo_map is not None:
            a, b = position(self.tempo_map, st.first_s), position(self.tempo_map, st.last_s)
            span = f", from measure {a['measure']} beat {a['beat']:g} to measure {b['measure']} beat {b['beat']:g}"
        extra = "".join(f", {n} {what}" for n, what in ((st.late, "late (encoder behind)"),
                                                        (st.off_clock, "off the show clock")) if n)
        return (f"video {self.folder}: {st.frames} frames, {st.dropped} dropped{extra}, {st.seconds:.1f} s of show "
                f"time{span}; camera latency {self.latency_s * 1000:.0f} ms ({self.latency_from or 'given'})")

    def __enter__(self) -> ShowVideo:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()


def position(tempo_map: TempoMap, song_s: float) -> dict[str, float]:
    """``{"s", "measure", "beat"}`` of a show time (s); the beat rounded to 1/100."""
    m, b = tempo_map.seconds_to_measure_beat(song_s)
    return {"s": round(float(song_s), 6), "measure": int(m), "beat": round(float(b), 2)}


def open_show_video(source: str, folder: str | Path, clock: Clock, tempo_map: TempoMap, *,
                    latency_s: float | None = None, fps: float | None = None, camera: Camera | None = None) -> ShowVideo:
    """A started :class:`ShowVideo` of ``source`` (a device index, file or stream URL; or ``camera``, an opened
    :class:`~rehearse.drivers.camera.Camera`) into ``folder``; ``latency_s`` None takes the calibrated one."""
    lat, said = camera_latency_or(latency_s)
    if camera is None:
        try:
            camera = Camera(source, fps=fps)
        except CameraError as exc:
            raise VideoError(f"--camera {exc}") from None
    return ShowVideo(camera, folder, clock, latency_s=lat, latency_from=said, tempo_map=tempo_map).start()


@dataclass(frozen=True)
class SimulatedCamera:
    """What a simulated camera is like: frames per second, image size (px), latency and its jitter (s)."""

    fps: float
    size: tuple[int, int]
    latency_s: float
    jitter_s: float


DEMO_CAMERA = SimulatedCamera(fps=10.0, size=(640, 360), latency_s=0.08, jitter_s=0.01)  # a small, late webcam


def demo_show_video(show, clock: Clock, folder: str | Path) -> ShowVideo:
    """The demo's overhead camera during its cue run, started: a simulated camera (:data:`DEMO_CAMERA`: 80 ms
    late plus up to 10 ms jitter) filming the show's plan at the show time ``clock`` (the run's clock) says,
    recorded on that clock with the latency taken off, as `cues run --camera SOURCE --video FOLDER` records."""
    _, times, pos, fac = show.plan.samples()
    r = Render(size=DEMO_CAMERA.size, fps=DEMO_CAMERA.fps)
    H, base, bits = r.homography(), empty_stage(r), _marker_bits(pos.shape[1])

    def stage_at(mono: float) -> np.ndarray:
        s = clock.now(mono)
        p, f = sample_plan(np.array([0.0 if s is None else s]), times, pos, fac)
        return render_frame(base, H, p[0], f[0], bits, r)

    sim = SimCamera(stage_at, r.fps, DEMO_CAMERA.latency_s, DEMO_CAMERA.jitter_s)
    return ShowVideo(Camera("sim://demo", capture=sim), folder, clock, latency_s=DEMO_CAMERA.latency_s + 0.005,
                     latency_from="the demo camera's, as calibrated", tempo_map=show.music.tempo_map).start()
