"""The identify run without ROS: Session (start, samples, supervision, status), command line."""

from __future__ import annotations

import math

import numpy as np
import pytest

from pam_control.core.delay_comp import lag_filter, tustin_lag
from pam_control.identify.cli import parse_args
from pam_control.identify.params import IDENTIFY_PARAMS, cross_check, offline_parameters
from pam_control.identify.session import (
    SAMPLE_GAP_LIMIT,
    WATCHDOG_HOLD_S,
    WATCHDOG_S,
    Session,
    applied_commands,
)

DEFAULTS = {s.name: s.default for s in IDENTIFY_PARAMS}
NS = 1_000_000_000
T = 0.005


def session(**changes: object) -> Session:
    return Session({**DEFAULTS, **changes}, now=0.0)


def test_no_start_with_a_second_commander_and_start_timeout() -> None:
    s = session()
    assert s.sample(["pam_joint"], [0.0], 0, 0.0) is None  # not started: nothing commanded
    assert not s.start(publishers=2) and "another node publishes" in s.start_error
    assert s.finished and s.status()[0] == "ERROR"
    late = session(**{"experiment.start_timeout": 1.0})
    late.supervise(now=0.5, subscribers=0, publishers=1)
    assert not late.start_error
    late.supervise(now=1.5, subscribers=0, publishers=1)
    assert "no valve driver on pressure_command" in late.start_error
    assert late.experiment.record.t == []


def test_samples_run_the_experiment_in_si_and_times_from_the_first_stamp() -> None:
    s = session()
    assert s.start(publishers=1)
    t0 = 1234 * NS
    dps = [s.sample(["other", "pam_joint"], [9.9, math.radians(0.5)], t0 + k * 5_000_000,
                    k * T) for k in range(10)]
    assert s.experiment.record.t[0] == 0.0 and s.experiment.record.t[-1] == pytest.approx(9 * T)
    assert s.experiment.record.y[0] == pytest.approx(0.5)  # deg, of the named joint
    # on the topic: muscle 1's absolute set pressure ambient + P0 + dP [Pa]
    assert dps == [101325.0 + 200e3 + u * 1e3 for u in s.experiment.record.u]
    assert s.sample(["pam_joint", "other"], [math.nan], t0 + 50_000_000, 0.05) is None
    amb = 101325.0
    s.pressure(t0 + 10_000_000, 1, amb + 210e3)  # valve/muscle_1/pressure, absolute
    assert s.pressures == []  # waits for muscle 2's of the same stamp
    s.pressure(t0 + 15_000_000, 2, amb + 150e3)  # another stamp: not paired
    s.pressure(t0 + 10_000_000, 2, amb + 190e3)
    s.applied_command(t0 + 10_000_000, amb + 205e3)  # valve/applied: P1 absolute
    assert s.pressures == [(pytest.approx(0.01), pytest.approx(10.0))]
    assert s.applied == {t0 + 10_000_000: pytest.approx(5.0)}


def test_the_joint_descriptions_p0_sets_the_commands_and_the_applied_dp() -> None:
    s = session(**{"joint.p0": 150e3, "joint.ambient_pressure": 100e3})
    assert s.start(publishers=1)
    p1 = [s.sample(["pam_joint"], [0.0], k * 5_000_000, k * T) for k in range(5)]
    assert p1 == [250e3 + u * 1e3 for u in s.experiment.record.u]
    s.applied_command(0, 250e3 - 7e3)
    assert s.applied == {0: pytest.approx(-7.0)}


def test_samples_that_stop_abort_and_a_second_commander_ramps_out() -> None:
    s = session()
    s.start(publishers=1)
    s.sample(["pam_joint"], [0.0], 0, 0.0)
    s.supervise(now=SAMPLE_GAP_LIMIT / 2, subscribers=1, publishers=1)
    assert s.experiment.phase == "settle"
    s.supervise(now=SAMPLE_GAP_LIMIT + 0.01, subscribers=1, publishers=1)
    assert s.experiment.phase == "aborted" and "joint_states stopped" in s.experiment.message
    assert s.transition() == ("fault", s.experiment.message) and s.transition() is None
    assert s.status()[0] == "WARN"
    other = session()
    other.start(publishers=1)
    other.sample(["pam_joint"], [0.0], 0, 0.0)
    other.supervise(now=0.01, subscribers=1, publishers=2)
    assert other.experiment.phase == "ramp" and "another node started" in other.experiment.message


def test_applied_commands_follow_the_driver_and_its_watchdog() -> None:
    t = [k * T for k in range(8)]
    u = [1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0]
    assert applied_commands(t, u, 0, {}, T) == u  # no reports: as sent
    applied = {0: 1.0, 5_000_000: 2.0, 10_000_000: 2.5}  # the third one clamped
    got = applied_commands(t, u, 0, applied, T)
    assert got[:3] == [1.0, 2.0, 2.5]
    # no command since 10 ms: the driver's watchdog (20 ms) holds the applied command
    assert got[3:] == [2.5] * 5


def test_applied_commands_hold_then_ramp_like_the_driver() -> None:
    """Unanswered samples: held through watchdog + hold (120 ms), then the stop ramp to 0."""
    from pam_control.canbus.ramp import stop_rate

    n = 200
    t = [k * T for k in range(n)]
    got = np.array(applied_commands(t, [5.0] * n, 0, {0: 5.0}, T))
    hold = round((WATCHDOG_S + WATCHDOG_HOLD_S) / T)  # 24 samples
    assert np.all(got[:hold + 1] == 5.0) and got[hold + 1] < 5.0
    steps = np.diff(got[hold:])
    rate = stop_rate(30.0) * 1e-3  # kPa/s at the driver's default stop_max_speed
    assert np.all(steps <= 0.0) and np.all(-steps <= rate * T + 1e-12)
    assert got[-1] == 0.0  # 5 kPa at ~40 kPa/s + 0.15 s of blend: done within 1 s


def test_lag_filter_is_the_predictor_recursion() -> None:
    rng = np.random.default_rng(3)
    x = rng.normal(size=200)
    d, tau = 3, 0.03
    lam, g = tustin_lag(tau, T)
    assert (lam, g) == pytest.approx(((2 * tau - T) / (2 * tau + T), T / (2 * tau + T)))
    w, prev, out = 0.0, np.r_[np.zeros(d + 1), x], []
    for k in range(x.size):  # w_k = lam w_{k-1} + g (x_{k-d} + x_{k-d-1})
        w = lam * w + g * (prev[k + 1] + prev[k])
        out.append(w)
    assert lag_filter(x, d, tau, T) == pytest.approx(np.asarray(out), abs=1e-10)
    assert tustin_lag(0.0, T) == (0.0, 0.0)


def test_command_line_options_and_offline_parameters() -> None:
    o = parse_args(["--preset", "slow", "--rig-seed", "3", "--ros-args", "-p", "x:=1"])
    assert (o.fake_rig, o.preset, o.rig_seed, o.namespace) == (True, "slow", 3, "/pam")
    assert o.ros_args == ["--ros-args", "-p", "x:=1"] and o.unknown == []
    o = parse_args(["--offline", "--bogus"])
    assert o.offline and not o.fake_rig and o.namespace is None and o.unknown == ["--bogus"]
    with pytest.raises(SystemExit, match="needs a value"):
        parse_args(["--preset", "--ros-args"])
    values = offline_parameters(["-p", "experiment.duration:=12", "-p", "output.dir:=/tmp/x"])
    assert values["experiment.duration"] == 12.0 and cross_check(values) is None
    with pytest.raises(ValueError, match="pilot_time"):
        offline_parameters(["-p", "experiment.duration:=2.0"])


def test_a_jump_of_the_stamps_is_reported_once_as_a_restart() -> None:
    s = session(**{"experiment.amplitude": 5000.0, "experiment.max_gap": 0.05})
    assert s.start(publishers=1)
    k = 0
    while s.experiment.phase != "excite":
        s.sample(["pam_joint"], [0.0], k * 5_000_000, k * T)
        k += 1
    while s.transition() is not None:  # the excitation's start
        pass
    s.sample(["pam_joint"], [0.0], k * 5_000_000 + 60_000_000, k * T)  # 65 ms after the last
    kind, text = s.transition()
    assert kind == "warn" and "+0.065 s apart" in text and "excitation restarted (1 of 1)" in text
    assert s.transition() is None and s.status()[2]["restarts"] == 1
    assert s.experiment.phase == "excite"
