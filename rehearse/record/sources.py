"""Where a take's frames come from: the ``--source`` URL of `rehearse record`, its receiver, and the simulated
studio that streams a clip for ``sim://``.

Sources: ``osc://HOST:PORT`` (UDP) or ``osc.tcp://HOST:PORT`` with ``?preset=NAME`` (kinectv2, osceleton,
natnet, rehearse, PATH.toml) and ``?scale=N``; ``bvh://HOST:PORT`` (Axis Neuron's text BVH broadcast over TCP)
or ``bvh.udp://HOST:PORT`` (its binary variant) with ``?reference=REF.bvh``; ``sim://CLIP.bvh`` with
``?preset=NAME`` or ``?transport=udp|tcp|bvh|bvh.udp``.  Times in seconds.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from rehearse.config import MOCAP_PRESETS
from rehearse.drivers.bvh_broadcast import BvhBinaryReceiver, BvhBroadcastReceiver
from rehearse.drivers.osc_mocap import (
    MocapReceiver,
    Preset,
    PresetError,
    load_preset,
    parse_osc_url,
    parse_source_url,
    parse_url_options,
)
from rehearse.drivers.sim_studio import SimBvhServer, SimSettings, SimStudio

from ..errors import RehearseError
from ..files import listen_error_line, read_text
from ..motion import Motion, Skeleton, read_bvh
from ..tomltext import parse_toml
from .recorder import ChannelStream
from .studio import clip_stream

SIM_TRANSPORTS = ("udp", "tcp", "bvh", "bvh.udp")


@dataclass(frozen=True)
class MocapSource:
    """A parsed ``--source``: ``kind`` ``"osc"`` (joints over OSC, read by ``preset``) or ``"bvh"`` (BVH channel
    values), over ``transport`` ``"udp"`` or ``"tcp"`` at ``host``:``port`` (port 0 for ``sim://``: any free one);
    ``clip`` the BVH a ``sim://`` source streams; ``stream`` what the take log says of the stream; ``reference``
    the rig's BVH a live BVH broadcast names (``?reference=`` or config/mocap/bvh/axis_neuron.toml; '' none)."""

    url: str
    kind: str
    transport: str
    host: str
    port: int
    clip: Motion | None = None
    preset: Preset | None = None
    stream: dict = field(default_factory=dict)
    reference: str = ""


def parse_mocap_source(url: str) -> MocapSource:
    """``--source URL`` checked and read (a ``sim://`` clip is loaded); a :class:`RehearseError` names what is
    wrong, before any port opens."""
    clip: Motion | None = None
    if url.startswith("sim://"):
        kind, transport, host, port, options, clip = _parse_sim(url)
    elif url.startswith(("bvh://", "bvh.udp://")):
        kind, transport, host, port, options, clip = _parse_bvh(url)
    elif url.split("://", 1)[0] in ("osc", "osc.udp", "osc.tcp"):
        try:
            transport, host, port, options = parse_source_url(url)
        except ValueError as exc:
            raise RehearseError(str(exc)) from None
        kind = "osc"
    else:
        raise RehearseError(f"--source {url}: expected osc://HOST:PORT, osc.tcp://, bvh://HOST:PORT, bvh.udp:// "
                            "or sim://CLIP.bvh")
    known = {"preset", "scale"} if kind == "osc" else {"reference"}
    unknown = sorted(set(options) - known)
    if unknown:
        raise RehearseError(f"--source {url}: unknown option {unknown[0]!r} (known: {', '.join(sorted(known))})")
    if kind == "osc":
        preset, stream = _osc_stream(url, options)
        return MocapSource(url, kind, transport, host, port, clip, preset, stream)
    # a BVH broadcast, real or simulated: the take log says so either way
    reference = (options.get("reference") or bvh_reference()) if clip is None else ""
    stream = {"preset": "axis_neuron", "space": "channels"}
    if transport == "udp":  # binary BVH over UDP has no frame number: the take is renumbered from arrivals
        stream["numbered"] = "arrival"
    return MocapSource(url, kind, transport, host, port, clip, None, stream, reference)


def _parse_sim(url: str) -> tuple[str, str, str, int, dict[str, str], Motion]:
    """``sim://CLIP.bvh[?...]``: (kind, transport, host, port, options, the clip)."""
    path, _, query = url[len("sim://"):].partition("?")
    if not Path(path).is_file():
        raise RehearseError(f"--source {url}: no such BVH file {path}")
    try:
        options = parse_url_options(query, url, "--source")
    except ValueError as exc:
        raise RehearseError(str(exc)) from None
    transport = options.pop("transport", "udp")
    if transport not in SIM_TRANSPORTS:
        raise RehearseError(f"--source {url}: transport is udp, tcp, bvh or bvh.udp")
    clip = read_bvh(path)
    kind = "osc" if transport in ("udp", "tcp") else "bvh"
    return kind, "udp" if transport == "bvh.udp" else transport, "127.0.0.1", 0, options, clip


def _parse_bvh(url: str) -> tuple[str, str, str, int, dict[str, str], None]:
    """``bvh://HOST:PORT`` (TCP) or ``bvh.udp://HOST:PORT``: (kind, transport, host, port, options, no clip)."""
    transport = "udp" if url.startswith("bvh.udp://") else "tcp"
    rest, _, query = url.split("://", 1)[1].partition("?")
    try:
        host, port = parse_osc_url("osc://" + rest)
        options = parse_url_options(query, url, "--source")
    except ValueError as exc:
        raise RehearseError(str(exc).replace("osc://", "bvh://")) from None
    return "bvh", transport, host, port, options, None


def _osc_stream(url: str, options: dict[str, str]) -> tuple[Preset, dict]:
    """The OSC preset ``?preset=`` names (default: the rehearse scheme) and the stream it describes
    (``?scale=`` overriding its units)."""
    try:
        preset = load_preset(options.get("preset", "rehearse"), MOCAP_PRESETS)
    except PresetError as exc:
        raise RehearseError(f"--source {url}: {exc}") from None
    stream = preset.describe()
    if "scale" in options:
        try:
            stream["scale"] = float(options["scale"])
        except ValueError:
            raise RehearseError(f"--source {url}: scale={options['scale']}: expected a number") from None
    return preset, stream


def bvh_reference() -> str:
    """The reference BVH named in config/mocap/bvh/axis_neuron.toml ('' when none)."""
    path = MOCAP_PRESETS / "bvh" / "axis_neuron.toml"
    text = read_text(path, 1 << 20, RehearseError, "a stream preset")  # errors name the file, line and field
    ref = str(parse_toml(text, str(path), RehearseError).get("reference", ""))
    if ref and not Path(ref).is_absolute():
        ref = str(path.parent / ref)
    return ref


def open_receiver(source: MocapSource, skeleton: Skeleton, frame_time: float, max_connections: int,
                  idle_timeout_s: float) -> MocapReceiver | ChannelStream:
    """The receive side of ``source``: an OSC receiver (over TCP: at most ``max_connections`` senders, each
    closed after ``idle_timeout_s`` seconds of silence), or a BVH broadcast client (connecting to host:port;
    the binary UDP variant listens)."""
    host, port = source.host, source.port
    if source.kind == "bvh":
        if source.transport == "udp":  # the binary variant: we listen
            try:
                binary = BvhBinaryReceiver(skeleton.channel_count, host, port, frame_time)
            except OSError as exc:
                raise RehearseError(f"--source {source.url}: cannot listen on {host}:{port}: {listen_error_line(exc)}") from None
            return ChannelStream(binary, skeleton, frame_time)
        return ChannelStream(BvhBroadcastReceiver(skeleton.channel_count, host, port, frame_time), skeleton,
                             frame_time)
    try:
        return MocapReceiver(skeleton.names, host, port, preset=source.preset, frame_time=frame_time,
                             transport=source.transport, max_connections=max_connections,
                             idle_timeout_s=idle_timeout_s)
    except PresetError as exc:  # the preset's joints are not the rig's
        raise RehearseError(f"--source {source.url}: {exc}") from None
    except OSError as exc:
        raise RehearseError(f"--source {source.url}: cannot listen on {host}:{port}: {listen_error_line(exc)}") from None



def simulator(source: MocapSource, rx: MocapReceiver | ChannelStream, latency_s: float, jitter_s: float,
              drop: float) -> SimStudio | SimBvhServer:
    """The simulated studio streaming a ``sim://`` source's clip to ``rx`` (or serving it as a BVH broadcast),
    with ``latency_s`` network delay, ``jitter_s`` extra random delay and a ``drop`` chance per frame."""
    clip = source.clip
    if clip is None:
        raise RehearseError(f"--source {source.url}: only sim:// sources are simulated")
    settings = SimSettings(latency_s, jitter_s, drop, preset=source.preset,
                           transport=source.transport if source.kind == "osc" else "tcp")
    if isinstance(rx, ChannelStream):
        if source.transport == "udp":
            return SimBvhServer(clip.values, clip.frame_time, settings=settings, binary_to=("127.0.0.1", rx.source.port))
        server = SimBvhServer(clip.values, clip.frame_time, settings=settings)
        rx.source.addr = ("127.0.0.1", server.port)
        return server
    names, pos, quats = clip_stream(clip, source.preset)  # quats None: a positions-only preset
    return SimStudio(names, pos, quats, clip.frame_time, "127.0.0.1", rx.port, settings)
