"""``experiments``: rerun the paper's Tables 3 and 4 and Fig. 9, offline or through the graph.

Examples
--------
``experiments`` (all scenarios, preset ``paper``, offline, tables on stdout);
``experiments --preset paper,realistic --json results.json --out plots/``;
``experiments --scenarios table4,fig9 --quick``;
``experiments --mode graph --scenarios mixed-0.5`` (real time through the ROS graph).

Exit status: 0 on success (a diverged run is a result, shown in the tables, not an error),
2 on bad arguments, 1 if a worker process was killed, 128 + the signal's number when stopped
by Ctrl-C (130) or SIGTERM (143): the runs in progress end at once (a graph run with the valves
put in their safe state), nothing is written, and no traceback is printed.
"""

from __future__ import annotations

import argparse
import importlib
import json
import os
import signal
import sys
import time
from collections.abc import Callable, Sequence
from concurrent.futures.process import BrokenProcessPool
from typing import Any

from pam_control.experiments import offline, report
from pam_control.experiments.scenarios import (
    CONTROLLERS,
    DT_S,
    DURATION_S,
    LATENCY_S,
    PRESETS,
    SINE_AMPLITUDE_DEG,
    RunSpec,
    make_runs,
    select_scenarios,
)
from pam_control.stopping import stop_raises, stop_signal_of

__all__ = ["QUICK_DURATION_S", "build_parser", "main", "run_graph"]

QUICK_DURATION_S = 25.0
"""Run length with ``--quick`` [s] (leaves 5 s of settled data at 0.1 Hz, 20 s otherwise)."""

GRAPH_MODULE = "pam_control.experiments.graph"
"""Module of graph mode, ``run_spec(spec: RunSpec) -> SimResult`` in real time (imported
lazily, so that offline mode never imports rclpy)."""


def _csv_list(text: str) -> list[str]:
    return [item.strip() for item in text.split(",") if item.strip()]


def build_parser() -> argparse.ArgumentParser:
    """Return the argument parser of the ``experiments`` command."""
    p = argparse.ArgumentParser(
        prog="experiments",
        description="Reproduce the paper's experiments (Tables 3-4, Fig. 9): AFSMC vs SMC.",
    )
    p.add_argument("--mode", choices=("offline", "graph"), default="offline",
                   help="offline: simulated time, no ROS (default); graph: the ROS graph in "
                        "real time, compared with offline")
    p.add_argument("--preset", action="append", default=None, metavar="NAME[,NAME]",
                   help=f"base rig preset(s): {', '.join(PRESETS)} (repeatable or comma "
                        "separated; default paper); loaded cells use <preset>_load")
    p.add_argument("--scenarios", action="append", default=None, metavar="PATTERNS",
                   help="subset: names (sine-0.5, mixed-0.8-load, loadstep-0.5), globs "
                        "(mixed-*), groups (table3, table4, fig9) or all (default)")
    p.add_argument("--controllers", default=",".join(CONTROLLERS),
                   help="comma-separated controllers (default afsmc,smc)")
    p.add_argument("--duration", type=float, default=None,
                   help=f"run length [s] (default {DURATION_S:g}; --quick {QUICK_DURATION_S:g})")
    p.add_argument("--seed", type=int, default=0, help="rig noise seed (default 0)")
    p.add_argument("--amplitude", type=float, default=SINE_AMPLITUDE_DEG,
                   help=f"sine amplitude of Table 3 [deg] (default {SINE_AMPLITUDE_DEG:g})")
    p.add_argument("--latency", type=float, default=LATENCY_S,
                   help=f"offline sample-to-valve latency [s] (default {LATENCY_S:g})")
    p.add_argument("--dt", type=float, default=DT_S, help=f"sample time [s] (default {DT_S:g})")
    p.add_argument("--jobs", type=int, default=1,
                   help="worker processes for offline runs (0: one per CPU; default 1)")
    p.add_argument("--json", metavar="PATH", default=None,
                   help="write machine-readable results (msg_docs/experiments.md); - = stdout")
    p.add_argument("--out", metavar="DIR", default=None,
                   help="write PNG figures (Figs. 5-9 style), per-run CSV and tables.md here")
    p.add_argument("--layout", choices=("composed", "processes"), default="composed",
                   help="graph mode: bringup layout (default composed)")
    p.add_argument("--quick", action="store_true",
                   help=f"short runs ({QUICK_DURATION_S:g} s) for a smoke test")
    return p


def run_graph(
    specs: Sequence[RunSpec], progress: Callable[[offline.RunOutcome], None] | None = None
) -> list[offline.RunOutcome]:
    """Run ``specs`` through the ROS graph in real time.

    :data:`GRAPH_MODULE` records the same signals as
    :func:`pam_control.sim.closed_loop.simulate` from the real graph; the recorded runs are
    evaluated by :func:`pam_control.experiments.offline.evaluate`, so graph and offline
    metrics are computed identically.

    Parameters
    ----------
    specs : sequence of RunSpec
        The runs.
    progress : callable, optional
        Called with each finished outcome.

    Returns
    -------
    list of RunOutcome
        One outcome per spec.
    """
    graph = importlib.import_module(GRAPH_MODULE)
    outcomes = []
    for spec in specs:
        t0 = time.perf_counter()
        result = graph.run_spec(spec)
        metrics, load = offline.evaluate(spec, result)
        out = offline.RunOutcome(spec, metrics, load, result, time.perf_counter() - t0)
        outcomes.append(out)
        if progress is not None:
            progress(out)
    return outcomes


def _progress(stream: Any, done: list[int]) -> Callable[[offline.RunOutcome], None]:
    def show(out: offline.RunOutcome) -> None:
        done[0] += 1
        m = out.metrics
        flag = f"  DIVERGED: {m['divergence_reason']}" if m["diverged"] else ""
        rmse = m["rmse"]
        print(f"  {out.spec.key:34s} RMSE {rmse:8.3f} deg  ({out.wall_time:5.2f} s){flag}",
              file=stream, flush=True)

    return show


def _runs(parser: argparse.ArgumentParser, args: argparse.Namespace
          ) -> tuple[list[RunSpec], dict[str, Any]]:
    """Return the runs the arguments ask for and the settings recorded with the results."""
    presets = [p for raw in (args.preset or ["paper"]) for p in _csv_list(raw)]
    for p in presets:
        if p not in PRESETS:
            parser.error(f"--preset: unknown {p!r} (choose from {', '.join(PRESETS)})")
    duration = args.duration if args.duration is not None else (
        QUICK_DURATION_S if args.quick else DURATION_S)
    try:
        scenarios = select_scenarios(args.scenarios)
        specs = make_runs(scenarios, presets=presets, controllers=_csv_list(args.controllers),
                          amplitude=args.amplitude, duration=duration, dt=args.dt,
                          latency=args.latency, seed=args.seed)
    except ValueError as exc:
        parser.error(str(exc))
    settings = {
        "presets": presets, "scenarios": [s.name for s in scenarios],
        "controllers": _csv_list(args.controllers), "seed": args.seed, "duration_s": duration,
        "dt_s": args.dt, "latency_s": args.latency, "amplitude_deg": args.amplitude,
        "quick": bool(args.quick), "layout": args.layout if args.mode == "graph" else None,
    }
    return specs, settings


def _write(args: argparse.Namespace, text: str, outcomes: list[offline.RunOutcome],
           graph_outcomes: list[offline.RunOutcome] | None, settings: dict[str, Any],
           wall: float) -> None:
    """Figures, CSV and tables under ``--out``; the JSON results to ``--json``."""
    log = sys.stderr
    if args.out:
        paths = report.write_figures(outcomes, args.out)
        paths += report.write_csv(outcomes, args.out)
        if graph_outcomes is not None:
            graph_dir = os.path.join(args.out, "graph")
            paths += report.write_figures(graph_outcomes, graph_dir)
            paths += report.write_csv(graph_outcomes, graph_dir)
        with open(os.path.join(args.out, "tables.md"), "w", encoding="utf-8") as fh:
            fh.write(text)
        print(f"experiments: wrote {len(paths) + 1} files to {args.out}", file=log)
    if args.json:
        doc = report.results_json(outcomes, mode=args.mode, settings=settings, wall_time=wall,
                                  graph=graph_outcomes)
        payload = json.dumps(doc, indent=2, allow_nan=False)
        if args.json == "-":
            print(payload)
        else:
            with open(args.json, "w", encoding="utf-8") as fh:
                fh.write(payload + "\n")
            print(f"experiments: wrote {args.json}", file=log)


def _run_both(args: argparse.Namespace, specs: Sequence[RunSpec], settings: dict[str, Any],
              log: Any, done: list[int]
              ) -> tuple[list[offline.RunOutcome], list[offline.RunOutcome] | None, float]:
    """Run the offline runs, then (graph mode) the same runs through the graph.

    Returns the offline outcomes, the graph outcomes (None offline) and the offline wall
    time [s]; ``done[0]`` counts finished runs.
    """
    print(f"experiments: {len(specs)} offline runs ({', '.join(settings['presets'])}, "
          f"{settings['duration_s']:g} s each, seed {args.seed})", file=log, flush=True)
    t0 = time.perf_counter()
    outcomes = offline.run_all(
        specs, jobs=args.jobs, keep_signals=args.out is not None, progress=_progress(log, done))
    wall = time.perf_counter() - t0
    if args.mode != "graph":
        return outcomes, None, wall
    from pam_control.launcher.graph import install_stop_handlers

    importlib.import_module(GRAPH_MODULE).LAYOUT = args.layout
    install_stop_handlers()  # from here a signal is acted on between two executor steps
    print(f"experiments: {len(specs)} runs through the ROS graph (real time)", file=log)
    return outcomes, run_graph(specs, progress=_progress(log, done)), wall


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``experiments`` console script.

    Parameters
    ----------
    argv : sequence of str, optional
        Arguments (default ``sys.argv[1:]``).

    Returns
    -------
    int
        Exit status (0 ok, 1 a worker killed, 2 bad arguments, 128 + N stopped by signal N).
    """
    parser = build_parser()
    args = parser.parse_args(argv)
    specs, settings = _runs(parser, args)
    log = sys.stderr
    done = [0]
    total = len(specs) * (2 if args.mode == "graph" else 1)
    try:
        with stop_raises():
            outcomes, graph_outcomes, wall = _run_both(args, specs, settings, log, done)
    except KeyboardInterrupt as exc:
        signum = stop_signal_of(exc)
        print(f"experiments: stopped by {signal.Signals(signum).name} after {done[0]} of "
              f"{total} runs; nothing written", file=log)
        return 128 + signum
    except BrokenProcessPool as exc:
        print(f"experiments: a worker process ended abruptly after {done[0]} of {total} runs "
              f"({exc}); nothing written", file=log)
        return 1
    text = report.format_report(outcomes, wall_time=wall)
    if graph_outcomes is not None:
        text += "\nGraph mode (real time) against offline:\n\n"
        text += report.format_graph_ratios(graph_outcomes, outcomes) + "\n"
    if args.json != "-":
        print(text)
    _write(args, text, outcomes, graph_outcomes, settings, wall)
    return 0


if __name__ == "__main__":
    sys.exit(main())
