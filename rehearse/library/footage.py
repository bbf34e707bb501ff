"""A clip's reference video: the take's footage cut to the clip's measures, kept beside its BVH.

``clips/<clip>.footage/`` is a footage folder (:mod:`rehearse.footage`) whose times are
on the clip's clock: 0 s is the clip's first motion frame, so frame ``k`` of the BVH and
the video frame shown at ``k * frame_time`` are one moment.  The catalogue's
``clip_footage`` table (made on demand, so older libraries gain it) names the folder and
its frames and seconds; removing a clip removes its footage.
"""

from __future__ import annotations

import shutil
from dataclasses import dataclass
from pathlib import Path

from ..footage import Footage, FootageError, cut_footage, read_footage
from .folder import clip_path

FOOTAGE_TABLE = """CREATE TABLE IF NOT EXISTS clip_footage (
    clip_id TEXT PRIMARY KEY REFERENCES clips(id) ON DELETE CASCADE, folder TEXT NOT NULL,
    frames INTEGER NOT NULL, seconds REAL NOT NULL)"""


@dataclass(frozen=True)
class ClipFootage:
    """A clip's footage: ``folder`` (in the library), ``frames`` and ``seconds`` of video."""

    clip: str
    folder: Path
    frames: int
    seconds: float

    def read(self) -> Footage:
        """The footage itself, times on the clip's clock (s)."""
        return read_footage(self.folder)

    def to_json(self) -> dict:
        """Plain data for ``--json``."""
        return {"folder": str(self.folder), "frames": self.frames, "seconds": self.seconds}


def footage_rel(clip_id: str) -> str:
    """The catalogue path of a clip's footage folder: ``clips/<clip>.footage``."""
    return f"clips/{clip_id}.footage"


def add_clip_footage(lib, clip_id: str, footage: Footage, start_s: float, shift_s: float | None = None) -> ClipFootage:
    """Cut ``footage`` to clip ``clip_id`` of the open library ``lib`` and catalogue it.

    ``start_s`` is the clip's first frame on the footage's clock (s); the clip's frames
    from there (``frames * frame_time`` seconds) are kept, on the clip's clock (``shift_s``
    is subtracted from their times; default ``start_s``).  Written to a scratch folder and
    renamed into place, so a crash leaves the old footage or the new one.
    """
    clip = lib.clip(clip_id)
    rel = footage_rel(clip.id)
    target = clip_path(lib.root, rel)
    scratch = target.with_name(f".{target.name}.new")
    shutil.rmtree(scratch, ignore_errors=True)
    end_s = start_s + clip.frames * clip.frame_time
    cut = cut_footage(footage, start_s, end_s, scratch, shift_s=start_s if shift_s is None else shift_s,
                      clock="clip")
    cut.close()
    if target.is_symlink() or target.is_file():
        target.unlink()
    elif target.exists():
        shutil.rmtree(target)
    scratch.rename(target)
    seconds = cut.duration_s
    with lib.conn:
        lib.conn.execute(FOOTAGE_TABLE)
        lib.conn.execute("INSERT OR REPLACE INTO clip_footage VALUES (?, ?, ?, ?)",
                         (clip.id, rel, len(cut), seconds))
    return ClipFootage(clip.id, target, len(cut), seconds)


def clip_footage(lib, clip_id: str) -> ClipFootage | None:
    """The footage catalogued for ``clip_id`` (None when it has none, or its folder is gone)."""
    if not lib.conn.execute("SELECT 1 FROM sqlite_master WHERE name='clip_footage'").fetchone():
        return None
    row = lib.conn.execute("SELECT folder, frames, seconds FROM clip_footage WHERE clip_id=?", (clip_id,)).fetchone()
    if row is None or str(row[0]) != footage_rel(clip_id):  # only the clip's own folder name is trusted
        return None
    folder = clip_path(lib.root, str(row[0]))
    if not (folder.is_dir() and not folder.is_symlink()):
        return None
    return ClipFootage(clip_id, folder, int(row[1]), float(row[2]))


def remove_clip_footage(root: Path, clip_id: str) -> None:
    """Delete the footage folder of ``clip_id`` (a symlink there: the link, never its target)."""
    target = clip_path(Path(root), footage_rel(clip_id))
    if target.is_symlink() or target.is_file():
        target.unlink()
    elif target.is_dir():
        shutil.rmtree(target)


__all__ = ["ClipFootage", "FootageError", "add_clip_footage", "clip_footage", "footage_rel", "remove_clip_footage"]
