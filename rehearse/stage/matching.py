"""Who goes to which mark: bipartite matching for boundary-condition transitions (paper 4.3.1).

Three modes, all exact and deterministic:

* ``min_total`` — minimal sum of straight-line distances (scipy's
  ``linear_sum_assignment``, a modified Jonker-Volgenant solver);
* ``equal`` — the paper's equal distances: weights ``|d_ij - D|`` where ``D`` is the
  mean distance of the min-total matching, so everyone travels about as far;
* ``bottleneck`` — the smallest possible longest distance (bisection over the
  sorted distinct distances with a Hopcroft-Karp feasibility test), then the
  minimal total among the matchings that achieve it.

Constraints are a boolean ``allowed`` matrix (dancer i may take mark j): pins set
a row to one mark, sub-formations restrict a subgroup's rows to its marks.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..show.model import MATCHING as MODES  # the show document names the modes a boundary segment may ask for
from .errors import StageError

_FORBIDDEN = 1e9  # metres: a cost no real stage reaches; used where scipy needs finite entries


@dataclass(frozen=True)
class Assignment:
    """``mark[i]`` is the mark index of dancer i; ``distance[i]`` its straight-line travel (metres)."""

    mark: np.ndarray
    distance: np.ndarray

    @property
    def total(self) -> float:
        """Sum of the travelled distances, metres."""
        return float(self.distance.sum())

    @property
    def longest(self) -> float:
        """The longest single travel, metres."""
        return float(self.distance.max()) if len(self.distance) else 0.0

    @property
    def spread(self) -> float:
        """Standard deviation of the travelled distances (metres): small = equal distances."""
        return float(self.distance.std()) if len(self.distance) else 0.0


def distance_matrix(start: np.ndarray, marks: np.ndarray) -> np.ndarray:
    """Straight-line distances (n, m) in metres between start positions (n, 2) and marks (m, 2)."""
    d = start[:, None, :] - marks[None, :, :]
    return np.sqrt(d[..., 0] ** 2 + d[..., 1] ** 2)


def match(
    start: np.ndarray,
    marks: np.ndarray,
    mode: str = "min_total",
    allowed: np.ndarray | None = None,
    cost: np.ndarray | None = None,
    where: str = "",
) -> Assignment:
    """Assign each of n dancers at ``start`` (n, 2) to one of n ``marks`` (n, 2).

    ``allowed`` (n, n) bool restricts the pairs; ``cost`` (n, n) overrides the distance
    matrix (used for dancers entering from the nearest wing).  Raises :class:`StageError`
    when the counts differ or the constraints leave no complete matching.
    """
    start = np.asarray(start, dtype=float).reshape(-1, 2)
    marks = np.asarray(marks, dtype=float).reshape(-1, 2)
    n = len(start)
    if len(marks) != n:
        raise StageError(f"{where}{n} dancers but {len(marks)} marks; a transition needs one mark per dancer")
    if mode not in MODES:
        raise StageError(f"{where}unknown matching {mode!r}; expected one of {', '.join(MODES)}")
    if n == 0:
        return Assignment(np.zeros(0, dtype=int), np.zeros(0))
    d = distance_matrix(start, marks) if cost is None else np.asarray(cost, dtype=float)
    ok = np.ones((n, n), dtype=bool) if allowed is None else np.asarray(allowed, dtype=bool)
    if mode == "min_total":
        col = _lsa(d, ok, where)
    elif mode == "equal":
        base = _lsa(d, ok, where)
        mean = d[np.arange(n), base].mean()
        col = _lsa(np.abs(d - mean), ok, where)
    else:
        col = _bottleneck(d, ok, where)
    return Assignment(col, d[np.arange(n), col])


def _lsa(w: np.ndarray, ok: np.ndarray, where: str) -> np.ndarray:
    """The mark (column) of each dancer (row) of minimal total cost ``w`` among the ``ok`` pairs."""
    from scipy.optimize import linear_sum_assignment  # lazy: scipy.optimize costs ~0.5 s at import

    cost = np.where(ok, w, _FORBIDDEN)
    rows, cols = linear_sum_assignment(cost)
    out = np.empty(len(w), dtype=int)
    out[rows] = cols
    if not ok[np.arange(len(w)), out].all():
        raise StageError(f"{where}the pins and sub-formation restrictions leave no way to give every dancer a mark")
    return out


def _perfect(mask: np.ndarray) -> bool:
    """Whether the bipartite graph ``mask`` has a perfect matching (Hopcroft-Karp)."""
    # lazy: scipy.sparse.csgraph costs ~0.5 s at import
    from scipy.sparse import csr_matrix
    from scipy.sparse.csgraph import maximum_bipartite_matching

    if not mask.any(axis=1).all() or not mask.any(axis=0).all():
        return False
    m = maximum_bipartite_matching(csr_matrix(mask), perm_type="column")
    return bool((m >= 0).all())


def _bottleneck(d: np.ndarray, ok: np.ndarray, where: str) -> np.ndarray:
    if not _perfect(ok):
        raise StageError(f"{where}the pins and sub-formation restrictions leave no way to give every dancer a mark")
    # The optimum is one of the allowed distances; it is at least the largest row/column minimum.
    dd = np.where(ok, d, np.inf)
    lower = max(dd.min(axis=1).max(), dd.min(axis=0).max())
    values = np.unique(dd[np.isfinite(dd) & (dd >= lower)])
    lo, hi = 0, len(values) - 1
    while lo < hi:
        mid = (lo + hi) // 2
        if _perfect(dd <= values[mid]):
            hi = mid
        else:
            lo = mid + 1
    limit = values[lo]
    # Minimal total among the matchings whose longest distance is the bottleneck value.
    return _lsa(d, ok & (dd <= limit + 1e-12), where)
