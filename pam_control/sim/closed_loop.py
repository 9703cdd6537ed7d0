"""Offline closed loop: a controller and the rig model in simulated time (no ROS, no clock).

The loop reproduces what the ROS graph does in one sample period, with the computing and
communication latency as a parameter instead of a measurement:

1. at ``t_k = t_0 + k·dt`` the rig is advanced to ``t_k`` and the potentiometer ADC is sampled
   (``rig.sample_adc()``, counts);
2. the counts are calibrated exactly as the ``angle_sensor`` node does,
   ``θ = direction · (counts − offset_counts) · rad_per_count`` (offset 2048 counts at θ = 0,
   the pot's electrical range over 4096 counts), and converted to degrees, ``y_k``;
3. ``u_k = controller.step(y_k, y*(t_k), y*(t_k + dt))`` [kPa];
4. the valve setpoints of Eq. 1, ``P1 = P0 + ΔP``, ``P2 = P0 − ΔP`` [Pa], are applied at
   ``t_k + latency`` (the rig is advanced to that instant first; a latency of several periods
   queues the commands in order);
5. an optional load step (Fig. 9) is applied at its time with ``rig.set_load``.

Divergence is detected, flagged in the result and never hidden: a run has *diverged* when the
command stays saturated for :data:`SATURATION_WINDOW_S` without a break, when the true angle
reaches the end stops (within :data:`END_STOP_MARGIN_DEG`), or when a value becomes
non-finite. The run continues to the requested duration either way (except for non-finite
values), so its metrics describe what really happened.
"""

from __future__ import annotations

import math
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, ClassVar, Protocol

import numpy as np

from pam_control.core.joint import (
    ADC_COUNTS,
    ADC_OFFSET_COUNTS,
    AdcCalibration,
    adc_calibration,
    muscle_pressures,
)
from pam_control.core.supervisor import SKIP, ArrayReference, ControlLoop, SupervisorConfig
from pam_control.core.units import DEG_PER_RAD, P0_PA, PA_PER_KPA

__all__ = [
    "ADC_COUNTS",
    "ADC_OFFSET_COUNTS",
    "END_STOP_MARGIN_DEG",
    "SATURATION_WINDOW_S",
    "AdcCalibration",
    "LoadStep",
    "SimResult",
    "adc_calibration",
    "detect_divergence",
    "simulate",
]

SATURATION_WINDOW_S = 1.0
"""A command saturated without a break for this long [s] flags the run as diverged."""
END_STOP_MARGIN_DEG = 0.5
"""The true angle within this distance [deg] of an end stop flags the run as diverged."""


class Controller(Protocol):
    """What :func:`simulate` needs from a controller (``SlidingModeController``, PID...)."""

    def step(self, y: float, y_ref_now: float, y_ref_next: float) -> float:
        """Return ΔP_k [kPa] for the measurement y_k [deg] and references [deg]."""
        ...

    def reset(self) -> None:
        """Forget all state."""
        ...


class Rig(Protocol):
    """What :func:`simulate` needs from the rig model (``pam_control.rig.physics.RigModel``)."""

    t: float
    theta: float

    def reset(self, theta: float = 0.0) -> None:
        """Rest at P0/P0."""
        ...

    def advance_to(self, t: float) -> None:
        """Integrate to simulated time ``t`` [s]."""
        ...

    def sample_adc(self) -> int:
        """Potentiometer counts at ``self.t``."""
        ...

    def set_valve_setpoints(self, p1_pa: float, p2_pa: float) -> None:
        """Regulator setpoints [Pa] from ``self.t`` on."""
        ...

    def set_load(self, mass_kg: float) -> None:
        """Attach a load of ``mass_kg`` [kg] now."""
        ...


def _end_stop_deg(params: Any) -> float | None:
    value = getattr(params, "theta_limit", None)
    return None if value is None else abs(float(value)) * DEG_PER_RAD


@dataclass(frozen=True)
class LoadStep:
    """A load attached during a run (the paper's Fig. 9).

    Attributes
    ----------
    time : float
        When the load is attached, relative to the start of the run [s].
    mass_kg : float
        Load mass [kg] passed to ``rig.set_load``.
    """

    time: float
    mass_kg: float


@dataclass
class SimResult:
    """Recorded signals of one closed-loop run, one entry per sample ``k``.

    Attributes
    ----------
    t : numpy.ndarray
        Sample times relative to the start of the run [s].
    y_ref : numpy.ndarray
        Reference y*_k [deg].
    y : numpy.ndarray
        Measured (calibrated ADC) angle y_k [deg].
    u : numpy.ndarray
        Command ΔP_k [kPa].
    p_hat : numpy.ndarray
        Disturbance estimate p̂_k [deg] (NaN if the controller has none; 0 for SMC).
    e : numpy.ndarray
        Tracking error e_k = y*_k − y_k [deg] (as the controller computed it if it exposes
        ``e``, else from y_ref and y).
    s : numpy.ndarray
        Sliding variable s_k [deg] (NaN if the controller has none).
    theta : numpy.ndarray
        True joint angle at t_k [deg] (not available to the controller).
    dt, latency, duration : float
        Sample time, command latency and requested duration [s].
    diverged : bool
        Whether a divergence criterion fired (see the module docstring).
    divergence_reason : str or None
        Which criterion fired first.
    divergence_time : float or None
        When it fired [s].
    load_step : LoadStep or None
        The load step applied, if any.
    u_min, u_max : float
        Command limits used for the saturation criteria [kPa].
    wall_time : float
        Wall-clock time of the run [s].
    extra : dict
        Free-form additions of other producers (e.g. graph-mode latency statistics).
    """

    t: np.ndarray
    y_ref: np.ndarray
    y: np.ndarray
    u: np.ndarray
    p_hat: np.ndarray
    e: np.ndarray
    s: np.ndarray
    theta: np.ndarray
    dt: float
    latency: float
    duration: float
    diverged: bool = False
    divergence_reason: str | None = None
    divergence_time: float | None = None
    load_step: LoadStep | None = None
    u_min: float = -200.0
    u_max: float = 200.0
    wall_time: float = 0.0
    extra: dict[str, Any] = field(default_factory=dict)

    @property
    def n(self) -> int:
        """Number of samples."""
        return int(self.t.size)

    COLUMNS: ClassVar[tuple[str, ...]] = ("t", "y_ref", "y", "u", "p_hat", "e", "s", "theta")

    def as_array(self) -> np.ndarray:
        """Return the signals as an ``(n, 8)`` array in :attr:`COLUMNS` order."""
        return np.column_stack([getattr(self, name) for name in self.COLUMNS])

    def to_csv(self, path: str) -> None:
        """Write the signals as CSV with a header row (units: s, deg, kPa).

        Parameters
        ----------
        path : str
            Output file.
        """
        header = "t_s,y_ref_deg,y_deg,u_kpa,p_hat_deg,e_deg,s_deg,theta_true_deg"
        np.savetxt(path, self.as_array(), delimiter=",", header=header, comments="", fmt="%.6g")


def simulate(
    controller: Controller,
    rig: Rig,
    trajectory: Callable[[float], float],
    duration: float,
    dt: float = 0.005,
    latency: float = 0.0005,
    load_step: LoadStep | tuple[float, float] | None = None,
    seed: int | None = None,
    *,
    reset: bool = True,
    calibration: AdcCalibration | None = None,
    p0_pa: float | None = None,
    supervisor: SupervisorConfig | None = None,
) -> SimResult:
    """Run ``controller`` against ``rig`` tracking ``trajectory`` for ``duration`` seconds.

    Parameters
    ----------
    controller : Controller
        Object with ``step(y, y_ref_now, y_ref_next) -> ΔP`` [deg in, kPa out] and
        ``reset()``; ``e``, ``s``, ``p_hat``, ``u_min``, ``u_max`` are recorded when present.
    rig : Rig
        Rig model in simulated time (``RigModel``), or a ``RigParams`` from which a
        ``RigModel(params, seed=seed or 0)`` is built.
    trajectory : callable
        ``θ*(t)`` [deg] for ``t`` relative to the start of the run; if it has a vectorised
        ``position`` method, the reference is precomputed with it.
    duration : float
        Length of the run [s]; ``round(duration/dt)`` samples are taken.
    dt : float
        Sample time [s] (5 ms in the paper).
    latency : float
        Delay from the sample at ``t_k`` to the valve setpoints [s], ≥ 0. Under ``dt`` the
        command of sample k acts before sample k+1; a longer latency queues commands.
    load_step : LoadStep or (time, mass_kg) or None
        Attach a load during the run (Fig. 9).
    seed : int or None
        Seed of the rig's noise when a fresh rig is built from ``RigParams``; with a
        ``RigModel`` instance it is passed to ``rig.reseed(seed)`` if the rig has it, and a
        ``ValueError`` is raised otherwise (the seed is fixed at construction then).
    reset : bool
        Reset the rig (rest at θ = 0, P0/P0) and the controller first.
    calibration : AdcCalibration or None
        ADC calibration; default from the rig's parameters (:func:`adc_calibration`).
    p0_pa : float or None
        Mean pressure P0 of Eq. 1 [Pa]; default ``rig.params.p0``, else 200 kPa.
    supervisor : SupervisorConfig or None
        The node's supervision (stops, plausibility, re-entry) in the loop; default
        :meth:`SupervisorConfig.unsupervised` (bookkeeping only: the experiments flag a
        divergence from the recorded run instead of stopping it). Either way the samples go
        through the same :class:`~pam_control.core.supervisor.ControlLoop` as in the node.

    Returns
    -------
    SimResult
        The recorded run, with the divergence flags.

    Raises
    ------
    ValueError
        Non-positive ``dt``/``duration``, negative ``latency``, or ``seed`` not applicable.
    """
    load_step = _check_run(dt, duration, latency, load_step)
    rig = _prepared_rig(rig, seed)
    params = getattr(rig, "params", None)
    cal = adc_calibration(params) if calibration is None else calibration
    if p0_pa is None:
        p0_pa = float(getattr(params, "p0", P0_PA))
    u_min = float(getattr(controller, "u_min", -200.0))
    u_max = float(getattr(controller, "u_max", 200.0))
    if reset:
        rig.reset()
        controller.reset()
    n = int(round(duration / dt))
    t_rel = np.arange(n + 1) * dt
    refs = _reference_samples(trajectory, t_rel)
    period_ns = round(dt * 1e9)
    sup = supervisor or SupervisorConfig.unsupervised(dt, max(abs(u_min), abs(u_max)) * PA_PER_KPA)
    loop = ControlLoop(controller, sup, ArrayReference(refs, 0, period_ns), resume=not reset)
    wall0 = time.perf_counter()
    rec, nonfinite_at = _run_samples(loop, rig, refs, n, dt, latency, load_step, p0_pa, cal)
    wall = time.perf_counter() - wall0
    m = len(rec["y"])
    arr = {k: np.asarray(v, dtype=float) for k, v in rec.items()}
    if nonfinite_at is not None:
        diverged, reason, div_time = True, "non-finite state", nonfinite_at * dt
    else:
        diverged, reason, div_time = detect_divergence(arr["u"], arr["theta"], dt, u_min, u_max,
                                                       _end_stop_deg(params))
    return SimResult(
        t=t_rel[:m].copy(), y_ref=np.asarray(refs[:m], dtype=float), y=arr["y"], u=arr["u"],
        p_hat=arr["p_hat"], e=arr["e"], s=arr["s"], theta=arr["theta"], dt=float(dt),
        latency=float(latency), duration=float(duration), diverged=diverged,
        divergence_reason=reason, divergence_time=div_time, load_step=load_step, u_min=u_min,
        u_max=u_max, wall_time=wall,
    )


def _check_run(dt: float, duration: float, latency: float,
               load_step: LoadStep | tuple[float, float] | None) -> LoadStep | None:
    """Validate the run's timing; return the load step as a :class:`LoadStep`."""
    if not (dt > 0.0 and math.isfinite(dt)):
        raise ValueError(f"dt: must be a positive finite sample time (got {dt!r})")
    if not (duration > 0.0 and math.isfinite(duration)):
        raise ValueError(f"duration: must be positive and finite (got {duration!r})")
    if not (latency >= 0.0 and math.isfinite(latency)):
        raise ValueError(f"latency: must be >= 0 and finite (got {latency!r})")
    if load_step is not None and not isinstance(load_step, LoadStep):
        load_step = LoadStep(float(load_step[0]), float(load_step[1]))
    return load_step


def _prepared_rig(rig: Any, seed: int | None) -> Any:
    """Return a ``RigModel`` for ``rig`` (built from ``RigParams`` if needed), reseeded."""
    if not hasattr(rig, "advance_to"):
        from pam_control.rig.physics import RigModel

        return RigModel(rig, seed=0 if seed is None else int(seed))
    if seed is not None:
        reseed = getattr(rig, "reseed", None)
        if not callable(reseed):
            raise ValueError("seed: this rig takes its seed at construction; build a new one")
        reseed(int(seed))
    return rig


def _reference_samples(trajectory: Callable[[float], float], t_rel: np.ndarray) -> list[float]:
    """θ*(t) [deg] at the run's sample times (vectorised when the trajectory allows)."""
    position = getattr(trajectory, "position", None)
    if callable(position):
        ref = np.asarray(position(t_rel), dtype=float).reshape(-1)
        if ref.size != t_rel.size:
            ref = np.full(t_rel.size, 0.0) + ref
        return ref.tolist()
    return [float(trajectory(float(tk))) for tk in t_rel]


def _run_samples(loop: ControlLoop, rig: Any, refs: list[float], n: int, dt: float,
                 latency: float, load_step: LoadStep | None, p0_pa: float,
                 cal: AdcCalibration) -> tuple[dict[str, list[float]], int | None]:
    """Run the sample loop (module docstring, steps 1-5).

    Returns the records and the index of the sample whose state was non-finite, if one ended
    the run.
    """
    controller = loop.controller
    terms = getattr(controller, "active", controller)
    has_e, has_s, has_p = (hasattr(terms, k) for k in ("e", "s", "p_hat"))
    rec: dict[str, list[float]] = {k: [] for k in ("y", "u", "e", "s", "p_hat", "theta")}
    nan = math.nan
    cal_off, cal_gain = cal.offset_counts, cal.gain_rad * DEG_PER_RAD
    period_ns = round(dt * 1e9)
    advance, sample, setp = rig.advance_to, rig.sample_adc, rig.set_valve_setpoints
    pending: deque[tuple[float, float]] = deque()
    t0 = float(rig.t)
    load_at = None if load_step is None else t0 + load_step.time
    u_hold = 0.0
    nonfinite_at: int | None = None
    for k in range(n):
        tk = t0 + k * dt
        if load_at is not None and load_at <= tk:
            # The load arrives between samples: advance to its instant first.
            _drain(pending, load_at, advance, setp, p0_pa)
            advance(max(load_at, float(rig.t)))
            rig.set_load(load_step.mass_kg)  # type: ignore[union-attr]
            load_at = None
        _drain(pending, tk, advance, setp, p0_pa)
        advance(tk)
        theta_deg = rig.theta * DEG_PER_RAD
        y = (sample() - cal_off) * cal_gain
        if not (math.isfinite(y) and math.isfinite(theta_deg)):
            nonfinite_at = k
            break
        tick = loop.step(k * period_ns, y)
        u = u_hold = u_hold if tick.kind == SKIP else tick.u
        terms = getattr(controller, "active", controller)
        rec["y"].append(y)
        rec["u"].append(u)
        rec["theta"].append(theta_deg)
        rec["e"].append(terms.e if has_e else refs[k] - y)
        rec["s"].append(terms.s if has_s else nan)
        rec["p_hat"].append(terms.p_hat if has_p else nan)
        pending.append((tk + latency, u))
        if latency < dt and pending:
            t_apply, u_apply = pending.popleft()
            advance(t_apply)
            setp(*muscle_pressures(u_apply * PA_PER_KPA, p0_pa))
    _drain(pending, t0 + n * dt, advance, setp, p0_pa)
    if nonfinite_at is None:
        advance(t0 + n * dt)
    return rec, nonfinite_at


def detect_divergence(
    u: np.ndarray,
    theta_deg: np.ndarray,
    dt: float,
    u_min: float,
    u_max: float,
    end_stop_deg: float | None,
) -> tuple[bool, str | None, float | None]:
    """Apply the divergence criteria of the module docstring to a recorded run.

    Parameters
    ----------
    u : ndarray
        Commands ΔP_k [kPa], one per sample.
    theta_deg : ndarray
        True joint angle at each sample [deg].
    dt : float
        Sample time [s].
    u_min, u_max : float
        Command limits [kPa]; a command at or beyond one counts as saturated.
    end_stop_deg : float or None
        Angle of the end stops [deg]; ``None`` disables the end-stop criterion.

    Returns
    -------
    tuple
        ``(diverged, reason, time)``; time [s] from the first sample of the saturated
        stretch, or of the sample at the end stop, whichever came first.
    """
    first: list[tuple[int, str]] = []
    need = max(1, int(round(SATURATION_WINDOW_S / dt)))
    sat = (u <= u_min) | (u >= u_max)
    if sat.size >= need:
        run_len = np.convolve(sat.astype(np.int64), np.ones(need, dtype=np.int64), "valid")
        hits = np.flatnonzero(run_len >= need)
        if hits.size:
            first.append((int(hits[0]) + need - 1,
                          f"command saturated for {SATURATION_WINDOW_S:g} s"))
    if end_stop_deg is not None:
        hits = np.flatnonzero(np.abs(theta_deg) >= end_stop_deg - END_STOP_MARGIN_DEG)
        if hits.size:
            first.append((int(hits[0]), "joint reached an end stop"))
    if not first:
        return False, None, None
    k, reason = min(first, key=lambda item: (item[0], item[1] != "joint reached an end stop"))
    if reason.startswith("command saturated"):
        return True, reason, (k - need + 1) * dt
    return True, reason, k * dt


def _drain(
    pending: deque[tuple[float, float]],
    t_until: float,
    advance: Callable[[float], None],
    setp: Callable[[float, float], None],
    p0_pa: float,
) -> None:
    """Apply the queued commands due strictly before ``t_until`` (Eq. 1, in Pa)."""
    while pending and pending[0][0] < t_until - 1e-12:
        t_apply, u_apply = pending.popleft()
        advance(t_apply)
        setp(*muscle_pressures(u_apply * PA_PER_KPA, p0_pa))
