"""What the FMU holds, from the model value and the parameter set: variables, functions, structure.

`fmu_spec` builds the variable list from one table (`_blocks`): a block per kind of variable,
in the order of the value references, each row naming the variable, its FMI attributes and the
wrapper's kind.  Layout of the Real variables (value reference = position, ScalarVariable
index = vr + 1):

====================  ==========================================================================
block                 variables
====================  ==========================================================================
states x              x_n, phi1, phi2 (outputs), xd_n, phid1, phid2, states of effects (local)
derivatives           der(x_n), ... (local, calculated)
currents u            i1, i2: inputs (plant) or the controller's held outputs (closed loop)
disturbances d        x, xd, w (inputs)
parameters p          the parameter file's 19 base keys, then effect keys (tunable parameters)
calculated outputs    F_1, F_2 (Eq. (2)), x_n_recorded (the output map of the x_n measurement)
cs_max_step           largest RK4 substep of fmi2DoStep (fixed parameter)
controller (closed)   controller.<state> (discrete, local), then io_delay.i1_<j>, io_delay.i2_<j>
                      (the commands of j samples before, on their way to the drives; discrete,
                      local), controller.Ts (constant)
====================  ==========================================================================

The closed loop's controller step is `with_io_delay` of the design's: the currents reach the
drives ``n_delay`` samples (the design's) after the measurement they are computed from, the
preload until the first arrives -- the loop of `cabledamp.control.closed_loop.simulate_embedded`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, NamedTuple

import casadi as ca
import numpy as np

from cabledamp.codegen.fmu_structure import model_structure
from cabledamp.codegen.fmu_types import Unknown, Variable
from cabledamp.codegen.fmu_units import parse_unit, per_second
from cabledamp.control.embedded import design_embedded_controller
from cabledamp.core.params import PARAMETER_KEYS, Key, Params, term_key
from cabledamp.derivation import symbols as s
from cabledamp.derivation.effects import STATE_INFO, build_model, param_values
from cabledamp.derivation.model import Model
from cabledamp.derivation.parameters import OPTIONAL_KEYS
from cabledamp.derivation.switches import Switch, model_switches
from cabledamp.numerics.casadi_functions import (
    linearization,
    model_symbols,
    parametric_split,
    plant_ode,
    plant_output,
    quantities,
    rk4_step,
)
from cabledamp.numerics.controller_functions import (
    ControllerFunction,
    controller_function,
    with_io_delay,
)
from cabledamp.numerics.simulate import equilibrium
from cabledamp.numerics.switching import switch_functions

PLANT_ID = "cabledamp_plant"
CLOSED_LOOP_ID = "cabledamp_closed_loop"
DEFAULT_CS_MAX_STEP = 1e-4  # s: RK4 on the stand's fastest mode (|lambda| ~ 150 1/s) to ~1e-9

# kinds of variables in the wrapper (enum cd_kind of the FMI 2.0 C file, same order)
K_STATE, K_DER, K_INPUT, K_TUNABLE, K_FIXED, K_CALC, K_DSTATE, K_CONST = range(8)

_STATE_INFO: dict[str, tuple[str, str]] = {
    "x_n": ("m", "beam-tip position (Eq. 1)"),
    "phi1": ("rad", "angle of drive 1 (Eq. 1)"),
    "phi2": ("rad", "angle of drive 2 (Eq. 1)"),
    "xd_n": ("m/s", "beam-tip velocity"),
    "phid1": ("rad/s", "angular velocity of drive 1"),
    "phid2": ("rad/s", "angular velocity of drive 2"),
    **STATE_INFO,  # the states the named effects add
}
_OUTPUT_STATES = ("x_n", "phi1", "phi2")
_INPUT_INFO: dict[str, tuple[str, str]] = {
    "i1": ("A", "drive current 1 (positive tensions cable 1)"),
    "i2": ("A", "drive current 2 (negative tensions cable 2)"),
    "x": ("m", "cart position"),
    "xd": ("m/s", "cart velocity"),
    "w": ("N", "external tip force"),
}
_KEYS = {k.name: k for k in PARAMETER_KEYS + OPTIONAL_KEYS}


def _key(name: str) -> Key:
    """The parameter-file key of a parameter of the model (discovered terms included)."""
    key = _KEYS.get(name) or term_key(name)
    if key is None:
        raise KeyError(name)
    return key


def calculated_outputs(model: Model, name: str) -> ca.Function:
    """(x, u, d, p) -> [F_1, F_2, x_n as recorded]: the cable forces of Eq. (2) and the output
    map of the x_n measurement (`Model.recorded_x_n`)."""
    x, u, d, p = model_symbols(model)
    forces = quantities(model, [s.F1, s.F2], f"{name}_forces")(x, u, d, p)
    recorded = plant_output(model, f"{name}_recorded")(x, p)[0]
    q = ca.vertcat(forces, recorded)
    return ca.Function(name, [x, u, d, p], [q], ["x", "u", "d", "p"], ["q"])


@dataclass
class FmuSpec:
    """Everything the templates need, computed from the model value and the parameter set."""

    model_identifier: str
    model_name: str
    description: str
    closed_loop: bool
    variables: list[Variable]
    offsets: dict[str, int]
    nx: int
    np_: int
    ns: int
    functions: list[ca.Function]
    fn_names: dict[str, str]
    nominals: list[float]
    outputs: list[Unknown]
    derivatives: list[Unknown]
    initial_unknowns: list[Unknown]
    ts: float | None = None
    y_vr: list[int] = field(default_factory=list)
    switches: list[Switch] = field(default_factory=list)
    params: Params = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)
    controller_only: bool = False  # the controller FMU (Co-Simulation only, no plant)
    io_delay: int = 0  # closed loop: samples from a measurement to the drives (the design's)
    c_prefix: str = "cabledamp"  # the controller FMU: the generated C's prefix (--prefix)

    def by_name(self, name: str) -> Variable:
        """The variable with this name."""
        for v in self.variables:
            if v.name == name:
                return v
        raise KeyError(name)


def _state_info(name: str) -> tuple[str | None, str]:
    unit, text = _STATE_INFO.get(name, (None, f"state {name}"))
    return unit, text


def _nominals(model: Model, params: Params, x0: np.ndarray, u0: np.ndarray) -> list[float]:
    """State scales for the host's error control (fmi2GetNominalsOfContinuousStates).

    Positions (and first-order effect states): the largest static response of the linearized
    model at (x0, u0) to 1 A in either drive or 1 N at the tip; speeds: their coordinate's
    scale times the largest eigenvalue magnitude.  1.0 where that is not defined.
    """
    nx = len(model.states)
    try:
        A, B, E = (
            np.array(M)
            for M in linearization(model)(x0, u0, np.zeros(3), param_values(model, params))
        )
        G = -np.linalg.solve(A, np.hstack([B, E[:, 2:3]]))
        dc = np.max(np.abs(G), axis=1)
        omega = float(np.max(np.abs(np.linalg.eigvals(A))))
    except np.linalg.LinAlgError:
        return [1.0] * nx
    out = [0.0] * nx
    states = list(model.states)
    for j, z in enumerate(states):
        if z in model.speeds:
            q = model.coords[list(model.speeds).index(z)]
            out[j] = float(dc[states.index(q)]) * omega
        else:
            out[j] = float(dc[j])
    return [float(f"{v:.3g}") if math.isfinite(v) and v > 0.0 else 1.0 for v in out]


def _row(
    name: str, causality: str, variability: str, initial: str | None, kind: int, **kw: Any
) -> dict[str, Any]:
    """One row of the variable table (start, unit, description, ... as keywords)."""
    kw.setdefault("start", None)
    kw.setdefault("unit", None)
    return dict(
        name=name, causality=causality, variability=variability, initial=initial, kind=kind, **kw
    )


def _input(name: str) -> dict[str, Any]:
    unit, text = _INPUT_INFO[name]
    return _row(name, "input", "continuous", None, K_INPUT, start=0.0, unit=unit, description=text)


Rows = list[dict[str, Any]]


def _state_rows(states: list[str], x0: np.ndarray, nominals: list[float]) -> Rows:
    """The states x: x_n, phi1, phi2 are outputs, the others local."""
    return [
        _row(
            n,
            "output" if n in _OUTPUT_STATES else "local",
            "continuous",
            "exact",
            K_STATE,
            start=float(x0[j]),
            unit=_state_info(n)[0],
            description=_state_info(n)[1],
            nominal=nominals[j],
        )
        for j, n in enumerate(states)
    ]


def _derivative_rows(states: list[str]) -> Rows:
    """der(z) of each state z."""
    return [
        _row(
            f"der({n})",
            "local",
            "continuous",
            "calculated",
            K_DER,
            unit=per_second(_state_info(n)[0]) if _state_info(n)[0] else None,
            description=f"time derivative of {n}",
            derivative=j + 1,
        )
        for j, n in enumerate(states)
    ]


def _current_rows(closed: bool) -> Rows:
    """i1, i2: inputs of the plant, or the controller's held outputs in the closed loop."""
    return [
        _row(
            n,
            "output",
            "discrete",
            "calculated",
            K_CALC,
            unit=_INPUT_INFO[n][0],
            description=f"{_INPUT_INFO[n][1]}: commanded by the controller, held over each sample",
        )
        if closed
        else _input(n)
        for n in ("i1", "i2")
    ]


def _parameter_rows(model: Model, params: Params) -> Rows:
    """The model's parameters as tunable parameters, in the order of model.params."""
    return [
        _row(
            key.name,
            "parameter",
            "tunable",
            "exact",
            K_TUNABLE,
            start=float(params[key.name]),
            unit=key.unit if parse_unit(key.unit) else None,
            description=key.meaning,
        )
        for key in (_key(str(sym)) for sym in model.params)
    ]


def _calculated_rows() -> Rows:
    """F_1, F_2 (Eq. (2)) and x_n as recorded."""
    forces = [
        _row(
            f"F_{j}",
            "output",
            "continuous",
            "calculated",
            K_CALC,
            unit="N",
            description=f"tension of cable {j} (Eq. 2)",
        )
        for j in (1, 2)
    ]
    recorded = _row(
        "x_n_recorded",
        "output",
        "continuous",
        "calculated",
        K_CALC,
        unit="m",
        description="x_n as the tracker records it: the output map of the parameter "
        "set (gain error, nonlinearity, offset; no delay)",
    )
    return [*forces, recorded]


def _cs_max_step_rows(cs_max_step: float) -> Rows:
    """The largest RK4 substep of fmi2DoStep."""
    return [
        _row(
            "cs_max_step",
            "parameter",
            "fixed",
            "exact",
            K_FIXED,
            start=float(cs_max_step),
            unit="s",
            description="Co-Simulation: largest RK4 substep inside fmi2DoStep",
        )
    ]


def controller_blocks(
    ctrl: Any, names: list[str], delayed: Rows | None = None
) -> list[tuple[str, Rows]]:
    """The controller's discrete states (named ``names``; the first ``len(names)`` of
    ``ctrl.s0``), the ``delayed`` commands after them, and its sample time: the closed loop's
    and the controller FMU's."""
    states = [
        _row(
            f"controller.{n}",
            "local",
            "discrete",
            "exact",
            K_DSTATE,
            start=float(ctrl.s0[j]),
            description=f"controller state {n} (updated at each sample)",
        )
        for j, n in enumerate(names)
    ]
    ts = _row(
        "controller.Ts",
        "local",
        "constant",
        "exact",
        K_CONST,
        start=float(ctrl.Ts),
        unit="s",
        description="sample time of the controller (its gains are designed for it)",
    )
    return [("s", states + list(delayed or [])), ("ts", [ts])]


def io_delay_rows(ctrl: ControllerFunction, n_states: int) -> Rows:
    """The commands on their way to the drives (`with_io_delay`'s u_way, newest first): the
    entries of ``ctrl.s0`` after the controller's ``n_states``."""
    way = ctrl.s0[n_states:]
    return [
        _row(
            f"io_delay.{name}_{j // 2 + 1}",
            "local",
            "discrete",
            "exact",
            K_DSTATE,
            start=float(v),
            unit="A",
            description=f"current {name} commanded {j // 2 + 1} sample(s) before, on its way "
            "to the drive (I/O delay; the preload until the first command arrives)",
        )
        for j, (name, v) in enumerate(zip(("i1", "i2") * (len(way) // 2), way, strict=True))
    ]


def _blocks(
    model: Model,
    params: Params,
    x0: np.ndarray,
    nominals: list[float],
    cs_max_step: float,
    ctrl: Any,
    ctrl_design: Any,
) -> list[tuple[str, Rows]]:
    """The variable table: (offset name, rows) per block, in value-reference order."""
    states = [str(z) for z in model.states]
    closed = ctrl is not None
    blocks: list[tuple[str, Rows]] = [
        ("x", _state_rows(states, x0, nominals)),
        ("dx", _derivative_rows(states)),
        ("u", _current_rows(closed)),
        ("d", [_input(n) for n in ("x", "xd", "w")]),
        ("p", _parameter_rows(model, params)),
        ("q", _calculated_rows()),
        ("hmax", _cs_max_step_rows(cs_max_step)),
    ]
    if closed:
        names = [str(z) for z in ctrl_design.s]
        blocks += controller_blocks(ctrl, names, io_delay_rows(ctrl, len(names)))
    return blocks


def _notes(model: Model, closed_loop: bool) -> list[str]:
    """What the FMU leaves out of the model value or does differently."""
    notes: list[str] = []
    if model.output_delays:
        notes.append(
            "measurement_delay: the FMU's x_n is the true tip position and x_n_recorded its "
            "output map without the record's delay tau_d (not applied)"
        )
    if closed_loop and model.recorded_x_n != s.x_n:
        notes.append(
            "x_n measurement: the FMU's controller samples the true tip position x_n; the "
            "output map is in the output x_n_recorded"
        )
    return notes


class _PlantFunctions(NamedTuple):
    """The plant's CasADi functions in the FMU and the wrapper's names for them."""

    ode: ca.Function
    forces: ca.Function
    functions: list[ca.Function]
    fn_names: dict[str, str]
    switches: list[Switch]


def _plant_functions(model: Model, prefix: str, notes: list[str]) -> _PlantFunctions:
    """Right-hand side, RK4 substep, calculated outputs and, with switches, the mode functions
    (appends the note on event indicators to notes)."""
    ode = plant_ode(model, f"{prefix}_ode")
    # one RK4 substep as calls of the split right-hand side (the same bits as inlined)
    step = rk4_step(ode, 1, f"{prefix}_rk4", split=parametric_split(ode))
    forces = calculated_outputs(model, f"{prefix}_outputs")
    functions = [ode, step, forces]
    fn_names = {"ode": ode.name(), "step": step.name(), "forces": forces.name()}
    switches = model_switches(model)
    if switches:
        ode_m, sw_fn = switch_functions(model, switches, prefix)
        functions += [ode_m, sw_fn]
        fn_names.update(ode_modes=ode_m.name(), switching=sw_fn.name())
        notes.append(
            "Model Exchange: event indicators "
            + ", ".join(sw.name for sw in switches)
            + " (sign: slip/stick modes, Filippov's equivalent friction while stuck; Max: "
            "taut/slack); Co-Simulation's RK4 evaluates sign and max as they are"
        )
    return _PlantFunctions(ode, forces, functions, fn_names, switches)


def number_variables(blocks: list[tuple[str, Rows]]) -> tuple[list[Variable], dict[str, int]]:
    """The variables numbered in block order, and the offset of each block."""
    variables: list[Variable] = []
    off: dict[str, int] = {}
    for key, rows in blocks:
        off[key] = len(variables)
        variables += [Variable(vr=len(variables) + i, **row) for i, row in enumerate(rows)]
    return variables, off


def _controller(
    params: Params, prefix: str, closed_loop: bool
) -> tuple[ControllerFunction | None, Any, np.ndarray]:
    """(controller function behind the design's I/O delay, embedded design, operating
    currents); no controller for the plant alone, whose currents are then zero."""
    if not closed_loop:
        return None, None, np.zeros(2)
    ctrl_design = design_embedded_controller(params)
    ctrl = with_io_delay(controller_function(ctrl_design, name=f"{prefix}_controller_step"))
    return ctrl, ctrl_design, np.asarray(ctrl_design.info.u_pre, float)


def _sampling(
    ctrl: ControllerFunction | None, ctrl_design: Any, variables: list[Variable]
) -> tuple[int, float | None, list[int]]:
    """(number of controller states -- the commands on their way included --, sample time,
    value references of the measurements y)."""
    if ctrl is None or ctrl_design is None:
        return 0, None, []
    y_names = list(ctrl_design.info.y_names)
    y_vr = [next(v.vr for v in variables if v.name == n) for n in y_names]
    return len(ctrl.s0), float(ctrl.Ts), y_vr


def _description(model: Model, closed_loop: bool, ts: float | None, io_delay: int) -> str:
    """The modelDescription's description attribute."""
    return (
        "Cable-damping stand (Neusser et al. 2022): nonlinear Eqs. (1)-(6) with exact geometry"
        + (f", effects: {', '.join(model.effects)}" if model.effects else "")
        + (
            f"; with the embedded discrete controller at Ts = {ts:g} s, its currents reaching "
            f"the drives {io_delay} sample(s) later"
            if closed_loop
            else "; inputs: drive currents, cart motion, tip force"
        )
    )


def fmu_spec(
    params: Params, closed_loop: bool = False, cs_max_step: float = DEFAULT_CS_MAX_STEP
) -> FmuSpec:
    """The FMU's variables, functions and ModelStructure for a parameter set."""
    model = build_model(params)
    ident = CLOSED_LOOP_ID if closed_loop else PLANT_ID
    prefix = ident if closed_loop else "cabledamp_plant"
    nx, np_ = len(model.states), len(model.params)
    notes = _notes(model, closed_loop)
    plant = _plant_functions(model, prefix, notes)
    functions, fn_names = plant.functions, plant.fn_names

    ctrl, ctrl_design, u0 = _controller(params, prefix, closed_loop)
    if ctrl is not None:
        functions.append(ctrl.step)
        fn_names["controller"] = ctrl.step.name()
    x0 = np.asarray(equilibrium(model, params, u0, np.zeros(3)), float)
    nominals = _nominals(model, params, x0, u0)
    variables, off = number_variables(
        _blocks(model, params, x0, nominals, cs_max_step, ctrl, ctrl_design)
    )
    ns, ts, y_vr = _sampling(ctrl, ctrl_design, variables)
    io_delay = int(ctrl_design.info.n_delay) if ctrl_design is not None else 0
    outputs, derivatives, initial = model_structure(
        model,
        variables,
        off,
        plant.ode,
        plant.forces,
        ctrl.step if ctrl else None,
        y_vr,
        nx,
        np_,
        ns,
    )
    return FmuSpec(
        model_identifier=ident,
        model_name="cabledamp closed loop" if closed_loop else "cabledamp plant",
        description=_description(model, closed_loop, ts, io_delay),
        closed_loop=closed_loop,
        variables=variables,
        offsets=off,
        nx=nx,
        np_=np_,
        ns=ns,
        functions=functions,
        fn_names=fn_names,
        nominals=nominals,
        outputs=outputs,
        derivatives=derivatives,
        initial_unknowns=initial,
        ts=ts,
        y_vr=y_vr,
        switches=plant.switches,
        params=dict(params),
        notes=notes,
        io_delay=io_delay,
    )
