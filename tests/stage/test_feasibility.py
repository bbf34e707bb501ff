"""Feasibility warnings on synthetic plans: each kind fires when it should and only then."""

import numpy as np

from rehearse.show.document import Wing
from rehearse.stage.feasibility import Limits, check

WINGS = [Wing("SL1", 6.75, 2.0, 1.5, 1.6), Wing("SR1", -6.75, 2.0, 1.5, 1.6)]


def run(pos, times=None, limit=3.0, radius=0.35):
    F, n = pos.shape[:2]
    times = np.arange(F) / 10.0 if times is None else times
    measure = 1 + (np.arange(F) // 10)  # 1 s measures at 10 Hz
    return check([f"d{i + 1}" for i in range(n)], times, pos, measure, 12.0, 8.0, WINGS,
                 np.full(n, radius), np.full((F, n), limit), Limits())


def still(*points, frames=30):
    return np.repeat(np.array(points, float)[None], frames, axis=0)


def test_a_still_well_spaced_plan_has_no_warnings():
    assert run(still([0, 2], [2, 2], [0, 4])) == []


def test_standing_side_by_side_is_not_a_near_miss_but_passing_is():
    assert run(still([0, 2], [0.9, 2])) == []  # 0.2 m apart, but nobody moves
    t = np.arange(31) / 10.0  # 31 samples: frame 15 is the moment they are level
    a = np.stack([np.linspace(-3, 3, 31), np.full(31, 2.0)], axis=1)
    b = np.stack([np.linspace(3, -3, 31), np.full(31, 2.9)], axis=1)  # 0.9 m between centres: 0.2 m clearance
    w = run(np.stack([a, b], axis=1), t)
    assert [x.kind for x in w] == ["near_miss"]
    assert abs(w[0].value - 0.2) < 1e-9 and w[0].limit == 0.6
    assert w[0].measure == 2  # they meet at the middle of the 3 s: measure 2


def test_collision_names_both_dancers_with_distance_and_limit():
    w = run(still([0, 2], [0.5, 2]))
    assert [x.kind for x in w] == ["collision"]
    assert "d1 and d2" in w[0].message and w[0].value == 0.5 and w[0].limit == 0.7


def test_speed_over_the_limit_in_the_measure_it_happens():
    pos = still([0, 2])
    pos[15:, 0, 0] = 1.0  # a 1 m jump in one 0.1 s step: 10 m/s, in measure 2
    w = run(pos)
    assert [(x.kind, x.measure) for x in w] == [("speed", 2)]
    assert abs(w[0].value - 10.0) < 1e-9 and w[0].limit == 3.0


def test_off_stage_and_leaving_away_from_a_wing():
    pos = still([0, 2])
    pos[:, 0] = np.stack([np.zeros(30), np.linspace(2, -1, 30)], axis=1)  # walks off the front edge
    kinds = {x.kind for x in run(pos, limit=9.0)}
    assert kinds == {"off_stage", "wing"}


def test_exit_through_a_wing_is_fine():
    pos = np.stack([np.linspace(4, 6.75, 30), np.full(30, 2.0)], axis=1)[:, None, :]
    assert run(pos) == []


def test_a_warning_comes_back_from_its_json_and_a_broken_one_is_refused():
    import pytest

    from rehearse.stage.feasibility import Warning

    w = Warning("speed", "d3", 7, 4.2349, 3.0, "d3 must run 4.2 m/s in measure 7")
    back = Warning.from_json(w.to_json())
    assert back == Warning("speed", "d3", 7, 4.235, 3.0, w.message)  # to_json rounds values to millimetres
    with pytest.raises(KeyError):
        Warning.from_json({"kind": "speed"})
    with pytest.raises(ValueError):
        Warning.from_json(dict(w.to_json(), measure="seven"))
