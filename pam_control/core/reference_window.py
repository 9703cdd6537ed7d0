r"""Look-ahead reference windows: sampling, cubic Hermite evaluation, coverage (no rclpy).

The reference generator publishes, every 200 ms (5 Hz), a *window* of the reference: points
:math:`(t_i, y_i, \dot y_i)` every 25 ms (``point_spacing``) from the publish time (rounded
down to that grid) over a horizon (0.5 s). At each sample stamp :math:`t_k` the controller
needs :math:`y^*_k = y^*(t_k)` and :math:`y^*_{k+1} = y^*(t_k + T)` (Eq. 16) without adding a
sample of lag, so it evaluates the newest window that covers :math:`t_k + T` by cubic
Hermite interpolation between the two neighbouring points:

.. math::
    y^*(t) = h_{00}(\sigma) y_i + h_{10}(\sigma) h \dot y_i + h_{01}(\sigma) y_{i+1}
             + h_{11}(\sigma) h \dot y_{i+1},
    \qquad \sigma = (t - t_i)/h,\; h = t_{i+1} - t_i,

with :math:`h_{00} = 2\sigma^3 - 3\sigma^2 + 1`, :math:`h_{10} = \sigma^3 - 2\sigma^2 + \sigma`,
:math:`h_{01} = -2\sigma^3 + 3\sigma^2`, :math:`h_{11} = \sigma^3 - \sigma^2`. It reproduces
cubics exactly and has an error of order :math:`h^4 \max|y^{(4)}|/384` (6e-11 rad for the
paper's mixed sine at 0.5 Hz). Outside the window it holds the first/last point.

Everything here is unit-agnostic (positions in any unit, velocities in that unit per second,
times in integer nanoseconds for absolute stamps and float seconds for offsets) and pure
Python on the hot path: lists, not NumPy arrays, because indexing a NumPy array per sample
costs more than the arithmetic.
"""

from __future__ import annotations

import bisect
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from pam_control.core.units import DEG_PER_RAD

__all__ = [
    "COVERED",
    "EARLY",
    "NO_WINDOW",
    "STALE",
    "HermiteTrajectory",
    "ReferenceWindow",
    "StartBlend",
    "WindowStore",
    "grid_floor_ns",
    "hermite",
    "sample_trajectory",
]

NS_PER_S: int = 1_000_000_000

COVERED: int = 0
"""Lookup status: a window covers both :math:`t_k` and :math:`t_k + T`."""
EARLY: int = 1
"""Lookup status: :math:`t_k + T` is covered, :math:`t_k` precedes the window (first point held)."""
STALE: int = 2
"""Lookup status: no window covers :math:`t_k + T`; the newest window's last point is held."""
NO_WINDOW: int = 3
"""Lookup status: no window has been received; no reference is available."""


def hermite(y0: float, v0: float, y1: float, v1: float, h: float, sigma: float) -> float:
    r"""Cubic Hermite interpolant between two points (module docstring equation).

    Parameters
    ----------
    y0, y1 : float
        Positions at the interval's ends [any unit].
    v0, v1 : float
        Derivatives at the ends [unit/s].
    h : float
        Interval length [s], > 0.
    sigma : float
        Normalised position in the interval, :math:`(t - t_0)/h` in [0, 1].

    Returns
    -------
    float
        :math:`y(t_0 + \sigma h)` [unit].
    """
    s2 = sigma * sigma
    s3 = s2 * sigma
    return (
        (2.0 * s3 - 3.0 * s2 + 1.0) * y0
        + (s3 - 2.0 * s2 + sigma) * h * v0
        + (3.0 * s2 - 2.0 * s3) * y1
        + (s3 - s2) * h * v1
    )


def grid_floor_ns(t_ns: int, origin_ns: int, period_ns: int) -> int:
    """Latest grid time ``origin + k·period`` at or before ``t_ns`` (all integer ns).

    Parameters
    ----------
    t_ns : int
        Time to round down [ns].
    origin_ns : int
        Grid origin (the trajectory's t = 0) [ns].
    period_ns : int
        Grid spacing (the sample period) [ns], > 0.

    Returns
    -------
    int
        The grid time [ns].
    """
    return origin_ns + ((t_ns - origin_ns) // period_ns) * period_ns


def sample_trajectory(traj: Any, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Positions and velocities of a trajectory at the times ``t`` [s].

    Parameters
    ----------
    traj : object
        A :class:`pam_control.core.trajectories.TrajectoryBase` (``position``/``velocity``
        vectorised); a plain callable ``traj(t)`` is sampled point by point and its velocity
        taken by central differences over 1 µs.
    t : numpy.ndarray
        Times relative to the trajectory's start [s].

    Returns
    -------
    positions, velocities : numpy.ndarray
        In the trajectory's unit and unit/s, shape of ``t``.
    """
    t = np.asarray(t, dtype=float)
    if hasattr(traj, "position") and hasattr(traj, "velocity"):
        pos = np.broadcast_to(np.asarray(traj.position(t), dtype=float), t.shape)
        vel = np.broadcast_to(np.asarray(traj.velocity(t), dtype=float), t.shape)
        return np.array(pos), np.array(vel)
    eps = 1e-6
    pos = np.array([float(traj(x)) for x in t.ravel()]).reshape(t.shape)
    vel = np.array(
        [(float(traj(x + eps)) - float(traj(x - eps))) / (2 * eps) for x in t.ravel()]
    ).reshape(t.shape)
    return pos, vel


@dataclass(frozen=True)
class ReferenceWindow:
    """One look-ahead window: absolute start stamp and points (decoded, ready to evaluate).

    Attributes
    ----------
    t0_ns : int
        Absolute time of ``offsets[0] = 0`` (the message's ``header.stamp``) [ns].
    offsets : list of float
        Point times relative to ``t0_ns`` [s], strictly increasing, ``offsets[0] == 0``
        (a window whose first point has a non-zero ``time_from_start`` is shifted so).
    positions, velocities : list of float
        Point values [unit] and derivatives [unit/s].
    period : float
        Grid spacing [s] when the points are uniform (to 1 µs), else 0 (bisection lookup).
    """

    t0_ns: int
    offsets: list[float]
    positions: list[float]
    velocities: list[float]
    period: float

    @classmethod
    def from_points(
        cls,
        t0_ns: int,
        offsets: Sequence[float],
        positions: Sequence[float],
        velocities: Sequence[float] | None = None,
    ) -> ReferenceWindow:
        """Validate and build a window; missing velocities are estimated by finite differences.

        Parameters
        ----------
        t0_ns : int
            Absolute time of the offsets' origin [ns].
        offsets : sequence of float
            Point times relative to ``t0_ns`` [s], strictly increasing.
        positions : sequence of float
            Positions [unit], finite.
        velocities : sequence of float, optional
            Derivatives [unit/s], finite; ``None`` or empty: ``numpy.gradient`` of the
            positions (second-order accurate).

        Returns
        -------
        ReferenceWindow

        Raises
        ------
        ValueError
            Empty, mismatched lengths, non-finite values or offsets not strictly increasing.
        """
        off = [float(x) for x in offsets]
        pos = [float(x) for x in positions]
        if not off:
            raise ValueError("window has no points")
        if len(pos) != len(off):
            raise ValueError(f"window has {len(off)} times but {len(pos)} positions")
        if not all(math.isfinite(x) for x in off) or not all(math.isfinite(x) for x in pos):
            raise ValueError("window has non-finite times or positions")
        if any(b <= a for a, b in zip(off, off[1:], strict=False)):
            raise ValueError("window times are not strictly increasing")
        if velocities is not None and len(velocities) > 0:
            vel = [float(x) for x in velocities]
            if len(vel) != len(off):
                raise ValueError(f"window has {len(off)} times but {len(vel)} velocities")
            if not all(math.isfinite(x) for x in vel):
                raise ValueError("window has non-finite velocities")
        elif len(off) > 1:
            vel = [float(x) for x in np.gradient(np.asarray(pos), np.asarray(off))]
        else:
            vel = [0.0]
        shift = off[0]
        if shift != 0.0:
            t0_ns += round(shift * NS_PER_S)
            off = [x - shift for x in off]
        period = 0.0
        if len(off) > 1:
            h = off[1]
            if all(abs(x - i * h) <= 1e-6 for i, x in enumerate(off)):
                period = h
        return cls(t0_ns, off, pos, vel, period)

    @property
    def end_ns(self) -> int:
        """Absolute time of the last point [ns]."""
        return self.t0_ns + round(self.offsets[-1] * NS_PER_S)

    def covers(self, t_ns: int) -> bool:
        """Whether ``t_ns`` lies within the window's points (inclusive)."""
        return self.t0_ns <= t_ns <= self.end_ns

    def __call__(self, t_ns: int) -> float:
        """Cubic Hermite value at absolute time ``t_ns`` [ns]; first/last point held outside."""
        x = (t_ns - self.t0_ns) * 1e-9
        off = self.offsets
        last = len(off) - 1
        if x <= 0.0 or last == 0:
            return self.positions[0]
        if x >= off[last]:
            return self.positions[last]
        if self.period > 0.0:
            i = int(x / self.period)
            if i >= last:
                i = last - 1
            elif off[i] > x:
                i -= 1
        else:
            i = bisect.bisect_right(off, x) - 1
        h = off[i + 1] - off[i]
        pos = self.positions
        vel = self.velocities
        return hermite(pos[i], vel[i], pos[i + 1], vel[i + 1], h, (x - off[i]) / h)


class WindowStore:
    """The few newest windows and the lookup of :math:`y^*_k, y^*_{k+1}` for one sample.

    Parameters
    ----------
    depth : int
        Windows kept (newest first), >= 1. Two suffice when a window arrives after the sample
        it must serve; three leave slack.
    """

    def __init__(self, depth: int = 3) -> None:
        if depth < 1:
            raise ValueError(f"depth must be >= 1, got {depth}")
        self._depth = depth
        self._windows: list[ReferenceWindow] = []

    def add(self, window: ReferenceWindow) -> None:
        """Make ``window`` the newest (older ones beyond ``depth`` are dropped)."""
        self._windows.insert(0, window)
        del self._windows[self._depth :]

    def clear(self) -> None:
        """Forget every window."""
        self._windows.clear()

    @property
    def newest(self) -> ReferenceWindow | None:
        """The most recently received window, or ``None``."""
        return self._windows[0] if self._windows else None

    def __len__(self) -> int:
        return len(self._windows)

    def preview(self, t_ns: int, period_ns: int, n: int) -> list[float] | None:
        """Return :math:`y^*(t + jT)` for j = 0 … n from the newest window covering them all.

        None if no window covers the whole span (the caller then extrapolates).
        """
        return _preview_of(self._windows, t_ns, period_ns, n)

    def lookup(self, t_now_ns: int, t_next_ns: int) -> tuple[float, float, int]:
        """Return the reference at the sample and one period later, from the newest covering window.

        The newest window covering both times is used (``COVERED``); else the newest covering
        ``t_next_ns`` with its first point held for ``t_now_ns`` (``EARLY``); else the newest
        window, holding its last point (``STALE``); with no window ``(nan, nan, NO_WINDOW)``.

        Parameters
        ----------
        t_now_ns : int
            Sample stamp :math:`t_k` [ns].
        t_next_ns : int
            :math:`t_k + T` [ns].

        Returns
        -------
        y_now, y_next : float
            :math:`y^*(t_k)`, :math:`y^*(t_k + T)` [window unit].
        status : int
            ``COVERED``, ``EARLY``, ``STALE`` or ``NO_WINDOW``.
        """
        windows = self._windows
        for w in windows:
            if w.t0_ns <= t_now_ns and t_next_ns <= w.end_ns:
                return w(t_now_ns), w(t_next_ns), COVERED
        for w in windows:
            if w.t0_ns <= t_next_ns <= w.end_ns:
                return w(t_now_ns), w(t_next_ns), EARLY
        if windows:
            w = windows[0]
            return w(t_now_ns), w(t_next_ns), STALE
        return math.nan, math.nan, NO_WINDOW


def _preview_of(windows: list[ReferenceWindow], t_ns: int, period_ns: int, n: int
                ) -> list[float] | None:
    """:math:`y^*(t + jT)`, j = 0 … n, from the newest window covering all of them, or None."""
    last = t_ns + n * period_ns
    for w in windows:
        if w.t0_ns <= t_ns and last <= w.end_ns:
            return [w(t_ns + j * period_ns) for j in range(n + 1)]
    return None


class HermiteTrajectory:
    """Cubic Hermite spline through ``(t_i, y_i, ẏ_i)`` points; holds outside them.

    Used for an external planner's trajectory that carries velocities (without them the
    reference generator uses the piecewise-linear
    :class:`pam_control.core.trajectories.SampledTrajectory`). Same interface as
    :class:`pam_control.core.trajectories.TrajectoryBase`.

    Parameters
    ----------
    times : sequence of float
        Strictly increasing, finite times [s] relative to the trajectory's start.
    positions : sequence of float
        [unit], finite.
    velocities : sequence of float
        [unit/s], finite; the velocity is reported as 0 outside ``[t_0, t_{n-1}]``.

    Raises
    ------
    ValueError
        As :meth:`ReferenceWindow.from_points`.
    """

    kind = "hermite"
    frequency = None

    def __init__(
        self, times: Sequence[float], positions: Sequence[float], velocities: Sequence[float]
    ) -> None:
        if len(velocities) != len(times):
            raise ValueError(f"{len(times)} times but {len(velocities)} velocities")
        rel = [float(t) - float(times[0]) for t in times] if len(times) else []
        ReferenceWindow.from_points(0, rel, positions, velocities)
        self.times = np.asarray(times, dtype=float)
        self.positions = np.asarray(positions, dtype=float)
        self.velocities = np.asarray(velocities, dtype=float)

    @property
    def end_time(self) -> float:
        """Time of the last point [s]."""
        return float(self.times[-1])

    def _segments(self, t: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        t = np.asarray(t, dtype=float)
        if self.times.size == 1:
            zero = np.zeros_like(t, dtype=int)
            return t, zero, np.zeros_like(t), np.ones_like(t)
        tc = np.clip(t, self.times[0], self.times[-1])
        i = np.clip(np.searchsorted(self.times, tc, side="right") - 1, 0, self.times.size - 2)
        h = self.times[i + 1] - self.times[i]
        return t, i, (tc - self.times[i]) / h, h

    def position(self, t: Any) -> Any:
        """Spline value [unit] at ``t`` [s] (scalar or array)."""
        t, i, s, h = self._segments(t)
        if self.times.size == 1:
            return np.full_like(t, self.positions[0])
        p, v = self.positions, self.velocities
        s2, s3 = s * s, s * s * s
        return (
            (2 * s3 - 3 * s2 + 1) * p[i]
            + (s3 - 2 * s2 + s) * h * v[i]
            + (3 * s2 - 2 * s3) * p[i + 1]
            + (s3 - s2) * h * v[i + 1]
        )

    def velocity(self, t: Any) -> Any:
        """Spline derivative [unit/s] at ``t`` [s]; 0 outside the points."""
        t, i, s, h = self._segments(t)
        if self.times.size == 1:
            return np.zeros_like(t)
        p, v = self.positions, self.velocities
        s2 = s * s
        d = (
            (6 * s2 - 6 * s) * p[i] / h
            + (3 * s2 - 4 * s + 1) * v[i]
            + (6 * s - 6 * s2) * p[i + 1] / h
            + (3 * s2 - 2 * s) * v[i + 1]
        )
        inside = (t >= self.times[0]) & (t <= self.times[-1])
        return np.where(inside, d, 0.0)

    def __call__(self, t: float) -> float:
        """Spline value [unit] at scalar ``t`` [s]."""
        return float(self.position(float(t)))


class StartBlend:
    r"""A trajectory that starts at rest at a held position and blends into ``base`` smoothly.

    .. math::
        y(t) = y_h + \beta(t/\tau)\,\big(y_b(t) - y_h\big),\qquad
        \beta(x) = 3x^2 - 2x^3 \text{ on } [0, 1],\; \beta = 0 \text{ before},
        \; \beta = 1 \text{ after},

    so :math:`y(0) = y_h` and :math:`\dot y(0) = 0` (the joint is at rest when a generator
    starts or restarts), :math:`y(t) = y_b(t)` for :math:`t \ge \tau`, and position and
    velocity are continuous throughout. Blending the base's velocity in too (not only its
    offset) matters when the first sample the controller sees comes late: with a sine of 25°
    at 0.8 Hz, 0.22 s after the start the offset-only blend asked for 22.3° from a joint at
    rest (a reference step the law answers with a kick), this one for 2.8°.

    Parameters
    ----------
    base : object
        A trajectory with vectorised ``position``/``velocity`` [unit, unit/s].
    hold : float
        Position to start from [unit].
    duration : float
        Blend time :math:`\tau` [s]; <= 0 disables the blend (``y = y_b``).
    """

    def __init__(self, base: Any, hold: float, duration: float) -> None:
        self.base = base
        self.duration = float(duration)
        self.hold = float(hold)
        self.kind = getattr(base, "kind", "")
        self.frequency = getattr(base, "frequency", None)

    def position(self, t: Any) -> Any:
        """Blended position [unit] at ``t`` [s]."""
        base = self.base.position(t)
        if self.duration <= 0.0:
            return base
        x = np.clip(np.asarray(t, dtype=float) / self.duration, 0.0, 1.0)
        return self.hold + (3.0 * x * x - 2.0 * x * x * x) * (base - self.hold)

    def velocity(self, t: Any) -> Any:
        """Blended velocity [unit/s] at ``t`` [s]."""
        base_v = self.base.velocity(t)
        if self.duration <= 0.0:
            return base_v
        x = np.clip(np.asarray(t, dtype=float) / self.duration, 0.0, 1.0)
        beta = 3.0 * x * x - 2.0 * x * x * x
        dbeta = (6.0 * x - 6.0 * x * x) / self.duration
        return dbeta * (self.base.position(t) - self.hold) + beta * base_v

    def __call__(self, t: float) -> float:
        """Blended position [unit] at scalar ``t`` [s]."""
        return float(self.position(float(t)))


def window_from_trajectory(msg: Any, joint_name: str) -> ReferenceWindow:
    """Decode a ``trajectory_msgs/JointTrajectory`` window [rad] into model units (deg, deg/s).

    Point ``i`` is at ``header.stamp + points[i].time_from_start``; velocities are optional.

    Raises
    ------
    ValueError
        Wrong joint, zero stamp, empty, non-finite or non-increasing points (the reason).
    """
    idx = joint_column(msg.joint_names, joint_name)
    if idx is None:
        raise ValueError(f"reference is for joints {list(msg.joint_names)}, not {joint_name!r}")
    t0 = int(msg.header.stamp.sec) * 1_000_000_000 + int(msg.header.stamp.nanosec)
    if t0 == 0:
        raise ValueError("reference window has a zero stamp (needs the time of points[0])")
    try:
        offsets, pos, vel = point_columns(msg.points, idx)
    except IndexError:
        raise ValueError(f"reference points lack joint index {idx}") from None
    return ReferenceWindow.from_points(t0, offsets, pos, vel)


def joint_column(names: Sequence[str], joint_name: str) -> int | None:
    """Return the column of ``joint_name`` in a trajectory's ``joint_names`` (0 if unnamed).

    None if the trajectory names other joints only.
    """
    names = list(names)
    if joint_name in names:
        return names.index(joint_name)
    return 0 if not names else None


def point_columns(points: Sequence[Any], idx: int
                  ) -> tuple[list[float], list[float], list[float] | None]:
    """Return times [s], positions [deg] and velocities [deg/s] of column ``idx``.

    ``points`` are ``trajectory_msgs/JointTrajectoryPoint`` [rad]; the velocities are None
    unless every point has one.

    Raises
    ------
    IndexError
        If a point lacks the column.
    """
    times = [p.time_from_start.sec + p.time_from_start.nanosec * 1e-9 for p in points]
    pos = [p.positions[idx] * DEG_PER_RAD for p in points]
    has_vel = bool(points) and all(len(p.velocities) > idx for p in points)
    return times, pos, [p.velocities[idx] * DEG_PER_RAD for p in points] if has_vel else None
