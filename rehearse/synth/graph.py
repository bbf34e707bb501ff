"""The structured, measure-synchronous motion graph (paper section 5.1; Kovar et al. 2002).

Nodes are library clips of whole measures, so any walk on the graph stays on the
music's measures.  Clusters are step names; inside a cluster, *structural
components* group clips with the same structural variation (lead foot, start
pose, end pose), which are interchangeable for sequencing (paper fig. 17).

An edge joins clip A's end to clip B's start when the pose-and-velocity distance
between A's end state and B's start state is below a threshold set relative to
the data's own frame-to-frame change.  A state is measured in a root-aligned
frame (root ground translation and facing yaw removed, as in Kovar's rigid
alignment and fairmotion's facing frame), so a step danced facing another way
or elsewhere on the floor still joins.  Natural continuations inside a take are
always edges, with cost 0: they are the captured motion itself.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import connected_components

from ..errors import RehearseError
from ..library.locomotion import facing_angles
from ..library.steps import Clip
from ..motion.contacts import find_feet
from ..motion.kinematics import forward_kinematics, up_axis
from ..motion.skeleton import Motion

# Frames in the boundary window (at 120 fps: 1/12 s, a fraction of a beat at dance tempi).
DEFAULT_WINDOW = 10
# Feet weigh this much more than other joints: a foot that jumps is what the eye sees as skating.
FOOT_WEIGHT = 4.0
# Edge threshold = this multiple of the given percentile of consecutive-frame distances: a seamless
# join inside a take measures about that percentile, so 2x admits joins a little rougher than capture.
DEFAULT_THRESHOLD_SCALE = 2.0
DEFAULT_PERCENTILE = 95.0
# Frames per clip at which the consecutive-frame distance is sampled.
CONSECUTIVE_SAMPLES = 32


class GraphError(RehearseError, ValueError):
    """A graph that cannot be built from the input; the message says why."""


Component = tuple[str | None, str | None, str | None, str | None]  # (step, foot, start_pose, end_pose)


@dataclass
class BoundaryFeatures:
    """Per clip boundary state vectors and the data's own frame-to-frame distances.

    ``start`` and ``end`` are N x D (metres; velocities scaled to metres over the
    window) with joint weights folded in, so the squared Euclidean distance between
    ``end[a]`` and ``start[b]`` is the (weighted) transition distance squared.
    ``consecutive`` holds distances (metres) between the end state at frame t and
    the start state at frame t+1 inside the clips: what one frame of captured motion
    changes, the scale that thresholds are set against.
    """

    start: np.ndarray
    end: np.ndarray
    consecutive: np.ndarray


def _aligned_positions(positions: np.ndarray, ground: np.ndarray, yaw: np.ndarray, up: tuple[int, float],
                       anchor: np.ndarray) -> np.ndarray:
    """Positions (F x J x 3) as (forward, left, height) in the root frame at ``anchor`` frames (one per frame).

    Removes the anchor's root ground translation and facing yaw; height keeps its value.
    """
    axis, sign = up
    a, b = (axis + 1) % 3, (axis + 2) % 3
    g = np.stack([positions[..., a], positions[..., b]], axis=-1) - ground[anchor][:, None, :]
    c, s = np.cos(yaw[anchor])[:, None], np.sin(yaw[anchor])[:, None]
    fwd = g[..., 0] * c + g[..., 1] * s
    left = -g[..., 0] * s + g[..., 1] * c
    return np.stack([fwd, left, positions[..., axis] * sign], axis=-1)


def boundary_states(motion: Motion, *, window: int = DEFAULT_WINDOW, metres_per_unit: float = 1.0,
                    up: tuple[int, float] | None = None, foot_weight: float = FOOT_WEIGHT,
                    bounds: tuple[float, float] | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The clip's start state, end state (D,) and its consecutive-frame distances (metres).

    ``bounds`` are the clip's first and last measure boundaries as fractional frame
    indices (``Clip.boundaries[0]``, ``[-1]``); the states are taken at the nearest
    frames.  By default, the first and last frames.

    A state at boundary frame f is the root-aligned joint positions at f plus the
    joint velocities over the ``window`` frames on the clip's side of f (after f
    for a start, before f for an end, nearest first), scaled by the window's
    duration so both halves are in metres.  Natural continuations share the
    boundary frame, so their positions agree exactly and only acceleration shows.
    """
    up = up if up is not None else up_axis(motion)
    F = motion.frame_count
    if F < 2:
        raise GraphError(f"clip {motion.source or '<motion>'} has {F} frame(s); a boundary needs at least 2")
    f0, f1 = (0, F - 1) if bounds is None else (int(np.clip(np.rint(bounds[0]), 0, F - 2)),
                                                 int(np.clip(np.rint(bounds[1]), 1, F - 1)))
    w = max(1, min(window, F - 1 - f0, f1))
    pos = forward_kinematics(motion).positions * metres_per_unit
    ground, yaw, _ = facing_angles(motion, up)
    ground = ground * metres_per_unit
    J = pos.shape[1]
    sw = _joint_weights(motion, J, foot_weight)

    def states(anchor: np.ndarray, step: int) -> np.ndarray:
        """States (len(anchor) x D) at boundary frames ``anchor``, the window running ``step`` (+1 after, -1 before)."""
        frames = anchor[:, None] + step * np.arange(w + 1)[None, :]  # A x (w+1), the anchor first
        al = _aligned_positions(pos[frames.ravel()], ground, yaw, up, np.repeat(anchor, w + 1))
        al = al.reshape(len(anchor), w + 1, J, 3)
        vel = (al[:, 1:] - al[:, :-1]) * step  # per frame, forward in time on both sides
        # velocity x window length is metres over the window; / sqrt(w) makes the sum of squares a mean
        vel_term = vel * sw * w / np.sqrt(w)
        return np.concatenate([(al[:, 0] * sw).reshape(len(anchor), -1), vel_term.reshape(len(anchor), -1)], axis=1)

    start = states(np.array([f0]), 1)[0]
    end = states(np.array([f1]), -1)[0]
    # the data's own frame-to-frame change, the same measure as an edge: end state at t vs start state at t+1,
    # at up to CONSECUTIVE_SAMPLES frames of the clip (all frames would cost hours of FK-sized arrays)
    lo, hi = w, F - 2 - w
    if hi >= lo:
        t = np.unique(np.linspace(lo, hi, min(CONSECUTIVE_SAMPLES, hi - lo + 1)).round().astype(int))
        consecutive = np.sqrt(((states(t, -1) - states(t + 1, 1)) ** 2).sum(axis=1))
    else:
        consecutive = np.zeros(0)
    return start, end, consecutive


def _joint_weights(motion: Motion, joints: int, foot_weight: float) -> np.ndarray:
    """Per joint (J x 1): the square root of its share in a state's distance, the feet's joints weighing
    ``foot_weight`` each and every other joint 1, so ||state||^2 is the weighted mean."""
    weights = np.ones(joints)
    try:
        feet = find_feet(motion.skeleton)
        for side in ("L", "R"):
            weights[feet.joints[side]] = foot_weight
    except ValueError:  # a rig without legs: weigh all joints alike
        pass
    return np.sqrt(weights / weights.sum())[:, None]


def pairwise_distances(end: np.ndarray, start: np.ndarray) -> np.ndarray:
    """All end states (N x D) against all start states (M x D): N x M Euclidean distances, one array op."""
    sq = (end * end).sum(1)[:, None] + (start * start).sum(1)[None, :] - 2.0 * end @ start.T
    return np.sqrt(np.maximum(sq, 0.0))


@dataclass
class MotionGraph:
    """Clips as nodes and their joins as weighted edges.

    ``cost`` is N x N: the transition distance (metres) from clip i's end to clip
    j's start where there is an edge, ``inf`` otherwise; natural continuations
    cost 0.  ``threshold`` is the edge threshold in the same units.
    """

    clips: list[Clip]
    cost: np.ndarray
    natural: np.ndarray
    threshold: float
    features: BoundaryFeatures | None = None
    scc: np.ndarray = field(init=False)
    scc_count: int = field(init=False)
    _edges: tuple[np.ndarray, np.ndarray, np.ndarray] | None = field(init=False, default=None, repr=False)
    _indptr: np.ndarray | None = field(init=False, default=None, repr=False)
    _codes: dict[str, tuple[np.ndarray, dict[str | None, int]]] = field(init=False, default_factory=dict, repr=False)

    def __post_init__(self) -> None:
        adj = csr_matrix(np.isfinite(self.cost))
        self.scc_count, self.scc = connected_components(adj, directed=True, connection="strong")

    # -- construction ---------------------------------------------------------------------
    @classmethod
    def build(cls, clips: Sequence[Clip], features: BoundaryFeatures, *,
              threshold_scale: float = DEFAULT_THRESHOLD_SCALE, percentile: float = DEFAULT_PERCENTILE,
              threshold: float | None = None) -> MotionGraph:
        """The graph over ``clips`` from their boundary ``features``.

        The threshold is ``threshold`` (metres) if given, else ``threshold_scale`` x the
        ``percentile`` of the consecutive-frame distances.  Self-loops are allowed:
        a clip that ends as it starts can repeat (a basic step danced twice).
        """
        clips = list(clips)
        n = len(clips)
        if n == 0:
            raise GraphError("no clips to build a graph from; fill the library with "
                             "'rehearse library import DIR TAKE.bvh --song SONG --annotate ...'")
        if features.start.shape[0] != n or features.end.shape[0] != n:
            raise GraphError(f"{n} clips but features for {features.start.shape[0]} starts and "
                             f"{features.end.shape[0]} ends")
        if threshold is None:
            if features.consecutive.size == 0:
                raise GraphError("no consecutive frames to set the threshold from; pass threshold=")
            threshold = threshold_scale * float(np.percentile(features.consecutive, percentile))
        dist = pairwise_distances(features.end, features.start)
        natural = _natural_continuations(clips)
        cost = np.where(dist <= threshold, dist, np.inf)
        cost[natural] = 0.0
        return cls(clips, cost, natural, float(threshold), features)

    @classmethod
    def from_motions(cls, clips: Sequence[Clip], motions: Sequence[Motion], *, metres_per_unit: float = 1.0,
                     up: tuple[int, float] | None = None, window: int = DEFAULT_WINDOW, **kw: float) -> MotionGraph:
        """The graph over ``clips`` with their ``motions`` (one each, same order)."""
        if len(clips) != len(motions):
            raise GraphError(f"{len(clips)} clips but {len(motions)} motions")
        if not clips:
            return cls.build([], BoundaryFeatures(np.zeros((0, 0)), np.zeros((0, 0)), np.zeros(0)))
        # clips overlap their neighbours around the fractional measure boundary: take the states at the
        # boundary's own frame, so a natural continuation compares one instant with itself
        states = [boundary_states(m, window=window, metres_per_unit=metres_per_unit, up=up,
                                  bounds=(c.boundaries[0], c.boundaries[-1]) if len(c.boundaries) >= 2 else None)
                  for c, m in zip(clips, motions, strict=True)]
        dims = {s[0].size for s in states}
        if len(dims) != 1:
            raise GraphError("clips have different skeletons or windows; one library holds one skeleton")
        feats = BoundaryFeatures(np.stack([s[0] for s in states]), np.stack([s[1] for s in states]),
                                 np.concatenate([s[2] for s in states]))
        return cls.build(clips, feats, **kw)

    @classmethod
    def from_library(cls, lib: object, *, window: int = DEFAULT_WINDOW, **kw: float) -> MotionGraph:
        """The graph over every clip of a :class:`~rehearse.library.StepLibrary`."""
        clips = lib.clips()  # type: ignore[attr-defined]
        if not clips:
            raise GraphError(f"the library {lib.root} is empty; fill it with "  # type: ignore[attr-defined]
                             "'rehearse library import DIR TAKE.bvh --song SONG --annotate ...'")
        motions = [lib.motion(c.id) for c in clips]  # type: ignore[attr-defined]
        return cls.from_motions(clips, motions, metres_per_unit=lib.metres_per_unit or 1.0,  # type: ignore[attr-defined]
                                up=lib.up, window=window, **kw)  # type: ignore[attr-defined]

    # -- structure ------------------------------------------------------------------------
    def clusters(self) -> dict[str | None, list[int]]:
        """Step name -> indices of its clips."""
        out: dict[str | None, list[int]] = {}
        for i, c in enumerate(self.clips):
            out.setdefault(c.step, []).append(i)
        return out

    def components(self) -> dict[Component, list[int]]:
        """(step, foot, start_pose, end_pose) -> indices of the clips of that structural component."""
        out: dict[Component, list[int]] = {}
        for i, c in enumerate(self.clips):
            out.setdefault(component_of(c), []).append(i)
        return out

    def component_outliers(self) -> list[tuple[str, str, float]]:
        """Clips whose start or end state is far from the rest of their structural component.

        A component groups clips the dancers annotated alike (foot, start and end
        pose); if one clip's boundary lies beyond the edge threshold from the
        component's medoid, the annotation is probably wrong, and sequencing would
        treat unlike poses as interchangeable.  Returns (clip id, "start"/"end",
        distance) for each, worst first; [] without features.
        """
        if self.features is None:
            return []
        out: list[tuple[str, str, float]] = []
        for idx in self.components().values():
            if len(idx) < 3:  # with two clips there is no majority to say which one is off
                continue
            for side, states in (("start", self.features.start[idx]), ("end", self.features.end[idx])):
                d = pairwise_distances(states, states)
                medoid = int(np.argmin(d.sum(axis=1)))
                far = np.flatnonzero(d[medoid] > self.threshold)
                out.extend((self.clips[idx[k]].id, side, float(d[medoid, k])) for k in far)
        return sorted(out, key=lambda x: -x[2])

    def edges(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(source, destination, cost) arrays of all edges, sorted by source then destination.

        Cached: sequencing calls this once per request, and the cost matrix does not change.
        """
        if self._edges is None:
            src, dst = np.nonzero(np.isfinite(self.cost))
            self._edges = (src, dst, self.cost[src, dst])
        return self._edges

    def out_edges(self) -> np.ndarray:
        """CSR row pointer over :meth:`edges`: clip i's out-edges are ``indptr[i]:indptr[i + 1]``."""
        if self._indptr is None:
            src = self.edges()[0]
            self._indptr = np.searchsorted(src, np.arange(len(self.clips) + 1))
        return self._indptr

    def codes(self, attr: str) -> tuple[np.ndarray, dict[str | None, int]]:
        """Integer codes of a clip field (step, foot, style, start_pose, end_pose) and the code of each value.

        Comparing small integers instead of Python strings keeps sequencing vectorised.
        """
        if attr not in self._codes:
            values = [getattr(c, attr) for c in self.clips]
            table: dict[str | None, int] = {}
            codes = np.array([table.setdefault(v, len(table)) for v in values], dtype=np.int64)
            self._codes[attr] = (codes, table)
        return self._codes[attr]

    def unreachable(self) -> list[list[str]]:
        """Clip ids of every strongly connected component except the largest, smallest last.

        A walk that enters one of these can never return to the rest of the graph
        (or never reach it): steps to record joins for.
        """
        sizes = np.bincount(self.scc, minlength=self.scc_count)
        biggest = int(np.argmax(sizes)) if sizes.size else -1
        groups = [[self.clips[i].id for i in np.flatnonzero(self.scc == k)]
                  for k in np.argsort(-sizes, kind="stable") if k != biggest]
        return groups

    def report(self) -> dict:
        """A JSON-ready summary: clips, edges, threshold, components and unreachable parts."""
        finite = np.isfinite(self.cost)
        return {
            "clips": len(self.clips),
            "edges": int(finite.sum()),
            "natural_edges": int(self.natural.sum()),
            "threshold_m": self.threshold,
            "clusters": {str(k): len(v) for k, v in self.clusters().items()},
            "components": len(self.components()),
            "strongly_connected_components": self.scc_count,
            "unreachable": self.unreachable(),
            "component_outliers": [{"clip": c, "boundary": b, "distance_m": d} for c, b, d in self.component_outliers()],
        }


def component_of(c: Clip) -> Component:
    """The structural component key of a clip."""
    return (c.step, c.foot, c.start_pose, c.end_pose)


def _natural_continuations(clips: Sequence[Clip]) -> np.ndarray:
    """N x N: True where clip j starts in the same take at the measure after clip i's last."""
    take = np.array([c.take for c in clips], dtype=object)
    first = np.array([c.first_measure for c in clips])
    last = np.array([c.last_measure for c in clips])
    return (take[:, None] == take[None, :]) & (first[None, :] == last[:, None] + 1)
