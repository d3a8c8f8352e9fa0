"""check-appendix: every verdict recomputed from the derivation; the derivation checked against
an independent route (the CasADi Jacobian of the nonlinear model)."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest
import sympy as sp
from test_linearize import other_params

from cabledamp.core.params import vector
from cabledamp.derivation import appendix_check as ac
from cabledamp.derivation import linearize, statespace
from cabledamp.derivation.model import paper_model
from cabledamp.derivation.parameters import load_params
from cabledamp.numerics.casadi_functions import linearization

COEFFS = [f"a{i}" for i in range(6)] + [f"c{i}" for i in range(5)]


@pytest.fixture(scope="module")
def result():
    return ac.check(dict(load_params()))


@pytest.fixture(scope="module")
def printed():
    return ac.load_printed()


def _physical_A(params):
    A, B, E = linearization(paper_model())(np.zeros(6), [0, 0], [0, 0, 0], vector(params))
    return np.array(A), np.array(B), np.array(E)


def test_every_coefficient_verdict_is_recomputed(result, printed):
    d = result.as_dict()["coefficients"]
    assert sorted(d) == sorted(COEFFS)
    derived = statespace.torque_coefficients()
    for name in COEFFS:
        p = ac.parse(printed["appendix"][name], name)
        same = sp.expand(sp.fraction(sp.together(p - derived[name]))[0]) == 0
        assert (d[name]["status"] == "match") == same
        if not same:
            assert d[name]["derived"] == str(derived[name])
            assert d[name]["difference"] != "0"
            assert d[name]["relative_error"] > 0


def test_derived_coefficients_equal_the_casadi_characteristic_polynomial():
    """a_i from the symbolic (35) equal np.poly of the CasADi Jacobian; c_i the numerator."""
    params = other_params()
    vals = linearize.numeric_values(params)
    A, _, E = _physical_A(params)
    den = np.poly(A)
    C = np.zeros((1, 6))
    C[0, 0] = 1
    bw = E[:, [2]]
    num = np.poly(A - bw @ C) - den
    coeffs = statespace.torque_coefficients()
    for i in range(6):
        assert float(coeffs[f"a{i}"].xreplace(vals)) == pytest.approx(den[6 - i], rel=1e-9)
    for i in range(5):
        assert float(coeffs[f"c{i}"].xreplace(vals)) == pytest.approx(num[6 - i], rel=1e-7)


def test_known_slips_are_found_with_the_derived_form(result):
    d = result.as_dict()
    c = d["coefficients"]
    mism = {k for k, v in c.items() if v["status"] == "mismatch"}
    # printed a1, a3, c2 differ from the derivation: the differences are non-zero polynomials
    assert mism == {"a1", "a3", "c2"}
    for k in mism:
        diff = ac.parse(c[k]["printed"], k) - ac.parse(c[k]["derived"], k)
        vals = linearize.numeric_values(other_params())
        assert abs(float(diff.xreplace(vals))) > 0
    m = d["matrices"]
    assert m["A2[4,4]"]["status"] == "mismatch" and m["A2[4,5]"]["status"] == "mismatch"
    assert m["A2[4,5]"]["derived"] == "0"
    assert m["B_i[3,1]"]["status"] == "mismatch" and "k_r1" in m["B_i[3,1]"]["printed"]


def test_every_matrix_entry_verdict_is_recomputed(result, printed):
    d = result.as_dict()["matrices"]
    beam, pos, tor = statespace.beam_alone(), statespace.position_mode(), statespace.torque_mode()
    mats = {
        "A": ("eq28", beam.A),
        "B_x": ("eq28", beam.B[:, 0]),
        "B_w": ("eq28", beam.B[:, 1]),
        "C": ("eq28", beam.C),
        "D": ("eq28", beam.D),
        "A1": ("eq31", pos.A),
        "B_phi": ("eq31", pos.B[:, 0:2]),
        "B_x1": ("eq31", pos.B[:, 2]),
        "B_w1": ("eq31", pos.B[:, 3]),
        "C1": ("eq31", pos.C),
        "D1": ("eq31", pos.D),
        "A2": ("eq35", tor.A),
        "B_i": ("eq35", tor.B[:, 0:2]),
        "B_x2": ("eq35", tor.B[:, 2]),
        "B_w2": ("eq35", tor.B[:, 3]),
        "C2": ("eq35", tor.C),
        "D2": ("eq35", tor.D),
    }
    n = 0
    for name, (key, derived) in mats.items():
        for i, row in enumerate(printed[key][name]):
            for j, text in enumerate(row):
                same = ac.identical(ac.parse(text, name), derived[i, j])
                assert (d[f"{name}[{i + 1},{j + 1}]"]["status"] == "match") == same
                n += 1
    assert n == len(d) == 12 + 18 + 70


def test_every_equation_verdict_is_recomputed(result, printed):
    eq = result.as_dict()["equations"]
    sl, lin = linearize.slopes(), linearize.linearize()
    xn = ac.LOCALS["x_n"]
    phis = (ac.LOCALS["phi1"], ac.LOCALS["phi2"])
    w = ac.LOCALS["w"]
    derived = {
        "Eq. (24) L_1 - L_10": (printed["eq24"]["L_1 - L_10"], sl.dL[0] * xn),
        "Eq. (24) L_2 - L_20": (printed["eq24"]["L_2 - L_20"], sl.dL[1] * xn),
        "Eq. (25) xi_1": (printed["eq25"]["xi_1"], sl.dxi[0] * xn + sl.dxi_dphi[0] * phis[0]),
        "Eq. (25) xi_2": (printed["eq25"]["xi_2"], sl.dxi[1] * xn + sl.dxi_dphi[1] * phis[1]),
        "Eq. (26) beam": (printed["eq26"]["beam"], lin.forces[0].xreplace({w: 0})),
        "Eq. (26) rotor_1": (printed["eq26"]["rotor_1"], lin.forces[1]),
        "Eq. (26) rotor_2": (printed["eq26"]["rotor_2"], lin.forces[2]),
        "Eq. (30) x_n/W": (
            printed["eq30"]["x_n/W"],
            statespace.transfer_function_expr(statespace.beam_alone(), "w"),
        ),
        "Eq. (33) X_n/W": (
            printed["eq33"]["X_n/W"],
            statespace.transfer_function_expr(statespace.position_mode(), "w"),
        ),
    }
    assert set(derived) == set(eq)
    for key, (text, d) in derived.items():
        assert (eq[key]["status"] == "match") == ac.identical(ac.parse(text, key), d)


def test_equations_24_to_33(result):
    eq = result.as_dict()["equations"]
    assert eq["Eq. (25) xi_1"]["status"] == "match"
    assert eq["Eq. (26) beam"]["status"] == "match"
    assert eq["Eq. (26) rotor_1"]["status"] == "mismatch"  # k_r1 printed for k_t1
    assert eq["Eq. (26) rotor_1"]["difference"] == str(
        sp.factor(sp.Symbol("i1", real=True) * (ac.k_r1 - sp.Symbol("k_t1", real=True)))
    )
    assert eq["Eq. (30) x_n/W"]["status"] == "match"
    assert eq["Eq. (33) X_n/W"]["status"] == "match"


def test_identification_ranks(result):
    ident = result.as_dict()["identification"]
    assert ident["eq16"]["rank_printed"] == ident["eq16"]["rank_derived"] == 2
    assert ident["eq21"]["rank_derived"] == 6
    assert ident["eq21"]["rank_printed"] == 4
    cols = ident["eq21"]["columns"]
    assert cols["column 2 (I_1)"]["status"] == "mismatch"
    assert cols["column 2 (I_1)"]["derived"][0] == "-phidd1"
    # independent: numpy rank of the printed regressor on random samples
    rng = np.random.default_rng(3)
    i1, pd1, i2, pd2 = rng.normal(size=(4, 50))
    z = np.zeros(50)
    V = np.vstack(
        [np.column_stack([i1, -pd1, -pd1, z, z, z]), np.column_stack([z, z, z, i2, -pd2, -pd2])]
    )
    assert np.linalg.matrix_rank(V) == ident["eq21"]["rank_printed"]


def test_paper_realizations_have_the_physical_transfer_functions():
    params = other_params()
    phys = statespace.torque_mode_physical()
    paper = statespace.torque_mode()
    for name in ("w", "i1", "i2"):
        n1, d1 = statespace.numeric_transfer(paper, name, params)
        n2, d2 = statespace.numeric_transfer(phys, name, params)
        assert np.allclose(d1, d2, rtol=1e-9)
        assert np.allclose(n1, n2, rtol=1e-8, atol=1e-12 * np.abs(n2).max())
    # cart input: the physical model has x and xd separately: G_x + s G_xd
    n1, _ = statespace.numeric_transfer(paper, "x", params)
    nx, _ = statespace.numeric_transfer(phys, "x", params)
    nxd, _ = statespace.numeric_transfer(phys, "xd", params)
    assert np.allclose(n1, nx + np.append(nxd[1:], 0.0), atol=1e-9 * np.abs(n1).max())


def test_cli_writes_contract_json_and_report(tmp_path):
    js, md = tmp_path / "c.json", tmp_path / "c.md"
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "cabledamp.cli",
            "check-appendix",
            "--json",
            str(js),
            "--report",
            str(md),
        ],
        capture_output=True,
        text=True,
    )
    assert proc.returncode == 0, proc.stderr
    d = json.loads(js.read_text())
    assert set(COEFFS) <= set(d["coefficients"])
    assert {"matrices", "linearization", "identification"} <= set(d)
    assert "mismatch" in md.read_text()
