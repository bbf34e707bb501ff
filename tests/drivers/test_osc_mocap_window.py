"""drivers/osc/mocap.py's frame-number window (pure, on FrameAssembler): a forged number is rejected, a restart
is numbered on by arrival time, and the counts say which is which."""

from __future__ import annotations

import numpy as np

from rehearse.drivers.osc.codec import encode_message
from rehearse.drivers.osc.mocap import FrameAssembler, encode_frame_bundle

JOINTS = ["Hips", "Spine", "Head"]
FT = 1 / 100  # s


def _feed(asm: FrameAssembler, numbers, t0: float = 1000.0, out: list | None = None) -> list:
    """Frames numbered ``numbers`` arriving one frame time apart from ``t0`` (numbers None: the next slot is silent)."""
    out = [] if out is None else out
    pos, q = np.zeros((3, 3)), np.tile([1.0, 0, 0, 0], (3, 1))
    for k, n in enumerate(numbers):
        if n is not None:
            asm.feed(encode_frame_bundle(n, JOINTS, pos + k, q), t0 + k * FT, out)
    return out


def test_one_forged_number_far_ahead_is_rejected_and_the_stream_goes_on() -> None:
    asm = FrameAssembler(JOINTS, FT)
    out = _feed(asm, [0, 1, 2, 2147483647, 3, 4, 5])
    assert [f.index for f in out] == [0, 1, 2, 3, 4, 5]
    s = asm.stats
    assert (s.rejected, s.restarted, s.dropped, s.late) == (1, 0, 0, 0)


def test_a_lone_frame_message_forged_between_bundles_is_rejected() -> None:
    """The 28-byte datagram: only ``/rehearse/frame 2147483647``, no joints."""
    asm = FrameAssembler(JOINTS, FT)
    out = _feed(asm, [0, 1, 2])
    asm.feed(encode_message("/rehearse/frame", [2147483647], "i"), 1000.025, out)
    _feed(asm, [None, None, None, 3, 4], out=out)
    assert [f.index for f in out] == [0, 1, 2, 3, 4] and asm.stats.rejected == 1


def test_a_forged_number_far_behind_is_rejected_not_taken_for_late() -> None:
    asm = FrameAssembler(JOINTS, FT)
    out = _feed(asm, list(range(100)) + [-5000, 100, 101])
    assert [f.index for f in out] == list(range(102))
    assert (asm.stats.rejected, asm.stats.late) == (1, 0)


def test_a_sender_restarting_from_zero_is_numbered_on_by_arrival() -> None:
    asm = FrameAssembler(JOINTS, FT)
    out = _feed(asm, list(range(100)) + [None] * 4 + list(range(50)))  # 4 slots silent while it restarted
    assert [f.index for f in out] == list(range(100)) + list(range(104, 154))  # none lost, the gap is time
    s = asm.stats
    assert (s.restarted, s.rejected, s.dropped, s.late) == (1, 0, 0, 0)


def test_a_jump_ahead_that_the_stream_keeps_is_a_restart_too() -> None:
    asm = FrameAssembler(JOINTS, FT)
    out = _feed(asm, list(range(50)) + list(range(90000, 90030)))
    assert [f.index for f in out] == list(range(80)) and asm.stats.restarted == 1


def test_late_and_duplicate_frames_are_still_late() -> None:
    asm = FrameAssembler(JOINTS, FT)
    out = _feed(asm, [0, 1, 2, 4, 3, 5, 5, 6])
    assert [f.index for f in out] == [0, 1, 2, 4, 5, 6]
    assert (asm.stats.late, asm.stats.dropped, asm.stats.rejected) == (2, 1, 0)


def test_a_silent_sender_may_come_back_numbered_by_the_time_it_was_away() -> None:
    """Ten seconds of silence, then the count the sender's clock reached: inside the window, kept."""
    asm = FrameAssembler(JOINTS, FT)
    out = _feed(asm, [0, 1, 2])
    _feed(asm, [1002, 1003], t0=1000.0 + 10.0 + 2 * FT, out=out)
    assert [f.index for f in out] == [0, 1, 2, 1002, 1003] and asm.stats.dropped == 999
    assert asm.stats.rejected == 0


def test_frames_held_when_the_stream_ends_are_counted_rejected() -> None:
    asm = FrameAssembler(JOINTS, FT)
    out = _feed(asm, [0, 1, 2, 777777])
    asm.flush(out)
    assert [f.index for f in out] == [0, 1, 2] and asm.stats.rejected == 1
