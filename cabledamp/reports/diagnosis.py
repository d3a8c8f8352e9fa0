"""Plots and the Markdown report of ``cabledamp diagnose`` (matplotlib, Agg backend, PNG)."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from cabledamp.core.fileio import write_atomic  # noqa: E402
from cabledamp.derivation.parameters import to_toml  # noqa: E402
from cabledamp.diagnosis.locate import spectra  # noqa: E402
from cabledamp.diagnosis.result import CandidateResult, Diagnosis  # noqa: E402


def _simulated(model: CandidateResult) -> np.ndarray:
    """The simulated outputs of a model of the diagnosis (every model it reports was fitted)."""
    assert model.fit is not None, model.name
    return model.fit.sim.y


def _shade_test(ax: plt.Axes, diag: Diagnosis) -> None:
    t = diag.data.t
    for a, b, kind in diag.data.blocks:
        if kind == "test":
            ax.axvspan(t[a], t[b - 1], color="0.92", zorder=0)


def plot_time(diag: Diagnosis, path: Path) -> None:
    """Measured and simulated x_n, and the residual before and after, over the record."""
    d = diag.data
    before = _simulated(diag.baseline)[:, 0]
    after = _simulated(diag.chosen)[:, 0]
    fig, axes = plt.subplots(3, 1, figsize=(10, 8), sharex=True)
    for ax in axes:
        _shade_test(ax, diag)
    axes[0].plot(d.t, 1e3 * d.y[:, 0], "k", lw=0.6, label="measured")
    axes[0].plot(d.t, 1e3 * before, "C0", lw=0.6, label="paper model")
    axes[0].set_ylabel("x_n [mm] (drift removed)")
    axes[0].legend(loc="upper right")
    axes[1].plot(d.t, 1e6 * (before - d.y[:, 0]), "C0", lw=0.5)
    axes[1].set_ylabel("residual before [um]")
    axes[1].set_title(f"paper model: held-out gap {diag.gap_before:.4f}")
    axes[2].plot(d.t, 1e6 * (after - d.y[:, 0]), "C2", lw=0.5)
    axes[2].set_ylim(axes[1].get_ylim())
    axes[2].set_ylabel("residual after [um]")
    label = " + ".join(diag.named) if diag.named else "no effect named"
    axes[2].set_title(f"with {label}: held-out gap {diag.gap_after:.4f}")
    axes[2].set_xlabel("t [s] (grey: held-out blocks)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_frequency(diag: Diagnosis, path: Path) -> None:
    """Residual spectrum against the input's, coherence, and the phase of measured/simulated."""
    d = diag.data
    sb = spectra(d, _simulated(diag.baseline))
    sa = spectra(d, _simulated(diag.chosen))
    band = diag.location.excited_band_hz
    f = sb["f"]
    sel = f > 0.2
    fig, axes = plt.subplots(3, 1, figsize=(10, 9), sharex=True)
    ax = axes[0]
    ax.loglog(f[sel], sb["residual_psd"][sel], "C0", lw=0.8, label="residual before")
    ax.loglog(f[sel], sa["residual_psd"][sel], "C2", lw=0.8, label="residual after")
    scale = np.max(sb["residual_psd"][sel]) / max(np.max(sb["input_psd"][sel]), 1e-300)
    ax.loglog(f[sel], scale * sb["input_psd"][sel], "0.6", lw=0.8, label="input current (scaled)")
    ax.axvspan(band[0], band[1], color="0.95", zorder=0)
    ax.set_ylabel("PSD [m^2/Hz]")
    ax.legend(loc="lower left")
    ax.set_title("residual of x_n: spectrum (shaded: excited band)")
    axes[1].semilogx(f[sel], sb["coherence"][sel], "C0", lw=0.8, label="before")
    axes[1].semilogx(f[sel], sa["coherence"][sel], "C2", lw=0.8, label="after")
    axes[1].set_ylabel("coherence residual / input")
    axes[1].set_ylim(0, 1.05)
    axes[1].legend(loc="upper left")
    inb = sel & (f >= band[0]) & (f <= band[1])
    axes[2].semilogx(f[inb], np.degrees(sb["phase"][inb]), "C0", label="before")
    axes[2].semilogx(f[inb], np.degrees(sa["phase"][inb]), "C2", label="after")
    tau = diag.location.frequency.phase_slope_delay_s
    axes[2].semilogx(
        f[inb],
        -np.degrees(2 * np.pi * f[inb] * tau),
        "k--",
        lw=0.8,
        label=f"delay {1e3 * tau:.2f} ms",
    )
    axes[2].set_ylabel("phase meas/sim x_n [deg]")
    axes[2].set_xlabel("f [Hz]")
    axes[2].legend(loc="lower left")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _threshold(value: float) -> str:
    """A threshold, or "off" where the test does not apply."""
    return f"{value:.2f}" if np.isfinite(value) else "off"


def plot_ranking(diag: Diagnosis, path: Path) -> None:
    """Candidates' held-out improvements (x_n, encoders) against their thresholds; channel
    gaps before/after."""
    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    names = [c.name for c in diag.ranking]

    def clipped(vals: list[float]) -> np.ndarray:
        return np.clip([v if np.isfinite(v) else -0.5 for v in vals], -0.5, 1.0)

    imp = clipped([c.improvement for c in diag.ranking])
    enc = clipped([c.encoder_improvement for c in diag.ranking])
    y = np.arange(len(names))
    colors = ["C2" if c.passes else ("0.6" if c.status != "ok" else "C0") for c in diag.ranking]
    axes[0].barh(y - 0.2, imp, 0.4, color=colors, label="x_n")
    axes[0].barh(y + 0.2, enc, 0.4, color=colors, alpha=0.45, hatch="//", label="encoders")
    axes[0].scatter([c.threshold for c in diag.ranking], y - 0.2, marker="|", s=150, color="k")
    thr = [v if np.isfinite(v) else np.nan for v in (c.encoder_threshold for c in diag.ranking)]
    axes[0].scatter(thr, y + 0.2, marker="|", s=150, color="k", label="thresholds")
    axes[0].set_yticks(y, names)
    axes[0].invert_yaxis()
    axes[0].set_xlabel("held-out improvement 1 - score/gap_before (clipped at -0.5)")
    axes[0].legend(loc="lower right")
    chans = ["x_n", "phi1", "phi2"]
    gb = [diag.channel_gaps.get("none", {}).get(c, np.nan) for c in chans]
    ga = [diag.channel_gaps.get("final", {}).get(c, np.nan) for c in chans]
    x = np.arange(3)
    axes[1].bar(x - 0.2, gb, 0.4, label="before", color="C0")
    axes[1].bar(x + 0.2, ga, 0.4, label="after", color="C2")
    axes[1].set_xticks(x, chans)
    axes[1].set_ylabel("held-out gap per channel")
    axes[1].legend()
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_rest(diag: Diagnosis, path: Path) -> None:
    """The final model's x_n residual spectrum against the record's noise floor, and its
    residual over time with the first round's (where an unexplained rest lives)."""
    from scipy.signal import welch

    d = diag.data
    final = _simulated(diag.final)[:, 0]
    before = _simulated(diag.baseline)[:, 0]
    nper = int(min(len(d) // 4, 4 * d.fs))
    f, pb = welch(d.y[:, 0] - before, fs=d.fs, nperseg=nper)
    _, pa = welch(d.y[:, 0] - final, fs=d.fs, nperseg=nper)
    floor = diag.noise.gap_floor * float(np.std(d.y[d.test, 0]))
    sel = f > 0.2
    fig, axes = plt.subplots(2, 1, figsize=(10, 7))
    axes[0].loglog(f[sel], pb[sel], "C0", lw=0.8, label="residual, paper model")
    axes[0].loglog(f[sel], pa[sel], "C2", lw=0.8, label="residual, final model")
    if np.isfinite(floor) and floor > 0:
        axes[0].axhline(floor**2 / (d.fs / 2), color="k", ls="--", lw=0.8, label="noise floor")
    for lo, hi in diag.rest.frequency_bands_hz if diag.rest is not None else ():
        axes[0].axvspan(lo, hi, color="C3", alpha=0.15)
    axes[0].set_xlabel("f [Hz] (red: where the rest stands above the floor)")
    axes[0].set_ylabel("PSD [m^2/Hz]")
    axes[0].legend(loc="lower left")
    axes[1].plot(d.t, 1e6 * (d.y[:, 0] - final), "C2", lw=0.5)
    axes[1].set_xlabel("t [s]")
    axes[1].set_ylabel("final residual [um]")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _fmt(v: object) -> str:
    """A table value; a ratio that is not a number (the condition never occurs) said so."""
    if isinstance(v, float):
        return f"{v:.4g}" if math.isfinite(v) else "- (condition not reached in the record)"
    return str(v)


def _summary(diag: Diagnosis) -> list[str]:
    """The record, the answer and the gaps of the models in turn."""
    band = diag.location.excited_band_hz
    named = ", ".join(f"`{e}`" for e in diag.missing_effects) or "`none`"
    return [
        "# cabledamp diagnose",
        "",
        f"Record: `{diag.source}`, {len(diag.data)} samples at "
        f"{diag.data.fs:g} Hz; excited band {band[0]:.2f}-{band[1]:.2f} Hz.",
        "",
        f"**Missing effects: {named}**"
        f" - held-out gap {diag.gap_before:.4f} before, {diag.gap_after:.4f} after; the "
        f"record's noise leaves {diag.noise.gap_floor:.4f}.",
        "",
        "| model | held-out gap |",
        "| --- | ---: |",
        *[f"| {g['model']} | {float(g['gap']):.4f} |" for g in diag.gap_sequence()],
        "",
    ]


def _baseline_section(diag: Diagnosis, figures: dict[str, str]) -> list[str]:
    """Step 1: the paper model's identified parameters."""
    lines = [
        "## 1. Baseline",
        "",
        "The paper's model, Eqs. (1)-(6), identified on the training blocks (equation error, "
        "Eqs. (14)-(23), then output error), simulated from the measured currents, cart "
        "position and tip force; the gap is RMS(sim - meas x_n) / RMS(meas x_n about its "
        "mean) on the held-out blocks (grey), drift below 0.3 Hz removed from both.",
        "",
        "| parameter | identified | std error |",
        "| --- | ---: | ---: |",
    ]
    for k, v in diag.baseline.params.items():
        if k in diag.baseline.std:
            lines.append(f"| `{k}` | {v:.5g} | {diag.baseline.std[k]:.2g} |")
    return lines + ["", f"![time]({figures['time']})", ""]


def _location_section(diag: Diagnosis, figures: dict[str, str]) -> list[str]:
    """Step 2: the clues that localize the residual."""
    loc = diag.location
    lines = ["## 2. Where they disagree", "", "| clue | value |", "| --- | ---: |"]
    clues: dict[str, dict[str, object]] = {
        "time": dataclasses.asdict(loc.time),
        "frequency": dataclasses.asdict(loc.frequency),
        "conditions": dict(loc.conditions),
    }
    for group, values in clues.items():
        for clue, value in values.items():
            if isinstance(value, dict):
                value = ", ".join(f"{a}={_fmt(b)}" for a, b in value.items())
            lines.append(f"| {group}: {clue} | {_fmt(value)} |")
    for eq, rms in loc.equation_residual_rms.items():
        scale = loc.equation_residual_scale[eq]
        lines.append(
            f"| equation {eq}: residual RMS / force scale | {rms / max(scale, 1e-30):.4g} |"
        )
    for channel, g in diag.channel_gaps.get("none", {}).items():
        lines.append(f"| channel {channel}: held-out gap | {g:.4g} |")
    return lines + ["", f"![frequency]({figures['frequency']})", ""]


def _selection_section(diag: Diagnosis, figures: dict[str, str]) -> list[str]:
    """Step 3: every round of the forward selection with its ranking."""
    lines = [
        "## 3. Which effects are missing",
        "",
        "Forward selection: each candidate refit together with the nominal parameters and the "
        "effects already added; score = held-out gap x (1 + penalty x added parameters); it "
        "passes when 1 - score/(current gap) exceeds the family's threshold (set from "
        "effect-free records), or, while the current model leaves x_n within the "
        "unexplained limit of the noise floor, when x_n's gap is not worse and the drive "
        'encoders\' gaps improve by more than the encoder threshold ("off" otherwise), and '
        "its parameters are distinguishable from absent. The best "
        "passing one is added, the rest tested again.",
        "",
    ]
    for n, st in enumerate(diag.steps, start=1):
        label = " + ".join(st.effects) or "paper model"
        lines += [
            f"Round {n}, against {label} (gap {st.gap:.4f}): added `{st.added or 'nothing'}`.",
            "",
            "| candidate | held-out gap | improvement | threshold | encoders: improvement "
            "(threshold) | verdict | parameters |",
            "| --- | ---: | ---: | ---: | ---: | --- | --- |",
        ]
        for c in st.ranking:
            own, own_std = c.own_params()
            eff = ", ".join(
                f"{a}={v:.4g}" + (f" +/- {own_std[a]:.2g}" if a in own_std else "")
                for a, v in own.items()
            )
            lines.append(
                f"| `{c.name}` | {c.gap:.4f} | {c.improvement:+.3f} | {c.threshold:.2f} | "
                f"{c.encoder_improvement:+.3f} ({_threshold(c.encoder_threshold)}) | {c.verdict} | "
                f"{eff} |"
            )
        lines.append("")
    return lines + [f"![ranking]({figures['ranking']})", ""]


def _rest_section(diag: Diagnosis, figures: dict[str, str]) -> list[str]:
    """Step 4: the noise floor and, above it, where the unexplained rest lives."""
    nz = diag.noise
    lines = [
        "## 4. What is left",
        "",
        f"Noise floor from the record itself: tracker white noise "
        f"{1e6 * nz.tracker_noise_rms_m:.2f} um RMS, the model's "
        f"response to the current sensors' noise "
        f"{1e6 * nz.response_to_current_noise_rms_m:.2f} um RMS: a gap "
        f"of {nz.gap_floor:.4f}. The named effects leave "
        f"{nz.final_gap_over_floor:.2f} times that (limit "
        f"{nz.ratio_limit:.1f}).",
        "",
    ]
    if diag.rest is not None:
        r = diag.rest
        bands = ", ".join(f"{a:.1f}-{b:.1f} Hz" for a, b in r.frequency_bands_hz)
        cond = ", ".join(f"{a} ({_fmt(b)})" for a, b in r.conditions.items()) or "none stands out"
        lines += [
            f"**Unexplained rest**: it lives in the **{r.equation}** equation; frequencies "
            f"{bands or '-'}; operating conditions: {cond}.",
            "",
            f"![rest]({figures['rest']})",
            "",
        ]
    return lines


def _beyond_section(diag: Diagnosis) -> list[str]:
    """Step 5 (with an unexplained rest only): the proposed terms and withdrawn effects."""
    if diag.rest is None:
        return []
    lines = [
        "## 5. Beyond the list: proposed terms",
        "",
        "Sparse regression (greedy orthogonal matching pursuit on a library of functions "
        "of the measured states and currents) of each equation's residual, confirmed by "
        "refitting the whole model with the term on the training blocks and scoring it "
        "on the held-out blocks like a named effect; on the measurement side a gain "
        "error and a quadratic term of the recorded x_n (the output map), confirmed the "
        "same way.",
        "",
    ]
    terms = [t for t in diag.discovered if not t.failed]
    if terms:
        lines += ["| equation | term | held-out gap | in the parameter file |"]
        lines += ["| --- | --- | ---: | --- |"]
        for t in terms:
            lines.append(
                f"| {t.equation} | `{t.expression}` | {t.gap_after:.4f} | "
                f"{'yes' if t.in_parameter_file else 'no'} |"
            )
    else:
        lines += ["No library term passed the held-out test."]
    for w in diag.withdrawn:
        lines += [
            "",
            f"With the term in the model, `{w.effect}` was tested again against the model "
            f"without it: held-out gap {w.gap_with:.4f} with it, "
            f"{w.gap_without:.4f} without (improvement "
            f"{w.improvement:+.3f}, threshold {w.threshold:.2f}); it "
            "stood in for the term and is withdrawn.",
        ]
    return lines + [""]


def _extended_section(diag: Diagnosis) -> list[str]:
    """Step 6: the nominal parameters' shift and the extended model's parameter file."""
    lines = ["## 6. The extended model", ""]
    if diag.named:
        lines += ["Shift of the nominal parameters when the effects are added:", ""]
        lines += ["| parameter | relative shift |", "| --- | ---: |"]
        lines += [f"| `{k}` | {v:+.3%} |" for k, v in diag.nominal_shift().items()]
    else:
        lines += ["No named effect passed; the parameter file is the paper model."]
    return lines + ["", "```toml", to_toml(diag.parameters).rstrip(), "```", ""]


def report_markdown(diag: Diagnosis, figures: dict[str, str]) -> str:
    """The report: the workflow's steps, the evidence and the result."""
    lines = [
        *_summary(diag),
        *_baseline_section(diag, figures),
        *_location_section(diag, figures),
        *_selection_section(diag, figures),
        *_rest_section(diag, figures),
        *_beyond_section(diag),
        *_extended_section(diag),
    ]
    return "\n".join(lines)


def write_report(diag: Diagnosis, outdir: str | Path) -> Path:
    """Write the PNGs and report.md into outdir; returns the report's path."""
    out = Path(outdir)
    out.mkdir(parents=True, exist_ok=True)
    figures = {
        "time": "diagnose_time.png",
        "frequency": "diagnose_frequency.png",
        "ranking": "diagnose_ranking.png",
        "rest": "diagnose_rest.png",
    }
    plot_time(diag, out / figures["time"])
    plot_frequency(diag, out / figures["frequency"])
    plot_ranking(diag, out / figures["ranking"])
    plot_rest(diag, out / figures["rest"])
    path = out / "report.md"
    write_atomic(path, report_markdown(diag, figures))
    return path
