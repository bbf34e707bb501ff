"""Group motion on the 2D stage: formations, matching, paths, rules, plan, feasibility.

Conventions used everywhere in this package
-------------------------------------------
* Positions are metres on the stage floor.  The origin is centre stage on the
  front (downstage) edge; ``x`` grows towards stage left (the dancers' left when
  they face the audience, house right), ``y`` grows upstage.  The stage is
  ``x in [-width/2, width/2]``, ``y in [0, depth]``; wings lie beyond ``|x| = width/2``.
* Facing and every other angle (arc ends, V direction, rotations) is a
  *bearing* in degrees seen from above: 0 = facing the audience (-y),
  90 = facing stage left (+x), 180 = facing upstage (+y), -90 = facing stage
  right (-x).  Positive angles turn the dancer to their own left (counter-
  clockwise seen from above).  The unit vector of bearing ``b`` is
  ``(sin b, -cos b)``; angles are reported in ``[-180, 180)``.
* Time is measures of the song; a segment's ``measures: [first, last]`` runs from
  the downbeat of ``first`` to the end of ``last`` (inclusive).

Public API (nothing heavy is imported here: ``from rehearse.stage import evaluate, layout``
loads each name on first use)
-------------------------------------------------------------------------------------------
* :func:`rehearse.stage.plan.evaluate` ``(show, fps=30, limits=None) -> Plan``: the
  plan of a show; ``Plan.positions`` (F, n, 2) m, ``Plan.facing`` (F, n) deg at
  ``Plan.times`` (F,) s, ``Plan.at(seconds)``, ``Plan.at_measure_end(m)``,
  ``Plan.warnings``; :func:`~rehearse.stage.plan.plan_json` (the CLI contract, and
  ``stored=True`` for the show's plan) and :func:`~rehearse.stage.plan.plan_from_json`.
* :func:`rehearse.stage.formations.layout` ``(formation, count) -> Marks``; the show's typed
  :class:`~rehearse.show.model.Formation` and :class:`~rehearse.show.model.Segment` are the stage's
  (``show.formations``, ``show.segments``), with
  :func:`rehearse.stage.document.formation_from_positions` for an arrangement saved as a formation.
* :func:`rehearse.stage.matching.match` ``(start, marks, mode, allowed) -> Assignment``.
* :func:`rehearse.stage.avoidance.steer`, :func:`rehearse.stage.rules.simulate`,
  :func:`rehearse.stage.trajectories.group_along_path`: the motion pieces on arrays.
* :func:`rehearse.stage.choreography.demo_group_motion` (the demo's formations and segments); the pictures and
  video of a plan are :mod:`rehearse.render`'s (``render``, ``write_video``, ``write_group_motion_outputs``).
"""

from __future__ import annotations

from .._lazy import lazy_exports

_EXPORTS = {
    **dict.fromkeys(("Plan", "evaluate", "plan_json", "plan_from_json"), ".plan"),
    **dict.fromkeys(("Limits",), ".feasibility"),
    **dict.fromkeys(("Formation", "Marks", "layout"), ".formations"),
    **dict.fromkeys(("Assignment", "match"), ".matching"),
    **dict.fromkeys(("Rule", "simulate"), ".rules"),
    **dict.fromkeys(("group_along_path",), ".trajectories"),
    **dict.fromkeys(("Steering", "steer"), ".avoidance"),
    **dict.fromkeys((
        "Segment", "formation_from_json", "formation_to_json", "formation_from_positions",
    ), ".document"),
    **dict.fromkeys(("StageError",), ".errors"),
    **dict.fromkeys(("demo_group_motion",), ".choreography"),
}

TYPE_CHECKING = False  # type checkers read it as True; importing typing would cost ~6 ms
if TYPE_CHECKING:
    from .avoidance import Steering, steer
    from .choreography import demo_group_motion
    from .document import Segment, formation_from_json, formation_from_positions, formation_to_json
    from .errors import StageError
    from .feasibility import Limits
    from .formations import Formation, Marks, layout
    from .matching import Assignment, match
    from .plan import Plan, evaluate, plan_from_json, plan_json
    from .rules import Rule, simulate
    from .trajectories import group_along_path

__all__ = [
    "Plan", "evaluate", "plan_json", "plan_from_json", "Limits", "Formation", "Marks", "layout", "Assignment",
    "match", "Rule", "simulate", "group_along_path", "Steering", "steer", "Segment", "formation_from_json",
    "formation_to_json", "formation_from_positions", "StageError", "demo_group_motion",
]

__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)
