"""Pure CAN frame codec of the PAM joint's I/O modules (CiA 301 / CiA 401 style).

Nothing here touches a bus: every function works on ``(arbitration_id, data, is_remote)``
and the frame layouts are documented frame by frame in ``msg_docs/can_protocol.md``.

Frames (defaults of :class:`CanConfig`, ``V`` = valve node 0x10, ``A`` = ADC node 0x20):

========  ==========  ===  ==========================================================
COB-ID    name        DLC  payload
========  ==========  ===  ==========================================================
0x000     NMT         2    command (u8), node id (u8, 0 = all)
0x080     SYNC        0/1  optional counter (u8, 1..sync_overflow)
0x080+n   EMCY        8    error code (u16 LE), error register (u8), 5 bytes mfr
0x200+V   valve RPDO1 4    P1 set, P2 set (i16 LE each, ``pressure_pa_per_count`` Pa/count)
0x180+V   valve TPDO1 5    P1 meas, P2 meas (i16 LE each, same scaling), status (u8)
0x180+A   ADC TPDO1   4    counts (u16 LE, 0..2**adc_bits-1), sequence (u8), status (u8)
0x700+n   heartbeat   1    NMT state (u8: 0x00 boot-up, 0x04 stopped, 0x05 operational,
                           0x7F pre-operational)
========  ==========  ===  ==========================================================

Pressures are gauge pressures in Pa on the API side and signed counts on the wire:
``p_pa = count * pressure_pa_per_count`` and ``count = round(p_pa / pressure_pa_per_count)``.
"""

from __future__ import annotations

import math
import struct
from collections import Counter
from dataclasses import asdict, dataclass, fields
from typing import Any, NamedTuple

__all__ = [
    "ADC_STATUS_MODULE_SEQ",
    "ADC_STATUS_ON_REQUEST",
    "ADC_STATUS_OVERRANGE",
    "ADC_STATUS_SENSOR_FAULT",
    "EMCY_ERROR_RESET",
    "EMCY_RPDO_TIMEOUT",
    "FALLBACK_RAMP_MAX_PA_S",
    "FALLBACK_RAMP_PA_S",
    "NMT_ENTER_PRE_OPERATIONAL",
    "NMT_RESET_COMMUNICATION",
    "NMT_RESET_NODE",
    "NMT_START",
    "NMT_STOP",
    "REJECT_REASONS",
    "STATE_BOOTUP",
    "STATE_OPERATIONAL",
    "STATE_PRE_OPERATIONAL",
    "STATE_STOPPED",
    "VALVE_STATUS_P1_CLAMPED",
    "VALVE_STATUS_P2_CLAMPED",
    "VALVE_STATUS_RPDO_TIMEOUT",
    "VALVE_STATUS_SAFE_OUTPUT",
    "VALVE_STATUS_SENSOR_FAULT",
    "AdcRequest",
    "AdcSample",
    "CanConfig",
    "CodecError",
    "Emcy",
    "FrameDecoder",
    "Heartbeat",
    "Nmt",
    "Sync",
    "ValveSetpoints",
    "ValveStatus",
    "decode_adc_sample",
    "decode_emcy",
    "decode_heartbeat",
    "decode_nmt",
    "decode_sync",
    "decode_valve_setpoints",
    "decode_valve_status",
    "encode_adc_request",
    "encode_adc_sample",
    "encode_emcy",
    "encode_heartbeat",
    "encode_nmt",
    "encode_sync",
    "encode_valve_setpoints",
    "encode_valve_status",
    "pressure_to_counts",
]

# --- CiA 301 constants -----------------------------------------------------------------------
NMT_START = 0x01
NMT_STOP = 0x02
NMT_ENTER_PRE_OPERATIONAL = 0x80
NMT_RESET_NODE = 0x81
NMT_RESET_COMMUNICATION = 0x82
_NMT_COMMANDS = frozenset(
    {NMT_START, NMT_STOP, NMT_ENTER_PRE_OPERATIONAL, NMT_RESET_NODE, NMT_RESET_COMMUNICATION}
)

STATE_BOOTUP = 0x00
STATE_STOPPED = 0x04
STATE_OPERATIONAL = 0x05
STATE_PRE_OPERATIONAL = 0x7F
_NMT_STATES = frozenset({STATE_BOOTUP, STATE_STOPPED, STATE_OPERATIONAL, STATE_PRE_OPERATIONAL})

NMT_COB_ID = 0x000
EMCY_BASE = 0x080
TPDO1_BASE = 0x180
RPDO1_BASE = 0x200
HEARTBEAT_BASE = 0x700

EMCY_ERROR_RESET = 0x0000
"""EMCY error code 'error reset / no error' (CiA 301)."""
EMCY_RPDO_TIMEOUT = 0x8250
"""EMCY error code 'RPDO timeout' (CiA 301, communication: protocol error)."""

FALLBACK_RAMP_PA_S = 25e3
"""Default rate [Pa/s] of the valve module's linear fallback ramp: 25 kPa/s ≤
``stop_rate(30 °/s, margin=LINEAR_MARGIN)`` = 25.2 kPa/s, so the joint stays under 30 °/s
(derivation in :mod:`pam_control.canbus.ramp`)."""
FALLBACK_RAMP_MAX_PA_S = 1e8
"""Largest fallback ramp rate [Pa/s] (object 0x2001 is UNSIGNED32 Pa/s; 1e8 is a step)."""

# --- status bits -----------------------------------------------------------------------------
VALVE_STATUS_P1_CLAMPED = 0x01
"""Last P1 setpoint was outside [valve_p_min_pa, valve_p_max_pa] and was clamped."""
VALVE_STATUS_P2_CLAMPED = 0x02
"""Last P2 setpoint was outside [valve_p_min_pa, valve_p_max_pa] and was clamped."""
VALVE_STATUS_SENSOR_FAULT = 0x04
"""An outlet pressure reading was invalid (non-finite / not representable); sent as 0."""
VALVE_STATUS_SAFE_OUTPUT = 0x08
"""Both outputs are at the safe value (no RPDO since operational, or RPDO timeout)."""
VALVE_STATUS_RPDO_TIMEOUT = 0x10
"""The RPDO deadline expired; latched until the next valid RPDO."""

ADC_STATUS_OVERRANGE = 0x01
"""The converter result was outside 0..2**adc_bits-1 and was clamped."""
ADC_STATUS_SENSOR_FAULT = 0x02
"""The sensor could not be read; counts are 0 and must not be used."""
ADC_STATUS_ON_REQUEST = 0x04
"""This TPDO answers a remote request (RTR), not a SYNC."""
ADC_STATUS_MODULE_SEQ = 0x08
"""The sequence byte is the module's own counter (SYNC without counter, or RTR)."""

REJECT_REASONS = (
    "bad_input",
    "error_frame",
    "extended_id",
    "unknown_id",
    "remote_frame",
    "wrong_dlc",
    "out_of_range",
)
"""Reasons under which :class:`FrameDecoder` counts rejected frames."""

_I16 = struct.Struct("<hh")
_I16I16U8 = struct.Struct("<hhB")
_U16U8U8 = struct.Struct("<HBB")
_EMCY = struct.Struct("<HB5s")
_I16_MIN, _I16_MAX = -32768, 32767


class CodecError(ValueError):
    """A frame cannot be encoded or decoded.

    Parameters
    ----------
    message
        Human-readable reason naming the offending value or field.
    reason
        Machine-readable reason, one of :data:`REJECT_REASONS` for decoding and
        ``"bad_value"`` for encoding.
    """

    def __init__(self, message: str, reason: str = "bad_value") -> None:
        super().__init__(message)
        self.reason = reason


# --- configuration ---------------------------------------------------------------------------
def _check_int(name: str, value: Any, lo: int, hi: int) -> None:
    if isinstance(value, bool) or not isinstance(value, int) or not lo <= value <= hi:
        raise ValueError(f"CanConfig.{name} must be an int in {lo:#x}..{hi:#x}, got {value!r}")


def _check_float(name: str, value: Any, lo: float, hi: float, *, lo_open: bool = False) -> None:
    ok = (
        not isinstance(value, bool)
        and isinstance(value, (int, float))
        and math.isfinite(value)
        and (lo < value if lo_open else lo <= value)
        and value <= hi
    )
    if not ok:
        lo_sym = "(" if lo_open else "["
        raise ValueError(
            f"CanConfig.{name} must be a finite number in {lo_sym}{lo}, {hi}], got {value!r}"
        )


@dataclass(frozen=True)
class CanConfig:
    """CAN identifiers, scaling and module behaviour, shared by drivers and emulators.

    The ROS nodes expose every field as a parameter ``can.<field>`` (e.g.
    ``can.valve_node_id``). COB-IDs left at ``None`` follow the CiA 301 pre-defined
    connection set: ``RPDO1 = 0x200 + node``, ``TPDO1 = 0x180 + node``,
    ``heartbeat = 0x700 + node``, ``EMCY = 0x080 + node``.

    Attributes
    ----------
    valve_node_id
        Node id of the valve (pressure regulator) module, 1..127. Default 0x10.
    adc_node_id
        Node id of the potentiometer ADC module, 1..127. Default 0x20.
    sync_id
        COB-ID of SYNC (11 bit). Default 0x080.
    sync_counter
        If True, SYNC carries a 1-byte counter 1..``sync_overflow`` (DLC 1) that the
        ADC module echoes; if False SYNC has DLC 0.
    sync_overflow
        Largest SYNC counter value before it wraps to 1, 2..240 (CiA 301 0x1019).
    sync_period_s
        Nominal SYNC period in s (the angle sensor's sampling period). Default 0.005.
    heartbeat_period_s
        Heartbeat producer time of both modules in s (CiA 301 0x1017); 0 disables.
    heartbeat_timeout_s
        Heartbeat consumer time in s used by drivers (CiA 301 0x1016): a node is lost
        when no heartbeat came for this long. Must exceed ``heartbeat_period_s``.
    pressure_pa_per_count
        Scaling of every pressure on the wire, Pa per count. Default 100 Pa (1 mbar):
        int16 then spans -3.2768..+3.2767 MPa, ample for 0..0.6 MPa regulators.
    valve_p_min_pa, valve_p_max_pa
        Set-pressure range of the module's regulators (gauge, Pa); setpoints outside are
        clamped by the module and flagged. Default 0..600 kPa (typical 6 bar proportional
        pressure regulator).
    valve_safe_pa
        Safe output of both regulators (gauge, Pa), applied at boot, on NMT stop /
        pre-operational / reset and on RPDO timeout. Default 200 kPa = P0.
    valve_rpdo_timeout_s
        RPDO deadline of the valve module in s (CiA 301 RPDO event timer 0x1400 sub 5).
        Default 0.1.
    valve_fallback_ramp_pa_s
        Rate of the valve module's own ramp to ``valve_safe_pa`` after the RPDO deadline
        [Pa/s per channel] (object 0x2001; 0 = the module steps). The valve driver writes it
        on configure and, when the module reports a fallback (EMCY 0x8250), continues its stop
        from where this ramp has taken the outputs. Default 25 kPa/s.
    adc_bits
        Resolution of the ADC module, bits (valid counts 0..2**adc_bits-1). Default 12.
    autostart
        If True the modules go to operational by themselves after boot-up (a common
        vendor option); if False (CiA 301 default) they wait in pre-operational for
        NMT start from the master. Default False.
    emcy_enabled
        If True the valve module sends EMCY on RPDO timeout and its reset.
    valve_rpdo_cob_id, valve_tpdo_cob_id, adc_tpdo_cob_id
        Explicit COB-IDs overriding the pre-defined connection set, or None.
    """

    valve_node_id: int = 0x10
    adc_node_id: int = 0x20
    sync_id: int = 0x080
    sync_counter: bool = True
    sync_overflow: int = 240
    sync_period_s: float = 0.005
    heartbeat_period_s: float = 0.1
    heartbeat_timeout_s: float = 0.3
    pressure_pa_per_count: float = 100.0
    valve_p_min_pa: float = 0.0
    valve_p_max_pa: float = 600e3
    valve_safe_pa: float = 200e3
    valve_rpdo_timeout_s: float = 0.1
    valve_fallback_ramp_pa_s: float = FALLBACK_RAMP_PA_S
    adc_bits: int = 12
    autostart: bool = False
    emcy_enabled: bool = True
    valve_rpdo_cob_id: int | None = None
    valve_tpdo_cob_id: int | None = None
    adc_tpdo_cob_id: int | None = None

    def __post_init__(self) -> None:
        _check_int("valve_node_id", self.valve_node_id, 1, 127)
        _check_int("adc_node_id", self.adc_node_id, 1, 127)
        if self.valve_node_id == self.adc_node_id:
            raise ValueError(
                f"CanConfig.adc_node_id must differ from valve_node_id, both {self.adc_node_id:#x}"
            )
        _check_int("sync_id", self.sync_id, 1, 0x7FF)
        if not isinstance(self.sync_counter, bool):
            raise ValueError(f"CanConfig.sync_counter must be a bool, got {self.sync_counter!r}")
        _check_int("sync_overflow", self.sync_overflow, 2, 240)
        _check_float("sync_period_s", self.sync_period_s, 0.0, 10.0, lo_open=True)
        _check_float("heartbeat_period_s", self.heartbeat_period_s, 0.0, 65.535)
        _check_float("heartbeat_timeout_s", self.heartbeat_timeout_s, 0.0, 65.535, lo_open=True)
        if 0 < self.heartbeat_period_s and self.heartbeat_timeout_s <= self.heartbeat_period_s:
            raise ValueError(
                "CanConfig.heartbeat_timeout_s must exceed heartbeat_period_s "
                f"({self.heartbeat_timeout_s} <= {self.heartbeat_period_s})"
            )
        _check_float("pressure_pa_per_count", self.pressure_pa_per_count, 0.0, 1e6, lo_open=True)
        p_lim = _I16_MAX * self.pressure_pa_per_count
        _check_float("valve_p_min_pa", self.valve_p_min_pa, -p_lim, p_lim)
        _check_float("valve_p_max_pa", self.valve_p_max_pa, -p_lim, p_lim)
        if self.valve_p_max_pa <= self.valve_p_min_pa:
            raise ValueError(
                f"CanConfig.valve_p_max_pa ({self.valve_p_max_pa}) must exceed "
                f"valve_p_min_pa ({self.valve_p_min_pa})"
            )
        _check_float("valve_safe_pa", self.valve_safe_pa, self.valve_p_min_pa, self.valve_p_max_pa)
        _check_float("valve_rpdo_timeout_s", self.valve_rpdo_timeout_s, 0.0, 65.535, lo_open=True)
        _check_float("valve_fallback_ramp_pa_s", self.valve_fallback_ramp_pa_s, 0.0,
                     FALLBACK_RAMP_MAX_PA_S)
        _check_int("adc_bits", self.adc_bits, 1, 16)
        for name in ("autostart", "emcy_enabled"):
            if not isinstance(getattr(self, name), bool):
                raise ValueError(f"CanConfig.{name} must be a bool, got {getattr(self, name)!r}")
        for name in ("valve_rpdo_cob_id", "valve_tpdo_cob_id", "adc_tpdo_cob_id"):
            value = getattr(self, name)
            if value is not None:
                _check_int(name, value, 1, 0x7FF)
        ids = {
            "sync_id": self.sync_id,
            "valve_rpdo_cob_id": self.valve_rpdo_id,
            "valve_tpdo_cob_id": self.valve_tpdo_id,
            "adc_tpdo_cob_id": self.adc_tpdo_id,
            "valve heartbeat": HEARTBEAT_BASE + self.valve_node_id,
            "adc heartbeat": HEARTBEAT_BASE + self.adc_node_id,
        }
        if self.emcy_enabled:
            ids["valve emcy"] = EMCY_BASE + self.valve_node_id
            ids["adc emcy"] = EMCY_BASE + self.adc_node_id
        seen: dict[int, str] = {}
        for name, cob in ids.items():
            if cob in seen:
                raise ValueError(
                    f"CanConfig.{name.split()[0]}: COB-ID {cob:#05x} collides with {seen[cob]}"
                )
            seen[cob] = name

    # resolved COB-IDs
    @property
    def valve_rpdo_id(self) -> int:
        """COB-ID of the valve module's RPDO1 (setpoints)."""
        if self.valve_rpdo_cob_id is not None:
            return self.valve_rpdo_cob_id
        return RPDO1_BASE + self.valve_node_id

    @property
    def valve_tpdo_id(self) -> int:
        """COB-ID of the valve module's TPDO1 (measured pressures + status)."""
        if self.valve_tpdo_cob_id is not None:
            return self.valve_tpdo_cob_id
        return TPDO1_BASE + self.valve_node_id

    @property
    def adc_tpdo_id(self) -> int:
        """COB-ID of the ADC module's TPDO1 (counts + sequence + status)."""
        if self.adc_tpdo_cob_id is not None:
            return self.adc_tpdo_cob_id
        return TPDO1_BASE + self.adc_node_id

    @property
    def adc_max_counts(self) -> int:
        """Largest valid ADC count, ``2**adc_bits - 1``."""
        return (1 << self.adc_bits) - 1

    def heartbeat_id(self, node_id: int) -> int:
        """Return the heartbeat COB-ID ``0x700 + node_id``."""
        return HEARTBEAT_BASE + node_id

    def emcy_id(self, node_id: int) -> int:
        """Return the EMCY COB-ID ``0x080 + node_id``."""
        return EMCY_BASE + node_id

    @classmethod
    def from_dict(cls, values: dict[str, Any]) -> CanConfig:
        """Build a config from a mapping (e.g. ROS parameters without the ``can.`` prefix).

        Raises
        ------
        ValueError
            On an unknown key (named in the message) or an invalid value.
        """
        known = {f.name for f in fields(cls)}
        for key in values:
            if key not in known:
                raise ValueError(f"CanConfig has no field {key!r}")
        return cls(**values)

    def to_dict(self) -> dict[str, Any]:
        """Return all fields as a plain dict."""
        return asdict(self)


# --- records ---------------------------------------------------------------------------------
class Sync(NamedTuple):
    """SYNC; ``counter`` is None for DLC 0."""

    counter: int | None


class Nmt(NamedTuple):
    """NMT node control: ``command`` for ``node_id`` (0 = all nodes)."""

    command: int
    node_id: int


class Heartbeat(NamedTuple):
    """Heartbeat (or boot-up when ``state == STATE_BOOTUP``) of ``node_id``."""

    node_id: int
    state: int


class ValveSetpoints(NamedTuple):
    """Valve RPDO1: set pressures in Pa (gauge)."""

    p1_pa: float
    p2_pa: float


class ValveStatus(NamedTuple):
    """Valve TPDO1: measured outlet pressures in Pa (gauge) and ``VALVE_STATUS_*`` bits."""

    p1_pa: float
    p2_pa: float
    status: int


class AdcSample(NamedTuple):
    """ADC TPDO1: raw counts, sequence byte and ``ADC_STATUS_*`` bits."""

    counts: int
    seq: int
    status: int


class AdcRequest(NamedTuple):
    """Remote request (RTR) of the ADC TPDO1."""


class Emcy(NamedTuple):
    """Emergency object of ``node_id``."""

    node_id: int
    error_code: int
    error_register: int
    data: bytes


Record = Sync | Nmt | Heartbeat | ValveSetpoints | ValveStatus | AdcSample | AdcRequest | Emcy


# --- encoders --------------------------------------------------------------------------------
def _u8(name: str, value: Any, lo: int = 0, hi: int = 255) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or not lo <= value <= hi:
        raise CodecError(f"{name} must be an int in {lo}..{hi}, got {value!r}")
    return value


def pressure_to_counts(cfg: CanConfig, value_pa: float, name: str = "pressure") -> int:
    """Convert a gauge pressure to wire counts, ``round(p / pressure_pa_per_count)``.

    Raises
    ------
    CodecError
        If the value is not a finite number or does not fit in an int16.
    """
    try:
        v = float(value_pa)
    except (TypeError, ValueError):
        raise CodecError(f"{name} must be a number in Pa, got {value_pa!r}") from None
    if not math.isfinite(v):
        raise CodecError(f"{name} must be finite, got {value_pa!r}")
    c = round(v / cfg.pressure_pa_per_count)
    if not _I16_MIN <= c <= _I16_MAX:
        lim = _I16_MAX * cfg.pressure_pa_per_count
        raise CodecError(f"{name} = {value_pa!r} Pa is outside the encodable range +-{lim:g} Pa")
    return c


def encode_sync(cfg: CanConfig, counter: int | None = None) -> tuple[int, bytes]:
    """Encode SYNC, with the counter byte when ``counter`` is given (1..sync_overflow)."""
    if counter is None:
        return cfg.sync_id, b""
    return cfg.sync_id, bytes((_u8("SYNC counter", counter, 1, cfg.sync_overflow),))


def encode_nmt(cfg: CanConfig, command: int, node_id: int) -> tuple[int, bytes]:
    """Encode an NMT node-control frame (``node_id`` 0 addresses all nodes)."""
    if command not in _NMT_COMMANDS:
        raise CodecError(f"NMT command must be one of {sorted(_NMT_COMMANDS)}, got {command!r}")
    return NMT_COB_ID, bytes((command, _u8("NMT node_id", node_id, 0, 127)))


def encode_heartbeat(cfg: CanConfig, node_id: int, state: int) -> tuple[int, bytes]:
    """Encode a heartbeat (state 0x00 = boot-up message)."""
    _u8("heartbeat node_id", node_id, 1, 127)
    if state not in _NMT_STATES:
        raise CodecError(f"NMT state must be one of {sorted(_NMT_STATES)}, got {state!r}")
    return HEARTBEAT_BASE + node_id, bytes((state,))


def encode_valve_setpoints(cfg: CanConfig, p1_pa: float, p2_pa: float) -> tuple[int, bytes]:
    """Encode the valve RPDO1: two int16 LE set pressures, ``pressure_pa_per_count`` Pa/count.

    Raises
    ------
    CodecError
        For NaN/inf or a pressure outside the int16 range (the message names it).
    """
    c1 = pressure_to_counts(cfg, p1_pa, "p1_pa")
    c2 = pressure_to_counts(cfg, p2_pa, "p2_pa")
    return cfg.valve_rpdo_id, _I16.pack(c1, c2)


def encode_valve_status(
    cfg: CanConfig, p1_pa: float, p2_pa: float, status: int
) -> tuple[int, bytes]:
    """Encode the valve TPDO1: measured P1, P2 (int16 LE) and the status byte."""
    c1 = pressure_to_counts(cfg, p1_pa, "p1_pa")
    c2 = pressure_to_counts(cfg, p2_pa, "p2_pa")
    return cfg.valve_tpdo_id, _I16I16U8.pack(c1, c2, _u8("valve status", status))


def encode_adc_sample(cfg: CanConfig, counts: int, seq: int, status: int) -> tuple[int, bytes]:
    """Encode the ADC TPDO1: counts (uint16 LE, 0..adc_max_counts), sequence, status."""
    if isinstance(counts, bool) or not isinstance(counts, int):
        raise CodecError(f"ADC counts must be an int, got {counts!r}")
    if not 0 <= counts <= cfg.adc_max_counts:
        raise CodecError(f"ADC counts = {counts} outside 0..{cfg.adc_max_counts}")
    return cfg.adc_tpdo_id, _U16U8U8.pack(counts, _u8("ADC seq", seq), _u8("ADC status", status))


def encode_adc_request(cfg: CanConfig) -> tuple[int, bytes]:
    """Return ``(adc_tpdo_id, b"")``: send it as a *remote* frame with DLC 4."""
    return cfg.adc_tpdo_id, b""


def encode_emcy(
    cfg: CanConfig, node_id: int, error_code: int, error_register: int, data: bytes = b""
) -> tuple[int, bytes]:
    """Encode an EMCY: error code (u16 LE), error register (u8), up to 5 bytes vendor data."""
    _u8("EMCY node_id", node_id, 1, 127)
    if isinstance(error_code, bool) or not isinstance(error_code, int):
        raise CodecError(f"EMCY error_code must be an int, got {error_code!r}")
    if not 0 <= error_code <= 0xFFFF:
        raise CodecError(f"EMCY error_code = {error_code!r} outside 0..0xFFFF")
    if len(data) > 5:
        raise CodecError(f"EMCY vendor data must be <= 5 bytes, got {len(data)}")
    return EMCY_BASE + node_id, _EMCY.pack(error_code, _u8("EMCY error_register", error_register),
                                           bytes(data))


# --- decoders (raise CodecError with .reason) ------------------------------------------------
def _dlc(data: bytes, expected: int, what: str) -> None:
    if len(data) != expected:
        raise CodecError(f"{what}: DLC {len(data)}, expected {expected}", "wrong_dlc")


def decode_sync(cfg: CanConfig, data: bytes) -> Sync:
    """Decode SYNC (DLC 0, or DLC 1 with counter 1..sync_overflow)."""
    if len(data) == 0:
        return Sync(None)
    if len(data) != 1:
        raise CodecError(f"SYNC: DLC {len(data)}, expected 0 or 1", "wrong_dlc")
    c = data[0]
    if not 1 <= c <= cfg.sync_overflow:
        raise CodecError(f"SYNC counter {c} outside 1..{cfg.sync_overflow}", "out_of_range")
    return Sync(c)


def decode_nmt(data: bytes) -> Nmt:
    """Decode NMT node control ``[command, node_id]``."""
    _dlc(data, 2, "NMT")
    if data[0] not in _NMT_COMMANDS:
        raise CodecError(f"NMT: unknown command {data[0]:#04x}", "out_of_range")
    if data[1] > 127:
        raise CodecError(f"NMT: node id {data[1]} > 127", "out_of_range")
    return Nmt(data[0], data[1])


def decode_heartbeat(node_id: int, data: bytes) -> Heartbeat:
    """Decode a heartbeat of ``node_id``; CiA 301 allows only the toggle bit 7 = 0 here."""
    _dlc(data, 1, "heartbeat")
    if data[0] not in _NMT_STATES:
        raise CodecError(f"heartbeat: unknown NMT state {data[0]:#04x}", "out_of_range")
    return Heartbeat(node_id, data[0])


def decode_valve_setpoints(cfg: CanConfig, data: bytes) -> ValveSetpoints:
    """Decode the valve RPDO1 into Pa."""
    _dlc(data, 4, "valve RPDO1")
    c1, c2 = _I16.unpack(data)
    k = cfg.pressure_pa_per_count
    return ValveSetpoints(c1 * k, c2 * k)


def decode_valve_status(cfg: CanConfig, data: bytes) -> ValveStatus:
    """Decode the valve TPDO1 into Pa and the status byte."""
    _dlc(data, 5, "valve TPDO1")
    c1, c2, st = _I16I16U8.unpack(data)
    k = cfg.pressure_pa_per_count
    return ValveStatus(c1 * k, c2 * k, st)


def decode_adc_sample(cfg: CanConfig, data: bytes) -> AdcSample:
    """Decode the ADC TPDO1; counts above ``adc_max_counts`` are rejected as out_of_range."""
    _dlc(data, 4, "ADC TPDO1")
    counts, seq, st = _U16U8U8.unpack(data)
    if counts > cfg.adc_max_counts:
        raise CodecError(f"ADC counts {counts} > {cfg.adc_max_counts}", "out_of_range")
    return AdcSample(counts, seq, st)


def decode_emcy(node_id: int, data: bytes) -> Emcy:
    """Decode an EMCY of ``node_id`` (DLC 8)."""
    _dlc(data, 8, "EMCY")
    code, reg, rest = _EMCY.unpack(data)
    return Emcy(node_id, code, reg, rest)


class FrameDecoder:
    """Decode any frame of the protocol into a record; reject and count everything else.

    :meth:`decode` never raises: a malformed frame returns None and increments
    ``rejected[reason]`` (reasons in :data:`REJECT_REASONS`).

    Parameters
    ----------
    cfg
        Identifiers and scaling.

    Attributes
    ----------
    accepted : int
        Number of frames decoded into a record.
    rejected : collections.Counter
        Rejected frames by reason.
    last_error : str or None
        Message of the last rejection (for diagnostics).
    """

    def __init__(self, cfg: CanConfig | None = None) -> None:
        self.cfg = cfg if cfg is not None else CanConfig()
        self.accepted = 0
        self.rejected: Counter[str] = Counter({r: 0 for r in REJECT_REASONS})
        self.last_error: str | None = None
        c = self.cfg
        self._pdo = {
            c.valve_rpdo_id: lambda d: decode_valve_setpoints(c, d),
            c.valve_tpdo_id: lambda d: decode_valve_status(c, d),
            c.adc_tpdo_id: lambda d: decode_adc_sample(c, d),
            c.sync_id: lambda d: decode_sync(c, d),
            NMT_COB_ID: decode_nmt,
        }

    @property
    def total_rejected(self) -> int:
        """Sum of all rejected frames."""
        return sum(self.rejected.values())

    def _reject(self, reason: str, msg: str) -> None:
        self.rejected[reason] += 1
        self.last_error = msg

    def decode(
        self,
        arbitration_id: int,
        data: bytes | bytearray = b"",
        is_remote: bool = False,
        is_extended: bool = False,
        is_error: bool = False,
    ) -> Record | None:
        """Decode one frame.

        Parameters
        ----------
        arbitration_id
            11-bit COB-ID.
        data
            Payload (its length is the DLC for data frames).
        is_remote
            True for a remote (RTR) frame; only the ADC TPDO1 COB-ID accepts one.
        is_extended
            True for a 29-bit identifier (always rejected: the protocol is CAN 2.0A).
        is_error
            True for an error frame reported by the adapter (rejected).

        Returns
        -------
        record or None
            A record NamedTuple, or None if the frame was rejected.
        """
        try:
            if is_error:
                self._reject("error_frame", "error frame")
                return None
            if is_extended:
                self._reject("extended_id", f"extended id {arbitration_id:#x}")
                return None
            arb = arbitration_id
            if is_remote:
                if arb == self.cfg.adc_tpdo_id:
                    self.accepted += 1
                    return AdcRequest()
                self._reject("remote_frame", f"remote frame on {arb:#05x}")
                return None
            if not isinstance(data, (bytes, bytearray, memoryview)):
                self._reject("bad_input", f"data must be bytes, got {type(data).__name__}")
                return None
            data = bytes(data)
            fn = self._pdo.get(arb)
            if fn is not None:
                rec: Record = fn(data)
            elif HEARTBEAT_BASE < arb <= HEARTBEAT_BASE + 127:
                rec = decode_heartbeat(arb - HEARTBEAT_BASE, data)
            elif EMCY_BASE < arb <= EMCY_BASE + 127:
                rec = decode_emcy(arb - EMCY_BASE, data)
            else:
                self._reject("unknown_id", f"unknown COB-ID {arb!r}")
                return None
        except CodecError as exc:
            self._reject(exc.reason, str(exc))
            return None
        except Exception as exc:  # noqa: BLE001 - decode() must never raise
            self._reject("bad_input", f"{type(exc).__name__}: {exc}")
            return None
        self.accepted += 1
        return rec

    def decode_message(self, msg: Any) -> Record | None:
        """Decode a ``can.Message`` (duck-typed; no python-can import here)."""
        try:
            return self.decode(
                msg.arbitration_id,
                msg.data if msg.data is not None else b"",
                bool(msg.is_remote_frame),
                bool(msg.is_extended_id),
                bool(msg.is_error_frame),
            )
        except Exception as exc:  # noqa: BLE001
            self._reject("bad_input", f"{type(exc).__name__}: {exc}")
            return None

    def stats(self) -> dict[str, int]:
        """Return ``{"accepted": n, <reason>: n, ...}``."""
        return {"accepted": self.accepted, **self.rejected}
