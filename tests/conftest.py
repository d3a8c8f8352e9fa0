"""Shared fixtures."""

from __future__ import annotations

import pytest

from cabledamp.core.params import Params
from cabledamp.derivation.parameters import load_params


@pytest.fixture()
def params() -> Params:
    """A fresh copy of the bundled default parameter set."""
    return dict(load_params())


@pytest.fixture(scope="module")
def other_params() -> Params:
    """A stand unlike the paper's: heavier, stiffer beam, asymmetric drives, 2 kHz, 15 N."""
    p = dict(load_params())
    p.update(m=1.4, k=7000.0, b=1.1, k_L=12000.0, b_L=90.0, r_2=0.025, dx_1=0.8, dx_2=1.2)
    p.update(y_2=0.1, k_t2=0.25, I_1=6e-4, Ts=5e-4, F_pre=15.0, i_max=8.0)
    return p
