"""Beats, downbeats, meter and measures of a recording.

The pipeline, and who does what:

1. **Onsets** (librosa): a mel spectral-flux onset envelope at 11.6 ms hops,
   the same for the mel bands below 200 Hz (bass and kick), 8-band flux, a
   chromagram, and the new pitch classes per frame (``pitch_change``: where a
   slow attack's eighths show when its loudness hardly rises).
2. **Tatum** (ours): the fastest regular pulse the music is built on, normally
   the eighth note.  Its period is the onset autocorrelation peak between 110
   and 320 per minute best backed by its metrical multiples (2x and 4x, or 3x
   and 6x), which keeps it off a syncopated figure; halved while the half is
   still strong; refined at its 8x multiple (a frame is 4 % of an eighth).
   A pulse slower than 135 per minute is the beat itself: eighths go between.
   Where nothing is regular at 110-320 (a click at 90 has no eighths), the
   fastest pulse is looked for again at 50-112 per minute.
3. **Tracking** (the *engine*: librosa's dynamic-programming beat tracker,
   tightness 50) follows that tatum at its local rate, read from 6 s windows
   through the whole song (rubato, a Presto), walked back to the first sound.
   librosa was chosen over essentia after measuring both through this same
   pipeline (bench/audio.py); librosa is also ISC-licensed (essentia is
   AGPL-3.0, which would bind the product) and imports in 0.1 s (essentia
   2.8 s).  Essentia stays in the bench.  (A beat-pointer HMM of our own, as
   in madmom, found more of Clair de lune's eighths, 0.88 against 0.83, but
   lost their phase through the meter stage; it was not kept.)
4. **Meter and downbeats** (ours; neither library gives them): the measure
   length in tatums is how the music repeats (tatum-vector similarity k apart,
   above its neighbours); 4 tatums (2/4) becomes 8 (4/4) when the chords
   change on the 4/4 downbeat clearly more than in its middle, and a song too
   short to repeat is assumed 4/4 (flagged a guess).  Every tatum gets an
   accent: 0.5 z(onset) + z(bass onset) + z(run start), the last a durational
   accent (a note after a silent tatum starts a group: q e e e is 2+3).  Among
   meters of that length (3/4 or 6/8; 5/8 as 2+3 or 3+2) the accent template
   plus 0.5 x the harmonic change on the downbeat (half-measure chroma before
   against after) fits best wins, and fixes the downbeat phase: one for the
   whole song in x/4; in x/8 a tracker slip is allowed only where its period
   jumps by 8 %.  A downbeat on the first sound is preferred unless the cues
   clearly disagree (START_MARGIN).
   Since issue 21 the metrical level and the meter are read together (``metrical_readings``): the
   tracked pulse may be the eighth or a beat holding 2 or 3 eighths, and every (level, meter) reading
   is scored from the accents, the repetition, the measure-length-first choice above, onsets and new
   pitches where the level puts tatums, and per-meter dance-tempo priors; a softmax shares the probability
   among the readings, best first.  Meters of unequal groups (5/8, 7/8) are read on eighths tracked at
   their own rate, not on the pulse divided (a pulse of two eighths drifts through a 2+2+3), and also with
   the tracked pulse as their groups (eighths at 5/2 or 7/3 of it: ``group_readings``; issue 21, eleventh
   round).
   A measure of two alike halves (4/4 or 2/4, 12/8 or 6/8) is told by ``halves_contrast``: how steadily
   its downbeat stands out from its middle (the bass played harder, the chords' change, the accent).
   The song's confidence (``SongReading``) is the probability that its reading is right, meter and tempo
   level (issue 21, tenth round: ``reading_confidence``, boosted trees fitted by
   bench/fit_reading_confidence.py on calibration songs no other model was fitted on).  It is read from how
   the softmax shares the probability and from what the softmax cannot see: the single cues' agreement, a halves contrast that
   does not speak for the chosen one of its pair (``pair_doubt``: a 4/4 whose halves sound alike is a coin
   flip with 2/4, which is then named next), eighths put in that were never tracked, a jumping tracker, the
   tempo against the meter's dance tempi, and how sure the measures' downbeats are.  Below LOW_CONFIDENCE a
   warning names the ``timeline fix`` command.
   Which reading wins is learned, not set by hand (issue 21, fifth round): boosted decision trees on
   each reading's evidence (``reading_features``) give it a raw score, the log-odds that it is the
   song's true reading, and a softmax over the song's readings at a fitted temperature gives their
   probabilities.  They were fitted on 1,920 generated training songs (bench/meter_corpus.py's
   generator, 12 training seeds, 2 of them with sixteenth hi-hats) plus the real-file tests' recordings as anchors
   (bench/fit_meter_model.py), and are read once from rehearse/data/meter_model.json and evaluated
   in numpy (``rehearse.music.trees``).  The linear weights of the fourth round
   (rehearse/data/meter_weights.json, bench/fit_meter_weights.py) stay what each single cue is read
   with for the confidence's cue agreement.  The tuning, held-out and fresh sets are not fitted on.
5. **Measures**: the tatum grid (smoothed against frame jitter, moved earlier
   by the song's onset latency, ``attack_latency``: 12-70 ms, the slower its attacks the more) becomes a :class:`TempoMap` with one tempo
   per beat: the tempo curve.  Each measure gets a confidence: the probability
   that its downbeat is right (within 70 ms of a true one), from how clearly its
   downbeat beats the other phases in the accents and the chords' change, in the
   measure, around it and over the song (``downbeat_confidence``: boosted trees
   fitted by bench/fit_downbeat_confidence.py, with songs that change measure length
   mid-way and click tracks).  A song whose mean is under GRID_LOW, or a stretch of measures under
   MEASURE_LOW_CONFIDENCE, is warned of, naming the `timeline fix` that pins it.  A
   novelty curve over measure-wise chroma/timbre suggests where sections change;
   those come as markers of kind ``"suggestion"``.

Bad input: under 2.5 s is refused; no periodicity in the onsets ("no steady
pulse": noise, a drone) is refused; under 8 s the meter is flagged as a guess
and the confidences scaled down.

Cost: a 232 s song analyses in about 1.5 s warm on one quiet core; the metrical readings add
0.07 s (bench/RESULTS.md has the measured figures).  librosa's tracker is numba-compiled; numba caches the machine code
on disk, so only the very first run on a machine pays the compilation (~15 s).
"""

from __future__ import annotations

import functools
import json
import os
import shlex
from dataclasses import dataclass, field
from functools import lru_cache
from math import gcd
from pathlib import Path

import numpy as np

from . import numba_cache, reading_confidence
from .audio import ANALYSIS_SR, Audio, AudioError, load_audio
from .downbeat_confidence import FEATURES as DOWNBEAT_FEATURES
from .downbeat_confidence import downbeat_probability, measure_evidence, unsure_stretches
from .tempofile import tempo_file_text, tempo_map_from_toml
from .timeline import Marker, TempoMap, TimelineError, default_grouping
from .trees import TreeEnsemble, TreeModelError, ensemble_from_dict, finite_number

HOP = 256  # samples at 22.05 kHz: 11.6 ms per onset frame
N_FFT = 2048  # samples: the onset envelope's (and the new pitches') STFT window, 93 ms
BASS_HZ = 200.0  # the "bass" onset: mel bands below this (kick drum, bass line)
FPS = ANALYSIS_SR / HOP
MIN_BEAT_SECONDS = 2.5  # below this there are too few beats to call anything a pulse
MIN_METER_SECONDS = 8.0  # below this the meter is a guess; it is reported with low confidence
TATUM_BPM_RANGE = (110.0, 320.0)  # per minute: eighth notes of 55..160 bpm quarter notes
SLOW_TATUM_RANGE = (50.0, 112.0)  # per minute: where a song with no pulse at TATUM_BPM_RANGE is asked again
TICKS_PER_BEAT = 960
FOLLOW_TEMPO = True
TIGHTNESS = 50.0  # librosa beat_track: how strongly the tracker keeps its period against the onsets
LOCAL_WINDOW_S = 6.0  # s: the windows local_tatum_bpm reads the tatum rate in
# spectral flux peaks while a note's energy rises, after its start: tracked tatums were 12 ms late on
# clicks and 18-46 ms late on the rendered set (bench/audio.py), and the slower the attack the later (on
# 320 training songs: +23 ms after the written note for drums, +35 piano, +46 bowed strings; librosa#1052
# reports the same 20-60 ms on real records). The reported times are moved earlier by the song's own
# latency (attack_latency: LATENCY_PER_RISE x the half-rise time of its clear onset peaks, within
# LATENCY_RANGE_S); features are still read at the detector's own times, where its peaks are
ONSET_LATENCY_S = 0.020  # the latency of a song too short or too quiet to measure one
LATENCY_PER_RISE = 3.0  # fitted on 320 training songs (seeds 4141, 5151): residual spread 10.7 ms, 12.5 for a constant
LATENCY_RANGE_S = (0.012, 0.07)
ATTACK_PEAK_PERCENTILE = 90.0  # onset frames above this, and the largest within +-4 frames, are the clear attacks
NO_PULSE = 0.15  # onset autocorrelation at the tatum below this: no steady pulse to hang measures on
# a tatum whose own onset autocorrelation (mean removed, 1 at lag 0) is below this has no pulse of its own; a
# share of the beat's instead (0.05-0.2) moved twice as many songs off a right eighth, additive meters among them
WEAK_TATUM = 0.0
SLOW_TATUM_BPM = 135.0  # a tracked pulse slower than this is the beat itself: eighths are put between

# name -> (tatums per measure, numerator, denominator, grouping in tatums, prior per tatum)
METERS: dict[str, tuple[int, int, int, tuple[int, ...], float]] = {
    "4/4": (8, 4, 4, (2, 2, 2, 2), 0.06),
    "3/4": (6, 3, 4, (2, 2, 2), 0.02),
    "2/4": (4, 2, 4, (2, 2), -0.02),
    "6/8": (6, 6, 8, (3, 3), 0.02),
    "9/8": (9, 9, 8, (3, 3, 3), 0.0),
    "12/8": (12, 12, 8, (3, 3, 3, 3), -0.02),
    "5/8": (5, 5, 8, (2, 3), -0.02),
    "5/8 3+2": (5, 5, 8, (3, 2), -0.02),
    "7/8": (7, 7, 8, (2, 2, 3), -0.02),
    "7/8 3+2+2": (7, 7, 8, (3, 2, 2), -0.02),
}


class BeatError(AudioError):
    """A recording with no beat we can honestly report."""


MEASURE_LOW_CONFIDENCE = 0.5  # a measure below this is shown as unsure (timeline --json, the interface): its
# confidence is the probability that its downbeat is right (downbeat_confidence), so below it likelier wrong


def sureness(confidence: float) -> str:
    """A confidence as printed: two decimals, three where two would round it up to LOW_CONFIDENCE or over while
    it is under (0.987 is not shown as 0.99 beside a warning under 0.99)."""
    text = f"{confidence:.2f}"
    return f"{confidence:.3f}" if confidence < LOW_CONFIDENCE <= float(text) else text


@dataclass(frozen=True)
class SongReading:
    """The song's metrical reading as a person acts on it: what was found, how sure, what came next.

    ``confidence`` is the probability that the reading is right, its meter and its tempo level
    (``reading_confidence``); the runner-up's is its share of the rest (never above the reading's);
    ``grid`` is the mean measure confidence.
    """

    text: str  # "3/4 at 95 bpm"
    meter: str
    bpm: float  # quarter notes per minute
    confidence: float
    grid: float
    runner_up_text: str
    runner_up_confidence: float
    low: bool
    fix: str  # the `rehearse timeline fix` command that pins the runner-up (or this reading)
    pinned: bool = False  # the person gave the meter or the tempo

    def line(self) -> str:
        """``"3/4 at 95 bpm, 0.81; next: 9/8 at 95 dotted quarters per minute, 0.12; grid 0.74"``."""
        nxt = f"; next: {self.runner_up_text}, {self.runner_up_confidence:.2f}" if self.runner_up_text else ""
        return f"{self.text}, {sureness(self.confidence)}{nxt}; grid {self.grid:.2f}"

    def warning(self, song: str = "SONG") -> str | None:
        """The low-confidence warning naming the fix command, or None when the reading is sure enough."""
        if not self.low:
            return None
        song = shlex.quote(song)  # a path with spaces still runs as printed
        wrong = max(1, round(100 * (1.0 - self.confidence)))
        return (f"unsure of the meter and tempo ({sureness(self.confidence)} < {LOW_CONFIDENCE:g}: about {wrong} % "
                f"of readings this sure are wrong): {self.text}, or "
                f"{self.runner_up_text or 'something else'}? Listen, then pin it: "
                f"{self.fix.replace('SONG', song)} (or `rehearse timeline fix {song} --tap`)")

    def to_json(self) -> dict:
        return {"text": self.text, "meter": self.meter, "bpm": round(self.bpm, 2),
                "confidence": self.confidence, "grid_confidence": round(self.grid, 3),
                "runner_up": {"text": self.runner_up_text, "confidence": round(self.runner_up_confidence, 3)},
                "low_confidence": self.low, "threshold": LOW_CONFIDENCE, "fix": self.fix, "pinned": self.pinned,
                "grid_low": self.grid < GRID_LOW, "grid_threshold": GRID_LOW}


@dataclass
class Features:
    """Frame-wise analysis of one recording (frames of ``HOP`` samples)."""

    onset: np.ndarray  # full-band onset strength per frame
    bass: np.ndarray  # onset strength of the mel bands below ~200 Hz
    chroma: np.ndarray  # 12 x frames (chroma hop = 4 onset frames)
    timbre: np.ndarray  # n x frames, log-mel summary for section novelty (same hop as chroma)
    bands: np.ndarray  # 8 x frames: spectral flux in 8 groups of mel bands (the rhythm's colour)
    pitch: np.ndarray  # per onset frame: new pitch classes sounding (pitch_change)
    duration_s: float
    first_sound_s: float = 0.0  # first sample above 1 % of the peak (a song starting at sample 0 has no onset rise)
    latency_s: float = ONSET_LATENCY_S  # how late the onset peaks come after the notes start (attack_latency)

    @functools.cached_property
    def sounding_s(self) -> tuple[float, float] | None:
        """Detector times (s) of the first and last onset frames above 10 % of the envelope's 99th percentile
        (the first and last real sound); None for silence."""
        on = np.flatnonzero(self.onset > 0.1 * np.percentile(self.onset, 99))
        return (on[0] / FPS, on[-1] / FPS) if len(on) else None


@dataclass
class BeatAnalysis:
    """What the recording's analysis found; ``tempo_map`` is what every command uses."""

    tempo_map: TempoMap
    meter: str
    tatums_s: np.ndarray
    beats_s: np.ndarray
    downbeats_s: np.ndarray
    measure_confidence: np.ndarray
    meter_scores: dict[str, float]
    pulse_clarity: float
    tatum_bpm: float
    suggestions: list[tuple[int, str, float]] = field(default_factory=list)  # (measure, label, strength)
    engine: str = "librosa"
    warnings: list[str] = field(default_factory=list)
    readings: list = field(default_factory=list)  # Reading, best first (the few most probable)
    pinned: bool = False  # a person gave the meter or the tempo
    agreement: int = 3  # how many single cues read the same (cue_agreement)
    tracking_jitter: float = 0.0  # the tracked pulse's mean interval jump against its neighbours (tracking_jitter)
    all_readings: list = field(default_factory=list, repr=False)  # every Reading: the doubts, the runner-ups' shares
    # per measure, what measure_confidence is read from (downbeat_confidence.FEATURES; what its fit learns from)
    measure_evidence: np.ndarray = field(default_factory=lambda: np.zeros((0, len(DOWNBEAT_FEATURES))), repr=False)

    @functools.cached_property
    def reading(self) -> SongReading | None:
        """The whole song's reading with its confidence and runner-up (None without readings; worked out once:
        the analysis, its warnings and the commands all read it)."""
        if not self.readings:
            return None
        best = self.readings[0]
        grid = float(np.mean(self.measure_confidence)) if len(self.measure_confidence) else 0.0
        conf = 1.0 if self.pinned else float(reading_confidence.reading_probability(self.reading_evidence(),
                                                                                    reading_confidence_model())[0])
        every = self.all_readings or self.readings
        others = [r for r in every if r is not best]
        weight = [r.probability for r in others]
        pf = pair_doubt(best)
        partner = pair_partner(best, every)
        if pf < 1.0 and partner is not None and not self.pinned:
            # halves that do not tell 4/4 from 2/4 (or 12/8 from 6/8): the softmax gives the partner next to nothing
            # (the rest of the evidence is the same for both), so it gets at least what the halves doubt takes off
            # the best reading (a 3/4 read as 12/8 keeps its 3/4 next when that is likelier)
            i = others.index(partner)
            weight[i] = max(weight[i], best.probability * (1.0 - pf) / pf)
        rest = reading_confidence.shared_rest(conf, np.array(weight))
        j = int(np.argmax(rest)) if len(rest) else -1
        # never likelier than the reading itself (the rest is of the evidence against it, not all for the runner-up)
        nxt, nxt_conf = (others[j], min(float(rest[j]), conf)) if j >= 0 else (None, 0.0)
        alt = nxt or best
        fix = (f"rehearse timeline fix SONG --meter {alt.meter.split()[0]} --bpm {alt.bpm:.4g} "
               f"--downbeat {alt.downbeat_s:.3f}")
        return SongReading(best.text(), self.meter, best.bpm, conf, grid, nxt.text() if nxt else "",
                           nxt_conf, conf < LOW_CONFIDENCE, fix, self.pinned)

    def reading_evidence(self) -> np.ndarray:
        """The evidence the song's confidence is read from (reading_confidence.FEATURES; what its fit learns
        from); empty without readings."""
        if not self.readings:
            return np.zeros(0)
        best = self.readings[0]
        every = self.all_readings or self.readings
        partner = pair_partner(best, every)
        parts = reading_features(best)
        return reading_confidence.reading_evidence(
            np.array([r.probability for r in self.readings]), np.array([r.score for r in self.readings]),
            partner.probability if partner is not None else 0.0, self.agreement, pair_doubt(best),
            subdivision_doubt(best, self.all_readings), best.level, METERS[best.meter][2] == 8,
            best.meter in HALVES or best.meter in HALVES.values(), self.tracking_jitter,
            reading_confidence.tactus_offset(best.tactus_bpm, TACTUS_CENTRE[best.meter] * TACTUS_SCALE),
            self.pulse_clarity, {k: parts[k] for k in reading_confidence.PARTS}, self.measure_confidence,
            MEASURE_LOW_CONFIDENCE)

    def to_json(self) -> dict:
        """``TempoMap.to_json()`` plus per-measure confidence and an ``analysis`` block."""
        data = self.tempo_map.to_json()
        conf = self.measure_confidence
        for m in data["measures"]:
            i = m["index"] - 1
            m["confidence"] = float(conf[i]) if 0 <= i < len(conf) else 0.0
            m["low_confidence"] = m["confidence"] < MEASURE_LOW_CONFIDENCE
        data["analysis"] = {
            "engine": self.engine,
            "meter": self.meter,
            "meter_scores": {k: round(v, 4) for k, v in self.meter_scores.items()},
            "tatum_bpm": self.tatum_bpm,
            "pulse_clarity": self.pulse_clarity,
            "confidence": float(np.mean(conf)) if len(conf) else 0.0,
            "beats_s": [round(float(t), 4) for t in self.beats_s],
            "downbeats_s": [round(float(t), 4) for t in self.downbeats_s],
            "suggested_sections": [
                {"measure": m, "label": lab, "strength": round(s, 3), "suggestion": True}
                for m, lab, s in self.suggestions
            ],
            "warnings": list(self.warnings),
        }
        reading = self.reading
        if reading is not None:
            data["analysis"]["reading"] = reading.to_json()
            data["analysis"]["readings"] = [
                {"text": r.text(), "meter": r.meter, "bpm": round(r.bpm, 2), "probability": round(r.probability, 3),
                 "downbeat_s": round(r.downbeat_s, 3)} for r in self.readings]
        return data


# -- features -------------------------------------------------------------------------


def features(audio: Audio) -> Features:
    """Onset envelopes, chroma, new pitches and a timbre summary (librosa, imported here: it is heavy)."""
    librosa = numba_cache.librosa()

    y = audio.samples
    if audio.sr != ANALYSIS_SR:
        raise AudioError(f"{audio.source}: analysis needs {ANALYSIS_SR} Hz samples, got {audio.sr}")
    power = np.abs(librosa.stft(y, n_fft=N_FFT, hop_length=HOP)) ** 2  # one STFT for the mel bands and the pitches
    mel = librosa.feature.melspectrogram(S=power, sr=ANALYSIS_SR, n_mels=64, fmax=8000)
    logmel = librosa.power_to_db(mel, ref=np.max)
    onset = librosa.onset.onset_strength(S=logmel, sr=ANALYSIS_SR, hop_length=HOP)
    freqs = librosa.mel_frequencies(n_mels=64, fmax=8000)
    low = freqs < BASS_HZ
    bass = librosa.onset.onset_strength(S=logmel[low], sr=ANALYSIS_SR, hop_length=HOP)
    coarse = np.abs(librosa.stft(y, n_fft=4096, hop_length=4 * HOP)) ** 2
    # the tuning once, for both chromas (chroma_stft would estimate it again from each spectrogram: slow at HOP)
    tuning = librosa.estimate_tuning(S=coarse, sr=ANALYSIS_SR, bins_per_octave=12)
    chroma = librosa.feature.chroma_stft(S=coarse, sr=ANALYSIS_SR, tuning=tuning)
    # timbre for section novelty: 16 coarse log-mel bands at the chroma hop
    timbre = logmel[:, ::4].reshape(16, 4, -1).mean(axis=1)
    flux = np.maximum(0.0, np.diff(logmel, axis=1, prepend=logmel[:, :1]))
    bands = flux.reshape(8, 8, -1).mean(axis=1)
    pitch = pitch_change(librosa.feature.chroma_stft(S=power, sr=ANALYSIS_SR, tuning=tuning))
    loud = np.flatnonzero(np.abs(y) > 0.01 * float(np.max(np.abs(y))))
    first = float(loud[0]) / ANALYSIS_SR if len(loud) else 0.0
    onset = onset.astype(np.float64)
    return Features(onset, bass.astype(np.float64), chroma.astype(np.float64),
                    timbre.astype(np.float64), bands.astype(np.float64), pitch, audio.duration_s, first,
                    attack_latency(onset))


PITCH_LAG = 4  # onset frames (46 ms): a bowed or blown note's pitch takes this long to settle
# onset frames the rise is moved later by: a pitch change then peaks where the onset envelope peaks for the same
# change (legato steps of a synthetic tone: both 10-25 ms after it; n_fft / 2 + PITCH_LAG put it 33 ms later)
PITCH_SHIFT = 5


def pitch_change(chroma: np.ndarray) -> np.ndarray:
    """Per onset frame: how much new pitch class sounds against ``PITCH_LAG`` frames before (unitless, >= 0).

    ``chroma`` is 12 x frames at the onset hop. A new note shows here however slowly it starts (strings, a
    flute, through reverb), where the onset envelope's loudness rise can be too small to see; the frames are
    put on the onset envelope's time base (PITCH_SHIFT).
    """
    rise = np.maximum(0.0, chroma[:, PITCH_LAG:] - chroma[:, :-PITCH_LAG]).sum(axis=0)
    return np.concatenate([np.zeros(PITCH_SHIFT), rise])[: chroma.shape[1]].astype(np.float64)


def attack_latency(onset: np.ndarray) -> float:
    """How late (s) the onset envelope's peaks come after the notes start, from how slowly they rise.

    The clear peaks (above ``ATTACK_PEAK_PERCENTILE``, each the largest within
    +-4 frames) are averaged, each scaled to 1 at its top; the time from half
    height to the top, times ``LATENCY_PER_RISE``, within ``LATENCY_RANGE_S``.
    Fewer than 4 clear peaks: ``ONSET_LATENCY_S``.
    """
    back = 10  # frames before a peak that are read: 116 ms, longer than a bowed attack's rise
    if len(onset) < 2 * back:
        return ONSET_LATENCY_S
    windows = np.lib.stride_tricks.sliding_window_view(np.pad(onset, 4, mode="edge"), 9)
    peaks = np.flatnonzero((onset >= windows.max(axis=1)) & (onset > np.percentile(onset, ATTACK_PEAK_PERCENTILE)))
    peaks = peaks[(peaks >= back) & (peaks < len(onset) - 4)]
    if len(peaks) < 4:
        return ONSET_LATENCY_S
    rises = onset[peaks[:, None] + np.arange(-back, 1)[None, :]]
    profile = (rises / rises[:, -1:]).mean(axis=0)
    half = profile.min() + 0.5 * (1.0 - profile.min())
    below = np.flatnonzero(profile < half)
    i = int(below[-1]) + 1 if len(below) else 0  # the first frame of the last stretch at or above half height
    frac = (profile[i] - half) / max(profile[i] - profile[i - 1], 1e-12) if i > 0 else 0.0
    rise_s = (back - (i - frac)) / FPS
    return float(np.clip(LATENCY_PER_RISE * rise_s, *LATENCY_RANGE_S))


def _autocorr(x: np.ndarray, max_lag: int) -> np.ndarray:
    """Autocorrelation of ``x`` (mean removed) for lags 0..max_lag, by FFT."""
    x = x - x.mean()
    n = 1 << int(np.ceil(np.log2(2 * len(x))))
    f = np.fft.rfft(x, n)
    ac = np.fft.irfft(f * np.conj(f), n)[: max_lag + 1]
    return ac / max(ac[0], 1e-12)


def pulse_strength(onset: np.ndarray, bpm: float) -> float:
    """Autocorrelation of the onset envelope at 1-4 tatum periods, the best (0 = no pulse, 1 = a click)."""
    lag = FPS * 60.0 / bpm
    ac = _autocorr(onset, min(int(4 * lag) + 2, len(onset) - 1))
    vals = [ac[int(round(m * lag)) + d] for m in (1, 2, 3, 4) for d in (-1, 0, 1) if int(round(m * lag)) + d < len(ac)]
    return float(max(vals)) if vals else 0.0


def tatum_bpm(onset: np.ndarray, hint_bpm: float | None = None,
              bpm_range: tuple[float, float] = TATUM_BPM_RANGE) -> float:
    """The tatum rate per minute: the onset periodicity best backed by its 2x or 3x multiple.

    ``hint_bpm`` (a quarter-note tempo a person gave) fixes the tatum at twice it.
    """
    if hint_bpm is not None:
        return 2.0 * float(hint_bpm)
    lo, hi = bpm_range
    max_lag = int(np.ceil(FPS * 60.0 / lo * 6)) + 2
    ac = _autocorr(onset, min(max_lag, len(onset) - 1))
    peak = np.maximum(ac, np.maximum(np.roll(ac, 1), np.roll(ac, -1)))  # +-1 frame: multiples are not whole lags
    lags = np.arange(int(np.floor(FPS * 60.0 / hi)), int(np.ceil(FPS * 60.0 / lo)) + 1)
    lags = lags[(lags >= 1) & (6 * lags < len(ac) - 1)]
    if len(lags) == 0:
        raise BeatError("too short to find a pulse")
    # own strength + the metrical hierarchy above it (beat and half measure: 2x and 4x, or 3x and 6x);
    # a syncopated figure (a funk groove's dotted eighths) repeats too, but nothing regular is built on it
    simple = peak[2 * lags] + peak[4 * lags]
    compound = peak[3 * lags] + peak[6 * lags]
    score = ac[lags] + 0.5 * np.maximum(simple, compound)
    best = int(lags[int(np.argmax(score))])
    divisions: tuple[int, ...] = (2,)
    if ac[best] < WEAK_TATUM:
        # chosen for the pulse above it alone, with no periodicity of its own: string pads (a pizzicato beat
        # under slow bowed attacks) give 1.5 and 1 eighth under a dotted quarter the same hierarchy, and the
        # tie fell either way. The beat is what sounds: the tracker follows it, and its readings divide it in
        # 2 and 3; here it is divided, in 2 or in 3, only where a division holds half its strength
        best = max((peak[2 * best], 2 * best), (peak[3 * best], 3 * best))[1]
        divisions = (2, 3)
    # the tatum is the fastest regular pulse: divide the period while the division is in range and holds
    # at least half the strength (the eighths under a quarter-note pulse)
    while True:
        divs = [(peak[int(round(best / d))], int(round(best / d))) for d in divisions if best / d >= lags[0]]
        divs = [dv for dv in divs if dv[0] >= 0.5 * peak[best]]
        if not divs:
            break
        best = max(divs)[1]
    # one frame is 4 % of an eighth at 280 per minute, enough for the tracker to drift: refine the period
    # at its 2x, 4x and 8x multiples (8 tatums: a measure of 4/4), each search centred on the last estimate
    long = _autocorr(onset, min(8 * best + 12, len(onset) - 1))
    period = float(best)
    for mult in (1, 2, 4, 8):
        centre = int(round(mult * period))
        if centre + 2 >= len(long):
            break
        i = centre - 1 + int(np.argmax(long[centre - 1:centre + 2]))
        a, b, c = long[i - 1], long[i], long[i + 1]
        denom = a - 2 * b + c
        frac = 0.5 * (a - c) / denom if abs(denom) > 1e-12 else 0.0
        period = (i + float(np.clip(frac, -0.5, 0.5))) / mult
    return 60.0 * FPS / period


def local_tatum_bpm(onset: np.ndarray, bpm: float, window_s: float = 6.0, step_s: float = 1.0) -> np.ndarray:
    """The tatum rate per onset frame, from the autocorrelation of 6 s windows within 1/1.25..1.25 of ``bpm``.

    Each window's period is the best lag (with its double) near the global one,
    parabola-refined; the values are median-smoothed over 5 windows and
    interpolated to every frame.
    """
    n = len(onset)
    win, step = int(window_s * FPS), int(step_s * FPS)
    period = FPS * 60.0 / bpm
    if n < win + 2:
        return np.full(n, bpm)
    starts = np.arange(0, n - win + 1, step)
    segs = np.lib.stride_tricks.sliding_window_view(onset, win)[starts]
    segs = segs - segs.mean(axis=1, keepdims=True)
    size = 1 << int(np.ceil(np.log2(2 * win)))
    f = np.fft.rfft(segs, size, axis=1)
    ac = np.fft.irfft(f * np.conj(f), size, axis=1)[:, : int(2.6 * period) + 3]
    ac = ac / np.maximum(ac[:, :1], 1e-12)
    lags = np.arange(max(int(period / 1.25), 2), int(period * 1.25) + 1)
    lags = lags[2 * lags + 1 < ac.shape[1]]
    score = ac[:, lags] + 0.5 * ac[:, 2 * lags]
    best = lags[np.argmax(score, axis=1)]
    rows = np.arange(len(best))
    a, b, c = ac[rows, best - 1], ac[rows, best], ac[rows, best + 1]
    denom = a - 2 * b + c
    frac = np.where(np.abs(denom) > 1e-12, 0.5 * (a - c) / np.where(np.abs(denom) > 1e-12, denom, 1.0), 0.0)
    local = 60.0 * FPS / (best + np.clip(frac, -0.5, 0.5))
    pad = np.pad(local, 2, mode="edge")
    local = np.median(np.lib.stride_tricks.sliding_window_view(pad, 5), axis=1)
    centres = starts + win / 2
    return np.interp(np.arange(n), centres, local)


def track_tatums(feat: Features, bpm: float, engine: str = "librosa", audio: Audio | None = None) -> np.ndarray:
    """Tatum times (s) through the song at about ``bpm`` per minute, with the given engine.

    ``"librosa"`` (the product's engine) follows our tatum directly.  ``"essentia"``
    (bench comparison only: AGPL-3.0) cannot be told a tempo above 208 per minute,
    so its multi-feature tracker runs in 40-208 and its beats are split into
    tatums at the nearest whole ratio to ``bpm``; it needs ``audio``.
    """
    if engine == "essentia":
        if audio is None:
            raise TimelineError("the essentia engine needs the audio samples")
        beats = engine_beats(audio, "essentia")
        if len(beats) < 2:
            return beats
        ratio = max(1, int(round(bpm / (60.0 / float(np.median(np.diff(beats)))))))
        k = np.arange(ratio * (len(beats) - 1) + 1) / ratio
        # essentia reports onsets a little earlier than our detector; put them on its time base
        t = np.interp(k, np.arange(len(beats)), beats) + feat.latency_s
        return _from_first_sound(feat, t[t >= 0])
    if engine != "librosa":
        raise TimelineError(f"unknown beat engine {engine!r}")
    librosa = numba_cache.librosa()

    # the tracker always follows the local rate: a steady song's local rate is its one rate anyway, and a
    # rule that kept one period when the rates' inter-quartile spread was under 3 % lost Bach's Presto
    # (5 % of the first minute, 20 % faster), and with it the beat for the rest of the song
    tempo: float | np.ndarray = local_tatum_bpm(feat.onset, bpm, window_s=LOCAL_WINDOW_S) if FOLLOW_TEMPO else bpm
    _, frames = librosa.beat.beat_track(onset_envelope=feat.onset, sr=ANALYSIS_SR, hop_length=HOP,
                                        bpm=tempo, tightness=TIGHTNESS, trim=False, units="frames")
    return _from_first_sound(feat, np.asarray(frames, dtype=np.float64) / FPS)


def _from_first_sound(feat: Features, t: np.ndarray) -> np.ndarray:
    """Tatums between the first and last real sound, walked back to the first sound at the first period.

    A tracker keeps walking through silence, and often settles a few tatums in.
    """
    if feat.sounding_s is None:
        return np.zeros(0)
    first, last = min(feat.sounding_s[0], feat.first_sound_s) - 0.05, feat.sounding_s[1] + 0.05
    return _back_to_first_sound(feat, t[(t >= first) & (t <= last)])


def _back_to_first_sound(feat: Features, grid: np.ndarray) -> np.ndarray:
    """``grid`` (detector time) extended back at its first period by the whole periods between the song's first
    onset and its first tatum (the tatums are the envelope's peaks, ``feat.latency_s`` after the notes)."""
    if feat.sounding_s is None or len(grid) < 2:
        return grid
    period = grid[1] - grid[0]
    back = int(np.round((grid[0] - feat.sounding_s[0] - feat.latency_s) / period))
    if back <= 0:
        return grid
    return np.concatenate([grid[0] - period * np.arange(back, 0, -1), grid])


def engine_beats(audio: Audio, engine: str) -> np.ndarray:
    """Plain library beats, as the library gives them (the bench's peers): librosa or essentia."""
    if engine == "librosa":
        librosa = numba_cache.librosa()

        _, beats = librosa.beat.beat_track(y=audio.samples, sr=audio.sr, units="time")
        return np.asarray(beats, dtype=np.float64)
    if engine == "essentia":
        import essentia.standard as es  # AGPL-3.0: bench only, never a runtime dependency

        y = _resample_to(audio, 44_100)
        beats, _ = es.BeatTrackerMultiFeature()(y)
        return np.asarray(beats, dtype=np.float64)
    raise TimelineError(f"unknown beat engine {engine!r}")


def _resample_to(audio: Audio, sr: int) -> np.ndarray:
    from scipy.signal import resample_poly

    g = gcd(audio.sr, sr)
    return resample_poly(audio.samples, sr // g, audio.sr // g).astype(np.float32)


# -- accents, meter and downbeats ------------------------------------------------------


def _zscore(x: np.ndarray) -> np.ndarray:
    s = x.std()
    return (x - x.mean()) / s if s > 1e-12 else np.zeros_like(x)


def _peak_near(env: np.ndarray, frames: np.ndarray, radius: int = 2) -> np.ndarray:
    """Largest envelope value within ``radius`` frames of each frame index."""
    idx = np.clip(frames[:, None] + np.arange(-radius, radius + 1)[None, :], 0, len(env) - 1)
    return env[idx].max(axis=1)


# onset, bass onset, run start (see tatum_accents); harmonic change is scored separately, at the downbeat
# only (harmonic_change).  The weights are a small grid's best on the rendered bench set (bench/audio.py),
# so those figures flatter the method; the extras and the annotated sample are the check.
ACCENT_WEIGHTS = (0.5, 1.0, 1.0)


def _onset_presence(env: np.ndarray, frames: np.ndarray, span: int = 8) -> np.ndarray:
    """Per tatum, its onset peak against the loudest within ``span`` tatums either side (0..1)."""
    o = _peak_near(env, frames)
    pad = np.pad(o, span, mode="edge")
    local = np.lib.stride_tricks.sliding_window_view(pad, 2 * span + 1).max(axis=1)[: len(o)]
    return np.clip(o / np.maximum(local, 1e-9), 0.0, 1.0)


def tatum_accents(feat: Features, tatums: np.ndarray, weights: tuple[float, float, float] | None = None) -> np.ndarray:
    """One accent per tatum: weighted z(onset) + z(bass onset) + z(run start), unitless.

    The run start is a durational accent (Povel & Essens 1985): a note after a
    tatum with no onset begins a group (in q e e e of 5/8, the second group
    starts on the eighth after the quarter's silent half).
    """
    return combine_accents(accent_components(feat, tatums), weights)


def combine_accents(components: tuple[np.ndarray, np.ndarray, np.ndarray],
                    weights: tuple[float, float, float] | None = None) -> np.ndarray:
    """:func:`tatum_accents` from its :func:`accent_components` (``weights``: ACCENT_WEIGHTS unless given)."""
    (zo, zb, zg), (wo, wb, wg) = components, weights or ACCENT_WEIGHTS
    return wo * zo + wb * zb + wg * zg


def accent_components(feat: Features, tatums: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per tatum, z-scored: the onset peak, the bass onset peak and the run start (see tatum_accents)."""
    frames = np.round(tatums * FPS).astype(np.int64)
    o = _peak_near(feat.onset, frames)
    b = _peak_near(feat.bass, frames)
    present = _onset_presence(feat.onset, frames)
    run_start = present * (1.0 - np.concatenate([present[:1], present[:-1]]))
    return _zscore(o), _zscore(b), _zscore(run_start)


def accent_profile(components: tuple[np.ndarray, ...], accent: np.ndarray, harmony_down: float, name: str,
                   phase: int) -> dict[str, float]:
    """Where a reading at ``phase`` puts the accents (z units): on its downbeats each cue's mean
    (``down_onset``, ``down_bass``, ``down_run``, and the chords' change ``down_harmony``), the accent's mean on
    its other pulse starts (``pulse_accent``: beats in x/4, groups in x/8) and within pulses (``within_accent``).
    The accent template weighs these in one fixed proportion; the fit weighs them apart."""
    k, _, _, groups, _ = METERS[name]
    pos = (np.arange(len(accent)) + phase) % k
    starts = np.zeros(k, dtype=bool)
    starts[np.cumsum((0,) + groups[:-1])] = True
    down, pulse, within = pos == 0, starts[pos] & (pos != 0), ~starts[pos]

    def mean(x: np.ndarray, sel: np.ndarray) -> float:
        return float(x[sel].mean()) if sel.any() else 0.0

    zo, zb, zg = components
    return {"down_onset": mean(zo, down), "down_bass": mean(zb, down), "down_run": mean(zg, down),
            "down_harmony": float(harmony_down), "pulse_accent": mean(accent, pulse),
            "within_accent": mean(accent, within)}


def harmonic_change(feat: Features, tatums: np.ndarray, width: int) -> np.ndarray:
    """Per tatum, z-scored chroma change across it: cosine distance of the mean chroma of the
    ``width`` tatums before against the ``width`` from it.  Chords change on downbeats (Goto 2001)."""
    cf = np.clip(np.round(tatums * FPS / 4).astype(np.int64), 0, feat.chroma.shape[1] - 1)  # chroma hop: 4 frames
    csum = np.concatenate([np.zeros((12, 1)), np.cumsum(feat.chroma, axis=1)], axis=1)
    edges = np.concatenate([cf, [feat.chroma.shape[1]]])
    seg = (csum[:, edges[1:]] - csum[:, edges[:-1]]) / np.maximum(np.diff(edges), 1)  # mean chroma per tatum
    n = seg.shape[1]
    cs = np.concatenate([np.zeros((12, 1)), np.cumsum(seg, axis=1)], axis=1)
    i = np.arange(n)
    before = cs[:, i] - cs[:, np.clip(i - width, 0, n)]
    after = cs[:, np.clip(i + width, 0, n)] - cs[:, i]
    before = before / np.maximum(np.linalg.norm(before, axis=0), 1e-9)
    after = after / np.maximum(np.linalg.norm(after, axis=0), 1e-9)
    return _zscore(1.0 - np.sum(before * after, axis=0))


def meter_template(name: str) -> np.ndarray:
    """Expected accent per tatum position of a measure, zero-mean and unit-norm.

    Downbeat 1, start of each pulse 0.5, other beats 0.25, tatums between beats 0.
    """
    k, num, den, groups, _ = METERS[name]
    w = np.zeros(k)
    per_beat = 2 if den == 4 else 1
    w[::per_beat] = 0.25
    w[np.cumsum((0,) + groups[:-1])] = 0.5
    w[0] = 1.0
    w = w - w.mean()
    return w / np.linalg.norm(w) * np.sqrt(k)  # mean square 1: scores compare across measure lengths


def viterbi_positions(accent: np.ndarray, template: np.ndarray, slip_log: np.ndarray,
                      first: int | None = None, pin: tuple[int, int] | None = None) -> np.ndarray:
    """Position in the measure (0..k-1) of every tatum, best matching the accent template.

    Each tatum advances one position; at tatum ``i`` the tracker may instead have
    missed one (advance two) or added one (stay), at log-probabilities ``slip_log[i] = (skip, stay)``.
    ``first`` fixes the first tatum's position, ``pin=(i, j)`` tatum ``i``'s.
    """
    k = len(template)
    n = len(accent)
    emit = accent[:, None] * template[None, :]  # n x k
    if first is not None:
        emit[0] += np.where(np.arange(k) == first % k, 0.0, -1e9)
    if pin is not None:
        emit[pin[0]] += np.where(np.arange(k) == pin[1] % k, 0.0, -1e9)
    score = emit[0].copy()
    back = np.zeros((n, k), dtype=np.int8)  # 0 advance, 1 skip, 2 stay
    for i in range(1, n):
        cand = np.stack([np.roll(score, 1), np.roll(score, 2) + slip_log[i, 0], score + slip_log[i, 1]])
        choice = np.argmax(cand, axis=0)
        back[i] = choice
        score = cand[choice, np.arange(k)] + emit[i]
    pos = np.zeros(n, dtype=np.int64)
    pos[-1] = int(np.argmax(score))
    for i in range(n - 1, 0, -1):
        pos[i - 1] = (pos[i] - (1, 2, 0)[back[i, pos[i]]]) % k
    return pos


def slip_costs(tatums: np.ndarray) -> np.ndarray:
    """Log-probabilities (n x 2: skip, stay) that the tracker missed or added a tatum before each one.

    Practically never where the tracker's period is steady; plausible where an interval
    is 20 % off the local median (the tracker catching up with rubato).
    """
    n = len(tatums)
    dt = np.diff(tatums, prepend=tatums[0] - (tatums[1] - tatums[0] if n > 1 else 0.25))
    pad = np.pad(dt, 4, mode="edge")
    med = np.median(np.lib.stride_tricks.sliding_window_view(pad, 9), axis=1)
    ratio = dt / np.maximum(med, 1e-6)
    # the tracker's beats fall on onset frames: ODD_FRAMES of that rounding is never a slip
    odd = ODD_INTERVAL + ODD_FRAMES / (np.maximum(med, 1e-6) * FPS)
    # a short interval may hide an extra tatum (stay), a long one a missed tatum (skip); not the other way
    stay = np.where(ratio < 1.0 - odd, SLIP_LOG_ODD, SLIP_LOG_STEADY)
    skip = np.where(ratio > 1.0 + odd, SLIP_LOG_ODD, SLIP_LOG_STEADY)
    return np.stack([skip, stay], axis=1)


def phase_scores(accent: np.ndarray, template: np.ndarray) -> np.ndarray:
    """Accent score per tatum of each phase: phase ``f`` puts tatum ``i`` at position ``(i + f) % k``.

    The tracker walks the tatum at a steady period, so the measure positions
    advance one per tatum; the whole song has one phase.  (A Viterbi that let
    the position slip to chase accents was tried: it traded real measures for
    drum accents.)
    """
    k = len(template)
    n = len(accent)
    pattern = np.bincount(np.arange(n) % k, weights=accent, minlength=k)  # summed accent per i mod k
    # score(f) = sum_j pattern[j] * template[(j + f) % k]
    shifted = np.stack([np.roll(template, -f) for f in range(k)])
    return shifted @ pattern / max(n, 1)


# songs mostly begin on a downbeat: the phase that puts one on the first sound wins unless the best
# phase leads it by more than START_MARGIN x (best - median phase score), i.e. unless it is clearly
# below a typical phase.  Drum grooves put the loudest accents on 2 and 4 (or the kick on 3), so the
# best phase alone is often a beat or half a bar off.  1.5 was measured on the rendered set: 1.0 kept
# the demo drummer a beat off, 2.0 cost the Debussy 9/8 (bench/audio.py); `timeline fix` corrects it.
START_MARGIN = 1.5
ODD_INTERVAL = 0.08  # an interval this far off the local median period is "odd" ...
ODD_FRAMES = 1.0  # ... plus this many onset frames
SLIP_LOG_STEADY = -1e6  # a missed/extra tatum where the tracker's period is steady: never (-40 was outbid by
# a few dozen measures of accents, which undid the first-sound prior right after the start)
SLIP_LOG_ODD = -3.0  # where its period jumps by 8 %: payable by a few measures of clearly better accents
BAR_PRIOR = {4: -0.02, 5: 0.0, 6: 0.0, 7: 0.0, 8: 0.03, 9: 0.0, 12: -0.01}  # 4/4 is the common case


def tatum_vectors(feat: Features, tatums: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per tatum: the 8-band onset pattern and the chroma, columns unit-norm after removing the mean."""
    frames = np.clip(np.round(tatums * FPS).astype(np.int64), 0, feat.bands.shape[1] - 1)
    idx = np.clip(frames[:, None] + np.arange(-2, 3)[None, :], 0, feat.bands.shape[1] - 1)
    rhythm = feat.bands[:, idx].max(axis=2)
    cf = np.clip(np.round(tatums * FPS / 4).astype(np.int64), 0, feat.chroma.shape[1] - 1)
    out = []
    for v in (rhythm, feat.chroma[:, cf]):
        v = v - v.mean(axis=1, keepdims=True)
        out.append(v / np.maximum(np.linalg.norm(v, axis=0, keepdims=True), 1e-9))
    return out[0], out[1]


def bar_periodicity(feat: Features, tatums: np.ndarray) -> dict[int, float]:
    """How strongly the music repeats every k tatums, for each measure length k we know.

    The mean cosine similarity of tatum vectors (rhythm and harmony) k apart,
    above the average of its neighbours k-1 and k+1 (which removes the slow
    decay of sustained harmony), plus half the same at 2k: a measure repeats,
    and so does a pair of measures.
    """
    rhythm, chroma = tatum_vectors(feat, tatums)
    n = len(tatums)
    max_lag = 2 * max(BAR_PRIOR) + 1
    sim = np.zeros(max_lag + 2)
    for lag in range(1, min(max_lag + 2, n)):
        sim[lag] = float(np.mean(np.sum(rhythm[:, :-lag] * rhythm[:, lag:], axis=0))
                         + np.mean(np.sum(chroma[:, :-lag] * chroma[:, lag:], axis=0)))
    rel = np.zeros_like(sim)
    rel[2:-1] = sim[2:-1] - 0.5 * (sim[1:-2] + sim[3:])
    return {k: float(rel[k] + 0.5 * rel[2 * k]) + p for k, p in BAR_PRIOR.items() if 2 * k + 1 < n}


def harmony_width(k: int) -> int:
    """Tatums either side over which a measure of ``k`` tatums compares its chords: half a measure."""
    return max(2, k // 2)


def downbeat_harmony(harmony: np.ndarray, k: int) -> np.ndarray:
    """Per phase ``f`` (tatum ``i`` at position ``(i + f) % k``): mean harmonic change on the downbeats."""
    n = len(harmony)
    per_res = np.bincount(np.arange(n) % k, weights=harmony, minlength=k) / np.maximum(
        np.bincount(np.arange(n) % k, minlength=k), 1)
    return per_res[(-np.arange(k)) % k]


HARMONY_WEIGHT = 0.5  # chords changing on the downbeat (harmonic_change), in accent-template units
# a song that repeats every 4 tatums may be in 4/4 with halves that sound alike (Bach's prelude repeats its
# figure every half measure): 4/4 wins over 2/4 when its chords change on its downbeat more than at its
# middle by this much (z units of harmonic change).  Only 2/4 is doubled: 4/4 is the commoner meter by far,
# while 6/8 against 12/8 or 3/4 against 6/4 stays with how the music repeats.
DOUBLE_CONTRAST = 0.5
SHORT_SONG_METER = "4/4"  # what a recording too short for bar_periodicity is assumed to be (flagged a guess)


def _phase_and_score(accent: np.ndarray, name: str, harmony: dict[int, np.ndarray] | None,
                     pin: tuple[int, int] | None) -> tuple[int, float, np.ndarray]:
    """Best downbeat phase of meter ``name``, its score and the per-phase downbeat harmony."""
    k = METERS[name][0]
    ph = phase_scores(accent, meter_template(name))
    dh = np.zeros(k)
    if harmony is not None and harmony_width(k) in harmony:
        dh = downbeat_harmony(harmony[harmony_width(k)], k)
        ph = ph + HARMONY_WEIGHT * dh
    if pin is not None:
        f = (pin[1] - pin[0]) % k
    else:
        f = int(np.argmax(ph))
        lead = ph[f] - float(np.median(ph))
        if ph[0] >= ph[f] - START_MARGIN * lead:
            f = 0
    return f, float(ph[f]) + METERS[name][4], dh


def choose_meter(accent: np.ndarray, only: str | None = None, pin: tuple[int, int] | None = None,
                 periodicity: dict[int, float] | None = None,
                 slips: np.ndarray | None = None, harmony: dict[int, np.ndarray] | None = None,
                 ) -> tuple[str, np.ndarray, dict[str, float]]:
    """Best meter, its tatum positions and every candidate's score.

    The measure length (in tatums) comes from ``periodicity`` (how the music
    repeats), doubled where the harmony says the repeat is half a measure
    (DOUBLE_CONTRAST); among meters of that length (3/4 or 6/8; 5/8 as 2+3 or
    3+2) the accent template plus the harmonic change on the downbeat decides,
    and fixes the downbeat phase (``harmony``: width -> per-tatum change).
    """
    names = [only] if only else list(METERS)
    if periodicity and not only:
        k_best = max(periodicity, key=periodicity.__getitem__)
        lengths = {v[0] for v in METERS.values()}
        if k_best == 4 and 2 * k_best in lengths and harmony is not None:
            longer = [_phase_and_score(accent, nm, harmony, pin) for nm in names if METERS[nm][0] == 2 * k_best]
            f, _, dh = max(longer, key=lambda scored: scored[1])  # the best-scoring meter of twice the length
            contrast = dh[f] - dh[(f + k_best) % (2 * k_best)]
            if contrast > DOUBLE_CONTRAST:
                k_best = 2 * k_best
        names = [n for n in names if METERS[n][0] == k_best] or names
    elif not only:
        # too short to hear how it repeats (under two measures of any length): the commonest meter, as a guess
        names = [SHORT_SONG_METER]
    scores: dict[str, float] = {}
    phases: dict[str, int] = {}
    n = len(accent)
    for name in names:
        phases[name], scores[name], _ = _phase_and_score(accent, name, harmony, pin)
    best = max(scores, key=scores.__getitem__)
    k, f = METERS[best][0], phases[best]
    if slips is None or METERS[best][2] == 4:
        # in x/4 a slipped eighth would put the downbeat between beats: one phase for the song
        path = (np.arange(n) + f) % k
    else:
        path = viterbi_positions(accent, meter_template(best), slips, first=f, pin=pin)
    if periodicity:
        scores = {f"{k} tatums": v for k, v in periodicity.items()} | scores
    return best, path, scores


# -- the metrical reading: level and meter together (issue 21) ---------------------------------
#
# The tracked pulse may be the eighth, or a beat with eighths between (a fast 4/4 whose eighths are
# weak), or a dotted-quarter beat with three eighths in it.  Each reading is a metrical level (how many
# tatums each tracked pulse holds: 1, 2 or 3) and a meter on those tatums.  Its score adds what the
# music says (the accent template at its best downbeat phase, with the chords' change on the
# downbeat; how the music repeats at the measure's length; onsets found where the level puts tatums
# between the tracked ones) to priors over tempo: the tactus (the tapped pulse) of dance music sits
# near TACTUS_CENTRE per minute and a measure near BAR_CENTRE_S seconds (a waltz is 3/4 at 80-200, not
# 9/8 at twice that).  The scores become probabilities with a softmax (the fitted temperature): the
# song's confidence and its runner-up reading.  The numbers below were chosen on the tuning half of
# bench/meter_corpus.py (the W_* weights are now only the fit's prior: fitted() is what scores).

METRICAL_LEVELS = (1, 2, 3)
MAX_TATUM_BPM = 440.0  # per minute: a level that puts tatums faster than this is not read
# a slow pulse may be the measure itself: string pads in 5/8 or 7/8 sound only the bass's downbeat, and no
# division in 2 or 3 reaches the eighth (28 of the 51 training songs without a true reading); it is also read
# divided into 5 or 7 eighths, as the meters of that length only
BAR_LEVELS = (5, 7)
# the tapped pulse per minute at the middle of each meter's dance tempi (not fitted: ballroom and folk
# tempi): 4/4 foxtrot, cha-cha and pop ~120, rumba 100, jive 176; 2/4 polka and paso doble ~120; 3/4 the
# slow waltz 84-90 to the Viennese 174-180; 6/8 jigs 100-120 dotted quarters (ballads 50-60); 9/8 slip
# jigs; 12/8 slow blues and shuffles 50-80; 5/8 and 7/8 Balkan dances, 2-3 eighth groups at ~100-140
TACTUS_CENTRE = {"4/4": 120.0, "2/4": 115.0, "3/4": 123.0, "6/8": 100.0, "9/8": 80.0, "12/8": 65.0,
                 "5/8": 110.0, "5/8 3+2": 110.0, "7/8": 110.0, "7/8 3+2+2": 110.0}
TACTUS_SCALE = 0.8  # every centre times this (tuning set: the corpus' songs are played a little slow)
TACTUS_WIDTH = 0.24  # natural-log units: a tactus 1.27x off its centre costs W_TACTUS / 2
BAR_CENTRE_S = 2.3  # s: a typical measure
BAR_WIDTH = 1.0  # natural-log units
# The weights below are the hand-set ones of the first three rounds (tuning half only).  Since the fourth
# round the analysis scores with the weights fitted on a training corpus (fitted(), loaded from
# rehearse/data/meter_weights.json; bench/fit_meter_weights.py), and these are the prior the fit is
# centred on: a feature with little evidence in the training songs keeps its hand weight.
W_ACCENT = 1.0
W_REPEAT = 0.45  # bar_periodicity at the measure's length (its main say is through W_HIERARCHY)
W_TACTUS = 0.5
W_BAR = 0.1
W_SUBDIVISION = 3.0
W_HIERARCHY = 0.75  # the meter choose_meter gives at this level (measure length first, from how the music repeats)
W_HALVES = 0.35  # halves_contrast - HALVES_BIAS, on the longer reading of HALVES only
HALVES_BIAS = 1.6
LEVEL_BIAS = {1: 0.0, 2: -0.75, 3: -0.5}  # a level puts tatums the tracker did not find: it must earn them
HAND_TEMPERATURE = 0.2  # score units per e-fold of probability
# below this the reading is flagged and the `timeline fix` command is named.  The confidence is the probability that
# the reading is right (reading_confidence), so this warns unless 99 readings in 100 as sure are right: a wrong meter
# shifts every count of the show, and listening to check costs a minute.  On the calibration songs' cross-validation
# (bench/fit_reading_confidence.py: 958 songs, 74 wrong meters, 872 right readings) 0.95 warns 69 wrong meters and
# 138 right readings, 0.97 69 and 183, 0.99 73 and 335, 0.995 74 and 499; the confidence before (a product of
# doubts) under its 0.75 warned 73 and 481
LOW_CONFIDENCE = 0.99
# below this mean measure confidence (the share of downbeats likely right) the measures themselves are flagged
# (the reading may be right and its bar lines off: a 7/8 tracked in pairs of eighths, a rubato the tracker lost).
# With the downbeat model's probabilities, on 1,914 training songs (cross-validated): 0.5-0.8 flag none of the
# songs with right downbeats; 0.7 flags most of those with over a quarter wrong that the stretches do not
GRID_LOW = 0.7
# a reading under this is likelier wrong than right: its measures are not pinned one stretch at a time (a stretch
# pinned in the middle of a song in the wrong meter fixes nothing), the whole song is warned of instead
READING_DOUBTFUL = 0.5
UNSURE_STRETCH = 2  # measures in a row under MEASURE_LOW_CONFIDENCE that are warned of on their own
MAX_STRETCH_WARNINGS = 3
# the evidence of a reading that is weighted (reading_features): its parts, the halves term, and one-hots
EVIDENCE = ("accent", "repeat", "tactus", "bar", "subdivision", "hierarchy", "halves")
# where a reading puts the accents (accent_profile): weighed by the fit alone (prior 0), 0 in a file without them
INSERTED_APART = ("accent", "repeat", "hierarchy")  # reading_features: their extra weight on inserted levels
PROFILE = ("down_onset", "down_bass", "down_run", "down_harmony", "pulse_accent", "within_accent")
HAND_WEIGHTS: dict[str, float] = {
    "accent": W_ACCENT, "repeat": W_REPEAT, "tactus": W_TACTUS, "bar": W_BAR, "subdivision": W_SUBDIVISION,
    "hierarchy": W_HIERARCHY, "halves": W_HALVES} | {f"level:{k}": v for k, v in LEVEL_BIAS.items()}
WEIGHTS_FILE = Path(__file__).resolve().parents[1] / "data" / "meter_weights.json"


class ReadingWeightsError(BeatError):
    """The reading weights file is missing or broken (an installation fault, not the song's): one error line."""


@dataclass(frozen=True)
class ReadingWeights:
    """What bench/fit_meter_weights.py fitted and the analysis still uses: the linear feature weights (score
    units) each single cue is read with (cue_agreement).  The file's temperature and confidence factors are
    the linear baseline's; the analysis takes its own from the ranking model (:class:`ReadingModel`)."""

    weights: dict[str, float]


def _fitted_json(path: Path, what: str, script: str) -> tuple[object, str]:
    """A fitted file's JSON and the hint every error about it ends with (``what``: "weights are", "model is")."""
    hint = f"it is written by {script} and installed with rehearse (reinstall, or re-run the fit)"
    try:
        return json.loads(Path(path).read_text(encoding="utf-8")), hint
    except FileNotFoundError:
        raise ReadingWeightsError(f"{path}: the meter reading {what} missing; {hint}") from None
    except (OSError, ValueError, RecursionError) as err:  # RecursionError: JSON nested deeper than the parser goes
        name = what.rsplit(" ", 1)[0]
        raise ReadingWeightsError(f"{path}: the meter reading {name} cannot be read ({err}); {hint}") from None


def load_reading_weights(path: Path = WEIGHTS_FILE) -> ReadingWeights:
    """The fitted reading weights file (rehearse/data/meter_weights.json), checked.

    Raises :class:`ReadingWeightsError` naming the file when it is missing, not JSON, or lacks
    a finite weight for every evidence in EVIDENCE.
    """
    data, hint = _fitted_json(path, "weights are", "bench/fit_meter_weights.py")
    weights = data.get("weights") if isinstance(data, dict) else None
    if not isinstance(weights, dict) or not all(
            isinstance(k, str) and finite_number(v) for k, v in weights.items()):
        raise ReadingWeightsError(f"{path}: 'weights' must map feature names to finite numbers; {hint}")
    missing = [k for k in EVIDENCE if k not in weights]
    if missing:
        raise ReadingWeightsError(f"{path}: no weight for {', '.join(missing)}; {hint}")
    return ReadingWeights({k: float(v) for k, v in weights.items()})


MODEL_FILE = Path(__file__).resolve().parents[1] / "data" / "meter_model.json"


@dataclass(frozen=True)
class ReadingModel:
    """What bench/fit_meter_model.py fitted: boosted trees giving each reading a raw score (log-odds that it is
    the song's true reading) and the softmax temperature over a song's readings (raw-score units per e-fold).
    (Files fitted before the tenth round also carry the factors of the song's confidence then, a 'confidence'
    block: it is not read.)"""

    trees: TreeEnsemble
    temperature: float


def load_reading_model(path: Path = MODEL_FILE) -> ReadingModel:
    """The fitted ranking model (rehearse/data/meter_model.json), checked; :class:`ReadingWeightsError` naming
    the file when it is missing, not JSON, or not a well-formed model."""
    data, hint = _fitted_json(path, "model is", "bench/fit_meter_model.py")
    try:
        ensemble = ensemble_from_dict(data)
    except TreeModelError as err:
        raise ReadingWeightsError(f"{path}: not a reading model ({err}); {hint}") from None
    d = data if isinstance(data, dict) else {}  # ensemble_from_dict has refused anything else
    temperature = d.get("temperature")
    if not finite_number(temperature) or temperature <= 0:
        raise ReadingWeightsError(f"{path}: 'temperature' must be a positive number; {hint}")
    return ReadingModel(ensemble, float(temperature))


@functools.lru_cache(maxsize=1)
def reading_model() -> ReadingModel:
    """The installed ranking model (:data:`MODEL_FILE`), read once, at the first analysis (as :func:`fitted`)."""
    return load_reading_model(MODEL_FILE)


DOWNBEAT_MODEL_FILE = Path(__file__).resolve().parents[1] / "data" / "downbeat_confidence.json"


def _tree_model(path: Path, kind: str, script: str, features: tuple[str, ...]) -> TreeEnsemble:
    """A fitted file of boosted trees on ``features`` (``kind``: "downbeat model"), checked; one
    :class:`ReadingWeightsError` line naming the file and ``script`` when it is missing, not JSON, or not that model."""
    data, hint = _fitted_json(path, f"{kind} is", script)
    try:
        ensemble = ensemble_from_dict(data)
    except TreeModelError as err:
        raise ReadingWeightsError(f"{path}: not a {kind} ({err}); {hint}") from None
    if ensemble.features != features:
        raise ReadingWeightsError(f"{path}: 'features' must be {', '.join(features)} in that order; {hint}")
    return ensemble


def load_downbeat_model(path: Path = DOWNBEAT_MODEL_FILE) -> TreeEnsemble:
    """The fitted per-measure downbeat model (rehearse/data/downbeat_confidence.json: boosted trees on
    downbeat_confidence.FEATURES), checked (:func:`_tree_model`)."""
    return _tree_model(path, "downbeat model", "bench/fit_downbeat_confidence.py", DOWNBEAT_FEATURES)


@functools.lru_cache(maxsize=1)
def downbeat_model() -> TreeEnsemble:
    """The installed downbeat model (:data:`DOWNBEAT_MODEL_FILE`), read once, at the first analysis."""
    return load_downbeat_model(DOWNBEAT_MODEL_FILE)


READING_CONFIDENCE_FILE = Path(__file__).resolve().parents[1] / "data" / "reading_confidence.json"


def load_reading_confidence_model(path: Path = READING_CONFIDENCE_FILE) -> TreeEnsemble:
    """The fitted song-confidence model (rehearse/data/reading_confidence.json: boosted trees on
    reading_confidence.FEATURES), checked (:func:`_tree_model`)."""
    return _tree_model(path, "confidence model", "bench/fit_reading_confidence.py", reading_confidence.FEATURES)


@functools.lru_cache(maxsize=1)
def reading_confidence_model() -> TreeEnsemble:
    """The installed song-confidence model (:data:`READING_CONFIDENCE_FILE`), read once, at the first analysis."""
    return load_reading_confidence_model(READING_CONFIDENCE_FILE)


@functools.lru_cache(maxsize=1)
def fitted() -> ReadingWeights:
    """The installed reading weights (:data:`WEIGHTS_FILE`), read once, when a song is first analysed: a broken file
    fails that analysis in one error line, not every command that imports this module."""
    return load_reading_weights(WEIGHTS_FILE)


def meter_family(name: str) -> str:
    """``"simple"`` (x/4), ``"compound"`` (6/8, 9/8, 12/8: pulses of three eighths) or ``"additive"`` (5/8, 7/8)."""
    k, _, den, groups, _ = METERS[name]
    if den == 4:
        return "simple"
    return "compound" if all(g == 3 for g in groups) else "additive"


def tactus_per_minute(name: str, tatum_bpm: float) -> float:
    """The tapped pulse of ``name`` on tatums at ``tatum_bpm`` per minute (a 2+3 pulse counts as 2.5 tatums)."""
    k, _, _, groups, _ = METERS[name]
    return tatum_bpm * len(groups) / k if meter_family(name) != "simple" else tatum_bpm / 2.0


def quarter_bpm(name: str, tatum_bpm: float) -> float:
    """Quarter notes per minute (what ``--bpm`` takes) of ``name`` on eighth tatums at ``tatum_bpm``."""
    return tatum_bpm / 2.0


def subdivide(tatums: np.ndarray, level: int) -> np.ndarray:
    """``level`` evenly spaced tatums in every interval of ``tatums`` (level 1: unchanged)."""
    if level == 1 or len(tatums) < 2:
        return tatums
    frac = np.arange(level) / level
    inner = tatums[:-1, None] + np.diff(tatums)[:, None] * frac[None, :]
    return np.concatenate([inner.ravel(), tatums[-1:]])


def subdivision_onsets(feat: Features, tatums: np.ndarray, level: int, envelope: np.ndarray | None = None) -> float:
    """Onsets at the tatums a level puts between the tracked ones, against those on the tracked ones (0..1);
    ``envelope`` instead of the onset envelope (the same time base)."""
    env = feat.onset if envelope is None else envelope
    if level == 1 or len(tatums) < 3:
        return 0.0
    fine = subdivide(tatums, level)
    frames = np.round(fine * FPS).astype(np.int64)
    on = _peak_near(env, np.clip(frames, 0, len(env) - 1), 1)
    inserted = np.arange(len(fine)) % level != 0
    return float(np.clip(on[inserted].mean() / max(on[~inserted].mean(), 1e-9), 0.0, 1.0))


# a measure of two alike halves is also read as the half (4/4 as 2/4, 12/8 as 6/8): the longer reading must
# show its downbeat differs from its middle, measure after measure (halves_contrast)
HALVES = {"4/4": "2/4", "12/8": "6/8"}
HALVES_CLIP = 3.0  # each cue's contrast is clipped to +-this (a steady contrast has a tiny spread, a huge z)
LOW_ROWS = slice(0, 2)  # Features.timbre rows of the lowest mel bands (bass notes and kick, below ~250 Hz)


def _paired_z(x: np.ndarray, first: np.ndarray, second: np.ndarray) -> float:
    """Mean of ``x[first] - x[second]`` over its spread (ddof 1), clipped to +-HALVES_CLIP; NaN with < 3 pairs."""
    if len(first) < 3:
        return float("nan")
    d = x[first] - x[second]
    return float(np.clip(d.mean() / max(float(d.std(ddof=1)), 1e-6), -HALVES_CLIP, HALVES_CLIP))


def low_loudness(feat: Features, grid: np.ndarray) -> np.ndarray:
    """Per tatum, the loudest low-band level (dB) in the chroma frame at it and the next (46 ms each)."""
    low = feat.timbre[LOW_ROWS].mean(axis=0)
    cf = np.round(grid * FPS / 4).astype(np.int64)
    idx = np.clip(cf[:, None] + np.arange(2)[None, :], 0, len(low) - 1)
    return low[idx].max(axis=1)


def halves_contrast(feat: Features, grid: np.ndarray, accent: np.ndarray, harmony: np.ndarray, k: int,
                    phase: int) -> float:
    """How steadily each measure's downbeat stands out from its middle (3 x the median of three paired z).

    Tatum ``i`` is at position ``(i + phase) % k``.  The cues: the low band's loudness
    (the bass note or kick of the downbeat played harder), the chords' change and the
    onset accent.  Alike halves give about 0; a real measure of two halves gives 2-9.  NaN under three
    measures: no evidence either way.
    """
    n = len(grid)
    pos = (np.arange(n) + phase) % k
    down = np.flatnonzero(pos == 0)
    down = down[down + k // 2 < n]
    mid = down + k // 2
    z = [_paired_z(low_loudness(feat, grid), down, mid), _paired_z(harmony, down, mid), _paired_z(accent, down, mid)]
    # the median, not the sum: one cue alone must not make a measure (a 3/4 click's low band, steady to a
    # hundredth of a dB, gave a huge z for 4/4; the sum also did worse on the tuning set with the clicks right)
    return 3.0 * float(np.median(z))


@dataclass
class Reading:
    """One metrical reading of the song: a meter on tatums ``level`` to each tracked pulse, and its score."""

    meter: str
    level: int
    tatum_bpm: float  # eighths per minute
    phase: int  # tatum 0 of the level's grid is at position ``phase`` of the measure
    score: float
    parts: dict[str, float]
    probability: float = 0.0
    downbeat_s: float = 0.0  # the reading's first downbeat (s), what `timeline fix --downbeat` takes
    # eighths tracked at their own rate (retracked_readings, group_readings), else None: the level's division of the
    # tracked pulse
    grid: np.ndarray | None = field(default=None, compare=False, repr=False)

    @property
    def bpm(self) -> float:
        """Quarter notes per minute."""
        return quarter_bpm(self.meter, self.tatum_bpm)

    @property
    def tactus_bpm(self) -> float:
        return tactus_per_minute(self.meter, self.tatum_bpm)

    def text(self) -> str:
        """``"3/4 at 95 bpm"``: the meter and its tapped pulse (dotted quarters in 6/8, eighths in 7/8)."""
        fam = meter_family(self.meter)
        name = self.meter.split()[0]
        if fam == "simple":
            return f"{name} at {self.bpm:.0f} bpm"
        if fam == "compound":
            return f"{name} at {self.tactus_bpm:.0f} dotted quarters per minute"
        return f"{name} at {self.tatum_bpm:.0f} eighths per minute"


def reading_parts(feat: Features, tatums: np.ndarray, tbpm: float, level: int, names: list[str],
                  pin: tuple[int, int] | None) -> list[Reading]:
    """Every candidate meter in ``names`` at one metrical level, with the parts of its score (unweighted)."""
    grid = subdivide(tatums, level)
    rate = tbpm * level
    pin_l = (pin[0] * level, pin[1]) if pin is not None else None
    components = accent_components(feat, grid)
    accent = combine_accents(components)  # tatum_accents, its parts kept
    harmony = {w: harmonic_change(feat, grid, w) for w in {harmony_width(METERS[n][0]) for n in names}}
    period = bar_periodicity(feat, grid)
    if not period and len(names) > 1:
        # too short to hear how it repeats: the commonest meter, as a guess (of those asked)
        names = [SHORT_SONG_METER] if SHORT_SONG_METER in names else names[:1]
    sub = subdivision_onsets(feat, tatums, level)
    # the same for new pitches: slow attacks (strings, a flute) show their eighths there, not in the onsets
    sub_pitch = subdivision_onsets(feat, tatums, level, feat.pitch)
    by_length = choose_meter(accent, None, pin_l, period, None, harmony)[0] if len(names) > 1 else names[0]
    out = []
    phased = {name: _phase_and_score(accent, name, harmony, pin_l) for name in names}
    # the longer reading of each pair in HALVES, at its own phase: the pair's contrast (both readings carry it)
    contrast = {name: halves_contrast(feat, grid, accent, harmony[harmony_width(METERS[name][0])],
                                      METERS[name][0], phased[name][0])
                for name in names if name in HALVES}
    for short_of in [long for long in contrast if HALVES[long] in names]:
        contrast[HALVES[short_of]] = contrast[short_of]
    for name in names:
        k = METERS[name][0]
        f, acc, dh = phased[name]
        tactus = tactus_per_minute(name, rate)
        bar_s = 60.0 / rate * k
        parts = {"accent": acc, "repeat": period.get(k, 0.0) if period else 0.0,
                 "contrast": contrast.get(name, 0.0),
                 "pair": 1.0 if name in HALVES else (-1.0 if name in contrast else 0.0),
                 "hierarchy": float(name == by_length),
                 "tactus_z": np.log(tactus / (TACTUS_SCALE * TACTUS_CENTRE[name])) / TACTUS_WIDTH,
                 "bar": -0.5 * (np.log(bar_s / BAR_CENTRE_S) / BAR_WIDTH) ** 2,
                 "subdivision": sub, "subdivision_pitch": sub_pitch} | accent_profile(components, accent, dh[f], name, f)
        first = grid[min((k - f) % k, len(grid) - 1)] - feat.latency_s
        parts["tactus"] = -0.5 * parts["tactus_z"] ** 2
        out.append(Reading(name, level, rate, f, 0.0, {k2: float(v) for k2, v in parts.items()},
                           downbeat_s=max(0.0, float(first))))
    return out


def halves_term(parts: dict[str, float]) -> float:
    """The pair's say (HALVES), on the longer reading: its contrast over HALVES_BIAS (a steady downbeat every
    measure is evidence for that measure against any other; taking it only from the shorter reading, so that
    neither could gain over other meters, did worse on the tuning set: 23-24 of 32 meters against 26)."""
    c = parts.get("contrast", 0.0)
    return c - HALVES_BIAS if parts.get("pair", 0.0) > 0 and np.isfinite(c) else 0.0


def reading_features(r: Reading) -> dict[str, float]:
    """What a reading's score weighs (unitless): the evidence (EVIDENCE), a one-hot of its level
    (``level:2``) and of its meter (``meter:6/8``: the per-meter prior), and ``tactus_shift:6/8``, its
    tactus in widths from the meter's centre (signed: a weight on it moves the centre of the tempo prior)."""
    p = r.parts
    f = {k: float(p.get(k, 0.0)) for k in EVIDENCE + PROFILE if k != "halves"}
    f["halves"] = halves_term(p)
    f["subdivision_pitch"] = float(p.get("subdivision_pitch", 0.0))
    f[f"level:{r.level}"] = 1.0
    f[f"meter:{r.meter}"] = 1.0
    f[f"tactus_shift:{r.meter}"] = float(p.get("tactus_z", 0.0))
    if r.level > 1:  # on eighths put between tracked beats (a click, a slow pulse) the cues may weigh otherwise
        for k in INSERTED_APART:
            f[f"{k}@inserted"] = f[k]
    return f


def _weighted(r: Reading, overrides: dict[str, float], weights: dict[str, float] | None = None) -> float:
    """The reading's score: its features (reading_features) times ``weights`` (the fitted ones), ``overrides`` first."""
    w = (fitted().weights if weights is None else weights) | overrides
    return sum(w.get(k, 0.0) * v for k, v in reading_features(r).items())


# the cues one at a time (with the tempo priors): what each alone would read.  A reading all three
# agree on is as sure as its probability; each that disagrees takes 0.2 off its confidence's factor
CUES = {"accents": {"repeat": 0.0, "hierarchy": 0.0}, "repetition": {"repeat": 2.0, "hierarchy": 0.0},
        "measure length first": {"hierarchy": 5.0}}


def score_readings(readings: list[Reading], model: ReadingModel | None = None) -> list[Reading]:
    """Raw scores (the ranking model's log-odds) and softmax probabilities, best first (the installed model unless
    given).  The linear weights (:func:`fitted`) stay what the single cues are read with (cue_agreement)."""
    m = reading_model() if model is None else model
    if not readings:
        return readings
    raw = m.trees.raw(m.trees.rows([reading_features(r) for r in readings]))
    for r, v in zip(readings, raw):
        r.score = float(v)
    return _ranked(readings, m.temperature)


def _ranked(readings: list[Reading], temperature: float) -> list[Reading]:
    """``readings`` best first by score, with softmax probabilities at ``temperature`` (score units)."""
    if not readings:
        return readings
    readings.sort(key=lambda r: -r.score)
    s = np.array([r.score for r in readings])
    w = np.exp((s - s.max()) / temperature)
    for r, p in zip(readings, w / w.sum()):
        r.probability = float(p)
    return readings


# two doubts the softmax over readings cannot see, evidence of the song's confidence (reading_confidence): a measure
# of two halves whose downbeat barely stands out (HALVES_SURE contrast units either side of HALVES_BIAS leave it
# half as sure), and eighths put between tracked beats that the other subdivision's onsets speak against
HALVES_SURE = 1.5
SUBDIVISION_DOUBT = 5.0  # per unit of subdivision_onsets by which the other inserted level (2 or 3) has more


def tracking_jitter(tatums: np.ndarray) -> float:
    """Mean |interval / median of its 9 neighbours - 1| of tracked tatums: 0.01-0.04 steady or rubato,
    over 0.08 where the tracker jumps between pulses (string pads)."""
    if len(tatums) < 4:
        return 0.0
    dt = np.diff(tatums)
    pad = np.pad(dt, 4, mode="edge")
    med = np.median(np.lib.stride_tricks.sliding_window_view(pad, 9), axis=1)
    return float(np.mean(np.abs(dt / np.maximum(med, 1e-6) - 1.0)))


def subdivision_doubt(best: Reading, readings: list[Reading] | None = None) -> float:
    """Factor (0..1] on a reading that puts two or three eighths in each tracked beat: how much more the other
    subdivision's onsets are heard (1.0 for a reading on the tracked pulse, or without the other readings)."""
    if best.level <= 1 or not readings:
        return 1.0
    other = max((r.parts.get("subdivision", 0.0) for r in readings if r.level in (2, 3) and r.level != best.level),
                default=0.0)
    return 1.0 / (1.0 + SUBDIVISION_DOUBT * max(0.0, other - best.parts.get("subdivision", 0.0)))


def pair_doubt(best: Reading) -> float:
    """Factor (0.5..1] on a reading of a HALVES pair (4/4 or 2/4, 12/8 or 6/8): how clearly the halves contrast
    speaks for it; 1.0 for a reading outside the pairs."""
    f = 1.0
    if best.parts.get("pair", 0.0) != 0.0:
        # sided: the contrast must speak *for* the chosen reading (over the bias for the longer, under it for
        # the shorter).  A 4/4 kept by the rest of the evidence while its halves sound alike is a guess between
        # two meters (it was sure before, when only the distance from the bias counted: 2/4 songs read as 4/4
        # at 0.8-0.99, unwarned).  Sharing the pair's other evidence so that the contrast alone decides was
        # tried and not kept: real 4/4 recordings (bench/audio.py's drummer, Debussy, Bach, tonejs drums,
        # CountryStrum) have contrasts of -0.04..1.6, as low as the corpus' 2/4 grooves (0.05-0.86), and
        # all came out 2/4; for 12/8 against 6/8 it read the fast 6/8 jig as 12/8
        margin = best.parts["pair"] * (best.parts.get("contrast", 0.0) - HALVES_BIAS)  # NaN: too short to tell
        f *= 0.5 + 0.5 * float(np.clip(margin / HALVES_SURE, 0.0, 1.0)) if np.isfinite(margin) else 0.5
    return f


def pair_partner(best: Reading, readings: list[Reading]) -> Reading | None:
    """The other reading of ``best``'s HALVES pair at the same level (4/4 for 2/4, 6/8 for 12/8), if read."""
    other = HALVES.get(best.meter) or next((long for long, short in HALVES.items() if short == best.meter), None)
    return next((r for r in readings if r.meter == other and r.level == best.level), None)


def cue_agreement(readings: list[Reading], weights: dict[str, float] | None = None) -> int:
    """How many of the single cues (CUES) read what all of them together read (0..3): the same reading, so the
    same meter, level and rate (two readings of 7/8 at level 2 may differ in rate: group_readings)."""
    if not readings:
        return 0
    alone = [max(readings, key=lambda r: _weighted(r, w, weights)) for w in CUES.values()]
    return sum(r is readings[0] for r in alone)


UNEQUAL = tuple(n for n, v in METERS.items() if len(set(v[3])) > 1)  # 5/8 and 7/8, either grouping
SAME_RATE = 0.08  # tatum rates this close are one level (bench/fit_meter_weights.py's TRUE_RATE)


def _on_own_eighths(feat: Features, fine: np.ndarray, rate: float, names: list[str],
                    subdivision: dict[str, float]) -> list[Reading]:
    """Readings of ``names`` on eighths ``fine`` tracked at ``rate`` per minute, counted as level 2 (eighths put
    between the tracked pulses), with that level's ``subdivision`` cues (they are the tracked pulse's)."""
    out = reading_parts(feat, fine, rate, 1, names, None)
    for r in out:
        r.level, r.grid = 2, fine
        r.parts.update(subdivision)
    return out


def retracked_readings(feat: Features, tbpm: float, names: list[str], divided: list[Reading],
                       subdivision: dict[str, float]) -> list[Reading]:
    """``divided`` (the level-2 readings of ``names`` on the tracked pulse halved) with those of unequal groups
    (UNEQUAL) read instead on eighths tracked at their own rate.

    A pulse of two eighths cannot stay in step with a measure of 2+2+3: the tracker drifts through the group of
    three, and halving its beats puts tatums between the eighths, where the accents and the repeats of a 7/8
    are lost (a 7/8 drum groove at 320 eighths per minute read 5/8, downbeat F 0.20).  The measures were already
    laid on re-tracked eighths once the meter was chosen (analyse_audio); here the choice itself sees them.
    Every meter of ``names`` is read on them, as on the divided pulse: the measure-length-first cue (``hierarchy``)
    compares them all.
    """
    if not any(n in UNEQUAL for n in names):
        return divided
    fine = track_tatums(feat, 2.0 * tbpm)
    if len(fine) < 8:
        return divided
    tracked = {r.meter: r for r in _on_own_eighths(feat, fine, 2.0 * tbpm, names, subdivision)}
    return [tracked[r.meter] if r.meter in UNEQUAL else r for r in divided]


def group_readings(feat: Features, tbpm: float, names: list[str], subdivision: dict[str, float]) -> list[Reading]:
    """Readings of the meters of unequal groups in ``names`` with the tracked pulse as their groups: a 7/8 of
    2+2+3 whose bass or chords mark each group is tracked at its groups' mean rate, 3 to the measure, and its
    eighths are 7/3 of that (5/2 in 5/8), so neither halving nor thirding the pulse finds them (7 of 240
    training songs in 7/8 had no candidate at their eighths, and 5 more no steady pulse).  The eighths are
    tracked at that rate (see :func:`_on_own_eighths`)."""
    out: list[Reading] = []
    for k in sorted({METERS[n][0] for n in names if n in UNEQUAL}):
        at = [n for n in names if n in UNEQUAL and METERS[n][0] == k]
        rate = tbpm * k / len(METERS[at[0]][3])
        if rate > MAX_TATUM_BPM:
            continue
        fine = track_tatums(feat, rate)
        if len(fine) < 8:
            continue
        # the tracker follows the onsets more than the rate it is given: eighths it found at the pulse's half
        # are retracked_readings' already, and a reading's tempo is what its eighths do
        rate = 60.0 / float(np.median(np.diff(fine)))
        if not own_rate(rate, tbpm, 2):
            continue
        out.extend(_on_own_eighths(feat, fine, rate, at, subdivision))
    return out


def own_rate(rate: float, tbpm: float, level: int) -> bool:
    """Whether tatums at ``rate`` per minute are not the tracked pulse (``tbpm``) divided by ``level``."""
    return abs(rate / (level * tbpm) - 1.0) >= SAME_RATE


def candidate_readings(feat: Features, tatums: np.ndarray, tbpm: float, only: str | None = None,
                       pin: tuple[int, int] | None = None, levels: tuple[int, ...] = METRICAL_LEVELS) -> list[Reading]:
    """Every (level, meter) reading of the tracked tatums with the parts of its score, not yet scored (what the
    fits in bench/ learn from)."""
    names = [only] if only else list(METERS)
    out: list[Reading] = []
    for level in levels:
        if level > 1 and tbpm * level > MAX_TATUM_BPM:
            continue
        # a measure divided into its eighths is read only as the meters of that many eighths
        at = [n for n in names if METERS[n][0] == level] if level in BAR_LEVELS else names
        if at:
            readings = reading_parts(feat, tatums, tbpm, level, at, pin)
            if level == 2 and pin is None:  # a person's downbeat is a tracked tatum: the divided pulse keeps it
                sub = {k: readings[0].parts[k] for k in ("subdivision", "subdivision_pitch")}
                readings = retracked_readings(feat, tbpm, at, readings, sub) + group_readings(feat, tbpm, at, sub)
            out.extend(readings)
    return out


def metrical_readings(feat: Features, tatums: np.ndarray, tbpm: float, only: str | None = None,
                      pin: tuple[int, int] | None = None, levels: tuple[int, ...] = METRICAL_LEVELS) -> list[Reading]:
    """Every (level, meter) reading of the tracked tatums, scored, best first (see above).

    A recording under MIN_METER_SECONDS (where the meter is reported as a guess) gives the model, fitted on
    30 s songs, too little to read: the commonest meter (or the one asked), each level ranked by the tempo prior
    alone (``prior_ranked``).
    """
    if feat.duration_s < MIN_METER_SECONDS:
        return prior_ranked(candidate_readings(feat, tatums, tbpm, only or SHORT_SONG_METER, pin, levels))
    return score_readings(candidate_readings(feat, tatums, tbpm, only, pin, levels))


def prior_ranked(readings: list[Reading]) -> list[Reading]:
    """``readings`` scored by the tactus prior alone (its log-density, -z^2/2), softmax probabilities, best first."""
    for r in readings:
        r.score = float(r.parts.get("tactus", 0.0))
    return _ranked(readings, 1.0)


# -- from positions to measures --------------------------------------------------------


def regular_grid(tatums: np.ndarray, pos: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray]:
    """Consecutive tatum numbers (measure m covers numbers m*k..m*k+k-1) and their times.

    A position that stays put marks an extra tatum (dropped); one that jumps by
    two marks a missed tatum (put back halfway).  The first measure is extended
    back to its downbeat with the first tatum period.
    """
    step = np.diff(pos) % k
    keep = np.concatenate([[True], step != 0])
    t, p = tatums[keep], pos[keep]
    step = np.diff(p) % k
    num = np.concatenate([[p[0]], p[0] + np.cumsum(step)])
    full = np.arange(num[0], num[-1] + 1)
    times = np.interp(full, num, t)
    # back to the first downbeat, forward to the end of the last measure, at the edge periods
    period0 = times[1] - times[0] if len(times) > 1 else 0.25
    period1 = times[-1] - times[-2] if len(times) > 1 else 0.25
    start = (full[0] // k) * k
    stop = ((full[-1]) // k + 1) * k
    head = np.arange(start, full[0])
    tail = np.arange(full[-1] + 1, stop + 1)
    times = np.concatenate([times[0] - (full[0] - head) * period0, times, times[-1] + (tail - full[-1]) * period1])
    return np.arange(start, stop + 1) - start, times


def smooth_times(t: np.ndarray, window: int = 7) -> np.ndarray:
    """Tatum times with the onset frames' quantisation (11.6 ms) smoothed out.

    A quadratic Savitzky-Golay fit over ``window`` tatums keeps tempo changes
    and rubato but not the +-4 % per-beat jitter whole frames put into the
    tempo curve.  Moves a time by a few milliseconds at most on steady music.
    """
    if len(t) <= window:
        return t
    from scipy.signal import savgol_filter

    out = savgol_filter(t, window, 2, mode="interp")
    return np.maximum.accumulate(out)  # order is sacred


@dataclass(frozen=True)
class BarSpan:
    """Measures of one meter: ``beats_s`` holds every beat (meter's unit) and the closing downbeat."""

    numerator: int
    denominator: int
    grouping: tuple[int, ...]
    beats_s: np.ndarray  # measures * numerator + 1 times

    @property
    def measures(self) -> int:
        return (len(self.beats_s) - 1) // self.numerator


def bars_from_grid(times: np.ndarray, meter: str) -> BarSpan:
    """Tatum times of whole measures (plus the closing downbeat) as beats of ``meter``."""
    k, num, den, groups, _ = METERS[meter]
    per_beat = 2 if den == 4 else 1
    beats = times[::per_beat]
    grouping = tuple(g // per_beat for g in groups)
    return BarSpan(num, den, grouping, beats)


def tempo_map_from_bars(spans: list[BarSpan], source: str = "", markers: list[Marker] | None = None,
                        ticks_per_beat: int = TICKS_PER_BEAT) -> TempoMap:
    """A TempoMap whose beats are the spans' beats: one tempo per beat, meters per span."""
    tempos: list[tuple[int, float]] = []
    meters: list[tuple[int, int, int, tuple[int, ...]]] = []
    tick = 0
    offset = float(spans[0].beats_s[0])
    for sp in spans:
        unit = 4 * ticks_per_beat // sp.denominator
        meters.append((tick, sp.numerator, sp.denominator, sp.grouping))
        dt = np.diff(sp.beats_s)
        if np.any(dt <= 0):
            raise TimelineError(f"{source}: beats out of order; cannot make measures of them")
        us = dt / (unit / ticks_per_beat) * 1e6
        tempos.extend((tick + i * unit, float(u)) for i, u in enumerate(us))
        tick += unit * (len(sp.beats_s) - 1)
    return TempoMap.from_events(ticks_per_beat, tempos, meters, markers or [], tick, offset, source)


def sections_from_bars(spans: list[BarSpan], names: dict[int, str] | None = None) -> list[dict]:
    """Tempo-file sections (one per span, split at named measures) with the per-beat tempo curve."""
    names = names or {}
    out: list[dict] = []
    first_measure = 1
    for sp in spans:
        bpms = 60.0 / (np.diff(sp.beats_s) / (4.0 / sp.denominator))
        cuts = sorted({0, *[m - first_measure for m in names if 0 < m - first_measure < sp.measures]})
        for a, b in zip(cuts, [*cuts[1:], sp.measures]):
            vals = bpms[a * sp.numerator:b * sp.numerator]
            sec = {"bpm": round(float(np.median(vals)), 3), "meter": f"{sp.numerator}/{sp.denominator}",
                   "measures": b - a, "beat_bpm": [float(v) for v in vals]}
            if sp.grouping != default_grouping(sp.numerator, sp.denominator):
                sec["grouping"] = "+".join(map(str, sp.grouping))
            if first_measure + a in names:
                sec["name"] = names[first_measure + a]
            out.append(sec)
        first_measure += sp.measures
    return out


# -- confidence and sections ------------------------------------------------------------


def pulse_clarity(feat: Features, tatums: np.ndarray) -> np.ndarray:
    """Per tatum, how much the onset envelope peaks on the tatum against between tatums (0..1)."""
    if len(tatums) < 2:
        return np.zeros(len(tatums))
    frames = np.round(tatums * FPS).astype(np.int64)
    on = _peak_near(feat.onset, frames)
    # the background: the envelope's mean between tatums, away from both (3 frames after, 2 before)
    csum = np.concatenate([[0.0], np.cumsum(feat.onset)])
    a = np.clip(frames[:-1] + 3, 0, len(feat.onset))
    b = np.clip(np.maximum(frames[1:] - 2, a + 1), 0, len(feat.onset))
    between = (csum[b] - csum[a]) / np.maximum(b - a, 1)
    between = np.concatenate([between, between[-1:]])
    ratio = on / np.maximum(between, 1e-3 * max(float(feat.onset.max()), 1e-9))
    return np.clip((ratio - 1.0) / 3.0, 0.0, 1.0)


def suggest_sections(feat: Features, downbeats: np.ndarray, min_measures: int = 4,
                     max_count: int = 12) -> list[tuple[int, str, float]]:
    """Measures where the music changes (Foote novelty on measure-wise chroma and timbre).

    Returns (1-based measure, label, strength 0..1); labels are letters, the same letter
    for sections that sound alike.  These are suggestions for a person to accept.
    """
    n = len(downbeats) - 1
    if n < 2 * min_measures:
        return []
    cf = np.clip(np.round(downbeats * FPS / 4).astype(np.int64), 0, feat.chroma.shape[1])
    x = np.vstack([feat.chroma, _zscore_rows(feat.timbre)])
    csum = np.concatenate([np.zeros((x.shape[0], 1)), np.cumsum(x, axis=1)], axis=1)
    span = np.maximum(np.diff(cf), 1)
    bar = (csum[:, cf[1:]] - csum[:, cf[:-1]]) / span
    bar = _zscore_rows(bar)
    bar = bar / np.maximum(np.linalg.norm(bar, axis=0, keepdims=True), 1e-9)
    ssm = bar.T @ bar
    w = min_measures
    kern = np.kron(np.array([[1, -1], [-1, 1]]), np.ones((w, w)))
    pad = np.pad(ssm, w, mode="edge")
    nov = np.array([np.sum(pad[i:i + 2 * w, i:i + 2 * w] * kern) for i in range(n + 1)])
    nov = np.maximum(nov, 0)
    if nov.max() <= 0:
        return []
    nov = nov / nov.max()
    peaks = [i for i in range(w, n - w + 1) if nov[i] >= 0.3 and nov[i] == nov[max(0, i - w):i + w + 1].max()]
    peaks = sorted(sorted(peaks, key=lambda i: -nov[i])[:max_count])
    bounds = [0, *peaks, n]
    segs = [bar[:, a:b].mean(axis=1) for a, b in zip(bounds[:-1], bounds[1:])]
    letters = "ABCDEFGHIJKLMNOPQRSTUVWXYZ"
    labels: list[str] = []
    protos: list[np.ndarray] = []
    for s in segs:
        s = s / max(np.linalg.norm(s), 1e-9)
        sims = np.array([float(s @ p) for p in protos])
        if len(sims) and sims.max() > 0.8:  # sounds like an earlier section: same letter
            labels.append(letters[int(np.argmax(sims))])
        else:
            protos.append(s)
            labels.append(letters[min(len(protos) - 1, 25)])
    return [(int(b) + 1, labels[i + 1], float(nov[b])) for i, b in enumerate(peaks)]


def _zscore_rows(x: np.ndarray) -> np.ndarray:
    mu = x.mean(axis=1, keepdims=True)
    sd = x.std(axis=1, keepdims=True)
    return (x - mu) / np.maximum(sd, 1e-9)


# -- the whole analysis -----------------------------------------------------------------


def tracked_pulse(audio: Audio, feat: Features, bpm: float | None = None,
                  engine: str = "librosa") -> tuple[np.ndarray, float, float]:
    """Tracked tatum times (s, detector time), their rate per minute and the pulse strength (0..1).

    Raises :class:`BeatError` when nothing regular is found.
    """
    tbpm = tatum_bpm(feat.onset, bpm)
    if bpm is None and pulse_strength(feat.onset, tbpm) < NO_PULSE:
        # nothing regular at 110-320 per minute: the fastest pulse may be slower (a click at 90 has no
        # eighths); the slow range is only asked then, since music with eighths has its quarters there too
        slow = tatum_bpm(feat.onset, None, SLOW_TATUM_RANGE)
        if pulse_strength(feat.onset, slow) >= NO_PULSE:
            tbpm = slow
    tatums = track_tatums(feat, tbpm, engine, audio)
    if len(tatums) < 8:
        raise BeatError(f"{audio.source}: no steady pulse found (only {len(tatums)} beats); "
                        "give the tempo with `rehearse timeline fix SONG --downbeat S --meter A/B --bpm N`")
    overall = pulse_strength(feat.onset, tbpm)
    if overall < NO_PULSE and bpm is None:
        raise BeatError(f"{audio.source}: no steady pulse found (periodicity {overall:.2f}); "
                        "give the tempo with `rehearse timeline fix SONG --downbeat S --meter A/B --bpm N`")
    if tbpm < SLOW_TATUM_BPM and bpm is not None:
        # nothing faster than the beat the person gave: the meter model counts in eighths
        tatums = subdivide(tatums, 2)
        tbpm *= 2
    return tatums, tbpm, overall


@dataclass(frozen=True)
class Measures:
    """Measures laid over a song's tatums: where each tatum falls in its measure and how sure each measure is."""

    tatums: np.ndarray  # s, detector time
    meter: str
    scores: dict[str, float]
    grid: np.ndarray  # s: the regular tatum grid, smoothed, in reported time
    span: BarSpan
    confidence: np.ndarray  # per measure: the probability that its downbeat is right (downbeat_confidence)
    evidence: np.ndarray  # per measure, what that probability is read from (downbeat_confidence.FEATURES)

    @property
    def grid_confidence(self) -> float:
        return float(np.mean(self.confidence)) if len(self.confidence) else 0.0

    @property
    def clarity(self) -> float:
        """Mean over the measures of pulse clarity x how clearly the downbeat phase beats every other phase in
        the accents (a sigmoid of the lead, 1 accent unit -> 0.88; a measure with no tatum has no clarity)."""
        if not len(self.evidence):
            return 0.0
        col = {f: i for i, f in enumerate(DOWNBEAT_FEATURES)}
        lead = self.evidence[:, col["accent_here"]] * METERS[self.meter][0]  # per tatum -> per measure
        return float(np.mean(self.evidence[:, col["clarity_here"]] / (1.0 + np.exp(-2.0 * lead))))


def measures_of(feat: Features, tatums: np.ndarray, meter: str, pin: tuple[int, int] | None,
                steady: bool) -> Measures:
    """The measures of ``meter`` over ``tatums`` (``steady``: evenly put between tracked beats, so nothing
    slipped there; ``pin``: tatum ``i`` is at position ``j``, a person's downbeat)."""
    clarity = pulse_clarity(feat, tatums)
    accent = tatum_accents(feat, tatums)
    slips = slip_costs(tatums)
    if pin is not None:  # the intervals around an inserted downbeat are the person's, not the tracker's
        slips[max(pin[0] - 1, 0):pin[0] + 3] = SLIP_LOG_STEADY
    if steady:
        slips[:] = SLIP_LOG_STEADY
    harmony = {w: harmonic_change(feat, tatums, w) for w in {harmony_width(v[0]) for v in METERS.values()}}
    name, pos, scores = choose_meter(accent, meter, pin, bar_periodicity(feat, tatums), slips, harmony)
    k = METERS[name][0]
    _, grid = regular_grid(tatums, pos, k)
    grid = smooth_times(grid) - feat.latency_s
    span = bars_from_grid(grid, name)
    # confidence: map each tracked tatum to its measure by time
    downbeats = grid[::k]
    m_of_t = np.clip(np.searchsorted(downbeats, tatums - feat.latency_s + 1e-6, side="right") - 1, 0,
                     span.measures - 1)
    evidence = measure_evidence(accent, harmony[harmony_width(k)], clarity, pos, meter_template(name), m_of_t,
                                span.measures, METERS[name][2] == 8)
    counted = np.bincount(m_of_t, minlength=span.measures)[:span.measures] > 0
    conf = np.where(counted, downbeat_probability(evidence, downbeat_model()), 0.0)
    return Measures(tatums, name, scores, grid, span, conf, evidence)


def reading_levels(tbpm: float, bpm: float | None = None) -> tuple[int, ...]:
    """The metrical levels worth reading on a pulse tracked at ``tbpm`` per minute.

    A tempo a person gave fixes the level; a pulse slower than SLOW_TATUM_BPM is a
    beat (a click, a chorale, a jig's dotted quarters): two or three eighths go in it,
    or it is the measure of an additive meter (BAR_LEVELS).
    """
    if bpm is not None:
        return (1,)
    return (2, 3) + BAR_LEVELS if tbpm < SLOW_TATUM_BPM else METRICAL_LEVELS


def analyse_audio(audio: Audio, meter: str | None = None, bpm: float | None = None,
                  downbeat_s: float | None = None, feat: Features | None = None,
                  engine: str = "librosa") -> BeatAnalysis:
    """Beats, downbeats, meter, tempo curve, confidences and section suggestions of ``audio``.

    ``meter`` ("3/4"), ``bpm`` (quarter notes per minute) and ``downbeat_s`` (a
    time that is a downbeat) pin what a person knows; the rest is fitted.
    """
    if meter is not None and meter not in METERS:
        raise TimelineError(f"meter {meter}: the analysis knows {', '.join(METERS)}")
    if audio.duration_s < MIN_BEAT_SECONDS:
        raise BeatError(f"{audio.source}: only {audio.duration_s:.1f} s of audio; at least "
                        f"{MIN_BEAT_SECONDS:g} s are needed to find a beat")
    warnings: list[str] = []
    feat = feat if feat is not None else features(audio)
    tatums, tbpm, overall = tracked_pulse(audio, feat, bpm, engine)
    pin = None
    if downbeat_s is not None:
        # the person's downbeat becomes a tatum: tracked tatums closer than half a period give way to it
        period = 60.0 / tbpm
        at = downbeat_s + feat.latency_s  # in the detector's time
        tatums = np.sort(np.append(tatums[np.abs(tatums - at) >= 0.5 * period], at))
        pin = (int(np.searchsorted(tatums, at)), 0)
    # the metrical level and the meter, read together; a tempo a person gave fixes the level
    readings = metrical_readings(feat, tatums, tbpm, meter, pin, reading_levels(tbpm, bpm))
    jitter = tracking_jitter(tatums)
    best = readings[0]
    if best.level > 1:
        pin = (pin[0] * best.level, pin[1]) if pin is not None else None
    # eighths tracked at the groups' rate (group_readings): no division of the pulse fits them
    groups = best.grid if best.grid is not None and own_rate(best.tatum_bpm, tbpm, best.level) else None
    if groups is not None:
        laid = measures_of(feat, groups, best.meter, None, steady=False)
    else:
        grid = subdivide(tatums, best.level)
        if best.level > 1 and pin is None:
            # the eighths before the first tracked beat: a beat tracked on the chords (a jig's second and third
            # eighths) starts an eighth after the song's first bass note, and the measures, which prefer to start
            # at the first tatum, started there too (24 of 1,920 training songs a whole eighth off, downbeat F 0)
            grid = _back_to_first_sound(feat, grid)
        laid = measures_of(feat, grid, best.meter, pin, steady=best.level > 1)
    if best.level > 1 and pin is None and len(set(METERS[best.meter][3])) > 1 and groups is None:
        # a measure of unequal groups (5/8, 7/8) over a pulse of two eighths: 3.5 tracked beats a measure cannot
        # stay in step. The eighths are also tracked at their own rate, and the measures that stand out more
        # are kept (the grid): on 160 training songs in 5/8 and 7/8 downbeat F 0.79 -> 0.92, against 0.88
        # always re-tracked (the rubato ones lost). Meters of equal groups keep the even division: re-tracking
        # them too took their 480 training songs from 0.970 to 0.963
        fine = best.grid if best.grid is not None and engine == "librosa" else track_tatums(feat, best.tatum_bpm,
                                                                                             engine, audio)
        if len(fine) >= 8:
            other = measures_of(feat, fine, best.meter, None, steady=False)
            # which stands out more by the accents (the downbeat confidence, tried instead on fresh sets 2612, 2727,
            # 3333 and 3737, chose alike but for one song, whose tempo level it then got wrong)
            if other.clarity >= laid.clarity:
                laid = other
    tatums, tbpm, name, scores, conf = laid.tatums, best.tatum_bpm, laid.meter, laid.scores, laid.confidence
    if audio.duration_s < MIN_METER_SECONDS and meter is None:
        warnings.append(f"only {audio.duration_s:.1f} s of audio: the meter {name} is a guess")
    k = METERS[name][0]
    grid, span, downbeats = laid.grid, laid.span, laid.grid[::k]
    if audio.duration_s < MIN_METER_SECONDS and meter is None:
        conf = conf * (audio.duration_s / MIN_METER_SECONDS)
    sugg = suggest_sections(feat, downbeats)
    markers = [Marker("suggestion", f"section {lab}?", int(round((m - 1) * 4 * TICKS_PER_BEAT * span.numerator
                                                                   / span.denominator)))
               for m, lab, _ in sugg]
    tm = tempo_map_from_bars([span], source=audio.source, markers=markers)
    if overall < 2 * NO_PULSE:
        warnings.append(f"weak pulse (periodicity {overall:.2f}): check the measures, or pin them with `timeline fix`")
    per_beat = 2 if METERS[name][2] == 4 else 1
    scores = scores | {r.text(): r.probability for r in readings[:6]}
    res = BeatAnalysis(tm, name, tatums - feat.latency_s, grid[::per_beat], downbeats, conf, scores, overall, tbpm,
                       sugg, engine, warnings, readings[:6], meter is not None or bpm is not None,
                       cue_agreement(readings), jitter, readings, laid.evidence)
    reading = res.reading
    if reading is not None and reading.low and audio.duration_s >= MIN_METER_SECONDS:
        note = reading.warning(audio.source or "SONG")  # the path as given: the command runs as printed
        if note is not None:  # always, for a low reading
            warnings.append(note)
    if reading is not None and downbeat_s is None:
        warnings.extend(grid_warnings(conf, reading.grid, name, audio.source or "SONG",
                                      reading.confidence < READING_DOUBTFUL))
    return res


def grid_warnings(conf: np.ndarray, grid: float, meter: str, source: str, reading_low: bool = False) -> list[str]:
    """The warnings about where the measures fall: one per stretch of UNSURE_STRETCH measures or more under
    MEASURE_LOW_CONFIDENCE after a sure start (up to MAX_STRETCH_WARNINGS of them), else the whole song's when
    its mean confidence is under GRID_LOW or it has such stretches anyway (always when the reading itself is
    ``reading_low``, likelier wrong than right: measures pinned from the middle of a song in a wrong meter fix
    nothing)."""
    song = shlex.quote(source)
    stretches = unsure_stretches(conf, MEASURE_LOW_CONFIDENCE, UNSURE_STRETCH)
    if stretches and stretches[0][0] > 1 and len(stretches) <= MAX_STRETCH_WARNINGS and not reading_low:
        # sure measures, then unsure ones: the measures went wrong there (a bar of another length, a slip), and
        # pinning where they go wrong keeps the ones before
        return [f"unsure where measures {first}-{last} fall (confidence under {MEASURE_LOW_CONFIDENCE:g}; the measures "
                f"before them likelier right): check them, then pin measure {first}'s downbeat: `rehearse "
                f"timeline fix {song} --from-measure {first} --downbeat SECONDS --meter {meter.split()[0]}`"
                for first, last in stretches]
    if grid < GRID_LOW or stretches:
        unsure = int(np.sum(conf < MEASURE_LOW_CONFIDENCE))  # as the interface marks them
        return [f"unsure where the measures fall (grid {grid:.2f}: about {grid:.0%} of the downbeats right; {unsure} "
                f"of {len(conf)} measures unsure): check the downbeats, then tap them: `rehearse timeline fix {song} "
                f"--tap`, or pin one: `rehearse timeline fix {song} --downbeat SECONDS`"]
    return []


@lru_cache(maxsize=8)
def _cached(path: str, mtime_ns: int, size: int, meter: str | None, bpm: float | None,
            downbeat_s: float | None) -> BeatAnalysis:
    audio = load_audio(path)
    return analyse_audio(audio, meter, bpm, downbeat_s)


def analyse_file(path: str | os.PathLike, meter: str | None = None, bpm: float | None = None,
                 downbeat_s: float | None = None) -> BeatAnalysis:
    """:func:`analyse_audio` of a file (cached per path, size and modification time in this process)."""
    p = Path(path)
    try:
        st = p.stat()
    except OSError:
        raise AudioError(f"{p}: no such file") from None
    return _cached(str(p), st.st_mtime_ns, st.st_size, meter, bpm, downbeat_s)


def tempo_map_from_audio(path: str | os.PathLike, meter: str | None = None, bpm: float | None = None) -> TempoMap:
    """The measures of a recording, found by listening to it (see the module docstring)."""
    return analyse_file(path, meter, bpm).tempo_map


# -- a person's correction: `rehearse timeline fix` ----------------------------------------


def spans_from_map(tm: TempoMap, last_measure: int) -> list[BarSpan]:
    """Measures 1..last_measure of ``tm`` as spans of one meter each (beats in seconds)."""
    spans: list[BarSpan] = []
    run_start = 1
    for m in range(1, last_measure + 1):
        nxt = tm.meter_at_measure(m + 1) if m < last_measure else None
        cur = tm.meter_at_measure(m)
        if nxt is not None and (nxt.numerator, nxt.denominator, nxt.grouping) == (cur.numerator, cur.denominator,
                                                                                    cur.grouping):
            continue
        g = tm.grid(run_start, m)
        closing = float(tm.measure_start_s(m + 1))
        spans.append(BarSpan(cur.numerator, cur.denominator, cur.grouping, np.append(g.seconds, closing)))
        run_start = m + 1
    return spans


def _ended_at(last: BarSpan, downbeat_s: float, measure: int) -> tuple[list[BarSpan], str]:
    """``last`` (whose final measure is number ``measure``) with that measure ending at ``downbeat_s``: stretched
    to it, or cut to the beats before it (a bar of 3/4 in a 4/4 song: the spans, and the new meter's text)."""
    final = last.beats_s[-(last.numerator + 1):-1]  # the final measure's beats
    beat = float(np.median(np.diff(last.beats_s[-(last.numerator + 1):])))
    keep = final[final < downbeat_s - 0.25 * beat]
    if len(keep) == 0:
        raise TimelineError(f"--downbeat {downbeat_s:g} leaves measure {measure} (from {final[0]:.3f} s) less than a "
                            f"beat: give the downbeat of measure {measure + 1}, after {final[0] + 0.25 * beat:.3f} s")
    if len(keep) == last.numerator:
        return [BarSpan(last.numerator, last.denominator, last.grouping, np.append(last.beats_s[:-1], downbeat_s))], ""
    head = BarSpan(last.numerator, last.denominator, last.grouping, last.beats_s[:-last.numerator])
    b = len(keep)
    short = BarSpan(b, last.denominator, default_grouping(b, last.denominator), np.append(keep, downbeat_s))
    return [sp for sp in (head, short) if sp.measures >= 1], f"{b}/{last.denominator}"


@dataclass
class Fix:
    """The corrected timeline, the tempo-file text that holds it, and notes for the person."""

    tempo_map: TempoMap
    text: str
    notes: list[str]


def fix_timeline(song: str | os.PathLike, downbeat_s: float, meter: str, bpm: float | None = None,
                 from_measure: int | None = None, previous: TempoMap | None = None) -> Fix:
    """Pin a downbeat at ``downbeat_s`` and the meter (and tempo), re-fit the rest of the song.

    Without ``from_measure`` the whole song is re-fitted with a downbeat at
    ``downbeat_s`` (measures count from the first downbeat of the recording).
    With it, measures before ``from_measure`` stay as ``previous`` has them and
    measure ``from_measure`` starts at ``downbeat_s``.
    """
    key = meter if meter in METERS else None
    if key is None:
        raise TimelineError(f"meter {meter}: `timeline fix` knows {', '.join(k for k in METERS if ' ' not in k)}")
    audio = load_audio(song)
    if not 0 <= downbeat_s < audio.duration_s:
        raise TimelineError(f"--downbeat {downbeat_s:g}: the recording runs 0..{audio.duration_s:.2f} s")
    res = analyse_audio(audio, key, bpm, downbeat_s)
    notes = list(res.warnings)
    k, num, den, groups, _ = METERS[key]
    per_beat = 2 if den == 4 else 1
    beats = res.beats_s
    # the analysis grid has a downbeat at the pinned tatum; find the one at the person's downbeat
    downs = beats[:: num]
    first = int(np.argmin(np.abs(downs - downbeat_s)))
    new_beats = beats[first * num:].copy()
    new_beats[0] = downbeat_s  # the person's time wins over the tracked tatum's
    grouping = tuple(g // per_beat for g in groups)
    names: dict[int, str] = {}
    if from_measure is not None and from_measure > 1:
        if previous is None:
            raise TimelineError("--from-measure needs the song's current timeline")
        if from_measure > previous.measure_count:
            raise TimelineError(f"--from-measure {from_measure}: the song's timeline has {previous.measure_count} "
                                f"measures")
        kept = spans_from_map(previous, from_measure - 1)
        ended, short = _ended_at(kept[-1], downbeat_s, from_measure - 1)
        spans = kept[:-1] + ended + [BarSpan(num, den, grouping, new_beats)]
        for mk in previous.markers:
            mm, bb = previous.ticks_to_measure_beat(mk.tick)
            if mk.kind == "marker" and mm < from_measure and abs(bb - 1.0) < 1e-6:
                names[int(mm)] = mk.text
        notes.append(f"measures 1-{from_measure - 1} kept; measure {from_measure} starts at {downbeat_s:.3f} s "
                     f"in {meter}" + (f" (measure {from_measure - 1}, ending there, is now {short})" if short else ""))
    else:
        whole = beats[: first * num + 1] if first > 0 else np.zeros(0)
        if len(whole):
            whole[-1] = downbeat_s
            spans = [BarSpan(num, den, grouping, np.concatenate([whole[:-1], new_beats]))]
        else:
            spans = [BarSpan(num, den, grouping, new_beats)]
        notes.append(f"{meter} throughout, a downbeat at {downbeat_s:.3f} s (measure {first + 1})")
    spans = [sp for sp in spans if sp.measures >= 1]
    sections = sections_from_bars(spans, names)
    text = tempo_file_text(sections, offset_s=float(spans[0].beats_s[0]),
                           comment=f"measures of {Path(song).name}, fixed with `rehearse timeline fix`\n"
                                   f"--downbeat {downbeat_s:g} --meter {meter}"
                                   + (f" --bpm {bpm:g}" if bpm else "")
                                   + (f" --from-measure {from_measure}" if from_measure else ""))
    tm = tempo_map_from_toml(text, str(Path(song)))
    return Fix(tm, text, notes)
