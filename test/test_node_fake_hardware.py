"""fake_hardware alone, and composed with valve_driver + angle_sensor in one process (3 s smoke)."""

from __future__ import annotations

import time
import uuid
from collections.abc import Iterator
from typing import Any

import numpy as np
import pytest
from pam_test_utils import spin_for, spin_until

from pam_control.nodes.angle_sensor import RAD_PER_COUNT


@pytest.fixture
def graph(ros_context: Any) -> Iterator[Any]:
    """Make nodes on one private context and a fresh virtual CAN channel; destroy them after."""
    import rclpy
    from rclpy.parameter import Parameter

    channel = f"fh-{uuid.uuid4().hex[:8]}"
    nodes: list[Any] = []

    def make(cls: Any, **params: Any) -> Any:
        overrides = [Parameter("can.channel", value=channel)]
        overrides += [Parameter(k, value=v) for k, v in params.items()]
        nodes.append(cls(context=ros_context, parameter_overrides=overrides, namespace="pam"))
        return nodes[-1]

    make.context = ros_context
    make.tester = rclpy.create_node("tester", context=ros_context, namespace="pam")
    nodes.append(make.tester)
    yield make
    for node in reversed(nodes):
        node.destroy_node()


def _executor(kind: str, context: Any, nodes: list[Any]) -> Any:
    from pam_control.nodes.runtime import make_executor

    executor = make_executor(kind, context)
    for node in nodes:
        executor.add_node(node)
    return executor


def test_true_state_layout_and_runtime_load(graph: Any) -> None:
    from rclpy.parameter import Parameter
    from sensor_msgs.msg import JointState

    from pam_control.nodes.fake_hardware import FakeHardware
    from pam_control.nodes.qos import QOS_STREAM

    fake = graph(FakeHardware)
    states: list[Any] = []
    graph.tester.create_subscription(JointState, "fake_hardware/true_state", states.append,
                                     QOS_STREAM)
    executor = _executor("single", graph.context, [fake, graph.tester])
    assert spin_until(executor, lambda: len(states) >= 5, 2.0)
    t0, n0 = time.monotonic(), len(states)
    spin_for(executor, 0.5)
    # a 200 Hz timer: its stamps 5 ms apart (the arrival rate is the machine's, not asserted
    # closely: a loaded 2-core VM delivers fewer callbacks)
    stamps = np.array([m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec for m in states[n0:]])
    assert (len(states) - n0) / (time.monotonic() - t0) >= 100.0
    assert np.median(np.diff(stamps)) == pytest.approx(0.005, abs=0.0005)
    msg = states[-1]
    # the joint's true state only: no muscles, no load, nothing in effort (issue 14)
    assert list(msg.name) == ["pam_joint"] and len(msg.position) == len(msg.velocity) == 1
    assert len(msg.effort) == 0
    assert abs(msg.position[0]) < 1e-6 and abs(msg.velocity[0]) < 1e-6  # at rest, P0/P0
    assert fake.rig.true_state()["load_mass"] == 0.0
    assert fake.set_parameters([Parameter("load_mass", value=5.0)])[0].successful
    assert fake.rig.true_state()["load_mass"] == 5.0
    assert fake._fill()[2]["load_mass_kg"] == 5.0  # a /diagnostics value
    spin_for(executor, 0.2)
    assert states[-1].position[0] < -0.01  # the load sags the joint (gravity torque)
    assert not fake.set_parameters([Parameter("load_mass", value=-3.0)])[0].successful
    assert fake.set_parameters([Parameter("load_mass", value=-1.0)])[0].successful  # preset's
    assert fake.rig.true_state()["load_mass"] == 0.0
    executor.shutdown()


def test_the_true_state_is_stamped_when_the_physics_is(graph: Any) -> None:
    """A physics already ahead of the clock (its thread advanced it) is stamped at its own time.

    Stamped at the clock read instead, two states a fraction of a millisecond apart by their
    stamps but milliseconds apart in the physics read as a swing (a stall test under a CPU
    hog measured 828 deg/s from such differences, with no protective stop and tracking
    resumed: the likeliest cause; its peak is now taken from the true speed itself).
    """
    from pam_control.nodes.fake_hardware import FakeHardware

    fake = graph(FakeHardware)
    t_state = time.monotonic() + 0.02
    fake.rig.advance(at=t_state)  # the physics 20 ms ahead of now
    # the stamp is the state's own time on the ROS clock: stamp - t_state = ROS - monotonic,
    # whenever the node reads its clocks (a loaded machine may deschedule this test between
    # its reads and the node's: 7 ms once beside a hog, when this compared with a later read)
    m1 = time.monotonic()
    ros_s = fake.get_clock().now().nanoseconds * 1e-9
    m2 = time.monotonic()
    fake._publish_true_state()
    stamp = fake._msg.header.stamp
    offset = stamp.sec + 1e-9 * stamp.nanosec - t_state
    assert ros_s - m2 - 0.001 <= offset <= ros_s - m1 + 0.001  # stamped at the clock read: -20 ms


@pytest.mark.parametrize(("name", "value", "words"), [
    ("rig_overrides", "{not_a_param: 1}", "not_a_param"),
    ("rig_overrides", "[1, 2]", "mapping"),
    ("rig_overrides", "{pulley_radius: -1.0}", "pulley_radius"),
    ("preset", "moon", "preset"),
    ("can.adc_node_id", 16, "adc_node_id"),
])
def test_bad_rig_parameters_are_refused_with_a_reason(
        graph: Any, name: str, value: Any, words: str) -> None:
    from rclpy.exceptions import ParameterException

    from pam_control.nodes.fake_hardware import FakeHardware

    with pytest.raises((ValueError, ParameterException), match=words):
        graph(FakeHardware, **{name: value})


def test_shutdown_safely_joins_the_emulator_thread(graph: Any) -> None:
    from pam_control.nodes.fake_hardware import FakeHardware

    fake = graph(FakeHardware, rig_overrides='{"valve_tau": 0.01}', seed=3)
    assert fake.host.running and fake.rig.model.params.valve_tau == 0.01
    fake.shutdown_safely()
    assert not fake.host.running
    fake.shutdown_safely()  # idempotent


@pytest.mark.parametrize("executor_kind", ["single", "events"])
def test_composed_smoke_dp_moves_theta_positive_at_200hz(graph: Any, executor_kind: str) -> None:
    """3 s of fake_hardware + valve_driver + angle_sensor in one process, a +30 kPa 'controller'."""
    from sensor_msgs.msg import FluidPressure, JointState

    from pam_control.nodes.angle_sensor import AngleSensor
    from pam_control.nodes.fake_hardware import FakeHardware
    from pam_control.nodes.qos import QOS_CONTROL, QOS_STREAM
    from pam_control.nodes.valve_driver import ValveDriver

    fake = graph(FakeHardware)
    valve = graph(ValveDriver)
    sensor = graph(AngleSensor)
    tester = graph.tester
    pub = tester.create_publisher(FluidPressure, "pressure_command", QOS_CONTROL)
    samples: list[tuple[int, float]] = []
    states: list[Any] = []
    pressures: dict[int, list[float]] = {1: [], 2: []}
    # pressure_command: muscle 1's absolute set pressure, ambient + P0 + 30 kPa
    command = FluidPressure(fluid_pressure=101325.0 + 200e3 + 30e3)

    def on_sample(msg: JointState) -> None:  # the controller's job: one command per sample
        samples.append((msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec,
                        msg.position[0]))
        command.header.stamp = msg.header.stamp
        pub.publish(command)

    tester.create_subscription(JointState, "joint_states", on_sample, QOS_CONTROL)
    tester.create_subscription(JointState, "fake_hardware/true_state", states.append,
                               QOS_STREAM)
    for i, got in pressures.items():
        tester.create_subscription(FluidPressure, f"valve/muscle_{i}/pressure",
                                   lambda m, got=got: got.append(m.fluid_pressure), QOS_STREAM)
    executor = _executor(executor_kind, graph.context, [fake, valve, sensor, tester])
    assert spin_until(executor, lambda: len(samples) >= 10, 3.0)
    n0, accepted0, stale0 = len(samples), valve.accepted, valve.rejected_stale
    t0 = time.monotonic()
    spin_for(executor, 3.0)
    elapsed = time.monotonic() - t0
    rate = (len(samples) - n0) / elapsed
    stamps = np.array([s for s, _ in samples[n0:]])
    gaps = np.diff(stamps) * 1e-9
    sent = len(samples) - n0
    accepted, stale = valve.accepted - accepted0, valve.rejected_stale - stale0
    print(f"{executor_kind}: joint_states {rate:.1f} Hz, gap p50 {np.median(gaps) * 1e3:.2f} ms, "
          f"max {gaps.max() * 1e3:.2f} ms, misses {sensor.misses}, commands {sent}: accepted "
          f"{accepted}, stale {stale}; valve latency {valve.latency_stats()}")
    # the sensor's 200 Hz is its stamps' spacing; the callback rate a loaded machine delivers
    # is a benchmark figure (bench latency), only sanity-checked here (175 Hz seen with a hog)
    # (beside two bursty half-core loads: 152 Hz, median gap 5.8 ms)
    assert 100.0 <= rate <= 205.0
    assert np.median(gaps) == pytest.approx(0.005, abs=0.001)
    # none is refused; most are applied: the loop closes at about the sample rate. On a loaded
    # machine the rest are the machine's, by design: older than max_command_age (20 ms) on
    # arrival (rejected as stale), or superseded in the depth-1 command queue by the next one
    # before this single executor took them (CI run of 8ecced6: 340 of 498 applied; beside two
    # bursty half-core loads 451 of 597, none stale, p50 sample->valve 5.6 ms)
    assert valve.refused == 0 and valve.rejected_nonfinite == 0
    assert accepted >= 0.5 * sent
    # dP > 0 (P1 > P2) turns theta positive: DC gain 0.595 deg/kPa -> about 0.31 rad
    theta = samples[-1][1]
    assert 0.15 < theta < 0.5
    assert states and states[-1].position[0] == pytest.approx(theta, abs=50 * RAD_PER_COUNT)
    # the module's measured pressures, absolute: ambient + P0 +- dP
    assert [pressures[1][-1], pressures[2][-1]] == pytest.approx(
        [101325.0 + 230e3, 101325.0 + 170e3], abs=1e3)
    executor.shutdown()
