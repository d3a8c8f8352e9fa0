"""The FMU's ``ModelStructure``: which knowns each output, derivative and initial unknown needs.

The dependencies are the structural sparsity of the CasADi Jacobians of the same functions the
FMU evaluates (the right-hand side, the cable forces and, in the closed loop, the controller
step), so they cannot drift from the code.
"""

from __future__ import annotations

import casadi as ca

from cabledamp.codegen.fmu_types import Unknown, Variable
from cabledamp.derivation.model import Model


def _rows_deps(expr: ca.SX, knowns: ca.SX, known_index: list[int]) -> list[tuple[int, ...]]:
    """Structural dependencies of each entry of expr on the entries of knowns (as indices)."""
    sp_ = ca.jacobian(expr, knowns).sparsity()
    rows, cols = sp_.get_triplet()
    deps: list[set[int]] = [set() for _ in range(expr.numel())]
    for r, c in zip(rows, cols, strict=True):
        deps[r].add(known_index[c])
    return [tuple(sorted(d)) for d in deps]


def model_structure(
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
    """(outputs, derivatives, initial unknowns) of the variable list (ScalarVariable indices)."""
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
    q_idx = idx[off["q"] : off["q"] + q.size1()]

    def unknowns(indices: list[int], expr: ca.SX, knowns: ca.SX, kidx: list[int]) -> list[Unknown]:
        return [
            Unknown(i, dp) for i, dp in zip(indices, _rows_deps(expr, knowns, kidx), strict=True)
        ]

    if ctrl is None:
        knowns, kidx = ca.vertcat(x, u, d), ix + iu + id_
        outputs += unknowns(q_idx, q, knowns, kidx)
        derivs = unknowns(dx_idx, f, knowns, kidx)
        kinit, iinit = ca.vertcat(x, u, d, p), ix + iu + id_ + ip
        initial += unknowns(dx_idx, f, kinit, iinit) + unknowns(q_idx, q, kinit, iinit)
    else:
        sv = ca.SX.sym("s", ns)
        full = ca.vertcat(x, u, d)
        y = ca.vertcat(*[full[vr] if vr < off["dx"] else full[nx + vr - off["u"]] for vr in y_vr])
        uc = ctrl(y, sv)[0]
        fc = ode(x, uc, d, p)
        iss = idx[off["s"] : off["s"] + ns]
        knowns, kidx = ca.vertcat(x, d), ix + id_
        outputs += unknowns(iu, uc, knowns, kidx) + unknowns(q_idx, q, knowns, kidx)
        derivs = unknowns(dx_idx, f, knowns, kidx)
        kinit, iinit = ca.vertcat(x, d, p, sv), ix + id_ + ip + iss
        initial += (
            unknowns(dx_idx, fc, kinit, iinit)
            + unknowns(iu, uc, kinit, iinit)
            + unknowns(q_idx, q, kinit, iinit)
        )
    outputs.sort(key=lambda un: un.index)
    initial.sort(key=lambda un: un.index)
    return outputs, derivs, initial
