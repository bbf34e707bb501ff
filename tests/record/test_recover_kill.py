"""kill -9 during `rehearse record --recover`: the library still opens, and the next recovery finishes the take.

The take log is a real one: a `rehearse record` process killed in its third measure (measures 1 and 2 whole).
Each case copies it into a fresh library folder, starts `rehearse record --recover` and kills it with SIGKILL
when an observable step of its work has happened (the catalogue appeared, a clip file appeared, the
"recovered" line was printed after the commit), never after a guessed delay.
"""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

import pytest

from rehearse.cli import main
from rehearse.library import StepLibrary
from rehearse.library.steps import CATALOGUE
from rehearse.record.take_log import read_take_log
from tests.conftest import BUNDLED, REPO

CLIP = BUNDLED / "bvh" / "cmu_12_01_walk.bvh"
ENV = dict(os.environ, PYTHONPATH=str(REPO), PYTHONUNBUFFERED="1")  # unbuffered: stdout lines come as printed
WAIT_S = 120.0  # generous: a loaded machine starts Python and numpy slowly


@pytest.fixture(scope="module")
def crashed_log(tmp_path_factory) -> Path:
    """LIBRARY/recording/crash.take of a real recorder killed a beat into measure 3 (no catalogue yet)."""
    lib = tmp_path_factory.mktemp("killed") / "lib"
    proc = subprocess.Popen([sys.executable, "-m", "rehearse", "record", "--bpm", "240", "--measures", "3",
                             "--count-in", "1", "--source", f"sim://{CLIP}", "--take", "crash", "--library",
                             str(lib)], stderr=subprocess.PIPE, stdout=subprocess.DEVNULL, env=ENV, text=True)
    try:
        for line in proc.stderr:  # a beat into measure 3: measures 1 and 2 are in the log whole
            if "measure 3 beat 2" in line:
                break
        os.kill(proc.pid, signal.SIGKILL)
    finally:
        proc.wait(30)
        proc.stderr.close()
    assert proc.returncode == -signal.SIGKILL
    return lib / "recording" / "crash.take"


@pytest.fixture(scope="module")
def uninterrupted(crashed_log, tmp_path_factory) -> dict[str, bytes]:
    """The clips an uninterrupted `record --recover` makes of the log: clip id -> the clip's BVH bytes."""
    lib = tmp_path_factory.mktemp("reference") / "lib"
    _copy_log(crashed_log, lib)
    assert main(["record", "--recover", "--library", str(lib)]) == 0
    return _clip_bytes(lib)


def _copy_log(log: Path, lib: Path) -> None:
    (lib / "recording").mkdir(parents=True)
    shutil.copy(log, lib / "recording" / log.name)


def _clip_bytes(lib: Path) -> dict[str, bytes]:
    with StepLibrary.open(lib, read_only=True) as library:
        return {c.id: (lib / c.file).read_bytes() for c in library.clips()}


def _kill_when(lib: Path, happened: Callable[[subprocess.Popen, list[str]], bool]) -> int:
    """Run `rehearse record --recover --library LIB`, SIGKILL it once ``happened(proc, stdout lines)`` is true;
    its exit status (-9 when the kill came before it finished)."""
    proc = subprocess.Popen([sys.executable, "-m", "rehearse", "record", "--recover", "--library", str(lib)],
                            stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, env=ENV)
    os.set_blocking(proc.stdout.fileno(), False)
    lines: list[str] = []
    out = b""
    deadline = time.monotonic() + WAIT_S
    try:
        while proc.poll() is None and time.monotonic() < deadline:
            try:
                out += os.read(proc.stdout.fileno(), 1 << 16)
            except BlockingIOError:
                pass
            lines = out.decode(errors="replace").splitlines()
            if happened(proc, lines):
                os.kill(proc.pid, signal.SIGKILL)
                break
            time.sleep(0.0005)  # polling for the event, not waiting for it to happen by itself
        else:
            if proc.poll() is None:
                pytest.fail(f"`record --recover` neither finished nor reached the kill point in {WAIT_S:.0f} s")
    finally:
        code = proc.wait(30)
        proc.stdout.close()
    return code


def _library_being_made(lib: Path):
    """The catalogue, or the folder a new one is made in, has appeared."""
    return lambda proc, lines: (lib / CATALOGUE).exists() or any(lib.glob(".new-catalogue-*"))


def _clip_file_appeared(lib: Path):
    return lambda proc, lines: (lib / "clips").is_dir() and any((lib / "clips").iterdir())


def _recovered_line(lib: Path):
    return lambda proc, lines: any(": recovered" in line for line in lines)


STAGES = {"creating": _library_being_made, "clip-file": _clip_file_appeared, "committed": _recovered_line}


CASES = [("creating", False), ("clip-file", False), ("committed", False), ("clip-file", True), ("committed", True)]


@pytest.mark.parametrize(("stage", "library_exists"), CASES,
                         ids=[f"{s}-{'existing' if e else 'new'}-library" for s, e in CASES])
def test_kill_9_during_record_recover(crashed_log, uninterrupted, tmp_path, capsys, stage, library_exists) -> None:
    """Killed at each step of its work, `record --recover` leaves a library that opens; the next one finishes the
    take: every whole measure once, the same frames as a recovery nobody interrupted (a library that exists
    already is not made, so it has no 'creating' step)."""
    lib = tmp_path / "lib"
    if library_exists:
        StepLibrary.create(lib).close()
    _copy_log(crashed_log, lib)
    code = _kill_when(lib, STAGES[stage](lib))
    # after the commit only the line and the exit are left: killed or just finished, the library must be the same
    assert code == -signal.SIGKILL or (stage == "committed" and code == 0), f"finished (status {code}) first"
    capsys.readouterr()
    if (lib / CATALOGUE).exists() or library_exists:
        # the library opens (a read: `list` names a take still waiting, it does not import it)
        assert main(["library", "list", str(lib)]) == 0, capsys.readouterr().err
    assert main(["record", "--recover", "--library", str(lib)]) == 0, capsys.readouterr().err
    capsys.readouterr()
    assert main(["library", "list", str(lib)]) == 0
    out = capsys.readouterr().out
    listed = [line.split()[0] for line in out.splitlines() if line.startswith("crash.")]
    assert listed == sorted(uninterrupted) == ["crash.m001", "crash.m002"], out  # once each: no duplicates
    assert _clip_bytes(lib) == uninterrupted  # not a frame less than an uninterrupted recovery keeps
    log = read_take_log(lib / "recording" / "crash.take")
    assert log.receive_time[-1] - log.receive_time[0] > 2.0  # the log itself was left as it was
    assert main(["record", "--recover", "--library", str(lib)]) == 0
    assert "nothing to recover" in capsys.readouterr().out
