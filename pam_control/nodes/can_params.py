"""CAN bus parameters shared by the CAN-side nodes (valve_driver, angle_sensor, fake_hardware)."""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

from pam_control.core.params import ParamSpec

if TYPE_CHECKING:
    import can

    from pam_control.canbus.codec import CanConfig

CAN_BUS_KEYS = ("can.interface", "can.channel", "can.bitrate")
"""``can.*`` parameters that select the bus; every other ``can.<field>`` is a CanConfig field."""


def _check_can_interface(value: str) -> str | None:
    import can

    from pam_control.canbus.bus import INPROC, UNIX

    if value not in (INPROC, UNIX) and value not in can.VALID_INTERFACES:
        valid = sorted({INPROC, UNIX, *can.VALID_INTERFACES})
        return f"can.interface must be one of {valid}, got {value!r}"
    return None


def _check_nonempty(value: str) -> str | None:
    return None if value.strip() else "can.channel must not be empty"


def can_param_specs() -> tuple[ParamSpec, ...]:
    """Return the read-only ``can.*`` parameters of the CAN-side nodes (CanConfig defaults).

    ``can.interface``/``can.channel``/``can.bitrate`` open the bus (see
    :func:`pam_control.canbus.bus.open_bus`); the others are fields of
    :class:`pam_control.canbus.codec.CanConfig` and must be equal in every node on one bus.
    """
    from pam_control.canbus.codec import CanConfig

    d = CanConfig()
    ro = {"read_only": True}
    return (
        ParamSpec("can.interface", "inproc", "python-can interface (socketcan, pcan, "
                  "kvaser, ..., virtual) or 'inproc' (pam_control's in-process bus: the fake "
                  "rig's modules answer in the sender's thread); 'inproc' and 'virtual' "
                  "connect buses inside one process only",
                  check=_check_can_interface, **ro),
        ParamSpec("can.channel", "pam0",
                  "CAN channel (can0, vcan0; any name on 'inproc'/'virtual')",
                  check=_check_nonempty, **ro),
        ParamSpec("can.bitrate", 0, "bit rate for adapters that set it; 0 = driver default "
                  "(SocketCAN: set with ip link)", range=(0, 1_000_000), units="bit/s", **ro),
        ParamSpec("can.valve_node_id", d.valve_node_id, "CANopen node id of the valve module",
                  range=(1, 127), **ro),
        ParamSpec("can.adc_node_id", d.adc_node_id, "CANopen node id of the ADC module",
                  range=(1, 127), **ro),
        ParamSpec("can.sync_id", d.sync_id, "COB-ID of SYNC", range=(1, 0x7FF), **ro),
        ParamSpec("can.sync_counter", d.sync_counter, "SYNC carries a counter the ADC echoes",
                  **ro),
        ParamSpec("can.pressure_pa_per_count", d.pressure_pa_per_count,
                  "scaling of every pressure on the wire", range=(1e-3, 1e6),
                  units="Pa/count", **ro),
        ParamSpec("can.adc_bits", d.adc_bits, "resolution of the ADC module", range=(1, 16),
                  units="bit", **ro),
        ParamSpec("can.heartbeat_period_s", d.heartbeat_period_s,
                  "heartbeat producer time of the modules (0 = off)", range=(0.0, 65.535),
                  units="s", **ro),
        ParamSpec("can.valve_p_min_pa", d.valve_p_min_pa, "valve module set-pressure minimum",
                  range=(-3e6, 3e6), units="Pa", **ro),
        ParamSpec("can.valve_p_max_pa", d.valve_p_max_pa, "valve module set-pressure maximum",
                  range=(-3e6, 3e6), units="Pa", **ro),
        ParamSpec("can.valve_safe_pa", d.valve_safe_pa, "valve module's own safe output (boot, "
                  "NMT stop, RPDO timeout)", range=(-3e6, 3e6), units="Pa", **ro),
        ParamSpec("can.valve_rpdo_timeout_s", d.valve_rpdo_timeout_s,
                  "valve module's RPDO deadline", range=(1e-3, 65.535), units="s", **ro),
        ParamSpec("can.valve_fallback_ramp_pa_s", d.valve_fallback_ramp_pa_s,
                  "rate of the valve module's own ramp to can.valve_safe_pa after its RPDO "
                  "deadline (written to 0x2001 on configure; a module without 0x2001: what it "
                  "does, 0 = a step)", range=(0.0, 1e8), units="Pa/s", **ro),
    )


def can_config(values: dict[str, Any], **extra: Any) -> CanConfig:
    """Build the CanConfig of a node's ``can.<field>`` parameter values plus ``extra`` fields.

    Raises
    ------
    ValueError
        An invalid combination (equal node ids, colliding COB-IDs, ...), naming the field.
    """
    from pam_control.canbus.codec import CanConfig

    fields = {k[4:]: v for k, v in values.items()
              if k.startswith("can.") and k not in CAN_BUS_KEYS}
    fields.update(extra)
    return CanConfig.from_dict(fields)


def can_config_error(values: dict[str, Any], **extra: Any) -> str | None:
    """Return why the node's ``can.*`` values do not make a valid CanConfig, or ``None``."""
    try:
        can_config(values, **extra)
    except ValueError as exc:
        return str(exc)
    return None


def open_can_bus(values: dict[str, Any], receive_ids: Sequence[int] = ()) -> can.BusABC:
    """Open the bus named by a node's ``can.interface``/``can.channel``/``can.bitrate``.

    ``receive_ids``: the only (11-bit) COB-IDs the node wants to receive; installed as
    python-can filters (kernel filters on SocketCAN; applied before a frame is even copied on
    ``inproc``), so a driver does not spend its 5 ms period decoding the other module's
    frames. Empty: receive everything.

    Raises
    ------
    pam_control.canbus.bus.CanBusError
        The adapter could not be opened (the message says why and how to fix it).
    """
    from pam_control.canbus.bus import open_bus

    filters = [{"can_id": i, "can_mask": 0x7FF, "extended": False} for i in receive_ids]
    return open_bus(values["can.interface"], values["can.channel"],
                    values["can.bitrate"] or None, can_filters=filters or None)


def canopen_param_specs(kind: str) -> tuple[ParamSpec, ...]:
    """Return the read-only ``canopen.*`` parameters of a driver of the ``kind`` module.

    They drive the SDO configuration on configure
    (:func:`pam_control.canbus.sdo_config.configure_module`): the expected identity, the
    EDS/DCF, the SDO timeout. ``kind``: ``"valve"`` or ``"adc"``.
    """
    from pam_control.canbus import objdict as od

    product = od.VALVE_PRODUCT_CODE if kind == od.VALVE else od.ADC_PRODUCT_CODE
    what = ("heartbeat producer time, PDO communication and mapping, RPDO deadline"
            if kind == od.VALVE else "heartbeat producer time, TPDO communication and mapping")
    ro = {"read_only": True}
    return (
        ParamSpec("canopen.configure", True, "on configure, verify the module's identity "
                  f"(0x1018) and write its {what} and the DCF's values over SDO; false: leave "
                  "the module as it is (one without SDO server, configured by other means)",
                  **ro),
        ParamSpec("canopen.eds_file", "", "EDS or DCF of the module (its PDO mapping and "
                  "ParameterValues are written); empty = the package's "
                  f"config/eds/{od.EDS_FILES[kind]}", **ro),
        ParamSpec("canopen.vendor_id", od.VENDOR_ID, "expected vendor id of the module "
                  "(0x1018:01); 0 = accept any", range=(0, 0xFFFFFFFF), **ro),
        ParamSpec("canopen.product_code", product, "expected product code of the module "
                  "(0x1018:02); 0 = accept any", range=(0, 0xFFFFFFFF), **ro),
        ParamSpec("canopen.sdo_timeout", 0.3, "SDO answer timeout (each request is sent "
                  "at most twice)", range=(0.01, 5.0), units="s", **ro),
    )


def sdo_response_id(node_id: int) -> int:
    """COB-ID of a module's SDO answers (``0x580 + node``): add it to the driver's filters."""
    return 0x580 + node_id


def configure_module_over_sdo(bus: can.BusABC, values: dict[str, Any], kind: str,
                              cfg: CanConfig) -> tuple[str | None, str]:
    """Configure the ``kind`` module on the node's bus from its parameters, on configure.

    Returns
    -------
    (fault, summary)
        ``fault``: why configure must be refused (SDO abort with its meaning, no answer, wrong
        identity, an EDS/DCF that does not fit), else None; ``summary``: what was done.
    """
    import can as _can

    from pam_control.canbus.sdo_config import SdoConfigError, configure_module, settings_for

    if not values["canopen.configure"]:
        return None, "canopen.configure is false: module not configured over SDO"
    try:
        report = configure_module(bus, settings_for(
            kind, cfg, vendor_id=values["canopen.vendor_id"],
            product_code=values["canopen.product_code"], eds_file=values["canopen.eds_file"],
            timeout_s=values["canopen.sdo_timeout"]))
    except SdoConfigError as exc:
        return f"module configuration over SDO refused: {exc}", ""
    except (_can.CanError, OSError) as exc:
        return f"module configuration over SDO failed: CAN bus error: {exc}", ""
    except Exception as exc:  # noqa: BLE001 - refuse configure with the reason, never crash it
        return f"module configuration over SDO failed: {type(exc).__name__}: {exc}", ""
    return None, report.summary()
