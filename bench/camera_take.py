"""A take with a camera under load (issue 22): 720p at 30 fps video beside a 240 Hz mocap stream, on 2 cores.

Two figures:

1. Load.  A real `rehearse record` process records ``--seconds`` of a take (mocap over OSC from the
   simulated studio at 240 Hz in a process of its own, the bundled walk resampled to 240 Hz) with
   ``--camera udp://...``: a simulated network camera (rehearse/drivers/sim_stream_camera.py: 1280x720 frames
   drawn in a process of its own, encoded and streamed as MPEG-TS by ffmpeg).  The recorder decodes,
   stamps and encodes the video (MJPEG segments) on threads of its own beside the mocap.  Targets: 0
   mocap frames lost; video frames dropped counted and under 1 %.  Also the recorder's CPU time.
2. Frame-time error.  A 30 fps stream handed to ffmpeg ``--latency`` s (+ up to ``--jitter`` s) after
   each frame's capture is recorded twice: the first recording measures the camera's whole latency (the
   given one plus ffmpeg's pipeline, as a latency calibration does); the second is recorded with it
   taken off, and each frame's stamp is compared with its capture time (each frame shows its number).
   Target: within one frame (33 ms).

Run:  .venv/bin/python bench/camera_take.py [--seconds 60] [--append]
"""

from __future__ import annotations

import argparse
import os
import re
import subprocess
import sys
import tempfile
import threading
import time
from datetime import UTC, datetime
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from rehearse.drivers.camera import Camera  # noqa: E402
from rehearse.drivers.sim_stream_camera import StreamedCamera, read_number  # noqa: E402
from rehearse.footage import read_footage  # noqa: E402
from rehearse.record.camera import CameraRecording  # noqa: E402
from tests.drivers.peers import free_port  # noqa: E402

CLIP = REPO / "rehearse" / "data" / "bvh" / "cmu_12_01_walk.bvh"
ENV = dict(os.environ, PYTHONPATH=str(REPO), PYTHONUNBUFFERED="1")

MOCAP_SENDER = r"""
import sys, time
from rehearse.drivers.sim_studio import SimStudio
from rehearse.motion import read_bvh
from rehearse.record.studio import clip_stream
clip = read_bvh(sys.argv[1])
names, pos, quats = clip_stream(clip)
studio = SimStudio(names, pos, quats, clip.frame_time, "127.0.0.1", int(sys.argv[2]))
studio.start()
time.sleep(float(sys.argv[3]))
studio.stop()
print(studio.sent, studio.dropped)
"""

CAMERA_SENDER = r"""
import sys, time
from rehearse.drivers.sim_stream_camera import StreamedCamera
cam = StreamedCamera(int(sys.argv[1]), size=(1280, 720), fps=30.0)
cam.start()
time.sleep(float(sys.argv[2]))
cam.stop()
print(len(cam.truth))
"""


def udp_bound(port: int) -> bool:
    """Whether a socket of this machine listens on UDP ``port`` (/proc/net/udp)."""
    for table in ("/proc/net/udp", "/proc/net/udp6"):
        try:
            rows = Path(table).read_text().splitlines()[1:]
        except OSError:
            continue
        if any(len(r.split()) > 1 and r.split()[1].endswith(f":{port:04X}") for r in rows):
            return True
    return False


def wait_bound(port: int, proc: subprocess.Popen, what: str, timeout_s: float = 60.0) -> None:
    deadline = time.monotonic() + timeout_s
    while not udp_bound(port):
        if proc.poll() is not None or time.monotonic() > deadline:
            raise SystemExit(f"{what} never listened on UDP {port}")
        time.sleep(0.01)


def load_run(seconds: float, work: Path, niceness: int = 0) -> dict:
    """Figure 1: a real `rehearse record` with a 240 Hz mocap stream and a 720p camera stream."""
    from rehearse.motion import Motion, read_bvh, write_bvh
    from rehearse.motion.resample import resample

    rig = work / "walk240.bvh"
    walk = resample(read_bvh(CLIP), 240.0)
    # there and back again: the stream loops the clip, and a loop that jumps back to the first pose is a
    # glitch the library refuses; played forwards then backwards the motion never jumps
    there_and_back = np.concatenate([walk.values, walk.values[-2:0:-1]])
    write_bvh(Motion(walk.skeleton, walk.frame_time, there_and_back), rig)
    measures = max(1, int(round(seconds / 2.0)))  # 120 bpm in 4/4: two seconds a measure
    mocap_port, camera_port = free_port(), free_port()
    lib = work / "lib"
    cmd = [sys.executable, "-m", "rehearse", "-q", "record", "--bpm", "120", "--measures", str(measures),
           "--count-in", "1", "--ready", "1", "--source", f"osc://127.0.0.1:{mocap_port}", "--skeleton", str(rig),
           "--fps", "240", "--take", "load", "--library", str(lib),
           "--camera", f"udp://127.0.0.1:{camera_port}?timeout=5000000", "--camera-fps", "30"]
    nice = ["nice", "-n", str(niceness)] if niceness else []  # the studio's machine: ahead of other work
    cmd = nice + cmd
    recorder = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=ENV, text=True)
    total = measures * 2.0 + 2.0 + 15.0  # the take, its count-in and a margin for starting up
    wait_bound(mocap_port, recorder, "the recorder's mocap receiver")
    mocap = subprocess.Popen([*nice, sys.executable, "-c", MOCAP_SENDER, str(rig), str(mocap_port), str(total)],
                             stdout=subprocess.PIPE, env=ENV, text=True)
    wait_bound(camera_port, recorder, "the recorder's camera")
    camera = subprocess.Popen([*nice, sys.executable, "-c", CAMERA_SENDER, str(camera_port), str(total)],
                              stdout=subprocess.PIPE, env=ENV, text=True)
    started = time.monotonic()
    loads: list[float] = []
    sampling = threading.Event()

    def sample_load() -> None:  # the machine's load while the take records: other work shares the cores
        while not sampling.wait(1.0):
            loads.append(os.getloadavg()[0])

    sampler = threading.Thread(target=sample_load, daemon=True)
    sampler.start()
    _, status, usage = os.wait4(recorder.pid, 0)
    sampling.set()
    wall = time.monotonic() - started
    out, err = recorder.stdout.read(), recorder.stderr.read()
    recorder.returncode = os.waitstatus_to_exitcode(status)
    for p in (mocap, camera):  # each ends by itself after ``total`` seconds; stopped by its pid if not by then
        try:
            p.wait(total + 30 - (time.monotonic() - started))
        except subprocess.TimeoutExpired:
            p.terminate()
            p.wait(30)
    if recorder.returncode != 0:
        raise SystemExit(f"rehearse record failed ({recorder.returncode}):\n{out}\n{err}")
    got = re.search(r"(\d+) frames received, (\d+) dropped \((\d+) filled in\)", out)
    cam = re.search(r"camera: (\d+) frames, (\d+) dropped by the camera, (\d+) too late", out)
    footage = read_footage(lib / "recording" / "load.footage")
    span = float(footage.times_s[-1] - footage.times_s[0]) if len(footage) > 1 else 0.0
    expected = int(round(span * 30.0)) + 1
    steps = np.diff(footage.times_s) * 30.0  # frame intervals, in frames: 1 when the stamps are regular
    irregular = int(np.sum(np.abs(steps - np.round(steps)) > 0.5) + np.sum(np.round(steps) < 1))
    frames, dropped, late = (int(g) for g in cam.groups())
    # the outsider's count: every frame shows its number, so the numbers missing between the first and the
    # last frame kept are the frames lost, whatever the recorder's own counters say
    numbers = np.array([read_number(img) for _, img in footage.frames()])
    span_numbers = int(numbers.max() - numbers.min() + 1) if len(numbers) else 0
    missing = span_numbers - len(np.unique(numbers))
    with_clips = sum(1 for c in (lib / "clips").glob("*.footage"))
    return {"mocap_received": int(got.group(1)), "mocap_dropped": int(got.group(2)),
            "mocap_filled": int(got.group(3)), "video_frames": frames, "video_dropped": dropped,
            "video_late": late, "video_expected": expected, "video_span_s": span,
            "video_lost_pct": 100.0 * (dropped + late + max(0, expected - frames - dropped - late)) / max(1, expected),
            "video_missing_numbers": missing, "video_numbered_span": span_numbers,
            "video_missing_pct": 100.0 * missing / max(1, span_numbers),
            "video_repeated_numbers": int(len(numbers) - len(np.unique(numbers))),
            "cpu_s": usage.ru_utime + usage.ru_stime, "wall_s": wall, "clips_with_video": with_clips,
            "measures": measures, "irregular": irregular, "load_mean": float(np.mean(loads)) if loads else 0.0,
            "load_max": max(loads, default=0.0)}


def stamp_run(seconds: float, latency: float, jitter: float, taken_off: float, work: Path) -> np.ndarray:
    """Record ``seconds`` of a 30 fps stream of known latency and jitter; each frame's stamp minus its capture."""
    port = free_port()
    opened: dict = {}

    def open_camera() -> None:
        opened["cam"] = Camera(f"udp://127.0.0.1:{port}?timeout=1000000", fps=30.0)

    opener = threading.Thread(target=open_camera, daemon=True)
    opener.start()
    while not udp_bound(port):
        time.sleep(0.01)
    zero = time.time()
    folder = Path(tempfile.mkdtemp(dir=work)) / "f"
    with StreamedCamera(port, fps=30.0, size=(320, 240), latency_s=latency, jitter_s=jitter,
                        frames=int(seconds * 30)) as sender:
        sender.start(zero + 0.1)
        opener.join(60)
        rec = CameraRecording("udp", folder, lambda: time.time() - zero, latency_s=taken_off, camera=opened["cam"])
        rec.start()
        sender.done(seconds + 60)
        rec.wait_ended(10)
        rec.stop()
    footage = read_footage(folder)
    captured = {n: c - zero for n, c, _ in sender.truth}
    numbers = [read_number(img) for _, img in footage.frames()]
    return footage.times_s - np.array([captured[n] for n in numbers])


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seconds", type=float, default=60.0, help="the take's length (default 60)")
    ap.add_argument("--latency", type=float, default=0.080, help="the simulated camera's added latency, s")
    ap.add_argument("--jitter", type=float, default=0.030, help="its added jitter (uniform, up to), s")
    ap.add_argument("--nice", type=int, default=0, metavar="N",
                    help="run the recorder and both senders at this niceness (e.g. -10 as root: a machine shared "
                         "with other work, the take ahead of it, as on a studio's own machine; default 0)")
    ap.add_argument("--append", action="store_true", help="append the figures to bench/RESULTS.md")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory(prefix="rehearse-camera-bench-") as tmp:
        work = Path(tmp)
        print(f"frame-time error: 30 fps, latency {args.latency * 1000:.0f} ms + jitter up to "
              f"{args.jitter * 1000:.0f} ms ...", flush=True)
        first = stamp_run(10.0, args.latency, args.jitter, args.latency, work)
        pipeline = float(np.median(first))  # what the given latency leaves: ffmpeg's own pipeline
        calibrated = args.latency + pipeline
        error = stamp_run(20.0, args.latency, args.jitter, calibrated, work)
        print(f"  beyond the given latency the stream is {pipeline * 1000:.1f} ms late (ffmpeg's pipeline); "
              f"with {calibrated * 1000:.1f} ms taken off, over {len(error)} frames: "
              f"|error| max {np.abs(error).max() * 1000:.1f} ms, 95th pct {np.quantile(np.abs(error), 0.95) * 1000:.1f} "
              f"ms, mean {error.mean() * 1000:+.1f} ms", flush=True)
        print(f"load: {args.seconds:.0f} s take, 240 Hz mocap + 1280x720 30 fps camera ...", flush=True)
        r = load_run(args.seconds, work, args.nice)
    lines = [
        f"- frame-time error (30 fps, {args.latency * 1000:.0f} ms latency + up to {args.jitter * 1000:.0f} ms "
        f"jitter, ffmpeg MPEG-TS over UDP): the stream is {pipeline * 1000:.0f} ms later still (ffmpeg's pipeline, "
        f"measured by a first recording as a calibration would); with {calibrated * 1000:.0f} ms taken off, "
        f"{len(error)} frames: |error| max **{np.abs(error).max() * 1000:.1f} ms**, 95th percentile "
        f"{np.quantile(np.abs(error), 0.95) * 1000:.1f} ms (target ≤ 33 ms)",
        f"- load ({r['measures']} measures, {r['video_span_s']:.1f} s of video): mocap {r['mocap_received']} frames "
        f"received, **{r['mocap_dropped']} dropped**, {r['mocap_filled']} filled in; video {r['video_frames']} "
        f"frames of {r['video_expected']} expected, {r['video_dropped']} dropped by the camera, {r['video_late']} "
        f"too late for the encoder: **{r['video_lost_pct']:.2f} % lost** (target < 1 %); by the frames' own "
        f"numbers, {r['video_missing_numbers']} of {r['video_numbered_span']} missing "
        f"(**{r['video_missing_pct']:.2f} %**), {r['video_repeated_numbers']} repeated; {r['irregular']} frame "
        f"intervals off the 30 fps grid by over half a frame; {r['clips_with_video']} "
        f"clips with their video; the recorder used {r['cpu_s']:.1f} s CPU in {r['wall_s']:.1f} s "
        f"({100 * r['cpu_s'] / r['wall_s']:.0f} % of one core); machine load average {r['load_mean']:.1f} mean, "
        f"{r['load_max']:.1f} max (other users' work included)" + (f", take at nice {args.nice}" if args.nice else ""),
    ]
    print("\n".join(lines))
    if args.append:
        stamp = datetime.now(UTC).strftime("%Y-%m-%d %H:%M UTC")
        with open(REPO / "bench" / "RESULTS.md", "a", encoding="utf-8") as f:
            f.write(f"\n## Camera takes (bench/camera_take.py, issue 22; {stamp}, {os.cpu_count()} cores)\n\n"
                    + "\n".join(lines) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
