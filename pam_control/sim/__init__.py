"""Offline simulation: controller and rig model in simulated time (never imports rclpy)."""

from __future__ import annotations

from pam_control.sim.closed_loop import AdcCalibration, LoadStep, SimResult, simulate

__all__ = ["AdcCalibration", "LoadStep", "SimResult", "simulate"]
