"""rehearse/commands/streams.py: `-` as stdin or stdout for code that reads and writes files by name."""

from __future__ import annotations

import io
import sys
from pathlib import Path

import pytest

from rehearse.commands import streams
from rehearse.motion.bvh import BVHError, read_bvh
from tests.conftest import BUNDLED


class _Stdin:
    """What sys.stdin is when bytes are piped in: a text stream over a binary buffer."""

    def __init__(self, data: bytes) -> None:
        self.buffer = io.BytesIO(data)


def test_the_bytes_say_which_kind_of_file_came():
    assert streams.suffix_of((BUNDLED / "midi" / "gmd_drummer1_funk-groove1_138_beat_4-4.mid").read_bytes()) == ".mid"
    assert streams.suffix_of((BUNDLED / "bvh" / "cmu_12_01_walk.bvh").read_bytes()) == ".bvh"
    assert streams.suffix_of(b"RIFF\x00\x00\x00\x00WAVEfmt ") == ".wav"
    assert streams.suffix_of(b"RIFF\x00\x00\x00\x00AVI LIST") == ".avi"
    assert streams.suffix_of(b"\x89PNG\r\n\x1a\n") == ".png"
    assert streams.suffix_of(b"offset_s = 0.5\n", ".toml") == ".toml"
    assert streams.suffix_of(b"offset_s = 0.5\n") == ""


def test_stdin_becomes_a_named_copy_and_errors_name_stdin(monkeypatch):
    text = (BUNDLED / "bvh" / "bvh_anim_test_simple.bvh").read_bytes()
    monkeypatch.setattr(sys, "stdin", _Stdin(text))
    with streams.readable("-") as path:
        assert path.endswith("stdin.bvh") and Path(path).read_bytes() == text
        copy = path
    assert not Path(copy).exists()  # the copy is gone with the with
    monkeypatch.setattr(sys, "stdin", _Stdin(b"HIERARCHY\nROOT x {"))
    with pytest.raises(BVHError) as bad:
        with streams.readable("-") as path:
            read_bvh(path)
    assert "<stdin>" in str(bad.value) and "stdin.bvh" not in str(bad.value)
    with streams.readable("take.bvh") as path:
        assert path == "take.bvh"  # a file name is passed as it is


def test_stdin_that_cannot_be_told_apart_or_is_empty_is_refused(monkeypatch):
    monkeypatch.setattr(sys, "stdin", _Stdin(b"some words"))
    with pytest.raises(streams.StreamError, match="cannot tell"):
        with streams.readable("-"):
            pass
    monkeypatch.setattr(sys, "stdin", _Stdin(b""))
    with pytest.raises(streams.StreamError, match="empty"):
        with streams.readable("-", ".csv"):
            pass


def test_writable_copies_to_stdout_only_when_the_writer_succeeded(capsysbinary, tmp_path):
    with streams.writable("-", ".txt") as path:
        Path(path).write_bytes(b"complete\n")
    assert capsysbinary.readouterr().out == b"complete\n"
    with pytest.raises(RuntimeError):
        with streams.writable("-", ".txt") as path:
            Path(path).write_bytes(b"half")
            raise RuntimeError("the writer failed")
    assert capsysbinary.readouterr().out == b""  # nothing half-written reaches the pipe
    streams.write_bytes(str(tmp_path / "f.bin"), b"\x00\x01")
    assert (tmp_path / "f.bin").read_bytes() == b"\x00\x01"


def test_one_stdin_and_one_stdout_per_command():
    assert streams.is_stdio("-") and not streams.is_stdio(None) and not streams.is_stdio("-x")
    streams.only_one_stdin(SONG="-", MIDI="song.mid")
    with pytest.raises(streams.StreamError, match="SONG and MIDI both read stdin"):
        streams.only_one_stdin(SONG="-", MIDI="-")
    streams.only_one_stdout(**{"-o -": True, "--json": False})
    with pytest.raises(streams.StreamError, match="both write stdout"):
        streams.only_one_stdout(**{"-o -": True, "--json": True})
