"""`rehearse record --camera`: reference video beside the take, cut with its clips; kept through kill -9."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from rehearse.cli import main
from rehearse.footage import read_footage
from rehearse.library import StepLibrary
from tests.conftest import BUNDLED, REPO, require_program

CLIP = BUNDLED / "bvh" / "cmu_12_01_walk.bvh"
ENV = dict(os.environ, PYTHONPATH=str(REPO), PYTHONUNBUFFERED="1")
# 240 bpm in 4/4: a measure a second, so three measures and the count-in take four seconds
TAKE = ["record", "--bpm", "240", "--measures", "3", "--count-in", "1", "--source", f"sim://{CLIP}"]


@pytest.fixture(scope="module")
def camera_file(tmp_path_factory) -> Path:
    """Six seconds of a 30 fps test pattern (a file camera plays at its own rate, as a live one delivers)."""
    ffmpeg = require_program("ffmpeg")
    path = tmp_path_factory.mktemp("camera") / "camera.avi"
    subprocess.run([ffmpeg, "-hide_banner", "-loglevel", "error", "-f", "lavfi", "-i",
                    "testsrc=size=160x120:rate=30", "-t", "6", "-c:v", "mjpeg", "-q:v", "5", str(path)], check=True)
    return path


def _clip_video(lib: Path) -> dict[str, tuple[int, np.ndarray, float]]:
    """clip id -> (footage frames, footage times on the clip's clock, clip seconds)."""
    out = {}
    with StepLibrary.open(lib, read_only=True) as library:
        for c in library.clips():
            video = library.footage(c.id)
            if video is not None:
                footage = video.read()
                out[c.id] = (video.frames, footage.times_s, c.frames * c.frame_time)
    return out


def kill_9_when_said(args: list[str], line: str) -> None:
    """Run `rehearse ARGS`, kill -9 it as soon as its stderr says ``line``, and check kill -9 is what ended it."""
    proc = subprocess.Popen([sys.executable, "-m", "rehearse", *args], stderr=subprocess.PIPE,
                            stdout=subprocess.DEVNULL, env=ENV, text=True)
    said = []
    try:
        for said_line in proc.stderr:
            said.append(said_line)
            if line in said_line:
                break
        os.kill(proc.pid, signal.SIGKILL)
    finally:
        proc.wait(30)
        proc.stderr.close()
    assert proc.returncode == -signal.SIGKILL, "".join(said)


FAST = ["--bpm", "480"]  # half-second measures where no crash needs whole segments: a quicker test


def test_each_clip_gets_its_measures_of_video_and_library_show_names_it(camera_file, tmp_path, capsys) -> None:
    lib = tmp_path / "lib"
    assert main([*TAKE, *FAST, "--take", "cam", "--library", str(lib), "--camera", str(camera_file)]) == 0
    assert "camera:" in capsys.readouterr().out
    videos = _clip_video(lib)
    assert sorted(videos) == ["cam.m001", "cam.m002", "cam.m003"]
    for frames, times, seconds in videos.values():
        assert abs(frames - 30 * seconds) <= 2  # a measure's second of 30 fps video, on the clip's clock
        assert times[0] >= 0 and times[-1] < seconds and np.all(np.diff(times) > 0)
    assert main(["library", "show", str(lib), "cam.m002"]) == 0
    assert f"video: {lib / 'clips' / 'cam.m002.footage'}" in capsys.readouterr().out
    assert main(["library", "show", str(lib), "cam.m002", "--json"]) == 0
    shown = json.loads(capsys.readouterr().out)["footage"]
    assert shown["frames"] == videos["cam.m002"][0] and shown["folder"].endswith("cam.m002.footage")
    with StepLibrary.open(lib) as library:  # removing a clip removes its video
        library.remove("cam.m001")
    assert not (lib / "clips" / "cam.m001.footage").exists()
    (lib / "catalogue.sqlite").write_bytes(b"")  # a lost catalogue: rebuilt from the clips, the video is still there
    assert main(["library", "repair", str(lib)]) == 0
    capsys.readouterr()
    assert main(["library", "show", str(lib), "cam.m002", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["footage"]["frames"] == videos["cam.m002"][0]


def test_a_camera_that_cannot_open_is_one_line_before_anything_records(tmp_path, capsys) -> None:
    code = main([*TAKE, "--take", "nocam", "--library", str(tmp_path / "lib"), "--camera", str(tmp_path / "no.avi")])
    err = capsys.readouterr().err
    assert code != 0 and "no.avi: no such file" in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "lib" / "recording" / "nocam.take").exists()


def test_kill_9_mid_take_then_recover_keeps_the_clips_and_their_video(camera_file, tmp_path, capsys) -> None:
    lib = tmp_path / "lib"
    # a beat into measure 3: measures 1 and 2 are whole in the log and the video
    kill_9_when_said([*TAKE, "--take", "crash", "--library", str(lib), "--camera", str(camera_file)],
                     "measure 3 beat 2")
    taken = read_footage(lib / "recording" / "crash.footage")  # the take's video, up to its last closed segment
    assert len(taken) >= 30 * 3  # the count-in and two measures were filmed: at least 3 s closed
    assert main(["record", "--recover", "--library", str(lib)]) == 0
    out = capsys.readouterr().out
    assert "crash: recovered" in out and "camera footage for 2 clip(s)" in out
    videos = _clip_video(lib)
    assert sorted(videos) == ["crash.m001", "crash.m002"]
    for frames, times, seconds in videos.values():
        assert frames <= 30 * seconds + 2 and times[0] >= 0 and times[-1] < seconds
    frames, _, seconds = videos["crash.m001"]
    assert abs(frames - 30 * seconds) <= 2  # filmed over a second before the kill: whole
    # measure 2 ended a quarter second before the kill: whole up to the last closed segment, which may end
    # before it does (segments are 1 s of video from the camera's first frame, not from a measure)
    frames, _, seconds = videos["crash.m002"]
    assert frames >= 30 * seconds - 30 - 2
    assert main(["record", "--recover", "--library", str(lib)]) == 0
    assert "nothing to recover" in capsys.readouterr().out


VIDEO_TAKE = ["record", "--bpm", "240", "--measures", "3", "--count-in", "1"]  # a camera and no --source


def test_a_video_only_take_is_catalogued_and_annotated_but_never_motion(camera_file, tmp_path, capsys) -> None:
    lib = tmp_path / "lib"
    assert main([*VIDEO_TAKE, *FAST, "--take", "vid", "--library", str(lib), "--camera", str(camera_file),
                 "--annotate", "1-2=step:turn; 3=step:basic,foot:L"]) == 0
    assert "2 video clip(s)" in capsys.readouterr().out
    assert main(["library", "annotate", str(lib), "vid.m003", "--step", "basic", "--style", "soft"]) == 0
    assert "style=soft" in capsys.readouterr().out
    assert main(["library", "list", str(lib), "--json"]) == 0
    listed = {c["id"]: c for c in json.loads(capsys.readouterr().out)}
    assert sorted(listed) == ["vid.m001-002", "vid.m003"]
    assert listed["vid.m003"]["style"] == "soft" and not listed["vid.m003"]["synthesizable"]
    assert abs(listed["vid.m001-002"]["footage"]["frames"] - 30) <= 2  # two half-second measures, 30 fps
    with StepLibrary.open(lib, read_only=True) as library:
        assert library.clips() == []  # synthesis takes its motion from these: a video-only take is not among them
        video = library.footage("vid.m003").read()
        assert video.times_s[0] >= 0 and video.times_s[-1] < 0.5
    assert main(["library", "show", str(lib), "vid.m003"]) == 0
    assert "video only, not synthesizable" in capsys.readouterr().out
    # a lost catalogue: `library repair` brings the video-only clips back from their sidecars, annotations too
    (lib / "catalogue.sqlite").write_bytes(b"")
    assert main(["library", "repair", str(lib)]) == 0
    assert "2 video-only clip(s) with their annotation" in capsys.readouterr().out
    assert main(["library", "list", str(lib), "--json"]) == 0
    again = {c["id"]: c for c in json.loads(capsys.readouterr().out)}
    assert again == listed
    # video in the clips folder that no clip or sidecar claims is named, never catalogued or deleted
    (lib / "clips" / "vid.m003.footage" / "video-clip.json").unlink()
    assert main(["library", "repair", str(lib), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["unknown_files"] == []  # the catalogue is sound: it still lists it
    (lib / "catalogue.sqlite").write_bytes(b"")
    assert main(["library", "repair", str(lib), "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["video_clips"] == 1 and any(s.startswith("vid.m003.footage: video without") for s in report["skipped"])
    assert (lib / "clips" / "vid.m003.footage" / "footage.json").is_file()
    # a sound catalogue naming a video-only clip whose video is gone: the entry is dropped and said
    shutil.rmtree(lib / "clips" / "vid.m001-002.footage")
    assert main(["library", "repair", str(lib), "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["dropped"] == ["vid.m001-002: its video clips/vid.m001-002.footage is gone"]
    assert report["video_clips"] == 0 and report["unknown_files"] == ["vid.m003.footage"]


def test_kill_9_mid_video_only_take_then_recover_keeps_its_whole_measures(camera_file, tmp_path, capsys) -> None:
    lib = tmp_path / "lib"
    # a second into measure 3's end: measures 1 and 2 are in closed segments (they close every second,
    # on the camera's frames, not on the measures)
    kill_9_when_said([*VIDEO_TAKE[:4], "4", *VIDEO_TAKE[5:], "--take", "vcrash", "--library", str(lib),
                      "--camera", str(camera_file)], "measure 4 beat 1")
    assert main(["record", "--recover", "--library", str(lib)]) == 0
    assert "vcrash: recovered a video-only take" in capsys.readouterr().out
    with StepLibrary.open(lib, read_only=True) as library:
        ids = [c.id for c in library.video_clips()]
    assert ids[:2] == ["vcrash.m001", "vcrash.m002"] and len(ids) <= 3  # whole measures filmed, none beyond
    assert main(["record", "--recover", "--library", str(lib)]) == 0
    assert "nothing to recover" in capsys.readouterr().out
