"""The package's Fast DDS profile for a process that may freeze (config/fastdds_udp_ingress.xml).

A process started with it must open no shared-memory port (so no publisher can be held in
that port's health check while the process is frozen) and must still receive what this
process publishes. A process without it, in the same run, does open one: the check can fail.
"""

from __future__ import annotations

import os
import re
import select
import signal
import subprocess
import sys
from typing import Any

from pam_test_utils import REPO, spin_until, udp_ingress_env

PROBE = """
import select, sys, time, rclpy
from std_msgs.msg import String
rclpy.init()
node = rclpy.create_node("dds_probe_" + sys.argv[1])
got = []
sub = node.create_subscription(String, "dds_probe", lambda msg: got.append(msg.data), 100)
while sub.get_publisher_count() == 0:
    rclpy.spin_once(node, timeout_sec=0.01)
print("ready", flush=True)
while not select.select([sys.stdin], [], [], 0.0)[0]:
    rclpy.spin_once(node, timeout_sec=0.01)
last = sys.stdin.readline().split()[1]
end = time.monotonic() + 10.0
while (not got or got[-1] != last) and time.monotonic() < end:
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
    pub = node.create_publisher(String, "dds_probe", 100)
    children: dict[str, subprocess.Popen] = {}
    ports = {"before": _shm_ports(os.getpid())}
    received = {}
    try:
        for tag, extra in (("shm", {}), ("udp", udp_ingress_env())):
            child = children[tag] = _start(tag, extra)
            assert child.stdout is not None
            # DDS discovery runs on Fast DDS's own threads: no spinning needed meanwhile
            assert select.select([child.stdout], [], [], 20.0)[0], \
                f"{tag}: the probe never matched the publisher"
            assert child.stdout.readline().strip() == "ready"
            assert spin_until(executor,
                              lambda: pub.get_subscription_count() == len(children), 20.0)
            for i in range(40):
                pub.publish(String(data=str(i)))
                executor.spin_once(timeout_sec=0.01)
            ports[tag] = _shm_ports(os.getpid())
        for tag, child in children.items():
            assert child.stdin is not None and child.stdout is not None
            child.stdin.write("report 39\n")  # it waits up to 10 s for the last message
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
    # reliable, both ends matched before the first message (the child reports ready once it
    # sees the publisher), queues of 100: nothing is lost on loopback
    assert received == {"shm": (80, "39"), "udp": (40, "39")}, received
