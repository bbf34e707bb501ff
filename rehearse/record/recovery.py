"""Takes a crash interrupted, put into the library the next time it opens.

A recording writes ``LIBRARY/recording/TAKE.take`` as it goes and imports the
take when it ends.  A log whose take is not in the catalogue was cut off (a
crash, a power cut, kill -9): :func:`recover_pending` imports every complete
frame of it, with the annotations given when recording started (kept in the
log's header).  :meth:`StepLibrary.open <rehearse.library.StepLibrary.open>`
calls it when the folder holds such logs.

A log still being written is not touched: the recorder holds an exclusive
``flock`` on it from the first frame until its take is in the library (the
kernel drops the lock of a process that dies), and recovery skips a log it
cannot lock.  A log that cannot be recovered (no whole measure in it, a damaged
header) gets a ``TAKE.take.unrecoverable`` note beside it with the reason, so
it is reported once, not at every open.
"""

from __future__ import annotations

import fcntl
import os
import sys
from pathlib import Path

from ..errors import RehearseError
from ..library.steps import RECORDING_DIR  # the library's folder for take logs


def hold(path: str | Path) -> int:
    """An exclusive lock on a take log (a file descriptor; close it to release); BlockingIOError if held."""
    fd = os.open(path, os.O_RDONLY)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        os.close(fd)
        raise BlockingIOError(f"{path} is being recorded") from None
    return fd


def pending_logs(root: str | Path, known: set[str]) -> list[Path]:
    """Take logs in ``root/recording`` whose take is not in ``known`` and has no unrecoverable note."""
    folder = Path(root) / RECORDING_DIR
    if not folder.is_dir():
        return []
    return [p for p in sorted(folder.glob("*.take"))
            if p.stem not in known and not p.with_name(p.name + ".unrecoverable").exists()]


def recover_pending(lib, report=None, failed=None) -> list[tuple[str, list]]:
    """Import into the open library ``lib`` every interrupted take in its recording folder; (name, clips) each.

    ``report(line)`` is told what happened (default: a line on stderr per take); ``failed(line)`` is told of a
    take that cannot be recovered (default: ``report``).
    """
    from ..library.annotations import parse_annotations
    from .recorder import recover_take, take_clock

    say = report or (lambda line: print(line, file=sys.stderr))
    fail = failed or say
    known = {r[0] for r in lib.conn.execute("SELECT name FROM takes")}
    done: list[tuple[str, list]] = []
    for log in pending_logs(lib.root, known):
        try:
            fd = hold(log)
        except (BlockingIOError, OSError):
            continue  # being recorded right now (or not readable): leave it to its recorder
        try:
            take = recover_take(log)
            if take.name in known:
                continue
            text = (take.header or {}).get("annotate") or ""
            annotations = parse_annotations(text) if text else None
            clips = lib.import_take(take.motion, take.tempo_map, take.take_start_s, annotations, name=take.name,
                                    clock=take_clock(take, recovered=True))
        except RehearseError as exc:
            log.with_name(log.name + ".unrecoverable").write_text(f"{exc}\n", encoding="utf-8")
            fail(f"{log}: not recoverable: {exc}")
            continue
        finally:
            os.close(fd)
        known.add(take.name)
        done.append((take.name, clips))
        cut = " (cut off by a crash)" if take.recovered else ""
        say(f"{take.name}: recovered {take.received} frames{cut}, {len(clips)} clip(s): "
            + ", ".join(c.id for c in clips))
    return done
