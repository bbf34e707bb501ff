"""Surveying the floor: known stage points found in camera images, for the floor calibration.

A *markers file* (TOML) says where things are on the stage::

    dictionary = "DICT_4X4_50"          # ArUco dictionary of the floor markers
    [markers]                           # marker id = stage position (m) of its centre
    40 = [-5.0, 1.0]
    41 = [5.0, 1.0]
    42 = [5.0, 7.0]
    43 = [-5.0, 7.0]
    [board]                             # optional ChArUco board (lens calibration, floor points)
    squares = [7, 5]                    # squares across, down
    square_m = 0.10
    marker_m = 0.075
    dictionary = "DICT_5X5_100"
    origin = [0.0, 2.0]                 # optional: stage position of the board's corner 0 (m) ...
    rotation_deg = 0.0                  # ... and the angle of its x axis from stage x

Floor markers should use ids no dancer wears (dancers wear 0..n-1).  Marker centres
are the intersections of their diagonals (exact under perspective); found in several
frames of a video they are the per-id median.  :func:`calibrate_lens` fits OpenCV's
lens model from views of the ChArUco board.
"""

from __future__ import annotations

import math
import tomllib
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from rehearse.drivers.camera import Camera, CameraError

from ..files import read_text
from .calibration import CalibrationError, FloorCalibration, Lens, fit_homography
from .detection import diagonal_centres

MAX_MARKERS_BYTES = 1_000_000


@dataclass(frozen=True)
class Board:
    """A ChArUco board: ``squares`` (across, down), ``square_m`` and ``marker_m`` sides (m), its dictionary,
    and where it lies on the stage (``origin`` m, ``rotation_deg``), if it lies there."""

    squares: tuple[int, int]
    square_m: float
    marker_m: float
    dictionary: str = "DICT_5X5_100"
    origin: tuple[float, float] | None = None
    rotation_deg: float = 0.0

    def cv(self):
        """The OpenCV ``CharucoBoard``."""
        import cv2  # lazy: cv2 costs 0.3 s at import; the tracking modules load with `rehearse track`'s parser

        return cv2.aruco.CharucoBoard(self.squares, self.square_m, self.marker_m, aruco_dictionary(self.dictionary))

    def stage_points(self, corner_ids: np.ndarray) -> np.ndarray:
        """Stage positions (N, 2) m of the board's inner corners ``corner_ids`` (needs ``origin``)."""
        if self.origin is None:
            raise CalibrationError("board: no origin given, so its corners have no stage position")
        local = self.cv().getChessboardCorners()[np.asarray(corner_ids, dtype=int), :2]
        a = math.radians(self.rotation_deg)
        R = np.array([[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]])
        return np.asarray(self.origin) + local @ R.T


@dataclass
class FloorMarkers:
    """Floor markers: ArUco ``dictionary``, ``positions`` id → stage (x, y) m, and an optional ChArUco ``board``."""

    dictionary: str = "DICT_4X4_50"
    positions: dict[int, tuple[float, float]] = field(default_factory=dict)
    board: Board | None = None


def aruco_dictionary(name: str):
    """OpenCV's predefined ArUco dictionary ``name`` (e.g. ``DICT_4X4_50``)."""
    import cv2

    if not name.startswith("DICT_") or not hasattr(cv2.aruco, name):
        raise CalibrationError(f"dictionary: {name!r} is not an OpenCV ArUco dictionary (e.g. DICT_4X4_50)")
    return cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, name))


def _pair(v: object, where: str) -> tuple[float, float]:
    if not isinstance(v, list) or len(v) != 2 or not all(isinstance(x, (int, float)) for x in v):
        raise CalibrationError(f"{where}: expected [x, y] in metres, got {v!r}")
    x, y = float(v[0]), float(v[1])
    if not (math.isfinite(x) and math.isfinite(y)):
        raise CalibrationError(f"{where}: expected finite [x, y], got {v!r}")
    return x, y


def parse_markers(text: str, where: str = "markers.toml") -> FloorMarkers:
    """A markers file's text (see the module docstring); errors name ``where`` and the key."""
    try:
        d = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise CalibrationError(f"{where}: not TOML: {exc}") from None
    dictionary = d.get("dictionary", "DICT_4X4_50")
    if not isinstance(dictionary, str):
        raise CalibrationError(f"{where}: dictionary: expected a name such as \"DICT_4X4_50\"")
    try:
        aruco_dictionary(dictionary)
    except CalibrationError as exc:
        raise CalibrationError(f"{where}: {exc}") from None
    raw = d.get("markers", {})
    if not isinstance(raw, dict):
        raise CalibrationError(f"{where}: [markers]: expected a table of id = [x, y]")
    pos = {}
    for k, v in raw.items():
        if not k.isdigit() or int(k) > 1000:
            raise CalibrationError(f"{where}: markers.{k}: expected a marker id 0..1000")
        pos[int(k)] = _pair(v, f"{where}: markers.{k}")
    board = None
    if "board" in d:
        b = d["board"]
        try:
            sq = b["squares"]
            if not (isinstance(sq, list) and len(sq) == 2 and all(isinstance(x, int) and 2 <= x <= 100 for x in sq)):
                raise CalibrationError(f"{where}: board.squares: expected [across, down], each 2..100")
            side, mk = float(b["square_m"]), float(b["marker_m"])
            if not (0 < mk < side < 10):
                raise CalibrationError(f"{where}: board: need 0 < marker_m < square_m < 10 m")
            name = str(b.get("dictionary", "DICT_5X5_100"))
            aruco_dictionary(name)  # raises with the name; prefixed below
            origin = _pair(b["origin"], f"{where}: board.origin") if "origin" in b else None
            rot = float(b.get("rotation_deg", 0.0))
            if not math.isfinite(rot):
                raise CalibrationError(f"{where}: board.rotation_deg: expected a finite angle")
        except (KeyError, TypeError, ValueError) as exc:
            raise CalibrationError(f"{where}: [board] needs squares, square_m and marker_m numbers ({exc})") from None
        except CalibrationError as exc:
            msg = str(exc)
            raise CalibrationError(msg if msg.startswith(where) else f"{where}: board.{msg}") from None
        board = Board((sq[0], sq[1]), side, mk, name, origin, rot)
    return FloorMarkers(dictionary, pos, board)


def load_markers(path: str | Path) -> FloorMarkers:
    """Read a markers file."""
    return parse_markers(read_text(path, MAX_MARKERS_BYTES, CalibrationError, "a markers file"), str(path))


def _gray(image: np.ndarray) -> np.ndarray:
    import cv2

    return cv2.cvtColor(image, cv2.COLOR_BGR2GRAY) if image.ndim == 3 else image


def find_aruco(image: np.ndarray, dictionary: str = "DICT_4X4_50") -> tuple[np.ndarray, np.ndarray]:
    """ArUco markers in ``image``: ids (N,) and diagonal-intersection centres (N, 2) px; repeated ids dropped."""
    import cv2

    p = cv2.aruco.DetectorParameters()
    p.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_SUBPIX
    det = cv2.aruco.ArucoDetector(aruco_dictionary(dictionary), p)
    corners, ids, _ = det.detectMarkers(_gray(image))
    if ids is None or len(ids) == 0:
        return np.zeros(0, int), np.zeros((0, 2))
    ids = ids.ravel().astype(int)
    u, n = np.unique(ids, return_counts=True)
    keep = ~np.isin(ids, u[n > 1])
    return ids[keep], diagonal_centres(np.array(corners, dtype=float).reshape(-1, 4, 2)[keep])


def find_board(image: np.ndarray, board: Board) -> tuple[np.ndarray, np.ndarray]:
    """ChArUco inner corners of ``board`` in ``image``: corner ids (N,) and sub-pixel positions (N, 2) px."""
    import cv2

    corners, ids, _, _ = cv2.aruco.CharucoDetector(board.cv()).detectBoard(_gray(image))
    if ids is None or len(ids) == 0:
        return np.zeros(0, int), np.zeros((0, 2))
    return ids.ravel().astype(int), np.asarray(corners, dtype=float).reshape(-1, 2)


def survey(images: list[np.ndarray], markers: FloorMarkers) -> tuple[np.ndarray, np.ndarray, list[str]]:
    """Image (N, 2) px ↔ stage (N, 2) m pairs of the known floor points seen in ``images`` (median per point).

    Also returns the floor markers that were never seen ("marker 42"); a board's corners are not listed,
    since some are usually hidden by the board's angle or the dancers.
    """
    seen: dict[tuple[str, int], list[np.ndarray]] = {}
    for img in images:
        if markers.positions:
            ids, px = find_aruco(img, markers.dictionary)
            for i, p in zip(ids, px, strict=True):
                if int(i) in markers.positions:
                    seen.setdefault(("marker", int(i)), []).append(p)
        if markers.board is not None and markers.board.origin is not None:
            ids, px = find_board(img, markers.board)
            for i, p in zip(ids, px, strict=True):
                seen.setdefault(("board corner", int(i)), []).append(p)
    keys = sorted(seen)
    img_pts = np.array([np.median(seen[k], axis=0) for k in keys]).reshape(-1, 2)
    board = markers.board  # a board corner is only seen (above) when there is a board
    stage = [markers.positions[i] if kind == "marker" or board is None else tuple(board.stage_points(np.array([i]))[0])
             for kind, i in keys]
    missing = [f"marker {i}" for i in sorted(markers.positions) if ("marker", i) not in seen]
    return img_pts, np.array(stage, dtype=float).reshape(-1, 2), missing


def calibrate_lens(images: list[np.ndarray], board: Board, min_corners: int = 8) -> tuple[Lens, float, int]:
    """OpenCV's lens model from views of a ChArUco ``board``: the :class:`Lens`, RMS reprojection (px), views used.

    Views need ``min_corners`` corners that are not all on one line; at least 3 views are needed, ≥ 10 with the
    board in every part of the frame is better.  Fits k1, k2, p1, p2 (k3 = 0).
    """
    import cv2

    cvb = board.cv()
    det = cv2.aruco.CharucoDetector(cvb)
    obj, img = [], []
    size = None
    for im in images:
        g = _gray(im)
        size = (g.shape[1], g.shape[0])
        corners, ids, _, _ = det.detectBoard(g)
        if ids is None or len(ids) < min_corners or cvb.checkCharucoCornersCollinear(ids):
            continue
        o, p = cvb.matchImagePoints(corners, ids)
        obj.append(o.astype(np.float32))
        img.append(p.astype(np.float32))
    if len(obj) < 3 or size is None:
        raise CalibrationError(f"lens: the ChArUco board was found in {len(obj)} of {len(images)} views; need at "
                               f"least 3 (10 or more from different angles is better)")
    # k3 fixed at 0: with the few views a rehearsal takes it only overfits the frame corners
    rms, K, dist, _, _ = cv2.calibrateCamera(obj, img, size, None, None, flags=cv2.CALIB_FIX_K3)
    return Lens("opencv", K, dist.ravel()[:5]), float(rms), len(obj)


IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".webp")


def read_views(source: str, max_frames: int, step: int = 1) -> list[np.ndarray]:
    """Images (BGR) of ``source``: one image file, or up to ``max_frames`` frames (every ``step``-th) of a video."""
    if source.lower().endswith(IMAGE_SUFFIXES):
        import cv2

        img = cv2.imread(source)
        if img is None:
            raise CalibrationError(f"{source}: cannot read as an image")
        return [img]
    try:
        cam = Camera(source)
    except CameraError as exc:
        raise CalibrationError(str(exc)) from None
    views = []
    with cam:
        for k, frame in enumerate(cam.frames()):
            if k % step == 0:
                views.append(frame.image)
            if len(views) >= max_frames:
                break
    if not views:
        raise CalibrationError(f"{source}: no frames could be read")
    return views


def parse_point(text: str) -> tuple[tuple[float, float], tuple[float, float]]:
    """``"U,V,X,Y"`` → ((u, v) px, (x, y) m)."""
    try:
        u, v, x, y = (float(t) for t in text.split(","))
    except ValueError:
        raise CalibrationError(f"--points {text!r}: expected U,V,X,Y (pixel column, row, stage x, y in m)") from None
    if not all(map(math.isfinite, (u, v, x, y))):
        raise CalibrationError(f"--points {text!r}: numbers must be finite")
    return (u, v), (x, y)


def fit_surveyed(views: list[np.ndarray], markers: FloorMarkers | None,
                 pairs: list[tuple[tuple[float, float], tuple[float, float]]], lens: Lens | None = None,
                 warn: Callable[[str], None] = print) -> FloorCalibration:
    """The floor homography from the ``markers`` seen in ``views`` and the given image (px) ↔ stage (m)
    ``pairs``; markers never seen are passed to ``warn`` (an error when fewer than 4 points are known)."""
    img, stg, missing = survey(views, markers) if markers else (np.zeros((0, 2)), np.zeros((0, 2)), [])
    if pairs:
        img = np.r_[img, np.array([p[0] for p in pairs])]
        stg = np.r_[stg, np.array([p[1] for p in pairs])]
    if len(img) < 4:
        lost = f"; not seen: {', '.join(missing[:8])}" if missing else ""
        raise CalibrationError(f"{len(img)} known points found, need at least 4{lost}")
    if missing:
        warn(f"not seen: {', '.join(missing)}")
    size = (views[0].shape[1], views[0].shape[0])
    return fit_homography(img, stg, size, lens=lens)
