"""Beat-aligned, crash-safe recording of takes: the take log, the recorder, the simulated studio's glue.

The names most callers need (this package imports nothing itself, so a process
that only writes a take log starts fast)::

    from rehearse.record.take_log import TakeLogWriter, read_take_log
    from rehearse.record.recorder import Recorder, import_into_library, recover_take, take_from_log
"""
