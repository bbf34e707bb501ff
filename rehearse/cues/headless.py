"""Scripted (headless) cue runs, the demo cue list, and the entry point ``rehearse demo`` uses.

:func:`run_headless` plays a show's cue list to the end with no one at the
keyboard: GO cues are either taken from OSC control in or GOed automatically
``go_after_s`` after they come on standby.  :func:`run_demo_cues` does that
against simulated devices and writes the cue log and a DMX trace.
:func:`default_demo_cues` builds a small cue list for any show.
"""

from __future__ import annotations

import json
import logging
import sys
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

from rehearse.drivers.osc.control import ControlPolicy, ControlServer
from rehearse.drivers.osc.transport import RefusalLimiter

from ..config import DEVICE_RIGS
from ..show.cues import Cue, CueError, CueList, cues_from_json, cues_to_json
from .checks import check_protocols, show_context
from .clocks import InternalClock
from .looks import Fixture, load_rig
from .outputs import Outputs, parse_outputs
from .player import Player
from .video import demo_show_video

log = logging.getLogger(__name__)

DEMO_OUTPUTS = ("dmx=sim", "msc=sim", "qlab=sim", "eos=sim", "spikes=sim")
DEMO_RIG = DEVICE_RIGS / "demo-rig.toml"


def default_demo_cues(show) -> tuple[Cue, ...]:
    """A small cue list on the show's measures: a preset on GO, looks on measures, an MSC and an OSC cue,
    floor targets before the chorus, a follow, a hang, and a GO to fade out.  Returns typed cues in
    document order (as ``Show.cues`` holds them), read from the JSON written below so a saved show has it."""
    n = max(1, show.music.tempo_map.measure_count)

    def m(frac: float) -> int:  # a measure a fraction of the way through the song
        return max(1, min(n, 1 + round(frac * (n - 1))))

    verse, marks, chorus, hit = m(0.25), max(1, m(0.5) - 1), m(0.5), m(0.75)
    washes = lambda i, c: {f"wash{k}": {"intensity": i, "colour": c} for k in range(1, 5)}  # noqa: E731
    group = "all" if any(g.id == "all" for g in show.all_groups()) else (show.groups[0].id if show.groups else "all")
    return cues_from_json([
        {"number": "1", "label": "House to half", "trigger": {"type": "go"},
         "actions": [{"type": "look", "fixtures": washes(0.5, "#ffd8a0"), "up_s": 2.0, "down_s": 2.0}]},
        {"number": "2", "label": "Intro: blue wash, sound GO", "trigger": {"type": "at", "measure": 1, "beat": 1},
         "actions": [{"type": "look", "fixtures": washes(0.8, "#2040ff"), "up_s": 1.0, "down_s": 1.5},
                     {"type": "msc", "command": "GO", "cue": "1", "list": "1", "format": "sound"}]},
        {"number": "3", "label": "Verse: amber, QLab cue 5", "trigger": {"type": "at", "measure": verse, "beat": 1},
         "actions": [{"type": "look", "fixtures": {"wash1": {"intensity": 1.0, "colour": "#ffa020"},
                                                   "wash2": {"intensity": 1.0, "colour": "#ffa020"}},
                      "up_s": 0.5, "down_s": 1.0, "up_delay_s": 0.0, "down_delay_s": 0.25},
                     {"type": "osc", "target": "qlab", "action": "start", "cue": "5"}]},
        {"number": "4", "label": f"Marks for the chorus (measure {chorus})", "trigger": {"type": "at", "measure": marks, "beat": 1},
         "actions": [{"type": "floor", "group": group, "measure": chorus}]},
        {"number": "5", "label": "Chorus: full stage, Eos cue 9", "trigger": {"type": "at", "measure": chorus, "beat": 1},
         "actions": [{"type": "look", "fixtures": washes(1.0, "#ffffff"), "up_s": 0.25, "down_s": 0.25},
                     {"type": "osc", "target": "eos", "action": "fire", "cue": "9", "list": "1"}]},
        {"number": "5.5", "label": "Special follows", "trigger": {"type": "follow", "wait_s": 0.5},
         "actions": [{"type": "look", "fixtures": {"special": {"intensity": 1.0}}, "up_s": 0.5}]},
        {"number": "6", "label": "Hit", "trigger": {"type": "at", "measure": hit, "beat": 3},
         "actions": [{"type": "look", "channels": {"17": 255}, "fixtures": washes(1.0, "#ff2020")}]},
        {"number": "6.5", "label": "Hit decays", "trigger": {"type": "hang", "wait_s": 0.0},
         "actions": [{"type": "look", "fixtures": washes(0.6, "#ff6040"), "down_s": 1.0}]},
        {"number": "7", "label": "Fade to black, sound stop", "trigger": {"type": "go"},
         "actions": [{"type": "look", "fixtures": washes(0.0, "#000000") | {"special": {"intensity": 0.0}},
                      "channels": {"17": 0}, "down_s": 2.0},
                     {"type": "msc", "command": "STOP", "format": "sound"}]},
    ])  # fmt: skip


@dataclass
class RunResult:
    """What a headless run did: fired cue numbers, problems, device health at the end, files written."""

    fired: list[str]
    late_ms_max: float
    problems: list[str]
    devices: list[str]
    files: dict[str, str] = field(default_factory=dict)
    completed: bool = True

    @classmethod
    def of(cls, player: Player, devices: list[str], files: dict[str, str], completed: bool) -> RunResult:
        """The result of ``player``'s run from its log: the cues fired, the latest timed cue (ms), what dropped."""
        return cls(
            [r.number for r in player.log],
            max((r.late_ms for r in player.log if r.how != "go"), default=0.0),
            [f"cue {r.number}: {p}" for r in player.log for p in r.problems],
            devices,
            files,
            completed,
        )


def run_headless(
    player: Player,
    *,
    go_after_s: float | None = 1.0,
    timeout_s: float = 3600.0,
    song_end_s: float | None = None,
    poll_s: float = 0.02,
    stop_event=None,
) -> bool:
    """Run an already-started player to the end of its cue list.

    GO cues are GOed ``go_after_s`` seconds (wall) after they come on standby
    (None: only control-in GOs them).  Returns True when every cue fired.
    """
    t_end = time.monotonic() + timeout_s
    standby_since: tuple[int, float] | None = None
    while time.monotonic() < t_end and not (stop_event is not None and stop_event.is_set()):
        ph = player.playhead
        if ph >= len(player.cues) and player.wait_idle(0):
            settle_s = max((player.cues.cues[player.cues.index(r.number)].duration_s for r in player.log[-3:]), default=0)
            time.sleep(min(settle_s / max(player.rate, 1e-6), 10.0) + 0.1)  # let the last fades land on stage
            return True
        if ph < len(player.cues) and player.cues[ph].trigger.type == "go" and go_after_s is not None:
            if standby_since is None or standby_since[0] != ph:
                standby_since = (ph, time.monotonic())
            elif time.monotonic() - standby_since[1] >= go_after_s / max(player.rate, 1e-6):
                player.go(source="auto")
        if song_end_s is not None:
            s = player.song_now()
            if s is not None and s > song_end_s + 5 and ph < len(player.cues) and player.cues[ph].trigger.type != "go":
                return False
        time.sleep(poll_s)
    return False


def write_dmx_trace(outputs: Outputs, path: Path | str, t0: float) -> int:
    """The simulated universes' change traces as JSON lines: ``{"t_s", "output", "channels": {ch: value}}``
    (``t_s``: seconds since ``t0``, monotonic); ``path`` ``-`` writes them to stdout.  Returns the line count."""
    if str(path) == "-":  # as the commands' streams.is_stdio: a file argument "-" is stdout
        return _write_trace(outputs, sys.stdout, t0)
    with open(path, "w", encoding="utf-8") as f:
        return _write_trace(outputs, f, t0)


def _write_trace(outputs: Outputs, f, t0: float) -> int:
    n = 0
    for o in outputs.of_kind("dmx"):
        for e in getattr(o.device, "trace", []):
            nz = {str(i + 1): v for i, v in enumerate(e.frame) if v}
            f.write(json.dumps({"t_s": round(e.t - t0, 4), "output": o.name, "channels": nz}) + "\n")
            n += 1
    f.flush()
    return n


def report_fired(player: Player, since: int, console=None) -> int:
    """Print the records fired since index ``since`` of ``player.log`` (one line each, to ``console``, default
    stdout) and every action the run dropped (a warning on stderr each); returns the new index."""
    out = sys.stdout if console is None else console
    records = player.log[since:]
    for r in records:
        print(f"fired {r.number:>6} {r.how:<6} m{r.measure}.{r.beat} late {r.late_ms:+.2f} ms {r.label}", file=out,
              flush=True)
        for p in r.problems:
            log.warning(f"dropped: cue {r.number}: {p}")
    return since + len(records)


def control_command(player: Player, cmd) -> None:
    """Act on ``player`` for one accepted control command (a :class:`rehearse.drivers.osc.control.ControlCommand`).

    The pure half of :func:`control_server` (the fuzz target ``control`` drives it without a socket).  Raises
    :class:`CueError` for a command the player refuses (``/goto`` a cue the list does not have).
    """
    src = f"osc {cmd.host}"
    if cmd.kind == "go":
        player.go(source=src, received_s=cmd.received_s or None)
    elif cmd.kind == "back":
        player.back(source=src)
    elif cmd.kind == "stop":
        player.stop()
    elif cmd.kind == "blackout":
        player.blackout()
    elif cmd.kind == "goto":
        player.goto(cmd.cue)
    else:  # parse_control accepts only the kinds above; a new one must be wired here, not ignored
        raise CueError(f"control command {cmd.kind!r} is not handled")


def control_server(player: Player, address: str, *, allow: tuple[str, ...] = ("127.0.0.1",), passcode: str = "",
                   min_go_interval_s: float = 0.3):
    """An OSC control listener on ``address`` (``HOST:PORT``) driving ``player``, started.

    Accepted commands act on the player (a GO's lateness counts from the packet's receive time); refusals
    and failed commands are logged as ``control_refused`` events and on the console.  Refusals from hosts
    off ``allow`` come at most once per host per second, with a ``count``; console lines for allowed hosts
    are limited the same way (every refusal of theirs is still in the JSON log).
    """
    host, _, port = address.rpartition(":")
    if not host or not port.isdigit() or not 0 <= int(port) < 65536:
        raise CueError(f"--control {address!r}: expected HOST:PORT")

    def on_command(cmd) -> None:
        control_command(player, cmd)

    console = RefusalLimiter(1.0)

    def on_refused(host_: str, reason: str) -> None:
        player.note("control_refused", host=host_, reason=reason)
        line = console.refuse(host_, reason, time.monotonic())
        if line is not None:
            log.warning(f"control: {reason}" + (f" ({line[1]} refused since the last line)" if line[1] > 1 else ""))

    def on_refused_host(host_: str, reason: str, count: int) -> None:
        player.note("control_refused", host=host_, reason=reason, count=count)
        log.warning(f"control: {reason} ({count} packet{'s' if count > 1 else ''})")

    return ControlServer(on_command, host=host, port=int(port), policy=ControlPolicy(tuple(allow), passcode),
                         min_go_interval_s=min_go_interval_s, on_refused=on_refused,
                         on_refused_host=on_refused_host).start()


def run_demo_cues(
    show,
    out_dir: str | Path,
    *,
    rate: float = 4.0,
    go_after_s: float = 1.0,
    timeout_s: float = 120.0,
    rig: str | Path | None = DEMO_RIG,
    video: bool = False,
) -> RunResult:
    """Run the show's cue list (or :func:`default_demo_cues` when it has none) headless on simulated devices.

    ``rate`` speeds the music clock and every fade and wait (4.0 = four times
    as fast).  Writes into ``out_dir``: ``cues.json`` (the cue list played),
    ``cue-log.jsonl`` (every event and fired cue with scheduled and actual
    time), ``dmx-trace.jsonl`` (every change of the simulated DMX universe),
    ``floor-marks.json`` (the spike marks lit at the end) and ``osc-msc.jsonl``.  ``rig``: fixtures
    and moving heads (default ``config/devices/demo-rig.toml`` when present).  ``video``: also film the plan
    with a simulated overhead camera into ``video/``, stamped on the run's show clock (:func:`demo_show_video`).
    """
    patch, heads = load_rig(rig) if rig is not None and Path(rig).exists() else (None, None)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    typed = show.cues or default_demo_cues(show)
    check_protocols(typed)
    cues = CueList.of(typed)
    outputs = parse_outputs(list(DEMO_OUTPUTS))
    (out / "cues.json").write_text(json.dumps(cues_to_json(typed), indent=1) + "\n", encoding="utf-8")
    log = out / "cue-log.jsonl"
    log.unlink(missing_ok=True)
    clock = InternalClock()
    player = _demo_player(show, cues, clock, outputs, log, patch, heads)
    player.start(run_clock=False)  # the first GO starts the music
    player.set_rate(rate)
    camera = None
    try:
        if video and show.plan:
            camera = demo_show_video(show, clock, out / "video")
        done = run_headless(player, go_after_s=go_after_s, timeout_s=timeout_s)
        time.sleep(min(1.0, max(c.duration_s for c in cues) / rate) if len(cues) else 0)  # let the last fade land
        devices = outputs.health_lines()
    finally:
        if camera is not None:  # before the player closes the clock that stamps it
            camera.stop()
        player.close()
    files = {"cues": str(out / "cues.json"), "log": str(log), **write_demo_devices(outputs, out, player._t_start)}
    if camera is not None:
        files["video"] = str(out / "video")
    return RunResult.of(player, devices, files, done)


def _demo_player(show, cues: CueList, clock: InternalClock, outputs: Outputs, log: Path,
                 patch: dict[str, Fixture] | None, heads: list | None) -> Player:
    """The demo's player: the show's groups, colours and plan, the rig's ``patch`` and ``heads`` (None: the
    demo patch, no heads), every GO accepted at once."""
    return Player(cues, show.music.tempo_map, clock, outputs, log_path=log, min_go_interval_s=0.0,
                  patch=patch, heads=heads, **show_context(show))  # fmt: skip


def write_demo_devices(outputs: Outputs, out: Path, t_start: float) -> dict[str, str]:
    """What the demo's simulated devices received, into ``out``: the DMX trace, the spike marks lit at the end,
    the MSC and OSC messages (times in seconds from monotonic ``t_start``).  Returns {what: file written}."""
    files = {"dmx_trace": str(out / "dmx-trace.jsonl")}
    write_dmx_trace(outputs, out / "dmx-trace.jsonl", t_start)
    spikes = outputs.by_name["spikes"].device
    (out / "floor-marks.json").write_text(json.dumps(spikes.board.marks, indent=1) + "\n", encoding="utf-8")
    files["floor_marks"] = str(out / "floor-marks.json")
    with open(out / "osc-msc.jsonl", "w", encoding="utf-8") as f:
        for t, raw in outputs.by_name["msc"].device.sent:
            f.write(json.dumps({"t_s": round(t - t_start, 4), "msc": raw.hex(" ")}) + "\n")
        for name in ("qlab", "eos"):
            for t, addr, args, _ in outputs.by_name[name].device.sent:
                f.write(json.dumps({"t_s": round(t - t_start, 4), "osc": name, "address": addr, "args": args}) + "\n")
    files["osc_msc"] = str(out / "osc-msc.jsonl")
    return files


def result_json(r: RunResult) -> dict:
    return asdict(r)


def check_cues(show) -> CueList:
    """A show's cue list in number order, ready to play: what its devices would refuse (:func:`check_protocols`,
    naming the JSON path) and floor groups that do not exist are CueErrors."""
    check_protocols(show.cues)
    cl = show.cue_list
    groups = show_context(show)["groups"]
    for c in cl:
        for a in c.actions:
            g = getattr(a, "group", None)
            if g is not None and g not in groups:
                raise CueError(f"cue {c.number}: floor group {g!r} is not a group or dancer of the show")
    return cl
