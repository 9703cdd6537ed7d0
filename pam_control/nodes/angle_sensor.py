r"""angle_sensor: the loop's 200 Hz sampling clock; potentiometer ADC over CAN -> ``joint_states``.

Each steady-clock tick reads the ROS clock (the sample stamp), sends SYNC, waits up to
``sample_timeout`` for the ADC module's TPDO1 answering it, checks it and publishes

.. math:: \theta = d \, (c - c_0) \, k

(``c`` counts, ``c_0 = calibration.offset_counts``, ``k = calibration.rad_per_count`` [rad],
``d = calibration.direction``) with a velocity filtered by
:class:`pam_control.core.velocity_filter.VelocityFilter` (first-order low-pass of the
backward difference, cut-off ``velocity_cutoff``); ``effort`` stays empty. A missing,
flagged or out-of-range reading publishes nothing: it is counted and reported on
``/diagnostics`` (WARN, ERROR after ``max_consecutive_misses``). The parameter table, the
checks, the calibration (:class:`pam_control.core.joint.AdcCalibration`), the filter and the
counters are the pure :mod:`pam_control.canbus.angle_sampler`; this node owns the bus, the
lifecycle, the timers and the messages. Details: ``msg_docs/angle_sensor.md``.
"""

from __future__ import annotations

import sys
from typing import Any

import can
from rclpy.lifecycle import LifecycleState, TransitionCallbackReturn
from sensor_msgs.msg import JointState

from pam_control.canbus.angle_sampler import (
    ANGLE_SENSOR_PARAMS,
    MISS_KINDS,
    RAD_PER_COUNT,
    AngleSampler,
    Miss,
    calibration_change_error,
    cross_check,
)
from pam_control.canbus.bus import CanBusError
from pam_control.canbus.client import AdcClient, await_module, drain
from pam_control.canbus.codec import FrameDecoder
from pam_control.canbus.watch import ModuleWatch
from pam_control.core.params import ParamSpec
from pam_control.nodes.can_params import (
    can_config,
    can_config_error,
    can_param_specs,
    canopen_param_specs,
    configure_module_over_sdo,
    open_can_bus,
    sdo_response_id,
)
from pam_control.nodes.diagnostics import ERROR, LEVELS, WARN, Diagnostics, Throttle
from pam_control.nodes.lifecycle import ReleasingLifecycleNode
from pam_control.nodes.params import ParameterTable
from pam_control.nodes.qos import QOS_CONTROL, set_stamp, steady_timer
from pam_control.nodes.runtime import run_node

__all__ = ["MISS_KINDS", "PARAMS", "RAD_PER_COUNT", "AngleSensor", "main"]

DESCRIPTION = ("Owns the 200 Hz sampling clock: SYNC, ADC TPDO over CAN, calibration, "
               "sensor_msgs/JointState on joint_states.")
HOUSEKEEPING_PERIOD = 0.05
"""Period [s] of the heartbeat check (and of draining the bus while inactive)."""
_SUCCESS = TransitionCallbackReturn.SUCCESS
_FAILURE = TransitionCallbackReturn.FAILURE
PARAMS: tuple[ParamSpec, ...] = (*ANGLE_SENSOR_PARAMS, *can_param_specs(),
                                 *canopen_param_specs("adc"))


def _cross_check(v: dict[str, Any]) -> str | None:
    return cross_check(v) or can_config_error(v, heartbeat_timeout_s=v["heartbeat_timeout"])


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
        self._state_label = "unconfigured"
        self._tick: Any = None
        self._housekeeping: Any = None
        self._pub: Any = None
        self._throttle = Throttle(1.0)
        self.sampler = AngleSampler(self._params.values)
        self._diag = Diagnostics(self, self._fill, hardware_id=(
            f"{self._params['can.interface']}:{self._params['can.channel']}"
            f"/node {self._params['can.adc_node_id']:#x}"))
        self._msg = JointState(name=[self._params["joint_name"]], position=[0.0],
                               velocity=[0.0])
        if self._params["autostart"]:
            self.autostart()

    samples = property(lambda self: self.sampler.samples, doc="Published samples.")
    consecutive_misses = property(lambda self: self.sampler.consecutive_misses,
                                  doc="Misses since the last published sample.")
    misses = property(lambda self: self.sampler.misses, doc="Misses by kind.")

    def _check_change(self, proposed: dict[str, Any]) -> str | None:
        if self._active:  # (not while the table is being declared: no self._params yet)
            reason = calibration_change_error(True, proposed, self._params.values)
            if reason:
                return reason
        return _cross_check(proposed)

    def _on_params(self, changed: dict[str, Any]) -> None:
        self.sampler.configure(self._params.values)

    # --- hot path -------------------------------------------------------------------------
    def _on_tick(self) -> None:
        bus = self._bus
        if not self._active or bus is None:
            return
        try:
            drain(bus, self._decoder, self._module.handle)
            stamp_ns = self._clock.now().nanoseconds
            reading = self._adc.request_sample(bus, self.sampler.timeout)
        except (can.CanError, OSError) as exc:
            self._report(self.sampler.miss("bus_error", f"CAN bus error: {exc}"))
            return
        sample = self.sampler.take(stamp_ns, reading)
        if isinstance(sample, Miss):
            self._report(sample)
            return
        msg = self._msg
        msg.position[0], msg.velocity[0] = sample
        set_stamp(msg.header.stamp, stamp_ns)
        self._pub.publish(msg)

    def _report(self, miss: Miss) -> None:
        if self._throttle(f"{miss.kind}{miss.level}"):
            self._diag.fault(miss.kind, miss.message, LEVELS[miss.level])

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
        """Open the bus, configure the module over SDO; create the publisher and the timer."""
        p = self._params
        try:
            cfg = can_config(p.values, heartbeat_timeout_s=p["heartbeat_timeout"])
            adc = cfg.adc_node_id
            self._bus = open_can_bus(p.values, receive_ids=(
                cfg.adc_tpdo_id, cfg.heartbeat_id(adc), cfg.emcy_id(adc), sdo_response_id(adc)))
        except (CanBusError, ValueError) as exc:
            self._diag.fault("bus_open", str(exc), ERROR)
            return _FAILURE
        fault, done = configure_module_over_sdo(self._bus, p.values, "adc", cfg)
        if fault:
            self.shutdown_safely()
            self._diag.fault("configure_refused", f"configure refused: {fault}", ERROR)
            return _FAILURE
        self.get_logger().info(f"ADC module: {done}")
        self._decoder = FrameDecoder(cfg)
        self._module = ModuleWatch(cfg, cfg.adc_node_id, p["heartbeat_timeout"])
        self._adc = AdcClient(cfg, decoder=self._decoder, on_frame=self._module.handle)
        self._pub = self.create_lifecycle_publisher(JointState, "joint_states", QOS_CONTROL)
        self._housekeeping = steady_timer(self, HOUSEKEEPING_PERIOD, self._on_housekeeping)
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
        self.sampler.restart()
        self._active = True
        self._tick = steady_timer(self, self._params["sample_period"], self._on_tick)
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
        module = getattr(self, "_module", None)
        adc = getattr(self, "_adc", None)
        level, message, values = self.sampler.status(
            self._state_label, self._active, module is not None and module.lost, {
                "stale_answers": adc.stale if adc else 0,
                "module_nmt_state": module.state if module else None,
                "frames_rejected": self._decoder.total_rejected if module else 0})
        return LEVELS[level], message, values


def main(argv: list[str] | None = None) -> int:
    """Console script ``angle_sensor``: run the node until Ctrl-C/SIGTERM."""
    return run_node(AngleSensor, argv, prog="angle_sensor", description=DESCRIPTION,
                    specs=PARAMS)


if __name__ == "__main__":
    sys.exit(main())
