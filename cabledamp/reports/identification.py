"""Verification plots of an identification, after Figs. 6-11 of the paper (PNG, Agg backend).

Per record: ``<record>_cable.png`` (Figs. 6-7: measured and simulated beam-tip position x_n
from Eq. (14) with the measured drive angles, and their difference), ``<record>_drives.png``
(Figs. 9-10: drive angles from Eq. (19) with the measured currents, and the differences) and
``<record>_spectra.png`` (Figs. 8 and 11: magnitude spectra of measured, simulated and
whole-model signals).  Drift below 0.3 Hz is removed from every trace, as in the paper.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import TYPE_CHECKING

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from cabledamp.numerics.signals import magnitude_spectrum  # noqa: E402

if TYPE_CHECKING:
    from cabledamp.identification.cable_drive import RecordCheck

SCALE = {"x_n": (1e3, "mm"), "phi1": (1.0, "rad"), "phi2": (1.0, "rad")}
LABEL = {"x_n": "beam tip x_n", "phi1": "drive 1 angle phi1", "phi2": "drive 2 angle phi2"}


def _save(fig: plt.Figure, path: Path) -> Path:
    tmp = path.with_name(f".{path.stem}.tmp.png")
    fig.savefig(tmp, dpi=110)
    plt.close(fig)
    os.replace(tmp, path)
    return path


def _trace(
    ax_sig: plt.Axes, ax_err: plt.Axes, t: np.ndarray, check: RecordCheck, name: str
) -> None:
    scale, unit = SCALE[name]
    meas, sim = check.measured[name] * scale, check.simulated[name] * scale
    ax_sig.plot(t, meas, lw=0.6, label="measured")
    ax_sig.plot(t, sim, lw=0.6, ls="--", label="simulated")
    ax_sig.set_ylabel(f"{name} [{unit}]")
    ax_sig.set_title(f"{LABEL[name]}: NRMSE {check.nrmse[name]:.3g}", fontsize=9)
    ax_sig.legend(loc="upper left", fontsize=7)
    ax_sig.grid(alpha=0.3)
    ax_err.plot(t, np.abs(meas - sim), lw=0.6, color="C3")
    ax_err.set_ylabel(f"|error| [{unit}]")
    ax_err.set_xlabel("t [s]")
    ax_err.grid(alpha=0.3)


def write_plots(
    out_dir: str | Path, verification: dict[str, RecordCheck], max_freq: float = 50.0
) -> list[Path]:
    """Write the three PNGs per record into ``out_dir``; return their paths."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths: list[Path] = []
    for key, check in verification.items():
        t = check.t
        fs = 1.0 / float(t[1] - t[0])

        fig, axes = plt.subplots(2, 1, figsize=(9, 5.5), sharex=True, height_ratios=[2, 1])
        _trace(axes[0], axes[1], t, check, "x_n")
        fig.suptitle(f"{key}: cable parameters, Eq. (14) driven by measured phi1, phi2, x")
        fig.tight_layout()
        paths.append(_save(fig, out / f"{key}_cable.png"))

        fig, axes = plt.subplots(2, 2, figsize=(11, 5.5), sharex=True, height_ratios=[2, 1])
        _trace(axes[0, 0], axes[1, 0], t, check, "phi1")
        _trace(axes[0, 1], axes[1, 1], t, check, "phi2")
        fig.suptitle(f"{key}: drive parameters, Eq. (19) driven by measured currents and x_n")
        fig.tight_layout()
        paths.append(_save(fig, out / f"{key}_drives.png"))

        fig, axes = plt.subplots(1, 3, figsize=(13, 4))
        for ax, name in zip(axes, ("x_n", "phi1", "phi2"), strict=True):
            scale, unit = SCALE[name]
            for label, sig, ls in (
                ("measured", check.measured[name], "-"),
                ("simulated (sub-model)", check.simulated[name], "--"),
                ("whole model from currents", check.simulated["full_" + name], ":"),
            ):
                f, amp = magnitude_spectrum(sig * scale, fs)
                sel = (f >= 0.3) & (f <= max_freq)
                ax.semilogy(f[sel], amp[sel], lw=0.8, ls=ls, label=label)
            ax.set_title(
                f"{LABEL[name]} (whole model NRMSE {check.nrmse['full_' + name]:.3g})",
                fontsize=9,
            )
            ax.set_xlabel("f [Hz]")
            ax.set_ylabel(f"|{name}| [{unit}]")
            ax.grid(alpha=0.3, which="both")
        axes[0].legend(fontsize=7)
        fig.suptitle(f"{key}: frequency content, measured and simulated")
        fig.tight_layout()
        paths.append(_save(fig, out / f"{key}_spectra.png"))
    return paths
