"""Parameter specifications: one declaration per parameter, free of rclpy.

A :class:`ParamSpec` names a parameter, its default (whose type is the parameter's type), its
units, range or choices and an optional check. The node layer turns it into a ROS descriptor
(:func:`pam_control.nodes.params.descriptor`), ``--help`` lists it (:func:`describe_specs`),
the YAML test checks ``config/*.yaml`` against it, and the controller registry
(:mod:`pam_control.core.registry`) carries the specs of each controller mode.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from typing import Any

__all__ = ["ParamSpec", "describe_specs", "flatten_params", "unique_specs"]


@dataclass(frozen=True)
class ParamSpec:
    """One declared parameter.

    Attributes
    ----------
    name, default, description
        As declared; the default's type is the parameter's type.
    range
        Inclusive ``(low, high)`` for numbers, enforced by rclpy and shown in the descriptor.
    choices
        Allowed values of a string parameter.
    check
        Extra validation: returns ``None`` if ``value`` is fine, else the reason it is refused.
    read_only
        Structural and safety parameters that only change on reconfigure/restart.
    units
        Units shown in the description (SI on topics; model units where stated).
    """

    name: str
    default: Any
    description: str
    range: tuple[float, float] | None = None
    choices: tuple[str, ...] | None = None
    check: Callable[[Any], str | None] | None = None
    read_only: bool = False
    units: str = ""

    def text(self) -> str:
        """Return the description with units and choices, as shown by ``ros2 param describe``."""
        text = self.description + (f" [{self.units}]" if self.units else "")
        if self.choices:
            text += f" (one of: {', '.join(self.choices)})"
        return text

    def validate(self, value: Any) -> str | None:
        """Return why ``value`` is refused for this parameter, or ``None``."""
        if isinstance(value, float) and not math.isfinite(value):
            return f"{self.name} must be finite, got {value}"
        if self.range is not None and isinstance(value, (int, float)) \
                and not isinstance(value, bool):
            low, high = self.range
            if not low <= value <= high:
                return f"{self.name} must be in [{low}, {high}], got {value}"
        if self.choices is not None and value not in self.choices:
            return f"{self.name} must be one of {list(self.choices)}, got {value!r}"
        if self.check is not None:
            return self.check(value)
        return None


def unique_specs(specs: Iterable[ParamSpec]) -> tuple[ParamSpec, ...]:
    """Return the specs in order, each name once.

    Raises
    ------
    ValueError
        If two different specs share a name.
    """
    seen: dict[str, ParamSpec] = {}
    for spec in specs:
        old = seen.get(spec.name)
        if old is not None and old != spec:
            raise ValueError(f"parameter {spec.name!r} is declared twice, differently")
        seen.setdefault(spec.name, spec)
    return tuple(seen.values())


def describe_specs(specs: Iterable[ParamSpec]) -> str:
    """Human-readable parameter list (used by ``--help`` without starting rclpy)."""
    lines = []
    for spec in specs:
        extra = f" range [{spec.range[0]}, {spec.range[1]}]" if spec.range else ""
        if spec.choices:
            extra += f" choices {list(spec.choices)}"
        unit = f" [{spec.units}]" if spec.units else ""
        ro = " read-only" if spec.read_only else ""
        lines.append(f"  {spec.name} (default {spec.default!r}){unit}{extra}{ro}")
        lines.append(f"      {spec.description}")
    return "\n".join(lines)


def flatten_params(tree: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    """Flatten a ``ros__parameters`` mapping to dotted names (``{"a": {"b": 1}}`` -> ``a.b``)."""
    flat: dict[str, Any] = {}
    for key, value in tree.items():
        if isinstance(value, dict):
            flat.update(flatten_params(value, f"{prefix}{key}."))
        else:
            flat[f"{prefix}{key}"] = value
    return flat
