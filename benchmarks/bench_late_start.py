"""Start-ups of the processes layout whose controller is frozen as the reference starts.

Each start-up brings the processes layout up on the fake rig (``rh_afsmc``, the 20°, 0.5 Hz
sine of the stall tests), starts the reference and, at the moment the start trigger returns,
SIGSTOPs the controller process for a random 0.2–1.0 s (seeded): its first command then comes
when the reference has moved away from the joint at rest, as on a loaded machine (seen under a
CPU hog: the first command 0.46–1.37 s after the start). Printed per start-up and in total:
the stall, whether a protective stop latched, the peak *true* joint speed of the fake rig over
the 2 s after the start. Nothing is asserted.

Measured on 2026-12-24 beside a pinned CPU hog (``taskset -c 1 python3 -c 'while True:
pass'``), seed 11: before the first entry blended (a3577e9) 11 protective stops in 27
start-ups and 15 peaks above 150 °/s (up to 2,892 °/s); with it (8563327) 0 stops in 30 and 3
peaks above 150 °/s, all after freezes of 0.85 s and longer (304–583 °/s), which a moved held
point of the stale reference caused; with that blended into as well, 0 stops and 0 peaks
above 150 °/s in 30 (up to 92 °/s).

Usage: ``./run.sh bench late_start [--runs 20] [--seed 11] [--min 0.2] [--max 1.0]``
"""

from __future__ import annotations

import argparse
import os
import signal
import sys
import threading
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "test"))

from pam_control.core.units import DEG_PER_RAD  # noqa: E402


def _freeze(child, seconds: float) -> None:
    child.send_signal(signal.SIGSTOP)
    try:
        time.sleep(seconds)
    finally:
        child.send_signal(signal.SIGCONT)


def main() -> int:
    """Console entry: ``./run.sh bench late_start``."""
    p = argparse.ArgumentParser(prog="bench late_start", description=__doc__.split("\n\n")[0])
    p.add_argument("--runs", type=int, default=20)
    p.add_argument("--seed", type=int, default=11)
    p.add_argument("--min", type=float, default=0.2, help="shortest freeze [s]")
    p.add_argument("--max", type=float, default=1.0, help="longest freeze [s]")
    args = p.parse_args()
    import rclpy
    from pam_test_utils import udp_ingress_env
    from rclpy.context import Context
    from rclpy.signals import SignalHandlerOptions

    import pam_control.launcher.graph as launcher
    from pam_control.core.state_layout import COL
    from pam_control.launcher.config import RunConfig
    from pam_control.nodes.runtime import make_executor
    from pam_control.stopping import stop_signal_of

    os.environ.update(udp_ingress_env())  # the stall tests' profile: no SHM port to block on
    rng = np.random.default_rng(args.seed)
    context = Context()
    # the launcher's handlers, not rclpy's: a stop ends the spin, then the graph is closed
    rclpy.init(context=context, signal_handler_options=SignalHandlerOptions.NO)
    launcher.install_stop_handlers()
    trigger = launcher.call_trigger
    results: list[tuple[float, bool, float]] = []
    print("| start-up | freeze | protective stop | peak joint speed |")
    print("|---|---|---|---|")
    stopped_by = 0
    try:
        for k in range(args.runs):
            cfg = RunConfig(out="", plot=False, quiet=True, layout="processes", mode="rh_afsmc",
                            trajectory="sine", frequency=0.5, amplitude_deg=20.0,
                            namespace=f"/late_{k}")
            # one executor per graph: on a shared one rclpy's EventsExecutor ran a timer of
            # the last start-up's (removed, destroyed) fake rig: InvalidHandle out of spin_once
            executor = make_executor("events", context)
            graph = launcher.Graph(cfg, context, executor)
            freeze = float(rng.uniform(args.min, args.max))
            child = graph.children["afsmc_controller"]

            def frozen_start(*a, _child=child, _s=freeze, **kw):
                ok = trigger(*a, **kw)
                threading.Thread(target=_freeze, args=(_child, _s)).start()
                return ok

            try:
                launcher.call_trigger = frozen_start
                graph.start()
                t0 = time.time()
                graph.spin_for(2.0)
                rows = np.asarray(graph.recorder.rows, dtype=float)
                truth = np.asarray(graph.recorder.true_omega, dtype=float)
            finally:
                launcher.call_trigger = trigger
                graph.close()
                executor.shutdown()
            stopped = bool(rows.size and np.any(rows[:, COL.mode] < 0))
            after = truth[truth[:, 0] > t0, 1] if truth.size else np.array([np.nan])
            peak = float(np.max(np.abs(after))) * DEG_PER_RAD
            results.append((freeze, stopped, peak))
            print(f"| {k + 1} | {freeze:.3f} s | {'**yes**' if stopped else 'no'} | "
                  f"{peak:.0f} °/s |", flush=True)
    except KeyboardInterrupt as exc:
        stopped_by = stop_signal_of(exc)
        print(f"bench_late_start: stopped by {signal.Signals(stopped_by).name} after "
              f"{len(results)} of {args.runs} start-ups", flush=True)
    finally:
        rclpy.try_shutdown(context=context)
    if results:
        peaks = np.array([r[2] for r in results])
        print(f"{len(results)} start-ups: {sum(r[1] for r in results)} protective stops, "
              f"{int((peaks > 150).sum())} peaks above 150 °/s (max {peaks.max():.0f} °/s)")
    return 128 + stopped_by if stopped_by else 0


if __name__ == "__main__":
    import stop_cleanly

    sys.exit(stop_cleanly.run("bench_late_start", main))
