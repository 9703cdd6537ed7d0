"""afsmc_controller in-process: commands per sample, modes, parameters, safety, diagnostics."""

from __future__ import annotations

import math

import numpy as np
import pytest
from pam_test_utils import spin_for, spin_until

from pam_control.core.reference_window import WindowStore

NS = "/h6ctl"
T_NS = 5_000_000
JOINT = "pam_joint"


def window_msg(t0_ns: int, positions, velocities, joint: str = JOINT):
    from builtin_interfaces.msg import Duration, Time
    from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

    msg = JointTrajectory()
    msg.header.stamp = Time(sec=t0_ns // 10**9, nanosec=t0_ns % 10**9)
    msg.joint_names = [joint]
    for i, (p, v) in enumerate(zip(positions, velocities, strict=True)):
        ns = i * T_NS
        msg.points.append(JointTrajectoryPoint(
            positions=[float(p)], velocities=[float(v)],
            time_from_start=Duration(sec=ns // 10**9, nanosec=ns % 10**9)))
    return msg


def sine_window(t0_ns: int, origin_ns: int, n: int = 51, amp: float = 0.3, f: float = 1.0):
    t = (t0_ns - origin_ns) * 1e-9 + np.arange(n) * T_NS * 1e-9
    w = 2 * math.pi * f
    return window_msg(t0_ns, amp * np.sin(w * t), amp * w * np.cos(w * t))


class Rig:
    """The controller plus a test node that plays angle_sensor and reference_generator."""

    def __init__(self, ctx, overrides=()) -> None:
        from diagnostic_msgs.msg import DiagnosticArray
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.node import Node
        from rclpy.parameter import Parameter
        from sensor_msgs.msg import FluidPressure, JointState
        from std_msgs.msg import Float64MultiArray
        from std_srvs.srv import Trigger
        from trajectory_msgs.msg import JointTrajectory

        from pam_control.nodes.afsmc_controller import AfsmcController
        from pam_control.nodes.qos import QOS_CONTROL, QOS_STREAM

        self.JointState = JointState
        self.FluidPressure = FluidPressure
        # the paper's AFSMC (these tests compare the node with Eq. 16 sample by sample)
        overrides = [("mode", "afsmc"), *overrides]
        self.node = AfsmcController(
            context=ctx, namespace=NS,
            parameter_overrides=[Parameter(k, value=v) for k, v in overrides])
        self.tester = Node("tester", context=ctx, namespace=NS)
        self.executor = SingleThreadedExecutor(context=ctx)
        self.executor.add_node(self.node)
        self.executor.add_node(self.tester)
        self.commands: list = []
        self.states: list = []
        self.diags: list = []
        self.js_pub = self.tester.create_publisher(JointState, "joint_states", QOS_CONTROL)
        self.ref_pub = self.tester.create_publisher(JointTrajectory, "reference", QOS_STREAM)
        self.tester.create_subscription(FluidPressure, "pressure_command",
                                        self.commands.append, QOS_CONTROL)
        self.tester.create_subscription(Float64MultiArray, "afsmc_controller/state",
                                        self.states.append, QOS_STREAM)
        self.tester.create_subscription(DiagnosticArray, "/diagnostics", self._on_diag,
                                        QOS_STREAM)
        self.reset_client = self.tester.create_client(Trigger, "afsmc_controller/reset")
        self.Trigger = Trigger
        assert spin_until(self.executor, lambda: (
            self.js_pub.get_subscription_count() > 0
            and self.ref_pub.get_subscription_count() > 0
            and self.node._cmd_pub.get_subscription_count() > 0
            and self.node._state_pub.get_subscription_count() > 0), 5.0)
        self.origin = self.tester.get_clock().now().nanoseconds // T_NS * T_NS
        # pressure_command is muscle 1's absolute set pressure: ambient + P0 + dP [Pa]
        self.p1_zero = (self.node.get_parameter("joint.ambient_pressure").value
                        + self.node.get_parameter("joint.p0").value)

    def _on_diag(self, msg) -> None:
        for status in msg.status:
            if status.name.endswith("afsmc_controller"):
                self.diags.append(status)

    def send_reference(self, t0_ns: int, msg=None) -> None:
        n = self.node.counters["references"] + self.node.counters["reference_rejected"]
        self.ref_pub.publish(msg if msg is not None else sine_window(t0_ns, self.origin))
        assert spin_until(self.executor, lambda: self.node.counters["references"]
                          + self.node.counters["reference_rejected"] > n, 2.0)

    def sample(self, t_ns: int, theta: float, expect: bool = True):
        from builtin_interfaces.msg import Time

        msg = self.JointState()
        msg.header.stamp = Time(sec=t_ns // 10**9, nanosec=t_ns % 10**9)
        msg.name = [JOINT]
        msg.position = [theta]
        msg.velocity = [0.0]
        n = len(self.commands)
        samples = self.node.counters["samples"] + self.node.counters["out_of_order"]
        self.js_pub.publish(msg)
        assert spin_until(self.executor, lambda: self.node.counters["samples"]
                          + self.node.counters["out_of_order"] > samples, 2.0)
        if expect:
            assert spin_until(self.executor, lambda: len(self.commands) > n, 2.0)
            assert len(self.commands) == n + 1
            cmd = self.commands[-1]
            assert (cmd.header.stamp.sec, cmd.header.stamp.nanosec) == (
                msg.header.stamp.sec, msg.header.stamp.nanosec)
            assert cmd.fluid_pressure > 0.0  # an absolute pressure (FluidPressure's definition)
            return cmd.fluid_pressure - self.p1_zero  # the dP of the control law [Pa]
        spin_for(self.executor, 0.05)
        assert len(self.commands) == n
        return None

    def call_reset(self):
        future = self.reset_client.call_async(self.Trigger.Request())
        assert spin_until(self.executor, future.done, 3.0)
        return future.result()

    def close(self) -> None:
        self.node.destroy_node()
        self.tester.destroy_node()
        self.executor.shutdown()


@pytest.fixture
def rig(ros_context):
    r = Rig(ros_context)
    yield r
    r.close()


def reference_model(rig: Rig):
    """Return a local core and window store fed like the node (the expected values)."""
    from pam_control.core.registry import build_joint_controller

    values = dict(rig.node.params.values)
    return build_joint_controller(values["mode"], values), WindowStore(depth=3)


class ArxPlant:
    """Table 1 ARX model (Eq. 9) as the plant: y [deg], u [kPa]; ``theta(k)`` in rad."""

    def __init__(self) -> None:
        self.y = [0.0, 0.0]
        self.u_prev = 0.0

    def theta(self, k: int) -> float:
        return self.y[0] / 57.29577951308232

    def apply(self, u_pa: float) -> None:
        u = u_pa / 1000.0
        y_next = 1.9345 * self.y[0] - 0.9765 * self.y[1] + 0.0126 * u + 0.0124 * self.u_prev
        self.y = [y_next, self.y[0]]
        self.u_prev = u


def run_samples(rig: Rig, core, store, k0: int, k1: int,
                theta=lambda k: 0.1 * math.sin(0.05 * k),
                plant: ArxPlant | None = None):
    """Send samples k0..k1-1 at origin + k T + 1.3 ms; compare with the local core."""
    from pam_control.core.reference_window import window_from_trajectory
    from pam_control.core.units import DEG_PER_RAD

    got = []
    for k in range(k0, k1):
        if k % 4 == 0:
            t0 = rig.origin + k * T_NS
            msg = sine_window(t0, rig.origin)
            rig.send_reference(t0, msg)
            store.add(window_from_trajectory(msg, JOINT))
        t_k = rig.origin + k * T_NS + 1_300_000
        y = plant.theta(k) if plant is not None else theta(k)
        y_now, y_next, _ = store.lookup(t_k, t_k + T_NS)
        expected = core.step(y * DEG_PER_RAD, y_now, y_next) * 1000.0
        u = rig.sample(t_k, y)
        assert u == pytest.approx(expected, rel=1e-12, abs=1e-9)
        got.append(u)
        if plant is not None:
            plant.apply(u)
        # the interpolated reference is the analytic one
        assert y_now / DEG_PER_RAD == pytest.approx(
            0.3 * math.sin(2 * math.pi * (t_k - rig.origin) * 1e-9), abs=1e-7)
    return got


def test_commands_are_absolute_about_the_joint_descriptions_p0(ros_context) -> None:
    """joint.p0 / joint.ambient_pressure (config/joint.yaml) set the command's offset."""
    r = Rig(ros_context, [("joint.p0", 150e3), ("joint.ambient_pressure", 90e3)])
    try:
        assert r.p1_zero == 240e3
        core, store = reference_model(r)
        got = run_samples(r, core, store, 0, 12)  # the dP the law computed, sample by sample
        raw = [m.fluid_pressure for m in r.commands]
        assert raw == pytest.approx([240e3 + u for u in got], rel=1e-12, abs=1e-9)
        assert all(90e3 < p < 90e3 + 300e3 for p in raw)  # ambient + P0 +- |dP| <= P0
    finally:
        r.close()


def test_valve_applied_is_taken_as_absolute_for_the_ride_through(rig: Rig) -> None:
    """While the valves hold or ramp, valve/applied (P1 absolute) is the loop's applied dP."""
    from std_msgs.msg import String

    from pam_control.nodes.qos import QOS_LATCHED, QOS_STREAM

    state = rig.tester.create_publisher(String, "valve/state", QOS_LATCHED)
    applied = rig.tester.create_publisher(rig.FluidPressure, "valve/applied", QOS_STREAM)
    assert spin_until(rig.executor, lambda: applied.get_subscription_count() > 0, 5.0)
    state.publish(String(data="hold: watchdog"))
    assert spin_until(rig.executor, lambda: rig.node._valve_state.startswith("hold"), 2.0)
    applied.publish(rig.FluidPressure(fluid_pressure=rig.p1_zero + 30e3))
    assert spin_until(rig.executor, lambda: rig.node.loop._u_applied is not None, 2.0)
    assert rig.node.loop._u_applied == pytest.approx(30.0)  # kPa, the controller's units


def test_one_command_per_sample_equals_core(rig: Rig) -> None:
    core, store = reference_model(rig)
    got = run_samples(rig, core, store, 0, 40)
    assert len(rig.commands) == 40 == rig.node.counters["commands"]
    assert any(abs(u) > 100.0 for u in got)
    assert spin_until(rig.executor, lambda: len(rig.states) == 40, 2.0)
    state = rig.states[-1]
    labels = state.layout.dim[0].label.split(",")
    assert labels[:9] == ["t_sample_s", "y_ref_rad", "y_rad", "e_rad", "s_rad", "p_hat_rad",
                          "u_pa", "latency_s", "mode_index"]
    assert len(state.data) == len(labels)
    assert state.data[6] == pytest.approx(got[-1]) and state.data[8] == 0.0
    assert rig.node.latency_samples_ns().size == 40
    assert rig.node.counters["missed_samples"] == 0


def test_mode_switch_and_gain_change_are_bumpless(rig: Rig) -> None:
    from rclpy.parameter import Parameter

    core, store = reference_model(rig)
    plant = ArxPlant()
    got = run_samples(rig, core, store, 0, 300, plant=plant)
    step = max(abs(b - a) for a, b in zip(got[-20:], got[-19:], strict=False))
    res = rig.node.set_parameters([Parameter("mode", value="smc")])[0]
    assert res.successful
    core.set_mode("smc")
    after = run_samples(rig, core, store, 300, 310, plant=plant)  # node == local core
    assert rig.node.core.mode == "smc"
    assert abs(after[0] - got[-1]) <= 2.0 * step  # no jump beyond the normal change
    # a gain change rebuilds the core and hands the loop over the same way
    res = rig.node.set_parameters([Parameter("smc.k_sw", value=0.8)])[0]
    assert res.successful, res.reason
    assert rig.node.core.controllers["smc"].k_sw == 0.8
    core2, _ = reference_model(rig)
    core2.adopt(core.record)  # the public hand-over the node uses for a gain change
    more = run_samples(rig, core2, store, 310, 314, plant=plant)
    assert abs(more[0] - after[-1]) <= 2.0 * step


def test_alpha_out_of_range_refused_with_reason(rig: Rig) -> None:
    from rclpy.parameter import Parameter

    res = rig.node.set_parameters([Parameter("afsmc.alpha", value=1.2)])[0]
    assert not res.successful
    assert "alpha" in res.reason and "0 < alpha < 1" in res.reason
    assert rig.node.get_parameter("afsmc.alpha").value == 0.1
    assert rig.node.core.controllers["afsmc"].alpha == 0.1
    res = rig.node.set_parameters([Parameter("model.b", value=[0.0, 0.0124])])[0]
    assert not res.successful and "b1" in res.reason
    res = rig.node.set_parameters([Parameter("max_sample_gap", value=0.004)])[0]
    assert not res.successful and "sample_period" in res.reason


def _stop_step(node) -> float:
    """|dP| decrease per sample of the stop ramp [Pa]: stop_speed / DC gain x T."""
    from pam_control.core.supervisor import supervisor_config

    values = node.params.values
    return supervisor_config(values).stop_rate * values["sample_period"]


def _assert_ramp(us: list[float], u_from: float, step: float) -> None:
    """Check that the stop ramps |dP| down by ``step`` per sample from ``u_from`` to 0."""
    expected = abs(u_from)
    for u in us:
        expected = max(0.0, expected - step)
        assert abs(u) == pytest.approx(expected, abs=1e-6)
        assert u * u_from >= 0.0  # never through zero to the other side


def test_protective_stop_latches_until_reset(ros_context) -> None:
    # isolate the joint-limit criterion from the plausibility checks
    r = Rig(ros_context, [("max_joint_speed", 1000.0), ("max_joint_accel", 1e6)])
    try:
        core, store = reference_model(r)
        got = run_samples(r, core, store, 0, 8)
        r.send_reference(0, sine_window(r.origin + 8 * T_NS, r.origin))
        t = r.origin + 8 * T_NS + 1_300_000
        step = _stop_step(r.node)
        assert 100.0 < step < 1000.0  # 0.5 rad/s over 0.595 deg/kPa: ~241 Pa per 5 ms
        us = [r.sample(t, 1.2)]  # beyond joint_limit = 1.0 rad
        assert r.node.protective_stop
        us.append(r.sample(t + T_NS, 0.1))  # latched, back inside
        _assert_ramp(us, got[-1], step)
        assert spin_until(r.executor, lambda: r.states[-1].data[8] == -1.0, 2.0)
        assert spin_until(r.executor, lambda: any(
            d.level == bytes([2]) and "protective stop" in d.message
            and "joint_limit" in d.message for d in r.diags), 2.0)
        r.sample(t + 2 * T_NS, -1.05)
        res = r.call_reset()
        assert not res.success and "beyond joint_limit" in res.message
        assert r.node.protective_stop
        r.sample(t + 3 * T_NS, 0.05)
        res = r.call_reset()
        assert res.success, res.message
        assert not r.node.protective_stop
        u = r.sample(t + 4 * T_NS, 0.05)
        assert spin_until(r.executor, lambda: r.states[-1].data[8] == 0.0, 2.0)  # afsmc again
        assert abs(u - us[-1]) < 5000.0  # re-entry hands over from the ramp: no jump
    finally:
        r.close()


def test_sustained_saturation_latches_the_protective_stop(ros_context) -> None:
    """A loop banging at the u_limit inside the joint limit (divergence) is stopped too."""
    r = Rig(ros_context, [("saturation_stop", 0.02),  # 4 samples
                          ("tracking_error_limit", 1.5),  # isolate this criterion
                          ("max_joint_speed", 1000.0), ("max_joint_accel", 1e6)])
    try:
        r.send_reference(r.origin)
        t = r.origin + 1_000_000
        u = [r.sample(t, 0.0)]  # the loop starts at the reference...
        u += [r.sample(t + k * T_NS, 0.8) for k in range(1, 6)]  # ... then 0.8 rad off it
        assert all(abs(x) == pytest.approx(200e3) for x in u[1:4]), u
        assert r.node.protective_stop
        _assert_ramp(u[4:], u[3], _stop_step(r.node))  # the 4th saturated sample latched
        assert spin_until(r.executor, lambda: any(
            "saturated" in d.message for d in r.diags), 2.0)
        res = r.call_reset()  # within the joint limit: reset is allowed
        assert res.success, res.message
        assert not r.node.protective_stop
    finally:
        r.close()


def test_nonfinite_sample_no_command_and_error(rig: Rig) -> None:
    rig.send_reference(rig.origin)
    rig.sample(rig.origin + 1_000_000, 0.0)
    rig.sample(rig.origin + 1_000_000 + T_NS, math.nan, expect=False)
    assert rig.node.counters["nonfinite"] == 1
    assert spin_until(rig.executor, lambda: any(
        d.level == bytes([2]) and "non-finite" in d.message for d in rig.diags), 2.0)
    assert rig.sample(rig.origin + 1_000_000 + 2 * T_NS, 0.0) is not None


def test_no_reference_then_stale_reference(rig: Rig) -> None:
    rig.sample(rig.origin, 0.0, expect=False)
    assert rig.node.counters["no_reference"] == 1
    assert spin_until(rig.executor, lambda: any(
        d.level == bytes([1]) and "no reference" in d.message for d in rig.diags), 2.0)
    # a short window (3 points = 10 ms), then samples beyond it: hold its last point (the
    # first sample with it within FIRST_ENTRY_OFFSET_DEG of the joint: no start blend)
    msg = window_msg(rig.origin, [0.0, 0.005, 0.01], [1.0, 1.0, 1.0])
    rig.send_reference(rig.origin, msg)
    rig.sample(rig.origin + T_NS, 0.0)
    assert rig.node.counters["reference_stale"] == 0
    rig.sample(rig.origin + 2 * T_NS, 0.0)
    assert rig.node.counters["reference_stale"] == 1
    assert spin_until(rig.executor, lambda: len(rig.states) == 2, 2.0)
    assert rig.states[-1].data[1] == pytest.approx(0.01)
    # wrong joint window rejected
    rig.send_reference(0, window_msg(rig.origin, [0.0, 0.1], [0.0, 0.0], joint="other"))
    assert rig.node.counters["reference_rejected"] == 1


def test_missed_samples_and_order(rig: Rig) -> None:
    rig.send_reference(rig.origin)
    rig.sample(rig.origin, 0.0)
    rig.sample(rig.origin + 3 * T_NS, 0.0)  # gap 3 T: 2 missed
    assert rig.node.counters["missed_samples"] == 2
    rig.sample(rig.origin + 2 * T_NS, 0.0, expect=False)  # older than the last: ignored
    assert rig.node.counters["out_of_order"] == 1
    rig.sample(rig.origin + 10 * T_NS, 0.0)  # 35 ms > restart_gap: core restarted
    assert rig.node.counters["restarts"] == 1
    level, message, values = rig.node._fill_diagnostics()
    assert values["missed_samples"] == 8 and "latency_p99_ms" in values


def test_tracking_error_limit_latches_before_the_command_goes_out(ros_context) -> None:
    r = Rig(ros_context, [("tracking_error_limit", 0.2), ("saturation_stop", 0.0),
                          ("max_joint_speed", 1000.0), ("max_joint_accel", 1e6)])
    try:
        r.send_reference(r.origin)
        t = r.origin + 1_000_000
        u0 = r.sample(t, 0.0)  # at the 0.3 rad sine: fine
        assert not r.node.protective_stop
        u1 = r.sample(t + T_NS, 0.6)  # 0.6 rad off the reference near 0: beyond 0.2 rad
        assert r.node.protective_stop
        # the law's command for this sample never went out: the stop ramps from u0
        _assert_ramp([u1, r.sample(t + 2 * T_NS, 0.6)], u0, _stop_step(r.node))
        assert spin_until(r.executor, lambda: any(
            "tracking error" in d.message for d in r.diags), 2.0)
    finally:
        r.close()
