"""Multi-object tracking scores: CLEAR MOT (MOTA, MOTP) and identity scores (IDF1, IDP, IDR).

Frame by frame, ground-truth objects are matched to tracker hypotheses as in the
CLEAR MOT protocol (Bernardin & Stiefelhagen 2008) and py-motmetrics: a pair
matched in an earlier frame stays matched while its distance is allowed; the rest
are matched by the Hungarian algorithm on the allowed distances.  A ground-truth
object matched to another hypothesis than last time is an identity switch.
``MOTA = 1 - (misses + false positives + switches) / objects``; MOTP is the mean
distance of matched pairs.  IDF1 (Ristani et al. 2016) matches whole
trajectories once for the sequence, maximising the frames in which a matched pair
is within the distance: ``IDF1 = 2 IDTP / (objects + hypotheses)``.

Distances are given per frame as a (G, H) matrix with NaN where a pair may not
match (beyond the threshold); :func:`ground_distances` and :func:`iou_distances`
make them from positions (m) or boxes (px).  Plain numpy and scipy.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Iterable
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import linear_sum_assignment


def ground_distances(gt: np.ndarray, hyp: np.ndarray, max_m: float = 1.0) -> np.ndarray:
    """Euclidean distances (G, H) m between ground points (G, 2) and (H, 2); NaN beyond ``max_m``."""
    d = np.linalg.norm(np.asarray(gt, float)[:, None, :2] - np.asarray(hyp, float)[None, :, :2], axis=2)
    return np.where(d <= max_m, d, np.nan)


def iou_distances(gt: np.ndarray, hyp: np.ndarray, max_d: float = 0.5) -> np.ndarray:
    """``1 - IoU`` (G, H) of boxes (x, y, w, h) px; NaN beyond ``max_d`` (0.5: IoU below one half)."""
    a, b = np.asarray(gt, float).reshape(-1, 4), np.asarray(hyp, float).reshape(-1, 4)
    iw = np.minimum(a[:, None, 0] + a[:, None, 2], b[None, :, 0] + b[None, :, 2]) - np.maximum(a[:, None, 0], b[None, :, 0])
    ih = np.minimum(a[:, None, 1] + a[:, None, 3], b[None, :, 1] + b[None, :, 3]) - np.maximum(a[:, None, 1], b[None, :, 1])
    inter = np.clip(iw, 0, None) * np.clip(ih, 0, None)
    union = (a[:, 2] * a[:, 3])[:, None] + (b[:, 2] * b[:, 3])[None, :] - inter
    d = 1.0 - inter / np.where(union > 0, union, np.inf)
    return np.where(d <= max_d, d, np.nan)


@dataclass
class MotAccumulator:
    """Counts over a sequence; feed every frame to :meth:`update`, then read :meth:`summary`."""

    objects: int = 0
    hypotheses: int = 0
    matches: int = 0
    misses: int = 0
    false_positives: int = 0
    switches: int = 0
    distance: float = 0.0
    _last: dict = field(default_factory=dict)  # ground-truth id -> hypothesis id of its last match
    _pairs: Counter = field(default_factory=Counter)  # (gt id, hyp id) -> frames within the distance
    _gt_frames: Counter = field(default_factory=Counter)
    _hyp_frames: Counter = field(default_factory=Counter)

    def update(self, gt_ids: Iterable, hyp_ids: Iterable, dist: np.ndarray) -> list[tuple]:
        """One frame: ids present and their distances (G, H), NaN = may not match; returns the matched id pairs."""
        g, h = list(gt_ids), list(hyp_ids)
        D = np.asarray(dist, dtype=float).reshape(len(g), len(h))
        self.objects += len(g)
        self.hypotheses += len(h)
        self._gt_frames.update(g)
        self._hyp_frames.update(h)
        ok = np.isfinite(D)
        for i, j in zip(*np.nonzero(ok), strict=True):
            self._pairs[(g[i], h[j])] += 1
        free_g, free_h = np.ones(len(g), bool), np.ones(len(h), bool)
        pairs = []
        col = {x: j for j, x in enumerate(h)}
        for i, o in enumerate(g):  # keep last frame's correspondences that are still allowed
            j = col.get(self._last.get(o), -1)
            if j >= 0 and free_h[j] and ok[i, j]:
                free_g[i] = free_h[j] = False
                pairs.append((i, j))
        gi, hj = np.nonzero(free_g)[0], np.nonzero(free_h)[0]
        if len(gi) and len(hj):
            sub = D[np.ix_(gi, hj)]
            fin = np.isfinite(sub)
            # a forbidden pair costs more than all allowed ones together (so matches are maximised first),
            # yet little enough that float64 still tells the allowed costs apart
            big = 2.0 * (np.abs(sub[fin]).sum() + 1.0)
            r, c = linear_sum_assignment(np.where(fin, sub, big))
            for a, b in zip(r, c, strict=True):
                if np.isfinite(sub[a, b]):
                    i, j = int(gi[a]), int(hj[b])
                    if g[i] in self._last and self._last[g[i]] != h[j]:
                        self.switches += 1
                    pairs.append((i, j))
        for i, j in pairs:
            self._last[g[i]] = h[j]
            self.distance += float(D[i, j])
        self.matches += len(pairs)
        self.misses += len(g) - len(pairs)
        self.false_positives += len(h) - len(pairs)
        return [(g[i], h[j]) for i, j in pairs]

    def id_true_positives(self) -> int:
        """IDTP: frames of the one-to-one trajectory matching that maximises them (Hungarian)."""
        if not self._pairs:
            return 0
        gs, hs = sorted(self._gt_frames, key=str), sorted(self._hyp_frames, key=str)
        gi, hi = {x: k for k, x in enumerate(gs)}, {x: k for k, x in enumerate(hs)}
        W = np.zeros((len(gs), len(hs)))
        for (a, b), n in self._pairs.items():
            W[gi[a], hi[b]] = n
        r, c = linear_sum_assignment(-W)
        return int(W[r, c].sum())

    def summary(self) -> dict[str, float]:
        """MOTA, MOTP (mean matched distance), IDF1, IDP, IDR and the counts."""
        idtp = self.id_true_positives()
        errors = self.misses + self.false_positives + self.switches
        return {"mota": 1.0 - errors / self.objects if self.objects else float("nan"),  # undefined without truth
                "motp": self.distance / self.matches if self.matches else float("nan"),
                "idf1": 2 * idtp / (self.objects + self.hypotheses) if self.objects + self.hypotheses else float("nan"),
                "idp": idtp / self.hypotheses if self.hypotheses else float("nan"),
                "idr": idtp / self.objects if self.objects else float("nan"),
                "objects": self.objects, "hypotheses": self.hypotheses, "matches": self.matches,
                "misses": self.misses, "false_positives": self.false_positives, "switches": self.switches}


class NearestNeighbourTracker:
    """The naive baseline: each detection takes the id of the nearest previous-frame detection within
    ``max_m`` (m, greedy, nearest pairs first), else a new id.  No motion model, no coasting."""

    def __init__(self, max_m: float = 1.0) -> None:
        self.max_m = max_m
        self._pts = np.zeros((0, 2))
        self._ids: list[int] = []
        self._next = 0

    def step(self, points: np.ndarray) -> list[int]:
        """Ids of this frame's detections ``points`` (N, 2) m."""
        p = np.asarray(points, dtype=float).reshape(-1, 2)
        ids = [-1] * len(p)
        if len(p) and len(self._pts):
            d = np.linalg.norm(p[:, None] - self._pts[None], axis=2)
            used_new, used_old = set(), set()
            for k in np.argsort(d, axis=None):
                i, j = divmod(int(k), d.shape[1])
                if d[i, j] > self.max_m:
                    break
                if i not in used_new and j not in used_old:
                    ids[i] = self._ids[j]
                    used_new.add(i)
                    used_old.add(j)
        for i in range(len(p)):
            if ids[i] < 0:
                ids[i] = self._next
                self._next += 1
        self._pts, self._ids = p, ids
        return ids

