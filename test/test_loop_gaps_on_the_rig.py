"""The node's supervised loop on the rig's physics (no ROS): missed and late samples, stalls.

The controller node's ``ControlLoop`` with its default parameters (rig-matched AFSMC) runs
against the ``paper`` preset's ``RigModel`` in simulated time, as the offline closed loop
does, while samples go missing, arrive late or stop for a stall (the valves hold the command
meanwhile). Bounds are relative to the same run without the disturbance.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from pam_control.core.controller_params import node_params
from pam_control.core.joint import adc_calibration, muscle_pressures
from pam_control.core.registry import REGISTRY, ModeBank
from pam_control.core.supervisor import COMMAND, HOLD, SKIP, ControlLoop, supervisor_config
from pam_control.core.units import DEG_PER_RAD, PA_PER_KPA
from pam_control.rig.physics import RigModel
from pam_control.rig.presets import load_preset

T = 0.005
LATENCY = 0.0015
T_EVENT = 2.0  # the 0.5 Hz sine crosses zero at full speed (63 deg/s)


class Sine:
    """y*(t) = 20 sin(pi t) [deg]: the graph tests' sine, at any stamp."""

    def lookup(self, t_now: int, t_next: int) -> tuple[float, float, int]:
        f = lambda t: 20.0 * math.sin(math.pi * t * 1e-9)  # noqa: E731
        return f(t_now), f(t_next), 0


def run(missing: int = 0, late_ms: float = 0.0, duration: float = 3.0) -> tuple[float, float]:
    """Return (peak |du| [kPa] near the event, peak true |omega| [deg/s] in the second after).

    At ``T_EVENT`` the next ``missing`` samples never reach the loop, or the next sample comes
    ``late_ms`` late; the valves hold the last command meanwhile.
    """
    values = {spec.name: spec.default for spec in node_params(REGISTRY)}
    loop = ControlLoop(ModeBank(REGISTRY).build_all(values, values["mode"]),
                       supervisor_config(values), Sine())
    rig = RigModel(load_preset("paper"), seed=0)
    rig.reset(0.0)
    cal = adc_calibration(rig.params)
    k_event = round(T_EVENT / T)
    u, us, omega = 0.0, [], []
    for k in range(round(duration / T)):
        t = k * T + (late_ms * 1e-3 if k == k_event + 1 else 0.0)
        rig.advance_to(t)
        if T_EVENT < t < T_EVENT + 1.0:
            omega.append(abs(rig.omega) * DEG_PER_RAD)
        if k_event < k <= k_event + missing:
            continue
        y = (rig.sample_adc() - cal.offset_counts) * cal.gain_rad * DEG_PER_RAD
        tick = loop.step(round(t * 1e9), y)
        if tick.kind != SKIP:
            u = tick.u
        rig.advance_to(t + LATENCY)
        rig.set_valve_setpoints(*muscle_pressures(u * PA_PER_KPA, rig.params.p0))
        if T_EVENT - 0.05 < t < T_EVENT + 0.3:
            us.append(u)
    return float(np.max(np.abs(np.diff(us)))), max(omega)


@pytest.fixture(scope="module")
def undisturbed() -> tuple[float, float]:
    return run()


@pytest.mark.parametrize(("missing", "late_ms"), [(2, 0.0), (3, 0.0), (0, 3.0)])
def test_missed_or_late_samples_do_not_kick_the_joint(undisturbed: tuple[float, float],
                                                      missing: int, late_ms: float) -> None:
    """Two or three missed samples (below restart_gap) or one 3 ms late: no command step.

    Before the fix the rig-matched law's observer took the gap as a jump of the joint's speed
    (only its newest output was moved to the resynchronised angle): a 23 kPa step and the
    joint at 171 deg/s for three missed samples, against 3.9 kPa and 71 deg/s undisturbed.
    """
    du0, w0 = undisturbed
    du, w = run(missing=missing, late_ms=late_ms)
    assert w < 1.15 * w0, f"joint at {w:.0f} deg/s (undisturbed {w0:.0f})"
    assert du < 3.0 * du0, f"command step {du:.1f} kPa (undisturbed {du0:.1f})"


def test_a_reentry_starts_the_reference_at_the_joints_speed() -> None:
    """After a stall the blended reference starts where *and as fast as* the joint moves.

    A valve hold stops the pressures, not the joint: re-entering as if it were at rest (the
    blend anchored at the angle it happened to be at) made the law brake a swinging joint
    within a few samples. The first sample after the gap holds the applied command, the next
    one gives the speed.
    """
    values = {spec.name: spec.default for spec in node_params(REGISTRY)}
    loop = ControlLoop(ModeBank(REGISTRY).build_all(values, values["mode"]),
                       supervisor_config(values), Sine())
    ns = round(T * 1e9)
    for k in range(400):
        loop.step(k * ns, 20.0 * math.sin(math.pi * k * T))
    u_held = loop.last_command
    v = -80.0  # deg/s: the joint swings against the reference after a 100 ms hold
    y0 = 5.0
    tick = loop.step(420 * ns, y0)  # (one Tick object, reused from sample to sample)
    assert tick.kind == HOLD and tick.u == u_held
    tick = loop.step(421 * ns, y0 + v * T)
    assert tick.kind == COMMAND and abs(tick.y_ref - (y0 + v * T)) < 1e-9
    assert abs(tick.u - u_held) < 5.0  # bumpless
    ref_1 = tick.y_ref
    speed = (loop.step(422 * ns, y0 + 2 * v * T).y_ref - ref_1) / T
    assert abs(speed - v) < 0.1 * abs(v), f"blend starts at {speed:.0f} deg/s, joint {v:.0f}"
