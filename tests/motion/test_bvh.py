"""BVH reading and writing on the real files and on the quirks that break other parsers."""

from __future__ import annotations

import re
import tracemalloc

import numpy as np
import pytest

from rehearse.motion.bvh import BVHError, format_bvh, parse_bvh, read_bvh, write_bvh

from .bvh_files import BUNDLED, BUNDLED_BVH, DOCUMENTED, REAL

SIMPLE = (BUNDLED_BVH / "bvh_anim_test_simple.bvh").read_bytes()
ROT_FIRST = (BUNDLED_BVH / "pybvh_rotation_first_root.bvh").read_bytes()


def bits(a: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(a, dtype=np.float64).view(np.int64)


def assert_same(a, b) -> None:
    assert a.skeleton == b.skeleton
    assert a.skeleton.end_sites == b.skeleton.end_sites
    assert a.skeleton.roots == b.skeleton.roots
    assert a.frame_time == b.frame_time
    assert np.array_equal(bits(a.values), bits(b.values))


@pytest.mark.shared_data
@pytest.mark.parametrize("name", REAL)
def test_real_file_matches_its_documented_shape(shared_data, name):
    path = shared_data / "bvh" / name
    m = read_bvh(path)
    joints, channels, frames = DOCUMENTED[name]
    assert m.skeleton.joint_count == joints
    assert m.frame_count == frames
    if channels is not None:
        assert m.skeleton.channel_count == channels
    # Frame Time is the float of the text in the file, never rounded to a "nice" rate
    text = path.read_text(encoding="latin-1")
    assert m.frame_time == float(re.search(r"Frame Time:\s*(\S+)", text).group(1))
    # the data is the numbers after the header, in order
    tail = text[text.index("Frame Time:"):].split()[3:]
    assert np.array_equal(m.values.ravel()[:50], np.array(tail[:50], dtype=float))
    assert m.values.ravel()[-1] == float(tail[-1])


@pytest.mark.shared_data
@pytest.mark.parametrize("name", REAL)
def test_real_file_round_trips_bit_for_bit(shared_data, name, tmp_path):
    m = read_bvh(shared_data / "bvh" / name)
    out = tmp_path / "out.bvh"
    write_bvh(m, out)
    again = read_bvh(out)
    assert_same(m, again)
    # and a second round gives the very same text
    assert format_bvh(again) == out.read_text()


@pytest.mark.parametrize("name", BUNDLED)
def test_bundled_copy_round_trips(name):
    m = read_bvh(BUNDLED_BVH / name)
    assert m.frame_count > 0
    assert_same(m, parse_bvh(format_bvh(m)))


@pytest.mark.shared_data
def test_bundled_copies_are_byte_identical_to_the_shared_data(shared_data):
    found = {p.name: p for p in (shared_data / "bvh").glob("*/*.bvh")}
    for name in BUNDLED:
        assert (BUNDLED_BVH / name).read_bytes() == found[name].read_bytes()
        assert found[name].parent.name in ("dance", "locomotion", "other", "edge_cases")


def test_precision_trades_exactness_for_size():
    m = read_bvh(BUNDLED_BVH / "cmu_12_01_walk.bvh")
    small = format_bvh(m, precision=2)
    assert len(small) < len(format_bvh(m))
    back = parse_bvh(small)
    assert back.skeleton.names == m.skeleton.names
    assert np.max(np.abs(back.values - m.values)) <= 0.005 + 1e-9


def test_frame_time_keeps_every_digit():
    m = read_bvh(BUNDLED_BVH / "pybvh_full_precision_frame_time.bvh")
    assert m.frame_time == 0.0417083750417
    assert "Frame Time: 0.0417083750417\n" in format_bvh(m)
    assert parse_bvh(SIMPLE.replace(b"0.033333333", b".0083333")).frame_time == 0.0083333


def test_rotation_before_position_on_the_root_is_kept():
    m = parse_bvh(ROT_FIRST)
    assert m.skeleton.channels[0] == ("Zrotation", "Xrotation", "Yrotation", "Xposition", "Yposition", "Zposition")
    assert [m.skeleton.rotation_order(j) for j in range(4)] == ["ZXY", "ZXY", "ZYX", "XYZ"]
    assert len(m.skeleton.end_sites) == 2
    assert m.skeleton.end_sites[0].offset == (0.0, 4.0, 0.0)
    assert "CHANNELS 6 Zrotation Xrotation Yrotation Xposition" in format_bvh(m)


def _two_figures() -> bytes:
    """Two ROOTs in one file: the second must be kept, with its own channels."""
    hier, motion = SIMPLE.split(b"MOTION")
    second = hier.split(b"HIERARCHY")[1].replace(b"Base", b"Partner").replace(b"JOINT End", b"JOINT Partner End")
    lines = motion.strip().split(b"\n")
    frames = [ln + b" " + ln.replace(b"0.0", b"7.0").replace(b"1.0", b"8.0") for ln in lines[2:]]
    return hier + second + b"MOTION\n" + b"\n".join(lines[:2] + frames) + b"\n"


def test_several_roots_are_kept_and_values_stay_in_place():
    m = parse_bvh(_two_figures())
    assert m.skeleton.roots == [0, 2]
    assert m.skeleton.names == ("Base", "End", "Partner", "Partner End")
    assert m.skeleton.channel_count == 18
    assert m.values[1, 9:].tolist() == [8.0] * 9
    assert m.values[0, 9:].tolist() == [7.0] * 9
    again = parse_bvh(format_bvh(m))
    assert_same(m, again)


def test_lexical_quirks_all_read_the_same_values():
    ref = parse_bvh(SIMPLE)
    quirky = (
        SIMPLE.replace(b"ROOT Base", b"ROOT mixamorig:Hips")
        .replace(b"JOINT End", b"JOINT Left Fore Arm")
        .replace(b"    ", b"\t")
        .replace(b"\n", b"\r\n")
        .replace(b"1.0 1.0 1.0", b"+1.0 1e0 10.0E-1")
        .replace(b"Frames: 2", b"Frames:\t2")
    )
    # a frame split over two lines
    quirky = quirky.replace(b"0.0 0.0 0.0 0.0 0.0 0.0 0.0 0.0 0.0", b"0.0 0.0 0.0 0.0\r\n0 .0 -0.0 0. 0.0")
    m = parse_bvh(quirky)
    assert m.skeleton.names == ("mixamorig:Hips", "Left Fore Arm")
    assert np.array_equal(m.values, ref.values)
    assert m.frame_time == ref.frame_time
    assert parse_bvh(format_bvh(m)).skeleton.names == m.skeleton.names


def _error(data: bytes, **kw) -> BVHError:
    with pytest.raises(BVHError) as info:
        parse_bvh(data, "take.bvh", **kw)
    return info.value


def test_missing_frame_time_names_the_place():
    err = _error(SIMPLE.replace(b"Frame Time: 0.033333333\n", b""))
    assert (err.line, err.column) == (18, 1)
    assert "Frame Time" in str(err) and str(err).startswith("take.bvh:18:1:")


def test_truncated_file_and_short_frame_name_line_and_column():
    err = _error(SIMPLE[:-10])
    assert "frame 1" in str(err) and err.line == 20
    err = _error(SIMPLE.replace(b"1.0 1.0 1.0 1.0 1.0 1.0 1.0 1.0 1.0", b"1.0 1.0 1.0 1.0 1.0 1.0 1.0 1.0"))
    assert err.line == 20 and "8 of 9" in str(err)
    err = _error(SIMPLE[: SIMPLE.index(b"End Site")])
    assert "end of file" in str(err)


def test_a_short_frame_in_the_middle_is_named_not_shifted():
    m = read_bvh(BUNDLED_BVH / "cmu_12_01_walk.bvh")
    text = format_bvh(m).split("\n")
    first = next(i for i, ln in enumerate(text) if ln.startswith("Frame Time")) + 1
    text[first + 10] = " ".join(text[first + 10].split()[:-1])  # frame 10 loses its last value
    err = _error("\n".join(text).encode())
    assert err.line == first + 11 and "frame 10 has 95 values, expected 96" in str(err)
    kept = parse_bvh("\n".join(text).encode(), lenient=True)
    assert kept.frame_count == 10 and kept.warnings


@pytest.mark.parametrize("bad", [b"nan", b"NaN", b"inf", b"-inf", b"1e999", b"1_0", b"0x1", b"1.2.3", b"--1"])
def test_non_numbers_are_refused_with_their_position(bad):
    data = SIMPLE.replace(b"1.0 1.0 1.0 1.0 1.0", b"1.0 1.0 " + bad + b" 1.0 1.0", 1)
    err = _error(data)
    assert err.line == 20 and err.column == 9


def test_frames_count_disagreeing_with_data_is_an_error_unless_lenient():
    err = _error(SIMPLE.replace(b"Frames: 2", b"Frames: 3"))
    assert "declares 3" in str(err) and "holds 2" in str(err)
    err = _error(SIMPLE.replace(b"Frames: 2", b"Frames: 1"))
    assert err.line == 20  # where the undeclared frame starts
    m = parse_bvh(SIMPLE.replace(b"Frames: 2", b"Frames: 3"), lenient=True)
    assert m.frame_count == 2 and "declares 3" in m.warnings[0]


def test_huge_declared_frame_count_allocates_nothing():
    tracemalloc.start()
    try:
        err = _error(SIMPLE.replace(b"Frames: 2", b"Frames: 1000000000000"))
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert "1000000000000" in str(err)
    assert peak < 5_000_000


@pytest.mark.parametrize(
    "edit, where",
    [
        ((b"HIERARCHY", b"HIERARCH"), (1, 1)),
        ((b"OFFSET 0.0 0.0 15.0", b"OFFSET 0.0 zero 15.0"), (8, 20)),
        ((b"CHANNELS 3 Zrotation", b"CHANNELS 3 Wrotation"), (9, 20)),
        ((b"CHANNELS 3", b"CHANNELS 4"), (10, 9)),
        ((b"JOINT End", b"JOINT"), (6, 10)),
        ((b"Frame Time: 0.033333333", b"Frame Time: 0"), (18, 13)),
    ],
)
def test_hierarchy_errors_point_at_the_token(edit, where):
    err = _error(SIMPLE.replace(*edit))
    assert (err.line, err.column) == where, str(err)


def test_unreadable_file_is_a_bvh_error(tmp_path):
    with pytest.raises(BVHError, match="cannot read"):
        read_bvh(tmp_path / "missing.bvh")


def test_deep_nesting_and_old_mac_line_endings():
    deep = b"HIERARCHY\n" + b"".join(
        (b"ROOT r" if i == 0 else b"JOINT j%d" % i) + b"\n{\nOFFSET 0 0 0\nCHANNELS 1 Xrotation\n" for i in range(300)
    ) + b"}\n" * 300 + b"MOTION\nFrames: 1\nFrame Time: 0.1\n" + b"0 " * 300 + b"\n"
    err = _error(deep)
    assert "nested more than" in str(err)
    cr = parse_bvh(SIMPLE.replace(b"\n", b"\r"))
    assert np.array_equal(cr.values, parse_bvh(SIMPLE).values)
    err = _error(SIMPLE.replace(b"\n", b"\r").replace(b"1.0 1.0 1.0 1.0 1.0", b"1.0 1.0 x 1.0 1.0", 1))
    assert (err.line, err.column) == (20, 9)


def test_end_site_listed_before_a_sibling_joint_round_trips():
    text = SIMPLE.decode()
    # Base gets its own End Site, listed before its JOINT child
    text = text.replace("    JOINT End\n", "    End Site\n    {\n        OFFSET 1.0 2.0 3.0\n    }\n    JOINT End\n", 1)
    m = parse_bvh(text)
    assert [e.parent for e in m.skeleton.end_sites] == [0, 1]
    again = parse_bvh(format_bvh(m))
    assert_same(m, again)
