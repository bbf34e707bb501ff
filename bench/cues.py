"""Cue playback and device benchmarks (issue 7).

1. 1,000 cues on the internal clock (10 ms apart, looks on a simulated universe, every tenth
   also MSC and OSC): fire time minus scheduled time, p50 / p99 / max.  Target p99 < 2 ms.
2. Sustained Enttec DMX refresh with 512 channels through a real socat pty pair, counted by an
   independent reader for 5 s.  Target >= 40 Hz.  Peer: olad driving the same kind of pty as a
   USB Pro widget (its own refresh rate, seen by our widget twin).
3. Cues chasing an incoming MIDI clock (120 bpm) whose ticks jitter by ±2 ms (uniform):
   cue fire time minus the ideal (jitter-free) beat time, p50 / p99 / max.  Target p99 < 5 ms.
   (a) in process (the clock's bytes fed to the clock source as they "arrive");
   (b) through JACK: a sender process (rtmidi JACK output) -> jackd -R (dummy, 256-frame periods,
       BENCH_JACK_PERIOD to change) -> our JACK input (rtmidi queue read by our thread, transport timestamps).
       rtmidi stamps events per JACK cycle, half a period late on average; the clock source undoes that
       from JACK's period (ClockDecoder.quantum_s).  BENCH_NO_QUANTUM=1 turns that off (the old figure).

Run: .venv/bin/python bench/cues.py   (socat, olad, jackd optional: missing ones are reported)
"""

from __future__ import annotations

import os
import random
import shutil
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from rehearse.cues.clocks import InternalClock, MidiClockSource  # noqa: E402
from rehearse.cues.outputs import parse_outputs  # noqa: E402
from rehearse.cues.player import Player  # noqa: E402
from rehearse.drivers.enttec import EnttecPro  # noqa: E402
from rehearse.drivers.midi import ClockDecoder  # noqa: E402
from rehearse.drivers.netdmx import ArtNetSender  # noqa: E402
from rehearse.drivers.sim import SimEnttecWidget  # noqa: E402
from rehearse.music.timeline import TempoMap  # noqa: E402
from rehearse.show.cues import parse_cues  # noqa: E402
from tests.drivers.peers import Jackd, Olad, PtyPair, public_dir, wait_for  # noqa: E402


def pct(a, qs=(50, 99, 100)) -> str:
    a = np.asarray(a)
    return " / ".join(f"{np.percentile(a, q):.3f}" for q in qs)


def bench_internal(n: int = 1000) -> dict:
    tm = TempoMap.constant(240, measures=n // 100 + 2)  # 1 s per measure, 100 cues per measure
    objs = []
    for k in range(n):
        acts = [{"type": "look", "channels": {str(1 + k % 512): k % 256}, "up_s": 0.05}]
        if k % 10 == 0:
            acts += [{"type": "msc", "command": "GO", "cue": str(k + 1)}, {"type": "osc", "target": "qlab", "action": "start", "cue": str(k)}]
        objs.append({"number": str(k + 1), "trigger": {"type": "at", "measure": 2 + k // 100, "beat": 1 + (k % 100) * 0.04}, "actions": acts})
    player = Player(parse_cues(objs), tm, InternalClock(), parse_outputs(["dmx=sim", "msc=sim", "qlab=sim"]), min_go_interval_s=0)
    player.start()
    try:
        player.wait_idle(n / 100 + 10)
    finally:
        player.close()
    late = [r.late_ms for r in player.log]
    policy = next((e["policy"] for e in player.events if e["event"] == "scheduler"), "?")
    return {"fired": len(late), "late_ms": late, "policy": policy}


def bench_enttec(seconds: float = 5.0) -> dict | None:
    if not shutil.which("socat"):
        return None
    import serial

    with public_dir() as tmp, PtyPair(tmp) as pty, serial.Serial(pty.b, timeout=0.05) as rx:
        dmx = EnttecPro(pty.a, rate_hz=44.0).start()
        try:
            dmx.set_channels(bytes(range(256)) * 2)
            time.sleep(0.2)
            rx.reset_input_buffer()
            buf = bytearray()
            t0 = time.monotonic()
            while time.monotonic() - t0 < seconds:
                buf += rx.read(8192)
            dt = time.monotonic() - t0
        finally:
            dmx.close()
    # independent count: complete 518-byte label-6 frames (7E 06 01 02 ... E7)
    frames, i = 0, buf.find(b"\x7e\x06\x01\x02")
    while 0 <= i and i + 518 <= len(buf):
        if buf[i + 517] == 0xE7:
            frames += 1
            i += 518
        else:
            i = buf.find(b"\x7e\x06\x01\x02", i + 1)
    return {"hz": frames / dt, "frames": frames, "seconds": dt}


def bench_ola_usbpro(seconds: float = 5.0) -> dict | None:
    if not (shutil.which("olad") and shutil.which("socat")) or os.geteuid() != 0:
        return None
    with public_dir() as tmp:
        devdir = tmp / "dev"
        devdir.mkdir()
        os.chmod(devdir, 0o777)
        plugins = {"artnet": {"ip": "127.0.0.1", "use_loopback": "true"},
                   "usbserial": {"device_dir": str(devdir), "device_prefix": "ttyUSB"}}  # fmt: skip
        with PtyPair(devdir, a="ttyUSB0", b="w", mode=0o666) as pty, SimEnttecWidget(pty.b) as widget, Olad(tmp, plugins) as ola:
            out = wait_for(lambda: [p for p in ola.ports() if "Usb Pro" in p["device"] and p["is_output"]], 10, "OLA's widget")
            art = [p for p in ola.ports() if p["device"].startswith("ArtNet") and not p["is_output"]][0]
            ola.patch(1, [art["id"], out[0]["id"]])
            with ArtNetSender("127.0.0.1", 1, rate_hz=44) as a:
                a.set_channels(bytes(range(256)) * 2)
                time.sleep(1.0)
                n0, t0 = len(widget.frames), time.monotonic()
                time.sleep(seconds)
                n1, t1 = len(widget.frames), time.monotonic()
    return {"hz": (n1 - n0) / (t1 - t0)}


def clock_cues(tm: TempoMap, beats: int) -> list[dict]:
    return [{"number": str(k + 1), "trigger": {"type": "at", "measure": 2 + k // 4, "beat": 1 + k % 4}} for k in range(beats)]


def jitter_clock(feed, t0: float, period: float, n: int, jitter_s: float, seed: int = 7) -> None:
    """Send FA at t0 then n F8 ticks at t0 + i*period + U(-j, j) (absolute deadlines, sorted)."""
    rnd = random.Random(seed)
    times = sorted(t0 + i * period + rnd.uniform(-jitter_s, jitter_s) for i in range(1, n + 1))
    time.sleep(max(0.0, t0 - time.monotonic()))
    feed(b"\xfa")
    for t in times:
        d = t - time.monotonic()
        if d > 0:
            time.sleep(d)  # no busy-wait: in process it would hold the GIL the receiver needs
        feed(b"\xf8")


JACK_PERIOD = int(os.environ.get("BENCH_JACK_PERIOD", "256"))  # frames at 48 kHz

SENDER = """
import sys, time, mido
sys.path.insert(0, ".")
from bench.cues import jitter_clock
from rehearse.drivers.midi import backend
period, n, jitter = float(sys.argv[1]), int(sys.argv[2]), float(sys.argv[3])
out = backend("jack").open_output("bench clock", virtual=True)
print("ready", flush=True)
t0 = float(sys.stdin.readline())
jitter_clock(lambda b: out.send(mido.Message.from_bytes(list(b))), t0, period, n, jitter)
time.sleep(0.2)
out.close()
"""


def bench_midi_clock(jack: bool, beats: int = 120, jitter_s: float = 0.002) -> dict | None:
    bpm = 120.0
    tm = TempoMap.constant(bpm, measures=beats // 4 + 4)
    period = 60.0 / bpm / 24
    n_ticks = (beats + 8) * 24
    jackd = None
    try:
        if jack:
            if not (shutil.which("jackd") and shutil.which("jack_connect")):
                return None
            tmp = Path(os.environ.get("TMPDIR", "/tmp"))
            jackd = Jackd(tmp, period=JACK_PERIOD, realtime=os.geteuid() == 0)
            jackd.start()
            os.environ["JACK_DEFAULT_SERVER"] = jackd.name
            source = MidiClockSource(tm, ClockDecoder(), port="rehearse clock", api="jack")
        else:
            source = MidiClockSource(tm, ClockDecoder())
        player = Player(parse_cues(clock_cues(tm, beats)), tm, source, parse_outputs(["dmx=sim"]), min_go_interval_s=0)
        player.start()
        if jack and os.environ.get("BENCH_NO_QUANTUM"):
            source.decoder.quantum_s = 0.0
        quantum = source.decoder.quantum_s
        if jack:
            # the sender is another process (as a DAW would be), so its busy-waiting cannot delay our input thread
            sender = subprocess.Popen(
                [sys.executable, "-c", SENDER, str(period), str(n_ticks), str(jitter_s)],
                env=dict(os.environ), stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True, cwd=REPO,
            )  # fmt: skip
            assert sender.stdout.readline().strip() == "ready"
            src = wait_for(lambda: [p for p in jackd.lsp() if p.endswith("bench clock")], 5, "the sender's port")[0]
            dst = wait_for(lambda: [p for p in jackd.lsp() if p.endswith("rehearse clock")], 5, "our port")[0]
            subprocess.run(["jack_connect", src, dst], env=jackd.env, check=True, timeout=5)
            time.sleep(0.3)
            t0 = time.monotonic() + 0.5  # CLOCK_MONOTONIC is system-wide: the child can wait for it
            sender.stdin.write(f"{t0!r}\n")
            sender.stdin.flush()
            sender.wait(n_ticks * period + 20)
        else:

            def feed(b: bytes) -> None:
                source.feed(b, time.monotonic())

            def gen_run() -> None:
                # the bytes arrive on a real-time thread, as they do from TimedInput's reader (SCHED_FIFO 25):
                # a normal thread here is woken late by the machine's other load, a late sender, not a late cue
                from rehearse.drivers import set_realtime

                set_realtime(25)
                jitter_clock(feed, t0, period, n_ticks, jitter_s)

            t0 = time.monotonic() + 0.5
            gen = threading.Thread(target=gen_run, daemon=True)
            gen.start()
            gen.join(n_ticks * period + 10)
        player.wait_idle(2)
        player.close()
        # the ideal wall time of song time s is t0 + s (clock 0 = FA at t0, tempo exactly 120 bpm)
        errs = [(player._t_start + r.fired_s) - (t0 + r.song_s_ideal) for r in _with_ideal(player, tm)]
        return {"fired": len(errs), "err_ms": [e * 1000 for e in errs], "quantum_ms": quantum * 1000}
    finally:
        if jackd is not None:
            jackd.close()
            os.environ.pop("JACK_DEFAULT_SERVER", None)


def _with_ideal(player: Player, tm: TempoMap):
    for r in player.log:
        c = player.cues[player.cues.index(r.number)]
        r.song_s_ideal = float(tm.measure_beat_to_seconds(c.trigger.measure, c.trigger.beat))
        yield r


def main() -> int:
    load = os.getloadavg()[0]
    print(f"bench/cues.py  {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}  load {load:.1f}  cores {os.cpu_count()}")
    r = bench_internal()
    print(f"1. internal clock, {r['fired']} cues, scheduler {r['policy']}: fire - scheduled p50/p99/max = {pct(r['late_ms'])} ms "
          f"(target p99 < 2 ms) {'PASS' if np.percentile(r['late_ms'], 99) < 2 else 'MISS'}")  # fmt: skip
    e = bench_enttec()
    if e is None:
        print("2. Enttec refresh: socat missing")
    else:
        print(f"2. Enttec 512 ch through a socat pty: {e['hz']:.1f} Hz ({e['frames']} frames in {e['seconds']:.1f} s) "
              f"(target >= 40 Hz) {'PASS' if e['hz'] >= 40 else 'MISS'}")  # fmt: skip
    o = bench_ola_usbpro()
    print("   peer: olad -> USB Pro on a pty: " + ("not run (needs olad, socat, root)" if o is None else f"{o['hz']:.1f} Hz"))
    for jack in (False, True):
        m = bench_midi_clock(jack)
        name = f"through JACK (dummy, {JACK_PERIOD}-frame periods)" if jack else "in process"
        if m is not None and jack:
            name += f", stamps {m['quantum_ms']:.2f} ms cycles" + (" (quantum off)" if os.environ.get("BENCH_NO_QUANTUM") else "")
        if m is None:
            print(f"3. MIDI clock chase {name}: jackd missing")
            continue
        err = np.abs(m["err_ms"])
        print(f"3. MIDI clock 120 bpm ±2 ms jitter, {name}, {m['fired']} cues: |fire - ideal| p50/p99/max = {pct(err)} ms; "
              f"mean signed {np.mean(m['err_ms']):+.3f} ms (target p99 < 5 ms) {'PASS' if np.percentile(err, 99) < 5 else 'MISS'}")  # fmt: skip
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
