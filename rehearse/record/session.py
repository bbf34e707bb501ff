"""A recording session: a take recorded to the click with its camera, then filed in the library.

The pieces below it know one thing each: the take log (:mod:`.take_log`), the recorder
that writes it and reads it back (:mod:`.recorder`), the camera beside it (:mod:`.camera`),
the click and outside clocks (:mod:`.metronome`) and the recovery of takes a crash cut
off (:mod:`.recovery`).  Here they meet: :func:`record_take` opens every port of a take
in order and closes each whatever fails, a finished take is cut into the library with its
video, a video-only take is filmed and catalogued, and a library is opened or made so that
its catalogue appears whole or not at all.  ``rehearse record`` only reads its options
and reports.
"""

from __future__ import annotations

import json
import os
import shutil
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ..footage import FootageStats, read_footage
from ..library import LibraryError, StepLibrary
from ..library.folder import clips_folder
from ..library.footage import import_video_take
from ..library.steps import CATALOGUE, RECORDING_DIR
from ..music.click import with_count_in
from ..music.timeline import TempoMap
from . import metronome
from .camera import (
    attach_take_footage,
    open_camera,
    start_take_clock,
    take_camera,
    take_footage_folder,
    video_header_path,
    video_spans,
)
from .recorder import Progress, RecordedTake, Recorder, RecordError, take_clock
from .recovery import recover_pending
from .take_log import hold

SCRATCH_PREFIX = ".new-catalogue-"
SCRATCH_STALE_S = 600.0  # making a catalogue takes milliseconds: a scratch folder this old was left by a crash


def _sweep_scratch(root: Path) -> None:
    """Remove the scratch folders of catalogue creations a crash cut off (older than :data:`SCRATCH_STALE_S`;
    a younger one may be another program's, making the library right now)."""
    try:
        old = [p for p in root.glob(f"{SCRATCH_PREFIX}*")
               if p.is_dir() and not p.is_symlink() and time.time() - p.stat().st_mtime > SCRATCH_STALE_S]
    except OSError:
        return
    for p in old:
        shutil.rmtree(p, ignore_errors=True)


def open_or_create_library(library: str | Path, *, recover: bool = True) -> StepLibrary:
    """The step library at ``library``, made first if there is none; its catalogue appears whole or not at all.

    SQLite makes a new catalogue as a 0-byte file and then writes its tables: a kill -9 or a full disk in
    between would leave a catalogue every later command refuses as damaged.  So a new one is made in a
    temporary folder inside ``library`` and linked into place only once it holds the library's tables (a
    crash leaves that folder behind, nothing else).  ``recover``: first import the takes a crash left
    (:func:`~rehearse.record.recovery.recover_pending`, handed to :meth:`StepLibrary.open`).
    """
    root = Path(library)
    target = root / CATALOGUE
    _sweep_scratch(root)
    if not target.exists():
        root.mkdir(parents=True, exist_ok=True)
        scratch = Path(tempfile.mkdtemp(prefix=SCRATCH_PREFIX, dir=root))
        try:
            try:
                StepLibrary.create(scratch).close()  # closed: SQLite's -wal is folded into the file and removed
            except LibraryError as exc:  # e.g. a full disk: named as the library's folder, where it was asked for
                raise LibraryError(str(exc).replace(str(scratch), str(root))) from None
            clips_folder(root).mkdir(exist_ok=True)
            try:
                os.link(scratch / CATALOGUE, target)  # never over a catalogue another program made meanwhile
            except FileExistsError:
                pass
            except OSError:  # a file system without hard links
                os.rename(scratch / CATALOGUE, target)
            _fsync_folder(root)
        finally:
            shutil.rmtree(scratch, ignore_errors=True)
    return StepLibrary.open(root, recover=recover_pending if recover else None)


def _fsync_folder(folder: Path) -> None:
    """Put ``folder``'s entries (a file just linked in) on the disk too (a power cut after it keeps them)."""
    fd = os.open(folder, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def import_into_library(take: RecordedTake, library: str | Path, annotations=None,
                        footage: str | Path | None = None) -> list:
    """Cut ``take`` into measures and add it to the step library at ``library`` (created if new); with
    ``footage`` (the take's camera footage folder), each clip gets its measures of video beside it."""
    lib = open_or_create_library(library)
    try:
        clips = lib.import_take(take.motion, take.tempo_map, take.take_start_s, annotations, name=take.name,
                                clock=take_clock(take))
        if footage is not None and clips:
            attach_take_footage(lib, clips[0].take, Path(footage), float(take.header.get("clicks_shift_s", 0.0)))
        return clips
    finally:
        lib.close()


# -- a take -------------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class TakeSetup:
    """What a take is recorded with: its log, name and song, the count-in and measures, the stream's latency
    (s) and clock (``receive`` or ``source``), how often the log is flushed (s), the annotations' text, and how
    long after the start the count-in begins (``ready_s``) when no outside clock starts it."""

    log_path: Path
    take: str
    tempo_map: TempoMap
    count_in: int = 1
    measures: int | None = None
    latency_s: float = 0.0
    clock: str = "receive"
    stream: dict = field(default_factory=dict)
    flush_s: float = 0.01
    annotate: str = ""
    ready_s: float = 1.0


@dataclass
class TakeRun:
    """A take as it ended: the take, the receiver's and the camera's figures, the recorder (holding the log
    until :meth:`Recorder.release`), the count-in's start ``t0`` (s, wall clock) and what went wrong on the way."""

    take: RecordedTake
    stats: Any
    camera_stats: FootageStats | None
    recorder: Recorder
    t0: float
    warnings: list[str]


def record_take(setup: TakeSetup, receiver: Any, skeleton: Any, frame_time: float, click: Any, *,
                external: Any = None, simulate: Callable[[], Any] | None = None,
                camera: Callable[[], Any] | None = None,
                progress: Callable[[Progress], None] | None = None) -> TakeRun:
    """Record one take from ``receiver`` to ``click``: the camera (``camera()`` opens a
    :class:`~rehearse.record.camera.CameraRecording`) first, as a stream opens slowly; then the click's port; the count-in starts on the outside
    clock ``external`` (its first beats) or ``setup.ready_s`` from now, with the simulated dancer
    ``simulate()`` gives, if any.  Every port is closed again whatever fails (``receiver`` and ``external``
    too).  The take is put on the line through all of a drum machine's clicks when ``external`` heard them."""
    recorder = sim = camera_stats = filming = None
    try:
        if camera is not None:
            filming = camera()
            filming.start()
        click.open()  # the port exists from now on, so it can be connected before the count-in
        recorder = Recorder(receiver, skeleton, frame_time, setup.tempo_map, log_path=setup.log_path, take=setup.take,
                            count_in=setup.count_in, measures=setup.measures, latency_s=setup.latency_s,
                            clock=setup.clock, stream=setup.stream, flush_interval=setup.flush_s,
                            annotate=setup.annotate)
        if external is not None:
            t0 = metronome.wait_for_clock(external, float(with_count_in(setup.tempo_map, setup.count_in).measure_start_s(1)))
        else:
            t0 = time.time() + setup.ready_s
        if simulate is not None:
            sim = simulate()
            sim.start(t0)  # the simulated dancer starts with the count-in
        click.start(t0)
        if filming is not None:
            start_take_clock(filming, recorder.zero_at(t0))
        take = recorder.run(t0, progress=progress)
        stats = receiver.stats
    finally:
        if filming is not None:
            camera_stats = filming.stop()
        if sim is not None:
            sim.stop()
        click.close()
        if external is not None:
            external.close()
        receiver.close()
    warnings = list(take.warnings)
    if external is not None and hasattr(external, "ready"):
        warnings += metronome.note_click_warnings(external, setup.tempo_map, setup.count_in)
        warnings += reanchor_on_clicks(take, external, t0)
    return TakeRun(take, stats, camera_stats, recorder, t0, warnings)


def reanchor_on_clicks(take: RecordedTake, src: Any, t0: float) -> list[str]:
    """Put the take on the line through all of the drum machine's clicks (the count-in's few fixed ``t0``, s);
    what it did, as a line to log (none when it could not fit them).

    The take log keeps the count-in's anchor, which is what a recovery after a crash uses.
    """
    fit = src.zero_from_all_clicks()
    if fit is None:
        return []
    mono, n = fit
    shift = mono + (time.time() - time.monotonic()) - t0
    take.take_start_s -= shift  # click 0 later than the count-in said: every frame is earlier on the song
    take.header["clicks_shift_s"] = shift
    return [f"on {n} clicks of the drum machine: the take moves {shift * 1000:+.1f} ms from the count-in's anchor"]


# -- video-only takes --------------------------------------------------------------------------------------------


def record_video_take(source: str, library: Path, take: str, tempo_map, *, count_in: int, measures: int, click,
                      latency_s: float = 0.0, fps: float | None = None, annotate: str = "", ready_s: float = 0.1,
                      show: Callable[[str], None] | None = None, camera=None) -> tuple[list, FootageStats]:
    """Record a video-only take (a camera, no suit) to ``click`` for ``measures`` measures after ``count_in`` and
    catalogue it in ``library`` as video-only clips (annotated like others, never synthesized); (clips, figures).

    ``show(line)`` is told the count-in and measure/beat as it goes.  The footage goes to
    ``LIBRARY/recording/TAKE.footage`` with ``TAKE.video.json`` beside it, held locked while recording, so a
    take a crash cut off is recovered (its whole measures) when the library next opens.
    """
    recording = Path(library) / RECORDING_DIR
    recording.mkdir(parents=True, exist_ok=True)
    log_path = recording / f"{take}.take"
    header = video_header_path(recording, take)
    if header.exists() or log_path.exists() or take_footage_folder(log_path).exists():
        raise RecordError(f"{header} exists: a take named {take!r} was recorded already; pick another --take")
    rec = take_camera(source, log_path, None, latency_s=latency_s, fps=fps,
                      camera=camera if camera is not None else open_camera(source, fps))
    rec.start()
    lock = None
    try:
        click.open()
        m1 = float(tempo_map.measure_start_s(1))
        measure1_s = float(tempo_map.measure_start_s(2)) - m1
        t0 = time.time() + ready_s
        t_zero = t0 + count_in * measure1_s - m1
        _write_video_header(header, {
            "format": "rehearse video take 1", "take": take, "tempo_map": tempo_map.to_json(), "count_in": count_in,
            "measures": measures, "annotate": annotate, "t_zero": t_zero, "latency_s": latency_s,
            "started": time.strftime("%Y-%m-%dT%H:%M:%S%z")})
        lock = hold(header)  # no one recovers a take still being recorded
        start_take_clock(rec, t_zero)
        click.start(t0)
        end = t_zero + float(tempo_map.measure_start_s(measures + 1)) + max(0.0, latency_s) + 0.1
        _show_progress(tempo_map, t0, t_zero, end, show)
    finally:
        stats = rec.stop()
        click.close()
    try:
        if stats.frames == 0:
            raise RecordError(f"camera {source}: no frame came during the take ({stats.error or 'a silent camera'}); "
                              "nothing was catalogued")
        spans, fields = video_spans(tempo_map, measures, annotate)
        with read_footage(take_footage_folder(log_path)) as footage, open_or_create_library(library) as lib:
            clips = import_video_take(lib, footage, tempo_map, take, spans, fields)
    finally:
        if lock is not None:
            os.close(lock)
    return clips, stats


def _write_video_header(header: Path, doc: dict) -> None:
    """``TAKE.video.json``, whole or not at all (a temporary file renamed): what recovery needs of the take."""
    tmp = header.with_name(header.name + ".tmp")
    tmp.write_text(json.dumps(doc), encoding="utf-8")
    os.replace(tmp, header)


def _show_progress(tempo_map: TempoMap, t0: float, t_zero: float, end: float,
                   show: Callable[[str], None] | None) -> None:
    """Until Unix time ``end``, tell ``show`` where the take is ("get ready", the count-in's beat from the first
    click at ``t0``, then measure and beat of the song, whose 0 s is ``t_zero``) each time that changes."""
    m1 = float(tempo_map.measure_start_s(1))
    measure1_s = float(tempo_map.measure_start_s(2)) - m1
    shown = ""
    while (now := time.time()) < end:
        s = now - t_zero
        if s < m1:
            per = tempo_map.meter_at_measure(1).numerator
            line = f"count-in beat {int(((s - m1) / measure1_s * per) % per) + 1}" if now >= t0 else "get ready"
        else:
            m, b = tempo_map.seconds_to_measure_beat(s)
            line = f"measure {int(m)} beat {int(b)}"
        if show is not None and line != shown:
            show(line)
            shown = line
        time.sleep(0.02)


__all__ = ["TakeRun", "TakeSetup", "import_into_library", "open_or_create_library", "reanchor_on_clicks",
           "record_take", "record_video_take"]
