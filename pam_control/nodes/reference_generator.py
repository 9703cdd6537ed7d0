"""reference_generator: look-ahead windows of the joint reference for the controller.

Every ``1/publish_rate`` s (steady clock) it publishes on ``reference`` a
``trajectory_msgs/JointTrajectory`` window: points every ``point_spacing`` from the publish
time rounded down to the trajectory's grid, over ``horizon``; ``header.stamp`` is the ROS time
of ``points[0]``. The controller interpolates y*(t_k) and y*(t_k + T) at each sample stamp
from it (cubic Hermite), so the reference adds no sample of lag. Trajectories come from
:mod:`pam_control.core.trajectories` (degrees inside; radians on the topic). See
``msg_docs/reference_generator.md``.
"""

from __future__ import annotations

import math
import sys
import time
from typing import Any

import numpy as np
from builtin_interfaces.msg import Duration, Time
from rclpy.node import Node
from std_srvs.srv import Trigger
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from pam_control.core.params import ParamSpec
from pam_control.core.reference_window import (
    HermiteTrajectory,
    StartBlend,
    grid_floor_ns,
    sample_trajectory,
)
from pam_control.core.trajectories import (
    MIXED_SINE_A1_DEG,
    Constant,
    SampledTrajectory,
    make_trajectory,
)
from pam_control.core.units import DEG_PER_RAD, RAD_PER_DEG
from pam_control.nodes.diagnostics import OK, WARN, Diagnostics
from pam_control.nodes.params import ParameterTable
from pam_control.nodes.qos import QOS_LATCHED, QOS_STREAM, stamp_to_ns, steady_clock
from pam_control.nodes.runtime import run_node

NODE_NAME = "reference_generator"
KINDS: tuple[str, ...] = ("sine", "mixed_sine", "step", "ramp", "chirp", "constant")
NS_PER_S = 1_000_000_000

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
)

_SHAPE_KEYS = ("trajectory", "amplitude", "frequency", "offset", "phase", "frequency_end",
               "chirp_duration", "step_time", "ramp_rate", "ramp_start")


def build_trajectory(values: dict[str, Any]) -> Any:
    """Build the parameter-defined trajectory, in degrees (the core's units).

    Parameters
    ----------
    values : dict
        Parameter values by name (angles in rad, as declared).

    Returns
    -------
    TrajectoryBase
        From :func:`pam_control.core.trajectories.make_trajectory`.

    Raises
    ------
    ValueError
        Invalid combination (e.g. a non-positive frequency); the message names it.
    """
    kind = values["trajectory"]
    amp = values["amplitude"] * DEG_PER_RAD
    off = values["offset"] * DEG_PER_RAD
    if kind == "sine":
        return make_trajectory("sine", amplitude=amp, frequency=values["frequency"],
                               offset=off, phase=values["phase"])
    if kind == "mixed_sine":
        return make_trajectory("mixed_sine", frequency=values["frequency"],
                               scale=amp / MIXED_SINE_A1_DEG, offset=off)
    if kind == "step":
        return make_trajectory("step", final=off + amp, initial=off,
                               t_step=values["step_time"])
    if kind == "ramp":
        return make_trajectory("ramp", final=off + amp, initial=off,
                               rate=values["ramp_rate"] * DEG_PER_RAD,
                               t_start=values["ramp_start"])
    if kind == "chirp":
        return make_trajectory("chirp", amplitude=amp, f0=values["frequency"],
                               f1=values["frequency_end"], duration=values["chirp_duration"],
                               offset=off, phase=values["phase"])
    if kind == "constant":
        return make_trajectory("constant", value=off)
    raise ValueError(f"trajectory must be one of {list(KINDS)}, got {kind!r}")


def decode_external(msg: JointTrajectory, joint_name: str, now_ns: int) -> tuple[Any, int]:
    """Decode a planner's ``trajectory`` message into (trajectory in deg, start time [ns]).

    ``header.stamp`` is the start (zero: ``now_ns``); point ``i`` is at its
    ``time_from_start``. With velocities on every point the trajectory is a cubic Hermite
    spline through the points, otherwise piecewise linear; it holds the first point before
    and the last point after them.

    Raises
    ------
    ValueError
        Wrong joint, no points, non-finite or non-increasing times (the reason).
    """
    names = list(msg.joint_names)
    if joint_name in names:
        idx = names.index(joint_name)
    elif not names:
        idx = 0
    else:
        raise ValueError(f"trajectory is for joints {names}, not {joint_name!r}")
    if not msg.points:
        raise ValueError("trajectory has no points")
    start = stamp_to_ns(msg.header.stamp) or now_ns
    try:
        times = [p.time_from_start.sec + p.time_from_start.nanosec * 1e-9 for p in msg.points]
        pos = [p.positions[idx] * DEG_PER_RAD for p in msg.points]
        has_vel = all(len(p.velocities) > idx for p in msg.points)
        vel = [p.velocities[idx] * DEG_PER_RAD for p in msg.points] if has_vel else []
    except IndexError:
        raise ValueError(f"trajectory points lack joint index {idx}") from None
    if has_vel:
        return HermiteTrajectory(times, pos, vel), start
    return SampledTrajectory(times, pos), start


def _answer(action: Any, response: Trigger.Response) -> Trigger.Response:
    """Run ``action() -> message`` for a Trigger service; a ValueError is the refusal reason."""
    try:
        response.message = action()
        response.success = True
    except ValueError as exc:
        response.success, response.message = False, str(exc)
    return response


class ReferenceGenerator(Node):
    """Publishes reference windows; ``~/start``, ``~/stop``; external ``trajectory`` input.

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
        self.state = "idle"
        self._traj: Any = None
        self._origin_ns = 0
        self.windows_published = 0
        self.trajectories_accepted = 0
        self.trajectories_rejected = 0
        self._cost_ns: list[int] = []
        self._msg = JointTrajectory()
        self._build_message()
        self._pub = self.create_publisher(JointTrajectory, "reference", QOS_STREAM)
        self.create_subscription(JointTrajectory, "trajectory", self._on_trajectory,
                                 QOS_LATCHED)
        self.create_service(Trigger, "~/start", self._on_start)
        self.create_service(Trigger, "~/stop", self._on_stop)
        self.diagnostics = Diagnostics(self, self._fill_diagnostics, hardware_id=self._joint)
        self._timer = self.create_timer(1.0 / p["publish_rate"], self._publish_window,
                                        clock=steady_clock())
        if p["autostart"]:
            self.start()

    # ------------------------------------------------------------------ parameters
    def _cross_check(self, values: dict[str, Any]) -> str | None:
        minimum = (1.0 / values["publish_rate"] + 2.0 * values["sample_period"]
                   + values["point_spacing"])
        if values["horizon"] < minimum - 1e-12:
            return (f"horizon ({values['horizon']} s) must be >= 1/publish_rate + "
                    f"2 sample_period + point_spacing = {minimum:.4f} s, or windows stop "
                    "covering t_k + T")
        try:
            build_trajectory(values)
        except ValueError as exc:
            return str(exc)
        return None

    def _on_params(self, changed: dict[str, Any]) -> None:
        if "horizon" in changed:
            self._build_message()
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

    # ------------------------------------------------------------------ control
    def current_position_deg(self, now_ns: int | None = None) -> float | None:
        """Return the reference position [deg] now, or ``None`` when idle."""
        if self._traj is None:
            return None
        now = self._clock.now().nanoseconds if now_ns is None else now_ns
        return float(self._traj.position((now - self._origin_ns) / NS_PER_S))

    @property
    def origin_ns(self) -> int:
        """ROS time [ns] of the active trajectory's t = 0 (the window grid's origin)."""
        return self._origin_ns

    @property
    def trajectory(self) -> Any:
        """The active trajectory (degrees), or ``None`` when idle."""
        return self._traj

    def start(self) -> str:
        """(Re)start the parameter trajectory at t = 0, blending from a held position."""
        now = self._clock.now().nanoseconds
        base = build_trajectory(self.params.values)
        hold = self.current_position_deg(now)
        blend = self.params["start_blend"]
        self._traj = StartBlend(base, hold, blend) if hold is not None else base
        self._origin_ns = now
        self.state = "running"
        text = f"started {self.params['trajectory']} at t = 0"
        if hold is not None and blend > 0.0:
            text += f" (blending from {hold * RAD_PER_DEG:.4f} rad over {blend} s)"
        self.get_logger().info(text)
        self._publish_window()
        return text

    def stop(self) -> str:
        """Hold the current reference position (constant windows)."""
        hold = self.current_position_deg()
        if hold is None:
            raise ValueError("not started: nothing to hold")
        self._traj = Constant(hold)
        self.state = "stopped"
        text = f"stopped: holding {hold * RAD_PER_DEG:.4f} rad"
        self.get_logger().info(text)
        self._publish_window()
        return text

    def _on_start(self, request: Trigger.Request, response: Trigger.Response
                  ) -> Trigger.Response:
        return _answer(self.start, response)

    def _on_stop(self, request: Trigger.Request, response: Trigger.Response
                 ) -> Trigger.Response:
        return _answer(self.stop, response)

    def _on_trajectory(self, msg: JointTrajectory) -> None:
        try:
            traj, start = decode_external(msg, self._joint, self._clock.now().nanoseconds)
        except ValueError as exc:
            self.trajectories_rejected += 1
            self.diagnostics.fault("trajectory_rejected", f"external trajectory rejected: {exc}",
                                   level=WARN)
            return
        self._traj = traj
        self._origin_ns = start
        self.state = "external"
        self.trajectories_accepted += 1
        self.get_logger().info(f"external trajectory: {len(msg.points)} points, "
                               f"{traj.end_time:.3f} s")
        self._publish_window()

    # ------------------------------------------------------------------ output
    def _publish_window(self) -> None:
        if self._traj is None:
            return
        t_enter = time.perf_counter_ns()
        now = self._clock.now().nanoseconds
        t0 = grid_floor_ns(now, self._origin_ns, self._period_ns)
        rel = (t0 - self._origin_ns) / NS_PER_S + self._offsets
        pos, vel = sample_trajectory(self._traj, rel)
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

    def _fill_diagnostics(self) -> tuple[int, str, dict[str, Any]]:
        cost = np.asarray(self._cost_ns, dtype=float)
        values: dict[str, Any] = {
            "state": self.state,
            "trajectory": self.params["trajectory"] if self.state != "external" else "external",
            "t_s": ((self._clock.now().nanoseconds - self._origin_ns) / NS_PER_S
                    if self._traj is not None else math.nan),
            "windows_published": self.windows_published,
            "window_points": len(self._msg.points),
            "horizon_s": self.params["horizon"],
            "trajectories_accepted": self.trajectories_accepted,
            "trajectories_rejected": self.trajectories_rejected,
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
