"""QLC+ fixture profiles (rehearse/cues/fixtures.py): the shipped real models, the library by name, real
fixtures patched and driven per channel, aim from the profile's ranges, and a .qxf reader that gives one
line for any bad input (fuzzed)."""

from __future__ import annotations

import glob
import math
from datetime import timedelta

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from rehearse.config import CONFIG_FILES
from rehearse.cues import fixtures as fxmod
from rehearse.cues.clocks import InternalClock
from rehearse.cues.fixtures import ProfileError, find_profile, parse_profiles, read_profiles, resolve_profile
from rehearse.cues.looks import load_rig
from rehearse.cues.outputs import parse_outputs
from rehearse.cues.player import Player
from rehearse.drivers.floor import FloorError
from rehearse.music.timeline import TempoMap
from rehearse.show.cues import parse_cues
from tests.conftest import missing

SHIPPED = CONFIG_FILES / "fixtures"
AURA = SHIPPED / "Martin-MAC-Aura.qxf"
MINIMAL = b"""<?xml version="1.0" encoding="UTF-8"?>
<!DOCTYPE FixtureDefinition>
<FixtureDefinition xmlns="http://www.qlcplus.org/FixtureDefinition">
 <Manufacturer>Acme</Manufacturer>
 <Model>Par</Model>
 <Channel Name="Dim" Preset="IntensityDimmer"/>
 <Channel Name="R"><Group Byte="0">Intensity</Group><Colour>Red</Colour></Channel>
 <Mode Name="2ch"><Channel Number="0">Dim</Channel><Channel Number="1">R</Channel></Mode>
</FixtureDefinition>
"""


@pytest.fixture
def shipped_only(monkeypatch):
    """The library as on a machine without qlcplus-data: only the profiles shipped with rehearse."""
    monkeypatch.setattr(fxmod, "library_dirs", lambda: [SHIPPED])
    fxmod._find_file.cache_clear()
    yield
    fxmod._find_file.cache_clear()


def roles(p):
    return [c.role for c in p.channels]


def test_the_shipped_profiles_read_as_their_manuals_say():
    modes = {p.mode: p for p in read_profiles(SHIPPED / "Martin-RUSH-Par-1-RGBW.qxf")}
    assert roles(modes["5-Channel"]) == ["red", "green", "blue", "white", "intensity"]
    head = {p.mode: p for p in read_profiles(SHIPPED / "Stagg-Headbanger-10.qxf")}["12 Channel"]
    assert roles(head)[:9] == ["pan", "pan_fine", "tilt", "tilt_fine", "intensity", "red", "green", "blue", "white"]
    assert (head.pan_range_deg, head.tilt_range_deg) == (540, 270)
    aura = {p.mode: p for p in read_profiles(AURA)}["Standard Mode"]
    assert aura.channels[0].role == "other" and aura.channels[0].home == 20  # the shutter rests open, not at 0
    assert aura.channels[2].role == "zoom" and aura.channels[2].inverted  # BeamZoomBigSmall
    assert (aura.pan_range_deg, aura.tilt_range_deg) == (540, 232)
    dimmer = {p.mode: p for p in read_profiles(SHIPPED / "Robert-Juliat-DArtagnan-934SNX.qxf")}["1 (1 channel)"]
    assert roles(dimmer) == ["intensity"] and dimmer.manufacturer == "Robert Juliat"
    assert "Apache License" in (SHIPPED / "LICENSE-Apache-2.0.txt").read_text(encoding="utf-8")


def test_profiles_by_name_without_qlcplus_data(shipped_only):
    p = find_profile("martin", "RUSH Par 1 RGBW", "5-channel")  # case and punctuation do not matter
    assert p.name == "Martin/RUSH Par 1 RGBW/5-Channel"
    assert resolve_profile("Stagg/Headbanger 10/12 Channel").pan_range_deg == 540
    assert resolve_profile("drgb").source == "built-in"
    with pytest.raises(ProfileError, match=r"no mode '9ch' \(modes: '4-Channel', '5-Channel', '7-Channel'\)"):
        find_profile("Martin", "RUSH Par 1 RGBW", "9ch")
    with pytest.raises(ProfileError, match="Acme/Nothing: not in the fixture library.*qlcplus-data"):
        find_profile("Acme", "Nothing")
    with pytest.raises(ProfileError, match="give a mode"):
        resolve_profile("Martin/MAC Aura")


def test_the_whole_qlc_library_reads_or_fails_in_one_line():
    if not fxmod.SYSTEM_LIBRARY.is_dir():
        missing("Debian's qlcplus-data (the QLC+ fixture library in /usr/share/qlcplus/fixtures)")
    files = sorted(glob.glob(str(fxmod.SYSTEM_LIBRARY / "*" / "*.qxf")))
    assert len(files) > 1000
    good = 0
    for f in files:
        try:
            good += bool(read_profiles(f, strict=False))
        except ProfileError as exc:
            assert str(exc).startswith(f) and "\n" not in str(exc)
    assert good / len(files) > 0.98  # a handful of library files are broken (a mode naming an undefined channel)
    assert find_profile("Chauvet", "COLORado 1 Tour", "ARC2 + D").source.startswith(str(fxmod.SYSTEM_LIBRARY))


# -- real fixtures patched and driven, per channel ------------------------------------------------------

RIG = f"""
[fixtures.spot]
address = 1
profile = "Robert Juliat/D'Artagnan 934SNX/1 (1 channel)"
[fixtures.par]
address = 2
profile = "Martin/RUSH Par 1 RGBW/5-Channel"
[fixtures.mh]
address = 10
profile = "Stagg/Headbanger 10/12 Channel"
[fixtures.aura]
address = 30
profile = "{AURA}"
mode = "Standard Mode"
"""


def test_real_fixtures_patched_and_driven_channel_by_channel(tmp_path, shipped_only):
    (tmp_path / "rig.toml").write_text(RIG, encoding="utf-8")
    patch, _ = load_rig(tmp_path / "rig.toml")
    cues = [{"number": "1", "actions": [{"type": "look", "fixtures": {
        "spot": {"intensity": 0.5},
        "par": {"intensity": 0.8, "colour": "#ff8000"},
        "mh": {"intensity": 1.0, "colour": "#00ff80", "pan": 135.0, "tilt": -67.5},
        "aura": {"intensity": 0.25, "colour": "#ffffff", "pan": -270.0, "tilt": 58.0, "zoom": 1.0}}}]}]  # fmt: skip
    outputs = parse_outputs(["dmx=sim"])
    p = Player(parse_cues(cues), TempoMap.constant(120, measures=4), InternalClock(), outputs, patch=patch, realtime=False)
    p.start()
    try:
        p.go()
        p.render_once()
    finally:
        p.close()
    f = outputs.by_name["dmx"].device.channels()
    ch = lambda a, n: list(f[a - 1 : a - 1 + n])  # noqa: E731
    assert ch(1, 1) == [128]  # D'Artagnan: dimmer
    assert ch(2, 5) == [255, 128, 0, 0, 204]  # RUSH Par: R G B W(min) dimmer
    # Headbanger: pan 135° of 540° -> 0.75 -> 49151 = 0xBFFF; tilt -67.5° of 270° -> 0.25 -> 16384 = 0x4000
    assert ch(10, 12) == [0xBF, 0xFF, 0x40, 0x00, 255, 0, 255, 128, 0, 0, 0, 0]
    # MAC Aura: shutter open (20), dimmer, zoom full = DMX 0 (big->small), pan -270° = 0, tilt 58° of 232° -> 0.75,
    # control 0, colour wheel 0 (open), R G B W, CTC 0
    assert ch(30, 14) == [20, 64, 0, 0, 0, 0xBF, 0xFF, 0, 0, 255, 255, 255, 255, 0]
    assert ch(44, 20) == [0] * 20  # nothing past the last fixture


def test_moving_heads_aim_with_their_profiles_ranges(tmp_path, shipped_only):
    rig = RIG + """
[[heads]]
fixture = "mh"
position = [0.0, 4.0, 6.0]
[[heads]]
fixture = "aura"
position = [0.0, 4.0, 6.0]
"""
    (tmp_path / "rig.toml").write_text(rig, encoding="utf-8")
    _, (mh, aura) = load_rig(tmp_path / "rig.toml")
    assert (mh.pan_range_deg, mh.tilt_range_deg, aura.tilt_range_deg) == (540, 270, 232)
    for head in (mh, aura):
        values = head.dmx(*head.aim(1.5, 2.0), 1.0, "#ff0000")
        x, y = head.floor_point(*head.dmx_to_angles(values))
        assert (x, y) == pytest.approx((1.5, 2.0), abs=0.01)
    assert aura.dmx(0.0, 0.0)[30] == 20  # aimed, the Aura's shutter is open
    up = (math.sqrt(3), 4.0, 7.0)  # 120° of tilt from straight down: inside ±135°, outside the Aura's ±116°
    assert abs(mh.aim(*up)[1]) == pytest.approx(120, abs=0.01)
    with pytest.raises(FloorError, match="outside its range"):
        aura.aim(*up)


def test_a_head_needs_pan_and_tilt(tmp_path, shipped_only):
    (tmp_path / "rig.toml").write_text(RIG + '[[heads]]\nfixture = "par"\n', encoding="utf-8")
    with pytest.raises(Exception, match=r"heads\[0\]: fixture 'par' .* has no pan and tilt"):
        load_rig(tmp_path / "rig.toml")


# -- the reader's defences and errors --------------------------------------------------------------------


def test_a_minimal_profile_and_its_errors():
    (p,) = parse_profiles(MINIMAL, "acme.qxf")
    assert p.name == "Acme/Par/2ch" and roles(p) == ["intensity", "red"]
    cases = {
        MINIMAL.replace(b"</Mode>", b""): r"acme.qxf: line \d+ column \d+ \(in <FixtureDefinition/Mode>\): not well-formed",
        MINIMAL.replace(b">R</Channel></Mode>", b">Blue</Channel></Mode>"): r"<Mode Name='2ch'>/<Channel Number=\"1\">: no channel named 'Blue'",
        MINIMAL.replace(b'Number="1"', b'Number="x"'): r"<Mode Name='2ch'>/<Channel> Number: expected an integer, got 'x'",
        MINIMAL.replace(b'Number="1"', b'Number="2"'): r"channel numbers are not 0..1 without gaps",
        MINIMAL.replace(b"<Model>Par</Model>", b""): r"needs <Manufacturer> and <Model>",
        MINIMAL.replace(b"qlcplus.org/FixtureDefinition", b"example.com/x"): r"expected a QLC\+ <FixtureDefinition>",
        b"": r"acme.qxf: line 1 column 0 \(in <document>\): not well-formed XML: no element found",
    }  # fmt: skip
    for data, want in cases.items():
        with pytest.raises(ProfileError, match=want) as err:
            parse_profiles(data, "acme.qxf")
        assert "\n" not in str(err.value)


@pytest.mark.parametrize(
    "doctype",
    [
        b'<!DOCTYPE FixtureDefinition [<!ENTITY a "aaaaaaaaaa"><!ENTITY b "&a;&a;&a;&a;&a;&a;&a;&a;&a;&a;">]>',
        b'<!DOCTYPE FixtureDefinition SYSTEM "file:///etc/passwd">',
        b'<!DOCTYPE FixtureDefinition [<!ENTITY x SYSTEM "file:///etc/passwd">]>',
        b'<!DOCTYPE FixtureDefinition [<!ENTITY % p SYSTEM "http://127.0.0.1:1/x.dtd"> %p;]>',
    ],
)
def test_document_type_tricks_are_refused(doctype):
    data = MINIMAL.replace(b"<!DOCTYPE FixtureDefinition>", doctype).replace(b"<Model>Par", b"<Model>&b;Par")
    with pytest.raises(ProfileError, match=r"evil.qxf: line 2: .* not allowed in a fixture profile") as err:
        parse_profiles(data, "evil.qxf")
    assert "\n" not in str(err.value)


def test_oversized_files_are_refused_unread():
    with pytest.raises(ProfileError, match="more than a fixture profile's"):
        parse_profiles(MINIMAL + b" " * fxmod.MAX_PROFILE_BYTES, "big.qxf")


def test_a_missing_file_is_one_line(tmp_path):
    with pytest.raises(ProfileError, match=r"nope.qxf: No such file"):
        read_profiles(tmp_path / "nope.qxf")


TAGS = ["FixtureDefinition", "Manufacturer", "Model", "Channel", "Mode", "Group", "Colour", "Capability", "Physical",
        "Focus", "Head"]  # fmt: skip
ATTRS = ["Name", "Number", "Preset", "Byte", "Min", "Max", "PanMax", "TiltMax"]
text = st.text(st.characters(codec="utf-8", exclude_categories=("Cs",)), max_size=12)


@st.composite
def element(draw, depth=0):
    tag = draw(st.sampled_from(TAGS))
    attrs = draw(st.dictionaries(st.sampled_from(ATTRS), st.one_of(text, st.integers(-5, 600).map(str)), max_size=3))
    kids = draw(st.lists(element(depth + 1), max_size=3)) if depth < 4 else []
    body = draw(st.one_of(text, st.sampled_from(["Red", "Pan", "Intensity", "Dim", "R", "0", "1"])))
    a = "".join(f' {k}="{v.replace("&", "&amp;").replace("<", "&lt;").replace(chr(34), "&quot;")}"'
                for k, v in attrs.items())  # fmt: skip
    inner = body.replace("&", "&amp;").replace("<", "&lt;") + "".join(kids)
    return f"<{tag}{a}>{inner}</{tag}>"


@st.composite
def qxf(draw):
    """A well-formed document of QLC+ element names with random structure."""
    kids = "".join(draw(st.lists(element(1), max_size=6)))
    return f'<?xml version="1.0"?><FixtureDefinition xmlns="http://www.qlcplus.org/FixtureDefinition">{kids}</FixtureDefinition>'.encode()


def mutated(draw_bytes: bytes, cuts: list[tuple[int, int, bytes]]) -> bytes:
    data = bytearray(draw_bytes)
    for pos, n, junk in cuts:
        pos %= len(data) + 1
        data[pos : pos + n] = junk
    return bytes(data)


@settings(max_examples=400, deadline=timedelta(seconds=5))  # no example may hang: each gets 5 s, parsing takes ms
@given(st.one_of(
    st.binary(max_size=400),
    qxf(),
    st.lists(st.tuples(st.integers(0, 10**6), st.integers(0, 20), st.binary(max_size=8)), min_size=1, max_size=6)
      .map(lambda cuts: mutated(MINIMAL, cuts)),
    st.lists(st.tuples(st.integers(0, 10**6), st.integers(0, 20), st.binary(max_size=8)), min_size=1, max_size=4)
      .map(lambda cuts: mutated(AURA.read_bytes(), cuts)),
))  # fmt: skip
def test_fuzz_malformed_profiles_give_one_line_or_profiles(data):
    try:
        profiles = parse_profiles(data, "fuzz.qxf")
    except ProfileError as exc:
        msg = str(exc)
        assert msg.startswith("fuzz.qxf: ") and "\n" not in msg and len(msg) < 2000
    else:
        for p in profiles:
            assert p.channels and all(c.role in fxmod.ROLES and 0 <= c.home <= 255 for c in p.channels)


def test_an_unknown_encoding_in_the_declaration_is_one_line():
    """Found by the fuzz test above: expat asks Python for the codec the declaration names (LookupError)."""
    data = MINIMAL.replace(b'encoding="UTF-8"', b'encoding="AUTF-8"', 1)
    assert data != MINIMAL
    with pytest.raises(ProfileError, match=r"^fuzz\.qxf: line 1: .*AUTF-8.*UTF-8\)$"):
        parse_profiles(data, "fuzz.qxf")
