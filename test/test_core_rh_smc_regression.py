"""Regression record of the receding-horizon law: 500 steps on a fixed input sequence.

The numbers were computed with the law *before* ``RecedingHorizonSMC.__init__`` and ``step``
were split into helper methods (issue 11); the split must not change a single operation, so
the sums agree to rounding (1e-12 relative; bit-identical on the machine that recorded them).
The sequence exercises the filter, the adaptation (both weightings), dead time and lag, both
disturbance models, saturation and the freeze, a hand-over (bumpless bias) and a resync.
The filtered configurations were re-recorded once, on purpose, when ``resync`` began to shift
the observer's whole output history instead of its newest output only (the stall fix: a
shift of the newest output alone read as a jump of the joint's speed). The input-gain
estimate (issue 10) is off in the older records (they did not change) and on in
``rh_afsmc_gain_estimate``, recorded when it was introduced.
"""

from __future__ import annotations

import math

import pytest

from pam_control.core.rh_smc import make_rh_afsmc, make_rh_smc

T = 0.005
OFF = {"gain_memory": 0.0}  # the records before the input-gain estimate (issue 10; the default)
CONFIGS = {
    "rh_afsmc": (make_rh_afsmc, OFF),
    "rh_smc": (make_rh_smc, OFF),
    "rh_afsmc_delay_lag_equation": (make_rh_afsmc, {
        "dead_time": 0.01, "lag_tau": 0.02, "disturbance": "equation",
        "update_weights": "current", "estimate_weights": "previous", **OFF}),
    "rh_smc_nofilter_delay": (make_rh_smc, {
        "meas_noise": 0.0, "dead_time": 0.015, "horizon": 5, "moves": 3, **OFF}),
    "rh_afsmc_gain_estimate": (make_rh_afsmc, {"dead_time": 0.01, "lag_tau": 0.02,
                                               "gain_memory": 2.0}),
}
# name: (sum u, sum |u|, sum s, sum of sum(D), sum bias [after each step], saturated steps)
RECORD = {
    "rh_afsmc": (63885.12773518476, 63886.424372599104, -465.65673521868064,
                 -7.46248628281538, -1445.63660047403, 130),
    "rh_smc": (56909.86358343402, 56911.72394265284, -404.9975569803424, 0.0,
               -918.8163854779331, 41),
    "rh_afsmc_delay_lag_equation": (5925.533954467718, 34086.119619069,
                                    -194.79075899029297, 77.19682710933337,
                                    -78.54430877374101, 42),
    "rh_smc_nofilter_delay": (7082.582450472039, 75713.38066368125, -179.4642903085246, 0.0,
                              -578.7481788366173, 242),
    "rh_afsmc_gain_estimate": (47336.25478078778, 52284.432365325345, -269.37061748724767,
                               75.35042938694656, -1373.881966204636, 101),
}


def ref(k: int) -> float:
    """Return the paper's mixed sine [deg] at sample k."""
    return 20.0 * math.sin(2 * math.pi * 0.5 * k * T) + 12.8 * math.sin(math.pi * 0.5 * k * T)


def meas(k: int) -> float:
    """Return a lagging, noisy "measurement" with a 15 deg pulse (drives saturation)."""
    return 0.9 * ref(k - 3) + 0.2 * math.sin(1.3 * k) + (15.0 if 300 <= k < 340 else 0.0)


def run(name: str) -> tuple[float, float, float, float, float, int]:
    make, kw = CONFIGS[name]
    law = make(**kw)
    us: list[float] = []
    s_sum = d_sum = bias_sum = 0.0
    saturated = 0
    for k in range(500):
        if k == 200:
            law.handover([meas(k - 1 - j) for j in range(6)], ref(k - 1) - meas(k - 1),
                         us[-1:-8:-1])
        if k == 420:
            law.resync(meas(k - 1) + 0.01, ref(k - 1) - meas(k - 1) - 0.01)
        u = law.step(meas(k), ref(k), ref(k + 1))
        us.append(u)
        s_sum += law.s
        d_sum += float(law.D.sum())
        bias_sum += law.bias
        saturated += law.u_unsaturated != u
    return sum(us), sum(abs(u) for u in us), s_sum, d_sum, bias_sum, saturated


@pytest.mark.parametrize("name", sorted(CONFIGS))
def test_500_steps_match_the_record(name: str) -> None:
    got = run(name)
    want = RECORD[name]
    assert got[5] == want[5]
    for g, w in zip(got[:5], want[:5], strict=True):
        assert g == pytest.approx(w, rel=1e-12, abs=1e-12)
