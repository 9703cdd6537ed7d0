"""The controller registry: a new law is one class and one entry, in the node and offline."""

from __future__ import annotations

import math
from typing import Any

import pytest
from pam_test_utils import spin_until

from pam_control.core.params import ParamSpec
from pam_control.core.registry import (
    REGISTRY,
    ControllerMode,
    build_joint_controller,
    default_values,
)


class ToyP:
    """A proportional law u = kp (y* - y) [kPa]: the smallest controller a mode can be."""

    adaptive = False

    def __init__(self, kp: float, u_max: float) -> None:
        if not kp > 0.0:
            raise ValueError(f"kp must be > 0, got {kp}")
        self.kp, self.u_min, self.u_max = kp, -u_max, u_max
        self.reset()

    def reset(self) -> None:
        self.e = self.u = 0.0
        self.s = math.nan
        self.p_hat = 0.0

    def handover(self, y_past: Any, e_prev: float, u_past: Any) -> None:
        self.reset()

    def resync(self, y_prev: float, e_prev: float) -> None:
        pass

    def step(self, y: float, y_ref_now: float, y_ref_next: float) -> float:
        self.e = y_ref_now - y
        self.u = min(self.u_max, max(self.u_min, self.kp * self.e))
        return self.u


TOY = ControllerMode(
    "toy_p", "toy: proportional (a test of the registry)",
    lambda v: ToyP(v["toy_p.kp"], v["u_limit"] * 1e-3),
    params=(ParamSpec("toy_p.kp", 3.0, "proportional gain", units="kPa/deg",
                      range=(0.0, 100.0)),),
    uses=("u_limit",))
TOY_REGISTRY = REGISTRY.extended(TOY)


def test_registry_names_labels_and_parameters() -> None:
    assert REGISTRY.names[:3] == ("afsmc", "smc", "pid")
    assert all(REGISTRY[m].label.startswith("paper:") for m in ("afsmc", "smc"))
    assert REGISTRY["afsmc_dc"].label.startswith("tuned:")
    names = [s.name for s in REGISTRY.specs()]
    assert len(names) == len(set(names)) and "model.dead_time" in names
    with pytest.raises(ValueError, match="unknown controller mode 'lqr'"):
        REGISTRY["lqr"]
    with pytest.raises(ValueError, match="must be named"):
        ControllerMode("x", "x", ToyP, params=(ParamSpec("kp", 1.0, "k"),))
    with pytest.raises(ValueError, match="registered already"):
        REGISTRY.extended(TOY, TOY)


def test_gain_change_by_replace_is_bumpless_without_private_state() -> None:
    jc = build_joint_controller("smc")
    y, u = [0.0, 0.0], [0.0]
    ref = [5.0 * math.sin(0.02 * k) for k in range(402)]
    for k in range(400):
        if k == 300:
            new = REGISTRY["smc"].build({**default_values(), "smc.k_sw": 0.8})
            jc.replace("smc", new)  # the public hand-over: no private field is touched
            assert jc.active is new
        u.append(jc.step(y[0], ref[k], ref[k + 1]))
        y = [1.9345 * y[0] - 0.9765 * y[1] + 0.0126 * u[-1] + 0.0124 * u[-2], y[0]]
    du = [abs(b - a) for a, b in zip(u, u[1:], strict=False)]
    assert du[300] < 3.0 * max(du[250:300])  # the first command of the new gains: no jump


def test_toy_mode_runs_offline_through_the_same_loop() -> None:
    from pam_control.core.trajectories import make_trajectory
    from pam_control.rig.physics import RigModel
    from pam_control.rig.presets import load_preset
    from pam_control.sim.closed_loop import simulate

    ctrl = TOY_REGISTRY["toy_p"].build({**default_values(TOY_REGISTRY), "toy_p.kp": 0.5})
    res = simulate(ctrl, RigModel(load_preset("paper"), seed=0),
                   make_trajectory("sine", amplitude=10.0, frequency=0.1), 2.0)
    assert res.n == 400
    assert res.u == pytest.approx(0.5 * res.e)  # the toy law, sample by sample


def test_toy_mode_runs_through_the_node(ros_context: Any) -> None:
    from builtin_interfaces.msg import Time
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node
    from rclpy.parameter import Parameter
    from sensor_msgs.msg import FluidPressure, JointState
    from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

    from pam_control.nodes.afsmc_controller import AfsmcController
    from pam_control.nodes.qos import QOS_CONTROL, QOS_STREAM

    node = AfsmcController(registry=TOY_REGISTRY, context=ros_context, namespace="/toy",
                           parameter_overrides=[Parameter("mode", value="toy_p")])
    tester = Node("toy_tester", context=ros_context, namespace="/toy")
    ex = SingleThreadedExecutor(context=ros_context)
    ex.add_node(node)
    ex.add_node(tester)
    cmds: list = []
    try:
        js = tester.create_publisher(JointState, "joint_states", QOS_CONTROL)
        ref = tester.create_publisher(JointTrajectory, "reference", QOS_STREAM)
        tester.create_subscription(FluidPressure, "pressure_command", cmds.append, QOS_CONTROL)
        assert spin_until(ex, lambda: js.get_subscription_count() and
                          ref.get_subscription_count() and node._cmd_pub.get_subscription_count(),
                          5.0)
        t0 = 10**18
        window = JointTrajectory(joint_names=["pam_joint"])
        window.header.stamp = Time(sec=t0 // 10**9)
        window.points = [JointTrajectoryPoint(positions=[0.1]),
                         JointTrajectoryPoint(positions=[0.1])]
        window.points[1].time_from_start.sec = 1
        ref.publish(window)
        assert spin_until(ex, lambda: node.counters["references"] == 1, 2.0)
        # within FIRST_ENTRY_OFFSET_DEG (0.5 deg) of the reference: the law's own first step
        msg = JointState(name=["pam_joint"], position=[0.092])
        msg.header.stamp = Time(sec=t0 // 10**9, nanosec=5_000_000)
        js.publish(msg)
        assert spin_until(ex, lambda: len(cmds) == 1, 2.0)
        # muscle 1's absolute set pressure: ambient + P0 (config/joint.yaml defaults) + dP
        assert cmds[0].fluid_pressure == pytest.approx(
            101325.0 + 200e3 + 3.0 * 0.008 * 180.0 / math.pi * 1e3)
        assert node.core.mode == "toy_p"
        res = node.set_parameters([Parameter("toy_p.kp", value=-1.0)])[0]
        assert not res.successful  # the mode's own spec validates it
        res = node.set_parameters([Parameter("mode", value="afsmc")])[0]
        assert res.successful and node.core.mode == "afsmc"
    finally:
        node.destroy_node()
        tester.destroy_node()
        ex.shutdown()
