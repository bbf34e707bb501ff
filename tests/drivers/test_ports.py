"""drivers.bind: a port another program holds is one plain line naming the listener and the address; and the
one Port contract (start, close, ``with``, health) every transport keeps."""

from __future__ import annotations

import errno
import pickle
import socket

import numpy as np
import pytest

from rehearse.drivers import BindError, DriverError, Port, bind
from rehearse.drivers.osc.control import ControlServer
from rehearse.drivers.sim_studio import SimBvhServer


@pytest.fixture
def taken():
    s = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 0)
    s.bind(("127.0.0.1", 0))
    s.listen(1)
    u = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    u.bind(("127.0.0.1", s.getsockname()[1]))  # the same number over UDP too, where free
    yield s.getsockname()[1]
    s.close()
    u.close()


def test_a_busy_port_names_the_listener_and_address(taken):
    t = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    with pytest.raises(BindError) as got:
        bind(t, "127.0.0.1", taken, "mocap osc")
    t.close()
    assert str(got.value) == f"mocap osc 127.0.0.1:{taken}: port busy: another program is listening there"
    assert got.value.errno == errno.EADDRINUSE and isinstance(got.value, OSError) and isinstance(got.value, DriverError)
    again = pickle.loads(pickle.dumps(got.value))  # from a worker process: the same parts
    assert (str(again), again.address, again.why, again.errno) == (str(got.value), got.value.address,
                                                                    got.value.why, got.value.errno)


def test_an_address_not_of_this_machine():
    t = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    with pytest.raises(BindError, match=r"^x 192\.0\.2\.1:9000: not an address of this machine$"):
        bind(t, "192.0.2.1", 9000, "x")  # TEST-NET-1 (RFC 5737): never local
    t.close()


def test_listeners_say_which_port_is_busy(taken):
    with pytest.raises(BindError, match=rf"osc-control \(osc udp\) 127\.0\.0\.1:{taken}: port busy"):
        ControlServer(lambda c: None, host="127.0.0.1", port=taken)
    with pytest.raises(BindError, match=rf"simulated studio \(tcp\) 127\.0\.0\.1:{taken}: port busy"):
        SimBvhServer(np.zeros((4, 6)), 1 / 60, host="127.0.0.1", port=taken)


def test_the_mocap_receiver_says_which_port_is_busy(taken):
    from rehearse.drivers.osc.receiver import MocapReceiver

    with pytest.raises(BindError, match=rf"^mocap osc \(udp\) 127\.0\.0\.1:{taken}: port busy"):
        MocapReceiver(["Hips"], "127.0.0.1", taken)


def test_record_names_the_busy_port_in_one_line(taken, tmp_path, capsys):
    from rehearse.cli import main
    from tests.conftest import BUNDLED

    walk = BUNDLED / "bvh" / "cmu_12_01_walk.bvh"
    code = main(["record", "--bpm", "120", "--measures", "1", "--source", f"osc://127.0.0.1:{taken}",
                 "--skeleton", str(walk), "--take", "t", "--library", str(tmp_path / "steps")])
    err = [x for x in capsys.readouterr().err.splitlines() if x.startswith("rehearse ")]
    assert code == 2 and len(err) == 1, err
    assert err[0] == (f"rehearse record: error: --source osc://127.0.0.1:{taken}: cannot listen on 127.0.0.1:{taken}: "
                      "port busy: another program is listening there"), err


def test_every_transport_is_a_port():
    from rehearse.drivers import bvh_broadcast, enttec, floor, netdmx, osc_peers, psn, sim
    from rehearse.drivers.midi import ports as midi_ports
    from rehearse.drivers.osc import control, receiver, transport

    transports = [enttec.EnttecPro, netdmx.ArtNetSender, netdmx.SacnSender, osc_peers.QLabPeer, osc_peers.EosPeer,
                  psn.PsnSender, psn.PsnReceiver, bvh_broadcast.BvhBroadcastReceiver, bvh_broadcast.BvhBinaryReceiver,
                  floor.SpikeMarks, transport.OscOut, transport.OscReceiver, receiver.MocapReceiver,
                  control.ControlServer, midi_ports.MscOut, midi_ports.ScheduledOut, midi_ports.TimedInput,
                  midi_ports.RtMidiOutput, midi_ports.RtMidiInput, sim.SimDmxUniverse, sim.SimMscOut, sim.SimOscOut,
                  sim.SimSpikeMarks, sim.SimEnttecWidget]
    assert [t.__name__ for t in transports if not issubclass(t, Port)] == []


def test_with_starts_and_closes_and_health_follows():
    from rehearse.drivers.midi import ScheduledOut
    from rehearse.drivers.osc.receiver import MocapReceiver
    from rehearse.drivers.osc.transport import OscOut

    sent: list[bytes] = []
    with ScheduledOut(sent.append, [(0.0, b"\xf8")]) as clock:  # an event already past is sent at once
        assert clock.health.state == "ok" and clock.wait(5.0)
    assert sent == [b"\xf8"] and clock.health.state == "off"
    with MocapReceiver(["Hips"]) as rx, OscOut("127.0.0.1", rx.port) as out:
        assert out.health.state == "ok" and rx.health.state == "ok" and str(rx.port) in rx.health.detail
        out.send("/rehearse/frame", [1])
    assert (out.health.state, rx.health.state) == ("off", "off")
    with pytest.raises(OSError):
        rx.sock.getsockname()  # released
    from rehearse.drivers import sim

    for stand_in in (sim.SimDmxUniverse, sim.SimMscOut, sim.SimOscOut, sim.SimSpikeMarks):
        with stand_in() as s:  # the cue player starts and closes a simulated output like a real one
            assert type(s) is stand_in and (s.health.state, s.health.detail) == ("ok", "simulated")
        assert s.health.state == "off", stand_in.__name__


def test_a_port_that_keeps_no_health_gets_one_that_is_off():
    class Bare(Port):
        def close(self) -> None:
            pass

    with Bare() as p:
        assert p.health.name == "bare" and p.health.state == "off"
    with pytest.raises(AttributeError, match="no attribute 'nothing'"):
        p.nothing  # noqa: B018
