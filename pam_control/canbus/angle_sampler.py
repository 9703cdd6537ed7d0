r"""The angle sensor without ROS: its parameters, the sample check, calibration and counters.

:data:`ANGLE_SENSOR_PARAMS` is the ``ParamSpec`` table of ``angle_sensor`` without the shared
``can.*`` specs (the node appends those: ``pam_control.nodes.can_params``); :func:`cross_check`
and :func:`calibration_change_error` are its checks. :class:`AngleSampler` takes each ADC
answer: a missing, flagged or out-of-range reading is a :class:`Miss` (counted, with the level
to report); a good one is calibrated by :class:`pam_control.core.joint.AdcCalibration`

.. math:: \theta = d \, (c - c_0) \, k

and its velocity filtered by :class:`pam_control.core.velocity_filter.VelocityFilter`.
The node (``pam_control.nodes.angle_sensor``) owns the bus, the timers and the messages.
Details: ``msg_docs/angle_sensor.md``.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, NamedTuple

from pam_control.canbus.client import AdcReading
from pam_control.canbus.codec import ADC_STATUS_OVERRANGE, ADC_STATUS_SENSOR_FAULT
from pam_control.core.joint import AdcCalibration
from pam_control.core.params import ParamSpec
from pam_control.core.velocity_filter import VelocityFilter

__all__ = ["ANGLE_SENSOR_PARAMS", "CALIBRATION_KEYS", "MISS_KINDS", "RAD_PER_COUNT",
           "AngleSampler", "Miss", "calibration", "calibration_change_error", "cross_check"]

RAD_PER_COUNT = 4.71238898038469 / 4096
"""Default calibration: 270 deg potentiometer over 4096 counts (rig preset ``paper``)."""
MISS_KINDS = ("timeout", "invalid", "out_of_range", "bus_error")
"""Why a sample was not published (``/diagnostics`` ``misses.<kind>``)."""
CALIBRATION_KEYS = ("calibration.offset_counts", "calibration.rad_per_count",
                    "calibration.direction")
"""Parameters that map counts to the angle: changing one under closed loop steps θ or flips
the feedback's sign, so they change only while the sensor is inactive."""
_BAD_STATUS = ADC_STATUS_OVERRANGE | ADC_STATUS_SENSOR_FAULT


def _check_direction(value: int) -> str | None:
    return None if value in (1, -1) else f"calibration.direction must be +1 or -1, got {value}"


ANGLE_SENSOR_PARAMS: tuple[ParamSpec, ...] = (
    ParamSpec("autostart", True, "configure + activate at start; false: a lifecycle manager "
              "(bringup) drives the transitions", read_only=True),
    ParamSpec("joint_name", "pam_joint", "JointState.name[0]", read_only=True),
    ParamSpec("sample_period", 0.005, "sampling period T (steady-clock timer)",
              range=(5e-4, 1.0), units="s", read_only=True),
    ParamSpec("sample_timeout", 0.002, "longest wait for the ADC answer to a SYNC",
              range=(1e-4, 0.5), units="s"),
    ParamSpec("calibration.offset_counts", 2048.0, "ADC counts at theta = 0",
              range=(0.0, 65535.0), units="counts"),
    ParamSpec("calibration.rad_per_count", RAD_PER_COUNT, "angle per ADC count",
              range=(1e-9, 1.0), units="rad/count"),
    ParamSpec("calibration.direction", 1, "+1 or -1: sign of theta per count",
              check=_check_direction),
    ParamSpec("calibration.min_counts", 1, "lowest plausible reading (the rails mean an open or "
              "shorted wiper)", range=(0, 65535), units="counts"),
    ParamSpec("calibration.max_counts", 4094, "highest plausible reading", range=(0, 65535),
              units="counts"),
    ParamSpec("velocity_cutoff", 10.0, "cut-off of the first-order low-pass on the backward "
              "difference that gives JointState.velocity (1 ADC count is 0.23 rad/s raw at "
              "5 ms; 10 Hz: 0.062 rad/s, 16 ms delay)", range=(0.1, 1000.0), units="Hz"),
    ParamSpec("max_consecutive_misses", 3, "consecutive missing/invalid samples before ERROR",
              range=(1, 100000)),
    ParamSpec("heartbeat_timeout", 0.35, "ADC module heartbeat consumer time",
              range=(0.01, 65.0), units="s", read_only=True),
)
"""The angle sensor's own parameters (the node appends the shared ``can.*`` specs)."""


def cross_check(v: Mapping[str, Any]) -> str | None:
    """Return why the angle sensor's (non-CAN) parameter set ``v`` is refused, or ``None``."""
    if v["sample_timeout"] >= v["sample_period"]:
        return f"sample_timeout {v['sample_timeout']} must be < sample_period {v['sample_period']}"
    top = (1 << v["can.adc_bits"]) - 1
    if not v["calibration.min_counts"] < v["calibration.max_counts"] <= top:
        return f"need calibration.min_counts < calibration.max_counts <= {top} (can.adc_bits)"
    return None


def calibration_change_error(active: bool, proposed: Mapping[str, Any],
                             current: Mapping[str, Any]) -> str | None:
    """Refuse calibration changes while active: a step in θ, or a sign flip of the feedback."""
    if not active:
        return None
    changed = [k for k in CALIBRATION_KEYS if proposed[k] != current[k]]
    if not changed:
        return None
    return (f"{', '.join(changed)} can only change while the sensor is inactive "
            "(deactivate it first): under closed loop it would step the angle or "
            "flip the sign of the feedback")


def calibration(values: Mapping[str, Any]) -> AdcCalibration:
    """Return the :class:`~pam_control.core.joint.AdcCalibration` of ``calibration.*``."""
    return AdcCalibration(offset_counts=values["calibration.offset_counts"],
                          rad_per_count=values["calibration.rad_per_count"],
                          direction=values["calibration.direction"])


class Miss(NamedTuple):
    """A sample not published: why, the report line and its level (``"WARN"``/``"ERROR"``)."""

    kind: str
    message: str
    level: str


class AngleSampler:
    """Checks, calibrates and filters the ADC answers; counts samples and misses.

    Parameters
    ----------
    values : mapping
        The node's parameter values (re-read by :meth:`configure`).

    Attributes
    ----------
    samples, consecutive_misses : int
        Published samples; misses since the last published one.
    misses : dict
        Misses by kind (:data:`MISS_KINDS`).
    last_counts, last_theta
        The last published reading [counts] and angle [rad] (-1, 0.0 before the first).
    """

    def __init__(self, values: Mapping[str, Any]) -> None:
        self.samples = self.consecutive_misses = 0
        self.misses = dict.fromkeys(MISS_KINDS, 0)
        self.last_counts = -1
        self.last_theta = 0.0
        self._first = True
        self._reported_misses = 0
        self._velocity = VelocityFilter(values["velocity_cutoff"])
        self.configure(values)

    def configure(self, values: Mapping[str, Any]) -> None:
        """Take the (changed) parameters: timeout, calibration, plausible range, cut-off."""
        self.timeout: float = values["sample_timeout"]
        self.calibration = calibration(values)
        self._cmin, self._cmax = values["calibration.min_counts"], values["calibration.max_counts"]
        self.max_misses: int = values["max_consecutive_misses"]
        self._velocity.cutoff_hz = values["velocity_cutoff"]

    def restart(self) -> None:
        """On activation: the next sample starts the velocity filter afresh."""
        self._first = True
        self.consecutive_misses = 0

    def take(self, stamp_ns: int, reading: AdcReading | None) -> tuple[float, float] | Miss:
        """Return ``(θ [rad], ω [rad/s])`` of the answer to the SYNC at ``stamp_ns``, or a Miss."""
        if reading is None:
            return self.miss("timeout", f"no ADC answer within {self.timeout * 1e3:.1f} ms of "
                             "SYNC")
        if reading.status & _BAD_STATUS:
            return self.miss("invalid", f"ADC status {reading.status:#04x} (sensor "
                             "fault/overrange)")
        counts = reading.counts
        if counts < self._cmin or counts > self._cmax:
            return self.miss("out_of_range", f"ADC counts {counts} outside "
                             f"[{self._cmin}, {self._cmax}]")
        theta = self.calibration.to_rad(counts)
        if self._first:  # first sample since activation
            self._velocity.reset()
            self._first = False
        velocity = self._velocity.update(stamp_ns, theta)
        self.last_theta, self.last_counts = theta, counts
        self.samples += 1
        self.consecutive_misses = 0
        return theta, velocity

    def miss(self, kind: str, message: str) -> Miss:
        """Count a missed sample; ERROR from ``max_consecutive_misses`` in a row (or the bus)."""
        self.misses[kind] += 1
        self.consecutive_misses += 1
        n = self.consecutive_misses
        level = "ERROR" if n >= self.max_misses or kind == "bus_error" else "WARN"
        return Miss(kind, f"sample missed ({n} in a row): {message}", level)

    def status(self, label: str, active: bool, module_lost: bool,
               extra: Mapping[str, Any]) -> tuple[str, str, dict[str, Any]]:
        """Return ``(level, message, values)`` of the periodic ``/diagnostics`` status.

        ``label`` is the lifecycle state, ``module_lost`` the ADC module's heartbeat loss,
        ``extra`` the node's bus values (appended).
        """
        total = sum(self.misses.values())
        new, self._reported_misses = total - self._reported_misses, total
        values: dict[str, Any] = {
            "lifecycle_state": label, "samples": self.samples,
            "consecutive_misses": self.consecutive_misses,
            **{f"misses.{k}": v for k, v in self.misses.items()},
            "last_counts": self.last_counts, "last_theta_rad": self.last_theta, **extra,
        }
        if active and self.consecutive_misses >= self.max_misses:
            return "ERROR", f"no valid angle for {self.consecutive_misses} samples", values
        if active and module_lost:
            return "ERROR", "ADC module heartbeat lost", values
        if new:
            return "WARN", f"{new} samples missed since the last report", values
        return "OK", label, values
