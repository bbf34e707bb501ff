"""The group-motion outputs of a show: its plan stored, its storyboard (PDF and PNG pages) and plan video."""

from __future__ import annotations

from pathlib import Path

from ..show.document import Show
from ..stage.plan import evaluate, stored_plan
from .plan_video import write_video
from .storyboard import render


def write_group_motion_outputs(show: Show, out_dir: str | Path, fps: float = 30.0, dpi: int = 110) -> list[Path]:
    """Plan ``show`` (stored into ``show.plan``), then write into ``out_dir``: ``storyboard.pdf``,
    its pages as ``storyboard-NN.png`` (sections, then one spike sheet per dancer) and
    ``plan.mp4``.  Returns the paths written; the caller saves the show.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    plan = evaluate(show, fps=fps)
    show.plan = stored_plan(plan)
    files = render(show, plan, out / "storyboard.pdf", png=True, dpi=dpi)
    write_video(show, plan, out / "plan.mp4")
    return files + [out / "plan.mp4"]
