"""The MANIFEST of a generated folder and the check that needs no derivation.

A MANIFEST records the *input hash* of a generation (the parameter set, the options, the
templates, the source text of the cabledamp modules that determine the output, and the versions
of the tools that compute it), its parts, the content hash of what was derived, and the sha256
of every other file.  `check_folder` recomputes the input hash and the files' sha256 and compares
them with the MANIFEST: nothing is derived, and this module imports neither sympy nor CasADi.
"""

from __future__ import annotations

import hashlib
import importlib.util
import re
from dataclasses import dataclass, field
from importlib import metadata, resources
from pathlib import Path
from typing import TYPE_CHECKING, Any

from cabledamp.core.errors import InputError

if TYPE_CHECKING:
    from cabledamp.codegen.sources import Options, Sources
    from cabledamp.core.params import Params

MANIFEST = "MANIFEST"
PARAMETERS = "parameters.toml"
PARAMETERS_HEADER = "parameter set of this folder (cabledamp generate) - do not edit"

# templates rendered into the folder: (template, output file)
TEMPLATES: tuple[tuple[str, str], ...] = (
    ("cabledamp.h.j2", "cabledamp.h"),
    ("cabledamp.c.j2", "cabledamp.c"),
    ("cabledamp_controller.h.j2", "cabledamp_controller.h"),
    ("cabledamp_controller.c.j2", "cabledamp_controller.c"),
    ("harness.c.j2", "harness.c"),
    ("test_cabledamp.c.j2", "test_cabledamp.c"),
    ("CMakeLists.txt.j2", "CMakeLists.txt"),
    ("Makefile.j2", "Makefile"),
    ("README.md.j2", "README.md"),
    ("arm-none-eabi.cmake.j2", "arm-none-eabi.cmake"),
    ("target_startup.c.j2", "target_startup.c"),
    ("target_mps2.ld.j2", "target_mps2.ld"),
)

# templates a rendered template includes (no file of their own): part of the input hash too
TEMPLATE_PARTS: tuple[str, ...] = ("test_cabledamp_controller.c.j2",)

# the cabledamp modules a generation runs (tests/test_codegen.py checks that every module a
# generation imports is listed): their source text is part of the input hash
SOURCE_MODULES: tuple[tuple[str, tuple[str, ...]], ...] = (
    ("cabledamp", ("__init__.py",)),
    (
        "cabledamp.core",
        (
            "__init__.py",
            "controller_info.py",
            "errors.py",
            "fileio.py",
            "params.py",
            "sensors.py",
            "toolchain.py",
        ),
    ),
    (
        "cabledamp.derivation",
        (
            "__init__.py",
            "calibration.py",
            "effects.py",
            "geometry.py",
            "linearize.py",
            "model.py",
            "modes.py",
            "parameters.py",
            "statespace.py",
            "symbols.py",
        ),
    ),
    (
        "cabledamp.numerics",
        (
            "__init__.py",
            "buffered.py",
            "casadi_functions.py",
            "compiled.py",
            "controller_functions.py",
            "plant_functions.py",
            "signals.py",
            "simulate.py",
        ),
    ),
    (
        "cabledamp.control",
        (
            "__init__.py",
            "controller_expressions.py",
            "design.py",
            "discrete_design.py",
            "embedded.py",
            "fault_logic.py",
            "frequency.py",
            "loop.py",
            "models.py",
            "quiet_design.py",
        ),
    ),
    (
        "cabledamp.codegen",
        (
            "__init__.py",
            "controller_api.py",
            "emit.py",
            "generate.py",
            "manifest.py",
            "precision.py",
            "reference_data.py",
            "render.py",
            "single.py",
            "sources.py",
        ),
    ),
)

# the distributions whose versions are part of the input hash: cabledamp and the two pinned
# exactly, whose output is the generated text itself (CasADi's emission, sympy's printing)
TOOLS: tuple[str, ...] = ("cabledamp", "casadi", "sympy")
# recorded in the MANIFEST, not hashed: another numpy, scipy, python-control or jinja2 moves the
# numbers by rounding at most, which `--check --regenerate` compares within its tolerance
RECORDED_TOOLS: tuple[str, ...] = ("numpy", "scipy", "control", "jinja2")

# the parts of the input hash besides the versions, as the check names them
_PART_NAMES = {
    "options": "the options (RK4 sub-steps, reference points, precision, prefix)",
    "parameters": "the parameter set",
    "templates": "the templates",
}


def _lf(data: bytes) -> bytes:
    """Text with CRLF line ends read as LF (a checkout may convert them)."""
    return data.replace(b"\r\n", b"\n")


def _sha(data: bytes) -> str:
    return hashlib.sha256(_lf(data)).hexdigest()


def _digest(items: list[tuple[str, bytes]]) -> str:
    h = hashlib.sha256()
    for label, raw in items:
        raw = _lf(raw)
        h.update(f"{label}:{len(raw)}:".encode() + raw)
    return h.hexdigest()


def templates_digest() -> str:
    """sha256 over the templates the folder is rendered from."""
    root = resources.files("cabledamp.templates")
    names = sorted([*(name for name, _ in TEMPLATES), *TEMPLATE_PARTS])
    return _digest([(name, (root / name).read_bytes()) for name in names])


def source_hashes() -> dict[str, str]:
    """{path: sha256} of the source text of `SOURCE_MODULES` (found without importing them)."""
    out = {}
    for package, names in SOURCE_MODULES:
        spec = importlib.util.find_spec(package)
        if spec is None or not spec.submodule_search_locations:
            raise RuntimeError(f"cabledamp is installed without its package {package}")
        root = Path(next(iter(spec.submodule_search_locations)))
        prefix = package.replace(".", "/")
        out.update({f"{prefix}/{name}": _sha((root / name).read_bytes()) for name in names})
    return out


def tool_versions(names: tuple[str, ...] = TOOLS) -> dict[str, str]:
    """The installed version of each distribution (default `TOOLS`)."""
    out = {}
    for name in names:
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            out[name] = "absent"
    return out


def parameters_text(params: Params) -> str:
    """The folder's parameters.toml for a parameter set (the parameter part of the input hash)."""
    from cabledamp.derivation.parameters import to_toml

    return to_toml(params, header=PARAMETERS_HEADER)


def input_parts(parameters: str | bytes, options: Options) -> dict[str, str]:
    """The parts of the input hash: hashes of parameters, options, templates, each source file;
    the tool versions."""
    raw = parameters.encode("utf-8") if isinstance(parameters, str) else parameters
    parts = {
        "parameters": _sha(raw),
        "options": _sha(repr(options).encode()),
        "templates": templates_digest(),
    }
    parts.update({f"source {k}": v for k, v in source_hashes().items()})
    parts.update({f"version {k}": v for k, v in tool_versions().items()})
    return parts


def input_hash(parts: dict[str, str]) -> str:
    """sha256 over the parts of `input_parts`."""
    return _digest([(k, v.encode()) for k, v in sorted(parts.items())])


def content_hash(src: Sources) -> str:
    """sha256 of what was derived: model, parameters, controller, options, templates, sources."""
    import sympy as sp

    parts = input_parts(parameters_text(src.params), src.options)
    items = [(k, v.encode()) for k, v in sorted(parts.items())]
    items += [
        ("states", repr([str(z) for z in src.model.states]).encode()),
        ("model_params", repr([str(z) for z in src.model.params]).encode()),
        ("effects", repr(src.model.effects).encode()),
        ("rhs", sp.srepr(src.model.rhs()).encode()),
        ("controller", src.controller.fingerprint.encode()),
    ]
    return _digest(items)


def manifest_text(chash: str, src: Sources, files: dict[str, str]) -> str:
    """The MANIFEST: input hash and its parts, content hash, effects, every other file's sha256."""
    parts = input_parts(files[PARAMETERS], src.options)
    lines = [
        "# generated by cabledamp generate - do not edit",
        f"input_hash {input_hash(parts)}",
        *(f"input {k} {v}" for k, v in parts.items()),
        f"content_hash {chash}",
        f"precision {src.options.precision}",
        f"prefix {src.options.prefix}",
        f"effects {' '.join(src.model.effects) or 'none'}",
        *(f"tool {k} {v}" for k, v in tool_versions(RECORDED_TOOLS).items()),
    ]
    lines += [f"file {_sha(files[name].encode('utf-8'))} {name}" for name in sorted(files)]
    return "\n".join(lines) + "\n"


@dataclass(frozen=True)
class Manifest:
    """What a MANIFEST records."""

    input_hash: str | None
    inputs: dict[str, str]
    content_hash: str | None
    files: dict[str, str]
    precision: str | None = None  # of the controller (None: a MANIFEST of an older cabledamp)
    prefix: str | None = None  # of the C symbols (None: a MANIFEST of an older cabledamp)


def parse_manifest(text: str) -> Manifest:
    """The records of a MANIFEST's text."""
    ihash = chash = precision = prefix = None
    inputs: dict[str, str] = {}
    files: dict[str, str] = {}
    for line in text.splitlines():
        key, _, rest = line.partition(" ")
        if key == "input_hash":
            ihash = rest
        elif key == "input":
            name, _, value = rest.rpartition(" ")
            inputs[name] = value
        elif key == "content_hash":
            chash = rest
        elif key == "precision":
            precision = rest
        elif key == "prefix":
            prefix = rest
        elif key == "file":
            sha, _, name = rest.partition(" ")
            files[name] = sha
    return Manifest(ihash, inputs, chash, files, precision, prefix)


def read_manifest(out_dir: Path) -> Manifest | None:
    """The MANIFEST of a folder; None when it has none."""
    path = Path(out_dir) / MANIFEST
    if not path.is_file():
        return None
    return parse_manifest(path.read_text(encoding="utf-8"))


@dataclass
class Result:
    """What a generation or a check found."""

    out_dir: Path
    content_hash: str
    files: list[str]
    written: bool
    differing: list[str] = field(default_factory=list)
    inputs_differ: list[str] = field(default_factory=list)  # in words
    changed: list[str] = field(default_factory=list)  # not the recorded bytes, or missing
    comparison: Any = None  # the `compare.Comparison` of ``--check --regenerate``

    def as_dict(self) -> dict[str, Any]:
        """For ``--json``."""
        out = {
            "out": str(self.out_dir),
            "content_hash": self.content_hash,
            "files": self.files,
            "written": self.written,
            "up_to_date": not self.written and not self.differing,
            "differing": self.differing,
            "inputs_differ": self.inputs_differ,
            "changed": self.changed,
        }
        if self.comparison is not None:
            out["comparison"] = self.comparison.as_dict()
        return out


def _inputs_differ(recorded: Manifest, parts: dict[str, str]) -> list[str]:
    """Which recorded inputs differ from these, in words."""
    if recorded.input_hash is None:
        return ["none recorded (a MANIFEST of an older cabledamp)"]
    if recorded.input_hash == input_hash(parts):
        return []
    out, sources = [], []
    for key in sorted({*parts, *recorded.inputs}):
        value, was = parts.get(key), recorded.inputs.get(key)
        if was == value:
            continue
        kind, _, name = key.partition(" ")
        if kind == "version":
            out.append(f"{name} {value} here, {was or 'none'} in the MANIFEST")
        elif kind == "source":
            sources.append(name)
        elif key in parts:
            out.append(_PART_NAMES.get(key, key))
    if sources:
        more = f", and {len(sources) - 4} more" if len(sources) > 4 else ""
        out.append(f"the generator's sources ({', '.join(sources[:4])}{more})")
    return out or ["the input hash"]


def check_out_dir(out_dir: Path) -> None:
    """Refuse an output folder that is a file."""
    if out_dir.exists() and not out_dir.is_dir():
        raise InputError(str(out_dir), None, "is a file; give a folder for the generated code")


def check_folder(out_dir: Path, options: Options, parameters: str | None = None) -> Result:
    """Compare a folder with its MANIFEST: the input hash of these inputs, every file's sha256.

    ``parameters`` is the parameters.toml text of the set to check against (`parameters_text`);
    None: the folder's own parameters.toml.  ``differing`` lists the files whose bytes are not
    the recorded ones (or are missing), and the MANIFEST when the inputs differ.
    """
    out_dir = Path(out_dir)
    check_out_dir(out_dir)
    recorded = read_manifest(out_dir)
    if recorded is None:
        return Result(out_dir, "", [], False, [MANIFEST], changed=[MANIFEST])
    changed = []
    for name, sha in sorted(recorded.files.items()):
        path = out_dir / name
        if not path.is_file() or _sha(path.read_bytes()) != sha:
            changed.append(name)
    own = out_dir / PARAMETERS
    if parameters is not None:
        raw = parameters.encode("utf-8")
    elif own.is_file():
        raw = own.read_bytes()
    else:
        raw = b""
    inputs_differ = _inputs_differ(recorded, input_parts(raw, options))
    differing = sorted([*changed, *([MANIFEST] if inputs_differ else [])])
    files = sorted([*recorded.files, MANIFEST])
    chash = recorded.content_hash or ""
    return Result(out_dir, chash, files, False, differing, inputs_differ, changed)


def folder_inputs(out_dir: Path) -> tuple[Path | None, int | None]:
    """The parameter file and RK4 sub-steps a generated folder was made from (None: unknown)."""
    out_dir = Path(out_dir)
    own = out_dir / PARAMETERS
    substeps = None
    try:
        m = re.search(r"\(RK4, (\d+) sub-steps", (out_dir / "README.md").read_text("utf-8"))
        substeps = int(m.group(1)) if m else None
    except (OSError, UnicodeDecodeError):
        pass
    return (own if own.is_file() else None), substeps


def folder_prefix(out_dir: Path) -> str | None:
    """The C prefix a generated folder's MANIFEST records (None: none recorded)."""
    recorded = read_manifest(out_dir)
    return recorded.prefix if recorded is not None else None


def folder_precision(out_dir: Path) -> str | None:
    """The precision a generated folder's MANIFEST records (None: none recorded)."""
    recorded = read_manifest(out_dir)
    return recorded.precision if recorded is not None else None
