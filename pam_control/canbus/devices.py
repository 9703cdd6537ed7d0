"""Emulated CAN I/O modules of the fake rig: a valve module and a potentiometer ADC module.

The emulators host a *plant* (duck-typed; in the fake rig a
``pam_control.rig.cosim.RealtimeRig``) and answer on a python-can bus exactly as the
modules specified in ``msg_docs/can_protocol.md`` would::

    plant.set_valve_setpoints(p1_pa, p2_pa, at=t)   # valve RPDO1 received
    plant.measured_pressures(at=t) -> (p1_pa, p2_pa) # valve TPDO1 on SYNC
    plant.sample_adc(at=t) -> int                    # ADC TPDO1 on SYNC / RTR

``t`` is the ``time.monotonic()`` instant of the event: the python-can timestamp of the
frame that caused it (``time.time()`` at send on the ``virtual`` interface, at reception
on SocketCAN) converted with a :class:`~pam_control.canbus.bus.Timebase` whose offset is
measured once when the host starts; a frame without timestamp uses "now". A plant
method without an ``at`` parameter is called without it.

Threading: a :class:`DeviceHost` serves any number of modules from **one bus and one
thread** (receive, decode, dispatch, heartbeat and RPDO-deadline timers, all sends). On the
``inproc`` interface (:mod:`pam_control.canbus.inproc`) frames are instead dispatched in the
sender's thread, under the host's lock, and the thread only runs the modules' timers: the
modules answer before ``send`` returns, without the two thread wake-ups a SYNC round trip
costs on ``virtual``. Use
``DeviceHost.for_plant(bus, plant, cfg)`` for the fake rig. A single module can also be run
alone with its own ``start()``/``stop()`` (it then creates its own host); two modules run
that way need two Bus objects, since two threads reading one Bus would steal each
other's frames.

SDO and the object dictionary: every module has its EDS loaded into a
:class:`~pam_control.canbus.sdo_server.ModuleDictionary` (``objects``; canopen's
``LocalNode``/``SdoServer``, no canopen Network). The host hands it the SDO requests
``0x600 + node`` (pre-operational and operational, not stopped, as CiA 301 says) and the answers
``0x580 + node`` go out like every other frame. Written values take effect: the heartbeat
producer time (0x1017), the valve module's RPDO deadline (0x1400:05, 0 = off); the PDO
communication and mapping objects accept only the fake rig's fixed layout (an abort otherwise).
NMT reset node / communication restores the power-on values (``cfg``). The PDO hot path (SYNC,
RPDO1, TPDO1) does not go through canopen: it stays the hand-written codec.
"""

from __future__ import annotations

import inspect
import logging
import math
import threading
import time
from collections.abc import Callable, Sequence
from typing import Any, Protocol, TypeVar

import can

from pam_control.canbus.bus import Timebase, make_message
from pam_control.canbus.codec import (
    ADC_STATUS_MODULE_SEQ,
    ADC_STATUS_ON_REQUEST,
    ADC_STATUS_OVERRANGE,
    ADC_STATUS_SENSOR_FAULT,
    EMCY_ERROR_RESET,
    EMCY_RPDO_TIMEOUT,
    FALLBACK_RAMP_PA_S,
    NMT_ENTER_PRE_OPERATIONAL,
    NMT_RESET_COMMUNICATION,
    NMT_RESET_NODE,
    NMT_START,
    NMT_STOP,
    STATE_BOOTUP,
    STATE_OPERATIONAL,
    STATE_PRE_OPERATIONAL,
    STATE_STOPPED,
    VALVE_STATUS_P1_CLAMPED,
    VALVE_STATUS_P2_CLAMPED,
    VALVE_STATUS_RPDO_TIMEOUT,
    VALVE_STATUS_SAFE_OUTPUT,
    VALVE_STATUS_SENSOR_FAULT,
    AdcRequest,
    CanConfig,
    FrameDecoder,
    Nmt,
    Record,
    Sync,
    ValveSetpoints,
    encode_adc_sample,
    encode_emcy,
    encode_heartbeat,
    encode_valve_status,
)
from pam_control.canbus.inproc import InProcessBus
from pam_control.canbus.objdict import (
    FALLBACK_RAMP_OBJECT,
    HEARTBEAT_TIME,
    RPDO1_COMM,
    SYNC_COB_ID,
    TPDO1_COMM,
)
from pam_control.canbus.ramp import MAX_STEP_S, PressureRamp
from pam_control.canbus.sdo_server import ModuleDictionary

__all__ = ["AdcModuleEmulator", "DeviceHost", "FALLBACK_RAMP_PA_S", "Plant",
           "ValveModuleEmulator"]

FALLBACK_UPDATE_S = 0.005
"""Output update period [s] of the valve module while it ramps."""

_log = logging.getLogger(__name__)
_INF = math.inf
_T = TypeVar("_T", bound="_ModuleEmulator")


class Plant(Protocol):
    """What the emulators need from the rig (``at`` = monotonic event time, s)."""

    def set_valve_setpoints(self, p1_pa: float, p2_pa: float, at: float | None = None) -> None:
        """Command both regulators (gauge Pa) from instant ``at`` on."""

    def measured_pressures(self, at: float | None = None) -> tuple[float, float]:
        """Return the regulators' outlet pressure readings (gauge Pa) at ``at``."""

    def sample_adc(self, at: float | None = None) -> int:
        """Return the potentiometer ADC counts sampled at ``at``."""


def _with_at(fn: Callable[..., Any]) -> Callable[..., Any]:
    """Return ``fn`` if it takes ``at=``, else a wrapper that drops it."""
    try:
        params = inspect.signature(fn).parameters.values()
    except (TypeError, ValueError):
        return fn
    if any(p.name == "at" or p.kind is p.VAR_KEYWORD for p in params):
        return fn

    def call(*args: Any, at: float | None = None) -> Any:
        return fn(*args)

    return call


class _ModuleEmulator:
    """NMT slave + heartbeat producer common to both modules (runs on a host's thread)."""

    kind = "module"

    def __init__(self, bus: can.BusABC, plant: Any, cfg: CanConfig | None, node_id: int) -> None:
        self.bus = bus
        self.plant = plant
        self.cfg = cfg if cfg is not None else CanConfig()
        self.node_id = node_id
        self.state = STATE_BOOTUP
        self.handled = 0
        self.ignored = 0
        self.sent = 0
        self.errors = 0
        self._next_hb = _INF
        self._host: DeviceHost | None = None
        self._own_host: DeviceHost | None = None
        self.heartbeat_period_s = self.cfg.heartbeat_period_s
        """Heartbeat producer time [s] now (0x1017; power-on value ``cfg.heartbeat_period_s``)."""
        self.objects = ModuleDictionary(node_id, self.kind, self._send_raw,
                                        fixed=self._fixed_objects(), on_write=self._sdo_write,
                                        on_read=self._sdo_read)
        """Object dictionary + SDO server (see the module docstring)."""

    # --- public -------------------------------------------------------------------------
    @property
    def nmt_state(self) -> int:
        """Current NMT state (``STATE_*``)."""
        return self.state

    def start(self) -> None:
        """Run this module alone on its own host thread (see module docstring)."""
        if self._own_host is not None:
            return
        if self._host is not None:
            raise RuntimeError(f"{self.kind} module is served by a DeviceHost; start that")
        self._own_host = DeviceHost([self])
        self._own_host.start()

    def stop(self) -> None:
        """Stop the module's own host (joins its thread; applies the safe output)."""
        host, self._own_host = self._own_host, None
        if host is not None:
            host.stop()
            self._host = None

    def stats(self) -> dict[str, int]:
        """Return counters: handled, ignored, sent, errors, state, sdo_requests, sdo_aborts."""
        return {
            "state": self.state,
            "handled": self.handled,
            "ignored": self.ignored,
            "sent": self.sent,
            "errors": self.errors,
            "sdo_requests": self.objects.requests,
            "sdo_aborts": self.objects.aborts,
        }

    # --- object dictionary (SDO) ----------------------------------------------------------------
    def _fixed_objects(self) -> dict[tuple[int, int], frozenset[int]]:
        """Objects whose value the emulator cannot change (its frame layout is hand-written)."""
        return {(SYNC_COB_ID, 0): frozenset({self.cfg.sync_id})}

    def _tpdo_fixed(self, cob_id: int) -> dict[tuple[int, int], frozenset[int]]:
        # synchronous (type 1: every SYNC), no inhibit time, no event timer
        return {(TPDO1_COMM, 1): frozenset({cob_id}), (TPDO1_COMM, 2): frozenset({1}),
                (TPDO1_COMM, 3): frozenset({0}), (TPDO1_COMM, 5): frozenset({0})}

    def _sdo_read(self, index: int, subindex: int) -> int | None:
        """Live value of an object, or None (stored / EDS default)."""
        if index == HEARTBEAT_TIME:
            return round(self.heartbeat_period_s * 1000.0)
        if index == SYNC_COB_ID:
            return self.cfg.sync_id
        if index == 0x1001:
            return 0
        return None

    def _sdo_write(self, index: int, subindex: int, value: int) -> None:
        """Apply a checked SDO write (raise ``SdoAbortedError`` to refuse)."""
        if index == HEARTBEAT_TIME:
            self.heartbeat_period_s = value / 1000.0
            self._next_hb = time.monotonic() + self.heartbeat_period_s if value else _INF

    def _power_on(self) -> None:
        """Power-on / NMT reset values of the settings SDO can change."""
        self.heartbeat_period_s = self.cfg.heartbeat_period_s
        self.objects.reset()

    def _send_raw(self, arb: int, data: bytes) -> None:
        self._send((arb, data))

    # --- host interface ---------------------------------------------------------------------
    def _send(self, frame: tuple[int, bytes]) -> None:
        assert self._host is not None
        if self._host._send(frame[0], frame[1]):
            self.sent += 1

    def _boot(self, now: float) -> None:
        """Power-on / NMT reset: safe outputs, boot-up message, pre-op (or autostart)."""
        self.state = STATE_BOOTUP
        self._on_leave_operational(now)
        self._power_on()
        self._send(encode_heartbeat(self.cfg, self.node_id, STATE_BOOTUP))
        period = self.heartbeat_period_s
        self._next_hb = now + period if period > 0 else _INF
        self._set_state(STATE_OPERATIONAL if self.cfg.autostart else STATE_PRE_OPERATIONAL, now)

    def _set_state(self, new: int, now: float) -> None:
        old, self.state = self.state, new
        if old == STATE_OPERATIONAL and new != STATE_OPERATIONAL:
            self._on_leave_operational(now)
        elif new == STATE_OPERATIONAL and old != STATE_OPERATIONAL:
            self._on_enter_operational(now)

    def _on_enter_operational(self, now: float) -> None:
        pass

    def _on_leave_operational(self, now: float) -> None:
        pass

    def _shutdown(self, now: float) -> None:
        self._on_leave_operational(now)

    def _nmt(self, rec: Nmt, now: float) -> bool:
        if rec.node_id not in (0, self.node_id):
            return False
        cmd = rec.command
        if cmd in (NMT_RESET_NODE, NMT_RESET_COMMUNICATION):
            self._boot(now)
        elif cmd == NMT_START:
            self._set_state(STATE_OPERATIONAL, now)
        elif cmd == NMT_STOP:
            self._set_state(STATE_STOPPED, now)
        elif cmd == NMT_ENTER_PRE_OPERATIONAL:
            self._set_state(STATE_PRE_OPERATIONAL, now)
        return True

    def _poll(self, now: float) -> None:
        if now >= self._next_hb:
            self._send(encode_heartbeat(self.cfg, self.node_id, self.state))
            period = self.heartbeat_period_s
            self._next_hb += period
            if self._next_hb <= now:
                self._next_hb = now + period

    def _next_deadline(self) -> float:
        return self._next_hb

    def _on_record(self, rec: Record, t_event: float, now: float) -> None:
        if type(rec) is Nmt:
            ok = self._nmt(rec, now)
        elif self.state != STATE_OPERATIONAL:
            ok = False
        else:
            ok = self._on_pdo(rec, t_event, now)
        if ok:
            self.handled += 1
        else:
            self.ignored += 1

    def _on_pdo(self, rec: Record, t_event: float, now: float) -> bool:
        return False

    def _fault(self, what: str, exc: BaseException) -> None:
        self.errors += 1
        log = _log.warning if self.errors == 1 else _log.debug
        log("%s module %#x: %s failed: %s: %s", self.kind, self.node_id, what,
            type(exc).__name__, exc)


class ValveModuleEmulator(_ModuleEmulator):
    """Two-channel pressure-regulator module (CiA 401 analog outputs), node ``valve_node_id``.

    * RPDO1 (operational only): set pressures P1, P2, clamped to
      ``[valve_p_min_pa, valve_p_max_pa]`` (clamp flagged in the status byte) and passed
      to ``plant.set_valve_setpoints(p1, p2, at=<frame time>)``.
    * TPDO1 on every SYNC (transmission type 1, operational only): measured outlet
      pressures ``plant.measured_pressures(at=<SYNC time>)`` + status byte.
    * Safe output ``valve_safe_pa`` on both channels: *ramped* (linear, at most
      ``fallback_ramp_pa_s`` per channel, outputs updated every 5 ms, as a module with a
      configured output ramp does) on leaving operational (NMT stop / pre-operational) and
      when no RPDO arrived for ``valve_rpdo_timeout_s`` while operational (deadline
      monitoring starts with the first RPDO after NMT start, as CiA 301 RPDO event timers
      do; before it the outputs are already safe); *at once* at boot / NMT reset (power-on
      state) and when the emulator stops. A valid RPDO during the ramp ends it (the master is
      back). A timeout sends EMCY 0x8250 (if ``emcy_enabled``); the next valid RPDO clears it
      with EMCY 0x0000.

    Parameters
    ----------
    bus
        python-can bus the module answers on.
    plant
        Object with ``set_valve_setpoints`` and ``measured_pressures`` (see :class:`Plant`).
    cfg
        Protocol configuration.
    fallback_ramp_pa_s
        Rate [Pa/s] of the fallback ramp to the safe output; 0 = step (a module without an
        output ramp).
    """

    kind = "valve"

    def __init__(self, bus: can.BusABC, plant: Any, cfg: CanConfig | None = None,
                 fallback_ramp_pa_s: float = FALLBACK_RAMP_PA_S) -> None:
        cfg = cfg if cfg is not None else CanConfig()
        self.rpdo_timeout_s = cfg.valve_rpdo_timeout_s
        """RPDO deadline [s] now (0x1400:05; inf = off; power-on ``cfg.valve_rpdo_timeout_s``)."""
        super().__init__(bus, plant, cfg, cfg.valve_node_id)
        if not fallback_ramp_pa_s >= 0.0:
            raise ValueError(f"fallback_ramp_pa_s must be >= 0, got {fallback_ramp_pa_s}")
        self._set = _with_at(plant.set_valve_setpoints)
        self._meas = _with_at(plant.measured_pressures)
        self.setpoints: tuple[float, float] = (cfg.valve_safe_pa, cfg.valve_safe_pa)
        self.status = VALVE_STATUS_SAFE_OUTPUT
        self.timeouts = 0
        self.fallback_ramp_pa_s = fallback_ramp_pa_s
        """Fallback ramp rate [Pa/s] now (0x2001; 0 = step; power-on: the constructor's)."""
        self._power_on_ramp_pa_s = fallback_ramp_pa_s
        self.ramp: PressureRamp | None = None
        """The fallback ramp in progress (None when not ramping)."""
        self._deadline = _INF
        self._next_ramp = _INF

    def _apply(self, p1: float, p2: float, at: float) -> None:
        self.setpoints = (p1, p2)
        try:
            self._set(p1, p2, at=at)
        except Exception as exc:  # noqa: BLE001 - a plant fault must not kill the bus thread
            self._fault("set_valve_setpoints", exc)

    def _apply_safe(self, now: float, ramp: bool = True) -> None:
        self._deadline = _INF
        self.status = (self.status & VALVE_STATUS_RPDO_TIMEOUT) | VALVE_STATUS_SAFE_OUTPUT
        safe = (self.cfg.valve_safe_pa, self.cfg.valve_safe_pa)
        if ramp and self.fallback_ramp_pa_s > 0.0 and self.setpoints != safe:
            if self.ramp is None:
                self.ramp = PressureRamp(self.setpoints, safe, now, self.fallback_ramp_pa_s)
                self._next_ramp = now
            self._ramp_step(now)
            return
        self.ramp, self._next_ramp = None, _INF
        self._apply(*safe, now)

    def _ramp_step(self, now: float) -> None:
        if self.ramp is None or now < self._next_ramp:
            return
        self._apply(*self.ramp.step(now, MAX_STEP_S), now)
        if self.ramp.finished:
            self.ramp, self._next_ramp = None, _INF
        else:
            self._next_ramp = max(self._next_ramp + FALLBACK_UPDATE_S, now)

    def _boot(self, now: float) -> None:
        self.ramp, self._next_ramp = None, _INF
        super()._boot(now)
        self.ramp, self._next_ramp = None, _INF
        safe = self.cfg.valve_safe_pa
        if self.setpoints != (safe, safe):
            self._apply(safe, safe, now)

    def _on_leave_operational(self, now: float) -> None:
        self._apply_safe(now)
        self.status &= ~VALVE_STATUS_RPDO_TIMEOUT

    def _shutdown(self, now: float) -> None:
        self._apply_safe(now, ramp=False)

    def _on_pdo(self, rec: Record, t_event: float, now: float) -> bool:
        cls = type(rec)
        if cls is Sync:
            self._send_status(t_event)
            return True
        if cls is ValveSetpoints:
            self._on_setpoints(rec, t_event)  # type: ignore[arg-type]
            return True
        return False

    def _on_setpoints(self, rec: ValveSetpoints, t_event: float) -> None:
        lo, hi = self.cfg.valve_p_min_pa, self.cfg.valve_p_max_pa
        p1 = min(max(rec.p1_pa, lo), hi)
        p2 = min(max(rec.p2_pa, lo), hi)
        status = 0
        if p1 != rec.p1_pa:
            status |= VALVE_STATUS_P1_CLAMPED
        if p2 != rec.p2_pa:
            status |= VALVE_STATUS_P2_CLAMPED
        if self.status & VALVE_STATUS_RPDO_TIMEOUT and self.cfg.emcy_enabled:
            self._send(encode_emcy(self.cfg, self.node_id, EMCY_ERROR_RESET, 0))
        self.status = status | (self.status & VALVE_STATUS_SENSOR_FAULT)
        self._deadline = t_event + self.rpdo_timeout_s
        self.ramp, self._next_ramp = None, _INF
        self._apply(p1, p2, t_event)

    def _send_status(self, t_event: float) -> None:
        status = self.status & ~VALVE_STATUS_SENSOR_FAULT
        try:
            m1, m2 = self._meas(at=t_event)
            m1, m2 = float(m1), float(m2)
        except Exception as exc:  # noqa: BLE001
            self._fault("measured_pressures", exc)
            m1 = m2 = math.nan
        lim = 32767 * self.cfg.pressure_pa_per_count
        out = []
        for m in (m1, m2):
            if not math.isfinite(m) or abs(m) > lim:
                status |= VALVE_STATUS_SENSOR_FAULT
                m = 0.0 if not math.isfinite(m) else math.copysign(lim, m)
            out.append(m)
        self.status = status
        self._send(encode_valve_status(self.cfg, out[0], out[1], status))

    def _poll(self, now: float) -> None:
        super()._poll(now)
        self._ramp_step(now)
        if now >= self._deadline and self.state == STATE_OPERATIONAL:
            self.timeouts += 1
            _log.warning("valve module %#x: no RPDO for %.3f s -> ramp to the safe output "
                         "%.0f Pa at %.0f Pa/s", self.node_id, self.rpdo_timeout_s,
                         self.cfg.valve_safe_pa, self.fallback_ramp_pa_s)
            self.status |= VALVE_STATUS_RPDO_TIMEOUT
            self._apply_safe(now)
            if self.cfg.emcy_enabled:
                self._send(encode_emcy(self.cfg, self.node_id, EMCY_RPDO_TIMEOUT, 0x11))

    def _next_deadline(self) -> float:
        return min(self._next_hb, self._deadline, self._next_ramp)

    def _fixed_objects(self) -> dict[tuple[int, int], frozenset[int]]:
        return {**super()._fixed_objects(), **self._tpdo_fixed(self.cfg.valve_tpdo_id),
                (RPDO1_COMM, 1): frozenset({self.cfg.valve_rpdo_id}),
                (RPDO1_COMM, 2): frozenset({254, 255})}  # event-driven: applied on receipt

    def _sdo_read(self, index: int, subindex: int) -> int | None:
        if index == RPDO1_COMM and subindex == 5:
            t = self.rpdo_timeout_s
            return 0 if t == _INF else round(t * 1000.0)
        if (index, subindex) == (RPDO1_COMM, 1):
            return self.cfg.valve_rpdo_id
        if (index, subindex) == (TPDO1_COMM, 1):
            return self.cfg.valve_tpdo_id
        if index == 0x2000:
            return self.status
        if index == FALLBACK_RAMP_OBJECT:
            return round(self.fallback_ramp_pa_s)
        if index == 0x6411 and subindex in (1, 2):
            return round(self.setpoints[subindex - 1] / self.cfg.pressure_pa_per_count)
        if index == 0x6444 and subindex in (1, 2):
            return round(self.cfg.valve_safe_pa / self.cfg.pressure_pa_per_count)
        return super()._sdo_read(index, subindex)

    def _sdo_write(self, index: int, subindex: int, value: int) -> None:
        if index == RPDO1_COMM and subindex == 5:
            # CiA 301: event timer 0 = not used; takes effect from the next RPDO on
            self.rpdo_timeout_s = value / 1000.0 if value else _INF
            return
        if index == FALLBACK_RAMP_OBJECT:
            self.fallback_ramp_pa_s = float(value)  # takes effect from the next fallback on
            return
        super()._sdo_write(index, subindex, value)

    def _power_on(self) -> None:
        self.rpdo_timeout_s = self.cfg.valve_rpdo_timeout_s
        self.fallback_ramp_pa_s = self._power_on_ramp_pa_s
        super()._power_on()

    def stats(self) -> dict[str, int]:
        """Return counters (see base) plus ``timeouts`` and the current ``status`` byte."""
        return {**super().stats(), "timeouts": self.timeouts, "status": self.status}


class AdcModuleEmulator(_ModuleEmulator):
    """Potentiometer ADC module (CiA 401 analog input), node ``adc_node_id``.

    TPDO1 (operational only) is sent on every SYNC with the sample taken at the SYNC's
    time, the sequence byte echoing the SYNC counter (or the module's own 8-bit counter
    for SYNC without counter, flagged ``ADC_STATUS_MODULE_SEQ``), and on a remote request
    of its COB-ID (sampled at the request's time, module counter, flagged
    ``ADC_STATUS_ON_REQUEST | ADC_STATUS_MODULE_SEQ``). Counts outside
    ``0..adc_max_counts`` are clamped and flagged ``ADC_STATUS_OVERRANGE``; a failing or
    non-finite reading is sent as 0 with ``ADC_STATUS_SENSOR_FAULT``.

    Parameters
    ----------
    bus
        python-can bus the module answers on.
    plant
        Object with ``sample_adc`` (see :class:`Plant`).
    cfg
        Protocol configuration.
    """

    kind = "adc"

    def __init__(self, bus: can.BusABC, plant: Any, cfg: CanConfig | None = None) -> None:
        cfg = cfg if cfg is not None else CanConfig()
        super().__init__(bus, plant, cfg, cfg.adc_node_id)
        self._sample = _with_at(plant.sample_adc)
        self._seq = 0
        self.samples = 0

    def _fixed_objects(self) -> dict[tuple[int, int], frozenset[int]]:
        return {**super()._fixed_objects(), **self._tpdo_fixed(self.cfg.adc_tpdo_id)}

    def _sdo_read(self, index: int, subindex: int) -> int | None:
        if (index, subindex) == (TPDO1_COMM, 1):
            return self.cfg.adc_tpdo_id
        return super()._sdo_read(index, subindex)

    def _on_pdo(self, rec: Record, t_event: float, now: float) -> bool:
        cls = type(rec)
        if cls is Sync:
            counter = rec.counter  # type: ignore[union-attr]
            if counter is None:
                self._transmit(t_event, ADC_STATUS_MODULE_SEQ, None)
            else:
                self._transmit(t_event, 0, counter)
            return True
        if cls is AdcRequest:
            self._transmit(t_event, ADC_STATUS_ON_REQUEST | ADC_STATUS_MODULE_SEQ, None)
            return True
        return False

    def _transmit(self, t_event: float, status: int, seq: int | None) -> None:
        if seq is None:
            self._seq = seq = (self._seq + 1) & 0xFF
        try:
            raw = self._sample(at=t_event)
            counts = int(raw) if isinstance(raw, int) else round(float(raw))
        except Exception as exc:  # noqa: BLE001 - also OverflowError/ValueError of NaN/inf
            self._fault("sample_adc", exc)
            counts, status = 0, status | ADC_STATUS_SENSOR_FAULT
        top = self.cfg.adc_max_counts
        if counts < 0 or counts > top:
            counts, status = min(max(counts, 0), top), status | ADC_STATUS_OVERRANGE
        self.samples += 1
        self._send(encode_adc_sample(self.cfg, counts, seq, status))


class DeviceHost:
    """Serve several module emulators sharing one bus from one thread.

    Parameters
    ----------
    modules
        Emulators constructed on the same bus and with equal configs. On SYNC they answer
        in this order (put the ADC first: its TPDO is the loop's hot path).
    max_block_s
        Longest single ``bus.recv`` wait, s; bounds how long ``stop()`` takes.

    Attributes
    ----------
    decoder : FrameDecoder
        Decoder of all received frames; ``decoder.rejected`` counts malformed frames.
    received, sent, send_errors, errors : int
        Frame and fault counters.
    error : BaseException or None
        Set if the thread ended because the bus failed.
    """

    def __init__(self, modules: Sequence[_ModuleEmulator], *, max_block_s: float = 0.02) -> None:
        if not modules:
            raise ValueError("DeviceHost needs at least one module")
        self.modules: tuple[_ModuleEmulator, ...] = tuple(modules)
        self.bus = self.modules[0].bus
        self.cfg = self.modules[0].cfg
        for m in self.modules:
            if m.bus is not self.bus:
                raise ValueError("all modules of a DeviceHost must share one bus object")
            if m.cfg != self.cfg:
                raise ValueError("all modules of a DeviceHost must share one CanConfig")
            if m._host is not None:
                raise ValueError(f"{m.kind} module already served by another host")
        for m in self.modules:
            m._host = self
        self.max_block_s = max_block_s
        self._sdo = {m.objects.rx_id: m for m in self.modules}
        self.sdo_rejected = 0
        self.decoder = FrameDecoder(self.cfg)
        self.timebase = Timebase()
        self.received = 0
        self.sent = 0
        self.send_errors = 0
        self.errors = 0
        self.error: BaseException | None = None
        self._stop = threading.Event()
        self._ready = threading.Event()
        self._thread: threading.Thread | None = None
        # On 'inproc' every host of a channel shares the channel's dispatch lock (see
        # InProcessBus.set_responder); elsewhere the host thread is the only dispatcher.
        self._lock: threading.RLock = getattr(self.bus, "dispatch_lock", None) \
            or threading.RLock()
        self._accepting = False

    @classmethod
    def for_plant(cls, bus: can.BusABC, plant: Any, cfg: CanConfig | None = None,
                  fallback_ramp_pa_s: float = FALLBACK_RAMP_PA_S) -> DeviceHost:
        """Build the fake rig's host: ADC module then valve module on ``bus``."""
        cfg = cfg if cfg is not None else CanConfig()
        return cls([AdcModuleEmulator(bus, plant, cfg),
                    ValveModuleEmulator(bus, plant, cfg, fallback_ramp_pa_s)])

    def find(self, kind: type[_T]) -> _T:
        """Return the first module that is an instance of ``kind``."""
        for m in self.modules:
            if isinstance(m, kind):
                return m
        raise LookupError(f"no {kind.__name__} in this host")

    @property
    def running(self) -> bool:
        """True while the host thread is alive."""
        return self._thread is not None and self._thread.is_alive()

    def start(self, timeout: float = 2.0) -> None:
        """Start the thread; returns once every module has sent its boot-up message."""
        if self.running:
            return
        self._stop.clear()
        self._ready.clear()
        self.error = None
        self.timebase = Timebase()
        self._thread = threading.Thread(target=self._run, name="pam-can-devices", daemon=True)
        self._thread.start()
        if not self._ready.wait(timeout):
            raise RuntimeError("CAN device host did not boot in time")
        if self.error is not None:
            self._thread = None
            raise RuntimeError(f"CAN device host failed to boot: {self.error}") from self.error

    def stop(self, timeout: float = 2.0) -> None:
        """Stop and join the thread, then put every module's outputs in the safe state."""
        thread, self._thread = self._thread, None
        if thread is None:
            return
        with self._lock:  # no inline dispatch is running or will start after this
            self._accepting = False
        self._stop.set()
        thread.join(timeout)
        if thread.is_alive():
            raise RuntimeError("CAN device host thread did not stop")
        with self._lock:
            now = time.monotonic()
            for m in self.modules:
                m._shutdown(now)

    def __enter__(self) -> DeviceHost:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def stats(self) -> dict[str, Any]:
        """Return host counters, decoder counters and each module's counters."""
        return {
            "received": self.received,
            "sent": self.sent,
            "send_errors": self.send_errors,
            "errors": self.errors,
            "clock_resyncs": self.timebase.resyncs,
            "sdo_rejected": self.sdo_rejected,
            "decoder": self.decoder.stats(),
            **{m.kind: m.stats() for m in self.modules},
        }

    def _send(self, arb: int, data: bytes) -> bool:
        try:
            self.bus.send(make_message(arb, data), timeout=0.01)
        except can.CanError as exc:
            self.send_errors += 1
            if self.send_errors == 1:
                _log.warning("CAN device host: send %#05x failed: %s", arb, exc)
            return False
        self.sent += 1
        return True

    def _dispatch(self, msg: can.Message) -> None:
        """Decode one received frame and hand it to every module (SDO: to its module)."""
        self.received += 1
        sdo = self._sdo.get(msg.arbitration_id)
        if sdo is not None:
            self._serve_sdo(sdo, msg)
            return
        rec = self.decoder.decode_message(msg)
        if rec is None:
            return
        now = time.monotonic()
        t_event = self.timebase.to_monotonic(msg.timestamp, now)
        for m in self.modules:
            try:
                m._on_record(rec, t_event, now)
            except Exception as exc:  # noqa: BLE001 - keep serving the bus
                self.errors += 1
                m._fault(f"handling {type(rec).__name__}", exc)

    def _serve_sdo(self, m: _ModuleEmulator, msg: can.Message) -> None:
        """One SDO request to module ``m``: served unless malformed or the module is stopped."""
        if msg.is_extended_id or msg.is_remote_frame or msg.is_error_frame or msg.dlc != 8:
            self.sdo_rejected += 1  # CiA 301: SDO frames are 8 bytes; a module ignores others
            return
        if m.state == STATE_STOPPED:
            m.ignored += 1  # no SDO in NMT stopped
            return
        try:
            m.objects.on_request(bytes(msg.data), msg.timestamp)
        except Exception as exc:  # noqa: BLE001 - keep serving the bus
            self.errors += 1
            m._fault("serving SDO", exc)

    def _dispatch_inline(self, msg: can.Message) -> None:
        """Responder of an ``inproc`` bus: runs in the sender's thread."""
        with self._lock:
            if self._accepting:
                self._dispatch(msg)

    def _poll(self) -> float:
        """Run the modules' timers (heartbeats, RPDO timeout); return the next deadline."""
        now = time.monotonic()
        deadline = _INF
        for m in self.modules:
            m._poll(now)
            d = m._next_deadline()
            if d < deadline:
                deadline = d
        return deadline

    def _run(self) -> None:
        bus = self.bus
        inline = isinstance(bus, InProcessBus)
        try:
            with self._lock:
                now = time.monotonic()
                for m in self.modules:
                    m._boot(now)
            if inline:
                with self._lock:
                    self._accepting = True
                bus.set_responder(self._dispatch_inline)
            self._ready.set()
            while not self._stop.is_set():
                with self._lock:
                    deadline = self._poll()
                wait = min(max(deadline - time.monotonic(), 0.0), self.max_block_s)
                if inline:
                    self._stop.wait(wait)
                    continue
                msg = bus.recv(wait)
                if msg is not None:
                    self._dispatch(msg)
        except Exception as exc:  # noqa: BLE001 - bus failure: record, end thread
            self.error = exc
            _log.error("CAN device host stopped: %s: %s", type(exc).__name__, exc)
        finally:
            if inline:
                bus.set_responder(None)
            self._ready.set()
