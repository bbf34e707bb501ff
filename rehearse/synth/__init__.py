"""Synthesis: the measure-synchronous motion graph, exact step sequencing and feedback to dancers (paper section 5)."""

from .feedback import Feedback, explain
from .graph import BoundaryFeatures, GraphError, MotionGraph, boundary_states, component_of, pairwise_distances
from .sequencing import NoSequenceError, SpecError, SpecItem, StepSequence, nearest, parse_spec, sequence

__all__ = [
    "BoundaryFeatures", "Feedback", "GraphError", "MotionGraph", "NoSequenceError", "StepSequence", "SpecError",
    "SpecItem", "boundary_states", "component_of", "explain", "nearest", "pairwise_distances", "parse_spec",
    "sequence",
]
