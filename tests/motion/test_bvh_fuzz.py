"""Fuzzing the reader with mutated real files: it either reads them or raises BVHError with a place."""

from __future__ import annotations

import re

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from rehearse.motion.bvh import BVHError, parse_bvh

from .bvh_files import BUNDLED_BVH

SMALL = {
    name: (BUNDLED_BVH / name).read_bytes()
    for name in ("bvh_anim_test_simple.bvh", "pybvh_rotation_first_root.bvh", "pybvh_full_precision_frame_time.bvh")
}
WALK = (BUNDLED_BVH / "cmu_12_01_walk.bvh").read_bytes()
LOCATION = re.compile(r"^fuzz\.bvh:(\d+):(\d+): \S")


def check(data: bytes) -> None:
    """The contract: a Motion, or a BVHError whose message starts with file:line:column inside the file."""
    try:
        m = parse_bvh(data, "fuzz.bvh")
    except BVHError as err:
        match = LOCATION.match(str(err))
        assert match, str(err)
        n_lines = len(re.split(rb"\r\n|\r|\n", data))
        assert 1 <= err.line <= n_lines and err.column >= 1, str(err)
        assert "\n" not in str(err)
        return
    assert m.values.shape == (m.frame_count, m.skeleton.channel_count)
    assert np.isfinite(m.values).all() and m.frame_time > 0


@pytest.mark.parametrize("name", sorted(SMALL))
def test_truncation_at_every_byte(name):
    data = SMALL[name]
    full = parse_bvh(data)
    for cut in range(len(data)):
        try:
            m = parse_bvh(data[:cut], "fuzz.bvh")
        except BVHError as err:
            assert LOCATION.match(str(err)), str(err)
            continue
        # a cut can only go unnoticed inside the last number of the last frame
        assert m.skeleton == full.skeleton and m.frame_count == full.frame_count
        assert np.array_equal(m.values.ravel()[:-1], full.values.ravel()[:-1])


INSERTS = [b"nan", b"inf", b"-", b".", b"e", b"+", b"{", b"}", b"\n", b"\r", b"\t", b" ", b"0", b"9", b"1e400",
           b"ROOT", b"JOINT a b", b"End Site", b"MOTION", b"Frames: 1000000000000", b"CHANNELS 7", b"CHANNELS 0",
           b"OFFSET", b"\x00", b"\xff", b"\xc3\xa9", b"Frame Time:", b"1_0", b":"]

mutation = st.one_of(
    st.tuples(st.just("delete"), st.integers(0, 10**9), st.integers(1, 40)),
    st.tuples(st.just("insert"), st.integers(0, 10**9), st.sampled_from(INSERTS)),
    st.tuples(st.just("replace"), st.integers(0, 10**9), st.binary(min_size=1, max_size=1)),
    st.tuples(st.just("duplicate"), st.integers(0, 10**9), st.integers(1, 200)),
)


def mutate(data: bytes, ops) -> bytes:
    for op, pos, arg in ops:
        pos %= len(data) + 1
        if op == "delete":
            data = data[:pos] + data[pos + arg:]
        elif op == "insert":
            data = data[:pos] + arg + data[pos:]
        elif op == "replace":
            data = data[:pos] + arg + data[pos + 1:]
        else:
            data = data[:pos] + data[pos: pos + arg] + data[pos:]
        if not data:
            data = b" "
    return data


@settings(max_examples=1500, deadline=2000, suppress_health_check=[HealthCheck.too_slow])
@given(st.sampled_from(sorted(SMALL)), st.lists(mutation, min_size=1, max_size=4))
def test_mutated_small_files_only_raise_bvh_error(name, ops):
    check(mutate(SMALL[name], ops))


@settings(max_examples=80, deadline=3000, suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(mutation, min_size=1, max_size=3))
def test_mutated_real_walk_only_raises_bvh_error(ops):
    check(mutate(WALK, ops))


@settings(max_examples=60, deadline=2000)
@given(st.sampled_from([b"Frames: 2", b"CHANNELS 3", b"OFFSET 0.0 0.0 15.0", b"Frame Time: 0.033333333"]),
       st.sampled_from([b"9" * 5000, b"1" + b"0" * 400, b"-" + b"9" * 30, b"1e999999", b"." * 50, b"+" * 3]))
def test_absurd_numbers_in_the_header_are_bvh_errors(where, number):
    label = where.rsplit(b" ", 1)[0] if where.startswith(b"F") else where.split(b" ")[0]
    check(SMALL["bvh_anim_test_simple.bvh"].replace(where, label + b" " + number, 1))


HEADER_END = WALK.index(b"MOTION") + 40


@settings(max_examples=300, deadline=3000, suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(mutation, min_size=1, max_size=3))
def test_mutations_in_the_real_hierarchy_only_raise_bvh_error(ops):
    # positions folded into the hierarchy and header, where the grammar is
    ops = [(op, pos % HEADER_END, arg) for op, pos, arg in ops]
    check(mutate(WALK, ops))


@settings(max_examples=30, deadline=5000, suppress_health_check=[HealthCheck.too_slow])
@given(st.sampled_from(sorted(SMALL)), st.lists(mutation, min_size=1, max_size=4))
def test_memory_stays_proportional_to_the_input(name, ops):
    import tracemalloc

    data = mutate(SMALL[name], ops)
    tracemalloc.start()
    try:
        check(data)
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert peak < 2_000_000 + 200 * len(data)
