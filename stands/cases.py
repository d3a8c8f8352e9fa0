"""Records with a hidden effect, for testing and calibrating the discrepancy workflow.

Every case comes from the *same family of excitations*: a sweep-cosine current 0.5 -> 30 Hz on
a randomly chosen drive about its preload current, the other drive at its preload, amplitude
1.0-1.2 times the preload current (deep enough that the computed cable tension touches zero
somewhere in the sweep, so that a cable that cannot push shows at all), the cart at rest
(`cabledamp.numerics.experiments.sweep_experiment`).  Only the hidden plant differs:

* the stand's parameters k_L, b_L, I_i, b_Mi, k_ti, m, k, b drawn within +-25 % of the paper's,
  the cable geometry (dx_i, y_i) within +-15 %;
* noise scale 0.5-1.5 of `cabledamp.numerics.experiments`' realistic levels, a fresh seed;
* the effect at a realistic magnitude: dry friction 0.01-0.03 N m (2-8 % of the preload
  torque), a current-loop lag 1-3 ms, a tracker delay 2-6 ms, a second bending mode at
  45-90 Hz with 10-25 % of the beam's modal mass and 1-5 % damping.

The diagnosis gets the geometry and the beam (m, k, b) as measured and the *bundled* values of
k_L, b_L and the drive parameters as its starting guess (off by up to 25 %).
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np

from cabledamp.core.params import Params
from cabledamp.derivation.effects import EFFECT_NAMES
from cabledamp.derivation.parameters import load_params, validate
from cabledamp.numerics.experiments import preload_currents, sweep_experiment

FAMILY_AMPLITUDE = (1.0, 1.2)  # sweep amplitude / preload current of the swept drive
PERTURBED = ("k_L", "b_L", "I_1", "I_2", "b_M1", "b_M2", "k_t1", "k_t2", "m", "k", "b")
GEOMETRY = ("dx_1", "dx_2", "y_1", "y_2")
KNOWN = ("m", "k", "b", "r", "r_1", "r_2", "y_n", "y_1", "y_2", "dx_1", "dx_2")


@dataclass(frozen=True)
class Case:
    """One record with its hidden truth and the parameter file a user would start from."""

    effect: str  # an effect name or "none"
    columns: dict[str, np.ndarray]
    truth: Params
    start: Params
    drive: int
    noise: float
    seed: int


def effect_parameters(effect: str, rng: np.random.Generator, params: Params) -> Params:
    """A realistic magnitude of the effect (see the module docstring)."""
    if effect == "none":
        return {}
    if effect == "coulomb_friction":
        return {"tau_c1": rng.uniform(0.01, 0.03), "tau_c2": rng.uniform(0.01, 0.03)}
    if effect == "cable_slack":
        return {"cable_slack": 1.0}
    if effect == "actuator_lag":
        return {"T_a1": rng.uniform(1e-3, 3e-3), "T_a2": rng.uniform(1e-3, 3e-3)}
    if effect == "measurement_delay":
        return {"tau_d": rng.uniform(2e-3, 6e-3)}
    if effect == "second_beam_mode":
        m2 = rng.uniform(0.10, 0.25) * params["m"]
        w2 = 2 * np.pi * rng.uniform(45.0, 90.0)
        zeta = rng.uniform(0.01, 0.05)
        return {"m_2": m2, "k_2": m2 * w2**2, "b_2": 2 * zeta * m2 * w2}
    raise ValueError(f"unknown effect {effect}")


def make_case(effect: str, rng: np.random.Generator, duration: float = 16.0) -> Case:
    """A record of the family with the effect hidden in the plant."""
    if effect != "none" and effect not in EFFECT_NAMES:
        raise ValueError(effect)
    nominal = load_params()
    truth = dict(nominal)
    for k in PERTURBED:
        truth[k] = nominal[k] * rng.uniform(0.75, 1.25)
    for k in GEOMETRY:
        truth[k] = nominal[k] * rng.uniform(0.85, 1.15)
    truth = validate(truth, "hidden case")
    truth.update(effect_parameters(effect, rng, truth))
    drive = int(rng.integers(1, 3))
    i_pre = preload_currents(truth)
    amplitude = rng.uniform(*FAMILY_AMPLITUDE) * abs(i_pre[drive - 1])
    noise = float(rng.uniform(0.5, 1.5))
    seed = int(rng.integers(1, 2**31 - 1))
    cols = sweep_experiment(
        truth, drive, duration=duration, amplitude=amplitude, noise=noise, seed=seed
    )
    start = dict(nominal)
    for k in KNOWN:
        start[k] = truth[k]
    return Case(effect, cols, truth, start, drive, noise, seed)


def calibration_cases(n: int, seed: int) -> Iterator[Case]:
    """The calibration run's records: n effect-free, then n per named effect, in that order,
    all drawn from one generator seeded with ``seed``."""
    rng = np.random.default_rng(seed)
    for effect in ("none", *EFFECT_NAMES):
        for _ in range(n):
            yield make_case(effect, rng)


def confusion_matrix(pairs: list[tuple[str, str]]) -> tuple[list[str], np.ndarray]:
    """Counts[true, named] over the labels none + the named effects."""
    labels = ["none", *EFFECT_NAMES]
    counts = np.zeros((len(labels), len(labels)), int)
    for true, named in pairs:
        counts[labels.index(true), labels.index(named)] += 1
    return labels, counts


# column labels of the confusion matrices
SHORT_NAMES: dict[str, str] = {
    "none": "none",
    "coulomb_friction": "coulomb",
    "cable_slack": "slack",
    "actuator_lag": "lag",
    "measurement_delay": "delay",
    "second_beam_mode": "mode2",
    "unexplained": "unexpl",
    "crash": "crash",
}


def format_confusion(labels: list[str], counts: np.ndarray) -> str:
    """A plain-text confusion matrix (rows: hidden effect, columns: named)."""
    short = SHORT_NAMES
    corner = "hidden / named"
    head = f"{corner:<18}" + "".join(f"{short[n]:>9}" for n in labels)
    lines = [head]
    for i, n in enumerate(labels):
        if counts[i].sum() == 0:
            continue
        lines.append(f"{n:<18}" + "".join(f"{c:>9d}" for c in counts[i]))
    return "\n".join(lines)
