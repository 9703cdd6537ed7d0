"""The pure loop supervisor: bookkeeping, resynchronisation, re-entry, plausibility, stops.

No rclpy: the ControlLoop is driven sample by sample with integer stamps, a Table 1 ARX plant
and an in-memory reference, exactly as the node and the offline simulation drive it.
"""

from __future__ import annotations

import math

import pytest

from pam_control.core.registry import build_joint_controller
from pam_control.core.supervisor import (
    COMMAND,
    HOLD,
    SKIP,
    STOP,
    ArrayReference,
    ControlLoop,
    SupervisorConfig,
    is_saturated,
    loop_status,
)

T = 5_000_000  # ns
DEG = 180.0 / math.pi


class Plant:
    """Table 1 ARX model (Eq. 9) as the plant: y [deg], u [kPa]."""

    def __init__(self) -> None:
        self.y = [0.0, 0.0]
        self.u_prev = 0.0

    def apply(self, u: float) -> float:
        y = 1.9345 * self.y[0] - 0.9765 * self.y[1] + 0.0126 * u + 0.0124 * self.u_prev
        self.y = [y, self.y[0]]
        self.u_prev = u
        return y


class SineRef:
    """y*(t) = 10 sin(2 pi 0.5 t) [deg] at any stamp (not only on the grid)."""

    def lookup(self, t_now: int, t_next: int) -> tuple[float, float, int]:
        f = lambda t: 10.0 * math.sin(math.pi * t * 1e-9)  # noqa: E731
        return f(t_now), f(t_next), 0


def make_loop(mode: str = "smc", ref=None, **cfg) -> ControlLoop:
    return ControlLoop(build_joint_controller(mode), SupervisorConfig(**cfg), ref or SineRef())


def run(loop: ControlLoop, plant: Plant, k0: int, k1: int, offset: int = 0) -> list:
    ticks = []
    for k in range(k0, k1):
        tick = loop.step(k * T + offset, plant.y[0])
        ticks.append((tick.kind, tick.u))
        if tick.kind != SKIP:
            plant.apply(tick.u)
    return ticks


def test_unsupervised_loop_is_the_bare_law_to_the_last_bit() -> None:
    """Offline (no stops, exact grid) the loop adds nothing to Eq. 16."""
    ref = [5.0 * math.sin(0.01 * k) for k in range(402)]
    loop = ControlLoop(build_joint_controller("afsmc"),
                       SupervisorConfig.unsupervised(0.005, 200e3), ArrayReference(ref, 0, T))
    bare = build_joint_controller("afsmc")
    plant_a, plant_b = Plant(), Plant()
    for k in range(400):
        u = loop.step(k * T, plant_a.y[0]).u
        assert u == bare.step(plant_b.y[0], ref[k], ref[k + 1])
        plant_a.apply(u)
        plant_b.apply(u)


def test_missed_samples_out_of_order_and_resync() -> None:
    loop = make_loop()
    plant = Plant()
    run(loop, plant, 0, 10)
    assert loop.step(13 * T, plant.y[0]).kind == COMMAND  # gap 4 T = restart_gap: 3 missed
    assert loop.counters["missed_samples"] == 3
    assert loop.counters["resyncs"] == 1 and loop.counters["restarts"] == 0
    assert loop.step(12 * T, 0.0).kind == SKIP  # older than the last
    assert loop.counters["out_of_order"] == 1
    loop.step(14 * T + 1_000_000, plant.y[0])  # 1 ms late: off the grid
    assert loop.counters["resyncs"] == 2
    loop.step(15 * T + 1_000_000, plant.y[0])  # on the grid again
    assert loop.counters["resyncs"] == 2


def test_reentry_after_a_stall_is_bumpless_and_blends_the_reference() -> None:
    loop = make_loop(reentry_blend=0.5)
    plant = Plant()
    ticks = run(loop, plant, 0, 400)
    u_before = ticks[-1][1]
    # 100 ms stall: the valves held u_before; the joint kept its equilibrium there
    tick = loop.step(420 * T, plant.y[0])
    assert loop.counters["restarts"] == 1 and tick.kind == HOLD  # the first sample: speed?
    assert tick.u == u_before  # the applied command, held
    plant.apply(tick.u)
    tick = loop.step(421 * T, plant.y[0])
    assert tick.kind == COMMAND
    assert abs(tick.u - u_before) < 5.0  # hand-over from the applied command: no jump
    assert abs(tick.y_ref - plant.y[0]) < 1e-6  # the reference starts at the joint...
    plant.apply(tick.u)
    after = run(loop, plant, 422, 700)
    du = [abs(b[1] - a[1]) for a, b in zip(after, after[1:], strict=False)]
    assert max(du) < 10.0  # ... and blends into y* without a kick
    assert not loop.stopped
    e = abs(SineRef().lookup(699 * T, 700 * T)[0] - plant.y[0])
    assert e < 0.5  # tracking resumed


def test_a_reentry_takes_the_speed_over_at_least_0_8_periods() -> None:
    """After a stall the sensor's catch-up pair 2.7 ms apart gives no speed: held over.

    One ADC count over 2.7 ms reads as 24 deg/s; through the graph beside a CPU hog such a
    pair gave 122 deg/s where the joint moved at about 75, the reference was blended from it
    and the joint followed to 161 deg/s. The speed comes from the anchor and the next sample.
    """
    loop = make_loop(reentry_blend=0.5)
    plant = Plant()
    run(loop, plant, 0, 400)
    anchor = loop.step(420 * T, plant.y[0])  # 100 ms stall: the first sample holds
    assert anchor.kind == HOLD
    close = loop.step(420 * T + 2_700_000, plant.y[0] + 0.066)  # one count, 2.7 ms later
    assert close.kind == HOLD and close.u == anchor.u
    tick = loop.step(420 * T + 7_300_000, plant.y[0] + 0.066)
    assert tick.kind == COMMAND and loop.counters["restarts"] == 1
    t = 420 * T + 7_300_000
    y_now, y_next, _ = SineRef().lookup(t, t + T)
    # the blend starts at the speed over the 7.3 ms from the anchor (9 deg/s), not 24 deg/s
    assert loop._blend_dv == pytest.approx(0.066 / 7.3e-3 - (y_next - y_now) / 0.005)


@pytest.mark.parametrize("mode", ["smc", "rh_afsmc"])
def test_a_first_sample_away_from_the_reference_blends_in_without_a_kick(mode: str) -> None:
    """The loop's first sample comes 0.4 s into the sine: 9.5 deg from a joint at rest.

    As through the graph when the controller process was starved at start-up (its first
    command 0.73 s after the reference started: an 11 deg step, 120 kPa, the joint at
    2,600 deg/s into the joint limit). Now the first entry goes on like a re-entry: ΔP = 0
    held for the first sample (the joint's speed is not known yet), then the law takes over
    from the joint with the reference blended from it.
    """
    loop = make_loop(mode, reentry_blend=0.5)
    plant = Plant()
    ticks = run(loop, plant, 80, 81)
    assert ticks == [(HOLD, 0.0)]  # what the valves apply before any command: P0 both sides
    assert loop.tick.fault == "late_start" and "-9.51 deg from the reference" in loop.tick.message
    tick = loop.step(81 * T, plant.y[0])
    assert tick.kind == COMMAND
    assert abs(tick.y_ref - plant.y[0]) < 1e-6  # the reference starts at the joint
    assert abs(tick.u) < 5.0
    plant.apply(tick.u)
    after = run(loop, plant, 82, 400)
    du = [abs(b[1] - a[1]) for a, b in zip(after, after[1:], strict=False)]
    assert max(du) < 10.0, f"a {max(du):.1f} kPa move in one sample"
    assert not loop.stopped
    assert abs(SineRef().lookup(399 * T, 400 * T)[0] - plant.y[0]) < 0.5  # tracking


def test_a_first_sample_at_the_reference_starts_the_law_as_it_is() -> None:
    """Within FIRST_ENTRY_OFFSET_DEG of the joint the first sample is the law's own step."""
    loop = make_loop("afsmc", reentry_blend=0.5)
    bare = build_joint_controller("afsmc")
    y_now, y_next, _ = SineRef().lookup(0, T)
    assert loop.step(0, 0.0).u == bare.step(0.0, y_now, y_next)


def _tracked(loop: ControlLoop, plant: Plant, n: int) -> tuple[list, list, dict[int, str]]:
    """Run samples 0 … n-1, every one a command; their y*, u and the rejoins' messages."""
    y_refs, us, messages = [], [], {}
    for k in range(n):
        tick = loop.step(k * T, plant.y[0])
        assert tick.kind == COMMAND, (k, loop.stop_reason)
        if tick.fault == "reference_rejoined":
            messages[k] = tick.message
        y_refs.append(tick.y_ref)
        us.append(tick.u)
        plant.apply(tick.u)
    return y_refs, us, messages


class StallingRef(SineRef):
    """The sine, but from ``t_a`` to ``t_b`` [ns] no window covers: its last point is held."""

    def __init__(self, t_a: int, t_b: int) -> None:
        self.t_a, self.t_b = t_a, t_b

    def lookup(self, t_now: int, t_next: int) -> tuple[float, float, int]:
        if self.t_a <= t_now < self.t_b:
            held = super().lookup(self.t_a, self.t_a)[0]
            return held, held, 2  # STALE
        return super().lookup(t_now, t_next)


def test_a_reference_that_returns_after_a_hold_is_blended_into_not_stepped_to() -> None:
    """A stalled reference source (0.4 s held) comes back 9.5 deg on: no step, no stop.

    Before, the loop took the returning reference as it was: a 9.5 deg step of y* in one
    sample, beyond this loop's 8 deg tracking_error_limit (a protective stop; in the graph an
    87 kPa command and the joint at ~280 deg/s after a 5.9 deg step).
    """
    ref = StallingRef(400 * T, 480 * T)  # held near the sine's zero crossing, at full speed
    loop = make_loop(ref=ref, tracking_error_limit=8.0 / DEG, reentry_blend=0.5,
                     reentry_speed=0.5)
    plant = Plant()
    y_refs, us, _ = _tracked(loop, plant, 900)
    live = SineRef().lookup(480 * T, 480 * T)[0]
    assert abs(live - y_refs[479]) > 9.0  # what the reference moved on by meanwhile
    assert loop.counters["reference_rejoins"] == 1
    steps = [abs(b - a) for a, b in zip(y_refs[470:], y_refs[471:], strict=False)]
    # the sine moves 0.16 deg per sample; the blend adds at most its angle term's speed
    assert max(steps) < 0.5
    assert max(abs(b - a) for a, b in zip(us[470:], us[471:], strict=False)) < 10.0
    # blended for 1.5 * 9.5 deg / 28.6 deg/s ~ 0.5 s, then y* itself, tracked
    assert y_refs[-1] == SineRef().lookup(899 * T, 900 * T)[0]
    assert abs(y_refs[-1] - plant.y[0]) < 0.5


class CatchingUpRef(SineRef):
    """Stale from ``t_a``; from ``t_b`` a newer window, still stale; covering from ``t_d``.

    The first windows end at ``t_a``, the newer one at ``t_c`` < ``t_b`` [ns]. What a
    controller sees while it works through its backlog of windows after a stall of its own:
    newer windows arrive, each still in the past, each holding a later last point.
    """

    def __init__(self, t_a: int, t_b: int, t_c: int, t_d: int) -> None:
        self.t_a, self.t_b, self.t_c, self.t_d = t_a, t_b, t_c, t_d

    def lookup(self, t_now: int, t_next: int) -> tuple[float, float, int]:
        if t_now < self.t_a or t_now >= self.t_d:
            return super().lookup(t_now, t_next)
        held = super().lookup(*(2 * (self.t_a if t_now < self.t_b else self.t_c,)))[0]
        return held, held, 2  # STALE


def test_a_stale_reference_whose_held_point_moves_is_blended_into() -> None:
    """A newer window that is still stale moves the held point by 9 deg: no step of y*.

    Before, the loop took the new held point as it came (only a reference that covers the
    sample again was blended into): a 9 deg step of the tracked reference in one sample;
    through the graph, after a 0.89 s freeze of the controller at start-up, a 14 deg step,
    a -157 kPa command and the joint at 499 deg/s.
    """
    ref = CatchingUpRef(400 * T, 500 * T, 490 * T, 560 * T)
    loop = make_loop("rh_afsmc", ref=ref, tracking_error_limit=8.0 / DEG, reentry_blend=0.5,
                     reentry_speed=0.5)
    plant = Plant()
    y_refs, us, messages = _tracked(loop, plant, 900)
    assert "still stale" in messages[500]
    held = [SineRef().lookup(t, t)[0] for t in (400 * T, 490 * T)]
    assert abs(held[1] - held[0]) > 9.0  # how far the held point moved at sample 500
    steps = [abs(b - a) for a, b in zip(y_refs[390:], y_refs[391:], strict=False)]
    assert max(steps) < 0.5, f"y* stepped {max(steps):.2f} deg in one sample"
    assert max(abs(b - a) for a, b in zip(us[390:], us[391:], strict=False)) < 10.0
    assert loop.counters["reference_rejoins"] == 2  # the held point moved; covered again
    assert y_refs[-1] == SineRef().lookup(899 * T, 900 * T)[0]
    assert abs(y_refs[-1] - plant.y[0]) < 0.5


def test_following_error_stop_is_checked_before_the_command_and_ramps() -> None:
    loop = make_loop(tracking_error_limit=5.0 / DEG, max_joint_speed=1e3, max_joint_accel=1e9,
                     stop_rate=50e3)
    plant = Plant()
    ticks = run(loop, plant, 0, 100)
    u_last = ticks[-1][1]
    tick = loop.step(100 * T, plant.y[0] + 20.0)  # a 20 deg error
    assert tick.kind == STOP and loop.stopped and tick.fault == "protective_stop"
    assert "tracking error" in loop.stop_reason
    step = 50.0 * 0.005  # kPa per sample
    assert abs(tick.u) == pytest.approx(max(0.0, abs(u_last) - step))
    us = [loop.step((101 + k) * T, 0.0).u for k in range(2000)]
    assert all(abs(b) <= abs(a) + 1e-12 for a, b in zip(us, us[1:], strict=False))
    assert us[-1] == 0.0
    assert loop.reset_stop() is None and not loop.stopped


def test_joint_limit_stop_and_reset_refused_beyond_the_limit() -> None:
    loop = make_loop(max_joint_speed=1e3, max_joint_accel=1e9)
    plant = Plant()
    run(loop, plant, 0, 10)
    assert loop.step(10 * T, 70.0).kind == STOP  # 70 deg > 1 rad
    assert "joint_limit" in loop.stop_reason
    assert loop.step(11 * T, 65.0).kind == STOP
    assert "beyond joint_limit" in loop.reset_stop()
    assert loop.stopped
    loop.step(12 * T, 10.0)
    assert loop.reset_stop() is None


def test_sustained_saturation_stops_the_loop() -> None:
    loop = make_loop(saturation_stop=0.02, tracking_error_limit=math.inf, max_joint_speed=1e3,
                     max_joint_accel=1e9)
    assert loop.step(0, 0.0).kind == COMMAND  # the loop starts at the reference...
    kinds = [loop.step(k * T, -50.0).kind for k in range(1, 7)]  # ... then far below the sine
    assert kinds[:3] == [COMMAND] * 3 and kinds[3] == STOP
    assert "saturated" in loop.stop_reason


def test_a_single_spike_is_held_and_not_used() -> None:
    loop = make_loop()  # default limits: 8000 rad/s^2 allows 5.7 deg off the extrapolation
    plant = Plant()
    ticks = run(loop, plant, 0, 200)
    tick = loop.step(200 * T, plant.y[0] + 10.0)  # a 10 deg spike on a 20 deg/s motion
    assert tick.kind == HOLD and tick.u == ticks[-1][1] and tick.fault == "implausible"
    assert loop.counters["implausible"] == 1 and not loop.stopped
    assert loop.step(201 * T, plant.y[0]).kind == COMMAND  # the next sample is used


def test_fast_real_motion_is_not_a_spike() -> None:
    """A joint swinging at 1500 deg/s with 2e5 deg/s^2 (a post-stall transient) is plausible."""
    loop = make_loop(tracking_error_limit=math.inf, joint_limit=math.inf)
    y = [80.0 * math.sin(2 * math.pi * 3.0 * k * 0.005) for k in range(200)]  # 1508 deg/s peak
    kinds = [loop.step(k * T, yk).kind for k, yk in enumerate(y)]
    assert HOLD not in kinds and loop.counters["implausible"] == 0


def test_repeated_spikes_are_a_sensor_fault() -> None:
    """Every other sample 15 deg off: the third spike within 100 ms latches the stop."""
    loop = make_loop(implausible_limit=3)
    plant = Plant()
    run(loop, plant, 0, 200)
    kinds = []
    for k in range(200, 206):
        tick = loop.step(k * T, plant.y[0] + (15.0 if k % 2 == 0 else 0.0))
        kinds.append(tick.kind)
        if tick.kind == COMMAND:
            plant.apply(tick.u)
    assert kinds[:5] == [HOLD, COMMAND, HOLD, COMMAND, STOP]
    assert "sensor implausible" in loop.stop_reason and "within 100 ms" in loop.stop_reason


def test_a_stuck_sensor_under_a_moving_command_stops_the_loop() -> None:
    loop = make_loop(stuck_time=0.25, stuck_command_change=15e3)
    plant = Plant()
    run(loop, plant, 0, 200)
    frozen = plant.y[0]
    kinds = [loop.step((200 + k) * T, frozen).kind for k in range(200)]
    assert STOP in kinds and "sensor stuck" in loop.stop_reason
    assert kinds.index(STOP) < 100  # well within 0.5 s


def test_a_still_sensor_under_a_still_command_is_not_stuck() -> None:
    class Hold:
        def lookup(self, t_now: int, t_next: int) -> tuple[float, float, int]:
            return 0.0, 0.0, 0

    loop = make_loop(ref=Hold(), stuck_time=0.25)
    assert all(loop.step(k * T, 0.0).kind == COMMAND for k in range(400))


def test_nonfinite_and_no_reference_give_no_command() -> None:
    class Empty:
        def lookup(self, t_now: int, t_next: int) -> tuple[float, float, int]:
            return math.nan, math.nan, 3

    loop = make_loop(ref=Empty())
    tick = loop.step(0, 0.0)
    assert tick.kind == SKIP and tick.fault == "no_reference"
    loop = make_loop()
    assert loop.step(0, math.nan).fault == "nonfinite"


def test_valve_hold_reported_by_the_driver_makes_the_loop_reenter_from_it() -> None:
    loop = make_loop(reentry_blend=0.0)
    plant = Plant()
    run(loop, plant, 0, 100)
    loop.valve_feedback(12.5, tracking=False)  # the driver ramped and applied 12.5 kPa
    assert loop.last_command == 12.5
    assert loop.controller.record.u_past[0] == 12.5
    tick = loop.step(100 * T, plant.y[0])
    assert abs(tick.u - 12.5) < 5.0


def test_the_drivers_echo_of_the_last_command_is_not_a_reentry() -> None:
    """``valve/applied`` = the last command while the state still says hold: nothing changes."""
    loop = make_loop(reentry_blend=0.0)
    plant = Plant()
    run(loop, plant, 0, 100)
    handovers: list[float] = []
    handover = loop.controller.handover
    loop.controller.handover = lambda *a: (handovers.append(a[2][0]), handover(*a))
    loop.valve_feedback(loop.last_command + 1e-9, tracking=False)  # Pa -> kPa round trip
    run(loop, plant, 100, 102)
    assert handovers == []
    loop.valve_feedback(loop.last_command + 0.5, tracking=False)  # something else: re-enter
    applied = loop.last_command
    run(loop, plant, 102, 103)
    assert handovers == [applied]


def test_saturation_rule_and_status() -> None:
    assert is_saturated(200.0, -200.0, 200.0) and is_saturated(-201.0, -200.0, 200.0)
    assert not is_saturated(199.9, -200.0, 200.0)
    loop = make_loop()
    since = dict.fromkeys(loop.counters, 0)
    kw = {"sample_age": 0.0, "sample_timeout": 0.1, "latency_p99_ms": 0.1,
          "latency_warn_ms": 2.0, "joint": "pam_joint", "joints_seen": ["knee"]}
    assert loop_status(loop, since, **kw) == ("OK", "waiting for joint_states")
    assert loop_status(loop, {**since, "wrong_joint": 5}, **kw)[0] == "ERROR"
    run(loop, Plant(), 0, 3)
    assert loop_status(loop, since, **{**kw, "sample_age": 0.5})[0] == "ERROR"


def test_inconsistent_gaps_are_refused_with_a_reason() -> None:
    with pytest.raises(ValueError, match="max_sample_gap"):
        SupervisorConfig(max_sample_gap=0.004)
    with pytest.raises(ValueError, match="restart_gap"):
        SupervisorConfig(restart_gap=0.006)


def test_reset_after_a_stop_hands_over_from_the_ramp_not_an_old_applied_value() -> None:
    """An applied value reported during an earlier valve hold is forgotten once it tracks."""
    loop = make_loop(max_joint_speed=1e3, max_joint_accel=1e9, reentry_blend=0.0)
    plant = Plant()
    run(loop, plant, 0, 100)
    loop.valve_feedback(3.0, tracking=False)  # a hold long ago...
    run(loop, plant, 100, 200)
    loop.valve_feedback(math.nan, tracking=True)  # ...then the driver tracked again
    assert loop.step(200 * T, 70.0).kind == STOP
    ramp = [loop.step((201 + k) * T, 10.0).u for k in range(3)]
    assert loop.reset_stop() is None
    tick = loop.step(204 * T, 10.0)
    assert abs(tick.u - ramp[-1]) < 5.0  # continues from where the ramp got to


def test_a_sensor_fault_latches_with_one_ramp_step() -> None:
    loop = make_loop(stop_rate=50e3)
    plant = Plant()
    run(loop, plant, 0, 200)
    u_last = loop.last_command
    for k in range(200, 206):
        tick = loop.step(k * T, plant.y[0] + (15.0 if k % 2 == 0 else 0.0))
        if tick.kind == STOP:
            break
        if tick.kind == COMMAND:
            plant.apply(tick.u)
            u_last = tick.u
    assert abs(tick.u) == pytest.approx(abs(u_last) - 50.0 * 0.005)
    assert loop.counters["protective_stop_samples"] == 1


def test_a_model_without_dc_gain_is_refused_for_the_stop_ramp() -> None:
    from pam_control.core.registry import default_values
    from pam_control.core.supervisor import SUPERVISOR_PARAMS, supervisor_config

    values = {**default_values(), **{s.name: s.default for s in SUPERVISOR_PARAMS}}
    with pytest.raises(ValueError, match="DC gain"):
        supervisor_config({**values, "model.b": [0.01, -0.01]})


class PreviewSineRef(SineRef):
    """SineRef that also previews y*(t + jT)."""

    def preview(self, t_ns: int, period_ns: int, n: int) -> list[float]:
        return [10.0 * math.sin(math.pi * (t_ns + j * period_ns) * 1e-9) for j in range(n + 1)]


def test_the_loop_hands_the_rig_matched_law_the_references_preview_blended_too() -> None:
    loop = make_loop("rh_afsmc", ref=PreviewSineRef(), reentry_blend=0.5)
    core = loop.controller
    n = core.preview_steps
    assert n > 1
    seen: list = []
    give = core.set_preview
    core.set_preview = lambda refs: (seen.append(refs), give(refs))  # type: ignore[method-assign]
    plant = Plant()
    run(loop, plant, 0, 300)
    assert len(seen) == 300 and all(r is not None and len(r) == n + 1 for r in seen)
    ref = PreviewSineRef().preview(299 * T, T, n)
    assert seen[-1] == pytest.approx(ref, abs=1e-12)
    # after a stall the loop blends from the joint: the preview carries the same offset
    loop.step(340 * T, plant.y[0])
    seen.clear()
    tick = loop.step(341 * T, plant.y[0])
    assert tick.kind == COMMAND and seen[-1][0] == pytest.approx(tick.y_ref, abs=1e-9)
    assert abs(seen[-1][0] - PreviewSineRef().preview(341 * T, T, n)[0]) > 0.1  # blended
    # a reference without a preview: none given, the law extrapolates
    plain = make_loop("rh_afsmc")
    calls: list = []
    plain.controller.set_preview = calls.append  # type: ignore[method-assign]
    run(plain, Plant(), 0, 5)
    assert calls == [None] * 5
