"""The crash-safe, append-only take log: what a recording writes while the dancer dances.

A dancer's take must survive a crash or a power cut, so frames go to disk as
they arrive, not at the end.  The file is::

    magic  b"RHTAKE01"
    u32    header length H (little-endian)
    H      header: UTF-8 JSON (take name, frame time in s, tempo map JSON,
           skeleton / channel layout, values per record ...), written and
           fsynced before the first frame
    then fixed-size records, each
        u32 record magic 0x52454346 ("FCER" little-endian), u32 frame index,
        f64 receive time (s), f64 source time (s, NaN if unknown),
        N x f32 values, u32 CRC-32 of everything before it in the record

The writer buffers records in memory and writes them to the file at least every
``flush_interval`` seconds (default 0.05 s, so a crash of the program loses at
most that much; the brief is 100 ms).  Each write is then fsynced by a thread of
its own: an fsync waits for the disk, which on a busy machine takes hundreds of
milliseconds, and the loop that receives the frames must not wait with it (what
is written survives a ``kill -9`` before it is fsynced; a power cut loses at most
what the disk has not yet synced).  :func:`read_take_log` returns every complete
record: a record cut short by the crash, or one whose CRC does not match (a
torn write), ends the log there, so recovery never returns garbage frames.
"""

from __future__ import annotations

import fcntl
import json
import os
import struct
import threading
import time
import zlib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import RehearseError

MAGIC = b"RHTAKE01"
RECORD_MAGIC = 0x52454346
_HEAD = struct.Struct("<IIdd")  # record magic, frame index, receive time, source time
MAX_VALUES = 7 * 4096  # float32 values a record: 4,096 joints of 7 (far beyond any rig); more is a damaged header


class TakeLogError(RehearseError):
    """A take log that cannot be opened (not a take log, or its header is damaged)."""


def record_size(values: int) -> int:
    """Bytes of one record holding ``values`` float32 values."""
    return _HEAD.size + 4 * values + 4


class TakeLogWriter:
    """Appends frames to a new take log; ``header`` must hold ``"values"`` (float32 values per record).

    Call :meth:`append` per frame and :meth:`tick` whenever idle (it writes what
    has waited ``flush_interval`` seconds even when no frame arrives); :meth:`close`
    writes the rest.  Writes go straight to the file descriptor (no Python
    buffer), so a ``kill -9`` loses only what is still in :attr:`pending`; the
    fsync after each write runs in a background thread (:attr:`synced_bytes` says
    how far it got), so a slow disk never holds up :meth:`append`.
    """

    def __init__(self, path: str | Path, header: dict, flush_interval: float = 0.05) -> None:
        self.path = Path(path)
        self.values = int(header["values"])
        if self.values < 0:
            raise TakeLogError(f"{self.path}: a record needs a non-negative number of values")
        self.flush_interval = flush_interval
        self._rec = struct.Struct(f"<IIdd{self.values}f")
        self._pending = bytearray()
        self.frames = 0
        blob = json.dumps(header, separators=(",", ":")).encode()
        self._fd = os.open(self.path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o644)
        os.write(self._fd, MAGIC + struct.pack("<I", len(blob)) + blob)
        os.fsync(self._fd)
        self._fsync_dir()  # the file's directory entry must survive a power cut too
        self._last_flush = time.monotonic()
        self._written = self.synced_bytes = len(MAGIC) + 4 + len(blob)  # bytes in the file / on the disk
        self._sync_wanted = threading.Condition()
        self._closing = False
        self._sync_error: OSError | None = None
        self._syncer = threading.Thread(target=self._sync_loop, name=f"fsync {self.path.name}", daemon=True)
        self._syncer.start()

    def _sync_loop(self) -> None:
        """fsync whatever has been written since the last fsync, whenever :meth:`flush` wrote something."""
        while True:
            with self._sync_wanted:
                while self.synced_bytes == self._written and not self._closing:
                    self._sync_wanted.wait()
                if self.synced_bytes == self._written:
                    return
                target = self._written
            try:
                os.fsync(self._fd)
            except OSError as exc:  # reported by the next flush or close, in the recording's thread
                self._sync_error = exc
                return
            with self._sync_wanted:
                self.synced_bytes = target
                self._sync_wanted.notify_all()

    def _fsync_dir(self) -> None:
        try:
            fd = os.open(self.path.parent, os.O_RDONLY)
        except OSError:
            return
        try:
            os.fsync(fd)
        finally:
            os.close(fd)

    @property
    def pending(self) -> int:
        """Records buffered in memory, not yet on disk."""
        return len(self._pending) // self._rec.size if self._rec.size else 0

    def append(self, index: int, receive_time: float, source_time: float, values: np.ndarray | list) -> None:
        """Add one frame (``values``: ``header["values"]`` numbers, stored as float32)."""
        body = self._rec.pack(RECORD_MAGIC, index & 0xFFFFFFFF, receive_time, source_time, *np.asarray(values).ravel())
        self._pending += body + struct.pack("<I", zlib.crc32(body))
        self.frames += 1
        self.tick()

    def append_many(self, index: np.ndarray, receive_time: np.ndarray, source_time: np.ndarray,
                    values: np.ndarray) -> None:
        """Add frames in one go (vectorised: a numpy structured array instead of one pack per frame)."""
        n = len(index)
        dt = np.dtype([("m", "<u4"), ("i", "<u4"), ("r", "<f8"), ("s", "<f8"), ("v", "<f4", (self.values,)),
                       ("c", "<u4")])
        recs = np.zeros(n, dt)
        recs["m"], recs["i"], recs["r"], recs["s"] = RECORD_MAGIC, index, receive_time, source_time
        recs["v"] = np.asarray(values, np.float32).reshape(n, self.values)
        raw = recs.view(np.uint8).reshape(n, dt.itemsize)
        recs["c"] = [zlib.crc32(row[:-4].tobytes()) for row in raw]
        self._pending += recs.tobytes()
        self.frames += n
        self.tick()

    def tick(self) -> None:
        """Write (and have fsynced) what is buffered if the oldest buffered frame has waited ``flush_interval`` s."""
        if time.monotonic() - self._last_flush >= self.flush_interval:
            self.flush()

    def flush(self) -> None:
        """Write everything buffered now; the background thread fsyncs it (:meth:`sync` waits for that)."""
        if self._sync_error is not None:
            raise TakeLogError(f"{self.path}: cannot sync the take log to disk: {self._sync_error.strerror}")
        data, self._pending = self._pending, bytearray()
        view = memoryview(data)
        while view:
            n = os.write(self._fd, view)
            view = view[n:]
        self._last_flush = time.monotonic()
        if data:
            with self._sync_wanted:
                self._written += len(data)
                self._sync_wanted.notify_all()

    def sync(self, timeout: float | None = None) -> bool:
        """Write what is buffered and wait (up to ``timeout`` s) until it is on the disk; whether it is."""
        self.flush()
        with self._sync_wanted:
            return self._sync_wanted.wait_for(lambda: self.synced_bytes == self._written or
                                              self._sync_error is not None, timeout) and self._sync_error is None

    def close(self) -> None:
        """Write the rest, wait for it to be on the disk and close the file."""
        if self._fd >= 0:
            try:
                self.flush()
            finally:
                with self._sync_wanted:
                    self._closing = True
                    self._sync_wanted.notify_all()
                self._syncer.join()
                os.close(self._fd)
                self._fd = -1
            if self._sync_error is not None:
                raise TakeLogError(f"{self.path}: cannot sync the take log to disk: {self._sync_error.strerror}")

    def __enter__(self) -> TakeLogWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


@dataclass
class TakeLog:
    """A take log read back: ``header`` as written; per frame ``index``, ``receive_time``, ``source_time``
    (seconds) and ``values`` (frames x header["values"], float32).  ``torn`` says whether a cut-short or
    damaged last record was dropped (the take was interrupted)."""

    header: dict
    index: np.ndarray
    receive_time: np.ndarray
    source_time: np.ndarray
    values: np.ndarray
    torn: bool
    path: Path


def read_take_log(path: str | Path) -> TakeLog:
    """Every complete record of a take log, even one cut off by a crash; TakeLogError if the header is bad."""
    path = Path(path)
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise TakeLogError(f"{path}: cannot read take log: {exc.strerror}") from None
    if data[:8] != MAGIC or len(data) < 12:
        raise TakeLogError(f"{path}: not a take log (bad magic)")
    (hlen,) = struct.unpack_from("<I", data, 8)
    if hlen > len(data) - 12:
        raise TakeLogError(f"{path}: the take log's header is damaged (it says {hlen} bytes; the file is shorter)")
    try:
        header = json.loads(data[12:12 + hlen])
        nvals = int(header["values"])
    except (ValueError, KeyError, TypeError, RecursionError, OverflowError):  # OverflowError: "values": Infinity
        raise TakeLogError(f"{path}: the take log's header is damaged") from None
    if not isinstance(header, dict):
        raise TakeLogError(f"{path}: the take log's header is damaged (not a JSON object)")
    if not 1 <= nvals <= MAX_VALUES:
        # a record of <= 0 bytes divides by zero; 10^12 values a record would ask for terabytes
        raise TakeLogError(f"{path}: the take log's header is impossible ({nvals} values a frame; "
                           f"a take log holds 1 to {MAX_VALUES})")
    body = memoryview(data)[12 + hlen:]
    size = record_size(nvals)
    whole = len(body) // size
    dt = np.dtype([("m", "<u4"), ("i", "<u4"), ("r", "<f8"), ("s", "<f8"), ("v", "<f4", (nvals,)), ("c", "<u4")])
    recs = np.frombuffer(body[:whole * size], dt)
    raw = np.frombuffer(body[:whole * size], np.uint8).reshape(whole, size)
    good = recs["m"] == RECORD_MAGIC
    # a CRC per record: a torn or half-written record (and everything after it) is not trusted
    crc_ok = np.fromiter((zlib.crc32(row[:-4].tobytes()) for row in raw), np.uint32, whole) == recs["c"]
    ok = good & crc_ok
    n = whole if ok.all() else int(np.argmin(ok))
    torn = n < whole or len(body) % size != 0
    recs = recs[:n]
    return TakeLog(header, recs["i"].astype(np.int64), recs["r"].copy(), recs["s"].copy(), recs["v"].copy(),
                   torn, path)


def hold(path: str | Path) -> int:
    """An exclusive lock on a take log (a file descriptor; close it to release); BlockingIOError if held."""
    fd = os.open(path, os.O_RDONLY)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        os.close(fd)
        raise BlockingIOError(f"{path} is being recorded") from None
    return fd
