"""core.trajectory_input: point checks, the start from the current state, bounds, outcome."""

from __future__ import annotations

import math

import numpy as np
import pytest

from pam_control.core.reference_window import StartBlend
from pam_control.core.trajectories import Constant, make_trajectory
from pam_control.core.trajectory_input import (
    EXECUTING,
    GOAL_TOLERANCE_VIOLATED,
    OLD_HEADER_TIMESTAMP,
    PATH_TOLERANCE_VIOLATED,
    PREEMPTED,
    SUCCESSFUL,
    ReferenceLimits,
    Tolerances,
    TrajectoryMonitor,
    TrajectoryRejected,
    check_points,
    pchip_slopes,
    plan_from_current,
)

LIM = ReferenceLimits(position_min=-45.0, position_max=45.0, max_velocity=200.0, max_step=5.0,
                      sample_period=0.005, max_stamp_age=1.0)


def test_limits_validate_themselves() -> None:
    with pytest.raises(ValueError, match="position_min"):
        ReferenceLimits(1.0, 1.0, 1.0, 1.0, 0.005)
    with pytest.raises(ValueError, match="max_velocity"):
        ReferenceLimits(-1.0, 1.0, 0.0, 1.0, 0.005)
    assert LIM.clamp(50.0) == 45.0 and LIM.clamp(-50.0) == -45.0 and LIM.clamp(3.0) == 3.0


@pytest.mark.parametrize(("times", "pos", "vel", "reason"), [
    ([], [], None, "no points"),
    ([0.1, 0.1], [0.0, 1.0], None, "out of time order"),
    ([0.2, 0.1], [0.0, 1.0], None, "out of time order"),
    ([0.1], [math.nan], None, "non-finite"),
    ([-0.1], [0.0], None, "negative"),
    ([0.1, 0.2], [0.0, 46.0], None, "point 1: position 46"),
    ([0.1], [0.0], [201.0], "max_velocity"),
    ([0.1, 0.2], [0.0], None, "positions"),
])
def test_check_points_names_the_reason(times, pos, vel, reason) -> None:
    with pytest.raises(TrajectoryRejected, match=reason):
        check_points(times, pos, vel, LIM)


def test_pchip_slopes_are_monotone_and_zero_at_extrema() -> None:
    t = [0.0, 1.0, 2.0, 3.0]
    y = [0.0, 1.0, 3.0, 2.0]
    s = pchip_slopes(t, y, first=0.5, last=0.0)
    assert s[0] == 0.5 and s[-1] == 0.0
    assert s[2] == 0.0  # a local maximum
    # d0 = 1, d1 = 2 on equal spacing: harmonic mean 2·1·2/(1+2)
    assert s[1] == pytest.approx(4.0 / 3.0, rel=1e-12)


def test_plan_from_current_starts_at_the_joint_and_keeps_within_the_points() -> None:
    traj = plan_from_current([1.0, 1.5], [20.0, 20.0], None, now_s=0.0, current=(5.0, 0.0))
    t = np.linspace(-0.5, 2.0, 2501)
    y = traj.position(t)
    assert y[0] == 5.0 and traj.position(0.0) == pytest.approx(5.0)
    assert traj.position(1.0) == pytest.approx(20.0) and y[-1] == pytest.approx(20.0)
    assert np.all(np.diff(y) >= -1e-12) and y.max() <= 20.0 + 1e-12  # no overshoot
    assert float(traj.velocity(0.0)) == 0.0
    # a cubic from rest to rest over 1 s: peak speed 1.5 * 15 deg / 1 s
    assert np.max(traj.velocity(t)) == pytest.approx(22.5, rel=1e-3)
    assert LIM.check_trajectory(traj, 0.0, 1.5) is None


def test_plan_from_current_drops_past_points_and_holds_before_a_future_start() -> None:
    traj = plan_from_current([0.1, 0.5, 1.0], [1.0, 2.0, 3.0], None, now_s=0.3,
                             current=(0.0, 4.0))
    assert list(traj.times) == [0.3, 0.5, 1.0]
    assert traj.position(0.3) == 0.0 and float(traj.velocity(0.3)) == pytest.approx(4.0)
    future = plan_from_current([0.5], [2.0], None, now_s=-1.0, current=(1.0, 3.0))
    assert list(future.times) == [0.0, 0.5]
    assert future.position(-0.7) == 1.0 and float(future.velocity(0.0)) == 0.0
    with pytest.raises(TrajectoryRejected, match="past") as info:
        plan_from_current([0.1, 0.2], [0.0, 1.0], None, now_s=0.5, current=(0.0, 0.0))
    assert info.value.code == OLD_HEADER_TIMESTAMP


def test_a_jump_to_the_first_point_breaks_the_speed_bound() -> None:
    """10 deg at 50 ms from the joint (issue 14): 300 deg/s peak > 200 deg/s."""
    traj = plan_from_current([0.05], [10.0], None, now_s=0.0, current=(0.0, 0.0))
    reason = LIM.check_trajectory(traj, 0.0, 0.05)
    assert reason is not None and "max_velocity" in reason


def test_check_samples_range_step_speed() -> None:
    t = np.arange(0.0, 1.0, 0.005)
    step = make_trajectory("step", final=19.0, initial=0.0, t_step=0.5)
    reason = LIM.check_trajectory(step, 0.0, 1.0)
    assert reason is not None and "max_step" in reason and "19" in reason
    sine = make_trajectory("sine", amplitude=50.0, frequency=0.1)
    assert "range of motion" in LIM.check_trajectory(sine, 0.0, 10.0)
    fast = make_trajectory("sine", amplitude=30.0, frequency=2.0)  # 377 deg/s
    assert "max_velocity" in LIM.check_trajectory(fast, 0.0, 1.0)
    ok = make_trajectory("mixed_sine", frequency=0.5)
    assert LIM.check_trajectory(ok, 0.0, 8.0) is None
    # outside the range at the start, on the way back in: allowed with range_from
    back = StartBlend(Constant(0.0), 50.0, 1.0)
    assert "range of motion" in LIM.check_trajectory(back, 0.0, 2.0)
    assert LIM.check_trajectory(back, 0.0, 2.0, range_from=1.0) is None
    assert "non-finite" in LIM.check_samples(t[:2], np.array([0.0, math.nan]), np.zeros(2))


def test_monitor_success_path_and_goal_failures() -> None:
    tol = Tolerances(path=2.0, goal=0.5, stopped_velocity=1.0, goal_time=0.5)
    m = TrajectoryMonitor(tol, end_time=1.0, final_position=10.0)
    assert m.outcome.code == EXECUTING and not m.outcome.done
    assert m.update(0.5, 5.0, 10.0, 6.5) is None  # 1.5 < 2 on the path
    assert m.update(1.0, 9.8, 3.0, 10.0) is None  # near, but still moving
    out = m.update(1.1, 9.8, 0.5, 10.0)
    assert out.code == SUCCESSFUL and out.error == pytest.approx(0.2) and out.t == 1.1
    assert m.update(1.2, 0.0, 0.0, 10.0) is None  # decided once

    m = TrajectoryMonitor(tol, end_time=1.0, final_position=10.0)
    out = m.update(0.5, 5.0, 0.0, 7.5)
    assert out.code == PATH_TOLERANCE_VIOLATED and out.error == pytest.approx(2.5)

    m = TrajectoryMonitor(tol, end_time=1.0, final_position=10.0)
    assert m.update(1.2, 8.0, 0.0, 10.0) is None  # within goal_time
    assert m.check_time(1.4) is None
    out = m.check_time(1.6)  # no sample needed to fail the goal
    assert out.code == GOAL_TOLERANCE_VIOLATED and "goal_time" in out.message

    m = TrajectoryMonitor(Tolerances(), end_time=1.0, final_position=10.0)
    assert m.update(0.5, -100.0, 0.0, 5.0) is None  # path unchecked
    assert m.check_time(1e6) is None  # goal_time 0: wait indefinitely
    assert m.preempt("new trajectory").code == PREEMPTED
    with pytest.raises(ValueError, match="goal_time"):
        Tolerances(goal_time=-1.0)


def test_reference_parameters_are_checked_without_ros() -> None:
    from pam_control.core.reference_params import check_parameters
    from pam_control.nodes.reference_generator import PARAMS

    values = {spec.name: spec.default for spec in PARAMS}
    assert check_parameters(values) is None  # the shipped defaults pass
    assert "max_step" in check_parameters({**values, "reference.max_step": 0.001})
    assert "horizon" in check_parameters({**values, "horizon": 0.1})
    assert "position_min" in check_parameters({**values, "joint.min_position": 1.0})
    step = {**values, "trajectory": "step", "amplitude": 0.3, "step_time": 100.0}
    assert "max_step" in check_parameters(step)  # a step long after the first minute too


def test_the_reference_range_must_lie_inside_the_joint_limit() -> None:
    from pam_control.core.reference_params import check_parameters
    from pam_control.nodes.reference_generator import PARAMS

    values = {spec.name: spec.default for spec in PARAMS}
    assert "joint_limit" in check_parameters({**values, "joint.max_position": 1.0})
    assert "joint_limit" in check_parameters({**values, "joint_limit": 0.5})
