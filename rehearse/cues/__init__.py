"""Cue list and clock-chased cue playback.

- :mod:`.cuelist`: the cue JSON of the show document as dataclasses (numbers
  sorted numerically, never renumbered), with errors naming the JSON path.
- :mod:`.looks`: lighting looks, the fixture patch and fades.
- :mod:`.clocks`: internal, MIDI clock and MTC clock sources.
- :mod:`.player`: GO / back / stop / go-to / rate / blackout, look-ahead
  scheduling, and the log of every fired cue.
- :mod:`.outputs`: ``--out`` specifications to devices (real or simulated).
- :mod:`.headless`: scripted runs and :func:`run_demo_cues` for ``rehearse demo``.

The main names load on first use from the package: :class:`CueList`, :func:`parse_cues`,
:class:`Player`, :func:`run_headless`, ...
"""

from __future__ import annotations

from .._lazy import lazy_exports
from ..errors import RehearseError


class CueError(RehearseError, ValueError):
    """A bad cue, cue list or playback request; the message names the JSON path or the cue number."""


# defined before the lazy names: every module of the package raises it (``from . import CueError``)
_EXPORTS = {
    **dict.fromkeys(("CueList", "Cue", "Trigger", "LookAction", "MscAction", "OscAction", "FloorAction",
                     "parse_cue", "parse_cues", "cue_to_json", "number_key"), ".cuelist"),
    **dict.fromkeys(("Player", "FireRecord"), ".player"),
    **dict.fromkeys(("InternalClock", "parse_clock"), ".clocks"),
    **dict.fromkeys(("Outputs", "parse_outputs"), ".outputs"),
    **dict.fromkeys(("Fixture", "Universe", "default_patch", "load_rig"), ".looks"),
    **dict.fromkeys(("RunResult", "run_headless", "run_demo_cues", "default_demo_cues", "check_cues"), ".headless"),
}

TYPE_CHECKING = False  # type checkers read it as True; importing typing would cost ~6 ms
if TYPE_CHECKING:
    from .clocks import InternalClock, parse_clock
    from .cuelist import (
        Cue,
        CueList,
        FloorAction,
        LookAction,
        MscAction,
        OscAction,
        Trigger,
        cue_to_json,
        number_key,
        parse_cue,
        parse_cues,
    )
    from .headless import RunResult, check_cues, default_demo_cues, run_demo_cues, run_headless
    from .looks import Fixture, Universe, default_patch, load_rig
    from .outputs import Outputs, parse_outputs
    from .player import FireRecord, Player

__all__ = [
    "CueError", "CueList", "Cue", "Trigger", "LookAction", "MscAction", "OscAction", "FloorAction", "parse_cue",
    "parse_cues", "cue_to_json", "number_key", "Player", "FireRecord", "InternalClock", "parse_clock", "Outputs",
    "parse_outputs", "Fixture", "Universe", "default_patch", "load_rig", "RunResult", "run_headless",
    "run_demo_cues", "default_demo_cues", "check_cues",
]

__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)
