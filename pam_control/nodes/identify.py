r"""identify: identify the joint through the graph and write the controller's model.

One ``pressure_command`` (muscle 1's absolute set pressure ambient + P0 + ΔP [Pa], stamped
with the sample it answers) per ``joint_states`` sample, event-driven as ``afsmc_controller``
does, through the unchanged ``valve_driver``; ``valve/applied`` says what it applied and
``valve/muscle_1/pressure``, ``valve/muscle_2/pressure`` give the regulators' dead time and
lag. The run (experiment,
supervision, analysis, outputs) is the pure :class:`pam_control.identify.session.Session`
(parameters :mod:`~pam_control.identify.params`, command line
:mod:`~pam_control.identify.cli`); this module is its ROS shell. The console script, which with
``--fake-rig`` / ``--preset NAME`` also runs fake_hardware, valve_driver and angle_sensor in the
same process (python-can's in-process bus needs that), is :mod:`pam_control.launcher.identify`.
Exit code 0: model written; 1: experiment or model rejected; 2: start-up error. Details:
``msg_docs/identify.md``.
"""

from __future__ import annotations

import time
from typing import Any

from rclpy.node import Node
from sensor_msgs.msg import FluidPressure, JointState

from pam_control.identify.params import IDENTIFY_PARAMS, cross_check
from pam_control.identify.session import Session
from pam_control.nodes.diagnostics import ERROR, LEVELS, WARN, Diagnostics
from pam_control.nodes.params import ParameterTable
from pam_control.nodes.qos import QOS_CONTROL, QOS_STREAM, stamp_to_ns, steady_timer

__all__ = ["Identify", "NODE_NAME", "PARAMS"]

PARAMS = IDENTIFY_PARAMS
SUPERVISION_PERIOD = 0.05
"""Period [s] of the check that samples keep arriving."""


NODE_NAME = "identify"
"""The node's name: with ``--fake-rig`` also the valves' ``command_owner``."""


class Identify(Node):
    """Runs one identification experiment on the graph; see the module docstring.

    ``**kwargs`` go to :class:`rclpy.node.Node` (``context``, ``namespace``,
    ``parameter_overrides``, ``cli_args``). The run is :attr:`session` (its ``experiment``
    is also :attr:`experiment`).
    """

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(NODE_NAME, **kwargs)
        self._params = ParameterTable(self, PARAMS, cross_check)
        self.session = Session(self._params.values, time.monotonic())
        self.experiment = self.session.experiment
        self._msg = FluidPressure()
        self._pub = self.create_publisher(FluidPressure, "pressure_command", QOS_CONTROL)
        # a queue, not only the newest sample: a starved process records every sample late
        # rather than losing it (the commands of late ones are the driver's to drop as stale)
        self._sub = self.create_subscription(JointState, "joint_states", self._on_sample,
                                             QOS_STREAM)
        self._psubs = []
        if self._params["analysis.use_pressures"]:
            self._psubs = [self.create_subscription(
                FluidPressure, f"valve/muscle_{i}/pressure",
                lambda m, i=i: self.session.pressure(
                    stamp_to_ns(m.header.stamp), i, m.fluid_pressure),
                QOS_STREAM) for i in (1, 2)]
        self._ssub = self.create_subscription(
            FluidPressure, "valve/applied",
            lambda m: self.session.applied_command(stamp_to_ns(m.header.stamp), m.fluid_pressure),
            QOS_STREAM)
        self._timer = steady_timer(self, SUPERVISION_PERIOD, self._supervise)
        self._diag = Diagnostics(self, self._fill)

    @property
    def start_error(self) -> str:
        """Why the run could not start (empty if it did or may still)."""
        return self.session.start_error

    def _on_sample(self, msg: JointState) -> None:
        s = self.session
        if s.finished:
            return
        if not s.started:
            if self._pub.get_subscription_count() < 1:
                return  # no valve driver yet: do not start an experiment nobody executes
            if not s.start(self.count_publishers("pressure_command")):
                self._diag.fault("start", s.start_error, ERROR)
                return
            cfg = s.experiment.cfg
            self.get_logger().info(f"valve driver connected: starting ({cfg.duration:g} s "
                                   f"of excitation, envelope +/-{cfg.envelope:.1f} deg)")
        p1_abs = s.sample(msg.name, msg.position, stamp_to_ns(msg.header.stamp), time.monotonic())
        if p1_abs is None:
            return
        self._msg.header.stamp = msg.header.stamp
        self._msg.fluid_pressure = p1_abs
        self._pub.publish(self._msg)
        self._log_transitions()

    def _log_transitions(self) -> None:
        event = self.session.transition()
        if event is None:
            return
        kind, text = event
        if kind == "fault":
            self._diag.fault("experiment", text, ERROR)
        elif kind == "warn":
            self._diag.fault("experiment_restarted", text, WARN)
        else:
            self.get_logger().info(text)

    def _supervise(self) -> None:
        s = self.session
        had_error = s.start_error
        s.supervise(time.monotonic(), self._pub.get_subscription_count(),
                    self.count_publishers("pressure_command"))
        if s.start_error and not had_error:
            self._diag.fault("start", s.start_error, ERROR)
        self._log_transitions()

    def request_stop(self, reason: str) -> None:
        """End the experiment (ΔP ramps to 0 on the next samples)."""
        self.experiment.stop(reason)
        self._log_transitions()

    @property
    def finished(self) -> bool:
        """The experiment is over (ΔP back at 0) or could not start."""
        return self.session.finished

    def _fill(self) -> tuple[int, str, dict[str, Any]]:
        level, message, values = self.session.status()
        return LEVELS[level], message, values
