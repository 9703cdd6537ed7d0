"""CAN side of the PAM joint: frame codec, bus helpers, client helpers, module emulators.

Nothing in this sub-package imports rclpy. The protocol (CiA 301 / CiA 401 style) is
documented in ``msg_docs/can_protocol.md``.
"""

from pam_control.canbus.bus import CanBusError, Timebase, make_message, open_bus
from pam_control.canbus.client import (
    AdcClient,
    AdcReading,
    HeartbeatMonitor,
    ValveClient,
    drain,
    send_nmt,
)
from pam_control.canbus.codec import CanConfig, CodecError, FrameDecoder

__all__ = [
    "AdcClient",
    "AdcReading",
    "CanBusError",
    "CanConfig",
    "CodecError",
    "FrameDecoder",
    "HeartbeatMonitor",
    "Timebase",
    "ValveClient",
    "drain",
    "make_message",
    "open_bus",
    "send_nmt",
]
