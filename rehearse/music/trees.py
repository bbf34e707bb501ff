"""Boosted decision trees as plain arrays: read from JSON, evaluated over many rows at once with numpy.

The metrical reading's ranking model (bench/fit_meter_model.py fits it with scikit-learn's
``HistGradientBoostingClassifier`` and writes its trees to ``rehearse/data/meter_model.json``) is
evaluated here, so the analysis needs neither scikit-learn nor a pickle at run time.  Semantics are
scikit-learn's: at a split node a row goes left when its feature is ``<= threshold``, or, when the
feature is NaN, to the side ``missing_left`` names; the raw score (log-odds) is ``baseline`` plus the
leaf value of every tree (the learning rate is already in the values).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TypeGuard

import numpy as np

MAX_TREES = 5000  # a model file is read with these bounds: a hostile file cannot ask for a giant allocation
MAX_NODES = 10_000  # per tree
MAX_DEPTH = 64


class TreeModelError(ValueError):
    """A model's arrays are not a well-formed tree ensemble (what is wrong, in words)."""


@dataclass(frozen=True)
class Tree:
    """One tree as parallel node arrays (node 0 is the root)."""

    feature: np.ndarray  # int, the column a split node reads (ignored at a leaf)
    threshold: np.ndarray  # float: go left when the value is <= this
    missing_left: np.ndarray  # bool: where a NaN goes
    left: np.ndarray  # int, child node indices (ignored at a leaf)
    right: np.ndarray
    leaf: np.ndarray  # bool
    value: np.ndarray  # float, a leaf's contribution to the raw score
    depth: int  # the longest root-to-leaf path (edges)


def finite_number(v: object) -> TypeGuard[int | float]:
    """A JSON number (an int or a float, not a bool) that is finite as a float (an int too big for one is not)."""
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        return False
    try:
        return math.isfinite(v)
    except OverflowError:
        return False


def _is_kind(v: object, kind: str) -> bool:
    """A JSON scalar of the kind a tree's list holds (a bool is not a number here, nor a number a bool)."""
    if kind == "true or false":
        return isinstance(v, bool)
    if isinstance(v, bool):
        return False
    return isinstance(v, int) if kind == "whole numbers" else isinstance(v, (int, float))


# a tree's node lists in its JSON form, and what each holds
NODE_LISTS = {"feature": "whole numbers", "threshold": "numbers", "missing_left": "true or false",
              "left": "whole numbers", "right": "whole numbers", "leaf": "true or false", "value": "numbers"}


def tree_from_dict(d: dict, n_features: int) -> Tree:
    """A :class:`Tree` from its JSON form, checked: sizes, child indices that point down the tree, depth."""
    if not isinstance(d, dict) or any(not isinstance(d.get(k), list) for k in NODE_LISTS):
        raise TreeModelError(f"a tree must be an object with the lists {', '.join(NODE_LISTS)}")
    n = len(d["value"])
    if not 1 <= n <= MAX_NODES or any(len(d[k]) != n for k in NODE_LISTS):
        raise TreeModelError(f"a tree's lists must all have the same length, 1 to {MAX_NODES}")
    for k, kind in NODE_LISTS.items():
        if not all(_is_kind(v, kind) for v in d[k]):
            raise TreeModelError(f"a tree's {k!r} must hold {kind} only")
    try:
        feature = np.asarray(d["feature"], dtype=np.int64)
        left = np.asarray(d["left"], dtype=np.int64)
        right = np.asarray(d["right"], dtype=np.int64)
        threshold = np.asarray(d["threshold"], dtype=np.float64)
        value = np.asarray(d["value"], dtype=np.float64)
    except (TypeError, ValueError, OverflowError) as err:  # a whole number too big for 64 bits, say
        raise TreeModelError(f"a tree holds a number out of range ({err})") from None
    leaf = np.asarray(d["leaf"], dtype=bool)
    missing_left = np.asarray(d["missing_left"], dtype=bool)
    split = ~leaf
    if not np.all(np.isfinite(value[leaf])):
        raise TreeModelError("a leaf value is not a finite number")
    if np.any((feature[split] < 0) | (feature[split] >= n_features)):
        raise TreeModelError(f"a split reads a feature outside 0..{n_features - 1}")
    idx = np.arange(n)
    # children come after their parent: the tree has no cycle, and every walk ends at a leaf
    if np.any(split & ((left <= idx) | (right <= idx) | (left >= n) | (right >= n))):
        raise TreeModelError("a split's children must be later nodes of the same tree")
    depth_of = np.zeros(n, dtype=np.int64)
    for i in np.flatnonzero(split):  # children are later nodes, so one pass in order gives every depth
        depth_of[left[i]] = max(depth_of[left[i]], depth_of[i] + 1)
        depth_of[right[i]] = max(depth_of[right[i]], depth_of[i] + 1)
    depth = int(depth_of.max())
    if depth > MAX_DEPTH:
        raise TreeModelError(f"a tree is deeper than {MAX_DEPTH}")
    return Tree(np.where(split, feature, 0), threshold, missing_left, np.where(split, left, 0),
                np.where(split, right, 0), leaf, np.where(leaf, value, 0.0), depth)


def tree_to_dict(t: Tree) -> dict:
    """The JSON form :func:`tree_from_dict` reads."""
    return {k: getattr(t, k).tolist() for k in NODE_LISTS}  # the depth is derived again on reading


def tree_values(x: np.ndarray, t: Tree) -> np.ndarray:
    """Each row's leaf value in tree ``t`` (``x``: rows x features)."""
    node = np.zeros(len(x), dtype=np.int64)
    rows = np.arange(len(x))
    for _ in range(t.depth):
        v = x[rows, t.feature[node]]
        go_left = np.where(np.isnan(v), t.missing_left[node], v <= t.threshold[node])
        node = np.where(t.leaf[node], node, np.where(go_left, t.left[node], t.right[node]))
    return t.value[node]


@dataclass(frozen=True)
class TreeEnsemble:
    """Boosted trees on named features: raw score = baseline + the sum of the trees' leaf values."""

    features: tuple[str, ...]
    baseline: float
    trees: tuple[Tree, ...]

    def raw(self, x: np.ndarray) -> np.ndarray:
        """Raw scores (log-odds) of the rows of ``x`` (rows x len(features), NaN where a feature is missing)."""
        x = np.asarray(x, dtype=np.float64).reshape(-1, len(self.features))
        out = np.full(len(x), self.baseline)
        for t in self.trees:
            out += tree_values(x, t)
        return out

    def probability(self, x: np.ndarray) -> np.ndarray:
        """P(true) (0..1) of the rows of ``x`` for a binary classifier's trees: the logistic of :meth:`raw`."""
        return 1.0 / (1.0 + np.exp(-np.clip(self.raw(x), -50.0, 50.0)))

    def rows(self, named: list[dict[str, float]]) -> np.ndarray:
        """Rows x features from one dict per row (a name the dict lacks is 0, as the fit's design matrix has it)."""
        return np.array([[r.get(k, 0.0) for k in self.features] for r in named], dtype=np.float64).reshape(
            len(named), len(self.features))


def ensemble_from_dict(d: object) -> TreeEnsemble:
    """A :class:`TreeEnsemble` from ``{"features": [...], "baseline": b, "trees": [...]}``, checked."""
    if not isinstance(d, dict):
        raise TreeModelError("the model must be a JSON object")
    names, baseline, trees = d.get("features"), d.get("baseline"), d.get("trees")
    if not isinstance(names, list) or not names or not all(isinstance(k, str) for k in names):
        raise TreeModelError("'features' must be a list of feature names")
    if not finite_number(baseline):
        raise TreeModelError("'baseline' must be a finite number")
    if not isinstance(trees, list) or not 1 <= len(trees) <= MAX_TREES:
        raise TreeModelError(f"'trees' must be a list of 1 to {MAX_TREES} trees")
    out = []
    for i, t in enumerate(trees):
        try:
            out.append(tree_from_dict(t, len(names)))
        except TreeModelError as err:
            raise TreeModelError(f"tree {i}: {err}") from None
    return TreeEnsemble(tuple(names), float(baseline), tuple(out))


def ensemble_to_dict(e: TreeEnsemble) -> dict:
    """The JSON form :func:`ensemble_from_dict` reads."""
    return {"features": list(e.features), "baseline": e.baseline, "trees": [tree_to_dict(t) for t in e.trees]}
