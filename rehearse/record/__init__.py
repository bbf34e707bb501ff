"""Beat-aligned, crash-safe recording of takes: the take log, the recorder, the simulated studio's glue.

The names most callers need (this package imports nothing itself, so a process
that only writes a take log starts fast)::

    from rehearse.record.take_log import TakeLogWriter, read_take_log
    from rehearse.record.recorder import Recorder, import_into_library, recover_take, take_from_log
    from rehearse.record.retarget import rotations_from_positions       # positions-only streams -> BVH
    from rehearse.record.metronome import Click, click_events, clock_source, wait_for_clock
    from rehearse.record.calibration import load_latency, measure_offset, event_signal
    from rehearse.record.recovery import recover_pending                 # called by StepLibrary.open
    from rehearse.record.studio import clip_stream, demo_take            # the simulated studio
"""
