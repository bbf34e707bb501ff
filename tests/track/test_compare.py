"""Planned versus tracked per dancer per measure: offsets, lateness, missing tracking, bad input."""

from __future__ import annotations

import numpy as np
import pytest

from rehearse.commands.track import write_csv
from rehearse.stage.plan import plan_from_json
from rehearse.track.compare import CompareError, Track, compare, read_tracked_csv
from rehearse.track.tracking import TrackPoint

from .plans import crossing_plan, with_measures


@pytest.fixture(scope="module")
def plan() -> dict:
    return with_measures(crossing_plan(), 0.5)


def _tracked(plan: dict, shift: dict[str, np.ndarray] | None = None, delay: dict[str, float] | None = None,
             drop: tuple[str, ...] = ()) -> dict[str, Track]:
    """Tracks that follow the plan exactly, except: offset by ``shift`` (m), running ``delay`` (s) behind."""
    ids, t, pos, _ = plan_from_json(plan)
    out = {}
    for j, d in enumerate(ids):
        if d in drop:
            continue
        lag = (delay or {}).get(d, 0.0)
        xy = np.stack([np.interp(t - lag, t, pos[:, j, 0]), np.interp(t - lag, t, pos[:, j, 1])], -1)
        out[d] = Track(t, xy + (shift or {}).get(d, 0.0))
    return out


def test_perfect_tracking_has_no_error_and_no_late_measures(plan) -> None:
    r = compare(plan, _tracked(plan))
    assert set(r["dancers"]) == set(plan["dancers"])
    for d in r["dancers"].values():
        assert d["mean_error_m"] == 0 and d["late_measures"] == [] and d["tracked_measures"] == len(plan["measures"])
    assert [m["index"] for m in r["measures"]] == list(range(len(plan["measures"])))


def test_offset_lateness_and_missing_dancer(plan) -> None:
    r = compare(plan, _tracked(plan, shift={"d1": np.array([0.4, 0.0])}, delay={"d2": 0.6}, drop=("d3",)),
                late_s=0.25)
    d1, d2, d3 = (r["dancers"][k] for k in ("d1", "d2", "d3"))
    assert d1["mean_error_m"] == pytest.approx(0.4) and d1["max_error_m"] == pytest.approx(0.4)
    # standing 0.4 m off a mark is missing it; on the move the shifted path may still pass within tolerance
    ids, t, pos, _ = plan_from_json(plan)
    j1 = ids.index("d1")
    held = [m["index"] for m in plan["measures"]
            if np.ptp(pos[(t >= m["time_s"] - 1e-9) & (t < m["time_s"] + 0.5), j1], axis=0).max() < 1e-6]
    assert held and set(held) <= set(d1["late_measures"])
    assert all(d1["lateness_s"][m] is None for m in held)
    assert d3["mean_error_m"] is None and d3["late_measures"] == [] and d3["tracked_measures"] == 0
    assert all(m["errors"]["d3"] is None for m in r["measures"])
    # d2 runs 0.6 s behind: late at the measures where the plan moves it more than the tolerance in 0.6 s
    j = ids.index("d2")
    moving = [m["index"] for m in plan["measures"]
              if np.linalg.norm(np.array(m["positions"]["d2"][:2]) - pos[np.searchsorted(t, m["time_s"] - 0.6 - 1e-9)
                                                                            .clip(0), j]) > 0.3]
    assert moving and d2["late_measures"] == moving
    for m in moving:
        lat = d2["lateness_s"][m]
        assert lat is None or 0.25 < lat <= 0.6 + 1e-6
    assert d2["max_error_m"] > 0.3 and r["dancers"]["d4"]["late_measures"] == []


def test_offset_between_video_and_show_and_no_overlap(plan) -> None:
    tr = {k: Track(v.times - 10.0, v.xy) for k, v in _tracked(plan).items()}  # video started 10 s into the show
    assert compare(plan, tr, offset_s=10.0)["dancers"]["d5"]["mean_error_m"] == 0
    with pytest.raises(CompareError, match="do not overlap") as e:
        compare(plan, tr)
    assert "\n" not in str(e.value)
    with pytest.raises(CompareError, match="no measures"):
        compare({"dancers": []}, tr)


def test_gaps_in_tracking_leave_measures_unknown(plan) -> None:
    tr = _tracked(plan)
    keep = (tr["d4"].times < 1.2) | (tr["d4"].times > 2.3)
    tr["d4"] = Track(tr["d4"].times[keep], tr["d4"].xy[keep])
    r = compare(plan, tr)["dancers"]["d4"]
    assert r["tracked_measures"] == len(plan["measures"]) - 2  # the marks at 1.5 s and 2.0 s
    assert r["late_measures"] == [] and r["mean_error_m"] == 0


def test_csv_round_trip_and_bad_csv(plan, tmp_path) -> None:
    tr = _tracked(plan)
    rows = [TrackPoint(float(t), d, float(x), float(y), 1.0) for d, v in tr.items() for t, (x, y) in zip(v.times, v.xy)]
    write_csv(rows, str(tmp_path / "t.csv"))
    back = read_tracked_csv(tmp_path / "t.csv")
    assert set(back) == set(tr)
    np.testing.assert_allclose(back["d2"].xy, tr["d2"].xy, atol=1e-4)
    assert compare(plan, back)["dancers"]["d2"]["max_error_m"] < 1e-3
    (tmp_path / "bad.csv").write_text("time_s,id,x,y\n0,d1,zero,1\n")
    with pytest.raises(CompareError, match="line 2"):
        read_tracked_csv(tmp_path / "bad.csv")
    (tmp_path / "hdr.csv").write_text("t,who\n")
    with pytest.raises(CompareError, match="header"):
        read_tracked_csv(tmp_path / "hdr.csv")


def test_rendered_tracked_show_matches_its_plan(plan) -> None:
    """Synthetic video of the plan, tracked by markers, compared with the plan: on every mark, none late."""
    from rehearse.track.detection import MarkerDetector
    from rehearse.track.synthetic import Render, calibration_for, render_plan
    from rehearse.track.tracking import Tracker

    ids, t, pos, fac = plan_from_json(plan)
    r = Render()
    det, tracker = MarkerDetector(calibration_for(r.homography(), r.size), max_id=len(ids) - 1), Tracker(names=ids)
    rows = [p for tt, img, _ in render_plan(t, pos, fac, r=r) for p in tracker.step(tt, det.detect(img))]
    tr = {d: Track(np.array([p.time for p in rows if p.id == d]), np.array([[p.x, p.y] for p in rows if p.id == d]))
          for d in ids}
    res = compare(plan, tr)
    for d in res["dancers"].values():
        assert d["max_error_m"] < 0.1 and d["mean_error_m"] < 0.05 and d["late_measures"] == []
