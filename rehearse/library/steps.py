"""The step library: a folder of BVH clips and a SQLite catalogue of their annotations.

Layout of a library folder::

    DIR/catalogue.sqlite   the catalogue (WAL mode)
    DIR/clips/<clip>.bvh   one BVH per clip, whole measures of one take

One library holds one skeleton (names, parents, channel layout): clips of one
library can be blended and joined channel by channel.  Takes at another frame
rate are resampled to the library's rate on import.  The locomotion table is a
derived cache: :meth:`StepLibrary.rebuild` recomputes it from the clip files.
Beside each clip, ``clips/<clip>.json`` keeps what the catalogue knows of it
(annotation, take provenance, the library's units), so a lost or damaged
catalogue is rebuilt whole from the clips folder (:mod:`rehearse.library.repair`).
The folder is not trusted: see :mod:`rehearse.library.folder` for the paths the
catalogue may name and how clip files are written; a take in other length units
than the library is converted on import (:mod:`rehearse.library.units`).
"""

from __future__ import annotations

import datetime as _dt
import difflib
import functools
import hashlib
import json
import logging
import math
import os
import sqlite3
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from ..config import BUNDLED_DATA
from ..motion.bvh import format_bvh, parse_bvh, read_bvh
from ..motion.glitches import repair_glitches
from ..motion.kinematics import metres_per_unit, skeleton_height, up_axis
from ..motion.resample import resample
from ..motion.segmentation import MeasureClip, cut_measures
from ..motion.skeleton import Motion, Skeleton
from ..music.timeline import TempoMap
from .annotations import Annotation, check_foot, parse_annotations
from .folder import (
    CATALOGUE,
    RECORDING_DIR,
    LibraryError,
    UnsafePathError,
    catalogue_problem,
    catalogue_symlink,
    clip_files,
    clips_folder,
    damaged_message,
    delete_clip_file,
    meter_text,
    os_message,
    readable_clip,
    safe_name,
    set_aside,
    sqlite_message,
    write_clip_file,
)
from .footage import (
    ClipFootage,
    VideoClip,
    add_clip_footage,
    annotate_video_clip,
    clip_footage,
    remove_clip_footage,
    remove_video_clip,
    video_clip,
    video_clips,
)
from .locomotion import MeasureLocomotion, measure_locomotion
from .units import UnitConversion, fits, plausible, unit_name

log = logging.getLogger(__name__)

SCHEMA_VERSION = 1
# how long a command waits for another program's write to the catalogue to end before it says "locked", seconds
BUSY_TIMEOUT_S = 10.0
# the sidecar of a clip file: what the catalogue knows of the clip, for `library repair`
SIDECAR_FORMAT = "rehearse clip 1"
# clips shipped with the package (see rehearse/data/bvh/LICENSES.md); the salsa pair share one skeleton
BUNDLED_BVH = BUNDLED_DATA / "bvh"
BUNDLED_DANCE_TAKES = (BUNDLED_BVH / "cmu_60_10_salsa_lead_scaled.bvh", BUNDLED_BVH / "cmu_61_10_salsa_follow_scaled.bvh")

_SCHEMA = """
CREATE TABLE IF NOT EXISTS meta (key TEXT PRIMARY KEY, value TEXT NOT NULL);
CREATE TABLE IF NOT EXISTS takes (
    id INTEGER PRIMARY KEY,
    name TEXT NOT NULL UNIQUE,
    source TEXT NOT NULL,
    sha256 TEXT NOT NULL,
    frame_time REAL NOT NULL,
    frames INTEGER NOT NULL,
    start_s REAL NOT NULL,
    clock TEXT NOT NULL,
    imported_at TEXT NOT NULL
);
CREATE TABLE IF NOT EXISTS clips (
    id TEXT PRIMARY KEY,
    take_id INTEGER NOT NULL REFERENCES takes(id),
    first_measure INTEGER NOT NULL,
    last_measure INTEGER NOT NULL,
    frame_start INTEGER NOT NULL,
    frame_stop INTEGER NOT NULL,
    boundaries TEXT NOT NULL,
    frame_time REAL NOT NULL,
    frames INTEGER NOT NULL,
    file TEXT NOT NULL,
    step TEXT,
    style TEXT,
    foot TEXT CHECK (foot IN ('L', 'R') OR foot IS NULL),
    start_pose TEXT,
    end_pose TEXT
);
CREATE TABLE IF NOT EXISTS locomotion (
    clip_id TEXT NOT NULL REFERENCES clips(id) ON DELETE CASCADE,
    measure INTEGER NOT NULL,
    forward_m REAL NOT NULL,
    left_m REAL NOT NULL,
    turn_deg REAL NOT NULL,
    PRIMARY KEY (clip_id, measure)
);
CREATE INDEX IF NOT EXISTS clips_step ON clips(step);
"""
# what cleaning did to a take on import (rehearse.motion.glitches); made on demand, so older libraries gain it
_NOTES = """CREATE TABLE IF NOT EXISTS take_notes (
    take_id INTEGER PRIMARY KEY REFERENCES takes(id), cleaning TEXT NOT NULL)"""


# the meter each clip was recorded in ("7/8 2+2+3"); made on demand, so older libraries gain it (their clips: unknown)
_METERS = """CREATE TABLE IF NOT EXISTS clip_meters (
    clip_id TEXT PRIMARY KEY REFERENCES clips(id) ON DELETE CASCADE, meter TEXT NOT NULL)"""


def _catalogue_errors(method):
    """SQLite's and the file system's errors on the library as one LibraryError line naming the folder."""

    @functools.wraps(method)
    def guarded(self, *args, **kwargs):
        try:
            return method(self, *args, **kwargs)
        except sqlite3.Error as exc:
            raise LibraryError(sqlite_message(self.root, exc)) from None
        except UnsafePathError as exc:
            raise LibraryError(f"{self.root}: {exc}: outside the library's clips, so nothing was read, written or "
                               f"deleted there (`rehearse library repair {self.root}` drops catalogue entries "
                               f"naming such files)") from None

    return guarded


@dataclass(frozen=True)
class Clip:
    """One catalogue entry.  ``boundaries`` are the fractional frames of each measure boundary in the clip."""

    id: str
    take: str
    first_measure: int
    last_measure: int
    frame_start: int
    frame_stop: int
    frame_time: float
    frames: int
    file: str
    step: str | None = None
    style: str | None = None
    foot: str | None = None
    start_pose: str | None = None
    end_pose: str | None = None
    boundaries: list[float] = field(default_factory=list)
    locomotion: list[MeasureLocomotion] = field(default_factory=list)
    meter: str | None = None  # as meter_text: the song's meter where the clip was recorded (None: not known)

    @property
    def measure_count(self) -> int:
        """How many measures the clip spans."""
        return self.last_measure - self.first_measure + 1

    def to_json(self) -> dict:
        """Plain data for ``--json``."""
        d = asdict(self)
        d["measures"] = self.measure_count
        d["fps"] = 1.0 / self.frame_time
        return d


def _now() -> str:
    return _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds")


@dataclass(frozen=True)
class _PreparedTake:
    """A take ready to be cut into clips: in the library's joint names, frame rate, unit and up axis, cleaned."""

    name: str  # the take's name in the library
    motion: Motion  # cleaned of glitches
    fps: float  # frames per second
    scale: float  # metres per file unit
    up: tuple[int, float]  # up axis and sign
    trimmed: int  # frames the cleaning cut from the take's start
    provenance: dict  # the take as its clips' sidecars record it (name, source, sha256, ...)


def _read_take(take: str | Path | Motion, joint_map: dict[str, str] | None) -> tuple[Motion, str, str]:
    """A take file or motion as (motion with ``joint_map``'s names, source name, SHA-256 of its BVH text)."""
    if isinstance(take, Motion):
        motion, source = take, take.source or "<motion>"
        digest = hashlib.sha256(format_bvh(take).encode()).hexdigest()
    else:
        source = str(take)
        digest = hashlib.sha256(Path(take).read_bytes()).hexdigest()
        motion = read_bvh(take)
    if joint_map:
        try:  # retargeting by name: the take's joints renamed to the library's
            motion = Motion(motion.skeleton.renamed(joint_map), motion.frame_time, motion.values,
                            motion.warnings, motion.source)
        except KeyError as exc:
            raise LibraryError(f"joint map for {source}: {exc.args[0]}") from None
    return motion, source, digest


class StepLibrary:
    """An open library folder.  Use :meth:`create` or :meth:`open`; close with :meth:`close` (or ``with``)."""

    def __init__(self, root: Path, conn: sqlite3.Connection) -> None:
        self.root = root
        self.conn = conn

    # -- opening ---------------------------------------------------------------------

    @staticmethod
    def _connect(path: Path) -> sqlite3.Connection:
        conn = sqlite3.connect(str(path), timeout=BUSY_TIMEOUT_S)
        try:
            conn.row_factory = sqlite3.Row
            conn.execute("PRAGMA foreign_keys = ON")
            conn.execute("PRAGMA journal_mode = WAL")  # readers (GUI, synthesis) never block an import
        except BaseException:
            conn.close()
            raise
        return conn

    @classmethod
    def create(cls, root: str | Path, *, fps: float | None = None, scale: float | None = None) -> StepLibrary:
        """Make ``root`` a new, empty library.  ``fps``: the library's frame rate (default: the first take's);
        ``scale``: metres per file unit (default: guessed from the first take's height).

        A folder whose catalogue is damaged (0 bytes, not SQLite, without the library's
        tables) is refused with what was found and the repair to run, unless it holds no
        clip files: then the damaged catalogue is kept as ``catalogue.sqlite.damaged-<time>``
        and a new one made.
        """
        root = Path(root)
        planted = catalogue_symlink(root, CATALOGUE)
        if planted:
            raise LibraryError(planted)
        if (root / CATALOGUE).exists():
            problem = catalogue_problem(root)
            if problem is None:
                raise LibraryError(f"{root} is already a step library")
            n = len(clip_files(root))
            if n:
                raise LibraryError(f"{root} is a step library whose catalogue {problem}, with {n} clip file(s): "
                                   f"`rehearse library repair {root}` rebuilds the catalogue from them")
            kept = set_aside(root)
            log.warning(f"{root}: the catalogue {problem} and there are no clips; kept it as {kept.name} and made "
                        f"a new, empty library")
        try:
            root.mkdir(parents=True, exist_ok=True)
            clips_folder(root).mkdir(exist_ok=True)
            conn = cls._connect(root / CATALOGUE)
        except sqlite3.Error as exc:
            raise LibraryError(sqlite_message(root, exc)) from None
        except OSError as exc:
            raise LibraryError(os_message(root, exc)) from None
        except UnsafePathError as exc:
            raise LibraryError(f"{root}: {exc}") from None
        try:
            with conn:
                conn.executescript(_SCHEMA)
                conn.execute("INSERT INTO meta VALUES ('schema_version', ?)", (str(SCHEMA_VERSION),))
                if fps is not None:
                    conn.execute("INSERT INTO meta VALUES ('fps', ?)", (repr(float(fps)),))
                if scale is not None:
                    conn.execute("INSERT INTO meta VALUES ('metres_per_unit', ?)", (repr(float(scale)),))
        except sqlite3.Error as exc:
            conn.close()
            raise LibraryError(sqlite_message(root, exc)) from None
        return cls(root, conn)

    @classmethod
    def open(cls, root: str | Path, *, recover: Callable[[StepLibrary], object] | None = None,
             read_only: bool = False) -> StepLibrary:
        """Open an existing library folder (LibraryError if it is not one, or its catalogue is damaged: the
        message names the repair).

        ``read_only``: the caller only reads, so a library in a folder that cannot be written
        (a read-only disk or share) is opened as it is, unchanging (SQLite's ``immutable``).

        ``recover(library)``, when given, imports the takes a crashed recording left in ``recording/`` before
        the library is handed out: the recorder's :func:`rehearse.record.recovery.recover_pending`, which knows
        its own take logs (a log it cannot read gets a ``.unrecoverable`` note and the library opens).  The
        library only knows the folder; passing the recorder's code in keeps library below record.
        """
        root = Path(root)
        conn = cls._connect_catalogue(root, read_only)
        _check_schema(conn, root)
        lib = cls(root, conn)
        if recover and (root / RECORDING_DIR).is_dir() and any(
                p.name.endswith((".take", ".video.json")) for p in (root / RECORDING_DIR).iterdir()):
            try:
                lib._recover_interrupted(recover)
            except BaseException:
                lib.close()
                raise
        return lib

    @classmethod
    def _connect_catalogue(cls, root: Path, read_only: bool) -> sqlite3.Connection:
        """Connect to the catalogue of the library folder ``root``, refusing a folder that holds none (or a
        planted link, or 0 bytes); ``read_only`` (see :meth:`open`) accepts a folder that cannot be written."""
        path = root / CATALOGUE
        planted = catalogue_symlink(root, CATALOGUE)
        if planted:
            raise LibraryError(planted)
        if not path.is_file():
            raise LibraryError(f"{root} is not a step library (no {CATALOGUE}); make one with `rehearse library init`")
        if path.stat().st_size == 0:  # before connecting: SQLite would take 0 bytes for a new, empty database
            raise LibraryError(damaged_message(root, "is empty (0 bytes)"))
        try:
            try:
                return cls._connect(path)
            except sqlite3.OperationalError as exc:
                if not (read_only and _cannot_write(root, exc)):
                    raise
                log.debug(f"{root} cannot be written ({exc}): reading its catalogue as it is")
                return _connect_unchanging(path)
        except sqlite3.DatabaseError as exc:
            if "not a database" in str(exc):
                raise LibraryError(damaged_message(root, "is not an SQLite database")) from None
            raise LibraryError(sqlite_message(root, exc)) from None

    @_catalogue_errors
    def _recover_interrupted(self, recover: Callable[[StepLibrary], object]) -> None:
        """Import the takes a crashed recording left (rehearse.record.recovery), never stopped by one bad log.

        The recorder's code reads its logs, notes the ones it cannot recover (an ``.unrecoverable`` note beside
        each, whatever it raised) and goes on with the others; what is left here is the library's own trouble
        (full, read-only, locked), which is raised, and anything else, which opens the library without the
        interrupted takes and says so.
        """
        try:
            recover(self)
        except (sqlite3.Error, OSError, LibraryError, KeyboardInterrupt, SystemExit):
            raise  # the library's own trouble: not a log's fault
        except Exception as exc:  # noqa: BLE001 -- recovery isolates each log; this is a last line of defence
            log.warning(f"{self.root}: recovering interrupted takes failed ({type(exc).__name__}: {exc}); "
                        f"the library opened without them")

    @classmethod
    def from_takes(
        cls,
        root: str | Path,
        tempo_map: TempoMap,
        takes: Sequence[tuple[str | Path | Motion, float] | tuple[str | Path | Motion, float, str]],
        *,
        fps: float | None = None,
        scale: float | None = None,
    ) -> StepLibrary:
        """A new library at ``root`` holding ``takes``: (take, start on the song's clock[, annotation text]).

        E.g. ``StepLibrary.from_takes(dir, TempoMap.constant(100), [(p, 0.0) for p in BUNDLED_DANCE_TAKES])``.
        """
        lib = cls.create(root, fps=fps, scale=scale)
        try:
            for item in takes:
                take, start = item[0], item[1]
                ann = parse_annotations(item[2]) if len(item) > 2 and item[2] else None
                lib.import_take(take, tempo_map, start, ann)
        except BaseException:
            lib.close()
            raise
        return lib

    def close(self) -> None:
        """Close the catalogue."""
        self.conn.close()

    def __enter__(self) -> StepLibrary:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- library-wide facts ----------------------------------------------------------

    @_catalogue_errors
    def _meta(self, key: str) -> str | None:
        row = self.conn.execute("SELECT value FROM meta WHERE key=?", (key,)).fetchone()
        return None if row is None else row[0]

    @property
    def skeleton(self) -> Skeleton | None:
        """The library's skeleton (None until the first take is imported)."""
        text = self._meta("skeleton")
        return None if text is None else parse_bvh(text, f"{self.root}/{CATALOGUE}:skeleton").skeleton

    @property
    def fps(self) -> float | None:
        """The library's frame rate (None until set or the first import)."""
        v = self._meta("fps")
        return None if v is None else self._positive("fps", v)

    @property
    def up(self) -> tuple[int, float] | None:
        """The library's up axis and sign (from its first take), or None before any import."""
        v = self._meta("up_axis")
        if v is None:
            return None
        try:
            axis, sign = v.split(",")
            if int(axis) in (0, 1, 2) and float(sign) in (-1.0, 1.0):
                return int(axis), float(sign)
        except ValueError:
            pass
        raise LibraryError(f"{self.root}: the catalogue's up axis {v!r} is not an axis and sign (damaged?)")

    @property
    def metres_per_unit(self) -> float | None:
        """Metres per file unit used for locomotion."""
        v = self._meta("metres_per_unit")
        return None if v is None else self._positive("metres_per_unit", v)

    def _positive(self, key: str, text: str) -> float:
        """A library-wide number from the catalogue, required finite and positive (anyone may edit the file)."""
        try:
            v = float(text)
        except ValueError:
            v = math.nan
        if not (math.isfinite(v) and v > 0):
            raise LibraryError(f"{self.root}: the catalogue's {key} {text!r} is not a positive number (damaged?)")
        return v

    # -- import ----------------------------------------------------------------------

    def check_skeleton(self, skeleton: Skeleton, source: str = "the take") -> None:
        """LibraryError naming the differing joints if ``skeleton`` is not the library's."""
        mine = self.skeleton
        if mine is None:
            return
        diffs = mine.topology_differences(skeleton)
        if not diffs:
            return
        only_lib = [d for d in diffs if d.endswith("(only in the library)")]
        only_new = [d for d in diffs if d.endswith("(only in the new take)")]
        other = [d for d in diffs if d not in only_lib and d not in only_new]
        if len(only_lib) + len(only_new) > 8:  # a whole other rig: list a few names of each side

            def few(items: list[str]) -> str:
                names = [d.rsplit(" (", 1)[0] for d in items]
                return ", ".join(names[:6]) + (f" and {len(names) - 6} more" if len(names) > 6 else "")

            parts = [f"only in the library: {few(only_lib)}" if only_lib else "",
                     f"only in the new take: {few(only_new)}" if only_new else "", "; ".join(other[:4])]
            shown = "; ".join(p for p in parts if p)
        else:
            shown = "; ".join(diffs[:8]) + (f"; and {len(diffs) - 8} more" if len(diffs) > 8 else "")
        raise LibraryError(f"{source} has another skeleton than the library {self.root}: {shown}")

    def _units(self, motion: Motion, source: str, up: tuple[int, float], take_scale: float | None
               ) -> UnitConversion | None:
        """How ``motion``'s lengths come into the library's unit (None: they are in it already).

        LibraryError with the fix for a take whose standing height is a human figure in no known unit and
        not even a short or crouched one in the library's (:mod:`rehearse.library.units`).
        """
        lib_scale = self.metres_per_unit
        if lib_scale is None:
            return None  # the first take sets the library's unit
        if take_scale is not None:
            if abs(take_scale - lib_scale) <= 1e-9 * lib_scale:
                return None
            return UnitConversion(take_scale, lib_scale, given=True)
        height = skeleton_height(motion, up)
        if fits(height, lib_scale):
            return None
        guess = metres_per_unit(height)
        if fits(height, guess) and abs(guess - lib_scale) > 1e-9 * lib_scale:
            return UnitConversion(guess, lib_scale, given=False)
        if plausible(height, lib_scale):  # a child, a crouch, floor work: short, but in the library's unit
            log.debug(f"{source}: a figure {height * lib_scale:.2f} m tall, taken to be in the library's unit")
            return None
        raise LibraryError(
            f"{source}: its figure stands {height:.4g} file units tall, {height * lib_scale:.3g} m in the "
            f"library's {unit_name(lib_scale)}, and a human figure in no unit known; give the take's unit: "
            f"--scale S (metres per file unit, e.g. 0.01 for centimetres)")

    @_catalogue_errors
    def import_take(
        self,
        take: str | Path | Motion,
        tempo_map: TempoMap,
        take_start_s: float,
        annotations: Sequence[Annotation] | None = None,
        *,
        name: str | None = None,
        clock: dict | None = None,
        joint_map: dict[str, str] | None = None,
        scale: float | None = None,
    ) -> list[Clip]:
        """Cut a take into whole-measure clips and catalogue them; returns the new clips.

        ``take_start_s`` is the take's first frame on the song's clock.  With
        ``annotations``, each annotated span becomes one clip carrying its fields;
        without, every whole measure becomes a one-measure clip.  ``clock`` records
        how the timing was given (song file, bpm, detected beat) for provenance.
        ``joint_map`` renames the take's joints (take name -> library name) before the
        skeleton check, for a take from a rig whose joints are only named differently.
        ``scale``: the take's metres per file unit (default: guessed from its standing
        height); a take in another unit than the library's is converted, and the
        conversion logged (:mod:`rehearse.library.units`).

        Either every clip of the take is catalogued or none: clip files are written
        whole (temporary file, rename) before the one transaction that catalogues them.
        """
        t = self._prepared_take(take, take_start_s, name=name, clock=clock, joint_map=joint_map, scale=scale)
        spans = None if not annotations else [(a.first, a.last) for a in annotations]
        cuts = cut_measures(t.motion, tempo_map, take_start_s + t.trimmed * t.motion.frame_time, spans)
        fields = [a.fields for a in annotations] if annotations else [{} for _ in cuts]
        written: list[Path] = []
        clips: list[Clip] = []
        try:
            with self.conn:
                self._settle_library_shape(t)
                take_id = self._insert_take(t)
                for cut, f in zip(cuts, fields, strict=True):
                    clip = self._write_clip(t, cut, f, tempo_map, written)
                    self._insert_clip(take_id, clip)
                    clips.append(clip)
                for clip in clips:
                    written.append(self.root / _sidecar(clip.file))
                    self._write_sidecar(clip, t.provenance)
        except BaseException as exc:
            self._undo_import(written, t.provenance["source"], exc)
            raise
        return clips

    def _prepared_take(self, take: str | Path | Motion, take_start_s: float, *, name: str | None, clock: dict | None,
                       joint_map: dict[str, str] | None, scale: float | None) -> _PreparedTake:
        """Read ``take`` and bring it to the library: its joint names, frame rate, unit and up axis, cleaned of
        glitches (see :meth:`import_take` for the arguments)."""
        motion, source, digest = _read_take(take, joint_map)
        self.check_skeleton(motion.skeleton, source)
        take_name = safe_name(name or Path(source).stem)
        if self.conn.execute("SELECT 1 FROM takes WHERE name=?", (take_name,)).fetchone():
            raise LibraryError(f"a take named {take_name!r} is already in {self.root}; pass another name (--name)")
        fps = self.fps or motion.fps
        if abs(motion.fps - fps) > 1e-9 * fps:
            motion = resample(motion, fps)
        up = self.up or up_axis(motion)  # one up axis for the whole library, from a whole take
        units = self._units(motion, source, up, scale)
        if units is not None:  # one library, one unit: locomotion and the glitch limits depend on it
            motion = motion.scaled(units.factor)
            log.info(units.note(source))
        height = skeleton_height(motion, up)
        scale = self.metres_per_unit or scale or metres_per_unit(height)
        # frames a body cannot make never enter the library: trimmed, interpolated, or the take refused
        cleaning = repair_glitches(motion, scale=scale, height=height)
        provenance = {"name": take_name, "source": source, "sha256": digest, "frame_time": cleaning.motion.frame_time,
                      "frames": motion.frame_count, "start_s": take_start_s, "clock": clock or {},
                      "cleaning": cleaning.summary()}
        # clip frames stay numbered as in the (resampled) take: trimmed_start frames before the cleaned motion
        return _PreparedTake(take_name, cleaning.motion, fps, scale, up, cleaning.trimmed_start, provenance)

    def _settle_library_shape(self, t: _PreparedTake) -> None:
        """The first take sets the library's skeleton, frame rate, unit and up axis (in the open transaction)."""
        if self.skeleton is None:
            self._write_shape(t.motion, float(t.scale), (int(t.up[0]), float(t.up[1])), fps=float(t.fps))

    def _write_shape(self, motion: Motion, scale: float, up: tuple[int, float], fps: float | None = None) -> None:
        """Store the library's skeleton (``motion``'s, as an empty BVH), and its unit (metres per unit), up axis and
        frame rate unless the catalogue has them already (in the open transaction)."""
        empty = Motion(motion.skeleton, motion.frame_time, np.zeros((0, motion.skeleton.channel_count)))
        self.conn.execute("INSERT INTO meta VALUES ('skeleton', ?)", (format_bvh(empty),))
        if fps is not None:
            self.conn.execute("INSERT OR IGNORE INTO meta VALUES ('fps', ?)", (repr(fps),))
        self.conn.execute("INSERT OR IGNORE INTO meta VALUES ('metres_per_unit', ?)", (repr(scale),))
        self.conn.execute("INSERT OR IGNORE INTO meta VALUES ('up_axis', ?)", (f"{up[0]},{up[1]!r}",))

    def _insert_take(self, t: _PreparedTake) -> int:
        """Catalogue the take itself and its cleaning note (in the open transaction); returns its row id."""
        p = t.provenance
        cur = self.conn.execute(
            "INSERT INTO takes (name, source, sha256, frame_time, frames, start_s, clock, imported_at) "
            "VALUES (?, ?, ?, ?, ?, ?, ?, ?)",
            (p["name"], p["source"], p["sha256"], p["frame_time"], p["frames"], p["start_s"],
             json.dumps(p["clock"]), _now()),
        )
        take_id = cur.lastrowid
        assert take_id is not None  # sqlite sets it for the INSERT just run
        self.conn.execute(_NOTES)
        self.conn.execute("INSERT INTO take_notes VALUES (?, ?)", (take_id, p["cleaning"]))
        return take_id

    def _write_clip(self, t: _PreparedTake, cut: MeasureClip, f: dict[str, str], tempo_map: TempoMap,
                    written: list[Path]) -> Clip:
        """Write one cut's clip file (noted in ``written`` first, to be removed if the import fails) and
        return its catalogue entry, annotated with the fields ``f``."""
        span = f"m{cut.first:03d}" + (f"-{cut.last:03d}" if cut.last != cut.first else "")
        clip_id = f"{t.name}.{span}"
        rel = f"clips/{clip_id}.bvh"
        written.append(self.root / rel)
        write_clip_file(self.root, rel, format_bvh(cut.motion).encode())
        return Clip(clip_id, t.name, cut.first, cut.last, cut.frame_start + t.trimmed, cut.frame_stop + t.trimmed,
                    cut.motion.frame_time, cut.motion.frame_count, rel,
                    f.get("step") or None, f.get("style") or None, check_foot(f.get("foot") or None),
                    f.get("start_pose") or None, f.get("end_pose") or None,
                    [float(x) for x in cut.boundaries],
                    measure_locomotion(cut.motion, cut.boundaries, t.scale, t.up),
                    meter_text(tempo_map.meter_at_measure(cut.first)))

    def _undo_import(self, written: list[Path], source: str, exc: BaseException) -> None:
        """After a failed import: remove the files it wrote (the transaction is rolled back: so are the files;
        a kill -9 leaves them, for repair) and raise a database or disk error as a LibraryError."""
        for p in written:
            try:
                delete_clip_file(self.root, str(p.relative_to(self.root)))
            except OSError:
                pass
        if isinstance(exc, sqlite3.IntegrityError):
            raise LibraryError(f"cannot import {source}: {exc}") from None
        if isinstance(exc, OSError):
            raise LibraryError(os_message(self.root, exc)) from None

    def _write_sidecar(self, clip: Clip, take: dict) -> None:
        """``clips/<clip>.json``: the clip's catalogue entry, its take's provenance and the library's units."""
        entry = clip.to_json()
        for derived in ("measures", "fps", "locomotion"):
            entry.pop(derived, None)
        up = self.up
        doc = {"format": SIDECAR_FORMAT, "clip": entry, "take": take,
               "library": {"fps": self.fps, "metres_per_unit": self.metres_per_unit,
                           "up_axis": None if up is None else list(up)}}
        write_clip_file(self.root, _sidecar(clip.file), (json.dumps(doc, indent=1) + "\n").encode())

    def _insert_clip(self, take_id: int, c: Clip) -> None:
        self.conn.execute(
            "INSERT INTO clips (id, take_id, first_measure, last_measure, frame_start, frame_stop, boundaries, "
            "frame_time, frames, file, step, style, foot, start_pose, end_pose) "
            "VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
            (c.id, take_id, c.first_measure, c.last_measure, c.frame_start, c.frame_stop, json.dumps(c.boundaries),
             c.frame_time, c.frames, c.file, c.step, c.style, c.foot, c.start_pose, c.end_pose),
        )
        self._write_locomotion(c.id, c.locomotion)
        if c.meter:
            self.conn.execute(_METERS)
            self.conn.execute("INSERT OR REPLACE INTO clip_meters VALUES (?, ?)", (c.id, c.meter))

    def _write_locomotion(self, clip_id: str, loco: Sequence[MeasureLocomotion]) -> None:
        self.conn.execute("DELETE FROM locomotion WHERE clip_id=?", (clip_id,))
        self.conn.executemany(
            "INSERT INTO locomotion VALUES (?, ?, ?, ?, ?)",
            [(clip_id, m.measure, m.forward_m, m.left_m, m.turn_deg) for m in loco],
        )

    # -- queries and edits -----------------------------------------------------------

    def _clip_from_row(self, row: sqlite3.Row) -> Clip:
        loco = [MeasureLocomotion(r["measure"], r["forward_m"], r["left_m"], r["turn_deg"])
                for r in self.conn.execute("SELECT * FROM locomotion WHERE clip_id=? ORDER BY measure", (row["id"],))]
        meter = None
        if self.conn.execute("SELECT 1 FROM sqlite_master WHERE name='clip_meters'").fetchone():
            got = self.conn.execute("SELECT meter FROM clip_meters WHERE clip_id=?", (row["id"],)).fetchone()
            meter = got[0] if got else None
        try:  # the catalogue is a file anyone may have edited: its entries are checked as they are read
            ints = [int(row[k]) for k in ("first_measure", "last_measure", "frame_start", "frame_stop", "frames")]
            frame_time = float(row["frame_time"])
            bounds = json.loads(row["boundaries"])
            if not (isinstance(bounds, list) and all(isinstance(b, (int, float)) and math.isfinite(b) for b in bounds)
                    and math.isfinite(frame_time) and frame_time > 0 and isinstance(row["file"], str)):
                raise ValueError("boundaries, frame time or file out of kind")
        except (ValueError, TypeError) as exc:
            raise LibraryError(f"{self.root}: clip {row['id']!r}'s catalogue entry is damaged ({exc}); "
                               f"`rehearse library remove {self.root} {row['id']}` drops it") from None
        first, last, start, stop, frames = ints
        return Clip(row["id"], row["take"], first, last, start, stop, frame_time, frames, row["file"], row["step"], row["style"],
                    row["foot"], row["start_pose"], row["end_pose"], [float(b) for b in bounds], loco, meter)

    _SELECT = "SELECT clips.*, takes.name AS take FROM clips JOIN takes ON takes.id = clips.take_id"

    @_catalogue_errors
    def clips(self, step: str | None = None) -> list[Clip]:
        """All clips (of one ``step`` if given), ordered by take and measure."""
        sql = self._SELECT
        args: tuple[str, ...] = ()
        if step is not None:
            sql, args = sql + " WHERE clips.step = ?", (step,)
        rows = self.conn.execute(sql + " ORDER BY takes.id, clips.first_measure", args).fetchall()
        return [self._clip_from_row(r) for r in rows]

    @_catalogue_errors
    def clip(self, clip_id: str) -> Clip:
        """One clip by id (LibraryError naming near matches if unknown)."""
        row = self.conn.execute(self._SELECT + " WHERE clips.id = ?", (clip_id,)).fetchone()
        if row is None:
            ids = [r[0] for r in self.conn.execute("SELECT id FROM clips")]
            near = difflib.get_close_matches(clip_id, ids, n=3)
            hint = f" (did you mean {', '.join(near)}?)" if near else ""
            raise LibraryError(f"no clip {clip_id!r} in {self.root}{hint}")
        return self._clip_from_row(row)

    @_catalogue_errors
    def take(self, name: str) -> dict:
        """A take's provenance: source file, sha256, frame time, frames, start on the song's clock, clock,
        and ``cleaning``: what glitch repair did on import (None for takes imported before it existed)."""
        row = self.conn.execute("SELECT * FROM takes WHERE name = ?", (name,)).fetchone()
        if row is None:
            raise LibraryError(f"no take {name!r} in {self.root}")
        d = dict(row)
        try:
            d["clock"] = json.loads(d["clock"])
        except (ValueError, TypeError):
            d["clock"] = {"damaged": str(d["clock"])}  # provenance only: shown, never computed with
        try:
            note = self.conn.execute("SELECT cleaning FROM take_notes WHERE take_id = ?", (d["id"],)).fetchone()
        except sqlite3.OperationalError:  # a library older than the notes table
            note = None
        d["cleaning"] = None if note is None else note[0]
        return d

    @_catalogue_errors
    def motion(self, clip_id: str) -> Motion:
        """The clip's motion, read from its BVH file (which must lie inside the library's clips folder)."""
        return read_bvh(readable_clip(self.root, self.clip(clip_id).file))

    @_catalogue_errors
    def footage(self, clip_id: str):
        """The clip's reference video (:class:`rehearse.library.footage.ClipFootage`), None when it has none."""
        video = self.video_clip(clip_id)
        if video is not None:  # a video-only clip is its footage
            return ClipFootage(video.id, video.folder, video.frames, video.seconds)
        return clip_footage(self, self.clip(clip_id).id)

    @_catalogue_errors
    def video_clips(self, step: str | None = None) -> list:
        """The clips of video-only takes (:class:`rehearse.library.footage.VideoClip`: annotated, not motion, never
        synthesized), of one ``step`` if given."""
        return video_clips(self, step)

    @_catalogue_errors
    def video_clip(self, clip_id: str):
        """The video-only clip ``clip_id`` (:class:`rehearse.library.footage.VideoClip`), None when there is none."""
        return video_clip(self, clip_id)

    @_catalogue_errors
    def add_footage(self, clip_id: str, footage, start_s: float, shift_s: float | None = None):
        """Keep ``footage`` (:class:`rehearse.footage.Footage`) cut to the clip, its first frame at ``start_s`` on
        the footage's clock (s), beside the clip; see :func:`rehearse.library.footage.add_clip_footage`."""
        try:
            return add_clip_footage(self, clip_id, footage, start_s, shift_s)
        except OSError as exc:
            raise LibraryError(os_message(self.root, exc)) from None

    @_catalogue_errors
    def annotate(self, clip_id: str, **fields: str | None) -> Clip | VideoClip:
        """Set annotation fields (step, style, foot, start_pose, end_pose) of a clip; None leaves one unchanged.

        Returns the clip as annotated: a :class:`VideoClip` when ``clip_id`` names a video-only take's clip."""
        allowed = {"step", "style", "foot", "start_pose", "end_pose"}
        bad = set(fields) - allowed
        if bad:
            raise LibraryError(f"unknown annotation field(s) {', '.join(sorted(bad))}; known: {', '.join(sorted(allowed))}")
        if video_clip(self, clip_id) is not None:  # a video-only take's clip: annotated the same way
            return annotate_video_clip(self, clip_id, **fields)
        self.clip(clip_id)
        changes: dict[str, str | None] = {k: v for k, v in fields.items() if v is not None}
        if "foot" in changes:
            changes["foot"] = check_foot(changes["foot"])
        if changes:
            with self.conn:
                sets = ", ".join(f"{k} = ?" for k in changes)
                self.conn.execute(f"UPDATE clips SET {sets} WHERE id = ?", (*changes.values(), clip_id))
                clip = self.clip(clip_id)
                # the sidecar too, inside the transaction: a sidecar that cannot be written undoes the edit
                try:
                    self._write_sidecar(clip, self._sidecar_take(clip))
                except OSError as exc:
                    raise LibraryError(os_message(self.root, exc)) from None
        return self.clip(clip_id)

    def _sidecar_take(self, clip: Clip) -> dict:
        t = self.take(clip.take)
        return {k: t[k] for k in ("name", "source", "sha256", "frame_time", "frames", "start_s", "clock", "cleaning")}

    @_catalogue_errors
    def remove(self, clip_id: str) -> None:
        """Remove a clip from the catalogue and delete its file (and sidecar).

        A catalogue entry naming a file outside the library's clips folder (an absolute
        path, ``..``) is removed without touching that file, with a warning.
        """
        if video_clip(self, clip_id) is not None:
            remove_video_clip(self, clip_id)
            return
        row = self.conn.execute("SELECT file FROM clips WHERE id = ?", (clip_id,)).fetchone()
        if row is None:
            self.clip(clip_id)  # the error naming near matches
        rel = str(row[0])  # not through Clip: a damaged entry must still be removable
        with self.conn:
            self.conn.execute("DELETE FROM clips WHERE id = ?", (clip_id,))
        try:
            delete_clip_file(self.root, rel)
            delete_clip_file(self.root, _sidecar(rel))
            remove_clip_footage(self.root, clip_id)
        except UnsafePathError as exc:
            log.warning(f"{self.root}: clip {clip_id}'s file {exc}; removed from the catalogue, the file not touched")
        except OSError as exc:
            raise LibraryError(os_message(self.root, exc)) from None

    @_catalogue_errors
    def rebuild(self) -> int:
        """Recompute the derived locomotion cache from the clip files; returns the number of clips done."""
        scale = self.metres_per_unit or 1.0
        up = self.up
        clips = self.clips()
        with self.conn:
            for c in clips:
                m = read_bvh(readable_clip(self.root, c.file))
                self._write_locomotion(c.id, measure_locomotion(m, np.asarray(c.boundaries), scale, up))
        return len(clips)


def _check_schema(conn: sqlite3.Connection, root: Path) -> None:
    """LibraryError (and ``conn`` closed) unless the catalogue of ``root`` has the library's tables in a schema
    version this program knows."""
    try:
        if conn.execute("SELECT 1 FROM sqlite_master WHERE type='table' AND name='meta'").fetchone() is None:
            raise LibraryError(damaged_message(root, "has none of the library's tables"))
        version = conn.execute("SELECT value FROM meta WHERE key='schema_version'").fetchone()
    except sqlite3.Error as exc:
        conn.close()
        raise LibraryError(sqlite_message(root, exc)) from None
    except BaseException:
        conn.close()
        raise
    if version is None or not str(version[0]).isdigit():
        conn.close()
        raise LibraryError(damaged_message(root, f"has no schema version ({version and version[0]!r})"))
    if int(version[0]) > SCHEMA_VERSION:
        conn.close()
        raise LibraryError(f"{root}: catalogue schema {version[0]} is newer than this program knows")


def _cannot_write(root: Path, exc: sqlite3.Error) -> bool:
    """Whether ``exc`` is SQLite failing to open the catalogue for writing in a folder that cannot be written."""
    text = str(exc).lower()
    return ("readonly" in text or "unable to open" in text) and not os.access(root, os.W_OK)


def _connect_unchanging(path: Path) -> sqlite3.Connection:
    """A read-only connection to a catalogue nobody can change (its folder is read-only): no -shm/-wal needed."""
    conn = sqlite3.connect(f"{path.resolve().as_uri()}?mode=ro&immutable=1", uri=True)
    conn.row_factory = sqlite3.Row
    return conn


def _sidecar(rel: str) -> str:
    """The catalogue path of a clip file's sidecar: ``clips/<clip>.json`` beside ``clips/<clip>.bvh``."""
    return rel[: -len(".bvh")] + ".json" if rel.endswith(".bvh") else rel + ".json"
