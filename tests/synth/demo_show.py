"""The demo's 8-dancer show and step library, built the way `rehearse demo` builds them (for synthesis tests)."""

from __future__ import annotations

import contextlib
import io
from pathlib import Path

from rehearse.commands.demo import DEMO_EDITS, DEMO_SONG, _step_library
from rehearse.commands.synth import demo_steps
from rehearse.library import StepLibrary
from rehearse.music.edits import apply_edits
from rehearse.music.midifile import read_tempo_map
from rehearse.show.document import new_show, save_show
from rehearse.stage.choreography import demo_group_motion
from rehearse.stage.plan import evaluate, stored_plan


def build_demo(root: Path, *, steps: bool = True) -> tuple[Path, Path]:
    """(show.json, steps/) under ``root``: the bundled song with the demo's sections, the bundled salsa takes
    imported with --detect-beat and annotated, the demo's group motion and its plan; with ``steps``, every
    dancer dances 'salsa basic' over the song (the first four in the follow's style, the others the lead's)."""
    root.mkdir(parents=True, exist_ok=True)
    edited, _ = apply_edits(read_tempo_map(DEMO_SONG), DEMO_EDITS)
    show = new_show(edited, 8, "Demo: funk groove", str(DEMO_SONG))
    with contextlib.redirect_stderr(io.StringIO()):
        _step_library(root / "steps")
    demo_group_motion(show)
    show.plan = stored_plan(evaluate(show, fps=30.0))
    if steps:
        with StepLibrary.open(root / "steps") as lib:
            show.steps = demo_steps(show, lib)
    save_show(show, root / "show.json")
    return root / "show.json", root / "steps"
