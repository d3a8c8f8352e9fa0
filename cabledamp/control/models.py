"""Typed linear models: x' = A x + B u + E d (or x[k+1] = ... at dt > 0), y = C x.

Every model holds deviations from an operating point with its rows and columns named (states,
inputs, disturbances, outputs), so that a disturbance column is taken by its signal's name,
never by its position.  The torque-mode models of Eq. (35) have the disturbances
d = [x, xd, w] (cart position and velocity, tip force); the position-mode model of Eq. (31)
has [x, w].
"""

from __future__ import annotations

from dataclasses import dataclass, field

import control as ct
import numpy as np


@dataclass(frozen=True, eq=False)
class LinearModel:
    """A linear model with named signals; ``dt`` 0: continuous, else the sample time [s]."""

    A: np.ndarray
    B: np.ndarray  # the control inputs' columns
    E: np.ndarray  # the disturbances' columns
    C: np.ndarray
    states: tuple[str, ...]
    inputs: tuple[str, ...]
    disturbances: tuple[str, ...]
    outputs: tuple[str, ...]
    dt: float = field(default=0.0, kw_only=True)

    def __post_init__(self) -> None:
        n = len(self.states)
        shapes = {
            "A": (self.A.shape, (n, n)),
            "B": (self.B.shape, (n, len(self.inputs))),
            "E": (self.E.shape, (n, len(self.disturbances))),
            "C": (self.C.shape, (len(self.outputs), n)),
        }
        for name, (got, want) in shapes.items():
            if got != want:
                raise ValueError(f"{name} has shape {got}, the signal names ask for {want}")

    def disturbance(self, name: str) -> np.ndarray:
        """The column of E of one disturbance (a vector over the states)."""
        return self.E[:, self._index(name)]

    def disturbance_columns(self, *names: str) -> np.ndarray:
        """The columns of E of the named disturbances, in that order (states x len(names))."""
        return self.E[:, [self._index(q) for q in names]]

    @property
    def E_w(self) -> np.ndarray:
        """The tip force's column of E."""
        return self.disturbance("w")

    def statespace(self, with_disturbances: bool = False) -> ct.StateSpace:
        """The model as a python-control ``StateSpace`` with these signal names (D = 0)."""
        B = np.hstack([self.B, self.E]) if with_disturbances else self.B
        inputs = (*self.inputs, *self.disturbances) if with_disturbances else self.inputs
        return ct.ss(
            self.A,
            B,
            self.C,
            np.zeros((len(self.outputs), len(inputs))),
            self.dt,
            states=list(self.states),
            inputs=list(inputs),
            outputs=list(self.outputs),
        )

    def _index(self, name: str) -> int:
        if name not in self.disturbances:
            raise KeyError(f"no disturbance '{name}'; the model has {', '.join(self.disturbances)}")
        return self.disturbances.index(name)


@dataclass(frozen=True, eq=False)
class PositionModel(LinearModel):
    """Eq. (31) in physical coordinates, states [x_n, q] with q = xd_n - D_phi phi - D_x x.

    ``D_phi`` (1 x 2) and ``D_x`` are the cable damping's coefficients of phid and xd in the
    x_n row; ``torque`` is the torque-mode model (35) the row is taken from (its rotor rows
    give the currents the drives need to follow the commanded angles).
    """

    D_phi: np.ndarray
    D_x: float
    torque: LinearModel
