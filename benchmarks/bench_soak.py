"""Soak of the composed layout: protective stops, holds, tracking and memory over a long run.

One process runs the composed graph of :class:`pam_control.launcher.graph.Graph` (fake rig,
drivers, reference, controller, recorder) for ``--duration`` seconds (30 minutes by default,
the soak of issue 12) and, every ``--every`` seconds, records:

* the process's resident memory (``VmRSS`` of ``/proc/self/status``) [MB];
* the controller's counters (protective stops, holds, missed samples, resyncs, implausible
  samples) and the valve driver's (watchdog trips, stops, refused commands);
* the RMSE [deg] of the tracking error over the last window (the loop's error, to its own
  reference), and of the angle to the reference generator's trajectory, with the largest offset
  of the loop's reference from that trajectory (re-entry blends carry it off; the loop's own
  error does not show it).

The recorder keeps the last 60 s of the state stream only (``Graph.start(max_rows=...)``), so
the memory figure is the graph's own, not the recorder filling up. Memory growth is the slope
of a least-squares line through the RSS samples after ``--warm-up`` seconds. A protective stop
leaves its evidence: the recorder's last 60 s in ``<json stem>_stop<N>.npz``. Nothing is
asserted: the script prints what it measured next to the issue's targets (no protective stop,
flat memory) and writes it as JSON.

Usage: ``./run.sh bench soak [--duration 1800] [--every 10] [--mode rh_afsmc]
[--json out/bench_soak.json]`` (run it alone: a second benchmark shares the two cores).
Ctrl-C (or SIGTERM) ends it early: the valves go to their safe state and what was measured
so far is reported and written, marked ``interrupted`` (exit code 130).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

LOOP_COUNTERS = ("protective_stops", "holds", "missed_samples", "resyncs", "implausible",
                 "samples")
VALVE_COUNTERS = ("watchdog_trips", "stops", "refused", "rejected_stale")
WINDOW_ROWS = 200 * 60


def rss_mb() -> float:
    """Resident set size of this process [MB] (``VmRSS``)."""
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024.0
    return math.nan


def _window_errors_deg(recorder, rows_since: int, core) -> tuple[float, float, float]:
    """RMSE of the loop's error, RMSE of the angle to the trajectory, largest reference offset.

    All [deg], over the last ``rows_since`` state rows. The loop's own error is to its
    reference, which a re-entry blends from the joint's motion: a chain of re-entries can carry
    it away from the trajectory while the joint tracks it closely. ``core`` is the reference
    generator's :class:`~pam_control.core.reference_core.ReferenceCore`; its trajectory at each
    sample's stamp is what the loop was asked to follow (nan while it has none).
    """
    from pam_control.core.state_layout import COL
    from pam_control.core.units import DEG_PER_RAD

    rows = list(recorder.rows)[-rows_since:] if rows_since > 0 else []
    if not rows:
        return math.nan, math.nan, math.nan
    r = np.asarray(rows, dtype=float)
    rmse_loop = float(np.sqrt(np.mean(r[:, COL.e] ** 2)) * DEG_PER_RAD)
    if core.trajectory is None:
        return rmse_loop, math.nan, math.nan
    t_rel = (np.round(r[:, COL.t_sample] * 1e9) - core.origin_ns) * 1e-9
    keep = t_rel >= 0.0
    if not keep.any():
        return rmse_loop, math.nan, math.nan
    target = np.asarray(core.trajectory.position(t_rel[keep]), dtype=float)
    y = r[keep, COL.y] * DEG_PER_RAD
    y_ref = r[keep, COL.y_ref] * DEG_PER_RAD
    live = np.isfinite(y_ref)
    offset = float(np.max(np.abs(y_ref[live] - target[live]))) if live.any() else math.nan
    return rmse_loop, float(np.sqrt(np.mean((y - target) ** 2))), offset


def soak(args: argparse.Namespace) -> dict:
    """Run the graph and return the samples and the summary."""
    import rclpy
    from rclpy.context import Context

    from pam_control.launcher.config import RunConfig
    from pam_control.launcher.graph import Graph, call_trigger, install_stop_handlers
    from pam_control.nodes.runtime import make_executor

    install_stop_handlers()
    cfg = RunConfig(layout="composed", duration=args.duration, mode=args.mode,
                    preset=args.preset, namespace="/soak", quiet=True, plot=False, out="")
    context = Context()
    rclpy.init(context=context, args=["bench_soak"])
    executor = make_executor("events", context)
    graph = None
    samples: list[dict] = []
    interrupted = False
    try:
        graph = Graph(cfg, context, executor)
        graph.start(max_rows=WINDOW_ROWS)
        controller, valve = graph.nodes["afsmc_controller"], graph.nodes["valve_driver"]
        generator = graph.nodes["reference_generator"].core
        t0 = time.monotonic()
        next_t = t0
        dumped = 0
        while context.ok() and time.monotonic() - t0 < args.duration:
            next_t += args.every
            try:
                graph.spin_for(max(0.0, next_t - time.monotonic()))
            except KeyboardInterrupt:  # Ctrl-C / SIGTERM: report what was measured so far
                interrupted = True
                break
            loop = controller.counters
            rmse, rmse_traj, ref_offset = _window_errors_deg(
                graph.recorder, int(args.every * 200), generator)
            samples.append({
                "t_s": round(time.monotonic() - t0, 2), "rss_mb": round(rss_mb(), 2),
                "rmse_deg": rmse, "rmse_trajectory_deg": rmse_traj,
                "reference_offset_max_deg": ref_offset,
                **{k: int(loop[k]) for k in LOOP_COUNTERS},
                **{f"valve_{k}": int(getattr(valve, k)) for k in VALVE_COUNTERS},
            })
            if loop["protective_stops"] > dumped:
                dumped = int(loop["protective_stops"])
                _dump_stop(graph, controller, Path(args.json), dumped)
            if not args.quiet:
                s = samples[-1]
                print(f"  t={s['t_s']:7.1f} s  rss={s['rss_mb']:7.1f} MB  "
                      f"rmse={s['rmse_deg']:.3f} deg  stops={s['protective_stops']}  "
                      f"holds={s['holds']}  watchdog={s['valve_watchdog_trips']}", flush=True)
        if not interrupted:
            call_trigger(graph.node, executor, "reference_generator/stop", timeout=1.0)
    finally:
        if graph is not None:
            graph.close()
        executor.shutdown()
        rclpy.try_shutdown(context=context)
    return {"config": {"duration_s": args.duration, "mode": args.mode, "preset": args.preset,
                       "layout": "composed", "every_s": args.every, "warm_up_s": args.warm_up},
            "interrupted": interrupted, "samples": samples,
            "summary": summarize(samples, args.warm_up)}


def _dump_stop(graph, controller, json_path: Path, n: int) -> None:
    """Keep the evidence of protective stop ``n``: the recorder's last 60 s, beside the JSON.

    ``<json stem>_stop<n>.npz`` holds the controller's state rows (``state_layout`` columns),
    the fake rig's true angle and speed ``[t, value]`` and the stop's reason.
    """
    out = json_path.with_name(f"{json_path.stem}_stop{n}.npz")
    out.parent.mkdir(parents=True, exist_ok=True)
    rec = graph.recorder
    np.savez_compressed(out, rows=np.asarray(list(rec.rows), dtype=float),
                        true_theta=np.asarray(list(rec.true_theta), dtype=float),
                        true_omega=np.asarray(list(rec.true_omega), dtype=float),
                        reason=np.array(controller.loop.stop_reason))
    print(f"  protective stop {n}: {controller.loop.stop_reason}; last 60 s in {out}", flush=True)


def summarize(samples: list[dict], warm_up: float) -> dict:
    """Memory slope after warm-up, final counters, the RMSE range of the windows."""
    if not samples:
        return {}
    t = np.array([s["t_s"] for s in samples])
    rss = np.array([s["rss_mb"] for s in samples])
    late = t >= warm_up
    slope = float(np.polyfit(t[late] / 60.0, rss[late], 1)[0]) if late.sum() >= 3 else math.nan
    rmse = np.array([s["rmse_deg"] for s in samples if math.isfinite(s["rmse_deg"])])
    traj = np.array([s["rmse_trajectory_deg"] for s in samples
                     if math.isfinite(s["rmse_trajectory_deg"])])
    offs = np.array([s["reference_offset_max_deg"] for s in samples
                     if math.isfinite(s["reference_offset_max_deg"])])
    last = samples[-1]
    return {
        "duration_s": float(t[-1]), "rss_start_mb": float(rss[late][0]) if late.any() else None,
        "rss_end_mb": float(rss[-1]), "rss_max_mb": float(rss.max()),
        "rss_slope_mb_per_min": slope,
        "rmse_deg_min": float(rmse.min()) if rmse.size else None,
        "rmse_deg_median": float(np.median(rmse)) if rmse.size else None,
        "rmse_deg_max": float(rmse.max()) if rmse.size else None,
        "rmse_trajectory_deg_median": float(np.median(traj)) if traj.size else None,
        "rmse_trajectory_deg_max": float(traj.max()) if traj.size else None,
        "reference_offset_max_deg": float(offs.max()) if offs.size else None,
        **{k: last[k] for k in LOOP_COUNTERS},
        **{f"valve_{k}": last[f"valve_{k}"] for k in VALVE_COUNTERS},
    }


def main() -> int:
    """Console entry: ``./run.sh bench soak``."""
    p = argparse.ArgumentParser(prog="bench soak", description=__doc__.split("\n\n")[0])
    p.add_argument("--duration", type=float, default=1800.0, help="run length [s]")
    p.add_argument("--every", type=float, default=10.0, help="sampling period [s]")
    p.add_argument("--warm-up", type=float, default=120.0,
                   help="seconds before the memory slope is fitted (the recorder's 60 s "
                        "window fills first)")
    p.add_argument("--mode", default="rh_afsmc")
    p.add_argument("--preset", default="paper")
    p.add_argument("--json", default="out/bench_soak.json")
    p.add_argument("--quiet", action="store_true")
    args = p.parse_args()
    if not (args.every > 0 and args.duration >= args.every):
        p.error("--every must be positive and not above --duration")
    result = soak(args)
    s = result["summary"]
    if not s:
        print("bench soak: no samples", file=sys.stderr)
        return 1
    cut = (f" (interrupted: {args.duration:.0f} s asked; the valves were set to their safe "
           "state)") if result["interrupted"] else ""
    print(f"\nsoak: composed layout, {args.mode}, preset {args.preset}, mixed sine 0.5 Hz, "
          f"{s['duration_s']:.0f} s{cut}")
    print(f"  protective stops   {s['protective_stops']}   (target 0)")
    print(f"  holds              {s['holds']}   watchdog trips {s['valve_watchdog_trips']}   "
          f"valve stops {s['valve_stops']}   refused {s['valve_refused']}   "
          f"stale {s['valve_rejected_stale']}")
    print(f"  missed samples     {s['missed_samples']} of {s['samples']}   "
          f"resyncs {s['resyncs']}   implausible {s['implausible']}")
    print(f"  RMSE per {args.every:.0f} s window [deg]  min {_num(s['rmse_deg_min'], '.3f')}  "
          f"median {_num(s['rmse_deg_median'], '.3f')}  max {_num(s['rmse_deg_max'], '.3f')}")
    print(f"  to the trajectory  RMSE per window median "
          f"{_num(s['rmse_trajectory_deg_median'], '.3f')}  max "
          f"{_num(s['rmse_trajectory_deg_max'], '.3f')} deg; the loop's reference at most "
          f"{_num(s['reference_offset_max_deg'], '.2f')} deg off it (re-entry blends)")
    print(f"  RSS [MB]  after warm-up {_num(s['rss_start_mb'], '.1f')}  end "
          f"{s['rss_end_mb']:.1f}  max {s['rss_max_mb']:.1f}  slope "
          f"{_num(s['rss_slope_mb_per_min'], '+.3f')} MB/min (target: flat)")
    if args.json:
        out = Path(args.json)
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(json.dumps(result, indent=1))
        print(f"  JSON: {out}")
    return 130 if result["interrupted"] else 0


def _num(value: float | None, fmt: str) -> str:
    """``value`` formatted, or "n/a" (a soak interrupted before the warm-up ended)."""
    return "n/a" if value is None or not math.isfinite(value) else format(value, fmt)


if __name__ == "__main__":
    sys.exit(main())
