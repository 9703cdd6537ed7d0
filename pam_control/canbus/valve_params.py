"""The valve driver's parameters, their cross-check and the guard settings they make (no rclpy).

:data:`VALVE_DRIVER_PARAMS` is the ``ParamSpec`` table of ``valve_driver`` without the shared
``can.*`` specs (the node appends those: ``pam_control.nodes.can_params``); meanings, units and
ranges: ``msg_docs/valve_driver.md``. :func:`cross_check` refuses inconsistent combinations and
:func:`guard_config` turns a parameter set into the
:class:`~pam_control.canbus.valve_guard.GuardConfig` taken on configure (SI: Pa, s; stamps in ns).
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from typing import Any

from pam_control.canbus.ramp import DC_GAIN_DEG_PER_KPA, SCURVE_MARGIN, stop_rate
from pam_control.canbus.valve_guard import GuardConfig
from pam_control.core.joint import JOINT_PRESSURE_PARAMS
from pam_control.core.params import ParamSpec

__all__ = ["REMOVED_PARAMS", "SAFE_STATES", "VALVE_DRIVER_PARAMS", "cross_check",
           "guard_config", "removed_params_error", "safe_pressure"]

SAFE_STATES = ("p0", "vent")

VALVE_DRIVER_PARAMS: tuple[ParamSpec, ...] = (
    ParamSpec("autostart", True, "configure + activate at start; false: a lifecycle manager "
              "(bringup) drives the transitions", read_only=True),
    *JOINT_PRESSURE_PARAMS,  # joint.p0 (P0 of Eq. 1), joint.ambient_pressure: joint.yaml
    ParamSpec("p_min", 0.0, "lowest set pressure of each regulator, gauge; commands with "
              "P0 - |dP| below it are refused", range=(0.0, 1e6), units="Pa"),
    ParamSpec("p_max", 400e3, "highest set pressure of each regulator, gauge; commands with "
              "P0 + |dP| above it are refused", range=(0.0, 1e6), units="Pa"),
    ParamSpec("max_command_age", 0.020, "drop commands whose stamp is older than this vs. the "
              "ROS clock (the watchdog handles the silence); at most command_timeout is useful: "
              "a dropped command is newer than the applied one it leaves in place",
              range=(1e-4, 1.0), units="s"),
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
)
"""The driver's own parameters (the node adds the ``can.*`` specs)."""

REMOVED_PARAMS: dict[str, str] = {
    "p0": "P0 is the joint description's joint.p0 (config/joint.yaml, read by the valve "
          "driver, the controller and identify alike)",
}
"""Parameters the driver no longer has -> where their value lives now."""


def removed_params_error(names: Iterable[str]) -> str | None:
    """Return why a parameter file setting one of :data:`REMOVED_PARAMS` is refused, or None.

    rcl ignores undeclared parameters silently: an old YAML with ``p0: 180000.0`` would leave
    P0 at the joint description's value without a word.
    """
    found = sorted(set(names) & set(REMOVED_PARAMS))
    if not found:
        return None
    return "; ".join(f"parameter {name!r} was removed: {REMOVED_PARAMS[name]}" for name in found)


def safe_pressure(v: Mapping[str, Any]) -> float:
    """Return the safe set pressure [Pa] of both muscles (``joint.p0``; ``p_min`` for ``vent``)."""
    return v["joint.p0"] if v["safe_state"] == "p0" else v["p_min"]


def cross_check(v: Mapping[str, Any]) -> str | None:
    """Return why the parameter set ``v`` is inconsistent, or None.

    Needs ``p_min <= joint.p0 <= p_max``, ``p_min < p_max``, ``can.valve_safe_pa`` equal to
    :func:`safe_pressure` (within half a wire count) and ``p_max`` encodable on the wire
    (``32767 * can.pressure_pa_per_count``). The validity of the ``can.*`` set itself is the
    node's check (``can_config_error``).
    """
    if not v["p_min"] <= v["joint.p0"] <= v["p_max"] or v["p_min"] >= v["p_max"]:
        return f"need p_min <= joint.p0 <= p_max and p_min < p_max, got {v['p_min']}, " \
               f"{v['joint.p0']}, {v['p_max']}"
    safe = safe_pressure(v)
    if abs(v["can.valve_safe_pa"] - safe) > 0.5 * v["can.pressure_pa_per_count"]:
        return (f"can.valve_safe_pa ({v['can.valve_safe_pa']:g} Pa, the valve module's own "
                f"fallback when setpoints stop) must equal the driver's safe pressure "
                f"({safe:g} Pa for safe_state={v['safe_state']}), or the module would undo the "
                "safe state 100 ms after the driver stops writing")
    if v["p_max"] > 32767 * v["can.pressure_pa_per_count"]:
        return f"p_max {v['p_max']} Pa is not encodable with can.pressure_pa_per_count"
    return None


def guard_config(v: Mapping[str, Any]) -> GuardConfig:
    """Build the :class:`GuardConfig` of a parameter set (taken on configure)."""
    return GuardConfig(
        p0=v["joint.p0"], ambient=v["joint.ambient_pressure"], p_min=v["p_min"],
        p_max=v["p_max"], safe_pa=safe_pressure(v),
        max_age_ns=int(v["max_command_age"] * 1e9), max_lead_ns=int(v["max_command_lead"] * 1e9),
        hold_s=v["watchdog_hold"],
        stop_rate=stop_rate(v["stop_max_speed"], v["stop_dc_gain"], SCURVE_MARGIN),
        stop_blend=v["stop_blend_time"], resume_tolerance=v["resume_tolerance"],
        resume_rate=v["resume_rate"],
        shutdown_max_s=v["shutdown_ramp_max"])
