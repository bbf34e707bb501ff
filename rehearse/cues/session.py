"""A run of a show's cue list: the player on its clock and outputs, with OSC control in, follow spots fed by
a tracker and a camera filming on the show clock; played headless to the end of the list or on the stage
manager's screen.

`rehearse cues run` turns its options into :class:`RunSettings` and calls :func:`run_cue_list`; a script or
the interface can do the same.  File arguments follow the commands' convention: ``"-"`` is stdout.
"""

from __future__ import annotations

import logging
import sys
import threading
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TextIO

from ..clock import Clock
from ..files import listen_error_line, replacing
from ..show.cues import CueError, CueList
from ..show.document import Show
from .checks import check_show_cues, show_context
from .clocks import parse_clock
from .follow import FollowConfig, FollowSpots, open_source, parse_follow
from .headless import DEMO_OUTPUTS, check_cues, control_server, report_fired, run_headless, write_dmx_trace
from .outputs import Outputs, parse_outputs
from .player import Player
from .screen import run_screen
from .video import ShowVideo, open_show_video

log = logging.getLogger(__name__)

STDOUT = "-"  # a --log or --trace of "-" writes stdout (as rehearse.commands.streams.is_stdio)


@dataclass(frozen=True)
class RunSettings:
    """How a cue list runs (the options of `rehearse cues run`; times in seconds unless named otherwise)."""

    clock: str = "internal"  # internal | midi:PORT | mtc:PORT | audio[:SONG] | audio-silent[:SONG]
    outputs: tuple[str, ...] = ()  # NAME=SPEC each; none: the simulated set (DEMO_OUTPUTS)
    headless: bool = False  # run to the end of the list, logging, instead of the screen
    log: str | None = None  # the JSON lines log (a path, or "-" for stdout)
    trace: str | None = None  # headless: the simulated DMX changes as JSON lines (a path, or "-")
    go_after_s: float | None = None  # headless: GO each GO cue this long after standby (None: 1 s without control)
    control: str | None = None  # HOST:PORT of the OSC control listener
    allow: tuple[str, ...] = ("127.0.0.1",)  # hosts control accepts
    passcode: str = ""  # the last argument of every control message ("" none)
    min_go_interval_s: float = 0.3
    rate: float = 1.0  # 1.0 = 100 %
    from_measure: int = 1  # the internal clock starts at this measure
    start_now: bool = False  # the internal clock starts now, not on the first GO
    mtc_offset_s: float = 0.0  # time code of the song's start
    dmx_rate_hz: float = 40.0
    timeout_s: float = 3600.0  # headless: give up after this long
    song_folder: Path = field(default_factory=Path.cwd)  # the show's song path is relative to this folder
    patch: dict[str, Any] | None = None  # the rig's fixtures (None: the demo patch)
    heads: list[Any] | None = None  # the rig's moving heads
    follow: tuple[str, ...] = ()  # HEAD=DANCER follow spots
    track: str | None = None  # where dancers are tracked: psn://... or camera:SOURCE
    calib: str | None = None  # --track camera:...: the floor calibration file
    track_latency_ms: float = 100.0
    track_lost_ms: float = 500.0
    camera: str | None = None  # record this camera during the run, into ``video``
    video: str | None = None
    camera_latency_s: float | None = None  # None: the calibrated latency, else 0


@dataclass
class _Run:
    """What a run opened, closed in reverse at its end."""

    player: Player
    outputs: Outputs
    control: Any = None
    source: Any = None
    video: ShowVideo | None = None


def run_cue_list(show: Show, settings: RunSettings, console: TextIO | None = None) -> int:
    """Play ``show``'s cue list as ``settings`` say, to the end (headless) or until the screen quits.

    ``console`` takes the fired-cue and device lines (default stdout; stderr when the log or trace is on
    stdout).  Returns the exit status: 0 when the run finished with its log whole, else 1.  Raises
    :class:`CueError` for a run that cannot start (a busy control port, a head the rig does not have).
    """
    console = console or (sys.stderr if STDOUT in (settings.log, settings.trace) else sys.stdout)
    cues = check_cues(show)
    tm = show.music.tempo_map
    clock = parse_clock(settings.clock, tm, settings.mtc_offset_s,
                        song_path=show.music.path and str(settings.song_folder / show.music.path))
    outputs = parse_outputs(list(settings.outputs or DEMO_OUTPUTS), dmx_rate_hz=settings.dmx_rate_hz)
    for p in check_show_cues(show, patch=settings.patch, outputs=outputs, heads=settings.heads):
        log.warning(f"check: {p.line()}")  # before the first GO, not during
    run = _open(show, cues, clock, outputs, settings)
    try:  # from here on the control port, the tracking source and the outputs are open: closed whatever happens
        run.player.start(song_s=float(tm.measure_start_s(settings.from_measure)),
                         run_clock=settings.start_now or clock.name != "internal")
        if settings.rate != 1.0:
            run.player.set_rate(settings.rate)  # a chasing or recording clock refuses a rate: CueError
        if settings.camera:
            run.video = open_show_video(settings.camera, settings.video or "", clock, tm,
                                        latency_s=settings.camera_latency_s)
        if settings.headless:
            return _play_headless(run.player, settings, console)
        run_screen(run.player, title=f"{show.title} ({len(cues)} cues, clock {settings.clock})")
        return 1 if log_failed(run.player) else 0
    finally:
        _close(run, settings, console)


def _open(show: Show, cues: CueList, clock: Clock, outputs: Outputs, settings: RunSettings) -> _Run:
    """The player with its control listener and tracking source, not started (closed again on failure)."""
    follow = follow_spots(show, settings)
    player = Player(cues, show.music.tempo_map, clock, outputs,
                    log_path=sys.stdout if settings.log == STDOUT else settings.log,  # a path, or a text stream
                    min_go_interval_s=settings.min_go_interval_s, patch=settings.patch, heads=settings.heads,
                    follow=follow, **show_context(show))
    run = _Run(player, outputs)
    try:
        run.control = _control(player, settings)
        if follow is not None and settings.track:
            run.source = open_source(settings.track, follow, settings.calib)
    except BaseException:
        if run.control is not None:
            run.control.close()
        player.close()
        raise
    return run


def _control(player: Player, settings: RunSettings) -> Any:
    """The started OSC control listener of ``settings.control`` (None without); CueError names a busy port."""
    if not settings.control:
        return None
    try:
        return control_server(player, settings.control, allow=settings.allow or ("127.0.0.1",),
                              passcode=settings.passcode, min_go_interval_s=settings.min_go_interval_s)
    except OSError as exc:  # a busy port above all: say which, before anything is sent
        raise CueError(f"--control {settings.control}: {listen_error_line(exc)}; choose another HOST:PORT") from None


def follow_spots(show: Show, settings: RunSettings) -> FollowSpots | None:
    """The follow spots of ``settings.follow`` / ``settings.track`` (None without either); CueError names a
    head or dancer the rig or show does not have."""
    if not settings.follow and not settings.track:
        return None
    if not settings.heads:
        raise CueError("--follow/--track: the rig has no moving heads to aim (give --rig RIG.toml with [[heads]])")
    spots = FollowSpots(settings.heads, [d.id for d in show.dancers],
                        FollowConfig(latency_s=settings.track_latency_ms / 1000,
                                     lost_s=settings.track_lost_ms / 1000),
                        plan=show.plan)
    for head, dancer in parse_follow(list(settings.follow)):
        spots.assign(head, dancer)
    if spots.no_plan:
        log.warning(f"--follow: {spots.no_plan}")
    return spots


def _play_headless(player: Player, settings: RunSettings, console: TextIO) -> int:
    """Run the started player to the end of its list, a line per fired cue and device on ``console``."""
    go_after = settings.go_after_s if (settings.go_after_s is not None or settings.control) else 1.0
    done = threading.Event()
    result: list[bool] = []

    def worker() -> None:
        result.append(run_headless(player, go_after_s=go_after, timeout_s=settings.timeout_s))
        done.set()

    threading.Thread(target=worker, daemon=True).start()
    n_before = 0
    while not done.wait(0.1):
        n_before = report_fired(player, n_before, console)
    report_fired(player, n_before, console)
    for line in player.status()["devices"]:
        print(f"device {line}", file=console)
    dropped = sum(len(r.problems) for r in player.log)
    if dropped:
        log.warning(f"{dropped} action{'s' if dropped > 1 else ''} dropped (listed above)")
    ok = bool(result and result[0])
    if not ok:
        log.error("the cue list did not finish (timeout)")
    return 0 if ok and not log_failed(player) else 1


def log_failed(player: Player) -> bool:
    """Name a run whose log stopped (a full disk) once more at the end: the log is not the whole run."""
    if player.log_failure:
        log.error(f"--log is incomplete: {player.log_failure}")
    return bool(player.log_failure)


def _close(run: _Run, settings: RunSettings, console: TextIO) -> None:
    """Stop what the run opened: the camera before the player closes the clock that stamps it; then the trace."""
    if run.video is not None:
        run.video.stop()
        print(run.video.summary(), file=console)
        if run.video.stats.error:
            log.warning(f"video: {run.video.stats.error}")
    if run.control is not None:
        run.control.close()
    if run.source is not None:
        run.source.close()
    run.player.close()
    if settings.trace:
        write_trace(run.outputs, settings.trace, run.player._t_start)


def write_trace(outputs: Outputs, path: str, t0: float) -> None:
    """The DMX changes as JSON lines (``t0``: monotonic seconds of the run's start), written whole or not at
    all (stdout for ``-``)."""
    if path == STDOUT:
        write_dmx_trace(outputs, path, t0)
        return
    with replacing(path, ".jsonl") as tmp:
        write_dmx_trace(outputs, tmp, t0)
