"""Quality measures of synthesized motion (issue 4): foot skate, join discontinuity, path error, beat alignment.

Every measure here is independent of the frame rate where the issue asks it to be
(speeds in cm/s or m/s from central differences), in metres on the stage, and
computed on arrays over all frames at once.  ``rehearse synth`` writes them into
``synth-report.json`` and ``rehearse metrics`` computes them again from a BVH file:
both go through these functions.

* **Foot skate** (:func:`foot_skate`): by the standard definition (PhysDiff, Yuan et al.
  2023; also the GMD and MDM evaluations), the horizontal speed between adjacent frames of
  each foot joint while it is in contact with the ground, contact read from *height alone*
  (within 2 % of body height of the joint's own lowest level), cm/s: median and p95 per
  dancer and per measure, the sliding share (grounded frames over 10 cm/s), never None.
  A foot that slides stays in the measure however fast it slides; the speed in the air of
  a walk's swing foot does not count.  The synthesis reports the same figures for the
  source clips as danced beside them.
* **Frame change**: per frame, the largest move of any joint since the previous
  frame (metres).  The join discontinuity at a measure boundary is the largest frame
  change into or out of the boundary frame.  It is compared with the **as-danced source
  p95**: the 95th percentile of the frame change of the clips that dancer uses, each
  retimed the way the show dances it (the same piecewise-linear resampling that puts a
  clip measure on a song measure, so the same speed factor, on the output frame grid).
  A take recorded at 94 bpm and danced at 138 moves ~1.47x as far per frame, joins or
  not, so the clips as recorded are no fair reference; their p95 (the **as-recorded
  source p95**, on their own frames) is reported beside it, with the speed factor
  (source measure length / song measure length).  The largest change within
  ``JOIN_WINDOW_S`` of the boundary is reported too, so a blend that only spreads a
  jump out shows.
* **Path error**: the root's ground position and facing at each measure end against
  the plan's target (x, y, facing) on the stage.
* **Beat alignment**: the frame where a clip's first measure starts against the
  song's measure start on the output frame grid.

Positions come from forward kinematics in single precision, as Blender computes them for
a viewer (within ~1e-6 of body height of double precision: far below the 0.1 cm/s and
millimetres reported).

Stage coordinates (rehearse.stage): x to stage left, y upstage, metres; facing is a
bearing, 0 = towards the audience (-y), positive turning to the dancer's left.  The
BVH's floor maps onto the stage as in :mod:`rehearse.synth.following`: with the ground
coordinates (g_a, g_b) of :func:`rehearse.library.locomotion.facing_angles` and the up
sign s, stage (x, y) = metres_per_unit * (s * g_b, -g_a), and the facing angle is the
bearing (for a y-up BVH: stage x = BVH x, stage y = -BVH z, facing +z faces the audience).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ..library.locomotion import facing_angles, facing_of_positions
from ..motion.contacts import find_feet
from ..motion.kinematics import Pose, forward_kinematics, skeleton_height
from ..motion.rotations import wrap_deg
from ..motion.skeleton import Motion
from ..music.timeline import TempoMap
from .following import on_stage

# Frames on each side of a measure boundary that a join may disturb, in seconds (the cross-fade reaches half of
# rehearse.synth.joins.DEFAULT_BLEND_S, 1/8 s, to each side of the seam in the clips' time).
JOIN_WINDOW_S = 0.15
# A person sprints at about 10 m/s; dancing on a stage stays far below this (the limit).
MAX_ROOT_SPEED = 6.0
# A foot joint is grounded within this share of the body's height above its own lowest level (2 %: 3.5 cm for a
# 1.75 m dancer); the share, not centimetres, so the test reads alike in any unit.
GROUND_SHARE = 0.02
# A grounded foot faster than this slides (cm/s); the sliding share counts grounded frames above it.
SLIDE_CM_S = 10.0
# The per-measure ceiling on the grounded-foot p95 (cm/s) for a measure the report calls followed.
FOLLOWED_P95_CM_S = 30.0
# Over this p95 (cm/s) a measure must be named on the console, in the report and in the record list.
NAMED_P95_CM_S = 50.0


@dataclass
class FootSkate:
    """Per frame and foot point (F x P: the joints of the left foot, then of the right, as
    :func:`rehearse.motion.contacts.find_feet` names them): horizontal speed (cm/s) and whether the point is
    grounded; ``side[p]`` is 0 for a left-foot point, 1 for a right one."""

    speed_cm_s: np.ndarray
    grounded: np.ndarray
    side: np.ndarray

    def stats(self, frames: slice | np.ndarray | None = None) -> dict:
        """Grounded-foot speed over ``frames`` (every foot point pooled): median and p95 (cm/s), the sliding
        share (grounded frames faster than :data:`SLIDE_CM_S`) and how many point-frames were grounded.

        A stretch with no grounded frame (a jump) has no speed to report: its figures are 0.0 with
        ``grounded_frames`` 0, never None, so no measure can hide behind a missing value."""
        s = self.speed_cm_s if frames is None else self.speed_cm_s[frames]
        g = self.grounded if frames is None else self.grounded[frames]
        v = s[g]
        if not v.size:
            return {"median_cm_s": 0.0, "p95_cm_s": 0.0, "sliding_share": 0.0, "grounded_frames": 0}
        return {"median_cm_s": float(np.median(v)), "p95_cm_s": float(np.percentile(v, 95)),
                "sliding_share": float(np.mean(v > SLIDE_CM_S)), "grounded_frames": int(v.size)}

    def median(self, frames: slice | np.ndarray | None = None) -> float:
        """Median grounded-foot speed over ``frames``, cm/s (0.0 where no foot is down)."""
        return self.stats(frames)["median_cm_s"]

    def per_measure(self, boundaries: np.ndarray) -> list[dict]:
        """:meth:`stats` of each measure between consecutive fractional-frame ``boundaries``."""
        b = np.clip(np.rint(np.asarray(boundaries)).astype(int), 0, len(self.speed_cm_s))
        return [self.stats(slice(b[k], b[k + 1])) for k in range(len(b) - 1)]


def _ground_axes(up: tuple[int, float]) -> tuple[int, int]:
    axis = up[0]
    return (axis + 1) % 3, (axis + 2) % 3


def _speed(points: np.ndarray, frame_time: float) -> np.ndarray:
    """Per frame speed (units/s) of points F x ... x d: central differences, one-sided at the ends."""
    n = points.shape[0]
    if n < 2:
        return np.zeros(points.shape[:-1])
    t = np.arange(n)
    lo, hi = np.maximum(t - 1, 0), np.minimum(t + 1, n - 1)
    span = ((hi - lo) * frame_time).reshape((-1,) + (1,) * (points.ndim - 2))
    return np.linalg.norm(points[hi] - points[lo], axis=-1) / span


def foot_skate(motion: Motion, *, metres_per_unit: float, up: tuple[int, float],
               pose: Pose | None = None) -> FootSkate:
    """Foot skating by the standard definition: the horizontal displacement between adjacent frames of each foot
    joint while it is in contact with the ground, as a speed (cm/s).

    Contact is read from height alone, as a viewer judges it: a foot joint is grounded while it is within
    :data:`GROUND_SHARE` of the body's height above its own lowest level in the motion (PhysDiff, Yuan et al.
    2023, section 5: "foot skating ... horizontal displacement of foot joints in contact with the ground, height
    below a threshold, between adjacent frames"; the same reading as the GMD and MDM evaluations).  No speed
    test decides contact, so a planted foot that slides cannot drop out of the measure by sliding fast.

    ``pose``: the motion's :func:`~rehearse.motion.kinematics.forward_kinematics` if already computed.
    """
    feet = find_feet(motion.skeleton)
    joints = [j for side in ("L", "R") for j in feet.joints[side]]
    side = np.array([0] * len(feet.joints["L"]) + [1] * len(feet.joints["R"]))
    pose = forward_kinematics(motion) if pose is None else pose
    pos = pose.positions[:, joints]
    a, b = _ground_axes(up)
    height = pos[..., up[0]] * up[1]
    body = skeleton_height(motion, up)
    grounded = height - height.min(axis=0, keepdims=True) <= GROUND_SHARE * body
    speed = np.zeros(height.shape)
    if motion.frame_count > 1:
        step = np.linalg.norm(np.diff(pos[..., [a, b]], axis=0), axis=-1) * metres_per_unit / motion.frame_time
        speed[1:] = step * 100.0
        speed[0] = speed[1]
    return FootSkate(speed, grounded, side)


def source_skate(motions: Sequence[Motion], *, metres_per_unit: float, up: tuple[int, float]) -> FootSkate:
    """:func:`foot_skate` of several motions (the source clips as danced) pooled into one."""
    parts = [foot_skate(m, metres_per_unit=metres_per_unit, up=up) for m in motions]
    if not parts:
        return FootSkate(np.zeros((0, 2)), np.zeros((0, 2), dtype=bool), np.array([0, 1]))
    return FootSkate(np.concatenate([p.speed_cm_s for p in parts]), np.concatenate([p.grounded for p in parts]),
                     parts[0].side)


SKATE_DEFINITION = ("horizontal speed of each foot joint between adjacent frames while it is within "
                    f"{GROUND_SHARE:.0%} of body height of its own lowest level (PhysDiff, Yuan et al. 2023; GMD; MDM)")


def skate_summary(skate: FootSkate, boundaries: np.ndarray) -> dict:
    """The foot-skate figures of a report: the whole motion's median, p95 and sliding share, and per measure
    between ``boundaries`` (fractional frames) the same with the grounded frame count."""
    whole = skate.stats()
    rows = skate.per_measure(boundaries)
    return {
        "foot_skate_cm_s": whole["median_cm_s"],
        "foot_skate_p95_cm_s": whole["p95_cm_s"],
        "sliding_share": whole["sliding_share"],
        "foot_skate_definition": SKATE_DEFINITION,
        "foot_skate_per_measure": rows,
        "foot_skate_per_measure_cm_s": [r["median_cm_s"] for r in rows],
        "grounded_share": float(skate.grounded.mean()) if skate.grounded.size else 0.0,
    }


def frame_change(positions: np.ndarray, metres_per_unit: float) -> np.ndarray:
    """Per frame t >= 1: the largest joint move (metres) from frame t-1 to t; F-1 values."""
    if positions.shape[0] < 2:
        return np.zeros(0)
    return np.linalg.norm(np.diff(positions, axis=0), axis=-1).max(axis=1) * metres_per_unit


def join_discontinuity(change: np.ndarray, boundaries: np.ndarray, window: int = 1) -> np.ndarray:
    """Per boundary (fractional output frame): the largest frame change within ``window`` frames of it (m).

    ``change[t - 1]`` is the move into frame t (as from :func:`frame_change`).  With the
    default ``window=1`` it is the moves into and out of the boundary frame: what a cut
    would make jump.  A wider window also sees a blend that spreads the jump out.
    """
    if change.size == 0:
        return np.zeros(len(boundaries))
    b = np.rint(np.asarray(boundaries, dtype=float)).astype(int)
    lo = np.clip(b - window, 0, change.size - 1)
    hi = np.clip(b + window, 1, change.size)
    # a running maximum over a variable window: small counts (one per measure), so one slice each
    return np.array([change[x:y].max() if y > x else 0.0 for x, y in zip(lo, hi, strict=True)])


def interior_change(change: np.ndarray, boundaries: np.ndarray, window: int) -> np.ndarray:
    """The frame changes at least ``window`` frames away from every boundary: the motion's own change."""
    t = np.arange(1, change.size + 1)
    b = np.asarray(boundaries, dtype=float)
    if b.size == 0:
        return change
    near = np.abs(t[:, None] - b[None, :]).min(axis=1) <= window
    return change[~near]


def root_speed(motion: Motion, *, metres_per_unit: float, positions: np.ndarray | None = None) -> np.ndarray:
    """Per frame speed of the root joint in 3D, m/s (central differences)."""
    pos = forward_kinematics(motion).positions if positions is None else positions
    return _speed(pos[:, motion.skeleton.roots[0]] * metres_per_unit, motion.frame_time)


def _facing(motion: Motion, up: tuple[int, float], pose: Pose | None) -> tuple[np.ndarray, np.ndarray]:
    """:func:`rehearse.library.locomotion.facing_angles` (ground position, unwrapped facing) from an FK ``pose``
    of the whole motion already at hand, or by its own FK."""
    got = None if pose is None else facing_of_positions(motion.skeleton, pose.positions, up)
    if got is None:  # no pose, or no legs (the root's own axis, which needs the rotations)
        return facing_angles(motion, up)[:2]
    return got[0], np.unwrap(got[1])


def stage_pose(motion: Motion, frames: np.ndarray, *, metres_per_unit: float,
               up: tuple[int, float], pose: Pose | None = None) -> np.ndarray:
    """The root on the stage at fractional ``frames``: K x 3 (x m, y m, bearing deg in [-180, 180)).

    ``pose``: the motion's FK (:func:`rehearse.motion.kinematics.forward_kinematics`) when already computed."""
    ground, yaw = _facing(motion, up, pose)
    idx = np.arange(motion.frame_count, dtype=float)
    f = np.clip(np.asarray(frames, dtype=float), 0, motion.frame_count - 1)
    xy = on_stage(np.interp(f, idx, ground[:, 0]), np.interp(f, idx, ground[:, 1]), up, metres_per_unit)
    bearing = np.degrees(np.interp(f, idx, yaw))
    return np.column_stack([xy, wrap_deg(bearing)])


def path_errors(pose: np.ndarray, targets: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Position error (m) and facing error (deg, absolute, shortest way) of poses K x 3 against targets K x 3."""
    pos = np.linalg.norm(pose[:, :2] - targets[:, :2], axis=1)
    turn = np.abs(wrap_deg(pose[:, 2] - targets[:, 2]))
    return pos, turn


def song_boundaries(tempo_map: TempoMap, fps: float, first: int = 1, last: int | None = None) -> np.ndarray:
    """Fractional output frames of the song's measure boundaries, measure ``first``'s start at frame 0.

    ``last`` (default the song's last measure) is included: the result has last - first + 2 values.
    """
    last = tempo_map.measure_count if last is None else last
    starts = np.asarray(tempo_map.measure_start_s(np.arange(first, last + 2)), dtype=float)
    return (starts - starts[0]) * fps


def alignment_frames(clip_starts: Sequence[float], measure_starts: Sequence[float]) -> np.ndarray:
    """Clip start frame minus the song's measure start frame, per clip (frames; 0 is on the beat)."""
    return np.asarray(clip_starts, dtype=float) - np.asarray(measure_starts, dtype=float)


def summarize(motion: Motion, boundaries: np.ndarray, *, metres_per_unit: float, up: tuple[int, float],
              targets: np.ndarray | None = None, source_change_p95: float | None = None) -> dict:
    """The measures of one dancer's motion as plain data (what ``rehearse metrics --json`` prints).

    ``boundaries``: fractional frames of every measure boundary; ``targets``: the plan's
    (x, y, bearing) at each boundary (measure 0's start first), or None; the reference
    frame change is ``source_change_p95`` (m) when given, else the motion's own change away
    from the boundaries.
    """
    # single precision, as Blender draws the motion: twice as fast, positions within ~1e-6 of body height
    fk = forward_kinematics(motion, dtype=np.float32)
    pos = fk.positions
    skate = foot_skate(motion, metres_per_unit=metres_per_unit, up=up, pose=fk)
    change = frame_change(pos, metres_per_unit)
    window = max(1, int(round(JOIN_WINDOW_S / motion.frame_time)))
    inner = np.asarray(boundaries)[1:-1]
    joins = join_discontinuity(change, inner)
    spread = join_discontinuity(change, inner, window)
    own = interior_change(change, np.asarray(boundaries), window)
    ref = source_change_p95 if source_change_p95 is not None else (
        float(np.percentile(own, 95)) if own.size else None)
    speed = root_speed(motion, metres_per_unit=metres_per_unit, positions=pos)
    out: dict = {
        "frames": motion.frame_count,
        "fps": motion.fps,
        "measures": len(boundaries) - 1,
        **skate_summary(skate, np.asarray(boundaries)),
        "join_discontinuity_m": [float(x) for x in joins],
        "join_discontinuity_max_m": float(joins.max()) if joins.size else 0.0,
        "join_window_max_m": [float(x) for x in spread],
        "reference_change_p95_m": ref,
        "reference": "the source clips as danced" if source_change_p95 is not None else "this motion away from the boundaries",
        "max_root_speed_m_s": float(speed.max()) if speed.size else 0.0,
        "root_speed_p999_m_s": float(np.percentile(speed, 99.9)) if speed.size else 0.0,
        "root_speed_limit_m_s": MAX_ROOT_SPEED,
    }
    if targets is not None:
        pose = stage_pose(motion, np.asarray(boundaries), metres_per_unit=metres_per_unit, up=up, pose=fk)
        err, turn = path_errors(pose, np.asarray(targets, dtype=float))
        out["path_error_m"] = [float(x) for x in err]
        out["path_error_max_m"] = float(err[1:].max()) if err.size > 1 else 0.0
        out["facing_error_deg"] = [float(x) for x in turn]
    return out
