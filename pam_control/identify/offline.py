"""Run the identification experiment against the simulated rig in simulated time (no ROS).

The same :class:`~pam_control.identify.design.Experiment` the node steps, driven by a
:class:`~pam_control.rig.physics.RigModel` sampled every T through its ADC, with the command
applied ``latency`` seconds after the sample (the graph's sample -> valve time). For tests,
for designing an experiment before running it on a rig, and for the documentation's numbers.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from pam_control.core.units import DEG_PER_RAD, P0_PA, PA_PER_KPA
from pam_control.identify.analysis import Dataset, make_dataset
from pam_control.identify.design import ABORTED, EXCITE, Experiment
from pam_control.rig.physics import RigModel, counts_to_degrees


def run_experiment(experiment: Experiment, model: RigModel, latency: float = 0.0,
                   max_samples: int = 100_000,
                   pressures: list[tuple[float, float]] | None = None,
                   stamps: Callable[[float], float] | None = None) -> Experiment:
    """Step ``experiment`` on ``model`` until it finishes; return it (its record filled).

    Parameters
    ----------
    experiment : Experiment
        A fresh experiment.
    model : RigModel
        The rig (its time is advanced).
    latency : float
        Delay from the sample to the valve setpoint [s], in [0, T).
    max_samples : int
        Safety bound on the number of samples.
    pressures : list, optional
        If given, receives ``(t, (P1 - P2)/2 [kPa])`` of the valve module's pressure sensors
        at every sample, as ``valve/muscle_1/pressure`` and ``valve/muscle_2/pressure`` report them.
    stamps : callable, optional
        The stamp [s] the sensor's clock gives the sample taken at rig time t (default: t):
        a step of the machine's clock, or a stall the rig does not share, shows in it.
    """
    dt = experiment.cfg.dt
    if not 0.0 <= latency < dt:
        raise ValueError(f"latency must be in [0, {dt}) s, got {latency!r}")
    params = model.params
    t0 = model.t
    for k in range(max_samples):
        t = t0 + k * dt
        model.advance_to(t)
        y = counts_to_degrees(model.sample_adc(), params)
        stamp = t if stamps is None else stamps(t)
        if pressures is not None:
            p1, p2 = model.measured_pressures()
            pressures.append((stamp, 0.5 * (p1 - p2) / PA_PER_KPA))
        u = experiment.step(stamp, y)
        model.advance_to(t + latency)
        model.set_valve_setpoints(P0_PA + u * PA_PER_KPA, P0_PA - u * PA_PER_KPA)
        if experiment.finished:
            break
    return experiment


def dataset_of(experiment: Experiment, quantum: float = 0.0,
               pressures: list[tuple[float, float]] | None = None) -> Dataset:
    """Return the excitation of a finished experiment as a :class:`Dataset` (deg, kPa).

    ``pressures``: ``(t [s], measured ΔP [kPa])`` pairs (see :func:`run_experiment`); their
    mean during the settle phase is the pressure at rest.
    """
    rec = experiment.record
    sl = experiment.excitation_slice()
    if sl.stop - sl.start < 10:
        raise ValueError("the experiment has no excitation phase to analyse "
                         f"({experiment.message or experiment.phase})")
    pt = pv = rest_p = None
    if pressures:
        pt = [t for t, _ in pressures]
        pv = [p for _, p in pressures]
        rest_from, rest_to = experiment.rest_interval
        rest = [p for t, p in pressures if rest_from <= t < rest_to]
        rest_p = sum(rest) / len(rest) if rest else None
    return make_dataset(rec.t[sl], rec.y[sl], rec.u[sl], y0=experiment.y0,
                        u0=experiment.cfg.operating_point, rest=experiment.settle_values(),
                        dt=experiment.cfg.dt, quantum=quantum, pressure_t=pt, pressure=pv,
                        pressure_rest=rest_p)


def quantum_deg(model: RigModel) -> float:
    """ADC resolution of ``model``'s potentiometer [deg]."""
    return model.params.rad_per_count * DEG_PER_RAD


__all__ = ["EXCITE", "dataset_of", "quantum_deg", "run_experiment"]


def identify_rig(params: Any, seed: int = 0, latency: float = 3e-4) -> dict[str, Any] | None:
    """Identify a rig model offline with the default experiment; the controller's parameters.

    The same experiment and analysis as ``identify --offline`` (default parameters), on a
    ``RigModel(params, seed)``: returns ``{"model.a", "model.b", "model.dead_time",
    "model.lag_tau"}`` as the identify tool would write them, or None if the experiment or
    the model was rejected.
    """
    from pam_control.identify.analysis import identify
    from pam_control.identify.params import analysis_config, experiment_config, offline_parameters
    from pam_control.identify.report import controller_parameters

    values = offline_parameters([])
    model = RigModel(params, seed=seed)
    pressures: list[tuple[float, float]] = []
    exp = run_experiment(Experiment(experiment_config(values)), model, latency=latency,
                         pressures=pressures)
    if exp.phase == ABORTED:
        return None
    quantum = quantum_deg(model)
    result = identify(dataset_of(exp, quantum, pressures), analysis_config(values, quantum))
    return controller_parameters(result) if result.ok else None
