"""Unit conversion constants between the ROS boundary (SI) and the controller model.

Topics carry SI units (rad, Pa, REP 103). The ARX model of Table 1 was identified with the
angle in degrees and the pressure difference in kPa, so the control core works in those units
and the nodes convert once, at the boundary, with these constants only.
"""

from __future__ import annotations

import math

DEG_PER_RAD: float = 180.0 / math.pi
"""Degrees per radian."""

RAD_PER_DEG: float = math.pi / 180.0
"""Radians per degree."""

PA_PER_KPA: float = 1000.0
"""Pascals per kilopascal."""

KPA_PER_PA: float = 1.0 / PA_PER_KPA
"""Kilopascals per pascal."""

P0_PA: float = 200e3
"""Initial (mean) muscle pressure :math:`P_0` of Eq. 1 [Pa] (0.2 MPa)."""

P0_KPA: float = 200.0
"""Initial (mean) muscle pressure :math:`P_0` of Eq. 1 [kPa]."""

__all__ = ["DEG_PER_RAD", "KPA_PER_PA", "P0_KPA", "P0_PA", "PA_PER_KPA", "RAD_PER_DEG"]
