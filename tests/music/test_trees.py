"""Boosted trees as arrays (rehearse/music/trees.py): scikit-learn's semantics, checked model files."""

from __future__ import annotations

import json

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from rehearse.music.trees import (
    MAX_NODES,
    TreeModelError,
    ensemble_from_dict,
    ensemble_to_dict,
    tree_from_dict,
)

# x0 <= 1.5 ? (x1 <= 0 ? 10 : 20) : 30; a NaN in x0 goes right, a NaN in x1 goes left
TREE = {"feature": [0, 1, 0, 0, 0], "threshold": [1.5, 0.0, 0.0, 0.0, 0.0],
        "missing_left": [False, True, False, False, False], "left": [1, 3, 0, 0, 0], "right": [2, 4, 0, 0, 0],
        "leaf": [False, False, True, True, True], "value": [0.0, 0.0, 30.0, 10.0, 20.0]}
MODEL = {"features": ["a", "b"], "baseline": -1.0, "trees": [TREE, TREE]}


def walk(tree: dict, row: list[float]) -> float:
    """One row down one tree, node by node (the reference the array evaluation must equal)."""
    i = 0
    while not tree["leaf"][i]:
        v = row[tree["feature"][i]]
        left = tree["missing_left"][i] if np.isnan(v) else v <= tree["threshold"][i]
        i = tree["left"][i] if left else tree["right"][i]
    return tree["value"][i]


def test_rows_go_down_the_tree_as_scikit_learn_sends_them():
    m = ensemble_from_dict(MODEL)
    x = np.array([[1.0, -1.0], [1.5, 0.0], [1.0, 0.5], [2.0, -5.0], [np.nan, -1.0], [0.0, np.nan]])
    assert m.raw(x).tolist() == [19.0, 19.0, 39.0, 59.0, 59.0, 19.0]
    assert m.rows([{"a": 2.0}, {"b": 1.0, "other": 5.0}]).tolist() == [[2.0, 0.0], [0.0, 1.0]]
    again = ensemble_from_dict(json.loads(json.dumps(ensemble_to_dict(m))))
    assert again.raw(x).tolist() == m.raw(x).tolist()


def test_the_shipped_model_equals_a_node_by_node_walk():
    from rehearse.music.beats import MODEL_FILE

    data = json.loads(MODEL_FILE.read_text())
    m = ensemble_from_dict(data)
    rng = np.random.default_rng(5)
    x = rng.normal(0.0, 2.0, (200, len(m.features)))
    x[rng.random(x.shape) < 0.05] = np.nan
    by_walk = [data["baseline"] + sum(walk(t, list(row)) for t in data["trees"]) for row in x]
    assert m.raw(x) == pytest.approx(by_walk, abs=1e-9)


@pytest.mark.parametrize("change, words", [
    ({"left": [1, 0, 0, 0, 0]}, "children must be later nodes"),  # a cycle back to the root
    ({"right": [2, 9, 0, 0, 0]}, "children must be later nodes"),
    ({"feature": [0, 7, 0, 0, 0]}, "outside 0..1"),
    ({"value": [0.0, 0.0, float("inf"), 10.0, 20.0]}, "not a finite number"),
    ({"value": [0.0, 0.0]}, "same length"),
    ({"threshold": ["x", 0, 0, 0, 0]}, "must hold numbers"),
])
def test_a_malformed_tree_is_named(change, words):
    with pytest.raises(TreeModelError, match=words):
        tree_from_dict(TREE | change, 2)


@pytest.mark.parametrize("change, words", [
    ({"feature": [[0, 0]] * 5}, "'feature' must hold whole numbers"),  # lists of the right length, one level deeper
    ({"threshold": [[0.0, 1.0]] * 5}, "'threshold' must hold numbers"),
    ({"leaf": [[False, True]] * 5}, "'leaf' must hold true or false"),
    ({"leaf": ["false", "false", "true", "true", "true"]}, "'leaf' must hold true or false"),
    ({"left": ["1", 3, 0, 0, 0]}, "'left' must hold whole numbers"),
    ({"left": [1.7, 3, 0, 0, 0]}, "'left' must hold whole numbers"),
    ({"value": [True, 0.0, 30.0, 10.0, 20.0]}, "'value' must hold numbers"),
    ({"left": [10 ** 400, 3, 0, 0, 0]}, "out of range"),
])
def test_a_tree_of_the_wrong_kinds_is_named(change, words):
    with pytest.raises(TreeModelError, match=words):
        tree_from_dict(TREE | change, 2)


def test_a_malformed_model_is_named():
    for bad, words in (([], "JSON object"), (MODEL | {"features": []}, "'features'"),
                       (MODEL | {"baseline": "0"}, "'baseline'"), (MODEL | {"baseline": 10 ** 400}, "'baseline'"),
                       (MODEL | {"baseline": True}, "'baseline'"), (MODEL | {"trees": []}, "'trees'"),
                       (MODEL | {"trees": [TREE, TREE | {"value": [0.0]}]}, "tree 1: ")):
        with pytest.raises(TreeModelError, match=words):
            ensemble_from_dict(bad)
    with pytest.raises(TreeModelError, match=f"1 to {MAX_NODES}"):
        tree_from_dict({k: [0] * (MAX_NODES + 1) for k in TREE}, 2)


json_values = st.recursive(st.none() | st.booleans() | st.integers(-10, 10) | st.floats(allow_nan=True) | st.text(max_size=3),
                           lambda c: st.lists(c, max_size=6) | st.dictionaries(st.text(max_size=8), c, max_size=6),
                           max_leaves=30)


@settings(max_examples=300, deadline=None)
@given(st.dictionaries(st.sampled_from(list(TREE)), json_values, max_size=7), st.integers(0, 3))
def test_hostile_trees_are_refused_or_evaluate_finitely(tree, n_features):
    """Any JSON in a tree's place: a TreeModelError, or a tree whose every walk ends at a finite leaf."""
    try:
        t = tree_from_dict(TREE | tree, max(n_features, 1))
    except TreeModelError:
        return
    from rehearse.music.trees import TreeEnsemble

    m = TreeEnsemble(tuple(f"f{i}" for i in range(max(n_features, 1))), 0.0, (t,))
    out = m.raw(np.zeros((3, max(n_features, 1))))
    assert np.all(np.isfinite(out))
