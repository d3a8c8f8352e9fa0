"""Software in the loop: the plant FMU and the controller FMU in an FMPy master loop at Ts.

    python examples/sil_controller_plant.py [--duration 0.5] [--io-delay 1] [--out DIR]

Exports the FMUs of the bundled parameter set (``cabledamp export-fmu``, ``--controller``,
``--closed-loop``), connects the plant's outputs x_n, phi1, phi2 (and the cart position x) to the
controller's inputs and the controller's currents i1, i2 to the plant, and runs both with one
communication step of Ts each: one controller sample per step, the plant integrating over it
with the current held.  A tip force w (held over each step) excites the loop.

The order of the two ``doStep`` calls decides the I/O delay:

* ``io_delay=1`` (the default, what the design assumes, as a PLC task runs it): both FMUs step
  from the same instant (Jacobi); the current the controller computes from the sample y_k
  reaches the plant one step later, over [t_{k+1}, t_{k+2}]; before the first arrives the
  drives carry the preload (the controller's start output).  This is the loop of
  `cabledamp.control.closed_loop.simulate_embedded` (default ``io_delay``, the design's) and of
  the closed-loop FMU (its controller step holds the command on its way, ``io_delay.*``); the
  SIL reproduces both.
* ``io_delay=0`` (Gauss-Seidel: the controller first, its output to the plant in the same step):
  the current acts at once, over [t_k, t_{k+1}]: `simulate_embedded` with ``io_delay=0``; the
  closed-loop FMU, one sample later, differs (by ~5e-2 of the range of x_n).

It prints the largest differences of x_n and of the currents against the closed-loop FMU and
against the Python loop of the same delay.
"""

from __future__ import annotations

import argparse
import math
import tempfile
from pathlib import Path

import numpy as np

from cabledamp.codegen.fmu_instance import FmuInstance

MEASURED = ("x_n", "phi1", "phi2")  # plant outputs the controller measures (then the cart x)
PLANT_STATES = ("x_n", "phi1", "phi2", "xd_n", "phid1", "phid2")


def tip_force(t: np.ndarray, Ts: float) -> np.ndarray:
    """The tip force [N], held over each sample: a preload and a 20 Hz sine."""
    tk = np.floor(np.asarray(t, float) / Ts + 1e-9) * Ts
    return 1.0 + 2.0 * np.sin(2 * np.pi * 20.0 * tk)


Slave = FmuInstance  # the FMU instances the loop steps (cabledamp's own wrapper of FMPy)


def run_sil(
    plant: str | Path,
    controller: str | Path,
    x0: dict[str, float],
    n_steps: int,
    Ts: float,
    io_delay: int = 1,
) -> dict[str, np.ndarray]:
    """The master loop: n_steps steps of Ts.  Rows k: the plant's outputs at t_k and the
    currents it receives over [t_k, t_{k+1}]."""
    if io_delay not in (0, 1):
        raise ValueError("io_delay is 0 (Gauss-Seidel) or 1 (Jacobi)")
    with tempfile.TemporaryDirectory(prefix="sil-") as tmp:
        p = Slave(plant, Path(tmp) / "plant", start=x0)
        c = Slave(controller, Path(tmp) / "controller")
        t = np.arange(n_steps) * Ts
        w = tip_force(t, Ts)
        rows, u_rows, flags = [], [], []
        for k in range(n_steps):
            y = p.get(*MEASURED)
            c.set({**dict(zip(MEASURED, y, strict=True)), "x": 0.0})
            if io_delay == 0:  # the controller's sample of y_k drives the plant at once
                c.fmu.doStep(currentCommunicationPoint=t[k], communicationStepSize=Ts)
            u = c.get("i1", "i2")  # io_delay 1: computed from y_{k-1} (the preload at first)
            p.set({"i1": u[0], "i2": u[1], "x": 0.0, "xd": 0.0, "w": float(w[k])})
            if io_delay == 1:
                c.fmu.doStep(currentCommunicationPoint=t[k], communicationStepSize=Ts)
            p.fmu.doStep(currentCommunicationPoint=t[k], communicationStepSize=Ts)
            flags.append(c.fmu.getInteger([c.vr["fault_flag"]])[0])
            rows.append(y)
            u_rows.append(u)
        p.close()
        c.close()
    y_arr, u_arr = np.array(rows), np.array(u_rows)
    return {
        "t": t,
        "x_n": y_arr[:, 0],
        "i1": u_arr[:, 0],
        "i2": u_arr[:, 1],
        "flag": np.array(flags),
    }


def run_closed_loop(loop: str | Path, n_steps: int, Ts: float) -> dict[str, np.ndarray]:
    """The closed-loop FMU with the same tip force, in steps of Ts (same rows as `run_sil`; its
    currents over [t_k, t_{k+1}] are the controller's command of the sample before)."""
    with tempfile.TemporaryDirectory(prefix="sil-") as tmp:
        f = Slave(loop, Path(tmp) / "loop")
        t = np.arange(n_steps) * Ts
        w = tip_force(t, Ts)
        rows = []
        for k in range(n_steps):
            f.set({"w": float(w[k]), "x": 0.0, "xd": 0.0})
            rows.append(f.get("x_n", "i1", "i2"))  # the currents of the sample at t_k
            f.fmu.doStep(currentCommunicationPoint=t[k], communicationStepSize=Ts)
        f.close()
    a = np.array(rows)
    return {"t": t, "x_n": a[:, 0], "i1": a[:, 1], "i2": a[:, 2]}


def python_loop(params: dict, n_steps: int, io_delay: int, h_max: float) -> dict[str, np.ndarray]:
    """`simulate_embedded` with the same tip force, RK4 substeps as the plant FMU's."""
    from cabledamp.control.closed_loop import simulate_embedded
    from cabledamp.control.embedded import design_embedded_controller

    ctrl = design_embedded_controller(params)
    substeps = math.ceil(ctrl.Ts / h_max - 1e-9)
    res = simulate_embedded(  # one sample more: its last row of currents repeats the one before
        params,
        ctrl,
        n_steps + 1,
        lambda t: tip_force(t, ctrl.Ts),
        substeps=substeps,
        io_delay=io_delay,
    )
    n = slice(0, n_steps)
    return {"t": res.t[n], "x_n": res.x_n[n], "i1": res.u[n, 0], "i2": res.u[n, 1]}


def differences(a: dict[str, np.ndarray], b: dict[str, np.ndarray]) -> dict[str, float]:
    """Largest differences of x_n (over the range of x_n) and of the currents [A]."""
    span = float(np.ptp(b["x_n"]))
    out = {"x_n_rel": float(np.max(np.abs(a["x_n"] - b["x_n"]))) / span}
    for name in ("i1", "i2"):
        out[name] = float(np.max(np.abs(a[name] - b[name])))
    return out


def start_state(params: dict) -> dict[str, float]:
    """The plant at rest under the preload currents: where the closed-loop FMU starts."""
    from cabledamp.control.embedded import design_embedded_controller
    from cabledamp.derivation.effects import build_model
    from cabledamp.numerics.simulate import equilibrium

    model = build_model(params)
    u_pre = np.asarray(design_embedded_controller(params).info.u_pre, float)
    x0 = equilibrium(model, params, u_pre, np.zeros(3))
    return {str(z): float(v) for z, v in zip(model.states, x0, strict=True)}


def compare(
    params: dict, fmus: dict[str, Path], duration: float, io_delay: int
) -> dict[str, dict[str, float]]:
    """The SIL run against the closed-loop FMU and against the Python loop of the same delay."""
    from cabledamp.codegen.fmu import DEFAULT_CS_MAX_STEP
    from cabledamp.control.embedded import design_embedded_controller

    Ts = float(design_embedded_controller(params).Ts)
    n = int(round(duration / Ts))
    sil = run_sil(fmus["plant"], fmus["controller"], start_state(params), n, Ts, io_delay)
    loop = run_closed_loop(fmus["closed_loop"], n, Ts)
    ref = python_loop(params, n, io_delay, DEFAULT_CS_MAX_STEP)
    return {
        "closed_loop_fmu": differences(sil, loop),
        "python_loop": differences(sil, ref),
        "response": {"x_n_range": float(np.ptp(loop["x_n"])), "faults": int(np.sum(sil["flag"]))},
    }


def export_all(params: dict, out: Path) -> dict[str, Path]:
    """Plant, controller and closed-loop FMUs of a parameter set into ``out``."""
    from cabledamp.codegen.fmu import export_fmu

    out.mkdir(parents=True, exist_ok=True)
    return {
        "plant": export_fmu(params, out / "plant.fmu").path,
        "controller": export_fmu(params, out / "controller.fmu", controller=True).path,
        "closed_loop": export_fmu(params, out / "closed_loop.fmu", closed_loop=True).path,
    }


def main(argv: list[str] | None = None) -> dict[str, dict[str, float]]:
    """Export, run and print the differences."""
    from cabledamp import api

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=0.5, help="simulated time [s]")
    ap.add_argument("--io-delay", type=int, default=1, choices=(0, 1))
    ap.add_argument("--out", type=Path, default=None, help="folder for the FMUs (default: temp)")
    args = ap.parse_args(argv)
    params = api.load_params()
    with tempfile.TemporaryDirectory(prefix="sil-fmus-") as tmp:
        fmus = export_all(params, args.out or Path(tmp))
        result = compare(params, fmus, args.duration, args.io_delay)
    print(f"SIL (plant FMU + controller FMU), io_delay = {args.io_delay}, {args.duration:g} s:")
    labels = {
        "closed_loop_fmu": "the closed-loop FMU (the design's delay)",
        "python_loop": f"simulate_embedded (io_delay={args.io_delay})",
    }
    for name, label in labels.items():
        d = result[name]
        print(
            f"  vs {label}: max |dx_n| / range(x_n) = {d['x_n_rel']:.3g}, "
            f"max |di1| = {d['i1']:.3g} A, max |di2| = {d['i2']:.3g} A"
        )
    return result


if __name__ == "__main__":
    main()
