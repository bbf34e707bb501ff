"""The beat-aligned recorder: mocap frames in, a take on the song's clock out.

Clocks.  Recording starts at wall time ``t_start`` (Unix seconds).  ``count_in``
measures of the first measure's length are counted in, then the song's first
measure begins, so song second ``s`` is wall time ``t_zero + s`` with
``t_zero = t_start + count_in_s - tempo_map.measure_start_s(1)``.  Each frame's
capture time is its receive time (or, with ``clock="source"``, the sender's
timetag) minus ``latency_s``, the calibrated delay between a movement and its
frame arriving.

Frames go to a :mod:`take_log <rehearse.record.take_log>` as they arrive
(``values`` = J x 7 float32 per frame: local translation xyz, rotation
quaternion wxyz in the skeleton's joint order), so a crash keeps the take;
:func:`take_from_log` turns a finished or recovered log into a
:class:`~rehearse.motion.Motion` plus its first frame's time on the song's
clock, ready for :meth:`StepLibrary.import_take`.

Why fit the frame times instead of using them one by one: receive times jitter
(network, scheduler) but the mocap system samples on a steady clock, so frame
``k`` is at ``a + k * frame_time``.  The network only ever adds delay, so ``a``
is taken from a low quantile of ``t_k - k * frame_time`` (the frames that were
least delayed), not the mean, which would carry half the jitter as bias.
Frames that never arrived are interpolated (translations linearly, rotations by
normalised linear interpolation of hemisphere-aligned quaternions).
"""

from __future__ import annotations

import errno
import math
import os
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from rehearse.drivers.osc.mocap import number_in_hindsight

from ..errors import RehearseError
from ..motion import Motion, Skeleton, format_bvh, parse_bvh
from ..motion.rotations import euler_to_matrix, matrix_to_euler, matrix_to_quaternion, quaternion_to_matrix
from ..music.timeline import TempoMap
from .retarget import RetargetError, apply_axes, fit_local_scale, fit_scale, rotations_from_positions
from .take_log import TakeLog, TakeLogWriter, hold, read_take_log

SILENCE_S = 1.0  # a source quiet this long mid-take is reported (the brief: within a second)
END_WAIT_S = 0.5  # after the last measure, how long to wait for a late sender's last frame
BACKLOG_S = 5.0  # past that wait, how long frames that arrived before the end (a busy receiver's backlog) are read on
WINDOW_S = 1.0  # a frame numbered further than this (s of frames) from where its arrival puts it is not trusted
MIN_FRAME_TIME_S, MAX_FRAME_TIME_S = 1e-4, 10.0  # 10 kHz to 0.1 Hz: any mocap stream; outside it, a damaged header


class RecordError(RehearseError):
    """A recording that cannot be made or turned into a take (one line, says why)."""


class TakeLogWriteError(RecordError):
    """The take log cannot be written (a full disk, a device gone): the take stopped; ``kept``: what was written
    before is in the log (False: the log could not even be started, and there is none)."""

    def __init__(self, message: str, kept: bool = True) -> None:
        super().__init__(message)
        self.kept = kept


# the errors of a disk that takes no more (full, over quota, gone, read-only): the take log's, as the
# recorder writes no other file while recording
_DISK_ERRNOS = frozenset({errno.ENOSPC, errno.EDQUOT, errno.EFBIG, errno.EIO, errno.EROFS})


# -- skeleton <-> joint stream ------------------------------------------------------------

def _rot_slices(sk: Skeleton, j: int) -> tuple[list[int], str]:
    cols = [sk.channel_starts[j] + i for i, c in enumerate(sk.channels[j]) if c.endswith("rotation")]
    return cols, sk.rotation_order(j)


def motion_to_joint_arrays(motion: Motion) -> tuple[list[str], np.ndarray, np.ndarray]:
    """Joint names, local translations (F x J x 3, file units) and local rotations (F x J x 4, wxyz) of a take."""
    sk, v = motion.skeleton, motion.values
    f, jn = motion.frame_count, sk.joint_count
    pos = np.broadcast_to(sk.offsets, (f, jn, 3)).copy()
    quats = np.zeros((f, jn, 4))
    quats[..., 0] = 1.0
    for j in range(jn):
        for axis, name in enumerate(("Xposition", "Yposition", "Zposition")):
            c = sk.channel_index(j, name)
            if c is not None:
                pos[:, j, axis] += v[:, c]
        cols, order = _rot_slices(sk, j)
        if cols:
            quats[:, j] = matrix_to_quaternion(euler_to_matrix(np.radians(v[:, cols]), order))
    return list(sk.names), pos, quats


def joint_arrays_to_values(sk: Skeleton, positions: np.ndarray, quats: np.ndarray) -> np.ndarray:
    """BVH channel values (F x C, degrees) from local translations and rotations in ``sk``'s joint order.

    Angles are unwrapped along time so a turn past 180 degrees does not jump by
    360 (the library interpolates channel values when it resamples).
    """
    f = positions.shape[0]
    out = np.zeros((f, sk.channel_count))
    for j in range(sk.joint_count):
        for axis, name in enumerate(("Xposition", "Yposition", "Zposition")):
            c = sk.channel_index(j, name)
            if c is not None:
                out[:, c] = positions[:, j, axis] - sk.offsets[j, axis]
        cols, order = _rot_slices(sk, j)
        if not cols:
            continue
        if len(cols) != 3 or len(set(order)) != 3:
            raise RecordError(f"joint {sk.names[j]}: only three-axis rotation channels can be recorded")
        ang = np.degrees(matrix_to_euler(quaternion_to_matrix(quats[:, j]), order))
        out[:, cols] = np.unwrap(ang, period=360.0, axis=0)
    return out


def skeleton_text(sk: Skeleton, frame_time: float) -> str:
    """The BVH HIERARCHY of ``sk`` (no frames), for a take log's header."""
    return format_bvh(Motion(sk, frame_time, np.zeros((0, sk.channel_count))))


class ChannelStream:
    """A source of BVH channel values (e.g. :class:`drivers.bvh_broadcast.BvhBroadcastReceiver`) as a joint stream.

    The recorder logs joints (translation and rotation each); this turns each
    polled batch of channel frames on ``skeleton`` into frames with
    ``positions``/``quats`` (vectorised over the batch).
    """

    def __init__(self, source, skeleton: Skeleton, frame_time: float) -> None:
        self.source = source
        self.skeleton = skeleton
        self.frame_time = frame_time

    @property
    def stats(self):
        return self.source.stats

    def poll(self, timeout: float = 0.05) -> list:
        frames = self.source.poll(timeout)
        if not frames:
            return frames
        values = np.stack([f.values for f in frames])
        _names, pos, quats = motion_to_joint_arrays(Motion(self.skeleton, self.frame_time, values))
        for f, p, q in zip(frames, pos, quats):
            f.positions, f.quats = p, q
        return frames

    def close(self) -> None:
        """Close the source (its socket)."""
        self.source.close()


# -- a log -> a take ------------------------------------------------------------------------

@dataclass
class RecordedTake:
    """A take ready for the library: ``motion`` and ``take_start_s``, its first frame on the song's clock (s)."""

    motion: Motion
    take_start_s: float
    tempo_map: TempoMap
    name: str
    received: int
    missing: int  # frames that never arrived (or arrived incomplete) and were interpolated
    log_path: Path | None = None
    recovered: bool = False  # the log was cut off by a crash
    warnings: list[str] = field(default_factory=list)
    header: dict = field(default_factory=dict)  # the take log's header (annotations given when recording began ...)


def _fill(k: np.ndarray, grid: np.ndarray, x: np.ndarray) -> np.ndarray:
    """``x`` (N x ...) known at sorted indices ``k``, linearly interpolated on ``grid`` (vectorised)."""
    flat = x.reshape(len(k), -1)
    pos = np.clip(np.searchsorted(k, grid), 1, max(len(k) - 1, 1))
    if len(k) == 1:
        return np.repeat(flat, len(grid), 0).reshape((len(grid),) + x.shape[1:])
    k0, k1 = k[pos - 1], k[pos]
    w = np.clip((grid - k0) / (k1 - k0), 0.0, 1.0)[:, None]
    return ((1 - w) * flat[pos - 1] + w * flat[pos]).reshape((len(grid),) + x.shape[1:])


def take_from_log(log: TakeLog, latency_s: float | None = None, clock: str | None = None) -> RecordedTake:
    """The take a log holds, on the song's clock.  ``latency_s``/``clock`` override what the header says."""
    h = log.header
    sk, frame_time, tmap, t_zero, name = _header_take(log)
    latency_s = _header_latency(h, log.path) if latency_s is None else latency_s
    clock = h.get("clock", "receive") if clock is None else clock
    stream = _header_stream(h, log.path)
    if clock not in ("receive", "source") or not isinstance(h.get("annotate") or "", str):
        raise RecordError(f"{log.path}: the take log's header is impossible (clock {str(clock)[:40]!r}, "
                          f"annotations {str(h.get('annotate'))[:40]!r})")
    world = stream.get("space", "local") == "world"
    jn = sk.joint_count
    if log.values.shape[1] != 7 * jn:
        raise RecordError(f"{log.path}: the take log's header is impossible ({log.values.shape[1]} values a frame "
                          f"for a skeleton of {jn} joints, which needs {7 * jn})")
    vals = log.values.reshape(len(log.index), jn, 7).astype(np.float64)
    # world: positions only, of the joints the stream gives (the rest is NaN by design)
    streamed = np.asarray(np.isfinite(vals[:, :, :3]).all(axis=2).any(axis=0))
    ok = _whole_world_frames(vals, streamed) if world else _whole_local_frames(vals)
    warnings: list[str] = []
    index = _renumbered_by_arrival(log, frame_time, warnings) if stream.get("numbered") == "arrival" else log.index
    ok &= _numbered_in_time(index, log.receive_time, frame_time, ok, warnings)
    k, order = np.unique(index[ok], return_index=True)
    vals = vals[ok][order]
    times = (log.source_time if clock == "source" else log.receive_time)[ok][order]
    one = _one_run(k, log.path, warnings)
    k, vals, times = k[one], vals[one], times[one]
    if clock == "source" and not np.isfinite(times).all():
        raise RecordError(f"{log.path}: the source sent no timetags; record with the receive clock")
    if len(k) < 2:
        raise RecordError(f"{log.path}: the take has {len(k)} frame(s); nothing to keep")
    a = _least_delay(k, times, latency_s, frame_time, warnings)
    grid = np.arange(k[0], k[-1] + 1)
    if world:
        pos, q = _fit_world_stream(sk, _fill(k, grid, vals[:, streamed, :3]), streamed, stream, log.path)
    else:
        pos, q = _local_pose(sk, k, grid, vals, stream)
    motion = Motion(sk, frame_time, joint_arrays_to_values(sk, pos, q), source=str(log.path))
    start = a + k[0] * frame_time - t_zero
    return RecordedTake(motion, start, tmap, name, int(len(k)), int(len(grid) - len(k)), log.path, log.torn, warnings,
                        dict(h))


def _header_take(log: TakeLog) -> tuple[Skeleton, float, TempoMap, float, str]:
    """The take log header's skeleton, frame time (s), tempo map, t_zero (Unix s) and take name, checked."""
    h = log.header
    try:
        sk = parse_bvh(h["skeleton"]).skeleton
        frame_time = float(h["frame_time"])
        tmap = TempoMap.from_json(h["tempo_map"])
        t_zero = float(h["t_zero"])
        name = str(h["take"])
    except (KeyError, TypeError, ValueError, OverflowError) as exc:  # OverflowError: a tempo map's tick of 1e400
        raise RecordError(f"{log.path}: the take log's header lacks what a take needs ({exc})") from None
    if not (math.isfinite(frame_time) and MIN_FRAME_TIME_S <= frame_time <= MAX_FRAME_TIME_S) \
            or not math.isfinite(t_zero):
        raise RecordError(f"{log.path}: the take log's header is impossible (frame time {frame_time!r} s, "
                          f"t_zero {t_zero!r})")
    return sk, frame_time, tmap, t_zero, name


def _whole_world_frames(vals: np.ndarray, streamed: np.ndarray) -> np.ndarray:
    """Which frames (F x J x 7) of a positions-only stream have every ``streamed`` joint's position."""
    if not streamed.any():
        return np.zeros(len(vals), bool)
    return np.isfinite(vals[:, streamed, :3]).all(axis=(1, 2))


def _whole_local_frames(vals: np.ndarray) -> np.ndarray:
    """Which frames (F x J x 7) have every joint, each with a rotation: a frame missing a joint counts as
    missing, and so does a rotation no unit quaternion is near (all zeros, 1e38), not NaN later."""
    ok = np.isfinite(vals).all(axis=(1, 2))
    with np.errstate(invalid="ignore", over="ignore"):
        ok &= (np.abs(np.linalg.norm(vals[:, :, 3:], axis=2) - 1.0) < 0.5).all(axis=1)
    return ok


def _least_delay(k: np.ndarray, times: np.ndarray, latency_s: float, frame_time: float,
                 warnings: list[str]) -> float:
    """When frame 0 was sent (s, on the log's clock), from the least-delayed frames ``k`` arriving at ``times``
    (network delay is one-sided); a warning when the frames came at another rate than ``frame_time``."""
    resid = times - latency_s - k * frame_time
    a = float(np.quantile(resid, 0.05))
    slope = float(np.polyfit(k.astype(float), times, 1)[0])
    if abs(slope - frame_time) > 0.01 * frame_time:
        warnings.append(f"frames came every {slope * 1e3:.3f} ms, not the expected {frame_time * 1e3:.3f} ms")
    return a


def _local_pose(sk: Skeleton, k: np.ndarray, grid: np.ndarray, vals: np.ndarray,
                stream: dict) -> tuple[np.ndarray, np.ndarray]:
    """Local positions and unit quaternions of frames ``k`` (F x J x 7) filled in on every frame of ``grid``,
    in the rig's units (the stream's ``scale``)."""
    pos = _fill(k, grid, vals[:, :, :3])
    q = vals[:, :, 3:].copy()
    # hemisphere-align consecutive quaternions (q and -q are one rotation) before interpolating
    flip = np.sign(np.einsum("fjc,fjc->fj", q[1:], q[:-1]))
    flip[flip == 0] = 1
    q[1:] *= np.cumprod(flip, axis=0)[..., None]
    q = _fill(k, grid, q)
    q /= np.linalg.norm(q, axis=-1, keepdims=True)
    scale = stream.get("scale", 1.0)
    if scale != 1.0:  # a sender in metres (NatNet) onto a rig in its own units
        pos = pos * (fit_local_scale(sk, pos) if scale == "auto" else float(scale))
    return pos, q


MAX_LATENCY_S = 60.0  # a calibrated delay of a minute is no mocap link: beyond it, a damaged header
MAX_SCALE = 1e6  # rig units per stream unit, and its inverse: km to mm is 1e6; 1e308 made every position infinite


def _header_latency(h: dict, path: Path) -> float:
    """The header's ``latency_s`` (s): a finite number within :data:`MAX_LATENCY_S`, else RecordError."""
    value = h.get("latency_s", 0.0)
    if isinstance(value, bool) or not isinstance(value, int | float) or not abs(value) <= MAX_LATENCY_S:
        raise RecordError(f"{path}: the take log's header is impossible (latency {str(value)[:40]!r} s)")
    return float(value)


def _header_stream(h: dict, path: Path) -> dict:
    """The header's ``stream`` (the sender's preset: space, axes, scale) checked before it shapes the take."""
    stream = h.get("stream") or {}
    bad = ""
    if not isinstance(stream, dict):
        bad = f"stream {str(stream)[:40]!r}"
    elif stream.get("space", "local") not in ("local", "world", "channels"):  # channels: a BVH broadcast's
        bad = f"space {str(stream.get('space'))[:40]!r}"
    else:
        axes, scale = stream.get("axes", ("x", "y", "z")), stream.get("scale", 1.0)
        if not (isinstance(axes, list | tuple) and len(axes) == 3 and all(isinstance(a, str) for a in axes)
                and sorted(a.lstrip("-") for a in axes) == ["x", "y", "z"] and all(a.count("-") <= 1 for a in axes)):
            bad = f"axes {str(axes)[:40]!r}"
        elif scale != "auto" and (isinstance(scale, bool) or not isinstance(scale, int | float)
                                  or not 1.0 / MAX_SCALE <= scale <= MAX_SCALE):
            bad = f"scale {str(scale)[:40]!r}"
    if bad:
        raise RecordError(f"{path}: the take log's header is impossible ({bad})")
    return stream


def _renumbered_by_arrival(log: TakeLog, frame_time: float, warnings: list[str]) -> np.ndarray:
    """The frame numbers of a stream that sends none (the header's stream says ``"numbered": "arrival"``),
    given again from every arrival time of the take (:func:`drivers.osc.mocap.number_in_hindsight`).

    Live, a frame more than a frame time late (a busy machine) was numbered one too high and every frame
    after it too: the take would run a frame late from there, with a frame filled in that was never
    dropped.  Said in ``warnings`` when it happened.  A log whose arrival times or numbers are damaged (not
    finite, going back, spanning more than a take can) keeps its numbers for the checks that follow.
    """
    index, t = log.index.astype(np.int64), log.receive_time
    if len(index) < 2 or not np.isfinite(t).all() or (np.diff(t) < 0).any() or (np.diff(index) <= 0).any() \
            or (t[-1] - t[0]) / frame_time > 1e9:
        return index
    new = number_in_hindsight(index, t, frame_time)
    fixed = int(index[-1] - new[-1])  # frames the live count took for dropped that were late
    if fixed > 0:
        warnings.append(f"{fixed} frame(s) came more than a frame late (a busy machine or network?) and were "
                        f"numbered by the frames after them, not taken for dropped")
    return new


MAX_GAP_FRAMES = 4096  # frames a take may lack in a row (34 s at 120 Hz): filling more is no take, only memory


def _one_run(k: np.ndarray, path: Path, warnings: list[str]) -> np.ndarray:
    """Which of the sorted frame numbers ``k`` make the take: the largest run without a gap of more than
    :data:`MAX_GAP_FRAMES` (frames apart from it are left out, with a warning).  RecordError when the run
    would still be mostly filled in: more than twice its frames plus that gap.

    The last bound on what interpolation allocates: a log whose receive times are damaged too (one frame at
    1970) passes the arrival-time check of :func:`_numbered_in_time` with any numbers, and two frames a
    billion apart asked for a 16 GiB grid.
    """
    cuts = np.flatnonzero(np.diff(k) > MAX_GAP_FRAMES) + 1
    runs = np.split(np.arange(len(k)), cuts)
    best = max(runs, key=len)
    if len(best) < len(k):
        warnings.append(f"{len(k) - len(best)} frame(s) more than {MAX_GAP_FRAMES} frames away from the take "
                        f"were left out")
    span = int(k[best[-1]] - k[best[0]]) + 1 if len(best) else 0
    if span > 2 * len(best) + MAX_GAP_FRAMES:
        raise RecordError(f"{path}: the take's {len(best)} frames are numbered across {span} frames: "
                          f"a damaged log, not a take to fill in")
    keep = np.zeros(len(k), bool)
    keep[best] = True
    return keep


def _numbered_in_time(index: np.ndarray, receive_time: np.ndarray, frame_time: float, ok: np.ndarray,
                      warnings: list[str]) -> np.ndarray:
    """Which frames' numbers fit their arrival times: the take's frames (a mask over all of them).

    A take whose numbers span at most twice its arrival times (in frame times)
    is left as it is.  Only a longer span is looked at, frame by frame:

    The frames of one sender lie on a line: number = rate x arrival time + c
    (network delay jitters it a little).  The stream's own rate is the median
    slope from the middle frame to every frame more than half a second away
    (robust: a few forged frames do not move it; ``1 / frame_time`` when the take
    is too short to tell).  A frame numbered further than ``WINDOW_S`` of frames,
    plus 5 % of its distance in time from the middle, off that line (a forged
    index, or one a log written before the receiver had its window kept) would
    stretch the take to billions of frames of interpolation: it is left out.
    This bounds the take, and the memory it needs, by the take's real length.
    """
    keep = np.zeros(len(index), bool)
    use = ok & np.isfinite(receive_time)
    if use.sum() < 2:
        return ok
    t, i = receive_time[use], index[use].astype(np.float64)
    if i.max() - i.min() <= 2.0 * (t.max() - t.min()) / frame_time + max(8.0, WINDOW_S / frame_time):
        return ok  # the numbers span no more than the time allows: trusted (pauses and bursts included)
    t_mid, i_mid = float(np.median(t)), float(np.median(i))
    far = np.abs(t - t_mid) > 0.5
    rate = 1.0 / frame_time
    if far.sum() >= 8:
        rate = float(np.clip(np.median((i[far] - i_mid) / (t[far] - t_mid)), 0.25 * rate, 4.0 * rate))
    allowed = max(8.0, WINDOW_S * rate) + 0.05 * np.abs(t - t_mid) * rate
    keep[use] = np.abs(i - i_mid - rate * (t - t_mid)) <= allowed
    out = int(use.sum() - keep.sum())
    if out:
        warnings.append(f"{out} frame(s) numbered far outside the take's time (a forged or restarted count) "
                        f"were left out")
    return keep


def _fit_world_stream(sk: Skeleton, streamed_pos: np.ndarray, streamed: np.ndarray, stream: dict,
                      path: Path) -> tuple[np.ndarray, np.ndarray]:
    """Local translations and rotations of ``sk`` from streamed world positions (F x S x 3, stream axes and units)."""
    world = np.full(streamed_pos.shape[:1] + (sk.joint_count, 3), np.nan)
    world[:, streamed] = apply_axes(streamed_pos, stream.get("axes", ("x", "y", "z")))
    try:
        scale = stream.get("scale", 1.0)
        world *= fit_scale(sk, world, streamed) if scale == "auto" else float(scale)
        return rotations_from_positions(sk, world, streamed)
    except RetargetError as exc:
        raise RecordError(f"{path}: {exc}") from None


def recover_take(path: str | Path, latency_s: float | None = None) -> RecordedTake:
    """The take in a log left by a crashed recording (every complete frame)."""
    return take_from_log(read_take_log(path), latency_s)


# -- recording ------------------------------------------------------------------------------

@dataclass
class Progress:
    """What the recorder shows while recording.  ``phase``: "waiting" (before the count-in), "count-in", "recording";
    ``measure``/``beat`` on the song (the count-in's measures are 0, -1, ... counting back from measure 1)."""

    phase: str
    measure: int
    beat: float
    frames: int
    dropped: int
    bad_packets: int
    warning: str = ""

    def line(self) -> str:
        where = {"count-in": f"count-in beat {int(self.beat)}", "waiting": "get ready"}.get(
            self.phase, f"measure {self.measure} beat {int(self.beat)}")
        w = f"  !! {self.warning}" if self.warning else ""
        return f"{where:<22} {self.frames:7d} frames  {self.dropped:5d} dropped  {self.bad_packets:5d} bad{w}"


class Recorder:
    """Records ``measures`` of ``tempo_map`` (after ``count_in`` measures) from a mocap receiver.

    ``receiver`` needs ``poll(timeout) -> frames`` (``index``, ``receive_time``,
    ``source_time``, ``positions``, ``quats``) and ``stats`` (``dropped``,
    ``junk``...), as :class:`drivers.osc_mocap.MocapReceiver` has, with joints
    in ``skeleton``'s order.
    """

    def __init__(self, receiver, skeleton: Skeleton, frame_time: float, tempo_map: TempoMap, *,
                 log_path: str | Path, take: str, count_in: int = 1, measures: int | None = None,
                 latency_s: float = 0.0, clock: str = "receive", stream: dict | None = None,
                 flush_interval: float = 0.05, annotate: str = "") -> None:
        if clock not in ("receive", "source"):
            raise RecordError(f"clock must be 'receive' or 'source', not {clock!r}")
        if count_in < 0:
            raise RecordError("count-in must be zero or more measures")
        self.receiver = receiver
        self.skeleton = skeleton
        self.frame_time = frame_time
        self.tempo_map = tempo_map
        self.measures = measures or tempo_map.measure_count
        if not 1 <= self.measures <= tempo_map.measure_count:
            raise RecordError(f"the song has {tempo_map.measure_count} measures; cannot record {self.measures}")
        self.log_path = Path(log_path)
        self.take = take
        self.count_in = count_in
        self.latency_s = latency_s
        self.clock = clock
        if not 0 < flush_interval <= 0.1:
            raise RecordError(f"flush interval {flush_interval * 1000:g} ms: a crash may lose at most 100 ms; use 1-100")
        self.flush_interval = flush_interval
        self.annotate = annotate  # the --annotate text, kept in the header so a recovered take gets it too
        self._lock: int | None = None
        self.stream = dict(stream or {})  # the sender's preset: space, axes, scale (drivers.osc_mocap.Preset.describe)
        m1 = float(tempo_map.measure_start_s(1))
        self.measure1_s = float(tempo_map.measure_start_s(2)) - m1
        self.count_in_s = count_in * self.measure1_s
        self.song_start_s = m1
        self.song_end_s = float(tempo_map.measure_start_s(self.measures + 1))
        self.t_zero = math.nan

    def _header(self) -> dict:
        return {"format": "rehearse take log 1", "take": self.take, "frame_time": self.frame_time,
                "tempo_map": self.tempo_map.to_json(), "skeleton": skeleton_text(self.skeleton, self.frame_time),
                "joints": list(self.skeleton.names), "values": 7 * self.skeleton.joint_count,
                "layout": "per joint: tx ty tz qw qx qy qz", "t_zero": self.t_zero, "count_in": self.count_in,
                "measures": self.measures, "latency_s": self.latency_s, "clock": self.clock, "stream": self.stream,
                "annotate": self.annotate, "started": time.strftime("%Y-%m-%dT%H:%M:%S%z")}

    def _where(self, now: float) -> tuple[str, int, float]:
        s = now - self.t_zero
        if s < self.song_start_s:
            # count-in measures have measure 1's length and meter; before them (waiting to start) too
            per = self.tempo_map.meter_at_measure(1).numerator
            beats_in = (s - self.song_start_s) / self.measure1_s * per
            phase = "count-in" if s >= self.song_start_s - self.count_in_s else "waiting"
            return phase, int(np.floor(beats_in / per)) + 1, 1 + beats_in % per
        m, b = self.tempo_map.seconds_to_measure_beat(s)
        return "recording", int(m), float(b)

    def zero_at(self, start_time: float) -> float:
        """The Unix time of song second 0 for a take started (count-in's first beat) at Unix time ``start_time``."""
        return start_time + self.count_in_s - self.song_start_s

    def run(self, start_time: float | None = None, progress: Callable[[Progress], None] | None = None,
            should_stop: Callable[[], bool] | None = None, progress_every: float = 0.1) -> RecordedTake:
        """Record now (or from wall time ``start_time``) to the end of the last measure; returns the take."""
        t_start = time.time() if start_time is None else start_time
        self.t_zero = self.zero_at(t_start)
        # the last frames in flight: two frame times, and 50 ms for a sender or a loaded machine running late
        t_end = self.t_zero + self.song_end_s + self.latency_s + 2 * self.frame_time + 0.05
        rx = self.receiver
        jn = self.skeleton.joint_count
        try:
            return self._record(t_end, rx, jn, progress, should_stop, progress_every)
        except OSError as exc:
            self.release()
            if exc.errno not in _DISK_ERRNOS:
                raise
            # the frames written before stay in the log (the last record, if cut short, is dropped on reading)
            raise TakeLogWriteError(f"{self.log_path}: cannot write the take log: {exc.strerror}; the take stopped "
                                    f"{max(0.0, time.time() - t_start):.1f} s in, and what was written before is "
                                    f"kept in the log") from None
        except BaseException:
            self.release()  # the log stays for recovery: whoever opens the library next takes it in
            raise

    def release(self) -> None:
        """Let go of the take log (once the take is in the library): until then recovery leaves it alone."""
        if self._lock is not None:
            os.close(self._lock)
            self._lock = None

    def __del__(self) -> None:
        if getattr(self, "_lock", None) is not None:
            self.release()

    def _record(self, t_end, rx, jn, progress, should_stop, progress_every) -> RecordedTake:
        last_frame = last_read = time.time()  # the last frame's arrival, and when frames were last read
        next_progress = 0.0
        warned = ""
        gaps: list[str] = []
        try:
            writer = TakeLogWriter(self.log_path, self._header(), self.flush_interval)
        except OSError as exc:  # e.g. a full disk: a log whose header was cut short holds no frame, so it goes
            if isinstance(exc, FileExistsError) or exc.errno not in _DISK_ERRNOS:
                raise  # (someone else's log is never touched)
            self.log_path.unlink(missing_ok=True)
            raise TakeLogWriteError(f"{self.log_path}: cannot start the take log: {exc.strerror}; nothing was "
                                    f"recorded", kept=False) from None
        with writer as log:
            self._lock = hold(self.log_path)  # no one recovers a take that is still being recorded
            frames: list = []
            while True:
                now = time.time()
                # the end: a frame from past the last measure is in (a slow sender's may come late: wait up
                # to half a second more for it; then read on while polls still bring frames that arrived before
                # the end, which a busy receiver has queued: the UDP receiver dates them by arrival), or the
                # caller stops us
                if now >= t_end:
                    waited = now >= t_end + END_WAIT_S and (not frames or now >= t_end + END_WAIT_S + BACKLOG_S)
                    if last_frame >= t_end or waited:
                        break
                if should_stop is not None and should_stop():
                    break
                frames = rx.poll(min(0.02, max(0.005, t_end - now)))
                if frames:
                    _append_frames(log, frames, jn)
                    if warned:  # the source came back: say for how long it was gone
                        gaps.append(f"no frames from the source for {now - last_read:.1f} s "  # the warning's clock
                                    f"(until {time.strftime('%H:%M:%S', time.localtime(now))})")
                    last_frame = frames[-1].receive_time
                    last_read = now
                    warned = ""
                log.tick()
                now = time.time()
                # silence is nothing read (a backlog read late has old arrival times, and is no silence)
                if now - last_read > SILENCE_S and now - self.t_zero > self.song_start_s - self.count_in_s:
                    warned = f"no frames from the source for {now - last_read:.1f} s"
                if progress is not None and now >= next_progress:
                    phase, m, b = self._where(now)
                    st = rx.stats
                    bad = st.junk + st.unknown_address + st.bad_arguments + st.unknown_joint
                    progress(Progress(phase, m, b, log.frames, st.dropped, bad, warned))
                    next_progress = now + progress_every
        take = take_from_log(read_take_log(self.log_path))
        take.warnings.extend(gaps + ([warned + " at the end of the take"] if warned else []))
        take.warnings.extend(receiver_warnings(rx))
        return take


def _append_frames(log: TakeLogWriter, frames: list, jn: int) -> None:
    """Write the received ``frames`` (each ``jn`` joints' positions and quaternions) to the take log at once."""
    n = len(frames)
    vals = np.empty((n, jn, 7), np.float32)
    for i, f in enumerate(frames):
        vals[i, :, :3] = f.positions
        vals[i, :, 3:] = f.quats
    log.append_many(np.array([f.index for f in frames]), np.array([f.receive_time for f in frames]),
                    np.array([f.source_time for f in frames]), vals.reshape(n, -1))


def receiver_warnings(rx) -> list[str]:
    """What the receiver's guards did in a take, one line each: its frame-number window (frames rejected, a
    sender that restarted its count; ``rx.stats``) and a TCP receiver's bounds (connections refused, idle
    ones closed)."""
    lines = []
    stats = getattr(rx, "stats", None)
    rejected, restarted = getattr(stats, "rejected", 0), getattr(stats, "restarted", 0)
    if rejected:
        lines.append(f"{rejected} frame(s) rejected: numbered far outside what the clock allows (forged?)")
    if restarted:
        lines.append(f"the sender restarted its frame count {restarted} time(s); the take went on by arrival time")
    refused, idle = getattr(rx, "refused", 0), getattr(rx, "idle_closed", 0)
    if refused:
        lines.append(f"{refused} TCP connection(s) refused: {rx.max_connections} were open (--max-connections)")
    if idle:
        lines.append(f"{idle} TCP connection(s) closed after sending nothing for {rx.idle_timeout_s:g} s "
                     "(--idle-timeout)")
    return lines


def take_clock(take: RecordedTake, recovered: bool = False) -> dict:
    """How a recorded take was put on the song's clock, for the library's provenance."""
    clock = {"recorded": True, "take_start_s": take.take_start_s, "missing_frames": take.missing,
             "latency_s": take.header.get("latency_s", 0.0), "stream": take.header.get("stream", {})}
    if recovered:
        clock["recovered"] = True
    return clock
