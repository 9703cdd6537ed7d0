r"""Controlled stops of the two regulators: a jerk-limited ramp of the set pressures (no rclpy).

Why a ramp
----------
Near :math:`P_0` the joint is a lightly damped second-order system from :math:`\Delta P` [kPa]
to :math:`\theta` [deg] (``rig/physics.py``, ``linearise``; Eq. 8 of the paper)

.. math:: \ddot\theta + 2\zeta\omega_n\dot\theta + \omega_n^2\theta
          = K\,\omega_n^2\,\Delta P, \qquad K \approx 0.595\ \mathrm{deg/kPa},\
          \omega_n \approx 41\ \mathrm{rad/s},\ \zeta \approx 0.06 .

A step of :math:`\Delta P` by :math:`D` gives a peak speed of about
:math:`K D \omega_n e^{-\zeta\pi/2}` (≈ 22.5 °/s per kPa): stepping from 50 kPa to 0 swings the
joint through neutral at ≈ 1,100 °/s (``test/test_valve_ramp.py`` measures it).

Derivation of the stop rate
---------------------------
While :math:`\Delta P` changes at a constant rate :math:`R` [kPa/s] the joint follows
quasi-statically at :math:`\dot\theta = K R` (the steady state of the system above under a
ramp input). The *transitions* into and out of that rate excite the resonance: a sudden
rate change (a linear ramp) gives a velocity overshoot of
:math:`1 + e^{-\pi\zeta/\sqrt{1-\zeta^2}} \approx 1.83` (:data:`LINEAR_RAMP_OVERSHOOT`),
while spreading each rate change uniformly over one natural period
:math:`T_n = 2\pi/\omega_n \approx 0.15` s (constant jerk, an S-curve) leaves almost no residual
oscillation (the residual of a rate change spread over :math:`T_b` is
:math:`|\mathrm{sinc}(\omega_n T_b / 2)|` of the sudden one: zero at :math:`T_b = T_n`, below
0.22 for every :math:`T_b \ge T_n`). So for a joint speed limit :math:`v_{max}` [deg/s]

.. math:: R = \frac{v_{max}}{K\,m}

with :math:`m` = :data:`SCURVE_MARGIN` (1.25: covers a blend time off the natural period by
±30 % and the DC gain's change with the working point) for the S-curve, and
:math:`m` = :data:`LINEAR_MARGIN` (2.0 ≥ 1.83) for a module's linear ramp. Defaults:
:math:`v_{max}` = 30 °/s → :math:`R` ≈ 40 kPa/s (S-curve, ~1.4 s from 50 kPa) and
≈ 25 kPa/s (linear). Measured on ``RigModel`` from rest at θ ≈ 29.8° (ΔP = 50 kPa): step
1,127 °/s; linear ramp at :math:`v_{max}/K` 55 °/s (1.83 ×); S-curve at :math:`v_{max}/K` with
:math:`T_b = T_n` 31.4 °/s (1.05 ×).

The ramp acts on the pair :math:`(P_1, P_2)`: both channels move along the same normalised
profile :math:`s(t) \in [0, 1]`, :math:`P_i(t) = P_i^{start} + s(t)(P_i^{target} -
P_i^{start})`, over the distance :math:`D = \max_i |P_i^{target} - P_i^{start}|`
(= :math:`|\Delta P|` for a stop to P0/P0).
"""

from __future__ import annotations

import math

__all__ = [
    "DC_GAIN_DEG_PER_KPA",
    "LINEAR_MARGIN",
    "LINEAR_RAMP_OVERSHOOT",
    "MAX_STEP_S",
    "NATURAL_PERIOD_S",
    "SCURVE_MARGIN",
    "PressureRamp",
    "ramp_distance",
    "ramp_duration",
    "stop_rate",
]

DC_GAIN_DEG_PER_KPA = 0.595
"""Rig DC gain :math:`K` dθ/dΔP [deg/kPa] (``linearise(RigParams()).dc_gain``: 0.5953)."""
NATURAL_PERIOD_S = 2.0 * math.pi / 41.3
"""Natural period :math:`T_n = 2\\pi/\\omega_n` [s] of the rig (0.152 s)."""
LINEAR_RAMP_OVERSHOOT = 1.0 + math.exp(-math.pi * 0.06 / math.sqrt(1.0 - 0.06**2))
"""Velocity overshoot of a sudden rate change for ζ = 0.06 (≈ 1.83)."""
MAX_STEP_S = 0.01
"""Largest ramp time one write may advance (:meth:`PressureRamp.step`): two 5 ms periods, so a
late write moves ΔP by at most ``rate * 10 ms`` (0.4 kPa at 40 kPa/s)."""
SCURVE_MARGIN = 1.25
"""Margin :math:`m` of :func:`stop_rate` for the S-curve (blend ≈ one natural period)."""
LINEAR_MARGIN = 2.0
"""Margin :math:`m` of :func:`stop_rate` for a linear ramp (≥ :data:`LINEAR_RAMP_OVERSHOOT`)."""


def stop_rate(max_speed_deg_s: float, dc_gain_deg_per_kpa: float = DC_GAIN_DEG_PER_KPA,
              margin: float = SCURVE_MARGIN) -> float:
    r"""Ramp rate :math:`R = v_{max} / (K m)` [Pa/s] keeping the joint under ``max_speed_deg_s``.

    Parameters
    ----------
    max_speed_deg_s
        Joint speed limit during a stop, :math:`v_{max}` [deg/s], > 0.
    dc_gain_deg_per_kpa
        Rig DC gain :math:`K` [deg/kPa], > 0.
    margin
        :math:`m` (see the module docstring), ≥ 1.
    """
    if not (max_speed_deg_s > 0 and dc_gain_deg_per_kpa > 0 and margin >= 1.0):
        raise ValueError(f"need max_speed > 0, dc_gain > 0, margin >= 1, got "
                         f"{max_speed_deg_s}, {dc_gain_deg_per_kpa}, {margin}")
    return max_speed_deg_s / (dc_gain_deg_per_kpa * margin) * 1e3


def ramp_duration(distance: float, rate: float, blend: float) -> float:
    """Duration [s] of :func:`ramp_distance` over ``distance`` (same units as ``rate`` · s)."""
    d = abs(distance)
    if d == 0.0:
        return 0.0
    if blend <= 0.0:
        return d / rate
    if d >= rate * blend:
        return d / rate + blend
    return 2.0 * math.sqrt(d * blend / rate)


def ramp_distance(distance: float, rate: float, blend: float, t: float) -> float:
    r"""Distance covered at time ``t`` [s] by a jerk-limited ramp over ``distance`` (≥ 0).

    The rate rises linearly from 0 to ``rate`` over ``blend`` seconds (acceleration
    :math:`a = R/T_b`), cruises, and falls back to 0 over ``blend`` seconds; a distance too
    short to reach ``rate`` gives a triangular rate profile (peak :math:`\sqrt{D a}`).
    ``blend = 0`` is the linear (constant-rate) ramp. Position, rate are continuous; the
    result is clamped to ``[0, distance]``.
    """
    d = abs(distance)
    if t <= 0.0 or d == 0.0:
        return 0.0
    if blend <= 0.0:
        return min(rate * t, d)
    a = rate / blend
    if d >= rate * blend:
        total = d / rate + blend
        if t < blend:
            s = 0.5 * a * t * t
        elif t < total - blend:
            s = 0.5 * rate * blend + rate * (t - blend)
        elif t < total:
            s = d - 0.5 * a * (total - t) ** 2
        else:
            s = d
    else:
        t1 = math.sqrt(d / a)
        if t < t1:
            s = 0.5 * a * t * t
        elif t < 2.0 * t1:
            s = d - 0.5 * a * (2.0 * t1 - t) ** 2
        else:
            s = d
    return min(max(s, 0.0), d)


class PressureRamp:
    """A ramp of both set pressures from ``start`` to ``target`` [Pa], starting at ``t0`` [s].

    Parameters
    ----------
    start, target
        ``(P1, P2)`` [Pa].
    t0
        Start instant [s] (any monotonic time base).
    rate
        Largest rate of either channel [Pa/s], > 0.
    blend
        Jerk-limited blend time [s] (0 = linear ramp).
    max_duration
        If finite, the rate is raised so that the ramp ends within this [s] (shutdown).
    """

    def __init__(self, start: tuple[float, float], target: tuple[float, float], t0: float,
                 rate: float, blend: float = 0.0, max_duration: float = math.inf) -> None:
        if not rate > 0.0:
            raise ValueError(f"rate must be > 0, got {rate}")
        self.start = (float(start[0]), float(start[1]))
        self.target = (float(target[0]), float(target[1]))
        self.t0 = t0
        self.distance = max(abs(self.target[0] - self.start[0]),
                            abs(self.target[1] - self.start[1]))
        self.blend = max(blend, 0.0)
        self.rate = rate
        self.duration = ramp_duration(self.distance, rate, self.blend)
        if self.duration > max_duration > 0.0:
            # same shape, compressed in time: every rate scales by duration / max_duration
            scale = self.duration / max_duration
            self.rate, self.blend = rate * scale, self.blend / scale
            self.duration = ramp_duration(self.distance, self.rate, self.blend)
        self.t_end = t0 + self.duration
        self._t = t0
        self._last = t0

    def fraction(self, t: float) -> float:
        r"""Return the normalised progress :math:`s(t) \in [0, 1]`."""
        if self.distance == 0.0 or t >= self.t_end:
            return 1.0
        return ramp_distance(self.distance, self.rate, self.blend, t - self.t0) / self.distance

    def at(self, t: float) -> tuple[float, float]:
        """Set pressures ``(P1, P2)`` [Pa] at ``t``."""
        s = self.fraction(t)
        if s >= 1.0:
            return self.target
        (a1, a2), (b1, b2) = self.start, self.target
        return a1 + s * (b1 - a1), a2 + s * (b2 - a2)

    def done(self, t: float) -> bool:
        """Return True from ``t_end`` on."""
        return t >= self.t_end

    def step(self, now: float, max_step: float = math.inf) -> tuple[float, float]:
        """Advance the ramp's own clock by ``min(now - last call, max_step)``; return the pair.

        A writer that was stalled (a busy executor, a descheduled thread) then continues the
        ramp where it left off instead of jumping to ``at(now)``: one write never moves the
        set pressures by more than ``rate * max_step``, so a stall slows the stop down rather
        than turning it into a step.
        """
        dt = now - self._last
        self._last = now
        if dt > 0.0:
            self._t = min(self._t + min(dt, max_step), self.t_end)
        return self.at(self._t)

    @property
    def finished(self) -> bool:
        """True once :meth:`step` has reached the end of the ramp."""
        return self._t >= self.t_end
