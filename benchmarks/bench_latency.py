"""Sample->valve latency and loop period: pam_control's graph against a bare rclpy relay.

Runs, one after the other in one invocation (so that they share the machine's state):

* ``bare composed``   — three minimal rclpy nodes in one process (200 Hz steady timer ->
  JointState -> FluidPressure (muscle 1's absolute set pressure, as the controller sends it)
  -> a subscriber that timestamps arrival), same executor kind;
* ``pam composed``    — ``bringup --layout composed`` on the fake rig;
* ``bare processes``  — the same relay with the middle node in a second process;
* ``pam processes``   — ``bringup --layout processes``.

For the bare relay, latency is (arrival at the "valve" node − sample stamp). For pam_control
it is (valve driver's CAN write − sample stamp), as the valve driver measures it. The period
is the spacing of consecutive sample stamps. Nothing is asserted: the script prints what it
measured next to the targets (composed p99 <= 0.5 ms, no missed samples).

Usage: ``./run.sh bench latency [--duration 60] [--executor events|single] [--only pam]``
(``--duration 300`` for the 5-minute soak of the issue). Ctrl-C or SIGTERM ends it between two
executor steps: the graph's valves go to their safe state, the rows measured so far are
printed, exit code 128 + the signal's number, no traceback.
"""

from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from pam_control.core import metrics  # noqa: E402
from pam_control.core.joint import AMBIENT_PA  # noqa: E402
from pam_control.core.units import P0_PA, PA_PER_KPA  # noqa: E402

PERIOD = 0.005


def _relay_nodes(context, roles: set[str], samples: list[float], stamps: list[float],
                 namespace: str = "/bare"):
    from rclpy.node import Node
    from sensor_msgs.msg import FluidPressure, JointState

    from pam_control.nodes.qos import QOS_CONTROL, steady_clock

    nodes = []
    if "sensor" in roles:
        sensor = Node("bare_sensor", namespace=namespace, context=context)
        pub = sensor.create_publisher(JointState, "joint_states", QOS_CONTROL)
        msg = JointState(name=["j"], position=[0.0], velocity=[0.0])

        def tick() -> None:
            msg.header.stamp = sensor.get_clock().now().to_msg()
            pub.publish(msg)

        sensor.create_timer(PERIOD, tick, clock=steady_clock())
        nodes.append(sensor)
    if "controller" in roles:
        ctrl = Node("bare_controller", namespace=namespace, context=context)
        cpub = ctrl.create_publisher(FluidPressure, "pressure_command", QOS_CONTROL)
        out = FluidPressure()
        p1_at_zero = AMBIENT_PA + P0_PA  # the same absolute P1 as the controller's command

        def on_sample(m: JointState) -> None:
            out.header.stamp = m.header.stamp
            out.fluid_pressure = p1_at_zero + m.position[0] * PA_PER_KPA
            cpub.publish(out)

        ctrl.create_subscription(JointState, "joint_states", on_sample, QOS_CONTROL)
        nodes.append(ctrl)
    if "valve" in roles:
        valve = Node("bare_valve", namespace=namespace, context=context)

        def on_cmd(m: FluidPressure) -> None:
            now = valve.get_clock().now().nanoseconds
            stamp = m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec
            samples.append((now - stamp) * 1e-6)
            stamps.append(stamp * 1e-9)

        valve.create_subscription(FluidPressure, "pressure_command", on_cmd, QOS_CONTROL)
        nodes.append(valve)
    return nodes


def run_bare(layout: str, duration: float, executor_kind: str) -> dict:
    """Run the bare relay; returns latency [ms] samples and sample stamps [s]."""
    import rclpy
    from rclpy.context import Context
    from rclpy.signals import SignalHandlerOptions

    from pam_control.launcher.graph import spin_once
    from pam_control.nodes.runtime import make_executor

    context = Context()
    rclpy.init(context=context, signal_handler_options=SignalHandlerOptions.NO)
    samples: list[float] = []
    stamps: list[float] = []
    child = None
    roles = {"sensor", "controller", "valve"} if layout == "composed" else {"sensor", "valve"}
    executor = make_executor(executor_kind, context)
    nodes = _relay_nodes(context, roles, samples, stamps)
    for node in nodes:
        executor.add_node(node)
    try:
        if layout == "processes":
            child = subprocess.Popen(
                [sys.executable, __file__, "--role", "controller", "--executor", executor_kind],
                start_new_session=True)
            deadline = time.monotonic() + 20
            while not samples and time.monotonic() < deadline:
                spin_once(executor)
            samples.clear()
            stamps.clear()
        end = time.monotonic() + duration
        while time.monotonic() < end:
            spin_once(executor)
    finally:
        if child is not None:
            os.killpg(child.pid, signal.SIGINT)
            child.wait(timeout=10)
        for node in nodes:
            executor.remove_node(node)
            node.destroy_node()
        executor.shutdown()
        rclpy.try_shutdown(context=context)
    return {"latency_ms": samples, "stamps": stamps}


def run_pam(layout: str, duration: float, executor_kind: str) -> dict:
    """Run bringup on the fake rig; returns the valve driver's latencies and sample stamps."""
    from pam_control.launcher.config import RunConfig
    from pam_control.launcher.graph import run

    cfg = RunConfig(layout=layout, duration=duration, executor=executor_kind,
                    out="", plot=False, quiet=True)
    summary = run(cfg)
    rows = summary["rows"]
    return {"latency_ms": summary["latency_ms_samples"], "stamps": list(rows[:, 0]),
            "rmse": summary["rmse_deg"]}


def child_controller(executor_kind: str) -> None:
    """Run the relay's middle node in a process of its own (processes layout)."""
    import rclpy

    from pam_control.nodes.runtime import make_executor, spin_while_ok

    rclpy.init()
    context = rclpy.get_default_context()
    executor = make_executor(executor_kind, context)
    for node in _relay_nodes(context, {"controller"}, [], []):
        executor.add_node(node)
    try:
        spin_while_ok(executor, context)
    except KeyboardInterrupt:
        pass
    rclpy.try_shutdown()


def report(name: str, result: dict) -> str:
    """One row of the result table."""
    lat = metrics.latency_stats(result["latency_ms"])
    st = np.asarray(result["stamps"], dtype=float)
    periods = np.diff(st) * 1e3 if st.size > 1 else np.zeros(1)
    missed = metrics.missed_samples(st, PERIOD)
    extra = f"  RMSE {result['rmse']:.2f} deg" if "rmse" in result else ""
    return (f"{name:16s} n={lat['n']:7.0f}  latency p50 {lat['p50']:6.3f}  p99 {lat['p99']:6.3f}"
            f"  max {lat['max']:7.3f} ms   period p50 {np.median(periods):6.3f}  "
            f"p99 {np.percentile(periods, 99):6.3f} ms  missed {missed}{extra}")


def main() -> int:
    """Run the comparison and print the table."""
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--duration", type=float, default=60.0, help="seconds per run")
    p.add_argument("--executor", choices=("events", "single"), default="events")
    p.add_argument("--only", choices=("bare", "pam"), default=None)
    p.add_argument("--layouts", default="composed,processes")
    p.add_argument("--role", default=None, help=argparse.SUPPRESS)
    a = p.parse_args()
    if a.role == "controller":
        child_controller(a.executor)
        return 0
    from pam_control.launcher.graph import install_stop_handlers
    from pam_control.stopping import stop_signal_of

    install_stop_handlers()
    rows: list[str] = []
    print(f"bench_latency: {a.duration:.0f} s per run, executor {a.executor}, "
          f"ROS_DOMAIN_ID={os.environ.get('ROS_DOMAIN_ID')}, "
          f"distro {os.environ.get('PAM_ROS_DISTRO', '?')}", flush=True)
    runs = [(kind, layout) for layout in a.layouts.split(",") for kind in ("bare", "pam")
            if a.only in (None, kind)]
    try:
        for kind, layout in runs:
            run_one = run_bare if kind == "bare" else run_pam
            rows.append(report(f"{kind} {layout}", run_one(layout, a.duration, a.executor)))
            print(rows[-1], flush=True)
    except KeyboardInterrupt as exc:
        signum = stop_signal_of(exc)
        print(f"bench_latency: stopped by {signal.Signals(signum).name} after {len(rows)} of "
              f"{len(runs)} runs" + ("; measured:\n" + "\n".join(rows) if rows else ""),
              flush=True)
        return 128 + signum
    print("\ntarget: pam composed latency p99 <= 0.5 ms, 0 missed samples\n" + "\n".join(rows))
    return 0


if __name__ == "__main__":
    sys.exit(main())
