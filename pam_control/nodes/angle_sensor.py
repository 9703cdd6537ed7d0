r"""angle_sensor: the loop's 200 Hz sampling clock; potentiometer ADC over CAN -> ``joint_states``.

Each steady-clock tick reads the ROS clock (the sample stamp), sends SYNC, waits up to
``sample_timeout`` for the ADC module's TPDO1 answering it, checks it and publishes

.. math:: \theta = d \, (c - c_0) \, k

(``c`` counts, ``c_0 = calibration.offset_counts``, ``k = calibration.rad_per_count`` [rad],
``d = calibration.direction``) with a velocity filtered by
:class:`pam_control.core.velocity_filter.VelocityFilter` (first-order low-pass of the
backward difference, cut-off ``velocity_cutoff``); ``effort`` stays empty. A missing,
flagged or out-of-range reading publishes nothing: it is counted and reported on
``/diagnostics`` (WARN, ERROR after ``max_consecutive_misses``).
Details: ``msg_docs/angle_sensor.md``.
"""

from __future__ import annotations

import sys
from typing import Any

import can
from rclpy.lifecycle import LifecycleState, TransitionCallbackReturn
from sensor_msgs.msg import JointState

from pam_control.canbus.bus import CanBusError
from pam_control.canbus.client import AdcClient, await_module, drain
from pam_control.canbus.codec import ADC_STATUS_OVERRANGE, ADC_STATUS_SENSOR_FAULT, FrameDecoder
from pam_control.canbus.watch import ModuleWatch
from pam_control.core.params import ParamSpec
from pam_control.core.velocity_filter import VelocityFilter
from pam_control.nodes.can_params import (
    can_config,
    can_config_error,
    can_param_specs,
    open_can_bus,
)
from pam_control.nodes.diagnostics import ERROR, OK, WARN, Diagnostics, Throttle
from pam_control.nodes.lifecycle import ReleasingLifecycleNode
from pam_control.nodes.params import ParameterTable
from pam_control.nodes.qos import QOS_CONTROL, steady_clock
from pam_control.nodes.runtime import run_node

DESCRIPTION = ("Owns the 200 Hz sampling clock: SYNC, ADC TPDO over CAN, calibration, "
               "sensor_msgs/JointState on joint_states.")
HOUSEKEEPING_PERIOD = 0.05
"""Period [s] of the heartbeat check (and of draining the bus while inactive)."""
RAD_PER_COUNT = 4.71238898038469 / 4096
"""Default calibration: 270 deg potentiometer over 4096 counts (rig preset ``paper``)."""
_BAD_STATUS = ADC_STATUS_OVERRANGE | ADC_STATUS_SENSOR_FAULT
_SUCCESS = TransitionCallbackReturn.SUCCESS
_FAILURE = TransitionCallbackReturn.FAILURE
MISS_KINDS = ("timeout", "invalid", "out_of_range", "bus_error")


def _check_direction(value: int) -> str | None:
    return None if value in (1, -1) else f"calibration.direction must be +1 or -1, got {value}"


PARAMS: tuple[ParamSpec, ...] = (
    ParamSpec("autostart", True, "configure + activate at start; false: a lifecycle manager "
              "(bringup) drives the transitions", read_only=True),
    ParamSpec("joint_name", "pam_joint", "JointState.name[0]", read_only=True),
    ParamSpec("sample_period", 0.005, "sampling period T (steady-clock timer)",
              range=(5e-4, 1.0), units="s", read_only=True),
    ParamSpec("sample_timeout", 0.002, "longest wait for the ADC answer to a SYNC",
              range=(1e-4, 0.5), units="s"),
    ParamSpec("calibration.offset_counts", 2048.0, "ADC counts at theta = 0",
              range=(0.0, 65535.0), units="counts"),
    ParamSpec("calibration.rad_per_count", RAD_PER_COUNT, "angle per ADC count",
              range=(1e-9, 1.0), units="rad/count"),
    ParamSpec("calibration.direction", 1, "+1 or -1: sign of theta per count",
              check=_check_direction),
    ParamSpec("calibration.min_counts", 1, "lowest plausible reading (the rails mean an open or "
              "shorted wiper)", range=(0, 65535), units="counts"),
    ParamSpec("calibration.max_counts", 4094, "highest plausible reading", range=(0, 65535),
              units="counts"),
    ParamSpec("velocity_cutoff", 10.0, "cut-off of the first-order low-pass on the backward "
              "difference that gives JointState.velocity (1 ADC count is 0.23 rad/s raw at "
              "5 ms; 10 Hz: 0.062 rad/s, 16 ms delay)", range=(0.1, 1000.0), units="Hz"),
    ParamSpec("max_consecutive_misses", 3, "consecutive missing/invalid samples before ERROR",
              range=(1, 100000)),
    ParamSpec("heartbeat_timeout", 0.35, "ADC module heartbeat consumer time",
              range=(0.01, 65.0), units="s", read_only=True),
    *can_param_specs(),
)


#: Parameters that map counts to the angle: changing one under closed loop steps θ or flips
#: the feedback's sign, so they change only while the sensor is inactive.
_CALIBRATION = ("calibration.offset_counts", "calibration.rad_per_count",
                "calibration.direction")


def _cross_check(v: dict[str, Any]) -> str | None:
    if v["sample_timeout"] >= v["sample_period"]:
        return f"sample_timeout {v['sample_timeout']} must be < sample_period {v['sample_period']}"
    top = (1 << v["can.adc_bits"]) - 1
    if not v["calibration.min_counts"] < v["calibration.max_counts"] <= top:
        return f"need calibration.min_counts < calibration.max_counts <= {top} (can.adc_bits)"
    return can_config_error(v, heartbeat_timeout_s=v["heartbeat_timeout"])


class AngleSensor(ReleasingLifecycleNode):
    """Lifecycle node sampling the joint angle over CAN; see the module doc.

    Parameters
    ----------
    **kwargs
        Passed to :class:`rclpy.node.Node` (``context``, ``namespace``,
        ``parameter_overrides``, ...).
    """

    def __init__(self, **kwargs: Any) -> None:
        super().__init__("angle_sensor", **kwargs)
        self._active = False
        self._params = ParameterTable(self, PARAMS, self._check_change, self._on_params)
        self._clock = self.get_clock()
        self._bus: can.BusABC | None = None
        self._active = False
        self._state_label = "unconfigured"
        self._tick: Any = None
        self._housekeeping: Any = None
        self._pub: Any = None
        self.samples = self.consecutive_misses = 0
        self.misses = dict.fromkeys(MISS_KINDS, 0)
        self._reported_misses = 0
        self._last_ns = 0
        self._last_theta = 0.0
        self._last_counts = -1
        self._throttle = Throttle(1.0)
        self._velocity = VelocityFilter(self._params["velocity_cutoff"])
        self._on_params({})
        self._diag = Diagnostics(self, self._fill, hardware_id=(
            f"{self._params['can.interface']}:{self._params['can.channel']}"
            f"/node {self._params['can.adc_node_id']:#x}"))
        self._msg = JointState(name=[self._params["joint_name"]], position=[0.0],
                               velocity=[0.0])
        if self._params["autostart"] and self.trigger_configure() == _SUCCESS:
            self.trigger_activate()

    def _check_change(self, proposed: dict[str, Any]) -> str | None:
        """Refuse calibration changes while active: a step in θ, or a sign flip of the feedback."""
        if self._active:
            changed = [k for k in _CALIBRATION if proposed[k] != self._params.values[k]]
            if changed:
                return (f"{', '.join(changed)} can only change while the sensor is inactive "
                        "(deactivate it first): under closed loop it would step the angle or "
                        "flip the sign of the feedback")
        return _cross_check(proposed)

    def _on_params(self, changed: dict[str, Any]) -> None:
        p = self._params
        self._timeout = p["sample_timeout"]
        self._offset = p["calibration.offset_counts"]
        self._gain = p["calibration.direction"] * p["calibration.rad_per_count"]
        self._cmin, self._cmax = p["calibration.min_counts"], p["calibration.max_counts"]
        self._max_misses = p["max_consecutive_misses"]
        self._velocity.cutoff_hz = p["velocity_cutoff"]

    # --- hot path -------------------------------------------------------------------------
    def _on_tick(self) -> None:
        bus = self._bus
        if not self._active or bus is None:
            return
        try:
            drain(bus, self._decoder, self._module.handle)
            stamp_ns = self._clock.now().nanoseconds
            reading = self._adc.request_sample(bus, self._timeout)
        except (can.CanError, OSError) as exc:
            self._miss("bus_error", f"CAN bus error: {exc}")
            return
        if reading is None:
            self._miss("timeout", f"no ADC answer within {self._timeout * 1e3:.1f} ms of SYNC")
            return
        if reading.status & _BAD_STATUS:
            self._miss("invalid", f"ADC status {reading.status:#04x} (sensor fault/overrange)")
            return
        counts = reading.counts
        if counts < self._cmin or counts > self._cmax:
            self._miss("out_of_range", f"ADC counts {counts} outside "
                       f"[{self._cmin}, {self._cmax}]")
            return
        theta = self._gain * (counts - self._offset)
        if not self._last_ns:  # first sample since activation
            self._velocity.reset()
        msg = self._msg
        msg.velocity[0] = self._velocity.update(stamp_ns, theta)
        msg.position[0] = theta
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(stamp_ns, 1_000_000_000)
        self._pub.publish(msg)
        self._last_ns, self._last_theta, self._last_counts = stamp_ns, theta, counts
        self.samples += 1
        self.consecutive_misses = 0

    def _miss(self, kind: str, message: str) -> None:
        self.misses[kind] += 1
        self.consecutive_misses += 1
        n = self.consecutive_misses
        level = ERROR if n >= self._max_misses or kind == "bus_error" else WARN
        if self._throttle(f"{kind}{level}"):
            self._diag.fault(kind, f"sample missed ({n} in a row): {message}", level)

    def _on_housekeeping(self) -> None:
        if self._bus is None:
            return
        try:
            if not self._active:
                drain(self._bus, self._decoder, self._module.handle)
                return
            fault = self._module.check(self._bus)
        except (can.CanError, OSError) as exc:
            fault = f"CAN bus error: {exc}"
        if fault and self._throttle("heartbeat"):
            self._diag.fault("heartbeat", fault, ERROR if self._module.lost else WARN)

    # --- lifecycle ----------------------------------------------------------------------------
    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Open the bus; create the publisher and the housekeeping timer."""
        p = self._params
        try:
            cfg = can_config(p.values, heartbeat_timeout_s=p["heartbeat_timeout"])
            adc = cfg.adc_node_id
            self._bus = open_can_bus(p.values, receive_ids=(
                cfg.adc_tpdo_id, cfg.heartbeat_id(adc), cfg.emcy_id(adc)))
        except (CanBusError, ValueError) as exc:
            self._diag.fault("bus_open", str(exc), ERROR)
            return _FAILURE
        self._decoder = FrameDecoder(cfg)
        self._module = ModuleWatch(cfg, cfg.adc_node_id, p["heartbeat_timeout"])
        self._adc = AdcClient(cfg, decoder=self._decoder, on_frame=self._module.handle)
        self._pub = self.create_lifecycle_publisher(JointState, "joint_states", QOS_CONTROL)
        self._housekeeping = self.create_timer(
            HOUSEKEEPING_PERIOD, self._on_housekeeping, clock=steady_clock())
        self._state_label = "inactive"
        return _SUCCESS

    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Check the ADC module is on the bus, NMT start it and start the sampling timer."""
        try:
            fault = await_module(self._bus, self._decoder, self._module.monitor,
                                 self._module.node_id, self._params["heartbeat_timeout"],
                                 what="ADC module")
            if fault is None:
                self._module.start(self._bus)
        except (can.CanError, OSError) as exc:
            fault = f"NMT start failed: {exc}"
        if fault:
            self._diag.fault("activate_refused", f"activate refused: {fault}", ERROR)
            return _FAILURE
        self._last_ns = 0
        self.consecutive_misses = 0
        self._active = True
        self._tick = self.create_timer(
            self._params["sample_period"], self._on_tick, clock=steady_clock())
        self._state_label = "active"
        return super().on_activate(state)

    def on_deactivate(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Stop sampling."""
        self._active = False
        self._module.stop_watching()
        if self._tick is not None:
            self.destroy_timer(self._tick)
            self._tick = None
        self._state_label = "inactive"
        return super().on_deactivate(state)




    def _release(self, label: str) -> None:
        self.shutdown_safely()
        for timer in (self._tick, self._housekeeping):
            if timer is not None:
                self.destroy_timer(timer)
        self._tick = self._housekeeping = None
        if self._pub is not None:
            self.destroy_lifecycle_publisher(self._pub)
            self._pub = None
        self._state_label = label

    def shutdown_safely(self) -> None:
        """Stop sampling and close the bus (no ROS calls: safe when the context is gone)."""
        self._active = False
        bus, self._bus = getattr(self, "_bus", None), None
        if bus is not None:
            try:
                bus.shutdown()
            except Exception:  # noqa: BLE001 - best effort on the way out
                pass

    def destroy_node(self) -> None:
        """Close the bus, then destroy the ROS entities."""
        self.shutdown_safely()
        super().destroy_node()

    def _fill(self) -> tuple[int, str, dict[str, Any]]:
        total = sum(self.misses.values())
        new, self._reported_misses = total - self._reported_misses, total
        module = getattr(self, "_module", None)
        adc = getattr(self, "_adc", None)
        values: dict[str, Any] = {
            "lifecycle_state": self._state_label, "samples": self.samples,
            "consecutive_misses": self.consecutive_misses,
            **{f"misses.{k}": v for k, v in self.misses.items()},
            "last_counts": self._last_counts, "last_theta_rad": self._last_theta,
            "stale_answers": adc.stale if adc else 0,
            "module_nmt_state": module.state if module else None,
            "frames_rejected": self._decoder.total_rejected if module else 0,
        }
        if self._active and self.consecutive_misses >= self._max_misses:
            return ERROR, f"no valid angle for {self.consecutive_misses} samples", values
        if self._active and module is not None and module.lost:
            return ERROR, "ADC module heartbeat lost", values
        if new:
            return WARN, f"{new} samples missed since the last report", values
        return OK, self._state_label, values


def main(argv: list[str] | None = None) -> int:
    """Console script ``angle_sensor``: run the node until Ctrl-C/SIGTERM."""
    return run_node(AngleSensor, argv, prog="angle_sensor", description=DESCRIPTION,
                    specs=PARAMS)


if __name__ == "__main__":
    sys.exit(main())
