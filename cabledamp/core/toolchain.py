"""The system C compiler every module that compiles C uses: one lookup, one order.

``$CC`` when it is set (a name on the PATH or a path), else the first of ``cc``, ``gcc``,
``clang`` found on the PATH.  A ``$CC`` that is set but not found gives None: the user asked
for that compiler, so no other one is tried in its place.
"""

from __future__ import annotations

import os
import shutil

FALLBACK_COMPILERS: tuple[str, ...] = ("cc", "gcc", "clang")


def find_compiler() -> str | None:
    """The full path of the C compiler to use (``$CC``, else cc, gcc, clang), or None."""
    wanted = os.environ.get("CC", "").strip()
    names = [wanted] if wanted else list(FALLBACK_COMPILERS)
    for name in names:
        found = shutil.which(name)
        if found:
            return found
    return None


def no_compiler_message() -> str:
    """What to do when `find_compiler` finds none, in one sentence."""
    wanted = os.environ.get("CC", "").strip()
    if wanted:
        return f"the C compiler CC={wanted} is not on the PATH (unset CC or fix it)"
    return "no C compiler on the PATH (set CC, or install cc, gcc or clang)"
