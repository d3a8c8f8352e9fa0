"""Exact comparison of the printed equations (printed_equations.toml) with the derivation.

Every printed item (Eqs. (24)-(26), (28), (30), (31), (33), (35), the appendix coefficients of
(37), the identification columns of (16), (21)) is parsed with sympy and compared with what
`linearize` / `statespace` derive from the model value.  The comparison is a polynomial
identity: the numerator of ``together(printed - derived)``, expanded, is zero (no `simplify`).
For a mismatch the item carries the printed and derived forms, the factored difference and the
relative error the slip causes at a parameter set.

Relative error: for a scalar |printed - derived| / |derived| (a matrix entry whose derived value
is 0 is measured against the largest derived entry of its row); for a linear form (Eqs.
(24)-(26)) the largest such ratio over its coefficients; for a transfer function the largest
|G_printed - G_derived| / |G_derived| on 400 frequencies from 0.1 Hz to 200 Hz.  The printed
symbols k_r1, k_r2 are undefined in the paper; they are read as k_t1, k_t2 for the number and
the item says so.
"""

from __future__ import annotations

import tomllib
from dataclasses import dataclass, field
from functools import lru_cache
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np
import sympy as sp

from cabledamp.derivation import geometry, linearize, statespace
from cabledamp.derivation import symbols as sy
from cabledamp.derivation.regressors import identification_columns

k_r1, k_r2 = sp.symbols("k_r1 k_r2", real=True)
SLIP_READING = {k_r1: sy.k_t1, k_r2: sy.k_t2}

_SIGNALS = {
    str(z): z
    for z in (
        sy.x_n,
        sy.phi1,
        sy.phi2,
        sy.xd_n,
        sy.phid1,
        sy.phid2,
        sy.i1,
        sy.i2,
        sy.x,
        sy.xd,
        sy.w,
        sy.xi1,
        sy.xi2,
        sy.xid1,
        sy.xid2,
        linearize.xdd_n,
        linearize.phidd1,
        linearize.phidd2,
    )
}
LOCALS: dict[str, sp.Basic] = {
    **{name: sym for name, sym in sy.P.items()},
    **{str(z): z for z in linearize.OPERATING_POINT_SYMBOLS},
    **_SIGNALS,
    "s": statespace.s,
    "k_r1": k_r1,
    "k_r2": k_r2,
}


def printed_path() -> Path:
    """The transcription file shipped with the package."""
    return Path(str(resources.files("cabledamp.derivation") / "printed_equations.toml"))


def parse(text: str, where: str) -> sp.Expr:
    """Parse one printed formula; every name must be a known symbol of the paper."""
    expr = sp.parse_expr(" ".join(text.split()), local_dict=dict(LOCALS))
    unknown = {str(v) for v in expr.free_symbols} - set(LOCALS)
    if unknown:
        raise ValueError(f"{where}: unknown symbols {sorted(unknown)} in the transcription")
    return expr


@lru_cache(maxsize=2)
def load_printed(path: str | None = None) -> dict[str, Any]:
    """The transcription as a nested dict of strings (and lists of rows)."""
    p = printed_path() if path is None else Path(path)
    return tomllib.loads(p.read_text(encoding="utf-8"))


def identical(a: sp.Expr, b: sp.Expr) -> bool:
    """Exact identity of two rational expressions: numerator of a - b expands to zero."""
    num, _ = sp.fraction(sp.together(sp.expand(a - b)))
    return sp.expand(num) == 0


@dataclass
class Verdict:
    """The comparison of one printed item with its derived form."""

    item: str
    where: str
    printed: sp.Expr
    derived: sp.Expr
    match: bool
    difference: sp.Expr | None = None
    relative_error: float | None = None
    note: str = ""
    extra: dict[str, Any] = field(default_factory=dict)

    def as_dict(self) -> dict[str, Any]:
        """JSON form (expressions as sympy strings)."""
        out: dict[str, Any] = {
            "status": "match" if self.match else "mismatch",
            "where": self.where,
            "printed": str(self.printed),
            "derived": str(self.derived),
        }
        if not self.match:
            out["difference"] = str(self.difference)
            out["relative_error"] = self.relative_error
        if self.note:
            out["note"] = self.note
        out.update(self.extra)
        return out


def _num(expr: sp.Expr, vals: dict[sp.Symbol, float]) -> complex:
    return complex(sp.N(expr.xreplace(SLIP_READING).xreplace(vals)))


def _slip_note(printed: sp.Expr) -> str:
    slips = sorted(str(v) for v in printed.free_symbols if v in SLIP_READING)
    if not slips:
        return ""
    return (
        f"{', '.join(slips)} is not a symbol of the paper (its current constants are k_t1, "
        "k_t2); the relative error reads it as k_t"
    )


def _compare(
    item: str,
    where: str,
    printed: sp.Expr,
    derived: sp.Expr,
    vals: dict[sp.Symbol, float],
    kind: str = "scalar",
    scale: float | None = None,
    variables: list[sp.Symbol] | None = None,
) -> Verdict:
    match = identical(printed, derived)
    v = Verdict(item, where, printed, derived, match, note=_slip_note(printed))
    if match:
        return v
    v.difference = sp.factor(sp.together(printed - derived))
    if kind == "scalar":
        d = abs(_num(derived, vals))
        err = abs(_num(printed - derived, vals))
        denom = d if d > 0 else (scale or 0.0)
        v.relative_error = float(err / denom) if denom > 0 else None
    elif kind == "linear":
        ratios = []
        for z in variables or []:
            dc = abs(_num(sp.diff(derived, z), vals))
            pc = abs(_num(sp.diff(printed - derived, z), vals))
            if dc > 0:
                ratios.append(pc / dc)
        v.relative_error = float(max(ratios)) if ratios else None
    elif kind == "transfer":
        f = np.logspace(-1, np.log10(200.0), 400)
        jw = 2j * np.pi * f
        gp = sp.lambdify(statespace.s, printed.xreplace(SLIP_READING).xreplace(vals), "numpy")
        gd = sp.lambdify(statespace.s, derived.xreplace(vals), "numpy")
        v.relative_error = float(np.max(np.abs(gp(jw) - gd(jw)) / np.abs(gd(jw))))
    return v


def _matrix_verdicts(
    where: str,
    name: str,
    rows: list[list[str]],
    derived: sp.Matrix,
    vals: dict[sp.Symbol, float],
) -> list[Verdict]:
    out = []
    if (len(rows), len(rows[0])) != derived.shape:
        raise ValueError(f"{where} {name}: printed shape differs from the derived {derived.shape}")
    for i, row in enumerate(rows):
        scale = max(abs(_num(e, vals)) for e in derived.row(i))
        for j, text in enumerate(row):
            p = parse(text, f"{where} {name}[{i + 1},{j + 1}]")
            out.append(
                _compare(f"{name}[{i + 1},{j + 1}]", where, p, derived[i, j], vals, scale=scale)
            )
    return out


def _matrices(vals: dict[sp.Symbol, float], printed: dict[str, Any]) -> list[Verdict]:
    beam, pos, tor = statespace.beam_alone(), statespace.position_mode(), statespace.torque_mode()
    plan = [
        (
            "eq28",
            "Eq. (28)",
            {"A": beam.A, "B_x": beam.B[:, 0], "B_w": beam.B[:, 1], "C": beam.C, "D": beam.D},
        ),
        (
            "eq31",
            "Eq. (31)",
            {
                "A1": pos.A,
                "B_phi": pos.B[:, 0:2],
                "B_x1": pos.B[:, 2],
                "B_w1": pos.B[:, 3],
                "C1": pos.C,
                "D1": pos.D,
            },
        ),
        (
            "eq35",
            "Eq. (35)",
            {
                "A2": tor.A,
                "B_i": tor.B[:, 0:2],
                "B_x2": tor.B[:, 2],
                "B_w2": tor.B[:, 3],
                "C2": tor.C,
                "D2": tor.D,
            },
        ),
    ]
    out: list[Verdict] = []
    for key, where, mats in plan:
        for name, derived in mats.items():
            out += _matrix_verdicts(where, name, printed[key][name], derived, vals)
    return out


def _equations(vals: dict[sp.Symbol, float], printed: dict[str, Any]) -> list[Verdict]:
    sl = linearize.slopes()
    lin = linearize.linearize()
    dev = [sy.x_n, sy.phi1, sy.phi2, sy.xd_n, sy.phid1, sy.phid2, sy.i1, sy.i2, sy.x, sy.xd]
    out = []
    for i, key in ((0, "L_1 - L_10"), (1, "L_2 - L_20")):
        p = parse(printed["eq24"][key], f"(24) {key}")
        v = _compare(key, "Eq. (24)", p, sl.dL[i] * sy.x_n, vals, "linear", variables=[sy.x_n])
        if not v.match:
            v.note = (
                "exact only for r_i = r: the first-order change of L_i alone is "
                f"{sl.dL[i]} * x_n; the wrap term of (3) cancels the remainder (see linearization)"
            )
        out.append(v)
    phis = (sy.phi1, sy.phi2)
    for i, key in ((0, "xi_1"), (1, "xi_2")):
        p = parse(printed["eq25"][key], f"(25) {key}")
        d = sl.dxi[i] * sy.x_n + sl.dxi_dphi[i] * phis[i]
        out.append(_compare(key, "Eq. (25)", p, d, vals, "linear", variables=[sy.x_n, phis[i]]))
    forces = dict(zip(("beam", "rotor_1", "rotor_2"), lin.forces, strict=True))
    for key in ("rotor_1", "rotor_2", "beam"):
        p = parse(printed["eq26"][key], f"(26) {key}")
        d = forces[key].xreplace({sy.w: 0})
        v = _compare(key, "Eq. (26)", p, d, vals, "linear", variables=dev)
        if key == "beam":
            v.note = "compared without the tip force w (Eq. (26) has inputs i_i and x only)"
        out.append(v)
    tf = {
        ("eq30", "x_n/W"): ("Eq. (30)", statespace.beam_alone()),
        ("eq33", "X_n/W"): ("Eq. (33)", statespace.position_mode()),
    }
    for (key, name), (where, ss) in tf.items():
        p = parse(printed[key][name], f"{where} {name}")
        d = statespace.transfer_function_expr(ss, "w")
        out.append(_compare(name, where, p, d, vals, "transfer"))
    return out


def _coefficients(vals: dict[sp.Symbol, float], printed: dict[str, Any]) -> list[Verdict]:
    derived = statespace.torque_coefficients()
    out = []
    for name in [f"a{i}" for i in range(6)] + [f"c{i}" for i in range(5)]:
        p = parse(printed["appendix"][name], f"Appendix {name}")
        out.append(_compare(name, "Appendix, Eq. (37)", p, derived[name], vals))
    return out


# --- identification matrices (16), (21) --------------------------------------------------------


def _generic_rank(block_rows: list[list[sp.Expr]], samples: int = 4, seed: int = 7) -> int:
    """Rank of the regressor stacked over generic samples (exact rationals, random signals)."""
    rng = np.random.default_rng(seed)
    signals = sorted(
        {v for row in block_rows for e in row for v in sp.sympify(e).free_symbols}, key=str
    )
    stacked = []
    for row in block_rows:
        for _ in range(samples):
            vals = {
                v: sp.Rational(int(rng.integers(-97, 98)), int(rng.integers(1, 50)))
                for v in signals
            }
            stacked.append([sp.sympify(e).xreplace(vals) for e in row])
    return sp.Matrix(stacked).rank()


def _identification(printed: dict[str, Any]) -> dict[str, Any]:
    derived = identification_columns()
    res: dict[str, Any] = {}
    # (16): beam equation (14)
    cols16 = {}
    for name in ("U", "V1", "V2"):
        p = parse(printed["eq16"][name], f"(16) {name}")
        d = derived["eq16"][name]
        ok = identical(p, d)
        cols16[name] = {
            "status": "match" if ok else "mismatch",
            "printed": str(p),
            "derived": str(d),
        }
        if not ok:
            cols16[name]["difference"] = str(sp.factor(p - d))
    pr16 = [[parse(printed["eq16"][n], "(16)") for n in ("V1", "V2")]]
    dr16 = [[derived["eq16"][n] for n in ("V1", "V2")]]
    res["eq16"] = {
        "columns": cols16,
        "rank_printed": _generic_rank(pr16),
        "rank_derived": _generic_rank(dr16),
        "unknowns": ["k_L", "b_L"],
    }
    # (21): drive equations (19)
    names = ["k_t1", "I_1", "b_M1", "k_t2", "I_2", "b_M2"]
    Vp = [[parse(t, "(21) V") for t in row] for row in printed["eq21"]["V"]]
    Vd = derived["eq21"]["V"]
    cols = {}
    for j, name in enumerate(names):
        p = [Vp[0][j], Vp[1][j]]
        d = [Vd[0, j], Vd[1, j]]
        ok = all(identical(a, b) for a, b in zip(p, d, strict=True))
        cols[f"column {j + 1} ({name})"] = {
            "status": "match" if ok else "mismatch",
            "printed": [str(e) for e in p],
            "derived": [str(e) for e in d],
        }
    u_ok = all(
        identical(parse(printed["eq21"]["U"][i][0], "(20) U"), derived["eq21"]["U"][i])
        for i in range(2)
    )
    rank_p = _generic_rank(Vp)
    rank_d = _generic_rank([list(Vd.row(i)) for i in range(2)])
    res["eq21"] = {
        "columns": cols,
        "U": "match" if u_ok else "mismatch",
        "rank_printed": rank_p,
        "rank_derived": rank_d,
        "unknowns": names,
        "note": (
            f"as printed V has rank {rank_p} < 6: columns 2 and 3 (and 5 and 6) are equal, so "
            "V^T V in (23) is singular and I_i, b_Mi cannot be separated; from (19) the "
            "I_i column is -phidd_i (the angular acceleration)"
            if rank_p < len(names)
            else "full rank"
        ),
    }
    return res


def _linearization_finding(vals: dict[sp.Symbol, float], printed: dict[str, Any]) -> dict:
    proj, prin = linearize.slopes("projection"), linearize.slopes("printed")
    out: dict[str, Any] = {
        "model_convention": geometry.WRAP_CONVENTION,
        "wrap_term_model": "(r_i - r)*(alpha_i - alpha_i0)",
        "wrap_term_printed": "(r - r_i)*(alpha_i - alpha_i0)",
        "dL_dxn": [str(e) for e in proj.dL],
        "dalpha_dxn": [str(e) for e in proj.dalpha],
        "dxi_dxn_model_convention": [str(e) for e in proj.dxi],
        "dxi_dxn_printed_convention": [str(e) for e in prin.dxi],
    }
    phis = (sy.phi1, sy.phi2)
    for conv, sl in (("model_convention", proj), ("printed_convention", prin)):
        items = {}
        for i, key in ((0, "xi_1"), (1, "xi_2")):
            p = parse(printed["eq25"][key], f"(25) {key}")
            d = sl.dxi[i] * sy.x_n + sl.dxi_dphi[i] * phis[i]
            items[key] = _compare(
                key, "Eq. (25)", p, d, vals, "linear", variables=[sy.x_n, phis[i]]
            ).as_dict()
        out[f"eq25_under_{conv}"] = items
    out["finding"] = (
        "With alpha_i as printed in (4), the exact first-order change of L_i is "
        "x_n (cos alpha_i + (r_i - r) sin alpha_i / L_i) (so (24) holds only for r_i = r) and "
        "alpha_i changes by -/+ x_n sin alpha_i / L_i. With the wrap term (r_i - r)(alpha_i - "
        "alpha_i0) the two cancel and xi_i linearizes exactly to (25); with the printed "
        "(r - r_i)(alpha_i - alpha_i0) they add: d xi_1/d x_n = cos alpha_1 + 2 (r_1 - r) "
        "sin alpha_1 / L_1. The model uses the first convention."
    )
    return out


def _effects(vals: dict[sp.Symbol, float], printed: dict[str, Any]) -> dict[str, Any]:
    """Modes from the printed A2 and from the printed (37) denominator beside the derived ones."""
    from cabledamp.derivation.modes import modes_of_matrix, modes_of_polynomial

    A2p = sp.Matrix([[parse(t, "A2") for t in row] for row in printed["eq35"]["A2"]])
    A2p_num = np.array(A2p.xreplace(vals).evalf(), dtype=float)
    A2d_num = np.array(statespace.torque_mode().A.xreplace(vals).evalf(), dtype=float)
    coeffs = [1.0] + [
        float(_num(parse(printed["appendix"][f"a{i}"], "a"), vals).real) for i in range(5, -1, -1)
    ]
    return {
        "torque_mode_derived": modes_of_matrix(A2d_num),
        "torque_mode_printed_A2": modes_of_matrix(A2p_num),
        "torque_mode_printed_appendix_denominator": modes_of_polynomial(np.array(coeffs)),
    }


@dataclass
class CheckResult:
    """All verdicts of one check run."""

    coefficients: list[Verdict]
    matrices: list[Verdict]
    equations: list[Verdict]
    linearization: dict[str, Any]
    identification: dict[str, Any]
    effects: dict[str, Any]

    def as_dict(self) -> dict[str, Any]:
        """The JSON of check-appendix."""
        allv = self.coefficients + self.matrices + self.equations
        return {
            "coefficients": {v.item: v.as_dict() for v in self.coefficients},
            "matrices": {v.item: v.as_dict() for v in self.matrices},
            "equations": {f"{v.where} {v.item}": v.as_dict() for v in self.equations},
            "linearization": self.linearization,
            "identification": self.identification,
            "effects_at_parameters": self.effects,
            "summary": {
                "items": len(allv),
                "match": sum(v.match for v in allv),
                "mismatch": sum(not v.match for v in allv),
            },
        }

    def mismatches(self) -> list[Verdict]:
        """Every mismatching item."""
        return [v for v in self.coefficients + self.matrices + self.equations if not v.match]


def check(params: dict[str, float], printed_file: str | None = None) -> CheckResult:
    """Run every comparison; relative errors at `params`."""
    printed = load_printed(printed_file)
    vals = linearize.numeric_values(params)
    return CheckResult(
        coefficients=_coefficients(vals, printed),
        matrices=_matrices(vals, printed),
        equations=_equations(vals, printed),
        linearization=_linearization_finding(vals, printed),
        identification=_identification(printed),
        effects=_effects(vals, printed),
    )
