"""Forward kinematics against Blender's BVH importer (committed references) and bvhio, plus its maths."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from rehearse.motion import quaternions
from rehearse.motion.bvh import parse_bvh, read_bvh
from rehearse.motion.kinematics import forward_kinematics, metres_per_unit, rest_pose, skeleton_height, up_axis
from rehearse.motion.rotations import euler_to_matrix, matrix_to_euler, matrix_to_quaternion, quaternion_to_matrix

from .bvh_files import BUNDLED, BUNDLED_BVH, REAL

REFERENCE = Path(__file__).parent / "reference"
REFERENCED = sorted(n for n in REAL if (REFERENCE / (Path(n).stem + ".json")).exists())


def check_against_reference(path: Path, dtype: type = np.float64) -> float:
    ref = json.loads((REFERENCE / (path.stem + ".json")).read_text())
    assert ref["sha256"] == hashlib.sha256(path.read_bytes()).hexdigest(), "reference made from another file"
    m = read_bvh(path)
    assert list(m.skeleton.names) == ref["joints"]
    frames = [int(f) for f in ref["frames"]]
    mine = forward_kinematics(m, frames, dtype=dtype).positions
    blender = np.array([ref["frames"][str(f)] for f in frames])
    height = skeleton_height(m)
    err = float(np.abs(mine - blender).max())
    assert err <= 1e-4 * height, f"{path.name}: {err} > 1e-4 x height {height}"
    return err


def test_every_real_file_except_noncommercial_has_a_blender_reference():
    assert set(REFERENCED) == {n for n in REAL if not n.startswith("noncommercial/")}


@pytest.mark.shared_data
@pytest.mark.parametrize("name", REFERENCED)
def test_fk_matches_blender_on_real_files(shared_data, name):
    check_against_reference(shared_data / "bvh" / name)


@pytest.mark.parametrize("dtype", [np.float64, np.float32])
@pytest.mark.parametrize("name", BUNDLED)
def test_fk_matches_blender_on_bundled_copies(name, dtype):
    check_against_reference(BUNDLED_BVH / name, dtype)


@pytest.mark.shared_data
@pytest.mark.parametrize("name", ["noncommercial/bandai1_dance-short_normal_001.bvh", "dance/rokoko_jesse_dance.bvh"])
def test_fk_matches_bvhio_where_position_channels_sit_on_every_joint(shared_data, name):
    # The Bandai file (not redistributable, so no committed reference) has 6 channels on every
    # joint; position channels must replace the OFFSET, not add to it.
    bvhio = pytest.importorskip("bvhio")
    path = shared_data / "bvh" / name
    m = read_bvh(path)
    root = bvhio.readAsHierarchy(str(path))
    joints = [j for j, _, _ in root.layout()]
    height = skeleton_height(m)
    for f in (0, m.frame_count // 2, m.frame_count - 1):
        root.loadPose(f)
        theirs = np.array([list(j.PositionWorld) for j in joints])
        assert [j.Name for j in joints] == list(m.skeleton.names)
        mine = forward_kinematics(m, [f]).positions[0]
        assert np.abs(mine - theirs).max() <= 1e-4 * height


def test_euler_order_is_applied_as_listed():
    rng = np.random.default_rng(7)
    angles = rng.uniform(-np.pi, np.pi, (200, 3))
    for order in ("ZXY", "ZYX", "XYZ", "YXZ", "XZY", "YZX"):
        # scipy's upper-case orders are intrinsic rotations: the same product Ra Rb Rc
        expected = Rotation.from_euler(order, angles).as_matrix()
        assert np.allclose(euler_to_matrix(angles, order), expected, atol=1e-12)
        back = matrix_to_euler(expected, order)
        assert np.allclose(euler_to_matrix(back, order), expected, atol=1e-12)


def test_quaternions_and_slerp():
    rng = np.random.default_rng(3)
    m = Rotation.random(50, random_state=4).as_matrix()
    q = matrix_to_quaternion(m)
    assert np.allclose(quaternion_to_matrix(q), m, atol=1e-12)
    q0, q1 = q[:25], q[25:]
    t = rng.uniform(0, 1, 25)
    mid = quaternions.slerp(q0.T, q1.T, t).T  # component-major in and out
    # the angle from q0 is t times the whole angle
    whole = (Rotation.from_matrix(m[:25]).inv() * Rotation.from_matrix(m[25:])).magnitude()
    part = (Rotation.from_matrix(m[:25]).inv() * Rotation.from_matrix(quaternion_to_matrix(mid))).magnitude()
    assert np.allclose(part, t * whole, atol=1e-9)


def test_zero_channels_give_the_rest_pose_and_root_rotation_turns_everything():
    m = read_bvh(BUNDLED_BVH / "cmu_12_01_walk.bvh")
    zero = np.zeros((1, m.skeleton.channel_count))
    pose = forward_kinematics(type(m)(m.skeleton, m.frame_time, zero))
    rest, ends = rest_pose(m.skeleton)
    assert np.allclose(pose.positions[0], rest) and np.allclose(pose.end_sites[0], ends)
    turned = zero.copy()
    turned[0, m.skeleton.channel_index(0, "Yrotation")] = 90.0
    p = forward_kinematics(type(m)(m.skeleton, m.frame_time, turned)).positions[0]
    assert np.allclose(p, rest @ Rotation.from_euler("y", 90, degrees=True).as_matrix().T, atol=1e-9)


def test_position_channels_replace_the_offset():
    text = (BUNDLED_BVH / "bvh_anim_test_simple.bvh").read_text()
    m = parse_bvh(text.replace("OFFSET 0.0 0.0 0.0", "OFFSET 5.0 6.0 7.0", 1))
    pose = forward_kinematics(m)
    assert np.allclose(pose.positions[:, 0], m.values[:, :3])


def test_frame_subset_equals_slice_of_all_frames_and_rotations_are_orthonormal():
    m = read_bvh(BUNDLED_BVH / "cmu_60_10_salsa_lead_scaled.bvh")
    full = forward_kinematics(m, rotations=True)
    some = forward_kinematics(m, [5, 1100, 3], rotations=True)
    assert np.array_equal(some.positions, full.positions[[5, 1100, 3]])
    r = full.rotations[::97]
    assert np.allclose(r @ np.swapaxes(r, -1, -2), np.eye(3), atol=1e-12)


@pytest.mark.parametrize("name", ["cmu_60_10_salsa_lead_scaled.bvh", "cmu_61_10_salsa_follow_scaled.bvh",
                                  "cmu_12_01_walk.bvh"])
def test_up_axis_is_the_one_the_feet_stand_on(name):
    m = read_bvh(BUNDLED_BVH / name)
    axis, sign = up_axis(m)
    pose = forward_kinematics(m)
    allp = np.concatenate([pose.positions, pose.end_sites], axis=1) * sign
    height = skeleton_height(m)
    lowest = allp[:, :, axis].min(axis=1)
    floor = np.median(lowest)
    # something touches the floor all take long: the lowest point barely moves along "up"
    assert np.mean(np.abs(lowest - floor) < 0.1 * height) > 0.9
    # and the root is well above it
    assert np.median(allp[:, m.skeleton.roots[0], axis] - lowest) > 0.35 * height


def test_salsa_scaled_to_metres_is_recognised():
    m = read_bvh(BUNDLED_BVH / "cmu_60_10_salsa_lead_scaled.bvh")
    assert up_axis(m) == (1, 1.0)
    assert metres_per_unit(skeleton_height(m)) == 1.0
    walk = read_bvh(BUNDLED_BVH / "cmu_12_01_walk.bvh")
    assert 1.3 < skeleton_height(walk) * metres_per_unit(skeleton_height(walk)) < 2.0


def test_sincos_degrees_is_accurate_everywhere():
    from rehearse.motion.rotations import sincos_degrees

    special = np.array([0.0, 90.0, -90.0, 180.0, -180.0, 270.0, 360.0, 45.0, -0.0, 1e4, 179.9999999999, 90.0000001])
    d = np.concatenate([np.random.default_rng(5).uniform(-1080, 1080, 100_000), special])
    s, c = sincos_degrees(d)
    # reference: numpy on the exactly reduced angle (radians(1e4) itself would round by ~2e-14);
    # ours rounds d * pi / 360 once, so its error grows with |d| like numpy's on unreduced radians
    reduced = np.radians(d - 360.0 * np.round(d / 360.0))
    bound = 4e-16 + 2 * np.spacing(np.abs(d) * np.pi / 360)
    assert np.all(np.abs(s - np.sin(reduced)) <= bound)
    assert np.all(np.abs(c - np.cos(reduced)) <= bound)
    assert np.abs(s - np.sin(reduced))[np.abs(d) <= 360].max() < 1.5e-15
    # whole and half turns come out within a rounding of 0 and +-1
    turns = d[-12:] % 180 == 0
    assert np.all(np.abs(s[-12:][turns]) < 3e-16) and np.all(np.abs(np.abs(c[-12:][turns]) - 1) < 3e-16)
    assert np.allclose(s * s + c * c, 1.0, atol=4e-16 * 8, rtol=0)
