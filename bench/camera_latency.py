"""Camera latency measured by flashing the rig, against a simulated camera of known latency and jitter.

  .venv/bin/python bench/camera_latency.py [--flashes 8] [--repeat 3]

For each case a :class:`rehearse.drivers.sim_camera.SimCamera` (30 fps, the given latency, a uniform
jitter, an instant or a frame-long exposure) watches the demo patch on a simulated DMX output
(``dmx=sim``, the cue player's output); ``rehearse.track.latency.calibrate`` flashes the fixtures and
finds the latency.  Then the same camera records a show-clock video (``rehearse.cues.video.ShowVideo``,
the internal clock at 100 % and 200 %) with the latency found; each frame's stamp is compared with the
show time at which the frame was really taken.  Printed: the truth (the least delay when the driver stamps
frames, the mean delay when frames are stamped on arrival), the latency
found and its error, and the frame-time error of the recording (p50 / max, ms; target ≤ 1 frame, 33 ms).
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from rehearse.cues.clocks import InternalClock  # noqa: E402
from rehearse.cues.looks import default_patch  # noqa: E402
from rehearse.cues.outputs import parse_outputs  # noqa: E402
from rehearse.cues.video import ShowVideo  # noqa: E402
from rehearse.drivers.camera import Camera  # noqa: E402
from rehearse.drivers.sim_camera import SimCamera, dmx_scene  # noqa: E402
from rehearse.footage import read_footage  # noqa: E402
from rehearse.track.latency import calibrate, camera_frames, fixture_flasher  # noqa: E402

FPS = 30.0
CASES = [(0.040, 0.0, "instant"), (0.090, 0.010, "instant"), (0.090, 0.010, "frame"), (0.150, 0.030, "frame"),
         (0.250, 0.020, "instant")]
# "driver": the camera's driver stamps its frames at a steady rate (as V4L2 buffers, a stream's PTS): the recorder
# maps them onto the monotonic clock by the least-delayed frame, so the arrival jitter is taken out and the
# latency is the least delay; "arrival": no driver stamps, each frame is stamped when it arrives, so the
# latency found is the mean delay and each frame keeps its own jitter
STAMPS = {"driver": "sim", "arrival": "sim://"}


def one(latency: float, jitter: float, exposure: str, flashes: int, seed: int, stamps: str) -> dict:
    """Calibrate against one simulated camera, then record 2 s of show-clock video at 100 % and 200 % with it."""
    outputs = parse_outputs(["dmx=sim"])
    outputs.start()
    dmx = outputs.by_name["dmx"].device
    flasher = fixture_flasher(dmx, default_patch())
    scene = dmx_scene(dmx, flasher.changing())
    cam = Camera(STAMPS[stamps], capture=SimCamera(scene, FPS, latency, jitter, exposure=exposure, seed=seed))
    period = max(0.6, latency + 0.35)
    cal = calibrate(camera_frames(cam), flasher, FPS, flashes=flashes, period_s=period, on_s=0.25)
    cam.release()
    errors = []
    for rate in (1.0, 2.0):
        clock = InternalClock(rate)
        clock.start()
        sim = SimCamera(scene, FPS, latency, jitter, exposure=exposure, frames=60, seed=seed + 1)
        with tempfile.TemporaryDirectory() as tmp:
            video = ShowVideo(Camera(STAMPS[stamps], capture=sim), Path(tmp) / "v", clock,
                              latency_s=cal.latency_s).start()
            video.wait_ended(30.0)
            stats = video.stop()
            times = read_footage(Path(tmp) / "v").times_s
        truth = np.array([clock.now(shown) for shown, _ in sim.truth])
        if stats.frames == len(truth):  # frame k is truth k (none dropped by a busy encoder)
            errors.append(np.abs(times - truth) / rate)  # in seconds of the camera's own time
    err = np.concatenate(errors) if errors else np.array([np.nan])
    truth = latency + (jitter / 2 if stamps == "arrival" else 0.0)
    return {"truth": truth, "found": cal.latency_s, "error": cal.latency_s - truth, "spread": cal.spread_s,
            "seen": f"{cal.flashes}/{cal.commanded}", "p50": float(np.median(err)),
            "p95": float(np.percentile(err, 95)), "max": float(np.max(err)), "over": int((err > 1 / FPS).sum()),
            "frames": len(err)}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--flashes", type=int, default=8)
    ap.add_argument("--repeat", type=int, default=3, help="runs per case (the worst error is reported)")
    ap.add_argument("--stamps", choices=sorted(STAMPS), action="append", help="only these stamp sources")
    args = ap.parse_args()
    print("| stamps | latency | jitter | exposure | truth | found (worst of runs) | latency error | flashes seen | "
          "frame-time error p50 | p95 | max | frames over 33 ms |")
    print("| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |")
    for stamps in args.stamps or STAMPS:
        for latency, jitter, exposure in CASES:
            row(stamps, latency, jitter, exposure, args)
    return 0


def row(stamps: str, latency: float, jitter: float, exposure: str, args: argparse.Namespace) -> None:
    """One table row: the worst of ``args.repeat`` runs."""
    runs = [one(latency, jitter, exposure, args.flashes, seed, stamps) for seed in range(args.repeat)]
    worst = max(runs, key=lambda r: abs(r["error"]))
    print(f"| {stamps} | {latency * 1000:.0f} ms | 0–{jitter * 1000:.0f} ms | {exposure} | "
          f"{worst['truth'] * 1000:.1f} ms | "
          f"{worst['found'] * 1000:.1f} ms | {worst['error'] * 1000:+.1f} ms | {worst['seen']} | "
          f"{max(r['p50'] for r in runs) * 1000:.1f} ms | {max(r['p95'] for r in runs) * 1000:.1f} ms | "
          f"{max(r['max'] for r in runs) * 1000:.1f} ms | {sum(r['over'] for r in runs)} of "
          f"{sum(r['frames'] for r in runs)} |",
          flush=True)


if __name__ == "__main__":
    raise SystemExit(main())
