"""Stage camera tracking: floor calibration, dancer detection and tracking, planned-versus-tracked comparison.

Image points in pixels, stage points in metres (the stage convention of :mod:`rehearse.stage`),
times in seconds.  :class:`FloorCalibration` maps image to stage (``FloorCalibration.load("calib.toml")``
or :func:`fit_homography`); :class:`MarkerDetector` / :class:`BlobDetector` find dancers in frames;
:class:`Tracker` follows them; :func:`read_tracked_csv`, :func:`compare_with_timeline` and
:func:`build_report` compare a rehearsal with the plan.  Every name here loads on first use
(OpenCV is imported only then).
"""

from __future__ import annotations

from .._lazy import lazy_exports

_EXPORTS = {
    **dict.fromkeys(("FloorCalibration", "CalibrationError", "fit_homography"), ".calibration"),
    **dict.fromkeys(("FloorMarkers", "load_markers"), ".survey"),
    **dict.fromkeys(("Detections", "MarkerDetector", "BlobDetector"), ".detection"),
    **dict.fromkeys(("Tracker", "TrackPoint"), ".tracking"),
    **dict.fromkeys(("Track", "CompareError", "read_tracked_csv", "compare_with_timeline"), ".compare"),
    **dict.fromkeys(("build_report",), ".report"),
    **dict.fromkeys(("LiveComparer",), ".live"),
    **dict.fromkeys(("render_show",), ".synthetic"),
}

TYPE_CHECKING = False  # type checkers read it as True; importing typing would cost ~6 ms
if TYPE_CHECKING:
    from .calibration import CalibrationError, FloorCalibration, fit_homography
    from .compare import CompareError, Track, compare_with_timeline, read_tracked_csv
    from .detection import BlobDetector, Detections, MarkerDetector
    from .live import LiveComparer
    from .report import build_report
    from .survey import FloorMarkers, load_markers
    from .synthetic import render_show
    from .tracking import Tracker, TrackPoint

__all__ = [
    "FloorCalibration", "CalibrationError", "fit_homography", "FloorMarkers", "load_markers", "Detections",
    "MarkerDetector", "BlobDetector", "Tracker", "TrackPoint", "Track", "CompareError", "read_tracked_csv",
    "compare_with_timeline", "build_report", "LiveComparer", "render_show",
]

__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)
