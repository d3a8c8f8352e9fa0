"""Shared fixtures."""

from __future__ import annotations

import os
import shutil
import tempfile
from pathlib import Path

import pytest

from cabledamp.core.params import Params
from cabledamp.derivation.parameters import load_params

_CACHE = pytest.StashKey[str]()


def pytest_configure(config: pytest.Config) -> None:
    """The library's cache (compiled functions and closed loops) in a folder of this run, so
    that the tests start cold and leave the user's cache alone; the xdist workers inherit it."""
    if not hasattr(config, "workerinput"):
        folder = tempfile.mkdtemp(prefix="cabledamp-test-cache-")
        config.stash[_CACHE] = folder
        os.environ["CABLEDAMP_CACHE"] = folder


# fixtures that generate a folder, compile it or build FMUs (seconds each): a test that uses one
# is slow wherever it is (`pytest -m "not slow"` leaves it out)
SLOW_FIXTURES = frozenset(
    {"fresh", "built", "folders", "plant_fmu", "loop_fmu", "ctrl_fmu", "friction_fmu"}
)


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    """Mark slow the tests that stand on a slow fixture."""
    for item in items:
        if SLOW_FIXTURES.intersection(getattr(item, "fixturenames", ())):
            item.add_marker(pytest.mark.slow)


def pytest_unconfigure(config: pytest.Config) -> None:
    """The run's cache folder removed."""
    folder = config.stash.get(_CACHE, None)
    if folder is not None:
        shutil.rmtree(folder, ignore_errors=True)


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


@pytest.fixture(scope="session")
def c_controller(tmp_path_factory):
    """generated/controller.c compiled as a shared library, called through ctypes."""
    from fmu_support import compiled_controller

    src = Path(__file__).resolve().parents[1] / "generated" / "controller.c"
    return compiled_controller(src, tmp_path_factory.mktemp("cctrl") / "libcontroller.so")


@pytest.fixture(scope="session")
def fresh(tmp_path_factory) -> Path:
    """The bundled defaults generated into a temporary folder."""
    out = tmp_path_factory.mktemp("gen") / "generated"
    from cabledamp.codegen.generate import generate

    result = generate(load_params(), out)
    assert result.written
    return out


@pytest.fixture(scope="session")
def alt_params():
    """The FMU tests' stand (tests/fixtures.py), its closed loop sampled at 2 ms."""
    from fixtures import other_stand

    return other_stand(Ts=2e-3)  # controller sample time of the closed loop


@pytest.fixture(scope="session")
def plant_fmu(alt_params, tmp_path_factory):
    """The plant FMU of alt_params."""
    from cabledamp.codegen.fmu import export_fmu

    return export_fmu(alt_params, tmp_path_factory.mktemp("plant") / "plant.fmu")


@pytest.fixture(scope="session")
def loop_fmu(alt_params, tmp_path_factory):
    """The closed-loop FMU of alt_params."""
    from cabledamp.codegen.fmu import export_fmu

    return export_fmu(alt_params, tmp_path_factory.mktemp("loop") / "loop.fmu", closed_loop=True)


@pytest.fixture(scope="session")
def ctrl_fmu(alt_params, tmp_path_factory):
    """The controller FMU of alt_params (export-fmu --controller)."""
    from cabledamp.codegen.fmu import export_fmu

    return export_fmu(alt_params, tmp_path_factory.mktemp("ctrl") / "ctrl.fmu", controller=True)
