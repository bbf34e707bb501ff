"""Mocap frames off the network: :class:`MocapReceiver`, an OSC receiver (UDP or TCP) feeding a frame assembler."""

from __future__ import annotations

from collections.abc import Callable, Sequence

from .mocap import FrameAssembler, MocapFrame, MocapStats
from .presets import Preset, PresetAssembler
from .transport import OscReceiver


class MocapReceiver(OscReceiver):
    """Receives mocap over OSC on a UDP port (or TCP with ``transport="tcp"``); call :meth:`poll` often.

    ``preset`` (a :class:`~drivers.osc.presets.Preset`; None = the rehearse scheme) says how the
    sender lays out its frames; ``frame_time`` (s) numbers the frames of
    presets that carry no frame number, and sizes the window a sender's frame
    numbers must fall in (see :class:`drivers.osc.mocap._InOrder`).  The sockets, the
    TCP bounds (``max_connections``, ``idle_timeout_s``, ``on_refused``) and the
    receive buffer are :class:`~drivers.osc.transport.OscReceiver`'s.
    Packets lost to socket errors or broken framing count as junk.
    """

    def __init__(self, joints: Sequence[str], host: str = "127.0.0.1", port: int = 0,
                 rcvbuf: int = 8 << 20, preset: Preset | None = None, frame_time: float = 1 / 120,
                 transport: str = "udp", max_connections: int = 16, idle_timeout_s: float = 10.0,
                 on_refused: Callable[[str], None] | None = None) -> None:
        if preset is None or preset.frames == "rehearse":
            self.assembler: FrameAssembler | PresetAssembler = FrameAssembler(joints, frame_time)
        else:
            self.assembler = PresetAssembler(preset, joints, frame_time)
        super().__init__(host, port, rcvbuf, transport, max_connections, idle_timeout_s, on_refused, what="mocap")

    @property
    def stats(self) -> MocapStats:
        return self.assembler.stats

    def bad_packets(self, n: int) -> None:
        super().bad_packets(n)
        self.assembler.stats.junk += n

    def poll(self, timeout: float = 0.05, max_datagrams: int = 100_000) -> list[MocapFrame]:
        """Frames completed by the datagrams waiting now (waits up to ``timeout`` seconds for the first)."""
        out: list[MocapFrame] = []
        self.receive(self.assembler.feed, out, timeout, max_datagrams)
        return out


__all__ = ["MocapReceiver"]
