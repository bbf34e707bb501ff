"""Synthetic overhead stage video of a show's plan, with exact ground truth.

Each dancer is a filled disc wearing an ArUco marker (``DICT_4X4_50``, id = the
dancer's index in the plan) centred on their position and turned to their
facing.  The camera is a known homography from stage metres to pixels
(:func:`overhead_homography`: straight down, audience at the bottom of the
image, stage left on the right).  Shapes are drawn with sub-pixel precision so
the ground truth is exact to well under a pixel.
"""

from __future__ import annotations

import json
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import RehearseError
from ..files import read_text
from ..stage.plan import plan_from_json
from .calibration import FloorCalibration, apply_homography

ARUCO_DICT = "DICT_4X4_50"
SHIFT = 4  # fractional bits of the pixel coordinates given to OpenCV's fill functions
_COLOURS = np.array([(66, 135, 245), (245, 96, 66), (80, 200, 120), (230, 200, 60), (180, 90, 220),
                     (60, 200, 220), (240, 140, 200), (150, 150, 150)], dtype=float)  # BGR


class SyntheticError(RehearseError):
    """A synthetic render that cannot be made."""


def overhead_homography(size: tuple[int, int] = (1280, 720), stage_width: float = 15.0,
                        stage_depth: float = 8.0, margin_px: int = 40) -> np.ndarray:
    """The 3×3 stage metres → pixels homography of a camera straight above the stage.

    ``stage_width`` (m, wings included) and ``stage_depth`` (m) fit inside ``size`` (w, h) px
    less ``margin_px``; x = 0 is the image's vertical centre line, the downstage edge (y = 0)
    is near the bottom.
    """
    w, h = size
    s = min((w - 2 * margin_px) / stage_width, (h - 2 * margin_px) / stage_depth)  # px per metre
    y0 = h / 2 + s * stage_depth / 2
    return np.array([[s, 0.0, w / 2], [0.0, -s, y0], [0.0, 0.0, 1.0]])


def calibration_for(stage_to_px: np.ndarray, size: tuple[int, int]) -> FloorCalibration:
    """The :class:`FloorCalibration` (image → stage) of a synthetic camera, with its stage corners as points."""
    H = np.linalg.inv(stage_to_px)
    w, h = size
    img = np.array([[0, 0], [w, 0], [w, h], [0, h]], dtype=float)
    return FloorCalibration(H, size, img, apply_homography(H, img))


def _marker_bits(n: int) -> np.ndarray:
    """(n, 6, 6) bool: the white cells of markers 0..n-1, black border included."""
    import cv2  # lazy: cv2 costs 0.3 s at import; the tracking modules load with `rehearse track`'s parser

    d = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, ARUCO_DICT))
    if n > 50:
        raise SyntheticError(f"synthetic: {n} dancers but {ARUCO_DICT} has only 50 markers")
    return np.array([cv2.aruco.generateImageMarker(d, i, 6) > 127 for i in range(n)])


def sample_plan(times: np.ndarray, plan_times: np.ndarray, positions: np.ndarray,
                facing: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Plan positions (T, n, 2) m and facing (T, n) deg at ``times`` (T,) s, linearly interpolated."""
    t = np.clip(np.asarray(times, dtype=float), plan_times[0], plan_times[-1])
    i = np.clip(np.searchsorted(plan_times, t, side="right") - 1, 0, len(plan_times) - 2)
    a = ((t - plan_times[i]) / (plan_times[i + 1] - plan_times[i]))[:, None]
    pos = positions[i] * (1 - a[..., None]) + positions[i + 1] * a[..., None]
    fu = np.unwrap(np.radians(facing), axis=0)
    fac = np.degrees(fu[i] * (1 - a) + fu[i + 1] * a) % 360.0
    return pos, fac


@dataclass
class Render:
    """Settings of a synthetic render: image ``size`` px, ``fps``, disc ``radius`` m, marker side m (0: none).

    ``light`` (0..1) dims the whole frame by up to that fraction, cycling every ``light_period_s``
    (a lighting change); ``noise`` is the sensor noise's standard deviation in grey levels.
    """

    size: tuple[int, int] = (1280, 720)
    fps: float = 30.0
    radius: float = 0.3
    marker: float = 0.36
    stage_to_px: np.ndarray | None = None
    light: float = 0.0
    light_period_s: float = 2.0
    noise: float = 0.0
    seed: int = 0

    def homography(self) -> np.ndarray:
        """Stage metres → pixels."""
        return overhead_homography(self.size) if self.stage_to_px is None else self.stage_to_px


def empty_stage(r: Render) -> np.ndarray:
    """The empty stage (BGR): dark surround, the floor, and a 1 m grid."""
    import cv2

    H = r.homography()
    w, h = r.size
    img = np.full((h, w, 3), 40, np.uint8)
    floor = apply_homography(H, np.array([[-6, 0], [6, 0], [6, 8], [-6, 8]], float))
    cv2.fillPoly(img, [np.round(floor * (1 << SHIFT)).astype(np.int32)], (85, 85, 95), cv2.LINE_AA, SHIFT)
    for x in range(-6, 7):
        a, b = apply_homography(H, np.array([[x, 0], [x, 8]], float))
        cv2.line(img, tuple(np.round(a).astype(int)), tuple(np.round(b).astype(int)), (105, 105, 115), 1)
    for y in range(0, 9):
        a, b = apply_homography(H, np.array([[-6, y], [6, y]], float))
        cv2.line(img, tuple(np.round(a).astype(int)), tuple(np.round(b).astype(int)), (105, 105, 115), 1)
    return img


def render_frame(base: np.ndarray, H: np.ndarray, pos: np.ndarray, facing: np.ndarray, bits: np.ndarray,
                 r: Render) -> np.ndarray:
    """One frame: ``base`` image with every dancer at ``pos`` (n, 2) m turned to ``facing`` (n,) deg."""
    import cv2

    img = base.copy()
    n = len(pos)
    th = np.radians(facing)
    rot = np.stack([np.stack([np.cos(th), -np.sin(th)], -1), np.stack([np.sin(th), np.cos(th)], -1)], -2)  # (n,2,2)
    ang = np.linspace(0, 2 * np.pi, 48, endpoint=False)
    circle = np.stack([np.cos(ang), np.sin(ang)], -1) * r.radius
    cell = r.marker / 6.0
    # 6×6 cell squares plus the white quiet zone, in the marker's own frame (metres, y = its "up")
    g = (np.arange(6) - 3.0) * cell
    cx, cy = np.meshgrid(g, -g - cell)  # row 0 at the top
    sq = np.array([[0, 0], [cell, 0], [cell, cell], [0, cell]])
    cells = np.stack([cx, cy], -1).reshape(36, 1, 2) + sq  # (36, 4, 2)
    q = r.marker * 4 / 6
    quiet = np.array([[-q, -q], [q, -q], [q, q], [-q, q]])
    fix = lambda p: np.round(apply_homography(H, p) * (1 << SHIFT)).astype(np.int32)  # noqa: E731
    for k in range(n):  # drawn in order: later dancers cover earlier ones where they overlap
        colour = tuple(float(c) for c in _COLOURS[k % len(_COLOURS)])
        cv2.fillPoly(img, [fix(pos[k] + circle)], colour, cv2.LINE_AA, SHIFT)
        if r.marker <= 0:
            continue
        cv2.fillPoly(img, [fix(pos[k] + quiet @ rot[k].T)], (255, 255, 255), cv2.LINE_AA, SHIFT)
        world = pos[k] + cells @ rot[k].T  # (36, 4, 2)
        white = bits[k].ravel()
        cv2.fillPoly(img, list(fix(world[~white])), (0, 0, 0), cv2.LINE_AA, SHIFT)
    return img


def render_plan(plan_times: np.ndarray, positions: np.ndarray, facing: np.ndarray, duration: float | None = None,
                start: float = 0.0, r: Render | None = None) -> Iterator[tuple[float, np.ndarray, np.ndarray]]:
    """Frames of the plan: yields (time s, BGR image, true positions (n, 2) m) at ``r.fps``.

    ``start`` and ``duration`` (s) choose a window of the plan (default: all of it).
    """
    r = r or Render()
    H = r.homography()
    end = plan_times[-1] if duration is None else min(plan_times[-1], start + duration)
    times = np.arange(start, end + 1e-9, 1.0 / r.fps)
    pos, fac = sample_plan(times, plan_times, positions, facing)
    bits = _marker_bits(positions.shape[1]) if r.marker > 0 else np.zeros((positions.shape[1], 6, 6), bool)
    base = empty_stage(r)
    rng = np.random.default_rng(r.seed)
    for t, p, f in zip(times, pos, fac, strict=True):
        img = render_frame(base, H, p, f, bits, r)
        if r.light > 0 or r.noise > 0:
            gain = 1.0 - r.light * 0.5 * (1 - np.cos(2 * np.pi * t / r.light_period_s))
            g = img.astype(np.float32) * gain
            if r.noise > 0:
                g += rng.normal(0.0, r.noise, g.shape).astype(np.float32)
            img = np.clip(g, 0, 255).astype(np.uint8)
        yield float(t), img, p


def write_video(path: str | Path, frames: Iterator[tuple[float, np.ndarray, np.ndarray]], fps: float,
                size: tuple[int, int]) -> np.ndarray:
    """Write ``frames`` to ``path`` (MJPG .avi or mp4v .mp4); returns the ground truth (F, n, 2) m."""
    import cv2

    four = "MJPG" if str(path).lower().endswith(".avi") else "mp4v"
    out = cv2.VideoWriter(str(path), cv2.VideoWriter.fourcc(*four), fps, size)
    if not out.isOpened():
        raise SyntheticError(f"{path}: cannot write video ({four})")
    truth = []
    try:
        for _, img, p in frames:
            out.write(img)
            truth.append(p)
    finally:
        out.release()
    return np.array(truth)


def render_show(show_path: str | Path, video_path: str | Path, calib_path: str | Path | None = None,
                r: Render | None = None, duration: float | None = None) -> np.ndarray:
    """Render a show's stored plan as overhead video (and its ``calib.toml``); returns the truth (F, n, 2) m.

    Video time 0 is the plan's first sample (``t0_s``): compare with ``offset_s=t0_s``.
    """
    r = r or Render()
    try:
        doc = json.loads(read_text(show_path, 200_000_000, SyntheticError, "a show document"))
    except json.JSONDecodeError as exc:
        raise SyntheticError(f"{show_path}: not JSON: {exc.msg} at line {exc.lineno}") from None
    _, times, pos, fac = plan_from_json(doc.get("plan", {}) if isinstance(doc, dict) else {})
    truth = write_video(video_path, render_plan(times - times[0], pos, fac, duration=duration, r=r), r.fps, r.size)
    if calib_path is not None:
        calibration_for(r.homography(), r.size).save(calib_path)
    return truth
