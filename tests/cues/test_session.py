"""rehearse/cues/session.py: a cue list run from code with RunSettings, as `cues run --headless` runs it."""

from __future__ import annotations

import io
import json

import pytest

from rehearse.cues.session import RunSettings, follow_spots, run_cue_list
from rehearse.music.timeline import TempoMap
from rehearse.show.cues import CueError, cues_from_json
from rehearse.show.document import new_show

CUES = [{"number": "1", "label": "up", "actions": [{"type": "look", "channels": {"1": 255}}]},
        {"number": "2", "label": "out", "actions": [{"type": "look", "channels": {"1": 0}}]}]


def _show():
    show = new_show(TempoMap.constant(240, measures=4), 2, "session test")
    show.cues = cues_from_json(CUES)
    return show


def test_a_headless_run_fires_every_cue_into_its_log_and_trace(tmp_path):
    console = io.StringIO()
    settings = RunSettings(headless=True, go_after_s=0.05, log=str(tmp_path / "log.jsonl"),
                           trace=str(tmp_path / "trace.jsonl"), timeout_s=30.0)
    assert run_cue_list(_show(), settings, console) == 0
    fired = [json.loads(x) for x in (tmp_path / "log.jsonl").read_text().splitlines()]
    assert [e["number"] for e in fired if e["event"] == "fire"] == ["1", "2"]
    lines = console.getvalue().splitlines()
    assert [x.split()[1] for x in lines if x.startswith("fired")] == ["1", "2"]
    assert any(x.startswith("device dmx") for x in lines)  # the simulated outputs report at the end
    trace = [json.loads(x) for x in (tmp_path / "trace.jsonl").read_text().splitlines()]
    assert any(e["channels"].get("1") == 255 for e in trace)  # cue 1's look reached the simulated universe


def test_follow_spots_need_a_rig_with_moving_heads():
    assert follow_spots(_show(), RunSettings()) is None
    with pytest.raises(CueError, match="--rig RIG.toml"):
        follow_spots(_show(), RunSettings(follow=("mh1=d1",)))
