"""How sure each measure's downbeat is (rehearse/music/downbeat_confidence.py, beats.measures_of).

The per-measure confidence is the probability that the measure's downbeat is right (within 70 ms of a
true one).  Its calibration on held-out and fresh songs is measured by bench/fit_downbeat_confidence.py
--score (bench/RESULTS.md); here: what it is read from, the fitted file, and what a user sees when a
recording changes measure length (a beat cut out mid-song).
"""

from __future__ import annotations

import json
import shlex

import mir_eval
import numpy as np
import pytest
import soundfile as sf

from bench.fit_downbeat_confidence import spliced
from bench.meter_corpus import Song, render, truth_of
from rehearse.cli import main
from rehearse.music.audio import load_audio
from rehearse.music.beats import (
    DOWNBEAT_MODEL_FILE,
    GRID_LOW,
    MEASURE_LOW_CONFIDENCE,
    analyse_audio,
    downbeat_model,
    load_downbeat_model,
    meter_template,
)
from rehearse.music.downbeat_confidence import (
    FEATURES,
    downbeat_probability,
    measure_evidence,
    unsure_stretches,
)
from rehearse.music.song import load_song_map
from tests.conftest import require_program


def _evidence(shift: int, n_measures: int = 12, k: int = 8) -> np.ndarray:
    """Accents and chord changes that fall on every k-th tatum, read with the downbeat ``shift`` tatums late."""
    n = n_measures * k
    accent = np.where(np.arange(n) % k == 0, 2.0, -0.3)
    harmony = np.where(np.arange(n) % k == 0, 2.5, -0.3)
    pos = (np.arange(n) - shift) % k
    measure = np.clip((np.arange(n) - shift) // k, 0, n_measures - 1)
    return measure_evidence(accent, harmony, np.full(n, 0.9), pos, meter_template("4/4"), measure, n_measures, False)


def test_the_evidence_backs_the_downbeat_where_the_accents_and_chords_fall_and_turns_against_one_beat_off():
    right, off = _evidence(0), _evidence(2)
    col = {f: i for i, f in enumerate(FEATURES)}
    for f in ("accent_here", "harmony_here", "accent_near", "harmony_near", "accent_song", "harmony_song"):
        assert np.all(right[1:-1, col[f]] > 0) and np.all(off[1:-1, col[f]] < 0), f
    assert np.all(right[:, col["harmony_near_against"]] == 0) and np.all(off[1:-1, col["harmony_near_against"]] > 0)
    p_right, p_off = downbeat_probability(right, downbeat_model()), downbeat_probability(off, downbeat_model())
    # one beat off is a coin flip at best away from the ends (where the windows are cut short)
    assert p_right.min() > 0.9 and p_off[2:-2].max() < 0.6


def test_unsure_stretches_are_runs_of_low_measures_numbered_from_one():
    conf = np.array([0.9, 0.2, 0.3, 0.9, 0.1, 0.9, 0.2, 0.2, 0.2])
    assert unsure_stretches(conf, 0.5, 2) == [(2, 3), (7, 9)]
    assert unsure_stretches(conf, 0.5, 1) == [(2, 3), (5, 5), (7, 9)]
    assert unsure_stretches(conf, 0.05, 1) == [] and unsure_stretches(np.zeros(0), 0.5, 1) == []


@pytest.fixture(scope="module")
def cut_song(tmp_path_factory):
    """A 4/4 piano groove at 120 bpm, 24 s, with the last beat of the measure at 10 s cut out (a bar of 3/4 in a
    4/4 song): the recording and its true downbeats."""
    require_program("fluidsynth")
    folder = tmp_path_factory.mktemp("cut")
    song = Song("cut_piano", "4/4", 240.0, 1.0, 0.0, "piano", "timgm6mb", "dry", 24.0, 2150, "test")
    mid, wav = render(song, folder)
    pulse, down, _ = truth_of(mid, song.seconds)
    audio, true_down = spliced(load_audio(wav), pulse, down)
    out = folder / "cut piano.wav"  # a space: the printed command must still run as printed
    sf.write(out, audio.samples, audio.sr)
    return out, true_down


def test_each_measures_confidence_is_the_installed_model_read_on_its_evidence(cut_song):
    """What the analysis reports per measure is the fitted file's trees on the evidence it reports (the column
    order the fit learned), not another figure: the fit and the figures in bench/RESULTS.md are about it."""
    wav, _ = cut_song
    res = analyse_audio(load_audio(wav))
    assert json.loads(DOWNBEAT_MODEL_FILE.read_text())["features"] == list(FEATURES)
    p = downbeat_probability(res.measure_evidence, load_downbeat_model())
    assert len(p) == len(res.measure_confidence) and np.allclose(p, res.measure_confidence)
    assert p.min() < 0.2 and p.max() > 0.9  # the cut song has both


def _right(ours: np.ndarray, true_down: np.ndarray) -> np.ndarray:
    return np.min(np.abs(ours[:, None] - true_down[None, :]), axis=1) < 0.07


def test_measures_after_a_change_of_measure_length_are_named_unsure_with_the_fix_that_pins_them(cut_song, capsys):
    """The analysis lays one 4/4 over the song, so after the short bar every downbeat is a beat off. Those
    measures, not the song, are flagged: a warning names them and the `timeline fix --from-measure` command,
    which, run as printed with the downbeat a person hears, puts the measures after the cut right (the one
    before it becomes a bar of 3/4)."""
    wav, true_down = cut_song
    res = analyse_audio(load_audio(wav))
    conf = res.measure_confidence
    ours = res.downbeats_s[: len(conf)]  # the closing downbeat ends the last measure
    inside = ours < 23.0
    right = _right(ours, true_down)
    wrong_from = int(np.argmin(right[inside])) + 1  # the first measure the cut put off
    assert 5 <= wrong_from <= 8 and not right[wrong_from - 1:][inside[wrong_from - 1:]].any()
    assert conf[: wrong_from - 2].min() > 0.8  # sure where it is right, away from the cut
    assert np.median(conf[wrong_from - 1:][inside[wrong_from - 1:]]) < MEASURE_LOW_CONFIDENCE
    assert main(["timeline", str(wav), "--json"]) == 3
    data = json.loads(capsys.readouterr().out)
    flagged = [m["index"] for m in data["measures"] if m["low_confidence"]]
    assert flagged and min(flagged) >= wrong_from and data["analysis"]["reading"]["grid_threshold"] == GRID_LOW
    assert main(["timeline", str(wav)]) == 3
    err = capsys.readouterr().err
    warning = next(line for line in err.splitlines() if "unsure where measures " in line)
    first = int(warning.split("unsure where measures ")[1].split("-")[0])
    assert wrong_from <= first <= wrong_from + 1  # the window around a measure lags the change by one at most
    command = warning.split(f"pin measure {first}'s downbeat: ")[1].strip("`")
    heard = float(true_down[np.argmin(np.abs(true_down - ours[first - 1]))])  # measure `first`, as a person hears it
    argv = shlex.split(command.replace("SECONDS", f"{heard:.3f}"))
    assert argv[:3] == ["rehearse", "timeline", "fix"] and argv[3] == str(wav)
    assert main(argv[1:]) == 0
    out = capsys.readouterr()
    assert f"measure {first - 1}, ending there, is now 3/4" in out.err
    fixed = load_song_map(wav)
    starts = np.asarray(fixed.measure_start_s(np.arange(1, fixed.measure_count + 1)))
    assert _right(starts[starts < 23.0], true_down)[first - 1:].all()  # every measure from the pinned one on
    assert mir_eval.beat.f_measure(true_down, starts[starts < 23.0], 0.07) > 0.9
