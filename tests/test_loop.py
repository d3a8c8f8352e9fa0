"""Typed linear models and the sampled loop of the embedded controller."""

from __future__ import annotations

import numpy as np
import pytest

from cabledamp.control import design as cd
from cabledamp.control import embedded as em
from cabledamp.control import frequency as fr
from cabledamp.control import loop as lp
from cabledamp.control import robustness as rb
from cabledamp.control.models import LinearModel


def test_disturbance_columns_are_taken_by_name(params):
    """The tip force acts on the beam alone (1/m on xd_n, Eq. (1)), the cart velocity through
    the beam damping (b/m); the position model keeps w's column, E = [B_x, B_w] of (31)."""
    tor = cd.torque_mode(params)
    r = tor.states.index("xd_n")
    expected_w = np.zeros(len(tor.states))
    expected_w[r] = 1.0 / params["m"]
    np.testing.assert_allclose(tor.E_w, expected_w, rtol=1e-12, atol=0.0)
    assert tor.disturbance("xd")[r] == pytest.approx(params["b"] / params["m"], rel=1e-12)
    np.testing.assert_array_equal(tor.disturbance_columns("w", "x")[:, 0], tor.E_w)
    pos = cd.position_mode(tor)
    assert pos.disturbances == ("x", "w") and pos.states == ("x_n", "q")
    np.testing.assert_allclose(pos.E_w, [0.0, 1.0 / params["m"]], rtol=1e-12)
    assert pos.disturbance("x")[0] == pos.D_x == tor.disturbance("xd")[r]
    with pytest.raises(KeyError, match="no disturbance 'xd'"):
        pos.disturbance("xd")


def test_a_model_checks_its_shapes_against_its_names(params):
    tor = cd.torque_mode(params)
    with pytest.raises(ValueError, match="E has shape"):
        LinearModel(
            tor.A,
            tor.B,
            tor.E,
            tor.C,
            states=tor.states,
            inputs=tor.inputs,
            disturbances=("x", "w"),
            outputs=tor.outputs,
        )
    sys = tor.statespace(with_disturbances=True)
    assert sys.input_labels == ["i1", "i2", "x", "xd", "w"] and sys.output_labels == ["x_n"]
    f = 5.0
    np.testing.assert_allclose(
        sys(2j * np.pi * f)[0, 4], fr.frf(tor.A, tor.E_w, tor.C, f)[0], rtol=1e-12
    )


def test_linear_check_of_the_nominal_stand_is_the_design_loop(params):
    """The unperturbed case closes the controller around the design plant itself."""
    ctrl = em.design_embedded_controller(params)
    zero = (0.0, 0.0)
    case = rb.Case("nominal", 0, 0.0, zero, 0.0, zero, zero)
    loop = rb.perturbed_loop(ctrl, case.stand(params), 0)
    own = lp.linear_loop(ctrl)
    np.testing.assert_allclose(loop.system.A, own.system.A, rtol=0, atol=1e-12)
    out = rb.linear_check(ctrl, params, case)
    assert out["rho"] == pytest.approx(np.max(np.abs(np.linalg.eigvals(own.system.A))))
    red = fr.reduction(params, lambda ff: fr.sampled_loop_frf(ctrl, ff), rb.BAND)
    assert out["worst_band_db"] == pytest.approx(red["worst_db"], abs=1e-9)
    stiffer = rb.linear_check(ctrl, params, rb.Case("lag, k_L", 0, 2e-3, zero, 0.2, zero, zero))
    assert abs(stiffer["at_resonance_db"] - out["at_resonance_db"]) > 0.5
    late = rb.linear_check(ctrl, params, rb.Case("d+4", 4, 0.0, zero, 0.0, zero, zero))
    assert late["rho"] > 1.0 and "at_resonance_db" not in late


def test_typed_design_matches_what_info_states(params):
    """The JSON-facing info holds the same operating point, names and gains as the fields."""
    ctrl = em.design_embedded_controller(params)
    info = ctrl.info
    assert tuple(info["s_names"]) == ctrl.s_names and list(info["s_op"]) == list(ctrl.s_op)
    assert info["n_delay"] == ctrl.n_delay and info["u_pre"] == ctrl.u_pre.tolist()
    assert info["y_op"] == ctrl.linear.y_op.tolist()
    np.testing.assert_array_equal(info["K_d"], ctrl.linear.K_d)
    Kz, Ku = ctrl.linear.K_z, ctrl.linear.K_u
    assert Kz.shape == (2, 6) and Ku.shape == (2, 2 * ctrl.n_delay)
    plant = lp.delayed_plant(ctrl)
    assert plant.states[6:] == ("i1_way1", "i2_way1") and plant.outputs == em.MEASURED
