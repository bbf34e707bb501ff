"""librosa's numba cache survives two processes that start on an empty cache at once (numba issue 10128).

Without the lock in rehearse.music.numba_cache, two processes compiling librosa's gufuncs together left a
cache that made every later process die with SIGSEGV (4 of 4 runs); the test gives numba an empty cache of
its own (NUMBA_CACHE_DIR), starts two analyses together, and then a third that loads what they wrote.
"""

from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

from rehearse.music import numba_cache

# every cached gufunc module of numba_cache.GUFUNC_MODULES called once: a pair of cache files with
# different ABI tags is a null function pointer, found only when the function is called
EXERCISE = """
import sys, time
from pathlib import Path
go = Path(sys.argv[1])
while not go.exists():
    time.sleep(0.005)
import numpy as np
from rehearse.music.numba_cache import librosa
lr = librosa()
y = np.random.default_rng(0).normal(size=22050 * 3).astype(np.float32)
lr.estimate_tuning(y=y, sr=22050)
lr.zero_crossings(y)
lr.beat.beat_track(y=y, sr=22050)
lr.util.localmax(y)
print("ok")
"""


def _start(go: Path, env: dict[str, str]) -> subprocess.Popen[str]:
    return subprocess.Popen([sys.executable, "-c", EXERCISE, str(go)], env=env, text=True,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT)


def test_two_processes_on_an_empty_cache_leave_a_cache_that_loads(tmp_path: Path) -> None:
    cache = tmp_path / "numba"
    cache.mkdir()
    env = {**os.environ, "NUMBA_CACHE_DIR": str(cache)}
    go = tmp_path / "go"
    first = [_start(go, env), _start(go, env)]
    time.sleep(1.0)  # both are waiting for the go file (not a race margin: they poll until it exists)
    go.touch()
    for p in first:
        out, _ = p.communicate(timeout=600)
        assert p.returncode == 0 and out.strip().endswith("ok"), f"rc {p.returncode}: {out[-2000:]}"
    assert any(cache.rglob("*.nbc")), "numba wrote no cache: the test checked nothing"
    third = _start(go, env)
    out, _ = third.communicate(timeout=600)
    assert third.returncode == 0 and out.strip().endswith("ok"), \
        f"a process loading the cache the two left got rc {third.returncode} (-11: SIGSEGV): {out[-2000:]}"


def test_the_lock_is_exclusive_between_processes(tmp_path: Path) -> None:
    lock = tmp_path / "lock"
    holder = subprocess.Popen(
        [sys.executable, "-c", "import sys, time\nfrom pathlib import Path\n"
         "from rehearse.music.numba_cache import cache_lock\n"
         "with cache_lock(Path(sys.argv[1])) as held:\n    print('held' if held else 'not held', flush=True)\n"
         "    sys.stdin.readline()\n",
         str(lock)], stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    assert holder.stdout is not None and holder.stdin is not None
    assert holder.stdout.readline().strip() == "held"
    import fcntl

    fd = os.open(lock, os.O_RDWR)
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            got_it = True
        except BlockingIOError:
            got_it = False
        assert not got_it, "another process took the lock while the holder had it"
        holder.stdin.write("\n")
        holder.stdin.flush()
        assert holder.wait(timeout=60) == 0
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)  # released with the holder's exit: no error
    finally:
        os.close(fd)


def test_a_lock_held_too_long_is_given_up_and_the_import_goes_ahead(tmp_path: Path) -> None:
    """A holder that never lets go (stopped with Ctrl-Z, say) costs a waiting process ``wait_s``, not forever."""
    import fcntl

    lock = tmp_path / "lock"
    fd = os.open(lock, os.O_RDONLY | os.O_CREAT, 0o644)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX)
        t0 = time.monotonic()
        with numba_cache.cache_lock(lock, wait_s=0.3) as held:
            waited = time.monotonic() - t0
        assert not held and waited >= 0.3
    finally:
        os.close(fd)
    with numba_cache.cache_lock(lock, wait_s=0.3) as held:
        assert held


def test_the_lock_sits_beside_the_cache_numba_writes(tmp_path: Path, monkeypatch) -> None:
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path))
    assert numba_cache.lock_path() == tmp_path / numba_cache.LOCK_NAME
    monkeypatch.delenv("NUMBA_CACHE_DIR")
    import importlib.util

    origin = importlib.util.find_spec("librosa").origin
    assert origin is not None
    if os.access(Path(origin).parent, os.W_OK):  # numba writes into the package's __pycache__ when it can
        assert numba_cache.lock_path() == Path(origin).parent / "__pycache__" / numba_cache.LOCK_NAME


def test_the_module_list_is_every_librosa_module_with_cached_gufuncs() -> None:
    """GUFUNC_MODULES against the installed librosa's sources: a new release that adds one fails here."""
    import importlib.util
    import re

    origin = importlib.util.find_spec("librosa").origin
    assert origin is not None
    root = Path(origin).parent
    found = set()
    for f in root.rglob("*.py"):
        text = f.read_text(encoding="utf-8")
        for m in re.finditer(r"guvectorize\(", text):
            call = text[m.end():m.end() + 600]
            if re.search(r"cache\s*=\s*True", call.split("\ndef ", 1)[0]):
                found.add(".".join(("librosa",) + f.relative_to(root).with_suffix("").parts))
    assert found, "no cached gufunc found: the scan is broken"
    assert found == set(numba_cache.GUFUNC_MODULES)


def test_nothing_in_rehearse_or_bench_imports_librosa_past_the_lock() -> None:
    import re

    repo = Path(__file__).resolve().parents[2]
    bare = re.compile(r"^\s*(import librosa\b|from librosa\b)", re.M)
    offenders = [str(f.relative_to(repo)) for d in ("rehearse", "bench", "tests") for f in (repo / d).rglob("*.py")
                 if f.name != "numba_cache.py" and bare.search(f.read_text(encoding="utf-8"))]
    assert offenders == [], f"import librosa through rehearse.music.numba_cache.librosa(): {offenders}"


def test_librosa_is_the_module_with_its_gufunc_modules_imported() -> None:
    """In a fresh process (this one may have imported them already through another test file's analysis):
    none of the gufunc modules before librosa(), all of them after."""
    probe = ("import sys\nfrom rehearse.music import numba_cache as nc\n"
             "before = [m for m in nc.GUFUNC_MODULES if m in sys.modules]\n"
             "lr = nc.librosa()\n"
             "print(lr.__name__, before, [m for m in nc.GUFUNC_MODULES if m not in sys.modules])\n")
    out = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, timeout=600, check=True)
    assert out.stdout.split() == ["librosa", "[]", "[]"], out.stdout + out.stderr
