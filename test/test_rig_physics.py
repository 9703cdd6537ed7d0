"""Physics sanity of the simulated rig (pam_control.rig.physics) and its presets."""

from __future__ import annotations

import math

import pytest

from pam_control.core.units import DEG_PER_RAD, P0_PA, PA_PER_KPA
from pam_control.rig.physics import (
    TARGET_C1,
    TARGET_C2,
    TARGET_C3,
    RigModel,
    RigParams,
    dynamics,
    linearise,
    total_inertia,
)
from pam_control.rig.presets import PRESET_NAMES, load_preset, preset_description, read_presets

DT = 0.005


def quiet(name: str = "paper", **overrides: object) -> RigParams:
    """Load a preset with the angle noise off (overrides applied on top)."""
    return load_preset(name, {"adc_noise_counts": 0.0, **overrides})


def set_dp(model: RigModel, dp_kpa: float) -> None:
    model.set_valve_setpoints(P0_PA + dp_kpa * PA_PER_KPA, P0_PA - dp_kpa * PA_PER_KPA)


def run(model: RigModel, duration: float, dt: float = DT) -> list[float]:
    """Advance ``duration`` seconds in steps of ``dt``; return theta after each step."""
    t0 = model.t
    out = []
    for k in range(1, round(duration / dt) + 1):
        model.advance_to(t0 + k * dt)
        out.append(model.theta)
    return out


# --- parameters and presets -----------------------------------------------------------------


def test_paper_defaults_match_table1_continuous_equivalent() -> None:
    lin = linearise(RigParams())
    assert lin.c1 == pytest.approx(TARGET_C1, rel=1e-4)
    assert lin.c2 == pytest.approx(TARGET_C2, rel=1e-4)
    assert lin.c3 == pytest.approx(TARGET_C3, rel=1e-4)
    assert lin.damping_ratio == pytest.approx(0.0576, abs=1e-4)
    assert lin.dc_gain == pytest.approx(0.595, abs=1e-3)  # deg/kPa, architecture brief


def test_yaml_paper_preset_equals_dataclass_defaults() -> None:
    assert load_preset("paper") == RigParams()


def test_every_shipped_preset_loads_and_is_documented() -> None:
    assert set(PRESET_NAMES) <= set(read_presets())
    for name in PRESET_NAMES:
        assert isinstance(load_preset(name), RigParams)
        assert len(preset_description(name)) > 40
    assert load_preset("paper_load").load_mass == 5.0
    real = load_preset("realistic")
    assert 0.01 <= real.valve_tau <= 0.1
    assert 0.02 <= real.valve_dead_time <= 0.04
    assert real.valve_backlash > 0.0 and real.muscle_hysteresis > 0.0


def test_overrides_apply() -> None:
    p = load_preset("realistic", {"valve_tau": 0.05, "adc_bits": 10, "adc_offset_counts": 512,
                                       "slack_muscles": False})
    assert (p.valve_tau, p.adc_bits, p.slack_muscles) == (0.05, 10, False)
    assert p.valve_dead_time == load_preset("realistic").valve_dead_time


@pytest.mark.parametrize(
    ("name", "overrides", "needle"),
    [
        ("no_such_rig", None, "no_such_rig"),
        ("paper", {"pully_radius": 0.03}, "pully_radius"),
        ("paper", {"valve_tau": "fast"}, "valve_tau"),
        ("paper", {"valve_tau": True}, "valve_tau"),
        ("paper", {"slack_muscles": 1}, "slack_muscles"),
        ("paper", {"adc_bits": 12.0}, "adc_bits"),
        ("paper", {"inertia": math.nan}, "inertia"),
        ("paper", {"load_mass": math.inf}, "load_mass"),
        ("paper", {"inertia": -1.0}, "inertia"),
        ("paper", {"max_substep": 0.002}, "max_substep"),
        ("paper", {"adc_direction": 0}, "adc_direction"),
        ("paper", {"adc_offset_counts": 5000}, "adc_offset_counts"),
        ("paper", {"valve_p_min": 1.0e6}, "valve_p_min"),
    ],
)
def test_bad_presets_and_overrides_raise_value_error_naming_the_key(
    name: str, overrides: dict | None, needle: str
) -> None:
    with pytest.raises(ValueError, match=needle):
        load_preset(name, overrides)


def test_base_cycle_and_unknown_base_are_rejected(tmp_path) -> None:
    path = tmp_path / "p.yaml"
    path.write_text("presets:\n  a: {base: b}\n  b: {base: a}\n  c: {base: zz}\n")
    with pytest.raises(ValueError, match="cycle"):
        load_preset("a", path=path)
    with pytest.raises(ValueError, match="zz"):
        load_preset("c", path=path)


# --- statics and sign convention ------------------------------------------------------------


def test_equal_pressures_rest_at_zero() -> None:
    model = RigModel(quiet())
    theta = run(model, 1.0)
    assert max(abs(v) for v in theta) == 0.0
    assert model.sample_adc() == 2048


def test_positive_dp_turns_theta_positive_to_the_dc_gain() -> None:
    model = RigModel(quiet())
    set_dp(model, 10.0)
    theta = run(model, 4.0)
    assert theta[0] > 0.0
    expected = 10.0 * linearise(model.params).dc_gain  # degrees
    assert theta[-1] * DEG_PER_RAD == pytest.approx(expected, rel=2e-3)
    assert model.sample_adc() > 2048
    set_dp(model, -10.0)
    assert run(model, 4.0)[-1] * DEG_PER_RAD == pytest.approx(-expected, rel=2e-3)


def test_dynamics_is_a_pure_function_matching_the_linearisation() -> None:
    p = RigParams()
    lin = linearise(p)
    th, om = 0.01, 0.2
    x = (th, om, p.p0, p.p0, 0.0, 0.0)
    dx = dynamics(0.0, x, (p.p0, p.p0), p)
    assert dx[0] == om
    expected = -lin.c2 * om - lin.c3 * th
    assert dx[1] == pytest.approx(expected, rel=1e-9)
    assert dynamics(0.0, x, (p.p0, p.p0), p) == dx


# --- dynamics -------------------------------------------------------------------------------


def _peaks(samples: list[float], dt: float) -> list[tuple[float, float]]:
    """Local maxima refined by a parabola through three samples: (time, value)."""
    out = []
    for i in range(1, len(samples) - 1):
        a, b, c = samples[i - 1], samples[i], samples[i + 1]
        if b > a and b >= c and b > 0.0:
            denom = a - 2.0 * b + c
            shift = 0.5 * (a - c) / denom if denom else 0.0
            out.append(((i + 1 + shift) * dt, b - 0.25 * (a - c) * shift))
    return out


def test_free_oscillation_decays_at_the_rate_of_c2_c3() -> None:
    model = RigModel(quiet())
    model.reset(theta=math.radians(5.0))
    dt = 0.001
    theta = run(model, 1.5, dt)
    peaks = _peaks(theta, dt)
    assert len(peaks) >= 8
    lin = linearise(model.params)
    zeta, wn = lin.damping_ratio, lin.natural_frequency
    expected = 2.0 * math.pi * zeta / math.sqrt(1.0 - zeta * zeta)
    n = len(peaks) - 1
    measured = math.log(peaks[0][1] / peaks[-1][1]) / n
    assert measured == pytest.approx(expected, rel=0.02)
    period = (peaks[-1][0] - peaks[0][0]) / n
    assert period == pytest.approx(2.0 * math.pi / (wn * math.sqrt(1.0 - zeta**2)), rel=0.01)


def test_end_stops_hold() -> None:
    model = RigModel(quiet())
    limit = model.params.theta_limit
    for dp, sign in ((200.0, 1.0), (-200.0, -1.0)):
        set_dp(model, dp)
        theta = run(model, 3.0)
        # an ideal 200 kPa step hits the stop at ~70 rad/s: a few degrees of bumper travel
        assert max(abs(v) for v in theta) < limit + math.radians(5.0)
        assert sign * theta[-1] > limit  # resting on the stop
        assert sign * theta[-1] < limit + math.radians(0.5)
        assert model.true_state()["at_end_stop"]
    assert model.clamped_setpoints == 2  # P0 - 200 kPa = 0 Pa < p_min, twice


def test_setpoints_are_clamped_to_the_regulator_range() -> None:
    model = RigModel(quiet())
    model.set_valve_setpoints(2.0e6, -1.0)
    assert model.pressures == (model.params.valve_p_max, model.params.valve_p_min)
    with pytest.raises(ValueError, match="p1_pa"):
        model.set_valve_setpoints(math.nan, P0_PA)


def test_regulator_dead_time_then_first_order_lag() -> None:
    tau, dead = 0.03, 0.025
    model = RigModel(quiet(valve_tau=tau, valve_dead_time=dead))
    model.advance_to(0.1)
    step = 20e3
    model.set_valve_setpoints(P0_PA + step, P0_PA)
    model.advance_to(0.1 + dead - 1e-9)
    assert model.pressures[0] == P0_PA
    assert model.true_state()["pending_setpoints"] == 1
    for dt_after in (0.0, 0.01, tau, 0.1):
        model.advance_to(0.1 + dead + dt_after)
        expected = P0_PA + step * (1.0 - math.exp(-dt_after / tau))
        assert model.pressures[0] == pytest.approx(expected, abs=1e-3)
    assert model.pressures[1] == P0_PA


def test_ideal_regulator_applies_at_the_exact_time() -> None:
    model = RigModel(quiet())
    model.advance_to(0.0123)
    model.set_valve_setpoints(P0_PA + 1e3, P0_PA - 1e3)
    assert model.pressures == (P0_PA + 1e3, P0_PA - 1e3)
    assert model.measured_pressures() == model.pressures


def test_valve_backlash_ignores_small_reversals() -> None:
    width = 4000.0
    model = RigModel(quiet(valve_backlash=width))
    model.set_valve_setpoints(P0_PA + 10e3, P0_PA)
    assert model.pressures[0] == P0_PA + 10e3 - width / 2
    model.set_valve_setpoints(P0_PA + 7e3, P0_PA)  # reversal inside the band: no change
    assert model.pressures[0] == P0_PA + 10e3 - width / 2
    model.set_valve_setpoints(P0_PA, P0_PA)
    assert model.pressures[0] == P0_PA + width / 2


def test_muscle_hysteresis_leaves_a_rest_angle_gap() -> None:
    """A slow 0 -> +/-30 -> 0 kPa sweep ends on opposite sides of zero (realistic preset)."""
    params = quiet("realistic", valve_backlash=0.0)
    rest = []
    for peak in (30.0, -30.0):
        model = RigModel(params)
        n = 800
        for k in range(2 * n + 400):
            model.advance_to(k * DT)
            set_dp(model, peak * max(0.0, min(k / n, 2.0 - k / n)))
        rest.append(model.theta * DEG_PER_RAD)
    assert rest[0] == pytest.approx(-rest[1], abs=1e-9)
    assert 1.0 < rest[0] < 6.0  # degrees of hysteresis at dP = 0, on the side it came from


def test_load_shifts_the_equilibrium_by_the_gravity_torque() -> None:
    params = quiet("paper_load")
    model = RigModel(params)
    run(model, 10.0)
    r = params.pulley_radius
    stiffness = 2.0 * (params.k0 + params.k1 * params.p0) * r * r
    mgl = params.load_mass * params.gravity * params.load_arm

    def residual(th: float) -> float:
        return -stiffness * th - mgl * math.sin(th + params.load_arm_angle)

    lo, hi = -1.0, 0.0
    for _ in range(80):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if residual(mid) > 0.0 else (lo, mid)
    assert model.theta == pytest.approx(0.5 * (lo + hi), abs=1e-5)
    assert -12.0 < model.theta * DEG_PER_RAD < -6.0
    assert total_inertia(params) == pytest.approx(params.inertia + 5.0 * 0.03**2)


def test_sudden_load_conserves_angular_momentum() -> None:
    model = RigModel(quiet())
    set_dp(model, 20.0)
    run(model, 0.02)
    j0, w0 = total_inertia(model.params), model.omega
    model.set_load(5.0)
    assert total_inertia(model.params) * model.omega == pytest.approx(j0 * w0)
    assert model.true_state()["load_mass"] == 5.0


def test_same_seed_same_noise_other_seed_other_noise() -> None:
    def readings(seed: int) -> list[int]:
        model = RigModel(load_preset("realistic"), seed=seed)
        out = []
        for k in range(200):
            model.advance_to(k * DT)
            if k == 10:
                set_dp(model, 5.0)
            out.append(model.sample_adc())
            out.append(round(model.measured_pressures()[0]))
        return out

    assert readings(7) == readings(7)
    assert readings(7) != readings(8)


def test_adc_noise_has_the_configured_sigma_and_counts_are_clamped() -> None:
    model = RigModel(load_preset("paper"), seed=3)
    counts = [model.sample_adc() for _ in range(4000)]
    mean = sum(counts) / len(counts)
    sigma = math.sqrt(sum((c - mean) ** 2 for c in counts) / (len(counts) - 1))
    assert mean == pytest.approx(2048, abs=0.1)
    # quantisation adds about 1/12 count^2 of variance
    assert sigma == pytest.approx(math.sqrt(0.76**2 + 1.0 / 12.0), rel=0.06)
    high = RigModel(quiet(pot_range=0.5))  # 0.5 rad full scale: 60 deg is off the scale
    set_dp(high, 200.0)
    run(high, 1.0)
    assert high.sample_adc() == 4095


def test_rk4_substep_independence() -> None:
    def trajectory(max_substep: float) -> list[float]:
        model = RigModel(quiet(max_substep=max_substep))
        out = []
        for k in range(200):
            model.advance_to(k * DT)
            set_dp(model, 8.0 * math.sin(2.0 * math.pi * 3.0 * k * DT) + (4.0 if k % 7 else -4.0))
            out.append(model.theta)
        return out

    coarse, fine = trajectory(1e-3), trajectory(5e-4)
    assert max(abs(a - b) for a, b in zip(coarse, fine, strict=True)) < 1e-6
    assert max(abs(v) for v in coarse) > 0.02


def test_advance_to_is_exact_and_never_goes_back() -> None:
    model = RigModel(quiet())
    model.advance_to(0.0037)
    assert model.t == 0.0037
    model.advance_to(0.0037)
    with pytest.raises(ValueError, match="back in time"):
        model.advance_to(0.001)


def test_reseed_restarts_the_noise() -> None:
    model = RigModel(load_preset("realistic"), seed=4)
    first = [model.sample_adc() for _ in range(50)]
    model.reseed(4)
    assert [model.sample_adc() for _ in range(50)] == first
