"""Tracking and loop metrics, with one definition of each, used everywhere in the package.

Definitions
-----------
Settled
    A run is evaluated after the settling time
    ``T_settle = max(T_SETTLE_MIN, N_SETTLE_PERIODS / f) = max(5 s, 2/f)``
    where ``f`` [Hz] is the reference's basis frequency (two periods of a sine, one full period
    of the paper's mixed sine whose period is ``2/f``); ``T_settle = 5 s`` for non-periodic
    references. Samples with ``t − t_0 ≥ T_settle`` are *settled* (:func:`settled_mask`).
    For the paper's matrix: 0.1 Hz -> 20 s, 0.5/0.8/1.0 Hz -> 5 s (of 45 s runs).
RMSE
    ``sqrt(mean(e_k²))`` over the settled samples [deg] (:func:`rmse`).
Maximum steady-state error
    ``max |e_k|`` over the settled samples [deg] (:func:`max_abs`).
Chattering index
    The mean absolute slew rate of the command ΔP,
    ``C = mean_k |u_k − u_{k−1}| / dt`` [kPa/s] over the settled samples (:func:`chattering`).
    A smooth command ``U sin 2πft`` gives ``C = 4 U f`` (e.g. 200 kPa/s for 50 kPa at 1 Hz),
    independent of ``dt``; a command toggling by ``±a`` every sample gives ``2a/dt``.
Latency statistics
    p50, p99 (linear interpolation, NumPy's default), max and count of a sample of latencies,
    in the unit given (:func:`latency_stats`).
Load-step recovery (Fig. 9)
    The error is first smoothed by a trailing moving average over
    ``T_f = RECOVERY_FILTER_S = 0.25 s``, ``ē_k`` (the sensor noise would otherwise dominate
    the envelope). With the window ``W = 2/f`` (one period of the mixed sine, as in
    ``T_settle``) and the load attached at ``t_s``: the pre-step envelope ``E_pre = max |ē|``
    over ``[t_s − W, t_s)``; the band ``B = 1.25·E_pre + 0.1°``; the recovery time is the time
    from ``t_s`` to the end of the last sample with ``|ē| > B`` (0 if none). The run has
    *recovered* only if at least ``W`` of data follow that sample; otherwise the recovery time
    is undefined (not recovered). Residual error: RMSE, mean and ``max |e|`` of the raw error
    over the last ``W`` of the run, next to the pre-step RMSE over ``[t_s − W, t_s)``
    (:func:`load_step_recovery`).
Missed samples
    For sample stamps of a loop with period ``T``, each gap ``Δ > 1.5 T`` counts
    ``round(Δ/T) − 1`` missed samples (:func:`missed_samples`).
"""

from __future__ import annotations

import array
import math
from collections.abc import Iterable
from typing import Any

import numpy as np

__all__ = [
    "LatencyRing",
    "N_SETTLE_PERIODS",
    "T_SETTLE_MIN",
    "chattering",
    "RECOVERY_ABS_MARGIN_DEG",
    "RECOVERY_FILTER_S",
    "RECOVERY_REL_MARGIN",
    "latency_stats",
    "load_step_recovery",
    "max_abs",
    "missed_samples",
    "moving_average",
    "rmse",
    "saturation_fraction",
    "settle_time",
    "settled_mask",
    "tracking_summary",
]

T_SETTLE_MIN = 5.0
"""Minimum settling time [s] ignored at the start of every evaluation."""
N_SETTLE_PERIODS = 2.0
"""Number of basis periods ``1/f`` ignored at the start of a periodic reference."""


RECOVERY_REL_MARGIN = 1.25
"""Recovery band factor on the pre-step error envelope."""
RECOVERY_ABS_MARGIN_DEG = 0.1
"""Recovery band margin [deg] added to the scaled pre-step envelope (noise floor)."""
RECOVERY_FILTER_S = 0.25
"""Length [s] of the trailing moving average applied to the error before the envelope."""


def settle_time(frequency: float | None = None) -> float:
    """Settling time ``T_settle = max(5 s, 2/f)`` [s]; 5 s without a frequency.

    Parameters
    ----------
    frequency : float or None
        Basis frequency of the reference [Hz] (``None`` or ≤ 0 for non-periodic references).

    Returns
    -------
    float
        ``T_settle`` [s].
    """
    if frequency is None or not frequency > 0.0 or not math.isfinite(frequency):
        return T_SETTLE_MIN
    return max(T_SETTLE_MIN, N_SETTLE_PERIODS / frequency)


def settled_mask(
    t: Any,
    t_settle: float | None = None,
    *,
    frequency: float | None = None,
    t0: float | None = None,
    t_end: float | None = None,
) -> np.ndarray:
    """Boolean mask of the settled samples, ``t0 + T_settle ≤ t`` (and ``t < t_end``).

    Parameters
    ----------
    t : array_like
        Sample times [s].
    t_settle : float or None
        Settling time [s]; default :func:`settle_time` of ``frequency``.
    frequency : float or None
        Basis frequency [Hz] used when ``t_settle`` is not given.
    t0 : float or None
        Start of the run [s]; default ``t[0]``.
    t_end : float or None
        Exclusive end of the window [s] (e.g. a load step); default: no end.

    Returns
    -------
    numpy.ndarray
        Boolean mask, same shape as ``t``.
    """
    t = np.asarray(t, dtype=float)
    if t_settle is None:
        t_settle = settle_time(frequency)
    if t.size == 0:
        return np.zeros(0, dtype=bool)
    start = float(t.flat[0]) if t0 is None else t0
    # A small tolerance absorbs the floating-point error of t_k = k·dt.
    mask = t >= start + t_settle - 1e-9
    if t_end is not None:
        mask &= t < t_end - 1e-9
    return mask


def _select(x: Any, mask: Any | None) -> np.ndarray:
    arr = np.asarray(x, dtype=float).reshape(-1)
    if mask is not None:
        arr = arr[np.asarray(mask, dtype=bool).reshape(-1)]
    return arr


def rmse(err: Any, mask: Any | None = None) -> float:
    """Root mean square ``sqrt(mean(e²))`` of the (masked) error.

    Parameters
    ----------
    err : array_like
        Tracking error ``e_k = y*_k − y_k`` [deg].
    mask : array_like of bool, optional
        Samples to use (e.g. :func:`settled_mask`).

    Returns
    -------
    float
        RMSE [deg]; NaN for an empty selection.
    """
    e = _select(err, mask)
    if e.size == 0:
        return math.nan
    return float(np.sqrt(np.mean(e * e)))


def max_abs(err: Any, mask: Any | None = None) -> float:
    """Maximum absolute value ``max |e_k|`` of the (masked) error.

    Parameters
    ----------
    err : array_like
        Tracking error [deg].
    mask : array_like of bool, optional
        Samples to use.

    Returns
    -------
    float
        ``max |e|`` [deg]; NaN for an empty selection.
    """
    e = _select(err, mask)
    if e.size == 0:
        return math.nan
    return float(np.max(np.abs(e)))


def chattering(u: Any, dt: float, mask: Any | None = None) -> float:
    """Chattering index: mean absolute slew rate ``mean |u_k − u_{k−1}| / dt`` of ΔP.

    Only differences between two consecutive selected samples count (a mask that starts
    after settling does not count the jump into the window).

    Parameters
    ----------
    u : array_like
        Command ΔP_k [kPa], one per sample.
    dt : float
        Sample time [s], > 0.
    mask : array_like of bool, optional
        Samples to use.

    Returns
    -------
    float
        ``C`` [kPa/s]; NaN with fewer than two selected samples.

    Raises
    ------
    ValueError
        ``dt`` not a positive finite number.
    """
    if not (dt > 0.0 and math.isfinite(dt)):
        raise ValueError(f"dt: must be a positive finite sample time (got {dt!r})")
    uu = np.asarray(u, dtype=float).reshape(-1)
    du = np.abs(np.diff(uu))
    if mask is not None:
        m = np.asarray(mask, dtype=bool).reshape(-1)
        du = du[m[1:] & m[:-1]]
    if du.size == 0:
        return math.nan
    return float(np.mean(du) / dt)


def saturation_fraction(u: Any, u_min: float, u_max: float, mask: Any | None = None) -> float:
    """Fraction of samples with the command at (or beyond) a limit.

    Parameters
    ----------
    u : array_like
        Command ΔP_k [kPa].
    u_min, u_max : float
        Command limits [kPa].
    mask : array_like of bool, optional
        Samples to use.

    Returns
    -------
    float
        Share in [0, 1]; NaN for an empty selection.
    """
    uu = _select(u, mask)
    if uu.size == 0:
        return math.nan
    tol = 1e-9 * max(1.0, abs(u_min), abs(u_max))
    return float(np.mean((uu <= u_min + tol) | (uu >= u_max - tol)))


def latency_stats(samples: Iterable[float]) -> dict[str, float]:
    """Median, 99th percentile, maximum and count of latency samples.

    Parameters
    ----------
    samples : iterable of float
        Latencies (any unit; non-finite values are dropped).

    Returns
    -------
    dict
        ``{"p50", "p99", "max", "mean", "n"}`` in the unit of the samples (``n`` is the
        number of finite samples; the statistics are NaN when ``n == 0``).
    """
    arr = np.asarray(list(samples), dtype=float).reshape(-1)
    arr = arr[np.isfinite(arr)]
    if arr.size == 0:
        return {"p50": math.nan, "p99": math.nan, "max": math.nan, "mean": math.nan, "n": 0}
    return {
        "p50": float(np.percentile(arr, 50.0)),
        "p99": float(np.percentile(arr, 99.0)),
        "max": float(np.max(arr)),
        "mean": float(np.mean(arr)),
        "n": int(arr.size),
    }


class LatencyRing:
    """The newest ``size`` integer samples (latencies, costs [ns]) with their statistics.

    ``add`` is O(1) without allocation (it runs on the 5 ms hot path); :meth:`stats` is
    :func:`latency_stats` of what is kept.
    """

    def __init__(self, size: int) -> None:
        if size < 1:
            raise ValueError(f"size must be >= 1, got {size}")
        self._buf = array.array("q", bytes(8 * size))
        self.size = size
        self.n = 0

    def add(self, value: int) -> None:
        """Keep ``value`` (overwriting the oldest once full)."""
        self._buf[self.n % self.size] = value
        self.n += 1

    def values(self) -> np.ndarray:
        """Return the kept samples, oldest first (a copy)."""
        buf = np.frombuffer(self._buf, dtype=np.int64)
        if self.n <= self.size:
            return buf[: self.n].copy()
        i = self.n % self.size
        return np.concatenate((buf[i:], buf[:i]))

    def stats(self, scale: float = 1.0) -> dict[str, float]:
        """:func:`latency_stats` of the kept samples times ``scale`` (e.g. 1e-6 for ns -> ms)."""
        return latency_stats(self.values() * scale)


def missed_samples(stamps: Iterable[float], period: float) -> int:
    """Count the samples missing from a sequence of sample stamps.

    A gap ``Δ`` between consecutive stamps larger than ``1.5 T`` counts ``round(Δ/T) − 1``.

    Parameters
    ----------
    stamps : iterable of float
        Sample times [s], in order.
    period : float
        Nominal period ``T`` [s], > 0.

    Returns
    -------
    int
        Number of missed samples.

    Raises
    ------
    ValueError
        ``period`` not a positive finite number.
    """
    if not (period > 0.0 and math.isfinite(period)):
        raise ValueError(f"period: must be a positive finite time (got {period!r})")
    arr = np.asarray(list(stamps), dtype=float).reshape(-1)
    if arr.size < 2:
        return 0
    gaps = np.diff(arr)
    big = gaps[gaps > 1.5 * period]
    return int(np.sum(np.rint(big / period) - 1.0))


def tracking_summary(
    t: Any,
    err: Any,
    u: Any,
    dt: float,
    *,
    frequency: float | None = None,
    t_settle: float | None = None,
    t_end: float | None = None,
) -> dict[str, float]:
    """RMSE, maximum error and chattering over the settled window, with the window used.

    Parameters
    ----------
    t : array_like
        Sample times [s].
    err : array_like
        Tracking error [deg].
    u : array_like
        Command ΔP [kPa].
    dt : float
        Sample time [s].
    frequency : float or None
        Reference basis frequency [Hz] for :func:`settle_time`.
    t_settle : float or None
        Explicit settling time [s] (overrides ``frequency``).
    t_end : float or None
        Exclusive end of the evaluation window [s].

    Returns
    -------
    dict
        ``{"t_settle", "rmse", "max_abs", "chattering", "n"}`` ([s], [deg], [deg], [kPa/s],
        samples).
    """
    ts = settle_time(frequency) if t_settle is None else t_settle
    mask = settled_mask(t, ts, t_end=t_end)
    return {
        "t_settle": float(ts),
        "rmse": rmse(err, mask),
        "max_abs": max_abs(err, mask),
        "chattering": chattering(u, dt, mask),
        "n": int(np.count_nonzero(mask)),
    }


def moving_average(x: Any, n: int) -> np.ndarray:
    """Trailing moving average over ``n`` samples (shorter at the start).

    Parameters
    ----------
    x : array_like
        Signal.
    n : int
        Window length [samples], >= 1.

    Returns
    -------
    numpy.ndarray
        ``x̄_k = mean(x_{max(0, k−n+1)} ... x_k)``.
    """
    arr = np.asarray(x, dtype=float).reshape(-1)
    n = max(1, int(n))
    c = np.cumsum(np.concatenate(([0.0], arr)))
    k = np.arange(1, arr.size + 1)
    lo = np.maximum(0, k - n)
    return (c[k] - c[lo]) / (k - lo)


def load_step_recovery(
    t: Any,
    err: Any,
    t_step: float,
    *,
    frequency: float | None = None,
    window: float | None = None,
    filter_s: float = RECOVERY_FILTER_S,
) -> dict[str, Any]:
    """Recovery from a sudden load (Fig. 9), as defined in the module docstring.

    Parameters
    ----------
    t : array_like
        Sample times [s], equally spaced.
    err : array_like
        Tracking error [deg].
    t_step : float
        When the load was attached [s].
    frequency : float or None
        Reference basis frequency [Hz]; ``W = N_SETTLE_PERIODS / f`` (default 2/f).
    window : float or None
        Explicit ``W`` [s] (overrides ``frequency``; default 5 s without either).
    filter_s : float
        Length of the moving average applied before the envelope [s].

    Returns
    -------
    dict
        ``window`` [s], ``pre_envelope``, ``band`` (of the smoothed error), ``pre_rmse``,
        ``peak_error`` (max |e| in ``[t_s, t_s + W)``), ``residual_rmse``, ``residual_mean``,
        ``residual_max`` [deg], ``recovered`` (bool) and ``recovery_time`` [s] (``None``
        when not recovered).
    """
    tt = np.asarray(t, dtype=float).reshape(-1)
    raw = np.asarray(err, dtype=float).reshape(-1)
    if window is None:
        window = T_SETTLE_MIN if not frequency or frequency <= 0 else N_SETTLE_PERIODS / frequency
    dt = float(tt[1] - tt[0]) if tt.size > 1 else 0.0
    smooth = np.abs(moving_average(raw, int(round(filter_s / dt)) if dt > 0 else 1))
    eps = 1e-9
    pre = (tt >= t_step - window - eps) & (tt < t_step - eps)
    post = tt >= t_step - eps
    e_pre = max_abs(smooth, pre)
    band = RECOVERY_REL_MARGIN * e_pre + RECOVERY_ABS_MARGIN_DEG
    t_end = float(tt[-1]) + dt if tt.size else t_step
    over = np.flatnonzero(post & (smooth > band))
    if not np.isfinite(e_pre):
        recovered, rec_time = False, 0.0
    elif over.size == 0:
        recovered, rec_time = True, 0.0
    else:
        t_last = float(tt[over[-1]]) + dt
        recovered = t_end - t_last >= window - eps
        rec_time = t_last - t_step
    last = tt >= t_end - window - eps
    tail = raw[last]
    return {
        "window": float(window),
        "pre_envelope": e_pre,
        "band": band,
        "pre_rmse": rmse(raw, pre),
        "peak_error": max_abs(raw, post & (tt < t_step + window - eps)),
        "residual_rmse": rmse(raw, last),
        "residual_mean": float(np.mean(tail)) if tail.size else math.nan,
        "residual_max": max_abs(raw, last),
        "recovered": bool(recovered),
        "recovery_time": float(rec_time) if recovered else None,
    }
