"""OSC to show controllers (QLab, ETC Eos) and OSC control in (``/rehearse/go`` ...), on the one codec.

Pure: the controller address builders :func:`qlab` and :func:`eos`; :func:`parse_control`,
which turns a datagram from a host into a :class:`ControlCommand` or raises
:class:`ControlRefused` (not on the allow-list, wrong passcode) or
:class:`~drivers.osc.codec.OscDecodeError` (malformed); :class:`GoGuard`, the minimum
interval between GOs.  Transport: :class:`ControlServer` (UDP); messages out go through
:class:`drivers.osc.transport.OscOut`; the two-way QLab and Eos peers (replies, heartbeat,
workspace, passcode) are in :mod:`rehearse.drivers.osc_peers`.

Addresses: QLab (qlab.app OSC dictionary v5) ``/go``, ``/cue/{number}/start``,
``/stop``, ``/panic``, ``/playhead/{number}``; Eos (ETC "OSC Eos Control") ``/eos/cue/{list}/{cue}/fire``,
``/eos/key/go_0``, ``/eos/key/stop``.
"""

from __future__ import annotations

import ipaddress
import socket
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, replace

from .. import BindError, Health, Port, bind
from .codec import OscDecodeError, OscError, decode_message, encode_message
from .transport import RefusalLimiter


class ControlRefused(OscError):
    """A well-formed control message that is not allowed (host, passcode, unknown command)."""


# -- controller addresses -------------------------------------------------------------


def _cue_part(text: str, what: str) -> str:
    if not text or any(c in text for c in " #*,/?[]{}") or not text.isprintable():
        raise OscError(f"{what} {text!r} cannot be part of an OSC address")
    return text


def qlab(action: str, cue: str = "") -> tuple[str, list]:
    """QLab: ``go`` -> /go, ``start`` -> /cue/{cue}/start, ``stop`` -> /stop (or /cue/{cue}/stop), ``panic``,
    ``playhead`` -> /playhead/{cue} (puts the cue on standby without starting it)."""
    if action == "go":
        return "/go", []
    if action == "playhead" and cue:
        return f"/playhead/{_cue_part(cue, 'QLab cue')}", []
    if action in ("start", "stop", "load", "pause", "resume") and cue:
        return f"/cue/{_cue_part(cue, 'QLab cue')}/{action}", []
    if action in ("stop", "panic", "pause", "resume"):
        return f"/{action}", []
    raise OscError(f"QLab action {action!r} (cue {cue!r}) is not one of go, start, stop, load, pause, resume, panic, "
                   "playhead (with a cue)")


def eos(action: str, cue: str = "", cue_list: str = "1") -> tuple[str, list]:
    """Eos: ``fire`` -> /eos/cue/{list}/{cue}/fire, ``go`` -> /eos/key/go_0, ``stop`` -> /eos/key/stop."""
    if action == "fire":
        return f"/eos/cue/{_cue_part(cue_list, 'Eos cue list')}/{_cue_part(cue, 'Eos cue')}/fire", []
    if action == "go":
        return "/eos/key/go_0", []  # no argument: a full press (1.0 = down, 0.0 = up otherwise)
    if action == "stop":
        return "/eos/key/stop", []
    raise OscError(f"Eos action {action!r} is not one of fire, go, stop")


# -- control in -----------------------------------------------------------------------


@dataclass(frozen=True)
class ControlCommand:
    """An accepted control message: ``kind`` go | stop | back | goto | blackout, ``cue`` for goto.

    ``received_s``: when the listener took the datagram off its socket (``time.monotonic()`` seconds), so
    a GO's lateness is measured from its arrival, not from when a busy handler got round to it.
    """

    kind: str
    cue: str = ""
    host: str = ""
    received_s: float = 0.0


@dataclass(frozen=True)
class ControlPolicy:
    """Who may control the show: hosts or networks (``127.0.0.1``, ``10.0.0.0/24``) and an optional passcode.

    With a passcode, the last argument of every message must be that string.
    """

    allow: tuple[str, ...] = ("127.0.0.1",)
    passcode: str = ""
    prefix: str = "/rehearse"

    def allowed(self, host: str) -> bool:
        try:
            ip = ipaddress.ip_address(host)
        except ValueError:
            return False
        for entry in self.allow:
            try:
                if ip in ipaddress.ip_network(entry, strict=False):
                    return True
            except ValueError:
                continue  # a bad entry never admits anyone
        return False


def parse_control(datagram: bytes, host: str, policy: ControlPolicy) -> ControlCommand:
    """Check and parse one control datagram from ``host``.

    Raises :class:`ControlRefused` (host not allowed, passcode wrong, unknown
    address) or :class:`OscDecodeError` (malformed).  The host is checked
    before the bytes are even parsed.
    """
    if not policy.allowed(host):
        raise ControlRefused(f"host {host} is not on the control allow-list")
    address, args = decode_message(datagram)
    if policy.passcode:
        if not args or args[-1] != policy.passcode:
            raise ControlRefused(f"{address} from {host}: wrong or missing passcode")
        args = args[:-1]
    if not address.startswith(policy.prefix + "/"):
        raise ControlRefused(f"{address} from {host}: not a {policy.prefix}/ address")
    kind = address[len(policy.prefix) + 1 :]
    if kind in ("go", "stop", "back", "blackout"):
        if args:
            raise ControlRefused(f"{address} from {host}: takes no arguments")
        return ControlCommand(kind, host=host)
    if kind == "goto":
        if len(args) != 1 or not isinstance(args[0], str | int) or isinstance(args[0], bool):
            raise ControlRefused(f"{address} from {host}: needs one cue number (string or int)")
        cue = str(args[0])
        if not cue or len(cue) > 16 or not cue.isprintable():
            raise ControlRefused(f"{address} from {host}: cue {cue!r} is not a cue number")
        return ControlCommand("goto", cue=cue, host=host)
    raise ControlRefused(f"{address} from {host}: unknown command")


class GoGuard:
    """Refuses a GO that comes less than ``min_interval_s`` after the last accepted one (double-GO)."""

    def __init__(self, min_interval_s: float = 0.5, clock: Callable[[], float] = time.monotonic) -> None:
        self.min_interval_s = min_interval_s
        self._clock = clock
        self._last: float | None = None
        self._lock = threading.Lock()

    def accept(self) -> bool:
        with self._lock:
            now = self._clock()
            if self._last is not None and now - self._last < self.min_interval_s:
                return False
            self._last = now
            return True


REPLY_ADDRESS = "/rehearse/reply"


class ControlServer(Port):
    """Receives ``/rehearse/...`` on a UDP port; accepted commands go to ``on_command``, refusals to ``on_refused``.

    GOs closer than the guard's minimum interval are refused as double-GOs.  Nothing a sender does stops the
    listener: malformed datagrams, unknown commands, bad arguments and any exception raised by
    ``on_command`` are refused, logged and (to allowed hosts) answered with ``/rehearse/reply``
    ``[command, "ok" | "error", detail]``.  Packets from hosts off the allow-list get no answer, and their
    log lines are rate-limited (:class:`RefusalLimiter`: one line per source per second, with a count);
    ``on_refused_host(host, reason, count)`` receives those lines when given, else ``on_refused``.
    """

    def __init__(
        self,
        on_command: Callable[[ControlCommand], None],
        *,
        host: str = "127.0.0.1",
        port: int = 0,
        policy: ControlPolicy | None = None,
        min_go_interval_s: float = 0.5,
        on_refused: Callable[[str, str], None] | None = None,
        on_refused_host: Callable[[str, str, int], None] | None = None,
        name: str = "osc-control",
        refusal_interval_s: float = 1.0,
        reply: bool = True,
    ) -> None:
        self.policy = policy or ControlPolicy()
        self.guard = GoGuard(min_go_interval_s)
        self.on_command = on_command
        self.on_refused = on_refused or (lambda host, reason: None)
        self.on_refused_host = on_refused_host
        self.health = Health(name)
        self.refused: deque[tuple[float, str, str]] = deque(maxlen=1000)  # the latest refusals, bounded
        self.limiter = RefusalLimiter(refusal_interval_s)
        self.handled = 0  # datagrams taken off the socket and dealt with (accepted or refused)
        self.reply = reply
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:  # room for a burst: a flood of junk must not push a GO out of the queue
            self._sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4 << 20)
        except OSError:
            pass
        try:
            bind(self._sock, host, port, f"{name} (osc udp)")
        except BindError:
            self._sock.close()
            raise
        self._sock.settimeout(0.1)
        self.address = self._sock.getsockname()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)

    def start(self) -> ControlServer:
        self.health.set("ok", f"listening on {self.address[0]}:{self.address[1]}")
        self._thread.start()
        return self

    def handle(self, datagram: bytes, host: str, port: int | None = None, received_s: float | None = None,
               ) -> ControlCommand | None:
        """Check one datagram from ``host`` (``port``: where to answer); returns the accepted command (already
        passed to ``on_command``) or None.  Never raises."""
        now = time.monotonic() if received_s is None else received_s
        if not self.policy.allowed(host):
            self._refuse_stranger(host, f"host {host} is not on the control allow-list", now)
            return None
        what = "?"
        try:
            cmd = parse_control(datagram, host, self.policy)
            what = f"{self.policy.prefix}/{cmd.kind}"
            if cmd.kind == "go" and not self.guard.accept():
                raise ControlRefused(f"/go from {host}: within {self.guard.min_interval_s} s of the last GO")
            cmd = replace(cmd, received_s=now)
            self.on_command(cmd)
        except (ControlRefused, OscDecodeError) as exc:
            reason = str(exc)
        except Exception as exc:  # noqa: BLE001 - a failing handler must never stop the listener
            reason = f"{what} from {host}: {exc or type(exc).__name__}"
        else:
            self.health.sent += 1
            self._answer(host, port, what, "ok", cmd.cue)
            return cmd
        self.refused.append((now, host, reason))
        self.health.errors += 1
        try:
            self.on_refused(host, reason)
        except Exception:  # noqa: BLE001 - logging must not stop the listener either
            pass
        self._answer(host, port, what, "error", reason)
        return None

    def _refuse_stranger(self, host: str, reason: str, now: float) -> None:
        self.health.errors += 1
        line = self.limiter.refuse(host, reason, now)
        if line is not None:
            self._log_stranger(*line)

    def _log_stranger(self, host: str, count: int, reason: str) -> None:
        self.refused.append((time.monotonic(), host, reason))
        try:
            if self.on_refused_host is not None:
                self.on_refused_host(host, reason, count)
            else:
                self.on_refused(host, reason if count == 1 else f"{reason} ({count} packets)")
        except Exception:  # noqa: BLE001 - logging must not stop the listener
            pass

    def _answer(self, host: str, port: int | None, what: str, status: str, detail: str) -> None:
        if not self.reply or port is None:
            return
        try:
            self._sock.sendto(encode_message(REPLY_ADDRESS, [what, status, detail[:200]]), (host, port))
        except (OSError, OscError):
            pass  # an answer is a courtesy: a sender that is gone does not matter

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                data, (host, port) = self._sock.recvfrom(65536)
                received = time.monotonic()
            except TimeoutError:
                for line in self.limiter.flush(time.monotonic()):
                    self._log_stranger(*line)
                continue
            except OSError:
                if self._stop.is_set():
                    return
                time.sleep(0.01)  # e.g. an ICMP error reported on the socket: keep listening
                continue
            self.handle(data, host, port, received)
            self.handled += 1
            if self.handled % 256 == 0:  # under a flood the timeout above never fires
                for line in self.limiter.flush(received):
                    self._log_stranger(*line)

    def close(self) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(2.0)
        for line in self.limiter.flush(time.monotonic(), force=True):
            self._log_stranger(*line)
        self._sock.close()
        self.health.set("off", "closed")


__all__ = ["REPLY_ADDRESS", "ControlCommand", "ControlPolicy", "ControlRefused", "ControlServer", "GoGuard", "eos",
           "parse_control", "qlab"]
