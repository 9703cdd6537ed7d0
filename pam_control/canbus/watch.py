"""Heartbeat consumer and NMT start of one CAN module, for a driver (pure: no ROS)."""

from __future__ import annotations

import math
import time
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    import can

    from pam_control.canbus.codec import CanConfig

__all__ = ["ModuleWatch"]

class ModuleWatch:
    """Heartbeat consumer and NMT start of one CAN module, for a driver node (no ROS calls).

    Feed every received frame to :meth:`handle`; call :meth:`start` on activation and
    :meth:`check` periodically. A module that reports a state other than operational after
    our NMT start (it rebooted: CiA 301 modules boot into pre-operational) is started again.

    Parameters
    ----------
    cfg
        Protocol configuration.
    node_id
        CANopen node id of the module.
    timeout_s
        Heartbeat consumer time [s]: the module is lost when silent for longer.
    """

    def __init__(self, cfg: CanConfig, node_id: int, timeout_s: float) -> None:
        from pam_control.canbus.client import HeartbeatMonitor

        self.cfg = cfg
        self.node_id = node_id
        self.monitor = HeartbeatMonitor(timeout_s)
        self.handle = self.monitor.handle
        self.started_at = math.inf
        self.restarts = 0
        self.lost = False

    def start(self, bus: can.BusABC) -> None:
        """Send NMT start to the module (raises ``can.CanError`` if the bus fails)."""
        from pam_control.canbus.client import send_nmt
        from pam_control.canbus.codec import NMT_START

        self.started_at = time.monotonic()
        send_nmt(bus, self.cfg, NMT_START, self.node_id)

    def stop_watching(self) -> None:
        """Forget the start (inactive drivers do not supervise the module)."""
        self.started_at = math.inf
        self.lost = False

    @property
    def state(self) -> int | None:
        """Last NMT state the module reported (``STATE_*``), None if never heard."""
        return self.monitor.state(self.node_id)

    def check(self, bus: can.BusABC) -> str | None:
        """Return a fault message if the module is lost or had to be restarted, else None."""
        from pam_control.canbus.codec import STATE_OPERATIONAL

        now = time.monotonic()
        if now < self.started_at:
            return None
        last = self.monitor.last_seen(self.node_id)
        since = self.started_at if last is None or last < self.started_at else last
        self.lost = now - since > self.monitor.timeout_s
        if self.lost:
            return (f"CAN node {self.node_id:#x}: no heartbeat for {now - since:.2f} s "
                    f"(timeout {self.monitor.timeout_s:.2f} s)")
        state = self.state
        if last is not None and last > self.started_at and state != STATE_OPERATIONAL:
            self.start(bus)
            self.restarts += 1
            return f"CAN node {self.node_id:#x} reported NMT state {state:#04x}: started again"
        return None
