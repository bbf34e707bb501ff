"""`rehearse track --live` (per-measure deltas on the music clock) and `--psn` (PosiStageNet out) on a video file."""

from __future__ import annotations

import re
import socket

import numpy as np
import pytest

from rehearse.cli import main
from rehearse.drivers.psn import DEFAULT_GROUP, decode
from rehearse.music.timeline import TempoMap
from rehearse.show.document import new_show, save_show
from rehearse.show.plan import StoredPlan
from rehearse.stage.plan import plan_from_json
from rehearse.track.live import LiveComparer
from rehearse.track.synthetic import Render, calibration_for, render_plan, write_video
from rehearse.track.tracking import TrackPoint

from .plans import crossing_plan, with_measures


@pytest.fixture(scope="module")
def plan() -> dict:
    return with_measures(crossing_plan(), 0.5) | {"warnings": []}


def _points(plan: dict, t: float, delay: dict[str, float]) -> list[TrackPoint]:
    ids, times, pos, _ = plan_from_json(plan)
    return [TrackPoint(t, d, float(np.interp(t - delay.get(d, 0), times, pos[:, j, 0])),
                       float(np.interp(t - delay.get(d, 0), times, pos[:, j, 1])), 1.0) for j, d in enumerate(ids)]


def test_live_lines_on_time_and_late_arrivals(plan) -> None:
    live = LiveComparer(plan)
    lines = [ln for f in range(121) for ln in live.update(f / 30, _points(plan, f / 30, {"d2": 0.4}))]
    heads = [ln for ln in lines if ln.startswith("m")]
    assert [h.split()[0] for h in heads] == [f"m{m['index']}" for m in plan["measures"]]
    assert heads[0].startswith("m0 0:00.00") and "d1 0 cm" in heads[0]
    assert all(" OFF" not in h.split("d2")[0] for h in heads)  # d1 is on every mark
    off = [h.split()[0] for h in heads if re.search(r"d2 \d+ cm OFF", h)]
    late = [ln for ln in lines if ln.startswith("  d2 on the")]
    assert off and len(late) == len(off)  # d2, 0.4 s behind, reaches each missed mark later
    for ln in late:
        s = float(re.search(r"mark ([\d.]+) s after", ln).group(1))
        assert 0.0 < s <= 0.4 + 1e-6


def test_live_reports_a_mark_never_reached(plan) -> None:
    live = LiveComparer(plan)
    far = [p if p.id != "d3" else TrackPoint(p.time, "d3", 20.0, 20.0, 1.0) for p in _points(plan, 0.0, {})]
    out = live.update(0.0, far) + live.update(0.5, far)
    assert "d3 " in out[0] and "OFF" in out[0]
    assert out[1].startswith("m1 ") and "never reached their previous mark: d3" in out[1]


def test_live_reports_the_first_measure_when_frames_straddle_it(plan) -> None:
    """A first frame just before m0 and the next one 0.3 s later (a slow camera): m0 is still reported."""
    live = LiveComparer(plan, offset_s=-0.05)
    assert live.update(0.0, _points(plan, 0.0, {})) == []
    heads = [ln.split()[0] for ln in live.update(0.3, _points(plan, 0.25, {}))]
    assert heads == ["m0"]


@pytest.fixture(scope="module")
def clip(tmp_path_factory, plan):
    d = tmp_path_factory.mktemp("live")
    ids, times, pos, fac = plan_from_json(plan)
    r = Render()
    truth = write_video(d / "v.mp4", render_plan(times, pos, fac, duration=1.6, r=r), r.fps, r.size)
    calibration_for(r.homography(), r.size).save(d / "calib.toml")
    show = new_show(TempoMap.constant(120, measures=2), dancers=len(ids))
    show.plan = StoredPlan.from_json(plan)
    save_show(show, d / "show.json")
    return d, ids, truth


def test_live_command_on_a_video_file(clip, capsys) -> None:
    d, ids, _ = clip
    assert main(["track", str(d / "v.mp4"), "--calib", str(d / "calib.toml"), "--show", str(d / "show.json"),
                 "--live"]) == 0
    out = capsys.readouterr().out.splitlines()
    assert [ln.split()[0] for ln in out] == ["m0", "m1", "m2", "m3"]  # measure ends at 0, 0.5, 1.0, 1.5 s
    for ln in out:
        cm = [int(v) for v in re.findall(r"d\d (\d+) cm", ln)]
        assert len(cm) == len(ids) and max(cm) <= 5, ln  # markers on synthetic video: on every mark


def test_live_needs_a_show(clip, capsys) -> None:
    d, _, _ = clip
    assert main(["track", str(d / "v.mp4"), "--calib", str(d / "calib.toml"), "--live"]) == 2
    assert "--show" in capsys.readouterr().err
    # --marks without --live is refused before --psn opens its socket (nothing is tracked or sent)
    assert main(["track", str(d / "v.mp4"), "--calib", str(d / "calib.toml"), "--show", str(d / "show.json"),
                 "--psn", "--marks", "sim", "-o", str(d / "never.csv")]) == 2
    assert "add --live" in capsys.readouterr().err and not (d / "never.csv").exists()


def test_psn_out_of_tracked_and_planned_positions(clip, capsys) -> None:
    d, ids, truth = clip
    rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM, socket.IPPROTO_UDP)
    rx.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    rx.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4 << 20)
    rx.bind((DEFAULT_GROUP, 0))
    try:
        rx.setsockopt(socket.IPPROTO_IP, socket.IP_ADD_MEMBERSHIP,
                      socket.inet_aton(DEFAULT_GROUP) + socket.inet_aton("127.0.0.1"))
    except OSError as exc:
        pytest.skip(f"no multicast on loopback here: {exc}")
    port = rx.getsockname()[1]
    assert main(["track", str(d / "v.mp4"), "--calib", str(d / "calib.toml"), "--show", str(d / "show.json"),
                 "--psn", f"{DEFAULT_GROUP}:{port}", "--psn-interface", "127.0.0.1", "-o", str(d / "t.csv"),
                 "--quiet"]) == 0, capsys.readouterr().err
    rx.settimeout(0.5)
    packets = []
    try:
        while True:
            packets.append(decode(rx.recv(2048)))
    except TimeoutError:
        pass
    rx.close()
    data = [p for p in packets if p.kind == "data"]
    info = [p for p in packets if p.kind == "info"]
    assert len(data) == len(truth) and [p.frame_id for p in data] == [k % 256 for k in range(len(truth))]
    assert info and info[0].names[0] == ids[0] and info[0].names[500] == f"{ids[0]} (plan)"
    last = {t.id: t for t in data[-1].trackers}
    assert set(last) == set(range(len(ids))) | {500 + i for i in range(len(ids))}
    for i in range(len(ids)):
        np.testing.assert_allclose(last[i].pos[:2], truth[-1][i], atol=0.03)  # tracked
        np.testing.assert_allclose(last[500 + i].pos[:2], truth[-1][i], atol=1e-4)  # planned at that time
        assert last[i].pos[2] == 0.0 and last[i].status == pytest.approx(1.0)
    assert data[-1].timestamp_us == pytest.approx((len(truth) - 1) / 30 * 1e6, abs=2e3)


def test_live_corrections(plan) -> None:
    live = LiveComparer(plan)
    far = [p if p.id != "d3" else TrackPoint(p.time, "d3", 20.0, 20.0, 1.0) for p in _points(plan, 0.0, {})]
    live.update(0.0, far)
    mark0 = plan["measures"][0]["positions"]["d3"][:2]
    assert live.corrections == [("show", "d3", pytest.approx(tuple(mark0)))]
    live.corrections.clear()
    live.update(0.1, _points(plan, 0.0, {}))  # d3 steps onto the m0 mark
    assert live.corrections == [("clear", "d3", None)]


@pytest.mark.peer
def test_live_lights_late_dancers_marks_on_the_spike_floor(clip, tmp_path, capsys) -> None:
    """--live --marks through a socat pty to the spike-mark board: late dancers' marks lit, then cleared."""
    from rehearse.drivers.sim import SimSpikeDevice
    from tests.conftest import require_program
    from tests.drivers.peers import PtyPair

    require_program("socat")
    d, ids, _ = clip
    pty = PtyPair(tmp_path).start()
    dev = SimSpikeDevice(pty.b).start()
    try:
        # the video starts 0.3 s into the show: every dancer runs 0.3 s behind their plan
        assert main(["track", str(d / "v.mp4"), "--calib", str(d / "calib.toml"), "--show", str(d / "show.json"),
                     "--live", "--offset", "0.3", "--marks", pty.a]) == 0, capsys.readouterr().err
    finally:
        dev.close()
        pty.drop()
    out = capsys.readouterr().out
    lit = [ln.decode().split()[1] for ln in dev.board.lines if ln.startswith(b"T ")]
    cleared = [ln.decode().split()[1] for ln in dev.board.lines if ln.startswith(b"C ")]
    off = set(re.findall(r"(d\d) \d+ cm OFF", out))
    assert off and set(lit) == off  # exactly the dancers reported off got their mark lit
    assert set(cleared) <= set(lit) and cleared  # and it went out when they reached it


def test_an_interrupted_live_run_keeps_its_rows(clip, monkeypatch, capsys) -> None:
    """Ctrl-C during a camera run: the rows tracked so far are written, the exit code says interrupted."""
    from rehearse.track import sinks

    d, ids, _ = clip
    seen = []
    real = sinks.LiveSink.__call__

    def stop_after_ten(self, frame, points):
        real(self, frame, points)
        seen.append(frame.index)
        if len(seen) == 10:
            raise KeyboardInterrupt

    monkeypatch.setattr(sinks.LiveSink, "__call__", stop_after_ten)
    out = d / "partial.csv"
    assert main(["track", str(d / "v.mp4"), "--calib", str(d / "calib.toml"), "--show", str(d / "show.json"),
                 "--live", "-o", str(out)]) == 130
    assert "interrupted" in capsys.readouterr().err
    rows = out.read_text().splitlines()[1:]
    assert len(rows) == 10 * len(ids)
