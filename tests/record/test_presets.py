"""A real bundled clip streamed through the simulated studio in each sender's preset, recorded into the library.

KinectV2-OSC and OSCeleton send positions only: the recorder fits rotations on
the clip's own rig, so the test compares joint positions (forward kinematics of
the take against the clip's).  NatNet and our scheme send rotations.
"""

from __future__ import annotations

import time

import numpy as np
import pytest

from rehearse.config import MOCAP_PRESETS
from rehearse.drivers.osc_mocap import MocapReceiver, load_preset
from rehearse.drivers.sim_studio import SimSettings, SimStudioProcess
from rehearse.library import StepLibrary
from rehearse.motion import Motion, forward_kinematics, read_bvh
from rehearse.motion.kinematics import skeleton_height
from rehearse.music.timeline import TempoMap
from rehearse.record.recorder import Recorder
from rehearse.record.retarget import rotations_from_positions
from rehearse.record.session import import_into_library
from rehearse.record.studio import clip_stream
from rehearse.record.take_log import read_take_log
from tests.conftest import BUNDLED

CLIP = BUNDLED / "bvh" / "cmu_12_01_walk.bvh"
METRE = 1 / 0.056  # the CMU rig's units per metre, roughly: senders in metres (or cm) make the scale to fit


@pytest.fixture(scope="module")
def clip():
    return read_bvh(CLIP)


def _record(clip, tmp_path, preset, transport="udp", stream_units=1.0, latency=0.02, jitter=0.002, drop=0.0):
    names, values, quats = clip_stream(clip, preset, stream_units)
    ft = clip.frame_time
    tmap = TempoMap.constant(240, (4, 4), 2)  # 1 s measures
    with MocapReceiver(clip.skeleton.names, preset=preset, frame_time=ft, transport=transport) as rx:
        settings = SimSettings(latency=latency, jitter=jitter, drop=drop, seed=4, preset=preset, transport=transport)
        # the sender in a process of its own, as the real ones are: a thread starved the receiver on a busy
        # machine (and was starved by it), and the natnet take lost a third of its frames to that alone
        sim = SimStudioProcess(names, values, quats, ft, port=rx.port, settings=settings)  # quats None: positions only
        rec = Recorder(rx, clip.skeleton, ft, tmap, log_path=tmp_path / f"{preset.name}.take", take=preset.name,
                       count_in=1, latency_s=latency, stream=preset.describe())
        t0 = time.time() + 0.05
        sim.start(t0)
        try:
            take = rec.run(t0)
        finally:
            sim.stop()
        stats = rx.stats
    assert not sim.error
    return take, rec, sim, stats


@pytest.mark.parametrize("name, transport, stream_units, tolerance", [
    ("rehearse", "udp", 1.0, 1e-3),
    ("natnet", "udp", METRE, 1e-3),
    ("kinectv2", "udp", METRE, 0.03),
    ("osceleton", "tcp", METRE / 100, 0.03),  # centimetres, over OSC 1.1 TCP (SLIP)
])
def test_clip_through_each_preset_lands_in_the_library(clip, tmp_path, name, transport, stream_units, tolerance):
    preset = load_preset(name, MOCAP_PRESETS)
    if name == "kinectv2":  # a Kinect runs at 30 Hz, and its frames are numbered by arrival: send them at 30 Hz
        clip = Motion(clip.skeleton, clip.frame_time * 4, clip.values[::4])
    take, rec, sim, stats = _record(clip, tmp_path, preset, transport, stream_units)
    ft = clip.frame_time
    log = read_take_log(rec.log_path)
    assert log.header["stream"]["preset"] == name
    assert stats.junk == stats.unknown_address == stats.unknown_joint == stats.bad_arguments == 0
    # the sim skips no frame (drop 0; a starved sender sends late, and says how late in behind_s), so every
    # frame the take lacks was lost by the receive path, and the receiver must have counted it
    why = f"sender: {sim.sent} sent, {sim.dropped} dropped, {sim.behind_s:.3f} s behind its clock; rx: {stats.line()}"
    assert take.received >= 2.9 / ft and take.missing <= 2, why
    assert stats.frames <= sim.sent, why  # (sim.dropped is 0 by construction: drop 0)
    if name != "kinectv2":  # numbered by the sender: each frame filled in is a gap or a torn frame it reported
        assert take.missing <= stats.dropped + stats.incomplete and int(log.index.max()) < sim.sent, why
    # on the beat: the sim captured frame k at start_time + k*ft; the take starts within a frame of the truth
    k0 = int(log.index.min())
    sim_k0 = k0 if name != "kinectv2" else 0  # the Kinect sends no frame number: counted from the first arrival
    truth = sim.start_time + sim_k0 * ft - rec.t_zero
    assert abs(take.take_start_s - truth) < ft, (take.take_start_s, truth)
    # the same body: every joint the preset carries is where the clip had it (FK of the take vs the clip)
    frames = (sim_k0 + np.arange(take.motion.frame_count)) % clip.frame_count
    got = forward_kinematics(take.motion).positions
    want = forward_kinematics(clip).positions[frames]
    carried = [clip.skeleton.index(t) for _, t in preset.joints if t] if preset.joints else list(range(31))
    err = np.linalg.norm(got[:, carried] - want[:, carried], axis=-1)
    height = skeleton_height(clip)
    assert np.percentile(err, 99) < tolerance * height, (name, err.max(), height)
    clips = import_into_library(take, tmp_path / "lib")
    assert [(c.first_measure, c.last_measure) for c in clips] == [(1, 1), (2, 2)]
    with StepLibrary.open(tmp_path / "lib") as lib:
        assert lib.motion(clips[0].id).frame_count >= 0.95 / ft


def test_positions_to_rotations_round_trip_on_real_clips():
    """Positions from FK of a real clip -> rotations by swing -> FK again: the same joint positions."""
    for name in ("cmu_12_01_walk.bvh", "cmu_60_10_salsa_lead_scaled.bvh"):
        m = read_bvh(BUNDLED / "bvh" / name)
        sk = m.skeleton
        world = forward_kinematics(m).positions
        from rehearse.record.recorder import joint_arrays_to_values

        pos, q = rotations_from_positions(sk, world)
        again = forward_kinematics(Motion(sk, m.frame_time, joint_arrays_to_values(sk, pos, q))).positions
        height = np.ptp(world[..., 1])
        assert np.abs(again - world).max() < 1e-6 * height, name
        # only some joints streamed (a Kinect's 21 on the CMU rig), root given: still exact at those joints
        # root not given (OSCeleton): placed by a rigid fit, within 1 % of the body's height
        if name.startswith("cmu_12"):
            kin = load_preset("kinectv2", MOCAP_PRESETS)
            carried = np.array([n in {t for _, t in kin.joints if t} for n in sk.names])
            for drop_root, tol in ((False, 1e-6), (True, 0.01)):
                mask = carried.copy()
                mask[0] = not drop_root
                part = np.where(mask[None, :, None], world, np.nan)
                pos, q = rotations_from_positions(sk, part)
                again = forward_kinematics(Motion(sk, m.frame_time, joint_arrays_to_values(sk, pos, q))).positions
                assert np.abs(again - world)[:, mask].max() < tol * height, (drop_root, np.abs(again - world).max())
        # a rotated, translated copy of the body gives the same answer moved with it
        rot = np.array([[0.0, 0, 1], [0, 1, 0], [-1, 0, 0]])
        moved = world @ rot.T + [5.0, 0.0, -3.0]
        pos, q = rotations_from_positions(sk, moved)
        again = forward_kinematics(Motion(sk, m.frame_time, joint_arrays_to_values(sk, pos, q))).positions
        assert np.abs(again - moved).max() < 1e-6 * height


def test_stream_axes_and_units_round_trip():
    """Skeleton axis i is sign * stream axis: a sender with z up and x mirrored, in metres, and back."""
    from rehearse.record.retarget import apply_axes, unapply_axes

    stream = np.array([[1.0, 2.0, 3.0], [-4.0, 0.5, 6.0]])
    axes = ["-x", "z", "y"]  # skeleton x = -stream x, skeleton y (up) = stream z, skeleton z = stream y
    skel = apply_axes(stream, axes, 100.0)
    np.testing.assert_array_equal(skel, [[-100.0, 300.0, 200.0], [400.0, 600.0, 50.0]])
    np.testing.assert_allclose(unapply_axes(skel, axes, 100.0), stream)
