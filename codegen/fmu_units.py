"""Units of the FMU's variables: the parameter file's unit strings as FMI 2.0 ``Unit`` elements.

A unit string is a product of the symbols kg, m, s, A, rad and N with integer exponents and at
most one ``/`` ('N m/A', 'kg m^2', 'N s/m').  `base_units` gives the SI base-unit exponents an
FMI ``BaseUnit`` carries; `per_second` the unit of a time derivative.
"""

from __future__ import annotations

# base-unit exponents of the unit symbols used by the parameter file and the states
_BASE: dict[str, dict[str, int]] = {
    "kg": {"kg": 1},
    "m": {"m": 1},
    "s": {"s": 1},
    "A": {"A": 1},
    "rad": {"rad": 1},
    "N": {"kg": 1, "m": 1, "s": -2},
}
_BASE_ORDER = ("kg", "m", "s", "A", "K", "mol", "cd", "rad")


def parse_unit(unit: str) -> dict[str, int]:
    """Symbol exponents of a unit string such as 'N m/A' or 'kg m^2' ({} = dimensionless)."""
    if unit in ("", "-", "1"):
        return {}
    parts = unit.split("/")
    if len(parts) > 2:
        raise ValueError(f"unit {unit!r}: at most one '/'")
    out: dict[str, int] = {}
    for sign, part in zip((1, -1), parts, strict=False):
        for token in part.split():
            name, _, expo = token.partition("^")
            if name not in _BASE:
                raise ValueError(f"unit {unit!r}: unknown symbol {name!r}")
            out[name] = out.get(name, 0) + sign * (int(expo) if expo else 1)
    return {k: v for k, v in out.items() if v != 0}


def format_unit(symbols: dict[str, int]) -> str:
    """A unit string from symbol exponents (numerator first, then one '/')."""

    def fmt(items: list[tuple[str, int]]) -> str:
        return " ".join(n if e == 1 else f"{n}^{e}" for n, e in items)

    num = [(n, e) for n, e in symbols.items() if e > 0]
    den = [(n, -e) for n, e in symbols.items() if e < 0]
    if not num and not den:
        return ""
    text = fmt(num) if num else "1"
    return f"{text}/{fmt(den)}" if den else text


def per_second(unit: str) -> str:
    """The unit of a time derivative: 'm' -> 'm/s', 'm/s' -> 'm/s^2', 'N m' -> 'N m/s'."""
    symbols = parse_unit(unit)
    symbols["s"] = symbols.get("s", 0) - 1
    symbols = {k: v for k, v in symbols.items() if v != 0}
    # keep the numerator order of the original, then s
    return format_unit(symbols) or "1/s"


def base_units(unit: str) -> list[tuple[str, int]]:
    """SI base-unit exponents of a unit string, in the order of FMI's BaseUnit attributes."""
    total: dict[str, int] = {}
    for name, expo in parse_unit(unit).items():
        for base, e in _BASE[name].items():
            total[base] = total.get(base, 0) + e * expo
    return [(b, total[b]) for b in _BASE_ORDER if total.get(b, 0) != 0]
