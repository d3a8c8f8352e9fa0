"""Two generated folders compared as skeleton and numbers.

LAPACK and BLAS round differently in the last bits on different CPUs, so a folder generated on
one machine is rarely byte-equal to one generated on another.  Each text file is split into its
*skeleton* (the text with every floating-point literal replaced by a placeholder) and its
*numbers*.  Two files are equivalent when their skeletons are equal line by line and every pair
of numbers agrees within ``|a - b| <= rtol * max(|a|, |b|) + atol * scale``, ``scale`` the
largest magnitude among the numbers of that line in either file (the floor for the rounding
residue of exact zeros beside numbers of order one).  Integer literals, version strings and
identifiers belong to the skeleton.  Of the MANIFEST only the input hash is compared (the file
hashes follow the numbers), and the design hash the controller header carries (the MANIFEST's
content hash) is masked for the same reason; a file that is not UTF-8 text is compared byte
for byte.
"""

from __future__ import annotations

import re
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

RTOL = 1e-9
ATOL = 1e-12  # times the largest magnitude of the line
MANIFEST = "MANIFEST"
SHOWN = 5  # differing numbers listed per file

# a decimal floating-point literal (a point or an exponent), with a sign that is not a binary
# minus, not part of an identifier or of a dotted version string; an optional C float suffix
FLOAT = re.compile(
    r"(?<![\w.])(?P<num>(?:(?<![\w.)\]])-)?(?:\d+\.\d*|\.\d+|\d+(?=[eE][-+]?\d))"
    r"(?:[eE][-+]?\d+)?)(?P<suffix>[fF]?)(?![\w.])"
)
PLACEHOLDER = "\x00"


@dataclass(frozen=True)
class NumberDifference:
    """A pair of numbers that disagree beyond the tolerance."""

    line: int  # 1-based
    index: int  # 1-based position of the number on its line
    reference: str
    candidate: str
    difference: float
    allowed: float

    @property
    def relative(self) -> float:
        """|a - b| / max(|a|, |b|)."""
        scale = max(abs(float(self.reference)), abs(float(self.candidate)))
        return self.difference / scale if scale else 0.0


@dataclass(frozen=True)
class FileDifference:
    """Why one file is not equivalent: missing, extra, structure, numbers, bytes, input hash."""

    name: str
    kind: str
    line: int | None = None
    reference: str = ""
    candidate: str = ""
    numbers: tuple[NumberDifference, ...] = ()

    def describe(self, labels: tuple[str, str]) -> list[str]:
        """The report's lines for this file."""
        a, b = labels
        if self.kind == "missing":
            return [f"{self.name}: missing in {b}"]
        if self.kind == "extra":
            return [f"{self.name}: missing in {a}"]
        if self.kind == "bytes":
            return [f"{self.name}: the bytes differ"]
        if self.kind == "input hash":
            return [f"{self.name}: input hash {self.reference} in {a}, {self.candidate} in {b}"]
        if self.kind == "structure":
            return [
                f"{self.name} line {self.line}: the text differs, not only in its numbers",
                f"  {a}: {self.reference}",
                f"  {b}: {self.candidate}",
            ]
        lines = [f"{self.name}: {len(self.numbers)} number(s) differ beyond the tolerance"]
        for d in self.numbers[:SHOWN]:
            lines.append(
                f"  line {d.line}, number {d.index}: {d.reference} in {a}, {d.candidate} in {b} "
                f"(difference {d.difference:.3g}, relative {d.relative:.3g}, "
                f"allowed {d.allowed:.3g})"
            )
        if len(self.numbers) > SHOWN:
            lines.append(f"  ... and {len(self.numbers) - SHOWN} more")
        return lines


@dataclass(frozen=True)
class Comparison:
    """The comparison of two folders, file by file."""

    files: tuple[str, ...]
    differences: tuple[FileDifference, ...]
    numbers: int  # pairs of numbers compared
    largest: float  # the largest difference within the tolerance, over its line's magnitude
    used: float  # the largest difference within the tolerance, over the allowed difference
    rtol: float = RTOL
    atol: float = ATOL
    labels: tuple[str, str] = ("reference", "candidate")

    @property
    def equivalent(self) -> bool:
        """Equal skeletons and numbers within the tolerance in every file."""
        return not self.differences

    @property
    def differing(self) -> list[str]:
        """The files that are not equivalent."""
        return sorted({d.name for d in self.differences})

    def report(self) -> str:
        """A readable account: the verdict, then which file, line and number differs by how much."""
        a, b = self.labels
        head = (
            f"{a} and {b}: {len(self.files)} files, {self.numbers} numbers compared "
            f"(rtol {self.rtol:g}, floor {self.atol:g} x the line's largest magnitude)"
        )
        if self.equivalent:
            return (
                f"{head}: equivalent; the largest difference is {self.largest:.3g} of its "
                f"line's largest magnitude ({self.used:.3g} of the tolerance)"
            )
        lines = [f"{head}: {len(self.differing)} file(s) differ"]
        for d in self.differences:
            lines += d.describe(self.labels)
        return "\n".join(lines)

    def as_dict(self) -> dict[str, Any]:
        """For ``--json``."""
        return {
            "equivalent": self.equivalent,
            "rtol": self.rtol,
            "atol": self.atol,
            "numbers": self.numbers,
            "largest": self.largest,
            "used": self.used,
            "differences": [
                {
                    "file": d.name,
                    "kind": d.kind,
                    "line": d.line,
                    "reference": d.reference,
                    "candidate": d.candidate,
                    "numbers": [
                        {
                            "line": n.line,
                            "index": n.index,
                            "reference": n.reference,
                            "candidate": n.candidate,
                            "difference": n.difference,
                            "allowed": n.allowed,
                        }
                        for n in d.numbers
                    ],
                }
                for d in self.differences
            ],
        }


# the design hash in the controller header is the MANIFEST's content hash: it follows the
# numbers, so it belongs to neither skeleton nor numbers
DESIGN_HASH = re.compile(r'(_DESIGN_HASH ")[0-9a-f]{64}(")')


def split_numbers(line: str) -> tuple[str, list[str]]:
    """(skeleton, the floating-point literals in order) of one line (a design hash masked)."""
    numbers: list[str] = []
    line = DESIGN_HASH.sub(r"\1<content hash>\2", line)

    def take(m: re.Match[str]) -> str:
        numbers.append(m.group("num"))
        return PLACEHOLDER + m.group("suffix")

    return FLOAT.sub(take, line), numbers


@dataclass
class _Tally:
    numbers: int = 0
    largest: float = 0.0
    used: float = 0.0
    found: list[NumberDifference] = field(default_factory=list)


def _compare_line(k: int, a: list[str], b: list[str], rtol: float, atol: float, t: _Tally) -> None:
    va, vb = [float(x) for x in a], [float(x) for x in b]
    scale = max(map(abs, va + vb), default=0.0)
    t.numbers += len(va)
    for i, (x, y) in enumerate(zip(va, vb, strict=True)):
        diff = abs(x - y)
        if diff == 0.0:
            continue
        allowed = rtol * max(abs(x), abs(y)) + atol * scale
        if diff > allowed:
            t.found.append(NumberDifference(k, i + 1, a[i], b[i], diff, allowed))
        else:
            t.largest = max(t.largest, diff / scale)
            t.used = max(t.used, diff / allowed)


def _short(text: str, limit: int = 160) -> str:
    text = text.strip()
    return text if len(text) <= limit else text[: limit - 3] + "..."


def compare_text(
    name: str, reference: str, candidate: str, rtol: float = RTOL, atol: float = ATOL
) -> tuple[FileDifference | None, _Tally]:
    """(the difference or None, the tally of the numbers) of two texts of one file."""
    la, lb = reference.splitlines(), candidate.splitlines()
    tally = _Tally()
    for k in range(max(len(la), len(lb))):
        a = la[k] if k < len(la) else "(end of file)"
        b = lb[k] if k < len(lb) else "(end of file)"
        (sa, na), (sb, nb) = split_numbers(a), split_numbers(b)
        if sa != sb or len(na) != len(nb):
            return FileDifference(name, "structure", k + 1, _short(a), _short(b)), _Tally()
        _compare_line(k + 1, na, nb, rtol, atol, tally)
    diff = FileDifference(name, "numbers", numbers=tuple(tally.found)) if tally.found else None
    return diff, tally


def _input_hash(data: bytes) -> str:
    m = re.search(rb"^input_hash (\S+)", data, re.M)
    return m.group(1).decode() if m else "(none)"


def _text(data: bytes) -> str | None:
    if b"\0" in data:
        return None
    try:
        return data.decode("utf-8").replace("\r\n", "\n")
    except UnicodeDecodeError:
        return None


def compare_files(
    reference: Mapping[str, bytes],
    candidate: Mapping[str, bytes],
    rtol: float = RTOL,
    atol: float = ATOL,
    labels: tuple[str, str] = ("reference", "candidate"),
) -> Comparison:
    """Compare two sets of files {name: bytes} as skeleton and numbers."""
    names = sorted({*reference, *candidate})
    differences: list[FileDifference] = []
    total = _Tally()
    for name in names:
        if name not in candidate:
            differences.append(FileDifference(name, "missing"))
            continue
        if name not in reference:
            differences.append(FileDifference(name, "extra"))
            continue
        a, b = reference[name], candidate[name]
        if name == MANIFEST:
            ha, hb = _input_hash(a), _input_hash(b)
            if ha != hb or ha == "(none)":
                differences.append(FileDifference(name, "input hash", None, ha, hb))
            continue
        ta, tb = _text(a), _text(b)
        if ta is None or tb is None:
            if a != b:
                differences.append(FileDifference(name, "bytes"))
            continue
        diff, tally = compare_text(name, ta, tb, rtol, atol)
        total.numbers += tally.numbers
        total.largest = max(total.largest, tally.largest)
        total.used = max(total.used, tally.used)
        if diff is not None:
            differences.append(diff)
    return Comparison(
        tuple(names),
        tuple(differences),
        total.numbers,
        total.largest,
        total.used,
        rtol,
        atol,
        labels,
    )


def read_folder(folder: Path, names: Iterable[str] | None = None) -> dict[str, bytes]:
    """{name: bytes} of the named files of a folder (default: every file in it), those present."""
    folder = Path(folder)
    if names is None:
        names = sorted(p.name for p in folder.iterdir() if p.is_file()) if folder.is_dir() else []
    return {n: (folder / n).read_bytes() for n in names if (folder / n).is_file()}


def compare_folders(
    reference: Path,
    candidate: Path,
    names: Sequence[str] | None = None,
    rtol: float = RTOL,
    atol: float = ATOL,
    labels: tuple[str, str] | None = None,
) -> Comparison:
    """Compare the files of two folders (``names``, default: every file of either)."""
    if names is None:
        names = sorted({*read_folder(reference), *read_folder(candidate)})
    return compare_files(
        read_folder(reference, names),
        read_folder(candidate, names),
        rtol,
        atol,
        labels or (str(reference), str(candidate)),
    )
