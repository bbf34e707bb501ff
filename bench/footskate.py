"""Planted feet, measured as an outsider would (issue 14).

Synthesizes two shows from the demo's step library and measures every dancer's BVH with the project's own
`rehearse metrics` (the standard foot-skate definition: horizontal speed of each foot joint between adjacent
frames while it is within 2 % of body height of its own lowest level; PhysDiff, Yuan et al. 2023), against
the peer the issue names: the source clips as danced (retimed onto the song's measures, same frame rate).

1. The demo show: the bundled song with the demo's sections (33 measures at 138 bpm), 8 dancers on
   'salsa basic', the demo's group motion and plan.
2. A travelling show of our own: one dancer on 'salsa basic' for 16 measures on a 138 bpm 4/4 song,
   walking a circle of 1.6 m radius (about 0.6 m a measure), one measure (9) asked to jump 6 m and come
   back over the next three, and a two-measure hold (13-14) the plan carries 2 m.

Printed per dancer: grounded-foot median and p95 (cm/s), sliding share (grounded frames over 10 cm/s), the
worst measure's p95, the sources' median and p95, root speed p99.9, path error at the ends of followed
measures, the worst join against the sources' p95, and which measures were named (warnings).

Run: .venv/bin/python bench/footskate.py
"""

from __future__ import annotations

import contextlib
import io
import json
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from rehearse.cli import main as rehearse  # noqa: E402
from rehearse.show.model import steps_from_json  # noqa: E402
from rehearse.show.plan import StoredPlan  # noqa: E402


def _metrics(bvh: Path, show: Path) -> dict:
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        assert rehearse(["metrics", str(bvh), "--plan", str(show), "--json"]) == 0
    return json.loads(out.getvalue())


def measure(show: Path, out: Path) -> list[str]:
    """One line per dancer of ``out`` (a `rehearse synth` folder), measured by `rehearse metrics`."""
    report = json.loads((out / "synth-report.json").read_text())
    lines = []
    for bvh in sorted(out.glob("*.bvh")):
        got = _metrics(bvh, show)
        rep = report["dancers"][bvh.stem]
        rows = got["foot_skate_per_measure"]
        worst = int(np.argmax([r["p95_cm_s"] for r in rows]))
        followed = [r["measure"] for r in rep["measures"] if r["followed"]]
        err = max((got["path_error_m"][m] for m in followed), default=0.0)
        named = sorted({m for w in report["warnings"] if w["dancer"] == bvh.stem
                        for m in range(w["measures"][0], w["measures"][1] + 1)})
        lines.append(
            f"  {bvh.stem}: grounded feet {got['foot_skate_cm_s']:.1f} median / {got['foot_skate_p95_cm_s']:.1f} p95 "
            f"cm/s, sliding {got['sliding_share']:.1%}, worst measure {worst + 1} at {rows[worst]['p95_cm_s']:.1f} "
            f"p95 | sources as danced {got['source_foot_skate_cm_s']:.1f} / {got['source_foot_skate_p95_cm_s']:.1f} | "
            f"root p99.9 {got['root_speed_p999_m_s']:.2f} m/s | followed {len(followed)}/{len(rows)}, path error "
            f"there {err * 100:.1f} cm | worst join {got['join_discontinuity_max_m'] * 100:.1f} cm (sources' p95 "
            f"{got['reference_change_p95_m'] * 100:.1f}) | named measures: {named or 'none'}")
    return lines


def travelling_show(root: Path, library: Path) -> Path:
    """The travelling show of the module doc, saved under ``root``."""
    from rehearse.music.timeline import TempoMap
    from rehearse.show.document import new_show, save_show

    n = 16
    tm = TempoMap.constant(138.0, (4, 4), n)
    show = new_show(tm, 1, "travelling")
    show.steps = steps_from_json([{"group": "d1", "step": "salsa basic", "start_measure": 1, "measures": 12,
                   "constraints": {"style": "follow"}},
                  {"group": "d1", "step": "salsa basic", "start_measure": 15, "measures": 2,
                   "constraints": {"style": "follow"}}])
    k = np.arange(n + 1)
    ang = 2 * np.pi * k / n
    x, y = 1.6 * np.sin(ang), 4.0 - 1.6 * np.cos(ang)
    x[9:12] += 6.0 * np.array([1.0, 2 / 3, 1 / 3])  # measure 9 jumps 6 m, back over 10-12
    x[14:] += 2.0  # the hold over measures 13-14 is carried 2 m
    x[14:] -= 2.0 * np.clip((k[14:] - 14) / 2, 0, 1)
    bearing = np.degrees(np.arctan2(np.gradient(x), -np.gradient(y)))
    show.plan = StoredPlan.from_json({"fps": 30.0, "dancers": ["d1"], "warnings": [],
                 "measures": [{"index": int(i), "time_s": float(tm.measure_start_s(int(i) + 1) - tm.measure_start_s(1)),
                               "positions": {"d1": [float(x[i]), float(y[i]), float(bearing[i])]}} for i in k]})
    path = root / "travelling.json"
    save_show(show, path)
    return path


def main() -> int:
    from tests.synth.demo_show import build_demo

    print(f"load: {os.getloadavg()[0]:.2f} (1 min) on {os.cpu_count()} cores")
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        show, lib = build_demo(root / "demo")
        for name, path in (("demo show", show), ("travelling show", travelling_show(root, lib))):
            out = root / name.replace(" ", "-")
            t0 = time.perf_counter()
            with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
                code = rehearse(["synth", str(path), "--library", str(lib), "--out", str(out)])
            print(f"{name}: rehearse synth exit {code} in {time.perf_counter() - t0:.1f} s")
            for line in measure(path, out):
                print(line)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
