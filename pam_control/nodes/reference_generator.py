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
stays within the ``joint.*`` range of motion and speed and ``reference.max_step``. All but
ROS is pure: :class:`pam_control.core.reference_core.ReferenceCore` (states, windows,
external trajectories) and :mod:`pam_control.core.reference_params` (the parameter table);
this node owns parameters, topics, services, the timer and the messages. See
``msg_docs/reference_generator.md``.
"""

from __future__ import annotations

import sys
from typing import Any

from builtin_interfaces.msg import Duration, Time
from diagnostic_msgs.msg import DiagnosticStatus, KeyValue
from rclpy.node import Node
from rclpy.qos import QoSProfile
from sensor_msgs.msg import JointState
from std_srvs.srv import Trigger
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from pam_control.core.params import ParamSpec
from pam_control.core.reference_core import (
    NS_PER_S,
    ReferenceCore,
    outcome_level,
    outcome_values,
)
from pam_control.core.reference_params import REFERENCE_PARAMS, SHAPE_KEYS, check_parameters
from pam_control.core.trajectory_input import Outcome
from pam_control.core.units import DEG_PER_RAD
from pam_control.nodes.diagnostics import LEVELS, Diagnostics
from pam_control.nodes.params import ParameterTable
from pam_control.nodes.qos import QOS_CONTROL, QOS_LATCHED, QOS_STREAM, stamp_to_ns, steady_timer
from pam_control.nodes.runtime import run_node

NODE_NAME = "reference_generator"
QOS_TRAJECTORY = QoSProfile(depth=10)
"""``trajectory`` input: reliable, volatile, keep last 10 (rclpy's default, as the
joint_trajectory_controller subscribes): matches default-QoS *and* transient-local publishers."""
PARAMS: tuple[ParamSpec, ...] = REFERENCE_PARAMS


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

    The states and everything but ROS: :class:`~pam_control.core.reference_core.ReferenceCore`
    (``self.core``); this node is its :class:`~pam_control.core.reference_core.ReferenceIO`.

    Parameters
    ----------
    **kwargs
        Passed to :class:`rclpy.node.Node` (``context``, ``namespace``,
        ``parameter_overrides``, ...).
    """

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(NODE_NAME, **kwargs)
        self.params = ParameterTable(self, PARAMS, cross_check=check_parameters,
                                     on_change=self._on_params)
        self._joint = self.params["joint_name"]
        self._clock = self.get_clock()
        self._msg = JointTrajectory()
        self.core = ReferenceCore(self.params.values, self, self._now_ns)
        self._build_message()
        self._pub = self.create_publisher(JointTrajectory, "reference", QOS_STREAM)
        self._status_pub = self.create_publisher(DiagnosticStatus, "trajectory_status",
                                                 QOS_LATCHED)
        self.create_subscription(JointTrajectory, "trajectory", self._on_trajectory,
                                 QOS_TRAJECTORY)
        self.create_subscription(JointState, "joint_states", self._on_joint_state, QOS_CONTROL)
        self.create_service(Trigger, "~/start", lambda _, r: _answer(self.core.start, r))
        self.create_service(Trigger, "~/stop", lambda _, r: _answer(self.core.stop, r))
        self.create_service(Trigger, "~/realign", lambda _, r: _answer(self.core.realign, r))
        self.diagnostics = Diagnostics(self, self._fill_diagnostics, hardware_id=self._joint)
        self._timer = steady_timer(self, 1.0 / self.params["publish_rate"], self.core.publish)
        if self.params["autostart"]:
            self.core.start()

    def _now_ns(self) -> int:
        return self._clock.now().nanoseconds

    # ------------------------------------------------------------------ views of the core
    state = property(lambda self: self.core.state, doc="``idle``, ``running``, ``stopped``, "
                     "``external``.")
    trajectory = property(lambda self: self.core.trajectory,
                          doc="The active trajectory (degrees), or ``None`` when idle.")
    origin_ns = property(lambda self: self.core.origin_ns,
                         doc="ROS time [ns] of the active trajectory's t = 0 (the window grid).")
    outcome = property(lambda self: self.core.outcome,
                       doc="The last outcome on ``trajectory_status``.")
    trajectories_accepted = property(lambda self: self.core.trajectories_accepted)
    trajectories_rejected = property(lambda self: self.core.trajectories_rejected)

    def current_position_deg(self, now_ns: int | None = None) -> float | None:
        """Return the reference position [deg] now, or ``None`` when idle."""
        return self.core.position_deg(now_ns)

    def measured_deg(self, now_ns: int | None = None) -> float | None:
        """Return the angle of the last ``joint_states`` [deg] if fresh, else ``None``."""
        return self.core.measured_deg(now_ns)

    def start(self) -> str:
        """(Re)start the parameter trajectory (:meth:`ReferenceCore.start`)."""
        return self.core.start()

    def stop(self) -> str:
        """Hold the current reference position (:meth:`ReferenceCore.stop`)."""
        return self.core.stop()

    def realign(self) -> str:
        """Hold the measured angle (:meth:`ReferenceCore.realign`)."""
        return self.core.realign()

    # ------------------------------------------------------------------ parameters
    def _on_params(self, changed: dict[str, Any]) -> None:
        if "horizon" in changed:
            self.core.set_horizon()
            self._build_message()
        if any(k.startswith("tolerance.") for k in changed):
            self.core.set_tolerances()
            self.get_logger().info("tolerances changed: apply to the next trajectory")
        shape = sorted(k for k in changed if k in SHAPE_KEYS)
        if shape:
            self.get_logger().info(f"{shape} changed: takes effect on the next ~/start")

    def _build_message(self) -> None:
        """Pre-allocate the window message: point times are fixed offsets i·T."""
        self._msg.joint_names = [self._joint]
        period = self.core.period_ns
        self._msg.points = [JointTrajectoryPoint(
            positions=[0.0], velocities=[0.0],
            time_from_start=Duration(sec=i * period // NS_PER_S, nanosec=i * period % NS_PER_S))
            for i in range(len(self.core.offsets))]

    # ------------------------------------------------------------------ input
    def _on_trajectory(self, msg: JointTrajectory) -> None:
        self.core.accept(msg, stamp_to_ns(msg.header.stamp))

    def _on_joint_state(self, msg: JointState) -> None:
        names = msg.name
        try:
            idx = names.index(self._joint) if len(names) else 0
            y = msg.position[idx] * DEG_PER_RAD
        except (ValueError, IndexError):
            return
        v = msg.velocity[idx] * DEG_PER_RAD if len(msg.velocity) > idx else 0.0
        self.core.joint_state(stamp_to_ns(msg.header.stamp), y, v)

    # ------------------------------------------------------------------ ReferenceIO
    def publish_window(self, t0_ns: int, positions: list[float], velocities: list[float]
                       ) -> None:
        """Fill the pre-allocated window message [rad, rad/s] and publish it on ``reference``."""
        msg = self._msg
        msg.header.stamp = Time(sec=t0_ns // NS_PER_S, nanosec=t0_ns % NS_PER_S)
        for point, p, v in zip(msg.points, positions, velocities, strict=True):
            point.positions[0] = p
            point.velocities[0] = v
        self._pub.publish(msg)

    def publish_outcome(self, out: Outcome) -> None:
        """Publish ``out`` on ``trajectory_status``."""
        status = DiagnosticStatus(level=bytes([LEVELS[outcome_level(out)]]),
                                  name=f"{self.diagnostics.name}/trajectory",
                                  message=f"{out.name}: {out.message}", hardware_id=self._joint)
        status.values = [KeyValue(key=k, value=v)
                         for k, v in outcome_values(out, self.core.trajectories_accepted)]
        self._status_pub.publish(status)

    def fault(self, key: str, message: str, level: str) -> None:
        """Report a fault to ``/diagnostics`` and the log."""
        self.diagnostics.fault(key, message, level=LEVELS[level])

    def publish_diagnostics(self) -> None:
        """Publish the ``/diagnostics`` status now."""
        self.diagnostics.publish()

    def log(self, message: str) -> None:
        """Log an info line."""
        self.get_logger().info(message)

    def _fill_diagnostics(self) -> tuple[int, str, dict[str, Any]]:
        level, message, values = self.core.diagnostics()
        return LEVELS[level], message, values


def main(argv: list[str] | None = None) -> int:
    """Run the reference_generator node (``--help`` lists the parameters)."""
    return run_node(lambda: ReferenceGenerator(), argv, prog=NODE_NAME,
                    description=__doc__.split("\n\n")[0], specs=PARAMS)


if __name__ == "__main__":
    sys.exit(main())
