"""Reference joint positions from Blender's own BVH importer, for tests/motion/test_kinematics.py.

Run once per data set (Blender is too heavy for CI, so its answers are committed):

    blender -b --factory-startup --python scripts/blender_reference.py -- \\
        tests/motion/reference ../shared/data/bvh/dance/*.bvh ...

For each file it imports the BVH with no axis conversion and no scaling, then
records the world position of every joint (bone head) at a handful of frames,
in the file's own units and axes, as JSON: {"file", "sha256", "joints", "frames":
{"<frame index>": [[x, y, z], ...]}}.
"""

from __future__ import annotations

import builtins
import hashlib
import json
import sys
from pathlib import Path

import bpy  # type: ignore[import-not-found]

# Blender's BVH importer opens files with mode 'rU', which Python 3.11 removed.
_open = builtins.open


def _open_without_u(file, mode="r", *args, **kwargs):
    if isinstance(mode, str) and "U" in mode:
        mode = mode.replace("U", "") or "r"
    return _open(file, mode, *args, **kwargs)


builtins.open = _open_without_u


def frames_to_sample(count: int) -> list[int]:
    picks = {0, 1, count // 3, count // 2, (2 * count) // 3, count - 1}
    return sorted(f for f in picks if 0 <= f < count)


def reference(path: Path) -> dict:
    bpy.ops.wm.read_factory_settings(use_empty=True)
    # axis_forward='Y', axis_up='Z' is Blender's own frame, so the import applies no rotation
    bpy.ops.import_anim.bvh(
        filepath=str(path), global_scale=1.0, frame_start=1, use_fps_scale=False,
        update_scene_fps=False, update_scene_duration=True, rotate_mode="NATIVE",
        axis_forward="Y", axis_up="Z",
    )
    obj = next(o for o in bpy.context.scene.objects if o.type == "ARMATURE")
    text = path.read_text(encoding="latin-1")
    n_frames = int(text.split("Frames:")[1].split()[0])
    names = [b.name for b in obj.pose.bones]  # creation order = file order
    out = {"file": path.name, "sha256": hashlib.sha256(path.read_bytes()).hexdigest(), "joints": names, "frames": {}}
    for f in frames_to_sample(n_frames):
        bpy.context.scene.frame_set(1 + f)
        mw = obj.matrix_world
        out["frames"][str(f)] = [list(mw @ obj.pose.bones[n].head) for n in names]
    return out


def main(argv: list[str]) -> None:
    out_dir = Path(argv[0])
    out_dir.mkdir(parents=True, exist_ok=True)
    for name in argv[1:]:
        path = Path(name)
        ref = reference(path)
        (out_dir / (path.stem + ".json")).write_text(json.dumps(ref, indent=0) + "\n")
        print(f"{path.name}: {len(ref['joints'])} joints, frames {list(ref['frames'])}")


if __name__ == "__main__":
    main(sys.argv[sys.argv.index("--") + 1:] if "--" in sys.argv else [])
