"""Scores of a refit model against a record: the weighted training cost (Eqs. (1)-(6) with
effects, simulated from the measured inputs) and the held-out gap of the recorded x_n."""

from __future__ import annotations

import numpy as np

from cabledamp.core.params import Params
from cabledamp.diagnosis import outputs, record
from cabledamp.numerics.signals import nrmse


def held_out_gap(y_sim: np.ndarray, data: record.Data, channel: int = 0) -> float:
    """`nrmse` of one channel on the held-out samples, against the drift-free record; a
    channel that does not vary there is divided by 1e-30 rather than scored inf."""
    return nrmse(y_sim[data.test, channel], data.y[data.test, channel], scale_floor=1e-30)


def channel_gaps(y_sim: np.ndarray, data: record.Data) -> dict[str, float]:
    """The held-out gap of every simulated channel."""
    return {name: held_out_gap(y_sim, data, j) for j, name in enumerate(("x_n", "phi1", "phi2"))}


def training_cost(
    effects: tuple[str, ...], p: Params, data: record.Data, weights: np.ndarray
) -> float:
    """Weighted training cost of a model at a parameter set (inf when it does not simulate)."""
    try:
        sim = outputs.simulate_outputs(effects, p, data)
    except outputs.NUMERICAL_ERRORS:
        return float("inf")
    r = outputs.weighted_residual(sim.y, data, weights, data.train)
    return float(r @ r) if np.all(np.isfinite(r)) else float("inf")


def ranked_starts(
    effects: tuple[str, ...], starts: list[Params], data: record.Data, weights: np.ndarray
) -> list[tuple[float, Params]]:
    """The starting points with their training costs, lowest first."""
    scored = [(training_cost(effects, p0, data, weights), j) for j, p0 in enumerate(starts)]
    return [(c, starts[j]) for c, j in sorted(scored)]


def best_start(
    effects: tuple[str, ...], starts: list[Params], data: record.Data, weights: np.ndarray
) -> Params:
    """The starting point with the lowest training cost."""
    return ranked_starts(effects, starts, data, weights)[0][1]
