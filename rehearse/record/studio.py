"""The simulated studio: a real clip streamed as a mocap sender would stream it, recorded to a click.

:func:`clip_stream` turns a :class:`~rehearse.motion.Motion` into what a given
preset's sender would put on the wire (stream joint names and values, in the
stream's axes and units), for :class:`drivers.sim_studio.SimStudio`.
:func:`demo_take` records a short take through it into a library (the demo's
recording stage).
"""

from __future__ import annotations

import shutil
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from rehearse.drivers.osc_mocap import MocapReceiver
from rehearse.drivers.sim_studio import SimSettings, SimStudio

from ..config import BUNDLED_DATA
from ..footage import FootageStats
from ..motion import Motion, forward_kinematics, read_bvh, write_bvh
from ..music.timeline import TempoMap
from .camera import SimulatedTakeCamera
from .metronome import Click, click_events
from .recorder import RecordedTake, Recorder, motion_to_joint_arrays
from .recovery import RECORDING_DIR
from .retarget import unapply_axes
from .session import import_into_library
from .take_log import read_take_log


def clip_stream(motion: Motion, preset=None, stream_units: float = 1.0
                ) -> tuple[list[str], np.ndarray, np.ndarray | None]:
    """Stream joint names, values (F x S x 3) and rotations (F x S x 4 w x y z, None for positions-only).

    ``preset`` is a :class:`drivers.osc_mocap.Preset` (None: the rehearse
    scheme, local translation and rotation per joint).  ``stream_units`` is the
    skeleton's units per stream unit (e.g. 100/2.54 ... for a rig in inches
    and a sender in metres), so a recording has a scale to find.
    """
    names, pos, quats = motion_to_joint_arrays(motion)
    if preset is None or preset.frames == "rehearse":
        return names, pos, quats
    # the receiver's own map, stream name -> rig joint (PresetError when it maps none of them)
    pairs = [(s, j) for s, j in preset.joint_map(motion.skeleton.names).items() if j is not None]
    stream_names, idx = [s for s, _ in pairs], [j for _, j in pairs]
    if preset.space == "local":
        return stream_names, pos[:, idx] / stream_units, quats[:, idx]
    world = forward_kinematics(motion).positions
    return stream_names, unapply_axes(world[:, idx], preset.axes, stream_units), None


def demo_take(library_dir: Path, out_dir: Path, *, bpm: float = 200.0, measures: int = 2,
              latency_s: float = 0.030, jitter_s: float = 0.004, drop: float = 0.01, camera: bool = True) -> str:
    """Record a short take through the simulated studio into ``library_dir``; one line saying how it went.

    The simulated dancer is the bundled CMU walk (120 Hz), streamed over OSC on
    loopback in the rehearse scheme with ``latency_s`` delay, ``jitter_s``
    jitter and ``drop`` lost frames, to a simulated click (one measure of
    count-in, then ``measures`` of 4/4 at ``bpm``); the latency is taken off as
    a calibration would.  Writes ``out_dir/demo-take.bvh`` (the whole take) and
    ``out_dir/demo-click.txt`` (each click's scheduled and sent time).  About
    ``(measures + 1) * 240 / bpm`` seconds (3.6 s by default; the take must stay
    shorter than the 4.4 s clip, whose loop back to its start is a jump the
    library would cut out).  With ``camera`` (and ffmpeg), a simulated network camera
    (:class:`rehearse.record.camera.SimulatedTakeCamera`) films the take beside the mocap and
    each clip gets its video; the line says how far the stamps were from the frames' capture.
    """
    library_dir, out_dir = Path(library_dir), Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    clip = read_bvh(BUNDLED_DATA / "bvh" / "cmu_12_01_walk.bvh")
    tempo_map = TempoMap.constant(bpm, (4, 4), measures)
    log_dir = library_dir / RECORDING_DIR
    log_dir.mkdir(parents=True, exist_ok=True)
    name = _free_take_name(log_dir)
    click = Click("sim", tempo_map, 1, measures)
    cam = SimulatedTakeCamera(log_dir / f"{name}.take") if camera and shutil.which("ffmpeg") else None
    run = _record_simulated(clip, tempo_map, click, log_dir / f"{name}.take", name, cam,
                            SimSettings(latency=latency_s, jitter=jitter_s, drop=drop, seed=11))
    take, rec = run.take, run.rec
    try:
        clips = import_into_library(take, library_dir, footage=cam.folder if cam is not None else None)
    finally:
        rec.release()
    log = read_take_log(rec.log_path)
    truth = run.sim.start_time + int(log.index.min()) * clip.frame_time - rec.t_zero
    error_frames = abs(take.take_start_s - truth) / clip.frame_time
    write_bvh(take.motion, out_dir / "demo-take.bvh")
    sent = _write_click_log(out_dir / "demo-click.txt", tempo_map, measures, run.t0, click)
    filmed = "; not filmed: ffmpeg is missing (it serves the simulated camera)" if camera and cam is None else ""
    if cam is not None and run.cam_stats is not None:
        filmed = _filmed_line(cam, run.cam_stats)
    return (f"{name}: {take.received} frames, {run.dropped} dropped ({take.missing} filled in), {len(clips)} measures "
            f"cut into {library_dir}, alignment error {error_frames:.2f} frames "
            f"(latency {latency_s * 1000:.0f} ms, jitter {jitter_s * 1000:.0f} ms, {sent} clicks){filmed}")


def _free_take_name(log_dir: Path) -> str:
    """``demo-take``, or ``demo-take-N`` for the first N whose take log is not in ``log_dir`` yet."""
    name, n = "demo-take", 1
    while (log_dir / f"{name}.take").exists():
        n += 1
        name = f"demo-take-{n}"
    return name


@dataclass
class _SimulatedRun:
    """What one simulated recording leaves: the take, the recorder (to release) and what measured it."""

    take: RecordedTake
    rec: Recorder
    sim: SimStudio
    t0: float  # Unix s: the count-in's first click
    dropped: int  # frames the simulated network lost
    cam_stats: FootageStats | None


def _record_simulated(clip: Motion, tempo_map: TempoMap, click: Click, log_path: Path, name: str,
                      cam: SimulatedTakeCamera | None, settings: SimSettings) -> _SimulatedRun:
    """Stream ``clip`` from the simulated studio to a receiver and record it to ``click`` (one measure of
    count-in), filmed by ``cam`` if given; the dancer, the click and the camera start together."""
    names, pos, quats = clip_stream(clip)
    cam_stats = None
    with MocapReceiver(names) as rx:
        sim = SimStudio(names, pos, quats, clip.frame_time, port=rx.port, settings=settings)
        rec = Recorder(rx, clip.skeleton, clip.frame_time, tempo_map, log_path=log_path,
                       take=name, count_in=1, latency_s=settings.latency)
        t0 = time.time() + 0.1
        sim.start(t0)  # the dancer starts on the count-in's first click
        click.start(t0)
        if cam is not None:
            cam.start_clock(rec.zero_at(t0))
        try:
            take = rec.run(t0)
        finally:
            if cam is not None:
                cam_stats = cam.stop()
            sim.stop()
            click.close()
        dropped = rx.stats.dropped
    return _SimulatedRun(take, rec, sim, t0, dropped, cam_stats)


def _write_click_log(path: Path, tempo_map: TempoMap, measures: int, t0: float, click: Click) -> int:
    """Each click's scheduled and sent time (and lateness) to ``path``; returns how many were sent."""
    planned = [t for t, m in click_events(tempo_map, 1, measures, t0) if m[0] == 0x99]
    sent = [t for t, m in click.sent if m[0] == 0x99]
    path.write_text(
        "# click: scheduled and sent (Unix s), lateness (ms)\n"
        + "".join(f"{a:.6f} {b:.6f} {(b - a) * 1000:.2f}\n" for a, b in zip(planned, sent)), encoding="utf-8")
    return len(sent)


def _filmed_line(cam: SimulatedTakeCamera, stats: FootageStats) -> str:
    """What the simulated camera recorded and how far its stamps were from the frames' capture."""
    errors = cam.stamp_errors()
    return (f"; camera {stats.frames} frames ({stats.late} late), each clip's video beside it, stamps "
            f"{np.nanmedian(errors) * 1000:.0f} ms after capture (ffmpeg's pipeline, which calibrate-latency "
            f"takes off), spread {(np.nanmax(errors) - np.nanmin(errors)) * 1000:.0f} ms")
