r"""valve_driver: ``pressure_command`` (P1 absolute) -> Eq. 1 -> the valve module over CAN.

.. math:: P_1 = P_0 + \Delta P, \qquad P_2 = P_0 - \Delta P \qquad (1)

Topic pressures are absolute: ``pressure_command``/``valve/applied`` carry
:math:`p_{amb} + P_0 + \Delta P` (``joint.ambient_pressure``, ``joint.p0`` of ``joint.yaml``),
``valve/muscle_{1,2}/pressure`` the measured ones (``msg_docs/message_types.md``).

The rig's last line of defence (one owner, refusals, watchdog hold, controlled stops). All but
ROS is pure: :class:`pam_control.canbus.valve_driver_core.ValveDriverCore` (logic and CAN
calls), :mod:`pam_control.canbus.valve_guard` (checks, states), :mod:`pam_control.canbus.
valve_params` (parameters); this node owns parameters, lifecycle, topics, timers and graph
queries. Topics, parameters, states, diagnostics: ``msg_docs/valve_driver.md``.
"""

from __future__ import annotations

import sys
from typing import Any

from rcl_interfaces.msg import SetParametersResult
from rclpy.lifecycle import LifecycleState, TransitionCallbackReturn
from sensor_msgs.msg import FluidPressure
from std_msgs.msg import String
from std_srvs.srv import Trigger

from pam_control.canbus.bus import CanBusError
from pam_control.canbus.valve_driver_core import COUNTERS, ValveDriverCore
from pam_control.canbus.valve_guard import (
    RAMPING,
    SAFE,
    STOP_PERIOD,
    TRACKING,
    OwnerLock,
    ValveGuard,
)
from pam_control.canbus.valve_params import (
    VALVE_DRIVER_PARAMS,
    cross_check,
    guard_config,
    removed_params_error,
)
from pam_control.core.params import ParamSpec
from pam_control.nodes import can_params
from pam_control.nodes.can_params import can_config, can_config_error, can_param_specs, open_can_bus
from pam_control.nodes.diagnostics import ERROR, LEVELS, WARN, Diagnostics, Throttle
from pam_control.nodes.lifecycle import ReleasingLifecycleNode
from pam_control.nodes.params import ParameterTable
from pam_control.nodes.qos import QOS_CONTROL, QOS_LATCHED, QOS_STREAM, set_stamp, steady_timer
from pam_control.nodes.runtime import run_node

try:
    from rclpy.event_handler import SubscriptionEventCallbacks, UnsupportedEventTypeError
except ImportError:  # Humble: rclpy.qos_event, and no matched event
    SubscriptionEventCallbacks = UnsupportedEventTypeError = None  # type: ignore[assignment,misc]

DESCRIPTION = ("Applies Eq. 1 (P1 = P0 + dP, P2 = P0 - dP) to pressure_command (ambient + P0 "
               "+ dP) from its one owner and writes the valve module over CAN; refusals, "
               "watchdog hold and controlled (speed-limited) stops to the safe state.")
POLL_PERIOD = 0.01
"""Period [s] of draining received frames, heartbeat/owner checks and refreshing a held state."""
GRAPH_POLLS = 10
"""While tracking with a confirmed owner the graph is read every this many polls (100 ms)."""
MEASURED = ("valve/muscle_1/pressure", "valve/muscle_2/pressure")
"""The module's measured pressures, absolute (one ``FluidPressure`` topic per muscle)."""
_SUCCESS = TransitionCallbackReturn.SUCCESS
_FAILURE = TransitionCallbackReturn.FAILURE
PARAMS: tuple[ParamSpec, ...] = (*VALVE_DRIVER_PARAMS, *can_param_specs(),
                                 *can_params.canopen_param_specs("valve"))


def _cross_check(v: dict[str, Any]) -> str | None:
    return cross_check(v) or can_config_error(v, heartbeat_timeout_s=v["heartbeat_timeout"])


class ValveDriver(ReleasingLifecycleNode):
    """Lifecycle node writing Eq. 1 set pressures to the valve module; see the module doc.

    ``**kwargs`` go to :class:`rclpy.node.Node` (``context``, ``namespace``,
    ``parameter_overrides``, ``cli_args``). The counters (:data:`COUNTERS`) are read-only
    attributes; the node is the core's :class:`~pam_control.canbus.valve_driver_core.DriverIO`.
    """

    def __init__(self, **kwargs: Any) -> None:
        super().__init__("valve_driver", **kwargs)
        removed = removed_params_error(getattr(self, "_parameter_overrides", {}))
        if removed:  # rcl would ignore them silently
            raise ValueError(f"{self.get_name()}: invalid parameters: {removed}")
        self._params = p = ParameterTable(self, PARAMS, _cross_check)
        # every non-read-only parameter is a safety setting: changes only while unconfigured
        self.add_on_set_parameters_callback(self._configure_time_only)
        self.add_post_set_parameters_callback(self._log_change)
        self._clock = self.get_clock()
        self._state_label, self._activate_fault = "unconfigured", ""
        self._watchdog: Any = None
        self._stop_timer: Any = None
        self._out: dict[str, Any] = {}
        self._entities: list[tuple[Any, Any]] = []  # (destroy, entity) made on configure
        self._published_state, self._topic = "", ""
        self._polls = 0
        self._throttle = Throttle(1.0)
        self._core = ValveDriverCore(ValveGuard(guard_config(p.values)), self,
                                     p["latency_window"])
        self._diag = Diagnostics(self, self._fill, hardware_id=(
            f"{p['can.interface']}:{p['can.channel']}/node {p['can.valve_node_id']:#x}"))
        self._ambient = p["joint.ambient_pressure"]
        self._pr_msgs = (FluidPressure(), FluidPressure())  # variance 0: unknown
        self._ap_msg = FluidPressure()
        if p["autostart"]:
            self.autostart()

    # --- parameters -----------------------------------------------------------------------
    def _configure_time_only(self, params: list[Any]) -> SetParametersResult:
        """Refuse any change of a safety parameter unless the node is unconfigured."""
        names = [p.name for p in params if p.name in self._params.specs]
        if not names or self._state_label == "unconfigured":
            return SetParametersResult(successful=True)
        reason = (f"{', '.join(names)}: safety parameters change only while unconfigured "
                  f"(now {self._state_label}): deactivate, cleanup, set, configure")
        self._diag.fault("param_refused", f"refused run-time change: {reason}", WARN)
        return SetParametersResult(successful=False, reason=reason)

    def _log_change(self, params: list[Any]) -> None:
        for p in params:
            if p.name in self._params.specs:
                self.get_logger().warning(f"safety parameter {p.name} set to {p.value!r} "
                                          "(takes effect on configure)")

    # --- subscriptions, services, timers ------------------------------------------------------
    def _on_command(self, msg: FluidPressure) -> None:
        core = self._core
        if not core.active:
            return
        stamp = msg.header.stamp
        stamp_ns = stamp.sec * 1_000_000_000 + stamp.nanosec
        now_ns = self._clock.now().nanoseconds
        if core.owner.needs_check(self._count_publishers) and self._owner_refused():
            return
        if core.command(msg.fluid_pressure, stamp_ns, now_ns, stamp):
            core.latency.add(self._clock.now().nanoseconds - stamp_ns)
            self._watchdog.reset()

    def _count_publishers(self) -> int:
        return self.count_publishers(self._topic)

    def _on_matched(self, status: Any) -> None:
        """Check the publishers of ``pressure_command`` now: the matched ones changed."""
        core = self._core
        core.owner.on_matched(status.current_count)
        if core.active and core.owner.locked:
            self._owner_refused()

    def _owner_refused(self) -> bool:
        """Check the publishers of pressure_command against the one owner; refuse if not."""
        fault = self._core.owner.check(
            [(i.node_namespace, i.node_name, i.endpoint_gid)
             for i in self.get_publishers_info_by_topic(self._topic)], self._topic)
        if fault:
            self._core.refuse("refused_publisher", fault)
        return fault is not None

    def _on_poll(self) -> None:
        core = self._core
        core.poll(self._clock.now().nanoseconds)
        owner = core.owner
        if core.active and core.guard.state == TRACKING and owner.locked:
            self._polls += 1
            # matched events report a new compatible publisher at once; the graph also lists
            # incompatible ones, which the slower look finds
            if owner.matched is None or not owner.confirmed or self._polls % GRAPH_POLLS == 0:
                self._owner_refused()

    def _on_watchdog(self) -> None:
        self._watchdog.cancel()
        p = self._params
        self._core.watchdog(
            f"watchdog: no valid pressure_command for {p['command_timeout'] * 1e3:.0f} ms",
            f"holding the applied command for {p['watchdog_hold'] * 1e3:.0f} ms, then a "
            f"controlled stop to '{p['safe_state']}'")

    def _on_stop_service(self, request: Any, response: Any) -> Any:
        if not self._core.active:
            response.success, response.message = False, f"not active ({self._state_label})"
            return response
        self._core.begin_stop("stop requested on ~/stop", "stop_requested")
        response.success, response.message = True, f"controlled stop: {self._guard.label()}"
        return response

    # --- DriverIO: what the core asks of the node ---------------------------------------------
    def publish_written(self, p1: float, p2: float, stamp: Any) -> None:
        """Publish ``valve/applied`` (the applied command as P1 absolute; then ``valve/state``)."""
        ap = self._ap_msg
        ap.header.stamp = stamp if stamp is not None else self._clock.now().to_msg()
        ap.fluid_pressure = self._core.guard.applied_command
        if self._out:
            self._out["valve/applied"].publish(ap)
        self.publish_state()

    def publish_pressures(self, stamp_ns: int, p1: float, p2: float) -> None:
        """Publish ``valve/muscle_1/pressure``, ``valve/muscle_2/pressure`` (absolute)."""
        for name, m, gauge in zip(MEASURED, self._pr_msgs, (p1, p2), strict=True):
            set_stamp(m.header.stamp, stamp_ns)
            m.fluid_pressure = self._ambient + gauge
            self._out[name].publish(m)

    def publish_state(self) -> None:
        """Publish ``valve/state`` if the label changed."""
        guard = self._core.guard
        label = guard.label() if self._core.active or guard.state in (RAMPING, SAFE) \
            else self._state_label
        if label != self._published_state and self._out:
            self._published_state = label
            self._out["valve/state"].publish(String(data=label))

    def report(self, key: str, message: str, level: str) -> None:
        """``/diagnostics`` fault, at most once per second per key."""
        if self._throttle(key):
            self._diag.fault(key, message, LEVELS[level])

    def fault(self, key: str, message: str, level: str, fresh: bool = False) -> None:
        """``/diagnostics`` fault now (``fresh``: logged even if the last one was the same)."""
        if fresh:
            self._diag.clear_last_fault()
        self._diag.fault(key, message, LEVELS[level])

    def set_stop_timer(self, running: bool) -> None:
        """Reset or cancel the 5 ms stop timer."""
        if self._stop_timer is not None:
            self._stop_timer.reset() if running else self._stop_timer.cancel()

    def log(self, message: str) -> None:
        """Info line."""
        self.get_logger().info(message)

    # --- lifecycle ----------------------------------------------------------------------------
    def _command_subscription(self) -> tuple[Any, bool]:
        """Subscribe ``pressure_command``; with its matched event where this ROS 2 has one.

        Returns the subscription and whether matched events are reported (Iron and newer;
        Humble's ``SubscriptionEventCallbacks`` has no ``matched``).
        """
        if SubscriptionEventCallbacks is not None:
            try:
                events = SubscriptionEventCallbacks(matched=self._on_matched)
                return self.create_subscription(
                    FluidPressure, "pressure_command", self._on_command, QOS_CONTROL,
                    event_callbacks=events), True
            except (TypeError, UnsupportedEventTypeError):
                pass
        return self.create_subscription(FluidPressure, "pressure_command", self._on_command,
                                        QOS_CONTROL), False

    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Open the bus, configure the module (SDO); take the parameters; make the entities."""
        p = self._params
        try:
            cfg = can_config(p.values, heartbeat_timeout_s=p["heartbeat_timeout"])
            node = cfg.valve_node_id
            bus = open_can_bus(p.values, receive_ids=(
                cfg.valve_tpdo_id, cfg.heartbeat_id(node), cfg.emcy_id(node),
                can_params.sdo_response_id(node)))
        except (CanBusError, ValueError) as exc:
            self._diag.fault("bus_open", str(exc), ERROR)
            return _FAILURE
        fault, done = can_params.configure_module_over_sdo(bus, p.values, "valve", cfg)
        if fault:
            bus.shutdown()
            self._diag.fault("configure_refused", f"configure refused: {fault}", ERROR)
            return _FAILURE
        self.get_logger().info(f"valve module: {done}")
        self._out = {name: self.create_lifecycle_publisher(FluidPressure, name, QOS_STREAM)
                     for name in MEASURED}
        self._out["valve/applied"] = self.create_publisher(FluidPressure, "valve/applied",
                                                           QOS_STREAM)
        self._out["valve/state"] = self.create_publisher(String, "valve/state", QOS_LATCHED)
        sub, matched_events = self._command_subscription()
        self._topic = sub.topic_name
        self._stop_timer = steady_timer(self, STOP_PERIOD, self._core.stop_tick, autostart=False)
        lifecycle_pub = self.destroy_lifecycle_publisher
        self._entities = [
            *((lifecycle_pub, self._out[name]) for name in MEASURED),
            (self.destroy_publisher, self._out["valve/applied"]),
            (self.destroy_publisher, self._out["valve/state"]),
            (self.destroy_subscription, sub), (self.destroy_timer, self._stop_timer),
            (self.destroy_service, self.create_service(Trigger, "~/stop",
                                                       self._on_stop_service)),
            (self.destroy_timer, steady_timer(self, POLL_PERIOD, self._on_poll))]
        self._core.attach(bus, cfg, ValveGuard(guard_config(p.values)),
                          OwnerLock(p["command_owner"], matched_events), p["heartbeat_timeout"],
                          self._clock.now().nanoseconds)
        self._state_label = "inactive"
        self.publish_state()
        return _SUCCESS

    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Check the module is there, NMT start it, hold P0/P0, arm the watchdog."""
        p = self._params
        ok, fault = self._core.activate(
            f"valve module on {p['can.interface']}:{p['can.channel']}", p["heartbeat_timeout"])
        self._activate_fault = f"activate refused: {fault}" if fault else ""
        if fault:
            self._diag.fault("activate_refused", self._activate_fault, ERROR)
        if not ok:
            return _FAILURE
        self._watchdog = steady_timer(self, p["command_timeout"], self._on_watchdog,
                                      autostart=False)
        self._state_label = "active"
        self._diag.clear_last_fault()
        self.publish_state()
        return super().on_activate(state)

    def on_deactivate(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Start the controlled stop (it continues while inactive); stop the watchdog."""
        self._core.deactivate()
        if self._watchdog is not None:
            self.destroy_timer(self._watchdog)
            self._watchdog = None
        self._state_label = "inactive"
        self.publish_state()
        return super().on_deactivate(state)

    def _release(self, label: str) -> None:
        self.shutdown_safely()
        self._core.detach()
        if self._watchdog is not None:
            self.destroy_timer(self._watchdog)
        for destroy, entity in self._entities:
            destroy(entity)
        self._watchdog = self._stop_timer = None
        self._entities, self._out = [], {}
        self._published_state, self._state_label = "", label

    def shutdown_safely(self) -> None:
        """Blocking controlled stop to the safe state, then close the bus (CAN calls only).

        Works when ROS is already gone; if a write fails the module's own fallback ramps.
        """
        core = getattr(self, "_core", None)
        if core is not None:
            core.shutdown()

    def destroy_node(self) -> None:
        """Safe state first, then the ROS entities."""
        self.shutdown_safely()
        super().destroy_node()

    # --- statistics and diagnostics -----------------------------------------------------------
    def latency_samples_ns(self, since: int = 0) -> Any:
        """Command stamp -> RPDO written latencies [ns], oldest first (last latency_window).

        ``since``: only those recorded after :meth:`latency_count` returned ``since``.
        """
        values = self._core.latency.values()
        new = self._core.latency.n - since
        return values[len(values) - min(new, len(values)):] if since else values

    def latency_count(self) -> int:
        """Latencies recorded so far (a mark for :meth:`latency_samples_ns`)."""
        return self._core.latency.n

    def latency_stats(self) -> dict[str, float]:
        """``p50``, ``p99``, ``max``, ``mean`` [s] and ``n`` of :meth:`latency_samples_ns`."""
        return self._core.latency.stats(1e-9)

    def _fill(self) -> tuple[int, str, dict[str, Any]]:
        level, message, values = self._core.status(
            self._state_label, self._activate_fault, self._params["safe_state"])
        return LEVELS[level], message, values


# Views of the core for tools and tests: its counters, guard, module watch and bus (settable:
# None makes a dead driver's shutdown a no-op).
for _name, _attr in (*((c, c) for c in COUNTERS), ("_guard", "guard"), ("_module", "module")):
    setattr(ValveDriver, _name, property(lambda self, a=_attr: getattr(self._core, a)))
ValveDriver._bus = property(lambda self: self._core.bus,  # type: ignore[attr-defined]
                            lambda self, bus: setattr(self._core, "bus", bus))


def main(argv: list[str] | None = None) -> int:
    """Console script ``valve_driver``: run the node until Ctrl-C/SIGTERM, then safe state."""
    return run_node(ValveDriver, argv, prog="valve_driver", description=DESCRIPTION,
                    specs=PARAMS)


if __name__ == "__main__":
    sys.exit(main())
