"""Floor-position targets: moving heads aimed at stage points, and a serial LED spike-mark device.

Stage coordinates (metres): origin centre stage on the front edge, x to stage
left, y upstage, z up.  Angles in degrees.

(a) Moving heads.  :class:`MovingHead` describes a fixture: DMX address, 8- or
16-bit pan and tilt, their ranges, where it hangs and which way its pan zero
points (``yaw_deg``, from +x towards +y).  Tilt 0 is the beam along the
fixture's axis (straight down when hung, straight up on the floor); pan and
tilt 0 sit at the middle of their DMX ranges.  :meth:`MovingHead.aim` turns a
point into (pan, tilt), picking, of the two equivalent solutions, the one with
the smaller pan inside the range; :meth:`MovingHead.dmx` turns that into
channel values, with a colour per dancer.

(b) Spike marks: one LED mark per dancer on the floor, driven over a serial
line at 115200 8N1 with ASCII lines ending in ``\\n``:

    ``T <dancer> <x_mm> <y_mm> <rrggbb>``  show the dancer's mark at (x, y) in that colour
    ``C <dancer>`` / ``C *``              clear one mark / all marks
    ``P``                                 ping

Each line is answered by ``OK`` or ``ERR <reason>``.  Dancer ids are 1–16 of
``A-Z a-z 0-9 _ -``; coordinates are integers in ±99999 mm.
"""

from __future__ import annotations

import math
import re
import threading
import time
from dataclasses import dataclass

import numpy as np
import serial

from . import DecodeError, DriverError, Health, Port


class FloorError(DriverError):
    """A target that cannot be reached, a bad profile, or a spike-mark protocol error."""


# -- (a) moving heads -------------------------------------------------------------


@dataclass(frozen=True)
class MovingHead:
    """A moving-head fixture profile (see the module docstring for the conventions)."""

    name: str
    address: int
    position: tuple[float, float, float] = (0.0, 4.0, 6.0)
    yaw_deg: float = 0.0
    hanging: bool = True
    pan_range_deg: float = 540.0
    tilt_range_deg: float = 270.0
    bits: int = 16
    pan_offset: int = 0  # channel offsets from the address
    tilt_offset: int = 2
    dimmer_offset: int | None = 4
    rgb_offset: int | None = 5

    def __post_init__(self) -> None:
        if self.bits not in (8, 16):
            raise FloorError(f"{self.name}: pan/tilt resolution must be 8 or 16 bits, not {self.bits}")
        if not (0 < self.pan_range_deg <= 720 and 0 < self.tilt_range_deg <= 360):
            raise FloorError(f"{self.name}: pan range 0–720°, tilt range 0–360°")
        offsets = [self.pan_offset, self.tilt_offset, self.dimmer_offset, self.rgb_offset]
        last = max(o + (2 if o in (self.rgb_offset,) else 0) for o in offsets if o is not None) + 1
        if not 1 <= self.address <= 513 - last:
            raise FloorError(f"{self.name}: address {self.address} does not fit its {last} channels in a universe")

    def aim(self, x: float, y: float, z: float = 0.0) -> tuple[float, float]:
        """(pan, tilt) in degrees that point the beam at (x, y, z): of the equivalent solutions inside the
        ranges, the smallest pan (:meth:`aim_points` for many points, or the one reached soonest)."""
        px, py, pz = self.position
        if abs(x - px) < 1e-12 and abs(y - py) < 1e-12 and abs(z - pz) < 1e-12:
            raise FloorError(f"{self.name}: the target is the fixture itself")
        pts = np.array([[x, y, z]], dtype=float)
        pan, tilt = self.aim_points(pts)[0]
        if np.isnan(pan):
            raw_p, raw_t, _ = (float(a[0]) for a in self._pan_tilt(pts))
            raise FloorError(f"{self.name}: ({x:.2f}, {y:.2f}) needs pan {raw_p:.1f}°, tilt {raw_t:.1f}°: "
                             "outside its range")
        return float(pan), float(tilt)

    def _frame(self) -> tuple[np.ndarray, float, float]:
        yaw = math.radians(self.yaw_deg)
        return np.asarray(self.position, dtype=float), math.cos(yaw), math.sin(yaw)

    def _pan_tilt(self, pts: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Pan and tilt (degrees) straight at ``pts`` (N, 3) m, before the ranges, and the horizontal distance."""
        pos, c, s = self._frame()
        d = pts - pos
        fx, fy = c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1]  # into the fixture's horizontal frame
        axial = -d[:, 2] if self.hanging else d[:, 2]  # along the fixture's axis
        horiz = np.hypot(fx, fy)
        pan = np.degrees(np.arctan2(fy, fx))
        return (-pan if self.hanging else pan), np.degrees(np.arctan2(horiz, axial)), horiz  # hung: mirrored

    def aim_points(self, points: np.ndarray, prev: np.ndarray | None = None,
                   speeds_deg_s: tuple[float, float] = (180.0, 120.0)) -> np.ndarray:
        """(pan, tilt) degrees (N, 2) that point the beam at ``points`` (N, 2) m on the floor or (N, 3) m.

        Of the equivalent solutions inside the ranges, the one reached soonest from ``prev`` (N, 2) or
        (2,) degrees at ``speeds_deg_s`` (pan, tilt); without ``prev``, the smallest pan.  A point the
        head cannot reach gives NaN.
        """
        pts = np.atleast_2d(np.asarray(points, dtype=float))
        if pts.shape[1] == 2:
            pts = np.concatenate([pts, np.zeros((len(pts), 1))], axis=1)
        pan, tilt, horiz = self._pan_tilt(pts)
        p_prev = None if prev is None else np.broadcast_to(np.asarray(prev, dtype=float), (len(pts), 2))
        if p_prev is None:
            pan = np.where(horiz > 1e-12, pan, 0.0)
        else:  # straight below (or above) the head: any pan will do, so keep the one it has
            pan = np.where(tilt < 0.2, p_prev[:, 0], pan)
        cand_p = np.stack([pan, pan - 180, pan + 180, pan - 360, pan + 360], axis=1)
        cand_t = np.stack([tilt, -tilt, -tilt, tilt, tilt], axis=1)
        ok = (np.abs(cand_p) <= self.pan_range_deg / 2 + 1e-9) & (np.abs(cand_t) <= self.tilt_range_deg / 2 + 1e-9)
        if p_prev is None:
            cost = np.abs(cand_p)
        else:
            cost = np.maximum(np.abs(cand_p - p_prev[:, :1]) / speeds_deg_s[0],
                              np.abs(cand_t - p_prev[:, 1:]) / speeds_deg_s[1])
        k = np.argmin(np.where(ok, cost, np.inf), axis=1)
        rows = np.arange(len(pts))
        out = np.stack([cand_p[rows, k], cand_t[rows, k]], axis=1)
        out[~ok.any(axis=1)] = np.nan
        return out

    def floor_point(self, pan: float, tilt: float, z: float = 0.0) -> tuple[float, float]:
        """Where (pan, tilt) meets the plane at height ``z`` (the inverse of :meth:`aim`)."""
        x, y = self.floor_points(np.array([[pan, tilt]], dtype=float), z)[0]
        if np.isnan(x):
            raise FloorError(f"{self.name}: pan {pan}°, tilt {tilt}° never meets the floor")
        return float(x), float(y)

    def floor_points(self, pan_tilt: np.ndarray, z: float = 0.0) -> np.ndarray:
        """Where beams at ``pan_tilt`` (N, 2) degrees meet the plane at height ``z`` m: (N, 2) m (NaN: never)."""
        pt = np.atleast_2d(np.asarray(pan_tilt, dtype=float))
        pos, c, s = self._frame()
        p = np.radians(-pt[:, 0] if self.hanging else pt[:, 0])
        t = np.radians(pt[:, 1])
        fx, fy = np.sin(t) * np.cos(p), np.sin(t) * np.sin(p)
        dx, dy = c * fx - s * fy, s * fx + c * fy
        dz = -np.cos(t) if self.hanging else np.cos(t)
        with np.errstate(divide="ignore", invalid="ignore"):
            k = (z - pos[2]) / dz
        k = np.where((np.abs(dz) > 1e-12) & (k > 0), k, np.nan)
        return np.stack([pos[0] + k * dx, pos[1] + k * dy], axis=1)

    def _scale(self, angle: float, rng: float) -> int:
        full = (1 << self.bits) - 1
        return max(0, min(full, round((angle / rng + 0.5) * full)))

    def dmx(self, pan: float, tilt: float, intensity: float = 1.0, colour: str | None = None) -> dict[int, int]:
        """Channel -> value for an aim, an intensity (0–1) and a colour ``#rrggbb``."""
        out: dict[int, int] = {}
        for off, val in ((self.pan_offset, self._scale(pan, self.pan_range_deg)),
                         (self.tilt_offset, self._scale(tilt, self.tilt_range_deg))):  # fmt: skip
            if self.bits == 16:
                out[self.address + off], out[self.address + off + 1] = val >> 8, val & 0xFF
            else:
                out[self.address + off] = val
        if self.dimmer_offset is not None:
            out[self.address + self.dimmer_offset] = max(0, min(255, round(intensity * 255)))
        if self.rgb_offset is not None and colour:
            for k in range(3):
                out[self.address + self.rgb_offset + k] = int(colour[1 + 2 * k : 3 + 2 * k], 16)
        return out

    def dmx_to_angles(self, values: dict[int, int]) -> tuple[float, float]:
        """(pan, tilt) from channel values (for checking a frame)."""
        full = (1 << self.bits) - 1

        def read(off: int) -> int:
            if self.bits == 16:
                return values[self.address + off] << 8 | values[self.address + off + 1]
            return values[self.address + off]

        return ((read(self.pan_offset) / full - 0.5) * self.pan_range_deg,
                (read(self.tilt_offset) / full - 0.5) * self.tilt_range_deg)  # fmt: skip


# -- (b) spike marks ------------------------------------------------------------------

_ID = re.compile(r"^[A-Za-z0-9_-]{1,16}$")
_RGB = re.compile(r"^[0-9a-fA-F]{6}$")
MAX_MM = 99999


@dataclass(frozen=True)
class SpikeCommand:
    """One spike-mark line: ``op`` T (target), C (clear) or P (ping)."""

    op: str
    dancer: str = ""
    x_mm: int = 0
    y_mm: int = 0
    rgb: str = "ffffff"


def encode_target(dancer: str, x_m: float, y_m: float, colour: str = "#ffffff") -> bytes:
    """``T <dancer> <x_mm> <y_mm> <rrggbb>\\n`` for a target in metres."""
    if not _ID.match(dancer):
        raise FloorError(f"spike marks: dancer id {dancer!r} must be 1–16 of A-Z a-z 0-9 _ -")
    x, y = round(x_m * 1000), round(y_m * 1000)
    if abs(x) > MAX_MM or abs(y) > MAX_MM:
        raise FloorError(f"spike marks: ({x_m}, {y_m}) m is beyond ±{MAX_MM} mm")
    rgb = colour.lstrip("#")
    if not _RGB.match(rgb):
        raise FloorError(f"spike marks: colour {colour!r} is not #rrggbb")
    return f"T {dancer} {x} {y} {rgb.lower()}\n".encode("ascii")


def encode_clear(dancer: str = "*") -> bytes:
    if dancer != "*" and not _ID.match(dancer):
        raise FloorError(f"spike marks: dancer id {dancer!r} must be 1–16 of A-Z a-z 0-9 _ -")
    return f"C {dancer}\n".encode("ascii")


def parse_command(line: bytes) -> SpikeCommand:
    """The device side: one line (without or with its ``\\n``) -> command, or :class:`~drivers.DecodeError`."""
    try:
        text = line.decode("ascii").rstrip("\r\n")
    except UnicodeDecodeError:
        raise DecodeError("not ASCII") from None
    parts = text.split(" ")
    if parts == ["P"]:
        return SpikeCommand("P")
    if len(parts) == 2 and parts[0] == "C" and (parts[1] == "*" or _ID.match(parts[1])):
        return SpikeCommand("C", parts[1])
    if len(parts) == 5 and parts[0] == "T":
        _, d, xs, ys, rgb = parts
        if not _ID.match(d):
            raise DecodeError("bad dancer id")
        if not all(re.fullmatch(r"-?\d{1,5}", v) for v in (xs, ys)):
            raise DecodeError("bad coordinate")
        if not _RGB.match(rgb):
            raise DecodeError("bad colour")
        return SpikeCommand("T", d, int(xs), int(ys), rgb.lower())
    raise DecodeError("unknown command")


def parse_reply(line: bytes) -> None:
    """``OK`` returns; ``ERR <reason>`` raises :class:`FloorError`; anything else is a :class:`~drivers.DecodeError`."""
    text = line.decode("ascii", "replace").strip()
    if text == "OK":
        return
    if text.startswith("ERR"):
        raise FloorError(f"spike marks refused: {text[3:].strip() or 'no reason given'}")
    raise DecodeError(f"spike marks: reply {text[:40]!r} is neither OK nor ERR")


class SpikeMarks(Port):
    """The spike-mark device on a serial port: sends lines, checks each reply, reopens a lost port.

    ``show`` never raises for a lost device: it reports ``False`` and the
    health says why; the next call retries.
    """

    def __init__(self, port: str, *, baudrate: int = 115200, reply_timeout_s: float = 0.5, name: str = "spikes") -> None:
        self.port, self.baudrate, self.reply_timeout_s = port, baudrate, reply_timeout_s
        self.health = Health(name)
        self._serial: serial.Serial | None = None
        self._lock = threading.Lock()

    def start(self) -> SpikeMarks:
        self._open()
        return self

    def _open(self) -> bool:
        try:
            self._serial = serial.Serial(self.port, self.baudrate, timeout=0.05, write_timeout=0.5)
            self._serial.reset_input_buffer()
        except (OSError, ValueError, serial.SerialException) as exc:
            self._serial = None
            self.health.set("down", f"{self.port}: {exc}")
            return False
        if self.health.state == "down":
            self.health.reconnects += 1
        self.health.set("ok", self.port)
        return True

    def _transact(self, line: bytes) -> None:
        assert self._serial is not None
        self._serial.write(line)
        buf = b""
        deadline = time.monotonic() + self.reply_timeout_s
        while b"\n" not in buf:
            if time.monotonic() > deadline:
                raise TimeoutError(f"no reply to {line.strip().decode()} within {self.reply_timeout_s} s")
            buf += self._serial.read(64)
        parse_reply(buf.split(b"\n", 1)[0])

    def send_lines(self, lines: list[bytes]) -> bool:
        with self._lock:
            if self._serial is None and not self._open():
                self.health.errors += 1
                return False
            try:
                for line in lines:
                    self._transact(line)
                    self.health.sent += 1
            except FloorError as exc:  # the device answered ERR: it is alive, the request was bad
                self.health.errors += 1
                self.health.detail = str(exc)
                return False
            except Exception as exc:  # noqa: BLE001 - port gone, timeout, garbage: drop and retry next time
                self.health.errors += 1
                s, self._serial = self._serial, None
                try:
                    if s is not None:  # always: the lock is held and the port was open for the transaction
                        s.close()
                except Exception:  # noqa: BLE001
                    pass
                self.health.set("down", f"{self.port}: {exc}")
                return False
        return True

    def show(self, targets: dict[str, tuple[float, float]], colours: dict[str, str]) -> bool:
        """Show each dancer's mark (metres) in its colour."""
        return self.send_lines([encode_target(d, x, y, colours.get(d, "#ffffff")) for d, (x, y) in targets.items()])

    def clear(self) -> bool:
        return self.send_lines([encode_clear("*")])

    def close(self) -> None:
        with self._lock:
            if self._serial is not None:
                self._serial.close()
                self._serial = None
        self.health.set("off", "closed")
