"""Cable and drive parameters from measured records, Secs. 2.1.2-2.1.3 (Eqs. (14)-(23)).

Step 1, cables (Eqs. (14)-(18)): the beam balance

    m x_n'' + b (x_n' - x') + k (x_n - x) - w = k_L V1 + b_L V2,
    V1 = xi_2/L_2 cos(alpha_2) - xi_1/L_1 cos(alpha_1),  V2 = the same with xi_i',

is stacked over all samples and solved for (k_L, b_L) by least squares.  Step 2, drives (Eqs.
(19)-(23)), for each drive i:

    +/- F_i r_i = k_ti i_i - I_i phi_i'' - b_Mi phi_i',   F_i = k_L/L_i xi_i + b_L/L_i xi_i'

(+ for drive 1, - for drive 2) with the k_L, b_L of step 1.  The columns of Eq. (21) are
[i_i, -phi_i'', -phi_i']; the matrix as printed has -phi_i' twice, which is rank-deficient:
`identify` builds the printed matrix too, measures its rank and reports the finding.

xi_i, xi_i', L_i, alpha_i are the exact Eqs. (3)-(5), taken from the model value
(`cabledamp.derivation.model.paper_model`) through its CasADi translation, never retyped.
Derivatives come from zero-phase low-pass filtering and Savitzky-Golay differentiation
(`cabledamp.numerics.record_prep.IDENTIFICATION`).  Every column of a least-squares problem is
then high-passed at 0.3 Hz (the paper's drift removal): the filter is linear, so the equations
stay exact while the tracker drift, sensor offsets, the unknown encoder zeros and the static
preload drop out.

Geometry (r, r_i, y_n, y_i, dx_i) and the beam (m, k, b) come from the parameter file as
known; its k_L, b_L and drive values are not used (the problems are linear: no start value).
Standard errors are heteroscedasticity- and autocorrelation-consistent (Newey-West, Bartlett
weights): the filtered residuals are strongly correlated from sample to sample.
"""

from __future__ import annotations

import functools
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field, replace

import casadi as ca
import numpy as np

from cabledamp.core.errors import InputError
from cabledamp.core.params import PARAMETER_NAMES, Params
from cabledamp.core.records import Record
from cabledamp.derivation import linearize as lin
from cabledamp.derivation import symbols as s
from cabledamp.derivation.effects import param_values
from cabledamp.derivation.model import Model, paper_model
from cabledamp.derivation.regressors import identification_columns
from cabledamp.numerics.buffered import evaluate
from cabledamp.numerics.casadi_functions import quantities, to_casadi
from cabledamp.numerics.record_prep import IDENTIFICATION, prepare_signals, remove_drift
from cabledamp.numerics.signals import excitation_db, nrmse
from cabledamp.numerics.simulate import simulate, simulate_prescribed

IDENTIFIED = ("k_L", "b_L", "I_1", "I_2", "b_M1", "b_M2", "k_t1", "k_t2")
DEFAULT_CUTOFF = IDENTIFICATION.cutoff  # Hz: the low-pass before differentiation
EXCITATION_DB = 20.0  # a signal is excited when its in-band density exceeds its floor by this
MIN_SECONDS = 10.0  # s: three periods of the 0.3 Hz drift limit
VERIFY_CUTOFF_FACTOR = 4.0  # verification inputs: low-pass at this multiple of the cut-off
EDGE_SECONDS = 0.1  # samples dropped at both ends (filter and derivative start-up)
GEOMETRY = (s.xi1, s.xi2, s.xid1, s.xid2, s.L1, s.L2, s.alpha1, s.alpha2)


@dataclass
class LeastSquares:
    """One least-squares problem U = V theta: the estimate and its quality."""

    name: str
    names: tuple[str, ...]
    values: np.ndarray
    std_errors: np.ndarray
    condition_number: float  # of V as posed (Eq. (18) or (23))
    condition_number_scaled: float  # of V with unit-norm columns (collinearity alone)
    rank: int
    rows: int
    residual_rms: float
    r_squared: float

    def as_dict(self) -> dict[str, object]:
        """JSON form."""
        return {
            "parameters": dict(zip(self.names, self.values.tolist(), strict=True)),
            "std_errors": dict(zip(self.names, self.std_errors.tolist(), strict=True)),
            "condition_number": self.condition_number,
            "condition_number_scaled": self.condition_number_scaled,
            "rank": self.rank,
            "rows": self.rows,
            "residual_rms": self.residual_rms,
            "r_squared": self.r_squared,
        }


@dataclass
class Prepared:
    """A record's filtered signals, derivatives and exact geometry on the kept samples."""

    source: str
    fs: float
    t: np.ndarray
    sig: dict[str, np.ndarray]
    excitation: dict[str, float]
    keep: slice


@dataclass
class Identification:
    """The result of `identify`."""

    parameters: dict[str, float]
    std_errors: dict[str, float | None]
    problems: dict[str, LeastSquares]
    printed_eq21: dict[str, dict[str, object]]
    notes: list[str]
    not_identified: dict[str, str]
    excitation: dict[str, dict[str, float]]
    cutoff: float = DEFAULT_CUTOFF
    prepared: list[Prepared] = field(repr=False, default_factory=list)

    @property
    def condition_numbers(self) -> dict[str, float]:
        """Condition number of each least-squares problem as posed."""
        return {k: p.condition_number for k, p in self.problems.items()}


@dataclass(frozen=True)
class RecordCheck:
    """The verification of one record: drift-removed traces on the kept samples, their NRMSE.

    ``simulated``, ``measured`` and ``nrmse`` are keyed by trace: ``x_n``, ``phi1``, ``phi2``
    (the sub-models) and ``full_x_n``, ``full_phi1``, ``full_phi2`` (the whole model driven by
    the measured currents).
    """

    t: np.ndarray
    simulated: dict[str, np.ndarray]
    measured: dict[str, np.ndarray]
    nrmse: dict[str, float]


# --- geometry from the model value -----------------------------------------------------------
def base_model() -> Model:
    """The effect-free model value of Eqs. (1)-(6)."""
    return paper_model()


@functools.cache
def geometry_function() -> ca.Function:
    """CasADi (x, u, d, p) -> [xi_1, xi_2, xi_1', xi_2', L_1, L_2, alpha_1, alpha_2].

    Translated from the definitions of the model value (Eqs. (3)-(5)).
    """
    return quantities(base_model(), list(GEOMETRY), "cabledamp_geometry")


def cable_geometry(params: Params, states: np.ndarray) -> dict[str, np.ndarray]:
    """Exact Eqs. (3)-(5) along states (N x 6: x_n, phi1, phi2, xd_n, phid1, phid2)."""
    fn = geometry_function()
    n = states.shape[0]
    p = np.array(param_values(base_model(), params))
    out = evaluate(fn.map(n), states.T, np.zeros((2, n)), np.zeros((3, n)), p)[0].T
    return {str(sym): out[:, j] for j, sym in enumerate(GEOMETRY)}


# --- signals ---------------------------------------------------------------------------------
def prepare(record: Record, params: Params, cutoff: float = DEFAULT_CUTOFF) -> Prepared:
    """Filter a record, differentiate it, evaluate the geometry, measure the excitation."""
    fs = record.fs
    if not (0.0 < cutoff < 0.5 * fs):
        raise InputError(record.source, "t", f"cutoff {cutoff:g} Hz must lie below fs/2")
    n = len(record)
    edge = max(int(EDGE_SECONDS * fs), 10)
    if n < 2 * edge + 200 or record.t[-1] - record.t[0] < MIN_SECONDS:
        raise InputError(
            record.source,
            "t",
            f"record too short ({record.t[-1] - record.t[0]:.3g} s); identification needs at "
            f"least {MIN_SECONDS:g} s (three periods of the 0.3 Hz drift limit)",
        )
    sig = prepare_signals(record.columns, fs, replace(IDENTIFICATION, cutoff=cutoff))
    states = np.column_stack(
        [sig["x_n"], sig["phi1"], sig["phi2"], sig["x_n_d"], sig["phi1_d"], sig["phi2_d"]]
    )
    sig.update(cable_geometry(params, states))
    band = (0.4, cutoff)
    exc = {c: excitation_db(record[c], fs, band) for c in ("i1", "i2", "phi1", "phi2", "x_n")}
    return Prepared(record.source, fs, record.t, sig, exc, slice(edge, n - edge))


def excited(prep: Prepared, column: str) -> bool:
    """Whether a column stands out of its noise floor by `EXCITATION_DB` in the band."""
    return prep.excitation[column] >= EXCITATION_DB


def check_excitation(prep: Prepared) -> None:
    """Refuse a record that excites neither drive or does not move the beam tip."""
    e = prep.excitation
    if not (excited(prep, "i1") or excited(prep, "i2")):
        raise InputError(
            prep.source,
            "i1",
            f"neither drive current is excited (i1 {e['i1']:.1f} dB, i2 {e['i2']:.1f} dB above "
            f"the noise floor, need {EXCITATION_DB:g} dB): the record does not excite the cable "
            "and drive dynamics; record a sweep on one drive with preload on the other",
        )
    if not excited(prep, "x_n"):
        raise InputError(
            prep.source,
            "x_n",
            f"the beam tip does not move measurably ({e['x_n']:.1f} dB above the noise floor, "
            f"need {EXCITATION_DB:g} dB): k_L, b_L cannot be identified; raise the sweep amplitude",
        )


# --- least squares ---------------------------------------------------------------------------
def newey_west(X: np.ndarray, e: np.ndarray, lags: int) -> np.ndarray:
    """HAC covariance of the least-squares estimate (Bartlett weights up to ``lags``)."""
    g = X * e[:, None]
    S = g.T @ g
    for lag in range(1, lags + 1):
        gam = g[lag:].T @ g[:-lag]
        S += (1.0 - lag / (lags + 1.0)) * (gam + gam.T)
    inv = np.linalg.inv(X.T @ X)
    return inv @ S @ inv


def least_squares(
    name: str, U: np.ndarray, V: np.ndarray, names: tuple[str, ...], lags: int
) -> LeastSquares:
    """theta = (V^T V)^-1 V^T U (Eqs. (18), (23)), solved on unit-norm columns."""
    norms = np.linalg.norm(V, axis=0)
    norms[norms == 0] = 1.0
    Vs = V / norms
    sv = np.linalg.svd(V, compute_uv=False)
    svs = np.linalg.svd(Vs, compute_uv=False)
    rank = int(np.sum(svs > svs[0] * 1e-10))
    if rank < V.shape[1]:
        raise InputError(
            name, names[int(np.argmin(norms))], "the regressor matrix is rank-deficient"
        )
    theta_s, *_ = np.linalg.lstsq(Vs, U, rcond=None)
    theta = theta_s / norms
    resid = U - V @ theta
    cov = newey_west(Vs, resid, lags) / np.outer(norms, norms)
    ss_tot = float(np.sum((U - U.mean()) ** 2))
    return LeastSquares(
        name=name,
        names=names,
        values=theta,
        std_errors=np.sqrt(np.abs(np.diag(cov))),
        condition_number=float(sv[0] / sv[-1]),
        condition_number_scaled=float(svs[0] / svs[-1]),
        rank=rank,
        rows=len(U),
        residual_rms=float(np.sqrt(np.mean(resid**2))),
        r_squared=1.0 - float(np.sum(resid**2)) / ss_tot if ss_tot > 0 else 0.0,
    )


def _hp(prep: Prepared, column: np.ndarray) -> np.ndarray:
    """The kept samples of one regression column, then drift removal.

    In this order: the start-up of the low-pass and of the derivatives at the record's ends
    is cut away before the long 0.3 Hz high-pass could spread it into the kept samples.
    """
    return remove_drift(column[prep.keep], prep.fs, IDENTIFICATION)


# record signal of each symbol the regressors of Eqs. (15)-(16), (20)-(21) use
_SIGNALS: dict[str, str] = {
    "x_n": "x_n",
    "xd_n": "x_n_d",
    "xdd_n": "x_n_dd",
    "x": "x",
    "xd": "x_d",
    "w": "w",
    **{f"{q}{j}": f"{q}{j}" for q in ("phi", "i") for j in (1, 2)},
    **{f"phid{j}": f"phi{j}_d" for j in (1, 2)},
    **{f"phidd{j}": f"phi{j}_dd" for j in (1, 2)},
    **{f"{q}_{j}": f"{q}_{j}" for q in ("xi", "xid", "L", "alpha") for j in (1, 2)},
}


@functools.cache
def _regressor_function(which: str, printed: bool) -> tuple[ca.Function, tuple[str, ...]]:
    """CasADi translation of U and the columns of one identification equation.

    ``which``: "cable" (Eq. (14): U, V1, V2 of (15)-(16), tip force kept) or "drive1"/"drive2"
    (Eq. (19): U and the k_t, I, b_M columns of (20)-(21); ``printed`` puts -phi' in the I
    column, as Eq. (21) is printed).  Returns the function and its input names.
    """
    cols = identification_columns(tip_force=True)
    if which == "cable":
        exprs = [cols["eq16"][name] for name in ("U", "V1", "V2")]
    else:
        j = int(which[-1]) - 1
        exprs = [cols["eq21"]["U"][j]] + [cols["eq21"]["V"][j, 3 * j + c] for c in range(3)]
        if printed:
            phidd, phid = (lin.phidd1, s.phid1) if j == 0 else (lin.phidd2, s.phid2)
            exprs[2] = exprs[2].xreplace({phidd: phid})
    symbols = sorted(set().union(*(e.free_symbols for e in exprs)), key=str)
    names = tuple(str(sym) for sym in symbols)
    args = [ca.SX.sym(n) for n in names]
    out = to_casadi(exprs, symbols, args)
    return ca.Function(f"regressors_{which}", args, [ca.vertcat(*out)]), names


def _columns(
    prep: Prepared, values: Params, which: str, printed: bool = False
) -> tuple[np.ndarray, np.ndarray]:
    fn, names = _regressor_function(which, printed)
    n = len(prep.t)
    args = [
        prep.sig[_SIGNALS[name]] if name in _SIGNALS else np.full(n, values[name]) for name in names
    ]
    out = evaluate(fn.map(n), *[a[None, :] for a in args])[0]
    return out[0], out[1:].T


def cable_columns(prep: Prepared, params: Params) -> tuple[np.ndarray, np.ndarray]:
    """U of Eq. (15) (with the tip force) and [V1 V2] of Eq. (16), before drift removal."""
    return _columns(prep, params, "cable")


def drive_columns(
    prep: Prepared, params: Params, k_L: float, b_L: float, drive: int, printed: bool = False
) -> tuple[np.ndarray, np.ndarray]:
    """U of Eq. (20) and V of Eq. (21) for one drive, before drift removal (all samples).

    Columns [i, -phi'', -phi'] (for k_t, I, b_M); ``printed=True`` gives Eq. (21) as printed,
    [i, -phi', -phi'].  The cable force in U uses the identified k_L, b_L.
    """
    return _columns(prep, {**params, "k_L": k_L, "b_L": b_L}, f"drive{drive}", printed)


def _stack(
    preps: list[Prepared], build: Callable[[Prepared], tuple[np.ndarray, np.ndarray]]
) -> tuple[np.ndarray, np.ndarray]:
    Us, Vs = [], []
    for prep in preps:
        U, V = build(prep)
        Us.append(_hp(prep, U))
        Vs.append(np.column_stack([_hp(prep, V[:, c]) for c in range(V.shape[1])]))
    return np.concatenate(Us), np.vstack(Vs)


def printed_eq21_rank(V: np.ndarray) -> dict[str, object]:
    """Rank and condition number of Eq. (21) as printed (drift-removed, stacked rows)."""
    norms = np.linalg.norm(V, axis=0)
    norms[norms == 0] = 1.0
    sv = np.linalg.svd(V / norms, compute_uv=False)
    rank = int(np.sum(sv > sv[0] * 1e-10))
    cond = float(sv[0] / sv[-1]) if sv[-1] > 0 else float("inf")
    identical = bool(np.allclose(V[:, 1], V[:, 2]))
    return {
        "rank": rank,
        "columns": V.shape[1],
        "condition_number_scaled": cond,
        "columns_2_and_3_identical": identical,
        "rank_deficient": rank < V.shape[1],
    }


def identify(
    records: list[Record], params: Params, cutoff: float = DEFAULT_CUTOFF
) -> Identification:
    """k_L, b_L (Eqs. (14)-(18)), then I_i, b_Mi, k_ti (Eqs. (19)-(23)) from the records."""
    if not records:
        raise InputError("identify", "data", "give at least one record")
    preps = [prepare(r, params, cutoff) for r in records]
    for prep in preps:
        check_excitation(prep)
    lags = min(int(0.25 * preps[0].fs), 500)
    notes: list[str] = []
    problems: dict[str, LeastSquares] = {}
    values: dict[str, float] = {}
    errors: dict[str, float | None] = {}
    not_identified: dict[str, str] = {}

    U, V = _stack(preps, lambda p: cable_columns(p, params))
    cable = least_squares("cable (Eqs. 14-18)", U, V, ("k_L", "b_L"), lags)
    problems["cable"] = cable
    for n, v, e in zip(cable.names, cable.values, cable.std_errors, strict=True):
        values[n], errors[n] = float(v), float(e)
    k_L, b_L = values["k_L"], values["b_L"]
    if k_L <= 0:
        raise InputError(
            preps[0].source,
            "x_n",
            f"identified k_L = {k_L:.4g} N is not positive; the record "
            "does not follow Eq. (14) (check the geometry and the beam values in --params)",
        )

    printed: dict[str, dict[str, object]] = {}
    for drive in (1, 2):
        j = str(drive)
        names = (f"k_t{j}", f"I_{j}", f"b_M{j}")
        columns = functools.partial(drive_columns, params=params, k_L=k_L, b_L=b_L, drive=drive)
        U, V = _stack(preps, columns)
        _, Vp = _stack(preps, functools.partial(columns, printed=True))
        printed[f"drive{j}"] = printed_eq21_rank(Vp)
        current = any(excited(p, f"i{j}") for p in preps)
        motion = any(excited(p, f"phi{j}") for p in preps)
        if current and motion:
            lsq = least_squares(f"drive {j} (Eqs. 19-23)", U, V, names, lags)
        elif motion:
            reason = f"i{j} is constant in every record: k_t{j} is not excited"
            not_identified[f"k_t{j}"] = reason + "; the parameter file's value is used"
            U_fix = U - V[:, 0] * params[f"k_t{j}"]
            lsq = least_squares(f"drive {j} (Eqs. 19-23)", U_fix, V[:, 1:], names[1:], lags)
            values[f"k_t{j}"], errors[f"k_t{j}"] = float(params[f"k_t{j}"]), None
            notes.append(f"drive {j}: {reason}; I_{j}, b_M{j} from the rotor's cable-driven motion")
        else:
            for n in names:
                not_identified[n] = f"phi{j} does not move in any record; the file's value is used"
                values[n], errors[n] = float(params[n]), None
            continue
        problems[f"drive{j}"] = lsq
        for n, v, e in zip(lsq.names, lsq.values, lsq.std_errors, strict=True):
            values[n], errors[n] = float(v), float(e)

    if any(p["rank_deficient"] for p in printed.values()):
        notes.append(
            "Eq. (21) as printed has -phid in columns 2 and 3 (rank "
            + ", ".join(f"{k} {v['rank']} of {v['columns']}" for k, v in printed.items())
            + "): V^T V is singular and Eq. (23) has no solution; the I_i column must be -phidd "
            "(Eq. (19)), which is what was solved"
        )
    for n in IDENTIFIED:
        if values[n] <= 0 and n not in not_identified:
            notes.append(
                f"{n} = {values[n]:.4g} is not physical: the records do not follow the model "
                "(a missing effect?); the verification uses the file's value instead"
            )
    return Identification(
        parameters={n: values[n] for n in IDENTIFIED},
        std_errors={n: errors[n] for n in IDENTIFIED},
        problems=problems,
        printed_eq21=printed,
        notes=notes,
        not_identified=not_identified,
        excitation={p.source: p.excitation for p in preps},
        cutoff=cutoff,
        prepared=preps,
    )


def identified_params(params: Params, result: Identification) -> Params:
    """The parameter set with the identified values put in (geometry and beam kept)."""
    out = dict(params)
    for n, v in result.parameters.items():
        if v > 0:
            out[n] = v
    return out


# --- verification, as Figs. 6-11 ---------------------------------------------------------------
def simulate_submodel(
    params: Params,
    prep: Prepared,
    which: str,
    u: np.ndarray,
    d: np.ndarray,
) -> np.ndarray:
    """Integrate one balance of Eq. (1) with the other states taken from the record.

    ``which``: "x_n" (Eq. (14) with phi1, phi2, x as inputs, Figs. 6-7), "phi1" or "phi2"
    (Eq. (19) with the current and x_n as inputs, Figs. 9-10).  Returns the simulated
    coordinate on the kept samples, started at its filtered measured value.
    """
    free = {"x_n": (0, 3), "phi1": (1, 4), "phi2": (2, 5)}[which]
    g = prep.sig
    meas = np.column_stack([g["x_n"], g["phi1"], g["phi2"], g["x_n_d"], g["phi1_d"], g["phi2_d"]])
    keep = prep.keep
    out = simulate_prescribed(
        params, prep.t[keep], free, meas[keep], u[keep], d[keep], model=paper_model()
    )
    return out[:, 0]


def verify(params: Params, result: Identification, records: list[Record]) -> dict[str, RecordCheck]:
    """Simulate the identified model with each record's inputs; traces and NRMSE per record.

    For each record: the cable check (x_n from Eq. (14) with measured phi1, phi2, x), the drive
    checks (phi_i from Eq. (19) with measured i_i, x_n), and the whole model driven by the
    measured currents alone.  The measured inputs are low-passed only at 4x the identification
    cut-off (the record's currents are used as they are).  A constant force / torque offset
    (the static part the drift removal drops: encoder zeros, sensor offsets) is estimated so
    that each simulation starts in its equilibrium.  Traces are compared after drift removal
    (as Figs. 6-11).
    """
    p = identified_params(params, result)
    out: dict[str, RecordCheck] = {}
    for k, rec in enumerate(records):
        prep = prepare(rec, params, min(VERIFY_CUTOFF_FACTOR * result.cutoff, 0.4 * rec.fs))
        prep.sig["i1"], prep.sig["i2"] = rec["i1"], rec["i2"]
        g = prep.sig
        keep = prep.keep
        U, V = cable_columns(prep, params)
        w_off = float(np.mean((U - V @ np.array([p["k_L"], p["b_L"]]))[keep]))
        d = np.column_stack([g["x"], g["x_d"], g["w"] + w_off])
        u = np.column_stack([g["i1"], g["i2"]])
        traces: dict[str, np.ndarray] = {}
        measured: dict[str, np.ndarray] = {}
        traces["x_n"] = simulate_submodel(p, prep, "x_n", u, d)
        u_drive = u.copy()
        for drive in (1, 2):
            j = str(drive)
            Ud, Vd = drive_columns(prep, p, p["k_L"], p["b_L"], drive)
            theta = np.array([p[f"k_t{j}"], p[f"I_{j}"], p[f"b_M{j}"]])
            torque_off = float(np.mean((Vd @ theta - Ud)[keep]))
            u_drive[:, drive - 1] = g[f"i{j}"] - torque_off / p[f"k_t{j}"]
        d_meas = np.column_stack([g["x"], g["x_d"], g["w"]])
        for name in ("phi1", "phi2"):
            traces[name] = simulate_submodel(p, prep, name, u_drive, d_meas)
        full = simulate(
            {n: p[n] for n in PARAMETER_NAMES},
            prep.t[keep],
            u_drive[keep],
            d=d[keep],
            model=base_model(),
        )
        for name in ("x_n", "phi1", "phi2"):
            traces["full_" + name] = full[name]
            measured[name] = rec[name][keep]
        for name in ("x_n", "phi1", "phi2"):
            measured["full_" + name] = measured[name]
        hp = {n: remove_drift(v, prep.fs, IDENTIFICATION) for n, v in traces.items()}
        mp = {n: remove_drift(v, prep.fs, IDENTIFICATION) for n, v in measured.items()}
        key = _record_key(rec.source, k, out)
        out[key] = RecordCheck(
            t=prep.t[keep],
            simulated=hp,
            measured=mp,
            nrmse={n: nrmse(hp[n], mp[n]) for n in hp},
        )
    return out


def _record_key(source: str, index: int, taken: Mapping[str, object]) -> str:
    from pathlib import Path

    key = Path(source).stem or f"record{index + 1}"
    return key if key not in taken else f"{key}_{index + 1}"
