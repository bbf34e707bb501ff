"""Follow spots: a moving head aimed at where a tracked dancer is, not where the plan put them.

The pure core (arrays in, arrays out; no sockets, no clocks):

* **Smoothing and latency compensation** — each dancer's tracked positions go through an
  alpha-beta filter (a constant-velocity model; ``alpha`` 0.5 and the Benedict–Bordner
  ``beta = alpha² / (2 − alpha)`` ≈ 0.17 by default), and the aim is that estimate moved on
  along its velocity to *now*: a sample received at ``r`` describes the dancer at
  ``r − latency`` (the tracker's latency, 100 ms by default, configurable), so the
  prediction horizon is ``now − r + latency``, capped at ``latency + lost``.
* **Aim** — stage point → (pan, tilt) of the head's geometry
  (:class:`~rehearse.drivers.floor.MovingHead`: position, yaw, hung or standing), on
  arrays; of the equivalent solutions inside the pan/tilt ranges, the one the head reaches
  soonest from where it is (no 360° swing mid-follow); straight below the head pan keeps
  its value.  :meth:`~rehearse.drivers.floor.MovingHead.floor_points` is the inverse (where a beam meets the floor).
* **Speed limit** — pan and tilt move at most ``speed × dt`` per step.  QLC+ fixture
  profiles carry no pan/tilt speed, so the stated defaults apply unless the caller gives
  the fixture's own: :data:`DEFAULT_PAN_SPEED_DEG_S` 180°/s and
  :data:`DEFAULT_TILT_SPEED_DEG_S` 120°/s (a mid-size LED head crosses 540° of pan in
  about 3 s).
* **Fallback** — a dancer with no update for ``lost`` (500 ms by default) is lost: the
  head goes (at its speed limit) to the dancer's planned position at the current song
  time (the show's stored plan), or holds its last aim when there is no plan or no song
  time.  The next update takes the dancer back (the filter restarts from it).
* **Hand-over** — :meth:`FollowSpots.assign` points a head at another dancer (a cue's
  ``{"type": "follow", "head": "mh1", "dancer": "d5"}``); the head travels there at its
  speed limit.  ``dancer`` "" releases the head (the looks have its pan/tilt again).

A follow drives only a head's pan and tilt channels; intensity and colour stay with
the looks.  Thin I/O at the end of the module: :func:`psn_source` (a PosiStageNet stream)
and :func:`camera_source` (a camera through the tracking pipeline ``rehearse track`` uses)
feed :meth:`FollowSpots.observe`.  Units: metres (stage coordinates, see
:mod:`rehearse.drivers.floor`), seconds (``time.monotonic()``), degrees.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from urllib.parse import parse_qs, urlsplit

import numpy as np

from rehearse.drivers.psn import DEFAULT_GROUP, DEFAULT_PORT, PsnReceiver

from ..show.plan import StoredPlan
from ..stage.plan import sample
from ..track.pipeline import track_video
from . import CueError

DEFAULT_LATENCY_S = 0.100
DEFAULT_LOST_S = 0.500
DEFAULT_ALPHA = 0.5
DEFAULT_PAN_SPEED_DEG_S = 180.0
DEFAULT_TILT_SPEED_DEG_S = 120.0
MIN_CONFIDENCE = 0.5  # a tracker point below this (a track coasting through an occlusion) is not an update
PSN_PLANNED_IDS = 500  # `rehearse track --psn` sends dancer i's planned position as tracker 500 + i: not a dancer


def benedict_bordner(alpha: float) -> float:
    """The alpha-beta filter's ``beta`` for ``alpha`` that Benedict and Bordner found best for a
    manoeuvring target (``alpha² / (2 − alpha)``)."""
    return alpha * alpha / (2.0 - alpha)


# -- smoothing and prediction ---------------------------------------------------------------


def alpha_beta_step(x: np.ndarray, v: np.ndarray, dt: np.ndarray | float, z: np.ndarray, alpha: float,
                    beta: float) -> tuple[np.ndarray, np.ndarray]:
    """One alpha-beta update: estimate ``x`` (…, 2) m and velocity ``v`` (…, 2) m/s, ``dt`` s since
    the estimate, measurement ``z`` (…, 2) m -> the new (x, v)."""
    dt = np.asarray(dt, dtype=float)[..., None] if np.ndim(dt) else float(dt)
    xp = x + v * dt
    r = z - xp
    with np.errstate(divide="ignore", invalid="ignore"):
        dv = np.where(np.asarray(dt) > 1e-9, beta * r / np.maximum(dt, 1e-9), 0.0)
    return xp + alpha * r, v + dv


def alpha_beta(times: np.ndarray, z: np.ndarray, alpha: float = DEFAULT_ALPHA,
               beta: float | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Filter a whole sequence: sample ``times`` (T,) s, positions ``z`` (T, n, 2) m (NaN: no sample of
    that dancer, the estimate coasts) -> estimates (T, n, 2) m and velocities (T, n, 2) m/s.  A dancer's
    first sample starts their filter at rest."""
    beta = benedict_bordner(alpha) if beta is None else beta
    z = np.asarray(z, dtype=float)
    x_out, v_out = np.full_like(z, np.nan), np.full_like(z, np.nan)
    x = np.full(z.shape[1:], np.nan)
    v = np.zeros(z.shape[1:])
    last = np.full(z.shape[1], np.nan)
    for k, t in enumerate(np.asarray(times, dtype=float)):
        seen = ~np.isnan(z[k, :, 0])
        fresh = seen & np.isnan(x[:, 0])
        x[fresh], v[fresh], last[fresh] = z[k, fresh], 0.0, t
        upd = seen & ~fresh
        if upd.any():
            x[upd], v[upd] = alpha_beta_step(x[upd], v[upd], t - last[upd], z[k, upd], alpha, beta)
            last[upd] = t
        x_out[k], v_out[k] = x + v * np.where(np.isnan(last), 0.0, t - last)[:, None], v
    return x_out, v_out


def predict(x: np.ndarray, v: np.ndarray, horizon_s: np.ndarray | float, max_horizon_s: float) -> np.ndarray:
    """Constant-velocity prediction: ``x + v × horizon`` (…, 2) m, the horizon clipped to 0..``max_horizon_s``."""
    h = np.clip(np.asarray(horizon_s, dtype=float), 0.0, max_horizon_s)
    return x + v * (h[..., None] if np.ndim(h) else h)


# -- speed limit and channels ----------------------------------------------------------------


def limit_speed(prev: np.ndarray, target: np.ndarray, dt_s: float, speeds_deg_s: tuple[float, float]) -> np.ndarray:
    """(pan, tilt) (…, 2) degrees moved from ``prev`` towards ``target`` by at most ``speed × dt_s`` per axis."""
    cap = np.asarray(speeds_deg_s, dtype=float) * max(float(dt_s), 0.0)
    return prev + np.clip(np.asarray(target, dtype=float) - prev, -cap, cap)


def pan_tilt_channels(head, pan_tilt: np.ndarray) -> dict[int, int]:
    """DMX channel -> value of the head's pan and tilt (coarse and, at 16 bits, fine) only."""
    out = head.dmx(float(pan_tilt[0]), float(pan_tilt[1]))
    keep = {head.address + head.pan_offset, head.address + head.tilt_offset}
    if head.bits == 16:
        keep |= {c + 1 for c in keep}
    return {ch: v for ch, v in out.items() if ch in keep}


# -- the follow spots --------------------------------------------------------------------------


@dataclass
class FollowConfig:
    """Latency of the tracker (s), how long without an update a dancer is lost (s), the filter's alpha
    (beta: Benedict–Bordner), and per-head (pan, tilt) speed limits in °/s (others: the defaults)."""

    latency_s: float = DEFAULT_LATENCY_S
    lost_s: float = DEFAULT_LOST_S
    alpha: float = DEFAULT_ALPHA
    speeds: dict[str, tuple[float, float]] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if not (0 <= self.latency_s <= 5 and 0 < self.lost_s <= 60 and 0 < self.alpha <= 1):
            raise CueError(f"follow: latency {self.latency_s:g} s (0..5), lost after {self.lost_s:g} s (0..60], "
                           f"alpha {self.alpha:g} (0..1]")


@dataclass
class _Dancer:
    x: np.ndarray
    v: np.ndarray
    t: float  # when the estimate ``x`` holds (receive time − latency), s
    received: float  # when the last update arrived, s


@dataclass
class Aim:
    """One head's aim at one step: (pan, tilt) degrees, the floor point it was aimed at (m), and why:
    ``track`` (the tracked dancer), ``plan`` (lost: the planned position), ``hold`` (lost, no plan)."""

    head: str
    dancer: str
    pan_tilt: np.ndarray
    target: np.ndarray | None
    mode: str


class FollowSpots:
    """Heads following dancers: tracked positions in (:meth:`observe`, any thread), an aim per head out
    (:meth:`step` / :meth:`channels`, the render thread).  See the module docstring for the rules.

    ``heads``: the rig's moving heads; ``dancers``: the show's dancer ids; ``plan``: the show's stored plan
    (for the fallback), or None."""

    def __init__(self, heads: list, dancers: list[str], config: FollowConfig | None = None,
                 plan: StoredPlan | dict | None = None) -> None:
        self.heads = {h.name: h for h in heads}
        self.dancers = list(dancers)
        self.config = config or FollowConfig()
        self.beta = benedict_bordner(self.config.alpha)
        self.assigned: dict[str, str] = {}
        self._state: dict[str, _Dancer] = {}
        self._aim: dict[str, np.ndarray] = {}  # head -> last commanded (pan, tilt)
        self._mode: dict[str, str] = {}
        self._t: float | None = None
        self._lock = threading.Lock()
        self._step_lock = threading.Lock()
        self.changes: list[tuple[str, str, str]] = []  # (head, dancer, new mode) since the caller last drained it
        self._plan = None
        # why a lost dancer's spot can only hold its last aim (None: it falls back on the plan)
        self.no_plan: str | None = None
        plan = StoredPlan.of(plan)
        if plan is not None and plan.frames is not None and plan.has_samples and plan.frames.shape[0]:
            ids, times, pos, _ = plan.samples()
            self._plan = ({d: i for i, d in enumerate(ids)}, times, pos)
        else:
            self.no_plan = ("the show has no stored plan" if not plan else "the show's plan holds no samples") + \
                ": a spot that loses its dancer holds its last aim; store one with `rehearse plan SHOW --write`"

    def speeds(self, head: str) -> tuple[float, float]:
        """The (pan, tilt) speed limit of ``head`` in °/s."""
        return self.config.speeds.get(head, (DEFAULT_PAN_SPEED_DEG_S, DEFAULT_TILT_SPEED_DEG_S))

    def check(self, head: str, dancer: str) -> str | None:
        """Why ``head`` cannot follow ``dancer`` (None: it can)."""
        if head not in self.heads:
            return f"{head!r} is not a moving head of the rig (heads: {', '.join(self.heads) or 'none'})"
        if dancer and dancer not in self.dancers:
            return f"{dancer!r} is not a dancer of the show ({', '.join(self.dancers[:8]) or 'none'})"
        return None

    def assign(self, head: str, dancer: str) -> None:
        """Point ``head`` at ``dancer`` from now on ("" releases it); CueError for an unknown head or dancer."""
        why = self.check(head, dancer)
        if why:
            raise CueError(f"follow: {why}")
        with self._lock:
            if dancer:
                self.assigned[head] = dancer
            else:
                self.assigned.pop(head, None)
                self._mode.pop(head, None)

    def observe(self, dancer: str, xy: tuple[float, float] | np.ndarray, received_s: float) -> None:
        """A tracked position (m) of ``dancer`` that arrived at ``received_s`` (monotonic s)."""
        z = np.asarray(xy, dtype=float)[:2]
        if not np.isfinite(z).all():
            return
        t = received_s - self.config.latency_s
        with self._lock:
            st = self._state.get(dancer)
            if st is None or received_s - st.received > self.config.lost_s:
                # new, or back after being lost: the old velocity means nothing now
                self._state[dancer] = _Dancer(z.copy(), np.zeros(2), t, received_s)
                return
            if t <= st.t:
                return  # no newer than what the estimate already holds (a duplicate, out of order)
            st.x, st.v = alpha_beta_step(st.x, st.v, t - st.t, z, self.config.alpha, self.beta)
            st.t, st.received = t, received_s

    def planned(self, dancer: str, song_s: float | None) -> np.ndarray | None:
        """The dancer's planned position (m) at song time ``song_s`` (s), or None without a plan or time."""
        if self._plan is None or song_s is None or dancer not in self._plan[0]:
            return None
        index, times, pos = self._plan
        return sample(times, pos[:, index[dancer]:index[dancer] + 1], np.zeros((len(times), 1)), song_s)[0][0, 0]

    def target(self, dancer: str, now: float, song_s: float | None) -> tuple[np.ndarray | None, str]:
        """Where to aim for ``dancer`` at ``now`` (s): the predicted position (``track``), else the planned
        one (``plan``), else None (``hold``)."""
        cfg = self.config
        with self._lock:
            st = self._state.get(dancer)
            if st is not None and now - st.received <= cfg.lost_s:
                return predict(st.x, st.v, now - st.t, cfg.latency_s + cfg.lost_s), "track"
        p = self.planned(dancer, song_s)
        return (p, "plan") if p is not None else (None, "hold")

    def step(self, now: float, song_s: float | None = None) -> list[Aim]:
        """Every assigned head's aim at ``now`` (monotonic s; ``song_s``: the song time for the fallback)."""
        with self._step_lock:  # the render thread, and a GO's or blackout's render, may step at once
            return self._step(now, song_s)

    def _step(self, now: float, song_s: float | None) -> list[Aim]:
        dt = 0.0 if self._t is None else max(0.0, now - self._t)
        self._t = now
        out = []
        with self._lock:
            assigned = dict(self.assigned)
        for name, dancer in assigned.items():
            head = self.heads[name]
            speeds = self.speeds(name)
            tgt, mode = self.target(dancer, now, song_s)
            prev = self._aim.get(name)
            if tgt is None:
                if prev is None:
                    continue  # nothing known yet: leave the head where the looks put it
                want = prev
            else:
                want = head.aim_points(tgt[None], prev, speeds)[0]
                if np.isnan(want).any():  # out of the head's reach: stay at the last aim
                    if prev is None:
                        continue
                    want = prev
            # the first aim jumps (where the head was is not known); then at most the speed limit per step
            new = want.copy() if prev is None else limit_speed(prev, want, dt, speeds)
            self._aim[name] = new
            if self._mode.get(name) != mode:
                self._mode[name] = mode
                self.changes.append((name, dancer, mode))
            out.append(Aim(name, dancer, new, tgt, mode))
        return out

    def channels(self, now: float, song_s: float | None = None) -> dict[int, int]:
        """DMX channel -> value of every assigned head's pan and tilt at ``now`` (see :meth:`step`)."""
        out: dict[int, int] = {}
        for a in self.step(now, song_s):
            out.update(pan_tilt_channels(self.heads[a.head], a.pan_tilt))
        return out


def parse_follow(specs: list[str]) -> list[tuple[str, str]]:
    """``--follow HEAD=DANCER`` (repeatable) -> [(head, dancer)]; CueError names a malformed one."""
    out = []
    for spec in specs:
        head, sep, dancer = spec.partition("=")
        if not sep or not head.strip() or not dancer.strip():
            raise CueError(f"--follow {spec!r}: expected HEAD=DANCER, e.g. mh1=d3")
        out.append((head.strip(), dancer.strip()))
    return out


# -- sources (I/O) ------------------------------------------------------------------------------


class PsnFeed:
    """PSN packets -> :meth:`FollowSpots.observe`: a tracker named as a dancer (the info packets) is that
    dancer; an unnamed tracker id i < 500 is the show's dancer i (``rehearse track --psn``'s numbering);
    planned trackers (500 + i, "d1 (plan)") and trackers with a status below :data:`MIN_CONFIDENCE` are not
    updates."""

    def __init__(self, spots: FollowSpots) -> None:
        self.spots = spots
        self.names: dict[int, str] = {}

    def dancer_of(self, tracker_id: int) -> str | None:
        """The dancer a PSN tracker id stands for, or None."""
        name = self.names.get(tracker_id)
        if name is not None:
            return name if name in self.spots.dancers else None
        if tracker_id < PSN_PLANNED_IDS and tracker_id < len(self.spots.dancers):
            return self.spots.dancers[tracker_id]
        return None

    def __call__(self, packet, received_s: float) -> None:
        if packet.kind == "info":
            self.names.update(packet.names)
            return
        for t in packet.trackers:
            if t.pos is None or (t.status is not None and t.status < MIN_CONFIDENCE):
                continue
            d = self.dancer_of(t.id)
            if d is not None:
                self.spots.observe(d, t.pos[:2], received_s)


def psn_source(spec: str, spots: FollowSpots):
    """``psn://[GROUP][:PORT][?interface=ADDR]`` (default 236.10.10.10:56565) -> a started
    :class:`~rehearse.drivers.psn.PsnReceiver` feeding ``spots``; CueError names a bad spec or a busy port."""
    u = urlsplit(spec)
    try:
        host, port = u.hostname or DEFAULT_GROUP, u.port or DEFAULT_PORT
    except ValueError:
        raise CueError(f"--track {spec}: expected psn://GROUP:PORT") from None
    iface = parse_qs(u.query).get("interface", [None])[0]
    try:
        return PsnReceiver(PsnFeed(spots), host, port, iface, name="psn in").start()
    except OSError as exc:
        raise CueError(f"--track {spec}: {getattr(exc, 'why', exc)}") from None


class _Stop(Exception):
    """Raised from the tracking sink to end a camera source."""


class CameraFeed:
    """A camera (or video) tracked as ``rehearse track`` does (ArUco markers, the floor calibration, the
    Kalman tracker), each frame's points into ``spots``, on its own thread until :meth:`close`."""

    def __init__(self, video: str, calib: str, spots: FollowSpots, clock: Callable[[], float]) -> None:
        self.video, self.calib, self.spots, self.clock = video, calib, spots, clock
        self.error: str | None = None
        self.frames = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="follow-camera", daemon=True)

    def start(self) -> CameraFeed:
        self._thread.start()
        return self

    def __call__(self, frame, points: list) -> None:
        if self._stop.is_set():
            raise _Stop
        now = self.clock()
        self.frames += 1
        for p in points:
            if p.confidence >= MIN_CONFIDENCE and p.id in self.spots.dancers:
                self.spots.observe(p.id, (p.x, p.y), now)

    def _run(self) -> None:
        try:
            track_video(self.video, self.calib, self.spots.dancers, sinks=[self])
        except _Stop:
            pass
        except Exception as exc:  # noqa: BLE001 - a lost camera stops following (heads fall back), not the show
            self.error = str(exc)

    def close(self) -> None:
        self._stop.set()
        self._thread.join(5.0)


def camera_source(spec: str, calib: str | None, spots: FollowSpots, clock: Callable[[], float]) -> CameraFeed:
    """``camera:SOURCE`` (a device index, a video file or a stream URL) with ``calib`` (the floor
    calibration, calib.toml) -> a started :class:`CameraFeed`."""
    if not calib:
        raise CueError(f"--track {spec}: a camera needs --calib calib.toml (rehearse track calibrate)")
    return CameraFeed(spec.removeprefix("camera:"), calib, spots, clock).start()


def open_source(spec: str, spots: FollowSpots, calib: str | None = None, clock: Callable[[], float] | None = None):
    """The tracking source ``spec`` names (``psn://...`` or ``camera:...``), started; it has ``close()``."""
    if spec.startswith("psn:"):
        return psn_source(spec, spots)
    if spec.startswith("camera:"):
        return camera_source(spec, calib, spots, clock or time.monotonic)
    raise CueError(f"--track {spec!r}: expected psn://GROUP:PORT or camera:SOURCE")
