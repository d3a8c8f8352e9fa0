"""C emission with CasADi's CodeGenerator, post-processed so the files can sit in any project.

`emit_c` writes ``<basename>.c`` and ``<basename>.h`` for a list of CasADi functions with the
options the generated C's documented interface fixes: headers on, ``casadi_real`` =
``double``, ``casadi_int`` as CasADi declares it, no export macros, no memory-object entry
points, no ``main``.

What CasADi 3.8.2 emits is not yet linkable beside other generated code: its internal helpers
(``casadi_sq``, ``casadi_fmax``, ``casadi_sign``, ...) are defined with external linkage under
the file's prefix, and the prefix defaults to the file's base name.  Two deterministic fixes:

* the CodeGenerator option ``prefix`` is set to ``cabledamp_<basename>``, so every symbol CasADi
  names through ``CASADI_PREFIX`` (helpers, sparsity constants, ``*_casadi_version``,
  ``*_casadi_int_size``, ``*_casadi_real_size``) starts with ``cabledamp_<basename>_``;
* every helper definition at file scope that is not already ``static`` is made ``static`` (a
  line-anchored rewrite of ``casadi_real casadi_xxx(...) {``), and the header gets an include
  guard.

The public symbols are then exactly the functions passed in (each must be named
``cabledamp_*``), their CasADi meta functions (``*_n_in``, ``*_sparsity_in``, ``*_work``, ...) and
the three configuration functions above.  CasADi's version is pinned (`CASADI_VERSION`) and
checked before anything is written: its version stamp is part of every file.
"""

from __future__ import annotations

import re
import tempfile
from pathlib import Path

import casadi as ca

from cabledamp.codegen.single import float_source
from cabledamp.codegen.sources import PRECISIONS
from cabledamp.core.fileio import write_atomic

CASADI_VERSION = "3.8.2"  # pinned in pyproject.toml; part of every generated file
PUBLIC_PREFIX = "cabledamp_"

# A file-scope definition of an internal helper that CasADi left with external linkage.
_HELPER_DEF = re.compile(
    r"^(?!static\b)((?:const\s+)?(?:casadi_real|casadi_int|int|void|double)\s*\*?\s*)"
    r"(casadi_\w+\s*\()",
    re.MULTILINE,
)


C_REAL = {"double": "double", "single": "float"}


def codegen_options(basename: str, precision: str = "double") -> dict[str, object]:
    """The CodeGenerator options used for a file ``<basename>.c``."""
    return {
        "with_header": True,
        "casadi_real": C_REAL[precision],
        "with_export": False,
        "with_mem": False,
        "main": False,
        "mex": False,
        "cpp": False,
        "verbose": True,
        "prefix": f"{PUBLIC_PREFIX}{basename}",
    }


def check_casadi_version() -> None:
    """Refuse to generate with any CasADi other than the pinned one."""
    if ca.__version__ != CASADI_VERSION:
        raise RuntimeError(
            f"cabledamp generates C with CasADi {CASADI_VERSION} exactly (its version stamp is "
            f"part of every generated file); found CasADi {ca.__version__}. "
            f"Install it with: pip install casadi=={CASADI_VERSION}"
        )


_STATIC_DEF = re.compile(
    r"^static\s+(?:const\s+)?(?:casadi_real|casadi_int|int|void|double)\s*\*?\s*(casadi_\w+)\s*\(",
    re.MULTILINE,
)


def _definition_span(source: str, start: int) -> tuple[int, int] | None:
    """[start, end) of the function definition beginning at ``start`` (None: a declaration)."""
    i = start
    depth_paren = 0
    while i < len(source):
        ch = source[i]
        if ch == "(":
            depth_paren += 1
        elif ch == ")":
            depth_paren -= 1
        elif ch == ";" and depth_paren == 0:
            return None
        elif ch == "{" and depth_paren == 0:
            break
        i += 1
    depth = 0
    while i < len(source):
        if source[i] == "{":
            depth += 1
        elif source[i] == "}":
            depth -= 1
            if depth == 0:
                end = i + 1
                while end < len(source) and source[end] == "\n":
                    end += 1
                return start, end
        i += 1
    raise RuntimeError("unbalanced braces in CasADi's output")


def _drop_unused_statics(source: str) -> str:
    """Remove static helper definitions nothing else in the file refers to (no unused warnings)."""
    changed = True
    while changed:
        changed = False
        for m in _STATIC_DEF.finditer(source):
            name = m.group(1)
            span = _definition_span(source, m.start())
            if span is None:
                continue
            rest = source[: span[0]] + source[span[1] :]
            uses = [
                u
                for u in re.finditer(rf"\b{name}\b", rest)
                if not rest[max(0, u.start() - 8) : u.start()].endswith("#define ")
            ]
            if not uses:
                source = rest
                changed = True
                break
    return source


def _make_helpers_static(source: str) -> str:
    return _drop_unused_statics(_HELPER_DEF.sub(r"static \1\2", source))


def _guard_header(header: str, basename: str, defines: dict[str, str]) -> str:
    guard = f"CABLEDAMP_{basename.upper()}_H"
    extra = "".join(f"#define {name} {value}\n" for name, value in defines.items())
    if extra:
        extra = "\n/* Added by cabledamp */\n" + extra
    return f"#ifndef {guard}\n#define {guard}\n{header}{extra}#endif /* {guard} */\n"


def emit_c(
    functions: list[ca.Function],
    basename: str,
    out_dir: Path,
    defines: dict[str, str] | None = None,
    precision: str = "double",
) -> list[Path]:
    """Write ``<basename>.c`` and ``<basename>.h`` for ``functions``; return the two paths.

    ``defines`` (name -> C text) become ``#define`` lines at the end of the header, in the given
    order (e.g. ``CABLEDAMP_TS``).  ``precision`` "single": ``casadi_real`` is ``float``, every
    constant a float literal and every libm call its float variant (`codegen.single`).
    Deterministic byte for byte (same functions -> same files), atomic per file.
    """
    if precision not in PRECISIONS:
        raise ValueError(f"precision {precision!r} must be one of {', '.join(PRECISIONS)}")
    defines = dict(defines or {})
    for name in defines:
        if not re.fullmatch(r"CABLEDAMP_[A-Z0-9_]+", name):
            raise ValueError(f"macro {name!r} must be named CABLEDAMP_*")
    check_casadi_version()
    if not re.fullmatch(r"[a-z][a-z0-9_]*", basename):
        raise ValueError(f"basename {basename!r} must be a lower-case C identifier")
    if not functions:
        raise ValueError("emit_c needs at least one function")
    names = [f.name() for f in functions]
    for name in names:
        if not name.startswith(PUBLIC_PREFIX):
            raise ValueError(f"function {name!r} must be named {PUBLIC_PREFIX}*")
    if len(set(names)) != len(names):
        raise ValueError(f"duplicate function names in {names}")
    out_dir = Path(out_dir)
    with tempfile.TemporaryDirectory(prefix="cabledamp-emit-") as tmp:
        cg = ca.CodeGenerator(f"{basename}.c", codegen_options(basename, precision))
        for f in functions:
            cg.add(f)
        cg.generate(str(Path(tmp)) + "/")
        c_text = (Path(tmp) / f"{basename}.c").read_text(encoding="utf-8")
        h_text = (Path(tmp) / f"{basename}.h").read_text(encoding="utf-8")
    if f"generated by CasADi {CASADI_VERSION}" not in c_text:
        raise RuntimeError(f"CasADi did not stamp {basename}.c with version {CASADI_VERSION}")
    c_text = _make_helpers_static(c_text)
    if precision == "single":
        c_text, h_text = float_source(c_text), float_source(h_text)
    h_text = _guard_header(h_text, basename, defines)
    paths = [out_dir / f"{basename}.c", out_dir / f"{basename}.h"]
    write_atomic(paths[0], c_text)
    write_atomic(paths[1], h_text)
    return paths
