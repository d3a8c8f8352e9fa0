"""Symbols of the model: coordinates, inputs, disturbances and the parameter file's base keys.

Names follow the paper (Fig. 2-3) and the documented interfaces: state x = [x_n, phi1, phi2,
xd_n, phid1, phid2], input u = [i1, i2], disturbance d = [x, xd, w], parameters p in the
documented order.
"""

from __future__ import annotations

import sympy as sp

from cabledamp.core.params import PARAMETER_NAMES

# generalized coordinates and their rates
x_n, phi1, phi2 = sp.symbols("x_n phi1 phi2", real=True)
xd_n, phid1, phid2 = sp.symbols("xd_n phid1 phid2", real=True)
# inputs (drive currents) and disturbances (cart position, cart velocity, tip force)
i1, i2 = sp.symbols("i1 i2", real=True)
x, xd, w = sp.symbols("x xd w", real=True)

# base parameters, one symbol per key, in the documented order
P: dict[str, sp.Symbol] = {name: sp.Symbol(name, real=True) for name in PARAMETER_NAMES}
m, k, b = P["m"], P["k"], P["b"]
k_L, b_L = P["k_L"], P["b_L"]
I_1, I_2, b_M1, b_M2, k_t1, k_t2 = (P[n] for n in ("I_1", "I_2", "b_M1", "b_M2", "k_t1", "k_t2"))
r, r_1, r_2 = P["r"], P["r_1"], P["r_2"]
y_n, y_1, y_2, dx_1, dx_2 = (P[n] for n in ("y_n", "y_1", "y_2", "dx_1", "dx_2"))

# intermediate quantities (defined in the model value's `definitions`)
L1, L2, alpha1, alpha2 = sp.symbols("L_1 L_2 alpha_1 alpha_2", real=True)
xi1, xi2, xid1, xid2 = sp.symbols("xi_1 xi_2 xid_1 xid_2", real=True)
F1, F2, F_beam = sp.symbols("F_1 F_2 F", real=True)
M1, M2 = sp.symbols("M_1 M_2", real=True)
