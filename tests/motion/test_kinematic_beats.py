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
LEAD = BUNDLED_BVH / "cmu_60_10_salsa_lead_scaled.bvh"
FOLLOW = BUNDLED_BVH / "cmu_61_10_salsa_follow_scaled.bvh"


@pytest.fixture(scope="module")
def salsa() -> dict[str, Motion]:
    """The lead and the follow of one CMU salsa take: same 1197 frames, same music."""
    return {"lead": read_bvh(LEAD), "follow": read_bvh(FOLLOW)}


def phase_gap(a: float, b: float, period: float) -> float:
    """|a - b| modulo the beat period, in -period/2 .. period/2."""
    return abs((a - b + period / 2) % period - period / 2)


def trimmed(m: Motion, start: int, stop: int) -> Motion:
    return Motion(m.skeleton, m.frame_time, m.values[start:stop])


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
    assert e.bpm == pytest.approx(60 / step, rel=0.05)
    assert e.confidence > 0.8
    # beats follow the heel strikes closely (the root bottoms out just after a foot lands)
    lag = (e.first_beat_s - onsets * m.frame_time) % e.period_s
    assert np.median(lag) < 0.15


def test_a_slow_walk_keeps_its_beats_on_its_steps():
    # the walk played at half speed: 47 steps a minute, below the tactus range; the octave
    # above it (beats halfway between the steps) is contradicted by the motion, so not chosen
    m = read_bvh(WALK)
    normal = estimate_beats(m)
    slow = estimate_beats(Motion(m.skeleton, 2 * m.frame_time, m.values))
    assert slow.bpm == pytest.approx(normal.bpm / 2, rel=0.02)
    assert phase_gap(slow.first_beat_s, 2 * normal.first_beat_s, slow.period_s) < 0.05 * slow.period_s


def test_a_still_figure_has_no_confident_beat():
    m = read_bvh(WALK)
    still = Motion(m.skeleton, m.frame_time, np.tile(m.values[100], (600, 1)))
    still.values[:, 5] += np.random.default_rng(1).normal(0, 0.01, 600)
    assert estimate_beats(still).confidence < 0.3


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_random_walk_noise_has_no_confident_beat(seed):
    m = read_bvh(WALK)
    rng = np.random.default_rng(seed)
    drift = np.cumsum(rng.normal(0, 0.5, (1200, m.values.shape[1])), axis=0)
    drift[:, :3] *= 0.2  # root position in cm-ish units, rotations in degrees
    noisy = Motion(m.skeleton, m.frame_time, np.tile(m.values[100], (1200, 1)) + drift)
    e = estimate_beats(noisy)
    assert e.confidence < 0.3
    assert np.isfinite(e.bpm) and 0 <= e.first_beat_s < e.period_s


@pytest.mark.parametrize("name", ["pybvh_rotation_first_root.bvh", "bvh_anim_test_simple.bvh"])
def test_a_take_too_short_for_two_beats_has_zero_confidence(name):
    m = read_bvh(BUNDLED_BVH / name)
    e = estimate_beats(m)
    assert e.confidence == 0.0 and np.isfinite(e.bpm)
    assert estimate_beats(m, bpm=90.0).bpm == 90.0


def test_a_clean_rhythm_is_more_confident_than_a_dance_and_a_dance_than_noise(salsa):
    clean = estimate_beats(synthetic(0.5, 0.1)).confidence
    dance = min(estimate_beats(m).confidence for m in salsa.values())
    m = read_bvh(WALK)
    still = Motion(m.skeleton, m.frame_time, np.tile(m.values[100], (600, 1)))
    still.values[:, 5] += np.random.default_rng(1).normal(0, 0.01, 600)
    assert clean > 0.8 > dance > estimate_beats(still).confidence - 0.05


def test_lead_and_follow_of_one_take_share_tempo_and_phase(salsa):
    lead, follow = estimate_beats(salsa["lead"]), estimate_beats(salsa["follow"])
    assert lead.bpm == pytest.approx(follow.bpm, rel=0.03)  # the same music: no octave between them either
    assert phase_gap(lead.first_beat_s, follow.first_beat_s, lead.period_s) < 0.1
    # the ~1.27 s hip cycle (four counts at the declared 120 fps) is two beats of the reported pulse
    assert lead.period_s * 2 == pytest.approx(1.27, rel=0.05)


@pytest.mark.parametrize("who", ["lead", "follow"])
def test_salsa_estimate_is_stable_when_the_take_is_trimmed(salsa, who):
    m = salsa[who]
    n, cut = m.frame_count, m.frame_count // 10
    full = estimate_beats(m)
    for start, stop in ((cut, n), (0, n - cut), (cut, n - cut)):
        e = estimate_beats(trimmed(m, start, stop))
        assert e.bpm == pytest.approx(full.bpm, rel=0.03), (start, stop)
        # the same beats, on the take's own clock
        assert phase_gap(e.first_beat_s + start * m.frame_time, full.first_beat_s, full.period_s) < 0.1


def test_beats_of_a_negative_offset_stay_inside_the_take():
    m = synthetic(0.5, 0.1)
    e = estimate_beats(m, bpm=120.0, first_beat_s=-0.2)
    assert e.first_beat_s == -0.2
    assert e.beat_times[0] == pytest.approx(0.3) and e.beat_times[-1] < m.duration_s


@pytest.mark.shared_data
def test_jumping_jacks_beat_twice_per_jack(shared_data):
    from scipy.signal import find_peaks

    from rehearse.motion.kinematics import forward_kinematics

    m = read_bvh(shared_data / "bvh" / "other" / "cmu1_jumping_jacks.bvh")
    e = estimate_beats(m)
    # one jack = arms up and down once: the wrists' highest and lowest points, on their own, give the cycle
    # (a spectrum of this 3.8-cycle clip is too coarse for that: its peak is 13 % off)
    wrists = [m.skeleton.index("LeftWrist"), m.skeleton.index("RightWrist")]
    y = forward_kinematics(m).positions[:, wrists, 1].mean(axis=1)
    span = np.ptp(y)
    tops, _ = find_peaks(y, prominence=0.3 * span)
    bottoms, _ = find_peaks(-y, prominence=0.3 * span)
    cycle_s = np.median(np.concatenate([np.diff(tops), np.diff(bottoms)])) * m.frame_time
    assert e.period_s == pytest.approx(cycle_s / 2, rel=0.05)  # "out" and "in" are one beat each
    # and every landing (a foot touching down) is a beat
    c = foot_contacts(m)
    landings = np.flatnonzero(np.diff(c.left.astype(int)) == 1) + 1
    assert e.period_s == pytest.approx(np.median(np.diff(landings)) * m.frame_time, rel=0.05)
    assert e.confidence > 0.8
    n, cut = m.frame_count, m.frame_count // 10
    for start, stop in ((cut, n), (0, n - cut)):
        assert estimate_beats(trimmed(m, start, stop)).bpm == pytest.approx(e.bpm, rel=0.03)
