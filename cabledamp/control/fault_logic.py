"""Step 6 of the embedded design: the fault tests and the return to feedback, as sympy.

A sample is a fault when a measurement is not finite or out of range, when an innovation
jumps beyond its gate, when an encoder is stuck, or when the tracker stopped updating
(`FAULT_LIMITS`).  Every test is a condition on plain expressions of y and s written so that
NaN makes it false (``|v| < bound``), and every choice a `Piecewise` with its conditions in
order and no negation (sympy would rewrite ``not (|v| < b)`` as ``|v| >= b``, false for NaN
too); CasADi's if_else carries them into the C.  After a fault the feedback returns through
`Recovery`: held at the preload while the observer's error decays, then ramped in.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import sympy as sp

from cabledamp.core.controller_info import Recovery

FAULT_LIMITS: dict[str, float] = {
    "x_n_range": 0.02,  # m, largest |x_n - x_n_op| taken as a valid tracker reading
    "phi_range": 3.0,  # rad, largest |phi_i - phi_i_op| taken as a valid encoder reading
    "x_range": 1.0,  # m, largest |x| taken as a valid cart position
    "x_n_gate": 3e-3,  # m, largest tracker innovation in one sample, and largest encoder
    # innovation as cable length r_i * phi_i (beyond: a jump)
    "reacquire": 50.0,  # consecutive faulty samples after which the jump gate opens
    "stuck_rate": 1e-3,  # m/s, estimated tip speed counted as motion
    "stuck_eps": 1e-12,  # rad, an encoder reading changed by less than this is unchanged
    "stuck_travel": 1e-4,  # m, estimated tip travel with an encoder reading unchanged that
    # makes the encoder stuck (the cables tie the drives to the tip: 0.1 mm is ~5 mrad of
    # drive travel; a drive held by dry friction lets the tip move a few um only)
    "frozen_eps": 1e-12,  # m, a tracker reading changed by less than this is unchanged
    "frozen_time": 5e-3,  # s, time the tracker may repeat its reading while an encoder's
    # reading changes (a tracker that stopped updating; a live one never repeats its noise)
    "frozen_dphi": 1e-6,  # rad, an encoder change per sample that counts as motion: a stand
    # settling after a hit moves its drives up to 1e-8 rad a sample while its tip stays within
    # 1e-13 m (the cables' slow mode), 100 times below this; a vibrating one 1e-4 rad
    "settle_decay": 0.05,  # after a long outage, feedback returns once the observer's slowest
    # mode has decayed to this fraction (hold), then ramps in over as many samples again
    "outage_full": 10.0,  # faulty samples in a row after which the whole hold and ramp apply
}
FAULT_BITS: dict[str, int] = {"range": 1, "jump": 2, "stuck": 4, "frozen": 8}

ONE, ZERO = sp.Float(1.0), sp.Float(0.0)


def recovery_schedule(observer_poles: np.ndarray, limits: dict[str, float]) -> Recovery:
    """Hold until the slowest observer mode has decayed to ``settle_decay``, ramp as long."""
    rho = float(np.max(np.abs(observer_poles)))
    hold = max(1, int(np.ceil(np.log(limits["settle_decay"]) / np.log(rho))))
    return Recovery(hold=hold, ramp=hold, drop=2.0 * hold / limits["outage_full"])


def _small(expr: sp.Expr, bound: float) -> sp.Basic:
    """|expr| < bound: false for NaN and +-inf."""
    return sp.Abs(expr) < sp.Float(bound)


@dataclass(frozen=True)
class FaultInputs:
    """What the tests look at: the raw measurement, the named states, the innovations."""

    y: tuple[sp.Symbol, ...]  # raw [x_n, phi1, phi2, x]
    states: dict[str, sp.Symbol]  # the internal state by name (`StateLayout.names`)
    tip_speed: sp.Expr  # the estimated tip speed (zhat of xd_n)
    innovation: tuple[sp.Expr, sp.Expr, sp.Expr]  # y - prediction, [x_n, phi1, phi2]
    y_op: tuple[float, float, float]  # [x_n, phi1, phi2] at the operating point
    phi_gate: tuple[float, float]  # encoder jump gates [rad]
    Ts: float


@dataclass(frozen=True)
class FaultLogic:
    """The fault conditions of one sample and the next values of the fault states."""

    range_ok: sp.Basic  # every measurement finite and in range
    valid: sp.Basic  # in range and no jump
    stuck: sp.Basic  # an encoder stuck or the tracker frozen
    flag: sp.Expr  # sum of `FAULT_BITS` of this sample
    next_states: dict[str, sp.Expr]  # phi_prev, stuck travel, x_n_prev, frozen

    def pick(self, ok: sp.Expr, faulty: sp.Expr) -> sp.Expr:
        """``ok`` on a valid sample, ``faulty`` on a fault (NaN-safe order, no negation)."""
        return sp.Piecewise((faulty, self.stuck), (ok, self.valid), (faulty, True))


def _stuck_encoders(f: FaultInputs) -> tuple[list[sp.Expr], list[sp.Basic]]:
    """Tip travel with an unchanged encoder reading, and whether it makes the encoder stuck."""
    L, st = FAULT_LIMITS, f.states
    travel_next, bad = [], []
    for i in (1, 2):
        same = _small(f.y[i] - st[f"phi{i}_prev"], L["stuck_eps"])
        moving = sp.Abs(f.tip_speed) > sp.Float(L["stuck_rate"])
        travel = st[f"stuck{i}"] + sp.Float(f.Ts) * sp.Abs(f.tip_speed)
        travel_next.append(
            sp.Piecewise((travel, sp.And(same, moving)), (st[f"stuck{i}"], same), (ZERO, True))
        )
        bad.append(
            sp.Or(
                sp.And(same, moving, travel >= sp.Float(L["stuck_travel"])),
                sp.And(same, st[f"stuck{i}"] >= sp.Float(L["stuck_travel"])),
            )
        )
    return travel_next, bad


def _frozen_tracker(f: FaultInputs, range_ok: sp.Basic) -> tuple[sp.Expr, sp.Basic]:
    """The tracker repeats its reading while an encoder's changes: it stopped updating."""
    L, st = FAULT_LIMITS, f.states
    frozen, xn_prev = st["frozen"], st["x_n_prev"]
    same_x = _small(f.y[0] - xn_prev, L["frozen_eps"])
    moving = sp.Or(
        sp.Abs(f.y[1] - st["phi1_prev"]) > sp.Float(L["frozen_dphi"]),
        sp.Abs(f.y[2] - st["phi2_prev"]) > sp.Float(L["frozen_dphi"]),
    )
    counts = sp.And(range_ok, same_x, moving)  # only valid samples count
    changed = sp.And(range_ok, sp.Abs(f.y[0] - xn_prev) >= sp.Float(L["frozen_eps"]))
    frozen_next = sp.Piecewise((frozen + ONE, counts), (ZERO, changed), (frozen, True))
    n_frozen = sp.Float(max(1, int(np.ceil(L["frozen_time"] / f.Ts - 1e-9))))
    bad = sp.Or(sp.And(counts, frozen + ONE >= n_frozen), sp.And(same_x, frozen >= n_frozen))
    return frozen_next, bad


def fault_logic(f: FaultInputs) -> FaultLogic:
    """Range, jump (no test at the first sample, which sets the references), stuck encoder
    and frozen tracker; the flag and the next fault states."""
    L, st = FAULT_LIMITS, f.states
    range_ok = sp.And(
        _small(f.y[0] - sp.Float(f.y_op[0]), L["x_n_range"]),
        _small(f.y[1] - sp.Float(f.y_op[1]), L["phi_range"]),
        _small(f.y[2] - sp.Float(f.y_op[2]), L["phi_range"]),
        _small(f.y[3], L["x_range"]),
    )
    e0, e1, e2 = f.innovation
    jump_ok = sp.Or(
        sp.And(_small(e0, L["x_n_gate"]), _small(e1, f.phi_gate[0]), _small(e2, f.phi_gate[1])),
        st["n_consec"] >= sp.Float(L["reacquire"]),
        st["started"] < sp.Float(0.5),
    )
    travel_next, stuck_bad = _stuck_encoders(f)
    frozen_next, frozen_bad = _frozen_tracker(f, range_ok)
    stuck_enc = sp.Or(*stuck_bad)
    flag = (
        FAULT_BITS["range"] * sp.Piecewise((ZERO, range_ok), (ONE, True))
        + FAULT_BITS["jump"] * sp.Piecewise((ZERO, jump_ok), (ONE, range_ok), (ZERO, True))
        + FAULT_BITS["stuck"] * sp.Piecewise((ONE, stuck_enc), (ZERO, True))
        + FAULT_BITS["frozen"] * sp.Piecewise((ONE, frozen_bad), (ZERO, True))
    )
    next_states = {
        "phi1_prev": sp.Piecewise((f.y[1], range_ok), (st["phi1_prev"], True)),
        "phi2_prev": sp.Piecewise((f.y[2], range_ok), (st["phi2_prev"], True)),
        "stuck1": travel_next[0],
        "stuck2": travel_next[1],
        "x_n_prev": sp.Piecewise((f.y[0], range_ok), (st["x_n_prev"], True)),
        "frozen": frozen_next,
    }
    return FaultLogic(
        range_ok=range_ok,
        valid=sp.And(range_ok, jump_ok),
        stuck=sp.Or(stuck_enc, frozen_bad),
        flag=flag,
        next_states=next_states,
    )


def feedback_share(recover: sp.Symbol, rec: Recovery) -> sp.Expr:
    """The feedback's share after a fault, recover / ramp clipped to [0, 1] (the full share
    a branch of its own: the running loop's linearization does not see it)."""
    cap = sp.Float(rec.cap)
    return sp.Piecewise((ONE, recover >= cap), (sp.Max(recover / cap, ZERO), True))


def recover_next(logic: FaultLogic, recover: sp.Symbol, rec: Recovery) -> sp.Expr:
    """Up by one per valid sample to the ramp's end, down by ``drop`` per fault to -hold."""
    return logic.pick(
        sp.Min(recover + ONE, sp.Float(rec.cap)),
        sp.Max(recover - sp.Float(rec.drop), sp.Float(-rec.hold)),
    )
