"""Meter, tempo level and downbeats on songs nobody tuned for (issue 21): a generated corpus.

64 General MIDI grooves are written with mido at bench time (never committed as
audio): 8 meters (2/4, 3/4, 4/4, 6/8, 9/8, 12/8, 5/8, 7/8) x 8 songs, tactus tempi
of 45-200 per minute (eighths 150-390 in compound and additive meters), some with a
tempo ramp (+-20 % over the song) and some with rubato (a smooth random tempo wander
of +-10 %, a ritardando into every 8th measure), five instrumentations (drums only,
no drums, piano, strings, pop band), rendered with fluidsynth through two Debian
soundfonts (TimGM6mb: timgm6mb-soundfont; FluidR3_GM: fluid-soundfont-gm) and
left dry or put through sox (reverb, compression) or mixed with noise.

The split is fixed and documented: per meter, ``random.Random(2121 + meter index)``
shuffles the 8 songs, the first 4 are the *tuning* set and the other 4 the
*held-out* set (32 + 32).  Only the tuning set may be looked at while choosing
weights or priors in rehearse/music/beats.py; held-out figures are the claim.

Ground truth is each MIDI file's own tempo map (rehearse.music.midifile), scored
as bench/audio.py does with mir_eval's +-70 ms F-measure: beat F at the tactus
level (quarters in x/4, dotted quarters in 6/8, 9/8, 12/8, the 2+3 / 2+2+3 groups
in 5/8 and 7/8: TempoMap.grid level <= 1), downbeat F, meter right (numerator and
denominator), and the tempo-level error rate: the median tactus interval found is
more than 20 % off the true one (an octave, or 3:2 between 6/8 and 3/4).
Plain librosa (librosa.beat.beat_track) is scored on beats beside ours.

Run: .venv/bin/python bench/meter_corpus.py [--cache DIR] [--set tuning|heldout|all] [--json OUT]
[--set fresh [--fresh-seed N] [--sixteenths]: 64 songs from the same generator and mix with new seeds, split
"fresh"; --sixteenths gives the drums and pop songs sixteenth hi-hats]
[--set train [--train-seed N]: render the 160-song training set (20 per meter, same mix, TRAIN_SEED 3131) that
bench/fit_meter_weights.py fits the reading weights on; nothing is scored on it]
[--check-warnings: exit 1 unless every wrong meter on the held-out (or fresh) set is warned]
(needs fluidsynth, timgm6mb-soundfont, fluid-soundfont-gm, sox).  Rendering is cached
in --cache (default /tmp/rehearse-meter-corpus) by the song's parameters.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import random
import shutil
import subprocess
import sys
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

SOUNDFONTS = {"timgm6mb": "/usr/share/sounds/sf2/TimGM6mb.sf2", "fluidr3": "/usr/share/sounds/sf2/FluidR3_GM.sf2"}
# name -> (eighths per measure, grouping in eighths, MIDI numerator, denominator)
METER_SHAPES: dict[str, tuple[int, tuple[int, ...], int, int]] = {
    "2/4": (4, (2, 2), 2, 4),
    "3/4": (6, (2, 2, 2), 3, 4),
    "4/4": (8, (2, 2, 2, 2), 4, 4),
    "6/8": (6, (3, 3), 6, 8),
    "9/8": (9, (3, 3, 3), 9, 8),
    "12/8": (12, (3, 3, 3, 3), 12, 8),
    "5/8": (5, (2, 3), 5, 8),
    "7/8": (7, (2, 2, 3), 7, 8),
}
# eighths per minute at the start, per meter: tactus 60-200 in x/4 (a waltz 80-200), dotted quarters
# 50-130 in 6/8 (a jig is ~120), 45-110 in 9/8 and 12/8, and 160-380 eighths in the additive meters
EIGHTH_RANGE = {"2/4": (160, 400), "3/4": (160, 400), "4/4": (130, 360), "6/8": (150, 390), "9/8": (135, 330),
                "12/8": (135, 300), "5/8": (160, 380), "7/8": (160, 380)}
BANDS = ("drums", "nodrums", "piano", "strings", "pop")
EFFECTS = ("dry", "reverb", "noise", "compress")
SPLIT_SEED = 2121
SONGS_PER_METER = 8
TUNING_PER_METER = 4
SR = 22_050
TPQ = 480
EIGHTH = TPQ // 2


@dataclass(frozen=True)
class Song:
    """One generated groove: what is written, how it sounds, and which set it belongs to."""

    name: str
    meter: str
    eighth_bpm: float  # eighth notes per minute at the start
    end_ratio: float  # tempo at the end over the tempo at the start (1.0 steady)
    rubato: float  # depth of the smooth random tempo wander (0 none, 0.1 = +-10 %)
    band: str
    soundfont: str
    effect: str
    seconds: float
    seed: int
    split: str  # "tuning" or "heldout"
    sixteenths: bool = False  # the hi-hat plays sixteenths (drums and pop band only), as most dance records do

    @property
    def key(self) -> str:
        return f"{self.name}-{self.eighth_bpm:.1f}-{self.end_ratio:.3f}-{self.rubato:.3f}-{self.band}-" \
               f"{self.soundfont}-{self.effect}-{self.seconds:g}-{self.seed}" + ("-16ths" if self.sixteenths else "")


def corpus(seconds: float = 30.0) -> list[Song]:
    """The 64 songs, each with its split (see the module docstring)."""
    return _songs(seconds, SPLIT_SEED, "", 0)


SIXTEENTH_BANDS = ("drums", "pop")
TRAIN16_SEEDS = (13131, 14141)  # training sets whose drums and pop songs have sixteenth hi-hats (seventh round)
# sets of the training kind that no model is fitted on but the song's confidence (bench/fit_reading_confidence.py,
# tenth round): the meter and downbeat models have never seen them, so the analysis reads them as it reads a new song
CALIBRATION_SEEDS = (15151, 16161, 17171, 18181)
CALIBRATION16_SEEDS = (19191, 20201)
FRESH_SEED = 2612  # the fresh held-out set's seed (issue 21, third round): songs nobody has run before
FRESH_SEED_6 = 2727  # a second fresh set (sixth round), after 2612 had been looked at in three rounds


def fresh_corpus(seed: int = FRESH_SEED, seconds: float = 30.0, sixteenths: bool = False) -> list[Song]:
    """64 more songs from the same generator and the same mix (meters, kinds, bands, soundfonts, effects),
    with new tempi, band order and note seeds from ``seed``; all in the split ``"fresh"``.

    ``sixteenths``: every drums and pop-band song's hi-hat plays sixteenths (names ``fresh16_...``).
    """
    prefix = "fresh16_" if sixteenths else "fresh_"
    return [Song(**{**asdict(s), "split": "fresh", "sixteenths": sixteenths and s.band in SIXTEENTH_BANDS})
            for s in _songs(seconds, seed, prefix, 100_000 + 1000 * seed)]


TRAIN_SEED = 3131  # the training set's seed (issue 21, fourth round): fitted on, never scored
TRAIN_PER_METER = 20


def train_corpus(seed: int = TRAIN_SEED, per_meter: int = TRAIN_PER_METER, seconds: float = 30.0) -> list[Song]:
    """``8 x per_meter`` songs from the same generator and mix, new seeds, all in the split ``"train"``.

    The seeds of TRAIN16_SEEDS and CALIBRATION16_SEEDS give the drums and pop songs sixteenth hi-hats (names ``train16_...``).

    The weights of rehearse/music/beats.py are fitted on these (bench/fit_meter_weights.py); no figure
    is reported on them.  Song seeds are 100 000 + 1000 x ``seed`` + 1000 x meter index + j, apart from
    the other sets' (their seeds 2121 and 2612 give bases 2 221 000 and 2 712 000, and j < 1000).
    """
    sixteenths = seed in TRAIN16_SEEDS or seed in CALIBRATION16_SEEDS
    return [Song(**{**asdict(s), "split": "train", "sixteenths": sixteenths and s.band in SIXTEENTH_BANDS})
            for s in _songs(seconds, seed, "train16_" if sixteenths else "train_", 100_000 + 1000 * seed, per_meter)]


def _songs(seconds: float, seed: int, prefix: str, seed_base: int, per_meter: int = SONGS_PER_METER) -> list[Song]:
    songs: list[Song] = []
    for mi, meter in enumerate(METER_SHAPES):
        rng = random.Random(seed * 7 + mi)
        bands = list(BANDS) + ["pop", "nodrums", "piano"]  # 8 songs: every band, the common ones twice
        bands = (bands * -(-per_meter // len(bands)))[:per_meter]  # more songs: the same mix, repeated
        rng.shuffle(bands)
        lo, hi = EIGHTH_RANGE[meter]
        for j in range(per_meter):
            # tempi spread over the range (stratified), so both ends are always in the corpus
            bpm = lo + (hi - lo) * (j + rng.random()) / per_meter
            kind = j % 4  # 0, 1 steady, 2 ramp, 3 rubato (ordered by tempo, then shuffled by the split)
            end = 1.0 if kind != 2 else rng.choice((0.8, 0.85, 1.15, 1.2))
            rubato = 0.1 if kind == 3 else 0.0
            band = bands[j]
            if rubato and band in ("drums", "pop"):
                band = "piano"  # rubato belongs to players without a drum machine
            songs.append(Song(f"{prefix}{meter.replace('/', '-')}_{j}", meter, round(bpm, 1), end, rubato, band,
                              ("timgm6mb", "fluidr3")[(j + mi) % 2], EFFECTS[(j + 2 * mi) % 4], seconds,
                              seed_base + 1000 * mi + j, ""))
        if per_meter != SONGS_PER_METER:
            continue  # the training set has no tuning/held-out split (train_corpus names it)
        order = list(range(SONGS_PER_METER))
        random.Random(SPLIT_SEED + mi).shuffle(order)
        tuning = set(order[:TUNING_PER_METER])
        base = len(songs) - SONGS_PER_METER
        for j in range(SONGS_PER_METER):
            s = songs[base + j]
            songs[base + j] = Song(**{**asdict(s), "split": "tuning" if j in tuning else "heldout"})
    return songs


# -- writing the MIDI -------------------------------------------------------------------------

SCALE = (0, 2, 4, 5, 7, 9, 11)
PROGRESSIONS = ((0, 3, 4, 0), (0, 5, 3, 4), (0, 4, 5, 3), (0, 3, 0, 4), (5, 3, 0, 4))


def _chord(key: int, degree: int) -> list[int]:
    """Triad on ``degree`` of the major scale of ``key`` (MIDI note numbers around middle C)."""
    return [key + 12 * ((degree + 2 * i) // 7) + SCALE[(degree + 2 * i) % 7] for i in range(3)]


def _tempo_curve(song: Song, n_eighths: int, rng: random.Random) -> np.ndarray:
    """Eighths per minute for each eighth of the song: the start tempo, a ramp, rubato."""
    k = METER_SHAPES[song.meter][0]
    x = np.arange(n_eighths) / max(n_eighths - 1, 1)
    bpm = song.eighth_bpm * song.end_ratio ** x
    if song.rubato:
        # a smooth wander (a few slow sinusoids over measures) and a ritardando into each 8th measure
        m = np.arange(n_eighths) / k
        wander = sum(rng.uniform(0.4, 1.0) * np.sin(2 * np.pi * m / rng.uniform(3, 9) + rng.uniform(0, 6.3))
                     for _ in range(3)) / 2.0
        phrase = (m % 8) / 8.0
        rit = np.where(phrase > 0.85, -(phrase - 0.85) / 0.15 * 0.12, 0.0)
        bpm = bpm * (1.0 + song.rubato * np.clip(wander, -1, 1) + rit)
    return bpm


def write_midi(song: Song, path: Path) -> Path:
    """The song as a General MIDI file with its tempo map (one tempo event per eighth note)."""
    import mido

    rng = random.Random(song.seed)
    k, groups, num, den = METER_SHAPES[song.meter]
    starts = list(np.cumsum((0,) + groups[:-1]))
    # enough measures to pass ``seconds`` at the fastest the tempo curve may be
    n_measures = int(math.ceil(song.seconds / (60.0 / (song.eighth_bpm * max(1.0, song.end_ratio) * 1.2) * k))) + 2
    n = n_measures * k
    curve = _tempo_curve(song, n, rng)
    key = rng.choice((0, 2, 5, 7, 9, -3)) + 60
    prog = rng.choice(PROGRESSIONS)
    harmonic_rhythm = rng.choice((1, 1, 2))  # measures per chord
    events: list[tuple[int, int, mido.Message]] = []  # (tick, order, message)

    def note(ch: int, tick: int, pitch: int, vel: int, dur: int) -> None:
        vel = int(np.clip(vel + rng.randint(-6, 6), 20, 127))
        events.append((tick, 1, mido.Message("note_on", channel=ch, note=int(pitch), velocity=vel)))
        events.append((tick + max(dur, 20), 0, mido.Message("note_off", channel=ch, note=int(pitch), velocity=0)))

    band = song.band
    drums = band in ("drums", "pop")
    programs = {"nodrums": (33, 25, 73), "piano": (0, 0, 0), "strings": (45, 48, 40), "pop": (33, 4, 65),
                "drums": (None, None, None)}[band]
    for ch, prog_no in enumerate(programs):
        if prog_no is not None:
            events.append((0, 0, mido.Message("program_change", channel=ch, program=prog_no)))
    simple = den == 4
    beat_pos = list(range(0, k, 2)) if simple else starts
    melody_pitch = key + 12
    for m in range(n_measures):
        t0 = m * k * EIGHTH
        degree = prog[(m // harmonic_rhythm) % len(prog)]
        chord = _chord(key, degree)
        root = chord[0] - 24
        fill = drums and m % 8 == 7
        if drums:
            if m % 8 == 0:
                note(9, t0, 49, 100, EIGHTH)  # crash on the phrase's first downbeat
            for p in range(k):
                t = t0 + p * EIGHTH
                accent = 100 if p == 0 else (85 if p in starts else 65)
                note(9, t, 42 if not (fill and p >= k - 2) else 46, accent - 20, EIGHTH // 2)
                if song.sixteenths:  # the off-sixteenth, softer (a real kit's hat: loud, soft, medium, soft)
                    note(9, t + EIGHTH // 2, 42, 45, EIGHTH // 4)
            kicks = [0]
            snares: list[int] = []
            if song.meter == "4/4":
                kicks, snares = [0, 4] + ([5] if rng.random() < 0.5 else []), [2, 6]
            elif song.meter == "2/4":
                kicks, snares = [0] + ([3] if rng.random() < 0.3 else []), [2]
            elif song.meter == "3/4":
                kicks, snares = [0], [2, 4]
            elif song.meter in ("6/8", "9/8", "12/8"):
                kicks = [s for i, s in enumerate(starts) if i % 2 == 0]
                snares = [s for i, s in enumerate(starts) if i % 2 == 1]
                if song.meter == "9/8":
                    kicks, snares = [0], [3, 6]
            else:  # additive: kick on 1, snare on the other group starts
                kicks, snares = [0], starts[1:]
            for p in kicks:
                note(9, t0 + p * EIGHTH, 36, 110 if p == 0 else 95, EIGHTH)
            for p in snares:
                note(9, t0 + p * EIGHTH, 38, 95, EIGHTH)
            if fill:
                for p in range(k - 2, k):
                    note(9, t0 + p * EIGHTH, 45, 90, EIGHTH // 2)
        if band == "drums":
            continue
        # bass: the root on the downbeat, the fifth or root on the other pulse starts
        for i, p in enumerate(starts if not simple else beat_pos):
            if band == "strings":
                pitch, dur = (root if i == 0 else root + 7), EIGHTH
            else:
                pitch, dur = (root if i == 0 else root + rng.choice((7, 12, 0))), EIGHTH * (2 if simple else 3) - 30
            if band == "piano" and i > 0 and simple:
                continue  # the left hand: bass on one, chords after (oom-pah-pah)
            note(0, t0 + p * EIGHTH, pitch, 105 if i == 0 else 80, dur)
        # chords: comping on the beats after one (piano, band), sustained (strings)
        if band == "strings":
            if m % harmonic_rhythm == 0:
                for pitch in chord:
                    note(1, t0, pitch, 80, k * EIGHTH * harmonic_rhythm - 20)
        else:
            comp = beat_pos[1:] if simple else [s + 1 for s in starts] + [s + 2 for s in starts if s + 2 < k]
            if band == "pop" and song.meter == "4/4":
                comp = [0, 3, 6] if rng.random() < 0.5 else [2, 6]
            for p in comp:
                for pitch in chord:
                    note(1, t0 + p * EIGHTH, pitch, 75 if p in starts else 62, EIGHTH - 20)
        # melody: chord tones on the pulse starts, passing notes between, phrase-long rests
        if m % 4 != 3:
            p = 0
            while p < k:
                length = rng.choice((1, 2, 2, 3)) if p not in starts else rng.choice((1, 2, 3))
                length = min(length, k - p)
                if p in starts or rng.random() < 0.6:
                    target = rng.choice(chord) + 12 if p in starts else melody_pitch + rng.choice((-2, -1, 1, 2))
                    melody_pitch = int(np.clip(target, key + 5, key + 24))
                    note(2, t0 + p * EIGHTH, melody_pitch, 88 if p == 0 else 72, length * EIGHTH - 30)
                p += length
    end_tick = n_measures * k * EIGHTH
    for i in range(n):  # the tempo map: one event per eighth
        events.append((i * EIGHTH, -1, mido.MetaMessage("set_tempo", tempo=int(round(60e6 / (curve[i] / 2))))))
    events.append((0, -2, mido.MetaMessage("time_signature", numerator=num, denominator=den,
                                           clocks_per_click=24 if den == 4 else 12, notated_32nd_notes_per_beat=8)))
    events.sort(key=lambda e: (e[0], e[1]))
    track = mido.MidiTrack()
    last = 0
    for tick, _, msg in events:
        track.append(msg.copy(time=tick - last))
        last = tick
    track.append(mido.MetaMessage("end_of_track", time=max(0, end_tick - last)))
    mf = mido.MidiFile(ticks_per_beat=TPQ)
    mf.tracks.append(track)
    mf.save(str(path))
    return path


def render(song: Song, folder: Path) -> tuple[Path, Path]:
    """The song's MIDI and its rendering (WAV at 22.05 kHz, cut at ``seconds``, effect applied), cached."""
    from rehearse.render.sound import render_midi_to_wav

    folder.mkdir(parents=True, exist_ok=True)
    mid = folder / f"{song.name}.mid"
    wav = folder / f"{song.name}.wav"
    stamp = folder / f"{song.name}.key"
    if _cached_render(song, folder):
        return mid, wav
    write_midi(song, mid)
    dry = folder / f"{song.name}.dry.wav"
    render_midi_to_wav(mid, dry, SR, song.seconds, soundfont=SOUNDFONTS[song.soundfont])
    apply_effect(dry, wav, song.effect, song.seed)
    dry.unlink(missing_ok=True)
    stamp.write_text(song.key)
    return mid, wav


def render_all(songs: list[Song], folder: Path, jobs: int = 2) -> str:
    """Render ``songs`` into ``folder`` (``jobs`` at once; cached ones are skipped); a line with the time taken."""
    from concurrent.futures import ProcessPoolExecutor

    t0 = time.perf_counter()
    todo = [s for s in songs if not _cached_render(s, folder)]
    with ProcessPoolExecutor(max(1, jobs)) as pool:
        list(pool.map(render, todo, [folder] * len(todo)))
    dt = time.perf_counter() - t0
    return (f"{len(songs)} songs, {len(todo)} rendered in {dt:.0f} s ({dt / max(len(todo), 1):.1f} s each, "
            f"{jobs} at once), {len(songs) - len(todo)} already in {folder}")


def _cached_render(song: Song, folder: Path) -> bool:
    stamp = folder / f"{song.name}.key"
    return (folder / f"{song.name}.wav").is_file() and stamp.is_file() and stamp.read_text() == song.key


def apply_effect(src: Path, dst: Path, effect: str, seed: int) -> None:
    """Dry copy, sox reverb, sox compression (compand), or white noise 25 dB under the music's RMS."""
    import soundfile as sf

    if effect in ("reverb", "compress"):
        sox = shutil.which("sox")
        if sox is None:
            raise SystemExit("the corpus needs sox (Debian: apt-get install sox)")
        fx = ["reverb", "60", "50", "80"] if effect == "reverb" else \
            ["compand", "0.01,0.2", "6:-60,-60,-30,-12,0,-6", "-3", "-90", "0.05"]
        subprocess.run([sox, "-q", str(src), str(dst), *fx, "norm", "-1"], check=True, timeout=120)
        y, sr = sf.read(str(dst), dtype="float32", always_2d=True)
        sf.write(str(dst), y.mean(axis=1), sr, subtype="PCM_16")
        return
    y, sr = sf.read(str(src), dtype="float32")
    if effect == "noise":
        rms = float(np.sqrt(np.mean(y.astype(np.float64) ** 2)))
        y = y + np.random.default_rng(seed).normal(0.0, rms * 10 ** (-25 / 20), len(y)).astype(np.float32)
        y = y / max(1.0, float(np.abs(y).max()) / 0.99)
    sf.write(str(dst), y, sr, subtype="PCM_16")


# -- scoring ----------------------------------------------------------------------------------


def truth_of(mid: Path, seconds: float) -> tuple[np.ndarray, np.ndarray, str]:
    """Tactus times, downbeat times (s, before ``seconds``) and the meter of a MIDI file's tempo map."""
    from rehearse.music.midifile import read_tempo_map

    tm = read_tempo_map(mid)
    g = tm.grid()
    keep = g.seconds < seconds
    return g.seconds[keep & (g.level <= 1)], g.seconds[keep & (g.level == 0)], tm.meters[0].text


def tempo_level_wrong(ref: np.ndarray, est: np.ndarray) -> bool:
    """The median tactus interval found is more than 20 % off the true one (octave or 3:2)."""
    if len(est) < 2 or len(ref) < 2:
        return True
    r = float(np.median(np.diff(est)) / np.median(np.diff(ref)))
    return not 1 / 1.2 <= r <= 1.2


def score(song: Song, mid: Path, wav: Path, with_librosa: bool = True) -> dict:
    """Our analysis and plain librosa on one song, against its MIDI tempo map."""
    from bench.audio import f70  # the same +-70 ms F-measure as the rendered set (imports mir_eval)
    from rehearse.music.audio import load_audio
    from rehearse.music.beats import BeatError, analyse_audio, engine_beats

    pulse, down, meter = truth_of(mid, song.seconds)
    audio = load_audio(wav)
    librosa_f = f70(pulse, engine_beats(audio, "librosa")) if with_librosa else float("nan")
    t0 = time.perf_counter()
    try:
        res = analyse_audio(audio)
    except BeatError as e:
        # the analysis refused (no steady pulse): nothing right, and the person was told (the error names the
        # `timeline fix` that pins it), so it counts as warned
        return {**asdict(song), "truth": meter, "found": "none", "meter_ok": False, "beat_f": 0.0, "down_f": 0.0,
                "tempo_wrong": True, "seconds_taken": time.perf_counter() - t0, "librosa_f": librosa_f,
                "confidence": 0.0, "grid": 0.0, "warned": True, "low_confidence": True, "runner_up": "",
                "refused": str(e)}
    dt = time.perf_counter() - t0
    g = res.tempo_map.grid()
    ours = g.seconds[(g.level <= 1) & (g.seconds < song.seconds)]
    row = {**asdict(song), "truth": meter, "found": res.meter, "meter_ok": res.meter.split()[0] == meter,
           "beat_f": f70(pulse, ours), "down_f": f70(down, res.downbeats_s[res.downbeats_s < song.seconds]),
           "tempo_wrong": tempo_level_wrong(pulse, ours), "seconds_taken": dt, "librosa_f": librosa_f}
    reading = getattr(res, "reading", None)
    if reading is not None:
        row["confidence"] = reading.confidence
        row["grid"] = reading.grid
        row["warned"] = bool(res.warnings)  # any warning: the reading, the measures (grid), a weak pulse
        row["low_confidence"] = reading.low
        row["runner_up"] = reading.runner_up_text
    return row


def unwarned_wrong_meters(rows: list[dict]) -> list[str]:
    """Names of the songs whose meter is wrong and whose reading is not flagged low-confidence."""
    return [r["name"] for r in rows if not r["meter_ok"] and not r.get("low_confidence", False)]


DOWNBEATS_OFF = 0.75  # downbeat F below this: the issue's floor for every steady song


def summary(rows: list[dict]) -> str:
    """One line of figures over ``rows``."""
    if not rows:
        return "no songs"
    r = rows
    steady = [x for x in r if not x["rubato"]]
    text = (f"{len(r):2d} songs: beat F {np.mean([x['beat_f'] for x in r]):.2f}, downbeat F "
            f"{np.mean([x['down_f'] for x in r]):.2f} (worst without rubato "
            f"{min([x['down_f'] for x in steady], default=float('nan')):.2f}), meter right "
            f"{sum(x['meter_ok'] for x in r)}/{len(r)} ({100 * np.mean([x['meter_ok'] for x in r]):.0f} %), "
            f"tempo level wrong {sum(x['tempo_wrong'] for x in r)}/{len(r)} "
            f"({100 * np.mean([x['tempo_wrong'] for x in r]):.0f} %); plain librosa beat F "
            f"{np.nanmean([x['librosa_f'] for x in r]):.2f}")
    if "low_confidence" in r[0]:
        wrong = [x for x in r if not x["meter_ok"] or x["tempo_wrong"]]
        text += f"; wrong readings warned {sum(x['low_confidence'] for x in wrong)}/{len(wrong)}, " \
                f"right ones warned {sum(x['low_confidence'] for x in r if x not in wrong)}/{len(r) - len(wrong)}"
    if "warned" in r[0]:
        off = [x for x in r if x["down_f"] < DOWNBEATS_OFF]
        text += f"; downbeats off (F < {DOWNBEATS_OFF:g}) with any warning {sum(x['warned'] for x in off)}/{len(off)}, " \
                f"the rest warned {sum(x['warned'] for x in r if x not in off)}/{len(r) - len(off)}"
    return text


def speed(folder: Path) -> str:
    """A 4-minute pop song in 4/4 analysed warm (the process's cores), and the first analysis."""
    from rehearse.music.audio import load_audio
    from rehearse.music.beats import analyse_audio

    song = Song("speed_4min", "4/4", 232.0, 1.0, 0.0, "pop", "fluidr3", "dry", 240.0, 99, "speed")
    _, wav = render(song, folder)
    audio = load_audio(wav)
    t0 = time.perf_counter()
    analyse_audio(audio)
    t1 = time.perf_counter()
    analyse_audio(audio)
    t2 = time.perf_counter()
    return (f"{audio.duration_s:.0f} s song on {len(os.sched_getaffinity(0))} cores: analysis {t2 - t1:.2f} s warm "
            f"(first in this process {t1 - t0:.2f} s)")


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--cache", default="/tmp/rehearse-meter-corpus", help="where renderings are kept")
    ap.add_argument("--set", choices=("tuning", "heldout", "all", "fresh", "train"), default="all",
                    help="all: tuning and held-out halves; fresh: 64 songs from --fresh-seed, never tuned on; "
                         "train: render the training set only (bench/fit_meter_weights.py fits on it; not scored)")
    ap.add_argument("--train-seed", type=int, default=TRAIN_SEED, help="seed of the training set")
    ap.add_argument("--jobs", type=int, default=2, help="renderings at once for --set train")
    ap.add_argument("--fresh-seed", type=int, default=FRESH_SEED,
                    help=f"seed of the fresh set ({FRESH_SEED}: the third round's; {FRESH_SEED_6}: the sixth round's, "
                         "with its own --cache, since the songs' file names are the same)")
    ap.add_argument("--sixteenths", action="store_true",
                    help="with --set fresh: the drums and pop songs' hi-hats play sixteenths (songs fresh16_...)")
    ap.add_argument("--json", metavar="OUT", help="write every song's row as JSON")
    ap.add_argument("--no-librosa", action="store_true", help="skip plain librosa (faster tuning runs)")
    ap.add_argument("--no-speed", action="store_true", help="skip the 4-minute timing")
    ap.add_argument("--check-warnings", action="store_true",
                    help="exit 1 unless every wrong meter on the held-out or fresh set is warned (issue 21's target)")
    args = ap.parse_args(argv)
    folder = Path(args.cache)
    print(f"load: {' '.join(f'{v:.2f}' for v in os.getloadavg())} (1, 5, 15 min) on {os.cpu_count()} cores")
    if args.set == "train":
        print(render_all(train_corpus(args.train_seed), folder, args.jobs))
        return
    rows = []
    for song in (fresh_corpus(args.fresh_seed, sixteenths=args.sixteenths) if args.set == "fresh" else corpus()):
        if args.set not in ("all", "fresh") and song.split != args.set:
            continue
        mid, wav = render(song, folder)
        row = score(song, mid, wav, not args.no_librosa)
        rows.append(row)
        flag = "" if row["meter_ok"] else " x"
        print(f"{song.split:8} {song.name:8} {song.band:8} {song.soundfont:9} {song.effect:8} "
              f"{song.eighth_bpm:6.1f}/8 {'ramp' if song.end_ratio != 1 else 'rub.' if song.rubato else '    '} "
              f"{row['truth']:>5} -> {row['found'] + flag:<12} beat {row['beat_f']:.2f} down {row['down_f']:.2f} "
              f"tempo {'x' if row['tempo_wrong'] else 'ok'} librosa {row['librosa_f']:.2f}"
              + (f"  conf {row['confidence']:.2f}{' LOW' if row['low_confidence'] else ''} next {row['runner_up']}"
                 if "confidence" in row else ""), flush=True)
    for split in ("tuning", "heldout", "fresh"):
        sel = [r for r in rows if r["split"] == split]
        if not sel:
            continue
        print(f"\n{split}: all {summary(sel)}")
        print(f"{split}: without rubato {summary([r for r in sel if not r['rubato']])}")
        print(f"{split}: rubato only {summary([r for r in sel if r['rubato']])}")
        for meter in METER_SHAPES:
            print(f"{split} {meter:>5}: {summary([r for r in sel if r['meter'] == meter])}")
            for rub, label in ((False, "steady"), (True, "rubato")):
                part = [r for r in sel if r["meter"] == meter and bool(r["rubato"]) == rub]
                if part:
                    print(f"{split} {meter:>5} {label}: {summary(part)}")
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=1))
    held = [r for r in rows if r["split"] in ("heldout", "fresh")]
    unwarned = unwarned_wrong_meters(held)
    if held:
        print(f"held-out wrong meters not warned: {len(unwarned)}" + (f" ({', '.join(unwarned)})" if unwarned else ""))
    if not args.no_speed:
        print(speed(folder))
    if args.check_warnings and unwarned:
        raise SystemExit(1)


if __name__ == "__main__":
    main()
