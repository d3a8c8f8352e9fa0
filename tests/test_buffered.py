"""`numerics.buffered.evaluate` gives what a plain CasADi call gives, in numpy shapes."""

import casadi as ca
import numpy as np

from cabledamp.numerics.buffered import evaluate


def _mapped() -> ca.Function:
    x = ca.SX.sym("x", 3)
    u = ca.SX.sym("u", 2)
    p = ca.SX.sym("p", 4)
    step = ca.Function(
        "step",
        [x, u, p],
        [ca.vertcat(x[0] + p[0] * u[0], ca.sin(x[1]) * p[1], x[2] - u[1]), u * p[2]],
    )
    return step.mapaccum("acc", 50)


def test_mapaccum_matches_the_plain_call_bit_for_bit() -> None:
    fn = _mapped()
    rng = np.random.default_rng(3)
    x0, u, p = rng.standard_normal(3), rng.standard_normal((2, 50)), rng.standard_normal(4)
    xs, us = evaluate(fn, x0, u, p)
    plain_x, plain_u = fn(x0, u, np.tile(p[:, None], (1, 50)))
    assert xs.shape == (3, 50) and us.shape == (2, 50)
    assert np.array_equal(xs, np.array(plain_x))
    assert np.array_equal(us, np.array(plain_u))


def test_sparse_outputs_are_called_the_plain_way() -> None:
    x = ca.SX.sym("x", 2)
    fn = ca.Function("f", [x], [ca.diag(x)])  # a sparse 2 x 2 output
    (out,) = evaluate(fn, np.array([2.0, 5.0]))
    assert np.array_equal(out, np.diag([2.0, 5.0]))
