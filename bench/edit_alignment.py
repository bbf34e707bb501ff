"""How often aligning two song versions finds the musician's own edit map (rehearse.music.edits.align_measures).

`rehearse show retime --song NEW.mid` has no edit list: it aligns the two songs' measures.  Here random
sectioned songs get random edit lists (add / remove measures in a section, re-meter a measure); the
aligned map is compared with the exact map the edits give.  Where they differ, the bench says whether the
alignment's explanation is cheaper under its own cost (the edits made measures that look like others,
e.g. "remove 2" then "add 2" in one section) or a tie.

  .venv/bin/python bench/edit_alignment.py [--trials 300] [--seed 1]
"""

from __future__ import annotations

import argparse
import random
import time

from rehearse.music.edits import (
    _GAP,
    _MARKER_COST,
    EditError,
    _measure_features,
    _pair_cost,
    align_measures,
    apply_edits_mapped,
)
from rehearse.music.tempofile import tempo_map_from_sections


def _cost(old, new, target) -> float:
    """The alignment's cost of a map (the same costs align_measures minimises)."""
    a, b = _measure_features(old), _measure_features(new)
    c, hit = 0.0, set()
    for i, t in enumerate(target):
        if t is None:
            c += _GAP + _MARKER_COST * len(a[i][3])
        else:
            c += _pair_cost(a[i], b[t - 1])
            hit.add(t)
    return c + sum(_GAP + _MARKER_COST * len(y[3]) for j, y in enumerate(b) if j + 1 not in hit)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--trials", type=int, default=300)
    ap.add_argument("--seed", type=int, default=1)
    args = ap.parse_args()
    rng = random.Random(args.seed)
    names = ["intro", "verse", "pre", "chorus", "bridge", "outro"]
    exact = cheaper = ties = total = 0
    measures = 0
    spent = 0.0
    for _ in range(args.trials):
        secs = [{"name": n, "bpm": rng.choice([96, 100, 120, 120, 126]), "meter": rng.choice(["4/4", "4/4", "3/4", "6/8"]),
                 "measures": rng.randint(2, 12)} for n in names[:rng.randint(3, 6)]]
        tm = tempo_map_from_sections(secs, ticks_per_beat=480)
        edits = []
        for _ in range(rng.randint(1, 3)):
            s = rng.choice(secs)["name"]
            kind = rng.choice(["add", "remove", "meter"])
            if kind == "add":
                edits.append(f"add {rng.randint(1, 4)} measures to section '{s}'")
            elif kind == "remove":
                edits.append(f"remove {rng.randint(1, 2)} measures from section '{s}'")
            else:
                edits.append(f"make measure {rng.randint(1, tm.measure_count)} {rng.choice(['3/4', '5/4', '7/8'])}")
        try:
            new, _, em = apply_edits_mapped(tm, edits)
        except EditError:  # e.g. removing more measures than a section has
            continue
        total += 1
        measures += tm.measure_count
        t0 = time.perf_counter()
        al = align_measures(tm, new)
        spent += time.perf_counter() - t0
        if al.target == em.target:
            exact += 1
            continue
        ce, ca = _cost(tm, new, em.target), _cost(tm, new, al.target)
        if abs(ce - ca) < 1e-9:
            ties += 1
        elif ca < ce:
            cheaper += 1
    print(f"{total} edited songs ({measures / max(total, 1):.1f} measures on average): aligned map == edit map in "
          f"{exact} ({100 * exact / max(total, 1):.1f} %); of the rest, {cheaper} have a cheaper explanation, "
          f"{ties} tie, {total - exact - cheaper - ties} are worse; {1000 * spent / max(total, 1):.1f} ms per alignment")


if __name__ == "__main__":
    main()
