"""The show document: one versioned JSON file holding a whole dance show.

:func:`load_show` reads and validates one (errors name the file and the JSON path),
:func:`save_show` writes it atomically, :func:`new_show` makes one for a song.  Stage
positions in metres (origin centre stage on the front edge, x to stage left, y upstage),
time in measures of the song.  The steps, formations and segments are typed (:mod:`rehearse.show.model`),
and so are the cue list (:mod:`rehearse.show.cues`) and the stored plan (:mod:`rehearse.show.plan`).
Every name here loads on first use.
"""

from __future__ import annotations

from .._lazy import lazy_exports

_EXPORTS = {
    **dict.fromkeys((
        "Show", "Music", "Stage", "Wing", "Dancer", "Group", "ShowError", "SHOW_VERSION", "load_show", "loads_show", "save_show", "dumps_show", "new_show", "validate", "migrate",
    ), ".document"),
    **dict.fromkeys(("StepEntry", "Formation", "Shape", "Segment", "Rule"), ".model"),
    **dict.fromkeys(("Cue", "CueList", "CueError", "cues_from_json", "parse_cues"), ".cues"),
    **dict.fromkeys(("StoredPlan", "MeasureEnd", "PlanError"), ".plan"),
}

TYPE_CHECKING = False  # type checkers read it as True; importing typing would cost ~6 ms
if TYPE_CHECKING:
    from .cues import Cue, CueError, CueList, cues_from_json, parse_cues
    from .document import (
        SHOW_VERSION,
        Dancer,
        Group,
        Music,
        Show,
        ShowError,
        Stage,
        Wing,
        dumps_show,
        load_show,
        loads_show,
        migrate,
        new_show,
        save_show,
        validate,
    )
    from .model import Formation, Rule, Segment, Shape, StepEntry
    from .plan import MeasureEnd, PlanError, StoredPlan

__all__ = [
    "Show", "Music", "Stage", "Wing", "Dancer", "Group", "ShowError", "SHOW_VERSION", "load_show", "loads_show",
    "save_show", "dumps_show", "new_show", "validate", "migrate", "StepEntry", "Formation", "Shape", "Segment", "Rule",
    "Cue", "CueList", "CueError", "cues_from_json", "parse_cues", "StoredPlan", "MeasureEnd", "PlanError",
]

__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)
