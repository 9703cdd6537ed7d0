"""Test session set-up: DDS isolation before anything imports rclpy, and shared fixtures.

Every ROS participant started by the suite (in-process or as a child process) runs with
``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` and a ``ROS_DOMAIN_ID`` chosen for this run, so
that nothing leaves the machine and concurrent runs do not hear each other. A domain set in
the caller's shell (e.g. a robot on domain 0) is deliberately *not* reused; set
``PAM_TEST_ROS_DOMAIN_ID`` to force one.
"""

from __future__ import annotations

import os
import sys

os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
os.environ.pop("ROS_STATIC_PEERS", None)
os.environ["ROS_DOMAIN_ID"] = os.environ.get(
    "PAM_TEST_ROS_DOMAIN_ID", str(101 + os.getpid() % 100)
)
assert "rclpy" not in sys.modules, "rclpy was imported before test/conftest.py isolated DDS"

import pytest  # noqa: E402
from pam_test_utils import NodeProcess, ProcessReaper  # noqa: E402


def pytest_report_header(config: pytest.Config) -> list[str]:
    return [
        f"ROS_DOMAIN_ID={os.environ['ROS_DOMAIN_ID']} "
        f"ROS_AUTOMATIC_DISCOVERY_RANGE={os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE']} "
        f"distro={os.environ.get('PAM_ROS_DISTRO', '?')}"
    ]


@pytest.fixture
def ros_context():
    """Yield an initialised rclpy context of its own, shut down after the test."""
    import rclpy
    from rclpy.context import Context

    context = Context()
    rclpy.init(context=context)
    try:
        yield context
    finally:
        rclpy.try_shutdown(context=context)


@pytest.fixture
def processes():
    """Start node processes with ``processes.start(...)``; all are reaped at teardown."""
    reaper = ProcessReaper()
    try:
        yield reaper
    finally:
        reaper.reap_all()


__all__ = ["NodeProcess"]
