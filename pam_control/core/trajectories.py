"""Reference trajectories for the joint angle, in degrees (the controller's model units).

Every trajectory maps time ``t`` [s] to the desired joint angle ``θ*(t)`` [deg] and provides
the analytic time derivative ``θ̇*(t)`` [deg/s] (for publishing velocities). Time is relative
to the trajectory's own start (``t = 0`` when the reference generator starts it). Each object
evaluates scalars (``traj(t) -> float``) and NumPy arrays (``traj.position(t_array)``) with
the same formula, so an offline run can precompute a whole reference in one call.

Kinds (:func:`make_trajectory`):

``sine``
    ``θ*(t) = offset + amplitude · sin(2π f t + phase)``.
``mixed_sine``
    The paper's mixed sine, ``θ*(t) = offset + scale · (20 sin 2πft + 12.8 sin πft)``
    (section "Experimental with mixed sinusoidal trajectories"); peak ±29.51° at scale 1, period
    ``2/f``.
``step``
    ``initial`` before ``t_step``, ``final`` from ``t_step`` on.
``ramp``
    From ``initial`` at ``t_start`` towards ``final`` at ``rate`` [deg/s] (a magnitude), then
    holds ``final`` (the saturation).
``chirp``
    Linear chirp, ``θ*(t) = offset + amplitude · sin(phase + 2π (f0 t + (f1 − f0) t² / (2T)))``
    for ``0 ≤ t ≤ T``; after ``T`` it continues at ``f1`` with continuous phase.
``constant``
    ``θ*(t) = value``.

:class:`SampledTrajectory` interpolates a list of ``(t, θ)`` points piecewise-linearly (e.g.
the points of a rehabilitation planner's ``trajectory_msgs/JointTrajectory`` converted to
degrees) and holds the first/last position before/after the points.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from typing import Any, Protocol, runtime_checkable

import numpy as np

__all__ = [
    "KINDS",
    "MIXED_SINE_A1_DEG",
    "MIXED_SINE_A2_DEG",
    "MIXED_SINE_PEAK_DEG",
    "Chirp",
    "Constant",
    "MixedSine",
    "Ramp",
    "SampledTrajectory",
    "Sine",
    "Step",
    "Trajectory",
    "TrajectoryBase",
    "make_trajectory",
]

MIXED_SINE_A1_DEG = 20.0
"""Amplitude [deg] of the basis-frequency term of the paper's mixed sine."""
MIXED_SINE_A2_DEG = 12.8
"""Amplitude [deg] of the half-frequency term of the paper's mixed sine."""
MIXED_SINE_PEAK_DEG = 29.5108
"""Peak |θ*| [deg] of the mixed sine at scale 1 (reached at 2πft ≈ 1.7743 rad)."""

TWO_PI = 2.0 * math.pi


@runtime_checkable
class Trajectory(Protocol):
    """What a reference trajectory provides: position [deg] at time ``t`` [s]."""

    def __call__(self, t: float) -> float:
        """Return the desired angle θ*(t) [deg]."""
        ...


class TrajectoryBase:
    """Common interface: scalar call, vectorised position/velocity, frequency metadata.

    Subclasses implement :meth:`position` and :meth:`velocity` with NumPy operations that work
    on scalars and arrays alike.
    """

    kind: str = ""

    #: Basis frequency [Hz] for periodic references (``None`` otherwise); used by
    #: :func:`pam_control.core.metrics.settle_time`.
    frequency: float | None = None

    def position(self, t: Any) -> Any:
        """Desired angle θ*(t) [deg] for a scalar or an array of times [s]."""
        raise NotImplementedError

    def velocity(self, t: Any) -> Any:
        """Analytic derivative dθ*/dt [deg/s] for a scalar or an array of times [s]."""
        raise NotImplementedError

    def __call__(self, t: float) -> float:
        """Return θ*(t) [deg] as a Python float."""
        return float(self.position(float(t)))

    def params(self) -> dict[str, float]:
        """Return the parameters that rebuild this trajectory with :func:`make_trajectory`."""
        raise NotImplementedError

    def __repr__(self) -> str:
        args = ", ".join(f"{k}={v!r}" for k, v in self.params().items())
        return f"{type(self).__name__}({args})"


class Sine(TrajectoryBase):
    """``θ*(t) = offset + A sin(2π f t + φ)`` [deg].

    Parameters
    ----------
    amplitude : float
        ``A`` [deg].
    frequency : float
        ``f`` [Hz], > 0.
    offset : float
        [deg].
    phase : float
        ``φ`` [rad].
    """

    kind = "sine"

    def __init__(
        self, amplitude: float, frequency: float, offset: float = 0.0, phase: float = 0.0
    ) -> None:
        self.amplitude = amplitude
        self.frequency = frequency
        self.offset = offset
        self.phase = phase

    def position(self, t: Any) -> Any:
        """Return ``offset + A sin(2πft + φ)`` [deg]."""
        return self.offset + self.amplitude * np.sin(TWO_PI * self.frequency * t + self.phase)

    def velocity(self, t: Any) -> Any:
        """Return ``2πf A cos(2πft + φ)`` [deg/s]."""
        w = TWO_PI * self.frequency
        return w * self.amplitude * np.cos(w * t + self.phase)

    def params(self) -> dict[str, float]:
        """Return the constructor parameters."""
        return {
            "amplitude": self.amplitude,
            "frequency": self.frequency,
            "offset": self.offset,
            "phase": self.phase,
        }


class MixedSine(TrajectoryBase):
    """The paper's mixed sine ``θ*(t) = offset + c (20 sin 2πft + 12.8 sin πft)`` [deg].

    Parameters
    ----------
    frequency : float
        Basis frequency ``f`` [Hz], > 0 (the paper: 0.1, 0.5, 0.8 Hz). The signal's period
        is ``2/f``.
    scale : float
        Amplitude scale ``c`` (1 = the paper, peak ±29.51°).
    offset : float
        [deg].
    """

    kind = "mixed_sine"

    def __init__(self, frequency: float, scale: float = 1.0, offset: float = 0.0) -> None:
        self.frequency = frequency
        self.scale = scale
        self.offset = offset

    def position(self, t: Any) -> Any:
        """Return ``offset + c (20 sin 2πft + 12.8 sin πft)`` [deg]."""
        x = math.pi * self.frequency * t
        return self.offset + self.scale * (
            MIXED_SINE_A1_DEG * np.sin(2.0 * x) + MIXED_SINE_A2_DEG * np.sin(x)
        )

    def velocity(self, t: Any) -> Any:
        """Return ``c (40πf cos 2πft + 12.8πf cos πft)`` [deg/s]."""
        w = math.pi * self.frequency
        x = w * t
        return self.scale * (
            2.0 * w * MIXED_SINE_A1_DEG * np.cos(2.0 * x) + w * MIXED_SINE_A2_DEG * np.cos(x)
        )

    def params(self) -> dict[str, float]:
        """Return the constructor parameters."""
        return {"frequency": self.frequency, "scale": self.scale, "offset": self.offset}


class Step(TrajectoryBase):
    """``θ*(t) = initial`` for ``t < t_step``, ``final`` for ``t ≥ t_step`` [deg].

    The velocity is 0 everywhere (the Dirac impulse at ``t_step`` is not representable).

    Parameters
    ----------
    final : float
        Value after the step [deg].
    initial : float
        Value before the step [deg].
    t_step : float
        Step time [s].
    """

    kind = "step"

    def __init__(self, final: float, initial: float = 0.0, t_step: float = 0.0) -> None:
        self.final = final
        self.initial = initial
        self.t_step = t_step

    def position(self, t: Any) -> Any:
        """Return ``initial`` before ``t_step`` and ``final`` after it [deg]."""
        return np.where(np.asarray(t) < self.t_step, self.initial, self.final)

    def velocity(self, t: Any) -> Any:
        """Return 0 [deg/s]."""
        return np.zeros_like(np.asarray(t, dtype=float))

    def params(self) -> dict[str, float]:
        """Return the constructor parameters."""
        return {"final": self.final, "initial": self.initial, "t_step": self.t_step}


class Ramp(TrajectoryBase):
    """Ramp from ``initial`` to ``final`` at ``rate`` [deg/s], then hold (saturation).

    ``θ*(t) = initial + sign(final − initial) · rate · (t − t_start)``, clipped to the interval
    between ``initial`` and ``final``; ``initial`` before ``t_start``.

    Parameters
    ----------
    final : float
        Hold value [deg].
    rate : float
        Slope magnitude [deg/s], > 0.
    initial : float
        Start value [deg].
    t_start : float
        Start of the ramp [s].
    """

    kind = "ramp"

    def __init__(
        self, final: float, rate: float, initial: float = 0.0, t_start: float = 0.0
    ) -> None:
        self.final = final
        self.rate = rate
        self.initial = initial
        self.t_start = t_start
        self._slope = math.copysign(rate, final - initial) if final != initial else 0.0
        self._t_end = t_start + (abs(final - initial) / rate)

    def position(self, t: Any) -> Any:
        """Return the clipped ramp [deg]."""
        tau = np.clip(np.asarray(t, dtype=float), self.t_start, self._t_end) - self.t_start
        return self.initial + self._slope * tau

    def velocity(self, t: Any) -> Any:
        """Return the slope inside ``[t_start, t_end)``, else 0 [deg/s]."""
        t = np.asarray(t, dtype=float)
        return np.where((t >= self.t_start) & (t < self._t_end), self._slope, 0.0)

    def params(self) -> dict[str, float]:
        """Return the constructor parameters."""
        return {
            "final": self.final,
            "rate": self.rate,
            "initial": self.initial,
            "t_start": self.t_start,
        }


class Chirp(TrajectoryBase):
    """Linear chirp from ``f0`` to ``f1`` over ``duration`` ``T``, then steady at ``f1``.

    ``θ*(t) = offset + A sin(φ + 2π (f0 t + (f1 − f0) t² / (2T)))`` for ``0 ≤ t ≤ T`` and
    ``θ*(t) = offset + A sin(φ + 2π (f0 T/2 + f1 T/2 + f1 (t − T)))`` after ``T`` (continuous
    phase); ``t < 0`` uses ``f0``.

    Parameters
    ----------
    amplitude : float
        ``A`` [deg].
    f0, f1 : float
        Start and end frequencies [Hz], ≥ 0.
    duration : float
        Sweep time ``T`` [s], > 0.
    offset : float
        [deg].
    phase : float
        ``φ`` [rad].
    """

    kind = "chirp"

    def __init__(
        self,
        amplitude: float,
        f0: float,
        f1: float,
        duration: float,
        offset: float = 0.0,
        phase: float = 0.0,
    ) -> None:
        self.amplitude = amplitude
        self.f0 = f0
        self.f1 = f1
        self.duration = duration
        self.offset = offset
        self.phase = phase

    def _cycles_and_freq(self, t: Any) -> tuple[Any, Any]:
        t = np.asarray(t, dtype=float)
        k = (self.f1 - self.f0) / self.duration
        tc = np.clip(t, 0.0, self.duration)
        cycles = self.f0 * tc + 0.5 * k * tc * tc
        cycles = cycles + np.where(t > self.duration, self.f1 * (t - self.duration), 0.0)
        cycles = cycles + np.where(t < 0.0, self.f0 * t, 0.0)
        freq = np.where(t < 0.0, self.f0, np.where(t > self.duration, self.f1, self.f0 + k * tc))
        return cycles, freq

    def position(self, t: Any) -> Any:
        """Return the chirp [deg]."""
        cycles, _ = self._cycles_and_freq(t)
        return self.offset + self.amplitude * np.sin(self.phase + TWO_PI * cycles)

    def velocity(self, t: Any) -> Any:
        """Return ``2π f(t) A cos(...)`` with the instantaneous frequency ``f(t)`` [deg/s]."""
        cycles, freq = self._cycles_and_freq(t)
        return TWO_PI * freq * self.amplitude * np.cos(self.phase + TWO_PI * cycles)

    def params(self) -> dict[str, float]:
        """Return the constructor parameters."""
        return {
            "amplitude": self.amplitude,
            "f0": self.f0,
            "f1": self.f1,
            "duration": self.duration,
            "offset": self.offset,
            "phase": self.phase,
        }


class Constant(TrajectoryBase):
    """``θ*(t) = value`` [deg].

    Parameters
    ----------
    value : float
        [deg].
    """

    kind = "constant"

    def __init__(self, value: float = 0.0) -> None:
        self.value = value

    def position(self, t: Any) -> Any:
        """Return ``value`` [deg]."""
        return np.full_like(np.asarray(t, dtype=float), self.value)

    def velocity(self, t: Any) -> Any:
        """Return 0 [deg/s]."""
        return np.zeros_like(np.asarray(t, dtype=float))

    def params(self) -> dict[str, float]:
        """Return the constructor parameters."""
        return {"value": self.value}


class SampledTrajectory(TrajectoryBase):
    """Piecewise-linear interpolation through ``(t_i, θ_i)`` points, holding outside them.

    ``θ*(t) = θ_0`` for ``t ≤ t_0``, linear between neighbouring points, ``θ_{n−1}`` for
    ``t ≥ t_{n−1}`` (hold after the end). The velocity is the slope of the segment that
    contains ``t`` (right-continuous at the points) and 0 outside ``[t_0, t_{n−1})``.

    Parameters
    ----------
    times : sequence of float
        Strictly increasing, finite times [s] (at least one point).
    positions : sequence of float
        Finite angles [deg], same length as ``times``.

    Raises
    ------
    ValueError
        Empty, mismatched, non-finite or non-increasing input (the message names it).
    """

    kind = "sampled"

    def __init__(self, times: Sequence[float], positions: Sequence[float]) -> None:
        t = np.asarray(times, dtype=float).reshape(-1)
        p = np.asarray(positions, dtype=float).reshape(-1)
        if t.size == 0:
            raise ValueError("times: at least one point is required")
        if t.size != p.size:
            raise ValueError(f"positions: length {p.size} differs from times length {t.size}")
        if not np.all(np.isfinite(t)):
            raise ValueError("times: must be finite")
        if not np.all(np.isfinite(p)):
            raise ValueError("positions: must be finite")
        if t.size > 1 and not np.all(np.diff(t) > 0.0):
            raise ValueError("times: must be strictly increasing")
        self.times = t
        self.positions = p
        self._slopes = np.diff(p) / np.diff(t) if t.size > 1 else np.zeros(0)

    @property
    def end_time(self) -> float:
        """Time of the last point [s]; the trajectory holds after it."""
        return float(self.times[-1])

    def position(self, t: Any) -> Any:
        """Return the interpolated angle [deg]."""
        return np.interp(t, self.times, self.positions)

    def velocity(self, t: Any) -> Any:
        """Return the slope of the current segment [deg/s] (0 outside the points)."""
        t_arr = np.asarray(t, dtype=float)
        if self._slopes.size == 0:
            return np.zeros_like(t_arr)
        idx = np.searchsorted(self.times, t_arr, side="right") - 1
        inside = (idx >= 0) & (idx < self._slopes.size)
        return np.where(inside, self._slopes[np.clip(idx, 0, self._slopes.size - 1)], 0.0)

    def params(self) -> dict[str, Any]:
        """Return the points."""
        return {"times": self.times.tolist(), "positions": self.positions.tolist()}


def _positive(name: str, value: float) -> None:
    if not value > 0.0:
        raise ValueError(f"{name}: must be > 0 (got {value!r})")


def _non_negative(name: str, value: float) -> None:
    if not value >= 0.0:
        raise ValueError(f"{name}: must be >= 0 (got {value!r})")


_Check = Callable[[str, float], None]

# kind -> (class, required params, optional params, {param: extra check})
_SPECS: dict[str, tuple[type[TrajectoryBase], tuple[str, ...], tuple[str, ...], dict[str, _Check]]]
_SPECS = {
    "sine": (Sine, ("amplitude", "frequency"), ("offset", "phase"), {"frequency": _positive}),
    "mixed_sine": (MixedSine, ("frequency",), ("scale", "offset"), {"frequency": _positive}),
    "step": (Step, ("final",), ("initial", "t_step"), {}),
    "ramp": (Ramp, ("final", "rate"), ("initial", "t_start"), {"rate": _positive}),
    "chirp": (
        Chirp,
        ("amplitude", "f0", "f1", "duration"),
        ("offset", "phase"),
        {"f0": _non_negative, "f1": _non_negative, "duration": _positive},
    ),
    "constant": (Constant, (), ("value",), {}),
}

KINDS: tuple[str, ...] = tuple(_SPECS)
"""Kinds accepted by :func:`make_trajectory`."""


def make_trajectory(kind: str, **params: Any) -> TrajectoryBase:
    """Build a trajectory of ``kind`` from keyword parameters, validating them.

    Parameters
    ----------
    kind : str
        One of :data:`KINDS`: ``sine``, ``mixed_sine``, ``step``, ``ramp``, ``chirp``,
        ``constant`` (see the module docstring for the formulas; angles in degrees, times in
        seconds, frequencies in Hz, phases in radians).
    **params
        The kind's parameters.

    Returns
    -------
    TrajectoryBase
        The trajectory; ``traj(t)`` gives θ*(t) [deg], ``traj.velocity(t)`` dθ*/dt [deg/s].

    Raises
    ------
    ValueError
        Unknown kind, unknown or missing parameter, non-numeric or non-finite value,
        non-positive frequency/rate/duration; the message names the parameter.
    """
    if kind not in _SPECS:
        raise ValueError(f"kind: unknown trajectory kind {kind!r} (allowed: {', '.join(KINDS)})")
    cls, required, optional, checks = _SPECS[kind]
    unknown = sorted(set(params) - set(required) - set(optional))
    if unknown:
        allowed = ", ".join(required + optional)
        raise ValueError(f"{unknown[0]}: unknown parameter for {kind!r} (allowed: {allowed})")
    missing = [name for name in required if name not in params]
    if missing:
        raise ValueError(f"{missing[0]}: required parameter of {kind!r} is missing")
    values: dict[str, float] = {}
    for name, raw in params.items():
        if isinstance(raw, bool) or not isinstance(raw, (int, float, np.integer, np.floating)):
            raise ValueError(f"{name}: must be a number (got {raw!r})")
        value = float(raw)
        if not math.isfinite(value):
            raise ValueError(f"{name}: must be finite (got {raw!r})")
        if name in checks:
            checks[name](name, value)
        values[name] = value
    return cls(**values)


def trajectory_from_dict(spec: Mapping[str, Any]) -> TrajectoryBase:
    """Build a trajectory from ``{"kind": ..., **params}`` (e.g. a YAML/JSON block).

    Parameters
    ----------
    spec : Mapping
        ``kind`` plus the parameters of :func:`make_trajectory`.

    Returns
    -------
    TrajectoryBase
        The trajectory.

    Raises
    ------
    ValueError
        As :func:`make_trajectory`; also when ``kind`` is absent.
    """
    if "kind" not in spec:
        raise ValueError("kind: required")
    params = {k: v for k, v in spec.items() if k != "kind"}
    return make_trajectory(str(spec["kind"]), **params)


__all__ += ["trajectory_from_dict"]
