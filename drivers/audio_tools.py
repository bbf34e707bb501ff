"""The audio programs rehearse runs: ffmpeg to decode and to mux, fluidsynth to render MIDI.

Each function runs one program on paths and hands back plain data (samples, the path
written); a missing program, a timeout or a failure is a :class:`ToolError` with one
line naming the file and, where the program said why, its last line of complaint.
Debian: ``apt-get install ffmpeg fluidsynth timgm6mb-soundfont``.
"""

from __future__ import annotations

import os
import shutil
import subprocess
from pathlib import Path

import numpy as np

from . import DriverError

TIMEOUT_S = 600  # no song takes a program this long; one that does has hung
SOUNDFONTS = ("/usr/share/sounds/sf2/TimGM6mb.sf2", "/usr/share/sounds/sf2/FluidR3_GM.sf2",
              "/usr/share/sounds/sf2/default-GM.sf2")  # General MIDI soundfonts, first found is used


class ToolError(DriverError):
    """An audio program that is missing, hung or failed; the message names the file."""


def _program(name: str, needed_for: str) -> str:
    exe = shutil.which(name)
    if exe is None:
        raise ToolError(needed_for)
    return exe


def _last_line(stderr: bytes, default: str) -> str:
    lines = stderr.decode("utf-8", "replace").strip().splitlines()
    return lines[-1] if lines else default


def _run(cmd: list[str], hung: str) -> subprocess.CompletedProcess[bytes]:
    try:
        return subprocess.run(cmd, capture_output=True, timeout=TIMEOUT_S, check=False)
    except subprocess.TimeoutExpired:
        raise ToolError(hung) from None


def decode_with_ffmpeg(path: str | os.PathLike, sr: int, max_s: float | None = None) -> np.ndarray:
    """The audio of ``path`` as mono float32 samples at ``sr`` Hz (the first ``max_s`` seconds, when given)."""
    p = Path(path)
    exe = _program("ffmpeg", f"{p}: decoding {p.suffix.lower()} needs ffmpeg (Debian: apt-get install ffmpeg)")
    cmd = [exe, "-nostdin", "-v", "error", "-i", str(p), "-vn"]
    if max_s is not None:
        cmd += ["-t", f"{max_s:.3f}"]
    cmd += ["-f", "f32le", "-ac", "1", "-ar", str(sr), "-"]
    run = _run(cmd, f"{p}: ffmpeg took more than 10 minutes to decode it")
    if run.returncode != 0 or not run.stdout:
        raise ToolError(f"{p}: ffmpeg cannot decode it ({_last_line(run.stderr, 'no audio stream')})")
    return np.frombuffer(run.stdout[: len(run.stdout) // 4 * 4], dtype="<f4").astype(np.float32)


def render_midi(mid: str | os.PathLike, wav: str | os.PathLike, sr: int, soundfont: str | None = None) -> Path:
    """Write ``wav``: fluidsynth's rendering of the MIDI file ``mid`` at ``sr`` Hz, as it writes it (stereo).

    ``soundfont`` is an .sf2 file; by default the first of :data:`SOUNDFONTS` found.
    """
    exe = _program("fluidsynth",
                   "rendering MIDI needs fluidsynth (Debian: apt-get install fluidsynth timgm6mb-soundfont)")
    sf2 = soundfont or next((s for s in SOUNDFONTS if Path(s).is_file()), None)
    if sf2 is None:
        raise ToolError("no General MIDI soundfont found (Debian: apt-get install timgm6mb-soundfont)")
    out = Path(wav)
    run = _run([exe, "-ni", "-q", "-F", str(out), "-r", str(sr), sf2, str(mid)],
               f"{mid}: fluidsynth took more than 10 minutes to render it")
    if run.returncode != 0 or not out.is_file():
        out.unlink(missing_ok=True)
        said = "; ".join(line.strip() for line in run.stderr.decode("utf-8", "replace").splitlines() if line.strip())
        raise ToolError(f"{mid}: fluidsynth could not render it ({said[:200]})")  # one line, as every error
    return out


def mux(video: str | os.PathLike, audio: str | os.PathLike, out: str | os.PathLike,
        offset_s: float = 0.0, duration_s: float | None = None) -> Path:
    """Write ``out``: the video's picture (copied, not re-encoded) with the recording as AAC sound.

    ``offset_s`` (seconds) is where in the recording the first frame is.  The sound is
    padded with silence to the picture's length; ``duration_s`` (the picture's length)
    cuts it exactly, without it ffmpeg's ``-shortest`` may leave ~50 ms of sound past
    the last frame.
    """
    exe = _program("ffmpeg", "muxing audio into a video needs ffmpeg (Debian: apt-get install ffmpeg)")
    dst = Path(out)
    cmd = [exe, "-nostdin", "-v", "error", "-y", "-i", str(video)]
    if offset_s > 0:
        cmd += ["-ss", f"{offset_s:.6f}"]
    cmd += ["-i", str(audio), "-map", "0:v:0", "-map", "1:a:0", "-c:v", "copy", "-af", "apad", "-c:a", "aac",
            "-b:a", "160k"]
    cmd += ["-t", f"{duration_s:.6f}"] if duration_s is not None else ["-shortest"]
    cmd += [str(dst)]
    run = _run(cmd, f"{dst}: ffmpeg took more than 10 minutes to mux {audio} into {video}")
    if run.returncode != 0:
        raise ToolError(f"{dst}: ffmpeg could not mux {audio} into {video} ({_last_line(run.stderr, 'failed')})")
    return dst
