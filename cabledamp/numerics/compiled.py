"""CasADi functions as machine code: generated C compiled once per machine and reused.

The fits of the discrepancy workflow step the same few functions (a model's RK4 step with its
sensitivities, `CHUNK` steps per call) hundreds of times per record; compiled they run two to
three times faster than in CasADi's virtual machine (`benchmarks/bench_diagnose.py
--simulation`).  The C source is CasADi's own code generator's; a shared
library is built with the system C compiler (`cabledamp.core.toolchain.find_compiler`: ``$CC``, else
``cc``, ``gcc`` or ``clang``) into a cache folder
(``$CABLEDAMP_CACHE``, else ``$XDG_CACHE_HOME/cabledamp`` or ``~/.cache/cabledamp``), named by
the hash of the source and the flags, so a changed model builds a new one and a cached one is
never stale.  Where no compiler works the function is used as it is: the results agree to
rounding either way.  ``CABLEDAMP_COMPILE=0`` turns compiling off.
"""

from __future__ import annotations

import functools
import hashlib
import os
import subprocess
import tempfile
from pathlib import Path

import casadi as ca

from cabledamp.core.toolchain import find_compiler

FLAGS = ("-O1", "-fPIC", "-shared")


def cache_folder() -> Path:
    """Where the compiled functions are kept."""
    if os.environ.get("CABLEDAMP_CACHE"):
        return Path(os.environ["CABLEDAMP_CACHE"])
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "cabledamp"


@functools.cache
def _compiler() -> str | None:
    return find_compiler()


def enabled() -> bool:
    """Compiling is on (not turned off, and a C compiler is found)."""
    return os.environ.get("CABLEDAMP_COMPILE", "1") != "0" and _compiler() is not None


def compiled(fn: ca.Function) -> ca.Function:
    """``fn`` loaded from a shared library built from its generated C (cached on disk), or
    ``fn`` itself where that cannot be done."""
    cc = _compiler()
    if not enabled() or cc is None:
        return fn
    gen = ca.CodeGenerator(f"{fn.name()}.c", {"with_header": False})
    gen.add(fn)
    source = gen.dump()
    key = hashlib.sha256((ca.__version__ + " ".join(FLAGS) + source).encode()).hexdigest()
    folder = cache_folder()
    library = folder / f"{fn.name()}_{key[:20]}.so"
    try:
        if not library.exists():
            folder.mkdir(parents=True, exist_ok=True)
            with tempfile.TemporaryDirectory(dir=folder) as tmp:
                c_file = Path(tmp) / "fn.c"
                c_file.write_text(source)
                built = Path(tmp) / "fn.so"
                subprocess.run(
                    [cc, *FLAGS, str(c_file), "-o", str(built), "-lm"],
                    check=True,
                    capture_output=True,
                )
                os.replace(built, library)
        return ca.external(fn.name(), str(library))
    except (OSError, subprocess.CalledProcessError, RuntimeError):
        return fn
