"""Linearization, Eqs. (24)-(26), derived from the model value by Jacobians.

The operating point is x_n = 0, phi_1 = phi_2 = 0 at rest with zero currents, cart at x = 0 and
no tip force: the cables are unstretched there (xi_i = 0, Eq. (3)), so every cable force is zero
and the linearization is the Jacobian of the generalized forces of Eq. (1) at that point.

The Jacobians are taken of the *exact* geometry of Eqs. (3)-(5) and then written in the
operating-point symbols ``L_1, L_2, alpha_1, alpha_2`` (the values of Eq. (4) at x_n = 0).  The
rewriting is exact: with c_i = r_i - r, the printed Eq. (4) at x_n = 0 is equivalent to

    dx_i = L_i cos(alpha_i) + c_i sin(alpha_i),  y_n - y_i = L_i sin(alpha_i) - c_i cos(alpha_i)

(the tangent of length L_i leaves the drive pulley at angle alpha_i), and the square roots of
Eq. (4) become L_i.  What remains is a rational function of L_i, cos(alpha_i), sin(alpha_i),
reduced modulo sin^2 + cos^2 = 1.

Sign-convention finding (`slopes`): with alpha_i as printed in (4),

    d L_1/d x_n     = cos(alpha_1) + (r_1 - r) sin(alpha_1)/L_1          (so (24) needs r_1 = r)
    d alpha_1/d x_n = -sin(alpha_1)/L_1                                   (not negligible)
    d xi_1/d x_n    = cos(alpha_1)                           with wrap (r_1 - r)(alpha_1 - alpha_10)
    d xi_1/d x_n    = cos(alpha_1) + 2 (r_1 - r) sin(alpha_1)/L_1  with the printed (r - r_1)(...)

and the mirror images for cable 2 (with the sign of x_n reversed).  Eq. (25) - hence (26) - is
the exact linearization only under the first wrap sign, the one the model uses
(`geometry.WRAP_CONVENTION == "projection"`): the change of the wound length cancels the error of
(24) exactly, instead of doubling it.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np
import sympy as sp

from cabledamp.derivation import geometry
from cabledamp.derivation import symbols as s
from cabledamp.derivation.model import Model, paper_model

# operating-point symbols: Eq. (4) at x_n = 0 (the same symbols the model value uses for L_i,
# alpha_i; in the linear model they denote the constant operating-point values)
L_1, L_2, alpha_1, alpha_2 = s.L1, s.L2, s.alpha1, s.alpha2
OPERATING_POINT_SYMBOLS: tuple[sp.Symbol, ...] = (L_1, L_2, alpha_1, alpha_2)

# deviation symbols of the linear model (accelerations for the second-order form)
xdd_n, phidd1, phidd2 = sp.symbols("xdd_n phidd1 phidd2", real=True)

_C = {1: sp.cos(alpha_1), 2: sp.cos(alpha_2)}
_S = {1: sp.sin(alpha_1), 2: sp.sin(alpha_2)}
_LSYM = {1: L_1, 2: L_2}


def _side_geometry(side: int) -> tuple[sp.Expr, sp.Expr, sp.Symbol, sp.Symbol]:
    """(radicand of Eq. (4) at x_n = 0, alpha_i0 expression, dx key symbol, y key symbol)."""
    L0 = geometry.free_length(side).subs(s.x_n, 0)
    a0 = geometry.cable_angle(side).subs(s.x_n, 0)
    dx, y = (s.dx_1, s.y_1) if side == 1 else (s.dx_2, s.y_2)
    return L0.args[0], a0, dx, y


def geometry_substitution() -> dict[sp.Symbol, sp.Expr]:
    """dx_i, y_i in terms of L_i, alpha_i, r_i, r, y_n (Eq. (4) at x_n = 0, inverted)."""
    out: dict[sp.Symbol, sp.Expr] = {}
    for side, ri in ((1, s.r_1), (2, s.r_2)):
        c = ri - s.r
        _, _, dx, y = _side_geometry(side)
        out[dx] = _LSYM[side] * _C[side] + c * _S[side]
        out[y] = s.y_n - (_LSYM[side] * _S[side] - c * _C[side])
    return out


def _trig_dummies() -> tuple[dict[sp.Expr, sp.Dummy], list[tuple[sp.Dummy, sp.Dummy]]]:
    reps: dict[sp.Expr, sp.Dummy] = {}
    pairs = []
    for side in (1, 2):
        c, sn = sp.Dummy(f"c{side}"), sp.Dummy(f"s{side}")
        reps[_C[side]] = c
        reps[_S[side]] = sn
        pairs.append((c, sn))
    return reps, pairs


def _reduce_poly(p: sp.Expr) -> sp.Expr:
    """Canonical form of a polynomial in cos, sin modulo sin(alpha_i)^2 + cos(alpha_i)^2 = 1."""
    reps, pairs = _trig_dummies()
    p = p.xreplace(reps)
    for c, sn in pairs:
        if not p.has(sn):
            continue
        gens = [sn] + sorted(p.free_symbols - {sn}, key=str)
        poly = sp.Poly(p, *gens)
        if poly.degree(sn) >= 2:
            poly = poly.rem(sp.Poly(sn**2 + c**2 - 1, *gens))
        p = poly.as_expr()
    return p.xreplace({v: k for k, v in reps.items()})


@functools.lru_cache(maxsize=256)
def to_operating_point(expr: sp.Expr) -> sp.Expr:
    """Rewrite an expression evaluated at x_n = 0 in the operating-point symbols (exact).

    Raw denominators are powers of L_i and of the squared centre distance
    dx_i^2 + (y_n - y_i)^2 = L_i^2 + (r_i - r)^2, free of sin(alpha_i): numerator and
    denominator are reduced separately, then cancelled.
    """
    for side in (1, 2):
        radicand, a0, _, _ = _side_geometry(side)
        expr = expr.xreplace({a0: (alpha_1, alpha_2)[side - 1]})
        rad = sp.expand(radicand)
        expr = expr.replace(
            lambda e, rad=rad: e.is_Pow and sp.expand(e.base - rad) == 0,
            lambda e, side=side: _LSYM[side] ** (2 * e.exp),
        )
    if expr.has(sp.atan):
        raise RuntimeError("operating-point rewrite left an arctangent of Eq. (4)")
    num, den = sp.fraction(sp.together(expr))
    sub = geometry_substitution()
    num = _reduce_poly(num.xreplace(sub))
    den = _reduce_poly(den.xreplace(sub))
    return sp.factor(sp.cancel(num / den))


@dataclass(frozen=True)
class Linearization:
    """The linear model at the operating point, in operating-point symbols (Eq. (26)).

    ``forces[j]`` is the linearized generalized force of coordinate j (x_n, phi1, phi2): a linear
    form in the deviations x_n, phi_i, their rates, the inputs i_i and the disturbances x, xd, w.
    ``A, B, E`` are the Jacobians of xdot = f(x, u, d) (state order of the model value).
    """

    model: Model
    convention: geometry.Convention
    forces: tuple[sp.Expr, ...]
    A: sp.Matrix
    B: sp.Matrix
    E: sp.Matrix

    @property
    def masses(self) -> tuple[sp.Expr, ...]:
        """Masses of Eq. (1) per coordinate: m, I_1, I_2."""
        return self.model.masses

    def equations(self) -> dict[str, sp.Eq]:
        """Eq. (26): mass * acceleration = linearized generalized force, per coordinate."""
        acc = (xdd_n, phidd1, phidd2)
        names = ("beam", "rotor_1", "rotor_2")
        return {
            n: sp.Eq(mass * a, f)
            for n, mass, a, f in zip(names, self.masses, acc, self.forces, strict=True)
        }

    def second_order(self) -> tuple[sp.Matrix, sp.Matrix, sp.Matrix, sp.Matrix, sp.Matrix]:
        """M q'' + D q' + K q = F_u u + F_d d; q = [x_n, phi1, phi2], u = i, d = [x, xd, w]."""
        q = sp.Matrix(self.model.coords)
        v = sp.Matrix(self.model.speeds)
        f = sp.Matrix(self.forces)
        M = sp.diag(*self.masses)
        K = -f.jacobian(q)
        D = -f.jacobian(v)
        Fu = f.jacobian(sp.Matrix(self.model.inputs))
        Fd = f.jacobian(sp.Matrix(self.model.disturbances))
        return M, D, K, Fu, Fd


def _deviation_symbols(model: Model) -> list[sp.Symbol]:
    return list(model.states) + list(model.inputs) + list(model.disturbances)


_RAW_GEOMETRY = (s.dx_1, s.dx_2, s.y_1, s.y_2)


def _at_op(expr: sp.Expr, values: dict[sp.Symbol, sp.Expr]) -> sp.Expr:
    expr = expr.xreplace(values)
    if expr.has(*_RAW_GEOMETRY):
        expr = to_operating_point(expr)
    return expr


def linear_forms(
    model: Model, exprs: list[sp.Expr]
) -> tuple[list[sp.Expr], dict[sp.Symbol, sp.Expr]]:
    """First-order parts of expressions at the operating point, by the chain rule through the
    model's definitions (Eqs. (2)-(6)): each defined quantity gets its operating-point value and
    its gradient in the deviations, so the exact geometry is differentiated once per quantity.
    Returns the linear forms and the operating-point values of the defined quantities.
    """
    dev = _deviation_symbols(model)
    zero = {z: sp.Integer(0) for z in dev}
    defs = model.definitions
    value: dict[sp.Symbol, sp.Expr] = {}
    grad: dict[sp.Symbol, dict[sp.Symbol, sp.Expr]] = {}

    def visit(q: sp.Symbol) -> None:
        if q in value:
            return
        e = defs[q]
        deps = [d for d in e.free_symbols if d in defs]
        for d in deps:
            visit(d)
        point = {**zero, **{d: value[d] for d in deps}}
        value[q] = _at_op(e, point)
        grad[q] = _gradient(e, deps, point)

    def _gradient(
        e: sp.Expr, deps: list[sp.Symbol], point: dict[sp.Symbol, sp.Expr]
    ) -> dict[sp.Symbol, sp.Expr]:
        g: dict[sp.Symbol, sp.Expr] = {}
        for z in dev:
            if e.has(z):
                c = _at_op(sp.diff(e, z), point)
                if c != 0:
                    g[z] = g.get(z, 0) + c
        for d in deps:
            c = _at_op(sp.diff(e, d), point)
            if c == 0:
                continue
            for z, gz in grad[d].items():
                g[z] = g.get(z, 0) + c * gz
        return g

    forms = []
    for e in exprs:
        deps = [d for d in e.free_symbols if d in defs]
        for d in deps:
            visit(d)
        point = {**zero, **{d: value[d] for d in deps}}
        g = _gradient(e, deps, point)
        forms.append(sp.expand(sum((c * z for z, c in g.items()), sp.Integer(0))))
    return forms, value


@geometry.per_convention
def linearize(convention: geometry.Convention = geometry.WRAP_CONVENTION) -> Linearization:
    """Jacobians of the model value of Eqs. (1)-(6) at the operating point (Eq. (26))."""
    model = paper_model(convention)
    forces, values = linear_forms(model, [model.generalized_force(q) for q in model.coords])
    for q in (s.xi1, s.xi2, s.F1, s.F2):
        if values[q] != 0:
            raise RuntimeError(f"{q} is not zero at the operating point")
    acc = sp.Matrix([fj / mass for fj, mass in zip(forces, model.masses, strict=True)])
    rates = sp.Matrix(list(model.speeds)).col_join(acc)
    A = rates.jacobian(sp.Matrix(model.states))
    B = rates.jacobian(sp.Matrix(model.inputs))
    E = rates.jacobian(sp.Matrix(model.disturbances))
    return Linearization(model, convention, tuple(forces), A, B, E)


@dataclass(frozen=True)
class Slopes:
    """Exact first-order terms of Eqs. (3)-(4) in x_n (operating-point symbols)."""

    dL: tuple[sp.Expr, sp.Expr]  # d L_i / d x_n
    dalpha: tuple[sp.Expr, sp.Expr]  # d alpha_i / d x_n
    dxi: tuple[sp.Expr, sp.Expr]  # d xi_i / d x_n
    dxi_dphi: tuple[sp.Expr, sp.Expr]  # d xi_i / d phi_i


@geometry.per_convention
def slopes(convention: geometry.Convention = geometry.WRAP_CONVENTION) -> Slopes:
    """dL_i/dx_n, dalpha_i/dx_n, dxi_i/dx_n at x_n = 0 from the exact (3)-(4)."""
    at0 = {s.x_n: 0, s.phi1: 0, s.phi2: 0}

    def d(expr: sp.Expr, var: sp.Symbol = s.x_n) -> sp.Expr:
        return to_operating_point(sp.diff(expr, var).xreplace(at0))

    dL = (d(geometry.free_length(1)), d(geometry.free_length(2)))
    da = (d(geometry.cable_angle(1)), d(geometry.cable_angle(2)))
    dxi = (d(geometry.extension(1, convention)), d(geometry.extension(2, convention)))
    dphi = (
        d(geometry.extension(1, convention), s.phi1),
        d(geometry.extension(2, convention), s.phi2),
    )
    return Slopes(dL, da, dxi, dphi)


def operating_point_values(params: dict[str, float]) -> dict[str, float]:
    """Numeric L_1, L_2, alpha_1, alpha_2 of Eq. (4) at x_n = 0 for a parameter set."""
    out: dict[str, float] = {}
    r = params["r"]
    for side, (dx, y, ri) in ((1, ("dx_1", "y_1", "r_1")), (2, ("dx_2", "y_2", "r_2"))):
        X, h, c = params[dx], params["y_n"] - params[y], params[ri] - r
        L = float(np.sqrt(X**2 + h**2 - c**2))
        out[f"L_{side}"] = L
        out[f"alpha_{side}"] = float(np.arctan(h / X) + np.arctan(c / L))
    return out


def numeric_values(params: dict[str, float]) -> dict[sp.Symbol, float]:
    """Symbol -> value for the base parameters and the operating-point symbols."""
    vals: dict[sp.Symbol, float] = {s.P[k]: float(v) for k, v in params.items() if k in s.P}
    op = operating_point_values(params)
    vals.update({L_1: op["L_1"], L_2: op["L_2"], alpha_1: op["alpha_1"], alpha_2: op["alpha_2"]})
    return vals
