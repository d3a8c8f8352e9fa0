"""Shared plotting helpers (matplotlib, Agg backend): Bode diagrams and time traces.

Every figure is written as PNG (and SVG where asked) atomically: to a temporary name, then
renamed, so that no half-written image is left behind.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402


@dataclass(frozen=True)
class Curve:
    """One frequency response: f [Hz], complex H, a label and matplotlib style keywords."""

    f: np.ndarray
    H: np.ndarray
    label: str
    style: dict[str, object] = field(default_factory=dict)


def db(H: np.ndarray) -> np.ndarray:
    """20 log10 |H|."""
    return 20.0 * np.log10(np.maximum(np.abs(H), 1e-300))


def phase_deg(H: np.ndarray) -> np.ndarray:
    """Unwrapped phase in degrees."""
    return np.degrees(np.unwrap(np.angle(H)))


def save_figure(fig: Figure, stem: Path, svg: bool = True) -> list[Path]:
    """Write fig as stem.png (and stem.svg) atomically; returns the paths written."""
    stem = Path(stem)
    stem.parent.mkdir(parents=True, exist_ok=True)
    out = []
    for ext in ("png", "svg") if svg else ("png",):
        target = stem.with_suffix(f".{ext}")
        tmp = target.with_name(f".{target.stem}.tmp.{ext}")
        fig.savefig(tmp, dpi=120, format=ext)
        os.replace(tmp, target)
        out.append(target)
    plt.close(fig)
    return out


def bode_figure(
    curves: Sequence[Curve],
    title: str,
    unit: str = "m/N",
    f_range: tuple[float, float] | None = None,
    marks: Sequence[tuple[float, str]] = (),
) -> Figure:
    """Bode diagram: magnitude (dB re 1 unit) over phase, log frequency axis."""
    fig, (ax_m, ax_p) = plt.subplots(2, 1, sharex=True, figsize=(8.0, 6.4))
    for c in curves:
        style = {"lw": 1.6, **c.style}
        ax_m.semilogx(c.f, db(c.H), label=c.label, **style)
        ph = phase_deg(c.H)
        # bring the phase to (-360, 0] at its first point so curves are comparable
        ph = ph - 360.0 * np.ceil(ph[0] / 360.0) if len(ph) else ph
        ax_p.semilogx(c.f, ph, **style)
    for f0, text in marks:
        for ax in (ax_m, ax_p):
            ax.axvline(f0, color="0.6", lw=0.8, ls="--")
        ax_m.annotate(text, (f0, ax_m.get_ylim()[1]), fontsize=8, va="top", ha="left")
    ax_m.set_ylabel(f"|x_n/w| [dB re 1 {unit}]")
    ax_p.set_ylabel("phase [deg]")
    ax_p.set_xlabel("frequency [Hz]")
    ax_m.set_title(title)
    for ax in (ax_m, ax_p):
        ax.grid(True, which="both", alpha=0.3)
    if f_range is not None:
        ax_p.set_xlim(*f_range)
    ax_m.legend(fontsize=8, loc="best", framealpha=0.8)
    fig.tight_layout()
    return fig


def traces_figure(
    t: np.ndarray,
    panels: Sequence[tuple[str, Sequence[tuple[np.ndarray, str, dict[str, object]]]]],
    title: str,
) -> Figure:
    """Time traces: one panel per (ylabel, [(y, label, style), ...])."""
    fig, axes = plt.subplots(len(panels), 1, sharex=True, figsize=(8.0, 2.2 * len(panels) + 0.8))
    axes = np.atleast_1d(axes)
    for ax, (ylabel, lines) in zip(axes, panels, strict=True):
        for y, label, style in lines:
            ax.plot(t, y, label=label, **{"lw": 1.0, **style})
        ax.set_ylabel(ylabel)
        ax.grid(True, alpha=0.3)
        if any(label for _, label, _ in lines):
            ax.legend(fontsize=8, loc="upper right")
    axes[-1].set_xlabel("t [s]")
    axes[0].set_title(title)
    fig.tight_layout()
    return fig
