"""Every node's ``config/<node>.yaml`` states exactly the code's defaults, and ``--help`` says so.

One check for all nodes: the YAML (ROS parameter file keyed ``/**``) names every declared
parameter with its default value and type, loading it through ``--params-file`` changes
nothing, and ``--help`` lists every parameter without starting ROS.
"""

from __future__ import annotations

import importlib
from typing import Any

import pytest
import yaml
from pam_test_utils import REPO

from pam_control.core.params import flatten_params

NODES = {
    "valve_driver": "ValveDriver",
    "angle_sensor": "AngleSensor",
    "reference_generator": "ReferenceGenerator",
    "afsmc_controller": "AfsmcController",
    "fake_hardware": "FakeHardware",
    "identify": "Identify",
}


def _joint_description() -> dict[str, Any]:
    return flatten_params(yaml.safe_load((REPO / "config" / "joint.yaml").read_text())
                    ["/**"]["ros__parameters"])


def test_joint_description_is_read_by_the_nodes_with_the_code_defaults() -> None:
    """Every key of config/joint.yaml is declared, with that default, by a node of the graph."""
    declared: dict[str, list[Any]] = {}
    for name in NODES:
        for spec in importlib.import_module(f"pam_control.nodes.{name}").PARAMS:
            declared.setdefault(spec.name, []).append(spec.default)
    for key, value in _joint_description().items():
        assert key in declared, f"joint.yaml: {key} is read by no node"
        assert all(d == value and type(d) is type(value) for d in declared[key]), key


@pytest.mark.parametrize("name", sorted(NODES))
def test_config_yaml_states_the_code_defaults(name: str, ros_context: Any) -> None:
    module = importlib.import_module(f"pam_control.nodes.{name}")
    path = REPO / "config" / f"{name}.yaml"
    in_file = flatten_params(yaml.safe_load(path.read_text())["/**"]["ros__parameters"])
    defaults = {spec.name: spec.default for spec in module.PARAMS}
    joint = {k: v for k, v in _joint_description().items() if k in defaults}
    assert not set(joint) & set(in_file), "the joint description has one home: joint.yaml"
    in_file.update(joint)
    assert set(in_file) == set(defaults)
    for key, value in in_file.items():
        assert (value, type(value)) == (defaults[key], type(defaults[key])), key
    node = getattr(module, NODES[name])(
        context=ros_context, cli_args=["--ros-args", "--params-file", str(path),
                                       "--params-file", str(REPO / "config" / "joint.yaml")])
    try:
        for spec in module.PARAMS:
            value = node.get_parameter(spec.name).value
            assert (value, type(value)) == (spec.default, type(spec.default)), spec.name
    finally:
        getattr(node, "shutdown_safely", lambda: None)()
        node.destroy_node()


@pytest.mark.parametrize("name", sorted(NODES))
def test_help_lists_every_parameter(name: str, capsys: pytest.CaptureFixture[str]) -> None:
    module = importlib.import_module(f"pam_control.nodes.{name}")
    # identify's console script is the launcher's (it may compose the fake rig's nodes)
    script = importlib.import_module("pam_control.launcher.identify") if name == "identify" \
        else module
    assert script.main(["--help"]) == 0
    out = capsys.readouterr().out
    missing = [spec.name for spec in module.PARAMS if spec.name not in out]
    assert not missing, missing
