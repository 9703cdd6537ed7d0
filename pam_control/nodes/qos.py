"""QoS profiles, the steady clock and time stamps of the pam_control nodes."""

from __future__ import annotations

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


def stamp_to_ns(stamp: Any) -> int:
    """``builtin_interfaces/Time`` -> integer nanoseconds."""
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def set_stamp(stamp: Any, ns: int) -> None:
    """Integer nanoseconds -> ``builtin_interfaces/Time`` ``stamp``, in place."""
    stamp.sec, stamp.nanosec = divmod(ns, 1_000_000_000)


def now_ns(node: Node) -> int:
    """Return the node's ROS clock (system time unless use_sim_time) in nanoseconds."""
    return node.get_clock().now().nanoseconds
