r"""Robustness check of a sliding-mode law against an identified model (pure, no rclpy).

Given the identified ARX model (Eq. 9), the regulator dead time and lag, and a law's
settings, :func:`robustness_check` builds the *linearised* closed loop (no saturation, the
law's non-adaptive part, i.e. :math:`\hat p = 0`; the adaptation is slow and bounded) around
a family of "true" plants and reports its spectral radius, plus two margins:

* true plant: the continuous equivalent of the model (:func:`~pam_control.core.sysid.
  arx_to_continuous`, Eq. 8) with its gain scaled by ``gain`` (0.6–1.4), loaded or not, a
  first-order regulator lag (``lag × 0.5–1.5``) and an integer dead time (``± 1`` sample),
  discretised exactly (zero-order hold, matrix exponential);
* loaded: the paper's 5 kg at 30 mm adds :math:`m L^2 = 4.5\cdot10^{-3}` kg m² to the
  ``paper`` rig's :math:`J = 5.28\cdot10^{-3}`: :math:`c_1, c_2, c_3` are all scaled by
  :math:`J/(J + m L^2)` = ``load_inertia_ratio`` (0.54; the arm is horizontal at
  :math:`\theta = 0`, so gravity adds no stiffness there, only a constant torque, which the
  linearisation drops);
* closed loop: the law's own ``step`` is probed with unit states (it is linear without
  saturation and with :math:`\hat p = 0`), so the check analyses exactly the code that runs;
* margins (nominal plant): ``gain_margin`` = the largest plant-gain factor (searched to 10)
  with spectral radius < 1, ``delay_margin`` = extra samples of dead time tolerated (to 20).

Verdict: ``"safe"`` if every grid point is stable and the nominal margins are at least
1.5 (gain) and 1 sample (delay); ``"marginal"`` if every grid point is stable but a margin is
smaller; ``"unsafe"`` otherwise.
"""

from __future__ import annotations

import copy
import itertools
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from pam_control.core.sysid import _expm, arx_to_continuous

__all__ = ["LOAD_INERTIA_RATIO", "RobustnessResult", "closed_loop_radius", "robustness_check"]

LOAD_INERTIA_RATIO = 5.2755e-3 / (5.2755e-3 + 5.0 * 0.030**2)
"""J/(J + m L^2) of the ``paper`` rig with the 5 kg load at 30 mm [-] (≈ 0.54)."""


@dataclass(frozen=True)
class RobustnessResult:
    """Result of :func:`robustness_check`.

    Attributes
    ----------
    verdict : str
        ``"safe"``, ``"marginal"`` or ``"unsafe"``.
    max_radius : float
        Largest closed-loop spectral radius over the grid [-] (< 1: stable).
    nominal_radius : float
        Spectral radius on the nominal plant [-].
    gain_margin : float
        Largest plant-gain factor still stable (nominal timing) [-].
    delay_margin : int
        Extra dead-time samples still stable (nominal gain) [samples].
    worst : dict
        Grid point of ``max_radius`` (gain, lag, dead-time samples, loaded).
    grid : list of dict
        Every grid point with its radius.
    """

    verdict: str
    max_radius: float
    nominal_radius: float
    gain_margin: float
    delay_margin: int
    worst: dict[str, Any]
    grid: list[dict[str, Any]] = field(repr=False)


def _plant(a: Sequence[float], b: Sequence[float], dt: float, gain: float, lag: float,
           delay: int, inertia_ratio: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Discrete state-space (A, B, C) of the true plant: Eq. 8 behind lag and delay."""
    c1, c2, c3 = arx_to_continuous(a[0], a[1], b[0], b[1], dt)
    c1, c2, c3 = c1 * gain * inertia_ratio, c2 * inertia_ratio, c3 * inertia_ratio
    if lag > 0.0:
        ac = np.array([[0.0, 1.0, 0.0], [-c3, -c2, c1], [0.0, 0.0, -1.0 / lag]])
        bc = np.array([0.0, 0.0, 1.0 / lag])
    else:
        ac = np.array([[0.0, 1.0], [-c3, -c2]])
        bc = np.array([0.0, c1])
    nx = ac.shape[0]
    aug = np.zeros((nx + 1, nx + 1))
    aug[:nx, :nx] = ac
    aug[:nx, nx] = bc
    e = _expm(aug * dt)
    ad, bd = e[:nx, :nx], e[:nx, nx]
    # append the dead-time delay line (u_{k-1} ... u_{k-delay})
    n = nx + delay
    a_full = np.zeros((n, n))
    b_full = np.zeros(n)
    a_full[:nx, :nx] = ad
    if delay == 0:
        b_full[:nx] = bd
    else:
        a_full[:nx, n - 1] = bd  # oldest delayed command drives the plant
        b_full[nx] = 1.0
        for i in range(nx + 1, n):
            a_full[i, i - 1] = 1.0
    c = np.zeros(n)
    c[0] = 1.0
    return a_full, b_full, c


def _state_access(ctrl: Any) -> tuple[Callable[[], list[float]], Callable[[list[float]], None]]:
    """Get/set the flat linear state of a SlidingModeController or RecedingHorizonSMC."""
    names = [n for n in ("_yh", "_xh", "_vh", "_uh", "_y_past", "_u_past") if hasattr(ctrl, n)]
    scalars = [n for n in ("_e_prev", "_dh") if hasattr(ctrl, n)]
    if hasattr(ctrl, "_filter"):  # RecedingHorizonSMC: only the states its step reads
        names.remove("_yh" if ctrl._filter else "_xh")
        if not (ctrl._filter and ctrl._sd > 0.0):
            scalars.remove("_dh")

    def get() -> list[float]:
        out: list[float] = []
        for n in names:
            out.extend(getattr(ctrl, n))
        out.extend(getattr(ctrl, n) for n in scalars)
        return out

    def put(x: list[float]) -> None:
        i = 0
        for n in names:
            ln = len(getattr(ctrl, n))
            setattr(ctrl, n, list(x[i:i + ln]))
            i += ln
        for n in scalars:
            setattr(ctrl, n, x[i])
            i += 1

    return get, put


def closed_loop_radius(make_controller: Callable[[], Any], a: Sequence[float],
                       b: Sequence[float], dt: float, gain: float, lag: float, delay: int,
                       inertia_ratio: float = 1.0) -> float:
    r"""Return the spectral radius of the linearised loop (controller from ``make_controller``).

    The controller must be non-adaptive (or is treated with :math:`\hat p = 0`); its
    command limits are widened so that nothing saturates, and an input-gain estimate is
    frozen at the identified gain.
    """
    ctrl = make_controller()
    ctrl._u_min, ctrl._u_max = -1e12, 1e12
    freeze = getattr(ctrl, "freeze_gain_estimate", None)
    if freeze is not None:  # linearised at the identified gain (the estimate starts there)
        freeze()
    ctrl.step(0.0, 0.0, 0.0)  # leave the first-sample special case
    get, put = _state_access(ctrl)
    base = copy.deepcopy(ctrl)
    a_p, b_p, c_p = _plant(a, b, dt, gain, lag, delay, inertia_ratio)
    npl = a_p.shape[0]
    nc = len(get())
    n = npl + nc
    f = np.zeros((n, n))
    for j in range(n):
        z = np.zeros(n)
        z[j] = 1.0
        c = copy.deepcopy(base)
        g2, p2 = _state_access(c)
        p2(list(z[npl:]))
        x = z[:npl]
        y = float(c_p @ x)
        u = c.step(y, 0.0, 0.0)
        f[:npl, j] = a_p @ x + b_p * u
        f[npl:, j] = g2()
    return float(np.max(np.abs(np.linalg.eigvals(f))))


def robustness_check(make_controller: Callable[[], Any], a: Sequence[float],
                     b: Sequence[float], dead_time: float, lag_tau: float, *,
                     dt: float = 0.005, gains: Sequence[float] = (0.6, 1.0, 1.4),
                     lag_factors: Sequence[float] = (0.5, 1.0, 1.5),
                     delay_offsets: Sequence[int] = (-1, 0, 1),
                     load_inertia_ratio: float = LOAD_INERTIA_RATIO) -> RobustnessResult:
    """Spectral radius over the uncertainty grid, margins and a verdict (module docstring).

    Parameters
    ----------
    make_controller : callable
        ``() -> controller`` built with the settings to check (e.g.
        ``lambda: make_rh_smc(a=a, b=b, dead_time=..., lag_tau=...)``); non-adaptive form.
    a, b : sequence of float
        Identified ARX(2, 2) model [-], [deg/kPa].
    dead_time, lag_tau : float
        Identified regulator dead time and lag [s] (nominal true plant).
    dt : float
        Sample time [s].
    gains, lag_factors, delay_offsets : sequences
        The grid (defaults: issue 10's).
    load_inertia_ratio : float
        :math:`J/(J + m L^2)` of the loaded rig [-].

    Returns
    -------
    RobustnessResult
        Radius per grid point, margins, verdict.
    """
    if not (dt > 0.0 and dead_time >= 0.0 and lag_tau >= 0.0):
        raise ValueError("dt must be > 0, dead_time and lag_tau >= 0")
    d0 = int(round(dead_time / dt))
    grid = []
    for g, lf, dd, loaded in itertools.product(gains, lag_factors, delay_offsets, (False, True)):
        delay = d0 + dd
        if delay < 0:
            continue
        r = closed_loop_radius(make_controller, a, b, dt, g, lag_tau * lf, delay,
                               load_inertia_ratio if loaded else 1.0)
        grid.append({"gain": g, "lag": lag_tau * lf, "delay_samples": delay, "loaded": loaded,
                     "radius": r})
    nominal = closed_loop_radius(make_controller, a, b, dt, 1.0, lag_tau, d0)
    worst = max(grid, key=lambda p: p["radius"])
    # gain margin: bisection on the factor (stable at 1 assumed if nominal < 1)
    gm = 0.0
    if nominal < 1.0:
        lo, hi = 1.0, 10.0
        if closed_loop_radius(make_controller, a, b, dt, hi, lag_tau, d0) < 1.0:
            gm = hi
        else:
            for _ in range(12):
                mid = 0.5 * (lo + hi)
                if closed_loop_radius(make_controller, a, b, dt, mid, lag_tau, d0) < 1.0:
                    lo = mid
                else:
                    hi = mid
            gm = lo
    dm = -1
    if nominal < 1.0:
        dm = 0
        for extra in range(1, 21):
            if closed_loop_radius(make_controller, a, b, dt, 1.0, lag_tau, d0 + extra) >= 1.0:
                break
            dm = extra
    all_stable = worst["radius"] < 1.0
    if all_stable and gm >= 1.5 and dm >= 1:
        verdict = "safe"
    elif all_stable:
        verdict = "marginal"
    else:
        verdict = "unsafe"
    return RobustnessResult(verdict, float(worst["radius"]), nominal, gm, dm, dict(worst), grid)


def robustness_report(a: Sequence[float], b: Sequence[float], dead_time: float,
                      lag_tau: float, dt: float = 0.005) -> str:
    """Return a Markdown section: the rig-matched law's robustness on an identified model.

    Checks the receding-horizon SMC (the non-adaptive part of ``rh_afsmc``/``rh_smc``) with
    its default settings and with :data:`~pam_control.core.rh_smc.ROBUST_SETTINGS` over the
    grid of :func:`robustness_check` (dead time ± 1 sample, lag × 0.5–1.5, gain 0.6–1.4,
    unloaded and loaded), and the paper's SMC for comparison; recommends settings.
    """
    from pam_control.core.controllers import make_smc
    from pam_control.core.rh_smc import ROBUST_SETTINGS, make_rh_smc

    cases = (
        ("rh_smc / rh_afsmc, defaults", {}),
        ("rh_smc / rh_afsmc, ROBUST_SETTINGS", dict(ROBUST_SETTINGS)),
    )
    rows = []
    results = {}
    for label, extra in cases:
        res = robustness_check(
            lambda extra=extra: make_rh_smc(a=list(a), b=list(b), dead_time=dead_time,
                                            lag_tau=lag_tau, dt=dt, **extra),
            a, b, dead_time, lag_tau, dt=dt)
        results[label] = (res, extra)
        rows.append(f"| {label} | {res.verdict} | {res.nominal_radius:.3f} | "
                    f"{res.max_radius:.3f} | {res.gain_margin:.2f} | {res.delay_margin} |")
    paper = robustness_check(lambda: make_smc(a=list(a), b=list(b), dt=dt), a, b, dead_time,
                             lag_tau, dt=dt)
    rows.append(f"| paper's SMC (Eq. 16), for comparison | {paper.verdict} | "
                f"{paper.nominal_radius:.3f} | {paper.max_radius:.3f} | "
                f"{paper.gain_margin:.2f} | {paper.delay_margin} |")
    default_res = results[cases[0][0]][0]
    if default_res.verdict == "safe":
        advice = "The defaults are safe over the whole grid: run `mode:=rh_afsmc` as it is."
    elif results[cases[1][0]][0].verdict != "unsafe":
        advice = ("The defaults are not stable over the whole grid; set the robust settings "
                  "(" + ", ".join(f"`rh_afsmc.{k}: {v}`" for k, v in ROBUST_SETTINGS.items())
                  + ") before the first run.")
    else:
        advice = ("Neither setting is stable over the whole uncertainty grid: check the "
                  "identification (validation fit, dead time) before running on the rig.")
    caveat = ("This check is linear: friction, backlash and the adaptive part are not in it. "
              "Offline on the `realistic` rig the defaults diverged when the model's "
              "gain was 0.6 times the true one, the robust settings did not "
              "(`test/test_rig_matched_robustness.py`): if the identified gain is uncertain "
              "by that much, start with the robust settings.")
    return "\n".join([
        "Linearised closed loop (saturation off, adaptive part off) of the identified plant with"
        " the identified dead time and lag, over dead time ± 1 sample, lag × 0.5–1.5, gain "
        "0.6–1.4, unloaded and with the 5 kg load (inertia ratio "
        f"{LOAD_INERTIA_RATIO:.2f}). Spectral radius < 1 is stable.", "",
        "| law | verdict | radius (nominal) | radius (worst) | gain margin | delay margin "
        "[samples] |", "|---|---|---|---|---|---|", *rows, "", advice, "", caveat, ""])
