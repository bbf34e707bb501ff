"""`rehearse storyboard`: the PDF to a file or stdout, --json naming what was written, no bar off a terminal."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

from rehearse.cli import main
from rehearse.music.timeline import TempoMap
from rehearse.show.document import new_show, save_show
from rehearse.show.model import formations_from_json, segments_from_json
from tests.conftest import REPO

LINE = {"name": "line", "shape": {"kind": "line", "from": [-2.0, 2.0], "to": [2.0, 2.0]}, "pattern": "even",
        "facing": "audience"}


@pytest.fixture
def show_path(tmp_path):
    show = new_show(TempoMap.constant(240, measures=4), dancers=2, title="board")
    show.formations = formations_from_json([LINE])
    show.segments = segments_from_json([{"id": "in", "group": "all", "measures": [1, 2], "type": "boundary", "to": "line",
                      "matching": "min_total", "facing": "path"},
                     {"id": "hold", "group": "all", "measures": [3, 4], "type": "fixed", "formation": "line"}])
    path = tmp_path / "show.json"
    save_show(show, path)
    return path


def test_json_names_the_files_and_pages(show_path, tmp_path, capsys):
    out = tmp_path / "board.pdf"
    assert main(["storyboard", str(show_path), "-o", str(out), "--png", "--dpi", "30", "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert set(d) == {"show", "files", "pages", "sections", "spike_sheets", "warnings"}
    assert (d["pages"], d["sections"], d["spike_sheets"]) == (5, 2, 2)  # running order, 2 sections, 2 dancers
    assert d["files"][0] == str(out) and len(d["files"]) == 1 + 5
    assert all(os.path.isfile(f) for f in d["files"]) and out.read_bytes()[:5] == b"%PDF-"


def test_the_pdf_to_stdout_and_no_progress_off_a_terminal(show_path, tmp_path):
    env = dict(os.environ, PYTHONPATH=str(REPO))
    p = subprocess.run([sys.executable, "-m", "rehearse", "storyboard", "-", "-o", "-", "--dpi", "30"],
                       input=show_path.read_bytes(), capture_output=True, env=env, cwd=tmp_path, timeout=120)
    assert p.returncode == 0, p.stderr
    assert p.stdout[:5] == b"%PDF-" and p.stdout.rstrip().endswith(b"%%EOF")  # the whole PDF, not a partial one
    err = p.stderr.decode()
    assert b"\r" not in p.stderr and "%|" not in err  # stderr is a pipe here: no bar
    assert err == "<stdin>: running order, 2 section pages, 2 spike sheets -> <stdout>\n"
    assert sorted(x.name for x in tmp_path.iterdir()) == ["show.json"]  # nothing named "-" or "-.pdf"
    png = subprocess.run([sys.executable, "-m", "rehearse", "storyboard", str(show_path), "-o", "-", "--png"],
                         capture_output=True, env=env, timeout=120)
    assert png.returncode == 2 and b"--png pages need a file name" in png.stderr
