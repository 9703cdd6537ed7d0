"""Figure: ΔP of the paper's law and of the receding-horizon law, and their spectra.

Offline, mixed sine 0.5 Hz, 20 s, seed 0, latency 0.5 ms, on the ``paper`` preset (both
laws) and on a slow rig (``paper`` with a 40 ms regulator lag and 20 ms dead time: only the
receding-horizon law, the paper's law diverges there). Spectra: amplitude of the Hann-windowed
FFT of ΔP after 5 s [kPa]. Writes ``out/law_dp_spectra.png`` and prints the mean
|ΔP_k − ΔP_{k−1}| of each trace.

Run: ``./run.sh python benchmarks/fig_law_spectra.py [--out out/law_dp_spectra.png]``.
"""

from __future__ import annotations

import argparse
import os
import sys

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from pam_control.core.controllers import make_afsmc  # noqa: E402
from pam_control.core.rh_smc import make_rh_afsmc  # noqa: E402
from pam_control.core.trajectories import make_trajectory  # noqa: E402
from pam_control.rig.physics import RigModel  # noqa: E402
from pam_control.rig.presets import load_preset  # noqa: E402
from pam_control.sim.closed_loop import simulate  # noqa: E402

LATENCY = 0.0005


def _run(ctrl, params, duration: float = 20.0):
    res = simulate(ctrl, RigModel(params, seed=0), make_trajectory("mixed_sine", frequency=0.5),
                   duration, latency=LATENCY)
    return res


def _spectrum(u: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    x = u - np.mean(u)
    w = np.hanning(x.size)
    amp = 2.0 * np.abs(np.fft.rfft(x * w)) / np.sum(w)
    return np.fft.rfftfreq(x.size, dt), amp


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", default=os.path.join("out", "law_dp_spectra.png"))
    a = ap.parse_args(argv)
    paper = load_preset("paper")
    slow = paper.replace(valve_tau=0.040, valve_dead_time=0.020)
    traces = [
        ("paper's law (afsmc_prev), paper rig", _run(make_afsmc(update_weights="previous"),
                                                     paper)),
        ("RH-AFSMC, paper rig", _run(make_rh_afsmc(dead_time=LATENCY), paper)),
        ("RH-AFSMC, 40 ms lag + 20 ms dead time", _run(
            make_rh_afsmc(dead_time=0.020 + LATENCY, lag_tau=0.040), slow)),
    ]
    fig, (ax_t, ax_f) = plt.subplots(2, 1, figsize=(9, 7))
    for label, res in traces:
        m = res.t >= 5.0
        ddp = float(np.mean(np.abs(np.diff(res.u[m]))))
        print(f"{label:42s} mean |dP_k - dP_k-1| = {ddp:6.2f} kPa/tick "
              f"({ddp / res.dt:7.0f} kPa/s), diverged={res.diverged}")
        w = (res.t >= 10.0) & (res.t < 12.0)
        ax_t.plot(res.t[w], res.u[w], lw=0.8, label=f"{label} ({ddp:.1f} kPa/tick)")
        f, amp = _spectrum(res.u[m], res.dt)
        ax_f.semilogy(f[1:], amp[1:], lw=0.7, label=label)
    ax_t.set_xlabel("t [s]")
    ax_t.set_ylabel("ΔP [kPa]")
    ax_t.set_title("Command ΔP, mixed sine 0.5 Hz (offline, 0.05° angle noise)")
    ax_t.legend(fontsize=8)
    ax_f.set_xlabel("frequency [Hz] (Nyquist 100 Hz)")
    ax_f.set_ylabel("|ΔP| amplitude [kPa]")
    ax_f.set_ylim(1e-4, 1e2)
    ax_f.legend(fontsize=8)
    fig.tight_layout()
    os.makedirs(os.path.dirname(a.out) or ".", exist_ok=True)
    fig.savefig(a.out, dpi=110)
    print(f"wrote {a.out}")
    return 0


if __name__ == "__main__":
    import stop_cleanly

    sys.exit(stop_cleanly.run("fig_law_spectra", main))
