"""identify through the real graph (rclpy, DDS, the unchanged drivers, the fake rig, real time).

The executable runs as a child process (``identify --preset NAME``: fake_hardware,
valve_driver, angle_sensor and identify composed in it, as on a rig). Each identification
test costs about 20 s of excitation + ~8 s of start-up and analysis; the durations are
printed (``-s``) so their cost is visible. The envelope test runs in-process (a few s).
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml
from pam_test_utils import spin_until

from pam_control.core.units import P0_PA
from pam_control.rig.presets import load_preset

EXCITATION_S = 20.0
TABLE1 = {"a1": (-1.9345, 9.2e-3), "a2": (0.9765, 12.8e-3), "b1": (0.0126, 1.3e-3),
          "b2": (0.0124, 4.9e-3)}


IRREGULAR = "the sampling was not regular"
"""The analysis' reason for an experiment with > 5 % of the samples missing (a starved machine)."""


def _run_identify(processes: Any, tmp_path: Path, preset: str) -> tuple[int, dict[str, Any]]:
    """Run ``identify``; once more if the machine starved the first run of its samples.

    An experiment with more than 5 % of its samples missing is rightly rejected by the tool
    (test_identify covers that verdict); here it is the machine's, not the rig's: in a
    fresh-clone CI beside a pinned hog 591 and 649 of 4000 were missing in two of the three
    runs, 10-21 in four runs of the same test alone beside the same hog.
    """
    code, result = _run_identify_once(processes, tmp_path / "1", preset)
    if code != 0 and any(IRREGULAR in p for p in result.get("problems") or []):
        print(f"identify --preset {preset}: {result['problems']}: once more", file=sys.stderr)
        code, result = _run_identify_once(processes, tmp_path / "2", preset)
    return code, result


def _run_identify_once(processes: Any, tmp_path: Path, preset: str) -> tuple[int, dict[str, Any]]:
    out = tmp_path / preset
    started = time.monotonic()
    child = processes.start("pam_control.launcher.identify", [
        "--preset", preset, "--namespace", f"/ident_{preset}", "--ros-args",
        "-p", f"experiment.duration:={EXCITATION_S}", "-p", f"output.dir:={out}"],
        name=f"identify-{preset}-{tmp_path.name}")
    try:
        code = child.popen.wait(timeout=EXCITATION_S + 90.0)
    except Exception:  # noqa: BLE001 - report the child's output on a hang
        pytest.fail(f"identify did not finish:\n{child.output()[-3000:]}")
    elapsed = time.monotonic() - started
    result_file = out / "result.json"
    assert result_file.is_file(), child.output()[-3000:]
    result = json.loads(result_file.read_text())
    result["_output"] = child.output()
    print(f"\n[cost] identify --preset {preset}: {elapsed:.1f} s wall "
          f"({EXCITATION_S:g} s excitation, analysis {result.get('analysis_s', 0):.1f} s); "
          f"dead time {1e3 * result.get('dead_time', float('nan')):.2f} ms, lag "
          f"{1e3 * result.get('lag_tau', float('nan')):.2f} ms, a {result.get('a')}, "
          f"b {result.get('b')}, fit {result.get('validation_fit', float('nan')):.1f} %",
          file=sys.stderr)
    return code, result


def test_identify_paper_rig_through_the_graph_gives_table1(processes: Any,
                                                            tmp_path: Path) -> None:
    """On `paper` the written a1, a2, b1, b2 lie in Table 1's intervals; dead time 0 ± 5 ms."""
    code, result = _run_identify(processes, tmp_path, "paper")
    assert code == 0 and result["ok"], (result.get("problems"), result["_output"][-2000:])
    got = dict(zip(("a1", "a2", "b1", "b2"), (*result["a"], *result["b"]), strict=True))
    for key, (value, half) in TABLE1.items():
        assert abs(got[key] - value) <= half, f"{key} = {got[key]:.5f} outside Table 1"
    assert abs(result["dead_time"]) <= 0.005
    params = yaml.safe_load(Path(result["params_file"]).read_text())
    assert params["/**"]["ros__parameters"]["model"]["a"] == pytest.approx(result["a"],
                                                                           rel=1e-6)


@pytest.mark.parametrize("preset", ["realistic", "slow"])
def test_identify_slow_regulators_through_the_graph(processes: Any, tmp_path: Path,
                                                    preset: str) -> None:
    """Dead time and lag within 20 % (or ±5 ms) of the preset's true values."""
    rig = load_preset(preset)
    code, result = _run_identify(processes, tmp_path, preset)
    assert code == 0 and result["ok"], (result.get("problems"), result["_output"][-2000:])
    assert abs(result["dead_time"] - rig.valve_dead_time) <= max(
        0.2 * rig.valve_dead_time, 0.005), result["dead_time"]
    assert abs(result["lag_tau"] - rig.valve_tau) <= max(0.2 * rig.valve_tau, 0.005), \
        result["lag_tau"]


def test_envelope_exit_ends_with_valves_safe_and_no_parameter_file(
        ros_context: Any, tmp_path: Path) -> None:
    """A 1 deg envelope: the experiment ends (ramp to dP = 0), says why, writes no model."""
    from rclpy.parameter import Parameter

    from pam_control.launcher.identify import fake_rig_nodes, finish_run
    from pam_control.nodes.identify import Identify
    from pam_control.nodes.runtime import make_executor

    started = time.monotonic()
    stale = tmp_path / "afsmc_controller_identified.yaml"
    stale.write_text("from an earlier run")
    executor = make_executor("events", ros_context)
    drivers = fake_rig_nodes(ros_context, "paper", 0, "identify-envelope", "/ident_env")
    node = Identify(context=ros_context, namespace="/ident_env", parameter_overrides=[
        Parameter("experiment.envelope", value=np.deg2rad(1.0)),
        Parameter("experiment.settle_time", value=0.5),
        Parameter("output.dir", value=str(tmp_path))])
    try:
        for n in (*drivers, node):
            executor.add_node(n)
        assert spin_until(executor, lambda: node.finished, 30.0), node.experiment.phase
        exp = node.experiment
        assert exp.phase == "aborted"
        assert "left the envelope +/-1 deg" in exp.message and "ramped to 0" in exp.message
        in_ramp = np.asarray(exp.record.phase) == "ramp"
        ramp = np.asarray(exp.record.u)[in_ramp]
        t = np.asarray(exp.record.t)[in_ramp]
        # the 0.5 s ramp in time; its sample count is the machine's (a hog-campaign run
        # recorded 66 of the ~100 samples, the node starved)
        assert ramp.size >= 2 and t[-1] - t[0] >= 0.4 and ramp[-1] == 0.0
        # a ramp in time: |d(dP)/dt| <= |dP at the exit| / ramp_time, whatever the jitter
        rate = np.abs(np.diff(ramp)) / np.diff(t)
        assert np.max(rate) <= abs(ramp[0]) / 0.5 * 1.01 + 1e-9
        rig = drivers[0].rig
        assert spin_until(executor, lambda: (rig.true_state()["p1_target"],
                                             rig.true_state()["p2_target"]) == (P0_PA, P0_PA),
                          2.0), rig.true_state()  # dP = 0 reached by the ramp
        code = finish_run(node, drivers, True, "paper", 0)
    finally:
        for n in (*reversed(drivers), node):
            executor.remove_node(n)
            getattr(n, "shutdown_safely", lambda: None)()
            n.destroy_node()
        executor.shutdown()
    assert code == 1
    assert not stale.exists()
    result = json.loads((tmp_path / "result.json").read_text())
    assert result["ok"] is False and "left the envelope" in result["problems"][0]
    assert "ABORTED" in (tmp_path / "report.md").read_text()
    print(f"\n[cost] envelope exit: {time.monotonic() - started:.1f} s wall", file=sys.stderr)


def test_identified_file_loads_into_afsmc_controller(ros_context: Any, tmp_path: Path) -> None:
    """The parameter file is accepted by afsmc_controller's --params-file unchanged."""
    from pam_control.identify.analysis import identify
    from pam_control.identify.design import Experiment, ExperimentConfig
    from pam_control.identify.offline import dataset_of, quantum_deg, run_experiment
    from pam_control.identify.report import write_outputs
    from pam_control.nodes.afsmc_controller import AfsmcController
    from pam_control.rig.physics import RigModel

    model = RigModel(load_preset("paper"), seed=2)
    exp = run_experiment(Experiment(ExperimentConfig(duration=10.0)), model, latency=3e-4)
    result = identify(dataset_of(exp, quantum_deg(model)))
    path = write_outputs(result, tmp_path)["params"]
    node = AfsmcController(context=ros_context,
                           cli_args=["--ros-args", "--params-file", str(path)])
    try:
        assert node.get_parameter("model.a").value == pytest.approx(list(result.structured.a),
                                                                     rel=1e-6)
        assert node.get_parameter("model.b").value == pytest.approx(list(result.structured.b),
                                                                     rel=1e-6)
    finally:
        getattr(node, "shutdown_safely", lambda: None)()
        node.destroy_node()


def test_ctrl_c_ramps_out_and_writes_no_parameter_file(processes: Any, tmp_path: Path) -> None:
    """SIGINT during the excitation: dP ramps to 0, the run is reported aborted, exit 1."""
    import signal

    from pam_test_utils import wait_until

    started = time.monotonic()
    child = processes.start("pam_control.launcher.identify", [
        "--preset", "paper", "--namespace", "/ident_sigint", "--ros-args",
        "-p", f"output.dir:={tmp_path}"], name="identify-sigint")
    assert wait_until(lambda: "excitation:" in child.output(), 30.0), child.output()
    child.signal(signal.SIGINT)
    assert child.popen.wait(timeout=20.0) == 1, child.output()
    result = json.loads((tmp_path / "result.json").read_text())
    assert result["phase"] == "aborted" and "stopped by signal 2" in result["message"]
    assert not (tmp_path / "afsmc_controller_identified.yaml").exists()
    print(f"\n[cost] Ctrl-C: {time.monotonic() - started:.1f} s wall", file=sys.stderr)


def test_without_drivers_nothing_is_excited(processes: Any, tmp_path: Path) -> None:
    """No valve driver on the graph: a clear start-up error (exit 2), no experiment."""
    child = processes.start("pam_control.launcher.identify", [
        "--namespace", "/ident_alone", "--ros-args", "-p", "experiment.start_timeout:=1.0",
        "-p", f"output.dir:={tmp_path}"], name="identify-alone")
    assert child.popen.wait(timeout=30.0) == 2, child.output()
    assert "no valve driver on pressure_command" in child.output()
    assert not (tmp_path / "afsmc_controller_identified.yaml").exists()


def test_refuses_to_start_while_another_node_commands_the_valves(
        ros_context: Any, tmp_path: Path) -> None:
    """A second publisher on pressure_command (a running controller): no experiment."""
    import rclpy
    from rclpy.parameter import Parameter
    from sensor_msgs.msg import FluidPressure

    from pam_control.launcher.identify import fake_rig_nodes
    from pam_control.nodes.identify import Identify
    from pam_control.nodes.qos import QOS_CONTROL
    from pam_control.nodes.runtime import make_executor

    executor = make_executor("events", ros_context)
    drivers = fake_rig_nodes(ros_context, "paper", 0, "identify-two", "/ident_two")
    other = rclpy.create_node("controller_stand_in", namespace="/ident_two",
                              context=ros_context)
    other.create_publisher(FluidPressure, "pressure_command", QOS_CONTROL)
    node = Identify(context=ros_context, namespace="/ident_two", parameter_overrides=[
        Parameter("output.dir", value=str(tmp_path))])
    try:
        for n in (*drivers, other, node):
            executor.add_node(n)
        assert spin_until(executor, lambda: node.finished, 15.0)
        assert "another node publishes pressure_command" in node.start_error
        assert node.experiment.record.t == []  # nothing was commanded
    finally:
        for n in (*reversed(drivers), other, node):
            executor.remove_node(n)
            getattr(n, "shutdown_safely", lambda: None)()
            n.destroy_node()
        executor.shutdown()


def test_samples_that_queued_while_the_node_was_busy_are_all_recorded(
        ros_context: Any, tmp_path: Path) -> None:
    """A burst of joint_states (the node starved meanwhile) is recorded whole, not the newest.

    On the depth-1 control QoS the node kept only the last sample of a burst: beside a pinned
    hog 9-161 of 4000 samples of an identification went missing that way and in part elsewhere
    (three runs; 12-87 with the queue), and a hog-campaign run had both attempts rejected with
    411 and 451 missing.
    """
    import rclpy
    from rclpy.parameter import Parameter
    from sensor_msgs.msg import FluidPressure, JointState

    from pam_control.nodes.identify import Identify
    from pam_control.nodes.qos import QOS_CONTROL
    from pam_control.nodes.runtime import make_executor

    executor = make_executor("events", ros_context)
    stand_in = rclpy.create_node("sensor_and_valves", namespace="/ident_burst",
                                 context=ros_context)
    stand_in.create_subscription(FluidPressure, "pressure_command", lambda m: None, QOS_CONTROL)
    sensor = stand_in.create_publisher(JointState, "joint_states", QOS_CONTROL)  # the sensor's
    node = Identify(context=ros_context, namespace="/ident_burst", parameter_overrides=[
        Parameter("output.dir", value=str(tmp_path))])
    t0 = time.time_ns()

    def publish(k: int) -> None:
        msg = JointState(name=["pam_joint"], position=[0.0])
        stamp = t0 + k * 5_000_000
        from pam_control.nodes.qos import set_stamp  # rclpy: imported lazily
        set_stamp(msg.header.stamp, stamp)
        sensor.publish(msg)

    try:
        for n in (stand_in, node):
            executor.add_node(n)
        assert spin_until(executor, lambda: sensor.get_subscription_count() >= 1
                          and stand_in.count_publishers("/ident_burst/pressure_command") >= 1,
                          5.0)
        publish(0)
        assert spin_until(executor, lambda: node.session.started, 5.0), node.start_error
        n0 = len(node.experiment.record.t)
        for k in range(1, 9):  # eight samples while the executor does not run
            publish(k)
        spin_until(executor, lambda: len(node.experiment.record.t) >= n0 + 8, 2.0)
        assert len(node.experiment.record.t) == n0 + 8
    finally:
        for n in (stand_in, node):
            executor.remove_node(n)
            n.destroy_node()
        executor.shutdown()
