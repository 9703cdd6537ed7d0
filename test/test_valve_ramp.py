"""Controlled stops without ROS: the ramp profile, its rate derivation and the joint's speed.

The speed checks run the stop profiles through the rig physics (``RigModel``) from rest at
θ ≈ 29.8° (ΔP = 50 kPa, the fault audit's case) and print the measured peak speeds.
"""

from __future__ import annotations

import math

import pytest

from pam_control.canbus.ramp import (
    DC_GAIN_DEG_PER_KPA,
    LINEAR_MARGIN,
    LINEAR_RAMP_OVERSHOOT,
    NATURAL_PERIOD_S,
    PressureRamp,
    ramp_distance,
    ramp_duration,
    stop_rate,
)
from pam_control.rig.physics import RigModel, RigParams, linearise

P0 = 200e3
DT = 0.005  # one write per loop sample, like the driver's stop timer
SPEED_LIMIT = 30.0  # deg/s, the driver's default stop_max_speed


def peak_speed(profile, dp0: float = 50e3, duration: float = 3.0,
               params: RigParams | None = None) -> tuple[float, float, float]:
    """Rest at the equilibrium of ``dp0``, then write ``profile(t)`` every 5 ms.

    Returns (theta at the start [deg], peak |omega| during ``duration`` [deg/s], final theta).
    """
    params = params or RigParams()
    model = RigModel(params)
    lin = linearise(params)
    model.reset(math.radians(lin.dc_gain * dp0 * 1e-3))
    model.set_valve_setpoints(P0 + dp0, P0 - dp0)
    model.advance_to(6.0)  # settle: with a load the rest angle differs from K dP
    theta0, t0, peak, k = math.degrees(model.theta), model.t, 0.0, 0
    while model.t < t0 + duration - 1e-9:
        p1, p2 = profile(k * DT)
        model.set_valve_setpoints(p1, p2)
        for j in range(1, 6):
            model.advance_to(t0 + k * DT + j * DT / 5)
            peak = max(peak, abs(math.degrees(model.omega)))
        k += 1
    return theta0, peak, math.degrees(model.theta)


def test_the_constants_match_the_rig() -> None:
    lin = linearise(RigParams())
    assert DC_GAIN_DEG_PER_KPA == pytest.approx(lin.dc_gain, rel=0.01)
    assert NATURAL_PERIOD_S == pytest.approx(2 * math.pi / lin.natural_frequency, rel=0.01)
    zeta = lin.damping_ratio
    assert LINEAR_RAMP_OVERSHOOT == pytest.approx(
        1 + math.exp(-math.pi * zeta / math.sqrt(1 - zeta**2)), rel=0.02)
    assert stop_rate(30.0) == pytest.approx(30.0 / (0.595 * 1.25) * 1e3)
    with pytest.raises(ValueError):
        stop_rate(0.0)


def test_profile_closed_form() -> None:
    rate, blend = 40e3, 0.15
    d = 50e3  # long: accel, cruise, decel
    total = d / rate + blend
    assert ramp_duration(d, rate, blend) == pytest.approx(total)
    assert ramp_distance(d, rate, blend, blend) == pytest.approx(0.5 * rate * blend)
    assert ramp_distance(d, rate, blend, total / 2) == pytest.approx(d / 2)
    assert ramp_distance(d, rate, blend, total) == d
    assert ramp_distance(d, rate, blend, -1.0) == 0.0
    short = 1e3  # triangular rate profile
    t1 = math.sqrt(short * blend / rate)
    assert ramp_duration(short, rate, blend) == pytest.approx(2 * t1)
    assert ramp_distance(short, rate, blend, t1) == pytest.approx(short / 2)
    assert ramp_duration(d, rate, 0.0) == pytest.approx(d / rate)
    # rate never exceeds `rate`, position is monotone
    prev, ts = 0.0, [i * 1e-3 for i in range(int(total * 1e3) + 2)]
    for t in ts[1:]:
        s = ramp_distance(d, rate, blend, t)
        assert s >= prev and (s - prev) / 1e-3 <= rate * 1.0001
        prev = s


def test_pressure_ramp_moves_both_channels_together_and_can_be_bounded() -> None:
    ramp = PressureRamp((250e3, 150e3), (P0, P0), t0=10.0, rate=40e3, blend=0.15)
    assert ramp.at(10.0) == (250e3, 150e3) and ramp.at(ramp.t_end) == (P0, P0)
    p1, p2 = ramp.at(10.0 + ramp.duration / 2)
    assert p1 == pytest.approx(225e3) and p2 == pytest.approx(175e3)
    short = PressureRamp((400e3, 0.0), (P0, P0), 0.0, rate=40e3, blend=0.15, max_duration=2.0)
    assert short.duration == pytest.approx(2.0)
    assert PressureRamp((P0, P0), (P0, P0), 0.0, 40e3).duration == 0.0


def test_step_to_p0_exceeds_1000_deg_s_the_s_curve_stays_under_the_limit() -> None:
    """The hazard of issue 12 and its fix, on the rig physics."""
    rate = stop_rate(SPEED_LIMIT)
    theta0, step_peak, _ = peak_speed(lambda t: (P0, P0))
    ramp = PressureRamp((P0 + 50e3, P0 - 50e3), (P0, P0), 0.0, rate, 0.15)
    _, ramp_peak, theta_end = peak_speed(ramp.at, duration=ramp.duration + 1.0)
    print(f"from theta {theta0:.1f} deg: step {step_peak:.0f} deg/s; S-curve at "
          f"{rate * 1e-3:.1f} kPa/s over {ramp.duration:.2f} s: {ramp_peak:.1f} deg/s")
    assert theta0 == pytest.approx(29.8, abs=0.3)
    assert step_peak > 1000.0
    assert ramp_peak < SPEED_LIMIT
    assert abs(theta_end) < 1.0  # it did get to the safe state (θ ≈ 0 at P0/P0)


@pytest.mark.parametrize("dp0", [-90e3, -20e3, 6e3, 10e3, 50e3, 90e3])
@pytest.mark.parametrize("load", [0.0, 1.0, 2.0])
def test_the_s_curve_bound_holds_over_the_range_and_with_a_load(dp0: float, load: float) -> None:
    """Within the ±60° range of motion (|dP| < 100 kPa), unloaded and with 1-2 kg on the arm."""
    params = RigParams().replace(load_mass=load) if load else RigParams()
    ramp = PressureRamp((P0 + dp0, P0 - dp0), (P0, P0), 0.0, stop_rate(SPEED_LIMIT), 0.15)
    _, peak, _ = peak_speed(ramp.at, dp0, ramp.duration + 1.0, params)
    print(f"dP0 {dp0 * 1e-3:.0f} kPa, load {load} kg: peak {peak:.1f} deg/s")
    assert peak < SPEED_LIMIT


def test_from_the_end_stop_the_speed_is_bounded_by_the_linear_overshoot() -> None:
    """Known limit: pressed on the end stop (dP 150 kPa) the joint only leaves it mid-ramp.

    It then sees a sudden rate change, so its peak is the linear ramp's: up to
    ``LINEAR_RAMP_OVERSHOOT * K * R`` (≈ 46 °/s for the default 30 °/s), not the S-curve's.
    """
    rate = stop_rate(SPEED_LIMIT)
    ramp = PressureRamp((P0 + 150e3, P0 - 150e3), (P0, P0), 0.0, rate, 0.15)
    _, peak, _ = peak_speed(ramp.at, 150e3, ramp.duration + 1.0)
    bound = LINEAR_RAMP_OVERSHOOT * DC_GAIN_DEG_PER_KPA * rate * 1e-3
    print(f"from the end stop: peak {peak:.1f} deg/s (bound {bound:.1f})")
    assert SPEED_LIMIT < peak < 1.05 * bound


def test_the_module_fallback_linear_ramp_stays_under_the_limit() -> None:
    from pam_control.canbus.devices import FALLBACK_RAMP_PA_S

    assert FALLBACK_RAMP_PA_S <= stop_rate(SPEED_LIMIT, margin=LINEAR_MARGIN)
    ramp = PressureRamp((P0 + 50e3, P0 - 50e3), (P0, P0), 0.0, FALLBACK_RAMP_PA_S)
    _, peak, _ = peak_speed(ramp.at, duration=ramp.duration + 1.0)
    # the same linear ramp at v/K (no margin) overshoots: the margin is needed
    fast = PressureRamp((P0 + 50e3, P0 - 50e3), (P0, P0), 0.0, stop_rate(SPEED_LIMIT, margin=1))
    _, fast_peak, _ = peak_speed(fast.at, duration=fast.duration + 1.0)
    print(f"module linear ramp {FALLBACK_RAMP_PA_S * 1e-3:.0f} kPa/s: {peak:.1f} deg/s; "
          f"at v/K: {fast_peak:.1f} deg/s")
    assert peak < SPEED_LIMIT < fast_peak
