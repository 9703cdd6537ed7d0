"""Ctrl-C and SIGTERM end a benchmark with one line and exit code 128 + N, never a traceback.

A benchmark's ``__main__`` calls ``sys.exit(stop_cleanly.run("bench_x", main))``. What a
benchmark had measured when it was stopped is not reported (``bench_latency``, ``bench_scale``
and ``bench_soak`` report their finished runs themselves). rclpy's own SIGINT handler, where a
benchmark keeps it, shuts its contexts down and then raises ``KeyboardInterrupt`` here.
"""

from __future__ import annotations

import signal
import sys
from collections.abc import Callable
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from pam_control.stopping import stop_raises, stop_signal_of  # noqa: E402


def run(name: str, main: Callable[[], int | None]) -> int:
    """Run ``main``; return its exit code, or 128 + N after a stop by signal N."""
    try:
        with stop_raises():
            return main() or 0
    except KeyboardInterrupt as exc:
        signum = stop_signal_of(exc)
        print(f"{name}: stopped by {signal.Signals(signum).name}; nothing reported",
              file=sys.stderr, flush=True)
        return 128 + signum
