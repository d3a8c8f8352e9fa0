"""The trade-off between damping and current noise of the embedded LQG design (a figure).

For the LQR family the design searched (`cabledamp.control.quiet_design`, kept in
`ControllerInfo.tradeoff`), the reduction against the beam alone at 5 Hz, at the beam's
resonance and at 15 Hz over the current noise at rest that each design gives with the stand's
sensors, the criteria as lines and the chosen design marked.  Raising the parameter key
``damping_margin_db`` moves the choice up and to the right.
"""

from __future__ import annotations

from pathlib import Path

from cabledamp.control.quiet_design import CRITERIA_DB, CRITERIA_HZ
from cabledamp.control.sensor_study import RestNoise
from cabledamp.core.controller_info import ControllerInfo
from cabledamp.reports.plots import plt, save_figure


def tradeoff_figure(info: ControllerInfo, stem: Path) -> list[Path]:
    """stem.png (and .svg) for a searched LQG design (nothing for other designs)."""
    if not info.tradeoff:
        return []
    chosen_q_v = info.weights["q_v"] if info.weights else None
    rows = [r for r in info.tradeoff if r["q_v"] == chosen_q_v]
    fig, axes = plt.subplots(1, len(CRITERIA_HZ), figsize=(14, 3.6), sharex=True)
    std = [1e3 * float(r["std_a"]) for r in rows]
    noise = info.current_noise or {}
    here = 1e3 * max(noise.get("std_a", [float("nan")]))
    for k, ax in enumerate(axes):
        red = [float(r["reduction_db"][k]) for r in rows]
        ax.plot(std, red, "o-", ms=3, label=f"q_v = {chosen_q_v:g}, q_x varied")
        ax.axhline(CRITERIA_DB[k], color="k", lw=0.8, ls="--", label="criterion")
        if info.reduction_db:
            ax.plot([here], [info.reduction_db[k]], "r*", ms=12, label="chosen")
        ax.set_title(f"reduction at {CRITERIA_HZ[k]}")
        ax.set_xlabel("current noise at rest, std [mA]")
        ax.set_xscale("log")
        ax.grid(True, which="both", alpha=0.3)
    axes[0].set_ylabel("|x_n/w| below the beam alone [dB]")
    axes[0].legend(fontsize=8)
    fig.suptitle(
        f"embedded LQG: damping against current noise ({info.sensors}); "
        f"damping_margin_db = {info.damping_margin_db:g}",
        fontsize=9,
    )
    fig.tight_layout()
    return save_figure(fig, stem)


def noise_line(info: ControllerInfo, measured: RestNoise | None = None) -> str:
    """One sentence: the sensors, the linear current noise at rest and, when given, the
    nonlinear loop's (`sensor_study.RestNoise`)."""
    noise = info.current_noise
    if not noise:
        return ""
    std = ", ".join(f"{1e3 * v:.1f}" for v in noise["std_a"])
    step = ", ".join(f"{1e3 * v:.1f}" for v in noise["step_std_a"])
    text = (
        f"Current noise at rest with the sensors ({info.sensors}): std {std} mA, change per "
        f"sample {step} mA (std; linear loop, quantization as its uniform error)"
    )
    if measured is not None:
        m = measured
        text += (
            f"; in the nonlinear loop with rounded readings: std "
            f"{', '.join(f'{1e3 * v:.1f}' for v in m.std_a)} mA, largest step "
            f"{m.max_step_a:.3f} A, {m.faults} false faults"
        )
    return text + "."
