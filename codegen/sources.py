"""The inputs of a generation: its options, the model value and the embedded controller
translated to CasADi (`cabledamp.numerics.plant_functions`,
`cabledamp.numerics.controller_functions`), and C literals of numbers.  Importing this module
loads neither sympy nor CasADi (`Options` is read by ``generate --check``)."""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from cabledamp.core.params import RK4_SUBSTEPS, Params

PRECISIONS: tuple[str, ...] = ("double", "single")  # of the controller's arithmetic
DEFAULT_PREFIX = "cabledamp"
_C_KEYWORDS = frozenset(
    "auto break case char const continue default do double else enum extern float for goto if "
    "inline int long register restrict return short signed sizeof static struct switch typedef "
    "union unsigned void volatile while _Bool _Complex _Imaginary".split()
)

if TYPE_CHECKING:  # the derivation imports sympy and CasADi: only when a generation runs
    from cabledamp.derivation.model import Model
    from cabledamp.numerics.controller_functions import ControllerFunction
    from cabledamp.numerics.plant_functions import PlantFunctions


@dataclass(frozen=True)
class Options:
    """Settings of the generated code and of its reference data."""

    substeps: int = RK4_SUBSTEPS  # RK4 sub-steps per plant step
    n_points: int = 8  # reference points per parameter vector
    n_param_vectors: int = 3  # the parameter set and perturbed copies
    n_controller_points: int = 16
    n_loop: int = 500  # samples of the harness's reference run
    n_loop_embedded: int = 200  # of which the C unit tests carry the first ones
    seed: int = 20220401
    precision: str = "double"  # of the controller: "double", or "single" (float throughout)
    prefix: str = DEFAULT_PREFIX  # of every external C symbol (NAME_), macro (NAME_ upper case)


@dataclass(frozen=True)
class Sources:
    """The model, the CasADi functions and the numbers the templates need."""

    params: Params
    model: Model
    plant: PlantFunctions
    controller: ControllerFunction
    options: Options


def check_prefix(name: str, source: str = "--prefix") -> str:
    """``name`` when it can start C identifiers (``NAME_...``), else an `InputError`."""
    from cabledamp.core.errors import InputError

    if not re.fullmatch(r"[A-Za-z][A-Za-z0-9_]*", name or ""):
        raise InputError(
            source,
            "prefix",
            f"{name!r} is not a C identifier: use a letter, then letters, digits or '_'",
        )
    if name.endswith("_") or "__" in name or name in _C_KEYWORDS or len(name) > 24:
        raise InputError(
            source,
            "prefix",
            f"{name!r} cannot prefix C symbols (no trailing or double '_', no C keyword, at "
            "most 24 characters)",
        )
    return name


def apply_prefix(text: str, prefix: str) -> str:
    """C text written for the default prefix with every ``cabledamp_``/``CABLEDAMP_`` symbol,
    macro and include guard renamed to ``prefix``."""
    if prefix == DEFAULT_PREFIX:
        return text
    text = re.sub(rf"\b{DEFAULT_PREFIX}_", f"{prefix}_", text)
    return re.sub(rf"\b{DEFAULT_PREFIX.upper()}_", f"{prefix.upper()}_", text)


def c_double(v: float) -> str:
    """A C double literal that parses back to exactly ``v`` (shortest round-trip repr)."""
    v = float(v)
    if not math.isfinite(v):
        raise ValueError(f"cannot write a non-finite number {v!r} into C")
    text = repr(v)
    return text if any(ch in text for ch in ".en") else text + ".0"


def c_real(v: float, precision: str) -> str:
    """A C literal of the controller's real type: double, or the float nearest ``v``."""
    if precision == "single":
        from cabledamp.codegen.single import float_literal

        return float_literal(c_double(v))
    return c_double(v)


def c_vector(values: Any) -> list[str]:
    """C double literals of an array's entries, column-major."""
    import numpy as np

    return [c_double(v) for v in np.asarray(values, float).ravel(order="F")]


def build_sources(params: Params, options: Options | None = None) -> Sources:
    """Derive model and controller for a parameter set and translate them to CasADi."""
    from cabledamp.control.embedded import design_embedded_controller
    from cabledamp.derivation.effects import build_model
    from cabledamp.numerics.controller_functions import controller_function
    from cabledamp.numerics.plant_functions import plant_functions

    options = options or Options()
    model = build_model(params)
    controller = controller_function(design_embedded_controller(params))
    plant = plant_functions(model, controller.Ts, options.substeps)
    return Sources(params, model, plant, controller, options)
