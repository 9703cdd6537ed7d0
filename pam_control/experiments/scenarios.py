"""The paper's scenario matrix (Tables 3 and 4, Fig. 9) and its published numbers; pure data.

Scenarios
---------
Table 3: sine ``θ*(t) = A sin 2πft`` at f = 0.1, 0.5, 1.0 Hz; Table 4: the mixed sine
``θ*(t) = 20 sin 2πft + 12.8 sin πft`` at f = 0.1, 0.5, 0.8 Hz; each without and with the
5 kg load (rig presets ``<preset>`` and ``<preset>_load``), 45 s, AFSMC against SMC.
Fig. 9: the mixed sine at 0.5 Hz on the unloaded rig, the load attached at 22.5 s (mid-run).

Sine amplitude
--------------
The paper does not give it. We use ``A = 20°`` (:data:`SINE_AMPLITUDE_DEG`):

* it is the amplitude of the mixed sine's basis-frequency term, so a Table 3 run at f is
  the Table 4 run at f without the 12.8° half-frequency term and the tables stay comparable;
* the paper's maximum SMC errors, ~10° for the 1.0 Hz sine and ~10.5° for the 0.8 Hz mixed
  sine, match under a velocity-proportional (lag-dominated) error when the peak velocities
  match, ``2π·1.0·A = (40π + 12.8π)·0.8`` -> ``A ≈ 21°``;
* (the RMSE ratios of Tables 3/4 under the same model point lower, 9–13°, and a 30° sine
  would match the mixed sine's 29.5° peak; 20° lies in the 20–30° range suggested by the
  maximum errors of the text). ``--amplitude`` changes it; the value is in every report.
"""

from __future__ import annotations

import fnmatch
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, replace

from pam_control.core.metrics import settle_time
from pam_control.core.trajectories import TrajectoryBase, make_trajectory

__all__ = [
    "CONTROLLERS",
    "DT_S",
    "DURATION_S",
    "GROUPS",
    "LATENCY_S",
    "LOAD_STEP_TIME_S",
    "MIXED_FREQUENCIES_HZ",
    "PAPER_FIG9",
    "PAPER_MAX_ERROR",
    "PAPER_TABLE3",
    "PAPER_TABLE4",
    "PRESETS",
    "SINE_AMPLITUDE_DEG",
    "SINE_FREQUENCIES_HZ",
    "tuned_controllers",
    "RunSpec",
    "Scenario",
    "make_runs",
    "paper_scenarios",
    "select_scenarios",
]

SINE_FREQUENCIES_HZ: tuple[float, ...] = (0.1, 0.5, 1.0)
"""Table 3 frequencies [Hz]."""
MIXED_FREQUENCIES_HZ: tuple[float, ...] = (0.1, 0.5, 0.8)
"""Table 4 basis frequencies [Hz]."""
DURATION_S = 45.0
"""Length of every run [s] (the paper: "data was collected for a total of 45 s")."""
SINE_AMPLITUDE_DEG = 20.0
"""Sine amplitude [deg] of Table 3 (not given by the paper; see the module docstring)."""
LOAD_STEP_TIME_S = 22.5
"""When the load is attached in the Fig. 9 scenario [s] (mid-run)."""
DT_S = 0.005
"""Sample time [s] (the paper: 5 ms on the myRIO)."""
LATENCY_S = 0.0005
"""Sample-to-valve latency of the offline loop [s] (what the composed graph achieves)."""
CONTROLLERS: tuple[str, ...] = ("afsmc", "smc")
"""Controllers compared in the paper (Table 2 gains)."""
AFSMC_PREV_LABEL = ("AFSMC with Eq. 21 on W(s_k-1), the reading Eq. 36 holds for (the nodes' "
                    "default)")
"""Label of the ``afsmc_prev`` variant."""


def tuned_controllers() -> dict[str, str]:
    """Return the controllers beside the paper's two, name -> label.

    ``afsmc_prev`` and every other registered mode (:mod:`pam_control.core.registry`). Opt-in
    with ``--controllers``, reported in separate labelled rows, never in the paper's columns.
    """
    from pam_control.core.registry import REGISTRY

    return {"afsmc_prev": AFSMC_PREV_LABEL,
            **{m.name: m.label for m in REGISTRY if m.name not in CONTROLLERS}}


PRESETS: tuple[str, ...] = ("paper", "realistic")
"""Base rig presets; ``<preset>_load`` is the same rig with the 5 kg load."""

# The paper's published numbers, measured on its real rig (Tables 3 and 4, RMSE in degrees).
# Key: (frequency [Hz], loaded) -> {controller: RMSE [deg]}.
PAPER_TABLE3: dict[tuple[float, bool], dict[str, float]] = {
    (0.1, False): {"afsmc": 0.71, "smc": 1.15},
    (0.5, False): {"afsmc": 2.23, "smc": 3.92},
    (1.0, False): {"afsmc": 3.13, "smc": 5.40},
    (0.1, True): {"afsmc": 0.74, "smc": 1.18},
    (0.5, True): {"afsmc": 2.68, "smc": 4.21},
    (1.0, True): {"afsmc": 3.48, "smc": 6.64},
}
"""Paper (real rig), Table 3: RMSE [deg] tracking the sine."""
PAPER_TABLE4: dict[tuple[float, bool], dict[str, float]] = {
    (0.1, False): {"afsmc": 0.99, "smc": 2.07},
    (0.5, False): {"afsmc": 4.26, "smc": 6.43},
    (0.8, False): {"afsmc": 6.14, "smc": 7.99},
    (0.1, True): {"afsmc": 1.18, "smc": 4.13},
    (0.5, True): {"afsmc": 4.17, "smc": 7.34},
    (0.8, True): {"afsmc": 6.76, "smc": 8.38},
}
"""Paper (real rig), Table 4: RMSE [deg] tracking the mixed sine."""
# Approximate maximum steady-state errors [deg] quoted in the paper's text (read off Figs.
# 5-8); only the cells the text mentions. Key: (table, frequency, loaded).
PAPER_MAX_ERROR: dict[tuple[str, float, bool], dict[str, float]] = {
    ("3", 0.1, False): {"afsmc": 2.2, "smc": 6.0},
    ("3", 1.0, False): {"afsmc": 4.0, "smc": 10.0},
    ("3", 0.1, True): {"afsmc": 2.0, "smc": 4.0},
    ("3", 1.0, True): {"afsmc": 4.0, "smc": 10.0},
    ("4", 0.1, False): {"afsmc": 2.0, "smc": 4.5},
    ("4", 0.5, False): {"afsmc": 4.1, "smc": 9.8},
    ("4", 0.8, False): {"afsmc": 6.5, "smc": 10.5},
    ("4", 0.8, True): {"afsmc": 8.0, "smc": 15.0},
}
"""Paper (real rig), text: approximate maximum steady-state error [deg]."""
PAPER_FIG9 = (
    "AFSMC returns to tracking the reference shortly after the load is added; SMC's output "
    "changes only slightly and it does not return to the reference (qualitative, no numbers)."
)
"""Paper (real rig), Fig. 9: what the text reports for the sudden load."""


@dataclass(frozen=True)
class Scenario:
    """One reference/load condition of the paper.

    Attributes
    ----------
    name : str
        Identifier, e.g. ``sine-0.5``, ``mixed-0.8-load``, ``loadstep-0.5``.
    table : str
        ``"3"``, ``"4"`` or ``"fig9"``.
    kind : str
        Trajectory kind, ``sine`` or ``mixed_sine``.
    frequency : float
        (Basis) frequency [Hz].
    load : bool
        The 5 kg load is attached for the whole run (``<preset>_load`` rig).
    load_step_time : float or None
        Fig. 9: the load is attached at this time [s] on the unloaded rig.
    """

    name: str
    table: str
    kind: str
    frequency: float
    load: bool = False
    load_step_time: float | None = None

    def trajectory(self, amplitude: float = SINE_AMPLITUDE_DEG) -> TrajectoryBase:
        """Return the reference; ``amplitude`` [deg] applies to the sine only."""
        if self.kind == "sine":
            return make_trajectory("sine", amplitude=amplitude, frequency=self.frequency)
        return make_trajectory(self.kind, frequency=self.frequency)

    def rig_preset(self, base: str) -> str:
        """Return the rig preset name for base preset ``base`` (``paper`` -> ``paper_load``)."""
        return f"{base}_load" if self.load else base

    @property
    def t_settle(self) -> float:
        """Settling time ``max(5 s, 2/f)`` [s] (:func:`pam_control.core.metrics.settle_time`)."""
        return settle_time(self.frequency)

    @property
    def paper_rmse(self) -> dict[str, float] | None:
        """The paper's RMSE per controller for this cell, or ``None`` (Fig. 9)."""
        table = {"3": PAPER_TABLE3, "4": PAPER_TABLE4}.get(self.table)
        return None if table is None else table.get((self.frequency, self.load))

    @property
    def paper_max_error(self) -> dict[str, float] | None:
        """The paper's approximate maximum steady-state error, if its text gives it."""
        return PAPER_MAX_ERROR.get((self.table, self.frequency, self.load))


def paper_scenarios() -> list[Scenario]:
    """Return the full matrix: Table 3 (6), Table 4 (6), Fig. 9 (1), in that order."""
    out: list[Scenario] = []
    for load in (False, True):
        for f in SINE_FREQUENCIES_HZ:
            out.append(Scenario(f"sine-{f:g}" + ("-load" if load else ""), "3", "sine", f, load))
    for load in (False, True):
        for f in MIXED_FREQUENCIES_HZ:
            name = f"mixed-{f:g}" + ("-load" if load else "")
            out.append(Scenario(name, "4", "mixed_sine", f, load))
    out.append(Scenario("loadstep-0.5", "fig9", "mixed_sine", 0.5, False, LOAD_STEP_TIME_S))
    return out


GROUPS: dict[str, str] = {"table3": "3", "table4": "4", "fig9": "fig9"}
"""Group names accepted by :func:`select_scenarios` (besides ``all`` and name globs)."""


def select_scenarios(
    patterns: Iterable[str] | str | None, scenarios: Sequence[Scenario] | None = None
) -> list[Scenario]:
    """Filter scenarios by names, shell globs (``mixed-*``) or groups (``table3``, ``fig9``).

    Parameters
    ----------
    patterns : iterable of str, str or None
        Comma-separated or separate patterns; ``None``/empty/``all`` keeps everything.
    scenarios : sequence of Scenario, optional
        Candidates (default :func:`paper_scenarios`).

    Returns
    -------
    list of Scenario
        Matching scenarios in matrix order.

    Raises
    ------
    ValueError
        A pattern that matches nothing (the message names it and lists the scenarios).
    """
    pool = list(paper_scenarios() if scenarios is None else scenarios)
    if patterns is None:
        return pool
    if isinstance(patterns, str):
        patterns = [patterns]
    items = [p.strip() for raw in patterns for p in raw.split(",") if p.strip()]
    if not items or "all" in items:
        return pool
    chosen: set[str] = set()
    for pat in items:
        if pat in GROUPS:
            hits = [s.name for s in pool if s.table == GROUPS[pat]]
        else:
            hits = [s.name for s in pool if fnmatch.fnmatchcase(s.name, pat)]
        if not hits:
            names = ", ".join(s.name for s in pool)
            raise ValueError(
                f"scenarios: {pat!r} matches nothing (groups: all, {', '.join(GROUPS)}; "
                f"names: {names})"
            )
        chosen.update(hits)
    return [s for s in pool if s.name in chosen]


@dataclass(frozen=True)
class RunSpec:
    """One run: a scenario, a controller and a base rig preset, with the loop settings.

    Attributes
    ----------
    scenario : Scenario
        Reference and load condition.
    controller : str
        ``afsmc`` or ``smc`` (Table 2 gains), or a tuned variant of
        :func:`tuned_controllers`.
    preset : str
        Base rig preset (``paper``, ``realistic``); see :meth:`rig_preset`.
    amplitude : float
        Sine amplitude [deg].
    duration : float
        [s].
    dt : float
        Sample time [s].
    latency : float
        Sample-to-valve latency [s].
    seed : int
        Seed of the rig's noise (the same for every run of a matrix, so that both controllers
        see the same noise realisation).
    """

    scenario: Scenario
    controller: str
    preset: str = "paper"
    amplitude: float = SINE_AMPLITUDE_DEG
    duration: float = DURATION_S
    dt: float = DT_S
    latency: float = LATENCY_S
    seed: int = 0

    @property
    def rig_preset(self) -> str:
        """Rig preset of this run (``<preset>_load`` for the loaded cells)."""
        return self.scenario.rig_preset(self.preset)

    @property
    def key(self) -> str:
        """Unique label ``<preset>/<scenario>/<controller>``."""
        return f"{self.preset}/{self.scenario.name}/{self.controller}"

    @property
    def load_step_time(self) -> float | None:
        """Fig. 9 load step time [s], scaled to a shortened duration (stays mid-run)."""
        t = self.scenario.load_step_time
        if t is None:
            return None
        return t * self.duration / DURATION_S


def make_runs(
    scenarios: Sequence[Scenario],
    *,
    presets: Sequence[str] = ("paper",),
    controllers: Sequence[str] = CONTROLLERS,
    amplitude: float = SINE_AMPLITUDE_DEG,
    duration: float = DURATION_S,
    dt: float = DT_S,
    latency: float = LATENCY_S,
    seed: int = 0,
) -> list[RunSpec]:
    """Cross scenarios with presets and controllers (preset, scenario, controller order).

    Parameters
    ----------
    scenarios : sequence of Scenario
        From :func:`select_scenarios`.
    presets : sequence of str
        Base rig presets.
    controllers : sequence of str
        Controller names.
    amplitude, duration, dt, latency : float
        See :class:`RunSpec` ([deg], [s], [s], [s]).
    seed : int
        Seed shared by all runs.

    Returns
    -------
    list of RunSpec
        The runs.

    Raises
    ------
    ValueError
        Unknown controller, non-positive duration/dt/amplitude, or a negative latency.
    """
    allowed = (*CONTROLLERS, *tuned_controllers())
    for c in controllers:
        if c not in allowed:
            raise ValueError(f"controllers: unknown {c!r} (allowed: {', '.join(allowed)})")
    if not duration > 0.0:
        raise ValueError(f"duration: must be > 0 s (got {duration!r})")
    if not dt > 0.0:
        raise ValueError(f"dt: must be > 0 s (got {dt!r})")
    if not amplitude > 0.0:
        raise ValueError(f"amplitude: must be > 0 deg (got {amplitude!r})")
    if not latency >= 0.0:
        raise ValueError(f"latency: must be >= 0 s (got {latency!r})")
    base = RunSpec(Scenario("", "", "sine", 1.0), "afsmc")
    return [
        replace(
            base,
            scenario=s,
            controller=c,
            preset=p,
            amplitude=amplitude,
            duration=duration,
            dt=dt,
            latency=latency,
            seed=seed,
        )
        for p in presets
        for s in scenarios
        for c in controllers
    ]
