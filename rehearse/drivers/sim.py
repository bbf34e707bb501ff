"""Simulated twins of the stage devices, so a show runs on a laptop with nothing plugged in.

Each section is one device family; add new sections below the existing ones.
A twin speaks the same wire format as the real device (where it has one) and
keeps a trace of what it received, with monotonic timestamps in seconds.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Iterable
from dataclasses import dataclass
from typing import Self

import serial

from . import DecodeError, Health, Port
from . import enttec as e
from .floor import encode_clear, encode_target, parse_command
from .midi import encode_msc
from .osc.codec import encode_message

# ===================================================================================
# DMX: an in-memory universe, and an Enttec USB Pro widget on the far end of a serial port
# ===================================================================================


@dataclass
class DmxTraceEntry:
    """One change of a universe: monotonic time (s) and the full 512-slot frame."""

    t: float
    frame: bytes

class _Simulated(Port):
    """An in-process stand-in for a device: ``start`` marks it ok ("simulated"), ``close`` marks it off."""

    health: Health

    def start(self) -> Self:
        self.health.set("ok", "simulated")
        return self

    def close(self) -> None:
        self.health.set("off", "closed")

class SimDmxUniverse(_Simulated):
    """A universe that records every change (not every refresh) of its 512 slots.

    Has the same ``set_channels``/``channels``/``start``/``close``/``health``
    surface as the real senders, so the cue player cannot tell it apart.
    """

    def __init__(self, name: str = "sim-dmx", channels: int = 512, clock=time.monotonic) -> None:
        self.health = Health(name)
        self._values = bytearray(channels)
        self._lock = threading.Lock()
        self._clock = clock
        self.trace: list[DmxTraceEntry] = []

    def set_channels(self, values: Iterable[int] | bytes, first: int = 1) -> None:
        data = bytes(values)
        with self._lock:
            before = bytes(self._values)
            self._values[first - 1 : first - 1 + len(data)] = data
            if bytes(self._values) != before:
                self.trace.append(DmxTraceEntry(self._clock(), bytes(self._values)))
            self.health.sent += 1

    def channels(self) -> bytes:
        with self._lock:
            return bytes(self._values)

class _SerialTwin(Port):
    """A simulated device on the far end of a serial port (a socat pty): a thread runs ``_run``."""

    thread_name = "sim-serial"

    def __init__(self, port: str) -> None:
        self.port = port
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._serial: serial.Serial | None = None

    def start(self):
        self._serial = serial.Serial(self.port, 115200, timeout=0.05)
        self._thread = threading.Thread(target=self._run, name=self.thread_name, daemon=True)
        self._thread.start()
        return self

    def _run(self) -> None:
        raise NotImplementedError  # each device answers in its own protocol

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(2.0)
        if self._serial is not None:
            self._serial.close()

class SimEnttecWidget(_SerialTwin):
    """The widget side of an Enttec DMX USB Pro on a serial port (e.g. one end of a socat pty pair).

    Answers the host's probes the way a Pro does (label 10 serial, 3 parameters,
    77/78 manufacturer and device name from the OLA extensions) and records
    every label-6 frame it receives as ``(t, start_code, slots)``.  OLA accepts
    it as an "Enttec Usb Pro Device".
    """

    thread_name = "sim-enttec"

    def __init__(self, port: str, serial_number: str = "12345678", firmware: tuple[int, int] = (1, 44)) -> None:
        super().__init__(port)
        self.serial_number = serial_number
        self.firmware = firmware
        self.frames: list[tuple[float, int, bytes]] = []
        self.other: list[tuple[int, bytes]] = []
        self._cond = threading.Condition()

    def wait_frames(self, n: int, timeout_s: float = 5.0) -> bool:
        """Block until at least ``n`` DMX frames have arrived."""
        with self._cond:
            return self._cond.wait_for(lambda: len(self.frames) >= n, timeout_s)

    def _reply(self, frame) -> bytes | None:
        if frame.label == e.LABEL_GET_SERIAL:
            return e.encode_serial_reply(self.serial_number)
        if frame.label == e.LABEL_GET_PARAMS:
            return e.encode_frame(e.LABEL_GET_PARAMS, bytes((self.firmware[1], self.firmware[0], 9, 1, 40)))
        if frame.label == e.LABEL_MANUFACTURER:
            return e.encode_frame(e.LABEL_MANUFACTURER, bytes((0x6B, 0x45)) + b"Enttec")  # ESTA id 0x456B
        if frame.label == e.LABEL_DEVICE_NAME:
            return e.encode_frame(e.LABEL_DEVICE_NAME, bytes((0x00, 0x00)) + b"Usb Pro")
        return None

    def _run(self) -> None:
        ser = self._serial
        assert ser is not None  # start() opens the port before it starts this thread
        dec = e.FrameDecoder()
        while not self._stop.is_set():
            try:
                chunk = ser.read(1024)
            except Exception:  # noqa: BLE001 - the host side went away; the twin just stops
                return
            for f in dec.feed(chunk):
                if f.label == e.LABEL_SEND_DMX and f.data:
                    with self._cond:
                        self.frames.append((time.monotonic(), f.data[0], f.data[1:]))
                        self._cond.notify_all()
                    continue
                self.other.append((f.label, f.data))
                reply = self._reply(f)
                if reply is not None:
                    ser.write(reply)

# ===================================================================================
# Show control: MSC and OSC sinks that keep what they were sent
# ===================================================================================

class SimMscOut(_Simulated):
    """Stands in for :class:`drivers.midi.MscOut`: encodes like it and keeps ``(t, bytes)``."""

    def __init__(self, name: str = "sim-msc", clock=time.monotonic) -> None:
        self.health = Health(name)
        self.sent: list[tuple[float, bytes]] = []
        self._clock = clock

    def send(self, msg) -> bytes:
        raw = encode_msc(msg)
        self.sent.append((self._clock(), raw))
        self.health.sent += 1
        return raw

class SimOscOut(_Simulated):
    """Stands in for :class:`drivers.osc.transport.OscOut`: keeps ``(t, address, args, bytes)``."""

    def __init__(self, name: str = "sim-osc", clock=time.monotonic) -> None:
        self.health = Health(name)
        self.sent: list[tuple[float, str, list, bytes]] = []
        self._clock = clock

    def send(self, address: str, args=()) -> bytes:
        pkt = encode_message(address, list(args))
        self.sent.append((self._clock(), address, list(args), pkt))
        self.health.sent += 1
        return pkt

# ===================================================================================
# Floor targets: the LED spike-mark board (in memory, or answering on a serial port)
# ===================================================================================

class SimSpikeBoard:
    """The spike-mark device's logic: answers each protocol line and keeps the lit marks.

    ``marks`` maps dancer -> (x_mm, y_mm, rrggbb); ``floor_mm`` bounds the
    floor (a mark outside is refused with ``ERR off floor``).
    """

    def __init__(self, floor_mm: tuple[int, int, int, int] = (-10000, 0, 10000, 12000)) -> None:
        self.floor_mm = floor_mm
        self.marks: dict[str, tuple[int, int, str]] = {}
        self.lines: list[bytes] = []

    def handle(self, line: bytes) -> bytes:
        self.lines.append(line)
        try:
            cmd = parse_command(line)
        except DecodeError as exc:
            return f"ERR {exc}\n".encode()
        if cmd.op == "T":
            x0, y0, x1, y1 = self.floor_mm
            if not (x0 <= cmd.x_mm <= x1 and y0 <= cmd.y_mm <= y1):
                return b"ERR off floor\n"
            self.marks[cmd.dancer] = (cmd.x_mm, cmd.y_mm, cmd.rgb)
        elif cmd.op == "C":
            if cmd.dancer == "*":
                self.marks.clear()
            else:
                self.marks.pop(cmd.dancer, None)
        return b"OK\n"

class SimSpikeMarks(_Simulated):
    """Stands in for :class:`drivers.floor.SpikeMarks` in-process (same ``show``/``clear``/``health``)."""

    def __init__(self, name: str = "sim-spikes", clock=time.monotonic) -> None:
        self.health = Health(name)
        self.board = SimSpikeBoard()
        self.trace: list[tuple[float, bytes, bytes]] = []
        self._clock = clock

    def send_lines(self, lines: list[bytes]) -> bool:
        ok = True
        for line in lines:
            reply = self.board.handle(line)
            self.trace.append((self._clock(), line, reply))
            ok = ok and reply.startswith(b"OK")
            self.health.sent += 1
        return ok

    def show(self, targets: dict[str, tuple[float, float]], colours: dict[str, str]) -> bool:
        return self.send_lines([encode_target(d, x, y, colours.get(d, "#ffffff")) for d, (x, y) in targets.items()])

    def clear(self) -> bool:
        return self.send_lines([encode_clear("*")])

class SimSpikeDevice(_SerialTwin):
    """The spike-mark board answering on a serial port (the far end of a socat pty pair)."""

    thread_name = "sim-spikes"

    def __init__(self, port: str) -> None:
        super().__init__(port)
        self.board = SimSpikeBoard()

    def _run(self) -> None:
        ser = self._serial
        assert ser is not None  # start() opens the port before it starts this thread
        buf = b""
        while not self._stop.is_set():
            try:
                buf += ser.read(256)
            except Exception:  # noqa: BLE001 - the host side went away
                return
            while b"\n" in buf:
                line, buf = buf.split(b"\n", 1)
                ser.write(self.board.handle(line))

# ===================================================================================
# (further device families follow as sections below)
# ===================================================================================
