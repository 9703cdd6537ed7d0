"""Outputs of an identification: the controller's parameter file, a Markdown report, figures.

* :func:`parameter_file_text` / :func:`write_parameter_file`: a ROS 2 parameter file that
  ``afsmc_controller`` loads with ``--params-file`` (section ``/**``, ``ros__parameters``)
  holding exactly ``model.a``, ``model.b`` (Table 1 convention, deg and kPa:
  :math:`y_k = -a_1 y_{k-1} - a_2 y_{k-2} + b_1 u_{k-1} + b_2 u_{k-2}`), ``model.dead_time``
  and ``model.lag_tau`` [s]. Refused (``ValueError``) for a result that is not ``ok``.
* :func:`report_markdown`: numbers, checks and verdict; :func:`write_figures`: data,
  simulated vs measured on the validation part, step responses (matplotlib, Agg).
* :func:`robustness_section`: the optional hook for the rig-matched law's robustness margins.

Pure Python (matplotlib imported lazily), never imports rclpy.
"""

from __future__ import annotations

import datetime as _dt
import math
import os
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from pam_control.core.arx import TABLE1_A, TABLE1_B
from pam_control.core.sysid import simulate_arx
from pam_control.identify.analysis import IdentificationResult, lag_filter

CONTROLLER_NODE = "afsmc_controller"
PARAMS_FILE = "afsmc_controller_identified.yaml"
REPORT_FILE = "report.md"
RESULT_FILE = "result.json"
FIGURES = ("data.png", "validation.png", "step.png")


def controller_parameters(result: IdentificationResult) -> dict[str, Any]:
    """``{"model.a": [...], "model.b": [...], "model.dead_time": s, "model.lag_tau": s}``.

    Raises
    ------
    ValueError
        If the result is not ``ok`` (a bad experiment must not configure a controller).
    """
    if not result.ok or result.structured is None:
        raise ValueError("identification failed, no parameters: " + "; ".join(result.problems))
    s = result.structured
    return {
        "model.a": [float(v) for v in s.a],
        "model.b": [float(v) for v in s.b],
        "model.dead_time": float(max(s.dead_time, 0.0)),
        "model.lag_tau": float(max(s.lag_tau, 0.0)),
    }


def parameter_file_text(result: IdentificationResult, source: str = "") -> str:
    """Return the YAML text of the controller's parameter file (see the module docstring)."""
    p = controller_parameters(result)
    s = result.structured
    assert s is not None
    doc = {"/**": {"ros__parameters": {"model": {
        "a": [float(f"{v:.8g}") for v in p["model.a"]],
        "b": [float(f"{v:.8g}") for v in p["model.b"]],
        "dead_time": round(p["model.dead_time"], 6) + 0.0,  # [s], 1 us resolution
        "lag_tau": round(p["model.lag_tau"], 6) + 0.0,
    }}}}
    stamp = _dt.datetime.now(_dt.timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
    header = (
        f"# {CONTROLLER_NODE} model identified by `identify` ({stamp}"
        f"{', ' + source if source else ''}).\n"
        "# Eq. 9 / Table 1 convention, model units deg and kPa:\n"
        "#   y_k = -a1 y_k-1 - a2 y_k-2 + b1 u_k-1 + b2 u_k-2, behind the regulators'\n"
        "#   dead time [s] and first-order lag [s] (pam_control.core.delay_comp's predictor).\n"
        f"# Validation (simulation) fit {s.summary.validation_fit:.1f} %; see report.md.\n"
        f"# Use: ros2 run pam_control {CONTROLLER_NODE} --ros-args --params-file <this file>\n")
    return header + yaml.safe_dump(doc, sort_keys=False, default_flow_style=None)


def write_parameter_file(result: IdentificationResult, path: str | os.PathLike[str],
                         source: str = "") -> Path:
    """Write :func:`parameter_file_text` to ``path`` (refused for a failed result)."""
    text = parameter_file_text(result, source)  # raises before anything is written
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(text)
    return out


def robustness_section(a: Any, b: Any, dead_time: float, lag_tau: float) -> str | None:
    """Return the optional robustness margins of the rig-matched law for the identified model.

    The Markdown of :func:`pam_control.core.robustness.robustness_report` (a, b [deg, kPa],
    dead time and lag [s]); ``None`` if that module cannot be imported (the report then says
    the section is not available).
    """
    try:
        from pam_control.core.robustness import robustness_report  # type: ignore[import-not-found]
    except ImportError:
        return None
    return str(robustness_report(list(a), list(b), float(dead_time), float(lag_tau)))


def _iv(iv: Any, digits: int = 5) -> str:
    return f"{iv.value:.{digits}g} [{iv.low:.{digits}g}, {iv.high:.{digits}g}]"


def _c(z: complex) -> str:
    return f"{z.real:+.4f}" if abs(z.imag) < 1e-12 else f"{z.real:+.4f}{z.imag:+.4f}j"


def report_markdown(result: IdentificationResult, *, title: str = "Identification",
                    context: dict[str, Any] | None = None, figures: bool = True) -> str:
    """Markdown report: verdict, experiment, both models, checks, the file written."""
    s = result.structured
    lines = [f"# {title}", ""]
    verdict = "**OK**: parameter file written" if result.ok else (
        "**REJECTED**: no parameter file written")
    lines += [f"Verdict: {verdict}.", ""]
    for prob in result.problems:
        lines.append(f"* problem: {prob}")
    for warn in result.warnings:
        lines.append(f"* warning: {warn}")
    lines += _experiment_lines(result, context or {})
    if result.regulator is not None:
        r = result.regulator
        lines += ["## Regulators (from their pressure sensors)", "",
                  f"dead time {1e3 * r.dead_time:.1f} ms (d = {r.dead_time_samples} samples "
                  f"+ {r.delay_fraction:.2f}), lag {1e3 * r.lag_tau:.1f} ms, gain "
                  f"{r.gain:.3f} (< 1: setpoint backlash), pressure validation fit "
                  f"{r.validation_fit:.1f} %.", ""]
    if s is not None:
        lines += _structured_lines(s)
    if result.arx is not None:
        lines += _arx_lines(result)
    if result.cross_check:
        lines += ["## Cross-checks", ""]
        lines += [f"* {k}: {v:.4g}" if isinstance(v, float) else f"* {k}: {v}"
                  for k, v in result.cross_check.items()]
        lines.append("")
    lines += ["## Robustness of the rig-matched law", ""]
    section = robustness_section(s.a, s.b, s.dead_time, s.lag_tau) if (
        s is not None and result.ok) else None
    lines += [section if section else
              "Not available (needs `pam_control.core.robustness.robustness_report`, "
              "branch `law`)." if result.ok else "No model.", ""]
    if figures:
        lines += ["## Figures", ""] + [f"![{f[:-4]}]({f})" for f in FIGURES] + [""]
    return "\n".join(lines)


def _experiment_lines(result: IdentificationResult, context: dict[str, Any]) -> list[str]:
    """Return the report's experiment table: the caller's context, then the data's numbers."""
    ds = result.dataset
    lines = ["", "## Experiment", "", "| item | value |", "|---|---|"]
    for key, value in context.items():
        lines.append(f"| {key} | {value} |")
    return lines + [
        f"| samples analysed | {ds.n} ({ds.n * (ds.t[1] - ds.t[0]) if ds.n > 1 else 0:.1f} s), "
        f"{ds.missing} missing (interpolated) |",
        f"| estimation / validation | {result.n_estimation} / {ds.n - result.n_estimation} |",
        f"| operating point | y0 = {ds.y0:.3f} deg, u0 = {ds.u0:.3f} kPa |",
        f"| output std / noise at rest | {np.std(ds.y):.3f} / {ds.noise_std:.4f} deg |",
        f"| input range | [{ds.u.min():.2f}, {ds.u.max():.2f}] kPa |",
        f"| regulator pressures | {'measured' if ds.p is not None else 'not reported'} |",
        ""]


def _structured_lines(s: Any) -> list[str]:
    """Return the report's controller-model section (Table 1 structure, dead time, lag)."""
    m = s.summary
    lines = [
        "## Controller model (Table 1 structure behind dead time and lag)", "",
        f"Validation fit (simulation) **{m.validation_fit:.1f} %** (estimation "
        f"{m.estimation_fit:.1f} %); dead time **{1e3 * s.dead_time:.2f} ms**, lag "
        f"**{1e3 * s.lag_tau:.2f} ms**.", "",
        "| parameter | fitted ±2σ | delay-free (written) | Table 1 |", "|---|---|---|---|"]
    table1 = {"a1": TABLE1_A[0], "a2": TABLE1_A[1], "b1": TABLE1_B[0], "b2": TABLE1_B[1]}
    free = {"a1": s.a[0], "a2": s.a[1], "b1": s.b[0], "b2": s.b[1]}
    b_iv = {"b1": s.b_intervals[0], "b2": s.b_intervals[1]} if s.b_intervals else {}
    for name in ("a1", "a2", "b1", "b2"):
        written = _iv(b_iv[name]) if name in b_iv else f"{free[name]:.5g}"
        lines.append(f"| {name} | {_iv(m.params[name])} | {written} | {table1[name]} |")
    z = m.zeros[0] if m.zeros else None
    lines += [
        "",
        f"* DC gain {_iv(m.dc_gain, 4)} deg/kPa (Table 1: 0.595).",
        f"* poles {', '.join(_c(p) for p in m.poles)} (|p| "
        f"{', '.join(f'{abs(p):.4f}' for p in m.poles)}).",
    ]
    if z is not None:
        lines.append(
            f"* zero of G as fitted (includes the sub-sample latency f = "
            f"{s.delay_fraction:.2f} sample): {_c(z)}, |z| in "
            f"[{m.zero_modulus[0].low:.3f}, {m.zero_modulus[0].high:.3f}], on or outside "
            f"the unit circle in {100 * m.zero_outside_probability:.0f} % of the draws; "
            f"delay-free zero -b2/b1 = {-s.b[1] / s.b[0]:+.4f}.")
    if s.continuous:
        c1, c2, c3 = s.continuous
        lines.append(f"* Eq. 8 twin: c1 = {c1:.1f} deg/(s² kPa), c2 = {c2:.3f} 1/s, "
                     f"c3 = {c3:.1f} 1/s² (ωn = {math.sqrt(max(c3, 0.0)):.1f} rad/s, "
                     f"ζ = {c2 / (2 * math.sqrt(c3)) if c3 > 0 else math.nan:.3f}).")
    lines.append("")
    return lines


def _arx_lines(result: IdentificationResult) -> list[str]:
    """Return the report's black-box ARX section: fit, parameters, zeros, residual whiteness."""
    a, ds = result.arx, result.dataset
    assert a is not None
    fit = a.fit
    lines = [
        f"## Black-box ARX({len(fit.a)}, {len(fit.b)}), nk = {fit.nk} (chosen on held-out "
        "data)", "",
        f"Validation fit {a.validation_fit:.1f} % (best of "
        f"{sum(math.isfinite(c.fit) for c in result.arx_candidates)} stable candidates: "
        f"{max(c.fit for c in result.arx_candidates):.1f} %); dead time "
        f"{1e3 * (fit.nk - 1) * (ds.t[1] - ds.t[0]):.0f} ms from nk.", "",
        "| parameter | ±2σ |", "|---|---|"]
    lines += [f"| {k} | {_iv(v)} |" for k, v in a.params.items()]
    lines += ["", f"* DC gain {_iv(a.dc_gain, 4)} deg/kPa; zeros: " + (", ".join(
        f"{_c(z)} (|z| [{iv.low:.3f}, {iv.high:.3f}])"
        for z, iv in zip(a.zeros, a.zero_modulus, strict=True)) or "none") + "."]
    for label, w in (("one-step", result.whiteness_one_step),
                     ("simulation", result.whiteness_simulation)):
        if w is not None:
            lines.append(f"* whiteness of the {label} residuals (Ljung-Box, 25 lags, 99 %): "
                         f"Q = {w.statistic:.1f} vs {w.threshold:.1f}, "
                         f"{w.outside_band}/25 lags outside ±{w.band:.3f}: "
                         f"{'white' if w.white else 'coloured'}.")
    lines.append("")
    return lines


def write_figures(result: IdentificationResult, out_dir: str | os.PathLike[str]) -> list[Path]:
    """Write data, validation and step-response figures (PNG) to ``out_dir``.

    Returns the files written (none if matplotlib is missing).
    """
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        return []
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    ds = result.dataset
    dt = float(ds.t[1] - ds.t[0]) if ds.n > 1 else 0.005
    return [_save(_data_figure(plt, result), out / FIGURES[0]),
            _save(_validation_figure(plt, result, dt), out / FIGURES[1]),
            _save(_step_figure(plt, result, dt), out / FIGURES[2])]


def _data_figure(plt: Any, result: IdentificationResult) -> Any:
    """Figure 1: output and command (and measured pressures), estimation | validation."""
    ds = result.dataset
    fig, axes = plt.subplots(2, 1, sharex=True, figsize=(9, 5))
    axes[0].plot(ds.t, ds.y, lw=0.6)
    axes[0].set_ylabel("y - y0 [deg]")
    axes[1].plot(ds.t, ds.u, lw=0.6, label="command")
    if ds.p is not None:
        axes[1].plot(ds.t, ds.p, lw=0.6, label="measured (P1-P2)/2")
        axes[1].legend(loc="upper right")
    axes[1].set_ylabel("dP - u0 [kPa]")
    axes[1].set_xlabel("t [s]")
    for ax in axes:
        ax.axvline(ds.t[min(result.n_estimation, ds.n - 1)], color="k", ls="--", lw=0.8)
    axes[0].set_title("identification data (dashed: estimation | validation)")
    return fig


def _validation_figure(plt: Any, result: IdentificationResult, dt: float) -> Any:
    """Figure 2: both models simulated from the input alone vs measured (validation part)."""
    ds, s = result.dataset, result.structured
    fig, ax = plt.subplots(figsize=(9, 4))
    sl = slice(result.n_estimation, ds.n)
    ax.plot(ds.t[sl], ds.y[sl], lw=0.8, label="measured")
    if s is not None:
        sim = simulate_arx(s.summary.fit.a, s.summary.fit.b,
                           lag_filter(ds.u, s.dead_time_samples, s.lag_tau, dt), 1)
        ax.plot(ds.t[sl], sim[sl], lw=0.8,
                label=f"controller model ({s.summary.validation_fit:.1f} %)")
    if result.arx is not None:
        f = result.arx.fit
        ax.plot(ds.t[sl], simulate_arx(f.a, f.b, ds.u, f.nk)[sl], lw=0.6, ls=":",
                label=f"ARX({len(f.a)},{len(f.b)},{f.nk}) ({result.arx.validation_fit:.1f} %)")
    ax.set_xlim(ds.t[sl][0], min(ds.t[sl][0] + 3.0, ds.t[-1]))
    ax.set_xlabel("t [s]")
    ax.set_ylabel("y - y0 [deg]")
    ax.set_title("validation: simulated from the input alone vs measured (first 3 s)")
    ax.legend(loc="upper right")
    return fig


def _step_figure(plt: Any, result: IdentificationResult, dt: float) -> Any:
    """Figure 3: unit step responses of Table 1 and of the identified model (2 s)."""
    s = result.structured
    fig, ax = plt.subplots(figsize=(9, 4))
    n = int(round(2.0 / dt))
    step = np.ones(n)
    t = np.arange(n) * dt
    ax.plot(t, simulate_arx(TABLE1_A, TABLE1_B, step, 1), lw=0.8, label="Table 1")
    if s is not None:
        ax.plot(t, simulate_arx(s.summary.fit.a, s.summary.fit.b,
                                lag_filter(step, s.dead_time_samples, s.lag_tau, dt), 1),
                lw=0.8, label="identified, with dead time and lag")
        ax.plot(t, simulate_arx(s.a, s.b, step, 1), lw=0.8, ls="--",
                label="identified, delay-free G")
    ax.set_xlabel("t [s]")
    ax.set_ylabel("y [deg] per kPa")
    ax.set_title("unit step response")
    ax.legend(loc="upper right")
    return fig


def _save(fig: Any, path: Path) -> Path:
    import matplotlib.pyplot as plt

    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def write_outputs(result: IdentificationResult, out_dir: str | os.PathLike[str], *,
                  params_path: str | os.PathLike[str] | None = None,
                  context: dict[str, Any] | None = None, source: str = "") -> dict[str, Any]:
    """Write report, figures and (only if ``result.ok``) the parameter file.

    Returns ``{"report": path, "figures": [...], "params": path or None}``. A stale
    parameter file at the target path is removed when the result is rejected, so a failed
    identification never leaves a file that looks like its output.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    target = Path(params_path) if params_path else out / PARAMS_FILE
    written: Path | None = None
    if result.ok:
        written = write_parameter_file(result, target, source)
    elif target.exists():
        target.unlink()
    figures = write_figures(result, out)
    text = report_markdown(result, title="Identification" + (f": {source}" if source else ""),
                           context=context, figures=bool(figures))
    if written is not None:
        text += f"\nParameter file: `{written}`.\n"
    report = out / REPORT_FILE
    report.write_text(text)
    return {"report": report, "figures": figures, "params": written}


def result_summary(result: IdentificationResult) -> dict[str, Any]:
    """Return the numbers of ``result`` as a JSON-able dict (``result.json``)."""
    out: dict[str, Any] = {"ok": result.ok, "problems": list(result.problems),
                           "warnings": list(result.warnings)}
    s = result.structured
    if s is not None:
        out["fitted"] = {k: v.value for k, v in s.summary.params.items()}
        out["fitted_2sigma"] = {k: [v.low, v.high] for k, v in s.summary.params.items()}
        out["a"] = list(s.a)
        out["b"] = list(s.b)
        out["dead_time"] = s.dead_time
        out["lag_tau"] = s.lag_tau
        out["validation_fit"] = s.summary.validation_fit
        out["dc_gain"] = s.summary.dc_gain.value
    if result.regulator is not None:
        r = result.regulator
        out["regulator"] = {"dead_time": r.dead_time, "lag_tau": r.lag_tau, "gain": r.gain,
                            "validation_fit": r.validation_fit}
    if result.arx is not None:
        f = result.arx.fit
        out["arx"] = {"na": len(f.a), "nb": len(f.b), "nk": f.nk,
                      "validation_fit": result.arx.validation_fit}
    out["cross_check"] = result.cross_check
    if result.ok:
        out["controller_parameters"] = controller_parameters(result)
    return out


def format_summary(summary: dict[str, Any]) -> str:
    """Return a few lines for the terminal."""
    lines = [f"identify ({summary['rig']}): {'OK' if summary['ok'] else 'REJECTED'}"]
    for p in summary.get("problems", []):
        lines.append(f"  problem: {p}")
    if "a" in summary:
        lines.append(f"  model.a {np.round(summary['a'], 5).tolist()}  model.b "
                     f"{np.round(summary['b'], 5).tolist()}")
        lines.append(f"  dead time {1e3 * summary['dead_time']:.2f} ms, lag "
                     f"{1e3 * summary['lag_tau']:.2f} ms, validation fit "
                     f"{summary['validation_fit']:.1f} %")
    lines.append(f"  report {summary.get('report')}")
    lines.append(f"  parameter file {summary.get('params_file') or '(none: rejected)'}")
    return "\n".join(lines)


def finish(experiment: Any, result: IdentificationResult | None,
           out_dir: str | os.PathLike[str], params_path: str | os.PathLike[str] | None,
           rig: str, extra: dict[str, Any] | None = None) -> int:
    """Write every output of one run and print the summary; return the exit code.

    0: parameter file written; 1: experiment aborted (envelope, Ctrl-C, sensor stopped) or
    result rejected — then no parameter file exists at the target path afterwards.
    ``experiment`` is the :class:`~pam_control.identify.design.Experiment` that ran.
    """
    import json
    import sys

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    target = Path(params_path) if params_path else out / PARAMS_FILE
    exp = experiment
    summary: dict[str, Any] = {
        "phase": exp.phase, "message": exp.message, "rig": rig,
        "amplitude_kpa": exp.amplitude, "pilot_amplitude_kpa": exp.pilot_amplitude,
        "samples": len(exp.record.t), **(extra or {})}
    if exp.phase == "aborted" or result is None:
        # an aborted experiment never writes a model, even if its data would fit
        if target.exists():
            target.unlink()
        reason = exp.message if exp.phase == "aborted" else "no excitation data recorded"
        summary.update(ok=False, problems=[reason], report=str(out / REPORT_FILE))
        (out / RESULT_FILE).write_text(json.dumps(summary, indent=2))
        (out / REPORT_FILE).write_text(
            f"# Identification: {rig}\n\nVerdict: **ABORTED**: no parameter file written."
            f"\n\n* {reason}\n")
        print(f"identify: ABORTED: {reason}", file=sys.stderr)
        return 1
    context = {"rig": rig, "excitation": f"PRBS order {exp.cfg.prbs_order}, hold "
               f"{exp.cfg.prbs_hold}, +/-{exp.amplitude:.2f} kPa (pilot "
               f"{exp.pilot_amplitude:.2f} kPa), {exp.cfg.duration:g} s",
               "envelope": f"+/-{exp.cfg.envelope:.1f} deg", "seed": exp.cfg.seed}
    if exp.restarts:
        context["restarts"] = f"{exp.restarts}: {exp.notice}"
    files = write_outputs(result, out, params_path=target, context=context, source=rig)
    summary.update(result_summary(result))
    summary["report"] = str(files["report"])
    summary["params_file"] = str(files["params"]) if files["params"] else None
    (out / RESULT_FILE).write_text(json.dumps(summary, indent=2))
    print(format_summary(summary))
    return 0 if result.ok else 1


__all__ = [
    "CONTROLLER_NODE",
    "PARAMS_FILE",
    "controller_parameters",
    "finish",
    "format_summary",
    "parameter_file_text",
    "result_summary",
    "report_markdown",
    "robustness_section",
    "write_figures",
    "write_outputs",
    "write_parameter_file",
]
