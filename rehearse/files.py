"""Files on disk: bounded reads of text a person wrote, and atomic replacement of what we write."""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

from .errors import RehearseError


def read_text(path: str | os.PathLike, max_bytes: int, error: type[RehearseError], what: str) -> str:
    """UTF-8 text of ``path``, or ``error`` naming the file: unreadable, larger than ``max_bytes``, not UTF-8.

    ``what`` names the kind of file in the too-large message ("a show document").
    """
    p = Path(path)
    try:
        if p.stat().st_size > max_bytes:
            raise error(f"{p}: larger than {max_bytes} bytes; not {what}")
        return p.read_bytes().decode("utf-8")
    except OSError as exc:
        raise error(f"{p}: cannot read: {exc.strerror or exc}") from None
    except UnicodeDecodeError as exc:
        raise error(f"{p}: byte {exc.start}: not UTF-8 text") from None


def write_atomic(path: str | os.PathLike, data: bytes, keep_backup: bool = False) -> None:
    """Replace ``path`` with ``data`` so that a crash leaves either the old or the new file.

    With ``keep_backup`` the previous file is kept as ``<name>.bak``.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as f:
            # mkstemp creates 0600; a show is shared with the team, so keep the old mode or the umask's.
            if path.exists():
                mode = path.stat().st_mode & 0o7777
            else:
                umask = os.umask(0)
                os.umask(umask)
                mode = 0o666 & ~umask
            os.fchmod(f.fileno(), mode)
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        if keep_backup and path.exists():
            bak = path.with_name(path.name + ".bak")
            # A hard link makes the backup without a moment in which `path` is missing.
            tmp_bak = bak.with_name(bak.name + ".tmp")
            try:
                if tmp_bak.exists():
                    tmp_bak.unlink()
                os.link(path, tmp_bak)
            except OSError:
                import shutil

                shutil.copy2(path, tmp_bak)
            os.replace(tmp_bak, bak)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    try:
        dfd = os.open(path.parent, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(dfd)
    finally:
        os.close(dfd)
