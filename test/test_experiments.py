"""The paper's experiments offline: matrix, ordering found by the full run, JSON, determinism."""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from pam_test_utils import NodeProcess, wait_until

from pam_control.experiments import cli, report
from pam_control.experiments.offline import run_all, run_spec
from pam_control.experiments.scenarios import (
    PAPER_TABLE3,
    PAPER_TABLE4,
    RunSpec,
    make_runs,
    paper_scenarios,
    select_scenarios,
)

SHORT = 15.0  # s: 10 s of settled data at 0.5 Hz (T_settle = 5 s)


def _spec(name: str, controller: str, preset: str = "paper", **kw) -> RunSpec:
    (scenario,) = select_scenarios(name)
    return RunSpec(scenario, controller, preset, duration=kw.pop("duration", SHORT), **kw)


def test_matrix_is_the_papers() -> None:
    scen = paper_scenarios()
    assert len(scen) == 13
    t3 = [(s.frequency, s.load) for s in scen if s.table == "3"]
    t4 = [(s.frequency, s.load) for s in scen if s.table == "4"]
    assert sorted(t3) == sorted(PAPER_TABLE3) and sorted(t4) == sorted(PAPER_TABLE4)
    (fig9,) = [s for s in scen if s.table == "fig9"]
    assert fig9.kind == "mixed_sine" and fig9.frequency == 0.5 and fig9.load_step_time == 22.5
    assert all(s.paper_rmse is not None for s in scen if s.table in ("3", "4"))
    assert PAPER_TABLE3[(0.5, True)] == {"afsmc": 2.68, "smc": 4.21}  # the paper's abstract
    sine = [s for s in scen if s.kind == "sine"][0]
    assert sine.trajectory()(1 / (4 * sine.frequency)) == pytest.approx(20.0)
    assert sine.rig_preset("realistic") == "realistic"
    assert select_scenarios("sine-0.1-load")[0].rig_preset("paper") == "paper_load"


def test_scenario_selection() -> None:
    assert len(select_scenarios(None)) == 13 and len(select_scenarios("all")) == 13
    assert [s.name for s in select_scenarios("table3")][:3] == ["sine-0.1", "sine-0.5", "sine-1"]
    assert len(select_scenarios(["table4", "fig9"])) == 7
    assert [s.name for s in select_scenarios("mixed-*-load")] == [
        "mixed-0.1-load", "mixed-0.5-load", "mixed-0.8-load",
    ]
    assert [s.name for s in select_scenarios("loadstep-0.5,sine-1")] == ["sine-1", "loadstep-0.5"]
    with pytest.raises(ValueError, match="^scenarios: 'sine-7'"):
        select_scenarios("sine-7")


def test_make_runs_validation() -> None:
    specs = make_runs(select_scenarios("table3"), presets=["paper", "realistic"])
    assert len(specs) == 6 * 2 * 2 and specs[0].key == "paper/sine-0.1/afsmc"
    assert len({s.key for s in specs}) == len(specs)
    with pytest.raises(ValueError, match="^controllers:"):
        make_runs(select_scenarios("fig9"), controllers=["lqr"])
    with pytest.raises(ValueError, match="^duration:"):
        make_runs(select_scenarios("fig9"), duration=0.0)


def test_same_seed_gives_identical_numbers() -> None:
    a = run_spec(_spec("mixed-0.5-load", "afsmc", duration=6.0, seed=4))
    b = run_spec(_spec("mixed-0.5-load", "afsmc", duration=6.0, seed=4))
    c = run_spec(_spec("mixed-0.5-load", "afsmc", duration=6.0, seed=5))
    assert a.result is not None and b.result is not None and c.result is not None
    np.testing.assert_array_equal(a.result.as_array(), b.result.as_array())
    assert a.metrics == b.metrics
    assert a.metrics["rmse"] != c.metrics["rmse"]


def test_parallel_runs_give_the_same_numbers() -> None:
    specs = make_runs(select_scenarios("sine-1"), duration=6.0, seed=2)
    serial = run_all(specs, keep_signals=False)
    parallel = run_all(specs, jobs=2, keep_signals=False)
    assert [o.metrics for o in serial] == [o.metrics for o in parallel]


# The orderings below are what the full offline run (45 s, seed 0) finds; see
# msg_docs/experiments.md. On `paper` the rig is the Table 1 plant, so without a load there is
# no disturbance to estimate and the adaptive law only integrates sensor noise: SMC has the
# lower RMSE, unlike the paper. With the load (a gravity torque, i.e. a disturbance p) AFSMC
# removes SMC's ~1 deg offset, as in the paper.
def test_loaded_short_scenario_ordering_afsmc_below_smc() -> None:
    afsmc = run_spec(_spec("mixed-0.5-load", "afsmc"), keep_signals=False)
    smc = run_spec(_spec("mixed-0.5-load", "smc"), keep_signals=False)
    assert not afsmc.metrics["diverged"] and not smc.metrics["diverged"]
    assert afsmc.metrics["rmse"] < 0.5 * smc.metrics["rmse"]
    assert 0.8 < smc.metrics["rmse"] < 1.3  # the load's gravity offset, uncompensated


def test_unloaded_short_scenario_ordering_smc_below_afsmc_unlike_the_paper() -> None:
    afsmc = run_spec(_spec("mixed-0.5", "afsmc"), keep_signals=False)
    smc = run_spec(_spec("mixed-0.5", "smc"), keep_signals=False)
    assert smc.metrics["rmse"] < afsmc.metrics["rmse"] < 1.5 * smc.metrics["rmse"]
    assert afsmc.metrics["chattering"] > smc.metrics["chattering"]


def test_load_step_afsmc_recovers_smc_does_not() -> None:
    afsmc = run_spec(_spec("loadstep-0.5", "afsmc", duration=20.0), keep_signals=False)
    smc = run_spec(_spec("loadstep-0.5", "smc", duration=20.0), keep_signals=False)
    assert afsmc.load_step is not None and smc.load_step is not None
    assert afsmc.load_step["time"] == pytest.approx(10.0)  # mid-run of a shortened run
    assert afsmc.load_step["mass_kg"] == 5.0
    assert afsmc.load_step["recovered"] and 0.0 < afsmc.load_step["recovery_time"] < 2.0
    assert not smc.load_step["recovered"] and smc.load_step["recovery_time"] is None
    assert smc.load_step["residual_mean"] > 0.8


def test_realistic_rig_both_faithful_controllers_diverge() -> None:
    for ctrl in ("afsmc", "smc"):
        out = run_spec(_spec("mixed-0.5", ctrl, preset="realistic", duration=3.0),
                       keep_signals=False)
        assert out.metrics["diverged"], ctrl


def _cli_json(tmp_path, *extra: str) -> dict:
    path = tmp_path / "results.json"
    rc = cli.main(["--scenarios", "mixed-0.5-load,loadstep-0.5", "--duration", "12",
                   "--json", str(path), *extra])
    assert rc == 0
    text = path.read_text()
    assert "NaN" not in text and "Infinity" not in text
    return json.loads(text)


@pytest.mark.parametrize("name", ["sine-1-load", "mixed-0.8-load"])
def test_rig_matched_law_on_the_slow_rig_beats_the_papers_rig(name: str) -> None:
    """Issue 9 on the third rig, on its *identified* model, at or below the paper's rig.

    Sine 1 Hz with 5 kg was 3.77 deg against the paper's 3.48 while the identification
    under-excited the rig (9.4 of the designed 18 deg).
    """
    out = run_spec(RunSpec(select_scenarios(name)[0], "rh_afsmc", "slow"))
    paper = out.spec.scenario.paper_rmse["afsmc"]
    assert not out.metrics["diverged"] and out.metrics["saturation"] <= 0.01
    assert out.metrics["rmse"] <= paper


def test_json_schema(tmp_path) -> None:
    doc = _cli_json(tmp_path)
    report.validate_results(doc)
    assert doc["schema"] == report.SCHEMA and doc["mode"] == "offline" and doc["graph"] is None
    assert doc["settings"]["seed"] == 0 and doc["settings"]["amplitude_deg"] == 20.0
    assert set(doc["definitions"]) >= {"t_settle", "rmse", "chattering", "recovery"}
    keys = [r["key"] for r in doc["runs"]]
    assert keys == ["paper/mixed-0.5-load/afsmc", "paper/mixed-0.5-load/smc",
                    "paper/loadstep-0.5/afsmc", "paper/loadstep-0.5/smc"]
    first = doc["runs"][0]
    assert first["paper_rmse_deg"] == 4.17 and first["rig_preset"] == "paper_load"
    assert first["load_step"] is None and doc["runs"][2]["load_step"]["mass_kg"] == 5.0
    broken = json.loads(json.dumps(doc))
    broken["runs"][1]["rmse_deg"] = "small"
    with pytest.raises(ValueError, match=r"runs\[1\]\.rmse_deg"):
        report.validate_results(broken)
    del broken["runs"][2]["load_step"]["recovered"]
    broken["runs"][1]["rmse_deg"] = 1.0
    with pytest.raises(ValueError, match=r"runs\[2\]\.load_step\.recovered"):
        report.validate_results(broken)


def test_two_cli_runs_with_one_seed_give_identical_json(tmp_path) -> None:
    (tmp_path / "a").mkdir()
    (tmp_path / "b").mkdir()
    a = _cli_json(tmp_path / "a")
    b = _cli_json(tmp_path / "b")

    def strip(doc: dict) -> dict:
        doc = json.loads(json.dumps(doc))
        doc.pop("wall_time_s")
        for run in doc["runs"]:
            run.pop("wall_time_s")
        return doc

    assert strip(a) == strip(b)


def test_diverged_runs_are_shown_not_hidden(tmp_path, capsys) -> None:
    rc = cli.main(["--preset", "realistic", "--scenarios", "sine-1", "--duration", "3",
                   "--json", str(tmp_path / "r.json")])
    assert rc == 0
    out = capsys.readouterr().out
    assert "DIVERGED" in out and "both diverged" in out
    doc = json.loads((tmp_path / "r.json").read_text())
    assert all(r["diverged"] for r in doc["runs"])
    assert all(r["divergence_reason"] for r in doc["runs"])


def test_tables_label_simulation_and_paper(capsys) -> None:
    assert cli.main(["--scenarios", "sine-1,mixed-0.8-load", "--duration", "8"]) == 0
    out = capsys.readouterr().out
    assert "AFSMC paper (real rig)" in out and "AFSMC sim" in out
    assert "| 1 | none |" in out and "| 3.13 | 5.40 |" in out  # Table 3, the paper's values
    assert "| 0.8 | 5 kg |" in out and "| 6.76 | 8.38 |" in out


def test_figures_and_csv(tmp_path) -> None:
    out_dir = tmp_path / "plots"
    assert cli.main(["--scenarios", "sine-0.5,loadstep-0.5", "--duration", "8",
                     "--out", str(out_dir)]) == 0
    names = sorted(os.listdir(out_dir))
    assert "paper_fig5.png" in names and "paper_fig9.png" in names and "tables.md" in names
    assert "paper_sine-0.5_afsmc.csv" in names
    with open(out_dir / "paper_fig5.png", "rb") as fh:
        assert fh.read(8) == b"\x89PNG\r\n\x1a\n"


def test_figures_draw_every_controller_run(tmp_path, monkeypatch) -> None:
    """Figs. 5-9 showed AFSMC and SMC only: a run of other controllers gave empty axes."""
    drawn: dict[str, object] = {}

    def keep(plt, fig, path):
        drawn[os.path.basename(path)] = fig
        return path  # not saved; closed below

    monkeypatch.setattr(report, "_save", keep)
    outs = run_all([_spec(name, c, duration=6.0) for name in ("sine-0.5", "loadstep-0.5")
                    for c in ("pid", "smc", "afsmc_prev")], keep_signals=True)
    report.write_figures(outs, str(tmp_path))
    assert sorted(drawn) == ["paper_fig5.png", "paper_fig9.png"]
    for fig in drawn.values():
        axes = fig.axes[:2] if fig is drawn["paper_fig5.png"] else fig.axes
        for ax in axes:
            lines = [ln for ln in ax.get_lines() if ln.get_label() != "reference"
                     and not ln.get_label().startswith("_")]
            assert [ln.get_label() for ln in lines] == ["SMC", "PID", "AFSMC_PREV"]
            assert len({ln.get_color() for ln in lines}) == 3
    import matplotlib.pyplot as plt

    for fig in drawn.values():
        plt.close(fig)


def test_graph_hook_evaluates_like_offline(monkeypatch) -> None:
    import types

    fake = types.ModuleType("fake_graph")
    fake.run_spec = lambda spec: run_spec(spec).result  # the offline loop stands in
    monkeypatch.setitem(sys.modules, "fake_graph", fake)
    monkeypatch.setattr(cli, "GRAPH_MODULE", "fake_graph")
    specs = make_runs(select_scenarios("sine-1"), duration=6.0)
    graph = cli.run_graph(specs)
    assert graph is not None
    offline = run_all(specs)
    assert [g.metrics for g in graph] == [o.metrics for o in offline]
    doc = report.results_json(offline, mode="graph", graph=graph)
    report.validate_results(doc)
    assert all(math.isclose(row["ratio"], 1.0) for row in doc["graph"])


def test_bad_arguments_exit_2() -> None:
    for argv in (["--preset", "lab"], ["--scenarios", "nope"], ["--mode", "bag"]):
        with pytest.raises(SystemExit) as exc:
            cli.main(argv)
        assert exc.value.code == 2


def test_offline_mode_never_imports_rclpy(tmp_path) -> None:
    code = (
        "import sys\n"
        "from pam_control.experiments import cli\n"
        "rc = cli.main(['--scenarios', 'sine-1', '--duration', '2', '--json', '-'])\n"
        "assert rc == 0\n"
        "assert 'rclpy' not in sys.modules, 'rclpy imported'\n"
    )
    env = dict(os.environ, PYTHONPATH=os.path.dirname(os.path.dirname(__file__)))
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          env=env, timeout=60)
    assert proc.returncode == 0, proc.stderr
    report.validate_results(json.loads(proc.stdout))


@pytest.mark.parametrize(("sig", "target", "jobs", "code"), [
    (signal.SIGINT, "group", 1, 130),    # a terminal's Ctrl-C
    (signal.SIGINT, "group", 2, 130),    # ... reaches the workers too
    (signal.SIGTERM, "main", 2, 143),    # a process manager
    (signal.SIGTERM, "worker", 2, 1),    # a worker killed from outside
])
def test_a_stopped_run_ends_at_once_with_a_message_and_no_traceback(
        tmp_path, sig: int, target: str, jobs: int, code: int) -> None:
    """Issue 13, runs end cleanly: no traceback, no worker left running, nothing half written."""
    out = tmp_path / "results.json"
    child = NodeProcess("pam_control.experiments.cli", [
        "--preset", "paper", "--controllers", "afsmc,smc", "--jobs", str(jobs),
        "--duration", "10", "--json", str(out)], name=f"experiments-{target}")
    try:
        assert wait_until(lambda: "RMSE" in child.output(), timeout=60.0), child.output()
        if target == "group":
            child.signal(sig)
        elif target == "main":
            child.popen.send_signal(sig)
        else:
            workers = _children(child.pid)
            assert workers, "no worker process found"
            os.kill(workers[0], sig)
        rc = child.popen.wait(timeout=15.0)
        text = child.output()
        assert rc == code, text
        assert "Traceback" not in text, text
        reason = ("a worker process ended abruptly" if target == "worker"
                  else f"stopped by {signal.Signals(sig).name} after ")
        assert reason in text and "of 26 runs" in text and "nothing written" in text, text
        assert not out.exists()
        with pytest.raises(ProcessLookupError):  # no worker survives its main process
            os.killpg(child.pid, 0)
    finally:
        child.stop()


def _children(pid: int) -> list[int]:
    """PIDs of the direct children of ``pid`` (from /proc, Linux)."""
    kids = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[1]) == pid:
            kids.append(int(stat.parent.name))
    return kids
