"""Hostile BVH headers (issue 16): bounded frame time, joints, depth and values, as BVHError at the field."""

from __future__ import annotations

import re
import time
import tracemalloc

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from rehearse.cli import main
from rehearse.motion import bvh as bvh_module
from rehearse.motion.bvh import MAX_DEPTH, BVHError, parse_bvh
from rehearse.motion.kinematics import skeleton_height, up_axis
from rehearse.motion.resample import MAX_RESAMPLED_VALUES, ResampleError, resample
from rehearse.motion.skeleton import Motion, Skeleton

HIERARCHY = (
    "HIERARCHY\nROOT Hips\n{\n\tOFFSET 0 0 0\n\tCHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation\n"
    "\tJOINT Chest\n\t{\n\t\tOFFSET 0 10 0\n\t\tCHANNELS 3 Zrotation Xrotation Yrotation\n"
    "\t\tEnd Site\n\t\t{\n\t\t\tOFFSET 0 5 0\n\t\t}\n\t}\n}\nMOTION\n"
)
FRAME_TIME_LINE = HIERARCHY.count("\n") + 2


def two_frames(frame_time: str, frames: str = "2") -> str:
    return HIERARCHY + f"Frames: {frames}\nFrame Time: {frame_time}\n" + "0 1 2 3 4 5 6 7 8\n1 2 3 4 5 6 7 8 9\n"


@pytest.mark.parametrize("frame_time", ["100000", "1e9", "1e308", "5e-324", "0.00009", "10.5"])
def test_frame_times_out_of_bounds_are_bvh_errors_at_the_field(frame_time):
    with pytest.raises(BVHError) as err:
        parse_bvh(two_frames(frame_time), "take.bvh")
    assert err.value.line == FRAME_TIME_LINE and err.value.column == len("Frame Time: ") + 1
    assert str(err.value).startswith(f"take.bvh:{FRAME_TIME_LINE}:13: Frame Time must be between")


@pytest.mark.parametrize("frame_time", ["0.0001", "10", "0.008333333"])
def test_frame_times_at_and_inside_the_bounds_read(frame_time):
    assert parse_bvh(two_frames(frame_time)).frame_time == float(frame_time)


@pytest.mark.parametrize("frame_time", ["100000", "1e9", "1e308", "5e-324"])
@pytest.mark.parametrize("action", [["info"], ["convert", "--fps", "120"]])
def test_the_issue_files_give_one_line_and_exit_2(tmp_path, capsys, frame_time, action):
    # a 407-byte file with Frame Time 100000 took 151 s and 8.8 GB in `bvh convert --fps 120`
    src = tmp_path / "hostile.bvh"
    src.write_text(two_frames(frame_time))
    out = tmp_path / "out.bvh"
    argv = ["bvh", action[0], str(src)] + ([str(out)] + action[1:] if action[0] == "convert" else [])
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert "Traceback" not in err and len(err.splitlines()) == 1
    assert f"hostile.bvh:{FRAME_TIME_LINE}:13: Frame Time must be between" in err
    assert not out.exists()


def test_a_declared_frame_count_beyond_the_value_bound_is_refused_at_frames():
    with pytest.raises(BVHError, match=r"'Frames:' declares 100000000000 frames x 9 channels") as err:
        parse_bvh(two_frames("0.01", frames="100000000000"), "take.bvh")
    assert (err.value.line, err.value.column) == (FRAME_TIME_LINE - 1, len("Frames: ") + 1)


def test_a_motion_section_beyond_the_value_bound_is_refused(monkeypatch):
    # the data is counted (not split) and refused, whatever 'Frames:' says: lenient reading keeps nothing
    monkeypatch.setattr(bvh_module, "MAX_VALUES", 12)
    one = HIERARCHY + "Frames: 1\nFrame Time: 0.01\n" + "0 1 2 3 4 5 6 7 8\n"
    assert parse_bvh(one).frame_count == 1
    with pytest.raises(BVHError, match=r"motion section holds more than the 12 values") as err:
        parse_bvh(one + "1 2 3 4 5 6 7 8 9\n", "take.bvh", lenient=True)
    assert err.value.line == FRAME_TIME_LINE + 1


@pytest.mark.parametrize("seed", range(5))
def test_token_count_matches_split_across_blocks(seed):
    rng = np.random.default_rng(seed)
    body = bytes(rng.choice(list(b"01 \t\n\r-."), size=int(rng.integers(1, 400))))
    for block in (1, 2, 7, 64, 1 << 20):
        assert bvh_module._count_tokens(body, block) == len(body.split())


def wide_rig(joints: int) -> str:
    lines = ["HIERARCHY", "ROOT Hips", "{", "OFFSET 0 0 0", "CHANNELS 3 Zrotation Xrotation Yrotation"]
    for i in range(joints - 1):
        lines += [f"JOINT j{i}", "{", f"OFFSET 0 {1 + i % 7} {i % 3}", "}"]
    return "\n".join(lines + ["}", "MOTION", "Frames: 1", "Frame Time: 0.01", "0 0 0"]) + "\n"


def test_joints_beyond_the_bound_are_refused_at_the_joint(monkeypatch):
    monkeypatch.setattr(bvh_module, "MAX_JOINTS", 50)
    assert parse_bvh(wide_rig(50)).skeleton.joint_count == 50
    with pytest.raises(BVHError, match=r"more than 50 joints") as err:
        parse_bvh(wide_rig(51), "rig.bvh")
    assert err.value.line == 5 + 4 * 49 + 1  # the JOINT line of joint 51


def test_nesting_beyond_the_depth_bound_is_a_bvh_error():
    deep = "HIERARCHY\nROOT r\n{\nOFFSET 0 0 0\nCHANNELS 1 Xrotation\n"
    deep += "JOINT j\n{\nOFFSET 0 1 0\n" * (MAX_DEPTH + 1) + "}\n" * (MAX_DEPTH + 2)
    deep += "MOTION\nFrames: 1\nFrame Time: 0.01\n0\n"
    with pytest.raises(BVHError, match=f"nested more than {MAX_DEPTH} deep"):
        parse_bvh(deep, "deep.bvh")


class CountingParents(tuple):
    """A parents tuple that counts how often it is walked from the start."""

    walks = 0

    def __iter__(self):
        CountingParents.walks += 1
        return super().__iter__()


def test_children_lookup_does_not_rescan_the_joints():
    # `bvh info` on 50,000 joints took 80 s: every children() call scanned every joint
    m = parse_bvh(wide_rig(50_000))
    sk = m.skeleton
    CountingParents.walks = 0
    counted = Skeleton(sk.names, CountingParents(sk.parents), sk.offsets, sk.channels, sk.end_sites)
    motion = Motion(counted, m.frame_time, m.values)
    before = CountingParents.walks
    for j in range(counted.joint_count):
        counted.children(j)
    skeleton_height(motion, up_axis(motion))  # the walks of the tree `bvh info` makes
    assert CountingParents.walks - before < 50  # a handful of whole passes, not one per joint
    assert counted.children(0) == list(range(1, 50_000)) and counted.children(7) == []
    assert counted.children(-1) == [0]


def test_resampling_refuses_an_output_beyond_the_bound_before_allocating():
    # a Motion made in code (a library take, a synthesis) is not read through the BVH bounds
    base = parse_bvh(two_frames("0.01"))
    slow = Motion(base.skeleton, 100000.0, base.values, source="slow.bvh")
    tracemalloc.start()
    try:
        with pytest.raises(ResampleError) as err:
            resample(slow, 120)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert peak < 1_000_000
    assert re.match(r"slow\.bvh: resampling 2 frames at 100000 s to 120 fps would make 12,000,001 frames x 9 "
                    rf"channels, more than the {MAX_RESAMPLED_VALUES:,} values allowed$", str(err.value))
    for fps in (float("nan"), float("inf"), 0.0, -3.0):
        with pytest.raises(ResampleError, match="fps must be positive"):
            resample(base, fps)
    # inside the bound it resamples as before
    assert resample(base, 200).frame_count == 3


@settings(max_examples=150, deadline=3000)
@given(frame_time=st.floats(min_value=0, allow_nan=False, allow_infinity=False) | st.sampled_from([5e-324, 1e308]),
       fps=st.floats(min_value=0.01, max_value=2000))
def test_any_frame_time_reads_within_the_bounds_and_resamples(frame_time, fps):
    try:
        m = parse_bvh(two_frames(repr(frame_time)), "take.bvh")
    except BVHError as err:
        assert not bvh_module.MIN_FRAME_TIME <= frame_time <= bvh_module.MAX_FRAME_TIME
        assert err.line == FRAME_TIME_LINE
        return
    assert bvh_module.MIN_FRAME_TIME <= m.frame_time <= bvh_module.MAX_FRAME_TIME
    # the span (one frame time) at any rate up to 2000 fps: at most 20,001 frames, well inside the bound
    r = resample(m, fps)
    assert r.frame_count == int(np.floor(m.frame_time * fps + 1e-9)) + 1 or abs(1 / fps - m.frame_time) < 1e-12
    assert np.array_equal(r.values[0], m.values[0])


@pytest.mark.parametrize("where", ["OFFSET 0 10 0", "0 1 2 3"])
def test_a_long_digit_run_that_is_not_a_number_is_refused_in_linear_time(where):
    # found by `make fuzz`: the number pattern split a digit run many ways, so 4,301 digits ending in a
    # letter took 3 s per token (and a file with a few such tokens 4.8 s); 40,000 digits would take minutes
    token = "9" * 40_000 + "x"
    text = two_frames("0.01")
    text = text.replace(where, where.rsplit(" ", 1)[0] + " " + token, 1)
    t0 = time.perf_counter()
    with pytest.raises(BVHError, match=r"expected .*found '9999"):
        parse_bvh(text, "take.bvh")
    assert time.perf_counter() - t0 < 5.0  # generous: linear is ~1 ms, the old pattern ~5 minutes
