"""`rehearse compare SHOW.json tracked.csv -o report/`: numbers, pictures and the HTML page a choreographer reads."""

from __future__ import annotations

import json
import re

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from rehearse.cli import main
from rehearse.music.timeline import TempoMap
from rehearse.show.document import new_show, save_show
from rehearse.show.plan import StoredPlan
from rehearse.stage.plan import plan_from_json
from rehearse.track.compare import CompareError, read_tracked_csv
from tests.track.plans import crossing_plan, with_measures

NEAR = (4.0, 4.5)  # s: d1 walks up to d5 and back
SWAP_FROM = 5.0  # s: d2 and d6 change places (everyone is holding their end marks by then)


@pytest.fixture(scope="module")
def rehearsal(tmp_path_factory):
    """A show whose plan has crossings, and a tracked.csv with one dancer off, one late, a near-miss and a swap."""
    d = tmp_path_factory.mktemp("compare")
    plan = with_measures(crossing_plan(seconds=6.0), 0.5) | {"warnings": []}
    show = new_show(TempoMap.constant(120, measures=3), dancers=8)
    show.plan = StoredPlan.from_json(plan)
    save_show(show, d / "show.json")
    ids, t, pos, _ = plan_from_json(plan)
    tr = pos.copy()
    j = {k: ids.index(k) for k in ids}
    tr[:, j["d4"]] += [0.4, 0.0]
    for a in range(2):
        tr[:, j["d3"], a] = np.interp(t - 0.6, t, pos[:, j["d3"], a])
    w = (t >= NEAR[0]) & (t <= NEAR[1])
    tr[w, j["d1"]] = pos[w, j["d5"]] + [0.2, 0.0]
    s = t >= SWAP_FROM
    tr[s, j["d2"]], tr[s, j["d6"]] = pos[s, j["d6"]], pos[s, j["d2"]]
    lines = ["time_s,id,x,y,confidence"] + [f"{tt:.4f},{k},{tr[f, j[k], 0]:.4f},{tr[f, j[k], 1]:.4f},1.0"
                                            for f, tt in enumerate(t) for k in ids]
    (d / "tracked.csv").write_text("\n".join(lines) + "\n")
    assert main(["compare", str(d / "show.json"), str(d / "tracked.csv"), "-o", str(d / "report")]) == 0
    return d, plan, json.loads((d / "report" / "compare.json").read_text())


def test_compare_json_has_the_promised_shape(rehearsal) -> None:
    _, plan, r = rehearsal
    assert set(r["dancers"]) == set(plan["dancers"])
    for v in r["dancers"].values():
        assert {"mean_error_m", "max_error_m", "late_measures"} <= set(v)
        assert isinstance(v["late_measures"], list)
    assert [m["index"] for m in r["measures"]] == [m["index"] for m in plan["measures"]]
    assert all(set(m["errors"]) == set(plan["dancers"]) for m in r["measures"])


def test_offsets_lateness_swaps_and_near_misses_are_found(rehearsal) -> None:
    _, plan, r = rehearsal
    d = r["dancers"]
    assert d["d4"]["mean_error_m"] == pytest.approx(0.4, abs=1e-3) and d["d4"]["max_error_m"] == pytest.approx(0.4,
                                                                                                           abs=1e-3)
    assert d["d3"]["late_measures"] and d["d3"]["max_error_m"] > 0.3
    assert d["d7"]["mean_error_m"] < 1e-3 and d["d7"]["late_measures"] == [] and d["d7"]["swaps"] == 0
    swapped = {m["index"] for m in plan["measures"] if m["time_s"] >= SWAP_FROM}
    assert {s["measure"] for s in r["swaps"]} == swapped
    assert all(s["dancers"] == ["d2", "d6"] for s in r["swaps"])
    assert d["d2"]["swaps"] == d["d6"]["swaps"] == len(swapped)
    near = [e for e in r["near_misses"] if set(e["dancers"]) == {"d1", "d5"}]
    assert len(near) == 1 and near[0]["start_s"] == pytest.approx(NEAR[0], abs=0.04)
    assert near[0]["end_s"] == pytest.approx(NEAR[1], abs=0.04) and near[0]["min_distance_m"] == pytest.approx(0.2,
                                                                                                            abs=1e-3)
    assert not any(set(e["dancers"]) == {"d2", "d6"} for e in r["near_misses"])  # swapping is not touching


def test_report_page_shows_every_picture_beside_it(rehearsal, out_dir) -> None:
    import shutil

    import cv2

    d, _, r = rehearsal
    shutil.copytree(d / "report", out_dir / "report", dirs_exist_ok=True)  # for a person to open
    page = (d / "report" / "index.html").read_text()
    images = re.findall(r'<img src="([^"]+)"', page)
    assert set(images) == {"paths.png", "paths_by_dancer.png", "error.png", "measures.png"}
    for name in images:
        img = cv2.imread(str(d / "report" / name))
        assert img is not None and img.shape[0] > 300 and img.shape[1] > 600
        assert img.std() > 10  # a picture, not a blank page
    assert "http" not in page  # nothing fetched from anywhere
    for k in ("Dancer 2", "Dancer 6", "measures 10–12"):
        assert k in page, k
    assert page.count("<tr>") >= 1 + 8 + 1 + len(r["measures"])


def _run(args, capsys) -> tuple[int, str]:
    """Exit code and the error lines (progress lines left out)."""
    code = main(["compare", *map(str, args)])
    err = capsys.readouterr().err.splitlines()
    return code, "\n".join(x for x in err if x.startswith("rehearse compare:"))


def test_bad_input_is_one_line(rehearsal, tmp_path, capsys) -> None:
    d, _, _ = rehearsal
    late = tmp_path / "late.csv"
    late.write_text("time_s,id,x,y,confidence\n100,d1,0,4,1\n101,d1,0,4,1\n")
    code, err = _run([d / "show.json", late, "-o", tmp_path / "r"], capsys)
    assert code == 2 and "do not overlap" in err and "--offset" in err
    assert len(err.splitlines()) == 1
    code, err = _run([d / "show.json", late, "-o", tmp_path / "r", "--offset", "-100"], capsys)
    assert code == 0, err
    strangers = tmp_path / "m.csv"
    strangers.write_text("time_s,id,x,y,confidence\n0,m0,0,4,1\n1,m0,0,4,1\n")
    code, err = _run([d / "show.json", strangers, "-o", tmp_path / "r"], capsys)
    assert code == 2 and "none of the show's dancers" in err and len(err.splitlines()) == 1
    bare = tmp_path / "bare.json"
    save_show(new_show(TempoMap.constant(120, measures=2), dancers=2), bare)
    code, err = _run([bare, d / "tracked.csv", "-o", tmp_path / "r"], capsys)
    assert code == 2 and "rehearse plan" in err and len(err.splitlines()) == 1
    code, err = _run([d / "show.json", tmp_path / "missing.csv", "-o", tmp_path / "r"], capsys)
    assert code == 2 and "missing.csv" in err and len(err.splitlines()) == 1
    code, err = _run([d / "show.json", d / "tracked.csv", "-o", tmp_path / "r", "--tolerance", "0"], capsys)
    assert code == 2 and "--tolerance" in err


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.binary(max_size=400) | st.text(alphabet="time_s,idxy\n0123456789.-eEnaif ", max_size=300).map(str.encode))
def test_tracked_csv_fuzz_gives_tracks_or_one_line_errors(tmp_path, data) -> None:
    p = tmp_path / "fuzz.csv"
    p.write_bytes(b"time_s,id,x,y\n" + data if data[:1] == b"0" else data)
    try:
        tracks = read_tracked_csv(p)
    except CompareError as exc:
        assert "\n" not in str(exc) and str(p) in str(exc)
        return
    for tr in tracks.values():
        assert np.all(np.isfinite(tr.xy)) and np.all(np.diff(tr.times) >= 0)


def test_demo_tracked_rehearsal_renders_tracks_and_reports(tmp_path) -> None:
    from rehearse.track.report import demo_tracked_rehearsal

    show = new_show(TempoMap.constant(120, measures=2), dancers=8)
    show.plan = StoredPlan.from_json(with_measures(crossing_plan(seconds=2.0), 0.5) | {"warnings": []})
    save_show(show, tmp_path / "show.json")
    line = demo_tracked_rehearsal(tmp_path / "show.json", tmp_path / "rehearsal")
    assert "\n" not in line and "8 dancers" in line and "0 swaps" in line
    r = json.loads((tmp_path / "rehearsal" / "report" / "compare.json").read_text())
    assert max(d["max_error_m"] for d in r["dancers"].values()) < 0.05  # markers on synthetic video: centimetres
    assert (tmp_path / "rehearsal" / "report" / "index.html").is_file()


def test_offset_auto_finds_where_the_video_starts(rehearsal, tmp_path, capsys) -> None:
    """A video started 1.5 s into the show (and ending early): --offset auto lays it over the plan."""
    d, plan, _ = rehearsal
    ids, t, pos, _ = plan_from_json(plan)
    keep = (t >= 1.5) & (t <= 4.5)
    lines = ["time_s,id,x,y"] + [f"{tt - 1.5:.4f},{k},{pos[f, j, 0]:.4f},{pos[f, j, 1]:.4f}"
                                 for f, tt in zip(np.nonzero(keep)[0], t[keep], strict=True)
                                 for j, k in enumerate(ids)]
    (tmp_path / "late-start.csv").write_text("\n".join(lines) + "\n")
    assert main(["compare", str(d / "show.json"), str(tmp_path / "late-start.csv"), "-o", str(tmp_path / "r"),
                 "--offset", "auto"]) == 0
    err = capsys.readouterr().err
    got = float(re.search(r"--offset auto: ([\d.-]+) s", err).group(1))
    assert got == pytest.approx(1.5, abs=1 / 30 + 1e-6)
    r = json.loads((tmp_path / "r" / "compare.json").read_text())
    assert max(v["max_error_m"] for v in r["dancers"].values()) < 0.05
    code = main(["compare", str(d / "show.json"), str(tmp_path / "late-start.csv"), "-o", str(tmp_path / "r"),
                 "--offset", "soon"])
    assert code == 2 and "expected seconds or auto" in capsys.readouterr().err


def test_json_on_stdout_is_compare_json_and_the_tracks_may_come_from_stdin(rehearsal, tmp_path, capsys,
                                                                           monkeypatch) -> None:
    import io
    import sys

    d, _, r = rehearsal
    monkeypatch.setattr(sys, "stdin", io.TextIOWrapper(io.BytesIO((d / "tracked.csv").read_bytes())))
    assert main(["compare", str(d / "show.json"), "-", "-o", str(tmp_path / "report"), "--json"]) == 0
    cap = capsys.readouterr()
    printed = json.loads(cap.out)
    assert printed == json.loads((tmp_path / "report" / "compare.json").read_text())
    assert printed["dancers"] == r["dancers"] and printed["swaps"] == r["swaps"]
    assert "index.html" in cap.err  # the summary line moves to stderr, out of the JSON's way
