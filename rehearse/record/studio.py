"""The simulated studio: a real clip streamed as a mocap sender would stream it, recorded to a click.

:func:`clip_stream` turns a :class:`~rehearse.motion.Motion` into what a given
preset's sender would put on the wire (stream joint names and values, in the
stream's axes and units), for :class:`drivers.sim_studio.SimStudio`.
:func:`demo_take` records a short take through it into a library (the demo's
recording stage).
"""

from __future__ import annotations

import numpy as np

from ..motion import Motion, forward_kinematics
from .recorder import motion_to_joint_arrays
from .retarget import unapply_axes


def clip_stream(motion: Motion, preset=None, stream_units: float = 1.0
                ) -> tuple[list[str], np.ndarray, np.ndarray | None]:
    """Stream joint names, values (F x S x 3) and rotations (F x S x 4 w x y z, None for positions-only).

    ``preset`` is a :class:`drivers.osc_mocap.Preset` (None: the rehearse
    scheme, local translation and rotation per joint).  ``stream_units`` is the
    skeleton's units per stream unit (e.g. 100/2.54 ... for a rig in inches
    and a sender in metres), so a recording has a scale to find.
    """
    names, pos, quats = motion_to_joint_arrays(motion)
    if preset is None or preset.frames == "rehearse":
        return names, pos, quats
    sk = motion.skeleton
    if preset.space == "local":
        if preset.joint_ids == "order":
            return [str(preset.id_base + j) for j in range(sk.joint_count)], pos / stream_units, quats
        slot = {n: j for j, n in enumerate(names)}
        pairs = [(s, slot[t]) for s, t in preset.joints if t in slot]
        idx = [j for _, j in pairs]
        return [s for s, _ in pairs], pos[:, idx] / stream_units, quats[:, idx]
    world = forward_kinematics(motion).positions
    slot = {n: j for j, n in enumerate(sk.names)}
    pairs = [(s, slot[t]) for s, t in preset.joints if t in slot]
    if not pairs:
        raise ValueError(f"preset {preset.name!r} maps none of the clip's joints")
    return [s for s, _ in pairs], unapply_axes(world[:, [j for _, j in pairs]], preset.axes, stream_units), None
