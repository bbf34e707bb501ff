"""Cues chasing external clocks: MIDI clock (24 ppqn, SPP) and MTC (quarter frames, offset), in real time,
and MIDI clock arriving through JACK.  Timing figures proper are bench/cues.py's; here: they fire, in order,
near their beats."""

from __future__ import annotations

import json
import random
import subprocess
import time

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from rehearse.cues import CueError
from rehearse.cues.clocks import InternalClock, MidiClockSource, MtcSource, parse_clock
from rehearse.cues.outputs import parse_outputs
from rehearse.cues.player import Player
from rehearse.drivers.midi import encode_quarter_frames
from rehearse.music.timeline import TempoMap
from rehearse.show.cues import cues_from_json, parse_cues
from tests.conftest import require_program
from tests.drivers.peers import Jackd, wait_for

TM = TempoMap.constant(240, measures=16)  # a beat per 0.25 s


def beat_cues(n: int, first_measure: int = 1):
    return parse_cues([{"number": str(k + 1), "trigger": {"type": "at", "measure": first_measure + k // 4, "beat": 1 + k % 4}} for k in range(n)])


def send_clock(feed, t0: float, period: float, ticks: int, jitter_s: float = 0.001, start: bytes = b"\xfa") -> None:
    rnd = random.Random(3)
    time.sleep(max(0.0, t0 - time.monotonic()))
    feed(start)
    for i in range(1, ticks + 1):
        t = t0 + i * period + rnd.uniform(-jitter_s, jitter_s)
        time.sleep(max(0.0, t - time.monotonic()))
        feed(b"\xf8")


def test_internal_clock_rate_and_locate():
    c = InternalClock()
    c.locate(10.0, t=100.0)
    c.start(t=100.0)
    assert c.now(101.0) == 11.0 and c.wall_at(12.0) == 102.0
    c.set_rate(2.0, t=101.0)
    assert c.now(102.0) == 13.0
    c.stop(t=103.0)
    assert c.now(200.0) == 15.0 and c.wall_at(16.0) is None
    with pytest.raises(CueError):
        c.set_rate(0)
    assert isinstance(parse_clock("midi:jack/clock in", TM), MidiClockSource)
    with pytest.raises(CueError):
        parse_clock("smpte", TM)


def test_cues_chase_a_jittery_midi_clock():
    src = MidiClockSource(TM)
    p = Player(beat_cues(8, first_measure=2), TM, src, parse_outputs(["dmx=sim"]), min_go_interval_s=0)
    p.start()
    period = 0.25 / 24
    t0 = time.monotonic() + 0.1
    try:
        send_clock(lambda b: src.feed(b, time.monotonic()), t0, period, 24 * 4 * 3 + 12)
        assert p.wait_idle(1)
    finally:
        p.close()
    assert [r.number for r in p.log] == [str(k) for k in range(1, 9)]
    for r in p.log:
        ideal = t0 + 1.0 + 0.25 * (int(r.number) - 1)
        assert abs(p._t_start + r.fired_s - ideal) < 0.015


def test_song_position_pointer_locates_before_continue():
    src = MidiClockSource(TM)
    p = Player(beat_cues(12), TM, src, parse_outputs(["dmx=sim"]), min_go_interval_s=0)
    p.start()
    try:
        src.feed(bytes([0xF2, 8 * 4, 0]), time.monotonic())  # SPP: 32 sixteenths = 8 quarters = measure 3
        assert src.decoder.located_quarters == 8.0
        t0 = time.monotonic() + 0.05
        send_clock(lambda b: src.feed(b, time.monotonic()), t0, 0.25 / 24, 24 + 6, start=b"\xfb")
        p.wait_idle(0.5)
    finally:
        p.close()
    fired = [r.number for r in p.log]
    # measure 3 beat 1 (cue 9) and beat 2 (cue 10) come after the locate; the earlier cues are never reached
    assert fired[:2] == ["9", "10"] and "1" not in fired


def test_cues_chase_mtc_with_an_offset():
    src = MtcSource(offset_s=3600.0)  # the song starts at 01:00:00:00
    p = Player(beat_cues(4), TM, src, parse_outputs(["dmx=sim"]), min_go_interval_s=0)
    p.start()
    fps, qf = 30, 1 / 120
    t0 = time.monotonic() + 0.05
    tape0 = 3600.0 - 0.2  # start the tape 0.2 s before the song
    try:
        k = 0
        while (t0 + k * qf) - t0 < 1.2:
            frame_tape = tape0 + (k // 8) * 2 / fps
            msg = encode_quarter_frames(frame_tape, 3)[k % 8]
            time.sleep(max(0.0, t0 + k * qf - time.monotonic()))
            src.feed(msg, time.monotonic())
            k += 1
        p.wait_idle(0.5)
    finally:
        p.close()
    assert [r.number for r in p.log] == ["1", "2", "3", "4"]
    for r in p.log:  # song s is on tape at 3600 + s, which passed t0 at tape0: wall = t0 + (3600 + s - tape0)
        ideal = t0 + 0.2 + 0.25 * (int(r.number) - 1)
        assert abs(p._t_start + r.fired_s - ideal) < 0.02


@pytest.mark.peer
def test_midi_clock_through_jack(tmp_path, monkeypatch):
    require_program("jackd")
    require_program("jack_connect")
    pytest.importorskip("rtmidi")
    import mido

    from rehearse.drivers.midi import backend

    with Jackd(tmp_path) as jack:
        monkeypatch.setenv("JACK_DEFAULT_SERVER", jack.name)
        src = MidiClockSource(TM, port="rehearse clock in", api="jack")
        p = Player(beat_cues(4, first_measure=2), TM, src, parse_outputs(["dmx=sim"]), min_go_interval_s=0)
        p.start()
        out = backend("jack").open_output("test clock", virtual=True)
        try:
            a = wait_for(lambda: [x for x in jack.lsp() if x.endswith("test clock")], 30, "the sender")[0]
            b = wait_for(lambda: [x for x in jack.lsp() if x.endswith("rehearse clock in")], 30, "our input")[0]
            subprocess.run(["jack_connect", a, b], env=jack.env, check=True, timeout=5)
            time.sleep(0.2)
            send_clock(lambda m: out.send(mido.Message.from_bytes(list(m))), time.monotonic() + 0.05, 0.25 / 24, 24 * 8)
            assert p.wait_idle(1)
        finally:
            out.close()
            p.close()
    assert [r.number for r in p.log] == ["1", "2", "3", "4"] and src.health.sent > 100


def test_a_clock_jumping_back_rearms_and_forward_skips():
    slow = TempoMap.constant(120, measures=16)  # a beat per 0.5 s: the test has half a beat to act on a cue
    p = Player(beat_cues(8), slow, InternalClock(), parse_outputs(["dmx=sim"]), min_go_interval_s=0)
    p.start()
    try:
        wait_for(lambda: len(p.log) >= 3, 5, "cues 1-3 (0, 0.5, 1 s)")
        p.clock.locate(0.2)  # rewind (an MTC rehearsal loop): cues 2 and 3 come round again
        wait_for(lambda: len(p.log) >= 5, 5, "cues 2 and 3 again")
        p.clock.locate(3.2)  # jump ahead: cues at 1.5 .. 3 s are skipped, not fired in a burst
        assert p.wait_idle(2)
    finally:
        p.close()
    fired = [r.number for r in p.log]
    assert fired[:3] == ["1", "2", "3"] and fired[3:5] == ["2", "3"] and fired[-1] == "8"
    assert "5" not in fired and "6" not in fired
    skipped = [n for e in p.events if e["event"] == "locate" for n in e["skipped"]]
    assert "5" in skipped and "6" in skipped



def test_a_scheduler_that_first_looks_late_fires_the_cues_the_music_passed():
    """A busy machine can keep the cue thread from the clock for a moment after GO: the music from the
    start was played, not located past, so its cues fire (late, and logged so), none is skipped."""
    p = Player(beat_cues(4), TM, InternalClock(), parse_outputs(["dmx=sim"]), min_go_interval_s=0)
    with p._lock:  # the scheduler's first look waits for this: 0.3 s of song (cues at 0 and 0.25 s) pass
        p.start()
        t0 = time.monotonic()
        while time.monotonic() - t0 < 0.3:
            time.sleep(0.01)
    try:
        wait_for(lambda: len(p.log) >= 4, 5, "cues 1-4 (0 .. 0.75 s)")
    finally:
        p.close()
    assert [r.number for r in p.log] == ["1", "2", "3", "4"]
    assert not [n for e in p.events if e["event"] == "locate" for n in e["skipped"]]

# -- the recording as the clock: `rehearse cues run SHOW --clock audio-silent[:SONG]` -----------------------


def click_wav(path, seconds: float, bpm: float = 240.0, sr: int = 22_050):
    import numpy as np
    import soundfile as sf

    y = np.zeros(int(seconds * sr), dtype=np.float32)
    for k in range(int(seconds * bpm / 60) + 1):
        i = int(k * 60 / bpm * sr)
        y[i:i + 200] += 0.5 * np.hanning(200)[: len(y[i:i + 200])]
    sf.write(str(path), y, sr)
    return path


def audio_show(tmp_path, cues: list[dict], song_name: str | None = "song.wav"):
    from rehearse.show.document import new_show, save_show

    show = new_show(TM, 4, "audio clock", song_path=song_name)
    show.cues = cues_from_json(cues)
    path = tmp_path / "show.json"
    save_show(show, path)
    return path


def test_cues_run_headless_on_the_silent_recording_clock(tmp_path, capsys):
    """End to end: the cue player driven by the recording's sample position (null device), from the CLI."""
    from rehearse.cli import main

    click_wav(tmp_path / "song.wav", 3.0)
    cues = [{"number": str(k + 1), "trigger": {"type": "at", "measure": 1 + k // 4, "beat": 1 + k % 4}}
            for k in range(8)]  # beats every 0.25 s of the recording
    path = audio_show(tmp_path, cues)
    log = tmp_path / "log.jsonl"
    code = main(["cues", "run", str(path), "--clock", "audio-silent", "--headless", "--log", str(log),
                 "--timeout", "10"])  # fmt: skip
    assert code == 0, capsys.readouterr().err
    events = [json.loads(x) for x in log.read_text().splitlines()]
    assert next(e for e in events if e["event"] == "start")["clock"] == "audio-silent"
    fired = [e for e in events if e["event"] == "fire"]
    assert [e["number"] for e in fired] == [str(k) for k in range(1, 9)]
    for k, e in enumerate(fired):  # each cue fires when the recording reaches its beat, 1.0 s song = 1.0 s wall
        assert e["song_s"] == pytest.approx(0.25 * k, abs=0.03)
        assert e["fired_s"] - e["song_s"] == pytest.approx(fired[0]["fired_s"] - fired[0]["song_s"], abs=0.03)
    assert "clock:audio-silent ok" in capsys.readouterr().out


def test_silent_recording_clock_starts_at_the_from_measure(tmp_path, capsys):
    from rehearse.cli import main

    click_wav(tmp_path / "other.wav", 3.0)
    cues = [{"number": str(k + 1), "trigger": {"type": "at", "measure": 1 + k // 4, "beat": 1 + k % 4}}
            for k in range(8)]
    path = audio_show(tmp_path, cues, song_name=None)  # the show names no song: the clock names it
    log = tmp_path / "log.jsonl"
    t0 = time.monotonic()
    code = main(["cues", "run", str(path), "--clock", f"audio-silent:{tmp_path / 'other.wav'}", "--headless",
                 "--from-measure", "2", "--log", str(log), "--timeout", "10"])  # fmt: skip
    assert code == 0, capsys.readouterr().err
    assert time.monotonic() - t0 < 2.5  # the recording started 1 s in, at measure 2
    fired = [json.loads(x) for x in log.read_text().splitlines() if '"fire"' in x]
    assert [e["number"] for e in fired] == ["5", "6", "7", "8"]
    assert [round(e["song_s"] * 4) for e in fired] == [4, 5, 6, 7]


def test_recording_clock_specs_and_their_errors(tmp_path):
    from rehearse.cues.playback import SilentPlaybackClock, output_available

    wav = click_wav(tmp_path / "song.wav", 1.0)
    assert isinstance(parse_clock(f"audio-silent:{wav}", TM), SilentPlaybackClock)
    assert isinstance(parse_clock("audio-silent", TM, song_path=str(wav)), SilentPlaybackClock)
    with pytest.raises(CueError, match="names no song"):
        parse_clock("audio", TM)
    with pytest.raises(CueError, match="no such file"):
        parse_clock(f"audio-silent:{tmp_path / 'gone.wav'}", TM)
    if not output_available():
        with pytest.raises(CueError, match="no output device.*audio-silent"):
            parse_clock(f"audio:{wav}", TM)


@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(spec=st.text(max_size=40))
def test_any_clock_spec_is_a_clock_or_one_line_error(spec, tmp_path):
    """Fuzz: whatever --clock says, a clock source or a one-line CueError (no port is opened: not started)."""
    try:
        clock = parse_clock(spec, TM, song_path=None)
    except CueError as exc:
        assert "\n" not in str(exc) and str(exc).startswith("--clock")
    else:
        assert callable(clock.now)
        clock.close()
