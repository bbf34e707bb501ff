"""A clip's reference video: the take's footage cut to the clip's measures, kept beside its BVH.

``clips/<clip>.footage/`` is a footage folder (:mod:`rehearse.footage`) whose times are
on the clip's clock: 0 s is the clip's first motion frame, so frame ``k`` of the BVH and
the video frame shown at ``k * frame_time`` are one moment.  Its segments are the take's that
hold the clip's frames, hard-linked (:func:`rehearse.footage.link_footage`): cutting a take's
video into clips codes no frame again, so it is instant and lossless.  The catalogue's
``clip_footage`` table (made on demand, so older libraries gain it) names the folder and
its frames and seconds; removing a clip removes its footage.
"""

from __future__ import annotations

import datetime as _dt
import json
import shutil
from dataclasses import dataclass
from pathlib import Path

from ..files import write_atomic
from ..footage import Footage, FootageError, link_footage, read_footage
from .annotations import check_foot
from .folder import LibraryError, clip_path, meter_text, safe_name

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
    is subtracted from their times; default ``start_s``).  Linked into a scratch folder and
    renamed into place, so a crash leaves the old footage or the new one.
    """
    clip = lib.clip(clip_id)
    rel = footage_rel(clip.id)
    target = clip_path(lib.root, rel)
    scratch = target.with_name(f".{target.name}.new")
    shutil.rmtree(scratch, ignore_errors=True)
    end_s = start_s + clip.frames * clip.frame_time
    cut = link_footage(footage, start_s, end_s, scratch, shift_s=start_s if shift_s is None else shift_s,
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
    """The footage of ``clip_id``: as catalogued, or (a catalogue rebuilt by `library repair`, which knows none)
    found beside the clip and read; None when it has none."""
    folder = clip_path(lib.root, footage_rel(clip_id))  # only the clip's own folder name is trusted
    if not (folder.is_dir() and not folder.is_symlink()):
        return None
    row = None
    if lib.conn.execute("SELECT 1 FROM sqlite_master WHERE name='clip_footage'").fetchone():
        row = lib.conn.execute("SELECT frames, seconds FROM clip_footage WHERE clip_id=?", (clip_id,)).fetchone()
    if row is not None:
        return ClipFootage(clip_id, folder, int(row[0]), float(row[1]))
    if not (folder / "footage.json").is_file():
        return None
    try:
        with read_footage(folder) as footage:
            return ClipFootage(clip_id, folder, len(footage), footage.duration_s)
    except FootageError:
        return None  # half made (a crash before it was catalogued): not the clip's


def remove_clip_footage(root: Path, clip_id: str) -> None:
    """Delete the footage folder of ``clip_id`` (a symlink there: the link, never its target)."""
    target = clip_path(Path(root), footage_rel(clip_id))
    if target.is_symlink() or target.is_file():
        target.unlink()
    elif target.is_dir():
        shutil.rmtree(target)


# -- video-only takes -----------------------------------------------------------------------------

VIDEO_CLIPS_TABLE = """CREATE TABLE IF NOT EXISTS video_clips (
    id TEXT PRIMARY KEY, take TEXT NOT NULL, first_measure INTEGER NOT NULL, last_measure INTEGER NOT NULL,
    start_s REAL NOT NULL, seconds REAL NOT NULL, frames INTEGER NOT NULL, folder TEXT NOT NULL,
    step TEXT, style TEXT, foot TEXT CHECK (foot IN ('L', 'R') OR foot IS NULL), start_pose TEXT, end_pose TEXT,
    meter TEXT)"""
ANNOTATION_FIELDS = ("step", "style", "foot", "start_pose", "end_pose")


@dataclass(frozen=True)
class VideoClip:
    """Whole measures of a video-only take (a camera and no suit): annotated like a clip, never synthesized.

    ``start_s``: its first measure on the song's clock (s); ``folder``: its footage, times on the clip's clock.
    """

    id: str
    take: str
    first_measure: int
    last_measure: int
    start_s: float
    seconds: float
    frames: int
    folder: Path
    step: str | None = None
    style: str | None = None
    foot: str | None = None
    start_pose: str | None = None
    end_pose: str | None = None
    meter: str | None = None
    synthesizable = False  # no motion: synthesis and the record list never take it as a step's motion
    locomotion = ()  # none measured: there is no motion

    @property
    def measure_count(self) -> int:
        """How many measures the clip spans."""
        return self.last_measure - self.first_measure + 1

    def read(self) -> Footage:
        """Its footage, times on the clip's clock (s)."""
        return read_footage(self.folder)

    def to_json(self) -> dict:
        """Plain data for ``--json``: the clip, ``"video_only": true`` and ``"synthesizable": false``."""
        return {"id": self.id, "take": self.take, "first_measure": self.first_measure,
                "last_measure": self.last_measure, "measures": self.measure_count, "start_s": self.start_s,
                "step": self.step, "style": self.style, "foot": self.foot, "start_pose": self.start_pose,
                "end_pose": self.end_pose, "meter": self.meter, "video_only": True, "synthesizable": False,
                "footage": {"folder": str(self.folder), "frames": self.frames, "seconds": self.seconds}}


VIDEO_SIDECAR = "video-clip.json"  # in the clip's footage folder: its catalogue entry, for `library repair`
VIDEO_SIDECAR_FORMAT = "rehearse video clip 1"
_VIDEO_COLUMNS = ("id", "take", "first_measure", "last_measure", "start_s", "seconds", "frames", "folder",
                  "step", "style", "foot", "start_pose", "end_pose", "meter")


def _write_video_sidecar(clip: VideoClip, take: dict) -> None:
    """The clip's catalogue entry and its take's, beside its footage, so a lost catalogue loses neither."""
    entry = {k: getattr(clip, k) for k in _VIDEO_COLUMNS if k != "folder"}
    doc = {"format": VIDEO_SIDECAR_FORMAT, "clip": entry, "take": take}
    write_atomic(clip.folder / VIDEO_SIDECAR, (json.dumps(doc, indent=1) + "\n").encode("utf-8"))


def read_video_sidecar(folder: Path) -> dict | None:
    """The sidecar of the video-only clip whose footage is ``folder``, or None (none, or not one we wrote)."""
    try:
        doc = json.loads((folder / VIDEO_SIDECAR).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    ok = (isinstance(doc, dict) and doc.get("format") == VIDEO_SIDECAR_FORMAT and isinstance(doc.get("clip"), dict)
          and isinstance(doc.get("take"), dict))
    return doc if ok else None


def _take_row(lib, take: str) -> dict:
    row = lib.conn.execute("SELECT source, frame_time, frames, start_s, clock, imported_at FROM takes WHERE name=?",
                           (take,)).fetchone()
    return {} if row is None else {"name": take, "source": row[0], "frame_time": row[1], "frames": row[2],
                                   "start_s": row[3], "clock": row[4], "imported_at": row[5]}


def restore_video_clips(lib, docs: list[dict]) -> int:
    """Catalogue again the video-only clips of ``docs`` (their sidecars) in ``lib``, a library rebuilt by
    `library repair`; their takes too.  The number restored."""
    n = 0
    with lib.conn:
        lib.conn.execute(VIDEO_CLIPS_TABLE)
        for doc in docs:
            c, t = doc["clip"], doc["take"]
            if not lib.conn.execute("SELECT 1 FROM takes WHERE name=?", (c["take"],)).fetchone():
                lib.conn.execute(
                    "INSERT INTO takes (name, source, sha256, frame_time, frames, start_s, clock, imported_at) "
                    "VALUES (?, ?, ?, ?, ?, ?, ?, ?)",
                    (c["take"], str(t.get("source") or "(rebuilt by library repair)"), "",
                     float(t.get("frame_time") or 0.0), int(t.get("frames") or 0), float(t.get("start_s") or 0.0),
                     str(t.get("clock") or '{"video_only": true}'), str(t.get("imported_at") or "")))
            lib.conn.execute(f"INSERT OR REPLACE INTO video_clips VALUES ({', '.join('?' * len(_VIDEO_COLUMNS))})",
                             tuple(footage_rel(c["id"]) if k == "folder" else c.get(k) for k in _VIDEO_COLUMNS))
            n += 1
    return n


def _has_video_clips(lib) -> bool:
    return lib.conn.execute("SELECT 1 FROM sqlite_master WHERE name='video_clips'").fetchone() is not None


def _video_clip(lib, row) -> VideoClip:
    folder = clip_path(lib.root, footage_rel(str(row["id"])))
    return VideoClip(row["id"], row["take"], int(row["first_measure"]), int(row["last_measure"]),
                     float(row["start_s"]), float(row["seconds"]), int(row["frames"]), folder, row["step"],
                     row["style"], row["foot"], row["start_pose"], row["end_pose"], row["meter"])


def video_clips(lib, step: str | None = None) -> list[VideoClip]:
    """The video-only clips of the open library ``lib`` (of one ``step`` if given), by take and measure."""
    if not _has_video_clips(lib):
        return []
    sql = "SELECT * FROM video_clips"
    args: tuple[str, ...] = ()
    if step is not None:
        sql, args = sql + " WHERE step = ?", (step,)
    return [_video_clip(lib, r) for r in lib.conn.execute(sql + " ORDER BY take, first_measure", args)]


def video_clip(lib, clip_id: str) -> VideoClip | None:
    """The video-only clip ``clip_id`` of ``lib``, None when there is none of that id."""
    if not _has_video_clips(lib):
        return None
    row = lib.conn.execute("SELECT * FROM video_clips WHERE id = ?", (clip_id,)).fetchone()
    return None if row is None else _video_clip(lib, row)


def import_video_take(lib, footage: Footage, tempo_map, name: str, spans: list[tuple[int, int]],
                      annotations: list[dict] | None = None) -> list[VideoClip]:
    """Catalogue a video-only take: ``footage`` (times on the song's clock) cut into ``spans`` of measures
    ((first, last), 1-based), each annotated with its ``annotations`` fields (step, style, ...).

    The take is in the takes table like any other (``clock`` says ``video_only``), so it is named, shown
    and recovered like one; its clips are in ``video_clips``, never among the motion clips.
    """
    take = safe_name(name)
    if lib.conn.execute("SELECT 1 FROM takes WHERE name=?", (take,)).fetchone():
        raise LibraryError(f"a take named {take!r} is already in {lib.root}; pass another name")
    fields = annotations or [{} for _ in spans]
    made: list[tuple[VideoClip, Path, Path]] = []
    try:
        for (first, last), f in zip(spans, fields, strict=True):
            made.append(_cut_video_clip(lib, footage, tempo_map, take, first, last, f))
        for _, scratch, target in made:
            if target.exists():
                shutil.rmtree(target)
            scratch.rename(target)
        _catalogue_video_take(lib, footage, take, [c for c, _, _ in made])
        take_row = _take_row(lib, take)
        for c, _, _ in made:
            _write_video_sidecar(c, take_row)
    except BaseException:
        for _, scratch, target in made:  # nothing half-made stays: the catalogue names none of it
            shutil.rmtree(scratch, ignore_errors=True)
            if not video_clip(lib, target.name[: -len(".footage")]):
                shutil.rmtree(target, ignore_errors=True)
        raise
    return [c for c, _, _ in made]


def _cut_video_clip(lib, footage: Footage, tempo_map, take: str, first: int, last: int,
                    f: dict) -> tuple[VideoClip, Path, Path]:
    """Measures ``first``-``last`` of ``footage`` linked into a scratch folder beside the clip's footage folder:
    (the clip, annotated with ``f``; the scratch folder; the folder it becomes)."""
    span = f"m{first:03d}" + (f"-{last:03d}" if last != first else "")
    clip_id = f"{take}.{span}"
    start = float(tempo_map.measure_start_s(first))
    end = float(tempo_map.measure_start_s(last + 1))
    target = clip_path(lib.root, footage_rel(clip_id))
    scratch = target.with_name(f".{target.name}.new")
    shutil.rmtree(scratch, ignore_errors=True)
    cut = link_footage(footage, start, end, scratch, shift_s=start, clock="clip")
    cut.close()
    clip = VideoClip(clip_id, take, first, last, start, end - start, len(cut), target,
                     f.get("step") or None, f.get("style") or None, check_foot(f.get("foot") or None),
                     f.get("start_pose") or None, f.get("end_pose") or None,
                     meter_text(tempo_map.meter_at_measure(first)))
    return clip, scratch, target


def _catalogue_video_take(lib, footage: Footage, take: str, clips: list[VideoClip]) -> None:
    """One transaction: the video-only take ``take`` in the takes table, its ``clips`` in video_clips."""
    first_s = float(footage.times_s[0]) if len(footage) else 0.0
    with lib.conn:
        lib.conn.execute(VIDEO_CLIPS_TABLE)
        lib.conn.execute(
            "INSERT INTO takes (name, source, sha256, frame_time, frames, start_s, clock, imported_at) "
            "VALUES (?, ?, ?, ?, ?, ?, ?, ?)",
            (take, str(footage.folder), "", 1.0 / footage.fps, len(footage), first_s,
             json.dumps({"video_only": True, "recorded": True, "clock": footage.clock,
                         "latency_s": footage.latency_s}),
             _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds")))
        for c in clips:
            lib.conn.execute("INSERT INTO video_clips VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
                             (c.id, c.take, c.first_measure, c.last_measure, c.start_s, c.seconds, c.frames,
                              footage_rel(c.id), c.step, c.style, c.foot, c.start_pose, c.end_pose, c.meter))


def annotate_video_clip(lib, clip_id: str, **fields: str | None) -> VideoClip:
    """Set annotation fields (step, style, foot, start_pose, end_pose) of a video-only clip; None leaves one."""
    changes: dict[str, str | None] = {k: v for k, v in fields.items() if v is not None and k in ANNOTATION_FIELDS}
    if "foot" in changes:
        changes["foot"] = check_foot(changes["foot"])
    if changes:
        with lib.conn:
            lib.conn.execute(f"UPDATE video_clips SET {', '.join(f'{k} = ?' for k in changes)} WHERE id = ?",
                             (*changes.values(), clip_id))
    clip = video_clip(lib, clip_id)
    assert clip is not None
    if changes:
        _write_video_sidecar(clip, _take_row(lib, clip.take))
    return clip


def remove_video_clip(lib, clip_id: str) -> None:
    """Remove a video-only clip from the catalogue and delete its footage."""
    with lib.conn:
        lib.conn.execute("DELETE FROM video_clips WHERE id = ?", (clip_id,))
    remove_clip_footage(lib.root, clip_id)


__all__ = ["ClipFootage", "FootageError", "VideoClip", "add_clip_footage", "annotate_video_clip", "clip_footage",
           "footage_rel", "import_video_take", "read_video_sidecar", "remove_clip_footage", "remove_video_clip",
           "restore_video_clips", "video_clip", "video_clips"]
