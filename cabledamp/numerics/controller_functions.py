"""``cabledamp_controller_step(y, s) -> (u, s_next, fault)`` from the embedded controller design.

The design (`cabledamp.control.embedded.design_embedded_controller`) is a sympy value:
measured outputs ``y`` = [x_n, phi1, phi2, x] (four symbols), controller states ``s``, commanded
currents ``u`` (two expressions of y and s, preload, limits and fault handling included),
``s_next`` (the state update over one sample of ``Ts`` seconds) and ``fault`` ([flag of the
sample, faulty samples so far]).  It is translated with
`codegen.casadi_functions.to_casadi`, never retyped.  Two CasADi functions: ``step`` (y, s) ->
(u, s_next), which the FMU's closed loop calls (the fault counter is part of s, so the fault
handling is in it too), and ``step_fault`` (y, s) -> (u, s_next, fault), the generated C's
``cabledamp_controller_step``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import casadi as ca
import sympy as sp

from cabledamp.core.controller_info import ControllerInfo
from cabledamp.numerics.casadi_functions import to_casadi

CONTROLLER_NAME = "cabledamp_controller_step"


@dataclass(frozen=True)
class ControllerFunction:
    """The CasADi function of ``controller.c`` with its sample time and initial state."""

    step: ca.Function
    Ts: float
    s0: tuple[float, ...]
    fingerprint: str  # sympy srepr of the design's expressions (content hash input)
    info: ControllerInfo  # the design's data (operating point, gains, ...)
    step_fault: ca.Function | None = None  # (y, s) -> (u, s_next, fault)


def _exprs(values: Any) -> list[sp.Expr]:
    return [sp.sympify(v) for v in (list(values) if values is not None else [])]


def controller_function(design: Any, name: str = CONTROLLER_NAME) -> ControllerFunction:
    """Translate an ``EmbeddedController`` (fields Ts, y, s, u, s_next, s0) to CasADi."""
    y_syms = list(design.y)
    s_syms = list(design.s)
    u_exprs = _exprs(design.u)
    s_next = _exprs(design.s_next)
    if len(y_syms) != 4:
        raise ValueError(f"the embedded controller must measure 4 outputs, got {len(y_syms)}")
    if len(u_exprs) != 2:
        raise ValueError(f"the embedded controller must command 2 currents, got {len(u_exprs)}")
    if len(s_next) != len(s_syms):
        raise ValueError("s_next must have one expression per controller state")
    s0 = tuple(float(v) for v in design.s0)
    if len(s0) != len(s_syms):
        raise ValueError("s0 must have one value per controller state")
    Ts = float(design.Ts)
    if not Ts > 0.0:
        raise ValueError(f"the controller sample time must be positive, got {Ts!r}")
    y = ca.SX.sym("y", len(y_syms))
    s = ca.SX.sym("s", len(s_syms))
    values = ca.vertsplit(y) + (ca.vertsplit(s) if s_syms else [])
    fault = _exprs(getattr(design, "fault", ()))
    out = to_casadi(u_exprs + s_next + fault, y_syms + s_syms, values)
    u = ca.vertcat(*out[:2])
    ns = len(s_syms)
    sn = ca.vertcat(*out[2 : 2 + ns]) if s_syms else ca.SX(0, 1)
    f = ca.Function(name, [y, s], [u, sn], ["y", "s"], ["u", "s_next"])
    f3 = None
    if fault:
        fo = ca.vertcat(*out[2 + ns :])
        f3 = ca.Function(name, [y, s], [u, sn, fo], ["y", "s"], ["u", "s_next", "fault"])
    fingerprint = sp.srepr(
        (tuple(y_syms), tuple(s_syms), tuple(u_exprs), tuple(s_next), tuple(fault))
    )
    info = design.info
    return ControllerFunction(f, Ts, s0, fingerprint + repr((Ts, s0)), info, f3)
