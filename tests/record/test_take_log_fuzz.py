"""Hostile take logs (rehearse/record/take_log.py read_take_log, and recorder.take_from_log as recovery uses it),
property-based and small: the suite's share of `make fuzz`'s ``takelog`` target (tests/fuzz/targets.py).

A log cut or damaged anywhere keeps exactly its records before the damage; a log whose header fields and
records hold any values (edge numbers, NaN, wrong types, counts off by a joint) is recovered or refused with
the project's error, and a recovered take holds only finite channel values and is no longer than the log's
own arrival times allow."""

from __future__ import annotations

import json
import struct
import zlib

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from rehearse.record.recorder import RecordError, recover_take
from rehearse.record.take_log import MAGIC, TakeLogError, read_take_log, record_size
from tests.fuzz.targets import _take_log, _take_log_parts, run_takelog

FRAMES = 16


@pytest.fixture(scope="module")
def real_log() -> bytes:
    """A take log as the recorder's writer leaves it: 16 frames of the CMU walk's 31 joints."""
    return _take_log(FRAMES)


def _header_end(data: bytes) -> int:
    return 12 + struct.unpack_from("<I", data, 8)[0]


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(cut=st.integers(0, 10**9))
def test_a_log_cut_anywhere_keeps_every_record_before_the_cut(real_log, tmp_path, cut) -> None:
    data = real_log[: cut % (len(real_log) + 1)]
    path = tmp_path / "cut.take"
    path.write_bytes(data)
    if len(data) < _header_end(real_log):  # inside the header: nothing to trust yet
        with pytest.raises(TakeLogError, match="cut.take"):
            read_take_log(path)
        return
    log = read_take_log(path)
    whole = (len(data) - _header_end(real_log)) // record_size(7 * 31)
    assert log.index.tolist() == list(range(40, 40 + whole))  # the recorded frame numbers, in order
    assert log.torn == (len(data) != len(real_log) and whole < FRAMES)


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(at=st.integers(0, 10**9), flip=st.integers(1, 255))
def test_a_damaged_record_ends_the_log_there(real_log, tmp_path, at, flip) -> None:
    """A torn write or a flipped bit: its record fails its CRC, and nothing from it on is returned."""
    start = _header_end(real_log)
    pos = start + at % (len(real_log) - start)
    bad = bytearray(real_log)
    bad[pos] ^= flip
    path = tmp_path / "flip.take"
    path.write_bytes(bytes(bad))
    log = read_take_log(path)
    damaged = (pos - start) // record_size(7 * 31)
    assert log.index.tolist() == list(range(40, 40 + damaged)) and log.torn


HOSTILE = st.one_of(st.none(), st.booleans(), st.integers(-(2**64), 2**64), st.floats(allow_nan=True),
                    st.text(max_size=12), st.lists(st.integers(-3, 3), max_size=4),
                    st.dictionaries(st.sampled_from(["space", "scale", "axes"]),
                                    st.one_of(st.sampled_from(["world", "local", "auto", "x"]), st.floats()),
                                    max_size=3))
KEYS = ["values", "frame_time", "t_zero", "latency_s", "clock", "stream", "annotate", "take", "skeleton",
        "tempo_map"]
EDGE_INDEX = st.sampled_from([0, 1, 39, 41, 2**31 - 1, 2**31, 2**32 - 1])
EDGE_TIME = st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.just(1_766_000_001.0))


def _rebuild(header: dict, records: list[list]) -> bytes:
    blob = json.dumps(header, separators=(",", ":")).encode()
    n = 7 * 31
    rec = struct.Struct(f"<IIdd{n}f")
    out = bytearray(MAGIC + struct.pack("<I", len(blob)) + blob)
    for r in records:
        with np.errstate(over="ignore"):
            vals = np.asarray(r[4:4 + n], np.float64).astype(np.float32).tolist()
        body = rec.pack(r[0], r[1], r[2], r[3], *vals)
        out += body + struct.pack("<I", zlib.crc32(body))
    return bytes(out)


@settings(max_examples=80, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(fields=st.dictionaries(st.sampled_from(KEYS), HOSTILE, max_size=3),
       edits=st.lists(st.tuples(st.integers(0, FRAMES - 1), st.integers(0, 3 + 7 * 31 - 1), EDGE_INDEX, EDGE_TIME),
                      max_size=6),
       keep=st.integers(0, FRAMES))
def test_any_header_and_record_values_are_recovered_or_refused_with_the_projects_error(real_log, fields, edits,
                                                                                       keep) -> None:
    """With the CRCs right, so the reader trusts the records and recovery gets to use every value in them."""
    header, records = _take_log_parts(real_log)
    header.update(fields)
    for frame, field, index, value in edits:
        if field == 0:
            records[frame][1] = index
        else:
            records[frame][1 + field] = value
    data = _rebuild(header, records[:keep])
    try:
        run_takelog(data)  # recover_take, the clock record, the annotations, the take's measures
    except (TakeLogError, RecordError) as exc:
        assert "\n" not in str(exc) and "fuzz.take" in str(exc)


def test_a_recovered_take_is_no_longer_than_its_arrival_times_allow(real_log, tmp_path) -> None:
    """Frame number 2**32 - 1 among the walk's 40..55 is left out (the take is not 4 billion frames long); 0,
    within a second of frames of the others, is kept and only stretches the take to frame 0."""
    header, records = _take_log_parts(real_log)
    records[3][1], records[9][1] = 0, 2**32 - 1
    path = tmp_path / "forged.take"
    path.write_bytes(_rebuild(header, records))
    take = recover_take(path)
    assert take.received == FRAMES - 1 and take.motion.frame_count == 40 + FRAMES
    assert any("1 frame(s) numbered far outside" in w for w in take.warnings)
    assert np.isfinite(take.motion.values).all()


@pytest.mark.parametrize("patch, field", [
    ({"stream": "odd"}, "stream 'odd'"),
    ({"stream": {"space": "world", "axes": ["x", "y"]}}, "axes"),
    ({"stream": {"scale": 1e400}}, "scale"),
    ({"stream": {"scale": 1e308}}, "scale"),
    ({"latency_s": [1]}, "latency"),
    ({"clock": "sundial"}, "clock"),
    ({"annotate": 7}, "annotations"),
])
def test_header_fields_recovery_cannot_use_are_refused_by_name(real_log, tmp_path, patch, field) -> None:
    """Each was an AttributeError, TypeError, shape ValueError or NaN take before the take log fuzzing."""
    header, records = _take_log_parts(real_log)
    path = tmp_path / "h.take"
    path.write_bytes(_rebuild(header | patch, records))
    with pytest.raises(RecordError, match=f"impossible.*{field}"):
        recover_take(path)


def test_frames_whose_rotation_is_no_quaternion_are_missing_not_nan(real_log, tmp_path) -> None:
    header, records = _take_log_parts(real_log)
    for r in records[5:8]:
        r[4 + 3: 4 + 7] = [0.0, 0.0, 0.0, 0.0]  # the root's rotation all zeros
    path = tmp_path / "q.take"
    path.write_bytes(_rebuild(header, records))
    take = recover_take(path)
    assert take.missing == 3 and take.received == FRAMES - 3 and np.isfinite(take.motion.values).all()


def test_a_tempo_map_of_zero_ticks_per_beat_is_refused_not_a_division_by_zero(real_log, tmp_path) -> None:
    """ZeroDivisionError in TempoMap.from_events (a second meter's measure length) before the fuzzer found it."""
    header, records = _take_log_parts(real_log)
    tm = header["tempo_map"] | {"ticks_per_beat": 0}
    tm["meters"] = tm["meters"] + [tm["meters"][0] | {"tick": 2**32}]
    path = tmp_path / "tpb.take"
    path.write_bytes(_rebuild(header | {"tempo_map": tm}, records))
    with pytest.raises(RecordError, match="ticks per beat must be positive"):
        recover_take(path)


def test_a_frame_received_in_1970_does_not_let_forged_numbers_stretch_the_take(real_log, tmp_path) -> None:
    """One receive time of 0 made the arrival times span 56 years, so every number passed the arrival check
    and frames 40 and 2**31 asked for a 16 GiB grid (MemoryError; an OOM kill without a memory limit)."""
    header, records = _take_log_parts(real_log)
    records[2][2] = 0.0
    records[5][1], records[6][1], records[7][1] = 2**31, 2**31 + 1, 2**31 + 3
    path = tmp_path / "1970.take"
    path.write_bytes(_rebuild(header, records))
    take = recover_take(path)
    assert take.received == FRAMES - 3 and take.motion.frame_count == FRAMES
    assert any("3 frame(s) more than 4096 frames away" in w for w in take.warnings)


def test_frames_spread_thin_over_a_long_span_are_refused_not_filled_in(real_log, tmp_path) -> None:
    header, records = _take_log_parts(real_log)
    for j, r in enumerate(records):
        r[1], r[2] = 40 + 4000 * j, 1_766_000_001.0 + 4000 * j / 120  # one frame in every 4000, on time
    path = tmp_path / "thin.take"
    path.write_bytes(_rebuild(header, records))
    with pytest.raises(RecordError, match="numbered across 60001 frames"):
        recover_take(path)


@pytest.mark.parametrize("offset, refused", [
    (2.0**63, "offset must be a finite number of seconds within"),  # past MAX_OFFSET_S: named, nothing built
    (1e10, "1 frame"),  # the farthest a tempo map may start: read, and the one-frame take refused as such
])
def test_a_tempo_map_far_out_in_time_is_read_within_the_memory_bound(real_log, tmp_path, offset, refused) -> None:
    """offset_s 2**63 with 1 tick a beat: float spacing swallowed the beats, and the timeline's segment index
    grew to 3.9 M buckets (143 MB for a 30 kB log, over the fuzzer's 64 MB bound); the index stops at 2**20,
    and such an offset is now refused when the tempo map is built."""
    import tracemalloc

    header, records = _take_log_parts(real_log)
    tm = header["tempo_map"] | {"ticks_per_beat": 1, "offset_s": offset}
    path = tmp_path / "far.take"
    path.write_bytes(_rebuild(header | {"tempo_map": tm}, records[:1]))
    tracemalloc.start()
    try:
        with pytest.raises(RecordError, match=refused):
            recover_take(path)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert peak < 64 * 2**20
