"""A damaged catalogue is found, named, and rebuilt from the clip files with their annotations."""

from __future__ import annotations

import json
import sqlite3
from pathlib import Path

import pytest

from rehearse.library import LibraryError, StepLibrary, parse_annotations
from rehearse.library.repair import catalogue_problem, repair_library
from rehearse.music.timeline import TempoMap

BUNDLED = Path(__file__).resolve().parents[2] / "rehearse" / "data" / "bvh"
LEAD = BUNDLED / "cmu_60_10_salsa_lead_scaled.bvh"
FOLLOW = BUNDLED / "cmu_61_10_salsa_follow_scaled.bvh"
TM = TempoMap.constant(100, meter=(4, 4), measures=12)


@pytest.fixture
def library(tmp_path):
    root = tmp_path / "lib"
    with StepLibrary.create(root) as lib:
        lib.import_take(LEAD, TM, -0.1, parse_annotations("1-2=step:pas de bourree,foot:L,start:plie; 3=step:basic"))
        lib.import_take(FOLLOW, TM, 0.0)
        lib.annotate("cmu_61_10_salsa_follow_scaled.m002", step="turn", foot="R")
        before = [c.to_json() for c in lib.clips()]
        takes = {c.take: lib.take(c.take) for c in lib.clips()}
    return root, before, takes


def _damage(root: Path, how: str) -> None:
    cat = root / "catalogue.sqlite"
    for side in ("catalogue.sqlite-wal", "catalogue.sqlite-shm"):
        (root / side).unlink(missing_ok=True)
    if how == "empty":
        cat.write_bytes(b"")
    elif how == "garbage":
        cat.write_bytes(b"this is not SQLite at all" * 40)
    else:  # schema-less: a valid SQLite file with none of the library's tables
        cat.unlink()
        conn = sqlite3.connect(cat)
        conn.execute("CREATE TABLE other (x)")
        conn.commit()
        conn.close()


@pytest.mark.parametrize("how,problem", [("empty", "is empty (0 bytes)"), ("garbage", "is not an SQLite database"),
                                         ("schemaless", "has none of the library's tables")])
def test_a_damaged_catalogue_is_named_and_rebuilt_whole(library, how, problem):
    root, before, takes = library
    _damage(root, how)
    assert catalogue_problem(root) == problem
    with pytest.raises(LibraryError, match="library repair") as err:
        StepLibrary.open(root)
    assert problem in str(err.value) and "no such table" not in str(err.value)
    report = repair_library(root)
    assert report.problem == problem and report.kept_as is not None and report.kept_as.exists()
    assert (report.clips, report.from_sidecars, report.from_bvh_only) == (len(before), len(before), 0)
    with StepLibrary.open(root) as lib:
        after = [c.to_json() for c in lib.clips()]
        assert after == before  # annotations, boundaries, meters, locomotion: all as they were
        for name, take in takes.items():
            again = lib.take(name)
            for key in ("source", "sha256", "frame_time", "frames", "start_s", "clock", "cleaning"):
                assert again[key] == take[key], key
        assert lib.motion(after[0]["id"]).frame_count == after[0]["frames"]
    assert repair_library(root).problem is None  # a second repair finds it sound


def test_clips_without_sidecars_come_back_from_their_bvh(library):
    root, before, _ = library
    for side in (root / "clips").glob("*.json"):
        side.unlink()
    _damage(root, "empty")
    report = repair_library(root)
    assert (report.clips, report.from_bvh_only) == (len(before), len(before))
    with StepLibrary.open(root) as lib:
        after = lib.clips()
    assert [(c.id, c.first_measure, c.last_measure, c.frames) for c in after] == \
        [(c["id"], c["first_measure"], c["last_measure"], c["frames"]) for c in before]
    assert all(c.step is None for c in after)  # the annotation lived only in the catalogue
    assert all(len(c.boundaries) == c.measure_count + 1 for c in after)
    assert all((root / "clips" / (c.id + ".json")).is_file() for c in after)  # sidecars made for next time


def test_repair_of_a_sound_catalogue_drops_entries_outside_and_names_unknown_files(library, tmp_path):
    root, before, _ = library
    victim = tmp_path / "victim.bvh"
    victim.write_bytes(LEAD.read_bytes())
    conn = sqlite3.connect(root / "catalogue.sqlite")
    with conn:
        conn.execute("UPDATE clips SET file = ? WHERE id = ?", (str(victim), before[0]["id"]))
    conn.close()
    (root / before[1]["file"]).unlink()
    (root / "clips" / "stray.m001.bvh").write_bytes(LEAD.read_bytes())
    report = repair_library(root)
    # the clip whose entry was pointed away is now a file the catalogue does not know, as is the stray one
    assert report.problem is None and len(report.dropped) == 2
    assert report.unknown_files == sorted([Path(before[0]["file"]).name, "stray.m001.bvh"])
    assert victim.is_file()
    with StepLibrary.open(root) as lib:
        assert len(lib.clips()) == len(before) - 2


def test_init_on_a_damaged_library_says_what_it_found(library):
    root, before, _ = library
    _damage(root, "empty")
    with pytest.raises(LibraryError) as err:
        StepLibrary.create(root)
    assert "is empty (0 bytes)" in str(err.value) and f"{len(before)} clip file(s)" in str(err.value)
    assert "already a step library" not in str(err.value)


def test_init_on_a_damaged_catalogue_without_clips_makes_a_new_one(tmp_path):
    root = tmp_path / "lib"
    root.mkdir()
    (root / "catalogue.sqlite").write_bytes(b"")
    StepLibrary.create(root).close()
    with StepLibrary.open(root) as lib:
        assert lib.clips() == []
    assert list(root.glob("catalogue.sqlite.damaged-*"))


def test_a_sidecar_follows_annotation(library):
    root, before, _ = library
    with StepLibrary.open(root) as lib:
        lib.annotate(before[0]["id"], style="sharp")
    doc = json.loads((root / "clips" / (before[0]["id"] + ".json")).read_text())
    assert doc["clip"]["style"] == "sharp" and doc["clip"]["step"] == "pas de bourree"


def test_a_clip_whose_sidecar_and_name_both_lack_its_measures_is_skipped_and_named(library):
    root, before, _ = library
    clip = root / before[0]["file"]
    side = json.loads(clip.with_suffix(".json").read_text(encoding="utf-8"))
    del side["clip"]["first_measure"]
    renamed = clip.with_name("renamed.bvh")  # no <take>.m<measure> in the name either
    clip.rename(renamed)
    clip.with_suffix(".json").unlink()
    renamed.with_suffix(".json").write_text(json.dumps(side), encoding="utf-8")
    _damage(root, "empty")
    report = repair_library(root)
    assert any(s.startswith("renamed.bvh: ") and "measures" in s for s in report.skipped)
    with StepLibrary.open(root) as lib:
        assert [c.id for c in lib.clips()] == [c["id"] for c in before[1:]]
