"""The library folder is not trusted: catalogue paths stay inside clips/, clip files are replaced, never written
through."""

from __future__ import annotations

import sqlite3
from pathlib import Path

import pytest

from rehearse.library import LibraryError, StepLibrary
from rehearse.library.folder import UnsafePathError, clip_path, readable_clip
from rehearse.music.timeline import TempoMap

BUNDLED = Path(__file__).resolve().parents[2] / "rehearse" / "data" / "bvh"
LEAD = BUNDLED / "cmu_60_10_salsa_lead_scaled.bvh"
TM = TempoMap.constant(120, meter=(4, 4), measures=12)


def _set_file(root: Path, clip_id: str, value: str) -> None:
    """Edit the catalogue as anyone with write access to the folder could."""
    conn = sqlite3.connect(root / "catalogue.sqlite")
    with conn:
        conn.execute("UPDATE clips SET file = ? WHERE id = ?", (value, clip_id))
    conn.close()


@pytest.fixture
def library(tmp_path):
    root = tmp_path / "lib"
    with StepLibrary.create(root) as lib:
        clips = lib.import_take(LEAD, TM, 0.5)
    return root, clips


@pytest.mark.parametrize("planted", ["absolute", "dotdot", "catalogue"])
def test_remove_never_deletes_a_file_the_catalogue_points_outside(library, tmp_path, planted):
    root, clips = library
    victim = tmp_path / "precious.txt"
    victim.write_text("keep me")
    value = {"absolute": str(victim), "dotdot": "clips/../../precious.txt", "catalogue": "catalogue.sqlite"}[planted]
    _set_file(root, clips[0].id, value)
    with StepLibrary.open(root) as lib:
        lib.remove(clips[0].id)  # the entry goes, the file it names stays
        assert clips[0].id not in [c.id for c in lib.clips()]
    assert victim.read_text() == "keep me"
    assert (root / "catalogue.sqlite").stat().st_size > 0


def test_a_clip_outside_is_never_read(library, tmp_path):
    root, clips = library
    _set_file(root, clips[0].id, str(LEAD))
    with StepLibrary.open(root) as lib, pytest.raises(LibraryError, match="outside the library's clips"):
        lib.motion(clips[0].id)


def test_a_symlinked_clip_file_is_not_read_through(library, tmp_path):
    root, clips = library
    path = root / clips[1].file
    path.unlink()
    path.symlink_to(LEAD)  # a symlink planted in clips/ to a file elsewhere
    with StepLibrary.open(root) as lib, pytest.raises(LibraryError, match="symlink"):
        lib.motion(clips[1].id)
    with StepLibrary.open(root) as lib:
        lib.remove(clips[1].id)  # deleting removes the link, not its target
    assert not path.is_symlink() and LEAD.is_file()


def test_an_import_replaces_a_planted_symlink_instead_of_writing_through_it(tmp_path):
    root = tmp_path / "lib"
    StepLibrary.create(root).close()
    victim = tmp_path / "victim.txt"
    victim.write_text("keep me")
    # the first clip the next import of this take writes: measure 1 of take "lead"
    planted = root / "clips" / "lead.m001.bvh"
    planted.symlink_to(victim)
    with StepLibrary.open(root) as lib:
        clips = lib.import_take(LEAD, TM, 0.0, name="lead")
    assert clips[0].file == "clips/lead.m001.bvh"
    assert victim.read_text() == "keep me"
    assert not planted.is_symlink() and planted.read_text().startswith("HIERARCHY")
    assert not list((root / "clips").glob(".*.tmp"))  # the temporary files were renamed into place


def test_a_symlinked_clips_folder_is_refused(tmp_path):
    root = tmp_path / "lib"
    StepLibrary.create(root).close()
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    (root / "clips").rmdir()
    (root / "clips").symlink_to(elsewhere)
    with StepLibrary.open(root) as lib, pytest.raises(LibraryError, match="symlink"):
        lib.import_take(LEAD, TM, 0.0)
    assert list(elsewhere.iterdir()) == []


@pytest.mark.parametrize("rel", ["/etc/passwd", "clips/../catalogue.sqlite", "clips/sub/x.bvh", "x.bvh",
                                 "clips/..", "C:\\clips\\x.bvh", "clips/"])
def test_only_clips_slash_a_plain_name_is_a_catalogue_path(tmp_path, rel):
    (tmp_path / "clips").mkdir()
    with pytest.raises(UnsafePathError):
        clip_path(tmp_path, rel)


def test_a_plain_clip_path_resolves_inside(tmp_path):
    (tmp_path / "clips").mkdir()
    (tmp_path / "clips" / "a.m001.bvh").write_text("x")
    assert readable_clip(tmp_path, "clips/a.m001.bvh") == tmp_path / "clips" / "a.m001.bvh"


def test_a_full_catalogue_is_one_line_and_leaves_no_clip_files(tmp_path):
    root = tmp_path / "lib"
    with StepLibrary.create(root) as lib:
        pages = lib.conn.execute("PRAGMA page_count").fetchone()[0]
        lib.conn.execute(f"PRAGMA max_page_count = {pages}")  # SQLite's own "database or disk is full"
        with pytest.raises(LibraryError, match="disk is full") as err:
            lib.import_take(LEAD, TM, 0.5, name="first")
        assert str(root) in str(err.value) and "\n" not in str(err.value)
    assert list((root / "clips").iterdir()) == []  # the take's clip files and sidecars were taken back
    with StepLibrary.open(root) as lib:
        assert lib.clips() == [] and lib.skeleton is None


@pytest.mark.parametrize("column,value", [("boundaries", "not json"), ("boundaries", "[1, NaN]"),
                                          ("frame_time", "fast"), ("first_measure", "one")])
def test_a_damaged_catalogue_entry_is_named_and_can_be_removed(library, column, value):
    root, clips = library
    conn = sqlite3.connect(root / "catalogue.sqlite")
    with conn:
        conn.execute(f"UPDATE clips SET {column} = ? WHERE id = ?", (value, clips[0].id))
    conn.close()
    with StepLibrary.open(root) as lib:
        with pytest.raises(LibraryError, match="catalogue entry is damaged") as err:
            lib.clips()
        assert clips[0].id in str(err.value) and "library remove" in str(err.value)
        lib.remove(clips[0].id)
        assert [c.id for c in lib.clips()] == [c.id for c in clips[1:]]
    assert not (root / clips[0].file).exists()


@pytest.mark.parametrize("key,value", [("fps", "nan"), ("metres_per_unit", "-1"), ("up_axis", "7,1")])
def test_damaged_library_numbers_are_named(library, key, value):
    root, _ = library
    conn = sqlite3.connect(root / "catalogue.sqlite")
    with conn:
        conn.execute("UPDATE meta SET value = ? WHERE key = ?", (value, key))
    conn.close()
    with StepLibrary.open(root) as lib, pytest.raises(LibraryError, match="damaged"):
        lib.import_take(LEAD, TM, 0.5, name="again")


@pytest.mark.parametrize("name", ["catalogue.sqlite", "catalogue.sqlite-wal", "catalogue.sqlite-shm"])
def test_a_symlinked_catalogue_file_is_refused_naming_it(library, tmp_path, name):
    root, _ = library
    victim = tmp_path / "victim.db"
    path = root / name
    if path.exists():
        path.rename(victim)
    else:
        victim.write_bytes(b"keep me")
    before = victim.read_bytes()
    path.symlink_to(victim)
    for act in (lambda: StepLibrary.open(root), lambda: StepLibrary.create(root)):
        with pytest.raises(LibraryError, match="is a symlink"):
            act()
    assert victim.read_bytes() == before
