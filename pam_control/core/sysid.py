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
    covariance: tuple[tuple[float, ...], ...] = ()
    """Covariance of :math:`(a_1..a_{n_a}, b_1..b_{n_b})` (empty if not computed)."""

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
    hac_lags: int = 0,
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
    hac_lags : int
        0: covariance for a white equation error. L > 0: Newey-West (Bartlett-weighted, L
        lags) covariance, honest when the equation error is coloured, as it is for
        measurement noise on a lightly damped output (:math:`A(q)e_k`).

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
    if hac_lags > 0:
        g = zeta * resid[:, None]
        middle = g.T @ g
        for lag in range(1, min(int(hac_lags), rows - 1) + 1):
            w = 1.0 - lag / (hac_lags + 1.0)
            cross = g[lag:].T @ g[:-lag]
            middle += w * (cross + cross.T)
        cov = zp_inv @ middle @ zp_inv.T * rows / (rows - n_par)
    else:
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
        covariance=tuple(tuple(float(v) for v in row) for row in cov),
    )


def _simulate_arx(a: np.ndarray, b: np.ndarray, u: np.ndarray, nk: int) -> np.ndarray:
    """Noise-free output of the ARX model driven by ``u`` from zero initial conditions."""
    return simulate_arx(a, b, u, nk)


def _impulse_response_all_pole(den: np.ndarray, n: int) -> np.ndarray:
    r"""First ``n`` samples of the impulse response of :math:`1/A(q)`, ``den = [1, a_1..a_m]``.

    Partial fractions, :math:`h_k = \sum_i r_i p_i^k`, :math:`r_i = p_i^{m-1} /
    \prod_{j \ne i}(p_i - p_j)`, evaluated for all k at once; a plain recursion when two
    poles nearly coincide (the residues would lose their precision). All ``inf`` for an
    unstable model (a pole outside the unit circle).
    """
    m = den.size - 1
    if m == 0:
        h = np.zeros(n)
        h[0] = 1.0 / den[0]
        return h
    poles = np.roots(den)
    if np.max(np.abs(poles)) > 1.0 + 1e-12:
        return np.full(n, np.inf)
    gaps = [abs(poles[i] - poles[j]) for i in range(m) for j in range(i + 1, m)]
    if not gaps or min(gaps) > 1e-4:
        k = np.arange(n)
        h = np.zeros(n, dtype=complex)
        with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
            for i, p in enumerate(poles):
                r = p ** (m - 1)
                for j, q in enumerate(poles):
                    if j != i:
                        r /= p - q
                h += r * np.exp(k * np.log(p)) if p != 0 else r * (k == 0)
        return h.real / den[0]
    h = np.zeros(n)
    with np.errstate(over="ignore", invalid="ignore"):
        for k in range(n):
            acc = 1.0 if k == 0 else 0.0
            for i in range(1, min(m, k) + 1):
                acc -= den[i] * h[k - i]
            h[k] = acc
    return h / den[0]


def lfilter(num: Sequence[float] | np.ndarray, den: Sequence[float] | np.ndarray,
            x: Sequence[float] | np.ndarray) -> np.ndarray:
    r"""Filter ``x`` by :math:`B(q)/A(q)` from rest: ``num``/``den`` in powers of :math:`q^{-1}`.

    .. math:: A(q) y_k = B(q) x_k, \qquad A = \sum_i \mathrm{den}_i q^{-i},\;
              B = \sum_j \mathrm{num}_j q^{-j}

    The output is the convolution of :math:`B x` with the impulse response of :math:`1/A`
    (FFT, O(N log N)), so thousands of candidate models can be simulated quickly without
    scipy. An unstable :math:`A` (a root outside the unit circle) gives NaN everywhere
    instead of raising: its simulation is meaningless for validation.

    Parameters
    ----------
    num, den : array-like
        Numerator and denominator coefficients, ``den[0] != 0``.
    x : array-like
        Input samples.

    Returns
    -------
    numpy.ndarray
        ``y`` with ``y.size == x.size``.
    """
    xv = np.asarray(x, dtype=float)
    bv = np.asarray(num, dtype=float)
    av = np.asarray(den, dtype=float)
    if av.ndim != 1 or av.size < 1 or av[0] == 0.0:
        raise ValueError(f"den must be a non-empty 1-D sequence with den[0] != 0, got {den!r}")
    n = xv.size
    if n == 0:
        return np.zeros(0)
    v = np.convolve(xv, bv)[:n] if bv.size else np.zeros(n)
    if av.size == 1:
        return v / av[0]
    h = _impulse_response_all_pole(av, n)
    if not np.all(np.isfinite(h)):
        return np.full(n, np.nan)
    size = 1 << int(math.ceil(math.log2(2 * n)))
    y = np.fft.irfft(np.fft.rfft(v, size) * np.fft.rfft(h, size), size)[:n]
    return y


def simulate_arx(
    a: Sequence[float] | np.ndarray, b: Sequence[float] | np.ndarray,
    u: Sequence[float] | np.ndarray, nk: int = 1,
) -> np.ndarray:
    r"""Noise-free (simulation) output of the ARX model of :func:`fit_arx` from rest.

    .. math:: y_k = -\sum_{i=1}^{n_a} a_i y_{k-i} + \sum_{j=1}^{n_b} b_j u_{k-j-n_k+1}

    Parameters
    ----------
    a, b : array-like
        Model coefficients (units of ``y`` per unit of ``u`` for ``b``).
    u : array-like
        Input samples (``u[k]`` applied after ``y[k]`` was measured).
    nk : int
        Input delay [samples], >= 0.

    Returns
    -------
    numpy.ndarray
        Simulated output, NaN everywhere if the model is unstable enough to overflow.
    """
    if nk < 0:
        raise ValueError(f"nk must be >= 0, got {nk!r}")
    bv = np.asarray(b, dtype=float)
    num = np.concatenate([np.zeros(nk), bv])  # b_j at lag j + nk - 1
    return lfilter(num, np.concatenate([[1.0], np.asarray(a, dtype=float)]), u)


def fit_percent(y: Sequence[float] | np.ndarray, y_hat: Sequence[float] | np.ndarray) -> float:
    r"""Normalised fit [%]: :math:`100\,(1 - \lVert y - \hat y\rVert / \lVert y - \bar y\rVert)`.

    100 is a perfect fit, 0 is no better than the mean, negative is worse; ``-inf`` for a
    non-finite prediction (a diverging simulation).
    """
    yv = np.asarray(y, dtype=float)
    yh = np.asarray(y_hat, dtype=float)
    if yv.shape != yh.shape or yv.size == 0:
        raise ValueError(
            f"y and y_hat must have equal, non-zero length, got {yv.shape}, {yh.shape}")
    if not np.all(np.isfinite(yh)):
        return -math.inf
    den = float(np.linalg.norm(yv - yv.mean()))
    with np.errstate(over="ignore", invalid="ignore"):
        num = float(np.linalg.norm(yv - yh))
    if den == 0.0 or not math.isfinite(num):
        return -math.inf
    return 100.0 * (1.0 - num / den)


@dataclass(frozen=True)
class WhitenessTest:
    r"""Result of :func:`whiteness_test` (Box-Pierce / Ljung-Box portmanteau test).

    Attributes
    ----------
    autocorrelation : tuple of float
        Normalised autocorrelation :math:`r_\tau`, lags 1..``max_lag``.
    statistic : float
        :math:`Q = N (N + 2) \sum_\tau r_\tau^2 / (N - \tau)` (Ljung-Box).
    threshold : float
        :math:`\chi^2_{m}` quantile at the test's confidence level.
    band : float
        Per-lag confidence band :math:`z / \sqrt{N}` of :math:`r_\tau`.
    outside_band : int
        Lags whose :math:`|r_\tau|` exceeds ``band``.
    white : bool
        ``statistic <= threshold``.
    """

    autocorrelation: tuple[float, ...]
    statistic: float
    threshold: float
    band: float
    outside_band: int
    white: bool


def _normal_quantile(p: float) -> float:
    """Return the standard normal quantile (Acklam's rational approximation, |error| < 1.2e-9)."""
    if not 0.0 < p < 1.0:
        raise ValueError(f"p must be in (0, 1), got {p!r}")
    a = (-3.969683028665376e01, 2.209460984245205e02, -2.759285104469687e02,
         1.383577518672690e02, -3.066479806614716e01, 2.506628277459239e00)
    b = (-5.447609879822406e01, 1.615858368580409e02, -1.556989798598866e02,
         6.680131188771972e01, -1.328068155288572e01)
    c = (-7.784894002430293e-03, -3.223964580411365e-01, -2.400758277161838e00,
         -2.549732539343734e00, 4.374664141464968e00, 2.938163982698783e00)
    d = (7.784695709041462e-03, 3.224671290700398e-01, 2.445134137142996e00,
         3.754408661907416e00)
    lo = 0.02425
    if p < lo or p > 1.0 - lo:
        q = math.sqrt(-2.0 * math.log(p if p < lo else 1.0 - p))
        x = (((((c[0] * q + c[1]) * q + c[2]) * q + c[3]) * q + c[4]) * q + c[5]) / (
            (((d[0] * q + d[1]) * q + d[2]) * q + d[3]) * q + 1.0)
        return x if p < lo else -x
    q = p - 0.5
    r = q * q
    return (((((a[0] * r + a[1]) * r + a[2]) * r + a[3]) * r + a[4]) * r + a[5]) * q / (
        ((((b[0] * r + b[1]) * r + b[2]) * r + b[3]) * r + b[4]) * r + 1.0)


def chi2_quantile(p: float, dof: int) -> float:
    r"""Quantile of :math:`\chi^2_{dof}` (Wilson-Hilferty, within ~1 % for dof >= 5)."""
    if dof < 1:
        raise ValueError(f"dof must be >= 1, got {dof!r}")
    z = _normal_quantile(p)
    h = 2.0 / (9.0 * dof)
    return dof * (1.0 - h + z * math.sqrt(h)) ** 3


def whiteness_test(
    residuals: Sequence[float] | np.ndarray, max_lag: int = 25, confidence: float = 0.99
) -> WhitenessTest:
    r"""Portmanteau test that ``residuals`` are white (no autocorrelation at lags 1..max_lag).

    .. math:: r_\tau = \frac{\sum_k \varepsilon_k \varepsilon_{k-\tau}}{\sum_k
              \varepsilon_k^2}, \qquad Q = N(N+2)\sum_{\tau=1}^{m}\frac{r_\tau^2}{N-\tau}
              \sim \chi^2_m

    Parameters
    ----------
    residuals : array-like
        Prediction errors (mean removed here).
    max_lag : int
        Number of lags m tested, >= 1 and < N/2.
    confidence : float
        Confidence level of the test in (0, 1).

    Returns
    -------
    WhitenessTest
        The autocorrelation, statistic, threshold and verdict.
    """
    e = np.asarray(residuals, dtype=float)
    n = e.size
    if max_lag < 1 or n < 2 * max_lag + 2:
        raise ValueError(f"need max_lag >= 1 and at least {2 * max_lag + 2} residuals, got "
                         f"max_lag={max_lag}, {n} residuals")
    if not np.all(np.isfinite(e)):
        raise ValueError("residuals must be finite")
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"confidence must be in (0, 1), got {confidence!r}")
    e = e - e.mean()
    energy = float(e @ e)
    if energy == 0.0:
        r = np.zeros(max_lag)
    else:
        r = np.array([float(e[lag:] @ e[:-lag]) / energy for lag in range(1, max_lag + 1)])
    lags = np.arange(1, max_lag + 1)
    q = float(n * (n + 2) * np.sum(r * r / (n - lags)))
    threshold = chi2_quantile(confidence, max_lag)
    band = _normal_quantile(0.5 + 0.5 * confidence) / math.sqrt(n)
    return WhitenessTest(tuple(float(v) for v in r), q, threshold, band,
                         int(np.sum(np.abs(r) > band)), q <= threshold)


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


def second_order_zoh_delayed(
    c1: float, c2: float, c3: float, dt: float, delay_fraction: float
) -> tuple[float, float, float, float, float]:
    r"""ZOH discretisation of Eq. 8 with the input applied a fraction of a sample late.

    The command :math:`u_k` acts on :math:`[t_k + fT, t_{k+1} + fT)`, :math:`0 \le f < 1`
    (a sub-sample latency from the sample to the valve). With
    :math:`\Phi = e^{AT}`, :math:`\Gamma_0 = \int_0^{(1-f)T} e^{As}ds\,B`,
    :math:`\Gamma_1 = e^{A(1-f)T}\int_0^{fT} e^{As}ds\,B` and :math:`y = Cx`,

    .. math:: y_k = -a_1 y_{k-1} - a_2 y_{k-2} + b_1 u_{k-1} + b_2 u_{k-2} + b_3 u_{k-3},

    :math:`b_1 = C\Gamma_0`, :math:`b_2 = C\Phi\Gamma_0 + a_1 C\Gamma_0 + C\Gamma_1`,
    :math:`b_3 = C\Phi\Gamma_1 + a_1 C\Gamma_1`; :math:`f = 0` is :func:`second_order_zoh`.

    Parameters
    ----------
    c1, c2, c3 : float
        Eq. 8 coefficients.
    dt : float
        Sample time [s].
    delay_fraction : float
        :math:`f` in [0, 1).

    Returns
    -------
    tuple of float
        :math:`(a_1, a_2, b_1, b_2, b_3)`.
    """
    if dt <= 0.0:
        raise ValueError(f"dt must be > 0, got {dt!r}")
    f = float(delay_fraction)
    if not 0.0 <= f < 1.0:
        raise ValueError(f"delay_fraction must be in [0, 1), got {delay_fraction!r}")
    aug = np.zeros((3, 3))
    aug[0, 1] = 1.0
    aug[1, 0] = -c3
    aug[1, 1] = -c2
    aug[1, 2] = c1
    phi = _expm(aug * dt)[:2, :2]
    e0 = _expm(aug * (1.0 - f) * dt)
    gamma0 = e0[:2, 2]
    gamma1 = e0[:2, :2] @ _expm(aug * f * dt)[:2, 2]
    a1 = -float(np.trace(phi))
    a2 = float(np.linalg.det(phi))
    b1 = float(gamma0[0])
    b2 = float((phi @ gamma0)[0] + a1 * gamma0[0] + gamma1[0])
    b3 = float((phi @ gamma1)[0] + a1 * gamma1[0])
    return a1, a2, b1, b2, b3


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


__all__ = [
    "ArxFit",
    "WhitenessTest",
    "arx_to_continuous",
    "chi2_quantile",
    "fit_arx",
    "fit_percent",
    "lfilter",
    "prbs",
    "second_order_zoh",
    "second_order_zoh_delayed",
    "simulate_arx",
    "whiteness_test",
]
