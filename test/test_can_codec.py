"""Tests of the pure CAN frame codec (pam_control.canbus.codec)."""

from __future__ import annotations

import math
import random

import pytest

from pam_control.canbus import codec as c
from pam_control.canbus.codec import CanConfig, CodecError, FrameDecoder

CFG = CanConfig()


# --- configuration -----------------------------------------------------------------------------
def test_defaults_follow_predefined_connection_set() -> None:
    assert CFG.valve_rpdo_id == 0x210
    assert CFG.valve_tpdo_id == 0x190
    assert CFG.adc_tpdo_id == 0x1A0
    assert CFG.heartbeat_id(0x10) == 0x710
    assert CFG.emcy_id(0x20) == 0x0A0
    assert CFG.adc_max_counts == 4095
    assert CFG.pressure_pa_per_count == 100.0
    assert CFG.valve_safe_pa == 200e3


def test_explicit_cob_ids_and_roundtrip_dict() -> None:
    cfg = CanConfig.from_dict({"valve_node_id": 5, "adc_tpdo_cob_id": 0x181})
    assert cfg.valve_rpdo_id == 0x205 and cfg.adc_tpdo_id == 0x181
    assert CanConfig.from_dict(cfg.to_dict()) == cfg


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("valve_node_id", 0),
        ("valve_node_id", 128),
        ("valve_node_id", True),
        ("adc_node_id", 0x10),  # same as valve
        ("sync_id", 0x800),
        ("sync_overflow", 241),
        ("heartbeat_period_s", -0.1),
        ("heartbeat_timeout_s", 0.05),  # <= period
        ("pressure_pa_per_count", 0.0),
        ("pressure_pa_per_count", math.nan),
        ("valve_p_max_pa", -1.0),
        ("valve_p_max_pa", 1e9),
        ("valve_safe_pa", 700e3),
        ("valve_rpdo_timeout_s", 0.0),
        ("adc_bits", 17),
        ("autostart", 1),
        ("valve_tpdo_cob_id", 0x1A0),  # collides with the ADC TPDO
        ("sync_counter", "yes"),
    ],
)
def test_config_validation_names_field(field: str, value: object) -> None:
    with pytest.raises(ValueError, match=field):
        CanConfig(**{field: value})


def test_from_dict_rejects_unknown_key() -> None:
    with pytest.raises(ValueError, match="valve_nodeid"):
        CanConfig.from_dict({"valve_nodeid": 3})


# --- round trips -------------------------------------------------------------------------------
def _rt(arb: int, data: bytes, is_remote: bool = False) -> object:
    dec = FrameDecoder(CFG)
    rec = dec.decode(arb, data, is_remote)
    assert dec.total_rejected == 0, dec.last_error
    return rec


def test_sync_roundtrip() -> None:
    assert c.encode_sync(CFG) == (0x080, b"")
    assert _rt(*c.encode_sync(CFG)) == c.Sync(None)
    assert _rt(*c.encode_sync(CFG, 7)) == c.Sync(7)
    assert _rt(*c.encode_sync(CFG, 240)) == c.Sync(240)


def test_nmt_and_heartbeat_roundtrip() -> None:
    assert c.encode_nmt(CFG, c.NMT_START, 0x10) == (0x000, b"\x01\x10")
    assert _rt(*c.encode_nmt(CFG, c.NMT_STOP, 0)) == c.Nmt(c.NMT_STOP, 0)
    for state in (c.STATE_BOOTUP, c.STATE_STOPPED, c.STATE_OPERATIONAL, c.STATE_PRE_OPERATIONAL):
        assert _rt(*c.encode_heartbeat(CFG, 0x20, state)) == c.Heartbeat(0x20, state)
    assert c.encode_heartbeat(CFG, 0x10, c.STATE_PRE_OPERATIONAL) == (0x710, b"\x7f")


def test_valve_setpoints_roundtrip_and_layout() -> None:
    arb, data = c.encode_valve_setpoints(CFG, 250e3, 150e3)
    assert arb == 0x210
    assert data == (2500).to_bytes(2, "little") + (1500).to_bytes(2, "little")
    assert _rt(arb, data) == c.ValveSetpoints(250e3, 150e3)
    # quantised to 100 Pa, negative allowed on the wire (the module clamps)
    rec = _rt(*c.encode_valve_setpoints(CFG, 123_456.0, -1_000.0))
    assert rec == c.ValveSetpoints(123_500.0, -1_000.0)


def test_valve_status_roundtrip() -> None:
    arb, data = c.encode_valve_status(CFG, 201e3, 199.9e3, c.VALVE_STATUS_P1_CLAMPED)
    assert arb == 0x190 and len(data) == 5
    rec = _rt(arb, data)
    assert rec == c.ValveStatus(201e3, 199.9e3, c.VALVE_STATUS_P1_CLAMPED)


def test_adc_roundtrip_and_rtr() -> None:
    arb, data = c.encode_adc_sample(CFG, 4095, 17, c.ADC_STATUS_MODULE_SEQ)
    assert arb == 0x1A0 and data == b"\xff\x0f\x11\x08"
    assert _rt(arb, data) == c.AdcSample(4095, 17, c.ADC_STATUS_MODULE_SEQ)
    assert _rt(*c.encode_adc_sample(CFG, 0, 0, 0)) == c.AdcSample(0, 0, 0)
    arb, _ = c.encode_adc_request(CFG)
    assert _rt(arb, b"", True) == c.AdcRequest()


def test_emcy_roundtrip() -> None:
    arb, data = c.encode_emcy(CFG, 0x10, c.EMCY_RPDO_TIMEOUT, 0x11, b"ab")
    assert arb == 0x090 and len(data) == 8
    assert _rt(arb, data) == c.Emcy(0x10, 0x8250, 0x11, b"ab\x00\x00\x00")


def test_custom_scaling() -> None:
    with pytest.raises(ValueError, match="valve_p_max_pa"):
        CanConfig(pressure_pa_per_count=10.0)  # 600 kPa does not fit 32767 * 10 Pa
    cfg = CanConfig(pressure_pa_per_count=10.0, valve_p_max_pa=300e3)
    arb, data = c.encode_valve_setpoints(cfg, 200_000.0, 0.0)
    assert FrameDecoder(cfg).decode(arb, data) == c.ValveSetpoints(200_000.0, 0.0)
    with pytest.raises(CodecError, match="p1_pa"):
        c.encode_valve_setpoints(cfg, 400_000.0, 0.0)  # > 32767 * 10 Pa


# --- encode errors ------------------------------------------------------------------------------
@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf, 3.3e6, -3.3e6, "x", None])
def test_encode_setpoints_rejects_bad_value(bad: object) -> None:
    with pytest.raises(CodecError, match="p2_pa") as info:
        c.encode_valve_setpoints(CFG, 200e3, bad)  # type: ignore[arg-type]
    assert isinstance(info.value, ValueError)
    assert repr(bad) in str(info.value) or str(bad) in str(info.value)


@pytest.mark.parametrize(
    "call",
    [
        lambda: c.encode_sync(CFG, 0),
        lambda: c.encode_sync(CFG, 241),
        lambda: c.encode_nmt(CFG, 0x03, 1),
        lambda: c.encode_nmt(CFG, c.NMT_START, 128),
        lambda: c.encode_heartbeat(CFG, 1, 0x06),
        lambda: c.encode_adc_sample(CFG, 4096, 0, 0),
        lambda: c.encode_adc_sample(CFG, -1, 0, 0),
        lambda: c.encode_adc_sample(CFG, 1.5, 0, 0),
        lambda: c.encode_adc_sample(CFG, 1, 256, 0),
        lambda: c.encode_valve_status(CFG, 0.0, 0.0, 300),
        lambda: c.encode_emcy(CFG, 1, 0x10000, 0),
        lambda: c.encode_emcy(CFG, 1, 0, 0, b"123456"),
    ],
)
def test_encode_rejects_out_of_range(call: object) -> None:
    with pytest.raises(CodecError):
        call()  # type: ignore[operator]


# --- malformed input -----------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("arb", "data", "remote", "extended", "reason"),
    [
        (0x210, b"\x00\x00\x00", False, False, "wrong_dlc"),
        (0x210, b"\x00" * 5, False, False, "wrong_dlc"),
        (0x190, b"\x00" * 4, False, False, "wrong_dlc"),
        (0x1A0, b"\x00" * 5, False, False, "wrong_dlc"),
        (0x080, b"\x01\x02", False, False, "wrong_dlc"),
        (0x000, b"\x01", False, False, "wrong_dlc"),
        (0x710, b"", False, False, "wrong_dlc"),
        (0x090, b"\x00" * 7, False, False, "wrong_dlc"),
        (0x123, b"\x00", False, False, "unknown_id"),
        (0x211, b"\x00" * 4, False, False, "unknown_id"),
        (0x210, b"\x00" * 4, False, True, "extended_id"),
        (0x210, b"", True, False, "remote_frame"),
        (0x710, b"", True, False, "remote_frame"),  # node guarding: not supported
        (0x1A0, b"\x00\x10\x00\x00", False, False, "out_of_range"),  # 4096 counts
        (0x080, b"\x00", False, False, "out_of_range"),
        (0x080, b"\xf1", False, False, "out_of_range"),
        (0x000, b"\x03\x10", False, False, "out_of_range"),
        (0x000, b"\x01\x80", False, False, "out_of_range"),
        (0x710, b"\x06", False, False, "out_of_range"),
    ],
)
def test_malformed_rejected_and_counted(
    arb: int, data: bytes, remote: bool, extended: bool, reason: str
) -> None:
    dec = FrameDecoder(CFG)
    assert dec.decode(arb, data, remote, extended) is None
    assert dec.rejected[reason] == 1
    assert dec.total_rejected == 1 and dec.accepted == 0
    assert dec.last_error


def test_error_frame_and_garbage_never_raise() -> None:
    dec = FrameDecoder(CFG)
    assert dec.decode(0x210, b"\x00" * 4, is_error=True) is None
    assert dec.decode("0x210", b"\x00" * 4) is None  # type: ignore[arg-type]
    assert dec.decode(0x210, None) is None  # type: ignore[arg-type]
    assert dec.decode(0x210, 12345) is None  # type: ignore[arg-type]
    assert dec.decode_message(object()) is None
    assert dec.rejected["error_frame"] == 1
    assert dec.rejected["bad_input"] == 4
    assert dec.stats()["accepted"] == 0


def test_decoder_fuzz_never_raises() -> None:
    rng = random.Random(4)
    dec = FrameDecoder(CFG)
    n = 5000
    for _ in range(n):
        arb = rng.choice([0x000, 0x080, 0x190, 0x1A0, 0x210, 0x710, 0x720, 0x090,
                          rng.randrange(0, 0x800)])
        data = bytes(rng.randrange(256) for _ in range(rng.randrange(9)))
        dec.decode(arb, data, rng.random() < 0.1, rng.random() < 0.05)
    assert dec.accepted + dec.total_rejected == n
    assert dec.rejected["bad_input"] == 0


def test_decoder_respects_custom_ids() -> None:
    cfg = CanConfig(valve_node_id=1, adc_node_id=2, sync_id=0x081 - 1, adc_tpdo_cob_id=0x185)
    dec = FrameDecoder(cfg)
    assert dec.decode(0x185, b"\x00\x08\x01\x00") == c.AdcSample(2048, 1, 0)
    assert dec.decode(0x1A0, b"\x00\x08\x01\x00") is None
    assert dec.rejected["unknown_id"] == 1
    assert dec.decode(0x185, b"", True) == c.AdcRequest()
