"""rehearse/record/recorder.py with rehearse/drivers/sim_studio.py: a real BVH clip streamed over OSC, on the beat."""

from __future__ import annotations

import numpy as np
import pytest

from rehearse.drivers.osc_mocap import MocapReceiver
from rehearse.drivers.sim_studio import SimSettings, SimStudio
from rehearse.library import StepLibrary
from rehearse.motion import read_bvh
from rehearse.motion.rotations import quaternion_to_matrix
from rehearse.music.timeline import TempoMap
from rehearse.record.recorder import (
    Recorder,
    RecordError,
    joint_arrays_to_values,
    motion_to_joint_arrays,
    recover_take,
    take_from_log,
)
from rehearse.record.session import import_into_library
from rehearse.record.take_log import TakeLogError, read_take_log
from tests.conftest import BUNDLED

CLIP = BUNDLED / "bvh" / "cmu_12_01_walk.bvh"


@pytest.fixture(scope="module")
def clip():
    return read_bvh(CLIP)


def test_joint_arrays_round_trip_the_rotations(clip) -> None:
    names, pos, q = motion_to_joint_arrays(clip)
    vals = joint_arrays_to_values(clip.skeleton, pos, q)
    _, pos2, q2 = motion_to_joint_arrays(type(clip)(clip.skeleton, clip.frame_time, vals))
    np.testing.assert_allclose(pos2, pos, atol=1e-9)
    np.testing.assert_allclose(quaternion_to_matrix(q2), quaternion_to_matrix(q), atol=1e-9)
    assert names == list(clip.skeleton.names)


def _record(clip, tmp_path, settings: SimSettings, latency_s: float, tmap: TempoMap, count_in: int = 1):
    names, pos, q = motion_to_joint_arrays(clip)
    with MocapReceiver(names) as rx:
        sim = SimStudio(names, pos, q, clip.frame_time, port=rx.port, settings=settings)
        rec = Recorder(rx, clip.skeleton, clip.frame_time, tmap, log_path=tmp_path / "t.take", take="walk",
                       count_in=count_in, latency_s=latency_s)
        seen = []
        import time

        t0 = time.time() + 0.05
        sim.start(t0)  # the "dancer" starts with the count-in
        try:
            take = rec.run(t0, progress=seen.append)
        finally:
            sim.stop()
    return take, rec, sim, seen, (names, pos, q)


def test_frames_land_on_the_beat_within_one_frame(clip, tmp_path) -> None:
    tmap = TempoMap.constant(240, (4, 4), 2)  # 1 s measures: a 3 s take with the count-in
    latency = 0.040
    s = SimSettings(latency=latency, jitter=0.004, drop=0.03, seed=3)
    take, rec, sim, seen, (_, pos, q) = _record(clip, tmp_path, s, latency, tmap)
    dt = clip.frame_time
    # truth: the sim's frame k was captured at sim.start_time + k*dt; the first kept frame is k0
    log = read_take_log(rec.log_path)
    k0 = int(log.index.min())
    truth = sim.start_time + k0 * dt - rec.t_zero
    assert abs(take.take_start_s - truth) < dt, (take.take_start_s, truth)
    assert take.missing >= 1 and sim.dropped >= 1  # drops happened and were filled in
    # the values are the clip's, frame for frame (rotations compared as matrices)
    _, pos2, q2 = motion_to_joint_arrays(take.motion)
    frames = (k0 + np.arange(len(pos2))) % len(pos)
    received = np.isin(k0 + np.arange(len(pos2)), log.index)
    np.testing.assert_allclose(pos2[received], pos[frames][received], atol=1e-3)
    np.testing.assert_allclose(quaternion_to_matrix(q2[received]), quaternion_to_matrix(q[frames][received]),
                               atol=1e-5)
    # without the latency calibration the take would sit a latency late: the test can tell
    late = take_from_log(log, latency_s=0.0)
    assert late.take_start_s - truth == pytest.approx(latency, abs=dt)
    # the sender's timetags are capture times here: on the source clock no latency is to be taken off
    by_source = take_from_log(log, latency_s=0.0, clock="source")
    assert abs(by_source.take_start_s - truth) < 1e-3
    # progress: count-in first, then measures 1 and 2
    phases = [(p.phase, p.measure) for p in seen]
    assert phases.index(("count-in", 0)) < phases.index(("recording", 1)) < phases.index(("recording", 2))
    assert {p for p, _ in phases} <= {"waiting", "count-in", "recording"}
    assert seen[-1].frames > 0
    # into the library, cut into the song's measures
    clips = import_into_library(take, tmp_path / "lib")
    assert [(c.first_measure, c.last_measure) for c in clips] == [(1, 1), (2, 2)]
    with StepLibrary.open(tmp_path / "lib") as lib:
        assert lib.conn.execute("SELECT COUNT(*) FROM clips").fetchone()[0] == 2


def test_recovered_log_and_silent_source(clip, tmp_path) -> None:
    tmap = TempoMap.constant(240, (4, 4), 1)
    names, pos, q = motion_to_joint_arrays(clip)
    with MocapReceiver(names) as rx:
        sim = SimStudio(names, pos, q, clip.frame_time, port=rx.port)
        rec = Recorder(rx, clip.skeleton, clip.frame_time, tmap, log_path=tmp_path / "s.take", take="s",
                       count_in=1)
        import threading
        import time

        t0 = time.time()
        sim.start(t0)
        threading.Timer(0.4, sim.stop).start()  # the source dies in the count-in
        seen = []
        take = rec.run(t0, progress=seen.append)
    assert any("no frames from the source" in p.warning for p in seen)
    assert any("no frames" in w for w in take.warnings)
    # a log cut short (a crash) is still a take
    data = rec.log_path.read_bytes()
    rec.log_path.write_bytes(data[: len(data) - 100])
    again = recover_take(rec.log_path)
    assert again.recovered and again.received < take.received
    hlen = 12 + int.from_bytes(data[8:12], "little")
    rec.log_path.write_bytes(data[: hlen + 10])  # header, then a torn first frame: nothing to keep
    with pytest.raises(RecordError, match="0 frame"):
        recover_take(rec.log_path)
    rec.log_path.write_bytes(data[:300])
    with pytest.raises(TakeLogError, match="header is damaged"):
        recover_take(rec.log_path)


def test_junk_flood_loses_no_legitimate_frame(clip, tmp_path) -> None:
    import socket
    import threading
    import time

    from rehearse.drivers.osc_mocap import encode_message

    tmap = TempoMap.constant(240, (4, 4), 1)
    names, pos, q = motion_to_joint_arrays(clip)
    rng = np.random.default_rng(9)
    junk = [rng.bytes(int(n)) for n in rng.integers(1, 300, 200)]
    junk += [encode_message("/rehearse/j", "iii", 1, 2, 3), encode_message("/nobody/home", "f", 1.0),
             encode_message("/rehearse/frame", "s", "x")]
    with MocapReceiver(names) as rx:
        sim = SimStudio(names, pos, q, clip.frame_time, port=rx.port)
        rec = Recorder(rx, clip.skeleton, clip.frame_time, tmap, log_path=tmp_path / "j.take", take="j", count_in=0)
        stop = threading.Event()

        def flood() -> None:
            s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            i = 0
            while not stop.is_set():
                s.sendto(junk[i % len(junk)], ("127.0.0.1", rx.port))
                i += 1
                if i % 20 == 0:
                    time.sleep(0.001)
            s.close()

        t = threading.Thread(target=flood)
        t0 = time.time()
        sim.start(t0)
        t.start()
        try:
            take = rec.run(t0)
        finally:
            stop.set()
            t.join()
            sim.stop()
        st = rx.stats
    assert take.missing == 0 and st.dropped == 0 and take.received >= 100
    assert st.junk > 100 and st.bad_arguments > 0 and st.unknown_address > 0


@pytest.mark.parametrize("count_in", [0, 2])
def test_where_counts_in_and_waits(clip, tmp_path, count_in) -> None:
    tmap = TempoMap.constant(120, (3, 4), 4)  # 1.5 s measures
    rec = Recorder(None, clip.skeleton, clip.frame_time, tmap, log_path=tmp_path / "w.take", take="w",
                   count_in=count_in)
    rec.t_zero = 100.0
    assert rec._where(100.0 + 0.5 + 1.5)[:2] == ("recording", 2) and rec._where(101.6)[2] == pytest.approx(1.2)
    phase, measure, beat = rec._where(100.0 - 1.0)  # 1 s before measure 1: beat 2 of the measure before
    assert (phase, measure, beat) == ("count-in" if count_in else "waiting", 0, pytest.approx(2.0))
    with pytest.raises(RecordError, match="cannot record 5"):
        Recorder(None, clip.skeleton, clip.frame_time, tmap, log_path=tmp_path / "x", take="x", measures=5)


def test_one_message_per_joint_records_every_frame(clip, tmp_path) -> None:
    import time

    tmap = TempoMap.constant(240, (4, 4), 1)
    names, pos, q = motion_to_joint_arrays(clip)
    with MocapReceiver(names) as rx:
        sim = SimStudio(names, pos, q, clip.frame_time, port=rx.port, settings=SimSettings(per_joint=True))
        rec = Recorder(rx, clip.skeleton, clip.frame_time, tmap, log_path=tmp_path / "p.take", take="p", count_in=0)
        t0 = time.time()
        sim.start(t0)
        try:
            take = rec.run(t0)
        finally:
            sim.stop()
        st = rx.stats
    assert take.missing == 0 and st.dropped == 0 and st.incomplete == 0 and take.received >= 110
    log = read_take_log(rec.log_path)
    truth = sim.start_time + int(log.index.min()) * clip.frame_time - rec.t_zero
    assert abs(take.take_start_s - truth) < clip.frame_time


def test_take_through_liblo_oscsend_lands_in_the_library(clip, tmp_path) -> None:
    """liblo's oscsendfile as the mocap source (8 frames/s, each frame one bundle of 32 messages that liblo
    builds and paces itself), cut into the measure."""
    import subprocess
    import time

    from tests.conftest import require_program

    # One liblo process for the whole take, not one oscsend per message: 256 process starts a second do
    # not keep up on a loaded machine (at load 7 only 5-8 of the 16 frames came in time), and the test is
    # about liblo's packets landing in the measure, not about how fast the machine starts programs.
    oscsendfile = require_program("oscsendfile")
    step = 15  # 120 Hz clip -> 8 Hz
    ft = clip.frame_time * step
    names, pos, q = motion_to_joint_arrays(clip)
    pos, q = pos[::step], q[::step]
    tmap = TempoMap.constant(240, (4, 4), 1)
    with MocapReceiver(names) as rx:
        rec = Recorder(rx, clip.skeleton, ft, tmap, log_path=tmp_path / "o.take", take="oscsend", count_in=1)
        url = f"osc.udp://127.0.0.1:{rx.port}"
        t0 = time.time() + 0.3
        # oscsendfile's input: per line "NTP-timetag address types args"; the lines of one timetag go out as
        # one bundle, and each bundle leaves its timetag's distance after the first one
        lines = []
        for k in range(len(pos)):
            ntp = t0 + k * ft + 2208988800  # Unix -> NTP seconds
            tt = f"{int(ntp):08x}.{int((ntp % 1) * 2**32):08x}"
            lines.append(f"{tt} /rehearse/frame i {k}")
            lines += [f"{tt} /rehearse/j sfffffff {n} " + " ".join(f"{x:.9g}" for x in (*p, *r))
                      for n, p, r in zip(names, pos[k], q[k])]
        (tmp_path / "take.osc").write_text("\n".join(lines) + "\n", encoding="utf-8")
        time.sleep(max(0.0, t0 - time.time()))  # frame 0 leaves as the program starts: at t0
        sender = subprocess.Popen([oscsendfile, url, str(tmp_path / "take.osc")])
        try:
            take = rec.run(t0)
        finally:
            try:
                assert sender.wait(30) == 0
            finally:
                if sender.poll() is None:
                    sender.kill()
                    sender.wait()
    log = read_take_log(rec.log_path)
    assert take.received >= 14 and log.index[0] == 0
    truth = t0 - rec.t_zero  # frame 0's bundle left at t0 (+ oscsendfile's start-up, a few ms)
    assert abs(take.take_start_s - truth) < ft
    _, pos2, _ = motion_to_joint_arrays(take.motion)
    np.testing.assert_allclose(pos2, pos[: len(pos2)], atol=1e-4)
    clips = import_into_library(take, tmp_path / "lib")
    assert [(c.first_measure, c.last_measure) for c in clips] == [(1, 1)]


def test_a_crashed_catalogue_creation_leaves_no_scratch_folder_behind_for_good(tmp_path):
    """A kill while a new library's catalogue is made leaves its scratch folder; the next opening sweeps one
    that old away and keeps a fresh one (another program may be making the library at that moment)."""
    import os
    import time

    from rehearse.record.session import SCRATCH_STALE_S, open_or_create_library

    lib = tmp_path / "lib"
    stale, fresh = lib / ".new-catalogue-abc", lib / ".new-catalogue-def"
    for p in (stale, fresh):
        p.mkdir(parents=True)
        (p / "catalogue.sqlite").write_bytes(b"")
    past = time.time() - SCRATCH_STALE_S - 60
    os.utime(stale, (past, past))
    open_or_create_library(lib).close()
    assert not stale.exists() and fresh.is_dir() and (lib / "catalogue.sqlite").stat().st_size > 0


def test_a_stream_numbered_by_arrival_is_renumbered_in_hindsight(clip, tmp_path) -> None:
    """A Kinect-like stream (no frame number: numbered live by arrival) whose frame 20 came 1.6 frames late,
    the frames behind it in a burst (a busy machine's hiccup), and frame 40 really lost: the take has only
    frame 40 filled in and every frame at its own time; numbered as it was live, the take ran a frame late
    from frame 20 on, with a frame filled in that was never dropped."""
    from rehearse.drivers.osc.mocap import ArrivalCounter
    from rehearse.motion import Motion
    from rehearse.record.take_log import TakeLogWriter

    ft = clip.frame_time * 4  # 30 Hz, as a Kinect
    walk = Motion(clip.skeleton, ft, clip.values[:240:4])
    _, pos, q = motion_to_joint_arrays(walk)
    n, t_zero, least = 60, 1_766_000_000.0, 0.015  # frame k's slot: t_zero + 1 + k * ft; delays from 15 ms
    arrival = t_zero + 1.0 + least + np.arange(n) * ft + np.random.default_rng(7).uniform(0.0, 0.4 * ft, n)
    arrival[20] = t_zero + 1.0 + least + 21.6 * ft
    arrival[21:] = np.maximum(arrival[21:], arrival[20] + 1e-4 * np.arange(1, n - 20))
    keep = np.ones(n, bool)
    keep[40] = False
    counter = ArrivalCounter(ft)
    live = np.array([counter.next(t) for t in arrival[keep]])
    vals = np.concatenate([pos, q], axis=2)[keep].reshape(keep.sum(), -1).astype(np.float32)

    def take_of(stream: dict, name: str):
        rec = Recorder(None, clip.skeleton, ft, TempoMap.constant(120, (4, 4), 4), log_path=tmp_path / name,
                       take="k", latency_s=least, stream=stream)
        rec.t_zero = t_zero
        with TakeLogWriter(rec.log_path, rec._header()) as log:
            log.append_many(live, arrival[keep], np.full(keep.sum(), np.nan), vals)
        return take_from_log(read_take_log(rec.log_path))

    take = take_of({"numbered": "arrival"}, "arrival.take")
    assert take.motion.frame_count == n and (take.received, take.missing) == (59, 1)
    _, got, _ = motion_to_joint_arrays(take.motion)
    np.testing.assert_allclose(got[keep, 0], pos[keep, 0], atol=1e-3)  # the root, frame for frame
    assert abs(take.take_start_s - 1.0) < 0.1 * ft  # frame 0's slot on the song's clock
    assert any("1 frame(s) came more than a frame late" in w for w in take.warnings), take.warnings
    # the numbers as given live (what a take log of a sender that numbers its frames is taken by)
    as_live = take_of({}, "live.take")
    assert as_live.missing == 2 and not any("late" in w for w in as_live.warnings)
    _, got, _ = motion_to_joint_arrays(as_live.motion)
    assert np.abs(got[21:41, 0] - pos[20:40, 0]).max() < 1e-3  # frames 20-39 sat one frame late
