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

The writer buffers records in memory and writes, flushes and fsyncs them at
least every ``flush_interval`` seconds (default 0.05 s, so a crash loses at most
that much; the brief is 100 ms).  :func:`read_take_log` returns every complete
record: a record cut short by the crash, or one whose CRC does not match (a
torn write), ends the log there, so recovery never returns garbage frames.
"""

from __future__ import annotations

import json
import os
import struct
import time
import zlib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import RehearseError

MAGIC = b"RHTAKE01"
RECORD_MAGIC = 0x52454346
_HEAD = struct.Struct("<IIdd")  # record magic, frame index, receive time, source time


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
    buffer), so a ``kill -9`` loses only what is still in :attr:`pending`.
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
        """Write, flush and fsync if the oldest buffered frame has waited ``flush_interval`` seconds."""
        if time.monotonic() - self._last_flush >= self.flush_interval:
            self.flush()

    def flush(self) -> None:
        """Write everything buffered and fsync it now."""
        data, self._pending = self._pending, bytearray()
        view = memoryview(data)
        while view:
            n = os.write(self._fd, view)
            view = view[n:]
        os.fsync(self._fd)
        self._last_flush = time.monotonic()

    def close(self) -> None:
        """Write the rest and close the file."""
        if self._fd >= 0:
            self.flush()
            os.close(self._fd)
            self._fd = -1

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
    try:
        header = json.loads(data[12:12 + hlen])
        nvals = int(header["values"])
    except (ValueError, KeyError, TypeError):
        raise TakeLogError(f"{path}: the take log's header is damaged") from None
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
