"""The controller's ``~/state`` stream and the fake rig's true angle, and the run summary."""

from __future__ import annotations

import math
import time
from collections import deque
from typing import Any

import numpy as np

from pam_control.core import metrics
from pam_control.core.state_layout import COL, MODE_INDEX_STOPPED, STATE_FIELDS, columns
from pam_control.core.units import DEG_PER_RAD, KPA_PER_PA

MAX_ROWS = 200 * 3600
"""Rows kept (one hour at 200 Hz, ~70 MB); older rows are dropped so memory stays flat."""


class Recorder:
    """Collects the controller's state stream and the fake rig's true angle for the summary.

    Parameters
    ----------
    node : rclpy.node.Node
        The node to subscribe with (bringup's own).
    quiet : bool
        No progress lines.
    max_rows : int
        Rows kept at the most (a bounded buffer: long runs do not grow without bound).
    """

    def __init__(self, node: Any, quiet: bool, max_rows: int = MAX_ROWS) -> None:
        from sensor_msgs.msg import JointState
        from std_msgs.msg import Float64MultiArray

        from pam_control.nodes.qos import QOS_STREAM, steady_timer

        self.rows: deque[tuple[float, ...]] = deque(maxlen=max_rows)
        self.true_theta: deque[tuple[float, float]] = deque(maxlen=max_rows)
        self.true_omega: deque[tuple[float, float]] = deque(maxlen=max_rows)
        self._quiet = quiet
        node.create_subscription(Float64MultiArray, "afsmc_controller/state", self._on_state,
                                 QOS_STREAM)
        node.create_subscription(JointState, "fake_hardware/true_state", self._on_true,
                                 QOS_STREAM)
        self._progress_timer = steady_timer(node, 1.0, self._progress)
        self.started = time.monotonic()

    def _on_state(self, msg: Any) -> None:
        # tuples of floats: the cyclic GC stops tracking them, so long runs do not make every
        # full collection (a pause on the control loop's thread) longer
        self.rows.append(tuple(msg.data[: len(STATE_FIELDS)]))

    def _on_true(self, msg: Any) -> None:
        if msg.position:
            stamp = msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec
            self.true_theta.append((stamp, msg.position[0]))
            if msg.velocity:
                self.true_omega.append((stamp, msg.velocity[0]))

    def _progress(self) -> None:
        if self._quiet or not self.rows:
            return
        recent = list(self.rows)[-200:]
        e_rms = math.sqrt(sum(r[COL.e] ** 2 for r in recent) / len(recent)) * DEG_PER_RAD
        u_max = max(abs(r[COL.u]) for r in recent) * KPA_PER_PA
        lat = metrics.latency_stats(r[COL.latency] * 1e3 for r in recent)
        print(f"  t={time.monotonic() - self.started:5.1f} s  samples={len(self.rows):6d}  "
              f"|e|rms(1 s)={e_rms:6.2f} deg  |dP|max={u_max:6.1f} kPa  "
              f"latency p99={lat['p99']:5.2f} ms", flush=True)

    def array(self) -> np.ndarray:
        """Return the recorded rows as an ``(n, len(STATE_FIELDS))`` array (SI units)."""
        return np.asarray(self.rows, dtype=float).reshape(-1, len(STATE_FIELDS))


def snapshot(recorder: Recorder, nodes: dict[str, Any]) -> dict[str, Any]:
    """Copy what the summary needs, cheaply, while the graph still runs.

    The summary itself (:func:`summarize`) takes tens of milliseconds for a long run: computed
    while the loop runs it would stall the executor past the valve driver's command timeout.
    """
    controller = nodes.get("afsmc_controller")
    valve = nodes.get("valve_driver")
    return {
        "rows": recorder.array(),
        "missed": controller.counters["missed_samples"] if controller is not None else None,
        "valve_latency_ns": valve.latency_samples_ns() if valve is not None else [],
    }


def summarize(cfg: Any, snap: dict[str, Any]) -> dict[str, Any]:
    """Compute the run's metrics (after settling) from a :func:`snapshot`."""
    rows = snap["rows"]
    if rows.shape[0] < 2:
        raise RuntimeError("the controller published no state: nothing to summarise")
    col = columns(rows)
    t = col["t_sample"] - col["t_sample"][0]
    u_kpa = col["u"] * KPA_PER_PA
    stopped = np.flatnonzero(col["mode"] == MODE_INDEX_STOPPED)
    t_stop = float(t[stopped[0]]) if stopped.size else None
    track = metrics.tracking_summary(t, col["e"] * DEG_PER_RAD, u_kpa, 0.005,
                                     frequency=cfg.frequency, t_end=t_stop)
    missed = snap["missed"] if snap["missed"] is not None else metrics.missed_samples(
        col["t_sample"], 0.005)
    latencies = np.asarray(snap["valve_latency_ns"], dtype=float) * 1e-6
    du = np.abs(np.diff(u_kpa[t >= track["t_settle"]]))
    return {
        "layout": cfg.layout, "mode": cfg.mode, "trajectory": cfg.trajectory,
        "frequency_hz": cfg.frequency, "preset": cfg.preset if cfg.fake_rig else "real",
        "duration_s": float(t[-1]), "samples": int(rows.shape[0]),
        "settle_s": track["t_settle"], "rmse_deg": track["rmse"],
        "max_error_deg": track["max_abs"], "chattering_kpa_per_s": track["chattering"],
        "mean_du_kpa_per_tick": float(du.mean()) if du.size else math.nan,
        "saturation_share": metrics.saturation_fraction(u_kpa, -200.0, 200.0),
        "sample_to_valve_ms": metrics.latency_stats(latencies),
        "sample_to_command_ms": metrics.latency_stats(col["latency"] * 1e3),
        "latency_ms_samples": [float(x) for x in latencies],
        "missed_samples": int(missed), "protective_stop_s": t_stop,
        "rows": rows,
    }
