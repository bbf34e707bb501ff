"""rehearse/record/take_log.py: round trip, torn records, and real kill -9 of a writing process."""

from __future__ import annotations

import math
import os
import random
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from rehearse.record.take_log import TakeLogError, TakeLogWriter, read_take_log, record_size
from tests.conftest import REPO
from tests.record.test_record_command import _cpu_wait_s, _waited_between

HEADER = {"take": "t1", "frame_time": 1 / 240, "values": 5, "tempo_map": {"bpm": 120}}


def test_round_trip_and_many(tmp_path: Path) -> None:
    p = tmp_path / "a.take"
    with TakeLogWriter(p, HEADER) as w:
        w.append(0, 10.0, math.nan, [1, 2, 3, 4, 5])
        idx = np.arange(1, 6)
        w.append_many(idx, 10.0 + idx / 240, 9.0 + idx / 240, np.arange(25).reshape(5, 5))
    log = read_take_log(p)
    assert log.header == HEADER and not log.torn
    assert log.index.tolist() == [0, 1, 2, 3, 4, 5]
    assert math.isnan(log.source_time[0]) and log.source_time[1] == pytest.approx(9 + 1 / 240)
    np.testing.assert_array_equal(log.values[1:], np.arange(25).reshape(5, 5))


def test_torn_and_corrupt_last_records_are_dropped(tmp_path: Path) -> None:
    p = tmp_path / "b.take"
    with TakeLogWriter(p, HEADER) as w:
        for i in range(10):
            w.append(i, float(i), float(i), np.full(5, i))
    size = record_size(5)
    full = p.read_bytes()
    p.write_bytes(full[:-size // 2])  # half a record: a crash mid-write
    log = read_take_log(p)
    assert log.torn and log.index.tolist() == list(range(9))
    bad = bytearray(full)
    bad[-size - 10] ^= 0xFF  # a flipped byte in record 8: records 8 and 9 are not trusted
    p.write_bytes(bytes(bad))
    assert read_take_log(p).index.tolist() == list(range(8))


def test_bad_files_give_one_line_errors(tmp_path: Path) -> None:
    p = tmp_path / "c.take"
    p.write_bytes(b"not a take log at all")
    with pytest.raises(TakeLogError, match="not a take log"):
        read_take_log(p)
    p.write_bytes(b"RHTAKE01" + (5).to_bytes(4, "little") + b"{oops")
    with pytest.raises(TakeLogError, match="header is damaged"):
        read_take_log(p)


CHILD = """
import sys, time
import numpy as np
from rehearse.record.take_log import TakeLogWriter
w = TakeLogWriter(sys.argv[1], {"take": "k", "frame_time": 1 / 240, "values": 3})
print("ready", flush=True)
t0 = time.time()
i = 0
while True:  # a frame every 1/240 s, as a mocap stream would deliver them
    now = time.time()
    w.append(i, now, t0 + i / 240, np.array([i, 2 * i, -i], np.float32))
    i += 1
    time.sleep(max(0.0, t0 + i / 240 - time.time()))
"""


def test_kill_9_at_random_moments_loses_at_most_100_ms(tmp_path: Path) -> None:
    rng = random.Random(6)
    env = dict(os.environ, PYTHONPATH=str(REPO))
    for batch in range(4):  # 20 kills, 5 writers at a time so the test stays short
        procs = []
        for k in range(5):
            p = tmp_path / f"kill{batch}_{k}.take"
            proc = subprocess.Popen([sys.executable, "-c", CHILD, str(p)], stdout=subprocess.PIPE, env=env, text=True)
            procs.append((p, proc))
        for _p, proc in procs:
            assert proc.stdout.readline().strip() == "ready"
        t_ready = time.time()
        kills = []
        waited: dict[int, list[tuple[float, float]]] = {proc.pid: [] for _p, proc in procs}
        for i, (_p, proc) in enumerate(procs):
            until = time.time() + rng.uniform(0.02, 0.25)
            while True:  # meanwhile: how long the kernel kept each writer still running waiting for a CPU
                for _q, alive in procs[i:]:
                    waited[alive.pid].append((time.time(), _cpu_wait_s(alive.pid)))
                if time.time() >= until:
                    break
                time.sleep(0.005)
            t_kill = time.time()
            os.kill(proc.pid, signal.SIGKILL)
            kills.append(t_kill)
        for (p, proc), t_kill in zip(procs, kills):
            proc.wait(5)
            proc.stdout.close()
            log = read_take_log(p)  # always opens
            n = len(log.index)
            assert log.index.tolist() == list(range(n))
            np.testing.assert_array_equal(log.values, np.stack([np.arange(n), 2 * np.arange(n), -np.arange(n)], 1))
            last = log.receive_time[-1] if n else t_ready
            # the promise is about frames the writer had: time it spent waiting for a CPU it had none to write
            starved = _waited_between(waited[proc.pid], last, t_kill)
            assert t_kill - last - starved <= 0.100, (f"{p.name}: lost {t_kill - last:.3f} s of frames, "
                                                      f"{starved:.3f} s of it waiting for a CPU")


def test_a_slow_disk_does_not_hold_up_the_frames(tmp_path: Path, monkeypatch) -> None:
    """An fsync that takes long (a busy disk: hundreds of ms) runs beside the recording: frames keep being
    written, so a kill -9 during it loses nothing written; close waits until the disk has everything."""
    import threading

    p = tmp_path / "slow.take"
    w = TakeLogWriter(p, HEADER, flush_interval=0.0)  # write at every append
    disk = threading.Event()
    entered = threading.Event()
    real_fsync = os.fsync

    def slow_fsync(fd: int) -> None:
        entered.set()
        disk.wait(30)  # the disk answers only when the test says so
        real_fsync(fd)

    monkeypatch.setattr(os, "fsync", slow_fsync)
    try:
        w.append(0, 1.0, math.nan, [0, 0, 0, 0, 0])
        assert entered.wait(10)  # the first write's fsync is under way, and does not return
        for k in range(1, 50):  # meanwhile the frames are written, one write each, without waiting for it
            w.append(k, 1.0 + k / 240, math.nan, [k, k, k, k, k])
        assert read_take_log(p).index.tolist() == list(range(50))  # in the file: a kill -9 now loses none
        assert w.synced_bytes < p.stat().st_size  # ... but not yet on the disk
        assert not w.sync(timeout=0)
    finally:
        disk.set()
    w.close()
    assert w.synced_bytes == p.stat().st_size  # close waited for the disk
