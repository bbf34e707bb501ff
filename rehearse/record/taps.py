"""Taps on the downbeats, read from a terminal while the song plays (`rehearse timeline fix SONG --tap`).

The space bar on the downbeats of a few measures, while the song plays on the default
output (or elsewhere, started when the prompt says go: ``--no-play``); Enter or q ends,
Ctrl-C gives up.  :mod:`rehearse.music.taps` turns the taps into a grid and a meter.
"""

from __future__ import annotations

import os
import select
import sys
import time
from typing import TextIO

from ..cues.playback import PlaybackClock, SilentPlaybackClock, output_available, recording_clock
from ..music.taps import TapError

END_KEYS = (b"\r", b"\n", b"q", b"Q")
TAP_KEYS = (b" ",)


def taps_from_terminal(song: str, play: bool = True, fd: int | None = None, out=None,
                       timeout_s: float = 600.0) -> list[float]:
    """Song times (s) of the space-bar presses on terminal ``fd`` (default stdin) until Enter or q.

    With ``play`` the song plays on the default output and each press is placed at the
    sample being heard (PortAudio's output time); without it, time 0 is the moment the
    prompt is printed: start the song then.
    """
    fd = sys.stdin.fileno() if fd is None else fd
    if not os.isatty(fd):
        raise TapError("--tap reads the space bar from a terminal; stdin is not one")
    clock = None
    if play:
        if not output_available():
            raise TapError("--tap plays the song, but there is no audio output here: give --no-play and start "
                           "the song elsewhere when the prompt says go")
        clock = recording_clock(song)  # at the device's rate; a MIDI song is rendered first
    try:
        return _read_taps(fd, clock, out or sys.stderr, timeout_s)
    finally:
        if clock is not None:
            clock.close()  # the output stream too, not only the sound


def _read_taps(fd: int, clock: PlaybackClock | SilentPlaybackClock | None, out: TextIO, timeout_s: float) -> list[float]:
    """The presses on terminal ``fd`` in cbreak mode (restored after), timed on ``clock`` or from the prompt."""
    import termios  # POSIX only: imported here so the module (and `timeline fix` without --tap) loads anywhere
    import tty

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
            now = time.monotonic()
            data = os.read(fd, 64) if ready else b""
            if not data:  # the time is up, or the terminal closed
                return taps
            for b in (data[i:i + 1] for i in range(len(data))):
                if b in TAP_KEYS:
                    taps.append(clock.now(now) if clock is not None else now - t0)
                    out.write(f"tap {len(taps)} at {taps[-1]:.3f} s\n")
                    out.flush()
                elif b in END_KEYS:
                    return taps
                elif b == b"\x03":
                    raise TapError("tapping given up (Ctrl-C)")
    finally:
        termios.tcsetattr(fd, termios.TCSADRAIN, old)
        if clock is not None:
            clock.stop()
