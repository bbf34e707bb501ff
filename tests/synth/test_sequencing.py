"""Exact sequencing: every measure on the specified step, constraints held, least cost among exact walks."""

from __future__ import annotations

import numpy as np
import pytest

from rehearse.synth import (
    BoundaryFeatures,
    MotionGraph,
    NoSequenceError,
    SpecError,
    SpecItem,
    parse_spec,
    sequence,
)

from .helpers import brute_force, clip, pose_graph


def _random_graph(seed: int) -> MotionGraph:
    """Seven clips of three steps, 1- and 2-measure long, with random states and a threshold that keeps ~half."""
    rng = np.random.default_rng(seed)
    steps = ["basic", "turn", "cross"]
    clips = [clip(f"c{i}", steps[i % 3], "LR"[i % 2], "p", "p", measures=1 + (i % 4 == 0)) for i in range(7)]
    feats = BoundaryFeatures(rng.normal(size=(7, 4)), rng.normal(size=(7, 4)), np.zeros(0))
    d = np.linalg.norm(feats.end[:, None] - feats.start[None], axis=2)
    return MotionGraph.build(clips, feats, threshold=float(np.median(d)))


@pytest.mark.parametrize("seed", range(6))
def test_dynamic_programme_equals_exhaustive_search(seed):
    g = _random_graph(seed)
    spec = [SpecItem("basic", 2), SpecItem("turn", 1), SpecItem("basic", 1), SpecItem("cross", 1)]
    per_measure = [i.step for i in spec for _ in range(i.measures)]
    want = brute_force(g, per_measure)
    if want is None:
        with pytest.raises(NoSequenceError):
            sequence(g, spec)
        return
    got = sequence(g, spec)
    assert got.total_cost == pytest.approx(want[0])
    assert [g.clips[c].step for c in got.clips for _ in range(g.clips[c].last_measure - g.clips[c].first_measure + 1)] \
        == per_measure
    assert got.total_cost == pytest.approx(sum(g.cost[a, b] for a, b in zip(got.clips, got.clips[1:], strict=False)))
    assert len(got.per_measure) == len(per_measure)


def test_some_seed_has_a_match():
    # guard: the parametrised test above must not pass only by never finding a match
    found = 0
    for seed in range(6):
        try:
            sequence(_random_graph(seed), [SpecItem("basic", 2), SpecItem("turn", 1), SpecItem("basic", 1),
                                           SpecItem("cross", 1)])
            found += 1
        except NoSequenceError:
            pass
    assert found >= 2


def test_constraints_hold_and_choose_the_variation():
    clips = [clip("bL", "basic", "L", "closed", "open"), clip("bR", "basic", "R", "closed", "open"),
             clip("t1", "turn", "R", "open", "closed"), clip("t2", "turn", "R", "open", "fourth"),
             clip("bR4", "basic", "R", "fourth", "open")]
    g = pose_graph(clips)
    got = sequence(g, parse_spec("basic [foot:R]; turn [end:fourth]; basic"))
    assert got.clip_ids == ["bR", "t2", "bR4"]
    got = sequence(g, parse_spec("basic x1 [foot:L, start:closed]; turn; basic [start:closed]"))
    assert got.clip_ids == ["bL", "t1", "bR"] or got.clip_ids == ["bL", "t1", "bL"]


def test_a_multi_measure_step_is_filled_by_repeating_a_clip_that_joins_itself():
    g = pose_graph([clip("b2", "basic", "L", "closed", "closed", measures=2), clip("t", "turn", "R", "closed", "open")])
    got = sequence(g, parse_spec("basic x4; turn"))
    assert got.clip_ids == ["b2", "b2", "t"] and got.starts == [0, 2, 4]
    assert got.per_measure == ["b2"] * 4 + ["t"]
    with pytest.raises(NoSequenceError):  # 3 measures cannot be made of 2-measure clips
        sequence(g, parse_spec("basic x3"))


def test_unknown_step_names_the_nearest():
    g = pose_graph([clip("a", "pirouette", "R", "p", "p"), clip("b", "chasse", "L", "p", "p")])
    with pytest.raises(SpecError, match="no step 'piruette'.*nearest: 'pirouette'") as e:
        sequence(g, parse_spec("piruette x2"))
    assert "\n" not in str(e.value)


def test_empty_library_says_how_to_fill_it(tmp_path):
    from rehearse.library import StepLibrary
    from rehearse.synth import GraphError

    with StepLibrary.create(tmp_path / "lib") as lib, pytest.raises(GraphError, match="rehearse library import"):
        MotionGraph.from_library(lib)


def test_parse_spec():
    assert parse_spec("pas de bourree x2 [foot:l,start:plie]; turn") == [
        SpecItem("pas de bourree", 2, foot="L", start_pose="plie"), SpecItem("turn", 1)]
    for bad in ("basic x2 [knee:L]", "basic [foot:X]"):
        with pytest.raises(SpecError):
            parse_spec(bad)


def test_real_salsa_sequence_is_exact_and_uses_real_joins(salsa_graph):
    g = salsa_graph
    spec = parse_spec("basic x2; turn; basic x2 [foot:R]; cross")
    got = sequence(g, spec)
    steps = [g.clips[c].step for c in got.clips for _ in range(g.clips[c].last_measure - g.clips[c].first_measure + 1)]
    assert steps == [i.step for i in spec for _ in range(i.measures)]
    assert all(np.isfinite(got.transition_costs)) and all(c <= g.threshold for c in got.transition_costs)
    assert all(g.clips[c].foot == "R" for c, s in zip(got.clips, got.starts, strict=True) if 3 <= s < 5)


def test_a_spec_longer_than_the_song_names_the_measure_where_it_runs_out():
    g = pose_graph([clip("b", "basic", "L", "p", "p")])
    spec = parse_spec("basic x3; basic x4")
    assert len(sequence(g, spec, song_measures=7).per_measure) == 7
    with pytest.raises(SpecError, match="song has 6 measures.*starts at measure 4 and runs out at measure 7"):
        sequence(g, spec, song_measures=6)


def test_locomotion_costs_pick_the_variation_that_travels_as_planned():
    import dataclasses

    from rehearse.library import MeasureLocomotion
    from rehearse.synth.sequencing import locomotion_costs

    # one structural component, three locomotion variations: in place, a metre forward, a metre to the left
    travel = {"still": (0.0, 0.0, 0.0), "fwd": (1.0, 0.0, 0.0), "left": (0.0, 1.0, 90.0)}
    clips = [dataclasses.replace(clip(k, "basic", "L", "p", "p"), locomotion=[MeasureLocomotion(0, *v)])
             for k, v in travel.items()]
    g = pose_graph(clips)
    wanted = np.array([[0.9, 0.1, 5.0], [0.0, 0.0, 0.0], [0.1, 1.2, 80.0], [1.0, 0.0, 0.0]])
    cost = locomotion_costs(g, wanted)
    assert cost.shape == (5, 3) and np.isinf(cost[4]).all()  # a clip cannot start after the spec's end
    assert cost[0, 1] == pytest.approx(np.hypot(0.1, 0.1) + 5.0 / 180.0)
    plain = sequence(g, parse_spec("basic x4"))
    assert plain.total_cost == 0.0  # every join is free: without a plan any variation does
    planned = sequence(g, parse_spec("basic x4"), placement_cost=cost)
    assert planned.clip_ids == ["fwd", "still", "left", "fwd"] and planned.total_cost == 0.0
