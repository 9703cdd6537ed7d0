r"""Joint knowledge with one home: Eq. 1, the angle calibration and the joint description.

* Eq. 1 of the paper: the two muscle pressures from the command,
  :math:`P_1 = P_0 + \Delta P`, :math:`P_2 = P_0 - \Delta P` (:func:`muscle_pressures`).
* The potentiometer calibration :math:`\theta = d\,(c - c_0)\,k` [rad] from ADC counts
  :math:`c` (:class:`AdcCalibration`), used by ``angle_sensor``, the offline loop and the rig
  model's tests alike.
* :class:`JointDescription`: name, range of motion and calibration — the values every node
  reads from ``config/joint.yaml``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

from pam_control.core.units import DEG_PER_RAD

__all__ = [
    "ADC_COUNTS",
    "ADC_OFFSET_COUNTS",
    "AdcCalibration",
    "JointDescription",
    "adc_calibration",
    "joint_index",
    "muscle_pressures",
]

ADC_COUNTS = 4096
"""Counts over the potentiometer's electrical range (12-bit ADC), the package default."""
ADC_OFFSET_COUNTS = 2048
"""ADC counts at θ = 0, the package default."""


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
    """

    name: str = "pam_joint"
    limit: float = 1.0
    calibration: AdcCalibration = field(default_factory=AdcCalibration)

    def __post_init__(self) -> None:
        if not self.name.strip():
            raise ValueError("joint name must not be empty")
        if not (math.isfinite(self.limit) and self.limit > 0.0):
            raise ValueError(f"joint limit must be a positive angle [rad], got {self.limit}")
