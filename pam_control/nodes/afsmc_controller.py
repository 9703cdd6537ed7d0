r"""afsmc_controller: one pressure command per joint sample, computed by the AFSMC core.

Event-driven: the ``joint_states`` callback is the loop. For the sample :math:`y_k` stamped
:math:`t_k` it looks up :math:`y^*_k = y^*(t_k)` and :math:`y^*_{k+1} = y^*(t_k + T)` by cubic
Hermite interpolation in the newest ``reference`` window that covers :math:`t_k + T`
(:mod:`pam_control.core.reference_window`), steps
:class:`pam_control.core.controllers.JointController` (Eq. 16 in causal form, degrees and kPa)
and publishes :math:`\Delta P_k` [Pa] on ``pressure_command`` with the sample's stamp, before
anything else. State (``~/state``) and loop statistics follow; ``/diagnostics`` reports them
at 1 Hz. See ``msg_docs/afsmc_controller.md``.
"""

from __future__ import annotations

import array
import math
import sys
import time
from typing import Any

import numpy as np
from rclpy.node import Node
from sensor_msgs.msg import FluidPressure, JointState
from std_msgs.msg import Float64MultiArray, MultiArrayDimension, MultiArrayLayout
from std_srvs.srv import Trigger
from trajectory_msgs.msg import JointTrajectory

from pam_control.core.arx import TABLE1_A, TABLE1_B
from pam_control.core.controllers import (
    DEFAULT_ALPHA,
    DEFAULT_K_SW,
    DEFAULT_PHI,
    DEFAULT_PID_GAINS,
    MODES,
    JointController,
    NonFiniteMeasurementError,
    SlidingModeController,
)
from pam_control.core.reference_window import (
    COVERED,
    NO_WINDOW,
    STALE,
    ReferenceWindow,
    WindowStore,
)
from pam_control.core.units import DEG_PER_RAD, KPA_PER_PA, P0_PA, PA_PER_KPA, RAD_PER_DEG
from pam_control.nodes.common import (
    ERROR,
    OK,
    QOS_CONTROL,
    QOS_STREAM,
    WARN,
    Diagnostics,
    ParameterTable,
    ParamSpec,
    run_node,
    stamp_to_ns,
)

NODE_NAME = "afsmc_controller"

STATE_FIELDS: tuple[str, ...] = (
    "t_sample_s", "y_ref_rad", "y_rad", "e_rad", "s_rad", "p_hat_rad", "u_pa", "latency_s",
    "mode_index",
)
"""The contract's ``~/state`` fields; the rule consequents ``D_1..D_N`` [rad] follow them."""

MODE_INDEX_STOPPED = -1.0
"""``mode_index`` while the protective stop is latched (ΔP = 0 is being published)."""


def _positive(name: str) -> Any:
    def check(value: float) -> str | None:
        return None if value > 0.0 else f"{name} must be > 0, got {value}"
    return check


def _alpha(name: str) -> Any:
    def check(value: float) -> str | None:
        if 0.0 < value < 1.0:
            return None
        return f"{name} must satisfy 0 < alpha < 1 (sliding surface, Eq. 10), got {value}"
    return check


def _coefficients(name: str, nonzero_first: bool = False) -> Any:
    def check(value: list[float]) -> str | None:
        if len(value) < 1:
            return f"{name} needs at least one coefficient"
        if not all(isinstance(v, float) and math.isfinite(v) for v in value):
            return f"{name} must be finite numbers, got {list(value)}"
        if nonzero_first and value[0] == 0.0:
            return f"{name}[0] (b1) must be non-zero: Eq. 16 divides by it"
        return None
    return check


PARAMS: tuple[ParamSpec, ...] = (
    ParamSpec("mode", "afsmc", "Active controller; switches at runtime without a jump "
              "(bumpless hand-over)", choices=MODES),
    ParamSpec("model.a", list(TABLE1_A), "ARX output coefficients [a1, a2] of Eq. 9 "
              "(Table 1), model units (deg, kPa)", units="-", check=_coefficients("model.a")),
    ParamSpec("model.b", list(TABLE1_B), "ARX input coefficients [b1, b2] of Eq. 9 "
              "(Table 1), model units", units="deg/kPa",
              check=_coefficients("model.b", nonzero_first=True)),
    ParamSpec("afsmc.k_sw", DEFAULT_K_SW, "AFSMC reaching-law gain K_sw (Eq. 13, Table 2)",
              units="-", range=(0.0, 1000.0), check=_positive("afsmc.k_sw")),
    ParamSpec("afsmc.alpha", DEFAULT_ALPHA, "AFSMC sliding-surface coefficient alpha, "
              "0 < alpha < 1 (Eq. 10, Table 2)", units="-", check=_alpha("afsmc.alpha")),
    ParamSpec("afsmc.phi", DEFAULT_PHI, "AFSMC adaptation rate phi (Eq. 21, Table 2)",
              units="-", range=(0.0, 100.0), check=_positive("afsmc.phi")),
    ParamSpec("afsmc.update_weights", "previous", "Weights of the adaptive law: 'previous' = "
              "W(s_(k-1)), the weights that produced the estimate, for which the Lyapunov "
              "function of Eq. 29 provably does not increase (msg_docs/control_law.md "
              "section 9); 'current' = Eq. 21 as printed, D_k = D_(k-1) - phi s_k W(s_k), "
              "whose estimate drifts and diverged after 40-70 s in the real-time graph",
              choices=("current", "previous")),
    ParamSpec("smc.k_sw", DEFAULT_K_SW, "SMC reaching-law gain K_sw (Eq. 13)", units="-",
              range=(0.0, 1000.0), check=_positive("smc.k_sw")),
    ParamSpec("smc.alpha", DEFAULT_ALPHA, "SMC sliding-surface coefficient, 0 < alpha < 1 "
              "(Eq. 10)", units="-", check=_alpha("smc.alpha")),
    ParamSpec("pid.kp", DEFAULT_PID_GAINS["kp"], "PID proportional gain, model units",
              units="kPa/deg", range=(0.0, 1000.0)),
    ParamSpec("pid.ki", DEFAULT_PID_GAINS["ki"], "PID integral gain, model units",
              units="kPa/(deg s)", range=(0.0, 10000.0)),
    ParamSpec("pid.kd", DEFAULT_PID_GAINS["kd"], "PID derivative gain (on the measurement), "
              "model units", units="kPa s/deg", range=(0.0, 100.0)),
    ParamSpec("pid.derivative_tau", DEFAULT_PID_GAINS["derivative_tau"],
              "PID derivative filter time constant (0: unfiltered)", units="s",
              range=(0.0, 1.0)),
    ParamSpec("u_limit", P0_PA, "Command limit: |dP| <= u_limit (P0 keeps both muscle "
              "pressures >= 0, Eq. 1)", units="Pa", range=(1.0, P0_PA)),
    ParamSpec("sample_period", 0.005, "Loop sample time T: y*_{k+1} = y*(t_k + T), PID dt, "
              "missed-sample unit", units="s", range=(0.0005, 0.1), read_only=True),
    ParamSpec("joint_name", "pam_joint", "Joint to control in joint_states and reference",
              read_only=True),
    ParamSpec("joint_limit", 1.0, "Protective stop when |theta| exceeds this (latched until "
              "~/reset); keep it inside the rig's end stops", units="rad",
              range=(0.01, math.pi)),
    ParamSpec("tracking_error_limit", 0.35, "Protective stop when |y* - y| exceeds this "
              "(a following-error limit: a runaway loop is stopped long before the joint "
              "limit); 20 deg is above the 10-15 deg maximum errors the paper reports on its "
              "rig", units="rad", range=(0.001, 2.0 * math.pi)),
    ParamSpec("saturation_stop", 1.0, "Protective stop when the command stays at the "
              "u_limit for this long without a break (the divergence criterion of the "
              "experiments: a diverging loop bangs between the limits inside the joint "
              "limit); 0 = off", units="s", range=(0.0, 60.0)),
    ParamSpec("resync_tolerance", 0.0005, "A sample whose interval to the previous one "
              "differs from sample_period by more than this (late timer tick, missed sample) "
              "puts the law's history back on the 5 ms grid before the step: y(t_k - T) is "
              "interpolated from the samples (the law assumes exactly T between them)",
              units="s", range=(0.0, 0.1)),
    ParamSpec("max_sample_gap", 0.0075, "Stamp gap above which samples count as missed: "
              "floor(gap/T - 0.5) of them", units="s", range=(0.0005, 1.0)),
    ParamSpec("restart_gap", 0.02, "Stamp gap after which the controller restarts (reset): "
              "the valve driver's watchdog (command_timeout) has reached its safe state and "
              "the model history no longer holds", units="s", range=(0.001, 10.0)),
    ParamSpec("latency_warn", 0.0005, "WARN on /diagnostics when the p99 sample->command "
              "latency exceeds this (the AFSMC's stability margin)", units="s",
              range=(1e-6, 1.0)),
    ParamSpec("stats_window", 2000, "Samples kept for the latency / cost percentiles",
              range=(10, 1_000_000), read_only=True),
)

_CORE_KEYS: tuple[str, ...] = (
    "model.a", "model.b", "afsmc.k_sw", "afsmc.alpha", "afsmc.phi", "smc.k_sw", "smc.alpha",
    "pid.kp", "pid.ki", "pid.kd", "pid.derivative_tau", "u_limit", "sample_period",
)


def build_core(values: dict[str, Any]) -> JointController:
    """Build the control core from a parameter set (gains in model units, limit in Pa).

    Parameters
    ----------
    values : dict
        Parameter values by name (see :data:`PARAMS`).

    Returns
    -------
    JointController
        In ``values["mode"]``; limits ± ``u_limit`` converted to kPa.

    Raises
    ------
    ValueError
        From the core, naming the offending parameter.
    """
    u_kpa = values["u_limit"] * KPA_PER_PA
    model = {"a": list(values["model.a"]), "b": list(values["model.b"]),
             "u_min": -u_kpa, "u_max": u_kpa}
    return JointController(
        values["mode"],
        afsmc={**model, "k_sw": values["afsmc.k_sw"], "alpha": values["afsmc.alpha"],
               "phi": values["afsmc.phi"], "update_weights": values["afsmc.update_weights"]},
        smc={**model, "k_sw": values["smc.k_sw"], "alpha": values["smc.alpha"]},
        pid={"kp": values["pid.kp"], "ki": values["pid.ki"], "kd": values["pid.kd"],
             "derivative_tau": values["pid.derivative_tau"], "u_min": -u_kpa, "u_max": u_kpa},
        dt=values["sample_period"],
    )


def carry_over(old: JointController, new: JointController) -> None:
    """Hand the loop record of ``old`` to ``new`` so a gain change does not jump the command.

    ``new``'s active controller takes over with ``handover`` (as in a mode switch). The
    record is read from JointController's private fields: it has no public accessor yet.
    """
    y_past = list(getattr(old, "_y_past", ()))
    u_past = list(getattr(old, "_u_past", ()))
    e_prev = float(getattr(old, "_e_prev", 0.0))
    if not y_past or not u_past:
        return
    new.active.handover(y_past, e_prev, u_past)
    new._y_past = y_past  # noqa: SLF001 - see docstring
    new._u_past = u_past  # noqa: SLF001
    new._e_prev = e_prev  # noqa: SLF001


def decode_window(msg: JointTrajectory, joint_name: str) -> ReferenceWindow:
    """Decode a ``reference`` message into a window in model units (deg, deg/s).

    Point ``i`` is at ``header.stamp + points[i].time_from_start``; velocities are optional
    (finite differences otherwise).

    Raises
    ------
    ValueError
        Wrong joint, zero stamp, empty, non-finite or non-increasing points (the reason).
    """
    names = msg.joint_names
    if joint_name in names:
        idx = list(names).index(joint_name)
    elif len(names) == 0:
        idx = 0
    else:
        raise ValueError(f"reference is for joints {list(names)}, not {joint_name!r}")
    t0 = stamp_to_ns(msg.header.stamp)
    if t0 == 0:
        raise ValueError("reference window has a zero stamp (needs the time of points[0])")
    points = msg.points
    try:
        offsets = [p.time_from_start.sec + p.time_from_start.nanosec * 1e-9 for p in points]
        pos = [p.positions[idx] * DEG_PER_RAD for p in points]
        vel = None
        if all(len(p.velocities) > idx for p in points):
            vel = [p.velocities[idx] * DEG_PER_RAD for p in points]
    except IndexError:
        raise ValueError(f"reference points lack joint index {idx}") from None
    return ReferenceWindow.from_points(t0, offsets, pos, vel)


class _Ring:
    """Fixed-size ring of int64 samples (latency, cost), percentiles on demand."""

    def __init__(self, size: int) -> None:
        self.buf = array.array("q", bytes(8 * size))
        self.size = size
        self.n = 0

    def add(self, value: int) -> None:
        self.buf[self.n % self.size] = value
        self.n += 1

    def values(self) -> np.ndarray:
        return np.frombuffer(self.buf, dtype=np.int64)[: min(self.n, self.size)].copy()

    def stats(self) -> dict[str, float]:
        v = self.values()
        if v.size == 0:
            return {"p50": math.nan, "p99": math.nan, "max": math.nan, "n": 0}
        p50, p99 = np.percentile(v, [50.0, 99.0])
        return {"p50": float(p50), "p99": float(p99), "max": float(v.max()), "n": int(v.size)}


class AfsmcController(Node):
    """The joint's controller node.

    Parameters
    ----------
    **kwargs
        Passed to :class:`rclpy.node.Node` (``context``, ``namespace``,
        ``parameter_overrides``, ...).
    """

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(NODE_NAME, **kwargs)
        self._candidate: tuple[tuple[Any, ...], JointController] | None = None
        self.params = ParameterTable(self, PARAMS, cross_check=self._cross_check,
                                     on_change=self._on_params)
        p = self.params
        self._core = self._take_candidate(p.values)
        self._joint = p["joint_name"]
        self._period_ns = round(p["sample_period"] * 1e9)
        self._apply_limits(p.values)
        self._clock = self.get_clock()
        self._windows = WindowStore(depth=3)
        n_rules = self._core.controllers["afsmc"].fuzzy.n_rules
        self._n_state = len(STATE_FIELDS) + n_rules

        # Loop record and statistics.
        self._last_stamp_ns: int | None = None
        # the last two accepted samples (t [ns], y [deg]), for resynchronisation
        self._hist: tuple[tuple[int, float] | None, tuple[int, float] | None] = (None, None)
        self._last_abs_theta = math.nan
        self._stopped = False
        self._sat_run = 0
        self._stop_theta = math.nan
        self.counters: dict[str, int] = dict.fromkeys((
            "samples", "commands", "missed_samples", "restarts", "resyncs", "out_of_order",
            "wrong_joint", "nonfinite", "no_reference", "reference_stale", "reference_early",
            "reference_rejected", "references", "saturated", "protective_stop_samples"), 0)
        self._reported: dict[str, int] = dict(self.counters)
        self._warned: set[str] = set()
        self._latency = _Ring(p["stats_window"])
        self._cost_cmd = _Ring(p["stats_window"])
        self._cost_total = _Ring(p["stats_window"])

        # Pre-allocated messages.
        self._cmd = FluidPressure()
        self._cmd.variance = 0.0
        self._state_data = array.array("d", [math.nan] * self._n_state)
        labels = list(STATE_FIELDS) + [f"D_{i + 1}_rad" for i in range(n_rules)]
        self._state_msg = Float64MultiArray(layout=MultiArrayLayout(dim=[MultiArrayDimension(
            label=",".join(labels), size=self._n_state, stride=self._n_state)]))
        self._state_msg.data = self._state_data
        self._state_data = self._state_msg.data  # the setter copies; fill the message's own

        self._cmd_pub = self.create_publisher(FluidPressure, "pressure_command", QOS_CONTROL)
        self._state_pub = self.create_publisher(Float64MultiArray, "~/state", QOS_STREAM)
        self.create_subscription(JointTrajectory, "reference", self._on_reference, QOS_STREAM)
        self.create_subscription(JointState, "joint_states", self._on_joint_state, QOS_CONTROL)
        self.create_service(Trigger, "~/reset", self._on_reset)
        self.diagnostics = Diagnostics(self, self._fill_diagnostics, hardware_id=self._joint)

    # ------------------------------------------------------------------ parameters
    def _core_key(self, values: dict[str, Any]) -> tuple[Any, ...]:
        return tuple(tuple(v) if isinstance(v, list) else v
                     for v in (values[k] for k in _CORE_KEYS))

    def _take_candidate(self, values: dict[str, Any]) -> JointController:
        key = self._core_key(values)
        if self._candidate is not None and self._candidate[0] == key:
            core = self._candidate[1]
        else:
            core = build_core(values)
        self._candidate = None
        return core

    def _cross_check(self, values: dict[str, Any]) -> str | None:
        if values["max_sample_gap"] <= values["sample_period"]:
            return (f"max_sample_gap ({values['max_sample_gap']} s) must exceed "
                    f"sample_period ({values['sample_period']} s)")
        if values["restart_gap"] < values["max_sample_gap"]:
            return (f"restart_gap ({values['restart_gap']} s) must be >= max_sample_gap "
                    f"({values['max_sample_gap']} s)")
        current = getattr(self, "_core", None)
        key = self._core_key(values)
        if current is not None and key == self._core_key(self.params.values):
            return None
        try:
            self._candidate = (key, build_core(values))
        except ValueError as exc:
            self._candidate = None
            return str(exc)
        return None

    def _apply_limits(self, values: dict[str, Any]) -> None:
        self._joint_limit = values["joint_limit"]
        self._max_gap_ns = round(values["max_sample_gap"] * 1e9)
        self._resync_tol_ns = round(values["resync_tolerance"] * 1e9)
        self._restart_gap_ns = round(values["restart_gap"] * 1e9)
        self._u_limit_kpa = values["u_limit"] * KPA_PER_PA
        self._sat_threshold = self._u_limit_kpa * (1.0 - 1e-9)
        self._sat_stop_n = round(values["saturation_stop"] / values["sample_period"])
        self._e_limit_deg = values["tracking_error_limit"] * DEG_PER_RAD

    def _on_params(self, changed: dict[str, Any]) -> None:
        values = self.params.values
        if any(k in changed for k in _CORE_KEYS):
            new = self._take_candidate(values)
            carry_over(self._core, new)
            self._core = new
            self.get_logger().info(f"controller gains changed: {sorted(changed)}")
        elif "mode" in changed:
            self._core.set_mode(values["mode"])
            self.get_logger().info(f"mode -> {values['mode']} (bumpless)")
        self._apply_limits(values)

    # -------------------------------------------------------------------- hot path
    def _on_joint_state(self, msg: JointState) -> None:
        t_enter = time.perf_counter_ns()
        stamp = msg.header.stamp
        t_ns = stamp.sec * 1_000_000_000 + stamp.nanosec
        names = msg.name
        if len(names) == 1 and names[0] == self._joint:
            idx = 0
        elif self._joint in names:
            idx = list(names).index(self._joint)
        elif len(names) == 0 and len(msg.position) == 1:
            idx = 0
        else:
            self.counters["wrong_joint"] += 1
            return
        position = msg.position
        if idx >= len(position):
            self.counters["wrong_joint"] += 1
            return
        y_rad = position[idx]
        counters = self.counters
        last = self._last_stamp_ns
        off_grid = False
        if last is not None:
            gap = t_ns - last
            if gap <= 0:
                counters["out_of_order"] += 1
                return
            if gap > self._max_gap_ns:
                period = self._period_ns
                counters["missed_samples"] += max(0, (2 * gap - period) // (2 * period))
            if gap > self._restart_gap_ns:
                self._core.reset()
                self._hist = (None, None)
                counters["restarts"] += 1
            else:
                off_grid = abs(gap - self._period_ns) > self._resync_tol_ns
        self._last_stamp_ns = t_ns
        counters["samples"] += 1
        if not math.isfinite(y_rad):
            self._last_abs_theta = math.nan
            self._nonfinite(f"non-finite joint angle {y_rad!r} at t={t_ns * 1e-9:.6f}: "
                            "no command (valve driver holds its last/safe command)")
            return
        abs_theta = abs(y_rad)
        self._last_abs_theta = abs_theta
        if self._stopped or abs_theta > self._joint_limit:
            self._protective_stop(msg, t_ns, y_rad, t_enter)
            return
        y_now, y_next, status = self._windows.lookup(t_ns, t_ns + self._period_ns)
        if status != COVERED:
            if status == NO_WINDOW:
                counters["no_reference"] += 1
                self._warn_once("no_reference", "no reference window received yet: no "
                                "command (the valve driver holds P0)")
                return
            if status == STALE:
                counters["reference_stale"] += 1
                self._warn_once("reference_stale", "reference window no longer covers "
                                "t_k + T: holding its last point")
            else:
                counters["reference_early"] += 1
        elif self._warned:
            self._warned.discard("no_reference")
            self._warned.discard("reference_stale")
        y_deg = y_rad * DEG_PER_RAD
        if off_grid and self._hist[1] is not None:
            self._resync(t_ns, y_deg)
        try:
            u_kpa = self._core.step(y_deg, y_now, y_next)
        except NonFiniteMeasurementError as exc:
            self._nonfinite(str(exc))
            return
        self._hist = (self._hist[1], (t_ns, y_deg))
        cmd = self._cmd
        cmd.header.stamp = stamp
        cmd.fluid_pressure = u_kpa * PA_PER_KPA
        self._cmd_pub.publish(cmd)
        t_pub = self._clock.now().nanoseconds
        self._cost_cmd.add(time.perf_counter_ns() - t_enter)
        # --- after the command: statistics and state
        latency = t_pub - t_ns
        if abs(y_now - y_deg) > self._e_limit_deg:
            self._latch_stop(y_rad, f"protective stop: tracking error {y_now - y_deg:.2f} deg "
                             f"beyond tracking_error_limit {self._e_limit_deg:.2f} deg; "
                             "commanding dP = 0 until ~/reset")
        self._latency.add(latency)
        counters["commands"] += 1
        if u_kpa >= self._sat_threshold or u_kpa <= -self._sat_threshold:
            counters["saturated"] += 1
            self._sat_run += 1
            if self._sat_stop_n and self._sat_run >= self._sat_stop_n:
                self._latch_stop(
                    y_rad, f"protective stop: command saturated at +-{self._u_limit_kpa:g} kPa "
                    f"for {self._sat_run} samples without a break (the loop has diverged); "
                    "commanding dP = 0 until ~/reset")
        else:
            self._sat_run = 0
        self._warned.discard("nonfinite")
        if self._state_pub.get_subscription_count():
            c = self._core.active
            d = self._state_data
            d[0] = t_ns * 1e-9
            d[1] = y_now * RAD_PER_DEG
            d[2] = y_rad
            d[3] = c.e * RAD_PER_DEG
            d[4] = c.s * RAD_PER_DEG
            d[5] = c.p_hat * RAD_PER_DEG
            d[6] = cmd.fluid_pressure
            d[7] = latency * 1e-9
            d[8] = float(MODES.index(self._core.mode))
            n0 = len(STATE_FIELDS)
            if isinstance(c, SlidingModeController) and c.adaptive:
                for i, di in enumerate(c.D.tolist()):
                    d[n0 + i] = di * RAD_PER_DEG
            else:
                for i in range(n0, self._n_state):
                    d[i] = math.nan
            self._state_pub.publish(self._state_msg)
        self._cost_total.add(time.perf_counter_ns() - t_enter)

    def _protective_stop(self, msg: JointState, t_ns: int, y_rad: float, t_enter: int) -> None:
        """Publish ΔP = 0 (P0/P0, the valve's safe state) for this sample; latch on entry."""
        cmd = self._cmd
        cmd.header.stamp = msg.header.stamp
        cmd.fluid_pressure = 0.0
        self._cmd_pub.publish(cmd)
        t_pub = self._clock.now().nanoseconds
        self._cost_cmd.add(time.perf_counter_ns() - t_enter)
        self._latency.add(t_pub - t_ns)
        self.counters["commands"] += 1
        self.counters["protective_stop_samples"] += 1
        if not self._stopped:
            self._latch_stop(y_rad, f"protective stop: |theta| = {abs(y_rad):.4f} rad > "
                             f"joint_limit {self._joint_limit:.4f} rad; commanding dP = 0 "
                             "until ~/reset")
        if self._state_pub.get_subscription_count():
            d = self._state_data
            for i in range(self._n_state):
                d[i] = math.nan
            d[0] = t_ns * 1e-9
            d[2] = y_rad
            d[6] = 0.0
            d[7] = (t_pub - t_ns) * 1e-9
            d[8] = MODE_INDEX_STOPPED
            self._state_pub.publish(self._state_msg)

    def _resync(self, t_ns: int, y_deg: float) -> None:
        """Give the core y(t_k - T) and e(t_k - T) on the nominal grid (linear interpolation)."""
        t_grid = t_ns - self._period_ns
        older, (t2, y2) = self._hist
        if t_grid >= t2:
            y_grid = y2 + (y_deg - y2) * (t_grid - t2) / (t_ns - t2)
        elif older is not None and t_grid >= older[0]:
            t1, y1 = older
            y_grid = y1 + (y2 - y1) * (t_grid - t1) / (t2 - t1)
        else:
            y_grid = y2
        r_grid = self._windows.lookup(t_grid, t_ns)[0]
        self._core.resync(y_grid, r_grid - y_grid)
        self.counters["resyncs"] += 1

    def _latch_stop(self, y_rad: float, message: str) -> None:
        """Latch the protective stop (from the next sample on ΔP = 0) and report why."""
        self._stopped = True
        self._stop_theta = y_rad
        self._sat_run = 0
        self.diagnostics.fault("protective_stop", message)

    def _nonfinite(self, message: str) -> None:
        self.counters["nonfinite"] += 1
        if "nonfinite" not in self._warned:
            self._warned.add("nonfinite")
            self.diagnostics.fault("nonfinite", message, level=ERROR)

    def _warn_once(self, key: str, message: str) -> None:
        if key not in self._warned:
            self._warned.add(key)
            self.diagnostics.fault(key, message, level=WARN)

    # ------------------------------------------------------------------ other I/O
    def _on_reference(self, msg: JointTrajectory) -> None:
        try:
            window = decode_window(msg, self._joint)
        except ValueError as exc:
            self.counters["reference_rejected"] += 1
            self.diagnostics.fault("reference_rejected", f"reference window rejected: {exc}",
                                   level=WARN)
            return
        self._windows.add(window)
        self.counters["references"] += 1

    def _on_reset(self, request: Trigger.Request, response: Trigger.Response
                  ) -> Trigger.Response:
        if not self._stopped:
            response.success = True
            response.message = "no protective stop latched; nothing to reset"
            return response
        theta = self._last_abs_theta
        if not math.isfinite(theta) or theta > self._joint_limit:
            response.success = False
            response.message = (
                f"refused: joint angle |theta| = {theta:.4f} rad is beyond joint_limit "
                f"{self._joint_limit:.4f} rad (or unknown); bring the joint back first")
            self.get_logger().warning(response.message)
            return response
        self._stopped = False
        self._core.reset()
        self._hist = (None, None)
        self.diagnostics.clear_last_fault()
        response.success = True
        response.message = (f"protective stop cleared at |theta| = {theta:.4f} rad; "
                            f"controller reset, mode {self._core.mode}")
        self.get_logger().info(response.message)
        return response

    # ---------------------------------------------------------------- statistics
    @property
    def protective_stop(self) -> bool:
        """Whether the protective stop is latched."""
        return self._stopped

    @property
    def core(self) -> JointController:
        """The control core (for tests and tools; do not step it from outside)."""
        return self._core

    def latency_samples_ns(self) -> np.ndarray:
        """Recent sample->command latencies [ns] (ROS now after publish - sample stamp)."""
        return self._latency.values()

    def callback_cost_ns(self) -> dict[str, np.ndarray]:
        """Recent hot-path costs [ns]: ``command`` (entry -> command published), ``total``."""
        return {"command": self._cost_cmd.values(), "total": self._cost_total.values()}

    def _fill_diagnostics(self) -> tuple[int, str, dict[str, Any]]:
        c = self.counters
        since = {k: c[k] - self._reported.get(k, 0) for k in c}
        self._reported = dict(c)
        lat = self._latency.stats()
        cost = self._cost_cmd.stats()
        total = self._cost_total.stats()
        commands = max(c["commands"], 1)
        values: dict[str, Any] = {
            "mode": self._core.mode,
            "protective_stop": self._stopped,
            **{k: v for k, v in c.items()},
            "latency_p50_ms": lat["p50"] * 1e-6, "latency_p99_ms": lat["p99"] * 1e-6,
            "latency_max_ms": lat["max"] * 1e-6, "latency_n": lat["n"],
            "saturation_share": c["saturated"] / commands,
            "callback_command_p50_us": cost["p50"] * 1e-3,
            "callback_command_p99_us": cost["p99"] * 1e-3,
            "callback_command_max_us": cost["max"] * 1e-3,
            "callback_total_p50_us": total["p50"] * 1e-3,
            "callback_total_p99_us": total["p99"] * 1e-3,
        }
        warn_latency = lat["n"] > 0 and lat["p99"] * 1e-9 > self.params["latency_warn"]
        if self._stopped:
            return (ERROR, f"protective stop latched (|theta| reached "
                    f"{abs(self._stop_theta):.4f} rad > {self._joint_limit:.4f} rad): "
                    "call ~/reset", values)
        if since["nonfinite"]:
            return ERROR, f"{since['nonfinite']} non-finite samples: no command for them", values
        if since["no_reference"]:
            return WARN, "no reference: no command (valve driver holds P0)", values
        if since["reference_stale"]:
            return WARN, f"stale reference for {since['reference_stale']} samples", values
        if warn_latency:
            return (WARN, f"sample->command latency p99 {lat['p99'] * 1e-6:.3f} ms exceeds "
                    f"latency_warn {self.params['latency_warn'] * 1e3:.3f} ms", values)
        if since["missed_samples"]:
            return WARN, f"{since['missed_samples']} missed samples", values
        if c["samples"] == 0:
            return OK, "waiting for joint_states", values
        return OK, f"{self._core.mode} running", values


def main(argv: list[str] | None = None) -> int:
    """Run the afsmc_controller node (``--help`` lists the parameters)."""
    return run_node(lambda: AfsmcController(), argv, prog=NODE_NAME,
                    description=__doc__.split("\n\n")[0], specs=PARAMS)


if __name__ == "__main__":
    sys.exit(main())
