"""How sure each measure's downbeat is, as a probability (issue 21, ninth round).

A measure's downbeat is *right* when it lies within 70 ms of a downbeat a listener marks (mir_eval's window,
the one the bench's downbeat F-measure uses).  The evidence per measure is how clearly the chosen downbeat
phase beats every other phase of the measure, in the accents (the meter's template) and in the chords'
change on the downbeat, over the measure itself, over the measures around it and over the whole song; how
clearly the pulse stands out in the measure and in the song; and whether the meter counts eighths (x/8
measures are laid by a Viterbi that may slip an eighth, so a stretch of them can go wrong alone, while the
measures of x/4 share one phase).  Where the phases around a measure say another downbeat is better, the
margin turns negative; its size counts apart (``*_against``): that is how a slipped stretch shows.

Boosted trees map the evidence to the probability (a linear model could not: a click track's downbeat sounds a
higher tone and no chord changes, so the chords' cue reads it otherwise than a song's);
bench/fit_downbeat_confidence.py fits them on training songs, copies of them with a beat cut out or laid a whole
beat off, and click tracks; the held-out and fresh sets score them.  Pure functions on arrays: the fitted file is read by
:mod:`rehearse.music.beats`.
"""

from __future__ import annotations

import numpy as np

from .trees import TreeEnsemble

NEAR = 2  # measures either side of a measure in its "near" window (five measures: a phrase)

FEATURES = ("accent_here", "harmony_here", "accent_near", "harmony_near", "accent_song", "harmony_song",
            "clarity_here", "clarity_song", "eighths", "accent_near_against", "harmony_near_against")


def phase_sums(x: np.ndarray, pos: np.ndarray, weights: np.ndarray, measure_of_tatum: np.ndarray,
               n_measures: int) -> np.ndarray:
    """``n_measures x k``: per measure, the sum over its tatums of ``x * weights[(pos + s) % k]`` for each
    phase shift ``s`` (shift 0 is the reading's own downbeat)."""
    k = len(weights)
    shifted = np.stack([np.roll(weights, -s) for s in range(k)])  # row s: weights[(j + s) % k]
    out = np.zeros((n_measures, k))
    np.add.at(out, measure_of_tatum, x[:, None] * shifted[:, pos].T)
    return out


def window_mean(per_measure: np.ndarray, half: int | None) -> np.ndarray:
    """Each row of ``per_measure`` (measures x phases) averaged over the rows ``half`` either side (clipped at
    the ends); ``None``: over all rows."""
    n = len(per_measure)
    if n == 0:
        return per_measure
    if half is None:
        return np.broadcast_to(per_measure.mean(axis=0), per_measure.shape)
    c = np.concatenate([np.zeros((1, per_measure.shape[1])), np.cumsum(per_measure, axis=0)])
    i = np.arange(n)
    lo, hi = np.clip(i - half, 0, n), np.clip(i + half + 1, 0, n)
    return (c[hi] - c[lo]) / (hi - lo)[:, None]


def phase_margin(per_shift: np.ndarray) -> np.ndarray:
    """Per row: the reading's phase (column 0) less the best other phase (positive: the reading's is best; every
    meter has 4 or more phases)."""
    return per_shift[:, 0] - per_shift[:, 1:].max(axis=1)


def measure_evidence(accent: np.ndarray, harmony: np.ndarray, clarity: np.ndarray, pos: np.ndarray,
                     template: np.ndarray, measure_of_tatum: np.ndarray, n_measures: int,
                     eighths: bool) -> np.ndarray:
    """``n_measures x len(FEATURES)``: the evidence for each measure's downbeat (see the module docstring).

    ``accent``, ``harmony`` (z-scored chord change) and ``clarity`` (0..1) are per tatum, ``pos`` its position
    in its measure (0..k-1), ``template`` the meter's accent template and ``measure_of_tatum`` its measure.
    Accent margins are per tatum (divided by k, as the song's phase scores are), harmony margins per downbeat.
    """
    k = len(template)
    acc = phase_sums(accent, pos, template, measure_of_tatum, n_measures) / k
    har = phase_sums(harmony, pos, (np.arange(k) == 0).astype(float), measure_of_tatum, n_measures)
    count = np.bincount(measure_of_tatum, minlength=n_measures)[:n_measures]
    clear = np.bincount(measure_of_tatum, weights=clarity, minlength=n_measures)[:n_measures] / np.maximum(count, 1)
    cols = {}
    for tag, half in (("here", 0), ("near", NEAR), ("song", None)):
        cols[f"accent_{tag}"] = phase_margin(window_mean(acc, half))
        cols[f"harmony_{tag}"] = phase_margin(window_mean(har, half))
    cols["clarity_here"] = clear
    cols["clarity_song"] = np.full(n_measures, clear.mean() if n_measures else 0.0)
    cols["eighths"] = np.full(n_measures, 1.0 if eighths else 0.0)
    cols["accent_near_against"] = np.maximum(0.0, -cols["accent_near"])
    cols["harmony_near_against"] = np.maximum(0.0, -cols["harmony_near"])
    return np.stack([cols[f] for f in FEATURES], axis=1) if n_measures else np.zeros((0, len(FEATURES)))


def downbeat_probability(evidence: np.ndarray, model: TreeEnsemble) -> np.ndarray:
    """Per measure, the probability (0..1) that its downbeat is where a listener marks one (``model``: boosted
    trees on FEATURES giving the log-odds)."""
    if model.features != FEATURES:
        raise ValueError(f"the model reads {', '.join(model.features)}, not this evidence")
    return model.probability(evidence) if len(evidence) else np.zeros(0)


def unsure_stretches(confidence: np.ndarray, below: float, at_least: int) -> list[tuple[int, int]]:
    """(first, last) measure numbers (from 1) of each run of at least ``at_least`` measures whose confidence is
    under ``below``."""
    low = np.concatenate([[False], np.asarray(confidence) < below, [False]])
    edges = np.flatnonzero(np.diff(low.astype(np.int8)))
    starts, ends = edges[::2], edges[1::2]  # run i covers measures starts[i] + 1 .. ends[i]
    return [(int(a) + 1, int(b)) for a, b in zip(starts, ends) if b - a >= at_least]
