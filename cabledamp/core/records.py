"""Measurement records (the record format: CSV with a header row, uniform sampling, SI units).

Columns: t [s], i1, i2 [A], phi1, phi2 [rad], x [m], x_n [m], w [N] (optional, zero when
absent), in any order; extra columns are ignored.  A free-decay record holds t and a.  The tools
write the unit into the header (``t [s],i1 [A],...``) and read it back.
"""

from __future__ import annotations

import csv
import io
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from cabledamp.core.errors import InputError
from cabledamp.core.fileio import write_atomic

RECORD_COLUMNS: tuple[str, ...] = ("t", "i1", "i2", "phi1", "phi2", "x", "x_n", "w")
OPTIONAL_COLUMNS: dict[str, float] = {"w": 0.0}
DECAY_COLUMNS: tuple[str, ...] = ("t", "a")
MIN_SAMPLES = 200

# SI unit of each column (written into the header, "t [s]"); "a" is in any unit
UNITS: dict[str, str] = {
    "t": "s",
    "i1": "A",
    "i2": "A",
    "phi1": "rad",
    "phi2": "rad",
    "x": "m",
    "x_n": "m",
    "w": "N",
    "a": "V",
}
# units a header may name instead, with their factor to the SI unit
UNIT_FACTORS: dict[str, dict[str, float]] = {
    "s": {"s": 1.0, "ms": 1e-3},
    "A": {"A": 1.0, "mA": 1e-3},
    "rad": {"rad": 1.0, "deg": np.pi / 180.0, "°": np.pi / 180.0},
    "m": {"m": 1.0, "mm": 1e-3, "cm": 1e-2, "um": 1e-6, "µm": 1e-6, "μm": 1e-6},
    "N": {"N": 1.0, "kN": 1e3},
}
SEPARATORS: tuple[str, ...] = (",", ";", "\t")
_HEADER_CELL = re.compile(
    r"^\s*(?P<name>[^\[\]()]*?)\s*(\[(?P<unit>[^\]]*)\]|\((?P<unit2>[^)]*)\))?\s*$"
)


@dataclass(frozen=True)
class Record:
    """A validated record: the time grid and one array per column."""

    source: str
    columns: dict[str, np.ndarray]

    @property
    def t(self) -> np.ndarray:
        return self.columns["t"]

    @property
    def fs(self) -> float:
        """Sampling rate read from t."""
        return 1.0 / float(self.t[1] - self.t[0])

    def __getitem__(self, name: str) -> np.ndarray:
        return self.columns[name]

    def __len__(self) -> int:
        return len(self.t)

    def slice(self, start: int, stop: int) -> Record:
        """Samples start:stop as a record of its own."""
        return Record(self.source, {k: v[start:stop] for k, v in self.columns.items()})


def _text(path: str | Path, source: str) -> str:
    try:
        data = Path(path).read_bytes()
    except OSError as exc:
        raise InputError(source, None, f"cannot read the record ({exc.strerror}); check the path")
    try:
        return data.decode("utf-8-sig")  # a byte-order mark (Excel's "CSV UTF-8") is dropped
    except UnicodeDecodeError as exc:
        raise InputError(
            source, None, f"not UTF-8 text (byte {exc.start}); save the record as UTF-8 CSV"
        )


def _separator(line: str) -> str:
    """The separator of the header line: the most frequent of `,`, `;`, tab."""
    counts = {sep: line.count(sep) for sep in SEPARATORS}
    return max(SEPARATORS, key=lambda sep: counts[sep])


def parse_header(cells: list[str], source: str) -> tuple[list[str], list[str | None]]:
    """Column names and units of a header row (``t [s]`` gives ``t`` and ``s``)."""
    names: list[str] = []
    units: list[str | None] = []
    for cell in cells:
        m = _HEADER_CELL.match(cell)
        if m is None:
            names.append(cell.strip())
            units.append(None)
            continue
        names.append(m["name"])
        unit = m["unit"] if m["unit"] is not None else m["unit2"]
        units.append(unit.strip() if unit is not None else None)
    return names, units


def _factor(source: str, name: str, unit: str | None) -> float:
    si = UNITS.get(name)
    if unit is None or si is None or name == "a" or unit in ("", "-"):
        return 1.0
    table = UNIT_FACTORS.get(si, {si: 1.0})
    if unit not in table:
        known = ", ".join(table)
        raise InputError(
            source, name, f"unit [{unit}] is not one the record format reads ({known})"
        )
    return table[unit]


def _number(cell: str, decimal_comma: bool) -> float:
    text = cell.strip()
    if decimal_comma:
        text = text.replace(",", ".")
    return float(text)


def read_record(
    path: str | Path,
    required: tuple[str, ...] = RECORD_COLUMNS,
    min_samples: int = MIN_SAMPLES,
) -> Record:
    """Read and validate a CSV record (raises InputError naming the file and the column).

    Read as measurement software writes them: a UTF-8 byte-order mark, ``#`` comment lines,
    ``,`` ``;`` or tab as separator (with ``;`` or tab, a decimal comma), a unit in brackets after a
    column name (``t [s]`` or ``t (s)``; ms, mA, deg, mm, kN are converted to SI), columns in
    any order.
    """
    source = str(path)
    lines = [ln for ln in _text(path, source).splitlines() if not ln.lstrip().startswith("#")]
    lines = [ln for ln in lines if ln.strip()]
    if not lines:
        raise InputError(source, None, "the file is empty; a record needs a header row and samples")
    sep = _separator(lines[0])
    reader = csv.reader(io.StringIO("\n".join(lines)), delimiter=sep)
    header, units = parse_header(next(reader), source)
    rows = [row for row in reader if row and any(cell.strip() for cell in row)]
    needed = [n for n in required if n not in OPTIONAL_COLUMNS]
    optional = [n for n in required if n in OPTIONAL_COLUMNS]
    missing = [n for n in needed if n not in header]
    if missing:
        found = ", ".join(h for h in header if h) or "nothing"
        opt = f" (optional: {', '.join(optional)})" if optional else ""
        raise InputError(
            source,
            missing[0],
            f"missing column{'s' if len(missing) > 1 else ''} {', '.join(missing)}; the record "
            f"needs {', '.join(needed)}{opt}; the header has {found}",
        )
    if len(rows) < min_samples:
        raise InputError(
            source, "t", f"record too short ({len(rows)} samples); record at least {min_samples}"
        )
    decimal_comma = sep != ","  # ";" or tab: a decimal comma is read as well
    cols: dict[str, np.ndarray] = {}
    for name in required:
        if name not in header:
            cols[name] = np.full(len(rows), OPTIONAL_COLUMNS[name])
            continue
        j = header.index(name)
        factor = _factor(source, name, units[j])
        values = np.empty(len(rows))
        for n, row in enumerate(rows):
            try:
                values[n] = _number(row[j], decimal_comma)
            except (ValueError, IndexError):
                cell = row[j] if j < len(row) else ""
                raise InputError(
                    source, name, f"data row {n + 1}: {cell!r} is not a number; fix or drop the row"
                )
        bad = ~np.isfinite(values)
        if bad.any():
            n = int(np.argmax(bad))
            raise InputError(
                source,
                name,
                f"data row {n + 1} holds a NaN or infinite sample; fix or drop the row",
            )
        cols[name] = values * factor
    dt = np.diff(cols["t"])
    if np.any(dt <= 0):
        raise InputError(source, "t", "time stamps must increase strictly; sort the record")
    if np.max(np.abs(dt - dt.mean())) > 1e-3 * dt.mean() + 1e-9:
        raise InputError(
            source, "t", "sampling is not uniform; resample the record to a constant rate"
        )
    return Record(source, cols)


def header_cell(name: str) -> str:
    """``t [s]``: a column name with its unit, as the tools write records."""
    unit = UNITS.get(name)
    return f"{name} [{unit}]" if unit else name


def write_record(path: str | Path, columns: dict[str, np.ndarray], digits: int = 10) -> None:
    """Write a record as CSV atomically (columns in the given order)."""
    names = list(columns)
    data = np.column_stack([np.asarray(columns[n], float) for n in names])
    buf = io.StringIO()
    buf.write(",".join(header_cell(n) for n in names) + "\n")
    np.savetxt(buf, data, delimiter=",", fmt=f"%.{digits}g")
    write_atomic(path, buf.getvalue())
