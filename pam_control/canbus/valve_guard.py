r"""The valve driver's guard: command checks, the hold/ramp/safe state machine (no rclpy).

The ROS node ``pam_control.nodes.valve_driver`` is a shell around :class:`ValveGuard`: it feeds
commands (:meth:`ValveGuard.command`), the watchdog (:meth:`ValveGuard.watchdog`), faults
(:meth:`ValveGuard.refuse`, :meth:`ValveGuard.stop`) and a periodic :meth:`ValveGuard.tick`,
and writes whatever pair the guard returns. Beside it, also without ROS: the one-owner rule
of ``pressure_command`` (:class:`OwnerLock`), the blocking stop at shutdown
(:func:`run_shutdown`) and the driver's ``/diagnostics`` status (:func:`driver_status`,
:func:`guard_values`). Times: ``now`` [s] on one monotonic clock;
stamps [ns] on the ROS clock. States (``msg_docs/valve_driver.md``)::

    inactive --activate--> idle (P0/P0 held) --command--> tracking
    tracking --watchdog--> hold (last applied held for hold_s) --command--> tracking
                           hold --hold_s over--> ramping --ramp done--> safe
    any --refusal / stop / bus error (latched) or deactivate--> ramping --> safe
    ramping, safe (not latched) --command--> resuming (applied ΔP slews to the commands at
                                resume_rate) --gap within resume_tolerance--> tracking
    tracking, resuming, hold, ramping --the module fell back (a stall of the driver beyond
                                the module's RPDO deadline)--> ramping from the module's output

Eq. 1 (:func:`pam_control.core.joint.muscle_pressures`): :math:`P_1 = P_0 + \Delta P`,
:math:`P_2 = P_0 - \Delta P` (gauge); a command with
:math:`P_1` or :math:`P_2` outside ``[p_min, p_max]`` is *refused* (not clamped).
``pressure_command`` carries muscle 1's *absolute* set pressure
:math:`P_{1,abs} = p_{amb} + P_0 + \Delta P` (:meth:`ValveGuard.command_abs` converts and
checks it); the state machine works on :math:`\Delta P`.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

from pam_control.canbus.ramp import MAX_STEP_S, PressureRamp
from pam_control.core.joint import AMBIENT_PA, muscle_pressures

__all__ = ["GuardConfig", "OwnerLock", "STATES", "ValveGuard", "Verdict", "driver_status",
           "guard_values", "run_shutdown"]

INACTIVE, IDLE, TRACKING, HOLD, RAMPING, SAFE, RESUMING = (
    "inactive", "idle", "tracking", "hold", "ramping", "safe", "resuming")
STATES = (INACTIVE, IDLE, TRACKING, HOLD, RAMPING, SAFE, RESUMING)
"""Every state name (published on ``valve/state``)."""
RANGE_TOLERANCE_PA = 1.0
"""Slack [Pa] on the pressure limits for float round-off of ΔP = u_limit = P0."""


@dataclass(frozen=True)
class GuardConfig:
    """Limits and stop settings (SI: Pa, s, ns for stamps)."""

    p0: float = 200e3
    ambient: float = AMBIENT_PA
    p_min: float = 0.0
    p_max: float = 400e3
    safe_pa: float = 200e3
    max_age_ns: int = 10_000_000
    max_lead_ns: int = 2_000_000
    hold_s: float = 0.1
    stop_rate: float = 40e3
    stop_blend: float = 0.15
    resume_tolerance: float = 1e3
    resume_rate: float = 25e3
    shutdown_max_s: float = 5.0


@dataclass
class Verdict:
    """Outcome of one command: ``write`` is the pair to send (None: nothing to write).

    ``key``/``reason`` name a rejection or refusal (None when accepted); ``refused`` is True
    when it started a latched controlled stop.
    """

    write: tuple[float, float] | None
    key: str | None = None
    reason: str | None = None
    refused: bool = False


class ValveGuard:
    """State machine of the valve driver (see the module docstring).

    Attributes
    ----------
    state : str
        One of :data:`STATES`.
    applied : tuple[float, float]
        Last pair *written successfully* (:meth:`written`), ``(nan, nan)`` before the first.
    latched : str or None
        Reason of a latched stop (refusal, ``~/stop``, bus error); cleared by :meth:`activate`.
    stop_reason : str or None
        Why the current hold/ramp/safe state was entered.
    t_applied : float
        When ``applied`` was last known to be the module's output [s, monotonic]: the last
        write, or the last re-base on the module's fallback (:meth:`module_fell_back`).
    """

    def __init__(self, cfg: GuardConfig) -> None:
        self.cfg = cfg
        self.state = INACTIVE
        self.applied: tuple[float, float] = (math.nan, math.nan)
        self.latched: str | None = None
        self.stop_reason: str | None = None
        self.ramp: PressureRamp | None = None
        self.hold_until = math.inf
        self._hold_in_slew = False
        self.last_stamp_ns = 0
        self._t_write = -math.inf
        self.t_applied = -math.inf
        self.dp_limit = min(cfg.p_max - cfg.p0, cfg.p0 - cfg.p_min) + RANGE_TOLERANCE_PA

    # --- helpers -------------------------------------------------------------------------
    @property
    def applied_dp(self) -> float:
        """Applied ΔP = (P1 − P2) / 2 [Pa] (nan before the first write)."""
        return 0.5 * (self.applied[0] - self.applied[1])

    @property
    def applied_command(self) -> float:
        """The applied command as ``pressure_command`` states it [Pa absolute].

        ``ambient + P0 +`` :attr:`applied_dp`: muscle 1's set pressure whenever the pair
        follows Eq. 1 (always but in a stop to ``vent``, whose pair is ``(p_min, p_min)``).
        """
        return self.cfg.ambient + self.cfg.p0 + self.applied_dp

    @property
    def safe_pair(self) -> tuple[float, float]:
        """The safe state ``(safe_pa, safe_pa)``."""
        return self.cfg.safe_pa, self.cfg.safe_pa

    def written(self, pair: tuple[float, float], now: float | None = None) -> None:
        """Record that ``pair`` reached the bus at ``now`` [s, monotonic; None = now]."""
        self.applied = pair
        self.t_applied = time.monotonic() if now is None else now

    def module_fell_back(self, t_fallback: float, now: float,
                         rate: float) -> tuple[float, float] | None:
        r"""Re-base on the valve module's output: its RPDO deadline expired at ``t_fallback`` [s].

        A stall of the driver longer than the module's deadline lets the module's own fallback
        ramp (linear at ``rate`` [Pa/s per channel], 0 = a step, towards the safe pair) move the
        outputs away from ``applied``. Continuing the hold or the stop ramp from ``applied``
        would step both pressures back by up to ``rate`` times the stall: a kick of the joint.
        The module's outputs now are the ramp's (:class:`PressureRamp`, as the module runs it)

        .. math:: P_i(t) = P_i + (P_{s} - P_i)\,\min\!\big(1, R\,(t - t_f) / \max_j
                  |P_{s} - P_j|\big)

        ``applied`` becomes that pair; tracking, resuming, a hold or a ramp continue as a
        controlled stop from it (not latched: commands come back through ``resuming``, from the
        module's output). A report from before ``t_applied`` (a write ended that fallback) is
        stale: None is returned and nothing changes; else the re-based pair.
        """
        if not t_fallback > self.t_applied or not math.isfinite(self.applied[0]):
            return None
        safe = self.safe_pair
        if rate > 0.0 and self.applied != safe:
            pair = PressureRamp(self.applied, safe, t_fallback, rate).at(now)
        else:
            pair = safe
        self.applied, self.t_applied = pair, now
        if self.state in (TRACKING, RESUMING, HOLD, RAMPING):
            before = f"{self.stop_reason}; " if self.state in (HOLD, RAMPING) else ""
            self._start_ramp(now, f"{before}the valve module fell back after its RPDO deadline:"
                             " stop continued from its output")
        return pair

    def _start_ramp(self, now: float, reason: str, max_duration: float = math.inf) -> None:
        start = self.applied if math.isfinite(self.applied[0]) else self.safe_pair
        self.ramp = PressureRamp(start, self.safe_pair, now, self.cfg.stop_rate,
                                 self.cfg.stop_blend, max_duration)
        self.state = RAMPING
        self.stop_reason = reason
        self.hold_until = math.inf

    # --- lifecycle -------------------------------------------------------------------------
    def activate(self) -> tuple[float, float] | None:
        """Clear a latch; hold P0/P0 (``idle``), or keep ramping if a stop is under way."""
        self.latched = None
        self.last_stamp_ns = 0
        if self.state == RAMPING:
            return None
        self.state, self.stop_reason = IDLE, None
        return self.cfg.p0, self.cfg.p0

    def deactivate(self, now: float) -> None:
        """Start a controlled stop (commands are ignored until :meth:`activate`)."""
        if self.state not in (RAMPING, SAFE):
            self._start_ramp(now, "deactivated")

    # --- commands --------------------------------------------------------------------------
    def command_abs(self, p1_abs: float, stamp_ns: int, now_ns: int, now: float) -> Verdict:
        r"""Check one ``pressure_command``: muscle 1's absolute set pressure [Pa].

        Non-finite, not above 0 or outside :math:`p_{amb} + [P_0 - |\Delta P|_{max},
        P_0 + |\Delta P|_{max}]` (both muscles within ``[p_min, p_max]``) → refused (latched
        stop), the reason in absolute pressures; else :meth:`command` with
        :math:`\Delta P = P_{1,abs} - p_{amb} - P_0`.
        """
        cfg = self.cfg
        if self.latched is not None:
            return Verdict(None, "ignored_latched", f"command ignored: stopped ({self.latched})")
        if not math.isfinite(p1_abs):
            return self.refuse("refused_nonfinite", f"non-finite pressure_command {p1_abs}", now)
        dp = p1_abs - cfg.ambient - cfg.p0
        if p1_abs <= 0.0 or abs(dp) > self.dp_limit:
            low = cfg.ambient + cfg.p0 - (self.dp_limit - RANGE_TOLERANCE_PA)
            high = cfg.ambient + cfg.p0 + (self.dp_limit - RANGE_TOLERANCE_PA)
            what = "not an absolute pressure" if p1_abs <= 0.0 else (
                f"dP {dp:.6g} Pa, muscle 2 at {cfg.ambient + cfg.p0 - dp:.6g} Pa")
            return self.refuse(
                "refused_range", f"non-physical pressure_command {p1_abs:.6g} Pa absolute "
                f"({what}): muscle 1's set pressure must be in [{low:.6g}, {high:.6g}] Pa "
                f"absolute (ambient {cfg.ambient:g} + P0 {cfg.p0:g} +- dP, both muscles in "
                f"[p_min {cfg.p_min:g}, p_max {cfg.p_max:g}] Pa gauge)", now)
        return self.command(dp, stamp_ns, now_ns, now)

    def command(self, dp: float, stamp_ns: int, now_ns: int, now: float) -> Verdict:
        """Check one ΔP command [Pa] stamped ``stamp_ns``; return what to write.

        Order: latched → ignored; non-finite or outside the limits → refused (latched stop);
        stamped more than ``max_lead_ns`` in the future → refused; older than ``max_age_ns`` or
        than the last accepted stamp → rejected (dropped; the watchdog handles silence); in
        ramping/safe after an unlatched stop, or in a watchdog hold that interrupted such a
        resume, further than ``resume_tolerance`` from the applied ΔP → slewed there at
        ``resume_rate`` (resuming); else accepted (→ tracking).
        """
        cfg = self.cfg
        if self.latched is not None:
            return Verdict(None, "ignored_latched", f"command ignored: stopped ({self.latched})")
        if not math.isfinite(dp):
            return self.refuse("refused_nonfinite", f"non-finite pressure_command {dp}", now)
        if abs(dp) > self.dp_limit:
            return self.refuse(
                "refused_range", f"non-physical pressure_command {dp:.6g} Pa: |dP| must be <= "
                f"{self.dp_limit - RANGE_TOLERANCE_PA:.6g} Pa (P0 {cfg.p0:g}, p_min {cfg.p_min:g},"
                f" p_max {cfg.p_max:g})", now)
        age = now_ns - stamp_ns
        if -age > cfg.max_lead_ns:
            return self.refuse(
                "refused_future", f"pressure_command stamped {-age * 1e-6:.2f} ms in the future "
                f"(tolerance {cfg.max_lead_ns * 1e-6:.1f} ms)", now)
        if age > cfg.max_age_ns or stamp_ns < self.last_stamp_ns:
            return Verdict(None, "rejected_stale", f"rejected stale pressure_command: age "
                           f"{age * 1e-6:.2f} ms (max {cfg.max_age_ns * 1e-6:.1f} ms) or older "
                           "than the last accepted one")
        if self.state in (RAMPING, SAFE, RESUMING) and cfg.safe_pa != cfg.p0:
            return Verdict(None, "rejected_resume", (
                f"not resuming from {self.state} with safe_state vent (a step of both "
                "pressures): deactivate and activate"))
        gap = dp - self.applied_dp
        slew = self.state in (RAMPING, SAFE) or (self.state == HOLD and self._hold_in_slew)
        if slew and abs(gap) > cfg.resume_tolerance:
            self.state, self.stop_reason, self.ramp = RESUMING, (
                f"resuming: slewing {self.applied_dp * 1e-3:.2f} kPa -> the commands at "
                f"{cfg.resume_rate * 1e-3:.0f} kPa/s"), None
            self._t_write = now
        self.last_stamp_ns = stamp_ns
        self.hold_until = math.inf
        if self.state == RESUMING:
            step = cfg.resume_rate * min(max(now - self._t_write, 0.0), MAX_STEP_S)
            if abs(gap) > step:  # the last step is <= one slew step too
                self._t_write = now
                dp = self.applied_dp + math.copysign(step, gap)
                return Verdict(muscle_pressures(dp, cfg.p0), "resuming")
        self.state, self.stop_reason, self.ramp = TRACKING, None, None
        return Verdict(muscle_pressures(dp, cfg.p0))

    def refuse(self, key: str, reason: str, now: float) -> Verdict:
        """Refuse a command: latched controlled stop from the applied pair."""
        self.stop(f"{key}: {reason}", now, latch=True)
        return Verdict(None, key, reason, refused=True)

    def stop(self, reason: str, now: float, latch: bool = True) -> None:
        """Start a controlled stop (``latch``: commands ignored until :meth:`activate`)."""
        if latch and self.latched is None:
            self.latched = reason
        if self.state not in (RAMPING, SAFE):
            self._start_ramp(now, reason)

    def watchdog(self, now: float, reason: str) -> bool:
        """No command for the timeout: hold the applied pair for ``hold_s`` (True if entered)."""
        if self.state not in (TRACKING, RESUMING):
            return False
        self._hold_in_slew = self.state == RESUMING  # the slew it interrupts goes on after it
        self.state, self.stop_reason = HOLD, reason
        self.hold_until = now + self.cfg.hold_s
        return True

    # --- periodic ----------------------------------------------------------------------------
    def tick(self, now: float) -> tuple[float, float] | None:
        """Advance hold/ramp; return the pair to write now (None while tracking/inactive)."""
        if self.state == HOLD:
            if now < self.hold_until:
                return self.applied
            self._start_ramp(now, f"{self.stop_reason}; hold of {self.cfg.hold_s * 1e3:.0f} ms "
                             "over")
        if self.state == RAMPING:
            assert self.ramp is not None
            pair = self.ramp.step(now, MAX_STEP_S)
            if self.ramp.finished:
                self.state, self.ramp = SAFE, None
            return pair
        if self.state == SAFE:
            return self.safe_pair
        if self.state == IDLE:
            return self.cfg.p0, self.cfg.p0
        return None

    def shutdown_ramp(self, now: float) -> PressureRamp:
        """Start (or keep) the bounded ramp to the safe state used at shutdown; return it.

        Step it with :meth:`tick` until ``state`` is ``safe``.
        """
        if self.state == RAMPING and self.ramp is not None \
                and self.ramp.t_end - now <= self.cfg.shutdown_max_s:
            return self.ramp
        self._start_ramp(now, "shutdown", self.cfg.shutdown_max_s)
        assert self.ramp is not None
        return self.ramp

    def label(self) -> str:
        """``state`` or ``state: reason`` (the ``valve/state`` message)."""
        reason = self.latched or self.stop_reason
        return f"{self.state}: {reason}" if reason and self.state != TRACKING else self.state


STOP_PERIOD = 0.005
"""Period [s] of the hold/ramp writes (one per loop sample)."""


def run_shutdown(guard: ValveGuard, write: Callable[[float, float], Any],
                 clock: Callable[[], float] = time.monotonic,
                 sleep: Callable[[float], Any] = time.sleep, period: float = STOP_PERIOD) -> None:
    """Blocking controlled stop to the safe state: ``write(p1, p2)`` every ``period`` [s].

    The ramp is :meth:`ValveGuard.shutdown_ramp` (bounded by ``shutdown_max_s``: a longer one
    is compressed in time); one second past its end the safe pair is written at once (steps
    are capped, :meth:`PressureRamp.step`, so a stalled machine could otherwise never finish).
    Ends after the safe pair was written, or when the guard has nothing to write. An
    exception of ``write`` propagates (the caller leaves the valve module's fallback in
    charge).
    """
    ramp = guard.shutdown_ramp(clock())
    deadline = ramp.t_end + 1.0
    while True:
        pair = guard.tick(clock())
        if pair is None:
            return
        if clock() > deadline:
            pair = guard.safe_pair
        write(*pair)
        guard.written(pair, clock())
        if guard.state != RAMPING or pair == guard.safe_pair:
            return
        sleep(period)


class OwnerLock:
    """The one publisher whose ``pressure_command`` the valves accept.

    ``owner`` (the ``command_owner`` parameter) names the node (``name`` or
    ``/namespace/name``); empty: the first publisher seen after :meth:`release` owns the
    valves until the next :meth:`release` (deactivation). Publishers are
    ``(node_namespace, node_name, endpoint_gid)`` triples as the ROS graph lists them.

    ``matched_events``: the node is told of every change of the publishers matched to its
    subscription (:meth:`on_matched`, the subscription's matched event, Iron and newer). A
    command then needs a look at the graph (:meth:`needs_check`) only after such a change,
    until the graph agrees with the matched count; without them (Humble) the graph's count is
    read at every command, as the graph is the only source.
    """

    def __init__(self, owner: str = "", matched_events: bool = False) -> None:
        self.owner = owner
        self.gid: tuple[int, ...] | None = None
        self.matched: int | None = 0 if matched_events else None
        """Publishers matched to the subscription (None: not reported by this ROS 2)."""
        self.confirmed = False
        """Whether the last :meth:`check` found the owner locked and the graph listing exactly
        the ``matched`` publishers (reset by :meth:`on_matched`, :meth:`release`)."""

    @property
    def locked(self) -> bool:
        """Whether a publisher owns the valves."""
        return self.gid is not None

    def release(self) -> None:
        """Forget the owner (on activation: the next publisher takes the valves)."""
        self.gid = None
        self.confirmed = False

    def on_matched(self, count: int) -> None:
        """Take the subscription's new matched count; the graph must confirm it again."""
        self.matched = count
        self.confirmed = False

    def needs_check(self, graph_count: Callable[[], int]) -> bool:
        """Whether the graph must be checked (:meth:`check`) before a command is taken.

        Always while no owner is locked. With matched events: while the matched count is not
        1 or the graph has not confirmed it since it changed. Without: when the graph counts
        more than one publisher (``graph_count()``, called only then).
        """
        if self.gid is None:
            return True
        if self.matched is None:
            return graph_count() > 1
        return self.matched != 1 or not self.confirmed

    def check(self, publishers: Sequence[tuple[str, str, Sequence[int]]],
              topic: str) -> str | None:
        """Return why ``publishers`` of ``topic`` are not the one owner, or None (locking it).

        More than one matched publisher is refused even while the graph still lists fewer
        (its discovery can lag the match).
        """
        names = [f"{ns.rstrip('/')}/{name}" for ns, name, _ in publishers]
        matched = self.matched
        if len(publishers) > 1:
            return (f"{len(publishers)} publishers on {topic} ({', '.join(names)}): the valves "
                    "accept one owner only")
        if matched is not None and matched > 1:
            return (f"{matched} publishers matched on {topic} (the graph lists "
                    f"{', '.join(names) or 'none'} so far): the valves accept one owner only")
        if not publishers:
            return None
        (_, name, gid_seq), full = publishers[0], names[0]
        gid = tuple(gid_seq)
        if self.owner:
            if self.owner not in (name, full):
                return f"publisher {full} of {topic} is not command_owner '{self.owner}'"
        elif self.gid is not None and gid != self.gid:
            return (f"the publisher of {topic} changed (now {full}): owner locked to the "
                    "first publisher until deactivation")
        self.gid = gid
        self.confirmed = matched is None or matched == 1
        return None


def guard_values(guard: ValveGuard, safe_state: str) -> dict[str, Any]:
    """Return the guard's part of the driver's ``/diagnostics`` values (pressures in Pa)."""
    return {
        "state": guard.state, "latched": guard.latched or "",
        "stop_reason": guard.stop_reason or "", "safe_state": safe_state,
        "stop_rate_kpa_s": guard.cfg.stop_rate * 1e-3,
        "p1_set_pa": guard.applied[0], "p2_set_pa": guard.applied[1],
        "dp_applied_pa": guard.applied_dp,
    }


def driver_status(guard: ValveGuard, *, active: bool, lifecycle: str, unreachable: bool,
                  activate_fault: str, new_stale: int) -> tuple[str, str]:
    """Return the driver's ``/diagnostics`` ``(level name, message)``, most severe first.

    ERROR: the module is ``unreachable`` (a bus error since the last report, or its heartbeat
    lost while active), activation was refused (``activate_fault``, while inactive), or a
    latched stop. WARN: an unlatched hold/ramp/safe/resuming state while active, or commands
    rejected as stale since the last report. Else OK with the ``lifecycle`` state.
    """
    if unreachable:
        return "ERROR", "valve module not reachable (bus error or heartbeat lost)"
    if activate_fault and not active:
        return "ERROR", activate_fault
    if guard.latched:
        return "ERROR", f"stopped ({guard.state}, latched): {guard.latched}"
    if active and guard.state in (HOLD, RAMPING, SAFE, RESUMING) and guard.stop_reason:
        return "WARN", f"{guard.state}: {guard.stop_reason}"
    if new_stale:
        return "WARN", "commands rejected"
    return "OK", lifecycle
