r"""identify: identify the joint through the graph and write the controller's model.

One ``pressure_command`` (ΔP [Pa], stamped with the sample it answers) per ``joint_states``
sample, event-driven as ``afsmc_controller`` does, through the unchanged ``valve_driver``;
``valve/pressures`` give the regulators' dead time and lag. The run (experiment,
supervision, analysis, outputs) is the pure :class:`pam_control.identify.session.Session`
(parameters :mod:`~pam_control.identify.params`, command line
:mod:`~pam_control.identify.cli`); this module is its ROS shell. ``--fake-rig`` / ``--preset
NAME`` also run fake_hardware, valve_driver and angle_sensor in this process (python-can's
in-process bus needs that). Exit code 0: model written; 1: experiment or model rejected; 2:
start-up error. Details: ``msg_docs/identify.md``.
"""

from __future__ import annotations

import importlib
import math
import signal
import sys
import time
from collections.abc import Sequence
from typing import Any

from rclpy.node import Node
from sensor_msgs.msg import FluidPressure, JointState

from pam_control.identify.cli import DESCRIPTION, parse_args, rig_description, run_offline, usage
from pam_control.identify.params import IDENTIFY_PARAMS, cross_check
from pam_control.identify.session import Session
from pam_control.launcher.config import NODE_CLASSES, RunConfig
from pam_control.nodes.diagnostics import ERROR, LEVELS, Diagnostics
from pam_control.nodes.params import ParameterTable
from pam_control.nodes.qos import QOS_CONTROL, QOS_STREAM, steady_clock

__all__ = ["DESCRIPTION", "Identify", "PARAMS", "fake_rig_nodes", "finish_run", "main"]

PARAMS = IDENTIFY_PARAMS
SUPERVISION_PERIOD = 0.05
"""Period [s] of the check that samples keep arriving."""
FAKE_RIG = ("fake_hardware", "valve_driver", "angle_sensor")


def _stamp_ns(msg: Any) -> int:
    return msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec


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
        self._sub = self.create_subscription(JointState, "joint_states", self._on_sample,
                                             QOS_CONTROL)
        self._psub = None
        if self._params["analysis.use_pressures"]:
            self._psub = self.create_subscription(
                JointState, "valve/pressures",
                lambda m: self.session.pressure(_stamp_ns(m), m.effort), QOS_STREAM)
        self._ssub = self.create_subscription(
            JointState, "valve/setpoints",
            lambda m: self.session.setpoint(_stamp_ns(m), m.effort), QOS_STREAM)
        self._timer = self.create_timer(SUPERVISION_PERIOD, self._supervise,
                                        clock=steady_clock())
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
        dp = s.sample(msg.name, msg.position, _stamp_ns(msg), time.monotonic())
        if dp is None:
            return
        self._msg.header.stamp = msg.header.stamp
        self._msg.fluid_pressure = dp
        self._pub.publish(self._msg)
        self._log_transitions()

    def _log_transitions(self) -> None:
        event = self.session.transition()
        if event is None:
            return
        kind, text = event
        if kind == "fault":
            self._diag.fault("experiment", text, ERROR)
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


# --- the executable ---------------------------------------------------------------------------
_stop: list[int] = []


def _on_signal(signum: int, frame: Any) -> None:
    _stop.append(signum)


def fake_rig_nodes(context: Any, preset: str, seed: int, channel: str,
                    namespace: str | None) -> list[Any]:
    """fake_hardware, valve_driver, angle_sensor on the in-process bus ``channel``.

    Their ROS arguments are the graph launcher's (:meth:`RunConfig.ros_args
    <pam_control.launcher.config.RunConfig.ros_args>`: config files, joint description, CAN
    bus), with the drivers autostarted, the rig's ``seed`` and its ``~/true_state`` off, and
    this node as the valves' one owner (the launcher names the controller).
    """
    cfg = RunConfig(preset=preset, namespace=namespace or "/", can_channel=channel,
                    set_params={"fake_hardware": {"seed": seed, "true_state_period": 0.0},
                                "valve_driver": {"autostart": True, "command_owner": NODE_NAME},
                                "angle_sensor": {"autostart": True}})
    nodes: list[Any] = []
    try:
        for name in FAKE_RIG:
            module, cls = NODE_CLASSES[name]
            node_class = getattr(importlib.import_module(module), cls)
            nodes.append(node_class(context=context, cli_args=cfg.ros_args(name)))
    except BaseException:
        for node in reversed(nodes):
            _destroy(node)
        raise
    return nodes


def _destroy(node: Any) -> None:
    safe = getattr(node, "shutdown_safely", None)
    try:
        if safe is not None:
            safe()
        node.destroy_node()
    except Exception as exc:  # noqa: BLE001 - keep tearing down the rest
        print(f"identify: destroying {node.get_name()} failed: {exc}", file=sys.stderr)


def _spin(executor: Any, context: Any, node: Identify) -> None:
    """Spin until the experiment is over; a signal ramps ΔP out, a second one ends at once."""
    deadline = math.inf
    while context.ok() and not node.finished:
        executor.spin_once(timeout_sec=0.05)
        if _stop and math.isinf(deadline):
            node.request_stop(f"stopped by signal {_stop[0]}: dP ramped to 0")
            deadline = time.monotonic() + node.experiment.cfg.ramp_time + 1.0
        if len(_stop) > 1 or time.monotonic() > deadline:
            break  # second signal, or no samples to ramp on: the drivers' safe state


def main(argv: Sequence[str] | None = None) -> int:
    """Console script ``identify``: run one identification, write the outputs, exit."""
    import rclpy
    from rclpy.context import Context
    from rclpy.signals import SignalHandlerOptions

    from pam_control.nodes.runtime import make_executor

    opts = parse_args(sys.argv[1:] if argv is None else argv)
    if opts.help:
        print(usage())
        return 0
    if opts.unknown:
        print(f"identify: unknown arguments {opts.unknown}\n\n{usage()}", file=sys.stderr)
        return 2
    if opts.offline:
        return run_offline(opts.preset, opts.rig_seed, opts.ros_args[1:])
    context = Context()
    rclpy.init(args=["identify", *opts.ros_args], context=context,
               signal_handler_options=SignalHandlerOptions.NO)
    previous = {s: signal.signal(s, _on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    _stop.clear()
    nodes: list[Any] = []
    node: Identify | None = None
    executor = None
    code = 2
    ns = {"namespace": opts.namespace} if opts.namespace else {}
    try:
        executor = make_executor(opts.executor, context)
        if opts.fake_rig:
            channel = "identify-" + (opts.namespace or "/").strip("/").replace("/", "-")
            nodes = fake_rig_nodes(context, opts.preset, opts.rig_seed, channel, opts.namespace)
        node = Identify(context=context, **ns)
        for n in (*nodes, node):
            executor.add_node(n)
        _spin(executor, context, node)
        code = finish_run(node, nodes, opts.fake_rig, opts.preset, opts.rig_seed)
    except ValueError as exc:  # refused parameters
        print(f"identify: {exc}", file=sys.stderr)
        code = 2
    finally:
        for n in (*reversed(nodes), *([node] if node is not None else [])):
            _destroy(n)  # drivers first: valves safe before anything else
        if executor is not None:
            executor.shutdown()
        rclpy.try_shutdown(context=context)
        for s, h in previous.items():
            signal.signal(s, h)
    return code


def finish_run(node: Identify, drivers: list[Any], fake: bool, preset: str,
               rig_seed: int) -> int:
    """Safe state, analysis, outputs, summary; return the exit code (0 written, 1, 2)."""
    for n in reversed(drivers):  # the analysis takes seconds: release the rig first
        safe = getattr(n, "shutdown_safely", None)
        if safe is not None:
            safe()
    if node.session.start_error:
        return node.session.finish("", 0.0)
    return node.session.finish(*rig_description(fake, preset, rig_seed))


if __name__ == "__main__":
    sys.exit(main())
