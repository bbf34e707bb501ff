"""Files on disk: bounded reads of text a person wrote, and atomic replacement of what we write."""

from __future__ import annotations

import errno
import os
import shutil
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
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


class OutputError(RehearseError, OSError):
    """A file or folder that cannot be written; the message names it and says why in plain words.

    Also an :class:`OSError` (with its ``errno``), so code that handles operating-system errors still does.
    """

    def __init__(self, message: str, errno_: int | None = None) -> None:
        super().__init__(message)
        self.errno = errno_


# what a stage manager should read instead of the C library's wording
_REASONS = {
    errno.ENOSPC: "disk full",
    errno.EDQUOT: "disk quota exceeded",
    errno.EFBIG: "file too large for this disk or limit",
    errno.EROFS: "read-only file system",
    errno.EACCES: "permission denied",
    errno.EPERM: "permission denied",
    errno.EISDIR: "is a folder, not a file",
    errno.ENOTDIR: "a part of the path is a file, not a folder",
    errno.ENOENT: "no such file or folder",
    errno.EEXIST: "already exists",
    errno.EADDRINUSE: "address busy: another program is listening there",
    errno.EADDRNOTAVAIL: "not an address of this machine",
}


def os_error_line(exc: OSError) -> str:
    """One line for an operating-system error: ``PATH: disk full`` rather than ``[Errno 28] ...: 'PATH'``."""
    if exc.errno is None or exc.strerror is None:  # our own errors (OutputError, BindError): already plain
        return str(exc)
    where = exc.filename
    if exc.filename2 is not None and exc.errno in (errno.EISDIR, errno.EEXIST):
        where = exc.filename2  # a rename onto a folder: the folder is what the user named
    return _reason(exc) if where is None else f"{where}: {_reason(exc)}"


def listen_error_line(exc: OSError) -> str:
    """Why an address could not be listened on, in plain words ("port busy: another program is listening
    there"), for a message that names the address itself."""
    # rehearse.drivers.BindError carries those words as ``why``: read by attribute, since the core reads files
    # through this module and imports no driver
    why = getattr(exc, "why", None)
    return why if isinstance(why, str) else os_error_line(exc)


def _reason(exc: OSError) -> str:
    return _REASONS.get(exc.errno or 0) or (exc.strerror or str(exc)).lower()


def output_file(path: str | os.PathLike, create: bool = True) -> Path:
    """Ready ``path`` to be written as a file: a folder at ``path`` refused, a file where a folder of its
    path should be refused, a read-only place refused; missing folders created (unless not ``create``).

    `rehearse` runs this with ``create=False`` on every file a command writes before the
    command starts work (a bad output path is one line before anything is computed), and
    the writers run it again: the rule is the same everywhere, missing folders are created.
    """
    p = Path(path)
    if p.is_dir():
        raise OutputError(f"{p}: is a folder; name a file to write", errno.EISDIR)
    if create:
        _make_folder(p.parent)
    else:
        _check_folder(p.parent)
    return p


def output_folder(path: str | os.PathLike, create: bool = True) -> Path:
    """Ready ``path`` to be written into as a folder: created with its parents (unless not ``create``),
    a file at ``path`` or on its way refused.

    Without ``create`` only the files in the way are refused, not a read-only place: a folder
    argument may be one the command only reads (`library list` of a read-only library).
    """
    p = Path(path)
    if create:
        _make_folder(p)
    else:
        _check_folder(p, need_write=False)
    return p


def _check_folder(folder: Path, need_write: bool = True) -> None:
    """Refuse what would stop ``folder`` being created or written into, without creating anything."""
    part = next((q for q in (folder, *folder.parents) if q.exists()), None)
    if part is None:
        return
    if not part.is_dir():
        if part == folder:
            raise OutputError(f"{folder}: is a file; name a folder (or remove the file)", errno.EEXIST)
        raise OutputError(f"{part}: is a file, not a folder; cannot create {folder}", errno.ENOTDIR)
    if need_write and not os.access(part, os.W_OK | os.X_OK):
        reason = "read-only file system" if _read_only(part) else "permission denied"
        raise OutputError(f"{part}: cannot write there: {reason}", errno.EACCES)


def _read_only(folder: Path) -> bool:
    try:
        return bool(os.statvfs(folder).f_flag & os.ST_RDONLY)
    except OSError:
        return False


def _make_folder(folder: Path) -> None:
    _check_folder(folder)
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise OutputError(f"{folder}: cannot create the folder: {_reason(exc)}", exc.errno) from None


def write_failed(path: Path, exc: OSError, existed: bool) -> OutputError:
    """The one-line error for ``exc`` met while writing ``path`` (``existed``: whether an old file is kept)."""
    kept = "the previous file is unchanged" if existed else "nothing was written"
    return OutputError(f"{path}: cannot write: {_reason(exc)}; {kept}", exc.errno)


@contextmanager
def replacing(path: str | os.PathLike, suffix: str = "", keep_backup: bool = False) -> Iterator[Path]:
    """A temporary file beside ``path`` (ending in ``suffix``, for writers that go by the name: ".png",
    ".mp4") that replaces ``path`` when the ``with`` ends without an error, so a crash leaves either the
    old or the new file; on an error nothing is left.  With ``keep_backup`` the previous file is kept as
    ``<name>.bak``.  The new file gets the old one's mode (else the umask's), and is fsynced with its folder.

    A file that cannot be written (disk full, read-only, a folder in the way) raises
    :class:`OutputError` naming ``path``; the old file, if any, is unchanged.
    """
    path = output_file(path)
    existed = path.exists()
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=f".tmp{suffix}", dir=path.parent)
    except OSError as exc:
        raise write_failed(path, exc, existed) from None
    os.close(fd)
    try:
        yield Path(tmp)
        _put_in_place(Path(tmp), path, keep_backup)
    except OSError as exc:
        if os.path.exists(tmp):
            os.unlink(tmp)
        if isinstance(exc, OutputError):  # the writer's own line, naming the file the user gave
            raise OutputError(str(exc).replace(tmp, str(path)), exc.errno) from None
        raise write_failed(path, exc, existed) from None
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def _put_in_place(tmp: Path, path: Path, keep_backup: bool) -> None:
    # mkstemp creates 0600; a show is shared with the team, so keep the old mode or the umask's.
    if path.exists():
        mode = path.stat().st_mode & 0o7777
    else:
        umask = os.umask(0)
        os.umask(umask)
        mode = 0o666 & ~umask
    fd = os.open(tmp, os.O_RDONLY)
    try:
        os.fchmod(fd, mode)
        os.fsync(fd)
    finally:
        os.close(fd)
    if keep_backup and path.exists():
        bak = path.with_name(path.name + ".bak")
        # A hard link makes the backup without a moment in which `path` is missing.
        tmp_bak = bak.with_name(bak.name + ".tmp")
        try:
            if tmp_bak.exists():
                tmp_bak.unlink()
            os.link(path, tmp_bak)
        except OSError:
            shutil.copy2(path, tmp_bak)
        os.replace(tmp_bak, bak)
    os.replace(tmp, path)
    try:
        dfd = os.open(path.parent, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(dfd)
    finally:
        os.close(dfd)


@contextmanager
def staging(folder: str | os.PathLike) -> Iterator[Path]:
    """A temporary folder inside ``folder`` for a set of files that belong together (a BVH per dancer and
    their report, a storyboard's pages): moved into ``folder`` when the ``with`` ends without an error,
    removed with everything in it otherwise, so a full disk or a crash never leaves half a set beside an
    older run's other half.  An OS error becomes :class:`OutputError` naming the file or ``folder``.
    """
    folder = output_folder(folder)
    try:
        tmp = Path(tempfile.mkdtemp(prefix=f".{folder.name or 'out'}.", suffix=".tmp", dir=folder))
    except OSError as exc:
        raise write_failed(folder, exc, False) from None
    try:
        yield tmp
        for entry in sorted(tmp.iterdir()):
            os.replace(entry, folder / entry.name)
    except OutputError as exc:
        shutil.rmtree(tmp, ignore_errors=True)
        raise OutputError(str(exc).replace(str(tmp), str(folder)), exc.errno) from None
    except OSError as exc:
        shutil.rmtree(tmp, ignore_errors=True)
        target = Path(str(exc.filename).replace(str(tmp), str(folder))) if exc.filename else folder
        raise write_failed(target, exc, False) from None
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    shutil.rmtree(tmp, ignore_errors=True)


def write_atomic(path: str | os.PathLike, data: bytes, keep_backup: bool = False) -> None:
    """Replace ``path`` with ``data`` whole or not at all (:func:`replacing`; ``keep_backup``: the old
    file kept as ``<name>.bak``).  Raises :class:`OutputError` naming ``path`` when it cannot be written."""
    with replacing(path, keep_backup=keep_backup) as tmp:
        with open(tmp, "wb") as f:
            f.write(data)
