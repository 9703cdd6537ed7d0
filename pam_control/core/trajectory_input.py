r"""A planner's trajectory as the joint_trajectory_controller takes it: checks, start, outcome.

Pure Python (no rclpy): :func:`decode_points` turns a ``trajectory_msgs/JointTrajectory``
into plain lists and the rest of this module does everything else, the way the
joint_trajectory_controller keeps its checks in ``tolerances.hpp``.

Units are the caller's (one unit for positions, that unit per second for velocities, seconds
for times; the reference generator passes degrees, the controller model's unit). Every
check returns or raises a *reason* that names the offending point and value.

**Start from the current state** (:func:`plan_from_current`). Points at or before "now" are
dropped (the planner's start is in the past); the current state :math:`(y_0, \dot y_0)` is
prepended at "now" (a future start holds :math:`y_0` with :math:`\dot y_0 = 0` until the
trajectory's start), and the result is a cubic Hermite spline through all points, so position
and velocity are continuous from the joint's current angle: the reference is interpolated,
never jumped to the first point. Points without velocities get monotone (Fritsch–Carlson /
PCHIP) slopes

.. math::
    \dot y_i = \begin{cases} 0 & d_{i-1} d_i \le 0 \\
    \dfrac{3 (h_{i-1} + h_i)}{(2h_i + h_{i-1})/d_{i-1} + (h_i + 2h_{i-1})/d_i} & \text{else}
    \end{cases},\qquad d_i = \frac{y_{i+1} - y_i}{h_i},

and :math:`\dot y = 0` at the last point, so the spline never overshoots the points (the
position check on the points then bounds the whole path).

**Bounds** (:class:`ReferenceLimits`, issue 12 item 6): range of motion, speed and the
largest change per sample period are checked on a dense sampling (every sample period) of
the *whole* reference a trajectory would produce — the points and what the interpolation makes
of them — before it is accepted; stamp age on the header.

**Outcome** (:class:`TrajectoryMonitor`): path tolerance :math:`|y - y^*| \le e_{path}` while
the trajectory runs, goal tolerance :math:`|y - y_{end}| \le e_{goal}` and
:math:`|\dot y| \le v_{stop}` from its end on, within ``goal_time`` after the end. Result codes
are those of ``control_msgs/action/FollowJointTrajectory`` (that package is not installable
here, so the codes are mirrored, not imported).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from pam_control.core.reference_window import HermiteTrajectory, joint_column, point_columns

__all__ = [
    "EXECUTING",
    "GOAL_TOLERANCE_VIOLATED",
    "INVALID_GOAL",
    "INVALID_JOINTS",
    "OLD_HEADER_TIMESTAMP",
    "PATH_TOLERANCE_VIOLATED",
    "PREEMPTED",
    "SUCCESSFUL",
    "Outcome",
    "ReferenceLimits",
    "Tolerances",
    "TrajectoryMonitor",
    "check_points",
    "decode_points",
    "pchip_slopes",
    "plan_from_current",
]

NS_PER_S = 1_000_000_000

# control_msgs/action/FollowJointTrajectory Result.error_code values, plus two states.
SUCCESSFUL = 0
INVALID_GOAL = -1
INVALID_JOINTS = -2
OLD_HEADER_TIMESTAMP = -3
PATH_TOLERANCE_VIOLATED = -4
GOAL_TOLERANCE_VIOLATED = -5
EXECUTING = 1
"""Not a result: the trajectory was accepted and runs."""
PREEMPTED = 2
"""Ended by a newer trajectory, ``~/start``, ``~/stop`` or ``~/realign`` (not a failure)."""

CODE_NAMES = {
    SUCCESSFUL: "succeeded", INVALID_GOAL: "invalid_goal", INVALID_JOINTS: "invalid_joints",
    OLD_HEADER_TIMESTAMP: "old_header_timestamp",
    PATH_TOLERANCE_VIOLATED: "path_tolerance_violated",
    GOAL_TOLERANCE_VIOLATED: "goal_tolerance_violated", EXECUTING: "executing",
    PREEMPTED: "preempted",
}


class TrajectoryRejected(ValueError):
    """A trajectory is refused; ``code`` is the FollowJointTrajectory error code."""

    def __init__(self, message: str, code: int = INVALID_GOAL) -> None:
        super().__init__(message)
        self.code = code


@dataclass(frozen=True)
class ReferenceLimits:
    r"""Bounds on the reference path (positions in one unit, speeds in unit/s).

    Attributes
    ----------
    position_min, position_max
        Range of motion of the reference, ``position_min < position_max``.
    max_velocity
        Largest :math:`|\dot y^*|` [unit/s], > 0.
    max_step
        Largest change of the reference over one sample period [unit], > 0 (catches
        discontinuities: a step trajectory, a jump).
    sample_period
        The loop's sample time [s] the path is checked on, > 0.
    max_stamp_age
        Oldest acceptable ``header.stamp`` of an external trajectory [s] (0: no limit).
    """

    position_min: float
    position_max: float
    max_velocity: float
    max_step: float
    sample_period: float
    max_stamp_age: float = 0.0

    def __post_init__(self) -> None:
        if not self.position_min < self.position_max:
            raise ValueError(f"position_min {self.position_min} must be < position_max "
                             f"{self.position_max}")
        for name in ("max_velocity", "max_step", "sample_period"):
            if not getattr(self, name) > 0.0:
                raise ValueError(f"{name} must be > 0, got {getattr(self, name)}")
        if self.max_stamp_age < 0.0:
            raise ValueError(f"max_stamp_age must be >= 0, got {self.max_stamp_age}")

    def clamp(self, y: float) -> float:
        """``y`` limited to the range of motion."""
        return min(max(y, self.position_min), self.position_max)

    def check_samples(self, t: np.ndarray, pos: np.ndarray, vel: np.ndarray,
                      range_from: float = -math.inf) -> str | None:
        """Why the sampled reference ``(t, pos, vel)`` breaks a bound, or ``None``.

        Parameters
        ----------
        t : numpy.ndarray
            Increasing sample times [s] (relative to anything).
        pos, vel : numpy.ndarray
            Reference positions [unit] and velocities [unit/s] at ``t``.
        range_from : float
            The range of motion is checked from this time on [s] only (the way back into the
            range from a joint that stands outside it is allowed); speed and step everywhere.
        """
        tol = 1e-9 * max(1.0, self.max_velocity)
        bad = ~np.isfinite(pos) | ~np.isfinite(vel)
        if bad.any():
            i = int(np.argmax(bad))
            return f"non-finite reference at t = {t[i]:.3f} s"
        out = ((pos < self.position_min - 1e-12) | (pos > self.position_max + 1e-12)) \
            & (t >= range_from)
        if out.any():
            i = int(np.argmax(out))
            return (f"position {pos[i]:.4g} at t = {t[i]:.3f} s is outside the range of motion "
                    f"[{self.position_min:.4g}, {self.position_max:.4g}]")
        fast = np.abs(vel) > self.max_velocity + tol
        if fast.any():
            i = int(np.argmax(fast))
            return (f"speed {abs(vel[i]):.4g}/s at t = {t[i]:.3f} s exceeds max_velocity "
                    f"{self.max_velocity:.4g}/s")
        if pos.size > 1:
            dt = np.diff(t)
            step = np.abs(np.diff(pos))
            # per sample period: a change over a longer interval is scaled down to one period
            per = step * np.minimum(1.0, self.sample_period / np.maximum(dt, 1e-12))
            big = per > self.max_step + 1e-12
            if big.any():
                i = int(np.argmax(big))
                return (f"reference changes by {step[i]:.4g} between t = {t[i]:.3f} s and "
                        f"{t[i + 1]:.3f} s: more than max_step {self.max_step:.4g} per "
                        f"{self.sample_period * 1e3:.3g} ms sample")
            mean = step / np.maximum(dt, 1e-12)
            fast = mean > self.max_velocity * (1.0 + 1e-6) + tol
            if fast.any():
                i = int(np.argmax(fast))
                return (f"mean speed {mean[i]:.4g}/s between t = {t[i]:.3f} s and "
                        f"{t[i + 1]:.3f} s exceeds max_velocity {self.max_velocity:.4g}/s")
        return None

    def check_trajectory(self, traj: Any, t_from: float, t_to: float,
                         range_from: float = -math.inf,
                         max_samples: int = 1_000_000) -> str | None:
        """Check ``traj`` (vectorised ``position``/``velocity``) on ``[t_from, t_to]`` [s].

        Sampled every ``sample_period`` (coarser if that would exceed ``max_samples``; the
        speed check still bounds the path between samples for smooth trajectories).
        """
        span = max(t_to - t_from, 0.0)
        n = min(int(math.ceil(span / self.sample_period)) + 1, max_samples)
        t = np.linspace(t_from, t_from + span, max(n, 2))
        pos = np.asarray(traj.position(t), dtype=float) * np.ones_like(t)
        vel = np.asarray(traj.velocity(t), dtype=float) * np.ones_like(t)
        return self.check_samples(t, pos, vel, range_from)


def decode_points(msg: Any, joint_name: str
                  ) -> tuple[list[float], list[float], list[float] | None]:
    """Decode a planner's ``trajectory`` into (times [s], positions [deg], velocities | None).

    ``msg`` is a ``trajectory_msgs/JointTrajectory`` [rad] (or anything with its fields).
    ``joint_names`` must contain ``joint_name`` (or be empty: the first column is used).
    Velocities are used only when every point has them.

    Raises
    ------
    TrajectoryRejected
        Wrong joint (``INVALID_JOINTS``), points lacking the joint's column.
    """
    idx = joint_column(msg.joint_names, joint_name)
    if idx is None:
        raise TrajectoryRejected(f"trajectory is for joints {list(msg.joint_names)}, not "
                                 f"{joint_name!r}", INVALID_JOINTS)
    try:
        return point_columns(msg.points, idx)
    except IndexError:
        raise TrajectoryRejected(f"trajectory points lack joint index {idx}") from None


def check_points(times: Sequence[float], positions: Sequence[float],
                 velocities: Sequence[float] | None, limits: ReferenceLimits) -> None:
    """Refuse points out of time order, non-finite, beyond the limits (reason names the point).

    Parameters
    ----------
    times : sequence of float
        ``time_from_start`` of each point [s].
    positions, velocities
        [unit], [unit/s]; ``velocities`` may be ``None`` (none given).
    limits : ReferenceLimits

    Raises
    ------
    TrajectoryRejected
        ``INVALID_GOAL`` with the reason.
    """
    if len(times) == 0:
        raise TrajectoryRejected("trajectory has no points")
    if len(positions) != len(times):
        raise TrajectoryRejected(f"{len(times)} points but {len(positions)} positions")
    if velocities is not None and len(velocities) != len(times):
        raise TrajectoryRejected(f"{len(times)} points but {len(velocities)} velocities")
    for i, (t, y) in enumerate(zip(times, positions, strict=True)):
        if not (math.isfinite(t) and math.isfinite(y)):
            raise TrajectoryRejected(f"point {i}: non-finite time or position ({t}, {y})")
        if t < 0.0:
            raise TrajectoryRejected(f"point {i}: negative time_from_start {t} s")
        if i and t <= times[i - 1]:
            raise TrajectoryRejected(
                f"points out of time order: point {i} at {t:.6g} s is not after point {i - 1} "
                f"at {times[i - 1]:.6g} s")
        if not limits.position_min <= y <= limits.position_max:
            raise TrajectoryRejected(
                f"point {i}: position {y:.4g} is outside the range of motion "
                f"[{limits.position_min:.4g}, {limits.position_max:.4g}]")
        if velocities is not None:
            v = velocities[i]
            if not math.isfinite(v):
                raise TrajectoryRejected(f"point {i}: non-finite velocity {v}")
            if abs(v) > limits.max_velocity:
                raise TrajectoryRejected(
                    f"point {i}: velocity {v:.4g}/s exceeds max_velocity "
                    f"{limits.max_velocity:.4g}/s")


def pchip_slopes(times: Sequence[float], positions: Sequence[float], first: float = 0.0,
                 last: float = 0.0) -> list[float]:
    """Monotone (Fritsch–Carlson) slopes for a Hermite spline through the points.

    Interior slopes by the weighted harmonic mean of the module docstring (0 at a local
    extremum, so the spline stays within its neighbouring points); ``first`` and ``last`` at
    the ends [unit/s].
    """
    n = len(times)
    if n == 1:
        return [first]
    h = [times[i + 1] - times[i] for i in range(n - 1)]
    d = [(positions[i + 1] - positions[i]) / h[i] for i in range(n - 1)]
    slopes = [first]
    for i in range(1, n - 1):
        if d[i - 1] * d[i] <= 0.0:
            slopes.append(0.0)
        else:
            w1, w2 = 2.0 * h[i] + h[i - 1], h[i] + 2.0 * h[i - 1]
            slopes.append((w1 + w2) / (w1 / d[i - 1] + w2 / d[i]))
    slopes.append(last)
    return slopes


def plan_from_current(times: Sequence[float], positions: Sequence[float],
                      velocities: Sequence[float] | None, now_s: float,
                      current: tuple[float, float]) -> HermiteTrajectory:
    """Build the trajectory that starts at the current state and follows the planner's points.

    Parameters
    ----------
    times : sequence of float
        Point times relative to the trajectory's start [s], strictly increasing.
    positions, velocities
        Points [unit], [unit/s] (``velocities`` ``None``: monotone slopes, 0 at the end).
    now_s : float
        "Now" relative to the trajectory's start [s]: > 0 if the start is in the past, < 0 if
        it is in the future.
    current : (float, float)
        Current position [unit] and velocity [unit/s] of the joint.

    Returns
    -------
    HermiteTrajectory
        Times relative to the trajectory's start; the first point is the current state at
        ``max(now_s, 0)``.

    Raises
    ------
    TrajectoryRejected
        Every point is at or before now (``OLD_HEADER_TIMESTAMP``).
    """
    y0, v0 = current
    t_start = max(now_s, 0.0)
    if now_s < 0.0:
        v0 = 0.0  # held until the planner's start time
    eps = 1e-6
    keep = [i for i, t in enumerate(times) if t > t_start + eps]
    if not keep:
        raise TrajectoryRejected(
            f"every point is in the past: the last one was due {now_s - times[-1]:.3f} s ago",
            OLD_HEADER_TIMESTAMP)
    t = [t_start] + [float(times[i]) for i in keep]
    y = [float(y0)] + [float(positions[i]) for i in keep]
    if velocities is not None:
        v = [float(v0)] + [float(velocities[i]) for i in keep]
    else:
        v = pchip_slopes(t, y, first=float(v0), last=0.0)
    return HermiteTrajectory(t, y, v)


@dataclass(frozen=True)
class Tolerances:
    r"""Path and goal tolerances (``control_msgs/JointTolerance`` semantics; 0 = not checked).

    Attributes
    ----------
    path
        Largest :math:`|y - y^*|` while the trajectory runs [unit].
    goal
        Largest :math:`|y - y_{end}|` for the goal to count as reached [unit].
    stopped_velocity
        Largest :math:`|\dot y|` for the goal to count as reached [unit/s].
    goal_time
        Time after the trajectory's end within which the goal must be reached [s] (0: wait
        indefinitely, as in ``FollowJointTrajectory.Goal.goal_time_tolerance``).
    """

    path: float = 0.0
    goal: float = 0.0
    stopped_velocity: float = 0.0
    goal_time: float = 0.0

    def __post_init__(self) -> None:
        for name in ("path", "goal", "stopped_velocity", "goal_time"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0.0):
                raise ValueError(f"tolerance {name} must be finite and >= 0, got {value}")


@dataclass(frozen=True)
class Outcome:
    """The result of one trajectory.

    Attributes
    ----------
    code
        ``SUCCESSFUL``, a negative FollowJointTrajectory error code, ``EXECUTING`` or
        ``PREEMPTED``.
    message
        Human-readable reason.
    error
        :math:`|y - y^*|` (path) or :math:`|y - y_{end}|` (goal) at the decision [unit].
    t
        Time of the decision relative to the trajectory's start [s].
    """

    code: int
    message: str
    error: float = math.nan
    t: float = math.nan

    @property
    def name(self) -> str:
        """``succeeded``, ``path_tolerance_violated``, ..."""
        return CODE_NAMES.get(self.code, str(self.code))

    @property
    def done(self) -> bool:
        """Whether this is a final result."""
        return self.code != EXECUTING


class TrajectoryMonitor:
    """Decides the outcome of one running trajectory from the measured joint state.

    Parameters
    ----------
    tolerances : Tolerances
    end_time : float
        Time of the trajectory's last point relative to its start [s].
    final_position : float
        The last point's position [unit].
    """

    def __init__(self, tolerances: Tolerances, end_time: float, final_position: float) -> None:
        self.tol = tolerances
        self.end_time = float(end_time)
        self.final_position = float(final_position)
        self.outcome = Outcome(EXECUTING, "executing")
        self.max_path_error = 0.0

    def update(self, t: float, y: float, v: float, y_ref: float) -> Outcome | None:
        """Feed one measurement; return the final outcome when it is decided (once), else None.

        Parameters
        ----------
        t : float
            Measurement time relative to the trajectory's start [s].
        y, v : float
            Measured position [unit] and velocity [unit/s].
        y_ref : float
            The reference at ``t`` [unit].
        """
        if self.outcome.done:
            return None
        tol = self.tol
        if not (math.isfinite(y) and math.isfinite(v)):
            return self._finish(PATH_TOLERANCE_VIOLATED, "non-finite joint state", math.nan, t)
        err = abs(y - y_ref)
        self.max_path_error = max(self.max_path_error, err)
        if t < self.end_time:
            if tol.path > 0.0 and err > tol.path:
                return self._finish(PATH_TOLERANCE_VIOLATED,
                                    f"path tolerance violated at t = {t:.3f} s: |error| "
                                    f"{err:.4g} > {tol.path:.4g}", err, t)
            return None
        goal_err = abs(y - self.final_position)
        if (tol.goal <= 0.0 or goal_err <= tol.goal) and \
                (tol.stopped_velocity <= 0.0 or abs(v) <= tol.stopped_velocity):
            return self._finish(SUCCESSFUL, f"goal reached at t = {t:.3f} s: |error| "
                                f"{goal_err:.4g}, speed {abs(v):.4g}/s", goal_err, t)
        return self.check_time(t, goal_err, v)

    def check_time(self, t: float, goal_err: float = math.nan, v: float = math.nan
                   ) -> Outcome | None:
        """Fail the goal when ``goal_time`` has passed since the end (also without samples)."""
        if self.outcome.done or self.tol.goal_time <= 0.0:
            return None
        if t > self.end_time + self.tol.goal_time:
            return self._finish(
                GOAL_TOLERANCE_VIOLATED,
                f"goal not reached within goal_time {self.tol.goal_time:.3g} s of the end "
                f"(|error| {goal_err:.4g} vs {self.tol.goal:.4g}, speed {abs(v):.4g}/s vs "
                f"{self.tol.stopped_velocity:.4g}/s)", goal_err, t)
        return None

    def preempt(self, reason: str, t: float = math.nan) -> Outcome | None:
        """End a running trajectory because something replaced it."""
        if self.outcome.done:
            return None
        return self._finish(PREEMPTED, reason, math.nan, t)

    def _finish(self, code: int, message: str, error: float, t: float) -> Outcome:
        self.outcome = Outcome(code, message, error, t)
        return self.outcome
