"""``cabledamp generate``: plant and controller C, embedding API, harness, C tests, build files.

One pipeline for a parameter set:

1. the model value ``build_model(params)`` (effects switched on by the parameter file) and the
   embedded controller design ``design_embedded_controller(params)``;
2. CasADi functions translated from them (`numerics.plant_functions`,
   `numerics.controller_functions`), emitted with CasADi's CodeGenerator (`codegen.emit`);
3. Python evaluations of the same functions at sampled points (random states and inputs over the
   operating range, several parameter vectors) and a Python closed-loop run of plant step and
   controller step, written into the rendered C tests and the harness reference;
4. the jinja2 templates rendered (`codegen.render`); a ``MANIFEST`` with the content hash of the
   model, parameters, controller, templates, generator sources and tool versions, and the sha256
   of every file.

The pieces: `codegen.sources` (options, model and controller as CasADi functions),
`codegen.reference_data` (the Python evaluations of 3.), `codegen.manifest` (hashes, MANIFEST, the
check that derives nothing), `codegen.compare` (skeleton and numbers of two folders); this module
renders and writes. Everything is assembled in memory and written file by file atomically. A
no-op regeneration is fast: when the folder's MANIFEST records the input hash of these inputs
(parameters, options, templates, generator sources, tool versions) and every file still has its
recorded sha256, nothing is derived or rewritten. Output is deterministic: no timestamps, no
host names, fixed random seeds, sorted file lists."""

from __future__ import annotations

import math
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

import cabledamp
from cabledamp.codegen.controller_api import controller_api_context
from cabledamp.codegen.emit import CASADI_VERSION, check_casadi_version, emit_c
from cabledamp.codegen.manifest import (
    MANIFEST,
    PARAMETERS,
    TEMPLATES,
    Result,
    check_folder,
    check_out_dir,
    content_hash,
    manifest_text,
    parameters_text,
    read_manifest,
)
from cabledamp.codegen.precision import precision_context
from cabledamp.codegen.reference_data import (
    FAULT_TEST_FORCE,
    RTOL,
    closed_loop,
    controller_cases,
    csv_text,
    initial_state,
    io_delay,
    loop_internals,
    plant_cases,
    tip_force,
)
from cabledamp.codegen.render import render
from cabledamp.codegen.single import plant_real
from cabledamp.codegen.sources import Options, Sources, apply_prefix, build_sources, c_double
from cabledamp.core.fileio import write_atomic
from cabledamp.core.params import Params, controller_setting
from cabledamp.core.sensors import Sensors
from cabledamp.derivation.effects import param_values
from cabledamp.numerics.controller_functions import ControllerFunction


# --- rendering -----------------------------------------------------------------------------
def recovery_context(ctrl: ControllerFunction) -> dict[str, str]:
    """The frozen-tracker test, the return after a fault and the current bounds, for the
    header's text and the C tests."""
    rec = ctrl.info.recovery
    limits = ctrl.info.fault_limits
    return {
        "dwell_ms": "/".join(
            f"{1e3 * limits[f'dwell_{q}'] * ctrl.info.Ts:g}" for q in ("x_n", "phi1", "phi2")
        ),
        "frozen_mrad": ", ".join(f"{1e3 * limits[f'frozen_dphi{i}']:.3g}" for i in (1, 2)),
        "outage_full": f"{limits['outage_full']:g}",
        "recovery_hold": f"{rec.hold:d}",
        "recovery_ramp": f"{rec.ramp:d}",
        "single_share": f"{rec.single_fault_share:.2g}",
        "i1_floor": c_double(ctrl.info.i1_floor),
        "i2_ceiling": c_double(ctrl.info.i2_ceiling),
    }


def render_files(src: Sources, design_hash: str) -> dict[str, str]:
    """Every non-CasADi file of the folder, by name; ``design_hash`` is the MANIFEST's content
    hash (of the inputs and what was derived, not of these files: no file holds its own
    hash)."""
    opt = src.options
    model, params = src.model, src.params
    rng = np.random.default_rng(opt.seed)
    names = [str(z) for z in model.states]
    x0 = initial_state(src)
    t, w = tip_force(src)
    loop = closed_loop(src, x0, w)
    loop_s, loop_y = loop_internals(src, x0, w, min(opt.n_loop, 100))
    state_columns = [(n, names.index(n)) for n in ("x_n", "phi1", "phi2")]
    ns = len(src.controller.s0)
    fault_limits = dict(src.controller.info.fault_limits)
    casadi_major, casadi_minor, casadi_patch = (int(v) for v in CASADI_VERSION.split("."))
    pv = param_values(model, params)
    effects = ", ".join(model.effects) if model.effects else "none"
    ctx: dict[str, Any] = {
        "prefix": opt.prefix,
        "design_hash": design_hash,
        "PREFIX": opt.prefix.upper(),
        "model_summary": (
            f"Eqs. (1)-(6), exact geometry; effects: {effects}; "
            f"{len(model.states)} states, {len(model.params)} parameters"
        ),
        "Ts_c": c_double(src.controller.Ts),
        "ns": ns,
        "param_names": [str(z) for z in model.params],
        "default_p": [(str(z), c_double(v)) for z, v in zip(model.params, pv, strict=True)],
        "x0": [(n, c_double(v)) for n, v in zip(names, x0, strict=True)],
        "recorded_x_n": f"x_n recorded = {model.recorded_x_n}",
        "ix_phi1": names.index("phi1"),
        "ix_phi2": names.index("phi2"),
        "enc_step2": c_double(Sensors.of(params).phi_steps[1]),
        "id_w": [str(z) for z in model.disturbances].index("w"),
        "state_columns": state_columns,
        "rtol": c_double(RTOL),
        "n_plant": opt.n_points,
        "n_pvec": opt.n_param_vectors,
        "n_ctrl": opt.n_controller_points,
        "n_loop": opt.n_loop_embedded,
        "plant_cases": plant_cases(src, rng),
        "ctrl_cases": controller_cases(src, rng, loop_s, loop_y),
        "loop_rows": [
            [c_double(w[k])] + [c_double(v) for v in loop[k]] for k in range(opt.n_loop_embedded)
        ],
        "n_delay": io_delay(src),
        "i_max": c_double(controller_setting(params, "i_max")),
        "x_n_gate_mm": f"{1e3 * fault_limits['x_n_gate']:g}",
        "stuck_travel_mm": ", ".join(
            f"{1e3 * fault_limits[f'stuck_travel{i}']:.3g}" for i in (1, 2)
        ),
        "reacquire": f"{fault_limits['reacquire']:g}",
        "dwell_samples": f"{fault_limits['dwell_x_n']:g}",
        **recovery_context(src.controller),
        "fault_force_amp": c_double(FAULT_TEST_FORCE),
        "fault_force_w": c_double(math.sqrt(params["k"] / params["m"])),
        "casadi_version": CASADI_VERSION,
        "casadi_major": casadi_major,
        "casadi_minor": casadi_minor,
        "casadi_patch": casadi_patch,
        "cabledamp_version": cabledamp.__version__,
        "state_names": names,
        "effects": effects,
        "substeps": src.plant.substeps,
        "n_loop_csv": opt.n_loop,
        **precision_context(src, loop),
        **controller_api_context(src.controller, opt.prefix),
    }
    files = {out: render(tpl, ctx) for tpl, out in TEMPLATES}
    files["tip_force.csv"] = csv_text(["t", "w"], np.column_stack([t, w]))
    files["closed_loop_reference.csv"] = csv_text(
        ["t", *[n for n, _ in state_columns], "i1", "i2"], np.column_stack([t, loop])
    )
    files[PARAMETERS] = parameters_text(params)
    return files


def _casadi_files(src: Sources) -> dict[str, str]:
    pf, cf = src.plant, src.controller
    model = src.model
    precision = src.options.precision
    with tempfile.TemporaryDirectory(prefix="cabledamp-gen-") as tmp:
        out = Path(tmp)
        emit_c(
            pf.as_list(),
            "plant",
            out,
            defines={
                "CABLEDAMP_PLANT_NX": str(len(model.states)),
                "CABLEDAMP_PLANT_NU": str(len(model.inputs)),
                "CABLEDAMP_PLANT_ND": str(len(model.disturbances)),
                "CABLEDAMP_PLANT_NP": str(len(model.params)),
                "CABLEDAMP_PLANT_TS": c_double(pf.Ts),
                "CABLEDAMP_PLANT_SUBSTEPS": str(pf.substeps),
            },
        )
        emit_c(
            [cf.step_fault if cf.step_fault is not None else cf.step],
            "controller",
            out,
            defines={
                "CABLEDAMP_TS": c_double(cf.Ts),
                "CABLEDAMP_CONTROLLER_NY": str(cf.step.size1_in(0)),
                "CABLEDAMP_CONTROLLER_NS": str(cf.step.size1_in(1)),
                "CABLEDAMP_CONTROLLER_NU": str(cf.step.size1_out(0)),
            },
            precision=precision,
        )
        files = {p.name: p.read_text(encoding="utf-8") for p in sorted(out.iterdir())}
    if precision == "single":  # the plant model stays double beside the float controller
        files = {k: plant_real(v) if k.startswith("plant.") else v for k, v in files.items()}
    return {k: apply_prefix(v, src.options.prefix) for k, v in files.items()}


def generate_files(src: Sources) -> tuple[str, dict[str, str]]:
    """(content hash, {file name: text}) of the whole folder."""
    check_casadi_version()
    chash = content_hash(src)
    files = {**_casadi_files(src), **render_files(src, chash)}
    files[MANIFEST] = manifest_text(chash, src, files)
    return chash, dict(sorted(files.items()))


def generate(
    params: Params, out_dir: Path, options: Options | None = None, force: bool = False
) -> Result:
    """Generate the folder; skip all work when its MANIFEST shows it is already up to date.

    Up to date: the folder's MANIFEST records the input hash of these inputs and every file it
    lists still has its recorded sha256 (`manifest.check_folder`); nothing is derived or
    written then.
    """
    out_dir = Path(out_dir)
    check_out_dir(out_dir)
    options = options or Options()
    if not force:
        current = check_folder(out_dir, options, parameters_text(params))
        if not current.differing:
            return current
    chash, files = generate_files(build_sources(params, options))
    out_dir.mkdir(parents=True, exist_ok=True)
    for name, text in files.items():
        if name != MANIFEST:
            write_atomic(out_dir / name, text)
    write_atomic(out_dir / MANIFEST, files[MANIFEST])  # last: marks the folder complete
    return Result(out_dir, chash, list(files), written=True)


def check(
    params: Params, out_dir: Path, options: Options | None = None, regenerate: bool = False
) -> Result:
    """Compare ``out_dir`` with its MANIFEST (input hash, every file's sha256); derives nothing.

    With ``regenerate`` the folder is also generated afresh into a temporary folder and
    compared with it as skeleton and numbers (`compare.compare_folders`): the files that are
    not equivalent join ``differing`` and the comparison is attached.
    """
    out_dir = Path(out_dir)
    options = options or Options()
    result = check_folder(out_dir, options, parameters_text(params))
    if not regenerate:
        return result
    from cabledamp.codegen.compare import compare_folders

    with tempfile.TemporaryDirectory(prefix="cabledamp-regenerate-") as tmp:
        fresh = generate(params, Path(tmp) / "fresh", options, force=True)
        recorded = read_manifest(out_dir)
        names = sorted({*fresh.files, *(recorded.files if recorded else ())})
        comparison = compare_folders(
            out_dir, Path(tmp) / "fresh", names, labels=(str(out_dir), "regenerated")
        )
    result.differing = sorted({*result.differing, *comparison.differing})
    result.comparison = comparison
    return result
