"""The timing-sensitive tests under load (issue 17): they must hold at load 2-3 on 2 cores.

Runs the test files whose assertions depend on real time (cue playback, recording to a click, the device
drivers, audio playback) with N busy-loop processes competing for the cores, R times over, and reports
per run: passed / failed / skipped, the failing tests, the wall time and the load average (1-minute, as
the kernel reports it: sampled every second, max and mean over the run).  pytest's full output of run K
is kept in test-output/load-run-K.txt.

The busy loops are plain Python processes (`while True: pass`) that end by themselves after
``--max-seconds`` even if this script is killed, and are stopped by their pid at the end.

By default the script aims at a load (``--load 2.5``, the issue's "load 2-3 on 2 cores"): once a second it
reads how many tasks are runnable now (/proc/loadavg's running count, the figure the load average is an
average of) and, from their mean over the last 10 s, starts a busy loop when the machine is below the
target and stops one when it is above, so pytest, the busy loops and whatever else runs on the machine
(other users' work) add up to about the target.  When others alone load the machine past the target, no
busy loop runs and the load reported is theirs.  ``--busy N`` instead runs exactly N busy loops.

Run:  .venv/bin/python bench/load.py                   # load about 2.5, 2 runs of the default files
      .venv/bin/python bench/load.py --load 4 --runs 1 tests/cues/test_cli.py
      .venv/bin/python bench/load.py --busy 3          # exactly 3 busy loops, whatever the load
      .venv/bin/python bench/load.py --append          # also append the results to bench/RESULTS.md
"""

from __future__ import annotations

import argparse
import os
import re
import subprocess
import sys
import threading
import time
from collections import deque
from datetime import UTC, datetime
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
FILES = ("tests/cues", "tests/record", "tests/drivers", "tests/music/test_playback.py")
BUSY = "import time\nend = time.monotonic() + {s}\nwhile time.monotonic() < end:\n    pass\n"


def start_busy(n: int, max_seconds: float) -> list[subprocess.Popen]:
    """``n`` busy-loop processes, each ending by itself after ``max_seconds``."""
    return [subprocess.Popen([sys.executable, "-c", BUSY.format(s=max_seconds)]) for _ in range(n)]


def stop_busy(procs: list[subprocess.Popen]) -> None:
    """Stop the busy loops this script started, each by its own pid."""
    for p in procs:
        if p.poll() is None:
            p.terminate()
    for p in procs:
        try:
            p.wait(5)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait()


def runnable_now() -> int:
    """Tasks runnable on the machine at this instant, not counting the caller (/proc/loadavg's 4th field)."""
    with open("/proc/loadavg", encoding="ascii") as f:
        running = int(f.read().split()[3].split("/")[0])
    return max(0, running - 1)


class LoadSampler:
    """The 1-minute load average once a second in a thread: max and mean over the run.

    With a ``target`` load it also keeps the machine near it: from the mean runnable count over the last
    ``window`` seconds it adds a busy loop (to ``busy``, at most ``max_busy``) below ``target - 0.5`` and
    stops one above ``target + 0.5``, at most one change per ``window`` so each change can show.
    """

    def __init__(self, busy: list[subprocess.Popen] | None = None, target: float | None = None,
                 max_busy: int = 6, max_seconds: float = 1800, window: int = 10) -> None:
        self.samples: list[float] = []
        self.busy = busy if busy is not None else []
        self.busy_counts: list[int] = []
        self.target, self.max_busy, self.max_seconds, self.window = target, max_busy, max_seconds, window
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def _run(self) -> None:
        recent: deque[int] = deque(maxlen=self.window)
        since_change = 0
        while not self._stop.wait(1.0):
            self.samples.append(os.getloadavg()[0])
            self.busy_counts.append(len(self.busy))
            if self.target is None:
                continue
            recent.append(runnable_now())
            since_change += 1
            if since_change < self.window:
                continue
            mean = sum(recent) / len(recent)
            if mean < self.target - 0.5 and len(self.busy) < self.max_busy:
                self.busy += start_busy(1, self.max_seconds)
                since_change = 0
            elif mean > self.target + 0.5 and self.busy:
                stop_busy([self.busy.pop()])
                since_change = 0

    def __enter__(self) -> LoadSampler:
        self._thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self._stop.set()
        self._thread.join()


def run_tests(files: list[str], timeout_s: float) -> dict:
    """One pytest run of ``files``; its counts, failing test ids and wall time (s)."""
    t0 = time.monotonic()
    run = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "-rfE", *files],
                         cwd=REPO, capture_output=True, text=True, timeout=timeout_s)
    wall = time.monotonic() - t0
    tail = run.stdout.strip().splitlines()[-1] if run.stdout.strip() else ""
    counts = {k: int(n) for n, k in re.findall(r"(\d+) (passed|failed|skipped|error|errors)", tail)}
    failing = re.findall(r"^(?:FAILED|ERROR) (\S+)", run.stdout, re.M)
    return {"rc": run.returncode, "counts": counts, "failing": failing, "wall_s": wall, "summary": tail,
            "stdout": run.stdout}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("files", nargs="*", default=list(FILES), help=f"test files or folders (default: {' '.join(FILES)})")
    ap.add_argument("--load", type=float, default=2.5,
                    help="the load to hold during the runs, busy loops added or stopped as needed (default 2.5)")
    ap.add_argument("--busy", type=int, default=None,
                    help="exactly this many busy-loop processes beside the tests, instead of --load")
    ap.add_argument("--runs", type=int, default=2, help="how many times to run the files (default 2)")
    ap.add_argument("--max-seconds", type=float, default=1800, help="each busy loop ends by itself after this")
    ap.add_argument("--append", action="store_true", help="append the results as a section of bench/RESULTS.md")
    args = ap.parse_args(argv)

    rows = []
    failed_any = False
    target = None if args.busy is not None else args.load
    for k in range(1, args.runs + 1):
        # a fixed number of busy loops, or (aiming at a load) one per core not already busy, then adjusted
        first = args.busy if args.busy is not None else max(0, round(args.load - 1 - runnable_now()))
        busy = start_busy(first, args.max_seconds)
        try:
            time.sleep(3)  # let the load build before the tests start
            with LoadSampler(busy, target, max_seconds=args.max_seconds) as load:
                r = run_tests(args.files, timeout_s=args.max_seconds)
        finally:
            stop_busy(busy)
        samples = load.samples or [os.getloadavg()[0]]
        counts = load.busy_counts or [first]
        c = r["counts"]
        line = (f"run {k}: {c.get('passed', 0)} passed, {c.get('failed', 0)} failed, {c.get('skipped', 0)} skipped, "
                f"{c.get('error', 0) + c.get('errors', 0)} errors in {r['wall_s']:.0f} s; "
                f"load average max {max(samples):.1f}, mean {sum(samples) / len(samples):.1f}; "
                f"busy loops {min(counts)}-{max(counts)}")
        print(line, flush=True)
        for f in r["failing"]:
            print(f"  FAILED {f}", flush=True)
        if r["rc"] not in (0, 5):
            failed_any = True
            if not r["failing"]:
                print(r["stdout"][-3000:])
        report = REPO / "test-output" / f"load-run-{k}.txt"
        report.parent.mkdir(exist_ok=True)
        report.write_text(r["stdout"], encoding="utf-8")
        print(f"  pytest's output: {report.relative_to(REPO)}", flush=True)
        rows.append((k, c, r, max(samples), sum(samples) / len(samples), f"{min(counts)}-{max(counts)}"))

    if args.append:
        when = datetime.now(UTC).strftime("%Y-%m-%d %H:%M UTC")
        how = f"--busy {args.busy}" if args.busy is not None else ("" if args.load == 2.5 else f"--load {args.load:g}")
        cmd = " ".join(x for x in ("bench/load.py", how, f"--runs {args.runs}" if args.runs != 2 else "",
                                   "" if args.files == list(FILES) else " ".join(args.files)) if x)
        beside = (f"{args.busy} busy-loop processes" if args.busy is not None else
                  f"busy-loop processes added and stopped to hold the load near {args.load:g}")
        lines = ["", f"## Timing-sensitive tests under load (bench/load.py, {when})", "",
                 f"Command: `.venv/bin/python {cmd}` on 2 cores shared with other sessions: {beside} beside pytest "
                 f"on `{' '.join(args.files)}`. Load average: the kernel's 1-minute figure, sampled every second "
                 "of the run.", "",
                 "| run | passed | failed | skipped | wall | load average max / mean | busy loops | failing |",
                 "| --- | --- | --- | --- | --- | --- | --- | --- |"]
        for k, c, r, lmax, lmean, nbusy in rows:
            lines.append(f"| {k} | {c.get('passed', 0)} | {c.get('failed', 0)} | {c.get('skipped', 0)} | "
                         f"{r['wall_s']:.0f} s | {lmax:.1f} / {lmean:.1f} | {nbusy} | {', '.join(r['failing']) or '-'} |")
        with open(REPO / "bench" / "RESULTS.md", "a", encoding="utf-8") as f:
            f.write("\n".join(lines) + "\n")
    return 1 if failed_any else 0


if __name__ == "__main__":
    sys.exit(main())
