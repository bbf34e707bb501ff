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
header, impossible values such as -7 or 10^12 values a frame, or anything else
that makes reading it fail) gets a ``TAKE.take.unrecoverable`` note beside it
with the reason, so it is reported once, not at every open, and recovery goes
on with the other logs.  Memory is bounded by the log's real length: the
header is checked before any array is sized from it, and frames numbered far
outside the take's time are left out (:func:`~rehearse.record.recorder.take_from_log`).
Trouble of the library itself (full, read-only, locked), raw or as the
library's one-line error, is raised, not noted: the log is fine and is
recovered next time.
"""

from __future__ import annotations

import json
import os
import sqlite3
import sys
from pathlib import Path

from ..errors import RehearseError
from ..footage import FootageError, read_footage
from ..library.annotations import parse_annotations
from ..library.footage import import_video_take
from ..library.steps import RECORDING_DIR  # the library's folder for take logs
from ..music.timeline import TempoMap
from .camera import VIDEO_HEADER_SUFFIX, attach_take_footage, take_footage_folder, video_spans
from .recorder import recover_take, take_clock
from .take_log import hold


def pending_logs(root: str | Path, known: set[str]) -> list[Path]:
    """Take logs in ``root/recording`` whose take is not in ``known`` and has no unrecoverable note."""
    folder = Path(root) / RECORDING_DIR
    if not folder.is_dir():
        return []
    return [p for p in sorted(folder.glob("*.take"))
            if p.stem not in known and not p.with_name(p.name + ".unrecoverable").exists()]


def pending_video_takes(root: str | Path, known: set[str]) -> list[Path]:
    """Headers of video-only takes (``recording/TAKE.video.json``) whose take is not in ``known``, unnoted."""
    folder = Path(root) / RECORDING_DIR
    if not folder.is_dir():
        return []
    return [p for p in sorted(folder.glob("*.video.json"))
            if p.name[: -len(".video.json")] not in known and not p.with_name(p.name + ".unrecoverable").exists()]


def _note(log: Path, reason: str, fail) -> None:
    """Write ``LOG.unrecoverable`` (so the log is reported once, not at every open) and tell ``fail``."""
    try:
        log.with_name(log.name + ".unrecoverable").write_text(f"{reason}\n", encoding="utf-8")
    except OSError as exc:  # a read-only folder: still say it, and go on with the other logs
        reason += f" (the note could not be written: {exc.strerror})"
    fail(f"{log}: not recoverable: {reason}")


def recover_pending(lib, report=None, failed=None) -> list[tuple[str, list]]:
    """Import into the open library ``lib`` every interrupted take in its recording folder; (name, clips) each.

    ``report(line)`` is told what happened (default: a line on stderr per take); ``failed(line)`` is told of a
    take that cannot be recovered (default: ``report``).
    """
    say = report or (lambda line: print(line, file=sys.stderr))
    fail = failed or say
    known = {r[0] for r in lib.conn.execute("SELECT name FROM takes")}
    done: list[tuple[str, list]] = []
    for log in pending_logs(lib.root, known):
        try:
            fd = hold(log)
        except (BlockingIOError, OSError):
            continue  # being recorded right now (or not readable): leave it to its recorder
        importing = False
        try:
            take = recover_take(log)
            if take.name in known:
                continue
            text = (take.header or {}).get("annotate") or ""
            annotations = parse_annotations(text) if text else None
            importing = True
            clips = lib.import_take(take.motion, take.tempo_map, take.take_start_s, annotations, name=take.name,
                                    clock=take_clock(take, recovered=True))
        except (sqlite3.Error, OSError):
            raise  # the library's own trouble (full, read-only, locked): the log is fine, keep it for next time
        except RehearseError as exc:
            if importing and isinstance(exc.__context__, sqlite3.Error | OSError):
                raise  # the library's trouble as its one line (a full disk): not the log's, so no note on it
            _note(log, str(exc), fail)
            continue
        except Exception as exc:  # noqa: BLE001 -- whatever a damaged log makes the reader raise: this log only
            _note(log, f"the take log cannot be read ({type(exc).__name__}: {exc})", fail)
            continue
        finally:
            os.close(fd)
        known.add(take.name)
        done.append((take.name, clips))
        cut = " (cut off by a crash)" if take.recovered else ""
        say(f"{take.name}: recovered {take.received} frames{cut}, {len(clips)} clip(s): "
            + ", ".join(c.id for c in clips))
    done.extend(_recover_video_takes(lib, Path(lib.root) / RECORDING_DIR, known, say, fail))
    _recover_footage(lib, known, say, fail)
    return done


def _recover_footage(lib, known: set[str], say, fail) -> None:
    """Cut the camera footage of recorded takes (TAKE.footage beside TAKE.take) to those of their clips that
    lack it: a take just recovered, or one whose import a crash cut off before its video was cut."""
    folder = Path(lib.root) / RECORDING_DIR
    filmed = [log for log in sorted(folder.glob("*.take"))
              if log.stem in known and (take_footage_folder(log) / "footage.json").is_file()]
    if not filmed:
        return
    lacking = {c.take for c in lib.clips() if lib.footage(c.id) is None}
    for log in filmed:
        if log.stem not in lacking:
            continue
        try:
            fd = hold(log)
        except (BlockingIOError, OSError):
            continue  # its recorder is still at work: it cuts the video itself
        try:
            made = attach_take_footage(lib, log.stem, take_footage_folder(log))
        except FootageError as exc:
            fail(f"{log.stem}: the camera footage cannot be recovered: {exc}")
            continue
        finally:
            os.close(fd)
        say(f"{log.stem}: camera footage for {len(made)} clip(s), {sum(m.frames for m in made)} frames")


def _recover_video_takes(lib, folder: Path, known: set[str], say, fail) -> list[tuple[str, list]]:
    """Catalogue the video-only takes a crash cut off (``TAKE.video.json`` beside ``TAKE.footage``, the take not in
    the library): their whole measures filmed, up to the last closed segment; (name, video clips) each."""
    done: list[tuple[str, list]] = []
    for header in pending_video_takes(lib.root, known):
        take = header.name[: -len(VIDEO_HEADER_SUFFIX)]
        try:
            fd = hold(header)
        except (BlockingIOError, OSError):
            continue  # being recorded right now
        try:
            doc = json.loads(header.read_text(encoding="utf-8"))
            tempo_map = TempoMap.from_json(doc["tempo_map"])
            footage = read_footage(folder / f"{take}.footage")
            last = float(footage.times_s[-1]) + 1.0 / footage.fps if len(footage) else -1e9
            spans, fields = video_spans(tempo_map, int(doc["measures"]), str(doc.get("annotate") or ""), last)
            if not spans:
                _note(header, "no whole measure was filmed before the take was cut off", fail)
                continue
            clips = import_video_take(lib, footage, tempo_map, take, spans, fields)
            footage.close()
        except (sqlite3.Error, OSError):
            raise  # the library's own trouble: the footage is fine, recovered next time
        except (FootageError, KeyError, TypeError, ValueError, RehearseError) as exc:
            _note(header, f"the video-only take cannot be read ({exc})", fail)
            continue
        finally:
            os.close(fd)
        known.add(take)
        done.append((take, clips))
        say(f"{take}: recovered a video-only take (cut off by a crash), {len(clips)} video clip(s): "
            + ", ".join(c.id for c in clips))
    return done
