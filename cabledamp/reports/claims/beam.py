"""Eqs. (7)-(13): the beam numbers recomputed from the paper's printed readings (Sec. 2.1.1)."""

from __future__ import annotations

import math

from cabledamp.core.params import Params
from cabledamp.derivation import beam
from cabledamp.reports.claims import Claim

# printed readings of Fig. 5 and Sec. 2.1.1
DT_TWO_PERIODS = 0.185  # s
SIGNAL_1, SIGNAL_2, SIGNAL_MEAN = 608e-3, 88e-3, 4.42e-3  # V
DT_SIG = 6.28  # s
E_MODULUS, J_AREA, L_BEAM = 70e9, 1.88e-8, 0.95  # Pa, m^4, m


def claims(params: Params) -> list[Claim]:
    """The beam chain (7) -> (13) from the readings, at the paper's printed digits."""
    f_d = 2.0 / DT_TWO_PERIODS
    delta = math.log((SIGNAL_1 - SIGNAL_MEAN) / (SIGNAL_2 - SIGNAL_MEAN))
    zeta = beam.damping_from_decrement(delta, f_d, DT_SIG)
    f = beam.undamped_frequency(f_d, zeta)
    k = beam.cantilever_stiffness(E_MODULUS, J_AREA, L_BEAM)
    m, b = beam.mass_and_damping(k, f, zeta)
    return [
        Claim("Eq. (7)", "f_beam_d", 10.8108, f_d, "Hz", digits=6),
        Claim("Eq. (8)", "log decrement delta", 1.977, delta, "", digits=4),
        Claim("Eq. (9)", "zeta", 4.635e-3, zeta, "", digits=4),
        Claim("Eq. (10)", "f_beam", 10.8109, f, "Hz", digits=6),
        Claim("Eq. (11)", "k", 4604.75, k, "N/m", digits=6),
        Claim("Eq. (13)", "m", 0.998, m, "kg", digits=3),
        Claim("Eq. (13)", "b", 0.63, b, "N s/m", digits=2),
    ]
