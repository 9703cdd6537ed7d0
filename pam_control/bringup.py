"""``bringup``: the whole joint graph on the fake rig (or on a real CAN bus), with a summary.

Layouts
-------
``composed`` (default, the recommended hot path)
    fake_hardware, valve_driver, angle_sensor, reference_generator and afsmc_controller as
    nodes of this one process, on one executor.
``processes``
    The CAN-side nodes (fake rig, valve driver, angle sensor) stay in this process — python-can's
    ``virtual`` bus only connects buses inside one process — and afsmc_controller and
    reference_generator each run in a process of their own.

With ``--can-interface socketcan --can-channel can0`` (or ``vcan0``) no fake rig is started and
the drivers talk to the real modules.

The run ends with a summary (RMSE and maximum error after settling, chattering of ΔP,
sample->valve latency p50/p99, missed samples), a CSV log and a PNG plot in ``--out``.
"""

from __future__ import annotations

import argparse
import importlib
import json
import math
import os
import signal
import subprocess
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from pam_control.core import metrics
from pam_control.core.units import DEG_PER_RAD

NODE_CLASSES = {
    "fake_hardware": ("pam_control.nodes.fake_hardware", "FakeHardware"),
    "valve_driver": ("pam_control.nodes.valve_driver", "ValveDriver"),
    "angle_sensor": ("pam_control.nodes.angle_sensor", "AngleSensor"),
    "reference_generator": ("pam_control.nodes.reference_generator", "ReferenceGenerator"),
    "afsmc_controller": ("pam_control.nodes.afsmc_controller", "AfsmcController"),
}
LIFECYCLE_NODES = ("valve_driver", "angle_sensor")
#: Seconds the graph runs before the reference starts (see Graph.start).
WARM_UP_S = 1.5
#: Set in the children's environment: they die with bringup (see nodes.runtime.run_node).
PARENT_PID_ENV = "PAM_PARENT_PID"
STATE_FIELDS = ("t", "y_ref", "y", "e", "s", "p_hat", "u", "latency", "mode")
DEFAULT_OUT = "out/bringup"


def node_params_file(name: str) -> Path:
    """Return ``config/<name>.yaml`` (source tree or installed share)."""
    from pam_control.nodes.params import config_dir

    return config_dir() / f"{name}.yaml"


def load_node_params(name: str, extra_files: Sequence[str] = ()) -> dict[str, Any]:
    """Read the ``ros__parameters`` of ``/**`` (or ``name``) from the node's YAML files.

    Raises
    ------
    ValueError
        If a file is not a ROS parameter file.
    """
    params: dict[str, Any] = {}
    for path in [node_params_file(name), *map(Path, extra_files)]:
        if not path.is_file():
            continue
        try:
            doc = yaml.safe_load(path.read_text()) or {}
        except yaml.YAMLError as exc:
            raise ValueError(f"{path}: not valid YAML: {exc}") from exc
        if not isinstance(doc, dict):
            raise ValueError(f"{path}: expected a mapping of node names to ros__parameters")
        for key in ("/**", name, f"/{name}", f"/**/{name}"):
            section = doc.get(key)
            if section is None:
                continue
            if not isinstance(section, dict) or not isinstance(
                    section.get("ros__parameters", {}), dict):
                raise ValueError(f"{path}: section {key!r} has no ros__parameters mapping")
            params.update(_flatten(section.get("ros__parameters", {})))
    return params


def _flatten(tree: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    flat: dict[str, Any] = {}
    for key, value in tree.items():
        name = f"{prefix}{key}"
        if isinstance(value, dict):
            flat.update(_flatten(value, name + "."))
        else:
            flat[name] = value
    return flat


@dataclass
class RunConfig:
    """What one bringup run does (from the command line)."""

    layout: str = "composed"
    duration: float = 20.0
    mode: str = "afsmc"
    trajectory: str = "mixed_sine"
    frequency: float = 0.5
    amplitude_deg: float = 20.0
    preset: str = "paper"
    namespace: str = "/pam"
    executor: str = "events"
    can_interface: str = "inproc"
    can_channel: str = ""
    out: str = DEFAULT_OUT
    plot: bool = True
    quiet: bool = False
    params_files: list[str] = field(default_factory=list)
    set_params: dict[str, dict[str, Any]] = field(default_factory=dict)

    @property
    def fake_rig(self) -> bool:
        """Whether the fake rig stands in for the plant (on the in-process buses)."""
        return self.can_interface in ("inproc", "virtual")

    def channel(self) -> str:
        """CAN channel: the given one, else ``pam-<namespace>`` so two joints never share."""
        if self.can_channel:
            return self.can_channel
        return "pam-" + (self.namespace.strip("/").replace("/", "-") or "root")

    def node_overrides(self, name: str) -> dict[str, Any]:
        """Parameters bringup sets on node ``name`` on top of its YAML files."""
        common_can = {"can.interface": self.can_interface, "can.channel": self.channel()}
        table: dict[str, dict[str, Any]] = {
            # 50 Hz is plenty for plots and the true-angle metrics, and keeps 200 Hz of
            # non-hot-path work off the executor the control loop runs on
            "fake_hardware": {**common_can, "preset": self.preset, "true_state_period": 0.02},
            "valve_driver": {**common_can, "autostart": False},
            "angle_sensor": {**common_can, "autostart": False},
            "reference_generator": {
                "trajectory": self.trajectory, "frequency": self.frequency,
                "amplitude": self.amplitude_deg / DEG_PER_RAD, "autostart": False},
            "afsmc_controller": {"mode": self.mode},
        }
        return {**table[name], **self.set_params.get(name, {})}

    def params(self, name: str) -> dict[str, Any]:
        """All parameters of node ``name``: its YAML files, then bringup's overrides."""
        return {**load_node_params(name, self.params_files), **self.node_overrides(name)}


class Recorder:
    """Collects the controller's state stream and the fake rig's true angle for the summary."""

    def __init__(self, node: Any, quiet: bool) -> None:
        from sensor_msgs.msg import JointState
        from std_msgs.msg import Float64MultiArray

        from pam_control.nodes.qos import QOS_STREAM, steady_clock

        self.rows: list[tuple[float, ...]] = []
        self.true_theta: list[tuple[float, float]] = []
        self._quiet = quiet
        self._node = node
        node.create_subscription(Float64MultiArray, "afsmc_controller/state", self._on_state,
                                 QOS_STREAM)
        node.create_subscription(JointState, "fake_hardware/true_state", self._on_true,
                                 QOS_STREAM)
        self._progress_timer = node.create_timer(1.0, self._progress, clock=steady_clock())
        self.started = time.monotonic()

    def _on_state(self, msg: Any) -> None:
        # tuples of floats: the cyclic GC stops tracking them, so long runs do not make every
        # full collection (a pause on the control loop's thread) longer
        self.rows.append(tuple(msg.data[: len(STATE_FIELDS)]))

    def _on_true(self, msg: Any) -> None:
        if msg.position:
            stamp = msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec
            self.true_theta.append((stamp, msg.position[0]))

    def _progress(self) -> None:
        if self._quiet or not self.rows:
            return
        recent = self.rows[-200:]
        e_rms = math.sqrt(sum(r[3] ** 2 for r in recent) / len(recent)) * DEG_PER_RAD
        u_max = max(abs(r[6]) for r in recent) / 1e3
        lat = sorted(r[7] for r in recent)
        print(f"  t={time.monotonic() - self.started:5.1f} s  samples={len(self.rows):6d}  "
              f"|e|rms(1 s)={e_rms:6.2f} deg  |dP|max={u_max:6.1f} kPa  "
              f"latency p99={lat[int(0.99 * (len(lat) - 1))] * 1e3:5.2f} ms", flush=True)


def _import_class(name: str) -> type:
    module, cls = NODE_CLASSES[name]
    return getattr(importlib.import_module(module), cls)


def _parameters(values: dict[str, Any]) -> list[Any]:
    from rclpy.parameter import Parameter

    return [Parameter(k, value=v) for k, v in values.items()]


def _ros_args(cfg: RunConfig, name: str) -> list[str]:
    args = ["--ros-args", "-r", f"__ns:={cfg.namespace}", "-r", f"__node:={name}"]
    for path in [node_params_file(name), *cfg.params_files]:
        if Path(path).is_file():
            args += ["--params-file", str(path)]
    for key, value in cfg.node_overrides(name).items():
        args += ["-p", f"{key}:={json.dumps(value)}"]  # JSON is YAML, strings stay strings
    return args


_stop_signal: list[int] = []


def install_stop_handlers() -> None:
    """Turn SIGINT and SIGTERM into a stop request that bringup's spin loops act on.

    rclpy installs no signal handlers for a non-default context: without this SIGTERM would
    end the process on the spot, with the valves at their last command. The handler only
    records the signal; :func:`spin_once` raises ``KeyboardInterrupt`` from plain Python
    between two executor steps (raised inside an executor callback, the exception would come
    out of the bindings as an opaque ``RuntimeError``), and the ``finally`` blocks put the
    valves in their safe state.
    """
    def handler(signum: int, frame: Any) -> None:
        _stop_signal.append(signum)

    signal.signal(signal.SIGINT, handler)
    signal.signal(signal.SIGTERM, handler)


def spin_once(executor: Any, timeout: float = 0.05) -> None:
    """One executor step; raise ``KeyboardInterrupt`` if a stop signal has arrived."""
    if not _stop_signal:
        executor.spin_once(timeout_sec=timeout)
    if _stop_signal:
        raise KeyboardInterrupt(f"signal {_stop_signal[0]}")


def call_trigger(node: Any, executor: Any, service: str, timeout: float = 10.0,
                 attempt: float = 1.0) -> bool:
    """Call a ``std_srvs/Trigger`` service; True if it answered with success.

    A response can be lost when the call is made right after discovery (the server has not
    yet matched the client's response reader: "failed to send response"), so the request is
    repeated every ``attempt`` seconds until ``timeout``. For the services called here that is
    safe: a repeated ``reference_generator/start`` restarts the trajectory from t = 0, blended
    from the current reference, and a repeated ``stop`` keeps holding.
    """
    from std_srvs.srv import Trigger

    client = node.create_client(Trigger, service)
    deadline = time.monotonic() + timeout
    try:
        while not client.service_is_ready() and time.monotonic() < deadline:
            spin_once(executor)
        while client.service_is_ready() and time.monotonic() < deadline:
            future = client.call_async(Trigger.Request())
            retry_at = min(deadline, time.monotonic() + attempt)
            while not future.done() and time.monotonic() < retry_at:
                spin_once(executor)
            if future.done():
                result = future.result()
                return bool(result is not None and result.success)
            future.cancel()
        return False
    finally:
        node.destroy_client(client)


def _wait_for_graph(node: Any, executor: Any, timeout: float) -> bool:
    """Wait until the controller and the generator are connected to the CAN-side nodes."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if (node.count_publishers("pressure_command") >= 1
                and node.count_subscribers("joint_states") >= 1
                and node.count_publishers("reference") >= 1
                and node.count_subscribers("reference") >= 1):
            return True
        spin_once(executor)
    return False


class Graph:
    """One joint's graph (see the module docstring) on a caller-owned context and executor.

    ``Graph(cfg, context, executor)`` creates the in-process nodes and starts the child
    processes of the ``processes`` layout; :meth:`start` configures and activates the drivers,
    waits until every topic is connected and starts the reference; :meth:`close` puts the
    valves in their safe state and tears everything down (also after a failure).
    """

    def __init__(self, cfg: RunConfig, context: Any, executor: Any) -> None:
        import rclpy

        self.cfg = cfg
        self.context = context
        self.executor = executor
        self.nodes: dict[str, Any] = {}
        self.children: dict[str, subprocess.Popen] = {}
        local = ["valve_driver", "angle_sensor"]
        if cfg.fake_rig:
            local.insert(0, "fake_hardware")
        remote = ["reference_generator", "afsmc_controller"]
        if cfg.layout == "composed":
            local += remote
            remote = []
        try:
            for name in local:
                self.nodes[name] = _import_class(name)(
                    context=context, namespace=cfg.namespace,
                    parameter_overrides=_parameters(cfg.params(name)))
                executor.add_node(self.nodes[name])
            for name in remote:
                module = NODE_CLASSES[name][0]
                self.children[name] = subprocess.Popen(
                    [sys.executable, "-m", module, "--executor", cfg.executor,
                     *_ros_args(cfg, name)],
                    start_new_session=True, env={**os.environ, "PYTHONUNBUFFERED": "1",
                                                 PARENT_PID_ENV: str(os.getpid())})
            self.node = rclpy.create_node("bringup_recorder", namespace=cfg.namespace,
                                          context=context)
            executor.add_node(self.node)
        except BaseException:
            self.close()
            raise
        self.recorder: Recorder | None = None

    def start(self, timeout: float = 30.0) -> None:
        """Activate the drivers, wait for the graph to connect, start the reference."""
        for name in LIFECYCLE_NODES:
            node = self.nodes[name]
            for step in ("trigger_configure", "trigger_activate"):
                result = getattr(node, step)()
                if "SUCCESS" not in str(result):
                    raise RuntimeError(f"{name}: {step[8:]} failed ({result})")
        if not _wait_for_graph(self.node, self.executor, timeout):
            dead = [n for n, c in self.children.items() if c.poll() is not None]
            raise RuntimeError("the controller and reference generator did not connect within "
                               f"{timeout:.0f} s" + (f" (exited: {dead})" if dead else ""))
        # Warm-up before the reference starts: the first /diagnostics cycle of every node (1 Hz
        # timers, all in phase) pays one-off costs (type support, first publish) that stalled
        # the loop by ~10 ms at t ~ 1 s when it fell inside the run.
        self.spin_for(WARM_UP_S)
        self.recorder = Recorder(self.node, self.cfg.quiet)
        if not call_trigger(self.node, self.executor, "reference_generator/start"):
            raise RuntimeError("reference_generator/start failed")
        self.recorder.started = time.monotonic()

    def spin_for(self, duration: float) -> None:
        """Spin the executor for ``duration`` seconds (returns early on shutdown)."""
        deadline = time.monotonic() + duration
        while self.context.ok() and time.monotonic() < deadline:
            spin_once(self.executor)

    def close(self) -> None:
        """Safe state first (valves to their safe pressures), then stop and destroy all.

        Every step is attempted even if an earlier one fails (the failure is logged), so a
        fault in one node cannot keep the others, or the child processes, running.
        """
        steps: list[tuple[str, Any]] = []
        for name in LIFECYCLE_NODES:
            safe = getattr(self.nodes.get(name), "shutdown_safely", None)
            if safe is not None:
                steps.append((f"{name}: safe state", safe))
        for name, child in self.children.items():
            steps.append((f"{name}: stop process", lambda c=child: _stop_child(c)))
        for name in reversed(list(self.nodes)):
            node = self.nodes[name]
            safe = getattr(node, "shutdown_safely", None)
            if name not in LIFECYCLE_NODES and safe is not None:
                steps.append((f"{name}: shut down", safe))
            steps.append((f"{name}: destroy", lambda n=node: self._destroy(n)))
        if getattr(self, "node", None) is not None:
            steps.append(("recorder: destroy", lambda: self._destroy(self.node)))
        for what, step in steps:
            try:
                step()
            except Exception as exc:  # noqa: BLE001 - keep tearing down the rest
                print(f"bringup: {what} failed: {type(exc).__name__}: {exc}", file=sys.stderr)
        self.nodes.clear()
        self.children.clear()
        self.node = None

    def _destroy(self, node: Any) -> None:
        self.executor.remove_node(node)
        node.destroy_node()


def run(cfg: RunConfig) -> dict[str, Any]:
    """Run the graph for ``cfg.duration`` seconds and return the summary."""
    import rclpy
    from rclpy.context import Context

    from pam_control.nodes.runtime import make_executor

    context = Context()
    rclpy.init(context=context, args=["bringup"])
    summary: dict[str, Any] = {}
    graph: Graph | None = None
    executor: Any = None
    try:
        executor = make_executor(cfg.executor, context)
        graph = Graph(cfg, context, executor)
        graph.start()
        if not cfg.quiet:
            print(f"bringup: {cfg.layout} layout, {cfg.mode}, {cfg.trajectory} at "
                  f"{cfg.frequency} Hz, preset {cfg.preset if cfg.fake_rig else 'real CAN'}, "
                  f"{cfg.duration:.0f} s, namespace {cfg.namespace}", flush=True)
        graph.spin_for(cfg.duration)
        summary = summarize(cfg, graph.recorder, graph.nodes)
        call_trigger(graph.node, executor, "reference_generator/stop", timeout=1.0)
    finally:
        if graph is not None:
            graph.close()
        if executor is not None:
            executor.shutdown()
        rclpy.try_shutdown(context=context)
    if summary and cfg.out:
        write_outputs(cfg, summary)
    return summary


def _stop_child(child: subprocess.Popen, grace: float = 5.0) -> None:
    if child.poll() is None:
        os.killpg(child.pid, signal.SIGINT)
        try:
            child.wait(timeout=grace)
        except subprocess.TimeoutExpired:
            os.killpg(child.pid, signal.SIGKILL)
            child.wait(timeout=5.0)


def summarize(cfg: RunConfig, recorder: Recorder, nodes: dict[str, Any]) -> dict[str, Any]:
    """Compute the run's metrics (after settling) from the recorded state stream."""
    import numpy as np

    rows = np.asarray(recorder.rows, dtype=float).reshape(-1, len(STATE_FIELDS))
    if rows.shape[0] < 2:
        raise RuntimeError("the controller published no state: nothing to summarise")
    t = rows[:, 0] - rows[0, 0]
    err_deg = rows[:, 3] * DEG_PER_RAD
    u_kpa = rows[:, 6] / 1e3
    stopped = np.flatnonzero(rows[:, 8] < 0)  # mode index -1: protective stop latched
    t_stop = float(t[stopped[0]]) if stopped.size else None
    track = metrics.tracking_summary(t, err_deg, u_kpa, 0.005, frequency=cfg.frequency,
                                     t_end=t_stop)
    controller = nodes.get("afsmc_controller")
    missed = (controller.counters["missed_samples"] if controller is not None
              else metrics.missed_samples(rows[:, 0], 0.005))
    valve = nodes.get("valve_driver")
    latencies = np.asarray(valve.latency_samples_ns(), dtype=float) * 1e-6 if valve else []
    lat = metrics.latency_stats(latencies)
    loop_lat = metrics.latency_stats(rows[:, 7] * 1e3)
    summary = {
        "layout": cfg.layout, "mode": cfg.mode, "trajectory": cfg.trajectory,
        "frequency_hz": cfg.frequency, "preset": cfg.preset if cfg.fake_rig else "real",
        "duration_s": float(t[-1]), "samples": int(rows.shape[0]),
        "settle_s": track["t_settle"], "rmse_deg": track["rmse"],
        "max_error_deg": track["max_abs"], "chattering_kpa_per_s": track["chattering"],
        "saturation_share": metrics.saturation_fraction(u_kpa, -200.0, 200.0),
        "sample_to_valve_ms": lat, "sample_to_command_ms": loop_lat,
        "latency_ms_samples": [float(x) for x in latencies],
        "missed_samples": int(missed), "protective_stop_s": t_stop,
        "rows": rows,
    }
    return summary


def write_outputs(cfg: RunConfig, summary: dict[str, Any]) -> None:
    """Write ``log.csv`` and ``plot.png`` into ``cfg.out``."""
    import numpy as np

    out = Path(cfg.out)
    out.mkdir(parents=True, exist_ok=True)
    rows = summary["rows"]
    table = np.column_stack([rows[:, 0] - rows[0, 0], rows])
    np.savetxt(out / "log.csv", table, delimiter=",", header=",".join(
        ["t_s", "stamp_s", "y_ref_rad", "y_rad", "e_rad", "s_rad", "p_hat_rad", "u_pa",
         "latency_s", "mode"]), comments="",
        fmt=["%.6f", "%.6f", "%.9g", "%.9g", "%.9g", "%.9g", "%.9g", "%.6g", "%.6g", "%.0f"])
    summary["csv"] = str(out / "log.csv")
    if not cfg.plot:
        return
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t = rows[:, 0] - rows[0, 0]
    fig, axes = plt.subplots(4, 1, sharex=True, figsize=(9, 9))
    axes[0].plot(t, rows[:, 1] * DEG_PER_RAD, "k--", lw=1, label="reference")
    axes[0].plot(t, rows[:, 2] * DEG_PER_RAD, lw=1, label="angle")
    axes[0].set_ylabel("θ [deg]")
    axes[0].legend(loc="upper right")
    axes[1].plot(t, rows[:, 3] * DEG_PER_RAD, lw=0.8)
    axes[1].set_ylabel("error [deg]")
    axes[2].plot(t, rows[:, 6] / 1e3, lw=0.8)
    axes[2].set_ylabel("ΔP [kPa]")
    axes[3].plot(t, rows[:, 5] * DEG_PER_RAD, lw=0.8)
    axes[3].set_ylabel("p̂ [deg]")
    axes[3].set_xlabel("t [s]")
    for ax in axes:
        ax.axvline(summary["settle_s"], color="0.7", lw=0.8, ls=":")
        ax.grid(alpha=0.3)
    fig.suptitle(f"{summary['mode'].upper()} — {summary['trajectory']} {summary['frequency_hz']}"
                 f" Hz — {summary['layout']} layout, preset {summary['preset']} — RMSE "
                 f"{summary['rmse_deg']:.2f} deg")
    fig.tight_layout()
    fig.savefig(out / "plot.png", dpi=110)
    plt.close(fig)
    summary["png"] = str(out / "plot.png")


def format_summary(summary: dict[str, Any]) -> str:
    """Return the human-readable end-of-run summary."""
    lat, cmd = summary["sample_to_valve_ms"], summary["sample_to_command_ms"]
    lines = [
        f"summary ({summary['layout']} layout, {summary['mode']}, {summary['trajectory']} "
        f"{summary['frequency_hz']} Hz, preset {summary['preset']}):",
        f"  samples {summary['samples']} over {summary['duration_s']:.1f} s, settled after "
        f"{summary['settle_s']:.1f} s",
        (f"  RMSE {summary['rmse_deg']:.3f} deg, max |e| {summary['max_error_deg']:.3f} deg "
         "(after settling)") if math.isfinite(summary["rmse_deg"]) else
        (f"  RMSE n/a: the run ({summary['duration_s']:.1f} s) is not longer than the settling "
         f"time ({summary['settle_s']:.1f} s)"),
        f"  chattering of dP {summary['chattering_kpa_per_s']:.1f} kPa/s, saturated "
        f"{100 * summary['saturation_share']:.1f} % of samples",
        f"  sample->valve latency p50 {lat['p50']:.3f} ms, p99 {lat['p99']:.3f} ms, "
        f"max {lat['max']:.3f} ms (n={lat['n']:.0f})",
        f"  sample->command latency p50 {cmd['p50']:.3f} ms, p99 {cmd['p99']:.3f} ms",
        f"  missed samples {summary['missed_samples']}",
    ]
    if summary["protective_stop_s"] is not None:
        lines.insert(3, f"  PROTECTIVE STOP latched at t = {summary['protective_stop_s']:.2f} s "
                        "(the metrics cover the run before it; see /diagnostics)")
    if "csv" in summary:
        lines.append(f"  log {summary['csv']}" + (f", plot {summary['png']}"
                                                    if "png" in summary else ""))
    return "\n".join(lines)


def parse_args(argv: Sequence[str] | None) -> RunConfig:
    """Parse the command line into a :class:`RunConfig` (exits 2 with a reason if invalid)."""
    p = argparse.ArgumentParser(prog="bringup", description=__doc__.split("\n\n")[0])
    p.add_argument("--layout", choices=("composed", "processes"), default="composed")
    p.add_argument("--duration", type=float, default=20.0, help="run length [s] (default 20)")
    p.add_argument("--mode", choices=("afsmc", "smc", "pid"), default="afsmc")
    p.add_argument("--trajectory", default="mixed_sine",
                   choices=("sine", "mixed_sine", "step", "ramp", "chirp", "constant"))
    p.add_argument("--frequency", type=float, default=0.5, help="basis frequency [Hz]")
    p.add_argument("--amplitude-deg", type=float, default=20.0,
                   help="amplitude [deg] (mixed sine: of the first component)")
    p.add_argument("--preset", default="paper", help="fake rig preset (config/rig_presets.yaml)")
    p.add_argument("--namespace", default="/pam")
    p.add_argument("--executor", choices=("events", "single"), default="events")
    p.add_argument("--can-interface", default="inproc",
                   help="CAN interface: inproc (default) or virtual run the fake rig in this "
                        "process; anything else (socketcan, ...) talks to real modules")
    p.add_argument("--can-channel", default="", help="CAN channel (default pam-<namespace>)")
    p.add_argument("--params-file", action="append", default=[],
                   help="extra ROS parameter file applied to every node (repeatable)")
    p.add_argument("--set", action="append", default=[], metavar="NODE.PARAM=VALUE",
                   help="override one node parameter, e.g. afsmc_controller.afsmc.phi=0.02")
    p.add_argument("--out", default=DEFAULT_OUT, help="directory for log.csv and plot.png")
    p.add_argument("--no-plot", action="store_true")
    p.add_argument("--quiet", action="store_true")
    a = p.parse_args(argv)
    if not (math.isfinite(a.duration) and 1.0 <= a.duration <= 3600.0):
        p.error("--duration must be in [1, 3600] s")
    if not (math.isfinite(a.frequency) and 0.0 < a.frequency <= 5.0):
        p.error("--frequency must be in (0, 5] Hz")
    set_params: dict[str, dict[str, Any]] = {}
    for item in a.set:
        key, sep, value = item.partition("=")
        node, dot, param = key.partition(".")
        if not sep or not dot or node not in NODE_CLASSES:
            p.error(f"--set {item!r}: expected NODE.PARAM=VALUE with NODE in "
                    f"{sorted(NODE_CLASSES)}")
        set_params.setdefault(node, {})[param] = yaml.safe_load(value)
    return RunConfig(
        layout=a.layout, duration=a.duration, mode=a.mode, trajectory=a.trajectory,
        frequency=a.frequency, amplitude_deg=a.amplitude_deg, preset=a.preset,
        namespace=a.namespace, executor=a.executor, can_interface=a.can_interface,
        can_channel=a.can_channel, out=a.out, plot=not a.no_plot, quiet=a.quiet,
        params_files=a.params_file, set_params=set_params)


def main(argv: Sequence[str] | None = None) -> int:
    """Console script ``bringup``."""
    cfg = parse_args(argv)
    install_stop_handlers()
    try:
        summary = run(cfg)
    except KeyboardInterrupt:
        print("bringup: interrupted; the valves were set to their safe state", file=sys.stderr)
        return 130
    except (RuntimeError, ValueError) as exc:
        print(f"bringup: {exc}", file=sys.stderr)
        return 1
    print(format_summary(summary))
    return 0


if __name__ == "__main__":
    sys.exit(main())
