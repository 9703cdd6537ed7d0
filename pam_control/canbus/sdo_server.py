"""Object dictionary and SDO server of an emulated module: ``canopen.LocalNode`` without a Network.

Each module emulator of :mod:`pam_control.canbus.devices` owns a :class:`ModuleDictionary`:
the module's EDS (:mod:`pam_control.canbus.objdict`) loaded into a ``canopen.LocalNode``, whose
``SdoServer`` answers the SDO requests the :class:`~pam_control.canbus.devices.DeviceHost`
hands it (COB-ID ``0x600 + node``; answers on ``0x580 + node``, sent through the host, so on
``inproc`` in the requester's thread under the host lock, like every other answer). The
LocalNode is never associated with a ``canopen.Network``: no Notifier and no second reader on
the module's bus, and canopen's own NMT slave / heartbeat thread are not used (the emulator
has its own).

Writes are checked as a module with fixed PDO layouts checks them (abort codes of CiA 301):

* a value outside the EDS's LowLimit/HighLimit: ``0x06090031`` / ``0x06090032``;
* an object with a fixed set of accepted values (the fake rig's COB-IDs, transmission types):
  ``0x06090030`` for any other;
* a PDO mapping entry other than the EDS default (the hand-written codec's layout):
  ``0x06040041``; a number of mapped objects other than 0 or the default: ``0x06040042``;

then handed to the module (``on_write``), which applies it (heartbeat producer time, RPDO
deadline) or refuses it by raising ``canopen.SdoAbortedError``. ``on_read`` supplies live
values (the module's current settings and status); anything else reads as last written, else
as the EDS's default. Nothing here imports rclpy.
"""

from __future__ import annotations

import logging
import os
from collections.abc import Callable, Mapping
from typing import Any

import canopen
from canopen.sdo import SdoAbortedError

from pam_control.canbus.objdict import RPDO1_MAP, TPDO1_MAP, default_eds, load_od

__all__ = ["ABORT_MAPPING", "ABORT_MAPPING_LENGTH", "ABORT_RANGE", "ModuleDictionary",
           "SdoAbortedError"]

ABORT_RANGE = 0x06090030
"""Invalid value for parameter (value range exceeded)."""
ABORT_TOO_HIGH = 0x06090031
ABORT_TOO_LOW = 0x06090032
ABORT_MAPPING = 0x06040041
"""Object cannot be mapped to the PDO."""
ABORT_MAPPING_LENGTH = 0x06040042
"""Number and length of mapped objects exceed / do not fit the PDO."""
SDO_REQUEST_BASE = 0x600
SDO_RESPONSE_BASE = 0x580
_ABORT_CCS = 0x80

_log = logging.getLogger(__name__)
Send = Callable[[int, bytes], None]


class _Sender:
    """What canopen's SdoServer needs of a Network: ``send_message`` (here: via the host)."""

    def __init__(self, owner: ModuleDictionary, send: Send) -> None:
        self._owner, self._send = owner, send

    def send_message(self, can_id: int, data: bytes | bytearray, remote: bool = False) -> None:
        if data and data[0] == _ABORT_CCS:
            self._owner.aborts += 1
        self._send(can_id, bytes(data))


class ModuleDictionary:
    """A module's object dictionary (EDS) and its SDO server (see the module docstring).

    Parameters
    ----------
    node_id
        The module's node id (resolves ``$NODEID`` in the EDS; SDO COB-IDs 0x600/0x580 + id).
    kind
        ``"valve"`` or ``"adc"``: selects the package's EDS when ``eds`` is None.
    send
        ``send(cob_id, data)``: transmit one SDO answer (the host's send).
    fixed
        ``{(index, subindex): accepted values}``: objects the module cannot change.
    on_write
        ``on_write(index, subindex, value)`` after the checks; raise
        ``canopen.SdoAbortedError(code)`` to refuse.
    on_read
        ``on_read(index, subindex)`` -> live value, or None for the stored/default value.
    eds
        EDS/DCF path, None = the package's.

    Attributes
    ----------
    requests, aborts : int
        SDO requests served; abort answers sent.
    """

    def __init__(self, node_id: int, kind: str, send: Send, *,
                 fixed: Mapping[tuple[int, int], frozenset[int]] | None = None,
                 on_write: Callable[[int, int, int], None] | None = None,
                 on_read: Callable[[int, int], int | None] | None = None,
                 eds: str | os.PathLike[str] | None = None) -> None:
        self.od = load_od(eds if eds is not None else default_eds(kind), node_id)
        self.node = canopen.LocalNode(node_id, self.od)
        # canopen's NmtSlave would answer 0x1017 writes with a heartbeat thread of its own on a
        # Network: the emulator produces its heartbeat itself (DeviceHost timers).
        self.node._write_callbacks.remove(self.node.nmt.on_write)
        self.node.add_write_callback(self._on_write)
        self.node.add_read_callback(self._on_read)
        self.node.sdo.network = _Sender(self, send)  # type: ignore[assignment]
        self.rx_id = SDO_REQUEST_BASE + node_id
        self.tx_id = SDO_RESPONSE_BASE + node_id
        self.fixed = dict(fixed or {})
        self._write, self._read = on_write, on_read
        self.requests = 0
        self.aborts = 0

    def on_request(self, data: bytes, timestamp: float = 0.0) -> None:
        """Serve one SDO request frame (DLC 8); the answer goes out through ``send``."""
        self.requests += 1
        self.node.sdo.on_request(self.rx_id, bytearray(data), timestamp)

    def reset(self) -> None:
        """NMT reset / power-on: forget written values (back to the EDS's defaults)."""
        self.node.data_store.clear()

    def value(self, index: int, subindex: int = 0) -> Any:
        """Return what an SDO upload of the object would return now (decoded)."""
        obj = self.node._find_object(index, subindex)
        return obj.decode_raw(self.node.get_data(index, subindex))

    # --- LocalNode callbacks (run inside SdoServer.on_request) --------------------------------
    def _on_read(self, index: int, subindex: int, od: Any) -> int | None:
        return None if self._read is None else self._read(index, subindex)

    def _on_write(self, index: int, subindex: int, od: Any, data: bytes) -> None:
        value = od.decode_raw(data)
        if isinstance(value, int):
            if od.max is not None and value > od.max:
                raise SdoAbortedError(ABORT_TOO_HIGH)
            if od.min is not None and value < od.min:
                raise SdoAbortedError(ABORT_TOO_LOW)
        accepted = self.fixed.get((index, subindex))
        if accepted is not None and value not in accepted:
            _log.info("module %#x: refused %#06x:%02x = %r (accepts %s)", self.node.id, index,
                      subindex, value, sorted(accepted))
            raise SdoAbortedError(ABORT_RANGE)
        if index in (RPDO1_MAP, TPDO1_MAP):
            self._check_mapping(index, subindex, value)
        if self._write is not None:
            self._write(index, subindex, value)

    def _check_mapping(self, index: int, subindex: int, value: int) -> None:
        default = self.od[index]
        n = default[0].default
        if subindex == 0:
            if value not in (0, n):
                raise SdoAbortedError(ABORT_MAPPING_LENGTH)
        elif value != default[subindex].default:
            raise SdoAbortedError(ABORT_MAPPING)
