"""Chained re-entries of a starved loop, offline: the reference runs away or stays put.

The Table 1 ARX plant (Eq. 9, no regulator lag) under :class:`ControlLoop`, a 10 deg, 0.5 Hz
sine; after 2 s of tracking the loop gets ``ok`` samples, then a gap of ``gap`` periods (beyond
the 20 ms ``restart_gap``: a re-entry each time) during which the plant runs on the held command,
for 5 s. Printed per law and pattern: the largest |y*| the loop tracked (the sine's is 10 deg),
the largest |y| and the stop, if any. Nothing is asserted: this is the reproduction of the soak's
joint-limit stop (README, *Soak*) for the fix still to come.

Usage: ``./run.sh bench reentry_chain``
"""

from __future__ import annotations

import math
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from pam_control.core.registry import build_joint_controller  # noqa: E402
from pam_control.core.supervisor import HOLD, SKIP, ControlLoop, SupervisorConfig  # noqa: E402

T_NS = 5_000_000


class SineRef:
    """y*(t) = 10 sin(pi t) [deg]."""

    def lookup(self, t_now: int, t_next: int) -> tuple[float, float, int]:
        """y* at both stamps [deg], always covered."""
        return (10.0 * math.sin(math.pi * t_now * 1e-9),
                10.0 * math.sin(math.pi * t_next * 1e-9), 0)


def run(mode: str, ok: int, gap: int) -> tuple[float, float, str]:
    """Largest |y*| tracked, largest |y| [deg] and the stop reason ('' if none)."""
    loop = ControlLoop(build_joint_controller(mode), SupervisorConfig(), SineRef())
    y, u_prev, u = [0.0, 0.0], 0.0, 0.0

    def apply(cmd: float) -> None:
        nonlocal u_prev
        y_new = 1.9345 * y[0] - 0.9765 * y[1] + 0.0126 * cmd + 0.0124 * u_prev
        y[1], y[0], u_prev = y[0], y_new, cmd

    k = 0
    for k in range(400):
        tick = loop.step(k * T_NS, y[0])
        u = tick.u if tick.kind != SKIP else 0.0
        apply(u)
    k, max_ref, max_y = 400, 0.0, 0.0
    while k < 1400 and not loop.stopped:
        for _ in range(ok):
            tick = loop.step(k * T_NS, y[0])
            u = tick.u
            apply(u)
            k += 1
            if tick.kind != HOLD and math.isfinite(tick.y_ref):
                max_ref = max(max_ref, abs(tick.y_ref))
            max_y = max(max_y, abs(y[0]))
        for _ in range(gap - 1):
            apply(u)
            k += 1
            max_y = max(max_y, abs(y[0]))
    return max_ref, max_y, loop.stop_reason


def main() -> int:
    """Print the table."""
    print("| law | samples, gap [periods] | max abs y* [deg] | max abs y [deg] | stop |")
    print("|---|---|---|---|---|")
    for mode in ("smc", "afsmc", "rh_afsmc"):
        for ok in (3, 4, 6):
            for gap in (5, 6, 8):
                ref, y, stop = run(mode, ok, gap)
                print(f"| {mode} | {ok}, {gap} | {ref:.1f} | {y:.1f} | {stop[:60]} |")
    return 0


if __name__ == "__main__":
    import stop_cleanly

    sys.exit(stop_cleanly.run("bench_reentry_chain", main))
