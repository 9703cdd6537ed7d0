"""fake_hardware: the simulated rig behind emulated CAN modules, so the drivers run unchanged.

Hosts ``RealtimeRig(RigModel(load_preset(preset, rig_overrides), seed))`` (wall-clock
co-simulation) and the valve and ADC module emulators on the ``can.*`` bus, served by one
thread of their own. Publishes the joint's true angle and speed on ``~/true_state`` for tests
and plots (a ``JointState`` of ``joint_name``: position, velocity, no effort); the true muscle
pressures and the load mass are ``/diagnostics`` values.
python-can's ``virtual`` bus connects buses inside one process only, so on it this node must
share a process with ``valve_driver`` and ``angle_sensor`` (bringup composes them).
Details and the ``~/true_state`` layout: ``msg_docs/fake_hardware.md``.
"""

from __future__ import annotations

import sys
import time
from typing import Any

import can
import yaml
from rclpy.node import Node
from sensor_msgs.msg import JointState

from pam_control.canbus.devices import (
    FALLBACK_RAMP_PA_S,
    AdcModuleEmulator,
    DeviceHost,
    ValveModuleEmulator,
)
from pam_control.core.params import ParamSpec
from pam_control.nodes.can_params import can_config, can_param_specs, open_can_bus
from pam_control.nodes.diagnostics import ERROR, OK, WARN, Diagnostics
from pam_control.nodes.params import ParameterTable
from pam_control.nodes.qos import QOS_STREAM, set_stamp, steady_timer
from pam_control.nodes.runtime import run_node
from pam_control.rig.cosim import RealtimeRig
from pam_control.rig.physics import RigModel
from pam_control.rig.presets import PRESET_NAMES, check_value, load_preset

DESCRIPTION = ("Simulated PAM rig (rig presets) behind emulated CAN valve and ADC modules; "
               "publishes the joint's true angle and speed on ~/true_state.")


def parse_overrides(text: str) -> dict[str, Any]:
    """Parse ``rig_overrides``: a YAML (or JSON) mapping ``{RigParams field: value}``.

    Raises
    ------
    ValueError
        Not a mapping, or an unknown key / wrong type (named in the message).
    """
    try:
        doc = yaml.safe_load(text) if text.strip() else {}
    except yaml.YAMLError as exc:
        raise ValueError(f"rig_overrides is not valid YAML/JSON: {exc}") from None
    if doc is None:
        return {}
    if not isinstance(doc, dict):
        raise ValueError(f"rig_overrides must be a mapping, got {type(doc).__name__}")
    return {str(k): check_value(str(k), v) for k, v in doc.items()}


def _check_overrides(text: str) -> str | None:
    try:
        parse_overrides(text)
    except ValueError as exc:
        return str(exc)
    return None


PARAMS: tuple[ParamSpec, ...] = (
    ParamSpec("joint_name", "pam_joint", "joint name of ~/true_state (config/joint.yaml)",
              read_only=True),
    ParamSpec("preset", "paper", "rig preset of config/rig_presets.yaml", choices=PRESET_NAMES,
              read_only=True),
    ParamSpec("rig_overrides", "", "YAML/JSON mapping of RigParams fields (SI) applied over the "
              "preset, e.g. '{valve_tau: 0.01, load_mass: 2.0}'", check=_check_overrides,
              read_only=True),
    ParamSpec("seed", 0, "seed of the rig's noise generators", range=(0, 2**31 - 1),
              read_only=True),
    ParamSpec("initial_theta", 0.0, "joint angle at start (at rest, P0/P0)", range=(-1.5, 1.5),
              units="rad", read_only=True),
    ParamSpec("load_mass", -1.0, "load mass; changing it at runtime is a sudden load (Fig. 9); "
              "-1 = the preset's", range=(-1.0, 100.0), units="kg"),
    ParamSpec("true_state_period", 0.005, "period of ~/true_state (steady clock); 0 = off",
              range=(0.0, 10.0), units="s", read_only=True),
    ParamSpec("valve_fallback_ramp", FALLBACK_RAMP_PA_S, "emulated valve module: power-on rate "
              "of its linear ramp to can.valve_safe_pa on RPDO timeout / NMT stop (0 = step; "
              "object 0x2001, which the valve driver sets to can.valve_fallback_ramp_pa_s)",
              range=(0.0, 1e8), units="Pa/s", read_only=True),
    *can_param_specs(),
)


def _cross_check(v: dict[str, Any]) -> str | None:
    try:
        load_preset(v["preset"], parse_overrides(v["rig_overrides"]))
        can_config(v, heartbeat_timeout_s=max(0.3, 3.0 * v["can.heartbeat_period_s"]))
    except ValueError as exc:
        return str(exc)
    return None


class FakeHardware(Node):
    """Plain node hosting the simulated rig and its CAN module emulators.

    Parameters
    ----------
    **kwargs
        Passed to :class:`rclpy.node.Node` (``context``, ``namespace``,
        ``parameter_overrides``, ...).

    Attributes
    ----------
    rig : RealtimeRig
        The co-simulated rig (thread-safe; tests and bringup may read its true state).
    host : DeviceHost
        The module emulators' host (its ``stats()`` for diagnostics).
    """

    def __init__(self, **kwargs: Any) -> None:
        super().__init__("fake_hardware", **kwargs)
        self._params = ParameterTable(self, PARAMS, _cross_check, self._on_params)
        p = self._params
        params = load_preset(p["preset"], parse_overrides(p["rig_overrides"]))
        self._preset_load = params.load_mass
        model = RigModel(params, seed=p["seed"])
        model.reset(p["initial_theta"])
        self.rig = RealtimeRig(model)
        if p["load_mass"] >= 0.0:
            self.rig.set_load(p["load_mass"])
        cfg = can_config(p.values, heartbeat_timeout_s=max(0.3, 3.0 * p["can.heartbeat_period_s"]))
        self._bus: can.BusABC | None = open_can_bus(p.values)
        self.host = DeviceHost.for_plant(self._bus, self.rig, cfg, p["valve_fallback_ramp"])
        self.host.start()
        self._msg = JointState(name=[p["joint_name"]], position=[0.0], velocity=[0.0])
        self._pub = self.create_publisher(JointState, "~/true_state", QOS_STREAM)
        self._timer = None
        if p["true_state_period"] > 0.0:
            self._timer = steady_timer(self, p["true_state_period"], self._publish_true_state)
        self._diag = Diagnostics(self, self._fill, hardware_id=(
            f"{p['can.interface']}:{p['can.channel']} (simulated rig '{p['preset']}')"))
        self.get_logger().info(
            f"rig '{p['preset']}' on CAN {p['can.interface']}:{p['can.channel']} "
            f"(valve {cfg.valve_node_id:#x}, ADC {cfg.adc_node_id:#x})")

    def _on_params(self, changed: dict[str, Any]) -> None:
        if "load_mass" in changed:
            mass = changed["load_mass"]
            mass = self._preset_load if mass < 0.0 else mass
            self.rig.set_load(mass)
            self.get_logger().info(f"load set to {mass:g} kg")

    def _publish_true_state(self) -> None:
        """Publish the rig's true angle [rad] and speed [rad/s], stamped when that state is.

        The physics may already be past the clock read (the emulator's thread advanced it,
        or this thread waited for its lock): the stamp is the ROS time of the state's own
        model time, ``t_ros + (t_state - t_model(now))``, so finite differences of the angle
        over the stamps are the joint's speed.
        """
        mono = time.monotonic()
        ros_ns = self.get_clock().now().nanoseconds
        s = self.rig.true_state(at=mono)
        ros_ns += round((float(s["t"]) - self.rig.model_time(mono)) * 1e9)
        m = self._msg
        set_stamp(m.header.stamp, ros_ns)
        m.position[0], m.velocity[0] = s["theta"], s["omega"]
        self._pub.publish(m)

    def shutdown_safely(self) -> None:
        """Stop the emulators (thread joined, module outputs safe) and close the bus."""
        bus, self._bus = getattr(self, "_bus", None), None
        if bus is None:
            return
        try:
            host = getattr(self, "host", None)
            if host is not None:
                host.stop()
        except RuntimeError as exc:
            print(f"fake_hardware: {exc}", file=sys.stderr)
        try:
            bus.shutdown()
        except Exception:  # noqa: BLE001 - best effort on the way out
            pass

    def destroy_node(self) -> None:
        """Stop the emulators, then destroy the ROS entities."""
        self.shutdown_safely()
        super().destroy_node()

    def _fill(self) -> tuple[int, str, dict[str, Any]]:
        stats = self.host.stats()
        state = self.rig.true_state()
        valve = self.host.find(ValveModuleEmulator)
        values: dict[str, Any] = {
            "theta_rad": state["theta"], "omega_rad_s": state["omega"],
            "p1_gauge_pa": state["p1"], "p2_gauge_pa": state["p2"],
            "load_mass_kg": state["load_mass"], "at_end_stop": state["at_end_stop"],
            "late_events": state["late_events"], "max_lateness_s": state["max_lateness"],
            "valve_nmt_state": valve.state, "valve_rpdo_timeouts": valve.timeouts,
            "adc_nmt_state": self.host.find(AdcModuleEmulator).state,
            "frames_received": stats["received"], "frames_sent": stats["sent"],
            "send_errors": stats["send_errors"], "errors": stats["errors"],
        }
        if self._bus is not None and not self.host.running:
            return ERROR, f"CAN device thread stopped: {self.host.error}", values
        if state["at_end_stop"]:
            return WARN, "joint at its end stop", values
        return OK, "simulating", values


def main(argv: list[str] | None = None) -> int:
    """Console script ``fake_hardware``: run the simulated rig until Ctrl-C/SIGTERM."""
    return run_node(FakeHardware, argv, prog="fake_hardware", description=DESCRIPTION,
                    specs=PARAMS)


if __name__ == "__main__":
    sys.exit(main())
