"""Window maths of pam_control.core.reference_window (no ROS)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from pam_control.core.reference_window import (
    COVERED,
    EARLY,
    NO_WINDOW,
    STALE,
    HermiteTrajectory,
    ReferenceWindow,
    StartBlend,
    WindowStore,
    grid_floor_ns,
    hermite,
    sample_trajectory,
)
from pam_control.core.trajectories import make_trajectory

T = 0.005
T_NS = 5_000_000
T0 = 1_700_000_000_123_000_000  # an absolute ROS time [ns]


def uniform_window(traj, t_rel0: float = 0.0, n: int = 51, t0_ns: int = T0) -> ReferenceWindow:
    offsets = np.arange(n) * T
    pos, vel = sample_trajectory(traj, t_rel0 + offsets)
    return ReferenceWindow.from_points(t0_ns, offsets, pos, vel)


def test_hermite_end_points_and_cubic_exact() -> None:
    assert hermite(1.0, 5.0, 2.0, -3.0, 0.1, 0.0) == 1.0
    assert hermite(1.0, 5.0, 2.0, -3.0, 0.1, 1.0) == 2.0

    def cubic(t: float) -> float:
        return 0.3 - 2.0 * t + 4.0 * t ** 2 - 7.0 * t ** 3

    def dcubic(t: float) -> float:
        return -2.0 + 8.0 * t - 21.0 * t ** 2

    h = 0.2
    for sigma in (0.1, 0.37, 0.5, 0.93):
        got = hermite(cubic(0.1), dcubic(0.1), cubic(0.1 + h), dcubic(0.1 + h), h, sigma)
        assert got == pytest.approx(cubic(0.1 + sigma * h), abs=1e-12)


def test_grid_floor() -> None:
    assert grid_floor_ns(T0 + 12_345_678, T0, T_NS) == T0 + 10_000_000
    assert grid_floor_ns(T0 + 10_000_000, T0, T_NS) == T0 + 10_000_000
    assert grid_floor_ns(T0 - 1, T0, T_NS) == T0 - T_NS


def test_window_matches_analytic_mixed_sine() -> None:
    traj = make_trajectory("mixed_sine", frequency=0.5)
    w = uniform_window(traj, t_rel0=1.234)
    assert w.period == pytest.approx(T)
    assert w.end_ns == T0 + 50 * T_NS
    errors = []
    for dt_ns in np.linspace(0, 50 * T_NS, 997).astype(int):
        errors.append(w(T0 + int(dt_ns)) - traj(1.234 + dt_ns * 1e-9))
    # h^4 max|y(4)| / 384 for the mixed sine at 0.5 Hz: ~3e-9 deg (plus rounding)
    assert max(abs(e) for e in errors) < 1e-6
    assert w(T0 - 10**9) == w.positions[0]
    assert w(T0 + 10**9) == w.positions[-1]


def test_window_without_velocities_uses_finite_differences() -> None:
    traj = make_trajectory("sine", amplitude=10.0, frequency=1.0)
    offsets = np.arange(51) * T
    pos, _ = sample_trajectory(traj, offsets)
    w = ReferenceWindow.from_points(T0, offsets, pos, None)
    assert w(T0 + 62_500_000) == pytest.approx(traj(0.0625), abs=1e-4)


def test_window_shift_and_nonuniform() -> None:
    w = ReferenceWindow.from_points(T0, [0.01, 0.02, 0.05], [1.0, 2.0, 5.0], [100.0] * 3)
    assert w.t0_ns == T0 + 10_000_000 and w.offsets[0] == 0.0
    assert w.period == 0.0
    assert w(T0 + 35_000_000) == pytest.approx(3.5)  # a line: Hermite exact


@pytest.mark.parametrize("bad", [
    dict(offsets=[], positions=[]),
    dict(offsets=[0.0, 0.01], positions=[1.0]),
    dict(offsets=[0.0, 0.0], positions=[1.0, 2.0]),
    dict(offsets=[0.0, 0.01], positions=[1.0, math.nan]),
    dict(offsets=[0.0, 0.01], positions=[1.0, 2.0], velocities=[0.0, math.inf]),
])
def test_window_rejects_bad_points(bad: dict) -> None:
    with pytest.raises(ValueError):
        ReferenceWindow.from_points(T0, **bad)


def test_store_lookup_statuses() -> None:
    store = WindowStore(depth=2)
    assert store.lookup(T0, T0 + T_NS)[2] == NO_WINDOW
    traj = make_trajectory("ramp", final=100.0, rate=100.0)  # 100 deg/s from t = 0
    old = uniform_window(traj, 0.0, t0_ns=T0)
    new = uniform_window(traj, 0.02, t0_ns=T0 + 20_000_000)
    store.add(old)
    store.add(new)
    # both cover: the newest is used
    y0, y1, st = store.lookup(T0 + 30_000_000, T0 + 35_000_000)
    assert st == COVERED and y0 == pytest.approx(3.0) and y1 == pytest.approx(3.5)
    # the sample precedes the newest window: the older one covers both
    y0, y1, st = store.lookup(T0 + 19_000_000, T0 + 24_000_000)
    assert st == COVERED and y0 == pytest.approx(1.9)
    # neither covers t_k: t_k + T covered by the newest, first point held
    store2 = WindowStore(depth=1)
    store2.add(new)
    y0, y1, st = store2.lookup(T0 + 18_000_000, T0 + 23_000_000)
    assert st == EARLY and y0 == pytest.approx(2.0) and y1 == pytest.approx(2.3)
    # beyond every window: stale, the newest window's last point held
    end = new.end_ns
    y0, y1, st = store.lookup(end + 1, end + 1 + T_NS)
    assert st == STALE and y0 == y1 == new.positions[-1]
    store.clear()
    assert len(store) == 0 and store.newest is None


def test_store_preview_ahead_of_the_sample_or_none() -> None:
    store = WindowStore(depth=2)
    assert store.preview(T0, T_NS, 4) is None
    traj = make_trajectory("ramp", final=100.0, rate=100.0)  # 100 deg/s from t = 0
    store.add(uniform_window(traj, 0.0, n=51, t0_ns=T0))  # 0.25 s
    got = store.preview(T0 + 30_000_000, T_NS, 4)
    assert got == pytest.approx([3.0, 3.5, 4.0, 4.5, 5.0])
    assert store.lookup(T0 + 30_000_000, T0 + 35_000_000)[:2] == pytest.approx(got[:2])
    # the span must lie in one window: past its end, no preview (the law extrapolates)
    assert store.preview(T0 + 240_000_000, T_NS, 4) is None


def test_hermite_trajectory_through_points() -> None:
    times = [0.0, 0.5, 1.0, 2.0]
    pos = [0.0, 1.0, 0.5, 2.0]
    vel = [0.0, 1.0, -1.0, 0.0]
    traj = HermiteTrajectory(times, pos, vel)
    assert traj.position(np.array(times)) == pytest.approx(pos)
    assert traj.velocity(np.array(times[:-1])) == pytest.approx(vel[:-1])
    assert traj(-1.0) == 0.0 and traj(5.0) == 2.0
    assert traj.velocity(5.0) == 0.0
    # derivative consistent with the position
    t = np.linspace(0.01, 1.99, 50)
    num = (traj.position(t + 1e-6) - traj.position(t - 1e-6)) / 2e-6
    assert traj.velocity(t) == pytest.approx(num, abs=1e-5)
    with pytest.raises(ValueError):
        HermiteTrajectory([0.0, 1.0], [0.0, 1.0], [0.0])


def test_start_blend_continuous() -> None:
    base = make_trajectory("sine", amplitude=20.0, frequency=0.5)
    blend = StartBlend(base, hold=12.0, duration=1.0)
    assert blend(0.0) == pytest.approx(12.0)
    assert float(blend.velocity(0.0)) == 0.0  # starts at rest, not at the sine's 31 deg/s
    assert blend(-0.5) == pytest.approx(12.0) and float(blend.velocity(-0.5)) == 0.0
    for t in (1.0, 1.5, 3.0):
        assert blend(t) == pytest.approx(base(t))
        assert float(blend.velocity(t)) == pytest.approx(float(base.velocity(t)))
    t = np.linspace(0.0, 2.0, 2001)
    assert np.max(np.abs(np.diff(blend.position(t)))) < 0.1  # no jump
    v = blend.velocity(t)
    assert np.max(np.abs(np.diff(v))) < 0.5  # nor in velocity (|accel| < 500 deg/s^2)
    num = np.gradient(blend.position(t), t)
    assert v[1:-1] == pytest.approx(num[1:-1], abs=0.05)  # the velocity is the derivative
    # closed form in the blend: y(0.5) = 12 + beta(0.5) (20 sin(pi/2) - 12) = 12 + 0.5 * 8
    assert blend(0.5) == pytest.approx(16.0)


def test_start_blend_of_a_late_first_sample_asks_for_little() -> None:
    """The first sample 0.22 s after a start (a stalled loop): 3 deg, not the sine's 22.3."""
    base = make_trajectory("sine", amplitude=25.0, frequency=0.8)
    blend = StartBlend(base, hold=0.0, duration=1.0)
    assert base(0.22) == pytest.approx(22.35, abs=0.01)
    assert blend(0.22) == pytest.approx(0.124 * 22.35, abs=0.01)  # beta(0.22) = 0.124
    assert StartBlend(base, hold=12.0, duration=0.0)(0.0) == pytest.approx(0.0)


def test_sample_plain_callable() -> None:
    pos, vel = sample_trajectory(lambda t: 3.0 * t, np.array([0.0, 1.0]))
    assert pos == pytest.approx([0.0, 3.0]) and vel == pytest.approx([3.0, 3.0])


@pytest.mark.parametrize(("kind", "freq"), [("mixed_sine", 0.8), ("sine", 1.0)])
def test_hermite_at_25ms_spacing_is_accurate_for_the_papers_references(kind, freq) -> None:
    """The generator's default point_spacing (25 ms) loses < 1e-5 rad to interpolation."""
    from pam_control.core.reference_window import ReferenceWindow
    from pam_control.core.trajectories import make_trajectory

    kw = {"amplitude": 20.0} if kind == "sine" else {}
    traj = make_trajectory(kind, frequency=freq, **kw)
    deg = np.pi / 180.0
    offsets = np.arange(21) * 0.025
    t0 = 0.37
    window = ReferenceWindow.from_points(
        int(t0 * 1e9), offsets, traj.position(t0 + offsets) * deg,
        traj.velocity(t0 + offsets) * deg)
    t = np.linspace(0.0, 0.5, 2001)
    got = np.array([window(int((t0 + x) * 1e9)) for x in t])
    assert np.max(np.abs(got - traj.position(t0 + t) * deg)) < 1e-5
