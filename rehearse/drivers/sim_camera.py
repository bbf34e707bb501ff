"""A simulated camera of known latency and jitter, with OpenCV's capture surface (``read``/``get``/``release``).

Frame k shows the scene at ``t0 + k / fps`` (monotonic seconds, the middle of its exposure; ``t0`` is
the first read) and is handed out ``latency_s`` later plus a uniform random jitter in [0, ``jitter_s``)
(arrivals never go backwards, as a real driver keeps order); ``read`` blocks until then, as a live
camera does.  The scene is a function of the monotonic instant that returns a BGR image, so a frame can
be drawn after its instant from a device's recorded history: :func:`dmx_scene` is a stage lit by a
simulated DMX universe (:class:`drivers.sim.SimDmxUniverse`), bright while the given channels are up.
``exposure="frame"`` integrates the scene over the whole frame interval (a light that comes on halfway
through the exposure lights the frame halfway); ``"instant"`` samples one instant.

``truth`` keeps, per frame handed out, (scene instant, arrival instant): what a test or benchmark
compares a recording's stamps with.  Plain data only: nothing here imports rehearse.
"""

from __future__ import annotations

import bisect
import random
import threading
import time
from collections.abc import Callable, Sequence

import numpy as np

CAP_PROP_POS_MSEC, CAP_PROP_FPS, CAP_PROP_FRAME_WIDTH, CAP_PROP_FRAME_HEIGHT, CAP_PROP_FRAME_COUNT = 0, 5, 3, 4, 7


class SimCamera:
    """A live camera of ``fps`` frames a second showing ``scene(t)`` ``latency_s`` (+ jitter) late.

    ``frames``: how many frames before the source ends (None: until :meth:`release`).  ``clock`` and ``sleep``
    are the monotonic clock and its sleep (replaceable for tests that do not wait in real time).
    """

    def __init__(self, scene: Callable[[float], np.ndarray], fps: float = 30.0, latency_s: float = 0.08,
                 jitter_s: float = 0.0, *, exposure: str = "instant", frames: int | None = None, seed: int = 0,
                 clock: Callable[[], float] = time.monotonic, sleep: Callable[[float], None] = time.sleep) -> None:
        if exposure not in ("instant", "frame"):
            raise ValueError(f"exposure {exposure!r}: expected instant or frame")
        self.scene, self.fps, self.latency_s, self.jitter_s = scene, float(fps), float(latency_s), float(jitter_s)
        self.exposure, self.frames_left = exposure, frames
        self._rng = random.Random(seed)
        self._clock, self._sleep = clock, sleep
        self._t0: float | None = None
        self._k = 0
        self._last_arrival = -float("inf")
        self._released = threading.Event()
        self.truth: list[tuple[float, float]] = []
        self._size: tuple[int, int] | None = None

    def isOpened(self) -> bool:  # noqa: N802 - OpenCV's spelling
        return not self._released.is_set()

    def read(self) -> tuple[bool, np.ndarray | None]:
        """The next frame, once it has arrived: ``(True, image)``, or ``(False, None)`` at the end."""
        if self._released.is_set() or self.frames_left == 0:
            return False, None
        if self._t0 is None:
            self._t0 = self._clock()
        shown = self._t0 + self._k / self.fps
        arrival = max(shown + self.latency_s + self._rng.uniform(0.0, self.jitter_s), self._last_arrival)
        # drawn once its exposure is over and before it is handed out: drawing time is not latency
        if not self._wait_until(shown + 0.5 / self.fps if self.exposure == "frame" else shown):
            return False, None
        if self.exposure == "instant":
            img = self.scene(shown)
        else:  # the mean of 8 instants over the exposure: a light coming on mid-frame lights it part-way
            half = 0.5 / self.fps
            img = np.mean([self.scene(shown - half + (i + 0.5) / 8 * 2 * half) for i in range(8)], axis=0)
            img = np.clip(img + 0.5, 0, 255).astype(np.uint8)
        if not self._wait_until(arrival):
            return False, None
        self._k += 1
        self._last_arrival = arrival
        if self.frames_left is not None:
            self.frames_left -= 1
        self._size = (img.shape[1], img.shape[0])
        self.truth.append((shown, arrival))
        return True, img

    def _wait_until(self, t: float) -> bool:
        """Sleep until the monotonic instant ``t``; False when released meanwhile."""
        while (left := t - self._clock()) > 0:
            if self._released.is_set():
                return False
            self._sleep(min(left, 0.02))
        return not self._released.is_set()

    def get(self, prop: int) -> float:
        """OpenCV properties: the frame rate, the frame size once known; no stream clock, no frame count."""
        if prop == CAP_PROP_FPS:
            return self.fps
        if prop in (CAP_PROP_FRAME_WIDTH, CAP_PROP_FRAME_HEIGHT) and self._size:
            return float(self._size[0 if prop == CAP_PROP_FRAME_WIDTH else 1])
        return 0.0

    def release(self) -> None:
        self._released.set()


def dmx_scene(universe, channels: Sequence[int], size: tuple[int, int] = (64, 48), dark: int = 20,
              lit: int = 220, noise: float = 2.0, seed: int = 0) -> Callable[[float], np.ndarray]:
    """A scene lit by ``universe``'s ``channels`` (1-based): grey ``dark`` + (``lit`` - ``dark``) × the
    highest of their levels at the instant (from the universe's trace of changes), with sensor noise."""
    rng = np.random.default_rng(seed)
    chans = [c - 1 for c in channels]
    w, h = size

    def level(t: float) -> float:
        trace = universe.trace
        k = bisect.bisect_right([e.t for e in trace], t) - 1
        if k < 0:
            return 0.0
        frame = trace[k].frame
        return max(frame[c] for c in chans) / 255.0

    def scene(t: float) -> np.ndarray:
        grey = dark + (lit - dark) * level(t)
        img = np.full((h, w, 3), grey, np.float32) + rng.normal(0.0, noise, (h, w, 3)).astype(np.float32)
        return np.clip(img, 0, 255).astype(np.uint8)

    return scene
