"""Best-of-N wall-clock timing shared by the benchmark scripts (seconds)."""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any


def best_timed(fn: Callable[[], Any], repeat: int = 7) -> tuple[float, Any]:
    """The fastest of ``repeat`` runs of ``fn`` in seconds, and what the last run returned.

    The minimum is the figure least disturbed by other work on a shared machine.
    """
    times, out = [], None
    for _ in range(max(1, repeat)):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return min(times), out


def best_of(fn: Callable[[], Any], repeat: int = 7) -> float:
    """The fastest of ``repeat`` runs of ``fn``, in seconds."""
    return best_timed(fn, repeat)[0]
