"""Executors and the body of every node's console script (``--help``, spin, safe exit)."""

from __future__ import annotations

import sys
from collections.abc import Callable, Sequence
from typing import Any

import rclpy
from rclpy.exceptions import ParameterException
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node

from pam_control.core.params import ParamSpec, describe_specs


def _print_help(prog: str, description: str, specs: Sequence[ParamSpec]) -> None:
    print(f"usage: {prog} [--executor events|single] [--ros-args ...]\n\n{description}\n")
    print("ROS arguments: -r __ns:=/pam (namespace), --params-file config/pam_joint.yaml,")
    print("  -p name:=value (one parameter).\n\nParameters:")
    print(describe_specs(specs))


EXECUTORS = ("events", "single")


def make_executor(kind: str = "events", context: Any = None) -> Any:
    """Create an executor for the hot path.

    ``events``: rclpy's EventsExecutor (measured 0.13 ms p50 sample->valve in one process,
    against 0.52 ms for the SingleThreadedExecutor); ``single``: SingleThreadedExecutor.
    Spin either with :func:`spin_while_ok` (a bounded ``spin_once`` loop: ``EventsExecutor.spin``
    was seen busy-looping without delivering here).
    """
    if kind not in EXECUTORS:
        raise ValueError(f"executor must be one of {list(EXECUTORS)}, got {kind!r}")
    if kind == "events":
        try:
            from rclpy.experimental import EventsExecutor
        except ImportError:  # Humble: no EventsExecutor
            import logging

            logging.getLogger("pam_control").warning(
                "rclpy has no EventsExecutor (ROS 2 Humble?): using the SingleThreadedExecutor")
            return SingleThreadedExecutor(context=context)
        return EventsExecutor(context=context)
    return SingleThreadedExecutor(context=context)


def spin_while_ok(executor: Any, context: Any, until: Callable[[], bool] | None = None,
                  period: float = 0.05) -> None:
    """Spin until the context shuts down (Ctrl-C, SIGTERM) or ``until()`` becomes true."""
    while context.ok() and (until is None or not until()):
        try:
            executor.spin_once(timeout_sec=period)
        except RuntimeError:
            if context.ok():
                raise
            return  # the EventsExecutor can fail converting a callback while shutting down


def pop_option(args: list[str], name: str, default: str) -> str:
    """Remove ``name VALUE`` (before any ``--ros-args``) from ``args`` and return VALUE."""
    end = args.index("--ros-args") if "--ros-args" in args else len(args)
    if name in args[:end]:
        i = args.index(name)
        if i + 1 >= end:
            raise SystemExit(f"{name} needs a value")
        value = args[i + 1]
        del args[i:i + 2]
        return value
    return default


def run_node(
    make_node: Callable[[], Node],
    argv: Sequence[str] | None,
    *,
    prog: str,
    description: str,
    specs: Sequence[ParamSpec] = (),
) -> int:
    """Body of a node's console script.

    ``--help`` prints the parameters and exits 0 without starting ROS. ``--executor
    events|single`` chooses the executor (default ``events``, or ``$PAM_EXECUTOR``). The node is
    spun until Ctrl-C, SIGTERM or an external shutdown; in every case the node's
    ``shutdown_safely()`` (if it has one) runs before the node is destroyed, so actuators reach
    their safe state even when the ROS context is already gone.
    """
    import os

    args = list(sys.argv[1:] if argv is None else argv)
    ros_start = args.index("--ros-args") if "--ros-args" in args else len(args)
    if "-h" in args[:ros_start] or "--help" in args[:ros_start]:
        _print_help(prog, description, specs)
        return 0
    kind = pop_option(args, "--executor", os.environ.get("PAM_EXECUTOR", "events"))
    die_with_parent(os.environ.get("PAM_PARENT_PID"))
    rclpy.init(args=[prog, *args])
    context = rclpy.get_default_context()
    node: Node | None = None
    code = 0
    try:
        executor = make_executor(kind, context)
        node = make_node()
        executor.add_node(node)
        spin_while_ok(executor, context)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except Exception as exc:  # noqa: BLE001 - start-up errors end with a reason, not a trace
        if not is_startup_error(exc):
            raise
        print(f"{prog}: {exc}", file=sys.stderr)
        code = 2
    finally:
        if node is not None:
            safe = getattr(node, "shutdown_safely", None)
            if safe is not None:
                safe()
            node.destroy_node()
        rclpy.try_shutdown()
    return code


def die_with_parent(parent_pid: str | None) -> None:
    """Get SIGTERM when the parent ``parent_pid`` dies (Linux ``PR_SET_PDEATHSIG``).

    bringup starts its child nodes in sessions of their own (a terminal's Ctrl-C reaches
    bringup only, which stops them in order) and names itself in ``PAM_PARENT_PID``: without
    this a SIGKILLed bringup would leave them running. Armed here, after ``exec``, rather than
    in a ``preexec_fn`` of the multi-threaded parent. SIGTERM then ends the node through its
    normal shutdown path.
    """
    if not parent_pid or not sys.platform.startswith("linux"):
        return
    import ctypes
    import os
    import signal

    pr_set_pdeathsig = 1
    ctypes.CDLL(None, use_errno=True).prctl(pr_set_pdeathsig, signal.SIGTERM)
    if os.getppid() != int(parent_pid):  # the parent died before prctl took effect
        os.kill(os.getpid(), signal.SIGTERM)


def is_startup_error(exc: BaseException) -> bool:
    """Whether ``exc`` is a configuration fault (refused parameter, CAN bus not available)."""
    if isinstance(exc, (ValueError, ParameterException)):
        return True
    bus = sys.modules.get("pam_control.canbus.bus")  # only set if a node opened a bus
    return bus is not None and isinstance(exc, bus.CanBusError)
