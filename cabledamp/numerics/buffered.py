"""CasADi functions evaluated on numpy arrays in place, without conversion to and from `DM`.

A closed-loop run of a record is one call of a `mapaccum` with inputs and outputs of a few
million numbers; converting them to and from CasADi's `DM` costs as much as the run itself.
`Function.buffer` lets the function read its inputs from and write its outputs into numpy
memory directly; the numbers are the same as those of a plain call (the same evaluation).
"""

from __future__ import annotations

import casadi as ca
import numpy as np


def _dense(fn: ca.Function) -> bool:
    ins = all(fn.sparsity_in(i).is_dense() for i in range(fn.n_in()))
    return ins and all(fn.sparsity_out(i).is_dense() for i in range(fn.n_out()))


def _shaped(fn: ca.Function, i: int, value: np.ndarray | float) -> np.ndarray:
    """Argument ``i`` broadcast to its input's shape (a 1-D array is a column)."""
    a = np.asarray(value, float)
    return np.broadcast_to(a[:, None] if a.ndim == 1 else a, fn.size_in(i))


def evaluate(fn: ca.Function, *args: np.ndarray | float) -> list[np.ndarray]:
    """``fn(*args)`` as numpy arrays of the outputs' shapes.

    Each argument is broadcast to its input's shape (a column to every column of a mapped
    input).  Functions with sparse inputs or outputs are called the plain way."""
    if not _dense(fn):
        shaped = [_shaped(fn, i, a) for i, a in enumerate(args)]
        res = fn(*shaped)
        res = res if isinstance(res, tuple) else (res,)
        return [np.asarray(r.full() if hasattr(r, "full") else r, float) for r in res]
    buf, run = fn.buffer()
    inputs = []
    for i, a in enumerate(args):
        # CasADi's storage is column-major: a C-ordered (cols x rows) array holds it
        column_major = np.ascontiguousarray(_shaped(fn, i, a).T)
        inputs.append(column_major)
        buf.set_arg(i, memoryview(column_major))
    outputs = []
    for i in range(fn.n_out()):
        rows, cols = fn.size_out(i)
        out = np.empty((cols, rows))
        outputs.append(out)
        buf.set_res(i, memoryview(out))
    run()
    return [out.T for out in outputs]
