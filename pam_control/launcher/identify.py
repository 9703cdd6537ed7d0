"""``identify`` console script: the identify node, alone or with the fake rig's CAN side.

Alone it identifies whatever ``valve_driver`` and ``angle_sensor`` are on the graph (a real
rig); with ``--fake-rig`` / ``--preset NAME`` it also runs fake_hardware, valve_driver and
angle_sensor in this process (python-can's in-process bus connects buses inside one process
only), composed with the graph launcher's arguments. The identify node reads the joint
description ``config/joint.yaml`` (joint name, ``joint.p0``, ``joint.ambient_pressure``) before
the user's ``--ros-args``. ``--offline`` runs the same experiment on the rig model without
ROS. Details: ``msg_docs/identify.md``.
"""

from __future__ import annotations

import importlib
import math
import signal
import sys
import time
from collections.abc import Sequence
from typing import Any

from pam_control.identify.cli import parse_args, rig_description, run_offline, usage
from pam_control.launcher.config import JOINT_FILE, NODE_CLASSES, RunConfig, config_file
from pam_control.nodes.identify import NODE_NAME, Identify

__all__ = ["fake_rig_nodes", "finish_run", "main"]

FAKE_RIG = ("fake_hardware", "angle_sensor", "valve_driver")
"""Created (and autostarted) in this order: the valve driver last, just before the executor
spins (it refreshes the module's setpoints within the RPDO deadline only when spun)."""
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
    joint = ["--ros-args", "--params-file", str(config_file(JOINT_FILE))]  # the user's win
    rclpy.init(args=["identify", *joint, *opts.ros_args], context=context,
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
