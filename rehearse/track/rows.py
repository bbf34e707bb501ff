"""The tracked-rows CSV `rehearse track` writes: ``time_s,id,x,y,confidence`` (seconds, stage metres, 0..1).

Its own module so the readers of tracked rows (:mod:`rehearse.track.compare`) do not load the tracking
pipeline (the tracker needs SciPy) to learn the column names.
"""

from __future__ import annotations

TYPE_CHECKING = False  # type checkers read it as True; importing typing would cost ~6 ms
if TYPE_CHECKING:
    from collections.abc import Iterable

    from .tracking import TrackPoint

SHOW_TIME_COLUMN = "show_s"  # the time column of rows tracked from footage on the show clock


def csv_text(rows: Iterable[TrackPoint], time_column: str = "time_s") -> str:
    """``time_s,id,x,y,confidence`` lines of tracked rows (seconds, stage metres, 0..1), with the header;
    ``time_column`` :data:`SHOW_TIME_COLUMN` says the times are the show's (`rehearse compare` then needs no offset)."""
    lines = [f"{time_column},id,x,y,confidence"]
    lines += [f"{r.time:.4f},{r.id},{r.x:.4f},{r.y:.4f},{r.confidence:.3f}" for r in rows]
    return "\n".join(lines) + "\n"
