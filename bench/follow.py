"""Follow spots on the demo's synthetic overhead rehearsal: beam aim error at the dancer's true position.

  .venv/bin/python bench/follow.py                    # 30 Hz tracking, 100 ms tracker latency
  .venv/bin/python bench/follow.py --latency-ms 200 --seconds 20

The demo show (the bundled funk groove with the demo's sections, 8 dancers, the demo's group
motion and its stored plan, as `rehearse demo` builds it) is filmed from above by
rehearse.track.synthetic (1280×720, dancers wearing ArUco markers) at --fps, and tracked back
by the pipeline `rehearse track` uses (MarkerDetector + the Kalman tracker).  Each frame's
positions reach the follow spots --latency-ms after the frame's time (the tracker's latency).
The follow core (rehearse.cues.follow.FollowSpots) runs at the cue player's render rate
(44 Hz); both demo rig heads (mh1 at DMX 101, mh2 at 121) follow each of the 8 dancers in
turn (16 head-dancer pairs).  At every render tick the head's pan/tilt DMX channels are
decoded back to angles (MovingHead.dmx_to_angles) and the beam traced to the floor through
the head's geometry; the aim error is the distance on the floor from that point to where the
dancer truly is at that instant (the rendered ground truth).

Peers, on the same tracked positions and the same speed limits:
  no prediction      aim at the last position received (no smoothing, no latency compensation)
  no latency comp.   the same filter and prediction, but latency taken as 0
  planned mark       aim at the dancer's mark at the end of the current measure (what a floor cue does)
Also: the follow with each frame's arrival jittered by up to --jitter-ms more (the latency is stated, the
jitter is not), and a dancer lost for 2 s mid-move (no updates): the fallback aims at the planned position.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402

RENDER_HZ = 44.0  # the cue player's render rate (Player render_hz)


def demo_show():
    """The demo's 8-dancer show with its stored plan, as `rehearse demo` makes it."""
    from rehearse.commands.demo import DEMO_EDITS, DEMO_SONG
    from rehearse.music.edits import apply_edits
    from rehearse.music.midifile import read_tempo_map
    from rehearse.show.document import new_show
    from rehearse.stage.choreography import demo_group_motion
    from rehearse.stage.plan import evaluate, stored_plan

    edited, _ = apply_edits(read_tempo_map(DEMO_SONG), DEMO_EDITS)
    show = new_show(edited, 8, "Demo: funk groove", str(DEMO_SONG))
    demo_group_motion(show)
    show.plan = stored_plan(evaluate(show, fps=30.0))
    return show


def tracked(show, fps: float, seconds: float | None) -> tuple[list[str], np.ndarray, np.ndarray, list, tuple]:
    """Render the plan from above and track it: (dancers, plan times, plan positions, per-frame
    [(time, {dancer: (x, y)})], (frames, seconds spent))."""
    from rehearse.track.detection import MarkerDetector
    from rehearse.track.synthetic import Render, calibration_for, render_plan
    from rehearse.track.tracking import Tracker

    ids, times, pos, fac = show.plan.samples()
    r = Render(fps=fps)
    det = MarkerDetector(calibration_for(r.homography(), r.size), max_id=len(ids) - 1)
    tracker = Tracker(names=ids)
    frames = []
    t0 = time.perf_counter()
    for t, img, _truth in render_plan(times, pos, fac, duration=seconds, start=float(times[0]), r=r):
        pts = tracker.step(t, det.detect(img))
        frames.append((t, {p.id: (p.x, p.y) for p in pts if p.confidence >= 0.5}))
    return ids, times, pos, frames, (len(frames), time.perf_counter() - t0)


def marks_at(show, ids: list[str], t: np.ndarray) -> np.ndarray:
    """(T, n, 2): each dancer's mark at the end of the measure being danced at ``t`` (s)."""
    rows = sorted(show.plan.measures, key=lambda m: m.time_s)
    mt = np.array([m.time_s for m in rows])
    mp = np.array([[m.positions[d][:2] for d in ids] for m in rows])
    k = np.clip(np.searchsorted(mt, t, side="left"), 0, len(rows) - 1)
    return mp[k]


def run(show, ids, times, pos, frames, latency_s: float, mode: str, lost: tuple[float, float] | None = None,
        jitter_s: float = 0.0):
    """Aim errors (m) of every head-dancer pair at every render tick: (pairs, ticks), and the ticks (s).
    ``jitter_s``: each frame arrives up to that much later still (uniform, seeded: a network's jitter)."""
    from rehearse.cues.follow import FollowConfig, FollowSpots, limit_speed, pan_tilt_channels
    from rehearse.cues.looks import load_rig
    from rehearse.stage.plan import sample

    _, heads = load_rig(Path(__file__).resolve().parents[1] / "config" / "devices" / "demo-rig.toml")
    pairs = [(h, d) for h in heads for d in ids]
    copies = [dataclasses.replace(h, name=f"{h.name}/{d}") for h, d in pairs]  # one head per pair
    cfg = FollowConfig(latency_s=0.0 if mode == "no latency comp." else latency_s)
    spots = FollowSpots(copies, ids, cfg, plan=show.plan)
    for c, (_, d) in zip(copies, pairs, strict=True):
        spots.assign(c.name, d)
    start, end = frames[0][0], frames[-1][0]
    ticks = np.arange(start + latency_s, end, 1.0 / RENDER_HZ)
    truth = sample(times, pos, np.zeros(pos.shape[:2]), ticks)[0]  # (T, n, 2)
    marks = marks_at(show, ids, ticks)
    arrivals = np.array([f[0] for f in frames]) + latency_s
    arrivals = np.maximum.accumulate(arrivals + np.random.default_rng(1).uniform(0, jitter_s, len(arrivals)))
    err = np.full((len(pairs), len(ticks)), np.nan)
    last: dict[str, np.ndarray] = {}
    cmd: dict[str, np.ndarray] = {}
    k = 0
    for j, tau in enumerate(ticks):
        while k < len(frames) and arrivals[k] <= tau + 1e-9:
            for d, xy in frames[k][1].items():
                if lost is not None and d == ids[0] and lost[0] <= frames[k][0] < lost[1]:
                    continue  # dancer 1 is not seen in this window
                spots.observe(d, xy, arrivals[k])
                last[d] = np.asarray(xy)
            k += 1
        if mode in ("follow", "no latency comp."):
            cmd = {a.head: a.pan_tilt for a in spots.step(tau, song_s=tau)}
        else:
            for c, (_, d) in zip(copies, pairs, strict=True):
                tgt = last.get(d) if mode == "no prediction" else marks[j, ids.index(d)]
                if tgt is None:
                    continue
                sp = spots.speeds(c.name)
                want = c.aim_points(tgt[None], cmd.get(c.name), sp)[0]
                if np.isnan(want).any():
                    continue
                prev = cmd.get(c.name)
                cmd[c.name] = want if prev is None else limit_speed(prev, want, 1.0 / RENDER_HZ, sp)
        for i, (c, (_, d)) in enumerate(zip(copies, pairs, strict=True)):
            if c.name not in cmd:
                continue
            # the copies share their head's DMX address: each one's pan/tilt channels on their own
            values = pan_tilt_channels(c, cmd[c.name])
            pan_tilt = np.array(c.dmx_to_angles(values))  # what the DMX says, back through the head's geometry
            hit = c.floor_points(pan_tilt[None])[0]
            err[i, j] = np.hypot(*(hit - truth[j, ids.index(d)]))
    return err, ticks


def summary(err: np.ndarray) -> str:
    e = err[~np.isnan(err)]
    return (f"p50 {np.percentile(e, 50):.3f} m  p95 {np.percentile(e, 95):.3f} m  p99 {np.percentile(e, 99):.3f} m  "
            f"max {e.max():.3f} m  ({e.size} samples)")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--fps", type=float, default=30.0, help="tracking rate (default 30 Hz)")
    ap.add_argument("--latency-ms", type=float, default=100.0, help="tracker latency (default 100 ms)")
    ap.add_argument("--seconds", type=float, default=None, help="only the first S seconds of the show")
    ap.add_argument("--jitter-ms", type=float, default=10.0,
                    help="the follow run again with each frame up to this much later still (default 10 ms)")
    a = ap.parse_args()
    show = demo_show()
    ids, times, pos, frames, (n, spent) = tracked(show, a.fps, a.seconds)
    lat = a.latency_ms / 1000
    print(f"demo show: {len(ids)} dancers, {frames[-1][0] - frames[0][0]:.1f} s rendered and tracked at {a.fps:g} Hz "
          f"({n} frames, {spent:.1f} s); tracker latency {a.latency_ms:g} ms; heads mh1, mh2 x {len(ids)} dancers")
    from rehearse.stage.plan import sample

    tr = np.array([[np.hypot(*(np.subtract(xy, sample(times, pos, np.zeros(pos.shape[:2]), t)[0][0, ids.index(d)])))
                    for d, xy in f.items()] for t, f in frames], dtype=object)
    track_err = np.concatenate([np.asarray(x, float) for x in tr])
    print(f"  tracker itself (position at the frame's time): p95 {np.percentile(track_err, 95):.3f} m")
    results = {}
    for mode in ("follow", "no prediction", "no latency comp.", "planned mark"):
        err, _ = run(show, ids, times, pos, frames, lat, mode)
        results[mode] = err
        print(f"  {mode:<17} aim error {summary(err)}")
    if a.jitter_ms > 0:
        err, _ = run(show, ids, times, pos, frames, lat, "follow", jitter_s=a.jitter_ms / 1000)
        print(f"  follow, arrivals jittered 0..{a.jitter_ms:g} ms: aim error {summary(err)}")
    t_lost = frames[0][0] + 0.5 * (frames[-1][0] - frames[0][0])
    err, ticks = run(show, ids, times, pos, frames, lat, "follow", lost=(t_lost, t_lost + 2.0))
    lost_at = t_lost + lat + 0.5  # the last update arrived at t_lost + latency; 500 ms later d1 is lost
    coast = (ticks >= t_lost + lat) & (ticks < lost_at)
    window = (ticks >= lost_at) & (ticks < t_lost + 2.0 + lat)
    d1 = np.arange(err.shape[0]) % len(ids) == 0  # the pairs following dancer 1
    print(f"  d1 unseen for 2 s from {t_lost:.1f} s: predicting on for 500 ms {summary(err[d1][:, coast])}")
    print(f"    then on the plan fallback {summary(err[d1][:, window])}")
    print("    (the rendered dancers are the plan, so the fallback is exact here: this shows the hand-off, not a real "
          "stage's plan error)")
    worst = np.unravel_index(np.nanargmax(results["follow"]), results["follow"].shape)
    print(f"  worst follow moment: {'mh1' if worst[0] < len(ids) else 'mh2'} on {ids[worst[0] % len(ids)]} at "
          f"{ticks[worst[1]]:.1f} s, {results['follow'][worst]:.2f} m")
    p95 = float(np.percentile(results["follow"][~np.isnan(results["follow"])], 95))
    print(f"follow spot p95 aim error {p95:.3f} m (target <= 0.3 m): {'PASS' if p95 <= 0.3 else 'FAIL'}")
    return 0 if p95 <= 0.3 else 1


if __name__ == "__main__":
    sys.exit(main())
