"""Resampling in time (rehearse.motion.resample): slerped rotations, linear positions, exact frames copied."""

from pathlib import Path

import numpy as np

from rehearse.motion.bvh import read_bvh
from rehearse.motion.resample import resample, sample_at
from rehearse.motion.rotations import euler_to_matrix, matrix_to_euler, matrix_to_quaternion, quaternion_to_matrix

TAKE = Path(__file__).resolve().parents[2] / "rehearse/data/bvh/cmu_60_10_salsa_lead_scaled.bvh"


def _slerp(q0, q1, t):
    """Textbook slerp of unit quaternions (..., 4) at fractions t (...), the short way round."""
    t = np.asarray(t, dtype=np.float64)[..., None]
    dot = np.sum(q0 * q1, axis=-1, keepdims=True)
    q1 = np.where(dot < 0, -q1, q1)
    theta = np.arccos(np.clip(np.abs(dot), -1.0, 1.0))
    with np.errstate(invalid="ignore", divide="ignore"):
        q = np.where(theta < 1e-9, (1 - t) * q0 + t * q1,
                     (np.sin((1 - t) * theta) * q0 + np.sin(t * theta) * q1) / np.sin(theta))
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


def _reference(motion, pos):
    """The textbook per-joint, per-frame-pair slerp through matrices."""
    sk = motion.skeleton
    i0 = np.floor(pos).astype(int)
    i1 = np.minimum(i0 + 1, motion.frame_count - 1)
    t = pos - i0
    v0, v1 = motion.values[i0], motion.values[i1]
    out = v0 + (v1 - v0) * t[:, None]
    for j, chans in enumerate(sk.channels):
        cols = [sk.channel_starts[j] + k for k, c in enumerate(chans) if c.endswith("rotation")]
        order = sk.rotation_order(j)
        if len(cols) != 3:
            continue
        q = _slerp(matrix_to_quaternion(euler_to_matrix(np.radians(v0[:, cols]), order)),
                  matrix_to_quaternion(euler_to_matrix(np.radians(v1[:, cols]), order)), t)
        ang = np.degrees(matrix_to_euler(quaternion_to_matrix(q), order))
        out[:, cols] = ang + 360.0 * np.round((out[:, cols] - ang) / 360.0)
    out[t == 0] = v0[t == 0]
    return out


def test_sample_at_matches_per_joint_slerp_on_a_real_take():
    m = read_bvh(TAKE)
    pos = np.linspace(0, m.frame_count - 1, 1733)  # more than one batch of frames, some on input frames
    got = sample_at(m, pos).values
    assert np.abs(got - _reference(m, pos)).max() < 1e-6  # degrees; the take passes near gimbal lock
    on = pos == np.floor(pos)
    assert np.array_equal(got[on], m.values[pos[on].astype(int)])  # copied bit for bit


def test_resample_keeps_the_time_span_and_the_unwrapped_angles():
    m = read_bvh(TAKE)
    r = resample(m, 1.0 / m.frame_time / 2)
    assert r.frame_count == (m.frame_count - 1) // 2 + 1
    assert np.array_equal(r.values, m.values[::2][: r.frame_count])  # every output frame is an input frame
    mid = sample_at(m, np.arange(m.frame_count - 1) + 0.5).values
    sk = m.skeleton
    j = 1  # a three-axis joint: the halfway rotation is the geodesic midpoint of its neighbours
    cols = [sk.channel_starts[j] + k for k in range(3)]
    order = sk.rotation_order(j)
    r0, r1, rm = (euler_to_matrix(np.radians(x[:, cols]), order) for x in (m.values[:-1], m.values[1:], mid))

    def angle(a, b):
        return np.arccos(np.clip((np.trace(np.swapaxes(a, -1, -2) @ b, axis1=-2, axis2=-1) - 1) / 2, -1, 1))

    assert np.allclose(angle(r0, rm), angle(rm, r1), atol=1e-6)
    assert np.allclose(angle(r0, rm) * 2, angle(r0, r1), atol=1e-6)
    # the angles stay on the branch of the linear guess: no 360-degree jumps from matrix_to_euler
    guess = (m.values[:-1] + m.values[1:]) / 2
    assert np.abs(mid[:, cols] - guess[:, cols]).max() < 180.0
