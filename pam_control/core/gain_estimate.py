r"""Online estimate of the plant's input gain relative to an identified ARX model (no rclpy).

A PAM joint's gain drifts from the identified one (load, pressure level, temperature, wear of
the braid) and the rig-matched law predicts with the model's gain: in issue 10's grid a 0.6×
or 1.4× gain error alone is what leaves the receding-horizon law behind the delay-compensated
one (``msg_docs/control_law.md`` §11). The model's poles are kept; its input part is scaled
by :math:`\theta`, estimated by recursive least squares with an offset :math:`c` (a load's
torque, the model's own offset):

.. math::
    z_k = y_k + \sum_{i=1}^{n} a_i y_{k-i} = \theta\,\varphi_k + c,
    \qquad \varphi_k = \sum_{j=1}^{m} b_j v_{k-j}

with the *measured* angles :math:`y` [deg] and the effective (post-regulator) inputs
:math:`v` [kPa] of the law's prediction model, so :math:`z, \varphi, c` are in deg and
:math:`\theta` is dimensionless (1: the identified gain).

RLS with exponential forgetting :math:`\lambda = 1 - T/T_\theta` (``memory`` :math:`T_\theta`),
applied only while the regressor moves, :math:`|\varphi_k - \bar\varphi_k| \ge` ``gate``
(:math:`\bar\varphi` its first-order low-pass, time constant :data:`GAIN_GATE_TAU_S`): holding
still neither winds the covariance up nor lets :math:`\theta` drift along the line
:math:`\theta\varphi + c = z`, from a few tenths of a second after the joint stops.
The covariance's trace is kept at most :math:`2P_0`, :math:`\theta` changes by at most
``rate`` per second and stays in [``low``, ``high``]: a poor start (the joint at rest, the
load sagging) cannot make the law abruptly more aggressive.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import NamedTuple

__all__ = ["GAIN_GATE_DEG", "GAIN_GATE_TAU_S", "GAIN_P0", "GainState", "InputGainEstimator"]

GAIN_GATE_DEG = 0.05
r"""Least movement of the regressor :math:`|\varphi_k - \bar\varphi_k|` [deg] for which the
estimate forgets (about the angle noise of the ``paper`` rig)."""
GAIN_GATE_TAU_S = 0.2
r"""Time constant [s] of the running mean :math:`\bar\varphi` the movement is measured from."""
GAIN_P0 = 10.0
"""Initial covariance of :math:`(\\theta, c)` [-, deg²] (and half its trace bound)."""


class GainState(NamedTuple):
    """The estimator's state after one sample (proposed by :meth:`InputGainEstimator.propose`)."""

    theta: float
    offset: float
    cov: tuple[float, float, float]  # P11, P12, P22
    phi_mean: float


class InputGainEstimator:
    r"""Recursive least-squares estimate of :math:`\theta` (module docstring for the equations).

    Parameters
    ----------
    a, b : sequence of float
        The identified ARX model (Eq. 9) [-], [deg/kPa].
    dt : float
        Sample time T [s].
    memory : float
        :math:`T_\theta` [s] (> T): the forgetting horizon.
    low, high : float
        Bounds on :math:`\theta` [-], 0 < low <= 1 <= high.
    rate : float
        Largest change of :math:`\theta` per second [1/s] (> 0).
    gate : float
        Least regressor movement for forgetting [deg] (>= 0).

    Raises
    ------
    ValueError
        For a parameter outside its range.
    """

    def __init__(self, a: Sequence[float], b: Sequence[float], dt: float, memory: float,
                 low: float, high: float, rate: float, gate: float = GAIN_GATE_DEG) -> None:
        if not (dt > 0.0 and math.isfinite(dt)):
            raise ValueError(f"dt must be > 0 s, got {dt!r}")
        if not (memory > dt and math.isfinite(memory)):
            raise ValueError(f"gain_memory must be > dt ({dt} s), got {memory!r} s")
        if not (0.0 < low <= 1.0 <= high and math.isfinite(high)):
            raise ValueError(f"need 0 < gain_min <= 1 <= gain_max, got {low!r}, {high!r}")
        if not (rate > 0.0 and math.isfinite(rate)):
            raise ValueError(f"gain_rate must be > 0 1/s, got {rate!r}")
        if not (gate >= 0.0 and math.isfinite(gate)):
            raise ValueError(f"gate must be >= 0 deg, got {gate!r}")
        self._a = tuple(float(x) for x in a)
        self._b = tuple(float(x) for x in b)
        self._lam = 1.0 - dt / memory
        self._low, self._high = float(low), float(high)
        self._step = rate * dt
        self._follow = min(1.0, dt / GAIN_GATE_TAU_S)
        self._gate = float(gate)
        self.reset()

    def reset(self) -> None:
        r"""Back to the identified gain (:math:`\theta = 1`, :math:`c = 0`, :math:`P = P_0 I`)."""
        self.state = GainState(1.0, 0.0, (GAIN_P0, 0.0, GAIN_P0), math.nan)
        self.restart()

    def restart(self) -> None:
        """Forget the angle history (after a gap or a hand-over); keep the estimate."""
        self._ys: list[float] = []

    @property
    def theta(self) -> float:
        r""":math:`\theta` [-]: the plant's input gain over the model's."""
        return self.state.theta

    def propose(self, y: float, vs: Sequence[float]) -> GainState | None:
        r"""Return the state after measuring ``y`` [deg], or None (history not full yet).

        ``vs`` = :math:`(v_{k-1}, \dots, v_{k-m})` [kPa]. Nothing changes until :meth:`commit`.
        """
        n = len(self._a)
        if len(self._ys) < n:
            return None
        z = y
        for ai, yi in zip(self._a, self._ys, strict=False):
            z += ai * yi
        phi = 0.0
        for bj, vj in zip(self._b, vs, strict=False):
            phi += bj * vj
        st = self.state
        p11, p12, p22 = st.cov
        mean = phi if math.isnan(st.phi_mean) else st.phi_mean
        lam = self._lam if abs(phi - mean) >= self._gate else 1.0
        px1 = p11 * phi + p12
        px2 = p12 * phi + p22
        den = lam + phi * px1 + px2
        k1, k2 = px1 / den, px2 / den
        err = z - (st.theta * phi + st.offset)
        theta = st.theta + k1 * err
        offset = st.offset + k2 * err
        p11, p12, p22 = (p11 - k1 * px1) / lam, (p12 - k1 * px2) / lam, (p22 - k2 * px2) / lam
        trace = p11 + p22
        if trace > 2.0 * GAIN_P0:
            f = 2.0 * GAIN_P0 / trace
            p11, p12, p22 = p11 * f, p12 * f, p22 * f
        theta = min(max(theta, st.theta - self._step), st.theta + self._step)
        theta = min(max(theta, self._low), self._high)
        mean += self._follow * (phi - mean)
        if not (math.isfinite(theta) and math.isfinite(offset)):
            return None
        return GainState(theta, offset, (p11, p12, p22), mean)

    def commit(self, proposal: GainState | None, y: float) -> None:
        """Take ``proposal`` (if any) and push the measured ``y`` [deg] into the history."""
        if proposal is not None:
            self.state = proposal
        self._ys = [y, *self._ys[: len(self._a) - 1]]
