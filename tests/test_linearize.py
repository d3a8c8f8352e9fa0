"""Linearization (24)-(26): symbolic Jacobians vs finite differences of the nonlinear model."""

from __future__ import annotations

import numpy as np
import pytest
import sympy as sp
from fixtures import other_stand

from cabledamp.core.params import vector
from cabledamp.derivation import geometry, linearize
from cabledamp.derivation import symbols as sy
from cabledamp.derivation.appendix_check import identical
from cabledamp.derivation.model import paper_model
from cabledamp.numerics.casadi_functions import plant_ode

# the shared other stand (r_i != r, so that the wrap term matters); also imported from here
other_params = other_stand


def _fd_jacobians(params, convention):
    f = plant_ode(paper_model(convention))
    pv = vector(params)
    x0, u0, d0 = np.zeros(6), np.zeros(2), np.zeros(3)
    h = 1e-7

    def jac(which, n):
        cols = []
        for e in np.eye(n):
            args_p = [x0, u0, d0]
            args_m = [x0, u0, d0]
            args_p[which] = args_p[which] + h * e
            args_m[which] = args_m[which] - h * e
            cols.append((np.array(f(*args_p, pv)) - np.array(f(*args_m, pv))).ravel() / (2 * h))
        return np.column_stack(cols)

    return jac(0, 6), jac(1, 2), jac(2, 3)


@pytest.mark.parametrize("convention", ["projection", "printed"])
def test_linearization_matches_finite_difference_jacobian(convention):
    params = other_params()
    lin = linearize.linearize(convention)
    vals = linearize.numeric_values(params)
    for sym_mat, fd in zip((lin.A, lin.B, lin.E), _fd_jacobians(params, convention), strict=True):
        num = np.array(sym_mat.xreplace(vals).evalf(), dtype=float)
        assert np.allclose(num, fd, rtol=1e-5, atol=1e-6 * np.abs(fd).max())


def test_operating_point_rewrite_inverts_eq4():
    params = other_params()
    op = linearize.operating_point_values(params)
    vals = {sy.P[k]: v for k, v in params.items() if k in sy.P}
    vals.update(
        {
            linearize.L_1: op["L_1"],
            linearize.L_2: op["L_2"],
            linearize.alpha_1: op["alpha_1"],
            linearize.alpha_2: op["alpha_2"],
        }
    )
    for key, expr in linearize.geometry_substitution().items():
        assert float(expr.xreplace(vals)) == pytest.approx(params[str(key)], rel=1e-12)


def _fd_slope(params, side, convention):
    xi = geometry.extension(side, convention).xreplace({sy.phi1: 0, sy.phi2: 0})
    f = sp.lambdify(sy.x_n, xi.xreplace({sy.P[k]: v for k, v in params.items() if k in sy.P}))
    h = 1e-6
    return (f(h) - f(-h)) / (2 * h)


@pytest.mark.parametrize("convention", ["projection", "printed"])
def test_extension_slopes_match_finite_differences(convention):
    params = other_params()
    vals = linearize.numeric_values(params)
    sl = linearize.slopes(convention)
    for side in (1, 2):
        assert float(sl.dxi[side - 1].xreplace(vals)) == pytest.approx(
            _fd_slope(params, side, convention), rel=1e-7
        )


def test_sign_convention_finding():
    a1, L1 = linearize.alpha_1, linearize.L_1
    proj, prin = linearize.slopes("projection"), linearize.slopes("printed")
    # the model's wrap sign gives (25) exactly; the printed one adds 2 (r_1 - r) sin / L
    assert identical(proj.dxi[0], sp.cos(a1))
    assert identical(proj.dxi[1], -sp.cos(linearize.alpha_2))
    assert not identical(prin.dxi[0], sp.cos(a1))
    assert identical(prin.dxi[0] - sp.cos(a1), 2 * (sy.r_1 - sy.r) * sp.sin(a1) / L1)
    # (24) alone is exact only for r_1 = r
    assert identical(proj.dL[0] - sp.cos(a1), (sy.r_1 - sy.r) * sp.sin(a1) / L1)
    assert identical(proj.dL[0].xreplace({sy.r_1: sy.r}), sp.cos(a1))
    assert geometry.WRAP_CONVENTION == "projection"
