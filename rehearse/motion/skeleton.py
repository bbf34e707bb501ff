"""Skeleton and Motion: the in-memory form of a BVH take.

A :class:`Skeleton` is the hierarchy (joint names in file order, parents, rest
offsets, each joint's channel layout, End Sites with their offsets).  A
:class:`Motion` is a skeleton plus a float frame time in seconds and the channel
values as one float64 array of shape frames x channels, in the file's units
(lengths as written, angles in degrees).  Both are plain data: no I/O here.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

POSITION_CHANNELS = ("Xposition", "Yposition", "Zposition")
ROTATION_CHANNELS = ("Xrotation", "Yrotation", "Zrotation")
CHANNEL_NAMES = POSITION_CHANNELS + ROTATION_CHANNELS
# lower-case spelling -> canonical spelling, so "XROTATION" and "xrotation" read as "Xrotation"
CANONICAL_CHANNEL = {name.lower(): name for name in CHANNEL_NAMES}


@dataclass(frozen=True)
class EndSite:
    """An End Site: the tip of a chain, attached to joint ``parent`` at ``offset`` (file units)."""

    parent: int
    offset: tuple[float, float, float]


@dataclass(frozen=True, eq=False)
class Skeleton:
    """Joints in file order (a parent always precedes its children); several roots allowed.

    ``offsets`` is J x 3 in file units; ``channels[j]`` lists joint j's channels in
    the order they appear in the file (e.g. ``("Xposition", ..., "Zrotation", "Xrotation", "Yrotation")``).
    """

    names: tuple[str, ...]
    parents: tuple[int, ...]
    offsets: np.ndarray
    channels: tuple[tuple[str, ...], ...]
    end_sites: tuple[EndSite, ...] = ()
    channel_starts: tuple[int, ...] = field(init=False)
    channel_count: int = field(init=False)
    _children: dict[int, tuple[int, ...]] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        offsets = np.asarray(self.offsets, dtype=np.float64).reshape(len(self.names), 3)
        offsets.setflags(write=False)
        object.__setattr__(self, "offsets", offsets)
        starts, total = [], 0
        for ch in self.channels:
            starts.append(total)
            total += len(ch)
        object.__setattr__(self, "channel_starts", tuple(starts))
        object.__setattr__(self, "channel_count", total)
        # children by parent, built once: a per-call scan of every joint made walks of the tree
        # quadratic (80 s for `bvh info` on a 50,000-joint rig)
        kids: dict[int, list[int]] = {}
        for j, p in enumerate(self.parents):
            kids.setdefault(p, []).append(j)
        object.__setattr__(self, "_children", {p: tuple(js) for p, js in kids.items()})

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Skeleton):
            return NotImplemented
        return (
            self.names == other.names
            and self.parents == other.parents
            and self.channels == other.channels
            and self.end_sites == other.end_sites
            and np.array_equal(self.offsets, other.offsets)
        )

    __hash__ = None  # type: ignore[assignment]  # unhashable on purpose (equality compares arrays); typeshed types __hash__ as a method

    @property
    def joint_count(self) -> int:
        """Number of joints, End Sites not counted."""
        return len(self.names)

    @property
    def roots(self) -> list[int]:
        """Indices of the root joints (one per figure in the file)."""
        return [j for j, p in enumerate(self.parents) if p < 0]

    def index(self, name: str) -> int:
        """The index of the joint called ``name`` (KeyError naming it if absent)."""
        try:
            return self.names.index(name)
        except ValueError:
            raise KeyError(f"no joint named {name!r}") from None

    def children(self, joint: int) -> list[int]:
        """Indices of the joints whose parent is ``joint``, in file order (a table lookup, not a scan)."""
        return list(self._children.get(joint, ()))

    def rotation_order(self, joint: int) -> str:
        """The joint's rotation channels as axis letters in file order, e.g. ``"ZXY"`` ('' if none)."""
        return "".join(c[0] for c in self.channels[joint] if c.endswith("rotation"))

    def bones(self) -> list[tuple[int, int]]:
        """Every bone as a (parent point, child point) pair, with End Site i as point ``joint_count + i``: the
        points of forward kinematics' positions followed by its end sites, as drawing code stacks them."""
        out = [(p, j) for j, p in enumerate(self.parents) if p >= 0]
        return out + [(e.parent, self.joint_count + i) for i, e in enumerate(self.end_sites)]

    def rotation_groups(self) -> list[tuple[str, np.ndarray, np.ndarray]]:
        """The joints with rotation channels grouped by rotation order, for work on every joint of an order at
        once: ``(order, joints, columns)`` with ``columns`` J_g x len(order), each row a joint's rotation channel
        columns in file order; groups in the order their first joint comes, joints in file order."""
        groups: dict[str, tuple[list[int], list[list[int]]]] = {}
        for j, chans in enumerate(self.channels):
            cols = [self.channel_starts[j] + k for k, c in enumerate(chans) if c.endswith("rotation")]
            if cols:
                g = groups.setdefault(self.rotation_order(j), ([], []))
                g[0].append(j)
                g[1].append(cols)
        return [(o, np.array(js, dtype=np.intp), np.array(cs, dtype=np.intp)) for o, (js, cs) in groups.items()]

    def channel_index(self, joint: int, channel: str) -> int | None:
        """Column of ``channel`` (e.g. ``"Yposition"``) of ``joint`` in a frame, or None if absent."""
        try:
            return self.channel_starts[joint] + self.channels[joint].index(channel)
        except ValueError:
            return None

    def renamed(self, mapping: dict[str, str]) -> Skeleton:
        """The same skeleton with joints renamed by ``mapping`` (old -> new); KeyError for unknown or clashing names."""
        unknown = sorted(set(mapping) - set(self.names))
        if unknown:
            raise KeyError(f"no joint named {', '.join(map(repr, unknown))}")
        names = tuple(mapping.get(n, n) for n in self.names)
        if len(set(names)) != len(names):
            raise KeyError("renaming would give two joints the same name")
        return Skeleton(names, self.parents, self.offsets, self.channels, self.end_sites)

    def topology_differences(self, other: Skeleton) -> list[str]:
        """Joints that differ between two skeletons (missing, extra, other parent or other channels).

        Offsets may differ (two performers, one skeleton family); names, parents and
        channel layout may not, since clips of one library must share channel columns.
        """
        diffs: list[str] = []
        mine = {n: j for j, n in enumerate(self.names)}
        theirs = {n: j for j, n in enumerate(other.names)}
        for n in self.names:
            if n not in theirs:
                diffs.append(f"{n} (only in the library)")
        for n in other.names:
            if n not in mine:
                diffs.append(f"{n} (only in the new take)")
        for n, j in mine.items():
            k = theirs.get(n)
            if k is None:
                continue
            p1 = self.names[self.parents[j]] if self.parents[j] >= 0 else None
            p2 = other.names[other.parents[k]] if other.parents[k] >= 0 else None
            if p1 != p2:
                diffs.append(f"{n} (parent {p1} vs {p2})")
            elif self.channels[j] != other.channels[k]:
                diffs.append(f"{n} (channels {' '.join(self.channels[j])} vs {' '.join(other.channels[k])})")
        if not diffs and self.names != other.names:
            diffs.append("joint order differs")
        return diffs


@dataclass(frozen=True, eq=False)
class Motion:
    """A take: ``values`` is frames x channels (float64, file units, degrees); ``frame_time`` in seconds."""

    skeleton: Skeleton
    frame_time: float
    values: np.ndarray
    warnings: tuple[str, ...] = ()
    source: str = ""

    def __post_init__(self) -> None:
        values = np.asarray(self.values, dtype=np.float64)
        if values.ndim != 2 or values.shape[1] != self.skeleton.channel_count:
            raise ValueError(
                f"values must be frames x {self.skeleton.channel_count} channels, got shape {values.shape}"
            )
        object.__setattr__(self, "values", values)

    @property
    def frame_count(self) -> int:
        """Number of frames."""
        return int(self.values.shape[0])

    @property
    def fps(self) -> float:
        """Frames per second (1 / frame_time)."""
        return 1.0 / self.frame_time

    @property
    def duration_s(self) -> float:
        """Length in seconds: frames x frame time."""
        return self.frame_count * self.frame_time

    def slice(self, start: int, stop: int) -> Motion:
        """Frames ``start`` (inclusive) to ``stop`` (exclusive) as a new Motion."""
        return Motion(self.skeleton, self.frame_time, self.values[start:stop].copy(), source=self.source)

    def scaled(self, factor: float) -> Motion:
        """Lengths multiplied by ``factor`` (offsets, End Sites, position channels); angles unchanged."""
        sk = self.skeleton
        new_sk = Skeleton(sk.names, sk.parents, sk.offsets * factor, sk.channels,
                          tuple(EndSite(e.parent, (float(e.offset[0]) * factor, float(e.offset[1]) * factor,
                                                   float(e.offset[2]) * factor)) for e in sk.end_sites))
        values = self.values.copy()
        cols = [sk.channel_starts[j] + k for j, ch in enumerate(sk.channels) for k, c in enumerate(ch)
                if c.endswith("position")]
        values[:, cols] *= factor
        return Motion(new_sk, self.frame_time, values, self.warnings, self.source)

    def channel(self, joint: int | str, channel: str) -> np.ndarray | None:
        """One channel of one joint over all frames, or None if the joint lacks it."""
        j = self.skeleton.index(joint) if isinstance(joint, str) else joint
        c = self.skeleton.channel_index(j, channel)
        return None if c is None else self.values[:, c]
