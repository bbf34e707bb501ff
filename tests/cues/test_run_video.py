"""Rehearsal video on the show clock: `cues run --camera SOURCE --video FOLDER` and the recorder under it."""

from __future__ import annotations

import json
import time

import cv2
import numpy as np
import pytest

from rehearse.cli import main
from rehearse.cues.clocks import InternalClock
from rehearse.cues.video import ShowVideo
from rehearse.drivers.camera import Camera
from rehearse.drivers.sim_camera import SimCamera
from rehearse.footage import DriverClock, read_footage
from rehearse.music.timeline import TempoMap
from rehearse.show.cues import cues_from_json
from rehearse.show.document import new_show, save_show


def grey(_t: float) -> np.ndarray:
    return np.full((24, 32, 3), 90, np.uint8)


def test_frames_carry_the_show_time_of_their_capture_at_a_rate_override(tmp_path) -> None:
    """A camera 120 ms late (+ up to 10 ms jitter) on a show clock running at 200 %: every stamp is the show
    time at which the frame was taken, within one frame, once the camera's latency is known."""
    fps, latency, jitter = 30.0, 0.12, 0.01
    clock = InternalClock()
    clock.set_rate(2.0)
    clock.start()
    while clock.now(time.monotonic()) < 0.3:  # the camera starts inside measure 1: its first frame, give or take one, is too
        time.sleep(0.005)
    sim = SimCamera(grey, fps, latency, jitter, frames=30, seed=3)
    tm = TempoMap.constant(120, measures=8)
    video = ShowVideo(Camera("sim", capture=sim), tmp_path / "v", clock, latency_s=latency + jitter / 2,
                      tempo_map=tm, latency_from="test").start()
    assert video.wait_ended(10.0)
    stats = video.stop()
    assert stats.frames == len(sim.truth) == 30 and stats.off_clock == 0 and stats.late == 0 and not stats.error
    footage = read_footage(tmp_path / "v")
    assert footage.clock == "show" and footage.latency_s == pytest.approx(latency + jitter / 2)
    truth = np.array([clock.now(shown) for shown, _ in sim.truth])
    err = footage.times_s - truth
    frame_show_s = 2.0 / fps  # one frame of show time at 200 %
    assert np.abs(err).max() <= frame_show_s, err
    # not taking the latency off would put every stamp 2 × 125 ms late in show time: the test can fail
    assert np.abs(err + 2 * (latency + jitter / 2)).min() > frame_show_s
    side = json.loads((tmp_path / "v" / "show-clock.json").read_text())
    first = tm.seconds_to_measure_beat(footage.times_s[0])
    assert side["frames"] == 30 and side["latency_from"] == "test"
    assert side["from"]["measure"] == int(first[0]) == 1 and side["from"]["beat"] == round(float(first[1]), 2)
    assert "30 frames, 0 dropped" in video.summary() and f"from measure 1 beat {side['from']['beat']:g}" in video.summary()


def test_frames_before_the_clock_runs_are_not_kept(tmp_path) -> None:
    """Before the first GO the internal clock is stopped: those frames have no show time and are counted."""
    clock = InternalClock()
    sim = SimCamera(grey, 30.0, 0.0, frames=40)
    video = ShowVideo(Camera("sim", capture=sim), tmp_path / "v", clock).start()
    deadline = time.monotonic() + 5.0
    while len(sim.truth) < 10 and time.monotonic() < deadline:  # ten frames taken before the GO
        time.sleep(0.01)
    clock.start()
    stats = video.stop() if video.wait_ended(10.0) else None
    assert stats is not None and stats.off_clock >= 9 and stats.frames >= 1
    times = read_footage(tmp_path / "v").times_s
    assert (np.diff(times) >= 0).all() and times[0] >= 0


def test_a_midi_clock_stamps_the_frames_once_it_starts(tmp_path) -> None:
    """The same recorder chasing a MIDI clock (120 bpm, fed in real time): frames before its START are off the
    clock; after it, each is stamped with the song position at its capture, within a frame."""
    import threading

    from rehearse.cues.clocks import MidiClockSource

    tm = TempoMap.constant(120, measures=8)
    clock = MidiClockSource(tm)
    clock.start()
    sim = SimCamera(grey, 30.0, 0.05, frames=45, seed=5)
    video = ShowVideo(Camera("sim", capture=sim), tmp_path / "v", clock, latency_s=0.05, tempo_map=tm).start()
    started: list[float] = []

    def sender() -> None:  # START 0.4 s in, then a clock every 1/48 s (24 per quarter at 120 bpm)
        t0 = time.monotonic() + 0.4
        time.sleep(0.4)
        clock.feed(b"\xfa", t0)
        started.append(t0)
        for k in range(1, 24 * 4):
            time.sleep(max(0.0, t0 + k / 48 - time.monotonic()))
            clock.feed(b"\xf8", time.monotonic())

    feeder = threading.Thread(target=sender, daemon=True)
    feeder.start()
    assert video.wait_ended(10.0)
    feeder.join(5.0)
    stats = video.stop()
    footage = read_footage(tmp_path / "v")
    assert stats.off_clock >= 6 and stats.late == 0 and stats.frames + stats.off_clock == 45 and stats.frames >= 20
    # the frames kept are the last ones taken; song seconds = seconds since START (120 bpm from the top)
    truth = np.array([shown for shown, _ in sim.truth[-stats.frames:]]) - started[0]
    assert np.abs(footage.times_s - truth).max() <= 1 / 30


def test_driver_timestamps_keep_their_spacing_through_arrival_jitter() -> None:
    """The least-delayed arrival maps driver time onto the monotonic clock: late arrivals keep their times."""
    m = DriverClock()
    driver = np.arange(10) / 30.0
    arrivals = 100 + driver + 0.05 + np.array([0.0, 0.02, 0.0, 0.03, 0.01, 0.0, 0.04, 0.0, 0.0, 0.02])
    got = np.array([m.capture(d, a) for d, a in zip(driver, arrivals, strict=True)])
    np.testing.assert_allclose(got, 100 + driver + 0.05, atol=1e-9)


def test_a_stall_keeps_the_driver_times_and_a_restarted_stream_clock_is_followed() -> None:
    m = DriverClock(restart_frames=15)
    for k in range(30):
        m.capture(k / 30, 100 + k / 30 + 0.05)
    # this process stalls 1.5 s: 45 frames come in one burst, then on time again; each keeps its own time
    burst = [m.capture(k / 30, 100 + 75 / 30 + 0.05 + (k - 30) * 0.001) for k in range(30, 75)]
    np.testing.assert_allclose(burst, 100 + np.arange(30, 75) / 30 + 0.05, atol=1e-9)
    # the stream restarts its clock at 0 (10 s after it began): after 15 frames the new clock is followed
    got = [m.capture(k / 30, 110 + k / 30 + 0.05) for k in range(30)]
    np.testing.assert_allclose(got[15:], 110 + np.arange(15, 30) / 30 + 0.05, atol=1e-9)


@pytest.fixture(scope="module")
def clip(tmp_path_factory):
    """A 3 s, 30 fps 64×48 MJPG clip (a file played as a camera)."""
    path = tmp_path_factory.mktemp("cam") / "cam.avi"
    out = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 30.0, (64, 48))
    for k in range(90):
        out.write(np.full((48, 64, 3), k * 2, np.uint8))
    out.release()
    return path


def test_cues_run_records_the_camera_on_the_show_clock(tmp_path, clip, capsys) -> None:
    tm = TempoMap.constant(240, measures=8)
    show = new_show(tm, 2, "video test")
    show.cues = cues_from_json([{"number": "1", "label": "go", "trigger": {"type": "go"}, "actions": []},
                 {"number": "2", "label": "m3", "trigger": {"type": "at", "measure": 3, "beat": 1}, "actions": []}])
    save_show(show, tmp_path / "show.json")
    code = main(["cues", "run", str(tmp_path / "show.json"), "--headless", "--start", "now", "--camera", str(clip),
                 "--video", str(tmp_path / "video"), "--camera-latency", "0.05"])
    out = capsys.readouterr().out
    assert code == 0, out
    footage = read_footage(tmp_path / "video")
    assert footage.clock == "show" and footage.latency_s == 0.05 and len(footage) >= 45
    t = footage.times_s
    # the clock runs from the start (--start now): frames from show time ≈ 0 (less the latency) to the end of
    # the run, which is measure 3, 2 s in at 240 bpm (and 2.9 s, the clip's end, at most)
    assert (np.diff(t) > 0).all() and -0.2 < t[0] < 0.5 and 2.0 - 0.1 <= t[-1] <= 3.0
    line = next(x for x in out.splitlines() if x.startswith("video "))
    assert f"{len(footage)} frames" in line and "to measure 3 beat 1" in line and "(--camera-latency)" in line


def test_camera_and_video_go_together(tmp_path, capsys) -> None:
    show = new_show(TempoMap.constant(240, measures=2), 2, "x")
    save_show(show, tmp_path / "show.json")
    assert main(["cues", "run", str(tmp_path / "show.json"), "--headless", "--camera", "0"]) != 0
    assert "--camera SOURCE and --video FOLDER go together" in capsys.readouterr().err
