"""Plots and the Markdown report of ``cabledamp diagnose --controller`` (closed-loop records)."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from cabledamp.core.fileio import write_atomic  # noqa: E402
from cabledamp.diagnosis.loop_damping import MEAN_BAND_HZ, Damping  # noqa: E402
from cabledamp.diagnosis.loop_record import CHANNELS  # noqa: E402
from cabledamp.diagnosis.loop_workflow import LoopDiagnosis, Scale  # noqa: E402

UNITS = {"x_n": ("um", 1e6), "phi1": ("mrad", 1e3), "phi2": ("mrad", 1e3)}
UNITS.update({"i1": ("A", 1.0), "i2": ("A", 1.0)})
STYLES = ("k", "C0", "C2", "C3--")


def plot_frf(curves: list[Damping], path: Path) -> None:
    """|x_n/w| of the record beside the models' (Fig. 16)."""
    fig, ax = plt.subplots(figsize=(8, 4.5))
    for d, style in zip(curves, STYLES, strict=False):
        ax.semilogx(
            d.f, d.magnitude_db, style, lw=1.2 if d.label == "record" else 1.0, label=d.label
        )
    ax.axvspan(*MEAN_BAND_HZ, color="0.94", zorder=0)
    ax.set_xlabel("f [Hz] (grey: the band of the mean)")
    ax.set_ylabel("|x_n / w| [dB re 1 m/N]")
    ax.grid(True, which="both", lw=0.3)
    ax.legend(loc="lower left", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_channels(diag: LoopDiagnosis, path: Path, window_s: float = 1.0) -> None:
    """Every compared channel, record and models, over the held-out second of largest motion."""
    rec = diag.record
    n = int(window_s * rec.fs)
    idx = np.flatnonzero(rec.test)
    energy = np.convolve(rec.measured[:, 0] ** 2, np.ones(n), "same")
    centre = idx[int(np.argmax(energy[idx]))]
    sl = slice(max(0, centre - n // 2), min(len(rec), centre + n // 2))
    t = rec.t[sl]
    fig, axes = plt.subplots(len(CHANNELS), 1, figsize=(10, 10), sharex=True)
    after = " + ".join(diag.final.effects) or "nothing added"
    for j, (ax, name) in enumerate(zip(axes, CHANNELS, strict=True)):
        unit, k = UNITS[name]
        ax.plot(t, k * rec.measured[sl, j], "k", lw=0.8, label="record")
        ax.plot(t, k * diag.baseline.outputs[sl, j], "C0", lw=0.8, label="model before")
        ax.plot(t, k * diag.final.outputs[sl, j], "C2", lw=0.8, label=f"after ({after})")
        ax.set_ylabel(f"{name} [{unit}]")
    axes[0].legend(loc="upper right", fontsize=8)
    axes[-1].set_xlabel("t [s] (each channel in the compared band)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def report_markdown(diag: LoopDiagnosis, curves: list[Damping], figures: dict[str, str]) -> str:
    """The report: result, per-channel evidence, rounds, damping."""
    names = ", ".join(diag.missing_effects) or "none"
    lines = [
        f"# Closed-loop diagnosis of {diag.source}",
        "",
        f"Controller: Ts = {diag.ctrl.Ts * 1e3:g} ms, {diag.ctrl.n_delay} sample(s) of I/O delay."
        f" Missing effects: **{names}**.",
        "",
        "| channel | gap before | gap after | noise floor | score before | score after |",
        "| --- | ---: | ---: | ---: | ---: | ---: |",
    ]
    for j, c in enumerate(CHANNELS):
        lines.append(
            f"| {c} | {diag.baseline.gaps[c]:.4f} | {diag.final.gaps[c]:.4f} | "
            f"{diag.noise.gap_floor[j]:.4f} | {diag.baseline.channel_scores[c]:.2f} | "
            f"{diag.final.channel_scores[c]:.2f} |"
        )
    lines += [
        "",
        "Gap: held-out RMS(model - record) / RMS(record) in the compared band; score: the "
        "mean squared residual in units of what the record's sensor noise leaves (1 = noise).",
        "",
        "## Rounds",
        "",
        "| round | model | candidate | score | improvement | verdict |",
        "| ---: | --- | --- | ---: | ---: | --- |",
    ]
    for k, rnd in enumerate(diag.rounds, start=1):
        model = " + ".join(rnd.effects) or "paper model"
        if rnd.scale == Scale.OWN:
            model += " (candidates in their own noise models)"
        for name, score, gain, verdict in rnd.rows():
            lines.append(f"| {k} | {model} | {name} | {score} | {gain} | {verdict} |")
    lines += ["", "## Damping, |x_n/w| (Fig. 16)", "", f"![|x_n/w|]({figures['frf']})", ""]
    lines += ["| curve | peak [dB] | at [Hz] | mean 2-15 Hz [dB] |", "| --- | ---: | ---: | ---: |"]
    for d in curves:
        lines.append(f"| {d.label} | {d.peak_db:.1f} | {d.peak_hz:.2f} | {d.mean_db:.1f} |")
    lines += ["", "## Channels", "", f"![channels]({figures['channels']})", ""]
    return "\n".join(lines)


def write_loop_report(diag: LoopDiagnosis, curves: list[Damping], outdir: Path) -> Path:
    """Write the PNGs and report.md into outdir; returns the report's path."""
    outdir.mkdir(parents=True, exist_ok=True)
    figures = {"frf": "diagnose_loop_frf.png", "channels": "diagnose_loop_channels.png"}
    plot_frf(curves, outdir / figures["frf"])
    plot_channels(diag, outdir / figures["channels"])
    path = outdir / "report.md"
    write_atomic(path, report_markdown(diag, curves, figures))
    return path
