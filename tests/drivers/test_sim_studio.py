"""rehearse/drivers/sim_studio.py: the simulated studio's timing (latency, jitter, drops) and its transports."""

from __future__ import annotations

import time

import numpy as np

from rehearse.config import MOCAP_PRESETS
from rehearse.drivers.osc.presets import load_preset
from rehearse.drivers.osc.receiver import MocapReceiver
from rehearse.drivers.sim_studio import SimSettings, SimStudio

JOINTS = ["a", "b"]


def _stream(settings: SimSettings, seconds: float = 1.0, frame_time: float = 0.01):
    pos = np.zeros((50, 2, 3))
    pos[:, 0, 0] = np.arange(50)
    quats = np.tile([1.0, 0, 0, 0], (50, 2, 1))
    preset = settings.preset
    with MocapReceiver(JOINTS if preset is None else ["Hips", "Spine"], preset=preset, frame_time=frame_time,
                       transport=settings.transport) as rx:
        names = JOINTS if preset is None else [str(preset.id_base), str(preset.id_base + 1)]
        sim = SimStudio(names, pos, quats, frame_time, port=rx.port, settings=settings)
        sim.start(time.time() + 0.05)
        got: list = []
        deadline = time.time() + 0.05 + seconds
        while time.time() < deadline:
            got += rx.poll(0.02)
        sim.stop()
        got += rx.poll(0.05)
    return sim, got, rx.stats


def test_latency_and_jitter_are_what_was_asked() -> None:
    sim, got, _ = _stream(SimSettings(latency=0.03, jitter=0.01, seed=2))
    delay = np.array([f.receive_time - f.source_time for f in got])  # source time = capture time
    # never early; about latency + jitter/2 in the middle (plus this machine's scheduling, under load a few ms)
    assert len(got) >= 90 and 0.03 <= delay.min() < 0.036 and 0.034 < np.median(delay) < 0.048
    assert delay.max() < 0.1 and (np.diff([f.receive_time for f in got]) >= -1e-4).all()  # order kept
    np.testing.assert_array_equal([f.positions[0, 0] for f in got[:10]], [f.index % 50 for f in got[:10]])


def test_drops_are_counted_on_both_sides() -> None:
    sim, got, stats = _stream(SimSettings(drop=0.2, seed=5))
    assert sim.dropped > 5 and sim.sent == len(got)
    assert stats.dropped == got[-1].index + 1 - len(got) - (0 if got[0].index == 0 else got[0].index)


def test_a_preset_over_tcp() -> None:
    sim, got, stats = _stream(SimSettings(preset=load_preset("natnet", MOCAP_PRESETS), transport="tcp"), 0.5)
    assert len(got) >= 40 and not sim.error and stats.junk == 0
    assert [f.index for f in got] == list(range(got[0].index, got[0].index + len(got)))
    np.testing.assert_array_equal(got[3].positions[0], [got[3].index % 50, 0, 0])


def test_only_a_positions_only_preset_may_send_without_rotations() -> None:
    import pytest

    pos = np.zeros((5, 2, 3))
    for settings in (SimSettings(), SimSettings(preset=load_preset("natnet", MOCAP_PRESETS))):  # both send rotations
        with pytest.raises(ValueError, match="quats .* are needed"):
            SimStudio(JOINTS, pos, None, 0.01, settings=settings)
    kinect = load_preset("kinectv2", MOCAP_PRESETS)
    sim = SimStudio(["SpineBase", "Head"], pos, None, 0.01, settings=SimSettings(preset=kinect))
    assert sim.quats is None and len(sim._packets(0, 0, 0.0)) == 3  # two joints and the frame's end message
