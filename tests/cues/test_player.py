"""The cue player on the internal clock with simulated devices: triggers, commands, fades, blackout, log."""

from __future__ import annotations

import json
import time

import pytest

from rehearse.cues import CueError
from rehearse.cues.clocks import InternalClock
from rehearse.cues.outputs import parse_outputs
from rehearse.cues.player import Player
from rehearse.drivers.floor import MovingHead
from rehearse.music.timeline import TempoMap
from rehearse.show.cues import parse_cues

TM = TempoMap.constant(240, measures=16)  # 4/4 at 240 bpm: one measure per second, a beat per 0.25 s


def make(cues, outs=("dmx=sim", "msc=sim", "qlab=sim", "eos=sim", "spikes=sim"), **kw):
    outputs = parse_outputs(list(outs))
    return Player(parse_cues(cues), TM, InternalClock(), outputs, **kw), outputs


def dev(outputs, name):
    return outputs.by_name[name].device


def test_at_follow_hang_fire_on_time_and_are_logged(tmp_path):
    cues = [
        {"number": "1", "trigger": {"type": "at", "measure": 1, "beat": 3}, "actions": [{"type": "look", "channels": {"1": 200}, "up_s": 0.2}]},
        {"number": "2", "trigger": {"type": "follow", "wait_s": 0.1}, "actions": [{"type": "msc", "command": "GO", "cue": "2", "list": "1"}]},
        {"number": "3", "trigger": {"type": "hang", "wait_s": 0.05}, "actions": [{"type": "osc", "target": "qlab", "action": "start", "cue": "3"}]},
        {"number": "4", "trigger": {"type": "at", "measure": 2, "beat": 1}, "actions": [{"type": "osc", "target": "eos", "action": "fire", "cue": "4"}]},
    ]  # fmt: skip
    log = tmp_path / "cues.jsonl"
    p, outs = make(cues, log_path=log)
    p.start()
    try:
        assert p.wait_idle(3)
    finally:
        p.close()
    got = {r.number: r for r in p.log}
    assert got["1"].scheduled_s == pytest.approx(0.5, abs=1e-3) and got["1"].how == "clock"
    assert got["2"].scheduled_s == pytest.approx(0.6, abs=1e-3) and got["2"].how == "follow"
    assert got["3"].scheduled_s == pytest.approx(0.6 + 0.05, abs=1e-3) and got["3"].how == "hang"  # cue 2 has no fade
    assert got["4"].scheduled_s == pytest.approx(1.0, abs=1e-3) and (got["4"].measure, round(got["4"].beat)) == (2, 1)
    assert all(r.late_ms < 5 for r in p.log)
    assert dev(outs, "msc").sent[0][1] == bytes.fromhex("F0 7F 7F 02 01 01 32 00 31 F7")
    assert [a for _, a, _, _ in dev(outs, "qlab").sent] == ["/cue/3/start"]
    assert [a for _, a, _, _ in dev(outs, "eos").sent] == ["/eos/cue/1/4/fire"]
    lines = [json.loads(x) for x in log.read_text().splitlines()]
    fired = [x for x in lines if x["event"] == "fire"]
    assert [x["number"] for x in fired] == ["1", "2", "3", "4"]
    assert {"scheduled_s", "fired_s", "late_ms", "measure", "beat"} <= set(fired[0])


def test_go_back_stop_goto_and_show_mode():
    cues = [
        {"number": "1", "actions": [{"type": "look", "channels": {"1": 100}}]},
        {"number": "2", "actions": [{"type": "look", "channels": {"1": 250, "2": 50}}]},
        {"number": "5", "label": "far", "actions": [{"type": "look", "channels": {"3": 7}}]},
    ]
    p, outs = make(cues, min_go_interval_s=0.0)
    p.start()
    try:
        assert p.status()["standby"].startswith("1")
        p.go()
        p.go()
        p.render_once()
        assert dev(outs, "dmx").channels()[:2] == bytes([250, 50])
        p.back()  # cue 2 undone: back to cue 1's look, cue 2 on standby
        p.render_once()
        assert dev(outs, "dmx").channels()[:2] == bytes([100, 0]) and p.status()["standby"].startswith("2")
        p.goto("5")
        assert p.status()["standby"].startswith("5 far") and p.log[-1].number == "2"  # goto does not fire
        p.go()
        p.render_once()
        assert dev(outs, "dmx").channels()[2] == 7
        assert p.go() is None  # end of the list
        p.stop()
        assert not p.clock.running
        with pytest.raises(CueError, match="show mode"):
            p.replace_cues([{"number": "9"}])
        p.show_mode = False
        # what the MSC device would refuse is refused here too, as a run refuses it, and the list stays
        before = [c.number for c in p.cues]
        with pytest.raises(CueError, match=r"\$\.cues\[1\]\.actions\[0\]\.command: expected one of"):
            p.replace_cues([{"number": "8"}, {"number": "9", "actions": [{"type": "msc", "command": "JUMP"}]}])
        assert [c.number for c in p.cues] == before and "8" not in before
        p.replace_cues([{"number": "9"}])
        assert len(p.cues) == 1
    finally:
        p.close()


def test_double_go_is_refused():
    from rehearse.drivers.osc.control import GoGuard

    p, _ = make([{"number": str(i)} for i in range(1, 5)], min_go_interval_s=0.2)
    now = [100.0]  # the guard's clock, moved by hand: a busy machine cannot stretch the 0.2 s between GOs
    p.go_guard = GoGuard(p.go_guard.min_interval_s, clock=lambda: now[0])
    p.start()
    try:
        assert p.go() is not None
        now[0] += 0.19
        assert p.go() is None
        assert any(e["event"] == "go_refused" and "within 0.2 s" in e["reason"] for e in p.events)
        now[0] += 0.02  # 0.21 s after the accepted GO (the refused one does not restart the interval)
        assert p.go() is not None
    finally:
        p.close()


def test_fades_up_and_down_with_delays_and_rate():
    cues = [
        {"number": "1", "actions": [{"type": "look", "channels": {"1": 200, "2": 0}}]},
        {"number": "2", "actions": [{"type": "look", "channels": {"1": 0, "2": 200}, "up_s": 1.0, "down_s": 2.0, "up_delay_s": 0.5}]},
    ]
    p, _ = make(cues, min_go_interval_s=0)
    p.start()
    try:
        p.go()
        t0 = time.monotonic()
        p.go()
        uni = p.universes["dmx"]
        v = uni.values_at(t0 + 1.0)  # down: 1 s of 2 s; up: 0.5 s into its 1 s after a 0.5 s delay
        assert v[0] == pytest.approx(100, abs=2) and v[1] == pytest.approx(100, abs=2)
        assert uni.values_at(t0 + 0.4)[1] == pytest.approx(0, abs=1)  # still in the up delay
        p.set_rate(2.0)  # at 200 % every time halves
        p.goto("1", fire=True)
        t1 = time.monotonic()
        p.goto("2", fire=True)
        v = uni.values_at(t1 + 0.5)  # down 2 s -> 1 s: half way
        assert v[0] == pytest.approx(100, abs=3)
        assert p.clock.rate == 2.0
    finally:
        p.close()


def test_blackout_is_latched_and_separate_from_stop():
    p, outs = make([{"number": "1", "actions": [{"type": "look", "channels": {"1": 255}}]}])
    p.start()
    try:
        p.go()
        p.blackout(True)
        time.sleep(0.06)  # the render thread keeps sending zeros
        assert dev(outs, "dmx").channels()[0] == 0
        p.stop()
        assert p.blacked_out
        p.blackout(False)
        assert dev(outs, "dmx").channels()[0] == 255  # the look underneath was kept
    finally:
        p.close()


def test_floor_targets_from_the_plan_to_spikes_and_moving_heads():
    plan = {"dancers": ["d1", "d2"], "measures": [
        {"index": 2, "time_s": 1.0, "positions": {"d1": [1.0, 2.0, 0.0], "d2": [-1.0, 3.0, 90.0]}},
        {"index": 3, "time_s": 2.0, "positions": {"d1": [0.5, 1.0, 0.0], "d2": [-2.0, 4.0, 90.0]}}], "warnings": []}  # fmt: skip
    heads = [MovingHead("mh1", 101, position=(0.0, 4.0, 6.0)), MovingHead("mh2", 121, position=(2.0, 4.0, 6.0))]
    cues = [{"number": "1", "actions": [{"type": "floor", "group": "all", "measure": 3}]}]
    p, outs = make(cues, plan=plan, groups={"all": ["d1", "d2"]}, colours={"d1": "#ff0000"}, heads=heads)
    p.start()
    try:
        p.go()
        p.render_once()
    finally:
        p.close()
    assert dev(outs, "spikes").board.marks == {"d1": (500, 1000, "ff0000"), "d2": (-2000, 4000, "ffffff")}
    frame = dev(outs, "dmx").channels()
    values = {c: frame[c - 1] for c in range(101, 140)}
    pan, tilt = heads[0].dmx_to_angles(values)
    x, y = heads[0].floor_point(pan, tilt)
    assert (x, y) == pytest.approx((0.5, 1.0), abs=0.01)
    assert frame[100 + 5 - 1 + 1 : 100 + 8] == bytes([255, 0, 0])  # d1's colour on mh1's RGB channels


def test_a_failing_action_is_logged_and_the_show_goes_on():
    cues = [{"number": "1", "actions": [{"type": "look", "fixtures": {"nosuch": {"intensity": 1}}}]}, {"number": "2", "trigger": {"type": "follow"}}]
    p, _ = make(cues)
    p.start()
    try:
        p.go()
        assert p.wait_idle(1)
    finally:
        p.close()
    assert [r.number for r in p.log] == ["1", "2"] and "nosuch" in p.log[0].problems[0]


def test_back_moves_the_playhead_without_sending_anything_and_go_fires_the_cue_again():
    """The bug: Back re-armed a clock cue already behind the music, so the scheduler fired it again at once
    (QLab got /cue/5/start twice; the log showed a clock fire seconds late)."""
    cues = [
        {"number": "4", "actions": [{"type": "look", "channels": {"1": 100}}]},
        {"number": "5", "trigger": {"type": "at", "measure": 1, "beat": 2},
         "actions": [{"type": "look", "channels": {"1": 250}}, {"type": "osc", "target": "qlab", "action": "start", "cue": "5"},
                     {"type": "msc", "command": "GO", "cue": "5"}, {"type": "floor", "group": "all", "measure": 2}]},
        {"number": "6", "actions": [{"type": "look", "channels": {"2": 9}}]},
    ]  # fmt: skip
    plan = {"dancers": ["d1"], "measures": [{"index": 2, "time_s": 1.0, "positions": {"d1": [1.0, 2.0, 0.0]}}], "warnings": []}
    p, outs = make(cues, min_go_interval_s=0.0, plan=plan, groups={"all": ["d1"]})
    p.start(run_clock=False)
    try:
        p.go()  # cue 4; the first GO starts the music
        assert p.wait_idle(3)  # cue 5 fired on the clock
        assert [r.number for r in p.log] == ["4", "5"] and p.log[1].how == "clock" and not p.log[1].problems
        sent = (len(dev(outs, "qlab").sent), len(dev(outs, "msc").sent), dict(dev(outs, "spikes").board.marks))
        assert p.back(source="key") == "5"
        p.render_once()
        assert dev(outs, "dmx").channels()[0] == 100  # cue 5's look taken back: cue 4's level again
        assert p.status()["standby"].startswith("5") and p.status()["current"] == "4"
        time.sleep(0.3)  # several scheduler passes with the music well past cue 5's beat
        assert [r.number for r in p.log] == ["4", "5"]  # not fired again by the clock
        assert (len(dev(outs, "qlab").sent), len(dev(outs, "msc").sent), dict(dev(outs, "spikes").board.marks)) == sent
        [back] = [e for e in p.events if e["event"] == "back"]
        assert back["manual"] is True and back["source"] == "key" and back["standby"] == "5"
        rec = p.go()  # GO fires it, as a GO
        assert rec.number == "5" and rec.how == "go" and not rec.problems
        assert [a for _, a, _, _ in dev(outs, "qlab").sent] == ["/cue/5/start", "/cue/5/start"]
        p.render_once()
        assert dev(outs, "dmx").channels()[0] == 250
    finally:
        p.close()


def test_back_walks_up_the_list_and_stops_at_the_top():
    cues = [{"number": str(k), "actions": [{"type": "look", "channels": {"1": 10 * k}}]} for k in (1, 2, 3)]
    p, outs = make(cues, min_go_interval_s=0.0)
    p.start()
    try:
        p.go()
        p.go()
        assert p.back() == "2" and p.back() == "1"
        p.render_once()
        assert dev(outs, "dmx").channels()[0] == 0 and p.status()["current"] is None
        assert p.back() is None  # the top of the list: refused, logged
        assert p.events[-1]["event"] == "back_refused"
        p.goto("3")
        assert p.back() == "2"  # after a go-to: only the playhead moves, the look on stage stays
        p.render_once()
        assert dev(outs, "dmx").channels()[0] == 0 and len(p.log) == 2
    finally:
        p.close()


def test_a_go_counts_its_lateness_from_when_it_arrived():
    p, _ = make([{"number": "1"}], min_go_interval_s=0.0)
    p.start()
    try:
        arrived = time.monotonic() - 0.25  # a packet that waited a quarter second behind others
        rec = p.go(source="osc 127.0.0.1", received_s=arrived)
        assert rec.late_ms >= 250 and rec.how == "go"
    finally:
        p.close()


def test_the_log_can_be_a_stream(tmp_path):
    import io

    buf = io.StringIO()
    p, _ = make([{"number": "1"}], log_path=buf)
    p.start()
    p.go()
    p.close()
    lines = [json.loads(x) for x in buf.getvalue().splitlines()]
    assert [e["event"] for e in lines][0] == "start" and any(e["event"] == "fire" for e in lines)
    assert not buf.closed  # the caller's stream (stdout) stays open


def test_floor_marks_for_a_dancer_the_plan_lacks_are_a_named_drop_and_the_rest_play():
    plan = {"dancers": ["d1"], "measures": [{"index": 2, "time_s": 1.0, "positions": {"d1": [1.0, 2.0, 0.0]}}], "warnings": []}
    p, outs = make([{"number": "1", "actions": [{"type": "floor", "group": "all", "measure": 2}]}],
                   plan=plan, groups={"all": ["d1", "d2"]})
    p.start()
    try:
        rec = p.go()
    finally:
        p.close()
    assert dev(outs, "spikes").board.marks == {"d1": (1000, 2000, "ffffff")}
    assert rec.problems and "d2 have no place in the plan" in rec.problems[0]
