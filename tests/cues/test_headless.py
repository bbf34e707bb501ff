"""rehearse/cues/headless.py's control path: a datagram to `cues run --control`, checked by the policy and done on
a running player by ``control_command``; property-based and small, the suite's share of `make fuzz`'s
``control`` target (tests/fuzz/targets.py).  (The listener over a real socket: tests/cues/test_reliability.py.)"""

from __future__ import annotations

from dataclasses import replace

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from rehearse.cues import CueError
from rehearse.cues.clocks import InternalClock
from rehearse.cues.headless import DEMO_OUTPUTS, control_command, default_demo_cues, show_context
from rehearse.cues.outputs import parse_outputs
from rehearse.cues.player import Player
from rehearse.drivers.osc.codec import OscDecodeError, encode_message
from rehearse.drivers.osc.control import ControlPolicy, ControlRefused, parse_control
from rehearse.music.timeline import TempoMap
from rehearse.show.cues import CueList, Trigger
from rehearse.show.document import new_show

PASS = "s3cret"
LOCKED = ControlPolicy(("127.0.0.1",), PASS)


@pytest.fixture(scope="module")
def player():
    """A running player with the demo cue list of an 8-dancer show on simulated devices, every cue a GO cue:
    only a command moves it (clock, follow and hang cues would fire between a command and the check)."""
    show = new_show(TempoMap.constant(240, (4, 4), 16), 8, "Groove", "song.mid")
    cues = [replace(c, trigger=Trigger("go")) for c in default_demo_cues(show)]
    p = Player(CueList.of(cues), show.music.tempo_map, InternalClock(),
               parse_outputs(list(DEMO_OUTPUTS)), min_go_interval_s=0.0, realtime=False, **show_context(show))
    p.start(run_clock=False)
    yield p
    p.close()


def _send(player: Player, datagram: bytes, policy: ControlPolicy) -> str:
    """What the listener does with one datagram from an allowed host: 'ok', or the documented refusal's kind."""
    try:
        cmd = parse_control(datagram, "127.0.0.1", policy)
        control_command(player, replace(cmd, received_s=0.0))
    except ControlRefused:
        return "refused"
    except OscDecodeError:
        return "malformed"
    except CueError:
        return "cue"
    return "ok"


ARG = st.one_of(st.sampled_from(["1", "5.5", "6.5", "99", "", "5.50", "x" * 17, "\x7f", "\u0661", " 1"]),
                st.integers(-(2**31), 2**31 - 1), st.floats(width=32), st.booleans(), st.none(), st.binary(max_size=8))
COMMAND = st.tuples(st.sampled_from(["go", "back", "stop", "blackout", "goto", "nosuch", "", "GO", "goto/1"]),
                    st.lists(ARG, max_size=2), st.sampled_from([None, PASS, PASS + "x", ""]))


@settings(max_examples=120, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.lists(COMMAND, min_size=1, max_size=6))
def test_any_control_message_is_done_or_refused_with_its_error_and_the_playhead_stays_in_the_list(player,
                                                                                                  commands) -> None:
    for kind, args, passcode in commands:
        datagram = encode_message("/rehearse/" + kind, args + ([passcode] if passcode is not None else []))
        before = (player.playhead, len(player.log))
        locked = _send(player, datagram, LOCKED)
        if passcode != PASS:  # without the passcode nothing moves the show
            assert locked in ("refused", "malformed") and (player.playhead, len(player.log)) == before
        if kind.startswith("goto") and locked == "ok":
            assert player.cues[player.playhead].number == player.cues[player.cues.index(str(args[0]))].number
        _send(player, datagram, ControlPolicy(("127.0.0.1",)))
        assert 0 <= player.playhead <= len(player.cues)


def test_goto_an_unknown_cue_is_the_cue_error_and_a_known_one_is_on_standby(player) -> None:
    assert _send(player, encode_message("/rehearse/goto", ["99"]), ControlPolicy()) == "cue"
    assert _send(player, encode_message("/rehearse/goto", ["5.5", PASS]), LOCKED) == "ok"
    assert player.cues[player.playhead].number == "5.5"
    assert _send(player, encode_message("/rehearse/goto", [3]), ControlPolicy()) == "ok"
    assert player.cues[player.playhead].number == "3"


def test_a_go_fires_the_standby_cue_and_back_puts_the_one_before_on_standby(player) -> None:
    assert _send(player, encode_message("/rehearse/goto", ["5.5"]), ControlPolicy()) == "ok"
    assert _send(player, encode_message("/rehearse/back"), ControlPolicy()) == "ok"
    assert player.cues[player.playhead].number == "5"
    fired = len(player.log)
    assert _send(player, encode_message("/rehearse/go", [PASS]), LOCKED) == "ok"
    assert [(r.number, r.how) for r in player.log[fired:]] == [("5", "go")]
    assert player.cues[player.playhead].number == "5.5"
