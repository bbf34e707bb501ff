"""Every show clock is a :class:`rehearse.clock.Clock`: the cue player, the show video and the recorders can be
driven by any of them.  The list below is annotated ``list[Clock]``, so ``mypy tests/test_clock.py`` checks
each class against the Protocol's signatures; the tests check the same at run time, and what a clock that
has not started answers."""

from __future__ import annotations

import numpy as np
import pytest

from rehearse.clock import Clock, ClockHealth
from rehearse.cues.clocks import InternalClock, MidiClockSource, MtcSource
from rehearse.cues.playback import PlaybackClock, SilentPlaybackClock
from rehearse.drivers.audio_out import RecordingClock
from rehearse.drivers.midi import NoteClickDecoder
from rehearse.errors import RehearseError
from rehearse.footage import DriverClock
from rehearse.music.audio import Audio
from rehearse.music.timeline import TempoMap
from rehearse.record.metronome import NoteClickSource

TM = TempoMap.constant(120, measures=4)
SECOND = Audio(np.zeros(22_050, dtype=np.float32), 22_050, "silence")


def audible_clock_without_a_device() -> PlaybackClock:
    """A PlaybackClock as its constructor leaves it, less the output stream (CI machines have no sound card):
    its constructor checks the device, then runs the shared base's, which sets what a Clock answers from."""
    clock = PlaybackClock.__new__(PlaybackClock)
    RecordingClock.__init__(clock, SECOND.samples, SECOND.sr, "clock:audio")
    return clock


def every_clock() -> list[Clock]:
    return [
        InternalClock(),
        MidiClockSource(TM),
        MtcSource(offset_s=3600.0),
        NoteClickSource(NoteClickDecoder(), TM.grid().seconds, settle=2),
        SilentPlaybackClock(SECOND),
        audible_clock_without_a_device(),
    ]


@pytest.fixture
def clocks():
    made = every_clock()
    yield made
    for clock in made:
        if not isinstance(clock, PlaybackClock):  # it never opened the stream its close() closes
            clock.close()


def test_the_six_show_clocks_are_clocks(clocks):
    assert len({type(c) for c in clocks}) == 6
    for clock in clocks:
        assert isinstance(clock, Clock), type(clock).__name__
        assert isinstance(clock.health, ClockHealth), type(clock).__name__
        assert clock.name in ("internal", "midi", "mtc", "notes", "audio-silent", "audio")


def test_a_time_stamp_mapper_is_not_a_clock():
    """DriverClock maps a camera's stamps onto the monotonic clock: it has no song time, and isinstance says so."""
    assert not isinstance(DriverClock(), Clock)


def test_a_clock_that_has_not_started_schedules_nothing(clocks):
    """The player sleeps on ``wall_at``: a clock that is not running must not name an instant."""
    for clock in clocks:
        assert not clock.running, clock.name
        assert clock.wall_at(1.0) is None, clock.name
        assert clock.rate == 1.0, clock.name


def test_only_the_internal_clock_takes_a_rate(clocks):
    """The others follow a sender or a recording: a rate they cannot follow is refused, naming why."""
    for clock in clocks:
        if clock.name == "internal":
            clock.set_rate(1.5)
            assert clock.rate == 1.5
        else:
            with pytest.raises(RehearseError):
                clock.set_rate(1.5)
