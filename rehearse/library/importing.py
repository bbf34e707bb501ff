"""Where a take lies on a clock before the library cuts it into measures: a steady click's tempo and meter,
or the beat found in the motion itself (tempo, phase, or both).

A take danced to a song uses the song's tempo map as it is; :func:`take_clock` makes the tempo map of a
take danced to a click (or to a beat it carries), long enough for the whole take, and the record of how
the timing was given that the library keeps with the take (``clock``: shown by `rehearse library show`).
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass
from typing import Any

from ..motion.kinematic_beats import estimate_beats
from ..motion.skeleton import Motion
from ..music.timeline import TempoMap

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class ClickTiming:
    """The timing of a take danced to a steady pulse.

    ``bpm``: quarter notes per minute; ``offset_s``: where the take's first frame lies on the click's clock
    (its first downbeat at 0 s), in seconds.  With ``detect_beat`` either may be None: found from the motion.
    """

    meter: tuple[int, int] = (4, 4)
    bpm: float | None = None
    offset_s: float | None = None
    detect_beat: bool = False


def take_clock(motion: Motion, timing: ClickTiming) -> tuple[TempoMap, float, dict[str, Any]]:
    """(TempoMap covering the take, the take's start on it in s, the record of how the timing was given)."""
    meter = timing.meter
    if timing.detect_beat:
        bpm, start, clock = _detected(motion, timing)
    else:
        if timing.bpm is None or timing.offset_s is None:
            raise ValueError("a click's timing needs bpm and offset_s (or detect_beat)")
        bpm, start = timing.bpm, timing.offset_s
        clock = {"bpm": bpm, "meter": f"{meter[0]}/{meter[1]}", "offset_s": start}
    measure_s = 240.0 / bpm * meter[0] / meter[1]
    measures = max(1, math.ceil((motion.duration_s + abs(start)) / measure_s) + 1)
    return TempoMap.constant(bpm, meter, measures, 0.0, source=f"--bpm {bpm:g}"), start, clock


def _detected(motion: Motion, timing: ClickTiming) -> tuple[float, float, dict[str, Any]]:
    """(quarter notes per minute, take start s, clock record) of the beat found in ``motion`` (a given bpm or
    offset fixes that part); the estimate and its confidence are logged."""
    meter = timing.meter
    pulse_bpm = None if timing.bpm is None else timing.bpm * meter[1] / 4
    first = None if timing.offset_s is None else -timing.offset_s
    est = estimate_beats(motion, bpm=pulse_bpm, first_beat_s=first)
    bpm = est.bpm * 4 / meter[1]  # the pulse is the meter's beat unit; TempoMap counts quarters
    start = -est.first_beat_s
    log.info(f"detected beat: {est.bpm:.2f} beats per minute, first beat {est.first_beat_s:.3f} s into the take, "
             f"confidence {est.confidence:.2f}")
    clock = {"detected": True, "bpm": bpm, "meter": f"{meter[0]}/{meter[1]}", "offset_s": start,
             "confidence": est.confidence}
    return bpm, start, clock
