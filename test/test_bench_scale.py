"""The scale benchmark's pure helpers: CPU accounting, aggregation, table, phases."""

from __future__ import annotations

import math
import os
import re
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))

import scale_stats as ss  # noqa: E402

# a real /proc/<pid>/stat line, with a comm that has a space and a ')' in it
STAT = ("4242 (py thon) x) S 1 4242 4242 0 -1 4194560 1234 0 0 0 "
        "731 269 0 0 20 0 3 0 12345 1000000 2000 18446744073709551615 1 1 0 0 0 0 0 "
        "16781312 134234626 0 0 0 17 1 0 0 0 0 0")


def test_proc_stat_parser_counts_fields_after_the_last_paren() -> None:
    # utime 731 + stime 269 ticks at 100 Hz
    assert ss.parse_proc_stat_cpu(STAT, 100) == pytest.approx(10.0)
    assert ss.parse_proc_stat_cpu(STAT, 250) == pytest.approx(4.0)


@pytest.mark.parametrize("text", ["no paren here 1 2 3", "1 (x) S 1 2", ""])
def test_proc_stat_parser_rejects_what_is_not_a_stat_line(text: str) -> None:
    with pytest.raises(ValueError):
        ss.parse_proc_stat_cpu(text, 100)


def test_proc_stat_parser_rejects_non_integer_times() -> None:
    bad = STAT.replace(" 731 269 ", " 7x1 269 ")
    with pytest.raises(ValueError, match="not integers"):
        ss.parse_proc_stat_cpu(bad, 100)


def test_own_process_cpu_is_read_and_grows() -> None:
    before = ss.proc_cpu_seconds()
    x = 0
    for i in range(3_000_000):
        x += i
    after = ss.proc_cpu_seconds()
    assert after >= before >= 0.0
    threads = ss.thread_cpu_seconds()
    assert any(k.startswith(f"{os.getpid()}:") for k in threads)  # the main thread's tid


def test_machine_stat_and_busy_share() -> None:
    text = "cpu  100 5 50 800 45 0 0 0 0 0\ncpu0 50 2 25 400 20 0 0 0 0 0\n"
    busy, total = ss.parse_machine_stat(text)
    assert (busy, total) == (155.0, 1000.0)
    assert ss.busy_share((155.0, 1000.0), (255.0, 1200.0)) == pytest.approx(0.5)
    assert math.isnan(ss.busy_share((1.0, 2.0), (1.0, 2.0)))
    with pytest.raises(ValueError):
        ss.parse_machine_stat("cpu0 1 2 3 4 5\n")


def test_cpu_percent_per_joint() -> None:
    assert ss.cpu_percent_per_joint(3.0, 20.0, 2) == pytest.approx(7.5)
    with pytest.raises(ValueError):
        ss.cpu_percent_per_joint(1.0, 0.0, 1)


def test_aggregate_pools_latencies_and_sums_counts() -> None:
    joints = [
        {"latency_ms": [0.1, 0.2, 0.3], "missed": 1, "protective_stops": 0, "rmse_deg": 0.2},
        {"latency_ms": [0.4, 5.0], "missed": 3, "protective_stops": 1, "rmse_deg": math.nan},
    ]
    row = ss.aggregate(joints, [{"cpu_s": 2.0}, {"cpu_s": 1.0}], wall_s=10.0)
    assert row["joints"] == 2 and row["n"] == 5
    assert row["max"] == 5.0
    assert row["p50"] == pytest.approx(0.3)
    assert row["p99_worst"] > row["p99"] - 1e-12  # the worst joint is the second one
    assert row["missed"] == 4 and row["missed_worst"] == 3
    assert row["protective_stops"] == 1
    assert row["rmse_mean"] == pytest.approx(0.2)  # NaN (bare or stopped) is left out
    assert row["cpu_per_joint_pct"] == pytest.approx(15.0)


def test_table_prints_dashes_for_nan_and_the_failure_reason() -> None:
    rows = [{"kind": "pam", "layout": "one_proc", "joints": 2, "p50": 0.4, "p99": 0.9,
             "p99_worst": 1.0, "max": 3.2, "missed": 0, "cpu_per_joint_pct": 12.5,
             "protective_stops": 0, "rmse_mean": math.nan, "machine_busy_pct": 60.0},
            {"kind": "bare", "layout": "per_joint", "joints": 8, "error": "boom"}]
    lines = ss.format_table(rows).splitlines()
    assert len(lines) == 3
    assert lines[0].split()[:3] == ["graph", "layout", "N"]
    assert "12.5" in lines[1] and "0.900" in lines[1]
    assert lines[1].split()[10:12] == ["-", "-"]  # no pre-stop count, RMSE NaN
    assert "FAILED: boom" in lines[2] and "8" in lines[2]


def test_joint_counts() -> None:
    assert ss.parse_joints("4,1,2,2") == [1, 2, 4]
    with pytest.raises(ValueError):
        ss.parse_joints("0,1")
    with pytest.raises(ValueError):
        ss.parse_joints("a")
    assert ss.doubling(8) == [1, 2, 4, 8]
    assert ss.doubling(6) == [1, 2, 4, 6]
    assert ss.doubling(1) == [1]


def test_failure_reason() -> None:
    ok = {"joints": 2, "wall_s": 10.0, "missed": 39, "protective_stops": 0}
    assert ss.failure_reason(ok) is None  # 39 of 4000 expected < 1 %
    assert "missed" in ss.failure_reason({**ok, "missed": 41})
    assert "protective" in ss.failure_reason({**ok, "protective_stops": 1})
    assert ss.failure_reason({"error": "no READY"}) == "no READY"


def test_notable_lines_are_grouped_by_phase() -> None:
    text = "\n".join(["[WARN] early", "fine", "== mark: window", "[ERROR] during",
                      "== mark: stopping", "Traceback (most recent call last):", "[WARN] a",
                      "[WARN] b"])
    out = ss.notable_lines(text, re.compile("WARN|ERROR|Traceback"), "== mark:", limit=2)
    assert out == {"start": ["[WARN] early"], "window": ["[ERROR] during"],
                   "stopping": ["Traceback (most recent call last):", "[WARN] a",
                                "... 1 more"]}
