"""Modal table: eigenfrequencies and damping ratios of the linear models (Sec. 3).

Convention: for an eigenvalue lambda of A, f_hz = |lambda| / (2 pi) (the undamped natural
frequency) and zeta = -Re(lambda) / |lambda|.  An oscillatory mode is a complex pair (Im != 0);
it is listed once.  Lists are sorted by f_hz.  Real eigenvalues (overdamped motions) are
returned separately by `real_poles`.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from cabledamp.derivation import statespace


def _split(ev: np.ndarray, tol: float = 1e-9) -> tuple[list[complex], list[float]]:
    osc = [complex(e) for e in ev if e.imag > tol * max(1.0, abs(e))]
    real = [float(e.real) for e in ev if abs(e.imag) <= tol * max(1.0, abs(e))]
    return osc, real


def modes_of_eigenvalues(ev: np.ndarray) -> list[dict[str, float]]:
    """Oscillatory modes {f_hz, zeta} of a set of eigenvalues, sorted by f_hz."""
    osc, _ = _split(np.asarray(ev, dtype=complex))
    out = [{"f_hz": abs(e) / (2 * np.pi), "zeta": -e.real / abs(e)} for e in osc]
    return sorted(out, key=lambda d: d["f_hz"])


def modes_of_matrix(A: np.ndarray) -> list[dict[str, float]]:
    """Oscillatory modes of a state matrix."""
    return modes_of_eigenvalues(np.linalg.eigvals(np.asarray(A, dtype=float)))


def modes_of_polynomial(coeffs: np.ndarray) -> list[dict[str, float]]:
    """Oscillatory modes of the roots of a characteristic polynomial (descending powers)."""
    return modes_of_eigenvalues(np.roots(np.asarray(coeffs, dtype=float)))


def real_poles(A: np.ndarray) -> list[float]:
    """Real eigenvalues of a state matrix (overdamped motions), ascending."""
    return sorted(_split(np.linalg.eigvals(np.asarray(A, dtype=float)))[1])


def state_matrices(params: dict[str, float]) -> dict[str, np.ndarray]:
    """A of (28), (31), (35) at a parameter set (the paper's realizations)."""
    return {
        "beam": statespace.beam_alone().numeric(params)[0],
        "position_mode": statespace.position_mode().numeric(params)[0],
        "torque_mode": statespace.torque_mode().numeric(params)[0],
    }


def modal_table(params: dict[str, float]) -> dict[str, Any]:
    """{"beam", "position_mode", "torque_mode"}: lists of {f_hz, zeta}; "real_poles" besides."""
    mats = state_matrices(params)
    out: dict[str, Any] = {name: modes_of_matrix(A) for name, A in mats.items()}
    out["real_poles"] = {name: real_poles(A) for name, A in mats.items()}
    out["convention"] = "f_hz = |lambda|/(2 pi), zeta = -Re(lambda)/|lambda|, sorted by f_hz"
    return out
