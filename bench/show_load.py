"""Reading a show document with its stored plan: how long `load_show` takes, beside reading its JSON alone.

    .venv/bin/python bench/show_load.py [--repeat 5] [--measures 32]

Builds the demo's 8-dancer show (formations, segments, cues, the plan stored at 30 fps as `rehearse plan
--write` leaves it: about 1 MB for 32 measures), then times `load_show` (schema, semantic checks, the typed
model) against its peer, `json.loads` of the same text (the floor any reader starts from), best of
--repeat.  Every command that takes a show pays this once, and `show diff`/`merge` twice or three times.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(REPO / "bench"))

from timing import best_of  # noqa: E402


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--measures", type=int, default=32)
    args = ap.parse_args()
    from rehearse.cues.headless import default_demo_cues
    from rehearse.music.timeline import TempoMap
    from rehearse.show.document import load_show, new_show, save_show
    from rehearse.stage.choreography import demo_group_motion
    from rehearse.stage.plan import evaluate, stored_plan

    show = new_show(TempoMap.constant(100, measures=args.measures), 8, "bench")
    demo_group_motion(show)
    show.cues = default_demo_cues(show)
    show.plan = stored_plan(evaluate(show))
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "show.json"
        save_show(show, path)
        text = path.read_text(encoding="utf-8")
        load = best_of(lambda: load_show(path), args.repeat)
        floor = best_of(lambda: json.loads(text), args.repeat)
    print(f"load_show of a {len(text) / 1e6:.2f} MB show ({args.measures} measures, plan at 30 fps): "
          f"{load * 1000:.0f} ms; json.loads of the same text: {floor * 1000:.0f} ms "
          f"(x{load / floor:.1f}; load {os.getloadavg()[0]:.1f})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
