"""The parameters of the ``afsmc_controller`` node, as one table (pure: no rclpy).

The node's own (joint, diagnostics thresholds), the supervisor's
(:data:`~pam_control.core.supervisor.SUPERVISOR_PARAMS`) and the controller registry's
(shared model and timing, then each mode's). Drives the node's declarations, ``--help``,
``config/afsmc_controller.yaml`` and its test.
"""

from __future__ import annotations

from pam_control.core.joint import JOINT_PRESSURE_PARAMS
from pam_control.core.params import ParamSpec
from pam_control.core.registry import REGISTRY, Registry
from pam_control.core.supervisor import SUPERVISOR_PARAMS

__all__ = ["NODE_PARAMS", "node_params"]


def node_params(registry: Registry = REGISTRY) -> tuple[ParamSpec, ...]:
    """Return every parameter: the mode, the node's, the supervisor's, the registry's."""
    mode = ParamSpec("mode", "rh_afsmc", "Active controller mode (registry); switches at runtime "
                     "without a jump (bumpless hand-over)", choices=registry.names)
    return (mode, *NODE_PARAMS, *SUPERVISOR_PARAMS, *registry.specs())


NODE_PARAMS: tuple[ParamSpec, ...] = (
    ParamSpec("joint_name", "pam_joint", "Joint to control in joint_states and reference "
              "(config/joint.yaml, shared by every node)", read_only=True),
    *JOINT_PRESSURE_PARAMS,  # pressure_command = ambient + P0 + dP (config/joint.yaml)
    ParamSpec("sample_timeout", 0.1, "ERROR on /diagnostics when no joint_states arrived "
              "for this long after the first", units="s", range=(0.01, 10.0)),
    ParamSpec("latency_warn", 0.002, "WARN on /diagnostics when the p99 sample->command "
              "latency exceeds this", units="s", range=(1e-6, 1.0)),
    ParamSpec("stats_window", 2000, "Samples kept for the latency / cost percentiles",
              range=(10, 1_000_000), read_only=True),
)

