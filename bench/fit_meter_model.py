"""Fit the metrical reading's ranking model: boosted trees on the training corpus (issue 21, fifth round).

The fourth round's conditional logit (bench/fit_meter_weights.py) is linear in the readings' features,
and no linear weights read more than 73 % of the training songs' meters right under cross-validation.
Here scikit-learn's HistGradientBoostingClassifier learns, per candidate reading (meter, level), whether
it is the true one, from the same features (beats.reading_features); the song's reading is the candidate
with the highest raw score, and its probability the softmax of the raw scores over the song's candidates
at a temperature fitted on the cross-validated scores.  The trees are written as arrays to
rehearse/data/meter_model.json (rehearse.music.trees evaluates them; no scikit-learn or pickle at run time).

Training songs: TRAIN_SEEDS, 160 songs each (bench/meter_corpus.py's generator and mix, 20 per meter,
seeds apart from the tuning, held-out and fresh sets'), rendered and analysed here where not cached
(``--cache`` for the first seed, ``--cache``-train-SEED for the others).  The real-file tests' recordings
(fit_meter_weights.anchor_rows) join every training fold as ANCHOR_WEIGHT songs each, as in the fourth
round: the tests that read them are not an independent check of the model.  Nothing here looks at the
tuning, held-out or fresh sets.  The single cues of the song's confidence stay the linear weights' (the
confidence itself is bench/fit_reading_confidence.py's; until its tenth round this fit also chose the factors
that confidence was made of).

Run: nice -n 5 .venv/bin/python bench/fit_meter_model.py [--cache DIR] [--jobs 2] [--seeds N ...] [--write]
"""

from __future__ import annotations

import argparse
import datetime as dt
import json
import os
import sys
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

from bench import fit_meter_weights as fmw  # noqa: E402
from bench.meter_corpus import METER_SHAPES, TRAIN16_SEEDS, TRAIN_SEED, train_corpus  # noqa: E402
from rehearse.music import beats, trees  # noqa: E402

TRAIN_SEEDS = (TRAIN_SEED, 4141, 5151, 6161, 7171, 8181, 9191, 10101, 11111, 12121, *TRAIN16_SEEDS)
ANCHOR_WEIGHT = 5.0
# chosen on the training songs' 5-fold CV (800 songs, 2026-12-21): 300 rounds at 0.05 with 15 leaves
# read 89 % of meters right against the conditional logit's 73 % on the same songs and folds
PARAMS = {"max_iter": 300, "learning_rate": 0.05, "max_leaf_nodes": 15, "l2_regularization": 1.0,
          "early_stopping": True, "random_state": 0}
TEMPERATURES = np.exp(np.linspace(np.log(0.3), np.log(5.0), 60))


def folder_of(cache: Path, seed: int) -> Path:
    return cache if seed == TRAIN_SEED else Path(f"{cache}-train-{seed}")


def training_rows(cache: Path, seeds: tuple[int, ...], jobs: int) -> list[dict]:
    rows: list[dict] = []
    for seed in seeds:
        got, took = fmw.load_rows(train_corpus(seed), folder_of(cache, seed), jobs)
        print(f"  seed {seed}: {took}", flush=True)
        rows += got
    return rows


def matrix(d: fmw.Design, idx) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Candidates of songs ``idx`` as rows (features in ``d.names`` order), is-true labels, song index."""
    xs, ys, song = [], [], []
    for i in idx:
        xs.append(d.x[i])
        ys.append(np.arange(len(d.x[i])) == d.true[i])
        song.append(np.full(len(d.x[i]), i))
    return np.vstack(xs), np.concatenate(ys), np.concatenate(song)


def train(d: fmw.Design, idx, anchors: fmw.Design | None, anchor_weight: float):
    from sklearn.ensemble import HistGradientBoostingClassifier

    x, y, _ = matrix(d, idx)
    w = np.ones(len(y))
    if anchors is not None:
        xa, ya, _ = matrix(anchors, range(len(anchors.x)))
        x, y, w = np.vstack([x, xa]), np.concatenate([y, ya]), np.concatenate([w, np.full(len(ya), anchor_weight)])
    return HistGradientBoostingClassifier(**PARAMS).fit(x, y, sample_weight=w)


def export(clf, names: list[str]) -> trees.TreeEnsemble:
    """The classifier's trees as a TreeEnsemble (checked against its own decision_function by the caller)."""
    out = []
    for (pred,) in clf._predictors:  # one tree per round (binary: one output)
        n = pred.nodes
        if np.any(n["is_categorical"]):
            raise SystemExit("categorical splits are not supported by rehearse.music.trees")
        out.append(trees.tree_from_dict({
            "feature": n["feature_idx"].tolist(), "threshold": n["num_threshold"].tolist(),
            "missing_left": n["missing_go_to_left"].astype(bool).tolist(), "left": n["left"].tolist(),
            "right": n["right"].tolist(), "leaf": n["is_leaf"].astype(bool).tolist(), "value": n["value"].tolist()},
            len(names)))
    return trees.TreeEnsemble(tuple(names), float(np.ravel(clf._baseline_prediction)[0]), tuple(out))


def fit_trees(x: np.ndarray, y: np.ndarray, params: dict, names: list[str],
              weight: np.ndarray | None = None) -> trees.TreeEnsemble:
    """scikit-learn's HistGradientBoostingClassifier with ``params`` on rows ``x`` (``names`` their columns),
    labels ``y`` and per-row ``weight``, as a TreeEnsemble checked against the classifier's own raw scores."""
    from sklearn.ensemble import HistGradientBoostingClassifier

    clf = HistGradientBoostingClassifier(**params).fit(x, y, sample_weight=weight)
    model = export(clf, names)
    probe = x[:2000]
    gap = float(np.max(np.abs(model.raw(probe) - clf.decision_function(probe))))
    if gap > 1e-6:
        raise SystemExit(f"the exported trees differ from scikit-learn's by {gap:g}")
    return model


def softmax(raw: np.ndarray, temp: float) -> np.ndarray:
    p = np.exp((raw - raw.max()) / temp)
    return p / p.sum()


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--cache", type=Path, default=Path("/tmp/rehearse-meter-corpus"))
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--seeds", type=int, nargs="+", default=list(TRAIN_SEEDS), help="training sets (160 songs each)")
    ap.add_argument("--anchor-weight", type=float, default=ANCHOR_WEIGHT)
    ap.add_argument("--write", action="store_true", help="write rehearse/data/meter_model.json")
    ap.add_argument("--out", type=Path, default=beats.MODEL_FILE)
    args = ap.parse_args(argv)
    print(f"load: {' '.join(f'{v:.2f}' for v in os.getloadavg())} (1, 5, 15 min) on {os.cpu_count()} cores")
    rows = training_rows(args.cache, tuple(args.seeds), args.jobs)
    empty = [r["song"]["name"] for r in rows if not r["candidates"]]
    rows = [r for r in rows if r["candidates"]]
    # the per-meter one-hots are left out as in the conditional logit (they learn the corpus' even meter mix)
    d = fmw.design(rows, keep=lambda k: not k.startswith("meter:"))
    names = d.names
    arows = fmw.anchor_rows(args.cache)
    anchors = fmw.design(arows, names)
    missing = sum(r["true"] is None for r in rows)
    print(f"training: {len(rows) + len(empty)} songs ({len(empty)} with no steady pulse, {missing} more without the "
          f"true reading among the candidates); {len(arows)} anchors x {args.anchor_weight:g}; {len(names)} features")
    fold = fmw.folds_of(rows)
    raw_cv: dict[int, np.ndarray] = {}
    for k in range(fmw.FOLDS):
        clf = train(d, np.flatnonzero(fold != k), anchors, args.anchor_weight)
        te = np.flatnonzero(fold == k)
        x, _, song = matrix(d, te)
        raw = clf.decision_function(x)
        for i in te:
            raw_cv[int(i)] = raw[song == i]
        print(f"  fold {k + 1}/{fmw.FOLDS} done", flush=True)
    have = [i for i in range(len(rows)) if d.true[i] >= 0]

    def log_loss(temp: float) -> float:
        return float(-np.mean([np.log(max(softmax(raw_cv[i], temp)[d.true[i]], 1e-12)) for i in have]))

    temp = float(min(TEMPERATURES, key=log_loss))
    probs = {i: softmax(raw_cv[i], temp) for i in range(len(rows))}
    outs = [fmw.outcome_of(r, probs[i], int(d.true[i])) for i, r in enumerate(rows)]
    print(f"boosted trees, {fmw.FOLDS}-fold CV: {fmw.figures(outs)}; temperature {temp:.3f}")
    print(f"  CV calibration: {fmw.calibration(outs)}")
    for meter in METER_SHAPES:
        print(f"  CV {meter:>5}: {fmw.figures([o for o, r in zip(outs, rows) if r['truth'] == meter])}")
    clf = train(d, np.arange(len(rows)), anchors, args.anchor_weight)
    model = export(clf, names)
    x, _, _ = matrix(d, range(len(rows)))
    gap = float(np.max(np.abs(model.raw(x) - clf.decision_function(x))))
    print(f"final model: {len(model.trees)} trees; exported raw scores differ from scikit-learn's by at most {gap:.2e}")
    if gap > 1e-9:
        raise SystemExit("the exported trees do not reproduce the classifier")
    xa, _, sa = matrix(anchors, range(len(arows)))
    raw_a = model.raw(xa)
    for i, r in enumerate(arows):
        p = softmax(raw_a[sa == i], temp)
        c = r["candidates"][int(np.argmax(p))]
        print(f"  anchor {r['song']['name']:58} {r['truth']:>5} -> {c['meter']:<9} level {c['level']} "
              f"{'ok' if c['meter'] == r['truth'] else 'WRONG'} p {p.max():.2f}")
    if args.write:
        cv_ok = sum(o.meter_ok for o in outs)
        data = {"about": "metrical reading ranking model of rehearse/music/beats.py: boosted trees fitted by "
                         "bench/fit_meter_model.py (scikit-learn HistGradientBoostingClassifier, is-true per candidate)",
                "training_set": {"corpus": "bench/meter_corpus.py --set train", "seeds": list(args.seeds),
                                 "songs": len(rows) + len(empty), "anchors": len(arows),
                                 "anchor_weight": args.anchor_weight, "params": PARAMS},
                "date": dt.datetime.now(dt.UTC).strftime("%Y-%m-%d %H:%M UTC"),
                "cv_meter_right": f"{cv_ok}/{len(outs)}", "temperature": round(temp, 4)} | trees.ensemble_to_dict(model)
        args.out.write_text(json.dumps(data, separators=(",", ":")) + "\n")
        print(f"wrote {args.out} ({args.out.stat().st_size / 1e6:.1f} MB)")


if __name__ == "__main__":
    main()
