"""`rehearse record`: a take through the simulated studio lands in the library cut into measures."""

from __future__ import annotations

from pathlib import Path

import pytest

from rehearse.cli import main
from rehearse.library import StepLibrary
from tests.conftest import BUNDLED

CLIP = BUNDLED / "bvh" / "cmu_12_01_walk.bvh"


def test_record_from_sim_into_library(tmp_path, capsys) -> None:
    lib = tmp_path / "lib"
    code = main(["record", "--bpm", "240", "--meter", "3/4", "--measures", "2", "--count-in", "1",
                 "--source", f"sim://{CLIP}", "--sim-latency", "0.02", "--latency", "0.02", "--sim-drop", "0.02",
                 "--take", "walk1", "--library", str(lib)])
    out, err = capsys.readouterr()
    assert code == 0, err
    assert "count-in beat 1" in err and "measure 2 beat 3" in err
    assert "2 clip(s)" in out and "walk1.m001" in out and "walk1.m002" in out
    assert (lib / "recording" / "walk1.take").is_file()
    with StepLibrary.open(lib) as library:
        rows = library.conn.execute("SELECT first_measure FROM clips ORDER BY first_measure").fetchall()
    assert [r[0] for r in rows] == [1, 2]


def test_record_sim_in_a_preset_over_tcp(tmp_path, capsys) -> None:
    """sim://CLIP.bvh?preset=osceleton&transport=tcp: positions only, over OSC 1.1 TCP, still a BVH take."""
    lib = tmp_path / "lib"
    code = main(["record", "--bpm", "240", "--meter", "4/4", "--measures", "1", "--count-in", "1",
                 "--source", f"sim://{CLIP}?preset=osceleton&transport=tcp", "--flush-ms", "20",
                 "--take", "osc1", "--library", str(lib)])
    out, err = capsys.readouterr()
    assert code == 0, err
    assert "1 clip(s)" in out and "osc1.m001" in out and " 0 dropped" in out
    from rehearse.record.take_log import read_take_log

    log = read_take_log(lib / "recording" / "osc1.take")
    assert log.header["stream"]["preset"] == "osceleton" and log.header["stream"]["space"] == "world"


def test_record_from_a_bvh_broadcast(tmp_path, capsys) -> None:
    """bvh://HOST:PORT with the reference BVH as --skeleton: Axis Neuron's text frames become a take."""
    from rehearse.drivers.sim_studio import SimBvhServer, SimSettings
    from rehearse.motion import read_bvh

    clip = read_bvh(CLIP)
    server = SimBvhServer(clip.values, clip.frame_time, settings=SimSettings(latency=0.01))
    server.start()  # a server that is already broadcasting when the recorder connects
    try:
        code = main(["record", "--bpm", "240", "--measures", "1", "--count-in", "1", "--latency", "0.01",
                     "--source", f"bvh://127.0.0.1:{server.port}", "--skeleton", str(CLIP),
                     "--take", "neuron1", "--library", str(tmp_path / "lib")])
    finally:
        server.stop()
    out, err = capsys.readouterr()
    assert code == 0, err
    assert "neuron1.m001" in out and " 0 dropped" in out and " 0 bad packets" in out
    # and the simulated studio serves it itself
    assert main(["record", "--bpm", "240", "--measures", "1", "--source", f"sim://{CLIP}?transport=bvh",
                 "--take", "neuron2", "--library", str(tmp_path / "lib")]) == 0
    assert "neuron2.m001" in capsys.readouterr().out
    from rehearse.record.take_log import read_take_log

    for name in ("neuron1", "neuron2"):  # the real broadcast and the simulated one are logged alike
        stream = read_take_log(tmp_path / "lib" / "recording" / f"{name}.take").header["stream"]
        assert stream == {"preset": "axis_neuron", "space": "channels"}, (name, stream)
    # the binary variant over UDP: a sender streaming to our port (bvh.udp://HOST:PORT)
    from tests.drivers.peers import free_port

    port = free_port()
    server = SimBvhServer(clip.values, clip.frame_time, settings=SimSettings(latency=0.01),
                          binary_to=("127.0.0.1", port))
    server.start()
    try:
        code = main(["record", "--bpm", "240", "--measures", "1", "--latency", "0.01", "--source",
                     f"bvh.udp://127.0.0.1:{port}", "--skeleton", str(CLIP), "--take", "neuron3",
                     "--library", str(tmp_path / "lib")])
    finally:
        server.stop()
    out, err = capsys.readouterr()
    assert code == 0, err
    assert "neuron3.m001" in out and " 0 bad packets" in out


@pytest.mark.parametrize("argv, message", [
    (["--source", "osc://127.0.0.1:0?preset=vicon"], "no mocap preset 'vicon'"),
    (["--source", "osc://127.0.0.1:0?colour=red"], "unknown option 'colour'"),
    (["--source", "osc://127.0.0.1:0", "--flush-ms", "250"], "at most 100 ms"),
    (["--source", "osc.tcp://127.0.0.1:0", "--max-connections", "0"], "--max-connections 0: use 1 to 1024"),
    (["--source", "osc.tcp://127.0.0.1:0", "--max-connections", "5000"], "--max-connections 5000: use 1 to"),
    (["--source", "osc.tcp://127.0.0.1:0", "--idle-timeout", "0"], "--idle-timeout 0: use 0.1 to 3600 seconds"),
    (["--source", "osc.tcp://127.0.0.1:0", "--idle-timeout", "nan"], "--idle-timeout nan: use 0.1 to 3600"),
    (["--source", "osc://127.0.0.1:0", "--ready", "-1"], "--ready -1: expected 0 to 600"),  # before any port opens
    (["--source", "osc://127.0.0.1:0?preset=kinectv2", "--skeleton", str(BUNDLED / "bvh" / "bvh_anim_test_simple.bvh")],
     "none of the preset's joints is in the skeleton"),
    (["--source", "bvh://127.0.0.1:1?preset=x"], "unknown option 'preset'"),
    (["--source", "bvh://127.0.0.1:1"], "no skeleton"),
    (["--source", "osc://127.0.0.1:0", "--clock", "wall"], "--clock 'wall'"),
    (["--source", "osc://127.0.0.1:0", "--clock", "midi:x", "--count-in", "0"], "give --count-in 1"),
    (["--source", "osc://127.0.0.1:0", "--annotate", "1-2=colour:red"], "expected one of step:"),
    (["--source", "ftp://x"], "expected osc://HOST:PORT"),
    (["--source", "sim://nowhere.bvh"], "no such BVH file"),
    (["--source", f"sim://{CLIP}?preset"], f"bad --source 'sim://{CLIP}?preset': options are ?key=value"),
    (["--source", f"sim://{CLIP}?transport=carrier-pigeon"], "transport is udp, tcp, bvh or bvh.udp"),
    (["--source", "osc://127.0.0.1:nope"], "osc://HOST:PORT"),
    (["--source", "osc://127.0.0.1:0"], "no skeleton"),
    (["--source", "osc://127.0.0.1:0", "--take", "../up"], "letters, digits"),
    ([], "give --source"),
])
def test_bad_input_is_one_line(tmp_path, capsys, argv, message) -> None:
    code = main(["record", "--bpm", "120", "--measures", "1", "--take", "t", "--library", str(tmp_path / "l"), *argv])
    err = capsys.readouterr().err
    assert code == 2 and message in err and len(err.strip().splitlines()) == 1


def test_kill_9_of_the_recorder_then_recover(tmp_path, capsys) -> None:
    """A real `rehearse record` process killed mid-take: the take opens and lands in the library."""
    import os
    import signal
    import subprocess
    import sys
    import time

    from tests.conftest import REPO

    lib = tmp_path / "lib"
    env = dict(os.environ, PYTHONPATH=str(REPO))
    proc = subprocess.Popen([sys.executable, "-m", "rehearse", "record", "--bpm", "240", "--measures", "4",
                             "--count-in", "1", "--source", f"sim://{CLIP}", "--take", "crash", "--library",
                             str(lib)], stderr=subprocess.PIPE, stdout=subprocess.DEVNULL, env=env, text=True)
    try:
        for line in proc.stderr:  # wait until measure 3 is being recorded, then kill -9
            if "measure 3 beat 2" in line:
                break
        t_kill = time.time()
        os.kill(proc.pid, signal.SIGKILL)
    finally:
        proc.wait(5)
        proc.stderr.close()
    from rehearse.record.take_log import read_take_log

    log = read_take_log(lib / "recording" / "crash.take")
    assert t_kill - log.receive_time[-1] <= 0.100
    assert main(["record", "--recover", "--library", str(lib)]) == 0
    out = capsys.readouterr().out
    assert "crash: recovered" in out and "crash.m001" in out and "crash.m002" in out and "m004" not in out
    assert main(["record", "--recover", "--library", str(lib)]) == 0
    assert "nothing to recover" in capsys.readouterr().out


def test_annotate_names_the_clips(tmp_path, capsys) -> None:
    lib = tmp_path / "lib"
    code = main(["record", "--bpm", "240", "--meter", "3/4", "--measures", "3", "--source", f"sim://{CLIP}",
                 "--take", "ann", "--library", str(lib), "--annotate", "1-2=step:chasse,foot:L; 3=step:hold"])
    assert code == 0, capsys.readouterr().err
    with StepLibrary.open(lib) as library:
        clips = sorted(library.clips(), key=lambda c: c.first_measure)
    assert [(c.first_measure, c.last_measure, c.step, c.foot) for c in clips] == [(1, 2, "chasse", "L"),
                                                                                 (3, 3, "hold", None)]


def test_a_crashed_take_is_recovered_when_the_library_next_opens(tmp_path, capsys) -> None:
    """kill -9 mid-take (with --annotate): the next open of the library imports it, annotated; a log still
    being recorded is left alone; one that cannot be recovered is reported once."""
    import os
    import signal
    import subprocess
    import sys

    from rehearse.record.recovery import recover_pending
    from rehearse.record.take_log import hold
    from tests.conftest import REPO

    lib = tmp_path / "lib"
    assert main(["record", "--bpm", "240", "--measures", "1", "--source", f"sim://{CLIP}", "--take", "first",
                 "--library", str(lib)]) == 0
    env = dict(os.environ, PYTHONPATH=str(REPO))
    proc = subprocess.Popen([sys.executable, "-m", "rehearse", "record", "--bpm", "240", "--measures", "4",
                             "--source", f"sim://{CLIP}", "--take", "crash", "--library", str(lib),
                             "--annotate", "1=step:jump; 2=step:turn,foot:R"],
                            stderr=subprocess.PIPE, stdout=subprocess.DEVNULL, env=env, text=True)
    try:
        for line in proc.stderr:
            if "measure 3 beat 2" in line:  # a beat into measure 3: measure 2 is flushed whole
                break
        os.kill(proc.pid, signal.SIGKILL)
    finally:
        proc.wait(5)
        proc.stderr.close()
    # a take being recorded right now (its recorder holds the lock) is not touched
    busy = lib / "recording" / "busy.take"
    busy.write_bytes((lib / "recording" / "crash.take").read_bytes())
    fd = hold(busy)
    capsys.readouterr()
    try:
        with StepLibrary.open(lib, recover=recover_pending) as library:
            names = {r[0] for r in library.conn.execute("SELECT name FROM takes")}
            clips = {c.id: c for c in library.clips()}
    finally:
        os.close(fd)
    err = capsys.readouterr().err
    assert names == {"first", "crash"} and "crash: recovered" in err
    assert clips["crash.m001"].step == "jump" and clips["crash.m002"].foot == "R" and "crash.m003" not in clips
    assert "busy" not in names
    # once free, it is taken in too (its header names it "crash", already there: nothing twice)
    busy.rename(lib / "recording" / "later.take")
    junk = lib / "recording" / "junk.take"
    junk.write_bytes(b"RHTAKE01" + b"\x05\x00\x00\x00" + b"{oops")
    with StepLibrary.open(lib, recover=recover_pending) as library:
        assert {r[0] for r in library.conn.execute("SELECT name FROM takes")} == {"first", "crash"}
    err = capsys.readouterr().err
    assert "junk.take: not recoverable" in err and (lib / "recording" / "junk.take.unrecoverable").is_file()
    with StepLibrary.open(lib, recover=recover_pending):
        pass
    assert "junk" not in capsys.readouterr().err  # reported once, not at every open


def _cpu_wait_s(pid: int) -> float:
    """Seconds the threads of process ``pid`` have spent runnable but waiting for a CPU, summed (the kernel's
    schedstat run delay; 0 once the process is gone)."""
    total = 0.0
    try:
        tasks = list(Path(f"/proc/{pid}/task").iterdir())
    except OSError:
        return 0.0
    for task in tasks:
        try:
            total += int((task / "schedstat").read_text().split()[1]) / 1e9
        except (OSError, IndexError, ValueError):
            continue
    return total


def _waited_between(samples: list[tuple[float, float]], start: float, end: float) -> float:
    """CPU wait (s) accrued between Unix times ``start`` and ``end``, from (time, CPU wait so far) samples."""
    if not samples:
        return 0.0
    before = [w for t, w in samples if t <= start] or [samples[0][1]]
    upto = [w for t, w in samples if t <= end] or [samples[0][1]]
    return max(0.0, upto[-1] - before[-1])


def test_kill_9_of_real_recorders_at_random_moments(tmp_path, capsys) -> None:
    """20 `rehearse record` processes killed at random moments of 3 s takes: every log opens, at most
    100 ms of received frames are lost, and recovery takes in every take that holds a whole measure."""
    import os
    import random
    import signal
    import sqlite3
    import subprocess
    import sys
    import time

    from rehearse.library.steps import CATALOGUE
    from rehearse.record.recorder import RecordError, take_from_log
    from rehearse.record.take_log import TakeLogError, read_take_log
    from tests.conftest import REPO

    rng = random.Random(20)
    lib = tmp_path / "lib"
    env = dict(os.environ, PYTHONPATH=str(REPO))
    kills: dict[str, float] = {}
    waited: dict[str, list[tuple[float, float]]] = {}  # per take: (Unix time, its CPU wait so far in s)
    for batch in range(10):  # two at a time: more would starve each other of the 2 cores, not test the log
        procs = []
        for k in range(2):
            name = f"k{batch}{k}"
            procs.append((name, subprocess.Popen(
                [sys.executable, "-m", "rehearse", "record", "--bpm", "240", "--measures", "2", "--count-in", "1",
                 "--source", f"sim://{CLIP}", "--flush-ms", "50", "--take", name, "--library", str(lib)],
                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=env)))
        due: dict[str, float] = {}
        waited.update({name: [] for name, _ in procs})
        deadline = time.time() + 60
        while len(due) < len(procs) and time.time() < deadline:  # each take's log appears as it starts
            for name, _proc in procs:
                log_path = lib / "recording" / f"{name}.take"
                if name not in due and log_path.exists():
                    try:
                        t_zero = read_take_log(log_path).header["t_zero"]
                    except TakeLogError:  # created an instant ago, its header not written yet
                        continue
                    # anywhere in the 3 s take, on the take's own clock (the count-in starts 1 s before measure 1),
                    # not on when this process noticed the log: on a loaded machine that can be seconds later
                    due[name] = t_zero - 1.0 + rng.uniform(0.05, 2.9)
            time.sleep(0.005)
        for name, proc in sorted(procs, key=lambda p: due.get(p[0], 0.0)):
            while time.time() < due.get(name, 0.0):  # meanwhile: how long the kernel kept each recorder waiting
                for other, other_proc in procs:
                    if other not in kills:
                        waited[other].append((time.time(), _cpu_wait_s(other_proc.pid)))
                time.sleep(0.005)
            waited[name].append((time.time(), _cpu_wait_s(proc.pid)))
            kills[name] = time.time()
            os.kill(proc.pid, signal.SIGKILL)
        for name, proc in procs:
            if proc.wait(30) == 0:  # it had finished, take imported, before the kill came: nothing was cut off
                del kills[name]
    imported = set()  # takes in the catalogue: a kill after the import's commit cut off nothing either
    if (lib / CATALOGUE).is_file():
        db = sqlite3.connect(f"file:{lib / CATALOGUE}?mode=ro", uri=True)
        try:
            imported = {row[0] for row in db.execute("SELECT name FROM takes")}
        finally:
            db.close()
    kills = {name: t for name, t in kills.items() if name not in imported}
    whole, partial = set(), set()
    for name, t_kill in kills.items():
        log = read_take_log(lib / "recording" / f"{name}.take")  # always opens
        if len(log.index):
            # the recording ends with the last measure: a kill after it (while the take is imported) loses nothing
            end = min(t_kill, log.header["t_zero"] + 2.0)
            lost = end - log.receive_time[-1]
            # what the log may not lose is what the recorder received: time the kernel kept its threads waiting
            # for a CPU (another session's work on a loaded machine) it could neither receive nor write in
            starved = _waited_between(waited[name], log.receive_time[-1], end)
            assert lost - starved <= 0.100, (f"{name}: lost {lost:.3f} s, {starved:.3f} s of it waiting for a CPU "
                                             f"(killed {t_kill - log.header['t_zero'] + 1.0:.2f} s into the take, "
                                             f"{len(log.index)} frames logged)")
        # measure 1 (1 s long, after a 1 s count-in) is whole when the last frame lies past its end on the song's
        # clock, as the take is put on it (frame times fitted to the least-delayed frames, not the arrival times,
        # which a loaded machine delays); within two frames of the end it may fall either way
        try:
            take = take_from_log(log)
        except RecordError:  # fewer than two frames
            partial.add(name)
            continue
        last = take.take_start_s + (take.motion.frame_count - 1) * take.motion.frame_time
        if last > 1.0 + 2 / 120:
            whole.add(name)
        elif last < 1.0 - 2 / 120:
            partial.add(name)
    assert len(whole) >= 3 and len(partial) >= 3  # both kinds happened: killed before and after a whole measure
    code = main(["record", "--recover", "--library", str(lib)])
    out, err = capsys.readouterr()
    recovered = {line.split(":")[0] for line in out.splitlines() if ": recovered" in line}
    assert whole <= recovered and not recovered & partial, (recovered, whole, partial)
    # the takes without a whole measure are reported on stderr, one line each, and make the exit status 1
    unrecoverable = {Path(line.split(":")[0]).stem for line in err.splitlines() if ": not recoverable: " in line}
    assert unrecoverable == set(kills) - recovered and code == (1 if unrecoverable else 0), (unrecoverable, code)
    for name in unrecoverable:  # the rest are noted once, with the reason, not retried at every open
        assert (lib / "recording" / f"{name}.take.unrecoverable").is_file()


def test_a_clock_that_never_comes_closes_the_click_and_the_clock_port(tmp_path, capsys, monkeypatch) -> None:
    """`--clock midi:PORT` with no sender: one line, and the click output and the clock input are closed."""
    from rehearse.commands import record as record_command
    from rehearse.record import metronome

    closed: list[str] = []

    class Source:  # the clock input as clock_source returns it; nothing ever arrives on it
        def close(self) -> None:
            closed.append("clock")

    def no_clock(src, origin_s=0.0, **_kw) -> float:
        raise metronome.RecordError("no clock arrived on 'x' within 30 s (is the sender playing?)")

    monkeypatch.setattr(metronome.Click, "close", lambda self: closed.append("click"))
    monkeypatch.setattr(record_command, "clock_source", lambda *a, **k: Source())  # the name the command calls
    monkeypatch.setattr(metronome, "wait_for_clock", no_clock)
    code = main(["record", "--bpm", "240", "--measures", "1", "--source", f"sim://{CLIP}", "--clock", "midi:x",
                 "--click", "sim", "--take", "t", "--library", str(tmp_path / "lib")])
    err = capsys.readouterr().err
    assert code == 2 and "no clock arrived" in err and len(err.strip().splitlines()) == 2  # the wait, the error
    assert sorted(closed) == ["click", "clock"]


def _connect_when_listening(port: int, recorder) -> object:
    """A TCP connection to 127.0.0.1:``port`` as soon as the recorder (a thread) listens there."""
    import socket
    import time

    deadline = time.monotonic() + 120  # a loaded machine reads the rig slowly
    while True:
        try:
            return socket.create_connection(("127.0.0.1", port), timeout=60)
        except ConnectionRefusedError:
            if not recorder.is_alive() or time.monotonic() > deadline:
                raise
            time.sleep(0.01)  # retrying the connection, as a real sender does: not a wait for time to pass


def _closed_by_peer(sock) -> bool:
    """Wait (up to the socket's timeout) for the other end to close ``sock``; whether it did."""
    try:
        return sock.recv(1) == b""
    except ConnectionResetError:
        return True
    except TimeoutError:
        return False


def test_tcp_connection_limits_on_the_command_line(tmp_path, capsys) -> None:
    """`record --source osc.tcp://... --max-connections 2 --idle-timeout 0.5`: a connection beyond the limit is
    refused with a line on stderr, idle ones are closed (so a later one gets in), and the real sender's take is
    recorded whole.  Real loopback sockets; every wait is for an event (a connection closed, the take's end)."""
    import socket
    import threading
    import time

    from rehearse.drivers.osc_mocap import encode_frame_bundle, slip_encode
    from rehearse.motion import read_bvh
    from rehearse.record.recorder import motion_to_joint_arrays
    from tests.drivers.peers import free_port

    clip = read_bvh(CLIP)
    names, pos, quats = motion_to_joint_arrays(clip)
    pos, quats = pos[::4], quats[::4]  # the 120 Hz clip sent at 30 Hz (--fps 30): light on a loaded machine
    port = free_port(socket.SOCK_STREAM)
    lib = tmp_path / "lib"
    result: dict[str, int] = {}

    def record() -> None:
        result["code"] = main(["record", "--bpm", "240", "--measures", "3", "--count-in", "1", "--ready", "1",
                               "--source", f"osc.tcp://127.0.0.1:{port}", "--skeleton", str(CLIP), "--fps", "30",
                               "--max-connections", "2", "--idle-timeout", "0.5", "--take", "tcp1",
                               "--library", str(lib)])

    recorder = threading.Thread(target=record, daemon=True)
    recorder.start()
    idle = _connect_when_listening(port, recorder)  # connects, then says nothing
    sender = socket.create_connection(("127.0.0.1", port), timeout=60)  # the real one: 2 of 2
    done = threading.Event()

    def send() -> None:
        t0 = time.time()
        k = 0
        try:
            while not done.is_set():
                f = abs((k + len(pos) - 1) % (2 * len(pos) - 2) - len(pos) + 1)  # back and forth: no jump
                sender.sendall(slip_encode(encode_frame_bundle(k, names, pos[f], quats[f], time.time())))
                k += 1
                done.wait(max(0.0, t0 + k / 30 - time.time()))  # paced like a mocap system
        except OSError:
            pass

    streaming = threading.Thread(target=send, daemon=True)
    streaming.start()
    extra = socket.create_connection(("127.0.0.1", port), timeout=60)  # one too many
    try:
        assert _closed_by_peer(extra)  # refused: accepted and closed at once
        assert _closed_by_peer(idle)  # closed for its silence, making room
        late = socket.create_connection(("127.0.0.1", port), timeout=60)
        assert _closed_by_peer(late)  # let in (the place is free), then closed when it too says nothing
        recorder.join(120)
    finally:
        done.set()
        streaming.join(10)
        for s in (idle, sender, extra, late):
            s.close()
    out, err = capsys.readouterr()
    assert result.get("code") == 0, err
    assert f"mocap tcp port {port}: refused 1 connection(s) from 127.0.0.1: 2 connections already open" in err
    assert "1 TCP connection(s) refused: 2 were open (--max-connections)" in err
    assert "2 TCP connection(s) closed after sending nothing for 0.5 s (--idle-timeout)" in err
    assert "Traceback" not in err
    assert "3 clip(s)" in out and "tcp1.m001" in out and "tcp1.m003" in out and " 0 dropped" in out
