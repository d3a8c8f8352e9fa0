"""CasADi functions of the modes of the model's ``sign``/``Max`` nodes (Model Exchange events).

`switch_functions` translates the model value with each non-smooth node replaced by its mode
(`cabledamp.derivation.switches.model_switches`): the right-hand side per mode and the switching
functions whose zeros are the events.
"""

from __future__ import annotations

import casadi as ca
import sympy as sp

from cabledamp.derivation.model import Model
from cabledamp.derivation.switches import SW_SIGN, Switch
from cabledamp.numerics.casadi_functions import model_symbols, to_casadi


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
