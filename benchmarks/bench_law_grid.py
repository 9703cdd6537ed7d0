"""Pre-registered offline grid of issue 10: the receding-horizon law against the others.

Grid (fixed before any result was seen; see ``msg_docs/control_law.md`` §11):

* rig: the ``paper`` preset (Table 1 plant, 0.05 deg angle noise) with regulator lag
  10 / 40 / 80 ms × dead time 0 / 20 / 40 ms × plant gain 0.6 / 1 / 1.4 (the muscle force
  gain ``f1`` scaled so that Eq. 8's ``c1`` scales by the factor; ``c2``, ``c3`` unchanged),
  plus the ``paper`` cells themselves (lag 0, dead time 0, gain 1);
* load: none (Table 3/4 references), 5 kg for the whole run (Table 3/4 references), load step
  (Fig. 9: mixed sine 0.5 Hz, 5 kg attached at mid-run);
* references: Table 3 sines 0.1 / 0.5 / 1.0 Hz (20 deg), Table 4 mixed sines 0.1 / 0.5 /
  0.8 Hz; seeds 0, 1, 2; 45 s; latency 0.5 ms (``experiments.scenarios``).

Controllers: ``afsmc_prev`` (the paper's law, Eq. 21 on W(s_k-1)), ``smc``, ``afsmc_dc`` /
``smc_dc`` (Smith predictor) and ``rh_afsmc`` / ``rh_smc`` (this issue). The delay-aware
ones get the rig's true timing, as an identified file would give it: dead time = regulator
dead time + loop latency, lag = regulator lag.

Per run: divergence, saturation share, mean |ΔP_k − ΔP_{k−1}| [kPa/tick], chattering
[kPa/s], RMSE [deg] (after T_settle = max(5 s, 2/f); for the load step, over the whole
settled run). Targets per cell (mean over seeds, paired where compared):

1. no divergence, saturation ≤ 1 %  (rh_afsmc and rh_smc);
2. mean |ΔP_k − ΔP_{k−1}| ≤ 2 kPa/tick  (both);
3. RMSE(rh_afsmc) ≤ RMSE(afsmc_prev) on the ``paper`` cells, ≤ RMSE(afsmc_dc) elsewhere
   (paired mean difference ≤ 0; a diverged reference counts as beaten);
4. with 5 kg or the load step: RMSE(rh_afsmc) < RMSE(rh_smc) (paired mean).

Run: ``./run.sh python benchmarks/bench_law_grid.py [--quick] [--jobs 1] [--out out/law_grid]``.
Writes ``<out>.json`` (every run) and ``<out>.md`` (table + target counts) and prints them.
"""

from __future__ import annotations

import argparse
import dataclasses
import itertools
import json
import math
import os
import sys
import time
from typing import Any

import numpy as np

from pam_control.core import metrics
from pam_control.core.controllers import make_afsmc, make_smc
from pam_control.core.delay_comp import make_afsmc_dc, make_smc_dc
from pam_control.core.rh_smc import make_rh_afsmc, make_rh_smc
from pam_control.core.trajectories import make_trajectory
from pam_control.experiments.offline import map_in_processes
from pam_control.experiments.scenarios import LATENCY_S, SINE_AMPLITUDE_DEG
from pam_control.rig.physics import RigModel
from pam_control.rig.presets import load_preset
from pam_control.sim.closed_loop import LoadStep, simulate

LAGS_S = (0.010, 0.040, 0.080)
DEAD_TIMES_S = (0.0, 0.020, 0.040)
GAINS = (0.6, 1.0, 1.4)
LOADS = ("none", "5kg", "step")
REFS = (("sine", 0.1), ("sine", 0.5), ("sine", 1.0),
        ("mixed_sine", 0.1), ("mixed_sine", 0.5), ("mixed_sine", 0.8))
SEEDS = (0, 1, 2)
DURATION_S = 45.0
LOAD_KG = 5.0
CONTROLLERS = ("afsmc_prev", "smc", "afsmc_dc", "smc_dc", "rh_afsmc", "rh_smc")
MAX_DDP_KPA = 2.0
MAX_SAT = 0.01


@dataclasses.dataclass(frozen=True)
class Cell:
    """One rig/load/reference condition (seeds and controllers vary inside)."""

    lag: float
    dead: float
    gain: float
    load: str
    kind: str
    freq: float

    @property
    def paper(self) -> bool:
        """Whether this is a ``paper``-rig cell (no lag, no dead time, gain 1)."""
        return self.lag == 0.0 and self.dead == 0.0 and self.gain == 1.0

    @property
    def label(self) -> str:
        """Short cell name."""
        ref = f"{'sine' if self.kind == 'sine' else 'mixed'}-{self.freq:g}"
        return (f"lag{self.lag * 1e3:.0f}/dt{self.dead * 1e3:.0f}/g{self.gain:g}/"
                f"{self.load}/{ref}")


def cells(quick: bool) -> list[Cell]:
    """Return the pre-registered cells (``quick``: a development subset)."""
    out: list[Cell] = []
    if quick:
        rigs = [(0.0, 0.0, 1.0), (0.010, 0.0, 1.0), (0.080, 0.040, 1.0), (0.040, 0.020, 0.6),
                (0.080, 0.040, 1.4), (0.010, 0.040, 1.4)]
        refs = (("sine", 1.0), ("mixed_sine", 0.5))
    else:
        rigs = [(0.0, 0.0, 1.0), *itertools.product(LAGS_S, DEAD_TIMES_S, GAINS)]
        refs = REFS
    for lag, dead, gain in rigs:
        for load in LOADS:
            for kind, f in (refs if load != "step" else (("mixed_sine", 0.5),)):
                out.append(Cell(lag, dead, gain, load, kind, f))
    return out


def rig_params(cell: Cell) -> Any:
    """``paper`` preset with the cell's regulator timing, gain and load."""
    p = load_preset("paper")
    # c1 ∝ (f1 − k1 x0): scale that difference by the gain factor.
    f1 = p.k1 * p.x0 + cell.gain * (p.f1 - p.k1 * p.x0)
    return p.replace(valve_tau=cell.lag, valve_dead_time=cell.dead, f1=f1,
                     load_mass=LOAD_KG if cell.load == "5kg" else 0.0)


def build(name: str, cell: Cell) -> Any:
    """Build controller ``name``; delay-aware ones get the true timing (+ the loop latency)."""
    timing = {"dead_time": cell.dead + LATENCY_S, "lag_tau": cell.lag}
    if name == "afsmc_prev":
        return make_afsmc(update_weights="previous")
    if name == "smc":
        return make_smc()
    if name == "afsmc_dc":
        return make_afsmc_dc(**timing)
    if name == "smc_dc":
        return make_smc_dc(**timing)
    if name == "rh_afsmc":
        return make_rh_afsmc(**timing)
    if name == "rh_smc":
        return make_rh_smc(**timing)
    raise ValueError(f"controller: unknown {name!r}")


def run_one(args: tuple[Cell, str, int, float]) -> dict[str, Any]:
    """Simulate one (cell, controller, seed) and return its metrics."""
    cell, name, seed, duration = args
    rig = RigModel(rig_params(cell), seed=seed)
    traj = (make_trajectory("sine", amplitude=SINE_AMPLITUDE_DEG, frequency=cell.freq)
            if cell.kind == "sine" else make_trajectory("mixed_sine", frequency=cell.freq))
    load = LoadStep(duration / 2.0, LOAD_KG) if cell.load == "step" else None
    res = simulate(build(name, cell), rig, traj, duration, latency=LATENCY_S, load_step=load)
    # T_settle = max(5 s, 2/f); capped at half the run for shortened (non-registered) runs
    t_settle = min(metrics.settle_time(cell.freq), duration / 2.0)
    if cell.load == "step":
        t_settle = min(t_settle, duration / 4.0)
    mask = metrics.settled_mask(res.t, t_settle)
    u = res.u
    du = np.abs(np.diff(u))
    du = du[mask[1:] & mask[:-1]] if u.size > 1 else du
    return {
        "cell": dataclasses.asdict(cell), "label": cell.label, "controller": name, "seed": seed,
        "diverged": bool(res.diverged), "reason": res.divergence_reason,
        "rmse": float(metrics.rmse(res.e, mask)) if mask.any() else math.nan,
        "saturation": float(metrics.saturation_fraction(u, res.u_min, res.u_max, mask)),
        "ddp": float(np.mean(du)) if du.size else math.nan,
        "chattering": float(np.mean(du) / res.dt) if du.size else math.nan,
    }


def _mean(rows: list[dict[str, Any]], key: str) -> float:
    vals = [r[key] for r in rows]
    return float(np.mean(vals)) if vals else math.nan


def assess(runs: list[dict[str, Any]]) -> tuple[list[dict[str, Any]], dict[str, list[int]]]:
    """Per-cell summary and target pass/fail counts ``{target: [passed, total]}``."""
    by: dict[tuple[str, str], list[dict[str, Any]]] = {}
    for r in runs:
        by.setdefault((r["label"], r["controller"]), []).append(r)
    labels = list(dict.fromkeys(r["label"] for r in runs))
    cell_of = {r["label"]: r["cell"] for r in runs}
    counts: dict[str, list[int]] = {k: [0, 0] for k in
                                    ("stable+sat<=1%", "dP<=2kPa/tick", "rmse<=ref",
                                     "adaptive<non-adaptive")}
    rows = []
    for lab in labels:
        cell = cell_of[lab]
        row: dict[str, Any] = {"label": lab}
        for name in CONTROLLERS:
            rs = sorted(by.get((lab, name), []), key=lambda r: r["seed"])
            if not rs:
                continue
            row[name] = {
                "rmse": _mean(rs, "rmse"), "ddp": _mean(rs, "ddp"), "sat": _mean(rs, "saturation"),
                "chat": _mean(rs, "chattering"), "div": sum(r["diverged"] for r in rs),
                "rmse_seeds": [r["rmse"] for r in rs], "div_seeds": [r["diverged"] for r in rs],
            }
        checks: dict[str, bool] = {}
        mine = [row[n] for n in ("rh_afsmc", "rh_smc") if n in row]
        if mine:
            checks["stable+sat<=1%"] = all(m["div"] == 0 and m["sat"] <= MAX_SAT for m in mine)
            checks["dP<=2kPa/tick"] = all(m["ddp"] <= MAX_DDP_KPA for m in mine)
        paper = cell["lag"] == 0.0 and cell["dead"] == 0.0 and cell["gain"] == 1.0
        ref = "afsmc_prev" if paper else "afsmc_dc"
        if "rh_afsmc" in row and ref in row:
            a, b = row["rh_afsmc"], row[ref]
            diffs = [x - (y if not dv else math.inf) for x, y, dv in
                     zip(a["rmse_seeds"], b["rmse_seeds"], b["div_seeds"], strict=True)]
            checks["rmse<=ref"] = a["div"] == 0 and float(np.mean(diffs)) <= 0.0
            row["ref"] = ref
        if cell["load"] != "none" and "rh_afsmc" in row and "rh_smc" in row:
            diffs = [x - y for x, y in zip(row["rh_afsmc"]["rmse_seeds"],
                                           row["rh_smc"]["rmse_seeds"], strict=True)]
            checks["adaptive<non-adaptive"] = float(np.mean(diffs)) < 0.0
        for k, ok in checks.items():
            counts[k][1] += 1
            counts[k][0] += int(ok)
        row["checks"] = checks
        rows.append(row)
    return rows, counts


def render(rows: list[dict[str, Any]], counts: dict[str, list[int]], header: str) -> str:
    """Markdown table: per cell and controller RMSE [deg] / dP [kPa/tick] / sat % / div."""
    names = [n for n in CONTROLLERS if any(n in r for r in rows)]
    lines = [header, "", "Per cell (mean over seeds): RMSE deg | mean |dP_k-dP_k-1| kPa/tick | "
             "saturation % | diverged seeds. Chattering kPa/s = dP/tick / 0.005.", ""]
    lines.append("| cell | " + " | ".join(names) + " | failed targets |")
    lines.append("|---|" + "---|" * (len(names) + 1))
    for r in rows:
        cells_txt = []
        for n in names:
            if n not in r:
                cells_txt.append("")
                continue
            m = r[n]
            div = f" D{m['div']}" if m["div"] else ""
            cells_txt.append(f"{m['rmse']:.2f} / {m['ddp']:.1f} / {100 * m['sat']:.1f}{div}")
        fails = ", ".join(k for k, ok in r["checks"].items() if not ok) or "-"
        lines.append(f"| {r['label']} | " + " | ".join(cells_txt) + f" | {fails} |")
    lines += ["", "Targets passed (cells):"]
    for k, (ok, tot) in counts.items():
        lines.append(f"* {k}: {ok}/{tot}")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="development subset (6 rigs, 2 refs)")
    ap.add_argument("--jobs", type=int, default=1, help="worker processes (default 1)")
    ap.add_argument("--seeds", type=int, default=None, help="number of seeds (default 3; quick 1)")
    ap.add_argument("--duration", type=float, default=None,
                    help=f"seconds per run (default {DURATION_S:g}; quick 20)")
    ap.add_argument("--controllers", default=",".join(CONTROLLERS))
    ap.add_argument("--out", default=None, help="output stem (default out/law_grid[_quick])")
    a = ap.parse_args(argv)
    if a.jobs < 1:
        ap.error("--jobs must be >= 1")
    names = [n.strip() for n in a.controllers.split(",") if n.strip()]
    for n in names:
        if n not in CONTROLLERS:
            ap.error(f"--controllers: unknown {n!r} (allowed {', '.join(CONTROLLERS)})")
    seeds = SEEDS[: a.seeds if a.seeds else (1 if a.quick else len(SEEDS))]
    duration = a.duration or (20.0 if a.quick else DURATION_S)
    grid = cells(a.quick)
    tasks = [(c, n, s, duration) for c in grid for n in names for s in seeds]
    stem = a.out or os.path.join("out", "law_grid_quick" if a.quick else "law_grid")
    os.makedirs(os.path.dirname(stem) or ".", exist_ok=True)
    print(f"{len(grid)} cells x {len(names)} controllers x {len(seeds)} seeds = {len(tasks)} "
          f"runs of {duration:g} s, jobs={a.jobs}", flush=True)
    t0 = time.perf_counter()
    runs: list[dict[str, Any]] = []
    if a.jobs == 1:
        for i, t in enumerate(tasks):
            runs.append(run_one(t))
            if (i + 1) % 200 == 0:
                print(f"  {i + 1}/{len(tasks)} runs, {time.perf_counter() - t0:.0f} s", flush=True)
    else:
        runs = list(map_in_processes(run_one, tasks, a.jobs, chunksize=8))
    wall = time.perf_counter() - t0
    rows, counts = assess(runs)
    header = (f"# Law grid ({'quick' if a.quick else 'full'}): {len(grid)} cells, seeds "
              f"{list(seeds)}, {duration:g} s per run, {len(tasks)} runs in {wall:.0f} s")
    text = render(rows, counts, header)
    print(text)
    with open(stem + ".md", "w", encoding="utf-8") as fh:
        fh.write(text + "\n")
    with open(stem + ".json", "w", encoding="utf-8") as fh:
        json.dump({"duration": duration, "seeds": list(seeds), "wall_s": wall, "runs": runs,
                   "counts": counts}, fh, indent=1, default=lambda x: None)
    print(f"wrote {stem}.md and {stem}.json")
    return 0


if __name__ == "__main__":
    import stop_cleanly

    sys.exit(stop_cleanly.run("bench_law_grid", main))
