"""The controller registry: every control mode is a factory plus its parameter specs.

The controller node declares the parameters of every registered mode, builds one controller
per mode from them and switches between them bumplessly (:class:`JointController`); the
offline simulation and the experiments take their controllers from the same entries. Adding a
law means writing one controller class and one :class:`ControllerMode`::

    REGISTRY.register(ControllerMode(
        name="my_law", label="tuned: my law", factory=lambda v: MyLaw(**model_kwargs(v)),
        params=(ParamSpec("my_law.gain", 1.0, "Gain", range=(0.0, 10.0)),)))

A controller is any object with ``step(y, y_ref_now, y_ref_next) -> u`` (deg in, kPa out),
``reset()``, ``handover(y_past, e_prev, u_past)``, ``resync(y_prev, e_prev)`` and the
read-only terms ``e``, ``s``, ``p_hat``, ``u`` (see :class:`SlidingModeController`).

Parameter values reach a factory as one ``{name: value}`` mapping in the node's units: the
ARX model in Table 1's units (deg, kPa), ``u_limit`` in Pa, times in s.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass
from typing import Any

from pam_control.core.arx import TABLE1_A, TABLE1_B
from pam_control.core.controllers import (
    DEFAULT_ALPHA,
    DEFAULT_K_SW,
    DEFAULT_PHI,
    DEFAULT_PID_GAINS,
    JointController,
    PidController,
    make_afsmc,
    make_smc,
)
from pam_control.core.delay_comp import make_afsmc_dc, make_smc_dc
from pam_control.core.params import ParamSpec, unique_specs
from pam_control.core.units import KPA_PER_PA, P0_PA

__all__ = [
    "REGISTRY",
    "SHARED_PARAMS",
    "ControllerMode",
    "ModeBank",
    "Registry",
    "build_joint_controller",
    "default_values",
    "model_kwargs",
]


def _positive(name: str) -> Callable[[float], str | None]:
    def check(value: float) -> str | None:
        return None if value > 0.0 else f"{name} must be > 0, got {value}"
    return check


def _alpha(name: str) -> Callable[[float], str | None]:
    def check(value: float) -> str | None:
        if 0.0 < value < 1.0:
            return None
        return f"{name} must satisfy 0 < alpha < 1 (sliding surface, Eq. 10), got {value}"
    return check


def _coefficients(name: str, nonzero_first: bool = False) -> Callable[[list[float]], str | None]:
    def check(value: list[float]) -> str | None:
        if len(value) < 1:
            return f"{name} needs at least one coefficient"
        if not all(isinstance(v, float) and math.isfinite(v) for v in value):
            return f"{name} must be finite numbers, got {list(value)}"
        if nonzero_first and value[0] == 0.0:
            return f"{name}[0] (b1) must be non-zero: Eq. 16 divides by it"
        return None
    return check


SHARED_PARAMS: tuple[ParamSpec, ...] = (
    ParamSpec("model.a", list(TABLE1_A), "ARX output coefficients [a1, a2] of Eq. 9 "
              "(Table 1, or the identify tool's file), model units (deg, kPa)", units="-",
              check=_coefficients("model.a")),
    ParamSpec("model.b", list(TABLE1_B), "ARX input coefficients [b1, b2] of Eq. 9 "
              "(Table 1, or the identify tool's file), model units", units="deg/kPa",
              check=_coefficients("model.b", nonzero_first=True)),
    ParamSpec("model.dead_time", 0.0, "Regulator dead time of the rig (identify tool); used "
              "by the modes that model the rig's timing", units="s", range=(0.0, 0.5)),
    ParamSpec("model.lag_tau", 0.0, "Regulator first-order lag time constant of the rig "
              "(identify tool); used by the modes that model the rig's timing", units="s",
              range=(0.0, 0.5)),
    ParamSpec("u_limit", P0_PA, "Command limit: |dP| <= u_limit (P0 keeps both muscle "
              "pressures >= 0, Eq. 1)", units="Pa", range=(1.0, P0_PA)),
    ParamSpec("sample_period", 0.005, "Loop sample time T: y*_{k+1} = y*(t_k + T), PID dt, "
              "missed-sample unit", units="s", range=(0.0005, 0.1), read_only=True),
)
"""Parameters every mode may read (model, timing, limits)."""


def model_kwargs(values: Mapping[str, Any]) -> dict[str, Any]:
    """Return ``a, b, u_min, u_max, dt`` keyword arguments (kPa) from parameter values."""
    u_kpa = float(values["u_limit"]) * KPA_PER_PA
    return {"a": list(values["model.a"]), "b": list(values["model.b"]),
            "u_min": -u_kpa, "u_max": u_kpa, "dt": float(values["sample_period"])}


def _timing_kwargs(values: Mapping[str, Any]) -> dict[str, Any]:
    return {"dead_time": float(values["model.dead_time"]),
            "lag_tau": float(values["model.lag_tau"])}


@dataclass(frozen=True)
class ControllerMode:
    """One registered control mode.

    Attributes
    ----------
    name : str
        Mode name (the ``mode`` parameter's value); its own parameters are ``<name>.*``.
    label : str
        What the mode is, as shown in tables and ``--help`` (``paper:`` for the paper's laws,
        ``tuned:`` for variants that are not the paper's).
    factory : callable
        ``values -> controller`` from the full parameter mapping (see the module docstring).
    params : tuple of ParamSpec
        The mode's own parameters.
    uses : tuple of str
        Shared parameters (:data:`SHARED_PARAMS`) the factory reads; a change rebuilds it.
    """

    name: str
    label: str
    factory: Callable[[Mapping[str, Any]], Any]
    params: tuple[ParamSpec, ...] = ()
    uses: tuple[str, ...] = ("model.a", "model.b", "u_limit", "sample_period")

    def __post_init__(self) -> None:
        for spec in self.params:
            if not spec.name.startswith(self.name + "."):
                raise ValueError(f"mode {self.name!r}: parameter {spec.name!r} must be named "
                                 f"'{self.name}.<param>'")
        shared = {s.name for s in SHARED_PARAMS}
        unknown = [k for k in self.uses if k not in shared]
        if unknown:
            raise ValueError(f"mode {self.name!r} uses unknown shared parameters {unknown}")

    @property
    def keys(self) -> tuple[str, ...]:
        """Every parameter name the factory reads (a change of one rebuilds the controller)."""
        return (*self.uses, *(s.name for s in self.params))

    def build(self, values: Mapping[str, Any]) -> Any:
        """Build the controller from ``values`` (raises ``ValueError`` with the reason)."""
        return self.factory(values)


class Registry:
    """An ordered set of :class:`ControllerMode`; ``mode_index`` is the registration order."""

    def __init__(self, modes: tuple[ControllerMode, ...] = ()) -> None:
        self._modes: dict[str, ControllerMode] = {}
        for mode in modes:
            self.register(mode)

    def extended(self, *modes: ControllerMode) -> Registry:
        """Return a new registry: these modes after this one's."""
        return Registry((*self, *modes))

    def register(self, mode: ControllerMode) -> ControllerMode:
        """Add ``mode`` (its name must be new); returns it."""
        if mode.name in self._modes:
            raise ValueError(f"controller mode {mode.name!r} is registered already")
        self._modes[mode.name] = mode
        return mode

    def __getitem__(self, name: str) -> ControllerMode:
        try:
            return self._modes[name]
        except KeyError:
            raise ValueError(f"unknown controller mode {name!r} "
                             f"(registered: {', '.join(self._modes)})") from None

    def __contains__(self, name: object) -> bool:
        return name in self._modes

    def __iter__(self) -> Iterator[ControllerMode]:
        return iter(self._modes.values())

    @property
    def names(self) -> tuple[str, ...]:
        """Mode names in registration order."""
        return tuple(self._modes)

    def index(self, name: str) -> int:
        """Position of ``name`` (the ``mode_index`` column of ``~/state``)."""
        return self.names.index(name)

    def specs(self) -> tuple[ParamSpec, ...]:
        """:data:`SHARED_PARAMS` and every mode's own parameters, each once."""
        return unique_specs((*SHARED_PARAMS, *(s for m in self for s in m.params)))

    def build_all(self, values: Mapping[str, Any]) -> dict[str, Any]:
        """One controller per mode from ``values`` (raises ``ValueError`` naming the mode)."""
        out = {}
        for mode in self:
            try:
                out[mode.name] = mode.build(values)
            except ValueError as exc:
                raise ValueError(f"{mode.name}: {exc}") from exc
        return out


def _pid_factory(v: Mapping[str, Any]) -> PidController:
    m = model_kwargs(v)
    return PidController(kp=v["pid.kp"], ki=v["pid.ki"], kd=v["pid.kd"],
                         derivative_tau=v["pid.derivative_tau"], dt=m["dt"],
                         u_min=m["u_min"], u_max=m["u_max"])


def _dc_specs(name: str, adaptive: bool) -> tuple[ParamSpec, ...]:
    specs = [
        ParamSpec(f"{name}.k_sw", 0.0, "Reaching-law gain K_sw of the delay-compensated law; "
                  "0 = derived from the identified lag, 1/(1+K_sw) = exp(-T/lag_tau)",
                  units="-", range=(0.0, 1000.0)),
        ParamSpec(f"{name}.alpha", DEFAULT_ALPHA, "Sliding-surface coefficient, 0 < alpha < 1",
                  units="-", check=_alpha(f"{name}.alpha")),
        ParamSpec(f"{name}.preview", True, "Advance the reference by the predictor horizon "
                  "(dead time + lag)"),
    ]
    if adaptive:
        specs.append(ParamSpec(f"{name}.phi", DEFAULT_PHI, "Adaptation rate phi (Eq. 21 on "
                               "W(s_(k-1)))", units="-", range=(0.0, 100.0),
                               check=_positive(f"{name}.phi")))
    return tuple(specs)


def _dc_factory(name: str, adaptive: bool) -> Callable[[Mapping[str, Any]], Any]:
    def build(v: Mapping[str, Any]) -> Any:
        kw: dict[str, Any] = {**model_kwargs(v), **_timing_kwargs(v),
                              "alpha": v[f"{name}.alpha"], "preview": v[f"{name}.preview"]}
        if v[f"{name}.k_sw"] > 0.0:
            kw["k_sw"] = v[f"{name}.k_sw"]
        elif kw["lag_tau"] == 0.0:
            kw["k_sw"] = DEFAULT_K_SW
        if adaptive:
            return make_afsmc_dc(phi=v[f"{name}.phi"], **kw)
        return make_smc_dc(**kw)
    return build


_TIMED_USES = ("model.a", "model.b", "model.dead_time", "model.lag_tau", "u_limit",
               "sample_period")

_RH_OWN = ("horizon", "moves", "move_penalty", "k_sw", "alpha", "phi", "d_bound", "meas_noise",
           "process_noise", "disturbance_noise", "leak", "gain_memory", "gain_min", "gain_max",
           "gain_rate")
"""The receding-horizon law's own parameters exposed per mode (the rest come from the shared
model and timing, or keep the law's defaults)."""


def _rh_specs(name: str, adaptive: bool) -> tuple[ParamSpec, ...]:
    from pam_control.core.rh_smc import PARAMETERS

    info = {p.name: p for p in PARAMETERS}
    specs = []
    for key in _RH_OWN:
        if not adaptive and (key == "phi" or key.startswith("gain_")):
            continue  # the non-adaptive form: no fuzzy estimate, no gain estimate
        p = info[key]
        finite = math.isfinite(p.high)
        specs.append(ParamSpec(
            f"{name}.{key}", p.default, p.description, units=p.unit if p.unit != "-" else "",
            range=(p.low, p.high) if finite and not (p.open_low or p.open_high) else None,
            check=_rh_check(p)))
    return tuple(specs)


def _rh_check(info: Any) -> Callable[[Any], str | None]:
    def check(value: Any) -> str | None:
        try:
            info.check(value)
        except ValueError as exc:
            return str(exc)
        return None
    return check


def _rh_factory(name: str, adaptive: bool) -> Callable[[Mapping[str, Any]], Any]:
    def build(v: Mapping[str, Any]) -> Any:
        from pam_control.core.rh_smc import make_rh_afsmc, make_rh_smc

        own = {k: v[f"{name}.{k}"] for k in _RH_OWN if f"{name}.{k}" in v}
        make = make_rh_afsmc if adaptive else make_rh_smc
        return make(**model_kwargs(v), **_timing_kwargs(v), **own)
    return build


REGISTRY = Registry((
    ControllerMode(
        "afsmc", "paper: AFSMC (Eq. 16 causal, Eq. 21 adaptive fuzzy estimate)",
        lambda v: make_afsmc(k_sw=v["afsmc.k_sw"], alpha=v["afsmc.alpha"], phi=v["afsmc.phi"],
                             update_weights=v["afsmc.update_weights"], **model_kwargs(v)),
        params=(
            ParamSpec("afsmc.k_sw", DEFAULT_K_SW, "AFSMC reaching-law gain K_sw (Eq. 13, "
                      "Table 2)", units="-", range=(0.0, 1000.0), check=_positive("afsmc.k_sw")),
            ParamSpec("afsmc.alpha", DEFAULT_ALPHA, "AFSMC sliding-surface coefficient alpha, "
                      "0 < alpha < 1 (Eq. 10, Table 2)", units="-", check=_alpha("afsmc.alpha")),
            ParamSpec("afsmc.phi", DEFAULT_PHI, "AFSMC adaptation rate phi (Eq. 21, Table 2)",
                      units="-", range=(0.0, 100.0), check=_positive("afsmc.phi")),
            ParamSpec("afsmc.update_weights", "previous", "Weights of the adaptive law: "
                      "'previous' = W(s_(k-1)), the weights that produced the estimate, for "
                      "which the Lyapunov function of Eq. 29 provably does not increase "
                      "(msg_docs/control_law.md section 9); 'current' = Eq. 21 as printed, "
                      "D_k = D_(k-1) - phi s_k W(s_k), whose estimate drifts and diverged "
                      "after 40-70 s in the real-time graph", choices=("current", "previous")),
        )),
    ControllerMode(
        "smc", "paper: SMC (Eq. 16 causal with p_hat = 0)",
        lambda v: make_smc(k_sw=v["smc.k_sw"], alpha=v["smc.alpha"], **model_kwargs(v)),
        params=(
            ParamSpec("smc.k_sw", DEFAULT_K_SW, "SMC reaching-law gain K_sw (Eq. 13)",
                      units="-", range=(0.0, 1000.0), check=_positive("smc.k_sw")),
            ParamSpec("smc.alpha", DEFAULT_ALPHA, "SMC sliding-surface coefficient, "
                      "0 < alpha < 1 (Eq. 10)", units="-", check=_alpha("smc.alpha")),
        )),
    ControllerMode(
        "pid", "baseline: PID (derivative on measurement, anti-windup)", _pid_factory,
        params=(
            ParamSpec("pid.kp", DEFAULT_PID_GAINS["kp"], "PID proportional gain, model units",
                      units="kPa/deg", range=(0.0, 1000.0)),
            ParamSpec("pid.ki", DEFAULT_PID_GAINS["ki"], "PID integral gain, model units",
                      units="kPa/(deg s)", range=(0.0, 10000.0)),
            ParamSpec("pid.kd", DEFAULT_PID_GAINS["kd"], "PID derivative gain (on the "
                      "measurement), model units", units="kPa s/deg", range=(0.0, 100.0)),
            ParamSpec("pid.derivative_tau", DEFAULT_PID_GAINS["derivative_tau"],
                      "PID derivative filter time constant (0: unfiltered)", units="s",
                      range=(0.0, 1.0)),
        ),
        uses=("u_limit", "sample_period")),
    ControllerMode(
        "afsmc_dc", "tuned: delay-compensated AFSMC (Smith predictor on the identified dead "
        "time and lag; not the paper's)", _dc_factory("afsmc_dc", True),
        params=_dc_specs("afsmc_dc", True), uses=_TIMED_USES),
    ControllerMode(
        "smc_dc", "tuned: delay-compensated SMC (Smith predictor on the identified dead time "
        "and lag; not the paper's)", _dc_factory("smc_dc", False),
        params=_dc_specs("smc_dc", False), uses=_TIMED_USES),
    ControllerMode(
        "rh_afsmc", "rig-matched: receding-horizon AFSMC (the paper's structure without "
        "inverting the sampling zero, on the identified dead time and lag; not the paper's "
        "law, which it equals in its limiting case)", _rh_factory("rh_afsmc", True),
        params=_rh_specs("rh_afsmc", True), uses=_TIMED_USES),
    ControllerMode(
        "rh_smc", "rig-matched: receding-horizon SMC (p_hat = 0; not the paper's law)",
        _rh_factory("rh_smc", False), params=_rh_specs("rh_smc", False), uses=_TIMED_USES),
))
"""The package's controller modes, in ``mode_index`` order."""


class ModeBank:
    """Controllers built and validated for a parameter change, put in place once accepted.

    The node's on-set callback calls :meth:`validate` with the would-be parameter set (every
    mode whose parameters change is built: its ``ValueError`` is the refusal's reason); the
    post-set callback calls :meth:`apply`, which puts exactly the controllers that were
    validated into the :class:`JointController` (``replace``: bumpless hand-over).
    """

    def __init__(self, registry: Registry) -> None:
        self.registry = registry
        self._candidates: dict[str, tuple[tuple[Any, ...], Any]] = {}

    def _key(self, mode: str, values: Mapping[str, Any]) -> tuple[Any, ...]:
        return tuple(tuple(v) if isinstance(v, list) else v
                     for v in (values[k] for k in self.registry[mode].keys))

    def build(self, mode: str, values: Mapping[str, Any]) -> Any:
        """Return the controller of ``mode`` for ``values``: the validated one, else a new one."""
        cached = self._candidates.pop(mode, None)
        if cached is not None and cached[0] == self._key(mode, values):
            return cached[1]
        return self.registry[mode].build(values)

    def build_all(self, values: Mapping[str, Any], mode: str) -> JointController:
        """Build a :class:`JointController` over every mode, ``mode`` active."""
        return JointController({m: self.build(m, values) for m in self.registry.names}, mode)

    def validate(self, old: Mapping[str, Any], new: Mapping[str, Any]) -> str | None:
        """Build every mode whose parameters differ between ``old`` and ``new``; the reason."""
        self._candidates.clear()
        try:
            for m in self.registry:
                if any(new[k] != old[k] for k in m.keys):
                    self._candidates[m.name] = (self._key(m.name, new), m.build(new))
        except ValueError as exc:
            self._candidates.clear()
            return str(exc)
        return None

    def apply(self, core: JointController, changed: Mapping[str, Any],
              values: Mapping[str, Any]) -> list[str]:
        """Put the new controllers of the modes ``changed`` touches into ``core``; their names.

        A change of ``mode`` switches bumplessly after the controllers are replaced.
        """
        rebuilt = [m.name for m in self.registry if any(k in changed for k in m.keys)]
        for mode in rebuilt:
            core.replace(mode, self.build(mode, values))
        if "mode" in changed:
            core.set_mode(values["mode"])
        return rebuilt


def default_values(registry: Registry = REGISTRY) -> dict[str, Any]:
    """Every registered parameter at its default."""
    return {s.name: s.default for s in registry.specs()}


def build_joint_controller(mode: str = "afsmc", values: Mapping[str, Any] | None = None,
                           registry: Registry = REGISTRY) -> JointController:
    """Build a :class:`JointController` over every registered mode.

    Parameters
    ----------
    mode : str
        Initially active mode.
    values : mapping, optional
        Parameter values; missing ones take their defaults.
    registry : Registry
        The modes (default :data:`REGISTRY`).

    Raises
    ------
    ValueError
        Unknown mode, or a parameter a factory refuses (the message names the mode).
    """
    full = {**default_values(registry), **dict(values or {})}
    registry[mode]  # noqa: B018 - raises the registry's message for an unknown mode
    return JointController(registry.build_all(full), mode)
