"""The equation-error start of the discrepancy workflow (Eqs. (14)-(23), all three equations).

The paper's linear least squares on all three equations of Eq. (1) at once, on the training
samples, with every column filtered by one zero-phase low-pass and the derivatives taken under
that same filter (`cabledamp.numerics.record_prep.filtered_derivatives`, so the acceleration is
never filtered twice).  Effects whose parameters enter linearly add columns (dry friction:
the filtered -sign(phid_i); a short current lag: -di_i/dt).  It gives the starting values of the
output-error refit and the per-equation residuals.
"""

from __future__ import annotations

import dataclasses
import functools
from dataclasses import dataclass

import casadi as ca
import numpy as np

from cabledamp.core.params import Params
from cabledamp.derivation import symbols as s
from cabledamp.derivation.model import paper_model
from cabledamp.diagnosis.record import Data, filter_cutoff
from cabledamp.diagnosis.refit import LOWER
from cabledamp.identification.cable_drive import newey_west
from cabledamp.numerics.casadi_functions import quantities
from cabledamp.numerics.record_prep import filtered_derivatives
from cabledamp.numerics.signals import delayed


@functools.lru_cache(maxsize=1)
def _geometry() -> ca.Function:
    syms = [s.L1, s.L2, s.alpha1, s.alpha2, s.xi1, s.xi2, s.xid1, s.xid2]
    return quantities(paper_model(), syms, "geometry")


@dataclass
class EquationError:
    """The per-equation regression: targets, columns and the training/test masks."""

    rows: dict[str, np.ndarray]  # equation -> N x ncol matrix of columns
    target: dict[str, np.ndarray]  # equation -> N target
    names: list[str]
    cable_terms: dict[str, np.ndarray]  # xi_i / L_i, xid_i / L_i, cos(alpha_i)


def equation_error_system(data: Data, params: Params) -> EquationError:
    """Columns of the three equations of Eq. (1), each filtered by the same low-pass."""
    f = data.filt
    n = len(data)
    states = np.vstack(
        [f["x_n"][0], f["phi1"][0], f["phi2"][0], f["x_n"][1], f["phi1"][1], f["phi2"][1]]
    )
    geo = _geometry().map(n)
    pv = np.tile(np.array([params[k] for k in (str(p) for p in paper_model().params)])[:, None], n)
    q = np.array(geo(states, np.zeros((2, n)), np.zeros((3, n)), pv)).T
    L1, L2, a1, a2, xi1, xi2, xid1, xid2 = q.T
    c1, c2 = np.cos(a1), np.cos(a2)
    i1f = filtered_derivatives(data.u[:, 0], data.fs, _cutoff(data), nder=1)
    i2f = filtered_derivatives(data.u[:, 1], data.fs, _cutoff(data), nder=1)
    wf = filtered_derivatives(data.d[:, 2], data.fs, _cutoff(data), nder=0)[0]
    m, k, b = params["m"], params["k"], params["b"]
    r1, r2 = params["r_1"], params["r_2"]
    names = ["k_L", "b_L", "k_t1", "I_1", "b_M1", "k_t2", "I_2", "b_M2"]
    z = np.zeros(n)
    beam_t = m * f["x_n"][2] + b * (f["x_n"][1] - f["x"][1]) + k * (f["x_n"][0] - f["x"][0]) - wf
    beam = np.column_stack(
        [c2 * xi2 / L2 - c1 * xi1 / L1, c2 * xid2 / L2 - c1 * xid1 / L1, z, z, z, z, z, z]
    )
    d1 = np.column_stack(
        [xi1 / L1, xid1 / L1, -i1f[0] / r1, f["phi1"][2] / r1, f["phi1"][1] / r1, z, z, z]
    )
    d2 = np.column_stack(
        [xi2 / L2, xid2 / L2, z, z, z, i2f[0] / r2, -f["phi2"][2] / r2, -f["phi2"][1] / r2]
    )
    return EquationError(
        rows={"beam": beam, "drive1": d1, "drive2": d2},
        target={"beam": beam_t, "drive1": z.copy(), "drive2": z.copy()},
        names=names,
        cable_terms={
            "xi1/L1": xi1 / L1,
            "xi2/L2": xi2 / L2,
            "xid1/L1": xid1 / L1,
            "xid2/L2": xid2 / L2,
            "cos1": c1,
            "cos2": c2,
            "di1": i1f[1],
            "di2": i2f[1],
            "sign1": _low_pass(np.sign(f["phi1"][1]), data),
            "sign2": _low_pass(np.sign(f["phi2"][1]), data),
        },
    )


def _cutoff(data: Data) -> float:
    return filter_cutoff(data.fs)


def _low_pass(y: np.ndarray, data: Data) -> np.ndarray:
    """A column computed from filtered signals, under the same low-pass as the others (the
    sign of a noisy velocity chatters; unfiltered, the chatter biases its coefficient low)."""
    return filtered_derivatives(y, data.fs, _cutoff(data), nder=0)[0]


def equation_error_fit(
    data: Data,
    params: Params,
    extra: dict[str, list[tuple[str, np.ndarray]]] | None = None,
    slack: bool = False,
    samples: dict[str, np.ndarray] | None = None,
    errors: dict[str, float] | None = None,
) -> tuple[Params, dict[str, np.ndarray], dict[str, float]]:
    """k_L, b_L and the drive parameters by weighted linear LS on the training samples.

    Drive rows are divided by the pulley radius (units of force, like the beam row); rows
    are reweighted once by each equation's residual RMS.  Returns the parameter set and the
    per-equation residuals over the whole record, and the coefficients of the ``extra``
    columns (equation -> [(name, column)]) fitted together with the nominal ones.  With
    ``slack`` a cable's force columns are zero where its computed tension is negative (the
    cable_slack effect; the active set is iterated from ``params``).  ``samples`` (equation
    -> boolean mask) keeps only those training samples of an equation.  A dict passed as
    ``errors`` receives the HAC standard errors of the ``extra`` coefficients (Newey-West over
    `HAC_LAG_S`, as in the identification of Sec. 2.1).
    """
    ee = equation_error_system(data, params)
    extra = extra or {}
    extra_names = [name for cols in extra.values() for name, _ in cols]
    for e in ee.rows:
        add = np.zeros((len(data), len(extra_names)))
        for name, col in extra.get(e, []):
            add[:, extra_names.index(name)] = col
        ee.rows[e] = np.hstack([ee.rows[e], add])
    samples = samples or {}
    masks = {e: data.train & samples.get(e, True) for e in ee.rows}
    wts = {"beam": 1.0, "drive1": 1.0, "drive2": 1.0}
    theta = None
    ct = ee.cable_terms
    k_l, b_l = params["k_L"], params["b_L"]
    for _ in range(5 if slack else 2):
        if slack:
            taut = [k_l * ct[f"xi{i}/L{i}"] + b_l * ct[f"xid{i}/L{i}"] > 0 for i in (1, 2)]
            a1, a2 = taut[0].astype(float), taut[1].astype(float)
            c1, c2 = ct["cos1"], ct["cos2"]
            for j, (q1, q2) in enumerate((("xi1/L1", "xi2/L2"), ("xid1/L1", "xid2/L2"))):
                ee.rows["beam"][:, j] = c2 * a2 * ct[q2] - c1 * a1 * ct[q1]
                ee.rows["drive1"][:, j] = a1 * ct[q1]
                ee.rows["drive2"][:, j] = a2 * ct[q2]
        a = np.vstack([ee.rows[e][masks[e]] * wts[e] for e in wts])
        y = np.concatenate([ee.target[e][masks[e]] * wts[e] for e in wts])
        theta, *_ = np.linalg.lstsq(a, y, rcond=None)
        for e in wts:
            res = ee.target[e][masks[e]] - ee.rows[e][masks[e]] @ theta
            rms = float(np.sqrt(np.mean(res**2)))
            wts[e] = 1.0 / max(rms, 1e-12)
        k_l, b_l = float(theta[0]), float(theta[1])
    assert theta is not None
    if errors is not None and extra_names:
        res = y - a @ theta
        cov = newey_west(a, res, max(1, int(HAC_LAG_S * data.fs)))
        se = np.sqrt(np.maximum(np.diag(cov), 0.0))[len(ee.names) :]
        errors.update({name: float(v) for name, v in zip(extra_names, se, strict=True)})
    out = dict(params)
    for name, v in zip(ee.names, theta[: len(ee.names)], strict=True):
        lo = LOWER.get(name, 1e-6 * abs(params[name]))
        out[name] = float(v) if v > lo else float(max(lo, 0.05 * abs(params[name])))
    residuals = {e: ee.target[e] - ee.rows[e] @ theta for e in wts}
    coeffs = {name: float(v) for name, v in zip(extra_names, theta[len(ee.names) :], strict=True)}
    return out, residuals, coeffs


HAC_LAG_S = 0.05  # the span of residual correlation the standard errors allow for [s]
# a drive's samples enter the dry-friction check only where it slides: |phid_i| above this
# share of its RMS.  Where a drive sticks its friction torque is anything up to tau_ci, not
# tau_ci sign(phid_i) of a noisy velocity, and those samples bias the estimate low
SLIDING_SHARE = 0.2
OFFSET_DRIFT_TERMS = 8  # Legendre polynomials in time: a current sensor's slowly drifting offset
COLLAPSED_SCALE = 0.05  # a drive equation whose k_ti falls below this share sees no friction


def dry_friction_estimate(
    data: Data, params: Params, effects: tuple[str, ...], errors: dict[str, float] | None = None
) -> dict[str, float]:
    """The dry-friction torques tau_c1, tau_c2 seen by the drive equations of Eq. (1).

    A second estimate beside the output-error refit: the -sign(phid_i) columns fitted with the
    nominal ones, where a cable can slacken (``cable_slack`` among ``effects``) its force
    columns on the active set, the -di_i/dt columns (a current loop that lags, modelled or
    not: its torque error would otherwise load the sign columns), and per drive a slowly
    varying torque (`OFFSET_DRIFT_TERMS` Legendre polynomials in time): the offset drift of a
    current sensor.  A drive whose cable slackens integrates that drift, and a friction
    fitted only by output error can take it for dry friction.
    Where the recorded x_n lags (``measurement_delay``), the cable terms use it advanced by
    ``tau_d``.  A drive's equation is fitted on its sliding samples only (`SLIDING_SHARE`).
    The torques of an excited drive are on the scale of ``params``: a drive equation has no
    term of its own that fixes its scale (only the cable forces, through k_L shared with the
    beam equation), so an attenuated k_L scales its every coefficient alike; its torque is
    taken as tau_ci / k_ti of the fit (an equivalent current) times ``params``' k_ti, and is
    zero where the fit's k_ti collapses (below 5 % of ``params``').  A drive held at its
    preload has no k_ti of its own in the fit (its current is constant, like the offset's
    first polynomial): its torque is the fit's coefficient.
    A dict passed as ``errors`` receives the torques' standard errors.
    """
    if "measurement_delay" in effects and params.get("tau_d", 0.0) > 0.0:
        filt = dict(data.filt)
        filt["x_n"] = [delayed(c, -params["tau_d"], data.fs) for c in data.filt["x_n"]]
        data = dataclasses.replace(data, filt=filt)
    ee = equation_error_system(data, params)
    ct = ee.cable_terms
    r1, r2 = params["r_1"], params["r_2"]
    extra: dict[str, list[tuple[str, np.ndarray]]] = {
        "drive1": [("tau_c1", ct["sign1"] / r1)],
        "drive2": [("tau_c2", -ct["sign2"] / r2)],
    }
    extra["drive1"].append(("lag1", ct["di1"] / r1))
    extra["drive2"].append(("lag2", -ct["di2"] / r2))
    tn = 2.0 * (data.t - data.t[0]) / max(float(data.t[-1] - data.t[0]), 1e-12) - 1.0
    for j in range(OFFSET_DRIFT_TERMS):
        col = np.polynomial.legendre.legval(tn, [0.0] * j + [1.0])
        extra["drive1"].append((f"offset1_{j}", col))
        extra["drive2"].append((f"offset2_{j}", col))
    samples: dict[str, np.ndarray] = {}
    se: dict[str, float] = {}
    for i in (1, 2):
        v = np.abs(data.filt[f"phi{i}"][1])
        samples[f"drive{i}"] = v > SLIDING_SHARE * np.sqrt(np.mean(v[data.train] ** 2))
    fit, _, c = equation_error_fit(
        data, params, extra, slack="cable_slack" in effects, samples=samples, errors=se
    )
    scale = {}
    for i, excited in zip((1, 2), data.excited, strict=True):
        kt, kt_fit = params[f"k_t{i}"], fit[f"k_t{i}"]
        scale[f"tau_c{i}"] = 1.0
        if excited:
            scale[f"tau_c{i}"] = kt / kt_fit if kt_fit > COLLAPSED_SCALE * kt else 0.0
    if errors is not None:
        errors.update({k: se[k] * scale[k] for k in scale})
    return {k: c[k] * scale[k] for k in scale}
