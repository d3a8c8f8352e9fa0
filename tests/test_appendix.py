"""check-appendix: the 120 verdicts against the recorded ones, a verdict that follows an edit of
the printed text, and the derivation against an independent route (the CasADi Jacobian of the
nonlinear model)."""

from __future__ import annotations

import json
import re
import subprocess
import sys

import numpy as np
import pytest
import sympy as sp
from fixtures import load_golden, other_stand, verdicts

from cabledamp.core.params import vector
from cabledamp.derivation import appendix_check as ac
from cabledamp.derivation import linearize, statespace
from cabledamp.derivation.model import paper_model
from cabledamp.derivation.parameters import load_params
from cabledamp.numerics.casadi_functions import linearization


@pytest.fixture(scope="module")
def result():
    return ac.check(dict(load_params()))


def _physical_A(params):
    A, B, E = linearization(paper_model())(np.zeros(6), [0, 0], [0, 0, 0], vector(params))
    return np.array(A), np.array(B), np.array(E)


def test_the_120_verdicts_are_the_recorded_ones(result):
    golden = load_golden()
    assert sum(len(v) for v in golden.values()) == 120
    assert verdicts(result.as_dict()) == golden


def test_an_edited_printed_item_changes_exactly_its_verdict(result, tmp_path):
    """Three edits of the printed text flip three verdicts and no other."""
    text = ac.printed_path().read_text(encoding="utf-8")
    derived_a1 = result.as_dict()["coefficients"]["a1"]["derived"]
    # a1 printed as the derivation has it (a slip corrected) -> match
    text, n1 = re.subn(r'^a1 = """.*?"""$', f'a1 = "{derived_a1}"', text, flags=re.M | re.S)
    # Eq. (25): a sign slip in xi_1 -> mismatch
    old_xi = 'xi_1 = "x_n*cos(alpha_1) + phi1*r_1"'
    new_xi = 'xi_1 = "x_n*cos(alpha_1) - phi1*r_1"'
    # Eq. (28): the damping entry of the beam halved -> mismatch of A[2,2]
    head, tail = text.split("[eq28]", 1)
    tail = tail.replace('["1", "-b/m"]', '["1", "-b/(2*m)"]', 1)
    text = head + "[eq28]" + tail
    assert n1 == 1 and old_xi in text
    edited = tmp_path / "printed.toml"
    edited.write_text(text.replace(old_xi, new_xi), encoding="utf-8")
    expected = load_golden()
    flips = {
        ("coefficients", "a1"): "match",
        ("equations", "Eq. (25) xi_1"): "mismatch",
        ("matrices", "A[2,2]"): "mismatch",
    }
    for (section, key), status in flips.items():
        assert expected[section][key] != status
        expected[section][key] = status
    after = ac.check(dict(load_params()), str(edited)).as_dict()
    assert verdicts(after) == expected
    assert after["matrices"]["A[2,2]"]["derived"] == "-b/m"


def test_derived_coefficients_equal_the_casadi_characteristic_polynomial():
    """a_i from the symbolic (35) equal np.poly of the CasADi Jacobian; c_i the numerator."""
    params = other_stand()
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
        vals = linearize.numeric_values(other_stand())
        assert abs(float(diff.xreplace(vals))) > 0
    m = d["matrices"]
    assert m["A2[4,4]"]["status"] == "mismatch" and m["A2[4,5]"]["status"] == "mismatch"
    assert m["A2[4,5]"]["derived"] == "0"
    assert m["B_i[3,1]"]["status"] == "mismatch" and "k_r1" in m["B_i[3,1]"]["printed"]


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
    params = other_stand()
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


@pytest.mark.slow
def test_cli_writes_the_verdicts_as_json_and_a_report(tmp_path):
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
    assert verdicts(d) == load_golden()
    assert {"linearization", "identification"} <= set(d)
    report = md.read_text()
    for key in ("a1", "a3", "c2", "A2[4,5]", "B_i[3,1]"):
        assert key in report
