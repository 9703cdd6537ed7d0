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


def test_joint_p0_of_the_joint_description_reaches_the_driver_and_the_controller(
        tmp_path: Any, ros_context: Any) -> None:
    """One source of P0: a user's joint.p0 changes the valve driver's Eq. 1 and the command."""
    from pam_control.canbus.valve_params import guard_config
    from pam_control.launcher.config import RunConfig
    from pam_control.nodes.afsmc_controller import AfsmcController
    from pam_control.nodes.valve_driver import ValveDriver

    user = tmp_path / "my_joint.yaml"
    user.write_text(yaml.safe_dump({
        "/**": {"ros__parameters": {"joint": {"p0": 180000.0, "ambient_pressure": 95000.0}}},
        # the module's own fallback must agree with the safe state (P0): the driver checks it
        "/**/valve_driver": {"ros__parameters": {"can": {"valve_safe_pa": 180000.0}}}}))
    cfg = RunConfig(params_files=[str(user)])
    cfg.check_params_files()
    driver = ValveDriver(context=ros_context, cli_args=cfg.ros_args("valve_driver"))
    controller = AfsmcController(context=ros_context, cli_args=cfg.ros_args("afsmc_controller"))
    try:
        guard = guard_config(driver._params.values)
        assert (guard.p0, guard.ambient) == (180e3, 95e3)
        assert controller._p1_at_zero == 95e3 + 180e3  # the command of dP = 0
    finally:
        driver.shutdown_safely()
        driver.destroy_node()
        controller.destroy_node()


def test_an_old_valve_driver_p0_is_refused_with_where_p0_lives_now(
        tmp_path: Any, ros_context: Any) -> None:
    from pam_control.launcher.config import RunConfig
    from pam_control.nodes.valve_driver import ValveDriver

    old = tmp_path / "old_valve.yaml"
    old.write_text(yaml.safe_dump({"/**/valve_driver": {"ros__parameters": {"p0": 180000.0}}}))
    cfg = RunConfig(params_files=[str(old)])
    with pytest.raises(ValueError, match="valve_driver: p0"):
        cfg.check_params_files()  # bringup refuses it before starting anything
    with pytest.raises(ValueError, match="'p0' was removed.*joint.p0.*config/joint.yaml"):
        ValveDriver(context=ros_context, cli_args=cfg.ros_args("valve_driver"))  # ros2 run
