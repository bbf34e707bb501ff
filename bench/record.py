"""Mocap receive benchmark (issue 6): 240 Hz x 60 joints over loopback in the rehearse OSC scheme.

Modes: one bundle per frame (timetagged, /rehearse/frame + 60 /rehearse/j), one message per
joint (61 datagrams per frame: 14,400 joint messages/s plus the frame markers), ``slip``: the
bundles over one TCP connection with OSC 1.1 SLIP framing (oscdump cannot take it), and
``natnet``: the NatNetThree2OSC preset (/frame/start, a position and a quat message per bone,
/frame/end: 122 datagrams per frame, 29,280/s).
A sender process paces frames at 240 Hz and sends every datagram to two ports: our
:class:`drivers.osc_mocap.MocapReceiver` (in this process, alone, so this process's CPU time
is the receive path's) and liblo's ``oscdump`` (line-buffered output to a file, its CPU time from wait4).
Targets: zero dropped frames and under 30 % of one core.

Run: .venv/bin/python bench/record.py [--seconds 60]   (600 for the 10-minute run; oscdump optional)
"""

from __future__ import annotations

import argparse
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from rehearse.config import MOCAP_PRESETS  # noqa: E402
from rehearse.drivers.osc_mocap import MocapReceiver, load_preset  # noqa: E402

JOINTS = [f"joint{j:02d}" for j in range(60)]
RATE = 240.0

SENDER = r"""
import socket, sys, time
import numpy as np
sys.path.insert(0, sys.argv[1])
from rehearse.config import MOCAP_PRESETS
from rehearse.drivers.osc_mocap import encode_frame_bundle, encode_message, encode_preset_frame, joint_messages, load_preset
from rehearse.drivers.osc_mocap import slip_encode
mode, seconds, ports = sys.argv[2], float(sys.argv[3]), [int(p) for p in sys.argv[4:]]
names = [f"joint{j:02d}" for j in range(60)]
rng = np.random.default_rng(0)
pos = rng.normal(size=(240, 60, 3)); q = rng.normal(size=(240, 60, 4))
q /= np.linalg.norm(q, axis=2, keepdims=True)
joints = [joint_messages(names, pos[f], q[f]) for f in range(240)]  # one second of distinct poses
s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
s.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, 4 << 20)
dests = [("127.0.0.1", p) for p in ports]
natnet = load_preset("natnet", MOCAP_PRESETS)
ids = [str(j + 1) for j in range(60)]
if mode == "slip":
    tcp = socket.create_connection(dests[0])
    tcp.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
n = int(seconds * 240)
t0 = time.time() + 0.2
for k in range(n):
    t = t0 + k / 240
    d = t - time.time()
    if d > 0:
        time.sleep(d)
    if mode == "slip":
        tcp.sendall(slip_encode(encode_frame_bundle(k, names, pos[k % 240], q[k % 240], t)))
        continue
    if mode == "bundle":
        pkts = [encode_frame_bundle(k, names, pos[k % 240], q[k % 240], t)]
    elif mode == "natnet":
        pkts = encode_preset_frame(natnet, k, ids, pos[k % 240], q[k % 240])
    else:
        pkts = [encode_message("/rehearse/frame", "i", k)] + joints[k % 240]
    for p in pkts:
        for a in dests:
            s.sendto(p, a)
print(n, flush=True)
"""


def run_mode(mode: str, seconds: float) -> dict:
    """Stream ``seconds`` of frames in ``mode``; our counts and CPU, and oscdump's (UDP modes)."""
    oscdump = shutil.which("oscdump") if mode != "slip" else None
    kw = {"transport": "tcp"} if mode == "slip" else {}
    if mode == "natnet":
        kw = {"preset": load_preset("natnet", MOCAP_PRESETS), "frame_time": 1 / RATE}
    with MocapReceiver(JOINTS, **kw) as rx, tempfile.TemporaryDirectory() as tmp:
        ports = [rx.port]
        dump = None
        if oscdump:
            probe = MocapReceiver(["x"])
            dump_port = probe.port  # a free port for oscdump (closed just before it binds)
            probe.close()
            out = open(Path(tmp) / "dump.txt", "wb")
            dump = subprocess.Popen([oscdump, "-L", str(dump_port)], stdout=out, stderr=subprocess.DEVNULL)
            ports.append(dump_port)
            time.sleep(0.3)
        sender = subprocess.Popen([sys.executable, "-c", SENDER, str(REPO), mode, str(seconds), *map(str, ports)],
                                  stdout=subprocess.PIPE, text=True)
        frames = 0
        cpu0, wall0 = time.process_time(), time.monotonic()
        first = None
        while sender.poll() is None or frames < seconds * RATE:
            got = rx.poll(0.05)
            if got and first is None:
                first = time.monotonic()
                cpu0, wall0 = time.process_time(), first  # measure the streaming, not the start-up wait
            frames += len(got)
            if sender.poll() is not None and not got:
                break
        cpu, wall = time.process_time() - cpu0, time.monotonic() - wall0
        sent = int(sender.stdout.read().strip() or 0)
        sender.stdout.close()
        sender.wait()
        result = {"mode": mode, "sent": sent, "frames": frames, "dropped": rx.stats.dropped,
                  "incomplete": rx.stats.incomplete, "junk": rx.stats.junk, "messages": rx.stats.messages,
                  "cpu_pct": 100 * cpu / wall, "wall": wall}
        if dump is not None:
            time.sleep(0.3)
            os.kill(dump.pid, signal.SIGTERM)
            _, _, usage = os.wait4(dump.pid, 0)
            dump.returncode = 0
            out.close()
            lines = (Path(tmp) / "dump.txt").read_bytes().count(b"\n")
            result["oscdump_messages"] = lines
            result["oscdump_cpu_pct"] = 100 * (usage.ru_utime + usage.ru_stime) / wall
    return result


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seconds", type=float, default=60.0, help="seconds per mode (default 60; 600 = 10 minutes)")
    ap.add_argument("--modes", default="bundle,joint,slip,natnet", help="comma-separated (default: all four)")
    args = ap.parse_args()
    print("load: " + " ".join(f"{x:.2f}" for x in os.getloadavg()), flush=True)
    for mode in args.modes.split(","):
        r = run_mode(mode, args.seconds)
        expected = r["sent"] * (122 if mode == "natnet" else 61)
        line = (f"{mode:6s}: {r['frames']}/{r['sent']} frames, {r['dropped']} dropped, {r['incomplete']} incomplete, "
                f"{r['messages']}/{expected} messages ({r['messages'] / r['wall']:.0f}/s), "
                f"receive CPU {r['cpu_pct']:.1f} % of one core")
        if "oscdump_messages" in r:
            line += (f"; oscdump {r['oscdump_messages']}/{expected} messages, "
                     f"CPU {r['oscdump_cpu_pct']:.1f} %")
        print(line, flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
