"""A damaged catalogue found and rebuilt from the clip files (`rehearse library repair`).

A full disk during a write, a copy cut short or a stray tool can leave
``catalogue.sqlite`` empty (0 bytes), not an SQLite database, or without the
library's tables.  The clips survive it: each ``clips/<clip>.bvh`` has a sidecar
``clips/<clip>.json`` with its catalogue entry, its take's provenance and the
library's units (written on import and on every annotation), so
:func:`repair_library` puts the damaged file aside (``catalogue.sqlite.damaged-<UTC
time>``) and makes a new catalogue holding every clip, annotations included.  A
clip without a sidecar (a library older than sidecars) comes back from its BVH
and its name (take, measures): its annotation is lost and its measure boundaries
are spread evenly over its frames; the report says how many.

On a sound catalogue, repair drops entries whose file is gone or lies outside
the clips folder (never touching such a file) and names the clip files the
catalogue does not know (an import killed before it committed leaves them).
"""

from __future__ import annotations

import datetime as _dt
import json
import re
import sqlite3
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import RehearseError
from ..motion.bvh import read_bvh
from ..motion.kinematics import metres_per_unit, skeleton_height, up_axis
from ..motion.skeleton import Motion
from .folder import (
    CLIPS_DIR,
    UnsafePathError,
    catalogue_problem,
    clip_files,
    clip_path,
    clips_folder,
    readable_clip,
    set_aside,
)
from .footage import footage_rel, read_video_sidecar, remove_video_clip, restore_video_clips, video_clips
from .locomotion import measure_locomotion
from .steps import CATALOGUE, SIDECAR_FORMAT, Clip, LibraryError, StepLibrary, _sidecar

# a clip file's name as import makes it: <take>.m<first>[-<last>].bvh
_CLIP_ID = re.compile(r"^(?P<take>.+)\.m(?P<first>\d{3,})(?:-(?P<last>\d{3,}))?$")


@dataclass
class RepairReport:
    """What :func:`repair_library` found and did."""

    root: Path
    problem: str | None  # the catalogue's damage (None: it was sound)
    kept_as: Path | None = None  # where the damaged catalogue went
    clips: int = 0  # clips in the catalogue afterwards
    from_sidecars: int = 0  # clips restored with their annotation and provenance
    from_bvh_only: int = 0  # clips restored from the BVH and its name alone
    skipped: list[str] = field(default_factory=list)  # clip files left out, with why
    dropped: list[str] = field(default_factory=list)  # catalogue entries dropped (file gone or outside)
    unknown_files: list[str] = field(default_factory=list)  # clip files a sound catalogue does not list
    video_clips: int = 0  # video-only clips in the catalogue afterwards (restored from their sidecars)

    def lines(self) -> list[str]:
        """The report, a line per fact."""
        out = []
        if self.problem is None:
            out.append(f"{self.root}: the catalogue is sound ({self.clips} clip(s)"
                       + (f", {self.video_clips} video-only" if self.video_clips else "") + ")")
        else:
            out.append(f"{self.root}: the catalogue {self.problem}; rebuilt it from the clip files: {self.clips} "
                       f"clip(s), {self.from_sidecars} with annotation and provenance, {self.from_bvh_only} from "
                       f"the BVH alone (annotation lost, measures spread evenly)"
                       + (f"; {self.video_clips} video-only clip(s) with their annotation" if self.video_clips else ""))
            if self.kept_as is not None:
                out.append(f"  the damaged catalogue is kept as {self.kept_as.name}")
        out += [f"  dropped {d}" for d in self.dropped]
        out += [f"  left out {s}" for s in self.skipped]
        if self.unknown_files:
            out.append(f"  {len(self.unknown_files)} clip file(s) not in the catalogue (an import cut off before "
                       f"it finished?): {', '.join(self.unknown_files)}")
        return out

    def to_json(self) -> dict:
        """Plain data for ``--json``."""
        return {"folder": str(self.root), "problem": self.problem, "kept_as": self.kept_as and str(self.kept_as),
                "clips": self.clips, "from_sidecars": self.from_sidecars, "from_bvh_only": self.from_bvh_only,
                "skipped": self.skipped, "dropped": self.dropped, "unknown_files": self.unknown_files,
                "video_clips": self.video_clips}


def repair_library(root: str | Path) -> RepairReport:
    """Check ``root``'s catalogue and repair it: rebuilt from the clip files if damaged, else cleaned of
    entries naming missing or outside files.  LibraryError if ``root`` is no library at all."""
    root = Path(root)
    if not root.is_dir():
        raise LibraryError(f"{root} is not a folder")
    try:
        clips_folder(root)
    except UnsafePathError as exc:
        raise LibraryError(f"{root}: {exc}") from None
    exists = (root / CATALOGUE).exists()
    problem = catalogue_problem(root) if exists else "is missing"
    if problem is None:
        return _check_sound(root)
    files = clip_files(root)
    videos, orphans = _video_sidecars(root, files)
    if not exists and not files and not videos:
        raise LibraryError(f"{root} is not a step library (no {CATALOGUE}, no clip files); "
                           f"make one with `rehearse library init`")
    report = RepairReport(root, problem)
    docs: list[tuple[Path, Motion, dict | None]] = []
    for path in files:
        try:
            motion = read_bvh(path)
        except (RehearseError, ValueError, OSError) as exc:
            report.skipped.append(f"{path.name}: not readable ({exc})")
            continue
        docs.append((path, motion, _read_sidecar(path)))
    if not docs and files and not videos:
        raise LibraryError(f"{root}: none of the {len(files)} clip file(s) can be read; nothing to rebuild from")
    lib_info: dict[str, Any] = next((d["library"] for _, _, d in docs if d and isinstance(d.get("library"), dict)), {})
    fps = lib_info.get("fps") or (1.0 / docs[0][1].frame_time if docs else None)
    scale = lib_info.get("metres_per_unit")
    if exists:
        report.kept_as = set_aside(root)
    report.skipped += orphans
    with StepLibrary.create(root, fps=fps, scale=scale) as lib:
        _restore(lib, docs, lib_info, report)
        report.video_clips = restore_video_clips(lib, videos)
        report.clips = len(lib.clips())
    return report


def _footage_folders(root: Path) -> list[Path]:
    folder = Path(root) / CLIPS_DIR
    if folder.is_symlink() or not folder.is_dir():
        return []
    return sorted(p for p in folder.glob("*.footage") if p.is_dir() and not p.is_symlink())


def _video_sidecars(root: Path, files: list[Path]) -> tuple[list[dict], list[str]]:
    """The sidecars of the video-only clips in ``root`` (footage folders with no clip file beside them), and
    a line for each such folder that has none (it stays on disk, uncatalogued)."""
    motion = {p.stem for p in files}
    docs, orphans = [], []
    for folder in _footage_folders(root):
        clip_id = folder.name[: -len(".footage")]
        if clip_id in motion:
            continue  # a motion clip's reference video: found beside its clip
        doc = read_video_sidecar(folder)
        if doc is None or doc["clip"].get("id") != clip_id:
            orphans.append(f"{folder.name}: video without a clip file or a video-only clip's sidecar "
                           "(kept on disk, not catalogued)")
        else:
            docs.append(doc)
    return docs, orphans


def _read_sidecar(path: Path) -> dict | None:
    side = path.with_suffix(".json")
    try:
        doc = json.loads(side.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    if not isinstance(doc, dict) or doc.get("format") != SIDECAR_FORMAT or not isinstance(doc.get("clip"), dict):
        return None
    return doc


def _restore(lib: StepLibrary, docs: list[tuple[Path, Motion, dict | None]], lib_info: dict,
             report: RepairReport) -> None:
    """Catalogue each (clip file, motion, sidecar) in the new, empty library ``lib``."""
    conn = lib.conn
    takes: dict[str, int] = {}
    skeleton = None
    with conn:
        for path, motion, doc in docs:
            entry = (doc or {}).get("clip") or {}
            if skeleton is None:
                skeleton = motion.skeleton
                _settle_library_shape(lib, motion, lib_info)
            elif skeleton.topology_differences(motion.skeleton):
                report.skipped.append(f"{path.name}: another skeleton than the library's first clip")
                continue
            place = _clip_place(path, entry)
            if isinstance(place, str):
                report.skipped.append(place)
                continue
            take, first, last = place
            if take not in takes:
                takes[take] = _restore_take(conn, take, (doc or {}).get("take") or {}, motion)
            lib._insert_clip(takes[take], _restored_clip(lib, path, motion, entry, take, first, last))
            if doc:
                report.from_sidecars += 1
            else:
                report.from_bvh_only += 1
    # sidecars for the clips that had none, so a second repair loses nothing more
    for clip in lib.clips():
        if not (lib.root / _sidecar(clip.file)).exists():
            lib._write_sidecar(clip, lib._sidecar_take(clip))


def _settle_library_shape(lib: StepLibrary, motion: Motion, lib_info: dict) -> None:
    """The first clip restored gives the library its skeleton; the sidecar's up axis, or else the clip's, and
    the library's unit, or else one guessed from the clip's height, are kept."""
    raw = lib_info.get("up_axis") or list(up_axis(motion))
    up = (int(raw[0]), float(raw[1]))
    lib._write_shape(motion, float(lib.metres_per_unit or metres_per_unit(skeleton_height(motion, up))), up)


def _clip_place(path: Path, entry: dict) -> tuple[str, int, int] | str:
    """The clip file's (take, first measure, last measure), from its sidecar ``entry`` or else its name; or why
    neither says them (the line for the report's skipped list)."""
    clip_id = path.stem
    m = _CLIP_ID.match(clip_id)
    take = str(entry.get("take") or (m.group("take") if m else clip_id))
    if m is None and not entry:
        return f"{path.name}: not named <take>.m<measure>.bvh and no sidecar"
    first_at = entry.get("first_measure") or (m.group("first") if m else None)
    last_at = entry.get("last_measure") or ((m.group("last") or m.group("first")) if m else None)
    if first_at is None or last_at is None:  # a sidecar without its measures, beside a file not named for them
        return f"{path.name}: neither its sidecar nor its name says its measures"
    return take, int(first_at), int(last_at)


def _restore_take(conn: sqlite3.Connection, take: str, take_doc: dict, motion: Motion) -> int:
    """Catalogue the take ``take`` again from its sidecar provenance ``take_doc`` (what is missing: defaults
    saying it was rebuilt) and its cleaning note; returns its row id."""
    cur = conn.execute(
        "INSERT INTO takes (name, source, sha256, frame_time, frames, start_s, clock, imported_at) "
        "VALUES (?, ?, ?, ?, ?, ?, ?, ?)",
        (take, str(take_doc.get("source") or "(rebuilt by library repair)"),
         str(take_doc.get("sha256") or ""), float(take_doc.get("frame_time") or motion.frame_time),
         int(take_doc.get("frames") or 0), float(take_doc.get("start_s") or 0.0),
         json.dumps(take_doc["clock"] if isinstance(take_doc.get("clock"), dict) else {"repaired": True}),
         _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds")))
    take_id = cur.lastrowid
    assert take_id is not None  # sqlite sets it for the INSERT just run
    conn.execute("CREATE TABLE IF NOT EXISTS take_notes (take_id INTEGER PRIMARY KEY "
                 "REFERENCES takes(id), cleaning TEXT NOT NULL)")
    if take_doc.get("cleaning"):
        conn.execute("INSERT INTO take_notes VALUES (?, ?)", (take_id, str(take_doc["cleaning"])))
    return take_id


def _restored_clip(lib: StepLibrary, path: Path, motion: Motion, entry: dict, take: str, first: int,
                   last: int) -> Clip:
    """The catalogue entry of clip file ``path`` from its sidecar ``entry``; without one, its measure boundaries
    are spread evenly over its frames."""
    n = last - first + 1
    bounds = entry.get("boundaries")
    if not (isinstance(bounds, list) and len(bounds) == n + 1):
        bounds = [float(x) for x in np.linspace(0.0, motion.frame_count - 1, n + 1)]
    frame_start = int(entry.get("frame_start") or 0)
    foot = entry.get("foot")
    return Clip(path.stem, take, first, last, frame_start,
                int(entry.get("frame_stop") or frame_start + motion.frame_count - 1), motion.frame_time,
                motion.frame_count, f"{CLIPS_DIR}/{path.name}", _text(entry.get("step")), _text(entry.get("style")),
                foot if foot in ("L", "R") else None, _text(entry.get("start_pose")),
                _text(entry.get("end_pose")), [float(b) for b in bounds],
                measure_locomotion(motion, np.asarray(bounds, float), lib.metres_per_unit or 1.0, lib.up),
                _text(entry.get("meter")))


def _text(value: object) -> str | None:
    """A sidecar's text field as the catalogue stores it (anything else: not set)."""
    return value if isinstance(value, str) and value else None


def _check_sound(root: Path) -> RepairReport:
    """Repair of a sound catalogue: drop entries whose file is missing or outside; name unknown clip files."""
    report = RepairReport(root, None)
    with StepLibrary.open(root) as lib:
        rows = lib.conn.execute("SELECT id, file FROM clips").fetchall()
        bad = []
        for clip_id, rel in rows:
            try:
                path = readable_clip(root, rel)
                if not path.is_file():
                    bad.append((clip_id, f"{clip_id}: its file {rel} is gone"))
            except UnsafePathError as exc:
                bad.append((clip_id, f"{clip_id}: its file {exc} (the file was not touched)"))
        with lib.conn:
            for clip_id, why in bad:
                lib.conn.execute("DELETE FROM clips WHERE id = ?", (clip_id,))
                report.dropped.append(why)
        known = set()
        for _, rel in rows:
            try:
                known.add(clip_path(root, rel).name)
            except UnsafePathError:
                pass
        files = clip_files(root)
        report.unknown_files = [p.name for p in files if p.name not in known]
        videos = video_clips(lib)
        for c in videos:
            if not c.folder.is_dir():
                remove_video_clip(lib, c.id)
                report.dropped.append(f"{c.id}: its video {footage_rel(c.id)} is gone")
        claimed = {p.stem for p in files} | {c.id for c in videos}
        report.unknown_files += [f.name for f in _footage_folders(root) if f.name[: -len(".footage")] not in claimed]
        report.clips = len(lib.clips())
        report.video_clips = sum(c.folder.is_dir() for c in videos)
    return report
