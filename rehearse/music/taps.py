"""Taps on the downbeats: a person's grid for a recording (`rehearse timeline fix SONG --tap`).

Musicians set a DAW's grid by tapping: here the space bar on the downbeats of a few
measures, while the song plays (or while it plays elsewhere, started with the prompt:
``--no-play``).  Enter or q ends; Ctrl-C gives up.  The taps give the measure's length
(the median interval, with a skipped measure counted as two) and the first downbeat
(a least-squares line through the taps, which averages a person's +-30 ms); the
analysis's tatum gives the number of eighths in that measure, and so the meter,
unless the person names it.
"""

from __future__ import annotations

import os
import select
import sys
import time
from dataclasses import dataclass

import numpy as np

from ..errors import RehearseError
from .audio import load_audio
from .beats import METERS, analyse_file
from .playback import PlaybackClock, output_available

MIN_TAPS = 3  # two intervals: a measure length that is not one stray interval
END_KEYS = (b"\r", b"\n", b"q", b"Q")
TAP_KEYS = (b" ",)


class TapError(RehearseError):
    """Taps that do not make a grid (too few, not a steady measure)."""


@dataclass(frozen=True)
class TappedGrid:
    """What the taps say: meter, quarter notes per minute and the first downbeat (s into the song)."""

    meter: str
    bpm: float
    downbeat_s: float
    measure_s: float

    @property
    def text(self) -> str:
        return f"{self.meter} at {self.bpm:.1f} bpm, a downbeat at {self.downbeat_s:.3f} s (measure {self.measure_s:.3f} s)"


def taps_from_terminal(song: str, play: bool = True, fd: int | None = None, out=None,
                       timeout_s: float = 600.0) -> list[float]:
    """Song times (s) of the space-bar presses on terminal ``fd`` (default stdin) until Enter or q.

    With ``play`` the song plays on the default output and each press is placed at the
    sample being heard (PortAudio's output time); without it, time 0 is the moment the
    prompt is printed: start the song then.
    """
    import termios  # POSIX only: imported here so the module (and `timeline fix` without --tap) loads anywhere
    import tty

    fd = sys.stdin.fileno() if fd is None else fd
    out = out or sys.stderr
    if not os.isatty(fd):
        raise TapError("--tap reads the space bar from a terminal; stdin is not one")
    clock = None
    if play:
        if not output_available():
            raise TapError("--tap plays the song, but there is no audio output here: give --no-play and start "
                           "the song elsewhere when the prompt says go")
        clock = PlaybackClock(load_audio(song))
    old = termios.tcgetattr(fd)
    taps: list[float] = []
    try:
        tty.setcbreak(fd)
        out.write("tap the space bar on the downbeats (beat 1) of a few measures; Enter or q ends\n")
        out.write("go\n" if clock is None else "playing\n")
        out.flush()
        t0 = time.monotonic()
        if clock is not None:
            clock.start(t0)
        while True:
            ready, _, _ = select.select([fd], [], [], max(0.0, t0 + timeout_s - time.monotonic()))
            if not ready:
                break
            now = time.monotonic()
            data = os.read(fd, 64)
            if not data:
                break
            for b in (data[i:i + 1] for i in range(len(data))):
                if b in TAP_KEYS:
                    taps.append(clock.now(now) if clock is not None else now - t0)
                    out.write(f"tap {len(taps)} at {taps[-1]:.3f} s\n")
                    out.flush()
                elif b in END_KEYS:
                    return [t for t in taps if t is not None]
                elif b == b"\x03":
                    raise TapError("tapping given up (Ctrl-C)")
    finally:
        termios.tcsetattr(fd, termios.TCSADRAIN, old)
        if clock is not None:
            clock.stop()
    return [t for t in taps if t is not None]


def measure_from_taps(taps: list[float]) -> tuple[float, float]:
    """(first downbeat s, measure length s) from downbeat taps; a skipped measure counts as two."""
    t = np.sort(np.asarray(taps, dtype=float))
    if len(t) < MIN_TAPS:
        raise TapError(f"{len(t)} taps: tap at least {MIN_TAPS} downbeats")
    iv = np.diff(t)
    if np.any(iv < 0.2):
        raise TapError("two taps less than 0.2 s apart: tap only the downbeats, once each")
    period = float(np.min(iv)) if len(iv) < 3 else float(np.median(iv))
    n = np.round((t - t[0]) / period)
    if np.any(np.abs((t - t[0]) / period - n) > 0.25):
        raise TapError("the taps are not a steady measure: tap the downbeats of consecutive measures")
    slope, intercept = np.polyfit(n, t, 1)
    return float(intercept), float(slope)


def reading_from_taps(taps: list[float], meter: str | None = None, song: str | None = None) -> TappedGrid:
    """Meter, tempo and first downbeat from downbeat taps.

    With ``meter`` the tempo is its beats over the tapped measure; without it the
    song's analysed tatum (an eighth) says how many eighths the measure holds, and the
    meter of that length the analysis scores best is taken.
    """
    downbeat, measure = measure_from_taps(taps)
    if meter is None:
        if song is None:
            raise TapError("taps alone do not say the meter: give --meter A/B")
        res = analyse_file(song)
        eighths = int(round(measure * res.tatum_bpm / 60.0))
        same = [name for name in METERS if METERS[name][0] == eighths and " " not in name]
        if not same:
            raise TapError(f"the tapped measure ({measure:.2f} s) holds about {eighths} eighths at the song's "
                           f"{res.tatum_bpm:.0f} per minute, no meter we know: give --meter A/B")
        scored: dict[str, float] = {}
        for r in res.readings:  # a meter may be read at two levels: its best
            scored[r.meter] = max(scored.get(r.meter, 0.0), r.probability)
        meter = max(same, key=lambda name: (scored.get(name, 0.0), name == res.meter, -same.index(name)))
    if meter not in METERS:
        raise TapError(f"meter {meter}: taps know {', '.join(k for k in METERS if ' ' not in k)}")
    _, num, den, _, _ = METERS[meter]
    quarters = num * 4.0 / den
    return TappedGrid(meter, 60.0 * quarters / measure, max(0.0, downbeat), measure)
