"""``cabledamp generate``: plant and controller C, embedding API, harness, C tests, build files.

One pipeline for a parameter set:

1. the model value ``build_model(params)`` (effects switched on by the parameter file) and the
   embedded controller design ``design_embedded_controller(params)``;
2. CasADi functions translated from them (`codegen.plant_functions`,
   `codegen.controller_functions`), emitted with CasADi's CodeGenerator (`codegen.emit`);
3. Python evaluations of the same functions at sampled points (random states and inputs over the
   operating range, several parameter vectors) and a Python closed-loop run of plant step and
   controller step, written into the rendered C tests and the harness reference;
4. the jinja2 templates rendered (`codegen.render`); a ``MANIFEST`` with the content hash of the
   model, parameters, controller, templates, generator sources and tool versions, and the sha256
   of every file.

Everything is assembled in memory and written file by file atomically.  A no-op regeneration is
fast: `input_hash` (parameters, options, templates, tool versions and the source text of the
derivation and generator modules, no derivation) keys a remembered MANIFEST in `cache_dir`; when
the folder's MANIFEST is that one and every file still has its recorded sha256, nothing is
derived or rewritten.  The checked-in MANIFEST itself holds only the content hash of what was
derived, so an edit that does not change the model, the controller or the code leaves it valid.
Output is deterministic: no timestamps, no host names, fixed random seeds, sorted file lists.
"""

from __future__ import annotations

import hashlib
import math
import os
import re
import tempfile
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

import casadi as ca
import numpy as np
import sympy as sp

import cabledamp
from cabledamp.codegen.emit import CASADI_VERSION, check_casadi_version, emit_c
from cabledamp.codegen.plant_functions import PlantFunctions, plant_functions
from cabledamp.codegen.render import render, template_digest
from cabledamp.core.errors import InputError
from cabledamp.core.fileio import write_atomic
from cabledamp.core.params import Params, controller_setting
from cabledamp.derivation.effects import build_model, param_values
from cabledamp.derivation.model import Model
from cabledamp.derivation.parameters import to_toml, validate
from cabledamp.numerics.controller_functions import ControllerFunction, controller_function

RTOL = 1e-12  # C vs Python, function values (relative to the output's largest magnitude)
FAULT_TEST_FORCE = 2.0  # N, tip force at the beam's frequency while the C fault tests inject
LOOP_RTOL = 1e-9  # C harness vs Python closed loop (relative to each column's largest magnitude)

# templates rendered into the folder: (template, output file)
TEMPLATES: tuple[tuple[str, str], ...] = (
    ("cabledamp.h.j2", "cabledamp.h"),
    ("cabledamp.c.j2", "cabledamp.c"),
    ("harness.c.j2", "harness.c"),
    ("test_cabledamp.c.j2", "test_cabledamp.c"),
    ("CMakeLists.txt.j2", "CMakeLists.txt"),
    ("Makefile.j2", "Makefile"),
    ("README.md.j2", "README.md"),
)
# generator sources whose text is part of the content hash
GENERATOR_MODULES: tuple[tuple[str, str], ...] = (
    ("cabledamp.numerics", "casadi_functions.py"),
    ("cabledamp.numerics", "controller_functions.py"),
    ("cabledamp.codegen", "emit.py"),
    ("cabledamp.codegen", "generate.py"),
    ("cabledamp.codegen", "plant_functions.py"),
    ("cabledamp.codegen", "render.py"),
)
# everything else the output depends on, for the fast no-op check (`input_hash`)
INPUT_SOURCES: tuple[tuple[str, tuple[str, ...] | None], ...] = (
    ("cabledamp", ("__init__.py",)),
    ("cabledamp.core", ("errors.py", "params.py")),
    ("cabledamp.numerics", ("casadi_functions.py", "controller_functions.py", "simulate.py")),
    ("cabledamp.codegen", tuple(n for pkg, n in GENERATOR_MODULES if pkg == "cabledamp.codegen")),
    ("cabledamp.control", ("design.py", "embedded.py")),
    ("cabledamp.derivation", None),  # every module of the derivation package
)
MANIFEST = "MANIFEST"

# sampling ranges of the reference points (half-widths, SI units)
STATE_RANGES: dict[str, float] = {
    "x_n": 2e-3,
    "phi1": 0.1,
    "phi2": 0.1,
    "xd_n": 0.2,
    "phid1": 10.0,
    "phid2": 10.0,
    "q_2": 2e-3,
    "qd_2": 0.2,
}
DIST_RANGES: tuple[float, ...] = (1e-3, 0.05, 20.0)  # x, xd, w


@dataclass(frozen=True)
class Options:
    """Settings of the generated code and of its reference data."""

    substeps: int = 2  # RK4 sub-steps per plant step
    n_points: int = 8  # reference points per parameter vector
    n_param_vectors: int = 3  # the parameter set and perturbed copies
    n_controller_points: int = 16
    n_loop: int = 500  # samples of the harness's reference run
    n_loop_embedded: int = 200  # of which the C unit tests carry the first ones
    seed: int = 20220401


@dataclass
class Result:
    """What a generation produced."""

    out_dir: Path
    content_hash: str
    files: list[str]
    written: bool
    differing: list[str] = field(default_factory=list)

    def as_dict(self) -> dict[str, Any]:
        """For ``--json``."""
        return {
            "out": str(self.out_dir),
            "content_hash": self.content_hash,
            "files": self.files,
            "written": self.written,
            "up_to_date": not self.written and not self.differing,
            "differing": self.differing,
        }


@dataclass(frozen=True)
class Sources:
    """The model, the CasADi functions and the numbers the templates need."""

    params: Params
    model: Model
    plant: PlantFunctions
    controller: ControllerFunction
    options: Options


def c_double(v: float) -> str:
    """A C double literal that parses back to exactly ``v`` (shortest round-trip repr)."""
    v = float(v)
    if not math.isfinite(v):
        raise ValueError(f"cannot write a non-finite number {v!r} into C")
    text = repr(v)
    return text if any(ch in text for ch in ".en") else text + ".0"


def _cvec(values: Any) -> list[str]:
    return [c_double(v) for v in np.asarray(values, float).ravel(order="F")]


def build_sources(params: Params, options: Options | None = None) -> Sources:
    """Derive model and controller for a parameter set and translate them to CasADi."""
    from cabledamp.control.embedded import design_embedded_controller

    options = options or Options()
    model = build_model(params)
    controller = controller_function(design_embedded_controller(params))
    plant = plant_functions(model, controller.Ts, options.substeps)
    return Sources(params, model, plant, controller, options)


def _module_text(package: str, name: str) -> bytes:
    return (resources.files(package) / name).read_bytes()


def content_hash(src: Sources) -> str:
    """sha256 of model, parameters, controller, templates, generator sources, tool versions."""
    h = hashlib.sha256()

    def put(label: str, data: str | bytes) -> None:
        raw = data.encode() if isinstance(data, str) else data
        h.update(f"{label}:{len(raw)}:".encode() + raw)

    put("cabledamp", cabledamp.__version__)
    put("casadi", ca.__version__)
    put("sympy", sp.__version__)
    put("options", repr(src.options))
    put("params", to_toml(src.params))
    put("states", repr([str(z) for z in src.model.states]))
    put("model_params", repr([str(z) for z in src.model.params]))
    put("effects", repr(src.model.effects))
    put("rhs", sp.srepr(src.model.rhs()))
    put("controller", src.controller.fingerprint)
    put("templates", template_digest([t for t, _ in TEMPLATES]))
    for package, name in GENERATOR_MODULES:
        put(name, _module_text(package, name))
    return h.hexdigest()


def input_hash(params: Params, options: Options | None = None) -> str:
    """sha256 of what the folder is computed from, without deriving anything (fast no-op check).

    Parameters, options, tool versions, templates and the source text of the modules that
    derive the model and the controller and generate the code.
    """
    h = hashlib.sha256()
    for label, data in (
        ("cabledamp", cabledamp.__version__),
        ("casadi", ca.__version__),
        ("sympy", sp.__version__),
        ("options", repr(options or Options())),
        ("params", to_toml(params)),
        ("templates", template_digest([t for t, _ in TEMPLATES])),
    ):
        raw = data.encode()
        h.update(f"{label}:{len(raw)}:".encode() + raw)
    for package, names in INPUT_SOURCES:
        root = resources.files(package)
        listed = names or tuple(sorted(p.name for p in root.iterdir() if p.name.endswith(".py")))
        for name in listed:
            raw = (root / name).read_bytes()
            h.update(f"{package}/{name}:{len(raw)}:".encode() + raw)
    return h.hexdigest()


# --- reference data ------------------------------------------------------------------------
def _state_scale(model: Model, params: Params) -> np.ndarray:
    i_max = float(params.get("i_max", 10.0))
    out = []
    for z in model.states:
        name = str(z)
        if name in STATE_RANGES:
            out.append(STATE_RANGES[name])
        elif name.startswith("M_1"):
            out.append(params["k_t1"] * i_max)
        elif name.startswith("M_2"):
            out.append(params["k_t2"] * i_max)
        else:
            out.append(1e-3)
    return np.array(out)


def _parameter_vectors(src: Sources, rng: np.random.Generator) -> list[np.ndarray]:
    base = np.array(param_values(src.model, src.params))
    names = [str(z) for z in src.model.params]
    vectors = [base]
    attempts = 0
    while len(vectors) < src.options.n_param_vectors:
        attempts += 1
        if attempts > 200:
            raise RuntimeError("no perturbed parameter vector passes the geometry check")
        pv = base * np.exp(rng.uniform(-0.2, 0.2, size=base.shape))
        table = dict(src.params)
        table.update({n: float(v) for n, v in zip(names, pv, strict=True)})
        try:
            validate(table, "<perturbed parameters>")
        except InputError:
            continue
        vectors.append(pv)
    return vectors


def plant_cases(src: Sources, rng: np.random.Generator) -> list[dict[str, list[str]]]:
    """Random points over the operating range, for each parameter vector, with Python outputs."""
    model, pf = src.model, src.plant
    i_max = float(src.params.get("i_max", 10.0))
    xs = _state_scale(model, src.params)
    cases = []
    for pv in _parameter_vectors(src, rng):
        for _ in range(src.options.n_points):
            x = rng.uniform(-1.0, 1.0, size=xs.shape) * xs
            u = np.array([rng.uniform(0.0, i_max), rng.uniform(-i_max, 0.0)])
            d = rng.uniform(-1.0, 1.0, size=3) * np.array(DIST_RANGES)
            xdot = pf.ode(x, u, d, pv)
            x_next = pf.step(x, u, d, pv)
            A, B, E = pf.linearization(x, u, d, pv)
            cases.append(
                {
                    "x": _cvec(x),
                    "u": _cvec(u),
                    "d": _cvec(d),
                    "p": _cvec(pv),
                    "xdot": _cvec(xdot),
                    "x_next": _cvec(x_next),
                    "A": _cvec(A),
                    "B": _cvec(B),
                    "E": _cvec(E),
                }
            )
    return cases


def measure(model: Model, x: np.ndarray, cart: float = 0.0) -> np.ndarray:
    """y = [x_n, phi1, phi2, x] of a plant state."""
    names = [str(z) for z in model.states]
    return np.array([x[names.index("x_n")], x[names.index("phi1")], x[names.index("phi2")], cart])


def operating_currents(src: Sources) -> np.ndarray:
    """The controller's operating-point currents (design info ``u_pre``, else the preload)."""
    u_pre = src.controller.info.get("u_pre")
    if u_pre is not None:
        return np.asarray(u_pre, float).ravel()
    from cabledamp.numerics.simulate import preload_currents

    return preload_currents(src.params)


def initial_state(src: Sources) -> np.ndarray:
    """The closed loop's start: the rest state of the plant under the preload currents."""
    from cabledamp.numerics.simulate import equilibrium

    return equilibrium(src.model, src.params, operating_currents(src))


def tip_force(src: Sources) -> tuple[np.ndarray, np.ndarray]:
    """The harness's test input: a 2 N pulse, then a 1 N sine at the beam's own frequency."""
    Ts = src.controller.Ts
    t = np.arange(src.options.n_loop) * Ts
    f_beam = math.sqrt(src.params["k"] / src.params["m"]) / (2.0 * math.pi)
    w = np.where((t >= 0.005) & (t < 0.025), 2.0, 0.0)
    w = w + np.where(t >= 0.1, np.sin(2.0 * math.pi * f_beam * (t - 0.1)), 0.0)
    return t, w


def closed_loop(src: Sources, x0: np.ndarray, w: np.ndarray) -> np.ndarray:
    """Python closed loop: rows [x_n, phi1, phi2 (state at sample k), i1, i2 (u_k)].

    The same CasADi functions as the C (plant step, controller step), evaluated in Python.
    """
    names = [str(z) for z in src.model.states]
    cols = [names.index(n) for n in ("x_n", "phi1", "phi2")]
    pv = np.array(param_values(src.model, src.params))
    x = np.array(x0, float)
    s = np.array(src.controller.s0, float)
    way = [operating_currents(src)] * io_delay(src)
    rows = []
    for wk in w:
        u_dm, s_dm = src.controller.step(measure(src.model, x), s)
        u, way = _through_delay(np.array(u_dm).ravel(), way)
        rows.append(np.concatenate([x[cols], u]))
        x = np.array(src.plant.step(x, u, [0.0, 0.0, float(wk)], pv)).ravel()
        s = np.array(s_dm).ravel()
    return np.array(rows)


def io_delay(src: Sources) -> int:
    """Samples from the controller's output to the drives (the design's ``n_delay``)."""
    return int(src.controller.info.get("n_delay", 0))


def _through_delay(u_cmd: np.ndarray, way: list[np.ndarray]) -> tuple[np.ndarray, list]:
    """The current the drives receive now, and the commands still on their way."""
    if not way:
        return u_cmd, way
    return way[-1], [u_cmd, *way[:-1]]


def controller_cases(
    src: Sources, rng: np.random.Generator, loop_s: list[np.ndarray], loop_y: list[np.ndarray]
) -> list[dict[str, list[str]]]:
    """Controller points: states and measurements of the Python closed loop, and random ones."""
    ns = len(src.controller.s0)
    i_scale = np.array([STATE_RANGES["x_n"], STATE_RANGES["phi1"], STATE_RANGES["phi2"], 1e-3])
    cases = []
    for k in range(src.options.n_controller_points):
        j = int(rng.integers(0, len(loop_s)))
        if k % 2 == 0:
            y, s = loop_y[j], loop_s[j]
        else:
            y = loop_y[j] + rng.uniform(-1.0, 1.0, size=4) * i_scale
            s = loop_s[j] * (1.0 + rng.uniform(-0.5, 0.5, size=ns))
        u, s_next = src.controller.step(y, s)
        cases.append(
            {
                "y": _cvec(y),
                "s": _cvec(s) if ns else ["0.0"],
                "u": _cvec(u),
                "s_next": _cvec(s_next) if ns else ["0.0"],
            }
        )
    return cases


def _loop_internals(src: Sources, x0: np.ndarray, w: np.ndarray, n: int) -> tuple[list, list]:
    pv = np.array(param_values(src.model, src.params))
    x = np.array(x0, float)
    s = np.array(src.controller.s0, float)
    way = [operating_currents(src)] * io_delay(src)
    ys, ss = [], []
    for wk in w[:n]:
        y = measure(src.model, x)
        ys.append(y)
        ss.append(s)
        u_dm, s_dm = src.controller.step(y, s)
        u, way = _through_delay(np.array(u_dm).ravel(), way)
        x = np.array(src.plant.step(x, u, [0.0, 0.0, float(wk)], pv)).ravel()
        s = np.array(s_dm).ravel()
    return ss, ys


def _csv(header: list[str], rows: np.ndarray) -> str:
    lines = [",".join(header)]
    lines += [",".join(repr(float(v)) for v in row) for row in rows]
    return "\n".join(lines) + "\n"


# --- rendering -----------------------------------------------------------------------------
def render_files(src: Sources) -> dict[str, str]:
    """Every non-CasADi file of the folder, by name."""
    opt = src.options
    model, params = src.model, src.params
    rng = np.random.default_rng(opt.seed)
    names = [str(z) for z in model.states]
    x0 = initial_state(src)
    t, w = tip_force(src)
    loop = closed_loop(src, x0, w)
    loop_s, loop_y = _loop_internals(src, x0, w, min(opt.n_loop, 100))
    state_columns = [(n, names.index(n)) for n in ("x_n", "phi1", "phi2")]
    ns = len(src.controller.s0)
    fault_limits = dict(src.controller.info.get("fault_limits", {}))
    casadi_major, casadi_minor, casadi_patch = (int(v) for v in CASADI_VERSION.split("."))
    pv = param_values(model, params)
    effects = ", ".join(model.effects) if model.effects else "none"
    ctx: dict[str, Any] = {
        "model_summary": (
            f"Eqs. (1)-(6), exact geometry; effects: {effects}; "
            f"{len(model.states)} states, {len(model.params)} parameters"
        ),
        "Ts_c": c_double(src.controller.Ts),
        "ns": ns,
        "param_names": [str(z) for z in model.params],
        "default_p": [(str(z), c_double(v)) for z, v in zip(model.params, pv, strict=True)],
        "x0": [(n, c_double(v)) for n, v in zip(names, x0, strict=True)],
        "s0_alloc": [c_double(v) for v in src.controller.s0] or ["0.0"],
        "ix_xn": names.index("x_n"),
        "ix_phi1": names.index("phi1"),
        "ix_phi2": names.index("phi2"),
        "id_w": 2,
        "state_columns": state_columns,
        "loop_rtol": c_double(LOOP_RTOL),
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
        "u_pre": [c_double(v) for v in operating_currents(src)],
        "y_op": [c_double(v) for v in src.controller.info.get("y_op", (0.0, 0.0, 0.0, 0.0))],
        "i_max": c_double(controller_setting(params, "i_max")),
        "x_n_gate_mm": f"{1e3 * fault_limits.get('x_n_gate', float('nan')):g}",
        "stuck_travel_mm": f"{1e3 * fault_limits.get('stuck_travel', float('nan')):g}",
        "reacquire": f"{fault_limits.get('reacquire', float('nan')):g}",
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
    }
    files = {out: render(tpl, ctx) for tpl, out in TEMPLATES}
    files["tip_force.csv"] = _csv(["t", "w"], np.column_stack([t, w]))
    files["closed_loop_reference.csv"] = _csv(
        ["t", *[n for n, _ in state_columns], "i1", "i2"], np.column_stack([t, loop])
    )
    files["parameters.toml"] = to_toml(
        params, header="parameter set of this folder (cabledamp generate) - do not edit"
    )
    return files


def _casadi_files(src: Sources) -> dict[str, str]:
    pf, cf = src.plant, src.controller
    model = src.model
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
        )
        return {p.name: p.read_text(encoding="utf-8") for p in sorted(out.iterdir())}


def _sha(text: str) -> str:
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


def manifest_text(chash: str, src: Sources, files: dict[str, str]) -> str:
    """The MANIFEST: content hash, versions, and the sha256 of every other file."""
    lines = [
        "# generated by cabledamp generate - do not edit",
        f"content_hash {chash}",
        f"cabledamp {cabledamp.__version__}",
        f"casadi {ca.__version__}",
        f"sympy {sp.__version__}",
        f"effects {' '.join(src.model.effects) or 'none'}",
    ]
    lines += [f"file {_sha(files[name])} {name}" for name in sorted(files)]
    return "\n".join(lines) + "\n"


def read_manifest(out_dir: Path) -> tuple[str | None, dict[str, str]]:
    """(content hash, {file: sha256}) of a folder's MANIFEST; (None, {}) when absent."""
    path = Path(out_dir) / MANIFEST
    chash: str | None = None
    files: dict[str, str] = {}
    if not path.is_file():
        return chash, files
    for line in path.read_text(encoding="utf-8").splitlines():
        parts = line.split(" ")
        if parts[0] == "content_hash" and len(parts) == 2:
            chash = parts[1]
        elif parts[0] == "file" and len(parts) == 3:
            files[parts[2]] = parts[1]
    return chash, files


def cache_dir() -> Path:
    """Where input hashes are remembered: $XDG_CACHE_HOME/cabledamp/generate (~/.cache/...)."""
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "cabledamp" / "generate"


def _remember(ihash: str, manifest: str) -> None:
    try:
        write_atomic(cache_dir() / f"{ihash}.MANIFEST", manifest)
    except OSError:
        pass  # no cache: the next no-op regeneration derives again


def _up_to_date(out_dir: Path, ihash: str) -> tuple[str, list[str]] | None:
    """(content hash, files) when out_dir holds exactly what these inputs were last seen to give."""
    try:
        remembered = (cache_dir() / f"{ihash}.MANIFEST").read_bytes()
    except OSError:
        return None
    path = out_dir / MANIFEST
    if not path.is_file() or path.read_bytes() != remembered:
        return None
    chash, files = read_manifest(out_dir)
    if chash is None or not files:
        return None
    for name, sha in files.items():
        file = out_dir / name
        if not file.is_file() or hashlib.sha256(file.read_bytes()).hexdigest() != sha:
            return None
    return chash, sorted([*files, MANIFEST])


def generate_files(src: Sources) -> tuple[str, dict[str, str]]:
    """(content hash, {file name: text}) of the whole folder."""
    check_casadi_version()
    chash = content_hash(src)
    files = {**_casadi_files(src), **render_files(src)}
    files[MANIFEST] = manifest_text(chash, src, files)
    return chash, dict(sorted(files.items()))


def _check_out_dir(out_dir: Path) -> None:
    if out_dir.exists() and not out_dir.is_dir():
        raise InputError(str(out_dir), None, "is a file; give a folder for the generated code")


def generate(
    params: Params, out_dir: Path, options: Options | None = None, force: bool = False
) -> Result:
    """Generate the folder; skip all work when its MANIFEST shows it is already up to date.

    Up to date: the folder's MANIFEST is the one these inputs (`input_hash`) gave last time
    (remembered in `cache_dir`) and every file it lists still has its recorded sha256; nothing
    is derived or written then.  Without a remembered entry the folder is regenerated.
    """
    out_dir = Path(out_dir)
    _check_out_dir(out_dir)
    options = options or Options()
    if not force:
        current = _up_to_date(out_dir, input_hash(params, options))
        if current is not None:
            return Result(out_dir, current[0], current[1], written=False)
    chash, files = generate_files(build_sources(params, options))
    out_dir.mkdir(parents=True, exist_ok=True)
    for name, text in files.items():
        if name != MANIFEST:
            write_atomic(out_dir / name, text)
    write_atomic(out_dir / MANIFEST, files[MANIFEST])  # last: marks the folder complete
    _remember(input_hash(params, options), files[MANIFEST])
    return Result(out_dir, chash, list(files), written=True)


def folder_inputs(out_dir: Path) -> tuple[Path | None, int | None]:
    """The parameter file and RK4 sub-steps a generated folder was made from (None: unknown)."""
    out_dir = Path(out_dir)
    own = out_dir / "parameters.toml"
    substeps = None
    try:
        m = re.search(r"\(RK4, (\d+) sub-steps", (out_dir / "README.md").read_text("utf-8"))
        substeps = int(m.group(1)) if m else None
    except (OSError, UnicodeDecodeError):
        pass
    return (own if own.is_file() else None), substeps


def check(params: Params, out_dir: Path, options: Options | None = None) -> Result:
    """List every file of ``out_dir`` that differs from what these inputs give, or is missing.

    Fast when the folder's MANIFEST is the one these inputs were last seen to give and every
    file still has its recorded sha256 (nothing is derived); otherwise regenerated in memory.
    """
    out_dir = Path(out_dir)
    _check_out_dir(out_dir)
    options = options or Options()
    current = _up_to_date(out_dir, input_hash(params, options))
    if current is not None:
        return Result(out_dir, current[0], current[1], written=False)
    src = build_sources(params, options)
    chash, files = generate_files(src)
    differing = []
    for name, text in files.items():
        path = out_dir / name
        if not path.is_file() or path.read_bytes() != text.encode("utf-8"):
            differing.append(name)
    _, recorded = read_manifest(out_dir)
    differing += sorted(n for n in recorded if n not in files and (out_dir / n).exists())
    if not differing:
        _remember(input_hash(params, options), files[MANIFEST])
    return Result(out_dir, chash, list(files), written=False, differing=differing)
