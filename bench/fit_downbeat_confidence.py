"""Fit, and score, how sure each measure's downbeat is (issue 21, ninth round).

The per-measure confidence the analysis reports (``timeline --json``'s ``confidence``, the interface's unsure
measures, the song's grid confidence and its warnings) is the probability that the measure's downbeat lies
within 70 ms of a downbeat a listener marks (mir_eval's window).  The model is boosted trees (scikit-learn's HistGradientBoostingClassifier, written as arrays for
rehearse.music.trees) on the evidence rehearse.music.downbeat_confidence gathers per measure (``BeatAnalysis
.measure_evidence``); labels come from the songs' MIDI, our downbeats against the true ones.

Fitted on the meter model's training songs (bench/fit_meter_model.py's TRAIN_SEEDS: 1,920 songs), each also once
with a beat cut out mid-song (``spliced``: real songs change measure length, the generator's never do, and the
analysis lays one meter over the whole song), weighted SPLICE_WEIGHT, once laid a whole beat off (``offbeat``: the
meter and a downbeat a beat late pinned, as the analysis alone now and then lays a song), weighted OFFBEAT_WEIGHT,
and 128 click tracks (CLICK_*); nothing here
fits on the tuning, held-out or fresh sets.  ``--score`` reports, on any of bench/meter_corpus.py's sets, the
per-measure log-loss, AUC and calibration, and how the grid warning sorts the songs: those with more than a
quarter of their downbeats wrong should be warned, the rest not.

Run: nice -n 5 .venv/bin/python bench/fit_downbeat_confidence.py [--cache DIR] [--jobs 2] [--write]
     nice -n 5 .venv/bin/python bench/fit_downbeat_confidence.py --score --set heldout|fresh [--fresh-seed N]
         [--sixteenths] [--cache DIR]
"""

from __future__ import annotations

import argparse
import datetime as dt
import functools
import json
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

from bench.fit_meter_model import TRAIN_SEEDS, fit_trees, folder_of  # noqa: E402
from bench.meter_corpus import FRESH_SEED, Song, corpus, fresh_corpus, render, train_corpus, truth_of  # noqa: E402
from bench.song_rows import analysed, cached_rows  # noqa: E402
from rehearse.music import beats  # noqa: E402
from rehearse.music.audio import Audio, load_audio  # noqa: E402
from rehearse.music.downbeat_confidence import FEATURES, downbeat_probability  # noqa: E402
from rehearse.music.trees import TreeEnsemble, ensemble_to_dict  # noqa: E402

CACHE = Path("/tmp/rehearse-meter-corpus")
# bump when the evidence or the readings change: cached rows of another version are recomputed (2: unequal meters
# read on re-tracked eighths)
ROWS_VERSION = 2
SPLICE_VERSION = 2  # bump when spliced() changes (2: the last beat of a measure, not the one nearest the middle)
OFFBEAT_VERSION = 1  # bump when offbeat_pin() changes
WINDOW_S = 0.07  # a downbeat this close to a true one is right (mir_eval's F-measure window)
WRONG_SHARE = 0.25  # a song with more of its downbeats wrong than this should be warned
# boosted trees, as the meter model (bench/fit_meter_model.py); a linear model on the same evidence, with the click
# tracks, scored the fresh sets' measures worse (log-loss 0.105 against 0.074, AUC 0.920 against 0.948) and a clean
# click of 3/4 at 110 at 0.2-0.5 (the trees: 0.95)
PARAMS = {"max_iter": 300, "learning_rate": 0.05, "max_leaf_nodes": 15, "l2_regularization": 1.0,
          "min_samples_leaf": 50, "random_state": 0}
# the spliced copies' weight against the plain songs': how common a change of measure length is taken to be.
# Measured on the fresh sets (511 songs, plain and spliced; warned: grid under GRID_LOW or a stretch): 0 finds
# 192 of 496 spliced songs with over a quarter of their downbeats wrong and warns 0 of 491 right plain songs;
# 0.1: 376 and 3; 0.25: 398 and 6; 0.5: 411 and 13; 1: 425 and 22
SPLICE_WEIGHT = 0.25
# the copies laid a beat off (offbeat_pin): the analysis lays a whole song off now and then (8 of 1,582 steady
# training songs with their meter right), too rarely for the trees to learn what that looks like; refitted on the
# eleventh round's readings without them, the trees put measures whose accents and chords both sit a beat away at
# 0.94 (test_downbeat_confidence). Weighted as rare
OFFBEAT_WEIGHT = 0.1
CLICK_WEIGHT = 4.0  # 128 click tracks beside 3,840 songs: each counts as 4 songs, so clicks are 1 in 8 of the fit


def spliced(audio: Audio, pulse: np.ndarray, down: np.ndarray) -> tuple[Audio, np.ndarray]:
    """``audio`` with the last beat of the measure nearest its middle cut out, and the downbeats as they then fall.

    Real songs change measure length (a bar of 3/4 in a 4/4 song, a beat dropped in a live take); the
    generator's songs never do, and the analysis lays one meter over the whole song, so every measure after
    such a change is off by the cut.  The fit learns from both.  (``pulse``, ``down``: the song's true beats and
    downbeats, s.)
    """
    last = np.flatnonzero(np.isin(np.round(pulse[1:], 4), np.round(down, 4)))  # beats followed by a downbeat
    j = int(last[np.argmin(np.abs(pulse[last] - audio.duration_s / 2))])
    t0, t1 = float(pulse[j]), float(pulse[j + 1])
    i0, i1 = int(round(t0 * audio.sr)), int(round(t1 * audio.sr))
    cut = Audio(np.concatenate([audio.samples[:i0], audio.samples[i1:]]), audio.sr, audio.source + " (spliced)")
    return cut, np.concatenate([down[down < t0 - 1e-6], down[down >= t1 - 1e-6] - (t1 - t0)])


def offbeat_pin(pulse: np.ndarray, down: np.ndarray) -> float:
    """The beat after the true downbeat nearest the middle of the song (s): pinned as a downbeat, with the meter
    pinned too, the analysis lays every measure a beat off, as it now and then does alone."""
    return float(pulse[np.searchsorted(pulse, down[len(down) // 2] + 1e-6)])


COPIES = ("", "spliced", "offbeat")  # a song as rendered; with a beat cut out (spliced); laid a beat off (offbeat_pin)


def _version(copy: str) -> int | str:
    return {"": ROWS_VERSION, "spliced": f"{ROWS_VERSION}s{SPLICE_VERSION}",
            "offbeat": f"{ROWS_VERSION}o{OFFBEAT_VERSION}"}[copy]


def song_row(song: Song, folder: Path, copy: str = "") -> dict:
    """One song's per-measure evidence and labels (our downbeat within WINDOW_S of a true one); ``copy``: as
    rendered (""), with a beat cut out mid-song ("spliced", :func:`spliced`), or laid a beat off ("offbeat")."""
    mid, wav = render(song, folder)
    pulse, down, meter = truth_of(mid, song.seconds)
    name = song.name + (f"_{copy}" if copy else "")
    audio = load_audio(wav)
    pin = None
    if copy == "spliced":
        audio, down = spliced(audio, pulse, down)
    elif copy == "offbeat":
        pin = (meter, offbeat_pin(pulse, down))
    return _row(name, song.key, _version(copy), audio, down, meter, song.rubato, pin)


def _row(name: str, key: str, version: int | str, audio: Audio, down: np.ndarray, meter: str, rubato: float,
         pin: tuple[str, float] | None = None) -> dict:
    try:
        res = beats.analyse_audio(audio) if pin is None else beats.analyse_audio(audio, pin[0], downbeat_s=pin[1])
    except beats.BeatError as err:
        return {"name": name, "key": key, "version": version, "error": str(err)}
    ev = res.measure_evidence
    ours = res.downbeats_s[: len(ev)]
    dist = np.min(np.abs(ours[:, None] - down[None, :]), axis=1) if len(down) and len(ours) else np.full(len(ours), 9.0)
    # the last measures of a 30 s cut may start after the music stopped: not scored
    inside = ours < audio.duration_s - 0.5
    return {"name": name, "key": key, "version": version, "meter": meter, "found": res.meter,
            "rubato": rubato, "evidence": ev[inside].tolist(), "right": (dist < WINDOW_S)[inside].tolist(),
            "confidence": res.measure_confidence[: len(ev)][inside].tolist(),
            "reading_low": bool(res.reading.low) if res.reading else True,
            "warnings": list(res.warnings)}


# click tracks (rehearse's own click, what dancers record to and the tests play): their downbeat sounds a
# higher tone and no chord changes, so the chords' cue reads them otherwise than songs; tempi apart from the
# tests' clicks (100-120 bpm), noise as the tests add it (0.3 x the peak), another seed
CLICK_BPMS = (72.0, 92.0, 136.0, 168.0)
CLICK_NOISE = (0.0, 0.3)
CLICK_METERS = ("2/4", "3/4", "4/4", "6/8", "9/8", "12/8", "5/8", "7/8")
CLICK_SECONDS = 30.0


def click_song(meter: str, bpm: float, noise: float) -> tuple[Audio, np.ndarray, np.ndarray, str]:
    """rehearse's click of ``meter`` at ``bpm`` quarters per minute, CLICK_SECONDS long, with white noise at
    ``noise`` x the peak: the recording, its true beats and downbeats (s) and its name."""
    from rehearse.music.click import click_audio, click_track
    from rehearse.music.timeline import TempoMap

    num, den = map(int, meter.split("/"))
    measure_s = num * (4.0 / den) * 60.0 / bpm
    tm = TempoMap.constant(bpm, (num, den), int(np.ceil(CLICK_SECONDS / measure_s)) + 1)
    y = click_audio(click_track(tm), 22050).astype(np.float64)
    rng = np.random.default_rng(int(bpm * 10) + num * 7 + den)
    y = y + noise * float(np.max(np.abs(y))) * rng.standard_normal(len(y))
    name = f"click_{meter.replace('/', '-')}_{bpm:g}_{noise:g}"
    g = tm.grid()
    keep = g.seconds < CLICK_SECONDS
    pulse, down = g.seconds[keep & (g.level <= 1)], g.seconds[keep & (g.level == 0)]
    return Audio(np.clip(y, -1, 1).astype(np.float32), 22050, name), pulse, down, name


def click_row(args: tuple[str, float, float, bool]) -> dict:
    """One click track's row (as :func:`song_row`): ``meter`` at ``bpm`` quarters per minute, 30 s, with noise
    at ``noise`` x the peak, ``splice``d or not."""
    meter, bpm, noise, splice = args
    audio, pulse, down, name = click_song(meter, bpm, noise)
    if splice:
        audio, down = spliced(audio, pulse, down)
        name += "_spliced"
    return _row(name, name, _version("spliced" if splice else ""), audio, down, meter, 0.0)


def load_rows(songs: list[Song], folder: Path, jobs: int, cached: bool = True, copy: str = "") -> list[dict]:
    """Every song's row, from ``folder``/downbeat_rows where its key and ROWS_VERSION match (``cached``), else
    analysed.  (What a row holds besides the evidence and the labels, the installed model's confidence and
    warnings, is stale once the model is refitted: scoring analyses afresh.)"""
    rows, took = cached_rows(songs, folder / "downbeat_rows", _version(copy),
                             functools.partial(song_row, folder=folder, copy=copy), jobs, cached,
                             f"_{copy}" if copy else "")
    print(f"  {took}", flush=True)
    return [rows[s.name] for s in songs if "error" not in rows[s.name]]


def matrices(rows: list[dict]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Evidence (measures x features), labels and each measure's song index."""
    x = [np.asarray(r["evidence"], dtype=float).reshape(-1, len(FEATURES)) for r in rows]
    y = [np.asarray(r["right"], dtype=bool) for r in rows]
    g = [np.full(len(a), i) for i, a in enumerate(x)]
    return np.vstack(x), np.concatenate(y), np.concatenate(g)


def song_weights(rows: list[dict], g: np.ndarray) -> np.ndarray:
    """Per measure: SPLICE_WEIGHT for a spliced copy's, OFFBEAT_WEIGHT for one laid a beat off, 1 for a plain
    song's, each x CLICK_WEIGHT for a click's."""
    return np.array([(SPLICE_WEIGHT if r["name"].endswith("_spliced") else
                      OFFBEAT_WEIGHT if r["name"].endswith("_offbeat") else 1.0)
                     * (CLICK_WEIGHT if r["name"].startswith("click_") else 1.0) for r in rows])[g]


def fit(x: np.ndarray, y: np.ndarray, w: np.ndarray | None = None) -> TreeEnsemble:
    """Boosted trees on the evidence (``w``: per-measure weights), as rehearse.music.trees evaluates them."""
    return fit_trees(x, y, PARAMS, list(FEATURES), w)


def log_loss(p: np.ndarray, y: np.ndarray) -> float:
    """scikit-learn's log-loss, probabilities clipped to 1e-4..1-1e-4 (one sure miss does not swamp a set)."""
    from sklearn.metrics import log_loss as sk_log_loss

    return float(sk_log_loss(y, np.clip(p, 1e-4, 1 - 1e-4), labels=[False, True]))


def auc(p: np.ndarray, y: np.ndarray) -> float:
    """P(a right measure scores above a wrong one) (scikit-learn's ROC AUC); nan without both."""
    from sklearn.metrics import roc_auc_score

    return float(roc_auc_score(y, p)) if 0 < y.sum() < len(y) else float("nan")


MEASURE_BINS = (0.0, 0.1, 0.3, 0.5, 0.7, 0.9, 1.01)


def calibration(p: np.ndarray, y: np.ndarray, edges: tuple[float, ...] = MEASURE_BINS, unit: str = "measures") -> str:
    """Per bin of the probabilities ``p`` (between ``edges``): how many ``unit``, what they said, how many were
    right (``y``)."""
    parts = []
    for lo, hi in zip(edges[:-1], edges[1:]):
        s = (p >= lo) & (p < hi)
        if s.any():
            parts.append(f"[{lo:.2f},{min(hi, 1):.2f}) {int(s.sum())} {unit}: said {p[s].mean():.2f}, "
                         f"right {y[s].mean():.2f}")
    return "; ".join(parts)


def cross_validated(x: np.ndarray, y: np.ndarray, g: np.ndarray, w: np.ndarray, folds: int = 5) -> np.ndarray:
    """Each measure's probability from a model fitted without its song's fold."""
    out = np.zeros(len(y))
    fold = g % folds
    for f in range(folds):
        out[fold == f] = downbeat_probability(x[fold == f], fit(x[fold != f], y[fold != f], w[fold != f]))
    return out


def warned_grid(row: dict) -> bool:
    """Whether the analysis warned about where this song's measures fall."""
    return any(w.startswith("unsure where") for w in row["warnings"])


def _names(names: list[str], at_most: int = 8) -> str:
    return ", ".join(names[:at_most]) + (f" and {len(names) - at_most} more" if len(names) > at_most else "")


def report(rows: list[dict], p: np.ndarray, y: np.ndarray, what: str) -> None:
    print(f"{what}: {len(rows)} songs, {len(y)} measures, {int((~y).sum())} downbeats wrong")
    print(f"  log-loss {log_loss(p, y):.4f}, AUC {auc(p, y):.3f}")
    print(f"  calibration: {calibration(p, y)}")
    off = [bool(r["right"]) and 1 - float(np.mean(r["right"])) > WRONG_SHARE for r in rows]
    wrong = [r for r, o in zip(rows, off) if o]
    fine = [r for r, o in zip(rows, off) if not o]
    print(f"  songs with over {WRONG_SHARE:.0%} of downbeats wrong: {len(wrong)}; grid-warned "
          f"{sum(warned_grid(r) for r in wrong)}, warned at all {sum(bool(r['warnings']) for r in wrong)} "
          f"({_names([r['name'] for r in wrong if not r['warnings']]) or 'none unwarned'}); "
          f"the other {len(fine)} songs grid-warned {sum(warned_grid(r) for r in fine)}, warned at all "
          f"{sum(bool(r['warnings']) for r in fine)}")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter, epilog=__doc__)
    ap.add_argument("--cache", type=Path, default=CACHE,
                    help="rendered songs (the training sets in CACHE-train-SEED beside it; a fresh set's own folder)")
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--write", action="store_true", help="write rehearse/data/downbeat_confidence.json")
    ap.add_argument("--score", action="store_true", help="score the installed model on --set instead of fitting")
    ap.add_argument("--set", choices=("heldout", "fresh"), default="heldout")
    ap.add_argument("--fresh-seed", type=int, default=FRESH_SEED)
    ap.add_argument("--sixteenths", action="store_true", help="the fresh set with sixteenth hi-hats")
    ap.add_argument("--splice", action="store_true", help="score the set's songs with a beat cut out mid-song")
    args = ap.parse_args()
    if args.score:
        if args.set == "heldout":
            songs, folder = [s for s in corpus() if s.split == "heldout"], args.cache
        else:  # a fresh set other than 2612 has its own --cache (bench/meter_corpus.py: the names are the same)
            songs, folder = fresh_corpus(args.fresh_seed, sixteenths=args.sixteenths), args.cache
        rows = load_rows(songs, folder, args.jobs, cached=False, copy="spliced" if args.splice else "")
        _, y, _ = matrices(rows)
        p = np.concatenate([np.asarray(r["confidence"], dtype=float) for r in rows])
        report(rows, p, y, f"{args.set}" + (f" {args.fresh_seed}" if args.set == "fresh" else "")
               + (", spliced" if args.splice else ""))
        return 0
    t0 = time.perf_counter()
    rows = []
    for seed in TRAIN_SEEDS:
        for copy in COPIES:
            rows += load_rows(train_corpus(seed), folder_of(args.cache, seed), args.jobs, copy=copy)
    clicks = [(m, b, n, sp) for m in CLICK_METERS for b in CLICK_BPMS for n in CLICK_NOISE for sp in (False, True)]
    rows += analysed(click_row, clicks, args.jobs, "click tracks")
    x, y, g = matrices(rows)
    w = song_weights(rows, g)
    cv = cross_validated(x, y, g, w)
    spliced_song = np.array([r["name"].endswith("_spliced") for r in rows])[g]
    offbeat = np.array([r["name"].endswith("_offbeat") for r in rows])[g]
    click = np.array([r["name"].startswith("click_") for r in rows])[g]
    plain = ~spliced_song & ~offbeat & ~click
    for what, sel in (("plain", plain), ("spliced", spliced_song & ~click), ("laid a beat off", offbeat),
                      ("click tracks, plain and spliced", click)):
        print(f"training songs, {what}, 5-fold cross-validated: {len(np.unique(g[sel]))} songs, {int(sel.sum())} "
              f"measures, {int((~y[sel]).sum())} downbeats wrong; log-loss {log_loss(cv[sel], y[sel]):.4f}, "
              f"AUC {auc(cv[sel], y[sel]):.3f}")
        print(f"  calibration: {calibration(cv[sel], y[sel])}")
    model = fit(x, y, w)
    print(f"  {len(model.trees)} trees")
    print(f"  took {time.perf_counter() - t0:.0f} s")
    if args.write:
        out = REPO / "rehearse" / "data" / "downbeat_confidence.json"
        data = ensemble_to_dict(model) | {"fitted": dt.date.today().isoformat(),
                  "training_set": {"corpus": "bench/meter_corpus.py --set train", "seeds": list(TRAIN_SEEDS),
                                   "songs": len(rows), "measures": int(len(y))},
                  "spliced_weight": SPLICE_WEIGHT, "offbeat_weight": OFFBEAT_WEIGHT, "click_weight": CLICK_WEIGHT,
                  "cross_validated": {"plain": {"log_loss": round(log_loss(cv[plain], y[plain]), 4),
                                                "auc": round(auc(cv[plain], y[plain]), 4)},
                                      "spliced": {"log_loss": round(log_loss(cv[spliced_song], y[spliced_song]), 4),
                                                  "auc": round(auc(cv[spliced_song], y[spliced_song]), 4)}},
                  "label": f"our downbeat within {WINDOW_S * 1000:.0f} ms of a true one",
                  "script": "bench/fit_downbeat_confidence.py --write"}
        out.write_text(json.dumps(data) + "\n")
        print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
