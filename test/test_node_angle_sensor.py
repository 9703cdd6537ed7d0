"""angle_sensor alone in-process against an emulated ADC module on a virtual CAN bus."""

from __future__ import annotations

import math
import uuid
from collections.abc import Iterator
from typing import Any

import numpy as np
import pytest
from pam_test_utils import spin_for, spin_until

from pam_control.canbus.bus import open_bus
from pam_control.canbus.codec import CanConfig
from pam_control.canbus.devices import AdcModuleEmulator
from pam_control.nodes.angle_sensor import RAD_PER_COUNT

CFG = CanConfig()


class Pot:
    """ADC plant: returns ``counts`` (or raises it if it is an exception)."""

    def __init__(self, counts: Any = 2148) -> None:
        self.counts = counts

    def sample_adc(self, at: float | None = None) -> int:
        if isinstance(self.counts, Exception):
            raise self.counts
        return self.counts


class Bench:
    """An angle_sensor, optionally an emulated ADC module, and a listening test node."""

    def __init__(self, ctx: Any, pot: Pot | None, interface: str = "inproc",
                 **params: Any) -> None:
        import rclpy
        from diagnostic_msgs.msg import DiagnosticArray
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.parameter import Parameter
        from sensor_msgs.msg import JointState

        from pam_control.nodes.angle_sensor import AngleSensor
        from pam_control.nodes.qos import QOS_CONTROL, QOS_STREAM

        channel = f"as-{uuid.uuid4().hex[:8]}"
        self.interface = interface
        self.module = None
        if pot is not None:
            self.module_bus = open_bus(interface, channel)
            self.module = AdcModuleEmulator(self.module_bus, pot, CFG)
            self.module.start()
        self.node = rclpy.create_node("tester", context=ctx, namespace="pam")
        self.samples: list[tuple[int, Any]] = []
        self.diags: list[Any] = []
        clock = self.node.get_clock()
        self.node.create_subscription(
            JointState, "joint_states",
            lambda m: self.samples.append((clock.now().nanoseconds, m)), QOS_CONTROL)
        self.node.create_subscription(DiagnosticArray, "/diagnostics", self._on_diag, QOS_STREAM)
        overrides = [Parameter("can.channel", value=channel),
                     Parameter("can.interface", value=interface)]
        overrides += [Parameter(k, value=v) for k, v in params.items()]
        self.t_start = clock.now().nanoseconds
        self.sensor = AngleSensor(context=ctx, parameter_overrides=overrides, namespace="pam")
        self.executor = SingleThreadedExecutor(context=ctx)
        self.executor.add_node(self.sensor)
        self.executor.add_node(self.node)

    def _on_diag(self, msg: Any) -> None:
        self.diags += [s for s in msg.status if s.name.endswith("angle_sensor")]

    def close(self) -> None:
        self.sensor.destroy_node()
        self.node.destroy_node()
        self.executor.shutdown()
        if self.module is not None:
            self.module.stop()
            self.module_bus.shutdown()


@pytest.fixture(params=["inproc", "virtual"])
def bench(ros_context: Any, request: Any) -> Iterator[Any]:
    """Benches on pam_control's in-process bus and on python-can's virtual bus."""
    made: list[Bench] = []

    def make(pot: Pot | None = None, **params: Any) -> Bench:
        made.append(Bench(ros_context, pot, request.param, **params))
        return made[-1]

    yield make
    for b in made:
        b.close()


def _stamp_ns(msg: Any) -> int:
    return msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec


def test_calibrated_angle_with_the_sample_stamp(bench: Any) -> None:
    b = bench(Pot(2148))
    assert spin_until(b.executor, lambda: len(b.samples) >= 40, 2.0)
    received_ns, msg = b.samples[-1]
    assert list(msg.name) == ["pam_joint"]
    assert msg.position[0] == pytest.approx(100 * RAD_PER_COUNT, rel=1e-12)
    assert msg.velocity[0] == 0.0
    stamps = [_stamp_ns(m) for _, m in b.samples]
    assert all(b.t_start <= s <= r for s, (r, _) in zip(stamps, b.samples, strict=True))
    gaps = sorted(t1 - t0 for t0, t1 in zip(stamps, stamps[1:], strict=False))
    assert gaps[len(gaps) // 2] == pytest.approx(5e6, abs=1e6)  # 200 Hz steady timer
    # a healthy module: on 'inproc' it answers inline (no miss possible); on 'virtual' from
    # its own thread, which a loaded machine can delay past the 2 ms timeout (10 of 51 ticks
    # once, with a CPU hog on one core and a batch job on the other): late answers are
    # counted as timeouts and never as bad frames, and sampling goes on
    misses = b.sensor.misses
    assert misses["invalid"] == misses["out_of_range"] == misses["bus_error"] == 0, misses
    if b.interface == "inproc":
        assert misses["timeout"] == 0


def test_calibration_parameters_at_runtime(bench: Any) -> None:
    from rclpy.parameter import Parameter

    pot = Pot(2148)
    b = bench(pot, **{"calibration.direction": -1})
    assert spin_until(b.executor, lambda: len(b.samples) >= 3, 2.0)
    assert b.samples[-1][1].position[0] == pytest.approx(-100 * RAD_PER_COUNT)
    # refused while active (closed loop): the old value is kept
    res = b.sensor.set_parameters([Parameter("calibration.direction", value=1)])[0]
    assert not res.successful and "inactive" in res.reason
    assert b.sensor.get_parameter("calibration.direction").value == -1
    b.sensor.trigger_deactivate()
    ok = b.sensor.set_parameters([Parameter("calibration.offset_counts", value=2148.0)])
    assert ok[0].successful
    b.sensor.trigger_activate()
    pot.counts = 2158
    n = len(b.samples)
    assert spin_until(b.executor, lambda: len(b.samples) >= n + 3, 2.0)
    _, last = b.samples[-1]
    assert last.position[0] == pytest.approx(-10 * RAD_PER_COUNT)
    # velocity: backward difference over the stamps (the step shows up once, then 0)
    assert last.velocity[0] == 0.0
    for name, value, words in (("calibration.direction", 2, "+1 or -1"),
                               ("sample_timeout", 0.006, "sample_period"),
                               ("calibration.max_counts", 5000, "can.adc_bits")):
        result = b.sensor.set_parameters([Parameter(name, value=value)])[0]
        assert not result.successful and words in result.reason, result.reason
    assert b.sensor.get_parameter("calibration.direction").value == -1


def test_activate_without_module_is_refused(bench: Any, capfd: Any) -> None:
    b = bench(None, **{"canopen.configure": False})  # no SDO: configure passes
    assert b.sensor._state_label == "inactive"  # configured, activation refused
    assert "activate refused: no heartbeat from the ADC module" in capfd.readouterr().err
    spin_for(b.executor, 0.1)
    assert b.samples == []


def test_configure_without_module_is_refused(bench: Any, capfd: Any) -> None:
    b = bench(None, **{"canopen.sdo_timeout": 0.05})
    assert b.sensor._state_label == "unconfigured"
    err = capfd.readouterr().err
    assert "configure refused: module configuration over SDO refused" in err
    assert "adc module (node 0x20) failed: no answer within 0.05 s" in err
    assert b.sensor._bus is None  # closed again


def test_configure_checks_identity_and_writes_the_heartbeat_time(bench: Any,
                                                                 capfd: Any) -> None:
    b = bench(Pot(2048), **{"canopen.vendor_id": 0x1234})
    assert b.sensor._state_label == "unconfigured"
    assert "its vendor id (0x1018) is 0x0050414d" in capfd.readouterr().err
    good = bench(Pot(2048), **{"can.heartbeat_period_s": 0.05, "heartbeat_timeout": 0.3})
    assert good.sensor._state_label == "active"
    assert good.module.heartbeat_period_s == 0.05
    assert spin_until(good.executor, lambda: len(good.samples) >= 2, 2.0)


def test_dead_sensor_publishes_nothing_and_reports_error(bench: Any) -> None:
    b = bench(Pot(2048), max_consecutive_misses=3)
    assert spin_until(b.executor, lambda: len(b.samples) >= 2, 2.0)
    b.module.stop()  # the module dies while the sensor is active
    n = len(b.samples)
    assert spin_until(b.executor, lambda: any(s.level == b"\x02" for s in b.diags), 2.0)
    assert len(b.samples) <= n + 1
    assert b.sensor.misses["timeout"] >= 3
    error = next(s for s in b.diags if s.level == b"\x02")
    assert "missed" in error.message or "no valid angle" in error.message


def test_invalid_and_implausible_readings_are_not_published(bench: Any) -> None:
    pot = Pot(RuntimeError("wiper broken"))  # module flags SENSOR_FAULT
    b = bench(pot)
    assert spin_until(b.executor, lambda: b.sensor.misses["invalid"] >= 3, 2.0)
    assert b.samples == []
    pot.counts = 0  # a rail: open or shorted wiper
    assert spin_until(b.executor, lambda: b.sensor.misses["out_of_range"] >= 3, 2.0)
    assert b.samples == []
    assert spin_until(b.executor, lambda: any(s.level == b"\x02" for s in b.diags), 2.0)
    pot.counts = 2048
    assert spin_until(b.executor, lambda: len(b.samples) >= 2, 2.0)
    assert b.samples[-1][1].position[0] == 0.0
    assert b.sensor.consecutive_misses == 0


def test_deactivate_stops_sampling(bench: Any) -> None:
    b = bench(Pot(2048))
    assert spin_until(b.executor, lambda: len(b.samples) >= 3, 2.0)
    b.sensor.trigger_deactivate()
    spin_for(b.executor, 0.03)
    n = len(b.samples)
    spin_for(b.executor, 0.1)
    assert len(b.samples) == n
    b.sensor.trigger_activate()
    assert spin_until(b.executor, lambda: len(b.samples) >= n + 3, 2.0)


class DitherPot(Pot):
    """One ADC count of noise: 2148, 2149, 2148, ... (a raw difference gives ±0.23 rad/s)."""

    def __init__(self) -> None:
        super().__init__(2148)
        self.n = 0

    def sample_adc(self, at: float | None = None) -> int:
        self.n += 1
        return 2148 + self.n % 2


def test_velocity_is_filtered_and_effort_unused(bench: Any) -> None:
    b = bench(DitherPot())
    assert spin_until(b.executor, lambda: len(b.samples) >= 60, 3.0)
    vel = [m.velocity[0] for _, m in b.samples[20:]]
    raw = RAD_PER_COUNT / 0.005  # 0.23 rad/s per count at 5 ms
    # first-order low-pass at 10 Hz: an alternating count swings v by a/(2-a) of the raw value
    a = 1.0 - math.exp(-2 * math.pi * 10.0 * 0.005)
    # regular 5 ms samples swing v by a/(2-a) of the raw value; a jittered timer's short and
    # long intervals move single values above that, the median stays at it (the exact bound is
    # test_core_velocity_filter's); unfiltered, every |v| would be the raw 0.23 rad/s
    assert float(np.median(np.abs(vel))) < 1.5 * a / (2 - a) * raw < 0.3 * raw
    assert max(abs(v) for v in vel) < 0.5 * raw
    assert all(len(m.effort) == 0 for _, m in b.samples)
