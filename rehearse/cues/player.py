"""The cue player: a stage manager's cue list on the music clock.

One scheduler thread fires cues: ``at`` cues when the clock reaches their
measure and beat, ``follow``/``hang`` cues a wait after the previous cue starts
or completes, ``go`` cues on :meth:`Player.go`.  It schedules ahead from the
clock's ``wall_at`` (sleeping until just before a deadline, then a short spin),
so firing does not depend on a polling period.  A render thread turns the fade
state into DMX frames at up to 44 Hz; device transports repeat the last
frame on their own, so a stalled player still holds the last look.

Commands (any thread): :meth:`go`, :meth:`back`, :meth:`stop`, :meth:`goto`,
:meth:`set_rate`, :meth:`blackout` (latched, separate from stop, never waits
for the scheduler).  Every fired cue is logged with its scheduled and actual
time (monotonic seconds since the run started) to ``log`` and, as JSON lines,
to ``log_path``.  In show mode the cue list cannot be edited.
"""

from __future__ import annotations

import errno
import gc
import json
import logging
import os
import threading
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, BinaryIO, TextIO

from rehearse.drivers import RefreshLoop, set_realtime
from rehearse.drivers.midi import MscMessage
from rehearse.drivers.osc.control import GoGuard, eos, qlab

from ..clock import Clock
from ..files import os_error_line, output_file
from ..music.timeline import TempoMap
from ..show.cues import Cue, CueList, FloorAction, FollowAction, LookAction, MscAction, OscAction, cues_from_json
from ..show.plan import StoredPlan
from . import CueError
from .checks import check_protocols, osc_output
from .follow import FollowSpots
from .looks import Fixture, Universe, default_patch, tracked_channels
from .outputs import Output, Outputs
from .tracking import CHANNELS, Key, Tracker, Value, home, look_sets

MAX_SNAPSHOTS = 64  # looks remembered for BACK
JUMP_S = 0.25  # song time off its expected course by more than this: the clock was located
JUMP_GRACE_S = 0.05  # after a locate, clock cues this close behind the new position still fire


@dataclass
class FireRecord:
    """One fired cue.  Times in seconds since the run started (monotonic); ``late_ms`` = fired - scheduled."""

    number: str
    label: str
    how: str  # go | clock | follow | hang | goto
    scheduled_s: float
    fired_s: float
    late_ms: float
    song_s: float | None
    measure: int | None
    beat: float | None
    actions: list[str] = field(default_factory=list)
    problems: list[str] = field(default_factory=list)


class Player:
    """Plays a :class:`CueList` against a clock source and named outputs (see the module docstring)."""

    def __init__(
        self,
        cues: CueList,
        tempo_map: TempoMap,
        clock: Clock,
        outputs: Outputs,
        *,
        patch: dict[str, Fixture] | None = None,
        plan: StoredPlan | dict | None = None,
        groups: dict[str, list[str]] | None = None,
        colours: dict[str, str] | None = None,
        heads: list | None = None,
        follow: FollowSpots | None = None,
        log_path: str | Path | TextIO | None = None,
        min_go_interval_s: float = 0.3,
        render_hz: float = 44.0,
        show_mode: bool = True,
        spin_s: float = 0.0004,
        realtime: bool = True,
    ) -> None:
        self.cues = cues
        self.tempo_map = tempo_map
        self.clock = clock
        self.outputs = outputs
        self.patch = default_patch() if patch is None else patch
        self.plan = StoredPlan.of(plan)
        self.groups = groups or {}
        self.colours = colours or {}
        self.heads = heads or []
        #: the follow spots (:class:`~rehearse.cues.follow.FollowSpots`, fed by a tracking source), or None: a
        #: follow cue then makes one that aims at the plan only
        self.follow = follow
        self.show_mode = show_mode
        self.go_guard = GoGuard(min_go_interval_s)
        self.spin_s = spin_s
        self.realtime = realtime
        self.universes = {o.name: Universe() for o in outputs.of_kind("dmx")}
        self._tracked_for: CueList | None = None  # the cue list _tracker and _cue_of_action were made for
        self._track_cues()
        self.log: list[FireRecord] = []
        self.events: list[dict] = []
        self.rate = 1.0
        self._blackout = False
        self._init_schedule()
        self._open_log(log_path)
        self._health_seen: dict[str, str] = {}
        self._thread = threading.Thread(target=self._run, name="cue-player", daemon=True)
        # the renderer is real-time too (lower): preempted while holding the GIL it would stall the scheduler
        self._render = RefreshLoop(render_hz, self.render_once, name="cue-render", realtime_priority=15 if realtime else None)
        self._index_at_cues()

    # -- set-up ----------------------------------------------------------------------

    def _init_schedule(self) -> None:
        """The scheduler's state: the standby and current cues, its lock and wake-ups, pending timers, what
        has fired, the at-cue index."""
        self.playhead = 0  # index of the standby cue
        self.current: int | None = None
        self._lock = threading.RLock()
        self._wake = threading.Event()
        self._fired_evt = threading.Event()
        self._stop_evt = threading.Event()
        self._timers: list[tuple[float, int, str, float]] = []  # (deadline, index, how, scheduled)
        self._fired: set[int] = set()  # cues the clock must not fire (fired, skipped, or behind the start)
        self._done: set[int] = set()  # cues that really fired (and were not taken back by BACK)
        self._snapshots: dict[int, dict[str, tuple]] = {}
        self._t_start = time.monotonic()
        self._at: list[tuple[float, int]] = []
        self._at_pos = 0  # first entry of _at that may still be unfired
        self._last_song: float | None = None
        self._last_wall = 0.0

    def _open_log(self, log_path: str | Path | TextIO | None) -> None:
        """The event log: a path is opened (and closed) here; a text stream (``cues run --log -``: stdout) is
        only written to; None keeps the events in memory only."""
        self._log_file: BinaryIO | None = None
        self._log_stream: TextIO | None = None
        self._log_name = "<stdout>"
        if not isinstance(log_path, (str, os.PathLike)):
            self._log_stream = log_path
        elif log_path:
            self._log_name = str(log_path)
            output_file(log_path)  # its folder created, a folder in its place refused: as for every output
            # unbuffered bytes: one write per record, so a full disk cuts the log at a record, never inside one
            self._log_file = open(log_path, "ab", buffering=0)  # noqa: SIM115
        #: why the event log stopped being written (a full disk...), or None; the show itself goes on
        self.log_failure: str | None = None

    def _index_at_cues(self) -> None:
        self._at = sorted(
            (float(self.tempo_map.measure_beat_to_seconds(c.trigger.measure, c.trigger.beat)), i)
            for i, c in enumerate(self.cues)
            if c.trigger.type == "at"
        )

    def replace_cues(self, objs: list[dict]) -> None:
        """Load a new cue list (refused in show mode: editing is locked while the show runs), checked as a run
        checks it: what its devices would refuse is a CueError naming the JSON path, and nothing changes."""
        if self.show_mode:
            raise CueError("show mode: the cue list is locked while the show runs (leave show mode to edit)")
        typed = cues_from_json(objs)
        check_protocols(typed)
        with self._lock:
            self.cues = CueList.of(typed)
            self._index_at_cues()
            self.playhead = min(self.playhead, len(self.cues))

    def start(self, song_s: float = 0.0, run_clock: bool = True) -> Player:
        """Start the outputs, the clock (internal: at ``song_s``), the scheduler and the renderer.

        With ``run_clock`` False the internal clock waits for the first GO (the preset
        cue's GO starts the music).
        """
        self._t_start = time.monotonic()
        for o in self.outputs.by_name.values():  # two-way peers (QLab, Eos): what their replies confirm is logged
            if hasattr(o.device, "on_reply"):
                o.device.on_reply = lambda kind, fields, name=o.name: self.note(kind, output=name, **fields)
        self.outputs.start()
        self.clock.locate(song_s)
        # at-cues already behind the start position are not fired (a run starting mid-song)
        for s, i in self._at:
            if s < song_s - 1e-9:
                self._fired.add(i)
                self.playhead = max(self.playhead, i + 1)
        if run_clock:
            self.clock.start()
            self._on_course(time.monotonic())
        gc.freeze()  # what exists now is long-lived: keep it out of collections that would pause the cue thread
        self._event("start", song_s=song_s, clock=self.clock.name)
        self._thread.start()
        self._render.start()
        return self

    def close(self) -> None:
        """Stop scheduling and rendering; the outputs are closed (sACN terminates, Enttec holds its look)."""
        self._stop_evt.set()
        self._wake.set()
        if self._thread.is_alive():
            self._thread.join(2.0)
        self._render.stop()
        self.render_once()
        self.outputs.close()
        self.clock.close()
        self._event("close")
        self._drop_log()

    def __enter__(self) -> Player:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # -- time ------------------------------------------------------------------------

    def rel(self, t: float) -> float:
        return t - self._t_start

    def song_now(self, t: float | None = None) -> float | None:
        return self.clock.now(time.monotonic() if t is None else t)

    def position(self, t: float | None = None) -> tuple[int, float] | None:
        s = self.song_now(t)
        if s is None:
            return None
        m, b = self.tempo_map.seconds_to_measure_beat(s)
        return int(m), float(b)

    # -- commands --------------------------------------------------------------------

    def go(self, source: str = "key", received_s: float | None = None) -> FireRecord | None:
        """Fire the standby cue now (beats any pending follow or clock time); double GOs are refused.

        ``received_s``: when the GO arrived (``time.monotonic()`` seconds, e.g. an OSC packet's receive
        time); the record's lateness is counted from then.  Default: now.
        """
        if not self.go_guard.accept():
            self._event("go_refused", source=source, reason=f"within {self.go_guard.min_interval_s} s of the last GO")
            return None
        with self._lock:
            if not self.clock.running:
                self.clock.start()
                self._on_course(time.monotonic())
            if self.playhead >= len(self.cues):
                self._event("go_refused", source=source, reason="end of the cue list")
                return None
            i = self.playhead
            self._timers = [x for x in self._timers if x[1] != i]
            now = time.monotonic()
            rec = self._fire(i, "go", now if received_s is None else min(received_s, now), now, source=source)
        self._wake.set()
        return rec

    def back(self, source: str = "key") -> str | None:
        """Move the playhead to the previous cue (QLab's "playhead to previous cue"); nothing is sent.

        The cue before the standby cue goes on standby.  If it is the cue that last fired, its look is taken
        back (the lights return to what they were before it, as a desk's Back does); MSC, OSC and floor outputs receive nothing, and
        the clock does not fire the cue again even if its measure is behind the music: the next GO fires
        it.  Pending follows are cancelled.  Logged as a manual ``back`` event.  Returns the number of the
        cue now on standby (None at the top of the list).
        """
        with self._lock:
            if self.playhead > 0:
                i = self.playhead - 1
            else:
                self._event("back_refused", source=source, manual=True, reason="top of the cue list")
                return None
            now = time.monotonic()
            self._timers.clear()
            undone = i == self.current  # the cue on stage is taken back; any other one is only put on standby
            snap = self._snapshots.get(i) if undone else None
            if snap:
                for name, s in snap.items():
                    self.universes[name].restore(s, now)
            self.playhead = i
            self._fired.add(i)  # stays "fired" for the clock: only GO fires it again
            if undone:
                self._done.discard(i)
                self.current = max((j for j in self._done if j < i), default=None)
            self._event("back", source=source, manual=True, standby=self.cues[i].number, look_restored=bool(snap),
                        current=None if self.current is None else self.cues[self.current].number)
        self._wake.set()
        self.render_once()
        return self.cues[i].number

    def stop(self) -> None:
        """Stop cues: pending follows are cancelled, fades freeze, the internal clock pauses (not a blackout)."""
        with self._lock:
            now = time.monotonic()
            self._timers.clear()
            for u in self.universes.values():
                u.freeze(now)
            self.clock.stop()
            self._event("stop")
        self._wake.set()

    def goto(self, number: str, fire: bool = False) -> FireRecord | None:
        """Put cue ``number`` on standby (QLab GoTo); ``fire`` fires it at once too."""
        with self._lock:
            i = self.cues.index(number)
            self._timers.clear()
            self.playhead = i
            now = time.monotonic()
            if self.cues[i].trigger.type == "at" and self.clock.name == "internal":
                # going to a clock cue moves the music there: locate the internal clock to its time
                self.clock.locate(next(s for s, j in self._at if j == i) - 1e-6)
            song = self.clock.now(now)
            for s, j in self._at:
                # clock cues before the target (or already behind the music) are done; the rest are re-armed
                if j < i or (song is not None and s < song):
                    self._fired.add(j)
                else:
                    self._fired.discard(j)
            self._at_pos = 0
            self._event("goto", cue=self.cues[i].number, fire=fire)
            rec = None
            if fire:
                now = time.monotonic()
                rec = self._fire(i, "goto", now, now)
        self._wake.set()
        return rec

    def set_rate(self, rate: float) -> None:
        """Rate override (1.0 = 100 %): the internal clock, follow waits and new fades all scale."""
        if not 0.01 <= rate <= 20:
            raise CueError(f"rate {rate:g} is outside 1 %–2000 %")
        with self._lock:
            if self.clock.name == "internal":
                self.clock.set_rate(rate)
            self.rate = rate
            self._event("rate", rate=rate)
        self._wake.set()

    def blackout(self, on: bool | None = None) -> bool:
        """Latch (True), release (False) or toggle (None) the blackout; returns the new state.

        Takes no scheduler lock, so it always works, whatever the cue engine is doing.
        """
        self._blackout = (not self._blackout) if on is None else bool(on)
        self.render_once()
        self._event("blackout", on=self._blackout)
        return self._blackout

    @property
    def blacked_out(self) -> bool:
        return self._blackout

    # -- firing ------------------------------------------------------------------------

    def _fire(self, i: int, how: str, scheduled: float, now: float, source: str = "") -> FireRecord:
        cue = self.cues[i]
        self._snapshots[i] = {n: u.snapshot() for n, u in self.universes.items()}
        if len(self._snapshots) > MAX_SNAPSHOTS:
            del self._snapshots[min(self._snapshots)]
        song = self.clock.now(now)
        mb = None if song is None else self.tempo_map.seconds_to_measure_beat(song)
        rec = FireRecord(
            cue.number, cue.label, how, round(self.rel(scheduled), 6), round(self.rel(now), 6),
            round((now - scheduled) * 1000, 3), None if song is None else round(song, 6),
            None if mb is None else int(mb[0]), None if mb is None else round(float(mb[1]), 4),
        )  # fmt: skip
        for a in cue.actions:
            try:
                rec.actions.append(self._do(a, now, mb))
            except Exception as exc:  # noqa: BLE001 - one bad action or device never stops the show
                rec.problems.append(f"{type(a).__name__}: {exc}")
        self._fired.add(i)
        self._done.add(i)
        self.current = i
        if self.playhead <= i:
            self.playhead = i + 1
        self.log.append(rec)
        self._write({"event": "fire", **asdict(rec), **({"source": source} if source else {})})
        self._fired_evt.set()
        self._chain(i, scheduled)
        return rec

    def _chain(self, i: int, scheduled: float) -> None:
        j = i + 1
        if j >= len(self.cues):
            return
        t = self.cues[j].trigger
        if t.type == "follow":
            self._timers.append((scheduled + t.wait_s / self.rate, j, "follow", 0.0))
        elif t.type == "hang":
            self._timers.append((scheduled + (self.cues[i].duration_s + t.wait_s) / self.rate, j, "hang", 0.0))

    def _do(self, a, now: float, mb) -> str:
        if isinstance(a, LookAction):
            # a look names its output, or goes to every DMX output (one universe mirrored to each interface)
            named = self.outputs.pick("dmx", a.output) if a.output else None
            outs = ([named] if named else []) if a.output else self.outputs.of_kind("dmx")
            if not outs:
                raise CueError(f"no DMX output{' ' + a.output if a.output else ''} for the look")
            return self._look(a, now, outs)
        if isinstance(a, MscAction):
            out = self.outputs.pick("msc", a.output)
            if out is None:
                raise CueError("no MSC output")
            raw = out.device.send(MscMessage(a.command, a.device, a.format, a.cue, a.list, a.path, a.control, a.value, a.macro))
            return f"msc {out.name} {raw.hex(' ')}"
        if isinstance(a, OscAction):
            if a.address:
                address, args = a.address, list(a.args)
                out = self.outputs.pick("osc", a.output)
            else:
                address, args = qlab(a.action, a.cue) if a.target == "qlab" else eos(a.action, a.cue, a.list)
                out = osc_output(self.outputs, a)  # as `cues check` sees it: never QLab's cue to the Eos output
            if out is None:
                raise CueError(f"no OSC output for {address}")
            out.device.send(address, args)
            return f"osc {out.name} {address}"
        if isinstance(a, FloorAction):
            return self._floor(a, now, mb)
        if isinstance(a, FollowAction):
            return self._follow(a)
        raise CueError(f"unknown action {a!r}")

    def _follow(self, a: FollowAction) -> str:
        """Hand a follow spot to a dancer (or let it go); the render thread aims it (:meth:`_follow_tick`)."""
        if self.follow is None:
            self.follow = FollowSpots(self.heads, sorted({d for m in self.groups.values() for d in m}), plan=self.plan)
        if self.outputs.pick("dmx") is None:
            raise CueError("follow: no DMX output for the heads")
        self.follow.assign(a.head, a.dancer)
        if not a.dancer:
            return f"follow {a.head} let go"
        return f"follow {a.head} -> {a.dancer}" + (f" ({self.follow.no_plan})" if self.follow.no_plan else "")

    def _look(self, a: LookAction, now: float, outs: list[Output]) -> str:
        """Play a look with tracking: fade only the parameters whose tracked value in this cue differs from
        what the output has (in order, the cue's moves; after a GO TO or a locate, everything the jump
        changes); a block cue re-asserts everything it holds.  A fixture or parameter the patch cannot take
        is dropped alone, and named in the CueError raised after the rest has played."""
        self._track_cues()
        i = self._cue_of_action.get(id(a))
        problems: list[str] = []
        n = 0
        for out in outs:
            uni = self.universes[out.name]
            with uni.lock:
                before, state_of = dict(uni.params), uni.state_of
            moves, after = self._look_moves(a, i, before, state_of, uni)
            values, carried, dropped = tracked_channels(self.patch, before, moves)
            for d in dropped:
                if d not in problems:
                    problems.append(d)
            uni.apply(values, now, a, self.rate, tracked=True)
            with uni.lock:
                uni.params.update(carried)
                uni.state_of = after
            n = max(n, len(values))
        text = f"look {n} ch on {', '.join(o.name for o in outs)} ↑{a.up_s:g}/↓{a.down_s:g} s"
        if problems:
            raise CueError(f"{'; '.join(problems)} (the rest of the look played: {text})")
        return text

    def _look_moves(self, a: LookAction, i: int | None, before: dict[Key, Value], state_of: int | None,
                    uni: Universe) -> tuple[dict[Key, Value], int | None]:
        """What look ``a`` (of cue ``i``; None: from outside the cue list) moves on an output that has
        ``before`` and last played cue ``state_of``; and the cue the output then shows."""
        own = look_sets(a)
        if i is None:  # a look from outside the cue list: its own values only
            target: dict[Key, Value] = dict(own)
            keys, force, after = set(own), a.block, None
        else:
            target, keys, force = self._cue_look_target(a, i, before, state_of)
            after = i
        # a value the output already has is not a move (Eos), unless the output never had it or something
        # outside tracking (a floor cue aiming a head) has set the fixture's channels since
        stale = {k for k in own if k not in before or self._foreign(k, uni)}
        moves = {k: target[k] for k in keys if force or k in stale or before.get(k, home(k)) != target[k]}
        if i is not None:  # earlier cues' problems were named when they played
            moves = {k: v for k, v in moves.items() if k in own or self._playable(k, v)}
        return moves, after

    def _cue_look_target(self, a: LookAction, i: int, before: dict[Key, Value],
                         state_of: int | None) -> tuple[dict[Key, Value], set[Key], bool]:
        """For look ``a`` of cue ``i``: the tracked state to reach, the keys it may move, whether it forces them."""
        target = self._tracker.state_at(i)
        looks = [x for x in self.cues[i].actions if isinstance(x, LookAction)]
        keys = set(look_sets(a))
        force = a.block
        if a is looks[0]:  # the first look of the cue also takes what the cue tracks or sends home
            others = set().union(*(look_sets(x) for x in looks[1:]))
            force = any(x.block for x in looks)
            if state_of == self._prev_look[i] and not force:  # in sequence: only what this cue sets
                keys |= set(self._tracker.sets_of(i)) - others
            else:  # out of sequence (GO TO, a locate, a block): every value that differs; what no cue
                # up to this one set goes home
                target = {**{k: home(k) for k in before}, **target}
                keys |= {k for k, v in target.items() if force or before.get(k, home(k)) != v} - others
        return target, keys, force

    def _track_cues(self) -> None:
        """The cue list's tracker and which cue each action belongs to (made again when the list is replaced)."""
        if self._tracked_for is not self.cues:
            self._tracked_for = self.cues
            self._tracker: Tracker = Tracker(self.cues, self.patch)
            self._cue_of_action: dict[int, int] = {id(x): i for i, c in enumerate(self.cues) for x in c.actions}
            last = None
            self._prev_look: list[int | None] = []  # per cue: the last cue before it with a look (None: none)
            for i, c in enumerate(self.cues):
                self._prev_look.append(last)
                if any(isinstance(x, LookAction) for x in c.actions):
                    last = i

    def _foreign(self, key: Key, uni: Universe) -> bool:
        """Whether channels of ``key``'s fixture were last set outside tracking."""
        fx = self.patch.get(key[0]) if key[0] != CHANNELS else None
        if fx is None:
            return key[0] == CHANNELS and int(key[1]) in uni.foreign
        return any(c in uni.foreign for c in range(fx.address, fx.address + len(fx.layout.channels)))

    def _playable(self, key: Key, value: Value) -> bool:
        if key[0] == CHANNELS:
            return True
        fx = self.patch.get(key[0])
        return fx is not None and fx.check(key[1], value) is None

    def _floor(self, a: FloorAction, now: float, mb) -> str:
        if self.plan is None or not self.plan.measures:
            raise CueError("floor targets need the show's plan (run the group-motion planner first)")
        measure = a.measure or ((mb[0] + 1) if mb else 1)
        rows = self.plan.rows()
        row = rows.get(measure) or rows[min(rows, key=lambda k: abs(k - measure))]
        members = self.groups.get(a.group, [a.group] if a.group in row.positions else [])
        if not members:
            raise CueError(f"floor: unknown group or dancer {a.group!r}")
        targets = {d: (float(row.positions[d][0]), float(row.positions[d][1])) for d in members if d in row.positions}
        done = []
        for out in self.outputs.of_kind("floor"):
            out.device.show(targets, self.colours)
            done.append(out.name)
        if self.heads:
            dmx = self.outputs.pick("dmx")
            if dmx is not None:
                values: dict[int, int] = {}
                dancers = sorted(targets)
                for k, head in enumerate(self.heads):
                    if k < len(dancers):
                        d = dancers[k]
                        pan, tilt = head.aim(*targets[d])
                        values.update(head.dmx(pan, tilt, 1.0, self.colours.get(d)))
                self.universes[dmx.name].apply(values, now, LookAction(), self.rate)
                done.append(f"{len(self.heads)} heads on {dmx.name}")
        text = f"floor {a.group} m{row.index} {len(targets)} marks -> {', '.join(done) or 'no floor output'}"
        unplaced = [d for d in members if d not in targets]
        if unplaced:  # a partial drop is still a drop: named in the record and on the console
            raise CueError(f"floor: {', '.join(unplaced)} have no place in the plan at measure {row.index} "
                           f"(the rest played: {text})")
        return text

    # -- threads ---------------------------------------------------------------------

    def _due(self, now: float) -> list[tuple[float, int, str, float]]:
        """Work due at ``now`` and the next deadline (for sleeping)."""
        due: list[tuple[float, int, str, float]] = []
        keep: list[tuple[float, int, str, float]] = []
        for tm in self._timers:
            (due if tm[0] <= now else keep).append(tm)
        self._timers = keep
        song = self.clock.now(now) if self.clock.running else None
        if song is not None:
            self._follow_jumps(song, now)
        else:
            self._last_song = None
        at = self._at
        while self._at_pos < len(at) and at[self._at_pos][1] in self._fired:
            self._at_pos += 1
        if song is not None:
            for k in range(self._at_pos, len(at)):
                s, i = at[k]
                if s > song:
                    break
                if i not in self._fired:
                    w = self.clock.wall_at(s)
                    due.append((w if w is not None else now, i, "clock", 0.0))
        return sorted(due)

    def _on_course(self, now: float) -> None:
        """The player itself set the clock running: the song from here on is played, not located.  A
        scheduler that first looks at the clock late (a busy machine) then fires the cues it passed, late,
        instead of taking the start for a locate that left them behind."""
        song = self.clock.now(now)
        if song is not None:
            self._last_song, self._last_wall = song, now

    def _follow_jumps(self, song: float, now: float) -> None:
        """Chase a clock that jumps: a locate forward skips the clock cues left behind (more than
        ``JUMP_GRACE_S``), a jump back re-arms the ones ahead.  Cues are fired only when the music
        passes them, never in a burst for a stretch of song that was not played."""
        last = self._last_song
        self._last_song, last_wall = song, self._last_wall
        self._last_wall = now
        if last is not None:
            expected = last + (now - last_wall) * self.clock.rate
            if abs(song - expected) <= JUMP_S:
                return
        skipped, rearmed = [], []
        for s, i in self._at:
            if s < song - JUMP_GRACE_S:
                if i not in self._fired:
                    self._fired.add(i)
                    skipped.append(self.cues[i].number)
            elif last is not None and song < last and i in self._fired:
                self._fired.discard(i)
                rearmed.append(self.cues[i].number)
        self._at_pos = 0
        if last is not None or skipped:
            self._event("locate", song_s=round(song, 4), skipped=skipped, rearmed=rearmed)
        if skipped:
            beyond = max(self.cues.index(n) for n in skipped) + 1
            self.playhead = max(self.playhead, beyond)

    def _next_deadline(self) -> float | None:
        cands = [tm[0] for tm in self._timers]
        if self.clock.running:
            for k in range(self._at_pos, len(self._at)):
                s, i = self._at[k]
                if i not in self._fired:
                    w = self.clock.wall_at(s)
                    if w is not None:
                        cands.append(w)
                    break
        return min(cands) if cands else None

    def _realtime(self) -> str:
        """SCHED_FIFO for the scheduler thread (a busy machine must not make cues late); best effort."""
        return set_realtime(20) if self.realtime else "normal"

    def _run(self) -> None:
        self._event("scheduler", policy=self._realtime())
        external = self.clock.name != "internal"
        while not self._stop_evt.is_set():
            with self._lock:
                now = time.monotonic()
                for deadline, i, how, _ in self._due(now):
                    if i in self._fired and how == "clock":
                        continue
                    self._fire(i, how, deadline, time.monotonic())
                nxt = self._next_deadline()
            if nxt is None:
                self._wake.wait(0.005 if external else 0.05)
                self._wake.clear()
                continue
            dt = nxt - time.monotonic()
            if dt > self.spin_s + 0.002:
                self._wake.wait(min(dt - self.spin_s - 0.001, 0.005 if external else 0.05))
                self._wake.clear()
            elif dt > self.spin_s:
                time.sleep(dt - self.spin_s)
            elif dt > 0:
                while time.monotonic() < nxt and not self._wake.is_set():
                    pass  # a few hundred µs of spin: sleep's wake-up latency would eat the 2 ms budget

    def render_once(self) -> None:
        """Compute every DMX output's frame now (zeros while blacked out) and hand it to its device."""
        now = time.monotonic()
        if self.follow is not None:
            self._follow_tick(now)
        for name, uni in self.universes.items():
            frame = bytes(512) if self._blackout else uni.frame(now)
            out = self.outputs.by_name[name]
            try:
                out.device.set_channels(frame)
            except Exception:  # noqa: BLE001 - a device problem is reported by its health, not here
                pass
        self._watch_health()

    def _follow_tick(self, now: float) -> None:
        """Aim every follow spot for this frame (pan/tilt at once: the speed limit is the follow's), and log a
        head whose dancer is lost (aimed at the plan) or found again."""
        dmx, follow = self.outputs.pick("dmx"), self.follow
        if dmx is None or follow is None:
            return
        try:
            values = follow.channels(now, self.song_now(now))
        except Exception as exc:  # noqa: BLE001 - a follow problem must not stop the frame going out
            self._event("follow_error", error=str(exc))
            return
        self.universes[dmx.name].apply(values, now, LookAction(), 1.0)
        while follow.changes:
            head, dancer, mode = follow.changes.pop(0)
            self._event("follow", head=head, dancer=dancer, mode=mode)

    def _watch_health(self) -> None:
        for o in self.outputs.by_name.values():
            st = o.device.health.state
            if self._health_seen.get(o.name) not in (None, st):
                self._event("device", name=o.name, state=st, detail=o.device.health.detail)
            self._health_seen[o.name] = st

    # -- status and log ----------------------------------------------------------------

    def status(self) -> dict[str, Any]:
        """What the stage manager's screen shows."""
        pos = self.position()
        cur = None if self.current is None else self.cues[self.current]
        sb = self.cues[self.playhead] if self.playhead < len(self.cues) else None
        return {
            "current": None if cur is None else f"{cur.number} {cur.label}".strip(),
            "standby": None if sb is None else f"{sb.number} {sb.label} [{sb.describe_trigger()}]".strip(),
            "measure": None if pos is None else pos[0],
            "beat": None if pos is None else pos[1],
            "rate": self.rate,
            "blackout": self._blackout,
            "running": bool(self.clock.running),
            "fired": len(self.log),
            "dropped": [f"cue {r.number}: {p}" for r in self.log[-20:] for p in r.problems][-3:],
            "devices": [self.clock.health.line(), *self.outputs.health_lines()],
        }

    def note(self, kind: str, **fields: Any) -> None:
        """Log an event of the run (``{"event": kind, "t_s": seconds since the start, **fields}``)."""
        self._event(kind, **fields)

    def _event(self, kind: str, **kw) -> None:
        rec = {"event": kind, "t_s": round(self.rel(time.monotonic()), 6), **kw}
        self.events.append(rec)
        self._write(rec)

    def _write(self, rec: dict) -> None:
        if self._log_file or self._log_stream:
            line = json.dumps(rec, ensure_ascii=False) + "\n"
            try:
                if self._log_file:
                    data = line.encode("utf-8")
                    at = self._log_file.tell()
                    if self._log_file.write(data) != len(data):  # the disk filled part-way: take the piece back
                        os.ftruncate(self._log_file.fileno(), at)
                        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
                elif self._log_stream:
                    self._log_stream.write(line)
                    self._log_stream.flush()
            except (OSError, ValueError) as exc:  # a full disk must not stop the show: the log stops, named once
                # a write error names no file: say which log it was
                self.log_failure = f"{self._log_name}: {os_error_line(exc) if isinstance(exc, OSError) else exc}"
                logging.getLogger(__name__).error(f"event log stopped at {rec.get('t_s', 0):.1f} s: "
                                                  f"{self.log_failure}; the show goes on")
                self._drop_log()

    def _drop_log(self) -> None:
        f, self._log_file, self._log_stream = self._log_file, None, None
        if f is not None:
            try:
                f.close()
            except OSError:
                pass  # what could not be flushed is lost either way; the failure is already named

    def wait_idle(self, timeout_s: float) -> bool:
        """Wait until no timers are pending and every at-cue has fired (for scripted runs)."""
        deadline = time.monotonic() + timeout_s
        while True:
            with self._lock:
                pending = self._timers or any(i not in self._fired for _, i in self._at)
            if not pending:
                return True
            left = deadline - time.monotonic()
            if left <= 0:
                return False
            # block on an event the scheduler sets after each fire, rather than polling: a polling
            # thread preempted while holding the GIL would stall the real-time scheduler thread
            self._fired_evt.wait(min(left, 0.5))
            self._fired_evt.clear()


def cue_of(player: Player, number: str) -> Cue:
    return player.cues[player.cues.index(number)]
