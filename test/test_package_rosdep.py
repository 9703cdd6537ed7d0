"""package.xml: every dependency key resolves with rosdep (checked against a known list).

rosdep cannot be queried here (no rosdep database, no network in tests), so the keys are
checked against an allow-list copied from the sources rosdep resolves them from:

* ROS packages (resolved by name from the distribution file ``<distro>/distribution.yaml``
  of ros/rosdistro, Jazzy and Kilted both): rclpy, the message packages, ament_index_python,
  launch, launch_ros.
* System keys of ros/rosdistro ``rosdep/python.yaml``: python3-numpy, python3-yaml,
  python3-can, python3-matplotlib, python3-pytest; and ``canopen-pip`` (a pip key: rosdep
  installs the PyPI package ``canopen``; python.yaml has no ``python3-canopen`` key).

A key outside the list (``ruff`` was one: rosdep has no such key, so
``rosdep install --from-paths`` failed) must be checked in rosdistro before it is added here.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET

from pam_test_utils import REPO

ROS_PACKAGE_KEYS = frozenset({
    "rclpy", "std_msgs", "sensor_msgs", "trajectory_msgs", "diagnostic_msgs", "std_srvs",
    "lifecycle_msgs", "builtin_interfaces", "ament_index_python", "launch", "launch_ros",
    "ament_copyright", "ament_flake8", "ament_pep257", "control_msgs",
})
SYSTEM_KEYS = frozenset({
    "python3-numpy", "python3-yaml", "python3-can", "python3-matplotlib", "python3-pytest",
    "python3-setuptools", "canopen-pip",
})
DEPEND_TAGS = ("depend", "build_depend", "exec_depend", "test_depend", "build_export_depend",
               "buildtool_depend", "doc_depend")


def _depends() -> list[tuple[str, str]]:
    root = ET.parse(REPO / "package.xml").getroot()
    return [(e.tag, (e.text or "").strip()) for e in root if e.tag in DEPEND_TAGS]


def test_every_depend_key_is_a_known_rosdep_key() -> None:
    unknown = [(tag, key) for tag, key in _depends()
               if key not in ROS_PACKAGE_KEYS | SYSTEM_KEYS]
    assert not unknown, f"package.xml keys rosdep cannot resolve: {unknown}"


def test_the_runtime_python_dependencies_are_declared() -> None:
    keys = {key for _, key in _depends()}
    assert {"python3-can", "canopen-pip", "python3-numpy", "python3-yaml", "rclpy"} <= keys
    assert "ruff" not in keys
