"""Control core (no rclpy): ARX model, fuzzy system, AFSMC/SMC/PID, in degrees and kPa."""

from pam_control.core.arx import ArxModel, ArxPlant
from pam_control.core.controllers import (
    JointController,
    NonFiniteMeasurementError,
    PidController,
    SlidingModeController,
    make_afsmc,
    make_smc,
)
from pam_control.core.fuzzy import FuzzySystem

__all__ = [
    "ArxModel",
    "ArxPlant",
    "FuzzySystem",
    "JointController",
    "NonFiniteMeasurementError",
    "PidController",
    "SlidingModeController",
    "make_afsmc",
    "make_smc",
]
