"""AFSMC / SMC (causal Eq. 16), PID baseline and JointController: closed-form checks."""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
import pytest

from pam_control.core.arx import ArxPlant
from pam_control.core.controllers import (
    JointController,
    NonFiniteMeasurementError,
    PidController,
    SlidingModeController,
    make_afsmc,
    make_smc,
)
from pam_control.core.registry import build_joint_controller

T = 0.005
K_SW, ALPHA, PHI = 0.5, 0.1, 0.04
C = 1.0 / (1.0 + K_SW)


def sine(k: int) -> float:
    return 20.0 * math.sin(2 * math.pi * 0.5 * k * T)


def mixed_sine(k: int) -> float:
    f = 0.5
    return 20.0 * math.sin(2 * math.pi * f * k * T) + 12.8 * math.sin(math.pi * f * k * T)


def zero(k: int) -> float:
    return 0.0


def run(
    ctrl,
    ref: Callable[[int], float],
    n: int,
    p: float = 0.0,
    y0: float = 0.0,
) -> dict[str, np.ndarray]:
    """Close the loop on the exact Table 1 plant (Eq. 9), started at rest at y0 with u = 0."""
    plant = ArxPlant(y_past=[y0, y0])
    out: dict[str, list] = {k: [] for k in ("y", "e", "s", "p_hat", "u", "D", "sat")}
    for k in range(n):
        y = plant.y
        u = ctrl.step(y, ref(k), ref(k + 1))
        out["y"].append(y)
        out["u"].append(u)
        out["e"].append(ctrl.e)
        out["s"].append(ctrl.s)
        out["p_hat"].append(ctrl.p_hat)
        out["sat"].append(ctrl.saturated)
        if isinstance(ctrl, SlidingModeController):
            out["D"].append(ctrl.D)
        plant.step(u, p)
    return {k: np.array(v) for k, v in out.items()}


def lyapunov(res: dict[str, np.ndarray], p: float, phi: float = PHI) -> np.ndarray:
    """Eq. 29 with the ideal vector D* = p*1 (so that p = D*^T W(s) for every s)."""
    d_tilde = p - res["D"]
    return 0.5 * res["s"] ** 2 + (d_tilde**2).sum(axis=1) / (2.0 * phi)


# --------------------------------------------------------------- reaching law, no disturbance
@pytest.mark.parametrize("ref", [sine, mixed_sine], ids=["sine", "mixed_sine"])
@pytest.mark.parametrize("y0", [0.0, -1.5])
def test_smc_reaching_law_exact(ref, y0: float) -> None:
    res = run(make_smc(), ref, 2000, y0=y0)
    assert not res["sat"].any()
    s = res["s"]
    assert s[0] == pytest.approx(ref(0) - y0)  # s_0 = e_0 (e_{-1} = 0)
    np.testing.assert_allclose(s[1:], s[:-1] * C, rtol=0, atol=1e-12)


@pytest.mark.parametrize("ref", [sine, mixed_sine], ids=["sine", "mixed_sine"])
def test_afsmc_reaching_law_exact(ref) -> None:
    # Zero initial error: s stays on the surface, no adaptation, s_{k+1} = s_k/(1+K_sw).
    res = run(make_afsmc(), ref, 2000)
    assert not res["sat"].any()
    np.testing.assert_allclose(res["s"][1:], res["s"][:-1] * C, rtol=0, atol=1e-12)
    assert np.abs(res["p_hat"]).max() < 1e-12


@pytest.mark.parametrize("ref", [sine, mixed_sine], ids=["sine", "mixed_sine"])
def test_afsmc_causal_eq33_with_initial_error(ref) -> None:
    # With s_0 != 0 the AFSMC adapts although p = 0, so the exact recursion is the causal
    # Eq. 33, s_{k+1} = s_k/(1+K_sw) - (p - p_hat_k), not the pure reaching law.
    res = run(make_afsmc(), ref, 2000, y0=-1.5)
    assert not res["sat"].any()
    s, p_hat = res["s"], res["p_hat"]
    np.testing.assert_allclose(s[1:], s[:-1] * C + p_hat[:-1], rtol=0, atol=1e-12)
    assert np.abs(s[1:] - s[:-1] * C).max() > 1e-3  # documented: the estimate moves s
    assert abs(s[-1]) < 1e-12


# --------------------------------------------------------------- constant disturbance
@pytest.mark.parametrize("p", [0.05, -0.3, 1.0])
def test_smc_steady_error_closed_form(p: float) -> None:
    # s_{k+1} = s_k/(1+K) - p  ->  s_inf = -p (1+K)/K,  e_inf = s_inf / (1+alpha)
    res = run(make_smc(), mixed_sine, 3000, p=p)
    assert not res["sat"].any()
    s_inf = -p * (1.0 + K_SW) / K_SW
    e_inf = s_inf / (1.0 + ALPHA)
    np.testing.assert_allclose(res["s"][1:], res["s"][:-1] * C - p, atol=1e-11)
    assert res["s"][-1] == pytest.approx(s_inf, abs=1e-9)
    assert res["e"][-1] == pytest.approx(e_inf, abs=1e-9)


@pytest.mark.parametrize("update_weights", ["current", "previous"])
@pytest.mark.parametrize("p", [0.05, -0.5, 1.0])
@pytest.mark.parametrize("ref", [zero, mixed_sine], ids=["zero", "mixed_sine"])
def test_afsmc_estimates_disturbance(p: float, ref, update_weights: str) -> None:
    res = run(make_afsmc(update_weights=update_weights), ref, 3000, p=p)
    assert not res["sat"].any()
    assert res["p_hat"][-1] == pytest.approx(p, abs=1e-9)
    assert abs(res["e"][-1]) < 1e-9
    np.testing.assert_allclose(
        res["s"][1:], res["s"][:-1] * C - (p - res["p_hat"][:-1]), atol=1e-11
    )


# --------------------------------------------------------------- Lyapunov (Eqs. 29, 36)
@pytest.mark.parametrize("p", [0.05, 0.5, -1.0, 2.0])
@pytest.mark.parametrize("y0", [0.0, 2.0, -5.0])
def test_lyapunov_eq21_as_printed_non_increasing_from_zero_d(p: float, y0: float) -> None:
    # True in every case tested from D_0 = 0 with moderate p and s_0 (not a theorem, see below).
    res = run(make_afsmc(u_min=-1e9, u_max=1e9), mixed_sine, 1500, p=p, y0=y0)
    v = lyapunov(res, p)
    assert np.diff(v).max() <= 1e-9 * max(1.0, v[0])


def test_lyapunov_eq21_counterexample() -> None:
    # Counterexample to Eq. 36 for the causal law with Eq. 21 as printed: no disturbance,
    # zero initial error, D_0 = (0, 1, 0, -2, 0), no saturation. V_1 > V_0.
    d0 = (0.0, 1.0, 0.0, -2.0, 0.0)
    res = run(make_afsmc(d0=d0), zero, 200, p=0.0)
    assert not res["sat"].any() and np.abs(res["u"]).max() < 45.0
    v = lyapunov(res, 0.0)
    assert v[0] == pytest.approx(62.5, abs=1e-12)  # s_0 = 0, |D_0|^2 / (2 phi)
    assert res["s"][1] == pytest.approx(-0.2663076, abs=1e-6)
    assert v[1] - v[0] == pytest.approx(0.0067265, abs=1e-6)  # increases
    assert np.diff(v)[1:].max() < 0.0  # then decreases
    # the same start with the lagged-weight update: V decreases (proof in control_law.md)
    res_l = run(make_afsmc(d0=d0, update_weights="previous"), zero, 200, p=0.0)
    assert np.diff(lyapunov(res_l, 0.0)).max() < 0.0


def test_lyapunov_eq21_counterexample_zero_d0_large_disturbance() -> None:
    # With D_0 = 0 and s_0 = 0 it needs a large disturbance (p = 3.5, unbounded u).
    res = run(make_afsmc(u_min=-1e9, u_max=1e9), zero, 100, p=3.5)
    dv = np.diff(lyapunov(res, 3.5))
    assert dv.max() > 1.0


def test_lyapunov_lagged_update_never_increases() -> None:
    # update_weights="previous": D_k = D_{k-1} - phi s_k W(s_{k-1}) gives
    # dV = -(1 - phi|W|^2) s_k^2 / 2 - s_{k-1}^2 / 2 + s_k s_{k-1}/(1+K) <= 0.
    rng = np.random.default_rng(3)
    for _ in range(60):
        p = rng.uniform(-1.5, 1.5)
        y0 = rng.uniform(-20.0, 20.0)
        d0 = rng.uniform(-2.0, 2.0, 5)
        ctrl = make_afsmc(d0=d0, update_weights="previous", u_min=-1e9, u_max=1e9)
        res = run(ctrl, mixed_sine, 300, p=p, y0=y0)
        v = lyapunov(res, p)
        assert np.diff(v).max() <= 1e-9 * max(1.0, v[0])


# --------------------------------------------------------------- Eq. 23, saturation
@pytest.mark.parametrize("update_weights", ["current", "previous"])
def test_no_adaptation_on_surface(update_weights: str) -> None:
    d0 = [0.3, -0.2, 0.1, 0.4, -0.5]
    ctrl = make_afsmc(d0=d0, update_weights=update_weights)
    for k in range(50):
        ctrl.step(mixed_sine(k), mixed_sine(k), mixed_sine(k + 1))  # e = 0 -> s = 0
        assert ctrl.s == 0.0
        np.testing.assert_array_equal(ctrl.D, d0)
        assert ctrl.p_hat == pytest.approx(float(np.dot(d0, ctrl.W)), abs=1e-15)


@pytest.mark.parametrize("update_weights", ["current", "previous"])
def test_adaptation_anti_windup(update_weights: str) -> None:
    # p = 4 needs u = -p/(b1+b2) = -160 kPa in steady state; the transient saturates.
    p = 4.0
    res = run(make_afsmc(update_weights=update_weights), zero, 6000, p=p)
    assert res["sat"].any()
    assert res["p_hat"][-1] == pytest.approx(p, abs=1e-9) and abs(res["e"][-1]) < 1e-9
    assert np.abs(res["p_hat"]).max() < 3.0 * p
    # without it, the estimate winds up while the command is clipped and never recovers
    wound = run(
        make_afsmc(update_weights=update_weights, freeze_on_saturation=False), zero, 6000, p=p
    )
    assert np.abs(wound["p_hat"]).max() > 100.0 * p
    assert wound["sat"][-1000:].mean() > 0.9


def test_saturation_and_history_uses_applied_u() -> None:
    ctrl = make_smc(u_min=-50.0, u_max=60.0)
    assert ctrl.step(0.0, 100.0, 100.0) == 60.0
    assert ctrl.saturated and ctrl.u_unsaturated > 60.0
    u1 = ctrl.step(0.5, 100.0, 100.0)
    e0, e1 = 100.0, 99.5
    s1 = e1 + ALPHA * e0
    expected = (100.0 - 1.9345 * 0.5 + 0.9765 * 0.0 - 0.0124 * 60.0 + ALPHA * e1 - s1 * C) / 0.0126
    assert ctrl.u_unsaturated == pytest.approx(expected, rel=1e-12)
    assert u1 == 60.0
    assert ctrl.step(0.0, -100.0, -100.0) == -50.0
    for c in (make_afsmc(), make_smc(), PidController(kp=5.0, ki=50.0)):
        for k in range(300):
            u = c.step(0.0, 1e4 * (-1) ** (k // 50), 1e4 * (-1) ** (k // 50))
            assert -200.0 <= u <= 200.0


# --------------------------------------------------------------- validation
@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        ({"alpha": 0.0}, "alpha"),
        ({"alpha": 1.0}, "alpha"),
        ({"alpha": -0.2}, "alpha"),
        ({"alpha": math.nan}, "alpha"),
        ({"k_sw": 0.0}, "k_sw"),
        ({"k_sw": -1.0}, "k_sw"),
        ({"k_sw": math.inf}, "k_sw"),
        ({"phi": 0.0}, "phi"),
        ({"phi": -0.04}, "phi"),
        ({"phi": math.nan}, "phi"),
        ({"b": (0.0, 0.0124)}, "b1"),
        ({"b": ()}, "b"),
        ({"a": (math.nan, 0.9)}, "a"),
        ({"a": ()}, "a"),
        ({"u_min": 10.0, "u_max": 10.0}, "u_min"),
        ({"u_min": 20.0, "u_max": 10.0}, "u_min"),
        ({"u_max": math.inf}, "u_max"),
        ({"d0": [0.0] * 4}, "d0"),
        ({"d0": [0.0, 0.0, math.nan, 0.0, 0.0]}, "d0"),
        ({"fuzzy": "eq37"}, "fuzzy"),
        ({"dt": 0.0}, "dt"),
        ({"bumpless_tau": -1.0}, "bumpless_tau"),
        ({"update_weights": "next"}, "update_weights"),
        ({"freeze_on_saturation": 1}, "freeze_on_saturation"),
        ({"adaptive": "yes"}, "adaptive"),
    ],
)
def test_invalid_smc_parameters(kwargs: dict, name: str) -> None:
    with pytest.raises(ValueError, match=name) as info:
        SlidingModeController(**kwargs)
    assert "allowed" in str(info.value) or "must" in str(info.value)


def test_range_is_named() -> None:
    with pytest.raises(ValueError, match=r"0 < alpha < 1"):
        make_afsmc(alpha=1.5)
    with pytest.raises(ValueError, match=r"\(0, inf\)"):
        make_afsmc(k_sw=0.0)


def test_smc_ignores_phi() -> None:
    assert math.isnan(make_smc(phi=-1.0).phi)
    with pytest.raises(ValueError, match="adaptive"):
        make_smc(adaptive=True)


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        ({"kp": -1.0}, "kp"),
        ({"kp": 1.0, "ki": math.nan}, "ki"),
        ({"kp": 1.0, "kd": -0.1}, "kd"),
        ({"kp": 1.0, "dt": 0.0}, "dt"),
        ({"kp": 1.0, "derivative_tau": -0.01}, "derivative_tau"),
        ({"kp": 1.0, "anti_windup": "clamp"}, "anti_windup"),
        ({"kp": 1.0, "tracking_time": 0.001}, "tracking_time"),
        ({"kp": 1.0, "u_min": 5.0, "u_max": 0.0}, "u_min"),
    ],
)
def test_invalid_pid_parameters(kwargs: dict, name: str) -> None:
    with pytest.raises(ValueError, match=name):
        PidController(**kwargs)


def test_invalid_joint_parameters() -> None:
    with pytest.raises(ValueError, match="mode"):
        build_joint_controller("lqr")
    with pytest.raises(ValueError, match="smc: alpha"):
        build_joint_controller(values={"smc.alpha": 2.0})
    with pytest.raises(ValueError, match="at least one"):
        JointController({}, "afsmc")
    jc = build_joint_controller()
    with pytest.raises(ValueError, match="mode"):
        jc.set_mode("AFSMC ")


# --------------------------------------------------------------- non-finite inputs
def _snapshot(c) -> tuple:
    extra = (tuple(c.D), c.bias) if isinstance(c, SlidingModeController) else (c.i_term,)
    return (c.e, c.s if not math.isnan(c.s) else "nan", c.p_hat, c.u, *extra)


@pytest.mark.parametrize(
    "factory",
    [make_afsmc, make_smc, lambda: PidController(kp=2.0, ki=20.0, kd=0.05), build_joint_controller],
    ids=["afsmc", "smc", "pid", "joint"],
)
@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
@pytest.mark.parametrize("where", [0, 1, 2])
def test_non_finite_inputs_raise_without_state_change(factory, bad: float, where: int) -> None:
    ctrl, twin = factory(), factory()
    for k in range(20):
        args = (0.9 * mixed_sine(k), mixed_sine(k), mixed_sine(k + 1))
        ctrl.step(*args)
        twin.step(*args)
    inner = ctrl.active if isinstance(ctrl, JointController) else ctrl
    before = _snapshot(inner)
    args = [1.0, 2.0, 3.0]
    args[where] = bad
    with pytest.raises(NonFiniteMeasurementError) as info:
        ctrl.step(*args)
    assert isinstance(info.value, ValueError)
    assert _snapshot(inner) == before
    for k in range(20, 40):
        args = (0.9 * mixed_sine(k), mixed_sine(k), mixed_sine(k + 1))
        assert ctrl.step(*args) == twin.step(*args)


def test_huge_finite_measurement_is_safe() -> None:
    ctrl = make_afsmc()
    assert ctrl.step(1e6, 0.0, 0.0) == -200.0
    np.testing.assert_array_equal(ctrl.W, [1.0, 0.0, 0.0, 0.0, 0.0])
    with pytest.raises(NonFiniteMeasurementError):
        make_afsmc().step(1.7e308, -1.7e308, 1.7e308)


# --------------------------------------------------------------- reset
@pytest.mark.parametrize(
    "factory",
    [make_afsmc, make_smc, lambda: PidController(kp=2.0, ki=20.0, kd=0.05), build_joint_controller],
    ids=["afsmc", "smc", "pid", "joint"],
)
def test_reset_restores_initial_state(factory) -> None:
    fresh = factory()
    ctrl = factory()
    for k in range(100):
        ctrl.step(0.5 * mixed_sine(k), mixed_sine(k), mixed_sine(k + 1))
    ctrl.reset()
    inner = ctrl.active if isinstance(ctrl, JointController) else ctrl
    fresh_inner = fresh.active if isinstance(fresh, JointController) else fresh
    assert _snapshot(inner) == _snapshot(fresh_inner)
    for k in range(100):
        args = (0.3 * mixed_sine(k) + 1.0, mixed_sine(k), mixed_sine(k + 1))
        assert ctrl.step(*args) == fresh.step(*args)


# --------------------------------------------------------------- PID
def test_pid_terms_and_derivative_on_measurement() -> None:
    pid = PidController(kp=2.0, ki=10.0, kd=0.1, dt=T)
    u = pid.step(1.0, 3.0, 3.0)  # first sample: no derivative kick
    assert pid.p_term == 4.0 and pid.d_term == 0.0
    assert pid.i_term == pytest.approx(10.0 * T * 2.0)
    assert u == pytest.approx(4.0 + 0.1)
    pid.step(1.0, 50.0, 50.0)  # reference step, constant y: still no derivative term
    assert pid.d_term == 0.0
    pid.step(1.1, 50.0, 50.0)
    assert pid.d_term == pytest.approx(-0.1 * 0.1 / T)


def test_pid_derivative_filter_is_first_order() -> None:
    tau = 0.02
    pid = PidController(kp=0.0, kd=1.0, dt=T, derivative_tau=tau, u_min=-1e9, u_max=1e9)
    pid.step(0.0, 0.0, 0.0)
    v = 0.0
    for k in range(1, 50):
        pid.step(k * 0.01, 0.0, 0.0)  # ramp at 2 deg/s
        v = (tau * v + 0.01) / (tau + T)
        assert pid.d_term == pytest.approx(-v, rel=1e-12)
    assert -pid.d_term == pytest.approx(2.0, rel=1e-3)


@pytest.mark.parametrize("anti_windup", ["conditional", "back_calculation"])
def test_pid_anti_windup(anti_windup: str) -> None:
    pid = PidController(kp=1.0, ki=50.0, u_min=-10.0, u_max=10.0, anti_windup=anti_windup)
    for _ in range(2000):
        assert pid.step(0.0, 100.0, 100.0) == 10.0
    assert pid.i_term < 10.0 + 1e-9  # without anti-windup it would be ~1000
    # error reverses: the output leaves saturation within a couple of samples
    outs = [pid.step(0.0, -1.0, -1.0) for _ in range(3)]
    assert outs[-1] < 10.0


def test_pid_closed_loop_default_gains_track_with_disturbance() -> None:
    jc = build_joint_controller("pid")
    res = run(jc.active, lambda k: 10.0, 3000, p=0.3)
    assert abs(res["e"][-1]) < 1e-9
    assert math.isnan(jc.state()["s"]) and jc.state()["p_hat"] == 0.0


# --------------------------------------------------------------- bumpless switching
SWITCHES = [
    ("afsmc", "smc"),
    ("smc", "afsmc"),
    ("afsmc", "pid"),
    ("pid", "afsmc"),
    ("smc", "pid"),
    ("pid", "smc"),
]


@pytest.mark.parametrize(("first", "second"), SWITCHES)
def test_bumpless_switch(first: str, second: str) -> None:
    p = 0.5  # p/b1 ~ 40 kPa: the jump a naive switch would make
    jc = build_joint_controller(first)
    plant = ArxPlant()
    us = []
    for k in range(1200):
        if k == 800:
            jc.set_mode(second)
            assert jc.mode == second and jc.active is jc.controllers[second]
        us.append(jc.step(plant.y, mixed_sine(k), mixed_sine(k + 1)))
        plant.step(us[-1], p)
    du = np.abs(np.diff(us))  # du[799] = u_800 - u_799: the first command after the switch
    assert du[700:799].max() < 0.7  # normal per-tick change on this reference
    assert du[799] < 4.0  # vs ~40 kPa for a naive switch (test_naive_switch_would_jump)
    if second == "afsmc":
        # The AFSMC's own adaptation transient on the surface offset it inherits (PID leaves
        # e ~ 5.9 deg here) makes u alternate (up to ~28 kPa from PID, ~4 kPa from SMC); it
        # decays, and it is not a switching artefact (control_law.md, bumpless switching).
        assert du[1000:].max() < 2.0
    else:
        assert du[800:].max() < 2.0


def test_naive_switch_would_jump() -> None:
    # Reference for the bound above: the SMC taking over from a converged AFSMC without the
    # hand-over bias jumps by p/b1.
    p = 0.5
    jc = build_joint_controller("afsmc")
    plant = ArxPlant()
    for k in range(800):
        plant.step(jc.step(plant.y, mixed_sine(k), mixed_sine(k + 1)), p)
    u_last = jc.active.u
    smc = jc.controllers["smc"]
    smc.handover([plant.y], 0.0, [u_last])
    smc._match_pending = False  # disable the bumpless match for this reference case
    u_naive = smc.step(plant.y, mixed_sine(800), mixed_sine(801))
    assert abs(u_naive - u_last) > 0.8 * p / 0.0126


def test_joint_state_and_noop_switch() -> None:
    jc = build_joint_controller()
    assert jc.mode == "afsmc"
    jc.set_mode("smc")  # before any step: plain reset, no hand-over
    jc.set_mode("smc")
    u = jc.step(0.0, 1.0, 1.0)
    st = jc.state()
    assert st == {"mode": "smc", "e": 1.0, "s": 1.0, "p_hat": 0.0, "u": u}


def test_resync_puts_the_history_on_the_grid_in_closed_form() -> None:
    """After resync(y', e') the SMC's next command is Eq. 16 with y_{k-1} = y', e_{k-1} = e'."""
    from pam_control.core.controllers import make_smc

    a1, a2, b1, b2, k_sw, alpha = -1.9345, 0.9765, 0.0126, 0.0124, 0.5, 0.1
    c = make_smc()
    for y, r0, r1 in ((0.0, 0.1, 0.2), (0.05, 0.2, 0.3), (0.12, 0.3, 0.4)):
        c.step(y, r0, r1)
    u_prev = c.u
    y_prev, e_prev = 0.2, 0.15  # the on-grid values the caller interpolated
    c.resync(y_prev, e_prev)
    y, r0, r1 = 0.3, 0.45, 0.55
    e = r0 - y
    s = e + alpha * e_prev
    expected = (r1 + a1 * y + a2 * y_prev - b2 * u_prev + alpha * e - s / (1 + k_sw)) / b1
    assert c.step(y, r0, r1) == pytest.approx(expected, rel=1e-12, abs=1e-12)


@pytest.mark.parametrize("mode", ["afsmc", "smc", "pid"])
def test_resync_with_the_on_grid_values_changes_nothing(mode: str) -> None:
    ref = [5.0 * math.sin(0.02 * k) for k in range(80)]
    plain, synced = build_joint_controller(mode), build_joint_controller(mode)
    y_hist: list[float] = []
    for k in range(60):
        y = 0.9 * ref[k]
        if k > 10:  # resync to exactly what the controller already holds
            synced.resync(y_hist[-1], ref[k - 1] - y_hist[-1])
        assert synced.step(y, ref[k], ref[k + 1]) == pytest.approx(
            plain.step(y, ref[k], ref[k + 1]), abs=1e-12)
        y_hist.append(y)
