"""rehearse/record/studio.py: the demo's recording stage (simulated studio, sim click, loopback OSC)."""

from __future__ import annotations

import re

from rehearse.library import StepLibrary
from rehearse.motion import read_bvh


def test_demo_take_records_into_the_library_on_the_beat(tmp_path) -> None:
    from rehearse.record.studio import demo_take

    line = demo_take(tmp_path / "steps", tmp_path / "out")
    m = re.fullmatch(r"demo-take: (\d+) frames, (\d+) dropped \((\d+) filled in\), (\d+) measures cut into .+, "
                     r"alignment error ([\d.]+) frames \(latency 30 ms, jitter 4 ms, (\d+) clicks\)", line)
    assert m, line
    frames, dropped, filled, measures, error, clicks = m.groups()
    assert int(frames) > 400 and int(measures) == 2 and float(error) < 1.0 and int(clicks) == 12
    assert int(filled) >= int(dropped) >= 0
    with StepLibrary.open(tmp_path / "steps") as lib:
        assert [c.first_measure for c in sorted(lib.clips(), key=lambda c: c.first_measure)] == [1, 2]
    assert read_bvh(tmp_path / "out" / "demo-take.bvh").frame_count == int(frames) + int(filled)
    lines = (tmp_path / "out" / "demo-click.txt").read_text().splitlines()[1:]
    assert len(lines) == 12 and max(float(x.split()[2]) for x in lines) < 20  # every click sent within 20 ms
    again = demo_take(tmp_path / "steps", tmp_path / "out")  # a second run does not clash with the first take
    assert again.startswith("demo-take-2: ")
