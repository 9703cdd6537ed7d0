"""Tuned variant (delay-compensated SMC/AFSMC, Smith predictor): closed-form and offline checks."""

from __future__ import annotations

import math
from collections import deque

import numpy as np
import pytest

from pam_control.core.arx import ArxPlant
from pam_control.core.controllers import NonFiniteMeasurementError, make_afsmc, make_smc
from pam_control.core.delay_comp import (
    DelayCompensatedSMC,
    estimate_dead_time_and_lag,
    make_afsmc_dc,
    make_smc_dc,
    reaching_gain_for_lag,
)

T = 0.005


def mixed(k: int, f: float = 0.5) -> float:
    return 20.0 * math.sin(2 * math.pi * f * k * T) + 12.8 * math.sin(math.pi * f * k * T)


class DelayedLagArxPlant:
    """Exact plant of the predictor's model: y = G(q) L(q) u, L = q^-d Tustin lag (zero init)."""

    def __init__(self, d: int, tau: float) -> None:
        self._plant = ArxPlant(y_past=[0.0, 0.0])
        self._line: deque[float] = deque([0.0] * (d + 2), maxlen=d + 2)  # u_k ... u_{k-d-1}
        self._lam = (2 * tau - T) / (2 * tau + T)
        self._g = T / (2 * tau + T)
        self._v = 0.0

    @property
    def y(self) -> float:
        return self._plant.y

    def step(self, u: float, p: float = 0.0) -> None:
        self._line.appendleft(u)
        self._v = self._lam * self._v + self._g * (self._line[-2] + self._line[-1])
        self._plant.step(self._v, p)


def test_reaching_gain_from_lag() -> None:
    k = reaching_gain_for_lag(0.030, T)
    assert 1.0 / (1.0 + k) == pytest.approx(math.exp(-T / 0.030), rel=1e-12)
    assert k == pytest.approx(0.1814, abs=1e-4)
    assert DelayCompensatedSMC().k_sw == pytest.approx(k)
    with pytest.raises(ValueError):
        reaching_gain_for_lag(0.0)


@pytest.mark.parametrize("adaptive", [False, True])
def test_zero_delay_reduces_to_the_plain_law(adaptive: bool) -> None:
    dc = DelayCompensatedSMC(
        adaptive=adaptive, dead_time=0.0, lag_tau=0.0, preview=False, k_sw=0.5,
        update_weights="current",
    )
    plain = make_afsmc() if adaptive else make_smc()
    plant_a, plant_b = ArxPlant(y_past=[3.0, 3.0]), ArxPlant(y_past=[3.0, 3.0])
    for k in range(600):
        p = 0.05 * math.sin(0.01 * k)
        ua = dc.step(plant_a.y, mixed(k), mixed(k + 1))
        ub = plain.step(plant_b.y, mixed(k), mixed(k + 1))
        assert ua == ub
        assert (dc.e, dc.s, dc.p_hat) == (plain.e, plain.s, plain.p_hat)
        plant_a.step(ua, p)
        plant_b.step(ub, p)


def test_exact_delayed_plant_predicted_sliding_variable_decays_as_designed() -> None:
    d, tau = 6, 0.030
    ctrl = make_smc_dc(dead_time=d * T, lag_tau=tau, preview=False)
    c = 1.0 / (1.0 + ctrl.k_sw)
    plant = DelayedLagArxPlant(d, tau)
    s = []
    for _ in range(200):
        ctrl.step(plant.y, 5.0, 5.0)  # set-point step from rest
        s.append(ctrl.s)
        plant.step(ctrl.u)
        assert not ctrl.saturated
    s = np.array(s)
    # Eq. 33 on the predicted output: s_{k+1} = s_k / (1 + K_sw), exactly.
    np.testing.assert_allclose(s[2:], s[1:-1] * c, rtol=1e-9, atol=1e-12)
    # And the measured output reaches the set point (after the delay).
    assert abs(plant.y - 5.0) < 1e-3


def test_predictor_sees_the_delay_free_output_on_the_exact_plant() -> None:
    d, tau = 6, 0.030
    ctrl = make_afsmc_dc(dead_time=d * T, lag_tau=tau)
    free = ArxPlant(y_past=[0.0, 0.0])  # Table 1 driven by the same u, no regulator
    plant = DelayedLagArxPlant(d, tau)
    for k in range(400):
        u = ctrl.step(plant.y, mixed(k), mixed(k + 1))
        assert ctrl.y_bar == pytest.approx(free.y, abs=1e-9)
        plant.step(u)
        free.step(u)
    assert ctrl.horizon == pytest.approx(d + tau / T)


def test_interface_and_input_checks() -> None:
    ctrl = make_afsmc_dc()
    assert (ctrl.u_min, ctrl.u_max) == (-200.0, 200.0)
    assert ctrl.dead_time_samples == 6 and ctrl.adaptive
    ctrl.step(0.0, 1.0, 1.0)
    before = (ctrl.u, ctrl.s, ctrl.e)
    with pytest.raises(NonFiniteMeasurementError):
        ctrl.step(float("nan"), 0.0, 0.0)
    assert (ctrl.u, ctrl.s, ctrl.e) == before
    assert ctrl.e == 1.0  # the measured error, not the predicted one
    ctrl.reset()
    assert (ctrl.u, ctrl.e, ctrl.y_bar) == (0.0, 0.0, 0.0)
    with pytest.raises(ValueError):
        make_smc_dc(adaptive=True)
    with pytest.raises(ValueError):
        DelayCompensatedSMC(dead_time=-1.0)


def test_identification_recovers_delay_of_an_exact_delayed_plant() -> None:
    from pam_control.core.sysid import prbs

    d, tau = 6, 0.030
    plant = DelayedLagArxPlant(d, tau)
    u = prbs(3000, amplitude=20.0, order=9, hold=3, seed=2)
    y = []
    for uk in u:
        y.append(plant.y)
        plant.step(float(uk))
    est = estimate_dead_time_and_lag(y, u, T, nk_range=range(4, 10))
    assert est.nk == d + 1 and est.dead_time == pytest.approx(d * T)
    # The Tustin lag pole is (2 tau - T) / (2 tau + T).
    assert est.lag_pole == pytest.approx((2 * tau - T) / (2 * tau + T), abs=1e-3)


def test_offline_realistic_mixed_sine_tracks_without_diverging() -> None:
    from pam_control.core import metrics
    from pam_control.core.trajectories import make_trajectory
    from pam_control.rig.physics import RigModel
    from pam_control.rig.presets import load_preset
    from pam_control.sim.closed_loop import simulate

    traj = make_trajectory("mixed_sine", frequency=0.5)
    out = {}
    for name, factory in (("afsmc_dc", make_afsmc_dc), ("smc_dc", make_smc_dc)):
        rig = RigModel(load_preset("realistic"), seed=0)
        r = simulate(factory(), rig, traj, 10.0, dt=T, latency=0.0005)
        assert not r.diverged, (name, r.divergence_reason)
        out[name] = metrics.rmse(r.e, metrics.settled_mask(r.t, 5.0))
    print(f"realistic mixed-0.5, 10 s: RMSE after 5 s {out} deg")
    # The faithful laws diverge within 0.2 s here; the tuned variant tracks to a few degrees
    # (45 s CLI runs: ~0.9-1.0 deg, msg_docs/control_law.md).
    assert all(v < 3.0 for v in out.values()), out
