r"""valve_driver: ``pressure_command`` (ΔP) -> Eq. 1 -> the valve module's set pressures over CAN.

.. math:: P_1 = P_0 + \Delta P, \qquad P_2 = P_0 - \Delta P \qquad (1)

each clamped to ``[p_min, p_max]`` [Pa] and written to the valve module's RPDO1. The driver is
the rig's last line of defence: it rejects non-finite and stale commands, and puts both
regulators in the safe state (``safe_state``: ``p0`` or ``vent``) when commands stop for
``command_timeout``, on deactivate, cleanup, shutdown, SIGINT and SIGTERM. Topics, parameters,
diagnostics and the safety behaviour: ``msg_docs/valve_driver.md``.
"""

from __future__ import annotations

import math
import sys
import time
from typing import Any

import can
import numpy as np
from rclpy.lifecycle import LifecycleState, TransitionCallbackReturn
from sensor_msgs.msg import FluidPressure, JointState

from pam_control.canbus.bus import CanBusError
from pam_control.canbus.client import ValveClient, drain
from pam_control.canbus.codec import CodecError, Emcy, FrameDecoder, Record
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
from pam_control.nodes.qos import QOS_CONTROL, QOS_STREAM, steady_clock
from pam_control.nodes.runtime import run_node

DESCRIPTION = ("Applies Eq. 1 (P1 = P0 + dP, P2 = P0 - dP) to pressure_command, clamps and "
               "writes the valve module over CAN; watchdog and safe state.")
SAFE_STATES = ("p0", "vent")
POLL_PERIOD = 0.01
"""Period [s] of draining received frames, heartbeat checks and refreshing a held state."""
MUSCLES = ["muscle_1", "muscle_2"]
_SUCCESS = TransitionCallbackReturn.SUCCESS
_FAILURE = TransitionCallbackReturn.FAILURE

PARAMS: tuple[ParamSpec, ...] = (
    ParamSpec("autostart", True, "configure + activate at start; false: a lifecycle manager "
              "(bringup) drives the transitions", read_only=True),
    ParamSpec("p0", P0_PA, "initial pressure P0 of Eq. 1 (both muscles at dP = 0)",
              range=(0.0, 1e6), units="Pa"),
    ParamSpec("p_min", 0.0, "lowest set pressure of each regulator", range=(0.0, 1e6),
              units="Pa"),
    ParamSpec("p_max", 400e3, "highest set pressure of each regulator", range=(0.0, 1e6),
              units="Pa"),
    ParamSpec("max_command_age", 0.010, "reject commands whose stamp is older (or further in "
              "the future) than this vs. the ROS clock", range=(1e-4, 1.0), units="s"),
    ParamSpec("command_timeout", 0.020, "watchdog: no accepted command for this long after "
              "the first one -> safe state", range=(0.002, 1.0), units="s"),
    ParamSpec("safe_state", "p0", "p0: both muscles at P0 (joint centred and stiff); vent: "
              "both at p_min (limp)", choices=SAFE_STATES),
    ParamSpec("heartbeat_timeout", 0.35, "valve module heartbeat consumer time",
              range=(0.01, 65.0), units="s", read_only=True),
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
        self._params = ParameterTable(self, PARAMS, _cross_check, self._on_params)
        self._clock = self.get_clock()
        self._bus: can.BusABC | None = None
        self._active = False
        self._state_label = "unconfigured"
        self._hold: tuple[float, float] | None = None  # refreshed by the poll when not None
        self._tripped = False
        self._applied = (math.nan, math.nan)
        self._last_stamp_ns = 0
        self._watchdog: Any = None
        self._poll: Any = None
        self._sub: Any = None
        self._pubs: list[Any] = []
        self.accepted = self.rejected_nonfinite = self.rejected_stale = self.clamped = 0
        self.watchdog_trips = self.bus_errors = 0
        self._lat = np.zeros(self._params["latency_window"], dtype=np.int64)
        self._lat_n = 0
        self._reported: dict[str, int] = {}
        self._throttle = Throttle(1.0)
        self._on_params(dict(self._params.values))
        self._diag = Diagnostics(self, self._fill, hardware_id=(
            f"{self._params['can.interface']}:{self._params['can.channel']}"
            f"/node {self._params['can.valve_node_id']:#x}"))
        self._sp_msg = JointState(name=MUSCLES, effort=[0.0, 0.0])
        self._pr_msg = JointState(name=MUSCLES, effort=[0.0, 0.0])
        if self._params["autostart"] and self.trigger_configure() == _SUCCESS:
            self.trigger_activate()

    # --- parameters -----------------------------------------------------------------------
    def _on_params(self, changed: dict[str, Any]) -> None:
        p = self._params
        self._p0, self._p_min, self._p_max = p["p0"], p["p_min"], p["p_max"]
        self._max_age_ns = int(p["max_command_age"] * 1e9)
        if "command_timeout" in changed and self._watchdog is not None:
            self._watchdog.timer_period_ns = int(p["command_timeout"] * 1e9)

    def _safe_pa(self) -> float:
        return self._p0 if self._params["safe_state"] == "p0" else self._p_min

    # --- hot path ---------------------------------------------------------------------------
    def _on_command(self, msg: FluidPressure) -> None:
        if not self._active:
            return
        dp = msg.fluid_pressure
        stamp = msg.header.stamp
        stamp_ns = stamp.sec * 1_000_000_000 + stamp.nanosec
        if not math.isfinite(dp):
            self.rejected_nonfinite += 1
            self._report("rejected_nonfinite", f"rejected non-finite pressure_command {dp}")
            return
        age = self._clock.now().nanoseconds - stamp_ns
        if age > self._max_age_ns or -age > self._max_age_ns or stamp_ns < self._last_stamp_ns:
            self.rejected_stale += 1
            self._report("rejected_stale", f"rejected stale pressure_command: age "
                         f"{age * 1e-6:.2f} ms (max {self._max_age_ns * 1e-6:.1f} ms) or older "
                         "than the last accepted one")
            return
        p1, p2, lo, hi = self._p0 + dp, self._p0 - dp, self._p_min, self._p_max
        if p1 < lo or p1 > hi or p2 < lo or p2 > hi:
            self.clamped += 1
            p1 = lo if p1 < lo else (hi if p1 > hi else p1)
            p2 = lo if p2 < lo else (hi if p2 > hi else p2)
        if not self._write(p1, p2):
            return
        self._lat[self._lat_n % self._lat.size] = self._clock.now().nanoseconds - stamp_ns
        self._lat_n += 1
        self._last_stamp_ns = stamp_ns
        self._watchdog.reset()
        self._hold = None
        self._tripped = False
        self.accepted += 1
        sp = self._sp_msg
        sp.header.stamp = stamp
        sp.effort[0] = p1
        sp.effort[1] = p2
        self._pubs[0].publish(sp)

    def _write(self, p1: float, p2: float) -> bool:
        try:
            self._valve.write_setpoints(self._bus, p1, p2)
        except (can.CanError, OSError, CodecError) as exc:
            self.bus_errors += 1
            self._report("bus_error", f"valve RPDO write failed: {exc}", ERROR)
            return False
        self._applied = (p1, p2)
        return True

    def _report(self, key: str, message: str, level: int = WARN) -> None:
        if self._throttle(key):
            self._diag.fault(key, message, level)

    # --- safety -----------------------------------------------------------------------------
    def _enter_safe(self) -> None:
        safe = self._safe_pa()
        self._hold = (safe, safe)
        self._write(safe, safe)

    def _on_watchdog(self) -> None:
        self._watchdog.cancel()
        if self._active and self._hold is None:
            self.watchdog_trips += 1
            self._tripped = True
            self._enter_safe()
            self._diag.fault("watchdog", f"no valid pressure_command for "
                             f"{self._params['command_timeout'] * 1e3:.0f} ms: safe state "
                             f"'{self._params['safe_state']}'", WARN)

    def shutdown_safely(self) -> None:
        """Write the safe state and close the bus: CAN only, safe when ROS is already gone."""
        self._active = False
        bus, self._bus = getattr(self, "_bus", None), None
        if bus is None:
            return
        try:
            safe = self._safe_pa()
            self._valve.write_setpoints(bus, safe, safe)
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
            if self._hold is not None:
                self._write(*self._hold)
            if self._active:
                fault = self._module.check(self._bus)
                if fault:
                    self._report("heartbeat", fault, ERROR if self._module.lost else WARN)
        except (can.CanError, OSError) as exc:
            self.bus_errors += 1
            self._report("bus_error", f"CAN bus error: {exc}", ERROR)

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
        """Open the bus; create publishers, the command subscription and the poll timer."""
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
        self._decoder = FrameDecoder(self._cfg)
        self._valve = ValveClient(self._cfg)
        self._module = ModuleWatch(self._cfg, self._cfg.valve_node_id, p["heartbeat_timeout"])
        self._pubs = [self.create_lifecycle_publisher(JointState, name, QOS_STREAM)
                      for name in ("valve/setpoints", "valve/pressures")]
        self._sub = self.create_subscription(
            FluidPressure, "pressure_command", self._on_command, QOS_CONTROL)
        self._poll_t = (time.monotonic(), self._clock.now().nanoseconds)
        self._poll = self.create_timer(POLL_PERIOD, self._on_poll, clock=steady_clock())
        self._state_label = "inactive"
        return _SUCCESS

    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        """NMT start the valve module, hold P0/P0, arm the watchdog (first command starts it)."""
        try:
            self._module.start(self._bus)
        except (can.CanError, OSError) as exc:
            self._diag.fault("bus_error", f"NMT start failed: {exc}", ERROR)
            return _FAILURE
        self._hold = (self._p0, self._p0)
        self._write(self._p0, self._p0)
        self._last_stamp_ns = 0
        self._watchdog = self.create_timer(
            self._params["command_timeout"], self._on_watchdog, clock=steady_clock())
        self._watchdog.cancel()
        self._active = True
        self._state_label = "active"
        return super().on_activate(state)

    def on_deactivate(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Safe state (held while inactive); stop the watchdog."""
        self._active = False
        self._enter_safe()
        self._module.stop_watching()
        if self._watchdog is not None:
            self.destroy_timer(self._watchdog)
            self._watchdog = None
        self._state_label = "inactive"
        return super().on_deactivate(state)




    def _release(self, label: str) -> None:
        self.shutdown_safely()
        self._hold = None
        for timer in (self._watchdog, self._poll):
            if timer is not None:
                self.destroy_timer(timer)
        self._watchdog = self._poll = None
        if self._sub is not None:
            self.destroy_subscription(self._sub)
            self._sub = None
        for pub in self._pubs:
            self.destroy_lifecycle_publisher(pub)
        self._pubs = []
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
                    "rejected_stale": self.rejected_stale, "clamped": self.clamped,
                    "watchdog_trips": self.watchdog_trips, "bus_errors": self.bus_errors}
        new = {k: v - self._reported.get(k, 0) for k, v in counters.items()}
        self._reported = counters
        lat = self.latency_stats()
        module = getattr(self, "_module", None)
        status = getattr(getattr(self, "_valve", None), "last_status", None)
        values: dict[str, Any] = {
            "lifecycle_state": self._state_label, "safe_state": self._params["safe_state"],
            "holding": self._hold is not None, "p1_set_pa": self._applied[0],
            "p2_set_pa": self._applied[1], **counters,
            "latency_p50_ms": lat["p50"] * 1e3, "latency_p99_ms": lat["p99"] * 1e3,
            "latency_max_ms": lat["max"] * 1e3, "latency_n": lat["n"],
            "p1_measured_pa": status.p1_pa if status else math.nan,
            "p2_measured_pa": status.p2_pa if status else math.nan,
            "module_nmt_state": module.state if module else None,
            "frames_rejected": self._decoder.total_rejected if module else 0,
        }
        if new["bus_errors"] or (self._active and module is not None and module.lost):
            return ERROR, "valve module not reachable (bus error or heartbeat lost)", values
        if self._active and self._tripped:
            return WARN, "commands stopped: safe state", values
        if new["rejected_nonfinite"] or new["rejected_stale"]:
            return WARN, "commands rejected", values
        return OK, self._state_label, values


def main(argv: list[str] | None = None) -> int:
    """Console script ``valve_driver``: run the node until Ctrl-C/SIGTERM, then safe state."""
    return run_node(ValveDriver, argv, prog="valve_driver", description=DESCRIPTION,
                    specs=PARAMS)


if __name__ == "__main__":
    sys.exit(main())
