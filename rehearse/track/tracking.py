"""Multi-target tracking on the stage floor: constant-velocity Kalman filters and Hungarian assignment.

Every track is a Kalman filter on (x, y, vx, vy) in metres and m/s with white-noise
acceleration.  Each frame the tracks are predicted, detections are assigned to
them by :func:`scipy.optimize.linear_sum_assignment` on the Mahalanobis distance,
with a gate (Mahalanobis, or within ``gate_m`` metres, so a sudden stop is not lost);
a detection carrying a marker id never joins a track of another id, and re-acquires
its own track when it reappears outside the gate.  Unassigned detections start
tracks (a marker's at once, an unlabelled one after ``min_hits`` frames); tracks
unseen for ``max_missed_s`` end.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from .detection import Detections

_FORBIDDEN = 1e12


def _assign(cost: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The Hungarian assignment of least total ``cost`` (rows, columns): SciPy's linear_sum_assignment."""
    # lazy: scipy.optimize costs 0.6 s CPU at import, and this module comes with the tracking pipeline, which
    # `rehearse compare` (through the report) and `rehearse track calibrate` import without tracking a frame
    from scipy.optimize import linear_sum_assignment

    return linear_sum_assignment(cost)


@dataclass
class TrackPoint:
    """One track's estimate at one frame: ``id``, ``x``, ``y`` m, ``confidence`` 0..1."""

    time: float
    id: str
    x: float
    y: float
    confidence: float


@dataclass
class _Track:
    key: int
    label: int
    x: np.ndarray  # (4,)
    P: np.ndarray  # (4, 4)
    hits: int = 1
    missed: int = 0
    last_t: float = 0.0


@dataclass
class Tracker:
    """Kalman + Hungarian tracker; ``names[label]`` is the id reported for a marker label (a dancer id).

    ``accel`` process noise (m/s²), ``sigma`` measurement noise (m), ``gate`` Mahalanobis² gate,
    ``gate_m`` distance always accepted (m), ``max_missed_s`` coasting time before a track ends (s).
    ``plan_at(t)`` (positions (n, 2) m of the ``names`` at time t s) names markerless tracks: a new
    unlabelled track takes the nearest planned dancer no live track holds, within ``claim_m``.
    """

    names: list[str] | None = None
    accel: float = 4.0
    sigma: float = 0.02
    gate: float = 16.0
    gate_m: float = 0.3
    max_missed_s: float = 0.5
    min_hits: int = 3
    plan_at: Callable[[float], np.ndarray] | None = None
    claim_m: float = 1.0
    tracks: list[_Track] = field(default_factory=list)
    _next: int = 0
    _t: float | None = None

    def _name(self, tr: _Track) -> str:
        if tr.label >= 0:
            return self.names[tr.label] if self.names and tr.label < len(self.names) else f"m{tr.label}"
        return f"t{tr.key}"

    def _predict(self, dt: float) -> None:
        if not self.tracks or dt <= 0:
            return
        F = np.eye(4)
        F[0, 2] = F[1, 3] = dt
        g = np.array([[dt**2 / 2, 0], [0, dt**2 / 2], [dt, 0], [0, dt]])
        Q = self.accel**2 * g @ g.T
        X = np.array([t.x for t in self.tracks]) @ F.T
        P = F @ np.array([t.P for t in self.tracks]) @ F.T + Q
        for t, x, p in zip(self.tracks, X, P, strict=True):
            t.x, t.P = x, p

    def _new(self, z: np.ndarray, label: int, t: float) -> _Track:
        P = np.diag([self.sigma**2, self.sigma**2, 1.0, 1.0])
        tr = _Track(self._next, int(label), np.array([z[0], z[1], 0.0, 0.0]), P, last_t=t)
        self._next += 1
        return tr

    def _update(self, tr: _Track, z: np.ndarray, t: float) -> None:
        S = tr.P[:2, :2] + self.sigma**2 * np.eye(2)
        K = tr.P[:, :2] @ np.linalg.inv(S)
        tr.x = tr.x + K @ (z - tr.x[:2])
        tr.P = (np.eye(4) - K[:, :2] @ np.eye(2, 4)) @ tr.P
        tr.hits += 1
        tr.missed = 0
        tr.last_t = t

    def _claim(self, t: float) -> None:
        """Give unlabelled tracks the free planned dancers nearest to them (Hungarian, within ``claim_m``)."""
        if self.plan_at is None:
            return
        free_t = [i for i, tr in enumerate(self.tracks) if tr.label < 0 and tr.hits >= self.min_hits]
        held = {tr.label for tr in self.tracks if tr.label >= 0}
        free_d = [j for j in range(len(self.names or [])) if j not in held]
        if not free_t or not free_d:
            return
        plan = np.asarray(self.plan_at(t), dtype=float)[free_d]
        X = np.array([self.tracks[i].x[:2] for i in free_t])
        d = np.linalg.norm(X[:, None] - plan[None], axis=2)
        rows, cols = _assign(np.where(d <= self.claim_m, d, _FORBIDDEN))
        for r, c in zip(rows, cols, strict=True):
            if d[r, c] <= self.claim_m:
                self.tracks[free_t[r]].label = free_d[c]

    def cost(self, det: Detections) -> np.ndarray:
        """Assignment cost (tracks, detections): Mahalanobis², forbidden outside the gate or for another marker."""
        T, N = len(self.tracks), len(det.labels)
        if T == 0 or N == 0:
            return np.zeros((T, N))
        X = np.array([t.x[:2] for t in self.tracks])
        S = np.array([t.P[:2, :2] for t in self.tracks]) + self.sigma**2 * np.eye(2)
        y = det.points[None, :, :] - X[:, None, :]  # (T, N, 2)
        d2 = np.einsum("tni,tij,tnj->tn", y, np.linalg.inv(S), y)
        dist = np.linalg.norm(y, axis=2)
        lab = np.array([t.label for t in self.tracks])
        clash = (lab[:, None] >= 0) & (det.labels[None, :] >= 0) & (lab[:, None] != det.labels[None, :])
        ok = ((d2 <= self.gate) | (dist <= self.gate_m)) & ~clash
        return np.where(ok, d2, _FORBIDDEN)

    def step(self, t: float, det: Detections) -> list[TrackPoint]:
        """Advance to time ``t`` (s) with this frame's detections; returns the confirmed tracks' estimates."""
        dt = 0.0 if self._t is None else t - self._t
        self._t = t
        self._predict(dt)
        C = self.cost(det)
        used_t: set[int] = set()
        used_d: set[int] = set()
        if C.size:
            rows, cols = _assign(C)
            for r, c in zip(rows, cols, strict=True):
                if C[r, c] < _FORBIDDEN:
                    self._update(self.tracks[r], det.points[c], t)
                    used_t.add(int(r))
                    used_d.add(int(c))
        self._claim(t)
        by_label = {tr.label: i for i, tr in enumerate(self.tracks) if tr.label >= 0}
        for c in range(len(det.labels)):
            if c in used_d:
                continue
            lab = int(det.labels[c])
            if lab >= 0 and lab in by_label and by_label[lab] not in used_t:  # re-acquired outside the gate
                i = by_label[lab]
                self.tracks[i] = self._new(det.points[c], lab, t)
                self.tracks[i].hits = self.min_hits
                used_t.add(i)
            elif lab < 0 or lab not in by_label:
                tr = self._new(det.points[c], lab, t)
                if lab >= 0:
                    tr.hits = self.min_hits
                    by_label[lab] = len(self.tracks)
                self.tracks.append(tr)
                used_t.add(len(self.tracks) - 1)
        for i, tr in enumerate(self.tracks):
            if i not in used_t:
                tr.missed += 1
        self.tracks = [tr for tr in self.tracks if t - tr.last_t <= self.max_missed_s]
        out = []
        for tr in self.tracks:
            if tr.hits >= self.min_hits:
                conf = float(np.exp(-(t - tr.last_t) / 0.2))
                out.append(TrackPoint(t, self._name(tr), float(tr.x[0]), float(tr.x[1]), conf))
        return out


def score(truth: np.ndarray, names: list[str], frames: list[list[TrackPoint]],
          match_m: float = 0.5) -> dict[str, float]:
    """Position error and identity swaps of tracked ``frames`` against ``truth`` (F, n, 2) m.

    Per frame each true dancer is matched to the nearest track within ``match_m`` (Hungarian);
    ``rms_m`` is over matched pairs, ``swaps`` counts changes of a dancer's matched track id,
    ``wrong_id`` the matched pairs whose id is not the dancer's, ``missed`` the unmatched dancer-frames.
    """
    sq: list[float] = []
    last: dict[int, str] = {}
    swaps = wrong = missed = 0
    for k, pts in enumerate(frames):
        g = truth[k]
        if not pts:
            missed += len(g)
            continue
        est = np.array([[p.x, p.y] for p in pts])
        d = np.linalg.norm(g[:, None] - est[None], axis=2)
        r, c = _assign(np.where(d <= match_m, d, 1e6))
        good = d[r, c] <= match_m
        missed += len(g) - int(good.sum())
        for i, j in zip(r[good], c[good], strict=True):
            sq.append(float(d[i, j]) ** 2)
            tid = pts[j].id
            if i in last and last[i] != tid:
                swaps += 1
            last[i] = tid
            wrong += tid != names[i]
    return {"rms_m": float(np.sqrt(np.mean(sq))) if sq else float("nan"), "max_m": float(np.sqrt(max(sq, default=0))),
            "swaps": swaps, "wrong_id": wrong, "missed": missed, "pairs": len(sq)}
