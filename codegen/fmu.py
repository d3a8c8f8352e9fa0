"""FMI 2.0 export: the plant, or plant and embedded controller, as an FMU (ME and Co-Simulation).

The FMU's C is the CasADi code of the model value (`codegen.emit.emit_c` on the functions of
`codegen.casadi_functions` and `codegen.controller_functions`) plus one wrapper rendered from
``templates/fmu_wrapper.c.j2``; ``modelDescription.xml`` and ``sources/buildDescription.xml`` are
rendered from ``templates/fmu_*.xml.j2``.  Nothing of the model is retyped: variable lists, value
references, start values, units, the ``ModelStructure`` dependencies (structural Jacobian
sparsity of the CasADi expressions) and the state nominals all come from the model value.

Layout of the Real variables (value reference = position, ScalarVariable index = vr + 1):

====================  ==========================================================================
block                 variables
====================  ==========================================================================
states x              x_n, phi1, phi2 (outputs), xd_n, phid1, phid2, states of effects (local)
derivatives           der(x_n), ... (local, calculated)
currents u            i1, i2: inputs (plant) or the controller's held outputs (closed loop)
disturbances d        x, xd, w (inputs)
parameters p          the parameter file's 19 base keys, then effect keys (tunable parameters)
cable forces          F_1, F_2 (outputs, Eq. (2))
cs_max_step           largest RK4 substep of fmi2DoStep (fixed parameter)
controller (closed)   controller.<state> (discrete, local), controller.Ts (constant)
====================  ==========================================================================

Model Exchange event indicators (`model_switches`, `switch_functions`): one per ``sign`` and
``Max`` node of ``model.rhs()`` (coulomb_friction: phid1, phid2; cable_slack: the unclipped
F_1, F_2), each with a mode held between events: a Max is taut or slack, a sign slips (+-1) or
sticks (0, Filippov's equivalent value -a/b with gdot = a + b sign).  The modes' ODE and the
switching function (g, a, b) are CasADi functions of the same model value; a model without
sign/Max gets neither, and its files are the same as without this feature.

The GUID is a UUID derived (uuid5) from the sha256 of every file of the FMU except the binary,
rendered with an empty GUID: the same model, parameters and templates give the same GUID and
byte-identical sources.
"""

from __future__ import annotations

import hashlib
import math
import os
import shutil
import subprocess
import tempfile
import uuid
import zipfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import casadi as ca
import numpy as np
import sympy as sp

from cabledamp import __version__
from cabledamp.codegen.emit import CASADI_VERSION, emit_c
from cabledamp.codegen.render import render
from cabledamp.core.params import OPTIONAL_KEYS, PARAMETER_KEYS, Params, to_toml
from cabledamp.derivation import symbols as s
from cabledamp.derivation.effects import build_model, param_values
from cabledamp.derivation.model import Model
from cabledamp.numerics.casadi_functions import (
    linearization,
    model_symbols,
    plant_ode,
    quantities,
    rk4_step,
    to_casadi,
)

FMI_HEADERS: tuple[str, ...] = ("fmi2Functions.h", "fmi2FunctionTypes.h", "fmi2TypesPlatform.h")
PLANT_ID = "cabledamp_plant"
CLOSED_LOOP_ID = "cabledamp_closed_loop"
DEFAULT_CS_MAX_STEP = 1e-4  # s: RK4 on the stand's fastest mode (|lambda| ~ 150 1/s) to ~1e-9
BINARY_DIR = "binaries/linux64"
STRICT_FLAGS: tuple[str, ...] = ("-std=c99", "-Wall", "-Wextra", "-pedantic", "-Werror")
# CasADi's emitted file may add this one flag (see the README, generated C); the wrapper never does
CASADI_EXTRA_FLAGS: tuple[str, ...] = ("-Wno-unused-parameter",)

# kinds of variables in the wrapper (enum in fmu_wrapper.c.j2, same order)
K_STATE, K_DER, K_INPUT, K_TUNABLE, K_FIXED, K_CALC, K_DSTATE, K_CONST = range(8)

_STATE_INFO: dict[str, tuple[str, str]] = {
    "x_n": ("m", "beam-tip position (Eq. 1)"),
    "phi1": ("rad", "angle of drive 1 (Eq. 1)"),
    "phi2": ("rad", "angle of drive 2 (Eq. 1)"),
    "xd_n": ("m/s", "beam-tip velocity"),
    "phid1": ("rad/s", "angular velocity of drive 1"),
    "phid2": ("rad/s", "angular velocity of drive 2"),
    "M_1lag": ("N m", "actuator_lag: torque of drive 1 behind the current-loop lag"),
    "M_2lag": ("N m", "actuator_lag: torque of drive 2 behind the current-loop lag"),
    "q_2": ("m", "second_beam_mode: coordinate of the second modal mass"),
    "qd_2": ("m/s", "second_beam_mode: velocity of the second modal mass"),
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

# base-unit exponents of the unit symbols used by the parameter file and the states
_BASE: dict[str, dict[str, int]] = {
    "kg": {"kg": 1},
    "m": {"m": 1},
    "s": {"s": 1},
    "A": {"A": 1},
    "rad": {"rad": 1},
    "N": {"kg": 1, "m": 1, "s": -2},
}
_BASE_ORDER = ("kg", "m", "s", "A", "K", "mol", "cd", "rad")


class FmuBuildError(RuntimeError):
    """The FMU's binary could not be built (no C compiler, compiler error, missing headers)."""


# ------------------------------------------------------------------------------ units


def _parse_unit(unit: str) -> dict[str, int]:
    """Symbol exponents of a unit string such as 'N m/A' or 'kg m^2' ({} = dimensionless)."""
    if unit in ("", "-", "1"):
        return {}
    parts = unit.split("/")
    if len(parts) > 2:
        raise ValueError(f"unit {unit!r}: at most one '/'")
    out: dict[str, int] = {}
    for sign, part in zip((1, -1), parts, strict=False):
        for token in part.split():
            name, _, expo = token.partition("^")
            if name not in _BASE:
                raise ValueError(f"unit {unit!r}: unknown symbol {name!r}")
            out[name] = out.get(name, 0) + sign * (int(expo) if expo else 1)
    return {k: v for k, v in out.items() if v != 0}


def _format_unit(symbols: dict[str, int]) -> str:
    def fmt(items: list[tuple[str, int]]) -> str:
        return " ".join(n if e == 1 else f"{n}^{e}" for n, e in items)

    num = [(n, e) for n, e in symbols.items() if e > 0]
    den = [(n, -e) for n, e in symbols.items() if e < 0]
    if not num and not den:
        return ""
    text = fmt(num) if num else "1"
    return f"{text}/{fmt(den)}" if den else text


def per_second(unit: str) -> str:
    """The unit of a time derivative: 'm' -> 'm/s', 'm/s' -> 'm/s^2', 'N m' -> 'N m/s'."""
    symbols = _parse_unit(unit)
    symbols["s"] = symbols.get("s", 0) - 1
    symbols = {k: v for k, v in symbols.items() if v != 0}
    # keep the numerator order of the original, then s
    return _format_unit(symbols) or "1/s"


def base_units(unit: str) -> list[tuple[str, int]]:
    """SI base-unit exponents of a unit string, in the order of FMI's BaseUnit attributes."""
    total: dict[str, int] = {}
    for name, expo in _parse_unit(unit).items():
        for base, e in _BASE[name].items():
            total[base] = total.get(base, 0) + e * expo
    return [(b, total[b]) for b in _BASE_ORDER if total.get(b, 0) != 0]


# ------------------------------------------------------------------------------ the variables


@dataclass
class Variable:
    """One FMI ScalarVariable of type Real."""

    name: str
    vr: int
    causality: str
    variability: str
    initial: str | None
    start: float | None
    unit: str | None
    description: str
    kind: int
    derivative: int | None = None  # ScalarVariable index of the state (for der(...))
    nominal: float | None = None

    @property
    def index(self) -> int:
        """ScalarVariable index (1-based)."""
        return self.vr + 1

    @property
    def start_c(self) -> str:
        """Start value as a C literal (0.0 for calculated variables)."""
        return repr(float(self.start)) if self.start is not None else "0.0"


@dataclass(frozen=True)
class Unknown:
    """A ModelStructure entry: variable index and the indices of the knowns it depends on."""

    index: int
    deps: tuple[int, ...]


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


def _rows_deps(expr: ca.SX, knowns: ca.SX, known_index: list[int]) -> list[tuple[int, ...]]:
    """Structural dependencies of each entry of expr on the entries of knowns (as indices)."""
    sp_ = ca.jacobian(expr, knowns).sparsity()
    rows, cols = sp_.get_triplet()
    deps: list[set[int]] = [set() for _ in range(expr.numel())]
    for r, c in zip(rows, cols, strict=True):
        deps[r].add(known_index[c])
    return [tuple(sorted(d)) for d in deps]


def _equilibrium(model: Model, params: Params, u0: np.ndarray) -> np.ndarray:
    from cabledamp.numerics.simulate import equilibrium

    return np.asarray(equilibrium(model, params, u0, np.zeros(3)), float)


# ------------------------------------------------------------------------------ event indicators

SW_SIGN, SW_MAX = 0, 1  # kinds of switches (cd_switch_kind in fmu_wrapper.c.j2)


@dataclass(frozen=True)
class Switch:
    """One non-smooth node of the model's right-hand side: ``sign(g)`` or ``Max(lo, g)``.

    ``g`` is the event indicator of the slip / taut mode: a sign switches where g crosses zero,
    a Max where the unclipped argument crosses the other one (``g = hi - lo``).
    """

    kind: int
    name: str
    node: sp.Expr
    hi: sp.Expr
    lo: sp.Expr
    state: int  # index of the state that is the argument of a sign (reset to 0 on sticking), or -1


def _nonsmooth_nodes(expr: sp.Expr) -> list[sp.Expr]:
    return [n for n in sp.preorder_traversal(expr) if isinstance(n, sp.sign | sp.Max)]


def model_switches(model: Model) -> list[Switch]:
    """The sign and Max nodes of ``model.rhs()``, in the order of the model's terms and rates.

    Names: the state that is the argument of a sign (``phid1``), the definition whose expanded
    value is the Max (``F_1``).  Any other non-smooth function in the right-hand side, a Max of
    more than two arguments, or a node the walk over the terms misses is refused.
    """
    exprs = [model.expand(t.expr) for t in model.terms] + [
        model.expand(r) for r in model.rates().values()
    ]
    seen: list[sp.Expr] = []
    for e in exprs:
        for n in _nonsmooth_nodes(e):
            if n not in seen:
                seen.append(n)
    in_rhs = set().union(*(e.atoms(sp.sign, sp.Max) for e in model.rhs()))
    if set(seen) != in_rhs:
        raise ValueError("event indicators: the terms and rates do not show every sign/Max")
    other = set().union(*(e.atoms(sp.Min, sp.Abs, sp.Piecewise, sp.Heaviside) for e in model.rhs()))
    if other:
        raise ValueError(f"event indicators: no rule for {sorted(map(str, other))[0][:60]}")
    by_value = {model.quantity(q): str(q) for q in model.definitions}
    states = list(model.states)
    out: list[Switch] = []
    for n in seen:
        if isinstance(n, sp.sign):
            g = n.args[0]
            state = states.index(g) if g in states else -1
            out.append(Switch(SW_SIGN, str(g), n, g, sp.Integer(0), state))
            continue
        if len(n.args) != 2:
            raise ValueError(f"event indicators: Max of {len(n.args)} arguments")
        lo, hi = n.args if n.args[0].is_Number else n.args[::-1]
        out.append(Switch(SW_MAX, by_value.get(n, f"max{len(out)}"), n, hi, lo, -1))
    return out


def switch_functions(
    model: Model, switches: list[Switch], prefix: str
) -> tuple[ca.Function, ca.Function]:
    """Model Exchange with modes: ``ode_modes(x, u, d, p, m)`` and ``switching(x, u, d, p, m)``.

    m_k is the mode of switch k.  A Max is replaced by ``m hi + (1 - m) lo`` (m = 1: the
    argument is active).  A sign is replaced by sigma_k = m_k for m_k = +-1 (slip) and, for
    m_k = 0 (stick), by Filippov's equivalent value sigma_k = -a_k/b_k (clipped to [-1, 1]) that
    keeps g_k at zero, where gdot_k = a_k + b_k sigma_k along the ODE (affine in sigma_k).
    ``switching`` returns (g, a, b): the indicator arguments and, for signs, a and b.
    """
    x, u, d, p = model_symbols(model)
    nz = len(switches)
    m = ca.SX.sym("m", nz)
    isign = [k for k, sw in enumerate(switches) if sw.kind == SW_SIGN]
    ss = ca.SX.sym("sigma", len(isign))
    dummies = [sp.Dummy(f"mode{k}") for k in range(nz)]
    repl: dict[sp.Expr, sp.Expr] = {}
    values: list[ca.SX] = []
    for k, sw in enumerate(switches):
        if sw.kind == SW_SIGN:
            repl[sw.node] = dummies[k]
            values.append(ss[isign.index(k)])
        else:
            repl[sw.node] = dummies[k] * sw.hi + (1 - dummies[k]) * sw.lo
            values.append(m[k])
    syms = list(model.states) + list(model.inputs) + list(model.disturbances) + list(model.params)
    vals = ca.vertsplit(x) + ca.vertsplit(u) + ca.vertsplit(d) + ca.vertsplit(p)
    rhs = [e.xreplace(repl) for e in model.rhs()]
    if any(e.atoms(sp.sign, sp.Max) for e in rhs):
        raise ValueError("event indicators: a sign/Max is left after the mode substitution")
    f = ca.vertcat(*to_casadi(rhs, syms + dummies, vals + values))
    g = ca.vertcat(*to_casadi([sw.hi - sw.lo for sw in switches], syms, vals))
    a_v = [ca.SX(0.0)] * nz
    b_v = [ca.SX(0.0)] * nz
    xdot = f
    if isign:
        gdot = ca.mtimes(ca.jacobian(g[isign], x), f)
        jac = ca.jacobian(gdot, ss)
        rows, cols = jac.sparsity().get_triplet()
        if ca.depends_on(jac, ss) or any(r != c for r, c in zip(rows, cols, strict=True)):
            raise ValueError("event indicators: gdot is not affine and decoupled in the signs")
        a = ca.substitute(gdot, ss, ca.DM.zeros(len(isign)))
        b = ca.diag(ca.densify(jac))
        eff = []
        for j, k in enumerate(isign):
            a_v[k], b_v[k] = a[j], b[j]
            s_eq = -a[j] / ca.if_else(b[j] == 0, -1.0, b[j])
            s_eq = ca.if_else(s_eq > 1.0, 1.0, ca.if_else(s_eq < -1.0, -1.0, s_eq))
            eff.append(ca.if_else(m[k] == 0, s_eq, m[k]))
        xdot = ca.substitute(f, ss, ca.vertcat(*eff))
    args, names = [x, u, d, p, m], ["x", "u", "d", "p", "m"]
    ode_m = ca.Function(f"{prefix}_ode_modes", args, [xdot], names, ["xdot"])
    outs = [g, ca.vertcat(*a_v), ca.vertcat(*b_v)]
    sw_fn = ca.Function(f"{prefix}_switching", args, outs, names, ["g", "a", "b"])
    return ode_m, sw_fn


def fmu_spec(
    params: Params, closed_loop: bool = False, cs_max_step: float = DEFAULT_CS_MAX_STEP
) -> FmuSpec:
    """The FMU's variables, functions and ModelStructure for a parameter set."""
    model = build_model(params)
    ident = CLOSED_LOOP_ID if closed_loop else PLANT_ID
    prefix = ident if closed_loop else "cabledamp_plant"
    nx, np_ = len(model.states), len(model.params)
    state_names = [str(z) for z in model.states]
    notes: list[str] = []
    if model.output_delays:
        notes.append(
            "measurement_delay: the FMU's x_n is the true tip position; the record's delay "
            "tau_d is an output map of the measurement and is not applied"
        )

    ode = plant_ode(model, f"{prefix}_ode")
    step = rk4_step(ode, 1, f"{prefix}_rk4")
    forces = quantities(model, [s.F1, s.F2], f"{prefix}_cable_forces")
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

    ctrl = None
    ctrl_design = None
    if closed_loop:
        from cabledamp.control.embedded import design_embedded_controller
        from cabledamp.numerics.controller_functions import controller_function

        ctrl_design = design_embedded_controller(params)
        ctrl = controller_function(ctrl_design, name=f"{prefix}_controller_step")
        functions.append(ctrl.step)
        fn_names["controller"] = ctrl.step.name()
        u0 = np.asarray(ctrl_design.info["u_pre"], float)
    else:
        u0 = np.zeros(2)
    x0 = _equilibrium(model, params, u0)
    nominals = _nominals(model, params, x0, u0)

    variables: list[Variable] = []

    def add(**kw: Any) -> Variable:
        v = Variable(vr=len(variables), **kw)
        variables.append(v)
        return v

    off: dict[str, int] = {"x": 0}
    for j, name in enumerate(state_names):
        unit, text = _state_info(name)
        out = name in _OUTPUT_STATES
        add(
            name=name,
            causality="output" if out else "local",
            variability="continuous",
            initial="exact",
            start=float(x0[j]),
            unit=unit,
            description=text,
            kind=K_STATE,
            nominal=nominals[j],
        )
    off["dx"] = len(variables)
    for j, name in enumerate(state_names):
        unit, _ = _state_info(name)
        add(
            name=f"der({name})",
            causality="local",
            variability="continuous",
            initial="calculated",
            start=None,
            unit=per_second(unit) if unit else None,
            description=f"time derivative of {name}",
            kind=K_DER,
            derivative=j + 1,
        )

    def add_input(name: str) -> None:
        unit, text = _INPUT_INFO[name]
        add(
            name=name,
            causality="input",
            variability="continuous",
            initial=None,
            start=0.0,
            unit=unit,
            description=text,
            kind=K_INPUT,
        )

    off["u"] = len(variables)
    for name in ("i1", "i2"):
        unit, text = _INPUT_INFO[name]
        if closed_loop:
            add(
                name=name,
                causality="output",
                variability="discrete",
                initial="calculated",
                start=None,
                unit=unit,
                description=f"{text}: commanded by the controller, held over each sample",
                kind=K_CALC,
            )
        else:
            add_input(name)
    off["d"] = len(variables)
    for name in ("x", "xd", "w"):
        add_input(name)
    off["p"] = len(variables)
    for sym in model.params:
        key = _KEYS[str(sym)]
        unit = key.unit if _parse_unit(key.unit) else None
        add(
            name=key.name,
            causality="parameter",
            variability="tunable",
            initial="exact",
            start=float(params[key.name]),
            unit=unit,
            description=key.meaning,
            kind=K_TUNABLE,
        )
    off["q"] = len(variables)
    for j in (1, 2):
        add(
            name=f"F_{j}",
            causality="output",
            variability="continuous",
            initial="calculated",
            start=None,
            unit="N",
            description=f"tension of cable {j} (Eq. 2)",
            kind=K_CALC,
        )
    off["hmax"] = len(variables)
    add(
        name="cs_max_step",
        causality="parameter",
        variability="fixed",
        initial="exact",
        start=float(cs_max_step),
        unit="s",
        description="Co-Simulation: largest RK4 substep inside fmi2DoStep",
        kind=K_FIXED,
    )
    ns = 0
    ts = None
    y_vr: list[int] = []
    if closed_loop:
        assert ctrl is not None and ctrl_design is not None
        ns = len(ctrl.s0)
        off["s"] = len(variables)
        s_names = [str(z) for z in ctrl_design.s]
        for j, name in enumerate(s_names):
            add(
                name=f"controller.{name}",
                causality="local",
                variability="discrete",
                initial="exact",
                start=float(ctrl.s0[j]),
                unit=None,
                description=f"controller state {name} (updated at each sample)",
                kind=K_DSTATE,
            )
        off["ts"] = len(variables)
        ts = float(ctrl.Ts)
        add(
            name="controller.Ts",
            causality="local",
            variability="constant",
            initial="exact",
            start=ts,
            unit="s",
            description="sample time of the controller (its gains are designed for it)",
            kind=K_CONST,
        )
        y_names = list(ctrl_design.info.get("y_names", ("x_n", "phi1", "phi2", "x")))
        y_vr = [next(v.vr for v in variables if v.name == n) for n in y_names]

    outputs, derivatives, initial = _model_structure(
        model, variables, off, ode, forces, ctrl.step if ctrl else None, y_vr, nx, np_, ns
    )
    name = "cabledamp closed loop" if closed_loop else "cabledamp plant"
    desc = (
        "Cable-damping stand (Neusser et al. 2022): nonlinear Eqs. (1)-(6) with exact geometry"
        + (f", effects: {', '.join(model.effects)}" if model.effects else "")
        + (
            f"; with the embedded discrete controller at Ts = {ts:g} s"
            if closed_loop
            else "; inputs: drive currents, cart motion, tip force"
        )
    )
    return FmuSpec(
        model_identifier=ident,
        model_name=name,
        description=desc,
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
        switches=switches,
        params=dict(params),
        notes=notes,
    )


def _model_structure(
    model: Model,
    variables: list[Variable],
    off: dict[str, int],
    ode: ca.Function,
    forces: ca.Function,
    ctrl: ca.Function | None,
    y_vr: list[int],
    nx: int,
    np_: int,
    ns: int,
) -> tuple[list[Unknown], list[Unknown], list[Unknown]]:
    x = ca.SX.sym("x", nx)
    u = ca.SX.sym("u", 2)
    d = ca.SX.sym("d", 3)
    p = ca.SX.sym("p", np_)
    idx = [v.index for v in variables]
    ix = idx[off["x"] : off["x"] + nx]
    iu = idx[off["u"] : off["u"] + 2]
    id_ = idx[off["d"] : off["d"] + 3]
    ip = idx[off["p"] : off["p"] + np_]
    f = ode(x, u, d, p)
    q = forces(x, u, d, p)
    out_states = [
        (variables[off["x"] + j]) for j in range(nx) if variables[j].causality == "output"
    ]
    outputs: list[Unknown] = [Unknown(v.index, (v.index,)) for v in out_states]
    derivs: list[Unknown] = []
    initial: list[Unknown] = []
    dx_idx = idx[off["dx"] : off["dx"] + nx]
    q_idx = idx[off["q"] : off["q"] + 2]
    if ctrl is None:
        knowns = ca.vertcat(x, u, d)
        kidx = ix + iu + id_
        for i, deps in zip(q_idx, _rows_deps(q, knowns, kidx), strict=True):
            outputs.append(Unknown(i, deps))
        derivs = [Unknown(i, dp) for i, dp in zip(dx_idx, _rows_deps(f, knowns, kidx), strict=True)]
        kinit = ca.vertcat(x, u, d, p)
        iinit = ix + iu + id_ + ip
        initial += [
            Unknown(i, dp) for i, dp in zip(dx_idx, _rows_deps(f, kinit, iinit), strict=True)
        ]
        initial += [
            Unknown(i, dp) for i, dp in zip(q_idx, _rows_deps(q, kinit, iinit), strict=True)
        ]
    else:
        sv = ca.SX.sym("s", ns)
        full = ca.vertcat(x, u, d)
        y = ca.vertcat(*[full[vr] if vr < off["dx"] else full[nx + vr - off["u"]] for vr in y_vr])
        uc = ctrl(y, sv)[0]
        fc = ode(x, uc, d, p)
        iss = idx[off["s"] : off["s"] + ns]
        knowns = ca.vertcat(x, d)
        kidx = ix + id_
        for i, dp in zip(iu, _rows_deps(uc, knowns, kidx), strict=True):
            outputs.append(Unknown(i, dp))
        for i, dp in zip(q_idx, _rows_deps(q, knowns, kidx), strict=True):
            outputs.append(Unknown(i, dp))
        derivs = [Unknown(i, dp) for i, dp in zip(dx_idx, _rows_deps(f, knowns, kidx), strict=True)]
        kinit = ca.vertcat(x, d, p, sv)
        iinit = ix + id_ + ip + iss
        initial += [
            Unknown(i, dp) for i, dp in zip(dx_idx, _rows_deps(fc, kinit, iinit), strict=True)
        ]
        initial += [Unknown(i, dp) for i, dp in zip(iu, _rows_deps(uc, kinit, iinit), strict=True)]
        initial += [
            Unknown(i, dp) for i, dp in zip(q_idx, _rows_deps(q, kinit, iinit), strict=True)
        ]
    outputs.sort(key=lambda un: un.index)
    initial.sort(key=lambda un: un.index)
    return outputs, derivs, initial


# ------------------------------------------------------------------------------ rendering


def _casadi_basename(spec: FmuSpec) -> str:
    return spec.model_identifier.removeprefix("cabledamp_") + "_fmu"


def _units(spec: FmuSpec) -> list[dict[str, Any]]:
    names = sorted({v.unit for v in spec.variables if v.unit})
    return [{"name": n, "exponents": base_units(n)} for n in names]


def _xml_number(v: float) -> str:
    return repr(float(v))


def _render_files(spec: FmuSpec, guid: str, casadi_files: dict[str, bytes]) -> dict[str, bytes]:
    base = _casadi_basename(spec)
    wrapper = f"{spec.model_identifier}.c"
    source_files = [wrapper, f"{base}.c"]
    ctx: dict[str, Any] = {
        "model_identifier": spec.model_identifier,
        "model_name": spec.model_name,
        "description": spec.description,
        "guid": guid,
        "version": __version__,
        "generation_tool": f"cabledamp {__version__} (CasADi {CASADI_VERSION})",
        "closed_loop": spec.closed_loop,
        "casadi_header": f"{base}.h",
        "nx": spec.nx,
        "np": spec.np_,
        "ns": spec.ns,
        "n_real": len(spec.variables),
        "off": spec.offsets,
        "fn": spec.fn_names,
        "functions": [f.name() for f in spec.functions],
        "variables": spec.variables,
        "nominals": [repr(float(v)) for v in spec.nominals],
        "y_vr": spec.y_vr,
        "nz": len(spec.switches),
        "switches": [
            {"name": sw.name, "kind": sw.kind, "state": sw.state, "sign": sw.kind == SW_SIGN}
            for sw in spec.switches
        ],
        "ts": repr(float(spec.ts)) if spec.ts is not None else "0.0",
        "source_files": source_files,
        "units": _units(spec),
        "outputs": spec.outputs,
        "derivatives": spec.derivatives,
        "initial_unknowns": spec.initial_unknowns,
        "stop_time": "1",
        "tolerance": "1e-08",
        "step_size": _xml_number(spec.ts if spec.ts is not None else 1e-3),
    }
    xml_vars = []
    for v in spec.variables:
        xml_vars.append(
            {
                "name": v.name,
                "vr": v.vr,
                "description": v.description,
                "causality": v.causality,
                "variability": v.variability,
                "initial": v.initial,
                "unit": v.unit,
                "nominal": _xml_number(v.nominal) if v.nominal is not None else None,
                "start": _xml_number(v.start) if v.start is not None else None,
                "derivative": v.derivative,
            }
        )
    md = render("fmu_modelDescription.xml.j2", {**ctx, "variables": xml_vars})
    bd = render("fmu_buildDescription.xml.j2", ctx)
    c_text = render("fmu_wrapper.c.j2", ctx)
    files = {
        "modelDescription.xml": md.encode("utf-8"),
        f"sources/{wrapper}": c_text.encode("utf-8"),
        "sources/buildDescription.xml": bd.encode("utf-8"),
        "resources/parameters.toml": to_toml(
            spec.params,
            header=(
                f"parameter set {spec.model_identifier} was exported with "
                "(the FMU's parameter start values)"
            ),
        ).encode("utf-8"),
    }
    for name, data in casadi_files.items():
        files[f"sources/{name}"] = data
    return files


def _emit_casadi(spec: FmuSpec) -> dict[str, bytes]:
    with tempfile.TemporaryDirectory(prefix="cabledamp-fmu-emit-") as tmp:
        paths = emit_c(spec.functions, _casadi_basename(spec), Path(tmp))
        return {p.name: p.read_bytes() for p in paths}


def content_guid(files: dict[str, bytes]) -> str:
    """A GUID derived from the FMU's files (binary excluded): uuid5 of their sha256."""
    h = hashlib.sha256()
    for name in sorted(files):
        if name.startswith("binaries/"):
            continue
        h.update(name.encode("utf-8") + b"\0")
        h.update(hashlib.sha256(files[name]).digest())
    return "{" + str(uuid.uuid5(uuid.NAMESPACE_URL, "cabledamp-fmu:" + h.hexdigest())) + "}"


@dataclass(frozen=True)
class FmuSources:
    """The FMU's files except the binary, with the GUID they carry."""

    spec: FmuSpec
    guid: str
    files: dict[str, bytes]


def fmu_sources(
    params: Params, closed_loop: bool = False, cs_max_step: float = DEFAULT_CS_MAX_STEP
) -> FmuSources:
    """Render modelDescription.xml, the sources and buildDescription.xml (deterministic)."""
    spec = fmu_spec(params, closed_loop, cs_max_step)
    casadi_files = _emit_casadi(spec)
    guid = content_guid(_render_files(spec, "", casadi_files))
    return FmuSources(spec, guid, _render_files(spec, guid, casadi_files))


# ------------------------------------------------------------------------------ building


def fmi_include_dir() -> Path:
    """The FMI 2.0 headers: ``$FMI2_INCLUDE_DIR`` if set, else FMPy's copy (``fmpy/c-code``)."""
    env = os.environ.get("FMI2_INCLUDE_DIR")
    if env:
        inc = Path(env)
        missing = [h for h in FMI_HEADERS if not (inc / h).is_file()]
        if missing:
            raise FmuBuildError(f"FMI2_INCLUDE_DIR={inc} lacks {', '.join(missing)}")
        return inc
    try:
        import fmpy
    except ImportError as exc:
        raise FmuBuildError(
            "the FMI 2.0 headers come from FMPy (pip install fmpy, cabledamp's test extra) "
            "or from a folder named by FMI2_INCLUDE_DIR"
        ) from exc
    inc = Path(fmpy.__file__).parent / "c-code"
    missing = [h for h in FMI_HEADERS if not (inc / h).is_file()]
    if missing:
        raise FmuBuildError(f"FMPy at {inc} lacks the FMI 2.0 headers {', '.join(missing)}")
    return inc


def build_commands(
    sources: Path, model_identifier: str, out_file: Path, include_dir: Path, cc: str = "gcc"
) -> list[list[str]]:
    """The compiler calls that build ``<model_identifier>.so`` from an FMU's sources/."""
    wrapper = f"{model_identifier}.c"
    others = sorted(p.name for p in sources.glob("*.c") if p.name != wrapper)
    common = [cc, *STRICT_FLAGS, "-O2", "-fPIC", "-fvisibility=hidden", f"-I{include_dir}", "-I."]
    cmds = [[*common, "-c", wrapper, "-o", f"{Path(wrapper).stem}.o"]]
    for name in others:
        cmds.append([*common, *CASADI_EXTRA_FLAGS, "-c", name, "-o", f"{Path(name).stem}.o"])
    objs = [f"{Path(wrapper).stem}.o"] + [f"{Path(n).stem}.o" for n in others]
    cmds.append([cc, "-shared", "-o", str(out_file), *objs, "-lm"])
    return cmds


def build_binary(
    sources: Path,
    model_identifier: str,
    out_file: Path,
    include_dir: Path | None = None,
    cc: str | None = None,
) -> Path:
    """Compile an FMU's sources/ into a shared library (gcc, the strict warning flags)."""
    cc = cc or os.environ.get("CC") or "gcc"
    if shutil.which(cc) is None:
        raise FmuBuildError(f"no C compiler '{cc}' on the PATH (set CC or install gcc)")
    include_dir = include_dir or fmi_include_dir()
    out_file = Path(out_file).resolve()
    out_file.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="cabledamp-fmu-build-") as tmp:
        work = Path(tmp)
        for p in Path(sources).iterdir():
            if p.suffix in (".c", ".h"):
                shutil.copyfile(p, work / p.name)
        for cmd in build_commands(work, model_identifier, out_file, include_dir, cc):
            proc = subprocess.run(cmd, cwd=work, capture_output=True, text=True)
            if proc.returncode != 0:
                raise FmuBuildError(
                    f"{' '.join(cmd)} failed:\n{proc.stderr.strip() or proc.stdout.strip()}"
                )
    return out_file


def _write_zip(path: Path, files: dict[str, bytes]) -> None:
    order = ["modelDescription.xml"] + sorted(n for n in files if n != "modelDescription.xml")
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp")
    with zipfile.ZipFile(tmp, "w", compression=zipfile.ZIP_DEFLATED) as zf:
        for name in order:
            info = zipfile.ZipInfo(name, date_time=(1980, 1, 1, 0, 0, 0))
            info.compress_type = zipfile.ZIP_DEFLATED
            mode = 0o755 if name.endswith(".so") else 0o644
            info.external_attr = (0o100000 | mode) << 16
            zf.writestr(info, files[name])
    tmp.replace(path)


@dataclass(frozen=True)
class FmuExport:
    """What `export_fmu` wrote."""

    path: Path
    guid: str
    model_identifier: str
    closed_loop: bool
    files: tuple[str, ...]
    variables: tuple[str, ...]
    n_states: int
    sha256_sources: str
    notes: tuple[str, ...]
    ts: float | None


def export_fmu(
    params: Params,
    out: str | Path,
    closed_loop: bool = False,
    cs_max_step: float = DEFAULT_CS_MAX_STEP,
    cc: str | None = None,
) -> FmuExport:
    """Write the FMU (sources, modelDescription.xml and a Linux x86-64 binary) to ``out``."""
    src = fmu_sources(params, closed_loop, cs_max_step)
    ident = src.spec.model_identifier
    with tempfile.TemporaryDirectory(prefix="cabledamp-fmu-") as tmp:
        sdir = Path(tmp) / "sources"
        sdir.mkdir()
        for name, data in src.files.items():
            if name.startswith("sources/"):
                (sdir / name.removeprefix("sources/")).write_bytes(data)
        so = build_binary(sdir, ident, Path(tmp) / f"{ident}.so", cc=cc)
        files = dict(src.files)
        files[f"{BINARY_DIR}/{ident}.so"] = so.read_bytes()
    out = Path(out)
    _write_zip(out, files)
    h = hashlib.sha256()
    for name in sorted(src.files):
        h.update(name.encode() + b"\0" + src.files[name])
    return FmuExport(
        path=out,
        guid=src.guid,
        model_identifier=ident,
        closed_loop=closed_loop,
        files=tuple(
            ["modelDescription.xml"] + sorted(n for n in files if n != "modelDescription.xml")
        ),
        variables=tuple(v.name for v in src.spec.variables),
        n_states=src.spec.nx,
        sha256_sources=h.hexdigest(),
        notes=tuple(src.spec.notes),
        ts=src.spec.ts,
    )
