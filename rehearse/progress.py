"""Progress of long work on stderr: a live bar on a terminal, nothing (or plain lines) in a log file.

  from rehearse.progress import progress, iterate

  with progress("storyboard", total=len(pages), unit="page") as bar:
      for page in pages:
          draw(page)
          bar.advance()

  for frame in iterate(frames, "preview", total=n, unit="frame"):
      ...

  render(show, plan, out, progress=bar.callback)     # a core function's (done, total) hook

The bar (tqdm) is drawn only when stderr is a terminal and the command is not ``-q``;
otherwise the same calls cost nothing and write nothing, so no ``\\r`` counters end up
in a log file.  ``plain_every_s`` asks for a plain line now and then instead, for work
whose log should still show that it is alive (a long tracking run).
"""

from __future__ import annotations

import logging
import os
import sys
import time
from collections.abc import Iterable, Iterator, Sized
from contextlib import contextmanager
from typing import TypeVar

from tqdm import tqdm

from . import console

T = TypeVar("T")
log = logging.getLogger(__name__)


def on_terminal() -> bool:
    """Whether a live bar is wanted now: stderr is a terminal and the command is not quiet."""
    try:
        tty = sys.stderr.isatty()
    except (AttributeError, ValueError):  # a closed or replaced stream
        tty = False
    return tty and not console.quiet()


def _columns() -> int:
    """Columns of the terminal stderr is on (0 when it does not say)."""
    try:
        return os.get_terminal_size(sys.stderr.fileno()).columns
    except (OSError, ValueError, AttributeError):
        return 0


class Progress:
    """How far one piece of work is; shown as a bar, as plain lines, or not at all (see :func:`progress`)."""

    def __init__(self, what: str, total: int | None = None, unit: str = "", plain_every_s: float | None = None) -> None:
        self.what, self.total, self.unit = what, total, unit
        self.done = 0
        self.note = ""
        self._bar = None
        self._plain_every_s = plain_every_s
        self._last_plain = time.monotonic()
        if on_terminal():
            # a terminal that reports no size (a bare pty) would get no bar at all: assume 80 columns there
            sized = _columns() > 0
            self._bar = tqdm(total=total, desc=what, unit=f" {unit}" if unit else "it", file=sys.stderr,
                             leave=False, dynamic_ncols=sized, ncols=None if sized else 80,
                             nrows=None if sized else 24, mininterval=0.2)
        elif plain_every_s is not None and console.quiet():
            self._plain_every_s = None

    def advance(self, n: int = 1) -> None:
        """``n`` more units done."""
        self.update(self.done + n)

    def update(self, done: int, total: int | None = None, note: str | None = None) -> None:
        """``done`` units done so far (of ``total``, when it is known only now); ``note`` is shown beside."""
        if total is not None and total > 0 and total != self.total:
            self.total = total
            if self._bar is not None:
                self._bar.total = total
        if note is not None:
            self.note = note
        step = done - self.done
        self.done = done
        if self._bar is not None:
            if note is not None:
                self._bar.set_postfix_str(note, refresh=False)
            self._bar.update(step)
        elif self._plain_every_s is not None and time.monotonic() - self._last_plain >= self._plain_every_s:
            self._plain_line()

    def callback(self, done: int, total: int | None = None) -> None:
        """The ``(done, total)`` hook core functions take (``progress=bar.callback``)."""
        self.update(done, total)

    def _plain_line(self) -> None:
        self._last_plain = time.monotonic()
        of = f"/{self.total}" if self.total else ""
        unit = f"{self.unit} " if self.unit else ""
        note = f", {self.note}" if self.note else ""
        log.info(f"{self.what}: {unit}{self.done}{of}{note}")  # "track: frame 300/1800, 2 dropped"

    def close(self) -> None:
        """Take the bar off the terminal (or write the last plain line)."""
        if self._bar is not None:
            self._bar.close()
            self._bar = None
        elif self._plain_every_s is not None:
            self._plain_line()
            self._plain_every_s = None


@contextmanager
def progress(what: str, total: int | None = None, unit: str = "", *,
             plain_every_s: float | None = None) -> Iterator[Progress]:
    """A :class:`Progress` for the work inside the ``with``; the bar goes when it ends (or fails).

    ``what`` names the work ("storyboard"); ``total`` counts ``unit``s (None: unknown, a
    counter and a rate are shown).  Not on a terminal nothing is written, unless
    ``plain_every_s`` asks for a plain line at most that often and one at the end.
    """
    bar = Progress(what, total, unit, plain_every_s)
    try:
        yield bar
    finally:
        bar.close()


def iterate(items: Iterable[T], what: str, total: int | None = None, unit: str = "") -> Iterator[T]:
    """``items`` one by one, advancing a :func:`progress` bar for each (``total`` defaults to ``len(items)``)."""
    if total is None and isinstance(items, Sized):
        total = len(items)
    with progress(what, total, unit) as bar:
        for item in items:
            yield item
            bar.advance()

