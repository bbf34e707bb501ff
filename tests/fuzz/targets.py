"""The parsers `make fuzz` drives (tests/fuzz/run.py) and the crash replay re-runs, with their seeds.

Each target takes the raw bytes of one file (or one datagram, or a stream's bytes) and does
what a command does with it (read, and the first use that sizes work from what was read);
the only exceptions it may raise are the parser's documented errors (:data:`DOCUMENTED`).
Anything else is a crash.  File parsers: ``bvh``, ``midi``, ``toml``, ``show`` and
``takelog`` (a recording's crash-safe log, as recovery reads it); wire formats: ``osc``
(mocap over OSC, UDP and TCP), ``bvhstream`` (the Axis Neuron BVH broadcast, text and
binary) and ``control`` (one OSC datagram to ``cues run --control``, dispatched to a live
player).  :data:`STRUCTURED` holds, for the binary formats, a mutation that rewrites one
well-formed input's header fields and counts with hostile values (length fields and CRCs
kept consistent, so the input gets past the framing to the code behind it).
"""

from __future__ import annotations

import atexit
import functools
import json
import math
import os
import random
import re
import shutil
import struct
import tempfile
import time
import zlib
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path

import numpy as np

from rehearse.config import DEFAULT_PATH, MOCAP_PRESETS, ConfigError, config_from_text
from rehearse.cues import CueError
from rehearse.cues.clocks import InternalClock
from rehearse.cues.headless import DEMO_OUTPUTS, DEMO_RIG, control_command, default_demo_cues, show_context
from rehearse.cues.looks import load_rig
from rehearse.cues.outputs import parse_outputs
from rehearse.cues.player import Player
from rehearse.drivers.bvh_broadcast import (
    BvhBroadcastError,
    BvhFrameParser,
    encode_binary_frame,
    encode_frame,
    parse_binary_frame,
)
from rehearse.drivers.osc.codec import OscDecodeError
from rehearse.drivers.osc.codec import encode_message as osc_out_message
from rehearse.drivers.osc.control import ControlPolicy, ControlRefused, parse_control
from rehearse.drivers.osc_mocap import (
    MAX_DATAGRAM,
    FrameAssembler,
    OscMocapDecodeError,
    PresetAssembler,
    StreamDecoder,
    decode_packet,
    encode_bundle,
    encode_frame_bundle,
    encode_message,
    encode_preset_frame,
    load_preset,
    slip_encode,
    unix_to_timetag,
)
from rehearse.library.annotations import AnnotationError, parse_annotations
from rehearse.motion import forward_kinematics, read_bvh
from rehearse.motion.bvh import BVHError, parse_bvh
from rehearse.motion.kinematics import skeleton_height, up_axis
from rehearse.motion.resample import ResampleError, resample
from rehearse.music.midifile import MidiFileError, song_from_bytes
from rehearse.music.tempofile import TempoFileError, tempo_map_from_toml
from rehearse.music.timeline import TempoMap
from rehearse.record.recorder import Recorder, RecordError, motion_to_joint_arrays, recover_take, take_clock
from rehearse.record.studio import clip_stream
from rehearse.record.take_log import MAGIC as TAKE_MAGIC
from rehearse.record.take_log import TakeLogError, TakeLogWriter
from rehearse.show.cues import CueList
from rehearse.show.document import Group, ShowError, dumps_show, loads_show, new_show
from rehearse.show.model import steps_from_json

DATA = Path(__file__).resolve().parents[2] / "rehearse" / "data"
CRASHES = Path(__file__).resolve().parent / "crashes"
EXTENSIONS = {"bvh": "bvh", "midi": "mid", "toml": "toml", "show": "json", "takelog": "take", "osc": "osc",
              "bvhstream": "stream", "control": "osc"}

DOCUMENTED: dict[str, tuple[type[BaseException], ...]] = {
    "bvh": (BVHError, ResampleError),
    "midi": (MidiFileError,),
    "toml": (TempoFileError, ConfigError),
    "show": (ShowError,),
    "takelog": (TakeLogError, RecordError),
    "osc": (OscMocapDecodeError,),
    "bvhstream": (BvhBroadcastError,),
    "control": (ControlRefused, OscDecodeError, CueError),
}


def _utf8(data: bytes, error: type[Exception], name: str) -> str:
    """The text as rehearse.files.read_text gives it: UTF-8, or the parser's error naming the byte."""
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise error(f"{name}: byte {exc.start}: not UTF-8 text") from None


def run_bvh(data: bytes) -> None:
    """`bvh info` and `bvh convert --fps 100`: read, estimate up axis and height, resample."""
    m = parse_bvh(data, "fuzz.bvh", lenient=True)
    if m.frame_count:
        up = up_axis(m)
        skeleton_height(m, up)
        resample(m, 100.0)


def run_midi(data: bytes) -> None:
    """`timeline song.mid`: read the song, list its measures and place its end in seconds.

    (Not ``grid()``: its per-measure loop, ~0.35 ms a measure, is the timeline's cost, not the reader's.)"""
    tm = song_from_bytes(data, "fuzz.mid").tempo_map
    len(tm.measures)
    tm.ticks_to_seconds(tm.end_tick)


def run_toml(data: bytes) -> None:
    """The text as a tempo file (`timeline song.tempo.toml`) and as a configuration (`--config`); read when
    either reads it, else the tempo file's error."""
    text = _utf8(data, TempoFileError, "fuzz.toml")
    try:
        len(tempo_map_from_toml(text, "fuzz.toml").measures)
    except TempoFileError:
        config_from_text(text, "fuzz.toml")  # a ConfigError (documented too) when neither reads it
        return


def run_show(data: bytes) -> None:
    """`show check show.json`: parse, migrate and validate."""
    loads_show(_utf8(data, ShowError, "fuzz.json"), "fuzz.json")


# -- a recording's take log, as recovery reads it ---------------------------------------------------------------

def scratch_dir(pid: int) -> Path:
    """Process ``pid``'s scratch folder (in memory where there is /dev/shm): ``read_take_log`` reads a path."""
    return Path("/dev/shm" if os.path.isdir("/dev/shm") else tempfile.gettempdir()) / f"rehearse-fuzz-{pid}"


def _scratch_file(name: str) -> Path:
    """A file of this process's own (a worker's fork gets a new one); the folder goes when the process ends
    (or, for a worker killed after a hang, when the harness restarts it: :func:`scratch_dir`)."""
    d = scratch_dir(os.getpid())
    if not d.is_dir():
        d.mkdir()
        atexit.register(shutil.rmtree, d, True)
    return d / name


def run_takelog(data: bytes) -> None:
    """Recovery of an interrupted take (`rehearse.record.recovery`): read the log, make the take on the song's
    clock (fit the frame times, fill the gaps, joints to BVH channels), its annotations, its clock record, and
    where it lands on the song (the measures the library cuts it into)."""
    path = _scratch_file("fuzz.take")
    path.write_bytes(data)
    take = recover_take(path)
    take_clock(take, recovered=True)
    text = (take.header or {}).get("annotate") or ""
    if text:  # as recovery does with it: a RehearseError is noted against the log, which is kept
        try:
            parse_annotations(text)
        except AnnotationError as exc:
            raise RecordError(f"{path}: not recoverable: {exc}") from None
    tm, motion = take.tempo_map, take.motion
    assert motion.frame_count == take.received + take.missing and np.isfinite(motion.values).all(), "take values"
    end = take.take_start_s + motion.frame_count * motion.frame_time
    if math.isfinite(take.take_start_s):
        tm.seconds_to_measure_beat(max(take.take_start_s, 0.0))
        tm.seconds_to_measure_beat(max(end, 0.0))


@functools.cache
def _walk():
    """The bundled CMU walk (31 joints, 96 channels, 120 Hz): the real rig every wire-format seed streams."""
    return read_bvh(DATA / "bvh" / "cmu_12_01_walk.bvh")


@functools.cache
def _walk_joints() -> tuple[list[str], np.ndarray, np.ndarray]:
    """The walk as a joint stream: names, local translations (F x J x 3), rotations (F x J x 4 w x y z)."""
    return motion_to_joint_arrays(_walk())


@functools.cache
def _walk_stream(preset: str) -> tuple[list[str], np.ndarray, np.ndarray | None]:
    """The walk as ``preset``'s sender streams it (stream names, values, rotations or None), in metres."""
    return clip_stream(_walk(), _presets()[preset], 100.0 if preset != "osceleton" else 1.0)


def _take_log(frames: int, stream: dict | None = None, world: list[str] | None = None, cut: int = 0,
              source_clock: bool = False) -> bytes:
    """A take log as the recorder writes it: ``frames`` frames of the walk (local joints, or with ``world`` the
    world positions of those stream joints, NaN elsewhere, as a preset's positions-only stream logs them) on a
    4/4 song at 120 bpm, at the clip's rate with a little network jitter; ``cut`` bytes torn off the end."""
    clip = _walk()
    rec = Recorder(None, clip.skeleton, clip.frame_time, TempoMap.constant(120, (4, 4), 4),
                   log_path="unused.take", take="walk", count_in=1, latency_s=0.012,
                   clock="source" if source_clock else "receive", stream=stream, annotate="1-2=step:chassé,foot:L; 3=step:walk")
    t_zero = 1_766_000_000.0
    rec.t_zero = t_zero
    _, pos, q = motion_to_joint_arrays(clip)
    vals = np.concatenate([pos, q], axis=2)[:frames]
    if world is not None:
        fk = forward_kinematics(clip).positions[:frames] / 100.0  # the stream in metres
        vals = np.full_like(vals, np.nan)
        for name in world:
            j = clip.skeleton.index(name)
            vals[:, j, :3] = fk[:, j]
    jitter = np.random.default_rng(16).uniform(0.0, 0.004, frames)
    path = _scratch_file("seed.take")
    path.unlink(missing_ok=True)
    with TakeLogWriter(path, rec._header()) as log:
        k = np.arange(frames)
        log.append_many(k + 40, t_zero + 1.0 + k * clip.frame_time + jitter, t_zero + 1.0 + k * clip.frame_time,
                        vals.reshape(frames, -1).astype(np.float32))
    data = path.read_bytes()
    path.unlink()
    return data[:len(data) - cut]


def _take_log_parts(data: bytes) -> tuple[dict, list[list]] | None:
    """(header, records as [index, receive, source, values..., crc]) of a well-formed log, else None."""
    if data[:8] != TAKE_MAGIC or len(data) < 12:
        return None
    (hlen,) = struct.unpack_from("<I", data, 8)
    try:
        header = json.loads(data[12:12 + hlen])
        n = int(header["values"])
    except (ValueError, KeyError, TypeError, RecursionError):
        return None
    if not isinstance(header, dict) or not 1 <= n <= 4096:
        return None
    rec = struct.Struct(f"<IIdd{n}fI")
    body = data[12 + hlen:]
    records = [list(rec.unpack_from(body, k * rec.size)) for k in range(len(body) // rec.size)]
    return header, records


HOSTILE_JSON = [0, -1, 1, 2, 7, 2**31 - 1, 2**32, 2**63, 10**30, 1e308, -1e308, 5e-324, 1e-9, float("nan"),
                float("inf"), -float("inf"), None, True, "", "x", [], {}, [1, 2], {"a": 1}, "9" * 400]
HOSTILE_FLOATS = [0.0, -0.0, 1.0, -1.0, 5e-324, 1e-300, 1e9, 1e18, 1e308, -1e308, float("nan"), float("inf"),
                  -float("inf"), 3.4e38, -3.4e38, 2.0**31, 1_766_000_000.0]


def _hostile_tempo_map(rng: random.Random, tm: dict) -> dict:
    tm = json.loads(json.dumps(tm))
    where = rng.choice(["tempos", "meters", "end_tick", "ticks_per_beat", "offset_s"])
    if where in ("tempos", "meters") and tm.get(where):
        entry = rng.choice(tm[where])
        key = rng.choice(sorted(entry))
        entry[key] = rng.choice(HOSTILE_JSON)
        if rng.random() < 0.3:
            tm[where] = tm[where] * rng.choice([2, 50, 1000])
    else:
        tm[where] = rng.choice(HOSTILE_JSON)
    return tm


def structure_takelog(rng: random.Random, data: bytes) -> bytes:
    """A take log with hostile header fields and records, its header length and record CRCs kept right (most of
    the time) so that the reader gets past them to the take: counts, frame numbers, times and values at edge
    values, records repeated, reordered or dropped, another rig's skeleton, a damaged tempo map."""
    parts = _take_log_parts(data)
    if parts is None:
        return data
    header, records = parts
    n = int(header["values"])
    for _ in range(rng.randint(1, 3)):
        kind = rng.randrange(9)
        if kind == 0:  # a header field, with a hostile value or gone
            key = rng.choice(["values", "frame_time", "t_zero", "latency_s", "clock", "take", "annotate", "stream",
                              "count_in", "measures", "format", "joints"])
            if rng.random() < 0.15:
                header.pop(key, None)
            else:
                header[key] = rng.choice(HOSTILE_JSON + ["source", "receive", "world"])
        elif kind == 1:
            header["stream"] = rng.choice([{"space": "world"}, {"space": "world", "scale": "auto"},
                                           {"scale": rng.choice(HOSTILE_JSON)}, {"axes": ["q", "y", "z"]},
                                           {"space": "world", "axes": ["x", "-y"]}, {"scale": "auto"},
                                           {"space": "world", "scale": 0.0}, rng.choice(HOSTILE_JSON)])
        elif kind == 2 and isinstance(header.get("tempo_map"), dict):
            header["tempo_map"] = _hostile_tempo_map(rng, header["tempo_map"])
        elif kind == 3 and isinstance(header.get("skeleton"), str):  # another rig, or this one cut short
            sk = header["skeleton"]
            header["skeleton"] = rng.choice([
                (DATA / "bvh" / "bvh_anim_test_simple.bvh").read_text(encoding="utf-8").split("MOTION")[0] + "MOTION\n"
                "Frames: 0\nFrame Time: 0.0083333\n", sk[: rng.randrange(len(sk) + 1)],
                sk.replace("CHANNELS 3", "CHANNELS 0", rng.randint(1, 3)), sk.replace("OFFSET", "OFFSET 1e308", 1)])
        elif kind in (4, 5) and records:  # one field of some records at an edge value
            field = rng.randrange(3 + n)
            value = rng.choice(EDGE_INTS_TAKE) if field == 0 else rng.choice(HOSTILE_FLOATS)
            for r in rng.sample(records, rng.randint(1, min(len(records), 4))):
                r[1 + field] = value
        elif kind == 6 and records:  # frame numbers off their times: forged, restarted, reversed
            how = rng.randrange(4)
            if how == 0:
                records.reverse()
            elif how == 1:
                for r in records[rng.randrange(len(records)):]:
                    r[1] = (r[1] - records[0][1] + rng.choice(EDGE_INTS_TAKE)) & 0xFFFFFFFF
            elif how == 2:
                for r in records:
                    r[1] = records[0][1]
            else:
                rng.shuffle(records)
        elif kind == 7:  # many records (a few MB: the memory bound is per byte of input), or almost none
            records = records[: rng.choice([0, 1, 2, 3])] if rng.random() < 0.5 else \
                (records * rng.choice([2, 20, 200]))[:MAX_RECORDS]
        else:
            header["values"] = rng.choice([n + 7, n - 7, 7, 1, 4096, n * 2])
    blob = json.dumps(header, separators=(",", ":")).encode()
    out = bytearray(TAKE_MAGIC + struct.pack("<I", len(blob)) + blob)
    rec = struct.Struct(f"<IIdd{n}f")
    for r in records:
        try:
            body = rec.pack(0x52454346, r[1] & 0xFFFFFFFF, *r[2:4], *r[4:4 + n])
        except (struct.error, OverflowError):  # a float32 field given 1e308: what a writer would have made of it
            body = rec.pack(0x52454346, r[1] & 0xFFFFFFFF, *r[2:4], *_f32(r[4:4 + n]))
        out += body + struct.pack("<I", zlib.crc32(body) if rng.random() < 0.97 else rng.randrange(2**32))
    return bytes(out)


MAX_RECORDS = 4000  # records a structured take log mutation makes at most (~3.6 MB for the walk's 31 joints)
EDGE_INTS_TAKE = [0, 1, 0x7F, 0xFF, 0x7FFF, 0xFFFF, 0x7FFFFFFF, 0x80000000, 0xFFFFFFFF, 2**24, 120, 12_000_000]


# -- mocap over OSC: datagrams and TCP streams ----------------------------------------------------------------

@functools.cache
def _presets() -> dict:
    return {name: load_preset(name, MOCAP_PRESETS) for name in ("kinectv2", "osceleton", "natnet")}


def _assemble(packets: list[bytes]) -> None:
    """Every packet through the rehearse scheme's assembler and each preset's, as a receiver would feed them (a
    packet every 1/120 s); the frames out must be what the receivers promise: in order, never negative."""
    clip = _walk()
    names = clip.skeleton.names
    assemblers = [FrameAssembler(names, clip.frame_time)] + [
        PresetAssembler(p, names, 1 / 30 if p.name == "kinectv2" else clip.frame_time) for p in _presets().values()]
    for asm in assemblers:
        out: list = []
        for k, pkt in enumerate(packets):
            asm.feed(pkt, 1_766_000_000.0 + k / 120, out)
        asm.flush(out)
        assert asm.stats.frames == len(out), "every frame delivered once"
        assert all(0 <= a.index < b.index for a, b in zip(out, out[1:])), "frames in order"
        for f in out:
            assert f.positions.shape == (len(names), 3) and f.quats.shape == (len(names), 4), "frame shape"


def run_osc(data: bytes) -> None:
    """Mocap over OSC: the bytes as one UDP datagram and as a TCP connection's stream (SLIP or size-prefixed,
    read in three pieces), each packet decoded and assembled into frames by the rehearse scheme and every
    preset; the datagram's own decode error is the outcome."""
    _assemble([data])
    dec = StreamDecoder()
    a, b = len(data) // 3, 2 * len(data) // 3
    packets = dec.feed(data[:a]) + dec.feed(data[a:b]) + dec.feed(data[b:])
    assert all(0 < len(p) <= MAX_DATAGRAM for p in packets), "stream packet size"
    _assemble(packets)
    first: OscMocapDecodeError | None = None
    for p in [data] + packets:
        try:
            decode_packet(p)
        except OscMocapDecodeError as exc:
            first = first or exc
        else:
            return  # something in it was OSC
    assert first is not None
    raise first


def _frame_bundles(frames: range, capture: bool = True) -> list[bytes]:
    clip = _walk()
    names, pos, q = _walk_joints()
    return [encode_frame_bundle(k, names, pos[k], q[k], 1_766_000_000.0 + k * clip.frame_time if capture
                                else math.nan) for k in frames]


def _preset_packets(name: str, frames: range) -> list[bytes]:
    clip, p = _walk(), _presets()[name]
    stream_names, values, quats = _walk_stream(name)
    return [pkt for k in frames for pkt in encode_preset_frame(
        p, k, stream_names, values[k], None if quats is None else quats[k], k * clip.frame_time)]


def _osc_seeds() -> list[bytes]:
    bundles = _frame_bundles(range(3))
    names, pos, q = _walk_joints()
    loose = [encode_message("/rehearse/frame", "i", 7)] + [
        encode_message("/rehearse/j", "sfffffff", n, *pos[7, j].tolist(), *q[7, j].tolist())
        for j, n in enumerate(names[:6])]
    return [bundles[0],
            b"".join(slip_encode(b) for b in bundles),
            b"".join(struct.pack(">i", len(b)) + b for b in _frame_bundles(range(10, 12), capture=False)),
            encode_bundle(1, _preset_packets("natnet", range(1))),
            b"".join(slip_encode(b) for b in loose),
            b"".join(slip_encode(b) for b in _preset_packets("kinectv2", range(2))),
            b"".join(slip_encode(b) for b in _preset_packets("osceleton", range(2)))]


def structure_osc(rng: random.Random, data: bytes) -> bytes:
    """A stream of well-formed OSC packets with hostile contents: frame numbers and timetags at edge values,
    out of order or repeated, NaN and huge joint values, unknown or repeated joints, preset messages whose
    arguments have other types; as a SLIP stream, size-prefixed, or one bundle."""
    clip = _walk()
    names, pos, q = _walk_joints()
    packets: list[bytes] = []
    for _ in range(rng.randint(1, 6)):
        kind = rng.randrange(5)
        k = rng.randrange(clip.frame_count)
        if kind <= 1:
            index = rng.choice([0, 1, k, k + 1, -1, -(2**31), 2**31 - 1, 2**30])
            tt = rng.choice([1, 0, 2**64 - 1, 2**63, unix_to_timetag(1_766_000_000.0 + k / 120), 2**32])
            joints = list(names)
            if rng.random() < 0.3:
                joints = rng.sample(joints, rng.randint(1, len(joints)))
            if rng.random() < 0.2:
                joints = joints + joints[: rng.randint(1, 4)] + ["NoSuchJoint", ""]
            p, r = pos[k].copy(), q[k].copy()
            if rng.random() < 0.4:
                p[rng.randrange(len(p)), rng.randrange(3)] = rng.choice(HOSTILE_FLOATS)
                r[rng.randrange(len(r)), rng.randrange(4)] = rng.choice(HOSTILE_FLOATS)
            msgs = [encode_message("/rehearse/frame", "i", index)] + [
                encode_message("/rehearse/j", "sfffffff", n, *_f32(p[names.index(n)] if n in names else p[0]),
                               *_f32(r[names.index(n)] if n in names else r[0])) for n in joints]
            packets.append(encode_bundle(tt, msgs) if kind == 0 else msgs[0])
            if kind == 1:
                packets += msgs[1:]
        elif kind == 2:
            name = rng.choice(sorted(_presets()))
            for pkt in _preset_packets(name, range(k, k + 1)):
                packets.append(pkt)
        elif kind == 3:  # a preset's addresses with arguments of any type
            address = rng.choice(["/frame/start", "/frame/end", "/skeleton/bone", "/joint", "/bodies/1/joints/Head",
                                  "/bodies/2/joints/Head", "/bodies/1/hands/Right", "/rehearse/frame"])
            tags = "".join(rng.choice("ifsdh") for _ in range(rng.randint(0, 9)))
            args = [{"i": rng.choice([0, -1, 2**31 - 1, 3]), "f": _f32([rng.choice(HOSTILE_FLOATS)])[0],
                     "s": rng.choice(["Head", "position", "quat", "", "Tracked", "1"]),
                     "d": rng.choice(HOSTILE_FLOATS), "h": rng.choice([0, -(2**63), 2**63 - 1, 10**12])}[t]
                    for t in tags]
            packets.append(encode_message(address, tags, *args))
        else:
            packets.append(encode_bundle(1, [encode_bundle(2, [m]) for m in _preset_packets("natnet", range(k, k + 1))]))
    if rng.random() < 0.3 and len(packets) > 1:
        rng.shuffle(packets)
    framing = rng.randrange(3)
    if framing == 0:
        return b"".join(slip_encode(p) for p in packets)
    if framing == 1:
        return b"".join(struct.pack(">i", len(p)) + p for p in packets)
    return encode_bundle(1, packets)


def _f32(values: np.ndarray) -> list[float]:
    """Values as an OSC float32 carries them (1e308 becomes infinity, as a sender's float conversion makes it)."""
    with np.errstate(over="ignore"):
        return np.asarray(values, np.float64).astype(np.float32).astype(np.float64).tolist()


# -- the Axis Neuron BVH broadcast: text frames (TCP) and binary datagrams (UDP) ---------------------------------

def run_bvhstream(data: bytes) -> None:
    """A binary datagram (``parse_binary_frame``, the outcome when the bytes begin with its header token), and
    the bytes as a text stream read in three pieces by ``BvhFrameParser`` in order and by arrival (the outcome
    of text: its last refused frame); every frame out holds the rig's channel count of finite values."""
    channels = _walk().skeleton.channel_count
    binary: Exception | None = None
    try:
        _, _, values = parse_binary_frame(data, channels)
        assert values.shape == (channels,) and np.isfinite(values).all(), "binary frame values"
    except BvhBroadcastError as exc:
        binary = exc
    try:
        parse_binary_frame(data)
    except BvhBroadcastError:
        pass
    a, b = len(data) // 3, 2 * len(data) // 3
    junk = 0
    last_error = ""
    for parser in (BvhFrameParser(channels, 1 / 120), BvhFrameParser(channels, 1 / 120, by_arrival=True)):
        frames = parser.feed(data[:a], 0.0) + parser.feed(data[a:b], 0.004) + parser.feed(data[b:], 0.5)
        for f in frames:
            assert f.values.shape == (channels,) and np.isfinite(f.values).all(), "text frame values"
        assert all(x.index < y.index for x, y in zip(frames, frames[1:])), "frames in order"
        junk, last_error = parser.stats.junk, parser.stats.last_error
    if data[:2] == b"\xff\xdd":
        if binary is not None:
            raise binary
    elif junk and last_error:
        raise BvhBroadcastError(last_error)


def _bvhstream_seeds() -> list[bytes]:
    clip = _walk()
    text = b"".join(encode_frame(0, "Avatar00", clip.values[k]) for k in range(3))
    return [text, encode_binary_frame(0, "Avatar00", clip.values[5]),
            encode_binary_frame(1, "Avatar01", clip.values[6], reference=np.zeros(6))]


def structure_bvhstream(rng: random.Random, data: bytes) -> bytes:
    """A frame with hostile fields: binary DataCount, reference flag, tokens and avatar at edge values (the rest
    of the header kept); text frames with a value too many or too few, huge numbers, another avatar."""
    clip = _walk()
    k = rng.randrange(clip.frame_count)
    values = clip.values[k].copy()
    if rng.random() < 0.5:
        if rng.random() < 0.3:
            values = values[: rng.randrange(len(values) + 1)] if rng.random() < 0.5 else np.concatenate([values, values])
        frame = bytearray(encode_binary_frame(rng.choice([0, 1, 2**31]), rng.choice(["Avatar00", "", "x" * 31]),
                                              values, reference=np.zeros(6) if rng.random() < 0.3 else None))
        for _ in range(rng.randint(1, 3)):
            off, width = rng.choice([(0, 2), (6, 4), (10, 4), (14, 4), (18, 4), (62, 2), (2, 4)])
            frame[off: off + width] = (rng.choice(EDGE_INTS_TAKE) & (256**width - 1)).to_bytes(width, "little")
        if rng.random() < 0.3:
            frame[64 + 4 * rng.randrange(max(1, (len(frame) - 64) // 4)):][:4] = rng.choice(
                [b"\x00\x00\xc0\x7f", b"\x00\x00\x80\x7f", b"\xff\xff\x7f\x7f"])
        return bytes(frame)
    frames = []
    for _ in range(rng.randint(1, 4)):
        v = [f"{x:.6f}" for x in values]
        edit = rng.randrange(4)
        if edit == 0 and v:
            v[rng.randrange(len(v))] = rng.choice(["1e308", "1e999", "-0", "+.5", "1.", "9" * 400, "nan", "0x10"])
        elif edit == 1:
            v = v[: rng.randrange(len(v) + 1)]
        elif edit == 2:
            v = v + v[: rng.randint(1, 6)]
        avatar = rng.choice(["0", "1", "-1", "999999999", "9999999999", "x"])
        frames.append(f"{avatar} Avatar00 {' '.join(v)} ||\n".encode())
    return b"".join(frames)


# -- OSC control in (`cues run --control`): one datagram, checked and dispatched to a live player ----------------

CONTROL_PASSCODE = "s3cret"
CONTROL_POLICIES = (ControlPolicy(("127.0.0.1",)), ControlPolicy(("127.0.0.1", "10.0.0.0/8"), CONTROL_PASSCODE))
_PLAYER: dict[int, list] = {}  # pid -> [player, inputs it has taken]
PLAYER_INPUTS = 500  # a fresh player after this many inputs: its logs and DMX trace grow with every fired cue


def _control_player() -> Player:
    """A started player on the demo rig's simulated devices, playing the demo cues of a small show at 4x."""
    held = _PLAYER.get(os.getpid())
    if held is not None and held[1] < PLAYER_INPUTS:
        held[1] += 1
        return held[0]
    if held is not None:
        held[0].close()
    show = new_show(TempoMap.constant(240, (4, 4), 16), 8, "Groove", "song.mid")  # 1 s measures
    patch, heads = load_rig(DEMO_RIG)
    player = Player(CueList.of(default_demo_cues(show)), show.music.tempo_map, InternalClock(),
                    parse_outputs(list(DEMO_OUTPUTS)), patch=patch, heads=heads, min_go_interval_s=0.0,
                    realtime=False, **show_context(show))
    player.start(run_clock=False)
    player.set_rate(4.0)
    if held is None:
        atexit.register(lambda: _PLAYER[os.getpid()][0].close() if os.getpid() in _PLAYER else None)
    _PLAYER[os.getpid()] = [player, 1]
    return player


def run_control(data: bytes) -> None:
    """One datagram from an allowed host to `cues run --control`, as the listener handles it: parsed and
    checked (no passcode; then the passcode policy), the accepted command done on the running player
    (``headless.control_command``).  The outcome is the first refusal when no policy accepted it."""
    player = _control_player()
    first: Exception | None = None
    for policy in CONTROL_POLICIES:
        try:
            cmd = parse_control(data, "127.0.0.1", policy)
            control_command(player, replace(cmd, received_s=time.monotonic()))
        except DOCUMENTED["control"] as exc:
            first = first or exc
        else:
            first = None
            break
    assert 0 <= player.playhead <= len(player.cues), "playhead inside the cue list"
    if first is not None:
        raise first


CONTROL_KINDS = ["go", "back", "stop", "blackout", "goto", "nosuch", "", "goto/1", "GO"]


def _control_seeds() -> list[bytes]:
    return [osc_out_message("/rehearse/go"), osc_out_message("/rehearse/goto", ["5.5"]),
            osc_out_message("/rehearse/goto", [3, CONTROL_PASSCODE]), osc_out_message("/rehearse/back"),
            osc_out_message("/rehearse/stop", [CONTROL_PASSCODE]), osc_out_message("/rehearse/blackout"),
            osc_out_message("/rehearse/goto", ["99"])]


def structure_control(rng: random.Random, data: bytes) -> bytes:
    """A well-formed control message: any of the commands (and some that are not), arguments of every type
    at edge values (cue numbers real, missing, too long, unprintable), the passcode right, wrong or missing."""
    kind = rng.choice(CONTROL_KINDS)
    args: list = []
    for _ in range(rng.choice([0, 1, 1, 2, 3] if kind.startswith("goto") or rng.random() < 0.2 else [0])):
        args.append(rng.choice(["1", "5.5", "6.5", "7", "99", "", "0", "-1", "1e3", "5.50", "x" * 17, "\x7f",
                                "\u0661", "1 ", " 1", "nan", 7, 0, -1, 2**31 - 1, -(2**31), 1.5, float("nan"),
                                True, False, None, b"", b"\x00" * 5]))
    if rng.random() < 0.4:
        args.append(rng.choice([CONTROL_PASSCODE, CONTROL_PASSCODE, CONTROL_PASSCODE + "x", "", 1]))
    return osc_out_message(rng.choice(["/rehearse/", "/rehearse/", "/qlab/", "/"]) + kind, args)


TARGETS: dict[str, Callable[[bytes], None]] = {
    "bvh": run_bvh, "midi": run_midi, "toml": run_toml, "show": run_show, "takelog": run_takelog, "osc": run_osc,
    "bvhstream": run_bvhstream, "control": run_control}
STRUCTURED: dict[str, Callable[[random.Random, bytes], bytes]] = {
    "takelog": structure_takelog, "osc": structure_osc, "bvhstream": structure_bvhstream,
    "control": structure_control}

TEMPO_FILE = b'''# measures of "Stormy" (the recording's first downbeat is at 0.48 s)
offset_s = 0.48
title = "Stormy"

[[section]]
name = "intro"
bpm = 120
meter = "4/4"
measures = 4

[[section]]
name = "verse"
bpm = 96
meter = "7/8"
grouping = "2+2+3"
measures = 2
beat_bpm = [96.0, 95.1, 94.8, 96.3, 97.0, 95.5, 96.2, 96.0, 95.1, 94.8, 96.3, 97.0, 95.5, 96.2]
'''


def _short_walk(frames: int = 24) -> bytes:
    """The CMU walk's hierarchy and first frames: a real 31-joint rig, small enough to mutate fast."""
    data = (DATA / "bvh" / "cmu_12_01_walk.bvh").read_bytes()
    head, motion = data.split(b"MOTION", 1)
    lines = motion.splitlines(keepends=True)
    body = [ln for ln in lines[3: 3 + frames]]
    return head + b"MOTION\n" + f"Frames: {len(body)}\n".encode() + lines[2] + b"".join(body)


def _show() -> bytes:
    tm = TempoMap.constant(138, (4, 4), 8)
    s = new_show(tm, 8, "Groove", "song.mid")
    s.groups[0].subgroups = [Group("front", ["d1", "d2", "d3"], "Front line", [Group("soloist", ["d1"])]),
                             Group("back", ["d5", "d6"])]
    s.steps = steps_from_json([{"group": "front", "step": "chassé", "start_measure": 1, "measures": 2}])
    return dumps_show(s).encode("utf-8")


def seeds() -> dict[str, list[bytes]]:
    """Real inputs per parser: the bundled BVH and MIDI, the shipped configuration, a tempo file, a show; take
    logs written by the recorder's writer from the CMU walk (local joints, a torn one on the source clock, a
    Kinect's positions-only stream); the walk's frames as OSC bundles, loose messages and the presets' packets
    (one datagram, SLIP and size-prefixed TCP streams); as BVH broadcast text and binary frames; and the
    control commands."""
    bvh = [(DATA / "bvh" / n).read_bytes() for n in
           ("bvh_anim_test_simple.bvh", "pybvh_full_precision_frame_time.bvh", "pybvh_rotation_first_root.bvh")]
    midi = [p.read_bytes() for p in sorted((DATA / "midi").glob("*.mid"))]
    toml = [TEMPO_FILE, DEFAULT_PATH.read_bytes()]
    kinect = _presets()["kinectv2"]
    takelog = [_take_log(24), _take_log(12, cut=300, source_clock=True),
               _take_log(30, kinect.describe(), [t for _, t in kinect.joints if t])]
    return {"bvh": bvh + [_short_walk()], "midi": midi, "toml": toml, "show": [_show()], "takelog": takelog,
            "osc": _osc_seeds(), "bvhstream": _bvhstream_seeds(), "control": _control_seeds()}


# tokens a mutation inserts, per parser: the grammar's words and the numbers that broke parsers before
NUMBERS = [b"0", b"-1", b"1e308", b"5e-324", b"1e9", b"100000", b"nan", b"NaN", b"inf", b"Infinity", b"-Infinity",
           b"1e400", b"99999999999999999999", b"9" * 4301, b"2147483647", b"-0", b"0.0001", b"4294967296", b"1_0"]
TOKENS = {
    "bvh": [b"ROOT", b"JOINT a b", b"End Site", b"MOTION", b"Frames:", b"Frame Time:", b"CHANNELS 7", b"CHANNELS 0",
            b"CHANNELS 3 Zrotation Xrotation Yrotation", b"OFFSET", b"{", b"}", b"\n", b"\r", b"\t", b" ", b":",
            b"JOINT j\n{\nOFFSET 0 1 0\n" * 8, b"\xef\xbb\xbf"],
    "midi": [b"MThd", b"MTrk", b"\xff\x51\x03\x00\x00\x00", b"\xff\x51\x03\x07\xa1\x20", b"\xff\x58\x04\x04\x42\x18\x08",
             b"\xff\x58\x04\x00\x02\x18\x08", b"\xff\x2f\x00", b"\xf0\x7f", b"\xff\x06\x05intro", b"\xff\xff\xff\xff",
             b"\x8f\xff\xff\x7f", b"\x00\x00\x00\x00", b"\x90\x3c\x40", b"\x00\x01\x00\x02", b"\x7f\xff"],
    "toml": [b"[[section]]", b"[stage]", b"[motion]", b"bpm = ", b"measures = ", b"meter = \"7/8\"", b"grouping = ",
             b"beat_bpm = [", b"offset_s = ", b"ticks_per_beat = ", b"=", b"[", b"]", b"{", b"}", b"\"", b"'", b"#",
             b"\n", b",", b"[" * 120, b"{a = " * 60, b"\"\"\"", b"1979-05-27T07:32:00Z", b"0x7fffffffffffffff",
             b"9223372036854775808", b"+inf", b"-nan"],
    "show": [b"{", b"}", b"[", b"]", b",", b":", b"\"", b"null", b"true", b"\"subgroups\": [", b"\"members\": [",
             b"\"version\": ", b"\"width\": ", b"[" * 80, b"{\"a\": " * 40, b"\\u0000", b"\\ud800", b"\"id\": \"d1\"",
             b"1e-400", b"-1E+999"],
    "takelog": [b"RHTAKE01", b"FCER", b"\xff\xff\xff\xff", b"\x00\x00\x00\x00", b"\x00\x00\xc0\x7f",
                b"\x00\x00\x80\x7f", b"\x00\x00\x00\x00\x00\x00\xf8\x7f", b"\xff\xff\xff\x7f",
                b'"values":', b'"frame_time":', b'"t_zero":', b'"skeleton":', b'"tempo_map":', b'"stream":',
                b'"space":"world"', b"NaN", b"Infinity", b"{", b"}", b"[" * 80],
    "osc": [b"#bundle\0", b"/rehearse/frame\0", b"/rehearse/j\0\0", b",sfffffff\0\0\0", b",i\0\0",
            b"\0\0\0\0", b"\xff\xff\xff\xff", b"\x7f\xff\xff\xff", b"\x80\x00\x00\x00", b"\x7f\xc0\x00\x00",
            b"\xc0", b"\xdb", b"\xdb\xdc", b"\xc0\xc0", b",b\0\0", b",ssss\0\0\0", b"/frame/start\0\0\0\0",
            b"/skeleton/bone\0\0", b"/joint\0\0", b"/bodies/1/joints/Head\0\0\0"],
    "bvhstream": [b"||", b"|", b"\n", b" ", b"\t", b"0 Avatar00 ", b"1e308", b"1e999", b"-", b".", b"\xff\xdd",
                  b"\xff\xee", b"\xff\xff\xff\xff", b"\x00\x00\xc0\x7f", b"\x01\x00\x00\x00", b"|" * 300],
    "control": [b"/rehearse/go\0\0\0\0", b"/rehearse/goto\0\0", b",s\0\0", b",i\0\0", b",ss\0", b",b\0\0",
                b",T\0\0", b"s3cret\0\0", b"\0\0\0\0", b"\xff\xff\xff\xff", b"#bundle\0", b"5.5\0", b"99\0\0"],
}
NUMBER = re.compile(rb"-?\d+(?:\.\d+)?(?:[eE][+-]?\d+)?")
