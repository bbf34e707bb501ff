"""`--out NAME=SPEC` and config [devices] tables into devices (created, not started)."""

from __future__ import annotations

import pytest

from rehearse.cues import CueError
from rehearse.cues.outputs import make_output, parse_outputs, specs_from_config
from rehearse.drivers.enttec import EnttecPro
from rehearse.drivers.floor import SpikeMarks
from rehearse.drivers.midi import MscOut
from rehearse.drivers.netdmx import ArtNetSender, SacnSender
from rehearse.drivers.osc_out import OscOut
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


def test_config_table_and_duplicates():
    specs = specs_from_config({"dmx": "sim", "osc": "qlab=osc://127.0.0.1:53000"})
    assert specs == ["dmx=sim", "qlab=osc://127.0.0.1:53000"]
    assert parse_outputs(specs).pick("osc", dialect="qlab").name == "qlab"
    with pytest.raises(CueError, match="twice"):
        parse_outputs(["dmx=sim", "dmx=sim"])
