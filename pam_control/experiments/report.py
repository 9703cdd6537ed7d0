"""Reports of the experiments: tables beside the paper's, JSON results, PNG figures, CSV.

Every table labels its columns "sim" (this package's simulation, preset named in the title)
and "paper (real rig)" (the numbers published in the paper's Tables 3 and 4, measured on its
rig); they are not the same experiment, and the text says so. Runs that diverged are marked
``DIVERGED`` in every table cell they touch. The JSON schema is documented in
``msg_docs/experiments.md`` and checked by :func:`validate_results`.
"""

from __future__ import annotations

import math
import os
from collections.abc import Iterable, Sequence
from typing import Any

from pam_control.core.metrics import (
    N_SETTLE_PERIODS,
    RECOVERY_ABS_MARGIN_DEG,
    RECOVERY_FILTER_S,
    RECOVERY_REL_MARGIN,
    T_SETTLE_MIN,
)
from pam_control.experiments.offline import RunOutcome, finite_or_none
from pam_control.experiments.scenarios import PAPER_FIG9, tuned_controllers
from pam_control.sim.closed_loop import END_STOP_MARGIN_DEG, SATURATION_WINDOW_S

__all__ = [
    "DEFINITIONS",
    "SCHEMA",
    "format_graph_ratios",
    "format_load_step",
    "format_report",
    "format_table",
    "format_tuned_rows",
    "results_json",
    "validate_results",
    "write_csv",
    "write_figures",
]

SCHEMA = "pam_control.experiments.results/1"
"""Identifier of the JSON results format (bumped on incompatible changes)."""

DEFINITIONS: dict[str, str] = {
    "t_settle": (
        f"T_settle = max({T_SETTLE_MIN:g} s, {N_SETTLE_PERIODS:g}/f), f = basis frequency; "
        "metrics use samples with t >= T_settle"
    ),
    "rmse": "sqrt(mean(e^2)) over the settled samples, e = y* - y (measured angle) [deg]",
    "max_error": "max |e| over the settled samples [deg]",
    "chattering": "mean |u_k - u_{k-1}| / dt over the settled samples [kPa/s]",
    "saturation": "share of settled samples with the command at a limit",
    "divergence": (
        f"command saturated for {SATURATION_WINDOW_S:g} s without a break, true angle within "
        f"{END_STOP_MARGIN_DEG:g} deg of an end stop, or a non-finite value"
    ),
    "rmse_true": "as rmse, of y* - theta_true (the rig's true angle, no sensor noise) [deg]",
    "recovery": (
        f"e_f = trailing {RECOVERY_FILTER_S:g} s moving average of e; W = {N_SETTLE_PERIODS:g}/f; "
        "E_pre = max |e_f| over [t_s - W, t_s); band = "
        f"{RECOVERY_REL_MARGIN:g} E_pre + {RECOVERY_ABS_MARGIN_DEG:g} deg; recovery time = end of "
        "the last sample after t_s with |e_f| > band, minus t_s (0 if none); recovered only if "
        "at least W of data follow and the run did not diverge; residual = RMSE, mean and "
        "max |e| over the last W of the run"
    ),
}
"""One-line statements of every definition, copied into the JSON results."""


def _fmt(value: Any, digits: int = 3) -> str:
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "n/a"
    return f"{value:.{digits}f}"


def _cell(out: RunOutcome | None, field: str = "rmse", verbose: bool = True) -> str:
    if out is None:
        return "-"
    text = _fmt(out.metrics.get(field))
    if out.metrics.get("diverged") and not verbose:
        return f"{text} (div.)"
    if out.metrics.get("diverged"):
        when = out.metrics.get("divergence_time")
        at = f" @{when:.1f}s" if isinstance(when, float) else ""
        return f"DIVERGED{at} ({text})"
    return text


def _index(outcomes: Iterable[RunOutcome]) -> dict[tuple[str, str, str], RunOutcome]:
    return {(o.spec.preset, o.spec.scenario.name, o.spec.controller): o for o in outcomes}


def _winner(a: RunOutcome | None, b: RunOutcome | None) -> str:
    if a is None or b is None:
        return "-"
    da, db = bool(a.metrics.get("diverged")), bool(b.metrics.get("diverged"))
    if da and db:
        return "both diverged"
    if da or db:
        return "SMC" if da else "AFSMC"
    ra, rb = a.metrics.get("rmse"), b.metrics.get("rmse")
    if not (isinstance(ra, float) and isinstance(rb, float)) or math.isnan(ra) or math.isnan(rb):
        return "n/a"
    return "AFSMC" if ra < rb else ("SMC" if rb < ra else "tie")


def format_table(outcomes: Sequence[RunOutcome], table: str, preset: str) -> str:
    """Markdown table of one paper table (``"3"`` or ``"4"``) for one preset.

    Columns: frequency, load, RMSE and maximum error of AFSMC and SMC in the simulation,
    the paper's RMSE (real rig) and approximate maximum errors from its text, and which
    controller has the lower RMSE in each.

    Parameters
    ----------
    outcomes : sequence of RunOutcome
        Evaluated runs (any presets/scenarios; the matching ones are used).
    table : str
        ``"3"`` (sine) or ``"4"`` (mixed sine).
    preset : str
        Base rig preset.

    Returns
    -------
    str
        The table with a title line, or an empty string if no run matches.
    """
    idx = _index(outcomes)
    scen = []
    for o in outcomes:
        if o.spec.preset == preset and o.spec.scenario.table == table:
            if o.spec.scenario not in scen:
                scen.append(o.spec.scenario)
    if not scen:
        return ""
    first = next(o for o in outcomes if o.spec.preset == preset and o.spec.scenario.table == table)
    what = (
        f"sine, A = {first.spec.amplitude:g} deg" if table == "3" else "mixed sine (20/12.8 deg)"
    )
    lines = [
        f"Table {table}: RMSE [deg] after settling, {what}; sim = preset `{preset}`, "
        f"latency {first.spec.latency * 1e3:g} ms, {first.spec.duration:g} s, seed "
        f"{first.spec.seed}; paper = the published values measured on the paper's real rig",
        "",
        "| f [Hz] | load | AFSMC sim | SMC sim | AFSMC paper (real rig) | SMC paper (real rig) "
        "| lower (sim) | lower (paper) | max err AFSMC/SMC sim | max err paper (text, ~) |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for s in scen:
        a = idx.get((preset, s.name, "afsmc"))
        b = idx.get((preset, s.name, "smc"))
        paper = s.paper_rmse or {}
        pa, pb = paper.get("afsmc"), paper.get("smc")
        paper_win = "-" if pa is None or pb is None else ("AFSMC" if pa < pb else "SMC")
        pmax = s.paper_max_error
        pmax_txt = "-" if pmax is None else f"{pmax['afsmc']:g} / {pmax['smc']:g}"
        lines.append(
            f"| {s.frequency:g} | {'5 kg' if s.load else 'none'} | {_cell(a)} | {_cell(b)} "
            f"| {_fmt(pa, 2)} | {_fmt(pb, 2)} | {_winner(a, b)} | {paper_win} "
            f"| {_cell(a, 'max_abs', False)} / {_cell(b, 'max_abs', False)} | {pmax_txt} |"
        )
    tuned = format_tuned_rows(outcomes, table, preset)
    if tuned:
        lines += ["", tuned]
    return "\n".join(lines)


def format_tuned_rows(outcomes: Sequence[RunOutcome], table: str, preset: str) -> str:
    """Markdown rows of the tuned variants (:func:`tuned_controllers`), apart from the paper's.

    Parameters
    ----------
    outcomes : sequence of RunOutcome
        Evaluated runs; only tuned controllers of ``preset`` and ``table`` are used.
    table : str
        ``"3"`` or ``"4"``.
    preset : str
        Base rig preset.

    Returns
    -------
    str
        The rows with a title line, or an empty string without tuned runs.
    """
    tuned = tuned_controllers()
    rows = [
        o for o in outcomes
        if o.spec.preset == preset and o.spec.scenario.table == table
        and o.spec.controller in tuned
    ]
    if not rows:
        return ""
    lines = [
        f"Table {table}, tuned variants (NOT the paper's controllers; sim only, preset "
        f"`{preset}`, no paper value to compare):",
        "",
        "| f [Hz] | load | controller | RMSE sim | max err sim | chattering [kPa/s] "
        "| saturation |",
        "|---|---|---|---|---|---|---|",
    ]
    for o in rows:
        s = o.spec.scenario
        lines.append(
            f"| {s.frequency:g} | {'5 kg' if s.load else 'none'} "
            f"| {o.spec.controller} ({tuned[o.spec.controller]}) | {_cell(o)} "
            f"| {_cell(o, 'max_abs', False)} | {_fmt(o.metrics.get('chattering'), 0)} "
            f"| {_fmt(o.metrics.get('saturation'), 3)} |"
        )
    return "\n".join(lines)


def _controller_label(name: str) -> str:
    tuned = tuned_controllers()
    if name in tuned:
        return f"{name} ({tuned[name]})"
    return name.upper()


def format_load_step(outcomes: Sequence[RunOutcome], preset: str) -> str:
    """Markdown table of the Fig. 9 load-step runs of one preset.

    Parameters
    ----------
    outcomes : sequence of RunOutcome
        Evaluated runs.
    preset : str
        Base rig preset.

    Returns
    -------
    str
        The table, or an empty string without load-step runs.
    """
    rows = [o for o in outcomes if o.spec.preset == preset and o.load_step is not None]
    if not rows:
        return ""
    ls = rows[0].load_step or {}
    lines = [
        f"Fig. 9: mixed sine 0.5 Hz, {ls.get('mass_kg', 0):g} kg attached at "
        f"{ls.get('time', 0):g} s; sim = preset `{preset}`. Paper (real rig): {PAPER_FIG9}",
        "",
        "| controller | pre-step RMSE | band (smoothed) | peak after step | recovered "
        "| recovery time [s] | residual RMSE | residual mean | residual max | diverged |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for o in rows:
        d = o.load_step or {}
        rec = d.get("recovery_time")
        lines.append(
            f"| {_controller_label(o.spec.controller)} | {_fmt(d.get('pre_rmse'))} "
            f"| {_fmt(d.get('band'))} "
            f"| {_fmt(d.get('peak_error'))} | {'yes' if d.get('recovered') else 'NO'} "
            f"| {_fmt(rec, 2) if rec is not None else 'not recovered'} "
            f"| {_fmt(d.get('residual_rmse'))} | {_fmt(d.get('residual_mean'))} "
            f"| {_fmt(d.get('residual_max'))} "
            f"| {'DIVERGED' if o.metrics.get('diverged') else 'no'} |"
        )
    return "\n".join(lines)


def format_report(outcomes: Sequence[RunOutcome], wall_time: float | None = None) -> str:
    """All tables of all presets present in ``outcomes``, with the definitions.

    Parameters
    ----------
    outcomes : sequence of RunOutcome
        Evaluated runs.
    wall_time : float, optional
        Total wall time [s] to print.

    Returns
    -------
    str
        Markdown text.
    """
    presets: list[str] = []
    for o in outcomes:
        if o.spec.preset not in presets:
            presets.append(o.spec.preset)
    parts: list[str] = []
    for p in presets:
        for block in (
            format_table(outcomes, "3", p),
            format_table(outcomes, "4", p),
            format_load_step(outcomes, p),
        ):
            if block:
                parts.append(block)
    parts.append("Definitions:\n" + "\n".join(f"- {k}: {v}" for k, v in DEFINITIONS.items()))
    diverged = [o.spec.key for o in outcomes if o.metrics.get("diverged")]
    if diverged:
        parts.append("Diverged runs: " + ", ".join(diverged))
    if wall_time is not None:
        parts.append(f"{len(outcomes)} runs in {wall_time:.1f} s wall time")
    return "\n\n".join(parts) + "\n"


def format_graph_ratios(
    graph: Sequence[RunOutcome], offline: Sequence[RunOutcome]
) -> str:
    """Markdown table of graph RMSE over offline RMSE per run (what timing costs).

    Parameters
    ----------
    graph : sequence of RunOutcome
        Runs through the ROS graph.
    offline : sequence of RunOutcome
        The same specs offline.

    Returns
    -------
    str
        The table.
    """
    idx = {o.spec.key: o for o in offline}
    lines = [
        "| run | RMSE offline | RMSE graph | graph / offline |",
        "|---|---|---|---|",
    ]
    for g in graph:
        o = idx.get(g.spec.key)
        ro = o.metrics.get("rmse") if o else None
        rg = g.metrics.get("rmse")
        ratio = (rg / ro) if isinstance(ro, float) and isinstance(rg, float) and ro > 0 else None
        lines.append(
            f"| {g.spec.key} | {_cell(o)} | {_cell(g)} | {_fmt(ratio, 2)} |"
        )
    return "\n".join(lines)


def _run_json(o: RunOutcome) -> dict[str, Any]:
    s, m = o.spec, o.metrics
    paper = s.scenario.paper_rmse or {}
    pmax = s.scenario.paper_max_error or {}
    doc: dict[str, Any] = {
        "key": s.key,
        "preset": s.preset,
        "rig_preset": s.rig_preset,
        "scenario": s.scenario.name,
        "table": s.scenario.table,
        "trajectory": s.scenario.kind,
        "frequency_hz": s.scenario.frequency,
        "load": s.scenario.load,
        "controller": s.controller,
        "t_settle_s": m.get("t_settle"),
        "n_settled": m.get("n"),
        "rmse_deg": m.get("rmse"),
        "max_error_deg": m.get("max_abs"),
        "rmse_true_deg": m.get("rmse_true"),
        "chattering_kpa_per_s": m.get("chattering"),
        "saturation_share": m.get("saturation"),
        "diverged": bool(m.get("diverged")),
        "divergence_reason": m.get("divergence_reason"),
        "divergence_time_s": m.get("divergence_time"),
        "paper_rmse_deg": paper.get(s.controller),
        "paper_max_error_deg": pmax.get(s.controller),
        "wall_time_s": o.wall_time,
        "load_step": None,
    }
    if o.load_step is not None:
        d = o.load_step
        doc["load_step"] = {
            "time_s": d["time"],
            "mass_kg": d["mass_kg"],
            "window_s": d["window"],
            "pre_envelope_deg": d["pre_envelope"],
            "band_deg": d["band"],
            "pre_rmse_deg": d["pre_rmse"],
            "peak_error_deg": d["peak_error"],
            "residual_rmse_deg": d["residual_rmse"],
            "residual_mean_deg": d["residual_mean"],
            "residual_max_deg": d["residual_max"],
            "recovered": bool(d["recovered"]),
            "recovery_time_s": d["recovery_time"],
        }
    return _clean(doc)


def _clean(obj: Any) -> Any:
    if isinstance(obj, dict):
        return {k: _clean(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_clean(v) for v in obj]
    return finite_or_none(obj)


def results_json(
    outcomes: Sequence[RunOutcome],
    *,
    mode: str = "offline",
    settings: dict[str, Any] | None = None,
    wall_time: float | None = None,
    graph: Sequence[RunOutcome] | None = None,
) -> dict[str, Any]:
    """Machine-readable results (schema :data:`SCHEMA`, see ``msg_docs/experiments.md``).

    Non-finite numbers become ``null`` (strict JSON).

    Parameters
    ----------
    outcomes : sequence of RunOutcome
        Offline runs (in graph mode: the offline reference runs).
    mode : str
        ``offline`` or ``graph``.
    settings : dict, optional
        The settings used (presets, seed, duration...), copied as they are.
    wall_time : float, optional
        Total wall time [s].
    graph : sequence of RunOutcome, optional
        Graph-mode runs; adds the ``graph`` list with the RMSE ratios.

    Returns
    -------
    dict
        The JSON document.
    """
    from pam_control import __version__

    doc: dict[str, Any] = {
        "schema": SCHEMA,
        "mode": mode,
        "package_version": __version__,
        "settings": dict(settings or {}),
        "definitions": dict(DEFINITIONS),
        "wall_time_s": wall_time,
        "runs": [_run_json(o) for o in outcomes],
        "graph": None,
    }
    if graph is not None:
        idx = {o.spec.key: o for o in outcomes}
        rows = []
        for g in graph:
            off = idx.get(g.spec.key)
            ro = off.metrics.get("rmse") if off else None
            rg = g.metrics.get("rmse")
            ratio = None
            if isinstance(ro, float) and isinstance(rg, float) and ro > 0:
                ratio = rg / ro
            rows.append(
                {
                    "key": g.spec.key,
                    "rmse_offline_deg": ro,
                    "rmse_graph_deg": rg,
                    "ratio": ratio,
                    "diverged_offline": bool(off.metrics.get("diverged")) if off else None,
                    "diverged_graph": bool(g.metrics.get("diverged")),
                    "run": _run_json(g),
                }
            )
        doc["graph"] = rows
    return _clean(doc)


_RUN_FIELDS: dict[str, tuple[type, ...]] = {
    "key": (str,),
    "preset": (str,),
    "rig_preset": (str,),
    "scenario": (str,),
    "table": (str,),
    "trajectory": (str,),
    "frequency_hz": (float, int),
    "load": (bool,),
    "controller": (str,),
    "t_settle_s": (float, int),
    "n_settled": (int,),
    "rmse_deg": (float, type(None)),
    "max_error_deg": (float, type(None)),
    "rmse_true_deg": (float, type(None)),
    "chattering_kpa_per_s": (float, type(None)),
    "saturation_share": (float, type(None)),
    "diverged": (bool,),
    "divergence_reason": (str, type(None)),
    "divergence_time_s": (float, int, type(None)),
    "paper_rmse_deg": (float, type(None)),
    "paper_max_error_deg": (float, type(None)),
    "wall_time_s": (float, int),
    "load_step": (dict, type(None)),
}
_LOAD_FIELDS: dict[str, tuple[type, ...]] = {
    "time_s": (float, int),
    "mass_kg": (float, int),
    "window_s": (float, int),
    "pre_envelope_deg": (float, type(None)),
    "band_deg": (float, type(None)),
    "pre_rmse_deg": (float, type(None)),
    "peak_error_deg": (float, type(None)),
    "residual_rmse_deg": (float, type(None)),
    "residual_mean_deg": (float, type(None)),
    "residual_max_deg": (float, type(None)),
    "recovered": (bool,),
    "recovery_time_s": (float, int, type(None)),
}


def _check_fields(obj: Any, fields: dict[str, tuple[type, ...]], where: str) -> None:
    if not isinstance(obj, dict):
        raise ValueError(f"{where}: must be an object")
    missing = sorted(set(fields) - set(obj))
    if missing:
        raise ValueError(f"{where}.{missing[0]}: missing")
    for name, types in fields.items():
        value = obj[name]
        if isinstance(value, bool) and bool not in types:
            raise ValueError(f"{where}.{name}: bool not allowed")
        if not isinstance(value, types):
            raise ValueError(f"{where}.{name}: {type(value).__name__} not allowed")


def validate_results(doc: Any) -> None:
    """Check a results document against the documented schema (no external dependency).

    Parameters
    ----------
    doc : Any
        Parsed JSON.

    Raises
    ------
    ValueError
        The first violation, naming its path (e.g. ``runs[3].rmse_deg``).
    """
    top = {
        "schema": (str,),
        "mode": (str,),
        "package_version": (str,),
        "settings": (dict,),
        "definitions": (dict,),
        "wall_time_s": (float, int, type(None)),
        "runs": (list,),
        "graph": (list, type(None)),
    }
    _check_fields(doc, top, "$")
    if doc["schema"] != SCHEMA:
        raise ValueError(f"$.schema: expected {SCHEMA!r}, got {doc['schema']!r}")
    if doc["mode"] not in ("offline", "graph"):
        raise ValueError(f"$.mode: {doc['mode']!r} is not offline|graph")
    for i, run in enumerate(doc["runs"]):
        _check_fields(run, _RUN_FIELDS, f"runs[{i}]")
        if run["controller"] not in ("afsmc", "smc", *tuned_controllers()):
            raise ValueError(f"runs[{i}].controller: {run['controller']!r}")
        if run["load_step"] is not None:
            _check_fields(run["load_step"], _LOAD_FIELDS, f"runs[{i}].load_step")
    for i, row in enumerate(doc["graph"] or []):
        fields = {
            "key": (str,),
            "rmse_offline_deg": (float, type(None)),
            "rmse_graph_deg": (float, type(None)),
            "ratio": (float, type(None)),
            "run": (dict,),
        }
        _check_fields(row, fields, f"graph[{i}]")
        _check_fields(row["run"], _RUN_FIELDS, f"graph[{i}].run")


def write_csv(outcomes: Sequence[RunOutcome], out_dir: str) -> list[str]:
    """Write each kept run's signals to ``<out_dir>/<preset>_<scenario>_<controller>.csv``.

    Parameters
    ----------
    outcomes : sequence of RunOutcome
        Runs (those without signals are skipped).
    out_dir : str
        Directory (created if needed).

    Returns
    -------
    list of str
        Paths written.
    """
    os.makedirs(out_dir, exist_ok=True)
    paths = []
    for o in outcomes:
        if o.result is None:
            continue
        name = f"{o.spec.preset}_{o.spec.scenario.name}_{o.spec.controller}.csv"
        path = os.path.join(out_dir, name)
        o.result.to_csv(path)
        paths.append(path)
    return paths


_FIGURES: tuple[tuple[str, str, bool, str], ...] = (
    ("fig5", "3", False, "Sine tracking without load"),
    ("fig6", "3", True, "Sine tracking with the 5 kg load"),
    ("fig7", "4", False, "Mixed-sine tracking without load"),
    ("fig8", "4", True, "Mixed-sine tracking with the 5 kg load"),
)
_COLORS = {"ref": "k", "afsmc": "tab:red", "smc": "tab:blue"}
_MORE_COLORS = ("tab:green", "tab:orange", "tab:purple", "tab:brown", "tab:pink", "tab:olive",
                "tab:cyan", "tab:gray")


def _controllers_run(outcomes: Iterable[RunOutcome]) -> list[str]:
    """Return the controllers in the order they were run, the paper's AFSMC and SMC first."""
    names = list(dict.fromkeys(o.spec.controller for o in outcomes))
    return sorted(names, key=lambda n: (n not in _COLORS, names.index(n)))


def _color(ctrl: str, controllers: Sequence[str]) -> str:
    """Return the colour of ``ctrl``: the paper's pair keeps its own, the rest a palette's."""
    if ctrl in _COLORS:
        return _COLORS[ctrl]
    others = [c for c in controllers if c not in _COLORS]
    return _MORE_COLORS[others.index(ctrl) % len(_MORE_COLORS)]


def write_figures(outcomes: Sequence[RunOutcome], out_dir: str) -> list[str]:
    """PNG figures in the style of the paper's Figs. 5-9, one set per preset.

    Figs. 5-8: one row per frequency, tracking (reference and every controller run) on the
    left and the tracking errors on the right. Fig. 9: tracking, error, disturbance estimate
    p̂ and ΔP around the load step. Titles say "simulation" and name the preset.

    Parameters
    ----------
    outcomes : sequence of RunOutcome
        Runs with signals.
    out_dir : str
        Directory (created if needed).

    Returns
    -------
    list of str
        Paths written.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    os.makedirs(out_dir, exist_ok=True)
    idx = _index(o for o in outcomes if o.result is not None)
    controllers = _controllers_run(outcomes)
    paths: list[str] = []
    for preset in sorted({o.spec.preset for o in outcomes}):
        for fig_id, table, load, title in _FIGURES:
            scen = []
            for o in outcomes:
                sc = o.spec.scenario
                if (o.spec.preset == preset and sc.table == table and sc.load == load
                        and o.result is not None and sc not in scen):
                    scen.append(sc)
            if scen:
                fig = _tracking_figure(plt, idx, preset, scen, fig_id, title, controllers)
                paths.append(_save(plt, fig, os.path.join(out_dir, f"{preset}_{fig_id}.png")))
        steps = [o for o in outcomes
                 if o.spec.preset == preset and o.load_step is not None and o.result is not None]
        if steps:
            fig = _load_step_figure(plt, steps, preset, controllers)
            paths.append(_save(plt, fig, os.path.join(out_dir, f"{preset}_fig9.png")))
    return paths


def _save(plt: Any, fig: Any, path: str) -> str:
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _tracking_figure(plt: Any, idx: dict[tuple[str, str, str], RunOutcome], preset: str,
                     scen: list[Any], fig_id: str, title: str, controllers: Sequence[str]
                     ) -> Any:
    """Figs. 5-8: per frequency, tracking (left) and the tracking errors (right)."""
    fig, axes = plt.subplots(len(scen), 2, figsize=(12, 2.8 * len(scen)), squeeze=False)
    for row, sc in enumerate(scen):
        ax_t, ax_e = axes[row]
        ref_drawn = False
        notes = []
        for ctrl in controllers:
            o = idx.get((preset, sc.name, ctrl))
            if o is None or o.result is None:
                continue
            r = o.result
            if not ref_drawn:
                ax_t.plot(r.t, r.y_ref, color=_COLORS["ref"], lw=0.8, label="reference")
                ref_drawn = True
            label = ctrl.upper() + (" (DIVERGED)" if r.diverged else "")
            ax_t.plot(r.t, r.y, color=_color(ctrl, controllers), lw=0.6, label=label)
            ax_e.plot(r.t, r.e, color=_color(ctrl, controllers), lw=0.5, label=label)
            notes.append(f"{ctrl.upper()} RMSE {_fmt(o.metrics.get('rmse'), 2)}")
        ax_e.axvline(sc.t_settle, color="0.6", ls="--", lw=0.8)
        ax_t.set_ylabel("angle [deg]")
        ax_e.set_ylabel("error [deg]")
        ax_t.set_title(f"{sc.frequency:g} Hz", fontsize=9)
        ax_e.set_title(", ".join(notes) + " (after the dashed line)", fontsize=9)
        ax_t.legend(fontsize=7, loc="upper right")
        ax_e.legend(fontsize=7, loc="upper right")
    for ax in axes[-1]:
        ax.set_xlabel("time [s]")
    fig.suptitle(f"{title} - simulation, preset '{preset}' (style of the paper's "
                 f"Fig. {fig_id[3:]})")
    return fig


def _load_step_figure(plt: Any, steps: list[RunOutcome], preset: str,
                      controllers: Sequence[str]) -> Any:
    """Fig. 9: tracking, error, disturbance estimate p̂ and ΔP around the load step."""
    fig, axes = plt.subplots(4, 1, figsize=(12, 10), sharex=True)
    r0 = steps[0].result
    assert r0 is not None
    axes[0].plot(r0.t, r0.y_ref, color=_COLORS["ref"], lw=0.8, label="reference")
    for o in sorted(steps, key=lambda o: controllers.index(o.spec.controller)):
        r = o.result
        assert r is not None
        c = _color(o.spec.controller, controllers)
        label = o.spec.controller.upper() + (" (DIVERGED)" if r.diverged else "")
        axes[0].plot(r.t, r.y, color=c, lw=0.6, label=label)
        axes[1].plot(r.t, r.e, color=c, lw=0.5, label=label)
        axes[2].plot(r.t, r.p_hat, color=c, lw=0.6, label=label)
        axes[3].plot(r.t, r.u, color=c, lw=0.3, label=label)
    t_step = (steps[0].load_step or {}).get("time", 0.0)
    labels = ("angle [deg]", "error [deg]", "p-hat [deg]", "dP [kPa]")
    for ax, lab in zip(axes, labels, strict=True):
        ax.axvline(t_step, color="0.4", ls="--", lw=0.8)
        ax.set_ylabel(lab)
        ax.legend(fontsize=7, loc="upper right")
    axes[-1].set_xlabel("time [s]")
    fig.suptitle(f"Sudden load at {t_step:g} s - simulation, preset '{preset}' "
                 "(style of the paper's Fig. 9)")
    return fig
