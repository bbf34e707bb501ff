"""The stage manager's screen without a terminal: what each key does to a real player, and typing a go-to.

(The screen in a real pty, drawing and quitting, is tests/cues/test_cli.py's test_terminal_screen_keys.)
"""

from __future__ import annotations

import curses

import pytest

from rehearse.cues.clocks import InternalClock
from rehearse.cues.outputs import parse_outputs
from rehearse.cues.player import Player
from rehearse.cues.screen import GOTO_PROMPT, KEYS, type_goto
from rehearse.music.timeline import TempoMap
from rehearse.show.cues import parse_cues

TM = TempoMap.constant(240, measures=16)
CUES = [{"number": n, "label": f"look {n}", "trigger": {"type": "go"},
         "actions": [{"type": "look", "channels": {"1": 100}}]} for n in ("1", "2", "3", "3.5")]


@pytest.fixture
def player():
    p = Player(parse_cues(CUES), TM, InternalClock(), parse_outputs(["dmx=sim"]), min_go_interval_s=0.0,
               realtime=False).start(run_clock=False)
    yield p
    p.close()


def press(player: Player, key: str | int) -> str | None:
    return KEYS[key if isinstance(key, int) else ord(key)](player)


def test_keys_go_back_blackout_and_rate(player):
    assert press(player, " ") == "GO 1 look 1" and player.current == 0
    assert press(player, "b") == "back: standby 1 (GO fires it)" and player.playhead == 0
    assert press(player, 27) == "BLACKOUT" and player.blacked_out
    assert press(player, 27) == "blackout released" and not player.blacked_out
    assert press(player, "+") is None and player.rate == pytest.approx(1.1)  # the rate keys leave the message
    assert press(player, "-") is None and press(player, "-") is None and player.rate == pytest.approx(0.9)
    assert press(player, "0") is None and player.rate == 1.0
    assert press(player, "s") == "stopped (GO resumes)"


def test_typing_a_go_to_puts_that_cue_on_standby(player):
    entry: str | None = GOTO_PROMPT
    for ch in "3.5":
        entry, said = type_goto(player, entry, ord(ch))
        assert said is None
    assert entry == GOTO_PROMPT + "3.5"
    entry, _ = type_goto(player, entry, curses.KEY_BACKSPACE)
    entry, _ = type_goto(player, entry, curses.KEY_BACKSPACE)
    assert entry == GOTO_PROMPT + "3"
    entry, said = type_goto(player, entry, 10)  # Enter
    assert entry is None and said == "standby 3" and player.playhead == 2


def test_backspace_stops_at_the_prompt_and_esc_gives_up(player):
    entry, _ = type_goto(player, GOTO_PROMPT, 127)
    assert entry == GOTO_PROMPT
    entry, said = type_goto(player, GOTO_PROMPT + "2", 27)
    assert entry is None and said is None and player.playhead == 0  # nothing moved


def test_a_cue_the_list_does_not_have_is_named_and_the_screen_goes_on(player):
    entry, said = type_goto(player, GOTO_PROMPT + "9", curses.KEY_ENTER)
    assert entry is None and said is not None and "9" in said and player.playhead == 0
