"""Beats, downbeats and meter from audio (rehearse/music/beats.py), checked against tempo maps.

Ground truth is a tempo map: clicks we synthesise, and MIDI files rendered with
fluidsynth (their tempo map is what the audio must give back).
"""

from __future__ import annotations

import json
from pathlib import Path

import mir_eval
import numpy as np
import pytest

from bench.meter_corpus import METER_SHAPES, SOUNDFONTS, Song, render, truth_of
from rehearse.cli import main
from rehearse.music.audio import Audio, load_audio
from rehearse.music.beats import (
    FPS,
    SLIP_LOG_STEADY,
    BeatAnalysis,
    BeatError,
    Reading,
    analyse_audio,
    analyse_file,
    candidate_readings,
    cue_agreement,
    features,
    reading_levels,
    score_readings,
    slip_costs,
    subdivision_onsets,
    tatum_bpm,
    tracked_pulse,
    tracking_jitter,
)
from rehearse.music.click import click_audio, click_track, wav_bytes
from rehearse.music.midifile import read_tempo_map
from rehearse.music.reading_confidence import FEATURES as READING_FEATURES
from rehearse.music.song import load_song_map, tempo_file_for
from rehearse.music.tempofile import TempoFileError, tempo_file_text, tempo_map_from_toml
from rehearse.music.timeline import TempoMap
from rehearse.render.sound import render_midi_to_wav
from tests.conftest import BUNDLED, missing, require_program

SR = 22_050


def f70(ref: np.ndarray, est: np.ndarray) -> float:
    return float(mir_eval.beat.f_measure(np.asarray(ref), np.asarray(est), 0.07))


def pulses(tm: TempoMap, until: float) -> np.ndarray:
    g = tm.grid()
    return g.seconds[(g.level <= 1) & (g.seconds < until)]


def downbeats(tm: TempoMap, until: float) -> np.ndarray:
    g = tm.grid()
    return g.seconds[(g.level == 0) & (g.seconds < until)]


@pytest.fixture(scope="session")
def rendered(tmp_path_factory):
    """MIDI files rendered by fluidsynth into tmp once per session: name -> (wav, tempo map, seconds)."""
    require_program("fluidsynth")
    out = tmp_path_factory.mktemp("rendered")
    cache: dict[str, tuple] = {}

    def get(mid, seconds: float = 30.0):
        key = f"{mid}:{seconds}"
        if key not in cache:
            wav = out / (mid.stem + f"_{int(seconds)}.wav")
            render_midi_to_wav(mid, wav, SR, seconds)
            cache[key] = (wav, read_tempo_map(mid), seconds)
        return cache[key]

    return get


@pytest.mark.parametrize("meter,bpm", [((3, 4), 110), ((4, 4), 110), ((3, 4), 90), ((4, 4), 72)])
def test_a_click_gives_back_its_meter_beats_and_downbeats(meter, bpm):
    """A click has no eighths: below 110 per minute its beat is found in the slow range (SLOW_TATUM_RANGE)."""
    tm = TempoMap.constant(bpm, meter, 16)
    res = analyse_audio(Audio(click_audio(click_track(tm), SR), SR, "click"))
    assert res.meter == f"{meter[0]}/{meter[1]}"
    assert f70(pulses(tm, 99), pulses(res.tempo_map, 99)) >= 0.95
    assert f70(downbeats(tm, 99), res.downbeats_s) >= 0.9
    assert res.tempo_map.measures[3].bpm == pytest.approx(bpm, rel=0.03)


def test_noise_has_no_steady_pulse_and_two_seconds_are_too_short():
    rng = np.random.default_rng(1)
    with pytest.raises(BeatError, match="no steady pulse"):
        analyse_audio(Audio((0.3 * rng.standard_normal(SR * 20)).astype(np.float32), SR, "noise.wav"))
    click = click_audio(click_track(TempoMap.constant(120, (4, 4), 2)), SR)[: 2 * SR]
    with pytest.raises(BeatError, match=r"only 2\.0 s of audio; at least 2\.5 s"):
        analyse_audio(Audio(click, SR, "short.wav"))


@pytest.mark.parametrize("meter,bpm", [((3, 4), 100), ((4, 4), 150)])
def test_a_clip_too_short_to_repeat_is_a_4_4_guess_ranked_by_the_tempo_prior(meter, bpm):
    """4.5 s, under MIN_METER_SECONDS: the model, fitted on 30 s songs, is not asked; the readings are the
    commonest meter at each level, their probabilities from the tactus prior, the best one the likeliest (the
    ranking's probabilities used to be the model's, left beside a tempo-prior order: "0.00; next: ..., 0.20")."""
    y = click_audio(click_track(TempoMap.constant(bpm, meter, 3)), SR)[: int(4.5 * SR)]
    res = analyse_audio(Audio(y, SR, "clip.wav"))
    assert res.meter == "4/4" and "only 4.5 s of audio: the meter 4/4 is a guess" in res.warnings
    probs = [r.probability for r in res.readings]
    assert {r.meter for r in res.readings} == {"4/4"} and len(probs) >= 2
    assert probs == sorted(probs, reverse=True) and sum(probs) == pytest.approx(1.0)
    assert [r.parts["tactus"] for r in res.readings] == sorted((r.parts["tactus"] for r in res.readings), reverse=True)
    if meter == (3, 4):
        assert res.reading.bpm == pytest.approx(bpm, rel=0.03)  # its clicks are the quarters


@pytest.mark.shared_data
def test_a_short_recording_reports_its_meter_as_a_guess(shared_data):
    res = analyse_file(shared_data / "audio" / "noncommercial" / "madmom_sample.wav")
    ref = np.loadtxt(shared_data / "audio" / "noncommercial" / "madmom_sample.beats")
    assert any("the meter 4/4 is a guess" in w for w in res.warnings)  # too short to hear it repeat: assumed
    assert res.measure_confidence.max() < 0.5  # 2.8 s: low confidence, honestly
    # the annotated beats are the tapped pulse (mir_eval: where a listener taps), the quarters of 4/4 here
    assert f70(ref[:, 0], pulses(res.tempo_map, 2.8)) >= 0.75


@pytest.mark.shared_data
def test_rendered_4_4_piano_gives_its_measures(shared_data, rendered):
    wav, tm, secs = rendered(shared_data / "midi" / "pianomidi_debussy_childrens_corner_4_timesig_changes.mid")
    res = analyse_file(wav)
    assert res.meter == "4/4"
    assert f70(pulses(tm, secs), pulses(res.tempo_map, secs)) >= 0.9
    assert f70(downbeats(tm, secs), res.downbeats_s) >= 0.9
    assert 0.3 < float(np.mean(res.measure_confidence)) <= 1.0


@pytest.mark.shared_data
def test_rendered_5_8_finds_five_eighths_and_the_downbeats(shared_data, rendered):
    wav, tm, secs = rendered(shared_data / "midi" / "seq66_wallstsm_5-8_tempo_changes.mid")
    res = analyse_file(wav)
    assert res.meter == "5/8"  # 2+3: a quarter then three eighths, the run-start accent hears the second group
    assert f70(downbeats(tm, secs), res.downbeats_s) >= 0.8
    assert f70(pulses(tm, secs), pulses(res.tempo_map, secs)) >= 0.9


@pytest.mark.shared_data
def test_rendered_6_8_pulses_on_dotted_quarters(shared_data, rendered):
    """Prokofiev's 6/8 etude: its loudest bass comes on the last eighth, a pickup; the phase must not chase it."""
    wav, tm, secs = rendered(shared_data / "midi" / "music21_test09_6-8_tempo_changes.mid")
    res = analyse_file(wav)
    assert res.meter == "6/8"
    assert f70(pulses(tm, secs), pulses(res.tempo_map, secs)) >= 0.9  # the tapped pulse: dotted quarters
    assert f70(downbeats(tm, secs), res.downbeats_s) >= 0.8


@pytest.mark.shared_data
def test_rendered_bach_prelude_is_4_4_though_it_repeats_every_half_measure(shared_data, rendered):
    wav, tm, secs = rendered(shared_data / "midi" / "pianomidi_bach_bwv847_markers_tempomap.mid", 60.0)
    res = analyse_file(wav)
    assert res.meter == "4/4"  # the chords change on the downbeat, not in the middle of the measure
    assert f70(downbeats(tm, secs), res.downbeats_s) >= 0.8
    # the expressive tempo map, Presto included: every quarter within 70 ms
    assert f70(pulses(tm, secs), pulses(res.tempo_map, secs)) >= 0.9


def test_drummer_beats_and_the_fix_that_gives_the_midi_measures(rendered, tmp_path, capsys):
    """The demo's song: from its audio rendering, the MIDI's measures; and `timeline fix` keeps them.

    The downbeat phase here rests on the first-sound prior (START_MARGIN): the snare on 2 and 4
    outweighs the kick in the accents, so the accents alone would put the downbeat on beat 3.
    """
    wav, tm, secs = rendered(BUNDLED / "midi" / "gmd_drummer1_funk-groove1_138_beat_4-4.mid")
    song = tmp_path / "drummer.wav"
    song.write_bytes(wav.read_bytes())
    res = analyse_file(song)
    assert res.meter == "4/4"
    assert f70(pulses(tm, secs), pulses(res.tempo_map, secs)) >= 0.9
    # what `rehearse demo` does: the audio's measures are the MIDI's, within 70 ms
    k = np.arange(1, min(res.tempo_map.measure_count, tm.measure_count) + 1)
    assert len(k) >= 15
    assert np.abs(np.asarray(res.tempo_map.measure_start_s(k)) - np.asarray(tm.measure_start_s(k))).max() < 0.07
    assert main(["timeline", "fix", str(song), "--downbeat", "0", "--meter", "4/4"]) == 0
    assert "wrote" in capsys.readouterr().err
    assert tempo_file_for(song).exists()
    fixed = load_song_map(song)  # every command reads the tempo file now
    n = min(fixed.measure_count, tm.measure_count) - 1  # the last measure runs past the audio
    m = np.arange(1, n + 1)
    err = np.abs(np.asarray(fixed.measure_start_s(m)) - np.asarray(tm.measure_start_s(m)))
    assert n >= 14 and err.max() < 0.07
    assert fixed.meters[0].text == "4/4" and np.median([m.bpm for m in fixed.measures]) == pytest.approx(138, rel=0.03)


def test_timeline_json_from_a_recording_carries_confidence_and_suggestions(tmp_path, capsys):
    tm = TempoMap.constant(110, (3, 4), 24)
    song = tmp_path / "waltz.wav"
    song.write_bytes(wav_bytes(click_audio(click_track(tm), SR), SR))
    assert main(["timeline", str(song), "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["meters"][0]["numerator"] == 3 and data["meters"][0]["denominator"] == 4
    assert data["analysis"]["meter"] == "3/4"
    assert all(0.0 <= m["confidence"] <= 1.0 for m in data["measures"])
    assert len(data["measures"]) in (24, 25)
    assert all(s["suggestion"] for s in data["analysis"]["suggested_sections"])
    assert all(k["kind"] == "suggestion" for k in data["markers"])


def test_timeline_fix_refuses_a_midi_song_and_needs_something_to_pin(tmp_path, capsys):
    assert main(["timeline", "fix", str(BUNDLED / "midi" / "gmd_drummer1_funk-groove1_138_beat_4-4.mid"),
                 "--downbeat", "0", "--meter", "4/4"]) == 2
    assert "corrects a recording" in capsys.readouterr().err
    song = tmp_path / "x.wav"
    song.write_bytes(wav_bytes(click_audio(click_track(TempoMap.constant(100, (4, 4), 8)), SR), SR))
    assert main(["timeline", "fix", str(song)]) == 2
    assert "needs what you know: --downbeat S" in capsys.readouterr().err
    # the meter alone is enough: the downbeat and the tempo come from the analysis in that meter
    assert main(["timeline", "fix", str(song), "--meter", "3/4"]) == 0
    fixed = load_song_map(song)
    assert fixed.meters[0].text == "3/4"
    assert np.median([m.bpm for m in fixed.measures]) == pytest.approx(100, rel=0.03)


# -- the tempo file's per-beat tempo curve (rehearse/music/tempofile.py, beat_bpm) --------------


def test_tempo_file_beat_bpm_round_trips_a_rubato_curve():
    bpms = [100.0, 90.0, 80.0, 120.0, 101.5, 99.25, 97.0, 95.0]
    text = tempo_file_text([{"name": "A", "bpm": 96.0, "meter": "4/4", "measures": 2, "beat_bpm": bpms}], 0.5)
    tm = tempo_map_from_toml(text)
    beats = tm.grid().seconds
    expect = 0.5 + np.concatenate([[0.0], np.cumsum(60.0 / np.array(bpms))])[:8]
    assert np.allclose(beats, expect, atol=1e-9)
    assert tm.markers[0].text == "A" and tm.measure_count == 2


def test_tempo_file_beat_bpm_of_the_wrong_length_names_the_field():
    text = '[[section]]\nbpm = 96\nmeter = "3/4"\nmeasures = 2\nbeat_bpm = [96, 96]\n'
    with pytest.raises(TempoFileError, match=r"section 1 \(line 1\): beat_bpm: expected 6 numbers"):
        tempo_map_from_toml(text, "song.tempo.toml")


def test_timeline_fix_from_a_measure_keeps_the_measures_before_it(tmp_path, capsys):
    """A song that turns from 4/4 to 3/4 at measure 9: the fix from measure 9 gives both meters."""
    tm = TempoMap.from_events(960, [(0, 60e6 / 110)], [(0, 4, 4), (8 * 3840, 3, 4)], end_tick=8 * 3840 + 10 * 2880)
    song = tmp_path / "turn.wav"
    song.write_bytes(wav_bytes(click_audio(click_track(tm), SR), SR))
    nine = float(tm.measure_start_s(9))
    # first the whole song in 4/4 with its first downbeat, then the turn
    assert main(["timeline", "fix", str(song), "--downbeat", "0", "--meter", "4/4"]) == 0
    assert main(["timeline", "fix", str(song), "--downbeat", f"{nine:.3f}", "--meter", "3/4",
                 "--from-measure", "9"]) == 0
    capsys.readouterr()
    fixed = load_song_map(song)
    assert [(m.text, int(fixed.ticks_to_measure_beat(m.tick)[0])) for m in fixed.meters] == [("4/4", 1), ("3/4", 9)]
    m = np.arange(1, 18)
    err = np.abs(np.asarray(fixed.measure_start_s(m)) - np.asarray(tm.measure_start_s(m)))
    assert err.max() < 0.03
    text = tempo_file_for(song).read_text()
    assert "--from-measure 9" in text and text.count("[[section]]") == 2
    # a measure past the song's end, or a downbeat that leaves the measure before it no beat: one clear line each
    assert main(["timeline", "fix", str(song), "--downbeat", "5", "--meter", "3/4", "--from-measure", "99"]) == 2
    assert "--from-measure 99: the song's timeline has 18 measures" in capsys.readouterr().err
    eight = float(tm.measure_start_s(8))
    assert main(["timeline", "fix", str(song), "--downbeat", f"{eight + 0.1:.3f}", "--meter", "3/4",
                 "--from-measure", "9"]) == 2
    assert "leaves measure 8 (from " in capsys.readouterr().err


def test_the_jitter_tells_a_tracker_that_jumps_between_pulses_from_rubato():
    """Rubato moves the tracked period smoothly; a tracker hopping between two pulses (string pads: the eighth,
    then 1.5 of it) jumps from beat to beat. The jitter tells them apart, and it is evidence of the song's
    confidence (reading_confidence: the column the analysis reports is this figure)."""
    rng = np.random.default_rng(21)
    steady = np.arange(120) * 0.25
    rubato = np.cumsum(0.25 * (1.0 + 0.1 * np.sin(np.arange(120) / 6.0)))  # +-10 % over a few measures
    jumping = np.cumsum(rng.choice([0.25, 0.375], size=120))
    # its docstring's ranges: 0.01-0.04 steady or rubato, over 0.08 where the tracker jumps
    assert tracking_jitter(steady) < 0.01 and tracking_jitter(rubato) < 0.04 and tracking_jitter(jumping) > 0.08
    res = BeatAnalysis(TempoMap.constant(120.0, (4, 4), 4), "4/4", jumping, jumping, jumping[::4], np.full(4, 0.9),
                       {}, 0.5, 240.0, readings=[Reading("4/4", 1, 240.0, 0, 1.0, {}, 1.0)],
                       tracking_jitter=tracking_jitter(jumping))
    assert dict(zip(READING_FEATURES, res.reading_evidence()))["jitter"] == tracking_jitter(jumping)


def string_pads(folder: Path, meter: str, eighths: float, seed: int) -> tuple[Path, float]:
    """A 12 s groove of string pads (bench/meter_corpus.py: pizzicato bass on the beats, bowed chords and
    melody) through FluidR3, and its eighths per minute."""
    require_program("fluidsynth")
    if not Path(SOUNDFONTS["fluidr3"]).is_file():
        missing("FluidR3_GM.sf2 is not installed (Debian: fluid-soundfont-gm)")
    song = Song(f"s{seed}", meter, eighths, 1.0, 0.0, "strings", "fluidr3", "dry", 12.0, seed, "test")
    mid, wav = render(song, folder)
    _, down, _ = truth_of(mid, song.seconds)
    return wav, 60.0 * METER_SHAPES[meter][0] / float(np.median(np.diff(down)))


def test_string_pads_in_compound_meter_put_their_eighths_among_the_readings(tmp_path):
    """A pizzicato beat under bowed chords: the eighths barely sound, and the pulse found must be the eighth
    or a beat the readings divide into eighths (1.5 eighths under a dotted quarter used to win a tie, 8 of
    these 12 then had no true reading to choose)."""
    misses = []
    for i, (meter, eighths) in enumerate((m, e) for m in ("6/8", "9/8", "12/8") for e in (160, 200, 240, 280)):
        wav, eighth = string_pads(tmp_path, meter, float(eighths), 2200 + i)
        rate = tatum_bpm(features(load_audio(wav)).onset)
        if not any(abs(rate * level / eighth - 1.0) < 0.06 for level in reading_levels(rate)):
            misses.append(f"{meter} at {eighths} eighths/min: pulse at {rate:.0f}/min")
    assert len(misses) <= 1, misses


def test_string_pads_in_5_8_whose_pulse_is_the_measure_read_as_5_8_at_their_eighths(tmp_path):
    """Only the bass's downbeat sounds: the tracked pulse is the measure, which no division in 2 or 3 makes
    into eighths; read divided in 5 (BAR_LEVELS), these came out 5/8 at the right rate (before: 9/8, all 4)."""
    found, right = [], []
    for i, eighths in enumerate((170.0, 210.0, 250.0, 290.0)):
        wav, eighth = string_pads(tmp_path, "5/8", eighths, 2300 + i)
        audio = load_audio(wav)
        feat = features(audio)
        tatums, tbpm, _ = tracked_pulse(audio, feat)
        readings = candidate_readings(feat, tatums, tbpm, None, None, reading_levels(tbpm))
        true = [r for r in readings if r.meter.startswith("5/8") and abs(r.tatum_bpm / eighth - 1.0) < 0.06]
        found.append(bool(true))
        best = score_readings(readings)[0]
        right.append(best.meter.startswith("5/8") and abs(best.tatum_bpm / eighth - 1.0) < 0.06)
    assert all(found), found
    assert sum(right) >= 3, right


def test_onset_frame_rounding_is_never_taken_for_a_missed_or_extra_tatum():
    """The tracker's beats fall on onset frames: a steady 253 eighths per minute comes out as intervals of 19,
    20 and 21 frames. Read as "odd" (2 frames short of a 21-frame median is 9.5 %), those let the measure
    grid slip an eighth (a steady 12/8 got two 13-tatum measures); a real jump of a fifth still may."""
    frames = np.cumsum(np.tile([21, 21, 19, 21, 21, 20, 21, 20], 8))
    steady = frames / FPS
    slips = slip_costs(steady)
    assert np.all(slips == SLIP_LOG_STEADY)
    jumped = np.concatenate([steady[:30], steady[30:] - 0.2 * np.median(np.diff(steady))])
    assert np.any(slip_costs(jumped)[:, 1] > SLIP_LOG_STEADY)  # a short interval may hide an extra tatum


@pytest.mark.parametrize("band", ["pop", "drums"])
def test_a_7_8_groove_over_a_pulse_of_two_eighths_keeps_its_bar_lines(tmp_path, band):
    """Fast 7/8 grooves (2+2+3) are tracked at pairs of eighths: 3.5 tracked beats a measure, which drift.
    Put between them, the eighths gave downbeat F 0.10-0.35 for these six; tracked again at their own rate
    (the measures that stand out more are kept), all six are right."""
    require_program("fluidsynth")
    for i, eighths in enumerate((280.0, 310.0, 340.0)):
        seed = 2400 + i + (3 if band == "drums" else 0)
        song = Song(f"a{seed}", "7/8", eighths, 1.0, 0.0, band, "timgm6mb", "dry", 12.0, seed, "test")
        mid, wav = render(song, tmp_path)
        _, down, _ = truth_of(mid, song.seconds)
        res = analyse_audio(load_audio(wav))
        assert res.meter.startswith("7/8"), (eighths, res.meter)
        assert f70(down, res.downbeats_s[res.downbeats_s < song.seconds]) >= 0.9, (eighths, res.downbeats_s[:4], down[:4])


@pytest.mark.parametrize(("band", "eighths", "seed", "sf", "effect"), [("drums", 290.0, 2700, "timgm6mb", "compress"),
                                                                     ("drums", 320.0, 2701, "timgm6mb", "compress"),
                                                                     ("pop", 320.0, 2721, "fluidr3", "dry")])
def test_a_7_8_groove_is_chosen_on_its_own_eighths_not_on_the_pulse_halved(tmp_path, band, eighths, seed, sf, effect):
    """The meter used to be chosen on the tracked pulse of two eighths halved, where a 2+2+3 drifts, and the
    eighths were tracked at their own rate only once 5/8 or 7/8 had won: these three 12 s grooves read 3/4, 4/4
    (at 0.99) and 12/8. The readings of unequal groups are now read on re-tracked eighths."""
    require_program("fluidsynth")
    if not Path(SOUNDFONTS[sf]).is_file():
        missing("FluidR3_GM.sf2 is not installed (Debian: fluid-soundfont-gm)")
    song = Song(f"s{seed}", "7/8", eighths, 1.0, 0.0, band, sf, effect, 12.0, seed, "test")
    mid, wav = render(song, tmp_path)
    _, down, _ = truth_of(mid, song.seconds)
    res = analyse_audio(load_audio(wav))
    assert res.meter.startswith("7/8"), res.meter
    assert abs(2.0 * res.reading.bpm / eighths - 1.0) < 0.06, res.reading.text  # quarter notes: two eighths
    assert f70(down, res.downbeats_s[res.downbeats_s < song.seconds]) >= 0.9, (res.downbeats_s[:4], down[:4])


def test_no_two_candidate_readings_are_one_meter_at_one_rate(tmp_path):
    """Eighths tracked at a 7/8's group rate (7/3 of the pulse) often come back at the pulse's half, the eighths
    the level-2 reading already has: kept, the one reading counted twice in the softmax, and its text gave the
    rate asked for (340 eighths per minute) instead of the 292 its eighths played at."""
    require_program("fluidsynth")
    song = Song("s2700", "7/8", 290.0, 1.0, 0.0, "drums", "timgm6mb", "compress", 12.0, 2700, "test")
    _, wav = render(song, tmp_path)
    audio = load_audio(wav)
    feat = features(audio)
    tatums, tbpm, _ = tracked_pulse(audio, feat)
    cands = candidate_readings(feat, tatums, tbpm, None, None, reading_levels(tbpm))
    for a in cands:
        if a.grid is not None:  # a reading on tracked eighths says their rate
            assert abs(60.0 / np.median(np.diff(a.grid)) / a.tatum_bpm - 1.0) < 0.02, a.text()
        for b in cands:
            if a is not b and a.meter == b.meter:
                assert abs(a.tatum_bpm / b.tatum_bpm - 1.0) >= 0.08, (a.text(), b.text())


def test_a_single_cue_agrees_only_with_the_reading_itself_not_one_of_its_meter_and_level_at_another_rate():
    """Two readings of 7/8 at level 2 (the pulse halved and its groups' 7/3) differ in tempo; a cue whose best is
    the other one reads another tempo, and the song's confidence takes agreement as evidence."""
    weights = {"accent": 1.0, "repeat": 1.0, "hierarchy": 1.0}
    weak = Reading("7/8", 2, 320.0, 0, 0.0, {"accent": 0.1, "repeat": 0.1, "hierarchy": 0.0})
    strong = Reading("7/8", 2, 280.0, 0, 0.0, {"accent": 2.0, "repeat": 2.0, "hierarchy": 1.0})
    assert cue_agreement([weak, strong], weights) == 0
    assert cue_agreement([strong, weak], weights) == 3


@pytest.mark.parametrize("band", ["nodrums", "piano"])
def test_a_fast_jig_without_drums_starts_its_measures_on_the_first_bass_note(tmp_path, band):
    """6/8 at 110-125 dotted quarters with the chords on the second and third eighths: the beat is tracked on
    the chords, an eighth after the bass. The walk back to the song's first sound put a tatum before it (its
    rounding took 80 ms for most of a 160 ms eighth), or none between the first bass note and the first
    chord; either way the measures, which start at the first tatum, were an eighth off: downbeat F 0.00-0.08
    for all eight of these, 0.92-1.00 now."""
    require_program("fluidsynth")
    for i, eighths in enumerate((330.0, 345.0, 360.0, 375.0)):
        seed = 2500 + i + (4 if band == "piano" else 0)
        song = Song(f"j{seed}", "6/8", eighths, 1.0, 0.0, band, "timgm6mb", "dry", 12.0, seed, "test")
        mid, wav = render(song, tmp_path)
        _, down, _ = truth_of(mid, song.seconds)
        res = analyse_audio(load_audio(wav))
        assert res.meter == "6/8", (eighths, res.meter)
        assert f70(down, res.downbeats_s[res.downbeats_s < song.seconds]) >= 0.9, (eighths, res.downbeats_s[:3], down[:3])


def test_beats_are_reported_where_the_notes_start_whatever_their_attack(tmp_path):
    """The onset envelope peaks while a note rises: 23 ms after a drum hit, 46 ms after a bowed note. One
    fixed correction (20 ms) left bowed strings 30-90 ms late, at the edge of the +-70 ms every beat score
    allows; the song's own latency (from how its onset peaks rise) centres both on the written notes."""
    require_program("fluidsynth")
    if not Path(SOUNDFONTS["fluidr3"]).is_file():
        missing("FluidR3_GM.sf2 is not installed (Debian: fluid-soundfont-gm)")
    late: dict[str, list[float]] = {"strings": [], "drums": []}
    for i, (band, meter, eighths) in enumerate((b, m, e) for b in late for m in ("4/4", "3/4") for e in (200.0, 260.0)):
        song = Song(f"l{2600 + i}", meter, eighths, 1.0, 0.0, band, "fluidr3", "dry", 12.0, 2600 + i, "test")
        mid, wav = render(song, tmp_path)
        pulse, _, _ = truth_of(mid, song.seconds)
        res = analyse_audio(load_audio(wav))
        t = res.tempo_map.grid().seconds
        off = t[np.argmin(np.abs(t[:, None] - pulse[None, :]), axis=0)] - pulse
        late[band].append(float(np.median(off[np.abs(off) < 0.1])))
    assert all(abs(float(np.median(v))) < 0.012 for v in late.values()), late
    assert max(abs(x) for v in late.values() for x in v) < 0.035, late


def test_eighths_that_sound_only_as_new_pitches_are_heard_between_the_beats(tmp_path):
    """A band without drums in simple meter plays its beats (bass, chords) and only the melody's passing
    notes between them: the onsets there are as faint at a wrong division of the beat as at the eighths (the
    right division scored highest in 15 of 29 such training songs). The melody's new pitches show where the
    eighths are (pitch_change): the eighths' division must score above every other."""
    require_program("fluidsynth")
    if not Path(SOUNDFONTS["fluidr3"]).is_file():
        missing("FluidR3_GM.sf2 is not installed (Debian: fluid-soundfont-gm)")
    right, seen = [], []
    for i, (meter, eighths) in enumerate((m, e) for m in ("2/4", "3/4", "4/4") for e in (170.0, 200.0, 230.0)):
        song = Song(f"p{2700 + i}", meter, eighths, 1.0, 0.0, "nodrums", ("timgm6mb", "fluidr3")[i % 2], "dry",
                    12.0, 2700 + i, "test")
        mid, wav = render(song, tmp_path)
        audio = load_audio(wav)
        feat = features(audio)
        tatums, tbpm, _ = tracked_pulse(audio, feat)
        level = round(eighths / tbpm)
        assert abs(eighths / tbpm - level) < 0.05 and level in reading_levels(tbpm), (meter, eighths, tbpm)
        assert len(feat.pitch) == len(feat.onset)
        by_level = {lv: subdivision_onsets(feat, tatums, lv, feat.pitch) for lv in reading_levels(tbpm)}
        seen.append(f"{meter} at {eighths:.0f}: level {level}, " + ", ".join(f"{k} {v:.2f}" for k, v in by_level.items()))
        right.append(max(by_level, key=by_level.__getitem__) == level)
    assert sum(right) >= 7, seen


def test_a_new_pitch_shows_where_the_onsets_would_show_it():
    """A tone that changes pitch without getting louder (legato, at a steady level): its new pitches peak at
    every change and hardly anywhere else, and on the onset envelope's time base, where the subdivision cues
    look for them (before the shift they peaked 33 ms after the onsets did: three frames, beyond the one frame
    those cues search)."""
    rng = np.random.default_rng(5)
    changes = np.arange(0.5, 9.5, 0.4) + rng.uniform(0.0, 0.05, 23)
    t = np.arange(10 * SR) / SR
    freq = np.full(len(t), 220.0)
    for c, step in zip(changes, rng.permutation(np.arange(23) % 12 + 1)):
        freq[t >= c] = 220.0 * 2 ** (step / 12)
    phase = 2 * np.pi * np.cumsum(freq) / SR
    feat = features(Audio((0.3 * np.sin(phase) + 0.15 * np.sin(2 * phase)).astype(np.float32), SR, "legato"))

    def peaks(env: np.ndarray) -> np.ndarray:
        lo = np.round((changes - 0.1) * FPS).astype(int)
        return np.array([a + int(np.argmax(env[a:a + int(0.25 * FPS)])) for a in lo]) / FPS

    late = peaks(feat.pitch) - peaks(feat.onset)
    assert abs(float(np.median(late))) <= 1.5 / FPS, late
    near = np.zeros(len(feat.pitch), dtype=bool)
    for c in changes:
        near[int(c * FPS) - 3:int(c * FPS) + 12] = True
    assert feat.pitch[~near].max() < 0.1 * np.median(feat.pitch[np.round(peaks(feat.pitch) * FPS).astype(int)])
