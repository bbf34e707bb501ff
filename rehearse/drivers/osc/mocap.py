"""Mocap joints over OSC in the rehearse scheme: frames, their counters and the frame-number window (pure).

Why our own decoder: python-osc's dispatcher tops out near 15,000 messages/s on
this machine, and 240 Hz x 60 joints as one message per joint is 14,400/s.  The
receive path (:class:`drivers.osc.receiver.MocapReceiver`) reads raw datagrams
from a plain non-blocking UDP socket, drains the socket in a loop per wake-up
(Python has no ``recvmmsg``) and parses with :mod:`rehearse.drivers.osc.codec`'s
precompiled :mod:`struct` formats.

The rehearse scheme (UDP, OSC 1.0)
----------------------------------
One frame is one OSC bundle whose timetag is the capture time of the frame
(NTP time, i.e. seconds since 1900 as 32.32 fixed point; the "immediately"
timetag ``1`` means "capture time unknown").  The bundle holds, in order::

    /rehearse/frame  ,i         frame index (int32, increasing by 1 per captured frame)
    /rehearse/j      ,sfffffff  joint name, then its local translation x y z
                                (in the parent's frame, stream units, e.g. cm) and
                                its local rotation as a unit quaternion w x y z

one ``/rehearse/j`` per joint.  The same messages sent loose (not bundled, e.g.
one datagram per joint from liblo's ``oscsend``) are accepted too: a
``/rehearse/frame`` message opens a frame and the joints that follow fill it;
the frame is complete when every configured joint has arrived or the next
``/rehearse/frame`` comes.  Loose frames have no source time.

Output: :class:`MocapFrame` (index, receive time and source time in seconds of
the Unix epoch, positions J x 3 and quaternions J x 4 as float32 numpy arrays
in the configured joint order, a mask of the joints present).  Counting, never
printing: frames dropped (gaps in the index), late or duplicate frames,
incomplete frames, junk datagrams (undecodable), unknown addresses and unknown
joint names are counters of :class:`MocapStats`.  Other senders' layouts are
presets (:mod:`rehearse.drivers.osc.presets`), assembled into the same frames.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from .codec import (
    BUNDLE_TAG,
    OscDecodeError,
    _pad,
    decode_packet,
    encode_bundle,
    encode_message,
    timetag_to_unix,
    unix_to_timetag,
)

FRAME_ADDRESS = "/rehearse/frame"
JOINT_ADDRESS = "/rehearse/j"

_JOINT_HEAD = _pad(JOINT_ADDRESS.encode()) + _pad(b",sfffffff")
_SEVEN_FLOATS = struct.Struct(">7f")


def joint_messages(names: Sequence[str], positions: np.ndarray, quats: np.ndarray) -> list[bytes]:
    """The ``/rehearse/j`` messages of one frame (positions J x 3, quaternions J x 4 as w x y z)."""
    vals = np.concatenate([np.asarray(positions, np.float64), np.asarray(quats, np.float64)], axis=1)
    return [_JOINT_HEAD + _pad(n.encode("utf-8")) + _SEVEN_FLOATS.pack(*v) for n, v in zip(names, vals.tolist())]


def encode_frame_bundle(index: int, names: Sequence[str], positions: np.ndarray, quats: np.ndarray,
                        capture_time: float = math.nan) -> bytes:
    """One frame in the rehearse scheme: a bundle timetagged with ``capture_time`` (Unix seconds; NaN = unknown)."""
    return encode_bundle(unix_to_timetag(capture_time),
                         [encode_message(FRAME_ADDRESS, [index], "i")] + joint_messages(names, positions, quats))



@dataclass
class MocapFrame:
    """One captured frame.  Times are seconds of the Unix epoch; ``source_time`` is NaN when the sender gave none.

    ``positions`` (J x 3, stream units) and ``quats`` (J x 4, w x y z) follow the
    receiver's joint order; ``present[j]`` says whether joint j arrived (absent
    joints hold NaN).
    """

    index: int
    receive_time: float
    source_time: float
    positions: np.ndarray
    quats: np.ndarray
    present: np.ndarray

    @property
    def complete(self) -> bool:
        """Every joint arrived."""
        return bool(self.present.all())


@dataclass
class MocapStats:
    """Counters of a receive path (never printed per packet)."""

    datagrams: int = 0
    messages: int = 0
    frames: int = 0
    dropped: int = 0  # frame indices skipped by the sender's count
    late: int = 0  # frames older than one already delivered (reordered or duplicate), discarded
    rejected: int = 0  # frames whose index lies far outside the window the wall clock allows (forged), discarded
    restarted: int = 0  # times the sender's count jumped and stayed there (a restart): numbered on from arrival
    incomplete: int = 0  # frames delivered with some joints missing
    junk: int = 0  # datagrams that are not OSC
    unknown_address: int = 0
    unknown_joint: int = 0
    bad_arguments: int = 0  # our addresses with the wrong type tags
    other_body: int = 0  # joints of a second body / user in the view (only the first is recorded)
    last_receive: float = field(default=math.nan)

    def line(self) -> str:
        """One short line for a progress display."""
        return (f"{self.frames} frames, {self.dropped} dropped, {self.incomplete} incomplete, "
                f"{self.junk + self.unknown_address + self.bad_arguments + self.unknown_joint} bad packets, "
                f"{self.rejected} rejected, {self.restarted} restarts")


BURST_FRAMES = 0.25  # frame times: frames arriving closer than this to the one before came in a burst (a stalled
# receiver reads the frames queued behind a late one within a millisecond or so; 0.5 took two frames of a
# stream jittering by 0.6 frame for a burst one time in a hundred)


class ArrivalCounter:
    """Frame numbers for a stream that sends none, from arrival times (s) and the nominal ``frame_time``.

    Network and scheduler delays are one-sided: ``origin`` follows the least
    delayed arrivals (the running minimum of ``t - k * frame_time``), and a
    frame is numbered by the last frame slot that began before it arrived
    (``floor``, not ``round``): a frame up to one frame time later than the
    least-delayed ones keeps its number, while a lost frame is still counted as
    long as the delay varies by less than a frame (once the least delay has been
    seen).  ``slack_frames`` widens that tolerance.

    A frame delayed by more than that (a scheduler hiccup on a busy machine)
    is numbered one too high (a jump), and the frames queued behind it come in
    a burst (within :data:`BURST_FRAMES` of a frame time of each other).  A
    burst frame arrives earlier than the slot its number (the last + 1) allows,
    which one-sided delays make impossible: the jump was a delay, not a drop.
    The counter then keeps its origin (the burst says nothing of the least
    delay) and counts the jump in :attr:`ahead` (numbers given above the
    arrival times, added to every later number, which must keep growing) and
    :attr:`delayed` (frames a jump took for dropped: a receiver takes them back
    off its dropped count).  Later frames are numbered on from the same origin,
    so a lost frame is still counted.  A frame earlier than its slot that is no
    burst moves the origin instead (the frames before it were all late).
    :func:`number_in_hindsight` renumbers a whole take so that the delayed
    frame gets its own number back.
    """

    def __init__(self, frame_time: float, slack_frames: float = 0.5) -> None:
        self.frame_time = frame_time
        self.slack = slack_frames
        self.origin = math.nan
        self.last: int | None = None
        self.ahead = 0  # frames numbered above what their arrival gives, since a delay was taken for a drop
        self.delayed = 0  # frames of jumps that a burst after them showed to be delays
        self._jump = 0  # frames of the last jump that the burst after it has not yet shown to be a delay
        self._last_t = math.nan  # arrival of the last frame (s)

    def number(self, t: float) -> tuple[int, int]:
        """(the number of the frame arriving at ``t``, how many frames of an earlier jump its arrival showed to be
        a delay): a receiver takes the second off its dropped count, to which it added the jump."""
        before = self.delayed
        k = self.next(t)
        return k, self.delayed - before

    def next(self, t: float) -> int:
        """The number of the frame arriving at ``t`` (0 for the first)."""
        if self.last is None:
            k = 0
        else:
            by_time = int(math.floor((t - self.origin) / self.frame_time - self.slack + 0.5)) + self.ahead
            k = max(self.last + 1, by_time)
            if not t - self._last_t < BURST_FRAMES * self.frame_time:
                self._jump = 0  # no burst (any more): what jumped before stays a drop
            if k > by_time:  # earlier than the slot of number last + 1 allows
                late = min(k - by_time, self._jump)  # in a burst after a jump: it was a delay (the rest: origin)
                self.delayed += late
                self.ahead += late
                self._jump -= late
            elif k > self.last + 1:
                self._jump = k - self.last - 1
        start = t - (k - self.ahead) * self.frame_time  # when this frame's slot began, if it arrived without delay
        if not self.origin <= start:  # the first frame (origin NaN), or the least delayed so far
            self.origin = start
        self.last = k
        self._last_t = t
        return k


PHASE_SLACK = 0.25  # frames: how much earlier than the least delay seen a frame may come and keep its slot


def number_in_hindsight(index: np.ndarray, arrival: np.ndarray, frame_time: float) -> np.ndarray:
    """Frame numbers for a whole take numbered by arrival (:class:`ArrivalCounter`), from every arrival time.

    ``index`` are the numbers given live (increasing, in arrival order), ``arrival`` their arrival times (s,
    finite, non-decreasing), ``frame_time`` the nominal frame time (s).  With one-sided delays a frame cannot
    arrive before its slot, so its number is at most the last slot begun at its arrival (measured from the
    least-delayed frames), and at most one less than the next frame's: numbering from the last frame back,
    the highest numbers both allow.  A frame delayed by more than a frame and followed by a burst gets its
    number back (the live count took it for a drop, and numbered every later frame one too high), a frame
    really lost leaves its gap, and frames up to 1 - :data:`PHASE_SLACK` of a frame late keep their slots
    (a frame later than that just before a loss takes the lost frame's number).  The phase is taken again from
    the new numbers until it settles (numbers only grow, so a few passes).  The first frame keeps its number.
    """
    k = np.asarray(index, np.int64).copy()
    t = np.asarray(arrival, np.float64)
    if len(k) < 2:
        return k
    for _ in range(4):
        origin = float(np.min(t - k * frame_time))  # the least-delayed frame's slot start
        # a frame may come up to PHASE_SLACK of a frame before that slot: the least delay is a minimum over
        # frames numbered alike, and a frame less delayed than all of them (say, just after a loss) is on time;
        # the last frame has none after it to say it was late, so only its own arrival bounds it
        bound = np.floor((t - origin) / frame_time + PHASE_SLACK).astype(np.int64)
        bound[-1] = np.floor((t[-1] - origin) / frame_time + 1e-9)  # 1e-9: the least-delayed frame's own slot
        # n_i = min(bound_i, n_{i+1} - 1) from the end: min over j >= i of (bound_j - (j - i))
        steps = np.arange(len(k))
        new = np.minimum.accumulate((bound - steps)[::-1])[::-1] + steps
        if np.array_equal(new, k):
            break
        k = new
    return k - k[0] + int(index[0])  # the take starts at the number it was given live


def _deliver(stats: MocapStats, out: list[MocapFrame], index: int, rcv: float, src: float, vals: np.ndarray,
             present: np.ndarray, complete: bool) -> None:
    if not complete:
        stats.incomplete += 1
    stats.frames += 1
    out.append(MocapFrame(index, rcv, src, vals[:, :3], vals[:, 3:], present))


WINDOW_AHEAD_S = 0.5  # a frame may be numbered this far (s of frames) beyond what the wall clock allows
WINDOW_BEHIND_S = 0.25  # a frame numbered up to this far behind the last one is late (reordered, duplicate)
WINDOW_MIN_FRAMES = 8  # both margins are at least this many frames, however slow the stream
RESTART_CONFIRM = 3  # frames that agree on a jumped count before it is believed (a sender restart)


class _InOrder:
    """What both assemblers share: frames are delivered in index order, skipped indices counted as dropped.

    The sender's frame index is never trusted on its own.  A frame is expected
    at most ``2 x`` the wall-clock time since the last delivered frame (in
    frame times of ``frame_time``, the stream's nominal rate: twice it, so a
    sender faster than configured still fits) plus :data:`WINDOW_AHEAD_S`
    beyond it; up to :data:`WINDOW_BEHIND_S` behind it is a late or duplicate
    frame.  A frame outside that window is held, not delivered: one forged
    packet (``/rehearse/frame 2147483647``) is then dropped and counted in
    ``stats.rejected`` as soon as the real stream goes on, instead of making
    every later real frame "late".  When :data:`RESTART_CONFIRM` frames in a
    row agree on the new count (a sender that restarted from 0, or jumped) the
    count is believed: ``stats.restarted`` is counted and the frames are
    numbered on from the last delivered one by their arrival times, so the
    take continues (the held frames are delivered too: none is lost).
    Delivered indices are therefore never negative and grow at most at twice
    the wall clock's rate, which bounds a take by its real length.
    """

    stats: MocapStats
    _last_index: int | None
    frame_time: float = 1 / 120  # s; FrameAssembler's streams carry their number, so this only sizes the window
    _offset = 0  # added to the sender's index: changes at a restart
    _last_rcv = math.nan  # receive time (s) of the last delivered frame
    _held: tuple = ()  # frames outside the window, waiting to be confirmed as a restart: (index, rcv, args)

    def _margin(self, frames_s: float, elapsed: float) -> float:
        return max(WINDOW_MIN_FRAMES, frames_s / self.frame_time) + 2.0 * max(0.0, elapsed) / self.frame_time

    def _admit(self, out: list[MocapFrame], index: int, rcv: float, src: float, vals: np.ndarray,
               present: np.ndarray, complete: bool) -> None:
        """Deliver frame ``index`` (the sender's number) if it fits the window; hold, reject or re-number it else."""
        last = self._last_index
        if last is None:
            self._offset = -index if index < 0 else 0  # a negative first count starts the take at 0
            self._accept(out, index + self._offset, rcv, src, vals, present, complete)
            return
        m = index + self._offset
        if last < m <= last + self._margin(WINDOW_AHEAD_S, rcv - self._last_rcv):
            if self._held:  # the stream went on where it was: what jumped away from it was forged
                self.stats.rejected += len(self._held)
                self._held = ()
            self._accept(out, m, rcv, src, vals, present, complete)
            return
        if last - max(WINDOW_MIN_FRAMES, WINDOW_BEHIND_S / self.frame_time) <= m <= last:
            self.stats.late += 1
            return
        held = self._held
        if held and 0 < index - held[-1][0] <= self._margin(WINDOW_AHEAD_S, rcv - held[-1][1]):
            held = held + ((index, rcv, (src, vals, present, complete)),)
        else:
            self.stats.rejected += len(held)
            held = ((index, rcv, (src, vals, present, complete)),)
        if len(held) < RESTART_CONFIRM:
            self._held = held
            return
        # a restart: the first held frame is numbered by its arrival after the last delivered one
        first, t0, _ = held[0]
        m0 = last + max(1, round((t0 - self._last_rcv) / self.frame_time))
        self._offset = m0 - first
        self._last_index = m0 - 1  # the time between is the sender's silence, not frames it dropped
        self._held = ()
        self.stats.restarted += 1
        for i, t, args in held:
            self._accept(out, i + self._offset, t, *args)

    def _accept(self, out: list[MocapFrame], m: int, rcv: float, src: float, vals: np.ndarray,
                present: np.ndarray, complete: bool) -> None:
        last = self._last_index
        if last is not None and m > last + 1:
            self.stats.dropped += m - last - 1
        self._last_index = m
        self._last_rcv = rcv
        _deliver(self.stats, out, m, rcv, src, vals, present, complete)

    def _release_held(self) -> None:
        """At the end of the stream: frames still held were never confirmed, so they are rejected."""
        self.stats.rejected += len(self._held)
        self._held = ()

    def _decode(self, data: bytes, receive_time: float) -> list | None:
        """The packet's messages, counted; None (and counted as junk) when it is not OSC."""
        st = self.stats
        st.datagrams += 1
        st.last_receive = receive_time
        try:
            return decode_packet(data)
        except OscDecodeError:
            st.junk += 1
            return None


class FrameAssembler(_InOrder):
    """Turns decoded messages into :class:`MocapFrame` objects and keeps the counters (pure; no I/O)."""

    def __init__(self, joints: Sequence[str], frame_time: float = 1 / 120) -> None:
        if not frame_time > 0:
            raise ValueError(f"frame time must be positive, got {frame_time}")
        self.frame_time = float(frame_time)  # s: the stream's nominal rate, which sizes the index window
        self.joints = tuple(joints)
        if len(set(self.joints)) != len(self.joints) or not self.joints:
            raise ValueError("joint names must be distinct and at least one")
        self._slot = {n: j for j, n in enumerate(self.joints)}
        self.stats = MocapStats()
        self._last_index: int | None = None
        self._cur: list | None = None  # [index, source_time, receive_time, values J x 7, present, count]

    def _open(self, index: int, source_time: float, receive_time: float) -> None:
        vals = np.full((len(self.joints), 7), np.nan, dtype=np.float32)
        self._cur = [index, source_time, receive_time, vals, np.zeros(len(self.joints), bool), 0]

    def _close(self, out: list[MocapFrame]) -> None:
        cur, self._cur = self._cur, None
        if cur is None:
            return
        index, src, rcv, vals, present, _count = cur
        self._admit(out, index, rcv, src, vals, present, bool(present.all()))

    def feed(self, data: bytes, receive_time: float, out: list[MocapFrame]) -> None:
        """Decode one datagram received at ``receive_time`` and append the frames it completes to ``out``."""
        st = self.stats
        msgs = self._decode(data, receive_time)
        if msgs is None:
            return
        bundled = data[:8] == BUNDLE_TAG
        for timetag, address, tags, args in msgs:
            st.messages += 1
            if address == JOINT_ADDRESS:
                if tags != "sfffffff":
                    st.bad_arguments += 1
                    continue
                cur = self._cur
                if cur is None:
                    st.bad_arguments += 1  # a joint with no frame to belong to
                    continue
                j = self._slot.get(args[0])
                if j is None:
                    st.unknown_joint += 1
                    continue
                cur[3][j] = args[1:]
                if not cur[4][j]:
                    cur[4][j] = True
                    cur[5] += 1
                    if cur[5] == len(self.joints) and not bundled:
                        self._close(out)
            elif address == FRAME_ADDRESS:
                if tags != "i":
                    st.bad_arguments += 1
                    continue
                self._close(out)
                self._open(args[0], timetag_to_unix(timetag), receive_time)
            else:
                st.unknown_address += 1
        if bundled:
            self._close(out)  # a bundle is a whole frame

    def flush(self, out: list[MocapFrame]) -> None:
        """Deliver a frame still being filled (end of stream); frames held outside the window are rejected."""
        self._close(out)
        self._release_held()


__all__ = ["FRAME_ADDRESS", "JOINT_ADDRESS", "ArrivalCounter", "FrameAssembler", "MocapFrame", "MocapStats",
           "encode_frame_bundle", "joint_messages", "number_in_hindsight"]
