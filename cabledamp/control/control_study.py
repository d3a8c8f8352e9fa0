"""The controllers study of Sec. 3: designs, simulated sweeps, reductions and current demand.

Everything the controllers section of the ``cabledamp run`` report shows, computed once and
handed over as a `ControlStudy`: the operating point and the modes of the linear models there,
the pole-placement designs and the frequency analysis of Figs. 13, 14, the embedded discrete
controller, the simulated sweep experiments on the nonlinear model (the dotted lines of
Figs. 13, 14), the -20 dB reduction of the embedded loop and the drive current each design
demands.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import cast

import numpy as np

from cabledamp.control import design as cd
from cabledamp.control import frequency as fr
from cabledamp.control import sweep as sw
from cabledamp.control.embedded import EmbeddedController, design_embedded_controller
from cabledamp.core.params import Params

SWEEP_SECONDS = 12.0  # length of each simulated sweep (0.5-20 Hz)
SWEEP_AMPLITUDE = 2.0  # N
WIDE_BAND_HZ = (0.5, 200.0)  # band of the wide current-demand peak


@dataclass(frozen=True)
class LinearizationModes:
    """Modes (f_hz, zeta) of the position- and torque-mode models at one operating point."""

    label: str
    position: list[dict[str, float]]
    torque: list[dict[str, float]]


@dataclass(frozen=True)
class ControlStudy:
    """The results behind the controllers section of the report."""

    op: cd.OperatingPoint  # the preloaded operating point the designs use
    linearizations: tuple[LinearizationModes, ...]  # preloaded, then unloaded (origin)
    preload_change: float  # largest change of an A entry by the preload, relative to max |A|
    analysis: fr.FrequencyAnalysis  # designs, responses and reductions (Figs. 13, 14)
    achieved: dict[str, list[dict[str, float]]]  # achieved closed-loop modes per design
    eigen_cond: dict[str, float]  # cond(V) of the closed-loop eigenvectors, balanced
    controller: EmbeddedController
    embedded_reduction: dict  # the -20 dB claim for the sampled embedded loop
    sweeps: dict[str, sw.SweepResult]  # K_place1, K_place2, experiment, embedded
    costs: dict[str, dict]  # current demand over 0.5-20 Hz per design
    costs_wide: dict[str, dict]  # current demand over WIDE_BAND_HZ per design
    sweep_seconds: float
    sweep_amplitude: float

    @property
    def designs(self) -> dict[str, cd.Design]:
        """The pole-placement designs by name."""
        return self.analysis.designs


def _linearizations(
    params: Params, op: cd.OperatingPoint
) -> tuple[tuple[LinearizationModes, ...], float]:
    """Modes of the models linearized preloaded and unloaded, and the preload's change of A."""
    lin_pre = cd.torque_mode(params, op)
    lin_0 = cd.torque_mode(params, cd.operating_point(params, 0.0))
    modes = tuple(
        LinearizationModes(
            label,
            cd.modal(np.linalg.eigvals(cd.position_mode(lin).A)),
            cd.modal(np.linalg.eigvals(lin.A)),
        )
        for label, lin in (("preloaded", lin_pre), ("unloaded (origin)", lin_0))
    )
    dA = np.abs(lin_pre.A - lin_0.A).max() / np.abs(lin_0.A).max()
    return modes, float(dA)


def _sweeps(
    params: Params,
    designs: dict[str, cd.Design],
    ctrl: EmbeddedController,
    seconds: float,
    amplitude: float,
) -> dict[str, sw.SweepResult]:
    """The simulated sweep experiments on the nonlinear model, one per loop."""
    return {
        "K_place1": sw.simulated_sweep(params, designs["K_place1"], seconds, amplitude),
        "K_place2": sw.simulated_sweep(params, designs["K_place2"], seconds, amplitude),
        "experiment": sw.simulated_sweep(params, designs["experiment"], seconds, amplitude, seed=1),
        "embedded": sw.simulated_sweep(params, ctrl, seconds, amplitude, seed=2),
    }


def control_study(
    params: Params,
    sweep_seconds: float = SWEEP_SECONDS,
    sweep_amplitude: float = SWEEP_AMPLITUDE,
) -> ControlStudy:
    """Design the controllers of Sec. 3 and run the sweeps and reductions the report shows."""
    op = cd.operating_point(params)
    modes, dA = _linearizations(params, op)
    fa = fr.analyse(params, op=op)
    designs = fa.designs
    ctrl = design_embedded_controller(params)
    return ControlStudy(
        op=op,
        linearizations=modes,
        preload_change=dA,
        analysis=fa,
        achieved={n: cd.modal(d.placement.achieved) for n, d in designs.items()},
        eigen_cond={
            n: cast(float, fr.eigenstructure(d)["cond_V_balanced"]) for n, d in designs.items()
        },
        controller=ctrl,
        embedded_reduction=fr.reduction(params, lambda f: fr.sampled_loop_frf(ctrl, f)),
        sweeps=_sweeps(params, designs, ctrl, sweep_seconds, sweep_amplitude),
        costs={n: fr.cost(params, d) for n, d in designs.items()},
        costs_wide={n: fr.cost(params, d, WIDE_BAND_HZ) for n, d in designs.items()},
        sweep_seconds=sweep_seconds,
        sweep_amplitude=sweep_amplitude,
    )
