"""The quality of one dancer's motion against the song's measures and the plan: foot skate, joins, path
error, root speed, and where each clip starts against its measure (what `rehearse metrics` prints, under
the names synth-report.json uses).

The motion's frame 0 is the first measure's downbeat (as `rehearse synth` writes it).  The synthesis
report's entry for the dancer, when there is one, brings the source clips' figures as danced and the
frame each clip starts on.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from ..errors import RehearseError
from ..motion.kinematics import metres_per_unit, skeleton_height, up_axis
from ..motion.skeleton import Motion
from ..music.timeline import TempoMap
from . import metrics

# the synthesis report's figures of the source clips, copied beside the motion's own
SOURCE_FIGURES = ("source_foot_skate_cm_s", "source_foot_skate_p95_cm_s", "source_sliding_share",
                  "source_change_p95_m", "source_change_p95_as_recorded_m", "source_speed_factor")


class MetricsError(RehearseError, ValueError):
    """Metrics that cannot be computed as asked (a BVH shorter than the song's measures, unknown dancer)."""


@dataclass(frozen=True)
class QualitySettings:
    """How the motion is read: ``up`` (axis index, sign) and ``metres_per_unit``; None: from the skeleton."""

    up: tuple[int, float] | None = None
    metres_per_unit: float | None = None


def song_bounds(motion: Motion, tempo_map: TempoMap, name: str) -> np.ndarray:
    """Fractional frames of every measure boundary of the song in ``motion``; MetricsError (naming the file
    ``name``) when the motion ends before the song does."""
    bounds = metrics.song_boundaries(tempo_map, motion.fps)
    if bounds[-1] > motion.frame_count - 1 + 0.5:
        have = int(np.searchsorted(bounds, motion.frame_count - 1 + 0.5)) - 1
        raise MetricsError(f"{name}: {motion.frame_count} frames at {motion.fps:g} fps hold {max(have, 0)} of "
                           f"the song's {tempo_map.measure_count} measures")
    return bounds


def dancer_quality(motion: Motion, bounds: np.ndarray, *, file: str, dancer: str,
                   settings: QualitySettings = QualitySettings(), targets: np.ndarray | None = None,
                   synth: dict[str, Any] | None = None) -> dict[str, Any]:
    """The figures of ``motion`` as plain data: ``bounds`` from :func:`song_bounds`, ``targets`` the plan's
    (x, y, bearing) at every boundary, ``synth`` the dancer's entry of the synthesis report (or None)."""
    up = settings.up or up_axis(motion)
    mpu = settings.metres_per_unit or metres_per_unit(skeleton_height(motion, up))
    ref = synth.get("source_change_p95_m") if synth else None
    out = {"file": file, "dancer": dancer,
           **metrics.summarize(motion, bounds, metres_per_unit=mpu, up=up, targets=targets, source_change_p95=ref)}
    if synth:
        out.update(clip_alignment(synth, bounds))
        out.update({name: synth.get(name) for name in SOURCE_FIGURES})
    return out


def clip_alignment(synth: dict[str, Any], bounds: np.ndarray) -> dict[str, Any]:
    """Each clip's start as written (the report's ``clip_start_frame``) against its measure's start on the
    motion's frame grid, in frames, and the worst of them."""
    rows = [r for r in synth.get("measures", []) if "clip_start_frame" in r]
    starts = [r["clip_start_frame"] for r in rows]
    measure_starts = bounds[[r["measure"] - 1 for r in rows]]
    off = metrics.alignment_frames(np.rint(starts).tolist(), measure_starts.tolist())
    return {"clip_alignment_frames": [{"measure": r["measure"], "clip": r["clip"], "frames": float(o)}
                                      for r, o in zip(rows, off, strict=True)],
            "clip_alignment_max_frames": float(np.abs(off).max()) if off.size else 0.0}
