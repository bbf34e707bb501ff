"""Open Sound Control: one OSC 1.0 codec, stream framing, UDP and TCP transports, and what runs on them.

- :mod:`.codec`: messages and bundles to bytes and back, timetags (pure);
- :mod:`.framing`: SLIP (OSC 1.1) and size-prefix (OSC 1.0) framing on a stream (pure);
- :mod:`.transport`: :class:`OscOut` (UDP out) and :class:`OscReceiver` (UDP or TCP in);
- :mod:`.control`: QLab / Eos addresses and the ``/rehearse/...`` control listener;
- :mod:`.mocap`: the rehearse mocap scheme, frames and their counters (pure);
- :mod:`.presets`: other senders' mocap layouts (``config/mocap/*.toml``) (pure);
- :mod:`.receiver`: :class:`MocapReceiver`, mocap frames off the network.
"""

from __future__ import annotations

from .codec import (
    IMMEDIATELY,
    OscDecodeError,
    OscError,
    decode_message,
    decode_packet,
    encode_bundle,
    encode_message,
    timetag_to_unix,
    unix_to_timetag,
)
from .transport import OscOut, OscReceiver

__all__ = ["IMMEDIATELY", "OscDecodeError", "OscError", "OscOut", "OscReceiver", "decode_message", "decode_packet",
           "encode_bundle", "encode_message", "timetag_to_unix", "unix_to_timetag"]
