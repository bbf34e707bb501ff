"""``-`` as a file name: read the file from stdin, or write it to stdout, for any command's file argument.

  rehearse bvh info - < take.bvh
  rehearse timeline song.mid --plot - > timeline.png
  rehearse show new --bpm 120 -o - | rehearse show check -

Code that only takes paths (OpenCV, matplotlib, the song loaders) gets a temporary
file holding stdin, named ``stdin`` plus the suffix the bytes say (``MThd`` -> .mid,
``RIFF....WAVE`` -> .wav, ...), and writes into a temporary file that is copied to
stdout when it is complete.  Errors name ``<stdin>``/``<stdout>``, not the temporary file.

Folders cannot be ``-``: a folder option's metavar is ``FOLDER`` (:data:`FOLDER`), and
:func:`check_paths` (run by `rehearse` before every command) turns ``-`` given for
one into a one-line error instead of a folder named ``-``.  Options and arguments that name a
file the command writes are marked with :func:`writes`; :func:`check_paths` refuses a folder,
a read-only place or a path under a file there before the command does any work.
"""

from __future__ import annotations

import argparse
import shutil
import sys
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from ..config import Config, config_from_text, load_config
from ..errors import RehearseError
from ..files import OutputError, output_file, output_folder, replacing, write_atomic

TYPE_CHECKING = False  # type checkers read it as True; importing typing would cost ~6 ms
if TYPE_CHECKING:
    from ..show.document import Show

STDIO = "-"
STDIN_NAME, STDOUT_NAME = "<stdin>", "<stdout>"
FOLDER = "FOLDER"  # the metavar of every option or argument that names a folder (never `-`)

# leading bytes -> the suffix the loaders choose a format by
_MAGIC: tuple[tuple[bytes, int, str], ...] = (
    (b"MThd", 0, ".mid"), (b"WAVE", 8, ".wav"), (b"fLaC", 0, ".flac"), (b"OggS", 0, ".ogg"), (b"ID3", 0, ".mp3"),
    (b"\xff\xfb", 0, ".mp3"), (b"\xff\xf3", 0, ".mp3"), (b"\x89PNG", 0, ".png"), (b"\xff\xd8\xff", 0, ".jpg"),
    (b"ftyp", 4, ".mp4"), (b"\x1aE\xdf\xa3", 0, ".mkv"), (b"RIFF", 0, ".avi"), (b"HIERARCHY", 0, ".bvh"),
    (b"%PDF", 0, ".pdf"),
)


class StreamError(RehearseError):
    """``-`` used where it cannot work (two arguments reading stdin, a format that cannot be guessed)."""


def is_stdio(path: object) -> bool:
    """Whether ``path`` is ``-`` (stdin for an input, stdout for an output)."""
    return path is not None and str(path) == STDIO


def only_one_stdin(**inputs: object) -> None:
    """Refuse two inputs both ``-`` (``inputs``: option name -> its value); stdin can be read once."""
    named = [name for name, value in inputs.items() if is_stdio(value)]
    if len(named) > 1:
        raise StreamError(f"{' and '.join(named)} both read stdin ('-'); only one of them can")


def only_one_stdout(**outputs: object) -> None:
    """Refuse two outputs to stdout at once (``outputs``: name -> True when it writes stdout)."""
    named = [name for name, on in outputs.items() if on]
    if len(named) > 1:
        raise StreamError(f"{' and '.join(named)} would both write stdout; send one of them to a file")


def suffix_of(data: bytes, default: str = "") -> str:
    """The file suffix the leading bytes of ``data`` say (".mid", ".wav", ...), else ``default``."""
    for magic, at, suffix in _MAGIC:
        if data[at:at + len(magic)] == magic:
            if suffix == ".avi" and data[8:12] != b"AVI ":
                continue
            return suffix
    return default


def read_stdin() -> bytes:
    """All of stdin, as bytes."""
    stream = getattr(sys.stdin, "buffer", None)
    data = stream.read() if stream is not None else sys.stdin.read().encode("utf-8")
    if not data:
        raise StreamError(f"{STDIN_NAME}: empty; pipe the file in, or name it instead of '-'")
    return data


def read_text_arg(path: str, what: str = "text") -> tuple[str, str]:
    """(UTF-8 text, the name to show in messages) of ``path``, or of stdin when ``path`` is ``-``."""
    if not is_stdio(path):
        try:
            return Path(path).read_text(encoding="utf-8"), path
        except OSError as exc:
            raise RehearseError(f"{path}: cannot read: {exc.strerror or exc}") from None
        except UnicodeDecodeError as exc:
            raise RehearseError(f"{path}: byte {exc.start}: not UTF-8 {what}") from None
    try:
        return read_stdin().decode("utf-8"), STDIN_NAME
    except UnicodeDecodeError as exc:
        raise StreamError(f"{STDIN_NAME}: byte {exc.start}: not UTF-8 {what}") from None


@contextmanager
def _renamed_errors(tmp: str, name: str) -> Iterator[None]:
    """Errors raised inside name ``name`` where they would name the temporary path ``tmp``."""
    try:
        yield
    except RehearseError as exc:
        exc.args = tuple(a.replace(tmp, name) if isinstance(a, str) else a for a in exc.args)
        for attr in ("path", "where", "filename"):  # error types that keep the file apart from the message
            value = getattr(exc, attr, None)
            if isinstance(value, str) and tmp in value:
                setattr(exc, attr, value.replace(tmp, name))
        raise


def writes(action: argparse.Action) -> argparse.Action:
    """Mark the option or argument ``action`` as naming a file the command writes (returns it).

    `rehearse` checks every marked path before the command runs (:func:`check_paths`).
    """
    setattr(action, _WRITES, True)
    return action


_WRITES = "rehearse_writes"


def check_paths(parser: argparse.ArgumentParser, args: argparse.Namespace) -> None:
    """Before a command runs, the paths ``parser`` parsed into ``args`` (its chosen sub-command's included):

    * ``-`` for a folder (metavar :data:`FOLDER`): a StreamError, not a folder named ``-``;
    * a folder that is a file, or lies under one: one line;
    * a file the command writes (:func:`writes`) that is a folder, lies under a file or in a
      read-only place: one line (:func:`rehearse.files.output_file`), before any work is done.

    Nothing is created here; the writers create missing folders.
    """
    for action, value in _named_paths(parser, args):
        name = max(action.option_strings, key=len, default=action.metavar or action.dest)
        try:
            if action.metavar == FOLDER:
                if is_stdio(value):
                    raise StreamError(f"{name} -: a folder cannot be stdin or stdout; name the folder")
                output_folder(value, create=False)
            elif getattr(action, _WRITES, False) and not is_stdio(value):
                output_file(value, create=False)
        except OutputError as exc:
            raise OutputError(f"{name}: {exc}", exc.errno) from None


def _named_paths(parser: argparse.ArgumentParser, args: argparse.Namespace) -> Iterator[tuple[argparse.Action, str]]:
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            chosen = getattr(args, action.dest, None) if action.dest != argparse.SUPPRESS else None
            for name, sub in action.choices.items():
                if chosen is None or name == chosen:
                    yield from _named_paths(sub, args)
            continue
        value = getattr(args, action.dest, None)
        for one in value if isinstance(value, list) else [value]:
            if isinstance(one, str) and one:
                yield action, one


@contextmanager
def readable(path: str, suffix: str | None = None, default: str = "") -> Iterator[str]:
    """A path for code that reads files by name: ``path`` itself, or for ``-`` a temporary copy of stdin.

    ``suffix`` names the format of what comes on stdin (".bvh"); None guesses it from the
    bytes (:func:`suffix_of`), ``default`` when they say nothing (a text format: ".toml").
    Errors naming the copy are raised naming ``<stdin>``.
    """
    if not is_stdio(path):
        yield path
        return
    data = read_stdin()
    suffix = suffix or suffix_of(data, default)
    if not suffix:
        raise StreamError(f"{STDIN_NAME}: cannot tell what kind of file this is; name the file instead of '-'")
    with tempfile.TemporaryDirectory(prefix="rehearse-stdin-") as tmp:
        copy = str(Path(tmp) / f"stdin{suffix}")
        Path(copy).write_bytes(data)
        with _renamed_errors(copy, STDIN_NAME):
            yield copy


def write_bytes(path: str, data: bytes, keep_backup: bool = False) -> None:
    """``data`` to stdout (for ``-``) or atomically into the file ``path`` (the old one kept as .bak if asked)."""
    if is_stdio(path):
        stream = getattr(sys.stdout, "buffer", None)
        if stream is None:  # a text-only stdout (a caller's StringIO): text is all it can take
            sys.stdout.write(data.decode("utf-8", errors="replace"))
        else:
            sys.stdout.flush()
            stream.write(data)
            stream.flush()
        return
    write_atomic(path, data, keep_backup=keep_backup)


@contextmanager
def writable(path: str, suffix: str) -> Iterator[str]:
    """A path for code that writes files by name: ``path`` itself, or for ``-`` a temporary file that goes
    to stdout once the ``with`` ends without an error.  ``suffix`` (".png") tells the writer the format.

    A named file is written beside itself and renamed into place at the end (:func:`rehearse.files.replacing`):
    its folder is created, a folder at ``path`` is refused, and an error leaves nothing behind.
    """
    if not is_stdio(path):
        with replacing(path, suffix) as named:
            yield str(named)
        return
    tmp = tempfile.mkdtemp(prefix="rehearse-stdout-")
    try:
        out = str(Path(tmp) / f"stdout{suffix}")
        with _renamed_errors(out, STDOUT_NAME):
            yield out
        write_bytes(STDIO, Path(out).read_bytes())
    finally:
        shutil.rmtree(tmp, ignore_errors=True)



def load_config_arg(path: str | None) -> Config:
    """:func:`rehearse.config.load_config` of a --config option, where ``-`` reads the TOML from stdin."""
    if path is None or not is_stdio(path):
        return load_config(path)
    text, name = read_text_arg(path, "TOML")
    return config_from_text(text, name)


def load_show_arg(path: str) -> Show:
    """The show named by a command's argument: a file, or ``-`` for a show document on stdin."""
    # lazy: `rehearse --help` imports this module (cli checks paths with it) and must not load NumPy, which
    # the show model brings (0.2 s CPU)
    from ..show.document import MAX_SHOW_BYTES, load_show, loads_show

    if not is_stdio(path):
        return load_show(path)
    data = read_stdin()
    if len(data) > MAX_SHOW_BYTES:
        raise StreamError(f"{STDIN_NAME}: larger than {MAX_SHOW_BYTES} bytes; not a show document")
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise StreamError(f"{STDIN_NAME}: byte {exc.start}: not UTF-8 text") from None
    return loads_show(text, STDIN_NAME)
