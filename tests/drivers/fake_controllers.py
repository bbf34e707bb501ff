"""A fake QLab 5 and a fake ETC Eos on real UDP sockets, written from their published OSC dictionaries.

FakeQLab follows qlab.app's QLab 5 OSC dictionary and QLab 5.5.3 as seen on the wire: replies go to
``/reply`` + the address exactly as received, one JSON string ``{"workspace_id", "address", "status",
"data"}`` (``data`` only with a value), to the client's IP on its ``/udpReplyPort`` (default 53001);
``/connect`` answers ``ok:`` + rights or ``badpass``; without the control right workspace messages are
``denied``; a successful action answers only after ``/alwaysReply 1``; an unknown cue or address is
``error``; ``/workspace/{id}/...`` must name the open workspace exactly (else ``error`` without
``workspace_id``); ``/thump`` answers ``thump``; identical messages within 0.1 s are dropped.

FakeEos follows the Eos Family manual: ``/eos/ping`` is answered ``/eos/out/ping`` with the same
arguments, a fired cue is announced ``/eos/out/event/cue/{list}/{cue}/fire`` (its label as the argument)
and ``/eos/out/active/cue/...``; all of it goes to the configured OSC UDP TX port, not the sender's.
"""

from __future__ import annotations

import json
import socket
import threading
import time

from rehearse.drivers.osc.codec import OscDecodeError, decode_message, encode_message


class _FakePeer:
    def __init__(self, name: str) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.05)
        self.port = self.sock.getsockname()[1]
        self.received: list[tuple[str, list]] = []
        self.answering = threading.Event()
        self.answering.set()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)

    def start(self):
        self._thread.start()
        return self

    def stop(self) -> None:
        """Stop for good: the socket is closed, nothing answers (a crashed or switched-off controller)."""
        self._stop.set()
        self._thread.join(5)
        self.sock.close()

    def __enter__(self):
        return self.start()

    def __exit__(self, *exc) -> None:
        if not self._stop.is_set():
            self.stop()

    def _out(self, address: str, args: list, to: tuple[str, int]) -> None:
        try:
            self.sock.sendto(encode_message(address, args), to)
        except OSError:
            pass

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                data, (host, port) = self.sock.recvfrom(65536)
            except TimeoutError:
                continue
            except OSError:
                continue
            try:
                address, args = decode_message(data)
            except OscDecodeError:
                continue
            self.received.append((address, args))
            if self.answering.is_set():
                self.handle(address, args, host, port)

    def handle(self, address: str, args: list, host: str, port: int) -> None:
        raise NotImplementedError


class FakeQLab(_FakePeer):
    """QLab 5 with one workspace: ``cues`` in one cue list, passcodes -> rights, the No Passcode row's rights."""

    VERSION = "5.5.3"

    def __init__(self, cues=("1", "2", "3"), workspace_id: str = "243ACE2D-31F6-4615-87B6-BC26ADAA7BF6",
                 passcodes: dict[str, str] | None = None, no_passcode: str = "view|edit|control") -> None:  # fmt: skip
        super().__init__("fake-qlab")
        self.cues = list(cues)
        self.workspace_id = workspace_id
        self.passcodes = passcodes or {}
        self.no_passcode = no_passcode
        self.playhead = 0  # index of the cue on standby
        self.started: list[str] = []  # cue numbers, in the order QLab started them
        self._clients: dict[str, dict] = {}  # per client IP: reply port, rights, always reply
        self._last: dict[tuple, float] = {}

    def _client(self, host: str) -> dict:
        return self._clients.setdefault(host, {"reply_port": 53001, "rights": None, "always": False})

    def _reply(self, host: str, sent: str, status: str, data=None, workspace: bool = True) -> None:
        c = self._client(host)
        body: dict = {"address": sent if not workspace or sent.startswith("/workspace/")
                      else f"/workspace/{self.workspace_id}{sent}", "status": status}  # fmt: skip
        if workspace:
            body["workspace_id"] = self.workspace_id
        if data is not None:
            body["data"] = data
        self._out("/reply" + sent, [json.dumps(body)], (host, c["reply_port"]))

    def handle(self, address: str, args: list, host: str, port: int) -> None:
        now = time.monotonic()
        key = (host, address, tuple(args))
        if now - self._last.get(key, -1.0) < 0.1:
            return  # QLab drops a message identical to one received less than ~0.1 s before
        self._last[key] = now
        c = self._client(host)
        if address == "/udpReplyPort":
            if args and isinstance(args[0], int):
                c["reply_port"] = args[0]
            return
        if address == "/alwaysReply":
            c["always"] = bool(args and args[0])
            return self._reply(host, address, "ok", workspace=False) if c["always"] else None
        if address == "/version":
            return self._reply(host, address, "ok", self.VERSION, workspace=False)
        if address == "/thump":
            return self._reply(host, address, "ok", "thump", workspace=False)
        sent, path = address, address
        if address.startswith("/workspace/"):
            parts = address.split("/", 3)
            if parts[2] != self.workspace_id:
                return self._reply(host, sent, "error", workspace=False)
            path = "/" + (parts[3] if len(parts) > 3 else "")
        if path == "/connect":
            code = str(args[0]) if args else ""
            if code and code not in self.passcodes:
                return self._reply(host, sent, "ok", "badpass")
            c["rights"] = self.passcodes[code] if code else self.no_passcode
            return self._reply(host, sent, "ok", "ok:" + c["rights"])
        rights = (c["rights"] if c["rights"] is not None else self.no_passcode).split("|")
        if path == "/thump":
            return self._reply(host, sent, "ok", "thump")
        if "control" not in rights:
            return self._reply(host, sent, "denied")
        ok = self._act(path, args)
        if ok is None:
            return self._reply(host, sent, "error")
        if c["always"]:
            self._reply(host, sent, "ok")

    def _act(self, path: str, args: list) -> bool | None:
        """Do an action; None when there is no such cue or address (an ``error`` reply)."""
        parts = path.split("/")
        if path == "/go":
            if args and isinstance(args[0], str):  # a string argument is a cue number
                if args[0] not in self.cues:
                    return None
                self.playhead = self.cues.index(args[0])
            if self.playhead >= len(self.cues):
                return True  # nothing on standby: QLab does nothing, and says nothing
            self.started.append(self.cues[self.playhead])
            self.playhead += 1
            return True
        if path in ("/stop", "/panic", "/pause", "/resume", "/hardStop"):
            return True
        if len(parts) == 3 and parts[1] == "playhead":
            if parts[2] not in self.cues:
                return None
            self.playhead = self.cues.index(parts[2])
            return True
        if len(parts) == 4 and parts[1] == "cue" and parts[3] in ("start", "stop", "load", "pause", "resume"):
            if parts[2] not in self.cues:
                return None
            if parts[3] == "start":
                self.started.append(parts[2])
            return True
        return None


class FakeEos(_FakePeer):
    """An Eos console with cue list ``cue_list`` of ``cues`` (number -> label), sending to ``tx_port``."""

    def __init__(self, tx_port: int, cues: dict[str, str] | None = None, cue_list: str = "1") -> None:
        super().__init__("fake-eos")
        self.tx_port = tx_port
        self.cues = dict(cues or {"1": "Preset", "2": "Lights up", "3": "Blackout"})
        self.cue_list = cue_list
        self.pending = 0  # index of the pending cue in cue list ``cue_list``
        self.fired: list[tuple[str, str]] = []

    def handle(self, address: str, args: list, host: str, port: int) -> None:
        to = (host, self.tx_port)  # the console's OSC UDP TX IP and port, never the sender's port
        low = address.lower()
        if low == "/eos/ping":
            return self._out("/eos/out/ping", args, to)
        parts = address.split("/")
        if len(parts) == 6 and parts[1:3] == ["eos", "cue"] and parts[5] == "fire":
            return self._fire(parts[3], parts[4], to)
        if low == "/eos/key/go_0" and (not args or args[0] == 1.0):
            numbers = list(self.cues)
            if self.pending < len(numbers):
                self._fire(self.cue_list, numbers[self.pending], to)

    def _fire(self, lst: str, cue: str, to: tuple[str, int]) -> None:
        if lst != self.cue_list or cue not in self.cues:
            return  # Eos does not answer a cue it does not have
        self.fired.append((lst, cue))
        self.pending = list(self.cues).index(cue) + 1
        self._out(f"/eos/out/event/cue/{lst}/{cue}/fire", [self.cues[cue]], to)
        self._out(f"/eos/out/active/cue/{lst}/{cue}", [0.0], to)
        self._out("/eos/out/active/cue/text", [f"{lst}/{cue} {self.cues[cue]} 0:03 0%"], to)
