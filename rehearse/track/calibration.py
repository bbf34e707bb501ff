"""Floor calibration: the homography between camera pixels and stage metres.

A :class:`FloorCalibration` holds the 3×3 matrix ``H`` mapping image points
(pixels, origin top left) to stage points (metres, origin centre stage on the
downstage edge, x to stage left, y upstage), the image size, the point pairs it
was fitted from and its reprojection error.  It is read and written as
``calib.toml``.  An optional :class:`Lens` (OpenCV's model, e.g. from a ChArUco
board, or Tsai's) is removed from pixels before the homography.  :class:`TsaiCamera`
imports a Tsai calibration (the PETS 2009 XML) and maps pixels to its ground plane
through the lens model; :meth:`TsaiCamera.floor_calibration` turns it into a calib.toml.
"""

from __future__ import annotations

import math
import tomllib
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import RehearseError
from ..files import read_text, write_atomic

MAX_CONDITION = 1e12  # condition number of a usable (normalised) homography
MAX_FILE_BYTES = 1_000_000


class CalibrationError(RehearseError):
    """A calibration that cannot be made or read."""


def _as_points(a: object, what: str) -> np.ndarray:
    p = np.asarray(a, dtype=float)
    if p.ndim != 2 or p.shape[1] != 2:
        raise CalibrationError(f"{what}: expected N×2 points, got shape {p.shape}")
    if not np.all(np.isfinite(p)):
        raise CalibrationError(f"{what}: points must be finite numbers")
    return p


def apply_homography(H: np.ndarray, points: np.ndarray) -> np.ndarray:
    """``points`` (..., 2) mapped through the 3×3 ``H``; vectorised over any leading shape."""
    p = np.asarray(points, dtype=float)
    q = p @ H[:, :2].T + H[:, 2]
    return q[..., :2] / q[..., 2:3]


def _collinear(p: np.ndarray, tol: float) -> bool:
    """True when no three of ``p`` (N, 2) span an area above ``tol`` relative to their spread."""
    c = p - p.mean(axis=0)
    s = np.linalg.svd(c, compute_uv=False)
    return bool(s[1] <= tol * max(s[0], 1e-300))


LENS_MODELS = ("opencv", "tsai")


@dataclass
class Lens:
    """Lens distortion of a camera, removed from pixel coordinates before the floor homography.

    ``model="opencv"``: OpenCV's Brown–Conrady model, ``K`` the camera matrix (px), ``dist`` (k1, k2, p1, p2[, k3]).
    ``model="tsai"``: Tsai's radial term on the sensor, ``K`` maps sensor millimetres to pixels
    (``[[sx/dpx, 0, cx], [0, 1/dpy, cy], [0, 0, 1]]``), ``dist`` is ``[kappa1]`` (1/mm²); undistortion is
    exact (``Xu = Xd (1 + κ r_d²)``), distortion iterates.
    """

    model: str
    K: np.ndarray
    dist: np.ndarray

    def __post_init__(self) -> None:
        self.K = np.asarray(self.K, dtype=float).reshape(3, 3)
        self.dist = np.asarray(self.dist, dtype=float).ravel()
        if self.model not in LENS_MODELS:
            raise CalibrationError(f"lens model: expected one of {', '.join(LENS_MODELS)}, got {self.model!r}")
        want = (1,) if self.model == "tsai" else (4, 5, 8, 12, 14)
        if len(self.dist) not in want or not np.all(np.isfinite(self.dist)) or not np.all(np.isfinite(self.K)):
            raise CalibrationError(f"lens: {self.model} distortion needs {' or '.join(map(str, want))} finite numbers, "
                                   f"got {len(self.dist)}")
        if abs(np.linalg.det(self.K)) < 1e-12 or self.K[2, 2] != 1.0:
            raise CalibrationError("lens: camera matrix must be invertible with K[2][2] = 1")

    def undistort(self, pixels: np.ndarray) -> np.ndarray:
        """Ideal (pinhole) pixel coordinates (..., 2) of observed pixels (..., 2)."""
        p = np.asarray(pixels, dtype=float)
        q = p.reshape(-1, 2)
        if len(q) == 0:
            return p.copy()
        if self.model == "tsai":
            m = apply_homography(np.linalg.inv(self.K), q)
            return apply_homography(self.K, m * (1.0 + self.dist[0] * (m**2).sum(-1, keepdims=True))).reshape(p.shape)
        import cv2  # lazy: cv2 costs 0.3 s at import; the tracking modules load with `rehearse track`'s parser

        # OpenCV's default 5 iterations leave ~0.1 px at the corners of a strong lens; iterate to convergence
        crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-10)
        return cv2.undistortPoints(q.reshape(-1, 1, 2), self.K, self.dist, None, None, self.K,
                                   crit).reshape(p.shape)

    def distort(self, pixels: np.ndarray) -> np.ndarray:
        """Observed pixel coordinates (..., 2) of ideal (pinhole) pixels (..., 2)."""
        p = np.asarray(pixels, dtype=float)
        q = p.reshape(-1, 2)
        if len(q) == 0:
            return p.copy()
        m = apply_homography(np.linalg.inv(self.K), q)
        if self.model == "tsai":
            md = m.copy()
            for _ in range(30):  # fixed point of Xd = Xu / (1 + κ |Xd|²); converges for the small κ r² of real lenses
                md = m / (1.0 + self.dist[0] * (md**2).sum(-1, keepdims=True))
            return apply_homography(self.K, md).reshape(p.shape)
        import cv2

        obj = np.c_[m, np.ones(len(m))].reshape(-1, 1, 3)
        out, _ = cv2.projectPoints(obj, np.zeros(3), np.zeros(3), self.K, self.dist)
        return out.reshape(p.shape)


@dataclass
class FloorCalibration:
    """Image pixels ↔ stage metres through the floor homography ``H`` (image → stage)."""

    H: np.ndarray
    image_size: tuple[int, int]  # (width, height) pixels
    image_points: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))  # (N, 2) px
    stage_points: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))  # (N, 2) m
    lens: Lens | None = None  # removed from pixels before H (H maps ideal pixels to the stage)

    def __post_init__(self) -> None:
        self.H = np.asarray(self.H, dtype=float).reshape(3, 3)
        check_homography(self.H)
        self.H_inv = np.linalg.inv(self.H)

    def image_to_stage(self, pixels: np.ndarray) -> np.ndarray:
        """Stage points (..., 2) m of image points (..., 2) px."""
        return apply_homography(self.H, pixels if self.lens is None else self.lens.undistort(pixels))

    def stage_to_image(self, metres: np.ndarray) -> np.ndarray:
        """Image points (..., 2) px of stage points (..., 2) m."""
        ideal = apply_homography(self.H_inv, metres)
        return ideal if self.lens is None else self.lens.distort(ideal)

    def reprojection_errors(self) -> tuple[np.ndarray, np.ndarray]:
        """Per point: stage error (N,) m of mapped image points, image error (N,) px of mapped stage points."""
        if len(self.image_points) == 0:
            return np.zeros(0), np.zeros(0)
        e_stage = np.linalg.norm(self.image_to_stage(self.image_points) - self.stage_points, axis=1)
        e_image = np.linalg.norm(self.stage_to_image(self.stage_points) - self.image_points, axis=1)
        return e_stage, e_image

    def report(self) -> dict[str, float]:
        """Reprojection error summary: RMS and max, in metres on the stage and pixels in the image."""
        es, ei = self.reprojection_errors()
        if len(es) == 0:
            return {"points": 0}
        return {"points": int(len(es)), "rms_m": float(np.sqrt(np.mean(es**2))), "max_m": float(es.max()),
                "rms_px": float(np.sqrt(np.mean(ei**2))), "max_px": float(ei.max())}

    def accuracy_line(self) -> str:
        """The reprojection errors in words: RMS and max in cm on the stage and px in the image, and where the
        worst point is (image px = stage m)."""
        rep = self.report()
        es, _ = self.reprojection_errors()
        worst = int(np.argmax(es)) if len(es) else -1
        far = "" if worst < 0 else (f"; worst at image ({self.image_points[worst][0]:.0f}, "
                                    f"{self.image_points[worst][1]:.0f}) px = stage ({self.stage_points[worst][0]:.2f}, "
                                    f"{self.stage_points[worst][1]:.2f}) m")
        return (f"reprojection RMS {rep.get('rms_m', 0) * 100:.2f} cm (max {rep.get('max_m', 0) * 100:.2f} cm) on the "
                f"stage, {rep.get('rms_px', 0):.2f} px (max {rep.get('max_px', 0):.2f} px) in the image{far}")

    # ---- TOML --------------------------------------------------------------------------------------
    def to_toml(self) -> str:
        """``calib.toml`` text: [homography] matrix and image size, [[points]], [error]."""
        def num(x: float) -> str:
            return repr(float(x))

        rows = ", ".join("[" + ", ".join(num(v) for v in r) + "]" for r in self.H)
        lines = ["# rehearse floor calibration: image pixels -> stage metres",
                 "[homography]", f"image_to_stage = [{rows}]",
                 f"image_size = [{int(self.image_size[0])}, {int(self.image_size[1])}]", ""]
        for (u, v), (x, y) in zip(self.image_points, self.stage_points, strict=True):
            lines += ["[[points]]", f"image = [{num(u)}, {num(v)}]", f"stage = [{num(x)}, {num(y)}]", ""]
        if self.lens is not None:
            K = ", ".join("[" + ", ".join(num(v) for v in r) + "]" for r in self.lens.K)
            lines += ["[lens]", f'model = "{self.lens.model}"', f"camera_matrix = [{K}]",
                      f"distortion = [{', '.join(num(v) for v in self.lens.dist)}]", ""]
        rep = self.report()
        if rep.get("points"):
            lines += ["[error]"] + [f"{k} = {v if k == 'points' else num(v)}" for k, v in rep.items()] + [""]
        return "\n".join(lines)

    def save(self, path: str | Path) -> None:
        """Write ``calib.toml`` atomically."""
        write_atomic(path, self.to_toml().encode("utf-8"))

    @classmethod
    def from_toml(cls, text: str, where: str = "calib.toml") -> FloorCalibration:
        """Parse ``calib.toml`` text (``where`` names it in errors)."""
        try:
            d = tomllib.loads(text)
        except tomllib.TOMLDecodeError as exc:
            raise CalibrationError(f"{where}: not TOML: {exc}") from None
        h = d.get("homography")
        if not isinstance(h, dict) or "image_to_stage" not in h or "image_size" not in h:
            raise CalibrationError(f"{where}: [homography] needs image_to_stage (3×3) and image_size [w, h]")
        try:
            H = np.array(h["image_to_stage"], dtype=float)
            size = tuple(int(v) for v in h["image_size"])
        except (TypeError, ValueError):
            raise CalibrationError(f"{where}: [homography] values must be numbers") from None
        if H.shape != (3, 3) or len(size) != 2:
            raise CalibrationError(f"{where}: image_to_stage must be 3×3 and image_size [w, h]")
        pts = d.get("points", [])
        try:
            img = np.array([p["image"] for p in pts], dtype=float).reshape(-1, 2)
            stg = np.array([p["stage"] for p in pts], dtype=float).reshape(-1, 2)
        except (KeyError, TypeError, ValueError):
            raise CalibrationError(f"{where}: each [[points]] needs image = [u, v] and stage = [x, y]") from None
        lens = None
        if "lens" in d:
            ln = d["lens"]
            if not isinstance(ln, dict) or not {"model", "camera_matrix", "distortion"} <= set(ln):
                raise CalibrationError(f"{where}: [lens] needs model, camera_matrix (3×3) and distortion")
            try:
                lens = Lens(str(ln["model"]), np.array(ln["camera_matrix"], dtype=float).reshape(3, 3),
                            np.array(ln["distortion"], dtype=float))
            except (TypeError, ValueError):
                raise CalibrationError(f"{where}: [lens] camera_matrix must be 3×3 numbers, distortion numbers") from None
            except CalibrationError as exc:
                raise CalibrationError(f"{where}: {exc}") from None
        try:
            return cls(H, (size[0], size[1]), img, stg, lens)
        except CalibrationError as exc:
            raise CalibrationError(f"{where}: {exc}") from None

    @classmethod
    def load(cls, path: str | Path) -> FloorCalibration:
        """Read ``calib.toml``."""
        return cls.from_toml(read_text(path, MAX_FILE_BYTES, CalibrationError, "a calibration"), str(path))


def check_homography(H: np.ndarray) -> None:
    """Raise :class:`CalibrationError` when ``H`` is not finite or is (nearly) singular."""
    if H.shape != (3, 3) or not np.all(np.isfinite(H)):
        raise CalibrationError("degenerate homography: matrix must be a finite 3×3")
    Hn = H / np.abs(H).max() if np.abs(H).max() > 0 else H
    cond = np.linalg.cond(Hn)
    if not np.isfinite(cond) or cond > MAX_CONDITION:
        raise CalibrationError(f"degenerate homography: condition number {cond:.3g} > {MAX_CONDITION:.0e}")


def fit_homography(image_points: np.ndarray, stage_points: np.ndarray,
                   image_size: tuple[int, int], ransac_px: float | None = None,
                   lens: Lens | None = None) -> FloorCalibration:
    """Fit the floor homography from ≥ 4 image (px) ↔ stage (m) point pairs.

    Least squares over all points, or RANSAC with ``ransac_px`` reprojection threshold
    (in stage metres, since the fit maps image → stage) when given.  With ``lens`` the
    image points are undistorted first (the calibration keeps the lens).
    """
    import cv2

    img = _as_points(image_points, "image points")
    stg = _as_points(stage_points, "stage points")
    if len(img) != len(stg):
        raise CalibrationError(f"calibration: {len(img)} image points but {len(stg)} stage points")
    if len(img) < 4:
        raise CalibrationError(f"calibration: need at least 4 point pairs, got {len(img)}")
    for p, what in ((img, "image"), (stg, "stage")):
        if _collinear(p, 1e-6):
            raise CalibrationError(f"degenerate homography: the {what} points are collinear")
    method = cv2.RANSAC if ransac_px is not None else 0
    ideal = img if lens is None else lens.undistort(img)
    H, _ = cv2.findHomography(ideal, stg, method, ransac_px or 3.0)
    if H is None:
        raise CalibrationError("degenerate homography: OpenCV found no homography for these points")
    return FloorCalibration(H, image_size, img, stg, lens)


# ---- Tsai -------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class TsaiCamera:
    """A Tsai (1987) camera: pinhole plus one radial distortion term, world units mm.

    ``dx, dy`` sensor element size (mm), ``dpx`` effective x pixel size (``dx·ncx/nfx``),
    ``cx, cy`` image centre (px), ``sx`` horizontal scale, ``focal`` (mm), ``kappa1`` (1/mm²),
    ``R`` world → camera rotation from ``rx, ry, rz`` (rad), ``T`` translation (mm).
    """

    width: int
    height: int
    dpx: float
    dpy: float
    cx: float
    cy: float
    sx: float
    focal: float
    kappa1: float
    R: np.ndarray
    T: np.ndarray

    @staticmethod
    def rotation(rx: float, ry: float, rz: float) -> np.ndarray:
        """Tsai's rotation matrix (Willson's convention) from Euler angles in radians."""
        sa, ca, sb, cb, sg, cg = math.sin(rx), math.cos(rx), math.sin(ry), math.cos(ry), math.sin(rz), math.cos(rz)
        return np.array([[cb * cg, cg * sa * sb - ca * sg, sa * sg + ca * cg * sb],
                         [cb * sg, sa * sb * sg + ca * cg, ca * sb * sg - cg * sa],
                         [-sb, cb * sa, ca * cb]])

    @classmethod
    def from_xml(cls, path: str | Path) -> TsaiCamera:
        """Read a Tsai calibration XML (``<Geometry>``, ``<Intrinsic>``, ``<Extrinsic>``, as in PETS 2009)."""
        text = read_text(path, MAX_FILE_BYTES, CalibrationError, "a Tsai calibration")
        try:
            root = ET.fromstring(text)
            g, i, e = (root.find(t) for t in ("Geometry", "Intrinsic", "Extrinsic"))
            if g is None or i is None or e is None:
                raise CalibrationError(f"{path}: needs Geometry, Intrinsic and Extrinsic elements")
            def f(el: ET.Element, k: str, positive: bool = False) -> float:
                v = float(el.attrib[k])
                if not math.isfinite(v) or (positive and v <= 0):
                    raise ValueError(f"{el.tag} {k}={el.attrib[k]!r}: expected a finite{' positive' if positive else ''}"
                                     " number")
                return v

            dx, ncx, nfx = f(g, "dx", True), f(g, "ncx", True), f(g, "nfx", True)
            dpx = f(g, "dpx", True) if "dpx" in g.attrib else dx * ncx / nfx
            dpy = f(g, "dpy", True) if "dpy" in g.attrib else f(g, "dy", True)
            return cls(int(f(g, "width", True)), int(f(g, "height", True)), dpx, dpy,
                       f(i, "cx"), f(i, "cy"), f(i, "sx", True), f(i, "focal", True), f(i, "kappa1"),
                       cls.rotation(f(e, "rx"), f(e, "ry"), f(e, "rz")),
                       np.array([f(e, "tx"), f(e, "ty"), f(e, "tz")]))
        except ET.ParseError as exc:
            raise CalibrationError(f"{path}: not XML: {exc}") from None
        except KeyError as exc:
            raise CalibrationError(f"{path}: missing attribute {exc}") from None
        except ValueError as exc:
            raise CalibrationError(f"{path}: bad attribute: {exc}") from None

    def world_to_image(self, world_mm: np.ndarray) -> np.ndarray:
        """Image points (N, 2) px of world points (N, 3) mm, with radial distortion."""
        pc = np.asarray(world_mm, dtype=float) @ self.R.T + self.T
        xu, yu = self.focal * pc[:, 0] / pc[:, 2], self.focal * pc[:, 1] / pc[:, 2]
        # invert Xu = Xd (1 + k r_d²) by fixed-point iteration on the distortion factor
        xd, yd = xu.copy(), yu.copy()
        for _ in range(20):
            fac = 1.0 + self.kappa1 * (xd**2 + yd**2)
            xd, yd = xu / fac, yu / fac
        return np.stack([self.sx * xd / self.dpx + self.cx, yd / self.dpy + self.cy], axis=1)

    def image_to_ground(self, pixels: np.ndarray) -> np.ndarray:
        """Ground-plane (world z = 0) points (..., 2) in metres of image points (..., 2) px."""
        p = np.asarray(pixels, dtype=float)
        xd = (p[..., 0] - self.cx) * self.dpx / self.sx
        yd = (p[..., 1] - self.cy) * self.dpy
        fac = 1.0 + self.kappa1 * (xd**2 + yd**2)
        d = np.stack([xd * fac, yd * fac, np.full_like(xd, self.focal)], axis=-1)  # ray in camera frame
        dw = d @ self.R  # = R^T d, the ray direction in the world frame
        c = -self.R.T @ self.T  # camera centre in the world
        lam = -c[2] / dw[..., 2]
        return (c[:2] + lam[..., None] * dw[..., :2]) / 1000.0

    def floor_calibration(self, size: tuple[int, int] | None = None, grid_m: float = 2.0) -> FloorCalibration:
        """The exact :class:`FloorCalibration` (Tsai lens + ground homography, metres) for video of ``size`` px.

        Its points are a ``grid_m`` ground grid seen in the image, projected through this camera's own
        model, so its reprojection error shows how well the file's calibration is reproduced.
        """
        w, h = (self.width, self.height) if size is None else (int(size[0]), int(size[1]))
        S = np.diag([w / self.width, h / self.height, 1.0])
        Kmm = S @ np.array([[self.sx / self.dpx, 0.0, self.cx], [0.0, 1.0 / self.dpy, self.cy], [0.0, 0.0, 1.0]])
        G = Kmm @ np.diag([self.focal, self.focal, 1.0]) @ np.c_[self.R[:, 0], self.R[:, 1], self.T]  # ground mm → px
        H = np.linalg.inv(G @ np.diag([1000.0, 1000.0, 1.0]))
        # ground points in view: a grid around the point under the image centre, kept where it lands in the frame
        centre = TsaiGround(self, (w, h)).image_to_stage(np.array([w / 2, h / 2]))
        g = np.arange(-15, 16) * grid_m
        pts = np.stack(np.meshgrid(g, g), -1).reshape(-1, 2) + centre
        depth = (np.c_[pts * 1000.0, np.zeros(len(pts))] @ self.R.T + self.T)[:, 2]
        pts = pts[depth > 0]
        px = self.world_to_image(np.c_[pts * 1000.0, np.zeros(len(pts))]) @ S[:2, :2]
        inside = (px[:, 0] >= 0) & (px[:, 0] < w) & (px[:, 1] >= 0) & (px[:, 1] < h)
        return FloorCalibration(H, (w, h), px[inside], pts[inside], Lens("tsai", Kmm, np.array([self.kappa1])))

    def ground_mapper(self, size: tuple[int, int] | None = None) -> TsaiGround:
        """An ``image_to_stage`` mapper for video of ``size`` (w, h) px (a rescaled copy of this camera's image)."""
        return TsaiGround(self, (self.width, self.height) if size is None else (int(size[0]), int(size[1])))


@dataclass(frozen=True)
class TsaiGround:
    """Image points of a video of ``size`` px to ground-plane metres through a :class:`TsaiCamera`."""

    camera: TsaiCamera
    size: tuple[int, int]

    def image_to_stage(self, pixels: np.ndarray) -> np.ndarray:
        """Ground points (..., 2) m of video pixels (..., 2)."""
        scale = np.array([self.camera.width / self.size[0], self.camera.height / self.size[1]])
        return self.camera.image_to_ground(np.asarray(pixels, dtype=float) * scale)
