"""Measurement records (the record format: CSV with a header row, uniform sampling, SI units).

Columns: t [s], i1, i2 [A], phi1, phi2 [rad], x [m], x_n [m], w [N] (optional, zero when
absent); extra columns are ignored.  A free-decay record holds t and a.
"""

from __future__ import annotations

import csv
import io
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from cabledamp.core.errors import InputError

RECORD_COLUMNS: tuple[str, ...] = ("t", "i1", "i2", "phi1", "phi2", "x", "x_n", "w")
OPTIONAL_COLUMNS: dict[str, float] = {"w": 0.0}
DECAY_COLUMNS: tuple[str, ...] = ("t", "a")
MIN_SAMPLES = 200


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


def read_record(
    path: str | Path,
    required: tuple[str, ...] = RECORD_COLUMNS,
    min_samples: int = MIN_SAMPLES,
) -> Record:
    """Read and validate a CSV record (raises InputError naming the file and the column)."""
    source = str(path)
    try:
        text = Path(path).read_text(encoding="utf-8")
    except OSError as exc:
        raise InputError(source, None, f"cannot read the record ({exc.strerror}); check the path")
    reader = csv.reader(io.StringIO(text))
    try:
        header = [h.strip() for h in next(reader)]
    except StopIteration:
        raise InputError(source, None, "the file is empty; a record needs a header row and samples")
    rows = [row for row in reader if row and any(cell.strip() for cell in row)]
    for name in required:
        if name not in header and name not in OPTIONAL_COLUMNS:
            raise InputError(
                source, name, f"missing column; the record needs {', '.join(required)}"
            )
    if len(rows) < min_samples:
        raise InputError(
            source, "t", f"record too short ({len(rows)} samples); record at least {min_samples}"
        )
    cols: dict[str, np.ndarray] = {}
    for name in required:
        if name not in header:
            cols[name] = np.full(len(rows), OPTIONAL_COLUMNS[name])
            continue
        j = header.index(name)
        values = np.empty(len(rows))
        for n, row in enumerate(rows):
            try:
                values[n] = float(row[j])
            except (ValueError, IndexError):
                cell = row[j] if j < len(row) else ""
                raise InputError(
                    source, name, f"row {n + 2}: {cell!r} is not a number; fix or drop the row"
                )
        bad = ~np.isfinite(values)
        if bad.any():
            n = int(np.argmax(bad))
            raise InputError(
                source, name, f"row {n + 2} holds a NaN or infinite sample; fix or drop the row"
            )
        cols[name] = values
    dt = np.diff(cols["t"])
    if np.any(dt <= 0):
        raise InputError(source, "t", "time stamps must increase strictly; sort the record")
    if np.max(np.abs(dt - dt.mean())) > 1e-3 * dt.mean() + 1e-9:
        raise InputError(
            source, "t", "sampling is not uniform; resample the record to a constant rate"
        )
    return Record(source, cols)


def write_record(path: str | Path, columns: dict[str, np.ndarray], digits: int = 10) -> None:
    """Write a record as CSV atomically (columns in the given order)."""
    names = list(columns)
    data = np.column_stack([np.asarray(columns[n], float) for n in names])
    buf = io.StringIO()
    buf.write(",".join(names) + "\n")
    np.savetxt(buf, data, delimiter=",", fmt=f"%.{digits}g")
    target = Path(path)
    target.parent.mkdir(parents=True, exist_ok=True)
    tmp = target.with_name(f".{target.name}.tmp")
    tmp.write_text(buf.getvalue(), encoding="utf-8")
    tmp.replace(target)
