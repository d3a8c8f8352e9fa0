"""Report section: margins of the embedded controller and its run over the uncertainty box."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from cabledamp.control import embedded as em
from cabledamp.control import robustness as rb
from cabledamp.core.fileio import write_atomic
from cabledamp.core.params import Params


def _f(v: float, fmt: str = ".3g") -> str:
    return "inf" if not np.isfinite(v) else format(v, fmt)


def markdown(run: rb.BoxRun, ctrl: em.EmbeddedController, figure: str | None) -> str:
    """Margins table, case table, worst cases (figure: the report's worst-case plot)."""
    info = ctrl.info
    head = ["`cabledamp robustness` runs the whole box (`--box B.toml`, `--draws N`).", ""]
    L = [
        *(head if figure else []),
        f"Embedded controller: design {info['design']}, {info['feedback_method']}; "
        f"I/O delay {ctrl.n_delay} sample(s) at Ts = {ctrl.Ts * 1e3:g} ms.",
        "",
        "Margins (loop broken at each drive input and at the tracker; python-control "
        "`stability_margins` on the frequency response, `disk_margins` with skew 0):",
        "",
        "| break | gain margin | phase margin [deg] | delay margin [ms] | disk alpha | "
        "disk gain range | disk phase [deg] |",
        "| --- | ---: | ---: | ---: | ---: | --- | ---: |",
    ]
    for m in run.margins:
        L.append(
            f"| {m.where} | {_f(m.gain_margin)} | {_f(m.phase_margin_deg, '.1f')} | "
            f"{_f(m.delay_margin_s * 1e3)} | {m.disk_alpha:.3g} | "
            f"{m.disk_gain[0]:.3g} - {_f(m.disk_gain[1])} | {m.disk_phase_deg:.1f} |"
        )
    c = rb.CRITERIA
    n_pass = sum(o.passed for o in run.outcomes)
    L += [
        "",
        f"Box: {json.dumps(run.box.as_dict())}. Criteria on the nonlinear model: stable, "
        f"ripple of x_n at rest after a 1 N pulse <= {c['ripple_m'] * 1e6:g} um, |x_n/w| "
        f"<= {c['resonance_db']:g} dB of the beam alone at its resonance and <= "
        f"{c['band_db']:g} dB at 2, 5, 15 Hz ({rb.SINE_AMPLITUDE:g} N sines), currents "
        "below i_max, no false sensor fault. "
        f"{n_pass} of {len(run.outcomes)} cases meet all ({run.seconds:.0f} s).",
        "",
        "| case | stable | ripple [um] | resonance [dB] | worst 2-15 Hz [dB] | peak current [A] | "
        "met |",
        "| --- | --- | ---: | ---: | ---: | ---: | --- |",
    ]
    for o in run.outcomes:
        r = o.row()
        L.append(
            f"| {r['case']} | {'yes' if r['stable'] else 'no'} | {_f(r['ripple_um'])} | "  # type: ignore[arg-type]
            f"{_f(r['resonance_db'], '.1f')} | {_f(r['band_db'], '.1f')} | "  # type: ignore[arg-type]
            f"{_f(r['i_peak_A'])} | {'yes' if r['passed'] else 'NO'} |"  # type: ignore[arg-type]
        )
    failed = [o for o in run.outcomes if not o.passed]
    if failed:
        L += [
            "",
            "Cases that miss a criterion all carry dry friction: 0.015 N m at a drive is "
            f"{0.015 / 0.02:.2g} N at a 20 mm pulley, the size of the 1 N test force, so at "
            "2 Hz the drives stick over part of each cycle and the cables' stiffening is lost "
            "for that part (a physical limit of torque-mode feedback through a dry drive, "
            "not a gain choice)."
            if all(max(o.case.tau_c) > 0 for o in failed)
            else "Some cases without friction miss a criterion: see the table.",
        ]
    if figure:
        L += ["", f"![worst cases]({figure})"]
    return "\n".join(L)


def worst_figure(run: rb.BoxRun, path: Path) -> None:
    """x_n and the currents of the worst cases after the pulse."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    worst = [o for o in run.worst(2) if o.traces]
    fig, axes = plt.subplots(2, 1, figsize=(8, 5), sharex=True)
    for o in worst:
        t = o.traces["t"]
        axes[0].plot(t, o.traces["x_n"] * 1e6, lw=0.8, label=o.case.name)
        axes[1].plot(t, o.traces["i1"], lw=0.8)
        axes[1].plot(t, o.traces["i2"], lw=0.8)
    axes[0].set_ylabel("x_n - x_n,op [um]")
    axes[1].set_ylabel("currents [A]")
    axes[1].set_xlabel("t [s]")
    axes[0].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


# the report's cases: the default box's corners at its largest delay, current-loop lag and
# friction (the hardest face; the whole box: `cabledamp robustness`, bench_robustness.py)
REPORT_BOX = rb.Box(extra_delay=(1, 1), T_a=(2e-3, 2e-3), tau_c=(0.015, 0.015))


def robustness_section(params: Params, outdir: Path) -> str:
    """The section of ``cabledamp run``: margins and the box's hardest face (8 corners)."""
    ctrl = em.design_embedded_controller(params)
    run = rb.run_box(ctrl, params, REPORT_BOX)
    worst_figure(run, outdir / "robustness_worst.png")
    write_atomic(outdir / "robustness.json", json.dumps(run.summary(), indent=2, default=float))
    return markdown(run, ctrl, "robustness_worst.png")
