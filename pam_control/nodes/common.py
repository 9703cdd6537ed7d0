"""Shared plumbing of the pam_control nodes: parameters, diagnostics, QoS and ``main``.

Every node declares its parameters from a table of :class:`ParamSpec` (description, range,
choices, a validation function), so that the defaults pass the same checks as later changes,
ranges show up in ``ros2 param describe`` and a refused change returns a reason and keeps the
old value. :class:`Diagnostics` publishes one ``diagnostic_msgs/DiagnosticStatus`` per node on
``/diagnostics`` at 1 Hz and immediately when a fault is raised. :func:`run_node` is the body of
every console script: ``--help``, rclpy init, executor, Ctrl-C/SIGTERM and a safe exit.
"""

from __future__ import annotations

import array
import math
import sys
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rcl_interfaces.msg import (
    FloatingPointRange,
    IntegerRange,
    ParameterDescriptor,
    SetParametersResult,
)
from rclpy.clock import Clock, ClockType
from rclpy.exceptions import ParameterException
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.lifecycle import LifecycleNode, LifecycleState, TransitionCallbackReturn
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import (
    DurabilityPolicy,
    HistoryPolicy,
    QoSProfile,
    ReliabilityPolicy,
)

if TYPE_CHECKING:
    import can

    from pam_control.canbus.codec import CanConfig

#: Hot-path topics (joint_states, pressure_command): the newest sample is all that matters.
QOS_CONTROL = QoSProfile(
    history=HistoryPolicy.KEEP_LAST, depth=1, reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
)
#: Reference windows and state topics: a few samples of slack for slower subscribers.
QOS_STREAM = QoSProfile(
    history=HistoryPolicy.KEEP_LAST, depth=10, reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
)
#: Trajectories from a planner: the last one is kept for late joiners.
QOS_LATCHED = QoSProfile(
    history=HistoryPolicy.KEEP_LAST, depth=1, reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.TRANSIENT_LOCAL,
)

STEADY = ClockType.STEADY_TIME


def steady_clock() -> Clock:
    """Return the steady clock that times the 200 Hz loop (never jumps, unlike ROS time)."""
    return Clock(clock_type=STEADY)


def config_dir() -> Path:
    """Directory of the package's ``config/*.yaml``: the source tree's, else the installed share."""
    source = Path(__file__).resolve().parents[2] / "config"
    if source.is_dir():
        return source
    from ament_index_python.packages import get_package_share_directory

    return Path(get_package_share_directory("pam_control")) / "config"


@dataclass(frozen=True)
class ParamSpec:
    """One declared parameter.

    Attributes
    ----------
    name, default, description
        As declared; the default's type is the parameter's type.
    range
        Inclusive ``(low, high)`` for numbers, enforced by rclpy and shown in the descriptor.
    choices
        Allowed values of a string parameter.
    check
        Extra validation: returns ``None`` if ``value`` is fine, else the reason it is refused.
    read_only
        Structural parameters (bus channel, CAN ids) that only change on reconfigure/restart.
    """

    name: str
    default: Any
    description: str
    range: tuple[float, float] | None = None
    choices: tuple[str, ...] | None = None
    check: Callable[[Any], str | None] | None = None
    read_only: bool = False
    units: str = ""

    def descriptor(self) -> ParameterDescriptor:
        """Build the ROS descriptor: description, units, range, read-only flag."""
        text = self.description + (f" [{self.units}]" if self.units else "")
        if self.choices:
            text += f" (one of: {', '.join(self.choices)})"
        desc = ParameterDescriptor(description=text, read_only=self.read_only)
        if self.range is not None:
            low, high = self.range
            if isinstance(self.default, bool):
                pass
            elif isinstance(self.default, int):
                desc.integer_range = [IntegerRange(from_value=int(low), to_value=int(high), step=0)]
            elif isinstance(self.default, float):
                desc.floating_point_range = [
                    FloatingPointRange(from_value=float(low), to_value=float(high), step=0.0)]
        return desc

    def validate(self, value: Any) -> str | None:
        """Return why ``value`` is refused for this parameter, or ``None``."""
        if isinstance(value, float) and not math.isfinite(value):
            return f"{self.name} must be finite, got {value}"
        if self.range is not None and isinstance(value, (int, float)) \
                and not isinstance(value, bool):
            low, high = self.range
            if not low <= value <= high:
                return f"{self.name} must be in [{low}, {high}], got {value}"
        if self.choices is not None and value not in self.choices:
            return f"{self.name} must be one of {list(self.choices)}, got {value!r}"
        if self.check is not None:
            return self.check(value)
        return None


class ParameterTable:
    """Declares a node's :class:`ParamSpec` table and validates every change against it.

    The on-set callback is registered *before* the parameters are declared, so defaults and
    ``--params-file`` values pass the same checks as ``ros2 param set``. ``cross_check`` sees
    the full would-be parameter set and may refuse combinations (``u_min >= u_max``).
    ``on_change`` is called with the accepted ``{name: value}`` after a successful set.
    """

    def __init__(
        self,
        node: Node,
        specs: Iterable[ParamSpec],
        cross_check: Callable[[dict[str, Any]], str | None] | None = None,
        on_change: Callable[[dict[str, Any]], None] | None = None,
    ) -> None:
        self._node = node
        self.specs = {spec.name: spec for spec in specs}
        self._cross_check = cross_check
        self._on_change = on_change
        self._declared = False
        self.values: dict[str, Any] = {}
        # Humble's rclpy has no post-set callbacks: there the accepted change is applied from the
        # (single) validating callback itself.
        self._has_post_set = hasattr(node, "add_post_set_parameters_callback")
        node.add_on_set_parameters_callback(self._validate)
        if self._has_post_set:
            node.add_post_set_parameters_callback(self._after_set)
        for spec in self.specs.values():
            param = node.declare_parameter(spec.name, spec.default, spec.descriptor())
            self.values[spec.name] = param.value
        self._declared = True
        reason = self._cross_check(dict(self.values)) if self._cross_check else None
        if reason:
            raise ValueError(f"{node.get_name()}: invalid parameters: {reason}")

    def __getitem__(self, name: str) -> Any:
        return self.values[name]

    def _validate(self, params: list[Parameter]) -> SetParametersResult:
        proposed = dict(self.values)
        for param in params:
            spec = self.specs.get(param.name)
            if spec is None:
                continue
            value = _coerce_array(spec, param.value)
            if param.type_ == Parameter.Type.INTEGER and isinstance(spec.default, float):
                value = float(value)
            expected = type(spec.default)
            if not isinstance(value, expected) or (
                    isinstance(value, bool) and expected is not bool):
                return SetParametersResult(
                    successful=False,
                    reason=f"{param.name} must be of type {expected.__name__}, "
                           f"got {type(value).__name__}")
            reason = spec.validate(value)
            if reason:
                return SetParametersResult(successful=False, reason=reason)
            proposed[param.name] = value
        if self._declared and self._cross_check is not None:
            reason = self._cross_check(proposed)
            if reason:
                return SetParametersResult(successful=False, reason=reason)
        if not self._has_post_set:
            self._after_set(params)
        return SetParametersResult(successful=True)

    def _after_set(self, params: list[Parameter]) -> None:
        changed = {}
        for param in params:
            if param.name in self.specs:
                value = _coerce_array(self.specs[param.name], param.value)
                if isinstance(self.specs[param.name].default, float):
                    value = float(value)
                self.values[param.name] = value
                changed[param.name] = value
        if changed and self._declared and self._on_change is not None:
            self._on_change(changed)



def _coerce_array(spec: ParamSpec, value: Any) -> Any:
    """Array parameters as a ``list`` (the parameter service delivers ``array.array``).

    For a spec whose default is a list of floats, integer elements become floats.
    """
    if isinstance(spec.default, list) and isinstance(value, (tuple, array.array, list)):
        if spec.default and isinstance(spec.default[0], float):
            return [float(v) if isinstance(v, int) and not isinstance(v, bool) else v
                    for v in value]
        return list(value)
    return value


def describe_specs(specs: Iterable[ParamSpec]) -> str:
    """Human-readable parameter list (used by ``--help`` without starting rclpy)."""
    lines = []
    for spec in specs:
        extra = f" range [{spec.range[0]}, {spec.range[1]}]" if spec.range else ""
        if spec.choices:
            extra += f" choices {list(spec.choices)}"
        unit = f" [{spec.units}]" if spec.units else ""
        lines.append(f"  {spec.name} (default {spec.default!r}){unit}{extra}")
        lines.append(f"      {spec.description}")
    return "\n".join(lines)


# As ints (the message constants are ``bytes``, which ``bytes([level])`` cannot take).
OK = int.from_bytes(DiagnosticStatus.OK, "little")
WARN = int.from_bytes(DiagnosticStatus.WARN, "little")
ERROR = int.from_bytes(DiagnosticStatus.ERROR, "little")
STALE = int.from_bytes(DiagnosticStatus.STALE, "little")


class Diagnostics:
    """Publishes this node's status on ``/diagnostics`` (REP 107 style).

    ``fill()`` is called for each periodic report and returns ``(level, message, values)``.
    :meth:`fault` logs a fault once per distinct message, counts it and publishes at once, so
    nothing is lost between two periodic reports.
    """

    def __init__(
        self,
        node: Node,
        fill: Callable[[], tuple[int, str, dict[str, Any]]],
        hardware_id: str = "",
        period: float = 1.0,
    ) -> None:
        self._node = node
        self._fill = fill
        self._hardware_id = hardware_id
        self._pub = node.create_publisher(DiagnosticArray, "/diagnostics", QOS_STREAM)
        ns = node.get_namespace().strip("/")
        self.name = f"{ns}/{node.get_name()}" if ns else node.get_name()
        self.fault_counts: dict[str, int] = {}
        self._last_fault: str | None = None
        # A zero-argument callback: rclpy's EventsExecutor passes a TimerInfo to any timer
        # callback that accepts an argument (it would land in ``override``).
        self._timer = node.create_timer(period, self._periodic, clock=steady_clock())

    def fault(self, key: str, message: str, level: int = ERROR) -> None:
        """Count a fault under ``key``, log it (once per distinct message) and publish now."""
        self.fault_counts[key] = self.fault_counts.get(key, 0) + 1
        if message != self._last_fault:
            # One call site per severity: rclpy refuses a second severity from the same line.
            if level >= ERROR:
                self._node.get_logger().error(message)
            else:
                self._node.get_logger().warning(message)
            self._last_fault = message
        self.publish(override=(level, message))

    def clear_last_fault(self) -> None:
        """Forget the last logged fault, so that a recurrence is logged again."""
        self._last_fault = None

    def _periodic(self) -> None:
        self.publish()

    def publish(self, override: tuple[int, str] | None = None) -> None:
        """Publish the current status; ``override`` raises level and message if worse."""
        if not rclpy.ok(context=self._node.context):
            return
        level, message, values = self._fill()
        if override is not None and override[0] >= level:
            level, message = override
        status = DiagnosticStatus(
            level=bytes([level]), name=self.name, message=message,
            hardware_id=self._hardware_id)
        status.values = [KeyValue(key=str(k), value=_fmt(v)) for k, v in values.items()]
        status.values += [KeyValue(key=f"faults.{k}", value=str(v))
                          for k, v in sorted(self.fault_counts.items())]
        array = DiagnosticArray(status=[status])
        array.header.stamp = self._node.get_clock().now().to_msg()
        try:
            self._pub.publish(array)
        except Exception:  # noqa: BLE001 - context may be going down under us
            pass


def _fmt(value: Any) -> str:
    if isinstance(value, float):
        return f"{value:.6g}"
    return str(value)


def stamp_to_ns(stamp: Any) -> int:
    """``builtin_interfaces/Time`` -> integer nanoseconds."""
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def now_ns(node: Node) -> int:
    """Return the node's ROS clock (system time unless use_sim_time) in nanoseconds."""
    return node.get_clock().now().nanoseconds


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
        if not _is_startup_error(exc):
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


def _is_startup_error(exc: BaseException) -> bool:
    """Whether ``exc`` is a configuration fault (refused parameter, CAN bus not available)."""
    if isinstance(exc, (ValueError, ParameterException)):
        return True
    bus = sys.modules.get("pam_control.canbus.bus")  # only set if a node opened a bus
    return bus is not None and isinstance(exc, bus.CanBusError)



class Throttle:
    """Let an event through at most once per ``period`` seconds of steady time, per key.

    Used to keep per-sample faults (a dead sensor at 200 Hz) from flooding the log and
    ``/diagnostics``: the caller counts every event and reports only when this says so.
    """

    def __init__(self, period: float = 1.0) -> None:
        self.period = period
        self._next: dict[str, float] = {}

    def __call__(self, key: str) -> bool:
        """Return True (and start a new quiet period) if ``key`` may be reported now."""
        now = time.monotonic()
        if now < self._next.get(key, -math.inf):
            return False
        self._next[key] = now + self.period
        return True

    def reset(self) -> None:
        """Let the next event of every key through."""
        self._next.clear()


# --- CAN-side nodes (valve_driver, angle_sensor, fake_hardware): shared bus parameters ------

CAN_BUS_KEYS = ("can.interface", "can.channel", "can.bitrate")
"""``can.*`` parameters that select the bus; every other ``can.<field>`` is a CanConfig field."""


def _check_can_interface(value: str) -> str | None:
    import can

    from pam_control.canbus.bus import INPROC

    if value != INPROC and value not in can.VALID_INTERFACES:
        valid = sorted([INPROC, *can.VALID_INTERFACES])
        return f"can.interface must be one of {valid}, got {value!r}"
    return None


def _check_nonempty(value: str) -> str | None:
    return None if value.strip() else "can.channel must not be empty"


def can_param_specs() -> tuple[ParamSpec, ...]:
    """Return the read-only ``can.*`` parameters of the CAN-side nodes (CanConfig defaults).

    ``can.interface``/``can.channel``/``can.bitrate`` open the bus (see
    :func:`pam_control.canbus.bus.open_bus`); the others are fields of
    :class:`pam_control.canbus.codec.CanConfig` and must be equal in every node on one bus.
    """
    from pam_control.canbus.codec import CanConfig

    d = CanConfig()
    ro = {"read_only": True}
    return (
        ParamSpec("can.interface", "inproc", "python-can interface (socketcan, pcan, "
                  "kvaser, ..., virtual) or 'inproc' (pam_control's in-process bus: the fake "
                  "rig's modules answer in the sender's thread); 'inproc' and 'virtual' "
                  "connect buses inside one process only",
                  check=_check_can_interface, **ro),
        ParamSpec("can.channel", "pam0",
                  "CAN channel (can0, vcan0; any name on 'inproc'/'virtual')",
                  check=_check_nonempty, **ro),
        ParamSpec("can.bitrate", 0, "bit rate for adapters that set it; 0 = driver default "
                  "(SocketCAN: set with ip link)", range=(0, 1_000_000), units="bit/s", **ro),
        ParamSpec("can.valve_node_id", d.valve_node_id, "CANopen node id of the valve module",
                  range=(1, 127), **ro),
        ParamSpec("can.adc_node_id", d.adc_node_id, "CANopen node id of the ADC module",
                  range=(1, 127), **ro),
        ParamSpec("can.sync_id", d.sync_id, "COB-ID of SYNC", range=(1, 0x7FF), **ro),
        ParamSpec("can.sync_counter", d.sync_counter, "SYNC carries a counter the ADC echoes",
                  **ro),
        ParamSpec("can.pressure_pa_per_count", d.pressure_pa_per_count,
                  "scaling of every pressure on the wire", range=(1e-3, 1e6),
                  units="Pa/count", **ro),
        ParamSpec("can.adc_bits", d.adc_bits, "resolution of the ADC module", range=(1, 16),
                  units="bit", **ro),
        ParamSpec("can.heartbeat_period_s", d.heartbeat_period_s,
                  "heartbeat producer time of the modules (0 = off)", range=(0.0, 65.535),
                  units="s", **ro),
        ParamSpec("can.valve_p_min_pa", d.valve_p_min_pa, "valve module set-pressure minimum",
                  range=(-3e6, 3e6), units="Pa", **ro),
        ParamSpec("can.valve_p_max_pa", d.valve_p_max_pa, "valve module set-pressure maximum",
                  range=(-3e6, 3e6), units="Pa", **ro),
        ParamSpec("can.valve_safe_pa", d.valve_safe_pa, "valve module's own safe output (boot, "
                  "NMT stop, RPDO timeout)", range=(-3e6, 3e6), units="Pa", **ro),
        ParamSpec("can.valve_rpdo_timeout_s", d.valve_rpdo_timeout_s,
                  "valve module's RPDO deadline", range=(1e-3, 65.535), units="s", **ro),
    )


def can_config(values: dict[str, Any], **extra: Any) -> CanConfig:
    """Build the CanConfig of a node's ``can.<field>`` parameter values plus ``extra`` fields.

    Raises
    ------
    ValueError
        An invalid combination (equal node ids, colliding COB-IDs, ...), naming the field.
    """
    from pam_control.canbus.codec import CanConfig

    fields = {k[4:]: v for k, v in values.items()
              if k.startswith("can.") and k not in CAN_BUS_KEYS}
    fields.update(extra)
    return CanConfig.from_dict(fields)


def can_config_error(values: dict[str, Any], **extra: Any) -> str | None:
    """Return why the node's ``can.*`` values do not make a valid CanConfig, or ``None``."""
    try:
        can_config(values, **extra)
    except ValueError as exc:
        return str(exc)
    return None


def open_can_bus(values: dict[str, Any], receive_ids: Sequence[int] = ()) -> can.BusABC:
    """Open the bus named by a node's ``can.interface``/``can.channel``/``can.bitrate``.

    ``receive_ids``: the only (11-bit) COB-IDs the node wants to receive; installed as
    python-can filters (kernel filters on SocketCAN; applied before a frame is even copied on
    ``inproc``), so a driver does not spend its 5 ms period decoding the other module's
    frames. Empty: receive everything.

    Raises
    ------
    pam_control.canbus.bus.CanBusError
        The adapter could not be opened (the message says why and how to fix it).
    """
    from pam_control.canbus.bus import open_bus

    filters = [{"can_id": i, "can_mask": 0x7FF, "extended": False} for i in receive_ids]
    return open_bus(values["can.interface"], values["can.channel"],
                    values["can.bitrate"] or None, can_filters=filters or None)


class ModuleWatch:
    """Heartbeat consumer and NMT start of one CAN module, for a driver node (no ROS calls).

    Feed every received frame to :meth:`handle`; call :meth:`start` on activation and
    :meth:`check` periodically. A module that reports a state other than operational after
    our NMT start (it rebooted: CiA 301 modules boot into pre-operational) is started again.

    Parameters
    ----------
    cfg
        Protocol configuration.
    node_id
        CANopen node id of the module.
    timeout_s
        Heartbeat consumer time [s]: the module is lost when silent for longer.
    """

    def __init__(self, cfg: CanConfig, node_id: int, timeout_s: float) -> None:
        from pam_control.canbus.client import HeartbeatMonitor

        self.cfg = cfg
        self.node_id = node_id
        self.monitor = HeartbeatMonitor(timeout_s)
        self.handle = self.monitor.handle
        self.started_at = math.inf
        self.restarts = 0
        self.lost = False

    def start(self, bus: can.BusABC) -> None:
        """Send NMT start to the module (raises ``can.CanError`` if the bus fails)."""
        from pam_control.canbus.client import send_nmt
        from pam_control.canbus.codec import NMT_START

        self.started_at = time.monotonic()
        send_nmt(bus, self.cfg, NMT_START, self.node_id)

    def stop_watching(self) -> None:
        """Forget the start (inactive drivers do not supervise the module)."""
        self.started_at = math.inf
        self.lost = False

    @property
    def state(self) -> int | None:
        """Last NMT state the module reported (``STATE_*``), None if never heard."""
        return self.monitor.state(self.node_id)

    def check(self, bus: can.BusABC) -> str | None:
        """Return a fault message if the module is lost or had to be restarted, else None."""
        from pam_control.canbus.codec import STATE_OPERATIONAL

        now = time.monotonic()
        if now < self.started_at:
            return None
        last = self.monitor.last_seen(self.node_id)
        since = self.started_at if last is None or last < self.started_at else last
        self.lost = now - since > self.monitor.timeout_s
        if self.lost:
            return (f"CAN node {self.node_id:#x}: no heartbeat for {now - since:.2f} s "
                    f"(timeout {self.monitor.timeout_s:.2f} s)")
        state = self.state
        if last is not None and last > self.started_at and state != STATE_OPERATIONAL:
            self.start(bus)
            self.restarts += 1
            return f"CAN node {self.node_id:#x} reported NMT state {state:#04x}: started again"
        return None


class ReleasingLifecycleNode(LifecycleNode):
    """A driver's lifecycle: cleanup, shutdown and error all end in ``_release(label)``.

    Subclasses implement ``_release``: the safe state first, then bus and ROS entities.
    """

    def _release(self, label: str) -> None:
        raise NotImplementedError

    def on_cleanup(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Safe state, close the bus, destroy the ROS entities (back to unconfigured)."""
        self._release("unconfigured")
        return TransitionCallbackReturn.SUCCESS

    def on_shutdown(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Safe state and release everything (finalized)."""
        self._release("finalized")
        return TransitionCallbackReturn.SUCCESS

    def on_error(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Safe state and release everything (back to unconfigured)."""
        self._release("unconfigured")
        return TransitionCallbackReturn.SUCCESS
