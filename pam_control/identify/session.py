r"""One identification run on the graph, without ROS: what the ``identify`` node feeds and asks.

The node (:mod:`pam_control.nodes.identify`) owns the topics, the graph queries and the
timers; :class:`Session` owns everything else: the
:class:`~pam_control.identify.design.Experiment`, the samples' time base (the first
sample's stamp is t = 0), the valve module's measured pressures and the setpoints the valve
driver reports as applied, the start-up and sample-gap supervision, the ``/diagnostics``
status and the analysis of the recorded excitation.

Units: stamps in ns (ROS time), times in s from the first sample, angles in deg and ΔP in
kPa inside (Table 1's), SI on the topics (rad, Pa absolute: ``pressure_command`` and
``valve/applied`` carry muscle 1's set pressure ambient + P0 + ΔP, ``valve/muscle_i/pressure``
the measured ones, :mod:`pam_control.core.joint`): conversions happen here, once.
"""

from __future__ import annotations

import math
import sys
import time
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from pam_control.canbus.ramp import ramp_distance
from pam_control.canbus.valve_params import VALVE_DRIVER_PARAMS, guard_config
from pam_control.core.joint import command_pressure, delta_pressure, pressure_joint
from pam_control.core.units import DEG_PER_RAD, KPA_PER_PA, PA_PER_KPA
from pam_control.identify.analysis import IdentificationResult, identify, make_dataset
from pam_control.identify.design import ABORTED, EXCITE, SETTLE, Experiment
from pam_control.identify.params import analysis_config, experiment_config
from pam_control.identify.report import finish

__all__ = ["SAMPLE_GAP_LIMIT", "Session", "WATCHDOG_HOLD_S", "WATCHDOG_S", "applied_commands"]

SAMPLE_GAP_LIMIT = 1.0
"""No joint_states for this long [s] while running ends the experiment.

Shorter stalls end in a restart of the excitation when the samples come back
(:class:`~pam_control.identify.design.Experiment`); meanwhile nothing is commanded and the
valve driver's watchdog holds, then ramps to, the safe state."""
_DRIVER = {spec.name: spec.default for spec in VALVE_DRIVER_PARAMS}
WATCHDOG_S = _DRIVER["command_timeout"]
"""The valve driver's command watchdog [s] (its default ``command_timeout``): after it, the
driver holds the applied command for :data:`WATCHDOG_HOLD_S`, then ramps ΔP to 0."""
_GUARD = guard_config(_DRIVER)  # the driver's own stop settings, as it builds them
WATCHDOG_HOLD_S = _GUARD.hold_s
"""How long [s] the valve driver holds after its watchdog (its default ``watchdog_hold``)."""
_STOP_RATE_KPA_S = _GUARD.stop_rate * KPA_PER_PA
_STOP_BLEND_S = _GUARD.stop_blend
MIN_ANALYSED_SAMPLES = 50
"""Fewest excitation samples worth analysing."""
PENDING_PRESSURES = 64
"""Measured pressures of one muscle kept while the other muscle's of that stamp is awaited."""


def applied_commands(t: Sequence[float], u: Sequence[float], t0_ns: int,
                     applied: Mapping[int, float], dt: float) -> list[float]:
    r"""Return the ΔP [kPa] in effect after each sample, from what the valve driver wrote.

    A command the driver accepted is reported on ``valve/applied`` with its sample's stamp.
    One it rejected (stale after a stall of the machine) left the previous setpoint
    :math:`u_h` in effect. ``k`` samples after the last accepted one (:math:`t = k\,dt`) the
    driver, with its default parameters, holds :math:`u_h` through its watchdog
    (:data:`WATCHDOG_S`) and hold (:data:`WATCHDOG_HOLD_S`), then ramps to ΔP = 0 along its
    stop S-curve: :math:`u_h - \mathrm{sign}(u_h)\,s(t - t_w)` with :math:`t_w` = watchdog +
    hold and :math:`s` = :func:`~pam_control.canbus.ramp.ramp_distance` at its stop rate and
    blend [kPa]. Without any report at all (no ``valve/applied`` on the graph) the sent
    commands are returned unchanged.
    """
    if not applied:
        return list(u)
    out: list[float] = []
    held, last, missing = 0.0, 0.0, 0
    t_ramp = WATCHDOG_S + WATCHDOG_HOLD_S
    for ti, ui in zip(t, u, strict=True):
        key = t0_ns + int(round(ti * 1e9))
        value = applied.get(key)
        if value is None:  # allow a 1 us rounding of the float time
            value = applied.get(key + 1, applied.get(key - 1))
        if value is not None:
            held = last = ui if abs(value - ui) < 1e-6 else value  # value: clamped
            missing = 0
        else:
            missing += 1
            if missing * dt > t_ramp + 1e-9:
                last = held - math.copysign(ramp_distance(
                    abs(held), _STOP_RATE_KPA_S, _STOP_BLEND_S, missing * dt - t_ramp), held)
        out.append(last)
    return out


class Session:
    """The state of one identification run (see the module docstring).

    Parameters
    ----------
    params : mapping
        The node's parameter values (:data:`~pam_control.identify.params.IDENTIFY_PARAMS`).
    now : float
        Monotonic time [s] of the start (the start-up timeout counts from it).

    Attributes
    ----------
    experiment : Experiment
        The experiment (its record holds every sample and command).
    pressures : list of tuple
        ``(t [s], (P1 - P2)/2 [kPa])`` from ``valve/muscle_1/pressure`` and
        ``valve/muscle_2/pressure`` (paired by stamp: one module status).
    applied : dict
        ``stamp [ns] -> ΔP [kPa]`` the valve driver accepted and wrote (``valve/applied``).
    start_error : str
        Why the run could not start (empty if it did or may still).
    """

    def __init__(self, params: Mapping[str, Any], now: float) -> None:
        self.params = dict(params)
        self.experiment = Experiment(experiment_config(self.params))
        self.joint = pressure_joint(self.params)  # joint.p0, joint.ambient_pressure
        self._pending: dict[int, list[float]] = {}
        self.pressures: list[tuple[float, float]] = []
        self.applied: dict[int, float] = {}
        self.commands_not_applied = 0
        self.start_error = ""
        self.started = False
        self.t0_ns: int | None = None
        self._joint = self.params["joint_name"]
        self._index: int | None = None
        self._created = self._last_sample = now
        self._reported = ""
        self._restarts_reported = 0

    @property
    def finished(self) -> bool:
        """The experiment is over (ΔP back at 0) or could not start."""
        return self.experiment.finished or bool(self.start_error)

    # --- inputs -------------------------------------------------------------------------------
    def start(self, publishers: int) -> bool:
        """Start on the first sample with a valve driver; refuse a second commander.

        ``publishers``: the publishers of ``pressure_command`` (this node's included).
        Returns whether the run is started; sets :attr:`start_error` if it cannot start.
        """
        if not self.started and not self.start_error:
            if publishers > 1:
                self.start_error = (
                    "another node publishes pressure_command (is afsmc_controller running?): "
                    "stop it first, two commanders would fight over the valves")
            else:
                self.started = True
        return self.started

    def sample(self, names: Sequence[str], positions: Sequence[float], stamp_ns: int,
               now: float) -> float | None:
        """Step the experiment on a ``joint_states`` sample; return the ``pressure_command``.

        That is muscle 1's absolute set pressure ambient + P0 + ΔP [Pa]
        (:func:`~pam_control.core.joint.command_pressure`).

        None: nothing to command (not started, finished, joint missing, non-finite angle).
        """
        if not self.started or self.finished:
            return None
        if self._index is None:
            self._index = list(names).index(self._joint) if self._joint in names else 0
        if self._index >= len(positions):
            return None
        if self.t0_ns is None:
            self.t0_ns = stamp_ns
        theta = positions[self._index]
        self._last_sample = now
        if not math.isfinite(theta):
            return None
        try:
            u = self.experiment.step((stamp_ns - self.t0_ns) * 1e-9, theta * DEG_PER_RAD)
        except ValueError:
            return None
        return command_pressure(u * PA_PER_KPA, self.joint)

    def pressure(self, stamp_ns: int, muscle: int, p_abs: float) -> None:
        """Keep a ``valve/muscle_<muscle>/pressure`` reading (``muscle`` 1 or 2, [Pa absolute]).

        Both muscles' readings of one stamp make one :attr:`pressures` entry.
        """
        if self.t0_ns is None or muscle not in (1, 2):
            return
        pair = self._pending.setdefault(stamp_ns, [math.nan, math.nan])
        pair[muscle - 1] = p_abs
        if math.isfinite(pair[0]) and math.isfinite(pair[1]):
            del self._pending[stamp_ns]
            self.pressures.append(((stamp_ns - self.t0_ns) * 1e-9,
                                   0.5 * (pair[0] - pair[1]) * KPA_PER_PA))
        elif len(self._pending) > PENDING_PRESSURES:
            del self._pending[min(self._pending)]

    def applied_command(self, stamp_ns: int, p1_abs: float) -> None:
        """Keep a ``valve/applied`` report (the applied command, P1 [Pa absolute])."""
        self.applied[stamp_ns] = delta_pressure(p1_abs, self.joint) * KPA_PER_PA

    # --- supervision ----------------------------------------------------------------------------
    def supervise(self, now: float, subscribers: int, publishers: int) -> None:
        """Periodic check: start-up timeout, a second commander, samples that stopped.

        ``subscribers``/``publishers``: of ``pressure_command`` (valve drivers / commanders).
        """
        exp = self.experiment
        if self.finished:
            return
        if not self.started:
            timeout = self.params["experiment.start_timeout"]
            if now - self._created > timeout:
                self.start_error = (
                    f"no valve driver on pressure_command and/or no joint_states within "
                    f"{timeout:g} s (subscribers {subscribers}): nothing was excited")
            return
        if exp.phase in (SETTLE, EXCITE) and publishers > 1:
            exp.stop("another node started publishing pressure_command: experiment ended, "
                     "dP ramped to 0")
        gap = now - self._last_sample
        if gap > SAMPLE_GAP_LIMIT and exp.phase in (SETTLE, EXCITE):
            exp.abort_now(f"joint_states stopped for {gap:.2f} s: experiment ended (the valve "
                          "driver's watchdog holds the safe state)")

    def transition(self) -> tuple[str, str] | None:
        """Return ``(kind, text)`` once per new phase/message or restart, else None.

        ``kind``: ``info``, ``warn`` (the excitation restarted) or ``fault`` (it ended).
        """
        exp = self.experiment
        if exp.restarts != self._restarts_reported:
            self._restarts_reported = exp.restarts
            return "warn", exp.notice
        key = f"{exp.phase}:{exp.message}"
        if key == self._reported:
            return None
        self._reported = key
        if exp.phase == EXCITE:
            return "info", (f"excitation: PRBS +/-{exp.amplitude:.2f} kPa about "
                            f"{exp.cfg.operating_point:g} kPa, rest angle {exp.y0:+.2f} deg")
        if exp.message and exp.message != "completed":
            return "fault", exp.message
        if exp.finished:
            return "info", f"experiment {exp.phase}: {exp.message}"
        return None

    def status(self) -> tuple[str, str, dict[str, Any]]:
        """Return the ``/diagnostics`` ``(level name, message, values)``."""
        exp = self.experiment
        values = {"phase": exp.phase, "samples": len(exp.record.t),
                  "amplitude_kpa": exp.amplitude, "u_kpa": exp.u,
                  "pressures": len(self.pressures), "restarts": exp.restarts}
        if self.start_error:
            return "ERROR", self.start_error, values
        if exp.phase == ABORTED:
            return "WARN", exp.message, values
        return "OK", exp.phase if self.started else "waiting for the valve driver", values

    # --- results --------------------------------------------------------------------------------
    def analyse(self, quantum_deg: float = 0.0) -> IdentificationResult | None:
        """Analyse the recorded excitation (None if there was none to analyse).

        The data are the ΔP the valve driver applied (:func:`applied_commands`); the samples
        where it differs from the command are counted in :attr:`commands_not_applied`.
        """
        exp = self.experiment
        rec = exp.record
        sl = exp.excitation_slice()
        if sl.stop - sl.start < MIN_ANALYSED_SAMPLES:
            return None
        rest_from, rest_to = exp.rest_interval
        rest_p = [p for t, p in self.pressures if rest_from <= t < rest_to]
        u = applied_commands(rec.t, rec.u, self.t0_ns or 0, self.applied, exp.cfg.dt)
        self.commands_not_applied = int(np.sum(np.asarray(u)[sl] != np.asarray(rec.u)[sl]))
        ds = make_dataset(
            rec.t[sl], rec.y[sl], u[sl], y0=exp.y0, u0=exp.cfg.operating_point,
            rest=exp.settle_values(), dt=exp.cfg.dt, quantum=quantum_deg,
            pressure_t=[t for t, _ in self.pressures] or None,
            pressure=[p for _, p in self.pressures] or None,
            pressure_rest=float(np.mean(rest_p)) if rest_p else None)
        return identify(ds, analysis_config(self.params, quantum_deg))

    def finish(self, rig: str, quantum_deg: float = 0.0) -> int:
        """Analyse, write the outputs, print the summary; return the exit code.

        2: the run could not start (nothing written); else :func:`~pam_control.identify.
        report.finish`'s 0 (parameter file written) or 1 (aborted or rejected). ``rig``
        names the rig in the report; ``quantum_deg`` is its ADC resolution (0: unknown).
        """
        if self.start_error:
            print(f"identify: {self.start_error}", file=sys.stderr)
            return 2
        started = time.monotonic()
        result = self.analyse(quantum_deg)
        extra = {"commands_not_applied": self.commands_not_applied,
                 "restarts": self.experiment.restarts,
                 "setpoints_reported": len(self.applied), "pressures": len(self.pressures),
                 "analysis_s": time.monotonic() - started}
        return finish(self.experiment, result, self.params["output.dir"],
                      self.params["output.params_file"] or None, rig, extra)
