"""What the bench's fits learn from, one JSON row per song, cached beside the song's rendering.

bench/fit_meter_weights.py (the readings' candidates), bench/fit_downbeat_confidence.py (each measure's evidence)
and bench/fit_reading_confidence.py (the song's evidence) analyse hundreds of rendered songs; a row is kept in
``cache/NAME.json`` and used again while its song's key (its parameters) and the fit's row version match.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

from bench.meter_corpus import Song

PROGRESS_EVERY = 40  # songs between progress lines


def cached_rows(songs: list[Song], cache: Path, version: int | str, job: Callable[[Song], dict], jobs: int,
                cached: bool = True, suffix: str = "") -> tuple[dict[str, dict], str]:
    """Every song's row by name: read from ``cache/NAME{suffix}.json`` where its key and ``version`` match (and
    ``cached``), else ``job(song)`` (``jobs`` at once, in worker processes: a picklable callable) and written
    there; and a line saying how many were analysed and how long it took."""
    cache.mkdir(parents=True, exist_ok=True)
    rows: dict[str, dict] = {}
    todo = []
    for s in songs:
        p = cache / f"{s.name}{suffix}.json"
        if cached and p.is_file():
            row = json.loads(p.read_text())
            if row.get("key") == s.key and row.get("version") == version:
                rows[s.name] = row
                continue
        todo.append(s)
    t0 = time.perf_counter()
    with ProcessPoolExecutor(max(1, jobs)) as pool:
        for i, (s, row) in enumerate(zip(todo, pool.map(job, todo, chunksize=4))):
            (cache / f"{s.name}{suffix}.json").write_text(json.dumps(row))
            rows[s.name] = row
            if (i + 1) % PROGRESS_EVERY == 0:
                print(f"    {i + 1}/{len(todo)} analysed ({time.perf_counter() - t0:.0f} s)", flush=True)
    took = time.perf_counter() - t0
    return rows, (f"{len(todo)} songs analysed in {took:.0f} s ({jobs} at once), {len(songs) - len(todo)} rows "
                  f"cached in {cache}")


def analysed(job: Callable, items: list, jobs: int, what: str) -> list[dict]:
    """``job(item)`` for every item (``jobs`` at once, not cached: click tracks are made, not rendered), the rows
    the analysis refused left out."""
    with ProcessPoolExecutor(max(1, jobs)) as pool:
        rows = [r for r in pool.map(job, items, chunksize=4) if "error" not in r]
    print(f"  {len(items)} {what} analysed", flush=True)
    return rows
