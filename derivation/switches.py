"""The non-smooth nodes of the model value: every ``sign`` and ``Max`` of ``model.rhs()``.

The effects coulomb_friction (-tau_ci sign(phid_i)) and cable_slack (F_i = max(0, ...)) put them
there.  A simulator with event location needs one event indicator per node and a mode held
between events; `model_switches` lists them with their indicator, in the order of the model's
terms and rates (sympy only; the CasADi functions of the modes are
`cabledamp.numerics.switching.switch_functions`).
"""

from __future__ import annotations

from dataclasses import dataclass

import sympy as sp

from cabledamp.derivation.model import Model

SW_SIGN, SW_MAX = 0, 1  # kinds of switches (the FMU wrapper's cd_switch_kind)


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
