"""Dancer detection: ArUco markers worn by dancers, marker id → dancer, centre → stage point.

The marker's centre is the intersection of its image diagonals (exact under
perspective for a marker lying in a plane parallel to the floor), mapped to
the stage through the floor calibration.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .calibration import FloorCalibration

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
        import cv2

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
