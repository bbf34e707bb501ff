"""How sure the song's reading is (rehearse/music/reading_confidence.py, and what beats reports from it).

The figures that say the probability means what it says (calibration, AUC, who is warned on the fresh sets) come
from bench/fit_reading_confidence.py and are in bench/RESULTS.md; these tests check the evidence, the model file
and that what the analysis reports is that model on that evidence.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from bench.meter_corpus import Song, render
from rehearse.music.audio import load_audio
from rehearse.music.beats import (
    LOW_CONFIDENCE,
    MEASURE_LOW_CONFIDENCE,
    READING_CONFIDENCE_FILE,
    SongReading,
    analyse_audio,
    load_reading_confidence_model,
    sureness,
)
from rehearse.music.reading_confidence import (
    FEATURES,
    NO_RUNNER_UP,
    reading_evidence,
    reading_probability,
    shared_rest,
    tactus_offset,
)
from rehearse.music.trees import TreeEnsemble
from tests.conftest import require_program


def _row(**kw) -> dict[str, float]:
    args = {"probabilities": np.array([0.7, 0.2, 0.1]), "scores": np.array([1.5, 0.2, -1.0]), "partner": 0.05, "agreement": 2, "pair_doubt": 0.8,
            "subdivision_doubt": 1.0, "level": 2, "eighths": False, "pair": True, "jitter": 0.03,
            "tactus_offset": 0.1, "pulse": 0.6, "parts": {"accent": 1.2, "halves": -0.3},
            "measure_confidence": np.array([0.9, 0.8, 0.3, 0.2]),
            "unsure_below": MEASURE_LOW_CONFIDENCE} | kw
    return dict(zip(FEATURES, reading_evidence(**args)))


def test_the_evidence_is_what_the_readings_and_the_measures_say():
    row = _row()
    assert len(row) == len(FEATURES)
    assert row["probability"] == 0.7 and row["runner_up"] == 0.2 and row["partner"] == 0.05
    assert row["score"] == 1.5 and row["runner_up_score"] == 0.2 and row["pulse"] == 0.6
    assert row["accent"] == 1.2 and row["halves"] == -0.3 and row["repeat"] == 0.0  # a part not given counts 0
    assert row["agreement"] == 2 and row["level"] == 2 and row["pair"] == 1.0 and row["eighths"] == 0.0
    assert row["grid"] == pytest.approx(0.55) and row["grid_unsure"] == 0.5 and row["measures"] == 4
    # no measures laid: nothing is sure; a single reading has no runner-up
    bare = _row(probabilities=np.array([1.0]), scores=np.array([2.0]), measure_confidence=np.zeros(0))
    assert bare["grid"] == 0.0 and bare["grid_unsure"] == 1.0 and bare["measures"] == 0 and bare["runner_up"] == 0.0
    assert bare["runner_up_score"] == 2.0 - NO_RUNNER_UP
    assert tactus_offset(100.0, 100.0) == 0.0 and tactus_offset(200.0, 100.0) == pytest.approx(tactus_offset(50, 100))


def test_the_rest_of_the_probability_goes_to_the_other_readings_by_their_shares():
    rest = shared_rest(0.7, np.array([0.2, 0.1, 0.0]))
    assert rest == pytest.approx([0.2, 0.1, 0.0]) and rest.sum() == pytest.approx(0.3)
    assert shared_rest(0.4, np.array([0.5, 0.5])) == pytest.approx([0.3, 0.3])
    assert shared_rest(0.9, np.zeros(2)).tolist() == [0.0, 0.0]


def test_the_probability_is_the_models_log_odds_and_refuses_another_models_evidence():
    model = load_reading_confidence_model()
    row = np.array(list(_row().values()))
    raw = float(model.raw(row[None, :])[0])
    assert reading_probability(row, model).tolist() == pytest.approx([1.0 / (1.0 + np.exp(-raw))])
    # many songs at once: one probability each, in their order
    two = np.stack([row, row * 0.0])
    assert reading_probability(two, model).tolist() == pytest.approx([reading_probability(r, model)[0] for r in two])
    other = TreeEnsemble(tuple(reversed(FEATURES)), model.baseline, model.trees)
    with pytest.raises(ValueError, match="not this evidence"):
        reading_probability(row, other)


@pytest.fixture(scope="module")
def waltz(tmp_path_factory):
    require_program("fluidsynth")
    return render(Song("waltz", "3/4", 190.0, 1.0, 0.0, "pop", "timgm6mb", "dry", 20.0, 2170, "test"),
                  tmp_path_factory.mktemp("waltz"))[1]


def test_the_songs_confidence_is_the_installed_model_read_on_its_evidence(waltz):
    """What the analysis prints and warns under is the fitted file's trees on the evidence it reports (the
    column order the fit learned), not another figure: bench/RESULTS.md's calibration is about it."""
    res = analyse_audio(load_audio(waltz))
    reading = res.reading
    assert reading is not None and json.loads(READING_CONFIDENCE_FILE.read_text())["features"] == list(FEATURES)
    p = float(reading_probability(res.reading_evidence(), load_reading_confidence_model())[0])
    assert reading.confidence == pytest.approx(p) and reading.low == (p < LOW_CONFIDENCE)
    # the runner-up has a share of the rest, never more than the reading itself
    assert 0.0 <= reading.runner_up_confidence <= min(1.0 - p, p) + 1e-12
    assert res.to_json()["analysis"]["reading"]["confidence"] == pytest.approx(p, abs=1e-3)


def test_a_confidence_under_the_threshold_is_never_printed_as_the_threshold():
    assert sureness(0.987) == "0.987" and sureness(0.5) == "0.50" and sureness(0.996) == "1.00"
    reading = SongReading("4/4 at 138 bpm", "4/4", 138.0, 0.987, 0.9, "2/4 at 138 bpm", 0.013, True,
                          "rehearse timeline fix SONG --meter 2/4 --bpm 138 --downbeat 0.000")
    assert reading.line().startswith("4/4 at 138 bpm, 0.987; next: 2/4 at 138 bpm, 0.01")
    warning = reading.warning("my song.wav")
    assert warning is not None and f"(0.987 < {LOW_CONFIDENCE:g}: about 1 % of readings this sure are wrong)" in warning
    assert "rehearse timeline fix 'my song.wav' --meter 2/4" in warning  # runs as printed
