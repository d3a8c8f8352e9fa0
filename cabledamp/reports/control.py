"""The controllers section of the ``cabledamp run`` report (Markdown plus PNG/SVG figures)."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from cabledamp.control import control_study as cs
from cabledamp.control import sweep as sw
from cabledamp.core.fileio import json_text, write_atomic
from cabledamp.core.params import Params
from cabledamp.reports import control_figures as cf
from cabledamp.reports.plots import save_figure, traces_figure

SWEEP_SECONDS = cs.SWEEP_SECONDS  # length of each simulated sweep (0.5-20 Hz)
SWEEP_AMPLITUDE = cs.SWEEP_AMPLITUDE  # N


def _fmt_modes(modes: list[dict[str, float]]) -> str:
    return ", ".join(f"{m['f_hz']:.2f} Hz / {m['zeta']:.3f}" for m in modes)


def _matrix(K: np.ndarray) -> str:
    rows = ["[" + ", ".join(f"{v: .4g}" for v in row) + "]" for row in np.atleast_2d(K)]
    return "[" + "; ".join(rows) + "]"


def _sweep_row(r: sw.SweepResult) -> str:
    e, tol = r.errors(), r.tolerance()
    return (
        f"| {r.name} | {r.est.f[r.band][0]:.2f}-{r.est.f[r.band][-1]:.2f} | "
        f"{r.est.coherence[r.band].min():.4f} | {np.median(r.est.rel_std[r.band]):.4f} | "
        f"{e.max():.4f} | {(e / tol).max():.2f} | {'yes' if r.agrees() else 'NO'} |"
    )


def _reduction_row(name: str, r: dict) -> str:
    return (
        f"| {name} | {r['worst_db']:.2f} | {r['f_worst_hz']:.3g} Hz | "
        f"{r['at_resonance_db']:.2f} | {'met' if r['meets_20db_band'] else 'not met'} |"
    )


def _figures(params: Params, study: cs.ControlStudy, outdir: Path) -> None:
    """Figs. 13, 14 with the simulated sweeps overlaid, discrete vs continuous, sweep traces."""
    fa, ctrl, sweeps = study.analysis, study.controller, study.sweeps
    cf.figure13(fa, outdir / "fig13_position_mode", cf.sweep_curves(sweeps["K_place1"], "k"))
    cf.figure14(fa, outdir / "fig14_torque_mode", cf.sweep_curves(sweeps["K_place2"], "k"))
    cf.discrete_vs_continuous_figure(
        params,
        ctrl,
        study.designs["experiment"],
        outdir / "discrete_vs_continuous",
        [sweeps["experiment"], sweeps["embedded"]],
    )
    run = sweeps["embedded"].run
    fig = traces_figure(
        run.t,
        [
            ("w [N]", [(run.w, "", {"color": "0.3"})]),
            ("x_n [mm]", [(1e3 * run.x_n, "", {"color": cf.BLUE})]),
            (
                "current [A]",
                [(run.u[:, 0], "i1", {"color": cf.RED}), (run.u[:, 1], "i2", {"color": cf.GREEN})],
            ),
            (
                "cable tension [N]",
                [
                    (run.forces[:, 0], "F_1", {"color": cf.RED}),
                    (run.forces[:, 1], "F_2", {"color": cf.GREEN}),
                ],
            ),
        ],
        f"Embedded loop at Ts = {ctrl.Ts * 1e3:g} ms, sweep 0.5-20 Hz, "
        f"{study.sweep_amplitude:g} N (nonlinear model)",
    )
    save_figure(fig, outdir / "embedded_sweep_traces", svg=False)


def _operating_point_lines(study: cs.ControlStudy) -> list[str]:
    op = study.op
    L = [
        "### Operating point",
        "",
        f"Preload F_pre = {op.F_pre:g} N in both cables: i1_pre = {op.u[0]:.4g} A, "
        f"i2_pre = {op.u[1]:.4g} A; rest state of Eqs. (1)-(6) x_n = {op.x[0]:.3g} m, "
        f"phi1 = {op.x[1]:.4g} rad, phi2 = {op.x[2]:.4g} rad. The designs use the Jacobians "
        "of the model value there (torque mode: 6 states, currents in; position mode: the x_n "
        "row, drive angles in).",
        "",
        "| linearized at | position mode | torque mode |",
        "| --- | --- | --- |",
    ]
    for lin in study.linearizations:
        L.append(f"| {lin.label} | {_fmt_modes(lin.position)} | {_fmt_modes(lin.torque)} |")
    dA = study.preload_change
    return [*L, "", f"Largest change of an A entry by the preload: {dA:.2g} of max |A|.", ""]


def _design_lines(study: cs.ControlStudy) -> list[str]:
    designs = study.designs
    L = [
        "### State-feedback designs (pole placement, YT [46])",
        "",
        "| design | mode | requested | achieved f / zeta | worst pole error | |K| |",
        "| --- | --- | --- | --- | ---: | ---: |",
    ]
    for n, d in designs.items():
        L.append(
            f"| {n} ({d.where}) | {d.mode} | {'/'.join(f'{f:g}' for f in d.f_hz)} Hz, "
            f"zeta {d.zeta:g} | {_fmt_modes(study.achieved[n])} | "
            f"{d.placement.rel_error:.1e} | {np.linalg.norm(d.K, 2):.4g} |"
        )
    L += ["", "Traps met and handled:", ""]
    for n, d in designs.items():
        for trap in d.placement.traps:
            L.append(f"- **{n}** - {trap}")
    L += ["", "Gains (u = u_op - K (z - z_op)):", ""]
    for n, d in designs.items():
        names = ", ".join(d.state_names)
        unit = "rad" if d.mode == "position" else "A"
        L.append(f"- {n}: K = {_matrix(d.K)} ({unit} per [{names}])")
    L.append("")
    L += ["Closed-loop eigenstructure (eigenvectors normalized in balanced coordinates):", ""]
    L += [f"- {n}: cond(V) = {c:.3g}" for n, c in study.eigen_cond.items()]
    L.append("")
    return L


def _frequency_lines(study: cs.ControlStudy) -> list[str]:
    fa, ctrl = study.analysis, study.controller
    L = [
        "### Frequency responses x_n/w (Figs. 13, 14)",
        "",
        "![Fig. 13](fig13_position_mode.png)",
        "",
        "![Fig. 14](fig14_torque_mode.png)",
        "",
        "Black dots: H1 estimate from the simulated sweep on the nonlinear model "
        f"({study.sweep_seconds:g} s, 0.5-20 Hz, {study.sweep_amplitude:g} N, tracker noise "
        f"{sw.SIGMA_XN * 1e6:g} um).",
        "",
        "The -20 dB claim (reduction against the beam alone, linear models):",
        "",
        "| loop | worst over 0.5-15 Hz [dB] | at | at the beam's resonance [dB] | "
        "claim (>= 20 dB over the band) |",
        "| --- | ---: | ---: | ---: | --- |",
    ]
    L += [_reduction_row(f"{n} (uncontrolled)", r) for n, r in fa.open_reductions.items()]
    L += [_reduction_row(n, r) for n, r in fa.reductions.items()]
    label = f"embedded ({ctrl.info.design}, {ctrl.Ts * 1e3:g} ms)"
    return [*L, _reduction_row(label, study.embedded_reduction), ""]


def _embedded_lines(study: cs.ControlStudy) -> list[str]:
    ctrl = study.controller
    info, lim = ctrl.info, ctrl.limits
    L = [
        "### The embedded controller",
        "",
        f"Discrete at Ts = {ctrl.Ts * 1e3:g} ms, measuring y = [x_n, phi1, phi2, x]; "
        f"{info.observer}; state feedback from the {info.design} design, "
        f"{info.feedback_method}. Internal state: {', '.join(ctrl.s_names)}.",
        "",
        f"- feedback poles (continuous equivalent): {_fmt_modes(info.feedback_modes)}",
        f"- observer poles (continuous equivalent): {_fmt_modes(info.observer_modes)}",
        f"- noise model: {', '.join(f'{k} = {v:g}' for k, v in info.noise.items())}",
        f"- K_d = {_matrix(ctrl.linear.K_d)}",
        f"- limits: commanded tension >= F_min = {lim['F_min']:g} N (i1 >= "
        f"{lim['i1_floor']:.3g} A, i2 <= {lim['i2_ceiling']:.3g} A), |i| <= i_max = "
        f"{lim['i_max']:g} A",
        "",
        "![discrete vs continuous](discrete_vs_continuous.png)",
        "",
        "![embedded sweep](embedded_sweep_traces.png)",
        "",
        "Simulated sweeps against the linear responses (tolerance per bin: 4 sigma_rel of H1 "
        "from the coherence, plus 1 % for the finite sweep rate and segment leakage):",
        "",
        "| loop | band [Hz] | min coherence | median sigma_rel | max rel. error | "
        "max error / tolerance | agrees |",
        "| --- | --- | ---: | ---: | ---: | ---: | --- |",
    ]
    return [*L, *(_sweep_row(r) for r in study.sweeps.values()), ""]


def _cost_lines(study: cs.ControlStudy) -> list[str]:
    L = [
        "### What it costs: drive current",
        "",
        "Linear current demand per newton of sinusoidal tip force (peak over the band), and "
        "the force amplitude at which a drive reaches i_max or the commanded tension reaches "
        "the floor F_min (position mode: the current the drives need to follow the angles):",
        "",
        "| design | peak di1/w, di2/w over 0.5-20 Hz [A/N] | force at i_max [N] | "
        "force at tension floor [N] | peak over 0.5-200 Hz [A/N] (at) |",
        "| --- | --- | ---: | ---: | --- |",
    ]
    for n, c in study.costs.items():
        cw = study.costs_wide[n]
        L.append(
            f"| {n} | {c['peak_A_per_N'][0]:.3g}, {c['peak_A_per_N'][1]:.3g} | "
            f"{c['force_at_i_max_N']:.3g} | {c['force_at_tension_floor_N']:.3g} | "
            f"{cw['peak_A_per_N'][0]:.3g}, {cw['peak_A_per_N'][1]:.3g} "
            f"({cw['f_peak_hz'][0]:.3g}, {cw['f_peak_hz'][1]:.3g} Hz) |"
        )
    L += [
        "",
        f"In the simulated sweeps (nonlinear model, {study.sweep_amplitude:g} N):",
        "",
        "| loop | max i1 [A] | min i2 [A] | min cable tension [N] |",
        "| --- | ---: | ---: | ---: |",
    ]
    for n, r in study.sweeps.items():
        if n == "K_place1":
            L.append(f"| {r.name} | - | - | {r.run.forces.min():.2f} |")
            continue
        L.append(
            f"| {r.name} | {np.nanmax(r.run.u[:, 0]):.3f} | {np.nanmin(r.run.u[:, 1]):.3f} | "
            f"{r.run.forces.min():.2f} |"
        )
    return L


def _summary(study: cs.ControlStudy) -> dict[str, object]:
    """The section's numbers for control.json."""
    op, fa, info = study.op, study.analysis, study.controller.info
    return {
        "operating_point": {"x": op.x, "u": op.u, "F_pre": op.F_pre},
        "designs": {
            n: {
                "mode": d.mode,
                "K": d.K,
                "requested_f_hz": d.f_hz,
                "zeta": d.zeta,
                "achieved": study.achieved[n],
                "pole_error": d.placement.rel_error,
                "traps": d.placement.traps,
            }
            for n, d in study.designs.items()
        },
        "reductions": fa.reductions,
        "open_reductions": fa.open_reductions,
        "embedded_reduction": study.embedded_reduction,
        "embedded": {
            k: getattr(info, k)
            for k in ("Ts", "design", "K_d", "feedback_modes", "observer_modes", "noise")
        },
        "sweeps": {
            n: {"agrees": r.agrees(), "max_error": float(r.errors().max())}
            for n, r in study.sweeps.items()
        },
        "cost": dict(study.costs),
    }


def control_section(params: Params, outdir: Path) -> str:
    """Controllers, poles, traps, Bode plots, simulated sweeps, discrete loop, current demand.

    The numbers come from `cabledamp.control.control_study.control_study` (Sec. 3, Figs. 13,
    14); this writes its figures and control.json into outdir and returns the Markdown.
    """
    t0 = time.perf_counter()
    outdir = Path(outdir)
    outdir.mkdir(parents=True, exist_ok=True)
    study = cs.control_study(params, SWEEP_SECONDS, SWEEP_AMPLITUDE)
    _figures(params, study, outdir)
    L = [
        *_operating_point_lines(study),
        *_design_lines(study),
        *_frequency_lines(study),
        *_embedded_lines(study),
        *_cost_lines(study),
    ]
    L += ["", f"Section computed in {time.perf_counter() - t0:.1f} s.", ""]
    write_atomic(outdir / "control.json", json_text(_summary(study)))
    return "\n".join(L)
