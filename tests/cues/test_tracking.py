"""Tracking (rehearse/cues/tracking.py): the cue list's tracked values, and the player fading only what a cue
moves — through simulated outputs, and frame by frame from a socat pty as the Enttec port."""

from __future__ import annotations

import struct
import threading
import time

import pytest
import serial
from hypothesis import given, settings
from hypothesis import strategies as st

from rehearse.cues.clocks import InternalClock
from rehearse.cues.looks import default_patch, load_rig
from rehearse.cues.outputs import parse_outputs
from rehearse.cues.player import Player
from rehearse.cues.tracking import Tracked, track, tracking_table
from rehearse.music.timeline import TempoMap
from rehearse.show.cues import cues_from_json, parse_cues
from tests.conftest import require_program
from tests.drivers.peers import PtyPair, wait_for

TM = TempoMap.constant(240, measures=16)


def look(fixtures=None, **kw):
    return {"type": "look", **({"fixtures": fixtures} if fixtures else {}), **kw}


def make(cues, outs=("dmx=sim",), **kw):
    outputs = parse_outputs(list(outs))
    return Player(parse_cues(cues), TM, InternalClock(), outputs, min_go_interval_s=0.0, realtime=False, **kw), outputs


def frame_after(p, outputs, name="dmx"):
    p.render_once()
    return outputs.by_name[name].device.channels()


# -- the bug the issue reports, on the default patch (wash1 = dimmer, red, green, blue at 1..4) --------


def test_an_intensity_only_cue_keeps_the_red_wash_red():
    cues = [{"number": "1", "actions": [look({"wash1": {"intensity": 1.0, "colour": "#ff0000"}})]},
            {"number": "2", "actions": [look({"wash1": {"intensity": 0.3}})]}]  # fmt: skip
    p, outs = make(cues)
    p.start()
    try:
        p.go()
        assert frame_after(p, outs)[:4] == bytes([255, 255, 0, 0])
        p.go()
        assert frame_after(p, outs)[:4] == bytes([76, 255, 0, 0])  # was 76, 255, 255, 255: the colour snapped white
    finally:
        p.close()


def test_an_intensity_only_blackout_keeps_a_blue_wash_blue_while_it_fades():
    cues = [{"number": "1", "actions": [look({"wash2": {"intensity": 1.0, "colour": "#0000ff"}})]},
            {"number": "2", "actions": [look({"wash2": {"intensity": 0.0}}, down_s=1.0)]}]  # fmt: skip
    p, outs = make(cues)
    p.start()
    try:
        p.go()
        t = time.monotonic()
        p.go()
        uni = p.universes["dmx"]
        for dt in (0.0, 0.25, 0.5, 0.75, 1.5):
            v = uni.values_at(t + dt)[4:8]
            assert list(v[1:]) == [0, 0, 255]  # red, green, blue never move
            assert 0 <= v[0] <= 255
        assert uni.values_at(t + 0.5)[4] == pytest.approx(127.5, abs=3)
    finally:
        p.close()


# -- the tracking table -------------------------------------------------------------------------------


CUES = [
    {"number": "1", "actions": [look({"wash1": {"intensity": 1.0, "colour": "#ff0000"}, "special": {"intensity": 0.5}})]},
    {"number": "2", "actions": [look({"wash1": {"intensity": 0.3}})]},
    {"number": "3", "actions": [look({"wash1": {"colour": "#00ff00", "intensity": 0.3}})]},
    {"number": "4", "actions": [look({"special": {"intensity": 0.8}}, block=True)]},
    {"number": "5", "actions": [look({"wash2": {"intensity": 1.0}}, all_fade=True, channels={"40": 9})]},
    {"number": "6", "actions": [look(all_fade=True)]},
]  # fmt: skip


def test_each_parameter_comes_from_the_last_cue_that_set_it():
    t = track(parse_cues(CUES))
    assert t[0][("wash1", "colour")] == Tracked("#ff0000", "move", "1")
    assert t[1][("wash1", "intensity")] == Tracked(0.3, "move", "2")
    assert t[1][("wash1", "colour")] == Tracked("#ff0000", "track", "1")  # intensity-only: the colour tracks
    assert t[2][("wash1", "intensity")] == Tracked(0.3, "block", "3")  # set to the value it had: not a move
    assert t[2][("wash1", "colour")] == Tracked("#00ff00", "move", "3")
    assert t[2][("special", "intensity")] == Tracked(0.5, "track", "1")
    # a block cue: every value it holds is a hard value of that cue's, tracked ones too
    assert {k: v.how for k, v in t[3].items()} == {k: "block" for k in t[3]} | {("special", "intensity"): "move"}
    # all-fade: every intensity (raw channels too) not in the cue goes to zero; colour keeps tracking
    assert t[4][("wash1", "intensity")] == Tracked(0.0, "move", "5")
    assert t[4][("special", "intensity")] == Tracked(0.0, "move", "5")
    assert t[4][("wash1", "colour")] == Tracked("#00ff00", "track", "4")  # from the block cue, which holds it
    assert t[4][("wash2", "intensity")] == Tracked(1.0, "move", "5") and t[4][("channels", "40")].value == 9
    assert t[5][("channels", "40")] == Tracked(0, "move", "6") and t[5][("wash2", "intensity")].value == 0.0


def test_an_all_fade_also_darkens_patched_fixtures_no_cue_named():
    cues = parse_cues([{"number": "1", "actions": [look({"wash1": {"intensity": 1.0}}, all_fade=True)]}])
    t = track(cues, default_patch())
    assert t[0][("wash3", "intensity")] == Tracked(0.0, "block", "1")  # already at zero: set, not moved
    assert ("wash3", "colour") not in t[0]


def test_the_table_for_the_cue_list():
    rows = tracking_table(parse_cues(CUES))
    assert [r["number"] for r in rows] == ["1", "2", "3", "4", "5", "6"]
    assert rows[1]["fixtures"]["wash1"] == {"intensity": {"value": 0.3, "how": "move", "from": "2"},
                                            "colour": {"value": "#ff0000", "how": "track", "from": "1"}}  # fmt: skip
    assert rows[4]["fixtures"]["channels"] == {"40": {"value": 9, "how": "move", "from": "5"}}


# -- the player -----------------------------------------------------------------------------------------


def test_a_fade_interrupted_by_go_keeps_its_course_for_what_the_new_cue_does_not_move():
    cues = [{"number": "1", "actions": [look({"wash1": {"intensity": 1.0, "colour": "#ff0000"}})]},
            {"number": "2", "actions": [look({"wash1": {"intensity": 0.0}}, down_s=2.0)]},
            {"number": "3", "actions": [look({"wash1": {"colour": "#0000ff"}})]}]  # fmt: skip
    p, _ = make(cues)
    p.start()
    try:
        p.go()
        p.go()
        uni = p.universes["dmx"]
        fade = (uni.start[0], uni.target[0], uni.t0[0], uni.dur[0])
        p.go()  # colour only: the intensity fade goes on as cue 2 started it
        assert (uni.start[0], uni.target[0], uni.t0[0], uni.dur[0]) == fade
        assert list(uni.target[1:4]) == [0, 0, 255] and uni.dur[1] == 0
    finally:
        p.close()


def test_goto_asserts_the_tracked_state_of_the_cue():
    cues = [{"number": "1", "actions": [look({"wash1": {"intensity": 1.0, "colour": "#ff0000"}})]},
            {"number": "2", "actions": [look({"wash1": {"colour": "#00ff00"}, "wash2": {"intensity": 0.5}})]},
            {"number": "3", "actions": [look({"wash1": {"intensity": 0.2}})]}]  # fmt: skip
    p, outs = make(cues)
    p.start()
    try:
        p.goto("3", fire=True)  # out of sequence: cue 3's whole tracked state, not only its own move
        assert frame_after(p, outs)[:8] == bytes([51, 0, 255, 0, 128, 255, 255, 255])
    finally:
        p.close()


def test_a_block_cue_reasserts_what_a_stop_froze():
    cues = [{"number": "1", "actions": [look({"wash1": {"intensity": 1.0, "colour": "#ff0000"}}, up_s=4.0)]},
            {"number": "2", "actions": [look({"special": {"intensity": 0.5}}, block=True)]}]  # fmt: skip
    p, outs = make(cues)
    p.start()
    try:
        p.go()
        time.sleep(0.05)
        p.stop()  # frozen part way up
        assert frame_after(p, outs)[0] < 255
        p.go()
        assert frame_after(p, outs)[:5] == bytes([255, 255, 0, 0, 0]) and frame_after(p, outs)[16] == 128
    finally:
        p.close()


def test_back_takes_the_tracked_values_back_too():
    """Back restores the output's tracked parameters with its channels, so GO plays the cue again exactly."""
    cues = [{"number": "1", "actions": [look({"wash1": {"intensity": 1.0, "colour": "#ff0000"}})]},
            {"number": "2", "actions": [look({"wash1": {"colour": "#0000ff"}})]},
            {"number": "3", "actions": [look({"wash1": {"intensity": 0.5}})]}]  # fmt: skip
    p, outs = make(cues)
    p.start()
    try:
        p.go()
        p.go()
        assert frame_after(p, outs)[:4] == bytes([255, 0, 0, 255])
        p.back()
        assert frame_after(p, outs)[:4] == bytes([255, 255, 0, 0])
        p.go()
        p.go()  # cue 3, intensity only: the colour cue 2 set (again) tracks
        assert frame_after(p, outs)[:4] == bytes([128, 0, 0, 255])
    finally:
        p.close()


# -- frame by frame through a socat pty --------------------------------------------------------------

RIG = """
[fixtures.par1]
address = 1
profile = "Martin/RUSH Par 1 RGBW/5-Channel"
[fixtures.par2]
address = 6
profile = "Martin/RUSH Par 1 RGBW/5-Channel"
[fixtures.spot]
address = 11
profile = "Robert Juliat/D'Artagnan 934SNX/1 (1 channel)"
[fixtures.mh1]
address = 21
profile = "Stagg/Headbanger 10/12 Channel"
"""

# The ten cues, and what each leaves on every channel (written from the profiles, not computed by rehearse):
# par1/par2 = red green blue white dimmer at 1-5 / 6-10, spot = dimmer at 11, mh1 = pan pan-fine tilt
# tilt-fine dimmer red green blue white macro strobe sound at 21-32 (540° x 270°, the centre at 32768).
SHOW = [
    ("1", look({"par1": {"intensity": 1.0, "colour": "#ff0000"}, "par2": {"intensity": 1.0, "colour": "#0000ff"},
                "spot": {"intensity": 0.5}}),
     {1: 255, 5: 255, 8: 255, 10: 255, 11: 128}),
    ("2", look({"par1": {"intensity": 0.3}}), {5: 76}),  # intensity only: par1 stays red
    ("3", look({"par2": {"colour": "#00ff00"}}), {7: 255, 8: 0}),  # colour only: par2 stays at full
    # position only; the head wakes with its other parameters at home (colour white, dimmer 0)
    ("4", look({"mh1": {"pan": 90.0, "tilt": 45.0}}), {21: 170, 22: 170, 23: 170, 24: 170, 26: 255, 27: 255, 28: 255,
                                                      29: 255}),
    ("5", look({"mh1": {"intensity": 1.0, "colour": "#ff8000"}}, up_s=3.0), {25: 255, 27: 128, 28: 0, 29: 0}),  # stopped
    ("6", look({"spot": {"intensity": 0.5}}, block=True), {}),  # block: re-asserts what the stop froze
    ("7", look({"par2": {"intensity": 0.8}}, all_fade=True), {5: 0, 11: 0, 25: 0, 10: 204}),  # all-fade
    ("8", look({"par2": {"intensity": 0.2}}, down_s=3.0), {10: 51}),  # a fade ...
    ("9", look({"par2": {"colour": "#ff00ff"}, "mh1": {"pan": -90.0}}), {6: 255, 7: 0, 8: 255, 21: 85, 22: 85}),  # ... GO
    ("10", look({"spot": {"intensity": 1.0}}, all_fade=True, down_s=0.0), {10: 0, 11: 255}),
]  # fmt: skip


def expected_states() -> list[bytes]:
    states, ch = [bytes(512)], bytearray(512)
    for _, _, changes in SHOW:
        for c, v in changes.items():
            ch[c - 1] = v
        states.append(bytes(ch))
    return states


class FrameReader(threading.Thread):
    """The widget's side of the pty: label-6 frames decoded with a parser written from the API table."""

    def __init__(self, path: str) -> None:
        super().__init__(daemon=True)
        self.port = serial.Serial(path, timeout=0.02)
        self.frames: list[bytes] = []
        self.changed = threading.Event()
        self.halt = threading.Event()

    def run(self) -> None:
        buf = bytearray()
        while not self.halt.is_set():
            buf += self.port.read(4096)
            while True:
                start = buf.find(0x7E)
                if start < 0:
                    buf.clear()
                    break
                del buf[:start]
                if len(buf) < 4:
                    break
                label, (n,) = buf[1], struct.unpack("<H", buf[2:4])
                if len(buf) < 5 + n:
                    break
                assert buf[4 + n] == 0xE7, "a frame without its 0xE7 end byte"
                if label == 6:
                    assert buf[4] == 0 and n == 513, f"label 6 with start code {buf[4]} and {n} bytes"
                    self.frames.append(bytes(buf[5 : 4 + n]))
                    self.changed.set()
                del buf[: 5 + n]

    def wait(self, cond, what: str, timeout_s: float = 30.0) -> bytes:
        """The first frame from now on for which ``cond`` holds (waits on frames, not on time)."""
        seen = len(self.frames)
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            for f in self.frames[seen:]:
                if cond(f):
                    return f
            seen = len(self.frames)
            self.changed.wait(0.1)
            self.changed.clear()
        raise TimeoutError(f"no frame {what} within {timeout_s} s")

    def close(self) -> None:
        self.halt.set()
        self.join(2)
        self.port.close()


def check_frames(frames: list[bytes], phases: list[tuple[bytes, dict[int, tuple[int, int]]]]) -> None:
    """Every channel of every frame: exactly the tracked state of its phase, except the channels a fade
    moves, which stay between the fade's ends and never turn back.  Phases follow each other in order."""

    def fits(f: bytes, k: int) -> bool:
        state, fading = phases[k]
        for c in range(512):
            if c + 1 in fading:
                lo, hi = sorted(fading[c + 1])
                if not lo <= f[c] <= hi:
                    return False
            elif f[c] != state[c]:
                return False
        return True

    k, last = 0, {}
    for n, f in enumerate(frames):
        if not fits(f, k):
            # on to the next phase it fits (a phase whose state ends a fade may show no frame of its own)
            j = next((j for j in range(k + 1, len(phases)) if fits(f, j)), None)
            want = phases[min(k + 1, len(phases) - 1)][0]
            assert j is not None, f"frame {n} fits no phase from {k} on: " + ", ".join(
                f"ch{c + 1}={f[c]} (phase {k + 1} wants {want[c]})" for c in range(512) if f[c] != want[c])
            k = j
        for c, (a, b) in phases[k][1].items():
            if c in last:  # a fade moves one way: towards its target
                assert (f[c - 1] - last[c]) * (b - a) >= 0, f"frame {n}: ch{c} turned back ({last[c]} -> {f[c - 1]})"
            last[c] = f[c - 1]
        for c in list(last):
            if c not in phases[k][1]:
                del last[c]
    assert k == len(phases) - 1, f"the frames end in phase {k} of {len(phases) - 1}"


@pytest.mark.peer
def test_ten_tracking_cues_frame_by_frame_through_the_enttec_pty(tmp_path):
    require_program("socat")
    rig = tmp_path / "rig.toml"
    rig.write_text(RIG, encoding="utf-8")
    patch, _ = load_rig(rig)
    cues = [{"number": n, "trigger": {"type": "go"}, "actions": [a]} for n, a, _ in SHOW]
    s = expected_states()
    with PtyPair(tmp_path) as pty:
        reader = FrameReader(pty.b)
        reader.start()
        outputs = parse_outputs([f"dmx=enttec:{pty.a}"], dmx_rate_hz=40)
        p = Player(parse_cues(cues), TM, InternalClock(), outputs, patch=patch, min_go_interval_s=0.0, realtime=False)
        p.start(run_clock=False)
        try:
            reader.wait(lambda f: f == s[0], "of the dark rig")
            for k in range(1, 11):
                p.go(source="test")
                if k == 5:  # stop the head's fade part way up; the block cue 6 must finish it
                    reader.wait(lambda f: 0 < f[24] < 255, "with the head's dimmer part way up")
                    p.stop()
                    time.sleep(0.3)  # frames rendered before the stop have long left the pty
                    frozen, n = reader.frames[-1], len(reader.frames)
                    wait_for(lambda n=n: len(reader.frames) >= n + 5, 30, "five more frames")
                    assert all(f == frozen for f in reader.frames[n:]) and frozen[24] < 255, "a stopped fade went on"
                    continue
                if k == 8:  # GO cue 9 while cue 8's fade is under way
                    reader.wait(lambda f: 51 < f[9] < 204, "with par2 part way down")
                    continue
                reader.wait(lambda f, k=k: f == s[k], f"with cue {SHOW[k - 1][0]}'s tracked state")
        finally:
            p.close()
            reader.close()
    # phases: the state each cue leaves, and the channels its fade moves (from, to)
    phases = [(s[0], {})]
    for k in range(1, 11):
        phases.append((s[k], {}))
    phases[5] = (s[5], {25: (0, 255), 27: (255, 128), 28: (255, 0), 29: (255, 0)})  # the head fades, then stops
    phases[8] = (s[8], {10: (204, 51)})
    phases[9] = (s[9], {10: (204, 51)})  # cue 9 moves colour and pan; par2's dimmer fade goes on
    check_frames(reader.frames, phases)
    during = [f for f in reader.frames if f[5:8] == bytes([255, 0, 255]) and 51 < f[9] < 204]
    assert during, "no frame shows cue 9's colour while cue 8's fade is still under way"


def test_cues_list_shows_moves_blocks_and_tracked_values(tmp_path, capsys):
    import json

    from rehearse.cli import main
    from rehearse.show.document import new_show, save_show

    show = new_show(TempoMap.constant(120, measures=8), 2, "tracking")
    show.cues = cues_from_json(CUES)
    save_show(show, tmp_path / "show.json")
    assert main(["cues", "list", str(tmp_path / "show.json"), "--tracking"]) == 0
    lines = capsys.readouterr().out.splitlines()
    two = lines[lines.index(next(x for x in lines if x.split()[0] == "2")) + 1 :][:2]
    assert [x.strip() for x in two] == ["special  intensity 0.5 track (1)", "wash1  intensity 0.3 move · colour #ff0000 track (1)"]
    assert main(["cues", "list", str(tmp_path / "show.json"), "--tracking", "--json"]) == 0
    rows = json.loads(capsys.readouterr().out)
    assert rows[3]["tracking"]["wash1"]["colour"] == {"value": "#00ff00", "how": "block", "from": "4"}


# -- property: playing a list GO by GO leaves on the outputs what the tracking table says ---------------

_level = st.fixed_dictionaries({}, optional={
    "intensity": st.sampled_from([0.0, 0.25, 0.5, 1.0]),
    "colour": st.sampled_from(["#ff0000", "#00ff00", "#0000ff", "#ffffff", "#123456"])})  # fmt: skip
_look = st.fixed_dictionaries({"type": st.just("look")}, optional={
    "fixtures": st.dictionaries(st.sampled_from(["wash1", "wash2", "wash3", "special"]), _level, max_size=3),
    "channels": st.dictionaries(st.sampled_from(["100", "101"]), st.integers(0, 255), max_size=2),
    "block": st.booleans(), "all_fade": st.booleans()})  # fmt: skip


@settings(max_examples=40, deadline=None)
@given(st.lists(st.lists(_look, min_size=1, max_size=2), min_size=1, max_size=6), st.integers(0, 5))
def test_fuzz_playing_in_order_leaves_the_tracked_state(looks, back_to):
    from rehearse.cues.looks import default_patch

    patch = default_patch()
    cues = [{"number": str(i + 1), "actions": acts} for i, acts in enumerate(looks)]
    table = track(parse_cues(cues), patch)
    p, outs = make(cues)
    p.start()
    try:
        touched: set[str] = set()
        for i, acts in enumerate(looks):
            p.go()
            frame = frame_after(p, outs)
            touched |= {name for a in acts for name, level in a.get("fixtures", {}).items() if level}
            if any(a.get("block") for a in acts):  # a block asserts every value the cue holds: those fixtures wake
                touched |= {n for n, _ in table[i] if n in patch}
            want = bytearray(512)
            for name in touched:  # a fixture wakes when a look first names it; the rest stay at zero
                state = {p_: t.value for (n, p_), t in table[i].items() if n == name}
                for ch, v in patch[name].channels_for(state).items():
                    want[ch - 1] = v
            for (n, ch), t in table[i].items():
                if n == "channels":
                    want[int(ch) - 1] = t.value
            assert frame == bytes(want), f"after cue {i + 1}"
        p.back()  # Back takes the last cue's look back; GO plays it again, to the same tracked state
        p.go()
        assert frame_after(p, outs) == bytes(want), "after Back and GO"
        # then GO TO an earlier cue: the outputs look as that cue does in sequence (what it had not set: home)
        j = back_to % len(looks)
        p.goto(str(j + 1), fire=True)  # every cue here has a look, which asserts the cue's tracked state
        frame = frame_after(p, outs)
        for name in touched:
            state = {p_: t.value for (n, p_), t in table[j].items() if n == name}
            fx = patch[name]
            got = {ch: frame[ch - 1] for ch in range(fx.address, fx.address + len(fx.layout.channels))}
            assert got == fx.channels_for(state), f"GO TO {j + 1}: {name}"
        for ch in ("100", "101"):
            assert frame[int(ch) - 1] == (table[j][("channels", ch)].value if ("channels", ch) in table[j] else 0)
    finally:
        p.close()
