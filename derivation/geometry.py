"""Exact cable geometry, Eqs. (3)-(5), and its reachability check.

Eq. (4) gives the free cable length L_i (tangent between the drive pulley of radius r_i and the
tip pulley of radius r) and the cable angle alpha_i = beta_i + gamma_i.  Eq. (3) adds the cable
wound on the pulleys, (r - r_i)(alpha_i - alpha_i0), and the drive rotation.

Sign convention.  With alpha_i as printed in (4), the printed wrap term of (3) does *not*
linearize to (24): the exact derivative of L_1 + (r - r_1) alpha_1 with respect to x_n is not
cos(alpha_1).  The wrap term (r_i - r)(alpha_i - alpha_i0) does: then d xi_1/d x_n = cos(alpha_1)
and d xi_2/d x_n = -cos(alpha_2) exactly, i.e. the tip motion projected on the cable direction,
which is what a cable wrapped on two pulleys does.  The model uses that convention
(``WRAP_CONVENTION = "projection"``); ``cabledamp check-appendix`` reports the printed one.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from typing import Literal, TypeVar

import sympy as sp

from cabledamp.core.errors import InputError
from cabledamp.derivation import symbols as s

Convention = Literal["projection", "printed"]
WRAP_CONVENTION: Convention = "projection"
T = TypeVar("T")


def per_convention(fn: Callable[[Convention], T]) -> Callable[..., T]:
    """Cache a derivation once per wrap convention (``f()`` and ``f("projection")`` share it)."""
    cached = functools.lru_cache(maxsize=4)(fn)

    @functools.wraps(fn)
    def wrapper(convention: Convention = WRAP_CONVENTION) -> T:
        return cached(convention)

    return wrapper


def free_length(side: int, xn: sp.Expr = s.x_n) -> sp.Expr:
    """L_i of Eq. (4) as a function of the tip position."""
    if side == 1:
        return sp.sqrt((xn + s.dx_1) ** 2 + (s.y_n - s.y_1) ** 2 - (s.r_1 - s.r) ** 2)
    return sp.sqrt((s.dx_2 - xn) ** 2 + (s.y_n - s.y_2) ** 2 - (s.r_2 - s.r) ** 2)


def cable_angle(side: int, xn: sp.Expr = s.x_n) -> sp.Expr:
    """alpha_i of Eq. (4): beta_i + gamma_i."""
    if side == 1:
        beta = sp.atan((s.y_n - s.y_1) / (xn + s.dx_1))
        return beta + sp.atan((s.r_1 - s.r) / free_length(1, xn))
    beta = sp.atan((s.y_n - s.y_2) / (s.dx_2 - xn))
    return beta + sp.atan((s.r_2 - s.r) / free_length(2, xn))


def wrap_coefficient(side: int, convention: Convention = WRAP_CONVENTION) -> sp.Expr:
    """Coefficient of (alpha_i - alpha_i0) in Eq. (3) under the chosen sign convention."""
    ri = s.r_1 if side == 1 else s.r_2
    return (s.r - ri) if convention == "printed" else (ri - s.r)


def extension(side: int, convention: Convention = WRAP_CONVENTION) -> sp.Expr:
    """Cable extension xi_i of Eq. (3): zero at x_n = 0, phi_i = 0."""
    L = free_length(side)
    a = cable_angle(side)
    L0 = L.subs(s.x_n, 0)
    a0 = a.subs(s.x_n, 0)
    wrap = wrap_coefficient(side, convention) * (a - a0)
    if side == 1:
        return L - L0 + wrap + s.phi1 * s.r_1
    return L - L0 + wrap - s.phi2 * s.r_2


def extension_rate(side: int, convention: Convention = WRAP_CONVENTION) -> sp.Expr:
    """Eq. (5): the time derivative of xi_i along x_n(t), phi_i(t)."""
    xi = extension(side, convention)
    return (
        sp.diff(xi, s.x_n) * s.xd_n + sp.diff(xi, s.phi1) * s.phid1 + sp.diff(xi, s.phi2) * s.phid2
    )


def check_reachable(params: dict[str, float], source: str) -> None:
    """Raise InputError when a cable cannot reach the tip pulley (radicand of Eq. (4) <= 0)."""
    for side, (dx, y, ri) in ((1, ("dx_1", "y_1", "r_1")), (2, ("dx_2", "y_2", "r_2"))):
        if not all(key in params for key in (dx, y, ri, "y_n", "r")):
            continue
        rad = params[dx] ** 2 + (params["y_n"] - params[y]) ** 2 - (params[ri] - params["r"]) ** 2
        if rad <= 0.0:
            raise InputError(
                source,
                dx,
                f"cable {side} cannot reach the tip pulley (negative radicand in Eq. (4)); "
                f"move drive {side} further away or reduce |{ri} - r|",
            )
