"""The library folder as untrusted ground: catalogue paths kept inside it, files replaced whole, SQLite errors named.

The catalogue (``catalogue.sqlite``) is data anyone with write access to the
folder may have edited, and the ``clips`` folder may hold what someone planted.
So a path read from the catalogue is used only if it is ``clips/<name>.bvh``
(relative, one plain file name, no ``..``) and resolves inside the library's
``clips`` folder; a clip file is written to a temporary file in ``clips`` and
renamed over its name, so a symlink planted there is replaced, never written
through, and a crash leaves the old file or the new one, never half of one.
SQLite's errors (read-only folder, full disk, locked or damaged catalogue) become
one :class:`LibraryError` line naming the folder.  What is wrong with a catalogue
(:func:`catalogue_problem`) is told here too, below the library that refuses to open it
and the repair that rebuilds it.
"""

from __future__ import annotations

import datetime as _dt
import os
import re
import sqlite3
from pathlib import Path, PurePosixPath
from typing import TYPE_CHECKING

from ..errors import RehearseError
from ..files import OutputError, os_error_line, write_atomic

if TYPE_CHECKING:
    from ..music.timeline import Meter

CLIPS_DIR = "clips"
CATALOGUE = "catalogue.sqlite"
# where the recorder keeps the log of a take in progress (rehearse.record.recovery)
RECORDING_DIR = "recording"
# a clip file's name: what `_safe_name` makes of a take name, a measure span, .bvh (or .json beside it)
_CLIP_NAME = re.compile(r"[A-Za-z0-9_-][A-Za-z0-9_.-]*")


class LibraryError(RehearseError, ValueError):
    """A library request that cannot be met (not a library, other skeleton, unknown clip...)."""


class UnsafePathError(LibraryError):
    """A catalogue path that points outside the library's clips folder (the message says which and why)."""


def clip_path(root: Path, rel: str) -> Path:
    """The file of catalogue path ``rel`` (as stored: ``clips/<name>.bvh``) in the library ``root``.

    UnsafePathError unless ``rel`` is relative, is ``clips/`` plus one plain file name
    (no ``..``, no further folders) and ``root/clips`` is a real folder inside ``root``
    (not a symlink).  The file itself may be a symlink: callers that read use
    :func:`readable_clip`, callers that delete unlink the link, never its target.
    """
    text = str(rel)
    pure = PurePosixPath(text.replace("\\", "/"))
    if pure.is_absolute() or re.match(r"^[A-Za-z]:", text):
        raise UnsafePathError(f"{text!r} is an absolute path")
    if ".." in pure.parts:
        raise UnsafePathError(f"{text!r} climbs out with '..'")
    if len(pure.parts) != 2 or pure.parts[0] != CLIPS_DIR or not _CLIP_NAME.fullmatch(pure.parts[1]):
        raise UnsafePathError(f"{text!r} is not {CLIPS_DIR}/<name>")
    folder = clips_folder(root)
    return folder / pure.parts[1]


def clips_folder(root: Path) -> Path:
    """``root/clips``, checked to be a real folder (not a symlink to elsewhere); UnsafePathError if it is not."""
    folder = root / CLIPS_DIR
    if folder.is_symlink():
        raise UnsafePathError(f"{folder} is a symlink (to {os.readlink(folder)}); clips must live in the library")
    if folder.exists() and not folder.is_dir():
        raise UnsafePathError(f"{folder} is not a folder")
    return folder


def readable_clip(root: Path, rel: str) -> Path:
    """:func:`clip_path`, also required to resolve (symlinks followed) inside ``root/clips``: what is read."""
    path = clip_path(root, rel)
    real = path.resolve()
    if real.parent != clips_folder(root).resolve():
        raise UnsafePathError(f"{rel!r} is a symlink to {real}, outside {root / CLIPS_DIR}")
    return path


def write_clip_file(root: Path, rel: str, data: bytes) -> Path:
    """Write ``data`` as catalogue path ``rel``: a temporary file in ``clips`` renamed over the name.

    A symlink (or anything) already at the name is replaced, not written through.
    """
    path = clip_path(root, rel)
    if path.is_symlink() or (path.exists() and not path.is_file()):
        # write_atomic keeps an existing file's mode, which for a symlink means stat()ing its target: drop it first
        if path.is_dir() and not path.is_symlink():
            raise UnsafePathError(f"{path} is a folder")
        path.unlink()
    write_atomic(path, data)
    return path


def delete_clip_file(root: Path, rel: str) -> Path | None:
    """Delete the file of catalogue path ``rel`` (a symlink there: the link, not its target); the path deleted."""
    path = clip_path(root, rel)
    if path.is_symlink() or path.is_file():
        path.unlink()
        return path
    return None


def catalogue_symlink(root: Path, catalogue: str) -> str | None:
    """Why ``root``'s catalogue cannot be trusted if it, or one of SQLite's files beside it (-wal, -shm,
    -journal), is a symlink (SQLite would read or write the file it points to); None if none is."""
    for name in (catalogue, catalogue + "-wal", catalogue + "-shm", catalogue + "-journal"):
        path = root / name
        if path.is_symlink():
            return (f"{path} is a symlink (to {os.readlink(path)}); a library keeps its catalogue in its own "
                    f"folder: put the file itself there")
    return None


def sqlite_message(root: Path, exc: sqlite3.Error) -> str:
    """One line naming the library folder and what to do, for an SQLite error on its catalogue."""
    text = str(exc).lower()
    if "readonly" in text or "read-only" in text:
        return (f"{root}: the catalogue cannot be written (read-only folder or file?); check the permissions of "
                f"{root} and its catalogue.sqlite")
    if "locked" in text or "busy" in text:
        return (f"{root}: the catalogue is locked by another program (an import, a recording?); try again when it "
                f"has finished")
    if "full" in text or ("disk i/o" in text and _no_space_left(root)):  # a full disk fails SQLite's -shm as I/O
        return f"{root}: the disk is full; free some space and try again (nothing was changed)"
    if "unable to open" in text or "disk i/o" in text:
        return (f"{root}: cannot open the catalogue ({exc}); check that {root} can be read and written "
                f"(permissions, a read-only disk)")
    if "not a database" in text or "malformed" in text:
        return f"{root}: the catalogue is damaged ({exc}); `rehearse library repair {root}` rebuilds it"
    return f"{root}: catalogue error: {exc}"


def _no_space_left(root: Path) -> bool:
    """Whether the file system holding ``root`` has no block left for this user."""
    try:
        return os.statvfs(root).f_bavail == 0
    except OSError:
        return False


def os_message(root: Path, exc: OSError) -> str:
    """One line naming the file and the library folder, for an OSError while writing the library."""
    if isinstance(exc, OutputError):  # already names the file and why; "nothing was written" -> what it means here
        return f"{str(exc).removesuffix('; nothing was written')} (library {root}); nothing was added"
    if exc.filename:
        return f"{os_error_line(exc)} (library {root}); nothing was added"
    return f"{root}: cannot write the library: {os_error_line(exc)}; nothing was added"


def meter_text(meter: Meter) -> str:
    """A :class:`~rehearse.music.timeline.Meter` as a clip stores it: "4/4 2+2" (numerator/denominator and the
    beats per pulse), so a 7/8 in 2+2+3 and one in 3+2+2 are told apart."""
    return f"{meter.text} {'+'.join(str(g) for g in meter.grouping)}"


def safe_name(text: str) -> str:
    """``text`` (a take's name) as a file name: runs of other characters than letters, digits, ``_.-`` become ``_``."""
    name = re.sub(r"[^A-Za-z0-9_.-]+", "_", text).strip("._")
    return name or "take"


# -- the catalogue's health -------------------------------------------------------------------------------------


def catalogue_problem(root: Path) -> str | None:
    """What is wrong with ``root``'s catalogue ("is empty (0 bytes)", ...), or None if it looks sound.

    Opens the catalogue read-only (never changes it); a catalogue that cannot be opened
    at all (permissions) counts as sound here: the error comes when it is used.
    """
    path = Path(root) / CATALOGUE
    try:
        if path.stat().st_size == 0:
            return "is empty (0 bytes)"
    except OSError:
        return None
    try:
        conn = sqlite3.connect(f"{path.resolve().as_uri()}?mode=ro", uri=True)
    except sqlite3.Error:
        return None
    try:
        if conn.execute("SELECT 1 FROM sqlite_master WHERE type='table' AND name='meta'").fetchone() is None:
            return "has none of the library's tables"
        version = conn.execute("SELECT value FROM meta WHERE key='schema_version'").fetchone()
        if version is None or not str(version[0]).isdigit():
            return f"has no schema version ({version and version[0]!r})"
    except sqlite3.DatabaseError as exc:
        if "not a database" in str(exc):
            return "is not an SQLite database"
        return None
    finally:
        conn.close()
    return None


def clip_files(root: Path) -> list[Path]:
    """The clip files (``clips/*.bvh``, plain files) in ``root``."""
    folder = Path(root) / CLIPS_DIR
    if folder.is_symlink() or not folder.is_dir():
        return []
    return sorted(p for p in folder.glob("*.bvh") if p.is_file() and not p.is_symlink())


def damaged_message(root: Path, problem: str) -> str:
    """The one line a command prints for a damaged catalogue: what, and the repair."""
    n = len(clip_files(root))
    return (f"{root}: the catalogue {CATALOGUE} {problem} (a full disk or an interrupted copy?); "
            f"`rehearse library repair {root}` rebuilds it from the {n} clip file(s)")


def set_aside(root: Path) -> Path:
    """Rename the catalogue (and its -wal/-shm files) to ``catalogue.sqlite.damaged-<UTC time>``; the new name."""
    stamp = _dt.datetime.now(_dt.UTC).strftime("%Y%m%dT%H%M%S")
    kept = Path(root) / f"{CATALOGUE}.damaged-{stamp}"
    n = 1
    while kept.exists():
        n += 1
        kept = Path(root) / f"{CATALOGUE}.damaged-{stamp}-{n}"
    for suffix in ("-wal", "-shm"):
        side = Path(root) / (CATALOGUE + suffix)
        if side.exists():
            side.rename(kept.with_name(kept.name + suffix))
    (Path(root) / CATALOGUE).rename(kept)
    return kept
