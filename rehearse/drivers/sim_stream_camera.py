"""A simulated network camera: frames drawn here, encoded and streamed by ffmpeg as MPEG-TS over UDP.

Frame ``n`` shows its own number (:func:`number_card`, read back with :func:`read_number`) and
is captured at ``t0 + n / fps`` (Unix seconds, ``time.time()``); it is handed to ffmpeg
``latency_s`` plus a uniform random jitter in [0, ``jitter_s``) later, so what reaches a
receiver at ``udp://HOST:PORT`` is a live camera of known latency and jitter (plus ffmpeg's
and the network's own delay, which a calibration measures).  The stream's timestamps are
``n / fps``, as a camera's driver stamps its frames.  ``truth`` keeps (number, capture time,
time handed to ffmpeg) per frame sent.  Plain data only: nothing here imports rehearse.
"""

from __future__ import annotations

import random
import shutil
import subprocess
import threading
import time

import numpy as np

from . import DriverError

BITS = 12  # frame numbers up to 4095: over two minutes at 30 fps


def number_card(n: int, size: tuple[int, int] = (192, 96)) -> np.ndarray:
    """A BGR frame (``size`` = width, height) showing ``n`` in binary: one white or black column per bit,
    readable after lossy coding; a grey band below moves with ``n`` so the picture changes every frame."""
    w, h = size
    img = np.zeros((h, w, 3), np.uint8)
    col = w // BITS
    for b in range(BITS):
        if (n >> b) & 1:
            img[: h * 2 // 3, b * col:(b + 1) * col] = 255
    img[h * 2 // 3:, :] = 60
    x = (n * 4) % max(1, w - 8)
    img[h * 2 // 3:, x:x + 8] = 200
    return img


def read_number(image: np.ndarray) -> int:
    """The number a :func:`number_card` shows."""
    h, w = image.shape[:2]
    col = w // BITS
    top = image[: h * 2 // 3, : col * BITS].mean(axis=(0, 2)).reshape(BITS, col)[:, col // 4: col - col // 4]
    return sum(1 << b for b in range(BITS) if top[b].mean() > 128)


class StreamedCamera:
    """Streams ``frames`` frames (None: until :meth:`stop`) at ``fps`` to ``udp://host:port`` through ffmpeg."""

    def __init__(self, port: int, *, host: str = "127.0.0.1", fps: float = 30.0, size: tuple[int, int] = (192, 96),
                 latency_s: float = 0.0, jitter_s: float = 0.0, frames: int | None = None, seed: int = 0,
                 ffmpeg: str | None = None) -> None:
        self.url = f"udp://{host}:{port}?pkt_size=1316"
        self.fps, self.size, self.latency_s, self.jitter_s = float(fps), size, float(latency_s), float(jitter_s)
        self.frames = frames
        self._rng = random.Random(seed)
        found = ffmpeg or shutil.which("ffmpeg")
        if not found:
            raise DriverError("the simulated camera needs ffmpeg (not found)")
        self._ffmpeg: str = found
        self.truth: list[tuple[int, float, float]] = []
        self._stop = threading.Event()
        self._proc: subprocess.Popen | None = None
        self._thread: threading.Thread | None = None

    def start(self, t0: float | None = None) -> None:
        """Start ffmpeg and the frames: frame 0 is captured at Unix time ``t0`` (default: now)."""
        w, h = self.size
        self._proc = subprocess.Popen(
            [self._ffmpeg, "-hide_banner", "-loglevel", "error", "-f", "rawvideo", "-pix_fmt", "bgr24", "-s",
             f"{w}x{h}", "-framerate", f"{self.fps:g}", "-i", "-", "-c:v", "mpeg2video", "-g", "1", "-bf", "0",
             "-q:v", "3", "-flush_packets", "1", "-muxdelay", "0", "-f", "mpegts", self.url],
            stdin=subprocess.PIPE)
        self._t0 = time.time() if t0 is None else t0
        self._thread = threading.Thread(target=self._run, name="sim-stream-camera", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        assert self._proc is not None and self._proc.stdin is not None
        n = 0
        last_sent = 0.0
        try:
            while not self._stop.is_set() and (self.frames is None or n < self.frames):
                captured = self._t0 + n / self.fps
                send = max(captured + self.latency_s + self._rng.uniform(0.0, self.jitter_s), last_sent)
                wait = send - time.time()
                if wait > 0 and self._stop.wait(wait):
                    break
                self._proc.stdin.write(number_card(n, self.size).tobytes())
                self._proc.stdin.flush()
                last_sent = time.time()
                self.truth.append((n, captured, last_sent))
                n += 1
        except (BrokenPipeError, OSError):
            pass  # ffmpeg went away: the stream ends
        finally:
            try:
                self._proc.stdin.close()
            except OSError:
                pass

    def done(self, timeout_s: float) -> bool:
        """Wait until every frame was sent and ffmpeg has finished (``timeout_s``); True when it did."""
        if self._thread is not None:
            self._thread.join(timeout_s)
        if self._proc is None:
            return True
        try:
            self._proc.wait(timeout_s)
        except subprocess.TimeoutExpired:
            return False
        return True

    def stop(self) -> None:
        """Stop sending and stop ffmpeg (its own process, by its PID)."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(5)
        if self._proc is not None and self._proc.poll() is None:
            try:
                self._proc.wait(1)  # its input is closed: ffmpeg sends what it holds and ends
                return
            except subprocess.TimeoutExpired:
                pass
            self._proc.terminate()
            try:
                self._proc.wait(5)
            except subprocess.TimeoutExpired:
                self._proc.kill()
                self._proc.wait(5)

    def __enter__(self) -> StreamedCamera:
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()
