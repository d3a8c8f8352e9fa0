"""The nonlinear model, Eqs. (1)-(6), as one symbolic model value.

The free-body route of the paper (Fig. 3): three bodies (rotor 1, rotor 2, beam tip of
equivalent mass m) with coordinates phi1, phi2, x_n.  Each body's balance, Eq. (1), is

    mass_j * (d/dt) speed_j = sum of the generalized-force terms acting on coordinate j

where the terms are written with the intermediate quantities of Eqs. (2)-(6) (cable forces F_i,
beam force F, drive torques M_i, cable angles alpha_i), whose definitions the model value keeps
separately.  A named effect (`cabledamp.derivation.effects`) extends the value by adding terms,
coordinates, first-order states, parameters, or by wrapping a definition - never by editing this
module.  The value holds no numbers: parameters stay symbols until a stage substitutes them.

Besides the equations the value holds the output map of the measurement: the recorded x_n as an
expression of the state x_n and parameters (`Model.recorded_x_n`, x_n itself by default; a
tracker's gain error, nonlinearity and offset add to it), and the delays of recorded outputs
(`Model.output_delays`: the map acts on the delayed x_n).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, field, replace
from typing import Any

import sympy as sp

from cabledamp.derivation import geometry
from cabledamp.derivation import symbols as s


@dataclass(frozen=True)
class Term:
    """One generalized-force contribution: ``expr`` acting on coordinate ``coord``."""

    name: str
    coord: sp.Symbol
    expr: sp.Expr


@dataclass(frozen=True, eq=False)
class Model:
    """A symbolic model value: states, inputs, parameters and equations (no numbers).

    Compared and hashed by identity, so that the numeric functions built from one model value
    are cached on it (`functools.cache`); `paper_model` and `with_effects` return shared values.
    """

    coords: tuple[sp.Symbol, ...]
    speeds: tuple[sp.Symbol, ...]
    masses: tuple[sp.Expr, ...]
    terms: tuple[Term, ...]
    definitions: dict[sp.Symbol, sp.Expr]
    inputs: tuple[sp.Symbol, ...]
    disturbances: tuple[sp.Symbol, ...]
    params: tuple[sp.Symbol, ...]
    extra_states: tuple[sp.Symbol, ...] = ()
    extra_rates: tuple[sp.Expr, ...] = ()
    output_delays: dict[str, sp.Symbol] = field(default_factory=dict)
    effects: tuple[str, ...] = ()
    recorded_x_n: sp.Expr = s.x_n

    # --- the measurement --------------------------------------------------------------
    def outputs(self) -> sp.Matrix:
        """y = [x_n as recorded, phi1, phi2]: the output map of the measured states (before
        the delays of `output_delays`, which act on the state x_n)."""
        return sp.Matrix([self.recorded_x_n, s.phi1, s.phi2])

    def check_output_map(self) -> None:
        """The recorded x_n depends on the state x_n and the parameters only."""
        allowed = {s.x_n, *self.params}
        extra = self.recorded_x_n.free_symbols - allowed
        if extra:
            names = ", ".join(sorted(str(z) for z in extra))
            raise ValueError(f"the recorded x_n may depend on x_n and parameters only, not {names}")

    # --- the state vector -------------------------------------------------------------
    @property
    def states(self) -> tuple[sp.Symbol, ...]:
        """x = [x_n, phi1, phi2, xd_n, phid1, phid2, then the states effects add]."""
        base_q, base_v = self.coords[:3], self.speeds[:3]
        extra = []
        for q, v in zip(self.coords[3:], self.speeds[3:], strict=True):
            extra += [q, v]
        return tuple(base_q) + tuple(base_v) + tuple(extra) + self.extra_states

    @property
    def effect_params(self) -> tuple[sp.Symbol, ...]:
        """Parameters an effect added after the parameter file's 19 base keys."""
        return self.params[len(s.P) :]

    # --- equations --------------------------------------------------------------------
    def expand(self, expr: sp.Expr) -> sp.Expr:
        """Substitute the definitions (Eqs. (2)-(6)) until only states, inputs, parameters stay."""
        for _ in range(len(self.definitions) + 1):
            new = expr.xreplace(self.definitions)
            if new == expr:
                return new
            expr = new
        raise RuntimeError("definitions of the model value are cyclic")

    def generalized_force(self, coord: sp.Symbol) -> sp.Expr:
        """Right-hand side of Eq. (1) for one coordinate (sum of its terms, unexpanded)."""
        return sp.Add(*[t.expr for t in self.terms if t.coord == coord])

    def rates(self) -> dict[sp.Symbol, sp.Expr]:
        """d/dt of every state, in terms of states, inputs, disturbances and parameters."""
        out: dict[sp.Symbol, sp.Expr] = {}
        for q, v, mass in zip(self.coords, self.speeds, self.masses, strict=True):
            out[q] = v
            out[v] = self.expand(self.generalized_force(q)) / mass
        for z, rate in zip(self.extra_states, self.extra_rates, strict=True):
            out[z] = self.expand(rate)
        return out

    def rhs(self) -> sp.Matrix:
        """xdot = f(x, u, d, p) in the order of `states`."""
        rates = self.rates()
        return sp.Matrix([rates[z] for z in self.states])

    def quantity(self, sym: sp.Symbol) -> sp.Expr:
        """A defined quantity (e.g. the cable force F_1) expanded to states and parameters."""
        return self.expand(sym)

    def with_changes(self, **changes: Any) -> Model:
        """A copy with some fields replaced (used by effects)."""
        return replace(self, **changes)


@functools.cache
def paper_model(convention: geometry.Convention = geometry.WRAP_CONVENTION) -> Model:
    """Eqs. (1)-(6): the model of the stand as printed, with the exact geometry (3)-(5)."""
    definitions: dict[sp.Symbol, sp.Expr] = {
        # Eq. (4): free cable lengths and angles
        s.L1: geometry.free_length(1),
        s.L2: geometry.free_length(2),
        s.alpha1: geometry.cable_angle(1),
        s.alpha2: geometry.cable_angle(2),
        # Eqs. (3), (5): extensions and their rates
        s.xi1: geometry.extension(1, convention),
        s.xi2: geometry.extension(2, convention),
        s.xid1: geometry.extension_rate(1, convention),
        s.xid2: geometry.extension_rate(2, convention),
        # Eq. (2): cable forces (k_1 = k_2 = k_L, b_1 = b_2 = b_L) and the beam force
        s.F1: s.k_L / s.L1 * s.xi1 + s.b_L / s.L1 * s.xid1,
        s.F2: s.k_L / s.L2 * s.xi2 + s.b_L / s.L2 * s.xid2,
        s.F_beam: s.k * (s.x_n - s.x) + s.b * (s.xd_n - s.xd),
        # Eq. (6): drive torques
        s.M1: s.k_t1 * s.i1,
        s.M2: s.k_t2 * s.i2,
    }
    terms = (
        # Eq. (1), rotor 1: I_1 phi1'' = M_1 - F_1 r_1 - b_M1 phi1'
        Term("drive_torque_1", s.phi1, s.M1),
        Term("cable_1_on_drive", s.phi1, -s.F1 * s.r_1),
        Term("bearing_damping_1", s.phi1, -s.b_M1 * s.phid1),
        # Eq. (1), rotor 2: I_2 phi2'' = M_2 + F_2 r_2 - b_M2 phi2'
        Term("drive_torque_2", s.phi2, s.M2),
        Term("cable_2_on_drive", s.phi2, s.F2 * s.r_2),
        Term("bearing_damping_2", s.phi2, -s.b_M2 * s.phid2),
        # Eq. (1), beam: m x_n'' = -F + F_2 cos(alpha_2) - F_1 cos(alpha_1) (+ tip force w)
        Term("beam_force", s.x_n, -s.F_beam),
        Term("cable_2_on_tip", s.x_n, s.F2 * sp.cos(s.alpha2)),
        Term("cable_1_on_tip", s.x_n, -s.F1 * sp.cos(s.alpha1)),
        Term("tip_force", s.x_n, s.w),
    )
    return Model(
        coords=(s.x_n, s.phi1, s.phi2),
        speeds=(s.xd_n, s.phid1, s.phid2),
        masses=(s.m, s.I_1, s.I_2),
        terms=terms,
        definitions=definitions,
        inputs=(s.i1, s.i2),
        disturbances=(s.x, s.xd, s.w),
        params=tuple(s.P.values()),
    )
