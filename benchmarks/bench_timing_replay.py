"""Replay a recorded run's timing offline: the loop, the valve driver's guard and the rig physics.

A soak's protective stop leaves its evidence (``bench soak`` writes ``<json stem>_stop<N>.npz``:
the controller's state rows, each with its sample stamp and its sample->command latency). This
replays *that timing* — when each sample came and how late each command left — through the
package's own pieces in simulated time:

* the fake rig's physics (:class:`~pam_control.rig.physics.RigModel`, preset ``--preset``),
  sampled at the recorded stamps (ADC counts to degrees as the angle sensor does);
* the controller's :class:`~pam_control.core.supervisor.ControlLoop` with the node's default
  supervision and the registry's law ``--mode`` (Table 1 model), on the mixed sine 0.5 Hz of
  the soak, the valve driver's state fed back before each sample as the node does
  (``valve_feedback``);
* the valve driver's :class:`~pam_control.canbus.valve_guard.ValveGuard` with its default
  parameters (``--max-age`` overrides ``max_command_age``): each command reaches it at its
  sample's stamp plus the recorded latency (stale drops), a 5 ms timer runs its watchdog
  (``command_timeout``), hold, controlled stop and resume slew, and every write goes to the rig.

Not modelled: DDS delivery beyond the recorded latency, the depth-1 queues, the module's own
fallback, the reference generator's windows (the trajectory is known exactly). So it shows how a
law and the driver's rules answer a given timing pattern, not a second copy of the run; printed
per variant: the protective stop (time, reason), re-entries, resyncs, stale drops, watchdog
trips, the peak true joint speed, the largest offset of the tracked reference from the
trajectory and the RMSE of the true angle to the trajectory. (The soak's own RMSE is the loop's
error to its *blended* reference: it does not see how far re-entry blends carried that
reference off the trajectory; this RMSE does.)

A single record is an anecdote: a starved loop on this lightly damped joint is chaotic, and a
small change of a law or a rule moves a stop by seconds or removes it. Judge a change over many
records and windows (``--last``, several stop files), not one.

Usage: ``./run.sh bench timing_replay STOP.npz [--last 20] [--max-age 0.01,0.02]
[--mode rh_afsmc] [--preset paper] [--seed 0]``
"""

from __future__ import annotations

import argparse
import heapq
import math
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from pam_control.canbus.valve_guard import TRACKING, ValveGuard  # noqa: E402
from pam_control.canbus.valve_params import VALVE_DRIVER_PARAMS, guard_config  # noqa: E402
from pam_control.core.joint import adc_calibration  # noqa: E402
from pam_control.core.registry import build_joint_controller  # noqa: E402
from pam_control.core.state_layout import COL  # noqa: E402
from pam_control.core.supervisor import COMMAND, HOLD, STOP, ControlLoop, SupervisorConfig  # noqa: E402
from pam_control.core.trajectories import MixedSine  # noqa: E402
from pam_control.core.units import DEG_PER_RAD, KPA_PER_PA, PA_PER_KPA  # noqa: E402
from pam_control.nodes.can_params import can_param_specs  # noqa: E402
from pam_control.rig.physics import RigModel  # noqa: E402
from pam_control.rig.presets import load_preset  # noqa: E402

DRIVER_PERIOD = 0.005
"""The valve driver's timer period [s] (watchdog, hold and ramp writes)."""
SAMPLE, ARRIVAL, TIMER = 0, 1, 2  # event kinds, in this order at equal times


class KnownReference:
    """The trajectory as the loop's reference: always covered [deg]."""

    def __init__(self, trajectory: MixedSine) -> None:
        self._f = trajectory

    def lookup(self, t_now: int, t_next: int) -> tuple[float, float, int]:
        """y* at both stamps [deg], status covered (0)."""
        return self._f(t_now * 1e-9), self._f(t_next * 1e-9), 0


def recorded_timing(path: Path, last: float) -> tuple[np.ndarray, np.ndarray]:
    """Sample times [s, from 0] and sample->command latencies [s] of the last ``last`` s.

    Rows without a command (no latency) get the median latency: a sample came, its command
    did not (the replay's law decides whether it sends one).
    """
    rows = np.load(path, allow_pickle=True)["rows"]
    rows = rows[np.isfinite(rows[:, COL.t_sample])]
    t = rows[:, COL.t_sample]
    keep = t >= t[-1] - last
    t, lat = t[keep] - t[keep][0], rows[keep, COL.latency]
    ok = np.isfinite(lat) & (lat >= 0.0)
    lat = np.where(ok, lat, np.median(lat[ok]) if ok.any() else 0.5e-3)
    return t, lat


def replay(t_samples: np.ndarray, latencies: np.ndarray, mode: str, max_age: float,
           preset: str, seed: int, warm_up: float = 2.0) -> dict[str, float | int | str]:
    """Run the loop, the guard and the rig through the recorded timing; return the figures.

    ``warm_up`` [s] of regular 5 ms samples with 0.5 ms latency come first, so that the joint
    tracks when the recorded pattern begins (the soak ran for minutes before its stop).
    """
    params = load_preset(preset)
    rig = RigModel(params, seed=seed)
    cal = adc_calibration(params)
    trajectory = MixedSine(frequency=0.5)
    defaults = {s.name: s.default for s in (*VALVE_DRIVER_PARAMS, *can_param_specs())}
    cfg = guard_config({**defaults, "max_command_age": max_age})
    timeout = defaults["command_timeout"]
    guard = ValveGuard(cfg)
    write = guard.activate()
    rig.set_valve_setpoints(*write)
    guard.written(write, 0.0)
    loop = ControlLoop(build_joint_controller(mode), SupervisorConfig(),
                       KnownReference(trajectory))
    n_warm = int(round(warm_up / 0.005))
    times = np.concatenate([np.arange(n_warm) * 0.005, warm_up + t_samples])
    lats = np.concatenate([np.full(n_warm, 0.5e-3), latencies])
    events: list[tuple[float, int, int, float]] = [(float(t), SAMPLE, i, 0.0)
                                                  for i, t in enumerate(times)]
    events += [(k * DRIVER_PERIOD, TIMER, 0, 0.0)
               for k in range(int(times[-1] / DRIVER_PERIOD) + 2)]
    heapq.heapify(events)
    t_accept = -math.inf
    stop, stop_t, drops, trips = "", math.nan, 0, 0
    peak_w = max_offset = 0.0
    sq, n_sq = 0.0, 0

    def put(pair: tuple[float, float], now: float) -> None:
        rig.advance_to(max(now, rig.t))
        rig.set_valve_setpoints(*pair)
        guard.written(pair, now)

    while events:
        now, kind, i, dp = heapq.heappop(events)
        if kind == TIMER:
            if guard.state == TRACKING and now - t_accept > timeout and math.isfinite(t_accept):
                trips += guard.watchdog(now, "watchdog")
            pair = guard.tick(now)
            if pair is not None:
                put(pair, now)
            continue
        if kind == ARRIVAL:
            verdict = guard.command(dp, round(times[i] * 1e9), round(now * 1e9), now)
            if verdict.write is not None:
                put(verdict.write, now)
                t_accept = now
            elif verdict.key == "rejected_stale":
                drops += 1
            continue
        rig.advance_to(now)
        w = abs(rig.omega) * DEG_PER_RAD
        y = cal.to_deg(rig.sample_adc())
        if guard.state == TRACKING:
            loop.valve_feedback(math.nan, tracking=True)
        else:
            loop.valve_feedback(guard.applied_dp * KPA_PER_PA, tracking=False)
        tick = loop.step(round(now * 1e9), y)
        if now >= warm_up:
            peak_w = max(peak_w, w)
            target = trajectory(now)
            if math.isfinite(tick.y_ref) and tick.kind == COMMAND:
                max_offset = max(max_offset, abs(tick.y_ref - target))
            sq += (rig.theta * DEG_PER_RAD - target) ** 2
            n_sq += 1
        if loop.stopped and not stop:
            stop, stop_t = loop.stop_reason, now - warm_up
        if tick.kind in (COMMAND, HOLD, STOP) and math.isfinite(tick.u):
            heapq.heappush(events, (now + float(lats[i]), ARRIVAL, i, tick.u * PA_PER_KPA))
    c = loop.counters
    return {"stop": stop, "stop_t": stop_t, "drops": drops, "watchdog": trips,
            "restarts": int(c["restarts"]), "resyncs": int(c["resyncs"]),
            "missed": int(c["missed_samples"]), "peak_speed": peak_w, "max_offset": max_offset,
            "rmse_true": math.sqrt(sq / n_sq) if n_sq else math.nan}


def main() -> int:
    """Console entry: ``./run.sh bench timing_replay STOP.npz``."""
    p = argparse.ArgumentParser(prog="bench timing_replay", description=__doc__.split("\n\n")[0])
    p.add_argument("npz", help="a soak's stop evidence (bench soak: <json stem>_stop<N>.npz)")
    p.add_argument("--last", type=float, default=20.0, help="seconds of the record to replay")
    p.add_argument("--max-age", default="0.01,0.02",
                   help="max_command_age values to compare [s], comma separated")
    p.add_argument("--mode", default="rh_afsmc", help="controller modes, comma separated")
    p.add_argument("--preset", default="paper")
    p.add_argument("--seed", type=int, default=0)
    args = p.parse_args()
    t, lat = recorded_timing(Path(args.npz), args.last)
    gaps = np.diff(t) * 1e3
    print(f"{args.npz}: {t.size} samples over {t[-1]:.1f} s; gaps p50 {np.median(gaps):.1f} "
          f"max {gaps.max():.1f} ms, {int((gaps > 20).sum())} above 20 ms; latency p50 "
          f"{np.median(lat) * 1e3:.2f} p99 {np.percentile(lat, 99) * 1e3:.2f} ms")
    print("| mode | max_command_age | stop (at) | re-entries | resyncs | stale drops | watchdog "
          "| peak speed | max y* offset | RMSE true |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for mode in args.mode.split(","):
        for age in (float(a) for a in args.max_age.split(",")):
            f = replay(t, lat, mode, age, args.preset, args.seed)
            stop = f"{str(f['stop'])[:40]} ({f['stop_t']:.2f} s)" if f["stop"] else "none"
            print(f"| {mode} | {age * 1e3:.0f} ms | {stop} | {f['restarts']} | {f['resyncs']} | "
                  f"{f['drops']} | {f['watchdog']} | {f['peak_speed']:.0f} deg/s | "
                  f"{f['max_offset']:.1f} deg | {f['rmse_true']:.2f} deg |")
    return 0


if __name__ == "__main__":
    import stop_cleanly

    sys.exit(stop_cleanly.run("bench_timing_replay", main))
