"""``bringup``: the whole joint graph on the fake rig (or on a real CAN bus), with a summary.

The graph, its layouts and its outputs live in :mod:`pam_control.launcher`; this is the
command line. The run ends with a summary (RMSE and maximum error after settling, chattering
of ΔP, sample->valve latency p50/p99, missed samples), a CSV log and a PNG plot in ``--out``.
"""

from __future__ import annotations

import argparse
import math
import sys
from collections.abc import Sequence
from typing import Any

import yaml

from pam_control.core.registry import REGISTRY
from pam_control.launcher.config import (
    DEFAULT_MODE,
    DEFAULT_OUT,
    NODE_CLASSES,
    RunConfig,
    declared_params,
)
from pam_control.launcher.figures import format_summary
from pam_control.launcher.graph import install_stop_handlers, run
from pam_control.nodes.runtime import is_startup_error


def parse_args(argv: Sequence[str] | None) -> RunConfig:
    """Parse the command line into a :class:`RunConfig` (exits 2 with a reason if invalid)."""
    p = argparse.ArgumentParser(prog="bringup", description=__doc__.split("\n\n")[0])
    p.add_argument("--layout", choices=("composed", "processes"), default="composed")
    p.add_argument("--duration", type=float, default=20.0, help="run length [s] (default 20)")
    p.add_argument("--mode", choices=REGISTRY.names, default=DEFAULT_MODE,
                   help="controller mode (registry): " + "; ".join(
                       f"{m.name} = {m.label}" for m in REGISTRY))
    p.add_argument("--trajectory", default="mixed_sine",
                   choices=("sine", "mixed_sine", "step", "ramp", "chirp", "constant"))
    p.add_argument("--frequency", type=float, default=0.5, help="basis frequency [Hz]")
    p.add_argument("--amplitude-deg", type=float, default=20.0,
                   help="amplitude [deg] (mixed sine: of the first component)")
    p.add_argument("--preset", default="paper", help="fake rig preset (config/rig_presets.yaml)")
    p.add_argument("--namespace", default="/pam")
    p.add_argument("--executor", choices=("events", "single"), default="events")
    p.add_argument("--can-interface", default="inproc",
                   help="CAN interface: inproc (default) or virtual run the fake rig in this "
                        "process; anything else (socketcan, ...) talks to real modules")
    p.add_argument("--can-channel", default="", help="CAN channel (default pam-<namespace>)")
    p.add_argument("--params-file", action="append", default=[],
                   help="extra ROS parameter file applied to every node (repeatable)")
    p.add_argument("--set", action="append", default=[], metavar="NODE.PARAM=VALUE",
                   help="override one node parameter, e.g. afsmc_controller.afsmc.phi=0.02")
    p.add_argument("--out", default=DEFAULT_OUT, help="directory for log.csv and plot.png")
    p.add_argument("--no-plot", action="store_true")
    p.add_argument("--quiet", action="store_true")
    a = p.parse_args(argv)
    if not (math.isfinite(a.duration) and 1.0 <= a.duration <= 3600.0):
        p.error("--duration must be in [1, 3600] s")
    if not (math.isfinite(a.frequency) and 0.0 < a.frequency <= 5.0):
        p.error("--frequency must be in (0, 5] Hz")
    set_params: dict[str, dict[str, Any]] = {}
    for item in a.set:
        key, sep, value = item.partition("=")
        node, dot, param = key.partition(".")
        if not sep or not dot or node not in NODE_CLASSES:
            p.error(f"--set {item!r}: expected NODE.PARAM=VALUE with NODE in "
                    f"{sorted(NODE_CLASSES)}")
        if param not in declared_params(node):
            p.error(f"--set {item!r}: {node} has no parameter {param!r} (see "
                    f"ros2 run pam_control {node} --help)")
        set_params.setdefault(node, {})[param] = yaml.safe_load(value)
    return RunConfig(
        layout=a.layout, duration=a.duration, mode=a.mode, trajectory=a.trajectory,
        frequency=a.frequency, amplitude_deg=a.amplitude_deg, preset=a.preset,
        namespace=a.namespace, executor=a.executor, can_interface=a.can_interface,
        can_channel=a.can_channel, out=a.out, plot=not a.no_plot, quiet=a.quiet,
        params_files=a.params_file, set_params=set_params)


def main(argv: Sequence[str] | None = None) -> int:
    """Console script ``bringup``."""
    cfg = parse_args(argv)
    install_stop_handlers()
    try:
        cfg.check_params_files()
        summary = run(cfg)
    except KeyboardInterrupt:
        print("bringup: interrupted; the valves were set to their safe state", file=sys.stderr)
        return 130
    except Exception as exc:  # noqa: BLE001 - configuration faults end with a reason
        if not (isinstance(exc, RuntimeError) or is_startup_error(exc)):
            raise
        print(f"bringup: {exc}", file=sys.stderr)
        return 1 if isinstance(exc, RuntimeError) else 2
    print(format_summary(summary))
    return 0


if __name__ == "__main__":
    sys.exit(main())
