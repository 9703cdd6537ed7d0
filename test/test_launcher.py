"""The launcher gives every node its parameters through rcl, in both layouts alike."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest

from pam_control.launcher.config import RunConfig


def test_ros_args_carry_node_joint_and_user_files_then_overrides(tmp_path: Path) -> None:
    user = tmp_path / "user.yaml"
    user.write_text("/**:\n  ros__parameters:\n    afsmc.phi: 0.02\n")
    cfg = RunConfig(namespace="/left", params_files=[str(user)], mode="smc")
    args = cfg.ros_args("afsmc_controller")
    files = [args[i + 1] for i, a in enumerate(args) if a == "--params-file"]
    assert [Path(f).name for f in files] == ["afsmc_controller.yaml", "joint.yaml", "user.yaml"]
    assert args[args.index("-p") + 1] == 'mode:="smc"'
    assert "__ns:=/left" in args and "__node:=afsmc_controller" in args


def test_composed_layout_honours_fully_qualified_sections(tmp_path: Path,
                                                         ros_context: Any) -> None:
    """A `/ns/node:` section and a `/**:` section both reach the in-process node."""
    from pam_control.launcher.graph import Graph
    from pam_control.nodes.runtime import make_executor

    user = tmp_path / "rig.yaml"
    user.write_text("/fq/afsmc_controller:\n  ros__parameters:\n    afsmc:\n      phi: 0.02\n"
                    "/**:\n  ros__parameters:\n    model:\n      dead_time: 0.015\n")
    cfg = RunConfig(namespace="/fq", params_files=[str(user)], out="", plot=False, quiet=True)
    executor = make_executor("single", ros_context)
    graph = Graph(cfg, ros_context, executor)
    try:
        ctl = graph.nodes["afsmc_controller"]
        assert ctl.get_namespace() == "/fq"
        assert ctl.get_parameter("afsmc.phi").value == pytest.approx(0.02)
        assert ctl.get_parameter("model.dead_time").value == pytest.approx(0.015)
        assert ctl.core.controllers["afsmc"].phi == pytest.approx(0.02)
        assert ctl.get_parameter("joint_name").value == "pam_joint"  # from joint.yaml
    finally:
        graph.close()
        executor.shutdown()


def test_set_refuses_a_parameter_the_node_does_not_declare(capsys: Any) -> None:
    from pam_control.bringup import parse_args

    with pytest.raises(SystemExit):
        parse_args(["--set", "afsmc_controller.afsmc.phy=0.02"])
    assert "has no parameter 'afsmc.phy'" in capsys.readouterr().err
    cfg = parse_args(["--set", "afsmc_controller.afsmc.phi=0.02"])
    assert cfg.set_params == {"afsmc_controller": {"afsmc.phi": 0.02}}


def test_misspelled_yaml_keys_are_refused_with_the_file_and_section(tmp_path: Path) -> None:
    typo = tmp_path / "typo.yaml"
    typo.write_text("/**:\n  ros__parameters:\n    afsmc:\n      phy: 0.5\n"
                    "valve_driver:\n  ros__parameters:\n    tracking_error_limit: 0.3\n")
    cfg = RunConfig(params_files=[str(typo)])
    with pytest.raises(ValueError) as info:
        cfg.check_params_files()
    text = str(info.value)
    assert "/**: afsmc.phy" in text
    assert "valve_driver: tracking_error_limit" in text  # the controller's, not the driver's
    RunConfig().check_params_files()  # the package's own files are clean


def test_a_refused_yaml_value_ends_bringup_with_a_reason_not_a_traceback(
        tmp_path: Path, capfd: Any, monkeypatch: Any) -> None:
    from pam_control import bringup

    monkeypatch.setattr(bringup, "install_stop_handlers", lambda: None)  # keep pytest's

    bad = tmp_path / "bad.yaml"
    bad.write_text("/**:\n  ros__parameters:\n    afsmc:\n      alpha: 1.5\n")
    assert bringup.main(["--duration", "1", "--params-file", str(bad), "--out", "",
                         "--quiet", "--namespace", "/bad_yaml"]) == 2
    err = capfd.readouterr().err
    assert "0 < alpha < 1" in err and "Traceback" not in err
