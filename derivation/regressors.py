"""The regressors of the identification, Eqs. (14)-(23), derived from the model value.

`identification_columns` is the one statement of U and V of Eqs. (15)-(16) and (20)-(21): the
appendix check holds the printed matrices against it, and the identification evaluates it on
the filtered records.
"""

from __future__ import annotations

import sympy as sp

from cabledamp.derivation import linearize
from cabledamp.derivation import symbols as s
from cabledamp.derivation.model import paper_model


def identification_columns(
    tip_force: bool = False,
) -> dict[str, dict[str, sp.Expr | sp.Matrix]]:
    """U and the regressor columns of Eqs. (14)-(17) and (19)-(22), derived from the model value.

    Each equation of (1) is written as residual R = mass * acceleration - generalized force,
    linear in the unknowns theta; then U = R(theta = 0) and column_j = -dR/dtheta_j.  Only the
    forces of Eq. (2) and torques of (6) are expanded (xi_i, L_i, alpha_i stay signals).  The
    paper's (15) has no tip force; ``tip_force=True`` keeps w in U, as a record with a shaker
    needs."""
    model = paper_model()
    one_level = {q: model.definitions[q] for q in (s.F1, s.F2, s.F_beam, s.M1, s.M2)}
    acc = {s.x_n: linearize.xdd_n, s.phi1: linearize.phidd1, s.phi2: linearize.phidd2}

    def residual(q: sp.Symbol) -> sp.Expr:
        mass = model.masses[model.coords.index(q)]
        g = model.generalized_force(q).xreplace(one_level)
        if not tip_force:
            g = g.xreplace({s.w: 0})
        return sp.expand(mass * acc[q] - g)

    out: dict[str, dict[str, sp.Expr | sp.Matrix]] = {}
    theta = (s.k_L, s.b_L)
    R = residual(s.x_n)
    out["eq16"] = {
        "U": R.xreplace({t: 0 for t in theta}),
        "V1": -sp.diff(R, s.k_L),
        "V2": -sp.diff(R, s.b_L),
    }
    theta2 = (s.k_t1, s.I_1, s.b_M1, s.k_t2, s.I_2, s.b_M2)
    rows = []
    us = []
    for q in (s.phi1, s.phi2):
        Rq = residual(q)
        us.append(Rq.xreplace({t: 0 for t in theta2}))
        rows.append([-sp.diff(Rq, t) for t in theta2])
    out["eq21"] = {"U": sp.Matrix(us), "V": sp.Matrix(rows)}
    return out
