"""Old home of OSC out and OSC control in: the names now live in :mod:`rehearse.drivers.osc` (re-exported here).

Codec: :mod:`rehearse.drivers.osc.codec`; :class:`OscOut` and :class:`RefusalLimiter`: :mod:`rehearse.drivers.osc.transport`;
controller addresses and the control listener: :mod:`rehearse.drivers.osc.control`.
"""

from __future__ import annotations

from .osc.codec import OscDecodeError, OscError, decode_message, encode_message
from .osc.control import (
    REPLY_ADDRESS,
    ControlCommand,
    ControlPolicy,
    ControlRefused,
    ControlServer,
    GoGuard,
    eos,
    parse_control,
    qlab,
)
from .osc.transport import OscOut, RefusalLimiter

__all__ = ["REPLY_ADDRESS", "ControlCommand", "ControlPolicy", "ControlRefused", "ControlServer", "GoGuard",
           "OscDecodeError", "OscError", "OscOut", "RefusalLimiter", "decode_message", "encode_message", "eos",
           "parse_control", "qlab"]
