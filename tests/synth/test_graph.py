"""The motion graph: edges by thresholded boundary distance, natural continuations, components, SCC report."""

from __future__ import annotations

import numpy as np
import pytest

from rehearse.motion.skeleton import Motion
from rehearse.synth import BoundaryFeatures, GraphError, MotionGraph, boundary_states, pairwise_distances

from .helpers import clip, pose_graph


def test_pairwise_distances_equal_the_explicit_loop():
    rng = np.random.default_rng(3)
    a, b = rng.normal(size=(7, 5)), rng.normal(size=(4, 5))
    loop = np.array([[np.linalg.norm(x - y) for y in b] for x in a])
    assert np.allclose(pairwise_distances(a, b), loop)


def test_edges_exactly_where_end_meets_start_below_threshold():
    clips = [clip("a", "basic", "L", "closed", "open"), clip("b", "turn", "R", "open", "closed"),
             clip("c", "turn", "R", "fourth", "closed"), clip("d", "basic", "L", "closed", "fourth")]
    g = pose_graph(clips, jitter=0.3, seed=1)
    want = np.array([[x.end_pose == y.start_pose for y in clips] for x in clips])
    assert (np.isfinite(g.cost) == want).all()
    assert (g.cost[want] <= g.threshold).all()


def test_natural_continuation_is_an_edge_at_zero_cost_however_far():
    a = clip("t.m001", "basic", "L", "sous-sus", "open", take="t", first=1)
    b = clip("t.m002", "turn", "R", "plie", "closed", take="t", first=2)  # poses disagree: no thresholded edge
    g = pose_graph([a, b])
    assert g.cost[0, 1] == 0.0 and g.natural[0, 1]
    assert not g.natural[1, 0] and not np.isfinite(g.cost[1, 0])


def test_threshold_is_relative_to_the_datas_own_frame_change():
    rng = np.random.default_rng(0)
    clips = [clip(str(i), "s", "L", "p", "p") for i in range(5)]
    consecutive = rng.uniform(0, 1, 200)
    feats = BoundaryFeatures(rng.normal(size=(5, 3)), rng.normal(size=(5, 3)), consecutive)
    g = MotionGraph.build(clips, feats, threshold_scale=3.0, percentile=90)
    assert g.threshold == pytest.approx(3.0 * np.percentile(consecutive, 90))
    d = pairwise_distances(feats.end, feats.start)
    assert (np.isfinite(g.cost) == (d <= g.threshold)).all()
    # scaling the data's own change scales the threshold with it: the rule has no absolute unit
    g2 = MotionGraph.build(clips, BoundaryFeatures(feats.start * 2, feats.end * 2, consecutive * 2),
                           threshold_scale=3.0, percentile=90)
    assert (np.isfinite(g2.cost) == np.isfinite(g.cost)).all()


def test_unreachable_parts_come_from_strong_components():
    clips = [clip("a", "basic", "L", "closed", "open"), clip("b", "turn", "R", "open", "closed"),
             clip("island", "spin", "R", "sous-sus", "open")]  # nothing ends in sous-sus: it can never be reached
    g = pose_graph(clips)
    assert g.scc_count == 2
    assert g.unreachable() == [["island"]]
    assert g.report()["unreachable"] == [["island"]]


def test_clusters_and_structural_components():
    clips = [clip("a", "basic", "L", "closed", "open"), clip("b", "basic", "L", "closed", "open"),
             clip("c", "basic", "R", "closed", "open"), clip("d", "turn", "R", "open", "closed")]
    g = pose_graph(clips)
    assert g.clusters() == {"basic": [0, 1, 2], "turn": [3]}
    assert g.components() == {("basic", "L", "closed", "open"): [0, 1], ("basic", "R", "closed", "open"): [2],
                              ("turn", "R", "open", "closed"): [3]}


def test_empty_graph_says_how_to_fill_the_library():
    with pytest.raises(GraphError, match="rehearse library import"):
        MotionGraph.build([], BoundaryFeatures(np.zeros((0, 1)), np.zeros((0, 1)), np.zeros(0)))


# -- real clips ----------------------------------------------------------------------------------------------

def _shifted(m: Motion, dx: float, dz: float) -> Motion:
    sk = m.skeleton
    root = sk.roots[0]
    v = m.values.copy()
    v[:, sk.channel_index(root, "Xposition")] += dx
    v[:, sk.channel_index(root, "Zposition")] += dz
    return Motion(sk, m.frame_time, v, source=m.source)


def test_states_ignore_where_on_the_floor_a_clip_was_danced(salsa):
    m = salsa.motion(salsa.clips()[1].id)
    s0, e0, c0 = boundary_states(m, up=salsa.up)
    s1, e1, c1 = boundary_states(_shifted(m, 2.5, -1.5), up=salsa.up)
    assert np.allclose(s0, s1, atol=1e-9) and np.allclose(e0, e1, atol=1e-9) and np.allclose(c0, c1, atol=1e-9)


def test_natural_continuation_measures_like_consecutive_frames(salsa):
    # a take cut at a measure: the end state of the first part and the start state of the second are one
    # boundary, so their distance is of the order of the data's own frame-to-frame change
    c = salsa.clips()[6]  # the follow's 2-measure basic
    m = salsa.motion(c.id)
    cut = m.frame_count // 2
    a = Motion(m.skeleton, m.frame_time, m.values[: cut + 1])
    b = Motion(m.skeleton, m.frame_time, m.values[cut:])
    _, end_a, cons = boundary_states(a, up=salsa.up)
    start_b, _, _ = boundary_states(b, up=salsa.up)
    join = np.linalg.norm(end_a - start_b)
    assert join <= 2 * np.percentile(cons, 95)
    # and a join to a far-away moment of the dance costs more
    later = Motion(m.skeleton, m.frame_time, m.values[cut + 60:])
    assert np.linalg.norm(end_a - boundary_states(later, up=salsa.up)[0]) > join


def test_library_graph_structure(salsa, salsa_graph):
    g = salsa_graph
    clips = salsa.clips()
    assert [c.id for c in g.clips] == [c.id for c in clips]
    assert set(g.clusters()) == {c.step for c in clips}
    for i, a in enumerate(clips):
        for j, b in enumerate(clips):
            if a.take == b.take and b.first_measure == a.last_measure + 1:
                assert g.cost[i, j] == 0.0
    finite = g.cost[np.isfinite(g.cost) & ~g.natural]
    assert finite.size and (finite <= g.threshold).all()
    rep = g.report()
    assert rep["clips"] == len(clips) and rep["edges"] == int(np.isfinite(g.cost).sum())
    assert sum(len(u) for u in rep["unreachable"]) + np.bincount(g.scc).max() == len(clips)


def test_a_clip_annotated_into_the_wrong_component_is_flagged():
    clips = [clip(f"b{i}", "basic", "L", "closed", "open") for i in range(4)]
    clips.append(clip("liar", "basic", "L", "closed", "open"))
    g = pose_graph(clips, jitter=0.2, seed=2)
    assert g.component_outliers() == []
    # move the last clip's start state to another pose: it is annotated 'closed' but does not start like the others
    g.features.start[4] = g.features.end[0]
    g2 = MotionGraph.build(clips, g.features, threshold=g.threshold)
    flagged = g2.component_outliers()
    assert [(c, side) for c, side, _ in flagged] == [("liar", "start")]
    assert flagged[0][2] > g2.threshold


def _turned(m: Motion, degrees: float) -> Motion:
    """The take turned about the vertical (y) axis through the origin by ``degrees``."""
    from rehearse.motion.rotations import euler_to_matrix, matrix_to_euler

    sk = m.skeleton
    root = sk.roots[0]
    order = sk.rotation_order(root)
    rot_cols = [sk.channel_index(root, f"{a}rotation") for a in order]
    pos_cols = [sk.channel_index(root, f"{a}position") for a in "XYZ"]
    a = np.radians(degrees)
    ry = np.array([[np.cos(a), 0, np.sin(a)], [0, 1, 0], [-np.sin(a), 0, np.cos(a)]])
    v = m.values.copy()
    v[:, pos_cols] = v[:, pos_cols] @ ry.T
    v[:, rot_cols] = np.degrees(matrix_to_euler(ry @ euler_to_matrix(np.radians(v[:, rot_cols]), order), order))
    return Motion(sk, m.frame_time, v, source=m.source)


def test_states_ignore_which_way_the_dancer_faced(salsa):
    assert salsa.up == (1, 1.0)  # the turn below is about y
    m = salsa.motion(salsa.clips()[6].id)
    s0, e0, _ = boundary_states(m, up=salsa.up)
    for deg in (35.0, 160.0):
        s1, e1, _ = boundary_states(_turned(m, deg), up=salsa.up)
        assert np.allclose(s0, s1, atol=1e-6) and np.allclose(e0, e1, atol=1e-6)


def test_feet_weigh_more_than_other_joints(salsa):
    from rehearse.motion.contacts import find_feet

    m = salsa.motion(salsa.clips()[6].id)
    feet = find_feet(m.skeleton)
    foot_joints = feet.joints["L"] + feet.joints["R"]
    J = m.skeleton.joint_count

    def foot_share(weight: float) -> float:
        s = boundary_states(m, up=salsa.up, foot_weight=weight)[0][: J * 3].reshape(J, 3)  # the pose half
        return float((s[foot_joints] ** 2).sum() / (s**2).sum())

    assert foot_share(4.0) > foot_share(1.0) * 2


def test_natural_continuations_in_the_library_meet_at_one_instant(salsa, salsa_graph):
    # the clips overlap around each fractional boundary; states taken at the boundary's frame make a natural
    # continuation's two states one pose (distance from velocities alone); most lie inside the edge threshold
    # (not all: the lead's first join accelerates hard, which is why natural continuations are edges regardless)
    from rehearse.synth.graph import pairwise_distances

    d = pairwise_distances(salsa_graph.features.end, salsa_graph.features.start)
    nat = d[salsa_graph.natural]
    assert nat.size == int(salsa_graph.natural.sum()) > 0
    J = salsa.motion(salsa.clips()[0].id).skeleton.joint_count
    pose = J * 3
    same_pose = np.linalg.norm(salsa_graph.features.end[:, :pose][:, None] - salsa_graph.features.start[:, :pose][None],
                               axis=2)[salsa_graph.natural]
    assert same_pose.max() < 1e-9
    assert np.median(nat) < salsa_graph.threshold
