"""Audio timeline benchmarks (issue 10): beats, downbeats and meter from recordings.

1. MIDI files rendered with fluidsynth (TimGM6mb, first 60 s); ground truth is the MIDI
   tempo map itself. Beat F and downbeat F with mir_eval's +-70 ms window, and whether the
   meter is right, for ours next to plain librosa and plain essentia beats (neither gives
   downbeats or a meter).

   What "the beat" is: mir_eval scores beats as "the times at which a typical human
   listener might tap their foot" (mir_eval.beat), the tactus, and annotated beat
   corpora follow it; in compound meter the tactus is the dotted quarter, not the
   eighth.  So the reference beat is the pulse level of the file's time signature
   (TempoMap.grid level <= 1): quarters in 4/4, dotted quarters in 6/8 and 9/8, and in
   5/8 the pulses of rehearse's default 2+3 grouping (the file does not state one; its
   notes, a quarter then three eighths, read 2+3).  These files' time signatures set
   the MIDI metronome to the eighth (clocks_per_click 12), so the eighth level is scored
   too ("eighths F": our tatums against every eighth).  mir_eval's usual trim of the
   first 5 s (trim_beats) is not applied: the start is where our downbeat prior acts.
   "Tempo err" is the median relative error of our pulse intervals against the true
   ones where both ends match within 70 ms: how well the tempo curve (rubato) is followed.
2. The madmom annotated sample (non-commercial: read in place, never copied).
3. Speed: a 4-minute rendering analysed on one core, first call in this process and warm.

Run: .venv/bin/python bench/audio.py   (needs ../shared/data, fluidsynth, timgm6mb-soundfont;
essentia is optional: pip install essentia, AGPL-3.0, bench only)
"""

from __future__ import annotations

import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

import mir_eval  # noqa: E402

from rehearse.music.audio import load_audio  # noqa: E402
from rehearse.music.beats import analyse_audio, engine_beats  # noqa: E402
from rehearse.music.midifile import read_tempo_map  # noqa: E402
from rehearse.render.sound import render_midi_to_wav  # noqa: E402

SHARED = REPO.parent / "shared" / "data"
SET = [
    "pianomidi_bach_bwv847_markers_tempomap.mid",  # expressive tempo map, 4/4
    "music21_test09_6-8_tempo_changes.mid",  # 6/8
    "seq66_wallstsm_5-8_tempo_changes.mid",  # 5/8
    "pianomidi_debussy_clair_de_lune_9-8_markers.mid",  # 9/8, rubato
    "gmd_drummer1_funk-groove1_138_beat_4-4.mid",  # a drummer to a click
]
EXTRA = ["pianomidi_debussy_childrens_corner_4_timesig_changes.mid", "seq66_CountryStrum_section_markers_drums.mid",
         "tonejs_beat_drums_100bpm.mid"]
LIMIT_S = 60.0


def f70(ref, est) -> float:
    return float(mir_eval.beat.f_measure(np.asarray(ref), np.asarray(est), 0.07))


def tempo_error(ref: np.ndarray, est: np.ndarray) -> float:
    """Median |our interval - true interval| / true interval over consecutive pulses both matched within 70 ms."""
    if len(ref) < 2 or len(est) < 2:
        return float("nan")
    j = np.clip(np.searchsorted(est, ref), 1, len(est) - 1)
    j = np.where(np.abs(est[j - 1] - ref) < np.abs(est[j] - ref), j - 1, j)
    hit = np.abs(est[j] - ref) < 0.07
    both = hit[1:] & hit[:-1] & (np.diff(j) == 1)
    if not both.any():
        return float("nan")
    true_iv, ours_iv = np.diff(ref)[both], np.diff(est[j])[both]
    return float(np.median(np.abs(ours_iv - true_iv) / true_iv))


def main() -> None:
    print(f"load: {os.getloadavg()[0]:.2f} {os.getloadavg()[1]:.2f} {os.getloadavg()[2]:.2f} (1, 5, 15 min) "
          f"on {os.cpu_count()} cores")
    os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[0]})  # one core, as the target says
    try:
        import essentia  # noqa: F401
        have_essentia = True
    except ImportError:
        have_essentia = False
    out = Path(tempfile.mkdtemp(prefix="rehearse-bench-audio-"))
    rows = []
    print(f"{'file':44} {'meter':>10} {'ours beatF':>10} {'downF':>6} {'librosa':>8} {'essentia':>8}  (beat F at pulse level)")
    for group, names in (("set", SET), ("extra", EXTRA)):
        for name in names:
            mid = SHARED / "midi" / name
            wav = render_midi_to_wav(mid, out / (mid.stem + ".wav"), seconds=LIMIT_S)
            tm = read_tempo_map(mid)
            g = tm.grid()
            keep = g.seconds < LIMIT_S
            pulse, down = g.seconds[keep & (g.level <= 1)], g.seconds[keep & (g.level == 0)]
            e = tm.grid(subdivide=2 if tm.meters[0].denominator == 4 else 1).seconds
            eighths = e[e < LIMIT_S]
            audio = load_audio(wav)
            res = analyse_audio(audio)
            og = res.tempo_map.grid()
            ours = og.seconds[(og.level <= 1) & (og.seconds < LIMIT_S)]
            lib = f70(pulse, engine_beats(audio, "librosa"))
            ess = f70(pulse, engine_beats(audio, "essentia")) if have_essentia else float("nan")
            truth = tm.meters[0].text
            right = res.meter.split()[0] == truth
            tat = f70(eighths, res.tatums_s)
            terr = tempo_error(pulse, ours)
            if have_essentia:  # the other engine through the same meter and downbeat inference
                er = analyse_audio(audio, engine="essentia")
                eg = er.tempo_map.grid()
                ess_ours = (f70(pulse, eg.seconds[(eg.level <= 1) & (eg.seconds < LIMIT_S)]),
                            f70(down, er.downbeats_s), er.meter.split()[0] == tm.meters[0].text)
            else:
                ess_ours = (float("nan"), float("nan"), False)
            rows.append((group, name, truth, res.meter, right, f70(pulse, ours), f70(down, res.downbeats_s), lib, ess, tat,
                         *ess_ours, terr))
            print(f"{name[:44]:44} {res.meter + ('' if right else ' x'):>10} {rows[-1][5]:>10.2f} {rows[-1][6]:>6.2f} "
                  f"{lib:>8.2f} {ess:>8.2f}  eighths F {tat:.2f}  tempo err {100 * terr:.1f} %  truth {truth}  "
                  f"sure {res.reading.confidence if res.reading else 0.0:.3f}"
                  f"{' (warned)' if res.reading is None or res.reading.low else ''}  | "
                  f"our pipeline on essentia: "
                  f"beat {ess_ours[0]:.2f} down {ess_ours[1]:.2f} meter {'ok' if ess_ours[2] else 'x'}")
    for group in ("set", "extra"):
        r = [x for x in rows if x[0] == group]
        print(f"mean over {group} ({len(r)} files): beat F {np.mean([x[5] for x in r]):.2f}, downbeat F "
              f"{np.mean([x[6] for x in r]):.2f}, meter right {sum(x[4] for x in r)}/{len(r)}, eighths F "
              f"{np.mean([x[9] for x in r]):.2f}; plain librosa "
              f"{np.mean([x[7] for x in r]):.2f}, plain essentia {np.mean([x[8] for x in r]):.2f}; our pipeline on "
              f"essentia's tracker: beat F {np.mean([x[10] for x in r]):.2f}, downbeat F {np.mean([x[11] for x in r]):.2f}, "
              f"meter right {sum(x[12] for x in r)}/{len(r)}; median tempo err "
              f"{100 * np.nanmedian([x[13] for x in r]):.1f} %")

    sample = SHARED / "audio" / "noncommercial" / "madmom_sample.wav"
    ref = np.loadtxt(sample.with_suffix(".beats"))
    audio = load_audio(sample)
    res = analyse_audio(audio)
    sg = res.tempo_map.grid()
    pulses = sg.seconds[(sg.level <= 1) & (sg.seconds < audio.duration_s)]
    print(f"madmom sample (2.8 s): ours beat F {f70(ref[:, 0], pulses):.2f}, downbeat F "
          f"{f70(ref[ref[:, 1] == 1, 0], res.downbeats_s[res.downbeats_s < audio.duration_s]):.2f}, meter "
          f"{res.meter} ({'; '.join(res.warnings)}); "
          f"plain librosa {f70(ref[:, 0], engine_beats(audio, 'librosa')):.2f}"
          + (f", plain essentia {f70(ref[:, 0], engine_beats(audio, 'essentia')):.2f}" if have_essentia else ""))

    long_mid = SHARED / "midi" / "seq66_CountryStrum_section_markers_drums.mid"  # 225 s
    wav = render_midi_to_wav(long_mid, out / "long.wav")
    t0 = time.perf_counter()
    audio = load_audio(wav)
    t1 = time.perf_counter()
    analyse_audio(audio)
    t2 = time.perf_counter()
    analyse_audio(audio)
    t3 = time.perf_counter()
    print(f"{audio.duration_s:.0f} s recording on one core: decode {t1 - t0:.2f} s, analysis {t3 - t2:.2f} s warm "
          f"(the first analysis in this process took {t2 - t1:.2f} s)")


if __name__ == "__main__":
    main()
