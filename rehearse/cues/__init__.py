"""Cue list and clock-chased cue playback.

- :mod:`.cuelist`: the cue JSON of the show document as dataclasses (numbers
  sorted numerically, never renumbered), with errors naming the JSON path.
- :mod:`.looks`: lighting looks, the fixture patch and fades.
- :mod:`.clocks`: internal, MIDI clock and MTC clock sources.
- :mod:`.player`: GO / back / stop / go-to / rate / blackout, look-ahead
  scheduling, and the log of every fired cue.
- :mod:`.outputs`: ``--out`` specifications to devices (real or simulated).
- :mod:`.headless`: scripted runs and :func:`run_demo_cues` for ``rehearse demo``.
"""

from __future__ import annotations

from ..errors import RehearseError


class CueError(RehearseError, ValueError):
    """A bad cue, cue list or playback request; the message names the JSON path or the cue number."""
