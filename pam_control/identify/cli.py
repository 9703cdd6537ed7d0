"""The ``identify`` command line without ROS: options, ``--help`` text and ``--offline`` runs.

:func:`parse_args` splits the executable's own options from the ROS arguments (everything from
``--ros-args`` on); :func:`run_offline` is ``identify --offline``: the same experiment and
analysis on the rig model in simulated time. The ROS side (``rclpy.init``, the fake rig's
nodes, the executor) is :func:`pam_control.launcher.identify.main`.
"""

from __future__ import annotations

import os
import signal
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass, field

from pam_control.core.params import describe_specs
from pam_control.core.units import DEG_PER_RAD
from pam_control.identify.design import ABORTED, Experiment
from pam_control.identify.params import IDENTIFY_PARAMS, analysis_config, experiment_config
from pam_control.stopping import deferred_stops, stop_raises, stop_signal_of

__all__ = ["DESCRIPTION", "OFFLINE_LATENCY", "Options", "parse_args", "rig_description",
           "run_offline", "usage"]

DESCRIPTION = ("Identifies the joint through the graph (PRBS dP on pressure_command, angle "
               "from joint_states) and writes the afsmc_controller model file and a report.")
OFFLINE_LATENCY = 3e-4
"""Sample -> valve latency [s] of ``--offline`` runs (the composed graph's typical value)."""


@dataclass
class Options:
    """The executable's options; ``ros_args`` starts with ``--ros-args`` (or is empty)."""

    help: bool = False
    offline: bool = False
    fake_rig: bool = False
    preset: str = "paper"
    rig_seed: int = 0
    namespace: str | None = None
    executor: str = "events"
    unknown: list[str] = field(default_factory=list)
    ros_args: list[str] = field(default_factory=list)


def _pop(args: list[str], name: str) -> str | None:
    if name not in args:
        return None
    i = args.index(name)
    if i + 1 >= len(args):
        raise SystemExit(f"identify: {name} needs a value")
    value = args[i + 1]
    del args[i:i + 2]
    return value


def parse_args(argv: Sequence[str]) -> Options:
    """Parse the executable's arguments (see :func:`usage`) into :class:`Options`.

    ``[--fake-rig | --offline] [--preset NAME] [--rig-seed N] [--namespace NS]
    [--executor events|single] [--ros-args ...]``: ``--preset`` implies ``--fake-rig``; the
    namespace defaults to ``/pam`` with the fake rig (else the ROS arguments decide);
    the executor to ``$PAM_EXECUTOR`` or ``events``.
    """
    args = list(argv)
    end = args.index("--ros-args") if "--ros-args" in args else len(args)
    own, ros = args[:end], args[end:]
    opts = Options(help="-h" in own or "--help" in own, ros_args=ros)
    for flag in ("--offline", "--fake-rig"):
        if flag in own:
            own.remove(flag)
            setattr(opts, flag[2:].replace("-", "_"), True)
    preset = _pop(own, "--preset")
    opts.fake_rig = opts.fake_rig or preset is not None
    opts.preset = preset or "paper"
    opts.rig_seed = int(_pop(own, "--rig-seed") or 0)
    opts.namespace = _pop(own, "--namespace") or ("/pam" if opts.fake_rig else None)
    opts.executor = _pop(own, "--executor") or os.environ.get("PAM_EXECUTOR", "events") \
        or "events"
    opts.unknown = own
    return opts


def rig_description(fake: bool, preset: str, rig_seed: int) -> tuple[str, float]:
    """Return the rig's name in the report and its ADC resolution [deg] (0: unknown, real rig)."""
    if not fake:
        return "graph (real drivers)", 0.0
    from pam_control.rig.presets import load_preset

    return f"fake rig {preset} (seed {rig_seed})", load_preset(preset).rad_per_count * DEG_PER_RAD


def usage() -> str:
    """Return the ``--help`` text (options and the parameter table)."""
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
        "Exit code 0: model written; 1: experiment or model rejected (or stopped); 2: start-up "
        "error; --offline stopped by a signal N: 128 + N.\n\n"
        "Parameters (-p name:=value after --ros-args, or --params-file):\n"
        + describe_specs(IDENTIFY_PARAMS))


def run_offline(preset: str, rig_seed: int, ros_args: Sequence[str]) -> int:
    """``identify --offline``: the same experiment and analysis on the rig model, no ROS.

    Simulated time, the command applied :data:`OFFLINE_LATENCY` after the sample (the graph's
    typical latency), the valve module's pressure sensors read at every sample. ``ros_args``:
    the ``-p`` / ``--params-file`` arguments. Returns the exit code (2: bad parameters).
    """
    from pam_control.identify.analysis import identify
    from pam_control.identify.offline import dataset_of, quantum_deg, run_experiment
    from pam_control.identify.params import offline_parameters
    from pam_control.identify.report import finish
    from pam_control.rig.physics import RigModel
    from pam_control.rig.presets import load_preset

    try:
        values = offline_parameters(ros_args)
        model = RigModel(load_preset(preset), seed=rig_seed)
    except (ValueError, OSError) as exc:
        print(f"identify: {exc}", file=sys.stderr)
        return 2
    pressures: list[tuple[float, float]] = []
    try:
        with stop_raises():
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
            with deferred_stops() as late:  # the outputs are written whole
                code = finish(exp, result, values["output.dir"],
                              values["output.params_file"] or None,
                              f"offline rig model {preset} (seed {rig_seed})", extra)
    except KeyboardInterrupt as exc:
        signum = stop_signal_of(exc)
        print(f"identify: stopped by {signal.Signals(signum).name} during the experiment or its "
              "analysis; nothing written", file=sys.stderr)
        return 128 + signum
    if late:
        print(f"identify: {signal.Signals(late[0]).name} came while the outputs were written; "
              "they are complete", file=sys.stderr)
        return 128 + late[0]
    return code
