"""Offline runner of the paper's experiments: controller core and rig model in simulated time.

Each :class:`~pam_control.experiments.scenarios.RunSpec` becomes one
:func:`pam_control.sim.closed_loop.simulate` run on a fresh ``RigModel(load_preset(...),
seed=spec.seed)`` with a fresh controller built with the Table 2 gains, so a run depends on
its spec only: the same spec and seed give identical numbers, in any order and in any worker
process. Never imports rclpy.

Evaluation (:func:`evaluate`) applies the package's single definitions
(:mod:`pam_control.core.metrics`): RMSE, maximum error and chattering after
``T_settle = max(5 s, 2/f)``; for the Fig. 9 scenario also the load-step recovery.
"""

from __future__ import annotations

import math
import multiprocessing
import os
import signal
import time
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from typing import Any

import numpy as np

from pam_control.core import metrics
from pam_control.experiments.scenarios import RunSpec
from pam_control.sim.closed_loop import LoadStep, SimResult, simulate

__all__ = [
    "RunOutcome",
    "build_controller",
    "build_rig",
    "evaluate",
    "load_step_mass",
    "map_in_processes",
    "run_all",
    "run_spec",
]

PresetLoader = Callable[[str], Any]


def _default_loader(name: str) -> Any:
    from pam_control.rig.presets import load_preset

    return load_preset(name)


OFFLINE_VARIANTS: dict[str, tuple[str, dict[str, Any]]] = {
    "afsmc": ("afsmc", {"afsmc.update_weights": "current"}),
    "afsmc_prev": ("afsmc", {"afsmc.update_weights": "previous"}),
}
"""Experiment names that are a registry mode with fixed parameters: ``afsmc`` is the paper's
law as printed (Eq. 21 on W(s_k)); ``afsmc_prev`` is the nodes' default (W(s_k-1))."""


def controller_names() -> tuple[str, ...]:
    """Every controller the experiments can run: the variants, then the registry's modes."""
    from pam_control.core.registry import REGISTRY

    return (*OFFLINE_VARIANTS, *(m for m in REGISTRY.names if m not in OFFLINE_VARIANTS))


_IDENTIFIED: dict[str, dict[str, Any]] = {}


def identified_model(preset: str) -> dict[str, Any]:
    """Return the identify tool's parameters for rig preset ``preset`` (cached per process).

    ``model.a``, ``model.b``, ``model.dead_time`` (latency included), ``model.lag_tau``, as
    ``identify --offline --preset <preset>`` writes them (default experiment, rig seed 0): the
    modes that model the rig run on what a rig owner would identify, never on the preset's
    true values or on Table 1.

    Raises
    ------
    RuntimeError
        If the identification is rejected (the report of ``identify --offline`` says why).
    """
    if preset not in _IDENTIFIED:
        from pam_control.identify.offline import identify_rig

        model = identify_rig(_default_loader(preset))
        if model is None:
            raise RuntimeError(f"identification of preset {preset!r} was rejected: run "
                               f"'identify --offline --preset {preset}' for the report")
        _IDENTIFIED[preset] = model
    return dict(_IDENTIFIED[preset])


def uses_identified_model(name: str) -> bool:
    """Whether controller ``name`` models the rig's timing (it runs on the identified file)."""
    from pam_control.core.registry import REGISTRY

    mode = OFFLINE_VARIANTS.get(name, (name, {}))[0]
    return "model.dead_time" in REGISTRY[mode].uses


def build_controller(name: str, **overrides: Any) -> Any:
    """Build a controller from the registry, with the Table 2 gains (the defaults).

    Parameters
    ----------
    name : str
        A registry mode (:mod:`pam_control.core.registry`) or a variant of
        :data:`OFFLINE_VARIANTS`.
    **overrides
        Parameter values by name (``afsmc.phi``, ``model.a``, ...; for the modes that model
        the rig, :func:`identified_model`).

    Returns
    -------
    object
        A fresh controller.

    Raises
    ------
    ValueError
        Unknown controller name.
    """
    from pam_control.core.registry import REGISTRY, default_values

    if name not in controller_names():
        raise ValueError(f"controller: unknown {name!r} (allowed: "
                         f"{', '.join(controller_names())})")
    mode, fixed = OFFLINE_VARIANTS.get(name, (name, {}))
    return REGISTRY[mode].build({**default_values(), **fixed, **overrides})


def build_rig(spec: RunSpec, preset_loader: PresetLoader | None = None) -> Any:
    """Build a fresh ``RigModel`` for ``spec`` (preset ``spec.rig_preset``, ``spec.seed``).

    Parameters
    ----------
    spec : RunSpec
        The run.
    preset_loader : callable, optional
        ``name -> RigParams`` (default :func:`pam_control.rig.presets.load_preset`).

    Returns
    -------
    RigModel
        The rig at rest.
    """
    from pam_control.rig.physics import RigModel

    loader = preset_loader or _default_loader
    return RigModel(loader(spec.rig_preset), seed=spec.seed)


def load_step_mass(spec: RunSpec, preset_loader: PresetLoader | None = None) -> float:
    """Mass [kg] attached by the Fig. 9 load step: that of the ``<preset>_load`` preset.

    Parameters
    ----------
    spec : RunSpec
        The run (its base preset is used).
    preset_loader : callable, optional
        ``name -> RigParams``.

    Returns
    -------
    float
        ``load_preset(f"{spec.preset}_load").load_mass`` [kg].
    """
    loader = preset_loader or _default_loader
    return float(loader(f"{spec.preset}_load").load_mass)


@dataclass
class RunOutcome:
    """The evaluated result of one run.

    Attributes
    ----------
    spec : RunSpec
        What was run.
    metrics : dict
        ``t_settle`` [s], ``rmse``, ``max_abs`` [deg] (of the measured error),
        ``rmse_true`` [deg] (of ``y* − θ_true``), ``chattering`` [kPa/s], ``n`` (settled
        samples), ``saturation`` (share of settled samples at a command limit),
        ``diverged`` (bool), ``divergence_reason`` (str or None), ``divergence_time`` [s].
    load_step : dict or None
        For the Fig. 9 scenario: ``time`` [s], ``mass_kg`` and the fields of
        :func:`pam_control.core.metrics.load_step_recovery`.
    result : SimResult or None
        The recorded signals (``None`` when not kept).
    wall_time : float
        Wall-clock time of the simulation [s].
    """

    spec: RunSpec
    metrics: dict[str, Any]
    load_step: dict[str, Any] | None
    result: SimResult | None
    wall_time: float


def evaluate(spec: RunSpec, result: SimResult) -> tuple[dict[str, Any], dict[str, Any] | None]:
    """Compute the metrics of a run with the package's definitions.

    Parameters
    ----------
    spec : RunSpec
        The run (frequency for ``T_settle``, load step).
    result : SimResult
        Its signals (offline or recorded from the ROS graph).

    Returns
    -------
    tuple of dict
        ``(metrics, load_step)``; see :class:`RunOutcome`.
    """
    freq = spec.scenario.frequency
    summary = metrics.tracking_summary(result.t, result.e, result.u, result.dt, frequency=freq)
    mask = metrics.settled_mask(result.t, summary["t_settle"])
    summary["saturation"] = metrics.saturation_fraction(
        result.u, result.u_min, result.u_max, mask
    )
    summary["rmse_true"] = metrics.rmse(result.y_ref - result.theta, mask)
    summary["diverged"] = bool(result.diverged)
    summary["divergence_reason"] = result.divergence_reason
    summary["divergence_time"] = result.divergence_time
    load: dict[str, Any] | None = None
    if result.load_step is not None:
        load = {"time": result.load_step.time, "mass_kg": result.load_step.mass_kg}
        load.update(
            metrics.load_step_recovery(result.t, result.e, result.load_step.time, frequency=freq)
        )
        if result.diverged:
            # A diverged run has not recovered, whatever its envelope says.
            load["recovered"] = False
            load["recovery_time"] = None
    return summary, load


def run_spec(
    spec: RunSpec, *, keep_signals: bool = True, preset_loader: PresetLoader | None = None
) -> RunOutcome:
    """Simulate one run and evaluate it.

    Parameters
    ----------
    spec : RunSpec
        The run.
    keep_signals : bool
        Keep the :class:`SimResult` (for figures and CSV).
    preset_loader : callable, optional
        ``name -> RigParams`` (default :func:`pam_control.rig.presets.load_preset`).

    Returns
    -------
    RunOutcome
        Metrics, load-step figures and (optionally) the signals.
    """
    rig = build_rig(spec, preset_loader)
    model = identified_model(spec.preset) if uses_identified_model(spec.controller) else {}
    controller = build_controller(spec.controller, **model)
    traj = spec.scenario.trajectory(spec.amplitude)
    load_step = None
    if spec.load_step_time is not None:
        load_step = LoadStep(spec.load_step_time, load_step_mass(spec, preset_loader))
    t0 = time.perf_counter()
    result = simulate(
        controller, rig, traj, spec.duration, dt=spec.dt, latency=spec.latency,
        load_step=load_step,
    )
    wall = time.perf_counter() - t0
    summary, load = evaluate(spec, result)
    return RunOutcome(spec, summary, load, result if keep_signals else None, wall)


def _run_spec_worker(args: tuple[RunSpec, bool]) -> RunOutcome:
    return run_spec(args[0], keep_signals=args[1])


def run_all(
    specs: Sequence[RunSpec],
    *,
    jobs: int = 1,
    keep_signals: bool = True,
    progress: Callable[[RunOutcome], None] | None = None,
    preset_loader: PresetLoader | None = None,
) -> list[RunOutcome]:
    """Run all specs (in order), optionally in ``jobs`` worker processes.

    The numbers do not depend on ``jobs``: each run builds its own rig and controller from
    its spec and seed.

    Parameters
    ----------
    specs : sequence of RunSpec
        The runs.
    jobs : int
        Worker processes (1: in this process; 0: one per CPU).
    keep_signals : bool
        Keep the signals of each run.
    progress : callable, optional
        Called with each finished :class:`RunOutcome`, in order.
    preset_loader : callable, optional
        ``name -> RigParams``; only with ``jobs == 1``.

    Returns
    -------
    list of RunOutcome
        One per spec, in order.

    Raises
    ------
    ValueError
        ``jobs < 0``, or a custom ``preset_loader`` with several jobs.
    KeyboardInterrupt
        Passed on after the worker processes were ended (none keeps running).
    concurrent.futures.process.BrokenProcessPool
        A worker process ended abruptly (killed from outside).
    """
    if jobs < 0:
        raise ValueError(f"jobs: must be >= 0 (got {jobs!r})")
    if jobs == 0:
        jobs = os.cpu_count() or 1
    jobs = min(jobs, max(1, len(specs)))
    outcomes: list[RunOutcome] = []
    if jobs == 1:
        for spec in specs:
            out = run_spec(spec, keep_signals=keep_signals, preset_loader=preset_loader)
            outcomes.append(out)
            if progress is not None:
                progress(out)
        return outcomes
    if preset_loader is not None:
        raise ValueError("preset_loader: only supported with jobs=1")
    for out in map_in_processes(_run_spec_worker, [(s, keep_signals) for s in specs], jobs):
        outcomes.append(out)
        if progress is not None:
            progress(out)
    return outcomes


def map_in_processes(fn: Callable[[Any], Any], items: Sequence[Any], jobs: int,
                     chunksize: int = 1) -> Iterator[Any]:
    """Yield ``fn(item)`` for every item, in order, computed in ``jobs`` worker processes.

    Interrupted (Ctrl-C, a stop signal turned into ``KeyboardInterrupt``, the consumer leaving
    early) or with a worker dead, it ends the workers at once instead of after the queued work
    and passes the exception on (``BrokenProcessPool`` for a dead worker). The workers ignore
    SIGINT: a terminal's Ctrl-C reaches the whole process group, and only the main process acts
    on it.
    """
    pool = ProcessPoolExecutor(max_workers=jobs, initializer=_worker_ignores_sigint)
    try:
        yield from pool.map(fn, items, chunksize=chunksize)
    except BaseException:
        for child in multiprocessing.active_children():
            child.terminate()
        pool.shutdown(wait=True, cancel_futures=True)
        raise
    pool.shutdown(wait=True)


def _worker_ignores_sigint() -> None:
    """Ignore SIGINT in a pool worker, and let SIGTERM end it (the pool's initializer).

    A terminal's Ctrl-C reaches the whole process group; only the main process acts on it (it
    ends the workers), so no worker prints a traceback of it. A worker does not inherit the
    main process's handlers: SIGTERM sent to a worker alone ends it (the main process then
    reports a broken pool).
    """
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)


def finite_or_none(value: Any) -> Any:
    """Return ``None`` for NaN/inf floats (JSON has no NaN), the value otherwise."""
    if isinstance(value, (float, np.floating)):
        v = float(value)
        return v if math.isfinite(v) else None
    if isinstance(value, np.integer):
        return int(value)
    if isinstance(value, np.bool_):
        return bool(value)
    return value
