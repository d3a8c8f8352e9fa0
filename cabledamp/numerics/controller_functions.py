"""``cabledamp_controller_step(y, s) -> (u, s_next, fault)`` from the embedded controller design.

The design (`cabledamp.control.embedded.design_embedded_controller`) is a sympy value:
measured outputs ``y`` = [x_n, phi1, phi2, x] (four symbols), controller states ``s``, commanded
currents ``u`` (two expressions of y and s, preload, limits and fault handling included),
``s_next`` (the state update over one sample of ``Ts`` seconds) and ``fault`` ([flag of the
sample, faulty samples so far]).  It is translated with
`codegen.casadi_functions.to_casadi`, never retyped.  Two CasADi functions: ``step`` (y, s) ->
(u, s_next) (the fault counter is part of s, so the fault handling is in it too), and
``step_fault`` (y, s) -> (u, s_next, fault), the generated C's ``cabledamp_controller_step``.

`with_io_delay` puts the I/O delay behind ``step``: the currents reach the drives ``n_delay``
samples after the measurement they are computed from, held over each sample, the preload until
the first arrives.  The closed loops of `cabledamp.control.embedded_loop` (``simulate_embedded``,
the fits) and the closed-loop FMU both run that one function.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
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


def with_io_delay(
    ctrl: ControllerFunction, n_delay: int | None = None, name: str | None = None
) -> ControllerFunction:
    """The controller as the drives see it: (y, [s; u_way]) -> (u, [s_next; u_way_next]).

    ``u_way`` holds the ``n_delay`` (default the design's) commands on their way to the drives,
    newest first, [i1, i2] each; ``u`` is the oldest, the current the drives receive over the
    coming sample, and the command of this sample enters ``u_way``.  ``s0`` gains the preload
    ``u_pre`` per delayed sample (what the drives carry until the first command arrives).  No
    delay: ``ctrl`` itself.  ``step_fault`` is not carried over (the fault flag is of the
    controller, not of the line to the drives)."""
    nio = int(ctrl.info.n_delay) if n_delay is None else int(n_delay)
    if nio < 0:
        raise ValueError(f"the I/O delay is a number of samples >= 0, got {nio}")
    if nio == 0:
        return ctrl
    ns, nu = len(ctrl.s0), ctrl.step.size1_out(0)
    y = ca.SX.sym("y", ctrl.step.size1_in(0))
    z = ca.SX.sym("s", ns + nu * nio)
    way = z[ns:]
    u_cmd, s_next = ctrl.step(y, z[:ns])
    u = way[nu * (nio - 1) :]
    way_next = ca.vertcat(u_cmd, way[: nu * (nio - 1)])
    f = ca.Function(
        name or ctrl.step.name(),
        [y, z],
        [u, ca.vertcat(s_next, way_next)],
        ["y", "s"],
        ["u", "s_next"],
    )
    u_pre = tuple(float(v) for v in ctrl.info.u_pre)
    if len(u_pre) != nu:
        raise ValueError(f"the preload has {len(u_pre)} currents, the controller commands {nu}")
    return replace(
        ctrl,
        step=f,
        s0=ctrl.s0 + u_pre * nio,
        fingerprint=ctrl.fingerprint + repr(("io_delay", nio, u_pre)),
        step_fault=None,
    )
