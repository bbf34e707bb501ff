"""How sure the song's reading (meter and tempo level) is, as a probability (issue 21, tenth round).

A reading is *right* when its meter is the song's and its tapped pulse is within 20 % of the true one (no
tempo octave, no 3:2 between 6/8 and 3/4): what bench/meter_corpus.py scores.  The evidence per song is what
the analysis already knows about its reading and does not fold into the readings' softmax: how the softmax
shares the probability (the best, the runner-up, the other half of a 4/4-2/4 or 12/8-6/8 pair), how many of
the single cues read the same, whether the halves of the measure tell the pair apart, whether the eighths the
reading puts between tracked beats were heard, how much the tracked pulse jumps, how far the tapped pulse lies
from its meter's dance tempi, and how sure the measures' downbeats are (their mean and the share under one
half: a wrong meter lays most of its downbeats wrong).

Boosted trees map the evidence to the probability; bench/fit_reading_confidence.py fits them on calibration
songs that neither the meter model nor the downbeat model was fitted on, so the analysis reads them as it reads
a new song.  Pure functions on numbers and arrays: the fitted file is read by :mod:`rehearse.music.beats`.
"""

from __future__ import annotations

import math

import numpy as np

from .trees import TreeEnsemble

NO_RUNNER_UP = 20.0  # a song with one reading: its runner-up's raw score is taken this far under the best's
# the best reading's parts of its score that the evidence also reads on their own (beats.reading_features)
PARTS = ("accent", "repeat", "subdivision", "halves")
FEATURES = ("probability", "runner_up", "partner", "score", "runner_up_score", "agreement", "pair_doubt",
            "subdivision_doubt", "level", "eighths", "pair", "jitter", "tactus_offset", "pulse", *PARTS, "grid",
            "grid_unsure", "measures")


def reading_evidence(probabilities: np.ndarray, scores: np.ndarray, partner: float, agreement: int,
                     pair_doubt: float, subdivision_doubt: float, level: int, eighths: bool, pair: bool, jitter: float,
                     tactus_offset: float, pulse: float, parts: dict[str, float], measure_confidence: np.ndarray,
                     unsure_below: float) -> np.ndarray:
    """One row in FEATURES order.

    ``probabilities``: the readings' softmax probabilities, best first; ``scores``: their raw scores (the meter
    model's log-odds that each is the true reading: low for all when none sounds like one, which the softmax
    hides); ``partner``: the probability of the other reading of the best one's halves pair (0 when none);
    ``agreement``: single cues (0..3) reading the same; the doubts: the factors (0..1] of ``beats.pair_doubt``
    and ``beats.subdivision_doubt``; ``level``: tatums per tracked pulse; ``eighths``: the meter is x/8;
    ``pair``: the meter is one of a halves pair; ``jitter``: ``beats.tracking_jitter``; ``tactus_offset``:
    |ln(tapped pulse / the meter's dance-tempo centre)|; ``pulse``: the onsets' periodicity at the tracked
    pulse; ``parts``: the best reading's PARTS (0 where missing); ``measure_confidence``: per measure, the
    probability that its downbeat is right; ``unsure_below``: the per-measure threshold the interface marks.
    """
    p = np.asarray(probabilities, dtype=float)
    raw = np.asarray(scores, dtype=float)
    conf = np.asarray(measure_confidence, dtype=float)
    grid = float(conf.mean()) if len(conf) else 0.0
    unsure = float(np.mean(conf < unsure_below)) if len(conf) else 1.0
    best = float(raw[0]) if len(raw) else 0.0
    return np.array([float(p[0]) if len(p) else 0.0, float(p[1]) if len(p) > 1 else 0.0, float(partner), best,
                     float(raw[1]) if len(raw) > 1 else best - NO_RUNNER_UP, float(agreement), float(pair_doubt),
                     float(subdivision_doubt), float(level), float(eighths), float(pair), float(jitter),
                     float(tactus_offset), float(pulse), *(float(parts.get(k, 0.0)) for k in PARTS), grid, unsure,
                     float(len(conf))])


def tactus_offset(tactus_bpm: float, centre_bpm: float) -> float:
    """|ln(tactus / centre)|: how far (natural-log units) a tapped pulse lies from its meter's dance tempi."""
    return abs(math.log(max(tactus_bpm, 1e-6) / max(centre_bpm, 1e-6)))


def reading_probability(evidence: np.ndarray, model: TreeEnsemble) -> np.ndarray:
    """Per row of ``evidence`` (:func:`reading_evidence`; one song or many), the probability (0..1) that the
    reading is right (``model``: boosted trees on FEATURES giving the log-odds)."""
    if model.features != FEATURES:
        raise ValueError(f"the model reads {', '.join(model.features)}, not this evidence")
    return model.probability(evidence)


def shared_rest(confidence: float, weights: np.ndarray) -> np.ndarray:
    """What is left of the probability after the best reading's ``confidence``, shared among the other readings
    in proportion to ``weights`` (their softmax probabilities): the runner-ups' confidences."""
    w = np.clip(np.asarray(weights, dtype=float), 0.0, None)
    total = float(w.sum())
    return (1.0 - confidence) * w / total if total > 0.0 else np.zeros(len(w))
