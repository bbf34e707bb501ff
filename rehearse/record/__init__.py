"""Beat-aligned, crash-safe recording of takes: the take log, the recorder, the simulated studio's glue.

The names most callers need::

    from rehearse.record import Recorder, read_take_log, recover_take
"""
