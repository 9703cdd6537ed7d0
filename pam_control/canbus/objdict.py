"""Object dictionaries (EDS/DCF) of the joint's two CAN modules, on the ``canopen`` package.

The package ships one EDS per module the fake rig emulates (``config/eds/``):

* ``pam_valve_module.eds``: CiA 401 analogue outputs 0x6411:01/02 (set P1, P2) in RPDO1,
  analogue inputs 0x6401:01/02 (measured P1, P2) and the status byte 0x2000 in TPDO1;
* ``pam_adc_module.eds``: potentiometer counts 0x2100, sequence 0x2101, status 0x2102 in
  TPDO1;

both with the CiA 301 communication objects the drivers configure over SDO (0x1017 heartbeat
producer time, 0x1018 identity, 0x1400/0x1600 RPDO1, 0x1800/0x1A00 TPDO1; RPDO event timer =
deadline at 0x1400:05). Their default PDO mappings are the fixed frame layouts of
``msg_docs/can_protocol.md`` (the hot path's hand-written codec): :data:`PDO_LAYOUTS` is what
any mapping (the package's EDS or a rig owner's DCF) must produce, in bits per field.

Nothing here imports rclpy.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    import canopen

__all__ = [
    "ADC", "ADC_PRODUCT_CODE", "EDS_FILES", "FALLBACK_RAMP_OBJECT", "HEARTBEAT_TIME", "IDENTITY",
    "KINDS", "PDO_LAYOUTS", "RPDO1_COMM", "RPDO1_MAP", "SYNC_COB_ID", "TPDO1_COMM", "TPDO1_MAP",
    "VALVE", "VALVE_PRODUCT_CODE", "VENDOR_ID", "abort_text", "default_eds", "eds_dir", "load_od",
    "mapping_entries", "mapping_layout", "od_value",
]

VALVE, ADC = "valve", "adc"
KINDS = (VALVE, ADC)
EDS_FILES = {VALVE: "pam_valve_module.eds", ADC: "pam_adc_module.eds"}
"""File names of the package's EDS under ``config/eds/``."""

VENDOR_ID = 0x0050414D
"""0x1018:01 of the emulated modules (a placeholder, not a CiA-assigned vendor id)."""
VALVE_PRODUCT_CODE = 0x00000401
"""0x1018:02 of the emulated valve module."""
ADC_PRODUCT_CODE = 0x00000402
"""0x1018:02 of the emulated ADC module."""

SYNC_COB_ID = 0x1005
HEARTBEAT_TIME = 0x1017
"""Producer heartbeat time [ms], UNSIGNED16, 0 = off."""
IDENTITY = 0x1018
RPDO1_COMM = 0x1400
"""RPDO1 communication: sub 1 COB-ID, sub 2 transmission type, sub 5 event timer [ms]."""
RPDO1_MAP = 0x1600
TPDO1_COMM = 0x1800
"""TPDO1 communication: sub 1 COB-ID, sub 2 transmission type, sub 3 inhibit, sub 5 timer."""
TPDO1_MAP = 0x1A00
FALLBACK_RAMP_OBJECT = 0x2001
"""Valve module (manufacturer object): rate of its fallback ramp to the safe output [Pa/s per
channel], UNSIGNED32, 0 = step (the module's 'output ramp' beside CiA 401's error value)."""

PDO_LAYOUTS: dict[tuple[str, int], tuple[int, ...]] = {
    (VALVE, RPDO1_MAP): (16, 16),
    (VALVE, TPDO1_MAP): (16, 16, 8),
    (ADC, TPDO1_MAP): (16, 8, 8),
}
"""Field widths [bit] each mapping must produce: the frame layouts of the hand-written codec
(valve RPDO1: set P1, P2; valve TPDO1: measured P1, P2, status; ADC TPDO1: counts, sequence,
status)."""

_ABORT_TEXT = {
    0x05030000: "toggle bit not alternated",
    0x05040000: "SDO protocol timed out",
    0x05040001: "client/server command specifier not valid or unknown",
    0x05040005: "out of memory",
    0x06010000: "unsupported access to an object",
    0x06010001: "attempt to read a write-only object",
    0x06010002: "attempt to write a read-only object",
    0x06020000: "object does not exist in the object dictionary",
    0x06040041: "object cannot be mapped to the PDO",
    0x06040042: "the number and length of the objects to be mapped would exceed the PDO length",
    0x06040043: "general parameter incompatibility",
    0x06040047: "general internal incompatibility in the device",
    0x06060000: "access failed due to a hardware error",
    0x06070010: "data type does not match, length of service parameter does not match",
    0x06070012: "data type does not match, length of service parameter too high",
    0x06070013: "data type does not match, length of service parameter too low",
    0x06090011: "sub-index does not exist",
    0x06090030: "invalid value for parameter (value range exceeded)",
    0x06090031: "value of parameter written too high",
    0x06090032: "value of parameter written too low",
    0x06090036: "maximum value is less than minimum value",
    0x060A0023: "resource not available: SDO connection",
    0x08000000: "general error",
    0x08000020: "data cannot be transferred or stored to the application",
    0x08000021: "data cannot be transferred or stored to the application because of local "
                "control",
    0x08000022: "data cannot be transferred or stored to the application because of the "
                "present device state",
    0x08000023: "object dictionary dynamic generation failed or no object dictionary present",
    0x08000024: "no data available",
}


def abort_text(code: int) -> str:
    """Meaning of a CiA 301 SDO abort code, e.g. ``0x06010002`` -> 'attempt to write a ...'."""
    return _ABORT_TEXT.get(code, "unknown abort code (see the module's manual)")


def eds_dir() -> Path:
    """Directory of the package's EDS files: the source tree's, else the installed share."""
    source = Path(__file__).resolve().parents[2] / "config" / "eds"
    if source.is_dir():
        return source
    from ament_index_python.packages import get_package_share_directory

    return Path(get_package_share_directory("pam_control")) / "config" / "eds"


def default_eds(kind: str) -> Path:
    """Path of the package's EDS of module ``kind`` (``"valve"`` or ``"adc"``)."""
    if kind not in EDS_FILES:
        raise ValueError(f"module kind must be one of {KINDS}, got {kind!r}")
    return eds_dir() / EDS_FILES[kind]


def load_od(path: str | os.PathLike[str], node_id: int) -> canopen.ObjectDictionary:
    """Load an EDS or DCF with ``canopen.import_od`` for ``node_id`` ($NODEID resolved).

    Raises
    ------
    ValueError
        The file is missing or not a readable EDS/DCF (the message names the file and why).
    """
    import canopen

    p = Path(path)
    if not p.is_file():
        raise ValueError(f"EDS/DCF file {str(p)!r} does not exist")
    try:
        return canopen.import_od(str(p), node_id)
    except Exception as exc:  # noqa: BLE001 - configparser/ValueError/KeyError of a bad file
        raise ValueError(f"EDS/DCF file {str(p)!r} cannot be read: "
                         f"{type(exc).__name__}: {exc}") from exc


def od_value(od: canopen.ObjectDictionary, index: int, subindex: int = 0) -> Any:
    """Return the value a DCF/EDS gives an object: ParameterValue, else DefaultValue.

    Raises
    ------
    KeyError
        The object is not in the dictionary (message names it).
    """
    import canopen

    try:
        obj = od[index]
        if not isinstance(obj, canopen.objectdictionary.ODVariable):
            obj = obj[subindex]
    except KeyError:
        raise KeyError(f"object {index:#06x}:{subindex:02x} is not in the EDS/DCF") from None
    return obj.value if obj.value is not None else obj.default


def mapping_entries(od: canopen.ObjectDictionary, map_index: int) -> tuple[int, ...]:
    """Return the mapping entries (``index << 16 | sub << 8 | bits``) an EDS/DCF gives a PDO."""
    n = int(od_value(od, map_index, 0))
    return tuple(int(od_value(od, map_index, s)) for s in range(1, n + 1))


def mapping_layout(entries: tuple[int, ...]) -> tuple[int, ...]:
    """Field widths [bit] of a mapping (dummy entries included: they pad the frame)."""
    return tuple(e & 0xFF for e in entries)
