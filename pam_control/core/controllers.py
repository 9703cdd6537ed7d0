r"""AFSMC and SMC (Eqs. 10, 16, 20, 21 in causal form), a PID baseline and the mode switch.

All controllers share one interface, in model units (Table 1): ``step(y, y_ref_now,
y_ref_next) -> u`` with angles in degrees and the command :math:`u = \Delta P` in kPa.
``y_ref_now`` is :math:`y^*_k` (the reference at the sample just measured) and ``y_ref_next``
is :math:`y^*_{k+1}` (the reference the command :math:`u_k` is meant to reach). See
``msg_docs/control_law.md`` for the index reading and the derivations.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from pam_control.core.arx import TABLE1_A, TABLE1_B, ArxModel, as_finite, as_finite_vector
from pam_control.core.fuzzy import FuzzySystem
from pam_control.core.units import P0_KPA

DEFAULT_K_SW: float = 0.5
"""Table 2 reaching-law gain :math:`K_{sw}` [-]."""
DEFAULT_ALPHA: float = 0.1
r"""Table 2 sliding-surface coefficient :math:`\alpha` [-]."""
DEFAULT_PHI: float = 0.04
r"""Table 2 adaptation rate :math:`\varphi` [-] (AFSMC only)."""
DEFAULT_U_MIN: float = -P0_KPA
r"""Lower command limit [kPa]: :math:`\Delta P \ge -P_0` keeps :math:`P_1 \ge 0` (Eq. 1)."""
DEFAULT_U_MAX: float = P0_KPA
r"""Upper command limit [kPa]: :math:`\Delta P \le P_0` keeps :math:`P_2 \ge 0` (Eq. 1)."""
DEFAULT_DT: float = 0.005
"""Sample time [s] (5 ms, as in the paper's experiments)."""
DEFAULT_BUMPLESS_TAU: float = 0.25
"""Time constant [s] with which the hand-over bias of an SMC/AFSMC decays to zero."""
DEFAULT_PID_GAINS: dict[str, float] = {"kp": 2.0, "ki": 20.0, "kd": 0.06, "derivative_tau": 0.01}
"""PID baseline defaults for the Table 1 plant: kp [kPa/deg], ki [kPa/(deg s)], kd [kPa s/deg],
derivative filter time constant [s]."""

class NonFiniteMeasurementError(ValueError):
    """A measurement or reference given to ``step`` was NaN or infinite.

    The controller state is left untouched and no command is produced.
    """


def _positive(name: str, value: float) -> float:
    x = as_finite(name, value)
    if not x > 0.0:
        raise ValueError(f"{name} must be finite and > 0 (allowed range (0, inf)), got {x!r}")
    return x


def _limits(u_min: float, u_max: float) -> tuple[float, float]:
    lo = as_finite("u_min", u_min)
    hi = as_finite("u_max", u_max)
    if not lo < hi:
        raise ValueError(f"u_min must be < u_max (allowed: u_min < u_max), got {lo!r} >= {hi!r}")
    return lo, hi


def _check_inputs(y: float, y_ref_now: float, y_ref_next: float) -> None:
    if not (math.isfinite(y) and math.isfinite(y_ref_now) and math.isfinite(y_ref_next)):
        raise NonFiniteMeasurementError(
            "non-finite input to step(): "
            f"y={y!r}, y_ref_now={y_ref_now!r}, y_ref_next={y_ref_next!r}"
        )


def _history(name: str, values: Sequence[float], length: int) -> list[float]:
    """Finite history, newest first, cut or padded (with its oldest value) to ``length``."""
    vals = list(as_finite_vector(name, values))
    if len(vals) < length:
        vals.extend([vals[-1]] * (length - len(vals)))
    return vals[:length]


class SlidingModeController:
    r"""Discrete sliding-mode controller with optional adaptive fuzzy disturbance estimate.

    ``adaptive=True`` is the paper's AFSMC; ``adaptive=False`` is its SMC (the same law with
    :math:`\hat p = 0`). At tick k, after measuring :math:`y_k` [deg]:

    .. math::
        e_k &= y^*_k - y_k                                             && \text{(Eq. 11)}\
        s_k &= e_k + \alpha e_{k-1}                                    && \text{(Eq. 10)}\
        D_k &= D_{k-1} - \varphi\, s_k\, W(s_k)                       && \text{(Eq. 21)}\
        \hat p_k &= D_k^T W(s_k)                                       && \text{(Eq. 20)}\
        u_k &= \frac{1}{b_1}\Big[y^*_{k+1} + \sum_{i=1}^{n} a_i y_{k+1-i}
               - \sum_{j=2}^{m} b_j u_{k+1-j} - \hat p_k - d_k + \alpha e_k
               - \frac{s_k}{1+K_{sw}}\Big]                             && \text{(Eq. 16, causal)}

    followed by saturation to ``[u_min, u_max]`` [kPa]. The histories hold the *applied*
    (saturated) commands. On the exact model (Eq. 9) this gives
    :math:`s_{k+1} = s_k/(1+K_{sw}) - (p_{k+1} - \hat p_k - d_k)` (Eq. 33, causal).
    :math:`d_k` is a hand-over bias, zero except after :meth:`handover` (bumpless switching),
    after which it decays as :math:`d_{k+1} = e^{-T/\tau} d_k`.

    Parameters
    ----------
    a, b : sequence of float
        ARX coefficients of Eq. 9 (Table 1 defaults; a [-], b [deg/kPa]); ``b[0]`` must be
        non-zero.
    k_sw : float
        Reaching-law gain :math:`K_{sw} > 0` (Eq. 13).
    alpha : float
        Sliding-surface coefficient, :math:`0 < \alpha < 1` (Eq. 10).
    phi : float
        Adaptation rate :math:`\varphi > 0` (Eq. 21); ignored if ``adaptive`` is False.
    adaptive : bool
        True for AFSMC, False for SMC.
    u_min, u_max : float
        Command limits [kPa], ``u_min < u_max``; default :math:`\pm P_0 = \pm 200` kPa.
    fuzzy : FuzzySystem, optional
        Rule antecedents; default the five memberships of Eq. 37.
    d0 : sequence of float, optional
        Initial rule consequents :math:`D_0` [deg], length N; default zeros.
    dt : float
        Sample time [s] (used only for the hand-over bias decay).
    bumpless_tau : float
        Decay time constant [s] of the hand-over bias.
    update_weights : {"current", "previous"}
        Weights used in the adaptive step. ``"current"`` is Eq. 21 as printed,
        :math:`D_k = D_{k-1} - \varphi s_k W(s_k)`. ``"previous"`` uses the weights that
        produced the estimate whose error :math:`s_k` measures,
        :math:`D_k = D_{k-1} - \varphi s_k W(s_{k-1})` (no update on the first step); with it
        the Lyapunov function of Eq. 29 provably never increases for a constant disturbance
        (``msg_docs/control_law.md``), which does not hold for ``"current"``.
    freeze_on_saturation : bool
        Anti-windup of the adaptation: skip the update of Eq. 21 when the previous command
        was clipped and the update would push it further out (:math:`s_k > 0` at the upper
        limit, :math:`s_k < 0` at the lower). No effect while the command is not saturated.

    Raises
    ------
    ValueError
        For any parameter outside its allowed range; the message names it.
    """

    def __init__(
        self,
        *,
        a: Sequence[float] = TABLE1_A,
        b: Sequence[float] = TABLE1_B,
        k_sw: float = DEFAULT_K_SW,
        alpha: float = DEFAULT_ALPHA,
        phi: float = DEFAULT_PHI,
        adaptive: bool = True,
        u_min: float = DEFAULT_U_MIN,
        u_max: float = DEFAULT_U_MAX,
        fuzzy: FuzzySystem | None = None,
        d0: Sequence[float] | None = None,
        dt: float = DEFAULT_DT,
        bumpless_tau: float = DEFAULT_BUMPLESS_TAU,
        update_weights: str = "current",
        freeze_on_saturation: bool = True,
    ) -> None:
        if update_weights not in ("current", "previous"):
            raise ValueError(
                f"update_weights must be 'current' or 'previous', got {update_weights!r}"
            )
        self._lagged = update_weights == "previous"
        if not isinstance(freeze_on_saturation, (bool, np.bool_)):
            raise ValueError(f"freeze_on_saturation must be a bool, got {freeze_on_saturation!r}")
        self._freeze = bool(freeze_on_saturation)
        if not isinstance(adaptive, (bool, np.bool_)):
            raise ValueError(f"adaptive must be a bool, got {adaptive!r}")
        self._adaptive = bool(adaptive)
        self._model = ArxModel(a, b)
        self._a = self._model.a
        self._b = self._model.b
        if self._b[0] == 0.0:
            raise ValueError("b[0] (b1) must be non-zero (allowed: b1 != 0), got 0.0")
        self._k_sw = _positive("k_sw", k_sw)
        alpha_f = as_finite("alpha", alpha)
        if not 0.0 < alpha_f < 1.0:
            raise ValueError(f"alpha must satisfy 0 < alpha < 1 (Eq. 10), got {alpha_f!r}")
        self._alpha = alpha_f
        self._phi = _positive("phi", phi) if self._adaptive else float("nan")
        self._u_min, self._u_max = _limits(u_min, u_max)
        if fuzzy is not None and not isinstance(fuzzy, FuzzySystem):
            raise ValueError(f"fuzzy must be a FuzzySystem or None, got {fuzzy!r}")
        self._fuzzy = fuzzy if fuzzy is not None else FuzzySystem()
        n_rules = self._fuzzy.n_rules
        self._d0 = (
            [0.0] * n_rules if d0 is None else list(as_finite_vector("d0", d0, length=n_rules))
        )
        self._dt = _positive("dt", dt)
        self._bumpless_tau = _positive("bumpless_tau", bumpless_tau)
        self._bias_decay = math.exp(-self._dt / self._bumpless_tau)
        # Hot-path constants.
        self._inv_b1 = 1.0 / self._b[0]
        self._c_s = 1.0 / (1.0 + self._k_sw)
        self._weights = self._fuzzy.weights_list
        self.reset()

    # ----------------------------------------------------------------- state
    def reset(self) -> None:
        """Return to the initial state: no history, :math:`D = D_0`, zero bias."""
        self._started = False
        self._y_past: list[float] = [0.0] * (len(self._a) - 1)
        self._u_past: list[float] = [0.0] * (len(self._b) - 1)
        self._e_prev = 0.0
        self._d = list(self._d0)
        self._w: list[float] | None = None
        self._w_prev_update: list[float] | None = None
        self._e = 0.0
        self._s = 0.0
        self._p_hat = 0.0
        self._bias = 0.0
        self._u = 0.0
        self._u_unsat = 0.0
        self._match_pending = False
        self._handover_p: float | None = None
        self._u_last_applied = 0.0

    def handover(self, y_past: Sequence[float], e_prev: float, u_past: Sequence[float]) -> None:
        r"""Take over the loop from another controller without a jump in the command.

        Sets the histories from the loop's record, restarts :math:`D` from :math:`D_0` and
        arms a one-shot choice of the bias :math:`d` for the next :meth:`step`, which then
        decays with ``bumpless_tau``:

        * if the record holds at least n + 1 outputs and m + 1 commands, the last model
          residual :math:`r = y_{k-1} - \hat y_{k-1}` (Eq. 9 one-step predictor) estimates the
          disturbance and :math:`d_k = r + (1 - (1+K_{sw})^{-1}) s_k - \hat p_k`, so that the
          sliding variable is held, :math:`s_{k+1} = s_k`, instead of being corrected at the
          reaching-law rate in one tick (which would excite the command's
          :math:`-b_2/b_1 \approx -0.98` mode);
        * otherwise :math:`d_k = b_1 (u^{raw}_k - u_{k-1})`, so that :math:`u_k = u_{k-1}`.

        Parameters
        ----------
        y_past : sequence of float
            Last measured outputs, newest first :math:`(y_{k-1}, y_{k-2}, \dots)` [deg]; padded
            with its oldest value if shorter than n.
        e_prev : float
            Last tracking error :math:`e_{k-1}` [deg].
        u_past : sequence of float
            Last applied commands, newest first :math:`(u_{k-1}, \dots)` [kPa].
        """
        y_raw = as_finite_vector("y_past", y_past)
        u_raw = as_finite_vector("u_past", u_past)
        y_hist = _history("y_past", y_raw, max(len(self._a), 1))
        u_hist = _history("u_past", u_raw, max(len(self._b), 1))
        e_prev_f = as_finite("e_prev", e_prev)
        n, m = len(self._a), len(self._b)
        p_res: float | None = None
        if len(y_raw) > n and len(u_raw) > m:
            p_res = y_raw[0] - self._model.predict(y_raw[1 : n + 1], u_raw[1 : m + 1])
        self.reset()
        self._handover_p = p_res
        self._started = True
        self._y_past = y_hist[: len(self._a) - 1]
        self._u_past = u_hist[: len(self._b) - 1]
        self._u_last_applied = u_hist[0]
        self._u = u_hist[0]
        self._u_unsat = u_hist[0]
        self._e_prev = e_prev_f
        self._e = e_prev_f
        self._match_pending = True

    def resync(self, y_prev: float, e_prev: float) -> None:
        r"""Put the last output and error back on the nominal sample grid (keeps D, bias, u).

        The law assumes samples exactly T apart. When a sample arrives off the grid (a
        late timer tick, a missed sample), the caller interpolates the measured angle at
        :math:`t_k - T` and passes it with the error there; the next :meth:`step` then uses
        :math:`y_{k-1} = y(t_k - T)` instead of the off-grid sample, so the law's implicit
        velocity term stays right. The command history is unchanged: it already holds what
        the valve kept applying. Only the newest output of the history is replaced (exact for
        n = 2). No-op before the first step.

        Parameters
        ----------
        y_prev : float
            :math:`y(t_k - T)` [deg].
        e_prev : float
            :math:`y^*(t_k - T) - y(t_k - T)` [deg].
        """
        y_f = as_finite("y_prev", y_prev)
        e_f = as_finite("e_prev", e_prev)
        if not self._started:
            return
        if self._y_past:
            self._y_past = [y_f, *self._y_past[1:]]
        self._e_prev = e_f

    def step(self, y: float, y_ref_now: float, y_ref_next: float) -> float:
        r"""One control period: measure :math:`y_k`, return the applied :math:`u_k` [kPa].

        Parameters
        ----------
        y : float
            Measured angle :math:`y_k` [deg].
        y_ref_now : float
            Reference :math:`y^*_k` [deg].
        y_ref_next : float
            Reference :math:`y^*_{k+1}` [deg].

        Returns
        -------
        float
            Saturated command :math:`u_k = \Delta P_k` [kPa].

        Raises
        ------
        NonFiniteMeasurementError
            If an input is NaN or infinite, or the command would not be finite (state
            unchanged).
        """
        if not (math.isfinite(y) and math.isfinite(y_ref_now) and math.isfinite(y_ref_next)):
            _check_inputs(y, y_ref_now, y_ref_next)
        a = self._a
        b = self._b
        if self._started:
            y_past = self._y_past
            u_past = self._u_past
            e_prev = self._e_prev
        else:
            y_past = [y] * (len(a) - 1)
            u_past = self._u_past
            e_prev = 0.0
        e = y_ref_now - y
        s = e + self._alpha * e_prev
        acc = y_ref_next + a[0] * y + self._alpha * e - s * self._c_s - self._bias
        for i in range(len(y_past)):
            acc += a[i + 1] * y_past[i]
        for j in range(len(u_past)):
            acc -= b[j + 1] * u_past[j]
        if self._adaptive:
            w, d_new, p_hat = self._adapt(s)
            acc -= p_hat
        else:
            w = None
            d_new = self._d
            p_hat = 0.0
        bias = self._bias
        u_raw = acc * self._inv_b1
        if self._match_pending:
            if self._handover_p is None:
                delta = b[0] * (u_raw - self._u_last_applied)
            else:
                delta = self._handover_p + (1.0 - self._c_s) * s - p_hat - bias
            bias += delta
            u_raw -= delta * self._inv_b1
        if not math.isfinite(u_raw):
            raise NonFiniteMeasurementError(
                f"command is not finite (u = {u_raw!r}) for y={y!r}, "
                f"y_ref_now={y_ref_now!r}, y_ref_next={y_ref_next!r}"
            )
        u = self._u_max if u_raw > self._u_max else (self._u_min if u_raw < self._u_min else u_raw)
        # Commit (nothing above mutated state).
        self._started = True
        self._match_pending = False
        if y_past:
            self._y_past = [y, *y_past[:-1]]
        if u_past:
            self._u_past = [u, *u_past[:-1]]
        self._e_prev = e
        self._e = e
        self._s = s
        self._d = d_new
        self._w = w
        if self._lagged and w is not None:
            self._w_prev_update = w
        self._p_hat = p_hat
        self._bias = bias * self._bias_decay
        self._u_unsat = u_raw
        self._u = u
        return u

    def _adapt(self, s: float) -> tuple[list[float], list[float], float]:
        r"""Eq. 21 and Eq. 20 for the sliding variable ``s``, without committing.

        Returns :math:`W(s_k)`, :math:`D_k = D_{k-1} - \varphi s_k W` (W of this sample, or
        of the previous one with ``update_weights="previous"``; unchanged under the
        anti-windup freeze) and :math:`\hat p_k = D_k^T W(s_k)` [deg].
        """
        w = self._weights(s)
        k = self._phi * s
        if self._freeze and (
            (s > 0.0 and self._u_unsat > self._u) or (s < 0.0 and self._u_unsat < self._u)
        ):
            d_new = self._d  # would push the clipped command further out (anti-windup)
        elif not self._lagged:
            d_new = [di - k * wi for di, wi in zip(self._d, w, strict=False)]
        elif self._w_prev_update is not None:
            d_new = [di - k * wi for di, wi in zip(self._d, self._w_prev_update, strict=False)]
        else:
            d_new = self._d
        p_hat = 0.0
        for di, wi in zip(d_new, w, strict=False):
            p_hat += di * wi
        return w, d_new, p_hat

    # ------------------------------------------------------------ read-only
    @property
    def adaptive(self) -> bool:
        """True for AFSMC, False for SMC."""
        return self._adaptive

    @property
    def model(self) -> ArxModel:
        """The ARX model (Eq. 9) the law inverts."""
        return self._model

    @property
    def k_sw(self) -> float:
        """Reaching-law gain :math:`K_{sw}` [-]."""
        return self._k_sw

    @property
    def alpha(self) -> float:
        r"""Sliding-surface coefficient :math:`\alpha` [-]."""
        return self._alpha

    @property
    def phi(self) -> float:
        r"""Adaptation rate :math:`\varphi` [-] (NaN for SMC)."""
        return self._phi

    @property
    def u_min(self) -> float:
        """Lower command limit [kPa]."""
        return self._u_min

    @property
    def u_max(self) -> float:
        """Upper command limit [kPa]."""
        return self._u_max

    @property
    def fuzzy(self) -> FuzzySystem:
        """The fuzzy system (Eq. 37 memberships by default)."""
        return self._fuzzy

    @property
    def e(self) -> float:
        """Last tracking error :math:`e_k = y^*_k - y_k` [deg] (Eq. 11)."""
        return self._e

    @property
    def s(self) -> float:
        r"""Last sliding variable :math:`s_k = e_k + \alpha e_{k-1}` [deg] (Eq. 10)."""
        return self._s

    @property
    def p_hat(self) -> float:
        r"""Last disturbance estimate :math:`\hat p_k = D_k^T W(s_k)` [deg] (0 for SMC)."""
        return self._p_hat

    @property
    def bias(self) -> float:
        """Hand-over bias :math:`d` [deg] that the next step will use (0 unless handed over)."""
        return self._bias

    @property
    def D(self) -> np.ndarray:
        """Copy of the rule consequents :math:`D_k` [deg] (Eq. 21), shape (N,)."""
        return np.array(self._d, dtype=float)

    @property
    def W(self) -> np.ndarray:
        """Copy of the normalised weights :math:`W(s_k)` (Eq. 20), shape (N,)."""
        if self._w is None:
            return np.array(self._weights(self._s), dtype=float)
        return np.array(self._w, dtype=float)

    @property
    def u(self) -> float:
        """Last applied (saturated) command :math:`u_k` [kPa]."""
        return self._u

    @property
    def u_unsaturated(self) -> float:
        """Last command before saturation [kPa]."""
        return self._u_unsat

    @property
    def saturated(self) -> bool:
        """Whether the last command was clipped."""
        return self._u != self._u_unsat

    def __repr__(self) -> str:
        kind = "AFSMC" if self._adaptive else "SMC"
        return (
            f"SlidingModeController({kind}, a={self._a}, b={self._b}, k_sw={self._k_sw}, "
            f"alpha={self._alpha}, phi={self._phi}, u=[{self._u_min}, {self._u_max}])"
        )


def make_afsmc(**kw: Any) -> SlidingModeController:
    r"""AFSMC with Table 2 defaults (:math:`K_{sw}=0.5, \alpha=0.1, \varphi=0.04`)."""
    if "adaptive" in kw:
        raise ValueError("make_afsmc() does not take 'adaptive' (it is always True)")
    return SlidingModeController(adaptive=True, **kw)


def make_smc(**kw: Any) -> SlidingModeController:
    r"""SMC with Table 2 defaults (:math:`K_{sw}=0.5, \alpha=0.1`); ``phi`` is ignored."""
    if "adaptive" in kw:
        raise ValueError("make_smc() does not take 'adaptive' (it is always False)")
    kw.pop("phi", None)
    return SlidingModeController(adaptive=False, **kw)


class PidController:
    r"""Discrete PID baseline: derivative on measurement, filtered, with anti-windup.

    .. math::
        e_k &= y^*_k - y_k\
        v_k &= \frac{\tau_f v_{k-1} + (y_k - y_{k-1})}{\tau_f + T}
              \quad\text{(filtered } \dot y\text{, backward Euler)}\
        I_k &= I_{k-1} + k_i T e_k \quad\text{(conditional, or back-calculation)}\
        u_k &= \mathrm{sat}\big(k_p e_k + I_k - k_d v_k\big)

    Conditional integration skips the :math:`k_i T e_k` increment when the output is
    saturated and the increment pushes further into saturation. Back-calculation adds
    :math:`(T/T_t)(u_k - u^{raw}_k)` to :math:`I_k`. ``y_ref_next`` is accepted for interface
    compatibility and only checked for finiteness.

    Parameters
    ----------
    kp : float
        Proportional gain [kPa/deg], >= 0.
    ki : float
        Integral gain [kPa/(deg s)], >= 0.
    kd : float
        Derivative gain [kPa s/deg], >= 0.
    dt : float
        Sample time T [s], > 0.
    u_min, u_max : float
        Command limits [kPa], ``u_min < u_max``.
    derivative_tau : float
        First-order derivative filter time constant :math:`\tau_f` [s], >= 0 (0: no filter).
    anti_windup : {"conditional", "back_calculation"}
        Anti-windup scheme.
    tracking_time : float, optional
        Back-calculation time constant :math:`T_t` [s], >= dt; default
        :math:`\sqrt{T_i T_d}` if ki and kd > 0 (:math:`T_i = k_p/k_i, T_d = k_d/k_p`),
        else :math:`T_i`, else 10 dt.

    Raises
    ------
    ValueError
        For any parameter outside its allowed range; the message names it.
    """

    def __init__(
        self,
        *,
        kp: float,
        ki: float = 0.0,
        kd: float = 0.0,
        dt: float = DEFAULT_DT,
        u_min: float = DEFAULT_U_MIN,
        u_max: float = DEFAULT_U_MAX,
        derivative_tau: float = 0.0,
        anti_windup: str = "conditional",
        tracking_time: float | None = None,
    ) -> None:
        self._kp = _nonnegative("kp", kp)
        self._ki = _nonnegative("ki", ki)
        self._kd = _nonnegative("kd", kd)
        self._dt = _positive("dt", dt)
        self._u_min, self._u_max = _limits(u_min, u_max)
        self._tau_f = _nonnegative("derivative_tau", derivative_tau)
        if anti_windup not in ("conditional", "back_calculation"):
            raise ValueError(
                f"anti_windup must be 'conditional' or 'back_calculation', got {anti_windup!r}"
            )
        self._anti_windup = anti_windup
        if tracking_time is None:
            if self._ki > 0.0 and self._kd > 0.0 and self._kp > 0.0:
                tt = math.sqrt((self._kp / self._ki) * (self._kd / self._kp))
            elif self._ki > 0.0 and self._kp > 0.0:
                tt = self._kp / self._ki
            else:
                tt = 10.0 * self._dt
            tt = max(tt, self._dt)
        else:
            tt = as_finite("tracking_time", tracking_time)
            if not tt >= self._dt:
                raise ValueError(
                    f"tracking_time must be >= dt = {self._dt} s (allowed [dt, inf)), got {tt!r}"
                )
        self._tracking_time = tt
        self._inv_filter = 1.0 / (self._tau_f + self._dt)
        self._bc_gain = self._dt / tt
        self.reset()

    def reset(self) -> None:
        """Return to the initial state: integrator 0, no measurement history."""
        self._started = False
        self._y_prev = 0.0
        self._v = 0.0
        self._i = 0.0
        self._e = 0.0
        self._p_term = 0.0
        self._d_term = 0.0
        self._u = 0.0
        self._u_unsat = 0.0

    def handover(self, y_past: Sequence[float], e_prev: float, u_past: Sequence[float]) -> None:
        r"""Take over without a jump: set the integrator so the last output equals ``u_past[0]``.

        The derivative state is initialised with the measured velocity
        :math:`(y_{k-1} - y_{k-2})/T` when two outputs are given, and
        :math:`I = u_{k-1} - k_p e_{k-1} + k_d v`.

        Parameters
        ----------
        y_past : sequence of float
            Last measured outputs, newest first [deg].
        e_prev : float
            Last tracking error [deg].
        u_past : sequence of float
            Last applied commands, newest first [kPa].
        """
        y_hist = list(as_finite_vector("y_past", y_past))
        u_prev = as_finite_vector("u_past", u_past)[0]
        e_prev_f = as_finite("e_prev", e_prev)
        self.reset()
        self._started = True
        self._y_prev = y_hist[0]
        self._v = (y_hist[0] - y_hist[1]) / self._dt if len(y_hist) > 1 else 0.0
        self._e = e_prev_f
        self._p_term = self._kp * e_prev_f
        self._d_term = -self._kd * self._v
        self._i = u_prev - self._p_term - self._d_term
        self._u = u_prev
        self._u_unsat = u_prev

    def resync(self, y_prev: float, e_prev: float) -> None:
        """Put the last measured output back on the nominal grid (see the sliding-mode law's).

        Parameters
        ----------
        y_prev : float
            :math:`y(t_k - T)` [deg] (the derivative on measurement uses it).
        e_prev : float
            Error at :math:`t_k - T` [deg] (unused: the PID integrates the current error).
        """
        y_f = as_finite("y_prev", y_prev)
        as_finite("e_prev", e_prev)
        if self._started:
            self._y_prev = y_f

    def step(self, y: float, y_ref_now: float, y_ref_next: float) -> float:
        """One control period: measure :math:`y_k` [deg], return the applied :math:`u_k` [kPa].

        Raises
        ------
        NonFiniteMeasurementError
            If an input is NaN or infinite (state unchanged).
        """
        if not (math.isfinite(y) and math.isfinite(y_ref_now) and math.isfinite(y_ref_next)):
            _check_inputs(y, y_ref_now, y_ref_next)
        e = y_ref_now - y
        y_prev = self._y_prev if self._started else y
        v = (self._tau_f * self._v + (y - y_prev)) * self._inv_filter
        p_term = self._kp * e
        d_term = -self._kd * v
        inc = self._ki * self._dt * e
        i_new = self._i + inc
        raw = p_term + i_new + d_term
        if self._anti_windup == "conditional":
            if (raw > self._u_max and inc > 0.0) or (raw < self._u_min and inc < 0.0):
                i_new = self._i
                raw = p_term + i_new + d_term
            u = min(max(raw, self._u_min), self._u_max)
        else:
            u = min(max(raw, self._u_min), self._u_max)
            i_new += self._bc_gain * (u - raw)
        if not math.isfinite(raw):
            raise NonFiniteMeasurementError(f"command is not finite (u = {raw!r}) for y={y!r}")
        self._started = True
        self._y_prev = y
        self._v = v
        self._i = i_new
        self._e = e
        self._p_term = p_term
        self._d_term = d_term
        self._u_unsat = raw
        self._u = u
        return u

    @property
    def kp(self) -> float:
        """Proportional gain [kPa/deg]."""
        return self._kp

    @property
    def ki(self) -> float:
        """Integral gain [kPa/(deg s)]."""
        return self._ki

    @property
    def kd(self) -> float:
        """Derivative gain [kPa s/deg]."""
        return self._kd

    @property
    def dt(self) -> float:
        """Sample time [s]."""
        return self._dt

    @property
    def u_min(self) -> float:
        """Lower command limit [kPa]."""
        return self._u_min

    @property
    def u_max(self) -> float:
        """Upper command limit [kPa]."""
        return self._u_max

    @property
    def e(self) -> float:
        """Last tracking error [deg]."""
        return self._e

    @property
    def s(self) -> float:
        """Not defined for PID: always NaN (kept so every controller exposes ``s``)."""
        return math.nan

    @property
    def p_hat(self) -> float:
        """PID has no disturbance estimate: always 0.0 [deg]."""
        return 0.0

    @property
    def p_term(self) -> float:
        """Last proportional term :math:`k_p e_k` [kPa]."""
        return self._p_term

    @property
    def i_term(self) -> float:
        """Integrator state :math:`I_k` [kPa]."""
        return self._i

    @property
    def d_term(self) -> float:
        """Last derivative term :math:`-k_d v_k` [kPa]."""
        return self._d_term

    @property
    def u(self) -> float:
        """Last applied (saturated) command [kPa]."""
        return self._u

    @property
    def u_unsaturated(self) -> float:
        """Last command before saturation [kPa]."""
        return self._u_unsat

    @property
    def saturated(self) -> bool:
        """Whether the last command was clipped."""
        return self._u != self._u_unsat

    def __repr__(self) -> str:
        return (
            f"PidController(kp={self._kp}, ki={self._ki}, kd={self._kd}, dt={self._dt}, "
            f"u=[{self._u_min}, {self._u_max}], anti_windup={self._anti_windup!r})"
        )


def _nonnegative(name: str, value: float) -> float:
    x = as_finite(name, value)
    if not x >= 0.0:
        raise ValueError(f"{name} must be finite and >= 0 (allowed range [0, inf)), got {x!r}")
    return x


Controller = SlidingModeController | PidController
"""The built-in controllers; any object with the same methods can be a mode (registry)."""


@dataclass(frozen=True)
class LoopRecord:
    r"""What a controller hands to its successor: the loop's recent past (model units).

    Attributes
    ----------
    y_past : tuple of float
        Last measured outputs, newest first :math:`(y_{k-1}, y_{k-2}, \dots)` [deg].
    u_past : tuple of float
        Last *applied* commands, newest first :math:`(u_{k-1}, \dots)` [kPa].
    e_prev : float
        Last tracking error :math:`e_{k-1}` [deg].
    """

    y_past: tuple[float, ...] = ()
    u_past: tuple[float, ...] = ()
    e_prev: float = 0.0

    @property
    def empty(self) -> bool:
        """Whether there is no past to hand over (before the first step)."""
        return not self.y_past or not self.u_past


class JointController:
    """The joint's active controller with bumpless switching between modes.

    Holds one controller per mode (built by :mod:`pam_control.core.registry`), steps only the
    active one and keeps the loop record (last measured outputs, error and applied commands).
    On :meth:`set_mode` and :meth:`replace` the newly active controller takes the record over
    with ``handover`` so that its first command continues from the last applied one.

    Parameters
    ----------
    controllers : mapping of str to controller
        Mode name -> controller (``step``, ``reset``, ``handover``, ``resync``, ``e``, ``s``,
        ``p_hat``, ``u``).
    mode : str
        Initially active mode.

    Raises
    ------
    ValueError
        For an unknown mode or an empty mapping.
    """

    def __init__(self, controllers: Mapping[str, Any], mode: str) -> None:
        if not controllers:
            raise ValueError("JointController needs at least one controller")
        self._controllers: dict[str, Any] = dict(controllers)
        self._mode = self._check_mode(mode)
        self._active: Any = self._controllers[self._mode]
        self._depth = 1 + max(_history_depth(c) for c in self._controllers.values())
        self.reset()

    def _check_mode(self, name: str) -> str:
        if name not in self._controllers:
            raise ValueError(f"mode must be one of {tuple(self._controllers)}, got {name!r}")
        return name

    def reset(self) -> None:
        """Reset every controller and forget the loop record (the mode is kept)."""
        for c in self._controllers.values():
            c.reset()
        self._y_past: list[float] = []
        self._u_past: list[float] = []
        self._e_prev = 0.0

    @property
    def mode(self) -> str:
        """Active mode name."""
        return self._mode

    @property
    def modes(self) -> tuple[str, ...]:
        """Mode names, in registry order."""
        return tuple(self._controllers)

    @property
    def active(self) -> Any:
        """The active controller object."""
        return self._active

    @property
    def controllers(self) -> Mapping[str, Any]:
        """All controllers by mode name (a copy of the mapping)."""
        return dict(self._controllers)

    @property
    def record(self) -> LoopRecord:
        """The loop record, for hand-over to a successor (see :meth:`adopt`)."""
        return LoopRecord(tuple(self._y_past), tuple(self._u_past), self._e_prev)

    def adopt(self, record: LoopRecord) -> None:
        """Continue from ``record`` (another JointController's, or a re-entry after a hold).

        The active controller takes it over with ``handover``; an empty record resets it.
        """
        if record.empty:
            self._active.reset()
            self._y_past, self._u_past, self._e_prev = [], [], 0.0
            return
        self._y_past = list(record.y_past[: self._depth])
        self._u_past = list(record.u_past[: self._depth])
        self._e_prev = float(record.e_prev)
        self._active.handover(self._y_past, self._e_prev, self._u_past)

    def handover(self, y_past: Sequence[float], e_prev: float, u_past: Sequence[float]) -> None:
        """Re-enter from a loop record given as histories (newest first; deg, kPa)."""
        self.adopt(LoopRecord(tuple(y_past), tuple(u_past), float(e_prev)))

    def set_mode(self, name: str) -> None:
        """Switch to mode ``name`` bumplessly (no-op if already active).

        Raises
        ------
        ValueError
            If ``name`` is not one of :attr:`modes`.
        """
        name = self._check_mode(name)
        if name == self._mode:
            return
        new = self._controllers[name]
        if self._y_past:
            new.handover(self._y_past, self._e_prev, self._u_past)
        else:
            new.reset()
        self._mode = name
        self._active = new

    def replace(self, name: str, controller: Any) -> None:
        """Put a new controller (e.g. new gains) in mode ``name``; bumpless if it is active."""
        self._check_mode(name)
        self._controllers[name] = controller
        self._depth = 1 + max(_history_depth(c) for c in self._controllers.values())
        if name != self._mode:
            controller.reset()
            return
        self._active = controller
        if self._y_past:
            controller.handover(self._y_past, self._e_prev, self._u_past)
        else:
            controller.reset()

    def resync(self, y_prev: float, e_prev: float) -> None:
        """Resynchronise the active controller and the loop record to the nominal grid.

        Parameters
        ----------
        y_prev : float
            :math:`y(t_k - T)` [deg], interpolated from the measured samples.
        e_prev : float
            :math:`y^*(t_k - T) - y(t_k - T)` [deg].
        """
        self._active.resync(y_prev, e_prev)
        if self._y_past:
            self._y_past = [float(y_prev), *self._y_past[1:]]
            self._e_prev = float(e_prev)

    def coast(self, missed: int, y_ref_prev: float) -> bool:
        """Let the active controller advance over ``missed`` samples that never arrived.

        True if it did (its ``coast``, the command held); False if it has none, then the
        caller resynchronises instead (:meth:`resync`).
        """
        coast = getattr(self._active, "coast", None)
        return bool(coast is not None and coast(missed, y_ref_prev))

    @property
    def preview_steps(self) -> int:
        """Reference samples ahead the active controller uses (0: only ``y_ref_next``)."""
        return getattr(self._active, "preview_steps", 0)

    def set_preview(self, refs: Any) -> None:
        """Give the active controller's next step the reference ahead (if it takes one)."""
        set_preview = getattr(self._active, "set_preview", None)
        if set_preview is not None:
            set_preview(refs)

    def step(self, y: float, y_ref_now: float, y_ref_next: float) -> float:
        """Step the active controller; angles [deg], returns the applied command [kPa].

        Raises
        ------
        NonFiniteMeasurementError
            If an input is NaN or infinite (nothing changes).
        """
        u = self._active.step(y, y_ref_now, y_ref_next)
        self._y_past = [y, *self._y_past[: self._depth - 1]]
        self._u_past = [u, *self._u_past[: self._depth - 1]]
        self._e_prev = y_ref_now - y
        return u

    def note_applied(self, u_applied: float) -> None:
        """Replace the newest command of the record with what the valves really applied [kPa].

        Used after a hold or ramp of the valve driver, so that a later hand-over continues
        from the real pressure difference rather than from the command that was refused.
        """
        if self._u_past:
            self._u_past[0] = float(u_applied)

    def state(self) -> dict[str, float | str]:
        """Loggable terms of the active controller: ``mode, e, s, p_hat, u`` (deg, kPa)."""
        c = self._active
        return {"mode": self._mode, "e": c.e, "s": c.s, "p_hat": c.p_hat, "u": c.u}


def _history_depth(controller: Any) -> int:
    """Return the history a controller's model needs (max ARX order; 2 if it has none)."""
    model = getattr(controller, "model", None)
    if model is None:
        return 2
    return max(len(model.a), len(model.b))


__all__ = [
    "DEFAULT_ALPHA",
    "DEFAULT_BUMPLESS_TAU",
    "DEFAULT_DT",
    "DEFAULT_K_SW",
    "DEFAULT_PHI",
    "DEFAULT_PID_GAINS",
    "DEFAULT_U_MAX",
    "DEFAULT_U_MIN",
    "LoopRecord",
    "JointController",
    "NonFiniteMeasurementError",
    "PidController",
    "SlidingModeController",
    "make_afsmc",
    "make_smc",
]
