"""Real protocol peers for tests: socat pty pairs, olad, jackd.

Each helper starts its program with a timeout, waits until it is ready and
stops it by its own PID on exit.  Callers check for the program first with
``require_program`` (skip outside CI, fail in CI).
"""

from __future__ import annotations

import contextlib
import fcntl
import json
import os
import pwd
import shutil
import signal
import socket
import subprocess
import tempfile
import time
import urllib.request
from pathlib import Path

# "usbserial" is the plugin that drives Enttec USB Pro widgets
OLA_PLUGINS = (
    "artnet dummy e131 espnet ftdidmx gpio karate kinet milinst nanoleaf opendmx openpixelcontrol osc "
    "pathport renard sandnet shownet spi stageprofi uartdmx usbdmx dmx4linux usbserial"
).split()


def wait_for(cond, timeout_s: float, what: str, step_s: float = 0.02):
    """Poll ``cond`` until it is true and return its value.  ``timeout_s`` is a margin, not an expectation:
    startups are given 30 s, since a machine at load 3 starts processes many times slower than an idle one."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        v = cond()
        if v:
            return v
        time.sleep(step_s)
    raise TimeoutError(f"timed out after {timeout_s} s waiting for {what}")


def stop(proc: subprocess.Popen, timeout_s: float = 3.0) -> None:
    """Stop one process we started: SIGTERM, then SIGKILL after a timeout."""
    if proc.poll() is None:
        proc.send_signal(signal.SIGTERM)
        try:
            proc.wait(timeout_s)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(timeout_s)


@contextlib.contextmanager
def public_dir(prefix: str = "rehearse-"):
    """A temporary folder other users (olad) can reach: pytest's tmp_path is private to root."""
    import tempfile

    d = Path(tempfile.mkdtemp(prefix=prefix))
    os.chmod(d, 0o777)
    try:
        yield d
    finally:
        shutil.rmtree(d, ignore_errors=True)


def free_port(kind: int = socket.SOCK_DGRAM) -> int:
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class PtyPair:
    """``socat pty,raw,echo=0,link=A pty,raw,echo=0,link=B``; ``drop()``/``restore()`` simulate unplugging."""

    def __init__(self, folder: Path, a: str = "host", b: str = "widget", mode: int | None = None) -> None:
        self.a, self.b = str(folder / a), str(folder / b)
        self.mode = mode
        self.proc: subprocess.Popen | None = None

    def start(self) -> PtyPair:
        socat = shutil.which("socat")
        assert socat
        self.proc = subprocess.Popen(
            [socat, f"pty,raw,echo=0,link={self.a}", f"pty,raw,echo=0,link={self.b}"],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
        wait_for(lambda: os.path.exists(self.a) and os.path.exists(self.b), 30, "socat's pty links")
        if self.mode is not None:
            for p in (self.a, self.b):
                os.chmod(os.path.realpath(p), self.mode)
        return self

    def drop(self) -> None:
        """The device vanishes: socat exits and its links go."""
        if self.proc is not None:
            stop(self.proc)
            self.proc = None
        for p in (self.a, self.b):
            with contextlib.suppress(FileNotFoundError):
                os.unlink(p)

    restore = start

    def __enter__(self) -> PtyPair:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.drop()


class Olad:
    """olad as the unprivileged 'olad' user, with only the plugins asked for, on private ports."""

    def __init__(self, folder: Path, plugins: dict[str, dict[str, str]], netns: str | None = None) -> None:
        self.conf = folder / "ola-conf"
        self.plugins = plugins
        self.netns = netns
        self.http_port = free_port(socket.SOCK_STREAM)
        self.rpc_port = free_port(socket.SOCK_STREAM)
        self.proc: subprocess.Popen | None = None
        self.log = folder / "olad.log"

    def start(self) -> Olad:
        if "artnet" in self.plugins and not self.netns:
            # Art-Net's port 6454 is one per host: a second olad (another test file on the other worker) or a
            # rehearse node bound there first would take this one's ArtDmx, so they take turns
            self._lock = open(Path(tempfile.gettempdir()) / "rehearse-tests-artnet-6454.lock", "w")  # noqa: SIM115
            fcntl.flock(self._lock, fcntl.LOCK_EX)
        self.conf.mkdir(parents=True, exist_ok=True)
        for name in OLA_PLUGINS:
            opts = self.plugins.get(name)
            lines = ["enabled = false"] if opts is None else ["enabled = true", *(f"{k} = {v}" for k, v in opts.items())]
            (self.conf / f"ola-{name}.conf").write_text("\n".join(lines) + "\n")
        cmd = [
            shutil.which("olad") or "olad",
            "-c", str(self.conf), "--no-register-with-dns-sd", "-i", "127.0.0.1",
            "-p", str(self.http_port), "-r", str(self.rpc_port), "-l", "3",
        ]  # fmt: skip
        kwargs: dict = {}
        if os.geteuid() == 0:
            # olad refuses to run as root (exit 69): drop to its own user in the child, before exec
            pw = pwd.getpwnam("olad")
            os.chown(self.conf, pw.pw_uid, pw.pw_gid)
            for f in self.conf.iterdir():
                os.chown(f, pw.pw_uid, pw.pw_gid)
            kwargs = {"user": pw.pw_uid, "group": pw.pw_gid, "extra_groups": []}
        if self.netns:
            cmd = ["ip", "netns", "exec", self.netns, *cmd]
            # `ip netns exec` must run as root; it then execs olad, which we drop with setpriv
            if kwargs:
                pw = pwd.getpwnam("olad")
                cmd = cmd[:4] + ["setpriv", f"--reuid={pw.pw_uid}", f"--regid={pw.pw_gid}", "--clear-groups"] + cmd[4:]
                kwargs = {}
        self._logf = open(self.log, "wb")
        self.proc = subprocess.Popen(cmd, stdout=self._logf, stderr=subprocess.STDOUT, **kwargs)
        try:
            wait_for(self._up, 30, "olad's HTTP server", step_s=0.1)
        except TimeoutError:
            self.close()
            raise
        return self

    def http(self, path: str, data: dict | None = None) -> dict:
        body = None if data is None else "&".join(f"{k}={v}" for k, v in data.items()).encode()
        url = f"http://127.0.0.1:{self.http_port}{path}"
        if self.netns:
            cmd = ["ip", "netns", "exec", self.netns, "curl", "-s", "-m", "2", url]
            if body is not None:
                cmd[6:6] = ["-X", "POST", "-d", body.decode()]
            return json.loads(subprocess.run(cmd, capture_output=True, timeout=5, check=True).stdout or b"null")
        with urllib.request.urlopen(url, data=body, timeout=2) as r:
            return json.loads(r.read())

    def _up(self) -> bool:
        if self.proc is not None and self.proc.poll() is not None:
            raise RuntimeError(f"olad exited with {self.proc.returncode}: {self.log.read_text()[-500:]}")
        try:
            self.http("/json/server_stats")
            return True
        except Exception:  # noqa: BLE001 - not listening yet
            return False

    def ports(self) -> list[dict]:
        return self.http("/json/get_ports")

    def patch(self, universe: int, ports: list[str]) -> None:
        r = self.http("/new_universe", {"id": universe, "name": f"u{universe}", "add_ports": ",".join(ports)})
        assert r.get("ok"), r

    def get_dmx(self, universe: int) -> list[int]:
        return self.http(f"/get_dmx?u={universe}")["dmx"]

    def close(self) -> None:
        if self.proc is not None:
            stop(self.proc)
            self.proc = None
        if getattr(self, "_logf", None):
            self._logf.close()
        if getattr(self, "_lock", None):
            self._lock.close()  # releases the flock
            self._lock = None

    def __enter__(self) -> Olad:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.close()


class Jackd:
    """``jackd --no-realtime -d dummy`` under a private server name."""

    def __init__(self, folder: Path, period: int = 256, realtime: bool = False) -> None:
        self.period = period
        # SCHED_FIFO for jackd's cycle and its clients' (root only): steady periods on a busy machine.  The tests that
        # count MIDI bytes through jack_midi_dump ask for it as root: without it a client that misses a cycle of the
        # dummy backend loses that cycle's events (a loaded CI run lost one GO of three so)
        self.realtime = realtime
        # one fixed name: JACK keeps a small table of server names in shared memory, and a new
        # name per run fills it up ("Too many servers already active")
        self.name = "rehearse-test"
        self.env = dict(os.environ, JACK_NO_AUDIO_RESERVATION="1", JACK_DEFAULT_SERVER=self.name)
        self.proc: subprocess.Popen | None = None
        self.log = folder / "jackd.log"

    def start(self) -> Jackd:
        # one server name means one server at a time on this machine: a second test session (another
        # checkout, a helper) waits here instead of sharing, and then killing, the first one's server
        self._lock = open(Path(tempfile.gettempdir()) / f"{self.name}.lock", "w")  # noqa: SIM115 - held until close
        fcntl.flock(self._lock, fcntl.LOCK_EX)
        self._logf = open(self.log, "wb")
        self.proc = subprocess.Popen(
            ["jackd", "-n", self.name, *(["-R", "-P", "40"] if self.realtime else ["--no-realtime"]),
             "-d", "dummy", "-r", "48000", "-p", str(self.period)],
            env=self.env,
            stdout=self._logf,
            stderr=subprocess.STDOUT,
        )
        try:
            wait_for(self._up, 30, "jackd", step_s=0.1)
        except BaseException:
            self.close()
            raise
        return self

    def _up(self) -> bool:
        if self.proc is not None and self.proc.poll() is not None:
            raise RuntimeError(f"jackd exited: {self.log.read_text()[-500:]}")
        r = subprocess.run(["jack_lsp"], env=self.env, capture_output=True, timeout=5)
        return r.returncode == 0 and b"system" in r.stdout

    def lsp(self) -> list[str]:
        r = subprocess.run(["jack_lsp"], env=self.env, capture_output=True, timeout=5, text=True)
        return [ln.strip() for ln in r.stdout.splitlines() if ln.strip()]

    def close(self) -> None:
        if self.proc is not None:
            stop(self.proc)
            self.proc = None
        if getattr(self, "_logf", None):
            self._logf.close()
        if getattr(self, "_lock", None):
            self._lock.close()  # releases the flock
            self._lock = None

    def __enter__(self) -> Jackd:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.close()
