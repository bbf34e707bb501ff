"""The audio programs rehearse runs: fluidsynth to render MIDI, ffmpeg to put a recording under a video.

Each function runs one program on paths and hands back the path it wrote; a missing
program or soundfont, a hung program or a failure is a :class:`ToolError` with one
line naming the file and, where the program said why, its complaint.
Debian: ``apt-get install ffmpeg fluidsynth timgm6mb-soundfont``.
"""

from __future__ import annotations

import os
import shutil
import subprocess
from pathlib import Path

import soundfile as sf

from . import DriverError

TIMEOUT_S = 600  # no song takes a program this long; one that does has hung
SOUNDFONTS = ("/usr/share/sounds/sf2/TimGM6mb.sf2", "/usr/share/sounds/sf2/FluidR3_GM.sf2",
              "/usr/share/sounds/sf2/default-GM.sf2")  # General MIDI soundfonts: the first found is used


class ToolError(DriverError):
    """An audio program that is missing, hung or failed; the message names the file."""


def _program(name: str, needed_for: str) -> str:
    exe = shutil.which(name)
    if exe is None:
        raise ToolError(needed_for)
    return exe


def _run(cmd: list[str], hung: str) -> subprocess.CompletedProcess[bytes]:
    try:
        return subprocess.run(cmd, capture_output=True, timeout=TIMEOUT_S, check=False)
    except subprocess.TimeoutExpired:
        raise ToolError(hung) from None


def render_midi(mid: str | os.PathLike, wav: str | os.PathLike, sr: int, seconds: float | None = None,
                soundfont: str | None = None) -> Path:
    """Write ``wav``: fluidsynth's rendering of the MIDI file ``mid``, mono 16-bit at ``sr`` Hz.

    ``seconds`` keeps only the first stretch (cut after rendering).  ``soundfont`` is an
    .sf2 file; by default the first of :data:`SOUNDFONTS` found.
    """
    exe = _program("fluidsynth",
                   "rendering MIDI needs fluidsynth (Debian: apt-get install fluidsynth timgm6mb-soundfont)")
    sf2 = soundfont or next((s for s in SOUNDFONTS if Path(s).is_file()), None)
    if sf2 is None:
        raise ToolError("no General MIDI soundfont found (Debian: apt-get install timgm6mb-soundfont)")
    if not Path(sf2).is_file():  # fluidsynth itself renders silence and exits 0 with a soundfont it cannot open
        raise ToolError(f"soundfont {sf2}: no such file (an .sf2 file; Debian: apt-get install timgm6mb-soundfont)")
    out = Path(wav)
    tmp = out.with_name(out.name + ".render.wav")
    run = _run([exe, "-ni", "-q", "-F", str(tmp), "-r", str(sr), sf2, str(mid)],
               f"{mid}: fluidsynth took more than 10 minutes to render it")
    if run.returncode != 0 or not tmp.is_file():
        tmp.unlink(missing_ok=True)
        said = "; ".join(line.strip() for line in run.stderr.decode("utf-8", "replace").splitlines() if line.strip())
        raise ToolError(f"{mid}: fluidsynth could not render it ({said[:200]})")  # one line: it says several
    y, got_sr = sf.read(str(tmp), dtype="float32", always_2d=True)
    tmp.unlink(missing_ok=True)
    y = y.mean(axis=1)
    if seconds is not None:
        y = y[: int(seconds * got_sr)]
    sf.write(str(out), y, got_sr, subtype="PCM_16")
    return out


def mux(video: str | os.PathLike, audio: str | os.PathLike, out: str | os.PathLike,
        offset_s: float = 0.0, duration_s: float | None = None) -> Path:
    """Write ``out``: the video's picture (copied, not re-encoded) with the recording as AAC sound.

    ``offset_s`` (seconds) is where in the recording the video's first frame is.  The
    sound is padded with silence to the picture's length, and a recording that runs on
    is cut at the last frame; ``duration_s`` (the picture's length, frames / fps) makes
    the cut exact, without it ffmpeg's ``-shortest`` may leave an AAC packet or two
    (~50 ms) of sound past the last frame.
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
        lines = run.stderr.decode("utf-8", "replace").strip().splitlines()
        raise ToolError(f"{dst}: ffmpeg could not mux {audio} into {video} ({lines[-1] if lines else 'failed'})")
    return dst
