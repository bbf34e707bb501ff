"""The terminal side of every command: log messages on stderr at the level ``-v`` / ``-q`` ask for.

Every module logs through ``logging.getLogger(__name__)`` (a child of the ``rehearse``
logger); the command line turns that into lines on stderr for the length of one command:

  default   info, warnings and errors        ("wrote show.json", "rehearse bvh: warning: ...")
  -v        and debug lines                  ("rehearse plan: debug: evaluated in 0.41 s")
  -q        warnings and errors only         (no info, no progress bars)
  -qq       errors only

What a command *reports* (tables, JSON) goes to stdout and is never silenced.  Outside
the command line (a notebook, the interface) nothing is installed: messages reach the
caller's own logging configuration as any library's do.
"""

from __future__ import annotations

import argparse
import logging
import sys
from collections.abc import Iterator
from contextlib import contextmanager

LOGGER = "rehearse"
log = logging.getLogger(LOGGER)


class _StderrHandler(logging.StreamHandler):
    """Writes to whatever ``sys.stderr`` is when a message comes (redirected by a caller, captured by pytest)."""

    def __init__(self) -> None:
        super().__init__()

    @property
    def stream(self):
        return sys.stderr

    @stream.setter
    def stream(self, _value) -> None:  # StreamHandler.__init__ assigns it; the property always follows sys.stderr
        pass


class _LineFormatter(logging.Formatter):
    """Info as the plain line; debug, warnings and errors as ``rehearse COMMAND: LEVEL: message`` (one line)."""

    def __init__(self, command: str) -> None:
        super().__init__()
        self.command = command

    def format(self, record: logging.LogRecord) -> str:
        msg = record.getMessage()
        if record.levelno == logging.INFO:
            return msg
        level = {logging.DEBUG: "debug", logging.WARNING: "warning"}.get(record.levelno, "error")
        where = f"rehearse {self.command}: " if self.command else ""
        return f"{where}{level}: {msg}"


# the session in force: (handler, command) while a command runs, else None
_session: tuple[logging.Handler, str] | None = None


def level_for(verbose: int, quiet: int) -> int:
    """The logging level of ``verbose`` ``-v`` and ``quiet`` ``-q`` flags (they cancel out one for one)."""
    n = verbose - quiet
    if n >= 1:
        return logging.DEBUG
    return {0: logging.INFO, -1: logging.WARNING}.get(n, logging.ERROR)


@contextmanager
def logging_session(command: str, verbose: int = 0, quiet: int = 0) -> Iterator[None]:
    """Log ``rehearse.*`` messages to stderr while one command runs, at the level the flags give.

    ``command`` ("timeline", "bvh info") names warnings and errors.  A command run from
    inside another (the demo calls `library import`) without flags of its own keeps the
    outer command's level; with flags it uses its own until it returns.
    """
    global _session
    outer = _session
    previous_level = log.level
    if outer is None:
        handler: logging.Handler = _StderrHandler()
        handler.setFormatter(_LineFormatter(command))
        log.addHandler(handler)
        log.setLevel(level_for(verbose, quiet))
    else:
        handler = outer[0]
        if verbose or quiet:
            log.setLevel(level_for(verbose, quiet))
    formatter = handler.formatter
    previous_command = formatter.command if isinstance(formatter, _LineFormatter) else ""
    if isinstance(formatter, _LineFormatter):
        formatter.command = command
    _session = (handler, command)
    try:
        yield
    finally:
        _session = outer
        log.setLevel(previous_level)
        if isinstance(formatter, _LineFormatter):
            formatter.command = previous_command
        if outer is None:
            log.removeHandler(handler)


def quiet() -> bool:
    """True when info messages (and so progress bars) are not wanted: ``-q`` or a quieter level."""
    return not log.isEnabledFor(logging.INFO)


def add_verbosity_arguments(parser: argparse.ArgumentParser, inherited: bool = False) -> None:
    """``-v/--verbose`` and ``-q/--quiet`` (both repeatable) on ``parser``.

    ``inherited``: a sub-parser (`bvh info`) below one that has them already; it leaves
    the counts alone unless the flags are given after the sub-command's name.
    """
    default = argparse.SUPPRESS if inherited else 0
    parser.add_argument("-v", "--verbose", action="count", default=default,
                        help="more detail on stderr (-v: debug lines)")
    parser.add_argument("-q", "--quiet", action="count", default=default,
                        help="less on stderr: -q only warnings and errors, no progress; -qq only errors")
