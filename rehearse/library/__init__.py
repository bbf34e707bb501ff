"""The step library: annotated whole-measure clips in a folder with a SQLite catalogue."""

from .annotations import Annotation, AnnotationError, parse_annotations
from .locomotion import MeasureLocomotion, measure_locomotion
from .steps import BUNDLED_BVH, BUNDLED_DANCE_TAKES, Clip, LibraryError, StepLibrary

__all__ = [
    "BUNDLED_BVH",
    "BUNDLED_DANCE_TAKES",
    "Annotation",
    "AnnotationError",
    "Clip",
    "LibraryError",
    "MeasureLocomotion",
    "StepLibrary",
    "measure_locomotion",
    "parse_annotations",
]
