"""Metrics: closed-form values of every definition."""

from __future__ import annotations

import math

import numpy as np
import pytest

from pam_control.core import metrics


def test_settle_time_definition() -> None:
    assert metrics.settle_time(0.1) == 20.0
    assert metrics.settle_time(0.5) == 5.0
    assert metrics.settle_time(0.8) == 5.0
    assert metrics.settle_time(1.0) == 5.0
    assert metrics.settle_time(0.25) == 8.0
    assert metrics.settle_time(None) == metrics.T_SETTLE_MIN == 5.0
    assert metrics.settle_time(0.0) == 5.0


def test_settled_mask() -> None:
    t = np.arange(0, 1000) * 0.005  # k*dt, 0 ... 4.995 s
    m = metrics.settled_mask(t, 2.0)
    assert np.count_nonzero(m) == 600 and m[400] and not m[399]
    m2 = metrics.settled_mask(t, 1.0, t_end=3.0)
    assert np.count_nonzero(m2) == 400
    assert np.count_nonzero(metrics.settled_mask(t + 10.0, 2.0)) == 600  # relative to t[0]
    assert np.count_nonzero(metrics.settled_mask(t, frequency=1.0)) == 0  # 5 s settle
    assert metrics.settled_mask([], 1.0).size == 0


def test_rmse_and_max_of_a_sine_over_whole_periods() -> None:
    t = np.arange(0, 2000) * 0.005  # 10 s, 5 periods at 0.5 Hz
    e = 3.0 * np.sin(2 * np.pi * 0.5 * t)
    assert metrics.rmse(e) == pytest.approx(3.0 / math.sqrt(2), rel=1e-12)
    assert metrics.max_abs(e) == pytest.approx(3.0, rel=1e-6)
    assert metrics.rmse([1.0, -1.0, 1.0, 3.0], [True, True, True, False]) == 1.0
    assert metrics.max_abs([1.0, -5.0, 2.0]) == 5.0
    assert math.isnan(metrics.rmse([]))
    assert math.isnan(metrics.max_abs([1.0], [False]))


def test_chattering_closed_forms() -> None:
    dt = 0.005
    toggle = 7.0 * (-1.0) ** np.arange(101)  # +-7 kPa every sample: |du| = 14
    assert metrics.chattering(toggle, dt) == pytest.approx(14.0 / dt)
    t = np.arange(0, 4001) * dt  # 20 s of 1 Hz
    smooth = 50.0 * np.sin(2 * np.pi * 1.0 * t)
    assert metrics.chattering(smooth, dt) == pytest.approx(4 * 50.0 * 1.0, rel=1e-3)
    assert metrics.chattering(np.full(10, 3.0), dt) == 0.0
    # Only differences inside the window count (not the jump into it).
    u = np.array([100.0, 0.0, 1.0, 2.0])
    assert metrics.chattering(u, 1.0, [False, True, True, True]) == 1.0
    assert math.isnan(metrics.chattering([1.0], dt))
    with pytest.raises(ValueError, match="^dt:"):
        metrics.chattering(u, 0.0)


def test_saturation_fraction() -> None:
    u = np.array([-200.0, -10.0, 0.0, 200.0])
    assert metrics.saturation_fraction(u, -200.0, 200.0) == 0.5
    window = [False, True, True, True]
    assert metrics.saturation_fraction(u, -200.0, 200.0, window) == pytest.approx(1 / 3)


def test_latency_stats() -> None:
    stats = metrics.latency_stats(range(1, 101))
    assert stats["n"] == 100
    assert stats["p50"] == pytest.approx(50.5)
    assert stats["p99"] == pytest.approx(99.01)
    assert stats["max"] == 100.0 and stats["mean"] == 50.5
    assert metrics.latency_stats([1.0, math.nan, 3.0])["n"] == 2
    empty = metrics.latency_stats([])
    assert empty["n"] == 0 and math.isnan(empty["p50"])


def test_missed_samples() -> None:
    period = 0.005
    stamps = [0.0, 0.005, 0.010, 0.025, 0.030, 0.0405]  # gaps of 3 and ~2 periods
    assert metrics.missed_samples(stamps, period) == 2 + 1
    assert metrics.missed_samples([0.0, 0.006, 0.0115], period) == 0  # jitter is not a miss
    assert metrics.missed_samples([], period) == 0
    with pytest.raises(ValueError, match="^period:"):
        metrics.missed_samples(stamps, -1.0)


def test_moving_average() -> None:
    np.testing.assert_allclose(metrics.moving_average([2, 4, 6, 8], 2), [2, 3, 5, 7])
    np.testing.assert_allclose(metrics.moving_average([1, 2, 3], 1), [1, 2, 3])


def _step_response(tau: float, offset: float, duration: float = 20.0, t_step: float = 10.0):
    dt = 0.005
    t = np.arange(0, int(duration / dt)) * dt
    e = 0.2 * np.sin(2 * np.pi * 0.5 * t)  # pre-step envelope 0.2 deg
    after = t >= t_step
    if tau > 0:
        e = e + np.where(after, offset * np.exp(-(t - t_step) / tau), 0.0)
    else:
        e = e + np.where(after, offset, 0.0)
    return t, e


def test_load_step_recovery_of_a_decaying_offset() -> None:
    t, e = _step_response(tau=0.5, offset=2.0)
    d = metrics.load_step_recovery(t, e, 10.0, frequency=0.5)
    assert d["window"] == 4.0
    # Filtered pre-step envelope of a 0.2 deg sine through a 0.25 s moving average.
    pre = 0.2 * abs(np.sinc(0.5 * 0.25)) * 1.0
    assert d["pre_envelope"] == pytest.approx(pre, rel=0.02)
    assert d["band"] == pytest.approx(1.25 * d["pre_envelope"] + 0.1)
    assert d["recovered"] is True
    # The decaying offset 2 exp(-t/0.5), averaged over 0.25 s, falls under the band within
    # about 0.5 * ln(2 / (band - pre)) + 0.25 s.
    bound = 0.5 * math.log(2.0 / (d["band"] - d["pre_envelope"])) + 0.25
    assert 0.5 < d["recovery_time"] < bound + 0.05
    assert d["peak_error"] == pytest.approx(2.0, abs=0.25)
    assert d["residual_rmse"] == pytest.approx(0.2 / math.sqrt(2), rel=0.02)
    assert d["residual_mean"] == pytest.approx(0.0, abs=0.01)


def test_load_step_recovery_of_a_permanent_offset() -> None:
    t, e = _step_response(tau=0.0, offset=1.0)
    d = metrics.load_step_recovery(t, e, 10.0, frequency=0.5)
    assert d["recovered"] is False and d["recovery_time"] is None
    assert d["residual_mean"] == pytest.approx(1.0, abs=0.01)


def test_load_step_recovery_without_a_disturbance_is_zero() -> None:
    t, e = _step_response(tau=0.5, offset=0.0)
    d = metrics.load_step_recovery(t, e, 10.0, frequency=0.5)
    assert d["recovered"] is True and d["recovery_time"] == 0.0


def test_tracking_summary_uses_the_settled_window() -> None:
    dt = 0.005
    t = np.arange(0, 2000) * dt
    e = np.where(t < 5.0, 100.0, 1.0)
    s = metrics.tracking_summary(t, e, np.zeros_like(t), dt, frequency=1.0)
    assert s["t_settle"] == 5.0 and s["rmse"] == 1.0 and s["max_abs"] == 1.0
    assert s["chattering"] == 0.0 and s["n"] == 1000
