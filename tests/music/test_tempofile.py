"""Tempo files for songs that exist only as recordings (rehearse/music/tempofile.py)."""

from __future__ import annotations

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from rehearse.music.song import load_song_map, tempo_file_for
from rehearse.music.tempofile import TempoFileError, tempo_map_from_toml

GOOD = """
offset_s = 0.5

[[section]]
name = "intro"
bpm = 120
meter = "4/4"
measures = 2

[[section]]
name = "verse"
bpm = 96
meter = "7/8"
grouping = "3+2+2"
measures = 3
"""


def test_sections_become_measures_markers_and_tempos():
    tm = tempo_map_from_toml(GOOD, "song.tempo.toml")
    assert tm.measure_count == 5
    assert [k.text for k in tm.markers] == ["intro", "verse"]
    assert tm.measure_start_s(1) == pytest.approx(0.5)
    assert tm.measure_start_s(3) == pytest.approx(0.5 + 2 * 2.0)
    assert tm.measures[2].duration_s == pytest.approx(7 * 0.3125)  # an eighth at 96 bpm
    assert tm.meter_at_measure(4).grouping == (3, 2, 2)


@pytest.mark.parametrize("text, message", [
    ("[[section]]\nbpm = 120\nmeasures = 0\n", "line 1.*measures"),
    ("[[section]]\nbpm = 120\nmeasures = 2\n\n[[section]]\nbpm = 120\nmeter = \"7-8\"\nmeasures = 1\n",
     "section 2 \\(line 5\\).*meter"),
    ("[[section]]\nbpm = 'fast'\nmeasures = 2\n", "bpm"),
    ("[[section]]\nbpm = 90\nmeasures = 2\ncolour = 1\n", "unknown field 'colour'"),
    ("offset_s = 1\n", "no \\[\\[section\\]\\]"),
    ("[[section]\nbpm = 1", r"^song\.tempo\.toml:1:\d+: .*\(not valid TOML\)$"),
])
def test_errors_name_the_file_line_and_field(text, message):
    with pytest.raises(TempoFileError, match=message) as err:
        tempo_map_from_toml(text, "song.tempo.toml")
    assert str(err.value).startswith("song.tempo.toml") and "\n" not in str(err.value)


def test_a_recording_uses_the_tempo_file_beside_it(tmp_path):
    wav = tmp_path / "song.wav"
    wav.write_bytes(b"RIFF")
    with pytest.raises(Exception, match="song.tempo.toml"):
        load_song_map(wav)
    tempo_file_for(wav).write_text(GOOD)
    assert load_song_map(wav).measure_count == 5


@settings(max_examples=200, deadline=1000)
@given(st.text(max_size=300))
def test_fuzz_any_text_gives_a_map_or_the_documented_error(text):
    try:
        tempo_map_from_toml(text, "fuzz.toml")
    except TempoFileError as exc:
        assert str(exc).startswith("fuzz.toml")


@settings(max_examples=100, deadline=1000)
@given(st.lists(st.fixed_dictionaries({
    "bpm": st.one_of(st.floats(allow_nan=True), st.integers(-10, 2000), st.text(max_size=3)),
    "measures": st.one_of(st.integers(-5, 10**7), st.floats()),
    "meter": st.sampled_from(["4/4", "7/8", "3/5", "0/4", "x", "255/256"]),
}), max_size=4))
def test_fuzz_section_values(sections):
    import tomllib

    lines = []
    for s in sections:
        lines.append("[[section]]")
        for k, v in s.items():
            lines.append(f"{k} = {v!r}".replace("inf", "inf").replace("'", '"') if not isinstance(v, float)
                         or v == v else f"{k} = nan")
    text = "\n".join(lines)
    try:
        tomllib.loads(text)
    except tomllib.TOMLDecodeError:
        return
    try:
        tm = tempo_map_from_toml(text, "fuzz.toml")
        assert 1 <= tm.measure_count <= 100_000
    except TempoFileError:
        pass
