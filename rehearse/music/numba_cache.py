"""librosa, imported one process at a time while numba writes its compiled-code cache.

librosa compiles its gufuncs (``@numba.guvectorize(..., cache=True)`` in ``librosa.core.audio``,
``librosa.core.pitch``, ``librosa.beat`` and ``librosa.util.utils``) when those modules are imported, and
numba keeps the machine code in two files per function.  Two processes doing that at once on an empty
cache (a fresh install; ``make test``'s two pytest workers; a bench with two jobs) can give the two files
different ABI tags (numba issue 10128, fix pending in numba PR 10545).  From then on *every* process that
loads the pair calls a null pointer and dies with SIGSEGV, no traceback, until the cache files are deleted:
measured here 4 of 4 times with two processes started together on an empty cache (numba 0.68.1, librosa
0.11.0), 0 of 2 one after the other.

So everything in rehearse gets librosa through :func:`librosa`, which imports those four modules under an
exclusive lock on a file beside the cache (:func:`lock_path`).  The lock is held only while they import:
about 5 s on two idle cores with the cache written (numba loading the machine code; so two processes
starting at once load one after the other), 10-20 s when it is empty; a process that waited then loads
the finished cache.  tests/music/test_numba_cache.py checks that the module list matches the installed librosa
and that nothing in rehearse or bench imports librosa another way.
"""

from __future__ import annotations

import functools
import os
import tempfile
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from types import ModuleType

# librosa's modules with cached gufuncs (compiled or loaded at import: every one has explicit signatures)
GUFUNC_MODULES = ("librosa.core.audio", "librosa.core.pitch", "librosa.beat", "librosa.util.utils")


LOCK_NAME = "rehearse-numba-cache.lock"
LOCK_WAIT_S = 300.0  # a holder this long is stuck (stopped with Ctrl-Z, say): go on unlocked rather than hang
LOCK_POLL_S = 0.1


def _writable_dir(path: Path) -> bool:
    return path.is_dir() and os.access(path, os.W_OK)


def lock_path() -> Path:
    """The lock file, beside the cache it guards, so that every process writing that cache takes the same lock:
    in ``NUMBA_CACHE_DIR`` when that is set, else in librosa's ``__pycache__`` (where numba writes when it can),
    else numba's per-user cache folder, else the temporary directory (one file per user)."""
    env = os.environ.get("NUMBA_CACHE_DIR")
    if env:
        return Path(env) / LOCK_NAME
    import importlib.util

    spec = importlib.util.find_spec("librosa")  # finds the package without importing it
    if spec is not None and spec.origin:
        pycache = Path(spec.origin).parent / "__pycache__"
        if _writable_dir(pycache) or (not pycache.exists() and _writable_dir(pycache.parent)):
            return pycache / LOCK_NAME
    user_cache = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "numba"
    if _writable_dir(user_cache.parent):
        return user_cache / LOCK_NAME
    uid = os.getuid() if hasattr(os, "getuid") else 0
    return Path(tempfile.gettempdir()) / f"rehearse-numba-cache-{uid}.lock"


def _locked(fd: int, fcntl: ModuleType | None, wait_s: float) -> bool:
    """Take the exclusive lock on ``fd``, polling up to ``wait_s``; False when it could not be had."""
    if fcntl is None:
        return False
    deadline = time.monotonic() + wait_s
    while True:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            return True
        except BlockingIOError:
            if time.monotonic() >= deadline:
                return False
            time.sleep(LOCK_POLL_S)
        except OSError:  # a file system without locks (ENOLCK, EOPNOTSUPP): as if there were no fcntl
            return False


@contextmanager
def cache_lock(path: Path | None = None, wait_s: float = LOCK_WAIT_S) -> Iterator[bool]:
    """Hold the exclusive lock on ``path`` (default :func:`lock_path`) while the block runs; yields whether it
    is held.

    Where there is no ``fcntl`` (Windows), the file cannot be opened or locked, or another process has held
    it for ``wait_s``, the block runs unlocked, as librosa would be imported without rehearse.
    """
    fcntl: ModuleType | None
    try:
        import fcntl
    except ImportError:
        fcntl = None
    fd = None
    if fcntl is not None:
        target = path or lock_path()
        try:
            target.parent.mkdir(parents=True, exist_ok=True)
            fd = os.open(target, os.O_RDONLY | os.O_CREAT, 0o644)  # flock needs no write access: a shared venv's
        except OSError:
            fd = None
    try:
        yield fd is not None and _locked(fd, fcntl, wait_s)
    finally:
        if fd is not None:
            os.close(fd)  # closing releases the lock


@functools.cache
def librosa() -> ModuleType:
    """The ``librosa`` module, its cached gufuncs compiled or loaded under :func:`cache_lock`."""
    import importlib

    with cache_lock():
        for name in GUFUNC_MODULES:
            importlib.import_module(name)
        import librosa as module
    return module
