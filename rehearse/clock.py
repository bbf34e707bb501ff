"""The show clock: what every source of song time answers, whoever drives it.

Six classes are show clocks: :class:`~rehearse.cues.clocks.InternalClock` (the monotonic clock through a
rate), :class:`~rehearse.cues.clocks.MidiClockSource` and :class:`~rehearse.cues.clocks.MtcSource` (chasing
an incoming MIDI clock or time code), :class:`~rehearse.record.metronome.NoteClickSource` (a drum
machine's click played as notes), :class:`~rehearse.cues.playback.PlaybackClock` and
:class:`~rehearse.cues.playback.SilentPlaybackClock` (the recording's playback position).  The cue
player, the show video's stamping, the tap recorder and the take recorder use them only through
:class:`Clock`, so any of them can drive any of those.

Times: ``t`` arguments are ``time.monotonic()`` seconds; song times are seconds from the song's start.
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable


@runtime_checkable
class ClockHealth(Protocol):
    """A clock's state for the operator's screen (the drivers' ``Health`` and the playback clocks' alike)."""

    @property
    def state(self) -> str:
        """``ok``, ``down`` or ``off``."""
        ...

    @property
    def detail(self) -> str:
        """Why, in a few words (the port listened on, the error)."""
        ...

    def line(self) -> str:
        """One line for the screen's device list."""
        ...


@runtime_checkable
class Clock(Protocol):
    """A source of song time: where the music is at a monotonic instant, and when it will be somewhere.

    Who moves the music decides what the commands do: the internal clock obeys all of them; a clock
    that chases a sender (MIDI, time code, a drum machine) or plays a recording refuses a rate it cannot
    follow (raising) and leaves a locate or stop to the sender where it has no transport of its own.
    """

    @property
    def name(self) -> str:
        """What the clock is (``internal``, ``midi``, ``mtc``, ``notes``, ``audio``, ``audio-silent``)."""
        ...

    @property
    def running(self) -> bool:
        """True while song time advances (started, locked to its sender, playing)."""
        ...

    @property
    def rate(self) -> float:
        """Song seconds per monotonic second it is expected to run at (1.0 for the song's tempo)."""
        ...

    @property
    def health(self) -> ClockHealth:
        """Its state for the operator's screen."""
        ...

    def start(self, t: float | None = None) -> None:
        """Let song time run from monotonic ``t`` (default now); a chasing clock starts listening."""
        ...

    def stop(self, t: float | None = None) -> None:
        """Hold song time where it is at monotonic ``t`` (default now)."""
        ...

    def locate(self, song_s: float, t: float | None = None) -> None:
        """Move the music to ``song_s`` seconds at monotonic ``t`` (default now)."""
        ...

    def set_rate(self, rate: float, t: float | None = None) -> None:
        """Run at ``rate`` (1.0 = 100 %) from monotonic ``t``; raises when the clock cannot."""
        ...

    def now(self, t: float) -> float | None:
        """Song seconds at monotonic ``t``, or None while there is no position (no time code locked)."""
        ...

    def wall_at(self, song_s: float) -> float | None:
        """The monotonic time at which the song reaches ``song_s`` at the present speed; None when stopped."""
        ...

    def close(self) -> None:
        """Let go of the port, the output device or the thread."""
        ...
