"""Shared fixtures."""

from __future__ import annotations

import pytest

from cabledamp.params import Params, load_params


@pytest.fixture()
def params() -> Params:
    """A fresh copy of the bundled default parameter set."""
    return dict(load_params())
