"""Dancer detection: ArUco markers worn by dancers, marker id → dancer, centre → stage point.

The marker's centre is the intersection of its image diagonals (exact under
perspective for a marker lying in a plane parallel to the floor), mapped to
the stage through the floor calibration.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .calibration import FloorCalibration, TsaiGround

ARUCO_DICT = "DICT_4X4_50"


@dataclass
class Detections:
    """One frame's detections: ``labels`` (N,) marker ids (-1 unknown), ``points`` (N, 2) m, ``pixels`` (N, 2) px."""

    labels: np.ndarray
    points: np.ndarray
    pixels: np.ndarray
    confidence: np.ndarray

    @classmethod
    def empty(cls) -> Detections:
        return cls(np.zeros(0, int), np.zeros((0, 2)), np.zeros((0, 2)), np.zeros(0))


def diagonal_centres(corners: np.ndarray) -> np.ndarray:
    """Intersections (N, 2) of the diagonals of quadrilaterals ``corners`` (N, 4, 2), vectorised."""
    c = np.asarray(corners, dtype=float)
    h = np.concatenate([c, np.ones(c.shape[:2] + (1,))], axis=2)
    l1 = np.cross(h[:, 0], h[:, 2])
    l2 = np.cross(h[:, 1], h[:, 3])
    p = np.cross(l1, l2)
    out = c.mean(axis=1)
    ok = np.abs(p[:, 2]) > 1e-12
    out[ok] = p[ok, :2] / p[ok, 2:3]
    return out


class MarkerDetector:
    """ArUco detector (``DICT_4X4_50``) tuned for small overhead markers (≈ 5 px per cell)."""

    def __init__(self, calibration: FloorCalibration, max_id: int | None = None) -> None:
        import cv2  # lazy: cv2 costs 0.3 s at import; the tracking modules load with `rehearse track`'s parser

        p = cv2.aruco.DetectorParameters()
        p.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_SUBPIX
        p.perspectiveRemovePixelPerCell = 8
        p.perspectiveRemoveIgnoredMarginPerCell = 0.2
        self._det = cv2.aruco.ArucoDetector(cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, ARUCO_DICT)), p)
        self._gray = cv2.cvtColor
        self._code = cv2.COLOR_BGR2GRAY
        self.calibration = calibration
        self.max_id = max_id

    def detect(self, frame: np.ndarray) -> Detections:
        """Markers in a BGR (or grey) ``frame``; ids above ``max_id`` are dropped, a repeated id keeps neither."""
        gray = self._gray(frame, self._code) if frame.ndim == 3 else frame
        corners, ids, _ = self._det.detectMarkers(gray)
        if ids is None or len(ids) == 0:
            return Detections.empty()
        ids = ids.ravel().astype(int)
        c = np.array(corners, dtype=float).reshape(-1, 4, 2)
        keep = np.ones(len(ids), bool) if self.max_id is None else ids <= self.max_id
        u, counts = np.unique(ids, return_counts=True)
        keep &= ~np.isin(ids, u[counts > 1])
        ids, c = ids[keep], c[keep]
        px = diagonal_centres(c)
        return Detections(ids, self.calibration.image_to_stage(px), px, np.ones(len(ids)))


class BlobDetector:
    """Markerless detection: MOG2 background subtraction, one detection per silhouette.

    ``point="centroid"`` (overhead camera: the silhouette's centre is over the feet) or ``"foot"``
    (elevated camera: the bottom centre of its bounding box).  Blobs smaller than ``min_area_px``
    (full-resolution pixels) are noise.  Give ``background`` (an empty-stage image) so dancers standing
    still from the first frame are not learnt as floor; ``learning_rate`` then stays low.  The work is
    done on the frame resized by ``scale`` (0.5: a quarter of the pixels, ≈ 5× faster for MOG2 and the
    components, at a cost of about a millimetre in the centroids); positions come back in full-size pixels.
    ``shadows=True`` has MOG2 tell cast shadows from bodies and leaves them out (a shadow drags the foot
    point of an elevated camera away from the feet; it costs some speed).  ``open_px`` is the opening
    that removes specks, in full-resolution pixels.
    """

    def __init__(self, calibration: FloorCalibration | TsaiGround, background: np.ndarray | None = None,
                 point: str = "centroid", min_area_px: int = 200, learning_rate: float = 0.0005,
                 scale: float = 0.5, shadows: bool = False, open_px: int = 5) -> None:
        import cv2

        if point not in ("centroid", "foot"):
            raise ValueError(f"point: expected centroid or foot, got {point!r}")
        if not 0 < scale <= 1:
            raise ValueError(f"scale: expected 0 < scale <= 1, got {scale}")
        self._cv2 = cv2
        self._mog = cv2.createBackgroundSubtractorMOG2(history=500, varThreshold=25, detectShadows=shadows)
        self.shadows = shadows
        k = max(3, int(round(open_px * scale)) | 1)  # the opening of full resolution, at least 3 px
        self._kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (k, k))
        self.calibration = calibration
        self.point = point
        self.min_area_px = min_area_px
        self.learning_rate = learning_rate
        self.scale = scale
        if background is not None:
            small = self._small(background)
            for _ in range(3):
                self._mog.apply(small, learningRate=1.0 if _ == 0 else 0.5)

    def _small(self, frame: np.ndarray) -> np.ndarray:
        if self.scale == 1:
            return frame
        return self._cv2.resize(frame, None, fx=self.scale, fy=self.scale, interpolation=self._cv2.INTER_AREA)

    def mask(self, frame: np.ndarray) -> np.ndarray:
        """The foreground mask (uint8 0/255) of ``frame`` at ``scale``, cleaned by an opening."""
        cv2 = self._cv2
        m = self._mog.apply(self._small(frame), learningRate=self.learning_rate)
        if self.shadows:  # MOG2 marks shadow pixels 127, bodies 255
            m = cv2.threshold(m, 200, 255, cv2.THRESH_BINARY)[1]
        return cv2.morphologyEx(m, cv2.MORPH_OPEN, self._kernel)

    def detect(self, frame: np.ndarray) -> Detections:
        """Silhouettes in ``frame`` as unlabelled detections; confidence grows with area up to 1."""
        cv2 = self._cv2
        n, _, stats, cent = cv2.connectedComponentsWithStats(self.mask(frame), connectivity=8)
        area = stats[1:, cv2.CC_STAT_AREA] / self.scale**2  # in full-resolution pixels
        keep = np.nonzero(area >= self.min_area_px)[0] + 1
        if len(keep) == 0:
            return Detections.empty()
        st = stats[keep].astype(float)
        if self.point == "centroid":
            px = (cent[keep] + 0.5) / self.scale - 0.5  # pixel centres of the small image -> full size
        else:  # box edges scale as they are
            px = np.stack([st[:, 0] + st[:, 2] / 2.0, st[:, 1] + st[:, 3]], axis=1) / self.scale
        conf = np.minimum(1.0, area[keep - 1] / (4.0 * self.min_area_px))
        return Detections(np.full(len(keep), -1), self.calibration.image_to_stage(px), px, conf)
