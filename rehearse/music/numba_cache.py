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
exclusive lock on a file in the temporary directory.  The lock is held only while they import (about 10 s
when the cache is empty, 0.1 s once it is written); a process that waited then loads the finished cache.
"""

from __future__ import annotations

import functools
import os
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from types import ModuleType

# librosa's modules with cached gufuncs (compiled or loaded at import: every one has explicit signatures)
GUFUNC_MODULES = ("librosa.core.audio", "librosa.core.pitch", "librosa.beat", "librosa.util.utils")


def lock_path() -> Path:
    """The lock file: one per user (a file another user created may not be ours to open)."""
    uid = os.getuid() if hasattr(os, "getuid") else 0
    return Path(tempfile.gettempdir()) / f"rehearse-numba-cache-{uid}.lock"


@contextmanager
def cache_lock(path: Path | None = None) -> Iterator[None]:
    """Hold the exclusive lock on ``path`` (default :func:`lock_path`) while the block runs.

    Where there is no ``fcntl`` (Windows) or the file cannot be opened, the block runs unlocked, as
    librosa would be imported without rehearse.
    """
    try:
        import fcntl
    except ImportError:
        yield
        return
    try:
        fd = os.open(path or lock_path(), os.O_RDWR | os.O_CREAT, 0o600)
    except OSError:
        yield
        return
    try:
        fcntl.flock(fd, fcntl.LOCK_EX)
        yield
    finally:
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
