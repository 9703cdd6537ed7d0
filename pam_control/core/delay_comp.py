r"""Tuned variant (not the paper's): delay-compensated SMC/AFSMC with a Smith predictor.

The paper's law (Eq. 16, :mod:`pam_control.core.controllers`) inverts the Table 1 model
one sample ahead. On a rig whose pressure regulators add a dead time :math:`T_d` and a
first-order lag :math:`\tau_v` (preset ``realistic``: 30 ms and 30 ms, i.e. 12 samples of
phase at 5 ms) that inversion acts on stale measurements and the loop diverges. This module
wraps the *unchanged* :class:`~pam_control.core.controllers.SlidingModeController` in a
Smith predictor, so that the law sees the output the Table 1 plant would have now if the
regulators were ideal. See ``msg_docs/control_law.md``, section "Tuned variant:
delay-compensated SMC/AFSMC", for the derivation.

Plant seen by the controller (angles in deg, commands in kPa, T = sample time [s]):

.. math::
    y_k = G(q)\,L(q)\,u_k + p_k, \qquad
    G(q) = \frac{b_1 q^{-1} + b_2 q^{-2}}{1 + a_1 q^{-1} + a_2 q^{-2}} \ \text{(Table 1)},
    \qquad
    L(q) = q^{-d}\,\frac{g\,(1 + q^{-1})}{1 - \lambda q^{-1}},

with :math:`d = \mathrm{round}(T_d/T)` samples of dead time and the Tustin discretisation
of :math:`1/(\tau_v s + 1)`: :math:`\lambda = (2\tau_v - T)/(2\tau_v + T)`,
:math:`g = T/(2\tau_v + T)` (unit DC gain). At tick k the predictor runs the delay-free
model and the same model behind :math:`L`,

.. math::
    y^0_k &= -a_1 y^0_{k-1} - a_2 y^0_{k-2} + b_1 u_{k-1} + b_2 u_{k-2}  && [\text{deg}]\
    w_k &= \lambda w_{k-1} + g\,(y^0_{k-d} + y^0_{k-d-1})               && [\text{deg}]\
    \bar y_k &= y_k + y^0_k - w_k                                        && [\text{deg}]

(:math:`w = L[y^0]`; since :math:`G` and :math:`L` are linear they commute, so on the exact
plant :math:`\bar y_k = y^0_k + p_k`, the delay-free Table 1 output). The paper's law is
then applied to :math:`\bar y` and a reference advanced over the compensated horizon
:math:`h = d + \tau_v/T` samples (the low-frequency delay of :math:`L`), extrapolated
linearly from the two references the interface gives,

.. math::
    \hat y^*_{k+h} = y^*_{k+1} + (h - 1)(y^*_{k+1} - y^*_k), \qquad
    \hat y^*_{k+h+1} = \hat y^*_{k+h} + (y^*_{k+1} - y^*_k),

so :math:`u_k = \mathrm{SMC}(\bar y_k, \hat y^*_{k+h}, \hat y^*_{k+h+1})`, i.e. on the exact
plant :math:`\bar s_{k+1} = \bar s_k/(1+K_{sw})` for the predicted sliding variable
:math:`\bar s_k = \bar e_k + \alpha \bar e_{k-1}`, :math:`\bar e_k = \hat y^*_{k+h} - \bar y_k`.

Reaching gain: :math:`K_{sw}` is set from the identified lag, not tuned on runs: the
predicted loop is given the regulator's time constant, :math:`1/(1+K_{sw}) = e^{-T/\tau_v}`,
i.e. :math:`K_{sw} = e^{T/\tau_v} - 1` (0.181 for 30 ms at 5 ms), since a faster reaching
law only asks for pressure the regulator cannot deliver and amplifies model error.

The inner AFSMC uses ``update_weights="previous"`` (the adaptation form whose Lyapunov
function provably never increases, ``msg_docs/control_law.md`` section 9): with Eq. 21 as
printed the adaptation drifts on ``realistic``.

With :math:`T_d = 0`, :math:`\tau_v = 0` and no reference preview the wrapper is exactly the
plain law (:math:`\bar y = y`). Everything is causal: :math:`u_k` uses :math:`y_k`,
:math:`y^*_k`, :math:`y^*_{k+1}` and past commands only. Pure Python, never imports rclpy.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from pam_control.core.arx import TABLE1_A, TABLE1_B, as_finite, as_finite_vector
from pam_control.core.controllers import (
    DEFAULT_ALPHA,
    DEFAULT_DT,
    DEFAULT_PHI,
    DEFAULT_U_MAX,
    DEFAULT_U_MIN,
    SlidingModeController,
    _check_inputs,
)
from pam_control.core.sysid import lfilter

__all__ = [
    "DEFAULT_DEAD_TIME",
    "DEFAULT_LAG_TAU",
    "DelayCompensatedSMC",
    "DelayLagEstimate",
    "estimate_dead_time_and_lag",
    "lag_filter",
    "make_afsmc_dc",
    "make_smc_dc",
    "reaching_gain_for_lag",
    "tustin_lag",
]

DEFAULT_DEAD_TIME: float = 0.030
"""Regulator dead time :math:`T_d` [s] of the ``realistic`` preset (identified: 6 samples)."""
DEFAULT_LAG_TAU: float = 0.030
r"""Regulator first-order lag :math:`\tau_v` [s] of the ``realistic`` preset."""


def tustin_lag(lag_tau: float, dt: float) -> tuple[float, float]:
    r"""Return :math:`(\lambda, g)` of the Tustin lag :math:`g(1 + q^{-1})/(1 - \lambda q^{-1})`.

    :math:`\lambda = (2\tau_v - T)/(2\tau_v + T)`, :math:`g = T/(2\tau_v + T)` (unit DC gain)
    for ``lag_tau`` :math:`\tau_v` [s] > 0 and ``dt`` T [s]; ``(0, 0)`` for no lag.
    """
    if lag_tau <= 0.0:
        return 0.0, 0.0
    return (2.0 * lag_tau - dt) / (2.0 * lag_tau + dt), dt / (2.0 * lag_tau + dt)


def lag_filter(u: np.ndarray, dead_time_samples: int, lag_tau: float, dt: float) -> np.ndarray:
    r"""Apply the regulator model :math:`L(q) = q^{-d} g (1 + q^{-1})/(1 - \lambda q^{-1})`.

    From rest, over a whole record (the predictor of :class:`DelayCompensatedSMC` runs the
    same filter one sample at a time); :func:`tustin_lag` gives :math:`\lambda, g`; with
    ``lag_tau`` 0 it is the pure delay :math:`q^{-d}`.
    """
    d = int(dead_time_samples)
    if lag_tau > 0.0:
        lam, g = tustin_lag(lag_tau, dt)
        num = np.concatenate([np.zeros(d), [g, g]])
        return lfilter(num, [1.0, -lam], u)
    out = np.zeros_like(u)
    out[d:] = u[:u.size - d] if d else u
    return out


def reaching_gain_for_lag(lag_tau: float, dt: float = DEFAULT_DT) -> float:
    r"""Return :math:`K_{sw} = e^{T/\tau_v} - 1` [-]: a reaching rate equal to the lag's.

    Parameters
    ----------
    lag_tau : float
        Regulator time constant :math:`\tau_v` [s], > 0.
    dt : float
        Sample time T [s], > 0.

    Returns
    -------
    float
        The reaching-law gain, so that :math:`1/(1+K_{sw}) = e^{-T/\tau_v}`.
    """
    tau = as_finite("lag_tau", lag_tau)
    t = as_finite("dt", dt)
    if not (tau > 0.0 and t > 0.0):
        raise ValueError(f"lag_tau and dt must be > 0, got {tau!r}, {t!r}")
    return math.expm1(t / tau)


class DelayCompensatedSMC:
    r"""Paper's SMC/AFSMC law behind a Smith predictor and a reference preview (tuned variant).

    See the module docstring for the equations. Same interface as
    :class:`~pam_control.core.controllers.SlidingModeController`: ``step(y, y_ref_now,
    y_ref_next) -> u`` (deg, kPa), ``reset()``, and ``e``, ``s``, ``p_hat``, ``u``,
    ``u_min``, ``u_max``. ``e`` is the *measured* tracking error :math:`y^*_k - y_k` (what the
    experiments score); ``s`` and ``p_hat`` are those of the inner law, on the predicted
    output :math:`\bar y` and the advanced reference.

    Parameters
    ----------
    adaptive : bool
        True: AFSMC inside (Eqs. 20-21); False: SMC.
    dead_time : float
        Regulator dead time :math:`T_d` [s], >= 0; rounded to :math:`d` samples.
    lag_tau : float
        Regulator lag :math:`\tau_v` [s], >= 0 (0: no lag in the predictor).
    k_sw : float, optional
        Reaching-law gain [-]; default :func:`reaching_gain_for_lag` of ``lag_tau`` (the
        Table 2 value 0.5 when ``lag_tau`` is 0).
    alpha, phi : float
        Table 2 surface coefficient and adaptation rate [-].
    preview : bool
        Advance the reference by :math:`h = d + \tau_v/T` samples (linear extrapolation).
        Assumes a smooth reference; turn off for steps.
    update_weights : {"previous", "current"}
        Adaptation weights of the inner AFSMC (see ``SlidingModeController``). Default
        ``"previous"``, the form whose Lyapunov function provably never increases for a
        constant disturbance; with ``"current"`` (Eq. 21 as printed) the adaptation drifts
        on ``realistic`` and the 1 Hz sine diverges after ~40 s.
    a, b : sequence of float
        Delay-free model (Table 1, [-] and [deg/kPa]); used both by the law and the predictor.
    u_min, u_max : float
        Command limits [kPa].
    dt : float
        Sample time T [s].
    **inner_kw
        Further keyword arguments for the inner ``SlidingModeController`` (e.g. ``fuzzy``,
        ``update_weights``).

    Raises
    ------
    ValueError
        For a parameter outside its range.
    """

    def __init__(
        self,
        *,
        adaptive: bool = True,
        dead_time: float = DEFAULT_DEAD_TIME,
        lag_tau: float = DEFAULT_LAG_TAU,
        k_sw: float | None = None,
        alpha: float = DEFAULT_ALPHA,
        phi: float = DEFAULT_PHI,
        preview: bool = True,
        update_weights: str = "previous",
        a: Sequence[float] = TABLE1_A,
        b: Sequence[float] = TABLE1_B,
        u_min: float = DEFAULT_U_MIN,
        u_max: float = DEFAULT_U_MAX,
        dt: float = DEFAULT_DT,
        **inner_kw: Any,
    ) -> None:
        self._dt = as_finite("dt", dt)
        if not self._dt > 0.0:
            raise ValueError(f"dt must be > 0, got {self._dt!r}")
        td = as_finite("dead_time", dead_time)
        tau = as_finite("lag_tau", lag_tau)
        if td < 0.0 or tau < 0.0:
            raise ValueError(f"dead_time and lag_tau must be >= 0, got {td!r}, {tau!r}")
        self._dead_time = td
        self._lag_tau = tau
        self._d = int(round(td / self._dt))
        self._lam, self._g = tustin_lag(tau, self._dt)
        if k_sw is None:
            k_sw = reaching_gain_for_lag(tau, self._dt) if tau > 0.0 else 0.5
        self._preview = bool(preview)
        self._h = self._d + tau / self._dt if self._preview else 0.0
        self._inner = SlidingModeController(
            a=a, b=b, k_sw=k_sw, alpha=alpha, phi=phi, adaptive=adaptive, u_min=u_min,
            u_max=u_max, dt=self._dt, update_weights=update_weights, **inner_kw,
        )
        self._a = self._inner.model.a
        self._b = self._inner.model.b
        self.reset()

    def reset(self) -> None:
        """Return to the initial state: inner law reset, predictor and model at rest (zero)."""
        self._inner.reset()
        self._y0_past = [0.0] * len(self._a)  # y0_{k-1}, y0_{k-2}, ...
        self._u_past = [0.0] * len(self._b)  # u_{k-1}, u_{k-2}, ...
        # y0_{k-1}, ..., y0_{k-d-1}: delay line feeding the lag.
        self._y0_line: deque[float] = deque([0.0] * (self._d + 1), maxlen=self._d + 1)
        self._w = 0.0
        self._y_bar = 0.0
        self._e = 0.0
        self._ref_adv = 0.0
        self._corr = 0.0

    def handover(self, y_past: Sequence[float], e_prev: float, u_past: Sequence[float]) -> None:
        r"""Take over the loop bumplessly from another controller's record (deg, kPa).

        The predictor starts from the measured past as if the model had produced it
        (:math:`y^0 = y`, delay line and lag state at :math:`y_{k-1}`), so the predicted
        output equals the measured one at first, :math:`\bar y_k \approx y_k`; the inner
        law takes over with its own ``handover``.
        """
        y_hist = [float(v) for v in as_finite_vector("y_past", y_past)]
        u_hist = [float(v) for v in as_finite_vector("u_past", u_past)]
        self.reset()
        n, m = len(self._a), len(self._b)
        self._y0_past = (y_hist + [y_hist[-1]] * n)[:n]
        self._u_past = (u_hist + [u_hist[-1]] * m)[:m]
        self._y0_line = deque([y_hist[0]] * (self._d + 1), maxlen=self._d + 1)
        self._w = y_hist[0]
        self._inner.handover(y_hist, e_prev, u_hist)

    def resync(self, y_prev: float, e_prev: float) -> None:
        """Put the inner law's last output back on the grid, keeping the predictor correction."""
        self._inner.resync(as_finite("y_prev", y_prev) + self._corr, e_prev)

    def step(self, y: float, y_ref_now: float, y_ref_next: float) -> float:
        r"""One control period: measure :math:`y_k` [deg], return the applied :math:`u_k` [kPa].

        Parameters
        ----------
        y : float
            Measured angle :math:`y_k` [deg].
        y_ref_now, y_ref_next : float
            References :math:`y^*_k`, :math:`y^*_{k+1}` [deg].

        Returns
        -------
        float
            Saturated command :math:`u_k` [kPa].

        Raises
        ------
        NonFiniteMeasurementError
            If an input is NaN or infinite (state unchanged).
        """
        if not (math.isfinite(y) and math.isfinite(y_ref_now) and math.isfinite(y_ref_next)):
            _check_inputs(y, y_ref_now, y_ref_next)
        # Delay-free model output y0_k from past applied commands.
        y0 = 0.0
        for ai, yi in zip(self._a, self._y0_past, strict=True):
            y0 -= ai * yi
        for bj, uj in zip(self._b, self._u_past, strict=True):
            y0 += bj * uj
        # w_k = L[y0]_k: delay d, then the Tustin lag (identity if lag_tau == 0).
        line = self._y0_line  # y0_{k-1} ... y0_{k-d-1}
        x_now = y0 if self._d == 0 else line[self._d - 1]
        if self._lag_tau > 0.0:
            w = self._lam * self._w + self._g * (x_now + line[self._d])
        else:
            w = x_now
        y_bar = y + (y0 - w)  # exactly y when the predictor is the identity
        dr = y_ref_next - y_ref_now
        if self._preview and self._h > 0.0:
            r_now = y_ref_next + (self._h - 1.0) * dr
            r_next = r_now + dr
        else:
            r_now, r_next = y_ref_now, y_ref_next
        u = self._inner.step(y_bar, r_now, r_next)  # raises before any change on bad input
        # Commit.
        self._y0_past = [y0, *self._y0_past[:-1]]
        self._u_past = [u, *self._u_past[:-1]]
        line.appendleft(y0)
        self._w = w
        self._y_bar = y_bar
        self._corr = y0 - w
        self._e = y_ref_now - y
        self._ref_adv = r_now
        return u

    # ------------------------------------------------------------ read-only
    @property
    def model(self) -> Any:
        """The delay-free ARX model of the law and the predictor."""
        return self._inner.model

    @property
    def inner(self) -> SlidingModeController:
        """The unchanged paper law that is stepped on the predicted output."""
        return self._inner

    @property
    def adaptive(self) -> bool:
        """True for the AFSMC inside, False for SMC."""
        return self._inner.adaptive

    @property
    def dead_time_samples(self) -> int:
        """Dead time of the predictor :math:`d` [samples]."""
        return self._d

    @property
    def lag_tau(self) -> float:
        r"""Lag of the predictor :math:`\tau_v` [s]."""
        return self._lag_tau

    @property
    def horizon(self) -> float:
        """Reference preview :math:`h` [samples] (0 without preview)."""
        return self._h

    @property
    def k_sw(self) -> float:
        """Reaching-law gain of the inner law [-]."""
        return self._inner.k_sw

    @property
    def u_min(self) -> float:
        """Lower command limit [kPa]."""
        return self._inner.u_min

    @property
    def u_max(self) -> float:
        """Upper command limit [kPa]."""
        return self._inner.u_max

    @property
    def e(self) -> float:
        """Last measured tracking error :math:`y^*_k - y_k` [deg]."""
        return self._e

    @property
    def y_bar(self) -> float:
        r"""Last Smith-predicted (delay-free) output :math:`\bar y_k` [deg]."""
        return self._y_bar

    @property
    def reference_advanced(self) -> float:
        r"""Last advanced reference :math:`\hat y^*_{k+h}` [deg] given to the inner law."""
        return self._ref_adv

    @property
    def s(self) -> float:
        r"""Last predicted sliding variable :math:`\bar s_k` [deg] (inner law)."""
        return self._inner.s

    @property
    def p_hat(self) -> float:
        r"""Last disturbance estimate :math:`\hat p_k` [deg] of the inner law (0 for SMC)."""
        return self._inner.p_hat

    @property
    def u(self) -> float:
        """Last applied (saturated) command [kPa]."""
        return self._inner.u

    @property
    def saturated(self) -> bool:
        """Whether the last command was clipped."""
        return self._inner.saturated

    def __repr__(self) -> str:
        kind = "AFSMC" if self.adaptive else "SMC"
        return (
            f"DelayCompensatedSMC({kind}, d={self._d} samples, lag_tau={self._lag_tau} s, "
            f"k_sw={self.k_sw:.4g}, horizon={self._h:g} samples)"
        )


def make_afsmc_dc(**kw: Any) -> DelayCompensatedSMC:
    """Delay-compensated AFSMC (tuned variant) with the ``realistic`` regulator defaults."""
    if "adaptive" in kw:
        raise ValueError("make_afsmc_dc() does not take 'adaptive' (it is always True)")
    return DelayCompensatedSMC(adaptive=True, **kw)


def make_smc_dc(**kw: Any) -> DelayCompensatedSMC:
    """Delay-compensated SMC (tuned variant) with the ``realistic`` regulator defaults."""
    if "adaptive" in kw:
        raise ValueError("make_smc_dc() does not take 'adaptive' (it is always False)")
    kw.pop("phi", None)
    return DelayCompensatedSMC(adaptive=False, **kw)


@dataclass(frozen=True)
class DelayLagEstimate:
    r"""Result of :func:`estimate_dead_time_and_lag`.

    Attributes
    ----------
    nk : int
        Input delay of the best ARX(3, 3) fit [samples] (1 + dead-time samples).
    dead_time : float
        :math:`(n_k - 1) T` [s].
    lag_pole : float
        Real pole of that fit (the regulator lag) [-].
    lag_tau : float
        :math:`-T/\ln(\text{lag pole})` [s].
    residuals : dict
        ``nk -> residual standard deviation`` of every fit tried (units of ``y``).
    """

    nk: int
    dead_time: float
    lag_pole: float
    lag_tau: float
    residuals: dict[int, float]


def estimate_dead_time_and_lag(
    y: Sequence[float] | np.ndarray,
    u: Sequence[float] | np.ndarray,
    dt: float = DEFAULT_DT,
    nk_range: Sequence[int] = tuple(range(1, 11)),
) -> DelayLagEstimate:
    r"""Identify the regulator dead time and lag from open-loop data (ARX(3, 3) over ``nk``).

    Fits :func:`pam_control.core.sysid.fit_arx` (instrumental variables) with
    :math:`n_a = n_b = 3` (Table 1's two poles plus the lag) for each ``nk``, keeps the one
    with the smallest residual whose poles are all stable and which has one real pole in
    (0, 1), and converts that pole to a time constant.

    Parameters
    ----------
    y, u : array-like
        Output [deg] and input [kPa] samples (``y[k]`` measured before ``u[k]`` is applied).
    dt : float
        Sample time [s].
    nk_range : sequence of int
        Input delays to try [samples], each >= 1.

    Returns
    -------
    DelayLagEstimate
        The estimate.

    Raises
    ------
    ValueError
        If no fit in ``nk_range`` is stable with a real lag pole.
    """
    from pam_control.core.sysid import fit_arx

    best: tuple[float, int, float] | None = None
    residuals: dict[int, float] = {}
    with np.errstate(over="ignore", invalid="ignore"):
        for nk in nk_range:
            fit = fit_arx(y, u, na=3, nb=3, nk=int(nk), method="iv")
            residuals[int(nk)] = fit.residual_std
            poles = np.roots([1.0, *fit.a])
            real = [
                p.real for p in poles if abs(p.imag) < 1e-9 and 0.0 < p.real < 1.0
            ]
            if not real or np.any(np.abs(poles) >= 1.0):
                continue
            if best is None or fit.residual_std < best[0]:
                best = (fit.residual_std, int(nk), max(real))
    if best is None:
        raise ValueError("no stable ARX(3, 3) fit with a real lag pole in nk_range")
    _, nk, pole = best
    return DelayLagEstimate(nk, (nk - 1) * dt, pole, -dt / math.log(pole), residuals)
