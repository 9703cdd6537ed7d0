"""Tests of the emulated CAN modules and the client helpers over python-can's virtual bus."""

from __future__ import annotations

import threading
import time
import uuid
from collections.abc import Callable, Iterator
from typing import Any

import can
import pytest

from pam_control.canbus import codec as c
from pam_control.canbus.bus import CanBusError, Timebase, make_message, open_bus
from pam_control.canbus.client import AdcClient, HeartbeatMonitor, ValveClient, send_nmt
from pam_control.canbus.codec import CanConfig, FrameDecoder
from pam_control.canbus.devices import AdcModuleEmulator, DeviceHost, ValveModuleEmulator

FAST = CanConfig(heartbeat_period_s=0.02, heartbeat_timeout_s=0.06, valve_rpdo_timeout_s=0.05)


class FakePlant:
    """Records every call with its ``at`` instant."""

    def __init__(self, counts: Any = 2048, pressures: tuple[float, float] = (201e3, 199e3)):
        self.counts = counts
        self.pressures = pressures
        self.setpoints: list[tuple[float, float, float | None]] = []
        self.samples: list[float | None] = []
        self.measured: list[float | None] = []
        self.lock = threading.Lock()

    def set_valve_setpoints(self, p1_pa: float, p2_pa: float, at: float | None = None) -> None:
        with self.lock:
            self.setpoints.append((p1_pa, p2_pa, at))

    def sample_adc(self, at: float | None = None) -> int:
        with self.lock:
            self.samples.append(at)
        if isinstance(self.counts, Exception):
            raise self.counts
        return self.counts

    def measured_pressures(self, at: float | None = None) -> tuple[float, float]:
        with self.lock:
            self.measured.append(at)
        return self.pressures


def wait_for(pred: Callable[[], bool], timeout: float = 1.0) -> bool:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if pred():
            return True
        time.sleep(0.001)
    return pred()


def recv_until(bus: can.BusABC, pred: Callable[[can.Message], bool], timeout: float = 0.5
               ) -> can.Message | None:
    end = time.monotonic() + timeout
    while (left := end - time.monotonic()) > 0:
        msg = bus.recv(left)
        if msg is not None and pred(msg):
            return msg
    return None


def collect(bus: can.BusABC, duration: float) -> list[can.Message]:
    """Return the frames received during ``duration`` s (0: only those already queued)."""
    out: list[can.Message] = []
    end = time.monotonic() + duration
    while True:
        msg = bus.recv(max(end - time.monotonic(), 0.0))
        if msg is None:
            if time.monotonic() >= end:
                return out
            continue
        out.append(msg)


@pytest.fixture
def channel() -> str:
    return f"test-{uuid.uuid4().hex}"


@pytest.fixture
def buses(channel: str) -> Iterator[tuple[can.BusABC, can.BusABC]]:
    dev = can.Bus(interface="virtual", channel=channel, receive_own_messages=False)
    master = can.Bus(interface="virtual", channel=channel, receive_own_messages=False)
    yield dev, master
    dev.shutdown()
    master.shutdown()


@pytest.fixture
def rig(buses: tuple[can.BusABC, can.BusABC]) -> Iterator[tuple[DeviceHost, FakePlant, Any]]:
    dev, master = buses
    plant = FakePlant()
    # a fast fallback ramp (100 kPa in 0.1 s) keeps these tests short; the default rate is
    # tested in test_rpdo_timeout_ramps_linearly_at_the_configured_rate
    host = DeviceHost.for_plant(dev, plant, FAST, fallback_ramp_pa_s=1e6)
    host.start()
    yield host, plant, master
    host.stop()


def start_all(master: can.BusABC, cfg: CanConfig = FAST) -> None:
    send_nmt(master, cfg, c.NMT_START, 0)


def operational(host: DeviceHost) -> bool:
    return all(m.nmt_state == c.STATE_OPERATIONAL for m in host.modules)


# --- boot and NMT --------------------------------------------------------------------------------
def test_boot_up_then_pre_operational_no_pdos(rig: Any) -> None:
    host, plant, master = rig
    frames = collect(master, 0.01)
    boot = {m.arbitration_id for m in frames if bytes(m.data) == b"\x00"}
    assert boot == {0x710, 0x720}
    assert all(m.nmt_state == c.STATE_PRE_OPERATIONAL for m in host.modules)
    # outputs at the safe value from power-on
    assert plant.setpoints[0][:2] == (200e3, 200e3)
    master.send(make_message(*c.encode_sync(FAST, 1)))
    master.send(make_message(*c.encode_valve_setpoints(FAST, 300e3, 100e3)))
    frames = collect(master, 0.03)
    assert not [m for m in frames if m.arbitration_id in (0x190, 0x1A0)]
    assert len(plant.setpoints) == 1 and not plant.samples


def test_sync_gives_adc_and_valve_tpdo_at_sync_time(rig: Any) -> None:
    host, plant, master = rig
    start_all(master)
    assert wait_for(lambda: operational(host))
    collect(master, 0.0)
    t0 = time.monotonic()
    master.send(make_message(*c.encode_sync(FAST, 42)))
    t1 = time.monotonic()
    dec = FrameDecoder(FAST)
    adc = recv_until(master, lambda m: m.arbitration_id == 0x1A0)
    assert adc is not None
    assert dec.decode_message(adc) == c.AdcSample(2048, 42, 0)
    valve = recv_until(master, lambda m: m.arbitration_id == 0x190)
    assert valve is not None
    assert dec.decode_message(valve) == c.ValveStatus(201e3, 199e3, c.VALVE_STATUS_SAFE_OUTPUT)
    (t_s,) = plant.samples
    assert t0 - 2e-3 <= t_s <= t1 + 2e-3
    assert plant.measured == [t_s]


def test_sync_without_counter_uses_module_sequence(channel: str) -> None:
    cfg = CanConfig(sync_counter=False, heartbeat_period_s=0.0, autostart=True)
    dev = can.Bus(interface="virtual", channel=channel)
    master = can.Bus(interface="virtual", channel=channel)
    host = DeviceHost.for_plant(dev, FakePlant(counts=7), cfg)
    try:
        host.start()
        client = AdcClient(cfg)
        seqs = []
        for _ in range(3):
            r = client.request_sample(master, timeout=0.5)
            assert r is not None and r.counts == 7
            assert r.status & c.ADC_STATUS_MODULE_SEQ
            seqs.append(r.seq)
        assert seqs == [1, 2, 3]
    finally:
        host.stop()
        dev.shutdown()
        master.shutdown()


def test_rpdo_sets_plant_at_message_time_and_clamps(rig: Any) -> None:
    host, plant, master = rig
    start_all(master)
    assert wait_for(lambda: operational(host))
    vc = ValveClient(FAST)
    t0 = time.monotonic()
    vc.write_setpoints(master, 250e3, 150e3)
    t1 = time.monotonic()
    assert wait_for(lambda: len(plant.setpoints) >= 2)
    p1, p2, at = plant.setpoints[-1]
    assert (p1, p2) == (250e3, 150e3)
    assert at is not None and t0 - 2e-3 <= at <= t1 + 2e-3
    vc.write_setpoints(master, 700e3, -5e3)  # outside 0..600 kPa
    assert wait_for(lambda: len(plant.setpoints) >= 3)
    assert plant.setpoints[-1][:2] == (600e3, 0.0)
    master.send(make_message(*c.encode_sync(FAST, 1)))
    st = recv_until(master, lambda m: m.arbitration_id == 0x190)
    assert st is not None
    rec = FrameDecoder(FAST).decode_message(st)
    assert rec.status == c.VALVE_STATUS_P1_CLAMPED | c.VALVE_STATUS_P2_CLAMPED  # type: ignore


def test_rtr_answered_with_on_request_flag(rig: Any) -> None:
    host, plant, master = rig
    start_all(master)
    assert wait_for(lambda: operational(host))
    r = AdcClient(FAST).request_by_rtr(master, timeout=0.5)
    assert r is not None and r.counts == 2048
    assert r.status == c.ADC_STATUS_ON_REQUEST | c.ADC_STATUS_MODULE_SEQ
    assert len(plant.samples) == 1 and not plant.measured  # valve does not answer RTR


def test_heartbeats_at_period(rig: Any) -> None:
    host, plant, master = rig
    start_all(master)
    frames = collect(master, 0.25)
    hb = [m for m in frames if m.arbitration_id == 0x720 and bytes(m.data) != b"\x00"]
    assert 9 <= len(hb) <= 14, len(hb)  # 0.25 s / 20 ms
    gaps = [b.timestamp - a.timestamp for a, b in zip(hb[:-1], hb[1:], strict=True)]
    assert all(0.005 < g < 0.045 for g in gaps), gaps
    assert bytes(hb[-1].data) == bytes([c.STATE_OPERATIONAL])
    mon = HeartbeatMonitor(FAST.heartbeat_timeout_s)
    dec = FrameDecoder(FAST)
    for m in frames:
        rec = dec.decode_message(m)
        if rec is not None:
            mon.handle(rec, m)
    assert mon.operational(0x10) and mon.operational(0x20)
    assert mon.bootups == {0x10: 1, 0x20: 1}  # the boot-up messages queued at start()
    assert mon.last_seen(0x20) is not None and mon.state(0x33) is None
    assert not mon.alive(0x10, now=time.monotonic() + 1.0)


def test_nmt_stop_gives_safe_output_and_no_pdos(rig: Any) -> None:
    host, plant, master = rig
    start_all(master)
    assert wait_for(lambda: operational(host))
    ValveClient(FAST).write_setpoints(master, 300e3, 100e3)
    assert wait_for(lambda: plant.setpoints[-1][:2] == (300e3, 100e3))
    send_nmt(master, FAST, c.NMT_STOP, 0x10)
    assert wait_for(lambda: plant.setpoints[-1][:2] == (200e3, 200e3))
    ramp = [sp[:2] for sp in plant.setpoints if sp[:2] != (300e3, 100e3)]
    assert len(ramp) >= 5, "NMT stop must ramp to the safe output, not step"
    valve = host.find(ValveModuleEmulator)
    assert valve.nmt_state == c.STATE_STOPPED
    assert host.find(AdcModuleEmulator).nmt_state == c.STATE_OPERATIONAL
    collect(master, 0.0)
    n = len(plant.setpoints)
    master.send(make_message(*c.encode_valve_setpoints(FAST, 400e3, 0.0)))
    master.send(make_message(*c.encode_sync(FAST, 3)))
    frames = collect(master, 0.05)
    assert not [m for m in frames if m.arbitration_id == 0x190]
    assert [m for m in frames if m.arbitration_id == 0x1A0]  # ADC still operational
    assert len(plant.setpoints) == n
    hb = [m for m in frames if m.arbitration_id == 0x710]
    assert hb and bytes(hb[-1].data) == bytes([c.STATE_STOPPED])


def test_rpdo_timeout_gives_safe_output_and_emcy(rig: Any) -> None:
    host, plant, master = rig
    start_all(master)
    assert wait_for(lambda: operational(host))
    collect(master, 0.0)
    vc = ValveClient(FAST)
    vc.write_setpoints(master, 300e3, 100e3)
    t_last = time.monotonic()
    emcy = recv_until(master, lambda m: m.arbitration_id == 0x090, timeout=0.5)
    t_safe = time.monotonic()
    assert emcy is not None
    rec = FrameDecoder(FAST).decode_message(emcy)
    assert rec.error_code == c.EMCY_RPDO_TIMEOUT  # type: ignore[union-attr]
    assert 0.04 <= t_safe - t_last <= 0.2
    assert wait_for(lambda: plant.setpoints[-1][:2] == (200e3, 200e3))
    valve = host.find(ValveModuleEmulator)
    assert valve.timeouts == 1
    assert valve.status & c.VALVE_STATUS_RPDO_TIMEOUT
    vc.write_setpoints(master, 250e3, 150e3)
    reset = recv_until(master, lambda m: m.arbitration_id == 0x090, timeout=0.5)
    assert reset is not None and bytes(reset.data[:2]) == b"\x00\x00"
    assert plant.setpoints[-1][:2] == (250e3, 150e3)


def test_nmt_reset_sends_bootup_and_returns_to_pre_op(rig: Any) -> None:
    host, plant, master = rig
    start_all(master)
    assert wait_for(lambda: operational(host))
    collect(master, 0.0)
    send_nmt(master, FAST, c.NMT_RESET_NODE, 0x20)
    boot = recv_until(master, lambda m: m.arbitration_id == 0x720 and bytes(m.data) == b"\x00")
    assert boot is not None
    assert wait_for(lambda: host.find(AdcModuleEmulator).nmt_state == c.STATE_PRE_OPERATIONAL)
    assert host.find(ValveModuleEmulator).nmt_state == c.STATE_OPERATIONAL


def test_malformed_frames_counted_device_keeps_working(rig: Any) -> None:
    host, plant, master = rig
    start_all(master)
    assert wait_for(lambda: operational(host))
    master.send(can.Message(arbitration_id=0x210, data=b"\x01\x02\x03", is_extended_id=False))
    master.send(can.Message(arbitration_id=0x210, data=b"\x00" * 4, is_extended_id=True))
    master.send(can.Message(arbitration_id=0x555, data=b"", is_extended_id=False))
    master.send(can.Message(arbitration_id=0x210, is_remote_frame=True, dlc=4,
                            is_extended_id=False))
    master.send(can.Message(arbitration_id=0x080, data=b"\x00", is_extended_id=False))
    r = AdcClient(FAST).request_sample(master, timeout=0.5)
    assert r is not None and r.counts == 2048
    rej = host.decoder.rejected
    assert (rej["wrong_dlc"], rej["extended_id"], rej["unknown_id"], rej["remote_frame"],
            rej["out_of_range"]) == (1, 1, 1, 1, 1)
    assert host.stats()["decoder"]["wrong_dlc"] == 1
    assert host.running and host.errors == 0


def test_plant_faults_flagged_not_fatal(rig: Any) -> None:
    host, plant, master = rig
    start_all(master)
    assert wait_for(lambda: operational(host))
    client = AdcClient(FAST)
    plant.counts = RuntimeError("pot disconnected")
    r = client.request_sample(master, timeout=0.5)
    assert r is not None and r.counts == 0 and r.status & c.ADC_STATUS_SENSOR_FAULT
    plant.counts = 5000
    r = client.request_sample(master, timeout=0.5)
    assert r is not None and r.counts == 4095 and r.status & c.ADC_STATUS_OVERRANGE
    plant.counts = float("nan")
    r = client.request_sample(master, timeout=0.5)
    assert r is not None and r.status & c.ADC_STATUS_SENSOR_FAULT
    plant.counts = 1000
    r = client.request_sample(master, timeout=0.5)
    assert r is not None and (r.counts, r.status) == (1000, 0)
    assert client.faults == 3 and host.running
    assert host.find(AdcModuleEmulator).errors == 2


def test_client_routes_other_frames_and_times_out(rig: Any) -> None:
    host, plant, master = rig
    seen: list[Any] = []
    client = AdcClient(FAST, on_frame=lambda rec, msg: seen.append(rec))
    assert client.request_sample(master, timeout=0.02) is None  # pre-operational: no answer
    assert client.timeouts == 1
    assert any(type(r) is c.Heartbeat for r in seen)
    start_all(master)
    assert wait_for(lambda: operational(host))
    vc = ValveClient(FAST)
    client.on_frame = vc.handle
    for _ in range(3):
        assert client.request_sample(master, timeout=0.5) is not None
    # the valve TPDO of the previous SYNC was routed to the valve client
    assert vc.last_status is not None and vc.last_status.p1_pa == 201e3
    assert client.counter == 4  # one SYNC per request, counters 1..4


def test_standalone_modules_and_plant_without_at(channel: str) -> None:
    class OldPlant:
        def __init__(self) -> None:
            self.calls: list[tuple[float, float]] = []

        def set_valve_setpoints(self, p1: float, p2: float) -> None:
            self.calls.append((p1, p2))

        def measured_pressures(self) -> tuple[float, float]:
            return (1.0e5, 2.0e5)

        def sample_adc(self) -> int:
            return 11

    plant = OldPlant()
    cfg = CanConfig(autostart=True, heartbeat_period_s=0.0)
    b_valve = can.Bus(interface="virtual", channel=channel)
    b_adc = can.Bus(interface="virtual", channel=channel)
    master = can.Bus(interface="virtual", channel=channel)
    valve = ValveModuleEmulator(b_valve, plant, cfg)
    adc = AdcModuleEmulator(b_adc, plant, cfg)
    before = threading.active_count()
    try:
        valve.start()
        adc.start()
        assert threading.active_count() == before + 2
        ValveClient(cfg).write_setpoints(master, 300e3, 100e3)
        r = AdcClient(cfg).request_sample(master, timeout=0.5)
        assert r is not None and r.counts == 11
        assert wait_for(lambda: (300e3, 100e3) in plant.calls)
    finally:
        valve.stop()
        adc.stop()
        for b in (b_valve, b_adc, master):
            b.shutdown()
    assert threading.active_count() == before
    assert plant.calls[-1] == (200e3, 200e3)  # safe output on stop


def test_stop_joins_and_applies_safe_output(buses: tuple[can.BusABC, can.BusABC]) -> None:
    dev, master = buses
    plant = FakePlant()
    before = threading.active_count()
    host = DeviceHost.for_plant(dev, plant, FAST)
    with host:
        assert host.running and threading.active_count() == before + 1
        start_all(master)
        assert wait_for(lambda: operational(host))
        ValveClient(FAST).write_setpoints(master, 300e3, 100e3)
        assert wait_for(lambda: plant.setpoints[-1][:2] == (300e3, 100e3))
        t0 = time.monotonic()
    assert time.monotonic() - t0 < 0.2
    assert not host.running and threading.active_count() == before
    assert plant.setpoints[-1][:2] == (200e3, 200e3)
    host.stop()  # idempotent
    host.start()  # restartable: boots again
    try:
        assert recv_until(master, lambda m: m.arbitration_id == 0x710 and
                          bytes(m.data) == b"\x00") is not None
    finally:
        host.stop()


def test_host_rejects_mixed_buses_and_double_hosting(channel: str) -> None:
    a = can.Bus(interface="virtual", channel=channel)
    b = can.Bus(interface="virtual", channel=channel)
    try:
        plant = FakePlant()
        with pytest.raises(ValueError, match="one bus"):
            DeviceHost([ValveModuleEmulator(a, plant), AdcModuleEmulator(b, plant)])
        v = ValveModuleEmulator(a, plant)
        DeviceHost([v])
        with pytest.raises(ValueError, match="another host"):
            DeviceHost([v])
        with pytest.raises(RuntimeError, match="DeviceHost"):
            v.start()
    finally:
        a.shutdown()
        b.shutdown()


# --- bus helpers ----------------------------------------------------------------------------------
def test_open_bus_errors_and_virtual_default(channel: str) -> None:
    with pytest.raises(ValueError, match="unknown CAN interface"):
        open_bus("nonexistent", "x")
    with pytest.raises(ValueError, match="channel"):
        open_bus("virtual", "")
    with pytest.raises(ValueError, match="bitrate"):
        open_bus("virtual", channel, bitrate=-1)
    with pytest.raises(CanBusError, match="socketcan:pam_no_such_if"):
        open_bus("socketcan", "pam_no_such_if")
    bus = open_bus("virtual", channel, bitrate=500_000)
    try:
        assert bus.receive_own_messages is False  # type: ignore[attr-defined]
    finally:
        bus.shutdown()


def test_timebase_conversion() -> None:
    tb = Timebase()
    now = time.monotonic()
    assert abs(tb.to_monotonic(time.time(), now + 1e-3) - now) < 3e-3
    assert tb.to_monotonic(0.0, now) == now
    assert tb.to_monotonic(None, now) == now
    assert tb.to_monotonic(time.time() + 10.0, now) == now  # future: clamped, resynced
    assert tb.to_monotonic(time.time() - 10.0, now) == now  # far past: resynced
    assert tb.resyncs == 2


def test_with_realtime_rig(buses: tuple[can.BusABC, can.BusABC]) -> None:
    rig_mod = pytest.importorskip("pam_control.rig")
    try:
        rig = rig_mod.RealtimeRig(rig_mod.RigModel(rig_mod.load_preset("paper")))
    except Exception as exc:  # noqa: BLE001 - the rig is another module's work in progress
        pytest.skip(f"rig not usable: {exc}")
    dev, master = buses
    host = DeviceHost.for_plant(dev, rig, FAST)
    with host:
        start_all(master)
        assert wait_for(lambda: operational(host))
        client, vc = AdcClient(FAST), ValveClient(FAST)
        client.on_frame = vc.handle
        readings = []
        for _ in range(5):
            vc.write_setpoints(master, 200e3, 200e3)
            r = client.request_sample(master, timeout=0.5)
            assert r is not None
            readings.append(r)
            time.sleep(0.005)
        assert all(0 <= r.counts <= 4095 for r in readings)
        assert abs(readings[-1].counts - 2048) < 50  # at rest near theta = 0
        assert vc.last_status is not None
        assert host.errors == 0 and host.find(AdcModuleEmulator).errors == 0


def test_rpdo_timeout_ramps_linearly_at_the_configured_rate(
        buses: tuple[can.BusABC, can.BusABC]) -> None:
    """The module's own fallback (driver lost) ramps at fallback_ramp_pa_s, updated every 5 ms."""
    from pam_control.canbus.devices import FALLBACK_RAMP_PA_S

    dev, master = buses
    plant = FakePlant()
    rate = 250e3  # 50 kPa in 0.2 s
    with DeviceHost.for_plant(dev, plant, FAST, fallback_ramp_pa_s=rate) as host:
        start_all(master)
        assert wait_for(lambda: operational(host))
        ValveClient(FAST).write_setpoints(master, 250e3, 150e3)
        assert wait_for(lambda: plant.setpoints[-1][:2] == (250e3, 150e3))
        n = len(plant.setpoints)
        assert wait_for(lambda: plant.setpoints[-1][:2] == (200e3, 200e3), 2.0)
        valve = host.find(ValveModuleEmulator)
        assert valve.timeouts == 1 and valve.ramp is None
    ramp = plant.setpoints[n:]
    assert len(ramp) >= 10  # 0.2 s at 5 ms: ~40 updates (fewer on a loaded machine)
    p1 = [p for p, _, _ in ramp]
    assert all(b <= a for a, b in zip(p1, p1[1:], strict=False))  # monotone towards P0
    slopes = [(a[0] - b[0]) / (b[2] - a[2])
              for a, b in zip(ramp, ramp[1:], strict=False) if b[2] > a[2]]
    assert max(slopes) <= rate * 1.01  # never faster than the configured rate
    assert ramp[-1][2] - ramp[0][2] == pytest.approx(50e3 / rate, abs=0.05)
    assert FALLBACK_RAMP_PA_S == 25e3
    with pytest.raises(ValueError, match="fallback_ramp_pa_s"):
        ValveModuleEmulator(dev, plant, FAST, fallback_ramp_pa_s=-1.0)


def test_a_valid_rpdo_ends_the_fallback_ramp(rig: Any) -> None:
    host, plant, master = rig
    valve = host.find(ValveModuleEmulator)
    valve.fallback_ramp_pa_s = 10e3  # slow: the master comes back mid-ramp
    start_all(master)
    assert wait_for(lambda: operational(host))
    vc = ValveClient(FAST)
    vc.write_setpoints(master, 300e3, 100e3)
    assert wait_for(lambda: valve.ramp is not None, 1.0)
    vc.write_setpoints(master, 260e3, 140e3)
    assert wait_for(lambda: plant.setpoints[-1][:2] == (260e3, 140e3))
    assert valve.ramp is None
