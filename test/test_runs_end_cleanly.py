"""Issue 13, runs end cleanly: a stopped benchmark or offline identification ends at once.

One line, exit code 128 + N, no traceback, no worker left, nothing half written. Before,
Ctrl-C printed a ``KeyboardInterrupt`` traceback (``bench_controller_step``, ``bench_law_grid``,
``identify --offline``), an opaque pybind11 ``RuntimeError`` raised inside an rclpy callback
(``bench_latency``), and ``bench_law_grid --jobs 2`` ran its queued work for seconds first.
(``experiments``: ``test_experiments.py``; bringup and the nodes: ``test_graph.py``.)
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import pytest
from pam_test_utils import REPO, wait_until


def _start(script: str, *args: str, log) -> subprocess.Popen:
    env = {**os.environ, "PYTHONUNBUFFERED": "1",
           "PYTHONPATH": str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", "")}
    cmd = ["-m", script] if script.startswith("pam_control.") else [f"benchmarks/{script}"]
    return subprocess.Popen([sys.executable, *cmd, *args], cwd=REPO, env=env,
                            stdout=log, stderr=subprocess.STDOUT, start_new_session=True)


@pytest.mark.parametrize(("script", "args", "started", "sig", "code", "line"), [
    ("bench_controller_step.py", (), "timer+call overhead", signal.SIGINT, 130,
     "bench_controller_step: stopped by SIGINT; nothing reported"),
    ("bench_law_grid.py", ("--quick", "--jobs", "2", "--out", "{tmp}/grid"), "runs of 20 s",
     signal.SIGINT, 130, "bench_law_grid: stopped by SIGINT; nothing reported"),
    ("bench_law_grid.py", ("--quick", "--jobs", "2", "--out", "{tmp}/grid"), "runs of 20 s",
     signal.SIGTERM, 143, "bench_law_grid: stopped by SIGTERM; nothing reported"),
    ("bench_latency.py", ("--only", "bare", "--layouts", "composed", "--duration", "60"),
     "bench_latency: 60 s per run", signal.SIGINT, 130,
     "bench_latency: stopped by SIGINT after 0 of 1 runs"),
    ("bench_late_start.py", ("--runs", "5"), "|---|", signal.SIGINT, 130,
     "bench_late_start: stopped by SIGINT after"),
    ("pam_control.launcher.identify", ("--offline", "--ros-args", "-p",
                                       "output.dir:={tmp}/grid"),
     "", signal.SIGTERM, 143, "identify: stopped by SIGTERM during the experiment"),
])
def test_a_stopped_run_ends_with_a_line_and_no_traceback(
        tmp_path, script: str, args: tuple[str, ...], started: str, sig: int, code: int,
        line: str) -> None:
    log_path = tmp_path / "out.txt"
    with open(log_path, "w+b") as log:
        proc = _start(script, *(a.format(tmp=tmp_path) for a in args), log=log)
        try:
            assert wait_until(lambda: started in log_path.read_text(), timeout=60.0), \
                log_path.read_text()
            time.sleep(2.0)  # into the measurement (rclpy spinning, workers busy; identify
            # prints nothing before it ends: 2 s is inside its ~10 s experiment and analysis)
            os.killpg(proc.pid, sig)  # what a terminal's Ctrl-C or a process manager does
            rc = proc.wait(timeout=15.0)
            with pytest.raises(ProcessLookupError):  # no worker outlives the benchmark
                os.killpg(proc.pid, 0)
        finally:
            try:
                os.killpg(proc.pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
            proc.wait(timeout=10.0)
    text = log_path.read_text()
    assert rc == code, text
    assert line in text, text
    assert "Traceback" not in text, text
    assert not list(tmp_path.glob("grid*")), "a stopped grid wrote its results"


def test_stop_signals_raise_or_wait_and_the_handlers_come_back() -> None:
    from pam_control.stopping import deferred_stops, stop_raises, stop_signal_of

    before = signal.getsignal(signal.SIGTERM)
    with pytest.raises(KeyboardInterrupt) as exc, stop_raises():
        os.kill(os.getpid(), signal.SIGTERM)
        time.sleep(1.0)  # the handler runs before this returns
    assert stop_signal_of(exc.value) == signal.SIGTERM
    assert stop_signal_of(KeyboardInterrupt()) == signal.SIGINT  # Python's own Ctrl-C
    with stop_raises(), deferred_stops() as late:
        os.kill(os.getpid(), signal.SIGTERM)
        time.sleep(0.05)
    assert late == [signal.SIGTERM]
    assert signal.getsignal(signal.SIGTERM) is before
