"""drivers/camera.py on a real stream: ffmpeg sends MPEG-TS over UDP, with five frames cut out of it."""

from __future__ import annotations

import socket
import subprocess

import numpy as np

from rehearse.drivers.camera import Camera
from tests.conftest import require_program


def _free_udp_port() -> int:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


def test_udp_stream_frames_times_and_a_dropped_run() -> None:
    ffmpeg = require_program("ffmpeg")
    port = _free_udp_port()
    # 4 s of a 30 fps test pattern in real time; frames 45-49 are cut out but the others keep their times
    sender = subprocess.Popen([ffmpeg, "-hide_banner", "-loglevel", "error", "-re", "-f", "lavfi", "-i",
                               "testsrc=size=320x240:rate=30", "-t", "4", "-vf", r"select='not(between(n\,45\,49))'",
                               "-fps_mode", "passthrough", "-c:v", "mpeg2video", "-g", "1", "-q:v", "4",
                               "-f", "mpegts", f"udp://127.0.0.1:{port}?pkt_size=1316"])
    try:
        with Camera(f"udp://127.0.0.1:{port}?timeout=5000000", fps=30) as cam:
            assert cam.live
            frames = list(cam.frames())
    finally:
        sender.wait(timeout=30)
    assert len(frames) > 60 and frames[0].image.shape == (240, 320, 3)
    t = np.array([f.time_s for f in frames])
    assert np.all(np.diff(t) > 0)
    gap = [f for f in frames if f.dropped >= 5]
    assert gap and abs(gap[0].time_s - 50 / 30) < 0.02 and gap[0].dropped == 5  # the cut, found where it is
    assert frames[-1].index + 1 == len(frames) + cam.dropped  # every frame is either read or counted as dropped
