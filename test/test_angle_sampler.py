"""AngleSampler and the angle sensor's parameter checks without ROS."""

from __future__ import annotations

import pytest

from pam_control.canbus.angle_sampler import (
    ANGLE_SENSOR_PARAMS,
    AngleSampler,
    Miss,
    calibration,
    calibration_change_error,
    cross_check,
)
from pam_control.canbus.client import AdcReading
from pam_control.canbus.codec import ADC_STATUS_SENSOR_FAULT
from pam_control.core.joint import AdcCalibration

DEFAULTS = {s.name: s.default for s in ANGLE_SENSOR_PARAMS} | {"can.adc_bits": 12}
MS = 1_000_000


def reading(counts: int, status: int = 0) -> AdcReading:
    return AdcReading(counts=counts, seq=0, status=status, t_sync=0.0, t_rx=0.0)


def test_calibration_is_the_joint_calibration_and_matches_the_former_formula() -> None:
    values = DEFAULTS | {"calibration.offset_counts": 2000.5, "calibration.direction": -1}
    cal = calibration(values)
    assert cal == AdcCalibration(2000.5, DEFAULTS["calibration.rad_per_count"], -1)
    gain = values["calibration.direction"] * values["calibration.rad_per_count"]
    for counts in (1, 1234, 2000, 2001, 4094):
        assert cal.to_rad(counts) == gain * (counts - values["calibration.offset_counts"])


def test_take_calibrates_filters_and_counts() -> None:
    sampler = AngleSampler(DEFAULTS)
    theta0, w0 = sampler.take(10 * MS, reading(2048))
    assert theta0 == 0.0 and w0 == 0.0  # the first sample starts the filter at rest
    theta1, w1 = sampler.take(15 * MS, reading(2058))
    assert theta1 == pytest.approx(10 * DEFAULTS["calibration.rad_per_count"], rel=1e-15)
    assert 0.0 < w1 < theta1 / 0.005  # low-passed backward difference
    assert sampler.samples == 2 and sampler.last_counts == 2058
    sampler.restart()
    assert sampler.take(1000 * MS, reading(2058))[1] == 0.0  # afresh after activation


def test_misses_have_reasons_and_escalate_to_error() -> None:
    sampler = AngleSampler(DEFAULTS)
    first = sampler.take(0, None)
    assert isinstance(first, Miss) and first.kind == "timeout" and first.level == "WARN"
    assert "2.0 ms" in first.message
    assert sampler.take(0, reading(2048, ADC_STATUS_SENSOR_FAULT)).kind == "invalid"
    third = sampler.take(0, reading(4095))
    assert third.kind == "out_of_range" and third.level == "ERROR"  # 3 in a row
    assert sampler.miss("bus_error", "x").level == "ERROR"
    assert sampler.misses == {"timeout": 1, "invalid": 1, "out_of_range": 1, "bus_error": 1}
    level, message, values = sampler.status("active", True, False, {"stale_answers": 0})
    assert level == "ERROR" and "4 samples" in message and values["misses.timeout"] == 1
    sampler.take(0, reading(2048))
    assert sampler.status("active", True, False, {})[0] == "OK"  # nothing new since
    assert sampler.status("active", True, True, {})[0] == "ERROR"  # heartbeat lost


def test_parameter_checks() -> None:
    assert cross_check(DEFAULTS) is None
    assert "sample_timeout" in cross_check(DEFAULTS | {"sample_timeout": 0.005})
    assert "max_counts" in cross_check(DEFAULTS | {"calibration.max_counts": 4096})
    changed = DEFAULTS | {"calibration.direction": -1}
    assert calibration_change_error(False, changed, DEFAULTS) is None
    assert "calibration.direction" in calibration_change_error(True, changed, DEFAULTS)
    assert calibration_change_error(True, DEFAULTS | {"velocity_cutoff": 5.0}, DEFAULTS) is None
