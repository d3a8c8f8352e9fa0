"""The FMU package: rendered sources and XML, the content GUID, the binary, the zip.

``modelDescription.xml``, ``sources/buildDescription.xml`` and the wrapper's configuration
header ``sources/cabledamp_fmu_config.h`` (sizes, value references, start values, kinds,
nominals, the CasADi function names, event indicators) are rendered from ``templates/fmu_*.j2``
with the `FmuSpec`.  The wrapper itself, ``sources/<model identifier>.c`` (the FMI 2.0
functions), is the same file for every model: ``templates/fmu_fmi2.c``, copied as it is.  The
CasADi functions are emitted with `codegen.emit.emit_c`.

The GUID is a UUID derived (uuid5) from the sha256 of every file of the FMU except the binary,
rendered with an empty GUID: the same model, parameters and templates give the same GUID and
byte-identical sources.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
import tempfile
import uuid
import zipfile
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any

from cabledamp import __version__
from cabledamp.codegen.emit import CASADI_VERSION, emit_c
from cabledamp.codegen.fmu_controller import controller_context, controller_fmu
from cabledamp.codegen.fmu_spec import DEFAULT_CS_MAX_STEP, FmuSpec, fmu_spec
from cabledamp.codegen.fmu_units import base_units
from cabledamp.codegen.render import TEMPLATE_PACKAGE, render
from cabledamp.codegen.sources import apply_prefix
from cabledamp.core.params import Params
from cabledamp.core.toolchain import find_compiler, no_compiler_message
from cabledamp.derivation.parameters import to_toml
from cabledamp.derivation.switches import SW_SIGN

FMI_HEADERS: tuple[str, ...] = ("fmi2Functions.h", "fmi2FunctionTypes.h", "fmi2TypesPlatform.h")
BINARY_DIR = "binaries/linux64"
STRICT_FLAGS: tuple[str, ...] = ("-std=c99", "-Wall", "-Wextra", "-pedantic", "-Werror")
# CasADi's emitted file may add this one flag (see the README, generated C); the wrapper never does
CASADI_EXTRA_FLAGS: tuple[str, ...] = ("-Wno-unused-parameter",)


WRAPPER_SOURCE = "fmu_fmi2.c"  # the FMI 2.0 functions, the same for every model (package data)
CONFIG_HEADER = "cabledamp_fmu_config.h"  # what the wrapper needs of the model (rendered)


def wrapper_source() -> bytes:
    """The FMI 2.0 wrapper's C, shipped as package data (``templates/fmu_fmi2.c``)."""
    return (resources.files(TEMPLATE_PACKAGE) / WRAPPER_SOURCE).read_bytes()


class FmuBuildError(RuntimeError):
    """The FMU's binary could not be built (no C compiler, compiler error, missing headers)."""


def _casadi_basename(spec: FmuSpec) -> str:
    return spec.model_identifier.removeprefix("cabledamp_") + "_fmu"


def _units(spec: FmuSpec) -> list[dict[str, Any]]:
    names = sorted({v.unit for v in spec.variables if v.unit})
    return [{"name": n, "exponents": base_units(n)} for n in names]


def _xml_number(v: float) -> str:
    return repr(float(v))


def _render_files(spec: FmuSpec, guid: str, casadi_files: dict[str, bytes]) -> dict[str, bytes]:
    base = _casadi_basename(spec)
    wrapper = f"{spec.model_identifier}.c"
    if wrapper in casadi_files:
        raise ValueError(f"the model identifier {spec.model_identifier} names a model file")
    source_files = [wrapper, *sorted(n for n in casadi_files if n.endswith(".c"))]
    reals = [v for v in spec.variables if v.type == "Real"]
    ctx: dict[str, Any] = {
        "model_identifier": spec.model_identifier,
        "model_name": spec.model_name,
        "description": spec.description,
        "guid": guid,
        "version": __version__,
        "generation_tool": f"cabledamp {__version__} (CasADi {CASADI_VERSION})",
        "closed_loop": spec.closed_loop,
        "controller_only": spec.controller_only,
        "model_exchange": not spec.controller_only,
        "casadi_header": "cabledamp_controller.h" if spec.controller_only else f"{base}.h",
        "nx": spec.nx,
        "np": spec.np_,
        "ns": spec.ns,
        "n_delay": spec.io_delay,
        "n_real": len(reals),
        "off": spec.offsets,
        "fn": spec.fn_names,
        "functions": [apply_prefix(f.name(), spec.c_prefix) for f in spec.functions],
        "variables": reals,
        "nominals": [repr(float(v)) for v in spec.nominals],
        "y_vr": spec.y_vr,
        "nz": len(spec.switches),
        "switches": [
            {"name": sw.name, "kind": sw.kind, "state": sw.state, "sign": sw.kind == SW_SIGN}
            for sw in spec.switches
        ],
        "ts": repr(float(spec.ts)) if spec.ts is not None else "0.0",
        "source_files": source_files,
        "units": _units(spec),
        "outputs": spec.outputs,
        "derivatives": spec.derivatives,
        "initial_unknowns": spec.initial_unknowns,
        "stop_time": "1",
        "tolerance": "1e-08",
        "step_size": _xml_number(spec.ts if spec.ts is not None else 1e-3),
        **(controller_context(spec) if spec.controller_only else {}),
    }
    xml_vars = []
    for v in spec.variables:
        xml_vars.append(
            {
                "name": v.name,
                "type": v.type,
                "vr": v.vr,
                "description": v.description,
                "causality": v.causality,
                "variability": v.variability,
                "initial": v.initial,
                "unit": v.unit,
                "nominal": _xml_number(v.nominal) if v.nominal is not None else None,
                "start": v.start_xml,
                "derivative": v.derivative,
            }
        )
    md = render("fmu_modelDescription.xml.j2", {**ctx, "variables": xml_vars})
    bd = render("fmu_buildDescription.xml.j2", ctx)
    config = render("fmu_config.h.j2", ctx)
    files = {
        "modelDescription.xml": md.encode("utf-8"),
        f"sources/{wrapper}": wrapper_source(),
        f"sources/{CONFIG_HEADER}": config.encode("utf-8"),
        "sources/buildDescription.xml": bd.encode("utf-8"),
        "resources/parameters.toml": to_toml(
            spec.params,
            header=(
                f"parameter set {spec.model_identifier} was exported with "
                "(the FMU's parameter start values)"
            ),
        ).encode("utf-8"),
    }
    for name, data in casadi_files.items():
        files[f"sources/{name}"] = data
    return files


def _emit_casadi(spec: FmuSpec) -> dict[str, bytes]:
    with tempfile.TemporaryDirectory(prefix="cabledamp-fmu-emit-") as tmp:
        paths = emit_c(spec.functions, _casadi_basename(spec), Path(tmp))
        return {p.name: p.read_bytes() for p in paths}


def content_guid(files: dict[str, bytes]) -> str:
    """A GUID derived from the FMU's files (binary excluded): uuid5 of their sha256."""
    h = hashlib.sha256()
    for name in sorted(files):
        if name.startswith("binaries/"):
            continue
        h.update(name.encode("utf-8") + b"\0")
        h.update(hashlib.sha256(files[name]).digest())
    return "{" + str(uuid.uuid5(uuid.NAMESPACE_URL, "cabledamp-fmu:" + h.hexdigest())) + "}"


@dataclass(frozen=True)
class FmuSources:
    """The FMU's files except the binary, with the GUID they carry."""

    spec: FmuSpec
    guid: str
    files: dict[str, bytes]


def fmu_sources(
    params: Params,
    closed_loop: bool = False,
    cs_max_step: float = DEFAULT_CS_MAX_STEP,
    controller: bool = False,
    prefix: str = "cabledamp",
) -> FmuSources:
    """Render modelDescription.xml, the sources and buildDescription.xml (deterministic): of
    the plant, the closed loop, or (``controller``) the controller alone."""
    if controller and closed_loop:
        raise ValueError("an FMU is of the closed loop or of the controller, not both")
    if controller:
        spec, casadi_files = controller_fmu(params, prefix)
    else:
        spec = fmu_spec(params, closed_loop, cs_max_step)
        casadi_files = _emit_casadi(spec)
    guid = content_guid(_render_files(spec, "", casadi_files))
    return FmuSources(spec, guid, _render_files(spec, guid, casadi_files))


# ------------------------------------------------------------------------------ building


def fmi_include_dir() -> Path:
    """The FMI 2.0 headers: ``$FMI2_INCLUDE_DIR`` if set, else FMPy's copy (``fmpy/c-code``)."""
    env = os.environ.get("FMI2_INCLUDE_DIR")
    if env:
        inc = Path(env)
        missing = [h for h in FMI_HEADERS if not (inc / h).is_file()]
        if missing:
            raise FmuBuildError(f"FMI2_INCLUDE_DIR={inc} lacks {', '.join(missing)}")
        return inc
    try:
        import fmpy
    except ImportError as exc:
        raise FmuBuildError(
            "the FMI 2.0 headers come from FMPy (pip install fmpy, a dependency of cabledamp) "
            "or from a folder named by FMI2_INCLUDE_DIR"
        ) from exc
    inc = Path(fmpy.__file__).parent / "c-code"
    missing = [h for h in FMI_HEADERS if not (inc / h).is_file()]
    if missing:
        raise FmuBuildError(f"FMPy at {inc} lacks the FMI 2.0 headers {', '.join(missing)}")
    return inc


def build_commands(
    sources: Path, model_identifier: str, out_file: Path, include_dir: Path, cc: str = "gcc"
) -> list[list[str]]:
    """The compiler calls that build ``<model_identifier>.so`` from an FMU's sources/."""
    wrapper = f"{model_identifier}.c"
    others = sorted(p.name for p in sources.glob("*.c") if p.name != wrapper)
    common = [cc, *STRICT_FLAGS, "-O2", "-fPIC", "-fvisibility=hidden", f"-I{include_dir}", "-I."]
    cmds = [[*common, "-c", wrapper, "-o", f"{Path(wrapper).stem}.o"]]
    for name in others:
        cmds.append([*common, *CASADI_EXTRA_FLAGS, "-c", name, "-o", f"{Path(name).stem}.o"])
    objs = [f"{Path(wrapper).stem}.o"] + [f"{Path(n).stem}.o" for n in others]
    cmds.append([cc, "-shared", "-o", str(out_file), *objs, "-lm"])
    return cmds


def build_binary(
    sources: Path,
    model_identifier: str,
    out_file: Path,
    include_dir: Path | None = None,
    cc: str | None = None,
) -> Path:
    """Compile an FMU's sources/ into a shared library (`find_compiler`, strict flags)."""
    cc = cc or find_compiler()
    if cc is None or shutil.which(cc) is None:
        raise FmuBuildError(no_compiler_message() if cc is None else f"no C compiler '{cc}'")
    include_dir = include_dir or fmi_include_dir()
    out_file = Path(out_file).resolve()
    out_file.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="cabledamp-fmu-build-") as tmp:
        work = Path(tmp)
        for p in Path(sources).iterdir():
            if p.suffix in (".c", ".h"):
                shutil.copyfile(p, work / p.name)
        for cmd in build_commands(work, model_identifier, out_file, include_dir, cc):
            proc = subprocess.run(cmd, cwd=work, capture_output=True, text=True)
            if proc.returncode != 0:
                raise FmuBuildError(
                    f"{' '.join(cmd)} failed:\n{proc.stderr.strip() or proc.stdout.strip()}"
                )
    return out_file


def _write_zip(path: Path, files: dict[str, bytes]) -> None:
    order = ["modelDescription.xml"] + sorted(n for n in files if n != "modelDescription.xml")
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp")
    with zipfile.ZipFile(tmp, "w", compression=zipfile.ZIP_DEFLATED) as zf:
        for name in order:
            info = zipfile.ZipInfo(name, date_time=(1980, 1, 1, 0, 0, 0))
            info.compress_type = zipfile.ZIP_DEFLATED
            mode = 0o755 if name.endswith(".so") else 0o644
            info.external_attr = (0o100000 | mode) << 16
            zf.writestr(info, files[name])
    tmp.replace(path)


@dataclass(frozen=True)
class FmuExport:
    """What `export_fmu` wrote."""

    path: Path
    guid: str
    model_identifier: str
    closed_loop: bool
    files: tuple[str, ...]
    variables: tuple[str, ...]
    n_states: int
    sha256_sources: str
    notes: tuple[str, ...]
    ts: float | None
    controller: bool = False  # the controller alone (Co-Simulation only)

    @property
    def fmi_types(self) -> tuple[str, ...]:
        """The FMI 2.0 interfaces the FMU has."""
        return ("CoSimulation",) if self.controller else ("ModelExchange", "CoSimulation")


def export_fmu(
    params: Params,
    out: str | Path,
    closed_loop: bool = False,
    cs_max_step: float = DEFAULT_CS_MAX_STEP,
    cc: str | None = None,
    controller: bool = False,
    prefix: str = "cabledamp",
) -> FmuExport:
    """Write the FMU (sources, modelDescription.xml and a Linux x86-64 binary) to ``out``: of
    the plant, of plant and controller (``closed_loop``) or of the controller (``controller``,
    its C under ``prefix``)."""
    src = fmu_sources(params, closed_loop, cs_max_step, controller, prefix)
    ident = src.spec.model_identifier
    with tempfile.TemporaryDirectory(prefix="cabledamp-fmu-") as tmp:
        sdir = Path(tmp) / "sources"
        sdir.mkdir()
        for name, data in src.files.items():
            if name.startswith("sources/"):
                (sdir / name.removeprefix("sources/")).write_bytes(data)
        so = build_binary(sdir, ident, Path(tmp) / f"{ident}.so", cc=cc)
        files = dict(src.files)
        files[f"{BINARY_DIR}/{ident}.so"] = so.read_bytes()
    out = Path(out)
    _write_zip(out, files)
    h = hashlib.sha256()
    for name in sorted(src.files):
        h.update(name.encode() + b"\0" + src.files[name])
    return FmuExport(
        path=out,
        guid=src.guid,
        model_identifier=ident,
        closed_loop=closed_loop,
        files=tuple(
            ["modelDescription.xml"] + sorted(n for n in files if n != "modelDescription.xml")
        ),
        variables=tuple(v.name for v in src.spec.variables),
        n_states=src.spec.nx,
        sha256_sources=h.hexdigest(),
        notes=tuple(src.spec.notes),
        ts=src.spec.ts,
        controller=controller,
    )
