"""The controllers section of the ``cabledamp run`` report (Markdown plus PNG/SVG figures)."""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np

from cabledamp.control import design as cd
from cabledamp.control import frequency as fr
from cabledamp.control import sweep as sw
from cabledamp.control.embedded import design_embedded_controller
from cabledamp.core.fileio import to_plain as _plain
from cabledamp.core.fileio import write_atomic
from cabledamp.core.params import Params
from cabledamp.reports import control_figures as cf
from cabledamp.reports.plots import traces_figure

SWEEP_SECONDS = 12.0  # length of each simulated sweep (0.5-20 Hz)
SWEEP_AMPLITUDE = 2.0  # N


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


def control_section(params: Params, outdir: Path) -> str:
    """Controllers, poles, traps, Bode plots, simulated sweeps, discrete loop, current demand."""
    t0 = time.perf_counter()
    outdir = Path(outdir)
    outdir.mkdir(parents=True, exist_ok=True)
    op = cd.operating_point(params)
    op0 = cd.operating_point(params, 0.0)
    lin_pre, lin_0 = cd.torque_mode(params, op), cd.torque_mode(params, op0)
    fa = fr.analyse(params, op=op)
    designs = fa.designs
    ctrl = design_embedded_controller(params)
    info, lim = ctrl.info, ctrl.limits

    # simulated sweeps (the dotted lines), then the figures with them overlaid
    sweeps = {
        "K_place1": sw.simulated_sweep(params, designs["K_place1"], SWEEP_SECONDS, SWEEP_AMPLITUDE),
        "K_place2": sw.simulated_sweep(params, designs["K_place2"], SWEEP_SECONDS, SWEEP_AMPLITUDE),
        "experiment": sw.simulated_sweep(
            params, designs["experiment"], SWEEP_SECONDS, SWEEP_AMPLITUDE, seed=1
        ),
        "embedded": sw.simulated_sweep(params, ctrl, SWEEP_SECONDS, SWEEP_AMPLITUDE, seed=2),
    }
    cf.figure13(fa, outdir / "fig13_position_mode", cf.sweep_curves(sweeps["K_place1"], "k"))
    cf.figure14(fa, outdir / "fig14_torque_mode", cf.sweep_curves(sweeps["K_place2"], "k"))
    cf.discrete_vs_continuous_figure(
        params,
        ctrl,
        designs["experiment"],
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
        f"Embedded loop at Ts = {ctrl.Ts * 1e3:g} ms, sweep 0.5-20 Hz, {SWEEP_AMPLITUDE:g} N "
        "(nonlinear model)",
    )
    from cabledamp.reports.plots import save_figure

    save_figure(fig, outdir / "embedded_sweep_traces", svg=False)

    costs = {n: fr.cost(params, d) for n, d in designs.items()}
    costs_wide = {n: fr.cost(params, d, (0.5, 200.0)) for n, d in designs.items()}
    costs["embedded"] = None  # type: ignore[assignment]

    L: list[str] = []
    L += [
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
    for label, lin in (("preloaded", lin_pre), ("unloaded (origin)", lin_0)):
        pm = cd.position_mode(lin)
        L.append(
            f"| {label} | {_fmt_modes(cd.modal(np.linalg.eigvals(pm.A)))} | "
            f"{_fmt_modes(cd.modal(np.linalg.eigvals(lin.A)))} |"
        )
    dA = np.abs(lin_pre.A - lin_0.A).max() / np.abs(lin_0.A).max()
    L += ["", f"Largest change of an A entry by the preload: {dA:.2g} of max |A|.", ""]

    L += [
        "### State-feedback designs (pole placement, YT [46])",
        "",
        "| design | mode | requested | achieved f / zeta | worst pole error | |K| |",
        "| --- | --- | --- | --- | ---: | ---: |",
    ]
    for n, d in designs.items():
        L.append(
            f"| {n} ({d.where}) | {d.mode} | {'/'.join(f'{f:g}' for f in d.f_hz)} Hz, "
            f"zeta {d.zeta:g} | {_fmt_modes(cd.modal(d.placement.achieved))} | "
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
    for n, d in designs.items():
        es = fr.eigenstructure(d)
        L.append(f"- {n}: cond(V) = {es['cond_V_balanced']:.3g}")
    L.append("")

    L += [
        "### Frequency responses x_n/w (Figs. 13, 14)",
        "",
        "![Fig. 13](fig13_position_mode.png)",
        "",
        "![Fig. 14](fig14_torque_mode.png)",
        "",
        "Black dots: H1 estimate from the simulated sweep on the nonlinear model "
        f"({SWEEP_SECONDS:g} s, 0.5-20 Hz, {SWEEP_AMPLITUDE:g} N, tracker noise "
        f"{sw.SIGMA_XN * 1e6:g} um).",
        "",
        "The -20 dB claim (reduction against the beam alone, linear models):",
        "",
        "| loop | worst over 0.5-15 Hz [dB] | at | at the beam's resonance [dB] | "
        "claim (>= 20 dB over the band) |",
        "| --- | ---: | ---: | ---: | --- |",
    ]
    for n, r in {**{f"{k} (uncontrolled)": v for k, v in fa.open_reductions.items()}}.items():
        L.append(
            f"| {n} | {r['worst_db']:.2f} | {r['f_worst_hz']:.3g} Hz | "
            f"{r['at_resonance_db']:.2f} | {'met' if r['meets_20db_band'] else 'not met'} |"
        )
    for n, r in fa.reductions.items():
        L.append(
            f"| {n} | {r['worst_db']:.2f} | {r['f_worst_hz']:.3g} Hz | "
            f"{r['at_resonance_db']:.2f} | {'met' if r['meets_20db_band'] else 'not met'} |"
        )
    red_emb = fr.reduction(params, lambda f: fr.sampled_loop_frf(ctrl, f))
    L.append(
        f"| embedded ({info['design']}, {ctrl.Ts * 1e3:g} ms) | {red_emb['worst_db']:.2f} | "
        f"{red_emb['f_worst_hz']:.3g} Hz | {red_emb['at_resonance_db']:.2f} | "
        f"{'met' if red_emb['meets_20db_band'] else 'not met'} |"
    )
    L.append("")

    L += [
        "### The embedded controller",
        "",
        f"Discrete at Ts = {ctrl.Ts * 1e3:g} ms, measuring y = [x_n, phi1, phi2, x]; "
        f"{info['observer']}; state feedback from the {info['design']} design, "
        f"{info['feedback_method']}. Internal state: {', '.join(ctrl.s_names)}.",
        "",
        f"- feedback poles (continuous equivalent): {_fmt_modes(info['feedback_modes'])}",  # type: ignore[arg-type]
        f"- observer poles (continuous equivalent): {_fmt_modes(info['observer_modes'])}",  # type: ignore[arg-type]
        f"- noise model: {', '.join(f'{k} = {v:g}' for k, v in info['noise'].items())}",  # type: ignore[union-attr]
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
    L += [_sweep_row(r) for r in sweeps.values()]
    L.append("")

    L += [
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
    for n, c in costs.items():
        if c is None:
            continue
        cw = costs_wide[n]
        L.append(
            f"| {n} | {c['peak_A_per_N'][0]:.3g}, {c['peak_A_per_N'][1]:.3g} | "  # type: ignore[index]
            f"{c['force_at_i_max_N']:.3g} | {c['force_at_tension_floor_N']:.3g} | "
            f"{cw['peak_A_per_N'][0]:.3g}, {cw['peak_A_per_N'][1]:.3g} "  # type: ignore[index]
            f"({cw['f_peak_hz'][0]:.3g}, {cw['f_peak_hz'][1]:.3g} Hz) |"  # type: ignore[index]
        )
    L += [
        "",
        f"In the simulated sweeps (nonlinear model, {SWEEP_AMPLITUDE:g} N):",
        "",
        "| loop | max i1 [A] | min i2 [A] | min cable tension [N] |",
        "| --- | ---: | ---: | ---: |",
    ]
    for n, r in sweeps.items():
        if n == "K_place1":
            L.append(f"| {r.name} | - | - | {r.run.forces.min():.2f} |")
            continue
        L.append(
            f"| {r.name} | {np.nanmax(r.run.u[:, 0]):.3f} | {np.nanmin(r.run.u[:, 1]):.3f} | "
            f"{r.run.forces.min():.2f} |"
        )
    L += ["", f"Section computed in {time.perf_counter() - t0:.1f} s.", ""]

    summary = {
        "operating_point": {"x": op.x, "u": op.u, "F_pre": op.F_pre},
        "designs": {
            n: {
                "mode": d.mode,
                "K": d.K,
                "requested_f_hz": d.f_hz,
                "zeta": d.zeta,
                "achieved": cd.modal(d.placement.achieved),
                "pole_error": d.placement.rel_error,
                "traps": d.placement.traps,
            }
            for n, d in designs.items()
        },
        "reductions": fa.reductions,
        "open_reductions": fa.open_reductions,
        "embedded_reduction": red_emb,
        "embedded": {
            k: info[k] for k in ("Ts", "design", "K_d", "feedback_modes", "observer_modes", "noise")
        },
        "sweeps": {
            n: {"agrees": r.agrees(), "max_error": float(r.errors().max())}
            for n, r in sweeps.items()
        },
        "cost": {n: c for n, c in costs.items() if c is not None},
    }
    write_atomic(outdir / "control.json", json.dumps(_plain(summary), indent=2) + "\n")
    return "\n".join(L)
