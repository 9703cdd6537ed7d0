"""Rig presets from ``config/rig_presets.yaml``, with validated overrides.

A preset is a set of :class:`~pam_control.rig.physics.RigParams` values, optionally built on a
``base`` preset. :func:`load_preset` merges ``base`` chains, then the caller's overrides,
checks every key and type, and builds the (range-checked) :class:`RigParams`. Every problem
raises ``ValueError`` naming the preset or key.
"""

from __future__ import annotations

import dataclasses
import math
import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import yaml

from pam_control.rig.physics import RigParams

PRESET_NAMES: tuple[str, ...] = (
    "paper", "paper_load", "realistic", "realistic_load", "slow", "slow_load")
"""The presets shipped in ``config/rig_presets.yaml``."""

PRESETS_FILE = "rig_presets.yaml"
"""File name of the presets under the package's ``config/`` directory."""

_FIELD_TYPES: dict[str, str] = {f.name: str(f.type) for f in dataclasses.fields(RigParams)}


def default_presets_path() -> Path:
    """Locate ``rig_presets.yaml``: source checkout first, then the installed share directory.

    Raises
    ------
    FileNotFoundError
        If neither exists.
    """
    source = Path(__file__).resolve().parents[2] / "config" / PRESETS_FILE
    if source.is_file():
        return source
    try:
        from ament_index_python.packages import get_package_share_directory

        installed = Path(get_package_share_directory("pam_control")) / "config" / PRESETS_FILE
    except (ImportError, LookupError, ValueError) as exc:
        raise FileNotFoundError(f"{PRESETS_FILE} not found next to the sources ({source})") from exc
    if installed.is_file():
        return installed
    raise FileNotFoundError(f"{PRESETS_FILE} not found at {source} or {installed}")


def read_presets(path: str | os.PathLike[str] | None = None) -> dict[str, dict[str, Any]]:
    """Read the raw preset table ``{name: {"base": ..., "description": ..., "params": ...}}``.

    Parameters
    ----------
    path : str or path-like, optional
        YAML file (default :func:`default_presets_path`).

    Returns
    -------
    dict
        The presets as written (not merged, not validated beyond structure).
    """
    file = Path(path) if path is not None else default_presets_path()
    with file.open(encoding="utf-8") as stream:
        doc = yaml.safe_load(stream)
    if not isinstance(doc, dict) or not isinstance(doc.get("presets"), dict):
        raise ValueError(f"{file}: expected a top-level 'presets' mapping")
    presets: dict[str, dict[str, Any]] = {}
    for name, entry in doc["presets"].items():
        if not isinstance(entry, dict):
            raise ValueError(f"{file}: preset {name!r} must be a mapping")
        unknown = set(entry) - {"base", "description", "params"}
        if unknown:
            raise ValueError(f"{file}: preset {name!r} has unknown entries {sorted(unknown)}")
        params = entry.get("params") or {}
        if not isinstance(params, dict):
            raise ValueError(f"{file}: preset {name!r}: 'params' must be a mapping")
        presets[str(name)] = {
            "base": entry.get("base"),
            "description": str(entry.get("description", "")),
            "params": dict(params),
        }
    return presets


def preset_description(name: str, path: str | os.PathLike[str] | None = None) -> str:
    """Return what preset ``name`` is for (its ``description`` in the YAML file)."""
    presets = read_presets(path)
    if name not in presets:
        raise ValueError(f"unknown rig preset {name!r}; known: {sorted(presets)}")
    return presets[name]["description"]


def check_value(key: str, value: object) -> float | int | bool:
    """Check one parameter value against the :class:`RigParams` field ``key``.

    Parameters
    ----------
    key : str
        Field name.
    value : object
        Candidate value.

    Returns
    -------
    float, int or bool
        The value, converted to ``float`` for real-valued fields.

    Raises
    ------
    ValueError
        Unknown key, wrong type or non-finite value; the message names ``key``.
    """
    kind = _FIELD_TYPES.get(key)
    if kind is None:
        raise ValueError(f"unknown rig parameter {key!r}")
    if kind == "bool":
        if not isinstance(value, bool):
            raise ValueError(f"rig parameter {key!r} must be a bool, got {value!r}")
        return value
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ValueError(f"rig parameter {key!r} must be a number, got {value!r}")
    if kind == "int":
        if not isinstance(value, int):
            raise ValueError(f"rig parameter {key!r} must be an int, got {value!r}")
        return value
    if not math.isfinite(value):
        raise ValueError(f"rig parameter {key!r} must be finite, got {value!r}")
    return float(value)


def load_preset(
    name: str,
    overrides: Mapping[str, object] | None = None,
    path: str | os.PathLike[str] | None = None,
) -> RigParams:
    """Build the :class:`RigParams` of preset ``name`` with ``overrides`` applied.

    Parameters
    ----------
    name : str
        Preset name, e.g. ``"paper"``, ``"paper_load"``, ``"realistic"``,
        ``"realistic_load"``, ``"slow"``, ``"slow_load"``.
    overrides : mapping, optional
        ``{field: value}`` applied last (SI units, see :class:`RigParams`).
    path : str or path-like, optional
        Presets file (default :func:`default_presets_path`).

    Returns
    -------
    RigParams
        The validated parameters.

    Raises
    ------
    ValueError
        Unknown preset, unknown key, wrong type, non-finite or out-of-range value (the
        message names the preset or key), or a ``base`` cycle.
    """
    presets = read_presets(path)
    if name not in presets:
        raise ValueError(f"unknown rig preset {name!r}; known: {sorted(presets)}")
    chain: list[str] = []
    current: str | None = name
    while current is not None:
        if current in chain:
            raise ValueError(f"rig preset {name!r}: base cycle {' -> '.join([*chain, current])}")
        if current not in presets:
            raise ValueError(f"rig preset {chain[-1]!r}: unknown base preset {current!r}")
        chain.append(current)
        current = presets[current]["base"]
    values: dict[str, float | int | bool] = {}
    for preset in reversed(chain):
        for key, value in presets[preset]["params"].items():
            try:
                values[key] = check_value(key, value)
            except ValueError as exc:
                raise ValueError(f"rig preset {preset!r}: {exc}") from exc
    for key, value in (overrides or {}).items():
        values[str(key)] = check_value(str(key), value)
    try:
        return RigParams(**values)  # type: ignore[arg-type]
    except ValueError as exc:
        raise ValueError(f"rig preset {name!r}: {exc}") from exc


__all__ = [
    "PRESET_NAMES",
    "check_value",
    "default_presets_path",
    "load_preset",
    "preset_description",
    "read_presets",
]
