"""Outputs of a graph run: the CSV log, the plot and the printed summary."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from pam_control.core.state_layout import STATE_FIELDS, columns
from pam_control.core.units import DEG_PER_RAD, KPA_PER_PA


def write_outputs(out_dir: str, summary: dict[str, Any], plot: bool = True) -> None:
    """Write ``log.csv`` (and ``plot.png`` if ``plot``) into ``out_dir``; record their paths."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    rows = summary["rows"]
    col = columns(rows)
    t = col["t_sample"] - col["t_sample"][0]
    np.savetxt(out / "log.csv", np.column_stack([t, rows]), delimiter=",",
               header=",".join(["t_s", *STATE_FIELDS]), comments="",
               fmt=["%.6f", "%.6f", "%.9g", "%.9g", "%.9g", "%.9g", "%.9g", "%.6g", "%.6g",
                    "%.0f"])
    summary["csv"] = str(out / "log.csv")
    if not plot:
        return
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(4, 1, sharex=True, figsize=(9, 9))
    axes[0].plot(t, col["y_ref"] * DEG_PER_RAD, "k--", lw=1, label="reference")
    axes[0].plot(t, col["y"] * DEG_PER_RAD, lw=1, label="angle")
    axes[0].set_ylabel("θ [deg]")
    axes[0].legend(loc="upper right")
    axes[1].plot(t, col["e"] * DEG_PER_RAD, lw=0.8)
    axes[1].set_ylabel("error [deg]")
    axes[2].plot(t, col["u"] * KPA_PER_PA, lw=0.8)
    axes[2].set_ylabel("ΔP [kPa]")
    axes[3].plot(t, col["p_hat"] * DEG_PER_RAD, lw=0.8)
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
        f"  chattering of dP {summary['chattering_kpa_per_s']:.1f} kPa/s (mean |dP_k - dP_k-1| "
        f"{summary['mean_du_kpa_per_tick']:.2f} kPa per tick), saturated "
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
