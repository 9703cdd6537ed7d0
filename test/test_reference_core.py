"""ReferenceCore without ROS: a stand-in node (ReferenceIO) and an injected clock."""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest

from pam_control.core.reference_core import (
    ReferenceCore,
    outcome_level,
    outcome_values,
    window_offsets,
)
from pam_control.core.reference_params import REFERENCE_PARAMS
from pam_control.core.trajectories import Constant
from pam_control.core.trajectory_input import (
    INVALID_JOINTS,
    PREEMPTED,
    SUCCESSFUL,
    Outcome,
    TrajectoryRejected,
    decode_points,
)

RAD = math.pi / 180.0
MS = 1_000_000


class FakeIO:
    """Records what the core publishes."""

    def __init__(self) -> None:
        self.windows: list[tuple[int, list[float], list[float]]] = []
        self.outcomes: list[Outcome] = []
        self.faults: list[tuple[str, str, str]] = []
        self.diagnostics = 0
        self.lines: list[str] = []

    def publish_window(self, t0_ns, positions, velocities) -> None:
        self.windows.append((t0_ns, positions, velocities))

    def publish_outcome(self, out) -> None:
        self.outcomes.append(out)

    def fault(self, key, message, level) -> None:
        self.faults.append((key, message, level))

    def publish_diagnostics(self) -> None:
        self.diagnostics += 1

    def log(self, message) -> None:
        self.lines.append(message)


class Clock:
    def __init__(self, t_ns: int = 10_000 * MS) -> None:
        self.t = t_ns

    def __call__(self) -> int:
        return self.t


def make(**overrides):
    values = {s.name: s.default for s in REFERENCE_PARAMS} | overrides
    io, clock = FakeIO(), Clock()
    return ReferenceCore(values, io, clock), io, clock


def point(t: float, y_rad: float, v_rad: float | None = None):
    stamp = SimpleNamespace(sec=int(t), nanosec=round((t - int(t)) * 1e9))
    return SimpleNamespace(time_from_start=stamp, positions=[y_rad],
                           velocities=[] if v_rad is None else [v_rad])


def planner_msg(points, names=("pam_joint",)):
    return SimpleNamespace(joint_names=list(names), points=list(points))


def test_window_offsets_match_the_message_grid() -> None:
    period, offsets = window_offsets(0.5, 0.025)
    assert period == 25 * MS
    assert len(offsets) == 21 and offsets[-1] == pytest.approx(0.5, abs=1e-12)
    assert window_offsets(0.51, 0.025)[1].size == 21  # floor, not round


def test_idle_publishes_nothing_and_start_publishes_a_grid_window() -> None:
    core, io, clock = make()
    core.publish()
    assert io.windows == [] and core.state == "idle"
    assert "idle" in core.diagnostics()[1]
    core.start()
    assert core.state == "running" and core.origin_ns == clock.t
    t0, pos, vel = io.windows[-1]
    assert t0 == clock.t and len(pos) == len(core.offsets)
    expected = core.trajectory.position(np.asarray(core.offsets)) * RAD
    np.testing.assert_allclose(pos, expected, atol=1e-12)
    clock.t += 37 * MS  # next window starts on the 25 ms grid at or before now
    core.publish()
    assert io.windows[-1][0] == core.origin_ns + 25 * MS
    assert core.windows_published == 2


def test_stop_holds_the_reference_and_realign_needs_a_measurement() -> None:
    core, io, clock = make()
    with pytest.raises(ValueError, match="nothing to hold"):
        core.stop()
    core.start()
    clock.t += 300 * MS
    held = core.position_deg()
    core.stop()
    assert core.state == "stopped"
    assert all(p == pytest.approx(held * RAD) for p in io.windows[-1][1])
    with pytest.raises(ValueError, match="unknown"):
        core.realign()
    core.joint_state(clock.t, 4.0, 0.0)
    core.realign()
    assert core.position_deg() == pytest.approx(4.0)
    clock.t += round(core.values["joint_state_timeout"] * 1e9) + 1
    assert core.measured_deg() is None  # stale


def test_a_refused_window_holds_the_clamped_reference() -> None:
    core, io, clock = make()
    core.start()
    core.trajectory = Constant(80.0)  # beyond joint.max_position (0.8 rad = 45.8 deg)
    core.publish()
    assert core.windows_refused == 1 and core.state == "stopped"
    assert io.faults[-1][0] == "reference_bounds" and io.faults[-1][2] == "ERROR"
    assert core.position_deg() == pytest.approx(core.limits.position_max)


def test_external_trajectory_accepted_then_succeeds_and_is_preempted_by_start() -> None:
    core, io, clock = make(autostart=False)
    core.joint_state(clock.t, 0.0, 0.0)
    assert core.accept(planner_msg([point(0.5, 0.1)]), 0)
    assert core.state == "external" and core.trajectories_accepted == 1
    assert io.outcomes[-1].name == "executing"
    end = core.trajectory.end_time
    clock.t += round((end + 0.1) * 1e9)
    core.joint_state(clock.t, 0.1 / RAD, 0.0)
    assert core.outcome.code == SUCCESSFUL and io.diagnostics == 1
    core.accept(planner_msg([point(0.5, 0.0)]), 0)
    core.start()
    assert io.outcomes[-1].code == PREEMPTED and core.state == "running"


def test_external_trajectory_refusals_are_reported() -> None:
    core, io, clock = make(autostart=False)
    assert not core.accept(planner_msg([point(0.5, 0.1)]), 0)  # no angle known
    assert core.trajectories_rejected == 1 and io.faults[-1][2] == "WARN"
    assert not core.accept(planner_msg([point(0.5, 0.1)], names=("other",)), 0)
    assert core.outcome.code == INVALID_JOINTS
    assert outcome_level(core.outcome) == "ERROR"
    assert dict(outcome_values(core.outcome, 3))["trajectory"] == "3"


def test_decode_points_picks_the_joint_column_and_optional_velocities() -> None:
    msg = SimpleNamespace(joint_names=["a", "pam_joint"], points=[
        SimpleNamespace(time_from_start=SimpleNamespace(sec=1, nanosec=500_000_000),
                        positions=[9.0, 0.5], velocities=[0.0, 0.25])])
    times, pos, vel = decode_points(msg, "pam_joint")
    assert times == [1.5] and pos[0] == pytest.approx(0.5 / RAD)
    assert vel is not None and vel[0] == pytest.approx(0.25 / RAD)
    msg.points[0].velocities = [0.0]
    assert decode_points(msg, "pam_joint")[2] is None
    with pytest.raises(TrajectoryRejected, match="not 'x'"):
        decode_points(msg, "x")
