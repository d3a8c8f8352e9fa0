"""``cabledamp export-linear``: the linear models as JSON, MATLAB ``.mat`` or NumPy ``.npz``.

Models (deviations from the preloaded rest state, the operating point of Sec. 3; SI units):

* ``position``: Eq. (31) in physical coordinates, states [x_n, q] (q = xd_n - D_phi phi - D_x x),
  inputs [phi1, phi2, x, w], output x_n; continuous time.
* ``torque``: Eq. (35) in physical coordinates, states [x_n, phi1, phi2, xd_n, phid1, phid2],
  inputs [i1, i2, x, xd, w], outputs [x_n, phi1, phi2]; continuous time.
* ``controller``: the embedded discrete controller (the function of ``controller.c``) about its
  operating point, limits inactive: inputs [x_n, phi1, phi2, x], outputs [i1, i2], its internal
  states; sample time Ts.  Taken from the CasADi function itself (Jacobians), not retyped.
* ``closed-loop``: the torque-mode plant sampled with zero-order hold at Ts under that
  controller: input w, outputs [x_n, i1, i2].

Each file holds A, B, C, D, dt (0: continuous), the state, input and output names, and the
operating point.  In Python, `cabledamp.api.linear_models` returns the same models as
python-control ``StateSpace`` objects with these signal names.
"""

from __future__ import annotations

import argparse
import io
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from cabledamp.commands.common import (
    OUTPUT_FILE,
    add_json_option,
    add_params_option,
    add_path_option,
    params_from,
    write_json,
)
from cabledamp.core.errors import InputError

MODELS: tuple[str, ...] = ("position", "torque", "controller", "closed-loop")
FORMATS: tuple[str, ...] = ("json", "mat", "npz")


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
            pos["A"],
            np.hstack([pos["B"], pos["E"]]),
            pos["C"],
            np.zeros((1, 4)),
            0.0,
            cd.POSITION_STATE_NAMES,
            ("phi1", "phi2", "x", "w"),
            ("x_n",),
            point,
            "Eq. (31), drives in position mode, physical coordinates",
        )
    if "torque" in which:
        C = np.eye(6)[:3]
        out["torque"] = Linear(
            "torque",
            torque["A"],
            np.hstack([torque["B"], torque["E"]]),
            C,
            np.zeros((3, 5)),
            0.0,
            cd.STATE_NAMES,
            ("i1", "i2", "x", "xd", "w"),
            ("x_n", "phi1", "phi2"),
            point,
            "Eq. (35), drives in torque mode, physical coordinates",
        )
    if "controller" in which or "closed-loop" in which:
        ctrl, info = _controller(params)
        if "controller" in which:
            out["controller"] = ctrl
        if "closed-loop" in which:
            out["closed-loop"] = _closed_loop(ctrl, info)
    return out


def _controller(params: dict[str, float]) -> tuple[Linear, dict[str, Any]]:
    import casadi as ca
    import numpy as np

    from cabledamp.control.embedded import S_NAMES, design_embedded_controller
    from cabledamp.numerics.controller_functions import controller_function

    design = design_embedded_controller(params)
    fn = controller_function(design)
    y, s = ca.SX.sym("y", 4), ca.SX.sym("s", len(design.s))
    u, s_next = fn.step(y, s)
    jac = ca.Function(
        "controller_linearization",
        [y, s],
        [ca.jacobian(s_next, s), ca.jacobian(s_next, y)]
        + [ca.jacobian(u, s), ca.jacobian(u, y), u],
    )
    y_op = np.asarray(design.info["y_op"], float)
    A, B, C, D, u_op = (np.array(m) for m in jac(y_op, np.asarray(design.s0, float)))
    info = design.info
    lin = Linear(
        "controller",
        A,
        B,
        C,
        D,
        float(design.Ts),
        tuple(S_NAMES),
        ("x_n", "phi1", "phi2", "x"),
        ("i1", "i2"),
        {"y": y_op.tolist(), "u": u_op.ravel().tolist(), "s": list(design.s0)},
        "the embedded discrete controller (controller.c) about its operating point",
    )
    return lin, info


def _closed_loop(ctrl: Linear, info: dict[str, Any]) -> Linear:
    import numpy as np

    Ad, Bd, Ed, Cm = (np.asarray(info[k], float) for k in ("Ad", "Bd", "Ed", "Cm"))
    Dy, By = ctrl.D[:, :3], ctrl.B[:, :3]  # the cart input x stays at rest
    A = np.block([[Ad + Bd @ Dy @ Cm, Bd @ ctrl.C], [By @ Cm, ctrl.A]])
    B = np.vstack([Ed[:, 2:3], np.zeros((ctrl.A.shape[0], 1))])
    n = Ad.shape[0]
    C = np.vstack([np.eye(n + ctrl.A.shape[0])[:1], np.hstack([Dy @ Cm, ctrl.C])])
    from cabledamp.control.design import STATE_NAMES

    return Linear(
        "closed-loop",
        A,
        B,
        C,
        np.zeros((3, 1)),
        ctrl.dt,
        (*STATE_NAMES, *(f"s_{s}" for s in ctrl.states)),
        ("w",),
        ("x_n", "i1", "i2"),
        {"x": info["x_op"], "u": info["u_pre"]},
        "torque-mode plant (zero-order hold at Ts) under the embedded controller",
    )


def encode(lin: Linear, fmt: str) -> bytes:
    """The model as the bytes of a .json, .mat or .npz file."""
    import numpy as np

    if fmt == "json":
        return (json.dumps(lin.as_dict(), indent=2) + "\n").encode("utf-8")
    arrays = {
        "A": lin.A,
        "B": lin.B,
        "C": lin.C,
        "D": lin.D,
        "dt": np.array(lin.dt),
        "states": np.array(lin.states, dtype=object),
        "inputs": np.array(lin.inputs, dtype=object),
        "outputs": np.array(lin.outputs, dtype=object),
        "x_op": np.asarray(lin.operating_point.get("x", lin.operating_point.get("s", [])), float),
        "u_op": np.asarray(lin.operating_point.get("u", []), float),
    }
    buf = io.BytesIO()
    if fmt == "mat":
        import scipy.io

        scipy.io.savemat(buf, {**arrays, "model": lin.name}, oned_as="column")
    else:
        arrays = {k: (v.astype(str) if v.dtype == object else v) for k, v in arrays.items()}
        np.savez(buf, **arrays)
    return buf.getvalue()


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of the command."""
    add_params_option(parser)
    parser.add_argument("--model", choices=MODELS, default="torque", help="which linear model")
    parser.add_argument(
        "--format",
        choices=FORMATS,
        default=None,
        help="file format (default: from the --out suffix, else json)",
    )
    add_path_option(
        parser,
        "--out",
        OUTPUT_FILE,
        metavar="FILE",
        help="output file (default: linear_MODEL.FORMAT)",
    )
    add_json_option(parser)


def run(args: argparse.Namespace) -> int:
    """Write the model; print its size, sample time and signals."""
    from cabledamp.core.fileio import write_atomic_bytes

    fmt = args.format
    if fmt is None:
        suffix = Path(args.out).suffix.lstrip(".").lower() if args.out else ""
        fmt = suffix if suffix in FORMATS else "json"
    out = Path(args.out or f"linear_{args.model.replace('-', '_')}.{fmt}")
    if out.suffix.lstrip(".").lower() != fmt:
        raise InputError(
            f"--out {out}", None, f"the file name must end in .{fmt} for --format {fmt}"
        )
    params = params_from(args)
    lin = linear_systems(params, (args.model,))[args.model]
    write_atomic_bytes(out, encode(lin, fmt))
    kind = "continuous" if lin.dt == 0 else f"discrete, dt = {lin.dt:g} s"
    print(f"wrote {out}: {lin.name} ({lin.description}), {len(lin.states)} states, {kind}")
    print(f"  inputs  {', '.join(lin.inputs)}")
    print(f"  outputs {', '.join(lin.outputs)}")
    write_json(args.json, {"file": str(out), "format": fmt, **lin.as_dict()})
    return 0
