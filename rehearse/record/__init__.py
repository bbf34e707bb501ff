"""Beat-aligned, crash-safe recording of takes: the take log, the recorder, the simulated studio's glue.

The names most callers need load on first use (a process that only writes a take log
starts fast):

    from rehearse.record import TakeLogWriter, read_take_log                 # the crash-safe take log
    from rehearse.record import Recorder, import_into_library, recover_take, take_from_log
    from rehearse.record import rotations_from_positions                     # positions-only streams -> BVH
    from rehearse.record import Click, click_events, clock_source, wait_for_clock
    from rehearse.record import load_latency, measure_offset, event_signal   # latency calibration (seconds)
    from rehearse.record import open_or_create_library, recover_pending     # a library, crashed takes back in
    from rehearse.record import clip_stream, demo_take                       # the simulated studio
"""

from __future__ import annotations

from .._lazy import lazy_exports

_EXPORTS = {
    **dict.fromkeys(("TakeLog", "TakeLogWriter", "TakeLogError", "read_take_log"), ".take_log"),
    **dict.fromkeys((
        "Recorder", "RecordedTake", "RecordError", "recover_take", "take_from_log",
    ), ".recorder"),
    **dict.fromkeys(("import_into_library", "open_or_create_library", "record_video_take"), ".session"),
    **dict.fromkeys(("RetargetError", "rotations_from_positions"), ".retarget"),
    **dict.fromkeys(("Click", "click_events", "clock_source", "wait_for_clock"), ".metronome"),
    **dict.fromkeys((
        "Calibration", "CalibrationError", "load_latency", "measure_offset", "event_signal",
    ), ".calibration"),
    **dict.fromkeys(("recover_pending",), ".recovery"),
    **dict.fromkeys(("clip_stream", "demo_take"), ".studio"),
}

TYPE_CHECKING = False  # type checkers read it as True; importing typing would cost ~6 ms
if TYPE_CHECKING:
    from .calibration import Calibration, CalibrationError, event_signal, load_latency, measure_offset
    from .metronome import Click, click_events, clock_source, wait_for_clock
    from .recorder import RecordedTake, Recorder, RecordError, recover_take, take_from_log
    from .recovery import recover_pending
    from .retarget import RetargetError, rotations_from_positions
    from .session import import_into_library, open_or_create_library, record_video_take
    from .studio import clip_stream, demo_take
    from .take_log import TakeLog, TakeLogError, TakeLogWriter, read_take_log

__all__ = [
    "TakeLog", "TakeLogWriter", "TakeLogError", "read_take_log", "Recorder", "RecordedTake", "RecordError",
    "import_into_library", "recover_take", "take_from_log", "RetargetError", "rotations_from_positions", "Click",
    "click_events", "clock_source", "wait_for_clock", "Calibration", "CalibrationError", "load_latency",
    "measure_offset", "event_signal", "recover_pending", "clip_stream", "demo_take", "open_or_create_library",
    "record_video_take",
]

__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)
