"""What the folder's precision changes in the rendered files: the controller's real type and
constants, and the tolerances of the C tests.

Double: the C agrees with Python to rounding (`reference_data.RTOL`, `reference_data.LOOP_RTOL`).
Single: the controller computes in ``float`` while the plant model (the simulation the tests
close the loop with) stays double, and the stated error of the single build against the double
controller bounds the tests: the currents within `SINGLE_CURRENT_BOUND` and the tip's response
|x_n/w| within `SINGLE_GAIN_BOUND_DB`, closed loop on the nonlinear model
(``tests/test_precision.py`` measures both).  The C tests hold
* one controller step to `SINGLE_CURRENT_BOUND` over the drive limit i_max (no single step may
  use up the closed loop's bound),
* the closed loop of the reference run, every column, to `SINGLE_CURRENT_BOUND` over the
  largest current of the run (the positions, which those currents drive, to the same relative
  bound: tighter than the 0.2 dB, 2.3 %, of the gain),
* "the preload" at start-up and on the bounds to `SINGLE_CURRENT_BOUND`.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from cabledamp.codegen.reference_data import LOOP_RTOL, RTOL
from cabledamp.codegen.single import PLANT_REAL
from cabledamp.codegen.sources import Sources, c_double, c_real
from cabledamp.core.params import controller_setting

SINGLE_CURRENT_BOUND = 1e-3  # A, single vs double controller, closed loop
SINGLE_GAIN_BOUND_DB = 0.2  # dB, |x_n/w| of the single vs the double controller's loop


def precision_text(precision: str) -> str:
    """One sentence for the folder's README and header."""
    if precision == "single":
        return (
            "single - the controller (controller.c, the controller part of cabledamp.c) "
            "computes in float throughout: float constants, float libm calls, casadi_real = "
            f"float; the plant model stays double ({PLANT_REAL}). Against the double "
            f"controller: currents within {SINGLE_CURRENT_BOUND:g} A and |x_n/w| within "
            f"{SINGLE_GAIN_BOUND_DB:g} dB, closed loop on the nonlinear model."
        )
    return "double - plant and controller compute in double (casadi_real = double)."


def tolerances(src: Sources, loop: np.ndarray) -> dict[str, str]:
    """The C tests' tolerances (module docstring)."""
    if src.options.precision != "single":
        return {
            "ctrl_rtol": c_double(RTOL),
            "loop_rtol": c_double(LOOP_RTOL),
            "preload_tol": "1e-9",
            "bound_tol": "1e-9",
            "loop_rtol_note": "",
            "tolerance_text": "Both are rounding: the C computes what Python computes.",
        }
    i_max = controller_setting(src.params, "i_max")
    i_largest = float(np.max(np.abs(loop[:, -2:])))
    bound = SINGLE_CURRENT_BOUND
    return {
        "ctrl_rtol": c_double(float(f"{bound / i_max:.3g}")),
        "loop_rtol": c_double(float(f"{bound / i_largest:.3g}")),
        "preload_tol": c_double(bound),
        "bound_tol": c_double(bound),
        "loop_rtol_note": f"; {bound:g} A over the run's largest current, {i_largest:.4g} A",
        "tolerance_text": (
            f"The controller computes in float: the tolerances follow from the single build's "
            f"stated error, currents within {bound:g} A of the double controller (one step: "
            f"{bound:g} A over i_max = {i_max:g} A; the closed loop: {bound:g} A over the "
            "largest current of the run, for every column)."
        ),
    }


def precision_context(src: Sources, loop: np.ndarray) -> dict[str, Any]:
    """Template values that depend on the precision."""
    precision = src.options.precision
    prefix = src.options.prefix
    ctrl = src.controller
    single = precision == "single"
    return {
        "precision": precision,
        "precision_text": precision_text(precision),
        "preal": prefix + PLANT_REAL[len("cabledamp") :] if single else "casadi_real",
        "ctrl_c_type": "float" if single else "double",
        "creal_c": f"{prefix}_real_t",
        "s0_alloc": [c_real(v, precision) for v in ctrl.s0] or [c_real(0.0, precision)],
        "u_pre": [c_real(v, precision) for v in src.controller.info.u_pre],
        "y_op": [c_real(v, precision) for v in src.controller.info.y_op],
        "ix_n_faults": ctrl.info.layout.index("n_faults"),
        **tolerances(src, loop),
    }
