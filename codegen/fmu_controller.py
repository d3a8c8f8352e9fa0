"""The controller FMU (``export-fmu --controller``): the embedded controller alone, FMI 2.0
Co-Simulation, for a PLC runtime or a software-in-the-loop master.

Its C is the generated folder's controller, the same bytes ``cabledamp generate`` writes for the
parameter set (`codegen.generate.generate_files`): ``controller.c``/``.h`` (the CasADi step) and
the controller API ``cabledamp_controller.c``/``.h``.  The FMI functions are the plant's wrapper
(``templates/fmu_fmi2.c``) with ``CD_CONTROLLER_ONLY``: ``fmi2DoStep`` calls
``cabledamp_controller_update`` once per ``Ts`` of the communication step, on the inputs held
over the step, so that the outputs after a step of ``Ts`` are the generated C's outputs for the
inputs set before it.  A step of n Ts runs n samples; a step that is not a whole multiple of
``Ts`` (to within `STEP_RTOL` of ``Ts``) is refused with fmi2Error.

Variables, in value-reference order:

====================  ==========================================================================
x_n, phi1, phi2, x    inputs: the measurement y (the record's names, SI); start: y at the
                      operating point; NaN and +-inf are accepted (a sensor fault)
i1, i2                outputs (discrete): the commanded currents; start: the preload, the output
                      before the first step
controller.<state>    the controller's state s (discrete, local; start s0, settable before
                      initialization: the API starts from it)
controller.Ts         the sample time (constant)
fault_flag            Integer output: the CABLEDAMP_FAULT_* bits of the last sample (0: valid)
fault_count           Integer output: faulty samples since the start or the last reset
fault_reset           Boolean input: while true, each fmi2DoStep starts with the API's fault
                      reset (count and consecutive faults to zero, observer kept)
====================  ==========================================================================
"""

from __future__ import annotations

from typing import Any

from cabledamp.codegen.fmu_spec import (
    _INPUT_INFO,
    _STATE_INFO,
    K_CALC,
    K_INPUT,
    FmuSpec,
    Rows,
    _row,
    controller_blocks,
    number_variables,
)
from cabledamp.codegen.fmu_types import Unknown
from cabledamp.codegen.generate import generate_files
from cabledamp.codegen.sources import DEFAULT_PREFIX, Options, build_sources, check_prefix
from cabledamp.core.params import Params
from cabledamp.numerics.controller_functions import ControllerFunction

CONTROLLER_ID = "cabledamp_embedded_controller"  # not cabledamp_controller: the API's file
# the generated folder's files the controller FMU carries in sources/
CONTROLLER_FILES: tuple[str, ...] = (
    "cabledamp_controller.c",
    "cabledamp_controller.h",
    "controller.c",
    "controller.h",
)
STEP_RTOL = 1e-6  # a communication step within this many Ts of n Ts counts as n Ts
_MEASUREMENTS = ("x_n", "phi1", "phi2", "x")  # the controller's y, in its order


def _measurement_rows(y_op: tuple[float, ...]) -> Rows:
    """The inputs x_n, phi1, phi2, x, starting at the operating point."""
    rows = []
    for name, start in zip(_MEASUREMENTS, y_op, strict=True):
        unit, text = _INPUT_INFO[name] if name in _INPUT_INFO else _STATE_INFO[name]
        rows.append(
            _row(
                name,
                "input",
                "continuous",
                None,
                K_INPUT,
                start=float(start),
                unit=unit,
                description=f"measured {text}",
            )
        )
    return rows


def _current_rows(u_pre: tuple[float, ...]) -> Rows:
    """The commanded currents: discrete outputs, the preload before the first step."""
    return [
        _row(
            name,
            "output",
            "discrete",
            "exact",
            K_CALC,
            start=float(start),
            unit="A",
            description=f"{_INPUT_INFO[name][1]}, commanded (preload included); set by each "
            "controller sample, the preload before the first",
        )
        for name, start in zip(("i1", "i2"), u_pre, strict=True)
    ]


def _integer_output(name: str, description: str) -> dict[str, Any]:
    """A discrete Integer output starting at 0."""
    return _row(
        name,
        "output",
        "discrete",
        "exact",
        K_CALC,
        start=0,
        type="Integer",
        description=description,
    )


def _fault_rows() -> Rows:
    """fault_flag, fault_count (Integer outputs) and fault_reset (Boolean input)."""
    flag = _integer_output(
        "fault_flag", "fault bits of the last sample (1 range, 2 jump, 4 stuck, 8 frozen; 0: valid)"
    )
    count = _integer_output("fault_count", "faulty samples since the start or the last fault reset")
    reset = _row(
        "fault_reset",
        "input",
        "discrete",
        None,
        K_INPUT,
        start=False,
        type="Boolean",
        description="while true, each communication step starts with a fault reset (count "
        "and consecutive faults to zero; the observer is kept)",
    )
    return [flag, count, reset]


def _blocks(ctrl: ControllerFunction) -> list[tuple[str, Rows]]:
    """The variable table, in value-reference order (Reals first, then Integer, Boolean)."""
    info = ctrl.info
    return [
        ("y", _measurement_rows(tuple(info.y_op))),
        ("u", _current_rows(tuple(info.u_pre))),
        *controller_blocks(ctrl, list(info.layout.names)),
        ("fault", _fault_rows()),
    ]


def controller_fmu(
    params: Params, prefix: str = DEFAULT_PREFIX
) -> tuple[FmuSpec, dict[str, bytes]]:
    """The controller FMU's spec and its C files (the generated folder's with that ``prefix``,
    byte for byte); its model identifier is ``<prefix>_embedded_controller``."""
    src = build_sources(params, Options(prefix=check_prefix(prefix)))
    ctrl = src.controller
    if ctrl.step_fault is None:
        raise ValueError("the embedded controller has no fault output")
    _, files = generate_files(src)
    c_files = {name: files[name].encode("utf-8") for name in CONTROLLER_FILES}
    variables, off = number_variables(_blocks(ctrl))
    outputs = [
        Unknown(v.index, ()) for v in variables if v.causality == "output"
    ]  # held from the last sample: no direct feedthrough of the inputs
    spec = FmuSpec(
        model_identifier=f"{prefix}{CONTROLLER_ID[len(DEFAULT_PREFIX) :]}",
        model_name="cabledamp controller",
        description=(
            "Cable-damping stand (Neusser et al. 2022): the embedded discrete controller alone "
            f"(the generated controller C), one sample per Ts = {ctrl.Ts:g} s; inputs: "
            "x_n, phi1, phi2, x; outputs: i1, i2, fault flag and count"
        ),
        closed_loop=False,
        variables=variables,
        offsets=off,
        nx=0,
        np_=0,
        ns=len(ctrl.s0),
        functions=[ctrl.step_fault],
        fn_names={},
        nominals=[],
        outputs=outputs,
        derivatives=[],
        initial_unknowns=[],
        ts=float(ctrl.Ts),
        y_vr=[v.vr for v in variables[off["y"] : off["y"] + len(_MEASUREMENTS)]],
        params=dict(params),
        notes=[],
        controller_only=True,
        c_prefix=prefix,
    )
    return spec, c_files


def controller_context(spec: FmuSpec) -> dict[str, Any]:
    """What the configuration header of the controller FMU needs beyond the plant's."""
    vr = {v.name: v.vr for v in spec.variables}
    return {
        "vr_fault_flag": vr["fault_flag"],
        "vr_fault_count": vr["fault_count"],
        "vr_fault_reset": vr["fault_reset"],
        "step_rtol": repr(STEP_RTOL),
        "api_prefix": spec.c_prefix,
        "API_PREFIX": spec.c_prefix.upper(),
    }
