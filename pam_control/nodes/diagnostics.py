"""``/diagnostics`` reporting of the pam_control nodes (REP 107 style) and a log throttle."""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from typing import Any

import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.node import Node

from pam_control.nodes.qos import QOS_STREAM, steady_timer

# As ints (the message constants are ``bytes``, which ``bytes([level])`` cannot take).
OK = int.from_bytes(DiagnosticStatus.OK, "little")
WARN = int.from_bytes(DiagnosticStatus.WARN, "little")
ERROR = int.from_bytes(DiagnosticStatus.ERROR, "little")
STALE = int.from_bytes(DiagnosticStatus.STALE, "little")
LEVELS: dict[str, int] = {"OK": OK, "WARN": WARN, "ERROR": ERROR, "STALE": STALE}
"""Level by name, for statuses computed by the pure core."""


class Diagnostics:
    """Publishes this node's status on ``/diagnostics`` (REP 107 style).

    ``fill()`` is called for each periodic report and returns ``(level, message, values)``.
    :meth:`fault` logs a fault once per distinct message, counts it and publishes at once, so
    nothing is lost between two periodic reports.
    """

    def __init__(
        self,
        node: Node,
        fill: Callable[[], tuple[int, str, dict[str, Any]]],
        hardware_id: str = "",
        period: float = 1.0,
    ) -> None:
        self._node = node
        self._fill = fill
        self._hardware_id = hardware_id
        self._pub = node.create_publisher(DiagnosticArray, "/diagnostics", QOS_STREAM)
        ns = node.get_namespace().strip("/")
        self.name = f"{ns}/{node.get_name()}" if ns else node.get_name()
        self.fault_counts: dict[str, int] = {}
        self._last_fault: str | None = None
        # steady_timer calls ``_periodic()`` with no argument (a TimerInfo would land in
        # ``override``)
        self._timer = steady_timer(node, period, self._periodic)

    def fault(self, key: str, message: str, level: int = ERROR) -> None:
        """Count a fault under ``key``, log it (once per distinct message) and publish now."""
        self.fault_counts[key] = self.fault_counts.get(key, 0) + 1
        if message != self._last_fault:
            # One call site per severity: rclpy refuses a second severity from the same line.
            if level >= ERROR:
                self._node.get_logger().error(message)
            else:
                self._node.get_logger().warning(message)
            self._last_fault = message
        self.publish(override=(level, message))

    def clear_last_fault(self) -> None:
        """Forget the last logged fault, so that a recurrence is logged again."""
        self._last_fault = None

    def _periodic(self) -> None:
        self.publish()

    def publish(self, override: tuple[int, str] | None = None) -> None:
        """Publish the current status; ``override`` raises level and message if worse."""
        if not rclpy.ok(context=self._node.context):
            return
        level, message, values = self._fill()
        if override is not None and override[0] >= level:
            level, message = override
        status = DiagnosticStatus(
            level=bytes([level]), name=self.name, message=message,
            hardware_id=self._hardware_id)
        status.values = [KeyValue(key=str(k), value=_fmt(v)) for k, v in values.items()]
        status.values += [KeyValue(key=f"faults.{k}", value=str(v))
                          for k, v in sorted(self.fault_counts.items())]
        array = DiagnosticArray(status=[status])
        array.header.stamp = self._node.get_clock().now().to_msg()
        try:
            self._pub.publish(array)
        except Exception:  # noqa: BLE001 - context may be going down under us
            pass


def _fmt(value: Any) -> str:
    if isinstance(value, float):
        return f"{value:.6g}"
    return str(value)


class Throttle:
    """Let an event through at most once per ``period`` seconds of steady time, per key.

    Used to keep per-sample faults (a dead sensor at 200 Hz) from flooding the log and
    ``/diagnostics``: the caller counts every event and reports only when this says so.
    """

    def __init__(self, period: float = 1.0) -> None:
        self.period = period
        self._next: dict[str, float] = {}

    def __call__(self, key: str) -> bool:
        """Return True (and start a new quiet period) if ``key`` may be reported now."""
        now = time.monotonic()
        if now < self._next.get(key, -math.inf):
            return False
        self._next[key] = now + self.period
        return True

    def reset(self) -> None:
        """Let the next event of every key through."""
        self._next.clear()
