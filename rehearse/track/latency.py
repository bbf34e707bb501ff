"""Camera latency measured by the rig itself: flash the lights, see when the camera sees them.

`rehearse track calibrate-latency --camera SOURCE --out dmx=...` turns the rig's fixtures (all of the
patch, or ``--fixture NAME``) to full and back to black a few times at known instants on the monotonic
clock, through the same outputs the cue player drives.  The camera is recorded meanwhile with
every frame stamped at its arrival (no latency correction).  Each flash is found as the step of the
frame brightness (mean grey level of the whole frame or of a region) across the midpoint between the
dark and the lit levels:

- a frame stands for the instant in the middle of its exposure; a flash that starts inside an exposure
  lights that frame partly, so the lit fraction of the first lit frame (and of the partly lit one before
  it) places the onset inside the frame period: ``onset = t_first + T/2 - (p_first + p_before) * T``
  on the frames' arrival clock (``T`` the frame interval, ``p`` the lit fractions).  A camera that
  samples an instant (no partial frames) has ``p = 1``: the onset is then known to a frame, uniformly,
  and the median over flashes scheduled at phases spread over the frame period takes the half frame out;
- the delay of a flash is that onset minus the instant the command reached the output; the median over
  the flashes is the camera's latency, robust to a flash the camera missed or a stray light.

The command instant is when the frame was handed to the output device: a device that refreshes on its
own clock (Enttec, Art-Net, sACN at ``--dmx-rate``) adds up to one refresh interval, and the fixture's
own response adds its time; both are part of what the camera sees late, and so of the latency stored.

The latency goes into the user's camera configuration (``$REHEARSE_CAMERA_CONFIG``, else
``$XDG_CONFIG_HOME/rehearse/camera.toml``, else ``~/.config/rehearse/camera.toml``)::

    [camera]
    latency_s = 0.0820      # seconds from the scene to its frame arriving
    measured = "2026-12-21T00:10:00+0000"
    method = "flash dmx"    # what flashed
    flashes = 8             # flashes that gave the estimate
    spread_s = 0.004        # their median absolute deviation
    fps = 30.0

and is taken off every later camera recording (`rehearse cues run --camera`, `rehearse record --camera`)
unless ``--camera-latency`` gives another.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from rehearse.drivers import set_realtime, user_config_file

from ..errors import RehearseError
from ..files import write_atomic
from ..footage import DriverClock
from ..tomltext import read_latency

CONFIG_NAME, CONFIG_ENV = "camera.toml", "REHEARSE_CAMERA_CONFIG"
MIN_STEP = 8.0  # grey levels between dark and lit below which no flash is seen (sensor noise is ≈ 1–3)


class LatencyError(RehearseError):
    """A camera latency that cannot be measured or stored (one line, says why)."""


@dataclass(frozen=True)
class LatencyCalibration:
    """A measured camera latency: ``latency_s`` (median, s), ``spread_s`` (median absolute deviation, s),
    ``flashes`` found of ``commanded``, the camera's frame rate ``fps`` and what flashed (``method``);
    ``delays_s`` each flash's delay (s), NaN for one the camera did not see."""

    latency_s: float
    spread_s: float
    flashes: int
    commanded: int
    fps: float
    method: str
    delays_s: tuple[float, ...] = ()


def config_path(path: str | Path | None = None) -> Path:
    """The user's camera configuration file (see the module docstring for the search order)."""
    return user_config_file(CONFIG_NAME, CONFIG_ENV, path)


def load_camera_latency(path: str | Path | None = None) -> float | None:
    """The calibrated camera latency (s) from the user's camera configuration, None when there is none."""
    return read_latency(config_path(path), "camera", LatencyError)


def camera_latency_or(given: float | None, path: str | Path | None = None) -> tuple[float, str]:
    """The latency (s) a camera recording takes off its frames and where it came from: ``given`` (the
    command's ``--camera-latency``) when not None, else the calibrated one, else 0."""
    if given is not None:
        if not math.isfinite(given) or abs(given) > 5:
            raise LatencyError(f"--camera-latency {given}: expected seconds between -5 and 5")
        return float(given), "--camera-latency"
    stored = load_camera_latency(path)
    if stored is None:
        return 0.0, "none calibrated (rehearse track calibrate-latency)"
    return stored, f"calibrated, {config_path(path)}"


def save_camera_latency(cal: LatencyCalibration, path: str | Path | None = None) -> Path:
    """Write ``cal`` as the ``[camera]`` table of the user's camera configuration (atomically); returns the path."""
    p = config_path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    write_atomic(p, latency_toml(cal).encode())
    return p


def latency_toml(cal: LatencyCalibration) -> str:
    """The camera configuration's text holding ``cal`` (see the module docstring)."""
    return ("# rehearse cameras: written by `rehearse track calibrate-latency` (see rehearse/track/latency.py)\n"
            "[camera]\n"
            f"latency_s = {cal.latency_s:.6f}          # seconds from the scene to its frame arriving\n"
            f'measured = "{time.strftime("%Y-%m-%dT%H:%M:%S%z")}"\n'
            f'method = "{cal.method}"\n'
            f"flashes = {cal.flashes}\n"
            f"spread_s = {cal.spread_s:.6f}\n"
            f"fps = {cal.fps:.3f}\n")


def brightness(image: np.ndarray, roi: tuple[int, int, int, int] | None = None) -> float:
    """Mean grey level (0–255) of a BGR or grey ``image``, or of its ``roi`` (x, y, width, height px)."""
    if roi is not None:
        x, y, w, h = roi
        image = image[y:y + h, x:x + w]
    if image.size == 0:
        raise LatencyError(f"--roi {roi}: the region is outside the {image.shape[1]}×{image.shape[0]} frame")
    return float(image.mean())


def flash_schedule(flashes: int, period_s: float, on_s: float, fps: float, seed: int = 0) -> np.ndarray:
    """Onsets (s from the first) of ``flashes`` flashes about ``period_s`` apart, each lit for ``on_s``.

    The onsets fall at phases spread evenly over the camera's frame period (shuffled), so an instant-sampling
    camera's whole-frame uncertainty averages out in the median instead of repeating one phase.
    """
    if flashes < 3:
        raise LatencyError(f"--flashes {flashes}: at least 3 are needed for a median")
    if not 0 < on_s < period_s:
        raise LatencyError(f"a flash of {on_s} s must be shorter than the {period_s} s between flashes")
    frame = 1.0 / fps
    phases = np.random.default_rng(seed).permutation(flashes) / flashes * frame
    return np.arange(flashes) * period_s + phases


def find_flashes(times_s: np.ndarray, levels: np.ndarray, commands_s: np.ndarray, on_s: float,
                 fps: float) -> np.ndarray:
    """Each flash's delay (s): its onset seen by the camera minus its command instant, NaN when not seen.

    ``times_s`` (F,) are the frames' arrival times and ``levels`` (F,) their brightness; ``commands_s`` (N,)
    the instants the lights were turned on (same clock), each lit for ``on_s``.  The dark level is the 10th
    percentile of all frames, the lit level the brightest frame after each command; see the module docstring
    for how the onset is placed.  A latency longer than the time between flashes is not found.
    """
    t, b = np.asarray(times_s, float), np.asarray(levels, float)
    frame = 1.0 / fps
    out = np.full(len(commands_s), np.nan)
    if len(t) < 3:
        return out
    lo = float(np.percentile(b, 10))  # the lights are off most of the time: the dark level
    for k, c in enumerate(np.asarray(commands_s, float)):
        nxt = commands_s[k + 1] if k + 1 < len(commands_s) else c + on_s + 1.0
        idx = np.nonzero((t >= c) & (t < nxt))[0]  # the camera may be late by up to the gap between flashes
        if len(idx) < 2:
            continue
        hi = float(np.max(b[idx]))
        if hi - lo < MIN_STEP:
            continue
        frac = np.clip((b - lo) / (hi - lo), 0.0, 1.0)
        # the first rising edge after the command: a late camera may still show the last flash's end
        rising = [i for i in idx if i >= 1 and frac[i] >= 0.5 and frac[i - 1] < 0.5]
        if not rising:
            continue
        first = int(rising[0])
        before = frac[first - 1] if frac[first - 1] > 0.05 else 0.0  # dark-frame noise is not the flash
        onset = t[first] + frame / 2 - (frac[first] + before) * frame
        out[k] = onset - c
    return out


def summarise(delays: np.ndarray, fps: float, method: str) -> LatencyCalibration:
    """The median of the seen delays as a :class:`LatencyCalibration`; LatencyError with fewer than 3 seen."""
    d = np.asarray(delays, float)
    seen = d[np.isfinite(d)]
    if len(seen) < 3:
        raise LatencyError(f"the camera saw {len(seen)} of {len(d)} flashes: point it at the lights (or give "
                           "--roi X,Y,W,H where they are) and check the --out and --fixture that flash them")
    med = float(np.median(seen))
    return LatencyCalibration(med, float(np.median(np.abs(seen - med))), len(seen), len(d), fps, method,
                              tuple(float(x) for x in d))


class DmxFlasher:
    """Turns fixtures of a DMX output full white and back to black; each call returns the instant
    (``time.monotonic()``) the frame was handed to the device (just before the call)."""

    def __init__(self, device, on: dict[int, int], off: dict[int, int]) -> None:
        """``device``: a started DMX device (``set_channels``); ``on``/``off``: channel (1-based) -> value."""
        self.device = device
        lo = min(on)
        self.first = lo
        width = max(on) - lo + 1
        self._on, self._off = bytearray(width), bytearray(width)
        for ch, v in on.items():
            self._on[ch - lo] = v
        for ch, v in off.items():
            self._off[ch - lo] = v

    def changing(self) -> list[int]:
        """The channels (1-based) a flash changes: what a camera sees come on."""
        return [self.first + k for k, (a, b) in enumerate(zip(self._on, self._off, strict=True)) if a != b]

    def set(self, lit: bool) -> float:
        # the instant before the call: the light cannot change earlier, and a thread switch inside the call
        # (Python hands the interpreter to another thread every 5 ms) must not make the command look later
        t = time.monotonic()
        self.device.set_channels(bytes(self._on if lit else self._off), self.first)
        return t


def fixture_flasher(device, patch: dict, names: list[str] | None = None) -> DmxFlasher:
    """A :class:`DmxFlasher` for the fixtures ``names`` of ``patch`` (default every fixture with an intensity)."""
    chosen = list(patch) if not names else names
    missing = [n for n in chosen if n not in patch]
    if missing:
        raise LatencyError(f"--fixture {', '.join(missing)}: not in the patch ({', '.join(sorted(patch)[:8])})")
    on: dict[int, int] = {}
    off: dict[int, int] = {}
    for n in chosen:
        fx = patch[n]
        if "intensity" not in fx.parameters:
            continue
        on |= fx.channels_for({"intensity": 1.0, "colour": "#ffffff"}, {"intensity", "colour"})
        off |= fx.channels_for({"intensity": 0.0, "colour": "#ffffff"}, {"intensity", "colour"})
    if not on:
        raise LatencyError(f"fixtures {', '.join(chosen)} have no intensity or colour to flash")
    return DmxFlasher(device, on, off)


class FrameLevels:
    """Reads ``frames`` (an iterator of ``(time_s, image)``) on its own thread, keeping each frame's time and
    brightness (not the image), until :meth:`stop`."""

    def __init__(self, frames: Iterator[tuple[float, np.ndarray]], roi: tuple[int, int, int, int] | None = None):
        self.times: list[float] = []
        self.levels: list[float] = []
        self.error: BaseException | None = None
        self._frames, self._roi = frames, roi
        self._stop = threading.Event()
        self._first = threading.Event()
        self._thread = threading.Thread(target=self._run, name="latency-frames", daemon=True)

    def start(self) -> FrameLevels:
        self._thread.start()
        return self

    def _run(self) -> None:
        set_realtime(10)  # as the show-clock recorder's grab thread: the frames are stamped the same way
        try:
            for t, img in self._frames:
                self.levels.append(brightness(img, self._roi))
                self.times.append(t)
                self._first.set()
                if self._stop.is_set():
                    break
        except BaseException as exc:  # noqa: BLE001 - handed to the caller, which names the camera
            self.error = exc
        finally:
            self._first.set()

    def wait_first(self, timeout_s: float) -> bool:
        """Whether a first frame (or the end of the source) came within ``timeout_s``."""
        return self._first.wait(timeout_s) and bool(self.times)

    def stop(self, timeout_s: float = 2.0) -> None:
        self._stop.set()
        self._thread.join(timeout_s)


def camera_frames(camera) -> Iterator[tuple[float, np.ndarray]]:
    """``(capture time_s on time.monotonic, image)`` of a :class:`~rehearse.drivers.camera.Camera`'s frames, stamped
    as a show-clock recording stamps them (:class:`~rehearse.footage.DriverClock`) with no latency taken off."""
    mapping = DriverClock()
    for frame in camera.frames():
        yield mapping.capture(frame.time_s, time.monotonic()), frame.image


def run_flashes(flasher: DmxFlasher, schedule_s: np.ndarray, on_s: float,
                sleep: Callable[[float], None] = time.sleep) -> np.ndarray:
    """Flash at ``schedule_s`` (s from now), each lit ``on_s``; returns the command instants (monotonic s)."""
    t0 = time.monotonic()
    commands = np.empty(len(schedule_s))
    for k, at in enumerate(schedule_s):
        _sleep_until(t0 + at, sleep)
        commands[k] = flasher.set(True)
        _sleep_until(t0 + at + on_s, sleep)
        flasher.set(False)
    return commands


def _sleep_until(deadline: float, sleep: Callable[[float], None]) -> None:
    while (left := deadline - time.monotonic()) > 0:
        sleep(min(left, 0.05))


def calibrate(frames: Iterator[tuple[float, np.ndarray]], flasher: DmxFlasher, fps: float, *, flashes: int = 8,
              period_s: float = 0.6, on_s: float = 0.25, roi: tuple[int, int, int, int] | None = None,
              settle_s: float = 0.4, tail_s: float = 0.8, method: str = "flash dmx") -> LatencyCalibration:
    """Flash ``flashes`` times while reading ``frames`` (``(arrival time_s on time.monotonic, image)``, from a
    camera of ``fps`` frames a second); returns the median delay from command to frame.

    ``settle_s`` of dark frames come first (the dark level), ``tail_s`` after the last flash (a late camera's
    frames of it).  LatencyError when the camera gives no frames or sees fewer than 3 flashes.
    """
    flasher.set(False)
    levels = FrameLevels(frames, roi).start()
    try:
        if not levels.wait_first(5.0):
            if levels.error is not None:
                raise LatencyError(f"the camera failed: {levels.error}")
            raise LatencyError("the camera gave no frame within 5 s")
        time.sleep(settle_s)
        commands = run_flashes(flasher, flash_schedule(flashes, period_s, on_s, fps), on_s)
        time.sleep(tail_s)
    finally:
        flasher.set(False)
        levels.stop()
    if levels.error is not None:
        raise LatencyError(f"the camera failed: {levels.error}")
    n = min(len(levels.times), len(levels.levels))
    delays = find_flashes(np.array(levels.times[:n]), np.array(levels.levels[:n]), commands, on_s, fps)
    return summarise(delays, fps, method)
