"""A cue run with two-way QLab and Eos outputs (``--out qlab=osc://...?workspace=...``): every GO the player
fires is confirmed in the cue log with its round trip, and a stopped peer is DOWN in the log and on the
stage manager's screen within 2 s."""

from __future__ import annotations

import json
import time

import pytest

from rehearse.cues import CueError
from rehearse.cues.clocks import InternalClock
from rehearse.cues.outputs import parse_outputs
from rehearse.cues.player import Player
from rehearse.cues.screen import reply_lines
from rehearse.drivers.osc_peers import EosPeer, QLabPeer
from rehearse.music.timeline import TempoMap
from rehearse.show.cues import parse_cues
from tests.drivers.fake_controllers import FakeEos, FakeQLab
from tests.drivers.peers import free_port, wait_for

TM = TempoMap.constant(240, measures=16)
WS = "243ACE2D-31F6-4615-87B6-BC26ADAA7BF6"
CUES = [
    {"number": "1", "actions": [{"type": "osc", "target": "qlab", "action": "go"},
                                {"type": "osc", "target": "eos", "action": "fire", "cue": "1"}]},
    {"number": "2", "actions": [{"type": "osc", "target": "qlab", "action": "start", "cue": "3"},
                                {"type": "osc", "target": "eos", "action": "go"}]},
    {"number": "3", "actions": [{"type": "osc", "target": "qlab", "action": "playhead", "cue": "2"}]},
]  # fmt: skip


def events(path) -> list[dict]:
    text = path.read_text()
    return [json.loads(x) for x in text[: text.rfind("\n") + 1].splitlines()]


def test_every_go_is_confirmed_in_the_log_and_a_stopped_peer_is_down_in_the_log_and_on_the_screen(tmp_path, monkeypatch):
    passfile = tmp_path / "qlab.pass"
    passfile.write_text("6997\n")
    tx = free_port()
    log = tmp_path / "cues.jsonl"
    with FakeQLab(passcodes={"6997": "view|edit|control"}, no_passcode="") as qlab, FakeEos(tx) as eos:
        outputs = parse_outputs([f"qlab=osc://127.0.0.1:{qlab.port}?workspace={WS}&passcode-file={passfile}",
                                 f"eos=osc://127.0.0.1:{eos.port}?reply-port={tx}"])  # fmt: skip
        assert isinstance(outputs.by_name["qlab"].device, QLabPeer)
        assert isinstance(outputs.by_name["eos"].device, EosPeer)
        player = Player(parse_cues(CUES), TM, InternalClock(), outputs, log_path=log, min_go_interval_s=0.0)
        player.start()
        try:
            wait_for(lambda: all(o.device.health.state == "ok" for o in outputs.by_name.values()), 30, "both peers")
            wait_for(lambda: outputs.by_name["qlab"].device.connected, 30, "QLab to accept the passcode")
            for _ in CUES:
                assert player.go() is not None
                time.sleep(0.15)  # QLab drops a message identical to one less than 0.1 s before
            wait_for(lambda: len([e for e in player.events if e["event"] == "osc_confirmed"]) == 5, 30,
                     "the five GOs to be confirmed")  # fmt: skip
            assert all("confirmed in" in line for line in reply_lines(player))
            qlab.stop()
            stopped = time.monotonic()
            down = wait_for(lambda: [e for e in events(log) if e["event"] == "device" and e["name"] == "qlab"
                                     and e["state"] == "down"], 30, "QLab down in the cue log")  # fmt: skip
            assert down[0]["t_s"] - player.rel(stopped) < 2.0  # when the run logged it, not when this test looked
            screen = player.status()["devices"]
            assert any(line.startswith("qlab: qlab DOWN") and "no answer" in line for line in screen), screen
            assert any(line.startswith("eos: eos ok") for line in screen)
        finally:
            player.close()
    logged = events(log)
    confirmed = [e for e in logged if e["event"] == "osc_confirmed"]
    assert sorted((e["output"], e["address"]) for e in confirmed) == sorted([
        ("qlab", f"/workspace/{WS}/go"), ("qlab", f"/workspace/{WS}/cue/3/start"), ("qlab", f"/workspace/{WS}/playhead/2"),
        ("eos", "/eos/cue/1/1/fire"), ("eos", "/eos/key/go_0")])  # fmt: skip
    assert all(isinstance(e["rtt_ms"], float) and 0 < e["rtt_ms"] < 1000 for e in confirmed)
    connected = [e for e in logged if e["event"] == "osc_connected"]
    assert connected and connected[0]["output"] == "qlab" and "control" in connected[0]["rights"]
    assert [e["number"] for e in logged if e["event"] == "fire"] == ["1", "2", "3"]
    assert qlab.started == ["1", "3"] and qlab.playhead == 1 and eos.fired == [("1", "1"), ("1", "2")]


def test_the_passcode_never_comes_from_the_command_line(tmp_path, monkeypatch):
    with pytest.raises(CueError, match="passcode-file=FILE or \\$REHEARSE_QLAB_PASSCODE"):
        parse_outputs(["qlab=osc://127.0.0.1:53000?passcode=6997"])
    monkeypatch.setenv("REHEARSE_QLAB_PASSCODE", "6997")
    assert parse_outputs(["qlab=osc://127.0.0.1:53000?reply"]).by_name["qlab"].device.passcode == "6997"
    with pytest.raises(CueError, match="qlab or eos"):
        parse_outputs(["osc=osc://127.0.0.1:9000?reply"])


def test_a_headless_cues_run_logs_every_go_confirmed_by_qlab(tmp_path):
    import os
    import subprocess
    import sys

    from tests.conftest import REPO
    from tests.cues.test_cli import demo_show, read_log

    cues = [{"number": str(k), "actions": [{"type": "osc", "target": "qlab", "action": "start", "cue": str(k)}]}
            for k in (1, 2, 3)]  # fmt: skip
    _, path = demo_show(tmp_path, cues=cues)
    log = tmp_path / "log.jsonl"
    with FakeQLab(passcodes={"6997": "view|edit|control"}, no_passcode="") as qlab:
        env = {**os.environ, "REHEARSE_QLAB_PASSCODE": "6997"}  # the passcode from the environment
        run = subprocess.run(
            [sys.executable, "-m", "rehearse", "cues", "run", str(path), "--headless", "--go-after", "0.3",
             "--out", f"qlab=osc://127.0.0.1:{qlab.port}?workspace={WS}", "--log", str(log), "--timeout", "30"],
            cwd=REPO, env=env, timeout=90, capture_output=True, text=True,
        )  # fmt: skip
    assert run.returncode == 0, run.stderr
    assert "6997" not in " ".join(run.args)
    logged = read_log(log)
    assert [e["number"] for e in logged if e["event"] == "fire"] == ["1", "2", "3"]
    confirmed = [e for e in logged if e["event"] == "osc_confirmed"]
    assert [e["address"] for e in confirmed] == [f"/workspace/{WS}/cue/{k}/start" for k in (1, 2, 3)]  # the last too
    assert qlab.started == ["1", "2", "3"]
