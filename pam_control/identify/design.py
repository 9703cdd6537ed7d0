r"""The identification experiment as a pure state machine (no rclpy, no clock of its own).

The ``identify`` node calls :meth:`Experiment.step` once per angle sample with the sample's
stamp and angle and publishes the returned ΔP. Units: degrees and kPa (Table 1's), seconds.

Phases
------
``settle``
    ΔP ramps from 0 to the operating point :math:`u_0` over ``ramp_time`` and is held for
    ``settle_time``, longer (up to 6 s more) while the angle still moves (std over the last
    0.5 s > 0.2 deg: a load swinging after its sag); the resting angle :math:`y_0` and the
    sensor noise are measured over the last 0.5 s.
``excite``
    :math:`u_k = u_0 + A\,s_k` with :math:`s_k` a maximum-length PRBS of ±1 (bit held
    ``prbs_hold`` samples). The amplitude :math:`A` is designed at the end of ``settle`` so
    that the *prior* model (Table 1 by default) driven by this very sequence stays within
    ``peak_fraction`` of the room left in the envelope,

    .. math:: A = \mathrm{clip}\Big(\frac{\rho\,(E - |y_0|)}{\max_k |G_{prior}(q)\,s_k|},
              A_{min}, A_{max}\Big),

    unless ``amplitude`` is set explicitly. After the first ``pilot_time`` of excitation the
    designed amplitude is corrected with the peak the *rig* actually showed,
    :math:`A \leftarrow \mathrm{clip}(A\,\rho(E - |y_0|)/(1.5\,\max|y - y_0|), A_{min},
    A_{max})`, at most 3 A: a slower or stiffer rig than the prior (regulator lag, friction)
    is excited harder, a more responsive one more gently (1.5: a longer record reaches a
    higher peak, and friction and backlash make the response grow faster than A). A
    correction that the 3 A bound held back (below :math:`A_{max}`) is checked by another
    ``pilot_time`` at the new amplitude and raised again the same way (never lowered: the
    first pilot found the amplitude too small already), up to 3 corrections:
    one capped step left a rig that barely moves under the pilot's small amplitude (friction;
    the ``slow`` preset: a 1.8 deg pilot peak where the ``paper`` rig shows 11.3) at half the
    designed peak (9.4 of 18 deg), while an uncapped single step took a rig whose response
    grows faster than A out of the envelope (``realistic``: 29.9 deg).

    The record must be one regular stretch of samples: two consecutive stamps more than
    ``max_gap`` apart, or a stamp not after the last (a stall of the machine the samples
    did not share, a step of its clock), break it. The excitation then restarts from the
    first PRBS bit on that sample, with the amplitude already found, and only the part after
    the last restart is analysed; after ``max_restarts`` restarts the experiment ends
    instead (ramp, ``aborted``).
``ramp``
    ΔP ramps linearly from its last value to 0 over ``ramp_time`` (never a step: this joint
    is lightly damped, a step of ΔP swings it through neutral), then ``done`` or ``aborted``.

The envelope :math:`|y| \le E` is checked on every sample of ``settle`` and ``excite``;
leaving it ends the experiment (ramp, then ``aborted`` with a message naming angle, limit and
time). :meth:`Experiment.stop` (Ctrl-C) does the same.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from pam_control.core.arx import TABLE1_A, TABLE1_B
from pam_control.core.sysid import prbs, simulate_arx

SETTLE, EXCITE, RAMP, DONE, ABORTED = "settle", "excite", "ramp", "done", "aborted"
PHASES: tuple[str, ...] = (SETTLE, EXCITE, RAMP, DONE, ABORTED)
PILOT_PEAK_FACTOR: float = 1.5
"""Peak of the whole record over the pilot's peak assumed by the amplitude correction."""
PILOT_MAX_GAIN: float = 3.0
"""Largest increase of the amplitude by one pilot correction (friction, backlash make the
response grow faster than the amplitude)."""
PILOT_ROUNDS: int = 3
"""Most pilot corrections: a correction held back by :data:`PILOT_MAX_GAIN` (the rig wanted
more and ``max_amplitude`` allowed it) is followed by another pilot at the new amplitude."""
REST_WINDOW: float = 0.5
"""Window [s] at the end of ``settle`` that gives the rest angle and the noise."""
REST_STD: float = 0.2
"""The joint is at rest when the angle's std over REST_WINDOW is below this [deg]."""
MAX_EXTRA_SETTLE: float = 6.0
"""Longest extension of ``settle`` while the joint is not at rest [s]."""
MAX_DURATION: float = 60.0
"""Longest excitation [s] (the issue's "around a minute of data at most")."""


@dataclass(frozen=True)
class ExperimentConfig:
    r"""What the experiment does (model units: deg, kPa; times in s).

    Attributes
    ----------
    dt : float
        Sample period T [s].
    operating_point : float
        :math:`u_0`, ΔP about which the joint is excited [kPa].
    amplitude : float
        PRBS amplitude A [kPa]; 0 designs it from the prior model and the envelope.
    min_amplitude, max_amplitude : float
        Bounds of the designed amplitude [kPa].
    peak_fraction : float
        :math:`\rho`: share of the envelope room the prior model's peak may use (0, 1].
    envelope : float
        :math:`E`: the experiment ends if :math:`|y| > E` [deg].
    prbs_order, prbs_hold, seed : int
        PRBS register length, samples per bit, seed.
    settle_time, duration, ramp_time : float
        Phase lengths [s]: rest measurement, excitation (<= 60 s), ramps.
    pilot_time : float
        Excitation after which a designed amplitude is corrected from the measured peak [s]
        (0: no correction).
    max_gap : float
        Longest interval between two excitation samples' stamps that keeps the record
        regular [s] (shorter gaps are interpolated in the analysis).
    max_restarts : int
        Restarts of the excitation allowed after a broken record (0-3).
    prior_a, prior_b : tuple of float
        Prior ARX model (Eq. 9, deg/kPa) used only to design the amplitude.
    """

    dt: float = 0.005
    operating_point: float = 0.0
    amplitude: float = 0.0
    min_amplitude: float = 2.0
    max_amplitude: float = 30.0
    peak_fraction: float = 0.6
    envelope: float = 30.0
    prbs_order: int = 9
    prbs_hold: int = 2
    seed: int = 1
    settle_time: float = 1.0
    pilot_time: float = 3.0
    max_gap: float = 0.1
    max_restarts: int = 1
    duration: float = 30.0
    ramp_time: float = 0.5
    prior_a: tuple[float, ...] = TABLE1_A
    prior_b: tuple[float, ...] = TABLE1_B

    def __post_init__(self) -> None:
        checks = [
            (self.dt > 0.0, "dt must be > 0"),
            (abs(self.operating_point) < 200.0, "operating_point must be within +/-200 kPa"),
            (self.amplitude >= 0.0, "amplitude must be >= 0 (0 = designed)"),
            (0.0 < self.min_amplitude <= self.max_amplitude,
             "need 0 < min_amplitude <= max_amplitude"),
            (0.0 < self.peak_fraction <= 1.0, "peak_fraction must be in (0, 1]"),
            (self.envelope > 0.0, "envelope must be > 0"),
            (self.prbs_hold >= 1, "prbs_hold must be >= 1"),
            (2 <= self.prbs_order <= 20, "prbs_order must be in 2..20"),
            (self.settle_time >= 0.0 and self.ramp_time >= 0.0,
             "settle_time and ramp_time must be >= 0"),
            (0.0 <= self.pilot_time < self.duration, "need 0 <= pilot_time < duration"),
            (self.max_gap >= 2.0 * self.dt, "max_gap must be >= 2 dt"),
            (0 <= self.max_restarts <= 3, "max_restarts must be in 0..3"),
            (0.0 < self.duration <= MAX_DURATION, f"duration must be in (0, {MAX_DURATION}] s"),
            (len(self.prior_a) >= 1 and len(self.prior_b) >= 1, "prior model needs a and b"),
        ]
        for ok, reason in checks:
            if not ok:
                raise ValueError(f"{reason}, got {self!r}")
        values = (self.dt, self.operating_point, self.amplitude, self.min_amplitude,
                  self.max_amplitude, self.peak_fraction, self.envelope, self.settle_time,
                  self.pilot_time, self.max_gap, self.duration, self.ramp_time, *self.prior_a,
                  *self.prior_b)
        if not all(math.isfinite(v) for v in values):
            raise ValueError("experiment parameters must be finite")

    @property
    def n_excite(self) -> int:
        """Samples of the excitation phase."""
        return int(round(self.duration / self.dt))


def unit_excitation(cfg: ExperimentConfig) -> np.ndarray:
    """Return the ±1 PRBS of the excitation phase (``cfg.n_excite`` samples)."""
    return prbs(cfg.n_excite, amplitude=1.0, order=cfg.prbs_order, hold=cfg.prbs_hold,
                seed=cfg.seed)


def design_amplitude(cfg: ExperimentConfig, room: float,
                     excitation: np.ndarray | None = None) -> float:
    r"""PRBS amplitude [kPa] whose prior-model peak uses ``peak_fraction`` of ``room`` [deg].

    .. math:: A = \mathrm{clip}(\rho\,\mathrm{room} / \max_k|G_{prior}\,s_k|, A_{min}, A_{max})

    Returns ``cfg.amplitude`` if it is set (> 0).
    """
    if cfg.amplitude > 0.0:
        return cfg.amplitude
    if room <= 0.0:
        raise ValueError(f"no room in the envelope (room {room:.3g} deg)")
    s = unit_excitation(cfg) if excitation is None else excitation
    peak = float(np.max(np.abs(simulate_arx(cfg.prior_a, cfg.prior_b, s, 1))))
    if not math.isfinite(peak) or peak <= 0.0:
        raise ValueError("the prior model is unstable or has no gain: set amplitude explicitly")
    return float(min(max(cfg.peak_fraction * room / peak, cfg.min_amplitude),
                     cfg.max_amplitude))


@dataclass
class ExperimentRecord:
    """Everything one experiment measured and applied, one entry per sample.

    ``t`` [s] is the sample stamp, ``y`` [deg] the measured angle, ``u`` [kPa] the ΔP sent
    in answer to that sample, ``phase`` the phase it was sent in.
    """

    t: list[float] = field(default_factory=list)
    y: list[float] = field(default_factory=list)
    u: list[float] = field(default_factory=list)
    phase: list[str] = field(default_factory=list)


class Experiment:
    """Settle, excite, ramp out; envelope supervision. See the module docstring.

    Parameters
    ----------
    cfg : ExperimentConfig
        The experiment.
    """

    def __init__(self, cfg: ExperimentConfig) -> None:
        self.cfg = cfg
        self.record = ExperimentRecord()
        self._s = unit_excitation(cfg)
        self.phase = SETTLE
        self.message = ""
        """Why the experiment ended (empty while running / on success: 'completed')."""
        self.amplitude = math.nan
        """PRBS amplitude in use [kPa] (NaN until the excitation starts)."""
        self.pilot_amplitude = math.nan
        """Amplitude of the pilot part (the prior model's design) [kPa]."""
        self._pilot_peak = 0.0
        self._pilot_pending = False
        self._pilot_k0 = 0  # PRBS index where the current pilot window began
        self.pilot_rounds = 0
        """Pilot corrections made (at most :data:`PILOT_ROUNDS`)."""
        self.restarts = 0
        """Restarts of the excitation after a broken record (module docstring)."""
        self.notice = ""
        """What the last restart was about (empty if none)."""
        self._excite_index = 0  # record index of the first sample of the analysed excitation
        self.y0 = math.nan
        """Resting angle measured during settle [deg]."""
        self._t0 = math.nan  # stamp of the first sample
        self._t_excite = math.nan  # stamp of the first sample of the analysed excitation
        self._t_first_excite = math.nan  # stamp of the first excitation sample (settle's end)
        self._rest_start = math.inf  # stamp where the rest window (y0, noise) begins
        self._ramp: tuple[float, float, float] | None = None  # (t_start, u_start, duration)
        self._end_phase = DONE
        self._u = 0.0

    # ---------------------------------------------------------------------------- running
    @property
    def finished(self) -> bool:
        """True once ΔP is back at 0 (``done`` or ``aborted``)."""
        return self.phase in (DONE, ABORTED)

    @property
    def u(self) -> float:
        """Last commanded ΔP [kPa]."""
        return self._u

    def stop(self, reason: str) -> None:
        """End the experiment now: ramp ΔP to 0, then ``aborted`` with ``reason``."""
        if self.phase in (SETTLE, EXCITE):
            self._start_ramp(self.record.t[-1] if self.record.t else 0.0, ABORTED, reason)

    def abort_now(self, reason: str) -> None:
        """End at once, without a ramp.

        Only for when no samples arrive to ramp on: the valve driver's watchdog then holds
        the safe state.
        """
        if not self.finished:
            self.phase = ABORTED
            self.message = reason
            self._u = 0.0

    def _start_ramp(self, t: float, end_phase: str, message: str) -> None:
        self.phase = RAMP
        self._end_phase = end_phase
        self.message = message
        self._ramp = (t, self._u, self.cfg.ramp_time)

    def step(self, t: float, y: float) -> float:
        """Record sample (t [s], y [deg]) and return the ΔP [kPa] to apply until the next.

        Raises
        ------
        ValueError
            If ``t`` or ``y`` is not finite (nothing recorded).
        """
        if not (math.isfinite(t) and math.isfinite(y)):
            raise ValueError(f"sample must be finite, got t={t!r}, y={y!r}")
        cfg = self.cfg
        if math.isnan(self._t0):
            self._t0 = t
        if self.phase in (SETTLE, EXCITE) and abs(y) > cfg.envelope:
            self._start_ramp(t, ABORTED, (
                f"angle {y:+.2f} deg left the envelope +/-{cfg.envelope:g} deg at "
                f"t = {t - self._t0:.2f} s ({self.phase} phase): experiment ended, dP ramped "
                f"to 0 over {cfg.ramp_time:g} s; no model identified"))
        if self.phase == EXCITE:
            gap = t - self.record.t[-1]
            if gap > cfg.max_gap or gap <= 0.0:
                self._restart(t, gap)
        if self.phase == SETTLE:
            u = self._settle(t, y)
        elif self.phase == EXCITE:
            k = int(round((t - self._t_excite) / cfg.dt))
            if k >= self._s.size:
                self._start_ramp(t, DONE, "completed")
                u = self._ramp_value(t)
            else:
                if self._pilot_pending:
                    self._pilot(k, y)
                u = cfg.operating_point + self.amplitude * float(self._s[k])
        elif self.phase == RAMP:
            u = self._ramp_value(t)
        else:
            u = 0.0
        label = self.phase
        if self.phase == RAMP and self._ramp is not None and u == 0.0 \
                and t - self._ramp[0] >= self._ramp[2]:
            self.phase = self._end_phase
        self._u = u
        rec = self.record
        rec.t.append(t)
        rec.y.append(y)
        rec.u.append(u)
        rec.phase.append(label)
        return u

    def _restart(self, t: float, gap: float) -> None:
        """Restart the excitation on sample ``t`` (stamps ``gap`` [s] apart), or end it."""
        cfg = self.cfg
        what = (f"two consecutive sample stamps {gap:+.3f} s apart at t = {t - self._t0:.2f} s "
                f"(a stall of the machine or a step of its clock; at most "
                f"{cfg.max_gap * 1e3:g} ms keeps the record regular)")
        if self.restarts >= cfg.max_restarts:
            self._start_ramp(t, ABORTED, (
                f"{what}: the excitation record is broken and the {cfg.max_restarts} "
                f"restart(s) allowed are used: experiment ended, dP ramped to 0 over "
                f"{cfg.ramp_time:g} s; no model identified"))
            return
        self.restarts += 1
        self.notice = (f"{what}: excitation restarted ({self.restarts} of "
                       f"{cfg.max_restarts}); the samples before are not analysed")
        self._t_excite = t
        self._excite_index = len(self.record.t)
        if self._pilot_pending:  # the pilot starts over with its amplitude
            self.amplitude, self._pilot_peak = self.pilot_amplitude, 0.0
            self._pilot_k0 = self.pilot_rounds = 0

    def _settle(self, t: float, y: float) -> float:
        cfg = self.cfg
        elapsed = t - self._t0
        if cfg.ramp_time > 0.0 and elapsed < cfg.ramp_time:
            return cfg.operating_point * elapsed / cfg.ramp_time
        if elapsed < cfg.ramp_time + cfg.settle_time:
            return cfg.operating_point
        # at rest? the last REST_WINDOW of samples (a loaded joint may still swing after
        # its sag when the experiment starts); wait up to MAX_EXTRA_SETTLE for it
        start = max(t - REST_WINDOW, self._t0 + cfg.ramp_time)
        rest = [yy for tt, yy in zip(self.record.t, self.record.y, strict=True)
                if tt >= start]
        moving = len(rest) > 1 and float(np.std(rest)) > REST_STD
        if moving and elapsed < cfg.ramp_time + cfg.settle_time + MAX_EXTRA_SETTLE:
            return cfg.operating_point
        # end of settle: measure the rest angle, design the amplitude, start the excitation
        self._rest_start = start
        self.y0 = float(np.mean(rest)) if rest else y
        try:
            self.amplitude = design_amplitude(cfg, cfg.envelope - abs(self.y0), self._s)
        except ValueError as exc:
            self._start_ramp(t, ABORTED, f"cannot excite: {exc}; experiment ended")
            return self._ramp_value(t)
        self.phase = EXCITE
        self._t_excite = self._t_first_excite = t
        self._excite_index = len(self.record.t)
        self.pilot_amplitude = self.amplitude
        self._pilot_pending = cfg.amplitude == 0.0 and cfg.pilot_time > 0.0
        return cfg.operating_point + self.amplitude * float(self._s[0])

    def _pilot(self, k: int, y: float) -> None:
        cfg = self.cfg
        self._pilot_peak = max(self._pilot_peak, abs(y - self.y0))
        if (k - self._pilot_k0) * cfg.dt < cfg.pilot_time:
            return
        self._pilot_pending = False
        self.pilot_rounds += 1
        room = cfg.envelope - abs(self.y0)
        if self._pilot_peak > 0.0:
            wanted = self.amplitude * cfg.peak_fraction * room / (PILOT_PEAK_FACTOR
                                                                  * self._pilot_peak)
            scaled = min(wanted, PILOT_MAX_GAIN * self.amplitude)
            scaled = float(min(max(scaled, cfg.min_amplitude), cfg.max_amplitude))
            # a follow-up pilot only continues the held-back increase: the first one found
            # the amplitude in use too small already
            self.amplitude = scaled if self.pilot_rounds == 1 else max(self.amplitude, scaled)
            held_back = wanted > scaled and self.amplitude < cfg.max_amplitude
            room_left = (self._s.size - k) * cfg.dt > 2.0 * cfg.pilot_time
            if held_back and room_left and self.pilot_rounds < PILOT_ROUNDS:
                self._pilot_pending, self._pilot_peak, self._pilot_k0 = True, 0.0, k

    def _ramp_value(self, t: float) -> float:
        assert self._ramp is not None
        t_start, u_start, length = self._ramp
        if length <= 0.0 or t - t_start >= length:
            return 0.0
        return u_start * (1.0 - (t - t_start) / length)

    # ---------------------------------------------------------------------------- results
    def excitation_slice(self) -> slice:
        """Return the indices of :attr:`record` sent in the analysed ``excite`` phase.

        That is the excitation after its last restart (all of it if it never restarted).
        """
        idx = [i for i, p in enumerate(self.record.phase)
               if p == EXCITE and i >= self._excite_index]
        return slice(idx[0], idx[-1] + 1) if idx else slice(0, 0)

    @property
    def rest_interval(self) -> tuple[float, float]:
        """Return the ``(start, end)`` stamps [s] of the rest before the excitation.

        Its last ``settle_time``, ending at the first excitation sample (not a restart's: the
        joint was excited then); NaN before the excitation began.
        """
        end = self._t_first_excite
        return end - self.cfg.settle_time, end

    def settle_values(self) -> np.ndarray:
        """Return the angles [deg] measured at rest (the last window of ``settle``)."""
        rec = self.record
        return np.array([y for t, y, p in zip(rec.t, rec.y, rec.phase, strict=True)
                         if p == SETTLE and t >= self._rest_start])


def as_tuple(values: Sequence[float]) -> tuple[float, ...]:
    """Float tuple of ``values`` (ParamSpec lists -> ExperimentConfig fields)."""
    return tuple(float(v) for v in values)


__all__ = [
    "ABORTED",
    "DONE",
    "EXCITE",
    "MAX_DURATION",
    "PHASES",
    "RAMP",
    "SETTLE",
    "Experiment",
    "ExperimentConfig",
    "ExperimentRecord",
    "as_tuple",
    "design_amplitude",
    "unit_excitation",
]
