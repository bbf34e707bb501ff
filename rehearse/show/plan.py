"""The derived plan a show stores: every dancer's mark at every measure end, and fixed-rate samples.

:class:`StoredPlan` is what ``Show.plan`` holds (or None): built and checked once by ``Show.from_json``,
written back byte for byte by ``Show.to_json``.  It can always be regenerated from the formations and
segments (:func:`rehearse.stage.plan.evaluate`, stored through :func:`rehearse.stage.plan.stored_plan`).

Units: positions in metres on the stage floor (origin centre stage on the front edge, x to stage left,
y upstage), facing in degrees (0 = towards the audience, 90 = stage left), times in seconds of the song.

JSON (``$.plan``, schema ``$defs/plan``)::

    {"dancers": ["d1", "d2"],
     "measures": [{"index": 0, "time_s": 0.0, "positions": {"d1": [x, y, facing], ...}}, ...],
     "warnings": [{"kind": "near_miss", "dancer": "d3", "measure": 3, "value": 0.39, "limit": 0.6,
                   "message": "..."}],
     "fps": 30.0, "t0_s": 0.0, "frames": {"d1": [[x, y, facing], ...], ...}}

``measures[m]`` is the end of measure ``m`` (0: the downbeat of measure 1).  ``fps``, ``t0_s`` and
``frames`` (sample ``k`` at ``t0_s + k / fps`` seconds) are there when the plan was stored with its
samples (``rehearse plan --write``); a plan of marks only has none.

Round trip: a plan read from JSON keeps that JSON (``source``); a part not replaced since
(:func:`dataclasses.replace` with a new value) is written as it was read, so ints stay ints and keys keep
their order.  The frames array is read-only, so an unchanged plan cannot drift from its text.
"""

from __future__ import annotations

import copy
import math
from collections.abc import Mapping
from dataclasses import dataclass, field, fields
from typing import Any, TypeGuard

import numpy as np

from ..errors import RehearseError

Pose = tuple[float, float, float]  # x m, y m, facing deg
_NUMBERS = (float, int, np.floating, np.integer)  # what a sample may hold (bool is an int: refused apart)


class PlanError(RehearseError, ValueError):
    """A stored plan that does not read, or a use of samples it does not have; the message starts with the
    JSON path (``$.plan.frames.d3: ...``) or says what to run."""


@dataclass(frozen=True)
class MeasureEnd:
    """Every dancer's mark at the end of measure ``index`` (0: the downbeat of measure 1), at ``time_s`` s:
    ``positions[dancer] = (x m, y m, facing deg)``."""

    index: int
    time_s: float
    positions: Mapping[str, Pose]


def _read() -> Any:
    return field(default=None, compare=False, repr=False)


@dataclass(frozen=True, eq=False)
class StoredPlan:
    """A show's derived plan (see the module doc): ``dancers`` in sample order, ``measures`` (one
    :class:`MeasureEnd` per measure end), ``warnings`` (the feasibility warnings as JSON objects,
    :meth:`rehearse.stage.feasibility.Warning.from_json` reads them) and, when stored with samples,
    ``fps``, ``t0_s`` (s) and ``frames`` (n, F, 3): x m, y m, facing deg of dancer i at ``t0_s + k / fps``.

    :meth:`samples` gives the fixed-rate samples as the readers (synthesis, cue follow spots, tracking,
    the GUI) use them; :meth:`rows` the measure ends by index.
    """

    dancers: tuple[str, ...]
    measures: tuple[MeasureEnd, ...] = ()
    warnings: tuple[dict, ...] = ()
    fps: float | None = None
    t0_s: float = 0.0
    frames: np.ndarray | None = None
    source: dict | None = _read()  # the JSON read (None: made in Python)
    read_as: tuple | None = _read()  # the field values as read, to tell which were replaced since

    @property
    def has_samples(self) -> bool:
        """Whether the fixed-rate samples are stored (``rehearse plan --write`` stores them)."""
        return self.frames is not None and self.fps is not None

    def samples(self) -> tuple[list[str], np.ndarray, np.ndarray, np.ndarray]:
        """The fixed-rate samples: dancers, times (F,) s, positions (F, n, 2) m, facing (F, n) deg.

        PlanError when the plan holds marks only."""
        arr, fps = self.frames, self.fps
        if arr is None or fps is None:  # not has_samples
            raise PlanError("plan: no fixed-rate samples stored; run `rehearse plan SHOW.json --write` first")
        times = float(self.t0_s) + np.arange(arr.shape[1]) / float(fps)
        return list(self.dancers), times, arr[:, :, :2].transpose(1, 0, 2), arr[:, :, 2].T

    def rows(self) -> dict[int, MeasureEnd]:
        """The measure ends by their index (0: the downbeat of measure 1)."""
        return {m.index: m for m in self.measures}

    def marks(self, dancer: str, measures: int) -> np.ndarray | None:
        """``dancer``'s (x m, y m, bearing deg) at every measure boundary 0..``measures`` (``measures + 1`` rows), or
        None when the plan does not place them at every one."""
        if dancer not in self.dancers:
            return None
        rows = {m.index: m.positions.get(dancer) for m in self.measures}
        if any(rows.get(k) is None for k in range(measures + 1)):
            return None
        return np.array([rows[k] for k in range(measures + 1)], dtype=float)

    def __bool__(self) -> bool:
        return True  # a stored plan is there (``if show.plan``), even with no measures yet

    @classmethod
    def of(cls, plan: StoredPlan | dict | None, path: str = "$.plan") -> StoredPlan | None:
        """``plan`` typed: a StoredPlan as it is, plan JSON (:func:`rehearse.stage.plan.plan_json`'s dict) read
        with :meth:`from_json`, None as None; for functions that take either."""
        return plan if plan is None or isinstance(plan, StoredPlan) else cls.from_json(plan, path)

    # -- JSON ---------------------------------------------------------------------------

    @classmethod
    def from_json(cls, d: Any, path: str = "$.plan") -> StoredPlan:
        """Read and check a stored plan; PlanError names the JSON path of the first problem."""
        if not isinstance(d, dict):
            raise PlanError(f"{path}: expected an object, got {type(d).__name__}")
        for key in ("dancers", "measures", "warnings"):
            if key not in d:
                raise PlanError(f"{path}.{key}: is missing (required)")
        dancers = d["dancers"]
        if not isinstance(dancers, list) or not all(isinstance(x, str) for x in dancers):
            raise PlanError(f"{path}.dancers: expected a list of dancer ids")
        if len(set(dancers)) != len(dancers):
            raise PlanError(f"{path}.dancers: a dancer is listed twice")
        measures = tuple(_measure(m, f"{path}.measures[{i}]") for i, m in enumerate(_list(d["measures"], f"{path}.measures")))
        warnings = _list(d["warnings"], f"{path}.warnings")
        for i, w in enumerate(warnings):
            if not isinstance(w, dict):
                raise PlanError(f"{path}.warnings[{i}]: expected an object")
        fps = d.get("fps")
        if fps is not None and not (_is_number(fps) and fps > 0):
            raise PlanError(f"{path}.fps: expected a positive number of samples per second, got {fps!r}")
        t0 = d.get("t0_s", 0.0)
        if not _is_number(t0):
            raise PlanError(f"{path}.t0_s: expected a number of seconds, got {t0!r}")
        frames = None if "frames" not in d else _frames(d["frames"], dancers, f"{path}.frames")
        if frames is not None and fps is None:
            raise PlanError(f"{path}.fps: is missing (frames are stored at fps samples per second)")
        plan = cls(tuple(dancers), measures, tuple(copy.deepcopy(warnings)), fps, t0, frames)
        object.__setattr__(plan, "source", _copy(d))
        object.__setattr__(plan, "read_as", _values(plan))
        return plan

    def to_json(self) -> dict:
        """The plan's JSON object: each part not replaced since it was read as it was read, the others as
        :func:`rehearse.stage.plan.plan_json` writes them."""
        full: dict[str, Any] = {
            "dancers": list(self.dancers),
            "measures": [{"index": m.index, "time_s": m.time_s, "positions": {k: list(v) for k, v in m.positions.items()}}
                         for m in self.measures],
            "warnings": copy.deepcopy(list(self.warnings)),
        }
        if self.fps is not None:
            full["fps"] = self.fps
            full["t0_s"] = self.t0_s
        if self.frames is not None:
            full["frames"] = {k: self.frames[i].tolist() for i, k in enumerate(self.dancers)}
        if self.source is None or self.read_as is None:
            return full
        same = {f: now is was for f, now, was in zip(_FIELDS, _values(self), self.read_as, strict=True)}
        out: dict[str, Any] = {}
        for k, raw in self.source.items():
            if same.get(k, False):
                out[k] = _copy({k: raw})[k]
            elif k in full:
                out[k] = full[k]
        for k, v in full.items():
            if k not in out and not same.get(k, False):  # a part absent when read and not replaced stays absent
                out[k] = v
        return out


_FIELDS = tuple(f.name for f in fields(StoredPlan) if f.name not in ("source", "read_as"))


def _copy(d: dict) -> dict:
    """A copy of plan JSON that shares nothing with ``d``; the frames (most of a plan: a row of three numbers
    per sample) row by row, which is several times faster than :func:`copy.deepcopy`."""
    out = {k: v for k, v in d.items() if k != "frames"}
    out = copy.deepcopy(out)
    if "frames" in d:
        f = d["frames"]
        out["frames"] = {k: [r[:] if isinstance(r, list) else copy.deepcopy(r) for r in rows] if isinstance(rows, list)
                         else copy.deepcopy(rows) for k, rows in f.items()} if isinstance(f, dict) else copy.deepcopy(f)
    return {k: out[k] for k in d}  # the keys in their order


def _values(plan: StoredPlan) -> tuple:
    return tuple(getattr(plan, f) for f in _FIELDS)


def _is_number(v: Any) -> TypeGuard[float]:
    """Whether ``v`` is a finite JSON number (an int or a float, not a boolean)."""
    return isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)


def _list(v: Any, path: str) -> list:
    if not isinstance(v, list):
        raise PlanError(f"{path}: expected a list")
    return v


def _pose(v: Any, path: str) -> Pose:
    if not (isinstance(v, list | tuple) and len(v) == 3 and all(_is_number(x) for x in v)):
        raise PlanError(f"{path}: expected [x m, y m, facing deg], got {str(v)[:60]}")
    return (v[0], v[1], v[2])


def _measure(m: Any, path: str) -> MeasureEnd:
    if not isinstance(m, dict):
        raise PlanError(f"{path}: expected an object")
    index, time_s, positions = m.get("index"), m.get("time_s"), m.get("positions")
    if isinstance(index, bool) or not isinstance(index, int) or index < 0:
        raise PlanError(f"{path}.index: expected a measure index 0 or more, got {index!r}")
    if not _is_number(time_s):
        raise PlanError(f"{path}.time_s: expected a number of seconds, got {time_s!r}")
    if not isinstance(positions, dict):
        raise PlanError(f"{path}.positions: expected an object of dancer -> [x, y, facing]")
    return MeasureEnd(index, time_s, {k: _pose(v, f"{path}.positions.{k}") for k, v in positions.items()})


def _frames(v: Any, dancers: list[str], path: str) -> np.ndarray:
    """(n, F, 3) float samples, read-only; every dancer has the same number of finite samples."""
    if not isinstance(v, dict):
        raise PlanError(f"{path}: expected an object of dancer -> samples")
    rows: list[np.ndarray] = []
    for k in dancers:
        if k not in v:
            raise PlanError(f"{path}.{k}: is missing (every dancer of the plan has samples)")
        samples = v[k]
        # numbers only: numpy would take "1.5" and true as 1.5 and 1.0 (the schema leaves the samples to us);
        # a plan built in code may hold numpy's own numbers and rows
        if isinstance(samples, np.ndarray):
            ok = samples.dtype.kind in "iuf"
        else:
            ok = isinstance(samples, list | tuple) and all(
                isinstance(s, list | tuple | np.ndarray)
                and all(isinstance(x, _NUMBERS) and type(x) is not bool for x in s)
                for s in samples)
        if not ok:
            raise PlanError(f"{path}.{k}: expected a list of [x m, y m, facing deg] numbers")
        try:
            a = np.array(samples, dtype=float)
        except (TypeError, ValueError):  # rows of other lengths
            raise PlanError(f"{path}.{k}: expected a list of [x m, y m, facing deg]") from None
        if a.ndim != 2 or a.shape[1] != 3 or (rows and len(a) != len(rows[0])) or not np.isfinite(a).all():
            raise PlanError(f"{path}.{k}: expected {f'{len(rows[0])} ' if rows else ''}finite samples [x, y, facing]")
        rows.append(a)
    arr = np.stack(rows) if rows else np.zeros((0, 0, 3))
    arr.flags.writeable = False
    return arr


__all__ = ["StoredPlan", "MeasureEnd", "PlanError", "Pose"]
