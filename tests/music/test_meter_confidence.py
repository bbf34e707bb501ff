"""The song's metrical reading and its confidence (rehearse/music/beats.py: metrical_readings, SongReading).

Songs nobody tuned for: General MIDI grooves written by bench/meter_corpus.py (drums,
bass and chords; TimGM6mb; one meter and tempo each: the grooves of issue 21), 12 s,
rendered with fluidsynth here.  None of them is in the corpus' tuning set.
"""

from __future__ import annotations

import dataclasses
import json
import shlex

import mir_eval
import numpy as np
import pytest

from bench.meter_corpus import TRAIN_SEED, Song, render, tempo_level_wrong, train_corpus, truth_of
from rehearse.cli import main
from rehearse.music.audio import load_audio
from rehearse.music.beats import (
    DOWNBEAT_MODEL_FILE,
    GRID_LOW,
    HALVES_BIAS,
    LOW_CONFIDENCE,
    MEASURE_LOW_CONFIDENCE,
    MODEL_FILE,
    READING_CONFIDENCE_FILE,
    WEIGHTS_FILE,
    Reading,
    ReadingWeightsError,
    analyse_audio,
    analyse_file,
    fitted,
    load_downbeat_model,
    load_reading_confidence_model,
    load_reading_model,
    load_reading_weights,
    pair_doubt,
    reading_model,
    score_readings,
)
from rehearse.music.song import load_song_map
from tests.conftest import require_program
from tests.music.test_trees import walk

SECONDS = 12.0
# issue 21's grooves: (meter, eighths per minute).  2/4 at 102 may still read as 4/4 (the same beats, every
# other bar line), but no longer with full confidence: its downbeats barely stand out from its middles.
# The whole held-out half is checked by `bench/meter_corpus.py --set heldout --check-warnings`.
GROOVES = {"fast 4/4": ("4/4", 274.0), "jig": ("6/8", 354.0), "waltz 89": ("3/4", 178.0),
           "waltz 95": ("3/4", 190.0), "4/4 129": ("4/4", 258.0), "2/4 102": ("2/4", 204.0)}


@pytest.fixture(scope="module")
def grooves(tmp_path_factory):
    """name -> (MIDI, WAV): each groove rendered once for the module."""
    require_program("fluidsynth")
    folder = tmp_path_factory.mktemp("grooves")
    out = {}
    for i, (name, (meter, eighths)) in enumerate(GROOVES.items()):
        song = Song(f"g{i}", meter, eighths, 1.0, 0.0, "pop", "timgm6mb", "dry", SECONDS, 2100 + i, "test")
        out[name] = render(song, folder)
    return out


@pytest.mark.parametrize("name", list(GROOVES))
def test_a_wrong_meter_or_tempo_level_comes_with_the_warning_that_names_the_fix(grooves, name):
    mid, wav = grooves[name]
    pulse, _, meter = truth_of(mid, SECONDS)
    res = analyse_audio(load_audio(wav))
    reading = res.reading
    assert reading is not None
    g = res.tempo_map.grid()
    ours = g.seconds[(g.level <= 1) & (g.seconds < SECONDS)]
    wrong = res.meter.split()[0] != meter or tempo_level_wrong(pulse, ours)
    if wrong:
        assert reading.low and reading.confidence < LOW_CONFIDENCE
        warning = next(w for w in res.warnings if "unsure of the meter and tempo" in w)
        assert f"rehearse timeline fix {wav} --meter " in warning and " --bpm " in warning
    assert reading.runner_up_text and 0.0 <= reading.runner_up_confidence <= reading.confidence <= 1.0


def test_the_fast_4_4_and_a_waltz_come_out_right(grooves):
    for name, meter in (("fast 4/4", "4/4"), ("waltz 95", "3/4")):
        mid, wav = grooves[name]
        pulse, down, _ = truth_of(mid, SECONDS)
        res = analyse_audio(load_audio(wav))
        assert res.meter == meter, name
        assert mir_eval.beat.f_measure(down, res.downbeats_s[res.downbeats_s < SECONDS], 0.07) >= 0.9, name


def test_timeline_prints_the_reading_and_the_fix_it_names_gives_the_jigs_measures(grooves, tmp_path, capsys):
    """The user's loop: the table says how sure it is; the jig's 6/8 measures come from the reading itself or,
    when it reads another meter, from the warning's command run as printed.  Either way a warning's command
    runs as printed and pins what it names.  (With the hand weights the jig was read 4/4 and the warning named
    6/8; the fitted weights read it 6/8, still unsure, and name 12/8 next.)"""
    mid, wav = grooves["jig"]
    song = tmp_path / "jig.wav"
    song.write_bytes(wav.read_bytes())
    _, down, _ = truth_of(mid, SECONDS)
    res = analyse_file(song)  # the command below reads the same cached analysis
    assert main(["timeline", str(song)]) == (3 if res.warnings else 0)  # a warning is in the exit status too
    cap = capsys.readouterr()
    first = cap.out.splitlines()[0]
    assert first.startswith("reading: ") and "; next: " in first and "; grid " in first
    warning = next((line for line in cap.err.splitlines() if "unsure of the meter and tempo" in line), None)
    if res.meter != "6/8":
        assert warning is not None  # a wrong meter is always warned
    else:
        assert mir_eval.beat.f_measure(down, res.downbeats_s[res.downbeats_s < SECONDS], 0.07) >= 0.9
    if warning is None:
        return
    command = warning.split("pin it: ")[1].split(" (or ")[0]
    argv = shlex.split(command)
    assert argv[:3] == ["rehearse", "timeline", "fix"] and "--meter" in argv
    assert main(argv[1:2] + argv[2:3] + [str(song)] + argv[4:]) == 0
    capsys.readouterr()
    fixed = load_song_map(song)
    assert fixed.meters[0].text == argv[argv.index("--meter") + 1]  # the command pins what it names
    if res.meter != "6/8":  # the reading was wrong: the runner-up the warning names gives the jig's measures
        assert fixed.meters[0].text == "6/8"
        ours = np.asarray(fixed.measure_start_s(np.arange(1, fixed.measure_count + 1)))
        assert mir_eval.beat.f_measure(down, ours[ours < SECONDS], 0.07) >= 0.9


def test_timeline_json_carries_the_reading_its_runner_up_and_unsure_measures(grooves, tmp_path, capsys):
    _, wav = grooves["waltz 95"]
    song = tmp_path / "waltz.wav"
    song.write_bytes(wav.read_bytes())
    rc = main(["timeline", str(song), "--json"])
    data = json.loads(capsys.readouterr().out)
    assert rc == (3 if data["analysis"]["warnings"] else 0)  # the exit status says what the warnings say
    reading = data["analysis"]["reading"]
    assert reading["meter"] == data["analysis"]["meter"]
    assert reading["threshold"] == LOW_CONFIDENCE and reading["low_confidence"] == (reading["confidence"] < LOW_CONFIDENCE)
    assert reading["grid_threshold"] == GRID_LOW and reading["grid_low"] == (reading["grid_confidence"] < GRID_LOW)
    assert reading["runner_up"]["text"] and reading["fix"].startswith("rehearse timeline fix SONG --meter ")
    probs = [r["probability"] for r in data["analysis"]["readings"]]
    assert probs == sorted(probs, reverse=True) and sum(probs) <= 1.0 + 1e-6
    assert all(m["low_confidence"] == (m["confidence"] < MEASURE_LOW_CONFIDENCE) for m in data["measures"])


def test_measures_that_are_right_are_not_called_unsure(tmp_path, capsys):
    """A 12/8 of bass, chords and melody in noise (a training song, 12 s): its downbeats are right, and the grid
    says so. (The accent-only confidence of the eighth round put its grid near 0 and warned that the measures
    were a guess; a warning that cries wolf on right measures teaches users to ignore it.) A stretch of
    unsure measures is named in tests/music/test_downbeat_confidence.py."""
    require_program("fluidsynth")
    song = dataclasses.replace(next(s for s in train_corpus(TRAIN_SEED) if s.name == "train_12-8_12"),
                               seconds=SECONDS)
    mid, wav = render(song, tmp_path)
    _, down, _ = truth_of(mid, SECONDS)
    res = analyse_audio(load_audio(wav))
    assert res.meter == "12/8"
    assert mir_eval.beat.f_measure(down, res.downbeats_s[res.downbeats_s < SECONDS], 0.07) == 1.0
    assert res.reading.grid > GRID_LOW and not any(w.startswith("unsure where") for w in res.warnings)
    main(["timeline", str(wav), "--json"])
    reading = json.loads(capsys.readouterr().out)["analysis"]["reading"]
    assert not reading["grid_low"] and reading["grid_confidence"] == pytest.approx(res.reading.grid, abs=0.001)


def test_a_4_4_whose_halves_sound_alike_is_a_guess_and_a_2_4_with_the_same_halves_is_not():
    """2/4 against 4/4 on grooves without accents: the evidence cannot decide, 4/4 is kept as the common meter,
    and its halves doubt (evidence of the song's confidence) says so (it used to be sure whenever the contrast
    was far from the bias, on either side: 2/4 songs read as 4/4 at 0.8, unwarned)."""
    alike = {"contrast": HALVES_BIAS - 1.5, "subdivision": 0.0}
    stands_out = {"contrast": HALVES_BIAS + 2.0, "subdivision": 0.0}
    four = Reading("4/4", 1, 240.0, 0, 0.0, alike | {"pair": 1.0})
    two = Reading("2/4", 1, 240.0, 0, 0.0, alike | {"pair": -1.0})
    assert pair_doubt(four) <= 0.55 < 0.95 <= pair_doubt(two)
    assert pair_doubt(Reading("4/4", 1, 240.0, 0, 0.0, stands_out | {"pair": 1.0})) == pytest.approx(1.0)
    assert pair_doubt(Reading("2/4", 1, 240.0, 0, 0.0, stands_out | {"pair": -1.0})) <= 0.55



def test_the_analysis_scores_readings_with_the_fitted_model_file():
    """rehearse/data/meter_model.json (bench/fit_meter_model.py) is what the readings are scored with: two
    readings scored by hand from the file (its trees walked node by node over the readings' features) get
    score_readings' scores and softmax probabilities."""
    data = json.loads(MODEL_FILE.read_text())
    assert TRAIN_SEED in data["training_set"]["seeds"] and data["training_set"]["songs"] >= 1600
    assert reading_model().temperature == data["temperature"]
    waltz = Reading("3/4", 1, 190.0, 0, 0.0, {"accent": 1.2, "repeat": 0.3, "hierarchy": 1.0, "tactus_z": 0.5,
                                              "tactus": -0.125, "bar": -0.1, "subdivision": 0.0, "contrast": 0.0,
                                              "pair": 0.0, "down_bass": 0.8})
    jig = Reading("6/8", 3, 190.0, 0, 0.0, {"accent": 0.9, "repeat": 0.5, "hierarchy": 0.0, "tactus_z": -1.0,
                                            "tactus": -0.5, "bar": -0.3, "subdivision": 0.4, "contrast": 0.0,
                                            "pair": -1.0, "within_accent": -0.6})
    # the features as the fit's design matrix has them: evidence, level and tempo-shift one-hots, and on an
    # inserted level (the jig's 3) accent, repeat and hierarchy again; a name a reading lacks is 0
    named = {"3/4": {"accent": 1.2, "repeat": 0.3, "hierarchy": 1.0, "tactus": -0.125, "bar": -0.1,
                     "down_bass": 0.8, "level:1": 1.0, "tactus_shift:3/4": 0.5},
             "6/8": {"accent": 0.9, "repeat": 0.5, "tactus": -0.5, "bar": -0.3, "subdivision": 0.4,
                     "within_accent": -0.6, "level:3": 1.0, "tactus_shift:6/8": -1.0, "accent@inserted": 0.9,
                     "repeat@inserted": 0.5, "hierarchy@inserted": 0.0}}
    by_hand = {m: data["baseline"] + sum(walk(t, [f.get(k, 0.0) for k in data["features"]]) for t in data["trees"])
               for m, f in named.items()}
    scored = {r.meter: r for r in score_readings([waltz, jig])}
    for meter, score in by_hand.items():
        assert scored[meter].score == pytest.approx(score, abs=1e-9)
    p_waltz = 1.0 / (1.0 + np.exp((by_hand["6/8"] - by_hand["3/4"]) / data["temperature"]))
    assert scored["3/4"].probability == pytest.approx(p_waltz, abs=1e-9)


def _refusals(load, broken: dict[str, str], folder, script: str) -> dict[str, str]:
    """Each broken file's error from ``load``: a ReadingWeightsError naming the file and the fit ``script``."""
    messages = {}
    for name, text in broken.items():
        path = folder / f"{name}.json"
        path.write_text(text)
        with pytest.raises(ReadingWeightsError) as err:
            load(path)
        messages[name] = str(err.value)
        assert str(path) in messages[name] and script in messages[name]
    return messages


def test_a_missing_or_broken_model_file_is_a_clear_error(tmp_path):
    with pytest.raises(ReadingWeightsError, match=r"missing.json: the meter reading model is missing; it is "
                                                  r"written by bench/fit_meter_model.py"):
        load_reading_model(tmp_path / "missing.json")
    good = json.loads(MODEL_FILE.read_text())
    tree = good["trees"][0]
    broken = {"not json": "{\"trees\": ",
              "a cycle": json.dumps(good | {"trees": [tree | {"left": [0] * len(tree["left"])}]}),
              "no temperature": json.dumps({k: v for k, v in good.items() if k != "temperature"}),
              "a temperature too big for a float": json.dumps(good | {"temperature": 10 ** 400}),
              "nested too deep": "[" * 100_000,
              "a threshold list of lists": json.dumps(good | {"trees": [tree | {"threshold": [[0.0]] * len(tree["left"])}]})}
    messages = _refusals(load_reading_model, broken, tmp_path, "bench/fit_meter_model.py")
    assert "'temperature' must be a positive number" in messages["a temperature too big for a float"]
    assert "cannot be read" in messages["nested too deep"]
    assert "tree 0: a tree's 'threshold' must hold numbers" in messages["a threshold list of lists"]
    assert "cannot be read" in messages["not json"] and "children must be later nodes" in messages["a cycle"]
    assert "'temperature' must be a positive number" in messages["no temperature"]


def broken_tree_files(good: dict) -> dict[str, str]:
    """What can go wrong with an installed boosted-trees file (``good``: its JSON), by name: the texts a loader
    must refuse in one line (:func:`_refusals`)."""
    def changed(change) -> str:
        d = json.loads(json.dumps(good))
        change(d)
        return json.dumps(d)

    return {"no trees": changed(lambda d: d.pop("trees")),
            "features reversed": changed(lambda d: d.update(features=list(reversed(d["features"])))),
            "another feature": changed(lambda d: d.update(features=d["features"][:-1] + ["tempo"])),
            "a baseline that is text": changed(lambda d: d.update(baseline="sure")),
            "a leaf value that is text": changed(lambda d: d["trees"][0].update(value="x")),
            "not json": "[1, 2"}


@pytest.mark.parametrize("load, installed, script, kind, first", [
    (load_downbeat_model, DOWNBEAT_MODEL_FILE, "bench/fit_downbeat_confidence.py", "downbeat model", "accent_here"),
    (load_reading_confidence_model, READING_CONFIDENCE_FILE, "bench/fit_reading_confidence.py", "confidence model",
     "probability")])
def test_a_missing_or_broken_confidence_model_file_is_a_clear_error(tmp_path, load, installed, script, kind, first):
    """The two per-measure and per-song confidence models (boosted trees on a fixed list of features)."""
    with pytest.raises(ReadingWeightsError, match=rf"nothing.json: the meter reading {kind} is missing; it is "
                                                  rf"written by {script}"):
        load(tmp_path / "nothing.json")
    messages = _refusals(load, broken_tree_files(json.loads(installed.read_text())), tmp_path, script)
    assert f"not a {kind} ('trees' must be a list" in messages["no trees"]
    assert f"'features' must be {first}" in messages["features reversed"]
    assert f"'features' must be {first}" in messages["another feature"]
    assert "'baseline' must be a finite number" in messages["a baseline that is text"]
    assert f"not a {kind} (tree 0:" in messages["a leaf value that is text"]
    assert "cannot be read" in messages["not json"]


def test_a_missing_or_broken_weights_file_is_a_clear_error(tmp_path):
    with pytest.raises(ReadingWeightsError, match=r"missing.json: the meter reading weights are missing; it is "
                                                  r"written by bench/fit_meter_weights.py"):
        load_reading_weights(tmp_path / "missing.json")
    good = json.loads(WEIGHTS_FILE.read_text())
    broken = {"not json": "{\"weights\": ",
              "no accent weight": json.dumps(good | {"weights": {k: v for k, v in good["weights"].items()
                                                                 if k != "accent"}}),
              "a weight that is text": json.dumps(good | {"weights": good["weights"] | {"tactus": "high"}}),
              "a weight too big for a float": json.dumps(good | {"weights": good["weights"] | {"tactus": 10 ** 400}})}
    messages = _refusals(load_reading_weights, broken, tmp_path, "bench/fit_meter_weights.py")
    assert "cannot be read" in messages["not json"] and "no weight for accent" in messages["no accent weight"]
    assert "'weights' must map feature names to finite numbers" in messages["a weight too big for a float"]
    # the temperature the analysis uses is the model's, and the song's confidence is reading_confidence's: the
    # weights file's own temperature and confidence factors (the linear baseline's) may be missing or odd
    bare = tmp_path / "weights only.json"
    bare.write_text(json.dumps({"weights": good["weights"], "confidence": {"doubts": ["luck"]}}))
    assert load_reading_weights(bare).weights == fitted().weights
    (tmp_path / "copy.json").write_text(WEIGHTS_FILE.read_text())
    assert load_reading_weights(tmp_path / "copy.json").weights == fitted().weights


@pytest.mark.parametrize("which, attr, words", [
    ("meter_weights.json", "WEIGHTS_FILE", "the meter reading weights cannot be read"),
    ("meter_model.json", "MODEL_FILE", "the meter reading model cannot be read")])
def test_a_broken_installed_weights_file_fails_the_analysis_in_one_line_not_the_import(tmp_path, monkeypatch,
                                                                                         capsys, which, attr, words):
    """The weights are read when a song is first analysed: a broken installed file is one error line of the
    command that analyses (exit 2), and importing the analysis (which every song command does) still works."""
    import importlib

    import soundfile as sf

    from rehearse.music import beats
    from rehearse.music.click import click_audio, click_track
    from rehearse.music.timeline import TempoMap

    song = tmp_path / "clicks.wav"
    sf.write(str(song), click_audio(click_track(TempoMap.constant(120.0, (4, 4), 8)), 22_050), 22_050)
    broken = tmp_path / which
    broken.write_text("{\"weights\": ")
    monkeypatch.setattr(beats, attr, broken)
    fitted.cache_clear()
    reading_model.cache_clear()
    try:
        importlib.import_module("rehearse.commands.timeline")  # loads beats: no file read, nothing raised
        assert main(["timeline", str(song)]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and f"{which}: {words}" in err[0]
        assert err[0].startswith("rehearse timeline: error:")
    finally:
        fitted.cache_clear()  # the next analysis reads the installed files again
        reading_model.cache_clear()
