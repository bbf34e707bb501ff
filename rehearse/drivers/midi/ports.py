"""MIDI ports: python-rtmidi (ALSA or JACK) in the MIDI client ``rehearse``, MSC out, and timed events out.

Every port belongs to the client :data:`CLIENT_NAME`: a virtual port is ``rehearse:NAME``;
a port connected to a device's port is ``rehearse:<the output's name>`` (``rehearse:eco-msc``,
not rtmidi's default ``RtMidiOut Client:...``), so a patchbay shows who is talking.
:func:`open_output` / :func:`open_input` open raw ports; :class:`TimedInput` reads one on its
own thread with the transport's timestamps; :class:`MscOut` sends MSC and :class:`ScheduledOut`
sends ``(t, bytes)`` events at their times (the recording's click and clock).
"""

from __future__ import annotations

import ctypes
import ctypes.util
import threading
import time

import mido
import rtmidi

from .. import Health, Port, set_realtime
from .messages import MidiError
from .msc import MscMessage, encode_msc


def split_api(port: str) -> tuple[str | None, str]:
    """``jack/NAME`` or ``alsa/NAME`` as (api, NAME); any other port name as (None, name)."""
    api, sep, name = port.partition("/")
    return (api, name) if sep and api in ("jack", "alsa") else (None, port)


def backend(api: str | None = None):
    """A mido backend: ``api`` 'jack' or 'alsa' picks rtmidi's UNIX_JACK or LINUX_ALSA."""
    if api is None:
        return mido
    name = {"jack": "UNIX_JACK", "alsa": "LINUX_ALSA"}.get(api.lower(), api)
    return mido.Backend(f"mido.backends.rtmidi/{name}")


CLIENT_NAME = "rehearse"  # the MIDI client every port of ours belongs to (JACK / ALSA sequencer client name)


def _rtmidi_api(api: str | None):
    apis = {"jack": rtmidi.API_UNIX_JACK, "alsa": rtmidi.API_LINUX_ALSA, None: rtmidi.API_UNSPECIFIED}
    key = api.lower() if api else None
    if key not in apis:
        raise MidiError(f"MIDI API {api!r}: expected jack or alsa")
    return apis[key]


def _open_rt(rt, name: str, virtual: bool, own_name: str, what: str) -> str:
    """Open ``rt`` (an rtmidi MidiIn/MidiOut of client :data:`CLIENT_NAME`): a virtual port called ``name``,
    or our port ``own_name`` connected to the existing port ``name`` (exact, else the only one containing it).
    Returns the name of the port connected to (``name`` itself when virtual)."""
    if virtual:
        rt.open_virtual_port(name)
        return name
    names = rt.get_ports()
    match = [i for i, n in enumerate(names) if n == name] or [i for i, n in enumerate(names) if name in n]
    if len(match) != 1:
        found = "several match" if match else "not found"
        raise MidiError(f"MIDI {what} {name!r}: {found} (have: {', '.join(names) or 'none'})")
    rt.open_port(match[0], name=own_name)
    return names[match[0]]


class RtMidiOutput(Port):
    """A MIDI output port of client ``rehearse``: python-rtmidi underneath, mido's ``send``/``close`` on top.

    mido's own rtmidi backend names the client "RtMidiOut Client" and the port after nothing of ours
    unless it is virtual (its ``client_name`` makes every port virtual), so ports are opened here."""

    def __init__(self, name: str, api: str | None = None, virtual: bool = False, own_name: str | None = None) -> None:
        try:
            self._rt = rtmidi.MidiOut(_rtmidi_api(api), name=CLIENT_NAME)
            self.name = _open_rt(self._rt, name, virtual, own_name or name, "output")
        except rtmidi.RtMidiError as exc:
            raise MidiError(f"MIDI output {name!r}: {exc}") from exc
        self.closed = False

    def send(self, msg) -> None:
        """Send a mido Message (its bytes, sysex included)."""
        self._rt.send_message(msg.bytes())

    def close(self) -> None:
        if not self.closed:
            self.closed = True
            self._rt.close_port()
            self._rt.delete()


class RtMidiInput(Port):
    """A MIDI input port of client ``rehearse`` calling ``callback(raw_bytes, monotonic_t)`` per message."""

    def __init__(self, name: str, callback, api: str | None = None, virtual: bool = False,
                 own_name: str | None = None) -> None:  # fmt: skip
        try:
            self._rt = rtmidi.MidiIn(_rtmidi_api(api), name=CLIENT_NAME)
            self._rt.ignore_types(sysex=False, timing=False, active_sense=True)
            self._rt.set_callback(lambda event, _data: callback(bytes(event[0]), time.monotonic()))
            self.name = _open_rt(self._rt, name, virtual, own_name or name, "input")
        except rtmidi.RtMidiError as exc:
            raise MidiError(f"MIDI input {name!r}: {exc}") from exc
        self.closed = False

    def close(self) -> None:
        if not self.closed:
            self.closed = True
            self._rt.cancel_callback()
            self._rt.close_port()
            self._rt.delete()


def open_output(name: str, api: str | None = None, virtual: bool = False, own_name: str | None = None):
    """A MIDI output of client ``rehearse``: a new virtual port ``name``, or our port ``own_name`` (default
    ``name``) connected to the existing port ``name``.  ``send(mido.Message)`` and ``close()``."""
    try:
        return RtMidiOutput(name, api, virtual, own_name)
    except MidiError:
        raise
    except Exception as exc:  # noqa: BLE001 - rtmidi raises its own families; report them as ours
        raise MidiError(f"MIDI output {name!r}: {exc}") from exc


def open_input(name: str, callback, api: str | None = None, virtual: bool = False, own_name: str | None = None):
    """A MIDI input of client ``rehearse`` calling ``callback(raw_bytes, monotonic_t)`` for every message
    (a virtual port ``name``, or our port ``own_name`` connected to the existing port ``name``)."""
    try:
        return RtMidiInput(name, callback, api, virtual, own_name)
    except MidiError:
        raise
    except Exception as exc:  # noqa: BLE001
        raise MidiError(f"MIDI input {name!r}: {exc}") from exc


def jack_period_s() -> float | None:
    """The running JACK server's period (buffer size / sample rate, seconds), or None without one.

    Asked through a short-lived client of our own (libjack by ctypes): rtmidi does not expose its client.
    The server is the one ``JACK_DEFAULT_SERVER`` names, as for rtmidi.
    """
    try:
        lib = ctypes.CDLL(ctypes.util.find_library("jack") or "libjack.so.0")
    except OSError:
        return None
    lib.jack_client_open.restype = ctypes.c_void_p
    lib.jack_client_open.argtypes = [ctypes.c_char_p, ctypes.c_int, ctypes.POINTER(ctypes.c_int)]
    for f in ("jack_get_buffer_size", "jack_get_sample_rate", "jack_client_close"):
        getattr(lib, f).argtypes = [ctypes.c_void_p]
    lib.jack_get_buffer_size.restype = lib.jack_get_sample_rate.restype = ctypes.c_uint32
    status = ctypes.c_int(0)
    client = lib.jack_client_open(b"rehearse-period", 0x01 | 0x02, ctypes.byref(status))  # JackNoStartServer | JackUseExactName
    if not client:
        client = lib.jack_client_open(b"rehearse-period", 0x01, ctypes.byref(status))
    if not client:
        return None
    try:
        frames, rate = lib.jack_get_buffer_size(client), lib.jack_get_sample_rate(client)
    finally:
        lib.jack_client_close(client)
    return frames / rate if frames and rate else None


class TimedInput(Port):
    """A MIDI input read by our own thread, timestamped from the MIDI transport's clock.

    rtmidi would run a Python callback inside JACK's process thread, where
    waiting for the GIL makes JACK miss its cycle; instead rtmidi queues the
    messages with their delta times (taken from JACK's frame clock / ALSA's
    queue), and this thread rebuilds arrival times from those deltas,
    anchored to ``time.monotonic`` and never later than the moment it read
    them.  ``callback(raw_bytes, t)`` gets every message, clock bytes included.

    ``quantum_s``: how finely the stamps resolve time.  rtmidi's JACK input
    stamps events at the process cycle that delivers them (not at their frame
    offset), so through JACK it is the server's period; 0 for ALSA.  Clock
    decoders use it to undo the mean half-period delay (see ClockDecoder).
    """

    def __init__(self, name: str, callback, api: str | None = None, virtual: bool = True, poll_s: float = 0.0005,
                 own_name: str | None = None) -> None:  # fmt: skip
        try:
            self._rt = rtmidi.MidiIn(_rtmidi_api(api), name=CLIENT_NAME)
            _open_rt(self._rt, name, virtual, own_name or name, "input")
        except rtmidi.RtMidiError as exc:
            raise MidiError(f"MIDI input {name!r}: {exc}") from exc
        self._rt.ignore_types(sysex=False, timing=False, active_sense=True)
        self.quantum_s = (jack_period_s() or 0.0) if self._rt.get_current_api() == rtmidi.API_UNIX_JACK else 0.0
        self.callback = callback
        self.poll_s = poll_s
        self._stop = threading.Event()
        self._t: float | None = None
        self._thread = threading.Thread(target=self._run, name=f"midi-in {name}", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        set_realtime(25)  # above the cue scheduler: a clock tick read late is a cue fired late
        while not self._stop.is_set():
            got = self._rt.get_message()
            if got is None:
                time.sleep(self.poll_s)
                continue
            data, delta = got
            now = time.monotonic()
            t = now if self._t is None else self._t + delta
            if t > now or now - t > 0.05:
                t = now  # the transport's clock ran ahead of ours, or we fell far behind: re-anchor
            self._t = t
            try:
                self.callback(bytes(data), t)
            except Exception:  # noqa: BLE001 - a bad consumer must not kill the reader
                pass

    def close(self) -> None:
        self._stop.set()
        self._thread.join(2.0)
        self._rt.close_port()
        del self._rt


class MscOut(Port):
    """Send MSC commands to a MIDI output port; a failing port is reported and reopened on the next send."""

    def __init__(self, port_name: str, api: str | None = None, virtual: bool = False, name: str = "msc") -> None:
        self.port_name, self.api, self.virtual = port_name, api, virtual
        self.health = Health(name)
        self._port = None
        self._lock = threading.Lock()

    def start(self) -> MscOut:
        try:
            # our port carries the output's name ("rehearse:eco-msc"), virtual or connected to a device's port
            self._port = open_output(self.port_name, self.api, self.virtual, own_name=self.health.name)
            self.health.set("ok", self.port_name)
        except MidiError as exc:
            self.health.set("down", str(exc))
        return self

    def send(self, msg: MscMessage) -> bytes:
        """Encode and send; returns the bytes (sent or not, so the log can show them)."""
        raw = encode_msc(msg)
        with self._lock:
            if self._port is None:
                self.start()
            if self._port is None:
                self.health.errors += 1
                return raw
            try:
                self._port.send(mido.Message("sysex", data=raw[1:-1]))
                self.health.sent += 1
            except Exception as exc:  # noqa: BLE001
                self.health.errors += 1
                self.health.set("down", str(exc))
                self._port = None
        return raw

    def close(self) -> None:
        if self._port is not None:
            self._port.close()
            self._port = None
        self.health.set("off", "closed")


class ScheduledOut(Port):
    """Sends ``(t, bytes)`` events at their times (``clock()`` seconds, default Unix time) from its own thread.

    ``send`` is the transport (e.g. a mido port's bytes sender, or a list's
    append for a simulated device).  ``sent`` records ``(t_actual, bytes)``;
    ``late_s`` the worst lateness.  Events already past when :meth:`start` runs
    are sent at once, in order (a click never skips a beat silently).
    """

    def __init__(self, send, events, clock=time.time, name: str = "midi-out") -> None:
        self._send = send
        self.events = sorted(events, key=lambda e: e[0])
        self.clock = clock
        self.sent: list[tuple[float, bytes]] = []
        self.late_s = 0.0
        self.errors = 0
        self.health = Health(name)
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def start(self) -> ScheduledOut:
        self._thread = threading.Thread(target=self._run, name=self.health.name, daemon=True)
        self._thread.start()
        self.health.set("ok", f"{len(self.events)} events scheduled")
        return self

    def _run(self) -> None:
        set_realtime(20)  # a click heard late is a dancer out of time
        for t, msg in self.events:
            while True:
                wait = t - self.clock()
                if wait <= 0 or self._stop.is_set():
                    break
                if self._stop.wait(min(wait, 0.002) if wait < 0.004 else wait - 0.002):
                    return
            if self._stop.is_set():
                return
            now = self.clock()
            try:
                self._send(msg)
            except Exception as exc:  # noqa: BLE001 - a port gone must not kill the recording
                self.errors += 1
                self.health.set("down", str(exc))
                continue
            self.sent.append((now, msg))
            self.health.sent += 1
            self.late_s = max(self.late_s, now - t)

    def wait(self, timeout: float | None = None) -> bool:
        """Wait until every event is sent; False on timeout."""
        if self._thread is None:
            return True
        self._thread.join(timeout)
        return not self._thread.is_alive()

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(2.0)
        self.health.set("off", "closed")


def open_bytes_output(name: str, api: str | None = None, virtual: bool = True):
    """A MIDI output and a function sending raw bytes on it: ``(port, send)``."""
    port = open_output(name, api, virtual)
    return port, lambda msg: port.send(mido.Message.from_bytes(list(msg)))


__all__ = ["CLIENT_NAME", "MscOut", "RtMidiInput", "RtMidiOutput", "ScheduledOut", "TimedInput", "backend",
           "jack_period_s", "open_bytes_output", "open_input", "open_output", "split_api"]
