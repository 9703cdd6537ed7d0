"""Graph mode of ``experiments``: a scenario through the real ROS graph, in real time.

:func:`run_spec` starts the bringup graph (fake rig, both drivers, reference generator,
controller) for one :class:`~pam_control.experiments.scenarios.RunSpec`, attaches the Fig. 9
load mid-run through the fake rig's ``load_mass`` parameter, and records the controller's
state stream into the same :class:`~pam_control.sim.closed_loop.SimResult` that the offline
simulation returns, so that both are evaluated by the same code and their RMSE ratio is what
the graph's real timing costs.
"""

from __future__ import annotations

import time

import numpy as np

from pam_control.core import metrics
from pam_control.core.state_layout import columns
from pam_control.core.units import DEG_PER_RAD, KPA_PER_PA
from pam_control.experiments import offline
from pam_control.experiments.scenarios import RunSpec
from pam_control.launcher.config import RunConfig
from pam_control.launcher.graph import Graph, call_trigger
from pam_control.sim.closed_loop import LoadStep, SimResult, detect_divergence

#: Layout and executor :func:`run_spec` uses when none is given (the CLI's ``--layout``).
LAYOUT = "composed"
EXECUTOR = "events"


def run_config(spec: RunSpec, layout: str, executor: str) -> RunConfig:
    """Return bringup's configuration for one run.

    The mixed sine is the paper's fixed 20 sin 2πft + 12.8 sin πft (the generator's
    ``amplitude`` is its first component, 20°); the sine uses the run's amplitude.
    """
    kind = spec.scenario.kind
    mode, fixed = offline.OFFLINE_VARIANTS.get(spec.controller, (spec.controller, {}))
    model = (offline.identified_model(spec.preset)
             if offline.uses_identified_model(spec.controller) else {})
    return RunConfig(
        layout=layout, duration=spec.duration, mode=mode, trajectory=kind,
        frequency=spec.scenario.frequency,
        amplitude_deg=spec.amplitude if kind == "sine" else 20.0,
        preset=spec.rig_preset, namespace="/pam_experiment", executor=executor,
        out="", plot=False, quiet=True,
        set_params={"fake_hardware": {"seed": int(spec.seed)},
                    # the same law as the offline run (Eq. 21 as printed for "afsmc"), with
                    # the identified model for the modes that model the rig
                    "afsmc_controller": {**fixed, **model}})


def run_spec(spec: RunSpec, layout: str | None = None, executor: str | None = None
             ) -> SimResult:
    """Run ``spec`` through the graph in real time and return the recorded run.

    ``layout``/``executor`` default to the module's :data:`LAYOUT` and :data:`EXECUTOR` at
    call time.

    Raises
    ------
    RuntimeError
        If the graph does not come up or records nothing.
    """
    import rclpy
    from rclpy.context import Context
    from rclpy.parameter import Parameter

    from pam_control.nodes.runtime import make_executor

    layout = LAYOUT if layout is None else layout
    executor = EXECUTOR if executor is None else executor
    cfg = run_config(spec, layout, executor)
    context = Context()
    rclpy.init(context=context, args=["experiments"])
    ros_executor = make_executor(executor, context)
    graph: Graph | None = None
    load_step = None
    wall0 = time.perf_counter()
    try:
        graph = Graph(cfg, context, ros_executor)
        graph.start()
        t_load = spec.scenario.load_step_time
        if t_load is not None:
            graph.spin_for(t_load)
            mass = offline.load_step_mass(spec)
            graph.nodes["fake_hardware"].set_parameters([Parameter("load_mass", value=mass)])
            load_step = LoadStep(time=float(t_load), mass_kg=mass)
            graph.spin_for(spec.duration - t_load)
        else:
            graph.spin_for(spec.duration)
        rows = graph.recorder.array()
        truth = list(graph.recorder.true_theta)
        valve = graph.nodes["valve_driver"]
        latencies_ms = np.asarray(valve.latency_samples_ns(), dtype=float) * 1e-6
        end_stop_deg = graph.nodes["fake_hardware"].rig.model.params.theta_limit * DEG_PER_RAD
        call_trigger(graph.node, ros_executor, "reference_generator/stop", timeout=1.0)
    finally:
        if graph is not None:
            graph.close()
        ros_executor.shutdown()
        rclpy.try_shutdown(context=context)
    if rows.ndim != 2 or rows.shape[0] < 2:
        raise RuntimeError(f"{spec.key}: the graph recorded no controller state")
    return _to_result(spec, rows, truth, latencies_ms, end_stop_deg, load_step,
                      time.perf_counter() - wall0, layout)


def _to_result(spec: RunSpec, rows: np.ndarray, truth: list[tuple[float, float]],
               latencies_ms: np.ndarray, end_stop_deg: float, load_step: LoadStep | None,
               wall: float, layout: str) -> SimResult:
    """Convert recorded ``afsmc_controller/state`` rows (SI) to a :class:`SimResult` (deg, kPa)."""
    col = columns(rows)
    t_abs = col["t_sample"]
    t = t_abs - t_abs[0]
    theta = _true_angle_at(t_abs, truth)
    u = col["u"] * KPA_PER_PA
    diverged, reason, div_time = detect_divergence(u, theta, spec.dt, -200.0, 200.0,
                                                   end_stop_deg)
    lat = metrics.latency_stats(latencies_ms)
    return SimResult(
        t=t, y_ref=col["y_ref"] * DEG_PER_RAD, y=col["y"] * DEG_PER_RAD, u=u,
        p_hat=col["p_hat"] * DEG_PER_RAD, e=col["e"] * DEG_PER_RAD, s=col["s"] * DEG_PER_RAD,
        theta=theta, dt=spec.dt, latency=lat["p50"] * 1e-3, duration=spec.duration,
        diverged=diverged, divergence_reason=reason, divergence_time=div_time,
        load_step=load_step, wall_time=wall,
        extra={"mode": "graph", "layout": layout, "sample_to_valve_ms": lat,
               "samples": int(rows.shape[0])})


def _true_angle_at(t_abs: np.ndarray, truth: list[tuple[float, float]]) -> np.ndarray:
    """Return the fake rig's true angle [deg] at each sample stamp (linear interpolation)."""
    if len(truth) < 2:
        return np.full(t_abs.shape, np.nan)
    stamps, values = np.asarray(truth, dtype=float).T
    return np.interp(t_abs, stamps, values) * DEG_PER_RAD
