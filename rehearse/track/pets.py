"""Markerless tracking scored on real video: PETS 2009 S2.L1 View_001 (research use only; never bundled).

The ground truth is the View_001 box annotation (PETS2009-S2L1.xml, 768×576 px):
each box's bottom centre mapped to the ground plane through the Tsai calibration.
Our path (MOG2 foot points + Kalman/Hungarian :class:`~rehearse.track.tracking.Tracker`)
and the naive baseline (the same foot points + :class:`NearestNeighbourTracker`)
are scored with CLEAR MOT and IDF1 on the ground plane, a match being within 1 m.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from collections.abc import Iterable
from pathlib import Path

import numpy as np

from rehearse.drivers.camera import Camera

from ..files import read_text
from .calibration import CalibrationError, TsaiCamera
from .detection import BlobDetector
from .evaluation import MotAccumulator, NearestNeighbourTracker, ground_distances
from .tracking import Tracker

VIDEO = "vtest_pets2009_s2l1_view001_480x360.mp4"
GT = "gt/PETS2009-S2L1.xml"
TSAI = "gt/View_001_calibration_tsai.xml"


def read_pets_boxes(path: str | Path) -> dict[int, tuple[list[int], np.ndarray]]:
    """PETS 2009 / ViPER-style ground truth XML: frame number → (object ids, boxes (N, 4) x, y, w, h px).

    ``<frame number><objectlist><object id><box xc yc w h/>``; boxes are given by their centre.
    """
    text = read_text(path, 200_000_000, CalibrationError, "a PETS ground-truth file")
    try:
        root = ET.fromstring(text)
    except ET.ParseError as exc:
        raise CalibrationError(f"{path}: not XML: {exc}") from None
    out: dict[int, tuple[list[int], np.ndarray]] = {}
    for fr in root.iter("frame"):
        try:
            n = int(fr.attrib["number"])
            ids, boxes = [], []
            for ob in fr.iter("object"):
                b = ob.find("box")
                if b is None:
                    raise KeyError("box")
                w, h = float(b.attrib["w"]), float(b.attrib["h"])
                box = (float(b.attrib["xc"]) - w / 2, float(b.attrib["yc"]) - h / 2, w, h)
                if not all(np.isfinite(box)) or w < 0 or h < 0:
                    raise ValueError(f"box {box}")
                boxes.append(box)
                ids.append(int(ob.attrib["id"]))
        except (KeyError, ValueError) as exc:
            raise CalibrationError(f"{path}: frame {fr.attrib.get('number', '?')}: missing or bad {exc}") from None
        out[n] = (ids, np.array(boxes, dtype=float).reshape(-1, 4))
    if not out:
        raise CalibrationError(f"{path}: no <frame> elements")
    return out


def median_background(frames: Iterable[np.ndarray], count: int, samples: int = 60) -> np.ndarray:
    """The per-pixel median of ``samples`` of the ``count`` images ``frames`` yields, spread evenly over them:
    the empty scene when people keep moving.  Only the samples are kept, not the whole clip."""
    k = set(np.linspace(0, count - 1, min(samples, count)).round().astype(int).tolist())
    return np.median(np.stack([f for i, f in enumerate(frames) if i in k]), axis=0).astype(np.uint8)


def pets_tracker() -> Tracker:
    """Our tracker set for people seen from 20 m: foot points scatter ≈ 0.3 m, walkers turn slowly, and a
    split silhouette must persist 5 frames before it is a person."""
    return Tracker(accel=2.0, sigma=0.3, gate=9.0, gate_m=0.8, max_missed_s=0.5, min_hits=5)


def evaluate(data: Path, max_m: float = 1.0) -> dict[str, dict[str, float]]:
    """MOTA, MOTP (m), IDF1 ... of ``ours`` and ``baseline`` on PETS S2.L1 View_001 under ``data`` (shared/data/video)."""
    cam = TsaiCamera.from_xml(data / TSAI)
    gt = read_pets_boxes(data / GT)
    # two passes over the video, so only the background's samples are held (the whole clip is ≈ 400 MB)
    with Camera(str(data / VIDEO)) as c:
        background = median_background((f.image for f in c.frames()), c.frame_count)
    mapper = cam.floor_calibration((background.shape[1], background.shape[0]))
    det = BlobDetector(mapper, background=background, point="foot",
                       min_area_px=300, learning_rate=0.001, scale=1.0,  # people are ~20 px wide: full size
                       shadows=True, open_px=3)  # soft shadows reach below the feet: without, 0.5 m off
    ours, base = pets_tracker(), NearestNeighbourTracker(max_m=max_m)
    acc = {"ours": MotAccumulator(), "baseline": MotAccumulator()}
    frames = 0
    with Camera(str(data / VIDEO)) as c:
        for f in c.frames():
            frames += 1
            d = det.detect(f.image)
            ids, boxes = gt.get(f.index, ([], np.zeros((0, 4))))
            truth = cam.image_to_ground(np.c_[boxes[:, 0] + boxes[:, 2] / 2, boxes[:, 1] + boxes[:, 3]])
            pts = [p for p in ours.step(f.time_s, d) if p.confidence >= 0.99]  # coasting is not a sighting
            hyp = np.array([[p.x, p.y] for p in pts]).reshape(-1, 2)
            acc["ours"].update(ids, [p.id for p in pts], ground_distances(truth, hyp, max_m))
            acc["baseline"].update(ids, base.step(d.points), ground_distances(truth, d.points, max_m))
    return {k: a.summary() | {"frames": frames} for k, a in acc.items()}
