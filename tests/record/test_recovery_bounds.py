"""Recovering take logs that are damaged or forged (rehearse/record/recovery.py, take_log.read_take_log,
recorder.take_from_log): memory bounded by the take's real length, impossible headers refused with an
``.unrecoverable`` note, and one bad log never stops the others or the library opening."""

from __future__ import annotations

import json
import struct

import numpy as np
import pytest

from rehearse.library import StepLibrary
from rehearse.motion import read_bvh
from rehearse.music.timeline import TempoMap
from rehearse.record.recorder import Recorder, RecordError, motion_to_joint_arrays, recover_take
from rehearse.record.recovery import recover_pending
from rehearse.record.take_log import MAGIC, TakeLogError, TakeLogWriter, read_take_log
from tests.conftest import BUNDLED

CLIP = BUNDLED / "bvh" / "cmu_12_01_walk.bvh"
T_ZERO = 1_700_000_000.0  # the take's song second 0, Unix seconds


@pytest.fixture(scope="module")
def clip():
    return read_bvh(CLIP)


def _write_log(clip, path, frames: int = 150, forged: tuple[int, ...] = (), take: str = "t",
               header_patch: dict | None = None, restart_at: int | None = None):
    """A take log as the recorder writes it: ``frames`` frames of the clip at its rate from song second 0, then
    ``forged`` frame numbers arriving between them (as a receiver without a window logged them); with
    ``restart_at`` the count starts again from 0 at that frame (a sender restart logged as it came)."""
    rec = Recorder(None, clip.skeleton, clip.frame_time, TempoMap.constant(240, (4, 4), 1), log_path=path,
                   take=take, count_in=1)
    rec.t_zero = T_ZERO
    header = rec._header() | (header_patch or {})
    _, pos, q = motion_to_joint_arrays(clip)
    ft = clip.frame_time
    with TakeLogWriter(path, header) as log:
        for k in range(frames):
            number = k if restart_at is None or k < restart_at else k - restart_at
            vals = np.concatenate([pos[k], q[k]], axis=1).astype(np.float32).ravel()[:log.values]
            log.append(number, T_ZERO + k * ft, float("nan"), vals)
            if k == frames // 2:
                for f in forged:
                    log.append(f, T_ZERO + k * ft + ft / 2, float("nan"), vals)
    return path


def test_a_forged_frame_number_in_a_log_is_left_out_and_the_take_keeps_its_length(clip, tmp_path) -> None:
    """Before the receiver had its window, one frame numbered 2147483647 made recovery interpolate two billion
    frames (a 16 GiB MemoryError at every open).  Now the take is as long as it really was."""
    path = _write_log(clip, tmp_path / "f.take", frames=150, forged=(2147483647,))
    take = recover_take(path)
    assert take.received == 150 and take.missing == 0
    assert take.motion.frame_count == 150
    assert any("1 frame(s) numbered far outside" in w for w in take.warnings)
    assert abs(take.take_start_s) < clip.frame_time  # frame 0 arrived at song second 0


def test_an_honest_log_with_a_pause_is_trusted_as_it_is(clip, tmp_path) -> None:
    """The window must not cut a real take: a sender that stalls and catches up is not forged."""
    path = tmp_path / "p.take"
    rec = Recorder(None, clip.skeleton, clip.frame_time, TempoMap.constant(240, (4, 4), 1), log_path=path,
                   take="p", count_in=1)
    rec.t_zero = T_ZERO
    _, pos, q = motion_to_joint_arrays(clip)
    with TakeLogWriter(path, rec._header()) as log:
        for k in range(150):
            late = 0.6 if 60 <= k < 70 else 0.0  # ten frames held up 0.6 s by a loaded machine
            log.append(k, T_ZERO + k * clip.frame_time + late, float("nan"),
                       np.concatenate([pos[k], q[k]], axis=1))
    take = recover_take(path)
    assert take.received == 150 and take.missing == 0 and not any("far outside" in w for w in take.warnings)


@pytest.mark.parametrize("values", [-7, 0, -(7 * 31), 10**12])
def test_impossible_value_counts_are_refused_before_anything_is_sized(tmp_path, values) -> None:
    header = json.dumps({"take": "x", "values": values, "frame_time": 1 / 120}).encode()
    path = tmp_path / "x.take"
    path.write_bytes(MAGIC + struct.pack("<I", len(header)) + header + bytes(4096))
    with pytest.raises(TakeLogError, match="impossible"):
        read_take_log(path)


def test_a_header_longer_than_the_file_is_damaged(tmp_path) -> None:
    path = tmp_path / "x.take"
    path.write_bytes(MAGIC + struct.pack("<I", 10**9) + b"{}")
    with pytest.raises(TakeLogError, match="damaged"):
        read_take_log(path)


@pytest.mark.parametrize("patch, message", [
    ({"frame_time": -7}, "impossible"),
    ({"frame_time": 1e12}, "impossible"),
    ({"t_zero": None}, "lacks"),
    ({"values": 7}, "impossible"),  # a record of one joint for a rig of many
])
def test_impossible_headers_are_the_projects_error(clip, tmp_path, patch, message) -> None:
    path = _write_log(clip, tmp_path / "h.take", frames=20, header_patch=patch)
    with pytest.raises((RecordError, TakeLogError), match=message):
        recover_take(path)


def test_one_bad_log_of_any_kind_is_noted_and_the_others_are_recovered(clip, tmp_path) -> None:
    root = tmp_path / "lib"
    StepLibrary.create(root).close()
    rec_dir = root / "recording"
    rec_dir.mkdir()
    _write_log(clip, rec_dir / "a_forged.take", forged=(2147483647, 5), take="a_forged")
    _write_log(clip, rec_dir / "b_minus7.take", frames=20, header_patch={"frame_time": -7}, take="b_minus7")
    # a header the reader once did not foresee (its stream description a string: an AttributeError until the
    # take log fuzzing of issue 16), now refused by name; noted the same way
    _write_log(clip, rec_dir / "c_odd.take", frames=150, header_patch={"stream": "odd"}, take="c_odd")
    _write_log(clip, rec_dir / "d_good.take", take="d_good")
    failed: list[str] = []
    said: list[str] = []
    with StepLibrary.open(root) as lib:
        done = recover_pending(lib, said.append, failed.append)
    assert sorted(name for name, _clips in done) == ["a_forged", "d_good"]
    assert all(clips for _name, clips in done)  # each came with its measure
    assert {line.split(": not recoverable")[0].rsplit("/", 1)[-1] for line in failed} == {"b_minus7.take",
                                                                                        "c_odd.take"}
    assert (rec_dir / "b_minus7.take.unrecoverable").is_file() and (rec_dir / "c_odd.take.unrecoverable").is_file()
    assert "impossible (stream 'odd')" in (rec_dir / "c_odd.take.unrecoverable").read_text()
    with StepLibrary.open(root) as lib:  # opens, and recovers nothing twice
        assert {r[0] for r in lib.conn.execute("SELECT name FROM takes")} == {"a_forged", "d_good"}
