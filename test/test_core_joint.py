"""The joint description's pressures: pressure_command <-> ΔP in closed form (no ROS)."""

from __future__ import annotations

import pytest

from pam_control.core.joint import (
    AMBIENT_PA,
    JOINT_PRESSURE_PARAMS,
    JointDescription,
    command_pressure,
    delta_pressure,
    muscle_pressures,
    pressure_joint,
)
from pam_control.core.units import P0_PA


def test_command_pressure_is_muscle_1s_absolute_set_pressure() -> None:
    joint = JointDescription(p0=180e3, ambient_pressure=95e3)
    for dp in (-180e3, -12.5e3, 0.0, 42e3, 180e3):
        p1_abs = command_pressure(dp, joint)
        assert p1_abs == 95e3 + 180e3 + dp  # ambient + P0 + dP (Eq. 1's P1, absolute)
        assert p1_abs - joint.ambient_pressure == muscle_pressures(dp, joint.p0)[0]
        assert delta_pressure(p1_abs, joint) == pytest.approx(dp, abs=1e-9)
        assert p1_abs >= joint.ambient_pressure  # |dP| <= P0: never below ambient


def test_defaults_and_the_description_from_parameters() -> None:
    joint = JointDescription()
    assert (joint.p0, joint.ambient_pressure) == (P0_PA, AMBIENT_PA) == (200e3, 101325.0)
    assert command_pressure(0.0, joint) == 301325.0
    assert {s.name: s.default for s in JOINT_PRESSURE_PARAMS} == {
        "joint.p0": 200e3, "joint.ambient_pressure": 101325.0}
    given = pressure_joint({"joint_name": "knee", "joint.p0": 150e3,
                            "joint.ambient_pressure": 1e5, "other": 1})
    assert (given.name, given.p0, given.ambient_pressure) == ("knee", 150e3, 1e5)
    assert pressure_joint({}) == JointDescription()


@pytest.mark.parametrize("field", ["p0", "ambient_pressure"])
@pytest.mark.parametrize("value", [0.0, -1.0, float("nan"), float("inf")])
def test_non_physical_pressures_are_refused(field: str, value: float) -> None:
    with pytest.raises(ValueError, match=field):
        JointDescription(**{field: value})
