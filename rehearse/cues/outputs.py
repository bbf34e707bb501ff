"""Stage outputs by name, built from ``--out NAME=SPEC`` (real devices or their simulated twins).

SPEC forms::

    enttec:/dev/ttyUSB0          DMX through an Enttec USB Pro        (kind dmx)
    artnet:HOST[:UNIVERSE][?OPTS]  Art-Net ArtDmx to a node, UDP 6454   (kind dmx)
    sacn:HOST[:UNIVERSE][?OPTS]    E1.31 unicast (HOST "multicast": the universe's group)
    osc://HOST:PORT              OSC; NAME qlab or eos picks the controller dialect (kind osc)
    osc://HOST:PORT?reply        two-way QLab / Eos: replies confirm each GO, a silent peer is DOWN;
                                 qlab: &workspace=ID &passcode-file=F (else $REHEARSE_QLAB_PASSCODE);
                                 both: &reply-port=N (Eos: its OSC TX port, 8001) &timeout=S (1)
    msc:PORT  msc:jack/PORT      MIDI Show Control to a MIDI output port (kind msc)
    spikes:/dev/ttyACM0          LED spike-mark device on a serial port (kind floor)
    sim                          the simulated twin of whatever NAME's kind is

Without a scheme the kind comes from NAME: ``artnet=127.0.0.1:0`` is Art-Net
to 127.0.0.1, universe 0.

Network DMX options, query style after the universe (``&`` between them)::

    sacn:multicast:1?priority=150&name=Main&iface=10.0.0.5
    artnet:10.0.0.20:3?iface=10.0.0.5
    artnet:subscribers:3?poll=10.255.255.255

sACN: ``priority`` 0–200 (default 100; a receiver takes the highest
priority source of a universe), ``name`` the source name consoles show (at
most 63 bytes, default rehearse), ``iface`` the IPv4 address of the network
interface to send from (multicast joins go out there), ``discovery`` on|off
(universe discovery every 10 s, default on), ``port`` the receiver's UDP port
(default 5568).  The CID is this installation's (kept in
``~/.config/rehearse/sacn.toml``, see ``rehearse.drivers.netdmx``).  Art-Net:
``iface`` the local address the node binds (its ArtDmx leave from port 6454
there and ArtPoll is answered there; default every interface).  HOST
``subscribers`` sends unicast to every node whose ArtPollReply lists an output
port at the universe (Art-Net 4's subscription), polling ``poll`` (a broadcast
address, default 255.255.255.255) every 2.5 s.  The same
strings work in a config's ``[devices]`` table (rig files patch fixtures to
outputs by name and do not configure outputs).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any
from urllib.parse import unquote

from rehearse.drivers import sim
from rehearse.drivers.enttec import EnttecPro
from rehearse.drivers.floor import SpikeMarks
from rehearse.drivers.midi import MscOut, split_api
from rehearse.drivers.netdmx import ArtNetSender, NetDmxError, SacnSender
from rehearse.drivers.osc.codec import OscError
from rehearse.drivers.osc.transport import OscOut
from rehearse.drivers.osc_peers import make_peer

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


SACN_OPTIONS = ("priority", "name", "iface", "discovery", "port")
ARTNET_OPTIONS = ("iface", "poll")


def _options(value: str, allowed: tuple[str, ...], name: str) -> tuple[str, dict[str, str]]:
    """``HOST:UNIVERSE?k=v&k=v`` as the address part and the options (each known and given once)."""
    address, q, query = value.partition("?")
    opts: dict[str, str] = {}
    if not q:
        return address, opts
    for item in query.split("&"):
        key, eq, v = item.partition("=")
        key = key.strip()
        if key not in allowed:
            raise CueError(f"--out {name}: unknown option {key!r} (have: {', '.join(allowed)})")
        if not eq or not v:
            raise CueError(f"--out {name}: option {key} needs a value, e.g. {key}=...")
        if key in opts:
            raise CueError(f"--out {name}: option {key} given twice")
        opts[key] = unquote(v)  # %20 for a space in a source name
    return address, opts


def _int_option(opts: dict[str, str], key: str, lo: int, hi: int, name: str) -> int | None:
    if key not in opts:
        return None
    v = opts[key]
    if not v.isdigit() or not lo <= int(v) <= hi:
        raise CueError(f"--out {name}: {key}={v!r} is not a whole number from {lo} to {hi}")
    return int(v)


def _artnet(rest: str, name: str, rate_hz: float) -> ArtNetSender:
    address, opts = _options(rest, ARTNET_OPTIONS, name)
    host, uni = _host_universe(address, 0, name)
    if "poll" in opts and host != "subscribers":
        raise CueError(f"--out {name}: poll= is for artnet:subscribers:UNIVERSE (the nodes that subscribed)")
    try:
        sender = ArtNetSender(host, uni, rate_hz=rate_hz, name=name, bind=opts.get("iface"), poll=opts["poll"]) \
            if "poll" in opts else ArtNetSender(host, uni, rate_hz=rate_hz, name=name, bind=opts.get("iface"))
        return sender
    except NetDmxError as exc:
        raise CueError(f"--out {name}: {exc}") from None


def _sacn(rest: str, name: str, rate_hz: float) -> SacnSender:
    address, opts = _options(rest, SACN_OPTIONS, name)
    host, uni = _host_universe(address, 1, name)
    if not 1 <= uni <= 63999:
        raise CueError(f"--out {name}: sACN universe {uni} is outside 1–63999")
    kw: dict = {}
    if (prio := _int_option(opts, "priority", 0, 200, name)) is not None:
        kw["priority"] = prio
    if (port := _int_option(opts, "port", 1, 65535, name)) is not None:
        kw["port"] = port
    if "name" in opts:
        kw["source_name"] = opts["name"]
    if "discovery" in opts:
        flag = opts["discovery"].lower()
        if flag not in ("on", "off"):
            raise CueError(f"--out {name}: discovery={opts['discovery']!r}: expected on or off")
        kw["discovery"] = flag == "on"
    try:
        return SacnSender(None if host == "multicast" else host, uni, rate_hz=rate_hz, name=name,
                          iface=opts.get("iface"), **kw)  # fmt: skip
    except NetDmxError as exc:
        raise CueError(f"--out {name}: {exc}") from None


def _scheme(name: str, value: str) -> tuple[str, str]:
    """The device scheme of ``NAME=VALUE`` and the rest of VALUE; without a scheme, NAME says it."""
    if value.startswith("osc://"):
        return "osc", value[len("osc://") :]
    if ":" in value and value.split(":", 1)[0] in ("enttec", "artnet", "sacn", "msc", "midi", "spikes", "serial"):
        scheme, rest = value.split(":", 1)
        return {"midi": "msc", "serial": "spikes"}.get(scheme, scheme), rest  # config/default.toml's spellings
    if value == "sim":
        return "sim", ""
    return name, value


def _sim_output(name: str, rest: str, spec: str, dialect: str, rate_hz: float) -> Output:
    kind = KIND_BY_NAME.get(name)
    if kind is None:
        raise CueError(f"--out {spec!r}: 'sim' needs a NAME that says the kind ({', '.join(KIND_BY_NAME)})")
    dev = {"dmx": sim.SimDmxUniverse, "msc": sim.SimMscOut, "osc": sim.SimOscOut, "floor": sim.SimSpikeMarks}[kind](
        name=name
    )
    return Output(name, kind, dev, dialect, spec)


def _enttec_output(name: str, rest: str, spec: str, dialect: str, rate_hz: float) -> Output:
    if not rest:
        raise CueError(f"--out {spec!r}: enttec needs a serial port, e.g. enttec:/dev/ttyUSB0")
    return Output(name, "dmx", EnttecPro(rest, rate_hz=rate_hz, name=name), "", spec)


def _artnet_output(name: str, rest: str, spec: str, dialect: str, rate_hz: float) -> Output:
    return Output(name, "dmx", _artnet(rest, name, rate_hz), "", spec)


def _sacn_output(name: str, rest: str, spec: str, dialect: str, rate_hz: float) -> Output:
    return Output(name, "dmx", _sacn(rest, name, rate_hz), "", spec)


def _osc_output(name: str, rest: str, spec: str, dialect: str, rate_hz: float) -> Output:
    rest, _, query = rest.partition("?")  # ?reply, ?workspace=ID&passcode-file=F ...: two-way QLab / Eos
    host, _, port = rest.rpartition(":")
    if not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise CueError(f"--out {spec!r}: expected osc://HOST:PORT")
    if query:
        try:
            return Output(name, "osc", make_peer(dialect, host, int(port), query, name), dialect, spec)
        except OscError as exc:
            raise CueError(f"--out {spec!r}: {exc}") from None
    return Output(name, "osc", OscOut(host, int(port), name=name), dialect, spec)


def _msc_output(name: str, rest: str, spec: str, dialect: str, rate_hz: float) -> Output:
    api, rest = split_api(rest)
    if not rest:
        raise CueError(f"--out {spec!r}: msc needs a MIDI port name")
    return Output(name, "msc", MscOut(rest, api=api, virtual=api == "jack", name=name), "", spec)


def _floor_output(name: str, rest: str, spec: str, dialect: str, rate_hz: float) -> Output:
    return Output(name, "floor", SpikeMarks(rest, name=name), "", spec)


# scheme -> the Output of (NAME, the rest of SPEC, the whole spec, OSC dialect, DMX refresh rate in Hz)
_OUTPUT_OF: dict[str, Callable[[str, str, str, str, float], Output]] = {
    "sim": _sim_output, "enttec": _enttec_output, "artnet": _artnet_output, "sacn": _sacn_output,
    "osc": _osc_output, "msc": _msc_output, "midi": _msc_output, "spikes": _floor_output, "floor": _floor_output,
}  # fmt: skip


def make_output(spec: str, dmx_rate_hz: float = 40.0) -> Output:
    """One ``NAME=SPEC`` into an :class:`Output` (devices are created but not started)."""
    name, eq, value = spec.partition("=")
    name = name.strip()
    if not eq or not name or not value:
        raise CueError(f"--out {spec!r}: expected NAME=SPEC, e.g. dmx=enttec:/dev/ttyUSB0")
    scheme, rest = _scheme(name, value)
    build = _OUTPUT_OF.get(scheme)
    if build is None:
        raise CueError(f"--out {spec!r}: unknown device {scheme!r} (enttec, artnet, sacn, osc://, msc, spikes, sim)")
    return build(name, rest, spec, name if name in ("qlab", "eos") else "", dmx_rate_hz)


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
