"""The reference generator without ROS: its states, the windows, external trajectories.

``pam_control.nodes.reference_generator`` owns the ROS side (parameters, topics, services, the
steady-clock window timer, messages) and hands everything else to :class:`ReferenceCore`:
``~/start`` / ``~/stop`` / ``~/realign`` (:meth:`~ReferenceCore.start`, ...), a planner's
``trajectory`` (:meth:`~ReferenceCore.accept`), each ``joint_states`` sample
(:meth:`~ReferenceCore.joint_state`) and each window (:meth:`~ReferenceCore.publish`). What the
core needs from the node is the small :class:`ReferenceIO` interface and a ROS-time clock
(``() -> ns``), so that it runs with stand-ins in tests.

States: ``idle`` (nothing published), ``running`` (the parameter trajectory), ``stopped``
(constant windows at the held position), ``external`` (a planner's trajectory, holding its
last point after the end). Positions are in degrees inside (the controller model's unit), the
windows handed to :meth:`ReferenceIO.publish_window` in radians. Checks and planning:
:mod:`pam_control.core.trajectory_input`; parameters: :mod:`pam_control.core.reference_params`.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from typing import Any, Protocol

import numpy as np

from pam_control.core.reference_params import build_trajectory, limits_deg, tolerances_deg
from pam_control.core.reference_window import StartBlend, grid_floor_ns, sample_trajectory
from pam_control.core.trajectories import Constant
from pam_control.core.trajectory_input import (
    EXECUTING,
    OLD_HEADER_TIMESTAMP,
    PATH_TOLERANCE_VIOLATED,
    PREEMPTED,
    SUCCESSFUL,
    Outcome,
    TrajectoryMonitor,
    TrajectoryRejected,
    check_points,
    decode_points,
    plan_from_current,
)
from pam_control.core.units import RAD_PER_DEG

__all__ = ["NS_PER_S", "ReferenceCore", "ReferenceIO", "outcome_level", "outcome_values",
           "window_offsets"]

NS_PER_S = 1_000_000_000
COST_WINDOW = 500
"""Number of window publishing costs kept for ``/diagnostics``."""


class ReferenceIO(Protocol):
    """What the core asks of its node (levels are ``"OK"``, ``"WARN"``, ``"ERROR"``)."""

    def publish_window(self, t0_ns: int, positions: list[float], velocities: list[float]
                       ) -> None:
        """Publish a window [rad, rad/s] whose ``points[0]`` is at ROS time ``t0_ns``."""

    def publish_outcome(self, out: Outcome) -> None:
        """Publish ``out`` on ``trajectory_status``."""

    def fault(self, key: str, message: str, level: str) -> None:
        """Report a fault to ``/diagnostics`` and the log."""

    def publish_diagnostics(self) -> None:
        """Publish the periodic ``/diagnostics`` status now."""

    def log(self, message: str) -> None:
        """Log an info line."""


def window_offsets(horizon: float, point_spacing: float) -> tuple[int, np.ndarray]:
    """Return the window's point spacing [ns] and point offsets ``i·spacing`` [s] over ``horizon``.

    ``n = floor(horizon / spacing) + 1`` points; the offsets are computed from the integer
    spacing in ns, so that they match the messages' ``time_from_start`` exactly.
    """
    period_ns = round(point_spacing * NS_PER_S)
    n = int(math.floor(horizon / point_spacing + 1e-9)) + 1
    return period_ns, np.arange(n) * (period_ns / NS_PER_S)


def outcome_level(out: Outcome) -> str:
    """Level of a trajectory outcome: OK running or succeeded, WARN preempted, else ERROR."""
    if out.code in (SUCCESSFUL, EXECUTING):
        return "OK"
    return "WARN" if out.code == PREEMPTED else "ERROR"


def outcome_values(out: Outcome, accepted: int) -> list[tuple[str, str]]:
    """``trajectory_status`` key/values of ``out`` (``accepted``: trajectories so far)."""
    return [(k, str(v)) for k, v in (
        ("result", out.name), ("error_code", out.code), ("trajectory", accepted),
        ("error_rad", f"{out.error * RAD_PER_DEG:.6g}"), ("t_s", f"{out.t:.6g}"))]


class ReferenceCore:
    """The reference generator's logic (see the module docstring).

    Parameters
    ----------
    values : dict
        The node's live parameter values (SI, as declared; read at each use).
    io : ReferenceIO
        The node's publishing side.
    clock : callable
        ROS time now [ns].

    Attributes
    ----------
    state : str
        ``idle``, ``running``, ``stopped`` or ``external``.
    limits, tolerances
        Bounds and tolerances in degrees (tolerances follow parameter changes).
    outcome : Outcome or None
        The last outcome reported on ``trajectory_status``.
    """

    def __init__(self, values: dict[str, Any], io: ReferenceIO, clock: Callable[[], int]
                 ) -> None:
        self.values = values
        self._io = io
        self._clock = clock
        self.limits = limits_deg(values)
        self.tolerances = tolerances_deg(values)
        self.period_ns, self.offsets = window_offsets(values["horizon"], values["point_spacing"])
        self.state = "idle"
        self.trajectory: Any = None
        self.origin_ns = 0
        self._monitor: TrajectoryMonitor | None = None
        self.measured: tuple[int, float, float] | None = None  # stamp [ns], deg, deg/s
        self.windows_published = 0
        self.windows_refused = 0
        self.trajectories_accepted = 0
        self.trajectories_rejected = 0
        self.outcome: Outcome | None = None
        self._cost_ns: list[int] = []

    def set_horizon(self) -> None:
        """Recompute the window offsets after a ``horizon`` change."""
        self.period_ns, self.offsets = window_offsets(self.values["horizon"],
                                                      self.values["point_spacing"])

    def set_tolerances(self) -> None:
        """Take the ``tolerance.*`` parameters (they apply to the next trajectory)."""
        self.tolerances = tolerances_deg(self.values)

    # ------------------------------------------------------------------ state
    def position_deg(self, now_ns: int | None = None) -> float | None:
        """Return the reference position [deg] now, or ``None`` when idle."""
        if self.trajectory is None:
            return None
        now = self._clock() if now_ns is None else now_ns
        return float(self.trajectory.position((now - self.origin_ns) / NS_PER_S))

    def _velocity_deg(self, now_ns: int) -> float:
        if self.trajectory is None:
            return 0.0
        return float(self.trajectory.velocity((now_ns - self.origin_ns) / NS_PER_S))

    def measured_deg(self, now_ns: int | None = None) -> float | None:
        """Return the joint angle of the last ``joint_states`` [deg] if fresh, else ``None``."""
        if self.measured is None:
            return None
        now = self._clock() if now_ns is None else now_ns
        if now - self.measured[0] > self.values["joint_state_timeout"] * NS_PER_S:
            return None
        return self.measured[1]

    def _switch(self, traj: Any, origin_ns: int, state: str, reason: str) -> None:
        """Make ``traj`` the reference (ending a supervised external trajectory first)."""
        if self._monitor is not None:
            out = self._monitor.preempt(reason, (origin_ns - self.origin_ns) / NS_PER_S)
            if out is not None:
                self._report(out)
            self._monitor = None
        self.trajectory, self.origin_ns, self.state = traj, origin_ns, state

    def _hold(self, hold_deg: float, state: str, reason: str) -> None:
        self._switch(Constant(hold_deg), self._clock(), state, reason)
        self.publish()

    # ------------------------------------------------------------------ control
    def start(self) -> str:
        """(Re)start the parameter trajectory at t = 0, blending from the joint's angle.

        The blend starts at the measured angle (fresh ``joint_states``), else at the current
        reference, else the trajectory starts as defined. Returns the log line.

        Raises
        ------
        ValueError
            The blended start would break the reference bounds (the reason).
        """
        now = self._clock()
        base = build_trajectory(self.values)
        measured = self.measured_deg(now)
        hold = measured if measured is not None else self.position_deg(now)
        blend = self.values["start_blend"]
        traj = StartBlend(base, hold, blend) if hold is not None else base
        reason = self.limits.check_trajectory(traj, 0.0, max(blend, self.values["horizon"]),
                                              range_from=blend)
        if reason:
            raise ValueError(f"~/start refused: the start from {hold} deg breaks the reference "
                             f"bounds: {reason} [deg] (raise start_blend?)")
        self._switch(traj, now, "running", "preempted by ~/start")
        text = f"started {self.values['trajectory']} at t = 0"
        if hold is not None and blend > 0.0:
            source = "the measured angle" if measured is not None else "the reference"
            text += (f" (blending from {source} {hold * RAD_PER_DEG:.4f} rad over "
                     f"{blend} s)")
        self._io.log(text)
        self.publish()
        return text

    def stop(self) -> str:
        """Hold the current reference position (constant windows); returns the log line."""
        hold = self.position_deg()
        if hold is None:
            raise ValueError("not started: nothing to hold")
        self._hold(hold, "stopped", "preempted by ~/stop")
        text = f"stopped: holding {hold * RAD_PER_DEG:.4f} rad"
        self._io.log(text)
        return text

    def realign(self) -> str:
        """Hold the *measured* angle (for a controller reset: no error left to latch again)."""
        measured = self.measured_deg()
        if measured is None:
            raise ValueError("no fresh joint_states: the joint angle is unknown")
        self._hold(self.limits.clamp(measured), "stopped", "preempted by ~/realign")
        text = f"realigned: holding the measured angle {measured * RAD_PER_DEG:.4f} rad"
        self._io.log(text)
        return text

    # ------------------------------------------------------------------ external input
    def plan_external(self, msg: Any, stamp_ns: int, now_ns: int) -> tuple[Any, int]:
        """Check a planner's trajectory (stamped ``stamp_ns``, 0 = now) and plan it from now.

        Returns
        -------
        (HermiteTrajectory in deg, start time [ns])

        Raises
        ------
        TrajectoryRejected
            With the reason and the FollowJointTrajectory error code.
        """
        times, pos, vel = decode_points(msg, self.values["joint_name"])
        check_points(times, pos, vel, self.limits)
        start = stamp_ns or now_ns
        age = (now_ns - start) / NS_PER_S
        if stamp_ns and self.limits.max_stamp_age > 0.0 and age > self.limits.max_stamp_age:
            raise TrajectoryRejected(
                f"header.stamp is {age:.3f} s old (reference.max_stamp_age "
                f"{self.limits.max_stamp_age} s)", OLD_HEADER_TIMESTAMP)
        y0 = self.measured_deg(now_ns)
        if y0 is None:
            y0 = self.position_deg(now_ns)
        if y0 is None:
            raise TrajectoryRejected("the joint angle is unknown (no fresh joint_states, no "
                                     "reference): cannot start from the current state")
        v0 = self._velocity_deg(now_ns) if self.state != "stopped" else 0.0
        traj = plan_from_current(times, pos, vel, age, (y0, v0))
        first = float(traj.times[1]) if traj.times.size > 1 else 0.0
        reason = self.limits.check_trajectory(traj, float(traj.times[0]), traj.end_time,
                                              range_from=first)
        if reason:
            raise TrajectoryRejected(f"from the current angle {y0:.3f} deg: {reason} [deg]")
        return traj, start

    def accept(self, msg: Any, stamp_ns: int) -> bool:
        """Take a planner's ``trajectory`` (or refuse it: reported); True if accepted."""
        try:
            traj, start = self.plan_external(msg, stamp_ns, self._clock())
        except TrajectoryRejected as exc:
            self.trajectories_rejected += 1
            self._report(Outcome(exc.code, f"refused: {exc}"))
            self._io.fault("trajectory_rejected", f"external trajectory rejected: {exc}", "WARN")
            return False
        self._switch(traj, start, "external", "preempted by a new trajectory")
        self.trajectories_accepted += 1
        self._monitor = TrajectoryMonitor(self.tolerances, traj.end_time,
                                          float(traj.positions[-1]))
        self._report(self._monitor.outcome)
        self._io.log(
            f"external trajectory: {len(msg.points)} points, ends {traj.end_time:.3f} s after "
            f"its start, from the current angle {traj.positions[0] * RAD_PER_DEG:.4f} rad")
        self.publish()
        return True

    def joint_state(self, stamp_ns: int, y: float, v: float) -> None:
        """Take a ``joint_states`` sample (stamp [ns], 0 = now; deg, deg/s) and supervise."""
        stamp = stamp_ns or self._clock()
        self.measured = (stamp, y, v)
        monitor = self._monitor
        if monitor is not None and self.trajectory is not None:
            t = (stamp - self.origin_ns) / NS_PER_S
            out = monitor.update(t, y, v, float(self.trajectory.position(t)))
            if out is not None:
                self._finish(out)

    def _finish(self, out: Outcome) -> None:
        """End a supervised trajectory: report it; a path violation holds the reference."""
        self._monitor = None
        self._report(out)
        if out.code == PATH_TOLERANCE_VIOLATED:
            hold = self.position_deg()
            self._hold(hold if hold is not None else 0.0, "stopped", "")
        if out.code != SUCCESSFUL:
            self._io.fault("trajectory_failed", f"trajectory {out.name}: {out.message}", "ERROR")

    def _report(self, out: Outcome) -> None:
        """Publish ``out`` on ``trajectory_status`` (and log the final ones)."""
        self.outcome = out
        self._io.publish_outcome(out)
        if out.code == SUCCESSFUL:
            self._io.log(f"trajectory {out.name}: {out.message}")
            self._io.publish_diagnostics()

    # ------------------------------------------------------------------ output
    def publish(self) -> None:
        """Publish the window from now (grid-aligned), or refuse it and hold (out of bounds)."""
        if self.trajectory is None:
            return
        t_enter = time.perf_counter_ns()
        now = self._clock()
        if self._monitor is not None:
            out = self._monitor.check_time((now - self.origin_ns) / NS_PER_S)
            if out is not None:
                self._finish(out)
                return
        t0 = grid_floor_ns(now, self.origin_ns, self.period_ns)
        rel = (t0 - self.origin_ns) / NS_PER_S + self.offsets
        pos, vel = sample_trajectory(self.trajectory, rel)
        reason = self.limits.check_samples(rel, pos, vel, range_from=self._range_from())
        if reason:
            self.windows_refused += 1
            self._io.fault("reference_bounds", f"reference window refused, holding: "
                           f"{reason} [deg]", "ERROR")
            self._hold(self.limits.clamp(float(pos[0])), "stopped", f"reference bounds: {reason}")
            return
        self._io.publish_window(t0, (pos * RAD_PER_DEG).tolist(), (vel * RAD_PER_DEG).tolist())
        self.windows_published += 1
        self._cost_ns.append(time.perf_counter_ns() - t_enter)
        del self._cost_ns[:-COST_WINDOW]

    def _range_from(self) -> float:
        """Relative time from which the window's range is checked (way back in is allowed)."""
        traj = self.trajectory
        if isinstance(traj, StartBlend):
            return traj.duration
        times = getattr(traj, "times", None)
        if self.state == "external" and times is not None and len(times) > 1:
            return float(times[1])
        return -math.inf

    def diagnostics(self) -> tuple[str, str, dict[str, Any]]:
        """Return ``(level, message, values)`` of the periodic ``/diagnostics`` status."""
        cost = np.asarray(self._cost_ns, dtype=float)
        out = self.outcome
        values: dict[str, Any] = {
            "state": self.state,
            "trajectory": self.values["trajectory"] if self.state != "external" else "external",
            "t_s": ((self._clock() - self.origin_ns) / NS_PER_S
                    if self.trajectory is not None else math.nan),
            "windows_published": self.windows_published,
            "windows_refused": self.windows_refused,
            "window_points": len(self.offsets),
            "horizon_s": self.values["horizon"],
            "trajectories_accepted": self.trajectories_accepted,
            "trajectories_rejected": self.trajectories_rejected,
            "last_outcome": f"{out.name}: {out.message}" if out else "none",
            "measured_rad": (self.measured[1] * RAD_PER_DEG if self.measured else math.nan),
            "publish_cost_p50_us": float(np.median(cost)) * 1e-3 if cost.size else math.nan,
            "publish_cost_max_us": float(cost.max()) * 1e-3 if cost.size else math.nan,
        }
        if self.state == "idle":
            return "OK", "idle: no reference published (call ~/start)", values
        return "OK", self.state, values
