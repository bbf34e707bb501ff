"""`--out NAME=SPEC` and config [devices] tables into devices (created, not started)."""

from __future__ import annotations

import pytest

from rehearse.cues import CueError
from rehearse.cues.outputs import make_output, parse_outputs, specs_from_config
from rehearse.drivers.enttec import EnttecPro
from rehearse.drivers.floor import SpikeMarks
from rehearse.drivers.midi import MscOut
from rehearse.drivers.netdmx import ArtNetSender, SacnSender
from rehearse.drivers.osc.transport import OscOut
from rehearse.drivers.sim import SimDmxUniverse, SimSpikeMarks


@pytest.mark.parametrize(
    "spec,kind,cls,check",
    [
        ("dmx=enttec:/dev/ttyUSB0", "dmx", EnttecPro, lambda d: d.port == "/dev/ttyUSB0"),
        ("artnet=127.0.0.1:0", "dmx", ArtNetSender, lambda d: (d.host, d.universe) == ("127.0.0.1", 0)),
        ("stage=artnet:10.0.0.5:3", "dmx", ArtNetSender, lambda d: d.universe == 3),
        ("sacn=127.0.0.1:2", "dmx", SacnSender, lambda d: (d.host, d.universe) == ("127.0.0.1", 2)),
        ("sacn=multicast:7", "dmx", SacnSender, lambda d: d.host == "239.255.0.7"),
        ("qlab=osc://127.0.0.1:53000", "osc", OscOut, lambda d: d.port == 53000),
        ("msc=msc:jack/show out", "msc", MscOut, lambda d: (d.api, d.port_name) == ("jack", "show out")),
        ("msc=midi:PORT NAME", "msc", MscOut, lambda d: d.port_name == "PORT NAME"),
        ("floor=serial:/dev/ttyACM0", "floor", SpikeMarks, lambda d: d.port == "/dev/ttyACM0"),
        ("dmx=sim", "dmx", SimDmxUniverse, lambda d: True),
        ("spikes=sim", "floor", SimSpikeMarks, lambda d: True),
    ],
)
def test_specs(spec, kind, cls, check):
    o = make_output(spec)
    assert o.kind == kind and isinstance(o.device, cls) and check(o.device)


@pytest.mark.parametrize("spec", ["dmx", "=sim", "lamp=sim", "x=ftp://a", "qlab=osc://127.0.0.1:x", "artnet=:1", "dmx=enttec:"])
def test_bad_specs_say_so(spec):
    with pytest.raises(CueError, match="--out"):
        make_output(spec)


def test_sacn_options_reach_the_sender():
    d = make_output("main=sacn:multicast:1?priority=150&name=Main%20desk&iface=127.0.0.1&discovery=off&port=6000").device
    assert (d.host, d.port, d.universe, d.multicast) == ("239.255.0.1", 6000, 1, True)
    assert (d.priority, d.source_name, d.iface, d.discovery) == (150, "Main desk", "127.0.0.1", False)
    plain = make_output("sacn=10.0.0.9:4").device
    assert (plain.priority, plain.source_name, plain.iface, plain.discovery, plain.multicast) == (
        100, "rehearse", None, True, False)
    assert plain.cid is None  # read from the installation's file when it starts, never by `cues check`
    art = make_output("stage=artnet:10.0.0.20:3?iface=127.0.0.1").device
    assert (art.host, art.universe, art._bind) == ("10.0.0.20", 3, "127.0.0.1")
    sub = make_output("stage=artnet:subscribers:3?poll=10.255.255.255").device
    assert sub.to_subscribers and sub.poll == "10.255.255.255" and not art.to_subscribers


@pytest.mark.parametrize(
    "spec,says",
    [
        ("s=sacn:multicast:1?priority=201", "priority='201' is not a whole number from 0 to 200"),
        ("s=sacn:multicast:1?priority=-1", "priority"),
        ("s=sacn:multicast:1?colour=red", "unknown option 'colour' (have: priority, name, iface, discovery, port)"),
        ("s=sacn:multicast:1?name=", "option name needs a value"),
        ("s=sacn:multicast:1?priority=1&priority=2", "given twice"),
        ("s=sacn:multicast:1?iface=eth0", "'eth0' is not an IPv4 address"),
        ("s=sacn:multicast:1?discovery=maybe", "expected on or off"),
        ("s=sacn:multicast:0", "outside 1–63999"),
        ("s=sacn:multicast:1?name=" + "x" * 64, "longer than 63 bytes"),
        ("a=artnet:10.0.0.1:1?priority=3", "unknown option 'priority' (have: iface, poll)"),
        ("a=artnet:10.0.0.1:1?poll=10.255.255.255", "poll= is for artnet:subscribers:UNIVERSE"),
        ("a=artnet:subscribers:1?poll=everyone", "poll address 'everyone' is not an IPv4 address"),
    ],
)
def test_bad_network_dmx_options_say_which(spec, says):
    with pytest.raises(CueError, match="--out") as e:
        make_output(spec)
    assert says in str(e.value)


def test_config_table_and_duplicates():
    specs = specs_from_config({"dmx": "sim", "osc": "qlab=osc://127.0.0.1:53000"})
    assert specs == ["dmx=sim", "qlab=osc://127.0.0.1:53000"]
    assert parse_outputs(specs).pick("osc", dialect="qlab").name == "qlab"
    with pytest.raises(CueError, match="twice"):
        parse_outputs(["dmx=sim", "dmx=sim"])
