"""pam_control's in-process bus: python-can semantics, and modules that answer inline."""

from __future__ import annotations

import uuid

import can
import pytest

from pam_control.canbus.bus import open_bus
from pam_control.canbus.codec import CanConfig, FrameDecoder, encode_sync
from pam_control.canbus.devices import AdcModuleEmulator, DeviceHost
from pam_control.canbus.inproc import InProcessBus


def _channel() -> str:
    return f"inproc-{uuid.uuid4().hex[:8]}"


def test_frames_reach_every_other_bus_of_the_channel_only() -> None:
    ch = _channel()
    a, b, c = open_bus("inproc", ch), open_bus("inproc", ch), open_bus("inproc", _channel())
    try:
        assert isinstance(a, InProcessBus) and isinstance(a, can.BusABC)
        a.send(can.Message(arbitration_id=0x123, data=b"\x01\x02", is_extended_id=False))
        got = b.recv(0.1)
        assert got is not None and got.arbitration_id == 0x123 and bytes(got.data) == b"\x01\x02"
        assert got.is_rx and got.timestamp > 0
        assert a.recv(0.0) is None  # not its own frames
        assert c.recv(0.0) is None  # another channel
    finally:
        for bus in (a, b, c):
            bus.shutdown()


def test_filters_apply_and_shutdown_leaves_the_channel() -> None:
    ch = _channel()
    a = open_bus("inproc", ch)
    b = open_bus("inproc", ch, can_filters=[{"can_id": 0x100, "can_mask": 0x7FF}])
    try:
        a.send(can.Message(arbitration_id=0x200, is_extended_id=False))
        a.send(can.Message(arbitration_id=0x100, is_extended_id=False))
        assert b.recv(0.1).arbitration_id == 0x100
        assert b.recv(0.0) is None
        b.shutdown()
        a.send(can.Message(arbitration_id=0x100, is_extended_id=False))  # no one listening
        with pytest.raises(can.CanOperationError):
            b.send(can.Message(arbitration_id=0x100, is_extended_id=False))
    finally:
        a.shutdown()
        b.shutdown()


class Pot:
    def __init__(self) -> None:
        self.at: list[float | None] = []

    def sample_adc(self, at: float | None = None) -> int:
        self.at.append(at)
        return 1234


def test_emulated_module_has_answered_when_send_returns() -> None:
    """On 'inproc' the ADC module answers SYNC inline: no thread wake-up in the round trip."""
    cfg = CanConfig(autostart=True)
    ch = _channel()
    module_bus, master = open_bus("inproc", ch), open_bus("inproc", ch)
    pot = Pot()
    host = DeviceHost([AdcModuleEmulator(module_bus, pot, cfg)])
    host.start()
    try:
        decoder = FrameDecoder(cfg)
        while (msg := master.recv(0.0)) is not None:  # boot-up / heartbeat
            decoder.decode_message(msg)
        arb, data = encode_sync(cfg, 7)
        master.send(can.Message(arbitration_id=arb, data=data, is_extended_id=False))
        answer = master.recv(0.0)  # already queued: zero timeout
        while answer is not None and answer.arbitration_id != cfg.adc_tpdo_id:
            answer = master.recv(0.0)
        assert answer is not None, "the module did not answer before send() returned"
        rec = decoder.decode_message(answer)
        assert rec.counts == 1234 and rec.seq == 7
        assert len(pot.at) == 1 and pot.at[0] is not None
    finally:
        host.stop()
        module_bus.shutdown()
        master.shutdown()
