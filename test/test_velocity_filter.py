"""core.velocity_filter: the first-order low-pass of the backward difference, closed form."""

from __future__ import annotations

import math

import pytest

from pam_control.core.velocity_filter import VelocityFilter

T_NS = 5_000_000
Q = 4.71238898038469 / 4096  # one ADC count [rad]


def test_one_count_step_decays_geometrically() -> None:
    f = VelocityFilter(10.0)
    a = 1.0 - math.exp(-2 * math.pi * 10.0 * 0.005)
    assert f.update(0, 0.0) == 0.0  # first sample: no difference yet
    v = [f.update(k * T_NS, Q) for k in range(1, 20)]
    for k, vk in enumerate(v):
        assert vk == pytest.approx(a * (1 - a) ** k * Q / 0.005, rel=1e-12)
    assert v[0] < 0.3 * Q / 0.005  # 0.062 of the raw 0.23 rad/s


def test_constant_speed_is_tracked_without_bias_and_gaps_use_their_length() -> None:
    f = VelocityFilter(10.0)
    for k in range(200):
        v = f.update(k * T_NS, 0.5 * k * 0.005)
    assert v == pytest.approx(0.5, rel=1e-9)
    # a missed sample: 10 ms interval, same speed, estimate unchanged
    assert f.update(201 * T_NS, 0.5 * 201 * 0.005) == pytest.approx(0.5, rel=1e-9)
    assert f.update(201 * T_NS, 99.0) == pytest.approx(0.5, rel=1e-9)  # not later: ignored
    f.reset()
    assert f.velocity == 0.0 and f.update(0, 1.0) == 0.0


def test_cutoff_is_validated() -> None:
    for bad in (0.0, -1.0, math.nan, math.inf):
        with pytest.raises(ValueError, match="cut-off"):
            VelocityFilter(bad)
