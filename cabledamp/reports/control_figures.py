"""Figures of the controllers: Figs. 13 and 14, and the discrete loop against the continuous one."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from cabledamp.control import design as cd
from cabledamp.control import frequency as fr
from cabledamp.control.embedded import EmbeddedController
from cabledamp.control.frequency import FrequencyAnalysis
from cabledamp.control.sweep import SweepResult
from cabledamp.core.params import Params
from cabledamp.reports.plots import Curve, bode_figure, save_figure

BLUE, RED, YELLOW, GREEN = "#1f5fbf", "#c0392b", "#e0a800", "#2e8b57"


def figure13(fa: FrequencyAnalysis, stem: Path, extra: list[Curve] | None = None) -> list[Path]:
    """Fig. 13: position mode - beam alone, cables uncontrolled, K_place1 (PNG and SVG)."""
    d = fa.designs["K_place1"]
    curves = [
        Curve(fa.f, fa.beam, "beam alone (Eq. 30)", {"color": BLUE}),
        Curve(fa.f, fa.position_open, "cables, drives in position mode (Eq. 33)", {"color": RED}),
        Curve(
            fa.f,
            fa.controlled["K_place1"],
            f"state feedback K_place1 ({d.f_hz[0]:g} Hz, zeta {d.zeta:g}) (Eq. 34)",
            {"color": YELLOW},
        ),
    ] + (extra or [])
    fig = bode_figure(curves, "Fig. 13: x_n/w, drives in position control mode")
    return save_figure(fig, stem)


def figure14(fa: FrequencyAnalysis, stem: Path, extra: list[Curve] | None = None) -> list[Path]:
    """Fig. 14: torque mode - beam alone, cables uncontrolled, K_place2 and the experiment's."""
    d2, de = fa.designs["K_place2"], fa.designs["experiment"]
    curves = [
        Curve(fa.f, fa.beam, "beam alone (Eq. 30)", {"color": BLUE}),
        Curve(fa.f, fa.torque_open, "cables, drives in torque mode (Eq. 37)", {"color": RED}),
        Curve(
            fa.f,
            fa.controlled["K_place2"],
            f"K_place2 ({'/'.join(f'{x:g}' for x in d2.f_hz)} Hz, zeta {d2.zeta:g}) (Eq. 38)",
            {"color": YELLOW},
        ),
        Curve(
            fa.f,
            fa.controlled["experiment"],
            f"experiment ({'/'.join(f'{x:g}' for x in de.f_hz)} Hz, zeta {de.zeta:g}) (Sec. 4)",
            {"color": GREEN, "ls": "--"},
        ),
    ] + (extra or [])
    fig = bode_figure(curves, "Fig. 14: x_n/w, drives in torque control mode")
    return save_figure(fig, stem)


def sweep_curves(res: SweepResult, color: str, label: str | None = None) -> list[Curve]:
    """The estimate as dots (in the band), for overlay on a Bode diagram."""
    b = res.band
    return [
        Curve(
            res.est.f[b],
            res.est.H[b],
            label or f"simulated sweep, H1: {res.name}",
            {"color": color, "ls": "none", "marker": ".", "ms": 5},
        )
    ]


def discrete_vs_continuous_figure(
    params: Params,
    ctrl: EmbeddedController,
    des: cd.Design,
    stem: Path,
    sweeps: Sequence[SweepResult] = (),
) -> list[Path]:
    """The 1 kHz observer-based loop beside the ideal continuous state feedback, both designs."""
    f = np.unique(np.concatenate([np.geomspace(0.5, 100.0, 600), [fr.beam_resonance_hz(params)]]))
    curves = [
        Curve(f, fr.beam_frf(params, f), "beam alone", {"color": BLUE}),
        Curve(
            f,
            fr.design_frf(des, f),
            f"{des.name}: ideal continuous state feedback",
            {"color": YELLOW},
        ),
        Curve(
            f,
            fr.sampled_loop_frf(ctrl, f),
            f"{des.name}: discrete, Kalman observer, Ts = {ctrl.Ts * 1e3:g} ms (linear)",
            {"color": GREEN, "ls": "--"},
        ),
    ]
    colors = ["#7b3fa0", "#d35400", "#16a085"]
    for i, sw in enumerate(sweeps):
        curves += sweep_curves(sw, colors[i % len(colors)])
    fig = bode_figure(curves, "x_n/w: discrete observer-based loop vs continuous state feedback")
    return save_figure(fig, stem)
