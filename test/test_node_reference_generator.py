"""reference_generator in-process: window timing and content, start/stop, external input."""

from __future__ import annotations

import math

import numpy as np
import pytest
from pam_test_utils import spin_for, spin_until

NS = "/h6ref"
T_NS = 25_000_000  # point_spacing
JOINT = "pam_joint"


class Harness:
    """The generator plus a listener node that records windows with their arrival time."""

    def __init__(self, ctx, overrides=()) -> None:
        from diagnostic_msgs.msg import DiagnosticArray
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.node import Node
        from rclpy.parameter import Parameter
        from std_srvs.srv import Trigger
        from trajectory_msgs.msg import JointTrajectory

        from pam_control.nodes.qos import QOS_LATCHED, QOS_STREAM
        from pam_control.nodes.reference_generator import ReferenceGenerator

        self.node = ReferenceGenerator(
            context=ctx, namespace=NS,
            parameter_overrides=[Parameter(k, value=v) for k, v in overrides])
        self.listener = Node("listener", context=ctx, namespace=NS)
        self.executor = SingleThreadedExecutor(context=ctx)
        self.executor.add_node(self.node)
        self.executor.add_node(self.listener)
        self.windows: list = []
        self.diags: list = []
        self.listener.create_subscription(JointTrajectory, "reference", self._on_window,
                                          QOS_STREAM)
        self.listener.create_subscription(DiagnosticArray, "/diagnostics", self._on_diag,
                                          QOS_STREAM)
        self.traj_pub = self.listener.create_publisher(JointTrajectory, "trajectory",
                                                       QOS_LATCHED)
        self.Trigger = Trigger
        self.clients = {name: self.listener.create_client(Trigger, f"reference_generator/{name}")
                        for name in ("start", "stop")}
        assert spin_until(self.executor, lambda: self.node._pub.get_subscription_count() > 0
                          and self.traj_pub.get_subscription_count() > 0, 5.0)

    def _on_window(self, msg) -> None:
        self.windows.append((self.listener.get_clock().now().nanoseconds, msg))

    def _on_diag(self, msg) -> None:
        self.diags += [s for s in msg.status if s.name.endswith("reference_generator")]

    def collect(self, n: int, timeout: float = 3.0) -> list:
        start = len(self.windows)
        assert spin_until(self.executor, lambda: len(self.windows) >= start + n, timeout)
        return self.windows[start:]

    def call(self, name: str):
        future = self.clients[name].call_async(self.Trigger.Request())
        assert spin_until(self.executor, future.done, 3.0)
        return future.result()

    def close(self) -> None:
        self.node.destroy_node()
        self.listener.destroy_node()
        self.executor.shutdown()


def window_arrays(msg) -> tuple[int, np.ndarray, np.ndarray, np.ndarray]:
    from pam_control.nodes.qos import stamp_to_ns

    t0 = stamp_to_ns(msg.header.stamp)
    tfs = np.array([p.time_from_start.sec * 10**9 + p.time_from_start.nanosec
                    for p in msg.points])
    pos = np.array([p.positions[0] for p in msg.points])
    vel = np.array([p.velocities[0] for p in msg.points])
    return t0, tfs, pos, vel


@pytest.fixture
def sine(ros_context):
    h = Harness(ros_context, [("trajectory", "sine"), ("amplitude", 0.3), ("frequency", 1.0),
                              ("phase", 0.2)])
    yield h
    h.close()


def test_window_timing_and_content(sine: Harness) -> None:
    got = sine.collect(6)
    origin = sine.node.origin_ns
    t0s = []
    for arrival, msg in got:
        t0, tfs, pos, vel = window_arrays(msg)
        assert list(msg.joint_names) == [JOINT]
        assert len(msg.points) == 21  # 0.5 s / 25 ms + 1
        assert np.array_equal(tfs, np.arange(21) * T_NS)
        assert (t0 - origin) % T_NS == 0  # on the trajectory's grid
        assert t0 <= arrival < t0 + T_NS + 100_000_000  # from the publish time, rounded down
        t = (t0 - origin) * 1e-9 + tfs * 1e-9
        w = 2 * math.pi
        assert pos == pytest.approx(0.3 * np.sin(w * t + 0.2), abs=1e-12)
        assert vel == pytest.approx(0.3 * w * np.cos(w * t + 0.2), abs=1e-12)
        t0s.append(t0)
    gaps = np.diff(t0s[1:])  # the first window is published at start, off the timer
    assert np.all(gaps % T_NS == 0) and np.median(gaps) == 200_000_000  # 5 Hz


def test_mixed_sine_default_is_the_papers(ros_context) -> None:
    h = Harness(ros_context)
    try:
        (_, msg), = h.collect(1)
        t0, tfs, pos, _ = window_arrays(msg)
        t = (t0 - h.node.origin_ns) * 1e-9 + tfs * 1e-9
        deg = math.pi / 180.0
        expected = 20 * deg * np.sin(2 * math.pi * 0.5 * t) + 12.8 * deg * np.sin(math.pi * 0.5 * t)
        assert pos == pytest.approx(expected, abs=1e-12)
    finally:
        h.close()


def test_stop_holds_and_start_restarts(sine: Harness) -> None:
    sine.collect(2)
    res = sine.call("stop")
    assert res.success, res.message
    assert sine.node.state == "stopped"
    hold = sine.node.current_position_deg() * math.pi / 180.0
    for _, msg in sine.collect(3):
        _, _, pos, vel = window_arrays(msg)
        assert np.all(pos == pos[0]) and pos[0] == pytest.approx(hold) and np.all(vel == 0.0)
    res = sine.call("start")
    assert res.success and "blending" in res.message
    assert sine.node.state == "running"
    (arrival, msg), = sine.collect(1)
    t0, tfs, pos, _ = window_arrays(msg)
    origin = sine.node.origin_ns
    assert t0 >= origin and (t0 - origin) % T_NS == 0  # the grid restarts at t = 0
    traj = sine.node.trajectory
    deg = math.pi / 180
    assert traj(0.0) * deg == pytest.approx(hold)  # blends from the held position
    assert pos == pytest.approx(traj.position((t0 - origin) * 1e-9 + tfs * 1e-9) * deg)
    assert traj(1.0) * deg == pytest.approx(0.3 * math.sin(2 * math.pi + 0.2))


def test_parameter_changes_apply_on_next_start(sine: Harness) -> None:
    from rclpy.parameter import Parameter

    res = sine.node.set_parameters([Parameter("horizon", value=0.02)])[0]
    assert not res.successful and "horizon" in res.reason
    assert sine.node.get_parameter("horizon").value == 0.5
    res = sine.node.set_parameters([Parameter("frequency", value=2.0)])[0]
    assert res.successful
    assert sine.node.trajectory.frequency == 1.0  # still the running one
    sine.call("start")
    assert sine.node.trajectory.frequency == 2.0
    res = sine.node.set_parameters([Parameter("horizon", value=0.3)])[0]
    assert res.successful
    (_, msg), = sine.collect(1)
    assert len(msg.points) == 13  # 0.3 s / 25 ms + 1


def test_external_trajectory(sine: Harness) -> None:
    from builtin_interfaces.msg import Duration
    from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

    msg = JointTrajectory()
    msg.joint_names = [JOINT]  # zero stamp: starts now
    for t_ms, p in ((0, 0.0), (100, 0.2), (200, -0.1)):
        msg.points.append(JointTrajectoryPoint(
            positions=[p], time_from_start=Duration(sec=0, nanosec=t_ms * 1_000_000)))
    sine.traj_pub.publish(msg)
    assert spin_until(sine.executor, lambda: sine.node.state == "external", 2.0)
    origin = sine.node.origin_ns
    (_, win), = sine.collect(1)
    t0, tfs, pos, _ = window_arrays(win)
    t = (t0 - origin) * 1e-9 + tfs * 1e-9
    assert pos == pytest.approx(np.interp(t, [0.0, 0.1, 0.2], [0.0, 0.2, -0.1]), abs=1e-12)
    assert pos[-1] == pytest.approx(-0.1)  # holds the last point after the end
    # with velocities: a Hermite spline through the points
    for point, v in zip(msg.points, (0.0, 1.0, 0.0), strict=True):
        point.velocities = [v]
    sine.traj_pub.publish(msg)
    assert spin_until(sine.executor, lambda: sine.node.trajectories_accepted == 2, 2.0)
    traj = sine.node.trajectory
    assert traj(0.1) == pytest.approx(0.2 * 180 / math.pi)
    assert float(traj.velocity(0.1)) == pytest.approx(180 / math.pi)
    # wrong joint: rejected with a WARN, the current one kept
    msg.joint_names = ["elbow"]
    sine.traj_pub.publish(msg)
    assert spin_until(sine.executor, lambda: sine.node.trajectories_rejected == 1, 2.0)
    assert sine.node.trajectory is traj
    assert spin_until(sine.executor, lambda: any(
        d.level == bytes([1]) and "rejected" in d.message for d in sine.diags), 2.0)


def test_no_autostart_publishes_nothing_until_start(ros_context) -> None:
    h = Harness(ros_context, [("autostart", False)])
    try:
        spin_for(h.executor, 0.1)
        assert h.windows == [] and h.node.state == "idle"
        res = h.call("stop")
        assert not res.success and "not started" in res.message
        assert h.call("start").success
        h.collect(2)
    finally:
        h.close()
