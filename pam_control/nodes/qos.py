"""QoS profiles, the steady clock, steady timers and time stamps of the pam_control nodes."""

from __future__ import annotations

import inspect
from collections.abc import Callable
from typing import Any

from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

#: Hot-path topics (joint_states, pressure_command): the newest sample is all that matters.
QOS_CONTROL = QoSProfile(
    history=HistoryPolicy.KEEP_LAST, depth=1, reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
)
#: Reference windows and state topics: a few samples of slack for slower subscribers.
QOS_STREAM = QoSProfile(
    history=HistoryPolicy.KEEP_LAST, depth=10, reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
)
#: Trajectories from a planner: the last one is kept for late joiners.
QOS_LATCHED = QoSProfile(
    history=HistoryPolicy.KEEP_LAST, depth=1, reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.TRANSIENT_LOCAL,
)

STEADY = ClockType.STEADY_TIME


def steady_clock() -> Clock:
    """Return the steady clock that times the 200 Hz loop (never jumps, unlike ROS time)."""
    return Clock(clock_type=STEADY)


_NO_ARGUMENTS = inspect.Signature()


def timer_callback(callback: Callable[[], Any]) -> Callable[[], Any]:
    """Return ``callback`` as a function whose signature rclpy need not work out per call.

    Every rclpy executor (the Python ones' ``_take_timer`` and the EventsExecutor) calls
    ``inspect.signature`` on a timer's callback at *every* call, to see whether it takes a
    ``TimerInfo``: about 11 µs for a bound method on a 2-vCPU VM, 1.7 µs for a function whose
    ``__signature__`` is already set (returned as it is). The returned function takes no
    argument (no ``TimerInfo``) and calls ``callback()``.
    """
    def call() -> Any:
        return callback()

    call.__signature__ = _NO_ARGUMENTS  # type: ignore[attr-defined]
    call.__name__ = call.__qualname__ = getattr(callback, "__name__", "timer_callback")
    return call


def steady_timer(node: Node, period: float, callback: Callable[[], Any],
                 autostart: bool = True) -> Any:
    """Create a timer of ``period`` [s] on the steady clock calling ``callback()``.

    ``autostart=False`` creates it cancelled (``reset()`` starts it).
    """
    timer = node.create_timer(period, timer_callback(callback), clock=steady_clock())
    if not autostart:
        timer.cancel()
    return timer


def stamp_to_ns(stamp: Any) -> int:
    """``builtin_interfaces/Time`` -> integer nanoseconds."""
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def set_stamp(stamp: Any, ns: int) -> None:
    """Integer nanoseconds -> ``builtin_interfaces/Time`` ``stamp``, in place."""
    stamp.sec, stamp.nanosec = divmod(ns, 1_000_000_000)


def now_ns(node: Node) -> int:
    """Return the node's ROS clock (system time unless use_sim_time) in nanoseconds."""
    return node.get_clock().now().nanoseconds
