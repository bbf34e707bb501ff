"""Cutting a take into whole measures of the song it was danced to.

A take's frame i happens at ``take_start_s + i * frame_time`` on the song's clock.
Measure m (1-based, as in :class:`~rehearse.music.timeline.TempoMap`) starts at
``tempo_map.measure_start_s(m)``, so its start is the fractional frame
``(start_s - take_start_s) / frame_time``.  Fractional positions are kept so a
clip can later be resampled to land exactly on the beat; the integer frame range
of a clip is the frames nearest to its measure boundaries.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import RehearseError
from ..music.timeline import TempoMap
from .resample import sample_at
from .skeleton import Motion


class SegmentationError(RehearseError, ValueError):
    """A take that cannot be cut as asked (no whole measure inside it, a span outside it)."""


@dataclass(frozen=True)
class MeasureFrames:
    """Where each whole measure of the song lies in a take.

    ``measures`` are 1-based song measure numbers; ``start_frames[i]``/``end_frames[i]``
    are fractional frame positions of that measure's start and end in the take.
    """

    measures: np.ndarray
    start_frames: np.ndarray
    end_frames: np.ndarray

    def __len__(self) -> int:
        return int(self.measures.size)

    def frame_range(self, first: int, last: int) -> tuple[int, int]:
        """Integer frames [start, stop) nearest to measures ``first``..``last`` (inclusive, 1-based)."""
        i, j = self._index(first), self._index(last)
        return int(np.round(self.start_frames[i])), int(np.round(self.end_frames[j]))

    def _index(self, measure: int) -> int:
        hit = np.flatnonzero(self.measures == measure)
        if hit.size == 0:
            have = f"{self.measures[0]}-{self.measures[-1]}" if self.measures.size else "none"
            raise SegmentationError(f"measure {measure} is not wholly inside the take (whole measures: {have})")
        return int(hit[0])


def measure_frames(tempo_map: TempoMap, take_start_s: float, frame_time: float, frame_count: int) -> MeasureFrames:
    """The song measures lying wholly inside a take of ``frame_count`` frames starting at ``take_start_s``."""
    if frame_count < 2:
        return MeasureFrames(np.zeros(0, np.int64), np.zeros(0), np.zeros(0))
    n = tempo_map.measure_count
    numbers = np.arange(1, n + 1)
    starts = np.asarray(tempo_map.measure_start_s(numbers), dtype=np.float64)
    ends = np.asarray(tempo_map.measure_start_s(numbers + 1), dtype=np.float64)
    f0 = (starts - take_start_s) / frame_time
    f1 = (ends - take_start_s) / frame_time
    # a tiny tolerance so a measure ending exactly on the last frame is not lost to rounding
    eps = 1e-6
    inside = (f0 >= -eps) & (f1 <= frame_count - 1 + eps)
    return MeasureFrames(numbers[inside], f0[inside], f1[inside])


@dataclass(frozen=True)
class MeasureClip:
    """A slice of a take covering measures ``first``..``last`` (1-based, inclusive) of the song.

    ``motion`` holds frames ``frame_start``..``frame_stop`` (inclusive of the frame at the
    end boundary, so consecutive clips share a frame, as a measure-synchronous graph
    wants); ``start_frame``/``measure_frames`` are fractional positions within the
    clip of the first measure start and of every measure boundary.
    """

    first: int
    last: int
    motion: Motion
    frame_start: int
    frame_stop: int
    boundaries: np.ndarray  # fractional frames in the clip of each measure boundary (len = measures + 1)

    @property
    def measure_count(self) -> int:
        """How many measures the clip spans."""
        return self.last - self.first + 1


def cut_measures(
    motion: Motion,
    tempo_map: TempoMap,
    take_start_s: float,
    spans: list[tuple[int, int]] | None = None,
) -> list[MeasureClip]:
    """Cut ``motion`` into clips of whole measures.

    ``spans`` lists (first, last) 1-based song measures per clip; by default every
    whole measure in the take becomes a one-measure clip.  Raises SegmentationError
    if no whole measure lies in the take or a span reaches outside it.
    """
    mf = measure_frames(tempo_map, take_start_s, motion.frame_time, motion.frame_count)
    if len(mf) == 0:
        raise SegmentationError(
            f"no whole measure of the song lies inside the take ({motion.duration_s:.2f} s starting at "
            f"{take_start_s:.3f} s on the song's clock)"
        )
    if spans is None:
        spans = [(int(m), int(m)) for m in mf.measures]
    clips = []
    for first, last in spans:
        if last < first:
            raise SegmentationError(f"measure span {first}-{last} runs backwards")
        i, j = mf._index(first), mf._index(last)
        if j - i != last - first:
            raise SegmentationError(f"measures {first}-{last} are not all inside the take")
        lo = int(np.floor(mf.start_frames[i] + 1e-9))
        hi = min(int(np.ceil(mf.end_frames[j] - 1e-9)), motion.frame_count - 1)
        bounds = np.concatenate([mf.start_frames[i: j + 1], mf.end_frames[j: j + 1]]) - lo
        clips.append(MeasureClip(first, last, motion.slice(lo, hi + 1), lo, hi, bounds))
    return clips


def sample_measures(motion: Motion, boundaries: np.ndarray, frames_per_measure: int) -> Motion:
    """``motion`` resampled so every measure has exactly ``frames_per_measure`` frames.

    ``boundaries`` are the fractional frames of the measure boundaries (a clip's
    :attr:`MeasureClip.boundaries`); the result starts on the first downbeat and ends
    on the last boundary, so it has ``measures * frames_per_measure + 1`` frames and
    clips of equal measure count line up frame for frame, whatever their tempo.
    Its frame time is the mean measure length divided by ``frames_per_measure``.
    """
    b = np.asarray(boundaries, dtype=np.float64)
    if b.ndim != 1 or b.size < 2 or frames_per_measure < 1:
        raise SegmentationError("need at least two measure boundaries and one frame per measure")
    steps = np.arange(frames_per_measure) / frames_per_measure
    positions = np.concatenate([(b[:-1, None] + np.diff(b)[:, None] * steps[None, :]).ravel(), b[-1:]])
    frame_time = float(np.mean(np.diff(b))) * motion.frame_time / frames_per_measure
    return sample_at(motion, positions, frame_time)
