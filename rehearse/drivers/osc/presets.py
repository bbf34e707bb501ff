"""Other senders' mocap layouts over OSC (``config/mocap/NAME.toml``), read into rehearse frames (pure).

A preset describes how another sender lays out its frames (addresses, which
argument is what, how a frame begins and ends, the joint names): ``kinectv2``
(KinectV2-OSC, ``/bodies/{id}/joints/{joint} fff s``), ``osceleton``
(``/joint siiffffd``), ``natnet`` (NatNetThree2OSC, ``/frame/start``,
``/skeleton/bone ...``, ``/frame/end``) and ``rehearse`` (the scheme of
:mod:`rehearse.drivers.osc.mocap`).  :func:`load_preset` reads one,
:class:`PresetAssembler` turns its messages into the same
:class:`~drivers.osc.mocap.MocapFrame` objects, and :class:`PresetEncoder`
(:func:`encode_preset_frame` for one frame) is the simulated studio's sender.
"""

from __future__ import annotations

import functools
import math
import re
import struct
import tomllib
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .. import DriverError
from .codec import _pad, encode_message
from .mocap import ArrivalCounter, MocapFrame, MocapStats, _InOrder

_ARG_TYPES = {"i": int, "h": int, "f": float, "d": float, "s": str}


class PresetError(DriverError):
    """A mocap address preset that cannot be used (names the file and the key)."""


@dataclass(frozen=True)
class MessageSpec:
    """One kind of joint message of a preset: its address pattern and which argument holds what.

    ``address`` may hold ``{joint}`` and ``{body}`` placeholders (one path segment
    each); ``joint``/``body``/``time`` are argument indices (None: from the
    address, or absent); ``position`` the indices of x y z, ``quat`` of w x y z;
    ``constants`` arguments that must equal the given value (they tell apart
    messages with one address, e.g. NatNet's ``position`` and ``quat``);
    ``fill`` arguments a sender puts there that we ignore (used by the simulator).
    """

    address: str
    tags: tuple[str, ...]
    joint: int | None = None
    body: int | None = None
    time: int | None = None
    position: tuple[int, ...] = ()
    quat: tuple[int, ...] = ()
    constants: tuple[tuple[int, object], ...] = ()
    fill: tuple[tuple[int, object], ...] = ()

    @property
    def pattern(self) -> re.Pattern[str]:
        return _address_regex(self.address)


@functools.lru_cache(maxsize=64)
def _address_regex(address: str) -> re.Pattern[str]:
    rx = re.escape(address).replace(r"\{joint\}", "(?P<joint>[^/]+)").replace(r"\{body\}", "(?P<body>[^/]+)")
    return re.compile(rx + r"\Z")


@dataclass(frozen=True)
class Preset:
    """How one sender lays out mocap over OSC (loaded from ``config/mocap/NAME.toml``; see the files there).

    ``space``: ``"local"`` (translation and rotation of each joint in its
    parent's frame, as BVH channels) or ``"world"`` (positions only, in the
    sensor's frame: rotations are fitted later).  ``frames``: how the stream
    marks a frame: ``"rehearse"`` (our bundle scheme), ``"markers"`` (a start
    and an end message carrying the frame number), ``"timestamp"`` (every joint
    carries the capture time; a new time starts a frame) or ``"sequence"``
    (loose joint messages; a repeated joint or ``end_address`` ends a frame).
    ``joints`` maps stream joint names to skeleton joint names (``""`` = known,
    not used); empty with ``joint_ids = "order"`` means joint id ``id_base + k``
    is the skeleton's k-th joint.  ``axes`` (skeleton x y z from signed stream
    axes) and ``scale`` (skeleton units per stream unit, or "auto" = fit to the
    rig's bone lengths) are applied by the recorder, which keeps the raw stream.
    """

    name: str
    title: str
    space: str
    frames: str
    messages: tuple[MessageSpec, ...]
    joints: tuple[tuple[str, str], ...] = ()
    joint_ids: str = "names"
    id_base: int = 1
    start_address: str = ""
    end_address: str = ""
    frame_arg: int = 0
    time_scale: float = 1.0  # seconds per unit of a message's time argument
    ignore: tuple[str, ...] = ()
    axes: tuple[str, str, str] = ("x", "y", "z")
    scale: float | str = 1.0
    port: int = 9000
    path: str = ""

    def joint_map(self, skeleton_joints: Sequence[str]) -> dict[str, int | None]:
        """Stream joint name -> skeleton joint index (None: a stream joint we know and do not use)."""
        slot = {n: j for j, n in enumerate(skeleton_joints)}
        if self.joint_ids == "order":
            return {str(self.id_base + j): j for j in range(len(skeleton_joints))}
        out: dict[str, int | None] = {}
        for stream, target in self.joints:
            out[stream] = slot.get(target) if target else None
        if not any(v is not None for v in out.values()):
            raise PresetError(f"{self.path or self.name}: none of the preset's joints is in the skeleton "
                              f"(it maps to {', '.join(sorted({t for _, t in self.joints if t})[:6])}...)")
        return out

    def describe(self) -> dict:
        """What the recorder needs to turn the raw stream into a take (kept in the take log's header)."""
        out = {"preset": self.name, "space": self.space, "axes": list(self.axes), "scale": self.scale}
        if self.frames == "sequence":  # no frame number on the wire: the take is renumbered from its arrival times
            out["numbered"] = "arrival"
        return out


def _preset_error(path: str, key: str, expected: str) -> PresetError:
    return PresetError(f"{path}: {key}: expected {expected}")


def _ints(v: object, path: str, key: str, n: int | None = None) -> tuple[int, ...]:
    if not isinstance(v, list) or not all(isinstance(x, int) and not isinstance(x, bool) and x >= 0 for x in v) or (
            n is not None and len(v) != n):
        raise _preset_error(path, key, f"a list of {n or 'some'} argument indices")
    return tuple(v)


def _opt_int(d: dict, key: str, path: str) -> int | None:
    v = d.get(key)
    if v is None:
        return None
    if not isinstance(v, int) or isinstance(v, bool) or v < 0:
        raise _preset_error(path, key, "an argument index (0, 1, ...)")
    return v


def _arg_table(d: dict, key: str, path: str) -> tuple[tuple[int, object], ...]:
    v = d.get(key, {})
    if not isinstance(v, dict) or not all(k.isdigit() for k in v):
        raise _preset_error(path, key, "a table of argument index = value")
    return tuple(sorted((int(k), x) for k, x in v.items()))


def preset_from_toml(text: str, path: str = "<preset>") -> Preset:
    """Parse a preset file; :class:`PresetError` naming the file and key if it is not one."""
    try:
        d = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise PresetError(f"{path}: {exc}") from None
    known = {"name", "title", "space", "frames", "message", "joints", "joint_ids", "id_base", "start_address",
             "end_address", "frame_arg", "time_scale", "ignore", "axes", "scale", "port"}
    bad = sorted(set(d) - known)
    if bad:
        raise PresetError(f"{path}: unknown key {bad[0]!r} (known: {', '.join(sorted(known))})")
    name = d.get("name")
    if not isinstance(name, str) or not name:
        raise _preset_error(path, "name", "the preset's name as text")
    space, frames = d.get("space", "local"), d.get("frames", "markers")
    if space not in ("local", "world"):
        raise _preset_error(path, "space", '"local" or "world"')
    if frames not in ("rehearse", "markers", "timestamp", "sequence"):
        raise _preset_error(path, "frames", '"rehearse", "markers", "timestamp" or "sequence"')
    raw_msgs = d.get("message", [])
    if not isinstance(raw_msgs, list) or (frames != "rehearse" and not raw_msgs):
        raise _preset_error(path, "message", "one or more [[message]] tables")
    msgs = [_message_spec(m, f"message[{i}]", path) for i, m in enumerate(raw_msgs)]
    joints, joint_ids = _joint_naming(d, frames, path)
    axes, scale, ignore = _stream_shape(d, path)
    for key in ("start_address", "end_address"):
        if not isinstance(d.get(key, ""), str):
            raise _preset_error(path, key, "an OSC address")
    if frames == "markers" and not (d.get("start_address") and d.get("end_address")):
        raise _preset_error(path, "start_address", 'start_address and end_address (frames = "markers")')
    if frames == "timestamp" and any(m.time is None for m in msgs):
        raise _preset_error(path, "message.time", 'the time argument of every message (frames = "timestamp")')
    try:
        time_scale, port = float(d.get("time_scale", 1.0)), int(d.get("port", 9000))
        id_base, frame_arg = int(d.get("id_base", 1)), int(d.get("frame_arg", 0))
    except (TypeError, ValueError):
        raise PresetError(f"{path}: time_scale, port, id_base and frame_arg must be numbers") from None
    return Preset(name, str(d.get("title", name)), space, frames, tuple(msgs), tuple(joints.items()), joint_ids,
                  id_base, d.get("start_address", ""), d.get("end_address", ""), frame_arg, time_scale,
                  tuple(ignore), axes, scale, port, path)


def _message_spec(m: object, where: str, path: str) -> MessageSpec:
    """One ``[[message]]`` table (``where``: its place in the file) as a MessageSpec whose argument indices fit
    its type tags, with floats where the position and rotation are."""
    if not isinstance(m, dict) or not isinstance(m.get("address"), str) or not m["address"].startswith("/"):
        raise _preset_error(path, f"{where}.address", "an OSC address starting with '/'")
    tags = m.get("tags")
    tags = [tags] if isinstance(tags, str) else tags
    if not isinstance(tags, list) or not tags or not all(isinstance(t, str) and set(t) <= set(_ARG_TYPES)
                                                         for t in tags):
        raise _preset_error(path, f"{where}.tags", "type tags (from i h f d s), or a list of them")
    spec = MessageSpec(m["address"], tuple(tags), _opt_int(m, "joint", path), _opt_int(m, "body", path),
                       _opt_int(m, "time", path), _ints(m.get("position", []), path, f"{where}.position"),
                       _ints(m.get("quat", []), path, f"{where}.quat"), _arg_table(m, "constants", path),
                       _arg_table(m, "fill", path))
    if spec.position and len(spec.position) != 3 or spec.quat and len(spec.quat) != 4:
        raise _preset_error(path, where, "position as 3 indices (x y z) and quat as 4 (w x y z)")
    if spec.joint is None and "{joint}" not in spec.address:
        raise _preset_error(path, where, "a joint: an argument index (joint = N) or {joint} in the address")
    used = [*spec.position, *spec.quat, *(x for x in (spec.joint, spec.body, spec.time) if x is not None),
            *(k for k, _ in spec.constants)]
    for t in spec.tags:
        if any(u >= len(t) for u in used):
            raise _preset_error(path, f"{where}.tags", f"at least {max(used) + 1} arguments (got {t!r})")
        if any(t[u] not in "fd" for u in (*spec.position, *spec.quat)):
            raise _preset_error(path, f"{where}.tags", f"floats where position and quat are (got {t!r})")
    return spec


def _joint_naming(d: dict, frames: str, path: str) -> tuple[dict[str, str], str]:
    """The preset's ``[joints]`` table (stream joint -> skeleton joint) and how the stream names joints
    (``joint_ids``: "names" or "order")."""
    joints = d.get("joints", {})
    if not isinstance(joints, dict) or not all(isinstance(v, str) for v in joints.values()):
        raise _preset_error(path, "joints", "a table of stream joint = skeleton joint (text)")
    joint_ids = d.get("joint_ids", "names")
    if joint_ids not in ("names", "order") or (joint_ids == "names" and frames != "rehearse" and not joints):
        raise _preset_error(path, "joint_ids", '"order", or "names" with a [joints] table')
    return joints, joint_ids


def _stream_shape(d: dict, path: str) -> tuple[tuple[str, str, str], float | str, list[str]]:
    """The preset's stream ``axes`` (three signed), ``scale`` (skeleton units per stream unit, or "auto") and
    the address patterns it ``ignore``s."""
    axes = d.get("axes", ["x", "y", "z"])
    if not isinstance(axes, list) or len(axes) != 3 or sorted(a.lstrip("-") for a in axes if isinstance(a, str)) != [
            "x", "y", "z"]:
        raise _preset_error(path, "axes", 'three signed stream axes, e.g. ["x", "-y", "z"]')
    scale = d.get("scale", 1.0)
    if not (scale == "auto" or isinstance(scale, (int, float)) and not isinstance(scale, bool) and scale > 0):
        raise _preset_error(path, "scale", 'a positive number of skeleton units per stream unit, or "auto"')
    ignore = d.get("ignore", [])
    if not isinstance(ignore, list) or not all(isinstance(a, str) for a in ignore):
        raise _preset_error(path, "ignore", "a list of OSC address patterns")
    return (axes[0], axes[1], axes[2]), scale, ignore


def load_preset(spec: str, directory: str | Path) -> Preset:
    """The preset ``spec``: a name in ``directory`` (``kinectv2``, ``osceleton``, ``natnet``, ``rehearse``)
    or the path of a TOML file.

    The caller names the folder (rehearse passes :data:`rehearse.config.MOCAP_PRESETS`, the shipped
    ``config/mocap/``) because drivers import nothing of rehearse and so cannot know where it is installed.
    """
    folder = Path(directory)
    path = Path(spec) if spec.endswith(".toml") else folder / f"{spec}.toml"
    try:
        text = path.read_text(encoding="utf-8")
    except OSError:
        names = sorted(p.stem for p in folder.glob("*.toml"))
        raise PresetError(f"no mocap preset {spec!r} (have: {', '.join(names) or 'none'}; or give a .toml path)") from None
    return preset_from_toml(text, str(path))


class PresetAssembler(_InOrder):
    """Frames from a preset's stream (pure; no I/O), counted like :class:`FrameAssembler`.

    ``frame_time`` (s) numbers frames of streams that carry no frame number
    (``"sequence"``: from arrival times, see :class:`ArrivalCounter`;
    ``"timestamp"``: from the time argument).  Only the first body / user seen is recorded; others are counted.
    Positions and quaternions are the raw stream values (quaternions reordered
    to w x y z), in the skeleton's joint order; joints the stream does not give
    hold NaN.
    """

    def __init__(self, preset: Preset, joints: Sequence[str], frame_time: float) -> None:
        if preset.frames == "rehearse":
            raise ValueError("the rehearse scheme is read by FrameAssembler")
        if not frame_time > 0:
            raise ValueError(f"frame time must be positive, got {frame_time}")
        self.preset = preset
        self.joints = tuple(joints)
        self.frame_time = float(frame_time)
        self._map = preset.joint_map(self.joints)
        self.mapped = np.zeros(len(self.joints), bool)
        self.mapped[[j for j in self._map.values() if j is not None]] = True
        self._n_mapped = int(self.mapped.sum())
        self._need = 3 if preset.space == "local" else 1  # bit 1 position, bit 2 rotation
        self.stats = MocapStats()
        self._by_address: dict[str, list[MessageSpec]] = {}
        self._patterns = [m for m in preset.messages if "{" in m.address]
        for m in preset.messages:
            if "{" not in m.address:
                self._by_address.setdefault(m.address, []).append(m)
        self._ignore = [_address_regex(a) for a in preset.ignore]
        self._end = _address_regex(preset.end_address) if preset.end_address else None
        self._body: object = None
        self._last_index: int | None = None
        self._arrivals = ArrivalCounter(self.frame_time)
        # [index, source_time, receive_time, values J x 7, bits J, time key, joints complete so far]
        self._cur: list | None = None

    def _open(self, index: int, receive_time: float, key: object = None) -> None:
        # plain lists while a frame fills (a numpy write per message costs more than the decode); one array at close
        self._cur = [index, math.nan, receive_time, [None] * len(self.joints), [0] * len(self.joints), key, 0]

    def _close(self, out: list[MocapFrame]) -> None:
        cur, self._cur = self._cur, None
        if cur is None:
            return
        index, src, rcv, slots, bit_list, _, _ = cur
        vals = np.full((len(self.joints), 7), np.nan, dtype=np.float32)
        for j, v in enumerate(slots):
            if v is not None:
                vals[j] = v
        present = np.array(bit_list, np.uint8) == self._need
        self._admit(out, index, rcv, src, vals, present, bool(present[self.mapped].all()))

    def _complete(self) -> bool:
        cur = self._cur
        return cur is not None and cur[6] == self._n_mapped

    def _spec(self, address: str, tags: str, args: list) -> tuple[MessageSpec | None, dict, bool]:
        """The message spec for a message, its address fields, and whether the address is ours at all."""
        cands = self._by_address.get(address)
        fields: dict = {}
        if cands is None:
            for m in self._patterns:
                hit = m.pattern.match(address)
                if hit:
                    cands, fields = [m], hit.groupdict()
                    break
        if not cands:
            return None, fields, False
        for m in cands:
            if tags in m.tags:
                for k, v in m.constants:
                    if args[k] != v:
                        break
                else:
                    return m, fields, True
        return None, fields, True

    def feed(self, data: bytes, receive_time: float, out: list[MocapFrame]) -> None:
        """Decode one packet received at ``receive_time``; append the frames it completes to ``out``."""
        st, p = self.stats, self.preset
        msgs = self._decode(data, receive_time)
        if msgs is None:
            return
        for _tt, address, tags, args in msgs:
            st.messages += 1
            if address in (p.start_address, p.end_address):
                self._frame_marker(address, tags, args, receive_time, out)
                continue
            spec, fields, ours = self._spec(address, tags, args)
            if spec is None:
                self._unmatched(address, fields, ours, out)
                continue
            j = self._joint(spec, fields, args)
            if j is None or not self._frame_for(spec, args, j, receive_time, out):
                continue
            self._store(spec, args, j)
            if p.frames in ("timestamp", "sequence") and self._complete():
                self._close(out)

    def _frame_marker(self, address: str, tags: str, args: list, receive_time: float, out: list[MocapFrame]) -> None:
        """A ``start_address`` message (its frame number opens a frame) or an ``end_address`` one (it closes)."""
        p = self.preset
        if address == p.start_address:
            if tags[p.frame_arg:p.frame_arg + 1] not in ("i", "h"):
                self.stats.bad_arguments += 1
                return
            self._close(out)
            self._open(int(args[p.frame_arg]), receive_time)
            return
        self._close(out)

    def _unmatched(self, address: str, fields: dict, ours: bool, out: list[MocapFrame]) -> None:
        """A message no spec takes: the end of our body's frame, wrong arguments, ignored, or counted unknown."""
        st = self.stats
        if self._end is not None and self._end.match(address):
            if fields.get("body", self._body) == self._body:
                self._close(out)
        elif ours:
            st.bad_arguments += 1
        elif not any(rx.match(address) for rx in self._ignore):
            st.unknown_address += 1

    def _joint(self, spec: MessageSpec, fields: dict, args: list) -> int | None:
        """The skeleton joint a message is about; None when it is another body's (counted), a joint the
        preset does not know (counted) or one the skeleton does without."""
        st = self.stats
        body = fields.get("body") if spec.body is None else args[spec.body]
        if self._body is None:
            self._body = body
        elif body != self._body:
            st.other_body += 1
            return None
        name = fields["joint"] if spec.joint is None else str(args[spec.joint])
        if name not in self._map:
            st.unknown_joint += 1
            return None
        return self._map[name]

    def _frame_for(self, spec: MessageSpec, args: list, j: int, receive_time: float, out: list[MocapFrame]) -> bool:
        """Make sure the frame joint ``j``'s message belongs to is open: by its time argument (``timestamp``), by
        arrival (``sequence``: a joint that comes round again begins a new frame), or the one the markers opened;
        False (counted) when there is none for it."""
        p, st, cur = self.preset, self.stats, self._cur
        if p.frames == "timestamp":
            assert spec.time is not None  # preset_from_toml requires it of every message (frames = "timestamp")
            key = args[spec.time]
            if not (isinstance(key, (int, float)) and abs(key * p.time_scale) < 1e9):  # also NaN, inf
                st.bad_arguments += 1
                return False
            if cur is not None and cur[5] != key:
                self._close(out)
                cur = None
            if cur is None:
                self._open(int(round(key * p.time_scale / self.frame_time)), receive_time, key)
        elif p.frames == "sequence":
            if cur is not None and cur[4][j]:
                self._close(out)  # the joint came round again: a new frame began
                cur = None
            if cur is None:
                index, delays = self._arrivals.number(receive_time)
                self._open(index, receive_time)
                st.dropped -= delays
        elif cur is None:
            st.bad_arguments += 1  # a joint outside /frame/start ... /frame/end
            return False
        return True

    def _store(self, spec: MessageSpec, args: list, j: int) -> None:
        """Joint ``j``'s position and/or rotation from the message into the open frame."""
        cur = self._cur
        assert cur is not None  # _frame_for opened it
        slot = cur[3][j]
        if slot is None:
            slot = cur[3][j] = [math.nan] * 7
        before = cur[4][j]
        if spec.position:
            slot[0], slot[1], slot[2] = args[spec.position[0]], args[spec.position[1]], args[spec.position[2]]
            cur[4][j] = before | 1
        if spec.quat:
            q = spec.quat
            slot[3], slot[4], slot[5], slot[6] = args[q[0]], args[q[1]], args[q[2]], args[q[3]]
            cur[4][j] |= 2
        if before != self._need and cur[4][j] == self._need:
            cur[6] += 1  # joints complete so far

    def flush(self, out: list[MocapFrame]) -> None:
        """Deliver a frame still being filled (end of stream); frames held outside the window are rejected."""
        self._close(out)
        self._release_held()


_PACK = {"i": "i", "h": "q", "f": "f", "d": "d"}  # big-endian struct codes of the fixed-size tags a preset uses
_Slot = tuple[int, str, int, bool]  # an argument filled each frame: its slot, kind "p"/"q"/"t", component, an int tag
_Compiled = tuple[int, bool, bytes, struct.Struct, list[object], tuple[_Slot, ...]]


class PresetEncoder:
    """The packets a sender using ``preset`` sends for each frame of ``stream_names`` (the simulated studio's
    encoder), compiled once: a frame is then one :mod:`struct` pack per message.

    Why compiled: NatNet sends one message per bone and value kind (62 for a 31-joint rig, 7,440 a second at
    120 Hz); encoding each from its argument list cost 0.6 ms a frame, and a simulated sender sharing a
    starved test process with the receiver fell behind its 120 Hz clock.  Everything of a message but its
    position, rotation and time arguments is the same every frame (address, type tags, joint, body,
    constants, fill), so it is encoded here once.  ``body`` names the body / user every message is about.
    """

    def __init__(self, preset: Preset, stream_names: Sequence[str], body: object = 1) -> None:
        if preset.frames == "rehearse":
            raise ValueError("the rehearse scheme is encoded by encode_frame_bundle")
        self.preset = preset
        self.joints = len(stream_names)
        # per message, in send order: (joint row, quaternion needed, head bytes, struct of the arguments,
        # argument template, the arguments filled each frame)
        self._messages: list[_Compiled] = []
        for j, name in enumerate(stream_names):
            for spec in preset.messages:
                self._messages.append(self._compile(spec, j, name, body))
        self._end = preset.end_address.replace("{body}", str(body))
        # without a start marker the end marker carries no frame number: the same bytes every frame
        self._end_message = encode_message(self._end, ["Open", "High"], "ss") if self._end else b""

    def _compile(self, spec: MessageSpec, j: int, name: str, body: object) -> _Compiled:
        tags = spec.tags[0]
        vals: dict[int, object] = dict(spec.fill)
        vals.update(spec.constants)
        if spec.joint is not None:
            vals[spec.joint] = int(name) if tags[spec.joint] in "ih" else name
        if spec.body is not None:
            vals[spec.body] = body
        slots = {i: ("p", c) for c, i in enumerate(spec.position)}
        slots.update({i: ("q", c) for c, i in enumerate(spec.quat)})
        if spec.time is not None:
            slots[spec.time] = ("t", 0)
        fmt: list[str] = [">"]
        template: list[object] = []
        fill: list[_Slot] = []
        for i, t in enumerate(tags):
            if i in slots:
                kind, c = slots[i]
                fmt.append(_PACK[t])
                fill.append((len(template), kind, c, t in "ih"))
                template.append(0)
                continue
            v = _ARG_TYPES[t](vals.get(i, 0 if t != "s" else ""))
            if t == "s":  # a constant string: its padded bytes, as encode_message writes them
                b = _pad(str(v).encode("utf-8"))
                fmt.append(f"{len(b)}s")
                v = b
            else:
                fmt.append(_PACK[t])
            template.append(v)
        address = spec.address.replace("{joint}", name).replace("{body}", str(body))
        head = _pad(address.encode("utf-8")) + _pad(("," + tags).encode("ascii"))
        return j, bool(spec.quat), head, struct.Struct("".join(fmt)), template, tuple(fill)

    def frame(self, index: int, positions: np.ndarray, quats: np.ndarray | None = None,
              capture_time: float = 0.0) -> list[bytes]:
        """Frame ``index``'s packets: ``positions`` (J x 3) and ``quats`` (J x 4, w x y z; None for a
        positions-only stream, whose rotation messages are then not sent) in the stream's units;
        ``capture_time`` (s) feeds a time argument."""
        p = self.preset
        pkts: list[bytes] = []
        if p.start_address:
            pkts.append(encode_message(p.start_address, [index], "i"))
        pos = np.asarray(positions, np.float64).tolist()
        rot = None if quats is None else np.asarray(quats, np.float64).tolist()
        t = capture_time / p.time_scale
        for j, needs_rot, head, st, template, fill in self._messages:
            if needs_rot and rot is None:
                continue
            args = list(template)
            for slot, kind, c, whole in fill:
                if kind == "p":
                    args[slot] = pos[j][c]
                elif kind == "q" and rot is not None:  # (rot is None only when rotation messages are skipped)
                    args[slot] = rot[j][c]
                elif kind == "t":
                    args[slot] = int(t) if whole else t
            pkts.append(head + st.pack(*args))
        if self._end:
            pkts.append(encode_message(self._end, [index], "i") if p.start_address else self._end_message)
        return pkts


def encode_preset_frame(preset: Preset, index: int, stream_names: Sequence[str], positions: np.ndarray,
                        quats: np.ndarray | None = None, capture_time: float = 0.0, body: object = 1) -> list[bytes]:
    """The packets a sender using ``preset`` sends for one frame (see :class:`PresetEncoder`, which a sender of
    many frames keeps).

    ``positions`` (J x 3) and ``quats`` (J x 4, w x y z) are stream values for
    ``stream_names``; ``capture_time`` (s) feeds a time argument.  Bodies: ``body``.
    """
    return PresetEncoder(preset, stream_names, body).frame(index, positions, quats, capture_time)


__all__ = ["MessageSpec", "Preset", "PresetAssembler", "PresetEncoder", "PresetError", "encode_preset_frame",
           "load_preset", "preset_from_toml"]
