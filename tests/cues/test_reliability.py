"""Reliability: the Enttec's serial port vanishes and returns 10 times mid-show.

The show goes on (every cue fires on time and is logged), the port reconnects
within 1 s of its return, and the first frame after each return carries the
current look (hold last look, resend on reconnect).  A real socat pty pair is
removed and recreated each time; the far end is our widget twin.
"""

from __future__ import annotations

import time

import pytest

from rehearse.cues.clocks import InternalClock
from rehearse.cues.cuelist import parse_cues
from rehearse.cues.outputs import Output, Outputs
from rehearse.cues.player import Player
from rehearse.drivers.enttec import EnttecPro
from rehearse.drivers.sim import SimEnttecWidget
from rehearse.music.timeline import TempoMap
from tests.conftest import require_program
from tests.drivers.peers import PtyPair

TM = TempoMap.constant(240, measures=16)  # a beat every 0.25 s


@pytest.mark.peer
def test_port_drops_ten_times_mid_show(tmp_path):
    require_program("socat")
    n_cues = 26
    cues = parse_cues(
        [
            {"number": str(k + 1), "trigger": {"type": "at", "measure": 1 + k // 4, "beat": 1 + k % 4},
             "actions": [{"type": "look", "channels": {"1": 5 + 9 * k, "2": 255}}]}
            for k in range(n_cues)
        ]
    )  # fmt: skip
    pty = PtyPair(tmp_path).start()
    widget = SimEnttecWidget(pty.b).start()
    outs = Outputs()
    outs.add(Output("dmx", "dmx", EnttecPro(pty.a, rate_hz=40, name="dmx")))
    player = Player(cues, TM, InternalClock(), outs).start()
    returns = []
    try:
        time.sleep(0.3)
        for _ in range(10):
            widget.close()
            pty.drop()
            time.sleep(0.2)
            pty.restore()
            t_back = time.monotonic()
            widget = SimEnttecWidget(pty.b).start()
            assert widget.wait_frames(1, timeout_s=1.5), "no frame after the port came back"
            returns.append((t_back, widget.frames[0]))
            time.sleep(0.25)
        assert player.wait_idle(5)
    finally:
        player.close()
        widget.close()
        pty.drop()
    # the show went on: every cue fired, on time, whatever the port was doing
    assert [r.number for r in player.log] == [str(k + 1) for k in range(n_cues)]
    assert max(r.late_ms for r in player.log) < 10
    dmx = outs.by_name["dmx"].device
    assert dmx.health.reconnects == 10
    fired = [(player._t_start + r.fired_s, 5 + 9 * int(r.number) - 9) for r in player.log]
    for t_back, (t_frame, sc, slots) in returns:
        assert t_frame - t_back < 1.0  # reconnected within 1 s of the port's return
        assert sc == 0 and slots[1] == 255
        # the resent look is the one on stage then (the last cue fired before the frame, or the one before)
        before = [v for t, v in fired if t <= t_frame]
        assert slots[0] in before[-2:] or (not before and slots[0] == 0)
