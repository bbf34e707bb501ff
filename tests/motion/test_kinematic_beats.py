"""Tempo and beat phase from the motion itself."""

from __future__ import annotations

import numpy as np
import pytest

from rehearse.motion.bvh import read_bvh
from rehearse.motion.contacts import foot_contacts
from rehearse.motion.kinematic_beats import estimate_beats
from rehearse.motion.skeleton import Motion

from .bvh_files import BUNDLED_BVH

WALK = BUNDLED_BVH / "cmu_12_01_walk.bvh"


def synthetic(period_s: float, first_low_s: float, fps: float = 120.0, seconds: float = 8.0) -> Motion:
    """The walk skeleton holding one pose, swinging its arms and bouncing once per ``period_s``."""
    m = read_bvh(WALK)
    n = int(seconds * fps)
    t = np.arange(n) / fps
    values = np.tile(m.values[100], (n, 1))
    sk = m.skeleton
    # an arm swing over two beats: its speed is lowest at both ends, once per beat
    for arm in ("LeftArm", "RightArm"):
        col = sk.channel_index(sk.index(arm), "Zrotation")
        values[:, col] += 40 * np.sin(np.pi * t / period_s)
    ycol = sk.channel_index(0, "Yposition")
    values[:, ycol] -= 1.0 * np.cos(2 * np.pi * (t - first_low_s) / period_s)  # lowest on the beat
    return Motion(sk, 1 / fps, values)


@pytest.mark.parametrize("bpm, first", [(120.0, 0.1), (96.0, 0.3), (150.0, 0.05)])
def test_tempo_and_phase_of_a_known_rhythm(bpm, first):
    period = 60 / bpm
    e = estimate_beats(synthetic(period, first))
    assert e.bpm == pytest.approx(bpm, rel=0.02)
    assert abs((e.first_beat_s - first + period / 2) % period - period / 2) < 0.05 * period
    assert e.confidence > 0.8
    assert np.allclose(np.diff(e.beat_times), e.period_s)


def test_overrides_win_over_the_estimate():
    m = synthetic(0.5, 0.1)
    e = estimate_beats(m, bpm=100.0)
    assert e.bpm == 100.0 and e.confidence == 1.0
    e = estimate_beats(m, bpm=100.0, first_beat_s=0.25)
    assert e.first_beat_s == 0.25 and e.beat_times[0] == 0.25


def test_walk_tempo_is_its_step_rate():
    m = read_bvh(WALK)
    e = estimate_beats(m)
    c = foot_contacts(m)
    # heel strikes: where each foot's contact begins, both feet together
    onsets = np.sort(np.concatenate([np.flatnonzero(np.diff(f.astype(int)) == 1) + 1 for f in (c.left, c.right)]))
    step = np.median(np.diff(onsets)) * m.frame_time
    assert e.bpm == pytest.approx(60 / step, rel=0.1)
    assert e.confidence > 0.5


def test_a_still_figure_has_no_confident_beat():
    m = read_bvh(WALK)
    still = Motion(m.skeleton, m.frame_time, np.tile(m.values[100], (600, 1)))
    still.values[:, 5] += np.random.default_rng(1).normal(0, 0.01, 600)
    assert estimate_beats(still).confidence < 0.5


@pytest.mark.shared_data
def test_jumping_jacks_beat_twice_per_jack(shared_data):
    from rehearse.motion.kinematics import forward_kinematics

    m = read_bvh(shared_data / "bvh" / "other" / "cmu1_jumping_jacks.bvh")
    e = estimate_beats(m)
    # one jack = arms up and down once: the wrists' height, on its own, gives the cycle
    wrists = [m.skeleton.index("LeftWrist"), m.skeleton.index("RightWrist")]
    y = forward_kinematics(m).positions[:, wrists, 1].mean(axis=1)
    y = y - y.mean()
    spectrum = np.abs(np.fft.rfft(y, 8 * len(y)))
    freqs = np.fft.rfftfreq(8 * len(y), m.frame_time)
    cycle_s = 1 / freqs[1:][np.argmax(spectrum[1:])]
    assert e.period_s == pytest.approx(cycle_s / 2, rel=0.1)  # "out" and "in" are one beat each
