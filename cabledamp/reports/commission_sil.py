"""Software in the loop for the commissioning: the plant FMU of the corrected model and the
controller FMU, connected by an FMPy master loop at T_s (Sec. 4's loop, Jacobi: the current
computed from y_k reaches the plant one step later, the I/O delay of one sample the design
assumes), a sine tip force at the criteria's frequencies."""

from __future__ import annotations

import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from cabledamp.codegen.fmu_instance import FmuInstance
from cabledamp.control.embedded import EmbeddedController
from cabledamp.core.params import Params

MEASURED = ("x_n", "phi1", "phi2")


@dataclass(frozen=True)
class SilResult:
    """The SIL loop's reductions beside the prediction's."""

    f_hz: list[float]
    reduction_db: list[float]
    predicted_db: list[float]
    plant_fmu: str
    controller_fmu: str
    seconds: float

    @property
    def largest_difference_db(self) -> float:
        """The largest |SIL - prediction| over the frequencies."""
        return float(
            max(abs(a - b) for a, b in zip(self.reduction_db, self.predicted_db, strict=True))
        )


def _x_n(
    plant: Path, controller: Path, x0: dict[str, float], n: int, Ts: float, w: np.ndarray
) -> np.ndarray:
    """x_n at the samples of the master loop (w held over each step)."""
    with tempfile.TemporaryDirectory(prefix="sil-") as tmp:
        p = FmuInstance(plant, Path(tmp) / "plant", start=x0)
        c = FmuInstance(controller, Path(tmp) / "controller")
        out = np.empty(n)
        for k in range(n):
            y = p.get(*MEASURED)
            c.set({**dict(zip(MEASURED, y, strict=True)), "x": 0.0})
            u = c.get("i1", "i2")  # computed from y_{k-1}: the preload at first
            p.set({"i1": u[0], "i2": u[1], "x": 0.0, "xd": 0.0, "w": float(w[k])})
            c.fmu.doStep(currentCommunicationPoint=k * Ts, communicationStepSize=Ts)
            p.fmu.doStep(currentCommunicationPoint=k * Ts, communicationStepSize=Ts)
            out[k] = y[0]
        p.close()
        c.close()
    return out


def run_sil(
    params: Params,
    ctrl: EmbeddedController,
    out: Path,
    f_hz: list[float],
    predicted_db: list[float],
    amplitude: float,
) -> SilResult:
    """Export both FMUs into ``out`` and run the loop at each frequency of ``f_hz``."""
    from cabledamp.codegen.fmu_package import export_fmu
    from cabledamp.control.closed_loop import sine_response
    from cabledamp.control.frequency import beam_frf
    from cabledamp.derivation.effects import build_model
    from cabledamp.numerics.simulate import equilibrium
    from cabledamp.reports.commission import FIT_S, SETTLE_S

    t0 = time.perf_counter()
    plant, controller = out / "plant.fmu", out / "controller.fmu"
    export_fmu(params, plant)
    export_fmu(params, controller, controller=True)
    model = build_model(params)
    u_pre = np.asarray(ctrl.u_pre, float)
    x0v = equilibrium(model, params, u_pre, np.zeros(3))
    x0 = {str(z): float(v) for z, v in zip(model.states, x0v, strict=True)}
    Ts = float(ctrl.Ts)
    red = []
    for f in f_hz:
        n = int(round((SETTLE_S + max(FIT_S, 2.0 / f)) / Ts))
        t = np.arange(n) * Ts
        xn = _x_n(plant, controller, x0, n, Ts, amplitude * np.sin(2 * np.pi * f * t))
        amp = abs(sine_response(t, xn, f, SETTLE_S)) / amplitude
        beam = abs(beam_frf(params, np.array([f]))[0])
        red.append(float(20 * np.log10(beam / amp)))
    return SilResult(
        list(f_hz), red, list(predicted_db), str(plant), str(controller), time.perf_counter() - t0
    )
