"""The interface on a real X display: Xvfb, Qt's xcb platform, the pictures taken back from the X server.

The other interface tests run on Qt's offscreen platform, which needs none of the X11 libraries; this
one is what a user on a desktop gets.  `rehearse gui SHOW --library DIR --screenshot OUT` opens the
window under ``xvfb-run``, switches through both modes, writes the window's pixels as the X server
holds them and quits.  Outside CI it skips when Xvfb or the xcb libraries are missing; in CI it fails.
"""

from __future__ import annotations

import os
import subprocess
import sys

import numpy as np
import pytest
from PIL import Image

from tests.conftest import REPO, missing, require_program

pytestmark = pytest.mark.timeout(240)
SCREEN = "1600x1000x24"  # larger than the window (1500x920): nothing of it is clipped by the screen's edge


def screenshots(show, steps, out, platform: str, xvfb: str | None = None) -> subprocess.CompletedProcess:
    """`rehearse gui --screenshot` on ``platform`` (under ``xvfb`` when given), in its own process."""
    env = {**os.environ, "QT_QPA_PLATFORM": platform}
    env.pop("DISPLAY", None)
    cmd = [sys.executable, "-m", "rehearse", "gui", str(show), "--library", str(steps), "--screenshot", str(out)]
    if xvfb:
        cmd = [xvfb, "-a", "-s", f"-screen 0 {SCREEN}", *cmd]
    return subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=180, cwd=REPO)


def pixels(path) -> np.ndarray:
    return np.asarray(Image.open(path).convert("RGB")).astype(np.int16)


def test_the_interface_opens_on_xvfb_with_the_xcb_platform(demo_files, tmp_path, out_dir):
    from rehearse.gui.qt_platform import platform_problem

    xvfb = require_program("xvfb-run")
    problem = platform_problem({"QT_QPA_PLATFORM": "xcb"})
    if problem:
        missing(problem)
    show, steps = demo_files
    run = screenshots(show, steps, out_dir / "xcb", "xcb", xvfb)
    assert run.returncode == 0, (run.returncode, run.stderr[-3000:])
    lines = run.stdout.strip().splitlines()
    assert len(lines) == 2 and all(ln.endswith("1500x920 px on xcb") for ln in lines), run.stdout

    steps_px, group_px = pixels(out_dir / "xcb" / "gui-steps.png"), pixels(out_dir / "xcb" / "gui-group.png")
    for img in (steps_px, group_px):
        assert img.shape == (920, 1500, 3)  # the whole window, as the X server holds it
        colours = len(np.unique(img.reshape(-1, 3), axis=0))
        assert colours > 300 and img.std() > 30, (colours, img.std())  # drawn, not an empty (black) window
    # the two modes show different things: the clip and the step timeline, then the stage and the segments
    assert (np.abs(steps_px - group_px).sum(axis=2) > 30).mean() > 0.2

    # what the X server shows is what the interface drew: the same pictures rendered offscreen agree
    off = screenshots(show, steps, tmp_path / "offscreen", "offscreen")
    assert off.returncode == 0, off.stderr[-3000:]
    for name, px in (("gui-steps.png", steps_px), ("gui-group.png", group_px)):
        same = (np.abs(px - pixels(tmp_path / "offscreen" / name)).sum(axis=2) <= 30).mean()
        assert same > 0.9, (name, same)
