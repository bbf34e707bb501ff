"""A 3D stick-figure preview of every dancer on the stage, synchronised to the song's measures.

The camera is fixed in the house: centred, a few metres in front of the stage edge
and above the floor, looking at the middle of the stage, so stage left is on the
right of the picture as the audience sees it.  The floor has the 1 m grid, the
centre line and the stage edge; each dancer is drawn in their own colour with a
shadow on the floor and their id above the head.  A corner shows the song clock,
the measure and the beat (a dot per beat of the measure, the current one filled).

Motion is placed on the stage by the mapping the synthesis uses
(:mod:`rehearse.synth.following`): with the up axis ``u`` (sign ``s``) and the two
other axes ``a, b`` in cyclic order after it, stage ``(x, y, height)`` =
``metres_per_unit * (s * p_b, -p_a, s * p_u)``; a y-up BVH stands at stage
x = BVH x, y = -BVH z.  So a synthesized dancer appears where the plan puts them.

Everything is vectorised: forward kinematics of every frame of a dancer at once,
then every point of every video frame projected in one numpy expression; only the
drawing is per frame, and encoding runs on a second thread (OpenCV releases the
interpreter lock while it encodes).
"""

from __future__ import annotations

import queue
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import RehearseError
from ..motion.bvh import read_bvh
from ..motion.kinematics import forward_kinematics_values, metres_per_unit, skeleton_height, up_axis
from ..motion.skeleton import Motion
from ..music.timeline import TempoMap
from ..show.document import PALETTE, Stage, load_show  # PALETTE: the dancers' colours on the stage plots
from ..video import Mp4Writer

INK = (43, 43, 43)  # BGR text and outlines
FLOOR = (214, 226, 233)
GRID = (186, 200, 209)
BACKDROP = (246, 244, 241)
SHADOW = (188, 196, 202)


class PreviewError(RehearseError, ValueError):
    """A preview that cannot be made (no dancers, no frames, no MP4 encoder)."""


@dataclass(frozen=True)
class Camera:
    """A pinhole camera in stage metres: ``position``, unit axes ``right``, ``up``, ``forward``, focal length in
    pixels and the image centre; :meth:`project` maps stage points to pixels."""

    position: np.ndarray
    right: np.ndarray
    up: np.ndarray
    forward: np.ndarray
    focal: float
    centre: tuple[float, float]

    def project(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Pixels (..., 2) float and depth (...) metres along the view of stage points (..., 3)."""
        d = np.asarray(points, dtype=np.float64) - self.position
        z = d @ self.forward
        zc = np.maximum(z, 1e-3)  # points behind the camera would flip; nothing on stage is
        u = self.centre[0] + self.focal * (d @ self.right) / zc
        v = self.centre[1] - self.focal * (d @ self.up) / zc
        return np.stack([u, v], axis=-1), z


def house_camera(region: tuple[float, float, float, float], size: tuple[int, int], tilt_deg: float = 40.0) -> Camera:
    """A fixed view from the audience of the floor ``region`` (x0, x1, y0, y1) metres, fitted to ``size`` (w, h) px.

    The camera stands in the house on the region's centre line, looking up-stage and
    ``tilt_deg`` down at the region's middle 0.9 m above the floor (a balcony's view: low
    enough that figures read as people, high enough that the floor shows who is where),
    far enough back that the perspective stays gentle; the focal length makes the region,
    up to head height, fill the picture with a margin.
    """
    w, h = size
    x0, x1, y0, y1 = region
    cx, cy = (x0 + x1) / 2, (y0 + y1) / 2
    extent = max(x1 - x0, 1.6 * (y1 - y0), 3.0)
    dist = 1.5 * extent + 2.0
    tilt = np.radians(tilt_deg)
    target = np.array([cx, cy, 0.9])
    pos = target + dist * np.array([0.0, -np.cos(tilt), np.sin(tilt)])
    fwd = (target - pos) / np.linalg.norm(target - pos)
    right = np.cross(fwd, [0.0, 0.0, 1.0])
    right /= np.linalg.norm(right)
    up = np.cross(right, fwd)
    cam = Camera(pos, right, up, fwd, 1.0, (0.0, 0.0))
    corners = np.array([[x, y, z] for x in (x0, x1) for y in (y0, y1) for z in (0.0, 2.2)])
    uv, _ = cam.project(corners)
    span = uv.max(axis=0) - uv.min(axis=0)
    room = h - 48  # the caption's strip at the top stays clear
    focal = 0.96 * min(w / span[0], room / span[1])
    mid = (uv.max(axis=0) + uv.min(axis=0)) / 2
    centre = (w / 2 - focal * mid[0], 48 + room / 2 - focal * mid[1])
    return Camera(pos, right, up, fwd, focal, centre)


def _bgr(colour: str) -> tuple[int, int, int]:
    """OpenCV's (blue, green, red) of "#rrggbb"."""
    c = colour.lstrip("#")
    r, g, b = (int(c[i:i + 2], 16) for i in (0, 2, 4))
    return (b, g, r)


def stage_points(motion: Motion, up: tuple[int, float], scale: float) -> tuple[np.ndarray, list[tuple[int, int]], int]:
    """Every frame's joints and End Sites in stage metres (F x P x 3), the bones as point pairs, and the head point.

    Float32 forward kinematics over all frames at once (display precision); the head is
    the joint named like "head" if there is one, else the highest point of the rest pose.
    """
    sk = motion.skeleton
    pose = forward_kinematics_values(sk, motion.values, dtype=np.float32)
    p = np.concatenate([pose.positions, pose.end_sites], axis=1).astype(np.float64)
    axis, sign = up
    a, b = (axis + 1) % 3, (axis + 2) % 3
    out = np.empty_like(p)
    out[..., 0] = sign * p[..., b]
    out[..., 1] = -p[..., a]
    out[..., 2] = sign * p[..., axis]
    out *= scale
    bones = sk.bones()
    # fingers, toes' tips and eyes are bones a few cm long: drawn, they blur hands into blobs
    rest = out[0]
    tall = float(np.ptp(rest[:, 2])) or 1.0
    bones = [(a_, b_) for a_, b_ in bones if np.linalg.norm(rest[a_] - rest[b_]) >= 0.045 * tall] or bones
    heads = [j for j, n in enumerate(sk.names) if n.lower().split(":")[-1] in ("head", "head_top", "headtop")]
    head = heads[0] if heads else int(np.argmax(out[0, :, 2]))
    return out, bones, head


def _video_times(motions: dict[str, Motion], tempo_map: TempoMap | None, fps: float) -> tuple[np.ndarray, float]:
    """Song seconds of each video frame, and the song time of motion frame 0."""
    longest = max(m.duration_s for m in motions.values())
    if tempo_map is None:
        return np.arange(max(1, int(round(longest * fps)))) / fps, 0.0
    t0 = float(tempo_map.measure_start_s(1))
    end = float(tempo_map.measure_start_s(tempo_map.measure_count + 1))
    end = min(end, t0 + longest) if longest > 0 else end
    n = max(1, int(round((end - t0) * fps)))
    return t0 + np.arange(n) / fps, t0


def _sample(points: np.ndarray, frame_time: float, times: np.ndarray) -> np.ndarray:
    """Points (F x P x 3) at the given seconds from frame 0, linearly between frames; held past the end."""
    f = np.clip(times / frame_time, 0.0, points.shape[0] - 1)
    i0 = np.floor(f).astype(np.intp)
    i1 = np.minimum(i0 + 1, points.shape[0] - 1)
    t = (f - i0)[:, None, None]
    return points[i0] * (1 - t) + points[i1] * t


def _pt(p: np.ndarray) -> tuple[int, int]:
    """A pixel position (2,) as the integer pair OpenCV draws at."""
    return (int(p[0]), int(p[1]))


def _background(cam: Camera, width: float, depth: float, size: tuple[int, int]) -> np.ndarray:
    """The picture every frame starts from (h, w, 3) BGR: the house, the wings and the floor with its 1 m grid,
    the dashed centre line, the stage edge and the SR / SL labels, for a ``width`` x ``depth`` m stage."""
    import cv2  # lazy: cv2 costs 0.3 s at import; the preview is the only part of synthesis that draws

    w, h = size
    img = np.full((h, w, 3), BACKDROP, np.uint8)
    far = np.array([cam.position[0], cam.position[1] + 1e4, 0.0])  # the floor far up-stage: the horizon
    img[max(0, int(cam.project(far)[0][1])):] = (226, 230, 233)

    def px(pts: Sequence[Sequence[float]]) -> np.ndarray:
        return np.round(cam.project(np.asarray(pts, float))[0] * 16).astype(np.int32)  # 4 bits of sub-pixel

    def line(a: Sequence[float], b: Sequence[float], colour: tuple[int, int, int]) -> None:
        p = px([a, b])
        cv2.line(img, _pt(p[0]), _pt(p[1]), colour, 1, cv2.LINE_AA, 4)

    hw = width / 2
    floor = px([[-hw, 0, 0], [hw, 0, 0], [hw, depth, 0], [-hw, depth, 0]])
    wings = px([[-hw - 1.5, -0.3, 0], [hw + 1.5, -0.3, 0], [hw + 1.5, depth, 0], [-hw - 1.5, depth, 0]])
    cv2.fillPoly(img, [wings], (232, 236, 238), cv2.LINE_AA, 4)
    cv2.fillPoly(img, [floor], FLOOR, cv2.LINE_AA, 4)
    for x in np.arange(np.ceil(-hw), np.floor(hw) + 1):
        line([x, 0, 0], [x, depth, 0], GRID)
    for y in np.arange(1, np.floor(depth) + 1):
        line([-hw, y, 0], [hw, y, 0], GRID)
    for y in np.arange(0, depth, 0.4):  # the centre line, dashed
        line([0, y, 0], [0, min(y + 0.2, depth), 0], (120, 130, 138))
    cv2.polylines(img, [floor], True, INK, 2, cv2.LINE_AA, 4)
    for label, x in (("SR", -hw + 0.4), ("SL", hw - 0.9)):  # stage right / left as the dancers name them
        u, v = cam.project(np.array([x, 0.25, 0.0]))[0]
        cv2.putText(img, label, (int(u), int(v)), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (120, 130, 138), 1, cv2.LINE_AA)
    return img


def _caption(img: np.ndarray, t: float, measure: int | None, beat: float, beats: int) -> None:
    """Draw the corner: the song clock ``t`` s, and with a ``measure`` its number, the ``beat`` and a dot for
    each of its ``beats`` (the current one filled)."""
    import cv2  # lazy: as in _background

    clock = f"{int(t // 60)}:{t % 60:05.2f}"
    if measure is None:
        text = clock
    else:
        text = f"measure {measure}  beat {int(np.floor(beat))}"
    cv2.rectangle(img, (12, 12), (318, 74), (255, 255, 255), -1)
    cv2.rectangle(img, (12, 12), (318, 74), (200, 200, 200), 1)
    cv2.putText(img, text, (22, 42), cv2.FONT_HERSHEY_SIMPLEX, 0.75, INK, 2, cv2.LINE_AA)
    if measure is not None:
        cv2.putText(img, clock, (22, 65), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (110, 110, 110), 1, cv2.LINE_AA)
        current = int(np.floor(beat)) - 1
        for k in range(beats):  # one dot per beat of the measure, the current one filled
            c = (120 + 22 * k, 60)
            cv2.circle(img, c, 7, INK, -1 if k == current else 1, cv2.LINE_AA)


@dataclass(frozen=True)
class _Figure:
    """One dancer as drawn, at every video frame (F): bones as pixel pairs, its shadow, its head."""

    id: str
    colour: tuple[int, int, int]  # BGR
    pairs: np.ndarray  # (B, 2) point indices of the bones
    uv: np.ndarray  # (F, P, 2) int32 pixels in fixed point, 4 fractional bits, for smooth lines
    shadow: np.ndarray  # (F, P, 2) the same of the points dropped onto the floor
    depth: np.ndarray  # (F,) metres from the camera to the head: far dancers are drawn first
    head_uv: np.ndarray  # (F, 2) pixels
    head_px: np.ndarray  # (F,) head radius, pixels
    thick: np.ndarray  # (F,) line width, pixels

    @classmethod
    def of(cls, dancer: str, at: np.ndarray, bones: list[tuple[int, int]], head: int, cam: Camera,
           colour: tuple[int, int, int]) -> _Figure:
        """The figure of points ``at`` (F, P, 3) stage metres seen by ``cam``."""
        uv, z = cam.project(at)
        shadow, _ = cam.project(np.concatenate([at[..., :2], np.zeros(at.shape[:-1] + (1,))], axis=-1))
        return cls(dancer, colour, np.array(bones, np.intp).reshape(-1, 2), np.round(uv * 16).astype(np.int32),
                   np.round(shadow * 16).astype(np.int32), z[:, head], uv[:, head],
                   cam.focal * 0.075 / np.maximum(z[:, head], 0.5),
                   np.clip(np.round(cam.focal * 0.03 / np.maximum(z.mean(axis=1), 0.5)), 1, 8).astype(int))


@dataclass(frozen=True)
class _Clock:
    """Where each video frame is in the song: ``measure`` and ``beat`` (F,) (None: no song, seconds only),
    beats per measure, and the frames written as PNGs with their measure (or their 2-second step)."""

    measure: np.ndarray | None
    beat: np.ndarray | None
    counts: dict[int, int]
    png_frames: dict[int, int]

    @classmethod
    def of(cls, tempo_map: TempoMap | None, times: np.ndarray, t0: float, fps: float, pngs: bool) -> _Clock:
        """The clock of video frames at ``times`` (F,) song seconds, motion frame 0 at ``t0`` s."""
        n = len(times)
        if tempo_map is not None:
            m, b = tempo_map.seconds_to_measure_beat(times)
            measure, beat = np.asarray(m), np.asarray(b)
            shown = np.unique(measure)
            counts = {int(mm): tempo_map.meter_at_measure(int(mm)).numerator for mm in shown}
            starts = np.asarray(tempo_map.measure_start_s(shown), dtype=float)
            png_frames = {int(round((s - t0) * fps)): int(mm) for s, mm in zip(starts, shown, strict=True)}
            return cls(measure, beat, counts, {k: v for k, v in png_frames.items() if 0 <= k < n} if pngs else {})
        every = max(1, int(round(2.0 * fps)))  # no song: a picture every 2 s
        return cls(None, None, {}, {k: k // every for k in range(0, n, every)} if pngs else {})

    def caption(self, img: np.ndarray, k: int, t: float) -> None:
        """Draw frame ``k``'s corner (song time ``t`` s)."""
        if self.measure is not None and self.beat is not None:
            mm = int(self.measure[k])
            _caption(img, t, mm, float(self.beat[k]), self.counts.get(mm, 4))
        else:
            _caption(img, t, None, 0.0, 0)

    def png_tag(self, k: int, t: float) -> str:
        """The PNG name's tag of frame ``k`` (song time ``t`` s): its measure, or its second."""
        return f"m{self.png_frames[k]:03d}" if self.measure is not None else f"t{int(round(t)):04d}s"


def render_preview(
    motions: dict[str, Motion],
    out: Path,
    *,
    tempo_map: TempoMap | None = None,
    fps: float = 30.0,
    size: tuple[int, int] = (1280, 720),
    stage: Stage | None = None,
    png_every_measure: bool = True,
    colours: dict[str, str] | None = None,
    up: tuple[int, float] | None = None,
    scale: float | None = None,
) -> list[Path]:
    """Render every dancer as a 3D stick figure to the MP4 ``out`` (mp4v) and PNGs beside it; returns the paths.

    ``motions`` maps dancer id -> Motion.  With ``tempo_map`` (a TempoMap), every motion's
    frame 0 is the start of measure 1 (as synthesis writes them), video frames are sampled on
    the song clock from there to the end of the song or of the longest motion, the corner
    shows measure and beat, and a PNG ``<stem>-mNNN.png`` is written at each measure start;
    without it, the corner shows seconds and a PNG is written every 2 s.  ``stage`` is the
    show's Stage (width, depth in metres; default 12 x 8).  ``colours``: dancer id -> "#rrggbb"
    (default a palette).  ``up`` (axis, sign) and ``scale`` (metres per file unit) override
    the estimates from each motion.  ``size`` is (width, height) in pixels, even numbers.
    """
    if not motions:
        raise PreviewError("nothing to preview: no dancers given")
    out = Path(out)
    w, h = int(size[0]) // 2 * 2, int(size[1]) // 2 * 2
    width, depth = (stage.width, stage.depth) if stage is not None else (12.0, 8.0)
    times, t0 = _video_times(motions, tempo_map, fps)
    placed = _placed(motions, times - t0, up, scale)
    cam = house_camera(_view(placed, stage is not None, width, depth), (w, h))
    figures = [_Figure.of(d, at, bones, head, cam, _bgr((colours or {}).get(d) or PALETTE[i % len(PALETTE)]))
               for i, (d, (at, bones, head)) in enumerate(zip(motions, placed, strict=True))]
    clock = _Clock.of(tempo_map, times, t0, fps, png_every_measure)
    background = _background(cam, width, depth, (w, h))
    out.parent.mkdir(parents=True, exist_ok=True)
    paths: list[Path] = [out]

    def draw(img: np.ndarray, k: int) -> None:
        _draw_figures(img, figures, k)
        clock.caption(img, k, float(times[k]))
        if k in clock.png_frames:
            paths.append(_write_png(img, out.with_name(f"{out.stem}-{clock.png_tag(k, float(times[k]))}.png")))

    _encode(out, fps, background, len(times), draw)
    return paths


def _placed(motions: dict[str, Motion], times: np.ndarray, up: tuple[int, float] | None,
            scale: float | None) -> list[tuple[np.ndarray, list[tuple[int, int]], int]]:
    """Every dancer's points (F, P, 3) in stage metres at ``times`` (F,) s from its frame 0, its bones and its
    head point; ``up``, ``scale``: the up axis and metres per unit when not estimated from each motion."""
    placed = []
    for d, m in motions.items():
        if m.frame_count == 0:
            raise PreviewError(f"dancer {d!r} has no frames")
        dup = up or up_axis(m)
        dscale = scale if scale is not None else metres_per_unit(skeleton_height(m, dup))
        pts, bones, head = stage_points(m, dup, dscale)
        placed.append((_sample(pts, m.frame_time, times), bones, head))
    return placed


def _view(placed: list[tuple[np.ndarray, list[tuple[int, int]], int]], whole_stage: bool, width: float,
          depth: float) -> tuple[float, float, float, float]:
    """The floor region (x0, x1, y0, y1) metres the camera shows: where the dancers go (plus a margin), and the
    whole ``width`` x ``depth`` stage with ``whole_stage``."""
    floor = np.concatenate([p[0][..., :2].reshape(-1, 2) for p in placed])
    lo, hi = floor.min(axis=0) - 0.75, floor.max(axis=0) + 0.75
    if whole_stage:
        lo = np.minimum(lo, [-width / 2, 0.0])
        hi = np.maximum(hi, [width / 2, depth])
    return (float(lo[0]), float(hi[0]), float(lo[1]), float(hi[1]))


def _draw_figures(img: np.ndarray, figures: list[_Figure], k: int) -> None:
    """Draw video frame ``k`` of every figure: all the shadows, then the dancers far to near, each labelled."""
    import cv2  # lazy: as in _background

    order = sorted(figures, key=lambda d: -d.depth[k])  # far dancers first: near ones cover them
    for d in order:  # shadows under everyone first; soft grey on the floor hides jaggies, so no AA
        s = d.shadow[k][d.pairs]
        cv2.polylines(img, list(s), False, SHADOW, int(d.thick[k]) + 1, cv2.LINE_8, 4)
    for d in order:
        segs = d.uv[k][d.pairs]
        cv2.polylines(img, list(segs), False, d.colour, int(d.thick[k]), cv2.LINE_AA, 4)
        hx, hy = d.head_uv[k]
        r = max(3, int(round(d.head_px[k])))
        cv2.circle(img, (int(hx), int(hy)), r, d.colour, -1, cv2.LINE_AA)
        cv2.circle(img, (int(hx), int(hy)), r, INK, 1, cv2.LINE_AA)
        label = str(d.id)
        (tw, th), _ = cv2.getTextSize(label, cv2.FONT_HERSHEY_SIMPLEX, 0.5, 1)
        org = (int(hx) - tw // 2, int(hy) - r - 8)
        cv2.putText(img, label, org, cv2.FONT_HERSHEY_SIMPLEX, 0.5, (255, 255, 255), 3, cv2.LINE_AA)
        cv2.putText(img, label, org, cv2.FONT_HERSHEY_SIMPLEX, 0.5, d.colour, 1, cv2.LINE_AA)


def _write_png(img: np.ndarray, path: Path) -> Path:
    """``img`` written to ``path`` (PreviewError when it cannot be)."""
    import cv2  # lazy: as in _background

    if not cv2.imwrite(str(path), img):
        raise PreviewError(f"{path}: could not write the PNG")
    return path


def _encode(out: Path, fps: float, background: np.ndarray, n: int, draw: Callable[[np.ndarray, int], None]) -> None:
    """Write ``n`` frames to the MP4 ``out``: each starts as ``background`` and ``draw(img, k)`` draws frame k
    on it while a second thread encodes the previous ones (OpenCV releases the interpreter lock meanwhile)."""
    h, w = background.shape[:2]
    writer = Mp4Writer(out, fps, (w, h))
    frames_q: queue.Queue[np.ndarray | None] = queue.Queue(maxsize=6)
    # frames drawn into a ring of reused images: a fresh 2.7 MB array per frame costs page faults
    ring = [np.empty_like(background) for _ in range(frames_q.maxsize + 2)]

    def encode() -> None:  # a second core encodes while this one draws
        while (item := frames_q.get()) is not None:
            writer.write(item)

    worker = threading.Thread(target=encode, name="preview-encoder", daemon=True)
    worker.start()
    try:
        for k in range(n):
            img = ring[k % len(ring)]
            np.copyto(img, background)
            draw(img, k)
            frames_q.put(img)
    except BaseException:
        frames_q.put(None)
        worker.join()
        writer.abandon()
        raise
    frames_q.put(None)
    worker.join()
    writer.close()  # every frame on disk, or OutputError (a full disk)


def demo_preview(show_path: Path, synth_dir: Path, out: Path) -> str:
    """The demo's preview stage: every dancer BVH in ``synth_dir`` on the show's stage and song, to the MP4 ``out``
    (PNGs at each measure start beside it); returns a one-line summary."""
    show = load_show(show_path)
    colours = {d.id: d.colour for d in show.dancers}
    ids = [d.id for d in show.dancers if (Path(synth_dir) / f"{d.id}.bvh").is_file()]
    if not ids:
        raise PreviewError(f"no dancer BVH in {synth_dir}: run the synthesis first")
    motions = {d: read_bvh(Path(synth_dir) / f"{d}.bvh") for d in ids}
    t = time.perf_counter()
    paths = render_preview(motions, Path(out), tempo_map=show.music.tempo_map, stage=show.stage, colours=colours)
    took = time.perf_counter() - t
    return (f"preview: {len(motions)} dancers, {len(paths) - 1} measure PNGs, rendered in {took:.1f} s "
            f"-> {Path(out).name} and {Path(out).stem}-mNNN.png")
