"""Cost of one ``step`` of AFSMC, SMC and PID (and the JointController wrapper), in µs.

Prints median and p99 of single-call times measured with ``time.perf_counter_ns`` on a
closed loop around the exact Table 1 plant (mixed-sine reference, so every branch is live).
It asserts nothing about speed. Run: ``python benchmarks/bench_controller_step.py [n]``.
"""

from __future__ import annotations

import math
import statistics
import sys
import time
from collections.abc import Callable

import numpy as np

from pam_control.core.arx import ArxPlant
from pam_control.core.controllers import PidController, make_afsmc, make_smc
from pam_control.core.fuzzy import FuzzySystem, paper_weights
from pam_control.core.registry import build_joint_controller
from pam_control.core.rh_smc import make_rh_afsmc, make_rh_smc
from pam_control.core.supervisor import ArrayReference, ControlLoop, SupervisorConfig

TARGET_US = 20.0
TARGET_RH_US = 250.0
"""Receding-horizon law: ~d + H model steps per tick; 250 µs is 5 % of the 5 ms period."""


def reference(n: int) -> list[float]:
    t = np.arange(n + 1) * 0.005
    return list(20.0 * np.sin(2 * math.pi * 0.5 * t) + 12.8 * np.sin(math.pi * 0.5 * t))


def time_loop(mode: str, n: int, warmup: int = 2000) -> list[int]:
    """Cost of one supervised sample: ControlLoop.step (bookkeeping, checks, the law)."""
    ref = reference(n + warmup)
    loop = ControlLoop(build_joint_controller(mode), SupervisorConfig(), ArrayReference(
        ref, 0, 5_000_000))
    plant = ArxPlant()
    clock = time.perf_counter_ns
    samples: list[int] = []
    for k in range(n + warmup):
        t0 = clock()
        u = loop.step(k * 5_000_000, plant.y).u
        t1 = clock()
        if k >= warmup:
            samples.append(t1 - t0)
        plant.step(u, 0.2)
    return samples


def time_controller(ctrl, n: int, warmup: int = 2000) -> list[int]:
    ref = reference(n + warmup)
    plant = ArxPlant()
    clock = time.perf_counter_ns
    samples: list[int] = []
    for k in range(n + warmup):
        y = plant.y
        r0, r1 = ref[k], ref[k + 1]
        t0 = clock()
        u = ctrl.step(y, r0, r1)
        t1 = clock()
        if k >= warmup:
            samples.append(t1 - t0)
        plant.step(u, 0.2)
    return samples


def time_function(fn: Callable[[float], object], n: int) -> list[int]:
    clock = time.perf_counter_ns
    xs = [3.0 * math.sin(0.01 * k) for k in range(n)]
    samples = []
    for x in xs:
        t0 = clock()
        fn(x)
        samples.append(clock() - t0)
    return samples


def stats_us(samples: list[int]) -> tuple[float, float]:
    q = statistics.quantiles(samples, n=100, method="inclusive")
    return statistics.median(samples) / 1e3, q[98] / 1e3


def main(n: int = 200_000) -> None:
    clock_res = time.get_clock_info("perf_counter").resolution
    print(f"python {sys.version.split()[0]}, {n} timed steps each, perf_counter res {clock_res}")
    # overhead of the timing itself
    empty = time_function(lambda x: None, n)
    print(f"{'timer+call overhead':>26}: median {stats_us(empty)[0]:6.2f} µs")
    rows = [
        ("AFSMC", make_afsmc()),
        ("AFSMC (lagged W)", make_afsmc(update_weights="previous")),
        ("SMC", make_smc()),
        ("PID", PidController(kp=2.0, ki=20.0, kd=0.06, derivative_tau=0.01)),
        ("JointController(afsmc)", build_joint_controller("afsmc")),
        ("JointController(rh_afsmc)", build_joint_controller("rh_afsmc")),
        ("RH-AFSMC (paper timing)", make_rh_afsmc()),
        ("RH-SMC (paper timing)", make_rh_smc()),
        ("RH-AFSMC (40 ms + 80 ms)", make_rh_afsmc(dead_time=0.040, lag_tau=0.080)),
        ("RH-AFSMC (no filter)", make_rh_afsmc(meas_noise=0.0)),
    ]
    timings = [(name, time_controller(ctrl, n)) for name, ctrl in rows]
    timings += [(f"ControlLoop({m})" if m != "rh_afsmc" else "RH ControlLoop(rh_afsmc)",
                 time_loop(m, n)) for m in ("afsmc", "rh_afsmc")]
    for name, samples in timings:
        med, p99 = stats_us(samples)
        target = TARGET_RH_US if name.startswith("RH") else TARGET_US
        flag = "ok" if med <= target else "ABOVE TARGET"
        print(
            f"{name:>26}: median {med:6.2f} µs   p99 {p99:6.2f} µs   ({flag}, target "
            f"<= {target:.0f} µs median)"
        )
    # weights: plain floats/math vs numpy for N = 5 (why the hot path uses floats)
    centres = np.array([-1.5, 0.0, 1.5])

    def numpy_weights(s: float) -> np.ndarray:
        mu = np.empty(5)
        mu[0] = 1.0 / (1.0 + np.exp(min(5.0 * (s + 3.0), 700.0)))
        mu[1:4] = np.exp(-0.25 * (s - centres) ** 2)
        mu[4] = 1.0 / (1.0 + np.exp(min(-5.0 * (s - 3.0), 700.0)))
        return mu / mu.sum()

    fs = FuzzySystem()
    for name, fn in (
        ("weights: floats (hot path)", paper_weights),
        ("weights: numpy", numpy_weights),
        ("FuzzySystem.weights (array)", fs.weights),
    ):
        med, p99 = stats_us(time_function(fn, n // 2))
        print(f"{name:>26}: median {med:6.2f} µs   p99 {p99:6.2f} µs")


if __name__ == "__main__":
    import stop_cleanly

    sys.exit(stop_cleanly.run(
        "bench_controller_step", lambda: main(int(sys.argv[1]) if len(sys.argv) > 1 else 200_000)))
