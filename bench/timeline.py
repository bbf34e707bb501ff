"""Timeline benchmarks (issue: foundation).

1. 1,000,000 seconds -> (measure, beat) conversions on the Bach tempo map (target < 50 ms),
   next to pretty_midi's time_to_tick (per call, measured on 20,000 calls and scaled).
2. Reading every shared MIDI file into a timeline, next to pretty_midi reading the same files.

Run: .venv/bin/python bench/timeline.py   (needs ../shared/data beside the checkout)
"""

from __future__ import annotations

import sys
import warnings
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from timing import best_of  # noqa: E402  (bench/timing.py)

from rehearse.music.midifile import MidiFileError, read_song  # noqa: E402

SHARED = REPO.parent / "shared" / "data" / "midi"
BACH = SHARED / "pianomidi_bach_bwv847_markers_tempomap.mid"


def main() -> int:
    if not BACH.exists():
        print(f"needs {BACH} (the shared data beside the checkout)", file=sys.stderr)
        return 1
    import pretty_midi

    tm = read_song(BACH).tempo_map
    rng = np.random.default_rng(0)
    seconds = rng.uniform(0, tm.duration_s, 1_000_000)
    t_ours = best_of(lambda: tm.seconds_to_measure_beat(seconds))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        pm = pretty_midi.PrettyMIDI(str(BACH))
    few = seconds[:20_000]
    t_pm = best_of(lambda: [pm.time_to_tick(s) for s in few], repeat=3) * (len(seconds) / len(few))
    print(f"seconds -> (measure, beat), 1,000,000 on the Bach map ({len(tm.tempos)} tempo changes, "
          f"{tm.measure_count} measures): rehearse {t_ours * 1e3:.1f} ms (target < 50 ms); "
          f"pretty_midi time_to_tick (seconds -> ticks only) {t_pm * 1e3:.0f} ms")

    files = sorted(p for p in SHARED.rglob("*.mid*"))
    def ours():
        for f in files:
            try:
                read_song(f)
            except MidiFileError:
                pass

    def theirs():
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            for f in files:
                try:
                    pretty_midi.PrettyMIDI(str(f))
                except Exception:
                    pass

    t_read = best_of(ours, repeat=3)
    t_read_pm = best_of(theirs, repeat=3)
    print(f"read all {len(files)} shared MIDI files: rehearse {t_read * 1e3:.0f} ms; pretty_midi {t_read_pm * 1e3:.0f} ms "
          f"({t_read_pm / t_read:.1f}x)")
    return 0 if t_ours < 0.050 else 1


if __name__ == "__main__":
    raise SystemExit(main())
