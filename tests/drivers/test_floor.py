"""Floor targets: moving-head aiming (geometry round trip, DMX scaling) and the spike-mark line protocol.

The spike-mark protocol is our own, documented in rehearse/drivers/floor.py; it is
checked through a real socat pty pair against its simulator.
"""

from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from rehearse.drivers import DecodeError
from rehearse.drivers.floor import FloorError, MovingHead, SpikeMarks, encode_target, parse_command, parse_reply
from rehearse.drivers.sim import SimSpikeDevice
from tests.conftest import require_program
from tests.drivers.peers import PtyPair


def test_straight_down_and_quarter_turns():
    head = MovingHead("mh1", 1, position=(0.0, 4.0, 6.0))
    assert head.aim(0.0, 4.0) == (0.0, 0.0)
    pan, tilt = head.aim(6.0, 4.0)  # 6 m stage left at 6 m height: 45° off vertical
    assert abs(abs(tilt) - 45.0) < 1e-9
    assert head.floor_point(pan, tilt) == pytest.approx((6.0, 4.0))
    values = head.dmx(0.0, 0.0, intensity=1.0, colour="#ff8000")
    assert values[1] << 8 | values[2] == 32768 and values[3] << 8 | values[4] == 32768  # centres (0xFFFF/2 rounded)
    assert values[5] == 255 and (values[6], values[7], values[8]) == (255, 128, 0)


@settings(max_examples=300, deadline=None)
@given(
    st.floats(-6, 6), st.floats(0, 8),
    st.floats(-5, 5), st.floats(-2, 10), st.floats(3, 9), st.floats(-180, 180), st.booleans(), st.sampled_from([8, 16]),
)  # fmt: skip
def test_aim_round_trips_through_dmx(x, y, hx, hy, hz, yaw, hanging, bits):
    if hanging:
        head, z = MovingHead("h", 1, position=(hx, hy, hz), yaw_deg=yaw, hanging=True, bits=bits), 0.0
    else:  # a floor-standing head points up: aim it at points on a plane above it (a truss at 5 m)
        head, z = MovingHead("h", 1, position=(hx, hy, -0.5), yaw_deg=yaw, hanging=False, bits=bits), 5.0
    try:
        pan, tilt = head.aim(x, y, z)
    except FloorError:
        return
    assert abs(pan) <= 270 + 1e-6 and abs(tilt) <= 135 + 1e-6
    if abs(tilt) > 89:  # grazing angles amplify quantisation without bound
        return
    p2, t2 = head.dmx_to_angles(head.dmx(pan, tilt))
    fx, fy = head.floor_point(p2, t2, z)
    dist = math.dist(head.position, (x, y, z))
    step = 540 / ((1 << bits) - 1) + 270 / ((1 << bits) - 1)
    tol = dist * math.radians(step) / max(math.cos(math.radians(abs(tilt))), 0.05) + 1e-6
    assert math.hypot(fx - x, fy - y) <= tol


def test_spike_protocol_lines():
    assert encode_target("d1", 1.25, -0.5, "#FF8800") == b"T d1 1250 -500 ff8800\n"
    assert parse_command(b"T d1 1250 -500 ff8800\n").x_mm == 1250
    assert parse_command(b"C *").op == "C"
    parse_reply(b"OK\n")
    with pytest.raises(FloorError, match="off floor"):
        parse_reply(b"ERR off floor\n")
    with pytest.raises(DecodeError):
        parse_reply(b"what\n")
    with pytest.raises(FloorError):
        encode_target("no spaces", 0, 0)


@settings(max_examples=400, deadline=None)
@given(st.binary(max_size=60))
def test_spike_parsers_fuzz(line):
    for fn in (parse_command, parse_reply):
        try:
            fn(line)
        except (DecodeError, FloorError):
            pass


@pytest.mark.peer
def test_spike_marks_through_a_pty_and_reconnect(tmp_path):
    require_program("socat")
    pty = PtyPair(tmp_path).start()
    dev = SimSpikeDevice(pty.b).start()
    marks = SpikeMarks(pty.a, reply_timeout_s=0.3).start()
    try:
        assert marks.show({"d1": (1.0, 2.0), "d2": (-1.5, 3.25)}, {"d1": "#ff0000"})
        assert dev.board.marks == {"d1": (1000, 2000, "ff0000"), "d2": (-1500, 3250, "ffffff")}
        assert not marks.show({"d3": (50.0, 1.0)}, {})  # off the floor: ERR, device still up
        assert marks.health.state == "ok"
        dev.close()
        pty.drop()
        assert not marks.show({"d1": (0.0, 1.0)}, {})
        assert marks.health.state == "down"
        pty.restore()
        dev = SimSpikeDevice(pty.b).start()
        assert marks.show({"d1": (0.0, 1.0)}, {})
        assert marks.health.reconnects == 1 and dev.board.marks["d1"] == (0, 1000, "ffffff")
    finally:
        marks.close()
        dev.close()
        pty.drop()
