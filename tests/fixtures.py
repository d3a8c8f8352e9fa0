"""Shared test data: one stand unlike the paper's, the golden appendix verdicts, and the strict
JSON parser every ``--json`` file must pass.

    .venv/bin/python tests/fixtures.py   # rewrites tests/data/appendix_verdicts.json

`other_stand()` is the one "other stand" of the test files that import it: heavier and stiffer
beam, pulley radii that differ from each other and from the tip pulley's (so the wrap term of
Eq. (3) matters), drive pulleys at other heights and distances, stiffer and more damped cables,
unequal drives.  Controller settings (``Ts``, ``F_pre``, ...) are passed per test.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Any

from cabledamp.core.fileio import write_atomic
from cabledamp.core.params import Params
from cabledamp.derivation.parameters import load_params, validate

DATA = Path(__file__).resolve().parent / "data"
APPENDIX_GOLDEN = DATA / "appendix_verdicts.json"
VERDICT_SECTIONS = ("coefficients", "matrices", "equations")

OTHER_STAND: dict[str, float] = {
    "m": 1.3,
    "k": 7000.0,
    "b": 1.1,
    "k_L": 12000.0,
    "b_L": 90.0,
    "I_1": 6e-4,
    "b_M2": 0.02,
    "k_t2": 0.17,
    "r": 0.012,
    "r_1": 0.031,
    "r_2": 0.018,
    "y_n": 1.1,
    "y_1": 0.2,
    "y_2": 0.45,
    "dx_1": 0.7,
    "dx_2": 0.55,
}


def other_stand(**settings: float) -> Params:
    """The bundled parameter file with `OTHER_STAND` and ``settings`` in it, validated."""
    p = dict(load_params())
    p.update(OTHER_STAND)
    p.update(settings)
    return validate(p, "other stand")


def verdicts(result: dict[str, Any]) -> dict[str, dict[str, str]]:
    """{section: {item: status}} of a check-appendix result, for the 120 printed items."""
    return {s: {k: v["status"] for k, v in sorted(result[s].items())} for s in VERDICT_SECTIONS}


def load_golden() -> dict[str, dict[str, str]]:
    """The recorded verdicts of the paper's printed appendix (`APPENDIX_GOLDEN`)."""
    return json.loads(APPENDIX_GOLDEN.read_text(encoding="utf-8"))


def write_golden() -> Path:
    """Record the verdicts of `check` on the bundled parameters as the golden file."""
    from cabledamp.derivation.appendix_check import check

    table = verdicts(check(dict(load_params())).as_dict())
    write_atomic(APPENDIX_GOLDEN, json.dumps(table, indent=1, sort_keys=True) + "\n")
    return APPENDIX_GOLDEN


if __name__ == "__main__":
    print(write_golden())
    sys.exit(0)


def strict_json(text: str) -> Any:
    """``text`` parsed as RFC 8259 JSON: NaN, Infinity and -Infinity are refused."""

    def refuse(token: str) -> None:
        raise ValueError(f"non-standard JSON token {token}")

    return json.loads(text, parse_constant=refuse)
