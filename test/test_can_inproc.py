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


class BusyPlant:
    def set_valve_setpoints(self, p1: float, p2: float, at: float | None = None) -> None:
        pass

    def measured_pressures(self, at: float | None = None) -> tuple[float, float]:
        return (2e5, 2e5)

    def sample_adc(self, at: float | None = None) -> int:
        return 2048


def test_two_hosts_on_one_channel_do_not_deadlock() -> None:
    """Each module runs its own host; heartbeats and SYNC answers cross between them."""
    import threading
    import time

    from pam_control.canbus.client import AdcClient
    from pam_control.canbus.devices import ValveModuleEmulator

    cfg = CanConfig(heartbeat_period_s=0.001, heartbeat_timeout_s=0.01, autostart=True)
    ch = _channel()
    buses = [open_bus("inproc", ch) for _ in range(3)]
    valve = ValveModuleEmulator(buses[0], BusyPlant(), cfg)
    adc = AdcModuleEmulator(buses[1], BusyPlant(), cfg)
    valve.start()
    adc.start()
    stop = threading.Event()
    client = AdcClient(cfg)

    def syncer() -> None:
        while not stop.is_set():
            client.request_sample(buses[2], 0.002)

    thread = threading.Thread(target=syncer, daemon=True)
    thread.start()
    try:
        for _ in range(5):  # 5 x 0.2 s: both modules must keep sending
            before = (valve.stats()["sent"], adc.stats()["sent"])
            time.sleep(0.2)
            after = (valve.stats()["sent"], adc.stats()["sent"])
            assert after[0] > before[0] and after[1] > before[1], "a module stopped sending"
    finally:
        stop.set()
        thread.join(2.0)
        assert not thread.is_alive(), "the SYNC sender is blocked"
        valve.stop()
        adc.stop()
        for bus in buses:
            bus.shutdown()


def test_filters_are_applied_before_queueing() -> None:
    ch = _channel()
    a = open_bus("inproc", ch)
    b = open_bus("inproc", ch, can_filters=[{"can_id": 0x190, "can_mask": 0x7FF}])
    try:
        for arb in (0x080, 0x1A0, 0x190, 0x720):
            a.send(can.Message(arbitration_id=arb, is_extended_id=False))
        assert b._queue.qsize() == 1  # only the matching frame was copied and queued
        assert b.recv(0.0).arbitration_id == 0x190
    finally:
        a.shutdown()
        b.shutdown()
