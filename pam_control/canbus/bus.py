"""Opening a python-can bus with clear errors, frame construction and the time base.

python-can stamps received (and, on the ``virtual`` interface, sent) messages with
``time.time()``; the control loop runs on ``time.monotonic()``. :class:`Timebase`
converts one to the other with an offset measured once.
"""

from __future__ import annotations

import time
from typing import Any

import can

__all__ = ["INPROC", "UNIX", "CanBusError", "Timebase", "make_message", "open_bus"]

INPROC = "inproc"
"""Interface name of :class:`pam_control.canbus.inproc.InProcessBus`."""
UNIX = "pam_unix"
"""Interface name of :class:`pam_control.canbus.unixbus.UnixSocketBus` (cross-process)."""


class CanBusError(RuntimeError):
    """A CAN bus could not be opened; the message says which and why."""


_HINTS = {
    "socketcan": (
        "is the interface present and up? e.g. `sudo ip link set {ch} up type can bitrate 500000`, "
        "or for a virtual one `sudo modprobe vcan && sudo ip link add dev {ch} type vcan "
        "&& sudo ip link set {ch} up`"
    ),
    "virtual": "the virtual bus only connects Bus objects inside one process",
}


def open_bus(
    interface: str, channel: str | int, bitrate: int | None = None, **kw: Any
) -> can.BusABC:
    """Open a python-can bus, e.g. ``open_bus("virtual", "pam")`` or ``("socketcan", "can0")``.

    Parameters
    ----------
    interface
        python-can interface name (``virtual``, ``socketcan``, ``pcan``, ``kvaser``, ...), or
        ``inproc``: pam_control's in-process bus (:mod:`pam_control.canbus.inproc`), on which
        the fake rig's emulated modules answer in the sender's thread; ``pam_unix``: the
        machine-local cross-process bus (:mod:`pam_control.canbus.unixbus`).
    channel
        Channel name of that interface (``can0``, ``vcan0``, any string for ``virtual``).
    bitrate
        Bit rate in bit/s for adapters that set it (the protocol assumes >= 500 kbit/s).
        SocketCAN sets it with ``ip link``; it is not passed there.
    **kw
        Passed to :class:`can.Bus`. For ``virtual``, ``receive_own_messages`` defaults to
        False.

    Returns
    -------
    can.BusABC
        The open bus; the caller owns it and must ``shutdown()`` it.

    Raises
    ------
    ValueError
        Unknown interface name, empty channel or non-positive bitrate.
    CanBusError
        The interface's backend failed to open the channel (message includes the cause
        and a hint).
    """
    if interface == UNIX:
        from pam_control.canbus.unixbus import UnixSocketBus

        return UnixSocketBus(channel, **kw)  # no entry point needed (source checkouts)
    if interface == INPROC:
        if channel is None or (isinstance(channel, str) and not channel.strip()):
            raise ValueError(f"CAN channel must be a non-empty name, got {channel!r}")
        from pam_control.canbus.inproc import InProcessBus

        return InProcessBus(channel, **kw)
    if not isinstance(interface, str) or interface not in can.VALID_INTERFACES:
        raise ValueError(
            f"unknown CAN interface {interface!r}; valid: {', '.join(sorted(can.VALID_INTERFACES))}"
        )
    if channel is None or (isinstance(channel, str) and not channel.strip()):
        raise ValueError(f"CAN channel must be a non-empty name, got {channel!r}")
    if bitrate is not None:
        if isinstance(bitrate, bool) or not isinstance(bitrate, int) or bitrate <= 0:
            raise ValueError(f"CAN bitrate must be a positive int in bit/s, got {bitrate!r}")
        if interface not in ("socketcan", "virtual"):
            kw["bitrate"] = bitrate
    if interface == "virtual":
        kw.setdefault("receive_own_messages", False)
    try:
        return can.Bus(interface=interface, channel=channel, **kw)
    except (can.CanError, OSError, ImportError, ValueError, TypeError) as exc:
        hint = _HINTS.get(interface, "check the adapter, its driver and the channel name")
        raise CanBusError(
            f"cannot open CAN bus {interface}:{channel}: {type(exc).__name__}: {exc} "
            f"-- {hint.format(ch=channel)}"
        ) from exc


def make_message(
    arbitration_id: int, data: bytes = b"", is_remote: bool = False, dlc: int | None = None
) -> can.Message:
    """Build an 11-bit (CAN 2.0A) ``can.Message``; ``dlc`` is needed only for RTR frames."""
    if is_remote:
        return can.Message(
            arbitration_id=arbitration_id,
            is_extended_id=False,
            is_remote_frame=True,
            dlc=dlc if dlc is not None else 0,
        )
    return can.Message(arbitration_id=arbitration_id, data=data, is_extended_id=False)


class Timebase:
    """Convert python-can ``time.time()`` stamps to ``time.monotonic()``.

    ``offset = time.monotonic() - time.time()`` is measured once at construction (the
    wall-clock read bracketed by two monotonic reads, error < 1 us). If the wall clock is
    stepped (NTP) a converted stamp lands in the future or more than ``max_age_s`` in the
    past; the offset is then re-measured, ``resyncs`` is incremented and "now" is used.

    Parameters
    ----------
    max_age_s
        Oldest plausible age of a received frame, s.
    """

    def __init__(self, max_age_s: float = 1.0) -> None:
        self.max_age_s = max_age_s
        self.resyncs = 0
        self.offset = self._measure()

    @staticmethod
    def _measure() -> float:
        m0 = time.monotonic()
        w = time.time()
        m1 = time.monotonic()
        return 0.5 * (m0 + m1) - w

    def to_monotonic(self, timestamp: float | None, now: float | None = None) -> float:
        """Return the monotonic instant of a python-can ``timestamp`` (None/0 -> now).

        A stamp a few microseconds in the future (conversion error) is clamped to now.
        """
        if now is None:
            now = time.monotonic()
        if not timestamp:
            return now
        t = timestamp + self.offset
        if t > now:
            if t - now > 1e-3:
                self.offset = self._measure()
                self.resyncs += 1
            return now
        if now - t > self.max_age_s:
            self.offset = self._measure()
            self.resyncs += 1
            return now
        return t
