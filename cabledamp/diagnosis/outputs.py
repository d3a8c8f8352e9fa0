"""The candidate models' outputs on a record, with their sensitivities to the fitted parameters.

A candidate is the paper's model value with named effects (`cabledamp.derivation.effects`),
simulated by `cabledamp.numerics.simulate.simulate_sensitivities` (one RK4 step per sample,
the forward sensitivities of the discrete map stepped along) from the measured currents, cart
position and tip force only, so that regressors never carry the target's sensor noise.  The
measured outputs x_n, phi1, phi2 are compared after the same drift removal applied to
measurement and simulation alike.  The second mode may be fitted modally (mass, frequency,
damping); the measurement delay and the output map of the model value (`Model.recorded_x_n`:
discovered gain, nonlinearity and offset of the tracker) act on the recorded x_n only.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

from cabledamp.core.params import MEASUREMENT_TERM_KEY, Params
from cabledamp.derivation.effects import with_effects
from cabledamp.derivation.model import Model, paper_model
from cabledamp.diagnosis.record import Data, remove_drift
from cabledamp.numerics.signals import delayed
from cabledamp.numerics.simulate import has_output_map, recorded_x_n, simulate_sensitivities

MODAL_KEYS = ("m_2", "f_2", "zeta_2")  # the second mode as fitted: mass, frequency, damping
BASE_STATES = 6  # x_n, phi1, phi2 and their rates: the states of Eq. (1)
OUTPUTS = 3  # the measured x_n, phi1, phi2 are the first three states
# what a model that does not simulate a record, or a fit that degenerates, raises
NUMERICAL_ERRORS = (RuntimeError, ValueError, FloatingPointError, np.linalg.LinAlgError)


def modal_to_physical(params: Params) -> Params:
    """k_2 = m_2 (2 pi f_2)^2, b_2 = 2 zeta_2 m_2 (2 pi f_2) where f_2, zeta_2 are given."""
    out = dict(params)
    if "f_2" in out:
        w = 2 * np.pi * out["f_2"]
        out["k_2"] = out["m_2"] * w**2
        out["b_2"] = 2 * out["zeta_2"] * out["m_2"] * w
    return out


@functools.lru_cache(maxsize=32)
def _model(effects: tuple[str, ...]) -> Model:
    return with_effects(paper_model(), list(effects))


def candidate_model(effects: tuple[str, ...]) -> Model:
    """The paper's model with the named effects (measurement delay is an output map only)."""
    return _model(tuple(sorted(effects)))


def initial_state(model: Model, params: Params, data: Data) -> np.ndarray:
    """Measured positions and rates at the start; added states at their quasi-static values."""
    x0 = np.zeros(len(model.states))
    names = [str(z) for z in model.states]
    for j, (q, v) in enumerate((("x_n", "xd_n"), ("phi1", "phid1"), ("phi2", "phid2"))):
        x0[names.index(q)] = data.pos0[j]
        x0[names.index(v)] = data.vel0[j]
    if "M_1lag" in names:
        x0[names.index("M_1lag")] = params["k_t1"] * data.u[0, 0]
        x0[names.index("M_2lag")] = params["k_t2"] * data.u[0, 1]
    if "q_2" in names:
        x0[names.index("q_2")] = data.pos0[0]
        x0[names.index("qd_2")] = data.vel0[0]
    return x0


@dataclass
class SimOut:
    """Simulated outputs (N x 3: x_n as recorded, phi1, phi2), their sensitivities, and the
    six states of Eq. (1) (x_n, phi1, phi2 and their rates; x_n not delayed)."""

    y: np.ndarray
    dy: np.ndarray  # N x 3 x n_groups
    states: np.ndarray
    names: tuple[str, ...]


def _model_groups(groups: tuple[tuple[str, ...], ...], modal: bool) -> tuple[tuple[str, ...], ...]:
    """The groups the model value is differentiated by: the delay and the terms of the x_n
    measurement act on the output only, a modal second mode through its physical m_2, k_2,
    b_2."""
    out: list[tuple[str, ...]] = []
    for g in groups:
        if g[0] in ("tau_d", "f_2", "zeta_2") or (modal and g[0] == "m_2"):
            continue
        if MEASUREMENT_TERM_KEY.match(g[0]):
            continue
        out.append(g)
    if modal and any(g[0] in MODAL_KEYS for g in groups):
        out += [("m_2",), ("k_2",), ("b_2",)]
    return tuple(out)


def simulate_outputs(
    effects: tuple[str, ...],
    params: Params,
    data: Data,
    groups: tuple[tuple[str, ...], ...] = (),
) -> SimOut:
    """Simulate the candidate on the record's inputs; outputs drift-filtered like the data.

    ``groups`` are the parameters (tied keys per group) whose sensitivities are wanted; the
    second mode may be given modally (``m_2, f_2, zeta_2``).  The recorded x_n is the output
    map g of the (delayed) state x_n: its sensitivities are g'(x_n) times the state's, and
    dg/dc for the map's coefficients c (``term_measurement__...``).
    """
    model = candidate_model(tuple(e for e in effects if e != "measurement_delay"))
    modal = "f_2" in params
    params = modal_to_physical(params)
    n = len(data)
    ode_groups = _model_groups(groups, modal)
    states, sens = simulate_sensitivities(
        model,
        params,
        initial_state(model, params, data),
        data.u,
        data.d,
        1.0 / data.fs,
        ode_groups,
        rows=tuple(range(BASE_STATES)),
        sens_rows=tuple(range(OUTPUTS)),
        native=True,
    )
    y = states[:, :OUTPUTS].copy()
    col = {g[0]: sens[:, :, j] for j, g in enumerate(ode_groups)}
    if "measurement_delay" in effects:
        tau = params["tau_d"]
        y[:, 0] = delayed(states[:, 0], tau, data.fs)
        for c in col.values():
            c[:, 0] = delayed(c[:, 0], tau, data.fs)
        dtau = np.zeros((n, OUTPUTS))
        dtau[:, 0] = -delayed(states[:, 3], tau, data.fs)
        col["tau_d"] = dtau
    if has_output_map(model):
        g, dg_dx, dg_dp = recorded_x_n(model, params, y[:, 0])
        y[:, 0] = g
        for c in col.values():
            c[:, 0] = dg_dx * c[:, 0]
        names = [str(q) for q in model.params]
        for keys in groups:
            if MEASUREMENT_TERM_KEY.match(keys[0]):
                c = np.zeros((n, OUTPUTS))
                c[:, 0] = sum(dg_dp[:, names.index(k)] for k in keys)
                col[keys[0]] = c
    if modal and "k_2" in col:
        w = 2 * np.pi * params["f_2"]
        m2, z2 = params["m_2"], params["zeta_2"]
        ck, cb = col["k_2"], col["b_2"]
        col["m_2"] = col["m_2"] + w**2 * ck + 2 * z2 * w * cb
        col["f_2"] = 2 * np.pi * (2 * m2 * w * ck + 2 * z2 * m2 * cb)
        col["zeta_2"] = 2 * m2 * w * cb
    cols = [col[g[0]] for g in groups]
    dy = np.stack(cols, axis=2) if cols else np.zeros((n, OUTPUTS, 0))
    y = remove_drift(y, data.fs)
    if dy.shape[2]:
        dy = remove_drift(dy, data.fs)
    return SimOut(y, dy, states, tuple(str(q) for q in model.states[:BASE_STATES]))


def weighted_residual(
    y_sim: np.ndarray, data: Data, weights: np.ndarray, mask: np.ndarray
) -> np.ndarray:
    """Rows (y_meas - y_sim) / sigma_channel on the masked samples, channels stacked."""
    return ((data.y[mask] - y_sim[mask]) * weights[None, :]).ravel(order="F")
