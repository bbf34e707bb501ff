"""Tempo and beat phase estimated from the motion itself, for takes recorded without a click.

Tempo: the autocorrelation of the body's total limb speed (joint speeds relative
to the root, in body heights per second, summed over joints) over lags of 0.3-1.5 s, weighted by a broad prior around 110 beats per
minute so octave errors lean towards a danceable pulse.  A body that repeats a
movement every P seconds correlates with itself at lag P.

Phase: dancers mark a beat by going down, so beats are placed where the root is
lowest: the phase of the root's height at the beat frequency.

Confidence is the normalised autocorrelation at the chosen lag (0..1): near 1
for a metronomic exercise (jumping jacks), low for free movement.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .kinematics import forward_kinematics, skeleton_height, up_axis
from .skeleton import Motion


@dataclass(frozen=True)
class BeatEstimate:
    """``bpm`` beats per minute of the pulse; ``first_beat_s`` the first beat's time in the take (seconds,
    0 <= first_beat_s < period); ``confidence`` 0..1; ``beat_times`` every beat inside the take."""

    bpm: float
    first_beat_s: float
    confidence: float
    beat_times: np.ndarray

    @property
    def period_s(self) -> float:
        """Seconds per beat."""
        return 60.0 / self.bpm


def estimate_beats(
    motion: Motion,
    *,
    min_bpm: float = 40.0,
    max_bpm: float = 200.0,
    prior_bpm: float = 110.0,
    bpm: float | None = None,
    first_beat_s: float | None = None,
    octaves: float = 1.0,
) -> BeatEstimate:
    """Estimate tempo and beat phase of ``motion``; ``bpm``/``first_beat_s`` override either estimate.

    Candidate tempi lie in ``min_bpm``..``max_bpm``; the prior is a log-normal around
    ``prior_bpm`` with a standard deviation of ``octaves`` octaves.
    """
    ft = motion.frame_time
    n = motion.frame_count
    if n < 8:
        raise ValueError("a take needs at least 8 frames to estimate its beat")
    pose = forward_kinematics(motion)
    height = skeleton_height(motion)
    axis, sign = up_axis(motion)
    p = pose.positions / height
    # limbs relative to the root: travelling adds the same velocity to every joint and
    # would drown the movement's own rhythm
    rel = p - p[:, motion.skeleton.roots[:1]]
    # speeds, not velocity vectors: a walk's left and right steps then look alike, so the
    # step (the beat) repeats rather than only the two-step stride
    speed = np.linalg.norm(np.gradient(rel, ft, axis=0), axis=-1)
    # clip each joint's speed at its 95th percentile: one jump (CMU takes start in a
    # T-pose a frame before the motion) must not outweigh the rhythm
    speed = np.minimum(speed, np.percentile(speed, 95, axis=0))
    speed -= speed.mean(axis=0)
    confidence = 1.0
    if bpm is None:
        # the whole body's speed, summed over joints before correlating: left and right
        # steps then add up to one pattern per step instead of one per stride
        flat = speed.sum(axis=1, keepdims=True)
        # autocorrelation by FFT, unbiased (divided by the overlap length)
        size = int(2 ** np.ceil(np.log2(2 * n)))
        spec = np.fft.rfft(flat, size, axis=0)
        ac = np.fft.irfft((spec * spec.conj()).real.sum(axis=1), size)[:n]
        ac /= np.arange(n, 0, -1)
        ac /= ac[0] if ac[0] > 0 else 1.0
        lo = max(1, int(np.floor(60.0 / max_bpm / ft)))
        hi = min(n // 2, int(np.ceil(60.0 / min_bpm / ft)))
        if hi <= lo + 1:
            raise ValueError(f"the take ({motion.duration_s:.2f} s) is too short to find a beat between "
                             f"{min_bpm:g} and {max_bpm:g} bpm")
        lags = np.arange(lo, hi + 1)
        local_max = (ac[lags] > ac[lags - 1]) & (ac[lags] >= ac[np.minimum(lags + 1, n - 1)])
        weight = np.exp(-0.5 * (np.log2((60.0 / (lags * ft)) / prior_bpm) / octaves) ** 2)
        score = np.where(local_max, ac[lags] * weight, -np.inf)
        k = int(np.argmax(score))
        periodic = bool(np.isfinite(score[k]))
        if not periodic:  # nothing repeats in range: report the best lag with no confidence
            k = int(np.argmax(ac[lags]))
        lag = float(lags[k])
        if 0 < k < len(lags) - 1:  # parabolic refinement between frames
            y0, y1, y2 = ac[lags[k] - 1], ac[lags[k]], ac[lags[k] + 1]
            den = y0 - 2 * y1 + y2
            if den < 0:
                lag += 0.5 * (y0 - y2) / den
        bpm = 60.0 / (lag * ft)
        confidence = float(np.clip(ac[lags[k]], 0.0, 1.0)) if periodic else 0.0
    period = 60.0 / bpm
    t = np.arange(n) * ft
    if first_beat_s is None:
        root = p[:, motion.skeleton.roots[0], axis] * sign
        depth = -(root - root.mean())  # large when the root is low
        z = np.sum(depth * np.exp(-2j * np.pi * t / period))
        first_beat_s = float((-np.angle(z) / (2 * np.pi) * period) % period)
    beats = np.arange(first_beat_s, n * ft, period)
    return BeatEstimate(float(bpm), float(first_beat_s), confidence, beats)
