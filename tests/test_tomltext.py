"""TOML read for a person (rehearse/tomltext.py): every failure one line naming file, line, column and field."""

from __future__ import annotations

import re

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from rehearse.config import ConfigError, config_from_text
from rehearse.music.tempofile import TempoFileError, tempo_map_from_toml
from rehearse.tomltext import MAX_NESTING, parse_toml

SECTION = "[[section]]\nbpm = 120\nmeasures = 4\n"


@pytest.mark.parametrize("text, message", [
    # tomllib recursed into these until RecursionError
    ("offset_s = " + "[" * 5000 + "]" * 5000, f"t.toml:1:{12 + MAX_NESTING}: arrays or inline tables nested more "
                                               f"than {MAX_NESTING} deep"),
    ("x = " + "{a = " * 3000 + "1" + "}" * 3000, f"t.toml:1:{5 + 5 * MAX_NESTING}: arrays or inline tables nested "
                                                  f"more than {MAX_NESTING} deep"),
    # int() refused 5,000 digits with a bare ValueError
    ("title = 'x'\noffset_s = " + "1" * 5000, "t.toml:2:12: an integer with thousands of digits (TOML integers are "
                                              "64-bit)"),
    ("[[section]]\nbpm = 120\nmeasures = 9_223_372_036_854_775_808\n",
     "t.toml:3:12: section[0].measures: 9223372036854775808 is beyond 64 bits (the TOML limit)"),
    ("offset_s = 1" + "0" * 400, "t.toml:1:12: offset_s: an integer of 401 digits is beyond 64 bits (the TOML limit)"),
    ("offset_s = nan\n" + SECTION, "t.toml:1:12: offset_s: nan is not a finite number"),
    ("# inf\ntitle = 'inf'\n" + SECTION + "beat_bpm = [1.0, -inf]\n",
     "t.toml:6:18: section[0].beat_bpm[1]: -inf is not a finite number"),
    ("[[section]]\nbpm = 120\nmeasures = \n", "t.toml:3:12: invalid value (not valid TOML)"),
    ("x = [1,\n", "t.toml:2: invalid value at the end of the file (not valid TOML)"),
])
def test_hostile_toml_is_one_line_with_the_place(text, message):
    for error in (ConfigError, TempoFileError):
        with pytest.raises(error) as err:
            parse_toml(text, "t.toml", error)
        assert str(err.value) == message


def test_the_largest_64_bit_integers_and_brackets_in_strings_and_comments_read():
    text = ("a = 9223372036854775807\nb = -9223372036854775808\nc = 0x7fff_ffff_ffff_ffff\n"
            "s = '" + "[" * 300 + "'\n# " + "{" * 300 + "\nd = " + "[" * MAX_NESTING + "]" * MAX_NESTING + "\n")
    doc = parse_toml(text, "t.toml", ConfigError)
    assert doc["a"] == 2**63 - 1 and doc["b"] == -(2**63) and doc["c"] == 2**63 - 1 and doc["s"] == "[" * 300


def test_config_and_tempo_files_use_it():
    with pytest.raises(ConfigError, match=r"^my\.toml:2:9: stage\.width: nan is not a finite number$"):
        config_from_text("[stage]\nwidth = nan\n", "my.toml")
    with pytest.raises(TempoFileError, match=r"^song\.tempo\.toml:1: offset_s: expected seconds .* got 1e\+300$"):
        tempo_map_from_toml("offset_s = 1e300\n" + SECTION, "song.tempo.toml")
    with pytest.raises(TempoFileError, match=r"^song\.tempo\.toml:2: unknown field 'colour'"):
        tempo_map_from_toml("title = 'x'\ncolour = 1\n" + SECTION, "song.tempo.toml")


PLACE = re.compile(r"^fuzz\.toml(:\d+(:\d+)?)?: \S")
PIECES = st.sampled_from(["[", "]", "{", "}", "=", "nan", "-inf", "9" * 25, "1" * 4400, "'", '"', "\n", "#", ",",
                          "[[section]]", "bpm", "measures", "offset_s", " ", "1e999", "0x", "_", "1979-05-27", "."])


@settings(max_examples=300, deadline=2000)
@given(st.lists(PIECES, max_size=30), st.integers(0, 3))
def test_fuzz_pieces_of_toml_give_a_map_or_one_placed_line(pieces, at):
    text = SECTION[: at * 10] + "".join(pieces) + SECTION[at * 10:]
    for fn, error in ((tempo_map_from_toml, TempoFileError), (config_from_text, ConfigError)):
        try:
            fn(text, "fuzz.toml")
        except error as exc:
            assert PLACE.match(str(exc)) and "\n" not in str(exc), str(exc)


@pytest.mark.parametrize("text, said", [
    ("[camera]\nlatency_s = 9.0\n", "[camera] latency_s = 9.0: expected seconds between -5 and 5"),
    ("[camera]\nlatency_s = true\n", "[camera] latency_s = True: expected seconds"),
    ("[camera]\nlatency_s = nan\n", ":2:13: camera.latency_s: nan is not a finite number"),
    ("[camera\nlatency_s = 0.1\n", ":1:"),  # broken TOML: file, line and column
    (b"\xff\xfe[camera]", "not a readable TOML file"),
])
def test_a_stored_latency_that_is_not_seconds_names_the_file_and_the_key(tmp_path, text, said):
    from rehearse.errors import RehearseError
    from rehearse.tomltext import read_latency

    p = tmp_path / "camera.toml"
    p.write_bytes(text if isinstance(text, bytes) else text.encode())
    with pytest.raises(RehearseError) as e:
        read_latency(p, "camera", RehearseError)
    assert str(p) in str(e.value) and said in str(e.value)


def test_a_missing_file_or_key_is_no_latency_and_a_good_one_is_its_seconds(tmp_path):
    from rehearse.errors import RehearseError
    from rehearse.tomltext import read_latency

    p = tmp_path / "record.toml"
    assert read_latency(p, "record", RehearseError) is None
    p.write_text("[camera]\nlatency_s = 0.2\n")
    assert read_latency(p, "record", RehearseError) is None  # another table's
    p.write_text("[record]\nlatency_s = -0.0125\n")
    assert read_latency(p, "record", RehearseError) == -0.0125
