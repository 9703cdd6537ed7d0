"""reference_generator: look-ahead windows of the joint reference for the controller.

Every ``1/publish_rate`` s (steady clock) it publishes on ``reference`` a
``trajectory_msgs/JointTrajectory`` window: points every ``point_spacing`` from the publish
time rounded down to the trajectory's grid, over ``horizon``; ``header.stamp`` is the ROS time
of ``points[0]``. The controller interpolates y*(t_k) and y*(t_k + T) at each sample stamp
from it (cubic Hermite), so the reference adds no sample of lag. Trajectories come from
:mod:`pam_control.core.trajectories` (degrees inside; radians on the topic).

A planner's ``trajectory`` (any QoS a ``joint_trajectory_controller`` accepts) is checked,
started from the measured angle (``joint_states``) and supervised against path and goal
tolerances by :mod:`pam_control.core.trajectory_input`; the outcome goes to
``trajectory_status`` and ``/diagnostics``. Every reference, parameter-defined or external,
stays within the ``joint.*`` range of motion and speed and ``reference.max_step``. See
``msg_docs/reference_generator.md``.
"""

from __future__ import annotations

import math
import sys
import time
from typing import Any

import numpy as np
from builtin_interfaces.msg import Duration, Time
from diagnostic_msgs.msg import DiagnosticStatus, KeyValue
from rclpy.node import Node
from rclpy.qos import QoSProfile
from sensor_msgs.msg import JointState
from std_srvs.srv import Trigger
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from pam_control.core.params import ParamSpec
from pam_control.core.reference_params import (
    KINDS,
    build_trajectory,
    check_parameters,
    limits_deg,
    tolerances_deg,
)
from pam_control.core.reference_window import (
    StartBlend,
    grid_floor_ns,
    sample_trajectory,
)
from pam_control.core.trajectories import Constant
from pam_control.core.trajectory_input import (
    EXECUTING,
    INVALID_JOINTS,
    OLD_HEADER_TIMESTAMP,
    PATH_TOLERANCE_VIOLATED,
    PREEMPTED,
    SUCCESSFUL,
    Outcome,
    TrajectoryMonitor,
    TrajectoryRejected,
    check_points,
    plan_from_current,
)
from pam_control.core.units import DEG_PER_RAD, RAD_PER_DEG
from pam_control.nodes.diagnostics import ERROR, OK, WARN, Diagnostics
from pam_control.nodes.params import ParameterTable
from pam_control.nodes.qos import QOS_CONTROL, QOS_LATCHED, QOS_STREAM, stamp_to_ns, steady_clock
from pam_control.nodes.runtime import run_node

NODE_NAME = "reference_generator"
NS_PER_S = 1_000_000_000
QOS_TRAJECTORY = QoSProfile(depth=10)
"""``trajectory`` input: reliable, volatile, keep last 10 (rclpy's default, as the
joint_trajectory_controller subscribes): matches default-QoS *and* transient-local publishers."""

PARAMS: tuple[ParamSpec, ...] = (
    ParamSpec("trajectory", "mixed_sine", "Reference kind (runtime changes of this and the "
              "shape parameters take effect on the next ~/start)", choices=KINDS),
    ParamSpec("amplitude", 20.0 * RAD_PER_DEG, "Amplitude; mixed_sine: of the first "
              "component (the second is 0.64 of it at half the frequency); step/ramp: "
              "final - initial", units="rad", range=(-math.pi, math.pi)),
    ParamSpec("frequency", 0.5, "Frequency (sine, mixed_sine basis, chirp start)",
              units="Hz", range=(1e-6, 50.0)),
    ParamSpec("offset", 0.0, "Offset; step/ramp: initial value; constant: the value",
              units="rad", range=(-math.pi, math.pi)),
    ParamSpec("phase", 0.0, "Phase at t = 0 (sine and chirp only)", units="rad",
              range=(-2.0 * math.pi, 2.0 * math.pi)),
    ParamSpec("frequency_end", 2.0, "Chirp end frequency", units="Hz", range=(0.0, 50.0)),
    ParamSpec("chirp_duration", 10.0, "Chirp sweep time (then steady at frequency_end)",
              units="s", range=(1e-3, 3600.0)),
    ParamSpec("step_time", 1.0, "Step: time of the step after start", units="s",
              range=(0.0, 3600.0)),
    ParamSpec("ramp_rate", 10.0 * RAD_PER_DEG, "Ramp: slope magnitude", units="rad/s",
              range=(1e-6, 100.0)),
    ParamSpec("ramp_start", 1.0, "Ramp: start time after start", units="s",
              range=(0.0, 3600.0)),
    ParamSpec("start_blend", 1.0, "~/start from a held position blends into the trajectory "
              "over this time (smoothstep, position and velocity continuous); 0 = jump",
              units="s", range=(0.0, 60.0)),
    ParamSpec("horizon", 0.5, "Look-ahead of each window (>= 1/publish_rate + "
              "2 sample_period + point_spacing)", units="s", range=(0.01, 10.0)),
    ParamSpec("publish_rate", 5.0, "Window publishing rate (steady clock); each window costs "
              "the executor ~0.2 ms, so it is kept low", units="Hz",
              range=(1.0, 1000.0), read_only=True),
    ParamSpec("point_spacing", 0.025, "Spacing of the window points; the controller "
              "interpolates positions and velocities by cubic Hermite (error < 1e-5 rad at "
              "25 ms for the paper's references)", units="s", range=(0.0005, 0.1),
              read_only=True),
    ParamSpec("sample_period", 0.005, "The loop's sample time T (the controller needs "
              "y*(t_k + T) covered)", units="s", range=(0.0005, 0.1), read_only=True),
    ParamSpec("joint_name", "pam_joint", "Joint name in the windows and in external "
              "trajectories", read_only=True),
    ParamSpec("autostart", True, "Start the trajectory at t = 0 when the node starts "
              "(else wait for ~/start or an external trajectory)", read_only=True),
    ParamSpec("joint_limit", 1.0, "The controller's protective-stop angle |theta| "
              "(config/joint.yaml); the reference's range must lie inside it", units="rad",
              range=(0.01, 2.0 * math.pi), read_only=True),
    ParamSpec("joint.min_position", -0.8, "Range of motion of the reference: lowest angle "
              "(config/joint.yaml; inside +-joint_limit)", units="rad",
              range=(-2.0 * math.pi, 2.0 * math.pi), read_only=True),
    ParamSpec("joint.max_position", 0.8, "Range of motion of the reference: highest angle "
              "(config/joint.yaml)",
              units="rad", range=(-2.0 * math.pi, 2.0 * math.pi), read_only=True),
    ParamSpec("joint.max_velocity", 5.0, "Largest reference speed (config/joint.yaml; mixed sine "
              "peaks at 1.45 rad/s, the default chirp at 4.4 rad/s)", units="rad/s",
              range=(1e-3, 100.0), read_only=True),
    ParamSpec("reference.max_step", 0.0873, "Largest change of the reference over one "
              "sample_period (5 deg; a step trajectory larger than this is refused)",
              units="rad", range=(1e-6, 2.0 * math.pi), read_only=True),
    ParamSpec("reference.max_stamp_age", 1.0, "External trajectories stamped longer ago than "
              "this are refused (0 = no limit; a zero stamp means now)", units="s",
              range=(0.0, 3600.0), read_only=True),
    ParamSpec("joint_state_timeout", 0.1, "A joint_states sample older than this is not the "
              "current angle (then trajectories start from the current reference)", units="s",
              range=(1e-3, 10.0)),
    ParamSpec("tolerance.path", 0.1745, "Path tolerance |theta - theta*| while an external "
              "trajectory runs (0 = unchecked); violated: hold and report", units="rad",
              range=(0.0, 2.0 * math.pi)),
    ParamSpec("tolerance.goal", 0.0175, "Goal tolerance |theta - theta_end| (0 = unchecked)",
              units="rad", range=(0.0, 2.0 * math.pi)),
    ParamSpec("tolerance.stopped_velocity", 0.05, "Largest |dtheta/dt| for the goal to count "
              "as reached (0 = unchecked)", units="rad/s", range=(0.0, 100.0)),
    ParamSpec("tolerance.goal_time", 1.0, "Time after the trajectory's end to reach the goal "
              "(0 = wait indefinitely)", units="s", range=(0.0, 3600.0)),
)

_SHAPE_KEYS = ("trajectory", "amplitude", "frequency", "offset", "phase", "frequency_end",
               "chirp_duration", "step_time", "ramp_rate", "ramp_start")


def decode_points(msg: JointTrajectory, joint_name: str
                  ) -> tuple[list[float], list[float], list[float] | None]:
    """Decode a planner's ``trajectory`` into (times [s], positions [deg], velocities | None).

    ``joint_names`` must contain ``joint_name`` (or be empty: the first column is used).
    Velocities are used only when every point has them.

    Raises
    ------
    TrajectoryRejected
        Wrong joint (``INVALID_JOINTS``), points lacking the joint's column.
    """
    names = list(msg.joint_names)
    if joint_name in names:
        idx = names.index(joint_name)
    elif not names:
        idx = 0
    else:
        raise TrajectoryRejected(f"trajectory is for joints {names}, not {joint_name!r}",
                                 INVALID_JOINTS)
    try:
        times = [p.time_from_start.sec + p.time_from_start.nanosec * 1e-9 for p in msg.points]
        pos = [p.positions[idx] * DEG_PER_RAD for p in msg.points]
        has_vel = bool(msg.points) and all(len(p.velocities) > idx for p in msg.points)
        vel = [p.velocities[idx] * DEG_PER_RAD for p in msg.points] if has_vel else None
    except IndexError:
        raise TrajectoryRejected(f"trajectory points lack joint index {idx}") from None
    return times, pos, vel


def _answer(action: Any, response: Trigger.Response) -> Trigger.Response:
    """Run ``action() -> message`` for a Trigger service; a ValueError is the refusal reason."""
    try:
        response.message = action()
        response.success = True
    except ValueError as exc:
        response.success, response.message = False, str(exc)
    return response


class ReferenceGenerator(Node):
    """Publishes reference windows; ``~/start``, ``~/stop``, ``~/realign``; ``trajectory`` in.

    States: ``idle`` (nothing published: no command from the controller), ``running``
    (the parameter trajectory), ``stopped`` (constant windows at the held position),
    ``external`` (a planner's trajectory, holding its last point after the end).

    Parameters
    ----------
    **kwargs
        Passed to :class:`rclpy.node.Node` (``context``, ``namespace``,
        ``parameter_overrides``, ...).
    """

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(NODE_NAME, **kwargs)
        self.params = ParameterTable(self, PARAMS, cross_check=self._cross_check,
                                     on_change=self._on_params)
        p = self.params
        self._joint = p["joint_name"]
        self._period_ns = round(p["point_spacing"] * NS_PER_S)
        self._clock = self.get_clock()
        self.limits = limits_deg(p.values)
        self.tolerances = tolerances_deg(p.values)
        self.state = "idle"
        self._traj: Any = None
        self._origin_ns = 0
        self._monitor: TrajectoryMonitor | None = None
        self._measured: tuple[int, float, float] | None = None  # stamp [ns], deg, deg/s
        self.windows_published = 0
        self.windows_refused = 0
        self.trajectories_accepted = 0
        self.trajectories_rejected = 0
        self.outcome: Outcome | None = None
        self._cost_ns: list[int] = []
        self._msg = JointTrajectory()
        self._build_message()
        self._pub = self.create_publisher(JointTrajectory, "reference", QOS_STREAM)
        self._status_pub = self.create_publisher(DiagnosticStatus, "trajectory_status",
                                                 QOS_LATCHED)
        self.create_subscription(JointTrajectory, "trajectory", self._on_trajectory,
                                 QOS_TRAJECTORY)
        self.create_subscription(JointState, "joint_states", self._on_joint_state, QOS_CONTROL)
        self.create_service(Trigger, "~/start", self._on_start)
        self.create_service(Trigger, "~/stop", self._on_stop)
        self.create_service(Trigger, "~/realign", self._on_realign)
        self.diagnostics = Diagnostics(self, self._fill_diagnostics, hardware_id=self._joint)
        self._timer = self.create_timer(1.0 / p["publish_rate"], self._publish_window,
                                        clock=steady_clock())
        if p["autostart"]:
            self.start()

    # ------------------------------------------------------------------ parameters
    def _cross_check(self, values: dict[str, Any]) -> str | None:
        return check_parameters(values)

    def _on_params(self, changed: dict[str, Any]) -> None:
        if "horizon" in changed:
            self._build_message()
        if any(k.startswith("tolerance.") for k in changed):
            self.tolerances = tolerances_deg(self.params.values)
            self.get_logger().info("tolerances changed: apply to the next trajectory")
        shape = sorted(k for k in changed if k in _SHAPE_KEYS)
        if shape:
            self.get_logger().info(f"{shape} changed: takes effect on the next ~/start")

    def _build_message(self) -> None:
        """Pre-allocate the window message: point times are fixed offsets i·T."""
        n = int(math.floor(self.params["horizon"] / self.params["point_spacing"] + 1e-9)) + 1
        self._msg.joint_names = [self._joint]
        points = []
        for i in range(n):
            ns = i * self._period_ns
            points.append(JointTrajectoryPoint(
                positions=[0.0], velocities=[0.0],
                time_from_start=Duration(sec=ns // NS_PER_S, nanosec=ns % NS_PER_S)))
        self._msg.points = points
        self._offsets = np.arange(n) * (self._period_ns / NS_PER_S)

    # ------------------------------------------------------------------ state
    def current_position_deg(self, now_ns: int | None = None) -> float | None:
        """Return the reference position [deg] now, or ``None`` when idle."""
        if self._traj is None:
            return None
        now = self._clock.now().nanoseconds if now_ns is None else now_ns
        return float(self._traj.position((now - self._origin_ns) / NS_PER_S))

    def _reference_velocity_deg(self, now_ns: int) -> float:
        if self._traj is None:
            return 0.0
        return float(self._traj.velocity((now_ns - self._origin_ns) / NS_PER_S))

    def measured_deg(self, now_ns: int | None = None) -> float | None:
        """Return the joint angle of the last ``joint_states`` [deg] if fresh, else ``None``."""
        if self._measured is None:
            return None
        now = self._clock.now().nanoseconds if now_ns is None else now_ns
        if now - self._measured[0] > self.params["joint_state_timeout"] * NS_PER_S:
            return None
        return self._measured[1]

    @property
    def origin_ns(self) -> int:
        """ROS time [ns] of the active trajectory's t = 0 (the window grid's origin)."""
        return self._origin_ns

    @property
    def trajectory(self) -> Any:
        """The active trajectory (degrees), or ``None`` when idle."""
        return self._traj

    def _switch(self, traj: Any, origin_ns: int, state: str, reason: str) -> None:
        """Make ``traj`` the reference (ending a supervised external trajectory first)."""
        if self._monitor is not None:
            out = self._monitor.preempt(reason, (origin_ns - self._origin_ns) / NS_PER_S)
            if out is not None:
                self._report(out)
            self._monitor = None
        self._traj, self._origin_ns, self.state = traj, origin_ns, state

    # ------------------------------------------------------------------ control
    def start(self) -> str:
        """(Re)start the parameter trajectory at t = 0, blending from the joint's angle.

        The blend starts at the measured angle (fresh ``joint_states``), else at the current
        reference, else the trajectory starts as defined.

        Raises
        ------
        ValueError
            The blended start would break the reference bounds (the reason).
        """
        now = self._clock.now().nanoseconds
        base = build_trajectory(self.params.values)
        measured = self.measured_deg(now)
        hold = measured if measured is not None else self.current_position_deg(now)
        blend = self.params["start_blend"]
        traj = StartBlend(base, hold, blend) if hold is not None else base
        reason = self.limits.check_trajectory(traj, 0.0, max(blend, self.params["horizon"]),
                                              range_from=blend)
        if reason:
            raise ValueError(f"~/start refused: the start from {hold} deg breaks the reference "
                             f"bounds: {reason} [deg] (raise start_blend?)")
        self._switch(traj, now, "running", "preempted by ~/start")
        text = f"started {self.params['trajectory']} at t = 0"
        if hold is not None and blend > 0.0:
            source = "the measured angle" if measured is not None else "the reference"
            text += (f" (blending from {source} {hold * RAD_PER_DEG:.4f} rad over "
                     f"{blend} s)")
        self.get_logger().info(text)
        self._publish_window()
        return text

    def stop(self) -> str:
        """Hold the current reference position (constant windows)."""
        hold = self.current_position_deg()
        if hold is None:
            raise ValueError("not started: nothing to hold")
        self._hold(hold, "stopped", "preempted by ~/stop")
        text = f"stopped: holding {hold * RAD_PER_DEG:.4f} rad"
        self.get_logger().info(text)
        return text

    def realign(self) -> str:
        """Hold the *measured* angle (for a controller reset: no error left to latch again)."""
        measured = self.measured_deg()
        if measured is None:
            raise ValueError("no fresh joint_states: the joint angle is unknown")
        self._hold(self.limits.clamp(measured), "stopped", "preempted by ~/realign")
        text = f"realigned: holding the measured angle {measured * RAD_PER_DEG:.4f} rad"
        self.get_logger().info(text)
        return text

    def _hold(self, hold_deg: float, state: str, reason: str) -> None:
        self._switch(Constant(hold_deg), self._clock.now().nanoseconds, state, reason)
        self._publish_window()

    def _on_start(self, request: Trigger.Request, response: Trigger.Response
                  ) -> Trigger.Response:
        return _answer(self.start, response)

    def _on_stop(self, request: Trigger.Request, response: Trigger.Response
                 ) -> Trigger.Response:
        return _answer(self.stop, response)

    def _on_realign(self, request: Trigger.Request, response: Trigger.Response
                    ) -> Trigger.Response:
        return _answer(self.realign, response)

    # ------------------------------------------------------------------ external input
    def plan_external(self, msg: JointTrajectory, now_ns: int) -> tuple[Any, int]:
        """Check a planner's trajectory and plan it from the current state.

        Returns
        -------
        (HermiteTrajectory in deg, start time [ns])

        Raises
        ------
        TrajectoryRejected
            With the reason and the FollowJointTrajectory error code.
        """
        times, pos, vel = decode_points(msg, self._joint)
        check_points(times, pos, vel, self.limits)
        stamp = stamp_to_ns(msg.header.stamp)
        start = stamp or now_ns
        age = (now_ns - start) / NS_PER_S
        if stamp and self.limits.max_stamp_age > 0.0 and age > self.limits.max_stamp_age:
            raise TrajectoryRejected(
                f"header.stamp is {age:.3f} s old (reference.max_stamp_age "
                f"{self.limits.max_stamp_age} s)", OLD_HEADER_TIMESTAMP)
        y0 = self.measured_deg(now_ns)
        if y0 is None:
            y0 = self.current_position_deg(now_ns)
        if y0 is None:
            raise TrajectoryRejected("the joint angle is unknown (no fresh joint_states, no "
                                     "reference): cannot start from the current state")
        v0 = self._reference_velocity_deg(now_ns) if self.state != "stopped" else 0.0
        traj = plan_from_current(times, pos, vel, age, (y0, v0))
        first = float(traj.times[1]) if traj.times.size > 1 else 0.0
        reason = self.limits.check_trajectory(traj, float(traj.times[0]), traj.end_time,
                                              range_from=first)
        if reason:
            raise TrajectoryRejected(f"from the current angle {y0:.3f} deg: {reason} [deg]")
        return traj, start

    def _on_trajectory(self, msg: JointTrajectory) -> None:
        now = self._clock.now().nanoseconds
        try:
            traj, start = self.plan_external(msg, now)
        except TrajectoryRejected as exc:
            self.trajectories_rejected += 1
            self._report(Outcome(exc.code, f"refused: {exc}"))
            self.diagnostics.fault("trajectory_rejected", f"external trajectory rejected: {exc}",
                                   level=WARN)
            return
        self._switch(traj, start, "external", "preempted by a new trajectory")
        self.trajectories_accepted += 1
        self._monitor = TrajectoryMonitor(self.tolerances, traj.end_time,
                                          float(traj.positions[-1]))
        self._report(self._monitor.outcome)
        self.get_logger().info(
            f"external trajectory: {len(msg.points)} points, ends {traj.end_time:.3f} s after "
            f"its start, from the current angle {traj.positions[0] * RAD_PER_DEG:.4f} rad")
        self._publish_window()

    def _on_joint_state(self, msg: JointState) -> None:
        names = msg.name
        try:
            idx = names.index(self._joint) if len(names) else 0
            y = msg.position[idx] * DEG_PER_RAD
        except (ValueError, IndexError):
            return
        v = msg.velocity[idx] * DEG_PER_RAD if len(msg.velocity) > idx else 0.0
        stamp = stamp_to_ns(msg.header.stamp) or self._clock.now().nanoseconds
        self._measured = (stamp, y, v)
        monitor = self._monitor
        if monitor is not None and self._traj is not None:
            t = (stamp - self._origin_ns) / NS_PER_S
            out = monitor.update(t, y, v, float(self._traj.position(t)))
            if out is not None:
                self._finish(out)

    def _finish(self, out: Outcome) -> None:
        """End a supervised trajectory: report it; a path violation holds the reference."""
        self._monitor = None
        self._report(out)
        if out.code == PATH_TOLERANCE_VIOLATED:
            hold = self.current_position_deg()
            self._hold(hold if hold is not None else 0.0, "stopped", "")
        if out.code != SUCCESSFUL:
            self.diagnostics.fault("trajectory_failed", f"trajectory {out.name}: {out.message}",
                                   level=ERROR)

    def _report(self, out: Outcome) -> None:
        """Publish ``out`` on ``trajectory_status`` (and log the final ones)."""
        self.outcome = out
        level = OK if out.code in (SUCCESSFUL, EXECUTING) else WARN if out.code == PREEMPTED \
            else ERROR
        status = DiagnosticStatus(level=bytes([level]), name=f"{self.diagnostics.name}/trajectory",
                                  message=f"{out.name}: {out.message}", hardware_id=self._joint)
        status.values = [KeyValue(key=k, value=str(v)) for k, v in (
            ("result", out.name), ("error_code", out.code),
            ("trajectory", self.trajectories_accepted),
            ("error_rad", f"{out.error * RAD_PER_DEG:.6g}"), ("t_s", f"{out.t:.6g}"))]
        self._status_pub.publish(status)
        if out.code == SUCCESSFUL:
            self.get_logger().info(f"trajectory {out.name}: {out.message}")
            self.diagnostics.publish()

    # ------------------------------------------------------------------ output
    def _publish_window(self) -> None:
        if self._traj is None:
            return
        t_enter = time.perf_counter_ns()
        now = self._clock.now().nanoseconds
        if self._monitor is not None:
            out = self._monitor.check_time((now - self._origin_ns) / NS_PER_S)
            if out is not None:
                self._finish(out)
                return
        t0 = grid_floor_ns(now, self._origin_ns, self._period_ns)
        rel = (t0 - self._origin_ns) / NS_PER_S + self._offsets
        pos, vel = sample_trajectory(self._traj, rel)
        reason = self.limits.check_samples(rel, pos, vel, range_from=self._range_from())
        if reason:
            self.windows_refused += 1
            self.diagnostics.fault("reference_bounds", f"reference window refused, holding: "
                                   f"{reason} [deg]", level=ERROR)
            hold = self.limits.clamp(float(pos[0]))
            self._hold(hold, "stopped", f"reference bounds: {reason}")
            return
        pos = (pos * RAD_PER_DEG).tolist()
        vel = (vel * RAD_PER_DEG).tolist()
        msg = self._msg
        msg.header.stamp = Time(sec=t0 // NS_PER_S, nanosec=t0 % NS_PER_S)
        for point, p, v in zip(msg.points, pos, vel, strict=True):
            point.positions[0] = p
            point.velocities[0] = v
        self._pub.publish(msg)
        self.windows_published += 1
        self._cost_ns.append(time.perf_counter_ns() - t_enter)
        del self._cost_ns[:-500]

    def _range_from(self) -> float:
        """Relative time from which the window's range is checked (way back in is allowed)."""
        traj = self._traj
        if isinstance(traj, StartBlend):
            return traj.duration
        times = getattr(traj, "times", None)
        if self.state == "external" and times is not None and len(times) > 1:
            return float(times[1])
        return -math.inf

    def _fill_diagnostics(self) -> tuple[int, str, dict[str, Any]]:
        cost = np.asarray(self._cost_ns, dtype=float)
        out = self.outcome
        values: dict[str, Any] = {
            "state": self.state,
            "trajectory": self.params["trajectory"] if self.state != "external" else "external",
            "t_s": ((self._clock.now().nanoseconds - self._origin_ns) / NS_PER_S
                    if self._traj is not None else math.nan),
            "windows_published": self.windows_published,
            "windows_refused": self.windows_refused,
            "window_points": len(self._msg.points),
            "horizon_s": self.params["horizon"],
            "trajectories_accepted": self.trajectories_accepted,
            "trajectories_rejected": self.trajectories_rejected,
            "last_outcome": f"{out.name}: {out.message}" if out else "none",
            "measured_rad": (self._measured[1] * RAD_PER_DEG if self._measured else math.nan),
            "publish_cost_p50_us": float(np.median(cost)) * 1e-3 if cost.size else math.nan,
            "publish_cost_max_us": float(cost.max()) * 1e-3 if cost.size else math.nan,
        }
        if self.state == "idle":
            return OK, "idle: no reference published (call ~/start)", values
        return OK, self.state, values


def main(argv: list[str] | None = None) -> int:
    """Run the reference_generator node (``--help`` lists the parameters)."""
    return run_node(lambda: ReferenceGenerator(), argv, prog=NODE_NAME,
                    description=__doc__.split("\n\n")[0], specs=PARAMS)


if __name__ == "__main__":
    sys.exit(main())
