"""rehearse record calibrate: the latency between a movement on the click and its frames, measured and applied."""

from __future__ import annotations

import numpy as np
import pytest

from rehearse.cli import main
from rehearse.motion import Motion, read_bvh, write_bvh
from rehearse.record.calibration import (
    Calibration,
    CalibrationError,
    load_latency,
    measure_offset,
    save_calibration,
)
from tests.conftest import BUNDLED

CLIP = BUNDLED / "bvh" / "cmu_12_01_walk.bvh"


def jumping_clip(path, beat_s: float = 0.25, beats: int = 4, height: float = 2.0) -> Motion:
    """A real rig's standing pose, hopping: the root lands (its sharpest upward acceleration) on every beat."""
    walk = read_bvh(CLIP)
    ft = walk.frame_time
    n = int(round(beats * beat_s / ft))
    t = np.arange(n) * ft
    values = np.repeat(walk.values[:1], n, axis=0)
    y = walk.skeleton.channel_index(0, "Yposition")
    values[:, y] += height * np.abs(np.sin(np.pi * t / beat_s))  # a cusp (landing) at every multiple of the beat
    m = Motion(walk.skeleton, ft, values)
    write_bvh(m, path)
    return m


def test_measure_offset_finds_a_known_lateness_to_a_fraction_of_a_frame() -> None:
    ft, beat = 1 / 120, 0.5
    t = np.arange(0, 6, ft)
    late = 0.0313
    sig = -np.abs(((t - late) / beat + 0.5) % 1 - 0.5)  # peaks `late` after each beat
    cal = measure_offset(sig, ft, 0.0, np.arange(1, 11) * beat)
    assert abs(cal.latency_s - late) < ft / 2 and cal.beats == 10
    with pytest.raises(CalibrationError, match="at least 3 beats"):
        measure_offset(sig, ft, 0.0, np.array([1.0]))
    with pytest.raises(CalibrationError, match="record more measures"):
        measure_offset(sig, ft, 100.0, np.arange(1, 11) * beat)


def test_config_round_trip_and_bad_files(tmp_path, monkeypatch) -> None:
    p = tmp_path / "record.toml"
    assert load_latency(p) is None
    save_calibration(Calibration(0.0421, 0.001, 12, "jump"), p)
    assert load_latency(p) == pytest.approx(0.0421)
    monkeypatch.setenv("REHEARSE_RECORD_CONFIG", str(p))
    assert load_latency() == pytest.approx(0.0421)
    p.write_text("[record]\nlatency_s = 'soon'\n")
    with pytest.raises(CalibrationError, match="latency_s"):
        load_latency(p)
    p.write_text("[record\n")
    with pytest.raises(CalibrationError, match=r"record\.toml:1:\d+: .*\(not valid TOML\)"):  # file, line, column
        load_latency(p)


def test_calibrate_through_the_simulated_studio_recovers_the_latency(tmp_path, capsys, monkeypatch) -> None:
    """A dancer hopping on the click, frames arriving 37 ms late (with jitter): recovered within one frame,
    stored in the config, and taken off the next take."""
    clip = jumping_clip(tmp_path / "hop.bvh")
    config = tmp_path / "record.toml"
    latency = 0.037
    import tempfile
    from pathlib import Path

    # a temporary folder of this test's own: other recordings on the machine (a parallel test run) make and
    # remove their own rehearse-calibrate-* folders in the shared one meanwhile
    (tmp_path / "tmp").mkdir()
    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path / "tmp"))

    def calibration_logs() -> set:
        return set(Path(tempfile.gettempdir()).glob("rehearse-calibrate-*"))

    before = calibration_logs()
    code = main(["record", "calibrate", "--bpm", "240", "--measures", "3", "--count-in", "1",
                 "--source", f"sim://{tmp_path / 'hop.bvh'}", "--sim-latency", str(latency), "--sim-jitter", "0.003",
                 "--config", str(config)])
    out, err = capsys.readouterr()
    assert code == 0, err
    assert calibration_logs() <= before  # the measuring take's log is not left behind
    got = load_latency(config)
    assert abs(got - latency) < clip.frame_time, (got, latency)
    assert "stored in" in out and "median of 12 beats" in out
    # the next take takes it off without being told: its frames land on the beat
    code = main(["record", "--bpm", "240", "--measures", "1", "--source", f"sim://{tmp_path / 'hop.bvh'}",
                 "--sim-latency", str(latency), "--config", str(config), "--take", "after", "--library",
                 str(tmp_path / "lib")])
    out, err = capsys.readouterr()
    assert code == 0, err
    assert f"latency {got * 1000:.1f} ms taken off" in out
    first = float(out.split("first frame at ")[1].split(" s")[0])
    assert abs(first - -1.0) < clip.frame_time  # the sim's frame 0 is captured at the count-in start (-1 s)
