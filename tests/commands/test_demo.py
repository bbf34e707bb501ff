"""`rehearse demo` runs end to end on the bundled data (rehearse/commands/demo.py)."""

from __future__ import annotations

import io
import json
import wave

import numpy as np
import pytest

from rehearse.cli import main
from rehearse.music.midifile import read_tempo_map
from rehearse.show.document import load_show


# the whole pipeline, 13 stages: about 130 s alone on two idle cores, beside another test worker it takes longer;
# 600 s still fails a hang by name
@pytest.mark.timeout(600)
def test_demo_writes_timeline_click_and_show(tmp_path, capsys):
    from tests.conftest import require_program

    require_program("fluidsynth")  # the demo renders its song as audio and times it against the MIDI
    out = tmp_path / "demo-out"
    assert main(["demo", "--out", str(out), "--json", "-q"]) == 0
    said = capsys.readouterr()
    summary = json.loads(said.out)  # --json: the stages and the files, on stdout at the end
    assert set(summary) == {"out", "elapsed_s", "stages", "problems", "files"}
    assert [s["stage"] for s in summary["stages"]] == list(range(1, 14)) and summary["problems"] == []
    assert all(set(s) == {"stage", "of", "summary", "elapsed_s"} for s in summary["stages"])
    assert summary["stages"][-1]["summary"].startswith("done") and "show.json" in summary["files"]
    assert all((out / f).is_file() for f in summary["files"])
    assert "[1/13]" not in said.err  # -q: no stage lines
    timeline = json.loads((out / "timeline.json").read_text())
    assert len(timeline["measures"]) == 17 and timeline["tempos"][0]["bpm"] == pytest.approx(138.0, abs=1e-3)
    edited = read_tempo_map(out / "song-sections.mid")
    assert [k.text for k in edited.markers] == ["intro", "verse", "chorus", "hit", "outro"]
    show = load_show(out / "show.json")
    assert len(show.dancers) == 8 and show.music.tempo_map == edited
    with wave.open(io.BytesIO((out / "click.wav").read_bytes())) as w:
        assert w.getframerate() == 48_000
        pcm = np.frombuffer(w.readframes(w.getnframes()), dtype="<i2")
    first_downbeat_of_song = int(round(float(edited.measure_start_s(2)) * 48_000))  # after one 4/4 count-in measure
    assert pcm[first_downbeat_of_song] != 0 and pcm[first_downbeat_of_song - 1] == 0
    for name in ("timeline.png", "timeline-sections.png"):
        assert (out / name).read_bytes()[:4] == b"\x89PNG"
    changes = (out / "changes.md").read_text()
    assert "measure 12 beat 3" in changes and "Inserted 16 measures" in changes
    assert edited.measure_count == 33
    # the song as audio: its measures found from the recording land within 70 ms of the MIDI's
    from rehearse.music.timeline import TempoMap

    heard = TempoMap.from_json(json.loads((out / "audio-timeline.json").read_text()))
    original = TempoMap.from_json(timeline)
    n = min(heard.measure_count, original.measure_count)
    assert n >= 16
    both = np.arange(1, n + 1)
    assert np.max(np.abs(heard.measure_start_s(both) - original.measure_start_s(both))) < 0.070
    # a step library from both bundled salsa takes, every clip annotated
    from rehearse.library import StepLibrary

    with StepLibrary.open(out / "steps") as lib:
        clips = lib.clips()
    assert {c.style for c in clips} == {"lead", "follow"} and all(c.step == "salsa basic" for c in clips)
    # a take recorded through the simulated studio (OSC on loopback, to a click), cut into its 2 measures
    with StepLibrary.open(out / "studio" / "library") as lib:
        assert len(lib.clips()) == 2
    # group motion: formations, segments and the derived plan in the show, storyboard and preview beside it
    assert len(show.formations) == 3 and len(show.segments) >= 8
    assert show.plan is not None and len(show.plan.measures) >= 33
    assert (out / "stage" / "storyboard.pdf").read_bytes()[:5] == b"%PDF-"
    assert (out / "stage" / "plan.mp4").stat().st_size > 10_000
    assert (out / "stage" / "plan-with-sound.mp4").stat().st_size > (out / "stage" / "plan.mp4").stat().st_size
    # synthesis: one BVH per dancer as long as the song, on the measures, at the planned marks
    synth = json.loads((out / "synth" / "synth-report.json").read_text())
    assert sorted(synth["dancers"]) == [f"d{i}" for i in range(1, 9)]
    assert all(d["exact"] and d["beat_alignment_max_frames"] <= 1 for d in synth["dancers"].values())
    # on the marks where followed, feet held everywhere; every measure not followed named, with what to record
    named = {(w["dancer"], m) for w in synth["warnings"] for m in range(w["measures"][0], w["measures"][1] + 1)}
    for d, rep in synth["dancers"].items():
        assert rep["foot_skate_cm_s"] <= 1.1 * rep["source_foot_skate_cm_s"] and rep["root_speed_p999_m_s"] < 6.0
        for r in rep["measures"]:
            assert r["path_residual_m"] <= 0.05 if r["followed"] else (d, r["measure"]) in named
    assert synth["warnings"] and "record 'salsa basic' travelling about" in (out / "synth" / "record-list.md").read_text()
    assert all((out / "synth" / f"d{i}.bvh").read_bytes().startswith(b"HIERARCHY") for i in range(1, 9))
    # the choreographer's interface opened on the demo show: a picture of each mode
    assert all((out / "gui" / f"gui-{m}.png").stat().st_size > 20_000 for m in ("steps", "group"))
    # the synthetic rehearsal video, tracked and compared with the plan: every dancer within 5 cm, none late
    report = json.loads((out / "rehearsal" / "report" / "compare.json").read_text())
    assert (out / "rehearsal" / "report" / "index.html").stat().st_size > 1000
    assert sorted(report["dancers"]) == [f"d{i}" for i in range(1, 9)]
    assert all(d["max_error_m"] < 0.05 and not d["late_measures"] for d in report["dancers"].values())
    # cues ran headless on simulated devices and logged every fired cue
    log = [json.loads(line) for line in (out / "cues" / "cue-log.jsonl").read_text().splitlines()]
    assert len(show.cues) >= 5 and log
    assert (out / "cues" / "dmx-trace.jsonl").stat().st_size > 0
