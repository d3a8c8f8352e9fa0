"""A complete, checked parameter set: the file's schema, the named effects, Eq. (4)'s geometry."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from cabledamp.core.params import Params, check_table, read_table
from cabledamp.derivation.effects import active_effects
from cabledamp.derivation.geometry import check_reachable


def validate(table: dict[str, Any], source: str = "<parameters>") -> Params:
    """Check a parsed table: keys and values, each effect's keys complete, cables reach the tip."""
    out = check_table(table, source)
    active_effects(out, source)
    check_reachable(out, source)
    return out


def load_params(path: str | Path | None = None) -> Params:
    """Read and validate a parameter file; ``None`` gives the bundled defaults."""
    table, source = read_table(path)
    return validate(table, source)
