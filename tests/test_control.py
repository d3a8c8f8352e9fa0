"""Pole placement with its two traps, the linear models, the -20 dB check, current demand."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.signal as sig

from cabledamp.control import closed_loop as cl
from cabledamp.control import design as cd
from cabledamp.control import frequency as fr
from cabledamp.derivation import geometry
from cabledamp.derivation import symbols as s
from cabledamp.reports.claims import PROVIDERS, all_claims


@pytest.mark.parametrize("which", ["default", "other"])
def test_all_designs_place_their_poles(which, params, other_params):
    p = params if which == "default" else other_params
    for name, d in cd.all_designs(p).items():
        wanted = cd.design_poles(d.f_hz, d.zeta)
        achieved = np.linalg.eigvals(d.model.A - d.model.B @ d.K)
        assert cd.match_error(achieved, wanted) < 1e-6, name
        modes = cd.modal(achieved)
        assert [round(m["f_hz"], 6) for m in modes] == sorted(d.f_hz)
        assert all(abs(m["zeta"] - d.zeta) < 1e-6 for m in modes)


def test_rank_one_position_mode_is_handled(params):
    d = cd.design(params, "K_place1")
    B = d.model.B
    assert np.linalg.matrix_rank(B) == 1  # both cables act along the same direction
    with pytest.raises(ValueError):
        sig.place_poles(d.model.A, B, d.placement.wanted, method="YT")
    assert d.placement.rank_B == 1
    assert any(t.startswith("rank") for t in d.placement.traps)
    # the mapped-back gain is the minimum-norm one: K has no component in null(B)
    _, _, Vt = np.linalg.svd(B)
    assert np.allclose(Vt[1] @ d.K, 0.0, atol=1e-9 * np.abs(d.K).max())


def test_rank_deficient_generic_case():
    rng = np.random.default_rng(7)
    A = rng.normal(size=(4, 4))
    b = rng.normal(size=(4, 1))
    B = b @ np.array([[1.0, -2.0, 0.5]])  # three inputs, one direction
    poles = np.array([-1 + 2j, -1 - 2j, -3.0, -4.0])
    pl = cd.place(A, B, poles)
    assert pl.rank_B == 1 and pl.ok
    assert cd.match_error(np.linalg.eigvals(A - B @ pl.K), poles) < 1e-9


def test_badly_scaled_torque_mode_needs_balancing(params):
    d = cd.design(params, "K_place2")
    assert d.placement.balanced
    trap = next(t for t in d.placement.traps if t.startswith("scaling"))
    assert "raw YT" in trap
    # the raw pair does not converge: scipy reports an rtol far above its request
    import warnings

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        raw = sig.place_poles(d.model.A, d.model.B, d.placement.wanted, method="YT")
    assert caught or raw.rtol > 1e-3
    assert d.placement.rtol < 1e-3


def test_balancing_on_a_synthetic_badly_scaled_pair():
    rng = np.random.default_rng(11)
    A0 = rng.normal(size=(6, 6))
    B0 = rng.normal(size=(6, 2))
    T = np.diag(10.0 ** np.array([-4, -2, 0, 1, 3, 5]))
    A, B = T @ A0 @ np.linalg.inv(T), T @ B0
    poles = cd.design_poles((1.0, 2.0, 3.0), 0.6)
    pl = cd.place(A, B, poles)
    assert pl.ok
    assert cd.match_error(np.linalg.eigvals(A - B @ pl.K), poles) < 1e-6


def test_design_poles_and_modes():
    p = cd.design_poles((30.0, 80.0), 0.8)
    assert len(p) == 4
    m = cd.modal(p)
    assert m[0]["f_hz"] == pytest.approx(30.0) and m[1]["zeta"] == pytest.approx(0.8)
    with pytest.raises(ValueError):
        cd.design_poles((30.0,), 1.2)


def _eq33(params, f):
    """Eq. (33) from the geometry at x_n = 0 (an independent path to the position mode)."""
    subs = {s.P[k]: v for k, v in params.items() if k in s.P}
    stiff, damp = params["k"], params["b"]
    for side in (1, 2):
        L = float(geometry.free_length(side).subs(s.x_n, 0).subs(subs))
        a = float(geometry.cable_angle(side).subs(s.x_n, 0).subs(subs))
        stiff += params["k_L"] * np.cos(a) ** 2 / L
        damp += params["b_L"] * np.cos(a) ** 2 / L
    sj = 2j * np.pi * f
    return 1.0 / (params["m"] * sj**2 + damp * sj + stiff)


@pytest.mark.parametrize("which", ["default", "other"])
def test_position_mode_matches_eq33_unloaded(which, params, other_params):
    p = params if which == "default" else other_params
    op0 = cd.operating_point(p, 0.0)
    d = cd.design(p, "K_place1", op0)
    f = np.geomspace(0.5, 100, 50)
    assert np.allclose(fr.design_frf(d, f, controlled=False), _eq33(p, f), rtol=1e-9)
    assert np.allclose(
        fr.beam_frf(p, f), 1 / (p["m"] * (2j * np.pi * f) ** 2 + p["b"] * 2j * np.pi * f + p["k"])
    )
    # the preload changes the linear model only slightly (geometric stiffness F/L)
    d_pre = cd.design(p, "K_place1")
    H0, H1 = fr.design_frf(d, f, False), fr.design_frf(d_pre, f, False)
    assert 0 < np.max(np.abs(H1 - H0) / np.abs(H0)) < 0.05


def test_reduction_claim_numbers(params):
    fa = fr.analyse(params)
    fb = fr.beam_resonance_hz(params)
    for name, d in fa.designs.items():
        r = fa.reductions[name]
        direct = 20 * np.log10(abs(fr.design_frf(d, [fb])[0]) / abs(fr.beam_frf(params, [fb])[0]))
        assert r["at_resonance_db"] == pytest.approx(direct)
        assert r["worst_db"] >= r["at_resonance_db"]
        f = np.geomspace(0.5, 15, 300)
        grid = 20 * np.log10(np.abs(fr.design_frf(d, f)) / np.abs(fr.beam_frf(params, f)))
        assert r["worst_db"] >= grid.max() - 1e-9
        assert r["meets_20db_band"] == (r["worst_db"] <= -20.0)
    # uncontrolled torque mode amplifies near the drive mode (Fig. 14's red line)
    assert fa.open_reductions["torque"]["worst_db"] > 0.0


def test_current_demand_matches_nonlinear_simulation(params):
    d = cd.design(params, "experiment")
    f0, W = 8.0, 1.0
    res = cl.simulate_state_feedback(
        params, d, 1500, 1e-3, lambda t: W * np.sin(2 * np.pi * f0 * t), substeps=4
    )
    amp = [abs(cl.sine_response(res.t, res.u[:, j], f0, 0.5)) for j in range(2)]
    lin = np.abs(fr.current_demand(d, [f0])[:, 0]) * W
    assert np.allclose(amp, lin, rtol=0.02)
    c = fr.cost(params, d)
    assert c["force_at_i_max_N"] == pytest.approx(
        min((c["i_max"] - abs(c["u_pre"][j])) / c["peak_A_per_N"][j] for j in range(2))
    )


def test_position_mode_loop_on_the_nonlinear_model(params):
    """The kinematic position-mode loop matches its linear response at the resonance."""
    d = cd.design(params, "K_place1")
    fb = fr.beam_resonance_hz(params)
    res = cl.simulate_state_feedback(
        params, d, 1200, 1e-3, lambda t: np.cos(2 * np.pi * fb * t), substeps=4
    )
    amp = cl.sine_response(res.t, res.x_n, fb, 0.5)  # y ~ Re(amp e^{jwt}) for w = cos(wt)
    lin = fr.design_frf(d, [fb])[0]
    assert abs(amp - lin) / abs(lin) < 0.01


def test_claims_registered_and_statuses(params):
    assert "cabledamp.reports.claims.control" in PROVIDERS
    claims = all_claims(params)
    rows = [c for c in claims if "placed pole" in c.quantity]
    assert len(rows) == 2 * (1 + 3 + 3)
    assert all(c.status == "match" for c in rows)
    red = [c for c in claims if "x_n/w vs beam" in c.quantity]
    assert red and all((c.status == "match") == (c.reproduced <= -20.0) for c in red)


@pytest.mark.slow
def test_control_section_on_other_params(other_params, tmp_path, monkeypatch):
    from cabledamp.reports import control as report_control

    monkeypatch.setattr(report_control, "SWEEP_SECONDS", 5.0)
    md = report_control.control_section(other_params, tmp_path)
    for name in ("fig13_position_mode", "fig14_torque_mode", "discrete_vs_continuous"):
        assert (tmp_path / f"{name}.png").stat().st_size > 10_000
        assert (tmp_path / f"{name}.svg").exists()
        assert f"({name}.png)" in md
    assert "rank" in md and "scaling" in md
    assert (tmp_path / "control.json").exists()
