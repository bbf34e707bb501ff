"""rehearse/progress.py: a bar on a terminal, nothing (or plain lines) elsewhere, nothing with -q."""

from __future__ import annotations

import os
import pty
import subprocess
import sys
import threading

from rehearse.console import logging_session
from rehearse.progress import iterate, progress
from tests.conftest import REPO

WORK = """
import sys
import time
from rehearse.console import logging_session
from rehearse.progress import progress
quiet = int(sys.argv[1])
with logging_session("x", quiet=quiet):
    with progress("drawing", total=4, unit="page", plain_every_s=float(sys.argv[2]) if len(sys.argv) > 2 else None) as bar:
        for _ in range(4):
            time.sleep(0.3)  # longer than the bar's 0.2 s between redraws
            bar.advance()
print("done", file=sys.stderr)
"""


def _on_a_terminal(*args: str) -> str:
    """stderr of the WORK script run with stderr on a pseudo-terminal."""
    master, slave = pty.openpty()
    env = dict(os.environ, PYTHONPATH=str(REPO))
    p = subprocess.Popen([sys.executable, "-c", WORK, *args], stderr=slave, stdout=subprocess.DEVNULL, env=env)
    os.close(slave)
    chunks: list[bytes] = []

    def drain() -> None:  # read as it comes, so the child never blocks on a full pty
        while True:
            try:
                data = os.read(master, 4096)
            except OSError:  # EIO: the child closed its end
                return
            if not data:
                return
            chunks.append(data)

    reader = threading.Thread(target=drain, daemon=True)
    reader.start()
    assert p.wait(60) == 0
    reader.join(10)
    os.close(master)
    return b"".join(chunks).decode("utf-8", errors="replace")


def test_a_bar_on_a_terminal_and_none_with_quiet():
    shown = _on_a_terminal("0")
    assert "drawing:" in shown and "4/4" in shown and "\r" in shown
    assert "done" in shown
    quiet = _on_a_terminal("1")
    assert "drawing" not in quiet and "done" in quiet


def test_nothing_when_stderr_is_not_a_terminal(capsys):
    with logging_session("x"):
        with progress("drawing", total=3, unit="page") as bar:
            for _ in range(3):
                bar.advance()
        assert list(iterate(["a", "b"], "items")) == ["a", "b"]
    assert capsys.readouterr().err == ""


def test_plain_lines_instead_of_counters_in_a_log_file(capsys):
    with logging_session("track"):
        with progress("track", unit="frame", plain_every_s=0.0) as bar:
            bar.update(30, 90)
            bar.update(60, note="2 dropped")
            bar.update(90)
    lines = capsys.readouterr().err.splitlines()
    assert lines == ["track: frame 30/90", "track: frame 60/90, 2 dropped", "track: frame 90/90, 2 dropped",
                     "track: frame 90/90, 2 dropped"]  # the last is the closing line
    with logging_session("track", quiet=1):
        with progress("track", unit="frame", plain_every_s=0.0) as bar:
            bar.update(10, 20)
    assert capsys.readouterr().err == ""


def test_a_plain_line_at_most_as_often_as_asked(capsys):
    with logging_session("track"):
        with progress("track", total=1000, unit="frame", plain_every_s=3600.0) as bar:
            for k in range(1, 1001):
                bar.update(k)
    assert capsys.readouterr().err == "track: frame 1000/1000\n"  # only the closing line within the hour
