r"""Analysis of an identification experiment (pure numpy, never imports rclpy).

Units: angle y in degrees, input u = ΔP in kPa (Table 1's), T = sample period [s].

Two model families are fitted on the first ``1 - validation_fraction`` of the excitation
and judged on the rest by *simulation* (the model driven by the measured input alone, from
rest; :func:`~pam_control.core.sysid.fit_percent`), never by one-step prediction, which
any lightly damped model passes:

1. **Black-box ARX(na, nb, nk)** (Eq. 9 with an input delay), instrumental variables, over a
   grid of orders and delays. The smallest model (na + nb) whose validation fit is within
   ``order_tolerance`` %-points of the best one is chosen. Reported: orders, delay,
   parameters ±2σ, zeros with intervals, DC gain, residual whiteness.
2. **The controller's structure**: Table 1's ARX(2, 2) *behind* the regulators,

   .. math:: y_k = G(q) L(q) u_k, \quad
             G = \frac{b_1 q^{-1} + b_2 q^{-2}}{1 + a_1 q^{-1} + a_2 q^{-2}}, \quad
             L = q^{-d}\,\frac{g(1 + q^{-1})}{1 - \lambda q^{-1}},

   :math:`\lambda = (2\tau - T)/(2\tau + T)`, :math:`g = T/(2\tau + T)` (Tustin lag, unit DC
   gain; :math:`L = q^{-d}` for :math:`\tau = 0`) — exactly the predictor of
   :mod:`pam_control.core.delay_comp`. For each dead time d (samples) and lag τ the input
   is filtered by L and G fitted by IV; (d, τ) maximise the validation fit (a grid in τ,
   refined by golden section). A sub-sample latency f T (sample → valve, ~0.3 ms through
   the graph) remains in G's zero: the fitted :math:`b_1/(b_1+b_2)` is matched by the
   delayed ZOH of the continuous Eq. 8 model
   (:func:`~pam_control.core.sysid.second_order_zoh_delayed`), the delay-free
   :math:`(b_1, b_2)` are reported and the dead time becomes :math:`(d + f)T`.

Intervals are ±2σ of the IV estimate with a Newey-West covariance (the equation error of a
lightly damped output with measurement noise is coloured); zeros, DC gain and the
delay-free b have Monte Carlo intervals over that covariance.

A bad experiment — samples missing, a stuck or saturated sensor, too little excitation
(output barely above the noise at rest), an unstable model or a validation fit below
``min_validation_fit`` — yields ``ok = False`` and the reasons; no parameter file must be
written from it.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from pam_control.core.delay_comp import estimate_dead_time_and_lag, lag_filter
from pam_control.core.sysid import (
    ArxFit,
    WhitenessTest,
    arx_to_continuous,
    fit_arx,
    fit_percent,
    second_order_zoh,
    second_order_zoh_delayed,
    simulate_arx,
    whiteness_test,
)

_GOLDEN = (math.sqrt(5.0) - 1.0) / 2.0


@dataclass(frozen=True)
class AnalysisConfig:
    """How the data are judged and fitted (model units deg, kPa; times in s).

    Attributes
    ----------
    dt : float
        Sample period T [s].
    validation_fraction : float
        Share of the excitation held out for validation (the end of the record).
    na_range, nb_range, nk_range : tuple of int
        Black-box ARX grid.
    order_tolerance : float
        %-points of validation fit a smaller ARX may lose against the best and still win.
    max_dead_time, max_lag : float
        Search range of the regulator dead time and lag [s].
    min_validation_fit : float
        Least validation (simulation) fit of the structured model [%].
    min_snr : float
        Least ratio of the output's standard deviation to the noise at rest.
    max_missing_fraction : float
        Most samples that may be missing from the excitation.
    stuck_samples : int
        A run of this many identical readings (stuck sensor) rejects the experiment.
    saturated_samples : int
        This many readings (and at least 0.5 %) at the record's maximum or minimum (a
        clipped sensor, an end stop) reject it.
    quantum : float
        Sensor resolution [deg] (floor of the noise estimate).
    hac_lags : int
        Lags of the Newey-West covariance.
    whiteness_lags : int
        Lags of the whiteness test.
    monte_carlo : int
        Draws for the Monte Carlo intervals.
    seed : int
        Seed of the Monte Carlo draws.
    """

    dt: float = 0.005
    validation_fraction: float = 0.3
    na_range: tuple[int, ...] = (1, 2, 3, 4)
    nb_range: tuple[int, ...] = (1, 2, 3, 4)
    nk_range: tuple[int, ...] = tuple(range(1, 15))
    order_tolerance: float = 0.5
    max_dead_time: float = 0.06
    max_lag: float = 0.2
    min_validation_fit: float = 50.0
    min_snr: float = 10.0
    max_missing_fraction: float = 0.05
    stuck_samples: int = 200
    saturated_samples: int = 20
    quantum: float = 270.0 / 4096
    hac_lags: int = 10
    whiteness_lags: int = 25
    monte_carlo: int = 2000
    seed: int = 0

    def __post_init__(self) -> None:
        if not (self.dt > 0.0 and 0.05 <= self.validation_fraction <= 0.7):
            raise ValueError("need dt > 0 and validation_fraction in [0.05, 0.7]")
        if self.max_dead_time < 0.0 or self.max_lag < 0.0:
            raise ValueError("max_dead_time and max_lag must be >= 0")
        if min(self.na_range, default=0) < 1 or min(self.nb_range, default=0) < 1 \
                or min(self.nk_range, default=-1) < 0:
            raise ValueError("ARX grid needs na >= 1, nb >= 1, nk >= 0")


@dataclass(frozen=True)
class Dataset:
    """Excitation data on the sample grid, relative to the operating point.

    Attributes
    ----------
    t : numpy.ndarray
        Time since the first excitation sample [s].
    y : numpy.ndarray
        Angle minus the resting angle ``y0`` [deg] (missing samples interpolated).
    u : numpy.ndarray
        ΔP minus the operating point ``u0`` [kPa] (held over missing samples).
    y0, u0 : float
        Operating point [deg], [kPa].
    noise_std : float
        Standard deviation of the angle at rest [deg] (at least ``quantum / sqrt(12)``).
    missing : int
        Samples missing from the excitation (interpolated).
    raw_y : numpy.ndarray
        Measured angles of the excitation as received [deg] (for the sensor checks).
    p : numpy.ndarray or None
        Measured regulator output :math:`(P_1 - P_2)/2` at the samples, minus its value at
        rest [kPa]; None if the valve module reports no pressures.
    """

    t: np.ndarray
    y: np.ndarray
    u: np.ndarray
    y0: float
    u0: float
    noise_std: float
    missing: int
    raw_y: np.ndarray
    p: np.ndarray | None = None

    @property
    def n(self) -> int:
        """Number of samples on the grid."""
        return int(self.y.size)


def make_dataset(t: Sequence[float], y: Sequence[float], u: Sequence[float], *, y0: float,
                 u0: float, rest: Sequence[float], dt: float, quantum: float = 0.0,
                 pressure_t: Sequence[float] | None = None,
                 pressure: Sequence[float] | None = None,
                 pressure_rest: float | None = None) -> Dataset:
    """Put excitation samples on the T grid (by stamp) and remove the operating point.

    A sample missing from the grid (a stall of the machine) gets the angle interpolated
    linearly and the input of the previous sample (the valve holds its last setpoint).

    Parameters
    ----------
    t, y, u : sequence of float
        Stamps [s], angles [deg] and commanded ΔP [kPa] of the excitation samples.
    y0, u0 : float
        Resting angle [deg] and operating point [kPa].
    rest : sequence of float
        Angles measured at rest [deg] (noise estimate).
    dt : float
        Sample period [s].
    quantum : float
        Sensor resolution [deg].
    pressure_t, pressure : sequence of float, optional
        Stamps [s] and measured :math:`(P_1 - P_2)/2` [kPa] of the valve module (sampled at
        the SYNC, like the angle); matched to the samples within T/2, gaps interpolated.
        Dropped (``p = None``) if fewer than 80 % of the samples have one.
    pressure_rest : float, optional
        Measured ΔP at rest [kPa] (default: the operating point ``u0``).
    """
    tv = np.asarray(t, dtype=float)
    yv = np.asarray(y, dtype=float)
    uv = np.asarray(u, dtype=float)
    if tv.size < 10 or not (tv.shape == yv.shape == uv.shape):
        raise ValueError(f"need >= 10 excitation samples of equal length, got {tv.size}")
    k = np.round((tv - tv[0]) / dt).astype(int)
    keep = np.concatenate([np.diff(k) > 0, [True]])  # drop repeated grid slots (keep last)
    k, yv_k, uv_k = k[keep], yv[keep], uv[keep]
    n = int(k[-1]) + 1
    grid = np.arange(n)
    y_grid = np.interp(grid, k, yv_k)
    idx = np.searchsorted(k, grid, side="right") - 1
    u_grid = uv_k[idx]
    rest_v = np.asarray(rest, dtype=float)
    noise = float(np.std(rest_v)) if rest_v.size > 1 else 0.0
    noise = max(noise, quantum / math.sqrt(12.0))
    p_grid = None
    if pressure_t is not None and pressure is not None and len(pressure_t) > 10:
        pt = np.asarray(pressure_t, dtype=float)
        pv = np.asarray(pressure, dtype=float)
        kp = np.round((pt - tv[0]) / dt)
        ok = (np.abs(pt - tv[0] - kp * dt) < 0.5 * dt) & (kp >= 0) & (kp < n) & np.isfinite(pv)
        kp, pv = kp[ok].astype(int), pv[ok]
        if kp.size:
            order = np.argsort(kp, kind="stable")
            kp, pv = kp[order], pv[order]
            uniq = np.concatenate([np.diff(kp) > 0, [True]])
            kp, pv = kp[uniq], pv[uniq]
        if kp.size >= 0.8 * n:
            rest_p = float(u0) if pressure_rest is None else float(pressure_rest)
            p_grid = np.interp(grid, kp, pv) - rest_p
    return Dataset(t=grid * dt, y=y_grid - y0, u=u_grid - u0, y0=float(y0), u0=float(u0),
                   noise_std=noise, missing=int(n - k.size), raw_y=yv, p=p_grid)


def _longest_run(values: np.ndarray, where: np.ndarray | None = None) -> int:
    """Longest run of identical consecutive values (only runs whose value satisfies where)."""
    best = run = 0
    for i in range(values.size):
        if i > 0 and values[i] == values[i - 1]:
            run += 1
        else:
            run = 1
        if (where is None or where[i]) and run > best:
            best = run
    return best


def check_data(ds: Dataset, cfg: AnalysisConfig) -> list[str]:
    """Return what is wrong with the data (empty list: usable).

    Checks: missing samples, a stuck sensor (a run of ``stuck_samples`` identical readings),
    a saturated or clipped sensor (``saturated_samples`` readings at the extreme value),
    excitation (output standard deviation over the noise at rest, and a varying input).
    """
    problems: list[str] = []
    n_total = ds.n
    if ds.missing > cfg.max_missing_fraction * n_total:
        problems.append(f"{ds.missing} of {n_total} samples missing "
                        f"(> {100 * cfg.max_missing_fraction:g} %): the sampling was not regular")
    raw = ds.raw_y
    run = _longest_run(raw)
    if run >= cfg.stuck_samples:
        problems.append(f"stuck sensor: {run} identical readings in a row "
                        f"({run * cfg.dt:.2f} s) while the joint was excited")
    half = max(0.5 * cfg.quantum, 1e-9)
    for label, value in (("maximum", raw.max()), ("minimum", raw.min())):
        at = int(np.sum(np.abs(raw - value) < half))
        if at >= max(cfg.saturated_samples, 0.005 * raw.size) and run < cfg.stuck_samples:
            problems.append(f"saturated sensor: {at} readings ({100 * at / raw.size:.1f} %) at "
                            f"the {label} {value:.2f} deg (a clipped ADC or an end stop)")
    if np.ptp(ds.u) <= 0.0:
        problems.append("the input did not vary: nothing to identify")
    snr = float(np.std(ds.y)) / ds.noise_std if ds.noise_std > 0.0 else math.inf
    if snr < cfg.min_snr:
        problems.append(f"too little excitation: output std {np.std(ds.y):.3g} deg is "
                        f"{snr:.1f}x the noise at rest ({ds.noise_std:.3g} deg), need "
                        f">= {cfg.min_snr:g}x (raise the amplitude or the envelope)")
    return problems


# ------------------------------------------------------------------------------- models
@dataclass(frozen=True)
class Interval:
    """A value with a 95 % (±2σ or Monte Carlo 2.5-97.5 %) interval."""

    value: float
    low: float
    high: float

    def contains(self, x: float) -> bool:
        """Whether ``x`` lies in [low, high]."""
        return self.low <= x <= self.high


@dataclass(frozen=True)
class ArxCandidate:
    """One black-box ARX(na, nb, nk) tried: its fit on the validation part [%]."""

    na: int
    nb: int
    nk: int
    fit: float


@dataclass(frozen=True)
class ModelSummary:
    """A fitted model with its intervals.

    Attributes
    ----------
    fit : ArxFit
        The estimate (Eq. 9 coefficients, covariance).
    validation_fit : float
        Simulation fit on the validation part [%].
    estimation_fit : float
        Simulation fit on the estimation part [%].
    params : dict
        ``"a1"``... ``"b2"`` -> :class:`Interval` (±2σ).
    zeros : tuple of complex
        Zeros of :math:`B(z)` [-].
    zero_modulus : tuple of Interval
        Monte Carlo interval of each zero's modulus.
    zero_outside_probability : float
        Share of the draws with a zero on or outside the unit circle.
    poles : tuple of complex
        Poles of the model [-].
    dc_gain : Interval
        Static gain [deg/kPa] (Monte Carlo interval).
    """

    fit: ArxFit
    validation_fit: float
    estimation_fit: float
    params: dict[str, Interval]
    zeros: tuple[complex, ...]
    zero_modulus: tuple[Interval, ...]
    zero_outside_probability: float
    poles: tuple[complex, ...]
    dc_gain: Interval

    @property
    def stable(self) -> bool:
        """All poles strictly inside the unit circle."""
        return all(abs(p) < 1.0 for p in self.poles)


@dataclass(frozen=True)
class StructuredModel:
    r"""Table 1's ARX(2, 2) behind the regulators' dead time and lag (module docstring).

    Attributes
    ----------
    summary : ModelSummary
        G as fitted on the lag-filtered input (includes the sub-sample latency).
    dead_time_samples : int
        d [samples].
    lag_tau : float
        τ [s].
    delay_fraction : float
        f: sub-sample latency left in G's zero [samples, 0..1).
    dead_time : float
        :math:`(d + f) T` [s].
    a, b : tuple of float
        Delay-free model for the controller: a as fitted, b the ZOH of the continuous
        Eq. 8 model (deg/kPa).
    b_intervals : tuple of Interval
        Monte Carlo intervals of the delay-free b.
    continuous : tuple of float
        :math:`(c_1, c_2, c_3)` of Eq. 8, or empty if the poles have no continuous twin.
    surface : dict
        ``(d, tau) -> validation fit [%]`` of every candidate evaluated.
    """

    summary: ModelSummary
    dead_time_samples: int
    lag_tau: float
    delay_fraction: float
    dead_time: float
    a: tuple[float, ...]
    b: tuple[float, ...]
    b_intervals: tuple[Interval, ...]
    continuous: tuple[float, ...]
    surface: dict[tuple[int, float], float] = field(repr=False)


@dataclass(frozen=True)
class RegulatorModel:
    r"""Regulator dead time and lag identified from its own pressure sensors.

    The measured output :math:`p_k` of a first-order regulator behind a dead time
    :math:`(d + f)T` (:math:`0 \le f < 1`, the sub-sample part being the graph's latency)
    and a ZOH setpoint is exactly

    .. math:: p_k = \lambda p_{k-1} + \beta_1 u_{k-1-d} + \beta_2 u_{k-2-d}, \quad
              \lambda = e^{-T/\tau}, \quad \beta_1 = \kappa(1 - e^{-(1-f)T/\tau}),
              \quad \beta_1 + \beta_2 = \kappa(1 - \lambda),

    fitted as ARX(1, 2, d + 1) by IV for each d; d maximises the validation fit, then
    :math:`\tau = -T/\ln\lambda`, :math:`\kappa = (\beta_1 + \beta_2)/(1 - \lambda)`
    (< 1 with setpoint backlash) and :math:`1 - f = -\tau\ln(1 - \beta_1/\kappa)/T`.
    Without a lag (:math:`\lambda \le 0`) :math:`\tau = 0` and
    :math:`f = \beta_2/(\beta_1 + \beta_2)`.

    Attributes
    ----------
    dead_time_samples : int
        d.
    delay_fraction : float
        f.
    dead_time : float
        :math:`(d + f)T` [s].
    lag_tau : float
        τ [s].
    gain : float
        κ [-].
    validation_fit : float
        Simulation fit of the pressure on the validation part [%].
    fits : dict
        ``d -> validation fit [%]``.
    """

    dead_time_samples: int
    delay_fraction: float
    dead_time: float
    lag_tau: float
    gain: float
    validation_fit: float
    fits: dict[int, float]


def fit_regulator(ds: Dataset, n_est: int, cfg: AnalysisConfig) -> RegulatorModel | None:
    """Fit :class:`RegulatorModel` to the measured pressure ``ds.p`` (None without it)."""
    if ds.p is None:
        return None
    dt = cfg.dt
    fits: dict[int, float] = {}
    best: tuple[float, int, float, float, float] | None = None  # fit, d, lam, b1, b2
    n = ds.n
    for d in range(int(round(cfg.max_dead_time / dt)) + 1):
        # lag-free regulator first: p_k = b1 u_{k-1-d} + b2 u_{k-2-d} (FIR, least squares)
        u1 = np.concatenate([np.zeros(d + 1), ds.u[:n - d - 1]])
        u2 = np.concatenate([[0.0], u1[:-1]])
        x = np.column_stack([u1, u2])
        coef = np.linalg.lstsq(x[:n_est], ds.p[:n_est], rcond=None)[0]
        cand = [(fit_percent(ds.p[n_est:], (x @ coef)[n_est:]), 0.0, coef[0], coef[1])]
        fit, val, _ = _fit_and_score(ds.p, ds.u, n_est, 1, 2, d + 1)
        if fit is not None and 0.0 < -fit.a[0] < 1.0 and val > cand[0][0] + 0.5:
            cand.append((val, -fit.a[0], fit.b[0], fit.b[1]))
        val, lam, b1, b2 = max(cand)
        fits[d] = val
        if best is None or val > best[0]:
            best = (val, d, lam, b1, b2)
    if best is None:
        return None
    val, d, lam, b1, b2 = best
    total = b1 + b2
    if lam > 1e-6 and total != 0.0:
        tau = -dt / math.log(lam)
        gain = total / (1.0 - lam)
        ratio = min(max(b1 / gain, 1e-12), 1.0 - lam)
        f = 1.0 + tau * math.log(1.0 - ratio) / dt
    else:
        tau = 0.0
        gain = total
        f = b2 / total if total != 0.0 else 0.0
    f = float(min(max(f, 0.0), 0.999))
    return RegulatorModel(d, f, (d + f) * dt, float(tau), float(gain), float(val), fits)


@dataclass(frozen=True)
class IdentificationResult:
    """Everything :func:`identify` found; ``ok`` says whether a parameter file may be written.

    Attributes
    ----------
    ok : bool
        No problem found.
    problems : tuple of str
        Why the experiment or the model is rejected.
    dataset : Dataset
        The data analysed.
    n_estimation : int
        Samples of the estimation part (the rest validates).
    arx : ModelSummary or None
        The chosen black-box ARX.
    arx_candidates : tuple of ArxCandidate
        Every black-box model tried.
    structured : StructuredModel or None
        The controller's model.
    regulator : RegulatorModel or None
        Dead time and lag from the regulator's pressure sensors (if reported); when present
        the structured model's d and τ are these, and its angle-only estimate is kept in
        ``cross_check``.
    whiteness_one_step, whiteness_simulation : WhitenessTest or None
        Residual tests of the chosen ARX on the validation part: one-step prediction errors
        (white if the ARX noise assumption holds) and simulation errors (white if the
        noise is measurement noise and the dynamics are right).
    cross_check : dict
        ``core.delay_comp.estimate_dead_time_and_lag`` on the same data (or its error).
    warnings : tuple of str
        Findings that do not reject the model (coloured residuals, a zero near the unit
        circle).
    """

    ok: bool
    problems: tuple[str, ...]
    dataset: Dataset
    n_estimation: int
    arx: ModelSummary | None = None
    arx_candidates: tuple[ArxCandidate, ...] = ()
    structured: StructuredModel | None = None
    regulator: RegulatorModel | None = None
    whiteness_one_step: WhitenessTest | None = None
    whiteness_simulation: WhitenessTest | None = None
    cross_check: dict[str, float | str] = field(default_factory=dict)
    warnings: tuple[str, ...] = ()


def _fit_and_score(y: np.ndarray, u: np.ndarray, n_est: int, na: int, nb: int, nk: int,
                   hac_lags: int = 0) -> tuple[ArxFit | None, float, float]:
    """IV fit on the estimation part; simulation fit [%] on validation and estimation."""
    try:
        with np.errstate(all="ignore"):
            fit = fit_arx(y[:n_est], u[:n_est], na, nb, nk, method="iv", hac_lags=hac_lags)
    except (ValueError, np.linalg.LinAlgError):
        return None, -math.inf, -math.inf
    with np.errstate(all="ignore"):
        sim = simulate_arx(fit.a, fit.b, u, nk)
    return fit, fit_percent(y[n_est:], sim[n_est:]), fit_percent(y[:n_est], sim[:n_est])


def _zeros(b: Sequence[float]) -> np.ndarray:
    bv = np.trim_zeros(np.asarray(b, dtype=float), "f")
    return np.roots(bv) if bv.size > 1 else np.zeros(0, dtype=complex)


def summarize(fit: ArxFit, validation_fit: float, estimation_fit: float, *,
              draws: int = 2000, seed: int = 0) -> ModelSummary:
    """Intervals of an ARX fit: ±2σ parameters, Monte Carlo zeros and DC gain."""
    theta = np.array([*fit.a, *fit.b])
    na = len(fit.a)
    names = [f"a{i + 1}" for i in range(na)] + [f"b{j + 1}" for j in range(len(fit.b))]
    sd = np.array([*fit.stderr_a, *fit.stderr_b])
    params = {n: Interval(float(v), float(v - 2 * s), float(v + 2 * s))
              for n, v, s in zip(names, theta, sd, strict=True)}
    zeros = _zeros(fit.b)
    cov = np.asarray(fit.covariance) if fit.covariance else np.diag(sd * sd)
    rng = np.random.default_rng(seed)
    samples = rng.multivariate_normal(theta, cov, size=draws, method="eigh")
    moduli = np.full((draws, zeros.size), np.nan)
    dc = np.empty(draws)
    for i, th in enumerate(samples):
        z = _zeros(th[na:])
        if z.size == zeros.size and z.size:
            # match each nominal zero to the nearest drawn zero
            for j, z0 in enumerate(zeros):
                moduli[i, j] = abs(z[np.argmin(np.abs(z - z0))])
        den = 1.0 + th[:na].sum()
        dc[i] = th[na:].sum() / den if den != 0.0 else np.nan
    zero_iv = tuple(
        Interval(float(abs(z0)), *map(float, np.nanpercentile(moduli[:, j], [2.5, 97.5])))
        for j, z0 in enumerate(zeros))
    outside = float(np.mean(np.nanmax(moduli, axis=1) >= 1.0)) if zeros.size else 0.0
    lo, hi = np.nanpercentile(dc, [2.5, 97.5])
    return ModelSummary(
        fit=fit, validation_fit=validation_fit, estimation_fit=estimation_fit, params=params,
        zeros=tuple(complex(z) for z in zeros), zero_modulus=zero_iv,
        zero_outside_probability=outside,
        poles=tuple(complex(p) for p in np.roots([1.0, *fit.a])),
        dc_gain=Interval(float(fit.dc_gain), float(lo), float(hi)))


def select_arx(ds: Dataset, n_est: int, cfg: AnalysisConfig
               ) -> tuple[tuple[ArxCandidate, ...], tuple[int, int, int] | None]:
    """Fit the black-box ARX grid; return every candidate and the chosen (na, nb, nk).

    The chosen one has the fewest parameters among the stable candidates whose validation
    fit is within ``order_tolerance`` of the best (ties: the better fit).
    """
    candidates = []
    for na in cfg.na_range:
        for nb in cfg.nb_range:
            for nk in cfg.nk_range:
                fit, val, _ = _fit_and_score(ds.y, ds.u, n_est, na, nb, nk)
                if fit is None or not np.all(np.abs(np.roots([1.0, *fit.a])) < 1.0):
                    val = -math.inf
                candidates.append(ArxCandidate(na, nb, nk, val))
    finite = [c for c in candidates if math.isfinite(c.fit)]
    if not finite:
        return tuple(candidates), None
    best = max(c.fit for c in finite)
    good = [c for c in finite if c.fit >= best - cfg.order_tolerance]
    chosen = min(good, key=lambda c: (c.na + c.nb, -c.fit))
    return tuple(candidates), (chosen.na, chosen.nb, chosen.nk)


def _tau_grid(max_lag: float, dt: float) -> list[float]:
    """0, then T/2 upwards in steps of sqrt(2) to ``max_lag`` [s] (λ >= 0 for τ >= T/2)."""
    grid = [0.0]
    tau = dt / 2.0
    while tau <= max_lag * (1.0 + 1e-9):
        grid.append(tau)
        tau *= math.sqrt(2.0)
    return grid


def fit_structured(ds: Dataset, n_est: int, cfg: AnalysisConfig,
                   regulator: RegulatorModel | None = None) -> StructuredModel | None:
    """Fit Table 1's ARX(2, 2) behind L(d, τ).

    (d, τ) are the ``regulator``'s if given (dead time :math:`(d + f)T` from it too), else
    chosen on the validation fit (the dead time's sub-sample part then comes from G's zero).
    """
    dt = cfg.dt
    surface: dict[tuple[int, float], float] = {}

    def score(d: int, tau: float) -> float:
        key = (d, round(tau, 7))
        if key not in surface:
            uf = lag_filter(ds.u, d, tau, dt)
            fit, val, _ = _fit_and_score(ds.y, uf, n_est, 2, 2, 1)
            ok = fit is not None and np.all(np.abs(np.roots([1.0, *fit.a])) < 1.0)
            surface[key] = val if ok else -math.inf
        return surface[key]

    grid = _tau_grid(cfg.max_lag, dt)
    best: tuple[float, int, float] | None = None
    if regulator is not None:
        d, tau = regulator.dead_time_samples, regulator.lag_tau
        best = (score(d, tau), d, tau)
    for d in range(int(round(cfg.max_dead_time / dt)) + 1 if regulator is None else 0):
        vals = [score(d, tau) for tau in grid]
        i = int(np.argmax(vals))
        tau_best, val_best = grid[i], vals[i]
        if i > 0 and math.isfinite(val_best):  # golden-section refinement between neighbours
            lo = grid[i - 1] if i > 1 else dt / 2.0
            hi = grid[i + 1] if i + 1 < len(grid) else grid[i]
            x1, x2 = hi - _GOLDEN * (hi - lo), lo + _GOLDEN * (hi - lo)
            f1, f2 = score(d, x1), score(d, x2)
            for _ in range(12):
                if f1 >= f2:
                    hi, x2, f2 = x2, x1, f1
                    x1 = hi - _GOLDEN * (hi - lo)
                    f1 = score(d, x1)
                else:
                    lo, x1, f1 = x1, x2, f2
                    x2 = lo + _GOLDEN * (hi - lo)
                    f2 = score(d, x2)
            for tau, val in ((x1, f1), (x2, f2)):
                if val > val_best:
                    tau_best, val_best = tau, val
        if math.isfinite(val_best) and (best is None or val_best > best[0]):
            best = (val_best, d, tau_best)
    if best is None:
        return None
    _, d, tau = best
    uf = lag_filter(ds.u, d, tau, dt)
    fit, val, est = _fit_and_score(ds.y, uf, n_est, 2, 2, 1, hac_lags=cfg.hac_lags)
    assert fit is not None
    summary = summarize(fit, val, est, draws=cfg.monte_carlo, seed=cfg.seed)
    frac, b_free, cont = _delay_free(fit.a, fit.b, dt)
    b_iv = _delay_free_intervals(fit, dt, cfg)
    if regulator is not None and regulator.lag_tau > 0.0:
        # a lagged regulator shows the sub-sample latency in its sampled pressure; an ideal
        # one (tau = 0) reads p_k = u_{k-1} for any latency < T, so G's zero tells it then
        frac = regulator.delay_fraction
    return StructuredModel(
        summary=summary, dead_time_samples=d, lag_tau=float(tau), delay_fraction=frac,
        dead_time=(d + frac) * dt, a=tuple(fit.a), b=b_free, b_intervals=b_iv,
        continuous=cont, surface=surface)


def _delay_free(a: Sequence[float], b: Sequence[float], dt: float
                ) -> tuple[float, tuple[float, ...], tuple[float, ...]]:
    """Sub-sample delay f from b1/(b1+b2), and the delay-free ZOH b of the Eq. 8 twin."""
    try:
        c = arx_to_continuous(a[0], a[1], b[0], b[1], dt)
    except (ValueError, ZeroDivisionError):
        return 0.0, tuple(b), ()
    if not all(math.isfinite(v) for v in c) or c[2] <= 0.0:
        return 0.0, tuple(b), ()
    total = b[0] + b[1]
    if total == 0.0:
        return 0.0, tuple(b), ()
    target = b[0] / total

    def ratio(f: float) -> float:
        _, _, p1, p2, p3 = second_order_zoh_delayed(*c, dt, f)
        return p1 / (p1 + p2 + p3)

    if target >= ratio(0.0):
        f = 0.0
    elif target <= ratio(0.99):
        f = 0.99
    else:
        lo, hi = 0.0, 0.99
        for _ in range(22):
            mid = 0.5 * (lo + hi)
            if ratio(mid) > target:
                lo = mid
            else:
                hi = mid
        f = 0.5 * (lo + hi)
    _, _, b1, b2 = second_order_zoh(*c, dt)
    return float(f), (float(b1), float(b2)), tuple(float(v) for v in c)


def _delay_free_intervals(fit: ArxFit, dt: float, cfg: AnalysisConfig) -> tuple[Interval, ...]:
    theta = np.array([*fit.a, *fit.b])
    cov = np.asarray(fit.covariance)
    rng = np.random.default_rng(cfg.seed + 1)
    draws = rng.multivariate_normal(theta, cov, size=min(cfg.monte_carlo, 150), method="eigh")
    _, nominal, _ = _delay_free(fit.a, fit.b, dt)
    out = []
    for th in draws:
        _, bb, cont = _delay_free(th[:2], th[2:], dt)
        if cont:
            out.append(bb)
    if not out:
        return tuple(Interval(v, math.nan, math.nan) for v in nominal)
    arr = np.asarray(out)
    return tuple(Interval(float(v), *map(float, np.percentile(arr[:, j], [2.5, 97.5])))
                 for j, v in enumerate(nominal))


def _black_box(ds: Dataset, n_est: int, cfg: AnalysisConfig, problems: list[str],
               warnings: list[str]) -> tuple[Any, ...]:
    """Select and summarise the black-box ARX; return ``(candidates, summary, w1, w2)``."""
    candidates, chosen = select_arx(ds, n_est, cfg)
    if chosen is None:
        problems.append("no stable black-box ARX model fits the data")
        return candidates, None, None, None
    na, nb, nk = chosen
    fit, val, est = _fit_and_score(ds.y, ds.u, n_est, na, nb, nk, hac_lags=cfg.hac_lags)
    assert fit is not None
    arx = summarize(fit, val, est, draws=cfg.monte_carlo, seed=cfg.seed)
    y_val = ds.y[n_est:]
    sim = simulate_arx(fit.a, fit.b, ds.u, nk)[n_est:]
    a_poly = np.array([1.0, *fit.a])
    b_poly = np.concatenate([np.zeros(nk), fit.b])
    one_step = (np.convolve(ds.y, a_poly)[:ds.n] - np.convolve(ds.u, b_poly)[:ds.n])
    w1 = whiteness_test(one_step[n_est:], cfg.whiteness_lags)
    w2 = whiteness_test(y_val - sim, cfg.whiteness_lags)
    if not (w1.white or w2.white):
        warnings.append(
            f"residuals are coloured (one-step Q = {w1.statistic:.0f}, simulation Q = "
            f"{w2.statistic:.0f}, threshold {w1.threshold:.0f}): unmodelled dynamics or "
            "nonlinearity (friction, backlash); the model is usable but approximate")
    return candidates, arx, w1, w2


def _check_structured(structured: StructuredModel | None, cfg: AnalysisConfig,
                      problems: list[str], warnings: list[str]) -> None:
    """Append why the controller's structured model is unusable (or doubtful)."""
    if structured is None:
        problems.append("validation failed: no stable model of the controller's structure "
                        "(ARX(2,2) behind dead time and lag) fits the data")
        return
    s = structured.summary
    if not s.stable:
        problems.append("the structured model is unstable")
    if s.validation_fit < cfg.min_validation_fit:
        problems.append(
            f"validation failed: the structured model reproduces only "
            f"{s.validation_fit:.1f} % of the held-out data by simulation (need >= "
            f"{cfg.min_validation_fit:g} %)")
    if structured.b[0] == 0.0 or not all(math.isfinite(v) for v in structured.b):
        problems.append("the structured model has no usable input gain b1")
    if s.zero_outside_probability > 0.05:
        warnings.append(
            f"the zero of G as seen through the graph (-b2/b1 = "
            f"{-s.fit.b[1] / s.fit.b[0]:+.3f}, with the sub-sample latency) is on or outside "
            f"the unit circle in {100 * s.zero_outside_probability:.0f} % of the Monte "
            "Carlo draws: a law must not invert it")


def _cross_checks(ds: Dataset, n_est: int, cfg: AnalysisConfig,
                  regulator: RegulatorModel | None,
                  angle_only: StructuredModel | None) -> dict[str, float | str]:
    """Dead time and lag by the other routes: angle only, and an ARX(3, 3) over the delay."""
    cross: dict[str, float | str] = {}
    if regulator is not None and angle_only is not None:
        cross["angle_only_dead_time"] = angle_only.dead_time
        cross["angle_only_lag_tau"] = angle_only.lag_tau
        cross["angle_only_validation_fit"] = angle_only.summary.validation_fit
    try:
        est = estimate_dead_time_and_lag(ds.y[:n_est], ds.u[:n_est], cfg.dt,
                                         tuple(range(1, 1 + int(cfg.max_dead_time / cfg.dt)
                                                     + 2)))
        cross.update({"arx33_dead_time": est.dead_time, "arx33_lag_tau": est.lag_tau})
    except (ValueError, np.linalg.LinAlgError) as exc:
        cross["arx33_error"] = str(exc)
    return cross


def identify(ds: Dataset, cfg: AnalysisConfig | None = None) -> IdentificationResult:
    """Check the data, fit both model families, validate; see the module docstring."""
    cfg = cfg or AnalysisConfig()
    n_est = int(round(ds.n * (1.0 - cfg.validation_fraction)))
    problems = check_data(ds, cfg)
    if problems:
        return IdentificationResult(False, tuple(problems), ds, n_est)
    warnings: list[str] = []
    candidates, arx, w1, w2 = _black_box(ds, n_est, cfg, problems, warnings)
    regulator = fit_regulator(ds, n_est, cfg)
    angle_only = fit_structured(ds, n_est, cfg)
    structured = angle_only if regulator is None else fit_structured(ds, n_est, cfg, regulator)
    _check_structured(structured, cfg, problems, warnings)
    cross = _cross_checks(ds, n_est, cfg, regulator, angle_only)
    return IdentificationResult(
        ok=not problems, problems=tuple(problems), dataset=ds, n_estimation=n_est, arx=arx,
        arx_candidates=candidates, structured=structured, regulator=regulator,
        whiteness_one_step=w1,
        whiteness_simulation=w2, cross_check=cross, warnings=tuple(warnings))


__all__ = [
    "AnalysisConfig",
    "ArxCandidate",
    "Dataset",
    "IdentificationResult",
    "Interval",
    "ModelSummary",
    "RegulatorModel",
    "StructuredModel",
    "check_data",
    "fit_regulator",
    "fit_structured",
    "identify",
    "lag_filter",
    "make_dataset",
    "select_arx",
    "summarize",
]
