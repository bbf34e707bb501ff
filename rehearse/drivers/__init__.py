"""Adapters to the outside world: each protocol is a pure encode/decode core plus a thin transport.

Nothing here imports :mod:`rehearse`; drivers hand back plain data and raise
their own :class:`DriverError` family.  Every transport is a :class:`Port`
(``start``, ``close``, ``with``) and reports its health as a :class:`Health` so a
stage manager's screen can show it, and a device that goes away is retried,
never allowed to take the show down.  The protocols with more than one module
are packages: :mod:`.osc` (one OSC codec, framing, UDP/TCP, control, mocap) and
:mod:`.midi` (MSC, time code, clock, ports).
"""

from __future__ import annotations

import errno
import os
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Self


class DriverError(Exception):
    """A device or wire-format problem; the message says which device and what."""


class DecodeError(DriverError, ValueError):
    """Bytes that are not a valid message of the protocol being decoded."""


class BindError(DriverError, OSError):
    """A local address that cannot be listened on (busy, not this machine's); the message names it.

    Also an :class:`OSError` with the ``errno``, so callers that handle socket errors still do.
    """

    def __init__(self, what: str, address: str, why: str, errno_: int | None = None) -> None:
        super().__init__(f"{what} {address}: {why}")
        self.errno = errno_
        self.address, self.why = address, why

    def __reduce__(self):  # pickled across processes with its parts, not only the message
        return (type(self), (str(self).split(f" {self.address}: ")[0], self.address, self.why, self.errno))


def bind(sock, host: str, port: int, what: str) -> None:
    """``sock.bind((host, port))``, or :class:`BindError` naming ``what`` and the address in plain words
    ("mocap osc 0.0.0.0:9000: port busy: another program is listening there")."""
    try:
        sock.bind((host, port))
    except OSError as exc:
        why = {errno.EADDRINUSE: "port busy: another program is listening there",
               errno.EADDRNOTAVAIL: "not an address of this machine",
               errno.EACCES: "permission denied (ports below 1024 need root)"}.get(exc.errno or 0)
        raise BindError(what, f"{host}:{port}", why or (exc.strerror or str(exc)).lower(), exc.errno) from None


@dataclass
class Health:
    """What a device is doing now, for the operator's screen and the log.

    ``state`` is ``"ok"``, ``"down"`` (lost, being retried) or ``"off"`` (not started / stopped).
    """

    name: str
    state: str = "off"
    detail: str = ""
    sent: int = 0
    errors: int = 0
    reconnects: int = 0
    since: float = field(default_factory=time.monotonic)

    def set(self, state: str, detail: str = "") -> None:
        """Change state (monotonic ``since`` only moves when the state changes)."""
        if state != self.state:
            self.since = time.monotonic()
        self.state = state
        self.detail = detail

    def line(self) -> str:
        """One short line: ``dmx ok 1234 sent`` or ``dmx DOWN 2.1 s: no such port``."""
        if self.state == "ok":
            return f"{self.name} ok {self.sent} sent" + (f" ({self.reconnects} reconnects)" if self.reconnects else "")
        if self.state == "down":
            return f"{self.name} DOWN {time.monotonic() - self.since:.1f} s: {self.detail}"
        return f"{self.name} off"


class Port:
    """The contract every transport keeps, as mido's ``BasePort`` does for MIDI ports.

    ``start()`` opens the device (or begins its thread) and returns the port, so
    ``out = OscOut(host, port).start()`` reads as one line; ports that open in their
    constructor (listeners bound at once, so ``port=0`` can tell its number) inherit
    this ``start``, which does nothing.  ``close()`` releases the device; calling it
    twice is harmless.  ``with port:`` starts and closes it.  ``health`` is the
    :class:`Health` the operator's screen shows; a port that keeps none gets one named
    after its class, off.
    """

    health: Health

    def __getattr__(self, name: str):
        # only reached when the instance has no such attribute: a port that never set up its own Health
        if name == "health":
            self.health = Health(type(self).__name__.lower())
            return self.health
        raise AttributeError(f"{type(self).__name__!r} object has no attribute {name!r}")

    def start(self) -> Self:
        """Open the device and return the port (this default: already open since construction)."""
        return self

    def close(self) -> None:
        """Release the device (idempotent)."""
        raise NotImplementedError

    def __enter__(self) -> Self:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.close()


def user_config_file(name: str, env: str, path=None):
    """A per-installation file of rehearse's (a Path): ``path``, else ``$ENV``, else
    ``$XDG_CONFIG_HOME/rehearse/NAME``, else ``~/.config/rehearse/NAME`` (the record latency, the sACN CID)."""
    if path:
        return Path(path)
    if os.environ.get(env):
        return Path(os.environ[env])
    return Path(os.environ.get("XDG_CONFIG_HOME") or Path.home() / ".config") / "rehearse" / name


def set_realtime(priority: int) -> str:
    """Put the calling thread under SCHED_FIFO at ``priority`` (best effort; needs root or CAP_SYS_NICE).

    Time-critical threads of one process should all be real-time: a normal
    thread preempted while holding the GIL would otherwise stall them.
    """
    try:
        os.sched_setscheduler(threading.get_native_id(), os.SCHED_FIFO, os.sched_param(priority))
        return f"SCHED_FIFO {priority}"
    except (OSError, AttributeError):
        return "normal (no permission for SCHED_FIFO)"


class RefreshLoop:
    """A daemon thread calling ``tick()`` at a fixed rate (Hz), independent of whoever changes the data.

    Lighting protocols must keep repeating the last frame even when the cue
    engine stalls (hold last look), so the sending lives on its own thread
    with absolute deadlines (no drift from the time ``tick`` takes).
    """

    def __init__(self, rate_hz: float, tick, name: str = "refresh", realtime_priority: int | None = None) -> None:
        if not (0 < rate_hz <= 1000):
            raise DriverError(f"{name}: refresh rate {rate_hz} Hz is out of range")
        self.period_s = 1.0 / rate_hz
        self._tick = tick
        self.realtime_priority = realtime_priority
        self._stop = threading.Event()
        self._wake = threading.Event()
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)

    def start(self) -> None:
        self._thread.start()

    def poke(self) -> None:
        """Send soon (new data) without waiting for the next period."""
        self._wake.set()

    def stop(self, timeout_s: float = 2.0) -> None:
        self._stop.set()
        self._wake.set()
        if self._thread.is_alive() and threading.current_thread() is not self._thread:
            self._thread.join(timeout_s)

    @property
    def running(self) -> bool:
        return self._thread.is_alive() and not self._stop.is_set()

    def _run(self) -> None:
        if self.realtime_priority is not None:
            set_realtime(self.realtime_priority)
        last = 0.0
        while not self._stop.is_set():
            # never faster than the rate, even when poked: DMX frames must not exceed it
            wait = last + self.period_s - time.monotonic()
            if wait > 0:
                self._stop.wait(wait)
                if self._stop.is_set():
                    break
            last = time.monotonic()
            try:
                self._tick()
            except Exception:  # noqa: BLE001 - a transport must never kill its refresh thread
                pass
            # sleep until the next period, or until new data pokes us awake
            self._wake.wait(max(0.0, last + self.period_s - time.monotonic()))
            self._wake.clear()
