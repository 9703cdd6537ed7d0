"""System identification of the simulated rig: ARX(2,2) at 5 ms recovers Table 1."""

from __future__ import annotations

import numpy as np
import pytest

from pam_control.core.sysid import arx_to_continuous, fit_arx, prbs, second_order_zoh
from pam_control.core.units import DEG_PER_RAD, P0_PA, PA_PER_KPA
from pam_control.rig.physics import (
    TARGET_C1,
    TARGET_C2,
    TARGET_C3,
    RigModel,
    counts_to_degrees,
    linearise,
)
from pam_control.rig.presets import load_preset

DT = 0.005
# Table 1: value and half-width of the interval, degrees and kPa.
TABLE1 = {"a1": (-1.9345, 9.2e-3), "a2": (0.9765, 12.8e-3), "b1": (0.0126, 1.3e-3),
          "b2": (0.0124, 4.9e-3)}


def identify(noise_counts: float, amplitude_kpa: float, *, ideal_sensor: bool = False,
             n: int = 4000, seed: int = 3) -> tuple[np.ndarray, np.ndarray]:
    """Drive the `paper` rig with a PRBS dP (ZOH at 5 ms) and sample the angle every 5 ms.

    Returns (y [deg], u [kPa]); y[k] is sampled at k*DT before u[k] is set.
    """
    params = load_preset("paper", {"adc_noise_counts": noise_counts})
    model = RigModel(params, seed=seed)
    u = prbs(n, amplitude=amplitude_kpa, order=10, seed=seed)
    y = np.empty(n)
    for k in range(n):
        model.advance_to(k * DT)
        y[k] = model.theta * DEG_PER_RAD if ideal_sensor else counts_to_degrees(
            model.sample_adc(), params)
        model.set_valve_setpoints(P0_PA + u[k] * PA_PER_KPA, P0_PA - u[k] * PA_PER_KPA)
    return y, u


def assert_inside_table1(fit) -> None:
    got = {"a1": fit.a[0], "a2": fit.a[1], "b1": fit.b[0], "b2": fit.b[1]}
    for key, (value, half_width) in TABLE1.items():
        assert abs(got[key] - value) <= half_width, f"{key} = {got[key]:.5f} outside Table 1"


def test_zoh_of_the_target_coefficients_is_table1() -> None:
    a1, a2, b1, b2 = second_order_zoh(TARGET_C1, TARGET_C2, TARGET_C3, DT)
    assert (a1, a2) == pytest.approx((-1.9345, 0.9765), abs=1e-4)
    assert (b1, b2) == pytest.approx((0.01255, 0.01245), abs=1e-5)
    assert arx_to_continuous(a1, a2, b1, b2, DT) == pytest.approx(
        (TARGET_C1, TARGET_C2, TARGET_C3), rel=1e-9)


def test_ls_fit_with_an_ideal_sensor_is_the_exact_zoh_model() -> None:
    y, u = identify(0.0, 3.0, ideal_sensor=True)
    fit = fit_arx(y, u, 2, 2)
    lin = linearise(load_preset("paper"))
    exact = second_order_zoh(lin.c1, lin.c2, lin.c3, DT)
    assert (*fit.a, *fit.b) == pytest.approx(exact, abs=1e-5)  # RK4 + bilinear damping
    assert fit.residual_std < 1e-4
    assert_inside_table1(fit)


def test_ls_fit_through_the_noisy_adc_recovers_table1() -> None:
    y, u = identify(0.76, 10.0)  # 0.05 deg of noise, 12-bit quantisation
    assert_inside_table1(fit_arx(y, u, 2, 2))


def test_iv_fit_recovers_table1_from_a_few_kpa_where_ls_is_biased() -> None:
    y, u = identify(0.76, 3.0)
    iv = fit_arx(y, u, 2, 2, method="iv")
    assert_inside_table1(iv)
    assert iv.a == pytest.approx((-1.9345, 0.9765), abs=2e-3)
    ls = fit_arx(y, u, 2, 2)
    assert abs(ls.a[0] - iv.a[0]) > 0.03  # noisy regressors bias plain LS


def test_fit_arx_orders_delay_and_errors() -> None:
    rng = np.random.default_rng(0)
    u = rng.standard_normal(500)
    y = np.zeros(500)
    for k in range(3, 500):
        y[k] = 0.5 * y[k - 1] + 2.0 * u[k - 3]  # nk = 3, na = 1, nb = 1
    fit = fit_arx(y, u, na=1, nb=1, nk=3)
    assert fit.a == pytest.approx((-0.5,), abs=1e-12)
    assert fit.b == pytest.approx((2.0,), abs=1e-12)
    assert fit.dc_gain == pytest.approx(4.0)
    with pytest.raises(ValueError, match="equal length"):
        fit_arx(y, u[:-1])
    with pytest.raises(ValueError, match="finite"):
        fit_arx(np.full(10, np.nan), np.zeros(10))
    with pytest.raises(ValueError, match="rank deficient"):
        fit_arx(np.zeros(100), np.zeros(100))
    with pytest.raises(ValueError, match="method"):
        fit_arx(y, u, method="ml")


@pytest.mark.parametrize("order", [3, 7, 10, 11])
def test_prbs_is_maximum_length_and_balanced(order: int) -> None:
    period = (1 << order) - 1
    s = prbs(2 * period, amplitude=2.5, order=order, seed=5)
    assert set(np.unique(s)) == {-2.5, 2.5}
    assert np.array_equal(s[:period], s[period:])
    assert np.sum(s[:period] > 0) == (period + 1) // 2  # one more +1 than -1 in an m-sequence
    centred = s[:period] / 2.5
    autocorr = [float(np.dot(centred, np.roll(centred, lag))) for lag in range(1, min(20, period))]
    assert all(v == -1.0 for v in autocorr)


def test_prbs_hold_and_seed() -> None:
    s = prbs(40, order=5, hold=4, seed=1)
    assert s.size == 40
    assert all(np.all(s[i:i + 4] == s[i]) for i in range(0, 40, 4))
    assert not np.array_equal(prbs(40, order=9, seed=1), prbs(40, order=9, seed=2))
    with pytest.raises(ValueError, match="order"):
        prbs(10, order=1)
