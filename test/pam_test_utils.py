"""Helpers for node and graph tests: bounded spinning and child processes that are always reaped.

All waits are bounded and measured on ``time.monotonic()``; nothing here sleeps a fixed time
to "let things settle".
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parents[1]

UDP_INGRESS_PROFILE = REPO / "config" / "fastdds_udp_ingress.xml"
"""The package's Fast DDS profile for a process that may be frozen (see the file)."""


def udp_ingress_env() -> dict[str, str]:
    """Return the environment that gives a new ROS process :data:`UDP_INGRESS_PROFILE`.

    Fast DDS 3 reads ``FASTDDS_DEFAULT_PROFILES_FILE``; Fast DDS 2 (Jazzy's ``ros-fastrtps``
    wheel) only ``FASTRTPS_DEFAULT_PROFILES_FILE``, which Fast DDS 3 reports as deprecated.
    """
    from importlib.metadata import PackageNotFoundError, version

    try:
        version("ros-fastrtps")
    except PackageNotFoundError:
        return {"FASTDDS_DEFAULT_PROFILES_FILE": str(UDP_INGRESS_PROFILE)}
    return {"FASTRTPS_DEFAULT_PROFILES_FILE": str(UDP_INGRESS_PROFILE)}


def spin_until(
    executor: Any, predicate: Callable[[], bool], timeout: float, period: float = 0.005
) -> bool:
    """Spin ``executor`` until ``predicate()`` is true or ``timeout`` seconds have passed.

    Returns
    -------
    bool
        Whether the predicate became true within the timeout.
    """
    deadline = time.monotonic() + timeout
    while True:
        if predicate():
            return True
        remaining = deadline - time.monotonic()
        if remaining <= 0.0:
            return predicate()
        executor.spin_once(timeout_sec=min(period, remaining))


def spin_for(executor: Any, duration: float, period: float = 0.005) -> None:
    """Spin ``executor`` for ``duration`` seconds of monotonic time."""
    deadline = time.monotonic() + duration
    while (remaining := deadline - time.monotonic()) > 0.0:
        executor.spin_once(timeout_sec=min(period, remaining))


def wait_until(predicate: Callable[[], bool], timeout: float, period: float = 0.01) -> bool:
    """Poll ``predicate`` (no executor) until true or ``timeout`` seconds have passed."""
    deadline = time.monotonic() + timeout
    while not predicate():
        if time.monotonic() >= deadline:
            return predicate()
        time.sleep(period)
    return True


class NodeProcess:
    """A ``python -m <module>`` child in its own process group, with its output captured.

    The child inherits this process's environment (DDS isolation set by conftest.py) and the
    repository on ``PYTHONPATH``. :meth:`stop` sends SIGINT, then SIGKILL to the whole group
    after ``grace`` seconds, so no grandchild survives a test.
    """

    def __init__(self, module: str, args: Sequence[str] = (), name: str | None = None,
                 env: dict[str, str] | None = None) -> None:
        self.name = name or module.rsplit(".", 1)[-1]
        child_env = dict(os.environ)
        child_env["PYTHONPATH"] = str(REPO) + os.pathsep + child_env.get("PYTHONPATH", "")
        child_env["PYTHONUNBUFFERED"] = "1"
        if env:
            child_env.update(env)
        self.log_path = Path(os.environ.get("PYTEST_TMPDIR", "/tmp")) / (
            f"pam-{self.name}-{os.getpid()}-{time.monotonic_ns()}.log")
        self._log = open(self.log_path, "w+b")  # noqa: SIM115 - closed in stop()
        self.popen = subprocess.Popen(
            [sys.executable, "-m", module, *args],
            stdout=self._log, stderr=subprocess.STDOUT, env=child_env,
            start_new_session=True, cwd=REPO,
        )

    @property
    def pid(self) -> int:
        return self.popen.pid

    def alive(self) -> bool:
        return self.popen.poll() is None

    def output(self) -> str:
        self._log.flush()
        return self.log_path.read_text(errors="replace")

    def signal(self, sig: int) -> None:
        """Send ``sig`` to the child's whole process group."""
        if self.alive():
            try:
                os.killpg(self.popen.pid, sig)
            except ProcessLookupError:
                pass

    def kill(self) -> None:
        """SIGKILL, as a crash would: no clean-up code of the child runs."""
        self.signal(signal.SIGKILL)
        self.popen.wait(timeout=10)

    def stop(self, grace: float = 5.0) -> int | None:
        """SIGINT, wait up to ``grace`` s, then SIGKILL the group; returns the exit code."""
        self.signal(signal.SIGINT)
        try:
            self.popen.wait(timeout=grace)
        except subprocess.TimeoutExpired:
            self.signal(signal.SIGKILL)
            self.popen.wait(timeout=10)
        try:  # reap any grandchild left in the group
            os.killpg(self.popen.pid, signal.SIGKILL)
        except (ProcessLookupError, PermissionError):
            pass
        if not self._log.closed:
            self._log.close()
        return self.popen.returncode


class ProcessReaper:
    """Starts :class:`NodeProcess` children and stops every one of them at teardown."""

    def __init__(self) -> None:
        self._children: list[NodeProcess] = []

    def start(self, module: str, args: Sequence[str] = (), **kwargs: Any) -> NodeProcess:
        child = NodeProcess(module, args, **kwargs)
        self._children.append(child)
        return child

    def reap_all(self) -> None:
        for child in reversed(self._children):
            child.stop()
        self._children.clear()
