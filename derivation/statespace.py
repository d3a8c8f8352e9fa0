"""State-space models and transfer functions, Eqs. (27)-(37), from the linearization (26).

Every realization is built from the second-order form M q'' + D q' + K q = F u + G u' of the
derived linear model (`linearize`), never typed in:

* the paper's realizations (28), (31), (35) are the observer-type form the paper uses,
  z = [M q' + D q - G u, M q] interleaved per coordinate, so that no input derivative appears:
  z_b' = z_a - D M^-1 z_b + G u,  z_a' = -K M^-1 z_b + F u.  (28) and (31) use the beam equation
  divided by m (M = 1, z_2 = x_n); (35) keeps M = diag(m, I_1, I_2), hence the scaling of (36):
  x_n = z_22/m, phi_1 = z_24/I_1, phi_2 = z_26/I_2.
* the physical realization has x = [x_n, phi1, phi2, xd_n, phid1, phid2] with the input rates
  (cart velocity xd, and in position mode the drive rates) as separate inputs.

Transfer functions are C adj(sI - A) B / det(sI - A), computed as
(det(sI - A + B C) - det(sI - A)) / det(sI - A) with Berkowitz characteristic polynomials.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import sympy as sp

from cabledamp.derivation import geometry
from cabledamp.derivation import symbols as sy
from cabledamp.derivation.linearize import linearize, numeric_values

s = sp.Symbol("s")  # Laplace variable
phi1d_in, phi2d_in = sp.symbols("phid1 phid2", real=True)  # drive rates as inputs (position mode)


@dataclass(frozen=True)
class StateSpace:
    """A symbolic realization z' = A z + B u, y = C z + D u with named states and inputs."""

    name: str
    A: sp.Matrix
    B: sp.Matrix
    C: sp.Matrix
    D: sp.Matrix
    states: tuple[str, ...]
    inputs: tuple[str, ...]

    def input_index(self, name: str) -> int:
        """Column of B for an input name."""
        return self.inputs.index(name)

    def numeric(self, params: dict[str, float]) -> tuple[np.ndarray, ...]:
        """(A, B, C, D) as float arrays at a parameter set."""
        vals = numeric_values(params)
        out = []
        for M in (self.A, self.B, self.C, self.D):
            out.append(np.array(M.xreplace(vals).evalf(), dtype=float))
        return tuple(out)


def _observer_form(
    M: sp.Matrix, D: sp.Matrix, K: sp.Matrix, F: sp.Matrix, G: sp.Matrix
) -> tuple[sp.Matrix, sp.Matrix]:
    """A, B of z = [M q' + D q - G u, M q] interleaved per coordinate (see module doc)."""
    n = M.shape[0]
    Minv = M.inv()
    A = sp.zeros(2 * n, 2 * n)
    B = sp.zeros(2 * n, F.shape[1])
    KM, DM = K * Minv, D * Minv
    for i in range(n):
        a, bb = 2 * i, 2 * i + 1
        for j in range(n):
            A[a, 2 * j + 1] = -KM[i, j]
            A[bb, 2 * j + 1] = -DM[i, j]
        A[bb, a] = 1
        for c in range(F.shape[1]):
            B[a, c] = F[i, c]
            B[bb, c] = G[i, c]
    return A.applyfunc(sp.expand), B.applyfunc(sp.expand)


@geometry.per_convention
def _beam_equation(convention: geometry.Convention) -> tuple[sp.Expr, ...]:
    """M, D, K, Fu, Fd of the second-order form of the linearization (26)."""
    lin = linearize(convention)
    M, D, K, Fu, Fd = lin.second_order()
    return M, D, K, Fu, Fd


@geometry.per_convention
def beam_alone(convention: geometry.Convention = geometry.WRAP_CONVENTION) -> StateSpace:
    """Eq. (28): the beam without cables (k_L = b_L = 0), inputs x and w, z_2 = x_n."""
    M, D, K, _, Fd = _beam_equation(convention)
    no_cable = {sy.k_L: 0, sy.b_L: 0}
    m = M[0, 0]
    d, kk = D[0, 0].xreplace(no_cable) / m, K[0, 0].xreplace(no_cable) / m
    # inputs x (with its rate xd) and w: F = [k, 1]/m, G = [b, 0]/m
    F = sp.Matrix([[Fd[0, 0], Fd[0, 2]]]) / m
    G = sp.Matrix([[Fd[0, 1], 0]]) / m
    A, B = _observer_form(sp.Matrix([[1]]), sp.Matrix([[d]]), sp.Matrix([[kk]]), F, G)
    return StateSpace(
        "(28) beam alone", A, B, sp.Matrix([[0, 1]]), sp.zeros(1, 2), ("z_1", "z_2"), ("x", "w")
    )


@geometry.per_convention
def position_mode(convention: geometry.Convention = geometry.WRAP_CONVENTION) -> StateSpace:
    """Eq. (31): drives in position control (phi_i prescribed), only the beam equation of (26)."""
    M, D, K, _, Fd = _beam_equation(convention)
    m = M[0, 0]
    # inputs phi1, phi2, x, w; their rates phid1, phid2, xd enter through G
    F = sp.Matrix([[-K[0, 1], -K[0, 2], Fd[0, 0], Fd[0, 2]]]) / m
    G = sp.Matrix([[-D[0, 1], -D[0, 2], Fd[0, 1], 0]]) / m
    A, B = _observer_form(
        sp.Matrix([[1]]), sp.Matrix([[D[0, 0] / m]]), sp.Matrix([[K[0, 0] / m]]), F, G
    )
    return StateSpace(
        "(31) position mode",
        A,
        B,
        sp.Matrix([[0, 1]]),
        sp.zeros(1, 4),
        ("z_11", "z_12"),
        ("phi1", "phi2", "x", "w"),
    )


@geometry.per_convention
def torque_mode(convention: geometry.Convention = geometry.WRAP_CONVENTION) -> StateSpace:
    """Eq. (35): drives in torque (current) control, the full (26), states scaled as (36)."""
    M, D, K, Fu, Fd = _beam_equation(convention)
    F = Fu.row_join(Fd[:, 0]).row_join(Fd[:, 2])
    G = sp.zeros(3, 2).row_join(Fd[:, 1]).row_join(sp.zeros(3, 1))
    A, B = _observer_form(M, D, K, F, G)
    C = sp.zeros(1, 6)
    C[0, 1] = 1 / M[0, 0]
    return StateSpace(
        "(35) torque mode",
        A,
        B,
        C,
        sp.zeros(1, 4),
        tuple(f"z_2{i}" for i in range(1, 7)),
        ("i1", "i2", "x", "w"),
    )


@geometry.per_convention
def torque_mode_physical(
    convention: geometry.Convention = geometry.WRAP_CONVENTION,
) -> StateSpace:
    """Torque mode in physical coordinates x = [x_n, phi1, phi2, xd_n, phid1, phid2].

    Inputs i1, i2, x, xd, w (the cart velocity is a separate input here)."""
    lin = linearize(convention)
    B = lin.B.row_join(lin.E)
    C = sp.zeros(1, 6)
    C[0, 0] = 1
    states = tuple(str(z) for z in lin.model.states)
    return StateSpace(
        "torque mode, physical", lin.A, B, C, sp.zeros(1, 5), states, ("i1", "i2", "x", "xd", "w")
    )


@geometry.per_convention
def position_mode_physical(
    convention: geometry.Convention = geometry.WRAP_CONVENTION,
) -> StateSpace:
    """Position mode in physical coordinates [x_n, xd_n].

    Inputs phi1, phi2, phid1, phid2, x, xd, w (the rates are separate inputs here)."""
    M, D, K, _, Fd = _beam_equation(convention)
    m = M[0, 0]
    A = sp.Matrix([[0, 1], [-K[0, 0] / m, -D[0, 0] / m]])
    row = sp.Matrix([[-K[0, 1], -K[0, 2], -D[0, 1], -D[0, 2], Fd[0, 0], Fd[0, 1], Fd[0, 2]]]) / m
    B = sp.zeros(1, 7).col_join(row)
    return StateSpace(
        "position mode, physical",
        A.applyfunc(sp.expand),
        B.applyfunc(sp.expand),
        sp.Matrix([[1, 0]]),
        sp.zeros(1, 7),
        ("x_n", "xd_n"),
        ("phi1", "phi2", "phid1", "phid2", "x", "xd", "w"),
    )


def transfer_function(ss: StateSpace, input_name: str) -> tuple[sp.Poly, sp.Poly]:
    """(numerator, denominator) of C (sI - A)^-1 B_col + D_col as polynomials in s.

    The denominator is the monic characteristic polynomial det(sI - A); the numerator is
    det(sI - A + B_col C) - det(sI - A) + D_col det(sI - A)."""
    j = ss.input_index(input_name)
    b = ss.B[:, j]
    den = ss.A.charpoly(s)
    num_full = (ss.A - b * ss.C).charpoly(s)
    num = sp.Poly(num_full.as_expr() - den.as_expr() + ss.D[0, j] * den.as_expr(), s)
    return num, sp.Poly(den.as_expr(), s)


@geometry.per_convention
def torque_coefficients(
    convention: geometry.Convention = geometry.WRAP_CONVENTION,
) -> dict[str, sp.Expr]:
    """a0...a5, c0...c4 of Eq. (37): X_n/W = (c4 s^4 + ... + c0)/(s^6 + a5 s^5 + ... + a0)."""
    num, den = transfer_function(torque_mode(convention), "w")
    out: dict[str, sp.Expr] = {}
    dc = den.all_coeffs()[::-1]  # ascending
    nc = num.all_coeffs()[::-1]
    if sp.simplify(dc[-1] - 1) != 0 or len(dc) != 7:
        raise RuntimeError("characteristic polynomial of (35) is not monic of degree 6")
    for i in range(6):
        out[f"a{i}"] = sp.expand(dc[i])
    for i in range(5):
        out[f"c{i}"] = sp.expand(nc[i]) if i < len(nc) else sp.Integer(0)
    return out


def transfer_function_expr(ss: StateSpace, input_name: str) -> sp.Expr:
    """C (sI - A)^-1 B_col as one rational expression in s."""
    num, den = transfer_function(ss, input_name)
    return num.as_expr() / den.as_expr()


def numeric_transfer(
    ss: StateSpace, input_name: str, params: dict[str, float]
) -> tuple[np.ndarray, np.ndarray]:
    """Numerator and denominator coefficients (descending powers of s) at a parameter set."""
    A, B, C, D = ss.numeric(params)
    j = ss.input_index(input_name)
    den = np.poly(A)
    num = np.poly(A - B[:, [j]] @ C) - den + D[0, j] * den
    return num, den
