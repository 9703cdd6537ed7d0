r"""The loop supervisor: one control loop for the node and the offline simulation.

:class:`ControlLoop` wraps a controller (a :class:`~pam_control.core.controllers.
JointController` in the node, any registered controller offline) and does, for every joint
sample :math:`(t_k, y_k)`, what the joint_trajectory_controller's ``tolerances.hpp`` does
beside its controller:

* **sample-time bookkeeping** — out-of-order and non-finite samples are dropped; a stamp gap
  :math:`g > ` ``max_sample_gap`` counts :math:`\lfloor g/T - 1/2 \rfloor` missed samples; a
  sample off the :math:`T` grid by more than ``resync_tolerance`` puts the law's history back
  on the grid (:math:`y(t_k - T)` interpolated linearly from the last two samples); after
  missed samples a law with ``coast`` (the rig-matched law's observer) predicts through them
  with the held command instead;
* **re-entry** — after a gap above ``restart_gap`` (a stall of the controller or the sensor)
  the law takes the loop over again from the measured angle, the joint's speed and the
  command the valves applied (``handover``: bumpless; the first sample after the gap holds
  the applied command, the next gives the speed), and the reference is blended from the
  joint's angle and speed into the commanded one over ``reentry_blend`` (a cubic), so a stall
  ends in resumed tracking without braking a swinging joint to rest first;
* **reference rejoin** — a reference that covers the sample again after its last point was
  held (a stalled generator or planner) has moved on; the loop goes on from the held point
  and blends into it with the same cubic, never steps to it;
* **plausibility** — a sample off the extrapolation of the last two by more than the largest
  possible acceleration allows (``max_joint_accel``), or implying a speed above
  ``max_joint_speed``, is a spike: it is not used (the last command is held for it);
  ``implausible_limit`` of them within 100 ms, or
  a reading that does not change by one bit for ``stuck_time`` while the command moves by
  more than ``stuck_command_change``, is a sensor fault;
* **protective stops** (latched until :meth:`ControlLoop.reset_stop`) — the joint beyond
  ``joint_limit``; the following error :math:`|y^*_k - y_k|` beyond ``tracking_error_limit``,
  checked *before* the command goes out; the command saturated for ``saturation_stop`` without
  a break; a sensor fault. A stop is *controlled*: the command is held and ramped from the
  last applied value to :math:`\Delta P = 0` at ``stop_rate`` [kPa/s], which bounds the
  speed of the equilibrium angle the joint follows to ``stop_rate`` × DC gain;
* **loop statistics** — counters of every event above.

Units: angles in degrees and commands in kPa (the model's units), times in nanoseconds.
Nothing here imports rclpy.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Mapping
from dataclasses import dataclass, replace
from typing import Any, Protocol

from pam_control.core.controllers import NonFiniteMeasurementError
from pam_control.core.params import ParamSpec
from pam_control.core.reference_window import COVERED, EARLY, NO_WINDOW, STALE
from pam_control.core.units import DEG_PER_RAD, KPA_PER_PA, PA_PER_KPA

__all__ = [
    "COMMAND",
    "COUNTERS",
    "HOLD",
    "SKIP",
    "STOP",
    "SUPERVISOR_PARAMS",
    "ArrayReference",
    "ControlLoop",
    "SupervisorConfig",
    "Tick",
    "is_saturated",
    "loop_status",
    "loop_values",
    "supervisor_config",
]

COMMAND = 0
"""Tick kind: a command of the control law."""
HOLD = 1
"""Tick kind: the sample was not usable (spike), or it is the first of a re-entry after a gap;
the last (applied) command is repeated."""
STOP = 2
"""Tick kind: the protective stop is latched; the command is the stop ramp."""
SKIP = 3
"""Tick kind: no command for this sample (out of order, non-finite, no reference yet)."""

SPIKE_WINDOW_NS = 100_000_000
"""``implausible_limit`` spikes within this window [ns] are a sensor fault."""
SAME_COMMAND_KPA = 1e-6
"""An applied ΔP [kPa] this close to the last command is that command (Pa ↔ kPa round trip)."""
_ON_GRID, _OFF_GRID, _REENTER = 0, 1, 2  # sample timing seen by ControlLoop._admit
_REENTRY_HISTORY = 4  # samples of the constant-speed history handed over at a re-entry

REENTRY_SPEED_BASELINE = 0.8
"""Shortest stamp interval [periods] over which a re-entry takes the joint's speed.

One ADC count of the paper rig (0.066 deg) over 2.7 ms reads as 24 deg/s: a re-entry that took
the speed from a sensor's catch-up pair that close (measured through the graph beside a CPU
hog: 122 deg/s where the joint moved at about 75) blended the reference from it, and the joint
followed to 161 deg/s. A closer sample is held over and the speed taken at the next one."""

FIRST_ENTRY_OFFSET_DEG = 0.5
"""Largest offset |y* - y| [deg] at the loop's first sample that the law takes as it is.

Beyond it the reference has moved away from the joint before the controller's first command
(a controller that started, or was starved, after the reference generator: 0.73 s late on a
loaded machine, an 11 deg step the rig-matched law answered with 120 kPa and the joint with
2,600 deg/s into the joint limit), and the first entry blends from the joint like a re-entry."""

COUNTERS: tuple[str, ...] = (
    "samples", "commands", "missed_samples", "restarts", "resyncs", "out_of_order",
    "nonfinite", "implausible", "no_reference", "reference_stale", "reference_early",
    "saturated", "protective_stop_samples", "protective_stops", "holds", "reference_rejoins",
)
"""Loop statistics kept by :class:`ControlLoop` (see the module docstring)."""


def is_saturated(u: float, u_min: float, u_max: float) -> bool:
    """Whether a command sits at (or beyond) a limit: the one saturation rule of the package."""
    return u <= u_min or u >= u_max


class Reference(Protocol):
    """Where the loop reads :math:`y^*(t_k)` and :math:`y^*(t_k + T)` [deg].

    A reference may also offer ``preview(t_ns, period_ns, n)``: :math:`y^*(t_k + jT)` for
    j = 0 … n, or None (the loop gives it to a controller with ``preview_steps``).
    """

    def lookup(self, t_now_ns: int, t_next_ns: int) -> tuple[float, float, int]:
        """``(y_now, y_next, status)`` with the status codes of ``reference_window``."""
        ...


class ArrayReference:
    """A reference sampled on the loop's grid: ``refs[k]`` at ``t0_ns + k·period_ns`` [deg]."""

    def __init__(self, refs: list[float], t0_ns: int, period_ns: int) -> None:
        self._refs = refs
        self._t0 = t0_ns
        self._period = period_ns

    def preview(self, t_ns: int, period_ns: int, n: int) -> list[float]:
        """:math:`y^*(t + jT)`, j = 0 … n, at the nearest grid points (held at the end)."""
        last = len(self._refs) - 1
        k = (t_ns - self._t0 + self._period // 2) // self._period
        step = max(1, round(period_ns / self._period))
        return [self._refs[min(max(0, k + j * step), last)] for j in range(n + 1)]

    def lookup(self, t_now_ns: int, t_next_ns: int) -> tuple[float, float, int]:
        """Nearest grid points of both times (held at the ends)."""
        last = len(self._refs) - 1
        k = min(max(0, (t_now_ns - self._t0 + self._period // 2) // self._period), last)
        j = min(max(0, (t_next_ns - self._t0 + self._period // 2) // self._period), last)
        return self._refs[k], self._refs[j], COVERED


@dataclass(frozen=True)
class SupervisorConfig:
    """Limits and timing of the supervisor, in SI units as the node's parameters give them.

    Attributes
    ----------
    sample_period : float
        T [s].
    max_sample_gap, restart_gap, resync_tolerance : float
        Sample-time bookkeeping [s] (module docstring); ``restart_gap`` ≥ ``max_sample_gap``.
    joint_limit : float
        |θ| limit [rad] (``inf``: off).
    tracking_error_limit : float
        Following-error limit [rad] (``inf``: off).
    saturation_stop : float
        Saturated this long without a break [s] stops the loop (0: off).
    u_limit : float
        Command limit [Pa]; a command at ±u_limit is saturated.
    max_joint_speed : float
        Fastest physically possible joint speed [rad/s].
    max_joint_accel : float
        Largest physically possible joint acceleration [rad/s²] (``inf``: no spike check).
    implausible_limit : int
        Spikes within :data:`SPIKE_WINDOW_NS` that make a sensor fault (0: never).
    stuck_time : float
        A bit-identical reading this long [s] while the command moved ... (0: off)
    stuck_command_change : float
        ... by more than this [Pa] is a stuck sensor.
    stop_rate : float
        Ramp rate of the command during a stop [Pa/s] (``inf``: step to 0, the old behaviour).
    reentry_blend : float
        Shortest reference blend after a re-entry or a reset [s] (0: none).
    reentry_speed : float
        Peak speed of that blend's angle term [rad/s]: a larger distance blends for longer.
    """

    sample_period: float = 0.005
    max_sample_gap: float = 0.0075
    restart_gap: float = 0.02
    resync_tolerance: float = 0.0005
    joint_limit: float = 1.0
    tracking_error_limit: float = 0.35
    saturation_stop: float = 1.0
    u_limit: float = 200_000.0
    max_joint_speed: float = 60.0
    max_joint_accel: float = 8000.0
    implausible_limit: int = 3
    stuck_time: float = 0.25
    stuck_command_change: float = 15_000.0
    stop_rate: float = 50_000.0
    reentry_blend: float = 0.5
    reentry_speed: float = 0.5

    def __post_init__(self) -> None:
        if not self.sample_period > 0.0:
            raise ValueError(f"sample_period must be > 0, got {self.sample_period}")
        if self.max_sample_gap <= self.sample_period:
            raise ValueError(f"max_sample_gap ({self.max_sample_gap} s) must exceed "
                             f"sample_period ({self.sample_period} s)")
        if self.restart_gap < self.max_sample_gap:
            raise ValueError(f"restart_gap ({self.restart_gap} s) must be >= max_sample_gap "
                             f"({self.max_sample_gap} s)")
        if not self.stop_rate > 0.0:
            raise ValueError(f"stop_rate must be > 0, got {self.stop_rate}")

    @classmethod
    def from_values(cls, values: Mapping[str, Any]) -> SupervisorConfig:
        """Build from parameter values; keys that are absent keep their defaults."""
        names = {f for f in cls.__dataclass_fields__}
        return cls(**{k: v for k, v in values.items() if k in names})

    @classmethod
    def unsupervised(cls, sample_period: float, u_limit: float) -> SupervisorConfig:
        """Return a bookkeeping-only configuration: no stop, no plausibility check.

        For the offline experiments, where a divergence is flagged from the recorded run
        instead of being stopped.
        """
        inf = math.inf
        return cls(sample_period=sample_period, max_sample_gap=1.5 * sample_period,
                   restart_gap=inf, resync_tolerance=0.1 * sample_period, joint_limit=inf,
                   tracking_error_limit=inf, saturation_stop=0.0, u_limit=u_limit,
                   max_joint_speed=inf, max_joint_accel=inf, implausible_limit=0,
                   stuck_time=0.0, stop_rate=inf, reentry_blend=0.0)


class Tick:
    """The loop's answer for one sample (one object, reused from sample to sample).

    Attributes
    ----------
    kind : int
        :data:`COMMAND`, :data:`HOLD`, :data:`STOP` or :data:`SKIP`.
    u : float
        Command to send [kPa] (NaN for ``SKIP``).
    y_ref : float
        The reference the loop tracked at this sample [deg] (blended after a re-entry).
    fault : str or None
        Key of a fault raised by this sample (``protective_stop``, ``nonfinite``,
        ``implausible``, ``no_reference``, ``reference_stale``), else None.
    message : str
        Its human-readable reason.
    """

    __slots__ = ("fault", "kind", "message", "u", "y_ref")

    def __init__(self) -> None:
        self.kind = SKIP
        self.u = math.nan
        self.y_ref = math.nan
        self.fault: str | None = None
        self.message = ""


class ControlLoop:
    """One joint's supervised control loop (see the module docstring).

    Parameters
    ----------
    controller : object
        ``step``, ``reset``, ``handover``, ``resync`` (deg, kPa).
    config : SupervisorConfig
        Limits and timing.
    reference : Reference
        Source of :math:`y^*` [deg].
    resume : bool
        The controller is already running (its state is kept at the first sample).
    """

    def __init__(self, controller: Any, config: SupervisorConfig, reference: Reference,
                 resume: bool = False) -> None:
        self.controller = controller
        self.reference = reference
        self.counters: dict[str, int] = dict.fromkeys(COUNTERS, 0)
        self.tick = Tick()
        self.configure(config)
        self._clear()
        self._reenter = not resume

    # ------------------------------------------------------------------ configuration
    def configure(self, config: SupervisorConfig) -> None:
        """Apply new limits (takes effect at the next sample)."""
        self.config = c = config
        self._period_ns = round(c.sample_period * 1e9)
        self._max_gap_ns = round(c.max_sample_gap * 1e9)
        self._restart_gap_ns = math.inf if math.isinf(c.restart_gap) \
            else round(c.restart_gap * 1e9)
        self._resync_tol_ns = round(c.resync_tolerance * 1e9)
        self._joint_limit_deg = c.joint_limit * DEG_PER_RAD
        self._e_limit_deg = c.tracking_error_limit * DEG_PER_RAD
        self._u_lim = c.u_limit * KPA_PER_PA
        self._sat_stop_n = round(c.saturation_stop / c.sample_period)
        self._max_step_deg = c.max_joint_speed * DEG_PER_RAD
        self._max_accel_deg = c.max_joint_accel * DEG_PER_RAD
        self._reentry_speed_deg = c.reentry_speed * DEG_PER_RAD
        self._stuck_n = round(c.stuck_time / c.sample_period)
        self._stuck_du = c.stuck_command_change * KPA_PER_PA
        self._stop_step = c.stop_rate * KPA_PER_PA * c.sample_period
        self._blend_ns = round(c.reentry_blend * 1e9)

    def _clear(self) -> None:
        self._last_t: int | None = None
        self._hist: tuple[tuple[int, float] | None, tuple[int, float] | None] = (None, None)
        self._u_last = 0.0
        self._u_applied: float | None = None
        self._sat_run = 0
        self._spikes = 0
        self._spike_stamps: deque[int] = deque()
        self._stuck_y = math.nan
        self._stuck_run = 0
        self._stuck_u_lo = self._stuck_u_hi = 0.0
        self._stopped = False
        self.stop_reason = ""
        self.stop_angle = math.nan
        self._blend_d0 = 0.0
        self._blend_dv = 0.0
        self._keep_anchor = False
        self._blend_t0 = 0
        self._blend_len = 1
        self._reenter = True
        self._stale_since: int | None = None
        self._stale_held = math.nan
        self._ref_used: tuple[int, float, float] | None = None
        self.last_y = math.nan

    # ------------------------------------------------------------------------- state
    @property
    def stopped(self) -> bool:
        """Whether the protective stop is latched."""
        return self._stopped

    @property
    def last_command(self) -> float:
        """The last command sent [kPa]."""
        return self._u_last

    @property
    def last_stamp_ns(self) -> int | None:
        """Stamp of the last accepted sample [ns]."""
        return self._last_t

    def valve_feedback(self, u_applied: float, tracking: bool) -> None:
        """Take what the valve driver applied [kPa]; ``tracking`` False while it holds or ramps.

        While the driver is not tracking and applies something else than the last command
        (beyond :data:`SAME_COMMAND_KPA`), the loop record's newest command is replaced by the
        applied one and the next sample re-enters bumplessly from it. The driver's echo of the
        last command itself (a hold of it, or an ``applied`` that arrives before the state says
        ``tracking``) changes nothing: a gap of the loop's own is its resync's or restart's.
        Once the driver tracks again the applied value is forgotten (a later re-entry starts
        from the last command).
        """
        if tracking:
            self._u_applied = None
            return
        if not math.isfinite(u_applied):
            return
        if not self._stopped and abs(u_applied - self._u_last) <= SAME_COMMAND_KPA:
            return  # the loop record holds what the valves apply: nothing to re-enter from
        self._u_applied = u_applied
        if not self._stopped:
            self._u_last = u_applied
            note = getattr(self.controller, "note_applied", None)
            if note is not None:
                note(u_applied)
            self._reenter = True

    def reset(self) -> None:
        """Forget everything (controller too); the next sample starts the loop afresh."""
        self.controller.reset()
        self._clear()

    def reset_stop(self) -> str | None:
        """Clear a latched stop; returns why not (joint beyond its limit, unknown), or None.

        The loop re-enters from the measured angle (reference blended from it) and the
        command the stop ramp reached.
        """
        if not self._stopped:
            return None
        y = self.last_y
        if not math.isfinite(y) or abs(y) > self._joint_limit_deg:
            return (f"joint angle |theta| = {abs(y) / DEG_PER_RAD:.4f} rad is beyond "
                    f"joint_limit {self.config.joint_limit:.4f} rad (or unknown); bring the "
                    "joint back first")
        self._stopped = False
        self.stop_reason = ""
        self._sat_run = 0
        self._spikes = 0
        self._spike_stamps.clear()
        self._stuck_run = 0
        self._reenter = True
        return None

    # ----------------------------------------------------------------------- the loop
    def step(self, t_ns: int, y: float) -> Tick:
        """Supervise and control sample ``y`` [deg] stamped ``t_ns``; returns :attr:`tick`."""
        tick = self.tick
        tick.fault = None
        timing = self._admit(t_ns, y)
        if timing is None:
            return tick
        if self._stopped:
            return self._stop_tick(tick)
        if abs(y) > self._joint_limit_deg:
            return self._latch(tick, y, f"|theta| = {abs(y) / DEG_PER_RAD:.4f} rad > "
                               f"joint_limit {self.config.joint_limit:.4f} rad")
        y_now, y_next, status = self.reference.lookup(t_ns, t_ns + self._period_ns)
        if status != COVERED and self._reference_fault(status, t_ns, y):
            return tick
        if timing == _REENTER and not self._reentry(t_ns, y, y_now, y_next):
            return self._reentry_hold(tick, t_ns, y)
        if status == STALE:
            if self._stale_since is None:
                self._stale_since = t_ns
            elif abs(y_now - self._stale_held) > 1e-9:  # a newer window, but stale as well
                self._rejoin(tick, t_ns, y_now, y_next, reentered=timing == _REENTER,
                             still_stale=True)
            self._stale_held = y_now
        elif self._stale_since is not None:
            self._rejoin(tick, t_ns, y_now, y_next, reentered=timing == _REENTER)
        if timing == _OFF_GRID and self._hist[1] is not None:
            self._resync(t_ns, y)
        blending = bool(self._blend_ns and self._blend_t0)
        if blending:
            y_now, y_next = self._blend(t_ns, y_now, y_next)
        self._ref_used = (t_ns, y_now, y_next)
        n_ahead = getattr(self.controller, "preview_steps", 0)
        if n_ahead > 1:
            self._give_preview(t_ns, n_ahead, status, y_now, y_next, blending)
        try:
            u = self.controller.step(y, y_now, y_next)
        except NonFiniteMeasurementError as exc:
            self.counters["nonfinite"] += 1
            return self._fault_skip("nonfinite", str(exc))
        self._hist = (self._hist[1], (t_ns, y))
        tick.y_ref = y_now
        return self._check_command(tick, y, y_now, u)

    def _admit(self, t_ns: int, y: float) -> int | None:
        """Sample-time bookkeeping and plausibility; None if the tick is answered already.

        Returns :data:`_ON_GRID`, :data:`_OFF_GRID` or :data:`_REENTER` otherwise.
        """
        counters = self.counters
        last = self._last_t
        timing = _REENTER if self._reenter else _ON_GRID
        if last is not None:
            gap = t_ns - last
            if gap <= 0:
                counters["out_of_order"] += 1
                self._skip()
                return None
            if gap > self._max_gap_ns:
                period = self._period_ns
                counters["missed_samples"] += max(0, (2 * gap - period) // (2 * period))
            if gap > self._restart_gap_ns:
                timing = _REENTER
                counters["restarts"] += 1
            elif timing != _REENTER and abs(gap - self._period_ns) > self._resync_tol_ns:
                timing = _OFF_GRID
        counters["samples"] += 1
        self._last_t = t_ns
        if not math.isfinite(y):
            counters["nonfinite"] += 1
            if self._stopped:
                self._stop_tick(self.tick)
            else:
                self._fault_skip("nonfinite", f"non-finite joint angle {y!r} at "
                                 f"t={t_ns * 1e-9:.6f}: no command (the valve driver holds "
                                 "its last command)")
            return None
        if self._plausibility(t_ns, y, last):
            if self._stopped:
                self._stop_tick(self.tick)
            else:
                self._hold(self.tick)
            return None
        self.last_y = y
        return timing

    def _reference_fault(self, status: int, t_ns: int, y: float) -> bool:
        """Count a reference that does not cover the sample; True if there is none at all."""
        if status == NO_WINDOW:
            self.counters["no_reference"] += 1
            self._hist = (self._hist[1], (t_ns, y))
            self._fault_skip("no_reference", "no reference received yet: no command (the "
                             "valve driver holds P0)")
            return True
        if status == STALE:
            self.counters["reference_stale"] += 1
            self.tick.fault = "reference_stale"
            self.tick.message = "reference no longer covers t_k + T: holding its last point"
        elif status == EARLY:
            self.counters["reference_early"] += 1
        return False

    def _check_command(self, tick: Tick, y: float, y_ref: float, u: float) -> Tick:
        """Following error and saturation checks before the command ``u`` [kPa] goes out."""
        counters = self.counters
        if abs(y_ref - y) > self._e_limit_deg:
            return self._latch(tick, y, f"tracking error {y_ref - y:.2f} deg beyond "
                               f"tracking_error_limit {self._e_limit_deg:.2f} deg")
        if is_saturated(u, -self._u_lim, self._u_lim):
            counters["saturated"] += 1
            self._sat_run += 1
            if self._sat_stop_n and self._sat_run >= self._sat_stop_n:
                self._u_last = u
                return self._latch(tick, y, f"command saturated at +-{self._u_lim:g} kPa for "
                                   f"{self._sat_run} samples without a break (the loop has "
                                   "diverged)")
        else:
            self._sat_run = 0
        self._u_last = u
        counters["commands"] += 1
        tick.kind = COMMAND
        tick.u = u
        return tick

    # ------------------------------------------------------------------------ helpers
    def _skip(self) -> Tick:
        tick = self.tick
        tick.kind = SKIP
        tick.u = math.nan
        return tick

    def _fault_skip(self, key: str, message: str) -> Tick:
        tick = self._skip()
        tick.fault = key
        tick.message = message
        return tick

    def _hold(self, tick: Tick) -> Tick:
        self.counters["holds"] += 1
        self.counters["commands"] += 1
        tick.kind = HOLD
        tick.u = self._u_last
        return tick

    def _plausibility(self, t_ns: int, y: float, last: int | None) -> bool:
        r"""Return True if ``y`` is a spike (not to be used); latches a stop on a sensor fault.

        A sample is physically impossible when it leaves the band that the fastest possible
        motion allows around the extrapolation of the last two accepted samples,
        :math:`|y - (y_1 + v_1 \Delta t)| > a_{max} \Delta t^2 / 2 + 0.5°`, or implies a speed
        above ``max_joint_speed``. After a gap :math:`\Delta t` grows, and so does the band.
        """
        older, prev = self._hist
        if prev is None or last is None or not math.isfinite(self._max_accel_deg):
            self._spikes = 0
            return self._stuck(y)
        dt = (t_ns - prev[0]) * 1e-9
        off = 0.0
        if older is not None and prev[0] > older[0]:
            v = (prev[1] - older[1]) / ((prev[0] - older[0]) * 1e-9)
            off = abs(y - (prev[1] + v * dt)) - 0.5 * self._max_accel_deg * dt * dt
        if off <= 0.5 and abs(y - prev[1]) <= self._max_step_deg * dt + 0.5:
            return self._stuck(y)
        self.counters["implausible"] += 1
        spikes = self._spike_stamps
        spikes.append(t_ns)
        while spikes and t_ns - spikes[0] > SPIKE_WINDOW_NS:
            spikes.popleft()
        self._spikes = len(spikes)
        reason = (f"angle jumped {y - prev[1]:+.2f} deg in {dt * 1e3:.1f} ms (beyond "
                  f"max_joint_accel {self.config.max_joint_accel:g} rad/s^2 / "
                  f"max_joint_speed {self.config.max_joint_speed:g} rad/s)")
        limit = self.config.implausible_limit
        if limit and self._spikes >= limit and not self._stopped:
            self._latch(self.tick, prev[1], f"sensor implausible: {reason}; "
                        f"{self._spikes} implausible samples within "
                        f"{SPIKE_WINDOW_NS * 1e-6:.0f} ms", answer=False)
        else:
            self.tick.fault = "implausible"
            self.tick.message = f"sample not used: {reason}"
        return True

    def _stuck(self, y: float) -> bool:
        """Latch a stop if the reading has not changed by a bit while the command moved."""
        if self._stuck_n:
            u = self._u_last
            if y == self._stuck_y:
                self._stuck_run += 1
                self._stuck_u_lo = min(self._stuck_u_lo, u)
                self._stuck_u_hi = max(self._stuck_u_hi, u)
                if (self._stuck_run >= self._stuck_n and not self._stopped
                        and self._stuck_u_hi - self._stuck_u_lo > self._stuck_du):
                    self._latch(self.tick, y, f"sensor stuck: angle unchanged at {y:.3f} deg "
                                f"for {self._stuck_run} samples while the command moved "
                                f"{self._stuck_u_hi - self._stuck_u_lo:.1f} kPa", answer=False)
            else:
                self._stuck_y = y
                self._stuck_run = 0
                self._stuck_u_lo = self._stuck_u_hi = u
        return False

    def _reentry(self, t_ns: int, y: float, y_ref: float, y_ref_next: float) -> bool:
        """Hand the loop to the controller from the measured motion and the applied command.

        The first entry starts the controller afresh; it takes the reference as it is while
        that is within :data:`FIRST_ENTRY_OFFSET_DEG` of the joint (a reference that starts at
        the joint, as the generator's start blend does), else it goes on like a re-entry from
        the command the valves apply (none yet: ΔP = 0). Later ones (after a stall, a valve
        hold or a reset) need the joint's speed as well as its angle: the joint may be swinging
        (a valve hold stops the pressures, not the joint). With the previous sample within
        ``max_sample_gap`` (and at least :data:`REENTRY_SPEED_BASELINE` periods back) the speed
        is their difference; otherwise (a gap) False is returned and the caller holds the
        applied command for this sample, which then gives the speed at the next one (a sample
        closer than the baseline is held over, keeping the anchor). The controller takes over
        bumplessly from a history of constant speed through the measured angle, and the
        reference is blended from the joint's angle *and speed* into the commanded one
        (:meth:`_blend`): a joint that moves at re-entry is not first braked to rest at the
        angle it happened to be at.
        """
        if not self.counters["commands"]:
            self.controller.reset()
            if not self._blend_ns or abs(y - y_ref) <= FIRST_ENTRY_OFFSET_DEG:
                self._reenter = False
                self._hist = (None, None)
                self._blend_t0 = 0
                return True
            self.tick.fault = "late_start"
            self.tick.message = (f"first sample {y - y_ref:+.2f} deg from the reference (it "
                                 "started before the controller's first command): blending "
                                 "from the joint into it, not stepping to it")
        prev = self._hist[1]
        if prev is None or t_ns - prev[0] > self._max_gap_ns:
            return False
        if t_ns - prev[0] < REENTRY_SPEED_BASELINE * self._period_ns:  # wait for the next
            self._keep_anchor = True
            return False
        v = (y - prev[1]) / ((t_ns - prev[0]) * 1e-9)  # deg/s
        self._reenter = False
        self._hist = (None, None)
        self._blend_t0 = 0
        u0 = self._u_last if self._u_applied is None else self._u_applied
        self._u_applied = None
        step = v * self.config.sample_period
        y_past = [y - step * i for i in range(1, _REENTRY_HISTORY + 1)]
        d0 = y - y_ref
        dv = v - (y_ref_next - y_ref) / self.config.sample_period
        blend = self._blend_ns > 0 and (abs(d0) > 1e-9 or abs(dv) > 1e-9)
        self.controller.handover(y_past, 0.0 if blend else y_ref - y, [u0, u0])
        if blend:
            self._start_blend(t_ns, d0, dv)
        return True

    def _start_blend(self, t_ns: int, d0: float, dv: float) -> None:
        """Start the reference blend at ``t_ns``: offset ``d0`` [deg], speed offset ``dv`` [deg/s].

        It lasts at least ``reentry_blend``, longer for a far offset: the angle term of the
        cubic peaks at 1.5x its mean speed, kept at ``reentry_speed``.
        """
        self._blend_d0 = d0
        self._blend_dv = dv
        self._blend_t0 = t_ns
        self._blend_len = max(self._blend_ns, round(1.5 * abs(d0) / self._reentry_speed_deg * 1e9))

    def _rejoin(self, tick: Tick, t_ns: int, y_now: float, y_next: float,
                reentered: bool, still_stale: bool = False) -> None:
        r"""Blend from the held reference back into one that covers the sample again.

        While no window covers :math:`t_k + T` the loop holds the newest window's last point
        (a stalled reference generator or planner); the reference that then arrives has moved
        on, by up to its speed times the stall. Taken as it is, that is a step of the reference
        in one sample (measured through the graph after a 0.6 s stall of the generator: 5.9 deg,
        an 87 kPa command, the joint at ~280 deg/s), or a protective stop beyond
        ``tracking_error_limit`` after a longer one. Instead the reference goes on from where the
        loop's was, :math:`c_0 = r_p + v_p (t_k - t_p)` with the last used reference :math:`r_p`
        and its speed :math:`v_p` (0 while held), and blends into the new one with the
        re-entry's cubic (:meth:`_blend`): :math:`d(0) = c_0 - y^*(t_k)`,
        :math:`\dot d(0) = v_p - \dot y^*(t_k)`, over at least ``reentry_blend`` and at the angle
        term's ``reentry_speed``. A re-entry at this sample blends from the joint's own motion
        already (``reentered``).

        The same when the held point itself moves (``still_stale``): a controller working
        through its backlog of windows after a stall of its own gets newer windows that are
        still in the past, each holding a later last point. Taken as they came, measured through
        the graph after a 0.89 s freeze of the controller at start-up: the held point went from
        12.6 to -1.6 deg in one sample, a 14 deg step of the blended reference, a -157 kPa
        command, the joint at 499 deg/s.
        """
        stale_s = (t_ns - (self._stale_since or t_ns)) * 1e-9
        if not still_stale:
            self._stale_since = None
        prev = self._ref_used
        if reentered or prev is None or not self._blend_ns:
            return
        t_p, r_p, r_p_next = prev
        period = self.config.sample_period
        v_p = (r_p_next - r_p) / period  # deg/s
        d0 = r_p + v_p * (t_ns - t_p) * 1e-9 - y_now
        dv = v_p - (y_next - y_now) / period
        if abs(d0) < 1e-9 and abs(dv) < 1e-9:
            return
        self._start_blend(t_ns, d0, dv)
        self.counters["reference_rejoins"] += 1
        tick.fault = "reference_rejoined"
        if still_stale:
            tick.message = (f"a newer window, still stale after {stale_s:.3f} s, moved the held "
                            f"point: blending {d0:+.2f} deg into it over "
                            f"{self._blend_len * 1e-9:.2f} s")
        else:
            tick.message = (f"reference covers the sample again after {stale_s:.3f} s held: "
                            f"blending {d0:+.2f} deg into it over {self._blend_len * 1e-9:.2f} s")

    def _reentry_hold(self, tick: Tick, t_ns: int, y: float) -> Tick:
        """Answer the first sample of a re-entry after a gap: the applied command, held."""
        u0 = self._u_last if self._u_applied is None else self._u_applied
        self._u_last = u0
        if not self._keep_anchor:
            self._hist = (None, (t_ns, y))
        self._keep_anchor = False
        self._reenter = True  # at the next sample, from both
        self.counters["commands"] += 1
        tick.kind = HOLD
        tick.u = u0
        tick.y_ref = y
        return tick

    def _give_preview(self, t_ns: int, n: int, status: int, y_now: float, y_next: float,
                      blending: bool) -> None:
        """Hand the controller :math:`y^*(t_k + jT)`, j = 0 … n (blended like y_now, y_next).

        Only from a covering reference with a preview whose first two points are the step's
        (else, or on any doubt, None: the controller extrapolates linearly).
        """
        preview = getattr(self.reference, "preview", None)
        refs = preview(t_ns, self._period_ns, n) if (
            preview is not None and status == COVERED) else None
        if refs is not None and blending and self._blend_t0:
            period = self._period_ns
            refs = [r + self._blend_offset(t_ns + j * period) for j, r in enumerate(refs)]
        if refs is not None and not (abs(refs[0] - y_now) < 1e-9 and abs(refs[1] - y_next) < 1e-9):
            refs = None
        self.controller.set_preview(refs)

    def _blend_offset(self, t: int) -> float:
        """Return the re-entry blend's offset d(t) [deg] (see :meth:`_blend`; 0 after it)."""
        length = self._blend_len
        x = min(1.0, max(0.0, (t - self._blend_t0) / length))
        h00 = (2.0 * x - 3.0) * x * x + 1.0
        h10 = ((x - 2.0) * x + 1.0) * x
        return self._blend_d0 * h00 + self._blend_dv * length * 1e-9 * h10

    def _blend(self, t_ns: int, y_now: float, y_next: float) -> tuple[float, float]:
        r"""Blend from the re-entry into the reference: :math:`y^*(t) + d(t)`.

        The offset :math:`d` is a cubic (Hermite) from the joint's angle and speed at the
        re-entry, :math:`d(0) = y_0 - y^*_0`, :math:`\dot d(0) = \dot y_0 - \dot y^*_0`, to
        :math:`d = \dot d = 0` after the blend time :math:`L`: the blended reference starts
        with the joint's angle and speed; its speed then goes over to the reference's,
        overshooting it by at most a third of their difference at the re-entry, plus at most
        ``reentry_speed`` from the angle term (:math:`L \ge 1.5 |d(0)| / v`), however far the
        reference moves meanwhile (the smoothstep from a point at rest it replaces added up to
        0.7 times the reference's own speed: 105 deg/s on a 63 deg/s sine).
        """
        if t_ns - self._blend_t0 >= self._blend_len:
            self._blend_t0 = 0
            return y_now, y_next
        return (y_now + self._blend_offset(t_ns),
                y_next + self._blend_offset(t_ns + self._period_ns))

    def _resync(self, t_ns: int, y: float) -> None:
        """Give the controller y(t_k - T) and e(t_k - T) on the nominal grid (linear interp.).

        After missed samples a controller with ``coast`` (the rig-matched law's observer)
        predicts through them with the held command instead: an angle interpolated over the
        whole gap, put in as the newest output, would read as a jump in the joint's speed.
        """
        t_grid = t_ns - self._period_ns
        older, (t2, y2) = self._hist  # type: ignore[misc]
        missed = round((t_ns - t2) / self._period_ns) - 1
        coast = getattr(self.controller, "coast", None)
        if missed >= 1 and coast is not None:
            r_grid = self.reference.lookup(t_grid, t_ns)[0]
            if self._blend_t0:
                r_grid = self._blend(t_grid, r_grid, r_grid)[0]
            if coast(missed, r_grid):
                self.counters["resyncs"] += 1
                return
        if t_grid >= t2:
            y_grid = y2 + (y - y2) * (t_grid - t2) / (t_ns - t2)
        elif older is not None and t_grid >= older[0]:
            t1, y1 = older
            y_grid = y1 + (y2 - y1) * (t_grid - t1) / (t2 - t1)
        else:
            y_grid = y2
        r_grid = self.reference.lookup(t_grid, t_ns)[0]
        if self._blend_t0:
            r_grid = self._blend(t_grid, r_grid, r_grid)[0]
        self.controller.resync(y_grid, r_grid - y_grid)
        self.counters["resyncs"] += 1

    def _latch(self, tick: Tick, y: float, reason: str, answer: bool = True) -> Tick:
        """Latch the protective stop; ``answer`` this sample with the stop ramp.

        With ``answer`` False the caller answers the sample (once) itself.
        """
        self._stopped = True
        self.stop_angle = y
        self.stop_reason = reason
        self._sat_run = 0
        self._u_applied = None
        self.counters["protective_stops"] += 1
        tick.fault = "protective_stop"
        tick.message = (f"protective stop: {reason}; ramping dP to 0 at "
                        f"{self.config.stop_rate * 1e-3:g} kPa/s until ~/reset")
        return self._stop_tick(tick) if answer else tick

    def _stop_tick(self, tick: Tick) -> Tick:
        """Answer with the stop ramp: |u| decreases by ``stop_rate·T`` per sample down to 0."""
        u = self._u_last
        step = self._stop_step
        u = 0.0 if abs(u) <= step else u - math.copysign(step, u)
        self._u_last = u
        self.counters["protective_stop_samples"] += 1
        self.counters["commands"] += 1
        tick.kind = STOP
        tick.u = u
        return tick

    def with_config(self, **changes: Any) -> SupervisorConfig:
        """Return the current configuration with ``changes`` applied (validated)."""
        return replace(self.config, **changes)


SUPERVISOR_PARAMS: tuple[ParamSpec, ...] = (
    ParamSpec("joint_limit", 1.0, "Protective stop when |theta| exceeds this (latched until "
              "~/reset); keep it inside the rig's end stops", units="rad",
              range=(0.01, math.pi), read_only=True),
    ParamSpec("tracking_error_limit", 0.35, "Protective stop when |y* - y| exceeds this, "
              "checked before the command goes out; 20 deg is above the 10-15 deg maximum "
              "errors the paper reports on its rig", units="rad", range=(0.001, 2.0 * math.pi),
              read_only=True),
    ParamSpec("saturation_stop", 1.0, "Protective stop when the command stays at the "
              "u_limit for this long without a break (a diverging loop bangs between the "
              "limits inside the joint limit); 0 = off", units="s", range=(0.0, 60.0),
              read_only=True),
    ParamSpec("stop_speed", 0.5, "Speed bound of a controlled stop: the command ramps to "
              "dP = 0 at stop_speed / DC gain of the model, so the equilibrium angle the "
              "joint follows moves no faster than this; also the peak speed of the reference "
              "blend after a re-entry", units="rad/s", range=(0.01, 5.0), read_only=True),
    ParamSpec("max_joint_speed", 60.0, "Plausibility: a sample implying a faster joint "
              "motion (+0.5 deg) is a spike and is not used", units="rad/s",
              range=(0.1, 1000.0), read_only=True),
    ParamSpec("max_joint_accel", 8000.0, "Plausibility: a sample off the extrapolation of the "
              "last two by more than max_joint_accel dt^2 / 2 (+0.5 deg) is a spike (the rig's "
              "largest acceleration, full dP on Table 1, is ~5500 rad/s^2)", units="rad/s^2",
              range=(1.0, 1e6), read_only=True),
    ParamSpec("implausible_limit", 3, "Spikes within 100 ms that are a sensor fault "
              "(protective stop)", range=(1, 1000), read_only=True),
    ParamSpec("stuck_time", 0.25, "Plausibility: a bit-identical angle for this long while "
              "the command moves by more than stuck_command_change is a stuck sensor "
              "(protective stop); 0 = off", units="s", range=(0.0, 10.0), read_only=True),
    ParamSpec("stuck_command_change", 15000.0, "See stuck_time", units="Pa",
              range=(100.0, 400000.0), read_only=True),
    ParamSpec("reentry_blend", 0.5, "After a stall, a valve hold or ~/reset the loop "
              "re-enters from the measured angle and speed and blends into the reference "
              "over this time (a cubic)", units="s", range=(0.0, 10.0)),
    ParamSpec("resync_tolerance", 0.0005, "A sample whose interval to the previous one "
              "differs from sample_period by more than this puts the law's history back on "
              "the grid (y(t_k - T) interpolated)", units="s", range=(0.0, 0.1)),
    ParamSpec("max_sample_gap", 0.0075, "Stamp gap above which samples count as missed: "
              "floor(gap/T - 0.5) of them", units="s", range=(0.0005, 1.0)),
    ParamSpec("restart_gap", 0.02, "Stamp gap after which the loop re-enters (bumpless "
              "hand-over from the measured angle and the applied command)", units="s",
              range=(0.001, 10.0)),
)
"""The supervisor's parameters (node units: rad, Pa, s); the safety limits are read-only."""


def supervisor_config(values: Mapping[str, Any]) -> SupervisorConfig:
    r"""Return the loop's limits from parameter values, the stop ramp from the model's DC gain.

    The stop ramp rate is :math:`\dot u = v_{stop} / K` [kPa/s] with the DC gain
    :math:`K = \sum b / (1 + \sum a)` [deg/kPa] of the controller's model: the equilibrium
    angle :math:`K u` then moves at ``stop_speed``.

    Raises
    ------
    ValueError
        For an inconsistent set (gaps), naming the parameters.
    """
    den = 1.0 + sum(values["model.a"])
    dc_gain = abs(sum(values["model.b"]) / den) if den != 0.0 else math.inf
    if not (math.isfinite(dc_gain) and dc_gain > 0.0):
        raise ValueError(f"model.a/model.b have no finite, non-zero DC gain (sum(b)/(1+sum(a)) "
                         f"= {sum(values['model.b'])}/{den}): the controlled stop's ramp rate "
                         "stop_speed / DC gain cannot be derived")
    rate_kpa = values["stop_speed"] * DEG_PER_RAD / dc_gain
    return SupervisorConfig.from_values({**values, "stop_rate": rate_kpa * PA_PER_KPA,
                                         "reentry_speed": values["stop_speed"]})


def loop_status(loop: ControlLoop, since: Mapping[str, int], *, sample_age: float,
                sample_timeout: float, latency_p99_ms: float, latency_warn_ms: float,
                joint: str, joints_seen: list[str], valve_age: float = math.nan,
                valve_state: str = "unknown") -> tuple[str, str]:
    """Return the loop's ``/diagnostics`` level (``OK``, ``WARN``, ``ERROR``) and message.

    ``since`` holds the counter increments since the last report; the worst condition wins:
    a latched stop, samples for another joint only, no samples for ``sample_timeout`` [s],
    commands going out while the valve driver has not reported for ``sample_timeout``
    (``valve_age`` [s]; never heard of: NaN), non-finite samples; then a valve driver that holds
    or ramps, no or stale reference, spikes, latency, missed samples.
    """
    if loop.stopped:
        return "ERROR", f"protective stop latched ({loop.stop_reason}): call ~/reset"
    if since.get("wrong_joint", 0) and not since["samples"]:
        return "ERROR", (f"joint_states carries joints {joints_seen}, not {joint!r}: check "
                         "joint_name (config/joint.yaml)")
    if loop.counters["samples"] and sample_age > sample_timeout:
        return "ERROR", f"no joint_states for {sample_age:.2f} s: no command"
    if since["commands"] and not valve_age <= sample_timeout:
        age = "never" if math.isnan(valve_age) else f"for {valve_age:.2f} s"
        return "ERROR", (f"valve driver silent ({age}: no valve/applied or valve/state) while "
                         "commands go out: is valve_driver running and active?")
    if since["nonfinite"]:
        return "ERROR", f"{since['nonfinite']} non-finite samples: no command for them"
    if valve_state.split(":", 1)[0] in ("hold", "ramping", "safe"):
        return "WARN", f"valve driver not tracking: {valve_state}"
    if since["no_reference"]:
        return "WARN", "no reference: no command (valve driver holds P0)"
    if since["reference_stale"]:
        return "WARN", f"stale reference for {since['reference_stale']} samples"
    if since["implausible"]:
        return "WARN", f"{since['implausible']} implausible angle samples not used"
    if latency_p99_ms > latency_warn_ms:
        return "WARN", (f"sample->command latency p99 {latency_p99_ms:.3f} ms exceeds "
                        f"latency_warn {latency_warn_ms:.3f} ms")
    if since["missed_samples"]:
        return "WARN", f"{since['missed_samples']} missed samples"
    if loop.counters["samples"] == 0:
        return "OK", "waiting for joint_states"
    return "OK", f"{getattr(loop.controller, 'mode', 'loop')} running"


def loop_values(loop: ControlLoop, counters: Mapping[str, int], latency_ms: Mapping[str, float],
                cost_us: Mapping[str, float]) -> dict[str, Any]:
    """Return the ``/diagnostics`` values of the loop: mode, stop, counters, latency, cost."""
    law = getattr(loop.controller, "active", None)
    return {
        "mode": getattr(loop.controller, "mode", ""), "protective_stop": loop.stopped,
        # the rig's input gain over the identified model's (rig-matched laws; 1: as identified)
        "gain_estimate": getattr(law, "gain_estimate", ""),
        **counters,
        "latency_p50_ms": latency_ms["p50"], "latency_p99_ms": latency_ms["p99"],
        "latency_max_ms": latency_ms["max"], "latency_n": latency_ms["n"],
        "saturation_share": counters["saturated"] / max(counters["commands"], 1),
        "callback_command_p50_us": cost_us["p50"], "callback_command_p99_us": cost_us["p99"],
    }
