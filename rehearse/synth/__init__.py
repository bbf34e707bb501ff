"""Synthesis: the measure-synchronous motion graph, exact step sequencing, feedback to dancers and joins (paper section 5).

Every name loads on first use: ``import rehearse.synth`` (and so ``rehearse metrics --help``) costs nothing
until a name is used; :mod:`rehearse.synth.following` alone brings scipy.optimize (0.6 s).
"""

from __future__ import annotations

from .._lazy import lazy_exports

_EXPORTS = {
    **dict.fromkeys(("FollowError", "PathTooFast", "SpeedProblem", "blend_motions", "choose_variations", "follow_path", "path_speeds", "root_speeds", "stage_track", "turn_on_support", "wanted_locomotion",), ".following"),
    **dict.fromkeys(("BoundaryFeatures", "GraphError", "MotionGraph", "boundary_states", "component_of", "pairwise_distances",), ".graph"),
    **dict.fromkeys(("JoinError", "align_to", "join", "plant_contacts", "sequence_motion", "two_bone_ik",), ".joins"),
    **dict.fromkeys(("Feedback", "NoSequenceError", "SpecError", "SpecItem", "StepSequence", "explain", "locomotion_array", "nearest", "parse_spec", "sequence",), ".sequencing"),
    **dict.fromkeys(("Synthesis", "SynthesisError", "synthesize",), ".synthesis"),
    **dict.fromkeys(("VariationError", "crowd_copies", "recombine", "scale_upper_body", "time_warp", "upper_body_joints", "vary",), ".variation"),
}

TYPE_CHECKING = False  # type checkers read it as True; importing typing would cost ~6 ms
if TYPE_CHECKING:
    from .following import (
        FollowError,
        PathTooFast,
        SpeedProblem,
        blend_motions,
        choose_variations,
        follow_path,
        path_speeds,
        root_speeds,
        stage_track,
        turn_on_support,
        wanted_locomotion,
    )
    from .graph import BoundaryFeatures, GraphError, MotionGraph, boundary_states, component_of, pairwise_distances
    from .joins import JoinError, align_to, join, plant_contacts, sequence_motion, two_bone_ik
    from .sequencing import (
        Feedback,
        NoSequenceError,
        SpecError,
        SpecItem,
        StepSequence,
        explain,
        locomotion_array,
        nearest,
        parse_spec,
        sequence,
    )
    from .synthesis import Synthesis, SynthesisError, synthesize
    from .variation import VariationError, crowd_copies, recombine, scale_upper_body, time_warp, upper_body_joints, vary

__all__ = [
    "FollowError", "PathTooFast", "SpeedProblem", "plant_contacts", "two_bone_ik", "blend_motions",
    "choose_variations", "follow_path", "locomotion_array", "path_speeds", "root_speeds", "stage_track",
    "turn_on_support", "wanted_locomotion", "VariationError", "crowd_copies", "recombine", "scale_upper_body",
    "time_warp", "upper_body_joints", "vary", "BoundaryFeatures", "Feedback", "GraphError", "JoinError",
    "MotionGraph", "NoSequenceError", "SpecError", "SpecItem", "StepSequence", "align_to", "boundary_states",
    "component_of", "explain", "join", "nearest", "pairwise_distances", "parse_spec", "sequence", "sequence_motion",
    "Synthesis", "SynthesisError", "synthesize",
]

__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)
