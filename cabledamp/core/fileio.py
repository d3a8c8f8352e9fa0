"""Output files: written atomically; JSON of plain Python values, standard (RFC 8259): a
non-finite number is written as null."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any


def write_atomic(path: str | Path, text: str) -> None:
    """Write a text file atomically (never leaves a half-written output)."""
    target = Path(path)
    target.parent.mkdir(parents=True, exist_ok=True)
    tmp = target.with_name(f".{target.name}.tmp")
    tmp.write_text(text, encoding="utf-8")
    tmp.replace(target)


def write_atomic_bytes(path: str | Path, data: bytes) -> None:
    """Write a binary file atomically (never leaves a half-written output)."""
    target = Path(path)
    target.parent.mkdir(parents=True, exist_ok=True)
    tmp = target.with_name(f".{target.name}.tmp")
    tmp.write_bytes(data)
    tmp.replace(target)


def to_plain(obj: Any) -> Any:
    """Numpy values, arrays, tuples and dataclasses as plain JSON-ready Python values; a
    non-finite float (NaN, +-inf; Python's or numpy's, also in an array) as None."""
    import dataclasses

    import numpy as np  # here, so that the command line starts without numpy

    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return to_plain(dataclasses.asdict(obj))
    if isinstance(obj, dict):
        return {str(k): to_plain(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [to_plain(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return to_plain(obj.tolist())
    if isinstance(obj, np.bool_):
        return bool(obj)
    if isinstance(obj, np.integer):
        return int(obj)
    if isinstance(obj, float | np.floating):
        value = float(obj)
        return value if math.isfinite(value) else None
    return obj


def json_text(obj: Any) -> str:
    """``obj`` as standard JSON text: `to_plain`, so non-finite numbers as null."""
    return json.dumps(to_plain(obj), indent=2, sort_keys=False, allow_nan=False) + "\n"


def write_json(path: str | Path | None, result: dict[str, Any]) -> None:
    """Write a result dict as standard JSON (atomically) when a path is given."""
    if path:
        write_atomic(path, json_text(result))
