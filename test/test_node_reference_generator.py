"""reference_generator in-process: window timing and content, start/stop, external input.

The external-input tests publish like a planner (a plain default-QoS publisher) and close the
loop through a simulated joint: the listener publishes ``joint_states`` at 200 Hz for a joint
that follows the newest reference window with a 20 ms lag (or stays where it is).
"""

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

    def __init__(self, ctx, overrides=(), joint_at: float | None = None) -> None:
        from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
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
        # what a planner does: a plain publisher with the default (volatile) QoS
        self.plain_pub = self.listener.create_publisher(JointTrajectory, "trajectory", 10)
        self.statuses: list = []
        self.listener.create_subscription(DiagnosticStatus, "trajectory_status",
                                          self.statuses.append, 10)
        self.joint = None
        if joint_at is not None:
            self.joint = SimJoint(self.listener, joint_at)
        self.Trigger = Trigger
        self.clients = {name: self.listener.create_client(Trigger, f"reference_generator/{name}")
                        for name in ("start", "stop", "realign")}
        assert spin_until(self.executor, lambda: self.node._pub.get_subscription_count() > 0
                          and self.traj_pub.get_subscription_count() > 0, 5.0)

    def _on_window(self, msg) -> None:
        self.windows.append((self.listener.get_clock().now().nanoseconds, msg))
        if self.joint is not None:
            self.joint.on_window(msg)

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


class SimJoint:
    """A joint that follows the newest reference window with a first-order lag (tau 20 ms).

    Publishes ``joint_states`` (position, velocity) every 5 ms; ``frozen`` stops it moving.
    """

    TAU = 0.02

    def __init__(self, node, start: float) -> None:
        from sensor_msgs.msg import JointState

        from pam_control.core.reference_window import WindowStore
        from pam_control.nodes.qos import QOS_CONTROL, steady_clock

        self.node = node
        self.y = start
        self.v = 0.0
        self.frozen = False
        self.store = WindowStore()
        self.msg = JointState(name=[JOINT], position=[start], velocity=[0.0])
        self.pub = node.create_publisher(JointState, "joint_states", QOS_CONTROL)
        self.last_ns = 0
        node.create_timer(0.005, self.tick, clock=steady_clock())

    def on_window(self, msg) -> None:
        from pam_control.core.reference_window import ReferenceWindow
        from pam_control.nodes.qos import stamp_to_ns

        t0 = stamp_to_ns(msg.header.stamp)
        off = [p.time_from_start.sec + p.time_from_start.nanosec * 1e-9 for p in msg.points]
        self.store.add(ReferenceWindow.from_points(
            t0, off, [p.positions[0] for p in msg.points],
            [p.velocities[0] for p in msg.points]))

    def tick(self) -> None:
        now = self.node.get_clock().now().nanoseconds
        dt = (now - self.last_ns) * 1e-9 if self.last_ns else 0.005
        self.last_ns = now
        ref, _, status = self.store.lookup(now, now + 5_000_000)
        y_old = self.y
        if not self.frozen and not math.isnan(ref):
            self.y += (ref - self.y) * (1.0 - math.exp(-dt / self.TAU))
        self.v = (self.y - y_old) / dt
        self.msg.position[0], self.msg.velocity[0] = self.y, self.v
        from pam_control.nodes.qos import set_stamp  # rclpy: imported lazily
        set_stamp(self.msg.header.stamp, now)
        self.pub.publish(self.msg)


def make_trajectory_msg(points, stamp_ns: int = 0, joint: str = JOINT, velocities=None):
    """Build a planner's JointTrajectory, ``points`` = [(time_from_start [s], position [rad])]."""
    from builtin_interfaces.msg import Duration
    from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

    msg = JointTrajectory()
    msg.joint_names = [joint]
    from pam_control.nodes.qos import set_stamp  # rclpy: imported lazily
    set_stamp(msg.header.stamp, stamp_ns)
    for i, (t, p) in enumerate(points):
        ns = round(t * 1e9)
        point = JointTrajectoryPoint(positions=[p], time_from_start=Duration(
            sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000))
        if velocities is not None:
            point.velocities = [velocities[i]]
        msg.points.append(point)
    return msg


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


def test_external_trajectory(ros_context) -> None:
    h = Harness(ros_context, [("trajectory", "constant"), ("offset", 0.0)], joint_at=0.0)
    try:
        wait_for_joint_state(h)
        msg = make_trajectory_msg([(0.1, 0.0), (0.2, 0.05), (0.3, -0.02)])
        h.plain_pub.publish(msg)
        assert spin_until(h.executor, lambda: h.node.state == "external", 2.0)
        traj = h.node.trajectory
        deg = math.pi / 180
        # through the points, monotone between them (no overshoot: the points bound the path)
        t_rel = np.array([0.1, 0.2, 0.3])
        assert traj.position(t_rel) * deg == pytest.approx([0.0, 0.05, -0.02], abs=1e-9)
        t = np.linspace(0.2, 0.3, 101)
        assert np.all(np.diff(traj.position(t)) <= 1e-12)
        assert float(traj.velocity(0.3)) == pytest.approx(0.0, abs=1e-9)  # ends at rest
        # with velocities: a Hermite spline through the points with these slopes
        h.plain_pub.publish(make_trajectory_msg([(0.1, 0.0), (0.2, 0.05), (0.3, 0.05)],
                                                velocities=(0.0, 0.5, 0.0)))
        assert spin_until(h.executor, lambda: h.node.trajectories_accepted == 2, 2.0)
        traj = h.node.trajectory
        assert float(traj.velocity(0.2)) == pytest.approx(0.5 / deg)
        # wrong joint: rejected with a WARN, the current one kept
        h.plain_pub.publish(make_trajectory_msg([(0.5, 0.0)], joint="elbow"))
        assert spin_until(h.executor, lambda: h.node.trajectories_rejected == 1, 2.0)
        assert h.node.trajectory is traj
        assert spin_until(h.executor, lambda: any(
            d.level == bytes([1]) and "rejected" in d.message for d in h.diags), 2.0)
    finally:
        h.close()


def test_default_qos_planner_is_heard(sine: Harness) -> None:
    """A planner's plain publisher (volatile) must match the ``trajectory`` subscription."""
    assert spin_until(sine.executor, lambda: sine.plain_pub.get_subscription_count() > 0, 2.0)
    sine.plain_pub.publish(make_trajectory_msg([(0.5, 0.0), (1.0, 0.1)]))
    assert spin_until(sine.executor, lambda: sine.node.trajectories_accepted == 1, 2.0)
    assert sine.node.state == "external"


def _window_samples(windows) -> tuple[np.ndarray, np.ndarray]:
    """Every point of every window, as (absolute time [s], position [rad]), newest wins."""
    table: dict[int, float] = {}
    for _, msg in windows:
        t0, tfs, pos, _ = window_arrays(msg)
        for dt, p in zip(tfs, pos, strict=True):
            table[int(t0 + dt)] = float(p)
    keys = sorted(table)
    return np.array(keys) * 1e-9, np.array([table[k] for k in keys])


def test_planner_trajectory_starts_at_the_joint_and_reaches_the_goal(ros_context) -> None:
    """The reference follows the planner from the measured angle, smoothly; goal reported."""
    h = Harness(ros_context, [("autostart", False)], joint_at=0.12)
    try:
        wait_for_joint_state(h)
        # away from the joint: 0.3 rad at 1.0 s, held to 1.2 s (positions only, no stamp)
        h.plain_pub.publish(make_trajectory_msg([(1.0, 0.3), (1.2, 0.3)]))
        assert spin_until(h.executor, lambda: h.node.state == "external", 2.0)
        origin = h.node.origin_ns
        assert spin_until(h.executor, lambda: any(
            s.message.startswith("succeeded") for s in h.statuses), 4.0)
        t, pos = _window_samples(w for w in h.windows if stamp_ns(w[1]) >= origin)
        assert pos[0] == pytest.approx(0.12, abs=0.01)  # from the measured angle
        assert pos[-1] == pytest.approx(0.3, abs=1e-9)
        assert np.max(np.abs(np.diff(pos))) < 0.02  # smooth: < 0.8 rad/s at 25 ms spacing
        assert h.node.outcome.code == 0
        # the first status said "executing", the last "succeeded"; /diagnostics has it too
        assert h.statuses[0].message.startswith("executing")
        assert abs(h.joint.y - 0.3) < 0.0175
        assert spin_until(h.executor, lambda: any(
            v.key == "last_outcome" and v.value.startswith("succeeded")
            for d in h.diags for v in d.values), 2.0)
    finally:
        h.close()


def wait_for_joint_state(h: Harness) -> None:
    """Spin until the generator has a measured angle (or ~0.2 s on a generator without one)."""
    measured = getattr(h.node, "measured_deg", None)
    if measured is None:
        spin_for(h.executor, 0.2)
    else:
        assert spin_until(h.executor, lambda: measured() is not None, 2.0)


def stamp_ns(msg) -> int:
    from pam_control.nodes.qos import stamp_to_ns

    return stamp_to_ns(msg.header.stamp)


@pytest.mark.parametrize(("points", "stamp_age", "velocities", "reason", "code"), [
    ([(0.5, 1.0)], None, None, "range of motion", -1),                  # beyond 0.8 rad
    ([(0.5, 0.1), (0.4, 0.2)], None, None, "out of time order", -1),
    ([(0.5, 0.1)], 10.0, None, "old", -3),                              # 10 s in the past
    ([(0.05, 0.1745)], None, None, "max_velocity", -1),                 # 10 deg in 50 ms
    ([(0.5, 0.1), (1.0, 0.2)], None, (9.0, 0.0), "velocity", -1),       # a point's velocity
])
def test_bad_trajectories_are_refused_with_a_reason(ros_context, points, stamp_age, velocities,
                                                    reason, code) -> None:
    h = Harness(ros_context, [("trajectory", "constant")], joint_at=0.0)
    try:
        wait_for_joint_state(h)
        before = h.node.trajectory
        stamp = 0
        if stamp_age is not None:
            stamp = h.node.get_clock().now().nanoseconds - round(stamp_age * 1e9)
        h.plain_pub.publish(make_trajectory_msg(points, stamp, velocities=velocities))
        assert spin_until(h.executor, lambda: h.node.trajectories_rejected == 1, 2.0)
        assert h.node.trajectory is before and h.node.state == "running"
        assert spin_until(h.executor, lambda: any(reason in s.message for s in h.statuses), 2.0)
        status = next(s for s in h.statuses if reason in s.message)
        assert status.level == bytes([2])
        assert {v.key: v.value for v in status.values}["error_code"] == str(code)
        assert spin_until(h.executor, lambda: any(
            "rejected" in d.message and reason in d.message for d in h.diags), 2.0)
    finally:
        h.close()


def test_path_tolerance_violation_holds_and_reports(ros_context) -> None:
    h = Harness(ros_context, [("trajectory", "constant"), ("tolerance.path", 0.05)],
                joint_at=0.0)
    try:
        wait_for_joint_state(h)
        h.joint.frozen = True  # the joint does not follow
        h.plain_pub.publish(make_trajectory_msg([(1.0, 0.3)]))
        assert spin_until(h.executor, lambda: h.node.state == "stopped", 3.0)
        out = h.node.outcome
        assert out.code == -4 and "path tolerance" in out.message
        assert 0.05 < out.error * math.pi / 180 < 0.07
        held = h.node.current_position_deg() * math.pi / 180
        assert 0.05 < held < 0.07  # holds where the reference was, no step
        assert spin_until(h.executor, lambda: any(
            s.level == bytes([2]) and "path_tolerance_violated" in s.message
            for s in h.statuses), 2.0)
    finally:
        h.close()


def test_goal_not_reached_in_time_is_reported(ros_context) -> None:
    h = Harness(ros_context, [("trajectory", "constant"), ("tolerance.path", 0.0),
                              ("tolerance.goal_time", 0.2)], joint_at=0.0)
    try:
        wait_for_joint_state(h)
        h.joint.frozen = True
        h.plain_pub.publish(make_trajectory_msg([(0.3, 0.1)]))
        assert spin_until(h.executor, lambda: h.node.outcome is not None and h.node.outcome.done,
                          3.0)
        assert h.node.outcome.code == -5 and "goal_time" in h.node.outcome.message
    finally:
        h.close()


def test_start_and_realign_begin_at_the_measured_angle(ros_context) -> None:
    """~/start blends from the joint, not from a stale reference; ~/realign holds the joint."""
    h = Harness(ros_context, [("trajectory", "constant"), ("offset", 0.0)], joint_at=0.2)
    try:
        h.joint.frozen = True  # e.g. after a protective stop: the joint sits at 0.2 rad
        wait_for_joint_state(h)
        res = h.call("start")
        assert res.success and "measured angle" in res.message, res.message
        deg = math.pi / 180
        assert h.node.trajectory(0.0) * deg == pytest.approx(0.2, abs=1e-9)
        assert h.node.trajectory(1.0) * deg == pytest.approx(0.0, abs=1e-9)
        res = h.call("realign")
        assert res.success, res.message
        assert h.node.state == "stopped"
        assert h.node.current_position_deg() * deg == pytest.approx(0.2, abs=1e-9)
    finally:
        h.close()


@pytest.mark.parametrize(("overrides", "reason"), [
    ([("trajectory", "sine"), ("amplitude", 1.0)], "range of motion"),
    ([("trajectory", "step"), ("amplitude", 0.33)], "max_step"),
    ([("trajectory", "sine"), ("amplitude", 0.5), ("frequency", 5.0)], "max_velocity"),
])
def test_parameter_trajectories_beyond_the_bounds_are_refused(ros_context, overrides,
                                                              reason) -> None:
    from rclpy.parameter import Parameter

    from pam_control.nodes.reference_generator import ReferenceGenerator

    with pytest.raises(ValueError, match=reason):
        ReferenceGenerator(context=ros_context, namespace=NS, parameter_overrides=[
            Parameter(k, value=v) for k, v in overrides])
    h = Harness(ros_context, [("trajectory", "sine"), ("amplitude", 0.3)])
    try:
        results = h.node.set_parameters([Parameter(k, value=v) for k, v in overrides])
        assert not all(r.successful for r in results)
        assert any(reason in r.reason for r in results)
    finally:
        h.close()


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
