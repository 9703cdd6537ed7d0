"""The layout of the controller's ``~/state`` stream: one home for its columns.

``afsmc_controller`` publishes one ``std_msgs/Float64MultiArray`` per sample; its first
:data:`STATE_FIELDS` columns are fixed (SI units), the rule consequents ``D_1 … D_N`` [rad]
of an adaptive mode follow (NaN otherwise). The recorder, the experiments' graph mode and the
tests read columns by name through :data:`COL` or :func:`columns`, never by a literal index.
"""

from __future__ import annotations

import math
from collections.abc import MutableSequence, Sequence
from types import SimpleNamespace
from typing import Any

import numpy as np

from pam_control.core.units import PA_PER_KPA, RAD_PER_DEG

__all__ = ["COL", "MODE_INDEX_STOPPED", "STATE_FIELDS", "columns", "fill_state", "labels"]

STATE_FIELDS: tuple[str, ...] = (
    "t_sample_s", "y_ref_rad", "y_rad", "e_rad", "s_rad", "p_hat_rad", "u_pa", "latency_s",
    "mode_index",
)
"""The fixed ``~/state`` columns: sample stamp [s], reference, angle, error, sliding variable,
disturbance estimate [rad], command ΔP [Pa], sample->command latency [s], mode index (registry
order; :data:`MODE_INDEX_STOPPED` while the protective stop is latched)."""

COL = SimpleNamespace(**{name.rsplit("_", 1)[0] if name != "mode_index" else "mode": i
                         for i, name in enumerate(STATE_FIELDS)})
"""Column index by short name: ``COL.t_sample``, ``COL.y_ref``, ``COL.y``, ``COL.e``,
``COL.s``, ``COL.p_hat``, ``COL.u``, ``COL.latency``, ``COL.mode``."""

MODE_INDEX_STOPPED = -1.0
"""``mode_index`` while the protective stop is latched (the stop ramp is being published)."""


def labels(n_rules: int) -> list[str]:
    """Column labels of a state row with ``n_rules`` consequents."""
    return [*STATE_FIELDS, *(f"D_{i + 1}_rad" for i in range(n_rules))]


def fill_state(row: MutableSequence[float], t_ns: int, y_ref_deg: float, y_deg: float,
               controller: Any, u_kpa: float, latency_ns: int, mode_index: float) -> None:
    """Fill one state row in place (SI units) from the loop's values in model units.

    ``controller`` is the active law (its ``e``, ``s``, ``p_hat`` [deg] and, if adaptive,
    ``D`` [deg] are read); ``None`` (a stop) leaves e, s, p̂ and D as NaN.
    """
    n0 = len(STATE_FIELDS)
    row[COL.t_sample] = t_ns * 1e-9
    row[COL.y_ref] = y_ref_deg * RAD_PER_DEG
    row[COL.y] = y_deg * RAD_PER_DEG
    row[COL.u] = u_kpa * PA_PER_KPA
    row[COL.latency] = latency_ns * 1e-9
    row[COL.mode] = mode_index
    if controller is None:
        for i in (COL.e, COL.s, COL.p_hat, *range(n0, len(row))):
            row[i] = math.nan
        return
    row[COL.e] = controller.e * RAD_PER_DEG
    row[COL.s] = controller.s * RAD_PER_DEG
    row[COL.p_hat] = controller.p_hat * RAD_PER_DEG
    d = getattr(controller, "D", None) if getattr(controller, "adaptive", False) else None
    if d is None:
        for i in range(n0, len(row)):
            row[i] = math.nan
    else:
        for i, di in enumerate(d.tolist()[: len(row) - n0]):
            row[n0 + i] = di * RAD_PER_DEG


def columns(rows: Sequence[Sequence[float]] | np.ndarray) -> dict[str, np.ndarray]:
    """Return the fixed columns of recorded rows by short name (see :data:`COL`)."""
    arr = np.asarray(rows, dtype=float).reshape(-1, len(STATE_FIELDS)) if len(rows) == 0 \
        else np.asarray(rows, dtype=float)[:, : len(STATE_FIELDS)]
    return {name: arr[:, i] for name, i in vars(COL).items()}
