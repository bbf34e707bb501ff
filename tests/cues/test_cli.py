"""`rehearse cues ...`: headless runs on simulated and real devices, the demo function, the curses screen,
OSC control in, and one-line errors naming the JSON path."""

from __future__ import annotations

import json
import os
import pty
import select
import subprocess
import sys
import threading
import time

import pytest

from rehearse.cli import main
from rehearse.cues.headless import default_demo_cues, run_demo_cues
from rehearse.drivers.osc.codec import encode_message
from rehearse.drivers.sim import SimEnttecWidget
from rehearse.music.timeline import TempoMap
from rehearse.show.cues import cues_from_json
from rehearse.show.document import new_show, save_show
from rehearse.show.plan import StoredPlan
from tests.conftest import REPO, require_program
from tests.drivers.peers import Olad, PtyPair, free_port, public_dir, stop, wait_for


def demo_show(tmp_path, measures=8, bpm=240, cues=None, plan=True):
    show = new_show(TempoMap.constant(bpm, measures=measures), 4, "cue test")
    show.cues = default_demo_cues(show) if cues is None else cues_from_json(cues)
    if plan:
        show.plan = StoredPlan.from_json({"dancers": show.dancer_ids, "warnings": [], "measures": [
            {"index": m, "time_s": float(m), "positions": {d: [0.5 * k - 1, 1.0 + 0.25 * m, 0.0] for k, d in enumerate(show.dancer_ids)}}
            for m in range(1, measures + 1)]})  # fmt: skip
    path = tmp_path / "show.json"
    save_show(show, path)
    return show, path


def read_log(path):
    return [json.loads(x) for x in path.read_text().splitlines()]


def test_demo_function_writes_log_and_trace(tmp_path):
    show, _ = demo_show(tmp_path)
    r = run_demo_cues(show, tmp_path / "out", rate=8.0, go_after_s=0.2)
    assert r.completed and r.fired == ["1", "2", "3", "4", "5", "5.5", "6", "6.5", "7"]
    assert not r.problems and r.late_ms_max < 20  # timing proper is bench/cues.py's job
    trace = [json.loads(x) for x in (tmp_path / "out" / "dmx-trace.jsonl").read_text().splitlines()]
    assert trace and not [c for c in trace[-1]["channels"] if int(c) <= 17]  # the washes faded to black at the end
    assert json.loads((tmp_path / "out" / "floor-marks.json").read_text())  # the chorus marks are lit
    heads = [e for e in trace if "101" in e["channels"] and "105" in e["channels"]]
    assert heads  # the demo rig's moving heads were aimed at the chorus marks
    fired = [e for e in read_log(tmp_path / "out" / "cue-log.jsonl") if e["event"] == "fire"]
    assert [e["number"] for e in fired] == r.fired


def test_headless_run_on_simulated_devices(tmp_path, capsys):
    _, path = demo_show(tmp_path)
    log = tmp_path / "log.jsonl"
    code = main(["cues", "run", str(path), "--headless", "--go-after", "0.2", "--rate", "8", "--log", str(log),
                 "--trace", str(tmp_path / "trace.jsonl")])  # fmt: skip
    assert code == 0
    out = capsys.readouterr().out
    assert out.count("fired ") == 9 and "device dmx: dmx ok" in out
    assert [e["number"] for e in read_log(log) if e["event"] == "fire"] == ["1", "2", "3", "4", "5", "5.5", "6", "6.5", "7"]
    assert (tmp_path / "trace.jsonl").stat().st_size > 0


@pytest.mark.parametrize(
    "cues,where",
    [
        ([{"number": "1", "actions": [{"type": "look", "channels": {"1": 300}}]}], "$.cues[0].actions[0].channels"),  # schema
        ([{"number": "1"}, {"number": "1.0"}], "$.cues[1].number"),  # the cue parser: numerically equal numbers
        ([{"number": "1", "actions": [{"type": "msc", "command": "JUMP"}]}], "$.cues[0].actions[0].command"),
    ],
)
def test_check_names_the_json_path(tmp_path, capsys, cues, where):
    show, path = demo_show(tmp_path, cues=[])
    data = show.to_json()
    data["cues"] = cues
    path.write_text(json.dumps(data))
    assert main(["cues", "check", str(path)]) == 2
    err = capsys.readouterr().err
    assert where in err and err.count("\n") == 1


def test_list_is_sorted_numerically(tmp_path, capsys):
    cues = [{"number": n, "label": f"cue {n}"} for n in ("10", "2", "1.5", "1")]
    _, path = demo_show(tmp_path, cues=cues)
    assert main(["cues", "list", str(path)]) == 0
    assert [ln.split()[0] for ln in capsys.readouterr().out.splitlines()] == ["1", "1.5", "2", "10"]


def test_list_and_check_as_json_and_from_stdin(tmp_path, capsys, monkeypatch):
    import io

    show, path = demo_show(tmp_path)
    assert main(["cues", "list", str(path), "--json"]) == 0
    cues = json.loads(capsys.readouterr().out)
    assert [c["number"] for c in cues] == ["1", "2", "3", "4", "5", "5.5", "6", "6.5", "7"]
    for c in cues:
        assert set(c) == {"number", "label", "trigger", "describe", "duration_s", "actions", "notes"}
        assert set(c["trigger"]) == {"type", "measure", "beat", "wait_s"}
        assert all(isinstance(a["type"], str) for a in c["actions"])
    at = [c for c in cues if c["trigger"]["type"] == "at"]
    assert at and all(c["describe"] == f"at {c['trigger']['measure']}.{c['trigger']['beat']:g}" for c in at)
    assert any(a["type"] == "look" for c in cues for a in c["actions"])
    monkeypatch.setattr(sys, "stdin", io.TextIOWrapper(io.BytesIO(path.read_bytes())))
    assert main(["cues", "check", "-", "--json"]) == 0
    assert json.loads(capsys.readouterr().out) == {"file": "<stdin>", "ok": True, "cues": 9, "problems": []}
    assert main(["cues", "run", "-"]) == 2  # the screen needs the terminal on stdin
    assert "--headless" in capsys.readouterr().err


@pytest.mark.peer
def test_same_headless_run_drives_a_pty_enttec_olad_and_oscdump(tmp_path):
    """One run: Enttec frames on a socat pty (our widget twin reads them), Art-Net into olad, OSC into oscdump."""
    require_program("socat")
    require_program("olad")
    require_program("oscdump")
    cues = [
        {"number": "1", "trigger": {"type": "at", "measure": 1, "beat": 2},
         "actions": [{"type": "look", "channels": {"1": 11, "2": 22, "512": 99}},
                     {"type": "osc", "target": "qlab", "action": "start", "cue": "1"}]},
        {"number": "2", "trigger": {"type": "at", "measure": 2, "beat": 1},
         "actions": [{"type": "look", "channels": {"3": 33}}, {"type": "osc", "target": "qlab", "action": "go"}]},
    ]  # fmt: skip
    _, path = demo_show(tmp_path, cues=cues)
    osc_port = free_port()
    with public_dir() as pub, PtyPair(tmp_path) as serial_pair, SimEnttecWidget(serial_pair.b) as widget, \
            Olad(pub, {"artnet": {"ip": "127.0.0.1", "use_loopback": "true"}}) as ola:  # fmt: skip
        art_in = [p for p in ola.ports() if not p["is_output"]][0]
        ola.patch(4, [art_in["id"]])
        dump = subprocess.Popen(["oscdump", "-L", str(osc_port)], stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
        try:
            time.sleep(0.3)
            log = tmp_path / "log.jsonl"
            seen: list[list[int]] = []
            done = threading.Event()

            def watch() -> None:  # olad forgets a source that stops sending, so read while the run is on
                while not done.is_set():
                    seen.append(ola.get_dmx(4))
                    time.sleep(0.05)

            watcher = threading.Thread(target=watch, daemon=True)
            watcher.start()
            code = subprocess.run(
                [sys.executable, "-m", "rehearse", "cues", "run", str(path), "--headless", "--start", "now",
                 "--out", f"dmx=enttec:{serial_pair.a}", "--out", "artnet=127.0.0.1:4",
                 "--out", f"qlab=osc://127.0.0.1:{osc_port}", "--log", str(log), "--timeout", "20"],
                cwd=REPO, timeout=60, capture_output=True, text=True,
            )  # fmt: skip
            done.set()
            watcher.join(5)
            seen.append(ola.get_dmx(4))  # olad holds the last frame: the final look, sent as the run closed
            assert code.returncode == 0, code.stderr
        finally:
            done.set()
            stop(dump)
        osc_lines = [ln.split(" ", 1)[1].strip() for ln in dump.stdout.read().splitlines() if " " in ln]
    want = [0] * 512
    want[0], want[1], want[2], want[511] = 11, 22, 33, 99
    assert want in seen, (code.stdout, [x[:4] for x in seen][-5:])  # olad received exactly the look we sent
    assert any(sl[:3] == bytes([11, 22, 33]) and sl[511] == 99 for _, _, sl in widget.frames)
    assert osc_lines == ["/cue/1/start", "/go"]
    assert [e["number"] for e in read_log(log) if e["event"] == "fire"] == ["1", "2"]


def logged_so_far(path) -> list[dict]:
    """The log's complete lines while the run is still writing it (a line being written is left for later)."""
    if not path.exists():
        return []
    text = path.read_text()
    return [json.loads(x) for x in text[: text.rfind("\n") + 1].splitlines()]


def go_outcomes(events: list[dict]) -> list[dict]:
    """What became of each GO from an allowed host: fired, or refused as a double-GO (by the control port's
    guard or the player's own)."""
    return [e for e in events if (e["event"] == "fire" and e["how"] == "go")
            or (e["event"] == "control_refused" and "of the last GO" in e["reason"])
            or e["event"] == "go_refused"]  # fmt: skip


def test_osc_control_in_drives_a_headless_run(tmp_path):
    cues = [{"number": str(k), "label": f"go {k}"} for k in (1, 2, 3)]
    _, path = demo_show(tmp_path, cues=cues)
    port = free_port()
    log = tmp_path / "log.jsonl"
    min_go = 0.2
    proc = subprocess.Popen(
        [sys.executable, "-m", "rehearse", "cues", "run", str(path), "--headless", "--control", f"127.0.0.1:{port}",
         "--min-go-interval", str(min_go), "--log", str(log), "--timeout", "20"],
        cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    import socket

    try:
        wait_for(lambda: "start" in (log.read_text() if log.exists() else ""), 30, "the run to start")
        ok, bad = socket.socket(socket.AF_INET, socket.SOCK_DGRAM), socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        bad.bind(("127.0.0.2", 0))
        bad.sendto(encode_message("/rehearse/go"), ("127.0.0.1", port))  # off the allow-list
        go = encode_message("/rehearse/go")
        for _ in range(20):  # a flood, sent as one burst (no pauses a busy machine would stretch past min_go)
            ok.sendto(go, ("127.0.0.1", port))
        wait_for(lambda: len(go_outcomes(logged_so_far(log))) == 20, 10, "every GO of the flood to be handled")
        # every GO of the flood is in the log, so the one accepted is this long before the next GO sent
        time.sleep(min_go + 0.1)
        ok.sendto(encode_message("/rehearse/goto", ["3"]), ("127.0.0.1", port))
        wait_for(lambda: any(e["event"] == "goto" for e in logged_so_far(log)), 10, "the goto to be handled")
        ok.sendto(go, ("127.0.0.1", port))
        proc.wait(15)
    finally:
        if proc.poll() is None:
            stop(proc)
    assert proc.returncode == 0, proc.stderr.read()
    events = read_log(log)
    flood = go_outcomes(events)[:20]
    fired = [e for e in flood if e["event"] == "fire"]
    assert flood[0] is fired[0] and fired[0]["number"] == "1"  # the first GO fires the first cue
    # at most one GO per min_go of the player's own clock gets through: all 20 were handled within
    # milliseconds of each other unless the machine stalled the player mid-flood (then a second may pass)
    times = [e.get("fired_s", e.get("t_s")) for e in flood]
    span = max(times) - min(times)
    assert len(fired) <= 1 + int(span / min_go + 0.25), (span, [e["number"] for e in fired])
    assert sum("of the last GO" in e.get("reason", "") for e in flood) == 20 - len(fired) >= 15
    assert [e["number"] for e in events if e["event"] == "fire"] == [e["number"] for e in fired] + ["3"]
    refused = [e for e in events if e["event"] == "control_refused"]
    assert any(e["host"] == "127.0.0.2" and "allow-list" in e["reason"] for e in refused)


def test_terminal_screen_keys(tmp_path):
    """The curses screen in a real pty: space GOes, Esc latches the blackout, q q quits."""
    cues = [{"number": "1", "label": "first", "actions": [{"type": "look", "channels": {"1": 255}}]}, {"number": "2", "label": "second"}]
    _, path = demo_show(tmp_path, cues=cues)
    log = tmp_path / "log.jsonl"
    pid, fd = pty.fork()
    if pid == 0:  # child: the screen, in the pty
        os.chdir(REPO)
        os.environ.update(TERM="xterm", LINES="30", COLUMNS="100")
        os.execv(sys.executable, [sys.executable, "-m", "rehearse", "cues", "run", str(path), "--log", str(log)])
    screen = b""

    def pump_until(done, what: str, timeout: float = 30.0) -> None:
        """Read the screen until ``done()`` (a busy machine starts the run in seconds, not a fixed wait)."""
        nonlocal screen
        end = time.monotonic() + timeout
        while not done():
            assert time.monotonic() < end, f"no {what} on the screen after {timeout} s: {screen[-400:]!r}"
            r, _, _ = select.select([fd], [], [], 0.05)
            if r:
                try:
                    screen += os.read(fd, 65536)
                except OSError:
                    return

    def fired() -> bool:
        return log.exists() and '"event": "fire"' in log.read_text()

    status = -1
    try:
        pump_until(lambda: b"STANDBY" in screen, "STANDBY line")
        os.write(fd, b" ")
        pump_until(fired, "cue 1 fired (in the log)")
        os.write(fd, b"b")  # back: cue 1 on standby again, nothing re-fired
        pump_until(lambda: b"standby 1 (GO fires it)" in screen, "back message")
        os.write(fd, b"\x1b")
        pump_until(lambda: b"BLACKOUT" in screen, "BLACKOUT")
        os.write(fd, b"qq")
        end = time.monotonic() + 30
        while time.monotonic() < end:
            done, status = os.waitpid(pid, os.WNOHANG)
            if done:
                break
            pump_until(lambda: True, "")
            time.sleep(0.05)
        else:
            raise AssertionError("the screen did not quit within 30 s of q q")
    finally:
        try:
            os.kill(pid, 9)
        except ProcessLookupError:
            pass
        os.close(fd)
    assert os.WIFEXITED(status) and os.WEXITSTATUS(status) == 0
    events = read_log(log)
    assert [e["number"] for e in events if e["event"] == "fire"] == ["1"]
    assert any(e["event"] == "blackout" and e["on"] for e in events)
    assert [(e["source"], e["manual"], e["standby"]) for e in events if e["event"] == "back"] == [("key", True, "1")]


@pytest.mark.peer
def test_headless_run_chases_midi_clock_and_sends_msc_through_jack(tmp_path, monkeypatch):
    """`--clock midi:jack/NAME` and `--out msc=msc:jack/NAME`: a clock from another JACK client drives
    the cues, whose MSC reaches jack_midi_dump byte for byte."""
    require_program("jackd")
    require_program("jack_midi_dump")
    require_program("jack_connect")
    pytest.importorskip("rtmidi")
    import mido

    from rehearse.drivers.midi import backend
    from tests.drivers.peers import Jackd

    cues = [{"number": str(k), "trigger": {"type": "at", "measure": 2, "beat": k},
             "actions": [{"type": "msc", "command": "GO", "cue": f"{k}.5", "list": "1"}]} for k in (1, 2, 3)]  # fmt: skip
    _, path = demo_show(tmp_path, cues=cues)
    log = tmp_path / "log.jsonl"
    # bytes counted, not timed: a long period is slack against xruns, and as root (CI) the server's cycle and its
    # clients' (jack_midi_dump's, rtmidi's) run SCHED_FIFO, as bench/cues.py runs them: a client that misses a cycle
    # on a busy machine loses that cycle's MIDI (a CI run lost the first of the three GOs at the peer so)
    with Jackd(tmp_path, period=2048, realtime=os.geteuid() == 0) as jack:
        monkeypatch.setenv("JACK_DEFAULT_SERVER", jack.name)
        dump = subprocess.Popen(["jack_midi_dump"], env=jack.env, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
        run = subprocess.Popen(
            [sys.executable, "-m", "rehearse", "cues", "run", str(path), "--headless", "--clock", "midi:jack/rh clock",
             "--out", "msc=msc:jack/rh msc", "--log", str(log), "--timeout", "20"],
            cwd=REPO, env=dict(os.environ, JACK_DEFAULT_SERVER=jack.name), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        )  # fmt: skip
        out = backend("jack").open_output("test clock", virtual=True)
        try:
            ports = wait_for(lambda: (p := jack.lsp()) and all(any(x.endswith(n) for x in p) for n in ("rh clock", "rh msc", "test clock"))
                             and any(x.startswith("midi-monitor:") for x in p) and p, 30, "the JACK ports")  # fmt: skip
            name = {n: [x for x in ports if x.endswith(n)][0] for n in ("rh clock", "rh msc", "test clock")}
            subprocess.run(["jack_connect", name["test clock"], name["rh clock"]], env=jack.env, check=True, timeout=5)
            subprocess.run(["jack_connect", name["rh msc"], "midi-monitor:input"], env=jack.env, check=True, timeout=5)
            time.sleep(0.2)
            t0 = time.monotonic() + 0.05
            out.send(mido.Message.from_bytes([0xFA]))
            # like a drum machine, the sender keeps its clock running (240 bpm) until the cue list is done:
            # a loaded machine that delays a tick must not stop the song under the cues
            i = 0
            while run.poll() is None and time.monotonic() - t0 < 15:
                i += 1
                time.sleep(max(0.0, t0 + i * 0.25 / 24 - time.monotonic()))
                out.send(mido.Message.from_bytes([0xF8]))
            run.wait(5)
        finally:
            out.close()
            if run.poll() is None:
                stop(run)
            stop(dump)
        text = dump.stdout.read()
    assert run.returncode == 0, (run.stdout.read(), run.stderr.read(), jack.log.read_text()[-800:])
    assert [e["number"] for e in read_log(log) if e["event"] == "fire"] == ["1", "2", "3"]
    lines = [ln.split(":", 1)[1].strip().upper() for ln in text.splitlines() if "f0" in ln.lower()]
    assert lines == [f"F0 7F 7F 02 01 01 3{k} 2E 35 00 31 F7" for k in (1, 2, 3)]


def test_log_and_trace_to_stdout(tmp_path, capsys):
    cues = [{"number": "1", "actions": [{"type": "look", "channels": {"1": 255}}]}, {"number": "2", "trigger": {"type": "follow"}}]
    _, path = demo_show(tmp_path, cues=cues)
    assert main(["cues", "run", str(path), "--headless", "--go-after", "0.05", "--log", "-"]) == 0
    cap = capsys.readouterr()
    events = [json.loads(x) for x in cap.out.splitlines()]  # stdout is the log alone: JSON lines
    assert [e["number"] for e in events if e["event"] == "fire"] == ["1", "2"] and events[-1]["event"] == "close"
    assert cap.err.count("fired ") == 2  # the console lines moved to stderr
    assert main(["cues", "run", str(path), "--headless", "--go-after", "0.05", "--trace", "-"]) == 0
    trace = [json.loads(x) for x in capsys.readouterr().out.splitlines()]
    assert trace and trace[-1]["channels"] == {"1": 255} and trace[-1]["output"] == "dmx"
    assert main(["cues", "run", str(path), "--headless", "--log", "-", "--trace", "-"]) == 2
    assert "both write stdout" in capsys.readouterr().err
    assert main(["cues", "run", str(path), "--log", "-"]) == 2  # the screen draws on stdout
    assert "--headless" in capsys.readouterr().err


def test_passcode_from_the_environment_or_a_file_and_a_bad_goto_does_not_stop_control(tmp_path):
    import socket

    from rehearse.drivers.osc.codec import decode_message

    help_text = subprocess.run([sys.executable, "-m", "rehearse", "cues", "run", "--help"], cwd=REPO,
                               capture_output=True, text=True, timeout=60).stdout
    assert "--passcode-file" in help_text and "REHEARSE_PASSCODE" in help_text
    cues = [{"number": str(k), "label": f"go {k}"} for k in (1, 2)]
    _, path = demo_show(tmp_path, cues=cues)
    (tmp_path / "code").write_text("from-file\n")
    for how, extra, env, code in (("env", [], {"REHEARSE_PASSCODE": "s3cret"}, "s3cret"),
                                  ("file", ["--passcode-file", str(tmp_path / "code")], {"REHEARSE_PASSCODE": "x"}, "from-file")):
        port = free_port()
        log = tmp_path / f"log-{how}.jsonl"
        proc = subprocess.Popen(
            [sys.executable, "-m", "rehearse", "cues", "run", str(path), "--headless", "--control", f"127.0.0.1:{port}",
             "--min-go-interval", "0", "--log", str(log), "--timeout", "30", *extra],
            cwd=REPO, env={**os.environ, **env}, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        )  # fmt: skip
        rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        rx.settimeout(20)
        try:
            wait_for(lambda log=log: "start" in (log.read_text() if log.exists() else ""), 30, "the run to start")

            def ask(address, *args, rx=rx, port=port):
                rx.sendto(encode_message(address, list(args)), ("127.0.0.1", port))
                return decode_message(rx.recv(2048))[1]

            assert ask("/rehearse/go")[1:] == ["error", "/rehearse/go from 127.0.0.1: wrong or missing passcode"]
            reply = ask("/rehearse/goto", "99", code)  # an unknown cue: answered, and the listener goes on
            assert reply[1] == "error" and "no cue '99'" in reply[2]
            assert ask("/rehearse/go", code)[1] == "ok"
            assert ask("/rehearse/go", code)[1] == "ok"
            proc.wait(20)
        finally:
            rx.close()
            if proc.poll() is None:
                stop(proc)
        assert proc.returncode == 0, proc.stderr.read()
        events = read_log(log)
        assert [e["number"] for e in events if e["event"] == "fire"] == ["1", "2"], how
        assert any(e["event"] == "control_refused" and "passcode" in e["reason"] for e in events)


def test_a_busy_control_port_is_one_line_naming_it_before_any_cue(tmp_path, capsys):
    import socket

    _, path = demo_show(tmp_path)
    taken = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    taken.bind(("127.0.0.1", 0))  # another program (a second rehearse, QLab...) has the port
    port = taken.getsockname()[1]
    try:
        code = main(["cues", "run", str(path), "--headless", "--control", f"127.0.0.1:{port}",
                     "--log", str(tmp_path / "log.jsonl")])
    finally:
        taken.close()
    captured = capsys.readouterr()
    assert code == 2 and "fired " not in captured.out
    err = [x for x in captured.err.splitlines() if x.startswith("rehearse ")]
    assert err == [f"rehearse cues: error: --control 127.0.0.1:{port}: port busy: another program is listening "
                   "there; choose another HOST:PORT"], captured.err
