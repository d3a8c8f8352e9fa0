"""``cabledamp export-linear``: the linear models as JSON, MATLAB ``.mat`` or NumPy ``.npz``.

The models are `cabledamp.control.linear_models` (position, torque, controller, closed-loop).
Each file holds A, B, C, D, dt (0: continuous), the state, input and output names, and the
operating point.  In Python, `cabledamp.api.linear_models` returns the same models as
python-control ``StateSpace`` objects with these signal names.
"""

from __future__ import annotations

import argparse
import io
from pathlib import Path

from cabledamp.commands.common import (
    OUTPUT_FILE,
    add_json_option,
    add_params_option,
    add_path_option,
    params_from,
    write_json,
)
from cabledamp.control.linear_models import MODELS, Linear, linear_systems
from cabledamp.core.errors import InputError
from cabledamp.core.fileio import json_text

FORMATS: tuple[str, ...] = ("json", "mat", "npz")


def encode(lin: Linear, fmt: str) -> bytes:
    """The model as the bytes of a .json, .mat or .npz file."""
    import numpy as np

    if fmt == "json":
        return json_text(lin.as_dict()).encode("utf-8")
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
