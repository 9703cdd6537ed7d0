r"""Peak joint speed of a watchdog stop when the valve driver's writes come late (offline).

The valve driver writes its stop ramp from a 5 ms timer. A starved process (a busy executor, a
loaded machine) writes it with gaps instead: each write advances the ramp by at most
``MAX_STEP_S`` (``PressureRamp.step``: no step of ΔP), so a gap of length g is a pause of the
ramp's rate R for g, and this lightly damped joint (ζ ≈ 0.06, ω_n ≈ 41 rad/s) rings after it
with about :math:`K R \cdot 2|\sin(\omega_n g / 2)|` (K R ≈ 24 °/s at the default 40 kPa/s).
A gap beyond the module's RPDO deadline (100 ms) adds the module's own fallback (a linear ramp
at 25 kPa/s) and the driver's continuation from its output.

What runs: the package's :class:`~pam_control.canbus.valve_guard.ValveGuard` with the driver's
default stop settings (tracking ΔP = 50 kPa, the rig at rest at θ ≈ 29.8°, then the watchdog:
100 ms hold, S-curve ramp at ``stop_rate(30 °/s)``), written at times drawn from a gap pattern;
the valve module as the emulator runs it (holds each write, falls back after its deadline by
``PressureRamp`` at ``FALLBACK_RAMP_PA_S``; the driver re-bases on that output with
``ValveGuard.module_fell_back`` before its next write, as ``ValveDriverCore`` does on the EMCY);
the rig physics :class:`~pam_control.rig.physics.RigModel` in 1 ms steps. No rclpy, no
wall-clock timing: the result depends on the seed only. Nothing is asserted: it prints the peak
|ω| per pattern (median, 90th percentile, max over the seeds) and how many runs exceed the
node tests' real-time bound (2 × ``stop_max_speed`` = 60 °/s).

Usage: ``./run.sh bench stop_gaps [--seeds 20] [--json out/bench_stop_gaps.json]``
"""

from __future__ import annotations

import argparse
import json
import math
import random
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from pam_control.canbus.codec import FALLBACK_RAMP_PA_S, CanConfig  # noqa: E402
from pam_control.canbus.ramp import PressureRamp, stop_rate  # noqa: E402
from pam_control.canbus.valve_guard import SAFE, GuardConfig, ValveGuard  # noqa: E402
from pam_control.rig.physics import RigModel, RigParams, linearise  # noqa: E402

PERIOD = 0.005
DP0 = 50e3
BOUND = 60.0
PATTERNS: dict[str, tuple[float, float, float]] = {
    # name: (share of late writes, longest gap [s], one stall [s] in the ramp or 0)
    "every 5 ms": (0.0, PERIOD, 0.0),
    "10 % late, gaps <= 30 ms": (0.1, 0.030, 0.0),
    "30 % late, gaps <= 30 ms": (0.3, 0.030, 0.0),
    "30 % late, gaps <= 60 ms": (0.3, 0.060, 0.0),
    "one stall of 150 ms": (0.0, PERIOD, 0.150),
    "30 % late <= 30 ms + a 150 ms stall": (0.3, 0.030, 0.150),
}


def watchdog_stop(seed: int, late: float, gap_max: float, stall: float) -> float:
    """Return the peak |ω| [deg/s] of one watchdog stop written with the given gap pattern."""
    rnd = random.Random(seed)
    cfg = GuardConfig(stop_rate=stop_rate(30.0))
    deadline = CanConfig().valve_rpdo_timeout_s
    params = RigParams()
    model = RigModel(params)
    model.reset(math.radians(linearise(params).dc_gain * DP0 * 1e-3))
    p0 = cfg.p0
    held = (p0 + DP0, p0 - DP0)
    model.set_valve_setpoints(*held)
    model.advance_to(6.0)
    t = model.t
    guard = ValveGuard(cfg)
    guard.written(guard.activate(), t)
    verdict = guard.command(DP0, round(t * 1e9), round(t * 1e9), t)
    guard.written(verdict.write, t)
    guard.watchdog(t, "watchdog")
    stall_at = t + cfg.hold_s + rnd.uniform(0.0, 1.2) if stall > 0.0 else math.inf
    last_write, module_out, fallback = t, held, None
    peak, t_end = 0.0, math.inf
    while t < t_end:
        if stall_at <= t:
            gap, stall_at = stall, math.inf
        elif rnd.random() < late:
            gap = rnd.uniform(2.0 * PERIOD, gap_max)
        else:
            gap = PERIOD
        t_next = t + gap
        if fallback is not None:  # the driver learns of the module's fallback before writing
            guard.module_fell_back(last_write + deadline, t, FALLBACK_RAMP_PA_S)
            fallback = None
        pair = guard.tick(t)
        if pair is not None:
            guard.written(pair, t)
            module_out, last_write = pair, t
            model.set_valve_setpoints(*pair)
        if guard.state == SAFE and t_end == math.inf:
            t_end = t + 0.5
        steps = max(1, round(gap / 0.001))
        for j in range(1, steps + 1):
            tj = t + j * gap / steps
            if tj > last_write + deadline:
                if fallback is None:
                    fallback = PressureRamp(module_out, guard.safe_pair, last_write + deadline,
                                            FALLBACK_RAMP_PA_S)
                model.set_valve_setpoints(*fallback.at(tj))
            model.advance_to(tj)
            peak = max(peak, abs(math.degrees(model.omega)))
        t = t_next
    return peak


def main(argv: list[str] | None = None) -> int:
    """Console entry: run every pattern over the seeds, print the table, write the JSON."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seeds", type=int, default=20)
    parser.add_argument("--json", default="out/bench_stop_gaps.json")
    args = parser.parse_args(argv)
    results = {}
    print(f"watchdog stop from dP = {DP0 * 1e-3:.0f} kPa, {args.seeds} seeds; peak |omega| "
          f"[deg/s] (bound of the node tests {BOUND:.0f})")
    print(f"{'write pattern':>38}  {'median':>7}  {'p90':>7}  {'max':>7}  {'> bound':>8}")
    for name, (late, gap_max, stall) in PATTERNS.items():
        peaks = sorted(watchdog_stop(seed, late, gap_max, stall) for seed in range(args.seeds))
        n = len(peaks)
        row = {"median": peaks[n // 2], "p90": peaks[min(n - 1, int(0.9 * n))],
               "max": peaks[-1], "above_bound": sum(p > BOUND for p in peaks), "runs": n}
        results[name] = row
        print(f"{name:>38}  {row['median']:7.1f}  {row['p90']:7.1f}  {row['max']:7.1f}  "
              f"{row['above_bound']:>4} / {n}")
    out = Path(args.json)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps({"dp0_pa": DP0, "bound_deg_s": BOUND, "patterns": results},
                              indent=2))
    print(f"written: {out}")
    return 0


if __name__ == "__main__":
    import stop_cleanly

    sys.exit(stop_cleanly.run("bench_stop_gaps", main))
