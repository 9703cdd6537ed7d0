"""Wall-clock co-simulation wrapper (pam_control.rig.cosim) with an injected clock."""

from __future__ import annotations

import math
import threading
import time

import pytest

from pam_control.core.units import P0_PA
from pam_control.rig.cosim import RealtimeRig
from pam_control.rig.physics import RigModel
from pam_control.rig.presets import load_preset


class FakeClock:
    """A monotonic clock the test moves by hand."""

    def __init__(self, start: float = 1000.0) -> None:
        self.now = start

    def __call__(self) -> float:
        return self.now


def make(**overrides: object) -> tuple[RealtimeRig, FakeClock]:
    clock = FakeClock()
    model = RigModel(load_preset("paper", {"adc_noise_counts": 0.0, **overrides}))
    return RealtimeRig(model, clock=clock), clock


def test_events_advance_the_model_to_their_timestamp() -> None:
    rig, clock = make()
    rig.set_valve_setpoints(P0_PA + 10e3, P0_PA - 10e3, at=1000.0123)
    assert rig.model.t == pytest.approx(0.0123, abs=1e-12)
    assert rig.model.pressures == (P0_PA + 10e3, P0_PA - 10e3)
    clock.now = 1000.5
    counts = rig.sample_adc()  # default: the clock's now
    assert rig.model.t == pytest.approx(0.5, abs=1e-12)
    assert counts > 2048
    assert rig.late_events == 0


def test_same_result_as_the_offline_model() -> None:
    rig, clock = make()
    offline = RigModel(load_preset("paper", {"adc_noise_counts": 0.0}))
    for k in range(50):
        t = 0.005 * k + 0.0007 * math.sin(k)  # jittered event times
        clock.now = 1000.0 + t
        rig.set_valve_setpoints(P0_PA + 5e3, P0_PA - 5e3)
        offline.advance_to(rig.model_time(clock.now))
        offline.set_valve_setpoints(P0_PA + 5e3, P0_PA - 5e3)
    assert rig.true_state()["theta"] == offline.theta


def test_late_events_are_applied_at_model_time_and_counted() -> None:
    rig, clock = make()
    clock.now = 1000.2
    rig.advance()
    rig.set_valve_setpoints(P0_PA + 1e3, P0_PA - 1e3, at=1000.15)
    assert rig.model.t == pytest.approx(0.2)
    assert rig.model.pressures[0] == P0_PA + 1e3
    assert rig.late_events == 1
    assert rig.max_lateness == pytest.approx(0.05)
    state = rig.true_state(at=1000.3)
    assert state["t"] == pytest.approx(0.3) and state["late_events"] == 1


def test_true_state_pressures_and_load_through_the_wrapper() -> None:
    rig, clock = make(pressure_sensor_noise=0.0)
    clock.now = 1000.1
    assert rig.measured_pressures() == (P0_PA, P0_PA)
    rig.set_load(5.0)
    assert rig.true_state()["load_mass"] == 5.0


def test_thread_safe_under_concurrent_callers() -> None:
    model = RigModel(load_preset("realistic"))
    rig = RealtimeRig(model)  # real monotonic clock
    errors: list[BaseException] = []
    times: list[float] = []
    stop = time.monotonic() + 0.2

    def valve() -> None:
        try:
            k = 0
            while time.monotonic() < stop:
                rig.set_valve_setpoints(P0_PA + 1e3 * (k % 5), P0_PA)
                k += 1
        except BaseException as exc:  # noqa: BLE001 - reported below
            errors.append(exc)

    def adc() -> None:
        try:
            while time.monotonic() < stop:
                rig.sample_adc()
                times.append(rig.model.t)
        except BaseException as exc:  # noqa: BLE001
            errors.append(exc)

    threads = [threading.Thread(target=valve), threading.Thread(target=adc)]
    for th in threads:
        th.start()
    for th in threads:
        th.join(timeout=5.0)
    assert not errors
    assert len(times) > 10
    assert all(b >= a for a, b in zip(times, times[1:], strict=False))
