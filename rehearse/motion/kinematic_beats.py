"""Tempo and beat phase estimated from the motion itself, for takes recorded without a click.

Signals.  Six per-frame signals, each large where a dancer marks a beat: the body is
still (minus the mean limb speed relative to the root, each joint's speed scaled by its
own mean), the root is still, the root is low, the feet are still, a foot is stopping
(foot strikes: the decrease of each foot's speed), the root is bottoming out (its upward
acceleration).  All are in body heights, smoothed over 20 ms and brought to 60 frames per
second or fewer.  Each is clipped at its 1st/99th percentile, reduced to what rises above
its own 1.5 s running mean (an onset-like envelope: a slow drift or a still lead-in add
nothing) and scaled to unit RMS, so no signal outweighs another.

Tempo.  A periodicity salience over 30-240 bpm, per signal the product of the
autocorrelation at the lag (the signal repeats every P seconds) and the Fourier amplitude
at 1/P (a pulse at 1/P, not a multiple of it: the autocorrelation alone also peaks at 2P,
3P, the spectrum alone also at P/2), averaged over the signals, so signals that agree add
up.  Its highest peak is the dominant period P0 (for a dance usually a movement pattern
of two or four beats, for a walk the step).  P0 is refined on the whole take with the
autocorrelation at P0 and its multiples up to half the take, which pins it to a fraction
of a percent where one lag alone is blurred by the take's length.

Level.  The reported pulse is P0 times an exact power of two (1/4 ... 4), the one inside
the tactus range ``tactus`` (80-160 bpm) unless another octave has evidence of its own
(salience at least half of P0's), then the prior (flat on the tactus range, log-normal
with ``octaves`` outside) decides.  The tactus is preferred, not forced: an octave where
the motion is anti-periodic (the signals' mean autocorrelation at that period below
-0.2, as halfway between the steps of a slow walk) is not a candidate, nor are the
octaves beyond it, so a walk at 47 steps a minute keeps its beats on its steps.  Because the octave is an exact multiple of one refined
period, two dancers of the same take get the same tempo even when their own evidence at
the beat level differs.

The CMU salsa pair (60_10 lead, 61_10 follow) is the reference case: its dominant
periodicity is the four-count half basic (~47 bpm at the declared 120 fps, the ~1.27 s hip
cycle), clear in both dancers.  The step level (each count, ~189 bpm) is too irregular in
the lead (variations, a tremble at the start) to be found on its own, and the two-count
level has mixed evidence (steps on 1-2-3, none on 4), so the tactus preference decides:
both report the two-count pulse, ~94 bpm, one basic step per 4/4 measure.  The counted
salsa beat is twice that.  (If the files are really 60 fps, as LICENSES.md suspects,
every figure halves; read that way the lead's four-count cycle, 2.5 s, is longer than the
1.5 s running mean and the pair no longer agree: lead ~66, follow ~95 bpm.)

Phase.  Beats are placed where the root is low and bottoms out (dancers mark a beat by
going down): the phase of those two signals' component at the pulse frequency.  The root
bottoms out just after a foot lands, so beats fall 0.05-0.1 s after the heel strikes of a
walk or the landings of a jumping jack.

Confidence is the square root of twice the salience at P0, at most 1: a single clean
periodic signal scores ~0.9, so the confidence reaches 1 when about half the signals
agree on the period and falls as they disagree.  About 0.9-1 for a metronomic exercise or
a steady walk, 0.2-0.5 for the salsa pair (the lead is barely above noise), below 0.25
for a still figure or random-walk noise; 0 for a take too short to hold two beats.
``bpm``/``first_beat_s`` override either estimate (an overridden tempo has confidence 1).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .contacts import find_feet
from .kinematics import forward_kinematics, skeleton_height, up_axis
from .skeleton import Motion

_RATE = 60.0  # analysis frames per second, at most
_SMOOTH_S = 0.02  # smoothing of positions before differentiating (mocap jitter)
_RUNNING_MEAN_S = 1.5  # what rises above this running mean counts
_ROOT_LOW = [2, -1]  # columns of _signals: the root is low, the root bottoms out


@dataclass(frozen=True)
class BeatEstimate:
    """``bpm`` beats per minute of the pulse; ``first_beat_s`` the first beat's time in the take (seconds,
    0 <= first_beat_s < period unless overridden); ``confidence`` 0..1; ``beat_times`` every beat inside the take."""

    bpm: float
    first_beat_s: float
    confidence: float
    beat_times: np.ndarray

    @property
    def period_s(self) -> float:
        """Seconds per beat."""
        return 60.0 / self.bpm


def _signals(motion: Motion) -> tuple[np.ndarray, float]:
    """F' x S beat-likeness signals (see the module doc) and their frame time."""
    # scipy.ndimage costs ~0.6 s to import: loaded here, not by `import rehearse.motion` (the GUI opens without it)
    from scipy.ndimage import gaussian_filter1d, uniform_filter1d

    ft = motion.frame_time
    pose = forward_kinematics(motion)
    height = skeleton_height(motion) or 1.0
    axis, sign = up_axis(motion)
    root = motion.skeleton.roots[0]
    p = gaussian_filter1d(pose.positions / height, _SMOOTH_S / ft, axis=0, mode="nearest")
    v = np.gradient(p, ft, axis=0)
    rel = np.linalg.norm(v - v[:, [root]], axis=-1)
    rel = np.minimum(rel, np.percentile(rel, 95, axis=0))
    rel = rel / (rel.mean(axis=0) + 1e-9)
    cols = [-rel.mean(axis=1), -np.linalg.norm(v[:, root], axis=-1), -p[:, root, axis] * sign]
    try:
        feet = find_feet(motion.skeleton)
        foot = [feet.joints[s][-1] for s in ("L", "R")]
    except ValueError:  # no two legs (a tiny test skeleton): the body signals only
        foot = []
    if foot:
        fs = np.linalg.norm(v[:, foot], axis=-1)
        cols.append(-np.minimum(fs, np.percentile(fs, 95, axis=0)).sum(axis=1))
        cols.append(np.maximum(0.0, -np.gradient(fs, ft, axis=0)).sum(axis=1))
    cols.append(np.maximum(0.0, np.gradient(v[:, root, axis] * sign, ft)))
    x = np.stack(cols, axis=1)
    step = max(1, int(round(1.0 / (_RATE * ft))))
    if step > 1:
        x = gaussian_filter1d(x, step / 2, axis=0, mode="nearest")[::step]
    dt = ft * step
    lo, hi = np.percentile(x, [1, 99], axis=0)
    x = np.clip(x, lo, hi)
    w = max(3, int(round(_RUNNING_MEAN_S / dt)) | 1)
    x = np.maximum(0.0, x - uniform_filter1d(x, w, axis=0, mode="nearest"))
    x = x - x.mean(axis=0)
    rms = np.sqrt((x**2).mean(axis=0))
    return np.where(rms > 1e-12, x / np.where(rms > 1e-12, rms, 1.0), 0.0), dt


def _at(table: np.ndarray, lag: np.ndarray) -> np.ndarray:
    """Rows of ``table`` (L x S) at fractional indices ``lag`` (any shape), linearly interpolated."""
    lag = np.clip(lag, 0.0, table.shape[0] - 1.000001)
    i0 = np.floor(lag).astype(np.intp)
    frac = (lag - i0)[..., None]
    return table[i0] * (1.0 - frac) + table[i0 + 1] * frac


def estimate_beats(
    motion: Motion,
    *,
    min_bpm: float = 30.0,
    max_bpm: float = 240.0,
    tactus: tuple[float, float] = (80.0, 160.0),
    octaves: float = 0.5,
    bpm: float | None = None,
    first_beat_s: float | None = None,
) -> BeatEstimate:
    """Estimate tempo and beat phase of ``motion``; ``bpm``/``first_beat_s`` override either estimate.

    The pulse lies in ``min_bpm``..``max_bpm``; octaves are chosen with a prior flat on
    ``tactus`` and log-normal with a standard deviation of ``octaves`` octaves outside it.
    A take too short to hold two beats at ``max_bpm`` (or fewer than 8 frames) gets
    confidence 0 and the tactus centre unless ``bpm`` is given.
    """
    n0, ft = motion.frame_count, motion.frame_time
    duration = n0 * ft
    if n0 < 8 or duration < 2 * 60.0 / max_bpm:
        if bpm is None:
            bpm, confidence = float(np.sqrt(tactus[0] * tactus[1])), 0.0
        else:
            confidence = 1.0
        first = 0.0 if first_beat_s is None else first_beat_s
        beats = np.arange(first, duration, 60.0 / bpm)
        return BeatEstimate(float(bpm), float(first), confidence, beats[beats >= 0])
    x, dt = _signals(motion)
    confidence = 1.0
    if bpm is None:
        bpm, confidence = _tempo(x, dt, min_bpm, max_bpm, tactus, octaves)
    period = 60.0 / bpm
    if first_beat_s is None:
        first_beat_s = _first_beat(x, dt, period)
    beats = np.arange(first_beat_s, duration, period)
    return BeatEstimate(float(bpm), float(first_beat_s), confidence, beats[beats >= 0])


def _tempo(x: np.ndarray, dt: float, min_bpm: float, max_bpm: float, tactus: tuple[float, float],
           octaves: float) -> tuple[float, float]:
    """Tempo (bpm) of the signals ``x`` (one row per ``dt`` seconds) and the confidence in it (0..1): the most
    salient period, refined by its multiples, at the octave the prior and the peaks choose."""
    n = x.shape[0]
    bpms = np.exp(np.linspace(np.log(min_bpm), np.log(max_bpm), 600))
    periods = 60.0 / bpms
    ac, auto, salience = _salience(x, dt, periods)
    k0 = int(np.argmax(salience))
    # refine the dominant period with its multiples: their peaks sharpen it
    fine = periods[k0] * np.linspace(0.95, 1.05, 201)
    mult = np.arange(1, 9)
    lags = fine[:, None] * mult[None, :] / dt
    fit = np.where(lags < n / 2, _at(ac, lags).mean(axis=-1) / mult, 0.0).sum(axis=1)
    p0 = float(fine[int(np.argmax(fit))])
    # the octave: the tactus unless another octave has a peak of its own
    lb = np.log2(bpms)
    dist = np.maximum(0.0, np.maximum(np.log2(tactus[0]) - lb, lb - np.log2(tactus[1])))
    prior = np.exp(-0.5 * (dist / octaves) ** 2)
    factor = _octave(p0, bpms, salience, auto, prior, k0, min_bpm, max_bpm)
    return 60.0 / p0 * factor, float(min(1.0, np.sqrt(2.0 * max(float(salience[k0]), 0.0))))


def _salience(x: np.ndarray, dt: float, periods: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The signals' autocorrelation (lags x signals; unbiased, 1 at lag 0), its value at each period (periods x
    signals, 0 beyond half the take), and each period's salience: autocorrelation times Fourier amplitude (1 for
    a unit-RMS sinusoid), averaged over the signals; by FFT."""
    n = x.shape[0]
    size = int(2 ** np.ceil(np.log2(8 * n)))
    spec = np.fft.rfft(x, size, axis=0)
    ac = np.fft.irfft(np.abs(spec) ** 2, size, axis=0)[:n] / np.arange(n, 0, -1)[:, None]
    ac = ac / np.where(ac[:1] > 0, ac[:1], 1.0)
    lag = periods / dt
    auto = np.where((lag < n / 2)[:, None], _at(ac, lag), 0.0)
    amp = _at(np.abs(spec), size * dt / periods) * np.sqrt(2.0) / n
    return ac, auto, (np.clip(auto, 0.0, None) * np.clip(amp, 0.0, 1.0)).mean(axis=1)


def _octave(p0: float, bpms: np.ndarray, salience: np.ndarray, auto: np.ndarray, prior: np.ndarray, k0: int,
            min_bpm: float, max_bpm: float) -> float:
    """The factor (1, 2, 4, 0.5 or 0.25) on the tempo of period ``p0`` (s) whose octave the prior and the
    salience peaks favour; outwards from ``p0``, stopping at an octave with no peak or an anti-periodic one."""
    best, factor = -1.0, 1.0
    for side in ((1.0, 2.0, 4.0), (0.5, 0.25)):  # outwards from P0, faster then slower
        for m in side:
            f = 60.0 / p0 * m
            near = np.abs(np.log2(bpms / f)) < 0.04
            if not (min_bpm <= f <= max_bpm) or not near.any():
                break
            j = np.flatnonzero(near)[int(np.argmax(salience[near]))]
            # anti-periodic there (halfway between the steps of a slow walk): no beat at this
            # octave, nor at any beyond it
            if m != 1.0 and auto[j].mean() < -0.2:
                break
            s = prior[j] * (1.0 if salience[j] >= 0.5 * salience[k0] else 0.6)
            if s > best:
                best, factor = s, m
    return factor


def _first_beat(x: np.ndarray, dt: float, period: float) -> float:
    """The first beat's time (s, within the first ``period``): the phase of the root going low."""
    t = np.arange(x.shape[0]) * dt
    low = x[:, _ROOT_LOW].sum(axis=1)  # the root low and bottoming out: dancers mark a beat by going down
    z = np.sum(low * np.exp(-2j * np.pi * t / period))
    return float((-np.angle(z) / (2 * np.pi) * period) % period) if abs(z) > 0 else 0.0
