"""Latency calibration: how late the mocap frames of a movement are, against the click that cued it.

The dancer jumps (or claps) on every beat of the click for a few measures.
Each beat's movement has one sharp instant: a landing is the peak of the
root's upward acceleration, a clap the moment the hands are closest.  Taken on
the song's clock from the frames' arrival (no latency correction), those
instants sit ``offset`` late on average; the median over the beats is robust to
a missed or early beat, and a parabola through the peak and its neighbours
gives it to a fraction of a frame.  The offset is stored as ``latency_s`` in
the user's record configuration and taken off every later take.

The user's record configuration is a TOML file: ``$REHEARSE_RECORD_CONFIG``,
else ``$XDG_CONFIG_HOME/rehearse/record.toml``, else
``~/.config/rehearse/record.toml``; ``rehearse record --config PATH`` picks
another.  It holds::

    [record]
    latency_s = 0.0375          # seconds from a movement to its frame arriving
    measured = "2026-12-14T21:55:00+0000"
    method = "jump"             # what the dancer did
    beats = 16                  # beats that gave the estimate
    spread_s = 0.002            # their median absolute deviation
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from rehearse.drivers import user_config_file

from ..errors import RehearseError
from ..files import write_atomic
from ..motion import Motion, forward_kinematics
from ..motion.kinematics import up_axis
from ..tomltext import read_latency


class CalibrationError(RehearseError):
    """A calibration that cannot be measured or stored (one line, says why)."""


def config_path(path: str | Path | None = None) -> Path:
    """The user's record configuration file (see the module docstring for the search order)."""
    return user_config_file("record.toml", "REHEARSE_RECORD_CONFIG", path)


def load_latency(path: str | Path | None = None) -> float | None:
    """The calibrated latency (s) from the user's record configuration, None when there is none."""
    return read_latency(config_path(path), "record", CalibrationError)


@dataclass(frozen=True)
class Calibration:
    """A measured offset: ``latency_s`` (median, s), ``spread_s`` (median absolute deviation), ``beats`` used."""

    latency_s: float
    spread_s: float
    beats: int
    method: str


def save_calibration(cal: Calibration, path: str | Path | None = None) -> Path:
    """Write ``cal`` into the ``[record]`` table of the user's record configuration (atomically); returns the path."""
    p = config_path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    text = ("# rehearse record: written by `rehearse record calibrate` (see rehearse/record/calibration.py)\n"
            "[record]\n"
            f"latency_s = {cal.latency_s:.6f}          # seconds from a movement to its frame arriving\n"
            f'measured = "{time.strftime("%Y-%m-%dT%H:%M:%S%z")}"\n'
            f'method = "{cal.method}"\n'
            f"beats = {cal.beats}\n"
            f"spread_s = {cal.spread_s:.6f}\n")
    write_atomic(p, text.encode())
    return p


def _hands(motion: Motion) -> tuple[int, int]:
    names = [n.lower() for n in motion.skeleton.names]
    left = [j for j, n in enumerate(names) if "hand" in n and (n.startswith("l") or "left" in n)]
    right = [j for j, n in enumerate(names) if "hand" in n and (n.startswith("r") or "right" in n)]
    if not left or not right:
        raise CalibrationError("clap: the skeleton has no joints named like left and right hands")
    return left[0], right[0]


def event_signal(motion: Motion, method: str = "jump") -> np.ndarray:
    """Per frame, a signal whose peak marks the instant of each beat's movement.

    ``jump``: the root's upward acceleration (peaks on landing); ``clap``: minus
    the distance between the hands (peaks when they meet).
    """
    pos = forward_kinematics(motion).positions
    if method == "jump":
        axis, sign = up_axis(motion)
        y = sign * pos[:, motion.skeleton.roots[0], axis]
        acc = np.zeros_like(y)
        acc[1:-1] = y[2:] - 2 * y[1:-1] + y[:-2]
        return acc
    if method == "clap":
        lh, rh = _hands(motion)
        return -np.linalg.norm(pos[:, lh] - pos[:, rh], axis=-1)
    raise CalibrationError(f"calibration method {method!r}: expected jump or clap")


def measure_offset(signal: np.ndarray, frame_time: float, take_start_s: float, beat_times_s: np.ndarray,
                   method: str = "jump") -> Calibration:
    """The median lateness (s) of each beat's movement peak against the beat (song clock, s).

    ``signal`` is per frame (from :func:`event_signal`); frame k is at song time
    ``take_start_s + k * frame_time``.  Each beat's peak is searched within half
    a beat of it and refined to a fraction of a frame by a parabola.
    """
    sig = np.asarray(signal, np.float64)
    n = len(sig)
    t_frames = take_start_s + np.arange(n) * frame_time
    beats = np.asarray(beat_times_s, np.float64)
    if len(beats) < 3:
        raise CalibrationError("calibration needs at least 3 beats of movement")
    half = 0.5 * float(np.median(np.diff(beats)))
    lo = np.searchsorted(t_frames, beats - half)
    hi = np.searchsorted(t_frames, beats + half)
    ok = (lo >= 1) & (hi <= n - 1) & (hi - lo >= 3)
    if ok.sum() < 3:
        raise CalibrationError(f"only {int(ok.sum())} beats lie inside the recorded frames; record more measures")
    offsets = []
    for a, b, beat in zip(lo[ok], hi[ok], beats[ok]):
        k = a + int(np.argmax(sig[a:b]))
        y0, y1, y2 = sig[k - 1], sig[k], sig[min(k + 1, n - 1)]
        den = y0 - 2 * y1 + y2
        frac = 0.5 * (y0 - y2) / den if den < 0 else 0.0
        offsets.append(t_frames[k] + float(np.clip(frac, -0.5, 0.5)) * frame_time - beat)
    off = np.array(offsets)
    med = float(np.median(off))
    return Calibration(med, float(np.median(np.abs(off - med))), len(off), method)
