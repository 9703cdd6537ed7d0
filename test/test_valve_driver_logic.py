"""The valve driver's logic without ROS: parameters, owner rule, shutdown ramp, status, Eq. 1."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import can
import numpy as np
import pytest

from pam_control.canbus.codec import CanConfig, decode_valve_setpoints
from pam_control.canbus.valve_driver_core import ValveDriverCore
from pam_control.canbus.valve_guard import (
    RAMPING,
    SAFE,
    GuardConfig,
    OwnerLock,
    ValveGuard,
    driver_status,
    guard_values,
    run_shutdown,
)
from pam_control.canbus.valve_params import (
    VALVE_DRIVER_PARAMS,
    cross_check,
    guard_config,
    safe_pressure,
)
from pam_control.core.joint import AMBIENT_PA, muscle_pressures
from pam_control.core.metrics import LatencyRing
from pam_control.nodes.can_params import can_param_specs

MS = 1_000_000
DEFAULTS = {s.name: s.default for s in (*VALVE_DRIVER_PARAMS, *can_param_specs())}
P1_AT_ZERO = AMBIENT_PA + 200e3
"""pressure_command of dP = 0 with the default joint description: ambient + P0 [Pa absolute]."""


def tracking(dp: float = 50e3, cfg: GuardConfig | None = None) -> ValveGuard:
    g = ValveGuard(cfg or GuardConfig())
    g.written(g.activate())
    v = g.command(dp, 1000 * MS, 1000 * MS, 1.0)
    g.written(v.write)
    return g


def test_guard_writes_eq1_of_core_joint() -> None:
    g = ValveGuard(GuardConfig(p0=150e3, p_min=0.0, p_max=400e3, safe_pa=150e3))
    g.activate()
    assert g.command(-12.5e3, 0, 0, 0.0).write == muscle_pressures(-12.5e3, 150e3) \
        == (137.5e3, 162.5e3)


def test_cross_check_refuses_inconsistent_sets_with_a_reason() -> None:
    assert cross_check(DEFAULTS) is None
    assert "p_min <= joint.p0 <= p_max" in cross_check({**DEFAULTS, "p_min": 300e3})
    assert "p_min <= joint.p0" in cross_check({**DEFAULTS, "joint.p0": 450e3})
    vent = {**DEFAULTS, "safe_state": "vent"}
    assert safe_pressure(vent) == 0.0
    assert "can.valve_safe_pa" in cross_check(vent)  # the module would undo the safe state
    assert cross_check({**vent, "can.valve_safe_pa": 0.0}) is None
    assert "not encodable" in cross_check({**DEFAULTS, "p_max": 1e6,
                                           "can.pressure_pa_per_count": 10.0})


def test_guard_config_converts_units() -> None:
    cfg = guard_config({**DEFAULTS, "max_command_age": 0.004, "safe_state": "vent",
                        "stop_max_speed": 0.595 * 1.25 * 20.0})
    assert cfg.max_age_ns == 4 * MS and cfg.safe_pa == DEFAULTS["p_min"]
    assert cfg.stop_rate == pytest.approx(20e3)  # Pa/s: speed / (gain * margin) in kPa/s


def test_a_late_command_newer_than_the_applied_one_is_applied_by_default() -> None:
    """Below the watchdog's command_timeout a late command is fresher than the applied one.

    Dropping it (the 10 ms default before) left the older command on the valves and, through
    ``valve/applied``, made the controller re-enter: two soaks side by side beside the loaded
    suite dropped 3,510 commands at 10 ms and 395 at 20 ms, with 810 and 161 watchdog trips
    (msg_docs/valve_driver.md, *Stale commands*).
    """
    cfg = guard_config(DEFAULTS)
    assert cfg.max_age_ns == round(DEFAULTS["command_timeout"] * 1e9) == 20 * MS
    g = tracking(50e3, cfg)
    now = 1100 * MS
    late = g.command(40e3, now - 15 * MS, now, now * 1e-9)  # 15 ms old, newer than the applied
    assert late.key is None and late.write == muscle_pressures(40e3, cfg.p0)
    g.written(late.write)
    later = now + 15 * MS
    backlog = g.command(30e3, now - 10 * MS, later, later * 1e-9)  # newer, but 25 ms old
    assert backlog.key == "rejected_stale" and backlog.write is None
    older = g.command(30e3, now - 16 * MS, now, now * 1e-9)  # 16 ms old, older than the last
    assert older.key == "rejected_stale"


def test_owner_lock_takes_the_first_publisher_and_keeps_it() -> None:
    lock = OwnerLock()
    assert lock.check([], "/pam/pressure_command") is None and not lock.locked
    assert lock.check([("/pam", "ctrl", (1, 2))], "/t") is None and lock.locked
    assert lock.check([("/pam", "ctrl", (1, 2))], "/t") is None
    fault = lock.check([("/pam", "rogue", (3,))], "/t")
    assert "changed (now /pam/rogue)" in fault
    two = lock.check([("/pam", "ctrl", (1, 2)), ("/", "x", (4,))], "/t")
    assert "2 publishers on /t (/pam/ctrl, /x)" in two
    lock.release()
    assert lock.check([("/pam", "rogue", (3,))], "/t") is None  # a new activation


def test_owner_lock_with_matched_events_reads_the_graph_only_after_a_change() -> None:
    def no_graph() -> int:
        raise AssertionError("the graph's count is not needed with matched events")

    ctrl, rogue = ("/pam", "ctrl", (1, 2)), ("/pam", "rogue", (3,))
    lock = OwnerLock(matched_events=True)
    assert lock.needs_check(no_graph)  # nothing locked yet
    assert lock.check([ctrl], "/t") is None and lock.locked and not lock.confirmed  # no event yet
    assert lock.needs_check(no_graph)
    lock.on_matched(1)
    assert lock.needs_check(no_graph)  # the graph has not confirmed the match yet
    assert lock.check([ctrl], "/t") is None and lock.confirmed
    assert not lock.needs_check(no_graph)  # steady tracking: no graph query per command
    lock.on_matched(2)  # a second publisher matched, the graph does not list it yet
    assert lock.needs_check(no_graph)
    fault = lock.check([ctrl], "/t")
    assert fault is not None and "2 publishers matched on /t (the graph lists /pam/ctrl" in fault
    assert "2 publishers on /t" in lock.check([ctrl, rogue], "/t")
    lock.on_matched(1)
    assert lock.check([ctrl], "/t") is None and not lock.needs_check(no_graph)
    lock.on_matched(1)  # the owner restarted: a new publisher of the same name
    assert "changed (now /pam/rogue)" in lock.check([rogue], "/t")
    lock.release()
    assert lock.needs_check(no_graph) and not lock.confirmed


def test_owner_lock_without_matched_events_counts_the_graph_at_every_command() -> None:
    counts: list[int] = []

    def graph(n: int) -> Callable[[], int]:
        def count() -> int:
            counts.append(n)
            return n
        return count

    lock = OwnerLock()
    assert lock.matched is None and lock.needs_check(graph(1)) and counts == []  # not locked
    assert lock.check([("/pam", "ctrl", (1,))], "/t") is None and lock.confirmed
    assert not lock.needs_check(graph(1)) and counts == [1]
    assert lock.needs_check(graph(2)) and counts == [1, 2]


@pytest.mark.parametrize("owner", ["ctrl", "/pam/ctrl"])
def test_owner_lock_with_a_named_owner(owner: str) -> None:
    lock = OwnerLock(owner)
    assert lock.check([("/pam", "ctrl", (1,))], "/t") is None
    assert "is not command_owner" in lock.check([("/pam", "other", (2,))], "/t")


def test_run_shutdown_ramps_at_the_stop_rate_to_the_safe_pair() -> None:
    g = tracking(50e3, GuardConfig(stop_rate=40e3, stop_blend=0.0))
    clock, writes = [1.0], []
    run_shutdown(g, lambda p1, p2: writes.append((clock[0], p1, p2)),
                 clock=lambda: clock[0], sleep=lambda dt: clock.__setitem__(0, clock[0] + dt))
    t, p1, p2 = np.asarray(writes).T
    assert (p1[-1], p2[-1]) == g.safe_pair and g.state == SAFE
    dp = 0.5 * (p1 - p2)
    rate = np.abs(np.diff(dp)) / np.diff(t)
    assert np.max(rate) <= 40e3 * (1 + 1e-9)
    assert t[-1] - t[0] == pytest.approx(50e3 / 40e3, abs=0.006)


def test_run_shutdown_is_bounded_in_time_and_stops_on_a_stalled_clock() -> None:
    g = tracking(50e3, GuardConfig(stop_rate=1e3, shutdown_max_s=0.5))
    clock, writes = [1.0], []
    run_shutdown(g, lambda p1, p2: writes.append((p1, p2)), clock=lambda: clock[0],
                 sleep=lambda dt: clock.__setitem__(0, clock[0] + 0.2))
    # a stalled machine (0.2 s per 5 ms step) falls behind the capped steps: one second past
    # the (compressed) ramp's end the safe pair is written at once
    assert writes[-1] == g.safe_pair
    assert 0.5 < clock[0] - 1.0 <= 0.5 + 1.0 + 0.2 + 1e-9


def test_run_shutdown_lets_a_write_error_through() -> None:
    g = tracking()

    def fail(p1: float, p2: float) -> None:
        raise OSError("bus gone")

    with pytest.raises(OSError):
        run_shutdown(g, fail, clock=lambda: 1.0, sleep=lambda dt: None)


def test_driver_status_most_severe_first() -> None:
    g = tracking()
    kw = {"active": True, "lifecycle": "active", "unreachable": False, "activate_fault": "",
          "new_stale": 0}
    assert driver_status(g, **kw) == ("OK", "active")
    assert driver_status(g, **{**kw, "new_stale": 2}) == ("WARN", "commands rejected")
    g.watchdog(2.0, "watchdog: silence")
    assert driver_status(g, **kw) == ("WARN", "hold: watchdog: silence")
    g.stop("stop requested", 2.0)
    assert driver_status(g, **kw)[0] == "ERROR" and g.state == RAMPING
    assert driver_status(g, **{**kw, "unreachable": True})[1].startswith("valve module not")
    idle = ValveGuard(GuardConfig())
    assert driver_status(idle, **{**kw, "active": False, "activate_fault": "no module"}) == \
        ("ERROR", "no module")
    values = guard_values(g, "p0")
    assert values["dp_applied_pa"] == 50e3 and values["latched"] == "stop requested"


def test_latency_ring_keeps_the_newest_oldest_first() -> None:
    ring = LatencyRing(4)
    for v in range(1, 7):
        ring.add(v)
    assert ring.values().tolist() == [3, 4, 5, 6]
    assert ring.stats()["p50"] == 4.5 and ring.stats(0.5)["max"] == 3.0


# --- ValveDriverCore with a stand-in node and bus --------------------------------------------
class FakeBus:
    def __init__(self) -> None:
        self.sent: list[tuple[float, float]] = []
        self.fail = 0
        self.closed = False

    def send(self, msg: Any, timeout: float | None = None) -> None:
        if self.fail:
            self.fail -= 1
            raise can.CanOperationError("Transmit buffer full")
        self.sent.append(tuple(decode_valve_setpoints(CanConfig(), bytes(msg.data))))

    def recv(self, timeout: float | None = None) -> None:
        return None

    def shutdown(self) -> None:
        self.closed = True


class FakeIO:
    def __init__(self) -> None:
        self.written: list[tuple[float, float]] = []
        self.faults: list[tuple[str, str]] = []
        self.timer = False

    def publish_written(self, p1: float, p2: float, stamp: Any) -> None:
        self.written.append((p1, p2))

    def publish_pressures(self, stamp_ns: int, p1: float, p2: float) -> None:
        pass

    def publish_state(self) -> None:
        pass

    def report(self, key: str, message: str, level: str) -> None:
        self.faults.append((key, level))

    def fault(self, key: str, message: str, level: str, fresh: bool = False) -> None:
        self.faults.append((key, level))

    def set_stop_timer(self, running: bool) -> None:
        self.timer = running

    def log(self, message: str) -> None:
        pass


def active_core() -> tuple[ValveDriverCore, FakeIO, FakeBus]:
    io, bus = FakeIO(), FakeBus()
    core = ValveDriverCore(ValveGuard(GuardConfig()), io, 16)
    core.attach(bus, CanConfig(), ValveGuard(GuardConfig(stop_blend=0.0)), OwnerLock(), 0.35, 0)
    core.owner.release()
    core.guard.written(core.guard.activate())
    core.active = True
    return core, io, bus


def test_core_writes_accepted_commands_and_counts_rejections() -> None:
    core, io, bus = active_core()
    assert core.command(P1_AT_ZERO + 25e3, 1000 * MS, 1000 * MS)  # P1 absolute on the topic
    assert bus.sent[-1] == io.written[-1] == (225e3, 175e3) and core.accepted == 1
    assert core.guard.applied_command == P1_AT_ZERO + 25e3  # what valve/applied reports
    assert not core.command(P1_AT_ZERO + 25e3, 900 * MS, 1000 * MS)  # older than the last
    assert core.rejected_stale == 1 and ("rejected_stale", "WARN") in io.faults
    assert not core.command(float("nan"), 1005 * MS, 1005 * MS)
    assert core.refused == core.rejected_nonfinite == 1
    assert core.guard.state == RAMPING and core.guard.latched and io.timer
    # a refused command is the first stop: counted, and its ERROR is reported at once
    assert core.stops == 1 and ("refused_nonfinite", "ERROR") in io.faults
    assert core.status("active", "", "p0")[0] == "ERROR"


def test_core_bus_error_starts_the_controlled_stop_and_shutdown_reaches_safe() -> None:
    core, io, bus = active_core()
    core.command(P1_AT_ZERO + 50e3, 1000 * MS, 1000 * MS)
    bus.fail = 1
    assert not core.command(P1_AT_ZERO + 50e3, 1005 * MS, 1005 * MS)
    assert core.bus_errors == 1 and core.guard.latched and core.stops == 1
    assert core.status("active", "", "p0")[0] == "ERROR"
    core.shutdown()
    assert bus.closed and core.bus is None and not core.active
    assert bus.sent[-1] == core.guard.safe_pair
    dp = [0.5 * (p1 - p2) for p1, p2 in bus.sent[1:]]
    assert max(abs(b - a) for a, b in zip(dp[:-1], dp[1:], strict=True)) < 50e3  # a ramp


def test_core_refuses_a_gauge_or_non_physical_command_with_the_reason_in_absolute_pa() -> None:
    """pressure_command is absolute: a dP sent as such (25 kPa) is far below ambient + P0."""
    core, io, bus = active_core()
    assert not core.command(25e3, 1000 * MS, 1000 * MS)
    assert core.refused == 1 and core.guard.latched and bus.sent[-1] == (200e3, 200e3)
    assert ("refused_range", "ERROR") in io.faults
    reason = core.guard.latched
    assert "25000 Pa absolute" in reason and "[101325, 501325] Pa absolute" in reason
    for bad in (0.0, -P1_AT_ZERO, AMBIENT_PA - 2.0, P1_AT_ZERO + 200e3 + 2.0):  # 1 Pa slack
        core, io, _ = active_core()
        assert not core.command(bad, 1000 * MS, 1000 * MS), bad
        assert core.guard.latched.startswith("refused_range"), bad
    core, io, _ = active_core()
    assert not core.command(-1.0, 1000 * MS, 1000 * MS)
    assert "not an absolute pressure" in core.guard.latched
    core, io, _ = active_core()  # the extremes of the range are accepted: one muscle at 0 gauge
    assert core.command(AMBIENT_PA, 1000 * MS, 1000 * MS) and io.written[-1] == (0.0, 400e3)
