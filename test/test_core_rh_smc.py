"""Receding-horizon SMC/AFSMC (core/rh_smc.py) and the robustness check (core/robustness.py)."""

from __future__ import annotations

import copy
import inspect
import math

import numpy as np
import pytest

from pam_control.core.arx import TABLE1_A, TABLE1_B, ArxPlant
from pam_control.core.controllers import NonFiniteMeasurementError, make_afsmc, make_smc
from pam_control.core.rh_smc import (
    PARAMETERS,
    ROBUST_SETTINGS,
    RecedingHorizonSMC,
    make_rh_afsmc,
    make_rh_smc,
)
from pam_control.core.robustness import closed_loop_radius, robustness_check

T = 0.005
LIMIT = {"horizon": 1, "moves": 1, "move_penalty": 0.0, "meas_noise": 0.0, "dead_time": 0.0,
         "lag_tau": 0.0, "d_bound": math.inf, "k_sw": 0.5, "phi": 0.04, "leak": 0.0,
         "gain_memory": 0.0}


def mixed(k: int) -> float:
    return 20.0 * math.sin(2 * math.pi * 0.5 * k * T) + 12.8 * math.sin(math.pi * 0.5 * k * T)


class DelayedArxPlant:
    """Table 1 ARX behind an integer dead time (samples) and the Tustin lag of the law's model."""

    def __init__(self, d: int, lag: float = 0.0) -> None:
        self.d = d
        self.lam = (2 * lag - T) / (2 * lag + T) if lag > 0 else 0.0
        self.g = T / (2 * lag + T) if lag > 0 else 1.0
        self.lag = lag > 0
        self.y = [0.0, 0.0]
        self.v = [0.0, 0.0]
        self.u = [0.0] * (d + 2)

    def step(self, u: float, p: float = 0.0) -> float:
        self.u = [u, *self.u[:-1]]
        if self.lag:
            v = self.lam * self.v[0] + self.g * (self.u[self.d] + self.u[self.d + 1])
        else:
            v = self.u[self.d]
        self.v = [v, *self.v[:-1]]
        a, b = TABLE1_A, TABLE1_B
        yn = -a[0] * self.y[0] - a[1] * self.y[1] + b[0] * self.v[0] + b[1] * self.v[1] + p
        self.y = [yn, *self.y[:-1]]
        return yn


@pytest.mark.parametrize("weights", ["current", "previous"])
@pytest.mark.parametrize("adaptive", [True, False])
def test_limiting_case_is_the_papers_law(weights: str, adaptive: bool) -> None:
    """One move, horizon 1, no filter/penalty/timing: Eq. 16 to 1e-9 in a closed loop."""
    if adaptive:
        ref_ctrl = make_afsmc(update_weights=weights)
        mine = make_rh_afsmc(update_weights=weights, **LIMIT)
    else:
        ref_ctrl = make_smc()
        mine = make_rh_smc(update_weights=weights, **LIMIT)
    p1, p2 = ArxPlant(), ArxPlant()
    rng = np.random.default_rng(3)
    worst = 0.0
    saturated = 0
    for k in range(400):
        # a jump at k = 200 drives the command into its limit (freeze path exercised)
        r0 = mixed(k) + (40.0 if k >= 200 else 0.0)
        r1 = mixed(k + 1) + (40.0 if k + 1 >= 200 else 0.0)
        noise = 0.05 * rng.standard_normal()
        u1 = ref_ctrl.step(p1.y + noise, r0, r1)
        u2 = mine.step(p2.y + noise, r0, r1)
        worst = max(worst, abs(u1 - u2), abs(ref_ctrl.s - mine.s), abs(ref_ctrl.p_hat - mine.p_hat))
        saturated += ref_ctrl.saturated
        p1.step(u1, 0.2)
        p2.step(u2, 0.2)
    assert saturated > 0
    assert worst < 1e-9
    np.testing.assert_allclose(mine.D, ref_ctrl.D, atol=1e-9)


def test_limit_gain_is_inverse_b1() -> None:
    assert make_rh_smc(**LIMIT).gain == pytest.approx([1.0 / TABLE1_B[0]])


@pytest.mark.parametrize("d", [1, 4])
def test_reaching_law_after_the_dead_time_on_the_exact_model(d: int) -> None:
    """H = M = 1, rho = 0, no filter, exact delayed plant, ramp: s_{j+1} = s_j/(1+K_sw)."""
    kw = {**LIMIT, "dead_time": d * T, "k_sw": 0.5}
    ctrl = make_rh_smc(**kw)
    plant = DelayedArxPlant(d)
    s = []
    for k in range(120):
        s.append(ctrl.step(plant.y[0], 0.02 * k + 1.0, 0.02 * (k + 1) + 1.0) and ctrl.s)
        plant.step(ctrl.u)
    s = np.array(s)
    j = np.arange(2 * d + 5, 100)
    np.testing.assert_allclose(s[j + 1], s[j] / 1.5, atol=1e-9, rtol=1e-9)
    assert abs(s[10]) > 1e-6  # the test is not trivially satisfied by s = 0


def test_command_is_smooth_where_the_papers_law_chatters() -> None:
    """With 0.05 deg of noise the paper's law moves ~40 kPa/tick; this law far less."""
    rng = np.random.default_rng(0)
    noise = 0.05 * rng.standard_normal(2000)
    out = {}
    for name, ctrl in (("paper", make_smc()), ("rh", make_rh_smc())):
        plant = ArxPlant()
        us = []
        for k in range(2000):
            us.append(ctrl.step(plant.y + noise[k], mixed(k), mixed(k + 1)))
            plant.step(us[-1], 0.0)
        out[name] = float(np.mean(np.abs(np.diff(us[400:]))))
    assert out["paper"] > 10.0
    assert out["rh"] < out["paper"] / 10.0


def test_stable_and_tracking_behind_dead_time_and_lag() -> None:
    """Exact delayed/lagged model (d = 8, 80 ms): tracks within 1 deg, no saturation."""
    ctrl = make_rh_afsmc(dead_time=0.040, lag_tau=0.080)
    plant = DelayedArxPlant(8, 0.080)
    err = []
    for k in range(3000):
        ctrl.step(plant.y[0], mixed(k), mixed(k + 1))
        assert not ctrl.saturated
        plant.step(ctrl.u, 0.0)
        err.append(mixed(k + 1) - plant.y[0])
    assert float(np.sqrt(np.mean(np.square(err[1000:])))) < 1.0


def test_d_is_held_in_its_box() -> None:
    bound = 0.3
    ctrl = make_rh_afsmc(d_bound=bound, phi=5.0, leak=0.0)
    free = make_rh_afsmc(d_bound=math.inf, phi=5.0, leak=0.0)
    for c in (ctrl, free):
        plant = ArxPlant()
        worst = 0.0
        for _ in range(600):
            c.step(plant.y, 10.0, 10.0)
            worst = max(worst, float(np.max(np.abs(c.D))))
            plant.step(c.u, -1.0)
        c.worst = worst  # type: ignore[attr-defined]
    assert ctrl.worst <= bound + 1e-12  # type: ignore[attr-defined]
    assert free.worst > bound  # type: ignore[attr-defined]


def test_d_frozen_while_saturated_and_pushing_out() -> None:
    ctrl = make_rh_afsmc(u_min=-5.0, u_max=5.0, phi=1.0)
    plant = ArxPlant()
    frozen = 0
    for _ in range(300):
        d_before = ctrl.D
        was_sat_high = ctrl.saturated and ctrl.u_unsaturated > ctrl.u
        ctrl.step(plant.y, 30.0, 30.0)
        if was_sat_high and ctrl.s > 0.0:
            np.testing.assert_array_equal(ctrl.D, d_before)
            frozen += 1
        plant.step(ctrl.u, 0.0)
    assert frozen > 50


def test_handover_is_bumpless() -> None:
    paper = make_afsmc(update_weights="previous")
    plant = DelayedArxPlant(0)
    ys: list[float] = []
    us: list[float] = []
    e_prev = 0.0
    for k in range(300):
        y = plant.y[0]
        u = paper.step(y, mixed(k), mixed(k + 1))
        ys.insert(0, y)
        us.insert(0, u)
        e_prev = mixed(k) - y
        plant.step(u, 0.0)
    slew_before = float(np.max(np.abs(np.diff(us[:30]))))
    new = make_rh_afsmc()
    new.handover(ys[:20], e_prev, us[:20])
    u_last = us[0]
    first = new.step(plant.y[0], mixed(300), mixed(301))
    assert first == pytest.approx(u_last, abs=1e-9)
    prev = first
    slew_after = 0.0
    for k in range(301, 400):
        plant.step(prev, 0.0)
        u = new.step(plant.y[0], mixed(k), mixed(k + 1))
        slew_after = max(slew_after, abs(u - prev))
        prev = u
    assert slew_after < 2.0 * slew_before
    assert abs(mixed(400) - plant.y[0]) < 1.0


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_non_finite_input_rejected_state_untouched(bad: float) -> None:
    ctrl = make_rh_afsmc(dead_time=0.02, lag_tau=0.04)
    plant = ArxPlant()
    for k in range(50):
        ctrl.step(plant.y, mixed(k), mixed(k + 1))
        plant.step(ctrl.u, 0.0)
    twin = copy.deepcopy(ctrl)
    for args in ((bad, 1.0, 1.0), (0.0, bad, 1.0), (0.0, 1.0, bad)):
        with pytest.raises(NonFiniteMeasurementError):
            ctrl.step(*args)
    assert ctrl.step(plant.y, mixed(50), mixed(51)) == twin.step(plant.y, mixed(50), mixed(51))
    np.testing.assert_array_equal(ctrl.D, twin.D)


def test_reset_and_resync() -> None:
    ctrl = make_rh_afsmc()
    fresh = make_rh_afsmc()
    plant = ArxPlant()
    for k in range(100):
        ctrl.step(plant.y, mixed(k), mixed(k + 1))
        plant.step(ctrl.u, 0.1)
    ctrl.reset()
    assert ctrl.step(0.3, 1.0, 1.1) == fresh.step(0.3, 1.0, 1.1)
    ctrl.resync(0.25, 0.7)  # accepted after a step; no-op before
    make_rh_smc().resync(0.0, 0.0)
    with pytest.raises(ValueError, match="y_prev"):
        ctrl.resync(math.nan, 0.0)


@pytest.mark.parametrize(
    ("kw", "name"),
    [({"horizon": 0}, "horizon"), ({"horizon": 2.5}, "horizon"), ({"moves": 3, "horizon": 2},
     "moves"), ({"move_penalty": -1.0}, "move_penalty"), ({"alpha": 1.0}, "alpha"),
     ({"dead_time": -0.01}, "dead_time"), ({"lag_tau": math.nan}, "lag_tau"),
     ({"k_sw": 0.0}, "k_sw"), ({"d_bound": 0.0}, "d_bound"), ({"meas_noise": -1.0}, "meas_noise"),
     ({"process_noise": 0.0}, "process_noise"), ({"phi": 0.0}, "phi"), ({"dt": 0.0}, "dt"),
     ({"u_min": 5.0, "u_max": 1.0}, "u_min"), ({"update_weights": "x"}, "update_weights"),
     ({"disturbance": "x"}, "disturbance"), ({"b": [0.0, 0.01]}, "b1"),
     ({"leak": -1.0}, "leak"), ({"leak": 500.0}, "leak")],
)
def test_invalid_parameters_named(kw: dict, name: str) -> None:
    with pytest.raises(ValueError, match=name):
        RecedingHorizonSMC(**kw)


def test_factories() -> None:
    assert make_rh_afsmc().adaptive and not make_rh_smc(phi=3.0).adaptive
    with pytest.raises(ValueError, match="adaptive"):
        make_rh_afsmc(adaptive=False)
    with pytest.raises(ValueError, match="adaptive"):
        make_rh_smc(adaptive=True)


def test_parameter_table_matches_the_constructor() -> None:
    sig = inspect.signature(RecedingHorizonSMC.__init__).parameters
    for p in PARAMETERS:
        assert p.name in sig, p.name
        assert sig[p.name].default == p.default, p.name
        assert p.description and p.unit
        if isinstance(p.default, float) and math.isfinite(p.low):
            p.check(p.default)  # every default inside its own range


def test_papers_law_on_a_10ms_lag_is_flagged_unstable_and_this_law_stable() -> None:
    assert closed_loop_radius(make_smc, TABLE1_A, TABLE1_B, T, 1.0, 0.0, 0) < 1.0
    assert closed_loop_radius(make_smc, TABLE1_A, TABLE1_B, T, 1.0, 0.010, 0) > 1.0
    paper = robustness_check(make_smc, TABLE1_A, TABLE1_B, 0.0, 0.010)
    assert paper.verdict == "unsafe"
    mine = robustness_check(lambda: make_rh_smc(lag_tau=0.010, **ROBUST_SETTINGS), TABLE1_A,
                            TABLE1_B, 0.0, 0.010)
    assert mine.verdict == "safe"
    assert mine.max_radius < 1.0 and mine.gain_margin > 1.5
    default = robustness_check(lambda: make_rh_smc(lag_tau=0.010), TABLE1_A, TABLE1_B, 0.0,
                               0.010)
    assert default.nominal_radius < 1.0 and default.gain_margin > 1.5
    assert len(mine.grid) == 3 * 3 * 3 * 2 - 3 * 3 * 2  # dead time -1 sample dropped at d = 0


def test_robustness_flags_a_too_aggressive_setting() -> None:
    """The same law told there is no lag, on a rig with 80 ms of lag and 40 ms dead time."""
    res = robustness_check(lambda: make_rh_smc(meas_noise=0.0), TABLE1_A, TABLE1_B, 0.040,
                           0.080)
    assert res.verdict == "unsafe"
    assert res.max_radius > 1.0


def test_robustness_report_for_the_identify_tool() -> None:
    """The identify tool's section: both settings of the RH law and the paper's SMC."""
    from pam_control.core.robustness import robustness_report

    text = robustness_report([-1.9345, 0.9765], [0.0126, 0.0124], 0.0005, 0.0)
    assert "rh_smc / rh_afsmc, defaults | safe" in text
    assert "paper's SMC (Eq. 16), for comparison | unsafe" in text
    slow = robustness_report([-1.9345, 0.9765], [0.0126, 0.0124], 0.040, 0.080)
    assert "| law | verdict |" in slow


def test_a_preview_of_a_linear_reference_is_the_extrapolation() -> None:
    """On a ramp the preview and the linear extrapolation are the same references: same u."""
    ramp = [1.0 + 0.02 * j for j in range(40)]
    a = make_rh_afsmc(dead_time=0.030, lag_tau=0.030)
    b = make_rh_afsmc(dead_time=0.030, lag_tau=0.030)
    assert a.preview_steps == 6 + 8
    plant = DelayedArxPlant(6, 0.030)
    for k in range(25):
        a.set_preview(ramp[k:k + a.preview_steps + 1])
        ua = a.step(plant.y[0], ramp[k], ramp[k + 1])
        ub = b.step(plant.y[0], ramp[k], ramp[k + 1])
        assert ua == pytest.approx(ub, abs=1e-9)
        plant.step(ua)
    short = ramp[: a.preview_steps]  # one too few, or not finite: ignored (extrapolation)
    for bad in (short, [*ramp[:5], math.nan, *ramp[6:]]):
        a.set_preview(bad)
        b.set_preview(None)
        assert a.step(plant.y[0], ramp[0], ramp[1]) == pytest.approx(
            b.step(plant.y[0], ramp[0], ramp[1]), abs=1e-9)


def test_the_preview_tracks_a_fast_sine_behind_dead_time_and_lag_better() -> None:
    """1 Hz sine behind 30 ms + 30 ms: the preview at least halves the RMSE (0.71 -> 0.02 deg).

    The linear extrapolation over d + H = 14 samples misses the sine's curvature (1.9 deg at
    the end of the span); the preview does not.
    """

    def ref(k: int) -> float:
        return 20.0 * math.sin(2 * math.pi * 1.0 * k * T)

    rmse = {}
    for use in (False, True):
        ctrl = make_rh_afsmc(dead_time=0.030, lag_tau=0.030)
        plant = DelayedArxPlant(6, 0.030)
        err = []
        for k in range(2000):
            if use:
                ctrl.set_preview([ref(k + j) for j in range(ctrl.preview_steps + 1)])
            ctrl.step(plant.y[0], ref(k), ref(k + 1))
            plant.step(ctrl.u, 0.0)
            err.append(ref(k + 1) - plant.y[0])
        rmse[use] = float(np.sqrt(np.mean(np.square(err[600:]))))
    assert rmse[True] < 0.5 * rmse[False], rmse
