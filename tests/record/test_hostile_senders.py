"""Takes recorded while someone else talks to the port (rehearse/record/recorder.py with
rehearse/drivers/osc_mocap.py): a forged frame number from liblo's oscsend, a sender that restarts its count,
and a flood of 1,100 TCP connections.  Every legitimate frame is kept, the counts are true, and the
library opens afterwards.  Real loopback sockets; waits are events and generous deadlines."""

from __future__ import annotations

import socket
import struct
import subprocess
import threading
import time

import numpy as np
import pytest

from rehearse.drivers.osc_mocap import MocapReceiver, encode_frame_bundle
from rehearse.library import StepLibrary
from rehearse.motion import read_bvh
from rehearse.music.timeline import TempoMap
from rehearse.record.recorder import Recorder, motion_to_joint_arrays
from rehearse.record.session import import_into_library
from rehearse.record.take_log import read_take_log
from tests.conftest import BUNDLED, require_program

CLIP = BUNDLED / "bvh" / "cmu_12_01_walk.bvh"
STEP = 4  # the 120 Hz clip sent at 30 Hz: light enough for a loaded machine
FRAMES = 90  # 3 s of frames, sent from half a second into the count-in
RESTART_AT = 60  # from this frame on the sender counts from 0 again (it was restarted)
FORGE_AT = 20  # after this frame oscsend sends /rehearse/frame 2147483647


@pytest.fixture(scope="module")
def clip():
    return read_bvh(CLIP)


class Sender(threading.Thread):
    """A mocap sender: frame k leaves at ``t0 + k * ft`` (at once when running late), numbered k, or
    ``k - RESTART_AT`` after its restart; ``hooks[k]()`` runs after frame k is sent."""

    def __init__(self, send, pos, q, names, ft: float, t0: float, hooks: dict) -> None:
        super().__init__(daemon=True)
        self.send, self.pos, self.q, self.names, self.ft, self.t0, self.hooks = send, pos, q, names, ft, t0, hooks
        self.error: BaseException | None = None
        self.done = threading.Event()

    def run(self) -> None:
        try:
            for k in range(FRAMES):
                time.sleep(max(0.0, self.t0 + k * self.ft - time.time()))
                number = k if k < RESTART_AT else k - RESTART_AT
                self.send(encode_frame_bundle(number, self.names, self.pos[k], self.q[k], time.time()))
                if k in self.hooks:
                    self.hooks[k]()
        except BaseException as exc:  # noqa: BLE001 -- reported by the test
            self.error = exc
        finally:
            self.done.set()


def _forge(url: str) -> None:
    oscsend = require_program("oscsend")
    # 28 bytes over UDP: one message, the frame number an int32 can hold at most
    subprocess.run([oscsend, url, "/rehearse/frame", "i", "2147483647"], check=True, timeout=60)


def _check_take(take, rec, clip, pos, lib_root) -> None:
    log = read_take_log(rec.log_path)
    st = rec.receiver.stats
    assert take.received == FRAMES and len(np.unique(log.index)) == FRAMES  # every real frame kept
    assert (st.rejected, st.restarted, st.dropped, st.late) == (1, 1, 0, 0)  # the counts are true
    assert any("1 frame(s) rejected" in w for w in take.warnings)
    assert any("restarted its frame count 1 time" in w for w in take.warnings)
    assert take.motion.frame_count < 2 * FRAMES  # the take is as long as it was, not 2^31 frames
    _, pos2, _ = motion_to_joint_arrays(take.motion)
    np.testing.assert_allclose(pos2[:RESTART_AT], pos[:RESTART_AT], atol=1e-3)  # the sender's own frames
    clips = import_into_library(take, lib_root)
    assert clips
    with StepLibrary.open(lib_root) as lib:
        assert {r[0] for r in lib.conn.execute("SELECT name FROM takes")} == {take.name}


@pytest.mark.peer
def test_forged_frame_and_sender_restart_over_udp(clip, tmp_path) -> None:
    names, pos, q = motion_to_joint_arrays(clip)
    pos, q = pos[::STEP], q[::STEP]
    ft = clip.frame_time * STEP
    tmap = TempoMap.constant(240, (4, 4), 4)  # 1 s measures: the take is 5 s with the count-in
    with MocapReceiver(names, frame_time=ft) as rx:
        rec = Recorder(rx, clip.skeleton, ft, tmap, log_path=tmp_path / "u.take", take="udp", count_in=1)
        out = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        t0 = time.time() + 0.2
        sender = Sender(lambda b: out.sendto(b, ("127.0.0.1", rx.port)), pos, q, names, ft, t0 + 0.5,
                        {FORGE_AT: lambda: _forge(f"osc.udp://127.0.0.1:{rx.port}")})
        sender.start()
        try:
            take = rec.run(t0)
        finally:
            assert sender.done.wait(120)
            out.close()
        assert sender.error is None
        rx.assembler.flush([])
        _check_take(take, rec, clip, pos, tmp_path / "lib")


@pytest.mark.peer
def test_forged_frame_restart_and_a_connection_flood_over_tcp(clip, tmp_path) -> None:
    names, pos, q = motion_to_joint_arrays(clip)
    pos, q = pos[::STEP], q[::STEP]
    ft = clip.frame_time * STEP
    tmap = TempoMap.constant(240, (4, 4), 4)
    flood: list[socket.socket] = []
    flood_done = threading.Event()
    refusals: list[str] = []

    def open_flood(port: int) -> None:
        try:
            for _ in range(1100):
                s = socket.socket()
                s.settimeout(60)
                s.connect(("127.0.0.1", port))
                flood.append(s)  # left open and idle
        finally:
            flood_done.set()

    with MocapReceiver(names, frame_time=ft, transport="tcp", max_connections=16, idle_timeout_s=600,
                       on_refused=refusals.append) as rx:
        rec = Recorder(rx, clip.skeleton, ft, tmap, log_path=tmp_path / "t.take", take="tcp", count_in=1)
        conn = socket.create_connection(("127.0.0.1", rx.port))  # OSC 1.0 framing: size, then packet
        t0 = time.time() + 0.2
        flooder = threading.Thread(target=open_flood, args=(rx.port,), daemon=True)
        hooks = {FORGE_AT: lambda: _forge(f"osc.tcp://127.0.0.1:{rx.port}"), FORGE_AT + 10: flooder.start}
        sender = Sender(lambda b: conn.sendall(struct.pack(">i", len(b)) + b), pos, q, names, ft, t0 + 0.5, hooks)
        sender.start()
        try:
            take = rec.run(t0)
            deadline = time.monotonic() + 120
            while not (flood_done.is_set() and rx.connections + rx.refused == 1102):  # sender, oscsend, flood
                assert time.monotonic() < deadline, (rx.connections, rx.refused)
                rx.poll(0.01)
        finally:
            assert sender.done.wait(120)
            conn.close()
            flood_done.wait(120)
            for s in flood:
                s.close()
        assert sender.error is None and len(flood) == 1100
        # oscsend's connection may have closed before the flood (a free slot then) or not: 16 or 17 accepted
        assert rx.connections in (16, 17) and rx.refused == 1102 - rx.connections and rx.open_connections <= 16
        rx.assembler.flush([])
        _check_take(take, rec, clip, pos, tmp_path / "lib")
    assert 1 <= len(refusals) < 60  # rate-limited: one line per host a second
