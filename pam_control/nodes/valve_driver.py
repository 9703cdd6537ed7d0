r"""valve_driver: ``pressure_command`` (ΔP) -> Eq. 1 -> the valve module's set pressures over CAN.

.. math:: P_1 = P_0 + \Delta P, \qquad P_2 = P_0 - \Delta P \qquad (1)

written to the valve module's RPDO1. The driver is the rig's last line of defence: one
publisher only, no non-finite, non-physical or future-stamped commands, a watchdog hold and a
*controlled stop* to ``safe_state`` (a ramp keeping the joint under ``stop_max_speed``:
:mod:`pam_control.canbus.ramp`). The checks, the state machine, the owner rule and the status
are pure (:mod:`pam_control.canbus.valve_guard`, parameters in
:mod:`pam_control.canbus.valve_params`); this node is their ROS/CAN shell.
Topics, parameters, states, diagnostics: ``msg_docs/valve_driver.md``.
"""

from __future__ import annotations

import contextlib
import sys
import time
from typing import Any

import can
from rcl_interfaces.msg import SetParametersResult
from rclpy.lifecycle import LifecycleState, TransitionCallbackReturn
from sensor_msgs.msg import FluidPressure, JointState
from std_msgs.msg import String
from std_srvs.srv import Trigger

from pam_control.canbus.bus import CanBusError
from pam_control.canbus.client import ValveClient, await_module, drain
from pam_control.canbus.codec import CodecError, Emcy, FrameDecoder, Record
from pam_control.canbus.valve_guard import (
    HOLD,
    IDLE,
    RAMPING,
    SAFE,
    STOP_PERIOD,
    TRACKING,
    OwnerLock,
    ValveGuard,
    driver_status,
    guard_values,
    run_shutdown,
)
from pam_control.canbus.valve_params import VALVE_DRIVER_PARAMS, cross_check, guard_config
from pam_control.canbus.watch import ModuleWatch
from pam_control.core.metrics import LatencyRing
from pam_control.core.params import ParamSpec
from pam_control.nodes.can_params import can_config, can_config_error, can_param_specs, open_can_bus
from pam_control.nodes.diagnostics import ERROR, LEVELS, WARN, Diagnostics, Throttle
from pam_control.nodes.lifecycle import ReleasingLifecycleNode
from pam_control.nodes.params import ParameterTable
from pam_control.nodes.qos import QOS_CONTROL, QOS_LATCHED, QOS_STREAM, steady_clock
from pam_control.nodes.runtime import run_node

DESCRIPTION = ("Applies Eq. 1 (P1 = P0 + dP, P2 = P0 - dP) to pressure_command from its one "
               "owner and writes the valve module over CAN; refusals, watchdog hold and "
               "controlled (speed-limited) stops to the safe state.")
POLL_PERIOD = 0.01
"""Period [s] of draining received frames, heartbeat/owner checks and refreshing a held state."""
MUSCLES = ["muscle_1", "muscle_2"]
COUNTERS = ("accepted", "rejected_nonfinite", "rejected_stale", "refused", "stops",
            "watchdog_trips", "bus_errors")
_SUCCESS = TransitionCallbackReturn.SUCCESS
_FAILURE = TransitionCallbackReturn.FAILURE
PARAMS: tuple[ParamSpec, ...] = (*VALVE_DRIVER_PARAMS, *can_param_specs())


def _cross_check(v: dict[str, Any]) -> str | None:
    return cross_check(v) or can_config_error(v, heartbeat_timeout_s=v["heartbeat_timeout"])


class ValveDriver(ReleasingLifecycleNode):
    """Lifecycle node writing Eq. 1 set pressures to the valve module; see the module doc.

    ``**kwargs`` go to :class:`rclpy.node.Node` (``context``, ``namespace``,
    ``parameter_overrides``, ``cli_args``). Counters (:data:`COUNTERS`) are attributes.
    """

    def __init__(self, **kwargs: Any) -> None:
        super().__init__("valve_driver", **kwargs)
        self._params = p = ParameterTable(self, PARAMS, _cross_check)
        # every non-read-only parameter is a safety setting: changes only while unconfigured
        self.add_on_set_parameters_callback(self._configure_time_only)
        self.add_post_set_parameters_callback(self._log_change)
        self._clock = self.get_clock()
        self._bus: can.BusABC | None = None
        self._active, self._state_label, self._activate_fault = False, "unconfigured", ""
        self._guard = ValveGuard(guard_config(p.values))
        self._owner = OwnerLock(p["command_owner"])
        self._watchdog = self._poll = self._stop_timer = self._sub = self._srv = None
        self._pubs: list[Any] = []
        self._applied_pub: Any = None
        self._state_pub: Any = None
        self._published_state, self._topic = "", ""
        for name in COUNTERS:
            setattr(self, name, 0)
        self._lat = LatencyRing(p["latency_window"])
        self._reported: dict[str, int] = {}
        self._throttle = Throttle(1.0)
        self._diag = Diagnostics(self, self._fill, hardware_id=(
            f"{p['can.interface']}:{p['can.channel']}/node {p['can.valve_node_id']:#x}"))
        self._sp_msg = JointState(name=MUSCLES, effort=[0.0, 0.0])
        self._pr_msg = JointState(name=MUSCLES, effort=[0.0, 0.0])
        self._ap_msg = FluidPressure()
        if p["autostart"] and self.trigger_configure() == _SUCCESS:
            self.trigger_activate()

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

    # --- hot path ---------------------------------------------------------------------------
    def _on_command(self, msg: FluidPressure) -> None:
        if not self._active:
            return
        guard, stamp = self._guard, msg.header.stamp
        stamp_ns = stamp.sec * 1_000_000_000 + stamp.nanosec
        now_ns = self._clock.now().nanoseconds
        if self.count_publishers(self._topic) > 1 or not self._owner.locked:
            if self._owner_refused():
                return
        before = guard.state
        verdict = guard.command(msg.fluid_pressure, stamp_ns, now_ns, time.monotonic())
        if verdict.key == "resuming" and before != "resuming":
            self._report("resuming", f"after a stop, {guard.stop_reason}")
        if verdict.write is None:
            if verdict.refused:
                self._refused(verdict.key or "refused", verdict.reason or "")
            elif verdict.key:
                self.rejected_stale += verdict.key == "rejected_stale"
                self._report(verdict.key, verdict.reason or "")
            return
        if before in (HOLD, RAMPING, SAFE):
            self._stop_timer.cancel()
        if before != TRACKING and guard.state == TRACKING and before != IDLE:
            self.get_logger().info(f"resumed tracking from {before}")
        if self._write(*verdict.write, stamp):
            self._lat.add(self._clock.now().nanoseconds - stamp_ns)
            self._watchdog.reset()
            self.accepted += 1

    def _owner_refused(self) -> bool:
        """Check the publishers of pressure_command against the one owner; refuse if not."""
        fault = self._owner.check([(i.node_namespace, i.node_name, i.endpoint_gid) for i in
                                   self.get_publishers_info_by_topic(self._topic)], self._topic)
        if fault:
            self._refused("refused_publisher", fault)
        return fault is not None

    def _write(self, p1: float, p2: float, stamp: Any = None) -> bool:
        """Write RPDO1 and publish what was applied; a failure starts the controlled stop."""
        try:
            self._valve.write_setpoints(self._bus, p1, p2)
        except (can.CanError, OSError, CodecError) as exc:
            self.bus_errors += 1
            self._report("bus_error", f"valve RPDO write failed: {exc}: controlled stop", ERROR)
            if self._guard.latched is None:
                self._begin_stop(f"bus_error: valve RPDO write failed: {exc}")
            return False
        self._guard.written((p1, p2))
        sp, ap = self._sp_msg, self._ap_msg
        sp.header.stamp = ap.header.stamp = stamp if stamp is not None \
            else self._clock.now().to_msg()
        sp.effort[0], sp.effort[1] = p1, p2
        ap.fluid_pressure = 0.5 * (p1 - p2)
        if self._pubs:
            self._pubs[0].publish(sp)
        if self._applied_pub is not None:
            self._applied_pub.publish(ap)
        self._publish_state()
        return True

    def _publish_state(self) -> None:
        label = self._guard.label() if self._active or self._guard.state in (RAMPING, SAFE) \
            else self._state_label
        if label != self._published_state and self._state_pub is not None:
            self._published_state = label
            self._state_pub.publish(String(data=label))

    def _report(self, key: str, message: str, level: int = WARN) -> None:
        if self._throttle(key):
            self._diag.fault(key, message, level)

    # --- safety -----------------------------------------------------------------------------
    def _refused(self, key: str, reason: str) -> None:
        self.refused += 1
        self.rejected_nonfinite += key == "refused_nonfinite"
        self._begin_stop(f"{key}: {reason}", key)

    def _begin_stop(self, reason: str, key: str = "stop") -> None:
        """Latched controlled stop from the applied command (refusals, ~/stop, bus errors)."""
        first = self._guard.latched is None
        self._guard.stop(reason, time.monotonic(), latch=True)
        if first:
            self.stops += 1
            self._diag.clear_last_fault()
            self._diag.fault(key, f"controlled stop to the safe state (latched until "
                             f"re-activation): {reason}", ERROR)
        self._run_stop()

    def _run_stop(self) -> None:
        if self._stop_timer is not None and self._stop_timer.is_canceled():
            self._stop_timer.reset()
            self._on_stop_tick()

    def _on_stop_tick(self) -> None:
        """Hold/ramp step (5 ms): write the guard's pair; ends when the safe state is reached."""
        if self._bus is None:
            return
        pair = self._guard.tick(time.monotonic())
        if pair is not None:
            self._write(*pair)
        if self._guard.state not in (HOLD, RAMPING):
            self._stop_timer.cancel()
            self._publish_state()

    def _on_watchdog(self) -> None:
        self._watchdog.cancel()
        p = self._params
        reason = f"watchdog: no valid pressure_command for {p['command_timeout'] * 1e3:.0f} ms"
        if self._active and self._guard.watchdog(time.monotonic(), reason):
            self.watchdog_trips += 1
            self._diag.fault("watchdog", f"{reason}: holding the applied command for "
                             f"{p['watchdog_hold'] * 1e3:.0f} ms, then a controlled stop to "
                             f"'{p['safe_state']}'", WARN)
            self._publish_state()
            self._run_stop()

    def _on_stop_service(self, request: Any, response: Any) -> Any:
        if not self._active:
            response.success, response.message = False, f"not active ({self._state_label})"
            return response
        self._begin_stop("stop requested on ~/stop", "stop_requested")
        response.success, response.message = True, f"controlled stop: {self._guard.label()}"
        return response

    def shutdown_safely(self) -> None:
        """Blocking controlled stop to the safe state (:func:`run_shutdown`), then close the bus.

        CAN calls only: works when ROS is already gone. If a write fails the valve module's
        own (ramping) fallback takes over.
        """
        self._active = False
        bus, self._bus = getattr(self, "_bus", None), None
        if bus is None:
            return
        with contextlib.suppress(Exception):  # best effort on the way out
            run_shutdown(self._guard, lambda p1, p2: self._valve.write_setpoints(bus, p1, p2))
        with contextlib.suppress(Exception):
            bus.shutdown()

    def destroy_node(self) -> None:
        """Safe state first, then the ROS entities."""
        self.shutdown_safely()
        super().destroy_node()

    # --- received frames --------------------------------------------------------------------
    def _on_poll(self) -> None:
        if self._bus is None:
            return
        self._poll_t = (time.monotonic(), self._clock.now().nanoseconds)
        try:
            drain(self._bus, self._decoder, self._on_frame)
        except (can.CanError, OSError) as exc:
            self.bus_errors += 1
            self._report("bus_error", f"CAN bus error: {exc}", ERROR)
        if self._guard.state in (IDLE, SAFE) and self._stop_timer.is_canceled():
            pair = self._guard.tick(time.monotonic())
            if pair is not None:
                self._write(*pair)
        if not self._active:
            return
        if self._guard.state == TRACKING and self._owner.locked:
            self._owner_refused()
        try:
            fault = self._module.check(self._bus)
        except (can.CanError, OSError) as exc:
            fault = f"NMT start failed: {exc}"
        if fault:
            self._report("heartbeat", fault, ERROR if self._module.lost else WARN)

    def _on_frame(self, rec: Record, msg: can.Message) -> None:
        if self._module.handle(rec, msg):
            return
        if self._valve.handle(rec, msg):
            if self._active:  # stamp: the ROS time the module sampled (poll time - age)
                mono, ros_ns = self._poll_t
                ns = ros_ns - int((mono - self._valve.last_status_time) * 1e9)
                m = self._pr_msg
                m.header.stamp.sec, m.header.stamp.nanosec = divmod(ns, 1_000_000_000)
                m.effort[0], m.effort[1] = rec.p1_pa, rec.p2_pa  # type: ignore[union-attr]
                self._pubs[1].publish(m)
        elif type(rec) is Emcy and rec.node_id == self._cfg.valve_node_id and rec.error_code:
            self._report("emcy", f"valve module EMCY {rec.error_code:#06x}")

    # --- lifecycle ----------------------------------------------------------------------------
    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Open the bus; take the safety parameters; create publishers, subscription, timers."""
        p = self._params
        try:
            self._cfg = cfg = can_config(p.values, heartbeat_timeout_s=p["heartbeat_timeout"])
            self._bus = open_can_bus(p.values, receive_ids=(
                cfg.valve_tpdo_id, cfg.heartbeat_id(cfg.valve_node_id),
                cfg.emcy_id(cfg.valve_node_id)))
        except (CanBusError, ValueError) as exc:
            self._diag.fault("bus_open", str(exc), ERROR)
            return _FAILURE
        self._guard = ValveGuard(guard_config(p.values))
        self._owner = OwnerLock(p["command_owner"])
        self._decoder, self._valve = FrameDecoder(cfg), ValveClient(cfg)
        self._module = ModuleWatch(cfg, cfg.valve_node_id, p["heartbeat_timeout"])
        self._pubs = [self.create_lifecycle_publisher(JointState, name, QOS_STREAM)
                      for name in ("valve/setpoints", "valve/pressures")]
        self._applied_pub = self.create_publisher(FluidPressure, "valve/applied", QOS_STREAM)
        self._state_pub = self.create_publisher(String, "valve/state", QOS_LATCHED)
        self._sub = self.create_subscription(
            FluidPressure, "pressure_command", self._on_command, QOS_CONTROL)
        self._topic = self._sub.topic_name
        self._srv = self.create_service(Trigger, "~/stop", self._on_stop_service)
        self._poll_t = (time.monotonic(), self._clock.now().nanoseconds)
        self._poll = self.create_timer(POLL_PERIOD, self._on_poll, clock=steady_clock())
        self._stop_timer = self.create_timer(STOP_PERIOD, self._on_stop_tick,
                                             clock=steady_clock())
        self._stop_timer.cancel()
        self._state_label = "inactive"
        self._publish_state()
        return _SUCCESS

    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Check the module is there, NMT start it, hold P0/P0, arm the watchdog."""
        p = self._params
        try:
            fault = await_module(
                self._bus, self._decoder, self._module.monitor, self._cfg.valve_node_id,
                p["heartbeat_timeout"], self._on_frame,
                f"valve module on {p['can.interface']}:{p['can.channel']}")
            if fault is None:
                self._module.start(self._bus)
        except (can.CanError, OSError) as exc:
            fault = f"NMT start failed: {exc}"
        self._activate_fault = f"activate refused: {fault}" if fault else ""
        if fault:
            self._diag.fault("activate_refused", self._activate_fault, ERROR)
            return _FAILURE
        self._owner.release()
        self._stop_timer.cancel()
        pair = self._guard.activate()
        if pair is None:  # a stop ramp is still under way: let it finish
            self._run_stop()
        elif not self._write(*pair):
            return _FAILURE
        self._watchdog = self.create_timer(p["command_timeout"], self._on_watchdog,
                                           clock=steady_clock())
        self._watchdog.cancel()
        self._active, self._state_label = True, "active"
        self._diag.clear_last_fault()
        self._publish_state()
        return super().on_activate(state)

    def on_deactivate(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Start the controlled stop (it continues while inactive); stop the watchdog."""
        self._active = False
        self._guard.deactivate(time.monotonic())
        self._run_stop()
        self._module.stop_watching()
        if self._watchdog is not None:
            self.destroy_timer(self._watchdog)
            self._watchdog = None
        self._state_label = "inactive"
        self._publish_state()
        return super().on_deactivate(state)

    def _release(self, label: str) -> None:
        self.shutdown_safely()
        for timer in (self._watchdog, self._poll, self._stop_timer):
            if timer is not None:
                self.destroy_timer(timer)
        for entity, destroy in ((self._sub, self.destroy_subscription),
                                (self._srv, self.destroy_service),
                                (self._applied_pub, self.destroy_publisher),
                                (self._state_pub, self.destroy_publisher)):
            if entity is not None:
                destroy(entity)
        for pub in self._pubs:
            self.destroy_lifecycle_publisher(pub)
        self._watchdog = self._poll = self._stop_timer = self._sub = self._srv = None
        self._pubs, self._applied_pub, self._state_pub = [], None, None
        self._published_state, self._state_label = "", label

    # --- statistics and diagnostics -----------------------------------------------------------
    def latency_samples_ns(self) -> Any:
        """Command stamp -> RPDO written latencies [ns], oldest first (last latency_window)."""
        return self._lat.values()

    def latency_stats(self) -> dict[str, float]:
        """``p50``, ``p99``, ``max``, ``mean`` [s] and ``n`` of :meth:`latency_samples_ns`."""
        return self._lat.stats(1e-9)

    def _fill(self) -> tuple[int, str, dict[str, Any]]:
        counters = {name: getattr(self, name) for name in COUNTERS}
        new = {k: v - self._reported.get(k, 0) for k, v in counters.items()}
        self._reported = counters
        lat = self._lat.stats(1e-3)
        module = getattr(self, "_module", None)
        status = getattr(getattr(self, "_valve", None), "last_status", None)
        values: dict[str, Any] = {
            "lifecycle_state": self._state_label,
            **guard_values(self._guard, self._params["safe_state"]), **counters,
            "latency_p50_ms": lat["p50"], "latency_p99_ms": lat["p99"],
            "latency_max_ms": lat["max"], "latency_n": lat["n"],
            "p1_measured_pa": status.p1_pa if status else float("nan"),
            "p2_measured_pa": status.p2_pa if status else float("nan"),
            "module_nmt_state": module.state if module else None,
            "frames_rejected": self._decoder.total_rejected if module else 0,
        }
        level, message = driver_status(
            self._guard, active=self._active, lifecycle=self._state_label,
            unreachable=bool(new["bus_errors"]) or (
                self._active and module is not None and module.lost),
            activate_fault=self._activate_fault, new_stale=new["rejected_stale"])
        return LEVELS[level], message, values


def main(argv: list[str] | None = None) -> int:
    """Console script ``valve_driver``: run the node until Ctrl-C/SIGTERM, then safe state."""
    return run_node(ValveDriver, argv, prog="valve_driver", description=DESCRIPTION,
                    specs=PARAMS)


if __name__ == "__main__":
    sys.exit(main())
