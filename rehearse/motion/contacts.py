"""Foot contacts and single-support phases.

Feet are found from the skeleton's topology (the leg branches of the root, as
in :func:`~rehearse.motion.kinematics.up_axis`), not from joint names, so every
naming scheme works; left and right come from the names when they say so.
A foot point touches the floor when it is near its own lowest level in the take
and slow, both relative to body height, so the same thresholds work in metres,
centimetres or inches and at any frame rate.

Single support follows the paper's section 5.2.2: the feet are apart by more
than 20 % of their largest distance in the clip, and segments shorter than 10
frames are ignored.  "Apart" is read along the up axis (one foot lifted above the
other), see :func:`single_support` for why.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

import numpy as np

from .kinematics import Pose, _subtree, _torso_and_legs, forward_kinematics, skeleton_height, up_axis
from .skeleton import Motion, Skeleton


@dataclass(frozen=True)
class Feet:
    """For each side ("L", "R"): the joint indices and End Site indices whose positions make up the foot."""

    joints: dict[str, list[int]]
    end_sites: dict[str, list[int]]
    hips: dict[str, int]  # first joint of each leg branch: left minus right gives the body's side axis


_LEFT = re.compile(r"(^|[^a-z])(left|l)([^a-z]|$)|^l(?=[A-Z])|left", re.IGNORECASE)
_RIGHT = re.compile(r"(^|[^a-z])(right|r)([^a-z]|$)|^r(?=[A-Z])|right", re.IGNORECASE)


def _side(names: list[str]) -> str | None:
    left = sum(bool(_LEFT.search(n)) for n in names)
    right = sum(bool(_RIGHT.search(n)) for n in names)
    return "L" if left > right else "R" if right > left else None


def find_feet(skeleton: Skeleton) -> Feet:
    """The two feet: the last two joints of each leg branch and their End Sites (ValueError if no two legs)."""
    sk = skeleton
    _, legs = _torso_and_legs(sk)
    legset = set(legs)
    root = sk.roots[0]
    j = root
    while len(sk.children(j)) == 1:
        j = sk.children(j)[0]
    branches = [b for b in (_subtree(sk, k) for k in sk.children(j)) if set(b) <= legset]
    branches = sorted(branches, key=len, reverse=True)[:2]
    if len(branches) < 2:
        raise ValueError("could not find two legs in the skeleton")
    feet_j: dict[str, list[int]] = {}
    feet_e: dict[str, list[int]] = {}
    hips: dict[str, int] = {}
    first, second = (_side([sk.names[x] for x in b]) for b in branches)
    if first is None or first == second:
        sides = ["L", "R"]  # names do not say; keep an order, the caller can swap
    else:
        sides = [first, second if second is not None else "R" if first == "L" else "L"]
    for side, branch in zip(sides, branches, strict=True):
        # the deepest chain of the leg: follow the child with the biggest subtree
        chain, k = [], branch[0]
        while True:
            chain.append(k)
            kids = sk.children(k)
            if not kids:
                break
            k = max(kids, key=lambda c: len(_subtree(sk, c)))
        # the thigh (not a hip joint that may sit on the root) marks the side of the body
        hips[side] = chain[1] if len(chain) > 2 else chain[0]
        # the last joint and its End Site make the foot; the joint before belongs to it too
        # when the last bone is short (ankle -> toe), not when it is a shin (knee -> ankle)
        lengths = [float(np.linalg.norm(sk.offsets[x])) for x in chain[1:]]
        last_bone = lengths[-1] if lengths else 0.0
        foot = chain[-2:] if len(chain) >= 2 and last_bone < 0.3 * max(sum(lengths), 1e-12) else chain[-1:]
        feet_j[side] = foot
        feet_e[side] = [i for i, e in enumerate(sk.end_sites) if e.parent in foot]
    return Feet(feet_j, feet_e, hips)


def _floor(lows: np.ndarray, window: int) -> np.ndarray:
    """Floor level per frame: a sliding minimum of the lowest point, after a 3-frame median against spikes."""
    lowest = lows.min(axis=1)
    if lowest.size >= 3:
        padded = np.pad(lowest, 1, mode="edge")
        lowest = np.median(np.lib.stride_tricks.sliding_window_view(padded, 3), axis=1)
    half = max(1, window // 2)
    padded = np.pad(lowest, half, mode="edge")
    return np.lib.stride_tricks.sliding_window_view(padded, 2 * half + 1).min(axis=1)


@dataclass(frozen=True)
class Contacts:
    """Per frame and foot (columns "L", "R"), whether the foot is on the floor; ``heights`` above the floor
    and ``speeds`` in body heights and body heights per second, for plots and thresholds."""

    left: np.ndarray
    right: np.ndarray
    heights: np.ndarray  # F x 2
    speeds: np.ndarray  # F x 2

    @property
    def both(self) -> np.ndarray:
        """F x 2 boolean: column 0 left, column 1 right."""
        return np.stack([self.left, self.right], axis=1)


def _fill_short(mask: np.ndarray, value: bool, shorter_than: int) -> np.ndarray:
    """Runs of ``value`` shorter than ``shorter_than`` frames are flipped (removes flicker)."""
    out = mask.copy()
    if shorter_than <= 1 or mask.size == 0:
        return out
    change = np.flatnonzero(np.diff(mask.astype(np.int8))) + 1
    starts = np.concatenate([[0], change])
    stops = np.concatenate([change, [mask.size]])
    # runs inside the take (not touching either end) of ``value`` that are too short; a synthesized show has
    # thousands of runs, so they are flipped at once: +1 where one starts, -1 where it stops, summed
    short = (mask[starts] == value) & (stops - starts < shorter_than) & (starts > 0) & (stops < mask.size)
    edge = np.zeros(mask.size + 1, np.int32)
    edge[starts[short]] += 1
    edge[stops[short]] -= 1
    out[np.cumsum(edge[:-1]) > 0] = not value
    return out


def foot_contacts(
    motion: Motion,
    *,
    height_threshold: float = 0.05,
    speed_threshold: float = 0.3,
    min_frames_s: float = 0.05,
    floor_window_s: float = 2.0,
    pose: Pose | None = None,
) -> Contacts:
    """Foot contacts of ``motion``: near the floor (``height_threshold`` x body height above the
    foot's lowest level) and slow (``speed_threshold`` x body height per second).

    The floor is the lowest foot point in a window of ``floor_window_s`` seconds around
    each frame, because markerless captures (the Rokoko take) drift up and down by a
    quarter of the body height over a take.
    """
    sk = motion.skeleton
    feet = find_feet(sk)
    pose = forward_kinematics(motion) if pose is None else pose  # a caller's own FK of the motion saves one
    axis, sign = up_axis(motion)
    height = skeleton_height(motion)
    n = motion.frame_count
    heights = np.zeros((n, 2))
    speeds = np.zeros((n, 2))
    flags = []
    points = {s: np.concatenate([pose.positions[:, feet.joints[s]], pose.end_sites[:, feet.end_sites[s]]], axis=1)
              for s in ("L", "R")}
    floor = _floor(np.concatenate([points["L"], points["R"]], axis=1)[..., axis] * sign / height,
                   int(round(floor_window_s / motion.frame_time)))
    for col, side in enumerate(("L", "R")):
        pts = points[side]
        up = pts[..., axis] * sign / height
        # each point's height above the floor under it; each point's resting height
        # (ankle above toe) is its low percentile above that floor
        above = up - floor[:, None]
        level = above - np.percentile(above, 2, axis=0)
        vel = np.zeros_like(up)
        if n > 1:
            vel[1:-1] = np.linalg.norm(pts[2:] - pts[:-2], axis=-1) / (2 * motion.frame_time) / height
            vel[0], vel[-1] = vel[1] if n > 2 else 0.0, vel[-2] if n > 2 else 0.0
        on = (level < height_threshold) & (vel < speed_threshold)
        # a foot is down when any of its points (heel or toe) is down
        contact = on.any(axis=1)
        k = max(1, int(np.ceil(min_frames_s / motion.frame_time - 1e-9)))
        contact = _fill_short(_fill_short(contact, False, k), True, k)
        flags.append(contact)
        best = np.argmin(level, axis=1)
        heights[:, col] = level[np.arange(n), best]
        speeds[:, col] = vel[np.arange(n), best]
    return Contacts(flags[0], flags[1], heights, speeds)


# Feet are planted where some joint of the foot is within this share of body height above its own lowest level:
# a little above the 2 % at which rehearse.synth.metrics counts a foot as grounded, so every frame the measure
# counts is one the synthesis holds still.
PLANT_SHARE = 0.021


def ground_contacts(motion: Motion, *, share: float = PLANT_SHARE, pose: Pose | None = None,
                    up: tuple[int, float] | None = None, fill_s: float = 0.02, still: bool = True) -> np.ndarray:
    """Per frame and foot (F x 2, left then right): whether the foot is on the ground, by height alone.

    A foot is down while some joint of it is within ``share`` x body height above that joint's own lowest
    level in ``motion`` -- what a viewer sees, and the contact of the standard foot-skate measure
    (:func:`rehearse.synth.metrics.foot_skate`).  Unlike :func:`foot_contacts` no speed decides, so a
    foot that is down but sliding (a root moved under it) still counts as down.  With ``still``, a foot
    :func:`foot_contacts` finds down (low and slow: a held pose standing a little above its lowest level)
    counts too -- read it on the motion before its root is moved.  Gaps shorter than
    ``fill_s`` seconds are closed (a foot rocking on the threshold is one contact).
    """
    feet = find_feet(motion.skeleton)
    pose = forward_kinematics(motion) if pose is None else pose
    axis, sign = up if up is not None else up_axis(motion)
    body = skeleton_height(motion, (axis, sign))
    k = max(1, int(np.ceil(fill_s / motion.frame_time - 1e-9)))
    out = np.zeros((motion.frame_count, 2), dtype=bool)
    for col, side in enumerate(("L", "R")):
        h = pose.positions[:, feet.joints[side], axis] * sign
        down = _fill_short((h - h.min(axis=0, keepdims=True) <= share * body).any(axis=1), False, k + 1)
        # one frame more on each side: the foot is already still on the frame before it comes within the
        # height, so the step into the first grounded frame (which the skate measure counts) is still too
        down[1:] |= down[:-1].copy()
        down[:-1] |= down[1:].copy()
        out[:, col] = down
    if still:
        out |= foot_contacts(motion, pose=pose).both
    return out


@dataclass(frozen=True)
class SupportPhase:
    """Frames [start, stop) where the feet are apart and one foot (``foot``: "L" or "R") bears the weight."""

    start: int
    stop: int
    foot: str


def single_support(
    motion: Motion, *, ratio: float = 0.2, min_frames: int = 10, contacts: Contacts | None = None
) -> list[SupportPhase]:
    """Single-support phases as in the paper (section 5.2.2, figure 18).

    The distance between the feet is taken along the up axis (how far one foot is
    lifted above the other): in a walk the 3D distance is smallest exactly when
    one foot swings past the other, i.e. in single support, so only the vertical
    reading selects what the paper describes.  Frames where it exceeds ``ratio`` of
    its maximum in the clip form phases; phases shorter than ``min_frames`` frames are
    ignored, and two phases on the same foot less than ``min_frames`` or 0.15 s apart
    are one swing (a foot's lowest point can touch down briefly between heel-off and
    toe-off).
    The supporting foot is the lower one.
    """
    c = contacts or foot_contacts(motion)
    sep = c.heights[:, 0] - c.heights[:, 1]  # > 0: left foot higher, right foot supports
    dist = np.abs(sep)
    if dist.size == 0 or dist.max() <= 0:
        return []
    apart = dist > ratio * dist.max()
    change = np.flatnonzero(np.diff(apart.astype(np.int8)) != 0) + 1
    # a phase also ends when the lifted foot changes sides without the feet meeting
    flips = np.flatnonzero(np.diff(np.sign(sep)) != 0) + 1
    cuts = np.union1d(change, flips)
    starts = np.concatenate([[0], cuts])
    stops = np.concatenate([cuts, [apart.size]])
    merge_gap = max(min_frames, int(round(0.15 / motion.frame_time)))
    phases: list[SupportPhase] = []
    for a, b in zip(starts, stops, strict=True):  # segments, not frames
        if not apart[a] or b - a < min_frames:
            continue
        foot = "R" if sep[a:b].mean() > 0 else "L"
        if phases and phases[-1].foot == foot and a - phases[-1].stop < merge_gap:
            # the same swing dipped briefly under the threshold (heel-off, then toe clearance):
            # one phase, since steps are smooth
            phases[-1] = SupportPhase(phases[-1].start, int(b), foot)
        else:
            phases.append(SupportPhase(int(a), int(b), foot))
    return phases
