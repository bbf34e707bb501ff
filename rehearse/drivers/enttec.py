"""DMX512 through an Enttec DMX USB Pro (and compatibles) over a serial port.

Core (pure): :func:`encode_frame`, :func:`encode_dmx`, :func:`encode_set_params`,
:func:`encode_get_params`, :func:`encode_get_serial`, and :class:`FrameDecoder`
for the widget's replies.  Transport: :class:`EnttecPro`, a pyserial port with a
refresh thread that keeps repeating the last look and reopens the port when it
comes back.

Framing, from the *DMX USB Pro Widget API Specification 1.44* ("Application
Message Format"): ``7E label len_lsb len_msb data... E7`` with 0 ≤ len ≤ 600.
Label 6 ("Output Only Send DMX Packet Request") carries the DMX start code and
24–512 slots; label 3/4 get/set the widget parameters (break and
mark-after-break in units of 10.67 µs, output rate in packets/s, 0 = fastest);
label 10 asks for the serial number (4 bytes, BCD, least significant first).
"""

from __future__ import annotations

import threading
import time
from collections.abc import Iterable, Sequence
from dataclasses import dataclass

import serial

from . import DecodeError, DriverError, Health, Port, RefreshLoop

SOM = 0x7E  # start of message
EOM = 0xE7  # end of message
MAX_DATA = 600

LABEL_GET_PARAMS = 3
LABEL_SET_PARAMS = 4
LABEL_RECEIVED_DMX = 5
LABEL_SEND_DMX = 6
LABEL_GET_SERIAL = 10
LABEL_MANUFACTURER = 77  # OLA / opendmx.net "USB Protocol Extensions"
LABEL_DEVICE_NAME = 78

MIN_SLOTS = 24  # the widget wants at least 24 slots in a label-6 packet (API 1.44, label 6)
MAX_SLOTS = 512
MAX_RATE_HZ = 44.0  # DMX512 with 512 slots cannot run faster than ~44 frames/s


class EnttecError(DriverError):
    """A bad Enttec frame, parameter or port."""


# -- core: encoders -----------------------------------------------------------------


def encode_frame(label: int, data: bytes = b"") -> bytes:
    """One widget message: ``7E label len_lsb len_msb data E7``."""
    if not 0 <= label <= 255:
        raise EnttecError(f"label {label} is not a byte")
    if len(data) > MAX_DATA:
        raise EnttecError(f"{len(data)} data bytes; a widget message holds at most {MAX_DATA}")
    n = len(data)
    return bytes((SOM, label, n & 0xFF, n >> 8)) + bytes(data) + bytes((EOM,))


def dmx_payload(values: Sequence[int] | bytes, start_code: int = 0) -> bytes:
    """Label-6 data: start code then the slots, padded with zeros to the 24-slot minimum."""
    slots = bytes(values)  # raises ValueError for values outside 0..255
    if len(slots) > MAX_SLOTS:
        raise EnttecError(f"{len(slots)} DMX slots; a universe has at most {MAX_SLOTS}")
    if not 0 <= start_code <= 255:
        raise EnttecError(f"start code {start_code} is not a byte")
    if len(slots) < MIN_SLOTS:
        slots = slots + bytes(MIN_SLOTS - len(slots))
    return bytes((start_code,)) + slots


def encode_dmx(values: Sequence[int] | bytes, start_code: int = 0) -> bytes:
    """A full label-6 "Output Only Send DMX" message for channel values 1..n (each 0–255)."""
    return encode_frame(LABEL_SEND_DMX, dmx_payload(values, start_code))


def encode_get_params(user_size: int = 0) -> bytes:
    """Label 3 request: 2 bytes, the size of user configuration data wanted back (LSB first)."""
    if not 0 <= user_size <= 508:
        raise EnttecError(f"user configuration size {user_size} is out of 0..508")
    return encode_frame(LABEL_GET_PARAMS, bytes((user_size & 0xFF, user_size >> 8)))


def encode_set_params(break_us: float = 96.0, mab_us: float = 10.67, rate_hz: int = 40, user: bytes = b"") -> bytes:
    """Label 4: user size (LSB, MSB), break and MAB in 10.67 µs units (9–127, 1–127), rate 0–40 packets/s."""
    brk = round(break_us / 10.67)
    mab = round(mab_us / 10.67)
    if not 9 <= brk <= 127:
        raise EnttecError(f"break {break_us} µs is outside 96–1355 µs (9–127 × 10.67 µs)")
    if not 1 <= mab <= 127:
        raise EnttecError(f"mark after break {mab_us} µs is outside 10.67–1355 µs")
    if not 0 <= rate_hz <= 40:
        raise EnttecError(f"output rate {rate_hz} packets/s is outside 0–40 (0 = as fast as possible)")
    n = len(user)
    return encode_frame(LABEL_SET_PARAMS, bytes((n & 0xFF, n >> 8, brk, mab, rate_hz)) + bytes(user))


def encode_get_serial() -> bytes:
    """Label 10 request (no data)."""
    return encode_frame(LABEL_GET_SERIAL)


# -- core: decoders -----------------------------------------------------------------


@dataclass(frozen=True)
class Frame:
    """One decoded widget message."""

    label: int
    data: bytes


@dataclass(frozen=True)
class WidgetParams:
    """A label-3 reply: firmware version, break and MAB (µs), output rate (packets/s)."""

    firmware: tuple[int, int]
    break_us: float
    mab_us: float
    rate_hz: int
    user: bytes = b""


def decode_frame(buf: bytes) -> Frame:
    """Decode exactly one message; :class:`DecodeError` says what is wrong."""
    if len(buf) < 5:
        raise DecodeError(f"enttec: {len(buf)} bytes is shorter than an empty message (5)")
    if buf[0] != SOM:
        raise DecodeError(f"enttec: first byte 0x{buf[0]:02X} is not the start delimiter 0x7E")
    n = buf[2] | (buf[3] << 8)
    if n > MAX_DATA:
        raise DecodeError(f"enttec: data length {n} exceeds {MAX_DATA}")
    if len(buf) != n + 5:
        raise DecodeError(f"enttec: data length says {n} bytes but the message holds {len(buf) - 5}")
    if buf[-1] != EOM:
        raise DecodeError(f"enttec: last byte 0x{buf[-1]:02X} is not the end delimiter 0xE7")
    return Frame(buf[1], bytes(buf[4:-1]))


def decode_dmx(frame: Frame) -> tuple[int, bytes]:
    """(start code, slots) of a label-6 message; short ones are accepted (OLA sends them)."""
    if frame.label != LABEL_SEND_DMX:
        raise DecodeError(f"enttec: label {frame.label} is not 6 (send DMX)")
    if not frame.data:
        raise DecodeError("enttec: a send-DMX message needs at least the start code")
    if len(frame.data) > MAX_SLOTS + 1:
        raise DecodeError(f"enttec: {len(frame.data) - 1} slots exceed {MAX_SLOTS}")
    return frame.data[0], frame.data[1:]


def decode_params(frame: Frame) -> WidgetParams:
    """A label-3 reply: fw LSB, fw MSB, break, MAB, rate, then user data."""
    if frame.label != LABEL_GET_PARAMS or len(frame.data) < 5:
        raise DecodeError("enttec: not a get-parameters reply (label 3 with ≥ 5 bytes)")
    d = frame.data
    return WidgetParams((d[1], d[0]), d[2] * 10.67, d[3] * 10.67, d[4], bytes(d[5:]))


def decode_serial(frame: Frame) -> str:
    """A label-10 reply as the printed serial number (4 BCD bytes, least significant first)."""
    if frame.label != LABEL_GET_SERIAL or len(frame.data) != 4:
        raise DecodeError("enttec: not a serial-number reply (label 10 with 4 bytes)")
    return "".join(f"{b:02X}" for b in reversed(frame.data))


def encode_serial_reply(serial: str) -> bytes:
    """What a widget answers to label 10 (used by the simulated widget)."""
    if len(serial) != 8 or not serial.isdigit():
        raise EnttecError(f"serial {serial!r} must be 8 decimal digits")
    return encode_frame(LABEL_GET_SERIAL, bytes.fromhex(serial)[::-1])


class FrameDecoder:
    """Incremental decoder for a byte stream: resynchronises on the next 0x7E after garbage.

    ``feed`` returns the complete frames so far; ``dropped`` counts bytes skipped.
    """

    def __init__(self) -> None:
        self._buf = bytearray()
        self.dropped = 0

    def feed(self, chunk: bytes) -> list[Frame]:
        self._buf += chunk
        out: list[Frame] = []
        buf = self._buf
        while True:
            start = buf.find(SOM)
            if start < 0:
                self.dropped += len(buf)
                buf.clear()
                break
            if start:
                self.dropped += start
                del buf[:start]
            if len(buf) < 4:
                break
            n = buf[2] | (buf[3] << 8)
            if n > MAX_DATA:  # not a real start: skip this 0x7E
                self.dropped += 1
                del buf[:1]
                continue
            if len(buf) < n + 5:
                break
            if buf[n + 4] != EOM:
                self.dropped += 1
                del buf[:1]
                continue
            out.append(Frame(buf[1], bytes(buf[4 : n + 4])))
            del buf[: n + 5]
        return out


# -- transport ---------------------------------------------------------------------


class EnttecPro(Port):
    """An Enttec DMX USB Pro on a serial port, refreshed by its own thread.

    ``set_channels`` only changes the buffer; the refresh thread writes it at
    ``rate_hz`` (≤ 44) whether or not the cue engine is alive (hold last look).
    When a write fails the port is closed and reopened every ``retry_s``; the
    first frame after a reconnect is the current (last) look.
    """

    def __init__(
        self,
        port: str,
        *,
        channels: int = 512,
        rate_hz: float = 40.0,
        baudrate: int = 115200,
        retry_s: float = 0.1,
        write_timeout_s: float = 0.5,
        name: str = "enttec",
        on_event=None,
    ) -> None:
        if not MIN_SLOTS <= channels <= MAX_SLOTS:
            raise EnttecError(f"{name}: {channels} channels is outside {MIN_SLOTS}–{MAX_SLOTS}")
        if not 0 < rate_hz <= MAX_RATE_HZ:
            raise EnttecError(f"{name}: refresh {rate_hz} Hz is outside 0–{MAX_RATE_HZ:g} Hz")
        self.port = port
        self.baudrate = baudrate
        self.retry_s = retry_s
        self.write_timeout_s = write_timeout_s
        self.health = Health(name)
        self._values = bytearray(channels)
        self._lock = threading.Lock()
        self._serial: serial.Serial | None = None
        self._next_try = 0.0
        self._on_event = on_event or (lambda kind, detail: None)
        self._loop = RefreshLoop(rate_hz, self._tick, name=f"{name}-refresh", realtime_priority=10)
        self.frames_sent = 0
        self.last_frame_at = 0.0

    # the cue engine's side
    def set_channels(self, values: Iterable[int] | bytes, first: int = 1) -> None:
        """Set channels ``first``.. (1-based) to ``values`` (0–255)."""
        data = bytes(values)
        with self._lock:
            if first < 1 or first - 1 + len(data) > len(self._values):
                raise EnttecError(f"{self.health.name}: channels {first}..{first + len(data) - 1} are out of range")
            self._values[first - 1 : first - 1 + len(data)] = data
        self._loop.poke()

    def channels(self) -> bytes:
        """The current look (what the next refresh will send)."""
        with self._lock:
            return bytes(self._values)

    def start(self) -> EnttecPro:
        self._try_open()
        self._loop.start()
        return self

    def close(self) -> None:
        """Send the current look once more, stop refreshing and close the port (the widget keeps the last look)."""
        self._loop.stop()
        if self._serial is not None:
            self._tick()
        self._drop("closed", state="off")


    @property
    def connected(self) -> bool:
        return self._serial is not None

    # the refresh thread's side
    def _try_open(self) -> bool:
        now = time.monotonic()
        if now < self._next_try:
            return False
        self._next_try = now + self.retry_s
        try:
            self._serial = serial.Serial(
                self.port, self.baudrate, timeout=0.1, write_timeout=self.write_timeout_s, exclusive=False
            )
        except (OSError, ValueError, serial.SerialException) as exc:
            self._serial = None
            self.health.set("down", f"{self.port}: {exc.__class__.__name__}: {exc}")
            return False
        was_down = self.health.state == "down"
        self.health.set("ok", self.port)
        if was_down:
            self.health.reconnects += 1
            self._on_event("reconnected", self.port)
        return True

    def _drop(self, why: str, state: str = "down") -> None:
        s, self._serial = self._serial, None
        if s is not None:
            try:
                s.close()
            except Exception:  # noqa: BLE001 - closing a vanished port may fail in many ways
                pass
        if state == "down" and self.health.state != "down":
            self._on_event("lost", why)
        self.health.set(state, why)

    def _open_serial(self) -> serial.Serial | None:
        """The open port, opened now if it is closed and a retry is due; None while it cannot be."""
        if self._serial is None:
            self._try_open()
        return self._serial

    def _tick(self) -> None:
        ser = self._open_serial()
        if ser is None:
            return
        frame = encode_dmx(self.channels())
        try:
            ser.write(frame)
        except Exception as exc:  # noqa: BLE001 - SerialException, OSError(EIO), timeouts: all mean "gone"
            self.health.errors += 1
            self._drop(f"{self.port}: {exc.__class__.__name__}: {exc}")
            return
        self.frames_sent += 1
        self.health.sent += 1
        self.last_frame_at = time.monotonic()

    def query(self, request: bytes, label: int, timeout_s: float = 1.0) -> Frame:
        """Send a request and wait for the reply with ``label`` (only while the refresh thread is stopped)."""
        if self._loop.running:
            raise EnttecError(f"{self.health.name}: stop refreshing before querying the widget")
        ser = self._open_serial()
        if ser is None:
            raise EnttecError(f"{self.health.name}: {self.health.detail}")
        dec = FrameDecoder()
        ser.write(request)
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            for f in dec.feed(ser.read(64)):
                if f.label == label:
                    return f
        raise EnttecError(f"{self.health.name}: no reply with label {label} within {timeout_s} s")
