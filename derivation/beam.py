"""Beam identification formulas, Eqs. (7)-(13) of Sec. 2.1.1."""

from __future__ import annotations

import math


def damping_from_decrement(delta: float, f_d: float, dt_sig: float) -> float:
    """Eqs. (8)-(9): kappa = delta / (2 pi f_d dt_sig), zeta = kappa / sqrt(kappa^2 + 1)."""
    kappa = delta / (2.0 * math.pi * f_d * dt_sig)
    return kappa / math.sqrt(kappa**2 + 1.0)


def undamped_frequency(f_d: float, zeta: float) -> float:
    """Eq. (10): f = f_d / sqrt(1 - zeta^2)."""
    return f_d / math.sqrt(1.0 - zeta**2)


def cantilever_stiffness(E: float, J: float, L: float) -> float:
    """Eq. (11): k = 3 E J / L^3."""
    return 3.0 * E * J / L**3


def mass_and_damping(k: float, f: float, zeta: float) -> tuple[float, float]:
    """Eq. (13): m = k / (2 pi f)^2, b = 2 zeta (2 pi f) m."""
    omega = 2.0 * math.pi * f
    m = k / omega**2
    return m, 2.0 * zeta * omega * m
