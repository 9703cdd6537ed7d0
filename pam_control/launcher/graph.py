"""The joint's graph on a caller-owned context: composed or processes layout.

Layouts
-------
``composed`` (default, the recommended hot path)
    fake_hardware, valve_driver, angle_sensor, reference_generator and afsmc_controller as
    nodes of this one process, on one executor.
``processes``
    The CAN-side nodes (fake rig, valve driver, angle sensor) stay in this process — the fake
    rig's in-process bus only connects buses inside one process — and afsmc_controller and
    reference_generator each run in a process of their own.

With ``--can-interface socketcan --can-channel can0`` (or ``vcan0``) no fake rig is started and
the drivers talk to the real modules.
"""

from __future__ import annotations

import importlib
import os
import signal
import subprocess
import sys
import time
from typing import Any

from pam_control.launcher.config import NODE_CLASSES, RunConfig
from pam_control.launcher.figures import write_outputs
from pam_control.launcher.recorder import MAX_ROWS, Recorder, snapshot, summarize

LIFECYCLE_NODES = ("valve_driver", "angle_sensor")
"""The drivers, valves first: the order of configuration and of the safe state."""
ACTIVATION_ORDER = ("angle_sensor", "valve_driver")
"""The order of activation: the valve driver last, just before the executor spins. Once
active, it must refresh the module's setpoints within the RPDO deadline (100 ms), which it
does only when spun; activated first, the angle sensor's activation kept it from that and
the module fell back (an EMCY and a WARN on every start-up)."""
#: Seconds the graph runs before the reference starts (see Graph.start).
WARM_UP_S = 1.5
#: Set in the children's environment: they die with bringup (see nodes.runtime.run_node).
PARENT_PID_ENV = "PAM_PARENT_PID"


def _import_class(name: str) -> type:
    module, cls = NODE_CLASSES[name]
    return getattr(importlib.import_module(module), cls)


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
    """One executor step; raise ``KeyboardInterrupt("signal N")`` if a stop signal has arrived.

    (The text :func:`pam_control.stopping.stop_signal_of` reads.)
    """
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
                # the controller and the reference generator (trajectories start at the joint)
                and node.count_subscribers("joint_states") >= 2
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
    valves in their safe state and tears everything down (also after a failure). Give each
    graph its own executor: on one that an earlier, closed graph had used, rclpy's
    EventsExecutor has run a timer of that graph's removed and destroyed fake rig
    (``InvalidHandle`` out of ``spin_once``).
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
                    context=context, namespace=cfg.namespace, cli_args=cfg.ros_args(name))
                executor.add_node(self.nodes[name])
            for name in remote:
                module = NODE_CLASSES[name][0]
                self.children[name] = subprocess.Popen(
                    [sys.executable, "-m", module, "--executor", cfg.executor,
                     *cfg.ros_args(name)],
                    start_new_session=True, env={**os.environ, "PYTHONUNBUFFERED": "1",
                                                 PARENT_PID_ENV: str(os.getpid())})
            self.node = rclpy.create_node("bringup_recorder", namespace=cfg.namespace,
                                          context=context)
            executor.add_node(self.node)
        except BaseException:
            self.close()
            raise
        self.recorder: Recorder | None = None
        self.longest_step_s = 0.0
        """Longest single executor step of :meth:`spin_for` [s] (an idle step waits up to 50 ms).

        Far beyond that, a callback of this process blocked: e.g. a publish held by Fast DDS's
        shared-memory transport while a subscriber process is frozen (its port's health check
        waits up to 1 s, measured 1.01 and 2.01 s in a joint_states publish), during which the
        drivers and the fake rig of this process are frozen as well."""

    def start(self, timeout: float = 30.0, max_rows: int = MAX_ROWS) -> None:
        """Activate the drivers, wait for the graph to connect, start the reference.

        ``max_rows`` bounds the recorder (the newest rows are kept).
        """
        for step, order in (("trigger_configure", LIFECYCLE_NODES),
                            ("trigger_activate", ACTIVATION_ORDER)):
            for name in order:
                result = getattr(self.nodes[name], step)()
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
        self.recorder = Recorder(self.node, self.cfg.quiet, max_rows=max_rows)
        if not call_trigger(self.node, self.executor, "reference_generator/start"):
            raise RuntimeError("reference_generator/start failed")
        self.recorder.started = time.monotonic()

    def spin_for(self, duration: float) -> None:
        """Spin the executor for ``duration`` seconds (returns early on shutdown)."""
        now = time.monotonic()
        deadline = now + duration
        while self.context.ok() and now < deadline:
            spin_once(self.executor)
            before, now = now, time.monotonic()
            if now - before > self.longest_step_s:
                self.longest_step_s = now - before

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
    snap: dict[str, Any] = {}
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
        snap = snapshot(graph.recorder, graph.nodes)
        call_trigger(graph.node, executor, "reference_generator/stop", timeout=1.0)
    finally:
        if graph is not None:
            graph.close()
        if executor is not None:
            executor.shutdown()
        rclpy.try_shutdown(context=context)
    summary = summarize(cfg, snap) if snap else {}
    if summary and cfg.out:
        write_outputs(cfg.out, summary, plot=cfg.plot)
    return summary


def _stop_child(child: subprocess.Popen, grace: float = 5.0) -> None:
    if child.poll() is None:
        os.killpg(child.pid, signal.SIGINT)
        try:
            child.wait(timeout=grace)
        except subprocess.TimeoutExpired:
            os.killpg(child.pid, signal.SIGKILL)
            child.wait(timeout=5.0)


