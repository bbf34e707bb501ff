"""End-to-end synthesis: a show's step timeline and stage plan -> one motion per dancer (paper section 5).

For each dancer:

1. **Specification.**  The entries of ``show.steps`` that apply to the dancer,
   measure by measure: the dancer's own entries win over its groups', an inner
   group's over an outer one's, and at the same level a later entry over an
   earlier one.  Consecutive measures of one entry form one spec item.
2. **Exact sequencing** of each run of consecutive measures with steps over the
   measure-synchronous motion graph (:func:`~rehearse.synth.sequencing.sequence`).
   A run that cannot be danced exactly gives :class:`~rehearse.synth.sequencing.Feedback`
   (what to record) instead of a motion: the dancer gets no BVH, the report and
   the to-record list say why.
3. **Measures without a step hold a pose.**  Before the first step the dancer
   stands in the first clip's first pose; after a step, in that step's last pose,
   until the next step starts (the join blends out of the hold as out of a clip).
   A hold is reported per measure as ``"hold"``; the choreographer sees that
   nothing was asked for there.  A dancer with no step at all is an error.
4. **Variations of each clip.**  With a plan, where the library holds locomotion
   variations of a sequenced clip (same structural component and style, joinable to
   both neighbours, turning alike) and a mix of them travels clearly nearer the plan
   (:data:`BLEND_GAIN`), the clip is danced as that mix (forward + sideways ->
   diagonal; :func:`~rehearse.synth.following.choose_variations` and
   :func:`~rehearse.synth.following.blend_motions`; the sequenced clip keeps at
   least :data:`BLEND_KEEP`).  A step entry's ``"upper": STYLE`` constraint dances
   that style's upper body on the sequenced lower body
   (:func:`~rehearse.synth.variation.recombine`).  The report says per measure what
   was mixed in and how far the clip's own travel is from the plan's.
5. **Joins** (:func:`~rehearse.synth.joins.join`) in the clips' own time, then one
   **retiming** of the whole joined motion onto the song: a piecewise-linear map
   sends every clip measure boundary to the song's measure boundary on the
   library's frame grid, so clips recorded at another tempo dance on this song's
   measures, and a clip start is never more than half a frame from its measure.
   The crowd **time warp** (below) is folded into this map, so the motion is
   resampled once.
6. **Following the plan**: sequencing prefers, among exact matches, the locomotion
   variations whose travel is closest to what the plan asks per measure; then each
   measure end is placed on the plan's (x, y, facing) target
   (:func:`~rehearse.synth.following.follow_path`).  A plan too fast to dance leaves
   the motion placed on the first mark, and the report says which measures.
   Then every foot contact is held on its footprint by leg IK
   (:func:`~rehearse.synth.joins.plant_contacts`): the root moved under the feet.
7. **Crowd variation** per dancer, seeded from ``seed`` and the dancer's id
   (:mod:`~rehearse.synth.variation`): a time warp that keeps every measure
   boundary (in the retiming, so following and planting see it: it can neither
   move a mark nor slide a foot), and upper-body amplitude around the mean pose
   after planting (the lower body is untouched).

Everything is in memory; :mod:`rehearse.commands.synth` writes the files.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import dataclasses
import difflib
import multiprocessing as mp
import zlib
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np
from threadpoolctl import threadpool_limits

from ..errors import RehearseError
from ..library.locomotion import facing_angles
from ..library.steps import Clip, meter_text
from ..motion.kinematics import Pose, forward_kinematics
from ..motion.resample import sample_at
from ..motion.rotations import wrap_deg
from ..motion.skeleton import Motion
from ..show.model import StepEntry
from . import metrics
from .following import blend_motions, choose_variations, follow_limited, wanted_locomotion
from .graph import Component, MotionGraph, component_of
from .joins import join, move_on_floor, plant_contacts
from .sequencing import (
    TURN_METRES_PER_DEG,
    Feedback,
    NoSequenceError,
    SpecError,
    SpecItem,
    StepSequence,
    check_spec,
    locomotion_array,
    locomotion_costs,
    sequence,
)
from .variation import recombine, sample_scaled, warp_positions

TYPE_CHECKING = False  # (type checkers read it as True)
if TYPE_CHECKING:
    from ..music.timeline import TempoMap
    from ..show.document import Show

# Crowd variation strengths: a time warp of up to this share of a measure, upper-body amplitude within this range.
TIME_WARP_STRENGTH = 0.05
# a measure whose end is further than this from its mark is not called followed (m)
FOLLOWED_RESIDUAL_M = 0.05
UPPER_BODY_SCALE = (0.85, 1.15)
# A metre of locomotion mismatch in a measure weighs as 0.3 m of pose distance at a join: on the demo show this
# picks the variations that travel as planned without trading away smooth joins (1.0 made joins rougher).
LOCOMOTION_WEIGHT = 0.3

# In a mix of locomotion variations (plan following), the clip sequencing chose keeps at least this weight,
# and a mix is made only when it takes at least BLEND_GAIN of the travel mismatch away.
BLEND_KEEP = 0.5
BLEND_GAIN = 0.25
# ... and mixes only variations whose turn per measure is within this of the chosen clip's (degrees)
BLEND_TURN_DEG = 45.0

_CONSTRAINT_KEYS = {"foot": "foot", "start": "start_pose", "start_pose": "start_pose", "end": "end_pose",
                    "end_pose": "end_pose", "style": "style", "upper": "upper", "upper_style": "upper"}


class SynthesisError(RehearseError, ValueError):
    """A show or library that cannot be synthesized; the message says what is missing and how to add it."""


@dataclass
class DancerFeedback:
    """Why a dancer's steps in song measures ``first``..``last`` cannot be danced from the library."""

    dancer: str
    first: int
    last: int
    feedback: Feedback

    def to_json(self) -> dict:
        fb = self.feedback
        return {"dancer": self.dancer, "measures": [self.first, self.last], "summary": fb.summary,
                "problems": list(fb.problems), "suggestions": list(fb.suggestions),
                "nearest": [{"clips": s.clip_ids, "off_the_list_measures": [self.first + m for m in s.mismatches]}
                            for s in fb.nearest]}


@dataclass(frozen=True)
class MeasureWarning:
    """A stretch of a dancer's measures ``first``..``last`` danced, but not as asked: ``message`` says what the
    viewer sees (off the mark, feet sliding), ``record`` what to record or change so it can be (empty if
    nothing to record would help), ``kind`` is "travel" (the plan moves the dancer further than planted feet
    allow) or "skate" (grounded feet slide)."""

    dancer: str
    first: int
    last: int
    kind: str
    message: str
    record: str

    def to_json(self) -> dict:
        return {"dancer": self.dancer, "measures": [self.first, self.last], "kind": self.kind,
                "message": self.message, "record": self.record}

    def line(self) -> str:
        """The console line: dancer, measures, what is wrong."""
        where = f"measure {self.first}" if self.first == self.last else f"measures {self.first}-{self.last}"
        return f"warning: {self.dancer} {where}: {self.message}"


@dataclass
class Synthesis:
    """``motions``: dancer id -> Motion on the library's skeleton and frame rate, one frame per song
    frame from the first measure's downbeat to the last measure's end; ``report``: JSON-ready
    per dancer and measure; ``feedback``: dancers whose steps cannot be danced exactly."""

    motions: dict[str, Motion]
    report: dict
    feedback: list[DancerFeedback] = field(default_factory=list)
    # dancer id -> what ``synthesize``'s ``sink`` returned for the dancer's motion (e.g. the BVH path written)
    sunk: dict[str, object] = field(default_factory=dict)
    # measures danced but not as asked (too far to travel with planted feet, feet sliding): named, never hidden
    warnings: list[MeasureWarning] = field(default_factory=list)

    def record_list(self, references: Sequence[str] = ()) -> str:
        """All feedback and every warning's request as one Markdown to-record list for the dancers (empty string
        when there is none).  ``references``: lines naming video of the steps asked for (see
        :func:`video_references`), listed at the end."""
        if not self.feedback and not self.warnings:
            return ""
        parts = []
        if self.warnings:
            lines = ["# To record or change: measures danced, but not as planned", ""]
            for w in self.warnings:
                lines.append(f"- [ ] {w.dancer}, {'measure ' + str(w.first) if w.first == w.last else f'measures {w.first}-{w.last}'}: "
                             f"{w.record or 'nothing to record: change the plan'} ({w.message})")
            parts.append("\n".join(lines) + "\n")
        for f in self.feedback:
            text = f.feedback.to_record_list()
            parts.append(f"<!-- {f.dancer}, measures {f.first}-{f.last} -->\n"
                         + text.replace("# To record", f"# To record for {f.dancer} (measures {f.first}-{f.last})", 1))
        if references:
            parts.append("\n".join(["## Video in the library to learn these from (video only: record them with the "
                                    "suit to synthesize them)", "", *[f"- {r}" for r in references]]) + "\n")
        return "\n".join(parts)


def video_references(show: Show, result: Synthesis, clips: Sequence) -> list[str]:
    """For each step the record list asks for (a dancer's steps in the measures of its feedback or warnings)
    that video-only clips of the library show (``clips``: :class:`rehearse.library.footage.VideoClip`), one
    line naming the step and those clips: the dancers learn it from the video, then record it in the suit."""
    by_step: dict[str, list[str]] = {}
    for c in clips:
        if c.step:
            by_step.setdefault(c.step, []).append(c.id)
    if not by_step:
        return []
    spans = [(f.dancer, f.first, f.last) for f in result.feedback] + [(w.dancer, w.first, w.last)
                                                                      for w in result.warnings]
    song_measures = show.music.tempo_map.measure_count
    runs: dict[str, list[Run]] = {}
    asked: list[str] = []
    for dancer, first, last in spans:
        if dancer not in runs:  # what the dancer dances, after precedence: an overridden group entry is not asked for
            runs[dancer] = dancer_runs(show, dancer, song_measures)
        for run in runs[dancer]:
            m = run.first
            for item in run.items:
                if m <= last and m + item.measures - 1 >= first and item.step not in asked:
                    asked.append(item.step)
                m += item.measures
    return [f"{step}: {', '.join(by_step[step])}" for step in asked if step in by_step]


@dataclass(frozen=True)
class Run:
    """Consecutive song measures ``first``.. (1-based) with steps: the spec ``items`` and the show.steps index of each."""

    first: int
    items: tuple[SpecItem, ...]
    entries: tuple[int, ...]
    # per item: the style whose upper body is danced on the sequenced clips' lower body (recombination), or None
    upper: tuple[str | None, ...] = ()

    def upper_at(self, measure: int) -> str | None:
        """The upper-body style asked for at song ``measure`` (1-based) of this run."""
        m = self.first
        for item, up in zip(self.items, self.upper or (None,) * len(self.items), strict=True):
            if m <= measure < m + item.measures:
                return up
            m += item.measures
        return None

    @property
    def last(self) -> int:
        return self.first + sum(i.measures for i in self.items) - 1


# -- the specification ------------------------------------------------------------------------


def _item(entry: StepEntry, index: int, measures: int, at_start: bool, at_end: bool) -> tuple[SpecItem, str | None]:
    """The spec item of ``measures`` measures of show.steps[``index``], and the style of its upper body (None:
    the clip's own)."""
    kw: dict[str, str] = {}
    upper = None
    for k, v in entry.constraints.items():
        key = _CONSTRAINT_KEYS.get(str(k).lower())
        if key is None:
            raise SynthesisError(f"show.steps[{index}].constraints.{k}: unknown constraint; expected one of "
                                 "foot, start, end, style, upper")
        if key == "foot":
            v = str(v).upper()
            if v not in ("L", "R"):
                raise SynthesisError(f"show.steps[{index}].constraints.foot: expected L or R, got {v!r}")
        if key == "upper":
            upper = str(v)  # not sequenced: the upper body is taken from another clip afterwards
        elif not ((key == "start_pose" and not at_start) or (key == "end_pose" and not at_end)):
            kw[key] = str(v)  # (a pose asked for where another entry dances that measure does not apply)
    return SpecItem(entry.step, measures, **kw), upper


def dancer_runs(show: Show, dancer: str, song_measures: int) -> list[Run]:
    """The dancer's step specification as runs of consecutive measures (see the module doc for precedence).

    SynthesisError when an entry runs past the song's end (naming the measure) or has a bad constraint.
    """
    steps: list[StepEntry] = list(show.steps)
    owner = _measure_owners(show, dancer, song_measures)
    runs: list[Run] = []
    m = 0
    while m < song_measures:
        if owner[m] < 0:
            m += 1
            continue
        start = m
        items: list[SpecItem] = []
        entries: list[int] = []
        uppers: list[str | None] = []
        while m < song_measures and owner[m] >= 0:
            e = int(owner[m])
            k = m
            while k < song_measures and owner[k] == e:
                k += 1
            s = steps[e]
            entry_first = s.start_measure - 1
            entry_last = entry_first + s.measures - 1
            item, upper = _item(s, e, k - m, m == entry_first, k - 1 == entry_last)
            items.append(item)
            entries.append(e)
            uppers.append(upper)
            m = k
        runs.append(Run(start + 1, tuple(items), tuple(entries), tuple(uppers)))
    return runs


def _measure_owners(show: Show, dancer: str, song_measures: int) -> np.ndarray:
    """:meth:`Show.step_owners` over the song, after refusing any entry that runs past its end."""
    for i, s in enumerate(show.steps):
        first, n = s.start_measure, s.measures
        if first + n - 1 > song_measures:
            raise SynthesisError(
                f"show.steps[{i}]: '{s.step}' for {n} measures from measure {first} runs out of the song at "
                f"measure {song_measures + 1}: the song has {song_measures} measures")
    return show.step_owners(dancer, song_measures)


# -- the library --------------------------------------------------------------------------------


@dataclass
class LibraryData:
    """A library's graph, its clip motions (by clip id), frame rate, up axis and scale."""

    graph: MotionGraph
    motions: dict[str, Motion]
    fps: float
    up: tuple[int, float]
    metres_per_unit: float
    _retimed: dict[tuple[str, int], Motion] = field(default_factory=dict, repr=False)
    # (clip index, song frames per measure) -> (grounded foot speeds cm/s, frame changes m) of the source as danced
    # (retimed to the song's measure), and its frame changes as recorded (m)
    source_measures: dict[tuple[int, float], tuple[np.ndarray, np.ndarray, np.ndarray]] = field(
        default_factory=dict, repr=False)

    @cached_property
    def clip_index(self) -> dict[str, int]:
        """Clip id -> its index in the graph."""
        return {c.id: i for i, c in enumerate(self.graph.clips)}

    def bounds(self, clip_index: int) -> np.ndarray:
        """The clip's measure boundaries (fractional frames); its first and last frame when it has none."""
        clip = self.graph.clips[clip_index]
        if len(clip.boundaries) >= 2:
            return np.asarray(clip.boundaries, dtype=float)
        return np.array([0.0, self.motions[clip.id].frame_count - 1.0])

    def retimed(self, clip_index: int, song_frames_per_measure: float) -> Motion:
        """The clip at the song's tempo (a measure ``song_frames_per_measure`` frames long): the source as
        the dancers use it, for the reference measures (skate, frame change)."""
        clip = self.graph.clips[clip_index]
        key = (clip.id, int(round(song_frames_per_measure * 1000)))
        if key not in self._retimed:
            m = self.motions[clip.id]
            b = self.bounds(clip_index)
            n = int(np.floor((len(b) - 1) * song_frames_per_measure)) + 1
            song = np.arange(len(b)) * song_frames_per_measure
            self._retimed[key] = sample_at(m, np.interp(np.arange(n), song, b))
        return self._retimed[key]


def load_library(library: object) -> LibraryData:
    """Graph and motions of a :class:`~rehearse.library.StepLibrary`.

    SynthesisError for an empty library (how to fill it) or clip files on more than one skeleton.
    """
    clips = library.clips()  # type: ignore[attr-defined]
    root = library.root  # type: ignore[attr-defined]
    if not clips:
        raise SynthesisError(f"the step library {root} is empty; fill it with 'rehearse library import {root} "
                             "TAKE.bvh --song SONG.mid --annotate \"1-2=step:NAME,foot:L\"' (or --detect-beat)")
    skeleton = library.skeleton  # type: ignore[attr-defined]
    motions: dict[str, Motion] = {}
    for c in clips:
        m = library.motion(c.id)  # type: ignore[attr-defined]
        diffs = skeleton.topology_differences(m.skeleton) if skeleton is not None else []
        if diffs:
            raise SynthesisError(f"the library {root} holds two skeletons: clip {c.id} differs from the library's "
                                 f"({'; '.join(diffs[:3])}); one library holds one skeleton, so re-import that take "
                                 "into a library of its own")
        motions[c.id] = m
    fts = {round(m.frame_time, 9) for m in motions.values()}
    if len(fts) > 1:
        raise SynthesisError(f"the library {root} holds clips at {len(fts)} frame rates; one library has one")
    up = library.up or (1, 1.0)  # type: ignore[attr-defined]
    mpu = library.metres_per_unit or 1.0  # type: ignore[attr-defined]
    graph = MotionGraph.from_motions(clips, [motions[c.id] for c in clips], metres_per_unit=mpu, up=up)
    fps = library.fps or next(iter(motions.values())).fps  # type: ignore[attr-defined]
    return LibraryData(graph, motions, float(fps), up, mpu)


def check_steps(show: Show, graph: MotionGraph) -> None:
    """SpecError naming the show.steps entry whose step the library lacks, with the nearest names."""
    for i, s in enumerate(show.steps):
        try:
            check_spec(graph, [SpecItem(s.step, s.measures)])
        except SpecError as exc:
            raise SpecError(f"show.steps[{i}] (group {s.group!r}, measure {s.start_measure}): {exc}") from None


# -- placing motion on the stage ----------------------------------------------------------------


def place_on_stage(motion: Motion, frame: int, target: Sequence[float], *, up: tuple[int, float],
                   metres_per_unit: float) -> Motion:
    """``motion`` moved on the floor and turned about the vertical, rigidly, so that at ``frame`` its
    root stands on stage point (x, y) metres facing bearing ``target[2]`` degrees (rehearse.stage)."""
    ground, yaw, _ = facing_angles(motion.slice(frame, frame + 1), up)  # only the frame placed needs FK
    # the facing angle is the stage bearing; stage (x, y) is the floor's (b, -a) axes turned by the up sign
    # (see rehearse.synth.metrics for the floor-to-stage map)
    dest = np.array([-float(target[1]), up[1] * float(target[0])]) / metres_per_unit
    v = move_on_floor(motion, up, np.radians(float(target[2])) - float(yaw[0]), ground[0], dest)
    return Motion(motion.skeleton, motion.frame_time, v, source=motion.source)


def _follow(motion: Motion, boundaries: np.ndarray, targets: np.ndarray | None,
            lib: LibraryData) -> tuple[Motion, dict, Pose | None, np.ndarray | None]:
    """Every measure end on the plan (:func:`~rehearse.synth.following.follow_limited`): the motion, how it was
    placed, its FK positions and the ground contacts to plant.

    A measure that asks more travel than planted feet allow is followed as far as they do and named in
    ``placement["limited"]`` (with what it needed, what was danced and how far off the mark it ends); the
    rest of the show is still followed.
    """
    if targets is None:
        return (motion, {"following": False, "why": "the show has no plan: the motion stays where the clips put it",
                         "limited": []}, None, None)
    goal = targets.copy()
    goal[:, 2] = np.radians(goal[:, 2])
    got = follow_limited(motion, boundaries, goal[1:], up=lib.up, metres_per_unit=lib.metres_per_unit,
                         start=goal[0])
    placement = {"following": True, "max_residual_m": float(np.max(got.residual)) if got.residual.size else 0.0,
                 "limited": [{"measure": x.measure, "needed_m": x.needed_m, "danced_m": x.danced_m,
                              "residual_m": x.residual_m, "message": x.message()} for x in got.limited]}
    return got.motion, placement, got.pose, got.contacts


def _crowd_warp(frames: int, song: np.ndarray, rng: np.random.Generator) -> tuple[np.ndarray, float]:
    """Crowd variation drawn from ``rng`` (:mod:`~rehearse.synth.variation`): the time warp (for each output
    frame, the unwarped output frame it shows; every measure boundary kept) and the upper-body scale."""
    scale = float(rng.uniform(*UPPER_BODY_SCALE))
    return warp_positions(frames, song, rng, TIME_WARP_STRENGTH), scale


# -- one dancer ---------------------------------------------------------------------------------


@dataclass
class _Piece:
    """One stretch of the joined motion: a clip (``clip`` index into the graph) or a hold (``clip`` = -1)."""

    motion: Motion
    b0: float
    b1: float
    first: int  # 1-based song measure
    measures: int
    clip: int = -1
    cost: float | None = None
    blend: dict[str, float] | None = None  # locomotion variations mixed for this clip: clip id -> weight
    upper: str | None = None  # the clip whose upper body was danced on this one's lower body
    travel_off: list[float] | None = None  # per measure: metres between the clip's own travel and the plan's


def _hold(pose: np.ndarray, motion: Motion, frames: float) -> Motion:
    """A still pose lasting ``frames`` frames (plus two, so a join can blend into it)."""
    n = int(np.ceil(frames)) + 2
    return Motion(motion.skeleton, motion.frame_time, np.repeat(pose[None, :], n, axis=0), source="hold")


def _pieces(runs: list[Run], seqs: list[StepSequence], lib: LibraryData, song: np.ndarray,
            song_measures: int) -> list[_Piece]:
    """Clips of every run and holds in the gaps, covering song measures 1..song_measures in order."""
    clips = lib.graph.clips
    out: list[_Piece] = []
    m = 1
    for run, seq in zip(runs, seqs, strict=True):
        first_clip = clips[seq.clips[0]]
        first_motion = lib.motions[first_clip.id]
        if run.first > m:  # measures without a step: hold the last pose (before the first step: the first one)
            if out:
                prev = out[-1]
                pose = prev.motion.values[int(np.clip(np.rint(prev.b1), 0, prev.motion.frame_count - 1))]
            else:
                b0 = lib.bounds(seq.clips[0])[0]
                pose = first_motion.values[int(np.clip(np.rint(b0), 0, first_motion.frame_count - 1))]
            length = song[run.first - 1] - song[m - 1]
            out.append(_Piece(_hold(pose, first_motion, length), 0.0, length, m, run.first - m))
        for k, (c, start) in enumerate(zip(seq.clips, seq.starts, strict=True)):
            b = lib.bounds(c)
            cost = seq.transition_costs[k - 1] if k > 0 else None
            out.append(_Piece(lib.motions[clips[c].id], float(b[0]), float(b[-1]), run.first + start,
                              clips[c].measure_count, c, cost))
        m = run.last + 1
    if m <= song_measures:
        prev = out[-1]
        pose = prev.motion.values[int(np.clip(np.rint(prev.b1), 0, prev.motion.frame_count - 1))]
        length = song[song_measures] - song[m - 1]
        out.append(_Piece(_hold(pose, prev.motion, length), 0.0, length, m, song_measures - m + 1))
    return out


def _on_frames_of(lib: LibraryData, src: int, dst: int) -> Motion:
    """Clip ``src`` resampled onto clip ``dst``'s frames, measure boundary on measure boundary (the frames
    outside the boundaries at the same rate as the nearest measure): the two can then be mixed frame by frame."""
    m, n = lib.motions[lib.graph.clips[src].id], lib.motions[lib.graph.clips[dst].id].frame_count
    bs, bd = lib.bounds(src), lib.bounds(dst)
    if bs.size != bd.size:  # measures that do not pair up: first boundary on first, last on last
        bs, bd = bs[[0, -1]], bd[[0, -1]]
    f = np.arange(n, dtype=float)
    at = np.interp(f, bd, bs)
    lo, hi = f < bd[0], f > bd[-1]
    at[lo] = bs[0] + (f[lo] - bd[0]) * (bs[1] - bs[0]) / (bd[1] - bd[0])
    at[hi] = bs[-1] + (f[hi] - bd[-1]) * (bs[-1] - bs[-2]) / (bd[-1] - bd[-2])
    return sample_at(m, np.clip(at, 0.0, m.frame_count - 1.0))


def _mismatch(locomotion: np.ndarray, wanted: np.ndarray) -> float:
    """How far per-measure travel (M x 3: forward m, left m, turn degrees) is from the plan's: metres summed over
    the measures, a turn's degrees counted as the sequencing's locomotion cost does (TURN_METRES_PER_DEG)."""
    d = np.asarray(locomotion) - np.asarray(wanted)
    return float(np.linalg.norm(d[:, :2], axis=1).sum() + TURN_METRES_PER_DEG * np.abs(wrap_deg(d[:, 2])).sum())


def _mix_weights(lib: LibraryData, p: _Piece, same: list[int], wanted: np.ndarray) -> np.ndarray | None:
    """Weights over the variations ``same`` (the sequenced clip among them) whose mix of travel comes nearest
    ``wanted`` (M x 3), or None when no mix is clearly nearer than the sequenced clip alone."""
    loco = np.stack([locomotion_array(lib.graph.clips[i].locomotion) for i in same])
    here = same.index(p.clip)
    # the sequenced clip keeps at least BLEND_KEEP: sequencing chose it for its joins too, so a mix may adjust
    # its travel, not swap it for a clip the joins were not chosen for.  With w = keep e + (1 - keep) u, the
    # nearest mix is u's nearest to (want - keep loco) / (1 - keep).
    u = choose_variations(list(loco), (wanted - BLEND_KEEP * loco[here]) / (1.0 - BLEND_KEEP), insert_turns=True)
    w = (1.0 - BLEND_KEEP) * u
    w[here] += BLEND_KEEP
    # only a mix that travels clearly nearer the plan is worth its blur: with BLEND_GAIN of the mismatch gone
    # (on the demo's takes, whose measures travel alike, a mix would gain 3 %, and it is not made)
    if _mismatch(np.tensordot(w, loco, axes=(0, 0)), wanted) > (1.0 - BLEND_GAIN) * _mismatch(loco[here], wanted):
        return None
    return w


def _variants(pieces: list[_Piece], runs: list[Run], lib: LibraryData, targets: np.ndarray | None, *,
              blend: bool = True) -> list[_Piece]:
    """Which variations each sequenced clip is danced with: with a plan (and ``blend``), the mix of its
    locomotion variations whose travel comes nearest the plan's (forward + sideways -> diagonal, paper 5.1.2);
    with an ``upper`` style, the clip of that style lending its upper body (recombination, paper 5.2.1).  With a
    plan, each clip piece also carries how far its own travel is from the plan's per measure.  Only the choice:
    :func:`_danced` makes the motion, once per walk."""
    clips = lib.graph.clips
    components, clusters = lib.graph.components(), lib.graph.clusters()
    goal = None
    if targets is not None:
        goal = targets.copy()
        goal[:, 2] = np.radians(goal[:, 2])
    out = []
    for k, p in enumerate(pieces):
        if p.clip < 0:
            out.append(p)
            continue
        c = clips[p.clip]
        mixed_in, off = None, None
        if goal is not None and len(c.locomotion) == c.measure_count:
            mixed_in, off = _travel_mix(lib, pieces, k, goal, components, blend)
        style = next((r.upper_at(p.first) for r in runs if r.first <= p.first <= r.last), None)
        upper = _upper_body_clip(lib, c, style, clusters.get(c.step, [])) if style is not None and style != c.style else None
        travel = None if off is None else [float(x) for x in np.linalg.norm(off[:, :2], axis=1)]
        out.append(_Piece(p.motion, p.b0, p.b1, p.first, p.measures, p.clip, p.cost, mixed_in, upper, travel))
    return out


def _travel_mix(lib: LibraryData, pieces: list[_Piece], k: int, goal: np.ndarray, components: dict[Component, list[int]],
                blend: bool) -> tuple[dict[str, float] | None, np.ndarray]:
    """For clip piece ``k`` on the plan ``goal`` (M x 3: x m, y m, bearing rad): the mix of its locomotion
    variations danced instead (clip id -> weight; None: the clip alone) and how far the danced travel is from
    the plan's per measure (measures x 3, as :func:`~rehearse.synth.following.wanted_locomotion`); ``components``
    as :meth:`MotionGraph.components`."""
    clips, p = lib.graph.clips, pieces[k]
    c = clips[p.clip]
    wanted = wanted_locomotion(goal[p.first - 1], goal[p.first: p.first + p.measures])
    own = locomotion_array(c.locomotion)
    before = pieces[k - 1].clip if k > 0 and pieces[k - 1].first + pieces[k - 1].measures == p.first else -1
    after = pieces[k + 1].clip if k + 1 < len(pieces) else -1
    # the variations that could stand in this clip's place: same component, style and length, joined
    # by the graph to both neighbours, and turning alike (a mix averages rotations frame by frame: a
    # clip with a half turn and one without would average to nonsense mid-turn)
    same = [i for i in components[component_of(c)] if i == p.clip or (
        clips[i].style == c.style and len(clips[i].locomotion) == c.measure_count
        and (before < 0 or np.isfinite(lib.graph.cost[before, i]))
        and (after < 0 or np.isfinite(lib.graph.cost[i, after]))
        and np.all(np.abs(wrap_deg(locomotion_array(clips[i].locomotion)[:, 2] - own[:, 2])) <= BLEND_TURN_DEG))]
    w = _mix_weights(lib, p, same, wanted) if blend and len(same) > 1 else None
    if w is None:
        return None, own - wanted
    mixed_in = {clips[i].id: float(x) for i, x in zip(same, w, strict=True) if x > 0}
    return mixed_in, np.tensordot(w, np.stack([locomotion_array(clips[i].locomotion) for i in same]),
                                  axes=(0, 0)) - wanted


def _upper_body_clip(lib: LibraryData, c: Clip, style: str, cluster: list[int]) -> str:
    """The id of the clip of ``c``'s step in ``style`` whose upper body is danced on ``c`` (same length, the one
    recorded at the same measure of its take when there is one, so the arms fit the phrase); SynthesisError
    naming the styles there are when there is none.  ``cluster``: the indices of the step's clips."""
    clips = lib.graph.clips
    other = [i for i in cluster if clips[i].style == style and clips[i].measure_count == c.measure_count]
    if not other:
        styles = sorted({str(clips[i].style) for i in cluster})
        raise SynthesisError(f"no {c.measure_count}-measure clip of '{c.step}' in style {style!r} to take the "
                             f"upper body from; the library has {', '.join(styles)}: record '{c.step}' in "
                             f"style {style!r} or change the 'upper' constraint")
    return clips[next((i for i in other if clips[i].first_measure == c.first_measure), other[0])].id


def _danced(p: _Piece, lib: LibraryData) -> Motion:
    """The motion of a piece as :func:`_variants` chose it: its clip, the mix of its variations, with another
    style's upper body."""
    index = lib.clip_index
    motion = p.motion
    if p.blend:
        mixed = [index[c] for c in p.blend]
        motion = blend_motions([p.motion if i == p.clip else _on_frames_of(lib, i, p.clip) for i in mixed],
                               np.array(list(p.blend.values())), up=lib.up)
    if p.upper:
        motion = recombine(_on_frames_of(lib, index[p.upper], p.clip), motion)
    return motion


def _joined_walk(pieces: list[_Piece], lib: LibraryData, song: np.ndarray, *,
                 plant_seams: bool = True) -> tuple[Motion, np.ndarray, np.ndarray]:
    """The pieces joined in the clips' own time, and its time map onto the song's frame grid: (joined motion,
    the joined motion's fractional frame to show at each output frame, the joined frame of every measure
    boundary).  ``plant_seams``: hold feet down across each seam (not needed when every contact is planted
    later)."""
    joined = join([_danced(p, lib) for p in pieces], lib.up, boundaries=[(p.b0, p.b1) for p in pieces],
                  plant_feet=plant_seams)
    # joined time of every measure boundary: each clip's own boundaries, holds evenly
    jb = [0.0]
    for p in pieces:
        b = lib.bounds(p.clip) if p.clip >= 0 else None
        if b is not None and len(b) == p.measures + 1:
            inner = b[1:] - p.b0
        else:
            inner = np.linspace(0.0, p.b1 - p.b0, p.measures + 1)[1:]
        base = jb[-1]
        jb.extend(float(base + x) for x in inner)
    joined_bounds = np.asarray(jb)
    frames = int(np.floor(song[-1] + 1e-9)) + 1
    positions = np.interp(np.arange(frames, dtype=float), song, joined_bounds)
    return joined, positions, joined_bounds


def _locomotion_cost(lib: LibraryData, run: Run, targets: np.ndarray | None) -> np.ndarray | None:
    """Per (spec measure, clip): how far the clip's own travel is from what the plan wants there (metres),
    so sequencing picks the locomotion variations that follow the path (paper 5.1.2); None without a plan."""
    if targets is None or LOCOMOTION_WEIGHT == 0:
        return None
    seg = targets[run.first - 1: run.last + 1].copy()
    seg[:, 2] = np.radians(seg[:, 2])
    return LOCOMOTION_WEIGHT * locomotion_costs(lib.graph, wanted_locomotion(seg[0], seg[1:]))


def _meter_cost(lib: LibraryData, run: Run, meters: Sequence[str] | None) -> np.ndarray | None:
    """Per (spec measure, clip): infinite where the clip was recorded in another meter than the song's measures
    it would be danced on (a 4/4 clip is not stretched into a 7/8 measure), else 0; None when the song's
    meters are not given.  Clips of unknown meter (older libraries) are not refused."""
    if meters is None:
        return None
    clips = lib.graph.clips
    total = run.last - run.first + 1
    song = np.asarray(meters[run.first - 1: run.first - 1 + total], dtype=object)
    cost = np.zeros((total + 1, len(clips)))
    # per (meter, length) of clips: measures of another meter inside each start's window, by a running count
    groups: dict[tuple[str, int], list[int]] = {}
    for c, clip in enumerate(clips):
        meter = getattr(clip, "meter", None)
        if meter:
            groups.setdefault((meter, clip.measure_count), []).append(c)
    for (meter, length), idx in groups.items():
        other = np.concatenate([[0], np.cumsum(song != meter)])
        start = np.arange(total)
        wrong = other[np.minimum(start + length, total)] - other[start] > 0
        cost[np.ix_(np.flatnonzero(wrong), np.asarray(idx))] = np.inf
    return cost


def _meter_feedback(lib: LibraryData, run: Run, meters: Sequence[str]) -> Feedback:
    """Why ``run`` cannot be danced in the song's meters, and what to record (paper 5.1.1's feedback)."""
    problems, suggestions = [], []
    m = run.first
    for item in run.items:
        want = sorted(set(meters[m - 1: m - 1 + item.measures]))
        have = sorted({str(c.meter) for c in lib.graph.clips if c.step == item.step and getattr(c, "meter", None)})
        missing = [w for w in want if w not in have]
        for w in missing:
            num, _, group = w.partition(" ")
            where = [k for k in range(m, m + item.measures) if meters[k - 1] == w]
            problems.append(f"measures {where[0]}-{where[-1]} are in {num}; the library's '{item.step}' clips are in "
                            f"{', '.join(h.partition(' ')[0] for h in have) or 'no known meter'}")
            suggestions.append(f"record '{item.step}' in {num} (grouping {group}) for measures {where[0]}-{where[-1]}")
        m += item.measures
    summary = problems[0] if problems else "the steps cannot be danced in the song's meters"
    return Feedback(summary + ": " + (suggestions[0] if suggestions else "record the steps in the song's meter"),
                    problems, suggestions)


def _one_style(lib: LibraryData, run: Run, seq: StepSequence, cost: np.ndarray | None) -> StepSequence:
    """``seq`` with every item the show gave no style danced in one style through the run (the paper keeps
    styles as separate steps: a phrase does not switch from the lead's basic to the follow's halfway), where
    the library allows it; the style chosen is the one the sequencing used most for that item."""
    clips = lib.graph.clips
    items = list(run.items)
    first = 0
    for i, item in enumerate(items):
        if item.style is None:
            styles = [clips[c].style for c, st in zip(seq.clips, seq.starts, strict=True)
                      if first <= st < first + item.measures]
            if len(set(styles)) > 1:
                for style in sorted(set(styles), key=lambda x: (-styles.count(x), str(x))):
                    trial = items[:i] + [dataclasses.replace(item, style=style)] + items[i + 1:]
                    try:
                        seq = sequence(lib.graph, trial, placement_cost=cost)
                    except NoSequenceError:
                        continue
                    items = trial
                    break
        first += item.measures
    return seq


def synthesize_dancer(dancer: str, runs: list[Run], lib: LibraryData, song: np.ndarray,
                      targets: np.ndarray | None, rng: np.random.Generator, *, vary: bool = True,
                      plant: bool = True, cache: dict | None = None, blend: bool = True,
                      meters: Sequence[str] | None = None) -> tuple[Motion | None, dict, list[DancerFeedback]]:
    """One dancer's motion on the song grid ``song`` (fractional frames of every measure boundary), its
    report entry and any feedback (then the motion is None).  ``cache`` keeps joined walks between dancers.
    ``meters`` (the song's meter per measure, as :func:`rehearse.library.steps.meter_text`) refuses clips
    recorded in another meter, with feedback saying what to record."""
    seqs, feedback = _sequenced(dancer, runs, lib, targets, meters)
    if feedback:
        return None, {"exact": False, "feedback": [f.to_json() for f in feedback]}, feedback
    pieces = _variants(_pieces(runs, seqs, lib, song, len(song) - 1), runs, lib, targets, blend=blend)
    # with plant, every contact is held on its footprint after following: planting seams first is work undone
    joined, positions, joined_bounds = _cached_walk(pieces, lib, song, cache, plant_seams=not plant)
    frames = len(positions)
    variation: dict = {"applied": False, "why": "switched off"}
    if vary:
        # the crowd time warp is folded into the retiming: one resampling, and following and planting then
        # work on the warped motion, so the warp can neither move a mark nor slide a planted foot
        warp, scale = _crowd_warp(frames, song, rng)
        positions = np.interp(warp, np.arange(frames, dtype=float), positions)
        variation = {"applied": True, "time_warp_strength": TIME_WARP_STRENGTH, "upper_body_scale": scale}
        # the upper body's amplitude is varied as the walk is sampled (one quaternion pass): following moves
        # only the root and planting only the legs, so neither undoes it nor depends on it
        motion = sample_scaled(joined, positions, scale)
    else:
        motion = sample_at(joined, positions)
    motion, placement, pose, contacts = _follow(motion, song, targets, lib)
    if plant:  # the root was moved under the feet (joins, retiming, following): hold every contact on its footprint
        motion = plant_contacts(motion, up=lib.up, pose=pose, contacts=contacts)
    motion = Motion(motion.skeleton, 1.0 / lib.fps, motion.values, source=f"rehearse synth: {dancer}")
    clip_rows = _clip_starts(pieces, joined_bounds, positions, song)
    report = _dancer_report(dancer, motion, pieces, clip_rows, lib, song, targets, runs, placement, variation)
    return motion, report, []


def _sequenced(dancer: str, runs: list[Run], lib: LibraryData, targets: np.ndarray | None,
               meters: Sequence[str] | None) -> tuple[list[StepSequence], list[DancerFeedback]]:
    """Each run sequenced exactly on the graph (nearest the plan's travel, in the song's meters, one style per
    item), or the feedback for the runs that cannot be (a run danceable but for the meter says so)."""
    seqs: list[StepSequence] = []
    feedback: list[DancerFeedback] = []
    for run in runs:
        cost = _locomotion_cost(lib, run, targets)
        meter = _meter_cost(lib, run, meters)
        both = cost if meter is None else (meter if cost is None else cost + meter)
        try:
            seqs.append(_one_style(lib, run, sequence(lib.graph, list(run.items), placement_cost=both), both))
        except NoSequenceError as exc:
            fb = exc.feedback
            if meters is not None and meter is not None and np.isinf(meter).any():
                try:  # danceable but for the meter: say so, rather than blame a missing join
                    sequence(lib.graph, list(run.items), placement_cost=cost)
                    fb = _meter_feedback(lib, run, meters)
                except NoSequenceError:
                    pass
            feedback.append(DancerFeedback(dancer, run.first, run.last, fb))
    return seqs, feedback


def _cached_walk(pieces: list[_Piece], lib: LibraryData, song: np.ndarray, cache: dict | None, *,
                 plant_seams: bool) -> tuple[Motion, np.ndarray, np.ndarray]:
    """:func:`_joined_walk` of ``pieces``, from ``cache`` when another dancer danced the same: dancers with the
    same steps get the same walk, joined once (retiming and variation make them differ)."""
    key = tuple((p.clip, p.first, p.measures, tuple(sorted((p.blend or {}).items())), p.upper) for p in pieces)
    if cache is not None and key in cache:
        return cache[key]
    walk = _joined_walk(pieces, lib, song, plant_seams=plant_seams)
    if cache is not None:
        cache[key] = walk
    return walk


def _clip_starts(pieces: list[_Piece], joined_bounds: np.ndarray, positions: np.ndarray,
                 song: np.ndarray) -> list[tuple[_Piece, float, float]]:
    """Per clip piece: the output frame showing its first measure's start (through the actual time map
    ``positions``, output frame -> joined frame) and that measure's start on the song grid (frames)."""
    out_idx = np.arange(len(positions), dtype=float)
    rows = []
    for p in pieces:
        if p.clip < 0:
            continue
        k = p.first - 1
        shown = float(np.interp(joined_bounds[k], positions, out_idx))  # output frame showing the clip's start
        rows.append((p, shown, float(song[k])))
    return rows


def _recorded_change(lib: LibraryData, clip_index: int) -> np.ndarray:
    """Frame changes (m) of a clip as recorded: its own frames from its first to its last measure boundary."""
    m = lib.motions[lib.graph.clips[clip_index].id]
    b = lib.bounds(clip_index)
    lo = int(np.clip(np.floor(b[0]), 0, m.frame_count - 1))
    hi = int(np.clip(np.ceil(b[-1]), lo, m.frame_count - 1))
    return metrics.frame_change(forward_kinematics(m.slice(lo, hi + 1)).positions, lib.metres_per_unit)


def _dancer_report(dancer: str, motion: Motion, pieces: list[_Piece], clip_rows: list, lib: LibraryData,
                   song: np.ndarray, targets: np.ndarray | None, runs: list[Run], placement: dict,
                   variation: dict) -> dict:
    """The report entry of one dancer: per measure clips, costs, residuals, skate and beat alignment."""
    summary = metrics.summarize(motion, song, metres_per_unit=lib.metres_per_unit, up=lib.up, targets=targets)
    src = _source_figures(lib, pieces, float(np.mean(np.diff(song))))
    alignment = {p.first: (shown, start) for p, shown, start in clip_rows}
    limited = {x["measure"]: x for x in placement.get("limited", [])}
    measures = [_measure_row(p, k, lib, alignment, summary, limited, targets, placement)
                for p in pieces for k in range(p.measures)]
    joins = np.asarray(summary["join_discontinuity_m"])
    aligns = [abs(r["beat_alignment_frames"]) for r in measures if "beat_alignment_frames" in r]
    return {
        "exact": True,
        "spec": [{"first_measure": r.first, "items": [i.describe() for i in r.items],
                  "show_steps": list(r.entries)} for r in runs],
        "frames": motion.frame_count,
        "placement": placement,
        "variation": variation,
        "foot_skate_cm_s": summary["foot_skate_cm_s"],
        "foot_skate_p95_cm_s": summary["foot_skate_p95_cm_s"],
        "sliding_share": summary["sliding_share"],
        "foot_skate_definition": summary["foot_skate_definition"],
        "source_foot_skate_cm_s": src["skate"],
        "source_foot_skate_p95_cm_s": src["skate_p95"],
        "source_sliding_share": src["sliding"],
        "root_speed_p999_m_s": summary["root_speed_p999_m_s"],
        "followed_measures": sum(1 for r in measures if r["followed"]),
        "warnings": [w.to_json() for w in _measure_warnings(dancer, measures, limited, targets)],
        "source_change_p95_m": src["change_p95"],
        "source_change_p95_as_recorded_m": src["raw_p95"],
        "source_speed_factor": src["speed_factor"],
        "join_discontinuity_max_m": float(joins.max()) if joins.size else 0.0,
        "max_root_speed_m_s": summary["max_root_speed_m_s"],
        "path_error_max_m": summary.get("path_error_max_m"),
        "beat_alignment_max_frames": max(aligns) if aligns else 0.0,
        "total_transition_cost": float(sum(p.cost for p in pieces if p.cost is not None)),
        "measures": measures,
    }


def _source_measures(lib: LibraryData, c: int, per_measure_frames: float
                     ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Clip ``c`` as the dancers use it, retimed to ``per_measure_frames``: its grounded feet's speeds (cm/s),
    its frame changes (m), and its frame changes as recorded (m); measured once per library and length."""
    key = (c, round(per_measure_frames, 3))
    if key not in lib.source_measures:  # the same clips serve many dancers: measure each once
        m = lib.retimed(c, per_measure_frames)
        fk = forward_kinematics(m)
        sk = metrics.foot_skate(m, metres_per_unit=lib.metres_per_unit, up=lib.up, pose=fk)
        change = metrics.frame_change(fk.positions, lib.metres_per_unit)
        lib.source_measures[key] = (sk.speed_cm_s[sk.grounded], change, _recorded_change(lib, c))
    return lib.source_measures[key]


def _source_figures(lib: LibraryData, pieces: list[_Piece], per_measure_frames: float) -> dict[str, float | None]:
    """The sources as the dancers use them (each clip retimed to this song's measure length), over every clip
    danced: grounded feet's median and p95 speed (cm/s) and sliding share, frame change p95 retimed and as
    recorded (m), and how much faster the song's measures are than the clips' (None where nothing is danced)."""
    index = lib.clip_index
    # every clip danced: the sequenced ones, the variations mixed into them and those lending an upper body
    used = sorted({p.clip for p in pieces if p.clip >= 0} | {index[c] for p in pieces for c in (p.blend or {})}
                  | {index[p.upper] for p in pieces if p.upper})
    measured = [_source_measures(lib, c, per_measure_frames) for c in used]
    speeds, change, raw = (np.concatenate([m[i] for m in measured]) if measured else np.zeros(0) for i in range(3))
    per_clip = [(b[-1] - b[0]) / (len(b) - 1) for b in map(lib.bounds, used)]  # frames per measure as recorded
    lengths = [f for f in per_clip if f]
    return {
        "skate": float(np.median(speeds)) if speeds.size else None,
        "skate_p95": float(np.percentile(speeds, 95)) if speeds.size else None,
        "sliding": float(np.mean(speeds > metrics.SLIDE_CM_S)) if speeds.size else None,
        "change_p95": float(np.percentile(change, 95)) if change.size else None,
        "raw_p95": float(np.percentile(raw, 95)) if raw.size else None,
        "speed_factor": (float(np.mean(lengths)) / per_measure_frames if lengths and per_measure_frames > 0
                         else None),
    }


def _measure_row(p: _Piece, k: int, lib: LibraryData, alignment: dict[int, tuple[float, float]], summary: dict,
                 limited: dict[int, dict], targets: np.ndarray | None, placement: dict) -> dict:
    """The report row of measure ``k`` (0-based) of piece ``p``: what is danced there, its skate, residuals and
    join, and whether it was followed."""
    n = p.first + k  # 1-based song measure
    row: dict = {"measure": n}
    if p.clip >= 0:
        row.update(_clip_fields(p, k, lib, alignment))
    else:
        row["step"] = None
        row["clip"] = "hold"
    row["foot_skate_cm_s"] = summary["foot_skate_per_measure_cm_s"][n - 1]
    row["foot_skate"] = summary["foot_skate_per_measure"][n - 1]
    if "path_error_m" in summary:
        row["path_residual_m"] = summary["path_error_m"][n]
        row["facing_residual_deg"] = summary["facing_error_deg"][n]
    if n in limited:
        row["limited"] = limited[n]["message"]
    row["followed"] = bool(targets is not None and placement.get("following") and n not in limited
                           and row.get("path_residual_m", 0.0) <= FOLLOWED_RESIDUAL_M
                           and row["foot_skate"]["p95_cm_s"] <= metrics.FOLLOWED_P95_CM_S)
    if n >= 2:  # the join into this measure, at its first boundary
        row["join_discontinuity_m"] = summary["join_discontinuity_m"][n - 2]
    return row


def _clip_fields(p: _Piece, k: int, lib: LibraryData, alignment: dict[int, tuple[float, float]]) -> dict:
    """The clip danced in measure ``k`` of piece ``p``: step, clip and its measure, blend, upper body, travel
    correction; at its first measure also the transition cost and where the clip starts (frames)."""
    clip = lib.graph.clips[p.clip]
    row: dict = {"step": clip.step, "clip": clip.id, "clip_measure": k + 1}
    if p.blend:
        row["blend"] = p.blend  # locomotion variations mixed (clip id -> weight)
    if p.upper:
        row["upper_body_from"] = p.upper
    if p.travel_off is not None:  # what following had to add to the clip's own travel
        row["travel_correction_m"] = p.travel_off[k]
    if k == 0:
        row["transition_cost"] = p.cost
        shown, start = alignment[p.first]
        row["clip_start_frame"] = shown
        row["measure_start_frame"] = start
        row["beat_alignment_frames"] = float(metrics.alignment_frames([round(shown)], [start])[0])
    return row


def _direction(fwd: float, left: float) -> str:
    """"forward", "back-left", ... for a move in the dancer's own facing (metres forward and to the left)."""
    names = ["forward", "forward-left", "left", "back-left", "back", "back-right", "right", "forward-right"]
    return names[int(np.round(np.degrees(np.arctan2(left, fwd)) / 45.0)) % 8]


def _ranges(measures: list[int]) -> list[tuple[int, int]]:
    """Consecutive runs of sorted measure numbers as (first, last)."""
    out: list[tuple[int, int]] = []
    for m in measures:
        if out and m == out[-1][1] + 1:
            out[-1] = (out[-1][0], m)
        else:
            out.append((m, m))
    return out


def _split_by(span: tuple[int, int], key: dict[int, object]) -> list[tuple[int, int]]:
    """``span`` (first, last measure) cut where ``key`` of the measure changes."""
    out = [(span[0], span[0])]
    for m in range(span[0] + 1, span[1] + 1):
        if key.get(m) == key.get(out[-1][1]):
            out[-1] = (out[-1][0], m)
        else:
            out.append((m, m))
    return out


def _measure_warnings(dancer: str, rows: list[dict], limited: dict[int, dict],
                      targets: np.ndarray | None) -> list[MeasureWarning]:
    """What a viewer would see wrong in a dancer's measures, and what to record: stretches the plan moves
    further than planted feet allow (the paper's locomotion feedback: the step, the measures, the direction
    and distance per measure to record it travelling), and measures whose grounded feet slide."""
    out = []
    step_of = {r["measure"]: r.get("step") for r in rows}
    if targets is not None and limited:
        goal = targets.copy()
        goal[:, 2] = np.radians(goal[:, 2])
        # a stretch per step danced (a hold is its own stretch: it asks for a travelling step, not a variation)
        stretches = [r for run in _ranges(sorted(limited)) for r in _split_by(run, step_of)]
        for first, last in stretches:
            want = wanted_locomotion(goal[first - 1], goal[first:last + 1])
            per = float(np.mean(np.linalg.norm(want[:, :2], axis=1)))
            way = _direction(float(want[:, 0].mean()), float(want[:, 1].mean()))
            off = max(limited[m]["residual_m"] for m in range(first, last + 1))
            danced = sum(limited[m]["danced_m"] for m in range(first, last + 1))
            needed = sum(limited[m]["needed_m"] for m in range(first, last + 1))
            steps = sorted({str(step_of.get(m)) for m in range(first, last + 1) if step_of.get(m)})
            span = f"measure {first}" if first == last else f"measures {first}-{last}"
            msg = (f"the plan adds {needed:.1f} m to the step's own travel; with planted feet {danced:.1f} m of it "
                   f"can be danced, so the dancer ends up to {off:.2f} m off the mark")
            if steps:
                record = (f"record '{steps[0]}' travelling about {per:.1f} m {way} per measure, {span} "
                          "(or give them a travelling step, or move the marks)")
            else:
                record = (f"{span} hold a pose but the plan moves the dancer about {per:.1f} m {way} per measure: "
                          "give them a travelling step (record a walk or chassé travelling that far) or move the marks")
            out.append(MeasureWarning(dancer, first, last, "travel", msg, record))
    slid = [r["measure"] for r in rows if r["foot_skate"]["p95_cm_s"] > metrics.FOLLOWED_P95_CM_S]
    for first, last in _ranges(slid):
        worst = max((r for r in rows if first <= r["measure"] <= last), key=lambda r: r["foot_skate"]["p95_cm_s"])
        msg = (f"grounded feet slide (p95 {worst['foot_skate']['p95_cm_s']:.0f} cm/s in measure {worst['measure']}, "
               f"limit {metrics.FOLLOWED_P95_CM_S:.0f})")
        out.append(MeasureWarning(dancer, first, last, "skate", msg,
                                  "re-record the step there with clean foot contacts, or ask less travel or turn of it"))
    return out


# -- the whole show -----------------------------------------------------------------------------


def _rng(seed: int, dancer: str) -> np.random.Generator:
    """A generator per dancer: the same seed and dancer id give the same variation, whatever else is synthesized."""
    return np.random.default_rng([int(seed), zlib.crc32(dancer.encode("utf-8"))])


_POOL_LIB: LibraryData | None = None
_POOL_WALKS: dict = {}


def _pool_init() -> None:
    """A worker uses one BLAS thread: with a multi-threaded BLAS in each of two workers on two cores, the small
    matrix products of FK and IK fight over the cores (6 dancers: 14.3 s against 9.8 s with one thread each)."""
    global _POOL_LIMITS
    _POOL_LIMITS = threadpool_limits(limits=1)
    _reuse_freed_memory()


def _reuse_freed_memory() -> None:
    """In a worker of ours: glibc's malloc keeps freed blocks up to 512 MB for reuse instead of unmapping them.

    A dancer's motion passes through a dozen arrays of 10-30 MB (samples, edits, poses, the BVH text); each
    one mapped fresh from the kernel is zeroed and faulted in page by page, which measured ~15 % of a dancer's
    CPU (1.59-1.76 CPU s a dancer against 1.79-2.26, 6 dancers, alternating runs).  Only in the forked workers
    synthesis owns, never in a caller's process; where malloc is not glibc's it does nothing."""
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
        mallopt = libc.mallopt
    except (OSError, AttributeError):
        return
    m_trim_threshold, m_mmap_threshold = -1, -3  # glibc's malloc.h
    mallopt(m_mmap_threshold, 256 << 20)  # blocks below 256 MB come from the heap, not their own mapping
    mallopt(m_trim_threshold, 512 << 20)  # and up to 512 MB of freed heap is kept, not given back


_POOL_LIMITS: object = None


def _pool_dancer(task: tuple) -> tuple[Motion | _Sunk | None, dict, list[DancerFeedback]]:
    """One dancer in a worker process (the library and the sink come from the parent by fork)."""
    assert _POOL_LIB is not None
    return _dancer_task(task, _POOL_LIB, _POOL_WALKS, _POOL_SINK)


def _dancer_task(task: tuple, lib: LibraryData, walks: dict, sink: Callable[[str, Motion], object] | None
                 ) -> tuple[Motion | _Sunk | None, dict, list[DancerFeedback]]:
    """One dancer's :func:`synthesize_dancer` from its task tuple (as :func:`synthesize` makes them), its motion
    handed to ``sink``; ``walks`` caches joined walks between the dancers of one process."""
    d, runs, song, targets, seed, vary, plant, blend, meters = task
    return _sunk(d, synthesize_dancer(d, runs, lib, song, targets, _rng(seed, d), vary=vary, plant=plant,
                                      cache=walks, blend=blend, meters=meters), sink)


_POOL_SINK: Callable[[str, Motion], object] | None = None


def _sunk(dancer: str, done: tuple[Motion | None, dict, list[DancerFeedback]],
          sink: Callable[[str, Motion], object] | None) -> tuple[Motion | _Sunk | None, dict, list[DancerFeedback]]:
    """``done`` with its motion handed to ``sink`` and replaced by the sink's return value (wrapped in _Sunk)."""
    motion, rep, fb = done
    if sink is None or motion is None:
        return done
    return _Sunk(sink(dancer, motion)), rep, fb


@dataclass(frozen=True)
class _Sunk:
    """What the sink returned for a dancer whose motion it took (the motion itself stays in the worker)."""

    value: object


def synthesize(show: Show, library: object, *, dancers: Sequence[str] | None = None, seed: int = 0,
               progress: Callable[[str], None] | None = None, vary: bool = True,
               lib_data: LibraryData | None = None, workers: int = 1, plant: bool = True,
               sink: Callable[[str, Motion], object] | None = None, blend: bool = True) -> Synthesis:
    """Synthesize ``dancers`` (default: all) of ``show`` from a step ``library`` (see the module doc).

    ``show`` (a :class:`~rehearse.show.document.Show`) gives the steps per group in measures and, when it
    holds one, the stored plan (``show.plan``, as :func:`rehearse.stage.plan.plan_json` with ``stored=True``
    writes it) that every measure end is placed on; without one the motion stays where the clips put it.
    ``library`` is an open :class:`~rehearse.library.StepLibrary`.  Each motion is on the library's skeleton,
    in its file units and degrees, at its frame rate (seconds per frame in ``Motion.frame_time``); the
    report gives per measure costs, path residuals (m) and foot skate (cm/s).  ``seed`` seeds the crowd
    variation (``vary=False``: none); ``progress`` receives one line per dancer.

    ``plant`` holds every foot contact on its footprint after following (:func:`~rehearse.synth.joins.plant_contacts`).
    ``blend`` lets a clip be danced as a mix of its locomotion variations that travels nearer the plan.
    ``lib_data`` reuses a :func:`load_library` result (the library's graph and clips); ``workers`` > 1
    synthesizes dancers in that many forked processes (same results: each dancer has its own seed).
    ``sink(dancer, motion)`` is called with each synthesized motion where it was made (in the worker with
    ``workers`` > 1), e.g. to write its BVH there; the motion is then not kept, nor sent back to this
    process (20 MB a dancer for 3 minutes), and ``Synthesis.sunk`` holds what the sink returned instead.
    SynthesisError/SpecError for bad input (unknown dancer or step, a step past the song's end, an empty
    library or one with two skeletons, a dancer without steps); dancers whose steps cannot be danced
    exactly are in ``feedback`` and get no motion.
    """
    say = progress or (lambda _msg: None)
    chosen = _chosen_dancers(show, dancers)
    tm = show.music.tempo_map
    song_measures = tm.measure_count
    lib = lib_data or load_library(library)
    say(f"library: {len(lib.graph.clips)} clips, {int(np.isfinite(lib.graph.cost).sum())} joins, "
        f"{lib.fps:g} fps")
    check_steps(show, lib.graph)
    runs = _runs_of(show, chosen, song_measures)
    song = metrics.song_boundaries(tm, lib.fps)
    meters = [meter_text(tm.meter_at_measure(m)) for m in range(1, song_measures + 1)]
    plan = show.plan
    tasks = [(d, runs[d], song, plan.marks(d, song_measures) if plan is not None else None, seed, vary, plant, blend,
              meters) for d in chosen]
    done = _Collected(say, len(chosen))
    if workers > 1 and len(chosen) > 1:
        _in_workers(tasks, lib, sink, workers, done)
    else:
        walks: dict = {}
        for i, t in enumerate(tasks):
            done.add(i, t[0], _dancer_task(t, lib, walks, sink))
    return Synthesis(done.motions, _show_report(tm, lib, seed, done), done.feedback, done.sunk, done.warnings)


def _show_report(tm: TempoMap, lib: LibraryData, seed: int, done: _Collected) -> dict:
    """synth-report.json of the show: the song's measures and times (s), the library, the seed, how holds are
    danced, and per dancer the entry of :func:`_dancer_report`, then all feedback and warnings."""
    song_measures = tm.measure_count
    return {
        "version": 1,
        "song": {"measures": song_measures, "first_downbeat_s": float(tm.measure_start_s(1)),
                 "end_s": float(tm.measure_start_s(song_measures + 1))},
        "library": {"clips": len(lib.graph.clips), "fps": lib.fps, "metres_per_unit": lib.metres_per_unit,
                    "graph": lib.graph.report()},
        "seed": int(seed),
        "holds": "measures without a step hold the previous step's last pose (before the first step, its first pose) "
                 "with its feet planted; a hold the plan moves further than planted feet allow is named in warnings",
        "dancers": done.per,
        "feedback": [f.to_json() for f in done.feedback],
        "warnings": [w.to_json() for w in done.warnings],
    }


def _chosen_dancers(show: Show, dancers: Sequence[str] | None) -> list[str]:
    """The dancers to synthesize (default: all of the show's); SynthesisError naming the nearest for an unknown one."""
    known = show.dancer_ids
    chosen = list(known) if dancers is None else list(dancers)
    for d in chosen:
        if d not in known:
            near = difflib.get_close_matches(d, known, n=3, cutoff=0.0)
            raise SynthesisError(f"no dancer {d!r} in the show; nearest: {', '.join(map(repr, near))}")
    return chosen


def _runs_of(show: Show, chosen: list[str], song_measures: int) -> dict[str, list[Run]]:
    """Each chosen dancer's runs of steps (:func:`dancer_runs`); SynthesisError for dancers without any."""
    runs = {d: dancer_runs(show, d, song_measures) for d in chosen}
    missing = [d for d in chosen if not runs[d]]
    if missing:
        raise SynthesisError(f"{', '.join(missing)} {'has' if len(missing) == 1 else 'have'} no steps in show.steps "
                             "(for the dancer or a group of theirs); add e.g. {\"group\": \"all\", \"step\": \"NAME\", "
                             f"\"start_measure\": 1, \"measures\": {song_measures}}}")
    return runs


def _in_workers(tasks: list[tuple], lib: LibraryData, sink: Callable[[str, Motion], object] | None, workers: int,
                done: _Collected) -> None:
    """The dancers' ``tasks`` in ``workers`` forked processes, each result handed to ``done`` in dancer order."""
    global _POOL_LIB, _POOL_SINK
    _POOL_LIB, _POOL_SINK = lib, sink  # forked workers inherit both: the clips are not pickled per task
    try:
        with ProcessPoolExecutor(min(workers, len(tasks)), mp_context=mp.get_context("fork"),
                                 initializer=_pool_init) as pool:
            for i, (t, got) in enumerate(zip(tasks, pool.map(_pool_dancer, tasks), strict=True)):
                done.add(i, t[0], got)
    finally:
        _POOL_LIB, _POOL_SINK = None, None


class _Collected:
    """The dancers synthesized so far: motions (or what the sink returned), report entries, feedback and
    warnings; :meth:`add` takes each dancer as it is done, so ``say`` reports progress live."""

    def __init__(self, say: Callable[[str], None], total: int) -> None:
        self.say, self.total = say, total
        self.motions: dict[str, Motion] = {}
        self.sunk: dict[str, object] = {}
        self.per: dict[str, dict] = {}
        self.feedback: list[DancerFeedback] = []
        self.warnings: list[MeasureWarning] = []

    def add(self, i: int, d: str, got: tuple[Motion | _Sunk | None, dict, list[DancerFeedback]]) -> None:
        """Dancer ``d`` (number ``i`` from 0) done: ``got`` as :func:`_sunk` returns it."""
        motion, rep, fb = got
        self.per[d] = rep
        self.feedback.extend(fb)
        self.warnings.extend(MeasureWarning(w["dancer"], w["measures"][0], w["measures"][1], w["kind"], w["message"],
                                            w["record"]) for w in rep.get("warnings", []))
        if motion is None:
            self.say(f"[{i + 1}/{self.total}] {d}: cannot be danced exactly: {fb[0].feedback.summary}")
            return
        if isinstance(motion, _Sunk):
            self.sunk[d] = motion.value
        else:
            self.motions[d] = motion
        worst = max(rep["measures"], key=lambda r: r["foot_skate"]["p95_cm_s"])
        self.say(f"[{i + 1}/{self.total}] {d}: {rep['frames']} frames, grounded feet {rep['foot_skate_cm_s']:.1f} "
                 f"cm/s median, {rep['foot_skate_p95_cm_s']:.1f} p95 (sources as danced "
                 f"{rep['source_foot_skate_cm_s']:.1f}, {rep['source_foot_skate_p95_cm_s']:.1f}); worst measure "
                 f"{worst['measure']} at {worst['foot_skate']['p95_cm_s']:.1f} p95; {rep['followed_measures']}/"
                 f"{len(rep['measures'])} measures followed; worst join {rep['join_discontinuity_max_m'] * 100:.1f} cm")
