"""Follow spots: the predictor, aim, speed limit, fallback and hand-over with real numbers; the follow cue in
the parser and `cues check`; and `cues run --follow --track psn://` end to end on a real PSN stream."""

from __future__ import annotations

import itertools
import json
import socket
import threading
import time

import numpy as np
import pytest

from rehearse.cli import main
from rehearse.cues import CueError
from rehearse.cues.checks import check_cue_list
from rehearse.cues.follow import (
    DEFAULT_PAN_SPEED_DEG_S,
    DEFAULT_TILT_SPEED_DEG_S,
    FollowConfig,
    FollowSpots,
    PsnFeed,
    alpha_beta,
    alpha_beta_step,
    benedict_bordner,
    limit_speed,
    pan_tilt_channels,
    parse_follow,
    predict,
)
from rehearse.cues.headless import DEMO_RIG
from rehearse.cues.looks import load_rig
from rehearse.drivers.floor import MovingHead
from rehearse.drivers.psn import DEFAULT_GROUP, Packet, PsnSender, Tracker
from rehearse.music.timeline import TempoMap
from rehearse.show.cues import FollowAction, cue_to_json, cues_from_json, parse_cue
from rehearse.show.document import new_show, save_show
from rehearse.show.plan import StoredPlan
from tests.drivers.peers import free_port


@pytest.fixture(scope="module")
def heads():
    return {h.name: h for h in load_rig(DEMO_RIG)[1]}


def one_dancer_plan() -> dict:
    """d1 walks from (-2, 2) to (2, 2) over song seconds 0..4 (10 samples a second)."""
    t = np.arange(41) / 10
    return {"dancers": ["d1"], "fps": 10.0, "t0_s": 0.0, "measures": [], "warnings": [],
            "frames": {"d1": [[-2.0 + x, 2.0, 0.0] for x in t]}}


# -- predictor ------------------------------------------------------------------------------


def test_alpha_beta_step_numbers() -> None:
    x, v = alpha_beta_step(np.array([0.0, 0.0]), np.array([1.0, 0.0]), 0.1, np.array([0.2, 0.0]), 0.5, 1 / 6)
    # predicted 0.1, residual 0.1: x = 0.1 + 0.5 * 0.1, v = 1 + (1/6) * 0.1 / 0.1
    assert x == pytest.approx([0.15, 0.0]) and v == pytest.approx([1 + 1 / 6, 0.0])
    assert benedict_bordner(0.5) == pytest.approx(1 / 6)


def test_alpha_beta_locks_on_to_a_constant_velocity_and_coasts_through_gaps() -> None:
    t = np.arange(60) / 30
    z = np.stack([np.stack([1.5 * t, 2.0 - 0.5 * t], -1), np.stack([np.zeros_like(t), 3 + 0 * t], -1)], 1)
    z[30:35, 1] = np.nan  # dancer 2 unseen for 5 frames
    x, v = alpha_beta(t, z)
    assert v[-1, 0] == pytest.approx([1.5, -0.5], abs=1e-3) and x[-1, 0] == pytest.approx(z[-1, 0], abs=1e-3)
    assert v[-1, 1] == pytest.approx([0, 0], abs=1e-9) and x[32, 1] == pytest.approx([0, 3])


def test_prediction_over_the_latency_aims_where_the_dancer_is_now() -> None:
    """A dancer walking at 1.2 m/s, tracked at 30 Hz, each sample received 100 ms after its time: the
    prediction lands on the true position; the last sample alone is 12 cm behind."""
    spots = FollowSpots([], ["d1"], FollowConfig(latency_s=0.1))
    true = lambda t: np.array([-3.0 + 1.2 * t, 2.0])  # noqa: E731
    for k in range(60):
        spots.observe("d1", true(k / 30), k / 30 + 0.1)
    now = 59 / 30 + 0.1 + 0.02  # between two samples, 20 ms after the last arrived
    tgt, mode = spots.target("d1", now, None)
    assert mode == "track" and np.hypot(*(tgt - true(now))) < 0.002
    assert np.hypot(*(true(59 / 30) - true(now))) == pytest.approx(0.144)  # what no prediction would miss by
    assert predict(np.array([0.0, 0.0]), np.array([1.0, 2.0]), 5.0, 0.6) == pytest.approx([0.6, 1.2])  # capped


# -- aim, inverse, speed limit --------------------------------------------------------------


def test_aim_matches_the_head_and_floor_hit_inverts_it(heads) -> None:
    rng = np.random.default_rng(3)
    pts = np.stack([rng.uniform(-6, 6, 200), rng.uniform(0, 8, 200)], -1)
    for h in heads.values():
        got = h.aim_points(pts)
        assert got == pytest.approx(np.array([h.aim(*p) for p in pts]), abs=1e-9)
        assert h.floor_points(got) == pytest.approx(pts, abs=1e-9)
        back = np.array(h.dmx_to_angles(pan_tilt_channels(h, got[0])))  # 16-bit DMX: well under a cm on the floor
        assert np.hypot(*(h.floor_points(back[None])[0] - pts[0])) < 0.005


def test_aim_takes_the_solution_the_head_reaches_soonest() -> None:
    h = MovingHead("mh", 1, (0.0, 4.0, 6.0), pan_range_deg=540, tilt_range_deg=270)
    p, t = h.aim(3.0, 2.0)  # the smallest pan
    near = h.aim_points(np.array([[3.0, 2.0]]), prev=np.array([p - 340.0, -t]))[0]
    assert near == pytest.approx([p - 360.0, t]) or near == pytest.approx([p - 180.0, -t])
    assert abs(near[0] - (p - 340)) <= 180  # never the 340° swing back to the smallest pan
    assert h.floor_points(near[None])[0] == pytest.approx([3.0, 2.0])


def test_speed_limit_per_axis() -> None:
    got = limit_speed(np.array([0.0, 10.0]), np.array([90.0, -30.0]), 0.1, (180.0, 120.0))
    assert got == pytest.approx([18.0, -2.0])
    assert limit_speed(np.array([0.0, 0.0]), np.array([1.0, -1.0]), 0.1, (180.0, 120.0)) == pytest.approx([1, -1])


def test_a_head_moves_no_faster_than_its_limit_and_gets_there(heads) -> None:
    """Handed from a dancer downstage left to one upstage right, mh1's pan and tilt steps stay within
    180°/s and 120°/s of 44 Hz frames, and it lands on the new dancer."""
    spots = FollowSpots([heads["mh1"]], ["d1", "d2"])
    spots.assign("mh1", "d1")
    for k in range(200):
        spots.observe("d1", (4.0, 1.0), k / 30)
        spots.observe("d2", (-5.0, 7.0), k / 30)
    first = spots.step(0.0)[0].pan_tilt
    spots.assign("mh1", "d2")
    path = [first] + [spots.step(k / 44)[0].pan_tilt for k in range(1, 150)]
    steps = np.abs(np.diff(path, axis=0))
    assert steps[:, 0].max() <= DEFAULT_PAN_SPEED_DEG_S / 44 + 1e-9 and steps[:, 1].max() <= DEFAULT_TILT_SPEED_DEG_S / 44 + 1e-9
    assert steps[:, 0].max() == pytest.approx(DEFAULT_PAN_SPEED_DEG_S / 44)  # it did go at full speed
    assert heads["mh1"].floor_points(path[-1][None])[0] == pytest.approx([-5.0, 7.0], abs=1e-6)
    assert heads["mh1"].floor_points(first[None])[0] == pytest.approx([4.0, 1.0], abs=1e-6)


# -- fallback and hand-over ----------------------------------------------------------------


def test_a_lost_dancer_falls_back_to_the_plan_and_is_taken_back(heads) -> None:
    spots = FollowSpots([heads["mh1"]], ["d1"], FollowConfig(latency_s=0.1, lost_s=0.5), plan=one_dancer_plan())
    spots.assign("mh1", "d1")
    spots.observe("d1", (0.5, 4.0), 10.0)  # off the plan: tracking says (0.5, 4)
    assert spots.target("d1", 10.3, 1.0)[1] == "track"
    spots.step(10.3, 1.0)
    tgt, mode = spots.target("d1", 10.51, 1.0)  # 510 ms without an update: lost
    assert mode == "plan" and tgt == pytest.approx([-1.0, 2.0])  # the plan at song 1 s
    for k in range(1, 200):  # the head travels to the plan at its speed limit
        a = spots.step(10.3 + k / 44, 1.0)[0]
    assert a.mode == "plan" and heads["mh1"].floor_points(a.pan_tilt[None])[0] == pytest.approx([-1.0, 2.0], abs=1e-6)
    spots.observe("d1", (1.0, 4.0), 20.0)  # seen again: a fresh start, no velocity from before
    assert spots.target("d1", 20.05, 1.0) == (pytest.approx([1.0, 4.0]), "track")
    spots.step(20.05, 1.0)
    assert spots.changes == [("mh1", "d1", "track"), ("mh1", "d1", "plan"), ("mh1", "d1", "track")]
    assert spots.no_plan is None
    no_plan = FollowSpots([heads["mh1"]], ["d1"])
    no_plan.assign("mh1", "d1")
    assert no_plan.target("d1", 1.0, 1.0) == (None, "hold") and no_plan.step(1.0, 1.0) == []  # nothing to aim at
    # said, not silent: without planned positions a lost dancer's spot only holds, and the fix is named
    assert no_plan.no_plan.startswith("the show has no stored plan") and "rehearse plan SHOW --write" in no_plan.no_plan
    unsampled = {k: v for k, v in one_dancer_plan().items() if k != "frames"}  # `rehearse plan --json` output
    assert FollowSpots([heads["mh1"]], ["d1"], plan=unsampled).no_plan.startswith("the show's plan holds no samples")


def test_hand_over_and_release_and_unknown_names(heads) -> None:
    spots = FollowSpots(list(heads.values()), ["d3", "d5"])
    spots.assign("mh1", "d3")
    spots.assign("mh2", "d3")
    spots.assign("mh1", "d5")
    assert spots.assigned == {"mh1": "d5", "mh2": "d3"}
    spots.assign("mh2", "")
    assert spots.assigned == {"mh1": "d5"}
    with pytest.raises(CueError, match="'mh9' is not a moving head of the rig"):
        spots.assign("mh9", "d3")
    with pytest.raises(CueError, match="'d7' is not a dancer of the show"):
        spots.assign("mh1", "d7")
    with pytest.raises(CueError, match=r"latency -0.1 s \(0..5\)"):
        FollowConfig(latency_s=-0.1)
    with pytest.raises(CueError, match="lost after nan s"):
        FollowConfig(lost_s=float("nan"))
    assert parse_follow(["mh1=d3", " mh2 = d5 "]) == [("mh1", "d3"), ("mh2", "d5")]
    with pytest.raises(CueError, match="HEAD=DANCER"):
        parse_follow(["mh1"])


def test_psn_trackers_become_dancers_by_name_or_number() -> None:
    spots = FollowSpots([], ["d1", "d2", "d3"])
    feed = PsnFeed(spots)
    feed(Packet("data", 0, (2, 0), 0, 1, [Tracker(1, pos=(1.0, 2.0, 0.0), status=1.0),
                                          Tracker(501, pos=(5.0, 5.0, 0.0), status=1.0),  # d2's plan
                                          Tracker(2, pos=(3.0, 3.0, 0.0), status=0.2)]), 1.0)  # coasting
    assert set(spots._state) == {"d2"} and spots._state["d2"].x == pytest.approx([1.0, 2.0])
    feed(Packet("info", 0, (2, 0), 0, 1, names={7: "d3", 8: "d3 (plan)"}), 1.1)
    feed(Packet("data", 0, (2, 0), 1, 1, [Tracker(7, pos=(0.5, 0.5, 0.0)), Tracker(8, pos=(9.0, 9.0, 0.0))]), 1.2)
    assert spots._state["d3"].x == pytest.approx([0.5, 0.5])


# -- the follow cue ----------------------------------------------------------------------------


def test_follow_action_parses_and_round_trips() -> None:
    cue = parse_cue({"number": "3", "actions": [{"type": "follow", "head": "mh1", "dancer": "d5"}]})
    assert cue.actions == (FollowAction("mh1", "d5"),)
    assert cue_to_json(cue)["actions"] == [{"type": "follow", "head": "mh1", "dancer": "d5"}]
    with pytest.raises(CueError, match=r"\$.cues\[0\].actions\[0\].head: is missing"):
        parse_cue({"number": "3", "actions": [{"type": "follow", "dancer": "d5"}]})
    with pytest.raises(CueError, match=r"actions\[0\].group: unknown field"):
        parse_cue({"number": "3", "actions": [{"type": "follow", "head": "mh1", "group": "all"}]})


def test_check_refuses_an_unknown_head_or_dancer(heads) -> None:
    cues = [{"number": "1", "actions": [{"type": "follow", "head": "mh1", "dancer": "d2"}]},
            {"number": "2", "actions": [{"type": "follow", "head": "mh3", "dancer": "d2"}]},
            {"number": "3", "actions": [{"type": "follow", "head": "mh2", "dancer": "d22"}]},
            {"number": "4", "actions": [{"type": "follow", "head": "mh2", "dancer": ""}]}]
    problems = check_cue_list(cues, heads=list(heads.values()), dancers=["d1", "d2"])
    assert [(p.cue, p.field) for p in problems] == [("2", "$.cues[1].actions[0].head"),
                                                    ("3", "$.cues[2].actions[0].dancer")]
    assert "did you mean 'mh2' or 'mh1'?" in problems[0].fix and "'d22' is not a dancer" in problems[1].problem
    assert [p.field for p in check_cue_list(cues[:1], heads=[], dancers=["d2"])] == ["$.cues[0].actions[0].head"]


def test_cues_check_cli_names_the_unknown_dancer(tmp_path, capsys) -> None:
    show = new_show(TempoMap.constant(120, measures=4), 4, "follow check")
    show.cues = cues_from_json([{"number": "1", "actions": [{"type": "follow", "head": "mh1", "dancer": "d9"}]}])
    save_show(show, tmp_path / "show.json")
    assert main(["cues", "check", str(tmp_path / "show.json"), "--rig", str(DEMO_RIG)]) == 2
    assert "$.cues[0].actions[0].dancer" in capsys.readouterr().err
    show.cues = cues_from_json([{"number": "1", "actions": [{"type": "follow", "head": "mh1", "dancer": "d4"}]}])
    save_show(show, tmp_path / "show.json")
    assert main(["cues", "check", str(tmp_path / "show.json"), "--rig", str(DEMO_RIG)]) == 0


# -- end to end: a PSN stream on loopback -> the head's DMX ------------------------------------------


def _multicast_on_loopback() -> bool:
    rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM, socket.IPPROTO_UDP)
    try:
        rx.bind((DEFAULT_GROUP, 0))
        rx.setsockopt(socket.IPPROTO_IP, socket.IP_ADD_MEMBERSHIP,
                      socket.inet_aton(DEFAULT_GROUP) + socket.inet_aton("127.0.0.1"))
        return True
    except OSError:
        return False
    finally:
        rx.close()


def test_cues_run_follows_a_dancer_from_a_psn_stream_and_hands_over(tmp_path, heads) -> None:
    """`cues run --headless --follow mh1=d3 --track psn://...` with PsnSender on loopback: mh1's pan/tilt
    channels in the DMX trace aim at d3 where the stream says d3 is, follow d3 when d3 moves, and go to
    d5 when cue 2 hands the spot over."""
    if not _multicast_on_loopback():
        pytest.skip("no multicast on loopback here")
    show = new_show(TempoMap.constant(120, measures=8), 8, "follow e2e")
    show.cues = cues_from_json([{"number": "1", "actions": [{"type": "look", "fixtures": {"mh1": {"intensity": 1.0}}}]},
                 {"number": "2", "actions": [{"type": "follow", "head": "mh1", "dancer": "d5"}]},
                 {"number": "3", "label": "the run goes on a while after the hand-over"}])
    save_show(show, tmp_path / "show.json")
    port = free_port()
    a, b, c = (-1.0, 3.0), (1.5, 2.0), (2.0, 5.0)
    where = {"d3": a, "d5": c}
    log, trace = tmp_path / "log.jsonl", tmp_path / "trace.jsonl"
    done = threading.Event()
    result: list[int] = []

    def run() -> None:
        try:
            result.append(main(["cues", "run", str(tmp_path / "show.json"), "--headless", "--rig", str(DEMO_RIG),
                                "--out", "dmx=sim", "--follow", "mh1=d3",
                                "--track", f"psn://{DEFAULT_GROUP}:{port}?interface=127.0.0.1",
                                "--go-after", "4", "--log", str(log), "--trace", str(trace)]))
        finally:
            done.set()

    def tracking(mode: str) -> bool:
        lines = log.read_text().splitlines() if log.exists() else []
        return any(json.loads(x).get("event") == "follow" and json.loads(x).get("mode") == mode for x in lines)

    threading.Thread(target=run, daemon=True).start()
    with PsnSender("test tracker", port=port, interface="127.0.0.1") as tx:
        k = 0
        deadline = time.monotonic() + 60
        while not done.is_set() and time.monotonic() < deadline:
            if where["d3"] == a and tracking("track"):
                where["d3"] = b  # the head has d3 at A: now d3 walks to B
            tx.send([Tracker(2, pos=(*where["d3"], 0.0), status=1.0), Tracker(4, pos=(*where["d5"], 0.0), status=1.0)],
                    k * 33_333, names={2: "d3", 4: "d5"})
            k += 1
            done.wait(1 / 30)
    assert result == [0]
    mh1 = heads["mh1"]
    hits = []
    for line in trace.read_text().splitlines():
        ch = {int(k): v for k, v in json.loads(line)["channels"].items()}
        values = {n: ch.get(n, 0) for n in range(101, 105)}
        if any(values.values()):
            hits.append(mh1.floor_points(np.array([mh1.dmx_to_angles(values)]))[0])
    near = [next((i for i, h in enumerate(hits) if np.hypot(*(h - p)) < 0.03), None) for p in (a, b, c)]
    assert None not in near and near[0] < near[1] < near[2], near  # A, then B, then (handed over) C
    assert np.hypot(*(hits[-1] - c)) < 0.01  # and it stays on d5
    events = [json.loads(x) for x in log.read_text().splitlines()]
    assert any(e["event"] == "fire" and e["number"] == "2" and e["actions"] == ["follow mh1 -> d5 (the show has no stored plan: a spot that loses its dancer holds its "
               "last aim; store one with `rehearse plan SHOW --write`)"] for e in events)


def test_a_camera_source_tracks_marked_dancers_into_the_follow(tmp_path) -> None:
    """camera:VIDEO with --calib: the frames go through the tracking pipeline `rehearse track` uses (ArUco
    markers, the floor calibration, the Kalman tracker) and each dancer's position reaches the follow."""
    pytest.importorskip("cv2")
    from rehearse.cues.follow import open_source
    from rehearse.track.synthetic import Render, calibration_for, render_plan, write_video

    t = np.arange(31) / 30
    pos = np.stack([np.stack([-1.0 + t, 2.0 + 0 * t], -1), np.stack([1.0 + 0 * t, 5.0 - t], -1)], 1)  # (T, 2, 2)
    r = Render(fps=30.0)
    truth = write_video(tmp_path / "cam.avi", render_plan(t, pos, np.zeros((31, 2)), r=r), r.fps, r.size)
    calibration_for(r.homography(), r.size).save(tmp_path / "calib.toml")
    spots = FollowSpots([], ["d1", "d2"])
    frame_no = itertools.count(1)  # the file plays faster than real time: each frame "arrives" 1/30 s on
    feed = open_source(f"camera:{tmp_path / 'cam.avi'}", spots, str(tmp_path / "calib.toml"),
                       clock=lambda: next(frame_no) / 30)
    feed._thread.join(60)  # a file plays to its end, then the thread stops
    feed.close()
    assert feed.error is None and feed.frames == 31
    for k, d in enumerate(["d1", "d2"]):
        assert spots._state[d].x == pytest.approx(truth[-1, k], abs=0.02)
    with pytest.raises(CueError, match="--calib"):
        open_source("camera:0", spots)
    with pytest.raises(CueError, match="psn://GROUP:PORT or camera:SOURCE"):
        open_source("udp://x", spots)


def test_cues_run_follows_a_dancer_on_camera_with_the_calibration_on_stdin(tmp_path, heads) -> None:
    """`cues run --track camera:VIDEO --calib -`: a still overhead video of two marked dancers; mh1 ends up on
    d1 where the camera sees them."""
    pytest.importorskip("cv2")
    import subprocess
    import sys

    from rehearse.track.synthetic import Render, calibration_for, render_plan, write_video

    r = Render(fps=30.0)
    pos = np.tile(np.array([[1.0, 3.0], [-1.0, 5.0]]), (15, 1, 1))
    write_video(tmp_path / "cam.avi", render_plan(np.arange(15) / 30, pos, np.zeros((15, 2)), r=r), r.fps, r.size)
    calibration_for(r.homography(), r.size).save(tmp_path / "calib.toml")
    show = new_show(TempoMap.constant(120, measures=8), 2, "camera follow")
    show.cues = cues_from_json([{"number": "1"}, {"number": "2"}])
    save_show(show, tmp_path / "show.json")
    run = subprocess.run([sys.executable, "-m", "rehearse", "cues", "run", str(tmp_path / "show.json"), "--headless",
                          "--rig", str(DEMO_RIG), "--out", "dmx=sim", "--follow", "mh1=d1",
                          # the head holds its last aim once the clip ends (no plan to fall back to), so a long run
                          # only gives a busy machine time to start the camera thread and track the clip
                          "--track", f"camera:{tmp_path / 'cam.avi'}", "--calib", "-", "--go-after", "4",
                          "--trace", str(tmp_path / "trace.jsonl")],
                         input=(tmp_path / "calib.toml").read_bytes(), capture_output=True, timeout=120, cwd=tmp_path)
    assert run.returncode == 0, run.stderr.decode()
    last = json.loads((tmp_path / "trace.jsonl").read_text().splitlines()[-1])["channels"]
    mh1 = heads["mh1"]
    pan_tilt = mh1.dmx_to_angles({n: int(last.get(str(n), 0)) for n in range(101, 105)})
    assert mh1.floor_points(np.array([pan_tilt]))[0] == pytest.approx([1.0, 3.0], abs=0.03)


def test_a_follow_cue_without_tracking_follows_the_plan(tmp_path, heads) -> None:
    """No --track: a follow cue still aims the head, at the dancer's planned position as the song plays
    (d1 walks along y = 2 m from x = -2 to 2 over the first 4 s)."""
    show = new_show(TempoMap.constant(120, measures=8), 1, "plan follow")
    show.plan = StoredPlan.from_json(one_dancer_plan())
    show.cues = cues_from_json([{"number": "1", "actions": [{"type": "follow", "head": "mh1", "dancer": "d1"}]}, {"number": "2"}])
    save_show(show, tmp_path / "show.json")
    log, trace = tmp_path / "log.jsonl", tmp_path / "trace.jsonl"
    assert main(["cues", "run", str(tmp_path / "show.json"), "--headless", "--rig", str(DEMO_RIG), "--out", "dmx=sim",
                 "--go-after", "2", "--log", str(log), "--trace", str(trace)]) == 0
    mh1 = heads["mh1"]
    hits = np.array([mh1.floor_points(np.array([mh1.dmx_to_angles({n: int(ch.get(str(n), 0)) for n in range(101, 105)})]))[0]
                     for ch in (json.loads(x)["channels"] for x in trace.read_text().splitlines())
                     if any(str(n) in ch for n in range(101, 105))])
    assert len(hits) > 20 and np.abs(hits[:, 1] - 2.0).max() < 0.03  # always on the dancer's line
    assert hits[-1, 0] - hits[0, 0] > 1.0 and np.all(np.diff(hits[:, 0]) > -1e-3)  # walking stage left with them
    assert {"event": "follow", "head": "mh1", "dancer": "d1", "mode": "plan"}.items() <= next(
        e for e in map(json.loads, log.read_text().splitlines()) if e["event"] == "follow").items()
