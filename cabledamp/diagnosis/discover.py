"""Beyond the named effects: propose the term the model lacks, and confirm it on held-out data.

For an unexplained rest, the equation-error residuals of Eq. (1) at the final model's parameters
(`cabledamp.diagnosis.locate.equation_residuals`, converted to the missing generalized force of
each equation: N on the beam, N m on a drive) are regressed on a library of candidate terms --
functions of the measured, filtered states and currents that a mechatronics engineer would
suspect: the variable itself, var |var|, var^2, var^3, sign(var), tanh(20 var) of velocities,
and sin/cos(N phi_i) periodic in a drive angle (N scanned over 1-150 per revolution).  The
regression is sparse: a greedy orthogonal matching pursuit (least squares, numpy) adds at most
two groups of columns, each only when it lowers the residual on the *held-out* samples by a
clear fraction.  The winner is then confirmed the way a named effect is: the whole model refit
with the term (its coefficients free, `cabledamp.derivation.effects.discovered_terms`) by output
error on the training blocks, scored by its held-out gap against the threshold of a
fixed-structure effect, coefficients more than two standard errors from zero.

On the measurement side a gain error and a quadratic nonlinearity of the recorded x_n (the
output map of the model value, ``term_measurement__x_n``, ``term_measurement__pow2_x_n``) start
from the least-squares fit of the output residual and are confirmed the same way: the whole
model refit with them free, kept when more than two standard errors from zero and when the
held-out gap passes.  An offset of the recorded x_n is not fitted: the drift removal (below
0.3 Hz) takes the record's level out of every comparison.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from concurrent.futures import Executor
from typing import Any

import numpy as np

from cabledamp.core.params import Params
from cabledamp.derivation.effects import term_basis
from cabledamp.diagnosis import record, refit
from cabledamp.diagnosis.evidence import DiscoveredTerm
from cabledamp.diagnosis.locate import equation_residuals
from cabledamp.diagnosis.outputs import NUMERICAL_ERRORS
from cabledamp.numerics.record_prep import filtered_derivatives

MIN_HELD_OUT_GAIN = 0.03  # a library group must lower the held-out residual by this fraction
MAX_GROUPS = 2
PERIODS = range(1, 151)  # sin/cos(N phi_i) per revolution
TERM_THRESHOLD = 0.06  # held-out improvement a confirmed term must reach (as a named effect)
SECOND_EQUATION_GAIN = 0.5  # a further equation's terms must remove this much of its rest
# the terms of the x_n measurement the search fits (gain error, quadratic)
MEASUREMENT_KEYS = ("term_measurement__pow2_x_n", "term_measurement__x_n")
MEASUREMENT = "x_n measurement"  # its label among the equations

_VARS_OF = {
    "beam": ("x_n", "xd_n", "i1", "i2"),
    "drive1": ("phi1", "phid1", "i1", "x_n"),
    "drive2": ("phi2", "phid2", "i2", "x_n"),
}


def _signals(data: record.Data) -> dict[str, np.ndarray]:
    f = data.filt
    cut = record.filter_cutoff(data.fs)
    i1 = filtered_derivatives(data.u[:, 0], data.fs, cut, nder=0)[0]
    i2 = filtered_derivatives(data.u[:, 1], data.fs, cut, nder=0)[0]
    return {
        "x_n": f["x_n"][0],
        "xd_n": f["x_n"][1],
        "phi1": f["phi1"][0],
        "phid1": f["phi1"][1],
        "phi2": f["phi2"][0],
        "phid2": f["phi2"][1],
        "i1": i1,
        "i2": i2,
    }


def _basis(key: str, sig: dict[str, np.ndarray]) -> np.ndarray:
    """The numeric column of a term key (the same function the symbolic term holds)."""
    import sympy as sp

    _, expr = term_basis(key)
    (sym,) = expr.free_symbols
    fn = sp.lambdify(sym, expr, modules=[{"sign": np.sign, "Abs": np.abs}, "numpy"])
    return np.asarray(fn(sig[str(sym)]), float) * np.ones(len(sig["x_n"]))


def library(
    eq: str, sig: dict[str, np.ndarray], target: np.ndarray, train: np.ndarray
) -> list[tuple[str, ...]]:
    """Groups of term keys for one equation: the monomials and signed powers of its
    variables, tanh/sign of its velocities, and the best-fitting period N of its drive angle."""
    groups: list[tuple[str, ...]] = []
    for var in _VARS_OF[eq]:
        groups += [(f"term_{eq}__{var}",), (f"term_{eq}__abs_{var}",)]
        groups += [(f"term_{eq}__pow2_{var}",), (f"term_{eq}__pow3_{var}",)]
        if var.startswith(("phid", "xd")):
            groups += [(f"term_{eq}__tanh20_{var}",), (f"term_{eq}__sign_{var}",)]
    if eq.startswith("drive"):
        phi = sig[f"phi{eq[-1]}"]
        best = (np.inf, 0)
        y = target[train]
        for n in PERIODS:
            a = np.column_stack([np.sin(n * phi[train]), np.cos(n * phi[train])])
            coef, *_ = np.linalg.lstsq(a, y, rcond=None)
            sse = float(np.sum((y - a @ coef) ** 2))
            if sse < best[0]:
                best = (sse, n)
        n = best[1]
        groups.append((f"term_{eq}__sin{n}_phi{eq[-1]}", f"term_{eq}__cos{n}_phi{eq[-1]}"))
    return groups


def _pursuit(
    target: np.ndarray,
    cols: dict[str, np.ndarray],
    groups: list[tuple[str, ...]],
    train: np.ndarray,
    test: np.ndarray,
) -> tuple[list[str], dict[str, float], float]:
    """Greedy orthogonal matching pursuit over groups; returns keys, coefficients and the
    held-out fraction of the residual's sum of squares they remove."""
    chosen: list[str] = []
    sse0 = float(np.sum(target[test] ** 2))
    current = sse0
    coefs: dict[str, float] = {}
    for _ in range(MAX_GROUPS):
        best: tuple[float, tuple[str, ...], np.ndarray] | None = None
        for g in groups:
            if any(k in chosen for k in g):
                continue
            keys = chosen + list(g)
            a = np.column_stack([cols[k] for k in keys] + [np.ones(len(target))])
            scale = np.maximum(np.std(a[train], axis=0), 1e-300)
            scale[-1] = 1.0
            coef, *_ = np.linalg.lstsq(a[train] / scale, target[train], rcond=None)
            coef = coef / scale
            if not np.all(np.isfinite(coef)):
                continue
            sse = float(np.sum((target[test] - a[test] @ coef) ** 2))
            if best is None or sse < best[0]:
                best = (sse, g, coef)
        if best is None or (current - best[0]) < MIN_HELD_OUT_GAIN * sse0:
            break
        current = best[0]
        chosen += list(best[1])
        coefs = {k: float(c) for k, c in zip(chosen, best[2][:-1], strict=True)}
    return chosen, coefs, 1.0 - current / max(sse0, 1e-300)


def propose(data: record.Data, final: Any) -> tuple[list[str], dict[str, float]] | None:
    """The equations and the sparse sets of library terms that explain their residuals on
    held-out samples: the best equation, and any other whose terms remove at least
    `SECOND_EQUATION_GAIN` of its held-out residual (None when no group passes)."""
    sig = _signals(data)
    res = equation_residuals(data, final)
    p = final.params
    force = {"beam": res["beam"], "drive1": -p["r_1"] * res["drive1"]}
    force["drive2"] = p["r_2"] * res["drive2"]
    keep = np.zeros(len(data), bool)
    keep[int(record.BURN_IN_S * data.fs) :] = True
    train, test = data.train & keep, data.test & keep
    found: list[tuple[float, str, dict[str, float]]] = []
    for eq, target in force.items():
        target = target - np.mean(target[train])
        groups = library(eq, sig, target, train)
        cols = {k: _basis(k, sig) for g in groups for k in g}
        keys, coefs, gain = _pursuit(target, cols, groups, train, test)
        if keys:
            found.append((gain, eq, coefs))
    if not found:
        return None
    found.sort(key=lambda z: -z[0])
    eqs = [found[0][1]]
    coefs = dict(found[0][2])
    for gain, eq, c in found[1:]:
        if gain >= SECOND_EQUATION_GAIN:
            eqs.append(eq)
            coefs.update(c)
    return eqs, coefs


def _equation(key: str) -> str:
    """The equation a term key belongs to (``beam``, ``drive1``, ``drive2``, `MEASUREMENT`)."""
    eq = key.split("__")[0][len("term_") :]
    return MEASUREMENT if eq == "measurement" else eq


def expression(coefs: dict[str, float]) -> str:
    """The discovered generalized force (or recorded x_n) as a readable expression."""
    by_eq: dict[str, list[str]] = {}
    for key, c in coefs.items():
        _, f = term_basis(key)
        by_eq.setdefault(_equation(key), []).append(f"{c:+.4g}" if f == 1 else f"{c:+.4g}*{f}")
    parts = []
    for eq, p in by_eq.items():
        if eq == MEASUREMENT:
            parts.append("x_n_recorded = x_n " + " ".join(p))
        else:
            parts.append(f"{eq}: " + " ".join(p).lstrip("+"))
    return "; ".join(parts)


def _groups_of(keys: tuple[str, ...]) -> dict[str, list[str]]:
    """Terms as the regression chose them: a sin/cos pair of one period is one group."""
    pairs: dict[str, list[str]] = {}
    for k in keys:
        pairs.setdefault(k.replace("__cos", "__sin"), []).append(k)
    return pairs


def confirm(
    data: record.Data,
    final: Any,
    weights: np.ndarray,
    eqs: list[str],
    coefs: dict[str, float],
) -> DiscoveredTerm:
    """Refit the whole model with the proposed terms (coefficients free) on the training
    blocks; groups whose coefficients stay within two standard errors of zero are dropped and
    the model refit once more.  Its held-out gap, coefficients, standard errors, and whether
    it passes."""
    from cabledamp.diagnosis.refit import model_groups
    from cabledamp.diagnosis.scores import held_out_gap

    keys = tuple(sorted(coefs))
    f: refit.Fit | None = None
    std: dict[str, float] = {}
    for _ in range(2):
        effects = tuple(final.effects) + keys
        start: Params = dict(final.params)
        start.update({k: coefs[k] for k in keys})
        groups = model_groups(tuple(final.effects), data) + tuple((k,) for k in keys)
        f = refit.output_error_fit(effects, start, data, groups, weights, max_iter=8)
        std = {k: float(f.std.get(k, np.nan)) for k in keys}
        keep = [
            g
            for g in _groups_of(keys).values()
            if any(np.isfinite(std[k]) and abs(f.params[k]) > 2 * std[k] for k in g)
        ]
        kept = tuple(sorted(k for g in keep for k in g))
        if kept == keys or not kept:
            break
        keys = kept
    assert f is not None
    gap = held_out_gap(f.sim.y, data) if np.isfinite(f.cost) else float("nan")
    score = gap * (1.0 + 0.01 * len(keys))
    improvement = 1.0 - score / final.gap if final.gap > 0 else 0.0
    coef_fit = {k: float(f.params[k]) for k in keys}
    significant = all(
        any(np.isfinite(std[k]) and abs(coef_fit[k]) > 2 * std[k] for k in g)
        for g in _groups_of(keys).values()
    )
    passes = bool(np.isfinite(gap) and improvement > TERM_THRESHOLD and significant)
    used = sorted({_equation(k) for k in keys})
    return DiscoveredTerm(
        equation=" + ".join(e for e in eqs if e in used) or " + ".join(eqs),
        expression=expression(coef_fit),
        coefficients=coef_fit,
        std_errors={k: std[k] for k in keys},
        gap_after=gap,
        improvement=improvement,
        passes=passes,
        in_parameter_file=passes,
        fit=f,
    )


def measurement_start(data: record.Data, final: Any) -> dict[str, float]:
    """Least-squares coefficients of the x_n measurement's terms (`MEASUREMENT_KEYS`) with the
    final model's other parameters held: the output residual of x_n regressed, on the training
    blocks, on the map's sensitivities at zero (the drift-removed simulated x_n and x_n^2)."""
    from cabledamp.diagnosis.outputs import simulate_outputs

    keys = MEASUREMENT_KEYS
    params: Params = dict(final.params)
    params.update({k: 0.0 for k in keys})
    sim = simulate_outputs(tuple(final.effects) + keys, params, data, tuple((k,) for k in keys))
    a = sim.dy[:, 0, :]
    res = data.y[:, 0] - sim.y[:, 0]
    scale = np.maximum(np.std(a[data.train], axis=0), 1e-300)
    coef, *_ = np.linalg.lstsq(a[data.train] / scale, res[data.train], rcond=None)
    return {k: float(c) for k, c in zip(keys, coef / scale, strict=True)}


def measurement_term(data: record.Data, final: Any, weights: np.ndarray) -> DiscoveredTerm:
    """A gain error and a quadratic nonlinearity of the recorded x_n: started from their
    least-squares fit to the output residual, confirmed like an equation term (`confirm`)."""
    return confirm(data, final, weights, [MEASUREMENT], measurement_start(data, final))


def _confirmed(job: tuple[Callable[..., DiscoveredTerm], tuple]) -> DiscoveredTerm | None:
    fn, args = job
    try:
        return fn(*args)
    except NUMERICAL_ERRORS:
        return None


def discover(
    data: record.Data, final: Any, weights: np.ndarray, pool: Executor | None = None
) -> list[DiscoveredTerm]:
    """Terms beyond the named effects that pass the held-out test, best first (each with
    the refit model's gap and its refit, ``fit``).  The parameter file holds the best
    one: a further passing term is reported with ``in_parameter_file`` false.  With a pool,
    the equation term and the measurement correction are confirmed in parallel processes."""
    jobs: list[tuple[Callable[..., DiscoveredTerm], tuple]] = []
    proposal = propose(data, final)
    if proposal is not None:
        eqs, coefs = proposal
        jobs.append((confirm, (data, final, weights, eqs, coefs)))
    jobs.append((measurement_term, (data, final, weights)))
    if pool is not None and len(jobs) > 1:
        results = list(pool.map(_confirmed, jobs))
    else:
        results = [_confirmed(job) for job in jobs]
    out = sorted((t for t in results if t is not None and t.passes), key=lambda t: t.gap_after)
    return out[:1] + [dataclasses.replace(t, in_parameter_file=False) for t in out[1:]]
