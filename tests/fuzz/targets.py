"""The file parsers `make fuzz` drives (tests/fuzz/run.py) and the crash replay re-runs, with their seeds.

Each target takes the raw bytes of one file and does what a command does with it (read,
and the first use that sizes work from what was read); the only exceptions it may raise
are the parser's documented errors (:data:`DOCUMENTED`).  Anything else is a crash.
"""

from __future__ import annotations

import re
from collections.abc import Callable
from pathlib import Path

from rehearse.config import DEFAULT_PATH, ConfigError, config_from_text
from rehearse.motion.bvh import BVHError, parse_bvh
from rehearse.motion.kinematics import skeleton_height, up_axis
from rehearse.motion.resample import ResampleError, resample
from rehearse.music.midifile import MidiFileError, song_from_bytes
from rehearse.music.tempofile import TempoFileError, tempo_map_from_toml
from rehearse.music.timeline import TempoMap
from rehearse.show.document import Group, ShowError, dumps_show, loads_show, new_show

DATA = Path(__file__).resolve().parents[2] / "rehearse" / "data"
CRASHES = Path(__file__).resolve().parent / "crashes"
EXTENSIONS = {"bvh": "bvh", "midi": "mid", "toml": "toml", "show": "json"}

DOCUMENTED: dict[str, tuple[type[BaseException], ...]] = {
    "bvh": (BVHError, ResampleError),
    "midi": (MidiFileError,),
    "toml": (TempoFileError, ConfigError),
    "show": (ShowError,),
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


TARGETS: dict[str, Callable[[bytes], None]] = {"bvh": run_bvh, "midi": run_midi, "toml": run_toml, "show": run_show}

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
    s.steps = [{"group": "front", "step": "chassé", "start_measure": 1, "measures": 2}]
    return dumps_show(s).encode("utf-8")


def seeds() -> dict[str, list[bytes]]:
    """Real files per parser: the bundled BVH and MIDI, the shipped configuration, a tempo file, a show."""
    bvh = [(DATA / "bvh" / n).read_bytes() for n in
           ("bvh_anim_test_simple.bvh", "pybvh_full_precision_frame_time.bvh", "pybvh_rotation_first_root.bvh")]
    midi = [p.read_bytes() for p in sorted((DATA / "midi").glob("*.mid"))]
    toml = [TEMPO_FILE, DEFAULT_PATH.read_bytes()]
    return {"bvh": bvh + [_short_walk()], "midi": midi, "toml": toml, "show": [_show()]}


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
}
NUMBER = re.compile(rb"-?\d+(?:\.\d+)?(?:[eE][+-]?\d+)?")
