"""Package metadata and lint: what a ROS user and ``colcon build`` rely on."""

from __future__ import annotations

import ast
import importlib
import subprocess
import sys
import xml.etree.ElementTree as ET

import pytest
from pam_test_utils import REPO

import pam_control


def _setup_executables() -> dict[str, str]:
    tree = ast.parse((REPO / "setup.py").read_text())
    for node in ast.walk(tree):
        if isinstance(node, ast.Assign) and getattr(node.targets[0], "id", "") == "EXECUTABLES":
            return ast.literal_eval(node.value)
    raise AssertionError("setup.py has no EXECUTABLES table")


def test_package_xml_is_format_3_with_every_dependency() -> None:
    root = ET.parse(REPO / "package.xml").getroot()
    assert root.tag == "package" and root.get("format") == "3"
    assert root.findtext("name") == "pam_control"
    assert root.findtext("version") == pam_control.__version__
    assert root.findtext("license") == "Apache-2.0" and (REPO / "LICENSE").is_file()
    assert root.find("export/build_type").text == "ament_python"
    deps = {e.text for e in root if e.tag.endswith("depend")}
    for key in ("rclpy", "std_msgs", "sensor_msgs", "trajectory_msgs", "diagnostic_msgs",
                "std_srvs", "lifecycle_msgs", "python3-numpy", "python3-yaml", "python3-can",
                "python3-pytest"):
        assert key in deps, f"package.xml lacks a dependency on {key}"


def test_setup_cfg_installs_scripts_where_ros2_run_looks() -> None:
    text = (REPO / "setup.cfg").read_text()
    assert "script_dir=$base/lib/pam_control" in text
    assert "install_scripts=$base/lib/pam_control" in text
    assert (REPO / "resource" / "pam_control").is_file()


def test_public_executables_are_the_documented_ones() -> None:
    assert set(_setup_executables()) == {
        "valve_driver", "angle_sensor", "reference_generator", "afsmc_controller",
        "fake_hardware", "bringup", "experiments", "identify"}


@pytest.mark.parametrize("name", sorted(_setup_executables()))
def test_every_entry_point_resolves_and_prints_help(name: str) -> None:
    module_name, func = _setup_executables()[name].split(":")
    assert callable(getattr(importlib.import_module(module_name), func))
    done = subprocess.run([sys.executable, "-m", module_name, "--help"], cwd=REPO,
                          capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr
    assert "usage" in done.stdout.lower()


def test_ruff_lint_and_docstyle() -> None:
    pytest.importorskip("ruff", reason="ruff comes from requirements/*.txt (no rosdep key)")
    done = subprocess.run(
        [sys.executable, "-m", "ruff", "check", "--no-cache", "pam_control", "test",
         "benchmarks"], cwd=REPO, capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stdout + done.stderr


def test_core_never_imports_rclpy() -> None:
    offenders = []
    for sub in ("core", "rig", "canbus", "sim", "identify"):
        for path in sorted((REPO / "pam_control" / sub).glob("*.py")):
            tree = ast.parse(path.read_text())
            for node in ast.walk(tree):
                names = ([a.name for a in node.names] if isinstance(node, ast.Import)
                         else [node.module or ""] if isinstance(node, ast.ImportFrom) else [])
                if any(n == "rclpy" or n.startswith("rclpy.") for n in names):
                    offenders.append(str(path.relative_to(REPO)))
    assert not offenders, f"algorithm modules import rclpy: {offenders}"
