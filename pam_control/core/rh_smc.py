r"""Receding-horizon sliding-mode law (RH-SMC / RH-AFSMC): the paper's law as its limiting case.

Not the paper's law: a generalisation of Eq. 16 that never inverts the ARX model's sampling
zero and knows the rig's regulator timing. Derivation and evidence: ``msg_docs/control_law.md``
§11. Units are Table 1's: angles [deg], commands :math:`u = \Delta P` [kPa], sample time T [s].

Prediction model (Eq. 9 behind the regulators):

.. math::
    y_{k+1} &= -\sum_{i=1}^{n} a_i y_{k+1-i} + \sum_{j=1}^{m} b_j v_{k+1-j} + \hat w_k
        && [\text{deg}]\\
    v_k &= \lambda v_{k-1} + g\,(u_{k-d} + u_{k-d-1})  \quad (\tau_v > 0),
    \qquad v_k = u_{k-d} \quad (\tau_v = 0)                                    && [\text{kPa}]

with :math:`d = \mathrm{round}(T_d/T)` samples of dead time and the Tustin form of the lag
:math:`1/(\tau_v s + 1)`, :math:`\lambda = (2\tau_v - T)/(2\tau_v + T)`,
:math:`g = T/(2\tau_v + T)`.

Law at tick k, after measuring :math:`y_k`:

0. Experimental, off by default: an input-gain estimate (``gain_memory`` > 0,
   :mod:`pam_control.core.gain_estimate`): the
   model's input part :math:`b` is predicted as :math:`\hat\theta_k b`, :math:`\hat\theta`
   from recursive least squares on :math:`y_k + \sum a_i y_{k-i} = \theta \sum b_j v_{k-j} + c`
   (measured angles, bounded, rate-limited); the gain row K below is then :math:`K/\hat\theta`.
1. Kalman filter (steady-state gain, ``meas_noise`` :math:`\sigma_n > 0`): observer-canonical
   state of Eq. 9 plus a random-walk equation-error state :math:`\hat w`
   (``disturbance_noise``); gives :math:`\hat y_k` and :math:`\hat w_k`. ``meas_noise = 0``:
   :math:`\hat y_k = y_k`, :math:`\hat w = 0`.
2. :math:`e_k = y^*_k - \hat y_k`, :math:`s_k = e_k + \alpha e_{k-1}` (Eq. 10);
   :math:`D_k = \Pi_{[-\bar D, \bar D]}((1 - \ell_D T) D_{k-1} - (\varphi/h)\, s_k W(s_{k-1}))`
   (Eq. 21 on the previous weights with leakage :math:`\ell_D`, box projection, rate per
   sample of loop delay
   :math:`h = 1 + d + \tau_v/T`; frozen while the command is clipped and the update pushes it
   further out); :math:`\hat p_k = D_k^T W(s_k)` (Eq. 20), an offset on every predicted output.
3. Free response (commands held at :math:`u_{k-1}`); the references
   :math:`y^*_{k+j}`, j = 1 … d + H, from the reference's preview when the loop gives one
   (:meth:`RecedingHorizonSMC.set_preview`: the reference generator's window looks 0.5 s
   ahead), else extrapolated linearly, :math:`y^*_{k+j} = y^*_k + j (y^*_{k+1} - y^*_k)`
   (the paper's law knows :math:`y^*_{k+1}` only); :math:`\hat s^0_{k+j}`.
4. Moves :math:`\Delta u = (\Delta u_k, \dots, \Delta u_{k+M-1})` (held after the last) minimise

   .. math::
       J = \sum_{i=1}^{H} \big(\hat s_{k+d+i} - (1+K_{sw})^{-i} \hat s^0_{k+d}\big)^2
           + \rho\, b_1^2 \sum_{l=0}^{M-1} \Delta u_{k+l}^2,

   the reaching law (Eq. 13) over H samples after the dead time. Only the first move is
   applied: :math:`u_k = \mathrm{sat}(u_{k-1} + K^T(\hat s^0 - c\,\hat s^0_{k+d}))`, K the
   first row of :math:`(G^T G + \rho b_1^2 I)^{-1} G^T` (precomputed).

With H = M = 1, :math:`\rho = 0`, no filter, no gain estimate, :math:`T_d = \tau_v = 0`
(so h = 1) this is Eq. 16 exactly (``test_core_rh_smc.py`` checks it to 1e-9 against
``make_afsmc``/``make_smc`` for both Eq. 21 weightings). Causal, pure Python, never imports
rclpy.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from pam_control.core.arx import TABLE1_A, TABLE1_B, ArxModel, as_finite, as_finite_vector
from pam_control.core.controllers import (
    DEFAULT_ALPHA,
    DEFAULT_BUMPLESS_TAU,
    DEFAULT_DT,
    DEFAULT_PHI,
    DEFAULT_U_MAX,
    DEFAULT_U_MIN,
    NonFiniteMeasurementError,
    _check_inputs,
)
from pam_control.core.fuzzy import FuzzySystem
from pam_control.core.gain_estimate import GainState, InputGainEstimator

__all__ = [
    "PARAMETERS",
    "ROBUST_SETTINGS",
    "ParamInfo",
    "RecedingHorizonSMC",
    "make_rh_afsmc",
    "make_rh_smc",
]


@dataclass(frozen=True)
class ParamInfo:
    """One parameter of the law, for building ROS ParamSpecs (plain data).

    Attributes
    ----------
    name : str
        Constructor keyword (and suggested ROS parameter name).
    default : float | int | str
        Default value.
    description : str
        One line.
    unit : str
        Unit ("-" if dimensionless).
    low, high : float
        Allowed range (inclusive unless ``open_low``/``open_high``).
    open_low, open_high : bool
        Whether the bound itself is excluded.
    """

    name: str
    default: float | int | str
    description: str
    unit: str
    low: float
    high: float
    open_low: bool = False
    open_high: bool = False

    def check(self, value: Any) -> float:
        """Return ``value`` as float, or raise ``ValueError`` naming the parameter."""
        x = as_finite(self.name, value) if not (
            isinstance(value, (int, float)) and math.isinf(value) and math.isinf(self.high)
        ) else float(value)
        lo_ok = x > self.low if self.open_low else x >= self.low
        hi_ok = x < self.high if self.open_high else x <= self.high
        if not (lo_ok and hi_ok):
            lb = "(" if self.open_low else "["
            hb = ")" if self.open_high else "]"
            raise ValueError(
                f"{self.name} must be in {lb}{self.low}, {self.high}{hb} {self.unit}, got {x!r}"
            )
        return x


DEFAULT_HORIZON = 8
DEFAULT_MOVES = 2
DEFAULT_MOVE_PENALTY = 10.0
DEFAULT_K_SW_RH = 1.0
DEFAULT_D_BOUND = 2.0
DEFAULT_MEAS_NOISE = 0.05
DEFAULT_PROCESS_NOISE = 0.01
DEFAULT_DISTURBANCE_NOISE = 0.001
DEFAULT_PHI_RH = DEFAULT_PHI
DEFAULT_LEAK = 5.0
DEFAULT_GAIN_MEMORY = 0.0  # experimental, off by default (control_law.md §11)
DEFAULT_GAIN_MIN = 0.4
DEFAULT_GAIN_MAX = 2.5
DEFAULT_GAIN_RATE = 0.5

PARAMETERS: tuple[ParamInfo, ...] = (
    ParamInfo("dead_time", 0.0, "regulator dead time T_d (rounded to samples)", "s", 0.0, 0.5),
    ParamInfo("lag_tau", 0.0, "regulator first-order lag tau_v (0: none)", "s", 0.0, 1.0),
    ParamInfo("dt", DEFAULT_DT, "sample time T", "s", 0.0, 1.0, open_low=True),
    ParamInfo("k_sw", DEFAULT_K_SW_RH, "reaching-law gain K_sw (rate 1/(1+K_sw))", "-", 0.0,
              1e3, open_low=True),
    ParamInfo("alpha", DEFAULT_ALPHA, "sliding-surface coefficient alpha (Eq. 10)", "-", 0.0,
              1.0, open_low=True, open_high=True),
    ParamInfo("phi", DEFAULT_PHI_RH,
              "adaptation rate phi (Eq. 21), applied as phi/h, h = 1 + d + tau_v/T", "-",
              0.0, 10.0, open_low=True),
    ParamInfo("horizon", DEFAULT_HORIZON, "prediction horizon H after the dead time", "samples",
              1, 200),
    ParamInfo("moves", DEFAULT_MOVES, "control moves M (1 <= M <= H)", "samples", 1, 200),
    ParamInfo("move_penalty", DEFAULT_MOVE_PENALTY,
              "penalty rho on command moves, J += rho b1^2 sum du^2", "-", 0.0, 1e6),
    ParamInfo("d_bound", DEFAULT_D_BOUND, "box bound on each fuzzy consequent |D_i|", "deg",
              0.0, math.inf, open_low=True),
    ParamInfo("meas_noise", DEFAULT_MEAS_NOISE,
              "Kalman filter: angle noise std sigma_n (0: no filter, measured angle as is)",
              "deg", 0.0, 10.0),
    ParamInfo("process_noise", DEFAULT_PROCESS_NOISE,
              "Kalman filter: equation-error std sigma_w of Eq. 9 per sample", "deg", 0.0,
              10.0, open_low=True),
    ParamInfo("disturbance_noise", DEFAULT_DISTURBANCE_NOISE,
              "Kalman filter: random-walk std of an equation-error disturbance state "
              "(0: no such state)", "deg", 0.0, 10.0),
    ParamInfo("leak", DEFAULT_LEAK,
              "leakage of the consequents, D <- (1 - leak T) D before each update", "1/s",
              0.0, 1e3),
    ParamInfo("gain_memory", DEFAULT_GAIN_MEMORY,
              "experimental: memory of an online estimate of the plant's input gain over the "
              "model's (RLS forgetting T/memory, e.g. 2; 0: off, the identified gain as is)",
              "s", 0.0, 1e3),
    ParamInfo("gain_min", DEFAULT_GAIN_MIN, "lower bound of the input-gain estimate", "-",
              0.0, 1.0, open_low=True),
    ParamInfo("gain_max", DEFAULT_GAIN_MAX, "upper bound of the input-gain estimate", "-",
              1.0, 20.0),
    ParamInfo("gain_rate", DEFAULT_GAIN_RATE,
              "largest change of the input-gain estimate per second", "1/s", 0.0, 100.0,
              open_low=True),
    ParamInfo("u_min", DEFAULT_U_MIN, "lower command limit", "kPa", -1e4, 1e4),
    ParamInfo("u_max", DEFAULT_U_MAX, "upper command limit", "kPa", -1e4, 1e4),
    ParamInfo("bumpless_tau", DEFAULT_BUMPLESS_TAU, "decay time of the hand-over bias", "s",
              0.0, 100.0, open_low=True),
    ParamInfo("update_weights", "previous",
              "Eq. 21 weights: 'previous' (W(s_k-1), Lyapunov-safe) or 'current' (printed)",
              "-", math.nan, math.nan),
    ParamInfo("disturbance", "output",
              "how p_hat enters the prediction: 'output' (offset) or 'equation' (Eq. 9 error)",
              "-", math.nan, math.nan),
)
"""The law's parameters: name, default, description, unit, range (plus ``a``, ``b``: ARX).

String parameters (``update_weights``, ``disturbance``) have a NaN range; their choices are
in the description."""

_INFO = {p.name: p for p in PARAMETERS}

ROBUST_SETTINGS: dict[str, float | int] = {
    "horizon": 16, "k_sw": 0.5, "move_penalty": 30.0, "disturbance_noise": 0.0005,
}
"""Slower settings whose linearised loop stays (nearly) stable over issue 10's whole
uncertainty box (dead time ± 1 sample, lag × 0.5–1.5, gain 0.6–1.4, loaded); they track
worse than the defaults (``msg_docs/control_law.md`` §11). Pass as ``**ROBUST_SETTINGS``."""


@dataclass(frozen=True)
class _Timing:
    d: int
    lag: bool
    lam: float
    g: float


def _timing(dead_time: float, lag_tau: float, dt: float) -> _Timing:
    d = int(round(dead_time / dt))
    if lag_tau > 0.0:
        lam = (2.0 * lag_tau - dt) / (2.0 * lag_tau + dt)
        return _Timing(d, True, lam, dt / (2.0 * lag_tau + dt))
    return _Timing(d, False, 0.0, 1.0)


def predict_outputs(
    a: Sequence[float],
    b: Sequence[float],
    tm: _Timing,
    ys: Sequence[float],
    vs: Sequence[float],
    us: Sequence[float],
    u_hold: float,
    p: float,
    steps: int,
) -> list[float]:
    r"""Predict :math:`\hat y_{k+1}, \dots, \hat y_{k+steps}` with commands held at ``u_hold``.

    Parameters
    ----------
    a, b : sequence of float
        ARX coefficients (n, m).
    tm : _Timing
        Dead-time samples and lag coefficients.
    ys : sequence of float
        :math:`(y_k, y_{k-1}, \dots, y_{k-n+1})` [deg], newest first.
    vs : sequence of float
        Effective (post-regulator) inputs :math:`(v_{k-1}, \dots, v_{k-m})` [kPa].
    us : sequence of float
        Commands :math:`(u_{k-1}, \dots, u_{k-d-1})` [kPa] (length d + 1).
    u_hold : float
        :math:`u_{k+l}` for every l >= 0 [kPa].
    p : float
        Constant equation-error disturbance [deg].
    steps : int
        Number of predicted samples.
    """
    n, m, d = len(a), len(b), tm.d
    yh = list(ys)
    vh = list(vs)
    out: list[float] = []
    lam, g, lag = tm.lam, tm.g, tm.lag
    for j in range(steps):
        ua = us[d - j - 1] if j < d else u_hold  # u_{k+j-d}
        if lag:
            ub = us[d - j] if j <= d else u_hold  # u_{k+j-d-1}
            v = lam * vh[0] + g * (ua + ub)
        else:
            v = ua
        vh = [v, *vh[:-1]]
        acc = p
        for i in range(n):
            acc -= a[i] * yh[i]
        for i in range(m):
            acc += b[i] * vh[i]
        yh = [acc, *yh[:-1]]
        out.append(acc)
    return out


class RecedingHorizonSMC:
    r"""Receding-horizon form of the paper's (A)FSMC (module docstring for the equations).

    Same interface as :class:`~pam_control.core.controllers.SlidingModeController`:
    ``step(y, y_ref_now, y_ref_next) -> u`` (deg in, kPa out; compute-then-commit), ``reset``,
    ``handover``, ``resync`` and the read-only ``e, s, p_hat, u, u_min, u_max, saturated,
    adaptive, D, model``.

    Parameters
    ----------
    a, b : sequence of float
        ARX model (Eq. 9) [-], [deg/kPa]; ``b[0] != 0``.
    dead_time, lag_tau : float
        Regulator dead time [s] (rounded to samples) and lag [s] (0: none).
    dt : float
        Sample time [s].
    k_sw, alpha, phi : float
        Reaching gain, surface coefficient, adaptation rate (Table 2 meaning). The update of
        Eq. 21 uses :math:`\varphi / h` with the loop's low-frequency delay
        :math:`h = 1 + d + \tau_v/T` samples (h = 1 in the paper's loop).
    adaptive : bool
        Fuzzy estimate on (RH-AFSMC) or :math:`\hat p = 0` (RH-SMC).
    horizon, moves : int
        H (samples after the dead time) and M (1 <= M <= H).
    move_penalty : float
        :math:`\rho` >= 0: weight :math:`\rho b_1^2` on each squared move.
    d_bound : float
        Box bound :math:`\bar D` [deg] on every consequent (``math.inf``: none).
    meas_noise, process_noise : float
        Steady-state Kalman filter on Eq. 9 in observer-canonical form: angle noise std
        :math:`\sigma_n` [deg] and equation-error std :math:`\sigma_w` [deg]; ``meas_noise = 0``
        turns the filter off (the measured angle is used as is).
    u_min, u_max : float
        Command limits [kPa].
    fuzzy : FuzzySystem, optional
        Memberships (default Eq. 37).
    d0 : sequence of float, optional
        Initial consequents [deg] (default zeros).
    bumpless_tau : float
        Decay time [s] of the hand-over bias.
    update_weights : {"previous", "current"}
        Weights in Eq. 21: :math:`W(s_{k-1})` (default; Lyapunov-safe, §9) or :math:`W(s_k)`.
    freeze_on_saturation : bool
        Skip the update while the last command was clipped and it would push further out.
    leak : float
        Leakage (sigma-modification) [1/s]: :math:`D \leftarrow (1 - \ell_D T) D` before each
        update (not while frozen); 0 is Eq. 21 without leakage.
    disturbance : {"output", "equation"}
        How :math:`p = \hat p + \delta` enters the prediction: a constant offset on every
        predicted output (default) or a constant equation error of Eq. 9 (propagated by the
        model's poles). Identical for H = 1 (the paper's case).

    Raises
    ------
    ValueError
        For any parameter outside its range (the message names it).
    """

    def __init__(
        self,
        *,
        a: Sequence[float] = TABLE1_A,
        b: Sequence[float] = TABLE1_B,
        dead_time: float = 0.0,
        lag_tau: float = 0.0,
        dt: float = DEFAULT_DT,
        k_sw: float = DEFAULT_K_SW_RH,
        alpha: float = DEFAULT_ALPHA,
        phi: float = DEFAULT_PHI_RH,
        adaptive: bool = True,
        horizon: int = DEFAULT_HORIZON,
        moves: int = DEFAULT_MOVES,
        move_penalty: float = DEFAULT_MOVE_PENALTY,
        d_bound: float = DEFAULT_D_BOUND,
        meas_noise: float = DEFAULT_MEAS_NOISE,
        process_noise: float = DEFAULT_PROCESS_NOISE,
        disturbance_noise: float = DEFAULT_DISTURBANCE_NOISE,
        u_min: float = DEFAULT_U_MIN,
        u_max: float = DEFAULT_U_MAX,
        fuzzy: FuzzySystem | None = None,
        d0: Sequence[float] | None = None,
        bumpless_tau: float = DEFAULT_BUMPLESS_TAU,
        update_weights: str = "previous",
        freeze_on_saturation: bool = True,
        disturbance: str = "output",
        estimate_weights: str = "current",
        leak: float = DEFAULT_LEAK,
        gain_memory: float = DEFAULT_GAIN_MEMORY,
        gain_min: float = DEFAULT_GAIN_MIN,
        gain_max: float = DEFAULT_GAIN_MAX,
        gain_rate: float = DEFAULT_GAIN_RATE,
    ) -> None:
        self._set_options(leak, dt, estimate_weights, disturbance, adaptive,
                          freeze_on_saturation, update_weights)
        self._set_model(a, b)
        self._set_gains(dt, dead_time, lag_tau, k_sw, alpha, phi, horizon, moves, move_penalty,
                        d_bound)
        self._set_filter(meas_noise, process_noise, disturbance_noise)
        self._set_limits(u_min, u_max, bumpless_tau)
        self._set_fuzzy(fuzzy, d0)
        self._tm = _timing(self._dead_time, self._lag_tau, self._dt)
        # Adaptation rate per sample of loop delay: h = 1 + d + tau_v/T (1 in the paper's loop).
        self._loop_delay = 1.0 + self._tm.d + self._lag_tau / self._dt
        self._phi_eff = self._phi / self._loop_delay
        self._c = 1.0 / (1.0 + self._k_sw)
        self._gain, self._bias_den = self._design()
        self._kf = self._kalman() if self._filter else ()
        self._nominal = (self._b, self._bp, self._gain, self._bias_den)
        self._gain_est = self._set_gain_estimate(gain_memory, gain_min, gain_max, gain_rate)
        self._gain_frozen = False
        self.reset()

    # ------------------------------------------------------------ validation
    def _set_options(self, leak: float, dt: float, estimate_weights: str, disturbance: str,
                     adaptive: bool, freeze_on_saturation: bool, update_weights: str) -> None:
        """Check and store the leakage and the law's switches (``__init__`` parameters)."""
        self._leak = _INFO["leak"].check(leak)
        if not self._leak * as_finite("dt", dt) < 1.0:
            raise ValueError(f"leak must be < 1/dt, got {self._leak!r} 1/s")
        self._keep = 1.0 - self._leak * as_finite("dt", dt)
        if estimate_weights not in ("current", "previous"):
            raise ValueError(
                f"estimate_weights must be 'current' or 'previous', got {estimate_weights!r}"
            )
        self._est_current = estimate_weights == "current"
        if disturbance not in ("output", "equation"):
            raise ValueError(f"disturbance must be 'output' or 'equation', got {disturbance!r}")
        self._output_dist = disturbance == "output"
        if not isinstance(adaptive, (bool, np.bool_)):
            raise ValueError(f"adaptive must be a bool, got {adaptive!r}")
        if not isinstance(freeze_on_saturation, (bool, np.bool_)):
            raise ValueError(f"freeze_on_saturation must be a bool, got {freeze_on_saturation!r}")
        if update_weights not in ("current", "previous"):
            raise ValueError(
                f"update_weights must be 'current' or 'previous', got {update_weights!r}"
            )
        self._adaptive = bool(adaptive)
        self._freeze = bool(freeze_on_saturation)
        self._lagged = update_weights == "previous"
        self._update_weights = update_weights

    def _set_model(self, a: Sequence[float], b: Sequence[float]) -> None:
        """Check and store the ARX model (Eq. 9); ``b[0]`` must be non-zero."""
        self._model = ArxModel(a, b)
        self._a = self._model.a
        self._b = self._model.b
        if self._b[0] == 0.0:
            raise ValueError("b[0] (b1) must be non-zero (allowed: b1 != 0), got 0.0")

    def _set_gains(self, dt: float, dead_time: float, lag_tau: float, k_sw: float, alpha: float,
                   phi: float, horizon: int, moves: int, move_penalty: float, d_bound: float
                   ) -> None:
        """Check and store timing, the law's gains, the horizon and the consequents' bound."""
        self._dt = _INFO["dt"].check(dt)
        self._dead_time = _INFO["dead_time"].check(dead_time)
        self._lag_tau = _INFO["lag_tau"].check(lag_tau)
        self._k_sw = _INFO["k_sw"].check(k_sw)
        self._alpha = _INFO["alpha"].check(alpha)
        self._phi = _INFO["phi"].check(phi) if self._adaptive else math.nan
        for name, val in (("horizon", horizon), ("moves", moves)):
            if isinstance(val, bool) or not isinstance(val, (int, np.integer)):
                raise ValueError(f"{name} must be an integer, got {val!r}")
            _INFO[name].check(val)
        self._h = int(horizon)
        self._mv = int(moves)
        if self._mv > self._h:
            raise ValueError(f"moves must be <= horizon ({self._h}), got {self._mv}")
        self._rho = _INFO["move_penalty"].check(move_penalty)
        self._d_bound = _INFO["d_bound"].check(d_bound)

    def _set_filter(self, meas_noise: float, process_noise: float, disturbance_noise: float
                    ) -> None:
        """Check and store the Kalman filter's noise levels (``meas_noise = 0``: no filter)."""
        self._sn = _INFO["meas_noise"].check(meas_noise)
        self._sw = _INFO["process_noise"].check(process_noise)
        self._sd = _INFO["disturbance_noise"].check(disturbance_noise)
        self._filter = self._sn > 0.0
        self._nstate = len(self._a)
        self._ap = self._a
        self._bp = (*self._b, *([0.0] * (len(self._a) - len(self._b))))
        if self._filter and (len(self._b) > len(self._a) or self._a[-1] == 0.0):
            raise ValueError(
                "meas_noise > 0 (Kalman filter) needs len(b) <= len(a) and a[-1] != 0 "
                f"(got a={self._a}, b={self._b}); set meas_noise=0"
            )

    def _set_limits(self, u_min: float, u_max: float, bumpless_tau: float) -> None:
        """Check and store the command limits [kPa] and the hand-over bias decay."""
        lo = _INFO["u_min"].check(u_min)
        hi = _INFO["u_max"].check(u_max)
        if not lo < hi:
            raise ValueError(
                f"u_min must be < u_max (allowed: u_min < u_max), got {lo!r} >= {hi!r}"
            )
        self._u_min, self._u_max = lo, hi
        self._bumpless_tau = _INFO["bumpless_tau"].check(bumpless_tau)
        self._bias_decay = math.exp(-self._dt / self._bumpless_tau)

    def _set_gain_estimate(self, memory: float, low: float, high: float, rate: float
                           ) -> InputGainEstimator | None:
        """Check the input-gain estimate's settings; return it, or None (``memory = 0``)."""
        memory = _INFO["gain_memory"].check(memory)
        low = _INFO["gain_min"].check(low)
        high = _INFO["gain_max"].check(high)
        rate = _INFO["gain_rate"].check(rate)
        if memory == 0.0:
            return None
        return InputGainEstimator(self._a, self._b, self._dt, memory, low, high, rate)

    def _apply_gain(self, theta: float) -> None:
        r"""Predict with the model's input part scaled by :math:`\theta`.

        :math:`G` and the move penalty :math:`\rho b_1^2` both scale with the input gain, so
        the first row of :math:`(G^T G + \rho b_1^2 I)^{-1} G^T` is the nominal one over
        :math:`\theta`, as is the hand-over bias's sensitivity.
        """
        b, bp, gain, den = self._nominal
        if theta == 1.0:
            self._b, self._bp, self._gain, self._bias_den = b, bp, gain, den
            return
        self._b = tuple(theta * x for x in b)
        self._bp = tuple(theta * x for x in bp)
        self._gain = tuple(k / theta for k in gain)
        self._bias_den = den / theta

    def freeze_gain_estimate(self) -> None:
        """Keep the input-gain estimate where it is (the robustness check's linearisation)."""
        self._gain_frozen = True

    def _set_fuzzy(self, fuzzy: FuzzySystem | None, d0: Sequence[float] | None) -> None:
        """Check and store the fuzzy system and the initial consequents (boxed by the bound)."""
        if fuzzy is not None and not isinstance(fuzzy, FuzzySystem):
            raise ValueError(f"fuzzy must be a FuzzySystem or None, got {fuzzy!r}")
        self._fuzzy = fuzzy if fuzzy is not None else FuzzySystem()
        nr = self._fuzzy.n_rules
        self._d0 = [0.0] * nr if d0 is None else list(as_finite_vector("d0", d0, length=nr))
        self._d0 = [min(max(x, -self._d_bound), self._d_bound) for x in self._d0]
        self._weights = self._fuzzy.weights_list

    # ---------------------------------------------------------------- design
    def _design(self) -> tuple[tuple[float, ...], float]:
        """First row K of the unconstrained RH solution; bias sensitivity of the move."""
        a, b, tm = self._a, self._b, self._tm
        n, m, d, h = len(a), len(b), self._tm.d, self._h
        steps = d + h
        zeros_y, zeros_v, zeros_u = [0.0] * n, [0.0] * m, [0.0] * (d + 1)
        step = [0.0, *predict_outputs(a, b, tm, zeros_y, zeros_v, zeros_u, 1.0, 0.0, steps)]
        # G[i, l]: response of s_{k+d+1+i} to a unit move at k+l (s = -(y + alpha y_prev)).
        g = np.zeros((h, self._mv))
        for i in range(h):
            j = d + 1 + i
            for col in range(self._mv):
                jj = j - col
                y1 = step[jj] if jj >= 0 else 0.0
                y0 = step[jj - 1] if jj - 1 >= 0 else 0.0
                g[i, col] = y1 + self._alpha * y0
        lam = self._rho * b[0] ** 2
        mat = g.T @ g + lam * np.eye(self._mv)
        gain_rows = np.linalg.solve(mat, g.T)
        k = tuple(float(x) for x in gain_rows[0])
        # Sensitivity of K^T (s0 - c^i s0_d) to a unit constant disturbance p.
        if self._output_dist:
            pr = [0.0] + [1.0] * steps
        else:
            pr = [0.0, *predict_outputs(a, b, tm, zeros_y, zeros_v, zeros_u, 0.0, 1.0, steps)]
        ps = [pr[j] + self._alpha * (pr[j - 1] if j >= 1 else 0.0) for j in range(steps + 1)]
        den = 0.0
        for i in range(h):
            den += k[i] * (-ps[d + 1 + i] + self._c ** (i + 1) * ps[d])
        return k, den


    def _kalman(self) -> tuple[float, ...]:
        r"""Return the steady-state Kalman gain of Eq. 9 in observer-canonical form.

        Observer-canonical form of Eq. 9 (N = max(n, m), coefficients padded with zeros):
        :math:`A_{i,1} = -a_i`, :math:`A_{i,i+1} = 1`, :math:`E = e_1` (the equation error
        adds to :math:`y_{k+1}`), :math:`Q = \sigma_w^2`, :math:`R = \sigma_n^2`.
        """
        nn = self._nstate
        a_m = np.zeros((nn, nn))
        for i in range(nn):
            a_m[i, 0] = -self._ap[i]
            if i + 1 < nn:
                a_m[i, i + 1] = 1.0
        if self._sd > 0.0:  # augment the equation-error disturbance (random walk)
            a_z = np.zeros((nn + 1, nn + 1))
            a_z[:nn, :nn] = a_m
            a_z[0, nn] = 1.0
            a_z[nn, nn] = 1.0
            a_m = a_z
            nn += 1
        q = np.zeros((nn, nn))
        q[0, 0] = self._sw**2
        if self._sd > 0.0:
            q[nn - 1, nn - 1] = self._sd**2
        r = self._sn**2
        p = q.copy()
        kf = np.zeros(nn)
        for _ in range(5000):
            s_in = p[0, 0] + r
            kf_new = p[:, 0] / s_in
            p_post = p - np.outer(kf_new, p[0, :])
            p = a_m @ p_post @ a_m.T + q
            if np.max(np.abs(kf_new - kf)) < 1e-13:
                kf = kf_new
                break
            kf = kf_new
        return tuple(float(x) for x in kf)

    def _observe(self, y: float) -> tuple[list[float], list[float], float]:
        """Kalman update: posterior state, equivalent output history, disturbance estimate."""
        nn, ap, bp = self._nstate, self._ap, self._bp
        vh = self._vh
        if not self._started:
            # state of a plant at rest at y with the (zero) input history
            ys0 = [y] * nn
            x_prior = self._state_from_history(ys0)
        else:
            xo = self._xh
            pv = self._dh + (0.0 if self._output_dist else self._p_prev + self._bias_used)
            x_prior = []
            for i in range(nn):
                xi = -ap[i] * xo[0] + bp[i] * vh[0] + (xo[i + 1] if i + 1 < nn else 0.0)
                x_prior.append(xi)
            x_prior[0] += pv
        innov = y - x_prior[0]
        kf = self._kf
        x_post = [xi + ki * innov for xi, ki in zip(x_prior, kf, strict=False)]
        d_post = self._dh + kf[-1] * innov if self._sd > 0.0 else 0.0
        return x_post, self._history_from_state(x_post), d_post

    def _state_from_history(self, ys: Sequence[float]) -> list[float]:
        r"""Canonical state from outputs ``ys[j]`` = :math:`y_{k-j}` and the v history.

        :math:`x_{i,k} = \sum_{l=i}^{N} (-a_l y_{k+i-1-l} + b_l v_{k+i-1-l})` for i >= 2,
        :math:`x_{1,k} = y_k`.
        """
        nn, ap, bp = self._nstate, self._ap, self._bp
        vv = [*self._vh, *([0.0] * nn)]
        x = [ys[0]]
        for i0 in range(1, nn):
            acc = 0.0
            for l0 in range(i0, nn):
                acc += -ap[l0] * ys[l0 - i0 + 1] + bp[l0] * vv[l0 - i0]
            x.append(acc)
        return x

    def _history_from_state(self, x: Sequence[float]) -> list[float]:
        r"""Return outputs (y_k, y'_{k-1}, ...) that reproduce state x in Eq. 9's recursion."""
        nn, ap, bp = self._nstate, self._ap, self._bp
        vv = [*self._vh, *([0.0] * nn)]
        ys = [x[0]] + [0.0] * (nn - 1)
        for i0 in range(nn - 1, 0, -1):
            acc = -x[i0]
            for l0 in range(i0, nn - 1):
                acc -= ap[l0] * ys[l0 - i0 + 1]
            for l0 in range(i0, nn):
                acc += bp[l0] * vv[l0 - i0]
            ys[nn - i0] = acc / ap[nn - 1]
        return ys

    # ----------------------------------------------------------------- state
    def reset(self) -> None:
        """Return to the initial state: no history, D = D0, zero bias, regulators at rest."""
        n, m, d = len(self._a), len(self._b), self._tm.d
        self._started = False
        self._preview: Sequence[float] | None = None
        self._yh = [0.0] * n  # (filtered) outputs y_{k-1} ... y_{k-n}
        self._vh = [0.0] * m  # effective inputs v_{k-1} ... v_{k-m}
        self._uh = [0.0] * (d + 1)  # commands u_{k-1} ... u_{k-d-1}
        self._e_prev = 0.0
        self._y_meas_prev = 0.0
        self._xh = [0.0] * n
        self._dh = 0.0
        self._bias_used = 0.0
        self._d = list(self._d0)
        self._w_prev: list[float] | None = None
        self._e = 0.0
        self._s = 0.0
        self._p_hat = 0.0
        self._p_prev = 0.0
        self._bias = 0.0
        self._u = 0.0
        self._u_unsat = 0.0
        self._match_pending = False
        if self._gain_est is not None:
            self._gain_est.reset()
            self._apply_gain(1.0)

    def handover(self, y_past: Sequence[float], e_prev: float, u_past: Sequence[float]) -> None:
        r"""Take over the loop from another controller without a jump in the command.

        Histories come from the loop record; the regulator model is re-run over the recorded
        commands (padded with the oldest one: a command held before the record started);
        :math:`D` restarts at :math:`D_0`. The next :meth:`step` picks a one-shot bias
        :math:`\delta` (a constant disturbance in the prediction) so that its move is zero,
        :math:`u_k = u_{k-1}`; :math:`\delta` then decays with ``bumpless_tau``.

        Parameters
        ----------
        y_past : sequence of float
            Measured outputs, newest first :math:`(y_{k-1}, y_{k-2}, \dots)` [deg].
        e_prev : float
            Last tracking error :math:`e_{k-1}` [deg].
        u_past : sequence of float
            Applied commands, newest first :math:`(u_{k-1}, \dots)` [kPa].
        """
        y_raw = list(as_finite_vector("y_past", y_past))
        u_raw = list(as_finite_vector("u_past", u_past))
        e_f = as_finite("e_prev", e_prev)
        n, m, d = len(self._a), len(self._b), self._tm.d
        kept = self._gain_est.state if self._gain_est is not None else None
        self.reset()
        if self._gain_est is not None and kept is not None:
            # the rig's gain is not the controller's: the estimate outlives a hand-over
            self._gain_est.state = kept
            self._apply_gain(kept.theta)
        yh = (y_raw + [y_raw[-1]] * n)[:n]
        # Replay the regulator model over the record, oldest first.
        depth = d + 1 + m + (int(math.ceil(5.0 * self._lag_tau / self._dt)) if self._tm.lag else 0)
        us = (u_raw + [u_raw[-1]] * depth)[:depth]  # newest first
        seq = list(reversed(us))  # oldest first
        v = seq[0]
        vs_old: list[float] = []
        for idx in range(len(seq)):
            ua = seq[idx - d] if idx - d >= 0 else seq[0]
            if self._tm.lag:
                ub = seq[idx - d - 1] if idx - d - 1 >= 0 else seq[0]
                v = self._tm.lam * v + self._tm.g * (ua + ub)
            else:
                v = ua
            vs_old.append(v)
        self._vh = list(reversed(vs_old))[:m]
        self._uh = us[: d + 1]
        self._yh = yh
        self._xh = self._state_from_history(yh)
        self._y_meas_prev = yh[0]
        self._e_prev = e_f
        self._e = e_f
        self._u = u_raw[0]
        self._u_unsat = u_raw[0]
        self._started = True
        self._match_pending = True

    def resync(self, y_prev: float, e_prev: float) -> None:
        r"""Put the last output and error back on the nominal grid (keeps D, bias, u).

        Parameters
        ----------
        y_prev : float
            :math:`y(t_k - T)` [deg]; the (filtered) output history is shifted by the same
            correction as a whole, so the joint's speed in it stays.
        e_prev : float
            :math:`y^*(t_k - T) - y(t_k - T)` [deg].
        """
        y_f = as_finite("y_prev", y_prev)
        e_f = as_finite("e_prev", e_prev)
        if not self._started:
            return
        if self._gain_est is not None:
            self._gain_est.restart()
        delta = y_f - self._y_meas_prev
        if not self._filter:
            self._yh = [y + delta for y in self._yh]
            self._e_prev = e_f
        else:
            # every output of the state's history moves by delta: its speed stays (a shift of
            # the newest output alone is a jump of delta/T in the joint's speed)
            ap, nn = self._ap, self._nstate
            self._xh = [self._xh[0] + delta, *(
                xi - delta * sum(ap[i:nn]) for i, xi in enumerate(self._xh[1:], start=1))]
            self._e_prev = self._e_prev - delta
        self._y_meas_prev = y_f

    def coast(self, missed: int, y_ref_prev: float) -> bool:
        r"""Advance the observer over ``missed`` samples that never arrived (keeps D, bias).

        The valves held the last command meanwhile: the Kalman filter predicts the state
        through those samples with it (no measurement), the command history records it, and
        the next :meth:`step` corrects the prediction with its measurement as usual. A
        :meth:`resync` instead would move only the newest output to an angle interpolated over
        the whole gap, which the filter reads as a jump in the joint's speed (a gap of three
        samples at 60 deg/s turned into a 20 kPa step of the command on the rig).

        Parameters
        ----------
        missed : int
            Samples missed between the last step and the next one (>= 1).
        y_ref_prev : float
            :math:`y^*(t_k - T)` [deg], for the error of the sample before the next one.

        Returns
        -------
        bool
            False (nothing changed) without the filter or before the first step: resynchronise
            instead.
        """
        y_r = as_finite("y_ref_prev", y_ref_prev)
        if not (self._filter and self._started) or missed < 1:
            return False
        if self._gain_est is not None:
            self._gain_est.restart()
        nn, ap, bp = self._nstate, self._ap, self._bp
        pv = self._dh + (0.0 if self._output_dist else self._p_prev + self._bias_used)
        u = self._uh[0]
        for _ in range(int(missed)):
            xo = self._xh
            x = [-ap[i] * xo[0] + bp[i] * self._vh[0] + (xo[i + 1] if i + 1 < nn else 0.0)
                 for i in range(nn)]
            x[0] += pv
            v = self._effective_input(u)
            self._xh = x
            self._vh = [v, *self._vh[:-1]]
            self._uh = [u, *self._uh[:-1]]
            self._bias *= self._bias_decay
        self._y_meas_prev = self._xh[0]
        self._e_prev = y_r - self._xh[0]
        return True

    # ------------------------------------------------------------------ step
    @property
    def preview_steps(self) -> int:
        r"""Samples ahead n = d + H the step uses, :math:`y^*_{k+1} \dots y^*_{k+n}`."""
        return self._tm.d + self._h

    def set_preview(self, refs: Sequence[float] | None) -> None:
        r"""Give the next :meth:`step` the reference ahead: ``refs[j]`` = :math:`y^*(t_k + jT)`.

        j = 0 … :attr:`preview_steps` [deg] (``refs[0]``, ``refs[1]`` are the step's
        ``y_ref_now``, ``y_ref_next``). Used by that step only; None, too short or not finite:
        the step extrapolates linearly from ``y_ref_now``, ``y_ref_next``. With H = 1 and no
        dead time it changes nothing (the paper's law sees :math:`y^*_{k+1}` only).
        """
        n = self._tm.d + self._h
        if refs is None or len(refs) <= n or not all(math.isfinite(r) for r in refs[: n + 1]):
            self._preview = None
        else:
            self._preview = refs

    def step(self, y: float, y_ref_now: float, y_ref_next: float) -> float:
        r"""One control period: measure :math:`y_k` [deg], return the applied :math:`u_k` [kPa].

        With the input-gain estimate on, it is updated from :math:`y_k` first and the step
        predicts with it (:mod:`pam_control.core.gain_estimate`).

        Raises
        ------
        NonFiniteMeasurementError
            If an input is NaN or infinite, or the command would not be finite (state
            unchanged).
        """
        if not (math.isfinite(y) and math.isfinite(y_ref_now) and math.isfinite(y_ref_next)):
            _check_inputs(y, y_ref_now, y_ref_next)
        est = self._gain_est
        if est is None:
            return self._step(y, y_ref_now, y_ref_next)
        proposal: GainState | None = None
        if self._started and not self._gain_frozen:
            proposal = est.propose(y, self._vh)
        if proposal is not None:
            self._apply_gain(proposal.theta)
        try:
            u = self._step(y, y_ref_now, y_ref_next)
        except NonFiniteMeasurementError:
            self._apply_gain(est.theta)
            raise
        est.commit(proposal, y)
        return u

    def _step(self, y: float, y_ref_now: float, y_ref_next: float) -> float:
        """:meth:`step` with the model's current input gain (inputs checked)."""
        if self._started:
            yh = self._yh
            e_prev = self._e_prev
        else:
            yh = [y] * len(self._a)
            e_prev = 0.0
        # 1. observer (steady-state Kalman filter, observer-canonical state of Eq. 9)
        y_f, ys, xh, d_dist = self._estimate(y, yh)
        # 2. surface, adaptation, estimate
        e = y_ref_now - y_f
        s = e + self._alpha * e_prev
        w, d_new, p_hat = self._adapt(s)
        bias = self._bias
        # 3. free response of the sliding variable; 4. the first move
        pred = self._free_response(ys, d_dist, p_hat, bias)
        preview, self._preview = self._preview, None
        du = self._move(pred, y_f, e, s, y_ref_now, y_ref_next - y_ref_now, preview)
        if self._match_pending and self._bias_den != 0.0:
            bias -= du / self._bias_den
            du = 0.0
        u_raw = self._uh[0] + du
        if not math.isfinite(u_raw):
            raise NonFiniteMeasurementError(
                f"command is not finite (u = {u_raw!r}) for y={y!r}, "
                f"y_ref_now={y_ref_now!r}, y_ref_next={y_ref_next!r}"
            )
        u = self._u_max if u_raw > self._u_max else (self._u_min if u_raw < self._u_min else u_raw)
        v = self._effective_input(u)
        # commit (nothing above changed the state)
        self._started = True
        self._match_pending = False
        self._yh = [y_f, *yh[:-1]]
        if xh is not None:
            self._xh = xh
            self._dh = d_dist
        self._y_meas_prev = y
        self._vh = [v, *self._vh[:-1]]
        self._uh = [u, *self._uh[:-1]]
        self._e_prev = e
        self._e = y_ref_now - y
        self._s = s
        self._d = d_new
        if w is not None:
            self._w_prev = w
        self._p_hat = p_hat
        self._p_prev = p_hat
        self._bias_used = bias
        self._bias = bias * self._bias_decay
        self._u_unsat = u_raw
        self._u = u
        return u

    def _estimate(self, y: float, yh: list[float]
                  ) -> tuple[float, list[float], list[float] | None, float]:
        """Step 1: (filtered y_k, output history, posterior state or None, disturbance)."""
        if not self._filter:
            return y, [y, *yh[: len(self._a) - 1]], None, 0.0
        xh, ys, d_dist = self._observe(y)
        return ys[0], ys, xh, d_dist

    def _adapt(self, s: float) -> tuple[list[float] | None, list[float], float]:
        r"""Step 2: weights :math:`W(s_k)` (None for RH-SMC), :math:`D_k`, :math:`\hat p_k`."""
        if not self._adaptive:
            return None, self._d, 0.0
        w = self._weights(s)
        if self._freeze and (
            (s > 0.0 and self._u_unsat > self._u) or (s < 0.0 and self._u_unsat < self._u)
        ):
            d_new = self._d
        else:
            wu = self._w_prev if self._lagged else w
            if wu is None:
                d_new = self._d
            else:
                k = self._phi_eff * s
                bound = self._d_bound
                d_new = [
                    min(max(self._keep * di - k * wi, -bound), bound)
                    for di, wi in zip(self._d, wu, strict=True)
                ]
        p_hat = 0.0
        for di, wi in zip(d_new, w, strict=True):
            p_hat += di * wi
        return w, d_new, p_hat

    def _free_response(self, ys: list[float], d_dist: float, p_hat: float, bias: float
                       ) -> list[float]:
        """Step 3: predicted outputs y_{k+1..k+d+H} [deg] with the commands held at u_{k-1}."""
        a, b, tm = self._a, self._b, self._tm
        steps = tm.d + self._h
        u_hold = self._uh[0]
        if self._output_dist:
            pred = predict_outputs(a, b, tm, ys, self._vh, self._uh, u_hold, d_dist, steps)
            p_tot = p_hat + bias
            return [x + p_tot for x in pred]
        return predict_outputs(a, b, tm, ys, self._vh, self._uh, u_hold,
                               d_dist + p_hat + bias, steps)

    def _move(self, pred: list[float], y_f: float, e: float, s: float, y_ref_now: float,
              dr: float, preview: Sequence[float] | None = None) -> float:
        r"""Step 4: the first move :math:`K^T(\hat s^0 - c\,\hat s^0_{k+d})` [kPa].

        References :math:`y^*_{k+j}` from ``preview`` if given, else the linear extrapolation.
        """
        d, alpha, c = self._tm.d, self._alpha, self._c
        ref = preview if preview is not None else [y_ref_now + j * dr
                                                   for j in range(d + self._h + 1)]
        # s0_{k+j}, j = d .. d+h
        if d == 0:
            s_d = s
            e_last = e
        else:
            e_dm1 = ref[d - 1] - (pred[d - 2] if d >= 2 else y_f)
            e_last = ref[d] - pred[d - 1]
            s_d = e_last + alpha * e_dm1
        du = 0.0
        ci = 1.0
        gain = self._gain
        for i in range(self._h):
            j = d + 1 + i
            e_j = ref[j] - pred[j - 1]
            ci *= c
            du += gain[i] * (e_j + alpha * e_last - ci * s_d)
            e_last = e_j
        return du

    def _effective_input(self, u: float) -> float:
        """Effective input v_k of the applied command (dead time, regulator lag) [kPa]."""
        tm, d = self._tm, self._tm.d
        ua = u if d == 0 else self._uh[d - 1]
        if tm.lag:
            return tm.lam * self._vh[0] + tm.g * (ua + self._uh[d])
        return ua

    # ------------------------------------------------------------ read-only
    @property
    def adaptive(self) -> bool:
        """True for RH-AFSMC, False for RH-SMC."""
        return self._adaptive

    @property
    def model(self) -> ArxModel:
        """The ARX model (Eq. 9) used for prediction."""
        return self._model

    @property
    def dead_time_samples(self) -> int:
        """Dead time d of the prediction model [samples]."""
        return self._tm.d

    @property
    def lag_tau(self) -> float:
        """Regulator lag of the prediction model [s]."""
        return self._lag_tau

    @property
    def dt(self) -> float:
        """Sample time [s]."""
        return self._dt

    @property
    def k_sw(self) -> float:
        """Reaching-law gain [-]."""
        return self._k_sw

    @property
    def alpha(self) -> float:
        """Surface coefficient [-]."""
        return self._alpha

    @property
    def phi(self) -> float:
        """Adaptation rate [-] (NaN for RH-SMC)."""
        return self._phi

    @property
    def horizon(self) -> int:
        """H [samples]."""
        return self._h

    @property
    def moves(self) -> int:
        """M [samples]."""
        return self._mv

    @property
    def move_penalty(self) -> float:
        r""":math:`\rho` [-]."""
        return self._rho

    @property
    def d_bound(self) -> float:
        """Box bound on each consequent [deg]."""
        return self._d_bound

    @property
    def meas_noise(self) -> float:
        """Kalman filter angle-noise std [deg] (0: no filter)."""
        return self._sn

    @property
    def process_noise(self) -> float:
        """Kalman filter equation-error std [deg]."""
        return self._sw

    @property
    def kalman_gain(self) -> np.ndarray:
        """Steady-state Kalman gain (observer-canonical state), empty without a filter."""
        return np.array(self._kf)

    @property
    def update_weights(self) -> str:
        """``"previous"`` or ``"current"``."""
        return self._update_weights

    @property
    def gain(self) -> np.ndarray:
        """The gain row K (one entry per horizon sample) [kPa/deg], at the gain estimate."""
        return np.array(self._gain)

    @property
    def gain_estimate(self) -> float:
        r""":math:`\theta`: the plant's input gain over the model's [-] (1 when off)."""
        return self._gain_est.theta if self._gain_est is not None else 1.0

    @property
    def fuzzy(self) -> FuzzySystem:
        """The fuzzy system."""
        return self._fuzzy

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
        """Last measured tracking error :math:`y^*_k - y_k` [deg]."""
        return self._e

    @property
    def s(self) -> float:
        """Last sliding variable [deg] (on the filtered angle when filtering)."""
        return self._s

    @property
    def p_hat(self) -> float:
        r"""Last fuzzy estimate :math:`\hat p_k` [deg] (0 for RH-SMC)."""
        return self._p_hat

    @property
    def bias(self) -> float:
        """Hand-over bias the next step will use [deg]."""
        return self._bias

    @property
    def D(self) -> np.ndarray:
        """Copy of the consequents :math:`D_k` [deg]."""
        return np.array(self._d, dtype=float)

    @property
    def u(self) -> float:
        """Last applied command [kPa]."""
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
        kind = "RH-AFSMC" if self._adaptive else "RH-SMC"
        return (
            f"RecedingHorizonSMC({kind}, d={self._tm.d} samples, lag_tau={self._lag_tau} s, "
            f"H={self._h}, M={self._mv}, rho={self._rho}, k_sw={self._k_sw}, "
            f"meas_noise={self._sn})"
        )


def make_rh_afsmc(**kw: Any) -> RecedingHorizonSMC:
    """Receding-horizon AFSMC (adaptive; not the paper's law) with this module's defaults."""
    if "adaptive" in kw:
        raise ValueError("make_rh_afsmc() does not take 'adaptive' (it is always True)")
    return RecedingHorizonSMC(adaptive=True, **kw)


def make_rh_smc(**kw: Any) -> RecedingHorizonSMC:
    """Receding-horizon SMC (not the paper's law): no adaptation; ``phi`` is ignored.

    ``p_hat = 0`` and the identified gain as is (``gain_memory`` 0 unless given).
    """
    if "adaptive" in kw:
        raise ValueError("make_rh_smc() does not take 'adaptive' (it is always False)")
    kw.pop("phi", None)
    kw.setdefault("gain_memory", 0.0)
    return RecedingHorizonSMC(adaptive=False, **kw)
