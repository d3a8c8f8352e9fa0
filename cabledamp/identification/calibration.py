"""Cable-geometry calibration: a geometry (parameter-file keys) from stated eigenfrequencies.

The paper never prints its cable geometry but states what it produces (Sec. 3): 21.27 Hz /
zeta 0.4 in position mode and 6.87/0.2, 15.78/0.5, 24.95/0.6 in torque mode.

What the targets can determine.  The linear models (31), (35) see the geometry only through
L_i, cos(alpha_i) and r_i, and only in the combinations

    p_i = cos(alpha_i)^2 / L_i      (cable stiffness seen by the tip, per k_L)
    q_i = r_i^2 / L_i               (cable stiffness seen by drive i, per k_L)

(the coupling r_i cos(alpha_i)/L_i = sqrt(p_i q_i)); under the model's wrap convention the tip
pulley radius r does not enter at all.  So at most four numbers are determined, from the eight
stated ones (a least-squares fit; residuals reported).  The rest is fixed from the parameter
file: the drive-pulley radii r_1, r_2, the tip-pulley radius r and the tip height y_n (what an
experimenter measures with a ruler) are kept; then L_i = r_i^2/q_i, cos(alpha_i) = sqrt(p_i L_i)
(alpha_i in (0, pi/2): drives below the tip) and the pulley centres follow from Eq. (4) at x_n = 0:

    dx_i = L_i cos(alpha_i) + (r_i - r) sin(alpha_i)
    y_i  = y_n - L_i sin(alpha_i) + (r_i - r) cos(alpha_i)

Residuals are weighted by the stated precision: (f - f*)/f_tol and (zeta - zeta*)/zeta_tol with
defaults f_tol = 0.005 Hz, zeta_tol = 0.05 (half a unit of the last printed digit).  Computed
modes are paired with the targets in order of frequency.  A small pull (weight 1e-3) towards the
parameter file's own invariants makes an under-determined fit (e.g. position mode only) unique.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import lru_cache
from typing import Any

import numpy as np
import sympy as sp
from scipy.optimize import least_squares

from cabledamp.core.errors import InputError
from cabledamp.derivation import linearize, statespace
from cabledamp.derivation import symbols as sy
from cabledamp.derivation.modes import modes_of_matrix

GEOMETRY_KEYS: tuple[str, ...] = ("r", "r_1", "r_2", "y_n", "y_1", "y_2", "dx_1", "dx_2")
CONFIGURATIONS: tuple[str, ...] = ("position_mode", "torque_mode")

PAPER_TARGETS: dict[str, list[tuple[float, float]]] = {
    "position_mode": [(21.27, 0.4)],
    "torque_mode": [(6.87, 0.2), (15.78, 0.5), (24.95, 0.6)],
}
F_TOL, ZETA_TOL = 0.005, 0.05
PRIOR_WEIGHT = 1e-3


@lru_cache(maxsize=1)
def _state_functions() -> dict[str, Any]:
    syms = list(sy.P.values()) + list(linearize.OPERATING_POINT_SYMBOLS)
    return {
        "position_mode": sp.lambdify(syms, statespace.position_mode().A, "numpy"),
        "torque_mode": sp.lambdify(syms, statespace.torque_mode().A, "numpy"),
    }


def invariants(params: dict[str, float]) -> dict[str, float]:
    """p_1, p_2, q_1, q_2 of a parameter set (what the linear model sees of the geometry)."""
    op = linearize.operating_point_values(params)
    out = {}
    for i in (1, 2):
        L, a = op[f"L_{i}"], op[f"alpha_{i}"]
        out[f"p_{i}"] = float(np.cos(a) ** 2 / L)
        out[f"q_{i}"] = float(params[f"r_{i}"] ** 2 / L)
    return out


def _matrices_from_invariants(params: dict[str, float], inv: np.ndarray) -> dict[str, np.ndarray]:
    """State matrices for invariants (p1, p2, q1, q2): evaluated at L_i = 1, r_i = sqrt(q_i)."""
    p1, p2, q1, q2 = inv
    vals = dict(params)
    vals.update(r_1=float(np.sqrt(q1)), r_2=float(np.sqrt(q2)))
    c1, c2 = np.sqrt(min(p1, 1.0)), np.sqrt(min(p2, 1.0))
    args = [vals[k] for k in sy.P] + [1.0, 1.0, float(np.arccos(c1)), float(np.arccos(c2))]
    return {n: np.array(f(*args), dtype=float) for n, f in _state_functions().items()}


def modes_at(params: dict[str, float]) -> dict[str, list[dict[str, float]]]:
    """Oscillatory modes of position and torque mode at a parameter set."""
    inv = invariants(params)
    arr = np.array([inv["p_1"], inv["p_2"], inv["q_1"], inv["q_2"]])
    return {n: modes_of_matrix(A) for n, A in _matrices_from_invariants(params, arr).items()}


def geometry_from_invariants(
    params: dict[str, float], inv: dict[str, float], source: str = "calibration"
) -> dict[str, float]:
    """The parameter file's geometry keys for invariants, keeping r, r_1, r_2, y_n of `params`."""
    out = {k: float(params[k]) for k in ("r", "r_1", "r_2", "y_n")}
    for i in (1, 2):
        ri = params[f"r_{i}"]
        L = ri**2 / inv[f"q_{i}"]
        c2 = inv[f"p_{i}"] * L
        if not 0.0 < c2 < 1.0:
            raise InputError(
                source,
                f"r_{i}",
                f"with r_{i} = {ri:g} m the fitted stiffnesses need cos(alpha_{i})^2 = {c2:.3g}"
                f" (must lie in (0, 1)); choose a {'smaller' if c2 >= 1 else 'larger'} r_{i}",
            )
        c, sn = np.sqrt(c2), np.sqrt(1.0 - c2)
        d = ri - params["r"]
        out[f"dx_{i}"] = float(L * c + d * sn)
        out[f"y_{i}"] = float(params["y_n"] - L * sn + d * c)
    return out


@dataclass
class Calibration:
    """Result of a calibration run."""

    geometry: dict[str, float]
    invariants: dict[str, float]
    targets: dict[str, list[tuple[float, float]]]
    modes: dict[str, list[dict[str, float]]]
    residuals: list[dict[str, Any]]
    cost: float
    determined: int
    tolerances: tuple[float, float]
    notes: list[str] = field(default_factory=list)

    def as_dict(self) -> dict[str, Any]:
        """JSON form."""
        return {
            "geometry": self.geometry,
            "invariants": self.invariants,
            "targets": {k: [{"f_hz": f, "zeta": z} for f, z in v] for k, v in self.targets.items()},
            "modes": self.modes,
            "residuals": self.residuals,
            "cost": self.cost,
            "determined_combinations": self.determined,
            "tolerances": {"f_hz": self.tolerances[0], "zeta": self.tolerances[1]},
            "notes": self.notes,
        }

    @property
    def max_weighted_residual(self) -> float:
        """Largest |residual| in units of the stated precision."""
        return max(
            max(abs(r["df_hz"]) / self.tolerances[0], abs(r["dzeta"]) / self.tolerances[1])
            for r in self.residuals
        )


def check_targets(targets: dict[str, list[tuple[float, float]]], source: str) -> None:
    """Raise InputError for unknown configurations or non-physical targets."""
    if not any(targets.get(c) for c in CONFIGURATIONS):
        raise InputError(source, None, "no targets given; state position_mode or torque_mode")
    for name, modes in targets.items():
        if name not in CONFIGURATIONS:
            raise InputError(source, name, f"unknown configuration; use {CONFIGURATIONS}")
        if name == "position_mode" and len(modes) > 1:
            raise InputError(source, name, "position mode has one oscillatory mode")
        if name == "torque_mode" and len(modes) > 3:
            raise InputError(source, name, "torque mode has at most three oscillatory modes")
        for f, z in modes:
            if not (np.isfinite(f) and f > 0):
                raise InputError(source, name, f"frequency must be positive, got {f}")
            if not (np.isfinite(z) and 0 < z < 1):
                raise InputError(source, name, f"damping ratio must lie in (0, 1), got {z}")


def calibrate(
    params: dict[str, float],
    targets: dict[str, list[tuple[float, float]]] | None = None,
    f_tol: float = F_TOL,
    zeta_tol: float = ZETA_TOL,
    starts: int = 24,
    seed: int = 0,
    source: str = "targets",
) -> Calibration:
    """Fit p_i, q_i to the targets, then build the geometry (see the module doc)."""
    targets = PAPER_TARGETS if targets is None else targets
    check_targets(targets, source)
    inv0 = invariants(params)
    u_prior = np.log([inv0["p_1"], inv0["p_2"], inv0["q_1"], inv0["q_2"]])

    def residual(u: np.ndarray) -> np.ndarray:
        mats = _matrices_from_invariants(params, np.exp(u))
        out = []
        for name in CONFIGURATIONS:
            want = sorted(targets.get(name, []))
            got = modes_of_matrix(mats[name])
            for i, (f, z) in enumerate(want):
                if i < len(got):
                    out += [(got[i]["f_hz"] - f) / f_tol, (got[i]["zeta"] - z) / zeta_tol]
                else:  # the mode is overdamped here: push towards oscillation
                    out += [1e3, 1e3]
        out += list(PRIOR_WEIGHT * (u - u_prior))
        return np.array(out)

    rng = np.random.default_rng(seed)
    best = None
    for k in range(starts):
        u0 = u_prior if k == 0 else u_prior + rng.normal(scale=1.0, size=4)
        try:
            sol = least_squares(residual, u0, method="lm", max_nfev=400)
        except (ValueError, np.linalg.LinAlgError):
            continue
        if best is None or sol.cost < best.cost:
            best = sol
    if best is None:
        raise InputError(source, None, "calibration failed; check the targets")
    inv_arr = np.exp(best.x)
    inv = dict(zip(("p_1", "p_2", "q_1", "q_2"), (float(v) for v in inv_arr), strict=True))
    n_targets = sum(2 * len(targets.get(c, [])) for c in CONFIGURATIONS)
    J = best.jac[:n_targets]
    determined = int(np.linalg.matrix_rank(J, tol=1e-6 * max(1.0, np.abs(J).max())))
    geometry = geometry_from_invariants(params, inv, source)
    mats = _matrices_from_invariants(params, inv_arr)
    modes = {n: modes_of_matrix(mats[n]) for n in CONFIGURATIONS}
    rows = []
    for name in CONFIGURATIONS:
        want = sorted(targets.get(name, []))
        for i, (f, z) in enumerate(want):
            got = modes[name][i] if i < len(modes[name]) else {"f_hz": np.nan, "zeta": np.nan}
            rows.append(
                {
                    "configuration": name,
                    "f_target": f,
                    "f_hz": got["f_hz"],
                    "df_hz": got["f_hz"] - f,
                    "zeta_target": z,
                    "zeta": got["zeta"],
                    "dzeta": got["zeta"] - z,
                }
            )
    notes = [
        "the linear model sees the geometry through p_i = cos(alpha_i)^2/L_i and "
        "q_i = r_i^2/L_i only; r, r_1, r_2, y_n are kept from the parameter file",
        f"{determined} of the 4 combinations are determined by the targets",
    ]
    return Calibration(
        geometry,
        inv,
        {k: sorted(v) for k, v in targets.items()},
        modes,
        rows,
        float(best.cost),
        determined,
        (f_tol, zeta_tol),
        notes,
    )
