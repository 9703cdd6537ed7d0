"""Cost per joint: N namespaced joints on the fake rig, with the bare rclpy relay as the floor.

For every N (``--joints 1,2,4,8``, or 1, 2, 4, … up to ``--max-joints`` until a case fails)
and every layout, the bare relay and pam_control's joint graph run one after the other (so
that they share the machine's state):

``one_proc``
    all N joints in one process on one executor: joint i is the composed graph of
    :class:`pam_control.launcher.graph.Graph` in namespace ``/joint_i`` with its own fake rig
    on its own in-process CAN channel ``pam-joint_i``; the floor is N bare relays
    (sensor -> controller -> valve, as in ``bench_latency``) in namespaces ``/bare_i``;
``per_joint``
    one process per joint, each running one composed joint graph (or one bare relay).

Every process is a worker of this script (``--worker``). It builds its joints, starts them,
lets them settle (the reference's settling time), prints ``READY`` and keeps spinning; when
every worker is ready the parent sends ``SIGUSR1`` to all of them at once, and each measures
over the next ``--duration`` seconds:

* sample->valve latency: the valve drivers' latency rings (stamp -> CAN write), reset at
  the start of the window; for the bare relay stamp -> arrival at the "valve" node;
* missed samples: the controller's ``missed_samples`` counter (delta over the window); the
  bare relay's from its sample stamps;
* CPU: ``getrusage(RUSAGE_SELF)`` of the worker over the window (all its threads: executor,
  DDS, CAN device host), cross-checked by the parent from ``/proc/<pid>/stat``;
* protective stops: the controller's ``protective_stops`` counter and state rows with
  ``mode_index == -1``;
* RMSE [deg] of the recorded state stream's error over the window (it starts after settling).

The workers' stderr is scanned for warnings, errors and tracebacks (notably while stopping,
after the window): they are printed under the table and kept in the JSON. Nothing is
asserted; the issue's targets are printed next to the measurements.

Usage: ``./run.sh bench scale [--duration 60] [--joints 1,2,4,8] [--layouts one_proc,per_joint]
[--json out/bench_scale.json]``. Ctrl-C or SIGTERM stops the case in progress (its workers
put their valves in the safe state), prints and writes the cases measured so far (JSON
``"interrupted": true``) and exits with 128 + the signal's number, without a traceback.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import re
import resource
import selectors
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))

import scale_stats as ss  # noqa: E402

from pam_control.core import metrics  # noqa: E402

LAYOUTS = ("one_proc", "per_joint")
KINDS = ("bare", "pam")
DEFAULT_JSON = "out/bench_scale.json"
NOTABLE = re.compile(r"Traceback|Exception|Error|ERROR|WARN|safe state|protective|watchdog",
                     re.IGNORECASE)
"""Lines of a worker's stderr that are reported."""
PHASE_MARK = "== bench_scale phase:"
"""A worker writes ``PHASE_MARK <phase>`` to stderr when a phase begins (start is implicit)."""


# ----------------------------------------------------------------------------- worker side
class BareJoint:
    """One bare relay (sensor -> controller -> valve nodes) in namespace ``/bare_<i>``."""

    def __init__(self, index: int, context: Any, executor: Any, duration: float,
                 executor_kind: str) -> None:
        from bench_latency import _relay_nodes

        self.name = f"/bare_{index}"
        self.executor = executor
        self.samples: list[float] = []
        self.stamps: list[float] = []
        self.nodes = _relay_nodes(context, {"sensor", "controller", "valve"}, self.samples,
                                  self.stamps, namespace=self.name)
        for node in self.nodes:
            executor.add_node(node)

    def start(self, spin_once: Any) -> None:
        """Start the joint and return once it runs."""
        deadline = time.monotonic() + 30.0
        while not self.samples:
            if time.monotonic() > deadline:
                raise RuntimeError(f"{self.name}: the relay delivered nothing in 30 s")
            spin_once(self.executor)

    def mark(self) -> None:
        """Begin the measured window."""
        self.samples.clear()
        self.stamps.clear()

    def end(self) -> None:
        """End the measured window."""
        self.n_end = len(self.samples)

    def collect(self) -> dict[str, Any]:
        """Return the joint's measurements over the window."""
        lat = self.samples[: self.n_end]
        return {"name": self.name, "latency_ms": lat, "samples": len(lat),
                "missed": metrics.missed_samples(self.stamps[: self.n_end], ss.PERIOD_S),
                "protective_stops": 0, "rmse_deg": math.nan}

    def stop_reference(self, spin_once: Any) -> None:
        """Stop the reference (hold) before the teardown."""
        pass

    def close(self) -> dict[str, Any]:
        """Tear the joint down; return the safety events counted while stopping."""
        for node in self.nodes:
            self.executor.remove_node(node)
            node.destroy_node()
        return {}


class PamJoint:
    """One composed joint graph (:class:`~pam_control.launcher.graph.Graph`) in ``/joint_<i>``."""

    def __init__(self, index: int, context: Any, executor: Any, duration: float,
                 executor_kind: str) -> None:
        from pam_control.launcher.config import RunConfig
        from pam_control.launcher.graph import Graph

        self.name = f"/joint_{index}"
        self.executor = executor
        # the valve's latency ring must hold the whole window (default 12000 = 60 s)
        window = max(12000, int(1.2 * duration / ss.PERIOD_S) + 1000)
        self.cfg = RunConfig(layout="composed", duration=duration, namespace=self.name,
                             executor=executor_kind, out="",
                             plot=False, quiet=True,
                             set_params={"valve_driver": {"latency_window": window}})
        self.graph = Graph(self.cfg, context, executor)
        self.nodes = dict(self.graph.nodes)
        self.at_end: dict[str, int] | None = None

    @property
    def valve(self) -> Any:
        """The joint's valve driver node."""
        return self.nodes["valve_driver"]

    @property
    def controller(self) -> Any:
        """The joint's controller node."""
        return self.nodes["afsmc_controller"]

    def _stop_count(self) -> dict[str, int]:
        c = self.controller.counters
        return {"protective_stops": c["protective_stops"],
                "watchdog_trips": self.valve.watchdog_trips,
                "rejected_stale": self.valve.rejected_stale}

    def start(self, spin_once: Any) -> None:
        """Start the joint and return once it runs."""
        self.graph.start()

    def mark(self) -> None:
        """Begin the measured window."""
        self.lat0 = self.valve.latency_count()
        self.c0 = dict(self.controller.counters)
        self.t0 = self.graph.node.get_clock().now().nanoseconds * 1e-9

    def end(self) -> None:
        """End the measured window."""
        self.t1 = self.graph.node.get_clock().now().nanoseconds * 1e-9
        self.c1 = dict(self.controller.counters)
        self.lat = self.valve.latency_samples_ns(since=self.lat0)
        self.at_end = self._stop_count()

    def collect(self) -> dict[str, Any]:
        """Return the joint's measurements over the window."""
        from pam_control.core.state_layout import MODE_INDEX_STOPPED, columns
        from pam_control.core.units import DEG_PER_RAD

        rows = self.graph.recorder.array()
        col = columns(rows)
        inside = (col["t_sample"] >= self.t0) & (col["t_sample"] <= self.t1)
        stopped = inside & (col["mode"] == MODE_INDEX_STOPPED)
        ok = inside & ~stopped
        e = col["e"][ok] * DEG_PER_RAD
        delta = {k: self.c1[k] - self.c0[k] for k in self.c1}
        return {
            "name": self.name, "latency_ms": [float(x) * 1e-6 for x in self.lat],
            "samples": int(delta["samples"]), "commands": int(delta["commands"]),
            "missed": int(delta["missed_samples"]),
            "protective_stops": int(delta["protective_stops"]) + (
                1 if stopped.any() and not delta["protective_stops"] else 0),
            "stopped_rows": int(stopped.sum()), "state_rows": int(inside.sum()),
            "stopped_at_start": bool(stopped.any() and stopped[np.flatnonzero(inside)[0]]),
            "rmse_deg": float(np.sqrt(np.mean(e ** 2))) if e.size else math.nan,
            "counters": delta,
        }

    def stop_reference(self, spin_once: Any) -> None:
        """Stop the reference (hold) before the teardown."""
        from pam_control.launcher.graph import call_trigger

        if self.at_end is None:
            self.at_end = self._stop_count()
        call_trigger(self.graph.node, self.executor, "reference_generator/stop", timeout=1.0)

    def close(self) -> dict[str, Any]:
        """Tear the joint down; return the safety events counted while stopping."""
        if self.at_end is None:
            self.at_end = self._stop_count()
        self.graph.close()
        after = self._stop_count()
        return {k: after[k] - self.at_end[k] for k in after if after[k] != self.at_end[k]}


def _thread_groups(before: dict[str, float], after: dict[str, float]) -> dict[str, float]:
    """CPU [s] per thread name (``comm``) between two :func:`ss.thread_cpu_seconds` readings."""
    out: dict[str, float] = {}
    for key, cpu in after.items():
        comm = key.split(":", 1)[1]
        out[comm] = out.get(comm, 0.0) + cpu - before.get(key, 0.0)
    return dict(sorted(out.items(), key=lambda kv: -kv[1]))


def _cpu_rusage() -> float:
    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_utime + r.ru_stime


def worker(kind: str, indices: list[int], duration: float, executor_kind: str,
           result_path: str, settle: float, go_timeout: float) -> int:
    """Run ``indices`` joints of ``kind`` in this process; write the results to ``result_path``."""
    import rclpy
    from rclpy.context import Context

    from pam_control.launcher.graph import install_stop_handlers, spin_once
    from pam_control.nodes.runtime import die_with_parent, make_executor

    die_with_parent(os.environ.get("PAM_PARENT_PID"))
    install_stop_handlers()
    go: list[float] = []
    signal.signal(signal.SIGUSR1, lambda signum, frame: go.append(time.monotonic()))
    context = Context()
    rclpy.init(context=context, args=["bench_scale"])
    executor = make_executor(executor_kind, context)
    cls = PamJoint if kind == "pam" else BareJoint
    joints: list[Any] = []
    result: dict[str, Any] = {"kind": kind, "indices": indices, "pid": os.getpid()}
    stop_events: dict[str, Any] = {}
    try:
        for i in indices:
            joints.append(cls(i, context, executor, duration, executor_kind))
        for j in joints:
            j.start(spin_once)
        print("STARTED", flush=True)
        end = time.monotonic() + settle
        while time.monotonic() < end:
            spin_once(executor)
        print("READY", flush=True)
        deadline = time.monotonic() + go_timeout
        while not go:
            if time.monotonic() > deadline:
                raise RuntimeError(f"no start signal within {go_timeout:.0f} s")
            spin_once(executor)
        print(f"{PHASE_MARK} window", file=sys.stderr, flush=True)
        cpu0, threads0, t0 = _cpu_rusage(), ss.thread_cpu_seconds(), time.monotonic()
        for j in joints:
            j.mark()
        end = t0 + duration
        while time.monotonic() < end:
            spin_once(executor)
        t1, cpu1, threads1 = time.monotonic(), _cpu_rusage(), ss.thread_cpu_seconds()
        for j in joints:
            j.end()
        print("DONE", flush=True)
        # nothing slow between the window and the teardown: the loop is live and a stall of
        # > 20 ms trips the valve watchdog; the results are computed after the teardown
        result.update(wall_s=t1 - t0, cpu_s=cpu1 - cpu0,
                      threads_cpu_s=_thread_groups(threads0, threads1))
    except KeyboardInterrupt:
        result["error"] = "interrupted"
    except Exception as exc:  # noqa: BLE001 - reported to the parent, not a traceback here
        result["error"] = f"{type(exc).__name__}: {exc}"
    finally:
        print(f"{PHASE_MARK} stopping", file=sys.stderr, flush=True)
        for j in joints:
            try:
                j.stop_reference(spin_once)
            except BaseException as exc:  # noqa: BLE001 - stop the others anyway
                print(f"bench_scale: {j.name}: reference stop failed: {exc!r}", file=sys.stderr)
        for j in joints:
            try:
                events = j.close()
            except BaseException as exc:  # noqa: BLE001
                events = {"close_error": repr(exc)}
            if events:
                stop_events[j.name] = events
        executor.shutdown()
        rclpy.try_shutdown(context=context)
    if "wall_s" in result:
        result["joints"] = [j.collect() for j in joints]
    result["stop_events"] = stop_events
    Path(result_path).write_text(json.dumps(result))
    return 0 if "error" not in result else 1


# ----------------------------------------------------------------------------- parent side
def _read_lines(procs: list[subprocess.Popen], want: str, timeout: float,
                on_line: Any = None) -> str | None:
    """Wait until every process printed ``want``; return an error text or None."""
    pending = {p.stdout.fileno(): p for p in procs}  # type: ignore[union-attr]
    sel = selectors.DefaultSelector()
    for fd, p in pending.items():
        sel.register(fd, selectors.EVENT_READ, p)
    deadline = time.monotonic() + timeout
    try:
        while pending:
            left = deadline - time.monotonic()
            if left <= 0:
                return f"no {want} from {len(pending)} worker(s) within {timeout:.0f} s"
            for key, _ in sel.select(timeout=min(left, 1.0)):
                p = key.data
                line = p.stdout.readline()
                if not line:
                    sel.unregister(key.fd)
                    pending.pop(key.fd, None)
                    return f"worker {p.pid} exited (code {p.wait()}) before {want}"
                if line.strip() == want:
                    sel.unregister(key.fd)
                    pending.pop(key.fd, None)
                    if on_line is not None:
                        on_line(p)
    finally:
        sel.close()
    return None


def _stop(procs: list[subprocess.Popen], grace: float) -> None:
    """SIGINT to each worker's process group, then SIGKILL after ``grace`` seconds."""
    for p in procs:
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGINT)
    deadline = time.monotonic() + grace
    for p in procs:
        try:
            p.wait(timeout=max(0.1, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            os.killpg(p.pid, signal.SIGKILL)
            p.wait(timeout=5.0)


def _notable(path: Path, limit: int = 8) -> dict[str, list[str]]:
    """Notable stderr lines of a worker by phase (start, window, stopping)."""
    try:
        text = path.read_text(errors="replace")
    except OSError:
        return {}
    return ss.notable_lines(text, NOTABLE, PHASE_MARK, limit)


def run_case(kind: str, layout: str, n: int, a: argparse.Namespace, tmp: Path) -> dict[str, Any]:
    """Run one (kind, layout, N) case; return its table row (with details)."""
    groups = [list(range(n))] if layout == "one_proc" else [[i] for i in range(n)]
    procs: list[subprocess.Popen] = []
    files: list[tuple[Path, Path]] = []
    row: dict[str, Any] = {"kind": kind, "layout": layout, "joints": n}
    env = {**os.environ, "PYTHONUNBUFFERED": "1", "PAM_PARENT_PID": str(os.getpid())}
    settle = metrics.settle_time(0.5) if kind == "pam" else 1.0
    proc_cpu: dict[int, list[float]] = {}
    error = None
    start_timeout = a.start_timeout + 20.0 * max(len(g) for g in groups)
    try:
        for g in groups:
            stem = f"{kind}_{layout}_{n}_{g[0]}"
            res, err = tmp / f"{stem}.json", tmp / f"{stem}.stderr"
            files.append((res, err))
            with open(err, "w") as ferr:
                procs.append(subprocess.Popen(
                    [sys.executable, __file__, "--worker", kind, "--indices",
                     ",".join(map(str, g)), "--duration", str(a.duration), "--executor",
                     a.executor, "--result", str(res), "--settle", str(settle)],
                    stdout=subprocess.PIPE, stderr=ferr, text=True, start_new_session=True,
                    env=env))
            if a.stagger:  # the next process starts once this one runs (no start-up storm)
                error = _read_lines(procs[-1:], "STARTED", start_timeout)
                if error is not None:
                    break
        if error is None and not a.stagger:
            error = _read_lines(procs, "STARTED", start_timeout + 5.0 * len(groups))
        if error is None:
            error = _read_lines(procs, "READY", settle + 30.0)
        if error is None:
            load0, m0 = os.getloadavg(), ss.machine_stat()
            for p in procs:
                proc_cpu[p.pid] = [ss.proc_cpu_seconds(p.pid)]
            t_go = time.monotonic()
            for p in procs:
                os.kill(p.pid, signal.SIGUSR1)
            error = _read_lines(procs, "DONE", a.duration + 30.0,
                                on_line=lambda p: proc_cpu[p.pid].append(
                                    ss.proc_cpu_seconds(p.pid)))
            m1, load1 = ss.machine_stat(), os.getloadavg()
            row.update(machine_busy_pct=100.0 * ss.busy_share(m0, m1),
                       loadavg_before=load0[0], loadavg_after=load1[0],
                       wall_parent_s=time.monotonic() - t_go)
        if error is None:
            deadline = time.monotonic() + 60.0 + 10.0 * n
            for p in procs:
                try:
                    p.wait(timeout=max(0.1, deadline - time.monotonic()))
                except subprocess.TimeoutExpired:
                    error = f"worker {p.pid} did not exit within {60 + 10 * n} s after the run"
                    break
    finally:
        _stop(procs, grace=10.0)
    workers, joints = [], []
    for p, (res, err) in zip(procs, files, strict=True):
        data = json.loads(res.read_text()) if res.is_file() else {"error": "no result file"}
        data["exit_code"] = p.returncode
        data["stderr_notable"] = _notable(err)
        if "error" in data and error is None:
            error = f"worker {p.pid}: {data['error']}"
        cpu = proc_cpu.get(p.pid, [])
        data["cpu_proc_s"] = cpu[1] - cpu[0] if len(cpu) == 2 else math.nan
        workers.append(data)
        joints.extend(data.get("joints", []))
    if error is not None:
        row["error"] = error
    if joints and all("cpu_s" in w for w in workers):
        wall = float(np.mean([w["wall_s"] for w in workers]))
        row.update(ss.aggregate(joints, workers, wall), wall_s=wall,
                   stopped_at_start=sum(j.get("stopped_at_start", False) for j in joints))
        row["cpu_proc_per_joint_pct"] = ss.cpu_percent_per_joint(
            sum(w["cpu_proc_s"] for w in workers), wall, n)
    row["threads_cpu_s"] = _merge_threads(workers)
    row["stop_events"] = {k: v for w in workers for k, v in w.get("stop_events", {}).items()}
    row["stderr_notable"] = {f"{w.get('pid', '?')} {phase}": lines for w in workers
                             for phase, lines in w["stderr_notable"].items()}
    row["per_joint"] = [{k: v for k, v in j.items() if k != "latency_ms"}
                        | {"p99": ss._pct(j["latency_ms"], 99.0)} for j in joints]
    return row


def _merge_threads(workers: list[dict[str, Any]]) -> dict[str, float]:
    out: dict[str, float] = {}
    for w in workers:
        for comm, cpu in w.get("threads_cpu_s", {}).items():
            out[comm] = out.get(comm, 0.0) + cpu
    return dict(sorted(out.items(), key=lambda kv: -kv[1]))


def targets(rows: list[dict[str, Any]]) -> list[str]:
    """Return the issue's targets against the measured rows, one line per pam case."""
    lines = []
    by = {(r["kind"], r["layout"], r["joints"]): r for r in rows if not r.get("error")}
    for (kind, layout, n), r in sorted(by.items(), key=lambda kv: (kv[0][1], kv[0][2])):
        bare = by.get(("bare", layout, n))
        if kind != "pam" or bare is None:
            continue
        one = by.get(("pam", layout, 1))
        rmse_ratio = r["rmse_mean"] / one["rmse_mean"] if one else math.nan
        lines.append(
            f"{layout:9s} N={n:2d}: p99 {r['p99']:.3f} ms = {r['p99'] / bare['p99']:.2f}x bare "
            f"(target <= 1.3x); CPU/joint {r['cpu_per_joint_pct']:.1f} % (bare "
            f"{bare['cpu_per_joint_pct']:.1f} %, target <= 8 %); stops {r['protective_stops']}; "
            f"RMSE {rmse_ratio:.2f}x of N=1 (target <= 1.10x); p99 <= 2 ms: "
            f"{'yes' if r['p99'] <= 2.0 else 'NO'}")
    return lines


def run_cases(counts: list[int], layouts: list[str], kinds: list[str], explicit: bool,
              a: argparse.Namespace, tmp: Path, rows: list[dict[str, Any]]) -> None:
    """Run every (N, layout, kind) case, appending its row to ``rows`` as it ends.

    Without explicit ``--joints`` a layout whose pam case fails gets no larger N.
    """
    failed: set[str] = set()
    for n in counts:
        for layout in layouts:
            if layout in failed:
                continue
            for kind in kinds:
                row = run_case(kind, layout, n, a, tmp)
                rows.append(row)
                print(ss.format_table([row]).splitlines()[1], flush=True)
                reason = ss.failure_reason(row)
                if reason and kind == "pam" and not explicit:
                    print(f"  {layout} fails at N={n}: {reason}; no larger N", flush=True)
                    failed.add(layout)


def main() -> int:
    """Run the cases and print the table."""
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--duration", type=float, default=60.0, help="measured seconds per case")
    p.add_argument("--joints", default=None,
                   help="joint counts, e.g. 1,2,4,8 (default: 1, 2, 4, ... up to --max-joints "
                        "until a case fails)")
    p.add_argument("--max-joints", type=int, default=16)
    p.add_argument("--layouts", default=",".join(LAYOUTS))
    p.add_argument("--kinds", default=",".join(KINDS), help=argparse.SUPPRESS)
    p.add_argument("--executor", choices=("events", "single"), default="events")
    p.add_argument("--start-timeout", type=float, default=60.0,
                   help="seconds a worker may take to build and start (plus 20 s per joint)")
    p.add_argument("--no-stagger", dest="stagger", action="store_false",
                   help="start all processes at once (default: each once the previous runs)")
    p.add_argument("--json", default=DEFAULT_JSON, help="result file")
    p.add_argument("--worker", choices=KINDS, default=None, help=argparse.SUPPRESS)
    p.add_argument("--indices", default="0", help=argparse.SUPPRESS)
    p.add_argument("--result", default="", help=argparse.SUPPRESS)
    p.add_argument("--settle", type=float, default=5.0, help=argparse.SUPPRESS)
    a = p.parse_args()
    if a.worker:
        return worker(a.worker, [int(i) for i in a.indices.split(",")], a.duration, a.executor,
                      a.result, a.settle, go_timeout=600.0)
    if not (math.isfinite(a.duration) and 1.0 <= a.duration <= 3600.0):
        p.error("--duration must be in [1, 3600] s")
    layouts = [x for x in a.layouts.split(",") if x]
    kinds = [x for x in a.kinds.split(",") if x]
    if not layouts or any(x not in LAYOUTS for x in layouts):
        p.error(f"--layouts: choose from {','.join(LAYOUTS)}")
    try:
        counts = ss.parse_joints(a.joints) if a.joints else ss.doubling(a.max_joints)
    except ValueError as exc:
        p.error(str(exc))
    explicit = a.joints is not None
    print(f"bench_scale: {a.duration:.0f} s per case, joints {counts}, layouts {layouts}, "
          f"executor {a.executor}, ROS_DOMAIN_ID={os.environ.get('ROS_DOMAIN_ID')}, "
          f"distro {os.environ.get('PAM_ROS_DISTRO', '?')}, {os.cpu_count()} CPUs, "
          f"load average {os.getloadavg()[0]:.2f}", flush=True)
    from pam_control.stopping import stop_raises, stop_signal_of

    rows: list[dict[str, Any]] = []
    stopped = None
    with tempfile.TemporaryDirectory(prefix="bench_scale_") as tmpdir:
        try:  # a stop ends the case in progress (run_case stops its workers), then reports
            with stop_raises():
                run_cases(counts, layouts, kinds, explicit, a, Path(tmpdir), rows)
        except KeyboardInterrupt as exc:
            stopped = stop_signal_of(exc)
            print(f"\nbench_scale: stopped by {signal.Signals(stopped).name} after "
                  f"{len(rows)} cases; the case in progress is not reported", flush=True)
    if stopped is not None and not rows:
        return 128 + stopped
    print("\n" + ss.format_table(rows))
    print("\ntargets (issue 13):\n" + "\n".join(targets(rows)))
    for r in rows:
        if r.get("stop_events") or r.get("stderr_notable"):
            print(f"\n{r['kind']} {r['layout']} N={r['joints']}: stop events "
                  f"{r.get('stop_events') or 'none'}")
            for what, lines in r.get("stderr_notable", {}).items():
                print(f"  worker {what}:\n    " + "\n    ".join(lines))
    out = Path(a.json)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps({"duration_s": a.duration, "executor": a.executor,
                               "cpus": os.cpu_count(), "interrupted": stopped is not None,
                               "rows": rows}, indent=1, default=str))
    print(f"\nwritten {out}")
    return 128 + stopped if stopped else 0


if __name__ == "__main__":
    sys.exit(main())
