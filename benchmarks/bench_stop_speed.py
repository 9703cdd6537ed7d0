"""Peak joint speed of each controlled stop of the valve driver, on the fake rig's physics.

For each fault (watchdog after the hold, deactivate, a NaN command, ``~/stop``, shutdown, a
killed/hung driver = the valve module's own fallback) the script starts a real ValveDriver node
in-process, tracks ΔP = 50 kPa with the rig at rest at θ ≈ 29.8°, injects the fault and samples
the rig's *true* joint speed every 2 ms until the valves are safe. Nothing is asserted: it
prints what it measured next to the limit (``stop_max_speed``, 30 °/s by default); a step stop
(the driver before issue 12) measures ≈ 1,100 °/s.

Usage: ``./run.sh bench stop_speed [--repeat 3] [--dp 50000]``
(run on a quiet machine: a stalled executor makes late staircase steps).
"""

from __future__ import annotations

import argparse
import math
import sys
import threading
import time
import uuid
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

FAULTS = ("watchdog", "deactivate", "nan", "stop_service", "shutdown", "driver_loss")


def _run(fault: str, dp: float, context) -> tuple[float, float]:
    """Return (peak |omega| [deg/s], seconds to the safe state) of one stop."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.parameter import Parameter
    from sensor_msgs.msg import FluidPressure
    from std_srvs.srv import Trigger

    from pam_control.canbus.bus import open_bus
    from pam_control.canbus.codec import CanConfig
    from pam_control.canbus.devices import ValveModuleEmulator
    from pam_control.canbus.ramp import DC_GAIN_DEG_PER_KPA
    from pam_control.core.joint import JointDescription, command_pressure
    from pam_control.nodes.qos import QOS_CONTROL
    from pam_control.nodes.valve_driver import ValveDriver
    from pam_control.rig.cosim import RealtimeRig
    from pam_control.rig.physics import RigModel, RigParams

    JOINT = JointDescription()  # noqa: N806 - the package defaults of config/joint.yaml
    channel = f"bench-{uuid.uuid4().hex[:8]}"
    rig = RealtimeRig(RigModel(RigParams()))
    module_bus = open_bus("inproc", channel)
    module = ValveModuleEmulator(module_bus, rig, CanConfig())
    module.start()
    driver = ValveDriver(context=context, namespace="bench", parameter_overrides=[
        Parameter("can.channel", value=channel), Parameter("max_command_age", value=0.5)])
    tester = rclpy.create_node("bench_tester", context=context, namespace="bench")
    pub = tester.create_publisher(FluidPressure, "pressure_command", QOS_CONTROL)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(driver)
    executor.add_node(tester)

    def spin(duration: float, command: float | None = None) -> None:
        end = time.monotonic() + duration
        while time.monotonic() < end:
            if command is not None:
                # pressure_command: muscle 1's absolute set pressure ambient + P0 + dP
                msg = FluidPressure(fluid_pressure=command_pressure(command, JOINT))
                msg.header.stamp = tester.get_clock().now().to_msg()
                pub.publish(msg)
            executor.spin_once(timeout_sec=0.005)

    spin(1.0)
    spin(0.1, dp)
    with rig.lock:
        rig._advance(time.monotonic())
        rig.model.reset(math.radians(DC_GAIN_DEG_PER_KPA * dp * 1e-3))
        rig.model.set_valve_setpoints(200e3 + dp, 200e3 - dp)
    spin(0.3, dp)
    samples: list[float] = []
    done = threading.Event()

    def probe() -> None:
        while not done.is_set():
            samples.append(abs(math.degrees(rig.true_state(at=time.monotonic())["omega"])))
            time.sleep(0.002)

    thread = threading.Thread(target=probe, daemon=True)
    thread.start()
    t0 = time.monotonic()
    if fault == "deactivate":
        driver.trigger_deactivate()
    elif fault == "nan":
        spin(0.01, math.nan)
    elif fault == "stop_service":
        client = tester.create_client(Trigger, "valve_driver/stop")
        client.wait_for_service(timeout_sec=5.0)
        future = client.call_async(Trigger.Request())
        while not future.done():
            executor.spin_once(timeout_sec=0.01)
    elif fault == "shutdown":
        driver.shutdown_safely()
    if fault == "driver_loss":
        while module.setpoints != (200e3, 200e3) and time.monotonic() - t0 < 10.0:
            time.sleep(0.01)
        driver._bus.shutdown()  # a dead driver must not ramp again on destroy
        driver._bus = None
    elif fault != "shutdown":
        while driver._guard.state != "safe" and time.monotonic() - t0 < 10.0:
            executor.spin_once(timeout_sec=0.005)
    took = time.monotonic() - t0
    time.sleep(0.3)
    done.set()
    thread.join(1.0)
    driver.destroy_node()
    tester.destroy_node()
    executor.shutdown()
    module.stop()
    module_bus.shutdown()
    return max(samples, default=math.nan), took


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=1)
    parser.add_argument("--dp", type=float, default=50e3, help="dP before the stop [Pa]")
    parser.add_argument("--only", choices=FAULTS, action="append")
    args = parser.parse_args()
    import rclpy
    from rclpy.context import Context

    context = Context()
    rclpy.init(context=context)
    try:
        print(f"stop from dP = {args.dp * 1e-3:.0f} kPa (theta ~ {0.595 * args.dp * 1e-3:.1f} "
              "deg); limit stop_max_speed = 30 deg/s")
        for fault in args.only or FAULTS:
            for _ in range(args.repeat):
                peak, took = _run(fault, args.dp, context)
                print(f"  {fault:13s} peak {peak:7.1f} deg/s   safe after {took:5.2f} s")
    finally:
        rclpy.try_shutdown(context=context)
    return 0


if __name__ == "__main__":
    import stop_cleanly

    sys.exit(stop_cleanly.run("bench_stop_speed", main))
