"""Reference trajectories: hand-computed points, analytic derivatives, validation."""

from __future__ import annotations

import math

import numpy as np
import pytest

from pam_control.core.trajectories import (
    KINDS,
    MIXED_SINE_PEAK_DEG,
    SampledTrajectory,
    Trajectory,
    make_trajectory,
    trajectory_from_dict,
)

EXAMPLES = {
    "sine": {"amplitude": 10.0, "frequency": 0.25, "offset": 2.0, "phase": 0.3},
    "mixed_sine": {"frequency": 0.5, "scale": 0.8, "offset": -1.0},
    "step": {"final": 7.0, "initial": -1.0, "t_step": 1.0},
    "ramp": {"final": -12.0, "rate": 4.0, "initial": 3.0, "t_start": 0.5},
    "chirp": {"amplitude": 5.0, "f0": 0.1, "f1": 2.0, "duration": 4.0, "phase": 0.2},
    "constant": {"value": 4.5},
}


def test_every_kind_has_an_example() -> None:
    assert set(EXAMPLES) == set(KINDS)


def test_sine_hand_points() -> None:
    tr = make_trajectory("sine", amplitude=10.0, frequency=0.25)
    assert isinstance(tr, Trajectory)
    assert tr(0.0) == 0.0
    assert tr(1.0) == pytest.approx(10.0, abs=1e-12)  # sin(pi/2)
    assert tr(3.0) == pytest.approx(-10.0, abs=1e-12)
    assert float(tr.velocity(0.0)) == pytest.approx(2 * math.pi * 0.25 * 10.0)
    shifted = make_trajectory("sine", amplitude=2.0, frequency=1.0, offset=5.0, phase=math.pi / 2)
    assert shifted(0.0) == pytest.approx(7.0)
    assert float(shifted.velocity(0.0)) == pytest.approx(0.0, abs=1e-12)


def test_mixed_sine_is_the_papers_formula() -> None:
    tr = make_trajectory("mixed_sine", frequency=0.5)
    # t = 0.5 s: 2*pi*f*t = pi/2, pi*f*t = pi/4.
    assert tr(0.5) == pytest.approx(20.0 + 12.8 * math.sin(math.pi / 4), abs=1e-12)
    assert float(tr.velocity(0.0)) == pytest.approx(2 * math.pi * 0.5 * 20 + math.pi * 0.5 * 12.8)
    t = np.linspace(0.0, 4.0, 400001)  # one period 2/f
    assert np.max(np.abs(tr.position(t))) == pytest.approx(MIXED_SINE_PEAK_DEG, abs=1e-4)
    half = make_trajectory("mixed_sine", frequency=0.5, scale=0.5, offset=3.0)
    assert half(0.5) == pytest.approx(3.0 + 0.5 * tr(0.5))
    assert tr.frequency == 0.5


def test_step_ramp_constant_points() -> None:
    st = make_trajectory("step", final=7.0, initial=-1.0, t_step=1.0)
    assert st(0.999) == -1.0 and st(1.0) == 7.0 and st(50.0) == 7.0
    assert float(st.velocity(1.0)) == 0.0
    up = make_trajectory("ramp", final=10.0, rate=2.0, t_start=1.0)
    assert [up(t) for t in (0.0, 1.0, 2.0, 6.0, 100.0)] == pytest.approx([0, 0, 2, 10, 10])
    assert [float(up.velocity(t)) for t in (0.5, 1.0, 5.9, 6.0)] == [0.0, 2.0, 2.0, 0.0]
    down = make_trajectory("ramp", final=-12.0, rate=4.0, initial=3.0, t_start=0.5)
    assert down(1.5) == pytest.approx(-1.0) and down(10.0) == pytest.approx(-12.0)
    assert float(down.velocity(1.0)) == -4.0
    c = make_trajectory("constant", value=4.5)
    assert c(-3.0) == 4.5 and float(c.velocity(2.0)) == 0.0
    assert make_trajectory("constant")(1.0) == 0.0


def test_chirp_frequency_sweep_and_continuity() -> None:
    ch = make_trajectory("chirp", amplitude=5.0, f0=0.5, f1=2.5, duration=4.0)
    # Phase at t: 2*pi*(f0 t + (f1 - f0) t^2 / (2T)); at t = 1: 2*pi*(0.5 + 0.25) = 1.5*pi.
    assert ch(1.0) == pytest.approx(5.0 * math.sin(1.5 * math.pi), abs=1e-12)
    # Instantaneous frequency at T/2 is (f0 + f1)/2 = 1.5 Hz: velocity amplitude 2*pi*1.5*A.
    cyc = 0.5 * 2.0 + 0.5 * (2.0 / 4.0) * 4.0
    assert float(ch.velocity(2.0)) == pytest.approx(
        2 * math.pi * 1.5 * 5.0 * math.cos(2 * math.pi * cyc)
    )
    eps = 1e-9  # the slope there is 2*pi*f1*A = 78.5 deg/s
    assert ch(4.0 + eps) == pytest.approx(ch(4.0 - eps), abs=1e-6)
    # After T it continues at f1: one f1 period later the value repeats.
    assert ch(5.0 + 1 / 2.5) == pytest.approx(ch(5.0), abs=1e-9)


@pytest.mark.parametrize("kind", sorted(EXAMPLES))
def test_velocity_is_the_derivative_and_vectorised_matches_scalar(kind: str) -> None:
    tr = make_trajectory(kind, **EXAMPLES[kind])
    t = np.linspace(-0.7, 9.3, 1001)
    t = t[np.min(np.abs(t[:, None] - np.array([0.5, 1.0, 4.0, 4.25])), axis=1) > 1e-3]
    h = 1e-6
    numeric = (tr.position(t + h) - tr.position(t - h)) / (2 * h)
    np.testing.assert_allclose(tr.velocity(t), numeric, atol=1e-4, rtol=1e-6)
    np.testing.assert_allclose([tr(x) for x in t[::50]], tr.position(t[::50]), atol=1e-12)
    again = trajectory_from_dict({"kind": kind, **tr.params()})
    np.testing.assert_allclose(again.position(t), tr.position(t))
    assert type(tr).__name__ in repr(tr)


@pytest.mark.parametrize(
    ("kind", "params", "name"),
    [
        ("sinus", {}, "kind"),
        ("sine", {"amplitude": 1.0}, "frequency"),
        ("sine", {"amplitude": 1.0, "frequency": 0.0}, "frequency"),
        ("sine", {"amplitude": 1.0, "frequency": -2.0}, "frequency"),
        ("sine", {"amplitude": math.nan, "frequency": 1.0}, "amplitude"),
        ("sine", {"amplitude": 1.0, "frequency": 1.0, "freq": 2.0}, "freq"),
        ("sine", {"amplitude": "big", "frequency": 1.0}, "amplitude"),
        ("sine", {"amplitude": True, "frequency": 1.0}, "amplitude"),
        ("mixed_sine", {"frequency": math.inf}, "frequency"),
        ("mixed_sine", {"frequency": 0.5, "amplitude": 3.0}, "amplitude"),
        ("ramp", {"final": 1.0, "rate": 0.0}, "rate"),
        ("ramp", {"rate": 1.0}, "final"),
        ("step", {}, "final"),
        ("chirp", {"amplitude": 1.0, "f0": 0.1, "f1": 1.0, "duration": 0.0}, "duration"),
        ("chirp", {"amplitude": 1.0, "f0": -0.1, "f1": 1.0, "duration": 1.0}, "f0"),
    ],
)
def test_invalid_parameters_name_the_parameter(kind: str, params: dict, name: str) -> None:
    with pytest.raises(ValueError, match=rf"^{name}:"):
        make_trajectory(kind, **params)


def test_trajectory_from_dict_requires_kind() -> None:
    with pytest.raises(ValueError, match="^kind:"):
        trajectory_from_dict({"frequency": 1.0})


def test_sampled_trajectory_interpolates_and_holds() -> None:
    tr = SampledTrajectory([1.0, 2.0, 4.0], [0.0, 10.0, 4.0])
    assert tr(0.0) == 0.0 and tr(1.0) == 0.0
    assert tr(1.5) == pytest.approx(5.0)
    assert tr(3.0) == pytest.approx(7.0)
    assert tr(4.0) == 4.0 and tr(99.0) == 4.0
    assert [float(tr.velocity(t)) for t in (0.5, 1.0, 1.5, 2.0, 3.9, 4.0, 5.0)] == [
        0.0, 10.0, 10.0, -3.0, -3.0, 0.0, 0.0,
    ]
    assert tr.end_time == 4.0
    single = SampledTrajectory([2.0], [3.0])
    assert single(0.0) == 3.0 and single(5.0) == 3.0 and float(single.velocity(2.0)) == 0.0


@pytest.mark.parametrize(
    ("times", "positions", "name"),
    [
        ([], [], "times"),
        ([0.0, 1.0], [1.0], "positions"),
        ([0.0, 0.0], [1.0, 2.0], "times"),
        ([1.0, 0.5], [1.0, 2.0], "times"),
        ([0.0, math.nan], [1.0, 2.0], "times"),
        ([0.0, 1.0], [1.0, math.inf], "positions"),
    ],
)
def test_sampled_trajectory_validation(times: list, positions: list, name: str) -> None:
    with pytest.raises(ValueError, match=rf"^{name}:"):
        SampledTrajectory(times, positions)
