"""The paper's stated numbers as claims, each set beside its reproduced value.

Each provider module in `PROVIDERS` exposes ``claims(params) -> list[Claim]``; ``cabledamp
reproduce`` collects them all.
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass

from cabledamp.core.params import Params

PROVIDERS: tuple[str, ...] = (
    "cabledamp.reports.claims.beam",
    "cabledamp.reports.claims.modes",
    "cabledamp.reports.claims.control",
)


@dataclass(frozen=True)
class Claim:
    """One stated number: where the paper states it, its value, and the reproduced value."""

    where: str
    quantity: str
    paper: float
    reproduced: float
    unit: str = ""
    digits: int | None = None  # printed significant digits: match when rounding agrees
    rel_tol: float = 0.0  # else: match within this relative tolerance
    note: str = ""

    @property
    def status(self) -> str:
        """'match' or 'mismatch' at the printed precision (or the stated tolerance)."""
        if self.digits is not None:
            return "match" if _round_sig(self.reproduced, self.digits) == self.paper else "mismatch"
        scale = max(abs(self.paper), 1e-300)
        return "match" if abs(self.reproduced - self.paper) <= self.rel_tol * scale else "mismatch"

    def as_dict(self) -> dict[str, object]:
        """JSON form."""
        return {
            "where": self.where,
            "quantity": self.quantity,
            "paper": self.paper,
            "reproduced": self.reproduced,
            "unit": self.unit,
            "status": self.status,
            "note": self.note,
        }


def _round_sig(value: float, digits: int) -> float:
    from math import floor, log10

    if value == 0:
        return 0.0
    return round(value, digits - 1 - int(floor(log10(abs(value)))))


def all_claims(params: Params) -> list[Claim]:
    """Every provider's claims, in provider order."""
    out: list[Claim] = []
    for name in PROVIDERS:
        out += importlib.import_module(name).claims(params)
    return out
