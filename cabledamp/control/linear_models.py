"""The linear models of the stand and its embedded controller, for export and the API.

Models (deviations from the preloaded rest state, the operating point of Sec. 3; SI units):

* ``position``: Eq. (31) in physical coordinates, states [x_n, q] (q = xd_n - D_phi phi - D_x x),
  inputs [phi1, phi2, x, w], output x_n; continuous time.
* ``torque``: Eq. (35) in physical coordinates, states [x_n, phi1, phi2, xd_n, phid1, phid2],
  inputs [i1, i2, x, xd, w], outputs [x_n, phi1, phi2]; continuous time.
* ``controller``: the embedded discrete controller (the function of ``controller.c``) about its
  running operating point (started, no fault, limits inactive): inputs [x_n, phi1, phi2, x],
  outputs the commanded [i1, i2], states the observer, the commands on their way and the
  previous cart position (the fault and start-up bookkeeping held); sample time Ts.  Taken from
  the CasADi function itself (Jacobians), not retyped.
* ``closed-loop``: the design plant (torque mode, with the current-loop lag when the set has
  it) sampled with zero-order hold at Ts, the commanded currents reaching it ``n_delay``
  samples later, under that controller: input w, outputs [x_n, commanded i1, i2].

Each file holds A, B, C, D, dt (0: continuous), the state, input and output names, and the
operating point.  In Python, `cabledamp.api.linear_models` returns the same models as
python-control ``StateSpace`` objects with these signal names.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from cabledamp.core.errors import InputError

MODELS: tuple[str, ...] = ("position", "torque", "controller", "closed-loop")


@dataclass(frozen=True)
class Linear:
    """One linear model: x' = A x + B u (or x[k+1] = ...), y = C x + D u; dt = 0: continuous."""

    name: str
    A: Any
    B: Any
    C: Any
    D: Any
    dt: float
    states: tuple[str, ...]
    inputs: tuple[str, ...]
    outputs: tuple[str, ...]
    operating_point: dict[str, Any] = field(default_factory=dict)
    description: str = ""

    def as_dict(self) -> dict[str, Any]:
        """Plain values (lists) for JSON."""
        return {
            "model": self.name,
            "description": self.description,
            "dt": self.dt,
            "A": self.A.tolist(),
            "B": self.B.tolist(),
            "C": self.C.tolist(),
            "D": self.D.tolist(),
            "states": list(self.states),
            "inputs": list(self.inputs),
            "outputs": list(self.outputs),
            "operating_point": self.operating_point,
        }


def linear_systems(params: dict[str, float], which: tuple[str, ...] = MODELS) -> dict[str, Linear]:
    """The requested linear models of a parameter set (see the module text)."""
    import numpy as np

    from cabledamp.control import design as cd

    unknown = [w for w in which if w not in MODELS]
    if unknown:
        raise InputError("--model", None, f"'{unknown[0]}' is not one of {', '.join(MODELS)}")
    op = cd.operating_point(params)
    point = {"x": op.x.tolist(), "u": op.u.tolist(), "F_pre": op.F_pre}
    torque = cd.torque_mode(params, op)
    out: dict[str, Linear] = {}
    if "position" in which:
        pos = cd.position_mode(torque)
        out["position"] = Linear(
            "position",
            pos.A,
            np.hstack([pos.B, pos.E]),
            pos.C,
            np.zeros((1, 4)),
            0.0,
            pos.states,
            (*pos.inputs, *pos.disturbances),
            pos.outputs,
            point,
            "Eq. (31), drives in position mode, physical coordinates",
        )
    if "torque" in which:
        C = np.eye(6)[:3]
        out["torque"] = Linear(
            "torque",
            torque.A,
            np.hstack([torque.B, torque.E]),
            C,
            np.zeros((3, 5)),
            0.0,
            torque.states,
            (*torque.inputs, *torque.disturbances),
            ("x_n", "phi1", "phi2"),
            point,
            "Eq. (35), drives in torque mode, physical coordinates",
        )
    if "controller" in which or "closed-loop" in which:
        ctrl, design = controller_linear(params)
        if "controller" in which:
            out["controller"] = ctrl
        if "closed-loop" in which:
            out["closed-loop"] = closed_loop_linear(ctrl, design)
    return out


def controller_linear(params: dict[str, float]) -> tuple[Linear, Any]:
    """The controller function linearized about its running operating point ``s_op``.

    Kept: the states of the linear controller, the observer (zhat, what), the commands on their
    way and the previous cart position; the fault and start-up bookkeeping after them (previous
    encoder readings, stuck-encoder travel, fault counters, start-up references, started) is
    held at its running value, which is exact to first order: each held state is either
    constant (the references, their deviation zero) or has no first-order effect on u and on
    the kept states (checked here).
    """
    import casadi as ca
    import numpy as np

    from cabledamp.control.embedded import Y_NAMES, design_embedded_controller
    from cabledamp.numerics.controller_functions import controller_function

    design = design_embedded_controller(params)
    names = design.s_names
    fn = controller_function(design)
    y, s = ca.SX.sym("y", 4), ca.SX.sym("s", len(design.s))
    u, s_next = fn.step(y, s)
    jac = ca.Function(
        "controller_linearization",
        [y, s],
        [ca.jacobian(s_next, s), ca.jacobian(s_next, y)]
        + [ca.jacobian(u, s), ca.jacobian(u, y), u],
    )
    y_op = design.linear.y_op
    s_op = np.asarray(design.s_op, float)
    A, B, C, D, u_op = (np.array(m) for m in jac(y_op, s_op))
    keep = design.info.layout.linear
    n_keep = keep.stop
    held = slice(n_keep, None)
    constant = (
        np.all(A[held, held] == np.eye(len(names) - n_keep), axis=1)
        & np.all(A[held, keep] == 0.0, axis=1)
        & np.all(B[held] == 0.0, axis=1)
    )
    no_effect = np.all(A[keep, held] == 0.0, axis=0) & np.all(C[:, held] == 0.0, axis=0)
    if not np.all(constant | no_effect):
        bad = [q for q, ok in zip(names[n_keep:], constant | no_effect, strict=True) if not ok]
        raise RuntimeError(f"controller state(s) {', '.join(bad)} take part in the linear loop")
    lin = Linear(
        "controller",
        A[keep, keep],
        B[keep],
        C[:, keep],
        D,
        float(design.Ts),
        names[:n_keep],
        Y_NAMES,
        ("i1", "i2"),
        {"y": y_op.tolist(), "u": u_op.ravel().tolist(), "s": s_op.tolist(), "s_names": names},
        "the embedded discrete controller (controller.c) about its running operating point",
    )
    return lin, design


def closed_loop_linear(ctrl: Linear, design: Any) -> Linear:
    """The sampled plant with the I/O delay (`loop.delayed_plant`) under the controller."""
    import numpy as np

    from cabledamp.control.loop import delayed_plant

    P = delayed_plant(design)
    Ap, Bp, Cp = P.A, P.B, P.C
    meas = [ctrl.inputs.index(q) for q in P.outputs]  # the cart input x stays at rest
    Dy, By = ctrl.D[:, meas], ctrl.B[:, meas]
    A = np.block([[Ap + Bp @ Dy @ Cp, Bp @ ctrl.C], [By @ Cp, ctrl.A]])
    B = np.vstack([P.E_w[:, None], np.zeros((ctrl.A.shape[0], 1))])
    C = np.vstack([np.eye(A.shape[0])[:1], np.hstack([Dy @ Cp, ctrl.C])])
    return Linear(
        "closed-loop",
        A,
        B,
        C,
        np.zeros((3, 1)),
        ctrl.dt,
        (*P.states, *(f"s_{q}" for q in ctrl.states)),
        ("w",),
        ("x_n", *ctrl.outputs),
        {"x": design.linear.plant.x_op.tolist(), "u": design.u_pre.tolist()},
        f"plant (zero-order hold at Ts, {design.n_delay} sample(s) of I/O delay) under the "
        "embedded controller",
    )
