"""valve_driver alone in-process: Eq. 1 + clamping on the frames, rejections, watchdog, safety."""

from __future__ import annotations

import math
import time
import uuid
from collections.abc import Iterator
from typing import Any

import can
import pytest
from pam_test_utils import spin_for, spin_until, wait_until

from pam_control.canbus.bus import open_bus
from pam_control.canbus.codec import CanConfig, decode_valve_setpoints
from pam_control.canbus.devices import ValveModuleEmulator

CFG = CanConfig()
RPDO = CFG.valve_rpdo_id


class Plant:
    """Valve module plant: records setpoints, reports fixed outlet pressures."""

    def __init__(self) -> None:
        self.setpoints: list[tuple[float, float]] = []

    def set_valve_setpoints(self, p1: float, p2: float, at: float | None = None) -> None:
        self.setpoints.append((p1, p2))

    def measured_pressures(self, at: float | None = None) -> tuple[float, float]:
        return 201e3, 199e3

    def sample_adc(self, at: float | None = None) -> int:
        return 2048


class Rig:
    """A valve_driver, a test node, an emulated valve module and a CAN sniffer."""

    def __init__(self, ctx: Any, channel: str, interface: str = "inproc",
                 **params: Any) -> None:
        import rclpy
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.parameter import Parameter
        from sensor_msgs.msg import FluidPressure, JointState

        from pam_control.nodes.qos import QOS_CONTROL, QOS_STREAM
        from pam_control.nodes.valve_driver import ValveDriver

        self.module_bus = open_bus(interface, channel)
        self.module = ValveModuleEmulator(self.module_bus, Plant(), CFG)
        self.module.start()
        self.sniffer = open_bus(interface, channel)
        # Commands are stamped when the test publishes them; on a loaded machine delivery can
        # take tens of ms, which the default 10 ms staleness limit would (rightly) reject.
        # Tests that are not about staleness therefore use a generous limit.
        params.setdefault("max_command_age", 0.5)
        overrides = [Parameter("can.channel", value=channel),
                     Parameter("can.interface", value=interface)]
        overrides += [Parameter(k, value=v) for k, v in params.items()]
        self.driver = ValveDriver(context=ctx, parameter_overrides=overrides, namespace="pam")
        self.node = ctx_node = rclpy.create_node("tester", context=ctx, namespace="pam")
        self.pub = ctx_node.create_publisher(FluidPressure, "pressure_command", QOS_CONTROL)
        self.setpoints: list[Any] = []
        self.pressures: list[Any] = []
        self.diags: list[Any] = []
        ctx_node.create_subscription(JointState, "valve/setpoints", self.setpoints.append,
                                     QOS_STREAM)
        ctx_node.create_subscription(JointState, "valve/pressures", self.pressures.append,
                                     QOS_STREAM)
        from diagnostic_msgs.msg import DiagnosticArray

        ctx_node.create_subscription(DiagnosticArray, "/diagnostics", self._on_diag, QOS_STREAM)
        self.executor = SingleThreadedExecutor(context=ctx)
        self.executor.add_node(self.driver)
        self.executor.add_node(ctx_node)
        self.FluidPressure = FluidPressure
        # let the publisher and subscriptions match before the first command
        spin_until(self.executor, lambda: self.pub.get_subscription_count() > 0, 5.0)

    def _on_diag(self, msg: Any) -> None:
        self.diags += [s for s in msg.status if s.name.endswith("valve_driver")]

    def command(self, dp: float, age: float = 0.0, stamp_ns: int | None = None) -> None:
        msg = self.FluidPressure()
        ns = self.node.get_clock().now().nanoseconds - int(age * 1e9)
        ns = ns if stamp_ns is None else stamp_ns
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(ns, 1_000_000_000)
        msg.fluid_pressure = dp
        self.pub.publish(msg)

    def settle(self, predicate: Any, timeout: float = 2.0) -> bool:
        return spin_until(self.executor, predicate, timeout)

    def frames(self, timeout: float = 0.0) -> list[tuple[float, float, float]]:
        """All RPDO1 frames seen so far: (time.time() stamp, P1, P2)."""
        out = []
        while (msg := self.sniffer.recv(timeout)) is not None:
            if msg.arbitration_id == RPDO:
                sp = decode_valve_setpoints(CFG, bytes(msg.data))
                out.append((msg.timestamp, sp.p1_pa, sp.p2_pa))
        return out

    def close(self) -> None:
        self.driver.destroy_node()
        self.node.destroy_node()
        self.executor.shutdown()
        self.module.stop()
        self.module_bus.shutdown()
        self.sniffer.shutdown()


@pytest.fixture(params=["inproc", "virtual"])
def make_rig(ros_context: Any, request: Any) -> Iterator[Any]:
    """Rigs on pam_control's in-process bus and on python-can's virtual bus."""
    rigs: list[Rig] = []

    def make(**params: Any) -> Rig:
        rig = Rig(ros_context, f"vd-{uuid.uuid4().hex[:8]}", request.param, **params)
        rigs.append(rig)
        return rig

    yield make
    for rig in rigs:
        rig.close()


def test_eq1_and_clamping_on_the_frames(make_rig: Any) -> None:
    rig = make_rig()
    rig.frames()
    rig.command(50e3)
    assert rig.settle(lambda: rig.driver.accepted == 1)
    rig.command(-300e3)  # P1 = -100 kPa -> p_min 0, P2 = 500 kPa -> p_max 400 kPa
    assert rig.settle(lambda: rig.driver.accepted == 2 and len(rig.setpoints) == 2)
    written = [(p1, p2) for _, p1, p2 in rig.frames()]
    assert (250e3, 150e3) in written and (0.0, 400e3) in written
    assert written.index((250e3, 150e3)) < written.index((0.0, 400e3))
    assert rig.driver.clamped == 1
    assert list(rig.setpoints[-1].effort) == [0.0, 400e3]
    assert list(rig.setpoints[-1].name) == ["muscle_1", "muscle_2"]
    assert rig.driver.latency_samples_ns().size == 2
    assert 0.0 < rig.driver.latency_stats()["max"] < 0.5
    # the module received and applied them (NMT started by the activation); on 'virtual' the
    # module answers from its own thread, so wait for it
    assert wait_until(lambda: (250e3, 150e3) in rig.module.plant.setpoints, 2.0)


def test_nonfinite_and_stale_commands_are_rejected(make_rig: Any) -> None:
    rig = make_rig()
    d = rig.driver
    for i, bad in enumerate((math.nan, math.inf, -math.inf)):
        rig.command(bad)
        assert rig.settle(lambda i=i: d.rejected_nonfinite == i + 1)
    rig.command(10e3, age=2.0)  # max_command_age is 0.5 s here (see Rig)
    assert rig.settle(lambda: d.rejected_stale == 1)
    rig.command(10e3, age=-2.0)  # from the future
    assert rig.settle(lambda: d.rejected_stale == 2)
    now = rig.node.get_clock().now().nanoseconds
    rig.command(20e3, stamp_ns=now)
    assert rig.settle(lambda: d.accepted == 1)
    rig.command(30e3, stamp_ns=now - 1_000_000)  # fresh, but older than the last accepted
    assert rig.settle(lambda: d.rejected_stale == 3)
    assert d.accepted == 1
    written = {(p1, p2) for _, p1, p2 in rig.frames()}
    assert (220e3, 180e3) in written
    assert not any(math.isnan(p1) or p1 in (210e3, 230e3) for p1, _ in written)


def test_watchdog_puts_the_safe_state_within_timeout_plus_a_period(make_rig: Any) -> None:
    rig = make_rig()
    for _ in range(5):
        n = rig.driver.accepted
        rig.command(30e3)
        assert rig.settle(lambda n=n: rig.driver.accepted == n + 1)
    # on a loaded machine a late command may already have tripped the watchdog in the loop
    # (rightly); what matters is the trip after the last command
    trips = rig.driver.watchdog_trips
    assert rig.settle(lambda: rig.driver.watchdog_trips == trips + 1, timeout=1.0)
    frames = rig.frames(timeout=0.0)
    last_cmd = max(t for t, p1, _ in frames if p1 == 230e3)
    safe = min(t for t, p1, p2 in frames if (p1, p2) == (200e3, 200e3) and t > last_cmd)
    # command_timeout 20 ms + one 5 ms period; 10 ms of slack for a loaded CI machine
    assert 0.019 <= safe - last_cmd <= 0.020 + 0.005 + 0.010
    assert rig.settle(lambda: any("safe state" in s.message for s in rig.diags), 1.5)
    # it keeps holding P0 (refreshed), and a fresh command resumes control
    spin_for(rig.executor, 0.05)
    assert {(p1, p2) for _, p1, p2 in rig.frames()} == {(200e3, 200e3)}
    rig.command(-10e3)
    assert rig.settle(lambda: rig.driver.accepted == 6)
    assert (190e3, 210e3) in [(p1, p2) for _, p1, p2 in rig.frames(0.05)]


def test_vent_needs_the_module_fallback_to_agree(ros_context: Any) -> None:
    from rclpy.parameter import Parameter

    from pam_control.nodes.valve_driver import ValveDriver

    with pytest.raises(ValueError, match="can.valve_safe_pa"):
        ValveDriver(context=ros_context, parameter_overrides=[
            Parameter("safe_state", value="vent"), Parameter("p_min", value=10e3)])


def test_deactivate_and_shutdown_vent(make_rig: Any) -> None:
    rig = make_rig(safe_state="vent", p_min=10e3, **{"can.valve_safe_pa": 10e3})
    rig.command(40e3)
    assert rig.settle(lambda: rig.driver.accepted == 1)
    rig.frames()
    rig.driver.trigger_deactivate()
    assert [(p1, p2) for _, p1, p2 in rig.frames()][:1] == [(10e3, 10e3)]
    rig.command(40e3)  # inactive: ignored
    spin_for(rig.executor, 0.05)
    assert rig.driver.accepted == 1
    assert {(p1, p2) for _, p1, p2 in rig.frames()} == {(10e3, 10e3)}  # held while inactive
    rig.driver.trigger_activate()
    rig.command(40e3)
    assert rig.settle(lambda: rig.driver.accepted == 2)
    rig.frames()
    rig.driver.shutdown_safely()  # what run_node does on SIGINT/SIGTERM
    assert [(p1, p2) for _, p1, p2 in rig.frames()] == [(10e3, 10e3)]


def test_measured_pressures_and_heartbeat(make_rig: Any) -> None:
    rig = make_rig()
    sync = can.Message(arbitration_id=CFG.sync_id, data=b"\x01", is_extended_id=False)
    deadline = time.monotonic() + 2.0
    while not rig.pressures and time.monotonic() < deadline:
        rig.sniffer.send(sync)
        spin_for(rig.executor, 0.02)
    assert rig.pressures and list(rig.pressures[-1].effort) == [201e3, 199e3]
    spin_for(rig.executor, 0.5)  # > heartbeat_timeout: the module's heartbeats keep it alive
    assert not rig.driver._module.lost
    rig.module.stop()  # the module dies
    assert rig.settle(lambda: any(s.level == b"\x02" and "heartbeat" in s.message
                                  for s in rig.diags), 2.0)


def test_bad_parameters_are_refused_with_a_reason(make_rig: Any) -> None:
    from rclpy.parameter import Parameter

    from pam_control.nodes.valve_driver import ValveDriver

    rig = make_rig()
    d = rig.driver
    for name, value, words in (("p_min", 300e3, "p_min <= p0"), ("p_max", -1.0, "p_max"),
                               ("safe_state", "explode", "one of"),
                               ("command_timeout", "fast", "type")):
        result = d.set_parameters([Parameter(name, value=value)])[0]
        assert not result.successful and words in result.reason, result.reason
    assert d.get_parameter("p_min").value == 0.0
    assert d.get_parameter("safe_state").value == "p0"
    assert d.set_parameters([Parameter("p_max", value=350e3)])[0].successful
    rig.command(-300e3)
    assert rig.settle(lambda: d.accepted == 1 and len(rig.setpoints) == 1)
    assert list(rig.setpoints[-1].effort) == [0.0, 350e3]
    with pytest.raises(ValueError, match="p_min <= p0"):
        ValveDriver(context=d.context, parameter_overrides=[Parameter("p0", value=500e3)],
                    namespace="other")
