r"""Joint knowledge with one home: Eq. 1, the angle calibration and the joint description.

* Eq. 1 of the paper: the two muscle pressures from the command,
  :math:`P_1 = P_0 + \Delta P`, :math:`P_2 = P_0 - \Delta P` (:func:`muscle_pressures`).
* The potentiometer calibration :math:`\theta = d\,(c - c_0)\,k` [rad] from ADC counts
  :math:`c` (:class:`AdcCalibration`), used by ``angle_sensor``, the offline loop and the rig
  model's tests alike.
* :class:`JointDescription`: name, range of motion, calibration, the mean muscle pressure
  :math:`P_0` and the ambient pressure — the values every node reads from ``config/joint.yaml``.
* The pressure on the topics (``sensor_msgs/FluidPressure``: an *absolute* pressure [Pa]):
  ``pressure_command`` and ``valve/applied`` carry muscle 1's absolute set pressure
  :math:`P_{1,abs} = p_{amb} + P_0 + \Delta P` (:func:`command_pressure`); the signed
  :math:`\Delta P` of the control law is :func:`delta_pressure` of it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

from pam_control.core.params import ParamSpec
from pam_control.core.units import DEG_PER_RAD, P0_PA

__all__ = [
    "ADC_COUNTS",
    "ADC_OFFSET_COUNTS",
    "AMBIENT_PA",
    "JOINT_PRESSURE_PARAMS",
    "AdcCalibration",
    "JointDescription",
    "adc_calibration",
    "command_pressure",
    "delta_pressure",
    "joint_index",
    "muscle_pressures",
    "pressure_joint",
]

ADC_COUNTS = 4096
"""Counts over the potentiometer's electrical range (12-bit ADC), the package default."""
ADC_OFFSET_COUNTS = 2048
"""ADC counts at θ = 0, the package default."""
AMBIENT_PA = 101325.0
"""Ambient (atmospheric) pressure [Pa], the package default (ISA sea level)."""

JOINT_PRESSURE_PARAMS: tuple[ParamSpec, ...] = (
    ParamSpec("joint.p0", P0_PA, "mean muscle pressure P0 of Eq. 1 (P1 = P0 + dP, P2 = P0 - dP), "
              "gauge (config/joint.yaml, shared by every node)", range=(1e3, 1e6), units="Pa",
              read_only=True),
    ParamSpec("joint.ambient_pressure", AMBIENT_PA, "ambient pressure: absolute = gauge + this "
              "(config/joint.yaml, shared by every node)", range=(1e3, 2e5), units="Pa",
              read_only=True),
)
"""The joint description's pressures, declared by every node that converts them."""


def joint_index(names: Any, n_positions: int, joint: str) -> int | None:
    """Return the index of ``joint`` in a ``JointState``'s names, or None if it is not there.

    An unnamed message with one position is taken as this joint's (a bare sensor).
    """
    if len(names) == 1 and names[0] == joint or not names and n_positions == 1:
        idx = 0
    elif joint in names:
        idx = list(names).index(joint)
    else:
        return None
    return idx if idx < n_positions else None


def muscle_pressures(dp: float, p0: float) -> tuple[float, float]:
    r"""Eq. 1: :math:`(P_1, P_2) = (P_0 + \Delta P, P_0 - \Delta P)`, in the unit of the inputs."""
    return p0 + dp, p0 - dp


def command_pressure(dp_pa: float, joint: JointDescription) -> float:
    r"""Return muscle 1's absolute set pressure :math:`p_{amb} + P_0 + \Delta P` [Pa] of ``dp_pa``.

    What ``pressure_command`` and ``valve/applied`` carry (Eq. 1 gives :math:`P_2` from it).
    """
    return joint.ambient_pressure + joint.p0 + dp_pa


def delta_pressure(p1_abs_pa: float, joint: JointDescription) -> float:
    r"""Return :math:`\Delta P = P_{1,abs} - p_{amb} - P_0` [Pa] (inverse of command_pressure)."""
    return p1_abs_pa - joint.ambient_pressure - joint.p0


def pressure_joint(values: Any) -> JointDescription:
    """Return the :class:`JointDescription` of a node's parameter values (a mapping).

    Uses ``joint.p0``, ``joint.ambient_pressure`` and, where declared, ``joint_name`` and
    ``joint_limit``; absent keys take the package defaults.
    """
    default = JointDescription()
    return JointDescription(
        name=values.get("joint_name", default.name),
        limit=values.get("joint_limit", default.limit),
        p0=float(values.get("joint.p0", default.p0)),
        ambient_pressure=float(values.get("joint.ambient_pressure", default.ambient_pressure)))


@dataclass(frozen=True)
class AdcCalibration:
    """Counts-to-angle calibration ``θ = direction · (counts − offset_counts) · rad_per_count``.

    Attributes
    ----------
    offset_counts : float
        Counts at θ = 0.
    rad_per_count : float
        Gain [rad/count] (the pot's electrical range over the ADC's counts).
    direction : float
        +1 or −1.
    """

    offset_counts: float = float(ADC_OFFSET_COUNTS)
    rad_per_count: float = math.radians(270.0) / ADC_COUNTS
    direction: float = 1.0

    @property
    def gain_rad(self) -> float:
        """Signed gain ``direction · rad_per_count`` [rad/count]."""
        return self.direction * self.rad_per_count

    def to_rad(self, counts: float) -> float:
        """Return the calibrated angle [rad] of ``counts``."""
        return self.direction * (counts - self.offset_counts) * self.rad_per_count

    def to_deg(self, counts: float) -> float:
        """Return the calibrated angle [deg] of ``counts``."""
        return self.to_rad(counts) * DEG_PER_RAD


def adc_calibration(params: Any) -> AdcCalibration:
    """Return the calibration that matches a rig's potentiometer (``RigParams``), for its sensor.

    Uses ``params.adc_offset_counts``, ``params.rad_per_count`` and ``params.adc_direction``;
    attributes that are absent (or ``params`` None) take the package defaults.
    """
    default = AdcCalibration()
    return AdcCalibration(
        float(getattr(params, "adc_offset_counts", default.offset_counts)),
        float(getattr(params, "rad_per_count", default.rad_per_count)),
        float(getattr(params, "adc_direction", default.direction)),
    )


@dataclass(frozen=True)
class JointDescription:
    """One joint as every node knows it (``config/joint.yaml``).

    Attributes
    ----------
    name : str
        Joint name in ``joint_states`` and trajectories.
    limit : float
        Range of motion ±limit [rad] (protective stop beyond it; references are refused).
    calibration : AdcCalibration
        Potentiometer calibration.
    p0 : float
        Mean muscle pressure :math:`P_0` of Eq. 1, gauge [Pa] (``joint.p0``).
    ambient_pressure : float
        Ambient pressure [Pa] (``joint.ambient_pressure``): absolute = gauge + this.
    """

    name: str = "pam_joint"
    limit: float = 1.0
    calibration: AdcCalibration = field(default_factory=AdcCalibration)
    p0: float = P0_PA
    ambient_pressure: float = AMBIENT_PA

    def __post_init__(self) -> None:
        if not self.name.strip():
            raise ValueError("joint name must not be empty")
        if not (math.isfinite(self.limit) and self.limit > 0.0):
            raise ValueError(f"joint limit must be a positive angle [rad], got {self.limit}")
        for name in ("p0", "ambient_pressure"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"joint {name} must be a positive pressure [Pa], got {value}")
