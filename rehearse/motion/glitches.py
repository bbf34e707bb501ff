"""Frames a body cannot make: find them, and trim, repair or refuse them before a take enters the library.

Two kinds of trouble look alike in the channels and are told apart here:

* **Euler branch flips are not glitches of the body.**  A channel that jumps by
  ~360 degrees, or a joint whose three angles jump to the other solution of the same
  rotation ((a, b, c) -> (a + 180, 180 - b, c + 180) for three distinct axes), leaves
  every joint where it was.  They are *unwrapped* (:func:`unwrap_euler`) so that
  interpolation, resampling and blending see smooth channels; world positions stay
  the same to rounding.
* **Speed glitches are.**  Marker swaps and lost tracking make the root or a limb move
  faster than a body can.  The limits, for a 1.75 m adult:

  - root (pelvis) ``ROOT_SPEED_LIMIT_MPS`` = 6 m/s.  The fastest human running is
    ~12 m/s (Bolt's peak 12.4 m/s over 100 m) and takes 30-60 m to reach; on a stage or
    in a capture volume a dancer's travelling leaps and runs stay well below that, and
    the synthesis issue sets the same bound for the dancers we make ("under 6 m/s at
    every frame").
  - any joint relative to the root ``JOINT_SPEED_LIMIT_MPS`` = 20 m/s.  The fastest
    limb ends in sport are a pitcher's hand (~35-40 m/s, a throw with a whole-body
    whip that dance does not make), kicks (foot ~15-18 m/s in taekwondo roundhouse
    kicks) and punches (~10-13 m/s); 20 m/s leaves room for a whipped arm and for
    capture noise at high frame rates, and a tracking swap moves a joint far faster.

  Limits scale with the figure's height (``height / 1.75``): speeds in body heights per
  second are what hold across performers, and across files whose units are only
  guessed (the CMU "scaled" salsa figures are 1.13 units tall).

A take is repaired (:func:`repair_glitches`) by trimming glitch frames at its start or
end, interpolating short interior runs (slerp of rotations, linear root; each run widened
over the glitch's ramp, the neighbouring frames that still move a joint far faster than the
take's own median, ``RAMP_FACTOR``), and refusing
longer interior runs with a message naming the frames and seconds.  A trim of at most
``HOLD_S`` holds the first (last) good pose over the glitch frames instead of dropping
them, so the take keeps its length and its place on the song's clock: three bad first
frames must not cost a take its first whole measure.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import RehearseError
from .kinematics import forward_kinematics, metres_per_unit, skeleton_height, up_axis
from .resample import sample_at
from .rotations import wrap_deg
from .skeleton import Motion

ROOT_SPEED_LIMIT_MPS = 6.0
JOINT_SPEED_LIMIT_MPS = 20.0
REFERENCE_HEIGHT_M = 1.75
MAX_REPAIR_S = 0.25  # longest interior run we interpolate: ~half a beat at 120 bpm
EDGE_S = 0.25  # a run that starts (ends) this close to the take's start (end) is trimmed with everything before (after)
HOLD_S = 0.1  # a trim this short holds the nearest good pose instead (a still body for a few frames is possible)
TRIM_S = 1.0  # a glitch that cannot be interpolated this close to an end is trimmed with the frames beyond it
# A capture glitch ramps in and out: the frames either side of the impossible ones are often still off, moving
# a joint several times faster than the take usually does, though below the hard limit.  A repaired run takes in
# a neighbouring frame while the move to it is above this many times the take's own median worst-joint speed
# (on the bundled salsa takes the take's own p99 is ~2.5x the median), for at most EDGE_RAMP_S each side.
RAMP_FACTOR = 4.0
EDGE_RAMP_S = 0.05


class GlitchError(RehearseError, ValueError):
    """A take with glitches that cannot be repaired (a long interior run of impossible frames)."""


@dataclass(frozen=True)
class Glitch:
    """Frames ``frame_start``..``frame_end`` (inclusive) of one kind of trouble.

    ``kind`` is ``"root speed"``, ``"joint speed (NAME)"``, ``"euler wrap (NAME)"`` or
    ``"euler branch (NAME)"``; ``value`` is the worst speed (m/s) or channel jump
    (degrees) and ``limit`` the limit it broke, in the same unit.
    """

    frame_start: int
    frame_end: int
    kind: str
    value: float
    limit: float

    def describe(self, frame_time: float) -> str:
        """E.g. ``"frames 308-318 (2.567-2.650 s): root speed 10.9 m/s > 3.87 m/s"``."""
        unit = "°" if self.kind.startswith("euler") else " m/s"
        if self.frame_end == self.frame_start:
            span = f"frame {self.frame_start} ({self.frame_start * frame_time:.3f} s)"
        else:
            span = (f"frames {self.frame_start}-{self.frame_end} "
                    f"({self.frame_start * frame_time:.3f}-{self.frame_end * frame_time:.3f} s)")
        return (f"{span}: "
                f"{self.kind} {self.value:.3g}{unit} > {self.limit:.3g}{unit}")


@dataclass(frozen=True)
class GlitchReport:
    """``mask``: per frame, True where the body cannot be (a speed glitch); ``glitches``: those frames as runs;
    ``root_limit_mps`` / ``joint_limit_mps``: the limits used for this figure."""

    mask: np.ndarray
    glitches: tuple[Glitch, ...]
    root_limit_mps: float
    joint_limit_mps: float


@dataclass(frozen=True)
class Repair:
    """What :func:`repair_glitches` did: the clean ``motion``, frames dropped at each end, frames at each end
    overwritten by the nearest good pose (``held_*``), runs interpolated (frames of the input, inclusive),
    Euler flips unwrapped, and the glitches found (on the unwrapped take)."""

    motion: Motion
    trimmed_start: int
    trimmed_end: int
    interpolated: tuple[tuple[int, int], ...]
    unwrapped: tuple[Glitch, ...]
    glitches: tuple[Glitch, ...]
    frame_time: float = 0.0
    held_start: int = 0
    held_end: int = 0

    def summary(self) -> str:
        """One line: what was found and done, in frames and seconds of the original take."""
        ft = self.frame_time
        parts = []
        if self.glitches:
            worst = max(self.glitches, key=lambda g: g.value / g.limit)
            events = len({(g.frame_start, g.frame_end) for g in self.glitches})
            parts.append(f"{events} run(s) of frames a body cannot make, worst {worst.describe(ft)}")
        if self.trimmed_start:
            parts.append(f"trimmed frames 0-{self.trimmed_start - 1} ({self.trimmed_start * ft:.3f} s) at the start")
        if self.trimmed_end:
            parts.append(f"trimmed the last {self.trimmed_end} frame(s) ({self.trimmed_end * ft:.3f} s)")
        if self.held_start:
            parts.append(f"held frame {self.held_start}'s pose over glitch frames 0-{self.held_start - 1} "
                         f"({self.held_start * ft:.3f} s) at the start")
        if self.held_end:
            parts.append(f"held the last good pose over the last {self.held_end} frame(s) ({self.held_end * ft:.3f} s)")
        for a, b in self.interpolated:
            parts.append(f"interpolated frames {a}-{b} ({a * ft:.3f}-{b * ft:.3f} s)")
        if self.unwrapped:
            joints = sorted({g.kind.split("(", 1)[1].rstrip(")") for g in self.unwrapped})
            parts.append(f"unwrapped {len(self.unwrapped)} Euler flip(s) in {', '.join(joints[:4])}"
                         + (f" and {len(joints) - 4} more joint(s)" if len(joints) > 4 else ""))
        return "; ".join(parts) if parts else "no glitches"


# -- Euler branches ----------------------------------------------------------------


def unwrap_euler(motion: Motion) -> tuple[Motion, tuple[Glitch, ...]]:
    """The take with every rotation channel continuous, and the flips that were undone.

    For joints with three distinct rotation axes, a jump to the other Euler solution of
    the same rotation is undone first (the alternative is taken wherever it is the
    nearer one by more than 90 degrees); then each channel is unwrapped by whole turns.
    World positions are unchanged (to rounding): the rotations are the same.
    """
    sk = motion.skeleton
    values = motion.values.copy()
    found: list[Glitch] = []
    if motion.frame_count < 2:
        return motion, ()
    for j, chans in enumerate(sk.channels):
        cols = [sk.channel_starts[j] + k for k, c in enumerate(chans) if c.endswith("rotation")]
        if not cols:
            continue
        order = sk.rotation_order(j)
        ang = values[:, cols]
        if len(cols) == 3 and len(set(order)) == 3:
            alt = ang + np.array([180.0, 0.0, 180.0])
            alt[:, 1] = 180.0 - ang[:, 1]
            d_orig = np.abs(wrap_deg(np.diff(ang, axis=0))).max(axis=1)
            d_alt = np.abs(wrap_deg(alt[1:] - ang[:-1])).max(axis=1)
            # a flip into the other branch, or back out of it: the parity says which frames to re-express
            flip = (d_orig > 90.0) & (d_alt + 90.0 < d_orig)
            if flip.any():
                parity = np.concatenate([[0], np.cumsum(flip)]) % 2 == 1
                ang = np.where(parity[:, None], alt, ang)
                for e in np.flatnonzero(flip):
                    found.append(Glitch(int(e), int(e) + 1, f"euler branch ({sk.names[j]})", float(d_orig[e]), 90.0))
        jumps = np.abs(np.diff(ang, axis=0)) > 180.0
        if jumps.any():
            for e in np.flatnonzero(jumps.any(axis=1)):
                found.append(Glitch(int(e), int(e) + 1, f"euler wrap ({sk.names[j]})",
                                    float(np.abs(np.diff(ang[e:e + 2], axis=0)).max()), 180.0))
            ang = np.unwrap(ang, period=360.0, axis=0)
        values[:, cols] = ang
    if not found:
        return motion, ()
    found.sort(key=lambda g: (g.frame_start, g.kind))
    return Motion(sk, motion.frame_time, values, motion.warnings, motion.source), tuple(found)


# -- speed glitches ----------------------------------------------------------------


def _scale(motion: Motion, scale: float | None, height: float | None) -> tuple[float, float]:
    """(metres per file unit, figure height in metres)."""
    h = height if height is not None else skeleton_height(motion, up_axis(motion))
    s = scale if scale is not None else metres_per_unit(h)
    return s, h * s


def _speeds(motion: Motion, scale: float) -> tuple[np.ndarray, np.ndarray]:
    """Per transition f -> f+1 (F-1): the fastest root's speed and every joint's speed relative to its own
    figure's root (F-1 x J), m/s (a file may hold several figures, one root each)."""
    sk = motion.skeleton
    p = forward_kinematics(motion).positions * scale
    own_root = np.arange(sk.joint_count)
    for j, parent in enumerate(sk.parents):  # parents precede children, so one pass finds every root
        if parent >= 0:
            own_root[j] = own_root[parent]
    roots = p[:, sk.roots]
    root_v = np.linalg.norm(np.diff(roots, axis=0), axis=-1).max(axis=1) / motion.frame_time
    rel = p - p[:, own_root]
    joint_v = np.linalg.norm(np.diff(rel, axis=0), axis=-1) / motion.frame_time
    return root_v, joint_v


def _clusters(bad: np.ndarray, gap: int) -> list[tuple[int, int]]:
    """Runs of bad transitions (indices) no more than ``gap`` apart, as (first, last)."""
    idx = np.flatnonzero(bad)
    if idx.size == 0:
        return []
    breaks = np.flatnonzero(np.diff(idx) > gap)
    starts = np.concatenate([[idx[0]], idx[breaks + 1]])
    ends = np.concatenate([idx[breaks], [idx[-1]]])
    return [(int(a), int(b)) for a, b in zip(starts, ends, strict=True)]


def find_glitches(
    motion: Motion, *, scale: float | None = None, height: float | None = None,
    root_limit_mps: float = ROOT_SPEED_LIMIT_MPS, joint_limit_mps: float = JOINT_SPEED_LIMIT_MPS,
) -> GlitchReport:
    """Frames of ``motion`` a body cannot make (root or joint speeds beyond the limits, see the module).

    ``scale`` is metres per file unit and ``height`` the figure's height in file units
    (both estimated when not given).  A run of impossible transitions f -> f+1 that lie
    within a few frames of each other is one glitch; its frames (the mask) are those
    between its first and last bad transition, or the frame after a single one.
    Run :func:`unwrap_euler` first if the channels are to be used as well: speeds come
    from world positions, which Euler flips do not move.
    """
    s, h_m = _scale(motion, scale, height)
    return _detect(motion, s, h_m, root_limit_mps, joint_limit_mps)[0]


def _detect(motion: Motion, s: float, h_m: float, root_limit_mps: float,
            joint_limit_mps: float) -> tuple[GlitchReport, np.ndarray]:
    """:func:`find_glitches` at ``s`` metres per unit for a figure ``h_m`` metres tall, and the worst joint
    speed (m/s, relative to the root) of every transition, which repair reads the glitches' ramps from."""
    # a rig with no measurable height (all offsets zero, a test skeleton) keeps the adult limits
    k = h_m / REFERENCE_HEIGHT_M if h_m >= 0.2 else 1.0
    rl, jl = root_limit_mps * k, joint_limit_mps * k
    mask = np.zeros(motion.frame_count, bool)
    if motion.frame_count < 2:
        return GlitchReport(mask, (), rl, jl), np.zeros(0)
    root_v, joint_v = _speeds(motion, s)
    worst_joint = joint_v.argmax(axis=1)
    worst_v = joint_v[np.arange(len(worst_joint)), worst_joint]
    bad = (root_v > rl) | (worst_v > jl)
    gap = max(1, int(round(0.05 / motion.frame_time)))  # bad transitions within 50 ms belong to one event
    glitches = []
    for a, b in _clusters(bad, gap):
        lo, hi = a + 1, max(a + 1, b)
        mask[lo:hi + 1] = True
        # one entry per kind that broke its limit, over the same frames
        if root_v[a:b + 1].max() > rl:
            glitches.append(Glitch(lo, hi, "root speed", float(root_v[a:b + 1].max()), rl))
        if worst_v[a:b + 1].max() > jl:
            e = a + int(worst_v[a:b + 1].argmax())
            glitches.append(Glitch(lo, hi, f"joint speed ({motion.skeleton.names[worst_joint[e]]})",
                                   float(worst_v[e]), jl))
    return GlitchReport(mask, tuple(glitches), rl, jl), worst_v


def _run_ok(values: np.ndarray, motion: Motion, lo: int, hi: int, scale: float, rl: float, jl: float) -> bool:
    """Whether frames lo-1 .. hi+1 of ``values`` move within the limits."""
    window = Motion(motion.skeleton, motion.frame_time, values[lo - 1:hi + 2])
    root_v, joint_v = _speeds(window, scale)
    return bool(root_v.max() <= rl and joint_v.max() <= jl)


def _ramp(worst: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """Per transition f -> f+1: whether its ``worst`` joint speed (relative to the root) is above ``RAMP_FACTOR``
    times the take's median over transitions outside the glitch ``mask`` (the take's own robust pace)."""
    if worst.size == 0:
        return np.zeros(0, bool)
    calm = ~(mask[1:] | mask[:-1])
    typical = float(np.median(worst[calm])) if calm.any() else float(np.median(worst))
    return worst > RAMP_FACTOR * typical if typical > 0 else np.zeros(worst.shape, bool)


def repair_glitches(
    motion: Motion, *, scale: float | None = None, height: float | None = None,
    max_repair_s: float = MAX_REPAIR_S, edge_s: float = EDGE_S, hold_s: float = HOLD_S, trim_s: float = TRIM_S,
    root_limit_mps: float = ROOT_SPEED_LIMIT_MPS, joint_limit_mps: float = JOINT_SPEED_LIMIT_MPS,
) -> Repair:
    """A take with Euler flips unwrapped and speed glitches trimmed or interpolated (GlitchError if it cannot be).

    Glitches that start within ``edge_s`` of the take's start are trimmed with every
    frame before them (likewise at the end); a trim of at most ``hold_s`` holds the
    nearest good pose over those frames instead, keeping the take's length.  An interior
    run is replaced by slerp of each joint's rotation and linear interpolation of
    positions between the good frames either side; when the interpolation itself would
    still be too fast (a step, not a spike), the run grows a frame on each side until it
    is not.  A glitch within ``trim_s`` of an end that interpolation cannot mend (a jump
    that does not come back: the frames beyond it are the wrong ones) is trimmed with
    them; any other run longer than ``max_repair_s`` is refused, naming its frames and seconds.
    """
    clean, flips = unwrap_euler(motion)
    s, h_m = _scale(clean, scale, height)
    # one forward kinematics of the take gives both the glitches and the pace their ramps are judged by
    report, worst = _detect(clean, s, h_m, root_limit_mps, joint_limit_mps)
    mend = _Mending(clean, motion.source or "the take", s, report.root_limit_mps, report.joint_limit_mps,
                    _ramp(worst, report.mask), max_repair_s, trim_s)
    edge = max(1, int(round(edge_s / clean.frame_time)))
    for g in report.glitches:
        if g.frame_start - 1 < edge:
            mend.trim_start = max(mend.trim_start, g.frame_end + 1)
        elif g.frame_end + 1 >= mend.n - edge:
            mend.trim_end = max(mend.trim_end, mend.n - g.frame_start)
        else:
            mend.interior(g)
    mend.trim_ramps()
    held_start, held_end = mend.hold_short_trims(hold_s)
    out = Motion(clean.skeleton, clean.frame_time, mend.kept(), motion.warnings, motion.source)
    return Repair(out, mend.trim_start, mend.trim_end, tuple(mend.runs), flips, report.glitches, clean.frame_time,
                  held_start, held_end)


class _Mending:
    """The state of one :func:`repair_glitches`: the take's ``values`` as mended so far, the frames to trim at
    each end, and the runs interpolated (inclusive frames); ``ramp`` per transition is the take's robust pace
    test (:func:`_ramp`), ``scale`` / ``rl`` / ``jl`` the speed limits' terms (:func:`_run_ok`)."""

    def __init__(self, clean: Motion, name: str, scale: float, rl: float, jl: float, ramp: np.ndarray,
                 max_repair_s: float, trim_s: float) -> None:
        self.clean, self.name, self.scale, self.rl, self.jl, self.ramp = clean, name, scale, rl, jl, ramp
        self.max_repair_s, self.trim_s = max_repair_s, trim_s
        self.ft, self.n = clean.frame_time, clean.frame_count
        self.longest = max(1, int(round(max_repair_s / self.ft)))
        self.reach = max(1, int(round(EDGE_RAMP_S / self.ft)))
        self.values = clean.values.copy()
        self.trim_start, self.trim_end = 0, 0
        self.runs: list[tuple[int, int]] = []

    def interior(self, g: Glitch) -> None:
        """Interpolate over glitch ``g`` and its ramp, widening the run until it moves within the limits; trim
        instead when it is within ``trim_s`` of an end; GlitchError when neither can be done."""
        lo, hi = g.frame_start, g.frame_end
        if any(a <= lo and hi <= b for a, b in self.runs):
            return  # the same frames broke both limits: already repaired
        lo, hi = self._with_ramp(lo, hi)
        values, n, ft = self.values, self.n, self.ft
        while True:
            if hi - lo + 1 > self.longest or lo - 1 < self.trim_start or hi + 1 >= n - self.trim_end:
                self._trim_instead(g)
                return
            anchors = Motion(self.clean.skeleton, ft, values[[lo - 1, hi + 1]])
            kept = values[lo:hi + 1].copy()
            values[lo:hi + 1] = sample_at(anchors, np.arange(1, hi - lo + 2) / (hi - lo + 2)).values
            if _run_ok(values, self.clean, lo, hi, self.scale, self.rl, self.jl):
                self.runs.append((lo, hi))
                return
            values[lo:hi + 1] = kept  # still too fast: a step, not a spike; widen the run
            lo, hi = lo - 1, hi + 1

    def _with_ramp(self, lo: int, hi: int) -> tuple[int, int]:
        """The glitch's ramp: the anchor frames either side still far off the take's own speeds belong to it."""
        for _ in range(self.reach):
            if lo - 2 >= max(self.trim_start, 0) and self.ramp[lo - 2]:
                lo -= 1
        for _ in range(self.reach):
            if hi + 2 < self.n - self.trim_end and self.ramp[hi + 1]:
                hi += 1
        return lo, hi

    def _trim_instead(self, g: Glitch) -> None:
        """A glitch interpolation cannot mend: trimmed with the frames beyond it when near an end, else refused."""
        ft, n = self.ft, self.n
        if g.frame_start * ft <= self.trim_s:
            self.trim_start = max(self.trim_start, g.frame_end + 1)
        elif (n - g.frame_end - 1) * ft <= self.trim_s:
            self.trim_end = max(self.trim_end, n - g.frame_start)
        else:
            raise GlitchError(
                f"{self.name}: {g.describe(ft)}, a body cannot move so; the good frames around it are more than "
                f"{self.max_repair_s:g} s apart, too long to interpolate, and more than {self.trim_s:g} s from "
                f"either end of the take to trim: re-record or cut the take there")

    def trim_ramps(self) -> None:
        """A trimmed glitch's ramp goes with it: the first (last) frames kept must not still be off."""
        n, ramp, runs = self.n, self.ramp, self.runs
        if self.trim_start:
            for _ in range(self.reach):  # the move from the first frame kept is still far off: that frame goes too
                if self.trim_start < n - 2 and ramp[self.trim_start] and all(self.trim_start + 1 < a for a, _ in runs):
                    self.trim_start += 1
        if self.trim_end:
            for _ in range(self.reach):
                last = n - self.trim_end - 1  # the last frame kept
                if last > self.trim_start + 1 and ramp[last - 1] and all(b < last - 1 for _, b in runs):
                    self.trim_end += 1
        if self.trim_start + self.trim_end >= n:
            raise GlitchError(f"{self.name}: every frame is part of a glitch; nothing is left to keep")

    def hold_short_trims(self, hold_s: float) -> tuple[int, int]:
        """Trims of at most ``hold_s`` become holds of the nearest good pose (the take keeps its length);
        the frames held at the start and at the end."""
        values, n, ft = self.values, self.n, self.ft
        held_start = held_end = 0
        if 0 < self.trim_start * ft <= hold_s + 1e-12:
            values[:self.trim_start] = values[self.trim_start]
            held_start, self.trim_start = self.trim_start, 0
        if 0 < self.trim_end * ft <= hold_s + 1e-12:
            values[n - self.trim_end:] = values[n - self.trim_end - 1]
            held_end, self.trim_end = self.trim_end, 0
        return held_start, held_end

    def kept(self) -> np.ndarray:
        """The mended values without the trimmed frames."""
        if self.trim_start or self.trim_end:
            return self.values[self.trim_start:self.n - self.trim_end]
        return self.values

