"""Feasibility of a plan, per dancer per measure: speed, near-misses, collisions, stage edges, wings.

Each :class:`Warning` names the dancer, the measure, the measured value and the
limit, with a message a rehearsal director can read aloud.  Everything is
vectorised over frames and dancer pairs.

* ``speed`` — fastest travel in the measure (m/s) above the limit (the segment's
  ``speed_limit`` or :attr:`Limits.speed_limit`);
* ``collision`` — two dancers on stage closer than the sum of their radii (m);
* ``near_miss`` — two dancers passing each other (relative speed above
  :attr:`Limits.pass_speed` at their closest) with less than :attr:`Limits.near_miss`
  metres of clearance between their bodies (centre distance minus both radii);
* ``off_stage`` — outside the stage and not in a wing (metres outside);
* ``wing`` — entering or leaving the stage somewhere other than through a wing.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from ..show.document import Wing

CONTACT_SLACK = 1e-3  # metres: overlaps under a millimetre are rounding, not contact


@dataclass(frozen=True)
class Limits:
    """Limits of the feasibility check (config ``[stage]``; metres and m/s)."""

    radius: float = 0.35  # a dancer's disc
    speed_limit: float = 3.0  # travel faster than this cannot be danced (a run is about 3 m/s)
    near_miss: float = 0.6  # clearance between bodies below which a pass is a near-miss
    pass_speed: float = 0.3  # relative speed above which two dancers are passing, not standing together


@dataclass(frozen=True)
class Warning:
    """A feasibility warning; ``measure`` is 1-based, ``value`` and ``limit`` in the kind's unit."""

    kind: str
    dancer: str
    measure: int
    value: float
    limit: float
    message: str

    def to_json(self) -> dict:
        """The warning as the JSON object of the plan contract (values rounded to millimetres)."""
        return {"kind": self.kind, "dancer": self.dancer, "measure": self.measure,
                "value": round(float(self.value), 3), "limit": round(float(self.limit), 3), "message": self.message}

    @classmethod
    def from_json(cls, d: dict) -> Warning:
        """The warning back from :meth:`to_json`'s object (KeyError, TypeError or ValueError when it is not one)."""
        return cls(str(d["kind"]), str(d["dancer"]), int(d["measure"]), float(d["value"]), float(d["limit"]),
                   str(d["message"]))


def in_wings(pos: np.ndarray, wings: Sequence[Wing]) -> np.ndarray:
    """Whether positions (..., 2) lie inside any wing rectangle (objects with x, y, width, depth)."""
    out = np.zeros(pos.shape[:-1], dtype=bool)
    for w in wings:
        out |= (np.abs(pos[..., 0] - w.x) <= w.width / 2 + 1e-6) & (np.abs(pos[..., 1] - w.y) <= w.depth / 2 + 1e-6)
    return out


def on_stage(pos: np.ndarray, width: float, depth: float, tol: float = 0.01) -> np.ndarray:
    """Whether positions (..., 2) are on the stage floor (``tol`` metres of slack at the edges)."""
    return (np.abs(pos[..., 0]) <= width / 2 + tol) & (pos[..., 1] >= -tol) & (pos[..., 1] <= depth + tol)


def check(
    dancers: list[str],
    times: np.ndarray,
    positions: np.ndarray,
    frame_measure: np.ndarray,
    width: float,
    depth: float,
    wings: list[Wing],
    radius: np.ndarray,
    speed_limit: np.ndarray,
    limits: Limits = Limits(),
) -> list[Warning]:
    """Warnings for a plan: ``positions`` (F, n, 2) at ``times`` (F,) s; ``frame_measure`` (F,) 1-based.

    ``speed_limit`` (F, n) m/s is the limit in force for each dancer at each frame.
    """
    n = positions.shape[1]
    stage = on_stage(positions, width, depth)
    wing = in_wings(positions, wings)
    out = _speed_warnings(dancers, times, positions, frame_measure, stage, speed_limit)
    out += _off_stage_warnings(dancers, positions, frame_measure, width, depth, stage, wing)
    out += _wing_warnings(dancers, frame_measure, stage, wing)
    # Pairs: collisions and near-misses, among dancers on stage.
    if n > 1:
        out.extend(_pairs(dancers, times, positions, stage, frame_measure, radius, limits))
    out.sort(key=lambda w: (w.measure, w.kind, w.dancer))
    return out


def _speed_warnings(dancers: list[str], times: np.ndarray, positions: np.ndarray, frame_measure: np.ndarray,
                    stage: np.ndarray, speed_limit: np.ndarray) -> list[Warning]:
    """The fastest travel (m/s) of each dancer in each measure where it goes over ``speed_limit`` (F, n)."""
    n = positions.shape[1]
    dt = np.diff(times)
    step = np.hypot(*np.diff(positions, axis=0).transpose(2, 0, 1))  # (F-1, n)
    speed = np.where(dt[:, None] > 1e-4, step / np.maximum(dt, 1e-4)[:, None], 0.0)
    # A step counts for the measure it ends in; only steps touching the stage count.
    seen = stage[1:] | stage[:-1]
    m_step = frame_measure[1:]
    over = (speed > speed_limit[1:] + 1e-6) & seen
    out = []
    for key, vals in _worst(over, speed, m_step, n):
        m, i = key
        lim = float(speed_limit[1:][over[:, i] & (m_step == m), i].min())
        out.append(Warning("speed", dancers[i], m, vals, lim,
                           f"{dancers[i]} must travel at {vals:.2f} m/s in measure {m}, over the {lim:.2f} m/s limit"))
    return out


def _off_stage_warnings(dancers: list[str], positions: np.ndarray, frame_measure: np.ndarray, width: float,
                        depth: float, stage: np.ndarray, wing: np.ndarray) -> list[Warning]:
    """How far (m) each dancer is off the stage, and not in a wing, at worst in each measure."""
    F, n = positions.shape[:2]
    off = ~stage & ~wing
    dist_out = np.maximum.reduce([np.abs(positions[..., 0]) - width / 2, -positions[..., 1],
                                  positions[..., 1] - depth, np.zeros((F, n))])
    return [Warning("off_stage", dancers[i], m, v, 0.0,
                    f"{dancers[i]} is {v:.2f} m off the stage in measure {m}, not in a wing")
            for (m, i), v in _worst(off, dist_out, frame_measure, n)]


def _wing_warnings(dancers: list[str], frame_measure: np.ndarray, stage: np.ndarray,
                   wing: np.ndarray) -> list[Warning]:
    """Entrances and exits: a change between on stage and off stage must happen next to a wing."""
    F, n = stage.shape
    m_step = frame_measure[1:]
    change = stage[1:] != stage[:-1]
    offside = np.where(stage[1:], wing[:-1], wing[1:])  # the off-stage end of the step
    bad = change & ~offside
    out = []
    for (m, i), _ in _worst(bad, np.ones((F - 1, n)), m_step, n):
        what = "enters" if bool(stage[1:][bad[:, i] & (m_step == m), i][0]) else "leaves"
        out.append(Warning("wing", dancers[i], m, 1.0, 0.0,
                           f"{dancers[i]} {what} the stage in measure {m} away from any wing"))
    return out


def _worst(mask: np.ndarray, value: np.ndarray, measure: np.ndarray, n: int) -> list[tuple[tuple[int, int], float]]:
    """(measure, dancer) -> the largest value where ``mask`` holds, over (frames, dancers) arrays."""
    f, i = np.nonzero(mask)
    if len(f) == 0:
        return []
    key = measure[f].astype(np.int64) * n + i
    v = value[f, i]
    order = np.lexsort((-v, key))
    key, v = key[order], v[order]
    first = np.concatenate([[True], key[1:] != key[:-1]])
    return [((int(k // n), int(k % n)), float(x)) for k, x in zip(key[first], v[first], strict=True)]


def _episodes(mask: np.ndarray, value: np.ndarray, other: np.ndarray) -> list[tuple[int, int, float, float]]:
    """Per run of consecutive True frames in a column of (F, P) arrays: (column, frame of the
    minimum ``value``, that minimum, the run's maximum of ``other``)."""
    F, P = mask.shape
    m = np.vstack([mask, np.zeros((1, P), dtype=bool)]).T.ravel()  # a False between columns ends every run
    v = np.vstack([value, np.full((1, P), np.inf)]).T.ravel()
    o = np.vstack([other, np.zeros((1, P))]).T.ravel()
    idx = np.flatnonzero(m)
    if len(idx) == 0:
        return []
    starts = np.flatnonzero(np.concatenate([[True], np.diff(idx) > 1]))
    vi = v[idx]
    lo = np.minimum.reduceat(vi, starts)
    hi = np.maximum.reduceat(o[idx], starts)
    run = np.repeat(np.arange(len(starts)), np.diff(np.append(starts, len(idx))))
    at = np.flatnonzero(vi == lo[run])
    firsts = at[np.concatenate([[True], run[at][1:] != run[at][:-1]])]
    best = idx[firsts]
    return [(int(b // (F + 1)), int(b % (F + 1)), float(x), float(y)) for b, x, y in zip(best, lo, hi, strict=True)]


def _pairs(dancers: list[str], times: np.ndarray, positions: np.ndarray, stage: np.ndarray, frame_measure: np.ndarray,
           radius: np.ndarray, limits: Limits) -> list[Warning]:
    """One warning per collision or near-miss episode of a pair, at the measure of its closest moment.

    A near-miss episode is a stretch where the pair is within the clearance limit and, at
    its closest moment, moves past each other faster than ``pass_speed`` (two dancers
    walking side by side in a flow are not passing).
    """
    F, n = positions.shape[:2]
    iu, ju = np.triu_indices(n, 1)
    contact = radius[iu] + radius[ju]
    vel = np.gradient(positions, times, axis=0) if F > 1 else np.zeros_like(positions)
    d = np.hypot(positions[:, iu, 0] - positions[:, ju, 0], positions[:, iu, 1] - positions[:, ju, 1])
    both = stage[:, iu] & stage[:, ju]
    hit = both & (d < contact - CONTACT_SLACK)
    rel = np.hypot(vel[:, iu, 0] - vel[:, ju, 0], vel[:, iu, 1] - vel[:, ju, 1])
    close = both & (d - contact < limits.near_miss)
    out: list[Warning] = []
    for k, f, v, _ in _episodes(hit, d, rel):
        i, j, m, lim = dancers[iu[k]], dancers[ju[k]], int(frame_measure[f]), float(contact[k])
        out.append(Warning("collision", i, m, v, lim,
                           f"{i} and {j} collide in measure {m}: {v:.2f} m apart, closer than {lim:.2f} m"))
    seen: dict[tuple[int, int], int] = {}
    for k, f, v, _ in _episodes(close, d - contact, rel):
        if rel[f, k] <= limits.pass_speed or v < 0:
            continue  # moving together (or standing) at the closest moment, or already a collision
        i, j, m = dancers[iu[k]], dancers[ju[k]], int(frame_measure[f])
        if (k, m) in seen:  # one warning per pair per measure: the closest pass
            w = out[seen[(k, m)]]
            if v < w.value:
                out[seen[(k, m)]] = Warning("near_miss", i, m, v, limits.near_miss, _near_text(i, j, m, v, limits))
            continue
        seen[(k, m)] = len(out)
        out.append(Warning("near_miss", i, m, v, limits.near_miss, _near_text(i, j, m, v, limits)))
    return out


def _near_text(i: str, j: str, m: int, v: float, limits: Limits) -> str:
    """The sentence of a near-miss of dancers ``i`` and ``j`` in measure ``m``, ``v`` metres apart."""
    return f"{i} passes {j} in measure {m} with {v:.2f} m between them (under {limits.near_miss:.2f} m)"
