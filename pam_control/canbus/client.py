"""Master-side helpers the ``angle_sensor`` and ``valve_driver`` nodes call (no rclpy).

* :class:`AdcClient` - SYNC producer and ADC reader: ``request_sample(bus, timeout)``
  sends SYNC and waits for the ADC TPDO1 answering it.
* :class:`ValveClient` - writes the valve RPDO1 and keeps the last valve TPDO1.
* :class:`HeartbeatMonitor` - heartbeat consumer: last-seen time and NMT state per node.
* :func:`send_nmt`, :func:`drain` - NMT commands; non-blocking frame routing.
* :func:`await_module` - a driver's activation check: is its module on the bus?

Each node should open its **own** Bus object (on the ``virtual`` interface every Bus
gets a copy of every frame; on SocketCAN every socket does): frames a node receives but
does not wait for are decoded and handed to an ``on_frame(record, msg)`` callback so the
node can feed its :class:`HeartbeatMonitor` or :class:`ValveClient`.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any, NamedTuple

import can

from pam_control.canbus.bus import Timebase, make_message
from pam_control.canbus.codec import (
    ADC_STATUS_OVERRANGE,
    ADC_STATUS_SENSOR_FAULT,
    STATE_BOOTUP,
    STATE_OPERATIONAL,
    STATE_PRE_OPERATIONAL,
    AdcSample,
    CanConfig,
    FrameDecoder,
    Heartbeat,
    Record,
    ValveStatus,
    encode_adc_request,
    encode_nmt,
    encode_sync,
    encode_valve_setpoints,
)

__all__ = [
    "AdcClient",
    "AdcReading",
    "FrameCallback",
    "HeartbeatMonitor",
    "ValveClient",
    "await_module",
    "drain",
    "send_nmt",
]

FrameCallback = Callable[[Record, can.Message], None]
"""``on_frame(record, msg)``: called for every decoded frame a helper did not consume."""


class AdcReading(NamedTuple):
    """One ADC sample: raw counts, sequence byte, status bits and times (monotonic s).

    ``t_sync`` is the instant the SYNC (or RTR) was sent, which is the sampling instant
    of the module; ``t_rx`` is when the answer was received.
    """

    counts: int
    seq: int
    status: int
    t_sync: float
    t_rx: float


def send_nmt(bus: can.BusABC, cfg: CanConfig, command: int, node_id: int = 0) -> None:
    """Send NMT ``command`` (``NMT_*``) to ``node_id`` (0 = all nodes)."""
    arb, data = encode_nmt(cfg, command, node_id)
    bus.send(make_message(arb, data))


def drain(
    bus: can.BusABC,
    decoder: FrameDecoder,
    on_frame: FrameCallback | None,
    limit: int = 256,
) -> int:
    """Decode and route every frame already queued on ``bus`` without blocking.

    Returns
    -------
    int
        Number of frames read (at most ``limit``).
    """
    n = 0
    while n < limit:
        msg = bus.recv(0.0)
        if msg is None:
            break
        n += 1
        rec = decoder.decode_message(msg)
        if rec is not None and on_frame is not None:
            on_frame(rec, msg)
    return n


MODULE_STATES_OK = (STATE_OPERATIONAL, STATE_PRE_OPERATIONAL, STATE_BOOTUP)
"""NMT states in which a driver may take a module over (stopped: held by another master)."""


def await_module(
    bus: can.BusABC,
    decoder: FrameDecoder,
    monitor: HeartbeatMonitor,
    node_id: int,
    timeout: float,
    on_frame: FrameCallback | None = None,
    what: str = "module",
) -> str | None:
    """Wait up to ``timeout`` s for ``node_id``'s heartbeat; return why it is not usable, or None.

    Frames read meanwhile go to ``on_frame`` (which should feed ``monitor``; default:
    ``monitor.handle``). The module must be alive (a heartbeat younger than the monitor's
    timeout) and in one of :data:`MODULE_STATES_OK`. The identity object (0x1018) is
    checked over SDO on configure (:mod:`pam_control.canbus.sdo_config`).
    """
    route = on_frame if on_frame is not None else monitor.handle
    deadline = time.monotonic() + timeout
    while True:
        drain(bus, decoder, route)
        if monitor.alive(node_id):
            break
        if time.monotonic() >= deadline:
            return (f"no heartbeat from the {what} (CAN node {node_id:#x}) within "
                    f"{timeout:.2f} s: is it powered, on this bus, with this node id and a "
                    "heartbeat producer time set?")
        time.sleep(0.005)
    state = monitor.state(node_id)
    if state not in MODULE_STATES_OK:
        return (f"{what} (CAN node {node_id:#x}) reports NMT state {state:#04x} (need "
                "operational or pre-operational; stopped = held stopped by another master)")
    return None


class AdcClient:
    """SYNC producer + ADC module reader (the angle sensor's hot path).

    Parameters
    ----------
    cfg
        Protocol configuration.
    decoder
        Decoder to use (and whose ``rejected`` counters to fill); a new one by default.
    on_frame
        Callback for every other decoded frame seen while waiting.

    Attributes
    ----------
    timeouts, stale, faults : int
        Requests without answer; discarded ADC TPDOs that did not match the request;
        answers with ``ADC_STATUS_SENSOR_FAULT`` or ``ADC_STATUS_OVERRANGE`` (returned anyway,
        the caller decides).
    """

    def __init__(
        self,
        cfg: CanConfig | None = None,
        *,
        decoder: FrameDecoder | None = None,
        on_frame: FrameCallback | None = None,
    ) -> None:
        self.cfg = cfg if cfg is not None else CanConfig()
        self.decoder = decoder if decoder is not None else FrameDecoder(self.cfg)
        self.on_frame = on_frame
        self.timeouts = 0
        self.stale = 0
        self.faults = 0
        self._counter = 0
        self._adc_id = self.cfg.adc_tpdo_id

    @property
    def counter(self) -> int | None:
        """Counter of the last SYNC sent (None before the first or without counters)."""
        return self._counter or None

    def next_sync(self) -> tuple[int, bytes, int | None]:
        """Advance the SYNC counter; return ``(cob_id, data, counter)`` of the next SYNC."""
        if not self.cfg.sync_counter:
            return (*encode_sync(self.cfg), None)
        self._counter = self._counter % self.cfg.sync_overflow + 1
        return (*encode_sync(self.cfg, self._counter), self._counter)

    def request_sample(self, bus: can.BusABC, timeout: float = 0.002) -> AdcReading | None:
        """Send SYNC and wait for the ADC TPDO1 carrying its counter.

        Frames already queued are routed first (so an old TPDO cannot be taken for the
        answer); frames received while waiting that are not the answer go to
        ``on_frame``.

        Parameters
        ----------
        bus
            Open bus.
        timeout
            Longest wait for the answer, s.

        Returns
        -------
        AdcReading or None
            None on timeout (counted in ``timeouts``).
        """
        drain(bus, self.decoder, self.on_frame)
        arb, data, counter = self.next_sync()
        msg = make_message(arb, data)
        t_sync = time.monotonic()
        bus.send(msg)
        return self._await(bus, t_sync, timeout, counter)

    def request_by_rtr(self, bus: can.BusABC, timeout: float = 0.002) -> AdcReading | None:
        """Ask the ADC TPDO1 by remote frame (no SYNC; the valve module does not answer)."""
        drain(bus, self.decoder, self.on_frame)
        arb, _ = encode_adc_request(self.cfg)
        t_sync = time.monotonic()
        bus.send(make_message(arb, is_remote=True, dlc=4))
        return self._await(bus, t_sync, timeout, None)

    def _await(
        self, bus: can.BusABC, t_sync: float, timeout: float, counter: int | None
    ) -> AdcReading | None:
        deadline = t_sync + timeout
        dec, on_frame, mono = self.decoder, self.on_frame, time.monotonic
        while True:
            # look at least once: on 'inproc' the answer is queued before send() returns, even
            # when send() itself took longer than the timeout
            msg = bus.recv(max(deadline - mono(), 0.0))
            if msg is None:
                self.timeouts += 1
                return None
            rec = dec.decode_message(msg)
            if rec is None:
                continue
            if msg.arbitration_id == self._adc_id and type(rec) is AdcSample:
                if counter is None or rec.seq == counter:
                    if rec.status & (ADC_STATUS_OVERRANGE | ADC_STATUS_SENSOR_FAULT):
                        self.faults += 1
                    return AdcReading(rec.counts, rec.seq, rec.status, t_sync, mono())
                self.stale += 1
                continue
            if on_frame is not None:
                on_frame(rec, msg)


class ValveClient:
    """Writes the valve module's setpoints and keeps its last status.

    Parameters
    ----------
    cfg
        Protocol configuration.
    timebase
        Converts received frame stamps to monotonic time (a new one by default).

    Attributes
    ----------
    last_status : ValveStatus or None
        Last valve TPDO1 fed to :meth:`handle`.
    last_status_time : float
        Its monotonic time (``-inf`` before the first).
    """

    def __init__(self, cfg: CanConfig | None = None, timebase: Timebase | None = None) -> None:
        self.cfg = cfg if cfg is not None else CanConfig()
        self.timebase = timebase if timebase is not None else Timebase()
        self.last_status: ValveStatus | None = None
        self.last_status_time = -float("inf")
        self.writes = 0

    def write_setpoints(self, bus: can.BusABC, p1_pa: float, p2_pa: float) -> None:
        """Send RPDO1 with set pressures P1, P2 (gauge Pa).

        Raises
        ------
        CodecError
            For NaN/inf or unencodable values; nothing is sent then.
        """
        arb, data = encode_valve_setpoints(self.cfg, p1_pa, p2_pa)
        bus.send(make_message(arb, data))
        self.writes += 1

    def handle(self, rec: Record, msg: Any = None) -> bool:
        """Keep ``rec`` if it is a valve TPDO1; usable as an ``on_frame`` callback."""
        if type(rec) is ValveStatus:
            self.last_status = rec  # type: ignore[assignment]
            ts = getattr(msg, "timestamp", None)
            self.last_status_time = self.timebase.to_monotonic(ts)
            return True
        return False


class HeartbeatMonitor:
    """Heartbeat consumer (CiA 301 0x1016): last-seen time and NMT state per node.

    Parameters
    ----------
    timeout_s
        A node is lost when its last heartbeat is older than this, s.
    timebase
        Converts frame stamps to monotonic time (a new one by default).

    Attributes
    ----------
    bootups : dict[int, int]
        Boot-up messages seen per node: a node that rebooted is pre-operational again
        and needs NMT start.
    """

    def __init__(self, timeout_s: float = 0.3, timebase: Timebase | None = None) -> None:
        self.timeout_s = timeout_s
        self.timebase = timebase if timebase is not None else Timebase()
        self._seen: dict[int, tuple[float, int]] = {}
        self.bootups: dict[int, int] = {}

    def handle(self, rec: Record, msg: Any = None) -> bool:
        """Record ``rec`` if it is a heartbeat; usable as an ``on_frame`` callback."""
        if type(rec) is not Heartbeat:
            return False
        t = self.timebase.to_monotonic(getattr(msg, "timestamp", None))
        self._seen[rec.node_id] = (t, rec.state)  # type: ignore[union-attr]
        if rec.state == STATE_BOOTUP:  # type: ignore[union-attr]
            self.bootups[rec.node_id] = self.bootups.get(rec.node_id, 0) + 1  # type: ignore
        return True

    def state(self, node_id: int) -> int | None:
        """Last NMT state reported by ``node_id`` (``STATE_*``), None if never seen."""
        entry = self._seen.get(node_id)
        return None if entry is None else entry[1]

    def last_seen(self, node_id: int) -> float | None:
        """Monotonic time of the last heartbeat of ``node_id``, None if never seen."""
        entry = self._seen.get(node_id)
        return None if entry is None else entry[0]

    def alive(self, node_id: int, now: float | None = None) -> bool:
        """Return True if ``node_id``'s last heartbeat is younger than ``timeout_s``."""
        entry = self._seen.get(node_id)
        if entry is None:
            return False
        if now is None:
            now = time.monotonic()
        return now - entry[0] <= self.timeout_s

    def operational(self, node_id: int, now: float | None = None) -> bool:
        """Return True if ``node_id`` is alive and reported ``STATE_OPERATIONAL``."""
        return self.alive(node_id, now) and self.state(node_id) == STATE_OPERATIONAL
