"""MIDI edge cases from hostile files (issue 16): zero tempo, impossible meters, duplicate tempos at one tick."""

from __future__ import annotations

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from rehearse.cli import main
from rehearse.music.midifile import MAX_METER_DENOMINATOR, MidiFileError, _meta_offsets, song_from_bytes

HEADER = 14 + 8  # MThd chunk, then the MTrk header: the first event's delta time is at byte 22


def smf(*tracks: bytes, tpb: int = 480) -> bytes:
    """A type-1 file with these track event bytes (end of track appended)."""
    out = b"MThd" + (6).to_bytes(4, "big") + (1).to_bytes(2, "big") + len(tracks).to_bytes(2, "big")
    out += tpb.to_bytes(2, "big")
    for events in tracks:
        body = events + b"\x00\xff\x2f\x00"
        out += b"MTrk" + len(body).to_bytes(4, "big") + body
    return out


def tempo(us: int, delta: bytes = b"\x00") -> bytes:
    return delta + b"\xff\x51\x03" + us.to_bytes(3, "big")


def meter(num: int, exponent: int, delta: bytes = b"\x00") -> bytes:
    return delta + b"\xff\x58\x04" + bytes([num, exponent, 24, 8])


NOTE = b"\x83\x60\x90\x3c\x40"  # a note-on a measure of 4/4 later (delta 480)
ZERO_THEN_120 = smf(tempo(0) + tempo(500000) + NOTE)  # the 45-byte file of the issue: ZeroDivisionError


def test_the_issue_file_with_a_zero_tempo_names_its_byte():
    assert len(ZERO_THEN_120) == 45
    with pytest.raises(MidiFileError) as err:
        song_from_bytes(ZERO_THEN_120, "song.mid")
    assert str(err.value) == ("song.mid: a tempo of 0 microseconds per quarter (infinitely fast; a tempo is "
                              "1 .. 16777215) at byte 23 (track 1, tick 0)")


def test_a_zero_tempo_later_in_a_second_track_names_that_event():
    data = smf(tempo(500000) + meter(3, 2), NOTE + tempo(400000) + tempo(0, b"\x60"))
    second_track = HEADER + len(tempo(500000) + meter(3, 2)) + 4 + 8
    at = second_track + len(NOTE) + len(tempo(400000)) + 1
    assert data[at:at + 2] == b"\xff\x51"
    with pytest.raises(MidiFileError, match=rf"at byte {at} \(track 2, tick 576\)$"):
        song_from_bytes(data, "song.mid")


@pytest.mark.parametrize("exponent", [9, 66, 255])
def test_an_absurd_meter_denominator_is_refused_at_its_byte(exponent):
    # exponent 66 gave "negative dimensions" from deep inside the timeline
    data = smf(tempo(500000) + meter(4, exponent) + NOTE)
    with pytest.raises(MidiFileError) as err:
        song_from_bytes(data, "song.mid")
    den = 2**exponent if exponent <= 20 else f"2^{exponent}"
    assert str(err.value) == (f"song.mid: time signature 4/{den} is not a meter (numerator 1 .. 255, denominator "
                              f"1 .. {MAX_METER_DENOMINATOR}) at byte {HEADER + 7 + 1} (track 1, tick 0)")


def test_a_zero_numerator_is_refused_and_a_meter_override_ignores_the_file_signatures():
    data = smf(meter(0, 2) + NOTE)
    with pytest.raises(MidiFileError, match=r"time signature 0/4 is not a meter .* at byte 23"):
        song_from_bytes(data, "song.mid")
    assert song_from_bytes(data, "song.mid", meter=(7, 8)).tempo_map.meters[0].text == "7/8"


@pytest.mark.parametrize("exponent", [0, 3, 8])
def test_real_denominators_up_to_256_read(exponent):
    tm = song_from_bytes(smf(meter(5, exponent) + NOTE)).tempo_map
    assert (tm.meters[0].numerator, tm.meters[0].denominator) == (5, 2**exponent)


def test_two_tempos_at_one_tick_the_last_wins_with_a_warning():
    tm = song_from_bytes(smf(tempo(600000) + tempo(500000) + NOTE), "song.mid").tempo_map
    assert [t.us_per_quarter for t in tm.tempos] == [500000.0]
    assert any("two tempos at tick 0" in w and "120.000 bpm, wins" in w for w in tm.warnings)


def test_the_cli_gives_one_line_and_exit_2(tmp_path, capsys):
    path = tmp_path / "zero.mid"
    path.write_bytes(ZERO_THEN_120)
    assert main(["timeline", str(path)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "Traceback" not in err
    assert f"{path}: a tempo of 0 microseconds per quarter" in err and "at byte 23" in err


def test_meta_offsets_follow_running_status_and_sysex():
    events = b"\x00\x90\x3c\x40" + b"\x10\x3e\x40" + b"\x00\xc0\x05" + b"\x00\xf0\x03\x01\x02\xf7" + tempo(1) + tempo(2)
    data = smf(events)
    first = HEADER + len(events) - 2 * len(tempo(1)) + 1
    assert _meta_offsets(data, HEADER, len(events) + 4, 0x51) == [first, first + 7]
    assert _meta_offsets(data, HEADER, len(events) + 4, 0x2F) == [HEADER + len(events) + 1]


@settings(max_examples=200, deadline=2000)
@given(us=st.integers(0, 2**24 - 1), num=st.integers(0, 255), exponent=st.integers(0, 255),
       order=st.permutations([0, 1, 2]), deltas=st.lists(st.integers(0, 127), min_size=3, max_size=3))
def test_any_tempo_and_meter_values_read_or_name_their_event(us, num, exponent, order, deltas):
    parts = [tempo(us, bytes([deltas[0]])), meter(num, exponent, bytes([deltas[1]])), tempo(500000, bytes([deltas[2]]))]
    data = smf(b"".join(parts[i] for i in order) + NOTE)
    try:
        tm = song_from_bytes(data, "fuzz.mid").tempo_map
    except MidiFileError as exc:
        assert us == 0 or num == 0 or exponent > 8, str(exc)
        assert str(exc).startswith("fuzz.mid: ") and "\n" not in str(exc)
        if "unreadable MIDI data near byte" in str(exc):  # mido's own refusal of some huge exponents
            assert exponent > 8
            return
        assert "(track 1, tick " in str(exc)
        at = int(str(exc).split(" at byte ")[1].split()[0])
        assert data[at] == 0xFF and data[at + 1] in (0x51, 0x58)
        return
    assert us > 0 and num > 0 and exponent <= 8
    assert tm.measure_count >= 1 and all(t.us_per_quarter > 0 for t in tm.tempos)
