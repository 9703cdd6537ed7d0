r"""valve_driver: ``pressure_command`` (ΔP) -> Eq. 1 -> the valve module's set pressures over CAN.

.. math:: P_1 = P_0 + \Delta P, \qquad P_2 = P_0 - \Delta P \qquad (1)

written to the valve module's RPDO1. The driver is the rig's last line of defence and trusts
nobody upstream: it accepts commands from one publisher only, refuses non-finite,
non-physical (|ΔP| beyond the pressure limits) and future-stamped commands, and brings the
joint to its safe state (``safe_state``: ``p0`` or ``vent``) by a *controlled stop*: a
jerk-limited ramp from the applied set pressures whose rate keeps the joint's speed under
``stop_max_speed`` (derivation: :mod:`pam_control.canbus.ramp`). A watchdog timeout first holds
the last applied command for ``watchdog_hold`` so that a stalled controller can resume
bumplessly. What it applied and its state are published on ``valve/applied`` and
``valve/state``. The checks and the state machine are the pure
:class:`pam_control.canbus.valve_guard.ValveGuard`; this node is its ROS/CAN shell.
Topics, parameters, states, diagnostics: ``msg_docs/valve_driver.md``.
"""

from __future__ import annotations

import math
import sys
import time
from typing import Any

import can
import numpy as np
from rcl_interfaces.msg import SetParametersResult
from rclpy.lifecycle import LifecycleState, TransitionCallbackReturn
from sensor_msgs.msg import FluidPressure, JointState
from std_msgs.msg import String
from std_srvs.srv import Trigger

from pam_control.canbus.bus import CanBusError
from pam_control.canbus.client import ValveClient, await_module, drain
from pam_control.canbus.codec import CodecError, Emcy, FrameDecoder, Record
from pam_control.canbus.ramp import DC_GAIN_DEG_PER_KPA, SCURVE_MARGIN, stop_rate
from pam_control.canbus.valve_guard import (
    HOLD,
    IDLE,
    RAMPING,
    RESUMING,
    SAFE,
    TRACKING,
    GuardConfig,
    ValveGuard,
)
from pam_control.canbus.watch import ModuleWatch
from pam_control.core.params import ParamSpec
from pam_control.core.units import P0_PA
from pam_control.nodes.can_params import (
    can_config,
    can_config_error,
    can_param_specs,
    open_can_bus,
)
from pam_control.nodes.diagnostics import ERROR, OK, WARN, Diagnostics, Throttle
from pam_control.nodes.lifecycle import ReleasingLifecycleNode
from pam_control.nodes.params import ParameterTable
from pam_control.nodes.qos import QOS_CONTROL, QOS_LATCHED, QOS_STREAM, steady_clock
from pam_control.nodes.runtime import run_node

DESCRIPTION = ("Applies Eq. 1 (P1 = P0 + dP, P2 = P0 - dP) to pressure_command from its one "
               "owner and writes the valve module over CAN; refusals, watchdog hold and "
               "controlled (speed-limited) stops to the safe state.")
SAFE_STATES = ("p0", "vent")
POLL_PERIOD = 0.01
"""Period [s] of draining received frames, heartbeat/owner checks and refreshing a held state."""
STOP_PERIOD = 0.005
"""Period [s] of the hold/ramp writes (one per loop sample)."""
MUSCLES = ["muscle_1", "muscle_2"]
_SUCCESS = TransitionCallbackReturn.SUCCESS
_FAILURE = TransitionCallbackReturn.FAILURE

PARAMS: tuple[ParamSpec, ...] = (
    ParamSpec("autostart", True, "configure + activate at start; false: a lifecycle manager "
              "(bringup) drives the transitions", read_only=True),
    ParamSpec("p0", P0_PA, "initial pressure P0 of Eq. 1 (both muscles at dP = 0)",
              range=(0.0, 1e6), units="Pa"),
    ParamSpec("p_min", 0.0, "lowest set pressure of each regulator; commands with P0 - |dP| "
              "below it are refused", range=(0.0, 1e6), units="Pa"),
    ParamSpec("p_max", 400e3, "highest set pressure of each regulator; commands with "
              "P0 + |dP| above it are refused", range=(0.0, 1e6), units="Pa"),
    ParamSpec("max_command_age", 0.010, "drop commands whose stamp is older than this vs. the "
              "ROS clock (the watchdog handles the silence)", range=(1e-4, 1.0), units="s"),
    ParamSpec("max_command_lead", 0.002, "refuse (controlled stop) commands stamped further "
              "than this in the future", range=(0.0, 0.1), units="s"),
    ParamSpec("command_timeout", 0.020, "watchdog: no accepted command for this long after "
              "the first one -> hold the applied command", range=(0.002, 1.0), units="s"),
    ParamSpec("watchdog_hold", 0.100, "after a watchdog timeout hold the last applied command "
              "this long (a stalled controller resumes bumplessly), then ramp to the safe "
              "state", range=(0.0, 1.0), units="s"),
    ParamSpec("safe_state", "p0", "p0: both muscles at P0 (joint centred and stiff); vent: "
              "both at p_min (limp)", choices=SAFE_STATES),
    ParamSpec("stop_max_speed", 30.0, "joint speed limit during a controlled stop; sets the "
              "ramp rate R = stop_max_speed / (stop_dc_gain * 1.25)", range=(1.0, 500.0),
              units="deg/s"),
    ParamSpec("stop_dc_gain", DC_GAIN_DEG_PER_KPA, "the joint's static gain d(theta)/d(dP) "
              "near P0 (rig: 0.595)", range=(0.01, 100.0), units="deg/kPa"),
    ParamSpec("stop_blend_time", 0.15, "S-curve blend of the stop ramp: the rate changes "
              "linearly over this time (about one natural period 2 pi / omega_n of the "
              "joint; 0 = linear ramp)", range=(0.0, 2.0), units="s"),
    ParamSpec("resume_tolerance", 1000.0, "after an unlatched stop (ramping/safe) commands "
              "further than this from the applied dP are approached by a slew at "
              "resume_rate (resuming), closer ones are taken at once", range=(0.0, 50e3),
              units="Pa"),
    ParamSpec("resume_rate", 25e3, "slew rate of the applied dP while resuming after an "
              "unlatched stop (linear: <= stop_max_speed / (stop_dc_gain * 2))",
              range=(1.0, 1e6), units="Pa/s"),
    ParamSpec("shutdown_ramp_max", 5.0, "longest blocking stop ramp at shutdown (a longer "
              "ramp is compressed in time to fit)", range=(0.0, 30.0), units="s"),
    ParamSpec("command_owner", "", "node name (optionally /namespace/name) allowed to "
              "publish pressure_command; empty: the first publisher after activation owns the "
              "valves until deactivation"),
    ParamSpec("heartbeat_timeout", 0.35, "valve module heartbeat consumer time; activation "
              "waits this long for the module's heartbeat", range=(0.01, 65.0), units="s",
              read_only=True),
    ParamSpec("latency_window", 12000, "command->write latency samples kept (ring buffer)",
              range=(16, 10_000_000), read_only=True),
    *can_param_specs(),
)


def _cross_check(v: dict[str, Any]) -> str | None:
    if not v["p_min"] <= v["p0"] <= v["p_max"] or v["p_min"] >= v["p_max"]:
        return f"need p_min <= p0 <= p_max and p_min < p_max, got {v['p_min']}, " \
               f"{v['p0']}, {v['p_max']}"
    safe = v["p0"] if v["safe_state"] == "p0" else v["p_min"]
    if abs(v["can.valve_safe_pa"] - safe) > 0.5 * v["can.pressure_pa_per_count"]:
        return (f"can.valve_safe_pa ({v['can.valve_safe_pa']:g} Pa, the valve module's own "
                f"fallback when setpoints stop) must equal the driver's safe pressure "
                f"({safe:g} Pa for safe_state={v['safe_state']}), or the module would undo the "
                "safe state 100 ms after the driver stops writing")
    if v["p_max"] > 32767 * v["can.pressure_pa_per_count"]:
        return f"p_max {v['p_max']} Pa is not encodable with can.pressure_pa_per_count"
    return can_config_error(v, heartbeat_timeout_s=v["heartbeat_timeout"])


def guard_config(v: dict[str, Any]) -> GuardConfig:
    """Build the :class:`GuardConfig` of a parameter set (taken on configure)."""
    return GuardConfig(
        p0=v["p0"], p_min=v["p_min"], p_max=v["p_max"],
        safe_pa=v["p0"] if v["safe_state"] == "p0" else v["p_min"],
        max_age_ns=int(v["max_command_age"] * 1e9), max_lead_ns=int(v["max_command_lead"] * 1e9),
        hold_s=v["watchdog_hold"],
        stop_rate=stop_rate(v["stop_max_speed"], v["stop_dc_gain"], SCURVE_MARGIN),
        stop_blend=v["stop_blend_time"], resume_tolerance=v["resume_tolerance"],
        resume_rate=v["resume_rate"],
        shutdown_max_s=v["shutdown_ramp_max"])


class ValveDriver(ReleasingLifecycleNode):
    """Lifecycle node writing Eq. 1 set pressures to the valve module; see the module doc.

    Parameters
    ----------
    **kwargs
        Passed to :class:`rclpy.node.Node` (``context``, ``namespace``,
        ``parameter_overrides``, ...).
    """

    def __init__(self, **kwargs: Any) -> None:
        super().__init__("valve_driver", **kwargs)
        self._params = ParameterTable(self, PARAMS, _cross_check)
        # every non-read-only parameter is a safety setting: changes only while unconfigured
        self.add_on_set_parameters_callback(self._configure_time_only)
        self.add_post_set_parameters_callback(self._log_change)
        self._clock = self.get_clock()
        self._bus: can.BusABC | None = None
        self._active = False
        self._state_label = "unconfigured"
        self._guard = ValveGuard(guard_config(self._params.values))
        self._watchdog: Any = None
        self._poll: Any = None
        self._stop_timer: Any = None
        self._sub: Any = None
        self._srv: Any = None
        self._pubs: list[Any] = []
        self._applied_pub: Any = None
        self._state_pub: Any = None
        self._published_state = ""
        self._owner_gid: tuple[int, ...] | None = None
        self._activate_fault = ""
        self._topic = ""
        self.accepted = self.rejected_nonfinite = self.rejected_stale = self.clamped = 0
        self.refused = self.watchdog_trips = self.bus_errors = self.stops = 0
        self._lat = np.zeros(self._params["latency_window"], dtype=np.int64)
        self._lat_n = 0
        self._reported: dict[str, int] = {}
        self._throttle = Throttle(1.0)
        self._diag = Diagnostics(self, self._fill, hardware_id=(
            f"{self._params['can.interface']}:{self._params['can.channel']}"
            f"/node {self._params['can.valve_node_id']:#x}"))
        self._sp_msg = JointState(name=MUSCLES, effort=[0.0, 0.0])
        self._pr_msg = JointState(name=MUSCLES, effort=[0.0, 0.0])
        self._ap_msg = FluidPressure()
        if self._params["autostart"] and self.trigger_configure() == _SUCCESS:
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
        guard = self._guard
        stamp = msg.header.stamp
        stamp_ns = stamp.sec * 1_000_000_000 + stamp.nanosec
        now_ns = self._clock.now().nanoseconds
        if self.count_publishers(self._topic) > 1 or self._owner_gid is None:
            owner_fault = self._check_owner()
            if owner_fault:
                self._refused("refused_publisher", owner_fault)
                return
        before = guard.state
        verdict = guard.command(msg.fluid_pressure, stamp_ns, now_ns, time.monotonic())
        if verdict.key == "resuming" and before != "resuming":
            self._report("resuming", f"after a stop, {guard.stop_reason}")
        if verdict.write is None:
            if verdict.refused:
                self._refused(verdict.key or "refused", verdict.reason or "")
            elif verdict.key == "rejected_stale":
                self.rejected_stale += 1
                self._report("rejected_stale", verdict.reason or "")
            elif verdict.key:
                self._report(verdict.key, verdict.reason or "")
            return
        if before in (HOLD, RAMPING, SAFE):
            self._stop_timer.cancel()
        if before != TRACKING and guard.state == TRACKING and before != IDLE:
            self.get_logger().info(f"resumed tracking from {before}")
        p1, p2 = verdict.write
        if not self._write(p1, p2, stamp):
            return
        self._lat[self._lat_n % self._lat.size] = self._clock.now().nanoseconds - stamp_ns
        self._lat_n += 1
        self._watchdog.reset()
        self.accepted += 1

    def _check_owner(self) -> str | None:
        """Return why the publishers of pressure_command are not the one owner, or None."""
        infos = self.get_publishers_info_by_topic(self._topic)
        if not infos:
            return None
        if len(infos) > 1:
            names = ", ".join(f"{i.node_namespace.rstrip('/')}/{i.node_name}" for i in infos)
            return (f"{len(infos)} publishers on {self._topic} ({names}): the valves accept one "
                    "owner only")
        info = infos[0]
        gid = tuple(info.endpoint_gid)
        owner = self._params["command_owner"]
        if owner:
            full = f"{info.node_namespace.rstrip('/')}/{info.node_name}"
            if owner not in (info.node_name, full):
                return f"publisher {full} of {self._topic} is not command_owner '{owner}'"
        elif self._owner_gid is not None and gid != self._owner_gid:
            return (f"the publisher of {self._topic} changed (now "
                    f"{info.node_namespace.rstrip('/')}/{info.node_name}): owner locked to the "
                    "first publisher until deactivation")
        self._owner_gid = gid
        return None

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
        if stamp is None:
            stamp = self._clock.now().to_msg()
        sp = self._sp_msg
        sp.header.stamp = stamp
        sp.effort[0] = p1
        sp.effort[1] = p2
        if self._pubs:
            self._pubs[0].publish(sp)
        ap = self._ap_msg
        ap.header.stamp = stamp
        ap.fluid_pressure = 0.5 * (p1 - p2)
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
        if key == "refused_nonfinite":
            self.rejected_nonfinite += 1
        self._begin_stop(f"{key}: {reason}", key)

    def _begin_stop(self, reason: str, key: str = "stop", latch: bool = True) -> None:
        """Latched controlled stop from the applied command (refusals, ~/stop, bus errors)."""
        first = self._guard.latched is None
        self._guard.stop(reason, time.monotonic(), latch=latch)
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
        reason = (f"watchdog: no valid pressure_command for "
                  f"{self._params['command_timeout'] * 1e3:.0f} ms")
        if self._active and self._guard.watchdog(time.monotonic(), reason):
            self.watchdog_trips += 1
            self._diag.fault("watchdog", f"{reason}: holding the applied command for "
                             f"{self._params['watchdog_hold'] * 1e3:.0f} ms, then a controlled "
                             f"stop to '{self._params['safe_state']}'", WARN)
            self._publish_state()
            self._run_stop()

    def _on_stop_service(self, request: Any, response: Any) -> Any:
        if not self._active:
            response.success, response.message = False, f"not active ({self._state_label})"
            return response
        self._begin_stop("stop requested on ~/stop", "stop_requested")
        response.success = True
        response.message = f"controlled stop: {self._guard.label()}"
        return response

    def shutdown_safely(self) -> None:
        """Blocking controlled stop to the safe state, then close the bus (CAN calls only).

        The ramp is the guard's (bounded by ``shutdown_ramp_max``: a longer one is compressed
        in time). Works when ROS is already gone. If a write fails the valve module's own
        (ramping) fallback takes over.
        """
        self._active = False
        bus, self._bus = getattr(self, "_bus", None), None
        if bus is None:
            return
        valve, guard = self._valve, self._guard
        ramp = guard.shutdown_ramp(time.monotonic())
        deadline = ramp.t_end + 1.0  # steps are capped (PressureRamp.step): allow some stall
        try:
            while True:
                pair = guard.tick(time.monotonic())
                if pair is None:
                    break
                if time.monotonic() > deadline:
                    pair = guard.safe_pair
                valve.write_setpoints(bus, *pair)
                guard.written(pair)
                if guard.state != RAMPING or pair == guard.safe_pair:
                    break
                time.sleep(STOP_PERIOD)
        except Exception:  # noqa: BLE001 - best effort on the way out
            pass
        try:
            bus.shutdown()
        except Exception:  # noqa: BLE001
            pass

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
        if self._guard.state == TRACKING and self._owner_gid is not None:
            fault = self._check_owner()
            if fault:
                self._refused("refused_publisher", fault)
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
            if self._active:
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
            self._cfg = can_config(p.values, heartbeat_timeout_s=p["heartbeat_timeout"])
            valve = self._cfg.valve_node_id
            self._bus = open_can_bus(p.values, receive_ids=(
                self._cfg.valve_tpdo_id, self._cfg.heartbeat_id(valve),
                self._cfg.emcy_id(valve)))
        except (CanBusError, ValueError) as exc:
            self._diag.fault("bus_open", str(exc), ERROR)
            return _FAILURE
        self._guard = ValveGuard(guard_config(p.values))
        self._decoder = FrameDecoder(self._cfg)
        self._valve = ValveClient(self._cfg)
        self._module = ModuleWatch(self._cfg, self._cfg.valve_node_id, p["heartbeat_timeout"])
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
        try:
            fault = await_module(
                self._bus, self._decoder, self._module.monitor, self._cfg.valve_node_id,
                self._params["heartbeat_timeout"], self._on_frame,
                f"valve module on {self._params['can.interface']}:{self._params['can.channel']}")
            if fault is None:
                self._module.start(self._bus)
        except (can.CanError, OSError) as exc:
            fault = f"NMT start failed: {exc}"
        if fault:
            self._activate_fault = f"activate refused: {fault}"
            self._diag.fault("activate_refused", self._activate_fault, ERROR)
            return _FAILURE
        self._activate_fault = ""
        self._owner_gid = None
        self._stop_timer.cancel()
        pair = self._guard.activate()
        if pair is None:  # a stop ramp is still under way: let it finish
            self._run_stop()
        elif not self._write(*pair):
            return _FAILURE
        self._watchdog = self.create_timer(
            self._params["command_timeout"], self._on_watchdog, clock=steady_clock())
        self._watchdog.cancel()
        self._active = True
        self._state_label = "active"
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
        self._watchdog = self._poll = self._stop_timer = None
        if self._sub is not None:
            self.destroy_subscription(self._sub)
            self._sub = None
        if self._srv is not None:
            self.destroy_service(self._srv)
            self._srv = None
        for pub in self._pubs:
            self.destroy_lifecycle_publisher(pub)
        for pub in (self._applied_pub, self._state_pub):
            if pub is not None:
                self.destroy_publisher(pub)
        self._pubs = []
        self._applied_pub = self._state_pub = None
        self._published_state = ""
        self._state_label = label

    # --- statistics and diagnostics -----------------------------------------------------------
    def latency_samples_ns(self) -> np.ndarray:
        """Command stamp -> RPDO written latencies [ns], oldest first (last latency_window)."""
        n, size = self._lat_n, self._lat.size
        if n <= size:
            return self._lat[:n].copy()
        i = n % size
        return np.concatenate((self._lat[i:], self._lat[:i]))

    def latency_stats(self) -> dict[str, float]:
        """Return ``p50``, ``p99``, ``max`` [s] and ``n`` of :meth:`latency_samples_ns`."""
        samples = self.latency_samples_ns()
        if samples.size == 0:
            return {"p50": math.nan, "p99": math.nan, "max": math.nan, "n": 0}
        p50, p99 = np.percentile(samples, (50.0, 99.0)) * 1e-9
        return {"p50": float(p50), "p99": float(p99), "max": float(samples.max()) * 1e-9,
                "n": int(samples.size)}

    def reset_latency(self) -> None:
        """Forget the latency samples (e.g. after a warm-up)."""
        self._lat_n = 0

    def _fill(self) -> tuple[int, str, dict[str, Any]]:
        counters = {"accepted": self.accepted, "rejected_nonfinite": self.rejected_nonfinite,
                    "rejected_stale": self.rejected_stale, "refused": self.refused,
                    "stops": self.stops, "watchdog_trips": self.watchdog_trips,
                    "bus_errors": self.bus_errors}
        new = {k: v - self._reported.get(k, 0) for k, v in counters.items()}
        self._reported = counters
        lat = self.latency_stats()
        module = getattr(self, "_module", None)
        status = getattr(getattr(self, "_valve", None), "last_status", None)
        guard = self._guard
        values: dict[str, Any] = {
            "lifecycle_state": self._state_label, "state": guard.state,
            "latched": guard.latched or "", "stop_reason": guard.stop_reason or "",
            "safe_state": self._params["safe_state"],
            "stop_rate_kpa_s": guard.cfg.stop_rate * 1e-3,
            "p1_set_pa": guard.applied[0], "p2_set_pa": guard.applied[1],
            "dp_applied_pa": guard.applied_dp, **counters,
            "latency_p50_ms": lat["p50"] * 1e3, "latency_p99_ms": lat["p99"] * 1e3,
            "latency_max_ms": lat["max"] * 1e3, "latency_n": lat["n"],
            "p1_measured_pa": status.p1_pa if status else math.nan,
            "p2_measured_pa": status.p2_pa if status else math.nan,
            "module_nmt_state": module.state if module else None,
            "frames_rejected": self._decoder.total_rejected if module else 0,
        }
        if new["bus_errors"] or (self._active and module is not None and module.lost):
            return ERROR, "valve module not reachable (bus error or heartbeat lost)", values
        if self._activate_fault and not self._active:
            return ERROR, self._activate_fault, values
        if guard.latched:
            return ERROR, f"stopped ({guard.state}, latched): {guard.latched}", values
        if self._active and guard.state in (HOLD, RAMPING, SAFE, RESUMING) and guard.stop_reason:
            return WARN, f"{guard.state}: {guard.stop_reason}", values
        if new["rejected_stale"]:
            return WARN, "commands rejected", values
        return OK, self._state_label, values


def main(argv: list[str] | None = None) -> int:
    """Console script ``valve_driver``: run the node until Ctrl-C/SIGTERM, then safe state."""
    return run_node(ValveDriver, argv, prog="valve_driver", description=DESCRIPTION,
                    specs=PARAMS)


if __name__ == "__main__":
    sys.exit(main())
