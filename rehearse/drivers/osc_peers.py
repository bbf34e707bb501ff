"""Two-way OSC with QLab 5 and ETC Eos: every GO is matched to the peer's answer, a silent peer is down.

QLab 5 (qlab.app "QLab's OSC Dictionary" v5, and QLab 5.5.3 as captured on the wire):

- every reply is an OSC message to ``/reply`` + the address exactly as it was sent, with one string
  argument holding JSON ``{"workspace_id", "address", "status": "ok"|"error"|"denied", "data"}``
  (``data`` only when there is a value; ``workspace_id`` absent on application messages);
- UDP replies go to the sender's IP on port 53001 unless the client names its own port with
  ``/udpReplyPort {port}``; a UDP client that is silent for about 60 s is forgotten;
- ``/connect {passcode}`` answers ``data`` ``"ok:"`` plus the rights granted (``ok:view|edit|control``)
  or ``"badpass"`` (with ``status`` ok); without the control right every workspace message is ``denied``;
- a successful action (``/go``, ``/cue/{n}/start``, ``/playhead/{n}``) answers nothing unless the client
  asked for ``/alwaysReply 1``; ``/thump`` answers ``thump`` (the heartbeat);
- ``/workspace/{id}/...`` addresses one workspace (the id as QLab reports it, case-sensitive).

Eos (ETC Eos Family manual, "Ping" and "Implicit OSC Output"): Eos sends to its configured OSC UDP TX
IP and port (not to the sender's port); ``/eos/ping [args]`` is answered ``/eos/out/ping`` with the same
arguments; a cue that fires is announced ``/eos/out/event/cue/{list}/{cue}/fire``; ``/eos/out/active/cue``
follows once a second.

:class:`QLabPeer` and :class:`EosPeer` send like :class:`drivers.osc.transport.OscOut` (same ``send``), listen on
their reply port, send a heartbeat every ``heartbeat_s`` and set their :class:`Health` to ``down`` when
nothing has come back for ``timeout_s`` seconds.  What a reply confirms (or refuses), and what went
unanswered, is handed to ``on_reply(kind, fields)``; the cue player logs it.
"""

from __future__ import annotations

import json
import os
import socket
import threading
import time
from collections import deque
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from decimal import Decimal, InvalidOperation
from urllib.parse import parse_qsl

from . import BindError, Health, Port, bind
from .osc.codec import OscDecodeError, OscError, decode_message, encode_message

QLAB_PASSCODE_ENV = "REHEARSE_QLAB_PASSCODE"
QLAB_DEFAULT_REPLY_PORT = 53001  # where QLab 5 answers UDP clients that did not send /udpReplyPort
EOS_DEFAULT_REPLY_PORT = 8001  # ETC's suggested "OSC UDP TX Port" (Setup > System > Show Control > OSC)
# QLab messages addressed to the application, not to a workspace: never given a /workspace/{id} prefix
QLAB_APPLICATION = ("/version", "/workspaces", "/alwaysReply", "/udpReplyPort", "/forgetMeNot", "/updates")


# -- QLab: addresses and replies (pure) -----------------------------------------------


def qlab_address(address: str, workspace: str = "") -> str:
    """``address`` as sent to QLab: workspace messages get ``/workspace/{workspace}`` in front (none without a
    workspace, or when the address already names one); application messages stay as they are."""
    if not workspace or address.startswith("/workspace/"):
        return address
    if any(address == a or address.startswith(a + "/") for a in QLAB_APPLICATION):
        return address
    return f"/workspace/{workspace}{address}"


@dataclass(frozen=True)
class QLabReply:
    """One QLab reply: ``sent`` is the address it answers (exactly as sent), ``status`` ok | error | denied."""

    sent: str
    status: str
    data: object = None
    workspace_id: str = ""
    address: str = ""  # QLab's own form of the address (``/workspace/{id}/...``)


def parse_qlab_reply(address: str, args: list) -> QLabReply | None:
    """The :class:`QLabReply` in one message; None for anything that is not a reply (``/update/...``).

    Raises :class:`OscDecodeError` for a ``/reply/...`` whose argument is not QLab's JSON object.
    """
    if not address.startswith("/reply/"):
        return None
    if len(args) != 1 or not isinstance(args[0], str):
        raise OscDecodeError(f"qlab: {address} carries {len(args)} arguments, not one JSON string")
    try:
        body = json.loads(args[0])
    except ValueError:
        raise OscDecodeError(f"qlab: {address} carries no JSON") from None
    status = body.get("status") if isinstance(body, dict) else None
    if status not in ("ok", "error", "denied"):
        raise OscDecodeError(f"qlab: {address}: status {status!r} is not ok, error or denied")
    return QLabReply(address[len("/reply"):], status, body.get("data"), str(body.get("workspace_id") or ""),
                     str(body.get("address") or ""))  # fmt: skip


# -- Eos: what confirms what (pure) ---------------------------------------------------


def _same_number(a: str, b: str) -> bool:
    """Cue numbers as Eos compares them: ``5`` is ``5.0``."""
    try:
        return Decimal(a) == Decimal(b)
    except InvalidOperation:
        return a == b


def eos_expectation(address: str, args: list) -> tuple | None:
    """What answer confirms an Eos message: ``("fire", list, cue)`` for ``/eos/cue/{list}/{cue}/fire``,
    ``("go",)`` for a GO key press (no argument or the 1.0 down edge); None for what Eos does not announce."""
    parts = address.split("/")
    if len(parts) == 6 and parts[1:3] == ["eos", "cue"] and parts[5] == "fire":
        return ("fire", parts[3], parts[4])
    if address.lower().startswith("/eos/key/go_") and (not args or args[0] == 1 or args[0] == 1.0):
        return ("go",)
    return None


def eos_fired(address: str) -> tuple[str, str] | None:
    """``(list, cue)`` of an ``/eos/out/event/cue/{list}/{cue}/fire`` announcement, else None."""
    parts = address.split("/")
    if len(parts) == 8 and parts[1:5] == ["eos", "out", "event", "cue"] and parts[7] == "fire":
        return parts[5], parts[6]
    return None


# -- transport ------------------------------------------------------------------------


@dataclass
class _Pending:
    key: object  # what answer confirms it (dialect-specific)
    address: str  # as sent on the wire
    sent_s: float  # time.monotonic()


class OscPeer(Port):
    """OSC to a controller that answers: sends from the socket it listens on (``reply_port``, 0 = any free
    port), a heartbeat every ``heartbeat_s``, ``down`` after ``timeout_s`` s without a datagram from the
    peer's address.  A message whose answer is expected and has not come ``timeout_s`` s after it was sent
    is reported unanswered.  Nothing here raises into the show: send and bind errors go to :attr:`health`."""

    dialect = "osc"

    def __init__(self, host: str, port: int, *, name: str = "osc", reply_port: int = 0, bind_host: str = "0.0.0.0",
                 heartbeat_s: float = 0.25, timeout_s: float = 1.0) -> None:  # fmt: skip
        if not 0 < heartbeat_s < timeout_s <= 30:
            raise OscError(f"{name}: heartbeat {heartbeat_s:g} s must be shorter than the timeout {timeout_s:g} s "
                           "(at most 30 s)")  # fmt: skip
        self.host, self.port = host, port
        self.reply_port, self.bind_host = reply_port, bind_host
        self.heartbeat_s, self.timeout_s = heartbeat_s, timeout_s
        self.health = Health(name)
        #: ``on_reply(kind, fields)``: osc_confirmed | osc_refused | osc_unanswered | osc_connected | osc_connect_refused
        self.on_reply: Callable[[str, dict], None] | None = None
        self.replies: deque[tuple[str, dict]] = deque(maxlen=200)  # the latest of what was handed to on_reply
        self.last_heard: float | None = None  # time.monotonic() of the last datagram from the peer
        self._peer_ip = ""
        self._pending: deque[_Pending] = deque()
        self._lock = threading.Lock()
        self._sock: socket.socket | None = None
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._problem = ""  # why the peer is not usable although it answers (a refused passcode...)

    # -- what the dialect adds --------------------------------------------------------

    def wire(self, address: str) -> str:
        """The address as it goes on the wire."""
        return address

    def expect(self, wire: str, args: list) -> object | None:
        """What answer confirms this message (None: nothing is expected)."""
        return None

    def heartbeat(self, now: float) -> None:
        """Send what the peer answers (called every ``heartbeat_s``)."""

    def on_message(self, address: str, args: list, now: float) -> None:
        """A message from the peer."""

    def handshake(self) -> None:
        """What to send when the peer (again) answers after silence."""

    # -- life -------------------------------------------------------------------------

    def start(self) -> OscPeer:
        """Open the reply socket and start listening; health says ``down`` until the peer first answers."""
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            bind(sock, self.bind_host, self.reply_port, f"{self.health.name} replies (osc udp)")
            self._peer_ip = socket.gethostbyname(self.host)
        except (BindError, OSError) as exc:
            sock.close()
            self.health.set("down", str(exc))  # the show goes on without this peer, and says so
            return self
        sock.settimeout(0.05)
        self._sock = sock
        self.reply_port = sock.getsockname()[1]
        self.health.set("down", f"no answer yet from {self.host}:{self.port}")
        self._thread = threading.Thread(target=self._run, name=f"{self.health.name}-replies", daemon=True)
        self._thread.start()
        return self

    def close(self) -> None:
        """Stop listening, after the answers still awaited have come or timed out (at most ``timeout_s`` plus a
        little): a run that ends on a GO still logs whether the peer took it."""
        if self._thread is not None and self._thread.is_alive():
            end = time.monotonic() + self.timeout_s + 0.25
            while self._pending and time.monotonic() < end:
                time.sleep(0.01)
        self._stop.set()
        if self._thread is not None and self._thread.is_alive():
            self._thread.join(2.0)
        if self._sock is not None:
            self._sock.close()
            self._sock = None
        self.health.set("off", "closed")

    # -- sending ----------------------------------------------------------------------

    def send(self, address: str, args: Iterable = ()) -> bytes:
        """Send one message (the dialect's wire address); its answer, if one is expected, is awaited."""
        args = list(args)
        wire = self.wire(address)
        pkt = encode_message(wire, args)
        key = self.expect(wire, args)
        if key is not None:
            with self._lock:
                self._pending.append(_Pending(key, wire, time.monotonic()))
        self._send_raw(pkt)
        self.health.sent += 1
        return pkt

    def _send_raw(self, pkt: bytes) -> None:
        if self._sock is None:
            self.health.errors += 1
            return
        try:
            self._sock.sendto(pkt, (self.host, self.port))
        except OSError as exc:
            self.health.errors += 1
            self.health.set("down", f"{self.host}:{self.port}: {exc.strerror or exc}")

    def _send_own(self, address: str, args: Iterable = ()) -> None:
        """A message of our own (handshake, heartbeat): not counted as sent by the show, no answer awaited."""
        self._send_raw(encode_message(address, list(args)))

    # -- answers ----------------------------------------------------------------------

    def _report(self, kind: str, **fields) -> None:
        self.replies.append((kind, fields))
        if self.on_reply is not None:
            try:
                self.on_reply(kind, fields)
            except Exception:  # noqa: BLE001 - a failing logger must not stop the listener
                pass

    def confirm(self, match: Callable[[object], bool], status: str, now: float, **extra) -> bool:
        """The oldest pending message whose key ``match``es is answered: reported with its round trip."""
        with self._lock:
            hit = next((p for p in self._pending if match(p.key)), None)
            if hit is None:
                return False
            self._pending.remove(hit)
        rtt = round((now - hit.sent_s) * 1000, 3)
        self._report("osc_confirmed" if status == "ok" else "osc_refused", address=hit.address, status=status,
                     rtt_ms=rtt, **extra)  # fmt: skip
        return True

    def refuse(self, problem: str) -> None:
        """The peer answers but cannot take our cues (a refused passcode...): down until cleared with ''."""
        self._problem = problem
        if problem:
            self.health.set("down", problem)
        elif self.last_heard is not None and time.monotonic() - self.last_heard <= self.timeout_s:
            self.health.set("ok", f"answering {self.host}:{self.port}")

    def _run(self) -> None:
        sock = self._sock
        assert sock is not None  # start() binds it before it starts this thread
        next_beat = 0.0
        while not self._stop.is_set():
            now = time.monotonic()
            if now >= next_beat:
                self.heartbeat(now)
                next_beat = now + self.heartbeat_s
            self._expire(now)
            if self.last_heard is not None and now - self.last_heard > self.timeout_s and self.health.state == "ok":
                self.health.set("down", f"no answer from {self.host}:{self.port} for {self.timeout_s:g} s")
                self.handshake()  # a restarted peer forgot us (QLab: our reply port too): introduce ourselves again
            try:
                data, (host, _) = sock.recvfrom(65536)
            except TimeoutError:
                continue
            except OSError:
                if self._stop.is_set():
                    return
                time.sleep(0.01)  # an ICMP error reported on the socket: keep listening
                continue
            if host != self._peer_ip:
                continue  # only the peer's answers count (anyone can send to a UDP port)
            now = time.monotonic()
            silent = self.last_heard is None or now - self.last_heard > self.timeout_s
            self.last_heard = now
            if silent:
                self.handshake()  # first answer, or back after silence (restarted): say who we are again
            if self.health.state != "ok" and not self._problem:
                self.health.set("ok", f"answering {self.host}:{self.port}")
            try:
                address, args = decode_message(data)
                self.on_message(address, args, now)
            except OscDecodeError:
                self.health.errors += 1  # a bad datagram from the peer: counted, the rest still heard

    def _expire(self, now: float) -> None:
        with self._lock:
            late = [p for p in self._pending if now - p.sent_s > self.timeout_s]
            for p in late:
                self._pending.remove(p)
        for p in late:
            self._report("osc_unanswered", address=p.address, waited_ms=round((now - p.sent_s) * 1000, 3))


class QLabPeer(OscPeer):
    """QLab 5 over UDP: ``/connect`` with the passcode, ``/udpReplyPort`` (replies come to our socket),
    ``/alwaysReply 1`` (so a GO is answered), workspace addressing, ``/thump`` as the heartbeat.

    Every message the show sends is answered once QLab is connected with the control right: ``ok``
    confirms it, ``error`` (no such cue) and ``denied`` (no control right) refuse it.
    """

    dialect = "qlab"

    def __init__(self, host: str, port: int = 53000, *, workspace: str = "", passcode: str = "", **kw) -> None:
        super().__init__(host, port, **{"name": "qlab", **kw})
        self.workspace = workspace
        self.passcode = passcode
        self.workspace_id = ""  # as QLab reported it in the /connect reply
        self.connected = False
        self._next_connect = 0.0

    def wire(self, address: str) -> str:
        return qlab_address(address, self.workspace)

    def expect(self, wire: str, args: list) -> object | None:
        return wire  # QLab (with /alwaysReply 1) answers every message at /reply + the address as sent

    def handshake(self) -> None:
        self.connected = False
        self._next_connect = 0.0

    def heartbeat(self, now: float) -> None:
        if not self.connected and now >= self._next_connect:
            # the reply port first, so that the connect reply reaches us; the connect goes again every second
            # until answered (QLab may take /udpReplyPort only from a connected client)
            self._send_own("/udpReplyPort", [self.reply_port])
            self._send_own(self.wire("/connect"), [self.passcode] if self.passcode else [])
            self._send_own("/alwaysReply", [1])
            self._next_connect = now + 1.0
        self._send_own(self.wire("/thump"))

    def on_message(self, address: str, args: list, now: float) -> None:
        rep = parse_qlab_reply(address, args)
        if rep is None:
            return  # /update/... and anything else QLab says
        if rep.sent == self.wire("/connect"):
            self._connect_reply(rep)
        elif rep.sent in (self.wire("/thump"), "/udpReplyPort", "/alwaysReply"):
            if rep.status == "denied" and self.connected:
                self.handshake()  # QLab forgot us (restarted, or 60 s of silence): connect again
        else:
            if rep.status == "denied":
                self.handshake()
            self.confirm(lambda key: key == rep.sent, rep.status, now, **({"data": rep.data} if rep.data is not None else {}))

    def _connect_reply(self, rep: QLabReply) -> None:
        was = self.connected
        self.workspace_id = rep.workspace_id or self.workspace_id
        data = rep.data if isinstance(rep.data, str) else ""
        if rep.status != "ok":
            problem = (f"workspace {self.workspace} is not open in QLab" if self.workspace and not rep.workspace_id
                       else f"/connect answered {rep.status}")  # fmt: skip
        elif data == "badpass":
            problem = "QLab refused the passcode (badpass)"
        elif not data.startswith("ok:") or "control" not in data[3:].split("|"):
            problem = f"connected without the control right ({data or 'no rights'})"
        else:
            problem = ""
        if problem:
            if self._problem != problem:
                self._report("osc_connect_refused", problem=problem, workspace_id=rep.workspace_id)
            self.connected = False
            self.refuse(problem)
            return
        self.connected = True
        self.refuse("")
        if not was:
            self._report("osc_connected", rights=data[3:], workspace_id=self.workspace_id, reply_port=self.reply_port)


class EosPeer(OscPeer):
    """ETC Eos over UDP: replies arrive on the console's OSC UDP TX port (``reply_port``, bound here);
    ``/eos/ping`` is the heartbeat; a fire or GO is confirmed by ``/eos/out/event/cue/{list}/{cue}/fire``."""

    dialect = "eos"

    def __init__(self, host: str, port: int = 8000, *, reply_port: int = EOS_DEFAULT_REPLY_PORT, **kw) -> None:
        super().__init__(host, port, reply_port=reply_port, **{"name": "eos", **kw})
        self._beats = 0

    def expect(self, wire: str, args: list) -> object | None:
        return eos_expectation(wire, args)

    def heartbeat(self, now: float) -> None:
        self._beats += 1
        self._send_own("/eos/ping", ["rehearse", self._beats])

    def on_message(self, address: str, args: list, now: float) -> None:
        fired = eos_fired(address)
        if fired is None:
            return  # pings, /eos/out/active/cue ...: heard, nothing to match
        lst, cue = fired
        label = {"cue": f"{lst}/{cue}"}
        # keys are eos_expectation's tuples: ("fire", list, cue) or ("go",)
        if not self.confirm(lambda k: isinstance(k, tuple) and k[0] == "fire" and k[1] == lst
                            and _same_number(k[2], cue), "ok", now, **label):
            self.confirm(lambda k: isinstance(k, tuple) and k[0] == "go", "ok", now, **label)


# -- from an --out spec -----------------------------------------------------------------


def read_passcode(path: str) -> str:
    """The first line of ``path``, stripped (a passcode file); OscError naming the file when it is unreadable
    or its first line is empty."""
    try:
        with open(path, encoding="utf-8") as f:
            code = f.readline().strip()
    except (OSError, UnicodeDecodeError) as exc:
        raise OscError(f"passcode-file {path}: {getattr(exc, 'strerror', None) or exc}") from None
    if not code:
        raise OscError(f"passcode-file {path}: the first line is empty")
    return code


def make_peer(dialect: str, host: str, port: int, query: str, name: str) -> OscPeer:
    """A two-way peer from an ``osc://HOST:PORT?QUERY`` spec (the query as in the URL).

    ``QUERY`` keys: ``reply`` (two-way with the defaults), ``reply-port=N`` (QLab: 0 = any free port,
    announced with /udpReplyPort; Eos: its OSC UDP TX port, default 8001), ``timeout=S`` (down after S s of
    silence, default 1), and for QLab ``workspace=ID`` and ``passcode-file=FILE`` (else
    ``$REHEARSE_QLAB_PASSCODE``).  A passcode in the spec itself is refused: other users can read a
    command line.
    """
    if dialect not in ("qlab", "eos"):
        raise OscError(f"two-way OSC (?{query}) is for qlab or eos outputs, not {name!r}")
    opts: dict[str, str] = {}
    for key, value in parse_qsl(query, keep_blank_values=True):
        if key in opts:
            raise OscError(f"{key} given twice")
        opts[key] = value
    known = {"reply", "reply-port", "timeout"} | ({"workspace", "passcode-file"} if dialect == "qlab" else set())
    if "passcode" in opts:
        raise OscError(f"a passcode on the command line can be read by other users: use passcode-file=FILE or "
                       f"${QLAB_PASSCODE_ENV}")  # fmt: skip
    unknown = sorted(set(opts) - known)
    if unknown:
        raise OscError(f"unknown option {unknown[0]!r} (known: {', '.join(sorted(known))})")
    kw: dict = {"name": name}
    try:
        if "reply-port" in opts:
            kw["reply_port"] = int(opts["reply-port"])
            if not 0 <= kw["reply_port"] < 65536:
                raise ValueError
        if "timeout" in opts:
            kw["timeout_s"] = float(opts["timeout"])
            kw["heartbeat_s"] = min(0.25, kw["timeout_s"] / 4)
    except ValueError:
        raise OscError(f"reply-port {opts.get('reply-port')!r} / timeout {opts.get('timeout')!r}: expected a port "
                       "number and seconds") from None  # fmt: skip
    if dialect == "eos":
        return EosPeer(host, port, **kw)
    passcode = read_passcode(opts["passcode-file"]) if opts.get("passcode-file") else os.environ.get(QLAB_PASSCODE_ENV, "")
    workspace = opts.get("workspace", "")
    if workspace and any(c in workspace for c in " #*,/?[]{}"):
        raise OscError(f"workspace {workspace!r} cannot be part of an OSC address")
    return QLabPeer(host, port, workspace=workspace, passcode=passcode, **kw)
