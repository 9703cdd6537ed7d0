"""The valve driver's guard without ROS: checks, hold, ramp, latch and bumpless resume."""

from __future__ import annotations

import math

import pytest

from pam_control.canbus.valve_guard import (
    HOLD,
    IDLE,
    RAMPING,
    RESUMING,
    SAFE,
    TRACKING,
    GuardConfig,
    ValveGuard,
)

MS = 1_000_000
CFG = GuardConfig()


def tracking_guard(dp: float = 50e3) -> ValveGuard:
    g = ValveGuard(CFG)
    assert g.activate() == (200e3, 200e3)
    g.written((200e3, 200e3))
    v = g.command(dp, 1000 * MS, 1000 * MS, 1.0)
    assert v.write == (200e3 + dp, 200e3 - dp)
    g.written(v.write)
    return g


def run(g: ValveGuard, t0: float, t1: float, dt: float = 0.005) -> list[tuple[float, float]]:
    out, t = [], t0
    while t <= t1:
        pair = g.tick(t)
        if pair is not None:
            g.written(pair)
            out.append(pair)
        t += dt
    return out


@pytest.mark.parametrize("dp, key", [(math.nan, "refused_nonfinite"),
                                     (math.inf, "refused_nonfinite"),
                                     (1e12, "refused_range"), (-200.01e3, "refused_range")])
def test_non_physical_commands_are_refused_not_clamped(dp: float, key: str) -> None:
    g = tracking_guard()
    v = g.command(dp, 1005 * MS, 1005 * MS, 1.005)
    assert v.write is None and v.refused and v.key == key
    assert g.state == RAMPING and g.latched and key in g.latched
    # latched: even a good command is ignored until re-activation
    assert g.command(50e3, 1010 * MS, 1010 * MS, 1.01).key == "ignored_latched"
    pairs = run(g, 1.01, 4.0)
    assert pairs[-1] == (200e3, 200e3) and g.state == SAFE
    assert g.activate() == (200e3, 200e3) and g.latched is None and g.state == IDLE


def test_limits_are_inclusive() -> None:
    g = tracking_guard()
    assert g.command(200e3, 1005 * MS, 1005 * MS, 1.0).write == (400e3, 0.0)


def test_future_stamps_are_refused_old_ones_dropped() -> None:
    g = tracking_guard()
    assert g.command(1e3, 999 * MS, 1003 * MS, 1.0).key == "rejected_stale"  # older than last
    assert g.command(1e3, 990 * MS, 1003 * MS, 1.0).key == "rejected_stale"  # 13 ms old
    assert g.state == TRACKING
    v = g.command(1e3, 1012 * MS, 1009 * MS, 1.0)  # 3 ms in the future > 2 ms tolerance
    assert v.refused and v.key == "refused_future" and "future" in v.reason


def test_watchdog_holds_then_ramps_and_a_command_in_the_hold_resumes() -> None:
    g = tracking_guard()
    assert g.watchdog(2.0, "watchdog")
    assert g.state == HOLD and g.tick(2.05) == (250e3, 150e3)
    v = g.command(48e3, 2060 * MS, 2060 * MS, 2.06)  # controller back within the hold
    assert v.write == (248e3, 152e3) and g.state == TRACKING
    g.written(v.write)
    assert g.watchdog(3.0, "watchdog")
    assert g.tick(3.099) == (248e3, 152e3)
    assert g.tick(3.1) == (248e3, 152e3) and g.state == RAMPING  # the ramp starts here
    p1, _ = g.tick(3.3)
    assert g.state == RAMPING and p1 < 248e3


def test_resume_after_a_stop_slews_from_the_applied_value() -> None:
    g = tracking_guard()
    g.watchdog(2.0, "watchdog")
    run(g, 2.0, 2.6)
    assert g.state == RAMPING and g.latched is None
    applied = g.applied_dp
    # the controller comes back far from the applied dP: re-entry by a slew, never a step
    t, stamp, dps = 2.6, 2600, []
    while g.state != TRACKING and t < 5.0:
        v = g.command(applied + 5e3, stamp * MS, stamp * MS, t)
        assert v.write is not None
        g.written(v.write)
        dps.append(g.applied_dp)
        t, stamp = t + 0.005, stamp + 5
    assert g.state == TRACKING and dps[-1] == pytest.approx(applied + 5e3)
    steps = [b - a for a, b in zip(dps, dps[1:], strict=False)]
    assert max(steps) <= CFG.resume_rate * 0.005 * 1.001
    assert len(dps) >= 4e3 / (CFG.resume_rate * 0.005)  # ~5 kPa at 125 Pa per command
    # close to the applied value: taken at once
    g.watchdog(6.0, "watchdog")
    run(g, 6.0, 6.2)
    near = g.command(g.applied_dp + 500.0, 6200 * MS, 6200 * MS, 6.2)
    assert near.write is not None and g.state == TRACKING


def test_vent_does_not_resume_without_reactivation() -> None:
    g = ValveGuard(GuardConfig(safe_pa=0.0))
    g.activate()
    g.written((200e3, 200e3))
    g.stop("stop", 0.0, latch=False)
    run(g, 0.0, 8.0)
    assert g.command(0.0, 1, 1, 8.0).key == "rejected_resume"


def test_ramp_from_the_applied_command_is_monotone_and_rate_limited() -> None:
    g = tracking_guard(-80e3)
    g.stop("stop requested", 5.0)
    pairs = run(g, 5.0, 10.0)
    dps = [0.5 * (a - b) for a, b in pairs]
    assert dps[0] == pytest.approx(-80e3, abs=1.0) and dps[-1] == 0.0
    assert all(b >= a for a, b in zip(dps, dps[1:], strict=False))
    assert max(b - a for a, b in zip(dps, dps[1:], strict=False)) <= CFG.stop_rate * 0.005 * 1.001
    assert g.state == SAFE


def test_deactivate_ramps_and_activate_waits_for_the_ramp() -> None:
    g = tracking_guard()
    g.deactivate(1.0)
    assert g.state == RAMPING and g.latched is None
    assert g.activate() is None and g.state == RAMPING  # keeps ramping
    run(g, 1.0, 4.0)
    assert g.state == SAFE


def test_shutdown_ramp_is_bounded() -> None:
    g = tracking_guard(200e3)
    ramp = g.shutdown_ramp(1.0)
    assert ramp.duration == pytest.approx(CFG.shutdown_max_s)
    assert ramp.at(1.0) == (400e3, 0.0) and ramp.at(ramp.t_end) == (200e3, 200e3)


def test_vent_ramps_both_channels_to_p_min() -> None:
    g = ValveGuard(GuardConfig(safe_pa=0.0))
    g.activate()
    g.written((200e3, 200e3))
    g.stop("stop", 0.0)
    pairs = run(g, 0.0, 8.0)
    assert pairs[-1] == (0.0, 0.0) and pairs[len(pairs) // 4][0] > 0.0


def test_a_stalled_writer_continues_the_ramp_instead_of_jumping() -> None:
    g = tracking_guard()
    g.stop("stop", 1.0)
    run(g, 1.0, 1.3)
    before = g.applied_dp
    pair = g.tick(1.6)  # the executor was stalled for 300 ms
    g.written(pair)
    assert before - g.applied_dp <= CFG.stop_rate * 0.010 * 1.001
    assert g.state == RAMPING


def _tracking_at(t: float, dp: float = 50e3) -> ValveGuard:
    g = ValveGuard(CFG)
    g.activate()
    g.written((200e3, 200e3), t - 0.1)
    v = g.command(dp, int(t * 1e9), int(t * 1e9), t)
    assert v.write is not None
    g.written(v.write, t)
    return g


@pytest.mark.parametrize("enter", [TRACKING, HOLD, RAMPING])
def test_a_module_fallback_rebases_the_guard_on_the_modules_ramp(enter: str) -> None:
    """Closed form: the module ramped (250, 150) kPa towards (200, 200) at 25 kPa/s for 0.2 s."""
    g = _tracking_at(1.0)
    if enter == HOLD:
        assert g.watchdog(1.02, "watchdog") and g.state == HOLD
    elif enter == RAMPING:
        g.stop("~/stop", 1.0, latch=False)
        assert g.state == RAMPING
    pair = g.module_fell_back(1.1, 1.3, 25e3)
    assert pair == pytest.approx((245e3, 155e3))
    assert g.applied == pair and g.t_applied == 1.3
    assert g.state == RAMPING and g.latched is None and "fell back" in (g.stop_reason or "")
    pairs = run(g, 1.3, 4.0)
    assert pairs[0] == pytest.approx((245e3, 155e3))  # continues from the module's output
    assert all(b[0] <= a[0] + 1e-6 for a, b in zip(pairs, pairs[1:], strict=False))
    assert pairs[-1] == (200e3, 200e3) and g.state == SAFE


def test_a_stale_fallback_report_changes_nothing() -> None:
    """An EMCY from before the last write (that write ended the module's fallback) is stale."""
    g = _tracking_at(1.0)
    assert g.module_fell_back(0.95, 1.3, 25e3) is None
    assert g.state == TRACKING and g.applied == (250e3, 150e3)


def test_a_stepping_module_leaves_the_guard_at_the_safe_pair() -> None:
    g = _tracking_at(1.0)
    assert g.module_fell_back(1.1, 1.12, 0.0) == (200e3, 200e3)
    assert run(g, 1.12, 1.2)[-1] == (200e3, 200e3) and g.state == SAFE


def test_commands_after_a_fallback_resume_by_the_slew_from_the_modules_output() -> None:
    g = _tracking_at(1.0)
    g.module_fell_back(1.1, 1.3, 25e3)  # module at dP 45 kPa
    v = g.command(50e3, int(1.305e9), int(1.305e9), 1.305)
    assert g.state == "resuming" and v.write is not None
    assert 0.5 * (v.write[0] - v.write[1]) == pytest.approx(45e3)  # from there, not 50 kPa
    g.written(v.write, 1.305)
    v = g.command(50e3, int(1.31e9), int(1.31e9), 1.31)
    assert 0.5 * (v.write[0] - v.write[1]) == pytest.approx(45e3 + 25e3 * 0.005)  # slew step


def test_a_watchdog_hold_within_a_resume_slew_keeps_slewing() -> None:
    """A stall mid-resume (watchdog → hold) must not let the next command step to the target.

    Found by a hog run (dcdb93f): the resume from 0 to 10 kPa reached 0.8 kPa, the watchdog
    held, and the next command was taken at once: a 9.2 kPa step in one write (~200 deg/s of
    kick at 22.5 deg/s per kPa). The hold now remembers the slew it interrupted.
    """
    g = tracking_guard()
    g.watchdog(2.0, "watchdog")
    run(g, 2.0, 4.0)
    assert g.state == SAFE
    v = g.command(10e3, 4000 * MS, 4000 * MS, 4.0)  # the controller is back, far away
    g.written(v.write)
    v = g.command(10e3, 4005 * MS, 4005 * MS, 4.005)
    g.written(v.write)
    assert g.state == RESUMING and 0.0 < g.applied_dp < 1e3
    assert g.watchdog(4.03, "watchdog") and g.state == HOLD  # a stall mid-slew
    before = g.applied_dp
    v = g.command(10e3, 4040 * MS, 4040 * MS, 4.04)
    assert v.write is not None and g.state == RESUMING
    g.written(v.write)
    assert g.applied_dp - before <= CFG.resume_rate * 0.01 + 1e-9  # one slew step, not 9 kPa
