"""Opening the choreographer's interface on the demo show: target under 2 s.

    .venv/bin/python bench/gui.py [--repeat 3]

Builds the demo's 8-dancer show (32 measures, 3 formations, 9 segments, the plan
stored as `rehearse plan` leaves it) and a step library from the bundled salsa takes,
then opens the window offscreen in a fresh process, from importing the interface to
the first painted frame with the show, its plan and the library listed.  Prints the
wall time and the process's CPU time (best of --repeat), next to the peer: an empty
PySide6 + pyqtgraph window opened the same way (the floor no interface can go below),
and the time of one edit's plan regeneration through the stage API.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(REPO / "bench"))

from timing import best_of  # noqa: E402

OPEN = """
import time
from PySide6.QtWidgets import QApplication
app = QApplication([])
t, c = time.perf_counter(), time.process_time()
from rehearse.gui.window import MainWindow
w = MainWindow({show!r}, {steps!r})
w.show(); app.processEvents(); w.grab()
assert w.editor.plan is not None and w.steps_panel.tree.topLevelItemCount() == 1
print(time.perf_counter() - t, time.process_time() - c)
w.editor.undo.setClean()
"""

EMPTY = """
import time
from PySide6.QtWidgets import QApplication
app = QApplication([])
t, c = time.perf_counter(), time.process_time()
import pyqtgraph as pg
from PySide6.QtWidgets import QMainWindow
w = QMainWindow(); w.setCentralWidget(pg.PlotWidget()); w.resize(1500, 920)
w.show(); app.processEvents(); w.grab()
print(time.perf_counter() - t, time.process_time() - c)
"""


def demo(root: Path) -> tuple[Path, Path]:
    from rehearse.library import BUNDLED_DANCE_TAKES, StepLibrary
    from rehearse.music.timeline import TempoMap
    from rehearse.show.document import new_show, save_show
    from rehearse.stage.choreography import demo_group_motion
    from rehearse.stage.plan import evaluate, stored_plan

    tm = TempoMap.constant(100, measures=32)
    with StepLibrary.from_takes(root / "steps", tm, [(p, 0.0) for p in BUNDLED_DANCE_TAKES]) as lib:
        for c in lib.clips():
            lib.annotate(c.id, step="salsa basic")
    show = new_show(tm, 8, "bench")
    demo_group_motion(show)
    show.plan = stored_plan(evaluate(show))
    save_show(show, root / "show.json")
    return root / "show.json", root / "steps"


def timed(script: str, repeat: int) -> tuple[float, float]:
    env = {**os.environ, "QT_QPA_PLATFORM": "offscreen"}
    runs = [tuple(map(float, subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                                            check=True, env=env, cwd=REPO).stdout.split()[-2:]))
            for _ in range(repeat)]
    return min(r[0] for r in runs), min(r[1] for r in runs)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        show, steps = demo(Path(tmp))
        wall, cpu = timed(OPEN.format(show=str(show), steps=str(steps)), args.repeat)
        ewall, ecpu = timed(EMPTY, args.repeat)
        from rehearse.show.document import load_show
        from rehearse.stage.plan import evaluate

        s = load_show(show)
        replan = best_of(lambda: evaluate(s), args.repeat)
    load = os.getloadavg()[0]
    print(f"open the demo show: {wall:.2f} s wall, {cpu:.2f} s CPU (target < 2 s); "
          f"empty pyqtgraph window: {ewall:.2f} s wall, {ecpu:.2f} s CPU; "
          f"plan regeneration after an edit: {replan * 1000:.0f} ms (load {load:.1f})")
    return 0 if cpu < 2.0 else 1


if __name__ == "__main__":
    raise SystemExit(main())
