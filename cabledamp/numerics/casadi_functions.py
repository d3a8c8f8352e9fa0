"""CasADi functions translated from the sympy model value (never retyped).

`to_casadi` walks a sympy expression tree onto CasADi SX operations, sharing every repeated
subexpression; `plant_ode` builds ``cabledamp_plant_ode(x, u, d, p) -> xdot`` (Eqs. (1)-(6)
with the exact geometry (3)-(5)); `linearization` gives the dense Jacobians A, B of Eq. (26)
at an operating point.

`rk4_step` is the classical RK4 over one step with inputs held.  By default its stages are
inlined into one SX expression (what simulations and sensitivities evaluate).  With a
`parametric_split` of the right-hand side it is built as calls instead: the parameter-only
subexpressions (the rest geometry L_i0, alpha_i0 of Eq. (4)) once per step, then one call of
the right-hand side per stage, whose common subexpressions CasADi merges (``cse``), so that
the generated C holds the right-hand side once.  Both forms evaluate the same operations on
the same values and give the same bits.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from functools import reduce
from typing import Any

import casadi as ca
import sympy as sp

from cabledamp.derivation import symbols as s
from cabledamp.derivation.model import Model

_FUNCS = {
    sp.sin: ca.sin,
    sp.cos: ca.cos,
    sp.tan: ca.tan,
    sp.atan: ca.atan,
    sp.asin: ca.asin,
    sp.acos: ca.acos,
    sp.exp: ca.exp,
    sp.log: ca.log,
    sp.tanh: ca.tanh,
    sp.sign: ca.sign,
    sp.Abs: ca.fabs,
}


def _power(base: ca.SX, expo: sp.Expr) -> ca.SX:
    """base**expo with small integer and half-integer exponents as products (no pow call)."""
    if expo.is_Integer and expo != 0 and abs(int(expo)) <= 4:
        n = abs(int(expo))
        prod = reduce(lambda acc, _: acc * base, range(n - 1), base)
        return prod if expo > 0 else 1.0 / prod
    if expo.is_Rational and expo.q == 2 and abs(int(expo.p)) <= 7:
        n = (abs(int(expo.p)) - 1) // 2  # |expo| = n + 1/2
        prod = ca.sqrt(base)
        for _ in range(n):
            prod = prod * base
        return prod if expo > 0 else 1.0 / prod
    return base ** float(expo)


def to_casadi(
    exprs: Sequence[sp.Expr], symbols: Sequence[sp.Symbol], values: Sequence[ca.SX]
) -> list[ca.SX]:
    """Translate sympy expressions to CasADi SX, with ``symbols[i] -> values[i]``."""
    memo: dict[sp.Basic, ca.SX] = dict(zip(symbols, values, strict=True))
    with_floats: dict[sp.Basic, bool] = {}

    def has_floats(e: sp.Basic) -> bool:
        if e not in with_floats:
            with_floats[e] = isinstance(e, sp.Float) or any(has_floats(a) for a in e.args)
        return with_floats[e]

    def operands(e: sp.Basic) -> Sequence[sp.Basic]:
        # sympy orders the terms of a sum (and the factors of a product) holding floats by
        # the floats' bits: a last-bit difference of a gain would reorder the C.  The sort
        # key of sympy's printing ranks the symbolic part first, the numbers last
        return sorted(e.args, key=sp.default_sort_key) if has_floats(e) else e.args

    def walk(e: sp.Basic) -> ca.SX:
        if e in memo:
            return memo[e]
        if e.is_Number:
            out = ca.SX(float(e))
        elif isinstance(e, sp.Symbol):
            raise ValueError(f"free symbol {e} has no CasADi value")
        elif e.is_Add:
            args = operands(e)
            out = reduce(lambda acc, a: acc + walk(a), args[1:], walk(args[0]))
        elif e.is_Mul:
            args = operands(e)
            out = reduce(lambda acc, a: acc * walk(a), args[1:], walk(args[0]))
        elif e.is_Pow and e.args[1].is_Number:
            out = _power(walk(e.args[0]), e.args[1])
        elif e.is_Pow:
            out = walk(e.args[0]) ** walk(e.args[1])
        elif isinstance(e, sp.Max):
            out = reduce(ca.fmax, [walk(a) for a in e.args])
        elif isinstance(e, sp.Min):
            out = reduce(ca.fmin, [walk(a) for a in e.args])
        elif isinstance(e, sp.Piecewise):
            out = walk(e.args[-1][0])
            for expr_i, cond in reversed(e.args[:-1]):
                out = ca.if_else(walk_cond(cond), walk(expr_i), out)
        elif e.func in _FUNCS:
            out = _FUNCS[e.func](walk(e.args[0]))
        else:
            raise ValueError(f"no CasADi translation for {e.func}")
        memo[e] = out
        return out

    def walk_cond(c: sp.Basic) -> ca.SX:
        # memoized as the expressions are: a condition that several outputs test (the fault
        # tests of every state's update) is computed once in the C
        if c in memo:
            return memo[c]
        if isinstance(c, sp.And | sp.Or):
            op = ca.logic_and if isinstance(c, sp.And) else ca.logic_or
            out = reduce(op, [walk_cond(a) for a in c.args])
        elif isinstance(c, sp.Not):
            out = ca.logic_not(walk_cond(c.args[0]))
        else:
            lhs, rhs = walk(c.args[0]), walk(c.args[1])
            ops = {sp.StrictLessThan: ca.lt, sp.LessThan: ca.le}
            ops.update({sp.StrictGreaterThan: ca.gt, sp.GreaterThan: ca.ge})
            out = ops[type(c)](lhs, rhs)
        memo[c] = out
        return out

    return [walk(sp.sympify(e)) for e in exprs]


def model_symbols(model: Model) -> tuple[ca.SX, ca.SX, ca.SX, ca.SX]:
    """CasADi symbols x, u, d, p sized by the model value."""
    return (
        ca.SX.sym("x", len(model.states)),
        ca.SX.sym("u", len(model.inputs)),
        ca.SX.sym("d", len(model.disturbances)),
        ca.SX.sym("p", len(model.params)),
    )


def translate(
    model: Model, exprs: Sequence[sp.Expr], x: ca.SX, u: ca.SX, d: ca.SX, p: ca.SX
) -> ca.SX:
    """Translate expressions in the model's symbols onto the CasADi vectors x, u, d, p."""
    syms = list(model.states) + list(model.inputs) + list(model.disturbances) + list(model.params)
    vals = ca.vertsplit(x) + ca.vertsplit(u) + ca.vertsplit(d) + ca.vertsplit(p)
    return ca.vertcat(*to_casadi(list(exprs), syms, vals))


def plant_ode(model: Model, name: str = "cabledamp_plant_ode") -> ca.Function:
    """xdot = f(x, u, d, p): Eqs. (1)-(6) of the model value, effects included."""
    x, u, d, p = model_symbols(model)
    xdot = translate(model, list(model.rhs()), x, u, d, p)
    return ca.Function(name, [x, u, d, p], [xdot], ["x", "u", "d", "p"], ["xdot"])


def plant_output(model: Model, name: str = "cabledamp_plant_output") -> ca.Function:
    """y = h(x, p) = [x_n as recorded, phi1, phi2]: the output map of the model value
    (`Model.outputs`; a measurement delay is not part of it)."""
    model.check_output_map()
    x, _, _, p = model_symbols(model)
    syms = list(model.states) + list(model.params)
    vals = ca.vertsplit(x) + ca.vertsplit(p)
    y = ca.vertcat(*to_casadi(list(model.outputs()), syms, vals))
    return ca.Function(name, [x, p], [y], ["x", "p"], ["y"])


def recorded_map(model: Model, x_n: ca.SX, p: ca.SX) -> ca.SX:
    """The recorded x_n (`Model.recorded_x_n`) of a tip position ``x_n`` and parameters ``p``."""
    model.check_output_map()
    syms = [s.x_n, *model.params]
    return to_casadi([model.recorded_x_n], syms, [x_n, *ca.vertsplit(p)])[0]


def quantities(model: Model, syms: Sequence[sp.Symbol], name: str) -> ca.Function:
    """Defined quantities (e.g. cable forces F_1, F_2) as a CasADi function of (x, u, d, p)."""
    x, u, d, p = model_symbols(model)
    out = translate(model, [model.quantity(q) for q in syms], x, u, d, p)
    return ca.Function(name, [x, u, d, p], [out], ["x", "u", "d", "p"], ["q"])


def linearization(model: Model, name: str = "cabledamp_linearization") -> ca.Function:
    """(A, B, E) = df/dx, df/du, df/dd at (x, u, d, p), densified (Eq. (26))."""
    x, u, d, p = model_symbols(model)
    f = plant_ode(model)(x, u, d, p)
    jac = [ca.densify(ca.jacobian(f, v)) for v in (x, u, d)]
    return ca.Function(name, [x, u, d, p], jac, ["x", "u", "d", "p"], ["A", "B", "E"])


def parametric_split(ode: ca.Function) -> tuple[ca.Function, ca.Function]:
    """``(parametric, stage)``: ``ode(x, u, d, p) == stage(x, u, d, p, parametric(p))``, bitwise.

    ``parametric(p) -> q`` holds the subexpressions of the right-hand side that depend on the
    parameters only (for the paper's model the rest lengths and angles of Eq. (4)); ``stage``
    evaluates the right-hand side from x, u, d, p and q.  Both have their common subexpressions
    merged (CasADi ``cse``), which changes the order of no operation.
    """
    x, u, d, p = (ca.SX.sym(n, ode.size1_in(i)) for i, n in enumerate(("x", "u", "d", "p")))
    xdot = ca.cse(ode(x, u, d, p))
    body, syms, parts = ca.extract_parametric(xdot, p, {"prefix": "q_"})
    q = ca.vertcat(*syms) if syms else ca.SX(0, 1)
    q_value = ca.vertcat(*parts) if parts else ca.SX(0, 1)
    opts = {"cse": True}
    parametric = ca.Function(f"{ode.name()}_parametric", [p], [q_value], ["p"], ["q"], opts)
    stage = ca.Function(
        f"{ode.name()}_stage", [x, u, d, p, q], [body], ["x", "u", "d", "p", "q"], ["xdot"], opts
    )
    return parametric, stage


def _call(f: ca.Function, args: list[ca.SX]) -> ca.SX:
    """A call of ``f`` kept as a call in the expression graph (emitted once, called in C)."""
    return f.call(args, False, True)[0]


def rk4(f: Callable[[Any], Any], z: Any, h: Any, substeps: int) -> Any:
    """The classical RK4 over h in ``substeps`` equal sub-steps of ``zdot = f(z)``."""
    dt = h / substeps
    for _ in range(substeps):
        k1 = f(z)
        k2 = f(z + dt / 2 * k1)
        k3 = f(z + dt / 2 * k2)
        k4 = f(z + dt * k3)
        z = z + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return z


def rk4_step(
    ode: ca.Function,
    substeps: int = 1,
    name: str = "cabledamp_plant_step",
    split: tuple[ca.Function, ca.Function] | None = None,
    h: float | None = None,
) -> ca.Function:
    """One fixed step of the classical RK4 over h with inputs held (x, u, d, p, h) -> x_next.

    Without ``split`` the stages are inlined into one expression; with ``split`` (from
    `parametric_split` of ``ode``) the step computes ``parametric(p)`` once and calls ``stage`` once
    per stage.  A number ``h`` is built in: (x, u, d, p) -> x_next.  Same values either way.
    """
    x, u, d, p = (ca.SX.sym(n, ode.size1_in(i)) for i, n in enumerate(("x", "u", "d", "p")))
    args, names = [x, u, d, p], ["x", "u", "d", "p"]
    if h is None:
        h = ca.SX.sym("h")
        args, names = [*args, h], [*names, "h"]
    if split is None:
        z = rk4(lambda z: ode(z, u, d, p), x, h, substeps)
    else:
        parametric, stage = split
        q = _call(parametric, [p])
        z = rk4(lambda z: _call(stage, [z, u, d, p, q]), x, h, substeps)
    return ca.Function(name, args, [z], names, ["x_next"])
