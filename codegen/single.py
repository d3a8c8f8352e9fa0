"""Single-precision C: the rewrites that turn CasADi's output into float code.

CasADi's CodeGenerator takes ``casadi_real`` as a type name but prints every constant as a
double literal (``2.9999999999999999e-01``) and calls the double libm functions (``fabs``,
``fmax``, ...) in its helpers.  `float_source` rewrites both, deterministically:

* every decimal floating constant outside comments, strings and character constants becomes
  the float literal of its value rounded to single precision, printed in the shortest form that
  reads back to that float (``0.3f``); integer constants, hexadecimal constants and constants
  that already carry a suffix are left alone;
* every call of a double libm function becomes the call of its float variant (``fabsf``).

`plant_real` renames ``casadi_real`` in a file that stays double (the plant model of a single
folder) to `PLANT_REAL`, so that its header can sit beside the float controller's.
"""

from __future__ import annotations

import re

import numpy as np

PLANT_REAL = "cabledamp_plant_real"

# the libm functions CasADi's output may call, each with a float variant (C99 7.12)
LIBM: tuple[str, ...] = (
    "fabs",
    "fmax",
    "fmin",
    "sqrt",
    "sin",
    "cos",
    "tan",
    "asin",
    "acos",
    "atan",
    "atan2",
    "sinh",
    "cosh",
    "tanh",
    "asinh",
    "acosh",
    "atanh",
    "exp",
    "expm1",
    "log",
    "log1p",
    "log10",
    "pow",
    "floor",
    "ceil",
    "fmod",
    "remainder",
    "copysign",
    "erf",
    "erfc",
    "hypot",
    "cbrt",
)

# tokens of C source: comments, string and character constants, preprocessing numbers,
# identifiers; anything else one character at a time
_TOKEN = re.compile(
    r"""(?P<comment>/\*.*?\*/|//[^\n]*)
      | (?P<string>"(?:\\.|[^"\\\n])*"|'(?:\\.|[^'\\\n])*')
      | (?P<number>\.?[0-9](?:[eEpP][+-]|[0-9A-Za-z_.])*)
      | (?P<ident>[A-Za-z_][A-Za-z_0-9]*)
      | (?P<other>.)""",
    re.VERBOSE | re.DOTALL,
)
_DECIMAL_FLOAT = re.compile(r"(?:[0-9]*\.[0-9]*(?:[eE][+-]?[0-9]+)?|[0-9]+[eE][+-]?[0-9]+)")


def float_literal(text: str) -> str:
    """The float literal of a decimal floating constant's value rounded to single precision,
    in the shortest form that reads back to that float."""
    value = float(text)
    if not abs(value) <= float(np.finfo(np.float32).max):
        raise ValueError(f"the constant {text} does not fit single precision")
    single = np.float32(value)
    if (single == 0.0) != (value == 0.0):
        raise ValueError(f"the constant {text} does not fit single precision")
    out = str(single)
    if not any(ch in out for ch in ".e"):
        out += ".0"
    return out + "f"


def _rewrite(source: str, libm: bool) -> str:
    """One pass over the tokens: floating constants, or (``libm``) libm calls, rewritten."""
    out: list[str] = []
    tokens = list(_TOKEN.finditer(source))
    for i, m in enumerate(tokens):
        token, kind = m.group(0), m.lastgroup
        if not libm and kind == "number" and _DECIMAL_FLOAT.fullmatch(token):
            token = float_literal(token)
        elif libm and kind == "ident" and token in LIBM:
            after = next((t.group(0) for t in tokens[i + 1 :] if not t.group(0).isspace()), "")
            if after == "(":
                token += "f"
        out.append(token)
    return "".join(out)


def float_constants(source: str) -> str:
    """Every decimal floating constant of C source as a float literal (`float_literal`)."""
    return _rewrite(source, libm=False)


def float_libm(source: str) -> str:
    """Calls of double libm functions as calls of their float variants (``fabs`` -> ``fabsf``)."""
    return _rewrite(source, libm=True)


def float_source(source: str) -> str:
    """CasADi's C with ``casadi_real`` = float as float code: float literals, float libm."""
    return float_libm(float_constants(source))


def plant_real(source: str) -> str:
    """``casadi_real`` of a double file renamed `PLANT_REAL` (the macro and every use)."""
    return re.sub(r"\bcasadi_real\b", PLANT_REAL, source)
