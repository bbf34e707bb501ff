"""Inspect and convert BVH motion capture.

  rehearse bvh info FILE [--json]                 skeleton, frames, rate, rotation orders, height, up axis
  rehearse bvh fk FILE --frames 0,10,100 [--json] world joint positions in the file's units
  rehearse bvh convert IN OUT [--fps N] [--scale S|auto] [--precision P]

FILE, IN and OUT may be - for stdin or stdout (`rehearse bvh convert - - --fps 30 < a.bvh > b.bvh`).

JSON contracts (stable):
  info: {"roots": [str], "joints": int (End Sites not counted), "end_sites": int, "channels": int,
         "frames": int, "frame_time": float, "rotation_orders": {joint: "ZXY", ...}, "height": float,
         "up_axis": "x"|"y"|"z"}  (height in the file's units)
        plus "glitches": [{"frame_start": int, "frame_end": int (inclusive), "kind": "root speed" |
         "joint speed (NAME)", "value": m/s, "limit": m/s}]: frames a body cannot make (6 m/s for the
         root, 20 m/s for a joint against it, for a 1.75 m figure; see rehearse/motion/glitches.py)
  fk:   {"joints": [names in file order], "frames": {"0": [[x, y, z], ...], ...}}

Units and axes are estimated (height from the body, up axis from torso over legs);
--up-axis and --config FILE.toml override them: a [motion] table with
up_axis = "y" and metres_per_unit = 0.01 (used by --scale auto) is read if present.

A bad file is reported as FILE:LINE:COLUMN: what was expected.  --lenient keeps
the complete frames when 'Frames:' disagrees with the data, with a warning.
"""

from __future__ import annotations

import argparse
import json
import logging
from dataclasses import asdict

from ..errors import RehearseError
from ..motion.bvh import format_bvh, parse_bvh, read_bvh
from ..motion.glitches import find_glitches
from ..motion.kinematics import forward_kinematics, metres_per_unit, parse_up_axis, skeleton_height, up_axis
from ..motion.resample import resample
from ..motion.skeleton import Motion
from .streams import STDIN_NAME, is_stdio, load_config_arg, only_one_stdin, read_stdin, write_bytes, writes

log = logging.getLogger(__name__)


class BVHCommandError(RehearseError, ValueError):
    """A bad request to `rehearse bvh` (frames out of range, bad --scale...)."""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    sub = parser.add_subparsers(dest="action", required=True, metavar="info|fk|convert")
    info = sub.add_parser("info", help="what a BVH file holds")
    info.add_argument("file", metavar="FILE", help="the BVH file (- for stdin)")
    info.add_argument("--json", action="store_true", help="one JSON object (contract above)")
    info.add_argument("--lenient", action="store_true", help="keep complete frames when Frames: disagrees")
    _unit_arguments(info)
    fk = sub.add_parser("fk", help="world joint positions at some frames")
    fk.add_argument("file", metavar="FILE", help="the BVH file (- for stdin)")
    fk.add_argument("--frames", required=True, metavar="0,10,100", help="frame indices (0-based), comma separated")
    fk.add_argument("--json", action="store_true", help="one JSON object (contract above)")
    fk.add_argument("--lenient", action="store_true", help="keep complete frames when Frames: disagrees")
    conv = sub.add_parser("convert", help="write a BVH again: other frame rate, units or precision")
    conv.add_argument("input", metavar="IN", help="the BVH file to read (- for stdin)")
    writes(conv.add_argument("output", metavar="OUT", help="the BVH file to write (- for stdout)"))
    conv.add_argument("--fps", type=float, help="resample to this frame rate (slerp of rotations)")
    conv.add_argument("--scale", metavar="S|auto",
                      help="multiply lengths by S; 'auto' converts to metres from the estimated height")
    conv.add_argument("--precision", type=int, metavar="P",
                      help="decimals to write (default: shortest exact form, bit-identical on reading)")
    conv.add_argument("--lenient", action="store_true", help="keep complete frames when Frames: disagrees")
    _unit_arguments(conv)


def _unit_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--up-axis", metavar="y|z", help="the file's up axis, instead of the estimate")
    p.add_argument("--config", metavar="FILE.toml",
                   help="read [motion] up_axis / metres_per_unit overrides (- for stdin)")


def _units(args: argparse.Namespace) -> tuple[tuple[int, float] | None, float | None]:
    """(up axis, metres per unit) overrides from --up-axis and the config's [motion] table."""
    up, scale = None, None
    if args.config:
        motion = load_config_arg(args.config).data.get("motion", {})  # `-`: the TOML on stdin
        if motion.get("up_axis") not in (None, "", "auto"):
            up = motion["up_axis"]
        if motion.get("metres_per_unit"):
            scale = float(motion["metres_per_unit"])
    up = args.up_axis or up
    try:
        return (parse_up_axis(up) if up else None), scale
    except ValueError as exc:
        raise BVHCommandError(str(exc)) from None


def _read(args: argparse.Namespace, path: str) -> Motion:
    """The Motion of ``path`` (``-``: a BVH on stdin), its warnings logged."""
    m = parse_bvh(read_stdin(), STDIN_NAME, lenient=args.lenient) if is_stdio(path) else read_bvh(path, lenient=args.lenient)
    for w in m.warnings:
        log.warning(w)
    log.debug(f"{path}: {m.skeleton.joint_count} joints, {m.frame_count} frames at {m.fps:.6g} fps")
    return m


def info_dict(motion: Motion, up: tuple[int, float] | None = None) -> dict:
    """The `bvh info --json` object for a Motion (``up`` overrides the estimated up axis)."""
    sk = motion.skeleton
    up = up or up_axis(motion)
    axis = up[0]
    return {
        "roots": [sk.names[r] for r in sk.roots],
        "joints": sk.joint_count,
        "end_sites": len(sk.end_sites),
        "channels": sk.channel_count,
        "frames": motion.frame_count,
        "frame_time": motion.frame_time,
        "rotation_orders": {sk.names[j]: sk.rotation_order(j) for j in range(sk.joint_count) if sk.rotation_order(j)},
        "height": skeleton_height(motion, up),
        "up_axis": "xyz"[axis],
    }


def _frames(text: str, count: int) -> list[int]:
    """--frames: the frame numbers, each within the motion's ``count`` frames."""
    try:
        frames = [int(x) for x in text.split(",") if x.strip()]
    except ValueError:
        raise BVHCommandError(f"--frames takes comma-separated frame numbers, got {text!r}") from None
    bad = [f for f in frames if not 0 <= f < count]
    if bad or not frames:
        shown = ", ".join(map(str, bad)) if bad else repr(text)
        raise BVHCommandError(f"frame(s) {shown} outside 0..{count - 1}")
    return frames


def run(args: argparse.Namespace) -> int:
    # stdin can be read once: checked before the BVH is read
    only_one_stdin(FILE=getattr(args, "file", None) or getattr(args, "input", None),
                   **{"--config": getattr(args, "config", None)})
    return ACTIONS[args.action](args)


def _info(args: argparse.Namespace) -> int:
    """`bvh info`: what the file holds, and the frames a body cannot make."""
    m = _read(args, args.file)
    up, scale = _units(args)
    d = info_dict(m, up)
    # frames a body cannot make (rehearse.motion.glitches): an addition to the contract's keys
    found = find_glitches(m, scale=scale, height=d["height"]).glitches
    d["glitches"] = [asdict(g) for g in found]
    if args.json:
        print(json.dumps(d))
        return 0
    orders = sorted(set(d["rotation_orders"].values()))
    print(f"{STDIN_NAME if is_stdio(args.file) else args.file}")
    print(f"  roots       {', '.join(d['roots'])}")
    print(f"  joints      {d['joints']} (+ {d['end_sites']} End Sites), {d['channels']} channels")
    print(f"  frames      {d['frames']} at {d['frame_time']!r} s = {m.fps:.6g} fps, {m.duration_s:.3f} s")
    print(f"  rotations   {', '.join(orders) or 'none'}")
    print(f"  height      {d['height']:.4g} file units, up axis {d['up_axis']}")
    print(f"  glitches    {len(found) or 'none'}" + "".join(f"\n    {g.describe(m.frame_time)}" for g in found[:5])
          + (f"\n    and {len(found) - 5} more" if len(found) > 5 else ""))
    return 0


def _fk(args: argparse.Namespace) -> int:
    """`bvh fk`: world joint positions at the asked frames, in the file's units."""
    m = _read(args, args.file)
    frames = _frames(args.frames, m.frame_count)
    pos = forward_kinematics(m, frames).positions
    names = list(m.skeleton.names)
    if args.json:
        print(json.dumps({"joints": names, "frames": {str(f): pos[i].tolist() for i, f in enumerate(frames)}}))
        return 0
    width = max(len(n) for n in names)
    for i, f in enumerate(frames):
        print(f"frame {f}")
        for n, p in zip(names, pos[i], strict=True):
            print(f"  {n:<{width}}  {p[0]:12.6g} {p[1]:12.6g} {p[2]:12.6g}")
    return 0


def _convert(args: argparse.Namespace) -> int:
    """`bvh convert`: the motion scaled, resampled and written again."""
    m = _read(args, args.input)
    up, config_scale = _units(args)
    if args.scale is not None:
        auto = args.scale == "auto"  # the config's metres per unit, else the estimate from the body's height
        m = m.scaled((config_scale or metres_per_unit(skeleton_height(m, up))) if auto else _scale_factor(args.scale))
    if args.fps is not None:
        if not args.fps > 0:
            raise BVHCommandError(f"--fps must be positive, got {args.fps}")
        m = resample(m, args.fps)
    if args.precision is not None and not 0 <= args.precision <= 17:
        raise BVHCommandError(f"--precision takes 0..17 decimals, got {args.precision}")
    write_bytes(args.output, format_bvh(m, args.precision).encode("utf-8"))
    log.info(f"wrote {'stdout' if is_stdio(args.output) else args.output}: {m.frame_count} frames at {m.fps:.6g} fps")
    return 0


def _scale_factor(text: str) -> float:
    """--scale S: a positive number."""
    try:
        factor = float(text)
    except ValueError:
        raise BVHCommandError(f"--scale takes a number or 'auto', got {text!r}") from None
    if not factor > 0:
        raise BVHCommandError(f"--scale must be positive, got {text}")
    return factor


ACTIONS = {"info": _info, "fk": _fk, "convert": _convert}
