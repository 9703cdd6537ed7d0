"""A driver's SDO configuration of its module on configure (``canopen`` SDO client, no rclpy).

:func:`configure_module` runs once, in the driver's ``on_configure``, on the node's own bus:

1. loads the module's EDS/DCF (``canopen.import_od``; empty path = the package's EDS) and
   checks that its PDO mapping gives the frame layout of the hand-written codec
   (:data:`~pam_control.canbus.objdict.PDO_LAYOUTS`) and that every value the DCF sets for an
   object the driver writes from its parameters agrees with the parameter;
2. reads the identity object 0x1018 and compares vendor id and product code with the expected
   ones (0 = accept any);
3. writes, where the module's value differs: the heartbeat producer time 0x1017, the PDO
   communication parameters (COB-IDs from ``can.*``, via the CiA 301 disable-then-set sequence;
   transmission types: RPDO event-driven 254/255, TPDO synchronous 1), the valve RPDO deadline
   0x1400:05 and fallback ramp rate 0x2001 (if the EDS/DCF has it), the PDO mappings of the
   EDS/DCF (disable, sub 0 = 0, entries, sub 0 = n, enable), then every other writable value
   the DCF sets (``ParameterValue``).

It uses ``canopen.Network(bus)`` + ``RemoteNode`` and a ``can.Notifier`` on the node's bus only
for the duration of the call: the Notifier is stopped (joined) before it returns, so the
driver is again the bus's only reader (two readers on one Bus steal each other's frames). Any
SDO failure raises :class:`SdoConfigError` whose message names the object, the abort code and
its meaning, or says that the module did not answer. The module is not started (NMT) here.
"""

from __future__ import annotations

import os
import time
from dataclasses import dataclass, field
from typing import Any

import can
import canopen
from canopen.sdo.exceptions import SdoAbortedError, SdoError

from pam_control.canbus.codec import CanConfig
from pam_control.canbus.objdict import (
    ADC,
    FALLBACK_RAMP_OBJECT,
    HEARTBEAT_TIME,
    IDENTITY,
    PDO_LAYOUTS,
    RPDO1_COMM,
    RPDO1_MAP,
    TPDO1_COMM,
    TPDO1_MAP,
    VALVE,
    abort_text,
    default_eds,
    load_od,
    mapping_entries,
    mapping_layout,
    od_value,
)

__all__ = ["ModuleIdentity", "ModuleSettings", "SdoConfigError", "SdoReport", "configure_module",
           "settings_for"]

NOTIFIER_CYCLE_S = 0.02
"""Longest ``bus.recv`` wait of the temporary Notifier: bounds how long stopping it takes."""
OPTIONAL_TARGETS = frozenset({(FALLBACK_RAMP_OBJECT, 0)})
"""Objects written only if the EDS/DCF has them: a module without a settable fallback ramp
does what it does, and ``can.valve_fallback_ramp_pa_s`` must say what that is (0 = a step)."""
_COB_INVALID = 0x80000000
_RPDO_ASYNC = (254, 255)


class SdoConfigError(RuntimeError):
    """Configuring the module over SDO failed; the message says where and why."""


class ModuleIdentity:
    """0x1018 of a module: vendor id, product code, revision, serial number."""

    def __init__(self, vendor_id: int, product_code: int, revision: int, serial: int) -> None:
        self.vendor_id, self.product_code = vendor_id, product_code
        self.revision, self.serial = revision, serial

    def __repr__(self) -> str:
        return (f"vendor {self.vendor_id:#010x}, product {self.product_code:#010x}, "
                f"revision {self.revision:#010x}, serial {self.serial:#010x}")


@dataclass(frozen=True)
class ModuleSettings:
    """What a driver sets on its module (see :func:`settings_for`).

    Attributes
    ----------
    kind
        ``"valve"`` or ``"adc"``.
    node_id
        The module's node id.
    vendor_id, product_code
        Expected 0x1018:01 / :02; 0 = accept any.
    heartbeat_ms
        Producer heartbeat time to write (0x1017) [ms], 0 = off.
    tpdo_cob_id
        TPDO1 COB-ID (0x1800:01).
    rpdo_cob_id, rpdo_deadline_ms
        Valve only: RPDO1 COB-ID (0x1400:01) and event timer = deadline (0x1400:05) [ms].
    fallback_ramp_pa_s
        Valve only: rate of the module's fallback ramp (0x2001) [Pa/s], 0 = step.
    eds_file
        EDS/DCF of the module; empty = the package's.
    timeout_s
        SDO answer timeout [s] (one retry).
    """

    kind: str
    node_id: int
    vendor_id: int
    product_code: int
    heartbeat_ms: int
    tpdo_cob_id: int
    rpdo_cob_id: int | None = None
    rpdo_deadline_ms: int | None = None
    eds_file: str = ""
    timeout_s: float = 0.3
    fallback_ramp_pa_s: int | None = None

    @property
    def eds_path(self) -> str:
        """The EDS/DCF used: ``eds_file``, else the package's EDS of ``kind``."""
        return self.eds_file or str(default_eds(self.kind))


@dataclass
class SdoReport:
    """What :func:`configure_module` found and did."""

    identity: ModuleIdentity | None = None
    eds: str = ""
    written: list[str] = field(default_factory=list)
    """``"0x1017:00 = 100"`` per value written (values already right are not written)."""
    duration_s: float = 0.0

    def summary(self) -> str:
        """One line for the log."""
        what = ", ".join(self.written) if self.written else "nothing to change"
        return (f"module identity ({self.identity}); EDS {os.path.basename(self.eds)}; "
                f"wrote {what} in {self.duration_s * 1e3:.0f} ms")


def _ms(seconds: float, name: str) -> int:
    ms = round(seconds * 1000.0)
    if not 0 <= ms <= 0xFFFF or (seconds > 0 and ms == 0):
        raise SdoConfigError(f"{name} = {seconds} s is not a CANopen time of 1..65535 ms")
    return ms


def settings_for(kind: str, cfg: CanConfig, *, vendor_id: int, product_code: int,
                 eds_file: str = "", timeout_s: float = 0.3) -> ModuleSettings:
    """Return the settings of the ``kind`` module from a driver's :class:`CanConfig` and parameters.

    Heartbeat time from ``cfg.heartbeat_period_s``, COB-IDs from ``cfg``, and for the valve
    module the RPDO deadline from ``cfg.valve_rpdo_timeout_s`` and the fallback ramp rate from
    ``cfg.valve_fallback_ramp_pa_s``.
    """
    hb = _ms(cfg.heartbeat_period_s, "can.heartbeat_period_s")
    if kind == VALVE:
        return ModuleSettings(VALVE, cfg.valve_node_id, vendor_id, product_code, hb,
                              cfg.valve_tpdo_id, cfg.valve_rpdo_id,
                              _ms(cfg.valve_rpdo_timeout_s, "can.valve_rpdo_timeout_s"),
                              eds_file, timeout_s, round(cfg.valve_fallback_ramp_pa_s))
    if kind == ADC:
        return ModuleSettings(ADC, cfg.adc_node_id, vendor_id, product_code, hb,
                              cfg.adc_tpdo_id, None, None, eds_file, timeout_s)
    raise ValueError(f"module kind must be 'valve' or 'adc', got {kind!r}")


def _targets(s: ModuleSettings) -> dict[tuple[int, int], int]:
    """Values the driver writes from its parameters: ``{(index, sub): value}``."""
    t = {(HEARTBEAT_TIME, 0): s.heartbeat_ms, (TPDO1_COMM, 1): s.tpdo_cob_id,
         (TPDO1_COMM, 2): 1}
    if s.rpdo_cob_id is not None:
        t[(RPDO1_COMM, 1)] = s.rpdo_cob_id
    if s.rpdo_deadline_ms is not None:
        t[(RPDO1_COMM, 5)] = s.rpdo_deadline_ms
    if s.fallback_ramp_pa_s is not None:
        t[(FALLBACK_RAMP_OBJECT, 0)] = s.fallback_ramp_pa_s
    return t


def _maps(s: ModuleSettings) -> tuple[int, ...]:
    return (RPDO1_MAP, TPDO1_MAP) if s.kind == VALVE else (TPDO1_MAP,)


def check_od(od: Any, s: ModuleSettings) -> None:
    """Refuse an EDS/DCF whose mappings or values contradict the codec or the parameters."""
    for idx in _maps(s):
        try:
            entries = mapping_entries(od, idx)
        except (KeyError, TypeError, ValueError) as exc:
            raise SdoConfigError(f"{s.eds_path}: no usable PDO mapping {idx:#06x}: {exc}") from None
        want, got = PDO_LAYOUTS[(s.kind, idx)], mapping_layout(entries)
        if got != want:
            raise SdoConfigError(
                f"{s.eds_path}: mapping {idx:#06x} gives fields of {got} bit, the protocol's "
                f"frame needs {want} bit (msg_docs/can_protocol.md): map the module's objects "
                "in that order and size")
    for (idx, sub), value in _targets(s).items():
        try:
            obj = od[idx] if isinstance(od[idx], canopen.objectdictionary.ODVariable) \
                else od[idx][sub]
        except KeyError:
            if (idx, sub) in OPTIONAL_TARGETS:
                continue
            raise SdoConfigError(f"{s.eds_path}: object {idx:#06x}:{sub:02x} missing "
                                 "(the driver writes it)") from None
        if obj.value is not None and obj.value != value:
            raise SdoConfigError(
                f"{s.eds_path}: sets {idx:#06x}:{sub:02x} ({obj.name}) = {obj.value}, the "
                f"driver's parameters give {value}: make the DCF and the can.* parameters agree")
    rtype = od_value(od, RPDO1_COMM, 2) if s.kind == VALVE else None
    if rtype is not None and rtype not in _RPDO_ASYNC:
        raise SdoConfigError(f"{s.eds_path}: RPDO1 transmission type {rtype}: the valve "
                             "module must apply set pressures on receipt (254 or 255)")


class _Session:
    """SDO client calls with errors turned into :class:`SdoConfigError`."""

    def __init__(self, node: Any, s: ModuleSettings, report: SdoReport) -> None:
        self.node, self.s, self.report = node, s, report

    def _fail(self, what: str, idx: int, sub: int, exc: Exception) -> SdoConfigError:
        where = (f"{what} {idx:#06x}:{sub:02x} of the {self.s.kind} module "
                 f"(node {self.s.node_id:#x})")
        if isinstance(exc, SdoAbortedError):
            return SdoConfigError(f"SDO {where} aborted, code {exc.code:#010x}: "
                                  f"{abort_text(exc.code)}")
        return SdoConfigError(f"SDO {where} failed: no answer within {self.s.timeout_s:.2f} s "
                              f"({exc}): is the module powered, on this bus, with this node id, "
                              "and not NMT-stopped?")

    def _var(self, idx: int, sub: int) -> Any:
        """Return the SDO variable of ``idx:sub`` in the EDS/DCF, None if it is not there."""
        try:
            entry = self.node.sdo[idx]
            return entry if isinstance(entry, canopen.sdo.base.SdoVariable) else entry[sub]
        except KeyError:
            return None

    def read(self, idx: int, sub: int = 0) -> int:
        """Upload an integer object (one the EDS/DCF does not list: as little-endian bytes)."""
        try:
            var = self._var(idx, sub)
            if var is None:
                return int.from_bytes(self.node.sdo.upload(idx, sub), "little")
            return int(var.raw)
        except SdoError as exc:
            raise self._fail("upload", idx, sub, exc) from exc

    def write(self, idx: int, sub: int, value: int) -> None:
        """Download an integer object of the EDS/DCF (typed by it)."""
        var = self._var(idx, sub)
        if var is None:
            raise SdoConfigError(f"{self.s.eds_path}: object {idx:#06x}:{sub:02x} is not in "
                                 "the EDS/DCF, but the driver must write it")
        try:
            var.raw = value
        except SdoError as exc:
            raise self._fail("download", idx, sub, exc) from exc
        self.report.written.append(f"{idx:#06x}:{sub:02x} = {value:#x}")

    def ensure(self, idx: int, sub: int, value: int) -> None:
        if self.read(idx, sub) != value:
            self.write(idx, sub, value)


def _identity(ses: _Session, s: ModuleSettings) -> ModuleIdentity:
    # sub 1 is mandatory (CiA 301); 2..4 are optional: read those the module has
    top = ses.read(IDENTITY, 0)
    ident = ModuleIdentity(*(ses.read(IDENTITY, i) if i <= top else 0 for i in (1, 2, 3, 4)))
    for name, want, got in (("vendor id", s.vendor_id, ident.vendor_id),
                            ("product code", s.product_code, ident.product_code)):
        if want and want != got:
            raise SdoConfigError(
                f"node {s.node_id:#x} is not the expected {s.kind} module: its {name} (0x1018) "
                f"is {got:#010x}, the parameters expect {want:#010x} ({ident}); wrong node id, "
                "wrong module, or set canopen.vendor_id / canopen.product_code to the module's")
    return ident


def _pdo(ses: _Session, comm: int, mapping: int, cob_id: int, entries: tuple[int, ...],
         ttype: int) -> None:
    """COB-ID, transmission type and mapping of one PDO (CiA 301 sequence where changed)."""
    cur_cob = ses.read(comm, 1)
    n = ses.read(mapping, 0)
    cur = tuple(ses.read(mapping, i) for i in range(1, n + 1))
    remap = cur != entries
    if cur_cob != cob_id or remap:
        if not cur_cob & _COB_INVALID:
            ses.write(comm, 1, cur_cob | _COB_INVALID)  # disable before changing it
        if remap:
            ses.write(mapping, 0, 0)
            for i, e in enumerate(entries, 1):
                ses.write(mapping, i, e)
            ses.write(mapping, 0, len(entries))
        ses.write(comm, 1, cob_id)
    ses.ensure(comm, 2, ttype)


def _apply_dcf(ses: _Session, od: Any, skip: set[tuple[int, int]]) -> None:
    """Write every other writable value the DCF sets (ParameterValue), PDO objects excluded."""
    for obj in od.values():
        subs = [obj] if isinstance(obj, canopen.objectdictionary.ODVariable) else obj.values()
        for var in subs:
            key = (var.index, var.subindex)
            if (0x1400 <= var.index < 0x1C00 or key in skip or var.value is None
                    or not var.writable or var.data_type not in
                    canopen.objectdictionary.datatypes.INTEGER_TYPES):
                continue
            ses.ensure(var.index, var.subindex, int(var.value))


def _run(node: Any, od: Any, s: ModuleSettings, report: SdoReport) -> None:
    ses = _Session(node, s, report)
    report.identity = _identity(ses, s)
    ses.ensure(HEARTBEAT_TIME, 0, s.heartbeat_ms)
    _pdo(ses, TPDO1_COMM, TPDO1_MAP, s.tpdo_cob_id, mapping_entries(od, TPDO1_MAP), 1)
    if s.kind == VALVE:
        assert s.rpdo_cob_id is not None and s.rpdo_deadline_ms is not None
        _pdo(ses, RPDO1_COMM, RPDO1_MAP, s.rpdo_cob_id, mapping_entries(od, RPDO1_MAP),
             int(od_value(od, RPDO1_COMM, 2)))
        ses.ensure(RPDO1_COMM, 5, s.rpdo_deadline_ms)
        if s.fallback_ramp_pa_s is not None and FALLBACK_RAMP_OBJECT in od:
            ses.ensure(FALLBACK_RAMP_OBJECT, 0, s.fallback_ramp_pa_s)
    _apply_dcf(ses, od, set(_targets(s)))


def configure_module(bus: can.BusABC, s: ModuleSettings) -> SdoReport:
    """Verify and configure the module over SDO on ``bus`` (see the module docstring).

    Raises
    ------
    SdoConfigError
        EDS/DCF unusable or contradicting the parameters, wrong identity, SDO abort (code and
        meaning) or no SDO answer. The bus is left as it was (no reader of ours on it).
    """
    t0 = time.monotonic()
    try:
        od = load_od(s.eds_path, s.node_id)
    except ValueError as exc:
        raise SdoConfigError(str(exc)) from None
    try:
        check_od(od, s)
    except KeyError as exc:
        raise SdoConfigError(f"{s.eds_path}: {exc.args[0]}") from None
    report = SdoReport(eds=s.eds_path)
    network = canopen.Network(bus)
    node = canopen.RemoteNode(s.node_id, od)
    network.add_node(node)
    node.sdo.RESPONSE_TIMEOUT = s.timeout_s
    notifier = can.Notifier(bus, network.listeners, NOTIFIER_CYCLE_S)
    try:
        _run(node, od, s, report)
    except KeyError as exc:  # an object the EDS/DCF lacks (od_value, mapping_entries)
        raise SdoConfigError(f"{s.eds_path}: {exc.args[0]}") from None
    finally:
        notifier.stop(max(1.0, 10 * NOTIFIER_CYCLE_S))
        network.nodes.clear()
    report.duration_s = time.monotonic() - t0
    return report
