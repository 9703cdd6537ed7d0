"""Profile of the hot path: one composed joint (and the bare relay) under cProfile, per tick.

One process, one executor (as ``bench_scale --layouts one_proc --joints 1``). After start-up
and settling, two windows follow:

1. ``--plain`` seconds unprofiled: the process's CPU (``getrusage``) and each thread's (from
   ``/proc/self/task``) per tick — the real cost, without profiler overhead;
2. ``--duration`` seconds with :mod:`cProfile` on the executor thread, timed by the thread's
   CPU clock (``time.thread_time``), so time the executor spends blocked waiting for the next
   event is not counted: ``spin_once``'s own time is then the executor's C++ work (waiting
   set-up, taking messages, the C side of deserialisation, dispatch).

The profile is reported in µs per tick (5 ms sample): by subsystem (own time of the
functions of each part of the code), by executor callback (cumulative time of what the
executor calls), and a few named costs (rig physics step, CAN dispatch, controller step,
publications by node). cProfile inflates Python-heavy code (about 1-2 µs per call); the
ratio of profiled to unprofiled executor-thread CPU is printed so the numbers can be scaled.

Usage (a domain of your own; run.sh sets the LOCALHOST discovery range):
``ROS_DOMAIN_ID=71 ./run.sh python benchmarks/profile_graph.py [--duration 20]
[--plain 10] [--kind pam,bare] [--micro] [--top 25] [--json out/profile_graph.json]``
(``--micro`` also times single operations unprofiled: publish with and without a subscriber,
``Clock.now``, the EventsExecutor's per-timer ``inspect.signature``).
"""

from __future__ import annotations

import argparse
import cProfile
import json
import os
import pstats
import sys
import threading
import time
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))

import scale_stats as ss  # noqa: E402
from bench_scale import BareJoint, PamJoint, _cpu_rusage  # noqa: E402

from pam_control.core import metrics  # noqa: E402

SUBSYSTEMS: tuple[tuple[str, str], ...] = (
    ("pam_control/rig/", "fake rig physics (rig/)"),
    ("pam_control/canbus/", "CAN: inproc bus, codec, emulators, client (canbus/)"),
    ("/can/", "python-can (Message, BusABC)"),
    ("pam_control/core/", "controller core (core/)"),
    ("pam_control/nodes/diagnostics.py", "diagnostics (nodes/diagnostics.py)"),
    ("pam_control/nodes/", "node callbacks' own code (nodes/)"),
    ("pam_control/launcher/", "recorder (launcher/)"),
    ("bench_latency.py", "bare relay callbacks"),
    ("/msg/_", "message classes (Python side of (de)serialisation, field access)"),
    ("/srv/_", "message classes (Python side of (de)serialisation, field access)"),
    ("/rclpy/", "rclpy Python (executor, publish, clock wrappers)"),
    ("numpy", "numpy"),
)
"""(path fragment, subsystem) in match order; builtins are grouped by name below."""
BUILTINS: tuple[tuple[str, str], ...] = (
    ("spin_once", "executor C++ (spin_once: wait set-up, take, C deserialisation, dispatch)"),
    ("_rclpy_pybind11.publish", "publish C++ (C serialisation + DDS write)"),
    ("rclpy", "other rclpy C calls (clock now, timer, ...)"),
    ("numpy", "numpy"),
)


def subsystem(key: tuple[str, int, str]) -> str:
    """Return the subsystem a pstats function key belongs to."""
    path, _, name = key
    if path == "~":
        for frag, label in BUILTINS:
            if frag in name:
                return label
        return "other builtins (time, locks, dict/list ops, ...)"
    for frag, label in SUBSYSTEMS:
        if frag in path:
            return label
    return "Python stdlib and other"


def _find(stats: dict, path_part: str, func: str) -> list[tuple]:
    return [k for k in stats if path_part in k[0] and k[2] == func]


def _short(key: tuple[str, int, str]) -> str:
    path, line, name = key
    if path == "~":
        return name
    parts = Path(path).parts
    tail = "/".join(parts[-2:])
    return f"{tail}:{line}({name})"


def analyse(prof: cProfile.Profile, ticks: int, top: int) -> dict[str, Any]:
    """Turn the profile into µs-per-tick tables."""
    st = pstats.Stats(prof)
    stats = st.stats  # type: ignore[attr-defined]
    per = 1e6 / max(ticks, 1)
    total = sum(v[2] for v in stats.values())
    by_sub: dict[str, float] = {}
    for key, (_cc, _nc, tt, _ct, _callers) in stats.items():
        label = subsystem(key)
        by_sub[label] = by_sub.get(label, 0.0) + tt
    spin = [k for k in stats if k[0] == "~" and "spin_once" in k[2]]
    callbacks: dict[str, float] = {}
    for key, (_cc, _nc, _tt, _ct, callers) in stats.items():
        for sk in spin:
            if sk in callers:
                ct = callers[sk][3]
                callbacks[_short(key)] = callbacks.get(_short(key), 0.0) + ct
    named: dict[str, float] = {}

    def cum(label: str, keys: list[tuple]) -> None:
        if keys:
            named[label] = sum(stats[k][3] for k in keys)

    cum("rig physics: RealtimeRig._advance (RK4 steps to the event time)",
        _find(stats, "rig/cosim.py", "_advance"))
    cum("CAN: InProcessBus.send (copy, filters, inline responder incl. emulator + physics)",
        _find(stats, "canbus/inproc.py", "send"))
    cum("controller: ControlLoop.step (supervisor + AFSMC law)",
        _find(stats, "core/supervisor.py", "step"))
    cum("controller: fill_state (state row)", _find(stats, "core/state_layout.py", "fill_state"))
    cum("diagnostics: Diagnostics._periodic (all nodes, 1 Hz)",
        _find(stats, "nodes/diagnostics.py", "_periodic"))
    cum("recorder: Recorder._on_state", _find(stats, "launcher/recorder.py", "_on_state"))
    publish = _find(stats, "rclpy/publisher.py", "publish")
    by_publisher: dict[str, float] = {}
    for k in publish:
        for caller, (_cc, _nc, _tt, ct) in stats[k][4].items():
            by_publisher[_short(caller)] = by_publisher.get(_short(caller), 0.0) + ct
    funcs = sorted(stats.items(), key=lambda kv: -kv[1][2])[:top]
    return {
        "ticks": ticks,
        "profiled_total_us_per_tick": total * per,
        "by_subsystem_us_per_tick": {k: v * per for k, v in
                                     sorted(by_sub.items(), key=lambda kv: -kv[1])},
        "executor_callbacks_us_per_tick": {k: v * per for k, v in
                                           sorted(callbacks.items(), key=lambda kv: -kv[1])},
        "named_cumulative_us_per_tick": {k: v * per for k, v in named.items()},
        "publish_by_caller_us_per_tick": {k: v * per for k, v in
                                          sorted(by_publisher.items(), key=lambda kv: -kv[1])},
        "top_own_time": [{"function": _short(k), "calls_per_tick": v[1] / max(ticks, 1),
                          "own_us_per_tick": v[2] * per, "cum_us_per_tick": v[3] * per}
                         for k, v in funcs],
    }


def _window(joint: Any, seconds: float, spin: Any) -> tuple[float, float]:
    """Spin ``seconds`` unprofiled; return (process, executor thread) CPU [µs per tick]."""
    n0, cpu0, tt0 = _ticks(joint), _cpu_rusage(), time.thread_time()
    spin(seconds)
    ticks = max(_ticks(joint) - n0, 1)
    return ((_cpu_rusage() - cpu0) * 1e6 / ticks, (time.thread_time() - tt0) * 1e6 / ticks)


def ablate(joint: Any, seconds: float, spin: Any) -> list[dict[str, Any]]:
    """Switch off non-hot-path work step by step (cumulative), measuring each step unprofiled.

    Steps: the full graph; without the recorder's subscriptions (so the controller publishes no
    ``~/state``: it only publishes when someone listens); without the fake rig's 50 Hz
    ``~/true_state`` timer; without every node's 1 Hz ``/diagnostics`` timer. Only public
    rclpy API is used (``Node.subscriptions``, ``Node.timers``, ``destroy_*``).
    """
    steps = []
    proc, thread = _window(joint, seconds, spin)
    steps.append({"step": "full graph (recorder, true_state 50 Hz, diagnostics 1 Hz)",
                  "process_us_per_tick": proc, "executor_thread_us_per_tick": thread})
    node = joint.graph.node
    for sub in list(node.subscriptions):
        node.destroy_subscription(sub)
    proc, thread = _window(joint, seconds, spin)
    steps.append({"step": "- recorder (and so the controller's ~/state publication)",
                  "process_us_per_tick": proc, "executor_thread_us_per_tick": thread})
    fake = joint.nodes["fake_hardware"]
    for timer in list(fake.timers):
        if timer.timer_period_ns == 20_000_000:
            fake.destroy_timer(timer)
    proc, thread = _window(joint, seconds, spin)
    steps.append({"step": "- fake_hardware ~/true_state (50 Hz)",
                  "process_us_per_tick": proc, "executor_thread_us_per_tick": thread})
    for n in joint.nodes.values():
        for timer in list(n.timers):
            if timer.timer_period_ns == 1_000_000_000:
                n.destroy_timer(timer)
    proc, thread = _window(joint, seconds, spin)
    steps.append({"step": "- /diagnostics timers (1 Hz, every node)",
                  "process_us_per_tick": proc, "executor_thread_us_per_tick": thread})
    return steps


def _ticks(joint: Any) -> int:
    if isinstance(joint, PamJoint):
        return int(joint.controller.counters["samples"])
    return len(joint.samples)


def profile_kind(kind: str, a: argparse.Namespace, out_dir: Path) -> dict[str, Any]:
    """Run one joint of ``kind`` (``pam`` or ``bare``): plain window, then profiled window."""
    import rclpy
    from rclpy.context import Context

    from pam_control.launcher.graph import spin_once
    from pam_control.nodes.runtime import make_executor

    context = Context()
    rclpy.init(context=context, args=["profile_graph"])
    executor = make_executor(a.executor, context)
    cls = PamJoint if kind == "pam" else BareJoint
    joint = cls(0, context, executor, a.duration + a.plain, a.executor)
    result: dict[str, Any] = {"kind": kind}
    main_tid = threading.get_native_id()

    def spin(seconds: float) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            spin_once(executor)

    try:
        joint.start(spin_once)
        spin(metrics.settle_time(0.5) if kind == "pam" else 1.0)
        # 1: unprofiled
        n0, cpu0, th0 = _ticks(joint), _cpu_rusage(), ss.thread_cpu_seconds()
        tt0, t0 = time.thread_time(), time.monotonic()
        spin(a.plain)
        tt1, t1 = time.thread_time(), time.monotonic()
        n1, cpu1, th1 = _ticks(joint), _cpu_rusage(), ss.thread_cpu_seconds()
        ticks = max(n1 - n0, 1)
        main_key = next((k for k in th1 if k.startswith(f"{main_tid}:")), None)
        others = {k.split(":", 1)[1] + ("(main)" if k == main_key else ""):
                  (th1[k] - th0.get(k, 0.0)) * 1e6 / ticks for k in th1}
        result["plain"] = {
            "wall_s": t1 - t0, "ticks": ticks,
            "process_cpu_us_per_tick": (cpu1 - cpu0) * 1e6 / ticks,
            "process_cpu_pct_of_core": 100.0 * (cpu1 - cpu0) / (t1 - t0),
            "executor_thread_cpu_us_per_tick": (tt1 - tt0) * 1e6 / ticks,
            "threads_us_per_tick": {k: v for k, v in sorted(others.items(), key=lambda kv:
                                                            -kv[1]) if v > 0.05},
        }
        # 2: profiled (executor thread, CPU clock)
        prof = cProfile.Profile(time.thread_time)
        n0, tt0 = _ticks(joint), time.thread_time()
        prof.enable()
        spin(a.duration)
        prof.disable()
        tt1, n1 = time.thread_time(), _ticks(joint)
        ticks = max(n1 - n0, 1)
        prof.dump_stats(str(out_dir / f"profile_{kind}.prof"))
        result["profiled"] = analyse(prof, ticks, a.top)
        result["profiled"]["executor_thread_cpu_us_per_tick"] = (tt1 - tt0) * 1e6 / ticks
        result["profiler_inflation"] = (result["profiled"]["executor_thread_cpu_us_per_tick"]
                                        / result["plain"]["executor_thread_cpu_us_per_tick"])
        if kind == "pam" and a.ablate > 0:
            result["ablation"] = ablate(joint, a.ablate, spin)
    finally:
        joint.stop_reference(spin_once)
        joint.close()
        executor.shutdown()
        rclpy.try_shutdown(context=context)
    return result


def micro_costs(repeat: int = 4000) -> dict[str, float]:
    """Unprofiled cost [µs per call] of single rclpy operations the graph does every tick.

    Publications have no subscriber (like the valve driver's set-point echo in a run) and one
    subscriber in this process on the same executor (taken and deserialised per message).
    """
    import inspect

    import rclpy
    from rclpy.context import Context
    from sensor_msgs.msg import FluidPressure, JointState
    from std_msgs.msg import Float64MultiArray

    from pam_control.nodes.qos import QOS_CONTROL, QOS_STREAM
    from pam_control.nodes.runtime import make_executor

    context = Context()
    rclpy.init(context=context, args=["profile_micro"])
    node = rclpy.create_node("micro", namespace="/micro", context=context)
    executor = make_executor("events", context)
    executor.add_node(node)
    out: dict[str, float] = {}

    def per_call(fn: Any) -> float:
        fn()
        t0 = time.thread_time()
        for _ in range(repeat):
            fn()
        return (time.thread_time() - t0) * 1e6 / repeat

    try:
        msgs = {
            "JointState 1 joint (joint_states)": JointState(name=["j"], position=[0.0],
                                                             velocity=[0.0]),
            "FluidPressure (pressure_command, valve/applied, valve/muscle_i/pressure)":
                FluidPressure(fluid_pressure=301325.0),
            "Float64MultiArray 16 doubles (~/state)": Float64MultiArray(data=[0.0] * 16),
        }
        for label, msg in msgs.items():
            pub = node.create_publisher(type(msg), f"t{len(out)}", QOS_STREAM)
            out[f"publish, no subscriber: {label}"] = per_call(lambda p=pub, m=msg: p.publish(m))
            got: list[Any] = []
            node.create_subscription(type(msg), f"t{len(out) - 1}", got.append, QOS_CONTROL)
            deadline = time.monotonic() + 5.0
            while pub.get_subscription_count() == 0 and time.monotonic() < deadline:
                executor.spin_once(timeout_sec=0.05)

            def pub_take(p=pub, m=msg) -> None:
                p.publish(m)
                executor.spin_once(timeout_sec=0.01)

            out[f"publish + take + callback: {label}"] = per_call(pub_take)
        clock = node.get_clock()
        out["Clock.now()"] = per_call(clock.now)

        class Cb:
            def tick(self) -> None:
                pass

        out["inspect.signature(bound method) (EventsExecutor, every timer call)"] = per_call(
            lambda: inspect.signature(Cb().tick))

        def fast() -> None:
            pass

        fast.__signature__ = inspect.Signature()  # type: ignore[attr-defined]
        out["inspect.signature(function with __signature__)"] = per_call(
            lambda: inspect.signature(fast))
    finally:
        executor.remove_node(node)
        node.destroy_node()
        executor.shutdown()
        rclpy.try_shutdown(context=context)
    return out


def format_report(res: dict[str, Any]) -> str:
    """Return the printed report of one kind."""
    pl, pr = res["plain"], res["profiled"]
    lines = [f"== {res['kind']}: unprofiled {pl['wall_s']:.1f} s, {pl['ticks']} ticks: process "
             f"{pl['process_cpu_us_per_tick']:.0f} us/tick ({pl['process_cpu_pct_of_core']:.1f} % "
             f"of a core), executor thread {pl['executor_thread_cpu_us_per_tick']:.0f} us/tick",
             "   threads [us/tick]: " + ", ".join(f"{k} {v:.1f}" for k, v in
                                                   pl["threads_us_per_tick"].items()),
             f"   profiled: executor thread {pr['executor_thread_cpu_us_per_tick']:.0f} us/tick "
             f"(x{res['profiler_inflation']:.2f} profiler inflation), {pr['ticks']} ticks",
             "   by subsystem (own time) [us/tick, profiled]:"]
    lines += [f"     {v:8.1f}  {k}" for k, v in pr["by_subsystem_us_per_tick"].items() if v > 0.5]
    lines.append("   executor callbacks (cumulative) [us/tick, profiled]:")
    lines += [f"     {v:8.1f}  {k}" for k, v in pr["executor_callbacks_us_per_tick"].items()
              if v > 0.5]
    if pr["named_cumulative_us_per_tick"]:
        lines.append("   named costs (cumulative) [us/tick, profiled]:")
        lines += [f"     {v:8.1f}  {k}" for k, v in pr["named_cumulative_us_per_tick"].items()]
    lines.append("   Publisher.publish by caller (cumulative) [us/tick, profiled]:")
    lines += [f"     {v:8.1f}  {k}" for k, v in pr["publish_by_caller_us_per_tick"].items()
              if v > 0.2]
    lines.append("   top own time [us/tick, profiled]   calls/tick  own  cum")
    lines += [f"     {f['calls_per_tick']:6.2f} {f['own_us_per_tick']:7.1f} "
              f"{f['cum_us_per_tick']:7.1f}  {f['function']}" for f in pr["top_own_time"]]
    if res.get("ablation"):
        lines.append("   ablation (unprofiled, cumulative) [us/tick]: process, executor thread")
        lines += [f"     {st['process_us_per_tick']:7.0f} {st['executor_thread_us_per_tick']:7.0f}"
                  f"  {st['step']}" for st in res["ablation"]]
    return "\n".join(lines)


def main() -> int:
    """Profile the chosen kinds and print the report."""
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--duration", type=float, default=20.0, help="profiled seconds")
    p.add_argument("--plain", type=float, default=10.0, help="unprofiled seconds before")
    p.add_argument("--kind", default="pam,bare")
    p.add_argument("--executor", choices=("events", "single"), default="events")
    p.add_argument("--top", type=int, default=25)
    p.add_argument("--micro", action="store_true",
                   help="also time single operations (publish, take, Clock.now, ...)")
    p.add_argument("--ablate", type=float, default=5.0,
                   help="seconds per ablation step after the profile (0: none)")
    p.add_argument("--json", default="out/profile_graph.json")
    a = p.parse_args()
    if not os.environ.get("ROS_DOMAIN_ID") or os.environ.get(
            "ROS_AUTOMATIC_DISCOVERY_RANGE") != "LOCALHOST":
        p.error("set ROS_DOMAIN_ID and run through ./run.sh (ROS_AUTOMATIC_DISCOVERY_RANGE="
                "LOCALHOST), e.g. ROS_DOMAIN_ID=71 ./run.sh python benchmarks/profile_graph.py")
    from pam_control.launcher.graph import install_stop_handlers

    install_stop_handlers()
    out = Path(a.json)
    out.parent.mkdir(parents=True, exist_ok=True)
    print(f"profile_graph: ROS_DOMAIN_ID={os.environ.get('ROS_DOMAIN_ID')}, executor "
          f"{a.executor}, load average {os.getloadavg()[0]:.2f}", flush=True)
    results: list[dict[str, Any]] = []
    if a.micro:
        micro = micro_costs()
        print("== single operations, unprofiled [us per call, executor thread CPU]")
        print("\n".join(f"   {v:7.1f}  {k}" for k, v in micro.items()), flush=True)
        results.append({"kind": "micro", "us_per_call": micro})
    for kind in [k for k in a.kind.split(",") if k]:
        results.append(profile_kind(kind, a, out.parent))
        print(format_report(results[-1]), flush=True)
    print(f"load average {os.getloadavg()[0]:.2f}")
    out.write_text(json.dumps(results, indent=1))
    print(f"written {out} and {out.parent}/profile_<kind>.prof")
    return 0


if __name__ == "__main__":
    import stop_cleanly

    sys.exit(stop_cleanly.run("profile_graph", main))
