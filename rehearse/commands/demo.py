"""Run rehearse end to end on the bundled song and simulated devices.

  rehearse demo --out demo-out/

Writes, with progress, into the output folder:
  timeline.json, timeline.png    the song's measures, tempo and markers
  song.wav, audio-timeline.json  the song rendered as audio (fluidsynth) and its measures found
                                 again from the recording, compared with the MIDI's
  song-sections.mid, changes.md  the musician's loop: sections marked in measures,
                                 a new conductor track and the change list
  click.mid, click.wav           a click with one measure of count-in
  show.json                      the 8-dancer show: song, dancers, formations, motion
                                 segments, cue list and the derived plan
  steps/                         a step library: the bundled salsa lead and follow takes, their
                                 beat found from the motion, cut into whole measures, annotated
  stage/                         storyboard.pdf (+ PNG pages, spike sheets), plan.mp4
  rehearsal/                     a synthetic overhead video of the plan (dancers wearing markers),
                                 tracked back to stage positions and compared with the plan
  cues/                          the cue list run headless on simulated devices:
                                 cue-log.jsonl, dmx-trace.jsonl, floor-marks.json, osc-msc.jsonl, and
                                 video/: a simulated overhead camera's footage of the run, every
                                 frame stamped with the show's time from the clock that fired the cues

A line per stage goes to stderr as it ends (-q: none).  JSON contract (--json, on stdout at the end):
  {"out": str, "elapsed_s": float, "stages": [{"stage": int, "of": int, "summary": str, "elapsed_s": float}],
   "problems": [str], "files": [path relative to out, ...]}
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import logging
import os
import shutil
import sys
import time
from pathlib import Path

import numpy as np

from ..config import BUNDLED_DATA
from ..cues.headless import default_demo_cues, run_demo_cues
from ..errors import RehearseError
from ..files import write_atomic
from ..library import BUNDLED_DANCE_TAKES, Clip, StepLibrary
from ..music.beats import tempo_map_from_audio
from ..music.click import click_audio, click_midi_bytes, click_track, wav_bytes
from ..music.edits import apply_edits, change_list
from ..music.midifile import conductor_bytes, read_tempo_map
from ..music.timeline import TempoMap
from ..record.studio import demo_take
from ..render.group_motion import write_group_motion_outputs
from ..render.sound import mux_audio, recording_for, render_midi_to_wav
from ..render.timeline_plot import plot_timeline
from ..show.document import Show, load_show, new_show, save_show
from ..stage.choreography import demo_group_motion
from ..track.report import demo_tracked_rehearsal
from . import library
from .synth import demo_synthesis

BUNDLED = BUNDLED_DATA
log = logging.getLogger(__name__)
DEMO_SONG = BUNDLED / "midi" / "gmd_drummer1_funk-groove1_138_beat_4-4.mid"
# The groove has no markers; the choreographer asks the musician for sections, in measures.
# The chorus is asked for twice as long again, so the group has room to move (the
# dancers rehearse to the click, which follows the edited conductor track).
DEMO_EDITS = [
    "add marker 'intro' at measure 1",
    "add marker 'verse' at measure 5",
    "add marker 'chorus' at measure 9",
    "add marker 'hit' at measure 12 beat 3",
    "add marker 'outro' at measure 13",
    "add 16 measures to section 'chorus'",
]


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", default="demo-out", metavar="FOLDER", help="output folder (default demo-out/)")
    parser.add_argument("--song", default=str(DEMO_SONG), metavar="SONG.mid",
                        help="the song (default: the bundled groove; not -: every stage of the demo opens it by name)")
    parser.add_argument("--no-cues", action="store_true", help="skip running the cue list (it takes about 15 s)")
    parser.add_argument("--json", action="store_true", help="at the end, print the stages and files as JSON "
                        "(contract above)")


def run(args: argparse.Namespace) -> int:
    if args.song == "-":
        raise RehearseError("--song -: every stage of the demo opens the song by name; give the song's file")
    out, song = Path(args.out), Path(args.song)
    out.mkdir(parents=True, exist_ok=True)
    step = Stages(13)
    problems: list[str] = []
    tm = read_tempo_map(args.song)
    step(_timeline(tm, out))
    step(_audio_timeline(song, tm, out))
    edited, said = _musicians_loop(tm, song, out)
    step(said)
    step(_click(edited, out))
    show = new_show(edited, 8, "Demo: funk groove", "song-sections.mid")
    save_show(show, out / "show.json")
    step(f"show: {len(show.dancers)} dancers, {show.music.tempo_map.measure_count} measures -> show.json")
    clips = _step_library(out / "steps")
    step(f"step library: {len(clips)} whole-measure clips from 2 takes -> steps/")
    step(_studio_take(out))
    step(_group_motion(show, out))
    step(demo_synthesis(out / "show.json", out / "steps", out / "synth"))
    show = load_show(out / "show.json")  # synthesis saved the dancers' steps into it
    step(_interface_pictures(out))
    step(demo_tracked_rehearsal(out / "show.json", out / "rehearsal"))
    if args.no_cues:
        step("cues: skipped (--no-cues)")
    else:
        said, problems = _cues(show, out)
        step(said)
        for problem in problems:
            log.warning(f"problem: {problem}")
    step(f"done: everything is in {out}/")
    if args.json:
        files = sorted(str(p.relative_to(out)) for p in out.rglob("*") if p.is_file())
        print(json.dumps({"out": str(out), "elapsed_s": round(time.perf_counter() - step.t0, 3), "stages": step.done,
                          "problems": problems, "files": files}))
    return 0


def _timeline(tm: TempoMap, out: Path) -> str:
    """The song's measures, tempo and markers as JSON and a plot."""
    write_atomic(out / "timeline.json", (json.dumps(tm.to_json(), indent=1) + "\n").encode())
    plot_timeline(tm, out / "timeline.png")
    return f"timeline: {tm.measure_count} measures, {tm.duration_s:.1f} s -> timeline.json, timeline.png"


def _audio_timeline(song: Path, tm: TempoMap, out: Path) -> str:
    """Render the song to audio, find its measures from the recording, compare with the MIDI's."""
    if shutil.which("fluidsynth") is None:
        return "audio: skipped (needs fluidsynth and timgm6mb-soundfont; `make demo` installs them when run as root)"
    wav = render_midi_to_wav(song, out / "song.wav")
    heard = tempo_map_from_audio(wav)
    write_atomic(out / "audio-timeline.json", (json.dumps(heard.to_json(), indent=1) + "\n").encode())
    n = min(heard.measure_count, tm.measure_count)
    both = np.arange(1, n + 1)
    worst_ms = float(np.max(np.abs(heard.measure_start_s(both) - tm.measure_start_s(both)))) * 1e3
    return (f"audio: song.wav heard as {heard.measure_count} measures ({tm.measure_count} in the MIDI); the first {n} "
            f"start within {worst_ms:.0f} ms of the MIDI's -> song.wav, audio-timeline.json")


def _musicians_loop(tm: TempoMap, song: Path, out: Path) -> tuple[TempoMap, str]:
    """The sections the choreographer asked for (DEMO_EDITS): the edited song, its change list and plot."""
    edited, notes = apply_edits(tm, DEMO_EDITS)
    write_atomic(out / "song-sections.mid", conductor_bytes(edited))
    write_atomic(out / "changes.md", change_list(tm, edited, notes, song.name).encode())
    plot_timeline(edited, out / "timeline-sections.png", title="the demo song with its sections")
    return edited, (f"musician's loop: {len(notes)} changes, now {edited.measure_count} measures -> song-sections.mid, "
                    "changes.md")


def _click(tm: TempoMap, out: Path) -> str:
    """A click with one measure of count-in, as MIDI and WAV."""
    track = click_track(tm, count_in=1)
    write_atomic(out / "click.mid", click_midi_bytes(track))
    write_atomic(out / "click.wav", wav_bytes(click_audio(track)))
    return f"click: {len(track.grid.ticks)} clicks with 1 measure count-in -> click.mid, click.wav"


def _relative(line: str, out: Path) -> str:
    """A stage's summary with the demo folder's paths shown relative to it."""
    return line.replace(str(out) + "/", "")


def _studio_take(out: Path) -> str:
    """Record a take through the simulated studio into a library of its own (its rig is not the salsa one)."""
    shutil.rmtree(out / "studio", ignore_errors=True)
    StepLibrary.create(out / "studio" / "library").close()
    return "studio " + _relative(demo_take(out / "studio" / "library", out / "studio"), out)


def _group_motion(show: Show, out: Path) -> str:
    """The demo's formations and segments planned, drawn into stage/ and stored in show.json."""
    demo_group_motion(show)
    files = write_group_motion_outputs(show, out / "stage") + _plan_with_sound(out)
    save_show(show, out / "show.json")
    warnings = show.plan.warnings if show.plan else ()
    return (f"group motion: {len(show.formations)} formations, {len(show.segments)} segments, {len(warnings)} "
            f"feasibility warnings -> stage/ ({len(files)} files), plan in show.json")


def _plan_with_sound(out: Path) -> list[Path]:
    """The plan video with the sections song under it (needs fluidsynth and ffmpeg); the files written."""
    if not (shutil.which("fluidsynth") and shutil.which("ffmpeg")):
        return []
    # the plan video starts at the song's first measure (plan t0 = 0 s): the sections song under it as is
    song = recording_for(out / "song-sections.mid", out / "stage")
    return [mux_audio(out / "stage" / "plan.mp4", song, out / "stage" / "plan-with-sound.mp4")]


def _interface_pictures(out: Path) -> str:
    """Open the choreographer's interface on the demo show (offscreen without a display): a picture of each mode."""
    # the offscreen platform warns that it cannot size windows to their hints: true, and noise in the demo
    os.environ.setdefault("QT_LOGGING_RULES", "default.warning=false")
    try:
        from ..gui.window import demo_screenshots  # lazy: Qt (PySide6) loads for this stage only, and may be missing
    except ImportError as exc:  # Qt's system libraries missing: `make demo` installs them when run as root
        return f"gui: skipped (Qt could not load: {exc})"
    return _relative(demo_screenshots(out / "show.json", out / "steps", out / "gui"), out)


def _cues(show: Show, out: Path) -> tuple[str, list[str]]:
    """The demo cue list run headless on simulated devices, filmed by a simulated overhead camera: the stage's
    line and the run's problems."""
    show.cues = default_demo_cues(show)
    save_show(show, out / "show.json")
    result = run_demo_cues(show, out / "cues", video=True)
    late = f"latest {result.late_ms_max:.1f} ms after schedule"
    filmed = ""
    if "video" in result.files:  # the overhead camera filmed the run on the show clock
        clocked = json.loads((Path(result.files["video"]) / "show-clock.json").read_text(encoding="utf-8"))
        filmed = (f"; the overhead camera filmed it, {clocked['frames']} frames stamped on the show clock "
                  f"(measures {clocked.get('from', {}).get('measure', '-')}-"
                  f"{clocked.get('to', {}).get('measure', '-')}) -> cues/video/")
    return f"cues: {len(result.fired)} fired on simulated DMX/MSC/OSC/floor, {late} -> cues/{filmed}", result.problems


def _step_library(root: Path) -> list[Clip]:
    """Build the demo's step library the way a user would: init, import with --detect-beat, annotate."""

    def rehearse_library(argv: list[str]) -> int:  # `rehearse library ARGV`, read by the command's own parser
        parser = argparse.ArgumentParser(prog="rehearse library")
        library.add_arguments(parser)
        return library.run(parser.parse_args(argv))

    if root.exists():
        shutil.rmtree(root)
    said = io.StringIO()
    with contextlib.redirect_stdout(said):
        if rehearse_library(["init", str(root)]) != 0:
            raise RehearseError(f"could not create the step library in {root}")
        for take in BUNDLED_DANCE_TAKES[:2]:
            if rehearse_library(["import", str(root), str(take), "--detect-beat", "--meter", "4/4"]) != 0:
                raise RehearseError(f"could not import {take}")
    for line in said.getvalue().splitlines():
        if line.startswith("detected beat"):
            print(f"  {line}", file=sys.stderr)
    with StepLibrary.open(root) as lib:
        for clip in lib.clips():
            # The CMU take 60/61_10 is one salsa: the lead steps off on the left foot, the follow on the right.
            lead = "lead" in clip.id or "60_10" in clip.id
            lib.annotate(clip.id, step="salsa basic", style="lead" if lead else "follow", foot="L" if lead else "R")
        return lib.clips()


class Stages:
    """One line per stage with its time, so a long demo shows where it is; kept for --json."""

    def __init__(self, total: int) -> None:
        self.total, self.n, self.t0 = total, 0, time.perf_counter()
        self.done: list[dict] = []

    def __call__(self, what: str) -> None:
        self.n += 1
        elapsed = time.perf_counter() - self.t0
        self.done.append({"stage": self.n, "of": self.total, "summary": what, "elapsed_s": round(elapsed, 3)})
        log.info(f"[{self.n}/{self.total}] {what} ({elapsed:.1f} s)")
