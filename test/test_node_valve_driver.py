"""valve_driver in-process: Eq. 1 on the frames, applied-command feedback and fault injection.

``pressure_command``, ``valve/applied`` and ``valve/muscle_i/pressure`` carry absolute
pressures (``FluidPressure``'s definition): the command is muscle 1's set pressure
ambient + P0 + ΔP; the tests think in ΔP and :meth:`Rig.command` converts.

Each fault test drives a real ValveDriver node (rclpy, in-process) against an emulated valve
module; the fault tests put the rig physics (``RealtimeRig``) behind the module and sample its
*true* joint speed from a thread, so the speed bound of the controlled stop is measured on the
joint, not inferred. Times are measured from CAN frame stamps and bounded with generous
margins (a loaded 2-core machine): the assertions are about order and bounds, not latency.
"""

from __future__ import annotations

import functools
import math
import os
import threading
import time
import uuid
from collections.abc import Iterator
from typing import Any

import can
import numpy as np
import pytest
from pam_test_utils import spin_for, spin_until, wait_until

from pam_control.canbus.bus import open_bus
from pam_control.canbus.codec import VALVE_STATUS_RPDO_TIMEOUT, CanConfig, decode_valve_setpoints
from pam_control.canbus.devices import FALLBACK_RAMP_PA_S, ValveModuleEmulator
from pam_control.canbus.ramp import DC_GAIN_DEG_PER_KPA, MAX_STEP_S
from pam_control.core.joint import AMBIENT_PA

CFG = CanConfig()
RPDO = CFG.valve_rpdo_id
P0 = 200e3
AMB = AMBIENT_PA
SPEED_LIMIT = 30.0  # deg/s: the driver's default stop_max_speed
# Real-time bound on the measured joint speed: the offline test (test_valve_ramp) shows
# < 30 deg/s with writes every 5 ms, and 26-30 deg/s are measured here on a quiet machine. An
# executor stalled for > 100 ms on a loaded machine lets the module's own fallback ramp start,
# and every late write is a staircase step (up to 0.4 kPa: ~9 deg/s of kick, 22 deg/s per
# kPa), so peaks up to ~45 deg/s were seen with the full suite running; hence 2x. A step
# stop (today's main) gives > 1000 deg/s.
RT_SPEED_BOUND = 2.0 * SPEED_LIMIT
STARVED_GAP_S = 0.025
"""An attempt whose executor (the driver's timers: its stop ramp writes every 5 ms) did not run
for longer than this (5 periods, beyond the watchdog's 20 ms) is *starved*. Offline
(``./run.sh bench stop_gaps``, 40 seeds): write gaps up to 30 ms in 10-30 % of the writes keep
the watchdog stop from 50 kPa under 57 deg/s, gaps up to 60 ms reach 70 deg/s (8 of 40 above
60); in the hog campaign of f390241 (run 3) this test measured 85 deg/s with a stall beyond the
module's 100 ms deadline mid-ramp. Such an attempt measures the machine, not the stop."""
STARVED_ATTEMPTS = 3
"""Attempts of a stop-speed test when the bound is missed by a starved attempt only."""
AT_REST = 3.0  # deg/s: the joint's largest speed while it tracks a constant dP from rest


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


class SpeedProbe:
    """Samples the rig's true joint speed every 2 ms from a thread: (monotonic t, deg/s)."""

    def __init__(self, rig: Any) -> None:
        self.rig = rig
        self.samples: list[tuple[float, float]] = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            now = time.monotonic()
            state = self.rig.true_state(at=now)
            self.samples.append((now, math.degrees(state["omega"])))
            time.sleep(0.002)

    def peak(self, since: float, until: float = math.inf) -> float:
        return max((abs(w) for t, w in self.samples if since <= t <= until), default=0.0)

    def close(self) -> None:
        self._stop.set()
        self._thread.join(1.0)


class Rig:
    """A valve_driver, a test node, an emulated valve module and a CAN sniffer."""

    def __init__(self, ctx: Any, channel: str, interface: str = "inproc", physics: bool = False,
                 module: bool = True, **params: Any) -> None:
        import rclpy
        from diagnostic_msgs.msg import DiagnosticArray
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.parameter import Parameter
        from sensor_msgs.msg import FluidPressure
        from std_msgs.msg import String

        from pam_control.nodes.qos import QOS_CONTROL, QOS_LATCHED, QOS_STREAM
        from pam_control.nodes.valve_driver import ValveDriver

        self.ctx = ctx
        self.module_bus = open_bus(interface, channel)
        self.plant: Any = Plant()
        self.probe: SpeedProbe | None = None
        self.rest_speed = math.nan  # deg/s: the peak while start_at tracked from rest
        if physics:
            from pam_control.rig.cosim import RealtimeRig
            from pam_control.rig.physics import RigModel, RigParams

            self.plant = RealtimeRig(RigModel(RigParams()))
        self.module = ValveModuleEmulator(self.module_bus, self.plant, CFG)
        if module:
            self.module.start()
        self.sniffer = open_bus(interface, channel)
        # Commands are stamped when the test publishes them; on a loaded machine delivery can
        # take tens of ms, which the default 20 ms staleness limit would (rightly) reject.
        # Tests that are not about staleness therefore use a generous limit.
        params.setdefault("max_command_age", 0.5)
        overrides = [Parameter("can.channel", value=channel),
                     Parameter("can.interface", value=interface)]
        overrides += [Parameter(k, value=v) for k, v in params.items()]
        self.driver = ValveDriver(context=ctx, parameter_overrides=overrides, namespace="pam")
        self.node = ctx_node = rclpy.create_node(f"tester_{uuid.uuid4().hex[:6]}", context=ctx,
                                                 namespace="pam")
        self.pub = ctx_node.create_publisher(FluidPressure, "pressure_command", QOS_CONTROL)
        self.pressures: dict[int, list[Any]] = {1: [], 2: []}  # valve/muscle_i/pressure
        self.applied: list[Any] = []
        self.states: list[str] = []
        self.diags: list[Any] = []
        for i, got in self.pressures.items():
            ctx_node.create_subscription(FluidPressure, f"valve/muscle_{i}/pressure", got.append,
                                         QOS_STREAM)
        ctx_node.create_subscription(FluidPressure, "valve/applied", self.applied.append,
                                     QOS_STREAM)
        ctx_node.create_subscription(String, "valve/state", lambda m: self.states.append(m.data),
                                     QOS_LATCHED)
        ctx_node.create_subscription(DiagnosticArray, "/diagnostics", self._on_diag, QOS_STREAM)
        self.executor = SingleThreadedExecutor(context=ctx)
        self.spins: list[float] = []  # monotonic time of every spin_once return
        spin_once = self.executor.spin_once

        def recorded_spin(timeout_sec: float | None = None) -> None:
            spin_once(timeout_sec=timeout_sec)
            self.spins.append(time.monotonic())

        self.executor.spin_once = recorded_spin  # type: ignore[method-assign]
        self.history: list[tuple[float, float, float]] = []  # every frame frames() returned
        self.executor.add_node(self.driver)
        self.executor.add_node(ctx_node)
        self.FluidPressure = FluidPressure
        # let the publisher and subscriptions match before the first command
        spin_until(self.executor, lambda: self.pub.get_subscription_count() > 0, 5.0)

    def _on_diag(self, msg: Any) -> None:
        self.diags += [s for s in msg.status if s.name.endswith("valve_driver")]

    def diag_says(self, *words: str, level: bytes | None = None) -> bool:
        return any(all(w in s.message for w in words) and (level is None or s.level == level)
                   for s in self.diags)

    def command(self, dp: float, age: float = 0.0, stamp_ns: int | None = None,
                pub: Any = None, p0: float = P0) -> None:
        """Publish the pressure_command of ``dp``: ambient + ``p0`` + dp [Pa absolute]."""
        self.command_abs(AMB + p0 + dp, age, stamp_ns, pub)

    def command_abs(self, p1_abs: float, age: float = 0.0, stamp_ns: int | None = None,
                    pub: Any = None) -> None:
        msg = self.FluidPressure()
        ns = self.node.get_clock().now().nanoseconds - int(age * 1e9)
        ns = ns if stamp_ns is None else stamp_ns
        from pam_control.nodes.qos import set_stamp  # rclpy: imported lazily
        set_stamp(msg.header.stamp, ns)
        msg.fluid_pressure = p1_abs
        (pub or self.pub).publish(msg)

    def stream(self, dp: float, duration: float, period: float = 0.005) -> float:
        """Publish ``dp`` every ``period`` while spinning for ``duration``; return the last t."""
        end = time.monotonic() + duration
        last = time.monotonic()
        while time.monotonic() < end:
            self.command(dp)
            last = time.monotonic()
            spin_for(self.executor, period, period=0.001)
        return last

    def track(self, dp: float, duration: float, timeout: float = 2.0) -> None:
        """Stream ``dp`` for ``duration``, then on until the driver tracks it.

        A machine stall beyond the module's 100 ms RPDO deadline makes the module fall back
        and the driver continue that as a stop: the next commands resume tracking.
        """
        self.stream(dp, duration)
        end = time.monotonic() + timeout
        while self.driver._guard.state != "tracking" and time.monotonic() < end:
            self.stream(dp, 0.05)
        assert self.driver._guard.state == "tracking"

    def start_at(self, dp: float = 50e3) -> None:
        """Track ``dp`` with the rig at rest at its equilibrium (θ ≈ 0.595 deg/kPa · dP).

        At rest when the fault comes: a machine stall while tracking makes the driver hold and
        resume, a kick this lightly damped joint rings with for about a second (a fault test
        then measures that ringing as its stop's speed). The joint is set to rest again until
        it stayed still for the whole tracking window (:data:`AT_REST`), up to 3 times.
        """
        self.track(dp, 0.1)
        for _ in range(3):
            with self.plant.lock:
                model = self.plant.model
                self.plant._advance(time.monotonic())
                model.reset(math.radians(DC_GAIN_DEG_PER_KPA * dp * 1e-3))
                model.set_valve_setpoints(P0 + dp, P0 - dp)
            if self.probe is None:
                self.probe = SpeedProbe(self.plant)
            t = time.monotonic()
            self.track(dp, 0.2)
            self.rest_speed = self.probe.peak(since=t)
            if self.rest_speed < AT_REST:
                break

    def settle(self, predicate: Any, timeout: float = 2.0) -> bool:
        return spin_until(self.executor, predicate, timeout)

    def wait_state(self, state: str, timeout: float = 5.0) -> bool:
        return self.settle(lambda: self.driver._guard.state == state, timeout)

    def frames(self, timeout: float = 0.0) -> list[tuple[float, float, float]]:
        """All RPDO1 frames seen so far: (time.time() stamp, P1, P2)."""
        out = []
        while (msg := self.sniffer.recv(timeout)) is not None:
            if msg.arbitration_id == RPDO:
                sp = decode_valve_setpoints(CFG, bytes(msg.data))
                out.append((msg.timestamp, sp.p1_pa, sp.p2_pa))
        self.history += out
        return out

    def longest_spin_gap(self, since: float, ignore: tuple[float, float] | None = None) -> float:
        """Longest time [s] the executor did not run after ``since`` (monotonic), up to now.

        A gap overlapping ``ignore`` (an injected stall: nothing spins on purpose) is left out.
        """
        times = [since, *(t for t in self.spins if t > since), time.monotonic()]
        return max((b - a for a, b in zip(times, times[1:], strict=False)
                    if ignore is None or b < ignore[0] or a > ignore[1]), default=0.0)

    def keep_evidence(self, name: str) -> str:
        """Write the probe's speeds, the spins, the frames and states to ``$PAM_TEST_EVIDENCE_DIR``.

        Returns the file written, or "" without that variable (``tools/hog_suite.sh`` sets it).
        """
        out = os.environ.get("PAM_TEST_EVIDENCE_DIR")
        if not out:
            return ""
        self.frames()
        os.makedirs(out, exist_ok=True)
        path = os.path.join(out, f"{name}_{time.time():.3f}.npz")
        samples = self.probe.samples if self.probe is not None else []
        np.savez(path, speed=np.asarray(samples, dtype=float).reshape(-1, 2),
                 spins=np.asarray(self.spins), frames=np.asarray(self.history).reshape(-1, 3),
                 states=np.asarray(self.states, dtype=str),
                 wall_minus_monotonic=time.time() - time.monotonic())
        return path

    def close(self) -> None:
        if self.probe is not None:
            self.probe.close()
        self.driver.destroy_node()
        self.node.destroy_node()
        self.executor.shutdown()
        self.module.stop()
        self.module_bus.shutdown()
        self.sniffer.shutdown()


def show(capfd: Any, text: str) -> None:
    """Print a measurement past pytest's capture (run with -s to see it), with the test name."""
    import sys

    with capfd.disabled():
        print(f"{sys._getframe(1).f_code.co_name}: {text}")


class Starved(Exception):
    """A stop-speed bound missed while the executor was starved (:data:`STARVED_GAP_S`)."""


def check_stop_speed(rig: Any, peak: float, since: float, name: str,
                     ignore: tuple[float, float] | None = None) -> None:
    """Assert ``peak`` [deg/s] < :data:`RT_SPEED_BOUND`; a starved miss is :class:`Starved`.

    ``since``: the monotonic start of the measured stop; ``ignore``: an injected stall's interval
    (:meth:`Rig.longest_spin_gap`). A miss keeps the run's evidence (:meth:`Rig.keep_evidence`).
    """
    if peak < RT_SPEED_BOUND:
        return
    gap = rig.longest_spin_gap(since, ignore)
    kept = rig.keep_evidence(name)
    what = (f"peak joint speed {peak:.1f} deg/s, bound {RT_SPEED_BOUND:.0f}; the executor's "
            f"longest gap {gap * 1e3:.0f} ms" + (f"; evidence kept: {kept}" if kept else ""))
    if gap > STARVED_GAP_S:
        raise Starved(what)
    raise AssertionError(what)


def rerun_when_starved(test: Any) -> Any:
    """Run a stop-speed test up to :data:`STARVED_ATTEMPTS` times while it is :class:`Starved`.

    An attempt that misses the bound without starvation fails at once; one within it passes.
    Each starved attempt is printed (past pytest's capture); all of them starved fails.
    """
    @functools.wraps(test)
    def run(**kwargs: Any) -> None:
        misses = []
        for attempt in range(1, STARVED_ATTEMPTS + 1):
            try:
                return test(**kwargs)
            except Starved as exc:
                misses.append(f"attempt {attempt}: {exc}")
                kwargs["physics_rig"].close_all()
                capfd = kwargs.get("capfd")
                if capfd is not None:
                    capfd.readouterr()  # a retry's log checks see its own output only
                    with capfd.disabled():
                        print(f"{test.__name__}: starved attempt {attempt}: {exc}")
        pytest.fail("every attempt starved: " + "; ".join(misses))

    return run


def ramp_checks(frames: list[tuple[float, float, float]], start: float) -> float:
    """Check the frames go monotonically from ΔP ``start`` to 0; return when the safe one came."""
    dps = [0.5 * (p1 - p2) for _, p1, p2 in frames]
    assert dps and dps[-1] == 0.0, dps[-5:]
    sign = math.copysign(1.0, start)
    # monotone (1 Pa of round-off)
    assert all(sign * b <= sign * a + 1.0 for a, b in zip(dps, dps[1:], strict=False))
    assert sign * max(dps, key=lambda d: sign * d) <= abs(start) + 1.0
    return next(t for (t, _, _), d in zip(frames, dps, strict=True) if d == 0.0)


WRITE_STEP_PA = 100e3 * MAX_STEP_S
"""Largest dP change of one write of a driver ramp: its S-curve stays below 100 kPa/s (2.5x the
default stop rate of 40.3 kPa/s), over at most ``MAX_STEP_S`` per write."""


def assert_ramps_down(frames: list[tuple[float, float, float]], t_from: float,
                      dp_from: float) -> None:
    """Check no write drops dP faster than a ramp can: one driver write or the module's fallback.

    From ``dp_from`` [Pa] written at ``t_from`` (``time.time()``), each frame's dP may fall by
    at most :data:`WRITE_STEP_PA` or the module's fallback ramp over the time since the last
    frame (``FALLBACK_RAMP_PA_S`` x dt), plus one count of the frame: a command applied as a
    step (a rogue's value, a jump to the safe state) falls further.
    """
    t_prev, d_prev = t_from, dp_from
    for t, p1, p2 in frames:
        d = 0.5 * (p1 - p2)
        allowed = max(WRITE_STEP_PA, FALLBACK_RAMP_PA_S * (t - t_prev)) + CFG.pressure_pa_per_count
        assert d_prev - d <= allowed, (f"dP fell {d_prev - d:.0f} Pa in {t - t_prev:.3f} s "
                                       f"(at most {allowed:.0f} Pa for a ramp)")
        t_prev, d_prev = t, d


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


@pytest.fixture
def physics_rig(ros_context: Any) -> Iterator[Any]:
    """Make rigs with the joint physics behind the module (inproc bus)."""
    rigs: list[Rig] = []

    def make(**params: Any) -> Rig:
        rig = Rig(ros_context, f"vd-{uuid.uuid4().hex[:8]}", "inproc", physics=True, **params)
        rigs.append(rig)
        return rig

    def close_all() -> None:
        while rigs:
            rigs.pop().close()

    make.close_all = close_all  # type: ignore[attr-defined]
    yield make
    close_all()


# --- normal operation ----------------------------------------------------------------------
def test_eq1_on_the_frames_and_the_applied_feedback(make_rig: Any) -> None:
    rig = make_rig()
    rig.frames()
    rig.command(50e3)
    assert rig.settle(lambda: rig.driver.accepted == 1)
    stamp_ns = rig.node.get_clock().now().nanoseconds
    rig.command(-200e3, stamp_ns=stamp_ns)  # the limit itself: P1 = p_min, P2 = p_max
    assert rig.settle(lambda: rig.driver.accepted == 2)
    written = [(p1, p2) for _, p1, p2 in rig.frames()]
    assert (250e3, 150e3) in written and (0.0, 400e3) in written
    assert written.index((250e3, 150e3)) < written.index((0.0, 400e3))
    # valve/applied: the applied command as sent (P1 absolute = ambient + P0 + dP: ambient for
    # P1 = 0 gauge) with the command's own stamp; valve/state: tracking
    assert rig.settle(lambda: any(m.fluid_pressure == AMB for m in rig.applied))
    msg = next(m for m in rig.applied if m.fluid_pressure == AMB)
    assert msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec == stamp_ns
    assert AMB + P0 + 50e3 in [m.fluid_pressure for m in rig.applied]
    assert rig.settle(lambda: rig.states and rig.states[-1] == "tracking")
    assert rig.states[0] in ("idle", "tracking")  # latched: the newest state on joining
    assert rig.driver.latency_samples_ns().size == 2
    assert 0.0 < rig.driver.latency_stats()["max"] < 0.5
    # the module received and applied them (NMT started by the activation); on 'virtual' the
    # module answers from its own thread, so wait for it
    assert wait_until(lambda: (250e3, 150e3) in rig.module.plant.setpoints, 2.0)


def test_stale_commands_are_dropped_without_a_stop(make_rig: Any) -> None:
    rig = make_rig()
    d = rig.driver
    now = rig.node.get_clock().now().nanoseconds
    rig.command(20e3, stamp_ns=now)
    assert rig.settle(lambda: d.accepted == 1)
    rig.command(10e3, age=2.0)  # max_command_age is 0.5 s here (see Rig)
    assert rig.settle(lambda: d.rejected_stale == 1)
    rig.command(30e3, stamp_ns=now - 1_000_000)  # fresh, but older than the last accepted
    assert rig.settle(lambda: d.rejected_stale == 2)
    assert d.accepted == 1 and d._guard.latched is None
    written = {(p1, p2) for _, p1, p2 in rig.frames()}
    assert (220e3, 180e3) in written and (210e3, 190e3) not in written


def test_measured_pressures_and_heartbeat(make_rig: Any) -> None:
    rig = make_rig()
    sync = can.Message(arbitration_id=CFG.sync_id, data=b"\x01", is_extended_id=False)
    deadline = time.monotonic() + 2.0
    while not all(rig.pressures.values()) and time.monotonic() < deadline:
        rig.sniffer.send(sync)
        spin_for(rig.executor, 0.02)
    # the module's gauge 201/199 kPa, absolute on the topics, one stamp for both muscles
    m1, m2 = rig.pressures[1][-1], rig.pressures[2][-1]
    assert (m1.fluid_pressure, m2.fluid_pressure) == (AMB + 201e3, AMB + 199e3)
    assert m1.header.stamp == m2.header.stamp and m1.variance == 0.0  # 0: unknown
    spin_for(rig.executor, 0.5)  # > heartbeat_timeout: the module's heartbeats keep it alive
    assert not rig.driver._module.lost
    rig.module.stop()  # the module dies
    assert rig.settle(lambda: any(s.level == b"\x02" and "heartbeat" in s.message
                                  for s in rig.diags), 2.0)


def test_every_pressure_on_the_topics_is_absolute_ambient_plus_p0_plus_dp(make_rig: Any) -> None:
    """valve/applied = ambient + P0 + applied dP (>= 0, a pressure); P2 follows from Eq. 1."""
    rig = make_rig()
    dps = (-200e3, -60e3, 0.0, 35e3, 200e3)
    for k, dp in enumerate(dps):
        rig.command(dp)
        assert rig.settle(lambda k=k: rig.driver.accepted == k + 1)
    assert rig.settle(lambda: len({m.fluid_pressure for m in rig.applied}) >= len(dps))
    values = [m.fluid_pressure for m in rig.applied]
    assert all(v >= 0.0 for v in values) and min(values) == AMB  # P1 = p_min = 0 gauge
    assert {AMB + P0 + dp for dp in dps} <= set(values)
    written = [(p1, p2) for _, p1, p2 in rig.frames()]
    assert all((P0 + dp, P0 - dp) in written for dp in dps)  # Eq. 1 of the derived dP


def test_a_gauge_or_sub_ambient_command_is_refused_in_absolute_pa(make_rig: Any) -> None:
    """A dP or a gauge pressure sent as the command is below ambient + p_min: refused, stop."""
    rig = make_rig()
    rig.command(10e3)
    assert rig.settle(lambda: rig.driver.accepted == 1)
    rig.command_abs(10e3)  # today's dP of 10 kPa on the wire: 10 kPa absolute = near vacuum
    assert rig.settle(lambda: rig.driver._guard.latched is not None)
    assert rig.driver.accepted == 1 and rig.driver.refused == 1
    assert rig.settle(lambda: rig.diag_says("refused_range", "10000 Pa absolute",
                                            f"[{AMB:g}, {AMB + 2 * P0:g}] Pa absolute",
                                            level=b"\x02"), 2.0)
    assert not any(p1 < 200e3 - 1.0 for _, p1, _ in rig.frames())  # never applied


def test_p0_is_the_joint_descriptions_and_the_old_parameter_is_refused(
        make_rig: Any, ros_context: Any) -> None:
    from rclpy.parameter import Parameter

    from pam_control.nodes.valve_driver import ValveDriver

    rig = make_rig(**{"joint.p0": 180e3, "can.valve_safe_pa": 180e3})
    rig.frames()
    rig.command(0.0, p0=180e3)  # ambient + 180 kPa
    assert rig.settle(lambda: rig.driver.accepted == 1)
    rig.command(20e3, p0=180e3)  # (QOS_CONTROL keeps the newest command only)
    assert rig.settle(lambda: rig.driver.accepted == 2)
    written = [(p1, p2) for _, p1, p2 in rig.frames()]
    assert (180e3, 180e3) in written and (200e3, 160e3) in written  # Eq. 1 about 180 kPa
    assert (P0, P0) not in written and (220e3, 180e3) not in written  # never the default's
    assert rig.settle(lambda: AMB + 200e3 in [m.fluid_pressure for m in rig.applied])
    with pytest.raises(ValueError, match="'p0' was removed.*joint.p0"):
        ValveDriver(context=ros_context, parameter_overrides=[Parameter("p0", value=180e3)])


def test_vent_needs_the_module_fallback_to_agree(ros_context: Any) -> None:
    from rclpy.parameter import Parameter

    from pam_control.nodes.valve_driver import ValveDriver

    with pytest.raises(ValueError, match="can.valve_safe_pa"):
        ValveDriver(context=ros_context, parameter_overrides=[
            Parameter("safe_state", value="vent"), Parameter("p_min", value=10e3)])


# --- fault injection: timing faults ----------------------------------------------------------
@rerun_when_starved
def test_fault_watchdog_holds_then_ramps_to_p0_under_the_speed_limit(
        physics_rig: Any, capfd: Any) -> None:
    rig = physics_rig()
    rig.start_at(50e3)
    rig.frames()
    last = rig.stream(50e3, 0.05)
    t_last = time.time() - (time.monotonic() - last)
    assert rig.wait_state("hold", 1.0)
    assert rig.wait_state("ramping", 1.0)
    assert rig.wait_state("safe", 4.0)
    frames = rig.frames()
    held = [f for f in frames if (f[1], f[2]) == (250e3, 150e3) and f[0] > t_last]
    first_ramp = next(f for f in frames if (f[1], f[2]) != (250e3, 150e3) and f[0] > t_last)
    # held at least command_timeout + watchdog_hold (20 + 100 ms), minus frame-stamp jitter
    assert held and first_ramp[0] - t_last >= 0.110
    t_safe = ramp_checks([f for f in frames if f[0] >= first_ramp[0]], 50e3)
    # the ramp takes 50 kPa / 40.3 kPa/s + 0.15 s = 1.39 s; 1 s of slack for a loaded machine
    assert 1.2 <= t_safe - first_ramp[0] <= 2.5
    peak = rig.probe.peak(since=last)
    show(capfd, f"watchdog stop from 29.8 deg: peak joint speed {peak:.1f} deg/s")
    check_stop_speed(rig, peak, last, "watchdog_stop")
    # (a stall of this process beyond the module's deadline re-labels the ramp once: it then
    # continues from the module's fallback output, 'ramping' twice in a row)
    assert rig.settle(lambda: _state_names(rig)[-3:] == ["hold", "ramping", "safe"],
                      2.0), rig.states
    assert rig.settle(lambda: rig.diag_says("watchdog", "holding"), 2.0)
    assert "watchdog: no valid pressure_command" in capfd.readouterr().err
    # recovery: the controller comes back at 10 kPa: the applied dP slews there (resuming)
    t_resume = time.monotonic()
    rig.frames()
    n_states, fallbacks = len(rig.states), rig.driver.module_fallbacks
    end = time.monotonic() + 2.0  # 10 kPa at 25 kPa/s: 0.4 s, slower if commands come late
    while rig.driver._guard.state != "tracking" and time.monotonic() < end:
        rig.stream(10e3, 0.05)
    assert rig.driver._guard.state == "tracking"
    assert rig.settle(lambda: [s.split(":")[0] for s in rig.states[n_states:]][-2:]
                      == ["resuming", "tracking"], 2.0), rig.states[n_states:]
    assert rig.settle(lambda: rig.diag_says("resuming"), 2.0)
    # a slew, not a step: every write moves dP up by at most resume_rate x two periods (a late
    # write does not catch up; + one count of the frame's pressure_pa_per_count), 0 -> 10 kPa
    resumed = rig.frames()
    dps = [0.5 * (p1 - p2) for _, p1, p2 in resumed]
    steps = np.diff(dps)
    assert dps[-1] == 10e3, dps
    assert np.all(steps <= 25e3 * MAX_STEP_S + CFG.pressure_pa_per_count), dps
    if np.any(steps < 0.0):
        # down only when this process stalled beyond the module's deadline mid-slew: the module
        # fell back, the driver went on from its output as a stop, then resumed (the hog
        # campaign of 42fd03c, run 2); and no faster than a ramp
        assert rig.driver.module_fallbacks > fallbacks, dps
        assert_ramps_down(resumed[1:], resumed[0][0], dps[0])
        show(capfd, f"resume interrupted by a module fallback: dP fell to {min(dps[1:]):.0f} Pa "
             "on the way")
    peak = rig.probe.peak(since=t_resume)
    show(capfd, f"resume by slew: peak joint speed {peak:.1f} deg/s")
    check_stop_speed(rig, peak, t_resume, "watchdog_resume")


def test_fault_controller_stall_within_the_hold_resumes_bumplessly(physics_rig: Any) -> None:
    rig = physics_rig(command_timeout=0.02, watchdog_hold=0.15)
    rig.start_at(50e3)
    rig.frames()
    trips = rig.driver.watchdog_trips
    spin_for(rig.executor, 0.08)  # a 80 ms stall of the controller: > command_timeout
    assert rig.driver.watchdog_trips == trips + 1 and rig.driver._guard.state == "hold"
    rig.stream(50e3, 0.1)
    assert rig.driver._guard.state == "tracking"
    assert {(p1, p2) for _, p1, p2 in rig.frames()} == {(250e3, 150e3)}  # no ramp, no P0
    assert "hold" in [s.split(":")[0] for s in rig.states]
    assert rig.probe.peak(since=0.0) < 5.0  # the joint never moved


def _state_names(rig: Any) -> list[str]:
    """Return the ``valve/state`` names seen (reasons dropped, a repeated name once)."""
    names = [s.split(":")[0] for s in rig.states]
    return [n for i, n in enumerate(names) if i == 0 or n != names[i - 1]]


def _module_dp(rig: Any) -> float:
    p1, p2 = rig.module.setpoints
    return 0.5 * (p1 - p2)


@rerun_when_starved
def test_fault_driver_stall_mid_stop_continues_from_the_modules_fallback(
        physics_rig: Any, capfd: Any) -> None:
    """The driver stalls 0.4 s in its stop ramp: it goes on from the module's fallback output.

    Past the module's 100 ms RPDO deadline the module's own ramp (25 kPa/s) moves the outputs
    on; the driver, back, continues from where that ramp has taken them (EMCY 0x8250 and its
    time), not from its own last pair 7 kPa behind: no step back, no kick of the joint.
    """
    rig = physics_rig()
    rig.start_at(50e3)
    rig.stream(50e3, 0.05)
    assert rig.wait_state("ramping", 1.0)
    spin_for(rig.executor, 0.3)
    rig.frames()
    n0, fallbacks = rig.module.timeouts, rig.driver.module_fallbacks  # set-up stalls count too
    t_stall = time.monotonic()
    time.sleep(0.4)  # nothing spins the driver: its process is stalled
    t_back = time.monotonic()
    dp_module = _module_dp(rig)
    last_written = rig.driver._guard.applied_dp
    assert rig.module.timeouts == n0 + 1 and dp_module < last_written - 2e3  # the module went on
    assert rig.wait_state("safe", 5.0)
    frames = rig.frames()
    dps = [0.5 * (p1 - p2) for _, p1, p2 in frames]
    # the first pair after the stall is the module's output (it ramped on for a few ms more
    # before the driver's first write), never the driver's own pair from before the stall
    assert dp_module - 1.5e3 <= dps[0] <= dp_module + 200.0, (dps[0], dp_module, last_written)
    ramp_checks(frames, dps[0])
    peak = rig.probe.peak(since=t_stall)
    show(capfd, f"driver stall of 0.4 s mid-stop: module at {dp_module * 1e-3:.1f} kPa, driver "
         f"resumed at {dps[0] * 1e-3:.1f} kPa (its own pair {last_written * 1e-3:.1f}); peak "
         f"joint speed {peak:.1f} deg/s")
    check_stop_speed(rig, peak, t_stall, "driver_stall_mid_stop", ignore=(t_stall, t_back))
    # the injected stall's fallback; a later stall of the machine beyond the module's deadline
    # falls back once more by the same path (a fresh-clone CI beside a hog: 2, 0.77 s later)
    assert fallbacks + 1 <= rig.driver.module_fallbacks <= fallbacks + 2
    assert rig.settle(lambda: rig.diag_says("module_fallback") or rig.diag_says("fell back"),
                      2.0)
    assert "valve module fell back to its safe output (EMCY 0x8250" in capfd.readouterr().err
    assert rig.driver._guard.latched is None  # not latched: the controller may come back


@rerun_when_starved
def test_fault_driver_stall_while_tracking_resumes_from_the_modules_fallback(
        physics_rig: Any, capfd: Any) -> None:
    """The driver stalls 0.4 s while tracking 50 kPa: commands resume from the module's output.

    The module fell back meanwhile; the commands come back by the slew from its output, not by
    a step back to 50 kPa.
    """
    rig = physics_rig(max_command_age=0.05)
    rig.start_at(50e3)
    rig.frames()
    n0, fallbacks = rig.module.timeouts, rig.driver.module_fallbacks  # set-up stalls count too
    t_stall = time.monotonic()
    time.sleep(0.4)  # the whole process (driver and controller) is stalled
    t_back = time.monotonic()
    dp_module = _module_dp(rig)
    assert rig.module.timeouts == n0 + 1 and dp_module < 50e3 - 5e3
    rig.stream(50e3, 0.2)
    assert "resuming" in [s.split(":")[0] for s in rig.states]
    end = time.monotonic() + 3.0
    while rig.driver._guard.state != "tracking" and time.monotonic() < end:
        rig.stream(50e3, 0.05)
    assert rig.driver._guard.state == "tracking"
    dps = [0.5 * (p1 - p2) for _, p1, p2 in rig.frames()]
    assert dp_module - 1.5e3 <= dps[0] <= dp_module + 1.5e3, (dps[0], dp_module)
    assert all(b >= a - 1.0 for a, b in zip(dps, dps[1:], strict=False))  # a slew up, no dip
    peak = rig.probe.peak(since=t_stall)
    show(capfd, f"driver stall of 0.4 s while tracking: module at {dp_module * 1e-3:.1f} kPa, "
         f"first write {dps[0] * 1e-3:.1f} kPa; peak joint speed {peak:.1f} deg/s")
    check_stop_speed(rig, peak, t_stall, "driver_stall_tracking", ignore=(t_stall, t_back))
    # the injected stall's fallback; a later stall of the machine beyond the module's deadline
    # falls back once more by the same path (a fresh-clone CI beside a hog: 2, 0.77 s later)
    assert fallbacks + 1 <= rig.driver.module_fallbacks <= fallbacks + 2


@rerun_when_starved
def test_fault_deactivate_ramps_and_reactivation_recovers(physics_rig: Any, capfd: Any) -> None:
    rig = physics_rig()
    rig.start_at(-50e3)
    rig.frames()
    t0 = time.monotonic()
    rig.driver.trigger_deactivate()
    assert time.monotonic() - t0 < 0.5  # the transition does not block on the ramp
    rig.command(-50e3)  # inactive: ignored
    assert rig.wait_state("safe", 4.0)
    frames = rig.frames()
    ramp_checks(frames, -50e3)
    peak = rig.probe.peak(since=t0)
    show(capfd, f"peak joint speed {peak:.1f} deg/s (before: {rig.rest_speed:.1f})")
    check_stop_speed(rig, peak, t0, "deactivate")
    spin_for(rig.executor, 0.05)
    assert {(p1, p2) for _, p1, p2 in rig.frames()} == {(P0, P0)}  # held while inactive
    rig.driver.trigger_activate()
    assert rig.driver._state_label == "active" and rig.driver._guard.state == "idle"
    n = rig.driver.accepted
    rig.command(-5e3)
    assert rig.settle(lambda: rig.driver.accepted == n + 1)


def test_fault_shutdown_blocks_on_a_bounded_ramp(physics_rig: Any, capfd: Any) -> None:
    rig = physics_rig()
    rig.start_at(50e3)
    rig.frames()
    t0 = time.monotonic()
    rig.driver.shutdown_safely()  # what run_node does on SIGINT/SIGTERM, before destroy
    took = time.monotonic() - t0
    frames = rig.frames()
    ramp_checks(frames, 50e3)
    assert 1.2 <= took <= rig.driver.get_parameter("shutdown_ramp_max").value + 0.5
    peak = rig.probe.peak(since=t0)
    show(capfd, f"peak joint speed {peak:.1f} deg/s (before: {rig.rest_speed:.1f})")
    assert peak < RT_SPEED_BOUND
    assert rig.module.setpoints == (P0, P0)


def test_shutdown_ramp_is_compressed_to_shutdown_ramp_max(make_rig: Any) -> None:
    rig = make_rig(shutdown_ramp_max=0.3, safe_state="vent", p_min=0.0,
                   **{"can.valve_safe_pa": 0.0})
    rig.command(100e3)
    assert rig.settle(lambda: rig.driver.accepted == 1)
    t0 = time.monotonic()
    rig.driver.shutdown_safely()
    assert time.monotonic() - t0 <= 0.3 + 0.3
    frames = rig.frames()
    assert (frames[-1][1], frames[-1][2]) == (0.0, 0.0) and len(frames) >= 5


# --- fault injection: commands that are refused ---------------------------------------------
@pytest.mark.parametrize("bad, key, words", [
    (math.nan, "refused_nonfinite", "non-finite"),
    (1e12, "refused_range", "non-physical"),
    ("future", "refused_future", "in the future"),
])
@rerun_when_starved
def test_fault_refused_command_leads_to_a_latched_controlled_stop(
        physics_rig: Any, capfd: Any, bad: Any, key: str, words: str) -> None:
    rig = physics_rig()
    rig.start_at(50e3)
    rig.frames()
    t0 = time.monotonic()
    if bad == "future":
        # a rogue stamping its commands ahead (the audit's: 9 ms, which locked the controller
        # out). 200 ms ahead here: a 9 ms lead is under the tolerance by the time a loaded
        # machine delivers it (seen beside two bursty loads: not refused); the threshold
        # itself is test_valve_guard's
        rig.command(50e3, age=-0.2)
    else:
        rig.command(bad)
    assert rig.wait_state("ramping", 1.0)
    assert time.monotonic() - t0 < 0.5
    rig.stream(50e3, 0.1)  # the controller carries on: ignored (latched)
    assert rig.wait_state("safe", 4.0)
    frames = rig.frames()
    assert not any(p1 in (400e3, 0.0) for _, p1, _ in frames)  # never clamped and applied
    ramp_checks(frames, 50e3)
    peak = rig.probe.peak(since=t0)
    show(capfd, f"peak joint speed {peak:.1f} deg/s (before: {rig.rest_speed:.1f})")
    check_stop_speed(rig, peak, t0, key)
    assert rig.settle(lambda: rig.diag_says(key, words, "latched", level=b"\x02"), 2.0)
    assert words in capfd.readouterr().err
    assert rig.driver._guard.latched and key in rig.states[-1]
    # recovery: only an explicit re-activation clears the latch
    rig.driver.trigger_deactivate()
    rig.driver.trigger_activate()
    n = rig.driver.accepted
    rig.command(1e3)
    assert rig.settle(lambda: rig.driver.accepted == n + 1)


@rerun_when_starved
def test_fault_second_publisher_is_refused(physics_rig: Any, capfd: Any) -> None:
    from pam_control.nodes.qos import QOS_CONTROL

    rig = physics_rig()
    rig.start_at(50e3)
    import rclpy

    rogue_node = rclpy.create_node("rogue", context=rig.ctx, namespace="pam")
    rig.executor.add_node(rogue_node)
    rogue = rogue_node.create_publisher(rig.FluidPressure, "pressure_command", QOS_CONTROL)
    assert rig.settle(lambda: rogue.get_subscription_count() > 0, 5.0)
    rig.frames()
    t0 = time.monotonic()
    rig.command(20e3, pub=rogue)  # plausible value from a second publisher
    rig.stream(50e3, 0.05)
    assert rig.wait_state("safe", 4.0)
    assert time.monotonic() - t0 < 4.0
    frames = rig.frames()
    first = next(i for i, f in enumerate(frames) if (f[1], f[2]) != (250e3, 150e3))
    moved = frames[first:]
    # the rogue's 20 kPa was never applied: from the last 50 kPa write on, dP only ramps down
    # (a stall beyond the module's deadline lets its own fallback ramp move it first)
    anchor = frames[first - 1][0] if first else time.time() - (time.monotonic() - t0)
    assert_ramps_down(moved, anchor, 50e3)
    ramp_checks(moved, 50e3)
    peak = rig.probe.peak(since=t0)
    show(capfd, f"peak joint speed {peak:.1f} deg/s (before: {rig.rest_speed:.1f})")
    check_stop_speed(rig, peak, t0, "second_publisher")
    assert rig.settle(lambda: rig.diag_says("refused_publisher", "publishers"), 2.0)
    assert "/pam/rogue" in capfd.readouterr().err
    # recovery: rogue gone + re-activation
    rogue_node.destroy_publisher(rogue)
    rig.executor.remove_node(rogue_node)
    rogue_node.destroy_node()
    assert rig.settle(lambda: rig.driver.count_publishers("/pam/pressure_command") == 1, 5.0)
    rig.driver.trigger_deactivate()
    rig.driver.trigger_activate()
    n = rig.driver.accepted
    rig.command(1e3)
    assert rig.settle(lambda: rig.driver.accepted == n + 1)


def test_tracking_reads_the_graph_only_every_tenth_poll(make_rig: Any) -> None:
    """The one-owner check costs no graph query per command once the owner is confirmed."""
    from pam_control.nodes.valve_driver import GRAPH_POLLS

    rig = make_rig()
    d = rig.driver
    rig.track(10e3, 0.1)
    assert rig.settle(lambda: d._core.owner.confirmed, 2.0)
    assert d._core.owner.matched == 1  # the subscription's matched event (Iron and newer)
    queries = []
    for name in ("count_publishers", "get_publishers_info_by_topic"):
        method = getattr(d, name)

        def counted(*args: Any, _method: Any = method, _name: str = name) -> Any:
            queries.append(_name)
            return _method(*args)

        setattr(d, name, counted)
    n, polls = d.accepted, d._polls
    rig.stream(10e3, 0.5)
    commands, polls = d.accepted - n, d._polls - polls
    assert commands >= 20 and d._guard.state == "tracking"
    # before: one count per command and one graph listing per poll (100 Hz)
    assert len(queries) <= polls // GRAPH_POLLS + 2, (len(queries), commands, polls)


def test_second_publisher_is_refused_without_matched_events(
        make_rig: Any, monkeypatch: Any) -> None:
    """Where rclpy has no matched event (Humble) the graph is counted at every command."""
    from pam_control.nodes import valve_driver
    from pam_control.nodes.qos import QOS_CONTROL

    monkeypatch.setattr(valve_driver, "SubscriptionEventCallbacks", None)
    rig = make_rig()
    assert rig.driver._core.owner.matched is None
    rig.track(10e3, 0.1)
    import rclpy

    rogue_node = rclpy.create_node("rogue", context=rig.ctx, namespace="pam")
    rig.executor.add_node(rogue_node)
    try:
        rogue = rogue_node.create_publisher(rig.FluidPressure, "pressure_command", QOS_CONTROL)
        assert rig.settle(lambda: rig.driver.count_publishers("/pam/pressure_command") == 2,
                          5.0)
        rig.command(20e3, pub=rogue)
        assert rig.settle(lambda: rig.driver._guard.latched is not None, 2.0)
        assert "2 publishers on /pam/pressure_command" in rig.driver._guard.latched
    finally:
        rig.executor.remove_node(rogue_node)
        rogue_node.destroy_node()


def test_fault_configured_owner_refuses_anyone_else(make_rig: Any) -> None:
    rig = make_rig(command_owner="afsmc_controller")
    rig.command(1e3)
    assert rig.settle(lambda: rig.driver._guard.latched is not None)
    assert "not command_owner 'afsmc_controller'" in rig.driver._guard.latched
    assert rig.driver.accepted == 0


@rerun_when_starved
def test_fault_protective_stop_service(physics_rig: Any, capfd: Any) -> None:
    from std_srvs.srv import Trigger

    rig = physics_rig()
    rig.start_at(-50e3)
    client = rig.node.create_client(Trigger, "valve_driver/stop")
    assert client.wait_for_service(timeout_sec=5.0)
    t0 = time.monotonic()
    future = client.call_async(Trigger.Request())
    assert rig.settle(future.done, 2.0) and future.result().success
    rig.stream(-50e3, 0.1)  # a rogue or the controller carrying on cannot override it
    assert rig.wait_state("safe", 4.0)
    peak = rig.probe.peak(since=t0)
    show(capfd, f"peak joint speed {peak:.1f} deg/s (before: {rig.rest_speed:.1f})")
    check_stop_speed(rig, peak, t0, "stop_service")
    assert rig.settle(lambda: rig.diag_says("stop requested"), 2.0)


def test_fault_run_time_loosening_is_refused(make_rig: Any, capfd: Any) -> None:
    from rclpy.parameter import Parameter

    rig = make_rig()
    d = rig.driver
    for name, value in (("command_timeout", 1.0), ("p_max", 1e6), ("stop_max_speed", 500.0),
                        ("max_command_lead", 0.1), ("watchdog_hold", 1.0),
                        ("command_owner", "anyone"), ("safe_state", "vent")):
        result = d.set_parameters([Parameter(name, value=value)])[0]
        assert not result.successful and "only while unconfigured" in result.reason, name
    assert d.get_parameter("command_timeout").value == 0.02
    assert rig.settle(lambda: rig.diag_says("refused run-time change"), 2.0)
    assert "refused run-time change" in capfd.readouterr().err
    # the one explicit path: deactivate, cleanup, set (logged), configure, activate
    d.trigger_deactivate()
    d.trigger_cleanup()
    assert d.set_parameters([Parameter("command_timeout", value=0.05)])[0].successful
    bad = d.set_parameters([Parameter("p_min", value=300e3)])[0]  # still validated
    assert not bad.successful and "p_min <= joint.p0" in bad.reason
    assert "safety parameter command_timeout set to 0.05" in capfd.readouterr().err
    d.trigger_configure()
    d.trigger_activate()
    assert d._state_label == "active"
    assert d._watchdog.timer_period_ns == 50_000_000


@rerun_when_starved
def test_fault_can_write_failure_stops_at_once(physics_rig: Any, capfd: Any) -> None:
    rig = physics_rig()
    rig.start_at(50e3)
    rig.frames()
    bus = rig.driver._bus
    real_send, failures = bus.send, []

    def send(msg: Any, timeout: float | None = None) -> None:
        if not failures:  # one failing write (e.g. ENOBUFS), then the bus works again
            failures.append(msg)
            raise can.CanOperationError("Transmit buffer full")
        real_send(msg, timeout)

    bus.send = send
    t0 = time.monotonic()
    rig.command(50e3)
    assert rig.wait_state("ramping", 1.0)
    assert time.monotonic() - t0 < 0.5
    rig.stream(50e3, 0.05)
    assert rig.wait_state("safe", 4.0)
    ramp_checks(rig.frames(), 50e3)
    peak = rig.probe.peak(since=t0)
    show(capfd, f"peak joint speed {peak:.1f} deg/s (before: {rig.rest_speed:.1f})")
    check_stop_speed(rig, peak, t0, "can_write_failure")
    assert rig.settle(lambda: rig.diag_says("bus_error", "Transmit buffer full"), 2.0)
    assert "valve RPDO write failed" in capfd.readouterr().err
    assert rig.driver.bus_errors == 1


def test_fault_driver_loss_leaves_the_module_ramp_in_charge(physics_rig: Any, capfd: Any) -> None:
    """The driver's process hangs or dies: the module's own fallback ramps (not a step)."""
    rig = physics_rig()
    rig.start_at(50e3)
    # a machine stall inside start_at can have fired an earlier deadline: track again first
    for _ in range(3):
        if not rig.module.status & VALVE_STATUS_RPDO_TIMEOUT:
            break
        rig.stream(50e3, 0.1)
    n0 = rig.module.timeouts
    # the driver is gone: nothing spins it, nothing writes; the module's RPDO deadline fires
    t0 = time.monotonic()
    assert wait_until(lambda: rig.module.timeouts == n0 + 1, 1.0)
    t_fallback = time.monotonic()
    assert 0.05 <= t_fallback - t0 <= 0.6
    assert wait_until(lambda: rig.module.ramp is None and rig.module.setpoints == (P0, P0), 4.0)
    peak = rig.probe.peak(since=t0)
    show(capfd, f"peak joint speed {peak:.1f} deg/s (before: {rig.rest_speed:.1f})")
    assert peak < RT_SPEED_BOUND
    rig.driver._bus.shutdown()  # do not let close() ramp again on a dead driver
    rig.driver._bus = None


def test_fault_activate_without_module_is_refused(ros_context: Any, capfd: Any) -> None:
    """Without SDO configuration (canopen.configure false) configure passes, activate refuses."""
    rig = Rig(ros_context, f"vd-{uuid.uuid4().hex[:8]}", "inproc", module=False,
              **{"canopen.configure": False})
    try:
        assert rig.driver._state_label == "inactive"  # configure ok, activate refused
        assert rig.driver._guard.state == "inactive"
        assert rig.settle(lambda: rig.diag_says("activate refused", "no heartbeat"), 2.0)
        assert "no heartbeat from the valve module on inproc:" in capfd.readouterr().err
        rig.module.start()  # recovery: the module appears, activation succeeds
        rig.driver.trigger_activate()
        assert rig.driver._state_label == "active"
    finally:
        rig.close()


def test_fault_configure_without_module_is_refused_and_retried(ros_context: Any,
                                                              capfd: Any) -> None:
    """No SDO answer: configure refused with the reason; autostart retries once it is there."""
    rig = Rig(ros_context, f"vd-{uuid.uuid4().hex[:8]}", "inproc", module=False,
              **{"canopen.sdo_timeout": 0.05})
    try:
        assert rig.driver._state_label == "unconfigured"
        err = capfd.readouterr().err
        assert "configure refused: module configuration over SDO refused" in err
        assert "0x1018:00 of the valve module (node 0x10) failed: no answer within 0.05 s" in err
        rig.module.start()  # the module appears: the autostart retry configures and activates
        assert rig.settle(lambda: rig.driver._state_label == "active", 10.0)
        assert rig.module.heartbeat_period_s == CFG.heartbeat_period_s
    finally:
        rig.close()


def test_fault_wrong_module_identity_refuses_configure(ros_context: Any, capfd: Any) -> None:
    rig = Rig(ros_context, f"vd-{uuid.uuid4().hex[:8]}", "inproc",
              **{"canopen.product_code": 0x4711})
    try:
        assert rig.driver._state_label == "unconfigured"
        assert rig.settle(lambda: rig.diag_says("configure refused", "product code",
                                                "0x00004711"), 2.0)
        assert rig.module.nmt_state != 0x05  # never started
    finally:
        rig.close()


def test_configure_writes_the_rpdo_deadline_and_heartbeat_to_the_module(make_rig: Any) -> None:
    """The driver's can.* settings reach the module over SDO: its fallback is then theirs."""
    rig = make_rig(**{"can.valve_rpdo_timeout_s": 0.25, "can.heartbeat_period_s": 0.05,
                      "heartbeat_timeout": 0.3})
    assert rig.driver._state_label == "active"
    assert rig.module.rpdo_timeout_s == 0.25  # the emulator's power-on value: 0.1 s
    assert rig.module.heartbeat_period_s == 0.05
    assert rig.module.objects.aborts == 0
