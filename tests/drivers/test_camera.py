"""rehearse/drivers/camera.py on a real stream: ffmpeg sends MPEG-TS over UDP, with five frames cut out of it."""

from __future__ import annotations

import subprocess
import threading
import time
from pathlib import Path

import numpy as np

from rehearse.drivers.camera import Camera
from tests.conftest import require_program
from tests.drivers.peers import free_port


def _udp_port_bound(port: int) -> bool:
    """Whether some socket of this machine listens on UDP ``port`` (the kernel's own table, /proc/net/udp)."""
    for table in ("/proc/net/udp", "/proc/net/udp6"):
        try:
            rows = Path(table).read_text().splitlines()[1:]
        except OSError:
            continue
        if any(row.split()[1].endswith(f":{port:04X}") for row in rows if len(row.split()) > 1):
            return True
    return False


def test_udp_stream_frames_times_and_a_dropped_run() -> None:
    ffmpeg = require_program("ffmpeg")
    port = free_port()
    # The camera opens first and the sender starts once the camera's socket is bound: datagrams sent to a
    # port no one listens on are gone, and the stream's clock starts at the first frame received, so a
    # sender that starts first (as it does on a busy machine, where opening OpenCV is slow) would shift
    # every time by the frames the camera missed.  Opening blocks until frames come, hence the thread.
    opened: dict = {}

    def open_camera() -> None:
        try:
            opened["cam"] = Camera(f"udp://127.0.0.1:{port}?timeout=10000000", fps=30)  # 10 s: a start, or the end
        except BaseException as exc:  # re-raised in the test's thread
            opened["error"] = exc

    opener = threading.Thread(target=open_camera, daemon=True)
    opener.start()
    deadline = time.monotonic() + 60
    while not _udp_port_bound(port) and opener.is_alive() and time.monotonic() < deadline:
        time.sleep(0.01)
    assert _udp_port_bound(port), opened.get("error") or "the camera never listened on its port"
    # 4 s of a 30 fps test pattern in real time; frames 45-49 are cut out but the others keep their times
    sender = subprocess.Popen([ffmpeg, "-hide_banner", "-loglevel", "error", "-re", "-f", "lavfi", "-i",
                               "testsrc=size=320x240:rate=30", "-t", "4", "-vf", r"select='not(between(n\,45\,49))'",
                               "-fps_mode", "passthrough", "-c:v", "mpeg2video", "-g", "1", "-q:v", "4",
                               "-f", "mpegts", f"udp://127.0.0.1:{port}?pkt_size=1316"])
    try:
        opener.join(60)
        if "error" in opened:
            raise opened["error"]
        with opened["cam"] as cam:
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
