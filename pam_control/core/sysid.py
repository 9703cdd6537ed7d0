r"""System identification: PRBS excitation, least-squares ARX fit and ZOH conversions.

The ARX structure is the paper's Eq. 9 without the disturbance,

.. math::

    y_k = -\sum_{i=1}^{n_a} a_i y_{k-i} + \sum_{j=1}^{n_b} b_j u_{k-j-n_k+1},

fitted by ordinary least squares (equation error). Units are whatever the data are in; the
Table 1 fit uses degrees and kPa at T = 5 ms. :func:`second_order_zoh` and
:func:`arx_to_continuous` map between Eq. 8's :math:`(c_1, c_2, c_3)` and
:math:`(a_1, a_2, b_1, b_2)`. Pure numpy, never imports rclpy.
"""

from __future__ import annotations

import cmath
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

# Feedback taps of maximal-length Fibonacci LFSRs (bit numbers, 1-based), orders 2..20.
_LFSR_TAPS: dict[int, tuple[int, ...]] = {
    2: (2, 1), 3: (3, 2), 4: (4, 3), 5: (5, 3), 6: (6, 5), 7: (7, 6), 8: (8, 6, 5, 4),
    9: (9, 5), 10: (10, 7), 11: (11, 9), 12: (12, 11, 10, 4), 13: (13, 12, 11, 8),
    14: (14, 13, 12, 2), 15: (15, 14), 16: (16, 15, 13, 4), 17: (17, 14), 18: (18, 11),
    19: (19, 18, 17, 14), 20: (20, 17),
}


def prbs(
    n_samples: int, *, amplitude: float = 1.0, order: int = 10, hold: int = 1, seed: int = 1
) -> np.ndarray:
    r"""Maximum-length pseudo-random binary sequence of +/- ``amplitude``.

    A Fibonacci LFSR of ``order`` bits (period :math:`2^{order} - 1` bits); each bit is held
    for ``hold`` samples, which moves the excitation power below :math:`1/(2\,hold\,T)`.

    Parameters
    ----------
    n_samples : int
        Length of the output.
    amplitude : float
        Output levels are ``+amplitude`` and ``-amplitude`` (units of the input).
    order : int
        LFSR length, 2..20.
    hold : int
        Samples per bit, >= 1.
    seed : int
        Selects the (non-zero) initial register state.

    Returns
    -------
    numpy.ndarray
        ``n_samples`` values.
    """
    if order not in _LFSR_TAPS:
        raise ValueError(f"order must be in 2..20, got {order!r}")
    if hold < 1:
        raise ValueError(f"hold must be >= 1, got {hold!r}")
    if n_samples < 0:
        raise ValueError(f"n_samples must be >= 0, got {n_samples!r}")
    if not math.isfinite(amplitude):
        raise ValueError(f"amplitude must be finite, got {amplitude!r}")
    period = (1 << order) - 1
    state = seed % period + 1
    shifts = [order - tap for tap in _LFSR_TAPS[order]]
    n_bits = -(-n_samples // hold)
    bits = np.empty(n_bits, dtype=float)
    for i in range(n_bits):
        bits[i] = state & 1
        feedback = 0
        for s in shifts:
            feedback ^= (state >> s) & 1
        state = (state >> 1) | (feedback << (order - 1))
    return (amplitude * (2.0 * np.repeat(bits, hold)[:n_samples] - 1.0)).astype(float)


@dataclass(frozen=True)
class ArxFit:
    """Result of :func:`fit_arx`.

    Attributes
    ----------
    a : tuple of float
        :math:`(a_1, ..., a_{n_a})`, Eq. 9 sign convention.
    b : tuple of float
        :math:`(b_1, ..., b_{n_b})`.
    stderr_a, stderr_b : tuple of float
        Standard errors of the estimates (white equation-error assumption).
    residual_std : float
        Standard deviation of the one-step prediction error (units of ``y``).
    n_samples : int
        Rows of the regression.
    nk : int
        Input delay in samples used by the fit.
    """

    a: tuple[float, ...]
    b: tuple[float, ...]
    stderr_a: tuple[float, ...]
    stderr_b: tuple[float, ...]
    residual_std: float
    n_samples: int
    nk: int = 1

    @property
    def dc_gain(self) -> float:
        r"""Steady-state gain :math:`\sum b / (1 + \sum a)`."""
        return sum(self.b) / (1.0 + sum(self.a))


def fit_arx(
    y: Sequence[float] | np.ndarray,
    u: Sequence[float] | np.ndarray,
    na: int = 2,
    nb: int = 2,
    nk: int = 1,
    method: str = "ls",
) -> ArxFit:
    r"""Least-squares ARX(na, nb) fit of Eq. 9 from input/output samples.

    ``y[k]`` is measured at tick k, before ``u[k]`` is applied (and held until tick k+1), so
    with ``nk = 1`` the model reads :math:`y_k = -\sum a_i y_{k-i} + \sum b_j u_{k-j}`.

    Ordinary least squares (``method="ls"``) is biased when ``y`` carries measurement noise
    (the noisy past outputs are regressors); for a lightly damped plant sampled fast the bias
    in :math:`a_i` is large even for ADC quantisation alone. ``method="iv"`` removes it with
    instrumental variables: the noise-free output of the LS model simulated from ``u``
    replaces the measured past outputs as instruments, iterated three times.

    Parameters
    ----------
    y, u : array-like
        Output and input samples of equal length.
    na, nb : int
        Orders (>= 1, >= 1).
    nk : int
        Input delay in samples (>= 0).
    method : {"ls", "iv"}
        Ordinary least squares or instrumental variables.

    Returns
    -------
    ArxFit
        Estimates, standard errors and residual standard deviation.
    """
    yv = np.asarray(y, dtype=float)
    uv = np.asarray(u, dtype=float)
    if yv.ndim != 1 or yv.shape != uv.shape:
        raise ValueError(f"y and u must be 1-D of equal length, got {yv.shape} and {uv.shape}")
    if na < 1 or nb < 1 or nk < 0:
        raise ValueError(f"need na >= 1, nb >= 1, nk >= 0, got {na}, {nb}, {nk}")
    if not (np.all(np.isfinite(yv)) and np.all(np.isfinite(uv))):
        raise ValueError("y and u must be finite")
    start = max(na, nb + nk - 1)
    rows = yv.size - start
    n_par = na + nb
    if rows <= n_par:
        raise ValueError(f"need more than {start + n_par} samples, got {yv.size}")
    cols = [-yv[start - i: yv.size - i] for i in range(1, na + 1)]
    cols += [uv[start - j - nk + 1: uv.size - j - nk + 1] for j in range(1, nb + 1)]
    phi = np.column_stack(cols)
    target = yv[start:]
    if method not in ("ls", "iv"):
        raise ValueError(f"method must be 'ls' or 'iv', got {method!r}")
    theta, _, rank, _ = np.linalg.lstsq(phi, target, rcond=None)
    if rank < n_par:
        raise ValueError("regression is rank deficient: the input does not excite the system")
    zeta = phi
    if method == "iv":
        for _ in range(3):
            y_sim = _simulate_arx(theta[:na], theta[na:], uv, nk)
            if not np.all(np.isfinite(y_sim)) or np.max(np.abs(y_sim)) > 1e6 * (
                np.max(np.abs(yv)) + 1.0
            ):
                break  # unstable intermediate model: keep the last estimate
            zeta = np.column_stack(
                [-y_sim[start - i: yv.size - i] for i in range(1, na + 1)] + cols[na:]
            )
            theta = np.linalg.solve(zeta.T @ phi, zeta.T @ target)
    resid = target - phi @ theta
    sigma2 = float(resid @ resid) / (rows - n_par)
    zp_inv = np.linalg.inv(zeta.T @ phi)
    cov = sigma2 * zp_inv @ (zeta.T @ zeta) @ zp_inv.T
    stderr = np.sqrt(np.clip(np.diag(cov), 0.0, None))
    return ArxFit(
        a=tuple(float(v) for v in theta[:na]),
        b=tuple(float(v) for v in theta[na:]),
        stderr_a=tuple(float(v) for v in stderr[:na]),
        stderr_b=tuple(float(v) for v in stderr[na:]),
        residual_std=math.sqrt(sigma2),
        n_samples=rows,
        nk=nk,
    )


def _simulate_arx(a: np.ndarray, b: np.ndarray, u: np.ndarray, nk: int) -> np.ndarray:
    """Noise-free output of the ARX model driven by ``u`` from zero initial conditions."""
    y = np.zeros(u.size)
    na, nb = a.size, b.size
    for k in range(u.size):
        acc = 0.0
        for i in range(1, min(na, k) + 1):
            acc -= a[i - 1] * y[k - i]
        for j in range(1, nb + 1):
            idx = k - j - nk + 1
            if idx >= 0:
                acc += b[j - 1] * u[idx]
        y[k] = acc
    return y


def _expm(m: np.ndarray) -> np.ndarray:
    """Matrix exponential of a small matrix (scaling and squaring of a Taylor series)."""
    norm = float(np.max(np.sum(np.abs(m), axis=1)))
    squarings = max(0, math.ceil(math.log2(norm)) + 4) if norm > 0.0 else 0
    x = m / (2.0**squarings)
    result = np.eye(m.shape[0])
    term = np.eye(m.shape[0])
    for k in range(1, 20):
        term = term @ x / k
        result = result + term
    for _ in range(squarings):
        result = result @ result
    return result


def second_order_zoh(c1: float, c2: float, c3: float, dt: float) -> tuple[float, ...]:
    r"""ZOH discretisation of Eq. 8, :math:`c_1 u = \ddot y + c_2 \dot y + c_3 y`.

    Parameters
    ----------
    c1, c2, c3 : float
        Eq. 8 coefficients (e.g. deg/(s^2 kPa), 1/s, 1/s^2).
    dt : float
        Sample time [s].

    Returns
    -------
    tuple of float
        :math:`(a_1, a_2, b_1, b_2)` of Eq. 9 (units of ``c1 / c3``, e.g. deg/kPa, for b).
    """
    if dt <= 0.0:
        raise ValueError(f"dt must be > 0, got {dt!r}")
    aug = np.zeros((3, 3))
    aug[0, 1] = 1.0
    aug[1, 0] = -c3
    aug[1, 1] = -c2
    aug[1, 2] = c1
    e = _expm(aug * dt)
    ad = e[:2, :2]
    bd = e[:2, 2]
    a1 = -float(np.trace(ad))
    a2 = float(np.linalg.det(ad))
    b1 = float(bd[0])
    b2 = float((ad @ bd)[0] + a1 * b1)
    return a1, a2, b1, b2


def arx_to_continuous(
    a1: float, a2: float, b1: float, b2: float, dt: float
) -> tuple[float, float, float]:
    r"""Continuous Eq. 8 coefficients :math:`(c_1, c_2, c_3)` matching an ARX(2,2) model.

    Poles map as :math:`s = \ln(z)/T`; :math:`c_1` is set to keep the DC gain
    :math:`c_1/c_3 = (b_1 + b_2)/(1 + a_1 + a_2)`. The zero of the ARX model is not used (a
    ZOH of Eq. 8 has its sampling zero near -1 by construction).

    Parameters
    ----------
    a1, a2, b1, b2 : float
        Eq. 9 coefficients.
    dt : float
        Sample time [s].

    Returns
    -------
    tuple of float
        :math:`(c_1, c_2, c_3)`.
    """
    disc = cmath.sqrt(a1 * a1 - 4.0 * a2)
    z1 = (-a1 + disc) / 2.0
    z2 = (-a1 - disc) / 2.0
    if abs(z1) == 0.0 or abs(z2) == 0.0:
        raise ValueError("a pole at z = 0 has no continuous equivalent")
    s1 = cmath.log(z1) / dt
    s2 = cmath.log(z2) / dt
    c2 = -(s1 + s2).real
    c3 = (s1 * s2).real
    c1 = c3 * (b1 + b2) / (1.0 + a1 + a2)
    return c1, c2, c3


__all__ = ["ArxFit", "arx_to_continuous", "fit_arx", "prbs", "second_order_zoh"]
