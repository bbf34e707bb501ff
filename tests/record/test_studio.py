"""rehearse/record/studio.py: the demo's recording stage (simulated studio, sim click, loopback OSC)."""

from __future__ import annotations

import re
import shutil

from rehearse.library import StepLibrary
from rehearse.motion import read_bvh


def test_demo_take_records_into_the_library_on_the_beat(tmp_path) -> None:
    from rehearse.record.studio import demo_take

    line = demo_take(tmp_path / "steps", tmp_path / "out")
    m = re.fullmatch(r"demo-take: (\d+) frames, (\d+) dropped \((\d+) filled in\), (\d+) measures cut into .+, "
                     r"alignment error ([\d.]+) frames \(latency 30 ms, jitter 4 ms, (\d+) clicks\)"
                     r"(?:; camera (\d+) frames \(\d+ late\), each clip's video beside it, stamps (\d+) ms after "
                     r"capture .*, spread (\d+) ms)?", line)
    assert m, line
    frames, dropped, filled, measures, error, clicks, video, after_ms, spread_ms = m.groups()
    if shutil.which("ffmpeg"):  # the simulated camera filmed the take: its stamps hold one steady offset
        assert int(video) > 60 and 0 <= int(after_ms) < 300 and int(spread_ms) <= 33, line
    assert int(frames) > 400 and int(measures) == 2 and float(error) < 1.0 and int(clicks) == 12
    assert int(filled) >= int(dropped) >= 0
    with StepLibrary.open(tmp_path / "steps") as lib:
        assert [c.first_measure for c in sorted(lib.clips(), key=lambda c: c.first_measure)] == [1, 2]
        if shutil.which("ffmpeg"):
            assert all(lib.footage(c.id).frames >= 25 for c in lib.clips())  # a measure is 1.2 s at 200 bpm
    assert read_bvh(tmp_path / "out" / "demo-take.bvh").frame_count == int(frames) + int(filled)
    lines = (tmp_path / "out" / "demo-click.txt").read_text().splitlines()[1:]
    assert len(lines) == 12 and max(float(x.split()[2]) for x in lines) < 20  # every click sent within 20 ms
    again = demo_take(tmp_path / "steps", tmp_path / "out", camera=False)  # no clash with the first take
    assert again.startswith("demo-take-2: ")
