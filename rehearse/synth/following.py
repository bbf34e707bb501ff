"""Following the planned path: each measure's end placed on its stage target (paper section 5.2.1-5.2.2).

Stage coordinates are those of :mod:`rehearse.stage`: metres on the floor, ``x``
towards stage left, ``y`` upstage, facing a *bearing* (here in radians) with 0 =
facing the audience (-y), positive turning the dancer to their own left
(counter-clockwise from above).  A motion's floor is mapped onto the stage so
that its facing angle (:func:`rehearse.library.locomotion.facing_angles`) *is*
the stage bearing: with the ground coordinates (g_a, g_b) of that function
(the two non-up axes in cyclic order after up; (z, x) for y-up) and the up sign
s, stage ``(x, y) = metres_per_unit * (s * g_b, -g_a)``.  For a y-up BVH that is
stage x = BVH x, stage y = -BVH z, and a dancer facing +z faces the audience
(the usual front view).  So the output BVH stands where the plan says without a
further transform.

:func:`follow_path` edits one dancer's joined motion:

1. ``start`` places the motion rigidly (turn about the vertical, slide on the
   floor) so its root at boundary 0 stands at ``start``.
2. Turns: the facing change each measure needs (target facing minus what the
   motion reaches by itself, the short way round) is added gradually over the
   measure's single-support frames (:func:`rehearse.motion.contacts.single_support`),
   each frame turning the whole body about its supporting foot so that foot stays
   where it is (the paper's figure 18).  What single support cannot carry at
   :data:`MAX_TURN_RATE` (or a measure without any) turns smoothly about the root.
3. Translation: what is left between where the root ends each measure and the
   *absolute* target is a correction at each boundary, interpolated by a C1
   cubic (Catmull-Rom) between boundaries, so no error is carried into the next
   measure and the added velocity has no jumps.

Only the root's floor translation and its yaw change; heights and every other
channel stay bit for bit.  Paths a body cannot dance raise :class:`PathTooFast`
naming the measures, what they need and what is possible.  The translation moves
the root under planted feet; :func:`rehearse.synth.joins.plant_contacts` afterwards
holds them on their footprints again.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import RehearseError
from ..library.locomotion import facing_angles, facing_of_positions
from ..motion import quaternions
from ..motion.contacts import Feet, find_feet, foot_contacts, ground_contacts, single_support
from ..motion.kinematics import Pose, forward_kinematics, up_axis
from ..motion.resample import sample_at
from ..motion.rotations import euler_to_matrix, matrix_to_euler, wrap_rad
from ..motion.skeleton import Motion
from .joins import (
    JoinError,
    _leg,
    _legs_fk,
    _root_columns,
    _rotation_groups,
    _turn_about_up,
    align_to,
    footprint_offsets,
)
from .sequencing import TURN_METRES_PER_DEG

# travelling faster than this cannot be danced (the stage planner's and config's default: a run is ~3 m/s)
DANCEABLE_SPEED = 3.0
# no frame of a dancer's root may move faster than this (a sprint is ~10 m/s, a dance never near it)
HUMAN_SPEED = 6.0
# the fastest turn added to a measure's own (a pirouette is ~2 turns/s; added turns should not look like one)
MAX_TURN_RATE = np.radians(270.0)


# The stride limit a dancer can do.  Travel the plan adds to a clip goes into its swings: each planted foot
# holds its footprint, and the hip may pass over it at most STANCE_SHIFT of the leg's length (hip to ankle)
# further than in the clip -- a stride lengthened by up to about 2 x STANCE_SHIFT leg lengths per step, as a
# dancer stretches a step without changing it.  A measure that would need more travels as far as that allows
# and is reported as limited.
STANCE_SHIFT = 0.5


@dataclass(frozen=True)
class LimitedMeasure:
    """A measure followed only as far as the stride limits allow: ``measure`` 1-based, the travel the plan adds
    to the clip's own there (``needed_m``), what was danced of it (``danced_m``), and how far from its mark the
    dancer ends it (``residual_m``, filled in once the edit is done)."""

    measure: int
    needed_m: float
    danced_m: float
    residual_m: float = 0.0

    def message(self) -> str:
        """The line a choreographer reads."""
        return (f"measure {self.measure}: the plan adds {self.needed_m:.2f} m to the step's own travel; with planted "
                f"feet {self.danced_m:.2f} m of it can be danced, so the dancer ends {self.residual_m:.2f} m off the mark")


@dataclass
class Following:
    """What :func:`follow_limited` made: the edited ``motion``, its ``residual`` per measure (m), its FK ``pose``
    (positions of the legs: root, hips and both feet with their End Sites, every other joint NaN; None without
    legs), the ground ``contacts`` (F x 2) its feet are planted on, and the measures followed only as far as
    the stride limits allow (``limited``)."""

    motion: Motion
    residual: np.ndarray
    pose: Pose | None
    contacts: np.ndarray | None
    limited: list[LimitedMeasure]


@dataclass(frozen=True)
class SpeedProblem:
    """One measure a path asks too much of: ``measure`` (1-based as the message shows it)."""

    measure: int
    distance_m: float
    duration_s: float
    needed_m_s: float  # the average speed the plan needs, or the edited root's peak speed
    limit_m_s: float
    peak: bool = False  # True: the edited root's fastest frame, not the plan's average

    def message(self) -> str:
        """The line a dancer or choreographer reads."""
        if self.peak:
            return (f"measure {self.measure}: the root would move at {self.needed_m_s:.1f} m/s at its fastest; "
                    f"a body reaches at most {self.limit_m_s:.0f} m/s: move the mark or give it more measures")
        more = max(2, int(np.ceil(self.needed_m_s / self.limit_m_s)))
        return (f"measure {self.measure}: {self.distance_m:.1f} m in one measure of {self.duration_s:.2f} s needs "
                f"{self.needed_m_s:.2f} m/s; at most ~{self.limit_m_s:.1f} m/s is danceable: move the mark "
                f"or give it {more} measures")


class FollowError(RehearseError, ValueError):
    """Input that cannot be followed: boundaries, targets or weights of the wrong shape or value."""


class PathTooFast(FollowError):
    """A planned path a dancer cannot follow; ``problems`` lists the measures (:class:`SpeedProblem`)."""

    def __init__(self, problems: list[SpeedProblem]) -> None:
        self.problems = problems
        shown = "; ".join(p.message() for p in problems[:3])
        more = f" (and {len(problems) - 3} more measures)" if len(problems) > 3 else ""
        super().__init__(shown + more)


# ---------------------------------------------------------------- stage frame


def _floor_axes(up: tuple[int, float]) -> tuple[int, int, float]:
    axis, sign = up
    return (axis + 1) % 3, (axis + 2) % 3, float(sign)


def on_stage(ga: np.ndarray, gb: np.ndarray, up: tuple[int, float], metres_per_unit: float) -> np.ndarray:
    """Stage (x, y) in metres (... x 2) of floor coordinates ``ga``, ``gb`` in file units (the two non-up axes in
    cyclic order after up, as :func:`rehearse.library.locomotion.facing_angles` gives them; see the module doc)."""
    return np.stack([up[1] * np.asarray(gb), -np.asarray(ga)], axis=-1) * metres_per_unit


def stage_track(motion: Motion, up: tuple[int, float], metres_per_unit: float) -> tuple[np.ndarray, np.ndarray]:
    """Per frame: the root's stage position (F x 2, metres) and facing bearing (F, radians, unwrapped)."""
    ground, ang, _ = facing_angles(motion, up)
    return on_stage(ground[:, 0], ground[:, 1], up, metres_per_unit), ang


def _rot2(angle: np.ndarray) -> np.ndarray:
    """2 x 2 counter-clockwise rotations (..., 2, 2)."""
    c, s = np.cos(angle), np.sin(angle)
    return np.stack([np.stack([c, -s], -1), np.stack([s, c], -1)], -2)


def _measure_frames(boundaries: np.ndarray, frames: int) -> np.ndarray:
    raw = np.asarray(boundaries, dtype=np.float64)
    if raw.ndim != 1 or raw.size < 2:
        raise FollowError("boundaries: need at least two measure boundaries (start and end)")
    if raw[0] < -1 or raw[-1] > frames:
        raise FollowError(f"boundaries {raw[0]:g}..{raw[-1]:g} fall outside the motion's {frames} frames")
    # a joined motion ends on the frame at or before its last (fractional) boundary: the nearest frame there is
    b = np.clip(np.rint(raw).astype(np.intp), 0, frames - 1)
    if np.any(np.diff(b) <= 0):
        raise FollowError("boundaries must increase by at least one frame per measure")
    return b


def root_speeds(xy: np.ndarray, frame_time: float) -> np.ndarray:
    """Horizontal speed (m/s) per frame of a stage track (F x 2 metres, from :func:`stage_track`), central differences."""
    n = len(xy)
    speed = np.zeros(n)
    if n > 2:
        speed[1:-1] = np.linalg.norm(xy[2:] - xy[:-2], axis=1) / (2 * frame_time)
        speed[0], speed[-1] = speed[1], speed[-2]
    elif n == 2:
        speed[:] = np.linalg.norm(xy[1] - xy[0]) / frame_time
    return speed


def path_speeds(start: np.ndarray, targets: np.ndarray, boundaries: np.ndarray, frame_time: float) -> np.ndarray:
    """Average speed (m/s) each measure of the plan asks for: straight distance between marks over its duration.

    ``boundaries`` in frames; :func:`follow_path` checks this on the nearest whole frames.
    """
    pts = np.vstack([np.asarray(start, dtype=np.float64)[None, :2], np.asarray(targets, dtype=np.float64)[:, :2]])
    dur = np.diff(np.asarray(boundaries, dtype=np.float64)) * frame_time
    return np.linalg.norm(np.diff(pts, axis=0), axis=1) / dur


def wanted_locomotion(start: np.ndarray, targets: np.ndarray) -> np.ndarray:
    """Per measure (M x 3): forward and leftward metres in the facing at its start, and turn in degrees.

    The same reading as :class:`rehearse.library.locomotion.MeasureLocomotion`, so the
    plan can be compared with clips' ``(forward_m, left_m, turn_deg)``.
    """
    poses = np.vstack([np.asarray(start, dtype=np.float64)[None], np.asarray(targets, dtype=np.float64)])
    d = np.diff(poses[:, :2], axis=0)
    th = poses[:-1, 2]
    fwd = np.stack([np.sin(th), -np.cos(th)], 1)  # bearing -> stage direction
    left = np.stack([np.cos(th), np.sin(th)], 1)  # the facing turned a quarter to the dancer's left
    turn = np.degrees(wrap_rad(np.diff(poses[:, 2])))
    return np.stack([np.sum(d * fwd, 1), np.sum(d * left, 1), turn], 1)


# ---------------------------------------------------------------- editing


def _turn_weights(motion: Motion, b: np.ndarray, turns: np.ndarray, pose: Pose | None = None
                  ) -> tuple[np.ndarray, np.ndarray]:
    """Per frame: its weight in its measure's added turn, and the foot it turns about (-1 the root, 0 L, 1 R).

    ``turns`` (M,) radians is each measure's added turn.  Single-support frames carry it
    (the paper's method); where they are too few to turn at most :data:`MAX_TURN_RATE`,
    the rest is spread smoothly over the whole measure, turning about the root.
    """
    n = motion.frame_count
    ss = np.zeros(n)
    foot = np.full(n, -1, dtype=np.intp)
    try:
        phases = single_support(motion, contacts=foot_contacts(motion, pose=pose))
    except ValueError:  # no two legs: no single support to turn on
        phases = []
    for p in phases:  # phases, not frames: a few per measure
        ss[p.start:p.stop] = 1.0
        foot[p.start:p.stop] = 0 if p.foot == "L" else 1
    idx = np.arange(n)
    k = np.clip(np.searchsorted(b, idx, side="left"), 1, len(b) - 1)  # frame t lies in (b[k-1], b[k]]
    inside = (idx > b[0]) & (idx <= b[-1])
    ss *= inside
    tau = np.clip((idx - b[k - 1]) / (b[k] - b[k - 1]), 0.0, 1.0)
    bump = np.sin(np.pi * tau) ** 2 * inside  # its running sum is a smooth ramp over the measure
    cs, cb = np.cumsum(ss), np.cumsum(bump)
    ss_n, bump_n = cs[b[1:]] - cs[b[:-1]], cb[b[1:]] - cb[b[:-1]]
    needed = np.abs(turns) / (MAX_TURN_RATE * motion.frame_time)  # frames the turn needs at the highest rate
    share = np.where(ss_n > 0, np.minimum(1.0, ss_n / np.maximum(needed, 1e-9)), 0.0)  # on single support
    w = share[k - 1] * ss / np.maximum(ss_n[k - 1], 1e-12) + (1 - share[k - 1]) * bump / np.maximum(bump_n[k - 1],
                                                                                                    1e-12)
    foot = np.where(share[k - 1] > 0, foot, -1)
    return w, foot


def _ramps(w: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per frame: the share (0..1) of its measure's change done by that frame, from frame weights ``w``."""
    n = w.size
    idx = np.arange(n)
    cw = np.cumsum(w)
    k = np.clip(np.searchsorted(b, idx, side="left"), 1, len(b) - 1)
    lo, hi = cw[b[k - 1]], cw[b[k]]
    r = np.where(hi > lo, (cw - lo) / np.where(hi > lo, hi - lo, 1.0), 1.0)
    r = np.where(idx <= b[0], 0.0, np.where(idx >= b[-1], 1.0, r))
    return np.clip(r, 0.0, 1.0), k


def _hermite(knots: np.ndarray, values: np.ndarray, n: int) -> np.ndarray:
    """Catmull-Rom cubic through (knots, values) (K x D) at frames 0..n-1; constant outside the knots."""
    t = np.arange(n, dtype=np.float64)
    kx = knots.astype(np.float64)
    slope = np.zeros_like(values)
    if len(kx) > 2:
        slope[1:-1] = (values[2:] - values[:-2]) / (kx[2:] - kx[:-2])[:, None]
    # ends: the slope of the first and last segment, halved, so a single move starts and stops gently
    slope[0] = 0.5 * (values[1] - values[0]) / (kx[1] - kx[0])
    slope[-1] = 0.5 * (values[-1] - values[-2]) / (kx[-1] - kx[-2])
    k = np.clip(np.searchsorted(kx, t, side="right") - 1, 0, len(kx) - 2)
    h = kx[k + 1] - kx[k]
    u = np.clip((t - kx[k]) / h, 0.0, 1.0)[:, None]
    h00, h10 = 2 * u**3 - 3 * u**2 + 1, u**3 - 2 * u**2 + u
    h01, h11 = -2 * u**3 + 3 * u**2, u**3 - u**2
    return h00 * values[k] + h10 * h[:, None] * slope[k] + h01 * values[k + 1] + h11 * h[:, None] * slope[k + 1]


def _legs_pose(motion: Motion, feet: Feet) -> Pose:
    """FK positions of the legs only (the root, hips, and every joint and End Site of both feet, in full-skeleton
    indices); every other joint is NaN, so a reader of what was not computed cannot go unnoticed.  Following,
    its contacts and planting read nothing else, and the legs are a fifth of a body's joints."""
    sk = motion.skeleton
    ends = [int(e) for s in ("L", "R") for e in feet.end_sites[s]]
    joints = [int(j) for s in ("L", "R") for j in feet.joints[s]]
    sub, col, ecol = _legs_fk(motion, slice(None), joints, rotations=False, end_sites=ends)
    n = motion.frame_count
    pos = np.full((n, sk.joint_count, 3), np.nan)
    done = np.flatnonzero(col >= 0)
    pos[:, done] = sub.positions[:, col[done]]
    end = np.full((n, len(sk.end_sites), 3), np.nan)
    end[:, ends] = sub.end_sites[:, ecol[ends]]
    return Pose(pos, end, None)


def _tracks(motion: Motion, up: tuple[int, float], metres_per_unit: float, *, legs_only: bool = False
            ) -> tuple[np.ndarray, np.ndarray, np.ndarray | None, Pose | None]:
    """One forward-kinematics pass for :func:`follow_path`: root stage position (F x 2, m), facing bearing (F,
    rad, unwrapped; as :func:`stage_track`), the feet's stage positions (F x 2 x 2: L, R; None without legs),
    and the FK pose itself (for the contacts; of the legs only with ``legs_only``, see :func:`_legs_pose`)."""
    try:
        feet = find_feet(motion.skeleton)
    except ValueError:  # no legs: the library's own fallback for the facing
        xy, bearing = stage_track(motion, up, metres_per_unit)
        return xy, bearing, None, None
    pose = _legs_pose(motion, feet) if legs_only else forward_kinematics(motion)
    a, b, _ = _floor_axes(up)

    def stage(g: np.ndarray) -> np.ndarray:
        return on_stage(g[:, a], g[:, b], up, metres_per_unit)

    got = facing_of_positions(motion.skeleton, pose.positions, up)
    assert got is not None  # the skeleton has legs (find_feet above): the facing is read from them
    ground, facing = got
    bearing = np.unwrap(facing)
    xy = on_stage(ground[:, 0], ground[:, 1], up, metres_per_unit)
    foot = [stage(np.concatenate([pose.positions[:, feet.joints[s]], pose.end_sites[:, feet.end_sites[s]]],
                                 axis=1).mean(axis=1)) for s in ("L", "R")]
    return xy, bearing, np.stack(foot, axis=1), pose


def _root_track(motion: Motion, up: tuple[int, float], metres_per_unit: float) -> np.ndarray:
    """The root's stage position (F x 2, m) read from its position channels (they are its world position)."""
    _, pos_cols, _, _ = _root_columns(motion)
    a, b, _ = _floor_axes(up)
    return on_stage(motion.values[:, pos_cols[a]], motion.values[:, pos_cols[b]], up, metres_per_unit)


def _apply(motion: Motion, yaw: np.ndarray, shift: np.ndarray, up: tuple[int, float],
           metres_per_unit: float) -> Motion:
    """``motion`` with frame t turned by ``yaw[t]`` (radians, adds to the bearing) about the stage origin and then
    moved by ``shift[t]`` (stage metres): root floor position and root rotation only."""
    _, pos_cols, order, rot_cols = _root_columns(motion)
    a, b, sign = _floor_axes(up)
    v = motion.values.copy()
    # the root's world position is its channels (position channels replace the offset)
    xy = on_stage(motion.values[:, pos_cols[a]], motion.values[:, pos_cols[b]], up, metres_per_unit)
    new = np.einsum("fij,fj->fi", _rot2(yaw), xy) + shift
    v[:, pos_cols[b]] = new[:, 0] / metres_per_unit * sign
    v[:, pos_cols[a]] = -new[:, 1] / metres_per_unit
    turn = _turn_about_up(up, yaw)
    rot = euler_to_matrix(np.radians(motion.values[:, rot_cols]), order)
    ang = np.degrees(matrix_to_euler(turn @ rot, order))
    old = motion.values[:, rot_cols]
    ang += 360.0 * np.round((old - ang) / 360.0)  # stay on the branch of the original angles
    v[:, rot_cols] = np.where((yaw == 0.0)[:, None], old, ang)  # unturned frames keep their exact values
    return Motion(motion.skeleton, motion.frame_time, v, source=motion.source)


def _turn_edit(motion: Motion, yaw: np.ndarray, support: np.ndarray, xy: np.ndarray, feet: np.ndarray | None,
               turn_about: str) -> tuple[np.ndarray, np.ndarray]:
    """Rotations (F x 2 x 2) and shifts (F x 2, m) that turn frame t by ``yaw[t]`` about its pivot.

    Frame t turns by yaw[t] - yaw[t-1] about its pivot q_t (the supporting foot, or the
    root): the shift follows from G_t(q_t) = G_{t-1}(q_t), i.e.
    s_t = s_{t-1} + (R(yaw_{t-1}) - R(yaw_t)) q_t, so the pivot does not move.
    """
    n = motion.frame_count
    if turn_about not in ("support", "root"):
        raise FollowError(f"turn_about is 'support' or 'root', got {turn_about!r}")
    if turn_about == "support" and feet is not None and (support >= 0).any():
        pivot = np.where((support >= 0)[:, None], feet[np.arange(n), np.maximum(support, 0)], xy)
    else:
        pivot = xy
    rot = _rot2(yaw)
    step = np.zeros((n, 2))
    step[1:] = np.einsum("fij,fj->fi", rot[:-1] - rot[1:], pivot[1:])
    return rot, np.cumsum(step, axis=0)


def turn_on_support(motion: Motion, boundaries: np.ndarray, turns: np.ndarray, *, up: tuple[int, float],
                    metres_per_unit: float, turn_about: str = "support") -> Motion:
    """``motion`` turned ``turns[k]`` radians more (to the dancer's left) over measure k, nothing else done.

    The turn is spread over the measure's single-support frames, each turning the whole
    body about the supporting foot so it does not slide (paper section 5.2.2); too few
    such frames for :data:`MAX_TURN_RATE` spread the rest smoothly about the root.
    Boundary 0 stays where it is.  Step 2 of :func:`follow_path`, without placing.
    """
    b = _measure_frames(boundaries, motion.frame_count)
    turns = np.asarray(turns, dtype=np.float64).ravel()
    if turns.size != len(b) - 1:
        raise FollowError(f"{len(b) - 1} measures need {len(b) - 1} turns, got {turns.size}")
    xy, _, feet, pose = _tracks(motion, up, metres_per_unit)
    need = np.concatenate([[0.0], np.cumsum(turns)])
    w, support = _turn_weights(motion, b, turns, pose)
    ramp, k = _ramps(w, b)
    yaw = np.where(np.arange(motion.frame_count) <= b[0], 0.0, need[k - 1] + turns[k - 1] * ramp)
    rot, shift = _turn_edit(motion, yaw, support, xy, feet, turn_about)
    shift += xy[b[0]] - (rot[b[0]] @ xy[b[0]] + shift[b[0]])
    return _apply(motion, yaw, shift, up, metres_per_unit)


def follow_path(motion: Motion, boundaries: np.ndarray, targets: np.ndarray, *, up: tuple[int, float],
                metres_per_unit: float, start: np.ndarray | None = None, max_speed: float = DANCEABLE_SPEED,
                first_measure: int = 1, turn_about: str = "support") -> tuple[Motion, np.ndarray]:
    """See :func:`follow_path_pose`, which also returns the edited motion's FK positions."""
    out, residual, _ = follow_path_pose(motion, boundaries, targets, up=up, metres_per_unit=metres_per_unit,
                                        start=start, max_speed=max_speed, first_measure=first_measure,
                                        turn_about=turn_about)
    return out, residual


def follow_path_pose(motion: Motion, boundaries: np.ndarray, targets: np.ndarray, *, up: tuple[int, float],
                     metres_per_unit: float, start: np.ndarray | None = None, max_speed: float = DANCEABLE_SPEED,
                     first_measure: int = 1, turn_about: str = "support"
                     ) -> tuple[Motion, np.ndarray, Pose | None]:
    """See :func:`_follow`; raises :class:`PathTooFast` for a measure too fast to follow."""
    got = _follow(motion, boundaries, targets, up=up, metres_per_unit=metres_per_unit, start=start,
                  max_speed=max_speed, first_measure=first_measure, turn_about=turn_about, limit=False)
    return got.motion, got.residual, got.pose


def follow_limited(motion: Motion, boundaries: np.ndarray, targets: np.ndarray, *, up: tuple[int, float],
                   metres_per_unit: float, start: np.ndarray | None = None, first_measure: int = 1,
                   turn_about: str = "support") -> Following:
    """:func:`follow_path_pose` that degrades per measure instead of refusing the whole path: each measure
    travels only as far as a dancer can with planted feet (:data:`STANCE_REACH`; feet on the ground by
    :func:`rehearse.motion.contacts.ground_contacts`), the measures that could not reach their mark are in
    ``limited``, and every other measure is still followed (marks are absolute, so the next measure makes
    up what a limited one could not).  Plant the result with ``plant_contacts(..., contacts=got.contacts)``."""
    return _follow(motion, boundaries, targets, up=up, metres_per_unit=metres_per_unit, start=start,
                   max_speed=np.inf, first_measure=first_measure, turn_about=turn_about, limit=True)


def _follow(motion: Motion, boundaries: np.ndarray, targets: np.ndarray, *, up: tuple[int, float],
            metres_per_unit: float, start: np.ndarray | None, max_speed: float, first_measure: int,
            turn_about: str, limit: bool) -> Following:
    """``motion`` steered so each measure ends on its target (a :class:`Following`).

    ``boundaries`` (M+1,) are frames of the measure boundaries (fractional ones are rounded to the nearest
    frame), ``targets`` (M x 3) the stage x, y (metres) and facing bearing (radians) at the end of each measure,
    ``start`` (3,) the same at boundary 0 (default: the motion stays where it is).  ``up`` and
    ``metres_per_unit`` are the library's.  The residual is read back from the edited motion's root channels
    (its ground position against the target), so it checks the edit.  ``turn_about="root"`` turns about the
    root even in single support (for comparison).  ``limit``: each measure travels only as far as planted feet
    allow (:func:`_limit_travel`), and the pose is of the legs only.

    Raises :class:`PathTooFast` when a measure needs more than ``max_speed`` m/s on average (check first with
    :func:`path_speeds`), or (without ``limit``) the edit would push the root past :data:`HUMAN_SPEED` at a
    frame; measures are named from ``first_measure``.  A source clip's own capture glitch (a root teleport) is
    not the path's fault and is not raised here: :func:`root_speeds` on :func:`stage_track` finds it.
    """
    targets, b = _checked_targets(targets, boundaries, motion.frame_count, first_measure)
    # degrading per measure is what synthesis uses: its pose is read for the legs only (contacts, planting)
    xy, bearing, feet, pose = _tracks(motion, up, metres_per_unit, legs_only=limit)
    # 1. rigid placement at boundary 0
    start = _start(start, xy, bearing, b)
    speeds = path_speeds(start, targets, b, motion.frame_time)
    dur = np.diff(b) * motion.frame_time
    _refuse_average_speed(speeds, dur, max_speed, first_measure)

    # 2. the turn each measure needs, reached over its single-support frames about the supporting foot
    yaw, support = _added_yaw(motion, b, targets, start, bearing, pose)
    rot, shift = _turn_edit(motion, yaw, support, xy, feet, turn_about)
    shift += start[:2] - (rot[b[0]] @ xy[b[0]] + shift[b[0]])

    # 3. what is left at each boundary, spread by a C1 cubic between boundaries
    error = np.vstack([start[None, :2], targets[:, :2]]) - (np.einsum("fij,fj->fi", rot, xy) + shift)[b]
    error[0] = 0.0
    limited: list[LimitedMeasure] = []
    contacts = None
    if limit and pose is not None:
        error, limited, contacts = _limit_travel(motion, pose, b, error, rot, shift, up, metres_per_unit,
                                                 first_measure)
    shift += _hermite(b, error, motion.frame_count)

    out = _apply(motion, yaw, shift, up, metres_per_unit)
    got = _root_track(out, up, metres_per_unit)  # read back from the written channels: checks the edit
    residual = np.linalg.norm(got[b[1:]] - targets[:, :2], axis=1)
    limited = [LimitedMeasure(x.measure, x.needed_m, x.danced_m, float(residual[x.measure - first_measure]))
               for x in limited]
    if not limit:
        _refuse_peak_speed(got, xy, b, speeds, dur, motion.frame_time, first_measure)
    return Following(out, residual, _moved_pose(motion, out, pose, yaw, up), contacts, limited)


def _start(start: np.ndarray | None, xy: np.ndarray, bearing: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Where boundary 0 is placed (x m, y m, facing rad): ``start``, or where the motion stands there; FollowError
    for anything but three numbers."""
    if start is None:
        start = np.array([xy[b[0], 0], xy[b[0], 1], bearing[b[0]]])
    start = np.asarray(start, dtype=np.float64)
    if start.shape != (3,) or not np.isfinite(start).all():
        raise FollowError(f"start: expected three numbers (x m, y m, facing rad), got {start.tolist()}")
    return start


def _checked_targets(targets: np.ndarray, boundaries: np.ndarray, frames: int, first_measure: int
                     ) -> tuple[np.ndarray, np.ndarray]:
    """The targets as M x 3 floats and the boundaries as M+1 whole frames; FollowError for any other shape, a
    target that is not a number (naming its measure) or boundaries outside the motion's ``frames``."""
    targets = np.asarray(targets, dtype=np.float64)
    if targets.ndim != 2 or targets.shape[1] != 3:
        raise FollowError(f"targets: expected M x 3 (x m, y m, facing rad), got shape {targets.shape}")
    bad = np.flatnonzero(~np.isfinite(targets).all(axis=1))
    if bad.size:
        raise FollowError(f"measure {int(bad[0]) + first_measure}: target {targets[bad[0]].tolist()} is not a number")
    b = _measure_frames(boundaries, frames)
    if len(b) != len(targets) + 1:
        raise FollowError(f"{len(targets)} targets need {len(targets) + 1} boundaries, got {len(b)}")
    return targets, b


def _added_yaw(motion: Motion, b: np.ndarray, targets: np.ndarray, start: np.ndarray, bearing: np.ndarray,
               pose: Pose | None) -> tuple[np.ndarray, np.ndarray]:
    """Per frame: the turn added to the motion (radians, boundary 0 turned onto ``start``'s facing) and the
    foot it turns about (as :func:`_turn_weights`).  Extra turn by each boundary: target facing minus the
    motion's own, both relative to boundary 0; each measure adds the short way round, so a pirouette the clip
    dances is kept, not undone."""
    alpha0 = float(wrap_rad(start[2] - bearing[b[0]]))
    gap = np.concatenate([[0.0], (targets[:, 2] - start[2]) - (bearing[b[1:]] - bearing[b[0]])])
    need = np.concatenate([[0.0], np.cumsum(wrap_rad(np.diff(gap)))])
    w, support = _turn_weights(motion, b, np.diff(need), pose)
    ramp, k = _ramps(w, b)
    yaw = alpha0 + need[k - 1] + (need[k] - need[k - 1]) * ramp
    return np.where(np.arange(motion.frame_count) <= b[0], alpha0, yaw), support


def _refuse_average_speed(speeds: np.ndarray, dur: np.ndarray, max_speed: float, first_measure: int) -> None:
    """PathTooFast for the measures whose plan needs more than ``max_speed`` m/s on average (``speeds`` m/s and
    ``dur`` s per measure)."""
    slow = np.flatnonzero(speeds > max_speed + 1e-9)
    if slow.size:
        raise PathTooFast([SpeedProblem(int(k) + first_measure, float(speeds[k] * dur[k]), float(dur[k]),
                                        float(speeds[k]), max_speed) for k in slow])


def _refuse_peak_speed(got: np.ndarray, xy: np.ndarray, b: np.ndarray, speeds: np.ndarray, dur: np.ndarray,
                       frame_time: float, first_measure: int) -> None:
    """PathTooFast for the measures where the edit pushes the root (stage track ``got``, m) past
    :data:`HUMAN_SPEED`: a danceable plan on a clean source stays far below it; a source's own glitch (in
    ``xy``, the track before the edit) is the library's to clean (see :func:`root_speeds`)."""
    speed, own = root_speeds(got, frame_time), root_speeds(xy, frame_time)
    fast = (speed > HUMAN_SPEED) & (speed > own + 0.5)
    if fast.any():
        bad = sorted(set(np.clip(np.searchsorted(b, np.flatnonzero(fast), side="left"), 1, len(b) - 1) - 1))
        raise PathTooFast([SpeedProblem(int(m) + first_measure, float(speeds[m] * dur[m]), float(dur[m]),
                                        float(speed[b[m]:b[m + 1] + 1].max()), HUMAN_SPEED, peak=True) for m in bad])


def _limit_travel(motion: Motion, pose: Pose, b: np.ndarray, error: np.ndarray, rot: np.ndarray,
                  shift: np.ndarray, up: tuple[int, float], metres_per_unit: float, first_measure: int
                  ) -> tuple[np.ndarray, list[LimitedMeasure], np.ndarray | None]:
    """The boundary corrections (M+1 x 2, m) cut back, measure by measure, to what planted feet allow.

    With the corrections spread as :func:`follow_path` spreads them, each planted ankle's footprint
    (:func:`rehearse.synth.joins.footprint_offsets`) may lie at most :data:`STANCE_SHIFT` of its leg's length
    further from the hip (on the floor) than in the clip.  A measure that asks more gets its share of the
    correction cut by what the limit allows of it (a few rounds: a contact across a boundary feels both
    measures), the next measures still aim at their absolute marks.  Returns the corrections, the
    limited measures and the contacts (F x 2) the check planted."""
    try:
        feet = find_feet(motion.skeleton)
        legs = [(feet.joints[s][0],) + _leg(motion.skeleton, feet.joints[s][0]) for s in ("L", "R")]
    except (ValueError, JoinError):
        return error, [], None
    down = ground_contacts(motion, pose=pose, up=up)
    sides = [_Stance.of(motion, pose, leg, down[:, col], rot, shift, up, metres_per_unit)
             for col, leg in enumerate(legs)]
    n = motion.frame_count
    k_of = np.clip(np.searchsorted(b, np.arange(n), side="left"), 1, len(b) - 1) - 1  # frame -> measure
    m = len(b) - 1
    wanted = error.copy()
    scale = np.ones(m)
    got = error
    for _ in range(10):
        got = np.zeros_like(error)
        for k in range(1, m + 1):  # each measure aims at its absolute mark from where the last one ended
            got[k] = got[k - 1] + scale[k - 1] * (wanted[k] - got[k - 1])
        corr = _hermite(b, got, n)
        # per measure: the share of its stretch beyond the clip's own that the limit allows (1: within it)
        room = np.ones(m)
        for side in sides:
            side.room(corr, k_of, room)
        bad = room < 1.0
        if not bad.any():
            break
        scale[bad] *= 0.97 * room[bad]  # the stretch beyond the clip's is about linear in the measure's share
    limited = []
    for k in np.flatnonzero(scale < 1.0).tolist():
        needed = float(np.linalg.norm(wanted[k + 1] - got[k]))
        danced = float(np.linalg.norm(got[k + 1] - got[k]))
        limited.append(LimitedMeasure(int(k) + first_measure, needed, danced))
    return got, limited, down


@dataclass(frozen=True)
class _Stance:
    """One leg for :func:`_limit_travel`, per frame: on the ground (``down``), the clip's own hip-to-footprint
    reach on the floor (``own``, m), the most it may reach (``allowed``, m), and its ankle and hip on the stage
    (m) with the turn and shift of the edit so far (``ankle``, ``hip``)."""

    down: np.ndarray
    own: np.ndarray
    allowed: np.ndarray
    ankle: np.ndarray
    hip: np.ndarray

    @classmethod
    def of(cls, motion: Motion, pose: Pose, leg: tuple[int, int, int], down: np.ndarray, rot: np.ndarray,
           shift: np.ndarray, up: tuple[int, float], metres_per_unit: float) -> _Stance:
        """The leg ``(ankle, hip, knee)`` of ``motion`` (FK ``pose``) turned by ``rot`` and moved by ``shift``."""
        ankle, hip, knee = leg
        sk = motion.skeleton
        a, b, _ = _floor_axes(up)
        length = (np.linalg.norm(sk.offsets[knee]) + np.linalg.norm(sk.offsets[ankle])) * metres_per_unit
        ank0, hip0 = (on_stage(pose.positions[:, j, a], pose.positions[:, j, b], up, metres_per_unit)
                      for j in (ankle, hip))
        own = np.linalg.norm(ank0 + footprint_offsets(ank0, down)[0] - hip0, axis=1)
        # (a stance leg the clip already holds nearly straight reaches the rest by the soft leg IK of
        # rehearse.synth.joins, which lets the heel rise a centimetre or two late in the stance, as a heel-off)
        return cls(down, own, own + STANCE_SHIFT * length, np.einsum("fij,fj->fi", rot, ank0) + shift,
                   np.einsum("fij,fj->fi", rot, hip0) + shift)

    def room(self, corr: np.ndarray, k_of: np.ndarray, room: np.ndarray) -> None:
        """Lower ``room`` (per measure; frame -> measure ``k_of``) to the share of its stretch beyond the clip's
        own that this leg allows, with the boundary corrections spread as ``corr`` (F x 2, m)."""
        ank, hip = self.ankle + corr, self.hip + corr
        need = np.linalg.norm(ank + footprint_offsets(ank, self.down)[0] - hip, axis=1)
        over = self.down & (need > self.allowed + 1e-6)
        share = (self.allowed[over] - self.own[over]) / np.maximum(need[over] - self.own[over], 1e-9)
        np.minimum.at(room, k_of[over], share)


def _moved_pose(motion: Motion, out: Motion, pose: Pose | None, yaw: np.ndarray,
                up: tuple[int, float]) -> Pose | None:
    """FK positions of ``out`` (``motion`` turned by ``yaw`` about the up axis and moved, frame by frame, by its
    root channels) from ``motion``'s FK ``pose``: the edit is rigid per frame, so no second FK is needed
    (to rounding); None without a pose."""
    if pose is None:
        return None
    _, pos_cols, _, _ = _root_columns(motion)
    root = motion.skeleton.roots[0]
    axis, sign = up
    a, b = (axis + 1) % 3, (axis + 2) % 3
    psi = np.asarray(yaw, dtype=np.float64) * sign  # as _turn_about_up: the up sign folded into the angle
    cos, sin = np.cos(psi)[:, None], np.sin(psi)[:, None]
    was = pose.positions[:, root]
    now = out.values[:, pos_cols]  # the root's world position is its position channels

    def move(p: np.ndarray) -> np.ndarray:
        # the turn about the up axis written on its two floor coordinates (a 3 x 3 product per point cost 5x
        # more); a legs-only pose's NaN joints stay NaN
        d = p - was[:, None]
        moved = d + now[:, None]
        moved[..., a] = cos * d[..., a] - sin * d[..., b] + now[:, None, a]
        moved[..., b] = sin * d[..., a] + cos * d[..., b] + now[:, None, b]
        return moved

    return Pose(move(pose.positions), move(pose.end_sites), None)


# ---------------------------------------------------------------- locomotion variations


def choose_variations(candidates: list[np.ndarray], wanted: np.ndarray, *, most: int = 3,
                      insert_turns: bool = False) -> np.ndarray:
    """Blend weights (one per candidate, >= 0, summing to 1) whose mix of locomotions comes nearest ``wanted``.

    ``candidates[i]`` is clip i's locomotion (M x 3, as :func:`~rehearse.synth.sequencing.locomotion_array`: forward m,
    left m, turn degrees) and ``wanted`` the plan's (M x 3, :func:`wanted_locomotion`), over the
    same measures.  Turns count :data:`TURN_METRES_PER_DEG` metres per degree.  Only the ``most``
    nearest candidates may get weight: a forward and a sideways clip mix into a diagonal; a
    wanted step beyond every clip gets the nearest one alone.  Weights mix locomotion linearly, which is what
    :func:`blend_motions` does to the root paths.

    ``insert_turns``: compare each clip as it travels once :func:`follow_path` has added the
    turn the plan still wants (the paper's "total stage locomotion when the desired rotation
    is inserted"): a turn added evenly over a measure turns that measure's displacement by
    about half of it, and the turn itself then matches, so only displacement is compared.
    """
    if not candidates:
        raise FollowError("choose_variations: no candidate clips")
    scale = np.array([1.0, 1.0, TURN_METRES_PER_DEG])
    want = (np.asarray(wanted, dtype=np.float64).reshape(-1, 3) * scale).ravel()
    wanted3 = np.asarray(wanted, dtype=np.float64).reshape(-1, 3)
    feats = []
    for i, c in enumerate(candidates):
        c = np.asarray(c, dtype=np.float64).reshape(-1, 3)
        if c.size != want.size:
            raise FollowError(f"candidate {i} has {len(c)} measures of locomotion, the wanted path {want.size // 3}")
        if insert_turns:
            half = np.radians(wanted3[:, 2] - c[:, 2]) / 2  # counter-clockwise, as forward/left are
            fwd = c[:, 0] * np.cos(half) - c[:, 1] * np.sin(half)
            left = c[:, 0] * np.sin(half) + c[:, 1] * np.cos(half)
            c = np.stack([fwd, left, wanted3[:, 2]], axis=1)
        feats.append((c * scale).ravel())
    a = np.stack(feats)  # N x 3M
    near = np.argsort(np.linalg.norm(a - want, axis=1), kind="stable")[:max(1, most)]
    # min |A^T w - want| with w >= 0 and sum w = 1: the sum as a heavily weighted extra row of a NNLS
    heavy = 1e3 * max(1.0, float(np.abs(a).max(initial=0.0)))
    mat = np.vstack([a[near].T, np.full((1, len(near)), heavy)])
    rhs = np.concatenate([want, [heavy]])
    from scipy.optimize import nnls  # lazy: scipy.optimize costs 0.6 s at import (on_stage users never need it)

    w_near, _ = nnls(mat, rhs)
    w_near = w_near / w_near.sum() if w_near.sum() > 0 else np.eye(len(near))[0]
    w = np.zeros(len(candidates))
    w[near] = w_near
    w[w < 1e-6] = 0.0
    return w / w.sum()


def blend_motions(motions: list[Motion], weights: np.ndarray, *, up: tuple[int, float] | None = None) -> Motion:
    """The weighted mix of clips of one step (same skeleton): joint rotations averaged, root path mixed linearly.

    Every clip is first placed (:func:`~rehearse.synth.joins.align_to`) where and as the
    heaviest one starts, so root paths mix as displacements, not as places on the capture
    floor.  Clips of other lengths are stretched in time to the heaviest one's frame count
    (fractional resampling with slerp).  ``weights`` >= 0 are normalised; ``up`` is the
    library's (estimated if None).  One clip with all the weight comes back unchanged.
    """
    if not motions:
        raise FollowError("blend_motions: nothing to blend")
    w = np.asarray(weights, dtype=np.float64).ravel()
    if w.size != len(motions) or (w < 0).any() or w.sum() <= 0:
        raise FollowError(f"blend_motions: need {len(motions)} weights >= 0 with a positive sum, got {w}")
    w = w / w.sum()
    first = motions[int(np.argmax(w))]
    if np.count_nonzero(w) == 1:
        return first
    up = up if up is not None else up_axis(first)
    n = first.frame_count
    placed = []
    for m in motions:
        if m.skeleton.topology_differences(first.skeleton):
            raise JoinError("clips to blend must share one skeleton")
        if m.frame_count != n:
            m = sample_at(m, np.linspace(0.0, m.frame_count - 1.0, n), first.frame_time)
        placed.append(m if m is first else align_to(first, m, up, 0, 0))
    vals = np.stack([m.values for m in placed])  # K x F x C
    out = np.tensordot(w, vals, axes=(0, 0))  # right for positions; angles are redone below
    for order, (_, cols) in _rotation_groups(first).items():
        q = quaternions.from_euler(vals[:, :, cols], order)  # 4 x K x F x J
        # the normalised weighted quaternion sum, signs aligned to the first clip (q and -q are one rotation):
        # for the nearby poses of one step within a hair of the exact (Markley) mean, in one pass
        q = np.where(np.sum(q * q[:, :1], axis=0) < 0, -q, q)
        mean = np.tensordot(q, w, axes=(1, 0))  # 4 x F x J
        out[:, cols] = quaternions.to_euler(mean, order, first.values[:, cols])  # the heaviest clip's angle branch
    return Motion(first.skeleton, first.frame_time, out, source="blend")
