"""Node parameters from :class:`~pam_control.core.params.ParamSpec` tables, through rclpy.

Every node declares its parameters from a table of specs (description, range, choices, a
validation function), so that the defaults pass the same checks as later changes, ranges show
up in ``ros2 param describe`` and a refused change returns a reason and keeps the old value.
"""

from __future__ import annotations

import array
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

from rcl_interfaces.msg import (
    FloatingPointRange,
    IntegerRange,
    ParameterDescriptor,
    SetParametersResult,
)
from rclpy.node import Node
from rclpy.parameter import Parameter

from pam_control.core.params import ParamSpec, describe_specs

__all__ = ["ParamSpec", "ParameterTable", "config_dir", "describe_specs", "descriptor"]

def config_dir() -> Path:
    """Directory of the package's ``config/*.yaml``: the source tree's, else the installed share."""
    source = Path(__file__).resolve().parents[2] / "config"
    if source.is_dir():
        return source
    from ament_index_python.packages import get_package_share_directory

    return Path(get_package_share_directory("pam_control")) / "config"


def descriptor(spec: ParamSpec) -> ParameterDescriptor:
    """Build the ROS descriptor of ``spec``: description, units, range, read-only flag."""
    desc = ParameterDescriptor(description=spec.text(), read_only=spec.read_only)
    if spec.range is not None and not isinstance(spec.default, bool):
        low, high = spec.range
        if isinstance(spec.default, int):
            desc.integer_range = [IntegerRange(from_value=int(low), to_value=int(high), step=0)]
        elif isinstance(spec.default, float):
            desc.floating_point_range = [
                FloatingPointRange(from_value=float(low), to_value=float(high), step=0.0)]
    return desc


class ParameterTable:
    """Declares a node's :class:`ParamSpec` table and validates every change against it.

    The on-set callback is registered *before* the parameters are declared, so defaults and
    ``--params-file`` values pass the same checks as ``ros2 param set``. ``cross_check`` sees
    the full would-be parameter set and may refuse combinations (``u_min >= u_max``).
    ``on_change`` is called with the accepted ``{name: value}`` after a successful set.
    """

    def __init__(
        self,
        node: Node,
        specs: Iterable[ParamSpec],
        cross_check: Callable[[dict[str, Any]], str | None] | None = None,
        on_change: Callable[[dict[str, Any]], None] | None = None,
    ) -> None:
        self._node = node
        self.specs = {spec.name: spec for spec in specs}
        self._cross_check = cross_check
        self._on_change = on_change
        self._declared = False
        self.values: dict[str, Any] = {}
        # Humble's rclpy has no post-set callbacks: there the accepted change is applied from the
        # (single) validating callback itself.
        self._has_post_set = hasattr(node, "add_post_set_parameters_callback")
        node.add_on_set_parameters_callback(self._validate)
        if self._has_post_set:
            node.add_post_set_parameters_callback(self._after_set)
        for spec in self.specs.values():
            param = node.declare_parameter(spec.name, spec.default, descriptor(spec))
            self.values[spec.name] = param.value
        self._declared = True
        reason = self._cross_check(dict(self.values)) if self._cross_check else None
        if reason:
            raise ValueError(f"{node.get_name()}: invalid parameters: {reason}")

    def __getitem__(self, name: str) -> Any:
        return self.values[name]

    def _validate(self, params: list[Parameter]) -> SetParametersResult:
        proposed = dict(self.values)
        for param in params:
            spec = self.specs.get(param.name)
            if spec is None:
                continue
            value = _coerce_array(spec, param.value)
            if param.type_ == Parameter.Type.INTEGER and isinstance(spec.default, float):
                value = float(value)
            expected = type(spec.default)
            if not isinstance(value, expected) or (
                    isinstance(value, bool) and expected is not bool):
                return SetParametersResult(
                    successful=False,
                    reason=f"{param.name} must be of type {expected.__name__}, "
                           f"got {type(value).__name__}")
            reason = spec.validate(value)
            if reason:
                return SetParametersResult(successful=False, reason=reason)
            proposed[param.name] = value
        if self._declared and self._cross_check is not None:
            reason = self._cross_check(proposed)
            if reason:
                return SetParametersResult(successful=False, reason=reason)
        if not self._has_post_set:
            self._after_set(params)
        return SetParametersResult(successful=True)

    def _after_set(self, params: list[Parameter]) -> None:
        changed = {}
        for param in params:
            if param.name in self.specs:
                value = _coerce_array(self.specs[param.name], param.value)
                if isinstance(self.specs[param.name].default, float):
                    value = float(value)
                self.values[param.name] = value
                changed[param.name] = value
        if changed and self._declared and self._on_change is not None:
            self._on_change(changed)



def _coerce_array(spec: ParamSpec, value: Any) -> Any:
    """Array parameters as a ``list`` (the parameter service delivers ``array.array``).

    For a spec whose default is a list of floats, integer elements become floats.
    """
    if isinstance(spec.default, list) and isinstance(value, (tuple, array.array, list)):
        if spec.default and isinstance(spec.default[0], float):
            return [float(v) if isinstance(v, int) and not isinstance(v, bool) else v
                    for v in value]
        return list(value)
    return value
