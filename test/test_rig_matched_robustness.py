"""Issue 9: the rig-matched law stays stable when its model is off from the rig.

Offline, on the ``realistic`` and ``slow`` rigs (regulator dead time and lag, friction and
backlash): the law runs on the identified model with its dead time and lag scaled by 0.5 and
1.5 (at least ±10 ms) and its gain (b) by 0.6 and 1.4, every corner of that box; each run
must not diverge and keep the RMSE after settling below 5 deg.

With :data:`~pam_control.core.rh_smc.ROBUST_SETTINGS` (the settings the identify tool
recommends for a model that may be this far off) every corner holds. The tracking defaults
do not: with the model's gain at x0.6 (the law then pushes 1.7 times too hard) they diverge
in 2 of the 8 corners on ``realistic`` (with the dead time x0.5); the test pins that down
too, so a change of the defaults shows up here. The experimental input-gain estimate (issue
10, ``gain_memory`` > 0, off by default) holds one of the two (lag x0.5) and not the other
(lag x1.5: the joint hits its end stop 0.43 s after the start, before the rate-limited
estimate has moved far), and the other 14 corners of both rigs at RMSE 1.0-1.6 deg. On
``slow`` the defaults hold all 8 since its identification excites the joint fully (a
follow-up pilot); on the model of the under-excited experiment before they diverged in 2
(with the lag x1.5).
"""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from pam_control.core.rh_smc import ROBUST_SETTINGS
from pam_control.core.trajectories import make_trajectory
from pam_control.experiments.offline import build_controller, identified_model
from pam_control.rig.physics import RigModel
from pam_control.rig.presets import load_preset
from pam_control.sim.closed_loop import simulate

CORNERS = list(itertools.product((0.5, 1.5), (0.5, 1.5), (0.6, 1.4)))
ROBUST = {f"rh_afsmc.{k}": v for k, v in ROBUST_SETTINGS.items()}


def _run(preset: str, dead: float, lag: float, gain: float, **settings: object) -> tuple:
    model = identified_model(preset)
    wrong = {**model, "model.dead_time": model["model.dead_time"] * dead,
             "model.lag_tau": model["model.lag_tau"] * lag,
             "model.b": [gain * v for v in model["model.b"]]}
    result = simulate(build_controller("rh_afsmc", **wrong, **settings),
                      RigModel(load_preset(preset), seed=0),
                      make_trajectory("sine", amplitude=20.0, frequency=0.5), 12.0)
    settled = result.t >= 4.0
    return result.diverged, math.sqrt(float(np.mean(result.e[settled] ** 2)))


@pytest.mark.parametrize("preset", ["realistic", "slow"])
def test_robust_settings_hold_every_corner_of_the_model_error_box(preset: str) -> None:
    model = identified_model(preset)
    assert min(model["model.dead_time"], model["model.lag_tau"]) * 0.5 >= 0.0074
    for dead, lag, gain in CORNERS:
        diverged, rmse = _run(preset, dead, lag, gain, **ROBUST)
        assert not diverged and rmse < 5.0, (preset, dead, lag, gain, rmse)


def test_tracking_defaults_miss_two_corners_with_too_low_a_model_gain() -> None:
    failed = [c for c in CORNERS if _run("realistic", *c)[0]]
    assert failed == [(0.5, 0.5, 0.6), (0.5, 1.5, 0.6)]


def test_the_gain_estimate_holds_one_of_them_and_misses_the_other() -> None:
    """The experimental input-gain estimate (off by default) on those two corners."""
    on = {"rh_afsmc.gain_memory": 2.0}
    diverged, rmse = _run("realistic", 0.5, 0.5, 0.6, **on)
    assert not diverged and rmse < 2.0
    assert _run("realistic", 0.5, 1.5, 0.6, **on)[0]
