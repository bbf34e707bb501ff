"""drivers/osc/mocap.py's numbering by arrival (pure, with arrival times built here): ArrivalCounter live and
number_in_hindsight over a whole take tell a frame delayed past its slot (a busy machine's scheduler hiccup,
then a burst) from a frame really lost, and jitter of less than a frame moves no number."""

from __future__ import annotations

import numpy as np

from rehearse.config import MOCAP_PRESETS
from rehearse.drivers.osc.mocap import ArrivalCounter, number_in_hindsight
from rehearse.drivers.osc.presets import PresetAssembler, encode_preset_frame, load_preset

FT = 1 / 30  # s: a Kinect's frame time
T0 = 1_766_000_000.0  # s: Unix time of frame 0's slot
LATENCY = 0.015  # s: the least delay (network, scheduler)


def _arrivals(frames: int, seed: int, jitter_frames: float = 0.4) -> np.ndarray:
    """Arrival times (s) of frames 0..frames-1: the least delay plus up to ``jitter_frames`` of a frame more."""
    rng = np.random.default_rng(seed)
    return T0 + LATENCY + np.arange(frames) * FT + rng.uniform(0.0, jitter_frames * FT, frames)


def _hiccup(t: np.ndarray, frame: int, late_frames: float) -> np.ndarray:
    """``t`` with frame ``frame`` held ``late_frames`` frame times past its slot: the frames behind it that
    were due meanwhile come right after it (a burst), as a stalled receive thread reads them."""
    t = t.copy()
    t[frame] = T0 + LATENCY + (frame + late_frames) * FT
    for j in range(frame + 1, len(t)):
        t[j] = max(t[j], t[j - 1] + 1e-4)  # 0.1 ms apart in the burst, in order
    return t


def _live(t: np.ndarray) -> tuple[np.ndarray, ArrivalCounter]:
    c = ArrivalCounter(FT)
    return np.array([c.next(x) for x in t]), c


def test_a_frame_late_by_more_than_a_frame_then_a_burst_is_not_a_drop() -> None:
    true = np.arange(60)
    t = _hiccup(_arrivals(60, 1), 20, 1.6)
    t[0] = T0 + LATENCY  # the least delay, seen first
    live, c = _live(t)
    # live: frame 20 came after frame 21's slot began, so it was numbered 21; frame 21 came in the burst just
    # after, before the slot of 22 began: the jump was a delay, and the counter says so
    assert list(live[:20]) == list(range(20)) and live[20] == 21
    assert c.delayed == 1 and c.ahead == 1
    np.testing.assert_array_equal(np.diff(live[20:]), 1)  # no frame counted lost after the burst
    # over the whole take, every frame gets its own number back: none lost, none a frame late
    np.testing.assert_array_equal(number_in_hindsight(live, t, FT), true)
    for seed in range(20):  # wherever the least delay comes
        t = _hiccup(_arrivals(60, seed), 20, 1.6)
        np.testing.assert_array_equal(number_in_hindsight(_live(t)[0], t, FT), true)


def test_a_lost_frame_keeps_its_gap_live_and_in_hindsight_while_the_delay_varies_by_less_than_a_frame() -> None:
    keep = np.ones(60, bool)
    keep[[12, 40, 41]] = False  # frame 12 lost, and 40-41
    true = np.arange(60)[keep]
    for seed in range(20):
        t = _arrivals(60, seed, jitter_frames=0.7)
        t[0] = T0 + LATENCY  # live, the least delay is known from the first frame on
        t = t[keep]
        live, c = _live(t)
        np.testing.assert_array_equal(live, true)
        assert c.delayed == 0
        np.testing.assert_array_equal(number_in_hindsight(live, t, FT), true)
        # in hindsight the least delay may come at any frame (up to 3/4 of a frame's jitter: PHASE_SLACK)
        t = _arrivals(60, seed, jitter_frames=0.7)[keep]
        np.testing.assert_array_equal(number_in_hindsight(_live(t)[0], t, FT), true)


def test_a_drop_after_a_hiccup_is_still_counted_and_a_stall_of_frames_renumbered() -> None:
    # a hiccup of 1.6 frames at 10, a frame lost at 30 (after the burst), a stall of 2.7 frames at 45 (frames
    # 45-47 come together), and frame 50 lost just before another hiccup at 51.  (A frame lost inside a burst
    # cannot be placed: 51 late by 1.8 frames with 52 lost arrives as 51 lost and 52 late by 0.8.)
    keep = np.ones(70, bool)
    keep[[30, 50]] = False
    true = np.arange(70)[keep]
    for seed in range(20):
        t = _hiccup(_hiccup(_hiccup(_arrivals(70, seed), 10, 1.6), 45, 2.7), 51, 1.8)
        t[0] = T0 + LATENCY
        t = t[keep]
        live, c = _live(t)
        # live: the jumps at the hiccups at 10 and 51 (a frame) and at the stall at 45 (two frames) were
        # shown to be delays by the bursts after them; the losses at 30 and 50 are gaps.  So the numbers run
        # one too high from 10 on, three from 45, four from 51, and no lost frame is missed
        assert c.delayed == 4
        np.testing.assert_array_equal(live - true, np.searchsorted([10, 45, 45, 51], true, side="right"))
        np.testing.assert_array_equal(number_in_hindsight(live, t, FT), true)


def test_frames_late_at_the_start_move_the_origin_not_the_count() -> None:
    """The first frames came late: an earlier one after them moves the origin (no jump before it to blame)."""
    t = _arrivals(30, 4, jitter_frames=0.1)
    t[:3] += 0.8 * FT
    live, c = _live(t)
    np.testing.assert_array_equal(live, np.arange(30))
    assert c.delayed == 0 and c.ahead == 0


def test_a_kinect_stream_counts_a_hiccup_as_no_drop() -> None:
    """Through the Kinect preset (no frame number on the wire): the receiver's dropped count takes the
    delayed frame back, and still counts the frame really lost."""
    p = load_preset("kinectv2", MOCAP_PRESETS)
    rig = ["Spine", "Head", "LeftUpLeg", "LeftLeg"]
    asm = PresetAssembler(p, rig, FT)
    names = [s for s, target in p.joints if target in rig]
    names = sorted(names, key=lambda s: rig.index(dict(p.joints)[s]))
    t = _hiccup(_arrivals(40, 5), 15, 1.6)
    keep = np.ones(40, bool)
    keep[30] = False
    out: list = []
    for k, x in zip(np.arange(40)[keep], t[keep], strict=True):
        for pkt in encode_preset_frame(p, 0, names, np.full((4, 3), float(k))):
            asm.feed(pkt, float(x), out)
    asm.flush(out)
    assert len(out) == 39 and asm.stats.dropped == 1
    index = np.array([f.index for f in out])
    arrival = np.array([f.receive_time for f in out])
    got = number_in_hindsight(index, arrival, FT)
    np.testing.assert_array_equal(got, [int(f.positions[0, 0]) for f in out])  # each frame's own number
