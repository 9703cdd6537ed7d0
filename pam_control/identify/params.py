"""The identify node's parameters and the configurations they make (no rclpy).

:data:`IDENTIFY_PARAMS` is the ``ParamSpec`` table of ``identify`` (SI units; the experiment
and the analysis work in Table 1's deg and kPa: :func:`experiment_config`,
:func:`analysis_config` convert once). :func:`offline_parameters` reads the same parameters
from ``-p`` / ``--params-file`` arguments for ``identify --offline`` (no ROS). Meanings:
``msg_docs/identify.md``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from pam_control.core.arx import TABLE1_A, TABLE1_B
from pam_control.core.joint import JOINT_PRESSURE_PARAMS
from pam_control.core.params import ParamSpec, flatten_params
from pam_control.core.units import DEG_PER_RAD, KPA_PER_PA
from pam_control.identify.analysis import AnalysisConfig
from pam_control.identify.design import ExperimentConfig, as_tuple
from pam_control.identify.report import PARAMS_FILE

__all__ = ["IDENTIFY_PARAMS", "analysis_config", "cross_check", "experiment_config",
           "offline_parameters"]


def _coefficients(name: str) -> Any:
    def check(value: list[float]) -> str | None:
        if len(value) < 1 or not all(isinstance(v, float) and math.isfinite(v) for v in value):
            return f"{name} must be a non-empty list of finite numbers, got {list(value)}"
        return None
    return check


_RO = {"read_only": True}
IDENTIFY_PARAMS: tuple[ParamSpec, ...] = (
    ParamSpec("joint_name", "pam_joint", "joint to read in joint_states", **_RO),
    *JOINT_PRESSURE_PARAMS,  # pressure_command = ambient + P0 + dP (config/joint.yaml)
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
    ParamSpec("experiment.max_gap", 0.1, "longest interval between two excitation samples' "
              "stamps that keeps the record regular (a longer one, or a stamp going back, "
              "restarts the excitation)", units="s", range=(0.01, 1.0), **_RO),
    ParamSpec("experiment.max_restarts", 1, "restarts of the excitation allowed after a "
              "broken record (then the experiment ends)", range=(0, 3), **_RO),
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
    ParamSpec("analysis.use_pressures", True, "identify the regulators from the measured "
              "valve/muscle_1/pressure, valve/muscle_2/pressure when the valve module reports "
              "them", **_RO),
    ParamSpec("output.dir", "out/identify", "directory of report.md, figures, result.json "
              "and the parameter file", **_RO),
    ParamSpec("output.params_file", "", "parameter file path; empty = <output.dir>/"
              + PARAMS_FILE, **_RO),
)


def cross_check(v: Mapping[str, Any]) -> str | None:
    """Return why the parameter set ``v`` is inconsistent (or its experiment invalid), or None."""
    if v["experiment.min_amplitude"] > v["experiment.max_amplitude"]:
        return "experiment.min_amplitude must be <= experiment.max_amplitude"
    if v["experiment.pilot_time"] >= v["experiment.duration"]:
        return "experiment.pilot_time must be < experiment.duration"
    try:
        experiment_config(v)
    except ValueError as exc:
        return str(exc)
    return None


def experiment_config(v: Mapping[str, Any]) -> ExperimentConfig:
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
        pilot_time=v["experiment.pilot_time"], max_gap=v["experiment.max_gap"],
        max_restarts=v["experiment.max_restarts"], duration=v["experiment.duration"],
        ramp_time=v["experiment.ramp_time"], prior_a=as_tuple(v["experiment.prior_a"]),
        prior_b=as_tuple(v["experiment.prior_b"]))


def analysis_config(v: Mapping[str, Any], quantum_deg: float = 0.0) -> AnalysisConfig:
    """Build the :class:`AnalysisConfig` from the node's parameters."""
    return AnalysisConfig(
        dt=v["sample_period"], validation_fraction=v["analysis.validation_fraction"],
        min_validation_fit=v["analysis.min_validation_fit"], min_snr=v["analysis.min_snr"],
        max_dead_time=v["analysis.max_dead_time"], max_lag=v["analysis.max_lag"],
        quantum=quantum_deg)


def offline_parameters(ros_args: Sequence[str]) -> dict[str, Any]:
    """Return the parameters of an ``--offline`` run: defaults, ``--params-file``, ``-p``.

    Raises
    ------
    ValueError
        An unknown parameter, a wrong type or a value its ParamSpec refuses.
    """
    import yaml

    specs = {spec.name: spec for spec in IDENTIFY_PARAMS}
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
                given.update(flatten_params(tree))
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
    reason = cross_check(values)
    if reason:
        raise ValueError(reason)
    return values
