"""Motion capture: skeleton, strict BVH read/write, forward kinematics, contacts, measures, beats.

The names most callers need::

    from rehearse.motion import read_bvh, write_bvh, forward_kinematics, cut_measures
"""

from .bvh import BVHError, format_bvh, parse_bvh, read_bvh, write_bvh
from .contacts import Contacts, SupportPhase, find_feet, foot_contacts, single_support
from .kinematic_beats import BeatEstimate, estimate_beats
from .kinematics import Pose, forward_kinematics, metres_per_unit, rest_pose, skeleton_height, up_axis
from .resample import resample, sample_at
from .segmentation import MeasureClip, MeasureFrames, SegmentationError, cut_measures, measure_frames, sample_measures
from .skeleton import EndSite, Motion, Skeleton

__all__ = [
    "BVHError", "BeatEstimate", "Contacts", "EndSite", "MeasureClip", "MeasureFrames", "Motion", "Pose",
    "SegmentationError", "Skeleton", "SupportPhase", "cut_measures", "estimate_beats", "find_feet",
    "foot_contacts", "format_bvh", "forward_kinematics", "measure_frames", "metres_per_unit", "parse_bvh",
    "read_bvh", "resample", "rest_pose", "sample_at", "sample_measures", "single_support", "skeleton_height", "up_axis",
    "write_bvh",
]
