"""`compare` on a rehearsal video stamped with the show clock: each dancer's lag within 1/8 beat of the truth,
no worse than --offset auto on the same frames without their stamps."""

from __future__ import annotations

import json

import numpy as np
import pytest

from rehearse.cli import main
from rehearse.commands.compare import _offset
from rehearse.cues.clocks import InternalClock
from rehearse.cues.video import ShowVideo
from rehearse.drivers.camera import Camera
from rehearse.drivers.sim_camera import SimCamera
from rehearse.footage import read_footage
from rehearse.music.timeline import TempoMap
from rehearse.show.document import new_show, save_show
from rehearse.show.plan import StoredPlan
from rehearse.stage.plan import plan_from_json
from rehearse.track.compare import Track, compare, estimate_offset, read_tracked_csv, tracked_on_show_clock
from rehearse.track.synthetic import Render, _marker_bits, calibration_for, empty_stage, render_frame, sample_plan

from .plans import crossing_plan, with_measures

BPM = 120
BEAT_S = 60 / BPM
LAGS = {"d1": 0.0, "d2": 0.2, "d3": 0.12, "d4": 0.25}  # s behind the plan: the cast runs late, on average 0.14 s
LATENCY_S, JITTER_S = 0.1, 0.01


@pytest.fixture(scope="module")
def rehearsal(tmp_path_factory):
    """Four dancers (one on time, three late) filmed by a simulated overhead camera 100 ms late (+ up to
    10 ms jitter) during a run of the show clock, recorded as show-clock footage; then `rehearse track`."""
    d = tmp_path_factory.mktemp("stamps")
    plan = with_measures(crossing_plan(n=4, seconds=3.0), 0.5) | {"warnings": []}
    show = new_show(TempoMap.constant(BPM, measures=2), dancers=4)
    show.plan = StoredPlan.from_json(plan)
    save_show(show, d / "show.json")
    ids, t, pos, fac = plan_from_json(plan)
    r = Render(fps=15.0)  # 15 frames a second: the simulated camera draws 720p in real time on a busy machine
    H, base, bits = r.homography(), empty_stage(r), _marker_bits(len(ids))
    calibration_for(H, r.size).save(d / "calib.toml")
    clock = InternalClock()
    lags = np.array([LAGS[k] for k in ids])

    def stage_at(mono: float) -> np.ndarray:  # the dancers where they really were at that instant
        s = clock.now(mono)
        p, f = zip(*(sample_plan(np.array([s - lag]), t, pos[:, j:j + 1], fac[:, j:j + 1])
                     for j, lag in enumerate(lags)), strict=True)
        return render_frame(base, H, np.concatenate(p, 1)[0], np.concatenate(f, 1)[0], bits, r)

    clock.locate(-0.2)  # the camera starts just before the music
    clock.start()
    sim = SimCamera(stage_at, r.fps, LATENCY_S, JITTER_S, frames=int(3.1 * r.fps), seed=1)
    video = ShowVideo(Camera("sim", capture=sim), d / "video", clock, latency_s=LATENCY_S + JITTER_S / 2,
                      latency_from="as calibrated").start()
    assert video.wait_ended(30.0)
    stats = video.stop()
    # frames the encoder could not keep up with on a loaded machine are dropped and counted, never mis-stamped
    assert stats.frames + stats.late == len(sim.truth) and stats.frames >= 0.9 * len(sim.truth) and not stats.error
    assert main(["track", str(d / "video"), "--calib", str(d / "calib.toml"), "--show", str(d / "show.json"),
                 "-o", str(d / "tracked.csv"), "--quiet"]) == 0
    return d, plan


def test_track_writes_show_time_and_compare_uses_the_stamps(rehearsal, capsys) -> None:
    d, plan = rehearsal
    assert (d / "tracked.csv").read_text().startswith("show_s,id,x,y,confidence\n")
    assert tracked_on_show_clock(d / "tracked.csv")
    assert main(["compare", str(d / "show.json"), str(d / "tracked.csv"), "-o", str(d / "report")]) == 0
    cap = capsys.readouterr()
    assert "timing: the video's show-clock stamps" in cap.err and "timing: the video's show-clock stamps" in cap.out
    res = json.loads((d / "report" / "compare.json").read_text())
    assert res["settings"]["timing"] == "stamps" and res["settings"]["offset_s"] == 0
    err = {k: res["dancers"][k]["lag_s"] - LAGS[k] for k in LAGS}
    assert max(map(abs, err.values())) <= BEAT_S / 8, err


def test_stamps_are_no_worse_than_offset_auto(rehearsal) -> None:
    """The same frames as a video from elsewhere (its own time from its start): --offset auto lays the cast's
    average over the plan, so a cast that runs late looks on time; the stamps keep who was late by how much."""
    d, plan = rehearsal
    stamped = read_tracked_csv(d / "tracked.csv")
    times = read_footage(d / "video").times_s
    start = times[0]  # what the show clock said at the video's first frame: unknown to a video from elsewhere
    unstamped = {k: Track(np.searchsorted(times, v.times - 1e-7) / 15.0, v.xy) for k, v in stamped.items()}
    offset, _ = estimate_offset(plan, unstamped)
    by_stamps = compare(plan, stamped, timing="stamps")["dancers"]
    by_auto = compare(plan, unstamped, offset_s=offset, timing="auto")["dancers"]
    e_stamps = np.array([by_stamps[k]["lag_s"] - LAGS[k] for k in LAGS])
    e_auto = np.array([by_auto[k]["lag_s"] - LAGS[k] for k in LAGS])
    assert np.abs(e_stamps).max() <= BEAT_S / 8 and np.abs(e_stamps).max() <= np.abs(e_auto).max()
    # auto takes the late cast's average as the video's start: its lags are off by about that average
    assert abs(offset - start) > 0.05 and np.abs(e_auto).max() > BEAT_S / 8


def test_the_timing_said() -> None:
    plan = with_measures(crossing_plan(n=2, seconds=2.0), 0.5)
    ids, t, pos, _ = plan_from_json(plan)
    tracks = {k: Track(t, pos[:, j]) for j, k in enumerate(ids)}
    assert _offset(None, plan, tracks, stamped=True)[1:] == ("stamps", "timing: the video's show-clock stamps")
    assert _offset(None, plan, tracks)[:2] == (0.0, "offset")
    assert "on top of the rows' show-clock stamps" in _offset("0.5", plan, tracks, stamped=True)[2]
    v, kind, said = _offset("auto", plan, tracks, stamped=True)
    assert kind == "auto" and abs(v) < 0.05 and "stamps are not used" in said
