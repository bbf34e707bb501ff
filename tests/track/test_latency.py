"""Camera latency measured by flashing the rig: flash finding, a simulated camera of known latency and
jitter watching a simulated DMX output, the stored configuration, and `track calibrate-latency`."""

from __future__ import annotations

import numpy as np
import pytest

from rehearse.cli import main
from rehearse.cues.looks import default_patch
from rehearse.cues.outputs import parse_outputs
from rehearse.drivers.camera import Camera
from rehearse.drivers.sim_camera import SimCamera, dmx_scene
from rehearse.track.latency import (
    LatencyCalibration,
    LatencyError,
    calibrate,
    camera_frames,
    camera_latency_or,
    find_flashes,
    fixture_flasher,
    flash_schedule,
    load_camera_latency,
    save_camera_latency,
    summarise,
)

FPS = 30.0


def _levels(exposure: str, latency: float, commands: np.ndarray, on_s: float) -> tuple[np.ndarray, np.ndarray]:
    """Frame arrival times and brightness of an ideal camera ``latency`` late (no noise, no jitter)."""
    shown = np.arange(0, commands[-1] + 1.0, 1 / FPS)

    def lit(t):
        return np.any((t[:, None] >= commands[None]) & (t[:, None] < commands[None] + on_s), axis=1).astype(float)

    if exposure == "instant":
        level = lit(shown)
    else:
        level = np.mean([lit(shown - 0.5 / FPS + (i + 0.5) / 64 / FPS) for i in range(64)], axis=0)
    return shown + latency, 20 + 200 * level


def test_a_frame_long_exposure_places_each_flash_inside_its_frame() -> None:
    commands = 0.5 + flash_schedule(8, 0.4, 0.15, FPS, seed=2)
    t, b = _levels("frame", 0.07, commands, 0.15)
    delays = find_flashes(t, b, commands, 0.15, FPS)
    np.testing.assert_allclose(delays, 0.07, atol=1e-3)  # the partly lit frame gives the onset within it


def test_an_instant_camera_is_a_frame_uncertain_and_the_median_takes_it_out() -> None:
    commands = 0.5 + flash_schedule(8, 0.4, 0.15, FPS, seed=2)
    t, b = _levels("instant", 0.07, commands, 0.15)
    delays = find_flashes(t, b, commands, 0.15, FPS)
    assert np.abs(delays - 0.07).max() <= 0.5 / FPS + 1e-9 and np.ptp(delays) > 0.5 / FPS  # each off by < ½ frame
    assert abs(summarise(delays, FPS, "test").latency_s - 0.07) <= 0.25 / FPS  # phases spread: the median is close


def test_flashes_the_camera_did_not_see_are_nan_and_too_few_is_one_line() -> None:
    commands = 0.5 + flash_schedule(4, 0.4, 0.15, FPS)
    t, b = _levels("instant", 0.05, commands, 0.15)
    b[t > commands[2]] = 20.0  # the camera was knocked away after the second flash
    delays = find_flashes(t, b, commands, 0.15, FPS)
    assert np.isfinite(delays[:2]).all() and np.isnan(delays[2:]).all()
    with pytest.raises(LatencyError, match="saw 2 of 4 flashes"):
        summarise(delays, FPS, "test")
    with pytest.raises(LatencyError, match="at least 3"):
        flash_schedule(2, 0.4, 0.15, FPS)


def test_a_simulated_camera_of_known_latency_through_a_sim_dmx_output() -> None:
    """90 ms late plus up to 10 ms jitter, frames stamped on arrival (no driver clock, so each keeps its
    jitter): the latency found is within a frame of the mean delay (bench/camera_latency.py: within a few ms),
    and the frames' arrival times corrected by it are within a frame of when they were taken."""
    latency, jitter = 0.09, 0.01
    outputs = parse_outputs(["dmx=sim"])
    outputs.start()
    dmx = outputs.by_name["dmx"].device
    flasher = fixture_flasher(dmx, default_patch())
    sim = SimCamera(dmx_scene(dmx, flasher.changing()), FPS, latency, jitter, exposure="frame", seed=4)
    cam = Camera("sim://arrival", capture=sim)  # a live source without stream times: stamped on arrival
    frames = camera_frames(cam)
    cal = calibrate(frames, flasher, FPS, flashes=6, period_s=0.3, on_s=0.12, settle_s=0.2, tail_s=0.3)
    cam.release()
    assert cal.flashes == cal.commanded == 6 and 1 / 30 > cal.spread_s >= 0
    assert abs(cal.latency_s - (latency + jitter / 2)) <= 1 / FPS, cal
    shown, arrived = np.array(sim.truth).T
    assert np.abs(arrived - cal.latency_s - shown).max() <= 1 / FPS  # the frame-time error after correction
    assert dmx.trace  # the flashes went through the output: the camera saw the universe, not the command


def test_the_latency_is_stored_and_becomes_every_recording_s_default(tmp_path, monkeypatch) -> None:
    cfg = tmp_path / "camera.toml"
    monkeypatch.setenv("REHEARSE_CAMERA_CONFIG", str(cfg))
    assert load_camera_latency() is None and camera_latency_or(None) == (0.0, camera_latency_or(None)[1])
    save_camera_latency(LatencyCalibration(0.0834, 0.002, 8, 8, 30.0, "flash dmx"))
    assert load_camera_latency() == pytest.approx(0.0834)
    lat, said = camera_latency_or(None)
    assert lat == pytest.approx(0.0834) and "calibrated" in said and str(cfg) in said
    assert camera_latency_or(0.02) == (0.02, "--camera-latency")  # what the command gives wins
    cfg.write_text("[camera]\nlatency_s = 'soon'\n")
    with pytest.raises(LatencyError, match="latency_s"):
        load_camera_latency()


def test_calibrate_latency_command_with_a_simulated_camera(tmp_path, capsys) -> None:
    cfg = tmp_path / "camera.toml"
    assert main(["track", "calibrate-latency", "--camera", "sim:60:5", "--out", "dmx=sim", "--config", str(cfg),
                 "--flashes", "5", "--period", "0.3", "--on", "0.12"]) == 0
    out = capsys.readouterr().out
    assert "camera latency" in out and str(cfg) in out
    assert abs(load_camera_latency(cfg) - 0.0625) <= 1 / FPS
    assert main(["track", "calibrate-latency", "--camera", "sim:60", "--out", "dmx=artnet:127.0.0.1",
                 "--config", str(cfg)]) != 0
    assert "give --out dmx=sim" in capsys.readouterr().err
