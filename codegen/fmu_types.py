"""The FMU's variable and ModelStructure entries, shared by the spec and its structure."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass
class Variable:
    """One FMI ScalarVariable (type Real unless ``type`` says Integer or Boolean)."""

    name: str
    vr: int
    causality: str
    variability: str
    initial: str | None
    start: float | None
    unit: str | None
    description: str
    kind: int
    derivative: int | None = None  # ScalarVariable index of the state (for der(...))
    nominal: float | None = None
    type: str = "Real"  # Real, Integer or Boolean

    @property
    def index(self) -> int:
        """ScalarVariable index (1-based)."""
        return self.vr + 1

    @property
    def start_c(self) -> str:
        """Start value as a C literal (0.0 for calculated variables)."""
        return repr(float(self.start)) if self.start is not None else "0.0"

    @property
    def start_xml(self) -> str | None:
        """Start value as the modelDescription writes it (None: no start attribute)."""
        if self.start is None:
            return None
        if self.type == "Boolean":
            return "true" if self.start else "false"
        if self.type == "Integer":
            return str(int(self.start))
        return repr(float(self.start))


@dataclass(frozen=True)
class Unknown:
    """A ModelStructure entry: variable index and the indices of the knowns it depends on."""

    index: int
    deps: tuple[int, ...]
