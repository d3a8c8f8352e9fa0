"""Reference data of the generated C tests and harness: Python evaluations of the same CasADi
functions at sampled points (random states and inputs over the operating range, several parameter
vectors) and a Python closed-loop run of plant step and controller step."""

from __future__ import annotations

import math

import numpy as np

from cabledamp.codegen.sources import Sources, c_vector
from cabledamp.core.controller_info import INTEGER_STATES
from cabledamp.core.errors import InputError
from cabledamp.core.params import Params
from cabledamp.derivation.effects import param_values
from cabledamp.derivation.model import Model
from cabledamp.derivation.parameters import validate

RTOL = 1e-12  # C vs Python, function values (relative to the output's largest magnitude)
FAULT_TEST_FORCE = 2.0  # N, tip force at the beam's frequency while the C fault tests inject
LOOP_RTOL = 1e-9  # C harness vs Python closed loop (relative to each column's largest magnitude)


# sampling ranges of the reference points (half-widths, SI units)
STATE_RANGES: dict[str, float] = {
    "x_n": 2e-3,
    "phi1": 0.1,
    "phi2": 0.1,
    "xd_n": 0.2,
    "phid1": 10.0,
    "phid2": 10.0,
    "q_2": 2e-3,
    "qd_2": 0.2,
}


DIST_RANGES: tuple[float, ...] = (1e-3, 0.05, 20.0)  # x, xd, w


# --- reference data ------------------------------------------------------------------------
def _state_scale(model: Model, params: Params) -> np.ndarray:
    i_max = float(params.get("i_max", 10.0))
    out = []
    for z in model.states:
        name = str(z)
        if name in STATE_RANGES:
            out.append(STATE_RANGES[name])
        elif name.startswith("M_1"):
            out.append(params["k_t1"] * i_max)
        elif name.startswith("M_2"):
            out.append(params["k_t2"] * i_max)
        else:
            out.append(1e-3)
    return np.array(out)


def _parameter_vectors(src: Sources, rng: np.random.Generator) -> list[np.ndarray]:
    base = np.array(param_values(src.model, src.params))
    names = [str(z) for z in src.model.params]
    vectors = [base]
    attempts = 0
    while len(vectors) < src.options.n_param_vectors:
        attempts += 1
        if attempts > 200:
            raise RuntimeError("no perturbed parameter vector passes the geometry check")
        pv = base * np.exp(rng.uniform(-0.2, 0.2, size=base.shape))
        table = dict(src.params)
        table.update({n: float(v) for n, v in zip(names, pv, strict=True)})
        try:
            validate(table, "<perturbed parameters>")
        except InputError:
            continue
        vectors.append(pv)
    return vectors


def plant_cases(src: Sources, rng: np.random.Generator) -> list[dict[str, list[str]]]:
    """Random points over the operating range, for each parameter vector, with Python outputs."""
    model, pf = src.model, src.plant
    i_max = float(src.params.get("i_max", 10.0))
    xs = _state_scale(model, src.params)
    cases = []
    for pv in _parameter_vectors(src, rng):
        for _ in range(src.options.n_points):
            x = rng.uniform(-1.0, 1.0, size=xs.shape) * xs
            u = np.array([rng.uniform(0.0, i_max), rng.uniform(-i_max, 0.0)])
            d = rng.uniform(-1.0, 1.0, size=3) * np.array(DIST_RANGES)
            xdot = pf.ode(x, u, d, pv)
            x_next = pf.step(x, u, d, pv)
            A, B, E = pf.linearization(x, u, d, pv)
            y = pf.output(x, pv)
            cases.append(
                {
                    "x": c_vector(x),
                    "u": c_vector(u),
                    "d": c_vector(d),
                    "p": c_vector(pv),
                    "xdot": c_vector(xdot),
                    "x_next": c_vector(x_next),
                    "A": c_vector(A),
                    "B": c_vector(B),
                    "E": c_vector(E),
                    "y": c_vector(y),
                }
            )
    return cases


def measure(src: Sources, x: np.ndarray, pv: np.ndarray, cart: float = 0.0) -> np.ndarray:
    """y = [x_n as recorded, phi1, phi2, x] of a plant state (``cabledamp_plant_output``)."""
    return np.append(np.array(src.plant.output(x, pv)).ravel(), cart)


def operating_currents(src: Sources) -> np.ndarray:
    """The controller's operating-point currents (the preload, design data ``u_pre``)."""
    return np.asarray(src.controller.info.u_pre, float).ravel()


def initial_state(src: Sources) -> np.ndarray:
    """The closed loop's start: the rest state of the plant under the preload currents."""
    from cabledamp.numerics.simulate import equilibrium

    return equilibrium(src.model, src.params, operating_currents(src))


def tip_force(src: Sources) -> tuple[np.ndarray, np.ndarray]:
    """The harness's test input: a 2 N pulse, then a 1 N sine at the beam's own frequency."""
    Ts = src.controller.Ts
    t = np.arange(src.options.n_loop) * Ts
    f_beam = math.sqrt(src.params["k"] / src.params["m"]) / (2.0 * math.pi)
    w = np.where((t >= 0.005) & (t < 0.025), 2.0, 0.0)
    w = w + np.where(t >= 0.1, np.sin(2.0 * math.pi * f_beam * (t - 0.1)), 0.0)
    return t, w


def closed_loop(src: Sources, x0: np.ndarray, w: np.ndarray) -> np.ndarray:
    """Python closed loop: rows [x_n, phi1, phi2 (state at sample k), i1, i2 (u_k)].

    The same CasADi functions as the C (plant step, controller step), evaluated in Python.
    """
    names = [str(z) for z in src.model.states]
    cols = [names.index(n) for n in ("x_n", "phi1", "phi2")]
    pv = np.array(param_values(src.model, src.params))
    x = np.array(x0, float)
    s = np.array(src.controller.s0, float)
    way = [operating_currents(src)] * io_delay(src)
    rows = []
    for wk in w:
        u_dm, s_dm = src.controller.step(measure(src, x, pv), s)
        u, way = _through_delay(np.array(u_dm).ravel(), way)
        rows.append(np.concatenate([x[cols], u]))
        x = np.array(src.plant.step(x, u, [0.0, 0.0, float(wk)], pv)).ravel()
        s = np.array(s_dm).ravel()
    return np.array(rows)


def io_delay(src: Sources) -> int:
    """Samples from the controller's output to the drives (the design's ``n_delay``)."""
    return int(src.controller.info.n_delay)


def _through_delay(u_cmd: np.ndarray, way: list[np.ndarray]) -> tuple[np.ndarray, list]:
    """The current the drives receive now, and the commands still on their way."""
    if not way:
        return u_cmd, way
    return way[-1], [u_cmd, *way[:-1]]


def controller_cases(
    src: Sources, rng: np.random.Generator, loop_s: list[np.ndarray], loop_y: list[np.ndarray]
) -> list[dict[str, list[str]]]:
    """Controller points: states and measurements of the Python closed loop, and random ones."""
    ns = len(src.controller.s0)
    i_scale = np.array([STATE_RANGES["x_n"], STATE_RANGES["phi1"], STATE_RANGES["phi2"], 1e-3])
    layout = src.controller.info.layout
    counters = [layout.index(q) for q in INTEGER_STATES]  # whole numbers: not perturbed
    cases = []
    for k in range(src.options.n_controller_points):
        j = int(rng.integers(0, len(loop_s)))
        if k % 2 == 0:
            y, s = loop_y[j], loop_s[j]
        else:
            y = loop_y[j] + rng.uniform(-1.0, 1.0, size=4) * i_scale
            s = loop_s[j] * (1.0 + rng.uniform(-0.5, 0.5, size=ns))
            s[counters] = loop_s[j][counters]
        u, s_next = src.controller.step(y, s)
        cases.append(
            {
                "y": c_vector(y),
                "s": c_vector(s) if ns else ["0.0"],
                "u": c_vector(u),
                "s_next": c_vector(s_next) if ns else ["0.0"],
            }
        )
    return cases


def loop_internals(src: Sources, x0: np.ndarray, w: np.ndarray, n: int) -> tuple[list, list]:
    pv = np.array(param_values(src.model, src.params))
    x = np.array(x0, float)
    s = np.array(src.controller.s0, float)
    way = [operating_currents(src)] * io_delay(src)
    ys, ss = [], []
    for wk in w[:n]:
        y = measure(src, x, pv)
        ys.append(y)
        ss.append(s)
        u_dm, s_dm = src.controller.step(y, s)
        u, way = _through_delay(np.array(u_dm).ravel(), way)
        x = np.array(src.plant.step(x, u, [0.0, 0.0, float(wk)], pv)).ravel()
        s = np.array(s_dm).ravel()
    return ss, ys


def csv_text(header: list[str], rows: np.ndarray) -> str:
    lines = [",".join(header)]
    lines += [",".join(repr(float(v)) for v in row) for row in rows]
    return "\n".join(lines) + "\n"
