"""CANopen object dictionaries and SDO (no rclpy).

The EDS files, the emulated modules' SDO server, and the drivers' SDO configuration
(:mod:`pam_control.canbus.sdo_config`), on ``inproc`` and ``pam_unix``.
"""

from __future__ import annotations

import struct
import time
import uuid
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import can
import canopen
import pytest
from pam_test_utils import wait_until

from pam_control.canbus import codec as c
from pam_control.canbus import objdict as od
from pam_control.canbus.bus import make_message, open_bus
from pam_control.canbus.client import send_nmt
from pam_control.canbus.codec import CanConfig
from pam_control.canbus.devices import AdcModuleEmulator, DeviceHost, ValveModuleEmulator
from pam_control.canbus.sdo_config import SdoConfigError, configure_module, settings_for

# power-on values of the emulated modules (what fake_hardware's can.* parameters would give)
RIG = CanConfig(heartbeat_period_s=0.1, heartbeat_timeout_s=0.5, valve_rpdo_timeout_s=5.0)


class Plant:
    """Constant readings; counts setpoint calls."""

    def __init__(self) -> None:
        self.calls = 0

    def set_valve_setpoints(self, p1: float, p2: float, at: float | None = None) -> None:
        self.calls += 1

    def measured_pressures(self, at: float | None = None) -> tuple[float, float]:
        return (200e3, 200e3)

    def sample_adc(self, at: float | None = None) -> int:
        return 2048


def wait_for(pred: Callable[[], bool], timeout: float = 3.0) -> bool:
    return wait_until(pred, timeout, period=0.002)


def _filters(*ids: int) -> list[dict[str, Any]]:
    return [{"can_id": i, "can_mask": 0x7FF, "extended": False} for i in ids]


@pytest.fixture(params=["inproc", "pam_unix"])
def rig(request, tmp_path, monkeypatch) -> Iterator[tuple[DeviceHost, Callable[..., can.BusABC]]]:
    """Serve both emulated modules on one bus; ``open_master(*ids)`` opens a driver bus."""
    monkeypatch.setenv("PAM_CAN_DIR", str(tmp_path / "can"))
    iface, channel = request.param, f"sdo-{uuid.uuid4().hex[:8]}"
    dev = open_bus(iface, channel)
    host = DeviceHost.for_plant(dev, Plant(), RIG, fallback_ramp_pa_s=0.0)
    opened: list[can.BusABC] = []

    def open_master(*ids: int) -> can.BusABC:
        bus = open_bus(iface, channel, can_filters=_filters(*ids) if ids else None)
        opened.append(bus)
        return bus

    host.start()
    yield host, open_master
    host.stop()
    for bus in (*opened, dev):
        bus.shutdown()


def _valve_settings(cfg: CanConfig = RIG, **kw: Any) -> Any:
    kw.setdefault("vendor_id", od.VENDOR_ID)
    kw.setdefault("product_code", od.VALVE_PRODUCT_CODE)
    return settings_for("valve", cfg, **kw)


def _valve_bus(open_master: Callable[..., can.BusABC], cfg: CanConfig = RIG) -> can.BusABC:
    n = cfg.valve_node_id
    return open_master(cfg.valve_tpdo_id, 0x700 + n, 0x80 + n, 0x580 + n)


# --- the EDS files -------------------------------------------------------------------------------
@pytest.mark.parametrize("kind", od.KINDS)
def test_the_package_eds_load_with_canopen(kind: str) -> None:
    path = od.default_eds(kind)
    d = canopen.import_od(str(path), 0x10)
    assert isinstance(d, canopen.ObjectDictionary)
    assert d[od.IDENTITY][1].default == od.VENDOR_ID
    product = od.VALVE_PRODUCT_CODE if kind == "valve" else od.ADC_PRODUCT_CODE
    assert d[od.IDENTITY][2].default == product
    assert d[od.HEARTBEAT_TIME].default == 100
    assert d[od.TPDO1_COMM][1].default == 0x180 + 0x10  # $NODEID resolved
    assert d[0x1000].default & 0xFFFF == 401  # CiA 401 device profile
    maps = (od.RPDO1_MAP, od.TPDO1_MAP) if kind == "valve" else (od.TPDO1_MAP,)
    for idx in maps:  # the default mapping is today's frame layout
        assert od.mapping_layout(od.mapping_entries(d, idx)) == od.PDO_LAYOUTS[(kind, idx)]
    if kind == "valve":
        assert d[od.RPDO1_COMM][5].default == 100  # RPDO event timer = deadline, ms
        assert od.mapping_entries(d, od.RPDO1_MAP) == (0x64110110, 0x64110210)


def test_a_missing_or_broken_eds_is_a_clear_error(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="does not exist"):
        od.load_od(tmp_path / "nope.eds", 1)
    bad = tmp_path / "bad.eds"
    bad.write_text("[1017]\nParameterName=x\nObjectType=0x7\nDataType=0xZZ\n")
    with pytest.raises(ValueError, match="cannot be read"):
        od.load_od(bad, 1)


def test_abort_codes_have_their_meaning() -> None:
    assert "read-only" in od.abort_text(0x06010002)
    assert "does not exist" in od.abort_text(0x06020000)
    assert "unknown" in od.abort_text(0x12345678)


# --- the emulated modules answer SDO -------------------------------------------------------------
def test_a_raw_sdo_upload_of_the_identity_is_answered(rig: Any) -> None:
    """Expedited upload 0x1018:01 as bytes on the wire: 0x610 -> 0x590 (none on the old main)."""
    host, open_master = rig
    master = open_master(0x590)
    master.send(make_message(0x610, bytes([0x40, 0x18, 0x10, 0x01, 0, 0, 0, 0])))
    answer = master.recv(2.0)
    assert answer is not None and answer.arbitration_id == 0x590
    ccs, index, sub, value = struct.unpack("<BHBI", bytes(answer.data))
    assert (ccs & 0xE0, index, sub, value) == (0x40, 0x1018, 1, od.VENDOR_ID)


def test_sdo_upload_and_download_with_canopen_client(rig: Any) -> None:
    host, open_master = rig
    master = open_master(0x5A0, 0x590)
    network = canopen.Network(master)
    adc = network.add_node(0x20, str(od.default_eds("adc")))
    notifier = can.Notifier(master, network.listeners, 0.02)
    try:
        assert adc.sdo[od.IDENTITY][2].raw == od.ADC_PRODUCT_CODE
        assert adc.sdo[od.HEARTBEAT_TIME].raw == 100  # the power-on value, from cfg
        adc.sdo[od.HEARTBEAT_TIME].raw = 250
        module = host.find(AdcModuleEmulator)
        assert module.heartbeat_period_s == pytest.approx(0.25)
        assert adc.sdo[od.HEARTBEAT_TIME].raw == 250
        with pytest.raises(canopen.SdoAbortedError) as err:  # read-only
            adc.sdo[od.IDENTITY][1].raw = 1
        assert err.value.code == 0x06010002
        with pytest.raises(canopen.SdoAbortedError) as err:  # fixed: its TPDO is synchronous
            adc.sdo[od.TPDO1_COMM][2].raw = 254
        assert err.value.code == 0x06090030
        with pytest.raises(canopen.SdoAbortedError) as err:  # not the codec's layout
            adc.sdo[od.TPDO1_MAP][1].raw = 0x21000008
        assert err.value.code == 0x06040041
        assert module.objects.aborts == 3
    finally:
        notifier.stop()


def test_a_written_heartbeat_time_changes_the_heartbeat_and_reset_restores_it(rig: Any) -> None:
    host, open_master = rig
    master = open_master(0x590, 0x710)
    configure_module(master, _valve_settings(CanConfig(
        heartbeat_period_s=0.02, heartbeat_timeout_s=0.1, valve_rpdo_timeout_s=5.0)))
    valve = host.find(ValveModuleEmulator)
    assert valve.heartbeat_period_s == pytest.approx(0.02)
    stamps: list[float] = []
    end = time.monotonic() + 5.0
    while len(stamps) < 10 and time.monotonic() < end:
        msg = master.recv(1.0)
        if msg is not None and msg.arbitration_id == 0x710:
            stamps.append(msg.timestamp)
    assert len(stamps) == 10
    # a beat is never early: at the power-on 100 ms no two are 80 ms apart; at 20 ms most are
    assert min(b - a for a, b in zip(stamps, stamps[1:], strict=False)) < 0.08
    send_nmt(master, RIG, c.NMT_RESET_NODE, RIG.valve_node_id)
    assert wait_for(lambda: valve.heartbeat_period_s == pytest.approx(0.1))


def test_a_stopped_module_does_not_answer_sdo(rig: Any) -> None:
    host, open_master = rig
    master = _valve_bus(open_master)
    send_nmt(master, RIG, c.NMT_STOP, RIG.valve_node_id)
    valve = host.find(ValveModuleEmulator)
    assert wait_for(lambda: valve.nmt_state == c.STATE_STOPPED)
    with pytest.raises(SdoConfigError, match="no answer within"):
        configure_module(master, _valve_settings(timeout_s=0.05))


# --- the driver's configuration ------------------------------------------------------------------
def test_configure_writes_heartbeat_rpdo_deadline_fallback_ramp_and_reads_identity(
        rig: Any) -> None:
    host, open_master = rig
    master = _valve_bus(open_master)
    cfg = CanConfig(heartbeat_period_s=0.2, heartbeat_timeout_s=0.6, valve_rpdo_timeout_s=0.05,
                    valve_fallback_ramp_pa_s=30e3)
    valve = host.find(ValveModuleEmulator)
    assert valve.fallback_ramp_pa_s == 0.0  # the fixture's module powers on stepping
    report = configure_module(master, _valve_settings(cfg))
    assert (valve.heartbeat_period_s, valve.rpdo_timeout_s) == (0.2, 0.05)
    assert valve.fallback_ramp_pa_s == 30e3
    assert report.identity.vendor_id == od.VENDOR_ID
    assert report.identity.product_code == od.VALVE_PRODUCT_CODE
    assert report.written == ["0x1017:00 = 0xc8", "0x1400:05 = 0x32", "0x2001:00 = 0x7530"]
    assert "pam_valve_module.eds" in report.summary()
    again = configure_module(master, _valve_settings(cfg))
    assert again.written == []  # already right: nothing written
    # the notifier is gone: the driver's own recv sees the module's frames again
    assert wait_for(lambda: (m := master.recv(0.05)) is not None and m.arbitration_id == 0x710)


def test_the_rpdo_deadline_written_over_sdo_is_when_the_module_falls_back(rig: Any) -> None:
    host, open_master = rig
    master = _valve_bus(open_master)
    valve = host.find(ValveModuleEmulator)
    send_nmt(master, RIG, c.NMT_START, RIG.valve_node_id)
    assert wait_for(lambda: valve.nmt_state == c.STATE_OPERATIONAL)
    master.send(make_message(*c.encode_valve_setpoints(RIG, 250e3, 150e3)))
    assert valve.rpdo_timeout_s == 5.0  # the power-on deadline
    # a step fallback (0x2001 = 0): this test is about the deadline; the default 25 kPa/s ramp
    # would take 2 s from this pair, the ramp itself is test_can_devices' subject
    configure_module(master, _valve_settings(CanConfig(
        heartbeat_period_s=0.1, heartbeat_timeout_s=0.5, valve_rpdo_timeout_s=0.05,
        valve_fallback_ramp_pa_s=0.0)))
    assert valve.fallback_ramp_pa_s == 0.0
    t_last = time.monotonic()
    master.send(make_message(*c.encode_valve_setpoints(RIG, 250e3, 150e3)))
    assert wait_for(lambda: valve.timeouts >= 1, timeout=4.0)  # long before the power-on 5 s
    assert time.monotonic() - t_last < 4.5
    # fell back (step); a frame delayed past the 50 ms deadline on a loaded machine (pam_unix
    # crosses processes) may be applied after the fallback and expire again: wait for it
    safe = (RIG.valve_safe_pa, RIG.valve_safe_pa)
    assert wait_for(lambda: valve.setpoints == safe, timeout=2.0), valve.setpoints


def test_a_wrong_identity_refuses_with_both_values(rig: Any) -> None:
    host, open_master = rig
    master = _valve_bus(open_master)
    with pytest.raises(SdoConfigError) as err:
        configure_module(master, _valve_settings(product_code=0x1234))
    text = str(err.value)
    assert "product code" in text and "0x00000401" in text and "0x00001234" in text
    assert host.find(ValveModuleEmulator).heartbeat_period_s == 0.1  # nothing written
    with pytest.raises(SdoConfigError, match="vendor id"):
        configure_module(master, _valve_settings(vendor_id=0x99))
    configure_module(master, _valve_settings(vendor_id=0, product_code=0))  # 0 = any


def test_an_sdo_abort_refuses_with_the_code_and_its_meaning(rig: Any) -> None:
    """The driver wants TPDO1 on 0x290; the fake rig's module is fixed on 0x190: it aborts."""
    host, open_master = rig
    master = _valve_bus(open_master)
    moved = CanConfig(heartbeat_period_s=0.1, heartbeat_timeout_s=0.5, valve_tpdo_cob_id=0x290)
    with pytest.raises(SdoConfigError) as err:
        configure_module(master, _valve_settings(moved))
    text = str(err.value)
    assert "0x1800:01" in text and "0x06090030" in text and "value range exceeded" in text


def test_no_module_is_no_answer_within_the_timeout(rig: Any) -> None:
    host, open_master = rig
    cfg = CanConfig(valve_node_id=0x11, heartbeat_timeout_s=0.5)
    master = _valve_bus(open_master, cfg)
    t0 = time.monotonic()
    with pytest.raises(SdoConfigError, match=r"node 0x11\).*no answer within 0\.05 s"):
        configure_module(master, _valve_settings(cfg, timeout_s=0.05))
    assert time.monotonic() - t0 < 3.0


def test_the_adc_module_is_configured_too(rig: Any) -> None:
    host, open_master = rig
    n = RIG.adc_node_id
    master = open_master(RIG.adc_tpdo_id, 0x700 + n, 0x580 + n)
    cfg = CanConfig(heartbeat_period_s=0.05, heartbeat_timeout_s=0.2)
    report = configure_module(master, settings_for(
        "adc", cfg, vendor_id=od.VENDOR_ID, product_code=od.ADC_PRODUCT_CODE))
    assert report.written == ["0x1017:00 = 0x32"]
    assert host.find(AdcModuleEmulator).heartbeat_period_s == pytest.approx(0.05)
    with pytest.raises(SdoConfigError, match="product code"):
        configure_module(master, settings_for("adc", cfg, vendor_id=od.VENDOR_ID,
                                              product_code=od.VALVE_PRODUCT_CODE))


# --- DCF files -----------------------------------------------------------------------------------
def _dcf(tmp_path: Path, kind: str, edits: dict[str, str]) -> str:
    """Write the package's EDS with ``ParameterValue`` / other keys added to some sections."""
    text = od.default_eds(kind).read_text()
    for section, line in edits.items():
        text = text.replace(f"[{section}]\n", f"[{section}]\n{line}\n", 1)
    path = tmp_path / f"{kind}.dcf"
    path.write_text(text)
    return str(path)


def test_a_dcf_contradicting_the_parameters_is_refused_before_any_sdo(tmp_path: Path) -> None:
    path = _dcf(tmp_path, "valve", {"1400sub5": "ParameterValue=250"})
    with pytest.raises(SdoConfigError, match=r"0x1400:05.*= 250.*give 100"):
        configure_module(None, _valve_settings(  # type: ignore[arg-type] - no bus needed
            CanConfig(valve_rpdo_timeout_s=0.1), eds_file=path))


def test_a_dcf_mapping_that_is_not_the_frame_layout_is_refused(tmp_path: Path) -> None:
    path = _dcf(tmp_path, "valve", {"1A00sub3": "ParameterValue=0x20000010"})
    with pytest.raises(SdoConfigError, match=r"0x1a00 gives fields of \(16, 16, 16\) bit"):
        configure_module(None, _valve_settings(eds_file=path))  # type: ignore[arg-type]


def test_a_dcf_is_applied_over_sdo(rig: Any, tmp_path: Path) -> None:
    """A DCF value for an object the driver does not set from parameters is written."""
    host, open_master = rig
    master = _valve_bus(open_master)
    path = _dcf(tmp_path, "valve", {"1800sub2": "ParameterValue=1",
                                    "1400sub2": "ParameterValue=254"})
    report = configure_module(master, _valve_settings(eds_file=path))
    assert "0x1400:02 = 0xfe" in report.written
    assert host.find(ValveModuleEmulator).objects.value(od.RPDO1_COMM, 2) == 254


def test_sdo_and_the_pdo_hot_path_stay_apart(rig: Any) -> None:
    """PDOs never reach the SDO server; SDO frames are not counted as rejected PDO frames."""
    host, open_master = rig
    master = open_master(0x590, 0x1A0)
    send_nmt(master, RIG, c.NMT_START, 0)
    assert wait_for(lambda: all(m.nmt_state == c.STATE_OPERATIONAL for m in host.modules))
    for k in range(1, 6):
        master.send(make_message(*c.encode_sync(RIG, k)))
        master.send(make_message(*c.encode_valve_setpoints(RIG, 210e3, 190e3)))
    assert wait_for(lambda: host.find(AdcModuleEmulator).samples == 5)
    assert all(m.objects.requests == 0 for m in host.modules)
    master.send(make_message(0x610, bytes([0x40, 0x17, 0x10, 0, 0, 0, 0, 0])))
    master.send(make_message(0x610, bytes([0x40, 0x17, 0x10, 0])))  # DLC 4: not an SDO frame
    assert wait_for(lambda: host.sdo_rejected == 1)
    answer = None
    while (msg := master.recv(1.0)) is not None:
        if msg.arbitration_id == 0x590:
            answer = msg
            break
    assert answer is not None and struct.unpack_from("<H", bytes(answer.data), 4)[0] == 100
    assert host.find(ValveModuleEmulator).objects.requests == 1
    assert host.decoder.total_rejected == 0


def test_objects_the_dcf_does_not_list_are_still_read(rig: Any, tmp_path: Path) -> None:
    """A vendor EDS may list only the mandatory 0x1018:01: the rest is read raw from the module."""
    host, open_master = rig
    master = _valve_bus(open_master)
    text = od.default_eds("valve").read_text()
    for sub in (2, 3, 4):
        start = text.index(f"[1018sub{sub}]")
        text = text[:start] + text[text.index("\n\n", start) + 2:]
    path = tmp_path / "short_identity.eds"
    path.write_text(text.replace("[1018]\nParameterName=Identity object\nObjectType=0x9\n"
                                 "SubNumber=5", "[1018]\nParameterName=Identity object\n"
                                 "ObjectType=0x9\nSubNumber=2"))
    assert 2 not in od.load_od(path, 0x10)[od.IDENTITY]
    report = configure_module(master, _valve_settings(eds_file=str(path)))
    assert report.identity.product_code == od.VALVE_PRODUCT_CODE
    assert report.identity.serial == 1


def test_a_module_without_a_settable_fallback_ramp_is_configured_without_it(
        rig: Any, tmp_path: Path) -> None:
    """0x2001 is optional: a vendor EDS without it is not refused and the object not written."""
    host, open_master = rig
    master = _valve_bus(open_master)
    text = od.default_eds("valve").read_text()
    start = text.index("[2001]")
    text = text[:start] + text[text.index("\n\n", start) + 2:]
    path = tmp_path / "no_ramp.eds"
    path.write_text(text.replace("SupportedObjects=2\n1=0x2000\n2=0x2001", "SupportedObjects=1"
                                 "\n1=0x2000"))
    assert od.FALLBACK_RAMP_OBJECT not in od.load_od(path, 0x10)
    report = configure_module(master, _valve_settings(eds_file=str(path)))
    assert not any(w.startswith("0x2001") for w in report.written)
    assert host.find(ValveModuleEmulator).fallback_ramp_pa_s == 0.0  # left as it powered on


def test_an_nmt_reset_restores_the_power_on_fallback_ramp(rig: Any) -> None:
    host, open_master = rig
    master = _valve_bus(open_master)
    valve = host.find(ValveModuleEmulator)
    configure_module(master, _valve_settings())
    assert valve.fallback_ramp_pa_s == RIG.valve_fallback_ramp_pa_s
    send_nmt(master, RIG, c.NMT_RESET_NODE, RIG.valve_node_id)
    assert wait_for(lambda: valve.fallback_ramp_pa_s == 0.0)


def test_a_dcf_without_the_rpdo_objects_is_a_clear_refusal(tmp_path: Path) -> None:
    text = od.default_eds("valve").read_text()
    start = text.index("[1400sub2]")
    path = tmp_path / "no_type.eds"
    path.write_text(text[:start] + text[text.index("\n\n", start) + 2:])
    with pytest.raises(SdoConfigError, match=r"0x1400:02 is not in the EDS/DCF"):
        configure_module(None, _valve_settings(eds_file=str(path)))  # type: ignore[arg-type]
