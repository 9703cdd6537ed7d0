"""What one graph run does, and the ROS arguments each node of it gets.

Parameters reach every node through rcl, the same way in both layouts: the node's
``config/<node>.yaml``, the shared joint description ``config/joint.yaml``, the user's
``--params-file`` files and bringup's own overrides become ``--ros-args --params-file …
-p name:=value`` — as ``cli_args`` of an in-process node, or the command line of a child
process. Fully qualified sections (``/pam/afsmc_controller:``) and wildcards (``/**:``) are
resolved by rcl, not by hand.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from pam_control.core.params import flatten_params
from pam_control.core.units import DEG_PER_RAD

NODE_CLASSES = {
    "fake_hardware": ("pam_control.nodes.fake_hardware", "FakeHardware"),
    "valve_driver": ("pam_control.nodes.valve_driver", "ValveDriver"),
    "angle_sensor": ("pam_control.nodes.angle_sensor", "AngleSensor"),
    "reference_generator": ("pam_control.nodes.reference_generator", "ReferenceGenerator"),
    "afsmc_controller": ("pam_control.nodes.afsmc_controller", "AfsmcController"),
}
"""Node name -> (module, class) of the joint's graph."""
JOINT_FILE = "joint.yaml"
"""The joint description every node reads (name, range of motion, calibration)."""
DEFAULT_OUT = "out/bringup"
DEFAULT_MODE = "rh_afsmc"
"""The controller mode of a bringup run unless ``--mode`` says otherwise."""


def config_file(name: str) -> Path:
    """Return ``config/<name>`` (source tree or installed share)."""
    from pam_control.nodes.params import config_dir

    return config_dir() / name


@dataclass
class RunConfig:
    """What one bringup run does (from the command line)."""

    layout: str = "composed"
    duration: float = 20.0
    mode: str = DEFAULT_MODE
    trajectory: str = "mixed_sine"
    frequency: float = 0.5
    amplitude_deg: float = 20.0
    preset: str = "paper"
    namespace: str = "/pam"
    executor: str = "events"
    can_interface: str = "inproc"
    can_channel: str = ""
    out: str = DEFAULT_OUT
    plot: bool = True
    quiet: bool = False
    params_files: list[str] = field(default_factory=list)
    set_params: dict[str, dict[str, Any]] = field(default_factory=dict)

    @property
    def fake_rig(self) -> bool:
        """Whether the fake rig stands in for the plant (on the in-process buses)."""
        return self.can_interface in ("inproc", "virtual")

    def channel(self) -> str:
        """CAN channel: the given one, else ``pam-<namespace>`` so two joints never share."""
        if self.can_channel:
            return self.can_channel
        return "pam-" + (self.namespace.strip("/").replace("/", "-") or "root")

    def node_overrides(self, name: str) -> dict[str, Any]:
        """Parameters bringup sets on node ``name`` on top of its YAML files."""
        common_can = {"can.interface": self.can_interface, "can.channel": self.channel()}
        table: dict[str, dict[str, Any]] = {
            # 50 Hz is plenty for plots and the true-angle metrics, and keeps 200 Hz of
            # non-hot-path work off the executor the control loop runs on
            "fake_hardware": {**common_can, "preset": self.preset, "true_state_period": 0.02},
            # one owner of the valves: the graph's controller (the identify tool sets itself)
            "valve_driver": {**common_can, "autostart": False,
                             "command_owner": "afsmc_controller"},
            "angle_sensor": {**common_can, "autostart": False},
            "reference_generator": {
                "trajectory": self.trajectory, "frequency": self.frequency,
                "amplitude": self.amplitude_deg / DEG_PER_RAD, "autostart": False},
            "afsmc_controller": {"mode": self.mode},
        }
        return {**table[name], **self.set_params.get(name, {})}

    def params_files_of(self, name: str) -> list[str]:
        """Return the parameter files of node ``name``, in order (later files win)."""
        files = [config_file(f"{name}.yaml"), config_file(JOINT_FILE),
                 *map(Path, self.params_files)]
        return [str(f) for f in files if f.is_file()]

    def check_params_files(self) -> None:
        """Refuse parameter names in the files that no node of the graph declares.

        A ``/**`` section may name any node's parameter (the joint description does); a
        section of one node (``afsmc_controller:``, ``/pam/afsmc_controller:``) only that
        node's. rcl would ignore the others silently: a misspelled key would change nothing.

        Raises
        ------
        ValueError
            Naming each unknown key, its section and file.
        """
        declared = {name: declared_params(name) for name in NODE_CLASSES}
        anywhere = set().union(*declared.values())
        problems = []
        for path in {f for name in NODE_CLASSES for f in self.params_files_of(name)}:
            for section, keys in _sections(path):
                node = section.rstrip("/").rsplit("/", 1)[-1]
                known = anywhere if node == "**" else declared.get(node, set())
                problems += [f"{path}: {section}: {k}" for k in sorted(keys) if k not in known]
        if problems:
            raise ValueError("unknown parameter(s), misspelled or for no node of the graph: "
                             + "; ".join(problems))

    def ros_args(self, name: str) -> list[str]:
        """``--ros-args`` of node ``name``: namespace, name, parameter files, overrides."""
        args = ["--ros-args", "-r", f"__ns:={self.namespace}", "-r", f"__node:={name}"]
        for path in self.params_files_of(name):
            args += ["--params-file", path]
        for key, value in self.node_overrides(name).items():
            args += ["-p", f"{key}:={json.dumps(value)}"]  # JSON is YAML, strings stay strings
        return args


def declared_params(node: str) -> set[str]:
    """Return the parameter names node ``node`` declares (its module's ``PARAMS`` table)."""
    import importlib

    return {spec.name for spec in importlib.import_module(NODE_CLASSES[node][0]).PARAMS}


def _sections(path: str) -> list[tuple[str, set[str]]]:
    """Return the ``(section, flattened parameter names)`` of a ROS parameter file.

    Raises
    ------
    ValueError
        If the file is not valid YAML or not a ROS parameter file.
    """
    import yaml

    try:
        doc = yaml.safe_load(Path(path).read_text()) or {}
    except yaml.YAMLError as exc:
        raise ValueError(f"{path}: not valid YAML: {exc}") from exc
    if not isinstance(doc, dict):
        raise ValueError(f"{path}: expected a mapping of node names to ros__parameters")
    out = []
    for section, body in doc.items():
        params = body.get("ros__parameters") if isinstance(body, dict) else None
        if not isinstance(params, dict):
            raise ValueError(f"{path}: section {section!r} has no ros__parameters mapping")
        out.append((str(section), set(flatten_params(params))))
    return out
