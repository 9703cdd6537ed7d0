"""The package's Fast DDS profile for a process that may freeze (config/fastdds_udp_ingress.xml).

A process started with it must open no shared-memory port (so no publisher can be held in
that port's health check while the process is frozen) and must still receive what this
process publishes. A process without it, in the same run, does open one: the check can fail.
"""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import time
from typing import Any

from pam_test_utils import REPO, spin_until, udp_ingress_env

PROBE = """
import select, sys, rclpy
from std_msgs.msg import String
rclpy.init()
node = rclpy.create_node("dds_probe_" + sys.argv[1])
got = []
node.create_subscription(String, "dds_probe", lambda msg: got.append(msg.data), 10)
print("ready", flush=True)
while not select.select([sys.stdin], [], [], 0.0)[0]:
    rclpy.spin_once(node, timeout_sec=0.01)
print("received", len(got), got[-1] if got else "-", flush=True)
"""

SHM_PORT = re.compile(r"/dev/shm/fast(dds|rtps)_port\d+")


def _shm_ports(pid: int) -> set[str]:
    with open(f"/proc/{pid}/maps") as maps:
        return {m.group(0) for m in SHM_PORT.finditer(maps.read())}


def _start(tag: str, extra: dict[str, str]) -> subprocess.Popen:
    env = {**os.environ, "PYTHONUNBUFFERED": "1", **extra}
    return subprocess.Popen([sys.executable, "-c", PROBE, tag], stdin=subprocess.PIPE,
                            stdout=subprocess.PIPE, text=True, env=env, cwd=REPO,
                            start_new_session=True)


def test_a_process_with_the_udp_ingress_profile_opens_no_shared_memory_port(
        ros_context: Any) -> None:
    """No publisher maps a shared-memory port for the profiled process; it receives everything.

    A process maps the shared-memory ports it listens on and those it sends to, so this
    process's mapped ports grow by a peer's listening ports once it talks to that peer: they
    must grow for a peer without the profile (the control) and not for one with it.
    """
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from std_msgs.msg import String

    node = rclpy.create_node("dds_probe_publisher", context=ros_context)
    executor = SingleThreadedExecutor(context=ros_context)
    executor.add_node(node)
    pub = node.create_publisher(String, "dds_probe", 10)
    children: dict[str, subprocess.Popen] = {}
    ports = {"before": _shm_ports(os.getpid())}
    received = {}
    try:
        for tag, extra in (("shm", {}), ("udp", udp_ingress_env())):
            child = children[tag] = _start(tag, extra)
            assert child.stdout is not None and child.stdout.readline().strip() == "ready"
            assert spin_until(executor,
                              lambda: pub.get_subscription_count() == len(children), 20.0)
            for i in range(40):
                pub.publish(String(data=str(i)))
                executor.spin_once(timeout_sec=0.01)
            time.sleep(0.2)
            ports[tag] = _shm_ports(os.getpid())
        for tag, child in children.items():
            assert child.stdin is not None and child.stdout is not None
            child.stdin.write("report\n")
            child.stdin.flush()
            _, count, last = child.stdout.readline().split()
            received[tag] = (int(count), last)
    finally:
        executor.shutdown()
        node.destroy_node()
        for child in children.values():
            if child.poll() is None:
                os.killpg(child.pid, signal.SIGKILL)
            child.wait(timeout=10)
    assert ports["shm"] > ports["before"], f"no port of the control peer was mapped: {ports}"
    assert ports["udp"] == ports["shm"], \
        f"ports of the profiled peer were mapped: {sorted(ports['udp'] - ports['shm'])}"
    # the first messages can go before the subscriber has matched the writer in turn; the
    # rest arrive, the last one included
    assert received["udp"][1] == "39" and received["udp"][0] >= 20, received
    assert received["shm"][1] == "39" and received["shm"][0] >= 60, received
