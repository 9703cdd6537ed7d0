"""``pam_unix``: the machine-local cross-process CAN bus, alone and under the drivers.

The last test is the point of it: fake_hardware in one process, angle_sensor and valve_driver
in others (as ``ros2 run`` starts them), joint samples flow over the bus.
"""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import textwrap
import uuid
from pathlib import Path

import can
import pytest
from pam_test_utils import REPO, spin_until

from pam_control.canbus.unixbus import INTERFACE, UnixSocketBus, channel_dir


@pytest.fixture
def channel(tmp_path, monkeypatch) -> str:
    monkeypatch.setenv("PAM_CAN_DIR", str(tmp_path / "can"))
    return f"u{uuid.uuid4().hex[:8]}"


def _msg(can_id: int, data: bytes = b"", **kw) -> can.Message:
    return can.Message(arbitration_id=can_id, data=data, is_extended_id=False, **kw)


def test_frames_reach_every_other_bus_with_filters(channel) -> None:
    a, b, c = UnixSocketBus(channel), UnixSocketBus(channel), UnixSocketBus(
        channel, can_filters=[{"can_id": 0x181, "can_mask": 0x7FF}])
    try:
        a.send(_msg(0x080, b"\x07"))
        a.send(_msg(0x181, b"\x01\x02\x03"))
        a.send(can.Message(arbitration_id=0x1ABCDE, data=b"\xff" * 8, is_extended_id=True))
        a.send(can.Message(arbitration_id=0x701, is_remote_frame=True, dlc=1,
                           is_extended_id=False))
        got = [b.recv(1.0) for _ in range(4)]
        assert [m.arbitration_id for m in got] == [0x080, 0x181, 0x1ABCDE, 0x701]
        assert bytes(got[1].data) == b"\x01\x02\x03" and got[1].dlc == 3
        assert got[2].is_extended_id and bytes(got[2].data) == b"\xff" * 8
        assert got[3].is_remote_frame and got[3].dlc == 1
        assert b.recv(0.0) is None
        only = c.recv(1.0)
        assert only.arbitration_id == 0x181 and c.recv(0.0) is None  # filtered
        assert a.recv(0.0) is None  # not its own frames
    finally:
        for bus in (a, b, c):
            bus.shutdown()
    assert not list(channel_dir(channel).glob("*.sock"))  # every bus removed its socket


def test_a_dead_peer_is_forgotten_and_a_full_one_drops(channel) -> None:
    a = UnixSocketBus(channel, send_buffer=4096)
    stale = channel_dir(channel) / "99999-0.sock"
    dead = socket.socket(socket.AF_UNIX, socket.SOCK_SEQPACKET)
    dead.bind(str(stale))
    dead.close()  # the file stays, nobody listens: a SIGKILLed process's leftover
    slow = UnixSocketBus(channel)
    try:
        for _ in range(200):
            a.send(_msg(0x80, b"\x00"))
        assert not stale.exists()
        assert a.dropped > 0 and a.sent == 200  # the never-reading peer overran 4 KiB
        got = 0
        while slow.recv(0.0) is not None:
            got += 1
        assert 0 < got == 200 - a.dropped  # in order, nothing duplicated
    finally:
        a.shutdown()
        slow.shutdown()


def test_channel_names_are_checked(channel) -> None:
    with pytest.raises(ValueError, match="non-empty"):
        channel_dir(" ")
    with pytest.raises(ValueError, match="plain name"):
        channel_dir("a/b")
    assert channel_dir("/abs/dir") == Path("/abs/dir")


ECHO = textwrap.dedent("""
    import sys
    import can
    from pam_control.canbus.unixbus import UnixSocketBus
    bus = UnixSocketBus(sys.argv[1])
    print("ready", flush=True)
    for _ in range(int(sys.argv[2])):
        m = bus.recv(5.0)
        if m is None:
            sys.exit(3)
        bus.send(can.Message(arbitration_id=m.arbitration_id + 1, data=m.data,
                             is_extended_id=False))
    bus.shutdown()
""")


def test_frames_cross_processes(channel) -> None:
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    child = subprocess.Popen([sys.executable, "-c", ECHO, channel, "50"], env=env,
                             stdout=subprocess.PIPE, text=True)
    bus = UnixSocketBus(channel)
    try:
        assert child.stdout.readline().strip() == "ready"
        for i in range(50):
            bus.send(_msg(0x100, bytes([i])))
            reply = bus.recv(2.0)
            assert reply is not None and reply.arbitration_id == 0x101
            assert bytes(reply.data) == bytes([i])
        assert child.wait(timeout=10) == 0
    finally:
        bus.shutdown()
        if child.poll() is None:
            child.kill()
            child.wait()


def _entry_point_path(tmp_path: Path) -> Path:
    """Make what installing the package adds: a dist-info with the can.interface entry."""
    site = tmp_path / "site"
    info = site / "pam_control-0.1.0.dist-info"
    info.mkdir(parents=True)
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: pam_control\nVersion: 0.1.0\n")
    setup = (REPO / "setup.py").read_text()
    assert '"pam_unix": "pam_control.canbus.unixbus:UnixSocketBus"' in setup
    (info / "entry_points.txt").write_text(
        "[can.interface]\npam_unix = pam_control.canbus.unixbus:UnixSocketBus\n")
    return site


def test_registered_as_a_python_can_interface(channel, tmp_path) -> None:
    site = _entry_point_path(tmp_path)
    code = textwrap.dedent(f"""
        import can
        assert {INTERFACE!r} in can.VALID_INTERFACES, sorted(can.VALID_INTERFACES)
        from pam_control.nodes.can_params import _check_can_interface
        assert _check_can_interface({INTERFACE!r}) is None
        from pam_control.canbus.bus import open_bus
        a = open_bus({INTERFACE!r}, {channel!r}, 500000)
        b = can.Bus(interface={INTERFACE!r}, channel={channel!r})
        a.send(can.Message(arbitration_id=0x80, data=b"", is_extended_id=False))
        assert b.recv(1.0).arbitration_id == 0x80
        a.shutdown(); b.shutdown()
    """)
    env = {**os.environ, "PYTHONPATH": f"{REPO}{os.pathsep}{site}"}
    done = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True,
                          text=True, timeout=60)
    assert done.returncode == 0, done.stderr


def test_fake_rig_and_drivers_in_separate_processes(ros_context, processes, channel,
                                                    tmp_path) -> None:
    """fake_hardware, angle_sensor and valve_driver as three processes on one pam_unix bus."""
    from rclpy.executors import SingleThreadedExecutor
    from sensor_msgs.msg import FluidPressure, JointState

    from pam_control.nodes.qos import QOS_STREAM

    site = _entry_point_path(tmp_path)
    env = {"PYTHONPATH": f"{REPO}{os.pathsep}{site}", "PAM_CAN_DIR": os.environ["PAM_CAN_DIR"]}
    ns = f"/ux{uuid.uuid4().hex[:6]}"
    bus = ["-p", f"can.interface:={INTERFACE}", "-p", f"can.channel:={channel}"]
    ros = ["--ros-args", "-r", f"__ns:={ns}", *bus]
    processes.start("pam_control.nodes.fake_hardware",
                    [*ros, "-p", "initial_theta:=0.1", "-p", "true_state_period:=0.0"],
                    env=env)
    sensor = processes.start("pam_control.nodes.angle_sensor", ros, env=env)
    valve = processes.start("pam_control.nodes.valve_driver", ros, env=env)
    node = __import__("rclpy").create_node("ux_listener", context=ros_context, namespace=ns)
    executor = SingleThreadedExecutor(context=ros_context)
    executor.add_node(node)
    samples: list = []
    pressures: list = []
    # a queue of 10: every sample, not the newest one when this executor comes (beside a hog
    # the depth-1 control QoS left a median 7.4 ms between the samples received here)
    node.create_subscription(JointState, "joint_states", samples.append, QOS_STREAM)
    node.create_subscription(FluidPressure, "valve/muscle_1/pressure", pressures.append,
                             QOS_STREAM)
    try:
        ok = spin_until(executor, lambda: len(samples) >= 100 and len(pressures) >= 20, 30.0)
        assert ok, (f"{len(samples)} samples, {len(pressures)} pressures\n"
                    f"{sensor.output()[-2000:]}\n{valve.output()[-2000:]}")
        # the ADC module of the other process answered every SYNC: a 200 Hz stream of
        # plausible angles (the rig starts at 0.1 rad and swings before the drivers are up)
        stamps = [m.header.stamp.sec * 10**9 + m.header.stamp.nanosec for m in samples]
        gaps = sorted(b - a for a, b in zip(stamps, stamps[1:], strict=False))
        assert gaps[len(gaps) // 2] == pytest.approx(5e6, abs=1e6)
        assert all(abs(m.position[0]) < 0.5 for m in samples)
        # and the valve module's pressures reached the valve driver
        # (absolute: ambient + the rig's P0-ish muscle pressure)
        assert all(101325.0 < m.fluid_pressure < 101325.0 + 600e3 for m in pressures)
        assert sensor.alive() and valve.alive()
    finally:
        node.destroy_node()
        executor.shutdown()
