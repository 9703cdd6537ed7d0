"""Offline closed loop: exact s-decay on the ideal plant, timing of commands, divergence flags."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pytest

from pam_control.core.controllers import make_afsmc, make_smc
from pam_control.core.trajectories import make_trajectory
from pam_control.core.units import P0_PA, PA_PER_KPA
from pam_control.rig.physics import RigModel, counts_to_degrees
from pam_control.rig.presets import load_preset
from pam_control.sim.closed_loop import AdcCalibration, LoadStep, adc_calibration, simulate

A1, A2, B1, B2 = -1.9345, 0.9765, 0.0126, 0.0124
DT = 0.005


@dataclass(frozen=True)
class FineAdcParams:
    """A potentiometer so fine that quantisation is far below the test tolerances."""

    adc_offset_counts: int = 2048
    rad_per_count: float = 1e-13
    adc_direction: int = 1


class ArxRig:
    """The Table 1 model (Eq. 9 with p = 0) as a rig: ZOH input, exact at the samples.

    ``y_j = -a1 y_{j-1} - a2 y_{j-2} + b1 u_{j-1} + b2 u_{j-2}``, where ``u_{j-1}`` is the
    ΔP in effect at the end of the interval ``[t_{j-1}, t_j)`` (the last setpoint applied
    before ``t_j``). Records when each setpoint arrived.
    """

    def __init__(self, dt: float = DT, disturbance: float = 0.0) -> None:
        self.dt = dt
        self.p = disturbance
        self.params = FineAdcParams()
        self.applied: list[tuple[float, float]] = []
        self.reset()

    def reset(self, theta: float = 0.0) -> None:
        self.t = 0.0
        self._j = 0
        self._y = [0.0, 0.0]  # y_j, y_{j-1} [deg]
        self._u = [0.0, 0.0]  # u of intervals j, j-1 [kPa]
        self._u_now = 0.0

    @property
    def theta(self) -> float:
        return math.radians(self._y[0])

    def advance_to(self, t: float) -> None:
        assert t >= self.t - 1e-15
        while (self._j + 1) * self.dt <= t + 1e-12:
            y_new = (-A1 * self._y[0] - A2 * self._y[1] + B1 * self._u_now + B2 * self._u[1]
                     + self.p)
            self._y = [y_new, self._y[0]]
            self._u = [0.0, self._u_now]
            self._j += 1
        self.t = t

    def sample_adc(self) -> int:
        return round(self.params.adc_offset_counts + self.theta / self.params.rad_per_count)

    def set_valve_setpoints(self, p1_pa: float, p2_pa: float) -> None:
        du = (p1_pa - p2_pa) / (2.0 * PA_PER_KPA)
        assert p1_pa + p2_pa == pytest.approx(2 * P0_PA)
        self._u_now = du
        self.applied.append((self.t, du))

    def set_load(self, mass_kg: float) -> None:
        self.load = mass_kg


@pytest.mark.parametrize("latency", [0.0, 0.0005, 0.0049])
def test_smc_on_the_exact_model_decays_as_the_reaching_law(latency: float) -> None:
    ctrl = make_smc()  # K_sw = 0.5
    ref = make_trajectory("sine", amplitude=5.0, frequency=0.5, offset=1.0)
    r = simulate(ctrl, ArxRig(), ref, 0.5, latency=latency)
    s = r.s
    assert np.max(np.abs(r.u)) < 150.0  # unsaturated: the law is exact
    assert s[0] == pytest.approx(1.0, abs=1e-9)  # e_0 = 1 deg, e_{-1} = 0
    np.testing.assert_allclose(s[1:25], s[0:24] / 1.5, rtol=0, atol=1e-9)
    assert np.all(np.abs(s[40:]) < 1e-6)
    assert not r.diverged


def test_afsmc_on_the_exact_model_follows_eq33() -> None:
    # s_{k+1} = s_k/(1+K_sw) - (p - p_hat_k) (Eq. 33, causal), with p = 0.3 deg per sample.
    ctrl = make_afsmc()
    ref = make_trajectory("mixed_sine", frequency=0.5, scale=0.2, offset=1.0)
    r = simulate(ctrl, ArxRig(disturbance=0.3), ref, 3.0)
    assert np.max(np.abs(r.u)) < 190.0
    s, p_hat = r.s, r.p_hat
    np.testing.assert_allclose(s[1:], s[:-1] / 1.5 - (0.3 - p_hat[:-1]), rtol=0, atol=1e-8)
    assert abs(p_hat[-1] - 0.3) < 0.05  # the estimate converges to the disturbance


def test_real_rig_paper_preset_reproduces_the_decay_approximately() -> None:
    # The continuous rig is Table 1 only up to rounding (b1 = 0.01255 vs 0.0126), so the
    # reaching law holds to within 5 % while s is large compared with the model error.
    params = load_preset("paper").replace(adc_noise_counts=0.0, adc_bits=24,
                                          adc_offset_counts=1 << 23)
    ref = make_trajectory("constant", value=1.0)
    r = simulate(make_smc(), RigModel(params), ref, 0.05, latency=0.0)
    assert np.max(np.abs(r.u)) < 150.0
    ratio = r.s[1:6] / r.s[0:5]
    np.testing.assert_allclose(ratio, 1 / 1.5, rtol=0.05)


def test_commands_arrive_after_the_latency_and_queue_beyond_a_period() -> None:
    for latency in (0.0005, 0.012):
        rig = ArxRig()
        r = simulate(make_smc(), rig, make_trajectory("constant", value=2.0), 0.1,
                     latency=latency)
        times = np.array([t for t, _ in rig.applied])
        np.testing.assert_allclose(times, np.arange(times.size) * DT + latency, atol=1e-12)
        np.testing.assert_allclose([u for _, u in rig.applied], r.u[: times.size], atol=1e-9)
        expected = int(math.floor((0.1 - latency) / DT - 1e-9)) + 1
        assert times.size == expected


def test_load_step_is_applied_at_its_time() -> None:
    rig = RigModel(load_preset("paper"), seed=1)
    r = simulate(make_afsmc(), rig, make_trajectory("mixed_sine", frequency=0.5), 2.0,
                 load_step=(1.0, 5.0))
    assert r.load_step == LoadStep(1.0, 5.0)
    assert rig.params.load_mass == 5.0
    assert not r.diverged
    # The gravity torque of the load shows up in the error right after 1 s.
    before = np.abs(r.e[(r.t > 0.5) & (r.t < 1.0)]).max()
    after = np.abs(r.e[(r.t > 1.0) & (r.t < 1.3)]).max()
    assert after > 1.5 * before


def test_calibration_is_the_angle_sensors() -> None:
    cal = adc_calibration(load_preset("paper"))
    assert cal.offset_counts == 2048 and cal.direction == 1
    assert cal.rad_per_count == pytest.approx(math.radians(270.0) / 4096)
    assert cal.to_deg(2048 + 4096 / 270.0) == pytest.approx(1.0)
    assert adc_calibration(None) == AdcCalibration()
    # the calibration matching a rig inverts that rig's potentiometer (to a quantum)
    params = load_preset("paper").replace(adc_direction=-1, adc_offset_counts=1000,
                                          adc_noise_counts=0.0)
    cal = adc_calibration(params)
    rig = RigModel(params, seed=0)
    for theta in (-0.5, 0.0, 0.3):
        rig.reset(theta=theta)
        assert cal.to_rad(rig.sample_adc()) == pytest.approx(theta, abs=cal.rad_per_count)
        assert counts_to_degrees(rig.sample_adc(), params) == cal.to_deg(rig.sample_adc())


def test_recorded_signals_are_consistent() -> None:
    rig = RigModel(load_preset("paper"), seed=3)
    ref = make_trajectory("sine", amplitude=20.0, frequency=1.0)
    r = simulate(make_afsmc(), rig, ref, 1.0)
    assert r.n == 200 and r.t[1] == pytest.approx(DT)
    np.testing.assert_allclose(r.y_ref, ref.position(r.t))
    np.testing.assert_allclose(r.e, r.y_ref - r.y, atol=1e-12)
    assert np.max(np.abs(r.theta - r.y)) < 0.5  # noise + quantisation only
    assert r.as_array().shape == (200, 8)
    assert rig.t == pytest.approx(1.0)


def test_saturated_command_is_flagged_as_divergence() -> None:
    class Stuck:
        u_min, u_max = -200.0, 200.0

        def step(self, y: float, y_ref_now: float, y_ref_next: float) -> float:
            return 200.0

        def reset(self) -> None:
            pass

    r = simulate(Stuck(), ArxRig(), make_trajectory("constant"), 2.0)
    assert r.diverged and "saturated" in (r.divergence_reason or "")
    assert r.divergence_time == pytest.approx(0.0)
    assert r.n == 400  # the run is not cut short


def test_end_stop_is_flagged_as_divergence() -> None:
    class Push:
        def step(self, y: float, y_ref_now: float, y_ref_next: float) -> float:
            return 150.0

        def reset(self) -> None:
            pass

    r = simulate(Push(), RigModel(load_preset("paper")), make_trajectory("constant"), 1.0)
    assert r.diverged and r.divergence_reason == "joint reached an end stop"
    assert 0.0 < (r.divergence_time or 0.0) < 1.0


def test_faithful_afsmc_diverges_on_the_realistic_rig() -> None:
    rig = RigModel(load_preset("realistic"), seed=0)
    r = simulate(make_afsmc(), rig, make_trajectory("mixed_sine", frequency=0.5), 2.0)
    assert r.diverged


def test_argument_validation() -> None:
    ref = make_trajectory("constant")
    for kwargs, name in (({"dt": 0.0}, "dt"), ({"latency": -1e-3}, "latency"),
                         ({"duration": 0.0}, "duration")):
        args = {"duration": 1.0, **kwargs}
        with pytest.raises(ValueError, match=f"^{name}:"):
            simulate(make_smc(), ArxRig(), ref, **args)
    with pytest.raises(ValueError, match="^seed:"):
        simulate(make_smc(), ArxRig(), ref, 1.0, seed=3)


def test_rig_params_build_a_seeded_rig() -> None:
    ref = make_trajectory("sine", amplitude=10.0, frequency=1.0)
    a = simulate(make_afsmc(), load_preset("paper"), ref, 0.5, seed=7)
    b = simulate(make_afsmc(), load_preset("paper"), ref, 0.5, seed=7)
    c = simulate(make_afsmc(), load_preset("paper"), ref, 0.5, seed=8)
    np.testing.assert_array_equal(a.y, b.y)
    assert not np.array_equal(a.y, c.y)


def test_csv_export(tmp_path) -> None:
    r = simulate(make_smc(), ArxRig(), make_trajectory("constant", value=1.0), 0.05)
    path = tmp_path / "run.csv"
    r.to_csv(str(path))
    lines = path.read_text().splitlines()
    assert lines[0].startswith("t_s,y_ref_deg,y_deg,u_kpa")
    assert len(lines) == 1 + r.n
