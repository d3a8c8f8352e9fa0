"""Report section: margins of the embedded controller and its run over the uncertainty box."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from cabledamp.control import embedded as em
from cabledamp.control import robustness as rb
from cabledamp.control.sensor_study import RestNoise
from cabledamp.core.fileio import json_text, write_atomic
from cabledamp.core.params import Params
from cabledamp.reports.sensors import noise_line


def _f(v: float, fmt: str = ".3g") -> str:
    return "inf" if not np.isfinite(v) else format(v, fmt)


def markdown(
    run: rb.BoxRun,
    ctrl: em.EmbeddedController,
    figure: str | None,
    rest: RestNoise | None = None,
) -> str:
    """Margins table, case table, worst cases (figure: the report's worst-case plot); the
    current noise at rest with the stand's sensors (``rest``: as measured in the loop)."""
    info = ctrl.info
    head = ["`cabledamp robustness` runs the whole box (`--box B.toml`, `--draws N`).", ""]
    L = [
        *(head if figure else []),
        f"Embedded controller: design {info.design}, {info.feedback_method}; "
        f"I/O delay {ctrl.n_delay} sample(s) at Ts = {ctrl.Ts * 1e3:g} ms.",
        "",
        *([noise_line(info, rest), ""] if info.current_noise else []),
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
    L += ["", *_box_text(run)]
    if figure:
        L += ["", f"![worst cases]({figure})"]
    return "\n".join(L)


def _amps(run: rb.BoxRun) -> str:
    return " and ".join(f"{a:g} N" for a in run.amplitudes)


def _box_text(run: rb.BoxRun) -> list[str]:
    """Criteria, the case table with every amplitude's reductions, the shortfalls."""
    c = rb.CRITERIA
    n = len(run.outcomes)
    counts = [sum(o.met_at(k) for o in run.outcomes) for k in range(len(run.amplitudes))]
    per_amp = "; ".join(
        f"{m} of {n} cases meet all at {a:g} N" for a, m in zip(run.amplitudes, counts, strict=True)
    )
    L = [
        f"Box: {json.dumps(run.box.as_dict())}. Criteria on the nonlinear model: stable, "
        f"ripple of x_n at rest after a 1 N pulse <= {c['ripple_m'] * 1e6:g} um, |x_n/w| "
        f"<= {c['resonance_db']:g} dB of the beam alone at its resonance and <= "
        f"{c['band_db']:g} dB at 2, 5, 15 Hz (sines of {_amps(run)}, each amplitude on its "
        "own), currents below i_max, no false sensor fault. "
        f"{per_amp} ({run.seconds:.0f} s).",
        "",
        "| case | stable | ripple [um] | "
        + " | ".join(f"resonance {a:g} N [dB] | worst 2-15 Hz {a:g} N [dB]" for a in run.amplitudes)
        + " | peak current [A] | "
        + " | ".join(f"met {a:g} N" for a in run.amplitudes)
        + " |",
        "| --- | --- | ---: | "
        + "---: | ---: | " * len(run.amplitudes)
        + "---: |"
        + " --- |" * len(run.amplitudes),
    ]
    for o in run.outcomes:
        red = " | ".join(
            f"{_f(s.resonance_db, '.1f')} | {_f(s.band_db, '.1f')} ({s.worst.f_hz:.3g} Hz)"
            for s in o.sines
        )
        met = " | ".join("yes" if o.met_at(k) else "NO" for k in range(len(o.sines)))
        L.append(
            f"| {o.case.name} | {'yes' if o.stable else 'no'} | {_f(o.ripple_m * 1e6)} | "
            f"{red} | {_f(o.i_peak)} | {met} |"
        )
    return L + _shortfall_text(run)


def _shortfall_text(run: rb.BoxRun) -> list[str]:
    """The cases that miss a criterion, per amplitude, each with its reason and numbers."""
    L: list[str] = []
    for k, a in enumerate(run.amplitudes):
        failed = [o for o in run.outcomes if not o.met_at(k)]
        if not failed:
            continue
        L += ["", f"Cases that miss a criterion at {a:g} N ({len(failed)} of {len(run.outcomes)}):"]
        L.append("")
        for o in failed:
            found = [s for s in run.shortfalls if s.case == o.case.name and s.amplitude == a]
            other = [q for q in o.failing(k) if q not in ("band_db", "resonance_db")]
            for s in found:
                L.append(f"* `{o.case.name}`: {s.reason}")
            if other:
                L.append(f"* `{o.case.name}`: misses {', '.join(other)} (see the table).")
        held = [s for s in run.shortfalls if s.amplitude == a and s.cause.startswith("friction")]
        if held:
            worst = max(held, key=lambda s: s.value_db)
            L += [
                "",
                f"At {a:g} N, {len({s.case for s in held})} case(s) miss a reduction through dry "
                f"friction; the worst is {worst.value_db:.2f} dB at {worst.f_hz:.3g} Hz "
                f"(held-drive figure {worst.held_db:.2f} dB, frictionless "
                f"{worst.frictionless_db:.2f} dB). tau_c = {worst.tau_c_Nm * 1e3:.3g} mN m is "
                f"{worst.friction_force_N:.2g} N along a cable (tau_c / r_i), "
                f"{worst.friction_force_N / a:.2g} times the tip force: a change of current "
                "reaches the cable only once the drive breaks away, and at this amplitude the "
                "drives stay held.",
            ]
    return L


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
    summary = json.loads(json.dumps(run.summary(), default=float))
    write_atomic(outdir / "robustness.json", json_text(summary))
    return markdown(run, ctrl, "robustness_worst.png")
