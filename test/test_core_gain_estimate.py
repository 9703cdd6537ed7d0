"""The input-gain estimate (core/gain_estimate.py) and the rig-matched law with it (issue 10)."""

from __future__ import annotations

import copy
import math

import numpy as np
import pytest

from pam_control.core.arx import TABLE1_A, TABLE1_B, ArxModel, ArxPlant
from pam_control.core.gain_estimate import GAIN_GATE_DEG, InputGainEstimator
from pam_control.core.rh_smc import make_rh_afsmc, make_rh_smc
from pam_control.core.robustness import closed_loop_radius

ON = {"gain_memory": 2.0}  # experimental, off by default
T = 0.005


def mixed(k: int) -> float:
    return 20.0 * math.sin(2 * math.pi * 0.5 * k * T) + 12.8 * math.sin(math.pi * 0.5 * k * T)


def estimator(**kw: float) -> InputGainEstimator:
    args = {"memory": 2.0, "low": 0.4, "high": 2.5, "rate": 0.5, **kw}
    return InputGainEstimator(TABLE1_A, TABLE1_B, T, **args)


def open_loop(est: InputGainEstimator, gain: float, offset: float, steps: int,
              u_of_k: object, noise: float = 0.05, seed: int = 0) -> list[float]:
    """Drive Table 1 with ``gain`` × b and an output-equation offset; return θ per step."""
    plant = ArxPlant(ArxModel(TABLE1_A, [gain * b for b in TABLE1_B]))
    rng = np.random.default_rng(seed)
    us = [0.0, 0.0]  # v_{k-1}, v_{k-2}: no regulator, v = u
    thetas = []
    for k in range(steps):
        y = plant.y + noise * rng.standard_normal()
        est.commit(est.propose(y, us), y)
        thetas.append(est.theta)
        u = u_of_k(k)  # type: ignore[operator]
        us = [u, us[0]]
        plant.step(u, offset)
    return thetas


def test_the_estimate_finds_the_plants_gain_and_is_rate_limited() -> None:
    est = estimator()
    thetas = open_loop(est, 0.6, 0.0, 2000, lambda k: 30.0 * math.sin(2 * math.pi * 0.7 * k * T))
    assert est.theta == pytest.approx(0.6, abs=0.02)
    assert max(abs(b - a) for a, b in zip(thetas, thetas[1:], strict=False)) <= 0.5 * T + 1e-12
    # 0.4 of change at 0.5/s takes 0.8 s at least
    assert thetas[int(0.7 / T)] > 0.6 + 0.02


def test_a_constant_disturbance_goes_to_the_offset_not_the_gain() -> None:
    est = estimator()
    # offset 0.01 deg per sample in the equation: a load's torque on this joint
    open_loop(est, 1.3, 0.01, 3000, lambda k: 25.0 * math.sin(2 * math.pi * 0.5 * k * T) + 10.0)
    assert est.theta == pytest.approx(1.3, abs=0.03)
    assert est.state.offset == pytest.approx(0.01, abs=0.005)


def test_holding_still_neither_forgets_nor_drifts() -> None:
    est = estimator()
    open_loop(est, 0.7, 0.0, 2000, lambda k: 30.0 * math.sin(2 * math.pi * 0.7 * k * T))
    learned, cov = est.theta, est.state.cov
    thetas = open_loop(est, 0.7, 0.0, 4000, lambda k: 15.0, seed=1)  # 20 s at one pressure
    assert max(abs(t - learned) for t in thetas) < 0.03
    assert est.state.cov[0] <= cov[0] * 1.01  # no wind-up while nothing moves


def test_bounds_and_restart() -> None:
    est = estimator(high=2.0)
    thetas = open_loop(est, 4.0, 0.0, 4000, lambda k: 20.0 * math.sin(2 * math.pi * 0.7 * k * T))
    assert max(thetas) <= 2.0 and est.theta == pytest.approx(2.0, abs=0.01)
    kept = est.theta
    est.restart()
    assert est.propose(0.0, [0.0, 0.0]) is None  # the angle history is gone
    assert est.theta == kept
    est.reset()
    assert est.theta == 1.0


@pytest.mark.parametrize(("kw", "name"), [
    ({"memory": T}, "gain_memory"), ({"low": 1.2}, "gain_min"), ({"high": 0.9}, "gain_max"),
    ({"rate": 0.0}, "gain_rate"), ({"gate": -1.0}, "gate")])
def test_invalid_settings_are_named(kw: dict, name: str) -> None:
    with pytest.raises(ValueError, match=name):
        estimator(**kw)


def closed_loop(ctrl: object, gain: float, steps: int = 4000) -> tuple[float, list[float]]:
    plant = ArxPlant(ArxModel(TABLE1_A, [gain * b for b in TABLE1_B]))
    rng = np.random.default_rng(2)
    err, thetas = [], []
    for k in range(steps):
        ctrl.step(plant.y + 0.05 * rng.standard_normal(), mixed(k), mixed(k + 1))  # type: ignore[attr-defined]
        thetas.append(ctrl.gain_estimate)  # type: ignore[attr-defined]
        plant.step(ctrl.u, 0.0)  # type: ignore[attr-defined]
        err.append(mixed(k + 1) - plant.y)
    return float(np.sqrt(np.mean(np.square(err[steps // 2:])))), thetas


@pytest.mark.parametrize("gain", [0.6, 1.4])
def test_the_law_with_the_estimate_tracks_a_plant_whose_gain_is_off(gain: float) -> None:
    with_estimate, thetas = closed_loop(make_rh_afsmc(**ON), gain)
    identified, _ = closed_loop(make_rh_afsmc(gain_memory=0.0), gain)
    assert thetas[-1] == pytest.approx(gain, abs=0.05)
    assert with_estimate < 0.5 * identified
    assert with_estimate < 0.3


def test_handover_keeps_the_estimate_reset_forgets_it() -> None:
    ctrl = make_rh_smc(gain_memory=2.0)
    closed_loop(ctrl, 0.6, 2000)
    learned = ctrl.gain_estimate
    assert learned == pytest.approx(0.6, abs=0.05)
    gains = ctrl.gain.copy()
    ctrl.handover([1.0] * 10, 0.0, [5.0] * 20)
    assert ctrl.gain_estimate == learned
    np.testing.assert_allclose(ctrl.gain, gains)
    ctrl.reset()
    assert ctrl.gain_estimate == 1.0
    np.testing.assert_allclose(ctrl.gain, make_rh_smc(gain_memory=2.0).gain)


def test_the_estimate_is_off_by_default() -> None:
    ctrl = make_rh_afsmc()
    closed_loop(ctrl, 0.6, 1000)
    assert ctrl.gain_estimate == 1.0
    np.testing.assert_allclose(ctrl.gain, make_rh_afsmc().gain)


def test_the_non_adaptive_form_adapts_nothing() -> None:
    assert make_rh_smc().gain_estimate == 1.0
    ctrl = make_rh_smc()
    closed_loop(ctrl, 0.6, 1000)
    assert ctrl.gain_estimate == 1.0 and ctrl.p_hat == 0.0


def test_the_gain_row_and_the_prediction_scale_with_the_estimate() -> None:
    """K(θ) = K(1)/θ: G and the move penalty ρ b1² both scale with the input gain."""
    ctrl = make_rh_afsmc(dead_time=0.02, lag_tau=0.04, **ON)
    scaled = make_rh_afsmc(dead_time=0.02, lag_tau=0.04, b=[0.6 * b for b in TABLE1_B],
                           gain_memory=0.0)
    ctrl._apply_gain(0.6)
    np.testing.assert_allclose(ctrl.gain, scaled.gain, rtol=1e-12)
    assert ctrl._bias_den == pytest.approx(scaled._bias_den, rel=1e-12)


def test_the_robustness_check_sees_the_law_at_the_identified_gain() -> None:
    on = closed_loop_radius(lambda: make_rh_smc(dead_time=0.02, lag_tau=0.04, gain_memory=2.0),
                            TABLE1_A, TABLE1_B, T, 1.4, 0.04, 4)
    off = closed_loop_radius(lambda: make_rh_smc(dead_time=0.02, lag_tau=0.04, gain_memory=0.0),
                             TABLE1_A, TABLE1_B, T, 1.4, 0.04, 4)
    assert on == pytest.approx(off, rel=1e-9)


def test_a_refused_step_leaves_the_estimate_as_it_was() -> None:
    ctrl = make_rh_afsmc(**ON)
    closed_loop(ctrl, 0.8, 600)
    twin = copy.deepcopy(ctrl)
    with pytest.raises(ValueError):
        ctrl.step(math.nan, 1.0, 1.0)
    assert ctrl.gain_estimate == twin.gain_estimate
    assert ctrl.step(0.5, 1.0, 1.1) == twin.step(0.5, 1.0, 1.1)


def test_gate_is_about_the_angle_noise() -> None:
    assert 0.0 < GAIN_GATE_DEG <= 0.1
