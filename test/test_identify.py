"""Identification, pure parts: fitting pieces, checks, experiment state machine, outputs.

Synthetic data come from known ARX models or from the simulated rig in simulated time
(pam_control.identify.offline), so every assertion compares against a known truth.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import yaml

from pam_control.core.arx import TABLE1_A, TABLE1_B
from pam_control.core.sysid import (
    fit_arx,
    lfilter,
    prbs,
    second_order_zoh,
    second_order_zoh_delayed,
    simulate_arx,
    whiteness_test,
)
from pam_control.identify.analysis import (
    AnalysisConfig,
    Dataset,
    check_data,
    fit_regulator,
    identify,
    lag_filter,
    make_dataset,
    select_arx,
)
from pam_control.identify.design import ABORTED, DONE, EXCITE, Experiment, ExperimentConfig
from pam_control.identify.offline import dataset_of, quantum_deg, run_experiment
from pam_control.identify.report import (
    PARAMS_FILE,
    controller_parameters,
    parameter_file_text,
    write_outputs,
)
from pam_control.rig.physics import TARGET_C1, TARGET_C2, TARGET_C3, RigModel, linearise
from pam_control.rig.presets import PRESET_NAMES, load_preset

DT = 0.005
TABLE1 = {"a1": (-1.9345, 9.2e-3), "a2": (0.9765, 12.8e-3), "b1": (0.0126, 1.3e-3),
          "b2": (0.0124, 4.9e-3)}


def _arx_data(a, b, nk, n=4000, noise=0.0, seed=0, colour=0.0):
    """ARX data y = B/A u + e/A with e white (colour > 0: e itself AR(1))."""
    rng = np.random.default_rng(seed)
    u = prbs(n, amplitude=1.0, order=10, hold=2, seed=seed + 1)
    e = rng.standard_normal(n) * noise
    if colour:
        e = lfilter([1.0], [1.0, -colour], e)
    y = simulate_arx(a, b, u, nk) + lfilter([1.0], [1.0, *a], e)
    return y, u


def _dataset(y, u, noise=0.0):
    t = np.arange(y.size) * DT
    return make_dataset(t, y, u, y0=0.0, u0=0.0, rest=np.random.default_rng(9).standard_normal(
        200) * max(noise, 1e-6), dt=DT)


# --- numerical building blocks ----------------------------------------------------------------
def test_fast_filter_equals_the_recursion() -> None:
    rng = np.random.default_rng(1)
    x = rng.standard_normal(700)
    a = [-1.9345, 0.9765]
    y = np.zeros(x.size)
    for k in range(x.size):
        y[k] = 0.5 * x[k] + 0.2 * (x[k - 1] if k else 0.0) - sum(
            a[i] * y[k - 1 - i] for i in range(2) if k - 1 - i >= 0)
    assert lfilter([0.5, 0.2], [1.0, *a], x) == pytest.approx(y, abs=1e-10)
    assert np.all(np.isnan(lfilter([1.0], [1.0, -1.5], x)))  # unstable: NaN, no exception
    repeated = np.poly([0.9, 0.9])[1:]  # coinciding poles: the recursion fallback
    h = lfilter([1.0], [1.0, *repeated], np.r_[1.0, np.zeros(50)])
    assert h[10] == pytest.approx(11 * 0.9**10, rel=1e-9)


def test_delayed_zoh_reduces_to_the_zoh_and_keeps_the_dc_gain() -> None:
    c = (TARGET_C1, TARGET_C2, TARGET_C3)
    assert second_order_zoh_delayed(*c, DT, 0.0)[:4] == pytest.approx(second_order_zoh(*c, DT))
    a1, a2, b1, b2, b3 = second_order_zoh_delayed(*c, DT, 0.3)
    assert (b1 + b2 + b3) / (1 + a1 + a2) == pytest.approx(TARGET_C1 / TARGET_C3, rel=1e-9)
    assert b1 < second_order_zoh(*c, DT)[2]  # a late input moves weight to b2 (the zero out)


def test_whiteness_test_passes_white_noise_and_flags_coloured_residuals() -> None:
    rng = np.random.default_rng(4)
    e = rng.standard_normal(4000)
    assert whiteness_test(e).white
    coloured = whiteness_test(lfilter([1.0], [1.0, -0.3], e))
    assert not coloured.white and coloured.outside_band >= 1
    assert coloured.statistic > 5 * coloured.threshold
    with pytest.raises(ValueError, match="residuals"):
        whiteness_test(e[:10])


# --- fitting ---------------------------------------------------------------------------------
def test_order_and_delay_selection_picks_the_true_structure() -> None:
    a, b, nk = (-1.5, 0.7), (0.8, 0.4), 3
    y, u = _arx_data(a, b, nk, noise=0.05, seed=2)
    ds = _dataset(y, u, 0.05)
    cfg = AnalysisConfig(nk_range=tuple(range(1, 7)))
    candidates, chosen = select_arx(ds, int(0.7 * ds.n), cfg)
    assert chosen == (2, 2, 3)
    assert len(candidates) == 4 * 4 * 6
    best_wrong_nk = max(c.fit for c in candidates if (c.na, c.nb) == (2, 2) and c.nk != 3)
    assert max(c.fit for c in candidates if (c.na, c.nb, c.nk) == chosen) > best_wrong_nk + 1.0


def test_two_sigma_intervals_cover_the_truth() -> None:
    a, b = (-1.5, 0.7), (0.8, 0.4)
    hits = total = 0
    for seed in range(20):
        y, u = _arx_data(a, b, 1, n=2000, noise=0.3, seed=seed)
        fit = fit_arx(y, u, 2, 2, 1, method="iv")
        for value, est, sd in zip((*a, *b), (*fit.a, *fit.b), (*fit.stderr_a, *fit.stderr_b),
                                  strict=True):
            hits += abs(est - value) <= 2.0 * sd
            total += 1
    assert hits / total >= 0.85  # nominal 95 %
    # Newey-West covariance is not narrower than the white one on coloured equation error
    y, u = _arx_data(a, b, 1, n=3000, noise=0.3, seed=1, colour=0.8)
    white = fit_arx(y, u, 2, 2, 1, method="iv")
    hac = fit_arx(y, u, 2, 2, 1, method="iv", hac_lags=10)
    assert sum(hac.stderr_a) > sum(white.stderr_a)


def test_regulator_fit_recovers_dead_time_lag_and_sub_sample_latency() -> None:
    # first-order regulator, tau = 40 ms, dead time 4 samples + 0.3 sample, gain 0.9, exact
    tau, d, f, kappa = 0.040, 4, 0.3, 0.9
    lam = math.exp(-DT / tau)
    beta1 = kappa * (1 - math.exp(-(1 - f) * DT / tau))
    beta2 = kappa * (1 - lam) - beta1
    u = prbs(4000, amplitude=10.0, order=10, hold=2, seed=3)
    p = lfilter(np.r_[np.zeros(d + 1), beta1, beta2], [1.0, -lam], u)
    p += np.random.default_rng(0).standard_normal(p.size) * 0.05
    ds = Dataset(t=np.arange(u.size) * DT, y=np.zeros(u.size), u=u, y0=0.0, u0=0.0,
                 noise_std=0.05, missing=0, raw_y=np.zeros(u.size), p=p)
    reg = fit_regulator(ds, 2800, AnalysisConfig())
    assert reg is not None
    assert reg.dead_time_samples == d
    assert reg.dead_time == pytest.approx((d + f) * DT, abs=0.3e-3)
    assert reg.lag_tau == pytest.approx(tau, rel=0.03)
    assert reg.gain == pytest.approx(kappa, rel=0.02)


def test_lag_filter_has_unit_dc_gain_and_the_dead_time() -> None:
    step = np.ones(400)
    out = lag_filter(step, 3, 0.03, DT)
    assert np.all(np.abs(out[:3]) < 1e-12)
    assert out[3] == pytest.approx(DT / (2 * 0.03 + DT))  # Tustin g
    assert out[-1] == pytest.approx(1.0, abs=1e-6)
    assert np.array_equal(lag_filter(step, 2, 0.0, DT)[2:], step[:-2])


# --- the simulated rig, offline ------------------------------------------------------------
def _offline(preset: str, duration: float = 20.0, latency: float = 3e-4, **cfg):
    model = RigModel(load_preset(preset), seed=1)
    pressures: list[tuple[float, float]] = []
    exp = run_experiment(Experiment(ExperimentConfig(duration=duration, **cfg)), model,
                         latency=latency, pressures=pressures)
    return exp, dataset_of(exp, quantum_deg(model), pressures)


def test_offline_paper_rig_gives_table1_and_no_dead_time() -> None:
    exp, ds = _offline("paper")
    assert exp.phase == DONE and exp.message == "completed"
    result = identify(ds)
    assert result.ok, result.problems
    s = result.structured
    got = {"a1": s.a[0], "a2": s.a[1], "b1": s.b[0], "b2": s.b[1]}
    for key, (value, half) in TABLE1.items():
        assert abs(got[key] - value) <= half, f"{key} = {got[key]:.5f} outside Table 1"
    assert s.dead_time == pytest.approx(0.0, abs=1e-3)  # the 0.3 ms latency, no more
    assert s.lag_tau == 0.0
    assert result.arx is not None and (len(result.arx.fit.a), result.arx.fit.nk) == (2, 1)
    # the latency puts the fitted (graph-seen) zero outside the unit circle
    assert abs(s.summary.zeros[0]) > 1.0 and abs(s.b[1] / s.b[0]) < 1.0


@pytest.mark.parametrize("preset", ["realistic", "slow"])
def test_offline_slow_regulators_are_identified(preset: str) -> None:
    rig = load_preset(preset)
    _, ds = _offline(preset)
    result = identify(ds)
    assert result.ok, result.problems
    s = result.structured
    assert abs(s.dead_time - rig.valve_dead_time) <= max(0.2 * rig.valve_dead_time, 0.005)
    assert abs(s.lag_tau - rig.valve_tau) <= max(0.2 * rig.valve_tau, 0.005)


def test_slow_preset_is_slower_and_stronger_than_table1() -> None:
    assert {"slow", "slow_load"} <= set(PRESET_NAMES)
    slow = load_preset("slow")
    assert 0.060 <= slow.valve_tau <= 0.080 and 0.010 <= slow.valve_dead_time <= 0.020
    assert slow.muscle_hysteresis > 0.0
    assert linearise(slow).c1 == pytest.approx(1.3 * linearise(load_preset("paper")).c1,
                                               rel=0.01)
    assert load_preset("slow_load").load_mass == 5.0


# --- bad experiments: reported, and no parameter file --------------------------------------
def _bad(kind: str) -> Dataset:
    y, u = _arx_data(TABLE1_A, TABLE1_B, 1, n=3000, noise=0.02, seed=5)
    y = y * 10.0
    if kind == "little":
        return _dataset(y * 1e-3, u, 0.05)
    if kind == "stuck":
        y = y.copy()
        y[500:900] = y[500]
        return _dataset(y, u, 0.05)
    if kind == "saturated":
        return _dataset(np.minimum(y, 0.5 * y.max()), u, 0.02)
    if kind == "unrelated":
        return _dataset(np.random.default_rng(3).standard_normal(y.size), u, 0.05)
    raise AssertionError(kind)


@pytest.mark.parametrize(("kind", "needle"), [
    ("little", "too little excitation"), ("stuck", "stuck sensor"),
    ("saturated", "saturated sensor"), ("unrelated", "validation failed")])
def test_bad_experiment_is_rejected_and_writes_no_parameter_file(
        kind: str, needle: str, tmp_path) -> None:
    ds = _bad(kind)
    result = identify(ds, AnalysisConfig(nk_range=(1, 2, 3)))
    assert not result.ok
    assert any(needle in p for p in result.problems), result.problems
    stale = tmp_path / PARAMS_FILE
    stale.write_text("left over from an earlier run")
    files = write_outputs(result, tmp_path)
    assert files["params"] is None and not stale.exists()
    assert "REJECTED" in files["report"].read_text()
    with pytest.raises(ValueError, match="no parameters"):
        controller_parameters(result)


def test_good_data_passes_the_checks() -> None:
    y, u = _arx_data(TABLE1_A, TABLE1_B, 1, n=3000, noise=0.02, seed=5)
    assert check_data(_dataset(10.0 * y, u, 0.05), AnalysisConfig()) == []


def test_parameter_file_is_what_afsmc_controller_loads(tmp_path) -> None:
    _, ds = _offline("realistic")
    result = identify(ds)
    files = write_outputs(result, tmp_path, context={"preset": "realistic"})
    doc = yaml.safe_load(files["params"].read_text())
    assert list(doc) == ["/**"]
    params = doc["/**"]["ros__parameters"]
    assert set(params) == {"model"}
    assert set(params["model"]) == {"a", "b", "dead_time", "lag_tau"}
    model = params["model"]
    assert all(isinstance(v, float) for v in (*model["a"], *model["b"], model["dead_time"],
                                              model["lag_tau"]))
    expected = controller_parameters(result)
    assert model["a"] == pytest.approx(expected["model.a"], rel=1e-7)
    assert model["dead_time"] == pytest.approx(0.030, abs=0.005)
    assert "Validation" in parameter_file_text(result)
    assert {p.name for p in files["figures"]} == {"data.png", "validation.png", "step.png"}


# --- the experiment --------------------------------------------------------------------------
def test_envelope_exit_ramps_out_and_aborts_with_a_clear_message() -> None:
    cfg = ExperimentConfig(duration=10.0, envelope=2.0, ramp_time=0.5)
    exp = run_experiment(Experiment(cfg), RigModel(load_preset("paper"), seed=0))
    assert exp.phase == ABORTED
    assert "left the envelope +/-2 deg" in exp.message and "ramped to 0" in exp.message
    u = np.asarray(exp.record.u)
    phases = np.asarray(exp.record.phase)
    i = int(np.argmax(phases == "ramp"))
    ramp = u[i:]
    assert ramp[-1] == 0.0 and abs(ramp[0]) > 0.5
    # linear ramp over ramp_time: no step larger than |u_abort| T / ramp_time (+ rounding)
    assert np.max(np.abs(np.diff(ramp))) <= abs(ramp[0]) * DT / 0.5 * 1.01
    assert ramp.size == pytest.approx(0.5 / DT, abs=2)


def _stamp_jump(at: float, by: float):
    """Return stamps of a sensor clock that steps by ``by`` [s] at rig time ``at``."""
    return lambda t: t + (by if t >= at else 0.0)


@pytest.mark.parametrize("jump", [2.7, -0.5])
def test_a_jump_of_the_sample_stamps_restarts_the_excitation(jump: float) -> None:
    """A stall or a clock step breaks the record: excite again from there, analyse the rest.

    Measured on a loaded machine through the graph: stamps 2.7 s apart in the middle of the
    excitation (the samples kept arriving) left 626 of 4000 grid slots empty and rejected
    the experiment.
    """
    rig = load_preset("realistic")
    model = RigModel(rig, seed=1)
    pressures: list[tuple[float, float]] = []
    exp = run_experiment(Experiment(ExperimentConfig(duration=20.0)), model, latency=3e-4,
                         pressures=pressures, stamps=_stamp_jump(12.0, jump))
    assert exp.phase == DONE and exp.restarts == 1
    assert f"stamps {jump + DT:+.3f} s apart" in exp.notice and "excitation restarted" in exp.notice
    ds = dataset_of(exp, quantum_deg(model), pressures)
    assert ds.missing == 0 and ds.n == exp.cfg.n_excite
    assert ds.t[0] == 0.0  # the analysed excitation is the one after the jump
    result = identify(ds)
    assert result.ok, result.problems
    s = result.structured
    assert abs(s.dead_time - rig.valve_dead_time) <= max(0.2 * rig.valve_dead_time, 0.005)
    assert abs(s.lag_tau - rig.valve_tau) <= max(0.2 * rig.valve_tau, 0.005)


def test_the_pressure_at_rest_is_the_settles_after_a_restart() -> None:
    """The rest window ends at the first excitation sample, not at a restart's."""
    rest: list[float] = []
    for jump in (0.0, 0.15):
        model = RigModel(load_preset("realistic"), seed=1)
        pressures: list[tuple[float, float]] = []
        exp = run_experiment(Experiment(ExperimentConfig(duration=20.0)), model,
                             latency=3e-4, pressures=pressures, stamps=_stamp_jump(12.0, jump))
        first = exp.record.phase.index(EXCITE)
        lo, hi = exp.rest_interval
        assert hi == exp.record.t[first] and hi - lo == exp.cfg.settle_time
        rest.append(float(np.mean([p for t, p in pressures if lo <= t < hi])))
    assert exp.restarts == 1
    assert rest[1] == pytest.approx(rest[0], abs=1e-9)  # -3.3 kPa off before (mid-PRBS)


def test_a_second_jump_beyond_the_allowed_restarts_ends_the_experiment() -> None:
    cfg = ExperimentConfig(duration=5.0, amplitude=4.0, max_restarts=0, ramp_time=0.1)
    exp = run_experiment(Experiment(cfg), RigModel(load_preset("paper"), seed=0),
                         stamps=_stamp_jump(4.0, 0.3))
    assert exp.phase == ABORTED and exp.restarts == 0
    assert "stamps +0.305 s apart" in exp.message and "no model identified" in exp.message
    ramp = np.asarray(exp.record.u)[np.asarray(exp.record.phase) == "ramp"]
    assert ramp[-1] == 0.0 and abs(ramp[0]) == pytest.approx(4.0)
    assert np.max(np.abs(np.diff(ramp))) <= 4.0 * DT / 0.1 * 1.01  # a ramp, not a step


def test_stop_request_ramps_out() -> None:
    exp = Experiment(ExperimentConfig(duration=5.0, amplitude=4.0, ramp_time=0.1))
    t = 0.0
    while exp.phase != EXCITE:
        exp.step(t, 0.0)
        t += DT
    exp.step(t, 0.0)
    exp.stop("stopped by the user")
    while not exp.finished:
        t += DT
        exp.step(t, 0.0)
    assert exp.phase == ABORTED and exp.message == "stopped by the user" and exp.u == 0.0


def test_amplitude_is_designed_for_the_envelope() -> None:
    exp, _ = _offline("paper", duration=10.0, pilot_time=0.0)
    peak = float(np.max(np.abs(np.asarray(exp.record.y) - exp.y0)))
    assert peak <= 0.6 * 30.0 * 1.2  # the prior (= this rig) predicted 0.6 of the room
    assert peak >= 0.6 * 30.0 * 0.6
    with pytest.raises(ValueError, match="duration"):
        ExperimentConfig(duration=90.0)
    with pytest.raises(ValueError, match="finite"):
        Experiment(ExperimentConfig()).step(0.0, math.nan)


@pytest.mark.parametrize(("preset", "rounds", "amplitude"), [
    ("paper", 1, (7.0, 8.5)),        # the prior is this rig: one small correction
    ("realistic", 2, (21.4, 21.5)),  # held back once (3 x), the follow-up pilot keeps it
    ("slow", None, (25.0, 30.0)),    # held back: 3 x gave a third of the design's peak
])
def test_a_held_back_pilot_correction_is_followed_by_another_pilot(
        preset: str, rounds: int | None, amplitude: tuple[float, float]) -> None:
    """One capped correction left ``slow`` at 9.4 deg of the designed 18 deg peak (21.46 kPa)."""
    exp, _ = _offline(preset, duration=30.0)
    assert exp.phase == DONE, exp.message
    peak = float(np.max(np.abs(np.asarray(exp.record.y)[exp.excitation_slice()] - exp.y0)))
    assert 0.6 * 0.6 * 30.0 <= peak <= 30.0  # within 60 % of the designed 18 deg, inside
    assert amplitude[0] <= exp.amplitude <= amplitude[1]
    assert exp.pilot_rounds == rounds if rounds else exp.pilot_rounds >= 2


def test_offline_command_line_writes_the_same_outputs(tmp_path) -> None:
    """``identify --offline``: the experiment and analysis without ROS, same files."""
    from pam_control.launcher.identify import main

    out = tmp_path / "paper"
    assert main(["--offline", "--preset", "paper", "--ros-args", "-p",
                 "experiment.duration:=10", "-p", f"output.dir:={out}"]) == 0
    assert (out / PARAMS_FILE).is_file() and (out / "report.md").is_file()
    tiny = tmp_path / "tiny"
    assert main(["--offline", "--preset", "paper", "--ros-args", "-p",
                 "experiment.envelope:=0.01", "-p", f"output.dir:={tiny}"]) == 1
    assert not (tiny / PARAMS_FILE).exists()
    assert main(["--offline", "--ros-args", "-p", "experiment.duration:=600.0"]) == 2
    assert main(["--offline", "--ros-args", "-p", "experiment.durration:=6.0"]) == 2
