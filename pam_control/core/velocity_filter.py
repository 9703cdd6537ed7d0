r"""Joint velocity from a quantised angle: a first-order low-pass of the backward difference.

The potentiometer ADC resolves 1 count = 1.15e-3 rad (270° over 4096 counts); the raw backward
difference at T = 5 ms is then 0.23 rad/s per count of noise (−0.92 rad/s was seen at rest).
:class:`VelocityFilter` smooths it with a discrete first-order low-pass whose coefficient is
exact for any sample interval (missed samples stretch :math:`\Delta t_k`):

.. math::
    d_k = \frac{\theta_k - \theta_{k-1}}{\Delta t_k},\qquad
    v_k = v_{k-1} + a_k (d_k - v_{k-1}),\qquad a_k = 1 - e^{-2\pi f_c \Delta t_k}

(:math:`f_c` the cut-off [Hz]; the first sample after :meth:`VelocityFilter.reset` gives
:math:`v = 0`). At :math:`f_c` = 10 Hz and T = 5 ms, :math:`a = 0.270`: one count of noise moves
:math:`v` by at most 0.062 rad/s instead of 0.23 rad/s, a constant speed is tracked without
bias, and the group delay is :math:`1/(2\pi f_c)` ≈ 16 ms (2.9° of phase at the paper's 0.5 Hz).
Pure Python, no allocation: it runs in the sensor's 200 Hz callback.
"""

from __future__ import annotations

import math

__all__ = ["VelocityFilter"]


class VelocityFilter:
    """First-order low-pass velocity estimate (module docstring equation).

    Parameters
    ----------
    cutoff_hz : float
        Cut-off frequency :math:`f_c` [Hz], finite and > 0.
    """

    def __init__(self, cutoff_hz: float) -> None:
        self.cutoff_hz = cutoff_hz
        self.velocity = 0.0
        self._last_ns: int | None = None
        self._last_theta = 0.0

    @property
    def cutoff_hz(self) -> float:
        """Cut-off frequency [Hz]."""
        return self._cutoff

    @cutoff_hz.setter
    def cutoff_hz(self, value: float) -> None:
        if not (math.isfinite(value) and value > 0.0):
            raise ValueError(f"velocity cut-off must be finite and > 0 Hz, got {value}")
        self._cutoff = float(value)
        self._w = 2.0 * math.pi * self._cutoff

    def reset(self) -> None:
        """Forget the history: the next sample gives 0 (call after a restart or a gap)."""
        self._last_ns = None
        self.velocity = 0.0

    def update(self, t_ns: int, theta: float) -> float:
        """Feed the angle ``theta`` [rad] sampled at ``t_ns`` [ns]; return the velocity [rad/s].

        A sample that is not later than the previous one leaves the estimate unchanged.
        """
        last = self._last_ns
        if last is None:
            self._last_ns, self._last_theta = t_ns, theta
            self.velocity = 0.0
            return 0.0
        dt = (t_ns - last) * 1e-9
        if dt <= 0.0:
            return self.velocity
        a = 1.0 - math.exp(-self._w * dt)
        self.velocity += a * ((theta - self._last_theta) / dt - self.velocity)
        self._last_ns, self._last_theta = t_ns, theta
        return self.velocity
