"""Old home of mocap over OSC: the names now live in :mod:`rehearse.drivers.osc` (re-exported here).

The codec is :mod:`rehearse.drivers.osc.codec`, framing :mod:`rehearse.drivers.osc.framing`, the scheme and frames
:mod:`rehearse.drivers.osc.mocap`, presets :mod:`rehearse.drivers.osc.presets`, URLs and sockets
:mod:`rehearse.drivers.osc.transport`, the receiver :mod:`rehearse.drivers.osc.receiver`.  Only
:func:`encode_message` keeps its old signature here: ``(address, tags, *args)``.
"""

from __future__ import annotations

from .osc import codec as _codec
from .osc.codec import (
    BUNDLE_TAG,
    IMMEDIATELY,
    NTP_UNIX_OFFSET,
    decode_packet,
    encode_bundle,
    timetag_to_unix,
    unix_to_timetag,
)
from .osc.codec import OscDecodeError as OscMocapDecodeError
from .osc.framing import (
    MAX_DATAGRAM,
    SLIP_END,
    SLIP_ESC,
    SLIP_ESC_END,
    SLIP_ESC_ESC,
    LengthPrefixDecoder,
    SlipDecoder,
    StreamDecoder,
    slip_encode,
)
from .osc.mocap import (
    FRAME_ADDRESS,
    JOINT_ADDRESS,
    RESTART_CONFIRM,
    WINDOW_AHEAD_S,
    WINDOW_BEHIND_S,
    WINDOW_MIN_FRAMES,
    ArrivalCounter,
    FrameAssembler,
    MocapFrame,
    MocapStats,
    encode_frame_bundle,
    joint_messages,
)
from .osc.presets import (
    MessageSpec,
    Preset,
    PresetAssembler,
    PresetError,
    encode_preset_frame,
    load_preset,
    preset_from_toml,
)
from .osc.receiver import MocapReceiver
from .osc.transport import RefusalLimiter, parse_osc_url, parse_source_url, parse_url_options, read_stream


def encode_message(address: str, tags: str, *args: object) -> bytes:
    """One OSC 1.0 message with explicit type ``tags`` (without the comma): the old signature of
    :func:`drivers.osc.codec.encode_message` ``(address, args, tags)``."""
    return _codec.encode_message(address, args, tags)


__all__ = ["BUNDLE_TAG", "FRAME_ADDRESS", "IMMEDIATELY", "JOINT_ADDRESS", "MAX_DATAGRAM", "NTP_UNIX_OFFSET",
           "RESTART_CONFIRM", "SLIP_END", "SLIP_ESC", "SLIP_ESC_END", "SLIP_ESC_ESC", "WINDOW_AHEAD_S",
           "WINDOW_BEHIND_S", "WINDOW_MIN_FRAMES", "ArrivalCounter", "FrameAssembler", "LengthPrefixDecoder",
           "MessageSpec", "MocapFrame", "MocapReceiver", "MocapStats", "OscMocapDecodeError", "Preset",
           "PresetAssembler", "PresetError", "RefusalLimiter", "SlipDecoder", "StreamDecoder", "decode_packet",
           "encode_bundle", "encode_frame_bundle", "encode_message", "encode_preset_frame", "joint_messages",
           "load_preset", "parse_osc_url", "parse_source_url", "parse_url_options", "preset_from_toml",
           "read_stream", "slip_encode", "timetag_to_unix", "unix_to_timetag"]
