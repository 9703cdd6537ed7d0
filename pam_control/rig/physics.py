r"""Continuous-time physics of the antagonistic PAM joint (Eqs. 2-8) and its simulator.

The plant of the paper in continuous time, SI units throughout (rad, rad/s, Pa, N, m, kg):

* two Reynolds-model muscles (Eqs. 2-3) acting on a pulley of radius :math:`r` and inertia
  :math:`J` (Eqs. 4-6), with direction-dependent damping, optional braid-friction hysteresis
  and tension-only (slack) muscles;
* joint end stops (stiff one-sided spring-dampers beyond :math:`\pm\theta_{lim}`);
* an optional point-mass load on an arm (inertia and gravity torque);
* two proportional pressure regulators (set-pressure clamp, optional setpoint backlash,
  dead time, first-order lag) with outlet pressure sensors;
* a potentiometer read by a 12-bit ADC (range, offset, Gaussian noise, quantisation).

The dynamics are the pure function :func:`dynamics` of an explicit state vector
``x = (theta, omega, p1, p2, z1, z2)`` and input ``u = (s1, s2)`` (the regulator targets in
effect), in the style of python-control's ``nlsys``. :class:`RigModel` integrates them with a
fixed-step classical RK4 in equal sub-steps of at most ``params.max_substep`` that end exactly
on every event time (setpoint application, sample), so events happen when they are stamped.
The model is documented in ``msg_docs/rig_model.md``.
"""

from __future__ import annotations

import dataclasses
import math
import random
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass

from pam_control.core.units import DEG_PER_RAD, KPA_PER_PA, P0_PA

STATE_NAMES: tuple[str, ...] = ("theta", "omega", "p1", "p2", "z1", "z2")
"""Names of the state vector entries (rad, rad/s, Pa, Pa, -, -)."""

INPUT_NAMES: tuple[str, ...] = ("s1", "s2")
"""Names of the input vector entries: regulator targets in effect (Pa)."""

# Rig design targets: continuous equivalent of Table 1 (architecture brief), see linearise().
TARGET_C1: float = 1015.5
"""Target :math:`c_1` of Eq. 8 [deg/(s^2 kPa)]."""
TARGET_C2: float = 4.756
"""Target :math:`c_2` of Eq. 8 [1/s]."""
TARGET_C3: float = 1706.0
"""Target :math:`c_3` of Eq. 8 [1/s^2]."""

Rhs = Callable[[float, float, float, float, float, float, float, float], tuple[float, ...]]


@dataclass(frozen=True)
class RigParams:
    r"""Every physical parameter of the simulated rig, SI units.

    Defaults are the ``paper`` preset: Table 1 linearised at :math:`P_0` (see
    ``msg_docs/rig_model.md`` for the source or reasoning behind each value). Muscle 1 has
    :math:`P_1 = P_0 + \Delta P` and contracts as :math:`\theta` grows:
    :math:`x_1 = x_0 + r\theta`, :math:`x_2 = x_0 - r\theta` (Eq. 6), so :math:`\Delta P > 0`
    turns :math:`\theta` positive.

    Attributes
    ----------
    pulley_radius : float
        :math:`r` [m] (Eqs. 4, 6).
    inertia : float
        :math:`J` of pulley and unloaded link about the joint [kg m^2] (Eq. 4).
    muscle_length : float
        Nominal muscle length [m] (paper: 0.40 m); contraction above ``max_contraction`` of it
        or below zero is outside the Reynolds fit and flagged in :meth:`RigModel.true_state`.
    muscle_diameter : float
        Nominal muscle diameter [m] (paper: 23 mm); documentation only.
    max_contraction : float
        Maximum contraction ratio [-] (DMSP-like: 0.25).
    x0 : float
        :math:`x_0`, contraction of both muscles at :math:`\theta = 0` [m] (Eq. 6).
    f0, f1 : float
        Contractile element :math:`F(P) = F_0 + F_1 P` [N], [N/Pa] (Eq. 3).
    k0, k1 : float
        Spring element :math:`K(P) = K_0 + K_1 P` [N/m], [N/(m Pa)] (Eq. 3).
    b0_contract, b1_contract : float
        Damping while contracting (inflating side, :math:`\dot x > 0`),
        :math:`B = B_{0j} + B_{1j} P` [N s/m], [N s/(m Pa)] (Eq. 3, j = 1).
    b0_extend, b1_extend : float
        Damping while extending (deflating side, :math:`\dot x \le 0`) (Eq. 3, j = 2).
    p0 : float
        :math:`P_0`, rest pressure of both muscles [Pa] (Eq. 1).
    slack_muscles : bool
        Muscles only pull: a negative Eq. 5 force is replaced by zero.
    muscle_hysteresis : float
        :math:`H_1` [N/Pa]: braid-friction force :math:`-H_1 P z` with a Dahl state
        :math:`\dot z = (\dot x - z|\dot x|)/x_h` per muscle (0 disables).
    muscle_hysteresis_length : float
        :math:`x_h`, Dahl pre-sliding displacement [m].
    theta_limit : float
        End stops at :math:`\pm\theta_{lim}` [rad].
    stop_stiffness : float
        End-stop spring [N m/rad].
    stop_damping : float
        End-stop damper [N m s/rad]; the stop only pushes, never pulls.
    load_mass : float
        Point mass :math:`m` of the load [kg] (0: no load).
    load_arm : float
        Distance :math:`L` of the load from the joint axis [m].
    load_arm_angle : float
        Angle :math:`\varphi` of the load arm from hanging straight down at :math:`\theta = 0`
        [rad]; the gravity torque is :math:`-m g L \sin(\theta + \varphi)`.
    gravity : float
        :math:`g` [m/s^2].
    valve_tau : float
        First-order lag of each regulator [s] (0: ideal).
    valve_dead_time : float
        Dead time of each regulator [s] (0: none).
    valve_p_min, valve_p_max : float
        Set-pressure range [Pa] (ITV-2030: 0.005-0.9 MPa); setpoints are clamped into it.
    valve_backlash : float
        Width of the setpoint backlash (valve hysteresis) [Pa] (0 disables).
    pressure_sensor_noise : float
        Standard deviation of the outlet pressure sensors [Pa].
    pot_range : float
        Electrical range of the potentiometer mapped onto the full ADC scale [rad].
    adc_bits : int
        ADC resolution [bit].
    adc_offset_counts : int
        Counts at :math:`\theta = 0`.
    adc_direction : int
        +1 or -1: sign of counts per positive angle.
    adc_noise_counts : float
        Standard deviation of the Gaussian angle noise before quantisation [counts].
    max_substep : float
        Largest RK4 sub-step [s], at most 1 ms.
    """

    pulley_radius: float = 0.030
    inertia: float = 5.2755e-3
    muscle_length: float = 0.400
    muscle_diameter: float = 0.023
    max_contraction: float = 0.25
    x0: float = 0.037665
    f0: float = 0.0
    f1: float = 2.5e-3
    k0: float = 0.0
    k1: float = 0.025
    b0_contract: float = 18.086
    b1_contract: float = 0.0
    b0_extend: float = 4.8958
    b1_extend: float = 2.4479e-5
    p0: float = P0_PA
    slack_muscles: bool = True
    muscle_hysteresis: float = 0.0
    muscle_hysteresis_length: float = 1.0e-3
    theta_limit: float = 1.0471975511965976
    stop_stiffness: float = 2000.0
    stop_damping: float = 5.0
    load_mass: float = 0.0
    load_arm: float = 0.030
    load_arm_angle: float = 1.5707963267948966
    gravity: float = 9.81
    valve_tau: float = 0.0
    valve_dead_time: float = 0.0
    valve_p_min: float = 5.0e3
    valve_p_max: float = 9.0e5
    valve_backlash: float = 0.0
    pressure_sensor_noise: float = 0.0
    pot_range: float = 4.71238898038469
    adc_bits: int = 12
    adc_offset_counts: int = 2048
    adc_direction: int = 1
    adc_noise_counts: float = 0.76
    max_substep: float = 1.0e-3

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            if f.type in ("bool", bool):
                if not isinstance(value, bool):
                    raise ValueError(f"{f.name} must be a bool, got {value!r}")
            elif f.type in ("int", int):
                if isinstance(value, bool) or not isinstance(value, int):
                    raise ValueError(f"{f.name} must be an int, got {value!r}")
            else:
                if isinstance(value, bool) or not isinstance(value, (int, float)):
                    raise ValueError(f"{f.name} must be a real number, got {value!r}")
                if not math.isfinite(value):
                    raise ValueError(f"{f.name} must be finite, got {value!r}")
        positive = ("pulley_radius", "inertia", "muscle_length", "muscle_diameter",
                    "max_contraction", "muscle_hysteresis_length", "theta_limit", "gravity",
                    "valve_p_max", "pot_range", "max_substep", "p0")
        non_negative = ("f1", "k0", "k1", "b0_contract", "b1_contract", "b0_extend",
                        "b1_extend", "muscle_hysteresis", "stop_stiffness", "stop_damping",
                        "load_mass", "load_arm", "valve_tau", "valve_dead_time", "valve_p_min",
                        "valve_backlash", "pressure_sensor_noise", "adc_noise_counts")
        for name in positive:
            if getattr(self, name) <= 0.0:
                raise ValueError(f"{name} must be > 0, got {getattr(self, name)!r}")
        for name in non_negative:
            if getattr(self, name) < 0.0:
                raise ValueError(f"{name} must be >= 0, got {getattr(self, name)!r}")
        _check_range("max_contraction", self.max_contraction, 0.0, 0.5)
        _check_range("max_substep", self.max_substep, 0.0, 1.0e-3)
        _check_range("theta_limit", self.theta_limit, 0.0, math.pi)
        _check_range("x0", self.x0, 0.0, self.max_contraction * self.muscle_length)
        _check_range("valve_p_min", self.valve_p_min, 0.0, self.valve_p_max)
        _check_range("p0", self.p0, self.valve_p_min, self.valve_p_max)
        _check_range("adc_bits", self.adc_bits, 1, 24)
        _check_range("adc_offset_counts", self.adc_offset_counts, 0, (1 << self.adc_bits) - 1)
        if self.adc_direction not in (1, -1):
            raise ValueError(f"adc_direction must be +1 or -1, got {self.adc_direction!r}")
        if self.pot_range > 2.0 * math.pi:
            raise ValueError(f"pot_range must be <= 2 pi rad, got {self.pot_range!r}")

    @property
    def adc_full_scale(self) -> int:
        """Number of ADC counts, :math:`2^{bits}`."""
        return 1 << self.adc_bits

    @property
    def rad_per_count(self) -> float:
        """Angle per ADC count [rad]: ``pot_range / 2**adc_bits``."""
        return self.pot_range / self.adc_full_scale

    def replace(self, **changes: object) -> RigParams:
        """Return a copy with ``changes`` applied (validated again)."""
        return dataclasses.replace(self, **changes)  # type: ignore[arg-type]


def _check_range(name: str, value: float, lo: float, hi: float) -> None:
    if not lo <= value <= hi:
        raise ValueError(f"{name} must be in [{lo}, {hi}], got {value!r}")


@dataclass(frozen=True)
class LinearisedRig:
    r"""Coefficients of Eq. 8 for the rig linearised at :math:`P_0`, ideal regulators.

    :math:`c_1 \Delta P = \ddot\theta + c_2 \dot\theta + c_3 \theta`, with
    :math:`\theta` in degrees and :math:`\Delta P` in kPa (the units of Table 1).

    Attributes
    ----------
    c1 : float
        :math:`2(F_1 - K_1 x_0) r / J_{tot}` [deg/(s^2 kPa)].
    c2 : float
        :math:`[B_{0e} + B_{0f} + (B_{1e} + B_{1f}) P_0] r^2 / J_{tot}` [1/s].
    c3 : float
        :math:`[2(K_0 + K_1 P_0) r^2 + m g L \cos\varphi] / J_{tot}` [1/s^2].
    """

    c1: float
    c2: float
    c3: float

    @property
    def natural_frequency(self) -> float:
        r""":math:`\omega_n = \sqrt{c_3}` [rad/s]."""
        return math.sqrt(self.c3)

    @property
    def damping_ratio(self) -> float:
        r""":math:`\zeta = c_2 / (2 \omega_n)` [-]."""
        return self.c2 / (2.0 * math.sqrt(self.c3))

    @property
    def dc_gain(self) -> float:
        """:math:`c_1 / c_3` [deg/kPa]."""
        return self.c1 / self.c3


def total_inertia(params: RigParams) -> float:
    """Inertia about the joint including the load, :math:`J + m L^2` [kg m^2]."""
    return params.inertia + params.load_mass * params.load_arm**2


def linearise(params: RigParams) -> LinearisedRig:
    r"""Linearise the rig at :math:`\theta = 0`, :math:`P_{1,2} = P_0` (Eqs. 7-8).

    The damping sum is the same for either direction of motion at equal pressures
    (one muscle contracts while the other extends). The load adds :math:`m L^2` to the inertia
    and its gravity torque's slope :math:`m g L \cos\varphi` to the stiffness; linearising
    about :math:`\theta = 0` ignores its constant part (the equilibrium shift).

    Parameters
    ----------
    params : RigParams
        The rig.

    Returns
    -------
    LinearisedRig
        :math:`c_1` [deg/(s^2 kPa)], :math:`c_2` [1/s], :math:`c_3` [1/s^2].
    """
    p = params
    j_tot = total_inertia(p)
    r = p.pulley_radius
    gain_si = 2.0 * (p.f1 - p.k1 * p.x0) * r / j_tot  # rad/(s^2 Pa)
    damping = p.b0_contract + p.b0_extend + (p.b1_contract + p.b1_extend) * p.p0
    stiffness = 2.0 * (p.k0 + p.k1 * p.p0) * r * r
    gravity_slope = p.load_mass * p.gravity * p.load_arm * math.cos(p.load_arm_angle)
    return LinearisedRig(
        c1=gain_si * DEG_PER_RAD / KPA_PER_PA,
        c2=damping * r * r / j_tot,
        c3=(stiffness + gravity_slope) / j_tot,
    )


def make_rhs(params: RigParams) -> Rhs:
    r"""Build the right-hand side :math:`\dot x = f(x, u)` with the parameters bound as locals.

    The returned function takes the six states and two inputs as plain floats and returns
    the six derivatives (see :func:`dynamics`); it uses only ``math``-free float arithmetic
    plus one ``sin`` so that the RK4 inner loop stays cheap.

    Parameters
    ----------
    params : RigParams
        The rig.

    Returns
    -------
    Callable
        ``rhs(theta, omega, p1, p2, z1, z2, s1, s2) -> (dtheta, domega, dp1, dp2, dz1, dz2)``.
    """
    r = params.pulley_radius
    x0 = params.x0
    f0, f1, k0, k1 = params.f0, params.f1, params.k0, params.k1
    b0c, b1c = params.b0_contract, params.b1_contract
    b0x, b1x = params.b0_extend, params.b1_extend
    slack = params.slack_muscles
    hyst = params.muscle_hysteresis
    inv_xh = 1.0 / params.muscle_hysteresis_length
    lim = params.theta_limit
    k_stop, c_stop = params.stop_stiffness, params.stop_damping
    inv_j = 1.0 / total_inertia(params)
    mgl = params.load_mass * params.gravity * params.load_arm
    phi = params.load_arm_angle
    tau = params.valve_tau
    inv_tau = 1.0 / tau if tau > 0.0 else 0.0
    sin = math.sin

    def rhs(
        th: float, om: float, p1: float, p2: float, z1: float, z2: float, s1: float, s2: float
    ) -> tuple[float, float, float, float, float, float]:
        v1 = r * om  # contraction speed of muscle 1; muscle 2 moves at -v1
        if v1 > 0.0:
            bm1 = b0c + b1c * p1
            bm2 = b0x + b1x * p2
            av = v1
        else:
            bm1 = b0x + b1x * p1
            bm2 = b0c + b1c * p2
            av = -v1
        rth = r * th
        # Eq. 5 with x_{1,2} = x0 +/- r theta (Eq. 6) and the braid-friction term.
        fm1 = f0 + f1 * p1 - (k0 + k1 * p1) * (x0 + rth) - bm1 * v1 - hyst * p1 * z1
        fm2 = f0 + f1 * p2 - (k0 + k1 * p2) * (x0 - rth) + bm2 * v1 - hyst * p2 * z2
        if slack:
            if fm1 < 0.0:
                fm1 = 0.0
            if fm2 < 0.0:
                fm2 = 0.0
        torque = r * (fm1 - fm2)  # Eq. 4
        if mgl != 0.0:
            torque -= mgl * sin(th + phi)
        if th > lim:
            t_stop = -k_stop * (th - lim) - c_stop * om
            if t_stop < 0.0:
                torque += t_stop
        elif th < -lim:
            t_stop = -k_stop * (th + lim) - c_stop * om
            if t_stop > 0.0:
                torque += t_stop
        if inv_tau:
            dp1 = (s1 - p1) * inv_tau
            dp2 = (s2 - p2) * inv_tau
        else:
            dp1 = dp2 = 0.0
        dz1 = (v1 - z1 * av) * inv_xh
        dz2 = (-v1 - z2 * av) * inv_xh
        return om, torque * inv_j, dp1, dp2, dz1, dz2

    return rhs


def dynamics(
    t: float, x: Sequence[float], u: Sequence[float], params: RigParams
) -> tuple[float, ...]:
    r"""Continuous-time rig dynamics :math:`\dot x = f(t, x, u, p)` (Eqs. 2-6 and 4).

    .. math::

        J_{tot}\ddot\theta = r (F^{PAM}_1 - F^{PAM}_2) - m g L \sin(\theta + \varphi)
        + \tau_{stop}

        F^{PAM}_i = F(P_i) - B_{ij}(P_i)\dot x_i - K(P_i) x_i - H_1 P_i z_i,
        \quad x_{1,2} = x_0 \pm r\theta

        \dot P_i = (s_i - P_i)/\tau_v, \qquad
        \dot z_i = (\dot x_i - z_i |\dot x_i|)/x_h

    Parameters
    ----------
    t : float
        Time [s] (the system is time-invariant; kept for the ``f(t, x, u, params)`` form).
    x : sequence of float
        State ``(theta [rad], omega [rad/s], p1 [Pa], p2 [Pa], z1, z2)``.
    u : sequence of float
        Regulator targets in effect ``(s1, s2)`` [Pa]; with ``valve_tau = 0`` the pressures
        are set by the model directly and their derivatives are zero.
    params : RigParams
        The rig.

    Returns
    -------
    tuple of float
        :math:`\dot x`, same order as ``x``.
    """
    del t
    return make_rhs(params)(*x, *u)


class RigModel:
    """The simulated rig stepping in simulated time ``t`` [s].

    Events take effect at the model's current time: call :meth:`advance_to` first, then
    :meth:`set_valve_setpoints` or :meth:`sample_adc`. A setpoint passes the set-pressure
    clamp, then waits ``valve_dead_time`` in a FIFO, then passes the backlash and becomes the
    regulator target; :meth:`advance_to` stops exactly at each such time.

    Parameters
    ----------
    params : RigParams
        The rig.
    seed : int
        Seed of the noise generators (angle noise and pressure sensor noise use separate
        streams, so reading one never changes the other's sequence).
    """

    def __init__(self, params: RigParams, seed: int = 0) -> None:
        if not isinstance(params, RigParams):
            raise TypeError(f"params must be a RigParams, got {type(params).__name__}")
        self._params = params
        self._adc_rng = random.Random()
        self._pressure_rng = random.Random()
        self.reseed(seed)
        self._rhs = make_rhs(params)
        self.t = 0.0
        self.clamped_setpoints = 0
        """Number of setpoint values that were outside the set-pressure range."""
        self.reset()

    def reseed(self, seed: int) -> None:
        """Restart both noise streams (angle, pressure sensors) from ``seed``."""
        self._seed = int(seed)
        self._adc_rng.seed(self._seed)
        self._pressure_rng.seed(self._seed + 0x9E3779B9)

    @property
    def params(self) -> RigParams:
        """The rig's parameters (the load mass reflects :meth:`set_load`)."""
        return self._params

    @property
    def theta(self) -> float:
        """Joint angle [rad]."""
        return self._x[0]

    @property
    def omega(self) -> float:
        """Joint angular velocity [rad/s]."""
        return self._x[1]

    @property
    def pressures(self) -> tuple[float, float]:
        """Actual muscle pressures :math:`(P_1, P_2)` [Pa]."""
        return self._x[2], self._x[3]

    @property
    def state(self) -> tuple[float, ...]:
        """The state vector, order :data:`STATE_NAMES`."""
        return tuple(self._x)

    def reset(self, theta: float = 0.0) -> None:
        """Rest at ``theta`` [rad] with both muscles and regulators at :math:`P_0`.

        Time is not rewound; pending setpoints are dropped.
        """
        theta = float(theta)
        if not math.isfinite(theta):
            raise ValueError(f"theta must be finite, got {theta!r}")
        p0 = self._params.p0
        self._x = [theta, 0.0, p0, p0, 0.0, 0.0]
        self._target = [p0, p0]
        self._backlash_out = [p0, p0]
        self._fifo: deque[tuple[float, float, float]] = deque()

    def set_valve_setpoints(self, p1_pa: float, p2_pa: float) -> None:
        """Command both regulators at the current time ``self.t``.

        The values are clamped into ``[valve_p_min, valve_p_max]`` and take effect after
        ``valve_dead_time`` (then through the backlash and the lag ``valve_tau``).

        Parameters
        ----------
        p1_pa, p2_pa : float
            Set pressures of regulators 1 and 2 [Pa] (gauge).
        """
        lo, hi = self._params.valve_p_min, self._params.valve_p_max
        clamped = []
        for name, value in (("p1_pa", p1_pa), ("p2_pa", p2_pa)):
            v = float(value)
            if not math.isfinite(v):
                raise ValueError(f"{name} must be finite, got {value!r}")
            if v < lo or v > hi:
                self.clamped_setpoints += 1
                v = lo if v < lo else hi
            clamped.append(v)
        if self._params.valve_dead_time > 0.0:
            self._fifo.append((self.t + self._params.valve_dead_time, clamped[0], clamped[1]))
        else:
            self._apply_setpoints(clamped[0], clamped[1])

    def _apply_setpoints(self, p1: float, p2: float) -> None:
        half = 0.5 * self._params.valve_backlash
        out = self._backlash_out
        for i, c in enumerate((p1, p2)):
            if c - half > out[i]:
                out[i] = c - half
            elif c + half < out[i]:
                out[i] = c + half
            self._target[i] = out[i]
        if self._params.valve_tau <= 0.0:
            self._x[2], self._x[3] = self._target

    def advance_to(self, t: float) -> None:
        """Integrate to exactly ``t`` [s], applying due setpoints at their exact times.

        Parameters
        ----------
        t : float
            Target time [s], not earlier than ``self.t``.
        """
        t = float(t)
        if not math.isfinite(t):
            raise ValueError(f"t must be finite, got {t!r}")
        if t < self.t:
            raise ValueError(f"cannot go back in time: t={t!r} < model time {self.t!r}")
        fifo = self._fifo
        while fifo and fifo[0][0] <= t:
            t_apply, p1, p2 = fifo.popleft()
            self._integrate(t_apply)
            self._apply_setpoints(p1, p2)
        self._integrate(t)

    def _integrate(self, t_end: float) -> None:
        span = t_end - self.t
        if span <= 0.0:
            return
        n = max(1, math.ceil(span / self._params.max_substep - 1e-9))
        h = span / n
        h2 = 0.5 * h
        h6 = h / 6.0
        f = self._rhs
        s1, s2 = self._target
        th, om, p1, p2, z1, z2 = self._x
        for _ in range(n):
            a0, a1, a2, a3, a4, a5 = f(th, om, p1, p2, z1, z2, s1, s2)
            b0, b1, b2, b3, b4, b5 = f(th + h2 * a0, om + h2 * a1, p1 + h2 * a2, p2 + h2 * a3,
                                       z1 + h2 * a4, z2 + h2 * a5, s1, s2)
            c0, c1, c2, c3, c4, c5 = f(th + h2 * b0, om + h2 * b1, p1 + h2 * b2, p2 + h2 * b3,
                                       z1 + h2 * b4, z2 + h2 * b5, s1, s2)
            d0, d1, d2, d3, d4, d5 = f(th + h * c0, om + h * c1, p1 + h * c2, p2 + h * c3,
                                       z1 + h * c4, z2 + h * c5, s1, s2)
            th += h6 * (a0 + 2.0 * (b0 + c0) + d0)
            om += h6 * (a1 + 2.0 * (b1 + c1) + d1)
            p1 += h6 * (a2 + 2.0 * (b2 + c2) + d2)
            p2 += h6 * (a3 + 2.0 * (b3 + c3) + d3)
            z1 += h6 * (a4 + 2.0 * (b4 + c4) + d4)
            z2 += h6 * (a5 + 2.0 * (b5 + c5) + d5)
        self._x = [th, om, p1, p2, z1, z2]
        self.t = t_end

    def angle_to_counts(self, theta: float) -> float:
        """Noise-free, unquantised ADC reading of angle ``theta`` [rad] [counts]."""
        p = self._params
        return p.adc_offset_counts + p.adc_direction * theta / p.rad_per_count

    def sample_adc(self) -> int:
        """Potentiometer reading at ``self.t`` [counts], clamped to ``[0, 2**bits - 1]``.

        ``round(offset + direction * theta / rad_per_count + N(0, sigma^2))``; the
        angle_sensor's calibration inverts it:
        ``theta = direction * (counts - offset) * rad_per_count``.
        """
        p = self._params
        value = self.angle_to_counts(self._x[0])
        if p.adc_noise_counts > 0.0:
            value += self._adc_rng.gauss(0.0, p.adc_noise_counts)
        counts = math.floor(value + 0.5)
        top = p.adc_full_scale - 1
        return 0 if counts < 0 else (top if counts > top else counts)

    def measured_pressures(self) -> tuple[float, float]:
        """Regulator outlet pressure sensors at ``self.t`` [Pa] (with sensor noise)."""
        sigma = self._params.pressure_sensor_noise
        p1, p2 = self._x[2], self._x[3]
        if sigma > 0.0:
            p1 += self._pressure_rng.gauss(0.0, sigma)
            p2 += self._pressure_rng.gauss(0.0, sigma)
        return p1, p2

    def set_load(self, mass_kg: float) -> None:
        r"""Attach (or remove) a point-mass load of ``mass_kg`` [kg] at ``self.t`` (Fig. 9).

        The load is picked up at rest, so angular momentum is conserved:
        :math:`\omega^+ = J_{tot}^- \omega^- / J_{tot}^+`.
        """
        j_before = total_inertia(self._params)
        self._params = self._params.replace(load_mass=float(mass_kg))
        self._rhs = make_rhs(self._params)
        self._x[1] *= j_before / total_inertia(self._params)

    def muscle_forces(self) -> tuple[float, float]:
        """Eq. 5 forces of muscles 1 and 2 at the current state [N] (after the slack clamp)."""
        p = self._params
        th, om, p1, p2, z1, z2 = self._x
        v1 = p.pulley_radius * om
        forces = []
        for sign, pres, z in ((1.0, p1, z1), (-1.0, p2, z2)):
            v = sign * v1
            if v > 0.0:
                b = p.b0_contract + p.b1_contract * pres
            else:
                b = p.b0_extend + p.b1_extend * pres
            x = p.x0 + sign * p.pulley_radius * th
            f = (p.f0 + p.f1 * pres - (p.k0 + p.k1 * pres) * x - b * v
                 - p.muscle_hysteresis * pres * z)
            forces.append(max(f, 0.0) if p.slack_muscles else f)
        return forces[0], forces[1]

    def true_state(self) -> dict[str, float | int | bool]:
        """Return the true state, for debug topics, plots and tests (SI units).

        Returns
        -------
        dict
            ``t``, ``theta``, ``omega``, ``p1``, ``p2`` (muscle pressures), ``p1_target``,
            ``p2_target`` (regulator targets in effect), ``pending_setpoints`` (in the dead
            time), ``z1``, ``z2`` (hysteresis states), ``force1``, ``force2`` [N],
            ``contraction1``, ``contraction2`` [m], ``load_mass`` [kg], ``at_end_stop``,
            ``in_model_range`` (contractions within ``[0, max_contraction * length]``),
            ``clamped_setpoints``.
        """
        p = self._params
        th, om, p1, p2, z1, z2 = self._x
        x1 = p.x0 + p.pulley_radius * th
        x2 = p.x0 - p.pulley_radius * th
        x_max = p.max_contraction * p.muscle_length
        f1, f2 = self.muscle_forces()
        return {
            "t": self.t,
            "theta": th,
            "omega": om,
            "p1": p1,
            "p2": p2,
            "p1_target": self._target[0],
            "p2_target": self._target[1],
            "pending_setpoints": len(self._fifo),
            "z1": z1,
            "z2": z2,
            "force1": f1,
            "force2": f2,
            "contraction1": x1,
            "contraction2": x2,
            "load_mass": p.load_mass,
            "at_end_stop": abs(th) > p.theta_limit,
            "in_model_range": 0.0 <= x1 <= x_max and 0.0 <= x2 <= x_max,
            "clamped_setpoints": self.clamped_setpoints,
        }


def counts_to_degrees(counts: float, params: RigParams) -> float:
    """Return the angle [deg] the matching sensor calibration gives for ``counts``.

    The calibration itself has one home, :class:`pam_control.core.joint.AdcCalibration`.
    """
    from pam_control.core.joint import adc_calibration

    return adc_calibration(params).to_deg(counts)


__all__ = [
    "INPUT_NAMES",
    "STATE_NAMES",
    "TARGET_C1",
    "TARGET_C2",
    "TARGET_C3",
    "LinearisedRig",
    "RigModel",
    "RigParams",
    "counts_to_degrees",
    "dynamics",
    "linearise",
    "make_rhs",
    "total_inertia",
]
