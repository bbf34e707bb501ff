"""Simulated mocap studio: streams a clip's joints over OSC (the rehearse scheme or a preset), in real time.

Plain data in (joint names, local translations F x J x 3, local rotations as
quaternions F x J x 4 in w x y z, frame time in seconds) so this module knows
nothing of BVH or of :mod:`rehearse`; the caller converts a clip.

Frame k is "captured" at ``start_time + k * frame_time`` (Unix seconds) and
carries that capture time as its bundle timetag.  It leaves the sender
``latency`` seconds later plus a uniform random ``jitter`` in [0, jitter)
(send times never go backwards, as a real network path keeps order), and with
probability ``drop`` it is never sent.  The clip loops for as long as the
sender runs, so a take of any length can be recorded.

``settings.preset`` (a :class:`drivers.osc.presets.Preset`) sends the frames as
that sender would (KinectV2-OSC, OSCeleton, NatNetThree2OSC ...): then
``names`` are the stream's joint names and ``positions``/``quats`` the stream's
values (world positions for a positions-only preset).  ``settings.transport =
"tcp"`` connects to the receiver and sends SLIP-framed packets (OSC 1.1).
"""

from __future__ import annotations

import math
import multiprocessing
import multiprocessing.connection
import random
import socket
import sys
import threading
import time
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from . import BindError, bind
from .bvh_broadcast import encode_binary_frame, encode_frame
from .osc.codec import encode_message
from .osc.framing import slip_encode
from .osc.mocap import encode_frame_bundle, joint_messages
from .osc.presets import Preset, PresetEncoder


@dataclass
class SimSettings:
    """Latency and jitter in seconds, drop as a probability per frame; ``per_joint`` sends loose messages."""

    latency: float = 0.0
    jitter: float = 0.0
    drop: float = 0.0
    seed: int = 0
    per_joint: bool = False
    timetags: bool = True
    preset: Preset | None = None
    transport: str = "udp"


class _Paced:
    """What both simulated senders share: frame k captured at ``start_time + k * frame_time``, sent after the
    settings' latency and jitter (never out of order), or dropped; a thread runs ``_run``."""

    thread_name = "sim"
    frame_time: float
    settings: SimSettings

    def _init_pacing(self) -> None:
        self.sent = 0
        self.dropped = 0
        self.behind_s = 0.0  # the most a frame went out after its due time (s): the sender's own lag, not the network's
        self.start_time = math.nan
        self.error = ""
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def start(self, start_time: float | None = None) -> None:
        """Begin sending; frame 0 is captured at ``start_time`` (default: now)."""
        self.start_time = time.time() if start_time is None else start_time
        self._thread = threading.Thread(target=self._run, name=self.thread_name, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        raise NotImplementedError

    def _frames(self, before_each=None):
        """Yield (k, capture time) of each frame to send, when it is due; drops are counted, not yielded."""
        s = self.settings
        rng = random.Random(s.seed)
        last_send = -math.inf
        k = 0
        while not self._stop.is_set():
            capture = self.start_time + k * self.frame_time
            send_at = max(last_send, capture + s.latency + (rng.random() * s.jitter if s.jitter else 0.0))
            if before_each is not None:
                before_each()
            if rng.random() < s.drop:
                self.dropped += 1
                k += 1
                continue
            wait = send_at - time.time()
            if wait > 0 and self._stop.wait(wait):
                return
            self.behind_s = max(self.behind_s, -wait)  # a starved sender sends late (never drops): say how late
            last_send = send_at
            yield k, capture
            self.sent += 1
            k += 1

    def stop(self) -> None:
        """Stop sending and wait for the thread."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(5)
            self._thread = None


class SimStudio(_Paced):
    """A thread streaming ``positions``/``quats`` to ``(host, port)``; :meth:`start`, :meth:`stop`.

    ``quats`` is None for a positions-only preset (``settings.preset.space == "world"``).

    ``sent``, ``dropped`` count frames; ``start_time`` is the capture time of frame 0; ``behind_s`` is how far
    behind its own clock the sender fell (s; a starved process sends late, and numbered frames then cover less
    time than the wall clock).
    """

    thread_name = "sim-studio"

    def __init__(self, names: Sequence[str], positions: np.ndarray, quats: np.ndarray | None, frame_time: float,
                 host: str = "127.0.0.1", port: int = 9000, settings: SimSettings | None = None) -> None:
        self.names = list(names)
        self.positions = np.asarray(positions, np.float64)
        self.quats = None if quats is None else np.asarray(quats, np.float64)
        self.settings = settings or SimSettings()
        if self.positions.shape[1] != len(self.names) or (
                self.quats is not None and self.positions.shape[:2] != self.quats.shape[:2]):
            raise ValueError("positions (F x J x 3) and quats (F x J x 4) must match the joint names")
        preset = self.settings.preset
        if self.quats is None and (preset is None or preset.frames == "rehearse" or preset.space == "local"):
            raise ValueError("quats (F x J x 4) are needed: only a positions-only preset sends none")
        if not (frame_time > 0):
            raise ValueError(f"frame time must be positive, got {frame_time}")
        self.frame_time = float(frame_time)
        self.addr = (host, port)
        # compiled once: encoding a NatNet frame message by message made a starved sender fall behind its clock
        self._encoder = PresetEncoder(preset, self.names) if preset is not None and preset.frames != "rehearse" \
            else None
        self._init_pacing()

    def _connect(self) -> socket.socket:
        if self.settings.transport == "udp":
            return socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        deadline = time.monotonic() + 5.0
        while True:  # the receiver may still be starting: retry like a real sender
            try:
                sock = socket.create_connection(self.addr, timeout=1.0)
                sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)  # a frame goes now, not after an ACK
                return sock
            except OSError:
                if time.monotonic() > deadline or self._stop.wait(0.05):
                    raise

    def _quats(self, f: int) -> np.ndarray:
        """Frame ``f``'s joint quaternions (J x 4), for a format that sends them."""
        assert self.quats is not None  # the constructor refuses None unless a positions-only preset sends none
        return self.quats[f]

    def _packets(self, k: int, f: int, capture: float) -> list[bytes]:
        s = self.settings
        if self._encoder is not None and s.preset is not None:
            quats = self._quats(f) if s.preset.space == "local" else None
            return self._encoder.frame(k, self.positions[f], quats, capture - self.start_time if s.timetags else 0.0)
        if s.per_joint:
            return [encode_message("/rehearse/frame", [k], "i"), *joint_messages(self.names, self.positions[f],
                                                                                self._quats(f))]
        tt = capture if s.timetags else math.nan
        return [encode_frame_bundle(k, self.names, self.positions[f], self._quats(f), tt)]

    def _run(self) -> None:
        try:
            sock = self._connect()
        except OSError:
            self.error = f"cannot connect to {self.addr[0]}:{self.addr[1]}"
            return
        tcp = self.settings.transport == "tcp"
        frames = len(self.positions)
        try:
            for k, capture in self._frames():
                pkts = self._packets(k, k % frames, capture)
                if tcp:
                    sock.sendall(b"".join(slip_encode(p) for p in pkts))
                else:
                    for p in pkts:
                        sock.sendto(p, self.addr)
        except OSError as exc:  # the receiver went away: stop, and say why
            self.error = str(exc)
        finally:
            sock.close()


def _serve_studio(args: tuple, start_time: float, conn) -> None:
    """The child process of :class:`SimStudioProcess`: stream until told to stop, then report the counts."""
    sim = SimStudio(*args)
    sim.start(start_time)
    try:
        conn.recv()  # "stop", or EOFError when the parent went away
    except (EOFError, OSError):
        pass
    sim.stop()
    try:
        conn.send((sim.sent, sim.dropped, sim.behind_s, sim.error))
    except OSError:
        pass


class SimStudioProcess:
    """A :class:`SimStudio` in a process of its own, as a real sender is (NatNetThree2OSC, KinectV2-OSC ...).

    Same arguments, :meth:`start` and :meth:`stop`; ``sent``, ``dropped``, ``behind_s`` and ``error`` are
    the child's, known after :meth:`stop`.  Why a process: a sender thread shares the receiver's interpreter
    lock, and a NatNet frame's 64 datagrams hand that lock back and forth 64 times; on a loaded machine each
    hand-over waits for the scheduler, so sender and receiver starve each other as no real pair does.
    """

    def __init__(self, names: Sequence[str], positions: np.ndarray, quats: np.ndarray | None, frame_time: float,
                 host: str = "127.0.0.1", port: int = 9000, settings: SimSettings | None = None) -> None:
        self._args = (list(names), np.asarray(positions, np.float64),
                      None if quats is None else np.asarray(quats, np.float64), float(frame_time), host, port,
                      settings or SimSettings())
        SimStudio(*self._args)  # bad arguments are the caller's ValueError here, not a dead child
        self.frame_time = float(frame_time)
        self.sent = 0
        self.dropped = 0
        self.behind_s = 0.0
        self.error = ""
        self.start_time = math.nan
        self._proc: multiprocessing.process.BaseProcess | None = None
        self._conn: multiprocessing.connection.Connection | None = None

    def start(self, start_time: float | None = None) -> None:
        """Begin sending from a new process; frame 0 is captured at ``start_time`` (Unix s, default: now)."""
        self.start_time = time.time() if start_time is None else start_time
        # fork: the child needs no imports, so it sends on time (spawn, where fork is unsafe, imports first)
        ctx = multiprocessing.get_context("fork") if sys.platform.startswith("linux") else \
            multiprocessing.get_context("spawn")
        self._conn, child = ctx.Pipe()
        self._proc = ctx.Process(target=_serve_studio, args=(self._args, self.start_time, child), daemon=True,
                                 name="sim-studio")
        self._proc.start()
        child.close()

    def stop(self) -> None:
        """Stop sending, wait for the process and take its counts (``error`` says if it could not tell them)."""
        proc, conn = self._proc, self._conn
        if proc is None or conn is None:
            return
        self._proc = self._conn = None
        try:
            conn.send("stop")
            if conn.poll(10.0):
                self.sent, self.dropped, self.behind_s, self.error = conn.recv()
            else:
                self.error = "the simulated studio's process did not answer"
        except (EOFError, OSError) as exc:
            self.error = f"the simulated studio's process ended ({exc or 'no answer'})"
        finally:
            conn.close()
            proc.join(5)
            if proc.is_alive():
                proc.kill()
                proc.join()


class SimBvhServer(_Paced):
    """The simulated studio as an Axis Neuron BVH broadcast server: text frames of BVH channel values over TCP
    (and, with ``binary_to``, the binary variant as UDP datagrams to that address).

    ``values`` (F x C channel values of a clip, looped) go out at ``frame_time``
    to every client connected to ``(host, port)`` (``port=0`` picks one, see
    :attr:`port`), with the latency, jitter and drops of ``settings``; frame k
    is captured at ``start_time + k * frame_time``.
    """

    thread_name = "sim-bvh"

    def __init__(self, values: np.ndarray, frame_time: float, host: str = "127.0.0.1", port: int = 0,
                 settings: SimSettings | None = None, avatar: int = 0, name: str = "Avatar00",
                 binary_to: tuple[str, int] | None = None) -> None:
        self.values = np.asarray(values, np.float64)
        if self.values.ndim != 2 or not len(self.values) or not frame_time > 0:
            raise ValueError("values must be frames x channels and the frame time positive")
        self.frame_time = float(frame_time)
        self.settings = settings or SimSettings()
        self.avatar, self.name = avatar, name
        self.binary_to = binary_to  # also send each frame as the binary variant, one UDP datagram, here
        self._udp = socket.socket(socket.AF_INET, socket.SOCK_DGRAM) if binary_to else None
        self.listener = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        self.listener.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            bind(self.listener, host, port, "simulated studio (tcp)")
        except BindError:
            self.listener.close()
            raise
        self.listener.listen(4)
        self.listener.settimeout(0.0)
        self.port: int = self.listener.getsockname()[1]
        self.clients: list[socket.socket] = []
        self._init_pacing()

    def _accept(self) -> None:
        while True:
            try:
                c, _ = self.listener.accept()
            except OSError:
                return
            c.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            self.clients.append(c)

    def drop_clients(self) -> None:
        """Close every connection (a server restart, as the recorder sees it)."""
        for c in self.clients:
            c.close()
        self.clients = []

    def _run(self) -> None:
        for k, _capture in self._frames(before_each=self._accept):
            frame = self.values[k % len(self.values)]
            if self._udp is not None and self.binary_to is not None:  # both or neither
                self._udp.sendto(encode_binary_frame(self.avatar, self.name, frame), self.binary_to)
            data = encode_frame(self.avatar, self.name, frame)
            for c in list(self.clients):
                try:
                    c.sendall(data)
                except OSError:
                    self.clients.remove(c)
                    c.close()

    def stop(self) -> None:
        """Stop serving, close every connection and the port."""
        super().stop()
        self.drop_clients()
        if self._udp is not None:
            self._udp.close()
        self.listener.close()
