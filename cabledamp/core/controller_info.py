"""What the embedded controller's design hands to code generation, export and reports.

`StateLayout` names the controller's internal state and its blocks, so that no stage addresses
the state by offset; `Recovery` is the return to feedback after a sensor fault; `ControllerInfo`
is the design data the reports and the generated files state (JSON through `fileio.to_plain`).
The design itself is `cabledamp.control.embedded`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

# blocks of the internal state after the estimate and the commands on their way
CART_STATES: tuple[str, ...] = ("x_prev",)  # the cart's last position (velocity difference)
FAULT_STATES: tuple[str, ...] = ("phi1_prev", "phi2_prev", "xn_at_phi1", "xn_at_phi2", "n_consec")
COUNT_STATES: tuple[str, ...] = ("n_faults", "n_stuck")
START_STATES: tuple[str, ...] = ("x_n_ref", "phi1_ref", "phi2_ref", "started")
# the states that count: whole numbers, exact in float; the generated C keeps the first three
# as int32_t fields of its controller struct (and the fault count of flagged samples besides)
INTEGER_STATES: tuple[str, ...] = ("n_consec", "started", "recover", "n_faults")
COUNTER_FIELDS: tuple[str, ...] = INTEGER_STATES[:3]
FAULT_COUNT_CAP = 2**24  # n_faults stops here: every count below is exact in float
SUPERVISION_STATES: tuple[str, ...] = (
    "x_n_prev",
    "phi1_at_xn",
    "phi2_at_xn",
    "same1",
    "same2",
    "same_x_n",
    "recover",
)


@dataclass(frozen=True)
class StateLayout:
    """The internal state s of the embedded controller, by name.

    s = [zhat (the plant-state estimate), what (tip force), the commands on their way
    u_{k-1} .. u_{k-n_delay} (two each), x_prev, the fault states (the encoder readings at
    their last change, the tip estimate then, consecutive faults), the fault count, the
    samples with an encoder left out as stuck, the start-up references and started, the
    tracker supervision (its reading at its last change, the encoder readings then, the
    samples each reading has stayed unchanged, the feedback's recovery)].  The counters
    ``n_consec``, ``started``, ``recover`` and ``n_faults`` (`INTEGER_STATES`) only ever hold
    whole numbers small enough to be exact in float (`FAULT_COUNT_CAP`); the generated C
    keeps the first three as int32_t fields beside the real-valued state.  Only the
    estimate, the commands on their way and x_prev take part in the linear loop (`linear`).
    """

    plant_states: tuple[str, ...]
    n_delay: int

    @property
    def names(self) -> tuple[str, ...]:
        """Every state's name, in order."""
        return (
            tuple(f"zhat_{q}" for q in self.plant_states)
            + ("what",)
            + tuple(f"u_way{j + 1}_{i + 1}" for j in range(self.n_delay) for i in range(2))
            + CART_STATES
            + FAULT_STATES
            + COUNT_STATES
            + START_STATES
            + SUPERVISION_STATES
        )

    @property
    def n_estimate(self) -> int:
        """States of the observer's estimate [zhat, what]."""
        return len(self.plant_states) + 1

    @property
    def estimate(self) -> slice:
        """The observer's estimate [zhat, what]."""
        return slice(0, self.n_estimate)

    @property
    def way(self) -> slice:
        """The commands on their way (deviations from the preload)."""
        return slice(self.n_estimate, self.n_estimate + 2 * self.n_delay)

    @property
    def linear(self) -> slice:
        """The states of the linear loop: estimate, commands on their way, x_prev."""
        return slice(0, self.index(CART_STATES[-1]) + 1)

    def index(self, name: str) -> int:
        """Position of a named state."""
        return self.names.index(name)

    def take(self, values: Any, names: tuple[str, ...]) -> tuple[Any, ...]:
        """The entries of a state-sized sequence at the named states."""
        return tuple(values[self.index(q)] for q in names)


@dataclass(frozen=True)
class Recovery:
    """The feedback's return after a fault, in samples: held at the preload, then ramped in.

    The state ``recover`` is a whole number of 1/``unit`` samples, so that it counts exactly
    in float too: up by ``unit`` per valid sample to `cap` (``ramp`` samples: full feedback)
    and down by ``drop_units`` per faulty sample to `floor` (``-hold`` samples); the
    feedback's share is recover / cap, clipped to [0, 1].  The hold lets the observer's error
    decay before it is fed back: the Kalman filter's slowest modes are real poles near z = -1
    (the sampled plant's zeros that the large current-error noise recovers the LQR loop
    through), so a large innovation on the first valid sample after an outage rings at half
    the sample rate.
    """

    hold: int  # samples at the preload after a long outage
    ramp: int  # samples over which the feedback returns
    drop_units: int  # fall of ``recover`` per faulty sample, in 1/unit samples
    unit: int = 1  # counts of ``recover`` per sample

    @property
    def cap(self) -> int:
        """``recover`` in normal operation (full feedback)."""
        return self.ramp * self.unit

    @property
    def floor(self) -> int:
        """The lowest ``recover``: the whole hold ahead."""
        return -self.hold * self.unit

    @property
    def drop(self) -> float:
        """Fall of ``recover`` per faulty sample, in samples."""
        return self.drop_units / self.unit

    @property
    def single_fault_share(self) -> float:
        """The feedback's share on the valid sample after a single faulty one."""
        return 1.0 - self.drop_units / self.cap


@dataclass(frozen=True, eq=False)
class ControllerInfo:
    """The embedded controller's design data: what reports, export and generated files state."""

    design: str  # one of the embedded designs ("lqg", "experiment", "K_place2")
    design_f_hz: tuple[float, ...] | None  # placed poles [Hz] (pole-placement designs)
    design_zeta: float | None
    Ts: float  # sample time [s]
    n_delay: int  # samples of I/O delay designed for
    lag: bool  # the design plant has the current-loop lag
    F_pre: float  # cable preload [N]
    u_pre: list[float]  # preload currents [A], the output at rest and on a fault
    x_op: list[float]  # plant state at the operating point
    y_op: list[float]  # measurement [x_n, phi1, phi2, x] at the operating point
    i_max: float  # drive current limit [A]
    F_min: float  # cable tension floor [N]
    i1_floor: float  # lowest current of drive 1 [A] (tension floor)
    i2_ceiling: float  # highest current of drive 2 [A] (tension floor; drive 2 pulls negative)
    K_d: np.ndarray  # feedback on [plant states, commands on their way]
    K_c: np.ndarray | None  # the continuous design's gain (pole-placement designs)
    weights: dict[str, float] | None  # LQR weights ("lqg")
    feedback_method: str  # how the feedback was obtained, in words
    poles_z: np.ndarray  # closed-loop poles of the design model
    poles_s_wanted: np.ndarray | None  # the continuous poles asked for (pole placement)
    feedback_modes: list[dict[str, float]]  # continuous equivalents: f_hz, zeta
    observer: str  # the observer, in words
    noise: dict[str, float]  # the Kalman filter's noise model
    observer_poles_z: np.ndarray
    observer_modes: list[dict[str, float]]
    states: tuple[str, ...]  # the design plant's states
    traps: tuple[Any, ...]  # pole-placement traps found (pole placement)
    layout: StateLayout  # the internal state
    s_op: list[float]  # the internal state running at the operating point
    y_names: tuple[str, ...]  # the measurement's names
    fault_limits: dict[str, float]  # thresholds of the fault tests
    fault_bits: dict[str, int]  # the fault flag's bits
    recovery: Recovery  # the return to feedback after a fault
    phi_gate: tuple[float, float]  # encoder jump gates [rad] (x_n_gate / r_i)
    sensors: str = ""  # the sensors designed for, in words
    # the linear loop's current noise at rest with those sensors: std and step std per drive [A]
    current_noise: dict[str, list[float]] | None = None
    reduction_db: list[float] | None = None  # linear loop at 5 Hz, the resonance, 15 Hz [dB]
    # the LQR family searched (lqg): rows {q_x, q_v, std_a, reduction_db}; the chosen in weights
    tradeoff: list[dict[str, object]] | None = None
    damping_margin_db: float | None = None  # reduction kept beyond the criteria (lqg)
    meets_criteria: bool | None = None  # the linear loop meets the criteria with the margin

    @property
    def s_names(self) -> tuple[str, ...]:
        """The internal state's names."""
        return self.layout.names
