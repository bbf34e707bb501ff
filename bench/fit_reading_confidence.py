"""Fit, and score, how sure the song's reading is (issue 21, tenth round).

The song's confidence that ``rehearse timeline SONG.wav`` prints ("3/4 at 95 bpm, 0.81"), puts in ``--json``
and warns under is the probability that the reading is right: its meter is the song's and its tapped pulse
within 20 % of the true one (bench/meter_corpus.py's meter right and tempo level right).  The model is boosted
trees (scikit-learn's HistGradientBoostingClassifier, written as arrays for rehearse.music.trees) on the
evidence rehearse.music.reading_confidence gathers per song (``BeatAnalysis.reading_evidence``).

Fitted on calibration songs: bench/meter_corpus.py's CALIBRATION_SEEDS and CALIBRATION16_SEEDS, 960 songs of
the training kind that neither the meter model nor the downbeat model was fitted on, so the analysis reads
them as it reads a new song (its readings on the training songs are fitted ones, and too often right), and 64
of rehearse's click tracks at tempi neither the downbeat model's clicks nor the tests' have (CLICK_BPMS).
Nothing here fits on the tuning, held-out or fresh sets.  The warning threshold (beats.LOW_CONFIDENCE) is
chosen on the cross-validated figures printed here.  ``--score`` reports the installed model on any of
those sets: log-loss, AUC, calibration, and how many wrong and right readings the warning (under
beats.LOW_CONFIDENCE) falls on.

Run: nice -n 5 .venv/bin/python bench/fit_reading_confidence.py [--cache DIR] [--jobs 2] [--write]
     nice -n 5 .venv/bin/python bench/fit_reading_confidence.py --score --set heldout|fresh [--fresh-seed N]
         [--sixteenths] [--cache DIR]
"""

from __future__ import annotations

import argparse
import datetime as dt
import functools
import json
import sys
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

from bench.fit_downbeat_confidence import (  # noqa: E402
    CLICK_METERS,
    CLICK_NOISE,
    CLICK_SECONDS,
    auc,
    calibration,
    click_song,
    log_loss,
)
from bench.fit_meter_model import fit_trees  # noqa: E402
from bench.meter_corpus import (  # noqa: E402
    CALIBRATION16_SEEDS,
    CALIBRATION_SEEDS,
    FRESH_SEED,
    Song,
    corpus,
    fresh_corpus,
    render,
    tempo_level_wrong,
    train_corpus,
    truth_of,
)
from bench.song_rows import analysed, cached_rows  # noqa: E402
from rehearse.music import beats  # noqa: E402
from rehearse.music.audio import Audio, load_audio  # noqa: E402
from rehearse.music.reading_confidence import FEATURES, reading_probability  # noqa: E402
from rehearse.music.trees import TreeEnsemble, ensemble_to_dict  # noqa: E402

CACHE = Path("/tmp/rehearse-meter-corpus")
# bump when the evidence or the readings change: cached rows of another version are recomputed (5: unequal meters
# read on re-tracked eighths; cues agree on one reading, not on one meter and level)
ROWS_VERSION = 5
# few songs (1,022, 125 wrong): shallow trees, many songs per leaf.  Over 5-fold CV, 300 rounds, 4 or 15 leaves,
# 40 songs a leaf or an L2 of 5 all came within 0.01 of this log-loss and 0.007 of its AUC
PARAMS = {"max_iter": 150, "learning_rate": 0.05, "max_leaf_nodes": 7, "l2_regularization": 1.0,
          "min_samples_leaf": 20, "random_state": 0}
FOLDS = 5
SONG_BINS = (0.0, 0.3, 0.5, 0.7, 0.9, 0.97, 1.01)  # calibration's bins: most songs are read at 0.97 or more


def calibration_folder(cache: Path, seed: int) -> Path:
    return Path(f"{cache}-cal-{seed}")


def song_row(song: Song, folder: Path) -> dict:
    """One song's evidence and label (meter right and tempo level right) and what it was read as."""
    mid, wav = render(song, folder)
    pulse, _, meter = truth_of(mid, song.seconds)
    base = {"name": song.name, "key": song.key, "version": ROWS_VERSION, "meter": meter, "rubato": song.rubato}
    return _row(base, load_audio(wav), pulse, meter, song.seconds)


def _row(base: dict, audio: Audio, pulse: np.ndarray, meter: str, seconds: float) -> dict:
    try:
        res = beats.analyse_audio(audio)
    except beats.BeatError as err:
        return base | {"error": str(err)}
    g = res.tempo_map.grid()
    ours = g.seconds[(g.level <= 1) & (g.seconds < seconds)]
    meter_ok = res.meter.split()[0] == meter
    tempo_wrong = tempo_level_wrong(pulse, ours)
    return base | {"found": res.meter, "meter_ok": meter_ok, "tempo_wrong": tempo_wrong,
                   "right": bool(meter_ok and not tempo_wrong), "evidence": res.reading_evidence().tolist()}


# rehearse's click tracks, at tempi neither the downbeat model's clicks (72, 92, 136, 168) nor the tests' (100-120)
# have: a click's downbeat is a higher tone over no chords, and songs never teach that
CLICK_BPMS = (84.0, 128.0, 150.0, 184.0)


def click_row(args: tuple[str, float, float]) -> dict:
    meter, bpm, noise = args
    audio, pulse, _, name = click_song(meter, bpm, noise)
    return _row({"name": name, "key": name, "version": ROWS_VERSION, "meter": meter, "rubato": 0.0}, audio, pulse,
                meter, CLICK_SECONDS)


def load_rows(songs: list[Song], folder: Path, jobs: int, cached: bool = True) -> list[dict]:
    """Every song's row, from ``folder``/reading_rows where its key and ROWS_VERSION match (``cached``), else
    analysed; the songs the analysis refuses are left out (they are told so)."""
    rows, took = cached_rows(songs, folder / "reading_rows", ROWS_VERSION, functools.partial(song_row, folder=folder),
                             jobs, cached)
    print(f"  {took}", flush=True)
    return [rows[s.name] for s in songs if "error" not in rows[s.name]]


def matrix(rows: list[dict]) -> tuple[np.ndarray, np.ndarray]:
    x = np.array([r["evidence"] for r in rows], dtype=float).reshape(-1, len(FEATURES))
    return x, np.array([r["right"] for r in rows], dtype=bool)


def fit(x: np.ndarray, y: np.ndarray, params: dict | None = None) -> TreeEnsemble:
    """Boosted trees on the evidence, as rehearse.music.trees evaluates them."""
    return fit_trees(x, y, params or PARAMS, list(FEATURES))


def cross_validated(x: np.ndarray, y: np.ndarray, params: dict | None = None) -> np.ndarray:
    """Each song's probability from a model fitted without its fold."""
    out = np.zeros(len(y))
    fold = np.arange(len(y)) % FOLDS
    for f in range(FOLDS):
        out[fold == f] = reading_probability(x[fold == f], fit(x[fold != f], y[fold != f], params))
    return out


def warned_at(p: np.ndarray, y: np.ndarray, threshold: float, meter_wrong: np.ndarray | None = None) -> str:
    text = (f"under {threshold:g}: wrong readings warned {int(np.sum(~y & (p < threshold)))}/{int(np.sum(~y))}"
            + (f" (wrong meters {int(np.sum(meter_wrong & (p < threshold)))}/{int(np.sum(meter_wrong))})"
               if meter_wrong is not None else ""))
    return text + f", right ones {int(np.sum(y & (p < threshold)))}/{int(np.sum(y))}"


def report(label: str, p: np.ndarray, y: np.ndarray, thresholds: tuple[float, ...],
           meter_wrong: np.ndarray | None = None) -> None:
    print(f"{label}: {len(y)} songs, {int(np.sum(~y))} wrong; log-loss {log_loss(p, y):.3f}, AUC {auc(p, y):.3f}")
    print(f"  calibration: {calibration(p, y, SONG_BINS, 'songs')}")
    for t in thresholds:
        print(f"  {warned_at(p, y, t, meter_wrong)}")


def score_set(args: argparse.Namespace) -> None:
    songs = (fresh_corpus(args.fresh_seed, sixteenths=args.sixteenths) if args.set == "fresh"
             else [s for s in corpus() if s.split == args.set])
    rows = load_rows(songs, args.cache, args.jobs, cached=not args.fresh_rows)
    x, y = matrix(rows)
    p = reading_probability(x, beats.reading_confidence_model())
    report(f"{args.set} {args.fresh_seed if args.set == 'fresh' else ''} (installed model)", p, y,
           (beats.LOW_CONFIDENCE,), np.array([not r["meter_ok"] for r in rows]))
    for r, q in zip(rows, p):
        if not r["right"] and q >= beats.LOW_CONFIDENCE:
            print(f"  unwarned wrong: {r['name']} {r['meter']} -> {r['found']} at {q:.2f}")


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--cache", type=Path, default=CACHE, help="renderings and rows (meter_corpus.py's)")
    ap.add_argument("--jobs", type=int, default=2, help="songs analysed at once")
    ap.add_argument("--write", action="store_true", help="write rehearse/data/reading_confidence.json")
    ap.add_argument("--out", type=Path, default=beats.READING_CONFIDENCE_FILE)
    ap.add_argument("--score", action="store_true", help="score the installed model on --set instead of fitting")
    ap.add_argument("--set", choices=("tuning", "heldout", "fresh"), default="heldout")
    ap.add_argument("--fresh-seed", type=int, default=FRESH_SEED)
    ap.add_argument("--sixteenths", action="store_true")
    ap.add_argument("--no-clicks", action="store_true", help="fit on the calibration songs alone")
    ap.add_argument("--fresh-rows", action="store_true", help="analyse again instead of reading cached rows")
    args = ap.parse_args(argv)
    if args.score:
        score_set(args)
        return
    rows: list[dict] = []
    for seed in (*CALIBRATION_SEEDS, *CALIBRATION16_SEEDS):
        rows += load_rows(train_corpus(seed), calibration_folder(args.cache, seed), args.jobs,
                          cached=not args.fresh_rows)
    if not args.no_clicks:
        rows += analysed(click_row, [(m, b, n) for m in CLICK_METERS for b in CLICK_BPMS for n in CLICK_NOISE],
                         args.jobs, "click tracks")
    x, y = matrix(rows)
    thresholds = (0.5, 0.8, 0.9, 0.95, 0.97, 0.99, 0.995)
    cv = cross_validated(x, y)
    click = np.array([r["name"].startswith("click_") for r in rows])
    mw = np.array([not r["meter_ok"] for r in rows])
    report(f"boosted trees, {FOLDS}-fold CV", cv, y, thresholds, mw)
    if click.any():
        report("  the calibration songs", cv[~click], y[~click], thresholds, mw[~click])
        report("  the click tracks", cv[click], y[click], (beats.LOW_CONFIDENCE,), mw[click])
    from sklearn.linear_model import LogisticRegression
    from sklearn.pipeline import make_pipeline
    from sklearn.preprocessing import StandardScaler

    lin = np.zeros(len(y))
    fold = np.arange(len(y)) % FOLDS
    for f in range(FOLDS):
        m = make_pipeline(StandardScaler(), LogisticRegression(C=1.0, max_iter=1000)).fit(x[fold != f], y[fold != f])
        lin[fold == f] = m.predict_proba(x[fold == f])[:, 1]
    report(f"logistic regression, {FOLDS}-fold CV", lin, y, thresholds, mw)
    model = fit(x, y)
    if args.write:
        data = {"about": "song reading confidence of rehearse/music/beats.py: boosted trees fitted by "
                         "bench/fit_reading_confidence.py (P(meter and tempo level right))",
                "training_set": {"corpus": "bench/meter_corpus.py CALIBRATION_SEEDS, CALIBRATION16_SEEDS",
                                 "songs": int(np.sum(~click)), "click_tracks": int(np.sum(click)),
                                 "wrong": int(np.sum(~y)), "params": PARAMS},
                "date": dt.datetime.now(dt.UTC).strftime("%Y-%m-%d %H:%M UTC"),
                "cv": {"log_loss": round(log_loss(cv, y), 4), "auc": round(auc(cv, y), 4)}} | ensemble_to_dict(model)
        args.out.write_text(json.dumps(data, separators=(",", ":")) + "\n")
        print(f"wrote {args.out} ({args.out.stat().st_size / 1e3:.0f} kB)")


if __name__ == "__main__":
    main()
