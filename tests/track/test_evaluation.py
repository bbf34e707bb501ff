"""MOTA/MOTP/IDF1 of our own implementation against py-motmetrics and hand-computed cases."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from rehearse.track.evaluation import MotAccumulator, ground_distances, iou_distances


def test_hand_computed_switch_miss_and_false_positive() -> None:
    """Two people; the tracker swaps their ids at frame 2, misses b at frame 3 and adds a ghost at frame 3."""
    acc = MotAccumulator()
    a, b = np.array([0.0, 0.0]), np.array([3.0, 0.0])
    acc.update(["a", "b"], [1, 2], ground_distances([a, b], [a + [0.1, 0.0], b]))
    acc.update(["a", "b"], [1, 2], ground_distances([a, b], [a, b + [0.0, 0.2]]))
    acc.update(["a", "b"], [2, 1], ground_distances([a, b], [a, b]))  # ids swapped: 2 switches
    acc.update(["a", "b"], [2, 9], ground_distances([a, b], [a, [10.0, 10.0]]))  # b missed, 9 a false positive
    s = acc.summary()
    assert (s["objects"], s["matches"], s["misses"], s["false_positives"], s["switches"]) == (8, 7, 1, 1, 2)
    assert s["mota"] == pytest.approx(1 - 4 / 8)
    assert s["motp"] == pytest.approx(0.3 / 7)
    # best trajectory matching: a-1 (2 frames) and b-2 (2 frames), or a-2 (2) b-1 (1): IDTP 4 of 8 + 9 hypotheses
    assert s["idf1"] == pytest.approx(2 * 4 / 16) and s["idr"] == pytest.approx(4 / 8) and s["idp"] == pytest.approx(4 / 8)


def test_a_correspondence_is_kept_while_allowed() -> None:
    """CLEAR MOT keeps last frame's match though another hypothesis is now nearer (no switch)."""
    acc = MotAccumulator()
    acc.update(["a"], [1], np.array([[0.2]]))
    acc.update(["a"], [1, 2], np.array([[0.6, 0.1]]))
    s = acc.summary()
    assert s["switches"] == 0 and s["false_positives"] == 1 and s["motp"] == pytest.approx(0.4)


def test_iou_distances() -> None:
    boxes = [[0, 0, 10, 10], [5, 0, 10, 10], [50, 50, 5, 5]]
    d = iou_distances([[0, 0, 10, 10]], boxes)
    # same box: 0; half overlap: IoU 50/150, beyond the 0.5 default, so it may not match; apart: may not match
    assert d[0, 0] == 0 and np.isnan(d[0, 1]) and np.isnan(d[0, 2])
    np.testing.assert_allclose(iou_distances([[0, 0, 10, 10]], boxes, max_d=1.0), [[0.0, 1 - 50 / 150, 1.0]])
    np.testing.assert_allclose(iou_distances([[0, 0, 10, 10]], [[2, 0, 10, 10]]), [[1 - 80 / 120]])
    np.testing.assert_allclose(iou_distances([[0, 0, 10, 10]], [[0, 0, 10, 5]], max_d=1.0), [[0.5]])


def _motmetrics(frames) -> dict:
    mm = pytest.importorskip("motmetrics")
    acc = mm.MOTAccumulator(auto_id=True)
    for g, h, d in frames:
        acc.update(g, h, d)
    names = ["mota", "motp", "idf1", "idp", "idr", "num_switches", "num_false_positives", "num_misses"]
    row = mm.metrics.create().compute(acc, metrics=names, name="x")
    return {k: float(row[k].iloc[0]) for k in names}


def _ours(frames) -> dict:
    acc = MotAccumulator()
    for g, h, d in frames:
        acc.update(g, h, d)
    return acc.summary()


def _same(ours: dict, theirs: dict) -> None:
    for k, m in (("mota", "mota"), ("motp", "motp"), ("idf1", "idf1"), ("idp", "idp"), ("idr", "idr"),
                 ("switches", "num_switches"), ("false_positives", "num_false_positives"), ("misses", "num_misses")):
        if k == "mota" and ours["objects"] == 0:  # no ground truth: motmetrics says -inf or nan, we say nan
            assert np.isnan(ours[k])
        elif np.isnan(theirs[m]):
            assert np.isnan(ours[k]), k
        else:
            assert ours[k] == pytest.approx(theirs[m], abs=1e-9), k


@pytest.mark.shared_data
def test_tud_campus_sample_matches_motmetrics(shared_data) -> None:
    """The MOT sample in ../shared/data: our scores equal py-motmetrics' (IoU 0.5), which reports MOTA 0.526."""
    mot = shared_data / "video" / "mot_format"
    g = np.loadtxt(mot / "TUD-Campus_gt.txt", delimiter=",")
    h = np.loadtxt(mot / "TUD-Campus_tracker_hypothesis.txt", delimiter=",")
    frames = []
    for f in np.unique(np.r_[g[:, 0], h[:, 0]]):
        G, H = g[g[:, 0] == f], h[h[:, 0] == f]
        frames.append((G[:, 1].astype(int).tolist(), H[:, 1].astype(int).tolist(), iou_distances(G[:, 2:6], H[:, 2:6])))
    ours = _ours(frames)
    _same(ours, _motmetrics(frames))
    assert ours["mota"] == pytest.approx(0.5265, abs=1e-3) and ours["idf1"] == pytest.approx(0.5577, abs=1e-3)


@settings(max_examples=60, deadline=None)
@given(st.integers(0, 2**32 - 1))
def test_random_sequences_match_motmetrics(seed) -> None:
    """People wandering, a tracker that jitters, drops, invents and relabels: same scores as py-motmetrics."""
    rng = np.random.default_rng(seed)
    n, F = int(rng.integers(1, 6)), int(rng.integers(1, 25))
    pos = rng.uniform(0, 4, (n, 2)) + np.cumsum(rng.normal(0, 0.3, (F, n, 2)), axis=0)
    label = np.arange(n) + 100
    frames = []
    for f in range(F):
        present = rng.random(n) > 0.15
        seen = present & (rng.random(n) > 0.2)
        if rng.random() < 0.15:
            label = rng.permutation(label)
        hyp = pos[f, seen] + rng.normal(0, 0.4, (int(seen.sum()), 2))
        hid = label[seen].tolist()
        if rng.random() < 0.3:
            hyp = np.r_[hyp, rng.uniform(0, 4, (1, 2))]
            hid.append(int(rng.integers(200, 203)))
        frames.append((np.nonzero(present)[0].tolist(), hid, ground_distances(pos[f, present], hyp, 1.0)))
    _same(_ours(frames), _motmetrics(frames))


def test_nearest_neighbour_baseline_keeps_and_makes_ids() -> None:
    from rehearse.track.evaluation import NearestNeighbourTracker

    nn = NearestNeighbourTracker(max_m=1.0)
    a = nn.step(np.array([[0.0, 0.0], [5.0, 0.0]]))
    b = nn.step(np.array([[5.2, 0.0], [0.3, 0.0], [9.0, 9.0]]))
    assert b[0] == a[1] and b[1] == a[0] and b[2] not in a
    assert nn.step(np.zeros((0, 2))) == [] and len(set(nn.step(np.array([[0.0, 0.0]])) + b)) == 4


@pytest.mark.shared_data
def test_pets_ours_beats_the_naive_baseline(shared_data) -> None:
    """PETS 2009 S2.L1 View_001 on the ground plane (1 m): measured ours MOTA 0.62 / IDF1 0.435 / 55 switches /
    0.24 m, baseline 0.58 / 0.31 / 164 / 0.23 m (bench/RESULTS.md)."""
    from rehearse.track.pets import evaluate

    r = evaluate(shared_data / "video")
    ours, base = r["ours"], r["baseline"]
    assert ours["frames"] == 795 and ours["objects"] == base["objects"] > 4000
    assert ours["mota"] > base["mota"] and ours["idf1"] > base["idf1"] and ours["switches"] < base["switches"]
    assert ours["mota"] > 0.55 and ours["idf1"] > 0.4 and ours["motp"] < 0.3


@settings(max_examples=100, deadline=None)
@given(st.text(alphabet="<>/=\" frameumbrojectlisidbxcyhw0123456789.-", max_size=200))
def test_pets_xml_fuzz_is_read_or_one_line_error(tmp_path_factory, text) -> None:
    from rehearse.track.calibration import CalibrationError
    from rehearse.track.pets import read_pets_boxes

    p = tmp_path_factory.mktemp("x") / "gt.xml"
    p.write_text("<dataset>" + text + "</dataset>" if text.startswith("<frame") else text)
    try:
        out = read_pets_boxes(p)
    except CalibrationError as exc:
        assert "\n" not in str(exc)
        return
    assert all(len(ids) == len(b) for ids, b in out.values())
