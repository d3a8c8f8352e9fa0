"""A complete, checked parameter set: the file's schema, the named effects, Eq. (4)'s geometry."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

from cabledamp.core.params import (
    CONTROLLER_KEYS,
    PARAMETER_KEYS,
    Key,
    Params,
    check_table,
    read_table,
    render_documented_toml,
    render_toml,
)
from cabledamp.derivation.effects import EFFECT_PARAMETER_KEYS, active_effects
from cabledamp.derivation.geometry import check_reachable

# the keys a parameter file may hold besides the base keys: controller settings, effect keys
OPTIONAL_KEYS: tuple[Key, ...] = EFFECT_PARAMETER_KEYS + CONTROLLER_KEYS
ALL_KEYS: dict[str, Key] = {k.name: k for k in PARAMETER_KEYS + OPTIONAL_KEYS}


def validate(table: dict[str, Any], source: str = "<parameters>") -> Params:
    """Check a parsed table: keys and values, each effect's keys complete, cables reach the tip."""
    out = check_table(table, OPTIONAL_KEYS, source)
    active_effects(out, source)
    check_reachable(out, source)
    return out


def load_params(
    path: str | Path | None = None,
    overrides: Mapping[str, Any] | None = None,
    overrides_from: str = "",
) -> Params:
    """Read and validate a parameter file (``None``: the bundled defaults) with ``overrides``
    applied; errors name the source as "FILE with [OVERRIDES_FROM ]KEY, ..." (raises
    ``InputError``)."""
    table, source = read_table(path)
    if overrides:
        table = {**table, **overrides}
        by = f"{overrides_from} " if overrides_from else ""
        source = f"{source} with {by}{', '.join(overrides)}"
    return validate(table, source)


def to_toml(params: Params, header: str = "") -> str:
    """A parameter set as a commented TOML table (base keys first, in order)."""
    return render_toml(params, OPTIONAL_KEYS, header)


def documented_toml(params: Params, header: str = "") -> str:
    """Every key the tools read, with unit and meaning; the effect keys that are off commented."""
    return render_documented_toml(params, OPTIONAL_KEYS, header)
