r"""afsmc_controller: one pressure command per joint sample, from a supervised control loop.

Event-driven: the ``joint_states`` callback is the loop. For the sample :math:`y_k` stamped
:math:`t_k` the pure :class:`~pam_control.core.supervisor.ControlLoop` looks up
:math:`y^*_k = y^*(t_k)` and :math:`y^*_{k+1} = y^*(t_k + T)` in the newest ``reference``
window, supervises the sample (gaps, resynchronisation, re-entry, plausibility, protective
stops) and steps the active mode of the controller registry (:mod:`pam_control.core.registry`;
by default the rig-matched receding-horizon AFSMC, ``mode: afsmc`` is the paper's law; degrees
and kPa); the node publishes :math:`\Delta P_k` on ``pressure_command`` as muscle 1's absolute
set pressure :math:`p_{amb} + P_0 + \Delta P_k` [Pa] (``joint.p0``, ``joint.ambient_pressure``
of ``config/joint.yaml``; the valve driver applies Eq. 1) with the sample's stamp before
anything else. State (``~/state``) and
``/diagnostics`` (1 Hz) follow. See ``msg_docs/afsmc_controller.md``.
"""

from __future__ import annotations

import array
import math
import sys
import time
from typing import Any

from rclpy.node import Node
from sensor_msgs.msg import FluidPressure, JointState
from std_msgs.msg import Float64MultiArray, MultiArrayDimension, MultiArrayLayout, String
from std_srvs.srv import Trigger
from trajectory_msgs.msg import JointTrajectory

from pam_control.core.controller_params import node_params
from pam_control.core.joint import delta_pressure, joint_index, pressure_joint
from pam_control.core.metrics import LatencyRing
from pam_control.core.params import ParamSpec
from pam_control.core.reference_window import WindowStore, window_from_trajectory
from pam_control.core.registry import REGISTRY, JointController, ModeBank, Registry
from pam_control.core.state_layout import MODE_INDEX_STOPPED, fill_state, labels
from pam_control.core.supervisor import (
    SKIP,
    STOP,
    ControlLoop,
    loop_status,
    loop_values,
    supervisor_config,
)
from pam_control.core.units import DEG_PER_RAD, KPA_PER_PA, PA_PER_KPA
from pam_control.nodes.diagnostics import ERROR, LEVELS, WARN, Diagnostics, Throttle
from pam_control.nodes.params import ParameterTable
from pam_control.nodes.qos import QOS_CONTROL, QOS_LATCHED, QOS_STREAM
from pam_control.nodes.runtime import run_node

NODE_NAME = "afsmc_controller"
VALVE_TRACKING = ("tracking", "idle")
"""``valve/state`` values in which the valves follow this node's commands."""

PARAMS: tuple[ParamSpec, ...] = node_params(REGISTRY)
"""Every parameter of the node with the package's registry (``--help``, config test)."""


class AfsmcController(Node):
    """The joint's controller node (I/O, parameters and timing around a ControlLoop).

    Parameters
    ----------
    registry : Registry
        The controller modes (default the package's :data:`REGISTRY`).
    **kwargs
        Passed to :class:`rclpy.node.Node` (``context``, ``namespace``, ``cli_args``,
        ``parameter_overrides``, ...).
    """

    def __init__(self, registry: Registry = REGISTRY, **kwargs: Any) -> None:
        super().__init__(NODE_NAME, **kwargs)
        self.registry = registry
        self._bank = ModeBank(registry)
        self.params = ParameterTable(self, node_params(registry),
                                     cross_check=self._cross_check, on_change=self._on_params)
        p = self.params.values
        self._joint = p["joint_name"]
        self._pressures = pressure_joint(p)  # joint.p0, joint.ambient_pressure (read-only)
        self._p1_at_zero = self._pressures.ambient_pressure + self._pressures.p0
        self._period_ns = round(p["sample_period"] * 1e9)
        self._windows = WindowStore(depth=3)
        self.loop = ControlLoop(self._bank.build_all(p, p["mode"]), supervisor_config(p),
                                self._windows)
        controllers = self.loop.controller.controllers
        self._io = {"wrong_joint": 0, "references": 0, "reference_rejected": 0}
        self._joints_seen: list[str] = []
        self._reported: dict[str, int] = {}
        self._latency = LatencyRing(p["stats_window"])
        self._cost = LatencyRing(p["stats_window"])
        self._last_rx = math.nan
        self._throttle = Throttle(1.0)
        self._clock = self.get_clock()
        n_rules = max((len(getattr(c, "D", ())) for c in controllers.values()
                       if getattr(c, "adaptive", False)), default=0)
        self._cmd = FluidPressure()
        self._state_msg = Float64MultiArray(layout=MultiArrayLayout(dim=[MultiArrayDimension(
            label=",".join(labels(n_rules)), size=len(labels(n_rules)),
            stride=len(labels(n_rules)))]))
        self._state_msg.data = array.array("d", [math.nan] * len(labels(n_rules)))
        self._state = self._state_msg.data  # the setter copies; fill the message's own
        self._cmd_pub = self.create_publisher(FluidPressure, "pressure_command", QOS_CONTROL)
        self._state_pub = self.create_publisher(Float64MultiArray, "~/state", QOS_STREAM)
        self.create_subscription(JointTrajectory, "reference", self._on_reference, QOS_STREAM)
        self.create_subscription(JointState, "joint_states", self._on_joint_state, QOS_CONTROL)
        self._valve_state = "unknown"
        self._valve_tracking = True
        self._valve_rx = math.nan
        self.create_subscription(String, "valve/state", self._on_valve_state, QOS_LATCHED)
        self.create_subscription(FluidPressure, "valve/applied", self._on_applied, QOS_STREAM)
        self.create_service(Trigger, "~/reset", self._on_reset)
        self.diagnostics = Diagnostics(self, self._fill_diagnostics, hardware_id=self._joint)

    # ------------------------------------------------------------------ parameters
    def _cross_check(self, values: dict[str, Any]) -> str | None:
        try:
            supervisor_config(values)
        except ValueError as exc:
            return str(exc)
        if getattr(self, "loop", None) is None:
            return None
        return self._bank.validate(self.params.values, values)

    def _on_params(self, changed: dict[str, Any]) -> None:
        values = self.params.values
        rebuilt = self._bank.apply(self.loop.controller, changed, values)
        if "mode" in changed:
            self.get_logger().info(f"mode -> {values['mode']} (bumpless)")
        if rebuilt:
            self.get_logger().info(f"controller parameters changed: {sorted(changed)}")
        self.loop.configure(supervisor_config(values))

    # -------------------------------------------------------------------- hot path
    def _on_joint_state(self, msg: JointState) -> None:
        t_enter = time.perf_counter_ns()
        idx = joint_index(msg.name, len(msg.position), self._joint)
        if idx is None:
            self._io["wrong_joint"] += 1
            self._joints_seen = list(msg.name)
            return
        stamp = msg.header.stamp
        t_ns = stamp.sec * 1_000_000_000 + stamp.nanosec
        y_rad = msg.position[idx]
        self._last_rx = time.monotonic()
        tick = self.loop.step(t_ns, y_rad * DEG_PER_RAD)
        if tick.kind != SKIP:
            cmd = self._cmd
            cmd.header.stamp = stamp
            cmd.fluid_pressure = self._p1_at_zero + tick.u * PA_PER_KPA  # command_pressure
            self._cmd_pub.publish(cmd)
            latency = self._clock.now().nanoseconds - t_ns
            self._cost.add(time.perf_counter_ns() - t_enter)
            self._latency.add(latency)
        if tick.fault is not None:
            self._report(tick.fault, tick.message)
        if tick.kind != SKIP and self._state_pub.get_subscription_count():
            stopped = tick.kind == STOP
            core = self.loop.controller
            fill_state(self._state, t_ns, tick.y_ref if not stopped else math.nan,
                       y_rad * DEG_PER_RAD, None if stopped else core.active, tick.u,
                       latency, MODE_INDEX_STOPPED if stopped else self.registry.index(core.mode))
            self._state_pub.publish(self._state_msg)

    def _report(self, key: str, message: str) -> None:
        """Log and publish a fault at once; a per-sample fault at most once a second."""
        if key == "protective_stop" or self._throttle(key):
            level = ERROR if key in ("protective_stop", "nonfinite") else WARN
            self.diagnostics.fault(key, message, level=level)

    # ------------------------------------------------------------------ other I/O
    def _on_valve_state(self, msg: String) -> None:
        """Track the valve driver's state: anything but tracking means it holds or ramps."""
        self._valve_state = msg.data
        self._valve_rx = time.monotonic()
        self._valve_tracking = msg.data.split(":", 1)[0] in VALVE_TRACKING
        if self._valve_tracking:
            self.loop.valve_feedback(math.nan, tracking=True)

    def _on_applied(self, msg: FluidPressure) -> None:
        """Take what the valves applied (P1 absolute [Pa]); while not tracking, go on from it."""
        self._valve_rx = time.monotonic()
        if not self._valve_tracking:
            self.loop.valve_feedback(delta_pressure(msg.fluid_pressure, self._pressures)
                                     * KPA_PER_PA, tracking=False)

    def _on_reference(self, msg: JointTrajectory) -> None:
        try:
            window = window_from_trajectory(msg, self._joint)
        except ValueError as exc:
            self._io["reference_rejected"] += 1
            self.diagnostics.fault("reference_rejected", f"reference window rejected: {exc}",
                                   level=WARN)
            return
        self._windows.add(window)
        self._io["references"] += 1

    def _on_reset(self, request: Trigger.Request, response: Trigger.Response
                  ) -> Trigger.Response:
        if not self.loop.stopped:
            response.success = True
            response.message = "no protective stop latched; nothing to reset"
            return response
        refused = self.loop.reset_stop()
        response.success = refused is None
        if refused is not None:
            response.message = f"refused: {refused}"
            self.get_logger().warning(response.message)
            return response
        self.diagnostics.clear_last_fault()
        response.message = (f"protective stop cleared at |theta| = "
                            f"{abs(self.loop.last_y) / DEG_PER_RAD:.4f} rad; the loop re-enters "
                            f"from the measured angle in mode {self.loop.controller.mode}")
        self.get_logger().info(response.message)
        return response

    # ---------------------------------------------------------------- statistics
    @property
    def counters(self) -> dict[str, int]:
        """Loop and I/O event counters."""
        return {**self.loop.counters, **self._io}

    @property
    def protective_stop(self) -> bool:
        """Whether the protective stop is latched."""
        return self.loop.stopped

    @property
    def core(self) -> JointController:
        """The control core (for tests and tools; do not step it from outside)."""
        return self.loop.controller

    def latency_samples_ns(self) -> Any:
        """Recent sample->command latencies [ns] (ROS now after publish - sample stamp)."""
        return self._latency.values()

    def _fill_diagnostics(self) -> tuple[int, str, dict[str, Any]]:
        c = self.counters
        since = {k: v - self._reported.get(k, 0) for k, v in c.items()}
        self._reported = c
        lat = self._latency.stats(1e-6)
        values = {**loop_values(self.loop, c, lat, self._cost.stats(1e-3)),
                  "valve_state": self._valve_state}
        level, message = loop_status(
            self.loop, since, sample_age=time.monotonic() - self._last_rx,
            sample_timeout=self.params["sample_timeout"], latency_p99_ms=lat["p99"],
            latency_warn_ms=self.params["latency_warn"] * 1e3, joint=self._joint,
            joints_seen=self._joints_seen, valve_age=time.monotonic() - self._valve_rx,
            valve_state=self._valve_state)
        return LEVELS[level], message, values


def main(argv: list[str] | None = None) -> int:
    """Run the afsmc_controller node (``--help`` lists the parameters)."""
    return run_node(lambda: AfsmcController(), argv, prog=NODE_NAME,
                    description=__doc__.split("\n\n")[0], specs=PARAMS)


if __name__ == "__main__":
    sys.exit(main())
