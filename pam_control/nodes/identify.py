r"""identify: identify the joint through the graph and write the controller's model.

The node drives the joint exactly as ``afsmc_controller`` does: one ``pressure_command``
(``sensor_msgs/FluidPressure``, ΔP in Pa, stamped with the sample it answers) per
``joint_states`` sample, event-driven at 200 Hz, through the unchanged ``valve_driver``. The
experiment (settle at the operating point, PRBS excitation with an amplitude designed for
the angle envelope, ramp out) is :class:`pam_control.identify.design.Experiment`; leaving
the envelope, Ctrl-C or SIGTERM end it with ΔP ramped to 0. It also listens to
``valve/pressures`` (the regulators' own sensors) to identify their dead time and lag.

Afterwards the analysis (:mod:`pam_control.identify.analysis`) fits and validates the model
and the node writes, into ``output.dir``: ``report.md``, figures, ``result.json`` and — only
if the experiment and the model pass every check — ``afsmc_controller_identified.yaml``, a
parameter file for ``afsmc_controller --ros-args --params-file``.

``identify --fake-rig --preset NAME`` starts fake_hardware, valve_driver and angle_sensor in
this process (python-can's in-process bus needs that); without it only this node runs,
against whatever drivers are on the graph (a real CAN bus). Exit code 0: model written;
1: experiment or model rejected; 2: start-up error. Details: ``msg_docs/identify.md``.
"""

from __future__ import annotations

import math
import signal
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from rclpy.node import Node
from sensor_msgs.msg import FluidPressure, JointState

from pam_control.core.arx import TABLE1_A, TABLE1_B
from pam_control.core.params import ParamSpec, describe_specs
from pam_control.core.units import DEG_PER_RAD, KPA_PER_PA, PA_PER_KPA
from pam_control.identify.analysis import (
    AnalysisConfig,
    IdentificationResult,
    identify,
    make_dataset,
)
from pam_control.identify.design import (
    ABORTED,
    EXCITE,
    SETTLE,
    Experiment,
    ExperimentConfig,
    as_tuple,
)
from pam_control.identify.report import PARAMS_FILE, finish
from pam_control.nodes.diagnostics import ERROR, OK, WARN, Diagnostics
from pam_control.nodes.params import ParameterTable
from pam_control.nodes.qos import QOS_CONTROL, QOS_STREAM, steady_clock

DESCRIPTION = ("Identifies the joint through the graph (PRBS dP on pressure_command, angle "
               "from joint_states) and writes the afsmc_controller model file and a report.")
SUPERVISION_PERIOD = 0.05
"""Period [s] of the check that samples keep arriving."""
SAMPLE_GAP_LIMIT = 0.2
"""No joint_states for this long [s] while running ends the experiment."""
OFFLINE_LATENCY = 3e-4
"""Sample -> valve latency [s] of ``--offline`` runs (the composed graph's typical value)."""


def _coefficients(name: str) -> Any:
    def check(value: list[float]) -> str | None:
        if len(value) < 1 or not all(isinstance(v, float) and math.isfinite(v) for v in value):
            return f"{name} must be a non-empty list of finite numbers, got {list(value)}"
        return None
    return check


_RO = {"read_only": True}
PARAMS: tuple[ParamSpec, ...] = (
    ParamSpec("joint_name", "pam_joint", "joint to read in joint_states", **_RO),
    ParamSpec("sample_period", 0.005, "sampling period T of the angle sensor", units="s",
              range=(5e-4, 1.0), **_RO),
    ParamSpec("experiment.operating_point", 0.0, "dP about which the joint is excited "
              "(ramped to at start)", units="Pa", range=(-1.5e5, 1.5e5), **_RO),
    ParamSpec("experiment.amplitude", 0.0, "PRBS amplitude; 0 = designed from the prior "
              "model and the envelope, then corrected after the pilot", units="Pa",
              range=(0.0, 2e5), **_RO),
    ParamSpec("experiment.min_amplitude", 2000.0, "lowest designed amplitude", units="Pa",
              range=(1.0, 2e5), **_RO),
    ParamSpec("experiment.max_amplitude", 30000.0, "highest designed amplitude", units="Pa",
              range=(1.0, 2e5), **_RO),
    ParamSpec("experiment.peak_fraction", 0.6, "share of the envelope room the predicted "
              "peak may use", range=(0.05, 1.0), **_RO),
    ParamSpec("experiment.envelope", 0.5236, "the experiment ends (dP ramped to 0) when "
              "|theta| exceeds this", units="rad", range=(0.001, 1.5), **_RO),
    ParamSpec("experiment.prbs_order", 9, "PRBS register length (period 2^n - 1 bits)",
              range=(2, 20), **_RO),
    ParamSpec("experiment.prbs_hold", 2, "samples per PRBS bit (band ~ 1/(2 hold T))",
              range=(1, 100), **_RO),
    ParamSpec("experiment.seed", 1, "PRBS seed", range=(0, 2**31 - 1), **_RO),
    ParamSpec("experiment.settle_time", 1.0, "rest at the operating point before the "
              "excitation (rest angle, noise)", units="s", range=(0.0, 10.0), **_RO),
    ParamSpec("experiment.pilot_time", 3.0, "excitation after which a designed amplitude is "
              "corrected from the measured peak (0 = off)", units="s", range=(0.0, 30.0),
              **_RO),
    ParamSpec("experiment.duration", 30.0, "excitation length (at most 60 s)", units="s",
              range=(1.0, 60.0), **_RO),
    ParamSpec("experiment.ramp_time", 0.5, "ramps of dP (start, end, abort): never a step",
              units="s", range=(0.0, 5.0), **_RO),
    ParamSpec("experiment.prior_a", list(TABLE1_A), "prior ARX a (deg, kPa) for the "
              "amplitude design", check=_coefficients("experiment.prior_a"), **_RO),
    ParamSpec("experiment.prior_b", list(TABLE1_B), "prior ARX b [deg/kPa] for the "
              "amplitude design", check=_coefficients("experiment.prior_b"), **_RO),
    ParamSpec("experiment.start_timeout", 15.0, "longest wait for the valve driver and the "
              "first samples", units="s", range=(0.1, 600.0), **_RO),
    ParamSpec("analysis.validation_fraction", 0.3, "share of the excitation held out for "
              "validation", range=(0.05, 0.7), **_RO),
    ParamSpec("analysis.min_validation_fit", 50.0, "least simulation fit on the held-out "
              "data for a model to be written", units="%", range=(0.0, 100.0), **_RO),
    ParamSpec("analysis.min_snr", 10.0, "least output std over the noise at rest",
              range=(1.0, 1e6), **_RO),
    ParamSpec("analysis.max_dead_time", 0.06, "dead-time search range", units="s",
              range=(0.0, 0.25), **_RO),
    ParamSpec("analysis.max_lag", 0.2, "lag search range", units="s", range=(0.0, 1.0),
              **_RO),
    ParamSpec("analysis.use_pressures", True, "identify the regulators from valve/pressures "
              "when the valve module reports them", **_RO),
    ParamSpec("output.dir", "out/identify", "directory of report.md, figures, result.json "
              "and the parameter file", **_RO),
    ParamSpec("output.params_file", "", "parameter file path; empty = <output.dir>/"
              + PARAMS_FILE, **_RO),
)


def _cross_check(v: dict[str, Any]) -> str | None:
    if v["experiment.min_amplitude"] > v["experiment.max_amplitude"]:
        return "experiment.min_amplitude must be <= experiment.max_amplitude"
    if v["experiment.pilot_time"] >= v["experiment.duration"]:
        return "experiment.pilot_time must be < experiment.duration"
    try:
        experiment_config(v)
    except ValueError as exc:
        return str(exc)
    return None


def experiment_config(v: dict[str, Any]) -> ExperimentConfig:
    """Build the :class:`ExperimentConfig` (deg, kPa) from the node's SI parameters."""
    return ExperimentConfig(
        dt=v["sample_period"],
        operating_point=v["experiment.operating_point"] * KPA_PER_PA,
        amplitude=v["experiment.amplitude"] * KPA_PER_PA,
        min_amplitude=v["experiment.min_amplitude"] * KPA_PER_PA,
        max_amplitude=v["experiment.max_amplitude"] * KPA_PER_PA,
        peak_fraction=v["experiment.peak_fraction"],
        envelope=v["experiment.envelope"] * DEG_PER_RAD,
        prbs_order=v["experiment.prbs_order"], prbs_hold=v["experiment.prbs_hold"],
        seed=v["experiment.seed"], settle_time=v["experiment.settle_time"],
        pilot_time=v["experiment.pilot_time"], duration=v["experiment.duration"],
        ramp_time=v["experiment.ramp_time"], prior_a=as_tuple(v["experiment.prior_a"]),
        prior_b=as_tuple(v["experiment.prior_b"]))


def analysis_config(v: dict[str, Any], quantum_deg: float = 0.0) -> AnalysisConfig:
    """Build the :class:`AnalysisConfig` from the node's parameters."""
    return AnalysisConfig(
        dt=v["sample_period"], validation_fraction=v["analysis.validation_fraction"],
        min_validation_fit=v["analysis.min_validation_fit"], min_snr=v["analysis.min_snr"],
        max_dead_time=v["analysis.max_dead_time"], max_lag=v["analysis.max_lag"],
        quantum=quantum_deg)


class Identify(Node):
    """Runs one identification experiment on the graph; see the module docstring.

    Parameters
    ----------
    **kwargs
        Passed to :class:`rclpy.node.Node` (``context``, ``namespace``,
        ``parameter_overrides``, ``cli_args``).

    Attributes
    ----------
    experiment : Experiment
        The experiment (its record holds every sample and command).
    pressures : list of tuple
        ``(t [s], (P1 - P2)/2 [kPa])`` from ``valve/pressures``.
    """

    def __init__(self, **kwargs: Any) -> None:
        super().__init__("identify", **kwargs)
        self._params = ParameterTable(self, PARAMS, _cross_check)
        self.experiment = Experiment(experiment_config(self._params.values))
        self.pressures: list[tuple[float, float]] = []
        self.applied: dict[int, float] = {}
        """``stamp [ns] -> ΔP [kPa]`` the valve driver accepted and wrote (valve/setpoints)."""
        self.commands_not_applied = 0
        self._joint = self._params["joint_name"]
        self._index: int | None = None
        self._t0_ns: int | None = None
        self._last_sample = time.monotonic()
        self._created = time.monotonic()
        self._started = False
        self._reported = ""
        self.start_error = ""
        self._msg = FluidPressure()
        self._pub = self.create_publisher(FluidPressure, "pressure_command", QOS_CONTROL)
        self._sub = self.create_subscription(JointState, "joint_states", self._on_sample,
                                             QOS_CONTROL)
        self._psub = None
        if self._params["analysis.use_pressures"]:
            self._psub = self.create_subscription(JointState, "valve/pressures",
                                                  self._on_pressures, QOS_STREAM)
        self._ssub = self.create_subscription(JointState, "valve/setpoints", self._on_setpoints,
                                              QOS_STREAM)
        self._timer = self.create_timer(SUPERVISION_PERIOD, self._supervise,
                                        clock=steady_clock())
        self._diag = Diagnostics(self, self._fill)

    # --- hot path ---------------------------------------------------------------------------
    def _on_sample(self, msg: JointState) -> None:
        exp = self.experiment
        if exp.finished or self.start_error:
            return
        if not self._started:
            if self._pub.get_subscription_count() < 1:
                return  # no valve driver yet: do not start an experiment nobody executes
            if self.count_publishers("pressure_command") > 1:
                self.start_error = (
                    "another node publishes pressure_command (is afsmc_controller running?): "
                    "stop it first, two commanders would fight over the valves")
                self._diag.fault("start", self.start_error, ERROR)
                return
            self._started = True
            self.get_logger().info(f"valve driver connected: starting ({exp.cfg.duration:g} s "
                                   f"of excitation, envelope +/-{exp.cfg.envelope:.1f} deg)")
        if self._index is None:
            names = list(msg.name)
            self._index = names.index(self._joint) if self._joint in names else 0
        if self._index >= len(msg.position):
            return
        stamp = msg.header.stamp
        stamp_ns = stamp.sec * 1_000_000_000 + stamp.nanosec
        if self._t0_ns is None:
            self._t0_ns = stamp_ns
        theta = msg.position[self._index]
        self._last_sample = time.monotonic()
        if not math.isfinite(theta):
            return
        try:
            u = exp.step((stamp_ns - self._t0_ns) * 1e-9, theta * DEG_PER_RAD)
        except ValueError:
            return
        m = self._msg
        m.header.stamp = stamp
        m.fluid_pressure = u * PA_PER_KPA
        self._pub.publish(m)
        self._log_transitions()

    def _on_pressures(self, msg: JointState) -> None:
        if self._t0_ns is None or len(msg.effort) < 2:
            return
        stamp_ns = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
        self.pressures.append(((stamp_ns - self._t0_ns) * 1e-9,
                               0.5 * (msg.effort[0] - msg.effort[1]) * KPA_PER_PA))

    def _on_setpoints(self, msg: JointState) -> None:
        if len(msg.effort) >= 2:
            stamp_ns = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
            self.applied[stamp_ns] = 0.5 * (msg.effort[0] - msg.effort[1]) * KPA_PER_PA

    # --- supervision ------------------------------------------------------------------------
    def _log_transitions(self) -> None:
        exp = self.experiment
        key = f"{exp.phase}:{exp.message}"
        if key == self._reported:
            return
        self._reported = key
        if exp.phase == EXCITE:
            self.get_logger().info(f"excitation: PRBS +/-{exp.amplitude:.2f} kPa about "
                                   f"{exp.cfg.operating_point:g} kPa, rest angle "
                                   f"{exp.y0:+.2f} deg")
        elif exp.message and exp.message != "completed" and self._diag is not None:
            self._diag.fault("experiment", exp.message, ERROR)
        elif exp.finished:
            self.get_logger().info(f"experiment {exp.phase}: {exp.message}")

    def _supervise(self) -> None:
        exp = self.experiment
        now = time.monotonic()
        if exp.finished or self.start_error:
            return
        if not self._started:
            if now - self._created > self._params["experiment.start_timeout"]:
                self.start_error = (
                    f"no valve driver on pressure_command and/or no joint_states within "
                    f"{self._params['experiment.start_timeout']:g} s (subscribers "
                    f"{self._pub.get_subscription_count()}): nothing was excited")
                self._diag.fault("start", self.start_error, ERROR)
            return
        if exp.phase in (SETTLE, EXCITE) and self.count_publishers("pressure_command") > 1:
            self.request_stop("another node started publishing pressure_command: experiment "
                              "ended, dP ramped to 0")
        if now - self._last_sample > SAMPLE_GAP_LIMIT and exp.phase in (SETTLE, EXCITE):
            exp.abort_now(f"joint_states stopped for {now - self._last_sample:.2f} s: "
                          "experiment ended (the valve driver's watchdog holds the safe state)")
            self._log_transitions()

    def request_stop(self, reason: str) -> None:
        """End the experiment (ΔP ramps to 0 on the next samples)."""
        self.experiment.stop(reason)
        self._log_transitions()

    @property
    def finished(self) -> bool:
        """The experiment is over (ΔP back at 0) or could not start."""
        return self.experiment.finished or bool(self.start_error)

    def _fill(self) -> tuple[int, str, dict[str, Any]]:
        exp = self.experiment
        values = {"phase": exp.phase, "samples": len(exp.record.t),
                  "amplitude_kpa": exp.amplitude, "u_kpa": exp.u,
                  "pressures": len(self.pressures)}
        if self.start_error:
            return ERROR, self.start_error, values
        if exp.phase == ABORTED:
            return WARN, exp.message, values
        return OK, exp.phase if self._started else "waiting for the valve driver", values

    # --- results ------------------------------------------------------------------------------
    def analyse(self, quantum_deg: float = 0.0) -> IdentificationResult | None:
        """Analyse the recorded excitation (None if there was none to analyse)."""
        exp = self.experiment
        rec = exp.record
        sl = exp.excitation_slice()
        if sl.stop - sl.start < 50:
            return None
        t_ex = rec.t[sl.start]
        rest_p = [p for t, p in self.pressures if t_ex - exp.cfg.settle_time <= t < t_ex]
        u = applied_commands(rec.t, rec.u, self._t0_ns or 0, self.applied, exp.cfg.dt)
        self.commands_not_applied = int(np.sum(np.asarray(u)[sl] != np.asarray(rec.u)[sl]))
        ds = make_dataset(
            rec.t[sl], rec.y[sl], u[sl], y0=exp.y0, u0=exp.cfg.operating_point,
            rest=exp.settle_values(), dt=exp.cfg.dt, quantum=quantum_deg,
            pressure_t=[t for t, _ in self.pressures] or None,
            pressure=[p for _, p in self.pressures] or None,
            pressure_rest=float(np.mean(rest_p)) if rest_p else None)
        return identify(ds, analysis_config(self._params.values, quantum_deg))

    @property
    def params(self) -> dict[str, Any]:
        """The node's parameter values."""
        return dict(self._params.values)


def applied_commands(t: Sequence[float], u: Sequence[float], t0_ns: int,
                     applied: dict[int, float], dt: float) -> list[float]:
    """Return the ΔP [kPa] in effect after each sample, from what the valve driver wrote.

    A command the driver accepted is reported on ``valve/setpoints`` with its sample's stamp.
    One it rejected (stale after a stall of the machine) left the previous setpoint in
    effect; after the driver's watchdog (4 samples without a command, 20 ms) its safe state
    ΔP = 0. Without any report at all (no ``valve/setpoints`` on the graph) the sent
    commands are returned unchanged.
    """
    if not applied:
        return list(u)
    out: list[float] = []
    last, missing = 0.0, 0
    for ti, ui in zip(t, u, strict=True):
        key = t0_ns + int(round(ti * 1e9))
        value = applied.get(key)
        if value is None:  # allow a 1 us rounding of the float time
            value = applied.get(key + 1, applied.get(key - 1))
        if value is not None:
            last, missing = (ui if abs(value - ui) < 1e-6 else value), 0  # value: clamped
        else:
            missing += 1
            if missing * dt >= 0.02 - 1e-9:
                last = 0.0
        out.append(last)
    return out


# --- the executable ---------------------------------------------------------------------------
_stop: list[int] = []


def _on_signal(signum: int, frame: Any) -> None:
    _stop.append(signum)


def fake_rig_nodes(context: Any, preset: str, seed: int, channel: str,
                    namespace: str | None) -> list[Any]:
    """fake_hardware, valve_driver, angle_sensor on the in-process bus ``channel``."""
    from rclpy.parameter import Parameter

    from pam_control.nodes.angle_sensor import AngleSensor
    from pam_control.nodes.fake_hardware import FakeHardware
    from pam_control.nodes.valve_driver import ValveDriver

    can = [Parameter("can.interface", value="inproc"), Parameter("can.channel", value=channel)]
    ns = {"namespace": namespace} if namespace else {}
    nodes: list[Any] = []
    try:
        nodes.append(FakeHardware(context=context, parameter_overrides=[
            *can, Parameter("preset", value=preset), Parameter("seed", value=seed),
            Parameter("true_state_period", value=0.0)], **ns))
        nodes.append(ValveDriver(context=context, parameter_overrides=can, **ns))
        nodes.append(AngleSensor(context=context, parameter_overrides=can, **ns))
    except BaseException:
        for node in reversed(nodes):
            _destroy(node)
        raise
    return nodes


def _destroy(node: Any) -> None:
    safe = getattr(node, "shutdown_safely", None)
    try:
        if safe is not None:
            safe()
        node.destroy_node()
    except Exception as exc:  # noqa: BLE001 - keep tearing down the rest
        print(f"identify: destroying {node.get_name()} failed: {exc}", file=sys.stderr)


def _usage() -> str:
    return (
        "usage: identify [--fake-rig | --offline] [--preset NAME] [--rig-seed N] "
        "[--namespace NS] "
        "[--executor events|single] [--ros-args ...]\n\n" + DESCRIPTION + "\n\n"
        "  --fake-rig          also start fake_hardware, valve_driver and angle_sensor in this\n"
        "                      process (in-process CAN bus); default: only this node, against\n"
        "                      the drivers on the graph (real CAN)\n"
        "  --preset NAME       rig preset of the fake rig (implies --fake-rig; default paper)\n"
        "  --rig-seed N        noise seed of the fake rig (default 0)\n"
        "  --offline           no ROS: the same experiment and analysis on the rig model in\n"
        "                      simulated time (0.3 ms latency); -p / --params-file apply\n"
        "  --namespace NS      namespace of the nodes started here (default: ROS args, /pam\n"
        "                      with --fake-rig)\n\n"
        "Exit code 0: model written; 1: experiment or model rejected; 2: start-up error.\n\n"
        "Parameters (-p name:=value after --ros-args, or --params-file):\n"
        + describe_specs(PARAMS))


def offline_parameters(ros_args: Sequence[str]) -> dict[str, Any]:
    """Return the parameters of an ``--offline`` run: defaults, ``--params-file``, ``-p``.

    Raises
    ------
    ValueError
        An unknown parameter, a wrong type or a value its ParamSpec refuses.
    """
    import yaml

    specs = {spec.name: spec for spec in PARAMS}
    values = {name: spec.default for name, spec in specs.items()}
    given: dict[str, Any] = {}
    args = list(ros_args)
    i = 0
    while i < len(args):
        if args[i] in ("-p", "--param") and i + 1 < len(args) and ":=" in args[i + 1]:
            key, text = args[i + 1].split(":=", 1)
            given[key] = yaml.safe_load(text)
            i += 2
        elif args[i] == "--params-file" and i + 1 < len(args):
            doc = yaml.safe_load(Path(args[i + 1]).read_text()) or {}
            for section in ("/**", "identify", "/identify", "/**/identify"):
                tree = (doc.get(section) or {}).get("ros__parameters", {})
                given.update(_flatten(tree))
            i += 2
        else:
            i += 1
    for key, value in given.items():
        if key not in specs:
            raise ValueError(f"unknown parameter {key!r}")
        default = specs[key].default
        if isinstance(default, float) and isinstance(value, int) and not isinstance(value, bool):
            value = float(value)
        if isinstance(default, list):
            value = [float(v) for v in value]
        if type(value) is not type(default):
            raise ValueError(f"{key} must be of type {type(default).__name__}, got {value!r}")
        reason = specs[key].validate(value)
        if reason:
            raise ValueError(reason)
        values[key] = value
    reason = _cross_check(values)
    if reason:
        raise ValueError(reason)
    return values


def _flatten(tree: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {}
    for key, value in tree.items():
        if isinstance(value, dict):
            out.update(_flatten(value, f"{prefix}{key}."))
        else:
            out[prefix + key] = value
    return out


def run_offline(preset: str, rig_seed: int, ros_args: Sequence[str]) -> int:
    """``identify --offline``: the same experiment and analysis on the rig model, no ROS.

    Simulated time, the command applied 0.3 ms after the sample (the graph's typical
    latency), the valve module's pressure sensors read at every sample.
    """
    from pam_control.identify.offline import dataset_of, quantum_deg, run_experiment
    from pam_control.rig.physics import RigModel
    from pam_control.rig.presets import load_preset

    try:
        values = offline_parameters(ros_args)
        model = RigModel(load_preset(preset), seed=rig_seed)
    except (ValueError, OSError) as exc:
        print(f"identify: {exc}", file=sys.stderr)
        return 2
    pressures: list[tuple[float, float]] = []
    exp = run_experiment(Experiment(experiment_config(values)), model,
                         latency=OFFLINE_LATENCY, pressures=pressures)
    started = time.monotonic()
    result = None
    if exp.phase != ABORTED:
        quantum = quantum_deg(model)
        result = identify(dataset_of(exp, quantum, pressures),
                          analysis_config(values, quantum))
    extra = {"pressures": len(pressures), "analysis_s": time.monotonic() - started,
             "latency_s": OFFLINE_LATENCY}
    return finish(exp, result, values["output.dir"], values["output.params_file"] or None,
                  f"offline rig model {preset} (seed {rig_seed})", extra)


def _pop(args: list[str], name: str, default: str | None) -> str | None:
    end = args.index("--ros-args") if "--ros-args" in args else len(args)
    if name in args[:end]:
        i = args.index(name)
        if i + 1 >= end:
            raise SystemExit(f"identify: {name} needs a value")
        value = args[i + 1]
        del args[i:i + 2]
        return value
    return default


def main(argv: Sequence[str] | None = None) -> int:
    """Console script ``identify``: run one identification, write the outputs, exit."""
    import os

    import rclpy
    from rclpy.context import Context
    from rclpy.signals import SignalHandlerOptions

    from pam_control.nodes.runtime import make_executor

    args = list(sys.argv[1:] if argv is None else argv)
    end = args.index("--ros-args") if "--ros-args" in args else len(args)
    if "-h" in args[:end] or "--help" in args[:end]:
        print(_usage())
        return 0
    offline = "--offline" in args[:end]
    if offline:
        args.remove("--offline")
    fake = "--fake-rig" in args[:end]
    if fake:
        args.remove("--fake-rig")
    preset = _pop(args, "--preset", None)
    fake = fake or preset is not None
    preset = preset or "paper"
    rig_seed = int(_pop(args, "--rig-seed", "0") or 0)
    namespace = _pop(args, "--namespace", "/pam" if fake else None)
    kind = _pop(args, "--executor", os.environ.get("PAM_EXECUTOR", "events")) or "events"
    unknown = args[:args.index("--ros-args") if "--ros-args" in args else len(args)]
    if unknown:
        print(f"identify: unknown arguments {unknown}\n\n{_usage()}", file=sys.stderr)
        return 2
    if offline:
        return run_offline(preset, rig_seed, args[args.index("--ros-args") + 1:]
                           if "--ros-args" in args else [])
    context = Context()
    rclpy.init(args=["identify", *args], context=context,
               signal_handler_options=SignalHandlerOptions.NO)
    previous = {s: signal.signal(s, _on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    _stop.clear()
    nodes: list[Any] = []
    node: Identify | None = None
    executor = None
    code = 2
    try:
        executor = make_executor(kind, context)
        if fake:
            channel = "identify-" + (namespace or "/").strip("/").replace("/", "-")
            nodes = fake_rig_nodes(context, preset, rig_seed, channel, namespace)
        ns = {"namespace": namespace} if namespace else {}
        node = Identify(context=context, **ns)
        for n in (*nodes, node):
            executor.add_node(n)
        deadline = math.inf
        while context.ok() and not node.finished:
            executor.spin_once(timeout_sec=0.05)
            if _stop and math.isinf(deadline):
                node.request_stop(f"stopped by signal {_stop[0]}: dP ramped to 0")
                deadline = time.monotonic() + node.experiment.cfg.ramp_time + 1.0
            if len(_stop) > 1 or time.monotonic() > deadline:
                break  # second signal, or no samples to ramp on: the drivers' safe state
        code = finish_run(node, nodes, fake, preset, rig_seed)
    except ValueError as exc:  # refused parameters
        print(f"identify: {exc}", file=sys.stderr)
        code = 2
    finally:
        for n in reversed(nodes):  # drivers first: valves safe before anything else
            _destroy(n)
        if node is not None:
            _destroy(node)
        if executor is not None:
            executor.shutdown()
        rclpy.try_shutdown(context=context)
        for s, h in previous.items():
            signal.signal(s, h)
    return code


def finish_run(node: Identify, drivers: list[Any], fake: bool, preset: str,
               rig_seed: int) -> int:
    """Safe state, analysis, outputs, summary; return the exit code (0 written, 1, 2)."""
    for n in reversed(drivers):  # the analysis takes seconds: release the rig first
        safe = getattr(n, "shutdown_safely", None)
        if safe is not None:
            safe()
    if node.start_error:
        print(f"identify: {node.start_error}", file=sys.stderr)
        return 2
    params = node.params
    quantum = 0.0
    if fake:
        from pam_control.rig.presets import load_preset

        quantum = load_preset(preset).rad_per_count * DEG_PER_RAD
    started = time.monotonic()
    result = node.analyse(quantum)
    extra = {"commands_not_applied": node.commands_not_applied,
             "setpoints_reported": len(node.applied), "pressures": len(node.pressures),
             "analysis_s": time.monotonic() - started}
    rig = f"fake rig {preset} (seed {rig_seed})" if fake else "graph (real drivers)"
    return finish(node.experiment, result, params["output.dir"],
                  params["output.params_file"] or None, rig, extra)


if __name__ == "__main__":
    sys.exit(main())
