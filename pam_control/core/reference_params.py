"""The reference generator's parameters (SI, as declared) as core objects (degrees). No rclpy.

:func:`build_trajectory` makes the parameter-defined trajectory, :func:`limits_deg` and
:func:`tolerances_deg` the bounds and tolerances of :mod:`pam_control.core.trajectory_input`,
and :func:`check_parameters` is the whole cross-check the node runs on every parameter change
(a refused change keeps the old values): horizon coverage, the bounds' consistency, and the
parameter trajectory checked against the bounds over :func:`precheck_span`.
"""

from __future__ import annotations

import math
from typing import Any

from pam_control.core.trajectories import MIXED_SINE_A1_DEG, make_trajectory
from pam_control.core.trajectory_input import ReferenceLimits, Tolerances
from pam_control.core.units import DEG_PER_RAD

__all__ = ["KINDS", "PRECHECK_SPAN", "build_trajectory", "check_parameters", "limits_deg",
           "precheck_span", "tolerances_deg"]

KINDS: tuple[str, ...] = ("sine", "mixed_sine", "step", "ramp", "chirp", "constant")
"""Values of the ``trajectory`` parameter."""
PRECHECK_SPAN = 60.0
"""A parameter trajectory is checked against the bounds over at least this long [s] (plus its
step/ramp/chirp times); the node checks every window again before it is published."""


def build_trajectory(values: dict[str, Any]) -> Any:
    """Build the parameter-defined trajectory, in degrees (the core's units).

    Parameters
    ----------
    values : dict
        Parameter values by name (angles in rad, as declared).

    Returns
    -------
    TrajectoryBase
        From :func:`pam_control.core.trajectories.make_trajectory`.

    Raises
    ------
    ValueError
        Invalid combination (e.g. a non-positive frequency); the message names it.
    """
    kind = values["trajectory"]
    amp = values["amplitude"] * DEG_PER_RAD
    off = values["offset"] * DEG_PER_RAD
    if kind == "sine":
        return make_trajectory("sine", amplitude=amp, frequency=values["frequency"],
                               offset=off, phase=values["phase"])
    if kind == "mixed_sine":
        return make_trajectory("mixed_sine", frequency=values["frequency"],
                               scale=amp / MIXED_SINE_A1_DEG, offset=off)
    if kind == "step":
        return make_trajectory("step", final=off + amp, initial=off,
                               t_step=values["step_time"])
    if kind == "ramp":
        return make_trajectory("ramp", final=off + amp, initial=off,
                               rate=values["ramp_rate"] * DEG_PER_RAD,
                               t_start=values["ramp_start"])
    if kind == "chirp":
        return make_trajectory("chirp", amplitude=amp, f0=values["frequency"],
                               f1=values["frequency_end"], duration=values["chirp_duration"],
                               offset=off, phase=values["phase"])
    if kind == "constant":
        return make_trajectory("constant", value=off)
    raise ValueError(f"trajectory must be one of {list(KINDS)}, got {kind!r}")


def limits_deg(values: dict[str, Any]) -> ReferenceLimits:
    """Return the reference bounds of the parameters, in degrees (the trajectories' unit)."""
    return ReferenceLimits(
        position_min=values["joint.min_position"] * DEG_PER_RAD,
        position_max=values["joint.max_position"] * DEG_PER_RAD,
        max_velocity=values["joint.max_velocity"] * DEG_PER_RAD,
        max_step=values["reference.max_step"] * DEG_PER_RAD,
        sample_period=values["sample_period"], max_stamp_age=values["reference.max_stamp_age"])


def tolerances_deg(values: dict[str, Any]) -> Tolerances:
    """Return the path/goal tolerances of the parameters, in degrees."""
    return Tolerances(path=values["tolerance.path"] * DEG_PER_RAD,
                      goal=values["tolerance.goal"] * DEG_PER_RAD,
                      stopped_velocity=values["tolerance.stopped_velocity"] * DEG_PER_RAD,
                      goal_time=values["tolerance.goal_time"])


def precheck_span(values: dict[str, Any]) -> float:
    """How long [s] a parameter trajectory is checked before it starts (its events + 60 s)."""
    span = PRECHECK_SPAN + values["step_time"] + values["chirp_duration"]
    if values["trajectory"] == "ramp":
        span += values["ramp_start"] + abs(values["amplitude"]) / values["ramp_rate"]
    return span


def check_parameters(values: dict[str, Any]) -> str | None:
    """Return why the reference generator's parameter set ``values`` is refused, or ``None``."""
    minimum = (1.0 / values["publish_rate"] + 2.0 * values["sample_period"]
               + values["point_spacing"])
    if values["horizon"] < minimum - 1e-12:
        return (f"horizon ({values['horizon']} s) must be >= 1/publish_rate + "
                f"2 sample_period + point_spacing = {minimum:.4f} s, or windows stop "
                "covering t_k + T")
    try:
        limits = limits_deg(values)
        tolerances_deg(values)
        traj = build_trajectory(values)
    except ValueError as exc:
        return str(exc)
    limit = values.get("joint_limit", math.inf)
    if max(-values["joint.min_position"], values["joint.max_position"]) >= limit:
        return (f"the reference range [{values['joint.min_position']}, "
                f"{values['joint.max_position']}] rad must lie inside joint_limit {limit} rad "
                "(the controller's protective stop)")
    if limits.max_step < limits.max_velocity * limits.sample_period:
        return (f"reference.max_step {values['reference.max_step']} rad is below "
                f"joint.max_velocity x sample_period: it would refuse smooth references")
    reason = limits.check_trajectory(traj, 0.0, precheck_span(values))
    if reason:
        return f"{values['trajectory']} trajectory breaks the reference bounds: {reason} [deg]"
    return None
