"""Standard MIDI Files in and out: the song's conductor information as a TempoMap.

Parsing is mido's; this module decides what the events mean for the timeline
(merging tracks, defaults, conflicts, text decoding) and turns every failure
into one :class:`MidiFileError` that names the file and the byte offset.

Edge cases: a tempo of 0 microseconds per quarter (infinitely fast) and a time
signature whose denominator is not 1 .. :data:`MAX_METER_DENOMINATOR` (exponent
0 .. 8) or whose numerator is 0 are refused as :class:`MidiFileError` naming the
byte of the event, its track and tick; two different tempos (or meters) at one
tick: the last one in file order wins, with a warning.
"""

from __future__ import annotations

import io
import os
from dataclasses import dataclass, field
from pathlib import Path

import mido

from .timeline import Marker, TempoMap, TimelineError, default_grouping

MAX_MIDI_BYTES = 16 * 1024 * 1024  # the largest real songs are a few MB; mido needs ~1 s per MB
MAX_METER_DENOMINATOR = 256  # 2**8, as the timeline's meters (parse_meter); 2**66 is no meter
GROUPING_PREFIX = "rehearse:grouping "
SUGGESTION_PREFIX = "suggestion: "  # a section change found in a recording travels as a marker with this prefix


class MidiFileError(TimelineError):
    """A MIDI file that cannot be read as a song: names the file and the byte offset."""


def decode_text(text: str) -> str:
    """Meta text as written: UTF-8 where it is valid UTF-8, Latin-1 otherwise; NULs stripped.

    mido hands meta text over decoded as Latin-1, which maps every byte to one
    character, so encoding it back recovers the file's bytes exactly.
    """
    raw = text.encode("latin-1", errors="replace")
    try:
        out = raw.decode("utf-8")
    except UnicodeDecodeError:
        out = raw.decode("latin-1")
    return out.replace("\x00", "").strip()


@dataclass(frozen=True)
class SongFile:
    """What a MIDI file holds for rehearse: its timeline, format and track names."""

    tempo_map: TempoMap
    midi_type: int
    track_names: tuple[str, ...]
    has_meter_event: bool


def scan_chunks(data: bytes, name: str) -> tuple[list[tuple[bytes, int, int]], int]:
    """(type, offset of data, declared length) of the header and each chunk up to the last declared track.

    Walking the chunk headers first lets a damaged file be described exactly
    (which chunk, where it starts, how much is missing) before mido parses it.
    Bytes after the last declared track are ignored, as players do; their
    count is returned.
    """
    if len(data) < 14:
        raise MidiFileError(f"{name}: truncated at byte {len(data)}: the MThd header needs 14 bytes")
    declared = int.from_bytes(data[10:12], "big")
    chunks: list[tuple[bytes, int, int]] = []  # (chunk type, offset of its data, length in bytes)
    tracks = 0
    pos = 0
    while pos < len(data) and (not chunks or tracks < declared):
        if len(data) - pos < 8:
            raise MidiFileError(f"{name}: truncated at byte {len(data)}: {len(data) - pos} stray bytes where the "
                                f"header of track {tracks + 1} of {declared} (8 bytes) should start")
        kind = data[pos:pos + 4]
        length = int.from_bytes(data[pos + 4:pos + 8], "big")
        start = pos + 8
        if start + length > len(data):
            label = kind.decode("latin-1") if kind.isalnum() else kind.hex()
            raise MidiFileError(
                f"{name}: truncated at byte {len(data)}: chunk {len(chunks)} ('{label}' at byte {pos}) declares "
                f"{length} bytes but only {len(data) - start} remain"
            )
        chunks.append((kind, start, length))
        tracks += kind == b"MTrk"
        pos = start + length
    if tracks < declared:
        raise MidiFileError(f"{name}: truncated at byte {len(data)}: the header (byte 10) declares {declared} "
                            f"tracks but the file holds {tracks}")
    return chunks, len(data) - pos


def _read_mido(data: bytes, name: str) -> mido.MidiFile:
    buf = io.BytesIO(data)
    try:
        return mido.MidiFile(file=buf, clip=True)
    except EOFError:
        raise MidiFileError(f"{name}: truncated at byte {buf.tell()} of {len(data)}: the file ends inside a chunk") from None
    except Exception as exc:  # mido raises many kinds for damaged data
        reason = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise MidiFileError(f"{name}: unreadable MIDI data near byte {buf.tell()}: {reason}") from None


def _meta_offsets(data: bytes, start: int, length: int, meta_type: int) -> list[int]:
    """Byte offsets of the FF ``meta_type`` events of one track chunk, in order.

    mido gives messages without positions; this walks the events the way a reader
    does (delta time, running status, meta and sysex lengths), and stops where the
    data stops making sense, so the list may be short for a damaged track."""
    out: list[int] = []
    pos, end, running = start, start + length, 0

    def varlen(p: int) -> tuple[int, int]:
        n = 0
        for _ in range(4):
            if p >= end:
                break
            n = (n << 7) | (data[p] & 0x7F)
            p += 1
            if not data[p - 1] & 0x80:
                break
        return n, p

    while pos < end:
        _, pos = varlen(pos)  # delta time
        if pos >= end:
            break
        status = data[pos]
        if status == 0xFF:
            if pos + 1 >= end:
                break
            if data[pos + 1] == meta_type:
                out.append(pos)
            n, pos = varlen(pos + 2)
            pos += n
        elif status in (0xF0, 0xF7):
            n, pos = varlen(pos + 1)
            pos += n
        elif status >= 0xF0:
            break  # not an event a file holds: the walk has lost its place
        else:
            if status & 0x80:
                running, pos = status, pos + 1
            elif not running:
                break
            pos += 1 if running & 0xF0 in (0xC0, 0xD0) else 2
    return out


def _event_error(name: str, data: bytes, track_chunks: list[tuple[int, int]], track: int, meta_type: int,
                 nth: int, tick: int, what: str) -> MidiFileError:
    """A MidiFileError for the ``nth`` (1-based) FF ``meta_type`` event of track ``track`` (0-based), at its byte."""
    where = f"in track {track + 1}"
    if track < len(track_chunks):
        start, length = track_chunks[track]
        offsets = _meta_offsets(data, start, length, meta_type)
        where = f"at byte {offsets[nth - 1]}" if nth <= len(offsets) else f"in the track at byte {start - 8}"
        where += f" (track {track + 1}, tick {tick})"
    return MidiFileError(f"{name}: {what} {where}")


def song_from_bytes(data: bytes, name: str = "<bytes>", meter: tuple[int, int] | None = None,
                    grouping: tuple[int, ...] = ()) -> SongFile:
    """Read a Standard MIDI File's bytes (type 0 or 1) into a :class:`SongFile`.

    ``meter`` replaces every time signature in the file (for songs such as a
    7/8 click that carry no FF 58 event); ``grouping`` sets how its beats pulse.
    A zero tempo or an impossible time signature is a :class:`MidiFileError` at its byte;
    two tempos at one tick: the last wins, with a warning (see the module notes).
    """
    mid, chunks = _song_midi(data, name)
    track_chunks = [(start, length) for kind, start, length in chunks if kind == b"MTrk"]
    c = _Conductor()
    for number, track in enumerate(mid.tracks):
        _read_track(c, number, track, data, name, track_chunks, meter)
    warnings: list[str] = []
    has_meter = bool(c.meters)
    if meter is not None:
        meters = [(0, meter[0], meter[1], grouping)]
    else:
        meters = [(t, n, d, c.groupings.get(t, ())) for t, n, d, _ in c.meters]
        if not has_meter:
            warnings.append(f"{name}: no time signature (FF 58) event: reading it as 4/4; "
                            "pass --meter A/B if the song is in another meter")
    try:
        tm = TempoMap.from_events(mid.ticks_per_beat, c.tempos, meters, c.markers, c.end_tick, 0.0, source=str(name),
                                  warnings=warnings)
    except TimelineError as exc:
        raise MidiFileError(f"{name}: {exc}") from None
    return SongFile(tm, mid.type, tuple(c.names), has_meter)


def _song_midi(data: bytes, name: str) -> tuple[mido.MidiFile, list[tuple[bytes, int, int]]]:
    """mido's reading of a song's bytes and the file's chunks (kind, start, length), once it is one timeline
    (type 0 or 1) in ticks per quarter note; MidiFileError saying what it is otherwise."""
    if len(data) > MAX_MIDI_BYTES:
        raise MidiFileError(f"{name}: {len(data)} bytes is larger than any song ({MAX_MIDI_BYTES} bytes at most)")
    if data[:4] != b"MThd":
        raise MidiFileError(f"{name}: not a Standard MIDI File (no 'MThd' header at byte 0)")
    chunks, _trailing = scan_chunks(data, name)
    mid = _read_mido(data, name)
    if mid.type == 2:
        raise MidiFileError(f"{name}: MIDI type 2 (independent sequences) has no single timeline; "
                            "export the song as type 0 or 1")
    if mid.type not in (0, 1):
        raise MidiFileError(f"{name}: unknown MIDI file type {mid.type} at byte 8 (expected 0 or 1)")
    if mid.ticks_per_beat <= 0:
        raise MidiFileError(f"{name}: SMPTE time division at byte 12 is not supported; "
                            "export with ticks per quarter note")
    return mid, chunks


@dataclass
class _Conductor:
    """The conductor events of every track of a MIDI file, gathered in file order (ticks)."""

    tempos: list[tuple[int, float]] = field(default_factory=list)  # (tick, microseconds per quarter)
    meters: list[tuple[int, int, int, tuple[int, ...]]] = field(default_factory=list)  # (tick, num, den, ())
    markers: list[Marker] = field(default_factory=list)
    names: list[str] = field(default_factory=list)  # each track's name ("" for none)
    groupings: dict[int, tuple[int, ...]] = field(default_factory=dict)  # tick -> our grouping text event's
    end_tick: int = 0


def _read_track(c: _Conductor, number: int, track: mido.MidiTrack, data: bytes, name: str,
                track_chunks: list[tuple[int, int]], meter: tuple[int, int] | None) -> None:
    """Gather track ``number``'s conductor events into ``c``; a zero tempo or (unless ``meter`` replaces them)
    an impossible time signature is a MidiFileError at its byte of ``data``."""
    tick = 0
    track_name = ""
    seen = {"set_tempo": 0, "time_signature": 0}  # events of each kind so far, to find one's byte
    for msg in track:
        tick += msg.time
        if msg.type in seen:
            seen[msg.type] += 1
        if msg.type == "set_tempo":
            if msg.tempo <= 0:
                raise _event_error(name, data, track_chunks, number, 0x51, seen["set_tempo"], tick,
                                   "a tempo of 0 microseconds per quarter (infinitely fast; "
                                   "a tempo is 1 .. 16777215)")
            c.tempos.append((tick, float(msg.tempo)))
        elif msg.type == "time_signature":
            bad = not (1 <= msg.numerator and 1 <= msg.denominator <= MAX_METER_DENOMINATOR)
            if bad and meter is None:  # (a --meter replaces the file's signatures: theirs do not matter)
                den = msg.denominator if msg.denominator <= 2**20 else f"2^{msg.denominator.bit_length() - 1}"
                raise _event_error(name, data, track_chunks, number, 0x58, seen["time_signature"], tick,
                                   f"time signature {msg.numerator}/{den} is not a meter (numerator "
                                   f"1 .. 255, denominator 1 .. {MAX_METER_DENOMINATOR})")
            c.meters.append((tick, msg.numerator, msg.denominator, ()))
        elif msg.type == "track_name" and not track_name:
            track_name = decode_text(msg.name)
        else:
            _read_text_event(c, msg, tick)
    c.end_tick = max(c.end_tick, tick)
    c.names.append(track_name)


def _read_text_event(c: _Conductor, msg: mido.Message | mido.MetaMessage, tick: int) -> None:
    """A marker, a cue or our grouping text event into ``c`` (any other event: nothing)."""
    if msg.type == "marker":
        text = decode_text(msg.text)
        if text.startswith(SUGGESTION_PREFIX):
            c.markers.append(Marker("suggestion", text[len(SUGGESTION_PREFIX):], tick))
        else:
            c.markers.append(Marker("marker", text, tick))
    elif msg.type == "cue_marker":
        c.markers.append(Marker("cue", decode_text(msg.text), tick))
    elif msg.type == "text" and msg.text.startswith(GROUPING_PREFIX):
        try:
            c.groupings[tick] = tuple(int(g) for g in msg.text[len(GROUPING_PREFIX):].split("+"))
        except ValueError:
            pass


def read_song(path: str | os.PathLike, meter: tuple[int, int] | None = None, grouping: tuple[int, ...] = ()) -> SongFile:
    """Read a MIDI file from disk; see :func:`song_from_bytes`."""
    p = Path(path)
    try:
        size = p.stat().st_size
        if size > MAX_MIDI_BYTES:
            raise MidiFileError(f"{p}: {size} bytes is larger than any song ({MAX_MIDI_BYTES} bytes at most)")
        data = p.read_bytes()
    except OSError as exc:
        raise MidiFileError(f"{p}: cannot read: {exc.strerror or exc}") from None
    return song_from_bytes(data, str(p), meter, grouping)


def read_tempo_map(path: str | os.PathLike, meter: tuple[int, int] | None = None,
                   grouping: tuple[int, ...] = ()) -> TempoMap:
    """The TempoMap of a MIDI file (type 0 or 1): tempo, meter and markers merged from all tracks.

    ``meter`` (numerator, denominator) overrides the file's time signatures; ``grouping`` splits
    a measure into pulses of that many beats (e.g. ``(2, 2, 3)`` for 7/8).  MidiFileError on a
    damaged file."""
    return read_song(path, meter, grouping).tempo_map


def quantized_for_midi(tm: TempoMap) -> TempoMap:
    """The same map with every tempo in whole microseconds per quarter, as a MIDI file stores it."""
    tempos = [(t.tick, float(round(t.us_per_quarter))) for t in tm.tempos]
    if all(t.us_per_quarter == us for t, (_, us) in zip(tm.tempos, tempos)):
        return tm
    return TempoMap.from_events(tm.ticks_per_beat, tempos, [(m.tick, m.numerator, m.denominator, m.grouping)
                                for m in tm.meters], tm.markers, tm.end_tick, tm.offset_s, tm.source, tm.warnings)


def conductor_bytes(tm: TempoMap, track_name: str = "Conductor (rehearse)") -> bytes:
    """A type-1 MIDI file with one conductor track: tempo, meter, markers, end of track.

    Tempos are written in whole microseconds per quarter (the SMF's resolution);
    meter groupings that differ from the default travel as text events
    (``rehearse:grouping 2+2+3``) that other programs ignore.
    """
    events: list[tuple[int, int, mido.MetaMessage]] = []
    for t in tm.tempos:
        events.append((t.tick, 0, mido.MetaMessage("set_tempo", tempo=int(round(t.us_per_quarter)))))
    for m in tm.meters:
        events.append((m.tick, 1, mido.MetaMessage("time_signature", numerator=m.numerator, denominator=m.denominator,
                                                   clocks_per_click=24, notated_32nd_notes_per_beat=8)))
        if m.grouping != default_grouping(m.numerator, m.denominator):
            text = GROUPING_PREFIX + "+".join(map(str, m.grouping))
            events.append((m.tick, 2, mido.MetaMessage("text", text=text)))
    for k in tm.markers:
        # Encode as UTF-8 bytes carried through mido's Latin-1 text path.
        label = SUGGESTION_PREFIX + k.text if k.kind == "suggestion" else k.text
        text = label.encode("utf-8").decode("latin-1")
        kind = "cue_marker" if k.kind == "cue" else "marker"
        events.append((k.tick, 3, mido.MetaMessage(kind, text=text)))
    events.sort(key=lambda e: (e[0], e[1]))
    track = mido.MidiTrack()
    track.append(mido.MetaMessage("track_name", name=track_name))
    now = 0
    for tick, _, msg in events:
        track.append(msg.copy(time=tick - now))
        now = tick
    track.append(mido.MetaMessage("end_of_track", time=max(0, tm.end_tick - now)))
    mid = mido.MidiFile(type=1, ticks_per_beat=tm.ticks_per_beat)
    mid.tracks.append(track)
    buf = io.BytesIO()
    mid.save(file=buf)
    return buf.getvalue()
