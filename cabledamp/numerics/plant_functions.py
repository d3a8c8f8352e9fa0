"""The plant functions of the generated C, translated from the model value `build_model(params)`.

* ``cabledamp_plant_ode(x, u, d, p) -> xdot``: Eqs. (1)-(6), exact geometry (3)-(5), with every
  effect the parameter set switches on (`numerics.casadi_functions.plant_ode`, reused), as one
  body: the fastest form for a single evaluation.
* ``cabledamp_plant_step(x, u, d, p) -> x_next``: one fixed step of T_s seconds, classical RK4 with
  ``substeps`` sub-steps, inputs held over the step (`numerics.casadi_functions.rk4_step` with
  T_s built in), built on `parametric_split`: the parameter-only part of the right-hand side
  once per call, then one call of the remaining stage function per RK4 stage (its common
  subexpressions merged), so the
  step holds the right-hand side once instead of inlining it 4 x ``substeps`` times.  Its
  values are bit for bit those of the RK4 with the stages inlined.
* ``cabledamp_plant_linearization(x, u, d, p) -> (A, B, E)``: the Jacobians of the right-hand
  side with respect to x, u and d at an operating point (Eq. (26)), densified so that every entry
  is stored (column-major, CasADi's convention).
* ``cabledamp_plant_output(x, p) -> y``: the measured outputs [x_n as recorded, phi1, phi2],
  the output map of the model value (`numerics.casadi_functions.plant_output`: the identity
  unless the parameter set holds terms of the x_n measurement; a measurement delay is not in it).

Sizes: x has ``len(model.states)`` entries (6 for the paper's model, then the states effects add),
u = [i_1, i_2], d = [x, xd, w], p = ``model.params`` (the parameter file's 19 base
keys in the order of its table, then the effect keys in
`cabledamp.derivation.effects.EFFECT_KEYS` order).
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca

from cabledamp.core.params import RK4_SUBSTEPS
from cabledamp.derivation.model import Model
from cabledamp.numerics.casadi_functions import (
    linearization,
    parametric_split,
    plant_ode,
    plant_output,
    rk4_step,
)

ODE_NAME = "cabledamp_plant_ode"
STEP_NAME = "cabledamp_plant_step"
LIN_NAME = "cabledamp_plant_linearization"
OUTPUT_NAME = "cabledamp_plant_output"


@dataclass(frozen=True)
class PlantFunctions:
    """The four CasADi functions of ``plant.c`` and the step settings they were built with."""

    ode: ca.Function
    step: ca.Function
    linearization: ca.Function
    output: ca.Function
    Ts: float
    substeps: int

    def as_list(self) -> list[ca.Function]:
        """In the order they are emitted into ``plant.c``."""
        return [self.ode, self.step, self.linearization, self.output]


def plant_step(
    ode: ca.Function,
    Ts: float,
    substeps: int,
    name: str = STEP_NAME,
    split: tuple[ca.Function, ca.Function] | None = None,
) -> ca.Function:
    """x_next = RK4 over T_s (``substeps`` sub-steps) of ``ode``, inputs held, T_s built in."""
    if not Ts > 0.0:
        raise ValueError(f"the plant step needs T_s > 0, got {Ts!r}")
    if int(substeps) != substeps or substeps < 1:
        raise ValueError(f"substeps must be a positive integer, got {substeps!r}")
    split = split or parametric_split(ode)
    return rk4_step(ode, int(substeps), name, split=split, h=float(Ts))


def plant_functions(model: Model, Ts: float, substeps: int = RK4_SUBSTEPS) -> PlantFunctions:
    """``cabledamp_plant_ode``, ``cabledamp_plant_step``, ``cabledamp_plant_linearization`` and
    ``cabledamp_plant_output``."""
    ode = plant_ode(model, ODE_NAME)
    split = parametric_split(ode)
    return PlantFunctions(
        ode=ode,
        step=plant_step(ode, Ts, substeps, split=split),
        linearization=linearization(model, LIN_NAME),
        output=plant_output(model, OUTPUT_NAME),
        Ts=float(Ts),
        substeps=int(substeps),
    )
