"""The valve driver without ROS: guard, owner rule, counters and the valve module on the bus.

``pam_control.nodes.valve_driver`` owns the ROS side (parameters, lifecycle, topics, the
watchdog and stop timers, graph queries) and hands everything else to
:class:`ValveDriverCore`: each command (:meth:`~ValveDriverCore.command`), the periodic poll of
the bus (:meth:`~ValveDriverCore.poll`), the 5 ms hold/ramp step
(:meth:`~ValveDriverCore.stop_tick`), activation, deactivation and the blocking stop at
shutdown. What the core needs from the node (publishing, ``/diagnostics``, the stop timer) is
the small :class:`DriverIO` interface, so that it runs with a stand-in in tests.
States, refusals and the stop: :mod:`pam_control.canbus.valve_guard`; frames:
``msg_docs/can_protocol.md``; the driver's contract: ``msg_docs/valve_driver.md``.
"""

from __future__ import annotations

import contextlib
import time
from typing import Any, Protocol

import can

from pam_control.canbus.client import ValveClient, await_module, drain
from pam_control.canbus.codec import (
    EMCY_RPDO_TIMEOUT,
    VALVE_STATUS_RPDO_TIMEOUT,
    CanConfig,
    CodecError,
    Emcy,
    FrameDecoder,
    Record,
)
from pam_control.canbus.valve_guard import (
    HOLD,
    IDLE,
    RAMPING,
    SAFE,
    TRACKING,
    OwnerLock,
    ValveGuard,
    driver_status,
    guard_values,
    run_shutdown,
)
from pam_control.canbus.watch import ModuleWatch
from pam_control.core.metrics import LatencyRing

__all__ = ["COUNTERS", "DriverIO", "ValveDriverCore"]

COUNTERS = ("accepted", "rejected_nonfinite", "rejected_stale", "refused", "stops",
            "watchdog_trips", "bus_errors", "module_fallbacks")
"""The driver's event counters (``/diagnostics`` values, attributes of the core)."""


class DriverIO(Protocol):
    """What the core asks of its node (levels are ``"OK"``, ``"WARN"``, ``"ERROR"``)."""

    def publish_written(self, p1: float, p2: float, stamp: Any) -> None:
        """Publish a pair [Pa gauge] written to the module (``stamp``: the command's, None: now).

        The guard's ``applied_command`` is already this pair's (absolute P1 of Eq. 1).
        """

    def publish_pressures(self, stamp_ns: int, p1: float, p2: float) -> None:
        """Publish the module's measured pressures [Pa gauge], sampled at ``stamp_ns`` (ROS)."""

    def publish_state(self) -> None:
        """Publish the driver's state label if it changed."""

    def report(self, key: str, message: str, level: str) -> None:
        """Report a fault to ``/diagnostics`` and the log, throttled per key."""

    def fault(self, key: str, message: str, level: str, fresh: bool = False) -> None:
        """Report a fault at once (``fresh``: log it even if it repeats the last one)."""

    def set_stop_timer(self, running: bool) -> None:
        """Start or cancel the periodic :meth:`ValveDriverCore.stop_tick`."""

    def log(self, message: str) -> None:
        """Log an info line."""


class ValveDriverCore:
    """The valve driver's logic and CAN calls (see the module docstring).

    Counters (:data:`COUNTERS`) and ``latency`` survive reconfiguration; :meth:`attach`
    takes a new bus, guard and owner rule on configure.

    Attributes
    ----------
    active : bool
        Commands are taken (between activation and deactivation).
    latency : LatencyRing
        Command stamp -> RPDO written [ns] (the node adds the samples: ROS clock).
    """

    def __init__(self, guard: ValveGuard, io: DriverIO, latency_window: int) -> None:
        self.guard, self.io = guard, io
        self.owner = OwnerLock()
        self.latency = LatencyRing(latency_window)
        self.bus: can.BusABC | None = None
        self.cfg = CanConfig()
        self.decoder = FrameDecoder(self.cfg)
        self.valve = ValveClient(self.cfg)
        self.module: ModuleWatch | None = None
        self.active = self.stop_enabled = self.stop_running = False
        for name in COUNTERS:
            setattr(self, name, 0)
        self._reported: dict[str, int] = {}
        self._poll_t = (time.monotonic(), 0)
        self._draining = False

    def attach(self, bus: can.BusABC, cfg: CanConfig, guard: ValveGuard, owner: OwnerLock,
               heartbeat_timeout: float, ros_ns: int) -> None:
        """Take the bus and the configured settings (on configure); the stop timer exists."""
        self.bus, self.cfg, self.guard, self.owner = bus, cfg, guard, owner
        self.decoder, self.valve = FrameDecoder(cfg), ValveClient(cfg)
        self.module = ModuleWatch(cfg, cfg.valve_node_id, heartbeat_timeout)
        self._poll_t = (time.monotonic(), ros_ns)
        self.stop_enabled, self.stop_running = True, False

    def detach(self) -> None:
        """Forget the stop timer (gone on cleanup/shutdown of the node)."""
        self.stop_enabled = self.stop_running = False

    # --- commands and writes -------------------------------------------------------------------
    def command(self, p1_abs: float, stamp_ns: int, now_ns: int, stamp: Any = None) -> bool:
        """Check and apply one ``pressure_command``: muscle 1's absolute set pressure [Pa].

        True if written (restart the watchdog). Checks and Eq. 1:
        :meth:`~pam_control.canbus.valve_guard.ValveGuard.command_abs`.
        """
        guard = self.guard
        self._catch_up()
        before = guard.state
        latched_before = guard.latched is not None
        verdict = guard.command_abs(p1_abs, stamp_ns, now_ns, time.monotonic())
        if verdict.key == "resuming" and before != "resuming":
            self.io.report("resuming", f"after a stop, {guard.stop_reason}", "WARN")
        if verdict.write is None:
            if verdict.refused:  # the guard latched itself: this is the first stop unless it was
                self.refuse(verdict.key or "refused", verdict.reason or "",
                            first=not latched_before)
            elif verdict.key:
                self.rejected_stale += verdict.key == "rejected_stale"
                self.io.report(verdict.key, verdict.reason or "", "WARN")
            return False
        if before in (HOLD, RAMPING, SAFE):
            self.cancel_stop()
        if before != TRACKING and guard.state == TRACKING and before != IDLE:
            self.io.log(f"resumed tracking from {before}")
        if not self.write(*verdict.write, stamp):
            return False
        self.accepted += 1
        return True

    def write(self, p1: float, p2: float, stamp: Any = None) -> bool:
        """Write RPDO1 and publish what was applied; a failure starts the controlled stop."""
        try:
            self.valve.write_setpoints(self.bus, p1, p2)
        except (can.CanError, OSError, CodecError) as exc:
            self.bus_errors += 1
            self.io.report("bus_error", f"valve RPDO write failed: {exc}: controlled stop",
                           "ERROR")
            if self.guard.latched is None:
                self.begin_stop(f"bus_error: valve RPDO write failed: {exc}")
            return False
        self.guard.written((p1, p2), time.monotonic())
        self.io.publish_written(p1, p2, stamp)
        return True

    # --- stops -------------------------------------------------------------------------------
    def refuse(self, key: str, reason: str, first: bool | None = None) -> None:
        """Refuse a command or publisher: latched controlled stop."""
        self.refused += 1
        self.rejected_nonfinite += key == "refused_nonfinite"
        self.begin_stop(f"{key}: {reason}", key, first)

    def begin_stop(self, reason: str, key: str = "stop", first: bool | None = None) -> None:
        """Latched controlled stop from the applied command (refusals, ~/stop, bus errors).

        ``first``: whether this is the first stop (default: nothing latched yet).
        """
        first = self.guard.latched is None if first is None else first
        self.guard.stop(reason, time.monotonic(), latch=True)
        if first:
            self.stops += 1
            self.io.fault(key, "controlled stop to the safe state (latched until "
                          f"re-activation): {reason}", "ERROR", fresh=True)
        self.run_stop()

    def run_stop(self) -> None:
        """Start the 5 ms hold/ramp steps (the first one now) unless they run."""
        if self.stop_enabled and not self.stop_running:
            self.stop_running = True
            self.io.set_stop_timer(True)
            self.stop_tick()

    def cancel_stop(self) -> None:
        """Stop the hold/ramp steps."""
        self.stop_running = False
        self.io.set_stop_timer(False)

    def stop_tick(self) -> None:
        """Hold/ramp step: write the guard's pair; ends when the safe state is reached."""
        if self.bus is None:
            return
        self._catch_up()
        pair = self.guard.tick(time.monotonic())
        if pair is not None:
            self.write(*pair)
        if self.guard.state not in (HOLD, RAMPING):
            self.cancel_stop()
            self.io.publish_state()

    def watchdog(self, reason: str, detail: str) -> None:
        """No command for the timeout: hold the applied pair, then the controlled stop."""
        if self.active and self.guard.watchdog(time.monotonic(), reason):
            self.watchdog_trips += 1
            self.io.fault("watchdog", f"{reason}: {detail}", "WARN")
            self.io.publish_state()
            self.run_stop()

    # --- the module -------------------------------------------------------------------------
    def activate(self, what: str, timeout: float) -> tuple[bool, str]:
        """Wait for the module's heartbeat, NMT start it, hold P0/P0: ``(ok, why not)``."""
        try:
            fault = await_module(self.bus, self.decoder, self.module.monitor,
                                 self.cfg.valve_node_id, timeout, self.on_frame, what)
            if fault is None:
                self.module.start(self.bus)
        except (can.CanError, OSError) as exc:
            fault = f"NMT start failed: {exc}"
        if fault:
            return False, fault
        self.owner.release()
        self.cancel_stop()
        pair = self.guard.activate()
        if pair is None:  # a stop ramp is still under way: let it finish
            self.run_stop()
        elif not self.write(*pair):
            return False, ""
        self.active = True
        return True, ""

    def deactivate(self) -> None:
        """Start the controlled stop (it continues while inactive); stop supervising."""
        self.active = False
        self.guard.deactivate(time.monotonic())
        self.run_stop()
        if self.module is not None:
            self.module.stop_watching()

    def poll(self, ros_ns: int) -> None:
        """Drain received frames, refresh a held idle/safe pair, check the heartbeat."""
        if self.bus is None:
            return
        self._poll_t = (time.monotonic(), ros_ns)
        self._drain()
        if self.guard.state in (IDLE, SAFE) and not self.stop_running:
            pair = self.guard.tick(time.monotonic())
            if pair is not None:
                self.write(*pair)
        if not self.active or self.module is None:
            return
        try:
            fault = self.module.check(self.bus)
        except (can.CanError, OSError) as exc:
            fault = f"NMT start failed: {exc}"
        if fault:
            self.io.report("heartbeat", fault, "ERROR" if self.module.lost else "WARN")

    def _drain(self) -> None:
        """Handle every received frame (:meth:`on_frame`); not re-entrant."""
        if self._draining or self.bus is None:
            return
        self._draining = True
        try:
            drain(self.bus, self.decoder, self.on_frame)
        except (can.CanError, OSError) as exc:
            self.bus_errors += 1
            self.io.report("bus_error", f"CAN bus error: {exc}", "ERROR")
        finally:
            self._draining = False

    def _catch_up(self) -> None:
        """Read the bus before writing after a silence longer than the module's RPDO deadline.

        After a stall of this process a fallback the module made meanwhile is then known
        (:meth:`_on_fallback`) before the next pair goes out.
        """
        if time.monotonic() - self.guard.t_applied > self.cfg.valve_rpdo_timeout_s:
            self._drain()

    def _on_fallback(self, t_fallback: float, evidence: str) -> None:
        """Re-base the guard on the module's output: it fell back at ``t_fallback`` [s]."""
        now = time.monotonic()
        was = self.guard.state
        pair = self.guard.module_fell_back(t_fallback, now, self.cfg.valve_fallback_ramp_pa_s)
        if pair is None:
            return
        self.module_fallbacks += 1
        what = (f"{was} continues as a controlled stop from" if self.guard.state == RAMPING
                else f"{was}: the applied pair is now")
        self.io.fault("module_fallback", (
            f"valve module fell back to its safe output ({evidence}, "
            f"{(now - t_fallback) * 1e3:.0f} ms ago at {self.cfg.valve_fallback_ramp_pa_s * 1e-3:g}"
            f" kPa/s): {what} its output {pair[0] * 1e-3:.1f}/{pair[1] * 1e-3:.1f} kPa"), "WARN")
        if self.guard.state in (HOLD, RAMPING):
            self.run_stop()
        self.io.publish_state()

    def on_frame(self, rec: Record, msg: can.Message) -> None:
        """Route a received frame: heartbeat, valve status (published while active), EMCY.

        EMCY 0x8250 (RPDO timeout) of the valve module, or its status bit ``RPDO_TIMEOUT`` in
        a status sampled more than the deadline after the last write (a module with EMCY off),
        is the module's fallback: :meth:`_on_fallback`.
        """
        if self.module is not None and self.module.handle(rec, msg):
            return
        if self.valve.handle(rec, msg):
            if self.active:  # stamp: the ROS time the module sampled (poll time - age)
                mono, ros_ns = self._poll_t
                ns = ros_ns - int((mono - self.valve.last_status_time) * 1e9)
                self.io.publish_pressures(ns, rec.p1_pa, rec.p2_pa)  # type: ignore[union-attr]
            if rec.status & VALVE_STATUS_RPDO_TIMEOUT:  # type: ignore[union-attr]
                deadline = self.guard.t_applied + self.cfg.valve_rpdo_timeout_s
                if self.valve.last_status_time > deadline:
                    self._on_fallback(deadline, "status RPDO_TIMEOUT")
        elif type(rec) is Emcy and rec.node_id == self.cfg.valve_node_id and rec.error_code:
            self.io.report("emcy", f"valve module EMCY {rec.error_code:#06x}", "WARN")
            t_emcy = self.valve.timebase.to_monotonic(msg.timestamp)
            # the module times out no earlier than its deadline after our last write; an EMCY
            # sent sooner ended a fallback that this write has already superseded
            if rec.error_code == EMCY_RPDO_TIMEOUT and \
                    t_emcy > self.guard.t_applied + 0.5 * self.cfg.valve_rpdo_timeout_s:
                self._on_fallback(t_emcy, "EMCY 0x8250")

    def shutdown(self) -> None:
        """Blocking controlled stop to the safe state, then close the bus (CAN calls only)."""
        self.active = False
        bus, self.bus = self.bus, None
        if bus is None:
            return
        with contextlib.suppress(Exception):  # best effort on the way out
            run_shutdown(self.guard, lambda p1, p2: self.valve.write_setpoints(bus, p1, p2))
        with contextlib.suppress(Exception):
            bus.shutdown()

    # --- diagnostics ---------------------------------------------------------------------------
    def status(self, lifecycle: str, activate_fault: str,
               safe_state: str) -> tuple[str, str, dict[str, Any]]:
        """Return the ``/diagnostics`` ``(level name, message, values)``; counts since last."""
        counters = {name: getattr(self, name) for name in COUNTERS}
        new = {k: v - self._reported.get(k, 0) for k, v in counters.items()}
        self._reported = counters
        lat, module, status = self.latency.stats(1e-6), self.module, self.valve.last_status
        values: dict[str, Any] = {
            "lifecycle_state": lifecycle, **guard_values(self.guard, safe_state), **counters,
            "latency_p50_ms": lat["p50"], "latency_p99_ms": lat["p99"],
            "latency_max_ms": lat["max"], "latency_n": lat["n"],
            "p1_measured_pa": status.p1_pa if status else float("nan"),
            "p2_measured_pa": status.p2_pa if status else float("nan"),
            "module_nmt_state": module.state if module else None,
            "frames_rejected": self.decoder.total_rejected if module else 0,
        }
        level, message = driver_status(
            self.guard, active=self.active, lifecycle=lifecycle,
            unreachable=bool(new["bus_errors"]) or (
                self.active and module is not None and module.lost),
            activate_fault=activate_fault, new_stale=new["rejected_stale"])
        return level, message, values
