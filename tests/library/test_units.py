"""One library, one length unit: a take in centimetres into a metre library (and the reverse) is converted and
said; a take that fits no unit is refused with the fix."""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np
import pytest

from rehearse.library import LibraryError, StepLibrary
from rehearse.library.units import UnitConversion, fits, unit_name
from rehearse.motion.bvh import read_bvh
from rehearse.music.timeline import TempoMap

BUNDLED = Path(__file__).resolve().parents[2] / "rehearse" / "data" / "bvh"
LEAD = BUNDLED / "cmu_60_10_salsa_lead_scaled.bvh"  # metres (a 1.13 m standing extent)
FOLLOW = BUNDLED / "cmu_61_10_salsa_follow_scaled.bvh"
TM = TempoMap.constant(120, meter=(4, 4), measures=12)


def _root_path_length(lib: StepLibrary) -> float:
    """Metres the root travels over every clip, by the library's own scale."""
    total = 0.0
    for c in lib.clips():
        xyz = lib.motion(c.id).values[:, :3]
        total += float(np.linalg.norm(np.diff(xyz, axis=0), axis=1).sum())
    return total * lib.metres_per_unit


@pytest.mark.parametrize("library_unit,take_factor", [("metres", 100.0), ("centimetres", 0.01)])
def test_a_take_in_the_other_unit_is_converted_and_said(tmp_path, caplog, library_unit, take_factor):
    follow = read_bvh(FOLLOW)
    lead = read_bvh(LEAD)
    if library_unit == "centimetres":
        lead = lead.scaled(100.0)  # a centimetre library: its first take in cm
    take = follow.scaled(100.0 * take_factor) if library_unit == "centimetres" else follow.scaled(take_factor)
    with StepLibrary.create(tmp_path / "lib") as lib:
        lib.import_take(lead, TM, 0.0, name="lead")
        assert lib.metres_per_unit == (1.0 if library_unit == "metres" else 0.01)
        with caplog.at_level(logging.INFO, logger="rehearse"):
            clips = lib.import_take(take, TM, 0.0, name="follow")
        assert "lengths converted" in caplog.text and library_unit in caplog.text
        # the converted clips hold the take in the library's unit: the same as importing it in that unit
    with StepLibrary.create(tmp_path / "same") as same:
        same.import_take(lead, TM, 0.0, name="lead")
        want = same.import_take(follow if library_unit == "metres" else follow.scaled(100.0), TM, 0.0, name="follow")
        with StepLibrary.open(tmp_path / "lib") as lib:
            for got, ref in zip(clips, want, strict=True):
                assert np.allclose(lib.motion(got.id).values, same.motion(ref.id).values, atol=1e-6 * 100)
                assert [m.forward_m for m in got.locomotion] == pytest.approx([m.forward_m for m in ref.locomotion],
                                                                              abs=1e-6)


def test_locomotion_of_a_converted_take_is_in_metres(tmp_path):
    with StepLibrary.create(tmp_path / "m") as lib:
        lib.import_take(LEAD, TM, 0.0)
        metres = _root_path_length(lib)
    with StepLibrary.create(tmp_path / "cm", scale=0.01) as lib:
        lib.import_take(read_bvh(LEAD), TM, 0.0, scale=1.0)  # given: the take is in metres
        assert _root_path_length(lib) == pytest.approx(metres, rel=1e-5)


def test_a_take_in_no_known_unit_is_refused_with_the_fix(tmp_path):
    odd = read_bvh(FOLLOW).scaled(1e4)  # an 11 km figure in metres, 110 m in mm: no unit makes it human
    with StepLibrary.create(tmp_path / "lib") as lib:
        lib.import_take(LEAD, TM, 0.0)
        with pytest.raises(LibraryError, match="--scale S"):
            lib.import_take(odd, TM, 0.0, name="odd")
        assert lib.import_take(odd, TM, 0.0, name="odd", scale=1e-4)  # the fix
        assert {c.take for c in lib.clips()} == {"cmu_60_10_salsa_lead_scaled", "odd"}


def test_a_short_or_crouched_figure_in_the_library_unit_is_left_alone(tmp_path, caplog):
    short = read_bvh(FOLLOW).scaled(0.6)  # a 0.69 m standing extent: a child, or a take mostly on the floor
    with StepLibrary.create(tmp_path / "lib") as lib:
        lib.import_take(LEAD, TM, 0.0)
        with caplog.at_level(logging.INFO, logger="rehearse"):
            clips = lib.import_take(short, TM, 0.0, name="short")
        assert "converted" not in caplog.text
        # the clip's root positions are the take's (its first frames aside: held by glitch cleaning)
        assert np.allclose(lib.motion(clips[0].id).values[-20:, :3],
                           short.values[clips[0].frame_stop - 19: clips[0].frame_stop + 1, :3], atol=1e-4)


def test_unit_words():
    assert unit_name(0.01) == "centimetres" and unit_name(0.5) == "units of 0.5 m"
    assert fits(170, 0.01) and not fits(170, 1.0)
    assert UnitConversion(0.01, 1.0, given=False).factor == pytest.approx(0.01)
