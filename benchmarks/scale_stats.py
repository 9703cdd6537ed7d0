"""Pure helpers of the scale benchmark and the profile: CPU accounting, aggregation, tables.

No rclpy here (unit-tested in ``test/test_bench_scale.py``).

CPU time of a process or thread comes from Linux ``/proc/<pid>/stat`` (``utime`` and
``stime``, fields 14 and 15, in clock ticks of ``sysconf(SC_CLK_TCK)``) or from
``getrusage``; the machine's busy share from the first line of ``/proc/stat``.
"""

from __future__ import annotations

import math
import os
from collections.abc import Iterable, Mapping, Sequence
from typing import Any

import numpy as np

PERIOD_S = 0.005
"""The loop's sample time T [s] (200 Hz)."""


def parse_proc_stat_cpu(text: str, clk_tck: float) -> float:
    """Return ``utime + stime`` [s] from the text of ``/proc/<pid>[/task/<tid>]/stat``.

    The second field (``comm``) is in parentheses and may itself contain spaces and
    parentheses, so the fields are counted after the *last* ``)``: ``utime`` and ``stime``
    are fields 14 and 15 of the line (``state`` is field 3).

    Raises
    ------
    ValueError
        The text is not a ``stat`` line (no ``)``, too few fields, non-integer times).
    """
    end = text.rfind(")")
    if end < 0:
        raise ValueError("not a /proc stat line: no ')' closing the comm field")
    rest = text[end + 1:].split()
    # rest[0] is field 3 (state): utime (14) and stime (15) are rest[11] and rest[12]
    if len(rest) < 13:
        raise ValueError(f"not a /proc stat line: {len(rest) + 2} fields, need at least 15")
    try:
        utime, stime = int(rest[11]), int(rest[12])
    except ValueError:
        raise ValueError(f"utime/stime are not integers: {rest[11]!r} {rest[12]!r}") from None
    if clk_tck <= 0:
        raise ValueError(f"clk_tck must be > 0, got {clk_tck}")
    return (utime + stime) / clk_tck


def proc_cpu_seconds(pid: int | str = "self", tid: int | None = None) -> float:
    """CPU time [s] (user + system) of process ``pid`` (all its threads) or of thread ``tid``."""
    path = f"/proc/{pid}/stat" if tid is None else f"/proc/{pid}/task/{tid}/stat"
    with open(path) as f:
        return parse_proc_stat_cpu(f.read(), os.sysconf("SC_CLK_TCK"))


def thread_cpu_seconds(pid: int | str = "self") -> dict[str, float]:
    """CPU time [s] of every thread of ``pid``, keyed ``"<tid>:<comm>"``."""
    out: dict[str, float] = {}
    base = f"/proc/{pid}/task"
    tck = os.sysconf("SC_CLK_TCK")
    for tid in os.listdir(base):
        try:
            with open(f"{base}/{tid}/stat") as f:
                text = f.read()
            with open(f"{base}/{tid}/comm") as f:
                comm = f.read().strip()
        except OSError:  # the thread ended meanwhile
            continue
        out[f"{tid}:{comm}"] = parse_proc_stat_cpu(text, tck)
    return out


def parse_machine_stat(text: str) -> tuple[float, float]:
    """Return ``(busy, total)`` jiffies of all CPUs from the text of ``/proc/stat``.

    ``busy`` is everything but ``idle`` and ``iowait`` (fields 4 and 5 of the ``cpu`` line);
    ``guest`` time is already counted in ``user`` and is not added twice.
    """
    for line in text.splitlines():
        parts = line.split()
        if parts and parts[0] == "cpu":
            values = [int(v) for v in parts[1:9]]  # user nice system idle iowait irq softirq steal
            if len(values) < 5:
                raise ValueError("the cpu line of /proc/stat has fewer than 5 fields")
            total = float(sum(values))
            return total - values[3] - values[4], total
    raise ValueError("no aggregate 'cpu' line in /proc/stat")


def machine_stat() -> tuple[float, float]:
    """``(busy, total)`` jiffies of the machine now (see :func:`parse_machine_stat`)."""
    with open("/proc/stat") as f:
        return parse_machine_stat(f.read())


def busy_share(before: tuple[float, float], after: tuple[float, float]) -> float:
    """Share of all CPUs busy between two :func:`machine_stat` readings (0..1; NaN if none)."""
    d_total = after[1] - before[1]
    return (after[0] - before[0]) / d_total if d_total > 0 else math.nan


def cpu_percent_per_joint(cpu_s: float, wall_s: float, joints: int) -> float:
    """CPU per joint in % of one core: ``100 * cpu_s / (wall_s * joints)``."""
    if wall_s <= 0 or joints <= 0:
        raise ValueError(f"wall_s and joints must be > 0, got {wall_s}, {joints}")
    return 100.0 * cpu_s / (wall_s * joints)


def aggregate(joints: Sequence[Mapping[str, Any]], workers: Sequence[Mapping[str, Any]],
              wall_s: float) -> dict[str, Any]:
    """Combine per-joint and per-worker results of one case into one table row.

    Parameters
    ----------
    joints
        One mapping per joint: ``latency_ms`` (list of sample->valve latencies), ``missed``,
        ``protective_stops``, ``rmse_deg`` (NaN for the bare relay), ``samples``.
    workers
        One mapping per process: ``cpu_s`` (CPU time over the measured window).
    wall_s
        Length of the measured window [s].

    Returns
    -------
    dict
        ``joints``, latency ``p50``/``p99``/``max`` [ms] of all joints' samples pooled,
        ``p99_worst`` (the worst joint's p99), ``missed`` (sum), ``missed_worst``,
        ``protective_stops`` (sum), ``rmse_mean``/``rmse_max`` [deg], ``cpu_per_joint_pct``.
    """
    pooled = [x for j in joints for x in j["latency_ms"]]
    per_p99 = [_pct(j["latency_ms"], 99.0) for j in joints]
    rmse = [j["rmse_deg"] for j in joints if math.isfinite(j.get("rmse_deg", math.nan))]
    cpu = sum(w["cpu_s"] for w in workers)
    return {
        "joints": len(joints),
        "n": len(pooled),
        "p50": _pct(pooled, 50.0), "p99": _pct(pooled, 99.0),
        "max": float(max(pooled)) if pooled else math.nan,
        "p99_worst": max(per_p99) if per_p99 else math.nan,
        "missed": int(sum(j["missed"] for j in joints)),
        "missed_worst": int(max((j["missed"] for j in joints), default=0)),
        "protective_stops": int(sum(j["protective_stops"] for j in joints)),
        "rmse_mean": float(np.mean(rmse)) if rmse else math.nan,
        "rmse_max": float(np.max(rmse)) if rmse else math.nan,
        "cpu_per_joint_pct": cpu_percent_per_joint(cpu, wall_s, len(joints)) if joints
        else math.nan,
    }


def _pct(values: Sequence[float], q: float) -> float:
    return float(np.percentile(values, q)) if len(values) else math.nan


COLUMNS: tuple[tuple[str, str, str], ...] = (
    ("kind", "graph", "{:>5s}"),
    ("layout", "layout", "{:>9s}"),
    ("joints", "N", "{:>2d}"),
    ("p50", "p50 ms", "{:6.3f}"),
    ("p99", "p99 ms", "{:6.3f}"),
    ("p99_worst", "p99 worst", "{:9.3f}"),
    ("max", "max ms", "{:7.2f}"),
    ("missed", "missed", "{:6d}"),
    ("cpu_per_joint_pct", "CPU/joint %", "{:11.1f}"),
    ("protective_stops", "stops", "{:5d}"),
    ("stopped_at_start", "pre", "{:3d}"),
    ("rmse_mean", "RMSE deg", "{:8.3f}"),
    ("machine_busy_pct", "machine %", "{:9.0f}"),
)
"""Table columns: key, header, format (numbers right-aligned; NaN prints as ``-``)."""


def format_table(rows: Iterable[Mapping[str, Any]]) -> str:
    """Return the scale table: one line per case, ``-`` for a missing or NaN value.

    A row with ``error`` set prints the error after the first columns instead of numbers.
    """
    widths = [max(len(h), len(fmt.format(0 if "d}" in fmt else 0.0 if "f}" in fmt else "")))
              for _, h, fmt in COLUMNS]
    lines = ["  ".join(h.rjust(w) for (_, h, _), w in zip(COLUMNS, widths, strict=True))]
    for row in rows:
        cells = []
        for (key, _, fmt), w in zip(COLUMNS, widths, strict=True):
            value = row.get(key)
            if row.get("error") and key not in ("kind", "layout", "joints"):
                cells.append(f"FAILED: {row['error']}")
                break
            if value is None or isinstance(value, float) and not math.isfinite(value):
                cells.append("-".rjust(w))
            else:
                cells.append(fmt.format(value).rjust(w))
        lines.append("  ".join(cells))
    return "\n".join(lines)


def parse_joints(text: str) -> list[int]:
    """Parse ``--joints 1,2,4,8`` into sorted distinct positive counts."""
    try:
        values = sorted({int(v) for v in text.split(",") if v.strip()})
    except ValueError:
        raise ValueError(f"--joints must be comma-separated integers, got {text!r}") from None
    if not values or values[0] < 1:
        raise ValueError(f"--joints needs counts >= 1, got {text!r}")
    return values


def doubling(max_joints: int) -> list[int]:
    """``1, 2, 4, …`` up to and including ``max_joints`` (which is appended if not a power)."""
    if max_joints < 1:
        raise ValueError(f"max_joints must be >= 1, got {max_joints}")
    out, n = [], 1
    while n <= max_joints:
        out.append(n)
        n *= 2
    if out[-1] != max_joints:
        out.append(max_joints)
    return out


def failure_reason(row: Mapping[str, Any], missed_share_limit: float = 0.01) -> str | None:
    """Why a case counts as failed (ends the doubling), or None.

    Failed: it did not run (``error``), a joint latched a protective stop, or more than
    ``missed_share_limit`` of the expected samples were missed (the loop no longer keeps
    200 Hz). Latency above the target is reported, not a failure.
    """
    if row.get("error"):
        return str(row["error"])
    if row.get("protective_stops", 0) > 0:
        return f"{row['protective_stops']} protective stop(s)"
    expected = row.get("wall_s", 0.0) / PERIOD_S * row.get("joints", 0)
    if expected > 0 and row.get("missed", 0) > missed_share_limit * expected:
        return (f"{row['missed']} missed samples (> {100 * missed_share_limit:g} % of "
                f"{expected:.0f})")
    return None


def notable_lines(text: str, pattern: Any, mark: str, limit: int = 8) -> dict[str, list[str]]:
    """Group the lines of a log that match ``pattern`` by phase.

    A line starting with ``mark`` begins a new phase named by the rest of that line (the
    text before the first mark is phase ``start``). Each phase keeps at most ``limit``
    lines, followed by ``"... K more"``; phases without a match are left out.
    """
    phases: dict[str, list[str]] = {}
    phase = "start"
    for line in text.splitlines():
        if line.startswith(mark):
            phase = line[len(mark):].strip() or "?"
            continue
        if pattern.search(line):
            phases.setdefault(phase, []).append(line)
    out = {}
    for name, hits in phases.items():
        out[name] = hits[:limit] + ([f"... {len(hits) - limit} more"] if len(hits) > limit
                                    else [])
    return out
