"""The reference generator's parameters: the table (SI, as declared) and core objects (degrees).

No rclpy. :data:`REFERENCE_PARAMS` is the node's :class:`~pam_control.core.params.ParamSpec`
table; :func:`build_trajectory` makes the parameter-defined trajectory, :func:`limits_deg` and
:func:`tolerances_deg` the bounds and tolerances of :mod:`pam_control.core.trajectory_input`,
and :func:`check_parameters` is the whole cross-check the node runs on every parameter change
(a refused change keeps the old values): horizon coverage, the bounds' consistency, and the
parameter trajectory checked against the bounds over :func:`precheck_span`.
"""

from __future__ import annotations

import math
from typing import Any

from pam_control.core.params import ParamSpec
from pam_control.core.trajectories import MIXED_SINE_A1_DEG, make_trajectory
from pam_control.core.trajectory_input import ReferenceLimits, Tolerances
from pam_control.core.units import DEG_PER_RAD, RAD_PER_DEG

__all__ = ["KINDS", "PRECHECK_SPAN", "REFERENCE_PARAMS", "SHAPE_KEYS", "build_trajectory",
           "check_parameters", "limits_deg", "precheck_span", "tolerances_deg"]

KINDS: tuple[str, ...] = ("sine", "mixed_sine", "step", "ramp", "chirp", "constant")
"""Values of the ``trajectory`` parameter."""
PRECHECK_SPAN = 60.0
"""A parameter trajectory is checked against the bounds over at least this long [s] (plus its
step/ramp/chirp times); the node checks every window again before it is published."""

REFERENCE_PARAMS: tuple[ParamSpec, ...] = (
    ParamSpec("trajectory", "mixed_sine", "Reference kind (runtime changes of this and the "
              "shape parameters take effect on the next ~/start)", choices=KINDS),
    ParamSpec("amplitude", 20.0 * RAD_PER_DEG, "Amplitude; mixed_sine: of the first "
              "component (the second is 0.64 of it at half the frequency); step/ramp: "
              "final - initial", units="rad", range=(-math.pi, math.pi)),
    ParamSpec("frequency", 0.5, "Frequency (sine, mixed_sine basis, chirp start)",
              units="Hz", range=(1e-6, 50.0)),
    ParamSpec("offset", 0.0, "Offset; step/ramp: initial value; constant: the value",
              units="rad", range=(-math.pi, math.pi)),
    ParamSpec("phase", 0.0, "Phase at t = 0 (sine and chirp only)", units="rad",
              range=(-2.0 * math.pi, 2.0 * math.pi)),
    ParamSpec("frequency_end", 2.0, "Chirp end frequency", units="Hz", range=(0.0, 50.0)),
    ParamSpec("chirp_duration", 10.0, "Chirp sweep time (then steady at frequency_end)",
              units="s", range=(1e-3, 3600.0)),
    ParamSpec("step_time", 1.0, "Step: time of the step after start", units="s",
              range=(0.0, 3600.0)),
    ParamSpec("ramp_rate", 10.0 * RAD_PER_DEG, "Ramp: slope magnitude", units="rad/s",
              range=(1e-6, 100.0)),
    ParamSpec("ramp_start", 1.0, "Ramp: start time after start", units="s",
              range=(0.0, 3600.0)),
    ParamSpec("start_blend", 1.0, "~/start from a held position blends into the trajectory "
              "over this time (smoothstep, position and velocity continuous); 0 = jump",
              units="s", range=(0.0, 60.0)),
    ParamSpec("horizon", 0.5, "Look-ahead of each window (>= 1/publish_rate + "
              "2 sample_period + point_spacing)", units="s", range=(0.01, 10.0)),
    ParamSpec("publish_rate", 5.0, "Window publishing rate (steady clock); each window costs "
              "the executor ~0.2 ms, so it is kept low", units="Hz",
              range=(1.0, 1000.0), read_only=True),
    ParamSpec("point_spacing", 0.025, "Spacing of the window points; the controller "
              "interpolates positions and velocities by cubic Hermite (error < 1e-5 rad at "
              "25 ms for the paper's references)", units="s", range=(0.0005, 0.1),
              read_only=True),
    ParamSpec("sample_period", 0.005, "The loop's sample time T (the controller needs "
              "y*(t_k + T) covered)", units="s", range=(0.0005, 0.1), read_only=True),
    ParamSpec("joint_name", "pam_joint", "Joint name in the windows and in external "
              "trajectories", read_only=True),
    ParamSpec("autostart", True, "Start the trajectory at t = 0 when the node starts "
              "(else wait for ~/start or an external trajectory)", read_only=True),
    ParamSpec("joint_limit", 1.0, "The controller's protective-stop angle |theta| "
              "(config/joint.yaml); the reference's range must lie inside it", units="rad",
              range=(0.01, 2.0 * math.pi), read_only=True),
    ParamSpec("joint.min_position", -0.8, "Range of motion of the reference: lowest angle "
              "(config/joint.yaml; inside +-joint_limit)", units="rad",
              range=(-2.0 * math.pi, 2.0 * math.pi), read_only=True),
    ParamSpec("joint.max_position", 0.8, "Range of motion of the reference: highest angle "
              "(config/joint.yaml)",
              units="rad", range=(-2.0 * math.pi, 2.0 * math.pi), read_only=True),
    ParamSpec("joint.max_velocity", 5.0, "Largest reference speed (config/joint.yaml; mixed sine "
              "peaks at 1.45 rad/s, the default chirp at 4.4 rad/s)", units="rad/s",
              range=(1e-3, 100.0), read_only=True),
    ParamSpec("reference.max_step", 0.0873, "Largest change of the reference over one "
              "sample_period (5 deg; a step trajectory larger than this is refused)",
              units="rad", range=(1e-6, 2.0 * math.pi), read_only=True),
    ParamSpec("reference.max_stamp_age", 1.0, "External trajectories stamped longer ago than "
              "this are refused (0 = no limit; a zero stamp means now)", units="s",
              range=(0.0, 3600.0), read_only=True),
    ParamSpec("joint_state_timeout", 0.1, "A joint_states sample older than this is not the "
              "current angle (then trajectories start from the current reference)", units="s",
              range=(1e-3, 10.0)),
    ParamSpec("tolerance.path", 0.1745, "Path tolerance |theta - theta*| while an external "
              "trajectory runs (0 = unchecked); violated: hold and report", units="rad",
              range=(0.0, 2.0 * math.pi)),
    ParamSpec("tolerance.goal", 0.0175, "Goal tolerance |theta - theta_end| (0 = unchecked)",
              units="rad", range=(0.0, 2.0 * math.pi)),
    ParamSpec("tolerance.stopped_velocity", 0.05, "Largest |dtheta/dt| for the goal to count "
              "as reached (0 = unchecked)", units="rad/s", range=(0.0, 100.0)),
    ParamSpec("tolerance.goal_time", 1.0, "Time after the trajectory's end to reach the goal "
              "(0 = wait indefinitely)", units="s", range=(0.0, 3600.0)),
)
"""The reference generator's parameters (SI units, as declared on the node)."""

SHAPE_KEYS: tuple[str, ...] = ("trajectory", "amplitude", "frequency", "offset", "phase",
                               "frequency_end", "chirp_duration", "step_time", "ramp_rate",
                               "ramp_start")
"""Parameters that define the parameter trajectory (a change applies on the next ``~/start``)."""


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
