r"""Peak joint speed of a stop ramp when the driver, or the emulated module, is starved (real time).

The valve driver re-bases on the valve module's fallback after a stall longer than the module's
RPDO deadline (100 ms): it computes the module's output from the EMCY's time and the configured
fallback rate, :math:`P_i(t) = P_i + (P_s - P_i)\min(1, R\,(t - t_f)/\max_j|P_s - P_j|)`, as a
real module's ramp runs on its own clock (``ValveGuard.module_fell_back``). The in-process
emulator advances its fallback ramp by ``PressureRamp.step(now, MAX_STEP_S)``: starved itself,
it lags that clock, and the driver's next write lands past the emulated output — a step of the
applied ΔP, which this joint (ζ ≈ 0.06, ω_n ≈ 41 rad/s) answers with about
:math:`K\,\Delta P\,\omega_n` (0.595 °/kPa · 5 kPa · 41 rad/s ≈ 120 °/s). A real module is not
starved; the node tests' stop-speed checks run such a starved attempt again.

What runs, per case and repetition: the package's ``ValveDriverCore`` (default parameters)
against the ``ValveModuleEmulator`` on the inproc bus with ``RealtimeRig`` physics behind it,
in real time, no rclpy: tracking ΔP = 50 kPa for 0.5 s from rest, a non-finite command (a
latched controlled stop), the stop ramp ticked every 5 ms, and at ΔP ≈ ``--at`` kPa one stall
of ``--stall`` seconds:

* ``none``: no stall;
* ``driver``: only the driver stalls (the module's thread runs: its fallback is on time);
* ``module whole gap``: the module's thread is blocked for the whole stall too (its fallback
  starts when it runs again, and so does its EMCY's time);
* ``module after its deadline``: the module runs until its deadline has passed (EMCY sent, ramp
  started), then is blocked for the rest of the stall — the case that steps.

Printed per case: the peak joint speed after the stall (median and max over the repetitions)
and the largest step between the emulated module's output just before the driver's first write
after the stall and that write. Nothing is asserted.

Usage: ``./run.sh bench starved_module [--reps 3] [--stall 0.307] [--at 6.7]
[--json out/bench_starved_module.json]``
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import sys
import threading
import time
import uuid
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from pam_control.canbus.bus import open_bus  # noqa: E402
from pam_control.canbus.codec import CanConfig  # noqa: E402
from pam_control.canbus.devices import ValveModuleEmulator  # noqa: E402
from pam_control.canbus.valve_driver_core import ValveDriverCore  # noqa: E402
from pam_control.canbus.valve_guard import GuardConfig, OwnerLock, ValveGuard  # noqa: E402
from pam_control.canbus.valve_params import VALVE_DRIVER_PARAMS, guard_config  # noqa: E402
from pam_control.core.joint import AMBIENT_PA  # noqa: E402
from pam_control.nodes.can_params import can_param_specs  # noqa: E402
from pam_control.rig.cosim import RealtimeRig  # noqa: E402
from pam_control.rig.physics import RigModel, RigParams, linearise  # noqa: E402

PERIOD = 0.005
POLL = 0.01
DP0 = 50e3
CASES = ("none", "driver", "module whole gap", "module after its deadline")


class _IO:
    """The driver's I/O without ROS: records the writes (monotonic t, P1, P2)."""

    def __init__(self) -> None:
        self.timer = False
        self.written: list[tuple[float, float, float]] = []

    def publish_written(self, p1: float, p2: float, stamp: Any) -> None:
        self.written.append((time.monotonic(), p1, p2))

    def publish_pressures(self, stamp_ns: int, p1: float, p2: float) -> None:
        pass

    def publish_state(self) -> None:
        pass

    def report(self, key: str, message: str, level: str) -> None:
        pass

    def fault(self, key: str, message: str, level: str, fresh: bool = False) -> None:
        pass

    def set_stop_timer(self, running: bool) -> None:
        self.timer = running

    def log(self, message: str) -> None:
        pass


def _dp(pair: tuple[float, float]) -> float:
    return 0.5 * (pair[0] - pair[1])


def stop_with_stall(case: str, stall: float, at_pa: float) -> dict[str, float]:
    """Run one stop; return the peak |ω| [deg/s] after the stall and the write's step [Pa]."""
    cfg = CanConfig()
    defaults = {s.name: s.default for s in (*VALVE_DRIVER_PARAMS, *can_param_specs())}
    params = RigParams()
    model = RigModel(params)
    model.reset(math.radians(linearise(params).dc_gain * DP0 * 1e-3))
    p0 = defaults["joint.p0"]
    model.set_valve_setpoints(p0 + DP0, p0 - DP0)
    plant = RealtimeRig(model)
    channel = f"starved-{uuid.uuid4().hex[:8]}"
    module_bus, driver_bus = open_bus("inproc", channel), open_bus("inproc", channel)
    emulator = ValveModuleEmulator(module_bus, plant, cfg)
    emulator.start()
    io = _IO()
    core = ValveDriverCore(ValveGuard(GuardConfig()), io, 16)
    speeds: list[tuple[float, float]] = []
    done = threading.Event()

    def probe() -> None:
        while not done.is_set():
            speeds.append((time.monotonic(), math.degrees(plant.true_state()["omega"])))
            time.sleep(0.002)

    prober = threading.Thread(target=probe, daemon=True)
    try:
        core.attach(driver_bus, cfg, ValveGuard(guard_config(defaults)), OwnerLock(), 0.35, 0)
        ok, why = core.activate("valve", 2.0)
        if not ok:
            raise RuntimeError(f"the emulated module did not start: {why}")
        prober.start()
        p1_abs = AMBIENT_PA + p0 + DP0
        t, t_next = time.monotonic(), time.monotonic()
        while time.monotonic() < t + 0.5:
            core.command(p1_abs, time.monotonic_ns(), time.monotonic_ns())
            t_next += PERIOD
            time.sleep(max(0.0, t_next - time.monotonic()))
        core.command(math.nan, time.monotonic_ns(), time.monotonic_ns())
        lock = module_bus.dispatch_lock  # the emulator's thread runs under it
        t0, t_poll, t_stall, before = time.monotonic(), time.monotonic(), math.inf, math.nan
        while time.monotonic() < t0 + 3.0:
            if time.monotonic() - t_poll >= POLL:
                core.poll(time.monotonic_ns())
                t_poll = time.monotonic()
            if t_stall == math.inf and case != "none" and core.guard.applied_dp < at_pa:
                t_stall = time.monotonic()
                if case == "module after its deadline":
                    time.sleep(cfg.valve_rpdo_timeout_s + PERIOD)
                with lock if case.startswith("module") else contextlib.nullcontext():
                    time.sleep(t_stall + stall - time.monotonic())
                before = _dp(emulator.setpoints)
            if io.timer:
                core.stop_tick()
            t_next = max(t_next + PERIOD, time.monotonic())
            time.sleep(max(0.0, t_next - time.monotonic()))
    finally:
        done.set()
        if prober.is_alive():
            prober.join(1.0)
        emulator.stop()
        core.shutdown()
        module_bus.shutdown()
    since = t_stall if t_stall < math.inf else t0
    peak = max((abs(w) for tt, w in speeds if tt > since), default=math.nan)
    after = next((_dp((p1, p2)) for tt, p1, p2 in io.written if tt > since + stall), math.nan)
    return {"peak_deg_s": peak, "write_step_pa": abs(after - before)}


def main(argv: list[str] | None = None) -> int:
    """Console entry: run every case, print the table, write the JSON."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--reps", type=int, default=3)
    parser.add_argument("--stall", type=float, default=0.307, help="stall [s]")
    parser.add_argument("--at", type=float, default=6.7, help="stall at this dP [kPa]")
    parser.add_argument("--json", default="out/bench_starved_module.json")
    args = parser.parse_args(argv)
    print(f"stop ramp from dP = {DP0 * 1e-3:.0f} kPa, a {args.stall * 1e3:.0f} ms stall at "
          f"dP < {args.at:g} kPa, {args.reps} repetitions (real time)")
    print(f"{'stalled':>28}  {'peak median':>11}  {'peak max':>8}  {'write step max':>14}")
    results = {}
    for case in CASES:
        runs = [stop_with_stall(case, args.stall, args.at * 1e3) for _ in range(args.reps)]
        peaks = sorted(r["peak_deg_s"] for r in runs)
        step = max((r["write_step_pa"] for r in runs if math.isfinite(r["write_step_pa"])),
                   default=math.nan)
        results[case] = {"peaks_deg_s": peaks, "write_step_max_pa": step}
        shown = f"{step * 1e-3:10.2f} kPa" if math.isfinite(step) else f"{'-':>14}"
        print(f"{case:>28}  {peaks[len(peaks) // 2]:8.1f} °/s  {peaks[-1]:6.1f}  {shown}")
    out = Path(args.json)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps({"stall_s": args.stall, "at_kpa": args.at, "cases": results},
                              indent=2))
    print(f"written: {out}")
    return 0


if __name__ == "__main__":
    import stop_cleanly

    sys.exit(stop_cleanly.run("bench_starved_module", main))
