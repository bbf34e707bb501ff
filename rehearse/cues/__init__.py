"""Cue list and clock-chased cue playback.

- the cue list itself is part of the show document (:mod:`rehearse.show.cues`: typed cues, numbers
  sorted numerically, never renumbered, errors naming the JSON path); its names are re-exported here.
- :mod:`.looks`: lighting looks, the fixture patch and fades.
- :mod:`.clocks`: internal, MIDI clock and MTC clock sources.
- :mod:`.playback`: the recording as the clock (played on an output device, or silent).
- :mod:`.player`: GO / back / stop / go-to / rate / blackout, look-ahead
  scheduling, and the log of every fired cue.
- :mod:`.outputs`: ``--out`` specifications to devices (real or simulated).
- :mod:`.headless`: scripted runs and :func:`run_demo_cues` for ``rehearse demo``.

The playback names load on first use from the package: :class:`Player`, :func:`run_headless`, ...
"""

from __future__ import annotations

from .._lazy import lazy_exports

# the show layer reads cues and defines their error (every module of this package raises it); the cue model's
# names are re-exported here as they are (the module is loaded for CueError anyway)
from ..show.cues import (
    Cue,
    CueError,
    CueList,
    FixtureLevel,
    FloorAction,
    FollowAction,
    LookAction,
    MscAction,
    OscAction,
    Trigger,
    cue_to_json,
    cues_from_json,
    number_key,
    parse_cue,
    parse_cues,
)

_EXPORTS = {
    **dict.fromkeys(("Player", "FireRecord"), ".player"),
    **dict.fromkeys(("InternalClock", "parse_clock"), ".clocks"),
    **dict.fromkeys(("PlaybackClock", "SilentPlaybackClock", "PlaybackError", "recording_clock"), ".playback"),
    **dict.fromkeys(("Outputs", "parse_outputs"), ".outputs"),
    **dict.fromkeys(("Fixture", "Universe", "default_patch", "load_rig"), ".looks"),
    **dict.fromkeys(("RunResult", "run_headless", "run_demo_cues", "default_demo_cues", "check_cues"), ".headless"),
}

TYPE_CHECKING = False  # type checkers read it as True; importing typing would cost ~6 ms
if TYPE_CHECKING:
    from .clocks import InternalClock, parse_clock
    from .headless import RunResult, check_cues, default_demo_cues, run_demo_cues, run_headless
    from .looks import Fixture, Universe, default_patch, load_rig
    from .outputs import Outputs, parse_outputs
    from .playback import PlaybackClock, PlaybackError, SilentPlaybackClock, recording_clock
    from .player import FireRecord, Player

__all__ = [
    "CueError", "CueList", "Cue", "Trigger", "LookAction", "MscAction", "OscAction", "FloorAction", "FollowAction",
    "FixtureLevel", "parse_cue", "parse_cues", "cues_from_json", "cue_to_json", "number_key", "Player", "FireRecord",
    "InternalClock", "parse_clock", "PlaybackClock", "SilentPlaybackClock", "PlaybackError", "recording_clock",
    "Outputs", "parse_outputs", "Fixture", "Universe", "default_patch", "load_rig", "RunResult", "run_headless",
    "run_demo_cues", "default_demo_cues", "check_cues",
]

__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)
