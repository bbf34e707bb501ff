"""Strict BVH reading and exact writing.

The hierarchy is read as a token stream (names are the rest of their line, so
``JOINT Left Arm`` and ``mixamorig:Hips`` survive).  The motion section is read as
whitespace-separated numbers: frames may be split over lines, but a frame never
starts in the middle of a line.  Every problem is a :class:`BVHError` whose
message names file, line and column and what was expected.  Nothing is
allocated from the declared ``Frames:`` count: arrays are sized from the data
that is actually there.

Bounds (a file beyond them is a :class:`BVHError` at the field, before any work is
sized from it): ``Frame Time`` finite and within :data:`MIN_FRAME_TIME` ..
:data:`MAX_FRAME_TIME` seconds (10,000 .. 0.1 fps); at most :data:`MAX_JOINTS`
joints nested at most :data:`MAX_DEPTH` deep; at most :data:`MAX_VALUES` motion
values (frames x channels, declared or present: 800 MB as float64, an hour at
120 fps of a 230-channel rig).

Writing uses ``repr`` (shortest round-trip) formatting, so read -> write -> read
gives bit-identical values; ``precision=`` trades exactness for size.
"""

from __future__ import annotations

import re
from collections.abc import Iterable
from dataclasses import dataclass
from functools import cache
from itertools import chain
from pathlib import Path

import numpy as np

from ..errors import RehearseError
from .skeleton import CANONICAL_CHANNEL, EndSite, Motion, Skeleton

__all__ = ["BVHError", "read_bvh", "parse_bvh", "write_bvh", "format_bvh", "MIN_FRAME_TIME", "MAX_FRAME_TIME",
           "MAX_JOINTS", "MAX_DEPTH", "MAX_VALUES"]

MIN_FRAME_TIME = 1e-4  # seconds (10,000 fps): faster than any capture system
MAX_FRAME_TIME = 10.0  # seconds (0.1 fps): slower is not motion, and resampling it would explode
MAX_JOINTS = 100_000  # real rigs have tens to hundreds; this keeps a hostile hierarchy's cost bounded
MAX_DEPTH = 200  # deeper than any real rig; stops a hostile file from exhausting the stack
MAX_VALUES = 100_000_000  # frames x channels; 800 MB as float64


class BVHError(RehearseError, ValueError):
    """A BVH file that cannot be read as written; ``line``/``column`` are 1-based (0 if unknown)."""

    def __init__(self, message: str, path: str = "<bvh>", line: int = 0, column: int = 0) -> None:
        self.path, self.line, self.column, self.reason = path, line, column, message
        super().__init__(f"{path}:{line}:{column}: {message}")


_TOKEN = re.compile(r"[{}]|[^\s{}]+")
_SPACE = re.compile(r"\s*")
_NEWLINE = re.compile(r"\r\n|\r|\n")
# one way to split any digit run (\d+\.?\d* had many: a long run that fails at its end took quadratic time)
_NUMBER = re.compile(r"[+-]?(?:\d+(?:\.\d*)?|\.\d+)(?:[eE][+-]?\d+)?\Z")
_INT = re.compile(r"[+]?\d+\Z")
_NAME = re.compile(r"[ \t]*([^\r\n{]*)")
# bytes a motion section may contain; anything else (nan, inf, 1_0, letters) is refused up front
_MOTION_BYTES = b"0123456789+-.eE \t\r\n\x0b\x0c"
_BAD_MOTION_BYTE = re.compile(rb"[^0-9+\-.eE \t\r\n\x0b\x0c]")


def _skip_space(text: str, pos: int) -> int:
    """Offset of the first non-space character at or after ``pos`` (``len(text)`` at the end)."""
    m = _SPACE.match(text, pos)
    assert m is not None  # \s* matches the empty string, so it matches at any offset
    return m.end()


class _Scanner:
    """Tokens of the hierarchy with their positions; ``text`` is the file decoded as latin-1 (1 char = 1 byte)."""

    def __init__(self, text: str, path: str) -> None:
        self.text, self.path, self.pos = text, path, 0

    def where(self, pos: int) -> tuple[int, int]:
        """1-based line and column of offset ``pos`` (computed on demand: only errors and the data start ask)."""
        newlines = list(_NEWLINE.finditer(self.text, 0, pos))
        # a CR at pos-1 followed by LF at pos is one newline that has not ended yet
        line_start = newlines[-1].end() if newlines else 0
        if newlines and newlines[-1].group() == "\r" and self.text[pos: pos + 1] == "\n":
            newlines.pop()
            line_start = newlines[-1].end() if newlines else 0
        return len(newlines) + 1, pos - line_start + 1

    def line_start(self, pos: int) -> int:
        """Offset of the start of the line holding ``pos``."""
        return pos - self.where(pos)[1] + 1

    def error(self, message: str, pos: int | None = None) -> BVHError:
        line, col = self.where(self.pos if pos is None else pos)
        return BVHError(message, self.path, line, col)

    def next(self, expected: str) -> tuple[str, int]:
        """The next token and its offset; at end of file, an error saying what was ``expected``."""
        self.pos = _skip_space(self.text, self.pos)
        m = _TOKEN.match(self.text, self.pos)
        if m is None:
            raise self.error(f"unexpected end of file, expected {expected}")
        self.pos = m.end()
        return m.group(), m.start()

    def peek(self) -> str:
        m = _TOKEN.match(self.text, _skip_space(self.text, self.pos))
        return m.group() if m else ""

    def expect(self, word: str) -> int:
        tok, at = self.next(repr(word))
        if tok.lower() != word.lower():
            raise self.error(f"expected {word!r}, found {_show(tok)}", at)
        return at

    def number(self, what: str) -> float:
        tok, at = self.next(what)
        if not _NUMBER.match(tok):
            raise self.error(f"expected {what}, found {_show(tok)}", at)
        value = float(tok)
        if not np.isfinite(value):
            raise self.error(f"{what} is out of range: {_show(tok)}", at)
        return value

    def integer(self, what: str) -> int:
        tok, at = self.next(what)
        if not _INT.match(tok):
            raise self.error(f"expected {what} (a whole number), found {_show(tok)}", at)
        if len(tok) > 18:  # also keeps int() clear of Python's 4300-digit conversion limit
            raise self.error(f"{what} is too large: {_show(tok)}", at)
        return int(tok)

    def name(self, keyword: str) -> str:
        """The rest of the line after JOINT/ROOT: names may contain spaces and colons."""
        m = _NAME.match(self.text, self.pos)
        assert m is not None  # every part of _NAME may match empty, so it matches anywhere
        start, end = m.start(1), m.end(1)
        raw = m.group(1).strip()
        if not raw:
            raise self.error(f"expected a joint name after {keyword}", start)
        self.pos = end
        try:  # names were decoded as latin-1 to keep byte offsets; most files are UTF-8
            return raw.encode("latin-1").decode("utf-8")
        except UnicodeDecodeError:
            return raw

    def label(self, words: tuple[str, ...]) -> int:
        """A header label such as ``Frames:`` or ``Frame Time:``, however the colon is spaced."""
        want = " ".join(words) + ":"
        first_at = -1
        for i, w in enumerate(words):
            tok, at = self.next(repr(want))
            first_at = at if i == 0 else first_at
            last = i == len(words) - 1
            base, colon, rest = tok.partition(":")
            if base.lower() != w.lower() or (colon and not last):
                raise self.error(f"expected {want!r}, found {_show(tok)}", at)
            if last:
                if colon:
                    if rest:  # "Frames:12" - push the number back
                        self.pos = at + len(base) + 1
                    return first_at
                self.expect(":")
        return first_at


def _show(tok: str) -> str:
    return repr(tok if len(tok) <= 40 else tok[:37] + "...")


def parse_bvh(data: bytes | str, path: str = "<bvh>", *, lenient: bool = False) -> Motion:
    """Parse BVH text (bytes or str) into a :class:`Motion`; ``path`` only names the source in errors.

    ``lenient`` keeps the complete frames when ``Frames:`` disagrees with the data
    (or the last frame is cut short) and records a warning instead of raising.
    """
    raw = data.encode("utf-8") if isinstance(data, str) else bytes(data)
    text = raw.decode("latin-1")
    sc = _Scanner(text, path)
    tok, at = sc.next("'HIERARCHY'")
    if tok.lower().lstrip("\ufeff\xef\xbb\xbf") != "hierarchy":
        raise sc.error(f"expected 'HIERARCHY' at the start of the file, found {_show(tok)}", at)
    skeleton = _HierarchyReader(sc).skeleton()
    n_chan = skeleton.channel_count
    declared, declared_at, frame_time = _motion_header(sc, n_chan)
    values, warnings = _read_frames(raw, sc, n_chan, declared, declared_at, lenient)
    return Motion(skeleton, frame_time, values, tuple(warnings), path)


class _HierarchyReader:
    """The joints of a HIERARCHY section, read from ``sc`` up to and including the ``MOTION`` keyword."""

    def __init__(self, sc: _Scanner) -> None:
        self.sc = sc
        self.names: list[str] = []
        self.parents: list[int] = []
        self.offsets: list[tuple[float, float, float]] = []
        self.channels: list[tuple[str, ...]] = []
        self.end_sites: list[EndSite] = []

    def skeleton(self) -> Skeleton:
        """Every ROOT up to ``MOTION`` as a :class:`Skeleton` (refused if it has no joint or no channel)."""
        sc = self.sc
        while True:
            tok, at = sc.next("'ROOT' or 'MOTION'")
            low = tok.lower()
            if low == "root":
                self.joint(-1, "ROOT")
            elif low == "motion":
                break
            else:
                raise sc.error(f"expected 'ROOT' or 'MOTION', found {_show(tok)}", at)
        if not self.names:
            raise sc.error("expected at least one ROOT before MOTION", at)
        # End Sites in joint order: a file may list one before its parent's other children,
        # which the writer puts after them; sorting keeps read -> write -> read identical
        self.end_sites.sort(key=lambda e: e.parent)
        skeleton = Skeleton(tuple(self.names), tuple(self.parents), np.array(self.offsets, dtype=np.float64),
                            tuple(self.channels), tuple(self.end_sites))
        if skeleton.channel_count == 0:
            raise sc.error("the hierarchy declares no CHANNELS, so the motion has nothing to hold", at)
        return skeleton

    def offset(self) -> tuple[float, float, float]:
        sc = self.sc
        sc.expect("OFFSET")
        return (sc.number("an OFFSET x value"), sc.number("an OFFSET y value"), sc.number("an OFFSET z value"))

    def joint(self, parent: int, keyword: str, depth: int = 0) -> None:
        """One JOINT (or ROOT) after its keyword: name, offset, channels, then its children up to its ``}``."""
        sc = self.sc
        if depth > MAX_DEPTH:
            raise sc.error(f"joints nested more than {MAX_DEPTH} deep")
        if len(self.names) >= MAX_JOINTS:
            raise sc.error(f"more than {MAX_JOINTS:,} joints (this reader's bound)")
        name = sc.name(keyword)
        sc.expect("{")
        index = len(self.names)
        self.names.append(name)
        self.parents.append(parent)
        self.offsets.append(self.offset())
        self.channels.append(self.joint_channels(name) if sc.peek().lower() == "channels" else ())
        while True:
            tok, at = sc.next(f"'JOINT', 'End Site' or '}}' closing joint {name!r}")
            low = tok.lower()
            if tok == "}":
                return
            if low == "joint":
                self.joint(index, "JOINT", depth + 1)
            elif low in ("end", "endsite"):
                self.end_site(index, low)
            else:
                raise sc.error(f"expected 'JOINT', 'End Site' or '}}' in joint {name!r}, found {_show(tok)}", at)

    def joint_channels(self, name: str) -> tuple[str, ...]:
        """``CHANNELS n name...`` of joint ``name``: at most 6, canonical spelling, none twice."""
        sc = self.sc
        sc.next("'CHANNELS'")
        n_at = sc.pos
        n = sc.integer("the channel count after CHANNELS")
        if n > 6:
            raise sc.error(f"a joint has at most 6 channels, CHANNELS declares {n}", n_at)
        got: list[str] = []
        for _ in range(n):
            ctok, cat = sc.next("a channel name (Xposition ... Zrotation)")
            canon = CANONICAL_CHANNEL.get(ctok.lower())
            if canon is None:
                raise sc.error(f"expected a channel name (Xposition ... Zrotation), found {_show(ctok)}", cat)
            if canon in got:
                raise sc.error(f"channel {canon} listed twice for joint {name!r}", cat)
            got.append(canon)
        return tuple(got)

    def end_site(self, parent: int, keyword: str) -> None:
        """An End Site of joint ``parent`` after its keyword (``end``, then ``Site``; or ``endsite``)."""
        sc = self.sc
        if keyword == "end":
            stok, sat = sc.next("'Site'")
            if stok.lower() != "site":
                raise sc.error(f"expected 'Site' after 'End', found {_show(stok)}", sat)
        sc.expect("{")
        self.end_sites.append(EndSite(parent, self.offset()))
        sc.expect("}")


def _motion_header(sc: _Scanner, n_chan: int) -> tuple[int, int, float]:
    """``Frames:`` and ``Frame Time:`` after MOTION: the declared frame count, the offset where it is, and the
    frame time (s), each refused beyond this reader's bounds."""
    sc.label(("Frames",))
    f_at = sc.pos
    declared = sc.integer("the frame count after 'Frames:'")
    if declared * n_chan > MAX_VALUES:
        raise sc.error(f"'Frames:' declares {declared} frames x {n_chan} channels, more than the "
                       f"{MAX_VALUES:,} values this reader takes", _skip_space(sc.text, f_at))
    sc.label(("Frame", "Time"))
    ft_at = _skip_space(sc.text, sc.pos)
    frame_time = sc.number("the frame time in seconds after 'Frame Time:'")
    if frame_time <= 0:
        raise sc.error(f"Frame Time must be positive, found {frame_time!r}", ft_at)
    if not MIN_FRAME_TIME <= frame_time <= MAX_FRAME_TIME:
        raise sc.error(f"Frame Time must be between {MIN_FRAME_TIME:g} and {MAX_FRAME_TIME:g} seconds "
                       f"({1 / MAX_FRAME_TIME:g} .. {1 / MIN_FRAME_TIME:,.0f} fps), found {frame_time!r}", ft_at)
    return declared, f_at, frame_time


def _read_frames(
    raw: bytes, sc: _Scanner, n_chan: int, declared: int, declared_at: int, lenient: bool
) -> tuple[np.ndarray, list[str]]:
    """The motion section as frames x channels; only the values present are ever allocated."""
    start = sc.pos
    body = raw[start:]
    _refuse_bad_bytes(body, sc, start)
    # a value takes at least 2 bytes with its separator, so only a body this long can hold too many; it is
    # counted (a few MB at a time) and refused before the split makes its lists (~50 bytes a value)
    if len(body) >= 2 * MAX_VALUES and _count_tokens(body) > MAX_VALUES:
        line, col = sc.where(start + len(body) - len(body.lstrip()))  # at the first value
        raise BVHError(f"the motion section holds more than the {MAX_VALUES:,} values this reader takes",
                       sc.path, line, col)
    tokens = _MotionTokens(raw, sc, body)
    flat = tokens.numbers()
    problem = _frame_problem(tokens, n_chan, declared, declared_at)
    if problem is None:
        return flat.reshape(tokens.total // n_chan, n_chan), []
    if not lenient:
        raise BVHError(problem.message, sc.path, problem.line, problem.column)
    warning = f"{sc.path}:{problem.line}:{problem.column}: {problem.message}; {problem.kept}"
    return flat[: problem.keep * n_chan].reshape(problem.keep, n_chan), [warning]


def _refuse_bad_bytes(body: bytes, sc: _Scanner, start: int) -> None:
    """A :class:`BVHError` at the first token of the motion section ``body`` (at offset ``start``) holding a
    byte no number has (nan, inf, 1_0, letters); checked on the bytes at once, before any split."""
    if not body.translate(None, _MOTION_BYTES):
        return
    m = _BAD_MOTION_BYTE.search(body)
    assert m is not None  # translate() left a byte outside _MOTION_BYTES, which this pattern finds
    at = m.start()
    while at > 0 and body[at - 1: at] not in b" \t\r\n\x0b\x0c":
        at -= 1  # point at the start of the offending token, not at its bad byte
    line, col = sc.where(start + at)
    token = re.match(rb"\S*", body[at:])
    assert token is not None  # \S* matches the empty string
    word = (token.group() or body[at: at + 1]).decode("latin-1")
    hint = "NaN and infinity are not allowed" if word.lower().lstrip("+-")[:3] in ("nan", "inf") else ""
    raise BVHError(f"expected a number, found {_show(word)}" + (f" ({hint})" if hint else ""), sc.path, line, col)


class _MotionTokens:
    """The motion section split into lines and whitespace-separated tokens, with counts per line so a value's
    number in the section can be placed at its line and column (only errors ask)."""

    def __init__(self, raw: bytes, sc: _Scanner, body: bytes) -> None:
        self.raw, self.sc, self.start = raw, sc, sc.pos
        self.first_line, _ = sc.where(self.start)
        self.lines = body.splitlines()
        self.per_line = [ln.split() for ln in self.lines]
        self.counts = np.fromiter(map(len, self.per_line), dtype=np.int64, count=len(self.per_line))
        self.total = int(self.counts.sum())
        self.ends = np.cumsum(self.counts)  # tokens up to and including line i

    def numbers(self) -> np.ndarray:
        """Every token as a float64 (flat); a :class:`BVHError` at the first that is not a finite number."""
        try:
            flat = np.fromiter(map(float, chain.from_iterable(self.per_line)), dtype=np.float64, count=self.total)
        except ValueError:
            for k, tok in enumerate(chain.from_iterable(self.per_line)):
                if not _NUMBER.match(tok.decode("latin-1")):
                    line, col = self.locate(k)
                    raise BVHError(f"expected a number, found {_show(tok.decode('latin-1'))}", self.sc.path,
                                   line, col) from None
            raise
        bad = np.flatnonzero(~np.isfinite(flat))
        if bad.size:
            line, col = self.locate(int(bad[0]))
            raise BVHError("value out of range (NaN and infinity are not allowed)", self.sc.path, line, col)
        return flat

    def locate(self, k: int) -> tuple[int, int]:
        """Line and column of value number k of the motion section (k == total: end of data)."""
        if self.total == 0:
            return self.sc.where(len(self.raw))
        if k >= self.total:
            i = int(np.flatnonzero(self.counts)[-1])
            return self.first_line + i, len(self.lines[i].rstrip()) + 1
        i = int(np.searchsorted(self.ends, k, side="right"))
        within = k - (int(self.ends[i - 1]) if i else 0)
        m = list(re.finditer(rb"\S+", self.lines[i]))[within]
        col = m.start() + 1 + (self.start - self.sc.line_start(self.start) if i == 0 else 0)
        return self.first_line + i, col


@dataclass(frozen=True)
class _FrameProblem:
    """Frames that do not add up: the ``keep`` complete frames a lenient read keeps, the message and where it
    is (1-based), and what the lenient warning says was kept."""

    keep: int
    message: str
    line: int
    column: int
    kept: str


def _frame_problem(tok: _MotionTokens, n_chan: int, declared: int, declared_at: int) -> _FrameProblem | None:
    """The first way the values fail to make ``declared`` whole frames of ``n_chan``, None if they do: a frame
    not starting a line, a frame cut short at the end, or a count other than ``Frames:`` declares."""
    complete = tok.total // n_chan

    def at_value(keep: int, message: str, k: int) -> _FrameProblem:
        line, col = tok.locate(k)
        kept = f"kept {keep} complete frames (Frames: at line {tok.sc.where(declared_at)[0]})"
        return _FrameProblem(keep, message, line, col, kept)

    # A frame must start at the start of a line: this catches a frame with too few
    # values in the middle of the file, which would otherwise shift every later value.
    if complete:
        boundaries = np.arange(n_chan, complete * n_chan, n_chan, dtype=np.int64)
        line_of = np.minimum(np.searchsorted(tok.ends, boundaries), len(tok.ends) - 1)
        aligned = tok.ends[line_of] == boundaries
        if not aligned.all():
            k = int(np.argmin(aligned))  # frame k+1 starts mid-line
            return _odd_line(tok, n_chan) or at_value(
                k + 1, f"frame {k + 1} does not start at the start of a line: a frame before it has "
                       f"too few or too many values (expected {n_chan})", int(boundaries[k]))
    if tok.total % n_chan:
        return at_value(complete, f"frame {complete} has only {tok.total % n_chan} of {n_chan} values "
                                  f"(the file ends in the middle of a frame)", tok.total)
    if complete != declared:
        message = f"'Frames:' declares {declared} frames but the data holds {complete}"
        return at_value(complete, message, tok.total if complete < declared else declared * n_chan)
    return None


def _odd_line(tok: _MotionTokens, n_chan: int) -> _FrameProblem | None:
    """When the section holds one frame per line, the first line with another count of values (so the message
    names that line, not the frame after it that starts mid-line); None when the lines are not one frame each."""
    counts = tok.counts
    nz = counts[counts > 0]
    if not (nz.size and np.median(nz) == n_chan):
        return None
    i = int(np.flatnonzero((counts != n_chan) & (counts > 0))[0])
    frame = int(tok.ends[i - 1] // n_chan) if i else 0
    message = f"frame {frame} has {int(counts[i])} values, expected {n_chan} (one per channel)"
    return _FrameProblem(frame, message, tok.first_line + i, len(tok.lines[i].rstrip()) + 1,
                         f"kept the {frame} frames before it")


def _count_tokens(body: bytes, block: int = 1 << 24) -> int:
    """Whitespace-separated tokens in ``body``, counted in blocks (a few bytes of memory per byte of a block)."""
    space = np.zeros(256, dtype=bool)
    space[list(b" \t\r\n\x0b\x0c")] = True
    count, before = 0, True  # a token starts where a non-space follows a space (or the start)
    for lo in range(0, len(body), block):
        ws = space[np.frombuffer(body, np.uint8, min(block, len(body) - lo), lo)]
        count += int(np.count_nonzero(~ws[1:] & ws[:-1])) + int(before and not ws[0])
        before = bool(ws[-1])
    return count


def read_bvh(path: str | Path, *, lenient: bool = False) -> Motion:
    """Read a BVH file as a :class:`Motion`: channel values in the file's units (offsets, positions) and
    degrees (rotations), ``frame_time`` in seconds.  Raises :class:`BVHError` naming file, line and column on bad
    input; ``lenient`` keeps the complete frames when ``Frames:`` disagrees with the data."""
    p = Path(path)
    try:
        data = p.read_bytes()
    except OSError as exc:
        raise BVHError(f"cannot read: {exc.strerror or exc}", str(p)) from None
    return parse_bvh(data, str(p), lenient=lenient)


def _fmt(x: float, precision: int | None) -> str:
    if precision is None:
        return repr(float(x))
    s = f"{x:.{precision}f}"
    if "." in s:
        s = s.rstrip("0").rstrip(".")
    return "0" if s in ("-0", "") else s


def _hierarchy_lines(sk: Skeleton, precision: int | None) -> Iterable[str]:
    kids: dict[int, list[int]] = {}
    for j, p in enumerate(sk.parents):
        kids.setdefault(p, []).append(j)
    ends: dict[int, list[EndSite]] = {}
    for e in sk.end_sites:
        ends.setdefault(e.parent, []).append(e)

    def off(v: Iterable[float]) -> str:
        return " ".join(_fmt(x, precision) for x in v)

    def joint(j: int, depth: int) -> Iterable[str]:
        pad = "\t" * depth
        yield f"{pad}{'ROOT' if sk.parents[j] < 0 else 'JOINT'} {sk.names[j]}"
        yield f"{pad}{{"
        yield f"{pad}\tOFFSET {off(sk.offsets[j])}"
        if sk.channels[j]:
            yield f"{pad}\tCHANNELS {len(sk.channels[j])} {' '.join(sk.channels[j])}"
        for c in kids.get(j, []):
            yield from joint(c, depth + 1)
        for e in ends.get(j, []):
            yield f"{pad}\tEnd Site"
            yield f"{pad}\t{{"
            yield f"{pad}\t\tOFFSET {off(e.offset)}"
            yield f"{pad}\t}}"
        yield f"{pad}}}"

    yield "HIERARCHY"
    for r in kids.get(-1, []):
        yield from joint(r, 0)


@cache
def _digit_table(digits: int, leading_zeros: bool) -> np.ndarray:
    """8 bytes per number 0 .. 10**digits - 1: its decimal digits right-aligned in bytes 1..digits
    (byte 0 free for a sign), unshown leading zeros as 0 bytes (dropped when the text is packed)."""
    n = np.arange(10**digits)
    t = np.zeros((n.size, 8), np.uint8)
    for i in range(digits):
        p10 = 10 ** (digits - 1 - i)
        d = (n // p10) % 10 + ord("0")
        t[:, 1 + i] = d if leading_zeros else np.where((n >= p10) | (p10 == 1), d, 0)
    return t


def format_frames(values: np.ndarray, decimals: int = 5) -> bytes:
    """Frame rows of a BVH MOTION section: ``values`` (frames x channels) with exactly ``decimals`` (0-6)
    decimals, one space between values, LF after each row; ASCII, ``"%.{decimals}f"``'s layout.

    Vectorised over every value at once: each value's bytes come from digit tables by two
    8-byte gathers (sign slot and integer digits; point, decimals, separator), and the unused
    bytes are dropped; no per-value Python formatting, for the long many-dancer shows
    synthesis writes.  Each value reads back within half a unit of the last decimal (a tie
    may round the other way than printf's exact binary rounding); ``-0`` prints as ``0``.  ValueError for values that are not finite or 1e7 and beyond.
    """
    v = np.asarray(values, dtype=np.float64)
    if v.ndim != 2 or not 0 <= decimals <= 6:
        raise ValueError(f"frame values must be frames x channels with 0-6 decimals, got {v.shape}, {decimals}")
    if v.size == 0:
        return b"\n" * v.shape[0]
    if not (np.isfinite(v).all() and np.abs(v).max() < 1e7):
        raise ValueError("frame values must be finite and below 1e7 in magnitude")
    # blocks of frames: the temporaries (16 bytes a value) stay in cache and are reused, rather than tens of
    # MB faulted in fresh for a long take (0.11 s against 0.15-0.3 s for 21,000 frames x 132 channels)
    return b"".join(_formatted(v[i:i + _FRAME_BLOCK], decimals) for i in range(0, v.shape[0], _FRAME_BLOCK))


_FRAME_BLOCK = 512


def _formatted(v: np.ndarray, decimals: int) -> bytes:
    """:func:`format_frames` of one block of frames (checked already)."""
    a = np.abs(v).ravel()
    scale = 10**decimals
    q = np.floor(a * scale + 0.5).astype(np.int64)  # |value| in last-decimal units
    ip, fp = np.divmod(q, scale)
    k = len(str(int(ip.max())))  # integer digits of the widest value (<= 7)
    # each value is two 8-byte words gathered whole (one load and store each, not eight): the integer
    # part (sign slot, digits) and the fraction (point, decimals, separator)
    out = np.empty((a.size, 2), np.uint64)
    out[:, 0] = _digit_table(k, False).view(np.uint64).ravel()[ip]
    out[:, 1] = _fraction_table(decimals).view(np.uint64).ravel()[fp]
    b = out.view(np.uint8).reshape(a.size, 16)
    b[(v.ravel() < 0) & (q > 0), 0] = ord("-")
    b.reshape(v.shape[0], v.shape[1], 16)[:, -1, 9 + decimals] = ord("\n")
    flat = b.ravel()
    return flat[flat != 0].tobytes()


@cache
def _fraction_table(decimals: int) -> np.ndarray:
    """8 bytes per fraction 0 .. 10**decimals - 1: the point and the decimals with their leading zeros (0 bytes
    for 0 decimals), a space, then 0 bytes (0 bytes are dropped when the text is packed)."""
    t = np.zeros((10**decimals, 8), np.uint8)
    if decimals:
        t[:, 0] = ord(".")
        t[:, 1: 1 + decimals] = _digit_table(decimals, True)[:, 1: 1 + decimals]
    t[:, 1 + decimals] = ord(" ")
    return t


def format_bvh(motion: Motion, precision: int | None = None) -> str:
    """BVH text of ``motion``; ``precision`` = decimals (None: shortest exact round-trip)."""
    sk = motion.skeleton
    out = list(_hierarchy_lines(sk, precision))
    out += ["MOTION", f"Frames: {motion.frame_count}", f"Frame Time: {motion.frame_time!r}"]
    if precision is None:
        out += [" ".join(map(repr, row)) for row in motion.values.tolist()]
    else:
        out += [" ".join(_fmt(x, precision) for x in row) for row in np.round(motion.values, precision).tolist()]
    return "\n".join(out) + "\n"


def write_bvh(motion: Motion, path: str | Path, precision: int | None = None) -> None:
    """Write ``motion`` to ``path`` as BVH (LF line endings, tabs), its values as they are (file units, degrees);
    ``precision`` decimals, None for the shortest text that reads back exactly.  See :func:`format_bvh`."""
    Path(path).write_text(format_bvh(motion, precision), encoding="utf-8", newline="\n")
