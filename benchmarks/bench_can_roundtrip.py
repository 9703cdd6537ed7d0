"""Measure the CAN hot path over python-can's virtual bus (or ``inproc``) with the emulated modules.

* SYNC -> ADC TPDO1 round trip as the angle sensor sees it:
  ``AdcClient.request_sample`` (t_rx - t_sync), the DeviceHost answering on its thread
  (``--interface inproc``: in the sender's thread, as in the fake rig: pure frame work).
* RPDO1 -> plant: time from ``ValveClient.write_setpoints`` to the plant call in the
  emulator, and the error of the event time handed to the plant (``at`` - send time).

Usage::

    python benchmarks/bench_can_roundtrip.py [-n 2000] [--period 0.001] [--rig]
                                             [--interface virtual|inproc]

``--rig`` hosts the real ``RealtimeRig`` (``paper`` preset) instead of a trivial plant.
Prints median / p99 / max in microseconds. Do not run while other timing benchmarks run.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import threading
import time
import uuid
from pathlib import Path
from typing import Any

import can

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from pam_control.canbus.client import AdcClient, ValveClient, send_nmt  # noqa: E402
from pam_control.canbus.codec import NMT_START, CanConfig  # noqa: E402
from pam_control.canbus.devices import DeviceHost  # noqa: E402


class TrivialPlant:
    """Constant ADC counts; records the wall time of each setpoint call."""

    def __init__(self) -> None:
        self.set_calls: list[tuple[float, float | None]] = []
        self.lock = threading.Lock()

    def set_valve_setpoints(self, p1_pa: float, p2_pa: float, at: float | None = None) -> None:
        """Record the call time."""
        with self.lock:
            self.set_calls.append((time.monotonic(), at))

    def sample_adc(self, at: float | None = None) -> int:
        """Return mid-scale counts."""
        return 2048

    def measured_pressures(self, at: float | None = None) -> tuple[float, float]:
        """Return P0 on both channels."""
        return (200e3, 200e3)


class RecordingRig:
    """Wrap a RealtimeRig and record setpoint call times."""

    def __init__(self, rig: Any) -> None:
        self.rig = rig
        self.set_calls: list[tuple[float, float | None]] = []

    def set_valve_setpoints(self, p1_pa: float, p2_pa: float, at: float | None = None) -> None:
        """Record the call time and forward."""
        self.set_calls.append((time.monotonic(), at))
        self.rig.set_valve_setpoints(p1_pa, p2_pa, at=at)

    def sample_adc(self, at: float | None = None) -> int:
        """Forward."""
        return self.rig.sample_adc(at=at)

    def measured_pressures(self, at: float | None = None) -> tuple[float, float]:
        """Forward."""
        return self.rig.measured_pressures(at=at)


def _stats(name: str, xs_s: list[float]) -> str:
    us = sorted(x * 1e6 for x in xs_s)
    if not us:
        return f"{name:<34s} n=0"
    p99 = us[min(len(us) - 1, int(0.99 * len(us)))]
    return (f"{name:<34s} n={len(us):5d}  median {statistics.median(us):8.1f} us  "
            f"p99 {p99:8.1f} us  max {us[-1]:8.1f} us")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("-n", type=int, default=2000, help="round trips (default 2000)")
    ap.add_argument("--period", type=float, default=0.001, help="pause between requests, s")
    ap.add_argument("--rig", action="store_true", help="host the real RealtimeRig (paper)")
    ap.add_argument("--interface", choices=("virtual", "inproc"), default="virtual",
                    help="bus: python-can's virtual (host thread answers) or pam_control's "
                         "inproc (answers inline, the fake rig's default)")
    args = ap.parse_args()

    if args.rig:
        from pam_control.rig import RealtimeRig, RigModel, load_preset

        plant: Any = RecordingRig(RealtimeRig(RigModel(load_preset("paper"))))
    else:
        plant = TrivialPlant()

    cfg = CanConfig(heartbeat_period_s=0.1, valve_rpdo_timeout_s=1.0)
    channel = f"bench-{uuid.uuid4().hex}"
    if args.interface == "inproc":
        from pam_control.canbus.inproc import InProcessBus

        dev, master = InProcessBus(channel), InProcessBus(channel)
    else:
        dev = can.Bus(interface="virtual", channel=channel, receive_own_messages=False)
        master = can.Bus(interface="virtual", channel=channel, receive_own_messages=False)
    host = DeviceHost.for_plant(dev, plant, cfg)
    adc, valve = AdcClient(cfg), ValveClient(cfg)
    rtt: list[float] = []
    write_t: list[float] = []
    try:
        host.start()
        send_nmt(master, cfg, NMT_START, 0)
        time.sleep(0.02)
        for _ in range(50):  # warm-up
            adc.request_sample(master, timeout=0.01)
        plant.set_calls.clear()
        for _ in range(args.n):
            r = adc.request_sample(master, timeout=0.01)
            if r is not None:
                rtt.append(r.t_rx - r.t_sync)
            t0 = time.monotonic()
            valve.write_setpoints(master, 210e3, 190e3)
            write_t.append(t0)
            time.sleep(args.period)
        time.sleep(0.02)
    finally:
        host.stop()
        dev.shutdown()
        master.shutdown()

    calls = plant.set_calls[: len(write_t)]
    delivery = [tc - tw for (tc, _), tw in zip(calls, write_t, strict=False)]
    at_err = [abs(at - tw) for (_, at), tw in zip(calls, write_t, strict=False) if at is not None]
    kind = "RealtimeRig(paper)" if args.rig else "trivial"
    print(f"python-can {can.__version__}, {args.interface} bus, plant={kind}, n={args.n}, "
          f"period {args.period * 1e3:.1f} ms")
    print(_stats("SYNC -> ADC TPDO1 round trip", rtt))
    print(_stats("RPDO1 write -> plant call", delivery))
    print(_stats("|plant 'at' - write time|", at_err))
    print(f"timeouts {adc.timeouts}, stale {adc.stale}, decoder rejected "
          f"{host.decoder.total_rejected}, host errors {host.errors}")
    return 0


if __name__ == "__main__":
    import stop_cleanly

    raise SystemExit(stop_cleanly.run("bench_can_roundtrip", main))
