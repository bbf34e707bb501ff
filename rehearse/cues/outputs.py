"""Stage outputs by name, built from ``--out NAME=SPEC`` (real devices or their simulated twins).

SPEC forms::

    enttec:/dev/ttyUSB0          DMX through an Enttec USB Pro        (kind dmx)
    artnet:HOST[:UNIVERSE]       Art-Net ArtDmx to a node, UDP 6454   (kind dmx)
    sacn:HOST[:UNIVERSE]         E1.31 unicast (HOST "multicast": the universe's group)
    osc://HOST:PORT              OSC; NAME qlab or eos picks the controller dialect (kind osc)
    msc:PORT  msc:jack/PORT      MIDI Show Control to a MIDI output port (kind msc)
    spikes:/dev/ttyACM0          LED spike-mark device on a serial port (kind floor)
    sim                          the simulated twin of whatever NAME's kind is

Without a scheme the kind comes from NAME: ``artnet=127.0.0.1:0`` is Art-Net
to 127.0.0.1, universe 0.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from . import CueError

KIND_BY_NAME = {"dmx": "dmx", "enttec": "dmx", "artnet": "dmx", "sacn": "dmx", "qlab": "osc", "eos": "osc",
                "osc": "osc", "msc": "msc", "midi": "msc", "spikes": "floor", "floor": "floor"}  # fmt: skip


@dataclass
class Output:
    """One named device: ``kind`` dmx | msc | osc | floor; ``dialect`` qlab | eos for OSC."""

    name: str
    kind: str
    device: Any
    dialect: str = ""
    spec: str = ""


@dataclass
class Outputs:
    """The stage outputs of a run by name; the player picks one per action by kind (and OSC dialect)."""

    by_name: dict[str, Output] = field(default_factory=dict)

    def add(self, out: Output) -> None:
        if out.name in self.by_name:
            raise CueError(f"--out {out.name}: given twice")
        self.by_name[out.name] = out

    def of_kind(self, kind: str) -> list[Output]:
        return [o for o in self.by_name.values() if o.kind == kind]

    def pick(self, kind: str, name: str = "", dialect: str = "") -> Output | None:
        """The output called ``name``, else the first of the kind (preferring ``dialect``)."""
        if name:
            o = self.by_name.get(name)
            if o is None or o.kind != kind:
                return None
            return o
        outs = self.of_kind(kind)
        for o in outs:
            if dialect and o.dialect == dialect:
                return o
        for o in outs:
            if dialect and o.name == dialect:
                return o
        return outs[0] if outs else None

    def start(self) -> None:
        for o in self.by_name.values():
            o.device.start()

    def close(self) -> None:
        for o in self.by_name.values():
            try:
                o.device.close()
            except Exception:  # noqa: BLE001 - closing must reach every device
                pass

    def health_lines(self) -> list[str]:
        return [f"{o.name}: {o.device.health.line()}" for o in self.by_name.values()]


def _host_universe(value: str, default_universe: int, name: str) -> tuple[str, int]:
    host, _, uni = value.partition(":")
    if not host:
        raise CueError(f"--out {name}: needs a host, e.g. 127.0.0.1:0")
    try:
        return host, int(uni) if uni else default_universe
    except ValueError:
        raise CueError(f"--out {name}: universe {uni!r} is not a number") from None


def make_output(spec: str, dmx_rate_hz: float = 40.0) -> Output:
    """One ``NAME=SPEC`` into an :class:`Output` (devices are created but not started)."""
    name, eq, value = spec.partition("=")
    name = name.strip()
    if not eq or not name or not value:
        raise CueError(f"--out {spec!r}: expected NAME=SPEC, e.g. dmx=enttec:/dev/ttyUSB0")
    if value.startswith("osc://"):
        scheme, rest = "osc", value[len("osc://") :]
    elif ":" in value and value.split(":", 1)[0] in ("enttec", "artnet", "sacn", "msc", "midi", "spikes", "serial"):
        scheme, rest = value.split(":", 1)
        scheme = {"midi": "msc", "serial": "spikes"}.get(scheme, scheme)  # config/default.toml's spellings
    elif value == "sim":
        scheme, rest = "sim", ""
    else:
        scheme, rest = name, value
    dialect = name if name in ("qlab", "eos") else ""
    if scheme == "sim":
        from rehearse.drivers import sim

        kind = KIND_BY_NAME.get(name)
        if kind is None:
            raise CueError(f"--out {spec!r}: 'sim' needs a NAME that says the kind ({', '.join(KIND_BY_NAME)})")
        dev = {"dmx": sim.SimDmxUniverse, "msc": sim.SimMscOut, "osc": sim.SimOscOut, "floor": sim.SimSpikeMarks}[kind](
            name=name
        )
        return Output(name, kind, dev, dialect, spec)
    if scheme == "enttec":
        from rehearse.drivers.enttec import EnttecPro

        if not rest:
            raise CueError(f"--out {spec!r}: enttec needs a serial port, e.g. enttec:/dev/ttyUSB0")
        return Output(name, "dmx", EnttecPro(rest, rate_hz=dmx_rate_hz, name=name), "", spec)
    if scheme == "artnet":
        from rehearse.drivers.netdmx import ArtNetSender

        host, uni = _host_universe(rest, 0, name)
        return Output(name, "dmx", ArtNetSender(host, uni, rate_hz=dmx_rate_hz, name=name), "", spec)
    if scheme == "sacn":
        from rehearse.drivers.netdmx import SacnSender

        host, uni = _host_universe(rest, 1, name)
        return Output(name, "dmx", SacnSender(None if host == "multicast" else host, uni, rate_hz=dmx_rate_hz, name=name), "", spec)
    if scheme == "osc":
        from rehearse.drivers.osc_out import OscOut

        host, _, port = rest.rpartition(":")
        if not host or not port.isdigit() or not 0 < int(port) < 65536:
            raise CueError(f"--out {spec!r}: expected osc://HOST:PORT")
        return Output(name, "osc", OscOut(host, int(port), name=name), dialect, spec)
    if scheme in ("msc", "midi"):
        from rehearse.drivers.midi import MscOut, split_api

        api, rest = split_api(rest)
        if not rest:
            raise CueError(f"--out {spec!r}: msc needs a MIDI port name")
        return Output(name, "msc", MscOut(rest, api=api, virtual=api == "jack", name=name), "", spec)
    if scheme in ("spikes", "floor"):
        from rehearse.drivers.floor import SpikeMarks

        return Output(name, "floor", SpikeMarks(rest, name=name), "", spec)
    raise CueError(f"--out {spec!r}: unknown device {scheme!r} (enttec, artnet, sacn, osc://, msc, spikes, sim)")


def specs_from_config(devices: dict[str, str]) -> list[str]:
    """``--out`` specs from a ``[devices]`` table: ``dmx = "enttec:/dev/ttyUSB0"`` -> ``dmx=enttec:/dev/ttyUSB0``;
    a value that already names its output (``osc = "qlab=osc://127.0.0.1:53000"``) is taken as it is."""
    out = []
    for key, value in devices.items():
        if not isinstance(value, str) or not value:
            raise CueError(f"devices.{key}: expected a device spec string, got {value!r}")
        out.append(value if "=" in value else f"{key}={value}")
    return out


def parse_outputs(specs: list[str], dmx_rate_hz: float = 40.0) -> Outputs:
    """Every ``NAME=SPEC`` (see the module doc) as :class:`Outputs`; DMX outputs refresh ``dmx_rate_hz`` times a
    second.  CueError for a bad or repeated spec."""
    outs = Outputs()
    for s in specs:
        outs.add(make_output(s, dmx_rate_hz))
    return outs
