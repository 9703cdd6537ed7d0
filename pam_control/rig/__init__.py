"""Simulated PAM joint rig: physics, presets and wall-clock co-simulation (never imports rclpy).

See ``msg_docs/rig_model.md`` for the model, its parameters and the presets.
"""

from __future__ import annotations

from pam_control.rig.cosim import RealtimeRig
from pam_control.rig.physics import LinearisedRig, RigModel, RigParams, dynamics, linearise
from pam_control.rig.presets import PRESET_NAMES, load_preset

__all__ = [
    "PRESET_NAMES",
    "LinearisedRig",
    "RealtimeRig",
    "RigModel",
    "RigParams",
    "dynamics",
    "linearise",
    "load_preset",
]
